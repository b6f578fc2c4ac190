"""Triangulation of a marker from any two or more calibrated cameras (thesis 3.1.2 "Stereo Vision", 5.2.1).

The thesis triangulates each marker from the two cameras of one rig; here any two
or more cameras that see it take part: a linear estimate (DLT) refined on the pixel
reprojection error of every view, and the first-order covariance of the result
from pixel noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import project_points_jacobian, reprojection_errors, undistort_points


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
            proj, j = project_points_jacobian(cam, x)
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
    J = np.vstack([project_points_jacobian(c, point)[1] for c in cameras])
    return np.linalg.inv(J.T @ J) * sigma_px**2
