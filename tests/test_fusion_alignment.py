"""Tests of vreelab.fusion.alignment against the simulated IMU's truth."""

import math

import numpy as np
import pytest

from vreelab.fusion.alignment import ImuAlignment, estimate_alignment, imu_alignment_from_json
from vreelab.inertial import ComplementaryFilter
from vreelab.rotations import quat_conjugate, quat_from_rotvec, quat_multiply, quat_rotate, rotvec_from_quat
from vreelab.sim.imu import simulate_imu, wall_to_enu
from vreelab.sim.params import ImuModel

STILL_S = 2.0  # the tracker lies still first (the orientation filter learns its gyroscope bias)


def hand_motion(seed, rotate=True):
    """A wrist waved by hand: sums of sinusoids of 0.4-1.5 Hz, about 1 m/s and 5 m/s^2, turning by
    up to about a radian per axis (or not at all), after a smooth start of 1 s."""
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
        s = np.clip(t - STILL_S, 0.0, None)
        envelope = (0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0, 1)))[:, None]
        p = np.array([0.5, 0.3, 1.2]) + envelope * sum(
            amp[i] * (np.sin(2 * np.pi * freq[i] * s[:, None] + phase[i]) - np.sin(phase[i])) for i in range(2))
        rv = envelope * sum(ramp[i] * (np.sin(2 * np.pi * rfreq[i] * s[:, None] + rphase[i]) - np.sin(rphase[i]))
                            for i in range(2))
        return quat_multiply(q0, quat_from_rotvec(rv)), p

    return motion


def recording(seed, enu_to_board, lever_mm, offset_s, seconds=14.0, rate_hz=200.0, rotate=True,
              noise_mm=0.3, camera_hz=30.0):
    """IMU samples (tracker clock) and optical positions (camera clock, board frame, mm, NaN gaps)."""
    motion = hand_motion(seed, rotate)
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


CASES = [  # seed, ENU-to-board rotation, lever arm (mm), clock offset (s), IMU rate (Hz)
    (1, quat_conjugate(wall_to_enu()), [30.0, -20.0, 15.0], 0.037, 200.0),
    (2, quat_from_rotvec([0.3, -1.2, 2.0]), [-45.0, 10.0, 25.0], -0.120, 200.0),
    (3, quat_from_rotvec([2.5, 0.4, -0.7]), [10.0, 50.0, -20.0], 0.250, 75.0),
]


@pytest.mark.parametrize("seed, enu_to_board, lever, offset, rate", CASES)
def test_alignment_recovers_truth(seed, enu_to_board, lever, offset, rate):
    rec, t_cam, positions = recording(seed, enu_to_board, lever, offset, rate_hz=rate)
    fit = estimate_alignment(rec.t, rec.gyr, rec.acc, rec.truth, t_cam, positions)
    print(seed, angle_deg(fit.enu_to_board, enu_to_board), 1000 * (fit.clock_offset_s - offset),
          fit.lever_arm_mm - lever, fit.rotation_std_deg, fit.clock_offset_std_s, fit.lever_arm_std_mm,
          fit.residual_rms_m_s2)
    assert angle_deg(fit.enu_to_board, enu_to_board) < 1.0
    assert abs(fit.clock_offset_s - offset) < 0.002
    assert fit.lever_arm_determined
    np.testing.assert_allclose(fit.lever_arm_mm, lever, atol=5.0)
