"""The wand's two LEDs in every camera's frames, told apart and matched across cameras.

The first half of wand calibration (the thesis calibrates from one board view per camera
instead, 4.3.2, 5.2.1): a wand with two LEDs at a known distance is waved through the volume,
and a bundle adjustment refines every camera from the LEDs' centroids. This module gives it
those centroids, labelled: the same letter (A or B) is the same LED in every camera of a frame
set and, within a ``segment``, over time.

How (:func:`wand_observations`):

1. **Blobs.** Every frame's blobs (:func:`vreelab.optical.detect_blobs` with the camera's
   filter mask); only frames with exactly two blobs are used (one LED hidden, merged with the
   other or joined by a reflection: the frame is dropped), and only when both blobs are clear
   of the image's border and of masked pixels (:data:`CLEARANCE_PX` beyond their radius).
2. **Tracks per camera.** A camera's consecutive two-blob frames (at most ``max_gap_frames``
   apart) are linked when one pairing of the blobs with the previous frame's (moved on by
   their image velocity) is clearly better than the other (its displacement less than
   ``TRACK_RATIO`` times the other's); otherwise a new track starts. Within a track the
   order of the two blobs is the same LED throughout. Each blob's image velocity (px/s) comes
   from its neighbours in the track.
3. **Frame sets.** The cameras are unsynchronised: records are grouped greedily in time as the
   thesis' frame sets (:func:`vreelab.optical.pair_frames`): a set holds one frame per camera at
   most, all within ``pair_tolerance_s`` of its first (default half a frame period, so each
   camera contributes its nearest frame). The time of a record is the mean exposure time of
   its two blobs (each blob's line of the rolling shutter, :func:`vreelab.camera.exposure_time`).
4. **Matching across cameras.** In each set the blobs are moved to the set's time by their
   image velocity, and for every pair of cameras the two pairings of their blobs are scored by
   the symmetric epipolar distance of the starting cameras (the larger of the two LEDs'). A
   pairing counts as a vote for the relation of the two cameras' tracks when it is within
   ``epipolar_gate_px`` and the other pairing is not (a wand close to an epipolar line gives
   no vote). The votes of all sets tie the tracks together (a spanning tree of the strongest
   majorities); each connected family of tracks is one ``segment`` with one labelling.
5. **Check.** In every set, with the final labels, each pair of cameras must agree within the
   gate; the camera with most disagreements is dropped until all agree, and sets left with
   fewer than two cameras are dropped, as are cameras of a set outside the set's main segment.
6. **Joining over time.** Families are joined where a set of one follows a set of another
   within ``JOIN_GAP_S`` and the LEDs triangulated with the starting cameras clearly continue
   one way (the wand's 3-D continuity); what stays apart is a separate ``segment``.

Which frames pair across cameras: those of one frame set (``group``), within
``pair_tolerance_s`` of each other. Their exposures differ by up to that plus the rolling
shutter's readout (about 30 ms over a C920 frame), in which a wand at 1 m/s moves several cm:
the observations keep each blob's own exposure time (``times``) and image velocity, so the
bundle adjustment can model the wand's motion between the exposures (or keep only slow sets).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ..camera import exposure_time, triangulate_points
from ..optical.blobs import FRINGE_PX, detect_blobs
from ..optical.correspondence import epipolar_distance_px

#: The LED labels, in the order of ``WandObservations.uv``'s second axis.
LABELS = ("A", "B")
#: Largest epipolar distance of a correct pairing, px. A starting camera from the wall board may
#: be off by about 1 degree and 10 mm (the wand calibration's own test case); 1 degree moves its
#: epipolar lines by about f * 0.017 = 24 px for a C920 (f about 1360 px at 1080 p), so two
#: such cameras disagree by up to about 50 px; plus what the image velocity does not undo.
#: A wrong pairing is off by the wand's image length (about 270 px for 500 mm at 2.5 m) times
#: the sine of its angle to the epipolar line, so the gate gives no vote within about 13 degrees.
EPIPOLAR_GATE_PX = 60.0
#: Clearance a blob needs from the image's border and from masked pixels beyond its own radius
#: (from its area), px: the weighted centroid uses a fringe of ``FRINGE_PX`` and a ring outside
#: it, and the spot's blur (PSF sigma 0.67 px, :class:`vreelab.sim.params.MarkerOptics`) reaches
#: 3 sigma = 2 px; a spot cut by the border or a mask has a biased centroid (up to 3 px).
CLEARANCE_PX = FRINGE_PX + 2.0
#: A track links two frames when the better pairing's displacement is below this fraction of
#: the other's: the two LEDs are about 200 px apart and move about 20-50 px per frame (1-2 m/s
#: at 2.5 m, 30 fps), so a correct link scores well under half of the crossed one.
TRACK_RATIO = 0.5
#: Families of tracks are joined where a set of one follows a set of another within this time,
#: s, and one pairing of their triangulated LEDs is clearly closer (:data:`TRACK_RATIO`): in
#: 0.1 s an LED at 2 m/s moves 200 mm, under half the 500 mm between the LEDs.
JOIN_GAP_S = 0.1
#: Frames of one camera's timestamps fitted by one line (:func:`steady_timestamps`): 61 frames,
#: 2 s at 30 fps, over which a crystal clock's 1e-4 rate error is 0.2 ms, linear and so fitted,
#: and the delivery jitter is averaged down by about 8.
STEADY_WINDOW_FRAMES = 61
#: The clock is steady when the lines' residuals have a lag-1 autocorrelation at most this: white
#: delivery jitter gives 0 with a standard deviation of 1/sqrt(F) (0.15 at 45 frames); the
#: simulated USB crowding (thesis Ch. 7, :class:`vreelab.sim.params.Timing`) gives 0.5-0.9 from
#: 2 s on. A simulated sweep (100 schedules per case, 1.6-60 s, 2-4 webcams per host) took every
#: uncrowded clock as steady from 2 s on (98 of 100 at 1.6 s) and no crowded one (1 of 100 at 1.6 s).
STEADY_AUTOCORRELATION = 0.3
#: Fewer frames than this (1.5 s at 30 fps) are not smoothed: too few to tell a steady clock.
MIN_STEADY_FRAMES = 45
#: Frames of one camera at most this many frame numbers apart may be linked (one dropped or
#: one one-blob frame in between).
MAX_GAP_FRAMES = 2


@dataclass(frozen=True, eq=False)
class WandObservations:
    """The labelled LED centroids of a wand session, one row per (camera, frame set).

    :func:`wand_observations` makes them from frames; :func:`vreelab.calibration.calibrate_wand`
    reads them (each frame set is one wand pose). Only ``camera_names``, ``camera``, ``group``
    and ``uv`` are needed (synthetic sessions give no more); the timing fields default to NaN
    (unknown: the pixels are taken as one instant), ``frame`` to -1 and ``segment`` to 0.

    Attributes
    ----------
    camera_names : tuple of str (C,)
        The cameras (:attr:`vreelab.camera.Camera.name`) that ``camera`` points into.
    camera : ndarray of int (N,)
        Index into ``camera_names``.
    group : ndarray of int (N,)
        Frame set (one wand pose, from 0): rows with the same group are frames of different
        cameras close in time (each camera at most once), labelled together. Increasing with
        time.
    uv : ndarray (N, 2, 2)
        Centroids (x, y) of LED A and LED B, distorted pixels of the full frame. A and B are
        the same physical LED in every row of a group.
    times : ndarray (N, 2)
        Mid-exposure time of LED A's and LED B's blob (their rolling-shutter lines), s, on the
        timestamp clock less the camera's ``timestamp_offset_s`` (:func:`vreelab.camera.exposure_time`).
    velocity_px_s : ndarray (N, 2, 2)
        Image velocity of each LED from its neighbours in the camera's track, px/s (NaN when
        the track has a single frame).
    group_time_s : ndarray (N,)
        The frame set's time (the median of its rows' mean blob times), s.
    frame : ndarray of int (N,)
        The frame's number (:attr:`vreelab.sources.Frame.index`) in its camera.
    timestamp_s : ndarray (N,)
        The frame's host timestamp, s.
    segment : ndarray of int (N,)
        Rows of one segment share one labelling over time (A is the same LED); between
        segments A and B may be swapped. Segment 0 is the largest.
    stats : dict
        Counts (from :func:`wand_observations`): ``frames``, ``two_blob_frames``,
        ``cut_blob_frames`` (two blobs, one too near the border or a mask), ``groups`` (sets
        with two or more cameras), ``kept_groups``, ``kept`` (rows), ``votes``,
        ``conflicting_votes``, per camera ``frames_per_camera`` / ``kept_per_camera``, and
        ``steady_clock`` (per camera: whether its timestamps were smoothed, :func:`steady_timestamps`).

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite pixel, an index out of range or a repeated (camera, group).
    """

    camera_names: tuple
    camera: np.ndarray
    group: np.ndarray
    uv: np.ndarray
    times: np.ndarray | None = None
    velocity_px_s: np.ndarray | None = None
    group_time_s: np.ndarray | None = None
    frame: np.ndarray | None = None
    timestamp_s: np.ndarray | None = None
    segment: np.ndarray | None = None
    stats: dict = field(default_factory=dict)

    def __post_init__(self):
        names = tuple(str(n) for n in self.camera_names)
        if len(set(names)) != len(names):
            raise ValueError(f"camera_names: repeated names in {names}")
        cam, group = np.asarray(self.camera), np.asarray(self.group)
        uv = np.asarray(self.uv, dtype=float)
        if cam.ndim != 1 or not (cam.size == 0 or np.issubdtype(cam.dtype, np.integer)):
            raise ValueError(f"camera: expected integers of shape (N,), got {cam.dtype} {cam.shape}")
        if group.shape != cam.shape or not (group.size == 0 or np.issubdtype(group.dtype, np.integer)):
            raise ValueError(f"group: expected integers of shape {cam.shape}, "
                             f"got {group.dtype} {group.shape}")
        n = len(cam)
        if uv.shape != (n, 2, 2):
            raise ValueError(f"uv: expected shape ({n}, 2, 2), got {uv.shape}")
        if not np.all(np.isfinite(uv)):
            raise ValueError(f"uv: {int(np.sum(~np.isfinite(uv).all(axis=(1, 2))))} rows hold NaN or inf")
        if n and (cam.min() < 0 or cam.max() >= len(names)):
            raise ValueError(f"camera: values must lie in 0 .. {len(names) - 1}")
        if n and group.min() < 0:
            raise ValueError("group: values must be >= 0")
        if n and len(np.unique(group.astype(np.int64) * len(names) + cam)) != n:
            raise ValueError("camera, group: a (camera, group) pair appears more than once")
        values = {"camera": cam.astype(np.intp), "group": group.astype(np.intp), "uv": uv}
        for name, shape, fill, kind in (("times", (n, 2), np.nan, float),
                                        ("velocity_px_s", (n, 2, 2), np.nan, float),
                                        ("group_time_s", (n,), np.nan, float),
                                        ("frame", (n,), -1, np.intp),
                                        ("timestamp_s", (n,), np.nan, float),
                                        ("segment", (n,), 0, np.intp)):
            value = getattr(self, name)
            value = np.full(shape, fill, kind) if value is None else np.asarray(value, kind).reshape(shape)
            values[name] = value
        for name, value in values.items():
            value = value.copy()
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "camera_names", names)

    def __len__(self) -> int:
        return len(self.camera)

    @property
    def n_groups(self) -> int:
        """Number of frame sets (wand poses), ``group.max() + 1`` (0 without rows)."""
        return int(self.group.max()) + 1 if len(self) else 0

    def swapped(self) -> WandObservations:
        """The same observations with LEDs A and B exchanged in every row."""
        return replace(self, uv=self.uv[:, ::-1], times=self.times[:, ::-1],
                       velocity_px_s=self.velocity_px_s[:, ::-1])

    def motion_px(self) -> np.ndarray:
        """How far each LED moves in the image between its exposure and its set's time,
        ``|velocity| * |group_time - time|``, (N, 2) px; 0 where the timing is unknown."""
        dt = np.abs(self.group_time_s[:, None] - self.times)
        return np.nan_to_num(np.linalg.norm(self.velocity_px_s, axis=2) * dt, nan=0.0)

    def uv_at_group_time(self) -> np.ndarray:
        """``uv`` moved to each frame set's time by the image velocity, (N, 2, 2) px (unmoved
        where the velocity or the times are unknown): for a bundle adjustment that treats a set
        as one instant. The image velocity is a finite difference over about two frame
        periods, so this is first order in the wand's motion."""
        shift = self.velocity_px_s * (self.group_time_s[:, None] - self.times)[:, :, None]
        return self.uv + np.nan_to_num(shift, nan=0.0)

    def groups(self):
        """The rows of each frame set: an iterator of index arrays (N_g,), in time order."""
        if len(self) == 0:
            return
        order = np.argsort(self.group, kind="stable")
        bounds = np.flatnonzero(np.diff(self.group[order])) + 1
        yield from np.split(order, bounds)


@dataclass
class _Record:
    camera: int
    frame: int
    timestamp: float
    uv: np.ndarray  # (2, 2)
    times: np.ndarray  # (2,)
    track: int = -1
    velocity: np.ndarray | None = None

    @property
    def time(self) -> float:
        return float(self.times.mean())


def wand_observations(cameras, frames, masks: dict | None = None, *,
                      epipolar_gate_px: float = EPIPOLAR_GATE_PX,
                      pair_tolerance_s: float | None = None,
                      max_gap_frames: int = MAX_GAP_FRAMES,
                      smooth_timestamps: bool = True,
                      blob_options: dict | None = None) -> WandObservations:
    """The wand's labelled LED centroids from the frames of a wand session.

    Parameters
    ----------
    cameras : sequence of Camera
        The IR cameras with their starting poses (e.g. from the wall board) and, for the
        exposure times, their sensor timing; at least two. Frames of other cameras are skipped.
    frames : iterable of Frame
        The session's IR frames (a recording's or :meth:`vreelab.sources.SimulatedWall.frames`).
    masks : dict of camera name -> ndarray (H, W) bool, optional
        Filter masks (:mod:`vreelab.optical.masks`), True where a pixel may be used.
    epipolar_gate_px : float
        :data:`EPIPOLAR_GATE_PX`.
    pair_tolerance_s : float, optional
        Frame-set width, s; default half the cameras' median frame period.
    max_gap_frames : int
        :data:`MAX_GAP_FRAMES`.
    smooth_timestamps : bool
        Take each frame's time from its camera's smoothed frame clock where the clock is
        steady (:func:`steady_timestamps`); ``False`` uses every host timestamp as it is.
    blob_options : dict, optional
        Passed on to :func:`vreelab.optical.detect_blobs`.

    Returns
    -------
    WandObservations

    Raises
    ------
    ValueError
        Naming ``cameras`` (fewer than two, without a pose, names repeated), ``frames`` (none
        of the cameras), ``epipolar_gate_px``, ``pair_tolerance_s`` or ``max_gap_frames``.
    """
    cameras = list(cameras)
    if len(cameras) < 2:
        raise ValueError(f"cameras: the wand needs at least two cameras, got {len(cameras)}")
    names = tuple(c.name for c in cameras)
    if len(set(names)) != len(names):
        raise ValueError(f"cameras: camera names repeat: {names}")
    for camera in cameras:
        if not camera.has_pose:
            raise ValueError(f"cameras: camera {camera.name!r} has no pose (R, t); give starting poses")
    if not (np.isfinite(epipolar_gate_px) and epipolar_gate_px > 0):
        raise ValueError(f"epipolar_gate_px: expected a positive number, got {epipolar_gate_px!r}")
    if pair_tolerance_s is not None and not (np.isfinite(pair_tolerance_s) and pair_tolerance_s > 0):
        raise ValueError(f"pair_tolerance_s: expected a positive duration, got {pair_tolerance_s!r}")
    if int(max_gap_frames) != max_gap_frames or max_gap_frames < 1:
        raise ValueError(f"max_gap_frames: expected a positive whole number, got {max_gap_frames!r}")
    masks = masks or {}
    blob_options = dict(blob_options or {})
    index = {name: k for k, name in enumerate(names)}

    records: list[_Record] = []
    clearance, cut = {}, 0
    counts = np.zeros(len(names), int)
    stamps = [[] for _ in names]
    numbers = [[] for _ in names]
    for frame in frames:
        k = index.get(frame.camera)
        if k is None:
            continue
        counts[k] += 1
        stamps[k].append(float(frame.timestamp_s))
        numbers[k].append(int(frame.index))
        mask = masks.get(frame.camera)
        (x0, y0), (h, w) = frame.origin, frame.image.shape[:2]
        if mask is not None and (x0, y0, w, h) != (0, 0, mask.shape[1], mask.shape[0]):
            mask = np.asarray(mask, bool)[y0:y0 + h, x0:x0 + w]  # a window of the frame
        blobs = detect_blobs(frame.image, mask=mask, **blob_options)
        if len(blobs.xy) != 2:
            continue
        uv = blobs.xy + np.asarray(frame.origin, float)
        if frame.camera not in clearance:
            clearance[frame.camera] = _clearance_map(cameras[k], masks.get(frame.camera))
        radius = np.sqrt(blobs.area / np.pi)
        room = _lookup(clearance[frame.camera], uv)
        if np.any(room < radius + CLEARANCE_PX):
            cut += 1
            continue
        records.append(_Record(k, int(frame.index), float(frame.timestamp_s), uv, np.zeros(2)))
    if counts.sum() == 0:
        raise ValueError(f"frames: no frame of the cameras {', '.join(names)}")
    # Each blob's exposure time, from the camera's smoothed frame clock where it is steady.
    steady, clock = {}, []
    for k, name in enumerate(names):
        smoothed, steady[name] = (steady_timestamps(numbers[k], stamps[k]) if smooth_timestamps
                                  else (np.asarray(stamps[k], float), False))
        clock.append(dict(zip(numbers[k], smoothed, strict=True)))
    for rec in records:
        rec.times = exposure_time(cameras[rec.camera], clock[rec.camera][rec.frame], rec.uv)
    if pair_tolerance_s is None:
        periods = [np.median(np.diff(np.sort(s))) for s in stamps if len(s) > 1]
        if not periods:
            raise ValueError("frames: too few frames to tell the frame period; give pair_tolerance_s")
        pair_tolerance_s = 0.5 * float(np.median(periods))

    n_tracks = _link_tracks(records, len(names), int(max_gap_frames))
    sets = _frame_sets(records, float(pair_tolerance_s))
    votes = {}
    for members in sets:
        _vote(cameras, records, members, epipolar_gate_px, votes)
    flips, component, conflicts = _resolve(votes, n_tracks)
    rows, kept_groups = [], 0
    for members in sets:
        kept = _check(cameras, records, members, flips, component, epipolar_gate_px)
        if len(kept) >= 2:
            rows.append((kept_groups, kept))
            kept_groups += 1
    _join_segments(cameras, records, [kept for _, kept in rows], flips, component)
    # Segments numbered by size (0 the largest).
    sizes = {}
    for _, kept in rows:
        for r in kept:
            sizes[component[records[r].track]] = sizes.get(component[records[r].track], 0) + 1
    rank = {c: i for i, c in enumerate(sorted(sizes, key=lambda c: (-sizes[c], c)))}
    out = {key: [] for key in ("camera", "frame", "timestamp", "times", "uv", "velocity", "group",
                               "group_time", "segment")}
    for group, kept in rows:
        group_time = float(np.median([records[r].time for r in kept]))
        for r in kept:
            rec = records[r]
            order = [1, 0] if flips[rec.track] else [0, 1]
            out["camera"].append(rec.camera)
            out["frame"].append(rec.frame)
            out["timestamp"].append(rec.timestamp)
            out["times"].append(rec.times[order])
            out["uv"].append(rec.uv[order])
            out["velocity"].append(rec.velocity[order])
            out["group"].append(group)
            out["group_time"].append(group_time)
            out["segment"].append(rank[component[rec.track]])
    kept_per_camera = np.bincount(np.asarray(out["camera"], int), minlength=len(names))
    stats = {"frames": int(counts.sum()), "two_blob_frames": len(records) + cut, "cut_blob_frames": cut,
             "groups": sum(1 for m in sets if len(m) >= 2), "kept_groups": kept_groups,
             "kept": len(out["camera"]), "votes": int(sum(sum(v) for v in votes.values())),
             "conflicting_votes": int(conflicts),
             "steady_clock": steady,
             "frames_per_camera": dict(zip(names, counts.tolist(), strict=True)),
             "kept_per_camera": dict(zip(names, kept_per_camera.tolist(), strict=True))}
    n = len(out["camera"])
    return WandObservations(
        names, np.asarray(out["camera"], int), np.asarray(out["group"], int),
        np.asarray(out["uv"], float).reshape(n, 2, 2), times=np.asarray(out["times"], float).reshape(n, 2),
        velocity_px_s=np.asarray(out["velocity"], float).reshape(n, 2, 2),
        group_time_s=np.asarray(out["group_time"], float), frame=np.asarray(out["frame"], int),
        timestamp_s=np.asarray(out["timestamp"], float), segment=np.asarray(out["segment"], int),
        stats=stats)


def steady_timestamps(index, stamps, window: int = STEADY_WINDOW_FRAMES):
    """A camera's host timestamps smoothed by a local line through its frame numbers, if its
    frame clock is steady.

    A webcam's frames are exposed on its own crystal-driven clock, steady to about 1e-4 over
    seconds (:func:`vreelab.sim.timing.frame_schedule` draws 100 ppm), while the host
    timestamps them when the USB driver delivers them, a few ms late at random. A line fitted
    to the timestamps against the frame numbers over ``window`` frames recovers the exposure
    clock with the delivery jitter averaged down by about ``sqrt(window)``. The clock is taken
    as steady when the residuals of those lines are white: their lag-1 autocorrelation is at
    most :data:`STEADY_AUTOCORRELATION`. A frame rate that wanders (the USB crowding of thesis
    Ch. 7) or frame numbers that skip dropped frames without counting them leave residuals
    that follow each other, and the timestamps are then kept as they are.

    Parameters
    ----------
    index : array (F,) of int
        The frames' numbers (:attr:`vreelab.sources.Frame.index`).
    stamps : array (F,)
        Their host timestamps, s.
    window : int
        Frames per line (:data:`STEADY_WINDOW_FRAMES`); with fewer frames, one line through all.

    Returns
    -------
    smoothed : ndarray (F,)
        The timestamps from the local lines, in the order given; the timestamps themselves when
        not steady or with fewer than :data:`MIN_STEADY_FRAMES` frames.
    steady : bool
    """
    index, stamps = np.asarray(index, float), np.asarray(stamps, float)
    if len(index) < MIN_STEADY_FRAMES:
        return stamps.copy(), False
    half = min(int(window), len(index)) // 2
    order = np.argsort(index, kind="stable")
    x, y = index[order], stamps[order]
    lo = np.searchsorted(x, x - half, side="left")
    hi = np.searchsorted(x, x + half, side="right")
    line = np.empty_like(y)
    for i in range(len(x)):
        _, intercept = np.polyfit(x[lo[i]:hi[i]] - x[i], y[lo[i]:hi[i]] - y[i], 1)
        line[i] = y[i] + intercept
    residual = y - line
    residual = residual - residual.mean()
    power = float(np.sum(residual**2))
    autocorrelation = float(np.sum(residual[1:] * residual[:-1]) / power) if power > 0 else 0.0
    if not autocorrelation <= STEADY_AUTOCORRELATION:
        return stamps.copy(), False
    smoothed = np.empty_like(stamps)
    smoothed[order] = line
    return smoothed, True


def _clearance_map(camera, mask):
    """Distance of every pixel of the camera's full frame to the nearest unusable pixel (masked
    or outside the image), px, (H, W) float32."""
    width, height = camera.image_size
    usable = np.ones((height, width), bool) if mask is None else np.asarray(mask, bool)
    if usable.shape != (height, width):
        raise ValueError(f"masks: the mask of {camera.name!r} has shape {usable.shape}, "
                         f"the camera's image is {(height, width)}")
    padded = np.zeros((height + 2, width + 2), np.uint8)
    padded[1:-1, 1:-1] = usable
    return cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]


def _lookup(distance, uv):
    """``distance`` at the pixels nearest to ``uv`` (N, 2); 0 outside the image."""
    height, width = distance.shape
    col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    out = np.zeros(len(uv))
    out[inside] = distance[row[inside], col[inside]]
    return out


def _link_tracks(records, n_cameras, max_gap):
    """Give every record a track number (its two blobs reordered so that the order is the same
    LED along the track) and an image velocity; returns the number of tracks."""
    n_tracks = 0
    for k in range(n_cameras):
        mine = sorted((r for r in records if r.camera == k), key=lambda r: r.frame)
        tracks: list[list[_Record]] = []
        for rec in mine:
            track = tracks[-1] if tracks else []
            previous = track[-1] if track else None
            linked = False
            if previous is not None and rec.frame - previous.frame <= max_gap:
                predicted = previous.uv
                if len(track) >= 2:
                    before = track[-2]
                    dt = previous.time - before.time
                    if dt > 0:
                        ahead = (rec.time - previous.time) / dt
                        predicted = previous.uv + (previous.uv - before.uv) * ahead
                same = np.linalg.norm(rec.uv - predicted, axis=1).sum()
                crossed = np.linalg.norm(rec.uv[::-1] - predicted, axis=1).sum()
                if min(same, crossed) < TRACK_RATIO * max(same, crossed):
                    if crossed < same:
                        rec.uv, rec.times = rec.uv[::-1].copy(), rec.times[::-1].copy()
                    rec.track = previous.track
                    track.append(rec)
                    linked = True
            if not linked:
                rec.track = n_tracks
                n_tracks += 1
                tracks.append([rec])
        for track in tracks:
            _velocities(track)
    return n_tracks


def _velocities(track):
    """Image velocity of each record's two blobs from its track neighbours, px/s (NaN alone)."""
    for i, rec in enumerate(track):
        a = track[max(i - 1, 0)]
        b = track[min(i + 1, len(track) - 1)]
        dt = b.times - a.times
        if a is b or np.any(dt <= 0):
            rec.velocity = np.full((2, 2), np.nan)
        else:
            rec.velocity = (b.uv - a.uv) / dt[:, None]


def _frame_sets(records, tolerance):
    """Greedy frame sets of the records (lists of record indices, in time order)."""
    order = sorted(range(len(records)), key=lambda r: (records[r].time, records[r].camera))
    sets, current, first = [], [], None
    for r in order:
        rec = records[r]
        if current and (any(records[c].camera == rec.camera for c in current)
                        or rec.time - first > tolerance):
            sets.append(current)
            current, first = [], None
        if first is None:
            first = rec.time
        current.append(r)
    if current:
        sets.append(current)
    return sets


def _compensated(records, members):
    """The members' blobs moved to the set's time by their image velocity, list of (2, 2)."""
    t = float(np.median([records[r].time for r in members]))
    out = []
    for r in members:
        rec = records[r]
        velocity = np.nan_to_num(rec.velocity, nan=0.0)
        out.append(rec.uv + velocity * (t - rec.times)[:, None])
    return out


def _pair_costs(camera_a, camera_b, uv_a, uv_b):
    """Worst LED epipolar distance of the straight and the crossed pairing, px."""
    d = epipolar_distance_px(camera_a, camera_b, uv_a, uv_b)
    return max(d[0, 0], d[1, 1]), max(d[0, 1], d[1, 0])


def _vote(cameras, records, members, gate, votes):
    if len(members) < 2:
        return
    uv = _compensated(records, members)
    for i, j in itertools.combinations(range(len(members)), 2):
        a, b = records[members[i]], records[members[j]]
        if a.track == b.track:
            continue
        same, crossed = _pair_costs(cameras[a.camera], cameras[b.camera], uv[i], uv[j])
        if min(same, crossed) <= gate < max(same, crossed):
            key = (min(a.track, b.track), max(a.track, b.track))
            tally = votes.setdefault(key, [0, 0])
            tally[int(crossed < same)] += 1


def _resolve(votes, n_tracks):
    """Flip per track and the family (component) of each, from the pairwise votes: the edges
    with the clearest majorities first (Kruskal on a union-find with parity)."""
    parent = list(range(n_tracks))
    parity = [0] * n_tracks  # flip relative to the parent

    def find(x):
        if parent[x] == x:
            return x, 0
        root, p = find(parent[x])
        parent[x], parity[x] = root, parity[x] ^ p
        return root, parity[x]

    conflicts = 0
    edges = sorted(votes.items(), key=lambda kv: -abs(kv[1][0] - kv[1][1]))
    for (a, b), (straight, crossed) in edges:
        if straight == crossed:
            continue
        relation = int(crossed > straight)
        conflicts += min(straight, crossed)
        (ra, pa), (rb, pb) = find(a), find(b)
        if ra == rb:
            conflicts += (pa ^ pb) != relation
            continue
        parent[rb] = ra
        parity[rb] = pa ^ pb ^ relation
    flips, component = [], []
    for x in range(n_tracks):
        root, p = find(x)
        flips.append(bool(p))
        component.append(root)
    return flips, component, conflicts


def _join_segments(cameras, records, sets, flips, component):
    """Join families of tracks by the 3-D continuity of the LEDs between consecutive frame sets
    (each set's LEDs triangulated with the starting cameras); updates ``flips`` and
    ``component`` in place."""
    points, times, families = [], [], []
    for members in sets:
        uv = _compensated(records, members)
        uv = [u[[1, 0]] if flips[records[r].track] else u for r, u in zip(members, uv, strict=True)]
        result = triangulate_points([cameras[records[r].camera] for r in members], np.stack(uv),
                                    refine=False)
        points.append(result.points)
        times.append(float(np.median([records[r].time for r in members])))
        families.append(component[records[members[0]].track])
    votes = {}
    for g in range(1, len(sets)):
        a, b = families[g - 1], families[g]
        if a == b or times[g] - times[g - 1] > JOIN_GAP_S:
            continue
        step = points[g] - points[g - 1]
        same = np.linalg.norm(step, axis=1).sum()
        crossed = np.linalg.norm(points[g][::-1] - points[g - 1], axis=1).sum()
        if np.isfinite(same + crossed) and min(same, crossed) < TRACK_RATIO * max(same, crossed):
            tally = votes.setdefault((min(a, b), max(a, b)), [0, 0])
            tally[int(crossed < same)] += 1
    if not votes:
        return
    roots = sorted(set(component))
    position = {root: i for i, root in enumerate(roots)}
    indexed = {(position[a], position[b]): v for (a, b), v in votes.items()}
    family_flips, family_component, _ = _resolve(indexed, len(roots))
    for track in range(len(flips)):
        i = position[component[track]]
        flips[track] ^= family_flips[i]
        component[track] = roots[family_component[i]]


def _check(cameras, records, members, flips, component, gate):
    """The set's members that agree with each other under the final labels (list of indices)."""
    if len(members) < 2:
        return []
    families = {}
    for r in members:
        families.setdefault(component[records[r].track], []).append(r)
    members = max(families.values(), key=len)
    uv = {r: u[[1, 0]] if flips[records[r].track] else u
          for r, u in zip(members, _compensated(records, members), strict=True)}
    members = list(members)
    while len(members) >= 2:
        bad = {r: 0 for r in members}
        for a, b in itertools.combinations(members, 2):
            same, _ = _pair_costs(cameras[records[a].camera], cameras[records[b].camera], uv[a], uv[b])
            if same > gate:
                bad[a] += 1
                bad[b] += 1
        worst = max(members, key=lambda r: bad[r])
        if bad[worst] == 0:
            return sorted(members, key=lambda r: records[r].camera)
        members.remove(worst)
    return []
