"""The optical tracking pipeline: the stages of thesis Fig. 4.4 composed.

masks -> blobs -> correspondence -> triangulation -> allocation -> Kalman, as
two trackers over the same stages:

* :class:`PairedTracker`, the thesis' way (5.2.1): the frames of all cameras
  taken at about the same time form a frame set (paired by timestamp); its
  blobs are matched and triangulated, the points allocated to limbs, and the
  Kalman filter outputs the measured positions plus a predicted mid-frame
  position between frame sets (30 fps -> 60 Hz);
* :class:`AsyncTracker`: each camera's frame is used alone at its own time;
  every blob gets its own measurement time (the frame's exposure start plus
  its rolling-shutter line), and each tracked limb's filter takes that
  camera's 2-D observation (SCAAT, Welch & Bishop 1997); triangulation of
  near-simultaneous blobs only starts tracks (thesis Ch. 7: the webcams are
  not synchronised, and a hand at 2 m/s moves 10 mm in 5 ms).

This module holds no maths of its own and no sockets, threads or clocks: it calls the
stage functions, each inside a timer hook that the caller may pass
(:class:`vreelab.live.StageTimer`; thesis 6.3.2 reports per-stage latency). The
live loop (sources, network) is built on it. Both trackers save and restore their
tracking state (``state``, ``from_state``) for replay and restarts.
"""

from __future__ import annotations

import contextlib
import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from .._state import check_state
from ..camera import exposure_start, exposure_time, frame_time
from ..conventions import FLAGS, LOST, MEASURED, PREDICTED
from ._filter_kernels import pixel_distance, project_point
from .blobs import detect_blobs
from .correspondence import CorrespondenceParameters, correspond


class _NoTiming:
    """The stage hook of a tracker that nobody times: every stage runs as it is."""

    def time(self, stage: str):
        return contextlib.nullcontext()

    def summary(self) -> dict:
        return {}


def pair_frames(frames, camera_names, tolerance_s: float, time_of=None):
    """Group a time-ordered stream of frames into frame sets, one frame per camera at most.

    The thesis' way of combining unsynchronised webcams: a frame set closes when a
    camera delivers its next frame, or when a frame was taken more than ``tolerance_s``
    after the set's first one.

    Parameters
    ----------
    frames : iterable of Frame
    camera_names : sequence of str
    tolerance_s : float
    time_of : callable, optional
        ``time_of(frame)`` -> s, the time to pair by (default: ``frame.timestamp_s``; the
        trackers pass the timestamp less the camera's known delay).

    Yields
    ------
    dict of camera name to Frame
    """
    names = set(camera_names)
    time_of = time_of or (lambda frame: frame.timestamp_s)
    current: dict = {}
    first = None
    for frame in frames:
        if frame.camera not in names:
            continue
        t = time_of(frame)
        if current and (frame.camera in current or t - first > tolerance_s):
            yield current
            current, first = {}, None
        if first is None:
            first = t
        current[frame.camera] = frame
    if current:
        yield current


@dataclass(frozen=True)
class TrackerParameters:
    """Settings of the trackers (the stages' own parameters inside)."""

    blob_options: dict = field(default_factory=dict)  # keyword arguments of detect_blobs
    correspondence: CorrespondenceParameters = field(default_factory=CorrespondenceParameters)
    pairing_tolerance_s: float = 0.5 / 30.0  # thesis pairing: half a frame period


def detect_all(frames_by_camera: dict, masks: dict, params: TrackerParameters) -> dict:
    """Blobs of each camera's frame, ``{name: Blobs}``."""
    return {name: detect_blobs(frame.image, mask=masks.get(name), **params.blob_options)
            for name, frame in frames_by_camera.items()}


def locate_frame_set(cameras, frames_by_camera: dict | None, masks: dict | None, params: TrackerParameters,
                     timer=None, blobs: dict | None = None):
    """Blobs, correspondence and triangulation of one frame set (the paired tracker's step, the
    ``locate`` command, the resting marker's rigs).

    Parameters
    ----------
    cameras : sequence of Camera
        The cameras to locate with, with poses; a subset of the frame set's (one rig) is fine.
    frames_by_camera : dict of camera name -> Frame, or None with ``blobs``
    masks : dict of camera name -> bool mask, or None
    params : TrackerParameters
    timer : optional
        Times the stages: ``timer.time(stage)`` is a context manager around each
        (:class:`vreelab.live.StageTimer`); default: not timed.
    blobs : dict of camera name -> Blobs, optional
        The frames' blobs, already detected (:func:`detect_all`): detected once, the same blobs
        serve several locates (each rig on its own) or records; then ``frames_by_camera`` and
        ``masks`` are not used.

    Returns
    -------
    Correspondences
        Over ``cameras``; a camera without a frame (or blobs) contributes no blobs.
    """
    timer = timer or _NoTiming()
    if blobs is None:
        with timer.time("blobs"):
            blobs = detect_all(frames_by_camera, masks or {}, params)
    xy = [blobs[c.name].xy if c.name in blobs else np.zeros((0, 2)) for c in cameras]
    with timer.time("correspondence"):
        return correspond(cameras, xy, params.correspondence)


@dataclass(frozen=True, eq=False)
class TrackOutput:
    """The limbs at one output time: the design's ``Pos:`` messages before encoding.

    Attributes
    ----------
    t : float
        s, on the timestamp clock.
    positions : ndarray of shape (4, 3)
        mm, NaN where lost; in the order of :data:`vreelab.conventions.LIMBS`.
    flags : tuple of str
        The flag of each limb's track state (:data:`vreelab.conventions.FLAGS`): ``"M"``
        measured, ``"P"`` predicted, ``"L"`` lost.
    position_std : ndarray of shape (4, 3), optional
        mm, each position's standard deviation per axis from its filter's covariance (NaN where
        lost); given by the fixed-rate outputs of :class:`AsyncTracker` (the fusion's fixes).
    """

    t: float
    positions: np.ndarray
    flags: tuple
    position_std: np.ndarray | None = None


def _output(t, allocations):
    return TrackOutput(float(t), np.array([a.position for a in allocations]),
                       tuple(FLAGS[a.track_state] for a in allocations))


class PairedTracker:
    """The thesis' tracker: frame sets paired by timestamp, triangulated, allocated, filtered.

    Parameters
    ----------
    cameras : sequence of Camera
    masks : dict of camera name to bool mask, optional
    params : TrackerParameters, optional
    allocator : LimbAllocator, optional
        Default: :class:`vreelab.optical.LimbAllocator` with its defaults.
    timer : optional
        Times the stages (``blobs``, ``correspondence``, ``allocation``, ``kalman``) of every
        frame set: :class:`vreelab.live.StageTimer`; default: not timed.
    """

    def __init__(self, cameras, masks=None, params=None, allocator=None, timer=None):
        from .allocation import LimbAllocator

        self.cameras = list(cameras)
        self.masks = dict(masks or {})
        self.params = params or TrackerParameters()
        self.allocator = allocator or LimbAllocator()
        self.timer = timer or _NoTiming()
        self._last_t = None

    def update(self, frame_set: dict):
        """One frame set -> the measured output at its time and the mid-frame prediction.

        Returns
        -------
        list of TrackOutput
            The frame set's output (flags M where a point was allocated), then the
            prediction half a frame period later (flags P): 30 fps in, 60 Hz out.
        """
        by_name = {c.name: c for c in self.cameras}
        times = [frame_time(by_name[n], f.timestamp_s)
                 for n, f in frame_set.items()]
        t = float(np.mean(times))
        if self._last_t is not None:
            t = max(t, self._last_t)  # the allocator's clock never runs backwards
        found = locate_frame_set(self.cameras, frame_set, self.masks, self.params, self.timer)
        with self.timer.time("allocation"):
            allocations = self.allocator.update(t, found.points)
        period = (t - self._last_t) if self._last_t is not None else 1.0 / 30.0
        self._last_t = t
        with self.timer.time("kalman"):
            mid = self.allocator.peek(t + 0.5 * min(period, 2.0 / 30.0))
        return [_output(t, allocations), _output(t + 0.5 * min(period, 2.0 / 30.0), mid)]

    def state(self) -> dict:
        """The tracking state as plain numbers (JSON-able): ``allocator`` (its ``state()``) and
        ``last_t``, the time of the last frame set, s (None before the first);
        :meth:`from_state` restores it."""
        return {"allocator": self.allocator.state(), "last_t": self._last_t}

    def from_state(self, state: dict) -> PairedTracker:
        """Continue from a state of :meth:`state` (into a tracker with the same kind of allocator);
        returns self."""
        check_state(state, "PairedTracker", ("allocator", "last_t"))
        self.allocator.from_state(state["allocator"])
        self._last_t = None if state["last_t"] is None else float(state["last_t"])
        return self

    def run(self, frames):
        """All outputs of a time-ordered frame stream (frames paired by :func:`pair_frames`)."""
        outputs = []
        names = [c.name for c in self.cameras]
        by_name = {c.name: c for c in self.cameras}

        def taken(frame):
            return frame_time(by_name[frame.camera], frame.timestamp_s)

        for frame_set in pair_frames(frames, names, self.params.pairing_tolerance_s, taken):
            outputs.extend(self.update(frame_set))
        return outputs


class AsyncTracker:
    """Tracking with unsynchronised cameras: each blob is a 2-D observation at its own time.

    Every tracked limb's filter takes the blobs of each camera as they come,
    at the exposure time of their rolling-shutter line (SCAAT). A blob that
    fits no tracked limb waits in a pool; when two or more cameras hold such
    blobs within ``pool_window_s`` they are matched and triangulated, and the
    points go to the allocator, which starts or re-identifies limbs. Observations
    are processed in time order: a frame's blobs are held until no earlier
    exposure can still arrive (the next frame's exposure start).

    Parameters
    ----------
    cameras : sequence of Camera
        With poses and, for the timing, the camera file's ``timestamp_offset_s``,
        ``readout``, ``line_time_s``, ``exposure_s`` fields.
    masks, params, allocator, timer : as for :class:`PairedTracker`.
    pool_window_s : float
        Blobs of different cameras this close in time may start a track together.
    reorder_margin_s : float
        How long observations wait beyond the newest frame's exposure start, s (a few
        standard deviations of the timestamp jitter); one that still comes late is used
        at the time already reached.
    coarse_gate_px : float
        A blob farther than this from a limb's predicted pixel in that frame is not
        tested against it (the Mahalanobis gate is the real one; this only saves work).
    output_period_s : float, optional
        Output the limbs at a fixed rate instead of at every observation: every
        ``output_period_s`` (half the frame period: the thesis' 60 Hz from 30 fps cameras) the
        filters' prediction at that time, flagged ``M`` for a limb measured since the previous
        output, ``P`` for one only predicted, ``L`` lost. An output is made once every
        observation before its time has been processed, and before any after it, so it is the
        prediction from exactly the observations up to then. ``output_times`` lists them.
    on_residual : callable, optional
        ``on_residual(t, camera, limb, residual)`` for every observation within ``coarse_gate_px``
        of a tracked limb's predicted pixel: ``residual`` (2,) px, the blob less the projection of
        the nearest limb's position predicted at ``t`` (before this blob updates it), whether the
        filter then takes the blob or not (the moved-camera check,
        :class:`vreelab.optical.CameraMotionMonitor`).
    on_observation : callable, optional
        ``on_observation(t, camera, limb, uv)`` for every blob a tracked limb's filter takes:
        ``camera`` the :class:`~vreelab.camera.Camera`, ``limb`` its index, ``uv`` (2,) px, ``t``
        the time it was applied at (the observations themselves, beside the filter's outputs:
        the IMU fusion's self-alignment fits a trajectory to them, :mod:`vreelab.fusion.trajectory`).
    """

    def __init__(self, cameras, masks=None, params=None, allocator=None,
                 pool_window_s: float = 1.0 / 30.0, reorder_margin_s: float = 0.008,
                 coarse_gate_px: float = 150.0, timer=None, output_period_s: float | None = None,
                 on_residual=None, on_observation=None):
        from .allocation import LimbAllocator

        self.cameras = {c.name: c for c in cameras}
        self.camera_list = list(cameras)
        for c in self.camera_list:
            if not c.has_pose:
                raise ValueError(f"cameras: camera {c.name!r} has no extrinsics (R, t)")
        self.masks = dict(masks or {})
        self.params = params or TrackerParameters()
        self.allocator = allocator or LimbAllocator()
        self.pool_window_s = pool_window_s
        self.reorder_margin_s = reorder_margin_s
        self.coarse_gate_px = coarse_gate_px
        self.timer = timer or _NoTiming()
        self._pending = []  # (t, camera name, uv (2,), frame key)
        self._pool = []  # unassigned observations: (t, camera name, uv)
        self._now = None
        if output_period_s is not None and not (np.isfinite(output_period_s) and output_period_s > 0):
            raise ValueError(f"output_period_s: expected a positive period in s, got {output_period_s!r}")
        self.output_period_s = output_period_s
        self.output_times = []
        self._next_output = None
        self._measured = set()  # limbs measured since the last fixed-rate output
        self._ticks = []
        self.on_residual = on_residual
        self.on_observation = on_observation

    def update(self, frame):
        """One camera's frame; returns the outputs of the observations that became due.

        Returns
        -------
        list of TrackOutput
            One per processed observation time at which a limb was measured; with an
            ``output_period_s``, the fixed-rate outputs whose time has been reached.
        """
        if frame.camera not in self.cameras:
            raise ValueError(f"frame: camera {frame.camera!r} is not among the tracker's cameras")
        with self.timer.time("blobs"):
            blobs = detect_blobs(frame.image, mask=self.masks.get(frame.camera), **self.params.blob_options)
        return self.observe(frame.camera, frame.index, frame.timestamp_s, blobs.xy)

    def observe(self, camera_name: str, index: int, timestamp_s: float, xy):
        """One camera's frame already reduced to its blobs (a camera node's detections): as
        :meth:`update` from the blob centroids on.

        Parameters
        ----------
        camera_name : str
        index : int
            The camera's frame number.
        timestamp_s : float
            The frame's capture timestamp, s, on the tracker's clock.
        xy : ndarray of shape (N, 2)
            The blob centroids, px (after the masks).

        Returns
        -------
        list of TrackOutput
        """
        camera = self.cameras.get(camera_name)
        if camera is None:
            raise ValueError(f"camera_name: camera {camera_name!r} is not among the tracker's cameras")
        xy = np.asarray(xy, float).reshape(-1, 2)
        start = exposure_start(camera, timestamp_s)
        times = exposure_time(camera, timestamp_s, xy)
        key = (camera_name, index)
        for t, uv in zip(times, xy, strict=True):
            self._pending.append((float(t), camera_name, uv, key))
        self._pending.sort(key=lambda item: item[0])
        # Frames arrive in the order of their host timestamps, and each camera's lag behind its
        # exposure differs (its clock offset and delivery delay): any camera's next frame started
        # its exposure after ``exposure_start(that camera, now)``, so observations before the
        # earliest of these are complete. Timestamps jitter too: hold a margin.
        horizon = min(start, *(exposure_start(c, timestamp_s) for c in self.camera_list)) \
            - self.reorder_margin_s
        due = [p for p in self._pending if p[0] <= horizon]
        self._pending = [p for p in self._pending if p[0] > horizon]
        return self._results(self._process(due), horizon)

    def flush(self):
        """Process every observation still held (at the end of a recording)."""
        due, self._pending = self._pending, []
        return self._results(self._process(due), self._now)

    def run(self, frames):
        outputs = []
        for frame in frames:
            outputs.extend(self.update(frame))
        outputs.extend(self.flush())
        return outputs

    def peek(self, t: float) -> TrackOutput:
        """The limbs' predicted positions at ``t`` (any output rate, e.g. 60 Hz)."""
        return _output(t, self.allocator.peek(max(t, self.allocator.t or t)))

    def state(self) -> dict:
        """The tracking state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``allocator`` (its ``state()``); ``pending``, the observations held back for time
            order, each ``[t, camera, [u, v], [camera, frame index]]``; ``pool``, the blobs
            that fit no limb, each ``[t, camera, [u, v]]``; ``now``, the time reached, s (or None);
            ``next_output``, the next fixed-rate output's time (or None), and ``measured``, the
            limbs measured since the last one.
        """
        return {"allocator": self.allocator.state(),
                "pending": [[float(t), name, [float(v) for v in uv], [key[0], int(key[1])]]
                            for t, name, uv, key in self._pending],
                "pool": [[float(t), name, [float(v) for v in uv]] for t, name, uv in self._pool],
                "now": None if self._now is None else float(self._now),
                "next_output": self._next_output, "measured": sorted(self._measured)}

    def from_state(self, state: dict) -> AsyncTracker:
        """Continue from a state of :meth:`state` (into a tracker with the same cameras and kind of
        allocator); returns self."""
        check_state(state, "AsyncTracker", ("allocator", "pending", "pool", "now"))
        self.allocator.from_state(state["allocator"])
        self._pending = [(float(t), name, np.array(uv, float), (key[0], int(key[1])))
                         for t, name, uv, key in state["pending"]]
        self._pool = [(float(t), name, np.array(uv, float)) for t, name, uv in state["pool"]]
        self._now = None if state["now"] is None else float(state["now"])
        # States saved before fixed-rate outputs existed have neither field.
        next_output = state.get("next_output")
        self._next_output = None if next_output is None else float(next_output)
        self._measured = {int(k) for k in state.get("measured", ())}
        return self

    # --- internals ---------------------------------------------------------------

    def _results(self, outputs, reached):
        """What update and flush return: the observations' outputs, or the fixed-rate ones up to
        ``reached`` (every observation up to then processed)."""
        if self.output_period_s is None:
            return outputs
        if reached is not None:
            self._outputs_until(reached, inclusive=True)
        ticks, self._ticks = self._ticks, []
        return ticks

    def _outputs_until(self, t, inclusive=False):
        """The fixed-rate outputs before ``t`` (or at it), into ``self._ticks``."""
        if self.output_period_s is None:
            return
        if self._next_output is None:
            self._next_output = float(t)
        while self._next_output < t or (inclusive and self._next_output == t):
            tick = self._next_output
            when = max(tick, self.allocator.t or tick)
            out = self.allocator.peek(when)
            flags = tuple(FLAGS[LOST] if a.track_state == LOST else
                          FLAGS[MEASURED] if k in self._measured else FLAGS[PREDICTED]
                          for k, a in enumerate(out))
            std = np.array([np.sqrt(np.diag(f.peek(when)[1])) if f.initialized and flag != FLAGS[LOST]
                            else np.full(3, np.nan)
                            for f, flag in zip(self.allocator.filters, flags, strict=True)])
            self._ticks.append(TrackOutput(tick, np.array([a.position for a in out]), flags, std))
            self.output_times.append(tick)
            self._measured = set()
            self._next_output = tick + self.output_period_s

    def _process(self, due):
        outputs = []
        gate = self.allocator.params.kalman.gate(2)  # a distance, not squared
        filters = self.allocator.filters
        used_by_frame = defaultdict(set)
        near = {}  # (frame, limb) -> the limb's predicted pixel in that frame, a coarse gate
        for t, name, uv, key in due:
            self._outputs_until(t)
            camera = self.cameras[name]
            t = max(t, self._now or t)
            self._now = t
            with self.timer.time("kalman"):
                uv = np.asarray(uv, float)
                best, best_distance = None, math.inf
                for limb, f in enumerate(filters):
                    if (key, limb) not in near:
                        live = f.initialized and f.track_state_at(t) != LOST
                        near[(key, limb)] = project_point(camera.K, camera.dist, camera.R, camera.t,
                                                          f.peek(t)[0])[0] if live else None
                    predicted = near[(key, limb)]
                    # NaN (behind the camera) fails the comparison and is skipped too.
                    if predicted is None or limb in used_by_frame[key] or not \
                            math.hypot(uv[0] - predicted[0], uv[1] - predicted[1]) <= self.coarse_gate_px:
                        continue
                    # The nearest limb within the gate that this frame has not measured yet
                    # (f.mahalanobis_pixel without its checks of t and uv: both are the tracker's).
                    xs, Ps, _ = f._model_predictions(t)
                    distance = pixel_distance(camera.K, camera.dist, camera.R, camera.t, xs, Ps, uv,
                                              f._pixel_R)
                    if distance <= gate and distance < best_distance:
                        best, best_distance = limb, distance
                if self.on_residual is not None:
                    self._report_residual(t, name, uv, key, len(filters), near)
                if best is not None:
                    used = filters[best].update_pixel(t, camera, uv, gate=False)
                    if used:
                        if self.on_observation is not None:
                            self.on_observation(float(t), camera, best, uv)
                        used_by_frame[key].add(best)
                        self._measured.add(best)
                        self.allocator.t = t
                        outputs.append(self._measured_output(t, best))
                        continue
            self._pool.append((t, name, uv))
            outputs.extend(self._start_tracks(t))
        return outputs

    def _report_residual(self, t, name, uv, key, n_limbs, near):
        """``on_residual`` of the blob ``uv`` against the nearest limb's predicted pixel, if any."""
        nearest, residual = None, None
        for limb in range(n_limbs):
            predicted = near.get((key, limb))
            if predicted is None:
                continue
            offset = uv - predicted
            distance = math.hypot(offset[0], offset[1])
            if distance <= self.coarse_gate_px and (residual is None or distance < math.hypot(*residual)):
                nearest, residual = limb, offset
        if nearest is not None:
            self.on_residual(float(t), name, nearest, residual)

    def _measured_output(self, t, limb):
        out = self.allocator.peek(t)
        flags = tuple(FLAGS[MEASURED] if k == limb else FLAGS[a.track_state] for k, a in enumerate(out))
        return TrackOutput(float(t), np.array([a.position for a in out]), flags)

    def _start_tracks(self, now):
        self._pool = [p for p in self._pool if now - p[0] <= self.pool_window_s]
        names = {p[1] for p in self._pool}
        if len(names) < 2:
            return []
        latest = {}
        for t, name, uv in self._pool:
            latest.setdefault(name, []).append((t, uv))
        blobs = [np.array([uv for _, uv in latest.get(c.name, [])]).reshape(-1, 2)
                 for c in self.camera_list]
        with self.timer.time("correspondence"):
            found = correspond(self.camera_list, blobs, self.params.correspondence)
        if not len(found):
            return []
        t = max(now, self.allocator.t or now)
        self._now = t
        with self.timer.time("allocation"):
            allocations = self.allocator.update(t, found.points)
        taken = {int(a.point_index) for a in allocations if a.point_index >= 0}
        self._measured.update(k for k, a in enumerate(allocations) if a.point_index >= 0)
        if not taken:
            return []
        # Blobs of the points that started or re-found a limb leave the pool.
        used = set()
        for k in taken:
            for c, index in enumerate(found.blob_index[k]):
                if index >= 0:
                    used.add((self.camera_list[c].name, index))
        counters = defaultdict(int)
        kept = []
        for t_obs, name, uv in self._pool:
            i = counters[name]
            counters[name] += 1
            if (name, i) not in used:
                kept.append((t_obs, name, uv))
        self._pool = kept
        return [_output(t, allocations)]
