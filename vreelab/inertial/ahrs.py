"""Orientation filters for the 9-DoF tracker (thesis 4.5, 5.1.2, 5.2.3, 6.2.3).

Two filters estimate the orientation of the tracker's IMU from gyroscope
(rad/s), accelerometer (m/s^2) and magnetometer (uT) samples, both as a
quaternion (w, x, y, z) from the sensor frame to East-North-Up:

* :class:`MahonyFilter`, the thesis' filter (thesis 5.2.3): Mahony's
  nonlinear complementary filter as in Adafruit's AHRS library (Kp 0.5,
  Ki 0, start at the identity), kept as the baseline;
* :class:`OrientationFilter`, ours. It follows the ideas published for VQF
  (D. Laidig, T. Seel, "VQF: Highly accurate IMU orientation estimation with
  bias estimation and magnetic disturbance rejection", Information Fusion 91,
  2023) and x-io's Fusion library (initialisation, rejection, recovery): the
  accelerometer is low-pass filtered in the almost inertial frame of the
  strapdown integration, so that accelerations average out before they tilt
  the estimate; heading follows the magnetometer slowly and only while the
  field's norm and dip agree with a learned reference; the gyroscope bias is
  learned at rest and, more slowly, from the corrections in motion; the
  first accelerometer/magnetometer samples give the start; every sample
  carries its own time step. The code is our own.

Both run per sample (``update(gyr, acc, mag, dt)``) and over arrays
(``update_batch``) on the same code. The per-sample arithmetic is scalar
(no arrays, no allocation, a few floats of state) so that it translates line
by line to the tracker's C firmware, and it runs in ``float32``
(``dtype="float32"``) so that the firmware can be checked against it.

Also here: quaternion helpers over arrays and BROAD's error metric
(Laidig et al., Data 6(7), 2021) and the design's per-axis jitter.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665  # m/s^2, standard gravity
_SQRT2 = math.sqrt(2.0)

#: Reasons for which :class:`OrientationFilter` skips (part of) a sample.
SKIP_REASONS = ("dt_invalid", "dt_jump", "gyr_invalid", "gyr_saturated", "acc_invalid",
                "acc_saturated", "acc_rejected", "mag_invalid", "mag_saturated", "mag_disturbed",
                "q_nonfinite")
#: Reasons :class:`MahonyFilter` counts in its ``skipped``.
MAHONY_SKIP_REASONS = ("dt_invalid", "gyr_invalid", "acc_invalid", "mag_invalid", "q_nonfinite")
#: A vector whose squared norm (in the filter's arithmetic) is below this has no usable
#: direction: it counts as invalid (normalising it could divide by zero).
MIN_NORM_SQ = 1e-12


# ------------------------------------------------------------------ quaternions (arrays)
def quat_multiply(p, q):
    """Hamilton product p * q of quaternions (w, x, y, z), shapes (..., 4) broadcast."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def quat_conjugate(q):
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    """Unit quaternions with w >= 0 (the same rotation), shape (..., 4)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_rotate(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4): q * v * conj(q)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + q[..., :1] * t + np.cross(u, t)


def quat_from_rotvec(r):
    """Quaternions (..., 4) from rotation vectors r (..., 3), rad."""
    r = np.asarray(r, float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), scale * r], axis=-1)


def rotvec_from_quat(q):
    """Rotation vectors (..., 3), rad, of quaternions (..., 4) (the shorter rotation)."""
    q = quat_normalize(q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return scale * q[..., 1:]


def quat_from_matrix(R):
    """Unit quaternion (4,) of a rotation matrix R (3, 3) (Shepperd's method)."""
    R = np.asarray(R, float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    values = [trace, R[0, 0], R[1, 1], R[2, 2]]
    i = int(np.argmax(values))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def quat_mean(q):
    """Mean rotation (4,) of quaternions (N, 4): the principal eigenvector of sum q q^T (Markley)."""
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0:
        raise ValueError(f"q: expected an (N, 4) array with N >= 1, got shape {q.shape}")
    _, vectors = np.linalg.eigh(q.T @ q)
    return quat_normalize(vectors[:, -1])


def orientation_from_vectors(acc, mag=None):
    """Sensor-to-ENU quaternion (4,) from one accelerometer and magnetometer sample.

    The accelerometer at rest measures "up" in the sensor frame; the
    magnetometer's component perpendicular to it points north. Without a
    usable magnetometer sample the heading is chosen so that the sensor's
    x axis points east (projected).

    Parameters
    ----------
    acc : array_like of shape (3,), m/s^2
    mag : array_like of shape (3,), uT, or None
    """
    up = np.asarray(acc, float)
    norm = np.linalg.norm(up)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("acc: need a finite, non-zero accelerometer sample")
    up = up / norm
    east = None
    if mag is not None:
        east = np.cross(np.asarray(mag, float), up)
        if not np.all(np.isfinite(east)) or np.linalg.norm(east) < 1e-6 * max(np.linalg.norm(mag), 1e-30):
            east = None
    if east is None:
        # Heading undefined: take the sensor axis least aligned with up as the east direction.
        axis = np.eye(3)[int(np.argmin(np.abs(up)))]
        east = axis - up * (axis @ up)
    east = east / np.linalg.norm(east)
    north = np.cross(up, east)
    return quat_from_matrix(np.stack([east, north, up]))


# ------------------------------------------------------------------ metrics
def orientation_errors(q_est, q_true):
    """BROAD's orientation errors (Laidig et al. 2021), rad, each of shape (N,).

    q_err = q_est * conj(q_true); total error 2 acos|w|, heading error
    2 atan|z / w|, inclination error 2 acos sqrt(w^2 + z^2).

    Parameters
    ----------
    q_est, q_true : array_like of shape (N, 4), (w, x, y, z), sensor to the same world frame

    Returns
    -------
    total, heading, inclination : ndarray of shape (N,), rad (NaN where q_true is NaN)
    """
    e = quat_multiply(q_est, quat_conjugate(q_true))
    w = np.abs(e[:, 0])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    heading = 2.0 * np.arctan(np.abs(e[:, 3]) / np.maximum(w, 1e-300))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    return total, heading, inclination


def rest_deviation(q):
    """Rotation vectors (N, 3), rad, of mean(q)^-1 * q: a resting tracker's deviation per axis.

    Parameters
    ----------
    q : array_like of shape (N, 4), a resting tracker's orientations
    """
    q = np.asarray(q, float)
    return rotvec_from_quat(quat_multiply(quat_conjugate(quat_mean(q)), q))


def rest_jitter(q):
    """Per-axis jitter (3,), rad: std of the rotation vector of mean(q)^-1 * q (the design's rule).

    Parameters
    ----------
    q : array_like of shape (N, 4), a resting tracker's orientations
    """
    return rest_deviation(q).std(axis=0)


# ------------------------------------------------------------------ filters
def _check_dtype(dtype: str):
    if dtype not in ("float32", "float64"):
        raise ValueError(f"dtype: expected 'float32' or 'float64', got {dtype!r}")
    return np.float32 if dtype == "float32" else float


def _as_batch(gyr, acc, mag, dt):
    gyr = np.asarray(gyr, float)
    acc = np.asarray(acc, float)
    if gyr.ndim != 2 or gyr.shape[1] != 3:
        raise ValueError(f"gyr: expected shape (N, 3), got {gyr.shape}")
    if acc.shape != gyr.shape:
        raise ValueError(f"acc: expected shape {gyr.shape} like gyr, got {acc.shape}")
    if mag is not None:
        mag = np.asarray(mag, float)
        if mag.shape != gyr.shape:
            raise ValueError(f"mag: expected shape {gyr.shape} like gyr, got {mag.shape}")
    dt = np.broadcast_to(np.asarray(dt, float), (len(gyr),))
    return gyr, acc, mag, dt


def _positive_dt(dt) -> float | None:
    """A sample's time step as a float, or None when it is not a finite positive number."""
    try:
        value = float(dt)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) and value > 0.0 else None


@dataclass(frozen=True)
class MahonyParameters:
    """The thesis' Mahony filter as configured in Adafruit's AHRS library (``Adafruit_AHRS_Mahony``).

    kp : proportional gain, 1/s (library default 0.5: ``twoKp = 2 * 0.5``)
    ki : integral gain, 1/s^2 (library default 0)
    start : "identity" (the library's start) or "first-sample" (the first accelerometer and
        magnetometer sample, :func:`orientation_from_vectors`)
    """

    kp: float = 0.5
    ki: float = 0.0
    start: str = "identity"

    def __post_init__(self):
        if self.start not in ("identity", "first-sample"):
            raise ValueError("MahonyParameters.start: expected 'identity' or 'first-sample', "
                             f"got {self.start!r}")
        for name in ("kp", "ki"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"MahonyParameters.{name}: expected a finite number >= 0, got {value!r}")


class MahonyFilter:
    """Mahony's complementary filter (Mahony et al. 2008), Adafruit AHRS variant, output in ENU.

    The library's algorithm works in a North-West-Up earth frame (its field
    reference has no y component); the output is turned to East-North-Up.
    It starts at the identity, as the library does.

    Parameters
    ----------
    params : MahonyParameters
    dtype : "float64" or "float32", the arithmetic of the per-sample maths
    """

    def __init__(self, params: MahonyParameters = MahonyParameters(), dtype: str = "float64"):
        self.params = params
        self.dtype = dtype
        self._t = _check_dtype(dtype)
        t = self._t
        self._q = [t(1.0), t(0.0), t(0.0), t(0.0)]  # sensor to NWU
        self._integral = [t(0.0), t(0.0), t(0.0)]
        self._started = params.start == "identity"
        #: Count per reason in :data:`MAHONY_SKIP_REASONS` of samples (or a sensor of one) not used.
        self.skipped = Counter(dict.fromkeys(MAHONY_SKIP_REASONS, 0))
        self._acc_used = 0  # accelerometer samples used (start or correction)

    @property
    def used_accelerometer(self) -> bool:
        """True once an accelerometer sample has started or corrected the filter."""
        return self._acc_used > 0

    @property
    def quaternion(self) -> np.ndarray:
        """Current orientation (4,), w x y z, sensor to ENU."""
        w, x, y, z = (float(v) for v in self._q)
        # ENU = rotation about z by +90 degrees of NWU: q_enu = (c, 0, 0, c) * q_nwu, c = sqrt(1/2).
        c = math.sqrt(0.5)
        return np.array([c * (w - z), c * (x - y), c * (y + x), c * (z + w)])

    def update(self, gyr, acc, mag, dt: float) -> np.ndarray:
        """One sample: gyr (3,) rad/s, acc (3,) m/s^2, mag (3,) uT or None, dt s. Returns (4,) ENU.

        A non-positive or non-finite dt, or a non-finite gyroscope sample, skips the sample; a
        non-finite or zero accelerometer sample skips the correction (gyroscope only); the
        magnetometer is used only when finite and non-zero. Each is counted in ``skipped``;
        an update whose result is not finite keeps the previous orientation (``q_nonfinite``).
        """
        t = self._t
        sqrt = np.sqrt if t is np.float32 else math.sqrt
        tiny = t(MIN_NORM_SQ)
        dt_value = _positive_dt(dt)
        if dt_value is None:
            self.skipped["dt_invalid"] += 1
            return self.quaternion
        g = self._finite(gyr)
        if g is None:
            self.skipped["gyr_invalid"] += 1
            return self.quaternion
        a = self._finite(acc)
        if a is not None:
            n2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
            if not (n2 >= tiny and math.isfinite(float(n2))):
                a = None
        if a is None:
            self.skipped["acc_invalid"] += 1
        m = None
        if mag is not None:
            m = self._finite(mag)
            if m is not None:
                n2 = m[0] * m[0] + m[1] * m[1] + m[2] * m[2]
                if not (n2 >= tiny and math.isfinite(float(n2))):
                    m = None
            if m is None:
                self.skipped["mag_invalid"] += 1
        if not self._started:
            if a is None:
                return self.quaternion
            q = orientation_from_vectors([float(v) for v in a], None if m is None else [float(v) for v in m])
            # NWU = rotation about z by -90 degrees of ENU.
            c = math.sqrt(0.5)
            w, x, y, z = q
            self._q = [t(c * (w + z)), t(c * (x + y)), t(c * (y - x)), t(c * (z - w))]
            self._started = True
            self._acc_used += 1
            return self.quaternion
        gx, gy, gz = g
        use_mag = m is not None
        dt = t(dt_value)
        previous, previous_integral = list(self._q), list(self._integral)
        q0, q1, q2, q3 = self._q
        two_kp = t(2.0 * self.params.kp)
        two_ki = t(2.0 * self.params.ki)
        if a is not None:
            self._acc_used += 1
            ax, ay, az = a
            recip = t(1.0) / sqrt(ax * ax + ay * ay + az * az)
            ax, ay, az = ax * recip, ay * recip, az * recip
            # Estimated direction of gravity (half).
            hvx = q1 * q3 - q0 * q2
            hvy = q0 * q1 + q2 * q3
            hvz = q0 * q0 - t(0.5) + q3 * q3
            hex_ = ay * hvz - az * hvy
            hey = az * hvx - ax * hvz
            hez = ax * hvy - ay * hvx
            if use_mag:
                mx, my, mz = m
                recip = t(1.0) / sqrt(mx * mx + my * my + mz * mz)
                mx, my, mz = mx * recip, my * recip, mz * recip
                q0q1, q0q2, q0q3 = q0 * q1, q0 * q2, q0 * q3
                q1q1, q1q2, q1q3 = q1 * q1, q1 * q2, q1 * q3
                q2q2, q2q3, q3q3 = q2 * q2, q2 * q3, q3 * q3
                hx = t(2.0) * (mx * (t(0.5) - q2q2 - q3q3) + my * (q1q2 - q0q3) + mz * (q1q3 + q0q2))
                hy = t(2.0) * (mx * (q1q2 + q0q3) + my * (t(0.5) - q1q1 - q3q3) + mz * (q2q3 - q0q1))
                bx = sqrt(hx * hx + hy * hy)
                bz = t(2.0) * (mx * (q1q3 - q0q2) + my * (q2q3 + q0q1) + mz * (t(0.5) - q1q1 - q2q2))
                hwx = bx * (t(0.5) - q2q2 - q3q3) + bz * (q1q3 - q0q2)
                hwy = bx * (q1q2 - q0q3) + bz * (q0q1 + q2q3)
                hwz = bx * (q0q2 + q1q3) + bz * (t(0.5) - q1q1 - q2q2)
                hex_ += my * hwz - mz * hwy
                hey += mz * hwx - mx * hwz
                hez += mx * hwy - my * hwx
            if two_ki > 0.0:
                ix, iy, iz = self._integral
                ix += two_ki * hex_ * dt
                iy += two_ki * hey * dt
                iz += two_ki * hez * dt
                self._integral = [ix, iy, iz]
                gx, gy, gz = gx + ix, gy + iy, gz + iz
            gx, gy, gz = gx + two_kp * hex_, gy + two_kp * hey, gz + two_kp * hez
        half = t(0.5) * dt
        gx, gy, gz = gx * half, gy * half, gz * half
        qa, qb, qc = q0, q1, q2
        q0 = q0 + (-qb * gx - qc * gy - q3 * gz)
        q1 = q1 + (qa * gx + qc * gz - q3 * gy)
        q2 = q2 + (qa * gy - qb * gz + q3 * gx)
        q3 = q3 + (qa * gz + qb * gy - qc * gx)
        n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
        if n2 >= tiny and math.isfinite(float(n2)):  # else no unit quaternion (NaN, or an overflow)
            recip = t(1.0) / sqrt(n2)
            self._q = [q0 * recip, q1 * recip, q2 * recip, q3 * recip]
        else:
            self.skipped["q_nonfinite"] += 1
            self._q, self._integral = previous, previous_integral
        return self.quaternion

    def _finite(self, v):
        """The three components in the filter's arithmetic, or None if any is not finite."""
        try:
            x, y, z = (float(c) for c in v)
        except (TypeError, ValueError):
            return None
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return None
        t = self._t
        return t(x), t(y), t(z)

    def update_batch(self, gyr, acc, mag, dt) -> np.ndarray:
        """All samples: gyr, acc, mag (N, 3) (mag may be None), dt s scalar or (N,). Returns (N, 4) ENU."""
        gyr, acc, mag, dt = _as_batch(gyr, acc, mag, dt)
        out = np.empty((len(gyr), 4))
        for i in range(len(gyr)):
            out[i] = self.update(gyr[i], acc[i], None if mag is None else mag[i], dt[i])
        return out


@dataclass(frozen=True)
class FilterParameters:
    """Parameters of :class:`OrientationFilter` (units in the names; sources in the comments).

    Time constants follow VQF's published defaults where the idea is VQF's
    (Laidig & Seel 2023, Table 1: tauAcc 3 s, tauMag 9 s, rest thresholds
    2 deg/s and 0.5 m/s^2 over 1.5 s, magnetic norm 10 % and dip 10 deg);
    the ranges are the tracker's sensors.
    """

    tau_acc_s: float = 3.0  # low-pass of the accelerometer in the inertial frame
    tau_mag_s: float = 9.0  # heading correction time constant
    # Start: the first samples set the orientation; the heading then averages the first
    # magnetometer samples (gain 1/n) until the regular gain is reached.
    # Gyroscope bias
    # |bias| per axis is kept below this: the FXAS21002C's typical zero-rate offset, +-50 LSB at
    # 0.0625 dps/LSB = 3.1 dps (data sheet Rev. 2.1, Table 2), with a margin.
    bias_clip_rad_s: float = math.radians(4.0)
    tau_bias_rest_s: float = 2.0  # bias follows the rest average with this time constant
    # In motion the bias is learned from the corrections (accelerometer and, undisturbed,
    # magnetometer), slowly after a rest (its estimate is then good) and faster the longer
    # the last rest lies back: tau = fast + (slow - fast) * exp(-time since rest / forget).
    tau_bias_motion_slow_s: float = 1000.0
    tau_bias_motion_fast_s: float = 40.0
    bias_forget_s: float = 300.0
    rest_gyr_rad_s: float = math.radians(2.0)  # rest: gyro deviation from its low-pass below this
    rest_acc_m_s2: float = 0.5  # rest: acc deviation from its low-pass below this
    rest_min_s: float = 1.5  # rest lasts at least this long
    tau_rest_s: float = 0.5  # low-pass of the rest detector
    # Accelerations: samples whose norm departs from g by more than this are not used (shocks).
    # BROAD trial 15 (fast translations): a 2 g threshold rejects 1294 samples and raises the
    # error from 2.8 to 6.7 deg; the inertial-frame low-pass averages such accelerations out, so
    # only shocks far beyond them are rejected.
    acc_reject_m_s2: float = 4.0 * GRAVITY
    # Magnetic disturbances: norm and dip compared with a learned reference.
    mag_norm_tolerance: float = 0.1  # relative
    mag_dip_tolerance_rad: float = math.radians(10.0)
    tau_mag_current_s: float = 0.05  # low-pass of the current norm and dip
    tau_mag_reference_s: float = 20.0  # the reference follows an undisturbed field slowly
    mag_min_undisturbed_s: float = 0.5  # undisturbed this long before corrections resume
    mag_new_field_s: float = 20.0  # a steady new field this long becomes the reference
    mag_max_rejection_s: float = 60.0  # after this long disturbed, correct again at a reduced gain
    mag_rejection_factor: float = 0.5
    # Heading gain at rest relative to 1 / tau_mag_s. 1: as in motion (VQF's time constant). On
    # BROAD's four shipped trials 0.1 lowers the rest jitter about z from 0.23 to 0.10 deg but raises
    # the error against the reference during rest from 0.94 to 1.24 deg (mean): the heading then
    # follows the magnetometer ten times slower at rest.
    mag_rest_factor: float = 1.0
    # Sample checks
    max_dt_s: float = 0.1  # a larger step is a time jump: no integration over it
    gyr_range_rad_s: float = math.radians(2000.0)  # FXAS21002C full scale (datasheet Table 1)
    acc_range_m_s2: float = 8.0 * GRAVITY  # FXOS8700CQ set to +-8 g (datasheet Table 1)
    mag_range_ut: float = 1200.0  # FXOS8700CQ magnetometer full scale (datasheet Table 1)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"FilterParameters.{name}: expected a finite positive number, got {value!r}")


class OrientationFilter:
    """Our orientation filter: gyroscope strapdown with slow, disturbance-aware corrections.

    Per sample:

    1. checks: the time step (non-positive or non-finite: sample skipped;
       above ``max_dt_s``: no integration over the gap), each sensor's values
       (non-finite or at full scale: that sensor is left out);
    2. strapdown integration of the bias-corrected gyroscope;
    3. rest detection (gyroscope and accelerometer close to their low-pass
       for ``rest_min_s``); at rest the bias follows the low-passed gyroscope;
    4. inclination: the accelerometer turned to the estimated ENU frame is
       low-pass filtered (two first-order stages of ``tau_acc_s / sqrt(2)``
       each, so that high frequencies fall off like VQF's second-order
       Butterworth filter of ``tau_acc_s``);
       the orientation is turned so that the filtered vector points up, and
       the filter states turn with it (so they stay in the inertial frame);
       the correction's rate, turned back to the sensor frame, feeds the
       bias estimate in motion;
    5. heading: the horizontal field's angle from north is corrected with
       gain ``dt / tau_mag_s`` while the field's norm and dip match the
       reference (at rest scaled by ``mag_rest_factor``, 1 by default).

    The first sample with a valid accelerometer (and magnetometer) sets the
    orientation (:func:`orientation_from_vectors`).

    Parameters
    ----------
    params : FilterParameters
    dtype : "float64" or "float32", the arithmetic of the per-sample maths

    Attributes
    ----------
    skipped : dict
        Count per reason in :data:`SKIP_REASONS` of samples (or a sensor of
        a sample) not used.
    """

    def __init__(self, params: FilterParameters = FilterParameters(), dtype: str = "float64"):
        self.params = params
        self.dtype = dtype
        self._t = _check_dtype(dtype)
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next valid sample starts the filter again."""
        t = self._t
        z = t(0.0)
        self._q = [t(1.0), z, z, z]
        self._bias = [z, z, z]
        self._u = [z, z, z]  # first low-pass stage of the accelerometer, ENU, m/s^2
        self._y = [z, z, z]  # second stage (the filtered accelerometer), ENU
        self._rest_gyr = [z, z, z]  # rest detector low-pass of the gyroscope, sensor frame
        self._rest_acc = [z, z, z]
        self._rest_time = z
        self._rest_count = 0  # rest samples since the start (fast first bias estimate)
        self._since_rest = t(1e6)  # s since the last rest (never: a large number)
        self._mag_norm = z  # current (low-passed) field norm, uT
        self._mag_dip = z  # current (low-passed) dip, rad
        self._ref_norm = z
        self._ref_dip = z
        self._cand_norm = z
        self._cand_dip = z
        self._cand_time = z
        self._undisturbed_time = z
        self._disturbed_time = z
        self._mag_count = 0  # heading corrections since the start (gain 1/n)
        self._acc_count = 1  # inclination corrections since the start (gain 1/n)
        self._started = False
        self._restarted = False
        self._still_since_start = True
        self._rest_mag = [z, z, z]  # low-pass of the magnetometer at the start, sensor frame, uT
        self._gyr_started = False
        self._mag_started = False
        self.skipped = dict.fromkeys(SKIP_REASONS, 0)

    # ------------------------------------------------------------ state
    @property
    def quaternion(self) -> np.ndarray:
        """Current orientation (4,), w x y z, sensor to ENU (unit, w >= 0)."""
        q = np.array([float(v) for v in self._q])
        return -q if q[0] < 0 else q

    @property
    def bias(self) -> np.ndarray:
        """Current gyroscope bias estimate (3,), rad/s, sensor frame."""
        return np.array([float(v) for v in self._bias])

    @property
    def used_accelerometer(self) -> bool:
        """True once a valid accelerometer sample has started the filter."""
        return bool(self._started)

    @property
    def at_rest(self) -> bool:
        return float(self._rest_time) >= self.params.rest_min_s

    @property
    def magnetic_disturbance(self) -> bool:
        """True while the field disagrees with the reference (heading corrections paused)."""
        return float(self._undisturbed_time) < self.params.mag_min_undisturbed_s

    # ------------------------------------------------------------ helpers (scalar)
    def _valid(self, v, limit, invalid, saturated):
        if v is None:
            return None
        try:
            x, y, z = (float(c) for c in v)
        except (TypeError, ValueError):
            self.skipped[invalid] += 1
            return None
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.skipped[invalid] += 1
            return None
        if abs(x) >= limit or abs(y) >= limit or abs(z) >= limit:
            self.skipped[saturated] += 1
            return None
        t = self._t
        return t(x), t(y), t(z)

    def _rotate(self, q, x, y, z):
        """v' = q v q* for a unit quaternion q (list of 4 scalars)."""
        w, a, b, c = q
        two = self._t(2.0)
        tx = two * (b * z - c * y)
        ty = two * (c * x - a * z)
        tz = two * (a * y - b * x)
        return (x + w * tx + (b * tz - c * ty),
                y + w * ty + (c * tx - a * tz),
                z + w * tz + (a * ty - b * tx))

    def _rotate_inverse(self, q, x, y, z):
        w, a, b, c = q
        return self._rotate([w, -a, -b, -c], x, y, z)

    def _turn(self, c):
        """Apply the world-frame correction c (unit quaternion) to q and to the low-pass states."""
        w, a, b, d = c
        q0, q1, q2, q3 = self._q
        q = [w * q0 - a * q1 - b * q2 - d * q3,
             w * q1 + a * q0 + b * q3 - d * q2,
             w * q2 - a * q3 + b * q0 + d * q1,
             w * q3 + a * q2 - b * q1 + d * q0]
        self._q = self._normalized(q)
        self._u = list(self._rotate(c, *self._u))
        self._y = list(self._rotate(c, *self._y))

    def _normalized(self, q):
        sqrt = np.sqrt if self._t is np.float32 else math.sqrt
        recip = self._t(1.0) / sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        return [q[0] * recip, q[1] * recip, q[2] * recip, q[3] * recip]

    def _from_vectors(self, acc, mag):
        """Scalar TRIAD (the same as :func:`orientation_from_vectors`) in the filter's arithmetic."""
        t = self._t
        sqrt = np.sqrt if t is np.float32 else math.sqrt
        ax, ay, az = acc
        r = t(1.0) / sqrt(ax * ax + ay * ay + az * az)
        ux, uy, uz = ax * r, ay * r, az * r  # up, sensor frame
        ex = ey = ez = t(0.0)
        if mag is not None:
            mx, my, mz = mag
            ex, ey, ez = my * uz - mz * uy, mz * ux - mx * uz, mx * uy - my * ux  # mag x up = east
            norm_m = sqrt(mx * mx + my * my + mz * mz)
        norm_e = sqrt(ex * ex + ey * ey + ez * ez)
        if mag is None or norm_e < 1e-6 * norm_m:
            # Heading undefined: the sensor axis least aligned with up, made horizontal, is east.
            i = 0 if abs(ux) <= abs(uy) and abs(ux) <= abs(uz) else (1 if abs(uy) <= abs(uz) else 2)
            dot = (ux, uy, uz)[i]
            ex, ey, ez = t(i == 0) - dot * ux, t(i == 1) - dot * uy, t(i == 2) - dot * uz
            norm_e = sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex / norm_e, ey / norm_e, ez / norm_e
        nx, ny, nz = uy * ez - uz * ey, uz * ex - ux * ez, ux * ey - uy * ex  # north = up x east
        # Rows of the sensor-to-ENU matrix are east, north, up; Shepperd's method.
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = ex, ey, ez, nx, ny, nz, ux, uy, uz
        trace = r00 + r11 + r22
        if trace >= r00 and trace >= r11 and trace >= r22:
            s = t(2.0) * sqrt(t(1.0) + trace)
            q = [t(0.25) * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s]
        elif r00 >= r11 and r00 >= r22:
            s = t(2.0) * sqrt(t(1.0) + r00 - r11 - r22)
            q = [(r21 - r12) / s, t(0.25) * s, (r01 + r10) / s, (r02 + r20) / s]
        elif r11 >= r22:
            s = t(2.0) * sqrt(t(1.0) + r11 - r00 - r22)
            q = [(r02 - r20) / s, (r01 + r10) / s, t(0.25) * s, (r12 + r21) / s]
        else:
            s = t(2.0) * sqrt(t(1.0) + r22 - r00 - r11)
            q = [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, t(0.25) * s]
        if q[0] < 0:
            q = [-q[0], -q[1], -q[2], -q[3]]
        return self._normalized(q)

    def _start(self, acc, mag):
        t = self._t
        self._q = self._from_vectors([t(v) for v in acc], None if mag is None else [t(v) for v in mag])
        ex, ey, ez = self._rotate(self._q, *acc)
        self._u = [ex, ey, ez]
        self._y = [ex, ey, ez]
        self._rest_acc = list(acc)
        self._started = True

    # ------------------------------------------------------------ per sample
    def update(self, gyr, acc, mag, dt: float) -> np.ndarray:
        """One sample.

        Parameters
        ----------
        gyr : array_like of shape (3,), rad/s, sensor frame
        acc : array_like of shape (3,), m/s^2 (specific force: "up" at rest)
        mag : array_like of shape (3,), uT (calibrated), or None
        dt : float, s since the previous sample

        Returns
        -------
        ndarray of shape (4,): the orientation after the sample, w x y z, sensor to ENU.
        """
        p = self.params
        t = self._t
        sqrt, atan2, asin, cos, sin = ((np.sqrt, np.arctan2, np.arcsin, np.cos, np.sin) if t is np.float32
                                       else (math.sqrt, math.atan2, math.asin, math.cos, math.sin))
        dt_value = _positive_dt(dt)
        if dt_value is None:
            self.skipped["dt_invalid"] += 1
            return self.quaternion
        jump = dt_value > p.max_dt_s
        if jump:
            self.skipped["dt_jump"] += 1
            dt_value = p.max_dt_s
        dt = t(dt_value)
        g = self._valid(gyr, p.gyr_range_rad_s, "gyr_invalid", "gyr_saturated")
        a = self._valid(acc, p.acc_range_m_s2, "acc_invalid", "acc_saturated")
        m = self._valid(mag, p.mag_range_ut, "mag_invalid", "mag_saturated")
        tiny = t(MIN_NORM_SQ)
        if a is not None and not (a[0] * a[0] + a[1] * a[1] + a[2] * a[2] >= tiny):
            self.skipped["acc_invalid"] += 1
            a = None
        if m is not None and not (m[0] * m[0] + m[1] * m[1] + m[2] * m[2] >= tiny):
            self.skipped["mag_invalid"] += 1
            m = None
        if not self._started:
            if a is None:
                return self.quaternion
            self._start(a, m)
            if m is not None:
                self._start_mag(m)
            if not self._finite_q():
                self.skipped["q_nonfinite"] += 1
                self._unstart()
            return self.quaternion
        previous = list(self._q)
        self._update_started(p, t, g, a, m, dt, jump, sqrt, atan2, asin, cos, sin)
        if not self._finite_q():
            self.skipped["q_nonfinite"] += 1
            self._q = previous
        return self.quaternion

    def _finite_q(self) -> bool:
        return all(math.isfinite(float(v)) for v in self._q)

    def _unstart(self) -> None:
        """Back to the unstarted state, keeping the skip counts."""
        skipped = self.skipped
        self.reset()
        self.skipped = skipped

    def _update_started(self, p, t, g, a, m, dt, jump, sqrt, atan2, asin, cos, sin):
        """Steps 2 to 5 of :meth:`update` for a started filter."""

        # 2. strapdown integration
        bx, by, bz = self._bias
        if g is not None and not jump:
            wx, wy, wz = g[0] - bx, g[1] - by, g[2] - bz
            norm = sqrt(wx * wx + wy * wy + wz * wz)
            angle = norm * dt
            if angle > 1e-12:
                s = sin(t(0.5) * angle) / norm
                c = cos(t(0.5) * angle)
                rx, ry, rz = wx * s, wy * s, wz * s
                q0, q1, q2, q3 = self._q
                self._q = self._normalized([q0 * c - q1 * rx - q2 * ry - q3 * rz,
                                            q0 * rx + q1 * c + q2 * rz - q3 * ry,
                                            q0 * ry - q1 * rz + q2 * c + q3 * rx,
                                            q0 * rz + q1 * ry - q2 * rx + q3 * c])

        # 3. rest detection and the bias at rest
        if g is not None and a is not None:
            if not self._gyr_started:
                self._rest_gyr = list(g)
                self._gyr_started = True
            k = min(t(1.0), dt / t(p.tau_rest_s))
            rg, ra = self._rest_gyr, self._rest_acc
            for i in range(3):
                rg[i] = rg[i] + k * (g[i] - rg[i])
                ra[i] = ra[i] + k * (a[i] - ra[i])
            dg = sum((g[i] - rg[i]) * (g[i] - rg[i]) for i in range(3))
            da = sum((a[i] - ra[i]) * (a[i] - ra[i]) for i in range(3))
            still = (dg < t(p.rest_gyr_rad_s ** 2) and da < t(p.rest_acc_m_s2 ** 2)
                     and abs(rg[0]) < p.bias_clip_rad_s and abs(rg[1]) < p.bias_clip_rad_s
                     and abs(rg[2]) < p.bias_clip_rad_s)
            self._rest_time = self._rest_time + dt if still else t(0.0)
            self._since_rest = self._since_rest + dt
            self._still_since_start = self._still_since_start and still
            if self._rest_time >= p.rest_min_s:
                self._since_rest = t(0.0)
                if self._still_since_start and not self._restarted:
                    # Still since the start: restart from the averaged samples, dropping what the
                    # unknown bias turned the estimate by before rest was recognised.
                    self._restart(rg)
                self._rest_count += 1
                k = max(dt / t(p.tau_bias_rest_s), t(1.0) / t(self._rest_count))
                k = min(k, t(1.0))
                self._bias = [self._bias[i] + k * (rg[i] - self._bias[i]) for i in range(3)]

        # 4. inclination from the accelerometer, low-passed in the inertial frame
        if a is not None:
            norm_a = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
            if abs(norm_a - t(GRAVITY)) > p.acc_reject_m_s2:
                self.skipped["acc_rejected"] += 1
            else:
                ex, ey, ez = self._rotate(self._q, *a)
                k = min(t(1.0), t(_SQRT2) * dt / t(p.tau_acc_s))
                # Start: average all samples (gain 1/n) until the regular gain is larger.
                self._acc_count += 1
                k = max(k, t(1.0) / t(self._acc_count))
                u, y = self._u, self._y
                u[0], u[1], u[2] = u[0] + k * (ex - u[0]), u[1] + k * (ey - u[1]), u[2] + k * (ez - u[2])
                y[0], y[1], y[2] = (y[0] + k * (u[0] - y[0]), y[1] + k * (u[1] - y[1]),
                                    y[2] + k * (u[2] - y[2]))
                norm_y = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
                if norm_y > 1e-6:
                    # Rotation taking y / |y| to up: quaternion (1 + cos, y x up) normalised.
                    nx, ny, nz = y[0] / norm_y, y[1] / norm_y, y[2] / norm_y
                    c = self._normalized([t(1.0) + nz, ny, -nx, t(0.0)])
                    self._turn(c)
                    if not self.at_rest:
                        # The correction's rotation vector (about 2 * vector part) in the world frame.
                        self._learn_bias(t(2.0) * c[1], t(2.0) * c[2], t(0.0))

        # 5. heading from the magnetometer
        if m is not None:
            if not self._mag_started:
                self._start_mag(m)
            if not self._restarted:
                km = min(t(1.0), dt / t(p.tau_rest_s))
                rm = self._rest_mag
                for i in range(3):
                    rm[i] = rm[i] + km * (m[i] - rm[i])
            mx, my, mz = self._rotate(self._q, *m)
            norm_m = sqrt(mx * mx + my * my + mz * mz)
            dip = -asin(max(t(-1.0), min(t(1.0), mz / norm_m)))
            k = min(t(1.0), dt / t(p.tau_mag_current_s))
            self._mag_norm = self._mag_norm + k * (norm_m - self._mag_norm)
            self._mag_dip = self._mag_dip + k * (dip - self._mag_dip)
            disturbed = (abs(self._mag_norm - self._ref_norm) > p.mag_norm_tolerance * self._ref_norm
                         or abs(self._mag_dip - self._ref_dip) > p.mag_dip_tolerance_rad)
            if disturbed:
                self._undisturbed_time = t(0.0)
                self._disturbed_time = self._disturbed_time + dt
                # A new field that stays steady (e.g. a different room) becomes the reference.
                steady = (abs(self._mag_norm - self._cand_norm) <= p.mag_norm_tolerance * self._cand_norm
                          and abs(self._mag_dip - self._cand_dip) <= p.mag_dip_tolerance_rad)
                if steady:
                    self._cand_time = self._cand_time + dt
                    kc = dt / max(self._cand_time, dt)
                    self._cand_norm = self._cand_norm + kc * (self._mag_norm - self._cand_norm)
                    self._cand_dip = self._cand_dip + kc * (self._mag_dip - self._cand_dip)
                else:
                    self._cand_norm, self._cand_dip, self._cand_time = self._mag_norm, self._mag_dip, t(0.0)
                if self._cand_time >= p.mag_new_field_s:
                    self._ref_norm, self._ref_dip = self._cand_norm, self._cand_dip
                    self._disturbed_time = t(0.0)
                    disturbed = False
            if not disturbed:
                self._undisturbed_time = self._undisturbed_time + dt
                self._disturbed_time = t(0.0)
                self._cand_time = t(0.0)
                kr = dt / t(p.tau_mag_reference_s)
                self._ref_norm = self._ref_norm + kr * (self._mag_norm - self._ref_norm)
                self._ref_dip = self._ref_dip + kr * (self._mag_dip - self._ref_dip)
            k = dt / t(p.tau_mag_s)
            if self._undisturbed_time < p.mag_min_undisturbed_s:
                if self._disturbed_time > p.mag_max_rejection_s:
                    k = k * t(p.mag_rejection_factor)
                else:
                    k = t(0.0)
                    self.skipped["mag_disturbed"] += 1
            else:
                if self.at_rest:
                    # At rest the gyroscope, its bias just measured, may hold the heading with less
                    # noise than the magnetometer gives (a trade against accuracy at rest).
                    k = k * t(p.mag_rest_factor)
                self._mag_count += 1
                k = max(k, t(1.0) / t(self._mag_count))
            if k > 0.0 and mx * mx + my * my > t(1e-6) * norm_m * norm_m:
                delta = atan2(mx, my)  # angle of the horizontal field east of north
                half = t(0.5) * min(t(1.0), k) * delta
                self._turn([cos(half), t(0.0), t(0.0), sin(half)])
                if not self.at_rest and self._undisturbed_time >= p.mag_min_undisturbed_s \
                        and self._mag_count * dt > p.tau_mag_s:
                    self._learn_bias(t(0.0), t(0.0), t(2.0) * sin(half))

    def _restart(self, rest_gyr):
        mag = self._rest_mag if self._mag_started else None
        self._start(tuple(self._rest_acc), None if mag is None else tuple(mag))
        if mag is not None:
            self._start_mag(tuple(mag))
            self._mag_count = 0
        self._acc_count = 1
        self._bias = list(rest_gyr)
        self._rest_count = 0
        self._restarted = True

    def _learn_bias(self, rx, ry, rz):
        """Bias from a world-frame correction (rx, ry, rz), rad: the gyroscope drifted by minus it."""
        p, t = self.params, self._t
        exp = np.exp if t is np.float32 else math.exp
        sx, sy, sz = self._rotate_inverse(self._q, rx, ry, rz)
        tau = t(p.tau_bias_motion_fast_s) + t(p.tau_bias_motion_slow_s - p.tau_bias_motion_fast_s) \
            * exp(-self._since_rest / t(p.bias_forget_s))
        kb = t(1.0) / tau
        clip = t(p.bias_clip_rad_s)
        self._bias = [max(-clip, min(clip, self._bias[0] - kb * sx)),
                      max(-clip, min(clip, self._bias[1] - kb * sy)),
                      max(-clip, min(clip, self._bias[2] - kb * sz))]

    def _start_mag(self, m):
        sqrt, asin = (np.sqrt, np.arcsin) if self._t is np.float32 else (math.sqrt, math.asin)
        mx, my, mz = self._rotate(self._q, *m)
        norm = sqrt(mx * mx + my * my + mz * mz)
        dip = -asin(max(-1.0, min(1.0, mz / norm)))
        self._mag_norm = self._ref_norm = self._cand_norm = norm
        self._mag_dip = self._ref_dip = self._cand_dip = self._t(dip)
        self._undisturbed_time = self._t(self.params.mag_min_undisturbed_s)
        if not self._mag_started:
            self._rest_mag = list(m)
        self._mag_started = True

    def update_batch(self, gyr, acc, mag, dt) -> np.ndarray:
        """All samples in order (the same code as :meth:`update`).

        Parameters
        ----------
        gyr, acc : array_like of shape (N, 3), rad/s and m/s^2
        mag : array_like of shape (N, 3), uT, or None (6-D: heading from the gyroscope only)
        dt : float or array_like of shape (N,), s per sample

        Returns
        -------
        ndarray of shape (N, 4), w x y z, sensor to ENU.
        """
        gyr, acc, mag, dt = _as_batch(gyr, acc, mag, dt)
        out = np.empty((len(gyr), 4))
        for i in range(len(gyr)):
            out[i] = self.update(gyr[i], acc[i], None if mag is None else mag[i], dt[i])
        return out
