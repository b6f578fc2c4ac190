"""Figures of merit, reported the way the design's "Honest figures" asks (thesis 6.2).

Positions: the thesis' "±" is ambiguous (its 3-D ±0.8 mm is not the root-sum-square of
its axes, 6.2.2), so a position's jitter is given three ways: the per-axis
standard deviation, the per-axis half-range, and the 3-D RMS deviation from
the mean. Orientations (6.2.3): BROAD's error metric (Laidig et al., "BROAD - A Benchmark for
Robust Inertial Orientation Estimation", Data 6(7), 2021)
and the design's per-axis jitter of a resting tracker.
"""

from __future__ import annotations

import numpy as np

from .rotations import quat_conjugate, quat_mean, quat_multiply, rotvec_from_quat


def jitter_statistics(positions) -> dict:
    """Jitter of a resting point's positions.

    Parameters
    ----------
    positions : array_like of shape (N, 3)
        mm; rows with NaN are left out.

    Returns
    -------
    dict
        ``std_mm`` (3,), ``half_range_mm`` (3,), ``rms_3d_mm`` (RMS distance from the
        mean), ``mean_mm`` (3,), ``distinct_values`` (3,) (how many different values per
        axis, to 1e-6 mm: the thesis' "2-3 discrete bins"), ``n``.
    """
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        raise ValueError(f"positions: need at least two finite positions, got {len(p)}")
    mean = p.mean(axis=0)
    return {
        "std_mm": p.std(axis=0, ddof=1),
        "half_range_mm": 0.5 * np.ptp(p, axis=0),
        "rms_3d_mm": float(np.sqrt(np.mean(np.sum((p - mean) ** 2, axis=1)))),
        "mean_mm": mean,
        "distinct_values": np.array([len(np.unique(np.round(p[:, k], 6))) for k in range(3)]),
        "n": len(p),
    }


def error_statistics(estimates, truth) -> dict:
    """Error of estimates against ground truth.

    Parameters
    ----------
    estimates, truth : array_like of shape (N, 3)
        mm; rows with NaN in the estimate are left out (and counted).

    Returns
    -------
    dict
        ``rms_mm`` (3-D), ``p95_mm``, ``bias_mm`` (3,), ``rms_axis_mm`` (3,), ``n``, ``missing``.
    """
    e = np.asarray(estimates, float).reshape(-1, 3) - np.asarray(truth, float).reshape(-1, 3)
    ok = np.all(np.isfinite(e), axis=1)
    e = e[ok]
    if not len(e):
        raise ValueError("estimates: no finite estimate")
    d = np.linalg.norm(e, axis=1)
    return {"rms_mm": float(np.sqrt(np.mean(d**2))), "p95_mm": float(np.percentile(d, 95)),
            "bias_mm": e.mean(axis=0), "rms_axis_mm": np.sqrt(np.mean(e**2, axis=0)),
            "n": int(ok.sum()), "missing": int((~ok).sum())}


def orientation_errors(q_est, q_true):
    """BROAD's orientation errors (Laidig et al. 2021), rad, each of shape (N,).

    q_err = q_est * conj(q_true); total error 2 acos|w|, heading error
    2 atan|z / w|, inclination error 2 acos sqrt(w^2 + z^2).

    Parameters
    ----------
    q_est, q_true : array_like of shape (N, 4), (w, x, y, z), sensor to the same world frame

    Returns
    -------
    total, heading, inclination : ndarray of shape (N,), rad (NaN where q_true is NaN)
    """
    e = quat_multiply(q_est, quat_conjugate(q_true))
    w = np.abs(e[:, 0])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    heading = 2.0 * np.arctan(np.abs(e[:, 3]) / np.maximum(w, 1e-300))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    return total, heading, inclination


def rest_deviation(q):
    """Rotation vectors (N, 3), rad, of mean(q)^-1 * q: a resting tracker's deviation per axis.

    Parameters
    ----------
    q : array_like of shape (N, 4), a resting tracker's orientations
    """
    q = np.asarray(q, float)
    return rotvec_from_quat(quat_multiply(quat_conjugate(quat_mean(q)), q))


def rest_jitter(q):
    """Per-axis jitter (3,), rad: std of the rotation vector of mean(q)^-1 * q (the design's rule).

    Parameters
    ----------
    q : array_like of shape (N, 4), a resting tracker's orientations
    """
    return rest_deviation(q).std(axis=0)
