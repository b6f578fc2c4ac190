"""A complementary orientation filter with gyroscope-bias estimation and a gated magnetometer heading.

Rebuilds and extends the tracker's orientation filter (thesis 4.5, 5.2.3, evaluated in 6.2.3).

The orientation of the tracker's IMU from gyroscope (rad/s), accelerometer (m/s^2) and
magnetometer (uT) samples, as a quaternion (w, x, y, z) from the sensor frame to
East-North-Up; the thesis' filter, :class:`vreelab.inertial.MahonyFilter`, is the baseline.
It follows the ideas published for VQF (D. Laidig, T. Seel, "VQF: Highly accurate IMU
orientation estimation with bias estimation and magnetic disturbance rejection", Information
Fusion 91, 2023) and x-io's Fusion library (initialisation, rejection, recovery): the
accelerometer is low-pass filtered in the almost inertial frame of the strapdown integration,
so that accelerations average out before they tilt the estimate (every sample, however large:
a translation averages out only over all of its samples); heading follows the
magnetometer slowly and only while the field's norm and dip agree with a learned reference
(the gate); the gyroscope bias is learned at rest and, more slowly, from the corrections in
motion; the first accelerometer/magnetometer samples give the start; every sample carries its
own time step. The code is vreelab's own.

It runs per sample (``update(gyr, acc, mag, dt)``) and over arrays (``update_batch``) on the
same compiled step (:mod:`vreelab.inertial._complementary_kernel`, numba), so both give the same
numbers bit for bit and a batch runs at compiled speed. The step's arithmetic is scalar (no
allocation, a few floats of state) so that it translates line by line to the tracker's C
firmware (``firmware/vreetracker/vree_fusion.c``), and it runs in ``float32``
(``dtype="float32"``) so that the firmware can be checked against it by shared test vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _complementary_kernel as _kernel
from ._sample import as_batch, check_dtype, check_dtype_state, positive_dt

GRAVITY = 9.80665  # m/s^2, standard gravity

#: Reasons for which :class:`ComplementaryFilter` skips (part of) a sample.
#: ``gyr_saturated`` and ``acc_saturated`` count samples with an axis at or beyond full scale,
#: which are still used (as clipped values); every other reason counts what was left out.
SKIP_REASONS = ("dt_invalid", "dt_jump", "gyr_invalid", "gyr_saturated", "acc_invalid",
                "acc_saturated", "mag_invalid", "mag_saturated", "mag_disturbed", "q_nonfinite")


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
    # Sample checks. Every accelerometer sample enters the inertial-frame low-pass, however large:
    # a translation's acceleration averages to zero only over all of its samples (leaving out the
    # large ones, or those with a clipped axis, biases the average and tilts the estimate; as
    # VQF, which uses every sample). A gyroscope or accelerometer axis at full scale is counted
    # and used as reported: a clipped value is the best reading of a real motion (and a sensor
    # with a larger range than assumed here reports true values beyond it). A magnetometer at full
    # scale is a magnet at the sensor, not the Earth's field: left out.
    # A gyroscope or accelerometer reading beyond this multiple of its full scale is clipped to it:
    # up to it, a sensor with a larger range than assumed (BROAD's recordings reach 10.7 g, beyond
    # the tracker's 8 g); far beyond it, a fault, whose weight in the low-passes the clip bounds.
    range_margin: float = 2.0
    max_dt_s: float = 0.1  # a larger step is a time jump: no integration over it
    gyr_range_rad_s: float = math.radians(2000.0)  # FXAS21002C full scale (datasheet Table 1)
    acc_range_m_s2: float = 8.0 * GRAVITY  # FXOS8700CQ set to +-8 g (datasheet Table 1)
    mag_range_ut: float = 1200.0  # FXOS8700CQ magnetometer full scale (datasheet Table 1)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ComplementaryParameters.{name}: expected a finite positive number, "
                                 f"got {value!r}")


# The state of ComplementaryFilter by name and kind: slot (and size) in the kernel's arrays.
_STATE_VECTORS = {"q": (_kernel.S_Q, 4), "bias": (_kernel.S_BIAS, 3), "u": (_kernel.S_U, 3),
                  "y": (_kernel.S_Y, 3), "rest_gyr": (_kernel.S_RG, 3), "rest_acc": (_kernel.S_RA, 3),
                  "rest_mag": (_kernel.S_RM, 3)}
_STATE_SCALARS = {"rest_time": _kernel.S_REST_TIME, "since_rest": _kernel.S_SINCE_REST,
                  "mag_norm": _kernel.S_MAG_NORM, "mag_dip": _kernel.S_MAG_DIP,
                  "ref_norm": _kernel.S_REF_NORM, "ref_dip": _kernel.S_REF_DIP,
                  "cand_norm": _kernel.S_CAND_NORM, "cand_dip": _kernel.S_CAND_DIP,
                  "cand_time": _kernel.S_CAND_TIME, "undisturbed_time": _kernel.S_UNDISTURBED,
                  "disturbed_time": _kernel.S_DISTURBED}
_STATE_COUNTS = {"rest_count": _kernel.N_REST_COUNT, "mag_count": _kernel.N_MAG_COUNT,
                 "acc_count": _kernel.N_ACC_COUNT}
_STATE_FLAGS = {"started": _kernel.N_STARTED, "restarted": _kernel.N_RESTARTED,
                "still_since_start": _kernel.N_STILL_SINCE_START, "gyr_started": _kernel.N_GYR_STARTED,
                "mag_started": _kernel.N_MAG_STARTED}


class ComplementaryFilter:
    """A complementary filter: gyroscope strapdown, a bias estimate and slow, disturbance-aware corrections.

    Per sample:

    1. checks: the time step (non-positive or non-finite: sample skipped;
       above ``max_dt_s``: no integration over the gap), each sensor's values
       (non-finite: that sensor is left out; a gyroscope or accelerometer axis at
       full scale is counted and used as reported, clipped only beyond
       ``range_margin`` times the full scale; a magnetometer at full scale is
       left out); a sample whose arithmetic overflows leaves the state as it was
       (counted as ``q_nonfinite``);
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
       bias estimate in motion; every sample is used, however large its
       acceleration (a translation averages out only over all of its samples);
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
        a sample) not used, and of saturated gyroscope and accelerometer
        samples (used).
    """

    def __init__(self, params: ComplementaryParameters | None = None, dtype: str = "float64"):
        self.params = ComplementaryParameters() if params is None else params
        self.dtype = dtype
        check_dtype(dtype)
        self._t_array = np.dtype(dtype)
        self._c, self._c64 = _kernel.constants(self.params, self._t_array)
        # Buffers of one sample for update(): gyr, acc, mag rows, which are given, dt, the output.
        self._row = np.zeros((3, 1, 3))
        self._present = np.zeros((1, 3), bool)
        self._dt = np.zeros(1)
        self._out = np.zeros((1, 4))
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next valid sample starts the filter again."""
        self._s, self._n = _kernel.initial_state(self._t_array)
        self._previous = np.empty_like(self._s)

    # ------------------------------------------------------------ saved state
    def state(self) -> dict:
        """The filter's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``dtype``; ``q`` (4,) sensor to ENU, ``bias`` (3,) rad/s, the low-pass, rest and
            magnetic-reference states of the steps of :meth:`update` (floats in the filter's
            arithmetic, exactly), their counters and flags, and ``skipped`` (per reason).
        """
        s, n = self._s, self._n
        out = {"dtype": self.dtype}
        out.update({name: [float(v) for v in s[i:i + size]] for name, (i, size) in _STATE_VECTORS.items()})
        out.update({name: float(s[i]) for name, i in _STATE_SCALARS.items()})
        out.update({name: int(n[i]) for name, i in _STATE_COUNTS.items()})
        out.update({name: bool(n[i]) for name, i in _STATE_FLAGS.items()})
        out["skipped"] = self.skipped
        return out

    def from_state(self, state: dict) -> ComplementaryFilter:
        """Continue from a state of :meth:`state` (of a filter with the same dtype); returns self.

        The parameters stay this filter's own, so ``ComplementaryFilter(params).from_state(saved)``
        continues exactly where the saved filter stopped.
        """
        check_dtype_state(state, "ComplementaryFilter", self.dtype,
                          (*_STATE_VECTORS, *_STATE_SCALARS, *_STATE_COUNTS, *_STATE_FLAGS, "skipped"))
        s, n = _kernel.initial_state(self._t_array)
        for name, (i, size) in _STATE_VECTORS.items():
            values = np.asarray(state[name], float)
            if values.shape != (size,):
                raise ValueError(f"state: {name}: expected {size} numbers, got shape {values.shape}")
            s[i:i + size] = values
        for name, i in _STATE_SCALARS.items():
            s[i] = float(state[name])
        for name, i in _STATE_COUNTS.items():
            n[i] = int(state[name])
        for name, i in _STATE_FLAGS.items():
            n[i] = int(bool(state[name]))
        for reason, count in state["skipped"].items():
            if reason in SKIP_REASONS:
                n[_kernel.N_SKIP + SKIP_REASONS.index(reason)] = int(count)
        self._s, self._n = s, n
        return self

    # ------------------------------------------------------------ state
    @property
    def skipped(self) -> dict:
        """Count per reason of :data:`SKIP_REASONS` (a new dict: the counts at this moment)."""
        return {reason: int(self._n[_kernel.N_SKIP + k]) for k, reason in enumerate(SKIP_REASONS)}

    @property
    def quaternion(self) -> np.ndarray:
        """Current orientation (4,), w x y z, sensor to ENU (unit, w >= 0)."""
        q = self._s[_kernel.S_Q:_kernel.S_Q + 4].astype(float)
        return -q if q[0] < 0 else q

    @property
    def bias(self) -> np.ndarray:
        """Current gyroscope bias estimate (3,), rad/s, sensor frame."""
        return self._s[_kernel.S_BIAS:_kernel.S_BIAS + 3].astype(float)

    @property
    def used_accelerometer(self) -> bool:
        """True once a valid accelerometer sample has started the filter."""
        return bool(self._n[_kernel.N_STARTED])

    @property
    def at_rest(self) -> bool:
        return float(self._s[_kernel.S_REST_TIME]) >= self.params.rest_min_s

    @property
    def magnetic_disturbance(self) -> bool:
        """True while the field disagrees with the reference (heading corrections paused)."""
        return float(self._s[_kernel.S_UNDISTURBED]) < self.params.mag_min_undisturbed_s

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
        rows = self._row
        present = self._present
        for k, (value, invalid) in enumerate(((gyr, "gyr_invalid"), (acc, "acc_invalid"),
                                              (mag, "mag_invalid"))):
            present[0, k] = value is not None
            if value is None:
                continue
            try:
                x, y, z = (float(v) for v in value)
            except (TypeError, ValueError):
                self._n[_kernel.N_SKIP + SKIP_REASONS.index(invalid)] += 1
                present[0, k] = False
                continue
            rows[k, 0, 0], rows[k, 0, 1], rows[k, 0, 2] = x, y, z
        step = positive_dt(dt)
        self._dt[0] = math.nan if step is None else step
        _kernel.run(self._s, self._n, self._c, self._c64, rows[0], rows[1], rows[2], present, self._dt,
                    self._out)
        return self._out[0].copy()

    def update_batch(self, gyr, acc, mag, dt) -> np.ndarray:
        """All samples in order, compiled: the same step as :meth:`update`, the same numbers.

        Parameters
        ----------
        gyr, acc : array_like of shape (N, 3), rad/s and m/s^2
        mag : array_like of shape (N, 3), uT, or None (6-D: heading from the gyroscope only)
        dt : float or array_like of shape (N,), s per sample

        Returns
        -------
        ndarray of shape (N, 4), w x y z, sensor to ENU.
        """
        gyr, acc, mag, dt = as_batch(gyr, acc, mag, dt)
        present = np.ones((len(gyr), 3), bool)
        if mag is None:
            mag = np.zeros_like(gyr)
            present[:, 2] = False
        out = np.empty((len(gyr), 4))
        contiguous = np.ascontiguousarray
        _kernel.run(self._s, self._n, self._c, self._c64, contiguous(gyr), contiguous(acc), contiguous(mag),
                    present, contiguous(dt), out)
        return out
