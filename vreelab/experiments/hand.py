"""The hand-pose experiments (thesis 5.2.2, 6.5; Ch. 7 on skin tones).

* a simulated hand that opens and closes, seen through hand-pose estimators, against the
  renderer's truth (:func:`hand_session`, :func:`hand_session_table`);
* the same per Monk Skin Tone, fixed thresholds against the self-calibrating skin model
  (:func:`skin_tone_study`);
* the labelled real photos of ``data/hands`` (:func:`photo_study`);
* window estimators side by side (the colour pipeline, the learned backend) on simulated windows
  with confusers beside or behind the hand, per skin tone (:func:`confuser_study`), and on the
  photos (:func:`photo_backends`, :func:`photo_backend_summary`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from ..datasets import hand_photos, photo_window
from ..hand import (
    HandPoseEstimator,
    SkinThresholds,
    calibration_disc,
    cut_window,
    estimate_hand_pose,
    estimate_window_pose,
    hand_window,
)
from ..sim.hand import CONFUSERS, HandMotion, HandRenderer
from ..sim.params import SimParameters
from ..sim.wall import build_cameras
from ..sources.images import read_image


def hand_session(estimators: dict, seconds: float = 4.0, fps: float = 30.0, tone: int = 3, seed: int = 0,
                 motion=None, params=None, calibrate: bool = True) -> dict:
    """A simulated hand that opens and closes, seen by the left RGB camera, through hand-pose estimators.

    Every estimator sees the same rendered windows (thesis 5.2.2, 6.5): the window
    around the projected wrist marker, sized by its distance. With ``calibrate``,
    adaptive estimators first learn the skin from a calibration pose (the open
    hand held upright at the start position; :func:`vreelab.hand.calibration_disc`).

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
    params : SimParameters, optional

    Returns
    -------
    dict
        ``t`` (N,) s; ``truth``: ``opening_width_px``, ``openness``, ``palm_radius_px`` (N,);
        per estimator name: ``opening_width_px``, ``openness``, ``confidence``, ``fingertips``
        (count), ``found`` (bool), ``iou`` (segmentation against the truth mask; NaN for a backend
        that gives no segment) (N,).
    """
    params = params or SimParameters()
    if not 1 <= int(tone) <= len(params.hand.skin_tones_srgb):
        raise ValueError(f"tone: expected a Monk Skin Tone 1-10, got {tone}")
    motion = replace(motion or HandMotion(), tone=int(tone))
    camera = next(c.camera for c in build_cameras(params, seed) if c.name == "left-rgb")
    renderer = HandRenderer(camera, params, seed)
    if calibrate:
        window = calibration_window(camera, renderer, motion)
        for estimator in estimators.values():
            if estimator.adaptive:
                estimator.calibrate(window["image"], window["center"], window["radius"])
    times = np.arange(round(seconds * fps)) / fps
    truth = {k: np.full(len(times), np.nan) for k in ("opening_width_px", "openness", "palm_radius_px")}
    keys = ("opening_width_px", "openness", "confidence", "fingertips", "iou")
    out = {name: {k: np.full(len(times), np.nan) for k in keys} for name in estimators}
    for name in estimators:
        out[name]["found"] = np.zeros(len(times), bool)
    for i, window in enumerate(_windows(camera, renderer, motion, [float(t) for t in times])):
        image, true = window["image"], window["truth"]
        truth["opening_width_px"][i] = true.opening_width_px
        truth["openness"][i] = true.openness
        truth["palm_radius_px"][i] = true.palm_radius_px
        for name, estimator in estimators.items():
            pose = estimator.update(image, window["marker_px"], expected_palm_radius_px=window["palm_px"])
            row = out[name]
            row["found"][i] = pose.found
            row["confidence"][i] = pose.confidence
            row["fingertips"][i] = len(pose.fingertips)
            row["opening_width_px"][i] = pose.opening_width_px
            row["openness"][i] = pose.openness
            if pose.found and pose.mask is None:
                continue  # a backend without a segment (the learned one): no IoU
            found = pose.mask > 0 if pose.found else np.zeros_like(true.mask)
            row["iou"][i] = np.sum(found & true.mask) / max(1, np.sum(found | true.mask))
    return {"t": times, "truth": truth, **out}


def calibration_window(camera, renderer, motion) -> dict:
    """The calibration pose's window (thesis 5.2.2): the open hand held upright at the motion's start
    position, as the renderer draws it, and the disc on its palm an adaptive estimator learns the
    skin from (:func:`vreelab.hand.calibration_disc`); ``camera``, ``renderer`` and ``motion`` as
    for :func:`hand_windows`.

    Returns
    -------
    dict
        ``state`` (the hand's), ``box`` (the window, px), ``image`` (the window, BGR uint8),
        ``truth`` (the renderer's truth of the hand), ``center`` (2,) and ``radius`` of the disc,
        px in the window.
    """
    state = replace(motion.at(0.0), openness=1.0)
    box, _, _ = hand_window(camera, state.marker_mm)
    image, (truth,) = renderer.render([state], box)
    center, radius = calibration_disc(camera, state.marker_mm, box)
    return {"state": state, "box": box, "image": image, "truth": truth, "center": center, "radius": radius}


def hand_windows(camera, renderer, motion, times, margin_px: int = 0) -> list[dict]:
    """The window around the projected wrist marker (thesis 5.2.2) at each time, as the renderer
    draws it, one after the other (the renderer's noise follows the order of the calls).

    Parameters
    ----------
    camera : Camera
        The RGB camera.
    renderer : vreelab.sim.hand.HandRenderer
    motion : vreelab.sim.hand.HandMotion
    times : sequence of float, s
    margin_px : int
        The image drawn reaches this far beyond the window on every side, px (a camera frame's
        region from which a live worker cuts its own window).

    Returns
    -------
    list of dict
        Per time: ``t``, ``state`` (the hand's), ``box`` (the window, px), ``image`` (the window
        grown by ``margin_px``, BGR uint8), ``origin`` (the image's top-left corner in the camera
        frame, px), ``truth`` (the renderer's truth of the hand), ``marker_px`` (the projected
        marker in the image, px) and ``palm_px`` (the expected palm radius, px).
    """
    return list(_windows(camera, renderer, motion, times, margin_px))


def _windows(camera, renderer, motion, times, margin_px: int = 0):
    """:func:`hand_windows` one at a time."""
    for t in times:
        state = motion.at(t)
        box, marker_px, palm_px = hand_window(camera, state.marker_mm)
        region = (box[0] - margin_px, box[1] - margin_px, box[2] + margin_px, box[3] + margin_px)
        image, (truth,) = renderer.render([state], region)
        yield {"t": t, "state": state, "box": box, "image": image, "origin": region[:2], "truth": truth,
               "marker_px": marker_px + margin_px, "palm_px": palm_px}


def hand_session_table(run: dict, names) -> pd.DataFrame:
    """The figures of a :func:`hand_session` per estimator.

    Parameters
    ----------
    run : result of :func:`hand_session`
    names : sequence of str
        The estimators to report, in order.

    Returns
    -------
    pandas.DataFrame
        Per estimator: ``frames``, ``hand found`` (fraction), the fraction of frames with at
        least three fingertips (all, and those with true openness >= 0.5), the median and 90th
        percentile of the opening-width error where a hand was found (px), and the median
        openness error.
    """
    rows = []
    open_frames = run["truth"]["openness"] >= 0.5
    for name in names:
        r = run[name]
        error = np.abs(r["opening_width_px"] - run["truth"]["opening_width_px"])[r["found"]]
        rows.append({"method": name, "frames": len(run["t"]), "hand found": r["found"].mean(),
                     ">= 3 fingertips (all frames)": np.mean(r["fingertips"] >= 3),
                     ">= 3 fingertips (openness >= 0.5)": np.mean(r["fingertips"][open_frames] >= 3),
                     "width error px (median)": np.median(error),
                     "width error px (90th pct)": np.percentile(error, 90),
                     "openness error (median)":
                         np.nanmedian(np.abs(r["openness"] - run["truth"]["openness"]))})
    return pd.DataFrame(rows)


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


def photo_study(window_px: int = 480) -> tuple[pd.DataFrame, list]:
    """The labelled real hand photos (``data/hands``), each in a fixed window around its box,
    with a skin model learned from the window (:func:`vreelab.hand.estimate_window_pose`, as
    ``handpose --box``) and with the fixed thresholds.

    Parameters
    ----------
    window_px : int
        Side of the square window, px (:func:`vreelab.datasets.photo_window`).

    Returns
    -------
    table : pandas.DataFrame
        Per photo: ``photo``, ``class``, ``fingers``, ``openness (learned skin)``,
        ``fingertips``, ``opening width px``, ``palm radius px`` (learned skin) and
        ``openness (fixed thresholds)``.
    results : list of (photo, window, pose)
        The photo's record, its window (BGR uint8) and the pose with the learned skin.
    """
    rows, results = [], []
    for photo in hand_photos():
        window, valid = cut_window(read_image(photo["path"]), photo_window(photo["box"], window_px))
        learned = estimate_window_pose(window, valid)
        fixed = estimate_hand_pose(window, SkinThresholds(), valid=valid)
        results.append((photo, window, learned))
        rows.append({"photo": photo["path"].name, "class": photo["label"], "fingers": photo["fingers"],
                     "openness (learned skin)": learned.openness, "fingertips": len(learned.fingertips),
                     "opening width px": learned.opening_width_px, "palm radius px": learned.palm_radius_px,
                     "openness (fixed thresholds)": fixed.openness})
    return pd.DataFrame(rows), results


def photo_separation(table: pd.DataFrame) -> list[dict]:
    """Whether openness separates the open from the closed photos of :func:`photo_study`.

    Returns
    -------
    list of dict
        Per openness column: ``column``, the range over the open and over the closed photos,
        ``separated`` (every open photo above every closed one) and ``missing`` (photos without
        a hand), ``photos``.
    """
    rows = []
    for column in ("openness (learned skin)", "openness (fixed thresholds)"):
        o = table.set_index("class")[column]
        rows.append({"column": column, "open_min": o["open"].min(), "open_max": o["open"].max(),
                     "closed_min": o["closed"].min(), "closed_max": o["closed"].max(),
                     "separated": bool(o["open"].min() > o["closed"].max()),
                     "missing": int(o.isna().sum()), "photos": len(o)})
    return rows


def openness_auc(openness, is_open) -> float:
    """Area under the ROC curve of openness as a score of "open" against "closed" (the Mann-Whitney
    statistic, ties counted half); a window without a hand (NaN) scores below every hand.

    Parameters
    ----------
    openness : array_like of shape (N,)
        NaN where no hand was found.
    is_open : array_like of shape (N,), bool
        True for the open windows, False for the closed ones.

    Returns
    -------
    float
        In [0, 1]; NaN without both classes.
    """
    score = np.nan_to_num(np.asarray(openness, float), nan=-1.0)
    is_open = np.asarray(is_open, bool)
    positive, negative = score[is_open], score[~is_open]
    if len(positive) == 0 or len(negative) == 0:
        return float("nan")
    greater = (positive[:, None] > negative[None, :]).sum()
    ties = (positive[:, None] == negative[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(positive) * len(negative)))


#: The simulated classes of :func:`confuser_study`: a hand this open or more is "open", this closed
#: or less "closed" (the photos' partial class, 2-3 fingers, lies between).
OPEN_FROM, CLOSED_UP_TO = 0.7, 0.3


def confuser_windows(kind: str, tone: int, n: int, seed: int = 0, params=None) -> list[dict]:
    """Simulated windows of one hand with a confuser, centred on the hand as ``handpose --box`` gets them.

    The hand of the ``hand`` scene at a random instant and a random openness (half of the windows
    open, at least :data:`OPEN_FROM`, half closed, at most :data:`CLOSED_UP_TO`), a
    :func:`vreelab.sim.hand.confuser_scene` of ``kind`` around it, in the left RGB camera; the window
    is the marker window's size, centred on the hand's true skin (a labelled box's centre).

    Returns
    -------
    list of dict
        ``image`` (BGR uint8), ``truth`` (:class:`vreelab.sim.hand.HandTruth`), ``open`` (bool),
        ``kind``, ``tone``.
    """
    from ..sim.hand import confuser_scene

    if kind not in CONFUSERS:
        raise ValueError(f"kind: expected one of {', '.join(CONFUSERS)}, got {kind!r}")
    params = params or SimParameters()
    camera = next(c.camera for c in build_cameras(params, 0) if c.name == "left-rgb")
    rng = np.random.default_rng([seed, int(tone), CONFUSERS.index(kind)])
    motion = HandMotion(tone=int(tone))
    out = []
    for k in range(n):
        is_open = k % 2 == 0
        openness = rng.uniform(OPEN_FROM, 1.0) if is_open else rng.uniform(0.0, CLOSED_UP_TO)
        state = replace(motion.at(float(rng.uniform(0.0, motion.sway_period_s))), openness=float(openness),
                        velocity_mm_s=np.zeros(3))
        scene_params, confusers, hands = confuser_scene(kind, state, rng, params)
        renderer = HandRenderer(camera, scene_params, int(rng.integers(2 ** 31)), confusers)
        box, _, _ = hand_window(camera, state.marker_mm)
        _, truths = renderer.render(hands, box)
        ys, xs = np.nonzero(truths[0].mask)
        if len(xs):
            half = (box[2] - box[0]) // 2
            cx = box[0] + (xs.min() + xs.max() + 1) // 2
            cy = box[1] + (ys.min() + ys.max() + 1) // 2
            box = (cx - half, cy - half, cx + half, cy + half)
        image, truths = renderer.render(hands, box)
        out.append({"image": image, "truth": truths[0], "open": is_open, "kind": kind, "tone": int(tone)})
    return out


def confuser_study(estimators: dict, tones=(1, 3, 5, 7, 10), kinds=CONFUSERS, n: int = 20,
                   seed: int = 0) -> pd.DataFrame:
    """Openness AUC (open against closed), "no hand" rate and opening-width error per skin tone and
    confuser, of window estimators on the same simulated windows (:func:`confuser_windows`).

    Parameters
    ----------
    estimators : dict of str -> callable
        ``estimate(window_bgr)`` -> HandPose (e.g. :func:`vreelab.hand.estimate_window_pose`, or a
        :class:`vreelab.hand.LearnedHandPose`'s ``estimate``).
    tones : sequence of int
        Monk Skin Tones.
    kinds : sequence of str
        Of :data:`vreelab.sim.hand.CONFUSERS`.
    n : int
        Windows per tone and kind (half open, half closed).

    Returns
    -------
    pandas.DataFrame
        Per method, kind and tone: ``windows``, ``auc``, ``no_hand`` (fraction), ``open_fingertips``
        and ``closed_fingertips`` (median count), ``closed_with_tips`` (fraction of the closed hands
        read with two fingertips or more: false ones on a fist, as a frame's edge joined to it
        gives), ``width_error_px`` (median absolute error where found).
    """
    rows = []
    for kind in kinds:
        for tone in tones:
            windows = confuser_windows(kind, tone, n, seed)
            for name, estimate in estimators.items():
                poses = [estimate(w["image"]) for w in windows]
                is_open = np.array([w["open"] for w in windows])
                found = np.array([p.found for p in poses])
                openness = np.array([p.openness if p.found else np.nan for p in poses])
                tips = np.array([len(p.fingertips) for p in poses])
                error = np.array([abs(p.opening_width_px - w["truth"].opening_width_px)
                                  for p, w in zip(poses, windows, strict=True) if p.found])
                rows.append({"method": name, "kind": kind, "tone": int(tone), "windows": len(windows),
                             "auc": openness_auc(openness, is_open), "no_hand": float(np.mean(~found)),
                             "open_fingertips": float(np.median(tips[is_open])),
                             "closed_fingertips": float(np.median(tips[~is_open])),
                             "closed_with_tips": float(np.mean(tips[~is_open] >= 2)),
                             "width_error_px": float(np.median(error)) if len(error) else float("nan")})
    return pd.DataFrame(rows)


def backend_estimators() -> dict:
    """The hand-pose backends as window estimators ``estimate(window, valid=None)`` -> HandPose:
    ``"colour"`` (:func:`vreelab.hand.estimate_window_pose`) and, when its extra is installed,
    ``"learned"`` (:class:`vreelab.hand.LearnedHandPose`)."""
    from ..hand import LearnedHandPose, estimate_window_pose, learned_available

    estimators = {"colour": lambda window, valid=None: estimate_window_pose(window, valid)}
    if learned_available():
        network = LearnedHandPose()
        estimators["learned"] = lambda window, valid=None: network.estimate(window, valid=valid)
    return estimators


def photo_backends(estimators: dict, window_px: int = 480) -> pd.DataFrame:
    """The labelled photos (``data/hands``) in fixed windows through window estimators side by side.

    Returns
    -------
    pandas.DataFrame
        Per photo and method: ``photo``, ``class``, ``fingers``, ``method``, ``found``, ``openness``,
        ``fingertips``.
    """
    rows = []
    for photo in hand_photos():
        window, valid = cut_window(read_image(photo["path"]), photo_window(photo["box"], window_px))
        for name, estimate in estimators.items():
            pose = estimate(window, valid)
            rows.append({"photo": photo["path"].name, "class": photo["label"], "fingers": photo["fingers"],
                         "method": name, "found": bool(pose.found),
                         "openness": float(pose.openness) if pose.found else float("nan"),
                         "fingertips": len(pose.fingertips)})
    return pd.DataFrame(rows)


def photo_backend_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per method of :func:`photo_backends`: AUC open against closed, "no hand" count, median openness
    per class, the finger-count error (median absolute) and the largest openness of a fist."""
    rows = []
    for name, part in table.groupby("method", sort=False):
        chosen = part[part["class"].isin(["open", "closed"])]
        row = {"method": name, "photos": len(part),
               "auc": openness_auc(chosen["openness"], chosen["class"] == "open"),
               "no_hand": int((~part["found"]).sum()),
               "finger_count_error": float(np.median(np.abs(part["fingertips"] - part["fingers"])))}
        for label in ("closed", "partial", "open"):
            row[f"openness {label}"] = float(part.loc[part["class"] == label, "openness"].median())
        # The most open fist: one fist read open is what a false fingertip costs.
        row["openness closed max"] = float(part.loc[part["class"] == "closed", "openness"].max())
        rows.append(row)
    return pd.DataFrame(rows)
