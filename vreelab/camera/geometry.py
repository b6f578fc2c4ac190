"""Camera model, projection, distortion, reprojection error and N-view triangulation.

Rebuilds the geometric core of the thesis' optical component (3.1.2 "Camera
Calibration" and "Stereo Vision", 4.3.3, 5.2.1 "Triangulation"): the OpenCV
pinhole camera with radial and tangential distortion (k1, k2, p1, p2, k3), and
triangulation of a marker from any two or more cameras, not only the two
cameras of one rig.

Conventions (see the design): millimetres, pixels; ``R``, ``t`` map world to
camera, ``x_cam = R @ X + t``; ``image_size`` is (width, height).

The camera file format (JSON, version 1) is read and written here by
:func:`load_cameras` and :func:`save_cameras`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .timing import TIMING_FIELDS, SensorTiming, timing_from_dict

CAMERA_FILE_VERSION = 1

_ROLES = ("ir", "rgb")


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


def undistort_pixels(camera: Camera, uv) -> np.ndarray:
    """Pixel coordinates of the same rays in the distortion-free camera ``K``, shape (..., 2)."""
    return _normalized_to_pixels(camera, undistort_points(camera, uv))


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


# --- triangulation ---------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Result of :func:`triangulate_points`.

    Attributes
    ----------
    points : ndarray of shape (N, 3)
        World points, mm; NaN where fewer than two views were given.
    errors_px : ndarray of shape (C, N)
        Reprojection error per camera and point, pixels; NaN where the camera
        did not see the point.
    n_views : ndarray of shape (N,)
        Number of cameras used per point.
    """

    points: np.ndarray
    errors_px: np.ndarray
    n_views: np.ndarray

    @property
    def mean_error_px(self) -> np.ndarray:
        """Mean reprojection error over the cameras that saw each point, shape (N,)."""
        with np.errstate(invalid="ignore"):
            return np.nanmean(np.where(self.n_views >= 2, self.errors_px, np.nan), axis=0)


def triangulate_points(
    cameras, uv, *, refine: bool = True, max_iterations: int = 20
) -> Triangulation:
    """Triangulate points seen by any two or more of the cameras.

    A linear estimate (DLT on undistorted, normalised coordinates, with the
    world shifted and scaled around the cameras for conditioning) is refined by
    Levenberg-Marquardt on the pixel reprojection error of every view,
    vectorised over all points.

    Parameters
    ----------
    cameras : sequence of Camera, length C
        All with extrinsics.
    uv : array_like of shape (C, N, 2) or (C, 2)
        Distorted pixel observations; NaN where a camera did not see the point.
    refine : bool
        Run the non-linear refinement (default). Without it the DLT point is returned.
    max_iterations : int
        Refinement iterations at most.

    Returns
    -------
    Triangulation
    """
    cameras = list(cameras)
    uv = np.asarray(uv, dtype=float)
    single = uv.ndim == 2
    if single:
        uv = uv[:, None, :]
    if uv.ndim != 3 or uv.shape[0] != len(cameras) or uv.shape[2] != 2:
        raise ValueError(
            f"uv: expected shape (C, N, 2) with C = {len(cameras)} cameras, got {uv.shape}"
        )
    seen = np.all(np.isfinite(uv), axis=2)  # (C, N)
    n_views = seen.sum(axis=0)
    points = _triangulate_linear(cameras, uv, seen)
    if refine:
        points = _refine_points(cameras, uv, seen, points, max_iterations)
    points[n_views < 2] = np.nan
    errors = np.stack([reprojection_errors(c, points, uv[i]) for i, c in enumerate(cameras)])
    errors[~seen] = np.nan
    result = Triangulation(points=points, errors_px=errors, n_views=n_views)
    if single:
        result = Triangulation(points[0], errors[:, 0], n_views[0])
    return result


def _triangulate_linear(cameras, uv, seen) -> np.ndarray:
    centers = np.array([c.center for c in cameras])
    shift = centers.mean(axis=0)
    scale = max(float(np.linalg.norm(centers - shift, axis=1).mean()), 1.0)
    n_cam, n_pts = seen.shape
    a = np.zeros((n_pts, 2 * n_cam, 4))
    for i, cam in enumerate(cameras):
        xy = undistort_points(cam, uv[i])  # (N, 2)
        # P acting on the conditioned point (X - shift) / scale
        p = np.hstack([cam.R * scale, (cam.R @ shift + cam.t)[:, None]])
        rows_x = xy[:, :1] * p[2] - p[0]
        rows_y = xy[:, 1:] * p[2] - p[1]
        mask = seen[i][:, None]
        a[:, 2 * i] = np.where(mask, rows_x, 0.0)
        a[:, 2 * i + 1] = np.where(mask, rows_y, 0.0)
    # Equilibrate rows so that each view weighs alike regardless of depth.
    norms = np.linalg.norm(a, axis=2, keepdims=True)
    a = np.divide(a, norms, out=np.zeros_like(a), where=norms > 0)
    _, _, vt = np.linalg.svd(a)
    h = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        points = h[:, :3] / h[:, 3:] * scale + shift
    return points


def _refine_points(cameras, uv, seen, points, max_iterations) -> np.ndarray:
    points = points.copy()
    active = np.all(np.isfinite(points), axis=1) & (seen.sum(axis=0) >= 2)
    damping = np.full(len(points), 1e-3)

    def residuals_and_jacobian(x, uv_a, seen_a):
        res = np.zeros((len(cameras), len(x), 2))
        jac = np.zeros((len(cameras), len(x), 2, 3))
        for i, cam in enumerate(cameras):
            proj, j = _project_with_jacobian(cam, x)
            res[i] = proj - uv_a[i]
            jac[i] = j
        mask = seen_a[:, :, None] & np.all(np.isfinite(res), axis=2, keepdims=True)
        res = np.where(mask, res, 0.0)
        jac = np.where(mask[..., None], jac, 0.0)
        return res, jac, mask[..., 0].sum(axis=0)

    for _ in range(max_iterations):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        x, uv_a, seen_a = points[idx], uv[:, idx], seen[:, idx]
        res, jac, _ = residuals_and_jacobian(x, uv_a, seen_a)
        cost = np.sum(res**2, axis=(0, 2))
        jtj = np.einsum("cnki,cnkj->nij", jac, jac)
        jtr = np.einsum("cnki,cnk->ni", jac, res)
        diag = np.diagonal(jtj, axis1=1, axis2=2)
        lhs = jtj + damping[idx, None, None] * np.eye(3) * (diag[:, None, :] + 1e-12)
        step = -np.linalg.solve(lhs, jtr[..., None])[..., 0]
        candidate = x + step
        res_new, _, views_new = residuals_and_jacobian(candidate, uv_a, seen_a)
        cost_new = np.sum(res_new**2, axis=(0, 2))
        # A step that loses a view (the point moved behind a camera) is never better.
        better = np.isfinite(cost_new) & (cost_new <= cost) & (views_new == seen_a.sum(axis=0))
        points[idx[better]] = candidate[better]
        damping[idx[better]] *= 0.1
        damping[idx[~better]] *= 10.0
        # Gauss-Newton converges quadratically here: after a step of 1e-7 mm the next is ~1e-14.
        small = np.linalg.norm(step, axis=1) <= 1e-7
        done = small | (damping[idx] > 1e8)
        active[idx[done]] = False
    return points


def triangulation_covariance(cameras, point, sigma_px: float = 1.0) -> np.ndarray:
    """First-order covariance of a triangulated point from pixel noise (error propagation).

    With J the stacked pixel Jacobians of the cameras at ``point``, the
    least-squares estimate's covariance is ``(J^T J)^-1 sigma_px^2``.

    Parameters
    ----------
    cameras : sequence of Camera
        The cameras that see the point (two or more).
    point : array_like of shape (3,)
        mm.
    sigma_px : float
        Standard deviation of each pixel coordinate, px.

    Returns
    -------
    ndarray of shape (3, 3)
        mm^2.
    """
    point = np.asarray(point, dtype=float)
    J = np.vstack([_project_with_jacobian(c, point)[1] for c in cameras])
    return np.linalg.inv(J.T @ J) * sigma_px**2


# --- camera file -----------------------------------------------------------------


def cameras_to_dict(cameras) -> dict:
    """The camera file's JSON object for a sequence of cameras."""
    entries = []
    for cam in cameras:
        entry = {
            "name": cam.name,
            "rig": cam.rig,
            "role": cam.role,
            "image_size": list(cam.image_size),
            "K": cam.K.tolist(),
            "dist": cam.dist.tolist(),
        }
        if cam.has_pose:
            entry["R"] = cam.R.tolist()
            entry["t"] = cam.t.tolist()
        if cam.timing is not None:
            entry.update(cam.timing.to_dict())
        entry.update(cam.extra)
        entries.append(entry)
    return {"version": CAMERA_FILE_VERSION, "units": "mm", "cameras": entries}


def save_cameras(path, cameras) -> None:
    """Write cameras to a camera file (JSON, version 1)."""
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: camera names must be unique, got {names}")
    text = json.dumps(cameras_to_dict(cameras), indent=1)
    Path(path).write_text(text + "\n")


def load_cameras(path) -> list[Camera]:
    """Read and validate a camera file.

    Raises
    ------
    ValueError
        One message naming the file and the field that is missing, of the
        wrong shape or not finite (also for a file that is not JSON or cannot
        be read).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read camera file ({exc.strerror or exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    return cameras_from_dict(data, source=str(path))


_KNOWN_FIELDS = {"name", "rig", "role", "image_size", "K", "dist", "R", "t", *TIMING_FIELDS}


def cameras_from_dict(data, source: str = "camera file") -> list[Camera]:
    """Validate a camera file's JSON object and build its cameras (see :func:`load_cameras`)."""

    def fail(field_name, message):
        raise ValueError(f"{source}: {field_name}: {message}")

    if not isinstance(data, dict):
        fail("(top level)", "expected a JSON object")
    if "version" not in data:
        fail("version", "missing")
    if data["version"] != CAMERA_FILE_VERSION:
        fail("version", f"unsupported version {data['version']!r} (expected {CAMERA_FILE_VERSION})")
    if data.get("units", "mm") != "mm":
        fail("units", f"expected 'mm', got {data['units']!r}")
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        fail("cameras", "missing or empty (expected a list of cameras)")
    cameras, names = [], set()
    for i, entry in enumerate(entries):
        where = f"cameras[{i}]"
        if not isinstance(entry, dict):
            fail(where, "expected a JSON object")
        for key in ("name", "image_size", "K", "dist"):
            if key not in entry:
                fail(f"{where}.{key}", "missing")
        name = entry["name"]
        if not isinstance(name, str) or not name:
            fail(f"{where}.name", "expected a non-empty string")
        if name in names:
            fail(f"{where}.name", f"duplicate camera name {name!r}")
        names.add(name)
        role = entry.get("role", "ir")
        if role not in _ROLES:
            fail(f"{where}.role", f"expected one of {_ROLES}, got {role!r}")
        size = _numbers(entry["image_size"], (2,), f"{where}.image_size", fail)
        if np.any(size <= 0) or np.any(size != np.round(size)):
            fail(f"{where}.image_size", "expected two positive integers [width, height]")
        K = _numbers(entry["K"], (3, 3), f"{where}.K", fail)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
            fail(f"{where}.K", "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        dist = np.asarray(entry["dist"], dtype=object)
        if dist.ndim != 1 or dist.size not in (4, 5):
            fail(f"{where}.dist", f"expected 4 or 5 numbers, got shape {dist.shape}")
        dist = _numbers(entry["dist"], (dist.size,), f"{where}.dist", fail)
        R = t = None
        if ("R" in entry) != ("t" in entry):
            missing = "t" if "R" in entry else "R"
            fail(f"{where}.{missing}", "missing (R and t come together)")
        if "R" in entry:
            R = _numbers(entry["R"], (3, 3), f"{where}.R", fail)
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                fail(f"{where}.R", "not a rotation matrix")
            t = _numbers(entry["t"], (3,), f"{where}.t", fail)
        extra = {k: v for k, v in entry.items() if k not in _KNOWN_FIELDS}
        try:
            timing = timing_from_dict(entry, where)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
        cameras.append(
            Camera(
                name=name,
                K=K,
                dist=dist,
                image_size=(int(size[0]), int(size[1])),
                R=R,
                t=t,
                rig=str(entry.get("rig", "")),
                role=role,
                timing=timing,
                extra=extra,
            )
        )
    return cameras


def _numbers(value, shape, field_name, fail) -> np.ndarray:
    def is_number(v):
        return isinstance(v, int | float) and not isinstance(v, bool)

    array = np.asarray(value, dtype=object)
    if array.shape != shape:
        fail(field_name, f"expected shape {shape}, got {array.shape}")
    if not all(is_number(v) for v in array.ravel()):
        fail(field_name, "expected numbers")
    array = array.astype(float)
    if not np.all(np.isfinite(array)):
        fail(field_name, "contains a non-finite number")
    return array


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
