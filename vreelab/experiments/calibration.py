"""The intrinsic and stereo calibration experiment (thesis 5.1.1, Fig. 5.7, 5.8) on OpenCV's
9x6 stereo sample set (``data/calibration/opencv-9x6-stereo``).

The set's images, their detected boards, OpenCV's own calibration of its left camera
(``left_intrinsics.yml``, the reference) and the rows of the comparison tables; the
calibrations themselves are :mod:`vreelab.calibration`'s.
"""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

from ..calibration import OPENCV_SUBPIX_WINDOW, Checkerboard, detect_checkerboard_views
from ..datasets import data_path
from ..sources.images import read_gray

#: The set's board: 9 x 6 inner corners, the square size recorded with the set (its physical
#: size is undocumented; the baseline scales with it).
SAMPLE_BOARD = Checkerboard(9, 6, 25.0)
SAMPLE_IMAGE_SIZE = (640, 480)
#: A stricter threshold than the thesis' 1 px: the one at which this set's outlier goes.
STRICT_MAX_VIEW_ERROR_PX = 0.5


def sample_folder():
    """The folder of the sample set."""
    return data_path("calibration", "opencv-9x6-stereo")


def sample_images(side: str) -> tuple[list, list]:
    """The set's images of one camera (``"left"`` or ``"right"``), sorted by name.

    Returns
    -------
    names : list of str
        File names (``left01.jpg``, ...); the pairs match by their number.
    images : list of ndarray of shape (480, 640), uint8
    """
    if side not in ("left", "right"):
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
    paths = sorted(sample_folder().glob(f"{side}*.jpg"))
    return [p.name for p in paths], [read_gray(p) for p in paths]


def sample_views(side: str, subpix_window=OPENCV_SUBPIX_WINDOW) -> list:
    """The boards detected in the set's images of one camera (:func:`sample_images`).

    Returns
    -------
    list of vreelab.calibration.BoardView
    """
    names, images = sample_images(side)
    return detect_checkerboard_views(images, SAMPLE_BOARD, names, subpix_window=subpix_window)


def read_reference(path=None) -> dict:
    """OpenCV's calibration of the set's left camera (``left_intrinsics.yml``).

    Returns
    -------
    dict
        ``K`` (3, 3) px, ``rms`` px, ``per_view`` (per-view RMS errors, px, in the order of
        its image list: left01 ... left14) and ``flags`` (OpenCV's calibration flags).
    """
    path = path or sample_folder() / "left_intrinsics.yml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    reference = {
        "K": storage.getNode("camera_matrix").mat(),
        "rms": storage.getNode("avg_reprojection_error").real(),
        "per_view": storage.getNode("per_view_reprojection_errors").mat().ravel(),
        "flags": int(storage.getNode("flags").real()),
    }
    storage.release()
    return reference


def corner_order(views, board: Checkerboard = SAMPLE_BOARD) -> pd.DataFrame:
    """Where each view's corner 0 lies and which way its first row runs (``findChessboardCorners``
    has no fixed origin on a plain checkerboard).

    Returns
    -------
    pandas.DataFrame
        Indexed by view name: ``corner 0`` (``top-left``, ...) and ``first row runs``
        (``across`` or ``down/up``), in the image.
    """
    rows = {}
    for view in views:
        first, centre = view.image_points[0], view.image_points.mean(axis=0)
        step = view.image_points[board.columns - 1] - first
        rows[view.name] = {
            "corner 0": ("top" if first[1] < centre[1] else "bottom") + "-"
            + ("left" if first[0] < centre[0] else "right"),
            "first row runs": "across" if abs(step[0]) > abs(step[1]) else "down/up",
        }
    return pd.DataFrame(rows).T


def intrinsics_row(K, rms: float) -> dict:
    """A camera matrix as a table row: ``fx``, ``fy``, ``cx``, ``cy`` and ``rms``, px."""
    return {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "rms": rms}


def stereo_row(result) -> dict:
    """A :class:`vreelab.calibration.StereoCalibration` as a table row: the views dropped per
    camera, the pairs used, the RMS error (px), the baseline (mm) and ``T`` (mm)."""
    return {
        "dropped left": ", ".join(result.left.dropped) or "-",
        "dropped right": ", ".join(result.right.dropped) or "-",
        "pairs": result.pairs,
        "rms (px)": round(result.rms, 4),
        "baseline (mm)": round(result.baseline_mm, 2),
        "T (mm)": np.array2string(result.T, precision=2),
    }
