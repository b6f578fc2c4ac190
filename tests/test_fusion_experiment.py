"""The fusion experiment's metrics (vreelab.experiments.fusion) on analytic cases."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest

from vreelab.conventions import LIMBS, ORIENTATION_STREAMS, POSITION_STREAMS
from vreelab.experiments import fusion
from vreelab.live import SentMessage
from vreelab.rotations import quat_from_rotvec, quat_multiply


def _path(t):
    """A smooth 3-D path (N, 3) mm: a hand's few-Hz sway of about 10 cm."""
    t = np.asarray(t, float)
    return np.stack([100 * np.sin(2 * np.pi * 0.7 * t), 50 * np.cos(2 * np.pi * 1.3 * t), 20 * t], axis=1)


@pytest.mark.parametrize("lag_s", [0.03, -0.01, 0.0])
def test_fit_lag_recovers_a_known_delay(lag_s):
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 5.0, 1 / 60)
    xyz = _path(t - lag_s) + np.array([3.0, -2.0, 1.0]) + rng.normal(0, 0.5, (len(t), 3))
    assert fusion.fit_lag_s(t, xyz, _path) == pytest.approx(lag_s, abs=5e-4)


def test_one_lag_fits_parts_with_their_own_offsets_and_says_how_well():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 3.0, 1 / 200)

    def other(s):
        return 2.0 * _path(s + 1.0)

    parts = [(t, _path(t - 0.02) + np.array([50.0, 0.0, 0.0]) + rng.normal(0, 0.3, (len(t), 3)), _path),
             (t, other(t - 0.02) - np.array([0.0, 80.0, 5.0]) + rng.normal(0, 0.3, (len(t), 3)), other)]
    lag, std = fusion.fit_lag(parts)
    assert 0 < std < 1e-3
    assert abs(lag - 0.02) < 4 * std


def test_a_constant_offset_at_rest_does_not_bias_the_lag_of_a_reach():
    t = np.arange(0.0, 4.0, 1 / 60)

    def reach(s):  # rests, reaches 300 mm in 0.6 s (a smooth step), rests
        u = np.clip((np.asarray(s, float) - 1.5) / 0.6, 0.0, 1.0)
        return np.stack([300.0 * (3 * u ** 2 - 2 * u ** 3), 0 * u, 0 * u], axis=1)

    offset = np.array([2.0, 0.0, 0.0])
    assert fusion.fit_lag_s(t, reach(t - 0.015) + offset, reach) == pytest.approx(0.015, abs=1e-4)


def test_fit_lag_of_a_resting_truth_is_undetermined():
    t = np.arange(0.0, 2.0, 0.01)
    assert math.isnan(fusion.fit_lag_s(t, np.zeros((len(t), 3)), lambda s: np.zeros((len(s), 3))))
    assert math.isnan(fusion.fit_lag_s(t[:5], _path(t[:5]), _path))


def test_a_stream_with_a_hole_has_no_position_in_it():
    t = np.arange(0.0, 3.0, 1 / 60)
    t = t[(t < 1.0) | (t >= 1.5)]
    figures = fusion.gap_figures(t, np.ones(len(t)), 1.0, 1.5, 60.0)
    assert figures["messages"] == 0 and figures["coverage"] == 0.0
    assert math.isnan(figures["end_error_mm"]) and math.isnan(figures["max_error_mm"])


def test_a_stream_coasting_into_a_gap_covers_part_of_it():
    t = np.arange(0.0, 3.0, 0.01)
    t = t[(t < 1.1 - 1e-9) | (t >= 1.5)]  # coasts 0.1 s into the gap [1.0, 1.5)
    error = np.where(t >= 1.0, 10.0 * (t - 1.0), 0.5)
    figures = fusion.gap_figures(t, error, 1.0, 1.5, 100.0)
    assert figures["messages"] == 10 and figures["coverage"] == pytest.approx(0.2)
    assert math.isnan(figures["end_error_mm"])  # nothing at the gap's end
    assert figures["max_error_mm"] == pytest.approx(0.9)


def test_a_stream_through_a_gap_gives_its_end_and_largest_error():
    t = np.arange(0.0, 3.0, 0.005)
    error = np.where((t >= 1.0) & (t < 1.5), 40.0 * (t - 1.0), 1.0)  # grows to 20 mm at the end
    figures = fusion.gap_figures(t, error, 1.0, 1.5, 200.0)
    assert figures["coverage"] == pytest.approx(1.0)
    assert figures["end_error_mm"] == pytest.approx(40.0 * (1.495 - 1.0))
    assert figures["max_error_mm"] == pytest.approx(40.0 * (1.495 - 1.0))
    with pytest.raises(ValueError, match="t0, t1, rate_hz"):
        fusion.coverage_fraction(t, 1.5, 1.0, 200.0)


def test_the_largest_step_finds_a_snap():
    t = np.arange(0.0, 3.0, 0.005)
    e = np.zeros((len(t), 3))
    e[t >= 2.0] = [0.0, 3.0, 4.0]  # a 5 mm snap at 2 s
    assert fusion.largest_step_mm(t, e, 1.9, 2.3) == pytest.approx(5.0)
    assert fusion.largest_step_mm(t, e, 2.1, 2.3) == pytest.approx(0.0)
    assert math.isnan(fusion.largest_step_mm(t, e, 5.0, 6.0))


def test_recovery_is_the_last_time_above_the_threshold_after_the_gap():
    t = np.arange(0.0, 3.0, 0.005)
    error = np.where((t >= 1.0) & (t < 1.8), 20.0, 1.0)  # 0.3 s more after a gap ending at 1.5 s
    assert fusion.recovery_time_s(t, error, 1.5) == pytest.approx(0.295)
    assert fusion.recovery_time_s(t, np.ones(len(t)), 1.5) == 0.0
    assert math.isnan(fusion.recovery_time_s(t[t < 1.0], np.ones(int((t < 1.0).sum())), 1.5))


def test_angle_of_a_known_rotation():
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    turned = quat_multiply(quat_from_rotvec([0.0, 0.0, math.radians(10.0)]), q)
    np.testing.assert_allclose(fusion.angle_deg(turned, q), 10.0, atol=1e-6)


# --- a synthetic climb and run ------------------------------------------------------------------

ENU_TO_WORLD = quat_from_rotvec([-math.pi / 2, 0.0, 0.0])


class _Climb:
    """Truth of four limbs: limb k rests except while it reaches, at 400 mm/s, in ``moves[k]``."""

    seconds = 14.0
    params = SimpleNamespace(camera=SimpleNamespace(frame_period_s=1 / 30))
    enu_to_world = ENU_TO_WORLD
    imu_clock_offsets_s = np.array([0.01, -0.02, 0.0, 0.005])
    imu_lever_arms_mm = np.array([[10.0, 0.0, 5.0]] * 4)

    def __init__(self, moves, dead=()):
        self.moves, self.dead = moves, dead

    def marker_positions(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((len(t), 4, 3))
        for k, (t0, t1) in enumerate(self.moves):
            out[:, k, 0] = 400.0 * np.clip(t - t0, 0.0, t1 - t0) + 1000.0 * k
        return out

    def marker_views(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        views = np.full((len(t), 4), 4)
        for k, t0, t1 in self.dead:
            views[(t >= t0) & (t < t1), k] = 0
        return views

    def orientations(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        angle = 0.5 * t
        q = np.stack([np.cos(angle / 2), 0 * t, 0 * t, np.sin(angle / 2)], axis=1)
        return np.repeat(q[:, None, :], 4, axis=1)


MOVES = [(6.0, 7.2), (8.0, 9.0), (10.0, 11.5), (20.0, 21.0)]


def test_gaps_are_placed_on_moving_limbs_apart():
    climb = _Climb(MOVES)
    gaps = fusion.plan_gaps(climb, (0.2, 0.5, 1.0), start_s=6.0, end_s=13.8)
    assert sorted(g.length_s for g in gaps) == pytest.approx([0.2, 0.5, 1.0])
    for gap in gaps:
        t0, t1 = MOVES[LIMBS.index(gap.limb)]
        assert t0 - 1e-9 <= gap.t0 and gap.t1 <= t1 + 1e-9  # the limb moves all through its gap
    for a, b in itertools.pairwise(gaps):
        assert b.limb != a.limb or b.t0 >= a.t1 + fusion.RECOVERY_S
    assert fusion.dark_windows(gaps)[gaps[0].limb] == [(gaps[0].t0, gaps[0].t1)]


def test_gaps_avoid_the_dead_zone_and_say_when_they_do_not_fit():
    climb = _Climb(MOVES, dead=[(0, 5.8, 6.6)])  # the first limb unseen as its reach starts
    gaps = fusion.plan_gaps(climb, (0.5,), per_length=2, start_s=6.0, end_s=13.8)
    for gap in gaps:
        guard = np.r_[np.arange(gap.t0 - fusion.GUARD_S, gap.t0, 0.01), np.arange(gap.t1, gap.t1 + 0.3, 0.01)]
        assert np.all(climb.marker_views(guard)[:, LIMBS.index(gap.limb)] >= 2)
    assert any(g.limb == LIMBS[0] for g in gaps)  # later in its reach
    with pytest.raises(ValueError, match="no window"):
        fusion.plan_gaps(climb, (0.5,), per_length=5, start_s=6.0, end_s=13.8)


def _messages(stream, t, sent, fields):
    return [SentMessage(stream, float(a), float(b), f) for a, b, f in zip(t, sent, fields, strict=True)]


def _synthetic_run():
    """Optical: exact positions at 60 Hz sent 40 ms late, nothing in the gap. Fused: 200 Hz sent at
    once, 1 ms behind the truth, an error growing 30 mm/s through the gap and snapping back by
    2 mm; orientations 2 deg off (fused, world) and exact (quat, ENU, on the tracker's clock)."""
    climb = _Climb(MOVES)
    gap = fusion.Gap(LIMBS[1], 8.2, 8.7)
    log, std = {}, {}
    turn = quat_from_rotvec([math.radians(2.0), 0.0, 0.0])
    for k, limb in enumerate(LIMBS):
        t = np.arange(0.02, 13.9, 1 / 60)
        if limb == gap.limb:
            t = t[(t < gap.t0) | (t >= gap.t1)]
        xyz = climb.marker_positions(t)[:, k]
        log[POSITION_STREAMS[limb]] = _messages(POSITION_STREAMS[limb], t, t + 0.04,
                                                [{"xyz": tuple(p), "flag": "M"} for p in xyz])
        t = np.arange(200, 2780) / 200  # 1 s to 13.9 s at 200 Hz, the gap's ends on samples
        xyz = climb.marker_positions(t - 0.001)[:, k]
        inside = (t >= gap.t0) & (t < gap.t1)
        if limb == gap.limb:
            xyz[inside, 1] += 30.0 * (t[inside] - gap.t0)
            after = (t >= gap.t1) & (t < gap.t1 + 0.1)
            xyz[after, 1] += 2.0
        world = quat_multiply(np.broadcast_to(ENU_TO_WORLD, (len(t), 4)), climb.orientations(t)[:, k])
        q = quat_multiply(np.broadcast_to(turn, (len(t), 4)), world)
        log[fusion.pose_stream(limb)] = _messages(fusion.pose_stream(limb), t, t,
                                                  [{"xyz": tuple(p), "q": tuple(r), "flag": "M"}
                                                   for p, r in zip(xyz, q, strict=True)])
        std[limb] = np.where(inside[:, None], 5.0 + 40 * (t[:, None] - gap.t0), 1.0) * np.ones((1, 3))
        t = np.arange(0.0, 13.9, 1 / 200)  # true instants; stamped on the tracker's clock
        stamps = t - climb.imu_clock_offsets_s[k]
        log[ORIENTATION_STREAMS[limb]] = _messages(ORIENTATION_STREAMS[limb], stamps, stamps,
                                                   [{"q": tuple(r)} for r in climb.orientations(t)[:, k]])
    alignment = {limb: {"enu_to_board": list(quat_multiply(quat_from_rotvec([0.0, math.radians(0.5), 0.0]),
                                                           ENU_TO_WORLD)),
                        "clock_offset_s": climb.imu_clock_offsets_s[k] + 0.001,
                        "lever_arm_mm": [10.0, 0.0, 8.0], "lever_arm_determined": True,
                        "rotation_std_deg": 0.1} for k, limb in enumerate(LIMBS)}
    refined = {limb: {"enu_to_world": list(quat_multiply(quat_from_rotvec([math.radians(0.2), 0.0, 0.0]),
                                                         ENU_TO_WORLD)),
                      "clock_offset_s": climb.imu_clock_offsets_s[k] - 0.0005,
                      "lever_arm_mm": alignment[limb]["lever_arm_mm"], "tilt_std_deg": 0.1 + k}
               for k, limb in enumerate(LIMBS)}
    details = {"log": log, "truth": climb, "truth_offset_s": 0.0,
               "fusion": {"alignment": alignment, "refined": refined, "position_std_mm": std, "skipped": {}}}
    grid = np.arange(0.0, 14.0, fusion.VIEW_STEP_S)
    return fusion.FusionRun(1, 13.9, 200.0, [gap], {}, details, climb, 0.0, 2.0, 13.7,
                            (grid, climb.marker_views(grid)))


def test_tables_of_a_synthetic_run_give_its_known_figures():
    tables = fusion.all_tables([_synthetic_run()])
    rates = tables["rates"].set_index(["limb", "kind"])
    assert rates.loc[(LIMBS[0], "fused"), "rate_hz"] == pytest.approx(200.0, abs=1 / 11.7)
    assert rates.loc[(LIMBS[0], "optical"), "rate_hz"] == pytest.approx(60.0, abs=1 / 11.7)
    latency = tables["latency"].set_index(["limb", "kind"])
    for limb in (LIMBS[0], LIMBS[2]):  # the second moves 0.2 s out of its gap, the fourth never
        assert latency.loc[(limb, "optical"), "send_p50_ms"] == pytest.approx(40.0)
        assert latency.loc[(limb, "optical"), "lag_ms"] == pytest.approx(0.0, abs=1e-3)
        assert latency.loc[(limb, "optical"), "motion_to_output_ms"] == pytest.approx(40.0, abs=1e-3)
        assert latency.loc[(limb, "fused"), "motion_to_output_ms"] == pytest.approx(1.0, abs=1e-3)
    assert math.isnan(latency.loc[(LIMBS[3], "fused"), "lag_ms"])
    assert math.isnan(latency.loc[(LIMBS[1], "optical"), "lag_ms"])  # less than MIN_MOVING_S moving
    assert latency.loc[("all", "optical"), "motion_to_output_ms"] == pytest.approx(40.0, abs=1e-3)
    assert latency.loc[("all", "fused"), "motion_to_output_ms"] == pytest.approx(1.0, abs=1e-3)
    gaps = tables["gaps"].set_index("kind")
    assert gaps.loc["optical", "coverage"] == 0.0 and math.isnan(gaps.loc["optical", "max_error_mm"])
    assert gaps.loc["fused", "coverage"] == pytest.approx(1.0)
    assert gaps.loc["fused", "predicted_fraction"] == 0.0
    assert math.isnan(gaps.loc["optical", "predicted_fraction"])  # no message: no share
    assert gaps.loc["fused", "end_error_mm"] == pytest.approx(30.0 * 0.495, abs=0.01)
    assert gaps.loc["fused", "jump_mm"] == pytest.approx(30.0 * 0.495 - 2.0, abs=0.01)
    assert gaps.loc["fused", "std_end_mm"] == pytest.approx(math.sqrt(3) * (5.0 + 40 * 0.495), abs=0.01)
    assert gaps.loc["fused", "speed_mm_s"] == pytest.approx(400.0, rel=1e-6)
    assert gaps.loc["fused", "recovery_s"] == 0.0 and gaps.loc["optical", "recovery_s"] == 0.0
    assert gaps.loc["fused", "error_over_std"] == pytest.approx(
        gaps.loc["fused", "end_error_mm"] / gaps.loc["fused", "std_end_mm"])
    tracking = tables["tracking"].set_index(["limb", "kind"])
    assert tracking.loc[(LIMBS[1], "optical"), "rms_mm"] == pytest.approx(0.0, abs=1e-9)
    assert tracking.loc[(LIMBS[1], "fused"), "max_mm"] <= 0.4 + 1e-9  # 1 ms at 400 mm/s; gap left out
    assert tracking.loc[(LIMBS[1], "fused"), "step_max_mm"] <= 0.4 + 1e-9  # the reach's start and end
    orientation = tables["orientation"].set_index(["limb", "kind"])
    assert orientation.loc[(LIMBS[0], "fused"), "rms_deg"] == pytest.approx(2.0, abs=1e-6)
    assert orientation.loc[(LIMBS[0], "quat"), "rms_deg"] == pytest.approx(0.0, abs=1e-5)
    alignment = tables["alignment"].set_index("limb")
    np.testing.assert_allclose(alignment["rotation_error_deg"], 0.5, atol=1e-6)
    # The alignment's error is a turn of 0.5 degrees about the world's y, its up: all heading.
    np.testing.assert_allclose(alignment["tilt_error_deg"], 0.0, atol=1e-6)
    np.testing.assert_allclose(alignment["heading_error_deg"], 0.5, atol=1e-6)
    np.testing.assert_allclose(orientation.loc[(slice(None), "quat"), "heading_mean_deg"], 0.0, atol=1e-5)
    np.testing.assert_allclose(alignment["clock_offset_error_ms"], 1.0, atol=1e-9)
    np.testing.assert_allclose(alignment["lever_arm_error_mm"], 3.0, atol=1e-9)
    np.testing.assert_allclose(alignment["refined_rotation_error_deg"], 0.2, atol=1e-6)
    np.testing.assert_allclose(alignment["refined_clock_offset_error_ms"], -0.5, atol=1e-9)
    np.testing.assert_allclose(alignment["refined_lever_arm_error_mm"], 3.0, atol=1e-9)
    curves = tables["gap_curves"]
    fused = curves[curves["kind"] == "fused"]
    assert fused["since_start_s"].min() >= -fusion.CURVE_BEFORE_S
    assert fused["error_mm"].max() == pytest.approx(30.0 * 0.495, abs=0.05)
    summary = fusion.figures(tables)
    assert summary["fused_gap_max_mm"] == pytest.approx(30.0 * 0.495, abs=0.01)
    assert summary["optical_gap_coverage"] == 0.0 and math.isnan(summary["optical_gap_max_mm"])
    assert summary["rotation_error_deg"] == pytest.approx(0.5, abs=1e-6)
    assert summary["tilt_error_deg"] == pytest.approx(0.0, abs=1e-6)
    # The Quat: stream is exact here: all of the heading error is the alignment's own.
    assert summary["heading_beyond_quat_deg"] == pytest.approx(0.5, abs=1e-5)
    assert summary["refined_rotation_error_deg"] == pytest.approx(0.2, abs=1e-6)
    assert summary["refined_clock_offset_error_ms"] == pytest.approx(0.5, abs=1e-9)
    # A turn of 0.2 degrees about the world's x tilts its vertical (y) by as much.
    assert summary["refined_vertical_error_deg"] == pytest.approx(0.2, abs=1e-6)


def test_the_script_reports_the_synthetic_run_within_its_bounds(tmp_path, monkeypatch):
    from tests.scripts import load_script

    script = load_script("fusion")
    monkeypatch.setattr(script.fusion, "run_fusion", lambda seconds, seed, **kwargs: _synthetic_run())
    report = script.main(["--out", str(tmp_path), "--quick"])
    rows = {row["quantity"]: row for row in report.rows}
    gap = rows["fused 3-D error in 0.5 s optical gaps (largest in any gap)"]
    assert gap["vreelab"] == pytest.approx(30.0 * 0.495, abs=0.01) and gap["ok"]
    assert rows["fused pose rate while sending (slowest limb)"]["thesis_key"] == "vive_rate"
    # The synthetic fused stream snaps back in one step, against exact optical positions (no noise
    # at all): the jump's bound fails, as it is there to; the other bounded rows hold.
    jump = rows["largest jump when the marker is seen again / optical noise (RMS)"]
    assert jump["ok"] is False
    assert all(row["ok"] in (True, None) for row in report.rows if row is not jump)
    optical = rows["optical 3-D error in 0.5 s gaps where it reports one (largest; blank: none)"]
    assert math.isnan(optical["vreelab"])
    for name in report.files:
        assert (tmp_path / name).stat().st_size > 0


def test_a_short_live_run_with_a_dark_marker(monkeypatch):
    """The whole loop on a short simulated climb, the fusion aligning on 4 s instead of 8 (the run
    stays short): the dark marker's optical stream only predicts, the fused one goes on at 200 Hz."""
    import functools

    from vreelab.live import fusion as live_fusion
    from vreelab.live import system

    monkeypatch.setattr(live_fusion, "ALIGN_S", 4.0)
    monkeypatch.setattr(system, "FusionStage", functools.partial(live_fusion.FusionStage, align_s=4.0))
    run = fusion.run_fusion(7.0, seed=1, lengths=(0.5,))
    assert len(run.gaps) == 1 and run.gaps[0].t0 >= 4.0
    tables = fusion.all_tables([run])
    rates = tables["rates"]
    fused = rates[rates["kind"] == "fused"]
    np.testing.assert_allclose(fused["rate_hz"], 200.0, atol=1.5 / (run.end_s - run.start_s))
    gaps = tables["gaps"].set_index("kind")
    assert gaps.loc["optical", "predicted_fraction"] >= 0.9  # nothing measured while the LED is off
    assert gaps.loc["fused", "coverage"] == pytest.approx(1.0, abs=0.02)
    # Normal tracking leaves out the gap and its recovery (within the evaluated span) of that limb only.
    tracking = tables["tracking"].set_index(["limb", "kind"])
    gap = run.gaps[0]
    left_out = min(gap.t1 + fusion.RECOVERY_S, run.end_s) - max(gap.t0, run.start(gap.limb))
    normal = tracking.loc[(gap.limb, "fused"), "messages"]
    assert 0 < normal <= 200.0 * (run.end_s - run.start(gap.limb) - left_out) + 2
    assert tables["alignment"]["aligned"].all()
    # The goal for the clock offset, on the path fitted to the blobs (the optical filter's
    # outputs themselves lag a reach, which the fit took for an offset: 3-6 ms off on 8 s).
    assert (np.abs(tables["alignment"]["clock_offset_error_ms"]) < 2.0).all()
