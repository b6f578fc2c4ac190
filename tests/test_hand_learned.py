"""The learned hand-pose backend (the optional extra, installed in CI): the landmark network on the
marker window, the HandPose it gives, the command line and the live stage with it."""

import builtins
import json

import numpy as np
import pytest

from vreelab.cli import main
from vreelab.datasets import data_path, hand_photos, photo_window
from vreelab.experiments import confuser_study, openness_auc
from vreelab.hand import (
    LEARNED_EXTRA,
    HandPoseEstimator,
    LearnedHandPose,
    LearnedHandPoseEstimator,
    cut_window,
    finger_extension,
    hand_estimator,
    pose_from_landmarks,
)
from vreelab.hand.learned import FIST_FLEXION_RAD
from vreelab.sources.images import read_image


@pytest.fixture(scope="module")
def network():
    with LearnedHandPose() as net:
        yield net


def straight_hand(spread_mm=(25, 5, -15, -35)):
    """21 landmarks (MediaPipe's order) of a flat hand, fingers straight up, mm: wrist at the
    origin, each finger's base 80 mm up (``spread_mm`` to the side), its joints 25 mm apart; the
    thumb straight along the side."""
    points = np.zeros((21, 3))
    points[1:5] = [(40, 20 + 20 * k, 0) for k in range(4)]
    for finger, x in enumerate(spread_mm):
        base = 5 + 4 * finger
        points[base:base + 4] = [(x, 80 + 25 * k, 0) for k in range(4)]
    return points


def curled(points, chain, angles):
    """The finger of ``chain`` (landmark indices from the wrist) bent by ``angles`` (rad) at its
    MCP, PIP and DIP joints towards -z, for a finger whose metacarpal and phalanges point up (y)."""
    points = points.copy()
    heading = 0.0
    length = np.linalg.norm(points[chain[2]] - points[chain[1]])
    for k, angle in enumerate(angles):
        heading += angle
        bone = length * np.array([0, np.cos(heading), -np.sin(heading)])
        points[chain[k + 2]] = points[chain[k + 1]] + bone
    return points


def test_finger_extension_is_one_straight_and_zero_at_a_fist_s_flexion():
    # Metacarpals along the fingers (all bases above the wrist): a straight finger has no flexion.
    hand = straight_hand(spread_mm=(0, 0, 0, 0))
    np.testing.assert_allclose(finger_extension(hand), 1.0)
    chains = ((0, 5, 6, 7, 8), (0, 9, 10, 11, 12), (0, 13, 14, 15, 16), (0, 17, 18, 19, 20))
    fist = hand
    for chain in chains:
        # MCP 90, PIP 100, DIP 90 degrees: the fist of the normal range of motion.
        fist = curled(fist, chain, np.radians([90, 100, 90]))
    extension = finger_extension(fist)
    np.testing.assert_allclose(extension[1:], 0.0, atol=1e-9)
    assert extension[0] == 1.0  # the thumb stayed straight
    half = curled(hand, chains[1], 0.5 * np.radians([90, 100, 90]))
    np.testing.assert_allclose(finger_extension(half)[2], 0.5, atol=1e-9)
    # Spread fingers: the metacarpal's angle to the finger counts as flexion (a few degrees).
    assert np.all(finger_extension(straight_hand())[1:] > 0.9)
    assert len(FIST_FLEXION_RAD) == 5


def test_pose_from_landmarks_follows_its_definitions():
    hand = straight_hand()
    image = hand[:, :2] * [1, -1] + [200, 300]  # px, fingers up
    pose = pose_from_landmarks(image, hand)
    center = image[[0, 5, 9, 13, 17]].mean(axis=0)
    np.testing.assert_allclose(pose.palm_center, center)
    tips = image[[4, 8, 12, 16, 20]]
    distances = np.hypot(*(tips - center).T)
    assert len(pose.fingertips) == 5
    np.testing.assert_allclose(pose.openness, finger_extension(hand).mean())
    np.testing.assert_allclose(pose.opening_width_px, np.median(distances) - pose.palm_radius_px)
    # Farthest first, and a palm far from the expected radius is no hand.
    assert np.all(np.diff(np.hypot(*(pose.fingertips - center).T)) <= 0)
    assert not pose_from_landmarks(image, hand, expected_palm_radius_px=50 * pose.palm_radius_px).found
    # A palm centre outside the image is no hand.
    valid = np.zeros((400, 400), np.uint8)
    assert not pose_from_landmarks(image, hand, valid=valid).found


def test_network_separates_the_shipped_open_hands_from_the_fists(network):
    closed, opened, found = [], [], 0
    for photo in hand_photos():
        window, valid = cut_window(read_image(photo["path"]), photo_window(photo["box"], 480))
        pose = network.estimate(window, valid=valid)
        found += pose.found
        if photo["label"] == "closed":
            closed.append(pose.openness)
        elif photo["label"] == "open":
            opened.append(pose.openness)
            assert len(pose.fingertips) >= 4, photo["path"]
    assert found == 12
    assert openness_auc(opened + closed, [True] * len(opened) + [False] * len(closed)) == 1.0


def test_network_on_simulated_windows_with_confusers(network):
    table = confuser_study({"learned": network.estimate}, tones=(1, 10), n=8, seed=1)
    assert table["auc"].mean() >= 0.95, table
    assert table["no_hand"].mean() <= 0.2, table


def test_empty_window_and_bad_input(network):
    assert not network.estimate(np.full((200, 200, 3), 128, np.uint8)).found
    with pytest.raises(ValueError, match="window"):
        network.estimate(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="window"):
        network.estimate(np.zeros((100, 100), np.uint8))
    with pytest.raises(ValueError, match="model_complexity"):
        LearnedHandPose(model_complexity=3)


def test_estimators_of_each_backend():
    assert isinstance(hand_estimator("colour"), HandPoseEstimator)
    estimator = hand_estimator("learned")
    assert isinstance(estimator, LearnedHandPoseEstimator) and not estimator.adaptive
    assert estimator.from_state(estimator.state()) is estimator
    with pytest.raises(ValueError, match="backend"):
        hand_estimator("neural")
    estimator.close()


def test_missing_extra_is_an_error_naming_it(monkeypatch, capsys):
    real_import = builtins.__import__

    def without_mediapipe(name, *args, **kwargs):
        if name.startswith("mediapipe"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_mediapipe)
    with pytest.raises(ImportError, match=r"pip install -e \.\[learned\]"):
        LearnedHandPose()
    photo = data_path("hands") / "open" / "pic00042.jpg"
    assert main(["handpose", str(photo), "--box=0,0,480,480", "--backend", "learned"]) == 2
    err = capsys.readouterr().err
    assert LEARNED_EXTRA in err and "--backend" in err and "Traceback" not in err


def test_handpose_command_with_the_learned_backend(capsys):
    photo = hand_photos()[4]  # an open hand
    box = photo_window(photo["box"], 480)
    assert main(["handpose", str(photo["path"]), f"--box={','.join(map(str, box))}", "--backend", "learned",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["backend"] == "learned" and result["window"] == "given" and result["openness"] > 0.6
    # Fingertips and the palm in image px, inside the labelled box.
    x0, y0, x1, y1 = photo["box"]
    assert x0 <= result["palm_center"][0] <= x1 and y0 <= result["palm_center"][1] <= y1


def test_handpose_without_a_box_finds_the_hand_the_user_means(capsys):
    inside = 0
    for photo in hand_photos():
        assert main(["handpose", str(photo["path"]), "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["window"] == "searched" and result["backend"] == "colour"
        cx, cy = 0.5 * (result["box"][0] + result["box"][2]), 0.5 * (result["box"][1] + result["box"][3])
        x0, y0, x1, y1 = photo["box"]
        inside += x0 <= cx <= x1 and y0 <= cy <= y1
    assert inside >= 11  # measured: 11 of the 12 windows centred within the labelled hand


def test_handpose_without_a_box_and_without_the_extra_says_how_to_give_it(monkeypatch, capsys):
    import vreelab.hand as hand

    monkeypatch.setattr(hand, "learned_available", lambda: False)
    photo = data_path("hands") / "open" / "pic00042.jpg"
    assert main(["handpose", str(photo)]) == 2
    err = capsys.readouterr().err
    assert "--box" in err and LEARNED_EXTRA in err


def test_live_stage_with_the_learned_backend():
    from vreelab.experiments import hand_windows
    from vreelab.live import InlineHandPose
    from vreelab.live.hand import HandEstimators, HandJob
    from vreelab.sim.hand import HandMotion, HandRenderer
    from vreelab.sim.wall import build_cameras
    from vreelab.sources import Frame

    camera = next(c.camera for c in build_cameras(seed=0) if c.name == "left-rgb")
    motion = HandMotion()
    estimators = HandEstimators([camera], backend="learned")
    openness = []
    for k, window in enumerate(hand_windows(camera, HandRenderer(camera, seed=0), motion, [0.0, 2.0],
                                            margin_px=40)):
        frame = Frame(camera.name, k, window["t"], window["image"], window["origin"])
        result = estimators.run(HandJob("left", frame, tuple(window["state"].marker_mm)))
        assert result.found and result.camera == camera.name, k
        openness.append(result.openness)
    # The scene's hand is closed at 0 s and open at 2 s.
    assert openness[1] > openness[0] + 0.3, openness
    with pytest.raises(ValueError, match="hand_backend"):
        InlineHandPose([camera], backend="neural")


def test_hand_session_runs_both_backends_on_the_same_frames():
    from vreelab.experiments import hand_session

    run = hand_session({"colour": hand_estimator("colour"), "learned": hand_estimator("learned")},
                       seconds=2.0, fps=2.0, tone=6)
    learned = run["learned"]
    assert learned["found"].mean() >= 0.75 and np.all(np.isnan(learned["iou"][learned["found"]]))
    assert np.all(run["colour"]["iou"] > 0.5)
    # Both follow the hand: the open frames (truth >= 0.5) are read more open than the closed ones.
    open_frames = run["truth"]["openness"] >= 0.5
    for name in ("colour", "learned"):
        o = run[name]["openness"]
        assert np.nanmean(o[open_frames]) > np.nanmean(o[~open_frames]), name
