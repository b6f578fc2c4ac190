"""Camera calibration: boards, intrinsics, rig and stereo poses, wall-board extrinsics
(thesis 3.1.2, 4.3.2, 5.1.1, 5.2.1).

* :mod:`~vreelab.calibration.boards`: the intrinsic checkerboard and the ChArUco wall board
  that defines the world frame, and their detection with sub-pixel corners;
* :mod:`~vreelab.calibration.intrinsics`: Zhang's method with the thesis' removal of views
  with a high mean reprojection error;
* :mod:`~vreelab.calibration.rig`: the relative poses of two or more cameras (the stereo
  calibration of one rig among them);
* :mod:`~vreelab.calibration.extrinsics`: each camera's pose in the world frame from one
  view of the wall board;
* :mod:`~vreelab.calibration.wand`: every camera refined together with an LED wand waved through
  the volume (one bundle adjustment, the wand length fixing the scale), from the LEDs' labelled
  centroids (:func:`~vreelab.calibration.wand_observations`).

Every result is a :class:`vreelab.camera.Camera`, written to the one camera file.
"""

from ._wand_observations import steady_timestamps, wand_observations
from .boards import (
    MAX_SQUARE_MM,
    MIN_BOARD_IMAGE_PX,
    MIN_PATTERN_CORNERS,
    MIN_SQUARE_MM,
    OPENCV_SUBPIX_WINDOW,
    BoardView,
    Checkerboard,
    WallBoard,
    board_to_world,
    check_checkerboard_image,
    check_square_mm,
    corner_spacing,
    detect_checkerboard,
    detect_checkerboard_views,
    detect_wall_board,
)
from .extrinsics import ExtrinsicCalibration, calibrate_extrinsics
from .intrinsics import THESIS_MAX_VIEW_ERROR_PX, CalibrationRound, IntrinsicCalibration, calibrate_intrinsics
from .rig import RigCalibration, StereoCalibration, calibrate_rig, calibrate_stereo
from .wand import WandCalibration, WandObservations, align_cameras, calibrate_wand, fit_rigid_frame

__all__ = [
    "MAX_SQUARE_MM",
    "MIN_BOARD_IMAGE_PX",
    "MIN_PATTERN_CORNERS",
    "MIN_SQUARE_MM",
    "OPENCV_SUBPIX_WINDOW",
    "THESIS_MAX_VIEW_ERROR_PX",
    "BoardView",
    "CalibrationRound",
    "Checkerboard",
    "ExtrinsicCalibration",
    "IntrinsicCalibration",
    "RigCalibration",
    "StereoCalibration",
    "WallBoard",
    "WandCalibration",
    "WandObservations",
    "align_cameras",
    "board_to_world",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "calibrate_rig",
    "calibrate_stereo",
    "calibrate_wand",
    "check_checkerboard_image",
    "check_square_mm",
    "corner_spacing",
    "detect_checkerboard",
    "detect_checkerboard_views",
    "detect_wall_board",
    "fit_rigid_frame",
    "steady_timestamps",
    "wand_observations",
]
