"""Alignment of a tracker's IMU to the optical world frame from a short recording (beyond the thesis).

The thesis' tracker sends its orientation (``Quat:``, sensor to East-North-Up, thesis 4.5,
5.2.3) and its marker's position (board frame, thesis 5.2.1) as separate streams (Fig. 4.2).
Fusing them needs three things the thesis never measures, all estimated here from a few
seconds of the tracker waved by hand (:func:`estimate_alignment`):

1. the **clock offset** between the tracker's clock and the cameras' clock
   (``t_camera = t_tracker + clock_offset_s``);
2. the **ENU-to-board rotation** (the board frame: x right, y up, z out of the wall);
3. the **lever arm** from the IMU to the marker, in the sensor frame
   (``marker = sensor + R(q) lever_arm``), and the accelerometer's bias on the way.

The model: the marker's acceleration in the board frame (the second derivative of the optical
positions) equals, turned by the ENU-to-board rotation ``C``, the IMU's acceleration in ENU plus
the rotational terms of the lever arm, all in ENU::

    C^T p''(t + offset) = R(q) (f - b) - g e_up + R(q) ([alpha]x + [omega]x^2) r

with ``f`` the specific force, ``b`` its bias, ``omega`` and ``alpha`` the body rate and its
derivative (sensor frame). Gravity is removed on the ENU side, where its direction is known (the
orientation filter's vertical). Both sides are low-passed by matched zero-phase filters (a cubic
smoothing spline of the positions, a Butterworth filter run forwards and backwards on the IMU's
terms, both of response ``1 / (1 + (f / cutoff_hz)^4)``), so that neither filter shifts the time.
Given ``C`` and the offset, ``r`` and ``b`` enter linearly (solved inside); the offset starts from
the peak of the correlation of the two accelerations' magnitudes (rotation-invariant), the
rotation from a Wahba fit (Kabsch), and both are refined together by nonlinear least squares.

Units: mm for positions and the lever arm, s, rad; quaternions (w, x, y, z) (DESIGN
"Conventions"); accelerations m/s^2.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, make_smoothing_spline
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from .._json import parse_json
from ..inertial.complementary import GRAVITY
from ..rotations import quat_normalize, quat_rotate, quat_to_matrix, skew

IMU_ALIGNMENT_VERSION = 1

# Cut-off of both low-passes. A hand waves at up to about 3 Hz (voluntary movement; the motions of
# the tests reach 1.5 Hz) and the cameras sample at 30 Hz (Nyquist 15 Hz); the optical
# acceleration's noise grows with cutoff^2.5 (about 0.1 m/s^2 per sample at 5 Hz and 0.3 mm noise,
# 30 Hz), while below the motion's band the filters would cut the signal itself. A simulated sweep
# (the tests' hand motions; 0.3 and 1 mm noise; 30 and 60 Hz; cut-offs 3, 5, 8 Hz): at 5 Hz the
# rotation stays within 0.23 deg, the offset within 0.21 ms, the lever arm within 1.3 mm; at 8 Hz,
# 1 mm and 30 Hz the rotation is 2 deg off and the lever arm undetermined.
CUTOFF_HZ = 5.0
# Optical samples this close to a gap or to the recording's ends are not used: the smoothing
# spline's natural ends (p'' = 0) and its bridge over a gap reach about five time constants
# 1 / (2 pi cutoff) = 32 ms into the data.
EDGE_S = 0.2
# The offset is searched within this much of the guess: the stream's latency (Wi-Fi 3.5 ms,
# camera pipeline about 30 ms, thesis 6.3.1) and the capture times' clock differences lie well
# inside, and a hand's motion (about 1 s periods) has no second correlation peak this close.
SEARCH_S = 0.5
# Below this optical acceleration RMS the recording holds no motion: it is a few times the
# noise of the optical acceleration itself (about 0.1-0.3 m/s^2 for 0.3-1 mm noise at 5 Hz).
MIN_ACCELERATION_M_S2 = 1.0
# The lever arm is reported only where its standard error is below this in every direction:
# the marker's own size (an IR LED's diffuser, a few mm) and the optical noise set the scale.
LEVER_ARM_STD_MAX_MM = 3.0
# The filter's tilt error is fitted only if its standard error is below this (half the 1 degree
# goal); without enough turning the accelerometer's bias and a tilt look alike (both a constant
# acceleration in ENU) and the filter's vertical (about 0.5-1 degree off in a hand's motion, a
# simulated sweep of the complementary filter) is the better estimate.
TILT_STD_MAX_RAD = math.radians(0.5)
MIN_SECONDS = 3.0  # shortest usable overlap: a few periods of a hand's motion


@dataclass(frozen=True)
class ImuAlignment:
    """The alignment of one tracker's IMU to the optical world frame.

    Attributes
    ----------
    enu_to_board : ndarray (4,), w x y z, turns ENU vectors into the board frame
    clock_offset_s : float, s, ``t_camera = t_tracker + clock_offset_s``
    lever_arm_mm : ndarray (3,), mm, sensor frame, ``marker = sensor + R(q) lever_arm``;
        NaN where the motion did not turn the tracker enough to determine it
    lever_arm_std_mm : ndarray (3,), mm, standard error per axis (inf where not determined)
    lever_arm_determined : bool
    lever_arm_condition : float, condition number of the lever arm's normal matrix (inf: no rotation)
    acc_bias_m_s2 : ndarray (3,), m/s^2, the accelerometer's bias (sensor frame)
    tilt_fitted : bool, whether the filter's mean tilt error was estimated (``fit_tilt`` and turning
        enough to tell it from the accelerometer's bias)
    rotation_std_deg : float, deg, standard error of the rotation (largest axis)
    clock_offset_std_s : float, s, standard error of the clock offset
    residual_rms_m_s2 : float, m/s^2, 3-D RMS of the acceleration residual
    samples : int, the optical samples used
    """

    enu_to_board: np.ndarray
    clock_offset_s: float
    lever_arm_mm: np.ndarray
    lever_arm_std_mm: np.ndarray
    lever_arm_determined: bool
    lever_arm_condition: float
    acc_bias_m_s2: np.ndarray
    tilt_fitted: bool
    rotation_std_deg: float
    clock_offset_std_s: float
    residual_rms_m_s2: float
    samples: int

    def to_board(self, v_enu) -> np.ndarray:
        """ENU vectors (..., 3) turned into the board frame."""
        return quat_rotate(self.enu_to_board, v_enu)

    def to_dict(self) -> dict:
        """Plain JSON data (NaN and inf as null)."""
        def numbers(v):
            return [float(x) if math.isfinite(x) else None for x in np.ravel(v)]
        return {"version": IMU_ALIGNMENT_VERSION, "kind": "imu_alignment",
                "convention": "t_camera = t_tracker + clock_offset_s; marker = sensor + R(q) lever_arm_mm; "
                              "quaternions w x y z",
                "enu_to_board": numbers(self.enu_to_board), "clock_offset_s": float(self.clock_offset_s),
                "lever_arm_mm": numbers(self.lever_arm_mm),
                "lever_arm_std_mm": numbers(self.lever_arm_std_mm),
                "lever_arm_determined": bool(self.lever_arm_determined),
                "lever_arm_condition": numbers([self.lever_arm_condition])[0],
                "acc_bias_m_s2": numbers(self.acc_bias_m_s2), "tilt_fitted": bool(self.tilt_fitted),
                "rotation_std_deg": numbers([self.rotation_std_deg])[0],
                "clock_offset_std_s": numbers([self.clock_offset_std_s])[0],
                "residual_rms_m_s2": float(self.residual_rms_m_s2), "samples": int(self.samples)}

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON."""
        return json.dumps(self.to_dict(), indent=2)


def imu_alignment_from_json(text: str, source: str = "imu alignment") -> ImuAlignment:
    """Parse an alignment written by :meth:`ImuAlignment.to_json`; errors name source and field."""
    data = parse_json(text, source, invalid="not JSON")
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object")
    if data.get("version") != IMU_ALIGNMENT_VERSION:
        raise ValueError(f"{source}: version: expected {IMU_ALIGNMENT_VERSION}, got {data.get('version')!r}")

    def vector(name, size, missing=math.nan):
        value = data.get(name)
        if not isinstance(value, list) or len(value) != size:
            raise ValueError(f"{source}: {name}: expected {size} numbers")
        try:
            return np.array([missing if v is None else float(v) for v in value])
        except (TypeError, ValueError):
            raise ValueError(f"{source}: {name}: expected {size} numbers") from None

    def scalar(name, missing=None):
        value = data.get(name)
        if value is None and missing is not None:
            return missing
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{source}: {name}: expected a finite number")
        return float(value)

    q = vector("enu_to_board", 4)
    if not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
        raise ValueError(f"{source}: enu_to_board: expected a unit quaternion (w x y z)")
    for name in ("lever_arm_determined", "tilt_fitted"):
        if not isinstance(data.get(name), bool):
            raise ValueError(f"{source}: {name}: expected true or false")
    samples = data.get("samples")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise ValueError(f"{source}: samples: expected a non-negative integer")
    return ImuAlignment(q / np.linalg.norm(q), scalar("clock_offset_s"), vector("lever_arm_mm", 3),
                        vector("lever_arm_std_mm", 3, math.inf), data["lever_arm_determined"],
                        scalar("lever_arm_condition", math.inf), vector("acc_bias_m_s2", 3),
                        data["tilt_fitted"], scalar("rotation_std_deg", math.inf),
                        scalar("clock_offset_std_s", math.inf), scalar("residual_rms_m_s2"),
                        samples)


# ------------------------------------------------------------------ input checks
def _array(value, name, shape_text, ndim, width=None):
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers of shape {shape_text}") from None
    if a.ndim != ndim or (width is not None and a.shape[1] != width):
        raise ValueError(f"{name}: expected shape {shape_text}, got {a.shape}")
    return a


def _check_times(t, name):
    good = np.isfinite(t)
    if np.any(np.diff(t[good]) <= 0):
        raise ValueError(f"{name}: times must increase strictly")
    return good


# ------------------------------------------------------------------ the estimate
def estimate_alignment(imu_times, gyr, acc, q_sensor_to_enu, optical_times, positions, *,
                       offset_guess_s: float = 0.0, search_s: float = SEARCH_S,
                       cutoff_hz: float = CUTOFF_HZ, fit_tilt: bool = True) -> ImuAlignment:
    """The ENU-to-board rotation, clock offset and lever arm of one tracker from a short recording.

    Parameters
    ----------
    imu_times : array_like (N,), s, the tracker's clock (strictly increasing)
    gyr : array_like (N, 3), rad/s, sensor frame
    acc : array_like (N, 3), m/s^2, specific force (up at rest), sensor frame
    q_sensor_to_enu : array_like (N, 4), w x y z, the tracker's orientation filter's output
        (rows with a non-finite value in any of the four IMU arrays are left out)
    optical_times : array_like (M,), s, the cameras' clock (strictly increasing)
    positions : array_like (M, 3), mm, the marker in the board frame; NaN where not seen
    offset_guess_s : float, s, the expected ``t_camera - t_tracker``
    search_s : float, s, the offset is searched within ``offset_guess_s +- search_s``
    cutoff_hz : float, Hz, cut-off of the matched low-passes
    fit_tilt : bool
        True: the orientation filter's mean tilt error is estimated too (gravity, seen by the
        accelerometer and absent from the optical acceleration, makes it observable), so that the
        board's tilt comes from gravity rather than from the filter's vertical; False: the
        filter's vertical is taken as exact (quaternions from a reference).

    Returns
    -------
    ImuAlignment

    Raises
    ------
    ValueError
        naming the argument: wrong shapes or lengths, times not increasing, too few valid samples
        or too short an overlap, no motion, or a motion along one line only (the rotation about
        it is then not determined).
    """
    t_imu = _array(imu_times, "imu_times", "(N,)", 1)
    n = len(t_imu)
    gyr = _array(gyr, "gyr", "(N, 3)", 2, 3)
    acc = _array(acc, "acc", "(N, 3)", 2, 3)
    q = _array(q_sensor_to_enu, "q_sensor_to_enu", "(N, 4)", 2, 4)
    for name, a in (("gyr", gyr), ("acc", acc), ("q_sensor_to_enu", q)):
        if len(a) != n:
            raise ValueError(f"{name}: expected {n} rows (as imu_times), got {len(a)}")
    t_opt = _array(optical_times, "optical_times", "(M,)", 1)
    p = _array(positions, "positions", "(M, 3)", 2, 3)
    if len(p) != len(t_opt):
        raise ValueError(f"positions: expected {len(t_opt)} rows (as optical_times), got {len(p)}")
    for name, value in (("offset_guess_s", offset_guess_s), ("search_s", search_s), ("cutoff_hz", cutoff_hz)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{name}: expected a finite number, got {value!r}")
    for name, value in (("search_s", search_s), ("cutoff_hz", cutoff_hz)):
        if value <= 0:
            raise ValueError(f"{name}: expected a positive number, got {value!r}")
    if not isinstance(fit_tilt, bool | np.bool_):
        raise ValueError(f"fit_tilt: expected True or False, got {fit_tilt!r}")
    _check_times(t_imu, "imu_times")
    _check_times(t_opt, "optical_times")
    good_imu = np.isfinite(t_imu) & np.all(np.isfinite(gyr), 1) & np.all(np.isfinite(acc), 1) \
        & np.all(np.isfinite(q), 1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 0.5)
    if good_imu.sum() < 10:
        raise ValueError(f"imu_times: only {int(good_imu.sum())} valid IMU samples (need >= 10)")
    good_opt = np.isfinite(t_opt) & np.all(np.isfinite(p), 1)
    if good_opt.sum() < 10:
        raise ValueError(f"positions: only {int(good_opt.sum())} valid optical samples (need >= 10)")

    imu = _imu_terms(t_imu[good_imu], gyr[good_imu], acc[good_imu], q[good_imu], cutoff_hz)
    t_used, a_board = _optical_acceleration(t_opt[good_opt], p[good_opt], cutoff_hz)
    # Keep the samples whose IMU counterpart lies inside the IMU record for every searched offset.
    lo, hi = imu.x[0] + EDGE_S, imu.x[-1] - EDGE_S
    inside = (t_used - offset_guess_s - search_s >= lo) & (t_used - offset_guess_s + search_s <= hi)
    # ... and away from the IMU's own gaps (lost packets, left-out samples), which the resampling
    # bridges by straight lines: a gap of more than three sample steps is not bridged.
    t_good = t_imu[good_imu]
    step = np.diff(t_good)
    for k in np.flatnonzero(step > 3.0 * np.median(step)):
        mapped = t_used - offset_guess_s
        inside &= ~((mapped > t_good[k] - EDGE_S - search_s) & (mapped < t_good[k + 1] + EDGE_S + search_s))
    t_used, a_board = t_used[inside], a_board[inside]
    if len(t_used) < 10 or t_used[-1] - t_used[0] < MIN_SECONDS:
        raise ValueError(f"optical_times: the IMU and optical records overlap by less than {MIN_SECONDS} s "
                         f"of usable samples (at offset {offset_guess_s} +- {search_s} s)")
    rms = float(np.sqrt(np.mean(np.sum(a_board ** 2, 1))))
    if rms < MIN_ACCELERATION_M_S2:
        raise ValueError(f"positions: no motion (acceleration RMS {rms:.2f} m/s^2, need >= "
                         f"{MIN_ACCELERATION_M_S2})")
    spread = np.linalg.svd(a_board - a_board.mean(0), compute_uv=False) / math.sqrt(len(a_board))
    if spread[1] < 0.5 * MIN_ACCELERATION_M_S2:
        raise ValueError("positions: the marker accelerates along one line only; the rotation about it "
                         "is not determined")

    offset0 = _coarse_offset(imu, t_used, a_board, offset_guess_s, search_s)
    a_enu0 = imu(t_used - offset0)[:, :3]
    rotation0, _ = Rotation.align_vectors(a_board, a_enu0)
    refined = _refine(imu, t_used, a_board, rotation0, offset0, fit_tilt, cutoff_hz)
    if fit_tilt and refined["tilt_std"] > TILT_STD_MAX_RAD:
        refined = _refine(imu, t_used, a_board, rotation0, offset0, False, cutoff_hz)
    fit, rotation, offset, cov, cov_rb = (refined[k] for k in ("fit", "rotation", "offset", "cov", "cov_rb"))
    if abs(offset - offset_guess_s) > search_s:
        raise ValueError(f"optical_times: the clock offset's fit left the window {offset_guess_s} +- "
                         f"{search_s} s (at {offset:.3f} s): give a better offset_guess_s")
    residual, r_mm, bias, sigma2 = (refined[k] for k in ("residual", "r_mm", "bias", "sigma2"))
    xyzw = rotation.as_quat()
    enu_to_board = quat_normalize(np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]))
    lever_std = np.sqrt(np.maximum(np.diag(cov_rb)[:3] * sigma2, 0.0))
    determined = fit.basis.shape[1] == 3
    if not determined:
        r_mm = np.full(3, math.nan)
        lever_std = np.where(np.isfinite(lever_std), lever_std, math.inf)
    return ImuAlignment(enu_to_board, offset, r_mm, lever_std, bool(determined), fit.condition, bias,
                        bool(fit.fit_tilt),
                        math.degrees(math.sqrt(max(np.linalg.eigvalsh(cov[:3, :3]).max(), 0.0))),
                        math.sqrt(max(cov[3, 3], 0.0)),
                        float(np.sqrt(np.mean(np.sum(residual.reshape(-1, 3) ** 2, 1)))), len(t_used))


def _refine(imu, t_used, a_board, rotation0, offset0, fit_tilt, cutoff_hz):
    """Nonlinear least squares over the rotation's correction, the offset (and the filter's tilt error)."""
    fit = _Fit(imu, t_used, a_board, rotation0, fit_tilt)
    fit.choose_lever_basis(offset0)
    x0 = np.array([0.0, 0.0, 0.0, offset0] + [0.0, 0.0] * fit_tilt)
    result = least_squares(fit.residuals, x0, method="lm",
                           x_scale=np.array([0.01, 0.01, 0.01, 0.005] + [0.01, 0.01] * fit_tilt))
    rotvec, offset, tilt = result.x[:3], float(result.x[3]), np.append(result.x[4:], [0.0, 0.0])[:2]
    residual, r_mm, bias, cov_rb = fit.solve(result.x, covariance=True)
    dof = max(residual.size - len(x0) - fit.basis.shape[1] - 3, 1)
    # Residuals of samples closer than the low-pass's time constant are correlated: the number of
    # independent samples is about 2 cutoff per second, not the optical rate.
    rate = (len(t_used) - 1) / (t_used[-1] - t_used[0])
    inflation = max(1.0, rate / (2.0 * cutoff_hz))
    sigma2 = float(residual @ residual) / dof * inflation
    normal = result.jac.T @ result.jac
    # A parameter the motion does not determine (the tilt without turning) has a standard error of inf.
    cov = sigma2 * np.linalg.inv(normal) if np.linalg.cond(normal) < 1e12 else np.full(normal.shape, math.inf)
    tilt_std = math.sqrt(max(np.linalg.eigvalsh(cov[4:, 4:]).max(), 0.0)) if fit_tilt and np.all(
        np.isfinite(cov)) else (math.inf if fit_tilt else 0.0)
    # The filter's mean tilt error E (ENU frame) and the fitted rotation C' = C E^T give C = C' E.
    rotation = Rotation.from_rotvec(rotvec) * rotation0 * Rotation.from_rotvec([tilt[0], tilt[1], 0.0])
    if fit_tilt and np.all(np.isfinite(cov)):  # the rotation's error: the fitted one's and the tilt's
        mix = np.column_stack([np.eye(3), (Rotation.from_rotvec(rotvec) * rotation0).as_matrix()[:, :2]])
        cov = np.block([[mix @ cov[[0, 1, 2, 4, 5]][:, [0, 1, 2, 4, 5]] @ mix.T, np.zeros((3, 1))],
                        [np.zeros((1, 3)), cov[3:4, 3:4]]])
    return dict(fit=fit, rotation=rotation, offset=offset, cov=cov, cov_rb=cov_rb, residual=residual,
                r_mm=r_mm, bias=bias, sigma2=sigma2, tilt_std=tilt_std)


def _imu_terms(t, gyr, acc, q, cutoff_hz):
    """A cubic spline over the IMU's low-passed terms (21 channels): the ENU acceleration without
    gravity (3), ``R(q) ([alpha]x + [omega]x^2)`` (9, per m of lever arm) and ``R(q)`` (9)."""
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    if len(grid) < 30:
        raise ValueError(f"imu_times: too short a record ({len(grid)} samples)")
    # Resample on a uniform grid (the filter below needs one); quaternions keep one sign first.
    q = quat_normalize(q)
    flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], 1) < 0, -1.0, 1.0))
    q = q * np.concatenate([[1.0], flip])[:, None]
    columns = np.column_stack([gyr, acc, q])
    resampled = np.column_stack([np.interp(grid, t, c) for c in columns.T])
    omega, f, quats = resampled[:, :3], resampled[:, 3:6], quat_normalize(resampled[:, 6:])
    rot = quat_to_matrix(quats)
    a_enu = quat_rotate(quats, f) - np.array([0.0, 0.0, GRAVITY])
    alpha = np.gradient(omega, grid, axis=0)
    w = skew(omega)
    lever = rot @ (skew(alpha) + w @ w)
    channels = np.column_stack([a_enu, lever.reshape(-1, 9), rot.reshape(-1, 9)])
    nyquist = 0.5 / dt
    if cutoff_hz >= 0.9 * nyquist:
        raise ValueError(f"cutoff_hz: {cutoff_hz} Hz is too close to the IMU's Nyquist frequency "
                         f"{nyquist:.1f} Hz")
    # Second order forwards and backwards: |H|^2 = 1 / (1 + (f / cutoff)^4), no phase.
    sos = butter(2, cutoff_hz, fs=1.0 / dt, output="sos")
    return CubicSpline(grid, sosfiltfilt(sos, channels, axis=0), axis=0)


def _optical_acceleration(t, p, cutoff_hz):
    """Optical acceleration (K, 3), m/s^2, at the valid samples away from gaps and ends, and their times."""
    dt = float(np.median(np.diff(t)))
    # The smoothing spline minimises sum (y - g)^2 + lam int g''^2, a low-pass of response
    # 1 / (1 + lam / dt^-1 (2 pi f)^4) for uniform samples: lam sets its cut-off to cutoff_hz.
    lam = (1.0 / dt) / (2.0 * math.pi * cutoff_hz) ** 4
    if cutoff_hz >= 0.45 / dt:
        raise ValueError(f"cutoff_hz: {cutoff_hz} Hz is too close to the optical Nyquist frequency "
                         f"{0.5 / dt:.1f} Hz")
    # One or two missing samples (the optical stream's single predicted outputs) are bridged: 50 ms
    # at 60 Hz is a quarter of the 5 Hz cut-off's period. Longer holes are gaps, with edges.
    gap = np.diff(t) > 3.5 * dt
    starts = np.concatenate([[t[0]], t[1:][gap]])
    ends = np.concatenate([t[:-1][gap], [t[-1]]])
    keep = np.ones(len(t), bool)
    for a, b in zip(starts, ends, strict=True):
        keep &= ~(((t >= a) & (t < a + EDGE_S)) | ((t <= b) & (t > b - EDGE_S)))
    a_board = np.empty((len(t), 3))
    for k in range(3):
        spline = make_smoothing_spline(t, p[:, k] / 1000.0, lam=lam)
        a_board[:, k] = spline(t, 2)
    return t[keep], a_board[keep]


def _coarse_offset(imu, t_used, a_board, guess, search):
    """Offset at the peak of the correlation of the accelerations' magnitudes (rotation-invariant),
    refined by a parabola through the peak and its neighbours."""
    step = float(imu.x[1] - imu.x[0])
    lags = guess + np.arange(-search, search + 0.5 * step, step)
    target = np.linalg.norm(a_board, axis=1)
    target = (target - target.mean()) / (target.std() + 1e-12)
    scores = np.empty(len(lags))
    for i, lag in enumerate(lags):
        m = np.linalg.norm(imu(t_used - lag)[:, :3], axis=1)
        scores[i] = np.mean(target * (m - m.mean()) / (m.std() + 1e-12))
    k = int(np.argmax(scores))
    if 0 < k < len(lags) - 1:
        y0, y1, y2 = scores[k - 1:k + 2]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0:
            return float(lags[k] + 0.5 * step * (y0 - y2) / denom)
    return float(lags[k])


class _Fit:
    """The residual of the model for a rotation and an offset, with the lever arm and bias solved inside."""

    def __init__(self, imu, t, a_board, rotation0, fit_tilt):
        self.imu, self.t, self.a_board, self.rotation0 = imu, t, a_board, rotation0
        self.fit_tilt = fit_tilt
        self.basis = np.eye(3)
        self.condition = math.inf

    def _terms(self, x):
        """x: rotation vector of the correction of rotation0 (3), offset (s), and with fit_tilt the
        filter's mean tilt error (2, rad, about ENU's east and north)."""
        rotation = Rotation.from_rotvec(x[:3]) * self.rotation0
        y = rotation.inv().apply(self.a_board)  # the optical acceleration in the filter's ENU
        terms = self.imu(self.t - float(x[3]))
        lever = terms[:, 3:12].reshape(-1, 3, 3) * 1e-3  # per mm
        rot = terms[:, 12:].reshape(-1, 3, 3)
        z = y - terms[:, :3]
        if self.fit_tilt:  # gravity along the filter's tilted vertical u = E e_up: a = R f - g u
            up = np.array([0.0, 0.0, 1.0])
            z = z - GRAVITY * (up - Rotation.from_rotvec([x[4], x[5], 0.0]).apply(up))
        return z.reshape(-1), lever.reshape(-1, 3), -rot.reshape(-1, 3)

    def choose_lever_basis(self, offset):
        """Keep the lever arm's directions that the motion excites (standard error below the limit)."""
        z, lever, rot = self._terms(np.array([0.0, 0.0, 0.0, offset, 0.0, 0.0]))
        # The bias is solved alongside: the lever arm's information is what is left once it is.
        q, _ = np.linalg.qr(rot)
        lever_free = lever - q @ (q.T @ lever)
        normal = lever_free.T @ lever_free
        values, vectors = np.linalg.eigh(normal)
        self.condition = float(values[-1] / values[0]) if values[0] > 0 else math.inf
        # The noise of one residual: from a fit of the bias alone (an upper bound).
        design = np.column_stack([lever, rot])
        solution = np.linalg.lstsq(design, z, rcond=None)[0]
        sigma = float(np.std(z - design @ solution))
        std = sigma / np.sqrt(np.maximum(values, 1e-300))
        self.basis = vectors[:, std < LEVER_ARM_STD_MAX_MM]

    def solve(self, x, covariance=False):
        z, lever, rot = self._terms(x)
        design = np.column_stack([lever @ self.basis, rot])
        solution = np.linalg.lstsq(design, z, rcond=None)[0]
        residual = z - design @ solution
        k = self.basis.shape[1]
        r_mm = self.basis @ solution[:k]
        bias = solution[k:]
        if not covariance:
            return residual, r_mm, bias
        cov = np.linalg.pinv(design.T @ design)
        cov_rb = np.full((6, 6), math.inf)
        cov_r = self.basis @ cov[:k, :k] @ self.basis.T
        if k == 3:
            cov_rb[:3, :3] = cov_r
        cov_rb[3:, 3:] = cov[k:, k:]
        return residual, r_mm, bias, cov_rb

    def residuals(self, x):
        return self.solve(x)[0]


__all__ = ["CUTOFF_HZ", "EDGE_S", "IMU_ALIGNMENT_VERSION", "LEVER_ARM_STD_MAX_MM", "MIN_ACCELERATION_M_S2",
           "MIN_SECONDS", "SEARCH_S", "TILT_STD_MAX_RAD", "ImuAlignment", "estimate_alignment",
           "imu_alignment_from_json"]
