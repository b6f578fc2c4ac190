"""The simulated 9-DoF IMU of the tracker (thesis 5.1.2, 6.2.3): gyroscope, accelerometer, magnetometer.

Samples a motion (orientation and position over time) at the IMU's rate with
the noise, bias, bias drift and ranges of the FXAS21002C and FXOS8700CQ
(:class:`vreelab.sim.params.ImuModel`, each number with its source), the local
Earth field, hard- and soft-iron distortion, and magnetic disturbances from
nearby electronics (thesis 6.2.3, Fig. 6.10: the estimate "suddenly drifts away
... before eventually returning").

Frames: the IMU's truth is a quaternion w x y z from the sensor frame to
East-North-Up; positions are in metres in ENU. The climbing wall's frame
(x right, y up, z out of the wall, mm) is turned to ENU by
:func:`wall_to_enu` (the wall's outward normal points along
``ImuModel.wall_azimuth_deg``).

Scenes (:data:`IMU_SCENES`): ``resting-tracker`` (lying still, slightly tilted),
``rotating-tracker`` (turned about the vertical at a constant rate on the
rotating platform of thesis 6.1), ``climber`` (the four wrist and foot
trackers of the optical simulator's climber, :mod:`vreelab.sim.climber`, each IMU rigidly attached a
lever arm away from its marker: :func:`tracker_poses`) and the hard
translations of :mod:`vreelab.sim.hard_motion` (``shaking``, ``shaking-continuous``, ``slaps``,
``falls``: accelerations of several g, beyond the accelerometer's range).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..conventions import FOOT_INDICES, LIMBS
from ..inertial import GRAVITY
from ..rotations import (
    quat_conjugate,
    quat_from_matrix,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from .hard_motion import HARD_SCENES, hard_motion
from .params import ImuModel

IMU_SCENES = ("resting-tracker", "rotating-tracker", "climber", *HARD_SCENES)


@dataclass(frozen=True)
class MagneticDisturbance:
    """A field from nearby electronics, added in the world frame with smooth on and off ramps.

    start_s, duration_s : s (the full strength lasts ``duration_s``)
    field_ut : (3,) ENU, uT
    ramp_s : s, raised-cosine ramp before and after
    """

    start_s: float
    duration_s: float
    field_ut: tuple
    ramp_s: float = 0.5

    def __call__(self, t):
        t = np.asarray(t, float)
        up = np.clip((t - self.start_s + self.ramp_s) / self.ramp_s, 0.0, 1.0)
        down = np.clip((self.start_s + self.duration_s + self.ramp_s - t) / self.ramp_s, 0.0, 1.0)
        weight = 0.5 - 0.5 * np.cos(np.pi * np.minimum(up, down))
        return weight[:, None] * np.asarray(self.field_ut, float)


@dataclass(frozen=True, eq=False)
class ImuRecording:
    """Simulated IMU samples and their truth.

    Attributes
    ----------
    name : str
    t : ndarray (N,), s
    gyr : ndarray (N, 3), rad/s; acc : (N, 3), m/s^2 (specific force)
    mag : ndarray (N, 3), uT, as after a perfect calibration (Earth field + disturbance + noise)
    mag_raw : ndarray (N, 3), uT, as the sensor reports it: inv(soft_iron) @ mag + hard_iron
    truth : ndarray (N, 4), w x y z, sensor to ENU
    gyr_bias : ndarray (N, 3), rad/s, the true bias
    hard_iron : ndarray (3,), uT; soft_iron : ndarray (3, 3), the correction
        (m_cal = soft_iron @ (m_raw - hard_iron))
    earth_field : ndarray (3,), uT, ENU
    """

    name: str
    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    mag_raw: np.ndarray
    truth: np.ndarray
    gyr_bias: np.ndarray
    hard_iron: np.ndarray
    soft_iron: np.ndarray
    earth_field: np.ndarray

    @property
    def dt(self) -> np.ndarray:
        """Sample times as steps (N,), s (the first one the nominal period)."""
        return np.diff(self.t, prepend=self.t[0] - (self.t[1] - self.t[0]))


def earth_field(model: ImuModel | None = None) -> np.ndarray:
    """The local Earth field (3,), uT, in ENU (declination turns it east of north)."""
    model = model or ImuModel()
    inc, dec = math.radians(model.inclination_deg), math.radians(model.declination_deg)
    horizontal = model.field_ut * math.cos(inc)
    return np.array([horizontal * math.sin(dec), horizontal * math.cos(dec), -model.field_ut * math.sin(inc)])


def wall_to_enu(model: ImuModel | None = None) -> np.ndarray:
    """Quaternion (4,) turning wall-frame vectors (x right, y up, z out of the wall) into ENU."""
    model = model or ImuModel()
    a = math.radians(model.wall_azimuth_deg)
    z = np.array([math.sin(a), math.cos(a), 0.0])  # out of the wall, horizontal
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    return quat_from_matrix(np.stack([x, y, z], axis=1))


def body_rates(motion: Callable, t, h: float = 1e-4) -> np.ndarray:
    """Angular velocity (N, 3), rad/s, in the sensor frame, of ``motion(t) -> (q (N, 4), p (N, 3))``."""
    q0, _ = motion(t - h)
    q1, _ = motion(t + h)
    delta = quat_multiply(quat_conjugate(q0), q1)
    delta = np.where(delta[:, :1] < 0, -delta, delta)
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(delta[:, 1:], axis=1), 0, 1))[:, None] \
        * _unit(delta[:, 1:]) / (2.0 * h)


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0)


def simulate_imu(motion: Callable, seconds: float, model: ImuModel | None = None, seed: int = 0,
                 disturbances=(), name: str = "tracker", rng=None) -> ImuRecording:
    """Sample a motion with the IMU model.

    Parameters
    ----------
    motion : callable
        ``motion(t)`` with t of shape (N,) s -> (q (N, 4) sensor to ENU, p (N, 3) m, ENU);
        twice differentiable in p, once in q.
    seconds : float
    model : ImuModel
    seed : int, or rng : numpy Generator (takes precedence)
    disturbances : sequence of MagneticDisturbance

    Returns
    -------
    ImuRecording
    """
    model = model or ImuModel()
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds: expected a positive duration, got {seconds!r}")
    rng = np.random.default_rng(seed) if rng is None else rng
    n = max(2, round(seconds * model.rate_hz))
    t = np.arange(n) / model.rate_hz
    q, _ = motion(t)
    h = 1e-3
    _, p_minus = motion(t - h)
    _, p_mid = motion(t)
    _, p_plus = motion(t + h)
    accel = (p_plus - 2.0 * p_mid + p_minus) / (h * h)
    sqrt_band = math.sqrt(model.rate_hz / 2.0)
    # Gyroscope: rate + bias (per unit, drifting as a random walk) + white noise.
    bias0 = rng.uniform(-model.gyr_bias_rad_s, model.gyr_bias_rad_s, 3)
    walk = np.cumsum(rng.normal(0.0, model.gyr_bias_walk / math.sqrt(model.rate_hz), (n, 3)), axis=0)
    bias = bias0 + walk
    gyr = body_rates(motion, t) + bias + rng.normal(0.0, model.gyr_noise_density * sqrt_band, (n, 3))
    specific = accel + np.array([0.0, 0.0, GRAVITY])
    acc = quat_rotate(quat_conjugate(q), specific) + rng.uniform(-1, 1, 3) * model.acc_bias_m_s2 \
        + rng.normal(0.0, model.acc_noise_density * sqrt_band, (n, 3))
    field = np.tile(earth_field(model), (n, 1))
    for disturbance in disturbances:
        field = field + disturbance(t)
    mag = quat_rotate(quat_conjugate(q), field) \
        + rng.normal(0.0, model.mag_noise_density_ut * sqrt_band, (n, 3))
    hard = rng.normal(0.0, model.hard_iron_ut, 3)
    distortion = np.eye(3) + rng.normal(0.0, model.soft_iron_spread, (3, 3))
    distortion = 0.5 * (distortion + distortion.T)  # soft iron is symmetric
    mag_raw = mag @ distortion.T + hard
    # Saturation at full scale, as the sensors clip.
    gyr = np.clip(gyr, -model.gyr_range_rad_s, model.gyr_range_rad_s)
    acc = np.clip(acc, -model.acc_range_m_s2, model.acc_range_m_s2)
    return ImuRecording(name, t, gyr, acc, mag, mag_raw, q, bias, hard, np.linalg.inv(distortion),
                        earth_field(model))


def noise_density(samples, rate_hz: float) -> np.ndarray:
    """White-noise density per axis (3,), unit/sqrt(Hz), of resting samples (N, 3) (linear trend removed)."""
    x = np.asarray(samples, float)
    k = np.arange(len(x)) - (len(x) - 1) / 2
    slope = (k @ (x - x.mean(axis=0))) / (k @ k)
    residual = x - x.mean(axis=0) - np.outer(k, slope)
    return residual.std(axis=0) / math.sqrt(rate_hz / 2.0)


# ------------------------------------------------------------------ motions
def resting_motion(q_rest=None):
    """A tracker lying still, tilted by a few degrees (assumed) at 1 m height."""
    q_rest = quat_from_rotvec(np.radians([3.0, -2.0, 30.0])) if q_rest is None else np.asarray(q_rest, float)

    def motion(t):
        t = np.asarray(t, float)
        return np.tile(q_rest, (len(t), 1)), np.tile([0.0, 0.0, 1.0], (len(t), 1))

    return motion


def rotating_motion(rate_rad_s: float = math.pi / 2, radius_m: float = 0.15, spin_up_s: float = 2.0):
    """A tracker on the horizontal rotating platform of thesis 6.1 (radius 150 mm), turned about the
    vertical at ``rate_rad_s`` (assumed 90 deg/s) after a smooth start of ``spin_up_s``."""

    def angle(t):
        t = np.asarray(t, float)
        # Smooth start: the rate ramps up with a cosine over spin_up_s, then stays constant.
        ramp = np.clip(t, 0.0, spin_up_s)
        a = rate_rad_s * (0.5 * ramp - spin_up_s / (2 * np.pi) * np.sin(np.pi * ramp / spin_up_s))
        return a + rate_rad_s * np.maximum(t - spin_up_s, 0.0)

    def motion(t):
        a = angle(t)
        q = np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], axis=1)
        p = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), np.ones_like(a)], axis=1)
        return q, p

    return motion


def limb_frames(climber, t, model: ImuModel | None = None):
    """Orientation (T, 4, 4) of each limb frame to ENU and the markers' positions (T, 4, 3), m, ENU,
    at times t.

    Limb frames (in :data:`vreelab.conventions.LIMBS` order): hands: x along the forearm (elbow
    to wrist), z the back of the wrist (where the tracker sits), y = z x x; feet: the foot's rest
    frame (x heel to toe, z up from the sole, y = z x x) turned by
    :meth:`vreelab.sim.climber.Climber.foot_rotations` (about the marker: the marker's path is the
    unturned foot's).
    """
    t = np.asarray(t, float)
    joints, markers = climber._pose(*climber._state(t))
    foot_turns = climber.foot_rotations(t)
    w2e = wall_to_enu(model)
    quats, positions = [], []
    for i, name in enumerate(LIMBS):
        side = name.split("_")[0]
        if name.endswith("hand"):
            x = _unit(joints[f"{side}_wrist"] - joints[f"{side}_elbow"])
            dorsal = climber._dorsal - np.sum(climber._dorsal * x, axis=1, keepdims=True) * x
            z = _unit(dorsal)
        else:
            x, z = _foot_rest_axes(climber, i, len(t))
        y = np.cross(z, x)
        limb_to_wall = _quats_from_matrices(np.stack([x, y, z], axis=2))
        if not name.endswith("hand"):
            limb_to_wall = quat_multiply(limb_to_wall, foot_turns[:, FOOT_INDICES.index(i)])
        quats.append(quat_multiply(w2e, limb_to_wall))
        positions.append(quat_rotate(w2e, markers[:, i] / 1000.0))
    return np.stack(quats, axis=1), np.stack(positions, axis=1)


def _foot_rest_axes(climber, i, n):
    """x (heel to toe) and z (up from the sole) (n, 3) of foot i's rest frame, wall frame."""
    foot = climber._foot[i]
    x = np.tile(_unit(foot["toe"] - foot["heel"]), (n, 1))
    up = np.array([0.0, 1.0, 0.0]) - np.sum(np.array([0.0, 1.0, 0.0]) * x, axis=1, keepdims=True) * x
    return x, _unit(up)


def tracker_poses(climber, t, mounts, lever_arms_mm, model: ImuModel | None = None):
    """The trackers' sensor orientations and the IMUs' positions at times t (T,), s.

    Each IMU is rigidly attached to its marker: ``marker = imu + R(q) lever_arm`` with ``q`` the
    sensor's orientation (limb frame, :func:`limb_frames`, times its mounting rotation) and the
    lever arm in the sensor frame (the fusion filter's convention, :mod:`vreelab.fusion.filter`).
    The markers' paths are the climber's; the IMU moves with the limb around its marker.

    Parameters
    ----------
    climber : Climber
    t : array_like of shape (T,), s
    mounts : ndarray of shape (4, 4), each tracker's sensor-to-limb quaternion
    lever_arms_mm : ndarray of shape (4, 3), mm, sensor frame (:func:`climber_lever_arms`)
    model : ImuModel (its ``wall_azimuth_deg``)

    Returns
    -------
    q : ndarray of shape (T, 4, 4), sensor to ENU (w, x, y, z)
    p : ndarray of shape (T, 4, 3), m, ENU, the IMUs' positions
    """
    limb, markers = limb_frames(climber, t, model)
    q = quat_multiply(limb, np.asarray(mounts, float)[None])
    return q, markers - quat_rotate(q, np.asarray(lever_arms_mm, float)[None]) / 1000.0


def _quats_from_matrices(R):
    """:func:`vreelab.rotations.quat_from_matrix` of many matrices (N, 3, 3) at once: (N, 4).

    The same arithmetic in the same order (Shepperd's method, branch by the largest of the trace
    and the diagonal), so every quaternion equals the one-at-a-time result bit for bit.
    """
    R = np.asarray(R, float)
    r00, r11, r22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    trace = r00 + r11 + r22
    branch = np.argmax(np.stack([trace, r00, r11, r22], axis=1), axis=1)
    q = np.empty((len(R), 4))
    for i, (diag, cases) in enumerate((
            (1.0 + trace, ((2, 1, 1, 2, -1), (0, 2, 2, 0, -1), (1, 0, 0, 1, -1))),
            (1.0 + r00 - r11 - r22, ((2, 1, 1, 2, -1), (0, 1, 1, 0, 1), (0, 2, 2, 0, 1))),
            (1.0 + r11 - r00 - r22, ((0, 2, 2, 0, -1), (0, 1, 1, 0, 1), (1, 2, 2, 1, 1))),
            (1.0 + r22 - r00 - r11, ((1, 0, 0, 1, -1), (0, 2, 2, 0, 1), (1, 2, 2, 1, 1))))):
        rows = branch == i
        if not rows.any():
            continue
        m = R[rows]
        s = 2.0 * np.sqrt(diag[rows])
        others = [(m[:, a, b] - m[:, c, d]) / s if sign < 0 else (m[:, a, b] + m[:, c, d]) / s
                  for a, b, c, d, sign in cases]
        others.insert(i, 0.25 * s)
        q[rows] = np.stack(others, axis=1)
    return quat_normalize(q)


def climber_motions(climber, mounts, model: ImuModel | None = None, lever_arms_mm=None):
    """Motions of the four trackers (:func:`tracker_poses`): limb frame (:func:`limb_frames`) times
    the mounting rotation, at the IMU's position.

    mounts : ndarray (4, 4), each tracker's sensor-to-limb quaternion.
    lever_arms_mm : ndarray (4, 3), mm, the marker in each sensor's frame (default: zero, the IMU at
        the marker).
    """
    lever_arms_mm = np.zeros((4, 3)) if lever_arms_mm is None else np.asarray(lever_arms_mm, float)

    def make(i):
        def motion(t):
            q, p = tracker_poses(climber, t, mounts, lever_arms_mm, model)
            return q[:, i], p[:, i]
        return motion

    return [make(i) for i in range(4)]


def _delayed(motion, still_s):
    def delayed(t):
        return motion(np.maximum(np.asarray(t, float) - still_s, 0.0))
    return delayed


def imu_scene(name: str, seconds: float = 10.0, model: ImuModel | None = None, seed: int = 0,
              disturbances=(), still_s: float = 5.0) -> list:
    """Simulated IMU recordings of a scene of :data:`IMU_SCENES`.

    The rotating tracker, the climber and the hard translations hold still for the first
    ``still_s`` seconds (as a tracker does when it is switched on), then move for the rest of
    ``seconds``.

    Returns
    -------
    list of ImuRecording: one tracker, or the climber's four (``left_hand``, ``left_foot``,
    ``right_hand``, ``right_foot``, each mounted with a seeded rotation of up to about 20
    degrees, assumed (:func:`climber_mounts`), its IMU a seeded lever arm away from the marker
    (:func:`climber_lever_arms`); the feet turn (:meth:`vreelab.sim.climber.Climber.foot_rotations`)).
    """
    model = model or ImuModel()
    rng = np.random.default_rng(seed)
    if name == "resting-tracker":
        return [simulate_imu(resting_motion(), seconds, model, disturbances=disturbances, name=name, rng=rng)]
    if name == "rotating-tracker":
        return [simulate_imu(_delayed(rotating_motion(), still_s), seconds, model, disturbances=disturbances,
                             name=name, rng=rng)]
    if name in HARD_SCENES:
        motion, _ = hard_motion(name, seconds, seed=seed, still_s=still_s)
        return [simulate_imu(motion, seconds, model, disturbances=disturbances, name=name, rng=rng)]
    if name == "climber":
        from .climber import Climber

        climber = Climber(duration_s=max(seconds - still_s, 1.0), seed=seed)
        mounts = climber_mounts(seed)
        motions = climber_motions(climber, mounts, model, climber_lever_arms(climber, mounts, seed))
        return [simulate_imu(_delayed(m, still_s), seconds, model, disturbances=disturbances, name=limb,
                             rng=rng) for m, limb in zip(motions, LIMBS, strict=True)]
    raise ValueError(f"name: unknown IMU scene {name!r} (known: {', '.join(IMU_SCENES)})")


def climber_mounts(seed: int = 0) -> np.ndarray:
    """Seeded sensor-to-limb rotations (4, 4) of the climber's trackers (up to about 20 degrees, assumed)."""
    rng = np.random.default_rng([seed, 4])
    return quat_from_rotvec(rng.uniform(-0.35, 0.35, (4, 3)))


# The tracker's housing (thesis 5.1.2): the IMU board lies at the bottom of the enclosure on the strap,
# the LED's 15 mm diffusing sphere on top of it (BodyDimensions: enclosure 22 mm + sphere radius 7.5 mm
# between the strap and the marker's centre). Assumed: the board's sensors sit 2-12 mm above the strap,
# so the marker's centre is 18-28 mm out from the IMU along the housing's normal, and up to 8 mm to
# either side of it on the board (the breakout is about 30 mm across and the LED need not sit
# above the sensors).
LEVER_ARM_NORMAL_MM = (18.0, 28.0)
LEVER_ARM_LATERAL_MM = 8.0


def climber_lever_arms(climber, mounts, seed: int = 0) -> np.ndarray:
    """Seeded lever arms (4, 3), mm, of the climber's trackers: the marker in each sensor's frame.

    Drawn in the limb frame (:func:`limb_frames`) along the housing's outward normal
    (``LEVER_ARM_NORMAL_MM``: hands the limb frame's z, the back of the wrist; feet the foot marker's
    stand-off direction, :class:`vreelab.sim.climber.BodyDimensions`) plus up to
    ``LEVER_ARM_LATERAL_MM`` across it (both assumed, see there), then turned into the sensor frame
    by the mounting rotation: ``R(q_sensor) r_sensor = R(q_limb) r_limb``.

    Parameters
    ----------
    climber : Climber
    mounts : ndarray of shape (4, 4), each tracker's sensor-to-limb quaternion (:func:`climber_mounts`)
    seed : int

    Returns
    -------
    ndarray of shape (4, 3), mm, sensor frame, trackers in :data:`vreelab.conventions.LIMBS` order
    """
    rng = np.random.default_rng([seed, 5])
    depth = rng.uniform(*LEVER_ARM_NORMAL_MM, 4)
    lateral = rng.uniform(-LEVER_ARM_LATERAL_MM, LEVER_ARM_LATERAL_MM, (4, 2))
    out = np.empty((4, 3))
    for i, name in enumerate(LIMBS):
        if name.endswith("hand"):
            normal = np.array([0.0, 0.0, 1.0])
        else:
            x, z = _foot_rest_axes(climber, i, 1)
            rest = np.stack([x[0], np.cross(z[0], x[0]), z[0]], axis=1)  # limb to wall
            normal = rest.T @ climber._foot[i]["normal"]
        # Two directions across the normal.
        a = _unit(np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0]))
        b = np.cross(normal, a)
        r_limb = depth[i] * normal + lateral[i, 0] * a + lateral[i, 1] * b
        out[i] = quat_rotate(quat_conjugate(mounts[i]), r_limb)
    return out


def tumbling_motion(rate_rad_s: float = 1.0):
    """A tracker turned through all poses for a magnetometer calibration (MotionCal's instruction):
    about the vertical at ``rate_rad_s``, about its own x axis at 0.618 and its own y axis at 0.382
    of it (assumed)."""

    def motion(t):
        t = np.asarray(t, float)
        a, b, c = rate_rad_s * t, 0.618 * rate_rad_s * t, 0.382 * rate_rad_s * t
        zero = 0 * a
        qz = np.stack([np.cos(a / 2), zero, zero, np.sin(a / 2)], axis=1)
        qx = np.stack([np.cos(b / 2), np.sin(b / 2), zero, zero], axis=1)
        qy = np.stack([np.cos(c / 2), zero, np.sin(c / 2), zero], axis=1)
        return quat_multiply(qz, quat_multiply(qx, qy)), np.tile([0.0, 0.0, 1.0], (len(t), 1))

    return motion
