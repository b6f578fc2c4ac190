"""The colour pipeline among skin-coloured clutter: simulated faces, second hands, bare arms and
plywood walls across skin tones, and synthetic windows of each rule's case."""

import cv2
import numpy as np
import pytest

from vreelab.experiments import confuser_study, confuser_windows, openness_auc
from vreelab.hand import (
    HandPoseParameters,
    estimate_hand_pose,
    estimate_window_pose,
    foreground_pixels,
    to_ycrcb,
)
from vreelab.sim.hand import CONFUSERS, Face, SkinArea, confuser_scene, wood_wall
from vreelab.sim.params import SimParameters

SKIN_BGR = (120, 150, 205)
WALL_BGR = (160, 172, 176)

#: The rules of this pipeline switched off: the largest disc is the palm, nothing is cut beyond a
#: finger's reach, every endpoint beyond the palm circle is a fingertip.
WITHOUT_RULES = HandPoseParameters(palm_anchor_weight=0.0, reach_fraction=0.0, max_finger_fraction=1e9)


def hand_with_fingers(image, center, radius, angles_deg, length, width=12):
    """A palm disc with straight fingers at angles from "up", and an arm downwards, drawn in skin."""
    c = np.asarray(center, float)
    cv2.circle(image, tuple(int(v) for v in c), int(radius), SKIN_BGR, -1)
    ends = []
    for angle in angles_deg:
        a = np.radians(angle)
        end = c + length * np.array([np.sin(a), -np.cos(a)])
        cv2.line(image, tuple(int(v) for v in c), tuple(int(v) for v in end), SKIN_BGR, width)
        ends.append(end)
    cv2.line(image, tuple(int(v) for v in c), (int(c[0]), image.shape[0] + 50), SKIN_BGR, int(1.4 * radius))
    return np.array(ends)


def test_each_confuser_is_drawn_behind_the_hand():
    from vreelab.hand import hand_window
    from vreelab.sim.hand import HandMotion, HandRenderer
    from vreelab.sim.wall import build_cameras

    camera = next(c.camera for c in build_cameras(seed=0) if c.name == "left-rgb")
    state = HandMotion(tone=5).at(0.3)
    box, _, _ = hand_window(camera, state.marker_mm)
    rng = np.random.default_rng(5)
    plain, (truth,) = HandRenderer(camera, seed=1).render([state], box, np.random.default_rng(0))
    for kind in CONFUSERS[1:]:
        params, confusers, hands = confuser_scene(kind, state, rng)
        renderer = HandRenderer(camera, params, 1, confusers)
        image, truths = renderer.render(hands, box, np.random.default_rng(0))
        # The hand's own skin is what it was (the confuser stands behind it or beside it) ...
        iou = np.sum(truths[0].mask & truth.mask) / np.sum(truths[0].mask | truth.mask)
        assert iou > 0.97, (kind, iou)
        # ... and the window around it changed.
        outside = ~truth.mask
        assert np.mean(np.abs(image[outside].astype(int) - plain[outside].astype(int))) > 2.0, kind
    with pytest.raises(ValueError, match="kind"):
        confuser_windows("cat", 5, 1)
    with pytest.raises(ValueError, match="confusers"):
        HandRenderer(camera, confusers=["face"])


def test_confuser_scenes_and_the_wood_wall():
    from vreelab.sim.hand import HandMotion

    state = HandMotion(tone=7).at(0.5)
    rng = np.random.default_rng(0)
    _, (face,), hands = confuser_scene("face", state, rng)
    assert isinstance(face, Face) and face.tone == 7 and len(hands) == 1
    # Beside the hand: at least the face's and the hand's half breadths minus the overlap apart.
    assert abs(face.center_mm[0] - state.wrist_mm[0]) >= 72.0 + 45.0 - 20.0 - 1e-9
    _, (), hands = confuser_scene("second hand", state, rng)
    assert len(hands) == 2 and hands[1].side != hands[0].side and hands[1].tone == 7
    _, (area,), _ = confuser_scene("body", state, rng)
    assert isinstance(area, SkinArea) and area.radius_mm >= 40.0
    params, _, _ = confuser_scene("wood wall", state, rng)
    assert params.hand.wall_srgb == wood_wall().hand.wall_srgb != SimParameters().hand.wall_srgb
    with pytest.raises(ValueError, match="tone"):
        Face((0.0, 0.0, 0.0), tone=11)


def test_colour_pipeline_separates_open_from_closed_hands_among_confusers():
    # Across light, medium and dark tones and every confuser: the goal of the unseen photos
    # (AUC 0.9, at most 1 in 12 windows without a hand) on the simulated ones.
    table = confuser_study({"colour": estimate_window_pose}, tones=(1, 5, 10), n=8, seed=1)
    by_kind = table.groupby("kind")[["auc", "no_hand"]].mean()
    # Measured here: AUC 0.93 over all (0.95 without confusers, 1.0 with a face beside the hand,
    # 0.82 on the plywood wall, the weakest case), 1 window in 30 without a hand; see notebook 03.
    assert table["auc"].mean() >= 0.9, table
    assert by_kind.loc[["none", "face", "body"], "auc"].min() >= 0.9, by_kind
    assert table["no_hand"].mean() <= 1 / 12, table
    # A closed hand is read with at most two fingertips (no fist with five).
    assert table["closed_fingertips"].max() <= 2, table


def test_the_rules_help_where_a_bare_arm_is_behind_the_hand():
    # The same windows without the rules: the arm's inscribed disc is taken for the palm.
    estimators = {"rules": estimate_window_pose,
                  "without": lambda w: estimate_window_pose(w, params=WITHOUT_RULES)}
    table = confuser_study(estimators, tones=(4, 7), kinds=("body",), n=8, seed=1)
    table = table.groupby("method")["auc"].mean()
    assert table["rules"] >= table["without"] + 0.2, table


def test_palm_is_the_disc_near_the_centre_not_a_larger_face_joined_to_the_hand():
    image = np.full((320, 320, 3), WALL_BGR, np.uint8)
    ends = hand_with_fingers(image, (150, 170), 26, (-60, -30, 0, 30, 60), 70)
    hand_only = np.clip(image + np.random.default_rng(0).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    # A face (a larger skin ellipse with eyes and a mouth) touching the side of the palm and wrist.
    cv2.ellipse(image, (208, 240), (45, 60), 0, 0, 360, SKIN_BGR, -1)
    for dx in (-16, 16):
        cv2.ellipse(image, (208 + dx, 230), (8, 4), 0, 0, 360, (40, 40, 40), -1)
    cv2.ellipse(image, (208, 275), (14, 4), 0, 0, 360, (90, 90, 170), -1)
    image = np.clip(image + np.random.default_rng(0).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    pose = estimate_window_pose(image)
    alone = estimate_window_pose(hand_only)
    assert pose.found and alone.found
    # The palm where the hand alone has it (the fingers' bases move the largest disc a little up).
    np.testing.assert_allclose(pose.palm_center, alone.palm_center, atol=2)
    np.testing.assert_allclose(pose.palm_center, (150, 170), atol=8)
    np.testing.assert_allclose(pose.palm_radius_px, alone.palm_radius_px, atol=2)
    error = np.linalg.norm(pose.fingertips[:, None] - ends[None], axis=-1).min(axis=1)
    assert len(pose.fingertips) == 5 and np.all(error < 10), (pose.fingertips, error)
    # Without the rules the face's larger disc is the palm.
    without = estimate_window_pose(image, params=WITHOUT_RULES)
    assert np.hypot(*(without.palm_center - (150, 170))) > 40


def test_a_fist_full_of_holes_has_no_fingertips():
    # A fist (a disc with short knuckle bumps) whose highlights the skin model missed: its
    # segment is a net of thin threads whose ends are no fingertips.
    image = np.full((240, 240, 3), WALL_BGR, np.uint8)
    hand_with_fingers(image, (120, 120), 34, (-45, -15, 15, 45), 30, width=18)
    rng = np.random.default_rng(2)
    for _ in range(14):
        x, y = rng.uniform(95, 145), rng.uniform(80, 140)
        cv2.ellipse(image, (int(x), int(y)), (7, 4), float(rng.uniform(0, 180)), 0, 360, (250, 250, 250), -1)
    pose = estimate_hand_pose(image)
    assert pose.found and len(pose.fingertips) == 0 and pose.openness < 0.05, pose.fingertips
    without = estimate_hand_pose(image, params=WITHOUT_RULES)
    assert len(without.fingertips) > len(pose.fingertips)


def test_foreground_pixels_are_what_the_rim_does_not_explain():
    # A hand of nearly the wall's colour: the disc's wall pixels are explained by the rim.
    image = np.full((200, 200, 3), (150, 160, 180), np.uint8)
    cv2.circle(image, (100, 100), 30, SKIN_BGR, -1)
    image = np.clip(image + np.random.default_rng(0).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    ycrcb = to_ycrcb(image)
    pixels = foreground_pixels(ycrcb, (99.5, 99.5), 45)
    skin = cv2.cvtColor(np.uint8([[SKIN_BGR]]), cv2.COLOR_BGR2YCrCb)[0, 0].astype(float)
    assert len(pixels) > 0.8 * np.pi * 30 ** 2
    assert np.all(np.abs(pixels[:, 1:].astype(float) - skin[1:]).max(axis=1) < 8)


def test_openness_auc_counts_ties_and_missing_hands():
    assert openness_auc([0.9, 0.8, 0.1, 0.2], [True, True, False, False]) == 1.0
    assert openness_auc([0.5, 0.5], [True, False]) == 0.5
    # A window without a hand scores below every hand.
    assert openness_auc([np.nan, 0.1], [True, False]) == 0.0
    assert np.isnan(openness_auc([0.1], [True]))
