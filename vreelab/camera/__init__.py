"""The cameras: model, triangulation, sensor timing and the camera file (thesis 3.1.2, 4.3.3, 5.2.1).

* :mod:`~vreelab.camera.model`: the OpenCV pinhole camera with lens distortion, projection
  and its Jacobian, undistortion, reprojection errors, the rotation helpers;
* :mod:`~vreelab.camera.triangulation`: a marker from any two or more cameras, and the
  covariance of the result;
* :mod:`~vreelab.camera.timing`: when each pixel of a frame was exposed (rolling shutter,
  clock offset);
* :mod:`~vreelab.camera.files`: the camera file (JSON) and the mask PNGs next to it, the one
  file format inside an algorithm package.
"""

from .files import (
    CAMERA_FILE_VERSION,
    cameras_from_dict,
    cameras_to_dict,
    decode_image_file,
    load_cameras,
    load_mask,
    mask_for_camera,
    save_cameras,
    save_mask,
)
from .model import (
    Camera,
    distort_normalized,
    look_at,
    project_points,
    project_points_jacobian,
    reprojection_errors,
    rotation_angle,
    undistort_points,
    world_to_camera,
)
from .timing import (
    READOUTS,
    TIMING_FIELDS,
    SensorTiming,
    exposure_start,
    exposure_time,
    frame_time,
    timing_from_dict,
)
from .triangulation import Triangulation, triangulate_points, triangulation_covariance

__all__ = [
    "CAMERA_FILE_VERSION",
    "READOUTS",
    "TIMING_FIELDS",
    "Camera",
    "SensorTiming",
    "Triangulation",
    "cameras_from_dict",
    "cameras_to_dict",
    "decode_image_file",
    "distort_normalized",
    "exposure_start",
    "exposure_time",
    "frame_time",
    "load_cameras",
    "load_mask",
    "look_at",
    "mask_for_camera",
    "project_points",
    "project_points_jacobian",
    "reprojection_errors",
    "rotation_angle",
    "save_cameras",
    "save_mask",
    "timing_from_dict",
    "triangulate_points",
    "triangulation_covariance",
    "undistort_points",
    "world_to_camera",
]
