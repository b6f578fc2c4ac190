"""Figures of merit, reported the way the design's "Honest figures" asks.

The thesis' "±" is ambiguous (its 3-D ±0.8 mm is not the root-sum-square of
its axes, 6.2.2), so a position's jitter is given three ways: the per-axis
standard deviation, the per-axis half-range, and the 3-D RMS deviation from
the mean.
"""

from __future__ import annotations

import numpy as np

AXES = ("x", "y", "z")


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
