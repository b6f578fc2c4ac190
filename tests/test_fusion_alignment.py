"""Tests of vreelab.fusion.alignment against the simulated IMU's truth."""

import math

import numpy as np
import pytest

from vreelab.fusion.alignment import ImuAlignment, estimate_alignment, imu_alignment_from_json
from vreelab.inertial import ComplementaryFilter
from vreelab.rotations import quat_conjugate, quat_from_rotvec, quat_multiply, quat_rotate, rotvec_from_quat
from vreelab.sim.imu import simulate_imu, wall_to_enu
from vreelab.sim.params import ImuModel


def hand_motion(seed, rotate=True, still_s=2.0):
    """A wrist waved by hand: sums of sinusoids of 0.4-1.5 Hz, about 1 m/s and 5 m/s^2, turning by
    up to about a radian per axis (or not at all), after ``still_s`` at rest (as a tracker lies still
    when it is switched on, :func:`vreelab.sim.imu.imu_scene`) and a smooth start of 1 s."""
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.4, 1.5, (2, 3))
    amp = rng.uniform(0.06, 0.15, (2, 3))
    phase = rng.uniform(0, 2 * np.pi, (2, 3))
    rfreq = rng.uniform(0.5, 1.3, (2, 3))
    ramp = rng.uniform(0.3, 0.6, (2, 3)) if rotate else np.zeros((2, 3))
    rphase = rng.uniform(0, 2 * np.pi, (2, 3))
    q0 = quat_from_rotvec(rng.normal(0, 1.0, 3))

    def motion(t):
        t = np.asarray(t, float)
        s = np.clip(t - still_s, 0.0, None)
        envelope = (0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0, 1)))[:, None]
        p = np.array([0.5, 0.3, 1.2]) + envelope * sum(
            amp[i] * (np.sin(2 * np.pi * freq[i] * s[:, None] + phase[i]) - np.sin(phase[i]))
            for i in range(2))
        rv = envelope * sum(
            ramp[i] * (np.sin(2 * np.pi * rfreq[i] * s[:, None] + rphase[i]) - np.sin(rphase[i]))
            for i in range(2))
        return quat_multiply(q0, quat_from_rotvec(rv)), p

    return motion


def recording(seed, enu_to_board, lever_mm, offset_s, seconds=14.0, rate_hz=200.0, rotate=True,
              noise_mm=0.3, camera_hz=30.0, still_s=2.0):
    """IMU samples (tracker clock) and optical positions (camera clock, board frame, mm, NaN gaps)."""
    motion = hand_motion(seed, rotate, still_s)
    rec = simulate_imu(motion, seconds, model=ImuModel(rate_hz=rate_hz), seed=seed)
    rng = np.random.default_rng([seed, 1])
    t_cam = np.arange(0.1, seconds - 0.1 + offset_s, 1.0 / camera_hz)
    t_cam = t_cam[(t_cam - offset_s > 0) & (t_cam - offset_s < seconds)]
    q, p = motion(t_cam - offset_s)
    marker_enu = 1000.0 * p + quat_rotate(q, lever_mm)
    positions = quat_rotate(enu_to_board, marker_enu) + np.array([800.0, -200.0, 1500.0])
    positions = positions + rng.normal(0, noise_mm, positions.shape)
    for start in rng.uniform(3.0, seconds - 2.0, 3):  # occlusions of about 0.3 s
        positions[(t_cam > start) & (t_cam < start + 0.3)] = np.nan
    return rec, t_cam, positions


def angle_deg(q1, q2):
    return math.degrees(np.linalg.norm(rotvec_from_quat(quat_multiply(q1, quat_conjugate(q2)))))


CASES = [  # seed, ENU-to-board rotation, lever arm (mm), clock offset (s), IMU rate (Hz), optical noise
    # (mm), camera rate (Hz)
    (1, quat_conjugate(wall_to_enu()), [30.0, -20.0, 15.0], 0.037, 200.0, 0.3, 30.0),
    (2, quat_from_rotvec([0.3, -1.2, 2.0]), [-45.0, 10.0, 25.0], -0.120, 200.0, 0.3, 30.0),
    (3, quat_from_rotvec([2.5, 0.4, -0.7]), [10.0, 50.0, -20.0], 0.250, 75.0, 0.3, 30.0),
    (9, quat_from_rotvec([-1.0, 2.0, 0.5]), [0.0, -30.0, 40.0], 0.012, 200.0, 1.0, 60.0),
]


@pytest.mark.parametrize("seed, enu_to_board, lever, offset, rate, noise, camera_hz", CASES)
def test_alignment_recovers_truth(seed, enu_to_board, lever, offset, rate, noise, camera_hz):
    rec, t_cam, positions = recording(seed, enu_to_board, lever, offset, rate_hz=rate, noise_mm=noise,
                                      camera_hz=camera_hz)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, rec.truth, t_cam, positions)
    print(seed, angle_deg(fit.enu_to_board, enu_to_board), 1000 * (fit.clock_offset_s - offset),
          fit.lever_arm_mm - lever, fit.rotation_std_deg, fit.clock_offset_std_s, fit.lever_arm_std_mm,
          fit.residual_rms_m_s2)
    assert angle_deg(fit.enu_to_board, enu_to_board) < 1.0
    assert abs(fit.clock_offset_s - offset) < 0.002
    assert fit.lever_arm_determined and fit.tilt_fitted
    # 5 mm: about five times the lever arm's reported standard error (0.3-0.6 mm per axis).
    np.testing.assert_allclose(fit.lever_arm_mm, lever, atol=5.0)
    # The reported uncertainties are of the size of the errors (not far smaller).
    assert angle_deg(fit.enu_to_board, enu_to_board) < 4.0 * fit.rotation_std_deg
    assert np.all(np.abs(fit.lever_arm_mm - lever) < 4.0 * fit.lever_arm_std_mm)


def filter_recording(seed, enu_to_board, lever, offset):
    """A recording whose orientations come from the complementary filter run on the simulated samples,
    the tracker lying still for 5 s first (the filter learns its gyroscope bias), and the filter's
    mean heading error (deg, about ENU's up, while the tracker moves)."""
    rec, t_cam, positions = recording(seed, enu_to_board, lever, offset, seconds=17.0, still_s=5.0)
    q = ComplementaryFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    error = rotvec_from_quat(quat_multiply(q, quat_conjugate(rec.truth)))
    return rec, q, t_cam, positions, math.degrees(error[rec.t > 5.5, 2].mean())


def tilt_deg(q1, q2):
    """Angle between the directions of ENU's up in two board frames, deg."""
    up1, up2 = quat_rotate(q1, [0.0, 0.0, 1.0]), quat_rotate(q2, [0.0, 0.0, 1.0])
    return math.degrees(math.acos(np.clip(up1 @ up2, -1.0, 1.0)))


@pytest.mark.parametrize("seed", [4, 2])
def test_alignment_with_the_orientation_filters_quaternions(seed):
    enu_to_board = quat_conjugate(wall_to_enu())
    lever, offset = [35.0, 0.0, -25.0], 0.037
    rec, q, t_cam, positions, heading_error = filter_recording(seed, enu_to_board, lever, offset)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, q, t_cam, positions)
    print(seed, heading_error, angle_deg(fit.enu_to_board, enu_to_board),
          1000 * (fit.clock_offset_s - offset), fit.lever_arm_mm - lever)
    assert angle_deg(fit.enu_to_board, enu_to_board) < 1.0
    assert abs(fit.clock_offset_s - offset) < 0.002
    np.testing.assert_allclose(fit.lever_arm_mm, lever, atol=5.0)


def test_the_filters_heading_error_is_inherited_its_tilt_error_is_not():
    # North is defined by the magnetometer alone, which the accelerations do not see: the filter's
    # mean heading error passes into the rotation. Its tilt error does not (gravity shows it).
    enu_to_board = quat_conjugate(wall_to_enu())
    rec, q, t_cam, positions, heading_error = filter_recording(1, enu_to_board, [35.0, 0.0, -25.0], 0.037)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, q, t_cam, positions)
    print(heading_error, angle_deg(fit.enu_to_board, enu_to_board), tilt_deg(fit.enu_to_board, enu_to_board))
    assert abs(heading_error) > 1.0  # this seed's filter is off by more than the goal
    assert tilt_deg(fit.enu_to_board, enu_to_board) < 0.5
    assert abs(angle_deg(fit.enu_to_board, enu_to_board) - abs(heading_error)) < 0.5
    without_tilt = estimate_alignment(rec.t, rec.gyr, rec.acc, q, t_cam, positions, fit_tilt=False)
    assert tilt_deg(without_tilt.enu_to_board, enu_to_board) > tilt_deg(fit.enu_to_board, enu_to_board)


def test_pure_translation_leaves_the_lever_arm_undetermined():
    enu_to_board = quat_from_rotvec([0.2, 0.5, -1.0])
    rec, t_cam, positions = recording(5, enu_to_board, [40.0, 0.0, 0.0], 0.02, rotate=False)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, rec.truth, t_cam, positions)
    print(angle_deg(fit.enu_to_board, enu_to_board), fit.lever_arm_std_mm, fit.lever_arm_condition)
    assert not fit.lever_arm_determined
    assert not fit.tilt_fitted  # without turning, a tilt and the accelerometer's bias look alike
    assert np.all(np.isnan(fit.lever_arm_mm))
    assert np.all(fit.lever_arm_std_mm > 3.0)
    # The rotation and the offset are still found (a turning-free path does not need the lever arm).
    assert angle_deg(fit.enu_to_board, enu_to_board) < 1.0
    assert abs(fit.clock_offset_s - 0.02) < 0.002


def test_json_round_trip():
    enu_to_board = quat_from_rotvec([0.1, 0.2, 0.3])
    rec, t_cam, positions = recording(6, enu_to_board, [20.0, 20.0, 20.0], 0.0, seconds=8.0, rate_hz=75.0)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, rec.truth, t_cam, positions)
    back = imu_alignment_from_json(fit.to_json())
    assert isinstance(back, ImuAlignment)
    np.testing.assert_allclose(back.enu_to_board, fit.enu_to_board)
    np.testing.assert_allclose(back.lever_arm_mm, fit.lever_arm_mm)
    assert back.clock_offset_s == fit.clock_offset_s and back.samples == fit.samples
    with pytest.raises(ValueError, match="version"):
        imu_alignment_from_json('{"version": 99}')
    with pytest.raises(ValueError, match="enu_to_board"):
        imu_alignment_from_json(fit.to_json().replace('"enu_to_board": [', '"enu_to_board": [2.0, '))


@pytest.fixture(scope="module")
def short_recording():
    return recording(7, quat_from_rotvec([0.1, 0.2, 0.3]), [20.0, 0.0, 0.0], 0.0, seconds=8.0, rate_hz=75.0)


def _arguments(short_recording):
    rec, t_cam, positions = short_recording
    return dict(imu_times=rec.t, gyr=rec.gyr, acc=rec.acc, q_sensor_to_enu=rec.truth, optical_times=t_cam,
                positions=positions)


@pytest.mark.parametrize("name, change", [
    ("gyr", lambda a: a["gyr"][:-1]),
    ("acc", lambda a: a["acc"][:, :2]),
    ("q_sensor_to_enu", lambda a: a["q_sensor_to_enu"][:10]),
    ("positions", lambda a: a["positions"][:-3]),
    ("positions", lambda a: np.full_like(a["positions"], np.nan)),
    ("positions", lambda a: np.tile(a["positions"][:1], (len(a["positions"]), 1))),  # no motion
    ("imu_times", lambda a: a["imu_times"][::-1]),
    ("imu_times", lambda a: np.full_like(a["imu_times"], np.nan)),
    ("optical_times", lambda a: a["optical_times"] + 100.0),  # no overlap
    ("optical_times", lambda a: "soon"),
    ("search_s", lambda a: -0.1),
    ("cutoff_hz", lambda a: 14.0),  # beyond what 30 Hz cameras resolve
    ("fit_tilt", lambda a: "yes"),
])
def test_bad_input_is_named(short_recording, name, change):
    arguments = _arguments(short_recording)
    arguments[name] = change(arguments)
    with pytest.raises(ValueError, match=name):
        estimate_alignment(**arguments)


def test_short_recording_is_refused(short_recording):
    arguments = _arguments(short_recording)
    keep = arguments["optical_times"] < arguments["optical_times"][0] + 1.5
    arguments["optical_times"], arguments["positions"] = arguments["optical_times"][keep], \
        arguments["positions"][keep]
    with pytest.raises(ValueError, match="optical_times"):
        estimate_alignment(**arguments)


def test_missing_and_invalid_imu_samples_are_left_out():
    enu_to_board = quat_from_rotvec([0.3, -1.2, 2.0])
    lever, offset = [-45.0, 10.0, 25.0], 0.05
    rec, t_cam, positions = recording(2, enu_to_board, lever, offset, seconds=16.0)
    gyr, acc, q = rec.gyr.copy(), rec.acc.copy(), rec.truth.copy()
    rng = np.random.default_rng(8)
    gyr[rng.choice(len(gyr), 40, replace=False)] = np.nan  # single samples with a NaN
    q[rng.choice(len(q), 20, replace=False)] = 0.0  # not a rotation
    lost = (rec.t > 7.0) & (rec.t < 7.5)  # a dropout of 0.5 s
    fit = estimate_alignment(rec.t[~lost], gyr[~lost], acc[~lost], q[~lost], t_cam, positions)
    print(angle_deg(fit.enu_to_board, enu_to_board), 1000 * (fit.clock_offset_s - offset), fit.samples)
    assert angle_deg(fit.enu_to_board, enu_to_board) < 1.0
    assert abs(fit.clock_offset_s - offset) < 0.002
    np.testing.assert_allclose(fit.lever_arm_mm, lever, atol=5.0)
    complete = estimate_alignment(rec.t, rec.gyr, rec.acc, rec.truth, t_cam, positions)
    assert fit.samples < complete.samples - 30  # about 1.9 s around the dropout left out
