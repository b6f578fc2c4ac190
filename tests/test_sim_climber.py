from itertools import pairwise

import numpy as np
import pytest

from vreelab.conventions import LIMBS
from vreelab.sim.climber import (
    BodyDimensions,
    Climber,
    MotionParameters,
    Solids,
    occluded,
)

RNG_SEED = 20180601
DT = 1e-3  # s, the 1 kHz sampling of the continuity checks
#: The four IR cameras' centres (rigs at x = -+1000, 2.5 m out, high and low), mm.
IR_CAMERAS = np.array([[-1000.0, 800.0, 2500.0], [-1000.0, -1200.0, 2500.0],
                       [1000.0, 800.0, 2500.0], [1000.0, -1200.0, 2500.0]])
NO_CAPSULES = dict(capsule_a=np.zeros((0, 3)), capsule_b=np.zeros((0, 3)), capsule_radius=np.zeros(0),
                   capsule_names=())
NO_SPHERES = dict(sphere_center=np.zeros((0, 3)), sphere_radius=np.zeros(0), sphere_names=())


@pytest.fixture(scope="module")
def climber():
    return Climber(duration_s=60.0, seed=0)


@pytest.fixture(scope="module")
def trajectory(climber):
    t = np.arange(0.0, 60.0, DT)
    return t, climber.marker_positions(t)


def spheres(centers, radii):
    centers = np.atleast_2d(np.asarray(centers, float))
    return Solids(sphere_center=centers, sphere_radius=np.atleast_1d(np.asarray(radii, float)),
                  sphere_names=tuple(f"s{k}" for k in range(len(centers))), **NO_CAPSULES)


def capsules(a, b, radii):
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    return Solids(capsule_a=a, capsule_b=b, capsule_radius=np.atleast_1d(np.asarray(radii, float)),
                  capsule_names=tuple(f"c{k}" for k in range(len(a))), **NO_SPHERES)


def select(solids, names):
    """The climber's capsules called ``names`` only."""
    keep = [solids.capsule_names.index(name) for name in names]
    return capsules(solids.capsule_a[keep], solids.capsule_b[keep], solids.capsule_radius[keep])


# ---------------------------------------------------------------- dimensions
def test_marker_order_is_the_stream_order():
    assert LIMBS == ("left_hand", "left_foot", "right_hand", "right_foot")
    markers = Climber(duration_s=2.0).marker_positions(0.0)
    assert markers[0, 0] < markers[2, 0] and markers[1, 0] < markers[3, 0]  # left at smaller x
    assert min(markers[0, 1], markers[2, 1]) > max(markers[1, 1], markers[3, 1])  # hands above feet


def test_segment_lengths_scale_with_stature_and_can_be_overridden():
    dims = BodyDimensions(stature_mm=1600.0)
    np.testing.assert_allclose([dims.upper_arm_mm, dims.forearm_mm, dims.thigh_mm, dims.shank_mm,
                                dims.shoulder_width_mm],
                               1600.0 * np.array([0.186, 0.146, 0.245, 0.246, 0.259]))
    assert BodyDimensions(upper_arm_mm=300.0).upper_arm_mm == 300.0
    assert BodyDimensions(upper_arm_mm=300.0).forearm_mm == pytest.approx(0.146 * 1750.0)


@pytest.mark.parametrize("kwargs, name", [
    (dict(stature_mm=-1.0), "stature_mm"),
    (dict(torso_depth_mm=0.0), "torso_depth_mm"),
    (dict(foot_marker_from_toe=1.5), "foot_marker_from_toe"),
])
def test_bad_dimensions_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BodyDimensions(**kwargs)


@pytest.mark.parametrize("kwargs, name", [
    (dict(hand_lift_range_mm=(100.0, 50.0)), "hand_lift_range_mm"),
    (dict(min_hand_speed_mm_s=3000.0), "min_hand_speed_mm_s"),
    (dict(cross_through_probability=1.5), "cross_through_probability"),
])
def test_bad_motion_parameters_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MotionParameters(**kwargs)


def test_bad_duration_and_times_are_refused():
    with pytest.raises(ValueError, match="duration_s"):
        Climber(duration_s=0.0)
    with pytest.raises(ValueError, match="t must"):
        Climber(duration_s=2.0).marker_positions(np.zeros((2, 2)))


# ----------------------------------------------------------------- the motion
def test_marker_shapes_for_scalar_and_array_times(climber):
    assert climber.marker_positions(1.0).shape == (4, 3)
    assert climber.marker_positions(np.array([1.0, 2.0, 3.0])).shape == (3, 4, 3)
    assert climber.marker_velocities(1.0).shape == (4, 3)
    np.testing.assert_array_equal(climber.marker_positions(np.array([7.3]))[0], climber.marker_positions(7.3))
    # Outside the plan the climber holds still.
    np.testing.assert_array_equal(climber.marker_positions(-5.0), climber.marker_positions(0.0))
    end = climber.plan[-1].end_s
    np.testing.assert_array_equal(climber.marker_positions(end + 10.0), climber.marker_positions(end + 1.0))


def test_poses_for_many_times_equal_one_time_at_a_time(climber):
    # Times in moves, between them and outside the plan, unsorted and repeated.
    times = np.concatenate([np.random.default_rng(RNG_SEED).uniform(-1.0, 62.0, 60), [7.3, 7.3, 0.0]])
    solids, markers = climber.solids_and_markers(times)
    joints = climber.joints(times)
    positions, velocities = climber.markers_and_velocities(times)
    assert len(solids) == len(times) and markers.shape == (len(times), 4, 3)
    np.testing.assert_array_equal(positions, markers)
    np.testing.assert_array_equal(climber.marker_velocities(times), velocities)
    for k, t in enumerate(times):
        one_solids, one_markers = climber.solids_and_markers(float(t))
        np.testing.assert_array_equal(markers[k], one_markers)
        np.testing.assert_array_equal(markers[k], climber.marker_positions(float(t)))
        np.testing.assert_array_equal(velocities[k], climber.marker_velocities(float(t)))
        for name in ("capsule_a", "capsule_b", "capsule_radius", "sphere_center", "sphere_radius"):
            np.testing.assert_array_equal(getattr(solids[k], name), getattr(one_solids, name))
        assert solids[k].capsule_names == one_solids.capsule_names
        for name, value in climber.joints(float(t)).items():
            np.testing.assert_array_equal(joints[name][k], value)
    # The occlusion of many times at once is the one of each time.
    hidden = np.array([occluded(s, m, IR_CAMERAS) for s, m in zip(solids, markers, strict=True)])
    assert hidden.any() and not hidden.all()
    with pytest.raises(ValueError, match="t must"):
        climber.solids_and_markers(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="t must"):
        climber.solids(np.array([1.0, 2.0]))


def test_markers_are_continuous_within_the_speed_limit(climber, trajectory):
    _, positions = trajectory
    step = np.linalg.norm(np.diff(positions, axis=0), axis=-1)  # (T - 1, 4)
    limit = climber.motion.peak_hand_speed_mm_s
    assert step.max() <= limit * DT * 1.05
    hand_peak = step[:, [0, 2]].max() / DT
    assert 1500.0 <= hand_peak <= 2100.0
    # Both feet step too, and more slowly than the fastest hand.
    foot_path = step[:, [1, 3]].sum(axis=0)
    assert np.all(foot_path > 1000.0)
    assert step[:, [1, 3]].max() / DT < hand_peak


def test_hand_move_peak_speeds_span_the_planned_range(climber):
    speeds = np.array([m.peak_speed_mm_s for m in climber.plan if m.kind in ("reach", "cross")])
    assert len(speeds) >= 10
    assert speeds.min() < 1100.0 and speeds.max() > 1700.0
    assert np.all(speeds <= climber.motion.peak_hand_speed_mm_s * 1.001)


def test_only_one_limb_or_the_body_moves_at_a_time(climber):
    moves = sorted(climber.plan, key=lambda m: m.start_s)
    for earlier, later in pairwise(moves):
        assert later.start_s >= earlier.end_s - 1e-9
    assert {m.kind for m in moves} == {"reach", "cross", "step", "shift"}


def test_marker_velocities_match_the_positions(climber, trajectory):
    t, positions = trajectory
    rows = slice(5000, 15000)
    numeric = np.gradient(positions, DT, axis=0)[rows]
    np.testing.assert_allclose(climber.marker_velocities(t[rows]), numeric, atol=2.0)
    # While all limbs hold on and the body is still, nothing moves.
    moves = sorted(climber.plan, key=lambda m: m.start_s)
    gaps = [(a.end_s, b.start_s) for a, b in pairwise(moves) if b.start_s - a.end_s > 0.1]
    still = np.array([0.5 * (a + b) for a, b in gaps])
    np.testing.assert_allclose(climber.marker_velocities(still), 0.0, atol=1e-6)


def test_segment_lengths_are_constant_and_markers_sit_at_their_offsets(climber):
    dims = climber.dimensions
    times = np.random.default_rng(RNG_SEED).uniform(0.0, 60.0, 300)
    pairs = [("shoulder", "elbow", dims.upper_arm_mm), ("elbow", "wrist", dims.forearm_mm),
             ("hip", "knee", dims.thigh_mm), ("knee", "ankle", dims.shank_mm)]
    foot_offsets = []
    for t in times:
        j = climber.joints(t)
        markers = climber.marker_positions(t)
        for side in ("left", "right"):
            for a, b, length in pairs:
                assert abs(np.linalg.norm(j[f"{side}_{a}"] - j[f"{side}_{b}"]) - length) < 1e-6
        wrists = np.array([j["left_wrist"], j["right_wrist"]])
        np.testing.assert_allclose(np.linalg.norm(markers[[0, 2]] - wrists, axis=1),
                                   dims.wrist_marker_offset_mm, atol=1e-9)
        foot_offsets.append(np.linalg.norm(markers[[1, 3]] - [j["left_ankle"], j["right_ankle"]], axis=1))
        # Shoulders and hips are offset along the torso's sideways axis.
        shoulders = np.linalg.norm(j["right_shoulder"] - j["left_shoulder"])
        assert shoulders == pytest.approx(2 * dims.shoulder_offset_mm)
        assert np.linalg.norm(j["right_hip"] - j["left_hip"]) == pytest.approx(2 * dims.hip_offset_mm)
    foot_offsets = np.array(foot_offsets)
    np.testing.assert_allclose(foot_offsets, foot_offsets[0, 0], rtol=1e-9)


def test_wrists_reach_their_holds_without_clamping(climber):
    # The plan keeps every hold within reach, so the IK never has to pull a wrist short: the
    # grip point then moves exactly as planned, at most the lift off the wall away from it.
    t = np.arange(0.0, 60.0, 0.05)
    for time in t:
        j = climber.joints(time)
        for side in ("left", "right"):
            span = np.linalg.norm(j[f"{side}_wrist"] - j[f"{side}_shoulder"])
            assert span < climber.dimensions.upper_arm_mm + climber.dimensions.forearm_mm - 1.0


def test_markers_stay_on_the_wall_in_front_of_it(trajectory):
    _, positions = trajectory
    assert positions[..., 2].min() > 0.0
    assert -1500.0 <= positions[..., 0].min() and positions[..., 0].max() <= 1500.0
    assert -1600.0 <= positions[..., 1].min() and positions[..., 1].max() <= 1400.0
    hands_y = positions[:, [0, 2], 1].mean()
    feet_y = positions[:, [1, 3], 1].mean()
    assert hands_y > feet_y + 800.0
    # Left limbs on the left (world -x), right limbs on the right, on average.
    assert positions[:, 0, 0].mean() < positions[:, 2, 0].mean()
    assert positions[:, 1, 0].mean() < positions[:, 3, 0].mean()


def test_the_body_stays_in_front_of_the_wall(climber):
    for t in np.arange(0.0, 60.0, 0.25):
        s = climber.solids(t)
        lowest = np.minimum(s.capsule_a[:, 2], s.capsule_b[:, 2]) - s.capsule_radius
        assert lowest.min() > -2.0
        assert np.all(s.sphere_center[:, 2] - s.sphere_radius > 0.0)
        torso = select(s, ["torso_left", "torso_right"])
        front = torso.capsule_a[:, 2] - torso.capsule_radius
        np.testing.assert_allclose(front, climber.motion.torso_wall_distance_mm)


def test_a_hand_passes_in_front_of_the_torso_and_is_hidden_there(climber):
    dims, motion = climber.dimensions, climber.motion
    hidden_in_front = 0
    in_front = 0
    for t in np.arange(0.0, 60.0, 0.05):
        j = climber.joints(t)
        markers = climber.marker_positions(t)
        hands = markers[[0, 2]]
        between = (hands[:, 0] > j["left_shoulder"][0]) & (hands[:, 0] < j["right_shoulder"][0])
        level = (hands[:, 1] > j["pelvis"][1]) & (hands[:, 1] < j["neck"][1] + dims.torso_radius_mm)
        under = hands[:, 2] < motion.torso_wall_distance_mm  # between the chest and the wall
        here = between & level & under
        in_front += here.any()
        if here.any():
            seen = ~occluded(climber.solids(t), hands[here], IR_CAMERAS)
            hidden_in_front += np.sum(~seen.any(axis=0))
    assert in_front > 0
    assert hidden_in_front > 0  # the dead zone: no camera sees it


def test_same_seed_same_plan_other_seed_other_plan():
    t = np.linspace(0.0, 20.0, 500)
    a = Climber(duration_s=20.0, seed=3).marker_positions(t)
    np.testing.assert_array_equal(a, Climber(duration_s=20.0, seed=3).marker_positions(t))
    assert np.abs(a - Climber(duration_s=20.0, seed=4).marker_positions(t)).max() > 50.0


def test_no_cross_throughs_when_their_probability_is_zero():
    plan = Climber(motion=MotionParameters(cross_through_probability=0.0), seed=0).plan
    assert not any(m.kind == "cross" for m in plan)
    plan = Climber(motion=MotionParameters(cross_through_probability=1.0), seed=0).plan
    assert sum(m.kind == "cross" for m in plan) >= 5


# ------------------------------------------------------------------ occlusion
def test_sphere_on_the_line_of_sight_occludes_and_beside_it_does_not():
    point, camera = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1000.0]])
    r = 50.0
    assert occluded(spheres([0, 0, 500], r), point, camera)[0, 0]
    assert occluded(spheres([r - 0.5, 0, 500], r), point, camera)[0, 0]
    assert not occluded(spheres([r + 0.5, 0, 500], r), point, camera)[0, 0]
    # On the line but beyond the camera, or behind the point: not between them.
    assert not occluded(spheres([0, 0, 1100], r), point, camera)[0, 0]
    assert not occluded(spheres([0, 0, -100], r), point, camera)[0, 0]


def test_capsule_crossing_the_line_of_sight_occludes():
    point, camera = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1000.0]])
    r = 40.0
    # A horizontal bar across the line at 500 mm, offset in y.
    assert occluded(capsules([-300, 0, 500], [300, 0, 500], r), point, camera)[0, 0]
    assert occluded(capsules([-300, r - 0.5, 500], [300, r - 0.5, 500], r), point, camera)[0, 0]
    assert not occluded(capsules([-300, r + 0.5, 500], [300, r + 0.5, 500], r), point, camera)[0, 0]
    # The bar ends short of the line: only its rounded cap can reach it.
    assert occluded(capsules([r - 0.5, 0, 500], [300, 0, 500], r), point, camera)[0, 0]
    assert not occluded(capsules([r + 0.5, 0, 500], [300, 0, 500], r), point, camera)[0, 0]
    # Parallel to the line of sight, beside it.
    assert not occluded(capsules([r + 0.5, 0, 100], [r + 0.5, 0, 900], r), point, camera)[0, 0]
    assert occluded(capsules([r - 0.5, 0, 100], [r - 0.5, 0, 900], r), point, camera)[0, 0]


def test_ignore_within_leaves_the_markers_own_surface_out():
    point, camera = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1000.0]])
    # A small solid around the point itself (its own limb's surface) is ignored...
    skin = spheres([0, 0, 0], 10.0)
    assert not occluded(skin, point, camera, ignore_within_mm=20.0)[0, 0]
    assert occluded(skin, point, camera, ignore_within_mm=5.0)[0, 0]
    # ... but one the line is still inside beyond the ignored stretch is not.
    assert occluded(spheres([0, 0, 0], 30.0), point, camera, ignore_within_mm=20.0)[0, 0]
    assert occluded(spheres([0, 0, 60], 30.0), point, camera, ignore_within_mm=20.0)[0, 0]
    # A viewpoint inside the ignored stretch sees the point.
    assert not occluded(spheres([0, 0, 5], 3.0), point, np.array([[0.0, 0.0, 10.0]]))[0, 0]


def test_occluded_agrees_with_dense_sampling_of_the_segments():
    rng = np.random.default_rng(RNG_SEED)
    solids = Solids(capsule_a=rng.uniform(-300, 300, (6, 3)), capsule_b=rng.uniform(-300, 300, (6, 3)),
                    capsule_radius=rng.uniform(20, 80, 6), sphere_center=rng.uniform(-300, 300, (3, 3)),
                    sphere_radius=rng.uniform(20, 80, 3), capsule_names=tuple("abcdef"),
                    sphere_names=tuple("xyz"))
    points = rng.uniform(-400, 400, (40, 3))
    viewpoints = rng.uniform(-400, 400, (5, 3)) + np.array([0.0, 0.0, 1500.0])
    ignore = 20.0
    got = occluded(solids, points, viewpoints, ignore_within_mm=ignore)
    assert got.shape == (5, 40)
    s = np.linspace(0.0, 1.0, 4001)
    checked = 0
    for c, v in enumerate(viewpoints):
        for n, p in enumerate(points):
            length = np.linalg.norm(v - p)
            start = p + (v - p) * ignore / length
            samples = start + s[:, None] * (v - start)  # (S, 3)
            ab = solids.capsule_b - solids.capsule_a
            u = np.clip(np.einsum("skd,kd->sk", samples[:, None] - solids.capsule_a, ab)
                        / np.sum(ab * ab, axis=1), 0, 1)
            closest = solids.capsule_a + u[..., None] * ab
            margin = np.linalg.norm(samples[:, None] - closest, axis=-1) - solids.capsule_radius
            margin = np.concatenate([margin, np.linalg.norm(samples[:, None] - solids.sphere_center, axis=-1)
                                     - solids.sphere_radius], axis=1)
            deepest = margin.min()
            if abs(deepest) < 2.0:  # too close to call by sampling
                continue
            checked += 1
            assert got[c, n] == (deepest < 0), (c, n, deepest)
    assert checked > 150
    assert 0.1 < got.mean() < 0.9


def test_occluded_refuses_bad_shapes():
    solid = spheres([0, 0, 500], 50.0)
    with pytest.raises(ValueError, match="points"):
        occluded(solid, np.zeros(3), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="viewpoints"):
        occluded(solid, np.zeros((1, 3)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="ignore_within_mm"):
        occluded(solid, np.zeros((1, 3)), np.zeros((1, 3)), ignore_within_mm=-1.0)


def test_the_torso_hides_a_point_between_it_and_the_wall_from_the_front_only(climber):
    s = climber.solids(0.0)
    j = climber.joints(0.0)
    torso = select(s, ["torso_left", "torso_right"])
    centre = 0.5 * (j["pelvis"] + j["neck"])
    point = centre.copy()
    point[2] = 0.5 * climber.motion.torso_wall_distance_mm  # pushed towards the wall, in front of the chest
    straight_in_front = np.array([centre[0], centre[1], 2500.0])
    grazing_from_the_side = np.array([centre[0] + 3000.0, centre[1], point[2]])  # along the wall plane
    hidden = occluded(torso, point[None], np.array([straight_in_front, grazing_from_the_side]))
    np.testing.assert_array_equal(hidden[:, 0], [True, False])
    # The whole climber too: the head and limbs do not change that at the start pose.
    hidden = occluded(s, point[None], np.array([straight_in_front, grazing_from_the_side]))
    np.testing.assert_array_equal(hidden[:, 0], [True, False])


def test_dead_zone_is_in_front_of_the_torso_and_narrower_than_it(climber):
    # Thesis 6.4.1: a marker in front of the middle of the torso is seen by neither rig,
    # one well to the side is seen by the rig on its side.
    s = climber.solids(0.0)
    j = climber.joints(0.0)
    body = select(s, ["torso_left", "torso_right"])
    chest_y = j["neck"][1] - 150.0
    x = j["pelvis"][0] + np.linspace(-400.0, 400.0, 161)
    points = np.column_stack([x, np.full_like(x, chest_y), np.full_like(x, 140.0)])
    hidden = occluded(body, points, IR_CAMERAS)
    rig_sees = np.stack([~hidden[0] & ~hidden[1], ~hidden[2] & ~hidden[3]])
    dead = ~rig_sees.any(axis=0)
    assert dead[len(x) // 2]
    width = dead.sum() * (x[1] - x[0])
    assert 0.0 < width < climber.dimensions.hip_width_mm
    assert rig_sees[0, 0] and rig_sees[1, -1]
