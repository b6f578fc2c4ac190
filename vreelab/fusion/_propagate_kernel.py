"""The compiled propagation step of :class:`vreelab.fusion.FusionFilter` (numba).

One interval between two IMU readings: the nominal state integrated with the interval's mean rate
and the trapezoid of its accelerations turned to the world, and the error state's covariance
through the transition of Solà ("Quaternion kinematics for the error-state Kalman filter", 2017,
eq. 269) with the interval's midpoint rotation. The filter calls it for every IMU sample and again
for the samples after a late fix (its roll-back), so it is compiled: the numpy version of the same
arithmetic spent most of its time in small-array overheads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@njit(cache=True)
def rodrigues(phi):
    """Rotation matrix (3, 3) of the rotation vector phi (3,), rad."""
    angle = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    K = _skew(phi)
    K2 = K @ K
    if angle < 1e-8:
        return np.eye(3) + K + 0.5 * K2
    return np.eye(3) + (math.sin(angle) / angle) * K + ((1.0 - math.cos(angle)) / (angle * angle)) * K2


@njit(cache=True)
def quat_matrix(q):
    """Rotation matrix (3, 3) of one unit quaternion (4,) w x y z."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@njit(cache=True)
def quat_step(q, phi):
    """q * exp(phi) for one quaternion (4,) and rotation vector phi (3,), rad; unit, w >= 0."""
    angle = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    c = math.cos(0.5 * angle)
    k = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
    bw, bx, by, bz = c, k * phi[0], k * phi[1], k * phi[2]
    aw, ax, ay, az = q[0], q[1], q[2], q[3]
    out = np.array([aw * bw - ax * bx - ay * by - az * bz,
                    aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw])
    norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    out /= norm
    if out[0] < 0:
        out = -out
    return out


@njit(cache=True)
def propagate(p, v, q, b_a, b_g, P, dt, g0, a0, g1, a1, gravity, q_rate, blind, blind_acc, blind_rate):
    """One interval of ``dt`` s with readings (g0, a0) at its start and (g1, a1) at its end.

    Parameters: the nominal state ``p`` (3,) mm, ``v`` (3,) mm/s, ``q`` (4,), ``b_a`` (3,) mm/s^2,
    ``b_g`` (3,) rad/s (the lever arm, the last three error states, does not move), the covariance
    ``P`` (n, n), n = len(q_rate); readings rad/s and mm/s^2; ``gravity`` (3,) mm/s^2 in the world;
    ``q_rate`` (n,) the process noise per second; ``blind``: the readings are
    a guess, the covariance grows as for an unknown acceleration ``blind_acc`` mm/s^2 and rate
    ``blind_rate`` rad/s. Returns the new ``p, v, q, P``.
    """
    w = 0.5 * (g0 + g1) - b_g
    f0 = a0 - b_a
    f1 = a1 - b_a
    R0 = quat_matrix(q)
    dR = rodrigues(w * dt)
    R1 = R0 @ dR
    a = 0.5 * (R0 @ f0 + R1 @ f1) + gravity
    p_new = p + v * dt + 0.5 * a * dt * dt
    v_new = v + a * dt
    q_new = quat_step(q, w * dt)
    Rm = R0 @ rodrigues(0.5 * w * dt)
    dv_dtheta = -(Rm @ _skew(0.5 * (f0 + f1))) * dt
    F = np.eye(len(q_rate))
    for i in range(3):
        F[i, 3 + i] = dt
        F[6 + i, 12 + i] = -dt
        for j in range(3):
            F[3 + i, 6 + j] = dv_dtheta[i, j]
            F[3 + i, 9 + j] = -Rm[i, j] * dt
            F[i, 6 + j] = 0.5 * dt * dv_dtheta[i, j]
            F[i, 9 + j] = -0.5 * dt * dt * Rm[i, j]
            F[6 + i, 6 + j] = dR[j, i]
    P_new = F @ P @ F.T
    for i in range(len(q_rate)):
        P_new[i, i] += q_rate[i] * dt
    if blind:
        for i in range(3):
            P_new[i, i] += (0.5 * blind_acc * dt * dt) ** 2
            P_new[3 + i, 3 + i] += (blind_acc * dt) ** 2
            P_new[6 + i, 6 + i] += (blind_rate * dt) ** 2
    return p_new, v_new, q_new, P_new
