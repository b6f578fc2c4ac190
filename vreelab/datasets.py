"""Where the small real data sets that tests, notebooks and the demo use are found, and their readers.

They ship in the repository's ``data/`` folder (each with its licence and
attribution); ``VREELAB_DATA`` points elsewhere if set.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def data_path(*parts: str) -> Path:
    """Path of a shipped data set or file, e.g. ``data_path("calibration", "opencv-9x6-stereo")``.

    Raises
    ------
    ValueError
        When it does not exist, naming the folder searched.
    """
    root = Path(os.environ.get("VREELAB_DATA", Path(__file__).resolve().parent.parent / "data"))
    path = root.joinpath(*parts)
    if not path.exists():
        raise ValueError(f"{path}: data not found (set VREELAB_DATA to the folder holding it)")
    return path


def luo3cam_cameras(folder=None):
    """The cameras of the real IR set ``ir/luo-3cam`` from its own files, in vreelab's model.

    ``camera-params.json`` holds each camera's ``intrinsic_matrix`` and five
    distortion coefficients, ``camera-poses.json`` the poses in metres with
    ``x_cam = R X + t`` and the world = camera 0; here ``t`` becomes mm. The set's
    ``cameras.json`` is this, written in the camera-file format.

    Returns
    -------
    list of vreelab.camera.Camera
        ``camera_0``, ``camera_1``, ``camera_2``, 640 x 480.
    """
    import json

    from .camera import Camera

    folder = Path(folder) if folder is not None else data_path("ir", "luo-3cam")
    params_path, poses_path = folder / "camera-params.json", folder / "camera-poses.json"
    try:
        params = json.loads(params_path.read_text())
        poses = json.loads(poses_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{folder}: cannot read the set's camera files ({exc})") from None
    if poses.get("units") != "metres":
        raise ValueError(f"{poses_path}: units: expected 'metres', got {poses.get('units')!r}")
    if len(params) != len(poses.get("poses", [])):
        raise ValueError(f"{folder}: camera-params.json and camera-poses.json disagree on the count")
    return [
        Camera(f"camera_{i}", p["intrinsic_matrix"], p["distortion_coef"], (640, 480),
               q["R"], [1000.0 * float(v) for v in q["t"]], rig="luo-3cam")
        for i, (p, q) in enumerate(zip(params, poses["poses"], strict=True))
    ]


#: The labels of the hand photos.
HAND_LABELS = ("open", "partial", "closed")


def hand_photos(folder=None) -> list[dict]:
    """The labelled real hand photos of ``hands`` (``labels.csv``).

    Returns
    -------
    list of dict
        Per photo: ``path`` (Path), ``label`` (``"open"``, ``"partial"``, ``"closed"``),
        ``fingers`` (int), ``box`` (xmin, ymin, xmax, ymax) px of the labelled hand.
    """
    import csv

    folder = Path(folder) if folder is not None else data_path("hands")
    labels = folder / "labels.csv"
    photos = []
    try:
        with labels.open(newline="") as file:
            for line, row in enumerate(csv.DictReader(file), start=2):
                # A short row leaves None in its missing fields (TypeError in int()).
                path, label = row["path"], row["label"]
                if not path or not path.strip():
                    raise ValueError(f"line {line}: empty path")
                if label not in HAND_LABELS:
                    raise ValueError(f"line {line}: label {label!r} is not one of {', '.join(HAND_LABELS)}")
                photos.append({"path": folder / path, "label": label, "fingers": int(row["fingers"]),
                               "box": tuple(int(row[k]) for k in ("xmin", "ymin", "xmax", "ymax"))})
    except (OSError, KeyError, ValueError, TypeError, csv.Error) as exc:
        raise ValueError(f"{labels}: cannot read the hand labels ({exc})") from None
    return photos


def photo_window(box, side_px: int = 480) -> tuple[int, int, int, int]:
    """A fixed-size square window centred on a labelled box (xmin, ymin, xmax, ymax), px.

    The thesis' window around a marker does not know the hand's extent; the labelled
    box does (open hands have larger boxes), so the window keeps only its centre.
    """
    if isinstance(side_px, bool) or not isinstance(side_px, (int, np.integer)) or side_px <= 0 \
            or side_px % 2:
        raise ValueError(f"side_px: expected a positive even whole number, got {side_px!r}")
    cx, cy = (box[0] + box[2]) // 2, (box[1] + box[3]) // 2
    half = side_px // 2
    return cx - half, cy - half, cx + half, cy + half


#: The BROAD trials shipped in ``data/imu/broad`` (Laidig et al., Data 6(7), 2021; CC BY 4.0).
BROAD_TRIALS = ("01_undisturbed_slow_rotation_A", "06_undisturbed_fast_rotation_A",
                "15_undisturbed_fast_translation_A", "28_disturbed_stationary_magnet_A")


def load_broad_trial(source) -> dict:
    """One BROAD trial, from the compact ``.npz`` shipped in ``data/imu/broad`` or an original ``.mat``.

    Parameters
    ----------
    source : str or path
        A trial name of :data:`BROAD_TRIALS` (the shipped file), or the path of a
        ``.npz`` written by ``evaluation/convert_broad.py`` or of BROAD's own ``.mat``.

    Returns
    -------
    dict
        ``name``; ``gyr`` (N, 3) rad/s, ``acc`` (N, 3) m/s^2, ``mag`` (N, 3) uT (float64);
        ``rate_hz``; ``movement`` (N,) bool; ``truth_index`` (M,) the samples that have a
        reference and ``truth`` (M, 4) its orientation, w x y z, sensor to ENU (NaN where
        the optical markers were lost). The shipped files keep every 4th reference sample
        (M = ceil(N / 4)); a ``.mat`` keeps all (M = N).
    """
    path = Path(source)
    if path.suffix not in (".npz", ".mat"):
        path = data_path("imu", "broad", f"{source}.npz")
    if not path.exists():
        raise ValueError(f"{path}: BROAD trial not found")
    try:
        if path.suffix == ".mat":
            from scipy.io import loadmat

            raw = loadmat(path)
            out = {"gyr": raw["imu_gyr"], "acc": raw["imu_acc"], "mag": raw["imu_mag"],
                   "rate_hz": float(raw["sampling_rate"].item()),
                   "movement": raw["movement"].ravel().astype(bool), "truth": raw["opt_quat"]}
            out["truth_index"] = np.arange(len(out["gyr"]))
        else:
            with np.load(path) as raw:
                n = int(raw["n"])
                out = {"gyr": raw["gyr"], "acc": raw["acc"], "mag": raw["mag"],
                       "rate_hz": float(raw["rate_hz"]),
                       "movement": np.unpackbits(raw["movement"], count=n).astype(bool),
                       "truth": raw["truth"], "truth_index": raw["truth_index"]}
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a BROAD trial ({exc})") from None
    for key in ("gyr", "acc", "mag", "truth"):
        out[key] = np.asarray(out[key], float)
    if out["gyr"].ndim != 2 or out["gyr"].shape[1] != 3 or out["acc"].shape != out["gyr"].shape \
            or out["mag"].shape != out["gyr"].shape or len(out["movement"]) != len(out["gyr"]):
        raise ValueError(f"{path}: gyr, acc, mag and movement disagree in shape")
    out["name"] = path.stem
    return out
