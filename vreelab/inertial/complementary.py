"""A complementary orientation filter with gyroscope-bias estimation and a gated magnetometer heading.

Rebuilds and extends the tracker's orientation filter (thesis 4.5, 5.2.3, evaluated in 6.2.3).

The orientation of the tracker's IMU from gyroscope (rad/s), accelerometer (m/s^2) and
magnetometer (uT) samples, as a quaternion (w, x, y, z) from the sensor frame to
East-North-Up; the thesis' filter, :class:`vreelab.inertial.MahonyFilter`, is the baseline.
It follows the ideas published for VQF (D. Laidig, T. Seel, "VQF: Highly accurate IMU
orientation estimation with bias estimation and magnetic disturbance rejection", Information
Fusion 91, 2023) and x-io's Fusion library (initialisation, rejection, recovery): the
accelerometer is low-pass filtered in the almost inertial frame of the strapdown integration,
so that accelerations average out before they tilt the estimate; heading follows the
magnetometer slowly and only while the field's norm and dip agree with a learned reference
(the gate); the gyroscope bias is learned at rest and, more slowly, from the corrections in
motion; the first accelerometer/magnetometer samples give the start; every sample carries its
own time step. The code is vreelab's own.

It runs per sample (``update(gyr, acc, mag, dt)``) and over arrays (``update_batch``) on the
same code. The per-sample arithmetic is scalar (no arrays, no allocation, a few floats of
state) so that it translates line by line to the tracker's C firmware
(``firmware/vreetracker/vree_fusion.c``), and it runs in ``float32`` (``dtype="float32"``) so
that the firmware can be checked against it by shared test vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._sample import MIN_NORM_SQ, check_dtype, check_dtype_state, positive_dt, run_batch

GRAVITY = 9.80665  # m/s^2, standard gravity
_SQRT2 = math.sqrt(2.0)

#: Reasons for which :class:`ComplementaryFilter` skips (part of) a sample.
SKIP_REASONS = ("dt_invalid", "dt_jump", "gyr_invalid", "gyr_saturated", "acc_invalid",
                "acc_saturated", "acc_rejected", "mag_invalid", "mag_saturated", "mag_disturbed",
                "q_nonfinite")


@dataclass(frozen=True)
class ComplementaryParameters:
    """Parameters of :class:`ComplementaryFilter` (units in the names; sources in the comments).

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
    # Not tighter: a 2 g threshold rejects the real accelerations of BROAD's fast-translation
    # trial and raises its error; the inertial-frame low-pass averages such accelerations out,
    # so only shocks far beyond them are rejected.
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
    # Heading gain at rest relative to 1 / tau_mag_s. 1: as in motion (VQF's time constant). A
    # smaller factor lowers the rest jitter about z but raises the error against BROAD's reference
    # during rest: the heading then follows the magnetometer that much slower at rest.
    mag_rest_factor: float = 1.0
    # Sample checks
    max_dt_s: float = 0.1  # a larger step is a time jump: no integration over it
    gyr_range_rad_s: float = math.radians(2000.0)  # FXAS21002C full scale (datasheet Table 1)
    acc_range_m_s2: float = 8.0 * GRAVITY  # FXOS8700CQ set to +-8 g (datasheet Table 1)
    mag_range_ut: float = 1200.0  # FXOS8700CQ magnetometer full scale (datasheet Table 1)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ComplementaryParameters.{name}: expected a finite positive number, "
                                 f"got {value!r}")


# The state of ComplementaryFilter (the attributes of reset() without their underscore), by kind.
_STATE_VECTORS = ("q", "bias", "u", "y", "rest_gyr", "rest_acc", "rest_mag")
_STATE_SCALARS = ("rest_time", "since_rest", "mag_norm", "mag_dip", "ref_norm", "ref_dip", "cand_norm",
                  "cand_dip", "cand_time", "undisturbed_time", "disturbed_time")
_STATE_COUNTS = ("rest_count", "mag_count", "acc_count")
_STATE_FLAGS = ("started", "restarted", "still_since_start", "gyr_started", "mag_started")


class ComplementaryFilter:
    """A complementary filter: gyroscope strapdown, a bias estimate and slow, disturbance-aware corrections.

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
    orientation (:func:`vreelab.rotations.orientation_from_vectors`).

    Parameters
    ----------
    params : ComplementaryParameters, optional
        Default: the defaults of :class:`ComplementaryParameters`.
    dtype : "float64" or "float32", the arithmetic of the per-sample maths

    Attributes
    ----------
    skipped : dict
        Count per reason in :data:`SKIP_REASONS` of samples (or a sensor of
        a sample) not used.
    """

    def __init__(self, params: ComplementaryParameters | None = None, dtype: str = "float64"):
        self.params = ComplementaryParameters() if params is None else params
        self.dtype = dtype
        self._t = check_dtype(dtype)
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

    def state(self) -> dict:
        """The filter's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``dtype``; ``q`` (4,) sensor to ENU, ``bias`` (3,) rad/s, the low-pass, rest and
            magnetic-reference states of the steps of :meth:`update` (floats in the filter's
            arithmetic, exactly), their counters and flags, and ``skipped`` (per reason).
        """
        out = {"dtype": self.dtype}
        out.update({name: [float(v) for v in getattr(self, "_" + name)] for name in _STATE_VECTORS})
        out.update({name: float(getattr(self, "_" + name)) for name in _STATE_SCALARS})
        out.update({name: int(getattr(self, "_" + name)) for name in _STATE_COUNTS})
        out.update({name: bool(getattr(self, "_" + name)) for name in _STATE_FLAGS})
        out["skipped"] = {k: int(v) for k, v in self.skipped.items()}
        return out

    def from_state(self, state: dict) -> ComplementaryFilter:
        """Continue from a state of :meth:`state` (of a filter with the same dtype); returns self.

        The parameters stay this filter's own, so ``ComplementaryFilter(params).from_state(saved)``
        continues exactly where the saved filter stopped.
        """
        check_dtype_state(state, "ComplementaryFilter", self.dtype,
                    (*_STATE_VECTORS, *_STATE_SCALARS, *_STATE_COUNTS, *_STATE_FLAGS, "skipped"))
        t = self._t
        for name in _STATE_VECTORS:
            setattr(self, "_" + name, [t(v) for v in state[name]])
        for name in _STATE_SCALARS:
            setattr(self, "_" + name, t(state[name]))
        for name in _STATE_COUNTS:
            setattr(self, "_" + name, int(state[name]))
        for name in _STATE_FLAGS:
            setattr(self, "_" + name, bool(state[name]))
        self.skipped = dict.fromkeys(SKIP_REASONS, 0)
        self.skipped.update({k: int(v) for k, v in state["skipped"].items()})
        return self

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
        """Scalar TRIAD in the filter's arithmetic (as :func:`vreelab.rotations.orientation_from_vectors`)."""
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
        dt_value = positive_dt(dt)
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
        return run_batch(self.update, gyr, acc, mag, dt)
