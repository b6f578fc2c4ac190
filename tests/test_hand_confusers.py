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


def test_strip_and_bare_forearm_scenes():
    from vreelab.sim.hand import HandMotion, Strip

    state = HandMotion(tone=6).at(0.4)
    rng = np.random.default_rng(3)
    widths = []
    for _ in range(20):
        _, (strip,), hands = confuser_scene("strip", state, rng)
        assert isinstance(strip, Strip) and len(hands) == 1
        widths.append(strip.width_mm)
        a, b = np.asarray(strip.a_mm), np.asarray(strip.b_mm)
        # Long enough to run out of any window (220 mm to the side at the hand) ...
        assert np.hypot(*(b - a)[:2]) > 2 * 2 * 220.0
        # ... and touching the fist: its near edge within the fist's half breadth (about 45 mm) of
        # the palm's centre, plus the 5 mm it may stand off.
        axis = np.asarray(state.hand_axis, float)
        palm = np.asarray(state.wrist_mm) + 50.0 * axis / np.linalg.norm(axis)
        d = (b - a)[:2] / np.hypot(*(b - a)[:2])
        offset = abs(d[0] * (palm - a)[1] - d[1] * (palm - a)[0])
        assert offset - 0.5 * strip.width_mm <= 45.0 + 5.0 + 1e-6, offset
    assert min(widths) >= 15.0 and max(widths) <= 110.0 and max(widths) - min(widths) > 50.0
    params, (), (hand,) = confuser_scene("bare forearm", state, rng)
    assert params.hand.sleeve_colors_srgb[hand.sleeve] == params.hand.band_srgb
    assert params.hand.band_srgb != SimParameters().hand.band_srgb


def fist_touching_a_strip(strip_width, angle_deg):
    """A fist (a disc with knuckle bumps and an arm downwards) and a skin-coloured strip touching its
    top, running out of the window at ``angle_deg`` from the horizontal."""
    image = np.full((320, 320, 3), WALL_BGR, np.uint8)
    hand_with_fingers(image, (160, 180), 34, (-45, -15, 15, 45), 30, width=18)
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)])
    # The strip's centre line passes above the fist, its lower edge 6 px into the knuckles.
    n = np.array([d[1], -d[0]]) if d[1] <= 0 else np.array([-d[1], d[0]])
    centre = np.array([160.0, 180.0]) + (34 + 12 + 0.5 * strip_width - 6) * n
    p0, p1 = centre - 400 * d, centre + 400 * d
    cv2.line(image, tuple(int(v) for v in p0), tuple(int(v) for v in p1), SKIN_BGR, int(strip_width))
    return np.clip(image + np.random.default_rng(1).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("angle", [0.0, 45.0, 60.0, 135.0])
def test_a_strip_joined_to_a_fist_ends_in_no_fingertip(angle):
    # A finger-wide strip (a frame's edge) joined to the fist's knuckles runs out of the window:
    # its cut ends are no fingertips; without the rule some are.
    image = fist_touching_a_strip(14, angle)
    pose = estimate_window_pose(image)
    without = estimate_window_pose(image, params=HandPoseParameters(cut_tip_fraction=0.0))
    assert pose.found and np.hypot(*(pose.palm_center - (160, 180))) < 12, pose.palm_center
    assert len(pose.fingertips) == 0 and pose.openness == 0.0, (pose.fingertips, pose.openness)
    assert len(without.fingertips) > len(pose.fingertips) or without.openness > pose.openness + 0.1


def test_an_open_hand_beside_a_strip_keeps_its_fingertips():
    image = np.full((360, 360, 3), WALL_BGR, np.uint8)
    ends = hand_with_fingers(image, (170, 200), 28, (-70, -30, -10, 10, 30), 72)
    # A board's edge touching the palm's side and running out of the window, upwards.
    cv2.line(image, (215, 380), (240, -20), SKIN_BGR, 22)
    image = np.clip(image + np.random.default_rng(2).normal(0, 1.5, image.shape), 0, 255).astype(np.uint8)
    pose = estimate_window_pose(image)
    assert pose.found
    error = np.linalg.norm(pose.fingertips[:, None] - ends[None], axis=-1).min(axis=1)
    assert len(pose.fingertips) == 5 and np.all(error < 12), (pose.fingertips, error)


def test_fists_touching_strips_rarely_show_false_fingertips():
    # Across light, medium and dark tones: fists joined to a skin- or wood-coloured strip (a frame's
    # edge, 15-110 mm wide, any angle) are read with two fingertips or more in at most 1 window in
    # 10 (2 in 10 without the rule on these windows), open hands keep their fingertips.
    off = HandPoseParameters(cut_tip_fraction=0.0)
    table = confuser_study({"rules": estimate_window_pose,
                            "without": lambda w: estimate_window_pose(w, params=off)},
                           tones=(1, 4, 7, 10), kinds=("none", "strip"), n=12, seed=2)
    columns = ["closed_with_tips", "open_fingertips", "auc", "width_error_px"]
    by = table.groupby(["method", "kind"])[columns].mean()
    rules, without = by.loc[("rules", "strip")], by.loc[("without", "strip")]
    alone = by.loc[("rules", "none")]
    assert rules["closed_with_tips"] <= 0.1, by
    assert rules["closed_with_tips"] < without["closed_with_tips"], by
    assert rules["width_error_px"] <= without["width_error_px"], by
    assert rules["open_fingertips"] >= alone["open_fingertips"] - 1, by
    # Without a confuser the rule changes nothing.
    assert by.loc[("rules", "none")].equals(by.loc[("without", "none")]), by
