"""Extrinsic calibration: each camera's pose in the world frame from one view of the wall board
(thesis 5.2.1 "Extrinsic Camera Calibration").

The world frame is the wall board's (:class:`~vreelab.calibration.WallBoard`): origin at
its upper-left inner corner, x to the right, y up, z out of the wall towards the cameras.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera, reprojection_errors
from .boards import BoardView, WallBoard, detect_wall_board


@dataclass(frozen=True, eq=False)
class ExtrinsicCalibration:
    """Result of :func:`calibrate_extrinsics`.

    Attributes
    ----------
    camera : Camera
        The input camera with ``R``, ``t`` in the world frame.
    reprojection_error_px : float
        Mean pixel distance of the board's corners.
    view : BoardView
        The detected corners (``object_points`` in world mm).
    """

    camera: Camera
    reprojection_error_px: float
    view: BoardView


def calibrate_extrinsics(camera: Camera, image: np.ndarray, board: WallBoard | None = None,
                         *, image_name: str = "image") -> ExtrinsicCalibration:
    """Pose of a camera in the world frame from one view of the wall board (thesis 5.2.1).

    Parameters
    ----------
    camera : Camera
        Intrinsically calibrated.
    image : ndarray (H, W) or (H, W, 3), uint8
        One image of the ChArUco wall board.
    board : WallBoard, optional
        Default :class:`WallBoard`.
    image_name : str
        Used in the error message.

    Raises
    ------
    ValueError
        When the board is not found (fewer than 6 corners) in the image.
    """
    board = board or WallBoard()
    if image.shape[1] != camera.image_size[0] or image.shape[0] != camera.image_size[1]:
        raise ValueError(
            f"{image_name}: image is {image.shape[1]}x{image.shape[0]}, camera {camera.name!r} "
            f"is calibrated for {camera.image_size[0]}x{camera.image_size[1]}"
        )
    view = detect_wall_board(image, board, camera)
    if view is None:
        raise ValueError(f"{image_name}: wall board not found (fewer than 6 ChArUco corners)")
    view = BoardView(image_name, view.image_points, view.object_points, view.ids)
    ok, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, camera.K, camera.dist,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError(f"{image_name}: no camera pose fits the detected board corners")
    rvec, tvec = cv2.solvePnPRefineLM(view.object_points, view.image_points, camera.K,
                                      camera.dist, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    posed = camera.with_pose(R, np.ravel(tvec))
    error = float(np.mean(reprojection_errors(posed, view.object_points, view.image_points)))
    return ExtrinsicCalibration(camera=posed, reprojection_error_px=error, view=view)
