"""The evaluation scripts run and write tables whose numbers agree with the references."""

import numpy as np
import pandas as pd
from scripts import load_script

from vreelab.conventions import LIMBS


def test_calibration_experiment_table(tmp_path):
    report = load_script("calibration").main(["--out", str(tmp_path)])
    table = report.tables["calibration"]
    written = pd.read_csv(tmp_path / "calibration.csv")
    assert list(written["quantity"]) == list(table["quantity"])
    assert (tmp_path / "calibration_reprojection_errors.png").stat().st_size > 10_000
    rows = table.set_index("quantity")
    fx = rows.loc["fx"]
    assert abs(fx["vreelab"] / fx["thesis_or_reference"] - 1) < 1e-3
    assert rows.loc["dropped at 0.5 px", "vreelab"] == "left02.jpg"
    assert rows.loc["dropped at 1 px (thesis rule)", "vreelab"] == "none"
    assert rows.loc["rms after dropping at 0.5 px", "vreelab"] < rows.loc["rms all views", "vreelab"]
    summary = {row["quantity"]: row for row in report.rows}
    assert summary["views above 1 px removed (of 13)"]["vreelab"] == 0
    assert summary["fx, difference from the reference"]["ok"]
    assert summary["principal point, distance from the reference"]["ok"]


def test_platform_experiment_table(tmp_path):
    report = load_script("rotating_platform").main(["--seconds", "2", "--seeds", "1", "--out", str(tmp_path)])
    table = report.tables["platform"]
    assert set(table["scene"]) == {"platform-horizontal", "platform-vertical"}
    written = pd.read_csv(tmp_path / "platform.csv")
    np.testing.assert_allclose(written["async_rms_mm"], table["async_rms_mm"])
    assert (tmp_path / "platform_fit.csv").exists()
    for name in ("platform_paths.png", "platform_unit_circles.png"):
        assert 10_000 < (tmp_path / name).stat().st_size < 150_000
    # ours beats the thesis' way on the same frames, and the pairing alone already costs most
    assert np.all(table["async_rms_mm"] < table["thesis_rms_mm"])
    assert np.all(table["async_rms_mm"] < table["paired_rms_mm"])
    assert np.all(table["async_rms_mm"] < 5.0)
    fits = report.tables["platform_fit"].set_index(["scene", "run"])
    assert np.all(np.abs(fits.xs("async", level="run")["radius error (mm)"]) < 2.0)
    bounded = [row for row in report.rows if row["bound"]]
    assert len(bounded) == 4 and all(row["ok"] for row in bounded)


def test_resting_jitter_table(tmp_path):
    report = load_script("resting_jitter").main(["--seconds", "3", "--positions", "2", "--position-seconds",
                                                 "0.5", "--noise", "1", "--noise-seconds", "0.5",
                                                 "--out", str(tmp_path)])
    for name in ("resting_jitter", "error_propagation", "noise_sensitivity", "resting_positions"):
        assert (tmp_path / f"{name}.csv").exists()
    assert 10_000 < (tmp_path / "jitter_histograms.png").stat().st_size < 150_000
    table = report.tables["resting_jitter"].set_index(["centroid", "rig"])
    # rounded centroids put every axis into a few values (thesis Fig. 6.3), sub-pixel ones do not
    assert max(table.loc[("rounded", "left"), "distinct values (x, y, z)"]) <= 3
    assert min(table.loc[("sub-pixel", "left"), "distinct values (x, y, z)"]) > 50
    assert table.loc[("sub-pixel", "left"), "3-D error vs truth (mm)"] < \
        table.loc[("rounded", "left"), "3-D error vs truth (mm)"]
    positions = report.tables["resting_positions"].set_index("centroid")
    assert positions.loc["integer", "max_distinct_values"] <= 6 and positions.loc["weighted",
                                                                                "max_distinct_values"] > 10
    rows = {row["quantity"]: row for row in report.rows}
    assert rows["3-D rms jitter, sub-pixel centroids (left rig)"]["thesis"] == "3-D ±0.8 mm"
    assert all(row["ok"] for row in report.rows if row["bound"])


def test_live_benchmark_counts_every_frame_set_and_stage():
    result = load_script("bench_live").tracker_section(seconds=0.5, seed=1)
    rows = {(r["tracker"], r["what"]): r for r in result["rows"]}
    stages = {"blobs", "correspondence", "allocation", "kalman"}
    for tracker in ("async", "paired"):
        assert {w for t, w in rows if t == tracker} == {"frame set"} | {f"stage {s}" for s in stages}
        for row in (r for (t, _), r in rows.items() if t == tracker):
            assert 0 < row["p50_ms"] <= row["p99_ms"]
            assert np.isclose(row["mean_of_period"] * result["period_ms"], row["mean_ms_per_set"])
    # every frame is detected once: per frame by the asynchronous tracker, per set by the paired one
    assert rows[("async", "stage blobs")]["calls"] == result["frames"]
    assert rows[("async", "frame set")]["calls"] == result["frames"] // 4
    assert rows[("paired", "stage blobs")]["calls"] == rows[("paired", "frame set")]["calls"] \
        == result["frame_sets"]
    # the sets' cost contains its stages'
    for tracker in ("async", "paired"):
        stage_sum = sum(rows[(tracker, f"stage {s}")]["mean_ms_per_set"] for s in stages)
        assert stage_sum <= rows[(tracker, "frame set")]["mean_ms_per_set"]


def test_live_benchmark_runs_the_whole_loop_both_ways():
    result = load_script("bench_live").loop_section(seconds=0.5, seed=2)
    summary = result["summary"].set_index("run")
    assert list(summary.index) == ["hand in its own process", "hand in the loop's thread"]
    assert ((summary.realtime_fraction >= 0) & (summary.realtime_fraction <= 1)).all()
    streams = result["streams"]
    assert set(streams.stream) >= {f"pos/{limb}" for limb in LIMBS} | {"hand/left", "hand/right"}
    # Every datagram a run sent reached its receiver.
    assert (streams.sent == streams.received).all() and (streams.lost == 0).all()
    assert {"optical", "orientation", "blobs", "kalman"} <= set(result["stages"].stage)


def test_fusion_benchmark_times_the_filter_on_the_same_samples_and_late_fixes_change_nothing():
    table = load_script("bench_fusion").filter_section(seconds=1.5, seed=2)
    assert list(table["samples"]) == [300] * 5  # 1.5 s at 200 Hz, every method the same samples
    assert table.loc[0, "ratio_to_complementary"] == 1.0
    np.testing.assert_allclose(table["core_share_4_trackers"], 4 * 200 / table["samples_per_s"])
    # The roll-back is exact: fixes 60 ms late end in the state of fixes on time.
    assert table.attrs["late_minus_on_time_mm"] < 1e-6
    # Blobs applied together (the live stage's batches) end where blobs applied one by one do.
    assert table.attrs["batched_minus_single_mm"] < 1e-6


def test_orientation_benchmark_measures_each_method_on_the_same_samples():
    table = load_script("bench_orientation").bench(seconds=2.0, repeats=1).set_index("method")
    assert {"complementary update_batch (float64)", "complementary update_batch (float32)",
            "complementary update per sample", "vqf updateBatch", "mahony update_batch"} == set(table.index)
    n = table.loc["vqf updateBatch", "samples"]
    assert n == 4 * 200  # the climber's four trackers, 2 s at 100 Hz
    assert table.loc["complementary update_batch (float64)", "samples"] == n
    assert 0 < table.loc["complementary update per sample", "samples"] < n
    assert table.loc["vqf updateBatch", "ratio_to_vqf"] == 1.0
    np.testing.assert_allclose(table["ratio_to_vqf"], table["samples_per_s"] / table.loc["vqf updateBatch",
                                                                                         "samples_per_s"])


def test_blob_benchmark_measures_the_adaptive_threshold_beside_the_fixed_one(capsys):
    figures = load_script("bench_blobs").run_timing(repeats=10)
    out = capsys.readouterr().out
    # Both thresholds timed in the same run; the figure is their ratio (not checked: wall clock).
    assert {"detect_blobs, full frame", "detect_blobs, full frame, adaptive threshold",
            "detect_blobs, full frame, mask, adaptive"} <= set(figures["median_s"])
    assert np.isfinite(figures["ratios"]["adaptive / fixed"]) and figures["ratios"]["adaptive / fixed"] > 0
    assert "adaptive / fixed threshold" in out and "peak test 229.5 DN" in out


def test_handpose_bench_puts_both_backends_side_by_side(capsys):
    bench = load_script("bench_handpose")
    result = bench.main(["--backends-only", "--windows-per-case", "2", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "learned / colour" in out
    photos = result["photos"].set_index("method")
    assert list(photos.index) == ["colour", "learned"] and set(photos["photos"]) == {12}
    # The shipped photos: every open hand above every fist with both backends, no window without a hand.
    assert np.all(photos["auc"] == 1.0) and np.all(photos["no_hand"] == 0)
    simulated = result["simulated"]
    assert set(simulated["method"]) == {"colour", "learned"} and simulated["auc"].between(0, 1).all()
    assert set(result["ratio"]) == {"photos", "simulated"} and all(r > 0 for r in result["ratio"].values())


def test_output_bench_writes_the_toolkits_own_outputs(tmp_path):
    import cv2

    from vreelab.camera import load_cameras
    from vreelab.outputs import write_file

    payloads = list(load_script("bench_outputs").payloads().values())
    for name, data in zip(("cams.json", "mask.png", "q.npy"), payloads, strict=True):
        write_file(tmp_path / name, data)
        assert (tmp_path / name).read_bytes() == data
    assert len(load_cameras(tmp_path / "cams.json")) == 4
    assert cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_UNCHANGED).shape == (1080, 1920)
    assert np.load(tmp_path / "q.npy").shape == (360_000, 4)
