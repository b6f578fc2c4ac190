"""The wand calibration's experiment (vreelab.experiments.wand) on a short rendered session, against
the simulator's truth, and its maps on hand-computed cases."""

import math

import numpy as np
import pytest

from vreelab.experiments import wand
from vreelab.experiments.accuracy import accuracy_positions
from vreelab.experiments.wand_bundle import camera_errors, synthetic_wand_observations
from vreelab.sim.wall import build_cameras

SEED = 3
#: Short enough for a test, long enough for the bundle: about 150 wand poses.
SECONDS = 4.0
#: The issue's "done" figures for a 1 degree / 10 mm start.
MAX_DEG, MAX_MM, MAX_LENGTH_MM = 0.05, 1.0, 0.5


@pytest.fixture(scope="module")
def session():
    return wand.wand_session(SECONDS, SEED, angle_deg=1.0, shift_mm=10.0)


def test_the_wand_recovers_the_perturbed_cameras(session):
    table = session["cameras"]
    assert np.all(table["rotation error before (deg)"] > 0.3)
    assert np.all(table["centre error before (mm)"] > 2.0)
    assert np.all(table["rotation error after (deg)"] < MAX_DEG)
    assert np.all(table["centre error after (mm)"] < MAX_MM)
    assert np.all(table["rotation error after (deg)"] < 0.1 * table["rotation error before (deg)"])
    degrees, mm = camera_errors(session["result"].cameras, session["truth"])
    np.testing.assert_allclose(table["rotation error after (deg)"], degrees)
    np.testing.assert_allclose(table["centre error after (mm)"], mm)
    start, after = session["length_error_mm"]["start"], session["length_error_mm"]["wand"]
    assert after[0] < MAX_LENGTH_MM and after[1] < MAX_LENGTH_MM and after[1] < 0.1 * start[1]
    assert after == pytest.approx(session["result"].wand_length_error_mm)  # the same free triangulation
    assert np.all(table["reprojection after (px)"] < table["reprojection before (px)"])


def test_modelling_the_motion_beats_taking_frames_as_one_instant(session):
    table = wand.compare_timings(session, ("motion", "as-is")).set_index("timing")
    motion, as_is = table.loc["motion"], table.loc["as-is"]
    assert motion["max rotation error (deg)"] < MAX_DEG
    assert as_is["max rotation error (deg)"] > 5 * motion["max rotation error (deg)"]
    assert as_is["wand length error p95 (mm)"] > motion["wand length error p95 (mm)"]
    assert table.loc["motion", "poses used"] == session["result"].n_poses_used
    with pytest.raises(ValueError, match="timing"):
        wand.compare_timings(session, ("fast",))


def test_a_residual_map_by_hand():
    uv = [[10, 10], [20, 20], [130, 10], [240, 140], [np.nan, 5]]
    residuals = [[1, 0], [3, 4], [0, -2], [6, 8], [1, 1]]
    rmap = wand.residual_map(uv, residuals, (250, 150), cell_px=100)
    np.testing.assert_array_equal(rmap["x_edges"], [0, 100, 200, 250])
    np.testing.assert_array_equal(rmap["y_edges"], [0, 100, 150])
    np.testing.assert_array_equal(rmap["count"], [[2, 1, 0], [0, 0, 1]])
    expected = np.array([[3.0, 2.0, np.nan], [np.nan, np.nan, 10.0]])  # median of 1 and 5; 2; 10
    np.testing.assert_array_equal(rmap["median_px"], expected)
    np.testing.assert_array_equal(rmap["vector_px"][0, 0], [2.0, 2.0])
    np.testing.assert_array_equal(rmap["vector_px"][0, 1], [0.0, -2.0])
    assert np.isnan(rmap["vector_px"][1, 0]).all()
    assert rmap["overall_median_px"] == 3.5  # of 1, 2, 5, 10
    with pytest.raises(ValueError, match="cell_px"):
        wand.residual_map(uv, residuals, (250, 150), cell_px=0)
    with pytest.raises(ValueError, match="residuals"):
        wand.residual_map(uv, residuals[:2], (250, 150))
    with pytest.raises(ValueError, match="image_size"):
        wand.residual_map(uv, residuals, (0, 150))


def test_a_volume_map_by_hand():
    points = [[0, 0, 0], [50, 10, 5], [150, 250, 0], [1000, -50, 0]]  # the last clipped into a border cell
    vmap = wand.volume_map(points, [1.0, 3.0, 4.0, 7.0], "xy", extent=((0, 200), (0, 300)), cell_mm=100)
    np.testing.assert_array_equal(vmap["edges"][0], [0, 100, 200])
    np.testing.assert_array_equal(vmap["edges"][1], [0, 100, 200, 300])
    np.testing.assert_array_equal(vmap["count"], [[2, 1], [0, 0], [0, 1]])
    np.testing.assert_array_equal(vmap["median"], [[2.0, 7.0], [np.nan, np.nan], [np.nan, 4.0]])
    top = wand.volume_map(points, [1.0, 3.0, 4.0, 7.0], "xz", extent=((0, 200), (0, 100)), cell_mm=100)
    assert top["count"].tolist() == [[2, 2]]
    with pytest.raises(ValueError, match="axes"):
        wand.volume_map(points, [1, 2, 3, 4], "xx")
    with pytest.raises(ValueError, match="values"):
        wand.volume_map(points, [1, 2], "xy")
    with pytest.raises(ValueError, match="extent"):
        wand.volume_map(points, [1, 2, 3, 4], "xy", extent=((0, 0), (0, 1)))


def test_free_triangulation_of_exact_pixels_gives_the_wand_length():
    truth = [s.camera for s in build_cameras(seed=0) if s.camera.role == "ir"]
    observations, leds, _ = synthetic_wand_observations(truth, 500.0, n_poses=40, noise_px=0.0, seed=4)
    used = np.ones(len(observations), bool)
    points, residuals = wand.free_triangulation(truth, observations, used, timing="as-is")
    seen = np.bincount(observations.group, minlength=40) >= 2
    np.testing.assert_allclose(points[seen], leds[seen], atol=1e-6)
    lengths = wand.free_lengths_mm(truth, observations, used, "as-is")
    np.testing.assert_allclose(lengths[seen], 500.0, atol=1e-6)
    assert np.nanmax(np.abs(residuals)) < 1e-6
    assert np.isnan(points[~seen]).all()
    # Rows left out are NaN; cameras are matched by name, in any order.
    used[:3] = False
    _, residuals = wand.free_triangulation(truth[::-1], observations, used, timing="as-is")
    still = (np.bincount(observations.group[used], minlength=40) >= 2)[observations.group] & used
    assert np.isnan(residuals[~still]).all() and np.isfinite(residuals[still]).all() and still[3:].any()
    with pytest.raises(ValueError, match="used"):
        wand.free_triangulation(truth, observations, used[:-1])
    with pytest.raises(ValueError, match="cameras"):
        wand.free_triangulation(truth[:2], observations, used)
    with pytest.raises(ValueError, match="timing"):
        wand.free_triangulation(truth, observations, used, timing="fast")


def test_residual_maps_shrink_and_hold_every_used_view(session):
    result, observations = session["result"], session["observations"]
    maps = wand.all_residual_maps(session)
    assert list(maps) == list(result.camera_names)
    for name in result.camera_names:
        rows = result.observation_used & (observations.camera == observations.camera_names.index(name))
        for when in ("before", "after"):
            assert maps[name][when]["count"].sum() == 2 * rows.sum()  # both LEDs of each used view
            assert maps[name][when]["count"].shape == (16, 9)  # a portrait 1080 x 1920 frame, 120 px cells
        after = np.linalg.norm(result.residuals_px[rows], axis=2)
        assert maps[name]["after"]["overall_median_px"] == pytest.approx(np.median(after))
        assert maps[name]["after"]["overall_median_px"] < 0.01 * maps[name]["before"]["overall_median_px"]
    assert wand.camera_residual_maps(session, 1)["camera"] == result.camera_names[1]
    with pytest.raises(ValueError, match="camera"):
        wand.camera_residual_maps(session, "nope")
    with pytest.raises(ValueError, match="camera"):
        wand.camera_residual_maps(session, 9)
    with pytest.raises(ValueError, match="session"):
        wand.all_residual_maps({"result": result})


def test_the_wand_length_maps_improve_everywhere(session):
    planes = wand.wand_length_planes(session, ("xy", "xz"))
    for maps in planes.values():
        start, after = maps["start"], maps["wand"]
        np.testing.assert_array_equal(start["count"], after["count"])  # the same poses in the same cells
        assert start["count"].sum() == session["result"].n_poses_used
        filled = start["count"] > 0
        assert np.all(after["median"][filled] < start["median"][filled])
        assert np.all(after["median"][filled] < MAX_LENGTH_MM)


def test_the_rigs_agree_after_the_wand(session):
    sets = {"start": session["start"], "wand": session["result"].cameras, "true": session["truth"]}
    table = wand.rig_disagreement(sets, accuracy_positions(1, SEED), 0.3, SEED)
    summary = wand.rig_disagreement_summary(table).set_index("cameras")
    assert summary.loc["true", "exact-projection distance (mm)"] < 1e-6
    assert summary.loc["wand", "frames"] > 0 and summary.loc["wand", "mean distance (mm)"] < 1.0
    exact = summary["exact-projection distance (mm)"]
    assert exact["wand"] < exact["start"]
    # The mean of the distances is at least the distance of the means (the triangle inequality).
    assert summary.loc["wand", "mean distance (mm)"] >= summary.loc["wand", "distance of means (mm)"] - 1e-12
    with pytest.raises(ValueError, match="positions"):
        wand.rig_disagreement(sets, [[0.0, 0.0]], 0.3, SEED)
    with pytest.raises(ValueError, match="seconds"):
        wand.rig_disagreement(sets, accuracy_positions(1, SEED), 0.0, SEED)
    with pytest.raises(ValueError, match="camera_sets"):
        wand.rig_disagreement({}, accuracy_positions(1, SEED), 0.3, SEED)


def test_bad_parameters_name_themselves():
    for kwargs, name in (({"seconds": 0.0}, "seconds"), ({"angle_deg": -1.0}, "angle_deg"),
                         ({"shift_mm": math.nan}, "shift_mm"), ({"timing": "fast"}, "timing")):
        with pytest.raises(ValueError, match=name):
            wand.wand_session(**kwargs)
    with pytest.raises(ValueError, match="knock_s"):
        wand.knock_detection(knock_s=3.0, seconds=3.0)
    with pytest.raises(ValueError, match="rotation_deg"):
        wand.knock_detection(rotation_deg=0.0)


def test_a_wand_from_the_same_starting_cameras_repeats_the_session(session):
    again = wand.wand_from_cameras(session, session["start"], refine_intrinsics=False)
    table = session["cameras"]
    np.testing.assert_allclose(again["rotation error (deg)"], table["rotation error after (deg)"])
    np.testing.assert_allclose(again["centre error before (mm)"], table["centre error before (mm)"])
    assert again["wand length error (mm)"] == pytest.approx(session["result"].wand_length_error_mm)
    with pytest.raises(ValueError, match="session"):
        wand.wand_from_cameras({}, session["start"])
