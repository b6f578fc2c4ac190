import csv
import json
import threading
import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from vreelab import datasets
from vreelab.cli import main
from vreelab.datasets import data_path
from vreelab.experiments import calibration_window, hand_session
from vreelab.hand import (
    HandPoseEstimator,
    HandPoseParameters,
    SkinModel,
    SkinThresholds,
    calibration_disc,
    cut_window,
    estimate_hand_pose,
    hand_window,
    seed_skin_model,
    to_ycrcb,
)
from vreelab.live import HandPoseWorker, LatestValue, hand_pose_stage
from vreelab.sim.hand import HandMotion, HandRenderer
from vreelab.sim.params import MONK_SKIN_TONES_SRGB, SimParameters
from vreelab.sim.scenes import SCENES, build_scene
from vreelab.sim.wall import build_cameras
from vreelab.sources import Frame

SKIN_BGR = (120, 150, 205)  # Cr about 150, Cb about 110: inside the fixed thresholds
WALL_BGR = (160, 172, 176)


def synthetic_hand(size=241, center=(120.0, 130.0), radius=30.0, finger_angles_deg=(-60, -30, 0, 30, 60),
                   finger_length=75.0, finger_width=14, rotation_deg=0.0, arm=True):
    """A disc (the palm) with capsules (fingers) at known angles from "up", all rotated by
    ``rotation_deg``; the arm (and the marker) points the opposite way. Returns the image, the
    marker and the fingers' end points (window px)."""
    image = np.full((size, size, 3), WALL_BGR, np.uint8)
    c = np.asarray(center, float)
    rot = np.radians(rotation_deg)

    def direction(angle_deg):
        a = np.radians(angle_deg) + rot
        return np.array([np.sin(a), -np.cos(a)])

    cv2.circle(image, tuple(np.round(c).astype(int)), int(radius), SKIN_BGR, -1)
    ends = []
    for angle in finger_angles_deg:
        end = c + finger_length * direction(angle)
        cv2.line(image, tuple(np.round(c).astype(int)), tuple(np.round(end).astype(int)), SKIN_BGR,
                 finger_width)
        ends.append(end)
    if arm:
        elbow = c + 200 * direction(180)
        cv2.line(image, tuple(np.round(c).astype(int)), tuple(np.round(elbow).astype(int)), SKIN_BGR,
                 int(1.4 * radius))
    marker = c + 1.6 * radius * direction(180)
    return image, marker, np.array(ends).reshape(-1, 2)


@pytest.mark.parametrize("rotation_deg", [0.0, 90.0, 205.0])
def test_disc_with_five_capsules_gives_five_fingertips_and_its_radius(rotation_deg):
    image, marker, ends = synthetic_hand(rotation_deg=rotation_deg)
    pose = estimate_hand_pose(image, SkinThresholds(), marker_px=marker)
    assert pose.found
    # The arm (1.4 radii wide) is narrower than the palm: the palm's centre and radius stay.
    np.testing.assert_allclose(pose.palm_center, [120, 130], atol=1.5)
    np.testing.assert_allclose(pose.palm_radius_px, 30.0, atol=1.5)
    assert len(pose.fingertips) == 5
    # Each fingertip near the end of its capsule (the skeleton stops about half a width short).
    for end in ends:
        assert np.min(np.hypot(*(pose.fingertips - end).T)) < 10
    expected_width = 75.0 - 30.0
    np.testing.assert_allclose(pose.opening_width_px, expected_width, atol=8)
    # The arm's end is below the palm centre: never a fingertip.
    np.testing.assert_allclose(pose.arm_direction, (marker - [120, 130]) / np.hypot(*(marker - [120, 130])),
                               atol=1e-6)


def test_openness_does_not_depend_on_the_hand_distance():
    near, marker_near, _ = synthetic_hand(size=241, radius=30, finger_length=75, finger_width=14)
    # The same hand 1 / 0.6 times as far away (palm radius 18 px instead of 30).
    far, marker_far, _ = synthetic_hand(size=145, center=(72, 78), radius=18, finger_length=45,
                                        finger_width=8)
    a = estimate_hand_pose(near, marker_px=marker_near)
    b = estimate_hand_pose(far, marker_px=marker_far)
    assert b.opening_width_px == pytest.approx(0.6 * a.opening_width_px, rel=0.1)
    assert a.openness == pytest.approx(b.openness, abs=0.1)
    assert a.openness > 0.6


def test_fewer_straight_fingers_give_a_lower_openness():
    five = estimate_hand_pose(synthetic_hand()[0], marker_px=synthetic_hand()[1])
    two_image, marker, _ = synthetic_hand(finger_angles_deg=(-10, 10))
    two = estimate_hand_pose(two_image, marker_px=marker)
    fist_image, marker, _ = synthetic_hand(finger_angles_deg=())
    fist = estimate_hand_pose(fist_image, marker_px=marker)
    assert len(two.fingertips) == 2
    assert fist.found and len(fist.fingertips) == 0
    assert fist.opening_width_px == 0.0 and fist.openness == 0.0
    assert fist.openness < two.openness < five.openness


def test_empty_window_is_no_hand():
    image = np.full((200, 200, 3), WALL_BGR, np.uint8)
    pose = estimate_hand_pose(image, SkinThresholds(), marker_px=(100, 100))
    assert not pose.found
    assert np.isnan(pose.openness) and np.isnan(pose.opening_width_px)
    assert pose.confidence == 0.0
    assert pose.to_dict()["openness"] is None and pose.to_dict()["opening_width_px"] is None


def test_window_with_only_sleeve_and_holds_is_no_hand():
    image = np.full((240, 240, 3), WALL_BGR, np.uint8)
    hp = SimParameters().hand
    rng = np.random.default_rng(3)
    for k, rgb in enumerate(hp.hold_colors_srgb):
        center = tuple(int(v) for v in rng.uniform(20, 220, 2))
        cv2.ellipse(image, center, (22, 16), 30.0 * k, 0, 360, rgb[::-1], -1)
    sleeve = hp.sleeve_colors_srgb[1][::-1]  # red: the Cb channel lights it up (thesis Fig. 5.23)
    cv2.line(image, (120, 240), (120, 130), sleeve, 50)
    cv2.line(image, (120, 140), (120, 120), hp.band_srgb[::-1], 60)
    # A skin model learned from a real skin tone (MST-5) beside the fixed thresholds.
    patch = np.full((20, 20, 3), MONK_SKIN_TONES_SRGB[4][::-1], np.uint8)
    patch = np.clip(patch + rng.normal(0, 2, patch.shape), 0, 255).astype(np.uint8)
    model = seed_skin_model(patch)
    for skin in (SkinThresholds(), model):
        pose = estimate_hand_pose(image, skin, marker_px=(120, 125), expected_palm_radius_px=20.0)
        assert not pose.found, type(skin).__name__


def _hand_on_a_near_skin_wall(rng, shift_cr=6):
    """The synthetic hand on a wall a few DN from the skin's chroma, with sensor noise."""
    image, marker, ends = synthetic_hand(size=241)
    skin = cv2.cvtColor(np.uint8([[SKIN_BGR]]), cv2.COLOR_BGR2YCrCb)[0, 0].astype(int)
    wall_ycrcb = skin + np.array([0, -shift_cr, shift_cr // 2])
    wall = cv2.cvtColor(np.uint8([[wall_ycrcb]]), cv2.COLOR_YCrCb2BGR)[0, 0]
    image[(image == WALL_BGR).all(axis=-1)] = wall
    return np.clip(image + rng.normal(0, 1.5, image.shape), 0, 255).astype(np.uint8), marker, ends


def test_segment_over_the_whole_circle_learns_the_rim_as_background():
    # The palm's model also accepts the wall (Mahalanobis about 2.5): the segment covers the
    # circle's edge, so the rim's colours become confusers and the hand is found again.
    image, _, ends = _hand_on_a_near_skin_wall(np.random.default_rng(0))
    model = seed_skin_model(image, (120, 130), 20)
    without = estimate_hand_pose(image, model, params=HandPoseParameters(max_edge_fraction=1.0))
    assert not without.found and without.mask.mean() > 0.7
    pose = estimate_hand_pose(image, model)
    assert pose.found and len(pose.fingertips) == 5
    np.testing.assert_allclose(pose.palm_center, (120, 130), atol=2)
    np.testing.assert_allclose(pose.palm_radius_px, 30, atol=2)
    error = np.linalg.norm(pose.fingertips[:, None] - ends[None], axis=-1).min(axis=0)
    assert np.all(error < 8), error


def test_segment_that_stays_over_the_circle_is_no_hand():
    # Skin colour all around the circle's rim (nothing to learn there as background): the
    # segment runs round the window, no hand; without the rule its endpoints become fingertips.
    # With the marker (the live loop's window) the rule judges the whole segment.
    image, marker, ends = synthetic_hand(size=241)
    cv2.circle(image, (120, 120), 116, SKIN_BGR, 12)
    image = np.clip(image + np.random.default_rng(1).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    model = seed_skin_model(image, (120, 130), 20)
    assert estimate_hand_pose(image, model, marker, params=HandPoseParameters(max_edge_fraction=1.0)).found
    pose = estimate_hand_pose(image, model, marker)
    assert not pose.found and np.isnan(pose.openness)
    # The fixed thresholds keep the thesis' rule set.
    assert estimate_hand_pose(image, SkinThresholds(), marker).found
    # A window centred on the hand (a photo's): the ring lies beyond the hand's reach of its palm
    # and is cut off before the rule judges what is left, the hand itself.
    centred = estimate_hand_pose(image, model)
    assert centred.found and len(centred.fingertips) == 5
    error = np.linalg.norm(centred.fingertips[:, None] - ends[None], axis=-1).min(axis=0)
    assert np.all(error < 8), error


def test_window_at_the_image_border():
    image, marker, _ = synthetic_hand(size=241)
    frame = np.full((400, 500, 3), WALL_BGR, np.uint8)
    frame[:241, :241] = image  # the hand near the top-left corner of the frame
    box = (-60, -40, 181, 201)  # the window reaches 60 px left and 40 px above the frame
    window, valid = cut_window(frame, box)
    assert window.shape == (241, 241, 3)
    assert valid[:40].sum() == 0 and valid[:, :60].sum() == 0 and valid[40:, 60:].all()
    pose = estimate_hand_pose(window, marker_px=marker - [box[0], box[1]], valid=valid)
    assert pose.found
    np.testing.assert_allclose(pose.palm_center + np.array(box[:2]), [120, 130], atol=1.5)
    assert pose.mask[valid == 0].sum() == 0
    with pytest.raises(ValueError, match="box"):
        cut_window(frame, (600, 0, 700, 100))
    with pytest.raises(ValueError, match="box"):
        cut_window(frame, (10, 10, 5, 20))


def test_skin_model_fit_recovers_the_colour_despite_outliers():
    rng = np.random.default_rng(0)
    mean = np.array([90.0, 150.0, 110.0])
    cov = np.array([[150.0, 5.0, -4.0], [5.0, 16.0, -6.0], [-4.0, -6.0, 12.0]])
    skin = rng.multivariate_normal(mean, cov, 800)
    wall = rng.multivariate_normal([170.0, 128.0, 126.0], np.eye(3) * 4, 200)
    model = SkinModel.fit(np.vstack([skin, wall]))
    np.testing.assert_allclose(model.mean, mean, atol=1.5)
    floor = np.diag(np.square(model.params.min_std))
    np.testing.assert_allclose(model.cov - floor, cov, atol=0.25 * np.abs(cov).max())
    values = np.vstack([skin, wall]).clip(0, 255).astype(np.uint8)[None]
    labelled = model.classify(values)[0].astype(bool)
    assert labelled[:800].mean() > 0.95 and labelled[800:].mean() < 0.01


def test_window_follows_the_hand_distance_and_centres_the_marker():
    camera = next(c.camera for c in build_cameras(seed=0) if c.name == "left-rgb")
    center = camera.center
    near = center + 0.5 * (np.array([0.0, 0.0, 300.0]) - center)
    far = np.array([0.0, 0.0, 300.0])
    box_near, marker_near, palm_near = hand_window(camera, near)
    box_far, _, palm_far = hand_window(camera, far)
    side_near, side_far = box_near[2] - box_near[0], box_far[2] - box_far[0]
    assert side_near == pytest.approx(2 * side_far, abs=2)
    assert palm_near == pytest.approx(2 * palm_far, rel=1e-6)
    np.testing.assert_allclose(marker_near, [side_near / 2, side_near / 2], atol=0.51)
    with pytest.raises(ValueError, match="marker_mm"):
        hand_window(camera, center + 100 * camera.R[2] * -1)


# ---------------------------------------------------------------- the simulated hand


@pytest.fixture(scope="module")
def rgb_camera():
    return next(c.camera for c in build_cameras(seed=0) if c.name == "left-rgb")


def test_renderer_is_seeded_and_the_truth_follows_the_openness(rgb_camera):
    motion = HandMotion(tone=5)
    state = motion.at(1.0)
    box, _, _ = hand_window(rgb_camera, state.marker_mm)
    a, (truth_a,) = HandRenderer(rgb_camera, seed=4).render([state], box)
    b, (truth_b,) = HandRenderer(rgb_camera, seed=4).render([state], box)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(truth_a.mask, truth_b.mask)
    renderer = HandRenderer(rgb_camera, seed=4)
    widths = [renderer.render([replace(state, openness=o)], box)[1][0].opening_width_px
              for o in (0.0, 0.5, 1.0)]
    assert widths[0] < 5 < widths[1] < widths[2]
    # The palm of the truth mask is about the projected palm: 84 mm wide at this distance.
    depth = (rgb_camera.R @ state.wrist_mm + rgb_camera.t)[2]
    assert truth_a.palm_radius_px == pytest.approx(rgb_camera.K[0, 0] * 42 / depth, rel=0.25)
    # Empty of hands: only wall and holds.
    empty, truths = HandRenderer(rgb_camera, seed=4).render([], box)
    assert truths == [] and empty.shape == a.shape


def test_self_calibrating_model_segments_light_and_dark_skin(rgb_camera):
    # The fixed thresholds lose the darkest tone; the learned model keeps it (against the truth mask).
    for tone in (5, 10):
        estimators = {"fixed": HandPoseEstimator(adaptive=False), "learned": HandPoseEstimator()}
        run = hand_session(estimators, seconds=4.0, fps=2.0, tone=tone, seed=0)
        assert np.all(run["learned"]["found"])
        assert np.median(run["learned"]["iou"]) > 0.75
        error = np.abs(run["learned"]["opening_width_px"] - run["truth"]["opening_width_px"])
        assert np.median(error) < 0.25 * np.nanmax(run["truth"]["opening_width_px"])
        if tone == 10:
            assert np.median(run["fixed"]["iou"]) < 0.3
    # Openness follows the truth: more open frames get a higher estimate.
    truth, estimate = run["truth"]["openness"], run["learned"]["openness"]
    assert np.corrcoef(truth, estimate)[0, 1] > 0.7


def test_hand_scene_and_climber_hands():
    assert "hand" in SCENES
    scene = build_scene("hand")
    state = scene.hands(1.5)["left"]
    np.testing.assert_allclose(scene.positions([1.5])[0, 0], state.marker_mm)
    climber = build_scene("climber", seconds=3.0, seed=2)
    hands = climber.hands(1.0)
    markers = climber.positions(1.0)
    assert set(hands) == {"left", "right"}
    np.testing.assert_allclose(hands["left"].marker_mm, markers[0])
    np.testing.assert_allclose(hands["right"].marker_mm, markers[2])
    assert all(0.0 <= h.openness <= 1.0 for h in hands.values())


def test_calibration_disc_lies_on_the_open_palm(rgb_camera):
    window = calibration_window(rgb_camera, HandRenderer(rgb_camera, seed=1), HandMotion(tone=8))
    truth, (center, radius) = window["truth"], (window["center"], window["radius"])
    assert window["state"].openness == 1.0 and truth.openness == 1.0
    disc = np.zeros(truth.mask.shape, np.uint8)
    cv2.circle(disc, (round(center[0]), round(center[1])), round(radius), 1, -1)
    assert truth.mask[disc > 0].mean() > 0.9


# ---------------------------------------------------------------- real photos and the command line

PHOTOS = data_path("hands")
WINDOW_PX = 480  # the fixed-size window of the photos (the labelled box's size says nothing)


def photo_windows():
    rows = list(csv.DictReader((PHOTOS / "labels.csv").open()))
    for row in rows:
        x0, y0, x1, y1 = (int(row[k]) for k in ("xmin", "ymin", "xmax", "ymax"))
        cx, cy, h = (x0 + x1) // 2, (y0 + y1) // 2, WINDOW_PX // 2
        yield row, (cx - h, cy - h, cx + h, cy + h)


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_photos_open_hands_are_more_open_than_fists(capsys):
    openness = {"open": [], "closed": [], "partial": []}
    for row, box in photo_windows():
        code, out, _ = run_cli(capsys, "handpose", PHOTOS / row["path"], f"--box={','.join(map(str, box))}",
                               "--json")
        assert code == 0
        result = json.loads(out)
        assert set(result) >= {"opening_width_px", "palm_center", "palm_radius_px", "fingertips",
                               "openness", "confidence"}
        # Every window holds a hand (the backlit partial hand against a grey ceiling included).
        assert result["openness"] is not None, row["path"]
        openness[row["label"]].append(result["openness"])
    # Every open hand is more open than every fist, and the classes' medians part.
    assert min(openness["open"]) > max(openness["closed"])
    assert np.median(openness["open"]) > np.median(openness["closed"]) + 0.3
    # Partly open hands lie between: their median above the fists'.
    assert np.median(openness["partial"]) > np.median(openness["closed"]) + 0.3


def test_handpose_command_bad_input(capsys, tmp_path):
    code, _, err = run_cli(capsys, "handpose", tmp_path / "missing.jpg", "--json")
    assert code == 2 and "missing.jpg" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "text.jpg").write_text("not an image")
    code, _, err = run_cli(capsys, "handpose", tmp_path / "text.jpg")
    assert code == 2 and "not a readable image" in err
    photo = PHOTOS / "open" / "pic00042.jpg"
    code, _, err = run_cli(capsys, "handpose", photo, "--box", "900,700,1000,800")
    assert code == 2 and "--box" in err and len(err.strip().splitlines()) == 1


def test_handpose_command_on_an_empty_window(capsys, tmp_path):
    path = tmp_path / "wall.png"
    cv2.imwrite(str(path), np.full((120, 160, 3), WALL_BGR, np.uint8))
    code, out, _ = run_cli(capsys, "handpose", path, "--json")
    result = json.loads(out)
    assert code == 0 and result["openness"] is None and result["confidence"] == 0.0


# ---------------------------------------------------------------- live component


def test_latest_value_drops_what_was_not_taken():
    slot = LatestValue()
    for k in range(5):
        slot.put(k)
    assert slot.take(timeout=0.1) == 4 and slot.dropped == 4
    assert slot.take(timeout=0.01) is None


def test_worker_processes_the_newest_frame_and_drops_stale_ones():
    seen = []
    release = threading.Event()

    def slow(frame, marker):
        release.wait(1.0)
        seen.append((frame.timestamp_s, marker))
        return frame.timestamp_s

    worker = HandPoseWorker(slow).start()
    try:
        worker.submit_marker("m0")
        for k in range(10):
            worker.submit_frame(Frame("rgb", k, float(k), np.zeros((2, 2, 3), np.uint8)))
            worker.submit_marker(f"m{k}")
        release.set()
        deadline = time.monotonic() + 5.0
        while (worker.latest is None or worker.latest.timestamp_s != 9.0) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        worker.stop()
    # The worker took at most one early frame, then the newest one with the newest marker.
    assert seen[-1] == (9.0, "m9")
    assert len(seen) <= 2 and worker.dropped_frames >= 8
    assert worker.processed == len(seen)


def test_live_stage_cuts_the_window_from_a_frame_region(rgb_camera):
    state = HandMotion(tone=4).at(2.0)
    box, _, _ = hand_window(rgb_camera, state.marker_mm)
    region = (box[0] - 30, box[1] - 20, box[2] + 30, box[3] + 20)
    image, _ = HandRenderer(rgb_camera, seed=0).render([state], region)
    _window, (truth,) = HandRenderer(rgb_camera, seed=0).render([state], box)
    process = hand_pose_stage(rgb_camera)
    pose = process(Frame(rgb_camera.name, 0, 0.0, image, region[:2]), state.marker_mm)
    assert pose.found
    assert np.hypot(*(pose.palm_center - truth.palm_center)) < 0.5 * truth.palm_radius_px
    assert process(Frame(rgb_camera.name, 0, 0.0, image, region[:2]), None).found is False


def test_self_calibrating_model_keeps_the_lightest_and_darkest_tones(rgb_camera):
    # White holds touching the lightest hands and the black sweatband of the darkest joined the
    # segment (median IoU 0.62, 0.64, 0.77 on tones 1, 2, 10); the confuser colours learned from
    # the background and the cut at the wrist keep them out (0.92 on 60 frames; on these 12
    # frames, which learn the background from fewer views, 0.91, 0.93, 0.88).
    for tone in (1, 2, 10):
        run = hand_session({"learned": HandPoseEstimator()}, seconds=4.0, fps=3.0, tone=tone, seed=0)
        assert np.all(run["learned"]["found"]), tone
        assert np.median(run["learned"]["iou"]) > 0.83, tone


def hand_windows(camera, tone, frames, fps=2.5, seed=0):
    """The calibration pose and ``frames`` windows of the simulated hand opening and closing:
    (calibration window, palm disc centre px, radius px) and a list of (window, marker px, palm px)."""
    motion = HandMotion(tone=tone)
    renderer = HandRenderer(camera, seed=seed)
    start = replace(motion.at(0.0), openness=1.0)
    box, _, _ = hand_window(camera, start.marker_mm)
    calibration = (renderer.render([start], box)[0], *calibration_disc(camera, start.marker_mm, box))
    windows = []
    for t in np.arange(frames) / fps:
        state = motion.at(float(t))
        box, marker_px, palm_px = hand_window(camera, state.marker_mm)
        windows.append((renderer.render([state], box)[0], marker_px, palm_px))
    return calibration, windows


def test_estimator_restored_from_its_state_continues_like_an_uninterrupted_run(rgb_camera):
    calibration, windows = hand_windows(rgb_camera, tone=2, frames=10)

    def run(estimator, part):
        return [estimator.update(w, m, expected_palm_radius_px=p) for w, m, p in part]

    def assert_same(a, b):
        for x, y in zip(a, b, strict=True):
            assert x.found == y.found and x.openness == y.openness
            assert x.opening_width_px == y.opening_width_px and x.palm_radius_px == y.palm_radius_px
            np.testing.assert_array_equal(x.fingertips, y.fingertips)
            np.testing.assert_array_equal(x.mask, y.mask)

    whole = HandPoseEstimator()
    whole.calibrate(*calibration)
    truth = run(whole, windows)
    assert all(p.found for p in truth)

    first = HandPoseEstimator()
    first.calibrate(*calibration)
    assert_same(run(first, windows[:5]), truth[:5])
    saved = json.loads(json.dumps(first.state()))
    assert saved["model"]["confusers"] is not None  # the background colours are part of it
    restored = HandPoseEstimator().from_state(saved)
    assert_same(run(restored, windows[5:]), truth[5:])
    assert restored.state() == whole.state()

    # The comparison can fail: without the skin model, or without its confusers, the run differs.
    for state in ({"model": None}, {"model": {**saved["model"], "confusers": None}}):
        other = run(HandPoseEstimator().from_state(state), windows[5:])
        with pytest.raises(AssertionError):
            assert_same(other, truth[5:])
    restored.reset()
    assert restored.model is None and restored.state() == {"model": None}


def test_bad_estimator_state_is_a_value_error_naming_the_key():
    image, _, _ = synthetic_hand()
    saved = HandPoseEstimator().from_state({"model": seed_skin_model(image, (120, 130), 20).state()}).state()
    with pytest.raises(ValueError, match="model: missing"):
        HandPoseEstimator().from_state({})
    with pytest.raises(ValueError, match=r"HandPoseEstimator\.state"):
        HandPoseEstimator().from_state([saved])
    for key in ("mean", "cov", "confusers"):
        broken = {k: v for k, v in saved["model"].items() if k != key}
        with pytest.raises(ValueError, match=f"{key}: missing"):
            HandPoseEstimator().from_state({"model": broken})
    with pytest.raises(ValueError, match="cov: expected shape"):
        HandPoseEstimator().from_state({"model": {**saved["model"], "cov": [1.0, 2.0, 3.0]}})
    with pytest.raises(ValueError, match="confusers"):
        HandPoseEstimator().from_state({"model": {**saved["model"], "confusers": [[0.0]]}})


def test_skin_model_from_its_state_equals_it():
    image, _, _ = synthetic_hand()
    model = seed_skin_model(image, (120, 130), 20)
    ycrcb = to_ycrcb(image)
    # A background colour 3 standard deviations from the skin's Cr: inside the Gaussian, a confuser.
    near = np.round(model.mean + np.array([0.0, 3 * np.sqrt(model.cov[1, 1]), 0.0])).astype(np.uint8)
    confused = model.with_confusers(np.tile(near, (50, 1)), rate=1.0)
    assert confused.confusers is not None
    for m in (model, confused):
        back = SkinModel.from_state(json.loads(json.dumps(m.state())))
        np.testing.assert_array_equal(back.mean, m.mean)
        np.testing.assert_array_equal(back.cov, m.cov)  # the floor is not added twice
        np.testing.assert_array_equal(back.classify(ycrcb), m.classify(ycrcb))
        assert (back.confusers is None) == (m.confusers is None)
        if m.confusers is not None:
            np.testing.assert_array_equal(back.confusers, m.confusers)


# ---------------------------------------------------------------- robustness of the live component


def test_live_stage_gives_no_hand_for_bad_markers(rgb_camera):
    state = HandMotion(tone=4).at(2.0)
    box, _, _ = hand_window(rgb_camera, state.marker_mm)
    image, _ = HandRenderer(rgb_camera, seed=0).render([state], box)
    process = hand_pose_stage(rgb_camera)
    frame = Frame(rgb_camera.name, 0, 0.0, image, box[:2])
    behind = rgb_camera.center - 500 * rgb_camera.R[2]
    far_away = rgb_camera.center + 1e7 * rgb_camera.R[2]  # a tiny window
    for marker in ([np.nan, 0.0, 0.0], behind, far_away):
        pose = process(frame, marker)
        assert pose.found is False


def test_hand_window_is_never_smaller_than_the_estimators_minimum(rgb_camera):
    box, _, _ = hand_window(rgb_camera, rgb_camera.center + 1e7 * rgb_camera.R[2])
    assert box[2] - box[0] >= 16 and box[3] - box[1] >= 16
    with pytest.raises(ValueError, match="marker_mm"):
        hand_window(rgb_camera, [np.nan, 0.0, 0.0])


def test_worker_survives_failing_process_and_callback():
    calls = []
    done = threading.Semaphore(0)

    def process(frame, marker):
        if frame.timestamp_s == 0.0:
            done.release()
            raise RuntimeError("bad frame")
        return frame.timestamp_s

    def on_result(result):
        calls.append(result.value)
        done.release()
        if result.value == 1.0:
            raise RuntimeError("bad callback")

    worker = HandPoseWorker(process, on_result).start()
    try:
        for k in range(3):  # one frame at a time: none is dropped
            worker.submit_frame(Frame("rgb", k, float(k), np.zeros((2, 2, 3), np.uint8)))
            assert done.acquire(timeout=5.0)
        assert worker.alive
    finally:
        assert worker.stop() is True
    assert not worker.alive
    assert calls == [1.0, 2.0] and worker.latest.value == 2.0 and worker.processed == 2
    assert worker.errors == 2 and str(worker.last_error) == "bad callback"


def test_worker_restarts_after_stop():
    worker = HandPoseWorker(lambda frame, marker: frame.timestamp_s)
    assert worker.stop() is True  # never started
    worker.start()
    assert worker.stop() is True
    worker.start()
    try:
        assert worker.alive
        worker.submit_frame(Frame("rgb", 0, 7.0, np.zeros((2, 2, 3), np.uint8)))
        deadline = time.monotonic() + 5.0
        while worker.latest is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert worker.latest.value == 7.0
        with pytest.raises(ValueError, match="already running"):
            worker.start()
    finally:
        worker.stop()


def test_peeked_markers_are_not_dropped():
    slot = LatestValue()
    for k in range(5):
        slot.put(k)
        assert slot.peek() == k
    assert slot.dropped == 0


@pytest.mark.parametrize("box", ["0,0,100000,100000", "-5000,-5000,5000,5000", "0,0,5000,100"])
def test_handpose_command_rejects_a_huge_box(capsys, tmp_path, box):
    path = tmp_path / "wall.png"
    cv2.imwrite(str(path), np.full((120, 160, 3), WALL_BGR, np.uint8))
    code, out, err = run_cli(capsys, "handpose", path, f"--box={box}", "--json")
    assert code == 2 and out == "" and err.strip().count("\n") == 0
    assert "--box" in err and "exceeds" in err and "Traceback" not in err


# ---------------------------------------------------------------- bad input to the estimator


@pytest.mark.parametrize("window", [np.zeros((0, 0, 3), np.uint8), [[1, 2, 3]], None,
                                    np.zeros((20, 20), np.uint8), np.zeros((20, 20, 3), np.float32)])
def test_bad_window_is_a_value_error_naming_it(window):
    with pytest.raises(ValueError, match="window"):
        estimate_hand_pose(window)
    with pytest.raises(ValueError, match="window"):
        to_ycrcb(window)


def test_bad_marker_and_palm_radius_are_value_errors():
    image, marker, _ = synthetic_hand()
    for radius in (0.0, -3.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="expected_palm_radius_px"):
            estimate_hand_pose(image, marker_px=marker, expected_palm_radius_px=radius)
    with pytest.raises(ValueError, match="marker_px"):
        estimate_hand_pose(image, marker_px=(np.nan, 3.0))


def test_any_nonzero_valid_value_is_inside():
    image, marker, _ = synthetic_hand()
    ones = estimate_hand_pose(image, marker_px=marker, valid=np.ones(image.shape[:2], np.uint8))
    for valid in (np.full(image.shape[:2], 255, np.uint8), np.full(image.shape[:2], 2.0),
                  np.ones(image.shape[:2], bool)):
        pose = estimate_hand_pose(image, marker_px=marker, valid=valid)
        assert pose.found and pose.openness == ones.openness
    with pytest.raises(ValueError, match="valid"):
        estimate_hand_pose(image, marker_px=marker, valid=np.ones((3, 3)))


def test_skin_model_classifies_a_non_contiguous_view_like_its_copy():
    image, _, _ = synthetic_hand()
    model = seed_skin_model(image, (120, 130), 20)
    ycrcb = to_ycrcb(image)
    for view in (ycrcb[:, 10:200], ycrcb[::2, ::3], ycrcb[:, ::-1]):
        assert not view.flags.c_contiguous
        np.testing.assert_array_equal(model.classify(view), model.classify(view.copy()))


def test_fingertips_are_capped_at_the_fingers_and_the_width_uses_them():
    image, marker, _ = synthetic_hand(finger_angles_deg=(-80, -55, -30, -5, 20, 45, 70))
    pose = estimate_hand_pose(image, marker_px=marker)
    assert pose.found and len(pose.fingertips) == 5
    distances = np.hypot(*(pose.fingertips - pose.palm_center).T)
    assert pose.opening_width_px == pytest.approx(np.median(distances) - pose.palm_radius_px)


def test_window_mostly_outside_the_image_filled_with_skin_is_no_hand():
    frame = np.full((400, 60, 3), SKIN_BGR, np.uint8)  # a skin-coloured strip at the image's side
    frame = np.clip(frame + np.random.default_rng(2).normal(0, 1.5, frame.shape), 0, 255).astype(np.uint8)
    box = (-181, 80, 60, 321)  # 241 px, only its last 60 columns inside the image
    window, valid = cut_window(frame, box)
    model = seed_skin_model(window, (210, 120), 20)
    for skin in (SkinThresholds(), model):
        pose = estimate_hand_pose(window, skin, valid=valid)
        assert not pose.found, type(skin).__name__


def test_stripe_through_the_window_is_no_hand():
    image = np.full((241, 241, 3), WALL_BGR, np.uint8)
    cv2.line(image, (0, 40), (240, 200), SKIN_BGR, 50)  # an arm passing through
    image = np.clip(image + np.random.default_rng(4).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    model = seed_skin_model(image, (120, 120), 15)
    for skin in (SkinThresholds(), model):
        assert not estimate_hand_pose(image, skin, marker_px=(120, 120)).found, type(skin).__name__
        # A window centred on it as on a hand (a photo's, no marker): what is within a hand's
        # reach of the centre is judged, a closed hand without fingers.
        pose = estimate_hand_pose(image, skin)
        assert pose.found and pose.openness == 0.0 and len(pose.fingertips) == 0, type(skin).__name__
    # The hand with its arm leaving the circle once is still found.
    hand, marker, _ = synthetic_hand()
    assert estimate_hand_pose(hand, marker_px=marker).found


def test_large_window_runs_on_a_scaled_copy_in_window_pixels():
    image, marker, ends = synthetic_hand()
    small = estimate_hand_pose(image, marker_px=marker)
    f = 8000 / 241
    big = cv2.resize(image, (8000, 8000), interpolation=cv2.INTER_LINEAR)
    start = time.perf_counter()
    pose = estimate_hand_pose(big, marker_px=(marker + 0.5) * f - 0.5)
    assert time.perf_counter() - start < 5.0
    assert pose.found and len(pose.fingertips) == 5 and pose.mask.shape == (8000, 8000)
    assert pose.palm_radius_px == pytest.approx(small.palm_radius_px * f, rel=0.05)
    np.testing.assert_allclose(pose.palm_center, (small.palm_center + 0.5) * f - 0.5, atol=0.05 * 30 * f)
    error = np.linalg.norm(pose.fingertips[:, None] - ((ends + 0.5) * f - 0.5)[None], axis=-1).min(axis=0)
    assert np.all(error < 8 * f), error
    assert abs(pose.openness - small.openness) < 0.1


# ---------------------------------------------------------------- labels and simulated hands


HEADER = "path,label,fingers,xmin,ymin,xmax,ymax\n"


@pytest.mark.parametrize("row", ["a.jpg,open,5,1,2\n", "a.jpg,fist,0,1,2,3,4\n", ",open,5,1,2,3,4\n",
                                 "a.jpg,open,five,1,2,3,4\n"])
def test_bad_hand_labels_name_the_file(tmp_path, row):
    (tmp_path / "labels.csv").write_text(HEADER + row)
    with pytest.raises(ValueError, match=r"labels\.csv"):
        datasets.hand_photos(tmp_path)


def test_hand_labels_read():
    photos = datasets.hand_photos()
    assert len(photos) == 12 and {p["label"] for p in photos} == set(datasets.HAND_LABELS)


@pytest.mark.parametrize("side", [0, -2, 481, 480.0, True, "480"])
def test_photo_window_side_is_a_positive_even_whole_number(side):
    with pytest.raises(ValueError, match="side_px"):
        datasets.photo_window((0, 0, 10, 10), side)
    assert datasets.photo_window((0, 0, 10, 10), 4) == (3, 3, 7, 7)


@pytest.mark.parametrize("tone", [0, 11, 3.5, True])
def test_hand_tone_is_a_monk_skin_tone(tone):
    with pytest.raises(ValueError, match="tone"):
        HandMotion(tone=tone)
    with pytest.raises(ValueError, match="tone"):
        replace(HandMotion().at(0.0), tone=tone)


def test_hand_openness_is_finite():
    with pytest.raises(ValueError, match="openness"):
        replace(HandMotion().at(0.0), openness=float("nan"))


# ---------------------------------------------------------------- exact shortcuts of the hot path

def _full_grid_luma_bounds(model):
    """The luma range of every (Cb, Cr) cell of a model, over the whole 256 x 256 grid."""
    cov, mean, T = model.cov, model.mean, model.params.max_mahalanobis
    cc = cov[1:, 1:]
    gain = np.linalg.solve(cc, cov[1:, 0])
    var_y = cov[0, 0] - cov[0, 1:] @ gain
    dr = (np.arange(256.0) - mean[1])[None, :]
    db = (np.arange(256.0) - mean[2])[:, None]
    (a, b), (_, c) = np.linalg.inv(cc)
    chroma_m2 = a * dr * dr + 2 * b * dr * db + c * db * db
    center = mean[0] + gain[0] * dr + gain[1] * db
    half = np.sqrt(np.maximum(T ** 2 - chroma_m2, 0.0) * var_y)
    inside = chroma_m2 < T ** 2
    if model.confusers is not None:
        inside &= np.exp(-0.5 * chroma_m2) / (2 * np.pi * np.sqrt(np.linalg.det(cc))) >= model.confusers.T
    lower = np.where(inside, np.maximum(np.ceil(center - half), model.params.min_luma), 256)
    upper = np.where(inside, np.floor(center + half), -1)
    return np.clip(lower, 0, 256).ravel(), np.clip(upper, -1, 255).ravel()


def test_skin_tables_over_the_chroma_box_equal_the_full_grid():
    rng = np.random.default_rng(5)
    for trial in range(40):
        # Models near the grid's corners too, where the box is cut at 0 or 255.
        mean = rng.uniform([30, -10, -10], [230, 265, 265])
        A = rng.normal(size=(3, 3)) * rng.uniform(0.5, 30, 3)
        confusers = None
        if trial % 2:
            confusers = rng.random((256, 256)).astype(np.float32) ** 8
            confusers /= confusers.sum()
        model = SkinModel(mean, A @ A.T, confusers=confusers)
        lower, upper = model._luma_tables()
        expected_lower, expected_upper = _full_grid_luma_bounds(model)
        np.testing.assert_array_equal(lower, expected_lower)
        np.testing.assert_array_equal(upper, expected_upper)
        # classify agrees with the Gaussian (float64) away from its boundary
        pixels = rng.integers(0, 256, (4000, 3)).astype(np.uint8)
        d = pixels.astype(float) - model.mean
        m = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(model.cov), d))
        accepted = model.classify(pixels[None])[0] > 0
        clear = np.abs(m - model.params.max_mahalanobis) > 1e-3
        expected = (m < model.params.max_mahalanobis) & (pixels[:, 0] >= model.params.min_luma)
        if confusers is None:
            np.testing.assert_array_equal(accepted[clear], expected[clear])
        else:
            assert not np.any(accepted & ~expected & clear)


def test_distance_transform_is_the_correctly_rounded_distance_wherever_it_lies():
    from vreelab.hand.pose import _distance_transform
    mask = np.zeros((70, 90), np.uint8)
    cv2.circle(mask, (40, 35), 25, 1, -1)
    cv2.rectangle(mask, (5, 30), (85, 40), 1, -1)
    # Brute force: the squared distance to the nearest zero pixel, rooted in float32.
    zy, zx = np.nonzero(mask == 0)
    yy, xx = np.mgrid[:70, :90]
    d2 = np.min((yy[..., None] - zy) ** 2 + (xx[..., None] - zx) ** 2, axis=-1)
    expected = np.sqrt(d2.astype(np.float32))
    for offset in range(0, 16):
        buffer = np.zeros(mask.size + 16, np.uint8)
        shifted = buffer[offset:offset + mask.size].reshape(mask.shape)
        shifted[:] = mask
        np.testing.assert_array_equal(_distance_transform(shifted), expected)
