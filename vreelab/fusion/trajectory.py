"""A marker's path from its 2-D observations: a continuous-time fit (beyond the thesis).

The optical tracker's outputs (:class:`vreelab.optical.AsyncTracker`, the thesis' Kalman filter
run on every blob at its exposure time) are causal estimates: through a reach they lag the marker,
and the lag changes with the motion. The self-alignment of a tracker's IMU
(:func:`vreelab.fusion.estimate_alignment`) compares the marker's acceleration with the IMU's and
fits the clock offset between them, so a lag of the positions is taken for a clock offset. Here the
path is fitted to the blobs themselves instead, all at once, forwards and backwards in time: a
cubic B-spline ``p(t)`` in the board frame whose projection into each camera at each blob's time
meets the blob, as camera-IMU calibration does with its continuous-time trajectory (P. Furgale,
J. Rehder, R. Siegwart, "Unified temporal and spatial calibration for multi-sensor systems", IROS
2013). It minimises::

    sum_k |project(camera_k, p(t_k)) - uv_k|^2 + lam * int |p''(t)|^2 dt

solved by Gauss-Newton from the tracker's outputs (a few steps: those are within millimetres). The blobs
are those the tracker's filter took, each within its gate: no robust loss on top (Huber's, tried
on the simulated climb, weighed the blobs of fast reaches down, where the path then lagged). The
smoothness term bridges the times without blobs (an optical gap: the least-acceleration path) and
keeps the fit's band above the one the alignment uses: its weight sets the fit's cut-off to
:data:`CUTOFF_HZ`, whatever the blobs' noise.

Units: mm, s, px (DESIGN "Conventions").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline
from scipy.sparse.linalg import spsolve

from ..camera import project_points_jacobian

#: Knots per second: twice the camera rate (30 fps, thesis 5.1), so that each span of the cubic
#: spline holds about one blob of each camera that sees the marker, and a 5 Hz motion (the
#: alignment's band, vreelab.fusion.alignment.CUTOFF_HZ) has 12 knots per period.
KNOT_RATE_HZ = 60.0
#: Cut-off of the fit: a smoothing spline's response is 1 / (1 + (f / cutoff)^4); at the cameras'
#: Nyquist frequency (15 Hz for 30 fps) it passes the alignment's 5 Hz band unchanged (0.988) and
#: leaves the frame-to-frame noise to the alignment's own low-pass.
CUTOFF_HZ = 15.0
MAX_ITERATIONS = 10
#: Gauss-Newton stops when no control point moves by more than this, mm (a hundredth of the
#: optical noise, about 0.3-1 mm).
STEP_TOLERANCE_MM = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """A fitted path: a cubic B-spline in the board frame.

    Attributes
    ----------
    spline : scipy.interpolate.BSpline, mm, of time s
    t_first, t_last : float, s, the first and last blob's time (the spline is not used outside)
    residual_rms_px : float, px, RMS of the blobs' reprojection errors
    observations : int, blobs used (with a finite projection)
    iterations : int, Gauss-Newton steps taken
    """

    spline: BSpline
    t_first: float
    t_last: float
    residual_rms_px: float
    observations: int
    iterations: int

    def positions(self, times, derivative: int = 0) -> np.ndarray:
        """The path (or its ``derivative``) at ``times`` (N,) s: (N, 3) mm (mm/s, mm/s^2); NaN
        outside the blobs' time span."""
        t = np.asarray(times, float)
        out = np.asarray(self.spline(t, nu=derivative), float).reshape(-1, 3)
        out[(t < self.t_first) | (t > self.t_last) | ~np.isfinite(t)] = math.nan
        return out


def fit_trajectory(times, cameras, uv, initial_times, initial_positions, *,
                   knot_rate_hz: float = KNOT_RATE_HZ, cutoff_hz: float = CUTOFF_HZ) -> Trajectory:
    """Fit a marker's path to its blobs.

    Parameters
    ----------
    times : array_like (N,), s, each blob's exposure time (the cameras' clock)
    cameras : sequence of N :class:`vreelab.camera.Camera` (with extrinsics), each blob's camera
    uv : array_like (N, 2), px
    initial_times, initial_positions : array_like (M,) s and (M, 3) mm
        A first path (the optical tracker's outputs; NaN rows left out): the start of Gauss-Newton.
    knot_rate_hz, cutoff_hz : float
        :data:`KNOT_RATE_HZ`, :data:`CUTOFF_HZ`.

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        naming the argument: shapes or lengths that do not match, non-finite times, fewer than 10
        blobs or initial positions, a camera without extrinsics.
    """
    t = np.asarray(times, float).reshape(-1)
    uv = np.asarray(uv, float)
    if uv.shape != (len(t), 2):
        raise ValueError(f"uv: expected shape ({len(t)}, 2) (as times), got {uv.shape}")
    cameras = list(cameras)
    if len(cameras) != len(t):
        raise ValueError(f"cameras: expected {len(t)} (as times), got {len(cameras)}")
    for camera in cameras:
        if not getattr(camera, "has_pose", False):
            raise ValueError(f"cameras: camera {getattr(camera, 'name', camera)!r} has no extrinsics")
    t0 = np.asarray(initial_times, float).reshape(-1)
    p0 = np.asarray(initial_positions, float)
    if p0.shape != (len(t0), 3):
        raise ValueError(f"initial_positions: expected shape ({len(t0)}, 3) (as initial_times), "
                         f"got {p0.shape}")
    for name, value in (("knot_rate_hz", knot_rate_hz), ("cutoff_hz", cutoff_hz)):
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a positive number, got {value!r}")
    good = np.isfinite(t) & np.all(np.isfinite(uv), 1)
    start = np.isfinite(t0) & np.all(np.isfinite(p0), 1)
    if good.sum() < 10:
        raise ValueError(f"times: only {int(good.sum())} blobs with a finite time and pixel (need >= 10)")
    if start.sum() < 10:
        raise ValueError(f"initial_positions: only {int(start.sum())} finite positions (need >= 10)")
    t, uv = t[good], uv[good]
    cameras = [c for c, g in zip(cameras, good, strict=True) if g]
    t0, p0 = t0[start], p0[start]

    h = 1.0 / knot_rate_hz
    first, last = float(t.min()), float(t.max())
    spans = max(math.ceil((last - first) / h), 1)
    knots = first + h * np.arange(-3, spans + 4)
    n = spans + 3  # control points
    design = BSpline.design_matrix(np.clip(t, first, first + spans * h), knots, 3).tocsr()
    # Second differences of the control points: a uniform cubic spline's p'' at the knots, times
    # h^2; sum |D c|^2 / h^3 approximates int |p''|^2.
    second = sparse.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n))
    roughness = sparse.kron((second.T @ second).tocsr() / h ** 3, sparse.eye(3)).tocsr()

    # The start: the spline nearest the initial positions (with the same smoothness, small).
    inside = (t0 >= first) & (t0 <= first + spans * h)
    if inside.sum() < 4:
        raise ValueError("initial_times: fewer than 4 initial positions within the blobs' time span")
    b0 = BSpline.design_matrix(t0[inside], knots, 3).tocsc()
    rate0 = inside.sum() / max(first + spans * h - first, h)
    lam0 = rate0 / (2.0 * math.pi * cutoff_hz) ** 4
    a0 = (b0.T @ b0 + lam0 * (second.T @ second) / h ** 3).tocsc()
    control = np.asarray(spsolve(a0, b0.T @ p0[inside])).reshape(n, 3)

    groups = {}
    for k, camera in enumerate(cameras):
        groups.setdefault(id(camera), (camera, []))[1].append(k)
    groups = [(camera, np.array(rows)) for camera, rows in groups.values()]
    rows_nz, cols_nz = design.nonzero()
    basis = np.asarray(design[rows_nz, cols_nz]).ravel()

    lam = None
    steps = 0
    while steps < MAX_ITERATIONS:
        steps += 1
        residual, jac = _reprojection(groups, design @ control, uv)
        # A blob that does not project (behind its camera at the current path) is left out.
        finite = np.all(np.isfinite(residual), 1) & np.all(np.isfinite(jac), (1, 2))
        if finite.sum() < 10:
            raise ValueError(f"cameras: only {int(finite.sum())} blobs project into their camera "
                             "(need >= 10)")
        residual[~finite] = 0.0
        jac[~finite] = 0.0
        if lam is None:
            # The smoothness weight for the cut-off: blobs per second times the information one blob
            # gives on a coordinate (mean diagonal of J^T J), as for a smoothing spline's
            # 1 / (1 + lam / (w rate) (2 pi f)^4).
            information = float(np.mean(np.einsum("kij,kij->k", jac[finite], jac[finite]))) / 3.0
            rate = finite.sum() / max(last - first, h)
            lam = information * rate / (2.0 * math.pi * cutoff_hz) ** 4
        # d residual_k / d control[j, a] = B[k, j] J_k[:, a]: 2 x 3 blocks.
        values = (basis[:, None, None] * jac[rows_nz]).reshape(-1)
        block = (len(rows_nz), 2, 3)
        r_index = np.broadcast_to(2 * rows_nz[:, None, None] + np.arange(2)[None, :, None], block)
        c_index = np.broadcast_to(3 * cols_nz[:, None, None] + np.arange(3)[None, None, :], block)
        jacobian = sparse.csr_matrix((values, (r_index.reshape(-1), c_index.reshape(-1))),
                                     shape=(2 * len(t), 3 * n))
        normal = (jacobian.T @ jacobian + lam * roughness).tocsc()
        gradient = jacobian.T @ residual.reshape(-1) + lam * (roughness @ control.reshape(-1))
        step = np.asarray(spsolve(normal, -gradient)).reshape(n, 3)
        control = control + step
        if np.max(np.abs(step)) < STEP_TOLERANCE_MM:
            break
    residual, _ = _reprojection(groups, design @ control, uv)
    finite = np.all(np.isfinite(residual), 1)
    rms = float(np.sqrt(np.mean(np.sum(residual[finite] ** 2, 1))))
    return Trajectory(BSpline(knots, control, 3, extrapolate=False), first, last, rms, int(finite.sum()),
                      steps)


def _reprojection(groups, points, uv):
    """Residuals (N, 2) px (projection less blob) and d(projection)/d(point) (N, 2, 3)."""
    residual = np.empty_like(uv)
    jac = np.empty((len(uv), 2, 3))
    for camera, rows in groups:
        projected, jac[rows] = project_points_jacobian(camera, points[rows])
        residual[rows] = projected - uv[rows]
    return residual, jac


__all__ = ["CUTOFF_HZ", "KNOT_RATE_HZ", "Trajectory", "fit_trajectory"]
