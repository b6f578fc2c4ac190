"""IMU + optical fusion against the simulator's truth (beyond the thesis; thesis 2.2.3, 6.3.1, 6.4.1).

The thesis' tracker sends its marker's position (``Pos:``, 60 Hz from 30 fps cameras, Kalman
interpolated, lost in the dead zone, 6.3.1, 6.4.1) and its IMU's orientation (``Quat:``) as
separate streams; the HTC Vive, its reference, updates its pose from the IMU between optical fixes
(2.2.3: a few hundred Hz, about 1 ms). The live loop's fusion stage does the same with our parts
(the ``Pose:`` streams, one message per IMU sample). Here both run on one simulated climb, in
lockstep (the simulated clock: every event handled), and are compared against the simulator's
truth:

* **update rate**: messages per second of each stream over the evaluated span;
* **latency**: the send time minus the measurement's time (what an output waits for later input),
  and the lag that best aligns a stream with the truth (:func:`fit_lag_s`), at the measurement's
  time (the filter's own lag) and at the send time (motion to output: how old the motion is that a
  receiver sees when the message arrives);
* **position error** (3-D) during normal tracking (the marker seen by at least two cameras: a
  track can start) and in controlled optical gaps (the marker's LED switched off, ``dark``
  windows of 0.2 / 0.5 / 1 s placed by :func:`plan_gaps` on a limb while it moves, after the
  fusion's alignment span): the error at the end of the gap, its largest within, the share of the
  gap a stream reports anything at all (:func:`gap_figures`: no output is "no position", never an
  invented error), the fused stream's reported standard deviation, and the jump when the marker
  is seen again (:func:`largest_step_mm`) beside the optical measurement noise;
* **orientation error**: the fused orientation (sensor to world) against the truth turned into the
  world frame, beside the ``Quat:`` stream's (sensor to ENU) against the truth in ENU;
* **alignment**: the fusion's own estimates (ENU-to-world rotation, clock offset, lever arm)
  against the simulator's.

The RGB cameras are switched off for the run (an outage over the whole session): the hand pose
plays no part in either stream and rendering it would triple the run's time.

Units: mm, s (tables: ms, deg where named); quaternions (w, x, y, z); frames as DESIGN
"Conventions" (world = board frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..conventions import FLAGS, LIMBS, ORIENTATION_STREAMS, POSITION_STREAMS, PREDICTED
from ..metrics import orientation_errors
from ..rotations import quat_conjugate, quat_multiply, quat_rotate, rotvec_from_quat
from .thesis import THESIS

#: The gap lengths of the issue, s.
GAP_LENGTHS_S = (0.2, 0.5, 1.0)
#: After the fused streams start, the filters settle this long before anything is evaluated, s
#: (assumed: the stage starts a filter on the last second of its alignment window, a few tens of
#: optical fixes, so half a second more leaves its start well behind).
SETTLE_S = 0.5
#: A gap must have the marker seen by at least two cameras this long before and after it (so that
#: the gap is the imposed one, not the body's dead zone, and the track is running), s: about ten
#: camera frames.
GUARD_S = 0.3
#: After a gap the trackers recover this long: no other gap of the same limb starts then, and the
#: span is left out of the normal-tracking error (the optical track restarts from two cameras'
#: fixes), s (assumed).
RECOVERY_S = 1.0
#: A limb "moves" through a gap if its mean speed there is at least this, mm/s: a resting hand or
#: foot on a hold sways by a few mm/s in the simulator, a reach moves at hundreds of mm/s.
MOVING_MM_S = 150.0
#: The lag fit needs at least this long of moving samples (:data:`MOVING_MM_S`), s: about one reach.
MIN_MOVING_S = 0.3
#: Step of the candidate gap starts, s (a few IMU samples; fine against a reach of about 0.5 s).
GAP_STEP_S = 0.05
#: Grid of the truth's visibility used to plan gaps and to mark normal tracking, s (a third of a
#: camera frame: marker_views costs about 0.4 ms per instant).
VIEW_STEP_S = 0.01
#: The evaluated span ends this long before the last message, s: more than the optical stream's
#: send delay (a frame and a half plus the reorder margin), so both streams cover the whole span.
END_MARGIN_S = 0.2
#: The lag fit searches within this much of zero, s (beyond it the linearised fit is meaningless).
MAX_LAG_S = 0.25
#: After a gap the snap back is looked for this long, s: the recovery span (:data:`RECOVERY_S`); the
#: first optical fix arrives a frame and its delivery lag (about 40 ms) after the LED is on again.
SNAP_S = RECOVERY_S
#: A stream has recovered from a gap once its 3-D error stays below this, mm: a quarter of the
#: issue's 20 mm goal for a gap, well above the normal-tracking error (about 1 mm).
RECOVERED_MM = 5.0
#: Time before the gap start shown in the error curves, s.
CURVE_BEFORE_S = 0.2
#: Time after the gap end shown in the error curves, s.
CURVE_AFTER_S = 0.5
#: The trackers' clocks run behind the cameras' by up to this much, s: the host stamps a tracker's
#: samples on their arrival, so what is left is the Wi-Fi link's latency (3.5 ms one way, thesis
#: 6.3.2) and its jitter (assumed: up to 10 ms in all). Each run draws its four offsets in
#: ``[-LINK_LATENCY_S, 0]`` from its seed (``t_camera = t_tracker + offset``).
LINK_LATENCY_S = 0.010
#: Kinds of stream compared.
OPTICAL, FUSED = "optical", "fused"


def pose_stream(limb: str) -> str:
    """The fused stream of ``limb``: ``pose/<limb>``."""
    from .. import conventions

    streams = getattr(conventions, "POSE_STREAMS", None)
    return streams[limb] if streams else f"pose/{limb}"


@dataclass(frozen=True)
class Gap:
    """One controlled optical gap: the marker of ``limb`` dark in ``[t0, t1)`` (s, truth clock)."""

    limb: str
    t0: float
    t1: float

    @property
    def length_s(self) -> float:
        return round(self.t1 - self.t0, 6)


@dataclass
class FusionRun:
    """One lockstep run of the live loop with its fused streams, and what it is compared against.

    Attributes
    ----------
    seed : int
    seconds : float
        Seconds tracked.
    imu_rate_hz : float
    gaps : list of Gap
    summary, details : dict
        :func:`vreelab.live.track`'s.
    truth : SimulatedClimb
        The climb (``details["truth"]``).
    truth_offset_s : float
        The loop's clock minus the truth's, s.
    start_s, end_s : float
        The evaluated span common to all limbs, s (loop clock): from :data:`SETTLE_S` after the last
        limb's first pose to :data:`END_MARGIN_S` before the last message.
    views : tuple of ndarray
        ``(t (V,), views (V, 4))``: the cameras seeing each marker on a :data:`VIEW_STEP_S` grid
        (truth clock).
    limb_starts : dict
        limb -> the start of that limb's evaluated span, s: :data:`SETTLE_S` after its first pose
        (a tracker whose self-alignment needed a retry starts later; default ``start_s``).
    """

    seed: int
    seconds: float
    imu_rate_hz: float
    gaps: list
    summary: dict
    details: dict
    truth: object
    truth_offset_s: float
    start_s: float
    end_s: float
    views: tuple = field(default_factory=tuple)
    limb_starts: dict = field(default_factory=dict)

    def start(self, limb: str) -> float:
        """The start of ``limb``'s evaluated span, s (loop clock)."""
        return float(self.limb_starts.get(limb, self.start_s))


# --- metrics on arrays (pure) ----------------------------------------------------------------

def fit_lag(parts, max_lag_s: float = MAX_LAG_S, iterations: int = 12, h_s: float = 0.002,
            moving_mm_s: float = MOVING_MM_S, min_moving_s: float = MIN_MOVING_S) -> tuple:
    """The lag that best aligns position streams with the truth, s, and its standard error.

    Least squares of ``xyz(t) = truth(t - lag) + b`` (one lag for all parts; ``b`` a constant offset
    per part and axis), linearised about the current lag with the truth's velocity and iterated:
    with the error ``e`` against ``truth(t - lag)``, ``b`` its mean over all the part's samples
    (mostly at rest: a stream's constant offset), and the velocity ``v``, the step is
    ``-sum((e - b) . v) / sum(v . v)`` over the samples whose true speed is at least
    ``moving_mm_s``: a resting sample says nothing about a lag, and any other error of the stream
    (a drift, a wrong rotation) would project onto the little velocity it has.

    Parameters
    ----------
    parts : list of (t, xyz, truth)
        ``t`` (N,) the samples' times, s; ``xyz`` (N, 3) the stream's positions, mm; ``truth`` a
        callable ``truth(times (N,)) -> (N, 3)`` mm, the true path of that part.
    max_lag_s : float
        The lag is clipped to ``[-max_lag_s, max_lag_s]``.
    iterations : int
    h_s : float
        Step of the central difference of the truth's velocity, s.
    moving_mm_s : float
        Samples slower than this are left out, mm/s.
    min_moving_s : float
        Fewer moving samples than this long of the stream (at its median sample interval, all
        parts together) leave the lag undetermined, s.

    Returns
    -------
    lag_s : float
        Positive: the stream shows the past. NaN when the truth moves too little.
    std_s : float
        Its standard error from the residuals, taken as independent (an error that is correlated
        from sample to sample makes it optimistic).
    """
    clean, moving_s = [], 0.0
    for t, xyz, truth in parts:
        t = np.asarray(t, float).reshape(-1)
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        if len(t) != len(xyz):
            raise ValueError(f"parts: expected as many positions as times, got {len(xyz)} for {len(t)}")
        ok = np.all(np.isfinite(xyz), axis=1) & np.isfinite(t)
        t, xyz = t[ok], xyz[ok]
        if len(t) < 2:
            continue
        speed = np.linalg.norm(np.asarray(truth(t + h_s), float) - np.asarray(truth(t - h_s), float),
                               axis=1) / (2 * h_s)
        moving = speed >= moving_mm_s
        if moving.sum() >= 2:
            clean.append((t, xyz, truth, moving))
            moving_s += moving.sum() * float(np.median(np.diff(t)))
    n = sum(int(m.sum()) for *_, m in clean)
    if n < 10 or moving_s < min_moving_s:
        return math.nan, math.nan
    lag = 0.0
    for _ in range(iterations):
        e_v, v_v, residual = 0.0, 0.0, []
        for t, xyz, truth, moving in clean:
            e = xyz - np.asarray(truth(t - lag), float)
            e = e[moving] - e.mean(axis=0)
            tm = t[moving]
            ahead, behind = np.asarray(truth(tm - lag + h_s), float), np.asarray(truth(tm - lag - h_s), float)
            v = (ahead - behind) / (2 * h_s)
            e_v += float(np.sum(e * v))
            v_v += float(np.sum(v * v))
            residual.append((e, v))
        step = -e_v / v_v
        lag = float(np.clip(lag + step, -max_lag_s, max_lag_s))
        if abs(step) < 1e-7:
            break
    squares = sum(float(np.sum((e + step * v) ** 2)) for e, v in residual)
    dof = max(1, 3 * n - 1)
    return lag, math.sqrt(squares / dof / v_v)


def fit_lag_s(t, xyz, truth, max_lag_s: float = MAX_LAG_S) -> float:
    """:func:`fit_lag` of one stream: the lag, s (NaN: too few samples or no motion).

    Parameters
    ----------
    t : array_like of shape (N,)
        The samples' times, s.
    xyz : array_like of shape (N, 3)
        The stream's positions, mm.
    truth : callable
        ``truth(times (N,)) -> (N, 3)`` mm.
    max_lag_s : float
    """
    return fit_lag([(t, xyz, truth)], max_lag_s)[0]


def coverage_fraction(t, t0: float, t1: float, rate_hz: float) -> float:
    """The share of the gap ``[t0, t1)`` a stream reports anything in: its messages there over the
    messages of its nominal rate (at most 1).

    Parameters
    ----------
    t : array_like of shape (N,)
        The stream's message times, s.
    t0, t1 : float
        The gap, s.
    rate_hz : float
        The stream's nominal rate, Hz.
    """
    if not (t1 > t0 and rate_hz > 0):
        raise ValueError(f"t0, t1, rate_hz: expected t0 < t1 and a positive rate, got {t0}, {t1}, {rate_hz}")
    t = np.asarray(t, float)
    inside = np.count_nonzero((t >= t0) & (t < t1))
    return float(min(1.0, inside / ((t1 - t0) * rate_hz)))


def gap_figures(t, error_mm, t0: float, t1: float, rate_hz: float) -> dict:
    """A stream's figures in one gap.

    Parameters
    ----------
    t : array_like of shape (N,)
        The stream's message times, s.
    error_mm : array_like of shape (N,)
        Each message's 3-D error against the truth, mm.
    t0, t1 : float
        The gap, s.
    rate_hz : float
        The stream's nominal rate, Hz (the coverage's denominator, and how close to ``t1`` a message
        must be to count as the gap's end: within one and a half periods).

    Returns
    -------
    dict
        ``messages`` (in the gap), ``coverage`` (:func:`coverage_fraction`), ``end_error_mm`` (the
        last message within 1.5 periods before ``t1``; NaN if none: no position at the gap's end),
        ``max_error_mm`` (the largest in the gap; NaN if no message: no position at all).
    """
    t = np.asarray(t, float)
    error = np.asarray(error_mm, float)
    if t.shape != error.shape:
        raise ValueError(f"error_mm: expected the shape of t {t.shape}, got {error.shape}")
    inside = (t >= t0) & (t < t1)
    end = inside & (t >= t1 - 1.5 / rate_hz)
    return {"messages": int(inside.sum()), "coverage": coverage_fraction(t, t0, t1, rate_hz),
            "end_error_mm": float(error[end][np.argmax(t[end])]) if end.any() else math.nan,
            "max_error_mm": float(error[inside].max()) if inside.any() else math.nan}


def largest_step_mm(t, error_vectors, t_from: float, t_to: float) -> float:
    """The largest change of a stream's error vector from one message to the next, the next in
    ``[t_from, t_to]``, mm: a jump the truth's motion does not explain (a snap back onto a fix).

    Parameters
    ----------
    t : array_like of shape (N,)
        Message times, s, increasing.
    error_vectors : array_like of shape (N, 3)
        Each message's position minus the truth, mm.
    t_from, t_to : float
        s.

    Returns
    -------
    float
        mm; NaN when no message pair ends in the interval.
    """
    t = np.asarray(t, float)
    e = np.asarray(error_vectors, float).reshape(-1, 3)
    if len(t) != len(e):
        raise ValueError(f"error_vectors: expected {len(t)} rows as t, got {len(e)}")
    if len(t) < 2:
        return math.nan
    steps = np.linalg.norm(np.diff(e, axis=0), axis=1)
    chosen = (t[1:] >= t_from) & (t[1:] <= t_to)
    return float(steps[chosen].max()) if chosen.any() else math.nan


def recovery_time_s(t, error_mm, t1: float, threshold_mm: float = RECOVERED_MM, window_s: float = SNAP_S):
    """How long after a gap's end ``t1`` a stream's error is last above ``threshold_mm`` within
    ``window_s``, s: 0 when it is below from the start; NaN without any message in the window.

    Parameters
    ----------
    t : array_like of shape (N,)
        Message times, s.
    error_mm : array_like of shape (N,)
        3-D errors, mm.
    t1 : float
        The gap's end, s.
    threshold_mm, window_s : float
    """
    t = np.asarray(t, float)
    error = np.asarray(error_mm, float)
    inside = (t >= t1) & (t <= t1 + window_s)
    if not inside.any():
        return math.nan
    above = inside & (error > threshold_mm)
    return float(t[above].max() - t1) if above.any() else 0.0


def angle_deg(q, q_true) -> np.ndarray:
    """The angle (N,) between orientations ``q`` and ``q_true`` (N, 4) (w, x, y, z), deg."""
    q, q_true = np.asarray(q, float).reshape(-1, 4), np.asarray(q_true, float).reshape(-1, 4)
    total, _, _ = orientation_errors(q, q_true)
    return np.degrees(total)


def in_windows(t, windows) -> np.ndarray:
    """Whether each time (N,) lies in any of the windows (list of ``(t0, t1)``, s)."""
    t = np.asarray(t, float)
    out = np.zeros(t.shape, bool)
    for t0, t1 in windows:
        out |= (t >= t0) & (t < t1)
    return out


# --- planning the gaps -----------------------------------------------------------------------

def plan_gaps(truth, lengths=GAP_LENGTHS_S, per_length: int = 1, start_s: float = 0.0,
              end_s: float | None = None) -> list:
    """Dark windows on limbs while they move, after the alignment span.

    Greedy, longest gaps first: among the candidate windows (starts every :data:`GAP_STEP_S`) of a
    limb whose mean speed there is at least :data:`MOVING_MM_S`, whose marker the truth shows to at
    least two cameras for :data:`GUARD_S` before and after, and that keep :data:`RECOVERY_S` (plus
    the guard) from the limb's gaps already chosen, the one the limb travels farthest in. The limbs
    take turns (the limb with fewest gaps first) so the gaps spread across them; gaps of different
    limbs may overlap in time (each tracker has its own filter).

    Parameters
    ----------
    truth : SimulatedClimb
        Its ``marker_positions`` and ``marker_views`` (the same motion with or without dark windows).
    lengths : sequence of float
        Gap lengths, s.
    per_length : int
        Gaps of each length.
    start_s : float
        No gap starts before this, s.
    end_s : float, optional
        Every gap ends :data:`CURVE_AFTER_S` before this, s (default: the climb's end): its snap back
        and its recovery are seen.

    Returns
    -------
    list of Gap
        In order of their start.

    Raises
    ------
    ValueError
        When not all gaps fit (the run is too short, or the climber does not move enough).
    """
    if per_length < 1:
        raise ValueError(f"per_length: expected at least 1, got {per_length}")
    end_s = float(truth.seconds) if end_s is None else float(end_s)
    t = np.arange(max(0.0, start_s - GUARD_S), end_s + GUARD_S, VIEW_STEP_S)
    p = truth.marker_positions(t)
    views = truth.marker_views(t)
    travelled = np.concatenate([np.zeros((1, len(LIMBS))),
                                np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=2), axis=0)])
    chosen = []
    counts = dict.fromkeys(LIMBS, 0)
    apart = RECOVERY_S + GUARD_S
    for length in sorted([float(x) for x in lengths for _ in range(per_length)], reverse=True):
        best = None
        for limb in sorted(LIMBS, key=lambda name: counts[name]):
            k = LIMBS.index(limb)
            for t0 in np.arange(start_s, end_s - length - CURVE_AFTER_S + 1e-9, GAP_STEP_S):
                t1 = t0 + length
                if any(g.limb == limb and t0 < g.t1 + apart and g.t0 < t1 + apart for g in chosen):
                    continue
                i0, i1 = np.searchsorted(t, [t0, t1])
                distance = travelled[min(i1, len(t) - 1), k] - travelled[i0, k]
                if distance / length < MOVING_MM_S:
                    continue
                guard = ((t >= t0 - GUARD_S) & (t < t0)) | ((t >= t1) & (t < t1 + GUARD_S))
                if np.any(views[guard, k] < 2):
                    continue
                if best is None or distance > best[0]:
                    best = (distance, Gap(limb, round(float(t0), 6), round(float(t1), 6)))
            if best is not None and best[1].limb == limb:
                break  # the limb with fewest gaps has a window: take its best
        if best is None:
            raise ValueError(f"lengths: no window for a {length:g} s gap on a moving limb between "
                             f"{start_s:g} and {end_s:g} s (a longer run or fewer gaps)")
        chosen.append(best[1])
        counts[best[1].limb] += 1
    return sorted(chosen, key=lambda g: (g.t0, g.limb))


def dark_windows(gaps) -> dict:
    """The climb's ``dark`` argument: limb -> list of ``(t0, t1)``."""
    out = {}
    for gap in gaps:
        out.setdefault(gap.limb, []).append((gap.t0, gap.t1))
    return out


# --- the run ---------------------------------------------------------------------------------

def alignment_span_s() -> float:
    """How long the live fusion stage aligns a tracker on before it fuses, s (its ``ALIGN_S``)."""
    from ..live.fusion import ALIGN_S

    return float(ALIGN_S)


def run_fusion(seconds: float, seed: int = 1, lengths=GAP_LENGTHS_S, per_length: int = 1,
               imu_rate_hz: float = 200.0, clock_offsets_s=None) -> FusionRun:
    """One lockstep run of the live loop on a simulated climb with controlled optical gaps.

    The gaps start after the stage's alignment span (:func:`alignment_span_s`), :data:`SETTLE_S`
    and :data:`GUARD_S`. A gap that still starts before its limb's fused stream has settled (its
    alignment needed a retry: too little motion yet) is left out of ``gaps`` and kept in
    ``details["gaps_before_fusion"]``.

    Parameters
    ----------
    seconds : float
        Seconds to track.
    seed : int
    lengths : sequence of float
        Gap lengths, s (:func:`plan_gaps`).
    per_length : int
        Gaps of each length.
    imu_rate_hz : float
        The simulated trackers' rate, Hz (the issue's firmware setting: 200).
    clock_offsets_s : array_like of shape (4,), optional
        The trackers' clock offsets (``t_camera = t_tracker + offset``), s (default: drawn from the
        seed in ``[-LINK_LATENCY_S, 0]``).

    Returns
    -------
    FusionRun
    """
    from ..live import track
    from ..sources import SimulatedClimb

    first_gap_s = alignment_span_s() + SETTLE_S + GUARD_S
    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > first_gap_s):
        raise ValueError(f"seconds: expected more than {first_gap_s:g} s (the fusion's alignment and the "
                         f"filters' settling), got {seconds!r}")
    duration = float(seconds) + 0.5  # the run ends on its clock, not on the source
    plain = SimulatedClimb(seconds=duration, seed=seed, imu_rate_hz=imu_rate_hz)
    gaps = plan_gaps(plain, lengths, per_length, start_s=first_gap_s, end_s=float(seconds) - END_MARGIN_S)
    rgb_off = {c.name: (-1.0, duration + 1.0) for c in plain.cameras if c.role == "rgb"}
    if clock_offsets_s is None:
        clock_offsets_s = -np.random.default_rng(seed).uniform(0.0, LINK_LATENCY_S, len(LIMBS))
    climb = SimulatedClimb(seconds=duration, seed=seed, imu_rate_hz=imu_rate_hz, outages=rgb_off,
                           dark=dark_windows(gaps), imu_clock_offsets_s=clock_offsets_s)
    summary, details = track(climb, seconds=float(seconds), lockstep=True, details=True, show_board=False)
    offset = float(details["truth_offset_s"])
    log = details["log"]
    firsts = {limb: log[pose_stream(limb)][0].t_s for limb in LIMBS if log.get(pose_stream(limb))}
    if len(firsts) < len(LIMBS):
        missing = ", ".join(sorted(set(LIMBS) - set(firsts)))
        raise ValueError(f"seconds: the fused streams of {missing} never started in {seconds:g} s")
    start = max(firsts.values()) + SETTLE_S
    details["gaps_before_fusion"] = [g for g in gaps if g.t0 + offset < firsts[g.limb] + SETTLE_S]
    gaps = [g for g in gaps if g not in details["gaps_before_fusion"]]
    last = max(m.t_s for stream in (*POSITION_STREAMS.values(), *map(pose_stream, LIMBS))
               for m in log.get(stream, [])[-1:])
    grid = np.arange(0.0, duration, VIEW_STEP_S)
    return FusionRun(int(seed), float(seconds), float(imu_rate_hz), gaps, summary, details, climb, offset,
                     float(start), float(last - END_MARGIN_S), (grid, climb.marker_views(grid)),
                     {limb: float(first + SETTLE_S) for limb, first in firsts.items()})


# --- per stream ------------------------------------------------------------------------------

def stream_arrays(run: FusionRun, stream: str) -> dict:
    """A stream's messages as arrays: ``t`` (N,) s (loop clock), ``sent`` (N,) s, ``xyz`` (N, 3) mm
    (position streams), ``q`` (N, 4) (orientation and pose streams), ``flag`` (N,) str."""
    messages = run.details["log"].get(stream, [])
    out = {"t": np.array([m.t_s for m in messages], float),
           "sent": np.array([m.sent_s for m in messages], float)}
    if messages and "xyz" in messages[0].fields:
        out["xyz"] = np.array([m.fields["xyz"] for m in messages], float).reshape(-1, 3)
    if messages and "q" in messages[0].fields:
        out["q"] = np.array([m.fields["q"] for m in messages], float).reshape(-1, 4)
    if messages and "flag" in messages[0].fields:
        out["flag"] = np.array([m.fields["flag"] for m in messages])
    return out


def true_positions(run: FusionRun, t, limb: str) -> np.ndarray:
    """The true marker positions (N, 3) mm of ``limb`` at loop times ``t`` (N,)."""
    t = np.asarray(t, float)
    if not len(t):
        return np.zeros((0, 3))
    return run.truth.marker_positions(t - run.truth_offset_s)[:, LIMBS.index(limb)]


def true_orientations_world(run: FusionRun, t, limb: str) -> np.ndarray:
    """The true sensor-to-world orientations (N, 4) of ``limb``'s tracker at loop times ``t``:
    ``enu_to_world * orientations(t)`` (the simulator's are sensor to ENU)."""
    k = LIMBS.index(limb)
    q = run.truth.orientations(np.asarray(t, float) - run.truth_offset_s)[:, k]
    return quat_multiply(np.broadcast_to(np.asarray(run.truth.enu_to_world, float), q.shape), q)


def _views_at(run: FusionRun, t, limb: str) -> np.ndarray:
    grid, views = run.views
    i = np.clip(np.rint((np.asarray(t, float) - run.truth_offset_s - grid[0]) / VIEW_STEP_S).astype(int), 0,
                len(grid) - 1)
    return views[i, LIMBS.index(limb)]


def normal_mask(run: FusionRun, t, limb: str) -> np.ndarray:
    """Normal tracking at loop times ``t`` (N,): inside the evaluated span, the marker seen by at least
    two cameras, and outside the limb's gaps and their :data:`RECOVERY_S`."""
    t = np.asarray(t, float)
    windows = [(g.t0 + run.truth_offset_s, g.t1 + run.truth_offset_s + RECOVERY_S)
               for g in run.gaps if g.limb == limb]
    return (t >= run.start(limb)) & (t < run.end_s) & (_views_at(run, t, limb) >= 2) & ~in_windows(t, windows)


def _streams(limb: str) -> dict:
    return {OPTICAL: POSITION_STREAMS[limb], FUSED: pose_stream(limb)}


def _design_rate(run: FusionRun, kind: str) -> float:
    return 2.0 / run.truth.params.camera.frame_period_s if kind == OPTICAL else run.imu_rate_hz


# --- tables ----------------------------------------------------------------------------------

#: A stream silent for more than this many of its periods has a hole (it was not sending).
HOLE_PERIODS = 10


def rate_table(runs) -> pd.DataFrame:
    """Per run, limb and kind of stream: messages in the evaluated span and the rate, Hz.

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, kind, stream, messages, span_s, rate_hz, design_hz`` (twice the camera rate for
        the optical stream, the IMU rate for the fused one), ``live_s`` (the span less the holes of
        more than ``HOLE_PERIODS`` design periods in which the stream sent nothing: a lost track, a
        fused stream stopped after the marker was unseen too long), ``live_rate_hz`` (messages per
        second of those) and ``live_fraction``.
    """
    rows = []
    for run in runs:
        for limb in LIMBS:
            span = run.end_s - run.start(limb)
            for kind, stream in _streams(limb).items():
                t = stream_arrays(run, stream)["t"]
                n = int(np.count_nonzero((t >= run.start(limb)) & (t < run.end_s)))
                design = _design_rate(run, kind)
                inside = np.concatenate([[run.start(limb)], t[(t >= run.start(limb)) & (t < run.end_s)],
                                         [run.end_s]])
                steps = np.diff(inside)
                holes = steps[steps > HOLE_PERIODS / design]
                live = span - float(np.sum(holes - 1.0 / design))
                rows.append({"seed": run.seed, "limb": limb, "kind": kind, "stream": stream, "messages": n,
                             "span_s": span, "rate_hz": n / span, "design_hz": design, "live_s": live,
                             "live_rate_hz": n / live if live > 0 else math.nan,
                             "live_fraction": live / span})
    return pd.DataFrame(rows)


def latency_table(runs) -> pd.DataFrame:
    """Per run, limb and kind: send delay and fitted lags, ms; and per kind all of them pooled.

    Returns
    -------
    pandas.DataFrame
        ``seed, limb`` (``"all"`` in the pooled rows: one lag fitted to every limb of every run),
        ``kind, send_p50_ms, send_p99_ms`` (send time minus the measurement's time, over the
        evaluated span), ``lag_ms, lag_std_ms`` (:func:`fit_lag` of the positions at their
        measurement times: the filter's own lag), ``motion_to_output_ms, motion_to_output_std_ms``
        (the same fitted at the send times: the age of the motion a receiver sees), over the
        normal-tracking messages (:func:`normal_mask`).
    """
    rows, pooled = [], {}
    for run in runs:
        for limb in LIMBS:
            def path(t, limb=limb, run=run):
                return true_positions(run, t, limb)
            for kind, stream in _streams(limb).items():
                a = stream_arrays(run, stream)
                span = (a["t"] >= run.start(limb)) & (a["t"] < run.end_s)
                delay = 1000.0 * (a["sent"] - a["t"])[span]
                normal = normal_mask(run, a["t"], limb) if len(a["t"]) else np.zeros(0, bool)
                xyz = a.get("xyz", np.zeros((0, 3)))[normal]
                at_t, at_sent = (a["t"][normal], xyz, path), (a["sent"][normal], xyz, path)
                entry = pooled.setdefault(kind, {"t": [], "sent": [], "delay": []})
                entry["t"].append(at_t)
                entry["sent"].append(at_sent)
                entry["delay"].append(delay)
                rows.append({"seed": run.seed, "limb": limb, "kind": kind,
                             **_lag_columns(delay, [at_t], [at_sent])})
    for kind, entry in pooled.items():
        rows.append({"seed": "all", "limb": "all", "kind": kind,
                     **_lag_columns(np.concatenate(entry["delay"]), entry["t"], entry["sent"])})
    return pd.DataFrame(rows)


def _lag_columns(delay_ms, at_t, at_sent) -> dict:
    lag, lag_std = fit_lag(at_t)
    late, late_std = fit_lag(at_sent)
    return {"send_p50_ms": float(np.percentile(delay_ms, 50)) if len(delay_ms) else math.nan,
            "send_p99_ms": float(np.percentile(delay_ms, 99)) if len(delay_ms) else math.nan,
            "lag_ms": 1000.0 * lag, "lag_std_ms": 1000.0 * lag_std,
            "motion_to_output_ms": 1000.0 * late, "motion_to_output_std_ms": 1000.0 * late_std}


def tracking_table(runs) -> pd.DataFrame:
    """Per run, limb and kind: the 3-D position error during normal tracking (:func:`normal_mask`).

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, kind, messages, rms_mm, p95_mm, max_mm``, and ``step_p99_mm``, ``step_max_mm``:
        the change of the error vector from one message to the next (both in normal tracking), the
        scale a jump after a gap is to be read against (late fixes move the pose in normal tracking
        too).
    """
    rows = []
    for run in runs:
        for limb in LIMBS:
            for kind, stream in _streams(limb).items():
                a = stream_arrays(run, stream)
                chosen = normal_mask(run, a["t"], limb) if len(a["t"]) else np.zeros(0, bool)
                e = a["xyz"] - true_positions(run, a["t"], limb) if len(a["t"]) else np.zeros((0, 3))
                d = np.linalg.norm(e[chosen], axis=1)
                both = chosen[1:] & chosen[:-1]
                steps = np.linalg.norm(np.diff(e, axis=0), axis=1)[both] if len(e) > 1 else np.zeros(0)
                rows.append({"seed": run.seed, "limb": limb, "kind": kind, "messages": len(d),
                             "rms_mm": float(np.sqrt(np.mean(d ** 2))) if len(d) else math.nan,
                             "p95_mm": float(np.percentile(d, 95)) if len(d) else math.nan,
                             "max_mm": float(d.max()) if len(d) else math.nan,
                             "step_p99_mm": float(np.percentile(steps, 99)) if len(steps) else math.nan,
                             "step_max_mm": float(steps.max()) if len(steps) else math.nan})
    return pd.DataFrame(rows)


def _position_std(run: FusionRun, limb: str) -> np.ndarray:
    std = run.details.get("fusion", {}).get("position_std_mm", {}).get(limb)
    return np.zeros((0, 3)) if std is None else np.asarray(std, float).reshape(-1, 3)


def gap_table(runs, noise: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per gap and kind of stream: what it reported in the gap and how far off it was.

    Parameters
    ----------
    runs : list of FusionRun
    noise : pandas.DataFrame, optional
        :func:`tracking_table` (default: computed): the optical stream's normal-tracking RMS of the
        limb is the measurement noise the jump is set against.

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, length_s, t0_s, t1_s, kind, messages, coverage, end_error_mm, max_error_mm``
        (:func:`gap_figures`; NaN: no position), ``predicted_fraction`` (of the messages in the gap,
        those flagged ``P``: predicted, no measurement since the previous one), ``speed_mm_s`` (the
        limb's mean speed in the gap), ``std_end_mm`` (fused: the reported 3-D standard deviation at
        the gap's end), ``error_over_std`` (fused: the error at the end over that std: about 1 if the
        reported uncertainty is honest), ``recovery_s`` (:func:`recovery_time_s`: how long after the
        gap the error stays above :data:`RECOVERED_MM`), ``jump_mm`` (fused: :func:`largest_step_mm`
        within :data:`SNAP_S` after the gap), ``noise_mm`` (the optical stream's normal-tracking RMS
        of the limb).
    """
    noise = tracking_table(runs) if noise is None else noise
    rows = []
    for run in runs:
        for gap in run.gaps:
            t0, t1 = gap.t0 + run.truth_offset_s, gap.t1 + run.truth_offset_s
            grid = np.linspace(t0, t1, 41)
            speed = float(np.linalg.norm(np.diff(true_positions(run, grid, gap.limb), axis=0), axis=1).sum()
                          / gap.length_s)
            part = noise[(noise["seed"] == run.seed) & (noise["limb"] == gap.limb)
                         & (noise["kind"] == OPTICAL)]
            for kind, stream in _streams(gap.limb).items():
                a = stream_arrays(run, stream)
                e = a["xyz"] - true_positions(run, a["t"], gap.limb) if len(a["t"]) else np.zeros((0, 3))
                figures = gap_figures(a["t"], np.linalg.norm(e, axis=1), t0, t1, _design_rate(run, kind))
                inside = (a["t"] >= t0) & (a["t"] < t1) if len(a["t"]) else np.zeros(0, bool)
                figures["predicted_fraction"] = float(np.mean(a["flag"][inside] == FLAGS[PREDICTED])) \
                    if inside.any() else math.nan
                row = {"seed": run.seed, "limb": gap.limb, "length_s": gap.length_s, "t0_s": t0, "t1_s": t1,
                       "kind": kind, **figures, "speed_mm_s": speed, "std_end_mm": math.nan,
                       "error_over_std": math.nan,
                       "recovery_s": recovery_time_s(a["t"], np.linalg.norm(e, axis=1), t1),
                       "jump_mm": math.nan,
                       "noise_mm": float(part["rms_mm"].iloc[0]) if len(part) else math.nan}
                if kind == FUSED and len(a["t"]):
                    std = _position_std(run, gap.limb)
                    end = np.flatnonzero((a["t"] < t1) & (a["t"] >= t0))
                    if len(std) == len(a["t"]) and len(end):
                        row["std_end_mm"] = float(np.linalg.norm(std[end[-1]]))
                        row["error_over_std"] = row["end_error_mm"] / row["std_end_mm"]
                    row["jump_mm"] = largest_step_mm(a["t"], e, t1, t1 + SNAP_S)
                rows.append(row)
    return pd.DataFrame(rows)


def gap_curves(runs) -> pd.DataFrame:
    """The error against the time since each gap's start (long form), for the figures.

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, length_s, kind, since_start_s, error_mm, std_mm`` (fused: reported 3-D std;
        NaN for the optical stream), from :data:`CURVE_BEFORE_S` before the gap to
        :data:`CURVE_AFTER_S` after it.
    """
    parts = []
    for run in runs:
        for gap in run.gaps:
            t0, t1 = gap.t0 + run.truth_offset_s, gap.t1 + run.truth_offset_s
            for kind, stream in _streams(gap.limb).items():
                a = stream_arrays(run, stream)
                if not len(a["t"]):
                    continue
                chosen = (a["t"] >= t0 - CURVE_BEFORE_S) & (a["t"] < t1 + CURVE_AFTER_S)
                e = np.linalg.norm(a["xyz"][chosen] - true_positions(run, a["t"][chosen], gap.limb), axis=1)
                std = _position_std(run, gap.limb) if kind == FUSED else np.zeros((0, 3))
                std = np.linalg.norm(std[chosen], axis=1) if len(std) == len(a["t"]) \
                    else np.full(len(e), math.nan)
                parts.append(pd.DataFrame({"seed": run.seed, "limb": gap.limb, "length_s": gap.length_s,
                                           "kind": kind, "since_start_s": a["t"][chosen] - t0, "error_mm": e,
                                           "std_mm": std}))
    columns = ["seed", "limb", "length_s", "kind", "since_start_s", "error_mm", "std_mm"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)


def gap_path(run: FusionRun, gap: Gap | None = None) -> dict:
    """One limb's path through a gap, for the figure: truth, optical and fused positions.

    Parameters
    ----------
    run : FusionRun
    gap : Gap, optional
        Default: of the run's gaps nearest 0.5 s long (the issue's goal), the one its limb travels
        farthest in.

    Returns
    -------
    dict
        ``gap`` (Gap), ``t0``, ``t1`` (loop clock, s); per stream ``"truth"``, ``"optical"``,
        ``"fused"`` a dict of ``t`` (N,) s and ``xyz`` (N, 3) mm; ``"fused"`` also ``std`` (N, 3) mm
        (NaN when the stage reports none).
    """
    if gap is None:
        nearest = min(abs(g.length_s - 0.5) for g in run.gaps)
        candidates = [g for g in run.gaps if abs(g.length_s - 0.5) == nearest]

        def travel(g):
            p = true_positions(run, np.linspace(g.t0, g.t1, 21) + run.truth_offset_s, g.limb)
            return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        gap = max(candidates, key=travel)
    t0, t1 = gap.t0 + run.truth_offset_s, gap.t1 + run.truth_offset_s
    lo, hi = t0 - 2 * CURVE_BEFORE_S, t1 + CURVE_AFTER_S
    out = {"gap": gap, "t0": t0, "t1": t1}
    grid = np.arange(lo, hi, 1.0 / run.imu_rate_hz)
    out["truth"] = {"t": grid, "xyz": true_positions(run, grid, gap.limb)}
    for kind, stream in _streams(gap.limb).items():
        a = stream_arrays(run, stream)
        chosen = (a["t"] >= lo) & (a["t"] < hi) if len(a["t"]) else np.zeros(0, bool)
        out[kind] = {"t": a["t"][chosen], "xyz": a.get("xyz", np.zeros((0, 3)))[chosen]}
        if kind == FUSED:
            std = _position_std(run, gap.limb)
            out[kind]["std"] = std[chosen] if len(std) == len(a["t"]) \
                else np.full((int(chosen.sum()), 3), math.nan)
    return out


def orientation_table(runs) -> pd.DataFrame:
    """Per run, limb and kind: the orientation's angle to the truth over the evaluated span, deg.

    The ``Quat:`` stream (sensor to ENU, stamped on the tracker's clock) against the truth in ENU at
    the true instant (``t + imu_clock_offsets_s``); the fused one (sensor to world, on the cameras'
    clock) against the truth turned into the world frame (:func:`true_orientations_world`).

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, kind`` (``"quat"`` or ``"fused"``), ``messages, rms_deg, p95_deg``;
        ``heading_mean_deg``: for ``"quat"``, the mean of its heading error (the error's rotation
        ``q_true q^-1`` about ENU's up, signed; NaN for ``"fused"``), the part of the tracker's own
        error that a self-alignment on it takes into its rotation.
    """
    rows = []
    for run in runs:
        for limb in LIMBS:
            for kind, stream in (("quat", ORIENTATION_STREAMS[limb]), (FUSED, pose_stream(limb))):
                a = stream_arrays(run, stream)
                chosen = (a["t"] >= run.start(limb)) & (a["t"] < run.end_s) if len(a["t"]) \
                    else np.zeros(0, bool)
                if chosen.any():
                    t = a["t"][chosen]
                    k = LIMBS.index(limb)
                    clock = float(np.asarray(getattr(run.truth, "imu_clock_offsets_s", np.zeros(4)))[k])
                    truth = true_orientations_world(run, t, limb) if kind == FUSED else \
                        run.truth.orientations(t + clock - run.truth_offset_s)[:, k]
                    angle = angle_deg(a["q"][chosen], truth)
                    heading = math.degrees(float(np.mean(rotvec_from_quat(
                        quat_multiply(truth, quat_conjugate(a["q"][chosen])))[:, 2]))) if kind == "quat" \
                        else math.nan
                else:
                    angle, heading = np.zeros(0), math.nan
                rows.append({"seed": run.seed, "limb": limb, "kind": kind, "messages": len(angle),
                             "rms_deg": float(np.sqrt(np.mean(angle ** 2))) if len(angle) else math.nan,
                             "p95_deg": float(np.percentile(angle, 95)) if len(angle) else math.nan,
                             "heading_mean_deg": heading})
    return pd.DataFrame(rows)


def alignment_table(runs) -> pd.DataFrame:
    """Per run and limb: the fusion's alignment against the simulator's.

    Returns
    -------
    pandas.DataFrame
        ``seed, limb, aligned`` (the stage found one), ``rotation_error_deg`` (the estimated
        ENU-to-world rotation against the true one; ``tilt_error_deg``: the vertical's part,
        ``heading_error_deg``: the signed turn about ENU's up of ``true^-1 estimated``),
        ``rotation_std_deg`` (its own), ``clock_offset_ms``
        (estimated), ``clock_offset_error_ms``, ``lever_arm_error_mm`` (3-D; NaN where it was not
        determined), ``lever_arm_determined``: the stage's self-alignment; and ``refined_*`` of the
        same (``refined_rotation_error_deg``, ``refined_tilt_error_deg``: the world's vertical
        alone, ``refined_tilt_std_deg`` its own std, ``refined_clock_offset_error_ms``,
        ``refined_lever_arm_error_mm``): the alignment as the limb's filter had refined it from the
        fixes by the end of the run (NaN where the stage gave none).
    """
    rows = []
    for run in runs:
        alignments = run.details.get("fusion", {}).get("alignment", {})
        true_offsets = np.asarray(getattr(run.truth, "imu_clock_offsets_s", np.zeros(len(LIMBS))), float)
        true_arms = np.asarray(getattr(run.truth, "imu_lever_arms_mm", np.full((len(LIMBS), 3), math.nan)),
                               float)
        for k, limb in enumerate(LIMBS):
            a = alignments.get(limb)
            row = {"seed": run.seed, "limb": limb, "aligned": a is not None, "rotation_error_deg": math.nan,
                   "tilt_error_deg": math.nan, "heading_error_deg": math.nan, "rotation_std_deg": math.nan,
                   "clock_offset_ms": math.nan,
                   "clock_offset_error_ms": math.nan,
                   "lever_arm_error_mm": math.nan, "lever_arm_determined": False,
                   "refined_rotation_error_deg": math.nan, "refined_tilt_error_deg": math.nan,
                   "refined_tilt_std_deg": math.nan,
                   "refined_clock_offset_error_ms": math.nan,
                   "refined_lever_arm_error_mm": math.nan}
            refined = run.details.get("fusion", {}).get("refined", {}).get(limb)
            if refined is not None:
                turned = np.asarray(refined["enu_to_world"], float)
                arm = np.asarray(refined["lever_arm_mm"], float)
                true_up = quat_rotate(np.asarray(run.truth.enu_to_world, float), [0.0, 0.0, 1.0])
                up = quat_rotate(turned, [0.0, 0.0, 1.0])
                row.update({
                    "refined_rotation_error_deg": float(angle_deg(turned, np.asarray(run.truth.enu_to_world,
                                                                                     float))[0]),
                    "refined_tilt_error_deg": math.degrees(math.acos(min(1.0, float(up @ true_up)))),
                    "refined_tilt_std_deg": float(refined.get("tilt_std_deg", math.nan)),
                    "refined_clock_offset_error_ms": 1000.0 * (float(refined["clock_offset_s"])
                                                               - true_offsets[k]),
                    "refined_lever_arm_error_mm": float(np.linalg.norm(arm - true_arms[k]))})
            if a is not None:
                q = np.asarray(a["enu_to_board"], float)
                arm = np.array([math.nan if v is None else v for v in a["lever_arm_mm"]], float)
                true_q = np.asarray(run.truth.enu_to_world, float)
                rotation = float(angle_deg(q, true_q)[0])
                up, true_up = quat_rotate(q, [0.0, 0.0, 1.0]), quat_rotate(true_q, [0.0, 0.0, 1.0])
                error = rotvec_from_quat(quat_multiply(quat_conjugate(true_q), q))  # in ENU
                row.update({"rotation_error_deg": rotation,
                            "tilt_error_deg": math.degrees(math.acos(min(1.0, float(up @ true_up)))),
                            "heading_error_deg": math.degrees(float(error[2])),
                            "rotation_std_deg": math.nan if a.get("rotation_std_deg") is None
                            else float(a["rotation_std_deg"]),
                            "clock_offset_ms": 1000.0 * float(a["clock_offset_s"]),
                            "clock_offset_error_ms": 1000.0 * (float(a["clock_offset_s"]) - true_offsets[k]),
                            "lever_arm_error_mm": float(np.linalg.norm(arm - true_arms[k])),
                            "lever_arm_determined": bool(a.get("lever_arm_determined"))})
            rows.append(row)
    return pd.DataFrame(rows)


def figures(tables: dict) -> dict:
    """The summary's figures from the tables (:func:`rate_table` ... as ``rates``, ``latency``,
    ``tracking``, ``gaps``, ``orientation``, ``alignment``).

    Returns
    -------
    dict
        ``fused_rate_hz`` (the slowest limb's while sending), ``fused_live_fraction`` (the smallest
        share of the span a limb's fused stream was sending), ``optical_rate_hz`` (mean),
        ``fused_latency_ms`` /
        ``optical_latency_ms`` (motion to output) and ``fused_lag_ms`` / ``optical_lag_ms`` (at the
        measurement times), each the median of the limbs' fits (one tracker that fails does not
        stand for the others), ``fused_latency_worst_ms`` / ``optical_latency_worst_ms`` (the largest
        limb's), ``fused_send_p99_ms``, ``optical_send_p50_ms`` (all limbs),
        ``fused_gap_max_mm`` / ``fused_gap_end_mm`` (0.5 s gaps, the worst gap's), ``optical_gap_coverage``
        (0.5 s gaps, mean), ``optical_gap_max_mm`` (the worst, NaN where no gap had a position),
        ``fused_normal_rms_mm`` / ``optical_normal_rms_mm`` (the median of the limbs' RMS),
        ``fused_normal_worst_mm`` / ``optical_normal_worst_mm`` (the largest limb's RMS),
        ``jump_mm`` (the largest), ``jump_noise_ratio`` (largest jump over its limb's noise),
        ``normal_step_p99_mm`` (fused: the largest of the limbs' p99 step in normal tracking),
        ``fused_recovery_s`` / ``optical_recovery_s`` (0.5 s gaps, the slowest), ``fused_error_over_std``
        (0.5 s gaps, the largest),
        ``fused_orientation_rms_deg`` / ``quat_orientation_rms_deg``, ``rotation_error_deg``,
        ``clock_offset_error_ms`` (the worst limb's, absolute), ``lever_arm_error_mm`` (the worst
        determined one), ``tilt_error_deg`` and ``heading_error_deg`` (the rotation's vertical and
        heading, the worst limb's, absolute): the self-alignment's; ``quat_heading_mean_deg`` (the
        ``Quat:`` stream's mean heading error, the worst limb's, absolute) and
        ``heading_beyond_quat_deg`` (the worst limb's self-alignment heading error less its
        ``Quat:`` stream's mean heading error: the part the alignment adds to the tracker's own);
        ``refined_rotation_error_deg``,
        ``refined_tilt_error_deg`` (the world's vertical alone, the worst tracker),
        ``refined_vertical_error_deg`` (the vertical of the tracker most certain of it, which the
        others share, the worst run), ``refined_clock_offset_error_ms``,
        ``refined_lever_arm_error_mm``: the same of the alignment as the filters had refined it by
        the run's end.
    """
    rates, latency, tracking = tables["rates"], tables["latency"], tables["tracking"]
    gaps, orientation, alignment = tables["gaps"], tables["orientation"], tables["alignment"]

    def kind(table, name):
        return table[table["kind"] == name]

    def rms(values):
        values = np.asarray(values, float)
        return float(np.sqrt(np.nanmean(values ** 2))) if np.isfinite(values).any() else math.nan

    def worst(values):
        values = np.asarray(values, float)
        return float(np.nanmax(values)) if np.isfinite(values).any() else math.nan

    def median(values):
        values = np.asarray(values, float)
        return float(np.nanmedian(values)) if np.isfinite(values).any() else math.nan

    pooled = latency[latency["limb"] == "all"].set_index("kind")
    limbs = latency[latency["limb"] != "all"]
    half = gaps[np.isclose(gaps["length_s"], 0.5)]
    fused_gaps = kind(gaps, FUSED)
    ratio = fused_gaps["jump_mm"] / fused_gaps["noise_mm"]
    return {
        "fused_rate_hz": float(kind(rates, FUSED)["live_rate_hz"].min()),
        "fused_live_fraction": float(kind(rates, FUSED)["live_fraction"].min()),
        "optical_rate_hz": float(kind(rates, OPTICAL)["rate_hz"].mean()),
        "fused_latency_ms": median(kind(limbs, FUSED)["motion_to_output_ms"]),
        "optical_latency_ms": median(kind(limbs, OPTICAL)["motion_to_output_ms"]),
        "fused_latency_worst_ms": worst(kind(limbs, FUSED)["motion_to_output_ms"]),
        "optical_latency_worst_ms": worst(kind(limbs, OPTICAL)["motion_to_output_ms"]),
        "fused_lag_ms": median(kind(limbs, FUSED)["lag_ms"]),
        "optical_lag_ms": median(kind(limbs, OPTICAL)["lag_ms"]),
        "fused_send_p99_ms": float(pooled.loc[FUSED, "send_p99_ms"]),
        "optical_send_p50_ms": float(pooled.loc[OPTICAL, "send_p50_ms"]),
        "fused_gap_max_mm": worst(kind(half, FUSED)["max_error_mm"]),
        "fused_gap_end_mm": worst(kind(half, FUSED)["end_error_mm"]),
        "optical_gap_coverage": float(kind(half, OPTICAL)["coverage"].mean()),
        "optical_gap_max_mm": worst(kind(half, OPTICAL)["max_error_mm"]),
        "fused_normal_rms_mm": median(kind(tracking, FUSED)["rms_mm"]),
        "optical_normal_rms_mm": median(kind(tracking, OPTICAL)["rms_mm"]),
        "fused_normal_worst_mm": worst(kind(tracking, FUSED)["rms_mm"]),
        "optical_normal_worst_mm": worst(kind(tracking, OPTICAL)["rms_mm"]),
        "jump_mm": worst(fused_gaps["jump_mm"]),
        "jump_noise_ratio": worst(ratio),
        "normal_step_p99_mm": worst(kind(tracking, FUSED)["step_p99_mm"]),
        "fused_recovery_s": worst(kind(half, FUSED)["recovery_s"]),
        "optical_recovery_s": worst(kind(half, OPTICAL)["recovery_s"]),
        "fused_error_over_std": worst(kind(half, FUSED)["error_over_std"]),
        "fused_orientation_rms_deg": rms(kind(orientation, FUSED)["rms_deg"]),
        "quat_orientation_rms_deg": rms(kind(orientation, "quat")["rms_deg"]),
        "rotation_error_deg": worst(alignment["rotation_error_deg"]),
        "tilt_error_deg": worst(alignment["tilt_error_deg"]),
        "heading_error_deg": worst(np.abs(alignment["heading_error_deg"])),
        "quat_heading_mean_deg": worst(np.abs(kind(orientation, "quat")["heading_mean_deg"])),
        "heading_beyond_quat_deg": worst(np.abs(_heading_beyond_quat(alignment, orientation))),
        "clock_offset_error_ms": worst(np.abs(alignment["clock_offset_error_ms"])),
        "lever_arm_error_mm": worst(alignment.loc[alignment["lever_arm_determined"], "lever_arm_error_mm"]),
        "refined_rotation_error_deg": worst(alignment["refined_rotation_error_deg"]),
        "refined_tilt_error_deg": worst(alignment["refined_tilt_error_deg"]),
        "refined_vertical_error_deg": worst([_best_vertical_error(rows)
                                             for _, rows in alignment.groupby("seed")]),
        "refined_clock_offset_error_ms": worst(np.abs(alignment["refined_clock_offset_error_ms"])),
        "refined_lever_arm_error_mm": worst(alignment["refined_lever_arm_error_mm"]),
    }


def _heading_beyond_quat(alignment, orientation) -> np.ndarray:
    """Per seed and limb, the self-alignment's heading error less the ``Quat:`` stream's mean
    heading error (which a rotation fitted to that stream's orientations takes on), deg."""
    quat = orientation[orientation["kind"] == "quat"].set_index(["seed", "limb"])["heading_mean_deg"]
    own = [quat.get((seed, limb), math.nan) for seed, limb in zip(alignment["seed"], alignment["limb"],
                                                                  strict=True)]
    return np.asarray(alignment["heading_error_deg"], float) - np.asarray(own, float)


def _best_vertical_error(rows) -> float:
    """Of one run's trackers, the vertical error of the one most certain of it (the vertical the
    trackers share: the others take it as their reference), deg; NaN without one."""
    known = rows[np.isfinite(rows["refined_tilt_std_deg"]) & np.isfinite(rows["refined_tilt_error_deg"])]
    if known.empty:
        return math.nan
    return float(known.loc[known["refined_tilt_std_deg"].idxmin(), "refined_tilt_error_deg"])


def all_tables(runs) -> dict:
    """Every table of the experiment: ``rates, latency, tracking, gaps, gap_curves, orientation,
    alignment`` (pandas.DataFrame each)."""
    tracking = tracking_table(runs)
    return {"rates": rate_table(runs), "latency": latency_table(runs), "tracking": tracking,
            "gaps": gap_table(runs, tracking), "gap_curves": gap_curves(runs),
            "orientation": orientation_table(runs), "alignment": alignment_table(runs)}


def comparison_table(summary: dict) -> pd.DataFrame:
    """Rate and latency of both streams beside the thesis' and the HTC Vive's published figures.

    Parameters
    ----------
    summary : dict
        :func:`figures`.

    Returns
    -------
    pandas.DataFrame
        ``what, source`` (``vreelab``, ``thesis``, ``HTC Vive``), ``rate_hz, latency_ms`` (vreelab:
        motion to output, fitted; the thesis: its processing time per frame set, 6.3.2; the Vive: as
        published [37]), ``section`` (the thesis' section, for the published figures).
    """
    def ref(key):
        return float(THESIS[key].value)

    rows = [("vreelab optical pos/ (this run, simulated)", "vreelab", summary["optical_rate_hz"],
             summary["optical_latency_ms"], ""),
            ("vreelab fused pose/ (this run, simulated)", "vreelab", summary["fused_rate_hz"],
             summary["fused_latency_ms"], ""),
            ("thesis: positions (processing per frame set)", "thesis", ref("position_rate"),
             ref("frame_latency"), f"{THESIS['position_rate'].section}, {THESIS['frame_latency'].section}"),
            ("thesis: orientations", "thesis", ref("orientation_rate"), math.nan,
             THESIS["orientation_rate"].section),
            ("HTC Vive controller [37]", "HTC Vive", ref("vive_rate"), math.nan, THESIS["vive_rate"].section),
            ("HTC Vive [37]", "HTC Vive", ref("vive_update_rate"), ref("vive_latency"),
             THESIS["vive_update_rate"].section)]
    return pd.DataFrame(rows, columns=["what", "source", "rate_hz", "latency_ms", "section"])
