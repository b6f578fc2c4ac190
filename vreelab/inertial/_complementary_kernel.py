"""The compiled step of :class:`vreelab.inertial.ComplementaryFilter` (numba), one function for
``update`` and ``update_batch``, so that both give the same numbers bit for bit.

The arithmetic is scalar and in the filter's type ``T`` (float32 or float64: the state and
constant arrays carry it), line by line as in the firmware's C core
(``firmware/vreetracker/vree_fusion.c``). Comparisons that the core makes in double (a sample
against the sensor ranges, the time step against ``max_dt_s``, the rest time against
``rest_min_s`` for "at rest") are made here in double too; all others in ``T``.

State: ``s`` (NS,) of ``T`` (quaternion, bias, low-pass, rest and magnetic-reference states,
slots ``S_*``) and ``n`` (NN,) int64 (counters, flags and the skip counts, slots ``N_*``).
Constants: ``c`` (NC,) of ``T`` and ``c64`` (NC64,) float64 (slots ``C_*``, ``D_*``), built by
:func:`constants` from the parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from ._sample import MIN_NORM_SQ

# ---------------------------------------------------------------- state slots
S_Q, S_BIAS, S_U, S_Y, S_RG, S_RA, S_RM = 0, 4, 7, 10, 13, 16, 19
(S_REST_TIME, S_SINCE_REST, S_MAG_NORM, S_MAG_DIP, S_REF_NORM, S_REF_DIP, S_CAND_NORM, S_CAND_DIP,
 S_CAND_TIME, S_UNDISTURBED, S_DISTURBED) = range(22, 33)
NS = 33
(N_REST_COUNT, N_MAG_COUNT, N_ACC_COUNT, N_STARTED, N_RESTARTED, N_STILL_SINCE_START, N_GYR_STARTED,
 N_MAG_STARTED) = range(8)
N_SKIP = 8  # then one count per reason of SKIP_REASONS, in its order
(K_DT_INVALID, K_DT_JUMP, K_GYR_INVALID, K_GYR_SATURATED, K_ACC_INVALID, K_ACC_SATURATED, K_MAG_INVALID,
 K_MAG_SATURATED, K_MAG_DISTURBED, K_Q_NONFINITE) = range(N_SKIP, N_SKIP + 10)
NN = N_SKIP + 10

# ---------------------------------------------------------------- constant slots
(C_TAU_ACC, C_TAU_MAG, C_BIAS_CLIP, C_TAU_BIAS_REST, C_TAU_BIAS_FAST, C_TAU_BIAS_SPAN, C_BIAS_FORGET,
 C_REST_GYR_SQ, C_REST_ACC_SQ, C_REST_MIN, C_TAU_REST, C_MAG_NORM_TOL, C_MAG_DIP_TOL, C_TAU_MAG_CURRENT,
 C_TAU_MAG_REFERENCE, C_MAG_MIN_UNDISTURBED, C_MAG_NEW_FIELD, C_MAG_MAX_REJECTION, C_MAG_REJECTION_FACTOR,
 C_MAG_REST_FACTOR, C_MAX_DT, C_SQRT2, C_ZERO, C_ONE, C_TWO, C_HALF, C_QUARTER, C_MIN_NORM_SQ, C_TINY_ANGLE,
 C_EPS, C_NEVER) = range(31)
NC = 31
D_GYR_RANGE, D_ACC_RANGE, D_MAG_RANGE, D_MAX_DT, D_REST_MIN, D_GYR_LIMIT, D_ACC_LIMIT = range(7)
NC64 = 7


def constants(p, dtype) -> tuple[np.ndarray, np.ndarray]:
    """The constant arrays of parameters ``p`` (ComplementaryParameters) for arithmetic ``dtype``."""
    values = [p.tau_acc_s, p.tau_mag_s, p.bias_clip_rad_s, p.tau_bias_rest_s, p.tau_bias_motion_fast_s,
              p.tau_bias_motion_slow_s - p.tau_bias_motion_fast_s, p.bias_forget_s, p.rest_gyr_rad_s ** 2,
              p.rest_acc_m_s2 ** 2, p.rest_min_s, p.tau_rest_s, p.mag_norm_tolerance, p.mag_dip_tolerance_rad,
              p.tau_mag_current_s, p.tau_mag_reference_s, p.mag_min_undisturbed_s, p.mag_new_field_s,
              p.mag_max_rejection_s, p.mag_rejection_factor, p.mag_rest_factor, p.max_dt_s, math.sqrt(2.0),
              0.0, 1.0, 2.0, 0.5, 0.25, MIN_NORM_SQ, 1e-12, 1e-6, 1e6]
    c64 = [p.gyr_range_rad_s, p.acc_range_m_s2, p.mag_range_ut, p.max_dt_s, p.rest_min_s,
           p.gyr_range_rad_s * p.range_margin, p.acc_range_m_s2 * p.range_margin]
    return np.array(values, dtype), np.array(c64, np.float64)


def initial_state(dtype) -> tuple[np.ndarray, np.ndarray]:
    """The state arrays of a filter that has not started (``reset``)."""
    s = np.zeros(NS, dtype)
    n = np.zeros(NN, np.int64)
    reset(s, n)
    return s, n


# ---------------------------------------------------------------- helpers
def _cast(x, like):
    """x in the floating type of ``like`` (compiled only)."""
    raise NotImplementedError


@overload(_cast)
def _cast_overload(x, like):
    if like == types.float32:
        return lambda x, like: np.float32(x)
    return lambda x, like: np.float64(x)


@njit(cache=True)
def _pmin(a, b):
    # Python's min(a, b): the first argument unless the second is smaller.
    return b if b < a else a


@njit(cache=True)
def _pmax(a, b):
    return b if b > a else a


@njit(cache=True)
def reset(s, n):
    """Forget the state except the skip counts."""
    for i in range(NS):
        s[i] = 0.0
    s[S_Q] = 1.0
    s[S_SINCE_REST] = 1e6  # never at rest yet: a large number
    for i in range(N_SKIP):
        n[i] = 0
    n[N_ACC_COUNT] = 1
    n[N_STILL_SINCE_START] = 1


@njit(cache=True)
def _rotate(s, q, x, y, z, c):
    """v' = q v q* for the unit quaternion in s[q:q + 4]."""
    return _rotate_by(s[q], s[q + 1], s[q + 2], s[q + 3], x, y, z, c)


@njit(cache=True)
def _rotate_by(w, a, b, d, x, y, z, c):
    """v' = q v q* for the unit quaternion (w, a, b, d)."""
    two = c[C_TWO]
    tx = two * (b * z - d * y)
    ty = two * (d * x - a * z)
    tz = two * (a * y - b * x)
    return (x + w * tx + (b * tz - d * ty),
            y + w * ty + (d * tx - a * tz),
            z + w * tz + (a * ty - b * tx))


@njit(cache=True)
def _set_normalized(s, q0, q1, q2, q3, c):
    recip = c[C_ONE] / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3] = q0 * recip, q1 * recip, q2 * recip, q3 * recip


@njit(cache=True)
def _normalized(q0, q1, q2, q3, c):
    recip = c[C_ONE] / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 * recip, q1 * recip, q2 * recip, q3 * recip


@njit(cache=True)
def _turn(s, w, a, b, d, c):
    """Apply the world-frame correction (w, a, b, d) to q and to the low-pass states."""
    q0, q1, q2, q3 = s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]
    _set_normalized(s, w * q0 - a * q1 - b * q2 - d * q3,
                    w * q1 + a * q0 + b * q3 - d * q2,
                    w * q2 - a * q3 + b * q0 + d * q1,
                    w * q3 + a * q2 - b * q1 + d * q0, c)
    for base in (S_U, S_Y):
        x, y, z = _rotate_by(w, a, b, d, s[base], s[base + 1], s[base + 2], c)
        s[base], s[base + 1], s[base + 2] = x, y, z


@njit(cache=True)
def _from_vectors(s, ax, ay, az, has_m, mx, my, mz, c):
    """Scalar TRIAD into s[S_Q:]: rows of the sensor-to-ENU matrix are east = mag x up,
    north = up x east, up; then Shepperd's method."""
    zero, one, two = c[C_ZERO], c[C_ONE], c[C_TWO]
    r = one / math.sqrt(ax * ax + ay * ay + az * az)
    ux, uy, uz = ax * r, ay * r, az * r  # up, sensor frame
    ex = ey = ez = norm_m = zero
    if has_m:
        ex, ey, ez = my * uz - mz * uy, mz * ux - mx * uz, mx * uy - my * ux  # mag x up = east
        norm_m = math.sqrt(mx * mx + my * my + mz * mz)
    norm_e = math.sqrt(ex * ex + ey * ey + ez * ez)
    if not has_m or norm_e < c[C_EPS] * norm_m:
        # Heading undefined: the sensor axis least aligned with up, made horizontal, is east.
        if abs(ux) <= abs(uy) and abs(ux) <= abs(uz):
            ex, ey, ez = one - ux * ux, zero - ux * uy, zero - ux * uz
        elif abs(uy) <= abs(uz):
            ex, ey, ez = zero - uy * ux, one - uy * uy, zero - uy * uz
        else:
            ex, ey, ez = zero - uz * ux, zero - uz * uy, one - uz * uz
        norm_e = math.sqrt(ex * ex + ey * ey + ez * ez)
    ex, ey, ez = ex / norm_e, ey / norm_e, ez / norm_e
    nx, ny, nz = uy * ez - uz * ey, uz * ex - ux * ez, ux * ey - uy * ex  # north = up x east
    trace = ex + ny + uz
    if trace >= ex and trace >= ny and trace >= uz:
        sq = two * math.sqrt(one + trace)
        q0, q1, q2, q3 = c[C_QUARTER] * sq, (uy - nz) / sq, (ez - ux) / sq, (nx - ey) / sq
    elif ex >= ny and ex >= uz:
        sq = two * math.sqrt(one + ex - ny - uz)
        q0, q1, q2, q3 = (uy - nz) / sq, c[C_QUARTER] * sq, (ey + nx) / sq, (ez + ux) / sq
    elif ny >= uz:
        sq = two * math.sqrt(one + ny - ex - uz)
        q0, q1, q2, q3 = (ez - ux) / sq, (ey + nx) / sq, c[C_QUARTER] * sq, (nz + uy) / sq
    else:
        sq = two * math.sqrt(one + uz - ex - ny)
        q0, q1, q2, q3 = (nx - ey) / sq, (ez + ux) / sq, (nz + uy) / sq, c[C_QUARTER] * sq
    if q0 < zero:
        q0, q1, q2, q3 = -q0, -q1, -q2, -q3
    _set_normalized(s, q0, q1, q2, q3, c)


@njit(cache=True)
def _start(s, n, ax, ay, az, has_m, mx, my, mz, c):
    _from_vectors(s, ax, ay, az, has_m, mx, my, mz, c)
    ex, ey, ez = _rotate(s, S_Q, ax, ay, az, c)
    s[S_U], s[S_U + 1], s[S_U + 2] = ex, ey, ez
    s[S_Y], s[S_Y + 1], s[S_Y + 2] = ex, ey, ez
    s[S_RA], s[S_RA + 1], s[S_RA + 2] = ax, ay, az
    n[N_STARTED] = 1


@njit(cache=True)
def _start_mag(s, n, mx, my, mz, c):
    vx, vy, vz = _rotate(s, S_Q, mx, my, mz, c)
    norm = math.sqrt(vx * vx + vy * vy + vz * vz)
    dip = -math.asin(_pmax(-c[C_ONE], _pmin(c[C_ONE], vz / norm)))
    s[S_MAG_NORM] = s[S_REF_NORM] = s[S_CAND_NORM] = norm
    s[S_MAG_DIP] = s[S_REF_DIP] = s[S_CAND_DIP] = dip
    s[S_UNDISTURBED] = c[C_MAG_MIN_UNDISTURBED]
    if not n[N_MAG_STARTED]:
        s[S_RM], s[S_RM + 1], s[S_RM + 2] = mx, my, mz
    n[N_MAG_STARTED] = 1


@njit(cache=True)
def _restart(s, n, c):
    """Still since the start: restart from the averaged samples (the rest low-passes)."""
    ax, ay, az = s[S_RA], s[S_RA + 1], s[S_RA + 2]
    mx, my, mz = s[S_RM], s[S_RM + 1], s[S_RM + 2]
    bx, by, bz = s[S_RG], s[S_RG + 1], s[S_RG + 2]
    has_m = n[N_MAG_STARTED] != 0
    _start(s, n, ax, ay, az, has_m, mx, my, mz, c)
    if has_m:
        _start_mag(s, n, mx, my, mz, c)
        n[N_MAG_COUNT] = 0
    n[N_ACC_COUNT] = 1
    s[S_BIAS], s[S_BIAS + 1], s[S_BIAS + 2] = bx, by, bz
    n[N_REST_COUNT] = 0
    n[N_RESTARTED] = 1


@njit(cache=True)
def _learn_bias(s, rx, ry, rz, c):
    """Bias from a world-frame correction (rx, ry, rz), rad: the gyroscope drifted by minus it."""
    w, a, b, d = s[S_Q], -s[S_Q + 1], -s[S_Q + 2], -s[S_Q + 3]
    sx, sy, sz = _rotate_by(w, a, b, d, rx, ry, rz, c)
    tau = c[C_TAU_BIAS_FAST] + c[C_TAU_BIAS_SPAN] * math.exp(-s[S_SINCE_REST] / c[C_BIAS_FORGET])
    kb = c[C_ONE] / tau
    clip = c[C_BIAS_CLIP]
    s[S_BIAS] = _pmax(-clip, _pmin(clip, s[S_BIAS] - kb * sx))
    s[S_BIAS + 1] = _pmax(-clip, _pmin(clip, s[S_BIAS + 1] - kb * sy))
    s[S_BIAS + 2] = _pmax(-clip, _pmin(clip, s[S_BIAS + 2] - kb * sz))


@njit(cache=True)
def _at_rest(s, c64):
    return np.float64(s[S_REST_TIME]) >= c64[D_REST_MIN]


@njit(cache=True)
def _finite(s):
    for i in range(NS):
        if not math.isfinite(s[i]):
            return False
    return True


@njit(cache=True)
def _check(n, v, i, limit, invalid, saturated, use_saturated):
    """Sensor sample v[i] (3,) float64: 1 when usable (counted), else 0."""
    x, y, z = v[i, 0], v[i, 1], v[i, 2]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        n[invalid] += 1
        return False
    if abs(x) >= limit or abs(y) >= limit or abs(z) >= limit:
        n[saturated] += 1
        return use_saturated
    return True


@njit(cache=True)
def _clip(x, limit, like):
    """x (float64) within +-limit (float64), in the type of ``like``."""
    if x > limit:
        return _cast(limit, like)
    if x < -limit:
        return _cast(-limit, like)
    return _cast(x, like)


@njit(cache=True)
def step(s, n, c, c64, gyr, acc, mag, present, i, dt_value, previous):
    """One sample: row i of gyr, acc, mag (N, 3) float64 (rad/s, m/s^2, uT), present (N, 3) bool
    (gyr, acc, mag given), dt_value float64 s; previous: scratch (NS,) of T."""
    if not (math.isfinite(dt_value) and dt_value > 0.0):
        n[K_DT_INVALID] += 1
        return
    jump = dt_value > c64[D_MAX_DT]
    if jump:
        n[K_DT_JUMP] += 1
        dt_value = c64[D_MAX_DT]
    zero = c[C_ZERO]
    one = c[C_ONE]
    dt = _cast(dt_value, zero)
    has_g = present[i, 0] and _check(n, gyr, i, c64[D_GYR_RANGE], K_GYR_INVALID, K_GYR_SATURATED, True)
    has_a = present[i, 1] and _check(n, acc, i, c64[D_ACC_RANGE], K_ACC_INVALID, K_ACC_SATURATED, True)
    has_m = present[i, 2] and _check(n, mag, i, c64[D_MAG_RANGE], K_MAG_INVALID, K_MAG_SATURATED, False)
    lg, la = c64[D_GYR_LIMIT], c64[D_ACC_LIMIT]
    gx, gy, gz = _clip(gyr[i, 0], lg, zero), _clip(gyr[i, 1], lg, zero), _clip(gyr[i, 2], lg, zero)
    ax, ay, az = _clip(acc[i, 0], la, zero), _clip(acc[i, 1], la, zero), _clip(acc[i, 2], la, zero)
    mx, my, mz = _cast(mag[i, 0], zero), _cast(mag[i, 1], zero), _cast(mag[i, 2], zero)
    if has_a and not (ax * ax + ay * ay + az * az >= c[C_MIN_NORM_SQ]):
        n[K_ACC_INVALID] += 1
        has_a = False
    if has_m and not (mx * mx + my * my + mz * mz >= c[C_MIN_NORM_SQ]):
        n[K_MAG_INVALID] += 1
        has_m = False
    if not n[N_STARTED]:
        if not has_a:
            return
        _start(s, n, ax, ay, az, has_m, mx, my, mz, c)
        if has_m:
            _start_mag(s, n, mx, my, mz, c)
        if not _finite(s):
            n[K_Q_NONFINITE] += 1
            reset(s, n)
        return
    for k in range(NS):
        previous[k] = s[k]
    counts = (n[N_REST_COUNT], n[N_MAG_COUNT], n[N_ACC_COUNT], n[N_STARTED], n[N_RESTARTED],
              n[N_STILL_SINCE_START], n[N_GYR_STARTED], n[N_MAG_STARTED])

    # 2. strapdown integration
    if has_g and not jump:
        wx, wy, wz = gx - s[S_BIAS], gy - s[S_BIAS + 1], gz - s[S_BIAS + 2]
        norm = math.sqrt(wx * wx + wy * wy + wz * wz)
        angle = norm * dt
        if angle > c[C_TINY_ANGLE]:
            sn = math.sin(c[C_HALF] * angle) / norm
            cs = math.cos(c[C_HALF] * angle)
            rx, ry, rz = wx * sn, wy * sn, wz * sn
            q0, q1, q2, q3 = s[S_Q], s[S_Q + 1], s[S_Q + 2], s[S_Q + 3]
            _set_normalized(s, q0 * cs - q1 * rx - q2 * ry - q3 * rz,
                            q0 * rx + q1 * cs + q2 * rz - q3 * ry,
                            q0 * ry - q1 * rz + q2 * cs + q3 * rx,
                            q0 * rz + q1 * ry - q2 * rx + q3 * cs, c)

    # 3. rest detection and the bias at rest
    if has_g and has_a:
        if not n[N_GYR_STARTED]:
            s[S_RG], s[S_RG + 1], s[S_RG + 2] = gx, gy, gz
            n[N_GYR_STARTED] = 1
        k = _pmin(one, dt / c[C_TAU_REST])
        s[S_RG] = s[S_RG] + k * (gx - s[S_RG])
        s[S_RA] = s[S_RA] + k * (ax - s[S_RA])
        s[S_RG + 1] = s[S_RG + 1] + k * (gy - s[S_RG + 1])
        s[S_RA + 1] = s[S_RA + 1] + k * (ay - s[S_RA + 1])
        s[S_RG + 2] = s[S_RG + 2] + k * (gz - s[S_RG + 2])
        s[S_RA + 2] = s[S_RA + 2] + k * (az - s[S_RA + 2])
        dg = ((gx - s[S_RG]) * (gx - s[S_RG]) + (gy - s[S_RG + 1]) * (gy - s[S_RG + 1])
              + (gz - s[S_RG + 2]) * (gz - s[S_RG + 2]))
        da = ((ax - s[S_RA]) * (ax - s[S_RA]) + (ay - s[S_RA + 1]) * (ay - s[S_RA + 1])
              + (az - s[S_RA + 2]) * (az - s[S_RA + 2]))
        clip = c[C_BIAS_CLIP]
        still = (dg < c[C_REST_GYR_SQ] and da < c[C_REST_ACC_SQ] and abs(s[S_RG]) < clip
                 and abs(s[S_RG + 1]) < clip and abs(s[S_RG + 2]) < clip)
        s[S_REST_TIME] = s[S_REST_TIME] + dt if still else zero
        s[S_SINCE_REST] = s[S_SINCE_REST] + dt
        n[N_STILL_SINCE_START] = 1 if (n[N_STILL_SINCE_START] and still) else 0
        if s[S_REST_TIME] >= c[C_REST_MIN]:
            s[S_SINCE_REST] = zero
            if n[N_STILL_SINCE_START] and not n[N_RESTARTED]:
                # Still since the start: restart from the averaged samples, dropping what the
                # unknown bias turned the estimate by before rest was recognised.
                _restart(s, n, c)
            n[N_REST_COUNT] += 1
            k = _pmax(dt / c[C_TAU_BIAS_REST], one / _cast(n[N_REST_COUNT], zero))
            k = _pmin(k, one)
            s[S_BIAS] = s[S_BIAS] + k * (s[S_RG] - s[S_BIAS])
            s[S_BIAS + 1] = s[S_BIAS + 1] + k * (s[S_RG + 1] - s[S_BIAS + 1])
            s[S_BIAS + 2] = s[S_BIAS + 2] + k * (s[S_RG + 2] - s[S_BIAS + 2])

    # 4. inclination from the accelerometer, low-passed in the inertial frame (every sample: a
    # translation averages out only over all of its samples)
    if has_a:
        ex, ey, ez = _rotate(s, S_Q, ax, ay, az, c)
        k = _pmin(one, c[C_SQRT2] * dt / c[C_TAU_ACC])
        # Start: average all samples (gain 1/n) until the regular gain is larger.
        n[N_ACC_COUNT] += 1
        k = _pmax(k, one / _cast(n[N_ACC_COUNT], zero))
        s[S_U] = s[S_U] + k * (ex - s[S_U])
        s[S_U + 1] = s[S_U + 1] + k * (ey - s[S_U + 1])
        s[S_U + 2] = s[S_U + 2] + k * (ez - s[S_U + 2])
        s[S_Y] = s[S_Y] + k * (s[S_U] - s[S_Y])
        s[S_Y + 1] = s[S_Y + 1] + k * (s[S_U + 1] - s[S_Y + 1])
        s[S_Y + 2] = s[S_Y + 2] + k * (s[S_U + 2] - s[S_Y + 2])
        yx, yy, yz = s[S_Y], s[S_Y + 1], s[S_Y + 2]
        norm_y = math.sqrt(yx * yx + yy * yy + yz * yz)
        if norm_y > c[C_EPS]:
            # Rotation taking y / |y| to up: quaternion (1 + cos, y x up) normalised.
            nx, ny, nz = yx / norm_y, yy / norm_y, yz / norm_y
            w, a, b, d = _normalized(one + nz, ny, -nx, zero, c)
            _turn(s, w, a, b, d, c)
            if not _at_rest(s, c64):
                # The correction's rotation vector (about 2 * vector part) in the world frame.
                _learn_bias(s, c[C_TWO] * a, c[C_TWO] * b, zero, c)

    # 5. heading from the magnetometer
    if has_m:
        if not n[N_MAG_STARTED]:
            _start_mag(s, n, mx, my, mz, c)
        if not n[N_RESTARTED]:
            km = _pmin(one, dt / c[C_TAU_REST])
            s[S_RM] = s[S_RM] + km * (mx - s[S_RM])
            s[S_RM + 1] = s[S_RM + 1] + km * (my - s[S_RM + 1])
            s[S_RM + 2] = s[S_RM + 2] + km * (mz - s[S_RM + 2])
        vx, vy, vz = _rotate(s, S_Q, mx, my, mz, c)
        norm_m = math.sqrt(vx * vx + vy * vy + vz * vz)
        dip = -math.asin(_pmax(-one, _pmin(one, vz / norm_m)))
        k = _pmin(one, dt / c[C_TAU_MAG_CURRENT])
        s[S_MAG_NORM] = s[S_MAG_NORM] + k * (norm_m - s[S_MAG_NORM])
        s[S_MAG_DIP] = s[S_MAG_DIP] + k * (dip - s[S_MAG_DIP])
        tol_norm, tol_dip = c[C_MAG_NORM_TOL], c[C_MAG_DIP_TOL]
        disturbed = (abs(s[S_MAG_NORM] - s[S_REF_NORM]) > tol_norm * s[S_REF_NORM]
                     or abs(s[S_MAG_DIP] - s[S_REF_DIP]) > tol_dip)
        if disturbed:
            s[S_UNDISTURBED] = zero
            s[S_DISTURBED] = s[S_DISTURBED] + dt
            # A new field that stays steady (e.g. a different room) becomes the reference.
            steady = (abs(s[S_MAG_NORM] - s[S_CAND_NORM]) <= tol_norm * s[S_CAND_NORM]
                      and abs(s[S_MAG_DIP] - s[S_CAND_DIP]) <= tol_dip)
            if steady:
                s[S_CAND_TIME] = s[S_CAND_TIME] + dt
                kc = dt / _pmax(s[S_CAND_TIME], dt)
                s[S_CAND_NORM] = s[S_CAND_NORM] + kc * (s[S_MAG_NORM] - s[S_CAND_NORM])
                s[S_CAND_DIP] = s[S_CAND_DIP] + kc * (s[S_MAG_DIP] - s[S_CAND_DIP])
            else:
                s[S_CAND_NORM], s[S_CAND_DIP], s[S_CAND_TIME] = s[S_MAG_NORM], s[S_MAG_DIP], zero
            if s[S_CAND_TIME] >= c[C_MAG_NEW_FIELD]:
                s[S_REF_NORM], s[S_REF_DIP] = s[S_CAND_NORM], s[S_CAND_DIP]
                s[S_DISTURBED] = zero
                disturbed = False
        if not disturbed:
            s[S_UNDISTURBED] = s[S_UNDISTURBED] + dt
            s[S_DISTURBED] = zero
            s[S_CAND_TIME] = zero
            kr = dt / c[C_TAU_MAG_REFERENCE]
            s[S_REF_NORM] = s[S_REF_NORM] + kr * (s[S_MAG_NORM] - s[S_REF_NORM])
            s[S_REF_DIP] = s[S_REF_DIP] + kr * (s[S_MAG_DIP] - s[S_REF_DIP])
        k = dt / c[C_TAU_MAG]
        if s[S_UNDISTURBED] < c[C_MAG_MIN_UNDISTURBED]:
            if s[S_DISTURBED] > c[C_MAG_MAX_REJECTION]:
                k = k * c[C_MAG_REJECTION_FACTOR]
            else:
                k = zero
                n[K_MAG_DISTURBED] += 1
        else:
            if _at_rest(s, c64):
                # At rest the gyroscope, its bias just measured, may hold the heading with less
                # noise than the magnetometer gives (a trade against accuracy at rest).
                k = k * c[C_MAG_REST_FACTOR]
            n[N_MAG_COUNT] += 1
            k = _pmax(k, one / _cast(n[N_MAG_COUNT], zero))
        if k > zero and vx * vx + vy * vy > c[C_EPS] * norm_m * norm_m:
            delta = math.atan2(vx, vy)  # angle of the horizontal field east of north
            half = c[C_HALF] * _pmin(one, k) * delta
            sh = math.sin(half)
            _turn(s, math.cos(half), zero, zero, sh, c)
            if (not _at_rest(s, c64) and s[S_UNDISTURBED] >= c[C_MAG_MIN_UNDISTURBED]
                    and _cast(n[N_MAG_COUNT], zero) * dt > c[C_TAU_MAG]):
                _learn_bias(s, zero, zero, c[C_TWO] * sh, c)

    if not _finite(s):
        # A sample whose arithmetic overflowed: the state before it (the skip counts go on).
        n[K_Q_NONFINITE] += 1
        for k in range(NS):
            s[k] = previous[k]
        (n[N_REST_COUNT], n[N_MAG_COUNT], n[N_ACC_COUNT], n[N_STARTED], n[N_RESTARTED],
         n[N_STILL_SINCE_START], n[N_GYR_STARTED], n[N_MAG_STARTED]) = counts


@njit(cache=True, nogil=True)
def run(s, n, c, c64, gyr, acc, mag, present, dt, out):
    """``step`` over every row; out (N, 4) float64 receives the quaternion after each (w >= 0)."""
    previous = np.empty_like(s)
    for i in range(gyr.shape[0]):
        step(s, n, c, c64, gyr, acc, mag, present, i, dt[i], previous)
        sign = -1.0 if s[S_Q] < 0 else 1.0
        for k in range(4):
            out[i, k] = sign * np.float64(s[S_Q + k])
