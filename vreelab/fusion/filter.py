"""The per-tracker error-state Kalman filter: IMU samples propagate, optical marker positions (or the
blobs behind them) correct.

Beyond the thesis, whose positions (optical, 60 Hz, interpolated) and orientations (IMU) travel as
separate streams (Fig. 4.2, 5.2.3) and whose positions are lost in the dead zone (6.4.1): as
the HTC Vive it compares with (thesis 2.2.3, 6.3.1), the pose continues from the IMU between
optical fixes, at the IMU's rate, with a reported, growing uncertainty.

The filter is the error-state Kalman filter of inertial navigation (J. Solà, "Quaternion
kinematics for the error-state Kalman filter", 2017, sections 5 and 6: local orientation
error, error reset); the code is vreelab's own.

Frames and units (DESIGN "Conventions"): world = the optical board frame (x right, y up, z out
of the wall), mm, s, rad; quaternions (w, x, y, z) sensor to world.

* Nominal state: ``p`` (3,) mm, the **IMU's** position in the world (the sensor frame's
  origin); ``v`` (3,) mm/s; ``q`` (4,) sensor to world; ``b_a`` (3,) mm/s^2, accelerometer bias;
  ``b_g`` (3,) rad/s, gyroscope bias (both in the sensor frame). The marker sits at
  ``p + R(q) r`` with the lever arm ``r`` (3,) mm in the sensor frame; every output is the
  marker's position (what the optical stream reports).
  ``r`` (3,) mm, the lever arm, is a state too: a given lever arm is held where its std is 0,
  estimated from the fixes where it is not (the marker and the IMU move apart as the tracker
  turns). So is ``g`` (3,) mm/s^2, gravity in the world: the alignment's, held where its tilt
  std is 0, else refined, as the tracker turns, from the fixes (a tilt of the world's vertical
  is a world-fixed acceleration, which no sensor-fixed accelerometer offset explains).
  And ``e`` s, the error of ``clock_offset_s``: the state at the filter's time t is the
  tracker's at the cameras' t + e, so a fix at the cameras' t sees the marker at ``p + R r - e
  v`` (online temporal calibration, as in M. Li and A. Mourikis, "Online temporal calibration
  for camera-IMU systems", IJRR 2014); held at 0 where its std is 0.
* Error state (21,): ``dp, dv, dtheta`` (local: ``q_true = q * exp(dtheta)``), ``db_a, db_g``,
  ``dr``, ``dpsi`` (2,) (gravity turned about two horizontal directions), ``de``; covariance
  ``P`` (21, 21) in those units.

Timing. The IMU's time plus ``clock_offset_s`` is the cameras' clock. Between two IMU samples
the readings are linearly interpolated and each interval is integrated with its midpoint
reading. An optical fix splits the interval it falls in: the state is propagated to the fix's
capture time, corrected there, then propagated on. A fix newer than the newest IMU sample waits
until the next sample covers its time (at most one IMU period; after ``max_dt_s`` without
IMU samples it is applied with the last reading held). A fix that arrives late (its time before
the newest IMU sample) rolls the filter back to the state kept at the IMU sample before it,
is applied at its time, and the later IMU samples and fixes are applied again: the result is
the same, to rounding, as if it had arrived on time. States and samples of the last
``history_s`` (at least) are kept for this; a fix older than that is dropped and counted.
Over an IMU gap longer than ``max_dt_s``, and for fixes applied with a held reading, the
covariance grows as for an unmeasured motion (``blind_acc_m_s2``, ``blind_rate_rad_s``).

Pixel observations (tight coupling). Instead of the optical tracker's fixes (its filter's estimates,
smoothed: their errors are correlated from one fix to the next, which the update takes for
independent), the filter can take the blobs themselves (:meth:`FusionFilter.correct_pixel`): the
marker's projection into the camera that saw it, ``project(camera, p + R r - e v)``, at the blob's
exposure time, linearised with the projection's Jacobian (px/mm) times the marker's; its noise is
the centroid's std per image axis plus the blob's image motion over the exposure time's jitter
(``pixel_time_std_s``). They are timed, late and gated (2 dof, ``pixel_rejected``) as the fixes
are. One view does not give a position: pixels neither start nor restart the filter, the fixes
do (``correct_all(..., restart_only=True)``: after ``gate_max_rejections`` pixels rejected in a
row, or as many fixes in a row outside the gate, the next fix restarts it). With pixels the
exposure times are the blobs' own, so the clock offset can be refined from them
(``clock_offset_std_s``); the fixes' timing errors would be taken for the offset's.

Outliers. A fix whose innovation fails a chi-square gate (3 dof, ``gate_false_rejection``) is
left out and counted; after ``gate_max_rejections`` in a row the next fix restarts the position
and velocity (a filter that lost the marker would otherwise refuse it forever).

Limits. At rest, tilt and accelerometer offset cannot be told apart (their sum is what the
accelerometer measures), and the heading follows the gyroscope: one marker's position says
nothing about it at rest, little in motion with a short lever arm. A heading reference with the
IMU samples (the tracker's own orientation filter, whose heading comes from the magnetometer:
``predict(..., heading_reference=q)``) holds it to the magnetometer's heading; without one it
drifts with the gyroscope's bias.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from .._state import check_state
from ..camera import Camera
from ..conventions import FLAGS, MEASURED, PREDICTED
from ..optical._filter_kernels import project_point
from ..rotations import (
    orientation_from_vectors,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    skew,
)
from . import _propagate_kernel as _kernel

GRAVITY_MM_S2 = 9806.65  # standard gravity, mm/s^2

#: ENU to the board frame when no alignment is given: up (ENU's z) is the board's y, north
#: (ENU's y) points into the wall (-z): the wall faces south, as the simulator's default.
ENU_TO_BOARD = quat_from_rotvec([-math.pi / 2, 0.0, 0.0])

#: Reasons for which :class:`FusionFilter` leaves out an IMU sample or an optical fix.
SKIP_REASONS = ("imu_invalid", "imu_out_of_order", "imu_gap", "fix_invalid", "fix_too_old",
                "fix_before_start", "fix_rejected", "restarts", "heading_invalid", "heading_rejected",
                "heading_restarts", "gravity_invalid", "pixel_invalid", "pixel_too_old", "pixel_before_start",
                "pixel_rejected", "pixel_behind_camera")

FLAG_MEASURED, FLAG_PREDICTED = FLAGS[MEASURED], FLAGS[PREDICTED]  # the Pose: stream's flags
#: The error state's size: position, velocity, orientation, the two biases, the lever arm, the
#: gravity's tilt, the clock offset's error.
N_ERROR = 21

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class FusionParameters:
    """Parameters of :class:`FusionFilter` (units in the names; sources in the comments).

    The noise densities and bias figures are the tracker's sensors
    (:class:`vreelab.sim.params.ImuModel`, from the FXAS21002C and FXOS8700CQ data sheets).
    """

    # FXAS21002C p. 1: 25 mdps/sqrt(Hz). Used as a one-sided density (variance density^2 * dt per
    # step), twice the variance of white noise over the Nyquist band: a margin for the model.
    gyr_noise_density: float = 0.025 * _DEG  # rad/s/sqrt(Hz)
    # FXOS8700CQ section 2: 126 ug/sqrt(Hz).
    acc_noise_density: float = 126e-6 * 9.80665  # m/s^2/sqrt(Hz)
    gyr_bias_walk: float = 0.005 * _DEG  # rad/s/sqrt(s), as ImuModel (assumed; no figure given)
    # The accelerometer's offset drifts with temperature; no figure given: assumed, small enough that
    # a learned bias holds through a gap, large enough that it follows a slow drift.
    acc_bias_walk: float = 1e-3  # m/s^2/sqrt(s)
    # Initial bias std: ImuModel's uniform spreads (+-3.1 dps, FXAS21002C Table 2; +-0.02 g,
    # assumed) as standard deviations (half-width / sqrt(3)).
    gyr_bias_std: float = 50 * 0.0625 * _DEG / math.sqrt(3.0)  # rad/s
    acc_bias_std: float = 0.02 * 9.80665 / math.sqrt(3.0)  # m/s^2
    # Start: the velocity of a hand at the first fix (about 1 m/s while climbing, assumed) and the
    # orientation's std (a tilt from averaged accelerometer samples, or a given orientation).
    velocity_std_mm_s: float = 1000.0
    orientation_std_rad: float = 5.0 * _DEG
    init_window_s: float = 0.5  # accelerometer samples averaged for the starting tilt
    # Late fixes: the cameras' latency is tens of ms (thesis 6.3.1); keep 1 s of states.
    history_s: float = 1.0
    # Mahalanobis gate on the 3-D innovation: chi-square with 3 dof at this false-rejection rate
    # (1e-3: 16.27); 0 switches the gate off.
    gate_false_rejection: float = 1e-3
    # After this many fixes rejected in a row the filter restarts its position from the next fix
    # (a filter that has lost the marker would otherwise reject it forever).
    gate_max_rejections: int = 10
    # Flag 'M' while a fix was accepted within this long before the pose: one frame of the 30 fps
    # cameras (thesis 5.1.1) for fixes that come on time (the live loop's come later: its stage
    # widens this by the optical stream's delay).
    measured_within_s: float = 1.0 / 30.0
    max_dt_s: float = 0.1  # a longer step between IMU samples is a gap (counted, still integrated)
    # Over an IMU gap (and for fixes applied with the last reading held) the motion is not measured:
    # the covariance grows as for an unknown acceleration and rotation rate of about these stds (a
    # climber's hand: about 1 g and 1 turn/s, assumed).
    blind_acc_m_s2: float = 10.0
    blind_rate_rad_s: float = 6.0
    # A heading reference (the tracker's own orientation filter, its heading from the magnetometer):
    # the earth's horizontal field is about 20 uT (mid-latitudes); a residual of 1-2 uT after the
    # magnetometer calibration, or from electronics nearby (thesis 6.2.3), turns the heading by
    # atan(1.5 / 20), about 4 deg: 5 deg, assumed.
    heading_std_rad: float = 5.0 * _DEG
    # A lever arm not measured (the alignment could not determine it): the marker sits on the
    # tracker's housing, within a few cm of the IMU board in any direction (assumed); the fixes
    # estimate it as the tracker turns.
    lever_arm_prior_std_mm: float = 30.0
    # The world's vertical from an alignment on the tracker's own orientations inherits their tilt
    # errors in motion (the complementary filter: 1-3 degrees RMS on the simulated climber's
    # trackers, tests/test_live.py's figures), so a live self-alignment's tilt is given this std
    # about each horizontal axis and refined (assumed: a few degrees).
    gravity_tilt_prior_std_rad: float = 3.0 * _DEG
    # A pixel observation's exposure time is known to within this: a webcam frame's time is its host
    # timestamp less a known delay, and the timestamp's delivery jitter (USB, driver) stays in it
    # (the simulator: |N(0, 2 ms)| on every frame, vreelab.sim.params.Timing, assumed). A half-normal's
    # std is sqrt(1 - 2/pi) of its scale: 1.2 ms (its mean, 1.6 ms, is a constant delay, the clock
    # offset's). A time error moves the blob along its image motion: J v dt.
    pixel_time_std_s: float = 0.002 * math.sqrt(1.0 - 2.0 / math.pi)
    # The std the live stage gives its filter's clock offset (0: held). Fixes are smoothed estimates
    # whose timing errors the offset would take on, so with fixes it is held; a blob's time is its
    # exposure's, so with pixels it is refined from the alignment's, which the stage accepts with a
    # std of up to 5 ms (vreelab.live.fusion.ACCEPT_OFFSET_STD_S) and whose std can understate its
    # error (an alignment on the optical filter's outputs: 0.7 ms reported, 5.5 ms off on a simulated
    # hand): 5 ms, that acceptance bound.
    clock_offset_prior_std_s: float = 0.0

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if name == "gate_false_rejection":
                ok = isinstance(value, int | float) and math.isfinite(value) and 0.0 <= value < 1.0
                expected = "a number in [0, 1)"
            elif name == "clock_offset_prior_std_s":
                ok = isinstance(value, int | float) and not isinstance(value, bool) \
                    and math.isfinite(value) and value >= 0
                expected = "a finite number >= 0"
            elif name == "gate_max_rejections":
                ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
                expected = "an integer >= 1"
            else:
                ok = isinstance(value, int | float) and not isinstance(value, bool) \
                    and math.isfinite(value) and value > 0
                expected = "a finite positive number"
            if not ok:
                raise ValueError(f"FusionParameters.{name}: expected {expected}, got {value!r}")


@dataclass(frozen=True)
class FusedPose:
    """The fused pose of one tracker at time ``t``.

    Attributes
    ----------
    t : float, s (cameras' clock)
    position : ndarray (3,), mm, the marker's position in the world
    quaternion : ndarray (4,), w x y z, sensor to world
    position_std : ndarray (3,), mm, per-axis standard deviation of ``position`` (from P)
    flag : str, 'M' if a fix corrected the state within the last camera period, else 'P'
    since_fix_s : float, s, since the last fix that corrected the state (inf: none)
    """

    t: float
    position: np.ndarray
    quaternion: np.ndarray
    position_std: np.ndarray
    flag: str
    since_fix_s: float = 0.0


_quat_matrix = _kernel.quat_matrix  # rotation matrix (3, 3) of one unit quaternion (4,)
_quat_step = _kernel.quat_step  # q * exp(phi), unit, w >= 0
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _inject(x, dx, P):
    """Add the error-state correction dx (18,) to the nominal state x, with the corrected covariance
    P, and reset the error (Solà 2017, eq. 287: the orientation error's frame moves with it)."""
    x.p = x.p + dx[0:3]
    x.v = x.v + dx[3:6]
    x.q = _quat_step(x.q, dx[6:9])
    x.b_a = x.b_a + dx[9:12]
    x.b_g = x.b_g + dx[12:15]
    x.r = x.r + dx[15:18]
    x.e = x.e + float(dx[20])
    if dx[18] != 0.0 or dx[19] != 0.0:  # (zero where the tilt is held)
        x.g = _quat_matrix(_quat_step(_IDENTITY, _tilt_basis(x.g) @ dx[18:20])) @ x.g
    G = np.eye(N_ERROR)
    G[6:9, 6:9] = np.eye(3) - skew(0.5 * dx[6:9])
    x.P = G @ P @ G.T
    x.P = 0.5 * (x.P + x.P.T)


def _marker(x, R):
    """The marker's position (3,) at the cameras' time of state x: the IMU plus the turned lever arm,
    moved back by the clock offset's error e (the state at the filter's time t is the tracker's at
    the cameras' t + e, so the cameras' t is the state's t - e)."""
    return x.p + R @ x.r - x.e * x.v


def _tilt_basis(g):
    """Two horizontal unit vectors (3, 2), at right angles to gravity ``g`` (3,) and each other.

    (Written out in scalars: it runs at every IMU sample, where ``np.cross`` on one vector costs
    more than the compiled propagation itself.)"""
    gx, gy, gz = float(g[0]), float(g[1]), float(g[2])
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    ux, uy, uz = gx / n, gy / n, gz / n
    if abs(ux) < 0.9:  # e1 = u x (1, 0, 0)
        ax, ay, az = 0.0, uz, -uy
    else:  # e1 = u x (0, 0, 1)
        ax, ay, az = uy, -ux, 0.0
    m = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / m, ay / m, az / m
    # e2 = u x e1
    return np.array([[ax, uy * az - uz * ay], [ay, uz * ax - ux * az], [az, ux * ay - uy * ax]])


def _vector(value, size):
    """A finite float vector of ``size`` or None."""
    try:
        x = np.asarray(value, float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if x.shape != (size,) or not np.all(np.isfinite(x)):
        return None
    return x


class _Nominal:
    """The nominal state and its covariance at time t (a small mutable record, copied by value)."""

    __slots__ = ("P", "b_a", "b_g", "e", "g", "heading_rejected_row", "p", "q", "r", "rejected_row",
                 "restart_rejected_row", "t", "v")

    def __init__(self, t, p, v, q, b_a, b_g, r, g, e, P, rejected_row=0, heading_rejected_row=0,
                 restart_rejected_row=0):
        self.e = e
        self.t, self.p, self.v, self.q, self.b_a, self.b_g, self.r, self.g = t, p, v, q, b_a, b_g, r, g
        self.P = P
        self.rejected_row = rejected_row  # fixes rejected by the gate in a row (rolled back with the state)
        self.heading_rejected_row = heading_rejected_row  # heading references, likewise
        self.restart_rejected_row = restart_rejected_row  # restart-only fixes outside the gate, likewise

    def copy(self):
        return _Nominal(self.t, self.p.copy(), self.v.copy(), self.q.copy(), self.b_a.copy(),
                        self.b_g.copy(), self.r.copy(), self.g.copy(), self.e, self.P.copy(),
                        self.rejected_row, self.heading_rejected_row, self.restart_rejected_row)


class FusionFilter:
    """Error-state Kalman filter of one tracker: IMU propagation, optical marker corrections.

    Start: the first valid fix starts the filter at its capture time. The orientation is
    ``initial_orientation`` if given, else the tilt from the mean of the accelerometer samples
    of the ``init_window_s`` before the fix (the heading is then arbitrary: the sensor's x axis
    projected, as :func:`vreelab.rotations.orientation_from_vectors` without a magnetometer, with
    ``orientation_std_rad`` on every axis; a lever arm makes heading observable only in motion).
    The IMU position is the fix minus the turned lever arm, the velocity and biases zero, with
    the fix's std, ``velocity_std_mm_s`` and the bias stds as the covariance.

    Parameters
    ----------
    params : FusionParameters, optional
    enu_to_world : array_like (4,), optional
        Rotation from ENU to the world frame (alignment); it sets the world's gravity
        ``R (0, 0, -g)``. Default :data:`ENU_TO_BOARD` (gravity (0, -9806.65, 0) mm/s^2).
    lever_arm_mm : array_like (3,), mm, the marker in the sensor frame (default 0)
    lever_arm_std_mm : float, mm, its standard deviation per axis: 0 (default) holds it as given;
        more lets the fixes estimate it (a tracker's unknown lever arm: ``lever_arm_prior_std_mm``)
    gravity_tilt_std_rad : float, rad, the standard deviation of the world's vertical that
        ``enu_to_world`` gives, about each horizontal axis: 0 (default) holds it; more lets the
        fixes refine it (an alignment's tilt error)
    clock_offset_std_s : float, s, the standard deviation of ``clock_offset_s``: 0 (default)
        holds it; more lets the fixes refine it (an alignment's offset error)
    clock_offset_s : float, s, added to the IMU's timestamps to reach the cameras' clock
    initial_orientation : array_like (4,), optional, sensor to world at the start

    Attributes
    ----------
    skipped : dict, count per reason of :data:`SKIP_REASONS`
    """

    def __init__(self, params: FusionParameters | None = None, *, enu_to_world=None, lever_arm_mm=(0, 0, 0),
                 lever_arm_std_mm: float = 0.0, gravity_tilt_std_rad: float = 0.0,
                 clock_offset_std_s: float = 0.0,
                 clock_offset_s: float = 0.0, initial_orientation=None):
        self.params = FusionParameters() if params is None else params
        if not isinstance(self.params, FusionParameters):
            raise ValueError(f"params: expected FusionParameters, got {type(self.params).__name__}")
        q = ENU_TO_BOARD if enu_to_world is None else _vector(enu_to_world, 4)
        if q is None or abs(np.linalg.norm(q) - 1.0) > 1e-6:
            raise ValueError(f"enu_to_world: expected a unit quaternion (w, x, y, z), got {enu_to_world!r}")
        self.enu_to_world = quat_normalize(q)
        self.gravity = quat_rotate(self.enu_to_world, [0.0, 0.0, -GRAVITY_MM_S2])
        self.lever_arm = _vector(lever_arm_mm, 3)
        if self.lever_arm is None:
            raise ValueError(f"lever_arm_mm: expected 3 finite numbers (mm), got {lever_arm_mm!r}")
        if isinstance(lever_arm_std_mm, bool) or not isinstance(lever_arm_std_mm, int | float) \
                or not math.isfinite(lever_arm_std_mm) or lever_arm_std_mm < 0:
            raise ValueError(f"lever_arm_std_mm: expected a finite number >= 0 (mm), "
                             f"got {lever_arm_std_mm!r}")
        self.lever_arm_std_mm = float(lever_arm_std_mm)
        if isinstance(gravity_tilt_std_rad, bool) or not isinstance(gravity_tilt_std_rad, int | float) \
                or not math.isfinite(gravity_tilt_std_rad) or gravity_tilt_std_rad < 0:
            raise ValueError(f"gravity_tilt_std_rad: expected a finite number >= 0 (rad), "
                             f"got {gravity_tilt_std_rad!r}")
        self.gravity_tilt_std_rad = float(gravity_tilt_std_rad)
        if isinstance(clock_offset_std_s, bool) or not isinstance(clock_offset_std_s, int | float) \
                or not math.isfinite(clock_offset_std_s) or clock_offset_std_s < 0:
            raise ValueError(f"clock_offset_std_s: expected a finite number >= 0 (s), "
                             f"got {clock_offset_std_s!r}")
        self.clock_offset_std_s = float(clock_offset_std_s)
        if not (isinstance(clock_offset_s, int | float) and math.isfinite(clock_offset_s)):
            raise ValueError(f"clock_offset_s: expected a finite number (s), got {clock_offset_s!r}")
        self.clock_offset_s = float(clock_offset_s)
        self.initial_orientation = None
        if initial_orientation is not None:
            q0 = _vector(initial_orientation, 4)
            if q0 is None or abs(np.linalg.norm(q0) - 1.0) > 1e-6:
                raise ValueError("initial_orientation: expected a unit quaternion (w, x, y, z), "
                                 f"got {initial_orientation!r}")
            self.initial_orientation = quat_normalize(q0)
        p = self.params
        from scipy.stats import chi2  # here: scipy.stats is slow to import

        self._gate = chi2.ppf(1.0 - p.gate_false_rejection, 3) if p.gate_false_rejection > 0 else math.inf
        self._gate_1 = chi2.ppf(1.0 - p.gate_false_rejection, 1) if p.gate_false_rejection > 0 else math.inf
        self._gate_2 = chi2.ppf(1.0 - p.gate_false_rejection, 2) if p.gate_false_rejection > 0 else math.inf
        # Noise densities as variances per second in the state's units (mm, rad).
        self._q_acc = (p.acc_noise_density * 1000.0) ** 2
        self._q_gyr = p.gyr_noise_density ** 2
        self._q_ba = (p.acc_bias_walk * 1000.0) ** 2
        self._q_bg = p.gyr_bias_walk ** 2
        # (The lever arm is rigid: no process noise.)
        self._Q_rate = np.concatenate([np.zeros(3), np.full(3, self._q_acc), np.full(3, self._q_gyr),
                                       np.full(3, self._q_ba), np.full(3, self._q_bg), np.zeros(6)])
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next valid fix starts the filter again."""
        # (t, gyr, acc, heading reference or None) in time order, cameras' clock, rad/s, mm/s^2
        self._imu = []
        # [t, z, std, accepted, kind, camera, reason] in time order, not yet older than the history:
        # kind "fix" (z (3,) mm), "restart" (a fix that only starts or restarts), "pixel" (z = uv (2,)
        # px seen by camera); accepted None until applied; reason the skip counted for it, or None.
        self._fixes = []
        self._states = []  # (index into _imu or -1 for the start, _Nominal after that sample)
        self._pending = []  # fixes newer than the newest IMU sample
        self._rollback_t = math.inf  # the earliest late fix filed and not yet applied
        self._state = None
        self._last_accepted = -math.inf
        self.skipped = dict.fromkeys(SKIP_REASONS, 0)

    # ------------------------------------------------------------ inputs
    @property
    def started(self) -> bool:
        return self._state is not None

    def predict(self, t: float, gyr, acc, heading_reference=None, gravity_reference=None) -> None:
        """One IMU sample: propagate the state to its time (and apply fixes it covers).

        Parameters
        ----------
        t : float, s, the IMU's clock (``clock_offset_s`` is added)
        gyr : array_like (3,), rad/s, sensor frame
        acc : array_like (3,), m/s^2, sensor frame (specific force: "up" at rest)
        heading_reference : array_like (4,), optional
            An orientation, sensor to world, at this sample (the tracker's own filter, turned to
            the world: its heading comes from the magnetometer). Only its heading, the turn about
            the world's vertical, corrects the state, with ``heading_std_rad``; it is kept with the
            sample, so that a roll-back for a late fix applies it again. Without it the heading
            follows the gyroscope (see the module's "Limits"). Pass it at a few Hz: its error is
            slow, not white, and a reference at every sample would be trusted too much.

        gravity_reference : tuple, optional
            ``(g (3,), std_rad)``: gravity's direction in the world as another estimate has it (the
            other trackers of one climber share the world's vertical; one that turns much knows it
            best) and its standard deviation about each horizontal axis; it corrects the gravity
            tilt states, but makes them at most as certain as itself (it may hold this filter's own
            information: covariance intersection's bound), is kept with the sample as the heading
            reference is, and should come as rarely (its error is slow).

        A non-finite sample, or one not after the newest sample, is skipped and counted (a
        non-finite or non-unit heading reference, or a bad gravity reference, alone is dropped
        and counted).
        """
        gravity = None
        if gravity_reference is not None:
            try:
                g_ref, std = gravity_reference
                g_ref, std = _vector(g_ref, 3), float(std)
            except (TypeError, ValueError):
                g_ref, std = None, math.nan
            if g_ref is None or not np.linalg.norm(g_ref) > 0 or not (math.isfinite(std) and std > 0):
                self.skipped["gravity_invalid"] += 1
            else:
                gravity = (g_ref / np.linalg.norm(g_ref), std)
        reference = None
        if heading_reference is not None:
            reference = _vector(heading_reference, 4)
            if reference is None or abs(np.linalg.norm(reference) - 1.0) > 1e-3:
                self.skipped["heading_invalid"] += 1
                reference = None
            else:
                reference = quat_normalize(reference)
        w, f = _vector(gyr, 3), _vector(acc, 3)
        try:
            t = float(t) + self.clock_offset_s
        except (TypeError, ValueError):
            t = math.nan
        if w is None or f is None or not math.isfinite(t):
            self.skipped["imu_invalid"] += 1
            return
        if self._imu and t <= self._imu[-1][0]:
            self.skipped["imu_out_of_order"] += 1
            return
        if self._imu and t - self._imu[-1][0] > self.params.max_dt_s:
            self.skipped["imu_gap"] += 1
        self._imu.append((t, w, f * 1000.0, reference, gravity))
        if self._state is not None:
            self._step(len(self._imu) - 1)
        else:
            self._try_start_pending()
        self._trim()

    def correct(self, t: float, position_mm, std_mm) -> None:
        """One optical marker position, measured at capture time ``t``.

        Parameters
        ----------
        t : float, s, cameras' clock (capture time)
        position_mm : array_like (3,), mm, world
        std_mm : float or array_like (3,), mm, the measurement's standard deviation per axis

        Applied at its time (rolling back when it arrives late); a fix older than the history, an
        invalid one, or one that fails the gate is counted and left out.
        """
        self.correct_all([(t, position_mm, std_mm)])

    def correct_pixel(self, t: float, camera: Camera, uv, std_px) -> None:
        """One camera's observation of the marker (its blob's centroid), exposed at ``t``.

        The update of a tight coupling: the measurement is the projection of the marker's position
        (the position update's ``p + R r - e v``) into the camera, with lens distortion, linearised
        with :func:`vreelab.camera.project_points_jacobian` (px/mm) times the marker's Jacobian. Each
        blob is one measurement with its own noise, where a fix is the optical filter's estimate
        from many of them (smoothed: its errors correlated from one fix to the next).

        Parameters
        ----------
        t : float, s, cameras' clock (the blob's exposure time)
        camera : Camera, with extrinsics
        uv : array_like (2,), px, distorted pixel coordinates
        std_px : float or array_like (2,), px, the centroid's standard deviation per image axis

        Applied at its time like a fix (rolling back when it arrives late), with a chi-square gate
        of 2 dof. Pixels cannot start the filter nor restart a lost one (one view does not fix a
        position): before the start they are counted and left out, and after ``gate_max_rejections``
        rejections in a row the next fix restarts it (see :meth:`correct_all`'s ``restart_only``). A
        marker behind the camera (no projection) is counted and left out.
        """
        self.correct_all((), [(t, camera, uv, std_px)])

    def correct_all(self, fixes, pixels=(), restart_only: bool = False) -> None:
        """Several fixes and pixel observations that arrived together: the same result as one
        :meth:`correct` and :meth:`correct_pixel` after another, with one roll-back (to the earliest
        late one) instead of one each.

        Parameters
        ----------
        fixes : iterable of ``(t, position_mm, std_mm)``, as for :meth:`correct`
        pixels : iterable of ``(t, camera, uv, std_px)``, as for :meth:`correct_pixel`
        restart_only : bool
            For a filter the pixels correct (the fixes are estimates from the same blobs): the fixes
            only start the filter, or restart it after ``gate_max_rejections`` pixels rejected in a
            row or as many of these fixes in a row outside the gate (counted as ``fix_rejected``:
            one camera's pixels accepted while the state drifts along its line of sight); otherwise
            they leave it as it is.
        """
        kind = "restart" if restart_only else "fix"
        for t, position_mm, std_mm in fixes:
            self._insert(t, position_mm, std_mm, kind)
        for t, camera, uv, std_px in pixels:
            self._insert(t, uv, std_px, "pixel", camera)
        self._roll_back()

    def _roll_back(self) -> None:
        """Apply the late fixes filed since the last roll-back: back to the state at the last IMU
        sample before the earliest of them, and every sample since again."""
        earliest, self._rollback_t = self._rollback_t, math.inf
        if not math.isfinite(earliest):
            return
        times = [s[1].t for s in self._states]
        k = bisect.bisect_left(times, earliest) - 1
        self._states = self._states[:k + 1]
        self._state = self._states[-1][1].copy()
        for i in range(self._states[-1][0] + 1, len(self._imu)):
            self._step(i)

    def _insert(self, t, position_mm, std_mm, kind="fix", camera=None) -> None:
        """Validate one fix (or pixel observation: ``position_mm`` its uv, ``std_mm`` px) and file
        it: pending (before the start, or newer than the newest IMU sample), or among the fixes
        applied again from its time at the next :meth:`_roll_back`."""
        pixel = kind == "pixel"
        if pixel and not (isinstance(camera, Camera) and camera.has_pose):
            raise ValueError(f"camera: expected a Camera with extrinsics, got {camera!r}")
        size, what = (2, "pixel") if pixel else (3, "fix")
        z = _vector(position_mm, size)
        try:
            t = float(t)
            s = _vector(np.broadcast_to(np.asarray(std_mm, float), size) if np.ndim(std_mm) == 0 else std_mm,
                        size)
        except (TypeError, ValueError):
            t, s = math.nan, None
        if z is None or s is None or np.any(s <= 0) or not math.isfinite(t):
            self.skipped[f"{what}_invalid"] += 1
            return
        fix = [t, z, s, None, kind, camera, None]
        if self._state is None and pixel:
            self.skipped["pixel_before_start"] += 1  # (one view cannot start the filter)
            return
        if self._state is None:
            bisect.insort(self._pending, fix, key=lambda f: f[0])
            while self._pending[0][0] < self._pending[-1][0] - self.params.history_s:
                self._pending.pop(0)  # waiting for an IMU sample too long: no start from it
                self.skipped["fix_before_start"] += 1
            self._try_start_pending()
            return
        newest = self._imu[-1][0] if self._imu else self._state.t
        if t > newest:
            bisect.insort(self._pending, fix, key=lambda f: f[0])
            self._roll_back()  # (the late ones first: applying a stale fix moves the state on)
            self._flush_stale()
            return
        oldest = self._states[0][1].t
        if t <= oldest:
            self.skipped[f"{what}_too_old"] += 1
            return
        bisect.insort(self._fixes, fix, key=lambda f: f[0])
        self._rollback_t = min(self._rollback_t, t)

    # ------------------------------------------------------------ outputs
    def pose(self, t: float | None = None) -> FusedPose | None:
        """The marker's pose at ``t`` (default: the newest state), or None before the start.

        Parameters
        ----------
        t : float, s, cameras' clock, optional. Later than the newest state: extrapolated with the
            last IMU reading held (the state is not changed); earlier: from the kept history
            (before it: None). Without any IMU sample: a constant velocity, with the covariance of an
            unmeasured motion.

        Returns
        -------
        FusedPose
        """
        if self._state is None:
            return None
        x = self._state
        if t is not None:
            t = float(t)
            if t < x.t:
                times = [s[1].t for s in self._states]
                k = bisect.bisect_right(times, t) - 1
                if k < 0:
                    return None
                x = self._states[k][1]
            if t > x.t:
                i = bisect.bisect_right([s[0] for s in self._imu], x.t) - 1
                nxt = self._imu[i + 1] if i + 1 < len(self._imu) else None
                u = self._imu[i] if i >= 0 else nxt
                nxt = u if nxt is None else nxt
                x = x.copy()
                if u is None:
                    # No IMU sample: readings of a constant velocity, unmeasured.
                    still = (x.b_g.copy(), _quat_matrix(x.q).T @ -x.g + x.b_a)
                    self._propagate(x, t, still, still, blind=True)
                else:
                    self._propagate(x, t, self._reading(u, nxt, x.t), self._reading(u, nxt, t))
        R = _quat_matrix(x.q)
        H = self._H(R, x)
        cov = H @ x.P @ H.T
        since = x.t - self._last_accepted_before(x.t)
        flag = FLAG_MEASURED if since < self.params.measured_within_s else FLAG_PREDICTED
        return FusedPose(x.t, _marker(x, R), x.q.copy(), np.sqrt(np.diag(cov)), flag, float(since))

    def refined(self) -> dict | None:
        """What the fixes have made of the alignment so far (None before the start): ``enu_to_world``
        (4,) with the world's vertical turned to the refined gravity, ``clock_offset_s`` (the given
        one plus the estimated error), ``lever_arm_mm`` (3,), and their standard deviations
        ``tilt_std_deg`` (the larger horizontal axis), ``clock_offset_std_s``, ``lever_arm_std_mm``
        (3,)."""
        if self._state is None:
            return None
        x = self._state
        g0, g = self.gravity / np.linalg.norm(self.gravity), x.g / np.linalg.norm(x.g)
        axis = np.cross(g0, g)
        angle = math.atan2(float(np.linalg.norm(axis)), float(g0 @ g))
        turn = quat_from_rotvec(axis / np.linalg.norm(axis) * angle if angle > 1e-12 else np.zeros(3))
        std = np.sqrt(np.diag(x.P))
        return {"enu_to_world": quat_normalize(quat_multiply(turn, self.enu_to_world)),
                "clock_offset_s": self.clock_offset_s + x.e, "lever_arm_mm": x.r.copy(),
                "tilt_std_deg": math.degrees(float(np.max(std[18:20]))), "clock_offset_std_s": float(std[20]),
                "lever_arm_std_mm": std[15:18].copy()}

    def state(self) -> dict:
        """The newest nominal state as plain numbers (JSON-able): ``t`` s, ``p`` mm (IMU), ``v`` mm/s,
        ``q`` (sensor to world), ``b_a`` mm/s^2, ``b_g`` rad/s, ``r`` mm (the lever arm), ``g`` mm/s^2
        (gravity in the world), ``e`` s (the clock offset's error), ``P`` (21, 21), ``skipped``; None
        before the start. :meth:`from_state` continues from it (without the history)."""
        if self._state is None:
            return None
        x = self._state
        return {"t": x.t, "p": x.p.tolist(), "v": x.v.tolist(), "q": x.q.tolist(), "b_a": x.b_a.tolist(),
                "b_g": x.b_g.tolist(), "r": x.r.tolist(), "g": x.g.tolist(), "e": x.e, "P": x.P.tolist(),
                "skipped": dict(self.skipped)}

    def from_state(self, state: dict) -> FusionFilter:
        """Continue from a :meth:`state` (the history starts afresh); returns self."""
        check_state(state, "FusionFilter", ("t", "p", "v", "q", "b_a", "b_g", "r", "g", "e", "P",
                                                "skipped"))
        values = {}
        for name, size in (("p", 3), ("v", 3), ("q", 4), ("b_a", 3), ("b_g", 3), ("r", 3), ("g", 3)):
            values[name] = _vector(state[name], size)
            if values[name] is None:
                raise ValueError(f"state: {name}: expected {size} finite numbers")
        e = _vector([state["e"]] if isinstance(state["e"], int | float) else None, 1)
        if e is None:
            raise ValueError("state: e: expected a finite number (s)")
        P = np.asarray(state["P"], float)
        if P.shape != (N_ERROR, N_ERROR) or not np.all(np.isfinite(P)):
            raise ValueError(f"state: P: expected a finite ({N_ERROR}, {N_ERROR}) matrix")
        self.reset()
        self._state = _Nominal(float(state["t"]), values["p"], values["v"], quat_normalize(values["q"]),
                               values["b_a"], values["b_g"], values["r"], values["g"], float(e[0]), P)
        self._states = [(-1, self._state.copy())]
        self.skipped.update({k: int(v) for k, v in state["skipped"].items() if k in SKIP_REASONS})
        return self

    # ------------------------------------------------------------ batch
    def run_batch(self, imu_t, gyr, acc, fix_t, fix_position, fix_std, fix_arrival=None) -> dict:
        """All IMU samples and fixes in arrival order (IMU samples arrive at their time): the same
        :meth:`predict` and :meth:`correct` as per sample.

        Parameters
        ----------
        imu_t : array_like (N,), s (IMU clock); gyr, acc : (N, 3), rad/s and m/s^2
        fix_t : array_like (M,), s, capture times; fix_position : (M, 3), mm; fix_std : (M,) or (M, 3), mm
        fix_arrival : array_like (M,), s, arrival times on the cameras' clock (default: capture)

        Returns
        -------
        dict of arrays per IMU sample (as :meth:`pose` right after it; NaN before the start):
        ``t`` (N,) s, ``position`` (N, 3) mm, ``quaternion`` (N, 4), ``position_std`` (N, 3) mm,
        ``flag`` (N,) str.
        """
        imu_t = np.asarray(imu_t, float)
        fix_t = np.asarray(fix_t, float)
        arrival = fix_t if fix_arrival is None else np.asarray(fix_arrival, float)
        fix_std = np.asarray(fix_std, float)
        events = sorted([(t + self.clock_offset_s, 0, i) for i, t in enumerate(imu_t)]
                        + [(a, 1, j) for j, a in enumerate(arrival)])
        n = len(imu_t)
        out = {"t": imu_t + self.clock_offset_s, "position": np.full((n, 3), np.nan),
               "quaternion": np.full((n, 4), np.nan), "position_std": np.full((n, 3), np.nan),
               "flag": np.full(n, FLAG_PREDICTED)}
        for _, kind, i in events:
            if kind == 1:
                self.correct(fix_t[i], fix_position[i], fix_std[i])
                continue
            self.predict(imu_t[i], gyr[i], acc[i])
            pose = self.pose(imu_t[i] + self.clock_offset_s)
            if pose is not None:
                out["position"][i], out["quaternion"][i] = pose.position, pose.quaternion
                out["position_std"][i], out["flag"][i] = pose.position_std, pose.flag
        return out

    # ------------------------------------------------------------ internals
    @staticmethod
    def _H(R, x):
        """The marker position's Jacobian (3, N_ERROR) at state x (see :func:`_marker`)."""
        H = np.zeros((3, N_ERROR))
        H[:, 0:3] = np.eye(3)
        H[:, 3:6] = -x.e * np.eye(3)
        H[:, 6:9] = -R @ skew(x.r)
        H[:, 15:18] = R
        H[:, 20] = -x.v
        return H

    def _last_accepted_before(self, t):
        # The newest accepted fix at or before t: from t backwards (the fixes are in time order).
        for k in range(bisect.bisect_right(self._fixes, t, key=lambda f: f[0]) - 1, -1, -1):
            if self._fixes[k][3]:
                return self._fixes[k][0]
        return self._last_accepted if self._last_accepted <= t else -math.inf

    @staticmethod
    def _reading(a, b, t):
        """Gyroscope and accelerometer readings at t, linear between IMU samples a and b."""
        if b is None or b[0] == a[0]:
            return a[1], a[2]
        s = min(max((t - a[0]) / (b[0] - a[0]), 0.0), 1.0)
        return a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2])

    def _propagate(self, x, t, u0, u1, blind=False):
        """Propagate the state x (in place) to time t with readings u0 at x.t and u1 at t (blind: not
        measured, the readings are a guess)."""
        dt = t - x.t
        if dt <= 0:
            return
        p = self.params
        x.p, x.v, x.q, x.P = _kernel.propagate(
            x.p, x.v, x.q, x.b_a, x.b_g, x.P, dt, np.asarray(u0[0], float), np.asarray(u0[1], float),
            np.asarray(u1[0], float), np.asarray(u1[1], float), x.g, _tilt_basis(x.g), self._Q_rate,
            bool(blind), p.blind_acc_m_s2 * 1000.0, p.blind_rate_rad_s)
        x.t = t

    def _update(self, x, fix):
        """Correct x (at the fix's time) with the fix or pixel observation; returns whether it was
        accepted and the skip reason to count for it (None: nothing to count)."""
        _, z, s, _, kind, camera, _ = fix
        R = _quat_matrix(x.q)
        most = self.params.gate_max_rejections
        if kind != "pixel" and max(x.rejected_row, x.restart_rejected_row) >= most:
            self._restart_position(x, z, s, R)
            return True, None
        H = self._H(R, x)
        marker = _marker(x, R)
        if kind == "restart":
            # Only a check: the pixels correct the filter. Outside the gate too often in a row (the pixels
            # of one camera accepted while the state drifts along its line of sight), the next restarts it.
            # (Taking a fix where the filter knows the marker less well than the fix, after a gap, made
            # the simulated climb's worst limb and the snap back worse: the fixes of a restarted optical
            # track are the noisier.)
            y = z - marker
            outside = float(y @ np.linalg.solve(H @ x.P @ H.T + np.diag(s * s), y)) > self._gate
            x.restart_rejected_row = x.restart_rejected_row + 1 if outside else 0
            return False, "fix_rejected" if outside else None
        if kind == "pixel":
            # (vreelab.camera.project_points_jacobian for one point, compiled: the optical filter's)
            uv, J = project_point(camera.K, camera.dist, camera.R, camera.t, marker)
            if not np.all(np.isfinite(J)):
                return False, "pixel_behind_camera"
            # The exposure time's error moves the blob along its image motion (the marker's velocity,
            # the lever arm's turn left out: a few cm at a few rad/s next to a hand's 1 m/s).
            flow = J @ x.v
            noise = np.diag(s * s) + np.outer(flow, flow) * self.params.pixel_time_std_s ** 2
            y, H, gate, reason = z - uv, J @ H, self._gate_2, "pixel_rejected"
        else:
            y, noise, gate, reason = z - marker, np.diag(s * s), self._gate, "fix_rejected"
        S = H @ x.P @ H.T + noise
        S_inv = np.linalg.inv(S)
        if float(y @ S_inv @ y) > gate:
            x.rejected_row += 1
            return False, reason
        K = x.P @ H.T @ S_inv
        dx = K @ y
        IKH = np.eye(N_ERROR) - K @ H
        _inject(x, dx, IKH @ x.P @ IKH.T + K @ noise @ K.T)  # Joseph form
        x.rejected_row = 0
        return True, None

    def _heading_update(self, x, reference):
        """Correct x's heading (the turn about the world's vertical) towards ``reference``."""
        up = -x.g / np.linalg.norm(x.g)
        d = quat_multiply(reference, x.q * np.array([1.0, -1.0, -1.0, -1.0]))  # world frame: q_ref q^-1
        y = 2.0 * math.atan2(float(up @ d[1:]), float(d[0]))  # its twist about the vertical
        y = (y + math.pi) % (2.0 * math.pi) - math.pi
        H = np.zeros(N_ERROR)
        H[6:9] = up @ _quat_matrix(x.q)  # the world-frame turn R dtheta, along the vertical
        r = self.params.heading_std_rad ** 2
        S = float(H @ x.P @ H) + r
        if y * y / S > self._gate_1:
            x.heading_rejected_row += 1
            if x.heading_rejected_row <= self.params.gate_max_rejections:
                self.skipped["heading_rejected"] += 1
                return
            # Rejected too often in a row: the filter's heading is the one that is wrong (a start
            # without a heading). Turn it to the reference's, with the reference's uncertainty.
            x.q = quat_normalize(quat_multiply(quat_from_rotvec(up * y), x.q))
            local = _quat_matrix(x.q).T @ up
            x.P[6:9, 6:9] += np.outer(local, local) * r
            x.heading_rejected_row = 0
            self.skipped["heading_restarts"] += 1
            return
        x.heading_rejected_row = 0
        K = x.P @ H / S
        dx = K * y
        IKH = np.eye(N_ERROR) - np.outer(K, H)
        _inject(x, dx, IKH @ x.P @ IKH.T + r * np.outer(K, K))  # Joseph form

    def _gravity_update(self, x, u_ref, std):
        """Correct x's gravity tilt towards the direction ``u_ref`` (unit) of std ``std`` rad.

        The reference is another estimate (the other trackers' vertical), which may hold this
        filter's own information (each tracker's reference contains its estimates): taken as an
        independent measurement at every reference, it would make the filters agree on a vertical
        far more certain than any of them is. So it may make the tilt at most as certain as the
        reference itself, never more (the bound of covariance intersection, S. Julier and J.
        Uhlmann, "A non-divergent estimation algorithm in the presence of unknown correlations",
        ACC 1997): it adds the information ``R^-1 - P_tilt^-1`` where that is positive, and nothing
        in a direction where the filter is already the more certain.
        """
        u = x.g / np.linalg.norm(x.g)
        y = _tilt_basis(x.g).T @ np.cross(u, u_ref)  # the turn from u to u_ref, small, horizontal
        P_tilt = x.P[18:20, 18:20]
        try:
            gain, directions = np.linalg.eigh(np.eye(2) / (std * std) - np.linalg.inv(P_tilt))
        except np.linalg.LinAlgError:
            return
        keep = gain > 1e-12 * float(np.max(np.abs(gain)) + 1.0 / (std * std))
        if not keep.any():
            return
        D = directions[:, keep].T  # the directions in which the reference adds information
        H = np.zeros((int(keep.sum()), N_ERROR))
        H[:, 18:20] = D
        R = np.diag(1.0 / gain[keep])
        S = H @ x.P @ H.T + R
        K = x.P @ H.T @ np.linalg.inv(S)
        IKH = np.eye(N_ERROR) - K @ H
        _inject(x, K @ (D @ y), IKH @ x.P @ IKH.T + K @ R @ K.T)  # Joseph form

    def vertical(self):
        """Gravity in the world as the newest state has it, (g (3,) mm/s^2, its tilt std rad: the
        larger horizontal axis), or None before the start (another tracker's gravity reference)."""
        if self._state is None:
            return None
        x = self._state
        return x.g.copy(), math.sqrt(float(max(x.P[18, 18], x.P[19, 19])))

    def _restart_position(self, x, z, s, R):
        p = self.params
        x.p = z - R @ x.r
        x.v = np.zeros(3)
        x.P[0:6, :] = 0.0
        x.P[:, 0:6] = 0.0
        x.P[0:3, 0:3] = np.diag(s * s)
        x.P[3:6, 3:6] = np.eye(3) * p.velocity_std_mm_s ** 2
        x.rejected_row = x.restart_rejected_row = 0
        self.skipped["restarts"] += 1

    def _apply(self, x, fix):
        accepted, reason = self._update(x, fix)
        if fix[6] is not None:
            self.skipped[fix[6]] -= 1  # (applied again after a roll-back: counted as it goes now)
        if reason is not None:
            self.skipped[reason] += 1
        fix[3], fix[6] = accepted, reason

    def _step(self, i):
        """Propagate from the newest state to IMU sample i, applying the fixes in between."""
        x = self._state
        sample = self._imu[i]
        prev = self._imu[i - 1] if i > 0 else None
        a = prev if prev is not None and prev[0] <= x.t else sample
        blind = sample[0] - a[0] > self.params.max_dt_s
        # Fixes waiting for this sample join the time-ordered list.
        while self._pending and self._pending[0][0] <= sample[0]:
            bisect.insort(self._fixes, self._pending.pop(0), key=lambda f: f[0])
        # (A fix not yet applied is always after the newest state, or at its time: a late one rolls
        # the state back before it; one waiting for a sample came after the newest one.)
        first = bisect.bisect_left(self._fixes, x.t, key=lambda f: f[0])
        for fix in self._fixes[first:]:
            if fix[0] > sample[0]:
                break
            if fix[0] <= x.t and fix[3] is not None:
                continue  # applied before this state (a fix not yet applied is applied now)
            self._propagate(x, fix[0], self._reading(a, sample, x.t), self._reading(a, sample, fix[0]), blind)
            self._apply(x, fix)
            if fix[3]:
                self._last_accepted = max(self._last_accepted, fix[0])
        self._propagate(x, sample[0], self._reading(a, sample, x.t), (sample[1], sample[2]), blind)
        if sample[3] is not None:
            self._heading_update(x, sample[3])
        if sample[4] is not None:
            self._gravity_update(x, *sample[4])
        if not math.isfinite(float(x.p.sum() + x.P.sum())):  # (NaN and inf reach the sums)
            # Never keep a corrupted state: go back to the last good one.
            self._state = self._states[-1][1].copy()
            self.skipped["imu_invalid"] += 1
            return
        self._states.append((i, x.copy()))

    def _flush_stale(self):
        """Fixes waiting longer than max_dt_s for an IMU sample: applied with the last reading held."""
        if not self._pending:
            return
        newest = self._imu[-1][0] if self._imu else self._state.t
        if self._imu and self._pending[-1][0] - max(newest, self._state.t) <= self.params.max_dt_s:
            return  # (no IMU sample at all: nothing to wait for)
        x = self._state
        if self._imu:
            u = (self._imu[-1][1], self._imu[-1][2])
        else:  # no IMU sample yet: readings of a constant velocity (no acceleration, no turn)
            u = (x.b_g.copy(), _quat_matrix(x.q).T @ -x.g + x.b_a)
        for fix in self._pending:
            self._propagate(x, fix[0], u, u, blind=True)
            self._apply(self._state, fix)
            if fix[3]:
                self._last_accepted = max(self._last_accepted, fix[0])
            bisect.insort(self._fixes, fix, key=lambda f: f[0])
        self._pending = []
        self._states.append((len(self._imu) - 1, self._state.copy()))

    def _try_start_pending(self):
        """Start at the first pending fix once an orientation is known; re-apply later samples."""
        while self._pending and self._state is None:
            fix = self._pending[0]
            q = self.initial_orientation
            if q is None:
                window = [s[2] for s in self._imu if fix[0] - self.params.init_window_s <= s[0] <= fix[0]]
                if not window:
                    if self._imu and self._imu[-1][0] > fix[0]:
                        self._pending.pop(0)  # no IMU sample before it: it cannot start the filter
                        self.skipped["fix_before_start"] += 1
                        continue
                    return
                q = quat_multiply(self.enu_to_world, orientation_from_vectors(np.mean(window, axis=0)))
            self._pending.pop(0)
            self._start(fix, quat_normalize(q))

    def _start(self, fix, q):
        p = self.params
        t, z, s = fix[:3]
        R = _quat_matrix(q)
        P = np.zeros((N_ERROR, N_ERROR))
        P[0:3, 0:3] = np.diag(s * s)
        P[3:6, 3:6] = np.eye(3) * p.velocity_std_mm_s ** 2
        P[6:9, 6:9] = np.eye(3) * p.orientation_std_rad ** 2
        P[9:12, 9:12] = np.eye(3) * (p.acc_bias_std * 1000.0) ** 2
        P[12:15, 12:15] = np.eye(3) * p.gyr_bias_std ** 2
        P[15:18, 15:18] = np.eye(3) * self.lever_arm_std_mm ** 2
        P[18:20, 18:20] = np.eye(2) * self.gravity_tilt_std_rad ** 2
        P[20, 20] = self.clock_offset_std_s ** 2
        # The IMU is the fix less the turned lever arm, p = z - R r: dp = dz + R [r]x dtheta - R dr.
        J = R @ skew(self.lever_arm)
        P[0:3, 0:3] += J @ P[6:9, 6:9] @ J.T + R @ P[15:18, 15:18] @ R.T
        P[0:3, 6:9] = J @ P[6:9, 6:9]
        P[6:9, 0:3] = P[0:3, 6:9].T
        P[0:3, 15:18] = -R @ P[15:18, 15:18]
        P[15:18, 0:3] = P[0:3, 15:18].T
        self._state = _Nominal(t, z - R @ self.lever_arm, np.zeros(3), q, np.zeros(3), np.zeros(3),
                               self.lever_arm.copy(), self.gravity.copy(), 0.0, P)
        fix[3] = True
        self._last_accepted = t
        first = bisect.bisect_right([s[0] for s in self._imu], t)
        self._states = [(first - 1, self._state.copy())]
        self._fixes = [fix]
        for i in range(first, len(self._imu)):
            self._step(i)

    def _trim(self):
        if self._state is None:
            if self._imu:
                horizon = self._imu[-1][0] - max(self.params.history_s, self.params.init_window_s)
                while len(self._imu) > 1 and self._imu[0][0] < horizon:
                    self._imu.pop(0)
            return
        horizon = self._imu[-1][0] - self.params.history_s
        drop = 0
        while drop + 1 < len(self._states) and self._states[drop + 1][1].t <= horizon:
            drop += 1
        if drop < 32:
            return  # trimmed in chunks: the re-indexing below is linear in the history
        self._states = self._states[drop:]
        oldest = self._states[0][1].t
        keep_from = max(self._states[0][0] - 1, 0)
        if keep_from > 0:
            self._imu = self._imu[keep_from:]
            self._states = [(i - keep_from, x) for i, x in self._states]
        while self._fixes and self._fixes[0][0] < oldest:
            fix = self._fixes.pop(0)
            if fix[3]:
                self._last_accepted = max(self._last_accepted, fix[0])
