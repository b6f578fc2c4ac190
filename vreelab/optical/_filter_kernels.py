"""Compiled inner loops of :mod:`vreelab.optical.kalman` and :mod:`vreelab.optical.tracker` (numba).

The asynchronous tracker (thesis 5.2.1, SCAAT updates) asks every limb's filter, for every blob,
where the limb would be at that blob's exposure time and how well the blob fits it. Each
question is a few dozen flops on 6-vectors and 6 x 6 matrices; written as numpy calls on such
small arrays, the per-call overhead (microseconds each) cost a hundred times the arithmetic and
made the tracker slower than the frame rate. These kernels do each question in one call, with the
same definitions as the array code they replace:

* :func:`project_point`: :func:`vreelab.camera.project_points_jacobian` for one point (the
  OpenCV pinhole camera with k1, k2, p1, p2, k3 distortion and its derivative);
* :func:`imm_propagate`: the interacting multiple model's mixing and time update of
  :meth:`vreelab.optical.MarkerFilter.predict` (:func:`vreelab.optical.transition_matrix`,
  :func:`vreelab.optical.process_noise`);
* :func:`combine`: the moment-matched mixture of the models;
* :func:`pixel_distance` and :func:`pixel_update`: the gate and the extended Kalman update of one
  camera's 2-D observation (:meth:`vreelab.optical.MarkerFilter.update_pixel`), in the Joseph
  form that filterpy's ``KalmanFilter.update`` uses.

Units: mm, s, px.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# The series of the integrated Ornstein-Uhlenbeck position noise for small dt / tau (see
# kalman.process_noise): (-1)^(n+1) (2^(n-1) - 2) / n! for n = 3 .. 13.
_SERIES = np.array([(-1) ** (n + 1) * (2 ** (n - 1) - 2) / math.factorial(n) for n in range(3, 14)])


@njit(cache=True, nogil=True)
def project_point(K, dist, R, t, point):  # pragma: no cover - compiled
    """Pixel of one world point and its derivative, as ``camera.project_points_jacobian``.

    Parameters
    ----------
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (5,)
        k1, k2, p1, p2, k3.
    R : ndarray of shape (3, 3)
    t : ndarray of shape (3,)
        World -> camera, mm.
    point : ndarray of shape (3,)
        World point, mm.

    Returns
    -------
    uv : ndarray of shape (2,)
        Pixels; NaN if the point is not in front of the camera.
    jacobian : ndarray of shape (2, 3)
        d(uv) / d(point), px / mm (NaN with uv).
    """
    uv = np.empty(2)
    jac = np.empty((2, 3))
    xc = R[0, 0] * point[0] + R[0, 1] * point[1] + R[0, 2] * point[2] + t[0]
    yc = R[1, 0] * point[0] + R[1, 1] * point[1] + R[1, 2] * point[2] + t[1]
    zc = R[2, 0] * point[0] + R[2, 1] * point[1] + R[2, 2] * point[2] + t[2]
    if not zc > 0:
        for k in range(2):
            uv[k] = np.nan
            for i in range(3):
                jac[k, i] = np.nan
        return uv, jac
    inv_z = 1.0 / zc
    x = xc * inv_z
    y = yc * inv_z
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    uv[0] = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    uv[1] = K[1, 1] * yd + K[1, 2]
    # d(distorted) / d(ideal) normalised coordinates
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    d00 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    d01 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    d11 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    # d(uv) / d(ideal): K[:2, :2] @ D
    a00 = K[0, 0] * d00 + K[0, 1] * d01
    a01 = K[0, 0] * d01 + K[0, 1] * d11
    a10 = K[1, 1] * d01
    a11 = K[1, 1] * d11
    # d(ideal) / d(camera frame) = [[1/z, 0, -x/z], [0, 1/z, -y/z]], then @ R
    for i in range(3):
        gx = inv_z * (R[0, i] - x * R[2, i])
        gy = inv_z * (R[1, i] - y * R[2, i])
        jac[0, i] = a00 * gx + a01 * gy
        jac[1, i] = a10 * gx + a11 * gy
    return uv, jac


@njit(cache=True, nogil=True)
def noise_blocks(dt, q, tau):  # pragma: no cover - compiled
    """The 3 x 3 blocks (q_pp, q_pv, q_vv) of ``process_noise(dt, q, tau)`` (each times identity)."""
    if math.isinf(tau):
        return q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
    x = dt / tau
    one = -math.expm1(-x)
    two = -math.expm1(-2 * x)
    if x < 0.1:  # the closed form of q_pp cancels for small x
        f = 0.0
        power = x * x
        for k in range(len(_SERIES)):
            power *= x
            f += _SERIES[k] * power
    else:
        f = x - 2 * one + 0.5 * two
    return q * tau**3 * f, 0.5 * q * tau**2 * one**2, 0.5 * q * tau * two


@njit(cache=True, nogil=True)
def imm_propagate(xs, Ps, mu, dt, q, tau, mean_hold_s, mean_move_s):  # pragma: no cover - compiled
    """IMM mixing and time update of the models over ``dt`` s.

    Parameters
    ----------
    xs : ndarray of shape (M, 6)
        Model means, mm and mm/s.
    Ps : ndarray of shape (M, 6, 6)
        Model covariances.
    mu : ndarray of shape (M,)
        Model probabilities (M = 2: hold, move).
    dt : float
        s, > 0.
    q : ndarray of shape (M,)
        Acceleration noise density of each model, mm^2/s^3.
    tau : float
        Velocity time constant, s (inf: constant velocity).
    mean_hold_s, mean_move_s : float
        Mean sojourn times of the two-state Markov switch, s.

    Returns
    -------
    xs : ndarray of shape (M, 6)
    Ps : ndarray of shape (M, 6, 6)
    mu : ndarray of shape (M,)
        The predicted model probabilities.
    """
    m = len(mu)
    a, b = 1.0 / mean_hold_s, 1.0 / mean_move_s
    stationary = np.array([b / (a + b), a / (a + b)])
    decay = math.exp(-(a + b) * dt)
    switch = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            switch[i, j] = stationary[j] + decay * ((1.0 if i == j else 0.0) - stationary[j])
    c = np.zeros(m)
    for j in range(m):
        for i in range(m):
            c[j] += mu[i] * switch[i, j]
    if math.isinf(tau):
        f_pv, f_vv = dt, 1.0
    else:
        f_pv, f_vv = -tau * math.expm1(-dt / tau), math.exp(-dt / tau)
    out_x = np.empty((m, 6))
    out_P = np.empty((m, 6, 6))
    x0 = np.empty(6)
    P0 = np.empty((6, 6))
    FP = np.empty((6, 6))
    for j in range(m):
        weight = np.empty(m)
        for i in range(m):
            weight[i] = switch[i, j] * mu[i] / max(c[j], 1e-300)
        # mixed initial condition of model j: a moment-matched mixture
        for k in range(6):
            x0[k] = 0.0
            for r in range(6):
                P0[k, r] = 0.0
        for i in range(m):
            for k in range(6):
                x0[k] += weight[i] * xs[i, k]
        for i in range(m):
            for r in range(6):
                d_r = xs[i, r] - x0[r]
                for s in range(6):
                    P0[r, s] += weight[i] * (Ps[i, r, s] + d_r * (xs[i, s] - x0[s]))
        # F = [[I, f_pv I], [0, f_vv I]]
        for r in range(3):
            out_x[j, r] = x0[r] + f_pv * x0[r + 3]
            out_x[j, r + 3] = f_vv * x0[r + 3]
        for r in range(3):
            for s in range(6):
                FP[r, s] = P0[r, s] + f_pv * P0[r + 3, s]
                FP[r + 3, s] = f_vv * P0[r + 3, s]
        q_pp, q_pv, q_vv = noise_blocks(dt, q[j], tau)
        for r in range(6):
            for s in range(3):
                out_P[j, r, s] = FP[r, s] + f_pv * FP[r, s + 3]
                out_P[j, r, s + 3] = f_vv * FP[r, s + 3]
        for r in range(3):
            out_P[j, r, r] += q_pp
            out_P[j, r, r + 3] += q_pv
            out_P[j, r + 3, r] += q_pv
            out_P[j, r + 3, r + 3] += q_vv
    return out_x, out_P, c


@njit(cache=True, nogil=True)
def combine(mu, xs, Ps):  # pragma: no cover - compiled
    """Moment-matched mean (6,) and covariance (6, 6) of the Gaussian mixture (xs, Ps) with weights mu."""
    m = len(mu)
    x = np.zeros(6)
    for i in range(m):
        for k in range(6):
            x[k] += mu[i] * xs[i, k]
    P = np.zeros((6, 6))
    for i in range(m):
        for r in range(6):
            d_r = xs[i, r] - x[r]
            for s in range(6):
                P[r, s] += mu[i] * (Ps[i, r, s] + d_r * (xs[i, s] - x[s]))
    return x, P


@njit(cache=True, nogil=True)
def _innovation(K, dist, R, t, x, P, uv, R_px):  # pragma: no cover - compiled
    """Innovation y (2,), its covariance S (2, 2) and the Jacobian J (2, 3) of a pixel at state x."""
    uv_pred, J = project_point(K, dist, R, t, x[:3])
    y = np.empty(2)
    y[0] = uv[0] - uv_pred[0]
    y[1] = uv[1] - uv_pred[1]
    S = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            s = R_px[a, b]
            for r in range(3):
                for c in range(3):
                    s += J[a, r] * P[r, c] * J[b, c]
            S[a, b] = s
    return y, S, J


@njit(cache=True, nogil=True)
def pixel_distance(K, dist, R, t, xs, Ps, uv, R_px):  # pragma: no cover - compiled
    """Smallest Mahalanobis distance (not squared) of pixel ``uv`` (2,) over the models (xs, Ps).

    inf where every model's prediction lies behind the camera.
    """
    best = np.inf
    for j in range(len(xs)):
        y, S, _ = _innovation(K, dist, R, t, xs[j], Ps[j], uv, R_px)
        if not (math.isfinite(y[0]) and math.isfinite(y[1])):
            continue
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        d2 = (S[1, 1] * y[0] * y[0] - (S[0, 1] + S[1, 0]) * y[0] * y[1] + S[0, 0] * y[1] * y[1]) / det
        best = min(best, math.sqrt(d2))
    return best


@njit(cache=True, nogil=True)
def pixel_update(K, dist, R, t, xs, Ps, mu, uv, R_px):  # pragma: no cover - compiled
    """Extended Kalman update of every model with pixel ``uv`` and the IMM probability update.

    Returns
    -------
    xs : ndarray of shape (M, 6)
    Ps : ndarray of shape (M, 6, 6)
        Joseph form ``(I - K H) P (I - K H)' + K R K'``.
    mu : ndarray of shape (M,)
    ok : bool
        False (and copies of the inputs returned) if a model's prediction lies behind the camera.
    """
    m = len(mu)
    out_x = xs.copy()
    out_P = Ps.copy()
    log_likelihood = np.empty(m)
    for j in range(m):
        y, S, J = _innovation(K, dist, R, t, xs[j], Ps[j], uv, R_px)
        if not (math.isfinite(y[0]) and math.isfinite(y[1])):
            return out_x, out_P, mu.copy(), False
        P = Ps[j]
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        Si = np.empty((2, 2))
        Si[0, 0], Si[0, 1], Si[1, 0], Si[1, 1] = S[1, 1] / det, -S[0, 1] / det, -S[1, 0] / det, S[0, 0] / det
        d2 = y[0] * (Si[0, 0] * y[0] + Si[0, 1] * y[1]) + y[1] * (Si[1, 0] * y[0] + Si[1, 1] * y[1])
        log_likelihood[j] = -0.5 * (d2 + math.log(det) + 2 * math.log(2 * math.pi))
        # H = [J, 0]: P H' is P[:, :3] J' (6, 2); the gain K = P H' S^-1
        PHt = np.zeros((6, 2))
        for r in range(6):
            for a in range(2):
                for c in range(3):
                    PHt[r, a] += P[r, c] * J[a, c]
        gain = np.empty((6, 2))
        for r in range(6):
            for a in range(2):
                gain[r, a] = PHt[r, 0] * Si[0, a] + PHt[r, 1] * Si[1, a]
        for r in range(6):
            out_x[j, r] = xs[j, r] + gain[r, 0] * y[0] + gain[r, 1] * y[1]
        I_KH = np.zeros((6, 6))
        for r in range(6):
            I_KH[r, r] = 1.0
            for c in range(3):
                I_KH[r, c] -= gain[r, 0] * J[0, c] + gain[r, 1] * J[1, c]
        # Joseph form (I - K H) P (I - K H)' + K R K' (hand-written products: no BLAS to compile)
        A = np.zeros((6, 6))
        for r in range(6):
            for c in range(6):
                acc = 0.0
                for k in range(6):
                    acc += I_KH[r, k] * P[k, c]
                A[r, c] = acc
        for r in range(6):
            for c in range(6):
                acc = 0.0
                for k in range(6):
                    acc += A[r, k] * I_KH[c, k]
                for a in range(2):
                    for b in range(2):
                        acc += gain[r, a] * R_px[a, b] * gain[c, b]
                out_P[j, r, c] = acc
    top = log_likelihood[0]
    for j in range(1, m):
        top = max(top, log_likelihood[j])
    w = np.empty(m)
    total = 0.0
    for j in range(m):
        w[j] = mu[j] * math.exp(log_likelihood[j] - top)
        total += w[j]
    for j in range(m):
        w[j] /= total
    return out_x, out_P, w, True
