"""The simulated climber: a body of simple solids whose wrist and foot markers climb.

Rebuilds the subject of the thesis' robustness experiments: four active IR
markers on the wrists and feet (thesis 4.3.2 "Active Infrared Markers", 5.1.2
"Wearable Tracker": hand trackers sewn into sweatbands, foot markers on velcro
straps) on a climber whose torso hides the hands from the cameras behind them
(4.3.1: "the visual connection is lost as soon as the climber places the hands
in front of the body", Fig. 4.3a) and whose dead zone the occlusion experiment
maps (6.1.3, 6.4.1, Fig. 6.12: about one third of the shoulder width in front
of the torso when the climber is central).

The body is a torso (two side-by-side capsules, a stadium cross-section), a
head sphere and a capsule per arm, hand, leg and foot segment, sized from
anthropometric fractions of stature. Limbs are two-link chains solved
analytically (elbows and knees point outwards and away from the wall). A
seeded plan of climbing moves drives them: one limb at a time (three points of
contact) reaches or steps to a new hold along a minimum-jerk path (Flash &
Hogan 1985) that lifts off the wall mid-move, pauses to grip, and the pelvis
shifts between moves; some hand moves cross in front of the torso to a hold on
the other side. The feet turn (toe down while stepping, a new yaw on each
foothold, a slow sway while standing: :meth:`Climber.foot_rotations`) for the
trackers' orientations only; the markers and the solids keep the unturned foot.

World frame as everywhere in vreelab (DESIGN.md): mm, origin at the wall
board's upper-left inner corner, x right, y up, z out of the wall towards the
cameras. The climber faces the wall (looks along -z), so their left side is
at -x: the cameras behind them see it on the left, as the climber does.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..conventions import FOOT_INDICES, HAND_INDICES, LIMB_SIDES, LIMBS
from ..rotations import quat_multiply

# World x sign of each limb's side (the climber faces the wall, so its left is the wall's -x).
_SIDE = tuple(-1.0 if side == "left" else 1.0 for side in LIMB_SIDES)

# Segment lengths and widths as fractions of stature H: Winter, "Biomechanics and Motor
# Control of Human Movement", 4th ed. (2009), Fig. 4.1, after Drillis & Contini (1966).
_STATURE_FRACTIONS = {
    "upper_arm_mm": 0.186,  # shoulder joint - elbow
    "forearm_mm": 0.146,  # elbow - wrist
    "hand_mm": 0.108,  # wrist - fingertip
    "thigh_mm": 0.245,  # hip (greater trochanter, 0.530 H) - knee (0.285 H)
    "shank_mm": 0.246,  # knee - ankle (0.039 H)
    "foot_length_mm": 0.152,
    "ankle_height_mm": 0.039,
    "shoulder_width_mm": 0.259,
    "hip_width_mm": 0.191,
    "torso_length_mm": 0.288,  # hip joint height 0.530 H to shoulder height 0.818 H
    "neck_to_head_mm": 0.117,  # shoulder line 0.818 H to the head's centre (chin 0.870 H, vertex 1.0 H)
}


@dataclass(frozen=True)
class BodyDimensions:
    """Sizes of the climber's solids, mm.

    Lengths left at ``None`` are derived from ``stature_mm`` by Winter's
    (2009, Fig. 4.1) fractions of stature (``_STATURE_FRACTIONS``); give a
    value to override one. Radii are of the capsules that stand for the
    segments. The joint centres sit inside the body outline: the shoulder
    joints half a shoulder width minus an upper-arm radius from the midline,
    the hip joints half a hip width minus a thigh radius.

    The wrist marker sits on the back of the wrist (perpendicular to the
    forearm, facing away from the wall and a little up). The foot marker's
    place on the shoe is a parameter: by default on the outer back of the
    heel, facing outwards and back towards the cameras. On top of the instep
    (``foot_marker_from_toe=0.45, foot_marker_direction=(0.5, 0.87, 0.0)``) the
    shin and knee would hide it from the cameras behind the climber much of
    the time (most of a default plan, from its own side's high camera).
    """

    stature_mm: float = 1750.0  # assumed: an adult of average height
    upper_arm_mm: float | None = None  # 0.186 H (Winter Fig. 4.1)
    forearm_mm: float | None = None  # 0.146 H, elbow to wrist joint (ibid.)
    hand_mm: float | None = None  # 0.108 H, wrist to fingertip (ibid.)
    thigh_mm: float | None = None  # 0.245 H (ibid.)
    shank_mm: float | None = None  # 0.246 H (ibid.)
    foot_length_mm: float | None = None  # 0.152 H (ibid.)
    ankle_height_mm: float | None = None  # 0.039 H, ankle joint above the sole (ibid.)
    shoulder_width_mm: float | None = None  # 0.259 H, outer width at the shoulders (ibid.)
    hip_width_mm: float | None = None  # 0.191 H, outer width at the hips; also the torso's width (ibid.)
    torso_length_mm: float | None = None  # 0.288 H, hip joints to shoulder joints (ibid.)
    neck_to_head_mm: float | None = None  # 0.117 H, shoulder line to the head's centre (ibid.)
    torso_depth_mm: float = 240.0  # assumed: typical adult chest depth (front to back)
    head_radius_mm: float = 100.0  # assumed: between half head breadth (~78) and half head height (~114)
    upper_arm_radius_mm: float = 45.0  # assumed: ~28 cm upper-arm circumference
    forearm_radius_mm: float = 38.0  # assumed: ~24 cm mean forearm circumference
    hand_radius_mm: float = 25.0  # assumed: a closed hand on a hold, ~50 mm thick
    thigh_radius_mm: float = 75.0  # assumed: ~47 cm mean thigh circumference
    shank_radius_mm: float = 50.0  # assumed: ~31 cm mean calf circumference
    foot_radius_mm: float = 40.0  # assumed: a climbing shoe ~80 mm high at the instep
    wrist_marker_offset_mm: float = 50.0  # assumed: wrist half-thickness 20 + enclosure 22 + sphere 7.5
    foot_marker_standoff_mm: float = 22.0  # assumed: tracker enclosure between shoe and sphere
    foot_marker_from_toe: float = 0.8  # assumed: place along the foot, fraction of its length from the toe
    foot_marker_direction: tuple[float, float, float] = (0.7, 0.3, 0.7)  # assumed: (outward, up, back)
    marker_radius_mm: float = 7.5  # 15 mm diffusing sphere (DESIGN.md, thesis 5.1.2)

    def __post_init__(self):
        if not np.isfinite(self.stature_mm) or self.stature_mm <= 0:
            raise ValueError(f"stature_mm must be a positive length, got {self.stature_mm!r}")
        for name, fraction in _STATURE_FRACTIONS.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, fraction * float(self.stature_mm))
        for f in fields(self):
            if f.name.startswith("foot_marker_"):
                continue
            value = getattr(self, f.name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{f.name} must be a positive length in mm, got {value!r}")
        if not np.isfinite(self.foot_marker_standoff_mm) or self.foot_marker_standoff_mm < 0:
            raise ValueError("foot_marker_standoff_mm must be a non-negative length in mm")
        if not 0.0 <= self.foot_marker_from_toe <= 1.0:
            raise ValueError("foot_marker_from_toe must be a fraction of the foot length in [0, 1]")
        direction = np.asarray(self.foot_marker_direction, float)
        if direction.shape != (3,) or not np.all(np.isfinite(direction)) or not np.any(direction):
            raise ValueError("foot_marker_direction must be three finite numbers (outward, up, back)")
        if self.shoulder_offset_mm <= 0:
            raise ValueError("shoulder_width_mm must exceed twice upper_arm_radius_mm")
        if self.hip_offset_mm <= 0:
            raise ValueError("hip_width_mm must exceed twice thigh_radius_mm")
        if self.torso_offset_mm < 0:
            raise ValueError("hip_width_mm (the torso's width) must be at least torso_depth_mm")

    @property
    def torso_radius_mm(self) -> float:
        """Radius of the two torso capsules: half the torso depth, mm."""
        return 0.5 * self.torso_depth_mm

    @property
    def torso_offset_mm(self) -> float:
        """x offset of each torso capsule's axis from the midline, mm (the torso is hip_width_mm wide)."""
        return 0.5 * self.hip_width_mm - self.torso_radius_mm

    @property
    def shoulder_offset_mm(self) -> float:
        """Shoulder joint centre's distance from the midline, mm."""
        return 0.5 * self.shoulder_width_mm - self.upper_arm_radius_mm

    @property
    def hip_offset_mm(self) -> float:
        """Hip joint centre's distance from the midline, mm."""
        return 0.5 * self.hip_width_mm - self.thigh_radius_mm


@dataclass(frozen=True)
class MotionParameters:
    """How the simulated climber moves; ranges are (low, high) of uniform draws.

    The thesis gives no motion figures, so every number here is a choice.
    The plan is a sequence of move cycles: the pelvis leans towards the next
    position, both hands move (one at a time), the body follows, both feet
    step, the body follows again, and sometimes the climber rests. Speeds are
    peak marker speeds of one move (a minimum-jerk move peaks at 1.875 times
    its mean speed); durations follow from the path and the drawn peak speed,
    so hand moves of 250-600 mm take about 0.25-1.4 s. A cross-through cycle
    starts with the trailing hand crossing in front of the torso to a hold on
    the side of travel and the next cycle starts by uncrossing it.
    """

    peak_hand_speed_mm_s: float = 2000.0  # assumed limit ("up to about 2 m/s"): fast reaches, no dynos
    min_hand_speed_mm_s: float = 800.0  # assumed: slowest reach peak speed
    foot_speed_range_mm_s: tuple[float, float] = (500.0, 1200.0)  # assumed: feet are placed with care
    body_speed_range_mm_s: tuple[float, float] = (200.0, 450.0)  # assumed: peak pelvis speed of a shift
    hand_reach_range_mm: tuple[float, float] = (250.0, 600.0)  # assumed: hand travel of one move
    foot_step_range_mm: tuple[float, float] = (150.0, 450.0)  # assumed: foot travel of one step
    body_step_range_mm: tuple[float, float] = (150.0, 350.0)  # assumed: pelvis progress per move cycle
    hand_lift_range_mm: tuple[float, float] = (50.0, 100.0)  # assumed: hand leaves the wall mid-move
    foot_lift_range_mm: tuple[float, float] = (30.0, 80.0)  # assumed: toe leaves the wall mid-step
    grip_pause_range_s: tuple[float, float] = (0.2, 0.8)  # assumed: settling a grip or a foot
    rest_probability: float = 0.25  # assumed: chance of a rest after a move cycle
    rest_range_s: tuple[float, float] = (1.0, 3.0)  # assumed: rest (shaking out, looking) duration
    cross_through_probability: float = 0.2  # assumed: chance a move cycle starts with a cross-through
    min_move_duration_s: float = 0.2  # assumed: shortest limb move or shift
    max_torso_roll_rad: float = 0.15  # assumed: sideways lean of the torso (about 9 degrees)
    torso_wall_distance_mm: float = 250.0  # assumed: wall to the torso's front (chest) surface
    hand_hold_depth_mm: float = 40.0  # assumed: grip point of a hold in front of the wall
    foot_hold_depth_mm: float = 25.0  # assumed: toe contact point on a foothold
    reach_fraction: float = 0.92  # assumed: longest planned limb extension, fraction of full reach
    pelvis_x_range_mm: tuple[float, float] = (-900.0, 900.0)  # keeps all markers on the 3 m wall
    pelvis_y_range_mm: tuple[float, float] = (-750.0, 250.0)  # feet above the floor, hands below the top
    # How the feet turn (the tracker's orientation only: Climber.foot_rotations). Ankle range of
    # motion (AAOS normal values, Greene & Heckman 1994): plantarflexion 0-50 deg, dorsiflexion 0-20,
    # inversion 0-35, eversion 0-15; each figure below stays well inside it.
    foot_step_pitch_range_deg: tuple[float, float] = (10.0, 30.0)  # assumed: toe down mid-step
    foot_yaw_deg: float = 20.0  # assumed: turned in or out (hip and ankle) on each foothold (edging)
    foot_sway_deg: float = 3.0  # assumed: roll and pitch while standing on a hold (smearing, weight shifts)
    foot_sway_frequency_range_hz: tuple[float, float] = (0.1, 0.4)  # assumed: slow, as weight shifts are

    def __post_init__(self):
        positive = ("peak_hand_speed_mm_s", "min_hand_speed_mm_s", "min_move_duration_s",
                    "torso_wall_distance_mm")
        for name in positive:
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if self.min_hand_speed_mm_s > self.peak_hand_speed_mm_s:
            raise ValueError("min_hand_speed_mm_s must not exceed peak_hand_speed_mm_s")
        for f in fields(self):
            if not f.name.endswith("_range_mm_s") and not f.name.endswith(("_range_mm", "_range_s")):
                continue
            low, high = getattr(self, f.name)
            lowest = -np.inf if f.name.startswith("pelvis") else 0.0
            if not (np.isfinite(low) and np.isfinite(high) and lowest <= low <= high):
                raise ValueError(f"{f.name} must be an ordered (low, high) pair, got {(low, high)!r}")
        for name in ("rest_probability", "cross_through_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1]")
        if not 0.3 < self.reach_fraction < 1.0:
            raise ValueError("reach_fraction must lie in (0.3, 1)")
        if not 0.0 <= self.max_torso_roll_rad < 0.5:
            raise ValueError("max_torso_roll_rad must lie in [0, 0.5)")
        if self.foot_speed_range_mm_s[1] > self.peak_hand_speed_mm_s:
            raise ValueError("foot_speed_range_mm_s must stay below peak_hand_speed_mm_s")
        for name, limit in (("foot_step_pitch_range_deg", 50.0), ("foot_sway_frequency_range_hz", 5.0)):
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high) and 0.0 <= low <= high <= limit):
                raise ValueError(f"{name} must be an ordered (low, high) pair in [0, {limit}], "
                                 f"got {(low, high)!r}")
        for name, limit in (("foot_yaw_deg", 45.0), ("foot_sway_deg", 15.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.0 <= value <= limit):
                raise ValueError(f"{name} must lie in [0, {limit}] degrees, got {value!r}")


@dataclass(frozen=True, eq=False)
class Solids:
    """The body as capsules and spheres at one instant.

    Attributes
    ----------
    capsule_a, capsule_b : ndarray of shape (K, 3)
        Ends of each capsule's axis, mm.
    capsule_radius : ndarray of shape (K,)
        mm.
    sphere_center : ndarray of shape (M, 3)
        mm.
    sphere_radius : ndarray of shape (M,)
        mm.
    capsule_names, sphere_names : tuple of str
        One name per capsule / sphere (``"torso_left"``, ``"left_forearm"``, ``"head"``, ...).
    """

    capsule_a: np.ndarray
    capsule_b: np.ndarray
    capsule_radius: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: np.ndarray
    capsule_names: tuple[str, ...]
    sphere_names: tuple[str, ...]


@dataclass(frozen=True)
class Move:
    """One entry of a climber's plan.

    Attributes
    ----------
    kind : str
        ``"reach"`` (a hand to a new hold), ``"cross"`` (a hand across the
        front of the torso to a hold on the other side), ``"step"`` (a foot to
        a new foothold) or ``"shift"`` (the pelvis moves, all limbs hold on).
    limb : str
        A name of :data:`vreelab.conventions.LIMBS`, or ``"pelvis"`` for a shift.
    start_s, end_s : float
        s.
    distance_mm : float
        Straight distance the limb's contact point (or the pelvis) travels.
    peak_speed_mm_s : float
        Planned peak speed of the limb's marker (of the pelvis for a shift).
    """

    kind: str
    limb: str
    start_s: float
    end_s: float
    distance_mm: float
    peak_speed_mm_s: float


#: Half the step of the central differences of :meth:`Climber.marker_velocities`, s.
_VELOCITY_STEP_S = 1e-4


def _min_jerk(tau):
    """Minimum-jerk position profile s(tau) on [0, 1] (Flash & Hogan 1985)."""
    return tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))


class _Timeline:
    """A piecewise minimum-jerk trajectory: rest, move, rest, ... evaluated for many times at once.

    Move m goes from ``p0[m]`` at ``t0[m]`` to ``p1[m]`` at ``t1[m]`` and bulges by
    ``lift[m]`` at mid-move (``4 s (1 - s)``); between moves the value rests at the
    last end. The first entry is a zero-length move before t = 0 holding the start.
    """

    def __init__(self, start):
        start = np.asarray(start, float)
        self.t0, self.t1 = [-2.0], [-1.0]
        self.p0, self.p1 = [start], [start]
        self.lift = [np.zeros_like(start)]

    @property
    def end(self) -> np.ndarray:
        return self.p1[-1]

    def add(self, t0, t1, p1, lift=None):
        self.t0.append(float(t0))
        self.t1.append(float(t1))
        self.p0.append(self.p1[-1])
        self.p1.append(np.asarray(p1, float))
        self.lift.append(np.zeros_like(self.p1[-1]) if lift is None else np.asarray(lift, float))

    def freeze(self):
        self.t0, self.t1 = np.array(self.t0), np.array(self.t1)
        self.p0, self.p1, self.lift = np.array(self.p0), np.array(self.p1), np.array(self.lift)

    def __call__(self, t):
        i = np.maximum(np.searchsorted(self.t0, t, side="right") - 1, 0)
        tau = np.clip((t - self.t0[i]) / (self.t1[i] - self.t0[i]), 0.0, 1.0)
        s = _min_jerk(tau)[:, None]
        return self.p0[i] + s * (self.p1[i] - self.p0[i]) + 4.0 * s * (1.0 - s) * self.lift[i]


def _normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _two_link(root, target, a, b, pole):
    """Analytic two-link inverse kinematics (shoulder-elbow-wrist, hip-knee-ankle).

    Parameters
    ----------
    root, target : ndarray of shape (T, 3)
        Proximal joint and wanted distal joint, mm.
    a, b : float
        Proximal and distal segment lengths, mm.
    pole : ndarray of shape (3,)
        Direction the middle joint bends towards.

    Returns
    -------
    middle, distal : ndarray of shape (T, 3)
        Elbow/knee and wrist/ankle, mm; the target is pulled onto the reachable
        shell when it lies beyond ``a + b`` or nearer than ``|a - b|``.
    """
    v = target - root
    d = np.linalg.norm(v, axis=-1, keepdims=True)
    u = v / np.maximum(d, 1e-9)
    d = np.clip(d, abs(a - b) + 1e-6, (a + b) * (1.0 - 1e-9))
    x = (a * a - b * b + d * d) / (2.0 * d)
    h = np.sqrt(np.maximum(a * a - x * x, 0.0))
    w = _normalize(pole - np.sum(pole * u, axis=-1, keepdims=True) * u)
    return root + x * u + h * w, root + d * u


class Climber:
    """A seeded climber on the wall: a motion plan, its joints, markers and solids.

    Parameters
    ----------
    dimensions : BodyDimensions, optional
        Default: the defaults of :class:`BodyDimensions`.
    motion : MotionParameters, optional
        Default: the defaults of :class:`MotionParameters`.
    duration_s : float
        Length of the plan, s; before 0 the climber holds the first pose,
        after the plan's end the last one.
    seed : int
        Seed of the numpy Generator that draws the plan.

    Attributes
    ----------
    plan : tuple of Move
        The moves in time order.
    """

    def __init__(self, dimensions: BodyDimensions | None = None, motion: MotionParameters | None = None,
                 duration_s: float = 60.0, seed: int = 0):
        dimensions = BodyDimensions() if dimensions is None else dimensions
        motion = MotionParameters() if motion is None else motion
        if not isinstance(dimensions, BodyDimensions):
            raise ValueError("dimensions must be a BodyDimensions")
        if not isinstance(motion, MotionParameters):
            raise ValueError("motion must be a MotionParameters")
        if not np.isfinite(duration_s) or duration_s <= 0:
            raise ValueError(f"duration_s must be positive, got {duration_s!r}")
        self.dimensions, self.motion = dimensions, motion
        self.duration_s, self.seed = float(duration_s), seed
        self._setup_geometry()
        self._plan(np.random.default_rng(seed))
        # The feet's turns draw from their own stream: the plan (and so every marker) stays as it was.
        self._draw_foot_turns(np.random.default_rng(None if seed is None else [int(seed), 18]))

    # ----------------------------------------------------------------- geometry
    def _setup_geometry(self):
        dims, m = self.dimensions, self.motion
        self._torso_z = m.torso_wall_distance_mm + dims.torso_radius_mm
        arm, leg = (dims.upper_arm_mm, dims.forearm_mm), (dims.thigh_mm, dims.shank_mm)
        self._lengths = [arm if i in HAND_INDICES else leg for i in range(4)]
        # Elbows drop down and out, knees turn out and away from the wall (assumed). The
        # elbow's pole has almost no depth so that it is never near parallel to an arm,
        # whose hand is always nearer the wall than its shoulder.
        self._poles = [_normalize(np.array([0.8 * s, -0.6, 0.1]) if i in HAND_INDICES
                                  else np.array([0.7 * s, 0.1, 0.7])) for i, s in enumerate(_SIDE)]
        # The hand hangs from its grip: the wrist is half a hand length below and out from it (assumed).
        self._grip_to_wrist = 0.5 * dims.hand_mm * _normalize(np.array([0.0, -0.8, 0.6]))
        # Feet point into the wall, turned out by 15 degrees, toes 10 degrees up (assumed).
        turn, pitch = np.radians(15.0), np.radians(10.0)
        self._foot = {}
        for i in FOOT_INDICES:
            s = _SIDE[i]
            f = np.array([s * np.sin(turn) * np.cos(pitch), np.sin(pitch), -np.cos(turn) * np.cos(pitch)])
            up = _normalize(np.array([0.0, 1.0, 0.0]) - f[1] * f)
            outward = np.cross(f, up)
            outward *= np.sign(outward[0]) * s
            r, length = dims.foot_radius_mm, dims.foot_length_mm
            # The ankle joint stands a quarter of the foot length in front of the heel (assumed).
            ankle = -0.75 * length * f + dims.ankle_height_mm * up
            # The foot marker stands off the shoe's surface along its direction in the foot frame.
            w_out, w_up, w_back = dims.foot_marker_direction
            normal = _normalize(w_out * outward + w_up * up - w_back * f)
            standoff = r + dims.foot_marker_standoff_mm + dims.marker_radius_mm
            marker = -dims.foot_marker_from_toe * length * f + r * up + standoff * normal
            self._foot[i] = {"ankle": ankle, "marker": marker, "heel": -(length - r) * f + r * up,
                             "toe": -r * f + r * up, "normal": normal}
        # The back of the wrist faces away from the wall and a little up.
        self._dorsal = _normalize(np.array([0.0, 0.25, 1.0]))

    def _frame(self, q):
        """Pelvis centre, torso up axis and right axis for body states q (..., 3) = (x, y, roll)."""
        roll = q[..., 2]
        zeros = np.zeros_like(roll)
        up = np.stack([-np.sin(roll), np.cos(roll), zeros], axis=-1)
        right = np.stack([np.cos(roll), np.sin(roll), zeros], axis=-1)
        pelvis = np.stack([q[..., 0], q[..., 1], zeros + self._torso_z], axis=-1)
        return pelvis, up, right

    def _root_offsets(self, roll):
        """Limb roots (shoulders, hips) relative to the pelvis for one roll angle: (4, 3)."""
        dims = self.dimensions
        up = np.array([-np.sin(roll), np.cos(roll), 0.0])
        right = np.array([np.cos(roll), np.sin(roll), 0.0])
        out = np.empty((4, 3))
        for i, s in enumerate(_SIDE):
            if i in HAND_INDICES:
                out[i] = dims.torso_length_mm * up + s * dims.shoulder_offset_mm * right
            else:
                out[i] = s * dims.hip_offset_mm * right
        return out

    def _ik_target(self, i, contact):
        """Wrist (hands) or ankle (feet) wanted for a contact point (grip or toe) (..., 3)."""
        return contact + (self._grip_to_wrist if i in HAND_INDICES else self._foot[i]["ankle"])

    def _pose(self, q, contacts):
        """All joints and markers for body states q (T, 3) and contacts (T, 4, 3)."""
        dims = self.dimensions
        pelvis, up, right = self._frame(q)
        neck = pelvis + dims.torso_length_mm * up
        joints = {"pelvis": pelvis, "neck": neck, "head": neck + dims.neck_to_head_mm * up}
        markers = np.empty_like(contacts)
        for i, s in enumerate(_SIDE):
            side = LIMB_SIDES[i]
            a, b = self._lengths[i]
            if i in HAND_INDICES:
                root = neck + s * dims.shoulder_offset_mm * right
                elbow, wrist = _two_link(root, self._ik_target(i, contacts[:, i]), a, b, self._poles[i])
                forearm = (wrist - elbow) / b
                along = np.sum(self._dorsal * forearm, axis=-1, keepdims=True)
                dorsal = _normalize(self._dorsal - along * forearm)
                markers[:, i] = wrist + dims.wrist_marker_offset_mm * dorsal
                joints.update({f"{side}_shoulder": root, f"{side}_elbow": elbow, f"{side}_wrist": wrist,
                               f"{side}_grip": wrist - self._grip_to_wrist})
            else:
                root = pelvis + s * dims.hip_offset_mm * right
                knee, ankle = _two_link(root, self._ik_target(i, contacts[:, i]), a, b, self._poles[i])
                toe_point = ankle - self._foot[i]["ankle"]
                markers[:, i] = toe_point + self._foot[i]["marker"]
                joints.update({f"{side}_hip": root, f"{side}_knee": knee, f"{side}_ankle": ankle,
                               f"{side}_toe": toe_point})
        return joints, markers

    # --------------------------------------------------------------- planning
    def _reach_limits(self, i, dz):
        """Planned in-wall-plane distance limits (low, high) from root to IK target, given their z gap."""
        a, b = self._lengths[i]
        high = self.motion.reach_fraction * (a + b)
        low = 0.35 * (a + b)  # assumed: no tighter tuck than this
        return np.sqrt(max(low * low - dz * dz, 0.0)), np.sqrt(max(high * high - dz * dz, 1.0))

    def _roll_for(self, contacts):
        """Sideways lean of the torso towards where the hands are relative to the feet, rad."""
        hands, feet = contacts[list(HAND_INDICES)].mean(axis=0), contacts[list(FOOT_INDICES)].mean(axis=0)
        lean = np.arctan2(hands[0] - feet[0], max(hands[1] - feet[1], 1.0))
        limit = self.motion.max_torso_roll_rad
        return -float(np.clip(0.5 * lean, -limit, limit))

    def _violation(self, q, contacts):
        """Largest reach-limit violation (mm, <= 0 when all four contacts are comfortable)."""
        pelvis = np.array([q[0], q[1], self._torso_z])
        offsets = self._root_offsets(q[2])
        worst = -np.inf
        for i in range(4):
            v = self._ik_target(i, contacts[i]) - (pelvis + offsets[i])
            low, high = self._reach_limits(i, v[2])
            n = np.hypot(v[0], v[1])
            worst = max(worst, n - high, low - n)
        return worst

    def _fit_body(self, xy, contacts):
        """Body state nearest ``xy`` (alternating projections) from which all contacts are in reach."""
        roll = self._roll_for(contacts)
        offsets = self._root_offsets(roll)
        xy = np.array(xy, float)
        for _ in range(100):
            moved = 0.0
            for i in range(4):
                v = self._ik_target(i, contacts[i]) - (np.array([xy[0], xy[1], self._torso_z]) + offsets[i])
                low, high = self._reach_limits(i, v[2])
                n = np.hypot(v[0], v[1])
                step = n - high if n > high else (n - low if n < low else 0.0)
                if step:
                    xy += step * v[:2] / max(n, 1e-9)
                    moved = max(moved, abs(step))
            if moved < 1e-3:
                break
        return np.array([xy[0], xy[1], roll])

    def _centred_xy(self, contacts):
        """Pelvis position between and below the hands and above the feet, mm (x, y)."""
        hands, feet = contacts[list(HAND_INDICES)].mean(axis=0), contacts[list(FOOT_INDICES)].mean(axis=0)
        # Nominal gaps: grip 360 mm above the shoulders, toes 650 mm below the hips (see _nominal_contact).
        y = 0.5 * (hands[1] - self.dimensions.torso_length_mm - 360.0) + 0.5 * (feet[1] + 650.0)
        return np.array([0.5 * (hands[0] + feet[0]), y])

    def _clamp_contact(self, i, q, contact):
        """Pull a new hold into comfortable reach of limb i from body state q, keeping its depth."""
        pelvis = np.array([q[0], q[1], self._torso_z])
        root = pelvis + self._root_offsets(q[2])[i]
        v = self._ik_target(i, contact) - root
        low, high = self._reach_limits(i, v[2])
        low, high = low * 1.02 + 1.0, high * 0.98  # slack for the next body shift
        n = np.hypot(v[0], v[1])
        limited = np.clip(n, low, high)
        out = contact.copy()
        direction = v[:2] / n if n > 1e-9 else np.array([0.0, -1.0 if i in FOOT_INDICES else 1.0])
        out[:2] += (limited - n) * direction
        return out

    def _nominal_contact(self, i, q, rng, cross=False):
        """A comfortable new hold for limb i around the body state q (roll ignored)."""
        dims, m = self.dimensions, self.motion
        s = _SIDE[i]
        x, y = q[0], q[1]
        if i in HAND_INDICES:
            shoulder_y = y + dims.torso_length_mm
            if cross:
                # Across the front of the torso to a hold on the other side, about shoulder high.
                cx = x - s * rng.uniform(120.0, 320.0)
                cy = shoulder_y + rng.uniform(-300.0, 50.0)
            else:
                cx = x + s * (dims.shoulder_offset_mm + rng.uniform(-60.0, 160.0))
                cy = shoulder_y + rng.uniform(250.0, 480.0)
            return np.array([cx, cy, m.hand_hold_depth_mm])
        cx = x + s * (dims.hip_offset_mm + rng.uniform(40.0, 240.0))
        cy = y - rng.uniform(560.0, 740.0)
        return np.array([cx, cy, m.foot_hold_depth_mm])

    def _limb_path(self, i, q, c0, c1, lift, n=1025):
        """Marker path (n, 3) of limb i moving from c0 to c1 with the body held at q."""
        tau = np.linspace(0.0, 1.0, n)
        s = _min_jerk(tau)[:, None]
        path = c0 + s * (c1 - c0) + 4.0 * s * (1.0 - s) * lift
        contacts = np.broadcast_to(self._contacts_now, (n, 4, 3)).copy()
        contacts[:, i] = path
        _, markers = self._pose(np.broadcast_to(q, (n, 3)), contacts)
        return markers[:, i]

    def _plan(self, rng):
        m = self.motion
        x_lo, x_hi = m.pelvis_x_range_mm
        y_lo, y_hi = m.pelvis_y_range_mm
        q = np.array([rng.uniform(0.3 * x_lo, 0.3 * x_hi), y_lo + 0.1 * (y_hi - y_lo), 0.0])
        contacts = np.array([self._nominal_contact(i, q, rng) for i in range(4)])
        q = self._fit_body(q[:2], contacts)
        self._contacts_now = contacts
        self._limbs = [_Timeline(c) for c in contacts]
        self._body = _Timeline(q)
        plan: list[Move] = []
        t = 0.0
        goal = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
        crossed_hand = None

        def shift(q_from, xy_goal):
            nonlocal t
            q_to = self._fit_body(xy_goal, self._contacts_now)
            for fraction in (1.0, 0.75, 0.5, 0.25, 0.0):
                q_try = q_from + fraction * (q_to - q_from)
                if all(self._violation(q_from + f * (q_try - q_from), self._contacts_now) <= 1e-6
                       for f in np.linspace(0.0, 1.0, 9)[1:]):
                    break
            distance = float(np.hypot(*(q_try[:2] - q_from[:2])))
            if distance < 5.0 and abs(q_try[2] - q_from[2]) < 1e-3:
                return q_from
            speed = rng.uniform(*m.body_speed_range_mm_s)
            duration = max(1.875 * distance / speed, m.min_move_duration_s)
            self._body.add(t, t + duration, q_try)
            plan.append(Move("shift", "pelvis", float(t), float(t + duration), distance,
                             1.875 * distance / duration))
            t += duration
            return q_try

        def move(i, q_now, wanted, kind):
            nonlocal t
            c0 = self._contacts_now[i]
            low, high = m.hand_reach_range_mm if i in HAND_INDICES else m.foot_step_range_mm
            delta = wanted - c0
            n = np.hypot(delta[0], delta[1])
            if n < low:  # every move travels at least the shortest reach
                direction = delta[:2] / n if n > 1e-6 else np.array([0.0, 1.0])
                wanted = c0.copy()
                wanted[:2] += low * direction
            elif n > high:
                wanted = c0 + delta * (high / n)
            c1 = self._clamp_contact(i, q_now, wanted)
            distance = float(np.linalg.norm(c1 - c0))
            if distance < 30.0:
                return
            lift_range = m.hand_lift_range_mm if i in HAND_INDICES else m.foot_lift_range_mm
            lift = np.array([0.0, 0.0, rng.uniform(*lift_range)])
            if i in HAND_INDICES:
                speed = rng.uniform(m.min_hand_speed_mm_s, m.peak_hand_speed_mm_s)
            else:
                speed = rng.uniform(*m.foot_speed_range_mm_s)
            path = self._limb_path(i, q_now, c0, c1, lift)
            path_speed = np.max(np.linalg.norm(np.diff(path, axis=0), axis=-1)) * (len(path) - 1)
            duration = max(path_speed / speed, m.min_move_duration_s)
            self._limbs[i].add(t, t + duration, c1, lift)
            plan.append(Move(kind, LIMBS[i], float(t), float(t + duration), distance,
                             float(path_speed / duration)))
            contacts_next = self._contacts_now.copy()
            contacts_next[i] = c1
            self._contacts_now = contacts_next
            t += duration + rng.uniform(*m.grip_pause_range_s)

        while t < self.duration_s:
            # Walk the pelvis towards a goal anywhere on the wall, a step per cycle.
            to_goal = goal - q[:2]
            if np.hypot(*to_goal) < m.body_step_range_mm[1]:
                goal = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
                to_goal = goal - q[:2]
            heading = np.arctan2(to_goal[1], to_goal[0]) + rng.uniform(-0.5, 0.5)
            step = rng.uniform(*m.body_step_range_mm) * np.array([np.cos(heading), np.sin(heading)])
            xy_target = np.clip(q[:2] + step, [x_lo, y_lo], [x_hi, y_hi])
            q_target = np.array([xy_target[0], xy_target[1], 0.0])
            lead = 0 if step[0] < 0 else 2  # the hand and foot on the side of travel lead
            cross = rng.random() < m.cross_through_probability
            # A cross-through: the trailing hand crosses in front of the torso to a hold on the
            # side of travel, then the leading hand moves on beyond it.
            hands = [2 - lead, lead] if cross else [lead, 2 - lead]
            uncross = crossed_hand is not None and not cross
            if uncross:  # the next cycle starts by uncrossing
                hands = [crossed_hand, 2 - crossed_hand]
            crossed_hand = hands[0] if cross else None
            feet = [lead + 1, 3 - lead]
            order = hands + feet if step[1] >= -50.0 or uncross else feet + hands
            q = shift(q, q[:2] + 0.4 * (xy_target - q[:2]))  # lean into the move
            for k, i in enumerate(order):
                crossing = cross and i == hands[0]
                wanted = self._nominal_contact(i, q_target, rng, cross=crossing)
                if cross and i == hands[1]:  # stay beyond the crossed hand
                    s = _SIDE[i]
                    wanted[0] = s * max(s * wanted[0], s * self._contacts_now[hands[0], 0] + 100.0)
                move(i, q, wanted, "cross" if crossing else ("reach" if i in HAND_INDICES else "step"))
                if k in (1, 3):  # after both hands, and after both feet, the body follows
                    q = shift(q, 0.5 * (xy_target + self._centred_xy(self._contacts_now)))
            if rng.random() < m.rest_probability:
                t += rng.uniform(*m.rest_range_s)
        for timeline in (*self._limbs, self._body):
            timeline.freeze()
        self.plan: tuple[Move, ...] = tuple(plan)
        del self._contacts_now

    def _draw_foot_turns(self, rng):
        """Per foot: the toe-down pitch of each step, the yaw after each step, the sway's sinusoids."""
        m = self.motion
        self._turns = []
        for i in FOOT_INDICES:
            n = len(self._limbs[i].t0)  # the first entry is the start pose (no step)
            pitch = np.radians(rng.uniform(*m.foot_step_pitch_range_deg, n))
            yaw = np.radians(rng.uniform(-m.foot_yaw_deg, m.foot_yaw_deg, n))
            pitch[0], yaw[0] = 0.0, 0.0  # the start pose is today's rest frame
            # Two sinusoids per axis (roll, pitch), their amplitudes summing to foot_sway_deg.
            frequency = rng.uniform(*m.foot_sway_frequency_range_hz, (2, 2))
            phase = rng.uniform(0.0, 2.0 * np.pi, (2, 2))
            self._turns.append({"pitch": pitch, "yaw": yaw, "frequency": frequency, "phase": phase})

    # ----------------------------------------------------------------- public
    def foot_rotations(self, t):
        """How each foot is turned from its rest frame at time(s) t: yaw, pitch and roll.

        The rest frame is the foot's fixed frame (x heel to toe, z up from the sole, y = z x x, the
        frame of :func:`vreelab.sim.imu.limb_frames`); the rotation is in that frame (the turned frame
        is ``rest * q``), ``q = q_z(yaw) q_y(pitch) q_x(roll)``, about the foot's marker. During a
        step the toe points down (a positive pitch about y, peaking mid-step at a drawn angle of
        ``foot_step_pitch_range_deg``) while the yaw moves to a new drawn angle (within
        ``+-foot_yaw_deg``) held until the next step; while the foot stands on a hold it rolls and
        pitches by up to ``foot_sway_deg`` (slow sinusoids, faded in over the first second and out
        during each step). Every profile is a minimum-jerk blend, so the orientation is twice
        continuously differentiable (as the IMU's accelerometer needs for the lever arm).

        Only the trackers' orientations turn: the markers' paths and the occluding solids (the foot
        capsule from heel to toe) stay those of the unturned foot (the feet's solids are left as they
        were, so the IR frames do not change).

        Parameters
        ----------
        t : float or array_like of shape (T,)
            s.

        Returns
        -------
        ndarray of shape (2, 4) for a scalar t, else (T, 2, 4): unit quaternions (w, x, y, z), feet in
        :data:`vreelab.conventions.FOOT_INDICES` order.
        """
        times = np.asarray(t, float)
        if times.ndim > 1:
            raise ValueError("t must be a scalar or a 1-D array of times in s")
        flat = np.atleast_1d(times)
        fade_in = _min_jerk(np.clip(flat / 1.0, 0.0, 1.0))  # assumed: the sway starts over 1 s
        out = []
        for k, i in enumerate(FOOT_INDICES):
            timeline, turns = self._limbs[i], self._turns[k]
            j = np.maximum(np.searchsorted(timeline.t0, flat, side="right") - 1, 0)
            s = _min_jerk(np.clip((flat - timeline.t0[j]) / (timeline.t1[j] - timeline.t0[j]), 0.0, 1.0))
            bump = 4.0 * s * (1.0 - s)  # 0 at rest, 1 mid-step
            yaw_from = turns["yaw"][np.maximum(j - 1, 0)]
            yaw = np.where(j > 0, yaw_from + s * (turns["yaw"][j] - yaw_from), 0.0)
            sway = np.radians(self.motion.foot_sway_deg) * 0.5 * (fade_in * (1.0 - bump))[:, None] * np.sum(
                np.sin(2.0 * np.pi * turns["frequency"][None] * flat[:, None, None] + turns["phase"][None]),
                axis=2)  # (T, 2): roll, pitch
            pitch = turns["pitch"][j] * bump + sway[:, 1]
            roll = sway[:, 0]
            zero = np.zeros_like(flat)
            qz = np.stack([np.cos(yaw / 2), zero, zero, np.sin(yaw / 2)], axis=1)
            qy = np.stack([np.cos(pitch / 2), zero, np.sin(pitch / 2), zero], axis=1)
            qx = np.stack([np.cos(roll / 2), np.sin(roll / 2), zero, zero], axis=1)
            out.append(quat_multiply(qz, quat_multiply(qy, qx)))
        q = np.stack(out, axis=1)
        return q[0] if times.ndim == 0 else q

    def _state(self, t):
        """Body states (T, 3) and contact points (T, 4, 3) at times t (T,)."""
        contacts = np.stack([limb(t) for limb in self._limbs], axis=1)
        return self._body(t), contacts

    def marker_positions(self, t):
        """Marker centres at time(s) t.

        Parameters
        ----------
        t : float or array_like of shape (T,)
            s.

        Returns
        -------
        ndarray of shape (4, 3) for a scalar t, else (T, 4, 3), mm, world frame,
        markers in :data:`vreelab.conventions.LIMBS` order.
        """
        times = np.asarray(t, float)
        if times.ndim > 1:
            raise ValueError("t must be a scalar or a 1-D array of times in s")
        _, markers = self._pose(*self._state(np.atleast_1d(times)))
        return markers[0] if times.ndim == 0 else markers

    def marker_velocities(self, t):
        """Marker velocities at time(s) t, mm/s, shaped like :meth:`marker_positions`.

        Central differences over +-0.1 ms: the trajectories are twice
        continuously differentiable (minimum-jerk pieces that start and end at
        rest), so the error stays below about 0.01 mm/s.
        """
        return self.markers_and_velocities(t)[1]

    def markers_and_velocities(self, t):
        """:meth:`marker_positions` and :meth:`marker_velocities` at time(s) t, from one pass.

        Parameters
        ----------
        t : float or array_like of shape (T,)
            s.

        Returns
        -------
        positions : ndarray of shape (4, 3) for a scalar t, else (T, 4, 3), mm
        velocities : ndarray shaped like ``positions``, mm/s
        """
        times = np.asarray(t, float)
        if times.ndim > 1:
            raise ValueError("t must be a scalar or a 1-D array of times in s")
        flat = np.atleast_1d(times)
        n = len(flat)
        markers = self.marker_positions(np.concatenate([flat, flat + _VELOCITY_STEP_S,
                                                        flat - _VELOCITY_STEP_S]))
        velocities = (markers[n:2 * n] - markers[2 * n:]) / (2.0 * _VELOCITY_STEP_S)
        if times.ndim == 0:
            return markers[0], velocities[0]
        return markers[:n], velocities

    def joints(self, t) -> dict[str, np.ndarray]:
        """Joint centres at time(s) t.

        Keys: ``pelvis`` (midway between the hip joints), ``neck`` (midway
        between the shoulder joints), ``head`` (its centre), and per side
        (``left_``/``right_``) ``shoulder``, ``elbow``, ``wrist``, ``grip`` (the
        hand's contact point), ``hip``, ``knee``, ``ankle``, ``toe`` (the foot's
        contact point).

        Parameters
        ----------
        t : float or array_like of shape (T,)
            s.

        Returns
        -------
        dict of str -> ndarray of shape (3,) for a scalar t, else (T, 3), mm, world frame.
        """
        times = np.asarray(t, float)
        if times.ndim > 1:
            raise ValueError("t must be a scalar or a 1-D array of times in s")
        joints, _ = self._pose(*self._state(np.atleast_1d(times)))
        return {name: value[0] for name, value in joints.items()} if times.ndim == 0 else joints

    def solids(self, t: float) -> Solids:
        """The body at time t (s) as capsules and a head sphere (see :class:`Solids`).

        Capsules: ``torso_left``, ``torso_right`` (from the pelvis to the
        shoulder line, side by side, so the torso is hip_width_mm wide and
        torso_depth_mm deep), then per side ``upper_arm``, ``forearm``, ``hand``
        (wrist to grip), ``thigh``, ``shank``, ``foot`` (heel to toe).
        """
        times = np.asarray(t, float)
        if times.ndim != 0:
            raise ValueError("t must be a scalar time in s")
        return self.solids_and_markers(t)[0]

    def solids_and_markers(self, t):
        """:meth:`solids` and :meth:`marker_positions` at time(s) t (s), from one pose.

        Parameters
        ----------
        t : float or array_like of shape (T,)
            s. An array of times gives the same values as one call per time, in one pass.

        Returns
        -------
        solids : Solids, or list of T Solids
        markers : ndarray of shape (4, 3), or (T, 4, 3), mm
        """
        times = np.asarray(t, float)
        if times.ndim > 1:
            raise ValueError("t must be a scalar or a 1-D array of times in s")
        q, contacts = self._state(np.atleast_1d(times))
        joints, markers = self._pose(q, contacts)
        solids = self._solids(q, joints)
        return (solids[0], markers[0]) if times.ndim == 0 else (solids, markers)

    def still_pose(self, pelvis_xy, contacts, roll_rad: float = 0.0):
        """The body held still with its pelvis at ``pelvis_xy`` and its limbs on ``contacts``.

        The same joints, markers and solids as a moment of the plan, for a pose chosen by the
        caller instead of drawn (the dead-zone experiment, thesis 6.4.1, places the climber
        at fixed spots on the wall). The limbs are solved by the same inverse kinematics; a
        contact out of reach is pulled onto the reachable shell.

        Parameters
        ----------
        pelvis_xy : array_like of shape (2,)
            Pelvis centre (midway between the hip joints) in the wall plane, mm.
        contacts : array_like of shape (4, 3)
            Grip points of the hands and toe points of the feet, in
            :data:`vreelab.conventions.LIMBS` order, mm.
        roll_rad : float
            Sideways lean of the torso, rad.

        Returns
        -------
        solids : Solids
        markers : ndarray of shape (4, 3), mm
        joints : dict of str -> ndarray of shape (3,), mm (the keys of :meth:`joints`)
        """
        pelvis_xy = np.asarray(pelvis_xy, float)
        contacts = np.asarray(contacts, float)
        if pelvis_xy.shape != (2,) or not np.all(np.isfinite(pelvis_xy)):
            raise ValueError(f"pelvis_xy must be two finite numbers (x, y) in mm, got {pelvis_xy!r}")
        if contacts.shape != (4, 3) or not np.all(np.isfinite(contacts)):
            raise ValueError(f"contacts must be finite, of shape (4, 3) mm, got shape {contacts.shape}")
        if not np.isfinite(roll_rad):
            raise ValueError(f"roll_rad must be finite, got {roll_rad!r}")
        q = np.array([[pelvis_xy[0], pelvis_xy[1], float(roll_rad)]])
        joints, markers = self._pose(q, contacts[None])
        solids = self._solids(q, joints)[0]
        return solids, markers[0], {name: value[0] for name, value in joints.items()}

    def _solids(self, q, j):
        """The solids (list of T) of body states q (T, 3) with joints j (name -> (T, 3))."""
        dims = self.dimensions
        _, _, right = self._frame(q)
        side = dims.torso_offset_mm * right
        a = [j["pelvis"] - side, j["pelvis"] + side]
        b = [j["neck"] - side, j["neck"] + side]
        radius = [dims.torso_radius_mm, dims.torso_radius_mm]
        names = ["torso_left", "torso_right"]
        for i in range(4):
            s = LIMB_SIDES[i]
            if i in HAND_INDICES:
                a += [j[f"{s}_shoulder"], j[f"{s}_elbow"], j[f"{s}_wrist"]]
                b += [j[f"{s}_elbow"], j[f"{s}_wrist"], j[f"{s}_grip"]]
                radius += [dims.upper_arm_radius_mm, dims.forearm_radius_mm, dims.hand_radius_mm]
                names += [f"{s}_upper_arm", f"{s}_forearm", f"{s}_hand"]
            else:
                toe = j[f"{s}_toe"]
                # The unturned foot: foot_rotations turns only the tracker (the IR frames stay as they were).
                a += [j[f"{s}_hip"], j[f"{s}_knee"], toe + self._foot[i]["heel"]]
                b += [j[f"{s}_knee"], j[f"{s}_ankle"], toe + self._foot[i]["toe"]]
                radius += [dims.thigh_radius_mm, dims.shank_radius_mm, dims.foot_radius_mm]
                names += [f"{s}_thigh", f"{s}_shank", f"{s}_foot"]
        a, b, head = np.stack(a, axis=1), np.stack(b, axis=1), j["head"][:, None, :].copy()
        radius, head_radius = np.array(radius), np.array([dims.head_radius_mm])
        names = tuple(names)
        return [Solids(a[k], b[k], radius, head[k], head_radius, names, ("head",)) for k in range(len(q))]


# ------------------------------------------------------------------ occlusion
def _segment_segment_distance(p1, q1, p2, q2):
    """Shortest distance between segments p1-q1 and p2-q2, broadcast over leading axes.

    The closest-points method of Ericson, "Real-Time Collision Detection" (2005), 5.1.9.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    tiny = 1e-12
    a_safe, e_safe = np.maximum(a, tiny), np.maximum(e, tiny)
    denom = a * e - b * b
    s = np.where(denom > tiny * np.maximum(a * e, tiny),
                 np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # Degenerate segments: a point against a segment.
    point2 = e <= tiny
    s = np.where(point2, np.clip(-c / a_safe, 0.0, 1.0), s)
    t = np.where(point2, 0.0, t)
    point1 = a <= tiny
    s = np.where(point1, 0.0, s)
    t = np.where(point1, np.clip(f / e_safe, 0.0, 1.0), t)
    closest = p1 + s[..., None] * d1 - (p2 + t[..., None] * d2)
    return np.linalg.norm(closest, axis=-1)


def _point_segment_distance(point, p, q):
    """Distance from point to segment p-q, broadcast over leading axes."""
    d = q - p
    t = np.clip(np.sum((point - p) * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p + t[..., None] * d - point, axis=-1)


def occluded(solids: Solids, points, viewpoints, ignore_within_mm: float = 20.0) -> np.ndarray:
    """Which lines of sight from points to viewpoints pass through the body.

    A line of sight is the segment from a point (a marker centre) to a
    viewpoint (a camera centre). It is blocked when it passes strictly inside
    any capsule or sphere (exact segment-capsule and segment-sphere distance
    tests). The first ``ignore_within_mm`` of the segment from the point are
    not tested, so a marker sitting on its own limb's surface is not hidden by
    that surface; a solid the segment is still inside beyond that distance
    does block it.

    Parameters
    ----------
    solids : Solids
    points : array_like of shape (N, 3)
        mm.
    viewpoints : array_like of shape (C, 3)
        mm.
    ignore_within_mm : float
        mm.

    Returns
    -------
    ndarray of shape (C, N), bool
        True where point n is hidden from viewpoint c.
    """
    points = np.asarray(points, float)
    viewpoints = np.asarray(viewpoints, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if viewpoints.ndim != 2 or viewpoints.shape[1] != 3:
        raise ValueError(f"viewpoints must have shape (C, 3), got {viewpoints.shape}")
    if not np.isfinite(ignore_within_mm) or ignore_within_mm < 0:
        raise ValueError(f"ignore_within_mm must be a non-negative length, got {ignore_within_mm!r}")
    a = np.asarray(solids.capsule_a, float).reshape(-1, 3)
    b = np.asarray(solids.capsule_b, float).reshape(-1, 3)
    capsule_radius = np.asarray(solids.capsule_radius, float).reshape(-1)
    centers = np.asarray(solids.sphere_center, float).reshape(-1, 3)
    sphere_radius = np.asarray(solids.sphere_radius, float).reshape(-1)
    if not (len(a) == len(b) == len(capsule_radius)) or len(centers) != len(sphere_radius):
        raise ValueError("solids: capsule_a, capsule_b, capsule_radius (and sphere_center, sphere_radius) "
                         "must have matching lengths")
    C, N = len(viewpoints), len(points)
    hidden = np.zeros((C, N), bool)
    per_point = max(1, C * (len(a) + len(centers)))
    chunk = max(1, 400_000 // per_point)
    for n0 in range(0, N, chunk):
        p = points[n0:n0 + chunk][None, :, :]  # (1, n, 3)
        v = viewpoints[:, None, :]  # (C, 1, 3)
        ray = v - p
        length = np.linalg.norm(ray, axis=-1, keepdims=True)
        visible_part = length[..., 0] > ignore_within_mm
        start = p + ray * (ignore_within_mm / np.maximum(length, 1e-12))
        end = np.broadcast_to(v, start.shape)
        block = np.zeros(start.shape[:2], bool)
        if len(a):
            distance = _segment_segment_distance(start[:, :, None], end[:, :, None], a, b)  # (C, n, K)
            block |= np.any(distance < capsule_radius, axis=-1)
        if len(centers):
            distance = _point_segment_distance(centers, start[:, :, None], end[:, :, None])  # (C, n, M)
            block |= np.any(distance < sphere_radius, axis=-1)
        hidden[:, n0:n0 + chunk] = block & visible_part
    return hidden
