"""The simulated climber's truth for the IMU fusion: lever arms, turning feet, dark windows, clocks."""

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from vreelab.camera import project_points
from vreelab.conventions import FOOT_INDICES, LIMBS
from vreelab.fusion.filter import ENU_TO_BOARD
from vreelab.inertial import GRAVITY
from vreelab.rotations import quat_conjugate, quat_multiply, quat_rotate, rotvec_from_quat
from vreelab.sim.climber import Climber, MotionParameters
from vreelab.sim.imu import LEVER_ARM_LATERAL_MM, LEVER_ARM_NORMAL_MM, body_rates
from vreelab.sim.params import ImuModel, SimParameters
from vreelab.sources import SimulatedClimb

# Digests of seed 0's marker positions (50 instants over 3 s, rounded to 1e-6 mm) and of three IR
# frames of camera left-high, computed with the simulator before the IMU got its lever arms and the
# feet their turns: neither may change what the cameras see.
MARKERS_SHA256 = "10b1f40b422ade3dd3ffd512018158a6c6e2d2d5bf0574edb931d4686d5aa132"
FRAMES_SHA256 = {
    ("left-high", 10): "fdc574a5318e55c20eb2f605f58dbff619abc1d2c77dcdf1e09e7dc8ae678b11",
    ("left-high", 45): "aaf67102c910b5825e6ec32983e286773f6a21e7f5c3028ce517d7dfd9d5868c",
    ("right-low", 10): "59b96706247802db8743ca4dbb83fab8e1435569522cf175d987a82e0f59ee2e",
}

#: An IMU without noise or bias, so that its samples are the motion's exact functions.
EXACT = replace(ImuModel(), gyr_noise_density=0.0, gyr_bias_rad_s=0.0, gyr_bias_walk=0.0,
                acc_noise_density=0.0, acc_bias_m_s2=0.0)


@pytest.fixture(scope="module")
def climb():
    return SimulatedClimb(seconds=3.0, seed=0)


@pytest.fixture(scope="module")
def exact():
    return SimulatedClimb(seconds=8.0, seed=0, params=replace(SimParameters(), imu=EXACT), still_s=1.0)


def _angles_deg(q_from, q_to):
    return np.degrees(np.linalg.norm(rotvec_from_quat(quat_multiply(quat_conjugate(q_from), q_to)), axis=-1))


def test_markers_and_ir_frames_are_unchanged(climb):
    markers = climb.marker_positions(np.linspace(0.0, 3.0, 50))
    assert hashlib.sha256(np.round(markers, 6).tobytes()).hexdigest() == MARKERS_SHA256
    for (camera, index), digest in FRAMES_SHA256.items():
        assert hashlib.sha256(climb.ir_frame(camera, index).image.tobytes()).hexdigest() == digest


def test_marker_is_the_imu_plus_its_turned_lever_arm(climb):
    t = np.linspace(0.0, 3.0, 61)
    r = climb.imu_lever_arms_mm
    assert r.shape == (4, 3)
    # Seeded within the assumed housing: 18-28 mm along the normal, up to 8 mm across it.
    length = np.linalg.norm(r, axis=1)
    assert np.all(length >= LEVER_ARM_NORMAL_MM[0])
    assert np.all(length <= np.hypot(LEVER_ARM_NORMAL_MM[1], np.sqrt(2) * LEVER_ARM_LATERAL_MM))
    imu = climb.imu_positions(t)
    turned = quat_rotate(climb.orientations_world(t), r[None])
    np.testing.assert_allclose(imu + turned, climb.marker_positions(t), atol=1e-9)
    # The positions simulate_imu differentiated (ENU, m) are the same points.
    for k, motion in enumerate(climb._motions()):
        q, p = motion(t)
        np.testing.assert_allclose(quat_rotate(climb.enu_to_world, 1000.0 * p), imu[:, k], atol=1e-9)
        np.testing.assert_allclose(q, climb.orientations(t)[:, k], atol=0)
    # Distinct seeds give distinct lever arms.
    assert not np.allclose(SimulatedClimb(seconds=1.0, seed=1).imu_lever_arms_mm, r)


def test_enu_to_world_turns_gravity_down_the_wall_and_matches_the_resting_accelerometer():
    climb = SimulatedClimb(seconds=1.0, seed=2)
    np.testing.assert_allclose(quat_rotate(climb.enu_to_world, [0.0, 0.0, -GRAVITY]), [0.0, -GRAVITY, 0.0],
                               atol=1e-12)
    assert _angles_deg(climb.enu_to_world, ENU_TO_BOARD) < 1e-9  # the fusion filter's default
    for k, recording in enumerate(climb.imu_recordings):
        rest = recording.t < -0.5
        q = climb.orientations_world(recording.t[rest])[:, k]
        up = quat_rotate(q, recording.acc[rest]).mean(axis=0)  # the specific force at rest: up, +y
        bound = np.sqrt(3) * ImuModel().acc_bias_m_s2 + 0.01
        np.testing.assert_allclose(up, [0.0, GRAVITY, 0.0], atol=bound)


def _specific_force(positions, q, t, h=1e-3):
    """What a perfect accelerometer of orientation q (T, 4) (sensor to world) at the points
    ``positions(t)`` (T, 3) mm, world, measures: (T, 3), m/s^2, sensor frame."""
    a = (positions(t + h) - 2.0 * positions(t) + positions(t - h)) / (h * h) / 1000.0
    return quat_rotate(quat_conjugate(q), a + np.array([0.0, GRAVITY, 0.0]))


def test_accelerometer_feels_the_imus_point_with_the_lever_arm_terms(exact):
    h = 1e-3
    for k, recording in enumerate(exact.imu_recordings):
        keep = recording.t > 0.2  # in motion (the climber starts at t = 0), away from the start
        t = recording.t[keep]
        q = exact.orientations_world(t)[:, k]
        at_imu = _specific_force(lambda s, k=k: exact.imu_positions(s)[:, k], q, t, h)
        at_marker = _specific_force(lambda s, k=k: exact.marker_positions(s)[:, k], q, t, h)
        np.testing.assert_allclose(recording.acc[keep], at_imu, atol=2e-4)
        # The difference is the rigid body's: marker = imu + alpha x r + omega x (omega x r).
        r = exact.imu_lever_arms_mm[k] / 1000.0
        motion = exact._motions()[k]
        omega = body_rates(motion, t)
        alpha = (body_rates(motion, t + h) - body_rates(motion, t - h)) / (2.0 * h)
        lever = np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
        np.testing.assert_allclose(at_marker - at_imu, lever, atol=5e-3)
        # ... large enough to matter: tens of mm turning at a few rad/s.
        assert np.max(np.linalg.norm(lever, axis=1)) > 0.1


def test_feet_turn_smoothly_within_the_ankles_range():
    climber = Climber(duration_s=20.0, seed=0)
    m = climber.motion
    t = np.arange(-0.5, 20.0, 1e-3)
    steps = [move for move in climber.plan if move.kind == "step" and move.end_s < t[-1]]
    assert len(steps) >= 4
    q = climber.foot_rotations(t)
    assert q.shape == (len(t), 2, 4) and climber.foot_rotations(1.0).shape == (2, 4)
    np.testing.assert_allclose(q[t <= 0], np.broadcast_to([1.0, 0, 0, 0], q[t <= 0].shape), atol=1e-12)
    # Toe-down pitch of the foot's x axis: drawn range mid-step, only the sway while standing.
    toe = quat_rotate(q, [1.0, 0.0, 0.0])
    pitch = np.degrees(np.arcsin(-toe[..., 2]))
    for move in steps:
        foot = FOOT_INDICES.index(LIMBS.index(move.limb))
        mid = np.argmin(np.abs(t - 0.5 * (move.start_s + move.end_s)))
        low, high = m.foot_step_pitch_range_deg
        assert low - 1e-6 <= pitch[mid, foot] <= high + 1e-6
    moving = np.zeros((len(t), 2), bool)
    for move in steps:
        moving[(t >= move.start_s) & (t <= move.end_s), FOOT_INDICES.index(LIMBS.index(move.limb))] = True
    assert np.max(np.abs(pitch[~moving])) <= m.foot_sway_deg + 1e-9
    # Turned by more than a few degrees over the climb, never beyond the ankle's range.
    angle = _angles_deg(np.broadcast_to([1.0, 0, 0, 0], q.shape), q)
    assert np.all(angle.max(axis=0) > 10.0) and angle.max() < 50.0
    # Smooth: the angular rate changes by little from one ms to the next (no kink), and the
    # angular acceleration too (twice differentiable, as the lever arm's accelerometer needs).
    rate = 2.0 * rotvec_from_quat(quat_multiply(quat_conjugate(q[:-1]), q[1:])) / 2e-3
    rate_step = np.linalg.norm(np.diff(rate, axis=0), axis=-1)
    assert rate_step.max() < 0.5  # rad/s per ms: below 500 rad/s^2
    assert np.linalg.norm(np.diff(rate, 2, axis=0), axis=-1).max() < 0.01


def test_foot_trackers_turn_and_the_markers_do_not_follow():
    longer = SimulatedClimb(seconds=20.0, seed=0)
    t = np.linspace(0.0, 20.0, 2001)
    q = longer.orientations_world(t)
    for i in FOOT_INDICES:
        assert _angles_deg(q[0, i], q[:, i]).max() > 10.0
    np.testing.assert_array_equal(longer.marker_positions(t), longer.wall.scene.climber.marker_positions(t))


def test_bad_foot_parameters_are_refused_by_name():
    for kwargs, name in (({"foot_step_pitch_range_deg": (30.0, 10.0)}, "foot_step_pitch_range_deg"),
                         ({"foot_yaw_deg": -1.0}, "foot_yaw_deg"),
                         ({"foot_sway_deg": np.nan}, "foot_sway_deg"),
                         ({"foot_sway_frequency_range_hz": (0.1, 50.0)}, "foot_sway_frequency_range_hz")):
        with pytest.raises(ValueError, match=name):
            MotionParameters(**kwargs)


def _blob_max(image, camera, point, half=8):
    u, v = np.round(project_points(camera, point[None])[0]).astype(int)
    return int(image[v - half:v + half + 1, u - half:u + half + 1].max())


def test_a_dark_marker_is_absent_from_the_frames_of_its_window_only(climb):
    dark = SimulatedClimb(seconds=3.0, seed=0, dark={"left_foot": [(1.2, 1.8)], "right_hand": [(2.9, 3.0)]})
    assert dark.dark == {"left_foot": ((1.2, 1.8),), "right_hand": ((2.9, 3.0),)}
    sim_camera = climb.wall.ir_cameras[0]
    foot = LIMBS.index("left_foot")
    for index, inside in ((10, False), (45, True), (80, False)):
        start = climb.wall.truth(sim_camera.name, index).exposure_start_s
        point = climb.marker_positions([start])[0, foot]
        lit, unlit = climb.ir_frame(sim_camera.name, index).image, dark.ir_frame(sim_camera.name, index).image
        assert _blob_max(lit, sim_camera.camera, point) == 255
        if inside:
            assert _blob_max(unlit, sim_camera.camera, point) < 50
            assert not dark.wall.truth(sim_camera.name, index).visible[foot]
            others = np.ones(4, bool)
            others[foot] = False
            truth = climb.wall.truth(sim_camera.name, index).visible
            mine = dark.wall.truth(sim_camera.name, index).visible
            np.testing.assert_array_equal(mine[others], truth[others])
        else:
            np.testing.assert_array_equal(unlit, lit)
    views, dark_views = climb.marker_views([1.0, 1.5, 2.0]), dark.marker_views([1.0, 1.5, 2.0])
    assert views[1, foot] > 0 and dark_views[1, foot] == 0
    np.testing.assert_array_equal(np.delete(dark_views, 1, axis=0), np.delete(views, 1, axis=0))
    np.testing.assert_array_equal(np.delete(dark_views[1], foot), np.delete(views[1], foot))


def test_dark_windows_survive_rendering_ahead_in_workers():
    windows = {"left_hand": [(0.0, 0.2)], "right_foot": [(0.0, 0.2)]}
    on_the_fly = SimulatedClimb(seconds=0.2, seed=5, dark=windows)
    prepared = SimulatedClimb(seconds=0.2, seed=5, dark=windows)
    prepared.prepare(processes=2)
    lit = SimulatedClimb(seconds=0.2, seed=5)
    differ = 0
    for sim_camera in lit.wall.ir_cameras:
        for index in np.flatnonzero(lit.wall.schedules[sim_camera.name].delivered):
            assert (sim_camera.name, index) in prepared._prepared["ir"]
            a, b = on_the_fly.ir_frame(sim_camera.name, index), prepared.ir_frame(sim_camera.name, index)
            np.testing.assert_array_equal(a.image, b.image)
            differ += not np.array_equal(a.image, lit.ir_frame(sim_camera.name, index).image)
    assert differ > 10


def test_tracker_clock_offsets_shift_the_sample_timestamps_only():
    offsets = np.array([0.010, -0.025, 0.0, 0.040])
    base = SimulatedClimb(seconds=0.5, seed=4)
    shifted = SimulatedClimb(seconds=0.5, seed=4, imu_clock_offsets_s=offsets)
    np.testing.assert_array_equal(base.imu_clock_offsets_s, np.zeros(4))
    np.testing.assert_array_equal(shifted.imu_clock_offsets_s, offsets)
    times, kinds, sources, indices = shifted._schedule()
    imu = kinds == 2
    history = shifted.imu_history()
    for k in range(4):
        a, b = base.imu_recordings[k], shifted.imu_recordings[k]
        np.testing.assert_allclose(b.t, a.t - offsets[k], atol=1e-12)
        np.testing.assert_array_equal(b.acc, a.acc)
        np.testing.assert_array_equal(b.truth, a.truth)
        sample = shifted.imu_sample(k, 7)
        assert sample.timestamp_s == b.t[7] and np.array_equal(sample.acc, a.acc[7])
        # Events and history split the samples at t = 0 on the true clock, as without offsets.
        mine = indices[imu & (sources == k)]
        np.testing.assert_allclose(times[imu & (sources == k)], b.t[mine], atol=0)
        before = [e for e in history if e.tracker == k + 1]
        assert len(before) + len(mine) == len(b.t)
        assert all(e.timestamp_s + offsets[k] < 0.0 for e in before)
        assert np.all(b.t[mine] + offsets[k] >= 0.0)
        np.testing.assert_array_equal(mine, np.flatnonzero(a.t >= 0.0))


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"dark": {"left_knee": [(0.0, 1.0)]}}, "dark"),
    ({"dark": {"left_hand": [(1.0, 0.5)]}}, r"dark\['left_hand'\]"),
    ({"dark": {"left_hand": [(0.0, np.nan)]}}, r"dark\['left_hand'\]"),
    ({"dark": {"left_hand": (0.0, 1.0)}}, r"dark\['left_hand'\]"),
    ({"dark": {"left_hand": 3}}, r"dark\['left_hand'\]"),
    ({"dark": [("left_hand", (0.0, 1.0))]}, "dark"),
    ({"imu_clock_offsets_s": [0.0, 0.0, 0.0]}, "imu_clock_offsets_s"),
    ({"imu_clock_offsets_s": [0.0, np.inf, 0.0, 0.0]}, "imu_clock_offsets_s"),
    ({"imu_clock_offsets_s": ["a", "b", "c", "d"]}, "imu_clock_offsets_s"),
])
def test_bad_arguments_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SimulatedClimb(seconds=0.2, seed=0, **kwargs)
