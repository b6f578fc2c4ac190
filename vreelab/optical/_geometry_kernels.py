"""Compiled triangulation of correspondence hypotheses (numba; thesis 5.2.1, "Tracking Stage").

:func:`vreelab.optical.correspond` triangulates every pair of blobs that passes the epipolar
test, then again with the views that agree: dozens of points per frame set, each a few
Levenberg-Marquardt steps on two to four views. As numpy calls over small arrays per step this
cost up to a frame period per frame set. :func:`triangulate` does the same as
:func:`vreelab.camera.triangulate_points` (undistortion by Newton's method, the conditioned DLT,
the refinement on the pixel reprojection error with the same damping rule and stopping tests) in
one compiled call, point by point; the DLT's null vector comes from Jacobi rotations of its 4 x 4
normal matrix instead of an SVD. The loops are written out on scalars (no LAPACK or BLAS call, no
slice assignment), which keeps numba's first compile to seconds.

Cameras are passed as stacked arrays: ``K`` (C, 3, 3), ``dist`` (C, 5), ``R`` (C, 3, 3),
``t`` (C, 3), mm and px.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._filter_kernels import project_point


def stack_cameras(cameras):
    """``K`` (C, 3, 3), ``dist`` (C, 5), ``R`` (C, 3, 3), ``t`` (C, 3) of cameras with poses."""
    return (np.array([c.K for c in cameras], float).reshape(-1, 3, 3),
            np.array([c.dist for c in cameras], float).reshape(-1, 5),
            np.array([c.R for c in cameras], float).reshape(-1, 3, 3),
            np.array([c.t for c in cameras], float).reshape(-1, 3))


@njit(cache=True, nogil=True)
def undistort_point(K, dist, u, v, max_iterations=50, tolerance=1e-15):  # pragma: no cover - compiled
    """Ideal normalised coordinates (x, y) of distorted pixel (u, v): ``camera.undistort_points``."""
    yd = (v - K[1, 2]) / K[1, 1]
    xd = (u - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    if k1 == 0 and k2 == 0 and p1 == 0 and p2 == 0 and k3 == 0:
        return xd, yd
    x, y = xd, yd
    for _ in range(max_iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        rx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        ry = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        a00 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        a01 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        a11 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        det = a00 * a11 - a01 * a01
        sx = (a11 * rx - a01 * ry) / det
        sy = (a00 * ry - a01 * rx) / det
        x -= sx
        y -= sy
        if not (abs(sx) > tolerance or abs(sy) > tolerance):
            break
    return x, y


@njit(cache=True, nogil=True)
def undistort(K, dist, uv):  # pragma: no cover - compiled
    """:func:`undistort_point` of each pixel of ``uv`` (N, 2): normalised coordinates (N, 2)."""
    out = np.empty((len(uv), 2))
    for n in range(len(uv)):
        out[n, 0], out[n, 1] = undistort_point(K, dist, uv[n, 0], uv[n, 1])
    return out


@njit(cache=True, nogil=True)
def _solve_3x3(a, b):  # pragma: no cover - compiled
    """x with a x = b for a (3, 3) by its adjugate (a here is symmetric positive definite)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = np.empty((3, 3))
    inv[0, 0], inv[1, 0], inv[2, 0] = c00 / det, c01 / det, c02 / det
    inv[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    inv[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    inv[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    inv[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    inv[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    inv[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    x = np.empty(3)
    for i in range(3):
        x[i] = inv[i, 0] * b[0] + inv[i, 1] * b[1] + inv[i, 2] * b[2]
    return x


@njit(cache=True, nogil=True)
def _null_vector(a):  # pragma: no cover - compiled
    """Unit vector h (4,) minimising |a h| for a (R, 4): the eigenvector of a'a with the smallest
    eigenvalue, by cyclic Jacobi rotations (the SVD's last right singular vector; hand-written, so
    that no LAPACK binding has to be compiled)."""
    m = np.zeros((4, 4))
    for r in range(a.shape[0]):
        for i in range(4):
            for j in range(4):
                m[i, j] += a[r, i] * a[r, j]
    v = np.eye(4)
    for _ in range(50):
        off = 0.0
        for i in range(4):
            for j in range(i + 1, 4):
                off += m[i, j] * m[i, j]
        if off < 1e-30 * (m[0, 0] ** 2 + m[1, 1] ** 2 + m[2, 2] ** 2 + m[3, 3] ** 2):
            break
        for p in range(3):
            for q in range(p + 1, 4):
                if m[p, q] == 0.0:
                    continue
                theta = (m[q, q] - m[p, p]) / (2.0 * m[p, q])
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(4):  # m <- m J (columns p, q)
                    mkp, mkq = m[k, p], m[k, q]
                    m[k, p], m[k, q] = c * mkp - s * mkq, s * mkp + c * mkq
                for k in range(4):  # m <- J' m (rows p, q)
                    mpk, mqk = m[p, k], m[q, k]
                    m[p, k], m[q, k] = c * mpk - s * mqk, s * mpk + c * mqk
                for k in range(4):
                    vkp, vkq = v[k, p], v[k, q]
                    v[k, p], v[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    smallest = 0
    for i in range(1, 4):
        if m[i, i] < m[smallest, smallest]:
            smallest = i
    return v[:, smallest].copy()


@njit(cache=True, nogil=True)
def _residuals(K, dist, R, t, uv, seen, point, jac, res):  # pragma: no cover - compiled
    """Sum of squared pixel residuals at ``point`` and the count of views projecting finitely;
    fills ``res`` (C, 2) with the residuals and ``jac`` (C, 2, 3) with their Jacobians (zero
    where a camera does not see the point or it lies behind it)."""
    cost = 0.0
    views = 0
    for c in range(len(K)):
        res[c, 0] = 0.0
        res[c, 1] = 0.0
        for k in range(2):
            for i in range(3):
                jac[c, k, i] = 0.0
        if not seen[c]:
            continue
        proj, J = project_point(K[c], dist[c], R[c], t[c], point)
        if not (math.isfinite(proj[0]) and math.isfinite(proj[1])):
            continue
        res[c, 0] = proj[0] - uv[c, 0]
        res[c, 1] = proj[1] - uv[c, 1]
        cost += res[c, 0] ** 2 + res[c, 1] ** 2
        for k in range(2):
            for i in range(3):
                jac[c, k, i] = J[k, i]
        views += 1
    return cost, views


@njit(cache=True, nogil=True)
def triangulate(K, dist, R, t, shift, scale, uv, max_iterations):  # pragma: no cover - compiled
    """Points seen by any two or more cameras: ``camera.triangulate_points`` with ``refine=True``.

    Parameters
    ----------
    K, dist, R, t : stacked cameras (see the module docstring)
    shift : ndarray of shape (3,), scale : float
        The DLT's conditioning: the mean camera centre, mm, and the mean distance from it, mm.
    uv : ndarray of shape (C, N, 2)
        Distorted pixels, NaN where a camera did not see the point.
    max_iterations : int

    Returns
    -------
    points : ndarray of shape (N, 3)
        mm; NaN where fewer than two views were given.
    errors : ndarray of shape (C, N)
        Reprojection error, px; NaN where the camera did not see the point.
    """
    n_cam, n_pts = uv.shape[0], uv.shape[1]
    points = np.full((n_pts, 3), np.nan)
    errors = np.full((n_cam, n_pts), np.nan)
    seen = np.zeros(n_cam, np.bool_)
    a = np.zeros((2 * n_cam, 4))
    jac = np.zeros((n_cam, 2, 3))
    jac_new = np.zeros((n_cam, 2, 3))
    p = np.empty((3, 4))
    res = np.zeros((n_cam, 2))
    res_new = np.zeros((n_cam, 2))
    candidate = np.empty(3)
    for n in range(n_pts):
        n_views = 0
        for c in range(n_cam):
            seen[c] = math.isfinite(uv[c, n, 0]) and math.isfinite(uv[c, n, 1])
            n_views += seen[c]
        if n_views < 2:
            continue
        # Linear estimate: DLT on undistorted coordinates of the conditioned point (X - shift) / scale.
        for r in range(2 * n_cam):
            for s in range(4):
                a[r, s] = 0.0
        for c in range(n_cam):
            if not seen[c]:
                continue
            x, y = undistort_point(K[c], dist[c], uv[c, n, 0], uv[c, n, 1])
            for r in range(3):
                for s in range(3):
                    p[r, s] = R[c, r, s] * scale
                p[r, 3] = R[c, r, 0] * shift[0] + R[c, r, 1] * shift[1] + R[c, r, 2] * shift[2] + t[c, r]
            for s in range(4):
                a[2 * c, s] = x * p[2, s] - p[0, s]
                a[2 * c + 1, s] = y * p[2, s] - p[1, s]
            for row in (2 * c, 2 * c + 1):  # equilibrated: each view weighs alike regardless of depth
                norm = math.sqrt(a[row, 0] ** 2 + a[row, 1] ** 2 + a[row, 2] ** 2 + a[row, 3] ** 2)
                if norm > 0:
                    for s in range(4):
                        a[row, s] /= norm
        h = _null_vector(a)
        point = np.empty(3)
        for r in range(3):
            point[r] = h[r] / h[3] * scale + shift[r]
        if not (math.isfinite(point[0]) and math.isfinite(point[1]) and math.isfinite(point[2])):
            continue
        # Levenberg-Marquardt on the pixel reprojection error.
        damping = 1e-3
        for _ in range(max_iterations):
            cost, _ = _residuals(K, dist, R, t, uv[:, n], seen, point, jac, res)
            jtj = np.zeros((3, 3))
            jtr = np.zeros(3)
            for c in range(n_cam):
                for k in range(2):
                    for i in range(3):
                        jtr[i] += jac[c, k, i] * res[c, k]
                        for j in range(3):
                            jtj[i, j] += jac[c, k, i] * jac[c, k, j]
            lhs = jtj.copy()
            for i in range(3):
                lhs[i, i] += damping * (jtj[i, i] + 1e-12)
            step = _solve_3x3(lhs, jtr)
            for i in range(3):
                step[i] = -step[i]
            for i in range(3):
                candidate[i] = point[i] + step[i]
            cost_new, views_new = _residuals(K, dist, R, t, uv[:, n], seen, candidate, jac_new, res_new)
            # A step that loses a view (the point moved behind a camera) is never better.
            if math.isfinite(cost_new) and cost_new <= cost and views_new == n_views:
                for i in range(3):
                    point[i] = candidate[i]
                damping *= 0.1
            else:
                damping *= 10.0
            # Gauss-Newton converges quadratically here: after a step of 1e-7 mm the next is ~1e-14.
            if math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) <= 1e-7 or damping > 1e8:
                break
        for i in range(3):
            points[n, i] = point[i]
        for c in range(n_cam):
            if seen[c]:
                proj, _ = project_point(K[c], dist[c], R[c], t[c], point)
                errors[c, n] = math.sqrt((proj[0] - uv[c, n, 0]) ** 2 + (proj[1] - uv[c, n, 1]) ** 2)
    return points, errors
