"""Camera model: the OpenCV pinhole camera with lens distortion, projection and its Jacobian.

Rebuilds the geometric core of the thesis' optical component (3.1.2 "Camera
Calibration" and "Stereo Vision", 4.3.3, 5.2.1): the pinhole camera with radial
and tangential distortion (k1, k2, p1, p2, k3), undistortion, projection of
world points with their derivative, reprojection errors, and the rotation
helpers that place a camera.

Conventions (see the design): millimetres, pixels; ``R``, ``t`` map world to
camera, ``x_cam = R @ X + t``; ``image_size`` is (width, height).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .timing import SensorTiming


def _frozen_array(value, shape: tuple[int, ...]) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(shape)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera: intrinsics and, once known, its pose in the world.

    Attributes
    ----------
    name : str
        Unique name within a camera file (for example ``"left-high"``).
    K : ndarray of shape (3, 3)
        Camera matrix, pixels.
    dist : ndarray of shape (5,)
        OpenCV distortion coefficients k1, k2, p1, p2, k3.
    image_size : tuple of int
        (width, height) in pixels.
    R : ndarray of shape (3, 3) or None
        Rotation world -> camera; None until extrinsics are calibrated.
    t : ndarray of shape (3,) or None
        Translation world -> camera, mm; None until extrinsics are calibrated.
    rig : str
        Name of the camera rig the camera belongs to (``""`` if none).
    role : str
        ``"ir"`` or ``"rgb"``.
    timing : SensorTiming or None
        The shutter and clock (:mod:`vreelab.camera.timing`); None when not known.
    extra : dict
        Other fields of the camera file's entry, kept as read (for example ``"mask"``).
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    rig: str = ""
    role: str = "ir"
    timing: SensorTiming | None = None
    extra: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "K", _frozen_array(self.K, (3, 3)))
        dist = np.asarray(self.dist, dtype=float).ravel()
        if dist.size == 4:
            dist = np.append(dist, 0.0)
        object.__setattr__(self, "dist", _frozen_array(dist, (5,)))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        if (self.R is None) != (self.t is None):
            raise ValueError(f"camera {self.name!r}: R and t must be given together")
        if self.R is not None:
            object.__setattr__(self, "R", _frozen_array(self.R, (3, 3)))
            object.__setattr__(self, "t", _frozen_array(self.t, (3,)))

    @property
    def has_pose(self) -> bool:
        """True once the camera's extrinsics ``R``, ``t`` are known."""
        return self.R is not None

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, mm, shape (3,)."""
        self._require_pose()
        return -self.R.T @ self.t

    @property
    def projection_matrix(self) -> np.ndarray:
        """Normalised projection matrix ``[R | t]`` of shape (3, 4) (no K, no distortion)."""
        self._require_pose()
        return np.hstack([self.R, self.t[:, None]])

    def with_pose(self, R, t) -> Camera:
        """Copy of this camera with extrinsics ``R`` (3, 3) and ``t`` (3,) mm."""
        return replace(self, R=np.asarray(R, float), t=np.asarray(t, float).ravel())

    def _require_pose(self):
        if self.R is None:
            raise ValueError(f"camera {self.name!r} has no extrinsics (R, t) yet")


# --- distortion ------------------------------------------------------------------


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply the OpenCV distortion model to normalised image coordinates.

    Parameters
    ----------
    xy : ndarray of shape (..., 2)
        Ideal normalised coordinates (X/Z, Y/Z).
    dist : ndarray of shape (5,)
        k1, k2, p1, p2, k3.

    Returns
    -------
    ndarray of shape (..., 2)
        Distorted normalised coordinates.
    """
    k1, k2, p1, p2, k3 = dist
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def _distortion_jacobian(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """d(distorted)/d(ideal) normalised coordinates, shape (..., 2, 2)."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
    jac = np.empty((*xy.shape[:-1], 2, 2))
    jac[..., 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    jac[..., 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    jac[..., 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    jac[..., 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return jac


def _pixels_to_distorted_normalized(camera: Camera, uv: np.ndarray) -> np.ndarray:
    K = camera.K
    yd = (uv[..., 1] - K[1, 2]) / K[1, 1]
    xd = (uv[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    return np.stack([xd, yd], axis=-1)


def _normalized_to_pixels(camera: Camera, xy: np.ndarray) -> np.ndarray:
    K = camera.K
    u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
    v = K[1, 1] * xy[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def undistort_points(
    camera: Camera, uv, *, max_iterations: int = 50, tolerance: float = 1e-15
) -> np.ndarray:
    """Ideal normalised coordinates of distorted pixel points, iterated to convergence.

    Newton's method on the distortion model, started from the distorted point;
    unlike ``cv2.undistortPoints`` with its default criteria (a few fixed-point
    steps) it runs until the update is below ``tolerance``, so the residual is
    at the level of floating-point rounding.

    Parameters
    ----------
    camera : Camera
    uv : array_like of shape (..., 2)
        Pixel coordinates as the (distorting) camera sees them; NaN passes through.
    max_iterations : int
    tolerance : float
        Stop when every update is smaller than this, in normalised units.

    Returns
    -------
    ndarray of shape (..., 2)
        Normalised coordinates (X/Z, Y/Z) of the ideal pinhole camera.
    """
    uv = np.asarray(uv, dtype=float)
    target = _pixels_to_distorted_normalized(camera, uv)
    if not np.any(camera.dist):
        return target
    xy = target.copy()
    for _ in range(max_iterations):
        residual = distort_normalized(xy, camera.dist) - target
        jac = _distortion_jacobian(xy, camera.dist)
        step = _solve_2x2(jac, residual)
        xy -= step
        if not np.any(np.abs(step) > tolerance):  # NaN-safe: NaN never exceeds
            break
    return xy


def _solve_2x2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    x0 = (a[..., 1, 1] * b[..., 0] - a[..., 0, 1] * b[..., 1]) / det
    x1 = (a[..., 0, 0] * b[..., 1] - a[..., 1, 0] * b[..., 0]) / det
    return np.stack([x0, x1], axis=-1)


# --- projection ------------------------------------------------------------------


def world_to_camera(camera: Camera, points) -> np.ndarray:
    """World points (..., 3) mm in the camera's frame (..., 3) mm."""
    camera._require_pose()
    return np.asarray(points, dtype=float) @ camera.R.T + camera.t


def project_points(camera: Camera, points) -> np.ndarray:
    """Pixel coordinates of world points, with lens distortion.

    Parameters
    ----------
    camera : Camera
        Must have extrinsics.
    points : array_like of shape (..., 3)
        World points, mm.

    Returns
    -------
    ndarray of shape (..., 2)
        Pixels. Points behind the camera (z <= 0 in its frame) give NaN.
    """
    xc = world_to_camera(camera, points)
    return _project_camera_frame(camera, xc)


def _project_camera_frame(camera: Camera, xc: np.ndarray) -> np.ndarray:
    z = xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = xc[..., :2] / np.where(z > 0, z, np.nan)[..., None]
    return _normalized_to_pixels(camera, distort_normalized(xy, camera.dist))


def project_points_jacobian(camera: Camera, points):
    """Pixels of world points and their derivative with respect to the point.

    Parameters
    ----------
    camera : Camera
        With extrinsics.
    points : array_like of shape (..., 3)
        World points, mm.

    Returns
    -------
    uv : ndarray of shape (..., 2)
        Pixels (NaN behind the camera), as :func:`project_points`.
    jacobian : ndarray of shape (..., 2, 3)
        d(uv) / d(point), pixels per mm (lens distortion included).
    """
    return _project_with_jacobian(camera, np.asarray(points, dtype=float))


def _project_with_jacobian(camera: Camera, points: np.ndarray):
    """Pixels (..., 2) and d(pixels)/d(world point) (..., 2, 3)."""
    xc = world_to_camera(camera, points)
    z = xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / np.where(z > 0, z, np.nan)
    xy = xc[..., :2] * inv_z[..., None]
    uv = _normalized_to_pixels(camera, distort_normalized(xy, camera.dist))
    d_xy_d_xc = np.zeros((*xy.shape[:-1], 2, 3))
    d_xy_d_xc[..., 0, 0] = inv_z
    d_xy_d_xc[..., 1, 1] = inv_z
    d_xy_d_xc[..., :, 2] = -xy * inv_z[..., None]
    d_uv_d_xyd = camera.K[:2, :2]
    jac = d_uv_d_xyd @ _distortion_jacobian(xy, camera.dist) @ d_xy_d_xc @ camera.R
    return uv, jac


def reprojection_errors(camera: Camera, points, uv) -> np.ndarray:
    """Pixel distance between projected world points and observed pixels.

    Parameters
    ----------
    camera : Camera
    points : array_like of shape (..., 3)
        World points, mm.
    uv : array_like of shape (..., 2)
        Observed pixels.

    Returns
    -------
    ndarray of shape (...)
        Euclidean distance in pixels.
    """
    uv = np.asarray(uv, dtype=float)
    return np.linalg.norm(project_points(camera, points) - uv, axis=-1)


# --- rotations -------------------------------------------------------------------


def rotation_angle(R) -> float:
    """Rotation angle of a 3x3 rotation matrix, radians."""
    cos = (np.trace(np.asarray(R, float)) - 1) / 2
    return math.acos(min(1.0, max(-1.0, cos)))


def look_at(center, target, up=(0.0, 1.0, 0.0), roll: float = 0.0):
    """Extrinsics of a camera at ``center`` looking at ``target`` (both world, mm).

    The image's x axis points along ``target - center`` x ``up`` (to the right
    for an upright camera), y down, z along the view direction. ``roll``
    (radians) turns the camera about its optical axis: with ``pi / 2`` (a
    portrait camera, as in the thesis' rigs) the world's ``up`` points to the
    image's left (-x), with ``-pi / 2`` to its right.

    Returns
    -------
    R : ndarray (3, 3)
    t : ndarray (3,), mm
    """
    center, target, up = (np.asarray(v, dtype=float) for v in (center, target, up))
    z = target - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up: parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    roll_matrix = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    R = roll_matrix @ np.stack([x, y, z])
    return R, -R @ center
