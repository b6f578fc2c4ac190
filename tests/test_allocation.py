import json

import numpy as np
import pytest

from vreelab.conventions import LIMBS
from vreelab.optical import (
    AllocationParameters,
    LimbAllocator,
    NearestPointAllocator,
    SingleMarkerAllocator,
    labels_of,
)
from vreelab.sim.climber import Climber, occluded
from vreelab.sim.wall import build_cameras

RNG_SEED = 20180601
FRAME_S = 1.0 / 30.0
LEFT_HAND, LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT = range(4)
#: A standing pose: hands up, feet down, left limbs at smaller x (the climber faces the wall), mm.
POSE = np.array([[-250.0, 300.0, 300.0], [-150.0, -800.0, 250.0],
                 [250.0, 350.0, 300.0], [150.0, -750.0, 250.0]])


def frame_accuracy(labels, owners):
    """Fraction of frames in which every point carries its true limb, and fraction of points."""
    frames = np.mean([np.array_equal(lab, own) for lab, own in zip(labels, owners, strict=True)])
    points = np.mean(np.concatenate([lab == own for lab, own in zip(labels, owners, strict=True)]))
    return float(frames), float(points)


def observe(truth, visible, rng, noise_mm=1.0):
    """Per frame: the visible markers' positions plus noise, in shuffled order, and their true limbs."""
    points, owners = [], []
    for positions, seen in zip(truth, visible, strict=True):
        order = rng.permutation(np.flatnonzero(seen))
        points.append(positions[order] + rng.normal(0.0, noise_mm, (len(order), 3)))
        owners.append(order)
    return points, owners


@pytest.fixture(scope="module")
def climbing():
    """40 s of the simulated climber at 30 Hz, each marker seen by at least two of the four IR cameras.

    Both hands cross in front of the torso once and are hidden for 4.6 and 6.5 s.
    """
    climber = Climber(duration_s=40.0, seed=0)
    t = np.arange(0.0, 40.0, FRAME_S)
    truth = climber.marker_positions(t)
    centers = np.array([s.camera.center for s in build_cameras(include_rgb=False)])
    hidden = np.array([occluded(climber.solids(float(tk)), truth[k], centers) for k, tk in enumerate(t)])
    visible = (~hidden).sum(axis=1) >= 2  # (T, 4): triangulable
    return t, truth, visible


def test_parameters_are_validated_by_name():
    with pytest.raises(ValueError, match="tolerance_mm"):
        AllocationParameters(tolerance_mm=-1.0)
    with pytest.raises(ValueError, match="kalman"):
        AllocationParameters(kalman=None)


def test_first_detection_is_the_thesis_rule():
    rng = np.random.default_rng(RNG_SEED)
    order = rng.permutation(4)
    labels = NearestPointAllocator().update(0.0, POSE[order])
    np.testing.assert_array_equal(labels, order)
    allocations = LimbAllocator().update(0.0, POSE[order])
    np.testing.assert_array_equal(labels_of(allocations, 4), order)
    assert [a.limb for a in allocations] == list(LIMBS)
    assert all(a.track_state == "measured" for a in allocations)
    np.testing.assert_allclose([a.position for a in allocations], POSE)


def test_climber_labels_are_right_in_nearly_every_frame(climbing):
    """Shuffled, noisy points of the climbing simulation with the body's occlusions."""
    t, truth, visible = climbing
    assert (~visible).any(axis=0)[[LEFT_HAND, RIGHT_HAND]].all()  # both hands vanish at times
    rng = np.random.default_rng(RNG_SEED)
    points, owners = observe(truth, visible, rng)
    ours = frame_accuracy(LimbAllocator().update_batch(t, points)["labels"], owners)
    thesis = frame_accuracy(NearestPointAllocator().update_batch(t, points)["labels"], owners)
    assert ours[0] > 0.99
    assert ours[0] > thesis[0]  # the point filter loses a hand that reappears away from where it vanished


def test_climber_states_follow_the_occlusions(climbing):
    t, truth, visible = climbing
    points, _ = observe(truth, visible, np.random.default_rng(RNG_SEED))
    result = LimbAllocator().update_batch(t, points)
    state = result["track_state"]
    # Measured where seen, except a limb's first frame back after it was lost: re-identification
    # waits for a second frame (confirm_frames).
    back = visible[1:] & ~visible[:-1] & (state[:-1] == "lost")
    np.testing.assert_array_equal(state[1:] == "measured", visible[1:] & ~back)
    assert back.sum() <= 4
    hidden_age = np.zeros(visible.shape)
    for k in range(1, len(t)):
        hidden_age[k] = np.where(visible[k], 0.0, hidden_age[k - 1] + FRAME_S)
    assert np.all(state[~visible & (hidden_age <= 0.5 - 1e-6)] == "predicted")
    assert np.all(state[hidden_age > 0.5 + 1e-6] == "lost")
    assert np.all(np.isnan(result["position"][state == "lost"]))
    error = np.linalg.norm(result["position"] - truth, axis=2)
    assert np.sqrt(np.mean(error[state == "measured"] ** 2)) < 2.0


@pytest.mark.parametrize("hidden_s", [0.4, 0.5])
def test_a_hand_hidden_while_it_moves_fastest_keeps_its_label(climbing, hidden_s):
    """0.4 s: the filter bridges the gap (predicted); 0.5 s: the hand is unseen for 0.53 s from its
    last frame, so it is lost and re-identified when it reappears."""
    t, truth, visible = climbing
    speed = np.linalg.norm(np.gradient(truth[:, LEFT_HAND], t, axis=0), axis=1)
    fast = int(np.argmax(np.where(visible.all(axis=1), speed, 0.0)))
    assert speed[fast] > 1000.0
    visible = visible.copy()
    n = round(hidden_s / FRAME_S)
    hidden = np.zeros(len(t), bool)
    hidden[fast - n // 2: fast - n // 2 + n] = True
    visible[hidden, LEFT_HAND] = False
    rng = np.random.default_rng(RNG_SEED)
    points, owners = observe(truth, visible, rng)
    result = LimbAllocator().update_batch(t, points)
    after = np.flatnonzero(~hidden & (t > t[fast]))[:30]  # the second after it reappears
    assert visible[after[:2], LEFT_HAND].all()
    if hidden_s >= 0.5:  # lost: re-identified from the second frame on, unlabelled (not mislabelled) before
        assert result["track_state"][after[0], LEFT_HAND] == "lost"
        assert result["labels"][after[0]][owners[after[0]] == LEFT_HAND] == -1
        after = after[1:]
    assert all(np.array_equal(result["labels"][k], owners[k]) for k in after)
    assert result["track_state"][after[0], LEFT_HAND] == "measured"
    states = result["track_state"][hidden, LEFT_HAND]
    assert states[0] == "predicted" and set(states) <= {"predicted", "lost"}
    if hidden_s < 0.5:
        assert np.all(states == "predicted")  # bridged


def crossing(t=None, gap_mm=50.0):
    """Both hands swap sides in front of the climber at speed, passing ``gap_mm`` apart.

    Minimum-jerk moves from x = -400 to +400 mm (left hand) and back (right
    hand) over 0.8 s: 1.9 m/s at the crossing, which falls half-way between two
    30 Hz frames. The right hand passes ``gap_mm`` above the left one; the feet stay.

    Returns times (T,) s (default 40 frames at 30 Hz) and positions (T, 4, 3) mm.
    """
    t = np.arange(40) * FRAME_S if t is None else np.asarray(t, float)
    crossing_s, duration_s = 10.5 * FRAME_S, 0.8
    tau = np.clip((t - crossing_s) / duration_s + 0.5, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    truth = np.repeat(POSE[None], len(t), axis=0)
    height, depth = np.full_like(s, 320.0), np.full_like(s, 300.0)
    truth[:, LEFT_HAND] = np.column_stack([-400.0 + 800.0 * s, height, depth])
    truth[:, RIGHT_HAND] = np.column_stack([400.0 - 800.0 * s, height + gap_mm, depth])
    return t, truth


def test_hands_crossing_at_speed_swap_in_the_point_filter_but_not_in_the_allocator():
    t, truth = crossing()
    fine = crossing(np.arange(0.0, t[-1], 1e-3))[1]
    gap = np.linalg.norm(fine[:, LEFT_HAND] - fine[:, RIGHT_HAND], axis=1)
    speed = np.linalg.norm(np.diff(fine[:, LEFT_HAND], axis=0), axis=1) / 1e-3
    assert gap.min() == pytest.approx(50.0, abs=0.1) and speed.max() > 1800.0
    rng = np.random.default_rng(RNG_SEED)
    points, owners = observe(truth, np.ones((len(t), 4), bool), rng)
    thesis = NearestPointAllocator().update_batch(t, points)["labels"]
    ours = LimbAllocator().update_batch(t, points)["labels"]
    end = len(t) - 1
    # After the crossing the thesis' rule has the hands swapped ...
    assert thesis[end][owners[end] == LEFT_HAND] == RIGHT_HAND
    assert thesis[end][owners[end] == RIGHT_HAND] == LEFT_HAND
    # ... and the allocator labels every frame right.
    assert frame_accuracy(ours, owners) == (1.0, 1.0)
    assert frame_accuracy(thesis, owners)[0] < 0.8


def test_a_ghost_point_far_away_takes_no_label():
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(30) * FRAME_S
    allocator = LimbAllocator()
    ghost = np.array([0.0, 400.0, 3000.0])  # a reflection 3 m out, far from every limb
    for k, tk in enumerate(t):
        points = POSE + rng.normal(0.0, 1.0, (4, 3))
        if k >= 10:
            points = np.vstack([ghost, points])
        labels = labels_of(allocator.update(tk, points), len(points))
        if k >= 10:
            np.testing.assert_array_equal(labels, [-1, 0, 1, 2, 3])
    # Nor while a limb is lost and looking for a point.
    hidden = POSE[[LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT]]
    for tk in t[-1] + FRAME_S * np.arange(1, 25):
        allocations = allocator.update(tk, np.vstack([ghost, hidden]))
    assert allocations[LEFT_HAND].track_state == "lost"
    np.testing.assert_array_equal(labels_of(allocations, 4), [-1, 1, 2, 3])


def test_empty_frames_give_predictions_then_lost():
    allocator = LimbAllocator()
    allocator.update(0.0, POSE)
    allocator.update(FRAME_S, POSE)
    states = []
    for tk in FRAME_S * np.arange(2, 30):
        allocations = allocator.update(tk, np.zeros((0, 3)))
        states.append({a.track_state for a in allocations})
        if tk - FRAME_S <= 0.5:
            assert states[-1] == {"predicted"}
            np.testing.assert_allclose([a.position for a in allocations], POSE, atol=5.0)
        else:
            assert states[-1] == {"lost"}
            assert all(np.all(np.isnan(a.position)) and a.point_index == -1 for a in allocations)
    assert all(a.track_state == "lost" for a in allocator.update(1.0, []))  # an empty list is an empty frame
    # All four come back: re-identified by the body constraints.
    order = np.random.default_rng(RNG_SEED).permutation(4)
    allocations = allocator.update(1.1, POSE[order] + (60.0, 40.0, 0.0))
    np.testing.assert_array_equal(labels_of(allocations, 4), order)


def test_lost_limbs_are_reidentified_by_body_constraints_and_nearest_position():
    allocator = LimbAllocator()
    rng = np.random.default_rng(RNG_SEED)
    for tk in np.arange(10) * FRAME_S:
        allocator.update(tk, POSE + rng.normal(0.0, 1.0, (4, 3)))
    # Both hands hidden for a second while they move to new holds; the feet stay.
    for tk in 9 * FRAME_S + np.arange(1, 31) * FRAME_S:
        allocations = allocator.update(tk, POSE[[LEFT_FOOT, RIGHT_FOOT]])
    assert allocations[LEFT_HAND].track_state == allocations[RIGHT_HAND].track_state == "lost"
    moved = POSE.copy()
    moved[LEFT_HAND] += (-150.0, 250.0, 0.0)
    moved[RIGHT_HAND] += (200.0, 200.0, 0.0)
    frame = moved[[RIGHT_HAND, RIGHT_FOOT, LEFT_HAND, LEFT_FOOT]]
    allocations = allocator.update(1.4, frame)  # the first frame back: the hands wait for confirmation
    np.testing.assert_array_equal(labels_of(allocations, 4), [-1, RIGHT_FOOT, -1, LEFT_FOOT])
    allocations = allocator.update(1.4 + FRAME_S, frame)
    np.testing.assert_array_equal(labels_of(allocations, 4), [RIGHT_HAND, RIGHT_FOOT, LEFT_HAND, LEFT_FOOT])
    # A hand that reappears crossed over (left hand right of the right one) is still the one that was lost.
    for tk in 1.4 + np.arange(2, 20) * FRAME_S:
        allocations = allocator.update(tk, moved[[LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT]])
    assert allocations[LEFT_HAND].track_state == "lost"
    crossed = np.vstack([moved[[LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT]], moved[RIGHT_HAND] + (150.0, 50.0, 0.0)])
    for tk in (2.2, 2.2 + FRAME_S):
        allocations = allocator.update(tk, crossed)
    np.testing.assert_array_equal(labels_of(allocations, 4), [LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT, LEFT_HAND])


def test_a_ghost_of_one_frame_cannot_take_the_label_of_a_lost_limb():
    allocator = LimbAllocator()
    for tk in np.arange(5) * FRAME_S:
        allocator.update(tk, POSE)
    others = POSE[[LEFT_FOOT, RIGHT_HAND, RIGHT_FOOT]]
    for tk in 4 * FRAME_S + np.arange(1, 20) * FRAME_S:  # the left hand is lost
        allocations = allocator.update(tk, others)
    assert allocations[LEFT_HAND].track_state == "lost"
    ghost = POSE[LEFT_HAND] + (100.0, -50.0, 80.0)  # a plausible place for the hand, for one frame
    allocations = allocator.update(1.0, np.vstack([others, ghost]))
    assert labels_of(allocations, 4)[3] == -1
    allocations = allocator.update(1.0 + FRAME_S, others)
    assert allocations[LEFT_HAND].track_state == "lost"
    # Without the confirmation it would have been taken.
    eager = LimbAllocator(AllocationParameters(confirm_frames=1))
    for tk in np.arange(5) * FRAME_S:
        eager.update(tk, POSE)
    for tk in 4 * FRAME_S + np.arange(1, 20) * FRAME_S:
        eager.update(tk, others)
    assert labels_of(eager.update(1.0, np.vstack([others, ghost])), 4)[3] == LEFT_HAND


def test_a_cold_start_with_too_few_markers_waits_for_all_four():
    allocator = LimbAllocator()
    for k, seen in enumerate(([LEFT_HAND, RIGHT_HAND], [RIGHT_FOOT, LEFT_HAND, RIGHT_HAND])):
        allocations = allocator.update(k * FRAME_S, POSE[seen])  # two hands, or a hand and a foot?
        assert all(a.track_state == "lost" for a in allocations)
        assert np.all(labels_of(allocations, len(seen)) == -1)
    allocations = allocator.update(2 * FRAME_S, POSE)
    np.testing.assert_array_equal(labels_of(allocations, 4), [0, 1, 2, 3])


def test_peek_predicts_the_midframe_without_changing_the_allocator():
    t, truth = crossing()
    allocator = LimbAllocator()
    for k in range(12):
        allocator.update(t[k], truth[k])
    before = [f.x for f in allocator.filters]
    peeked = allocator.peek(t[11] + FRAME_S / 2)
    assert all(a.track_state == "predicted" and a.point_index == -1 for a in peeked)
    for f, x in zip(allocator.filters, before, strict=True):
        np.testing.assert_array_equal(f.x, x)
    mid_truth = crossing([t[11] + FRAME_S / 2])[1][0]
    np.testing.assert_allclose(peeked[LEFT_HAND].position, mid_truth[LEFT_HAND], atol=10.0)


def test_bad_input_raises_value_errors_naming_the_argument():
    for filt in (NearestPointAllocator(), LimbAllocator()):
        with pytest.raises(ValueError, match="points"):
            filt.update(0.0, [[0.0, np.nan, 1.0]])
        with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
            filt.update(0.0, np.zeros((4, 2)))
        filt.update(1.0, POSE)
        with pytest.raises(ValueError, match=r"t = 0\.5 s is earlier"):
            filt.update(0.5, POSE)
        with pytest.raises(ValueError, match="t must be a finite"):
            filt.update(np.inf, POSE)
        with pytest.raises(ValueError, match="points_per_frame"):
            filt.update_batch([2.0, 2.1], [POSE])
        with pytest.raises(ValueError, match=r"points_per_frame\[1\]"):
            filt.update_batch([2.0, 2.1], [POSE, POSE[:, :2]])
    with pytest.raises(ValueError, match="params"):
        LimbAllocator(params=3)


def test_a_saved_state_continues_exactly(climbing):
    """Saved on the frame a lost hand reappears (its re-identification pending), restored through
    JSON into fresh allocators: the rest of the run is the uninterrupted run's."""
    t, truth, visible = climbing
    points, _ = observe(truth, visible, np.random.default_rng(RNG_SEED))
    hidden_age = np.zeros(visible.shape)
    for k in range(1, len(t)):
        hidden_age[k] = np.where(visible[k], 0.0, hidden_age[k - 1] + FRAME_S)
    back = np.flatnonzero((visible[1:] & (hidden_age[:-1] > 0.6)).any(axis=1)) + 1
    cut = int(back[0]) + 1  # the reappearing frame is the last one before the cut
    end = cut + 90
    for make in (LimbAllocator, NearestPointAllocator):
        whole = make().update_batch(t[:end], points[:end])
        first = make()
        first.update_batch(t[:cut], points[:cut])
        saved = json.loads(json.dumps(first.state()))
        if make is LimbAllocator:
            assert saved["pending"]  # the state holds a re-identification waiting for its second frame
        rest = make().from_state(saved).update_batch(t[cut:end], points[cut:end])
        np.testing.assert_array_equal(rest["position"], whole["position"][cut:])
        for k in range(end - cut):
            np.testing.assert_array_equal(rest["labels"][k], whole["labels"][cut + k])
        if make is LimbAllocator:
            np.testing.assert_array_equal(rest["track_state"], whole["track_state"][cut:])


def test_a_single_marker_state_continues_exactly():
    t, truth = crossing()
    single = [p[:1] for p in truth]
    whole = SingleMarkerAllocator()
    expected = [whole.update(tk, p)[0].position for tk, p in zip(t, single, strict=True)]
    first = SingleMarkerAllocator()
    for k in range(10):
        first.update(t[k], single[k])
    second = SingleMarkerAllocator().from_state(json.loads(json.dumps(first.state())))
    got = [second.update(t[k], single[k])[0].position for k in range(10, len(t))]
    np.testing.assert_array_equal(got, expected[10:])
    with pytest.raises(ValueError, match="filters"):
        LimbAllocator().from_state({"t": None, "pending": {}})
