"""Quaternions and rotations over arrays, shared by the inertial filters, the simulator and the plots.

Quaternions are (w, x, y, z), Hamilton product, unit for rotations; ``q`` rotates vectors of
the frame it starts from into the frame it ends in (``q_sensor_to_enu`` turns sensor-frame
vectors into East-North-Up, DESIGN "Conventions"). Rotation vectors are in rad. The orientation
of a tracker from one accelerometer and magnetometer sample (TRIAD) is here too: the start of
the orientation filters (thesis 5.2.3, "Initialization").
"""

from __future__ import annotations

import math

import numpy as np


def skew(v):
    """The cross-product matrix of ``v`` (..., 3): ``skew(a) @ b == cross(a, b)``, shape (..., 3, 3)."""
    v = np.asarray(v, float)
    if v.shape == (3,):  # one vector (the filters' per-sample case): built directly, many times faster
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def quat_multiply(p, q):
    """Hamilton product p * q of quaternions (w, x, y, z), shapes (..., 4) broadcast."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def quat_conjugate(q):
    """Conjugate (the inverse of a unit quaternion), shape (..., 4)."""
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    """Unit quaternions with w >= 0 (the same rotation), shape (..., 4)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_rotate(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4): q * v * conj(q)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + q[..., :1] * t + np.cross(u, t)


def quat_from_rotvec(r):
    """Quaternions (..., 4) from rotation vectors r (..., 3), rad."""
    r = np.asarray(r, float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), scale * r], axis=-1)


def rotvec_from_quat(q):
    """Rotation vectors (..., 3), rad, of quaternions (..., 4) (the shorter rotation)."""
    q = quat_normalize(q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return scale * q[..., 1:]


def quat_from_matrix(R):
    """Unit quaternion (4,) of a rotation matrix R (3, 3) (Shepperd's method)."""
    R = np.asarray(R, float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    values = [trace, R[0, 0], R[1, 1], R[2, 2]]
    i = int(np.argmax(values))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def quat_mean(q):
    """Mean rotation (4,) of quaternions (N, 4): the principal eigenvector of sum q q^T (Markley)."""
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0:
        raise ValueError(f"q: expected an (N, 4) array with N >= 1, got shape {q.shape}")
    _, vectors = np.linalg.eigh(q.T @ q)
    return quat_normalize(vectors[:, -1])


def orientation_from_vectors(acc, mag=None):
    """Sensor-to-ENU quaternion (4,) from one accelerometer and magnetometer sample (TRIAD).

    The accelerometer at rest measures "up" in the sensor frame; the
    magnetometer's component perpendicular to it points north. Without a
    usable magnetometer sample the heading is chosen so that the sensor's
    x axis points east (projected).

    Parameters
    ----------
    acc : array_like of shape (3,), m/s^2
    mag : array_like of shape (3,), uT, or None

    Returns
    -------
    ndarray of shape (4,), w x y z, sensor to ENU.
    """
    up = np.asarray(acc, float)
    norm = np.linalg.norm(up)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("acc: need a finite, non-zero accelerometer sample")
    up = up / norm
    east = None
    if mag is not None:
        east = np.cross(np.asarray(mag, float), up)
        if not np.all(np.isfinite(east)) or np.linalg.norm(east) < 1e-6 * max(np.linalg.norm(mag), 1e-30):
            east = None
    if east is None:
        # Heading undefined: take the sensor axis least aligned with up as the east direction.
        axis = np.eye(3)[int(np.argmin(np.abs(up)))]
        east = axis - up * (axis @ up)
    east = east / np.linalg.norm(east)
    north = np.cross(up, east)
    return quat_from_matrix(np.stack([east, north, up]))
