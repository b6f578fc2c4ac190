"""Marker allocation: which triangulated point is which limb, frame after frame.

Rebuilds the thesis' *Marker Allocation* module (4.3.3, Fig. 4.4) and its
*Point Filter* (5.2.1 "Tracking Stage"): "If the markers have been detected
for the first time, then the point filter assumes that the upper point
relates to the hand and the lower point corresponds to the foot. [...] In
subsequent iterations, the point filter compares the new 3D points to their
last known positions. If the distance between the old and the new point falls
below a tolerance threshold, the 3D point can be allocated and the stored
value is updated." :class:`NearestPointAllocator` is that rule, for both sides at once
(left and right told apart by x, as each of the thesis' rigs only saw its
own side).

:class:`LimbAllocator` goes beyond the thesis. The thesis' rule fails where a marker moves
more than the tolerance between frames, where two markers come close, and
where a hidden marker reappears away from where it vanished. The allocator
keeps one :class:`~vreelab.optical.MarkerFilter` per limb and assigns the
points to the limbs' predictions by gated Mahalanobis distance with the
Hungarian method (``scipy.optimize.linear_sum_assignment``, global nearest
neighbour: Bar-Shalom, Willett & Tian, "Tracking and Data Fusion", 2011); a
limb that is lost (hidden for longer than the filter predicts) is
re-identified when it reappears by body constraints (hands above feet, the
left hand left of the right hand and the left foot left of the right foot),
then by the nearest last known position.

Each allocator runs per frame (``update``) and over a recording (``update_batch``) on the same
code, and saves and restores its state (``state``, ``from_state``).

Conventions: mm, s; world x to the right, y up, z out of the wall. The climber
faces the wall, so their left limbs are at smaller x (DESIGN.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.optimize import linear_sum_assignment

from .._state import check_state
from ..conventions import FOOT_INDICES, HAND_INDICES, LIMBS, LOST, PREDICTED
from .kalman import KalmanParameters, MarkerFilter, _check_time

# Body constraints (i, j, axis): limb i is below / left of limb j along the axis.
# Hands above feet (axis y); left of right for the same kind of limb (axis x). A hand that
# crosses in front of the torso breaks the left/right one, so it only decides between
# hypotheses, it never forbids one.
_BODY_ORDER = (*((f, h, 1) for h in HAND_INDICES for f in FOOT_INDICES), (0, 2, 0), (1, 3, 0))
_MAX_REIDENTIFY_POINTS = 6  # hypotheses grow fast; the nearest points to the body are tried
_INFEASIBLE = 1e9


@dataclass(frozen=True)
class AllocationParameters:
    """Tolerances and re-identification rules of :class:`NearestPointAllocator` and :class:`LimbAllocator`.

    Attributes
    ----------
    tolerance_mm : float
        The thesis' "tolerance threshold" of the point filter: the largest
        distance between a limb's last known position and a new point that is
        allocated to it, mm. The thesis gives no value. A hand at 2 m/s moves
        67 mm in one 30 Hz frame; the simulated climber's markers stay at
        least about 220 mm apart (hand to hand). 100 mm lies between.
    max_limb_distance_mm : float
        Re-identification: a point is a candidate for a lost limb only if it
        lies within this distance of every limb that is tracked, mm: the
        longest distance between two markers of one climber, hand to the
        opposite foot with the arms overhead, about 1.25 times the stature
        (assumed 1.75 m; Winter 2009, Fig. 4.1). A ghost far from the body
        takes no label.
    confirm_frames : int
        Re-identification: a lost limb takes a point only after the same
        hypothesis held in this many consecutive frames (the point moving at
        most ``max_speed_mm_s`` between them), so that a ghost of one frame (a
        wrong correspondence, a reflection) cannot take the label of a hidden
        limb. 2 delays a reappearing limb by one frame; 1 takes it at once.
        The start from four points is never delayed.
    max_speed_mm_s : float
        Fastest marker motion between two frames of a re-identification,
        mm/s: the simulator's peak hand speed of 2 m/s with a margin.
    kalman : KalmanParameters
        The limb filters' parameters (their gate is the assignment's gate).
    """

    tolerance_mm: float = 100.0
    max_limb_distance_mm: float = 2200.0
    confirm_frames: int = 2
    max_speed_mm_s: float = 3000.0
    kalman: KalmanParameters = field(default_factory=KalmanParameters)

    def __post_init__(self):
        for f in fields(self):
            if f.name == "kalman":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                    or value <= 0:
                raise ValueError(f"{f.name} must be a positive number, got {value!r}")
        if not isinstance(self.confirm_frames, int) or isinstance(self.confirm_frames, bool):
            raise ValueError(f"confirm_frames must be a whole number of frames, got {self.confirm_frames!r}")
        if not isinstance(self.kalman, KalmanParameters):
            raise ValueError("kalman must be a KalmanParameters")


@dataclass(frozen=True, eq=False)
class Allocation:
    """One limb's label in one frame.

    Attributes
    ----------
    limb : str
        A name of :data:`vreelab.conventions.LIMBS` (``"marker"`` for :class:`SingleMarkerAllocator`).
    position : ndarray of shape (3,)
        Filtered position, mm; NaN when lost.
    track_state : str
        A track state of :data:`vreelab.conventions.TRACK_STATES`: ``"measured"`` (a point of
        this frame was allocated), ``"predicted"`` (no point; the filter's prediction) or
        ``"lost"``.
    point_index : int
        Index of the allocated point in the frame's points, -1 if none.
    """

    limb: str
    position: np.ndarray
    track_state: str
    point_index: int


def check_points(points, name: str = "points") -> np.ndarray:
    """Points as a float array (N, 3) mm, or ValueError naming ``name``; an empty list is (0, 3)."""
    array = np.asarray(points, dtype=float)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (no NaN or inf): drop the points that were not seen")
    return array


def _check_frame_time(t, last, name: str = "t") -> float:
    t = _check_time(t, name)
    if last is not None and t < last:
        raise ValueError(f"{name} = {t!r} s is earlier than the previous frame's {last!r} s")
    return t


def labels_of(allocations, n_points: int) -> np.ndarray:
    """Limb index (into :data:`vreelab.conventions.LIMBS`) of each of a frame's points (n_points,).

    -1 where a point is not allocated.
    """
    labels = np.full(n_points, -1)
    for limb, a in enumerate(allocations):
        if a.point_index >= 0:
            labels[a.point_index] = limb
    return labels


def _body_violations(positions: np.ndarray) -> int:
    """How many body constraints the known rows of ``positions`` (4, 3) (NaN: unknown) break."""
    count = 0
    for low, high, axis in _BODY_ORDER:
        a, b = positions[low, axis], positions[high, axis]
        if np.isfinite(a) and np.isfinite(b) and not a < b:
            count += 1
    return count


def _distance(point, last) -> float:
    """mm from a point to a limb's last known position (0 for a limb never seen)."""
    return 0.0 if last is None else float(np.linalg.norm(point - last))


def _initial_labels(points: np.ndarray) -> np.ndarray:
    """The thesis' first-detection rule for four points (4, 3): upper two are hands, left by x."""
    by_height = np.argsort(-points[:, 1], kind="stable")
    labels = np.empty(4, int)
    for kind, pair in ((HAND_INDICES, by_height[:2]), (FOOT_INDICES, by_height[2:])):
        left, right = pair[np.argsort(points[pair, 0], kind="stable")]
        labels[left], labels[right] = kind[0], kind[1]
    return labels


class NearestPointAllocator:
    """The thesis' point filter (5.2.1): last known positions and a tolerance, no prediction.

    The first frame that shows all four markers initialises it: the upper two
    points are the hands, the lower two the feet, and of each pair the one at
    smaller x is the left limb. Afterwards each point is allocated to the limb
    whose last known position is nearest, if within ``tolerance_mm`` (pairs
    are taken nearest first, each limb and point once), and that limb's
    stored position becomes the point. A limb not seen keeps its old position
    ("the point filter expects it to reappear in close proximity").

    Parameters
    ----------
    params : AllocationParameters, optional
        Of which only ``tolerance_mm`` is used (None: the defaults).

    Attributes
    ----------
    positions : ndarray of shape (4, 3)
        Last known position of each limb of :data:`vreelab.conventions.LIMBS`, mm (NaN before
        the first detection).
    """

    def __init__(self, params: AllocationParameters | None = None):
        params = AllocationParameters() if params is None else params
        if not isinstance(params, AllocationParameters):
            raise ValueError("params must be an AllocationParameters")
        self.params = params
        self.positions = np.full((len(LIMBS), 3), np.nan)
        self.t: float | None = None

    @property
    def initialized(self) -> bool:
        return bool(np.all(np.isfinite(self.positions)))

    def update(self, t: float, points) -> np.ndarray:
        """Allocate one frame's triangulated points.

        Parameters
        ----------
        t : float
            Capture time, s (not used by the rule; checked for order).
        points : array_like of shape (N, 3)
            mm, in any order.

        Returns
        -------
        ndarray of int, shape (N,)
            Index into :data:`vreelab.conventions.LIMBS` of each point, -1 where it is not allocated.
        """
        self.t = _check_frame_time(t, self.t)
        points = check_points(points)
        labels = np.full(len(points), -1)
        if not self.initialized:
            if len(points) == len(LIMBS):
                labels = _initial_labels(points)
                self.positions[labels] = points
            return labels
        if len(points) == 0:
            return labels
        distance = np.linalg.norm(self.positions[:, None, :] - points[None, :, :], axis=2)
        for flat in np.argsort(distance, axis=None, kind="stable"):
            limb, k = np.unravel_index(flat, distance.shape)
            if distance[limb, k] > self.params.tolerance_mm:
                break
            if labels[k] < 0 and limb not in labels:
                labels[k] = limb
        for k in np.flatnonzero(labels >= 0):
            self.positions[labels[k]] = points[k]
        return labels

    def state(self) -> dict:
        """The allocator's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``t`` (s or None) and ``positions``: per limb its last known position (3,) mm,
            or None before the first detection.
        """
        return {"t": self.t, "positions": [[float(v) for v in p] if np.all(np.isfinite(p)) else None
                                           for p in self.positions]}

    def from_state(self, state: dict) -> NearestPointAllocator:
        """Continue from a state of :meth:`state`; returns self."""
        check_state(state, "NearestPointAllocator", ("t", "positions"))
        self.positions = np.array([np.full(3, np.nan) if p is None else p for p in state["positions"]], float)
        self.t = None if state["t"] is None else float(state["t"])
        return self

    def update_batch(self, times, points_per_frame) -> dict:
        """:meth:`update` over a recording: ``times`` (T,) s, non-decreasing, and one (N_k, 3) mm
        array of points per time. Returns ``t`` (T,) s, ``labels`` (T int arrays (N_k,)) and
        ``position`` (T, 4, 3) mm, the stored positions after each frame.
        """
        times, points_per_frame = _check_batch(times, points_per_frame)
        labels, positions = [], np.empty((len(times), len(LIMBS), 3))
        for k, (t, points) in enumerate(zip(times, points_per_frame, strict=True)):
            labels.append(self.update(t, points))
            positions[k] = self.positions
        return {"t": times, "labels": labels, "position": positions}


def _check_batch(times, points_per_frame):
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or not np.all(np.isfinite(times)):
        raise ValueError(f"times must be a 1-D array of finite times, got shape {times.shape}")
    points_per_frame = list(points_per_frame)
    if len(points_per_frame) != len(times):
        raise ValueError(f"points_per_frame must hold one array per time: {len(points_per_frame)} "
                         f"arrays for {len(times)} times")
    return times, [check_points(p, f"points_per_frame[{k}]") for k, p in enumerate(points_per_frame)]


class LimbAllocator:
    """Allocation of triangulated points to limbs with one Kalman filter per limb.

    Each frame:

    1. every limb that is not lost is predicted to the frame's time; the cost
       of giving it point n is the negative log-likelihood of the point under
       its prediction, and pairs outside the chi-square gate (the filter's
       Mahalanobis gate) are forbidden; the Hungarian method picks the
       assignment with the most pairs and then the least cost, so a nearby
       marker cannot take a label that fits another limb better;
    2. limbs that are lost (or never seen) share the points left over: each
       hypothesis (which point to which lost limb) is scored by the number of
       limbs it labels, then by the body constraints it breaks (hands above
       feet; left hand left of right hand, left foot left of right foot), then
       by the distance of each point from its limb's last known position.
       A point farther than ``max_limb_distance_mm`` from one of the tracked
       limbs is no candidate. Where equally good hypotheses disagree about a point,
       that point waits for a later frame; a winning hypothesis takes effect
       once it held for ``confirm_frames`` consecutive frames.

    With no limb tracked (at the start, or after all were lost) only a frame
    with exactly four points starts the allocation, by the thesis' rule:
    the upper two are the hands, and of each pair the left is at smaller x.

    Parameters
    ----------
    params : AllocationParameters, optional
        The re-identification rules and every limb's Kalman parameters (None: the defaults).

    Attributes
    ----------
    filters : list of MarkerFilter
        One per limb of :data:`vreelab.conventions.LIMBS`.
    """

    def __init__(self, params: AllocationParameters | None = None):
        params = AllocationParameters() if params is None else params
        if not isinstance(params, AllocationParameters):
            raise ValueError("params must be an AllocationParameters")
        self.params = params
        self.filters = [MarkerFilter(params.kalman) for _ in LIMBS]
        self.t: float | None = None
        self._pending: dict[int, tuple] = {}  # limb -> (t, point, frames seen) of a re-identification

    def update(self, t: float, points) -> tuple[Allocation, ...]:
        """Allocate one frame's triangulated points and update the limbs' filters.

        Parameters
        ----------
        t : float
            Capture time of the frame, s (non-decreasing).
        points : array_like of shape (N, 3)
            Triangulated points, mm, in any order; N may be 0.

        Returns
        -------
        tuple of Allocation
            One per limb, in the order of :data:`vreelab.conventions.LIMBS`.
        """
        t = _check_frame_time(t, self.t)
        points = check_points(points)
        previous_t, self.t = self.t, t
        assigned = self._assign_tracked(t, points)
        free = [k for k in range(len(points)) if k not in assigned.values()]
        lost = [limb for limb, f in enumerate(self.filters)
                if limb not in assigned and f.track_state_at(t) == LOST]
        candidates = {}
        if len(lost) == len(LIMBS):
            if len(points) == len(LIMBS):  # a (re)start: the thesis' first-detection rule
                assigned = {int(limb): k for k, limb in enumerate(_initial_labels(points))}
        elif free and lost:
            candidates = self._reidentify(t, points, free, lost, assigned)
        assigned.update(self._confirm(t, previous_t, points, candidates))
        out = []
        for limb, f in enumerate(self.filters):
            if limb in assigned:
                f.update_position(t, points[assigned[limb]], gate=False)
            elif f.initialized:
                f.predict(t)
            out.append(Allocation(LIMBS[limb], f.position, f.track_state, assigned.get(limb, -1)))
        return tuple(out)

    def peek(self, t: float) -> tuple[Allocation, ...]:
        """The limbs' predictions at ``t`` s (the mid-frame output) without changing anything."""
        t = _check_frame_time(t, self.t)
        out = []
        for limb, f in enumerate(self.filters):
            position = f.peek(t)[0] if f.initialized else np.full(3, np.nan)
            track_state = LOST if f.track_state_at(t) == LOST else PREDICTED
            out.append(Allocation(LIMBS[limb], position, track_state, -1))
        return tuple(out)

    def _assign_tracked(self, t: float, points: np.ndarray) -> dict[int, int]:
        tracked = [limb for limb, f in enumerate(self.filters) if f.track_state_at(t) != LOST]
        if not tracked or len(points) == 0:
            return {}
        gate = self.params.kalman.gate(3)
        cost = np.full((len(tracked), len(points)), _INFEASIBLE)
        for row, limb in enumerate(tracked):
            f = self.filters[limb]
            inside = f.mahalanobis(t, points) <= gate
            if np.any(inside):
                cost[row, inside] = -f.log_likelihood(t, points[inside])
        rows, cols = linear_sum_assignment(cost)
        return {tracked[r]: int(c) for r, c in zip(rows, cols, strict=True) if cost[r, c] < _INFEASIBLE}

    def _known_positions(self, t: float, assigned: dict[int, int], points: np.ndarray) -> np.ndarray:
        """Where each limb is believed to be at t (4, 3): its point, else its prediction, else NaN."""
        known = np.full((len(LIMBS), 3), np.nan)
        for limb, f in enumerate(self.filters):
            if limb in assigned:
                known[limb] = points[assigned[limb]]
            elif f.track_state_at(t) != LOST:
                known[limb] = f.peek(t)[0]
        return known

    def _confirm(self, t, previous_t, points, candidates) -> dict[int, int]:
        """The re-identifications seen in ``confirm_frames`` consecutive frames; the others wait.

        A candidate continues last frame's candidate for the same limb if it
        lies within ``max_speed_mm_s`` times the frame interval of it.
        """
        confirmed, pending = {}, {}
        for limb, k in candidates.items():
            count = 1
            if limb in self._pending and previous_t is not None:
                t_last, point, n = self._pending[limb]
                reach = self.params.max_speed_mm_s * (t - t_last) + 5 * self.params.kalman.position_noise_mm
                if t_last == previous_t and np.linalg.norm(points[k] - point) <= reach:
                    count = n + 1
            if count >= self.params.confirm_frames:
                confirmed[limb] = k
            else:
                pending[limb] = (t, points[k], count)
        self._pending = pending
        return confirmed

    def _reidentify(self, t, points, free, lost, assigned) -> dict[int, int]:
        known = self._known_positions(t, assigned, points)
        anchors = known[np.all(np.isfinite(known), axis=1)]
        if len(anchors):
            reach = np.linalg.norm(points[free][:, None, :] - anchors[None], axis=2).max(axis=1)
            limit = self.params.max_limb_distance_mm
            order = [i for i in np.argsort(reach, kind="stable") if reach[i] <= limit]
            free = [free[i] for i in order[:_MAX_REIDENTIFY_POINTS]]
        else:
            free = free[:_MAX_REIDENTIFY_POINTS]
        last = {limb: self.filters[limb].last_measured_position for limb in lost}
        best_score, best = None, []
        for n in range(min(len(free), len(lost)), 0, -1):
            for chosen in itertools.combinations(free, n):
                for limbs in itertools.permutations(lost, n):
                    trial = known.copy()
                    trial[list(limbs)] = points[list(chosen)]
                    distance = sum(_distance(points[k], last[limb])
                                   for k, limb in zip(chosen, limbs, strict=True))
                    score = (_body_violations(trial), round(distance, 3))
                    hypothesis = dict(zip(limbs, chosen, strict=True))
                    if best_score is None or score < best_score:
                        best_score, best = score, [hypothesis]
                    elif score == best_score:
                        best.append(hypothesis)
            if best:
                break  # the most limbs labelled first
        if not best:
            return {}
        # Where equally good hypotheses disagree, the point waits for a later frame.
        return {limb: k for limb, k in best[0].items() if all(h.get(limb) == k for h in best[1:])}

    def state(self) -> dict:
        """The allocator's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``t`` (s or None), ``filters`` (per limb :meth:`MarkerFilter.state`) and ``pending``
            (re-identifications waiting for confirmation: limb index as a string -> ``t`` s,
            ``point`` (3,) mm, ``frames``).
        """
        return {"t": self.t, "filters": [f.state() for f in self.filters],
                "pending": {str(limb): {"t": float(t), "point": [float(v) for v in point], "frames": int(n)}
                            for limb, (t, point, n) in self._pending.items()}}

    def from_state(self, state: dict) -> LimbAllocator:
        """Continue from a state of :meth:`state`; returns self."""
        check_state(state, "LimbAllocator", ("t", "filters", "pending"))
        if not isinstance(state["filters"], list) or len(state["filters"]) != len(self.filters):
            raise ValueError(f"state: filters: expected one per limb ({len(self.filters)})")
        for f, saved in zip(self.filters, state["filters"], strict=True):
            f.from_state(saved)
        self.t = None if state["t"] is None else float(state["t"])
        self._pending = {int(limb): (float(p["t"]), np.array(p["point"], float), int(p["frames"]))
                         for limb, p in state["pending"].items()}
        return self

    def update_batch(self, times, points_per_frame) -> dict:
        """Run :meth:`update` over a recording.

        Parameters
        ----------
        times : array_like of shape (T,)
            s, non-decreasing.
        points_per_frame : sequence of T arrays of shape (N_k, 3)
            mm.

        Returns
        -------
        dict
            ``t`` (T,) s; ``position`` (T, 4, 3) mm (NaN where lost);
            ``track_state`` (T, 4) str; ``point_index`` (T, 4) int (-1: none);
            ``labels``: list of T int arrays (N_k,), the limb of each point
            (index into :data:`vreelab.conventions.LIMBS`, -1 unallocated).
        """
        times, points_per_frame = _check_batch(times, points_per_frame)
        n = len(times)
        position = np.full((n, len(LIMBS), 3), np.nan)
        track_state = np.empty((n, len(LIMBS)), dtype="<U9")
        point_index = np.full((n, len(LIMBS)), -1)
        labels = []
        for k, (t, points) in enumerate(zip(times, points_per_frame, strict=True)):
            allocations = self.update(t, points)
            for limb, a in enumerate(allocations):
                position[k, limb], track_state[k, limb], point_index[k, limb] = \
                    a.position, a.track_state, a.point_index
            labels.append(labels_of(allocations, len(points)))
        return {"t": times, "position": position, "track_state": track_state, "point_index": point_index,
                "labels": labels}


class SingleMarkerAllocator:
    """One marker, no limbs: the experiments with a single marker (resting marker, platform).

    The same interface as :class:`LimbAllocator` (``update``, ``peek``, ``state``,
    ``from_state``, ``filters``, ``params``, ``t``): the point nearest the prediction within
    the gate is the marker; while it is lost, the brightest candidate is simply the first point.

    Parameters
    ----------
    params : AllocationParameters, optional
        Default: the defaults of :class:`AllocationParameters`.
    """

    def __init__(self, params: AllocationParameters | None = None):
        self.params = AllocationParameters() if params is None else params
        self.filters = [MarkerFilter(self.params.kalman)]
        self.t: float | None = None

    def state(self) -> dict:
        """The allocator's state as plain numbers (JSON-able): ``t`` and ``filters`` (one
        :meth:`MarkerFilter.state`); :meth:`from_state` restores it."""
        return {"t": self.t, "filters": [f.state() for f in self.filters]}

    def from_state(self, state: dict) -> SingleMarkerAllocator:
        """Continue from a state of :meth:`state`; returns self."""
        check_state(state, "SingleMarkerAllocator", ("t", "filters"))
        if not isinstance(state["filters"], list) or len(state["filters"]) != 1:
            raise ValueError("state: filters: expected one filter")
        self.filters[0].from_state(state["filters"][0])
        self.t = None if state["t"] is None else float(state["t"])
        return self

    def update(self, t: float, points) -> tuple[Allocation, ...]:
        t = _check_frame_time(t, self.t)
        points = check_points(points)
        self.t = t
        f = self.filters[0]
        chosen = -1
        if len(points):
            if f.track_state_at(t) == LOST:
                chosen = 0
            else:
                distance = f.mahalanobis(t, points)
                best = int(np.argmin(distance))
                if distance[best] <= self.params.kalman.gate(3):
                    chosen = best
        if chosen >= 0:
            f.update_position(t, points[chosen], gate=False)
        elif f.initialized:
            f.predict(t)
        return (Allocation("marker", f.position, f.track_state, chosen),)

    def peek(self, t: float) -> tuple[Allocation, ...]:
        t = _check_frame_time(t, self.t)
        f = self.filters[0]
        position = f.peek(t)[0] if f.initialized else np.full(3, np.nan)
        return (Allocation("marker", position, LOST if f.track_state_at(t) == LOST else PREDICTED, -1),)
