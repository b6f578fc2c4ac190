"""Alignment to the wall and the limbs, against the simulated climber's truth."""

from dataclasses import replace

import numpy as np
import pytest

from vreelab.conventions import LIMBS
from vreelab.inertial import (
    T_POSE,
    Alignment,
    ComplementaryFilter,
    alignment_from_json,
    mount_rotation_from_tpose,
    wall_rotation_from_edge,
)
from vreelab.metrics import orientation_errors
from vreelab.rotations import quat_conjugate, quat_multiply, quat_rotate
from vreelab.sim.climber import Climber
from vreelab.sim.imu import climber_mounts, imu_scene, limb_frames, resting_motion, simulate_imu, wall_to_enu
from vreelab.sim.params import ImuModel


def held(q_rest, seed, model=None):
    """The filter's output over the last 2 s of a tracker held still for 8 s."""
    rec = simulate_imu(resting_motion(q_rest), 8.0, model, seed=seed)
    q = ComplementaryFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    return q[-150:]


def test_alignment_recovers_wall_and_mounts_and_limb_orientations():
    w2e = wall_to_enu()
    # 1. The tracker flat against the board's edge: its sensor frame is the wall frame.
    truth = np.array([w2e[0], -w2e[1], -w2e[2], -w2e[3]])
    # Exact but for the sensors' noise when the accelerometer has no offset ...
    ideal = wall_rotation_from_edge(held(w2e, seed=1, model=replace(ImuModel(), acc_bias_m_s2=0.0)))
    assert np.degrees(orientation_errors(ideal[None], truth[None])[0][0]) < 0.3
    # ... and within what the FXOS8700CQ's offset (up to 0.2 m/s^2 per axis) tilts any estimate by.
    enu_to_wall = wall_rotation_from_edge(held(w2e, seed=1))
    assert np.degrees(orientation_errors(enu_to_wall[None], truth[None])[0][0]) < 3.5
    level = wall_rotation_from_edge(held(w2e, seed=1), level=True)
    np.testing.assert_allclose(quat_rotate(quat_conjugate(level), [0, 1, 0]), [0, 0, 1], atol=1e-12)
    assert np.degrees(orientation_errors(level[None], truth[None])[0][0]) < 3.5
    # 2. T-pose: each tracker's sensor-to-limb rotation.
    mounts = climber_mounts(seed=5)
    tpose = {limb: quat_multiply(w2e, quat_multiply(T_POSE[limb], mounts[i])) for i, limb in enumerate(LIMBS)}
    alignment = Alignment(enu_to_wall, {
        limb: mount_rotation_from_tpose(held(tpose[limb], 10 + i), enu_to_wall, limb)
        for i, limb in enumerate(LIMBS)})
    for i, limb in enumerate(LIMBS):
        err = orientation_errors(alignment.sensor_to_limb[limb][None], mounts[i][None])[0][0]
        assert np.degrees(err) < 5.0
    # 3. Climbing: limb orientations in the wall frame against the simulator's truth.
    recs = imu_scene("climber", 20.0, seed=5)
    climber = Climber(duration_s=15.0, seed=5)
    t = np.maximum(recs[0].t - 5.0, 0.0)
    limb_to_enu, _ = limb_frames(climber, t)
    e2w = np.array([w2e[0], -w2e[1], -w2e[2], -w2e[3]])
    for i, (limb, rec) in enumerate(zip(LIMBS, recs, strict=True)):
        q = ComplementaryFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
        estimate = alignment.apply(limb, q)
        truth_limb = quat_multiply(e2w, limb_to_enu[:, i])
        err = np.degrees(orientation_errors(estimate[len(t) // 2:], truth_limb[len(t) // 2:])[0])
        assert np.sqrt(np.mean(err**2)) < 5.0, limb
        # Without the alignment the stream is far from the limb's wall-frame orientation.
        raw_err = np.degrees(orientation_errors(q[len(t) // 2:], truth_limb[len(t) // 2:])[0])
        assert np.sqrt(np.mean(raw_err**2)) > 20.0


def test_alignment_file_round_trip_and_validation():
    a = Alignment(wall_to_enu(), {"left_hand": T_POSE["left_hand"]})
    b = alignment_from_json(a.to_json(), "session.json")
    np.testing.assert_allclose(b.enu_to_wall, a.enu_to_wall)
    np.testing.assert_allclose(b.sensor_to_limb["left_hand"], T_POSE["left_hand"])
    with pytest.raises(ValueError, match=r"session\.json: version"):
        alignment_from_json(a.to_json().replace('"version": 1', '"version": 9'), "session.json")
    with pytest.raises(ValueError, match="enu_to_wall"):
        alignment_from_json('{"version": 1, "enu_to_wall": [1, 0, 0, NaN]}', "session.json")
    with pytest.raises(ValueError, match="unknown limb"):
        Alignment(wall_to_enu(), {"tail": [1, 0, 0, 0]})
    with pytest.raises(ValueError, match="no sensor-to-limb"):
        a.apply("right_foot", np.array([[1.0, 0, 0, 0]]))
