"""The wand calibration's experiment: a rendered session against the truth (thesis 4.3.2, 5.2.1, 6.2.1).

The thesis calibrates each camera from one view of a board at every session (4.3.2, 5.2.1) and
its two rigs then disagree by 3.2 mm on a resting marker (6.2.1). Here the simulator's ``wand``
scene (a 500 mm wand with two LEDs, :class:`vreelab.sim.params.Wand`) is rendered by the four
IR cameras, the LEDs are found and labelled (:func:`vreelab.calibration.wand_observations`)
and one bundle adjustment refines every camera (:func:`vreelab.calibration.calibrate_wand`),
started from the true cameras deliberately perturbed (by default 1 degree and 10 mm each,
:func:`vreelab.experiments.wand_bundle.perturbed_cameras`). Against the simulator's truth:

* :func:`wand_session`: the recovered cameras' rotation and centre errors after the frame's
  rigid alignment (:func:`vreelab.experiments.wand_bundle.camera_errors`), before and after,
  and the wand-length errors; :func:`compare_timings` the same with each way of treating the
  unsynchronised frames (:data:`vreelab.calibration.wand.TIMINGS`) on the same observations, and
  :func:`wand_from_cameras` from other starting cameras (e.g. the board-calibrated ones);
* :func:`camera_residual_maps`: per camera, the pixel residuals binned over the image
  (:func:`residual_map`), with the starting and the adjusted cameras;
* :func:`wand_length_maps`: the wand-length error binned over the volume (:func:`volume_map`);
* :func:`rig_disagreement`: the two rigs' disagreement on a resting marker with several camera
  sets on the same frames (the thesis' 6.2.1 measure);
* :func:`knock_detection`: a camera knocked mid-session and the live loop's moved-camera alarm.

Units: mm (world frame of DESIGN.md), px (distorted pixels of the full frame), degrees, s.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pandas as pd

from ..calibration import calibrate_wand, wand_observations
from ..calibration.wand import TIMINGS
from ..camera import project_points, triangulate_points
from ..sim.params import SimParameters
from ..sources.simulator import SimulatedWall
from .accuracy import calibration_only, located_on_same_frames, rig_sets
from .optical import interference_masks
from .wand_bundle import camera_errors, perturbed_cameras

#: The camera sets' rigs compared by :func:`rig_disagreement` (the thesis' two stereo rigs).
RIGS = ("left", "right")
#: Default image cell of :func:`residual_map`, px: 120 px tiles a portrait C920 frame
#: (1080 x 1920) into 9 x 16 cells, coarse enough that a minute of wand gives each seen cell
#: tens of LED centroids (a camera keeps about 25 two-LED frames per second).
RESIDUAL_CELL_PX = 120.0
#: Default volume cell of :func:`volume_map`, mm: 300 mm splits the wand's box
#: (:attr:`vreelab.sim.params.Wand.center_box_mm`, 1.8 x 1.6 x 1.2 m) into 6 x 6 x 4 cells, a
#: little more than half the wand's length, so a cell holds poses of one region.
VOLUME_CELL_MM = 300.0
#: The knocked camera of :func:`knock_detection` (the moved-camera test's, tests/test_camera_moved.py).
KNOCKED_CAMERA = "left-low"


def _check_positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return float(value)


def _check_non_negative(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    return float(value)


def _check_timing(timing) -> str:
    if timing not in TIMINGS:
        raise ValueError(f"timing: expected one of {', '.join(TIMINGS)}, got {timing!r}")
    return timing


def _check_session(session) -> dict:
    needed = {"truth", "start", "observations", "result", "wand_mm", "timing"}
    if not isinstance(session, dict) or not needed <= set(session):
        raise ValueError(f"session: expected wand_session()'s dict (keys {sorted(needed)})")
    return session


# --- the session ---------------------------------------------------------------------------------

def observed_uv(observations, timing: str = "motion") -> np.ndarray:
    """The pixels the bundle adjustment uses with ``timing``, (N, 2, 2) px: moved to their frame
    set's time (``"motion"``, :meth:`vreelab.calibration.WandObservations.uv_at_group_time`) or
    as measured (``"slow"``, ``"as-is"``)."""
    timing = _check_timing(timing)
    return observations.uv_at_group_time() if timing == "motion" else observations.uv


def free_triangulation(cameras, observations, used, timing: str = "motion"):
    """Each LED of every wand pose triangulated freely (no length constraint) with ``cameras``.

    Parameters
    ----------
    cameras : sequence of Camera
        With poses; matched to ``observations.camera_names`` by name.
    observations : WandObservations
    used : array_like of bool, shape (N,)
        The rows to use (e.g. :attr:`vreelab.calibration.WandCalibration.observation_used`).
    timing : str
        Which pixels (:func:`observed_uv`).

    Returns
    -------
    leds : ndarray of shape (P, 2, 3), mm
        LED A and B of every pose (NaN for poses seen in fewer than two used rows).
    residuals : ndarray of shape (N, 2, 2), px
        Per row and LED, the triangulated LED projected with the row's camera minus the observed
        pixel; NaN for rows not used.
    """
    by_name = {c.name: c for c in cameras}
    missing = [n for n in observations.camera_names if n not in by_name]
    if missing:
        raise ValueError(f"cameras: no camera named {missing[0]!r} (observations.camera_names)")
    used = np.asarray(used, bool)
    if used.shape != (len(observations),):
        raise ValueError(f"used: expected shape ({len(observations)},), got {used.shape}")
    ordered = [by_name[n] for n in observations.camera_names]
    uv = observed_uv(observations, timing)
    n_poses = observations.n_groups
    grid = np.full((len(ordered), 2 * n_poses, 2), np.nan)
    rows = np.flatnonzero(used)
    cam, group = observations.camera[rows], observations.group[rows]
    grid[cam, 2 * group] = uv[rows, 0]
    grid[cam, 2 * group + 1] = uv[rows, 1]
    leds = triangulate_points(ordered, grid).points.reshape(n_poses, 2, 3)
    residuals = np.full(uv.shape, np.nan)
    for i, camera in enumerate(ordered):
        mine = rows[cam == i]
        residuals[mine] = project_points(camera, leds[observations.group[mine]]) - uv[mine]
    return leds, residuals


def free_lengths_mm(cameras, observations, used, timing: str = "motion") -> np.ndarray:
    """Per wand pose the distance of its two freely triangulated LEDs (:func:`free_triangulation`),
    (P,) mm; NaN for poses not triangulated."""
    leds, _ = free_triangulation(cameras, observations, used, timing)
    return np.linalg.norm(leds[:, 0] - leds[:, 1], axis=1)


def wand_session(seconds: float = 10.0, seed: int = 0, angle_deg: float = 1.0, shift_mm: float = 10.0,
                 timing: str = "motion", params: SimParameters | None = None) -> dict:
    """A rendered wand session calibrated from deliberately perturbed starting cameras.

    The ``wand`` scene of ``seed`` rendered for ``seconds``; the starting cameras are the true
    IR cameras (with their sensor timing) each turned by ``angle_deg`` about a random axis and
    moved by ``shift_mm`` (:func:`vreelab.experiments.wand_bundle.perturbed_cameras` of
    ``seed``); the LEDs found and labelled in every frame with the interference masks of
    ``seed`` (:func:`vreelab.calibration.wand_observations`), then one bundle adjustment
    (:func:`vreelab.calibration.calibrate_wand` with ``timing``).

    Parameters
    ----------
    seconds : float
        Length of the session, s (> 0).
    seed : int
        Scene seed: the camera installation, the wand's path, the sensor noise, the perturbation.
    angle_deg : float
        Rotation of each starting camera away from the truth, degrees (>= 0).
    shift_mm : float
        Displacement of each starting camera's centre, mm (>= 0).
    timing : str
        One of :data:`vreelab.calibration.wand.TIMINGS`.
    params : SimParameters, optional

    Returns
    -------
    dict
        ``truth``, ``start`` (lists of 4 Camera), ``observations`` (WandObservations),
        ``result`` (WandCalibration), ``wand_mm`` (the simulated wand's length, mm),
        ``timing``, ``seconds``, ``seed``, ``params``; ``cameras`` (pandas.DataFrame, :func:`camera_table`);
        ``length_error_mm``: ``{"start": (median, p95), "wand": (median, p95)}`` of
        ``|length - wand_mm|`` over the used poses, lengths from free triangulation with the
        starting and the adjusted cameras, mm.
    """
    seconds = _check_positive(seconds, "seconds")
    angle_deg = _check_non_negative(angle_deg, "angle_deg")
    shift_mm = _check_non_negative(shift_mm, "shift_mm")
    timing = _check_timing(timing)
    params = params or SimParameters()
    wall = SimulatedWall("wand", seconds=seconds, seed=seed, params=params)
    # wall.cameras carry the sensor timing the observations need for each blob's exposure time.
    truth = [c for c in wall.cameras if c.role == "ir"]
    start = perturbed_cameras(truth, angle_deg, shift_mm, seed=seed)
    observations = wand_observations(start, wall.frames(), interference_masks(seed, params))
    wand_mm = float(params.wand.length_mm)
    result = calibrate_wand(start, wand_mm, observations, timing=timing)
    session = {"truth": truth, "start": start, "observations": observations, "result": result,
               "wand_mm": wand_mm, "timing": timing, "seconds": seconds, "seed": int(seed), "params": params}
    used = result.pose_used
    errors = {}
    for label, cameras in (("start", start), ("wand", result.cameras)):
        lengths = free_lengths_mm(cameras, observations, result.observation_used, timing)
        error = np.abs(lengths[used] - wand_mm)
        errors[label] = (float(np.median(error)), float(np.percentile(error, 95)))
    session["length_error_mm"] = errors
    session["cameras"] = camera_table(session)
    return session


def camera_table(session: dict) -> pd.DataFrame:
    """Per camera the starting and the adjusted camera against the truth.

    Returns
    -------
    pandas.DataFrame
        ``camera``, ``rig``, ``rotation error before (deg)`` / ``after (deg)`` and ``centre error
        before (mm)`` / ``after (mm)`` against the truth after each set's rigid alignment,
        ``reprojection before (px)`` / ``after (px)`` (the calibration's RMS residuals),
        ``rotation change (deg)``, ``centre change (mm)``, ``observations used``.
    """
    session = _check_session(session)
    result, truth = session["result"], session["truth"]
    deg_before, mm_before = camera_errors(session["start"], truth)
    deg_after, mm_after = camera_errors(result.cameras, truth)
    observations = session["observations"]
    by_name = {n: k for k, n in enumerate(observations.camera_names)}
    counts = np.bincount(observations.camera[result.observation_used], minlength=len(by_name))
    return pd.DataFrame({
        "camera": [c.name for c in truth], "rig": [c.rig for c in truth],
        "rotation error before (deg)": deg_before, "rotation error after (deg)": deg_after,
        "centre error before (mm)": mm_before, "centre error after (mm)": mm_after,
        "reprojection before (px)": result.reprojection_error_px_before,
        "reprojection after (px)": result.reprojection_error_px_after,
        "rotation change (deg)": result.rotation_change_deg, "centre change (mm)": result.center_change_mm,
        "observations used": [int(counts[by_name[c.name]]) for c in result.cameras]})


def compare_timings(session: dict, timings=TIMINGS) -> pd.DataFrame:
    """The same observations calibrated with each way of treating the unsynchronised frames.

    Parameters
    ----------
    session : dict
        :func:`wand_session`'s (its own timing's result is reused).
    timings : sequence of str
        Of :data:`vreelab.calibration.wand.TIMINGS`.

    Returns
    -------
    pandas.DataFrame
        One row per timing: ``timing``, ``poses used``, ``observations used``, ``max rotation
        error (deg)``, ``max centre error (mm)`` (against the truth, after alignment), ``wand
        length error median (mm)``, ``wand length error p95 (mm)``, ``mean reprojection after
        (px)``, ``note`` (why a timing gave no result, e.g. too few slow poses; its figures NaN).
    """
    session = _check_session(session)
    timings = [_check_timing(t) for t in timings]
    rows = []
    for timing in timings:
        row = {"timing": timing}
        try:
            result = session["result"] if timing == session["timing"] else calibrate_wand(
                session["start"], session["wand_mm"], session["observations"], timing=timing)
        except ValueError as exc:  # e.g. too few slow poses for the unknowns
            rows.append({**row, "poses used": 0, "observations used": 0, "note": str(exc)})
            continue
        degrees, mm = camera_errors(result.cameras, session["truth"])
        median, p95 = result.wand_length_error_mm
        rows.append({**row, "poses used": result.n_poses_used,
                     "observations used": int(result.observation_used.sum()),
                     "max rotation error (deg)": float(degrees.max()),
                     "max centre error (mm)": float(mm.max()),
                     "wand length error median (mm)": median, "wand length error p95 (mm)": p95,
                     "mean reprojection after (px)": float(np.nanmean(result.reprojection_error_px_after)),
                     "note": ""})
    columns = ["timing", "poses used", "observations used", "max rotation error (deg)",
               "max centre error (mm)", "wand length error median (mm)", "wand length error p95 (mm)",
               "mean reprojection after (px)", "note"]
    return pd.DataFrame(rows).reindex(columns=columns)


def wand_from_cameras(session: dict, cameras, refine_intrinsics: bool = True) -> dict:
    """The session's observations calibrated from other starting cameras, against the truth.

    E.g. from the board-calibrated cameras (:func:`vreelab.experiments.accuracy.calibrated_cameras`),
    whose intrinsics carry the checkerboard calibration's errors, which the perturbed true cameras
    of :func:`wand_session` do not. The observations' labels do not depend on the starting cameras
    (they were matched with the session's), so the same pixels are reused.

    Parameters
    ----------
    session : dict
        :func:`wand_session`'s.
    cameras : sequence of Camera
        Starting cameras with poses and the same names.
    refine_intrinsics : bool
        Also refine fx, fy, cx, cy, k1, k2 (:data:`vreelab.calibration.wand.INTRINSIC_NAMES`).

    Returns
    -------
    dict
        ``result`` (WandCalibration), ``rotation error (deg)``, ``centre error (mm)`` (C,) against
        the truth after the rigid alignment, for the starting ``cameras`` (``... before``) and the
        result; ``wand length error (mm)`` (median, p95).
    """
    session = _check_session(session)
    cameras = list(cameras)
    result = calibrate_wand(cameras, session["wand_mm"], session["observations"], timing=session["timing"],
                            refine_intrinsics=bool(refine_intrinsics))
    deg_before, mm_before = camera_errors(cameras, session["truth"])
    degrees, mm = camera_errors(result.cameras, session["truth"])
    return {"result": result, "rotation error before (deg)": deg_before,
            "centre error before (mm)": mm_before, "rotation error (deg)": degrees, "centre error (mm)": mm,
            "wand length error (mm)": result.wand_length_error_mm}


# --- residual maps over the image ------------------------------------------------------------------

def residual_map(uv, residuals, image_size, cell_px: float = RESIDUAL_CELL_PX) -> dict:
    """Pixel residuals binned over the image: per cell the median length and the median vector.

    Parameters
    ----------
    uv : array_like of shape (M, 2), px
        Where each residual was observed (x, y). Rows with a non-finite value in ``uv`` or
        ``residuals`` are left out.
    residuals : array_like of shape (M, 2), px
        Projected minus observed pixel.
    image_size : (width, height), px
    cell_px : float
        Side of the square cells, px; the last column and row may be cut by the image border.

    Returns
    -------
    dict
        ``x_edges`` (nx + 1,), ``y_edges`` (ny + 1,) px; ``count`` (ny, nx) residuals per cell;
        ``median_px`` (ny, nx) the median residual length, px; ``vector_px`` (ny, nx, 2) the
        median of each component, px (both NaN in empty cells); ``image_size``, ``cell_px``;
        ``overall_median_px`` over all residuals.
    """
    cell_px = _check_positive(cell_px, "cell_px")
    width, height = (float(v) for v in image_size)
    if not (width > 0 and height > 0):
        raise ValueError(f"image_size: expected a positive (width, height), got {image_size!r}")
    uv = np.asarray(uv, float).reshape(-1, 2)
    residuals = np.asarray(residuals, float)
    if residuals.shape != uv.shape:
        raise ValueError(f"residuals: expected shape {uv.shape} (as uv), got {residuals.shape}")
    keep = np.isfinite(uv).all(axis=1) & np.isfinite(residuals).all(axis=1)
    uv, residuals = uv[keep], residuals[keep]
    nx, ny = math.ceil(width / cell_px), math.ceil(height / cell_px)
    ix = np.clip(np.floor(uv[:, 0] / cell_px).astype(int), 0, nx - 1)
    iy = np.clip(np.floor(uv[:, 1] / cell_px).astype(int), 0, ny - 1)
    cell = iy * nx + ix
    count = np.bincount(cell, minlength=nx * ny)
    length = np.linalg.norm(residuals, axis=1)
    median = np.full(nx * ny, np.nan)
    vector = np.full((nx * ny, 2), np.nan)
    order = np.argsort(cell, kind="stable")
    starts = np.concatenate([[0], np.cumsum(count)])
    for k in np.flatnonzero(count):
        members = order[starts[k]:starts[k + 1]]
        median[k] = np.median(length[members])
        vector[k] = np.median(residuals[members], axis=0)
    return {"x_edges": np.minimum(np.arange(nx + 1) * cell_px, width),
            "y_edges": np.minimum(np.arange(ny + 1) * cell_px, height),
            "count": count.reshape(ny, nx), "median_px": median.reshape(ny, nx),
            "vector_px": vector.reshape(ny, nx, 2), "image_size": (width, height), "cell_px": cell_px,
            "overall_median_px": float(np.median(length)) if len(length) else math.nan}


def camera_residual_maps(session: dict, camera, cell_px: float = RESIDUAL_CELL_PX) -> dict:
    """One camera's residual maps before and after the wand calibration.

    *Before*: the starting cameras' residuals of the LEDs triangulated freely from the same rows
    (:func:`free_triangulation`: no length constraint), the calibration's
    ``reprojection_error_px_before``. *After*: the bundle's own residuals (adjusted cameras, wand
    poses of length ``wand_mm``), its ``residuals_px``. Both over the rows the bundle used, at the
    observed pixels (:func:`observed_uv`), both LEDs.

    Parameters
    ----------
    session : dict
        :func:`wand_session`'s.
    camera : int or str
        Index into the session's cameras, or a camera's name.
    cell_px : float

    Returns
    -------
    dict
        ``camera`` (name), ``before``, ``after`` (:func:`residual_map` dicts).
    """
    session = _check_session(session)
    result, observations = session["result"], session["observations"]
    names = list(result.camera_names)
    if isinstance(camera, str):
        if camera not in names:
            raise ValueError(f"camera: expected one of {names}, got {camera!r}")
        name = camera
    elif isinstance(camera, int | np.integer) and not isinstance(camera, bool) and 0 <= camera < len(names):
        name = names[int(camera)]
    else:
        raise ValueError(f"camera: expected an index 0 .. {len(names) - 1} or a name, got {camera!r}")
    rows = result.observation_used & (observations.camera == observations.camera_names.index(name))
    uv = observed_uv(observations, session["timing"])[rows].reshape(-1, 2)
    _, before = free_triangulation(session["start"], observations, result.observation_used, session["timing"])
    image_size = result.cameras[names.index(name)].image_size
    return {"camera": name,
            "before": residual_map(uv, before[rows].reshape(-1, 2), image_size, cell_px),
            "after": residual_map(uv, result.residuals_px[rows].reshape(-1, 2), image_size, cell_px)}


def all_residual_maps(session: dict, cell_px: float = RESIDUAL_CELL_PX) -> dict:
    """:func:`camera_residual_maps` of every camera of the session: camera name -> its dict."""
    session = _check_session(session)
    return {name: camera_residual_maps(session, name, cell_px) for name in session["result"].camera_names}


# --- the wand length over the volume ---------------------------------------------------------------

_AXES = {"x": 0, "y": 1, "z": 2}


def volume_map(points, values, axes: str = "xy", extent=None, cell_mm: float = VOLUME_CELL_MM) -> dict:
    """Values binned over two world axes: per cell the median and the count.

    Parameters
    ----------
    points : array_like of shape (M, 3), mm
        Where each value belongs (world frame). Rows with a non-finite point or value are left out.
    values : array_like of shape (M,)
    axes : str
        The two axes of the map, e.g. ``"xy"`` (front view) or ``"xz"`` (top view).
    extent : ((low, high), (low, high)), optional
        The map's range along the two axes, mm; points outside go to the nearest border cell.
        Default: the finite points' range.
    cell_mm : float
        Side of the square cells, mm.

    Returns
    -------
    dict
        ``axes``, ``edges`` (two arrays of cell edges, mm), ``count`` (n1, n0): values per cell
        (rows along the second axis), ``median`` (n1, n0) (NaN in empty cells), ``cell_mm``.
    """
    cell_mm = _check_positive(cell_mm, "cell_mm")
    if not (isinstance(axes, str) and len(axes) == 2 and set(axes) <= set(_AXES) and axes[0] != axes[1]):
        raise ValueError(f"axes: expected two of x, y, z such as 'xy', got {axes!r}")
    points = np.asarray(points, float).reshape(-1, 3)
    values = np.asarray(values, float).reshape(-1)
    if len(values) != len(points):
        raise ValueError(f"values: expected {len(points)} values (one per point), got {len(values)}")
    keep = np.isfinite(points).all(axis=1) & np.isfinite(values)
    coords = points[keep][:, [_AXES[a] for a in axes]]
    values = values[keep]
    if extent is None:
        if not len(coords):
            raise ValueError("points: no finite point to take the extent from; give extent")
        extent = [(float(coords[:, k].min()), float(coords[:, k].max()) + 1e-9) for k in range(2)]
    extent = np.asarray(extent, float)
    if extent.shape != (2, 2) or not np.all(extent[:, 1] > extent[:, 0]):
        raise ValueError(f"extent: expected two (low, high) ranges with high > low, got {extent.tolist()!r}")
    edges = [np.append(np.arange(low, high, cell_mm), high) for low, high in extent]
    n = [len(e) - 1 for e in edges]
    index = [np.clip(np.searchsorted(edges[k], coords[:, k], side="right") - 1, 0, n[k] - 1)
             for k in range(2)]
    cell = index[1] * n[0] + index[0]
    count = np.bincount(cell, minlength=n[0] * n[1])
    median = np.full(n[0] * n[1], np.nan)
    for k in np.flatnonzero(count):
        median[k] = np.median(values[cell == k])
    return {"axes": axes, "edges": edges, "count": count.reshape(n[1], n[0]),
            "median": median.reshape(n[1], n[0]), "cell_mm": cell_mm}


def wand_length_maps(session: dict, axes: str = "xy", cell_mm: float = VOLUME_CELL_MM) -> dict:
    """The wand-length error over the volume with the starting and the adjusted cameras.

    Per used wand pose, ``|length - wand_mm|`` with the length of its two LEDs triangulated
    freely (:func:`free_lengths_mm`) with each camera set, binned by the adjusted pose's midpoint
    (:func:`volume_map`) over the wand's box (:attr:`vreelab.sim.params.Wand.center_box_mm`).

    Returns
    -------
    dict
        ``start``, ``wand``: :func:`volume_map` dicts of the median length error, mm.
    """
    session = _check_session(session)
    result, observations = session["result"], session["observations"]
    box = np.asarray((session.get("params") or SimParameters()).wand.center_box_mm, float)
    if not (isinstance(axes, str) and len(axes) == 2 and set(axes) <= set(_AXES)):
        raise ValueError(f"axes: expected two of x, y, z such as 'xy', got {axes!r}")
    extent = box[[_AXES[a] for a in axes]]
    out = {}
    for label, cameras in (("start", session["start"]), ("wand", result.cameras)):
        lengths = free_lengths_mm(cameras, observations, result.observation_used, session["timing"])
        error = np.where(result.pose_used, np.abs(lengths - session["wand_mm"]), np.nan)
        out[label] = volume_map(result.midpoints, error, axes, extent, cell_mm)
    return out


def wand_length_planes(session: dict, planes=("xy", "xz"), cell_mm: float = VOLUME_CELL_MM) -> dict:
    """:func:`wand_length_maps` over several planes: axes (e.g. ``"xy"`` front view, ``"xz"`` top
    view) -> its dict."""
    return {axes: wand_length_maps(session, axes, cell_mm) for axes in planes}


# --- the rigs' disagreement on a resting marker ---------------------------------------------------

def rig_disagreement(camera_sets: dict, positions, seconds: float = 2.0, seed: int = 0,
                     params: SimParameters | None = None) -> pd.DataFrame:
    """The two rigs' disagreement on a resting marker with several camera sets, on the same frames.

    For each position the ``resting-marker`` scene of ``seed`` (the same camera installation as
    the wand and board scenes of that seed) is rendered once and every frame set located with
    each set's left rig and right rig (:func:`vreelab.experiments.accuracy.located_on_same_frames`).

    Parameters
    ----------
    camera_sets : dict of str -> sequence of Camera
        Label -> the four IR cameras (with poses and rigs), e.g. ``{"start": ..., "wand": ...,
        "board": ...}``.
    positions : array_like of shape (K, 3), mm
        Resting positions (e.g. :func:`vreelab.experiments.accuracy.accuracy_positions`).
    seconds : float
        Recording per position, s.
    seed : int
    params : SimParameters, optional

    Returns
    -------
    pandas.DataFrame
        One row per label and position: ``cameras``, ``position``, ``truth x/y/z (mm)``,
        ``frames`` (frame sets both rigs located), ``mean distance (mm)``: the mean over frames of
        the 3-D distance between the rigs' points (the thesis' 6.2.1 figure),
        ``distance of means (mm)``: ``|mean left point - mean right point|`` (the systematic
        part), ``left error (mm)``, ``right error (mm)``: each rig's mean point against the truth
        (in the camera set's own world frame: a set fitted to perturbed starting cameras shares
        their frame's offset), ``exact-projection distance (mm)``: the distance of the rigs'
        points triangulated from the marker's exact projections through the true cameras (the
        calibration's part alone, :func:`vreelab.experiments.accuracy.calibration_only`; defined
        also where a set's rigs find no marker, e.g. cameras so far off that the epipolar gate
        rejects every pairing: ``frames`` 0 and the measured figures NaN).
    """
    seconds = _check_positive(seconds, "seconds")
    if not isinstance(camera_sets, dict) or not camera_sets:
        raise ValueError("camera_sets: expected a dict of label -> cameras")
    positions = np.asarray(positions, float)
    if positions.ndim != 2 or positions.shape[1] != 3 or not len(positions) \
            or not np.isfinite(positions).all():
        raise ValueError(f"positions: expected finite (K, 3) mm, got shape {positions.shape}")
    sets = {}
    for label, cameras in camera_sets.items():
        rigs = rig_sets(cameras)
        sets.update({(label, rig): rigs[rig] for rig in RIGS})
    true_cameras = [c for c in SimulatedWall("resting-marker", seconds=seconds, seed=seed,
                                             params=params or SimParameters()).cameras if c.role == "ir"]
    rows = []
    for k, position in enumerate(positions):
        run = located_on_same_frames(sets, seconds, seed, position, params)
        truth = run["truth"]
        for label, cameras in camera_sets.items():
            exact = calibration_only(cameras, true_cameras, truth)
            left, right = run["points"][(label, "left")], run["points"][(label, "right")]
            both = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
            left, right = left[both], right[both]
            row = {"cameras": label, "position": k,
                   **{f"truth {a} (mm)": float(v) for a, v in zip("xyz", truth, strict=True)},
                   "frames": int(both.sum()),
                   "exact-projection distance (mm)": float(np.linalg.norm(exact["left"] - exact["right"])),
                   **dict.fromkeys(("mean distance (mm)", "distance of means (mm)", "left error (mm)",
                                    "right error (mm)"), math.nan)}
            if both.any():
                mean_left, mean_right = left.mean(axis=0), right.mean(axis=0)
                row.update({"mean distance (mm)": float(np.mean(np.linalg.norm(left - right, axis=1))),
                            "distance of means (mm)": float(np.linalg.norm(mean_left - mean_right)),
                            "left error (mm)": float(np.linalg.norm(mean_left - truth)),
                            "right error (mm)": float(np.linalg.norm(mean_right - truth))})
            rows.append(row)
    return pd.DataFrame(rows)


def rig_disagreement_summary(table: pd.DataFrame) -> pd.DataFrame:
    """:func:`rig_disagreement`'s table averaged over positions, one row per camera set (mm)."""
    needed = {"cameras", "mean distance (mm)", "distance of means (mm)", "left error (mm)",
              "right error (mm)", "exact-projection distance (mm)"}
    if not needed <= set(table.columns):
        raise ValueError(f"table: expected rig_disagreement()'s columns {sorted(needed)}")
    grouped = table.groupby("cameras", sort=False)
    out = grouped[sorted(needed - {"cameras"})].mean()
    out["positions"] = grouped.size()
    out["frames"] = grouped["frames"].sum()
    return out.reset_index()


# --- the moved-camera alarm -----------------------------------------------------------------------

def knock_detection(seed: int = 0, rotation_deg: float = 0.5, knock_s: float = 2.0, seconds: float = 3.0,
                    camera: str = KNOCKED_CAMERA, axis: str = "y") -> dict:
    """A camera knocked mid-session and when the live loop's moved-camera alarm flags it.

    The simulated climb of ``seed`` with ``camera`` turned by ``rotation_deg`` about its own
    ``axis`` at ``knock_s`` (:class:`vreelab.sim.Knock`), tracked by :func:`vreelab.live.track`
    in lockstep (deterministic) for ``seconds``; the alarm compares each camera's live
    residuals with its calibration's (:class:`vreelab.optical.CameraMotionMonitor`).

    Parameters
    ----------
    seed : int
    rotation_deg : float
        Degrees (> 0).
    knock_s : float
        When, s on the simulation's clock (> 0, before ``seconds``).
    seconds : float
        How long to track, s.
    camera : str
        An IR camera of the simulated wall.
    axis : str
        The camera's own axis (:data:`vreelab.sim.wall.KNOCK_AXES`).

    Returns
    -------
    dict
        ``camera``, ``knock_s``, ``rotation_deg``, ``moved_at_s`` (None when not flagged),
        ``delay_s`` (NaN when not flagged), ``frames`` (the knocked camera's exposures from the
        knock to the flag; NaN when not flagged), ``false_alarms`` (the other cameras flagged),
        ``state`` (the knocked camera's final state on the board).
    """
    from ..live import track
    from ..net import find_free_base
    from ..sim import Knock
    from ..sources import SimulatedClimb

    rotation_deg = _check_positive(rotation_deg, "rotation_deg")
    knock_s = _check_positive(knock_s, "knock_s")
    seconds = _check_positive(seconds, "seconds")
    if knock_s >= seconds:
        raise ValueError(f"knock_s: must lie before the session's end ({seconds} s), got {knock_s}")
    climb = SimulatedClimb(seconds=seconds + 0.5, seed=seed, knock=Knock(camera, knock_s, rotation_deg, axis))
    result = track(climb, seconds=seconds, lockstep=True, base_port=find_free_base(),
                   board_stream=io.StringIO(), show_board=False)
    moved = result["cameras"][camera]["moved_at_s"]
    schedule = climb.wall.schedules[camera]
    frames = (int(np.sum((schedule.exposure_start_s >= knock_s) & (schedule.exposure_start_s <= moved)))
              if moved is not None else math.nan)
    return {"camera": camera, "knock_s": knock_s, "rotation_deg": rotation_deg, "moved_at_s": moved,
            "delay_s": (moved - knock_s) if moved is not None else math.nan, "frames": frames,
            "false_alarms": [n for n, c in result["cameras"].items()
                             if n != camera and c["moved_at_s"] is not None],
            "state": result["cameras"][camera]["state"]}
