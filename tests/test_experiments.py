import numpy as np
import pytest

from vreelab.camera import triangulation_covariance
from vreelab.experiments import (
    resting_error_propagation,
    resting_marker,
    resting_positions,
    resting_positions_summary,
    resting_precision_table,
)
from vreelab.metrics import error_statistics, jitter_statistics
from vreelab.sources.simulator import SimulatedWall


@pytest.fixture(scope="module")
def runs():
    return {c: resting_marker(2.0, seed=0, centroid=c) for c in ("weighted", "integer")}


def test_subpixel_centroids_give_continuous_positions_closer_to_the_truth(runs):
    truth = runs["weighted"]["truth"]
    for rig in ("left", "right"):
        weighted = runs["weighted"][rig]["points"]
        integer = runs["integer"][rig]["points"]
        assert np.all(jitter_statistics(integer)["distinct_values"] <= 3)  # thesis Fig. 6.3
        assert np.all(jitter_statistics(weighted)["distinct_values"] > 20)
        # Rounding may freeze a resting marker (zero jitter) or flip it between two values
        # (jitter of a pixel's worth); either way it costs accuracy.
        e_weighted = error_statistics(weighted, np.broadcast_to(truth, weighted.shape))["rms_mm"]
        e_integer = error_statistics(integer, np.broadcast_to(truth, integer.shape))["rms_mm"]
        assert e_weighted < 0.25 * e_integer


def test_resting_marker_jitter_follows_error_propagation_and_truth(runs):
    run = runs["weighted"]
    for rig in ("left", "right"):
        cameras = [c for c in run["cameras"] if c.rig == rig]
        sigma_px = np.mean([run["blob_xy"][c.name].std(axis=0) for c in cameras])
        predicted = np.sqrt(np.diag(triangulation_covariance(cameras, run["truth"], sigma_px)))
        measured = jitter_statistics(run[rig]["points"])["std_mm"]
        np.testing.assert_allclose(measured, predicted, rtol=0.35)
        error = error_statistics(run[rig]["points"], np.broadcast_to(run["truth"], run[rig]["points"].shape))
        assert error["rms_mm"] < 0.2 and error["missing"] == 0


def test_resting_marker_detects_the_blobs_of_each_frame_once(monkeypatch):
    from vreelab.optical import tracker

    calls = []
    detect = tracker.detect_blobs

    def counted(image, **options):
        calls.append(image.shape)
        return detect(image, **options)

    monkeypatch.setattr(tracker, "detect_blobs", counted)
    run = resting_marker(0.3, seed=1)
    wall = SimulatedWall("resting-marker", seconds=0.3, seed=1)
    assert len(calls) == sum(1 for _ in wall.frames())
    # Nearly every frame of the resting marker holds the one marker.
    assert sum(len(xy) for xy in run["blob_xy"].values()) > 0.95 * len(calls)


def test_resting_tables_agree_with_the_run(runs):
    table = resting_precision_table(runs).set_index(["centroid", "rig"])
    for centroid, run in runs.items():
        for rig in ("left", "right"):
            stats = jitter_statistics(run[rig]["points"])
            np.testing.assert_allclose(table.loc[(centroid, rig), ["std x (mm)", "std y (mm)", "std z (mm)"]]
                                       .to_numpy(float), stats["std_mm"])
    thesis = table.loc[("thesis", "-"), [f"half-range {a} (mm)" for a in "xyz"]]
    np.testing.assert_allclose(thesis.to_numpy(float), [0.4, 0.26, 0.75])
    propagation = resting_error_propagation(runs["weighted"]).set_index("rig")
    for rig in ("left", "right"):
        predicted = propagation.loc[rig, [f"predicted std {a}" for a in "xyz"]].to_numpy(float)
        measured = propagation.loc[rig, [f"measured std {a}" for a in "xyz"]].to_numpy(float)
        np.testing.assert_allclose(measured, predicted, rtol=0.35)


def test_over_positions_subpixel_centroids_jitter_less_than_rounded_ones():
    result = resting_positions(4, 1.0, seed=3)
    weighted_row, integer_row = resting_positions_summary(result, noise=1.0)
    np.testing.assert_allclose([weighted_row[f"std_{a}_mm"] for a in "xyz"],
                               result["weighted"]["std_mm"].reshape(-1, 3).mean(axis=0))
    assert integer_row["max_distinct_values"] == result["integer"]["distinct"].max()
    assert integer_row["std_ratio_to_weighted"] > 2
    weighted, integer = result["weighted"], result["integer"]
    np.testing.assert_array_equal(integer["distinct"] <= 6, True)  # 2-6 over 1-3 s (thesis: 2-3)
    np.testing.assert_array_equal(weighted["distinct"] > 10, True)
    # Per position rounding freezes (std 0) or flips; the mean over positions is what compares.
    mean_weighted = weighted["std_mm"].mean(axis=0)
    mean_integer = integer["std_mm"].mean(axis=0)
    assert np.all(mean_weighted < 0.1)
    assert np.mean(mean_integer) > 2 * np.mean(mean_weighted)
    assert np.all(weighted["error_mm"] < 0.25 * integer["error_mm"].mean())


def test_resting_marker_moves_to_the_asked_position():
    run = resting_marker(0.3, seed=1, position_mm=(200.0, -100.0, 250.0))
    np.testing.assert_allclose(run["truth"], [200.0, -100.0, 250.0])
    points = run["left"]["points"]
    np.testing.assert_allclose(np.nanmean(points, axis=0), [200.0, -100.0, 250.0], atol=0.2)


def test_jitter_statistics_on_an_analytic_case():
    points = np.array([[0, 0, 0], [2, 0, 0], [0, 4, 0], [2, 4, 0]], float)
    stats = jitter_statistics(points)
    np.testing.assert_allclose(stats["half_range_mm"], [1, 2, 0])
    np.testing.assert_allclose(stats["rms_3d_mm"], np.sqrt(5))
    np.testing.assert_array_equal(stats["distinct_values"], [2, 2, 1])
    with pytest.raises(ValueError, match="positions"):
        jitter_statistics(np.full((3, 3), np.nan))
