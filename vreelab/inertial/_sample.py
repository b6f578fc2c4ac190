"""Checks of one IMU sample and of a saved filter state, shared by the orientation filters (thesis 5.2.3)."""

from __future__ import annotations

import math

import numpy as np

from .._state import check_state

#: A vector whose squared norm (in the filter's arithmetic) is below this has no usable
#: direction: it counts as invalid (normalising it could divide by zero).
MIN_NORM_SQ = 1e-12


def check_dtype(dtype: str):
    """The scalar type of a filter's arithmetic: ``numpy.float32`` for "float32", ``float`` for "float64"."""
    if dtype not in ("float32", "float64"):
        raise ValueError(f"dtype: expected 'float32' or 'float64', got {dtype!r}")
    return np.float32 if dtype == "float32" else float


def as_batch(gyr, acc, mag, dt):
    """The arrays of a batch, checked: gyr, acc (N, 3), mag (N, 3) or None, dt (N,)."""
    gyr = np.asarray(gyr, float)
    acc = np.asarray(acc, float)
    if gyr.ndim != 2 or gyr.shape[1] != 3:
        raise ValueError(f"gyr: expected shape (N, 3), got {gyr.shape}")
    if acc.shape != gyr.shape:
        raise ValueError(f"acc: expected shape {gyr.shape} like gyr, got {acc.shape}")
    if mag is not None:
        mag = np.asarray(mag, float)
        if mag.shape != gyr.shape:
            raise ValueError(f"mag: expected shape {gyr.shape} like gyr, got {mag.shape}")
    dt = np.broadcast_to(np.asarray(dt, float), (len(gyr),))
    return gyr, acc, mag, dt


def positive_dt(dt) -> float | None:
    """A sample's time step as a float, or None when it is not a finite positive number."""
    try:
        value = float(dt)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) and value > 0.0 else None


def check_dtype_state(state, kind: str, dtype: str, keys) -> dict:
    """A state saved by ``kind.state()``: a dict with every key and the filter's ``dtype``.

    Raises
    ------
    ValueError
        Naming the key that is missing, or the dtype that differs.
    """
    check_state(state, kind, ("dtype", *keys))
    if state["dtype"] != dtype:
        raise ValueError(f"state: dtype: saved by a {state['dtype']!r} filter, this one is {dtype!r}")
    return state


def run_batch(update, gyr, acc, mag, dt) -> np.ndarray:
    """``update(gyr, acc, mag, dt)`` over the samples of a batch, in order.

    Returns
    -------
    ndarray of shape (N, 4)
        The quaternion after each sample, w x y z, sensor to ENU.
    """
    gyr, acc, mag, dt = as_batch(gyr, acc, mag, dt)
    out = np.empty((len(gyr), 4))
    for i in range(len(gyr)):
        out[i] = update(gyr[i], acc[i], None if mag is None else mag[i], dt[i])
    return out
