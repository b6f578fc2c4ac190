"""The intrinsic and stereo calibration experiment (thesis 5.1.1, Fig. 5.7, 5.8) on OpenCV's
9x6 stereo sample set (``data/calibration/opencv-9x6-stereo``), and the simulated cameras
calibrated from the simulator's own board images against their truth (thesis 5.1.1, 5.2.1).

The set's images, their detected boards, OpenCV's own calibration of its left camera
(``left_intrinsics.yml``, the reference), the study of the refinement rules
(:func:`calibration_study`) and the rows of the comparison tables; the calibrations
themselves are :mod:`vreelab.calibration`'s.
"""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

from ..calibration import (
    OPENCV_SUBPIX_WINDOW,
    THESIS_MAX_VIEW_ERROR_PX,
    Checkerboard,
    calibrate_extrinsics,
    calibrate_intrinsics,
    calibrate_stereo,
    detect_checkerboard_views,
)
from ..datasets import data_path
from ..sources.images import read_gray
from ..sources.simulator import SimulatedWall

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


def calibration_study(auto_window: bool = True) -> dict:
    """The left camera's intrinsics and the stereo pose of the sample set under the refinement
    rules (thesis 5.1.1 step 5, Fig. 5.8), against OpenCV's reference.

    All views; the thesis' rule (views above :data:`vreelab.calibration.THESIS_MAX_VIEW_ERROR_PX`
    mean error dropped until none is); the strict rule (:data:`STRICT_MAX_VIEW_ERROR_PX`); with
    ``auto_window`` also the corners re-detected with the automatic sub-pixel window
    (``subpix_window="auto"``) under the strict rule.

    Returns
    -------
    dict
        ``reference`` (:func:`read_reference`), ``left``, ``right`` (the boards,
        :func:`sample_views`), ``all_views``, ``thesis_rule``, ``strict_rule`` (the left
        camera's :class:`vreelab.calibration.IntrinsicCalibration`), ``stereo_all``,
        ``stereo_strict`` (:class:`vreelab.calibration.StereoCalibration`), ``fx_rel_pct`` (fx
        of all views against the reference, %), ``pp_diff_px`` (distance of their principal
        points, px); with ``auto_window`` also ``auto_left``, ``auto_right`` (the re-detected
        boards), ``auto_rule`` (left, strict rule) and ``stereo_auto`` (strict rule).
    """
    reference = read_reference()
    left, right = sample_views("left"), sample_views("right")
    if len(reference["per_view"]) != len(left):
        raise ValueError(f"left_intrinsics.yml: {len(reference['per_view'])} per-view errors "
                         f"for {len(left)} left images")
    size = SAMPLE_IMAGE_SIZE
    out = {
        "reference": reference, "left": left, "right": right,
        "all_views": calibrate_intrinsics(left, size, max_view_error=None, name="left"),
        "thesis_rule": calibrate_intrinsics(left, size, max_view_error=THESIS_MAX_VIEW_ERROR_PX,
                                            name="left"),
        "strict_rule": calibrate_intrinsics(left, size, max_view_error=STRICT_MAX_VIEW_ERROR_PX,
                                            name="left"),
        "stereo_all": calibrate_stereo(left, right, size, max_view_error=None),
        "stereo_strict": calibrate_stereo(left, right, size, max_view_error=STRICT_MAX_VIEW_ERROR_PX),
    }
    K, K_ref = out["all_views"].camera.K, reference["K"]
    out["fx_rel_pct"] = 100 * (K[0, 0] - K_ref[0, 0]) / K_ref[0, 0]
    out["pp_diff_px"] = float(np.hypot(K[0, 2] - K_ref[0, 2], K[1, 2] - K_ref[1, 2]))
    if auto_window:
        out["auto_left"] = sample_views("left", subpix_window="auto")
        out["auto_rule"] = calibrate_intrinsics(out["auto_left"], size,
                                                max_view_error=STRICT_MAX_VIEW_ERROR_PX, name="left")
        out["auto_right"] = sample_views("right", subpix_window="auto")
        out["stereo_auto"] = calibrate_stereo(out["auto_left"], out["auto_right"], size,
                                              max_view_error=STRICT_MAX_VIEW_ERROR_PX)
    return out


def simulated_calibration(names, n_poses: int = 20, seed: int = 0) -> dict:
    """Simulated cameras calibrated from the simulator's own board images, against their truth.

    The intrinsic checkerboard held at ``n_poses`` poses in front of each camera (scene
    ``checkerboard``, corners refined with the automatic sub-pixel window), then the pose from
    the ChArUco wall board (scene ``wall-board``), both of ``seed``.

    Parameters
    ----------
    names : sequence of str
        Camera names of the simulated wall.
    n_poses : int
    seed : int

    Returns
    -------
    dict
        ``checkerboard`` (the board), and per camera name: ``truth`` (the true Camera),
        ``images`` (the board images), ``views`` (their boards), ``intrinsics``
        (:class:`vreelab.calibration.IntrinsicCalibration`), ``board_image`` (the wall board),
        ``extrinsics`` (:class:`vreelab.calibration.ExtrinsicCalibration`) and ``figures``:
        ``views used``, ``rms (px)``, ``fx error (%)``, ``fy error (%)``, ``principal point
        error (px)``, ``camera centre error (mm)``, ``wall-board reprojection (px)``.
    """
    boards = SimulatedWall("checkerboard", seconds=n_poses, seed=seed)
    wall_board = SimulatedWall("wall-board", seed=seed)
    out = {"checkerboard": boards.checkerboard}
    for name in names:
        truth = next(c for c in boards.cameras if c.name == name)
        images = [boards.render_frame(name, k).image for k in range(n_poses)]
        views = detect_checkerboard_views(images, boards.checkerboard,
                                          [f"{name}-pose{k}" for k in range(n_poses)], subpix_window="auto")
        intrinsics = calibrate_intrinsics(views, truth.image_size, name=name)
        board_image = wall_board.render_frame(name, 0).image
        extrinsics = calibrate_extrinsics(intrinsics.camera, board_image, wall_board.wall_board)
        K, K_true = intrinsics.camera.K, truth.K
        figures = {
            "views used": len(intrinsics.views),
            "rms (px)": intrinsics.rms,
            "fx error (%)": 100 * (K[0, 0] / K_true[0, 0] - 1),
            "fy error (%)": 100 * (K[1, 1] / K_true[1, 1] - 1),
            "principal point error (px)": float(np.hypot(*(K[:2, 2] - K_true[:2, 2]))),
            "camera centre error (mm)": float(np.linalg.norm(extrinsics.camera.center - truth.center)),
            "wall-board reprojection (px)": extrinsics.reprojection_error_px,
        }
        out[name] = {"truth": truth, "images": images, "views": views, "intrinsics": intrinsics,
                     "board_image": board_image, "extrinsics": extrinsics, "figures": figures}
    return out
