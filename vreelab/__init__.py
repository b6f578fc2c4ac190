"""vreelab: a research toolkit for low-cost hybrid motion capture on a VR climbing wall.

Modules follow the thesis' pipeline (Fig. 4.4): ``geometry`` (camera model,
triangulation, camera files), ``calibration`` (boards, Zhang intrinsics,
stereo/rig poses, wall-board extrinsics), ``sources`` (frames from files),
``sim`` (the simulated wall), ``plots`` (figures shared by notebooks and
evaluation scripts) and ``cli``.
"""

from .calibration import (
    BoardView,
    Checkerboard,
    WallBoard,
    calibrate_extrinsics,
    calibrate_intrinsics,
    calibrate_rig,
    calibrate_stereo,
    detect_checkerboard,
    detect_checkerboard_views,
    detect_wall_board,
)
from .geometry import (
    Camera,
    load_cameras,
    look_at,
    project_points,
    reprojection_errors,
    save_cameras,
    triangulate_points,
    undistort_points,
)

__version__ = "0.1.0"

__all__ = [
    "BoardView",
    "Camera",
    "Checkerboard",
    "WallBoard",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "calibrate_rig",
    "calibrate_stereo",
    "detect_checkerboard",
    "detect_checkerboard_views",
    "detect_wall_board",
    "load_cameras",
    "look_at",
    "project_points",
    "reprojection_errors",
    "save_cameras",
    "triangulate_points",
    "undistort_points",
]
