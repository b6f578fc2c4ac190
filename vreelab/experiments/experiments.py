"""Runs of the thesis experiments on the simulated wall, shared by notebooks and evaluation scripts.

Each function runs the same stages as the live trackers (:mod:`vreelab.pipeline`)
on a scene of :mod:`vreelab.sim` and returns plain arrays; the figures and
tables are made by the callers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..camera import frame_time
from ..optical import TrackerParameters, detect_blobs, interference_mask, locate_frame_set, pair_frames


def interference_masks(seed: int, params=None, seconds: float = 1.0) -> dict:
    """The thesis' interference masks of every IR camera, from the empty scene of ``seed``."""
    from ..sources.simulator import SimulatedWall

    empty = SimulatedWall("empty", seconds=seconds, seed=seed, params=params)
    return {c.name: interference_mask(empty.frames([c.name])) for c in empty.ir_cameras}


def resting_marker(seconds: float, seed: int = 0, params=None, centroid: str = "weighted",
                   position_mm=None) -> dict:
    """The resting-marker experiment (thesis 6.2.1 accuracy, 6.2.2 precision).

    Every frame set (frames paired by time, the thesis' way) is located by each
    rig on its own, as the thesis' two rigs did. ``position_mm`` (3,) moves the marker
    (default: ``SimParams.resting_marker_mm``).

    Returns
    -------
    dict
        ``truth`` (3,) mm; per rig (``"left"``, ``"right"``): ``points`` (N, 3) mm (NaN
        where the rig found no marker) and ``t`` (N,) s; ``blob_xy``: per camera the
        marker's centroid in every frame (F, 2) px; ``cameras``.
    """
    from ..sim.params import SimParams
    from ..sources.simulator import SimulatedWall

    if position_mm is not None:
        params = replace(params or SimParams(), resting_marker_mm=tuple(float(v) for v in position_mm))
    wall = SimulatedWall("resting-marker", seconds=seconds, seed=seed, params=params)
    masks = interference_masks(seed, params)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    tracker = TrackerParameters(blob_options={"centroid": centroid})
    rigs = {rig: [c for c in cameras if c.rig == rig] for rig in ("left", "right")}
    out = {rig: {"points": [], "t": []} for rig in rigs}
    blob_xy = {c.name: [] for c in cameras}
    by_name = {c.name: c for c in cameras}
    for frame_set in pair_frames(wall.frames(), list(by_name), tracker.pairing_tolerance_s):
        for name, frame in frame_set.items():
            blobs = detect_blobs(frame.image, mask=masks[name], centroid=centroid)
            if len(blobs) == 1:
                blob_xy[name].append(blobs.xy[0])
        for rig, rig_cameras in rigs.items():
            subset = {c.name: frame_set[c.name] for c in rig_cameras if c.name in frame_set}
            if len(subset) < 2:
                continue
            found = locate_frame_set(rig_cameras, subset, masks, tracker)
            times = [frame_time(by_name[n], f.timestamp_s)
                     for n, f in subset.items()]
            out[rig]["t"].append(float(np.mean(times)))
            out[rig]["points"].append(found.points[0] if len(found) else np.full(3, np.nan))
    result = {"truth": wall.marker_positions([0.0])[0, 0], "cameras": cameras,
              "blob_xy": {k: np.array(v).reshape(-1, 2) for k, v in blob_xy.items()}}
    for rig in rigs:
        result[rig] = {"points": np.array(out[rig]["points"]).reshape(-1, 3),
                       "t": np.array(out[rig]["t"])}
    return result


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


def noise_variants(params=None, factors=(0.5, 1.0, 2.0)) -> dict:
    """The simulator's parameters at scaled sensor noise (the design's sensitivity check)."""
    from ..sim.params import SimParams

    params = params or SimParams()
    return {factor: params.with_noise_scale(factor) if factor != 1.0 else replace(params)
            for factor in factors}


def hand_session(estimators: dict, seconds: float = 4.0, fps: float = 30.0, tone: int = 3, seed: int = 0,
                 motion=None, params=None, calibrate: bool = True) -> dict:
    """A simulated hand that opens and closes, seen by the left RGB camera, through hand-pose estimators.

    Every estimator sees the same rendered windows (thesis 5.2.2, 6.5): the window
    around the projected wrist marker, sized by its distance. With ``calibrate``,
    adaptive estimators first learn the skin from a calibration pose (the open
    hand held upright at the start position; :func:`vreelab.handpose.calibration_disc`).

    Parameters
    ----------
    estimators : dict of str -> HandPoseEstimator
    seconds, fps : float
        Duration and frame rate of the sampled frames, s and Hz.
    tone : int
        Monk Skin Tone 1-10.
    seed : int
    motion : vreelab.sim.hand.HandMotion, optional
        Default: the ``hand`` scene's motion.
    params : SimParams, optional

    Returns
    -------
    dict
        ``t`` (N,) s; ``truth``: ``opening_width_px``, ``openness``, ``palm_radius_px`` (N,);
        per estimator name: ``opening_width_px``, ``openness``, ``confidence``, ``fingertips``
        (count), ``found`` (bool), ``iou`` (segmentation against the truth mask) (N,).
    """
    from dataclasses import replace as _replace

    from ..hand import calibration_disc, hand_window
    from ..sim.hand import HandMotion, HandRenderer
    from ..sim.params import SimParams
    from ..sim.wall import build_cameras

    params = params or SimParams()
    if not 1 <= int(tone) <= len(params.hand.skin_tones_srgb):
        raise ValueError(f"tone: expected a Monk Skin Tone 1-10, got {tone}")
    motion = _replace(motion or HandMotion(), tone=int(tone))
    camera = next(c.camera for c in build_cameras(params, seed) if c.name == "left-rgb")
    renderer = HandRenderer(camera, params, seed)
    if calibrate:
        state = _replace(motion.state(0.0), openness=1.0)
        box, _, _ = hand_window(camera, state.marker_mm)
        image, _ = renderer.render([state], box)
        center, radius = calibration_disc(camera, state.marker_mm, box)
        for estimator in estimators.values():
            if estimator.adaptive:
                estimator.calibrate(image, center, radius)
    times = np.arange(round(seconds * fps)) / fps
    truth = {k: np.full(len(times), np.nan) for k in ("opening_width_px", "openness", "palm_radius_px")}
    keys = ("opening_width_px", "openness", "confidence", "fingertips", "iou")
    out = {name: {k: np.full(len(times), np.nan) for k in keys} for name in estimators}
    for name in estimators:
        out[name]["found"] = np.zeros(len(times), bool)
    for i, t in enumerate(times):
        state = motion.state(float(t))
        box, marker_px, palm_px = hand_window(camera, state.marker_mm)
        image, (true,) = renderer.render([state], box)
        truth["opening_width_px"][i] = true.opening_width_px
        truth["openness"][i] = true.openness
        truth["palm_radius_px"][i] = true.palm_radius_px
        for name, estimator in estimators.items():
            pose = estimator.update(image, marker_px, expected_palm_radius_px=palm_px)
            row = out[name]
            row["found"][i] = pose.found
            row["confidence"][i] = pose.confidence
            row["fingertips"][i] = len(pose.fingertips)
            row["opening_width_px"][i] = pose.opening_width_px
            row["openness"][i] = pose.openness
            found = pose.mask > 0 if pose.found else np.zeros_like(true.mask)
            row["iou"][i] = np.sum(found & true.mask) / max(1, np.sum(found | true.mask))
    return {"t": times, "truth": truth, **out}


def skin_tone_study(tones=range(1, 11), seconds: float = 4.0, fps: float = 6.0, seed: int = 0) -> list[dict]:
    """Segmentation IoU and opening-width error per Monk Skin Tone: fixed thresholds against
    the self-calibrating skin model, on the same frames (thesis 6.5, Ch. 7).

    Returns
    -------
    list of dict
        One row per tone and method: ``tone``, ``method`` (``"fixed"``, ``"self-calibrating"``),
        ``iou_median``, ``iou_p10``, ``found_fraction``, ``width_error_px_median`` (median absolute
        error where found), ``width_error_px_p90``, ``frames``.
    """
    from ..hand import HandPoseEstimator

    rows = []
    for tone in tones:
        estimators = {"fixed": HandPoseEstimator(adaptive=False),
                      "self-calibrating": HandPoseEstimator(adaptive=True)}
        run = hand_session(estimators, seconds=seconds, fps=fps, tone=tone, seed=seed)
        for name in estimators:
            r, nan = run[name], float("nan")
            error = np.abs(r["opening_width_px"] - run["truth"]["opening_width_px"])[r["found"]]
            rows.append({"tone": int(tone), "method": name, "frames": len(run["t"]),
                         "iou_median": float(np.median(r["iou"])),
                         "iou_p10": float(np.percentile(r["iou"], 10)),
                         "found_fraction": float(np.mean(r["found"])),
                         "width_error_px_median": float(np.median(error)) if len(error) else nan,
                         "width_error_px_p90": float(np.percentile(error, 90)) if len(error) else nan})
    return rows


# ---------------------------------------------------------------- orientation (thesis 6.2.3)
#: Orientation methods compared on BROAD: our filter, the thesis' Mahony started from the
#: first sample and from the identity (Adafruit's start), and the ``vqf`` package (9-D, defaults).
ORIENTATION_METHODS = ("ours", "mahony", "mahony-identity", "vqf")


def estimate_orientations(gyr, acc, mag, dt, methods=ORIENTATION_METHODS, dtype: str = "float64") -> dict:
    """Orientation estimates of each method over the same samples.

    Parameters
    ----------
    gyr, acc, mag : array_like of shape (N, 3), rad/s, m/s^2, uT
    dt : float, s (one sample period; ``vqf`` needs a fixed one)
    methods : names from :data:`ORIENTATION_METHODS`
    dtype : arithmetic of our filter and Mahony ("float64" or "float32")

    Returns
    -------
    dict of name -> ndarray of shape (N, 4), w x y z, sensor to ENU.
    """
    from ..inertial import MahonyFilter, MahonyParameters, OrientationFilter

    out = {}
    for name in methods:
        if name == "ours":
            out[name] = OrientationFilter(dtype=dtype).update_batch(gyr, acc, mag, dt)
        elif name == "mahony":
            mahony = MahonyFilter(MahonyParameters(start="first-sample"), dtype)
            out[name] = mahony.update_batch(gyr, acc, mag, dt)
        elif name == "mahony-identity":
            out[name] = MahonyFilter(MahonyParameters(), dtype).update_batch(gyr, acc, mag, dt)
        elif name == "vqf":
            from vqf import VQF  # the published reference (pinned in requirements.txt)

            def contiguous(a):
                return np.ascontiguousarray(a, dtype=float)

            batch = VQF(float(dt)).updateBatch(contiguous(gyr), contiguous(acc), contiguous(mag))
            out[name] = batch["quat9D"]
        else:
            raise ValueError(f"methods: unknown method {name!r} (known: {', '.join(ORIENTATION_METHODS)})")
    return out


def broad_rest_segments(movement, rate_hz: float, skip_start_s: float = 5.0, trim_s: float = 1.0,
                        min_s: float = 5.0) -> list:
    """BROAD's rest segments for the jitter figure: the runs where ``movement`` is false.

    Each run loses ``trim_s`` at both ends (the mask's edges), the first
    ``skip_start_s`` of the trial are left out (the filters' start), and what
    is shorter than ``min_s`` is dropped.

    Returns
    -------
    list of (start, stop) sample indices.
    """
    still = ~np.asarray(movement, bool)
    edges = np.diff(np.r_[0, still.astype(int), 0])
    trim, first, shortest = (round(v * rate_hz) for v in (trim_s, skip_start_s, min_s))
    segments = []
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        start, stop = max(start + trim, first), stop - trim
        if stop - start >= shortest:
            segments.append((int(start), int(stop)))
    return segments


def broad_figures(trial: dict, estimate, onset_s: float = 5.0) -> dict:
    """BROAD's metric and the rest jitter of one estimate of one trial.

    Parameters
    ----------
    trial : dict of :func:`vreelab.datasets.load_broad_trial`
    estimate : ndarray of shape (N, 4), w x y z, sensor to ENU
    onset_s : the window after each start of movement for ``onset_deg``

    Returns
    -------
    dict
        ``total_deg``, ``heading_deg``, ``inclination_deg`` (RMS over the moving samples
        with a reference, Laidig et al. 2021), ``onset_deg`` (RMS total error over the
        first ``onset_s`` of each movement phase: how quickly a filter follows motion out
        of rest), ``jitter_deg`` (3,) (per-axis jitter, the mean over the rest segments of
        :func:`broad_rest_segments`), ``rest_error_deg`` (RMS total error over those rest
        segments: the accuracy that a smoother rest can cost), ``rest_segments``.
    """
    from ..inertial import orientation_errors, rest_jitter

    index = trial["truth_index"]
    truth = trial["truth"]
    moving = trial["movement"][index] & np.all(np.isfinite(truth), axis=1)
    errors = [np.degrees(e) for e in orientation_errors(estimate[index[moving]], truth[moving])]
    rms = [float(np.sqrt(np.mean(e**2))) for e in errors]
    rate = trial["rate_hz"]
    starts = np.flatnonzero(np.diff(trial["movement"].astype(int)) == 1) + 1
    near = np.zeros(len(trial["movement"]), bool)
    for start in starts:
        near[start:start + round(onset_s * rate)] = True
    onset = near[index] & moving
    total_onset = np.degrees(orientation_errors(estimate[index[onset]], truth[onset])[0])
    segments = broad_rest_segments(trial["movement"], rate)
    jitter = np.mean([np.degrees(rest_jitter(estimate[a:b])) for a, b in segments], axis=0)
    resting = np.zeros(len(trial["movement"]), bool)
    for a, b in segments:
        resting[a:b] = True
    rest = resting[index] & np.all(np.isfinite(truth), axis=1)
    rest_error = np.degrees(orientation_errors(estimate[index[rest]], truth[rest])[0])
    return {"total_deg": rms[0], "heading_deg": rms[1], "inclination_deg": rms[2],
            "onset_deg": float(np.sqrt(np.mean(total_onset**2))) if len(total_onset) else float("nan"),
            "rest_error_deg": float(np.sqrt(np.mean(rest_error**2))) if len(rest_error) else float("nan"),
            "jitter_deg": jitter, "rest_segments": len(segments)}


def broad_table(trials, methods=ORIENTATION_METHODS, dtype: str = "float64"):
    """The BROAD table: one row per trial and method, and the mean over the trials.

    Parameters
    ----------
    trials : iterable of dicts of :func:`vreelab.datasets.load_broad_trial`

    Returns
    -------
    pandas.DataFrame with columns ``trial``, ``method``, ``total_deg``, ``heading_deg``,
    ``inclination_deg``, ``onset_deg``, ``rest_error_deg``, ``jitter_x_deg``, ``jitter_y_deg``,
    ``jitter_z_deg``, ``ratio_to_vqf`` (total error over VQF's on the same trial; NaN without ``vqf``).
    """
    import pandas as pd

    rows = []
    for trial in trials:
        estimates = estimate_orientations(trial["gyr"], trial["acc"], trial["mag"], 1.0 / trial["rate_hz"],
                                          methods, dtype)
        for name, q in estimates.items():
            figures = broad_figures(trial, q)
            jitter = figures.pop("jitter_deg")
            figures.pop("rest_segments")
            rows.append({"trial": trial["name"], "method": name, **figures,
                         "jitter_x_deg": jitter[0], "jitter_y_deg": jitter[1], "jitter_z_deg": jitter[2]})
    table = pd.DataFrame(rows)
    mean = table.groupby("method", sort=False).mean(numeric_only=True).reset_index()
    mean.insert(0, "trial", "mean")
    table = pd.concat([table, mean], ignore_index=True)
    if "vqf" in set(table["method"]):
        reference = table[table["method"] == "vqf"].set_index("trial")["total_deg"]
        table["ratio_to_vqf"] = table["total_deg"] / table["trial"].map(reference)
    else:
        table["ratio_to_vqf"] = np.nan
    return table


def orientation_on_scene(scene: str, seconds: float, seed: int = 0, model=None, disturbances=(),
                         noise_scale: float = 1.0) -> dict:
    """Our filter and the thesis' Mahony filter on one simulated IMU scene, with the truth.

    Parameters
    ----------
    scene : ``resting-tracker`` or ``rotating-tracker`` (:data:`vreelab.sim.imu.IMU_SCENES`)
    model : vreelab.sim.params.ImuModel or None (the default model)
    noise_scale : the noise densities scaled (the design's half/double-noise check)

    Returns
    -------
    dict: ``t`` (N,), ``truth`` (N, 4), ``ours``, ``mahony`` (N, 4) sensor to ENU, ``recording``.
    """
    from ..sim.imu import imu_scene
    from ..sim.params import ImuModel

    model = (model or ImuModel()).scaled(noise_scale)
    rec = imu_scene(scene, seconds, model, seed=seed, disturbances=disturbances)[0]
    estimates = estimate_orientations(rec.gyr, rec.acc, rec.mag, 1.0 / model.rate_hz, ("ours", "mahony"))
    return {"t": rec.t, "truth": rec.truth, **estimates, "recording": rec}


def orientation_figures(run: dict, after_s: float = 0.0) -> dict:
    """Per method of :func:`orientation_on_scene`: jitter (3,) deg and RMS error against truth, deg,
    over the samples after ``after_s``."""
    from ..inertial import orientation_errors, rest_jitter

    keep = run["t"] >= after_s
    out = {}
    for name in ("ours", "mahony"):
        q = run[name][keep]
        total, heading, inclination = (np.degrees(np.sqrt(np.mean(e**2)))
                                       for e in orientation_errors(q, run["truth"][keep]))
        out[name] = {"jitter_deg": np.degrees(rest_jitter(q)), "error_deg": float(total),
                     "heading_deg": float(heading), "inclination_deg": float(inclination)}
    return out
