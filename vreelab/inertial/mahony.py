"""The thesis' orientation filter: Mahony's complementary filter as in Adafruit's AHRS library.

Rebuilds the tracker's filter of thesis 4.5 and 5.2.3 (evaluated in 6.2.3).

Mahony's nonlinear complementary filter (R. Mahony, T. Hamel, J.-M. Pflimlin, "Nonlinear
Complementary Filters on the Special Orthogonal Group", IEEE TAC 53(5), 2008) as the thesis ran
it on the tracker: Adafruit's ``Adafruit_AHRS_Mahony`` (Kp 0.5, Ki 0, start at the identity),
kept as the baseline of :class:`vreelab.inertial.ComplementaryFilter`. The output is a
quaternion (w, x, y, z) from the sensor frame to East-North-Up.

It runs per sample (``update(gyr, acc, mag, dt)``) and over arrays (``update_batch``) on the
same code, in scalar arithmetic that translates line by line to the tracker's C firmware, in
``float64`` or ``float32`` (``dtype="float32"``, the firmware's arithmetic, checked against it
by the shared test vectors).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..rotations import orientation_from_vectors
from ._sample import MIN_NORM_SQ, check_dtype, check_dtype_state, positive_dt, run_batch

#: Reasons :class:`MahonyFilter` counts in its ``skipped``.
MAHONY_SKIP_REASONS = ("dt_invalid", "gyr_invalid", "acc_invalid", "mag_invalid", "q_nonfinite")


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
    params : MahonyParameters, optional
        Default: the library's configuration.
    dtype : "float64" or "float32", the arithmetic of the per-sample maths

    Attributes
    ----------
    skipped : collections.Counter
        Count per reason in :data:`MAHONY_SKIP_REASONS` of samples (or a sensor of one) not used.
    """

    def __init__(self, params: MahonyParameters | None = None, dtype: str = "float64"):
        self.params = MahonyParameters() if params is None else params
        self.dtype = dtype
        self._t = check_dtype(dtype)
        self.reset()

    def reset(self) -> None:
        """Forget the state: back to the start (the identity, or waiting for the first sample)."""
        t = self._t
        self._q = [t(1.0), t(0.0), t(0.0), t(0.0)]  # sensor to NWU
        self._integral = [t(0.0), t(0.0), t(0.0)]
        self._started = self.params.start == "identity"
        self.skipped = Counter(dict.fromkeys(MAHONY_SKIP_REASONS, 0))
        self._acc_used = 0  # accelerometer samples used (start or correction)

    def state(self) -> dict:
        """The filter's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``dtype``, ``q`` (4,) sensor to North-West-Up (the library's frame), ``integral``
            (3,) rad/s, ``started``, ``acc_used``, ``skipped`` (per reason).
        """
        return {"dtype": self.dtype, "q": [float(v) for v in self._q],
                "integral": [float(v) for v in self._integral], "started": bool(self._started),
                "acc_used": int(self._acc_used), "skipped": {k: int(v) for k, v in self.skipped.items()}}

    def from_state(self, state: dict) -> MahonyFilter:
        """Continue from a state of :meth:`state` (of a filter with the same dtype); returns self.

        The parameters stay this filter's own, so ``MahonyFilter(params).from_state(saved)``
        continues exactly where the saved filter stopped.
        """
        keys = ("q", "integral", "started", "acc_used", "skipped")
        check_dtype_state(state, "MahonyFilter", self.dtype, keys)
        t = self._t
        self._q = [t(v) for v in state["q"]]
        self._integral = [t(v) for v in state["integral"]]
        self._started = bool(state["started"])
        self._acc_used = int(state["acc_used"])
        self.skipped = Counter(dict.fromkeys(MAHONY_SKIP_REASONS, 0))
        self.skipped.update({k: int(v) for k, v in state["skipped"].items()})
        return self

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
        dt_value = positive_dt(dt)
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
        """All samples in order through :meth:`update`: ``gyr``, ``acc`` (N, 3) rad/s and m/s^2,
        ``mag`` (N, 3) uT or None, ``dt`` s (a number or (N,)); returns (N, 4) w x y z, sensor to ENU.
        """
        return run_batch(self.update, gyr, acc, mag, dt)

