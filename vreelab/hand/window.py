"""The hand window: where the hand is in the RGB image (thesis 4.4, 5.2.2 "Window Selection").

The 3-D hand marker of the optical tracker is projected into the RGB camera and a square
window, whose side follows the hand's distance, is cut around it (:func:`hand_window`,
:func:`cut_window`); the thesis' circular mask, the window's inscribed circle, keeps an
arm that runs through a corner of the window out (:func:`circular_mask`).
:func:`calibration_disc` is where the palm is during the calibration pose.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from ..camera import Camera, project_points, world_to_camera
from .parameters import HandPoseParameters


def hand_window(camera: Camera, marker_mm, params: HandPoseParameters | None = None):
    """The square window around the projected hand marker, sized by the hand's distance.

    Parameters
    ----------
    camera : Camera
        The RGB camera (with pose), same world frame as the IR cameras.
    marker_mm : array_like of shape (3,)
        Hand marker, mm, world.
    params : HandPoseParameters, optional

    Returns
    -------
    box : tuple of int
        (xmin, ymin, xmax, ymax), px, xmax/ymax exclusive; may reach outside the image.
    marker_px : ndarray of shape (2,)
        The marker in window coordinates, px.
    expected_palm_radius_px : float
        The palm radius a hand at that distance has, px.
    """
    params = params or HandPoseParameters()
    marker = np.asarray(marker_mm, float).reshape(1, 3)
    if not np.all(np.isfinite(marker)):
        raise ValueError(f"marker_mm: expected finite coordinates, got {marker.ravel().tolist()}")
    depth = float(world_to_camera(camera, marker)[0, 2])
    if not np.isfinite(depth) or depth <= 0:
        raise ValueError(f"marker_mm: the marker is not in front of camera {camera.name!r}")
    uv = project_points(camera, marker)[0]
    f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    # At least 8 px: the window then meets the estimator's 16 px minimum.
    half = max(8, round(f * params.window_radius_mm / depth))
    cx, cy = round(uv[0]), round(uv[1])
    box = (cx - half, cy - half, cx + half, cy + half)
    return box, uv - np.array([box[0], box[1]], float), f * params.palm_radius_mm / depth


def calibration_disc(camera: Camera, marker_mm, box, params: HandPoseParameters | None = None):
    """Where the palm is in a window during the calibration pose: centre (2,) px and radius px.

    Parameters
    ----------
    camera : Camera
    marker_mm : array_like of shape (3,)
        The hand marker, mm, world.
    box : (xmin, ymin, xmax, ymax)
        The window (from :func:`hand_window`).
    params : HandPoseParameters, optional
    """
    params = params or HandPoseParameters()
    palm = np.asarray(marker_mm, float).reshape(1, 3) + np.asarray(params.calibration_offset_mm, float)
    depth = float(world_to_camera(camera, palm)[0, 2])
    uv = project_points(camera, palm)[0] - np.array([box[0], box[1]], float)
    f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    return uv, f * params.calibration_radius_mm / depth


def cut_window(image: np.ndarray, box):
    """The window ``box`` of an image, padded with zeros where it leaves the image.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    box : (xmin, ymin, xmax, ymax), px, max exclusive

    Returns
    -------
    window : ndarray of shape (ymax - ymin, xmax - xmin, 3), uint8
    valid : ndarray of shape (ymax - ymin, xmax - xmin), uint8 0/1
        1 where the window lies inside the image.
    """
    x0, y0, x1, y1 = (int(v) for v in box)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"box: expected xmin < xmax and ymin < ymax, got {tuple(box)}")
    height, width = image.shape[:2]
    if x1 <= 0 or y1 <= 0 or x0 >= width or y0 >= height:
        raise ValueError(f"box: {tuple(box)} lies outside the {width}x{height} image")
    window = np.zeros((y1 - y0, x1 - x0, *image.shape[2:]), image.dtype)
    valid = np.zeros((y1 - y0, x1 - x0), np.uint8)
    ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    window[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = image[iy0:iy1, ix0:ix1]
    valid[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = 1
    return window, valid


def circular_mask(shape) -> np.ndarray:
    """The thesis' binary circular mask: the window's inscribed circle (H, W) uint8 0/1."""
    return _circle(tuple(shape[:2])).copy()


@lru_cache(maxsize=8)
def _circle(shape):
    """:func:`circular_mask`, drawn once per window size (read-only)."""
    height, width = shape
    mask = np.zeros((height, width), np.uint8)
    radius = 0.5 * min(width, height)
    cv2.circle(mask, (round(8 * (width - 1) / 2), round(8 * (height - 1) / 2)), round(8 * radius), 1,
               thickness=-1, shift=3)
    mask.setflags(write=False)
    return mask


@lru_cache(maxsize=8)
def _circle_edge(shape):
    """The pixels (ys, xs) of the circular mask's edge of a window of ``shape`` (H, W)."""
    edge = cv2.morphologyEx(_circle(shape), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    ys, xs = np.nonzero(edge)
    ys.setflags(write=False)
    xs.setflags(write=False)
    return ys, xs


def _check_window(window_bgr):
    """ValueError naming ``window`` unless it is a non-empty (H, W, 3) uint8 array."""
    if not isinstance(window_bgr, np.ndarray):
        raise ValueError(f"window: expected an (H, W, 3) uint8 BGR array, got {type(window_bgr).__name__}")
    if window_bgr.ndim != 3 or window_bgr.shape[2] != 3 or window_bgr.dtype != np.uint8 \
            or window_bgr.size == 0:
        raise ValueError(f"window: expected a non-empty (H, W, 3) uint8 BGR image, got {window_bgr.dtype} "
                         f"{window_bgr.shape}")


def _valid_mask(valid, shape):
    """``valid`` as a (H, W) uint8 0/1 mask (any non-zero value is inside the image), or None."""
    if valid is None:
        return None
    valid = np.asarray(valid)
    if valid.shape != tuple(shape[:2]):
        raise ValueError(f"valid: expected shape {tuple(shape[:2])}, got {valid.shape}")
    return (valid != 0).view(np.uint8)
