"""The optical experiments of thesis Ch. 6 on the simulated wall and the real IR frames.

* interference masks from the empty scene (thesis 5.2.1 "Calibration Stage");
* the resting marker: accuracy (6.2.1) and precision (6.2.2, Fig. 6.3), at one position, over
  many positions and at scaled sensor noise;
* tracking a simulated scene with the paired (thesis) or the asynchronous tracker, the settling
  time dropped and the outputs compared with the truth (6.1, 6.3.1); the rotating platform with
  unsynchronised cameras (6.1, Fig. 6.5) is that run for both trackers;
* one frame set of the real IR webcams (``data/ir/luo-3cam``) located (5.2.1).

Each function runs the same stages as the live trackers (:mod:`vreelab.optical`) and returns
plain arrays, dicts or tables; the figures are drawn by :mod:`vreelab.plots`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd

from ..camera import frame_time, load_cameras, triangulation_covariance
from ..conventions import FLAGS, MEASURED
from ..datasets import data_path
from ..live import StageTimer
from ..metrics import error_statistics, jitter_statistics
from ..optical import (
    AllocationParameters,
    AsyncTracker,
    CorrespondenceParameters,
    KalmanParameters,
    PairedTracker,
    SingleMarkerAllocator,
    TrackerParameters,
    detect_all,
    interference_mask,
    locate_frame_set,
    pair_frames,
)
from ..sim.params import SimParameters
from ..sim.timing import frame_schedule
from ..sources import Frame
from ..sources.images import read_gray
from ..sources.simulator import SimulatedWall

#: The trackers of :func:`track_scene`, and how tables name them.
TRACKERS = {"paired": "thesis pairing", "async": "asynchronous (SCAAT)"}
#: Thesis 6.2.2: the resting marker's "±0.4 / 0.26 / 0.75 mm" (read as half-ranges, x / y / z)
#: and its 3-D "±0.8 mm".
THESIS_RESTING_HALF_RANGE_MM = (0.4, 0.26, 0.75)
THESIS_RESTING_3D_MM = 0.8
#: Blob threshold on the real IR frames, DN: their burned-in text overlay peaks at about
#: 198 DN in grey, the marker saturates.
REAL_IR_THRESHOLD_DN = 220
#: The real set's cameras reproject to a pixel or two, so its gates are wider than the
#: simulator's defaults (px).
REAL_IR_CORRESPONDENCE = CorrespondenceParameters(epipolar_tolerance_px=6.0, max_reprojection_error_px=4.0)


def interference_masks(seed: int, params=None, seconds: float = 1.0) -> dict:
    """The thesis' interference masks of every IR camera, from the empty scene of ``seed``.

    Returns
    -------
    dict of camera name -> ndarray of shape (H, W), bool (True where a pixel may be used)
    """
    empty = SimulatedWall("empty", seconds=seconds, seed=seed, params=params)
    return {c.name: interference_mask(empty.frames([c.name])) for c in empty.ir_cameras}


# ---------------------------------------------------------------- resting marker (thesis 6.2.1, 6.2.2)
def resting_marker(seconds: float, seed: int = 0, params=None, centroid: str = "weighted",
                   position_mm=None) -> dict:
    """The resting-marker experiment (thesis 6.2.1 accuracy, 6.2.2 precision).

    Every frame set (frames paired by timestamp, the thesis' way) is located by each rig on its
    own (:func:`vreelab.optical.locate_frame_set` on the rig's cameras), as the thesis' two rigs
    did; each frame's blobs are detected once and serve both rigs and the centroid record.
    ``position_mm`` (3,) moves the marker (default: ``SimParameters.resting_marker_mm``).

    Returns
    -------
    dict
        ``truth`` (3,) mm; per rig (``"left"``, ``"right"``): ``points`` (N, 3) mm (NaN
        where the rig found no marker) and ``t`` (N,) s; ``blob_xy``: per camera the
        marker's centroid in every frame with exactly one blob (F, 2) px; ``cameras``.
    """
    if position_mm is not None:
        params = replace(params or SimParameters(), resting_marker_mm=tuple(float(v) for v in position_mm))
    wall = SimulatedWall("resting-marker", seconds=seconds, seed=seed, params=params)
    masks = interference_masks(seed, params)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    tracker = TrackerParameters(blob_options={"centroid": centroid})
    rigs = {rig: [c for c in cameras if c.rig == rig] for rig in ("left", "right")}
    out = {rig: {"points": [], "t": []} for rig in rigs}
    blob_xy = {c.name: [] for c in cameras}
    by_name = {c.name: c for c in cameras}
    # Paired by the raw timestamps, not by frame_time as PairedTracker.run: this experiment's
    # figures (Fig. 6.3, the resting tables) were measured so, and by frame_time other frames
    # meet in a set, which changes them.
    for frame_set in pair_frames(wall.frames(), list(by_name), tracker.pairing_tolerance_s):
        blobs = detect_all(frame_set, masks, tracker)
        for name, found in blobs.items():
            if len(found) == 1:
                blob_xy[name].append(found.xy[0])
        for rig, rig_cameras in rigs.items():
            present = [c.name for c in rig_cameras if c.name in frame_set]
            if len(present) < 2:
                continue
            located = locate_frame_set(rig_cameras, frame_set, masks, tracker, blobs=blobs)
            times = [frame_time(by_name[n], frame_set[n].timestamp_s) for n in present]
            out[rig]["t"].append(float(np.mean(times)))
            out[rig]["points"].append(located.points[0] if len(located) else np.full(3, np.nan))
    result = {"truth": wall.marker_positions([0.0])[0, 0], "cameras": cameras,
              "blob_xy": {k: np.array(v).reshape(-1, 2) for k, v in blob_xy.items()}}
    for rig in rigs:
        result[rig] = {"points": np.array(out[rig]["points"]).reshape(-1, 3),
                       "t": np.array(out[rig]["t"])}
    return result


def resting_precision_table(runs: dict) -> pd.DataFrame:
    """Jitter and error of :func:`resting_marker` runs per centroid and rig, with the thesis' row.

    Parameters
    ----------
    runs : dict of centroid name -> result of :func:`resting_marker`

    Returns
    -------
    pandas.DataFrame
        Per centroid and rig: the per-axis standard deviation and half-range, the 3-D RMS
        jitter, the distinct values per axis (:func:`vreelab.metrics.jitter_statistics`) and
        the 3-D RMS error against the truth, mm; last the thesis' half-ranges and 3-D figure.
    """
    rows = []
    for centroid, run in runs.items():
        for rig in ("left", "right"):
            points = run[rig]["points"]
            stats = jitter_statistics(points)
            error = error_statistics(points, np.broadcast_to(run["truth"], points.shape))
            rows.append({"centroid": centroid, "rig": rig,
                         **{f"std {a} (mm)": v for a, v in zip("xyz", stats["std_mm"], strict=True)},
                         **{f"half-range {a} (mm)": v
                            for a, v in zip("xyz", stats["half_range_mm"], strict=True)},
                         "3-D rms jitter (mm)": stats["rms_3d_mm"],
                         "distinct values (x, y, z)": tuple(stats["distinct_values"]),
                         "3-D error vs truth (mm)": error["rms_mm"]})
    rows.append({"centroid": "thesis", "rig": "-",
                 **{f"half-range {a} (mm)": v for a, v in zip("xyz", THESIS_RESTING_HALF_RANGE_MM,
                                                               strict=True)},
                 "3-D rms jitter (mm)": THESIS_RESTING_3D_MM})
    return pd.DataFrame(rows)


def resting_error_propagation(run: dict) -> pd.DataFrame:
    """Measured jitter of each rig against first-order error propagation of the centroid noise.

    The centroid noise is the mean standard deviation of the rig's cameras' marker centroids
    (``blob_xy`` of :func:`resting_marker`), px; the prediction is
    :func:`vreelab.camera.triangulation_covariance` at the true position.

    Returns
    -------
    pandas.DataFrame
        Per rig: ``centroid noise (px)``, predicted and measured standard deviation per axis, mm.
    """
    rows = []
    for rig in ("left", "right"):
        rig_cameras = [c for c in run["cameras"] if c.rig == rig]
        sigma_px = float(np.mean([run["blob_xy"][c.name].std(axis=0) for c in rig_cameras]))
        predicted = np.sqrt(np.diag(triangulation_covariance(rig_cameras, run["truth"], sigma_px)))
        measured = jitter_statistics(run[rig]["points"])["std_mm"]
        rows.append({"rig": rig, "centroid noise (px)": sigma_px,
                     **{f"predicted std {a}": p for a, p in zip("xyz", predicted, strict=True)},
                     **{f"measured std {a}": m for a, m in zip("xyz", measured, strict=True)}})
    return pd.DataFrame(rows)


def rig_distance_mm(run: dict) -> float:
    """Mean distance between the two rigs' positions of the resting marker, mm (thesis 6.2.1's
    accuracy: 3.2 mm); frame sets are taken in order, NaN positions left out."""
    n = min(len(run["left"]["points"]), len(run["right"]["points"]))
    return float(np.nanmean(np.linalg.norm(run["left"]["points"][:n] - run["right"]["points"][:n], axis=1)))


def resting_positions(n_positions: int, seconds: float, seed: int = 0, params=None,
                      centroids=("weighted", "integer")) -> dict:
    """The resting-marker experiment at ``n_positions`` random positions, each centroid on the same frames.

    Whether rounded centroids jitter depends on where the marker's image falls on the
    pixel grid: frozen (no jitter, up to half a pixel off) or flipping between two
    pixels. One position is a lottery; the mean over positions is the comparison. The
    positions are uniform in x -500..500, y -700..500, z 100..500 mm (the wall's central
    region, about 2.1-2.5 m from the rigs); position ``k`` uses seed ``seed + k``, the
    same for every centroid, so the frames are identical.

    Returns
    -------
    dict
        ``positions`` (P, 3) mm; per centroid: ``std_mm`` (P, 2, 3), per position, rig
        (left, right) and axis, the standard deviation of the located points, mm;
        ``error_mm`` (P, 2): the 3-D RMS error against the truth per position and rig, mm;
        ``distinct`` (P, 2, 3): distinct values per axis (rounded to 1e-6 mm).
    """
    rng = np.random.default_rng(seed)
    positions = np.column_stack([rng.uniform(-500, 500, n_positions), rng.uniform(-700, 500, n_positions),
                                 rng.uniform(100, 500, n_positions)])
    out = {"positions": positions}
    for centroid in centroids:
        std, error, distinct = [], [], []
        for k, position in enumerate(positions):
            run = resting_marker(seconds, seed=seed + k, params=params, centroid=centroid,
                                 position_mm=position)
            per_rig = [run[rig]["points"][np.all(np.isfinite(run[rig]["points"]), axis=1)]
                       for rig in ("left", "right")]
            std.append([p.std(axis=0) if len(p) else np.full(3, np.nan) for p in per_rig])
            error.append([np.sqrt(np.mean(np.sum((p - run["truth"]) ** 2, axis=1))) if len(p) else np.nan
                          for p in per_rig])
            distinct.append([[len(np.unique(np.round(p[:, a], 6))) for a in range(3)] for p in per_rig])
        out[centroid] = {"std_mm": np.array(std), "error_mm": np.array(error),
                         "distinct": np.array(distinct)}
    return out


def resting_positions_summary(result: dict, noise: float = 1.0) -> list[dict]:
    """The figures of :func:`resting_positions` per centroid (``weighted`` and ``integer``).

    Returns
    -------
    list of dict
        Per centroid: ``noise``, ``centroid``, ``positions``, ``std_x_mm`` ... ``std_z_mm`` (the
        mean over positions and both rigs), ``frozen_share`` (share of positions and rigs where
        the position froze on every axis), ``max_distinct_values``, ``error_rms_mm`` (3-D RMS
        error against the truth); the ``integer`` row also ``std_ratio_to_weighted`` (mean over
        the axes of its standard deviation over the weighted one's).
    """
    rows = []
    for centroid in ("weighted", "integer"):
        figures = result[centroid]
        std = figures["std_mm"].reshape(-1, 3)
        rows.append({"noise": noise, "centroid": centroid, "positions": len(result["positions"]),
                     **{f"std_{axis}_mm": value for axis, value in zip("xyz", np.nanmean(std, axis=0),
                                                                       strict=True)},
                     "frozen_share": float(np.mean(np.all(std == 0, axis=1))),
                     "max_distinct_values": int(figures["distinct"].max()),
                     "error_rms_mm": float(np.sqrt(np.nanmean(figures["error_mm"] ** 2)))})
    weighted, integer = rows
    integer["std_ratio_to_weighted"] = float(np.mean([integer[f"std_{a}_mm"] / weighted[f"std_{a}_mm"]
                                                      for a in "xyz"]))
    return rows


def noise_variants(params=None, factors=(0.5, 1.0, 2.0)) -> dict:
    """The simulator's parameters at scaled sensor noise (the design's sensitivity check).

    Returns
    -------
    dict of factor -> SimParameters
    """
    params = params or SimParameters()
    return {factor: params.with_noise_scale(factor) if factor != 1.0 else replace(params)
            for factor in factors}


def noise_sensitivity(seconds: float, seed: int = 0, factors=(0.5, 1.0, 2.0)) -> pd.DataFrame:
    """The resting marker's jitter (left rig, weighted centroids) at scaled sensor noise.

    Returns
    -------
    pandas.DataFrame
        Per factor: ``noise scale``, the per-axis standard deviation and the 3-D RMS jitter, mm.
    """
    rows = []
    for factor, variant in noise_variants(factors=factors).items():
        stats = jitter_statistics(resting_marker(seconds, seed=seed, params=variant)["left"]["points"])
        rows.append({"noise scale": factor,
                     **{f"std {a} (mm)": v for a, v in zip("xyz", stats["std_mm"], strict=True)},
                     "3-D rms jitter (mm)": stats["rms_3d_mm"]})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- tracking a scene (thesis 6.1, 6.3.1)
def track_scene(scene: str = "climber", seconds: float = 10.0, seed: int = 0, tracker: str = "async",
                settle_s: float = 0.5, params=None, allocator=None, progress=None) -> dict:
    """Track a simulated scene, drop the settling time and compare the outputs with the truth.

    The scene's IR frames go through the paired tracker (the thesis' way: frame sets paired
    by timestamp, a mid-frame prediction between them) or the asynchronous one (each blob at
    its own exposure time, SCAAT), with the interference masks of the scene's seed.

    Parameters
    ----------
    scene : str
        One of :data:`vreelab.sim.scenes.SCENES` with markers.
    seconds : float
        Duration, s.
    seed : int
    tracker : {"async", "paired"}
    settle_s : float
        Outputs at or before this time are left out of the statistics, s (the filters'
        start and the first track starts).
    params : SimParameters, optional
    allocator : LimbAllocator or SingleMarkerAllocator, optional
        Default: the tracker's (:class:`vreelab.optical.LimbAllocator`). Used by this run only.
    progress : callable, optional
        ``progress(done, total)`` after each frame, counted in frames.

    Returns
    -------
    dict
        ``scene``, ``seconds``, ``seed``, ``tracker``, ``params`` (the simulator's), ``names``
        (the M marker names), ``outputs`` (list of :class:`vreelab.optical.TrackOutput`),
        ``t`` (T,) s, ``positions`` (T, M, 3) mm (NaN where lost), ``flags`` (T, M) ``"M"``,
        ``"P"`` or ``"L"``, ``truth`` (T, M, 3) mm at the output times, ``settled`` (T,) bool
        (``t > settle_s``), ``limbs``: per marker name ``rate_hz`` (measured outputs per
        second over the whole run), ``tracked_fraction`` (settled outputs with a position),
        ``error`` (:func:`vreelab.metrics.error_statistics` of every settled position,
        measured or predicted; None without one) and ``measured_error`` (of the settled
        measured ones only), and ``stages_ms`` (the tracker's per-stage timing,
        :meth:`vreelab.live.StageTimer.summary`).
    """
    if tracker not in TRACKERS:
        raise ValueError(f"tracker: expected one of {', '.join(TRACKERS)}, got {tracker!r}")
    wall = SimulatedWall(scene, seconds=seconds, seed=seed, params=params)
    names = tuple(wall.marker_names)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    kind = AsyncTracker if tracker == "async" else PairedTracker
    runner = kind(cameras, masks=interference_masks(seed, params), allocator=allocator, timer=StageTimer())
    frames = wall.frames()
    if progress is not None:
        total = sum(int(np.count_nonzero(wall.schedules[c.name].delivered)) for c in wall.ir_cameras)
        frames = _counted(frames, total, progress)
    outputs = runner.run(frames)
    t = np.array([o.t for o in outputs])
    positions = np.array([o.positions for o in outputs]).reshape(len(outputs), -1, 3)
    if positions.shape[1] != len(names):
        raise ValueError(f"allocator: it tracks {positions.shape[1]} markers, the scene {scene!r} has "
                         f"{len(names)}")
    flags = np.array([o.flags for o in outputs]).reshape(-1, len(names))
    truth = wall.marker_positions(t) if len(t) else np.zeros((0, len(names), 3))
    settled = t > settle_s
    limbs = {}
    for k, name in enumerate(names):
        measured = settled & (flags[:, k] == FLAGS[MEASURED])
        limbs[name] = {
            "rate_hz": float(np.sum(flags[:, k] == FLAGS[MEASURED]) / seconds),
            "tracked_fraction": float(np.isfinite(positions[settled, k, 0]).mean()) if settled.any() else 0.0,
            "error": _error_or_none(positions[settled, k], truth[settled, k]),
            "measured_error": _error_or_none(positions[measured, k], truth[measured, k]),
        }
    return {"scene": scene, "seconds": seconds, "seed": seed, "tracker": tracker, "params": wall.params,
            "names": names, "outputs": outputs, "t": t, "positions": positions, "flags": flags,
            "truth": truth, "settled": settled, "limbs": limbs, "stages_ms": runner.timer.summary()}


def _error_or_none(estimates, truth):
    try:
        return error_statistics(estimates, truth)
    except ValueError:  # no finite estimate
        return None


def _counted(items, total: int, progress):
    """``items`` unchanged, calling ``progress(done, total)`` after each one."""
    for done, item in enumerate(items, start=1):
        yield item
        progress(done, total)


def rotating_platform(scene: str = "platform-horizontal", seconds: float = 10.0, seed: int = 1,
                      settle_s: float = 0.5, params=None) -> dict:
    """The rotating platform with unsynchronised cameras (thesis 6.1, Fig. 6.5): the thesis'
    pairing of frames against the asynchronous tracker on the same simulated frames.

    A marker on a circle at constant speed, so the Kalman filter's velocity does not decay
    (that is for climbing moves).

    Returns
    -------
    dict
        ``scene``, ``seed``, ``seconds``, ``speed_mm_s`` (the platform's), and per tracker
        (``"paired"``, ``"async"``) the :func:`track_scene` result.
    """
    out = {"scene": scene, "seed": seed, "seconds": seconds}
    for tracker in TRACKERS:
        kalman = KalmanParameters(velocity_time_constant_s=math.inf)
        allocator = SingleMarkerAllocator(AllocationParameters(kalman=kalman))
        out[tracker] = track_scene(scene, seconds, seed, tracker, settle_s, params, allocator)
    out["speed_mm_s"] = out["async"]["params"].platform.speed_mm_s
    return out


def platform_table(results, by_tracker: bool = False) -> pd.DataFrame:
    """The 3-D error of the measured outputs after the settling time, per :func:`rotating_platform` run.

    Parameters
    ----------
    results : iterable of results of :func:`rotating_platform`
    by_tracker : bool
        One row per run and tracker (``scene``, ``tracker``, ``outputs``, ``3-D rms error (mm)``,
        ``p95 (mm)``) instead of one per run (``scene``, ``seed``, ``seconds``, ``speed_mm_s``,
        per tracker ``{tracker}_rms_mm``, ``{tracker}_p95_mm``, ``{tracker}_outputs``, and
        ``ratio_paired_to_async``).
    """
    rows = []
    for result in results:
        row = {k: result[k] for k in ("scene", "seed", "seconds", "speed_mm_s")}
        for tracker, label in TRACKERS.items():
            error = result[tracker]["limbs"][result[tracker]["names"][0]]["measured_error"]
            if error is None:
                raise ValueError(f"results: the {tracker} tracker measured nothing on {result['scene']}")
            if by_tracker:
                rows.append({"scene": result["scene"], "tracker": label, "outputs": error["n"],
                             "3-D rms error (mm)": error["rms_mm"], "p95 (mm)": error["p95_mm"]})
            row.update({f"{tracker}_rms_mm": error["rms_mm"], f"{tracker}_p95_mm": error["p95_mm"],
                        f"{tracker}_outputs": error["n"]})
        if not by_tracker:
            row["ratio_paired_to_async"] = row["paired_rms_mm"] / row["async_rms_mm"]
            rows.append(row)
    return pd.DataFrame(rows)


def measured_path(run: dict, marker: int = 0) -> np.ndarray:
    """The settled measured positions of one marker of a :func:`track_scene` run, (N, 3) mm."""
    keep = run["settled"] & (run["flags"][:, marker] == FLAGS[MEASURED])
    return run["positions"][keep, marker]


# ---------------------------------------------------------------- one frame set (thesis 5.2.1)
def located_points_table(found, truth, marker_names) -> pd.DataFrame:
    """The points of one located frame set beside the nearest true marker.

    Parameters
    ----------
    found : vreelab.optical.Correspondences
    truth : array_like of shape (M, 3)
        True marker positions, mm.
    marker_names : sequence of M str

    Returns
    -------
    pandas.DataFrame
        Per point: ``x``, ``y``, ``z`` mm, the ``cameras`` used, the largest reprojection error
        (px), the ``nearest true marker`` and the ``distance to it (mm)``.
    """
    truth = np.asarray(truth, float)
    rows = []
    for k, point in enumerate(found.points):
        nearest = int(np.argmin(np.linalg.norm(truth - point, axis=1)))
        used = [n for n, i in zip(found.camera_names, found.blob_index[k], strict=True) if i >= 0]
        rows.append({"x": point[0], "y": point[1], "z": point[2], "cameras": ", ".join(used),
                     "max reprojection (px)": np.nanmax(found.errors_px[k]),
                     "nearest true marker": marker_names[nearest],
                     "distance to it (mm)": np.linalg.norm(truth[nearest] - point)})
    return pd.DataFrame(rows)


def locate_real_frames(images=range(5), threshold_dn: float = REAL_IR_THRESHOLD_DN,
                       params: CorrespondenceParameters = REAL_IR_CORRESPONDENCE) -> pd.DataFrame:
    """The real IR frame sets of ``data/ir/luo-3cam`` located with the set's calibration.

    Parameters
    ----------
    images : iterable of int
        Frame-set numbers (``image_<k>.jpg`` of each of the three cameras).
    threshold_dn : float
        Blob threshold, DN.
    params : CorrespondenceParameters

    Returns
    -------
    pandas.DataFrame
        Per located point: ``image``, ``blobs per camera`` (list), ``cameras used``, ``x``,
        ``y``, ``z`` (mm, the set's world frame) and ``mean reprojection (px)``.
    """
    folder = data_path("ir", "luo-3cam")
    cameras = load_cameras(folder / "cameras.json")
    tracker = TrackerParameters(blob_options={"threshold_dn": threshold_dn}, correspondence=params)
    rows = []
    for image_index in images:
        frames = {c.name: Frame(c.name, image_index, 0.0,
                                read_gray(folder / c.name / f"image_{image_index}.jpg")) for c in cameras}
        blobs = detect_all(frames, {}, tracker)
        located = locate_frame_set(cameras, frames, {}, tracker, blobs=blobs)
        for k in range(len(located)):
            used = located.blob_index[k] >= 0
            rows.append({"image": image_index, "blobs per camera": [len(blobs[c.name]) for c in cameras],
                         "cameras used": int(used.sum()),
                         "x": located.points[k, 0], "y": located.points[k, 1], "z": located.points[k, 2],
                         "mean reprojection (px)": float(np.nanmean(located.errors_px[k]))})
    return pd.DataFrame(rows)


def visible_fractions(wall, step: int = 5) -> pd.DataFrame:
    """How often the body hides each marker from each IR camera (the ray casting that the
    dead-zone experiment, thesis 6.4.1, builds on), over every ``step``-th frame.

    Returns
    -------
    pandas.DataFrame
        Rows the marker names, columns the IR cameras: the fraction of frames in which the
        marker is visible.
    """
    visible = {}
    for sim_camera in wall.ir_cameras:
        schedule = wall.schedules[sim_camera.name]
        flags = np.array([wall.truth(sim_camera.name, k).visible
                          for k in range(0, len(schedule.exposure_start_s), step)])
        visible[sim_camera.name] = dict(zip(wall.marker_names, flags.mean(axis=0).round(3), strict=True))
    return pd.DataFrame(visible).rename_axis("visible fraction")


def delivery_intervals(seconds: float, params=None, seed: int = 1, hosts=(2, 3, 4)) -> dict:
    """Frame delivery of one free-running webcam with 2, 3 or 4 webcams on its USB host (thesis
    Ch. 7: from three on the frame rate fluctuates), one schedule after the other from one
    generator seeded with ``seed``.

    Returns
    -------
    dict of host load -> ``intervals_ms`` (intervals between delivered frames, ms) and
    ``dropped_percent`` (frames not delivered, %).
    """
    params = params or SimParameters()
    rng = np.random.default_rng(seed)
    out = {}
    for load in hosts:
        schedule = frame_schedule(seconds, params, rng, cameras_on_host=load)
        delivered = schedule.exposure_start_s[schedule.delivered]
        out[load] = {"intervals_ms": np.diff(delivered) * 1000,
                     "dropped_percent": 100 * (1 - schedule.delivered.mean())}
    return out
