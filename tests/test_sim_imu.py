"""The simulated IMU against its model: noise, bias, field, distortion, motions."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vreelab.rotations import quat_conjugate, quat_rotate
from vreelab.sim.hard_motion import HARD_SCENES, hard_motion, peak_g
from vreelab.sim.imu import (
    IMU_SCENES,
    MagneticDisturbance,
    earth_field,
    imu_scene,
    noise_density,
    simulate_imu,
    tumbling_motion,
    wall_to_enu,
)
from vreelab.sim.params import ImuModel, SimParameters


def test_earth_field_of_vienna():
    field = earth_field()
    assert math.isclose(np.linalg.norm(field), 48.0)
    assert math.isclose(math.degrees(math.atan2(-field[2], field[1])), 64.0)
    assert SimParameters().imu == ImuModel()


def test_resting_noise_and_bias_follow_the_model():
    model = replace(ImuModel(), gyr_bias_walk=0.0)
    rec = imu_scene("resting-tracker", 60.0, model, seed=1)[0]
    np.testing.assert_allclose(noise_density(rec.gyr, model.rate_hz), model.gyr_noise_density, rtol=0.05)
    np.testing.assert_allclose(noise_density(rec.acc, model.rate_hz), model.acc_noise_density, rtol=0.05)
    np.testing.assert_allclose(noise_density(rec.mag, model.rate_hz), model.mag_noise_density_ut, rtol=0.05)
    np.testing.assert_allclose(rec.gyr.mean(axis=0), rec.gyr_bias[0], atol=1e-4)
    assert np.all(np.abs(rec.gyr_bias[0]) <= model.gyr_bias_rad_s)
    np.testing.assert_allclose(np.linalg.norm(rec.acc.mean(axis=0)), 9.80665, atol=0.6)
    np.testing.assert_allclose(rec.mag.mean(axis=0), quat_rotate(quat_conjugate(rec.truth[0]), earth_field()),
                               atol=0.1)
    # Half and double noise scale the densities.
    assert ImuModel().scaled(2.0).gyr_noise_density == 2 * ImuModel().gyr_noise_density


def test_rotation_rate_and_distortion():
    model = replace(ImuModel(), gyr_noise_density=0.0, gyr_bias_rad_s=0.0, gyr_bias_walk=0.0,
                    mag_noise_density_ut=0.0)
    rec = imu_scene("rotating-tracker", 10.0, model, seed=2, still_s=0.0)[0]
    steady = rec.t > 3.0
    np.testing.assert_allclose(rec.gyr[steady], np.tile([0, 0, math.pi / 2], (steady.sum(), 1)), atol=1e-6)
    # Raw = inv(soft_iron) @ m + hard_iron, so the correction recovers the field exactly.
    corrected = (rec.mag_raw - rec.hard_iron) @ rec.soft_iron.T
    np.testing.assert_allclose(corrected, rec.mag, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(rec.truth, axis=1), 1.0)


def test_disturbance_and_scenes():
    disturbance = MagneticDisturbance(2.0, 1.0, (10.0, 0.0, 0.0), ramp_s=0.5)
    np.testing.assert_allclose(disturbance(np.array([0.0, 1.5, 2.5, 3.25, 4.0]))[:, 0], [0, 0, 10, 5, 0])
    model = replace(ImuModel(), mag_noise_density_ut=0.0)
    rec = simulate_imu(tumbling_motion(), 4.0, model, disturbances=(disturbance,))
    world = quat_rotate(rec.truth, rec.mag)
    np.testing.assert_allclose(world[int(2.5 * 75)], earth_field() + np.array([10.0, 0, 0]), atol=1e-9)
    climber = imu_scene("climber", 8.0, seed=3)
    assert [r.name for r in climber] == ["left_hand", "left_foot", "right_hand", "right_foot"]
    for rec in climber:
        assert np.all(np.isfinite(rec.gyr)) and np.all(np.isfinite(rec.acc))
    assert set(IMU_SCENES) == {"resting-tracker", "rotating-tracker", "climber", "shaking",
                               "shaking-continuous", "slaps", "falls"}
    with pytest.raises(ValueError, match="unknown IMU scene"):
        imu_scene("juggling")
    # The wall faces south by default: its outward normal (z) is ENU's -y.
    np.testing.assert_allclose(quat_rotate(wall_to_enu(), [0, 0, 1]), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(quat_rotate(wall_to_enu(), [0, 1, 0]), [0, 0, 1], atol=1e-12)


@pytest.mark.parametrize("scene", HARD_SCENES)
def test_hard_translations_are_the_pulses_and_come_back_to_rest(scene):
    """The accelerometer sees exactly the pulses' accelerations (the closed-form double integral
    differentiated twice); every movement ends at rest; the class reaches beyond +-8 g."""
    motion, pulses = hard_motion(scene, 40.0, seed=3)
    t = np.linspace(0.0, 40.0, 4001)
    h = 1e-4
    p = [motion(t + k * h)[1] for k in (-1, 0, 1)]
    np.testing.assert_allclose((p[2] - 2 * p[1] + p[0]) / h**2, pulses.acceleration(t), atol=0.05 * 9.80665)
    velocity = (motion(np.array([40.0 + h]))[1] - motion(np.array([40.0 - h]))[1]) / (2 * h)
    assert (pulses.start_s + pulses.width_s).max() < 40.0  # all movements end within the scene
    np.testing.assert_allclose(velocity, 0.0, atol=1e-6)
    assert np.all(np.abs(motion(t)[1] - motion(t[:1])[1]).max(axis=0) < 8.0)  # metres: it stays near
    assert peak_g(pulses, 40.0) > 8.0 if scene != "falls" else peak_g(pulses, 40.0) > 3.0
    model = replace(ImuModel(rate_hz=200.0), acc_range_m_s2=8.0 * 9.80665)
    rec = imu_scene(scene, 40.0, model, seed=3)[0]
    # still for the first seconds
    np.testing.assert_allclose(np.linalg.norm(rec.acc[: 4 * 200], axis=1), 9.80665, atol=0.5)
    assert np.abs(rec.acc).max() <= model.acc_range_m_s2
    q, _ = motion(t)
    np.testing.assert_allclose(rec.truth[::50], motion(rec.t[::50])[0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="unknown hard-translation scene"):
        hard_motion("juggling", 10.0)
