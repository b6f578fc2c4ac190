import json
import math
from dataclasses import replace

import numpy as np
import pytest

from vreelab.inertial import (
    SKIP_REASONS,
    ComplementaryFilter,
    ComplementaryParameters,
    MahonyFilter,
    MahonyParameters,
)
from vreelab.metrics import orientation_errors, rest_jitter
from vreelab.rotations import orientation_from_vectors, quat_conjugate, quat_from_rotvec, quat_rotate
from vreelab.sim.imu import MagneticDisturbance, earth_field, imu_scene
from vreelab.sim.params import ImuModel


def rms_deg(q, truth):
    return float(np.degrees(np.sqrt(np.mean(orientation_errors(q, truth)[0] ** 2))))


def test_the_first_sample_starts_the_filter_exactly():
    truth = quat_from_rotvec([0.4, -0.3, 2.0])
    acc = quat_rotate(quat_conjugate(truth), [0, 0, 9.81])
    mag = quat_rotate(quat_conjugate(truth), earth_field())
    np.testing.assert_allclose(ComplementaryFilter().update([0, 0, 0], acc, mag, 0.01), truth, atol=1e-12)


def test_float32_start_agrees_with_the_reference_start():
    rng = np.random.default_rng(1)
    for i in range(200):
        acc, mag = rng.normal(size=3) * 9.8, rng.normal(size=3) * 40
        if i % 10 == 0:
            mag = acc * 3.0  # field along gravity: no heading, an arbitrary but proper one
        for m in (mag, None):
            first = ComplementaryFilter(dtype="float32").update([0, 0, 0], acc, m, 0.01)
            np.testing.assert_allclose(first, orientation_from_vectors(acc, m), atol=1e-5)


def test_bias_learned_at_rest_and_rest_jitter_small():
    model = replace(ImuModel(), acc_bias_m_s2=0.0)  # an accelerometer offset tilts any filter's estimate
    rec = imu_scene("resting-tracker", 30.0, model, seed=3)[0]
    filt = ComplementaryFilter()
    q = filt.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    np.testing.assert_allclose(filt.bias, rec.gyr_bias[-1], atol=math.radians(0.05))
    assert filt.at_rest
    late = slice(len(q) // 2, None)
    assert rms_deg(q[late], rec.truth[late]) < 0.3
    assert np.all(np.degrees(rest_jitter(q[late])) < 0.1)
    # The thesis' filter (no bias estimate, Ki = 0) drifts with the bias of up to 3 deg/s.
    mahony = MahonyFilter(MahonyParameters(start="first-sample"))
    mahony = mahony.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    assert rms_deg(mahony[late], rec.truth[late]) > 5 * rms_deg(q[late], rec.truth[late])


def test_rotating_tracker_and_bias_in_motion():
    rec = imu_scene("rotating-tracker", 60.0, seed=1, still_s=0.0)[0]  # no rest: bias only from motion
    filt = ComplementaryFilter()
    filt.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    # The vertical bias (about the turning axis) is observable only through the magnetometer.
    assert abs(filt.bias[2] - rec.gyr_bias[-1, 2]) < 0.3 * abs(rec.gyr_bias[-1, 2])
    rested = imu_scene("rotating-tracker", 30.0, seed=1, still_s=5.0)[0]
    q = ComplementaryFilter().update_batch(rested.gyr, rested.acc, rested.mag, rested.dt)
    assert rms_deg(q[len(q) // 2:], rested.truth[len(q) // 2:]) < 1.5


def test_magnetic_disturbance_is_rejected():
    disturbance = MagneticDisturbance(12.0, 8.0, (25.0, 0.0, 10.0))
    rec = imu_scene("rotating-tracker", 30.0, seed=2, disturbances=(disturbance,))[0]
    during = slice(int(12.5 * 75), 21 * 75)
    filt = ComplementaryFilter()
    q = filt.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    off = replace(ComplementaryParameters(), mag_norm_tolerance=10.0, mag_dip_tolerance_rad=10.0)
    q_off = ComplementaryFilter(off).update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    assert filt.skipped["mag_disturbed"] > 7.5 * 75
    assert rms_deg(q[during], rec.truth[during]) < 1.5
    assert rms_deg(q_off[during], rec.truth[during]) > 2 * rms_deg(q[during], rec.truth[during])


def test_taps_enter_the_low_pass_and_average_out():
    """Every accelerometer sample is used, however large (no shock threshold): taps of about 6 g
    (a push and the stop that ends it, so that the tracker comes back to rest) move the estimate
    by little, because the inertial-frame low-pass averages them out."""
    rec = imu_scene("resting-tracker", 20.0, seed=4)[0]
    acc = rec.acc.copy()
    hits = np.arange(10 * 75, 15 * 75, 40)
    acc[hits] += [60.0, 0.0, 0.0]  # taps of about 6 g sideways ...
    acc[hits + 1] -= [60.0, 0.0, 0.0]  # ... and their stops
    filt = ComplementaryFilter()
    q = filt.update_batch(rec.gyr, acc, rec.mag, rec.dt)
    clean = ComplementaryFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    assert filt.skipped == ComplementaryFilter().skipped  # nothing left out
    late = slice(10 * 75, None)
    effect = np.degrees(orientation_errors(q[late], clean[late])[0])
    assert 0.005 < effect.max() < 0.3


def test_real_sample_times():
    rec = imu_scene("rotating-tracker", 30.0, seed=5)[0]
    rng = np.random.default_rng(5)
    keep = np.sort(rng.choice(len(rec.t), size=len(rec.t) * 2 // 3, replace=False))  # irregular drops
    t = rec.t[keep]
    dt = np.diff(t, prepend=t[0] - 1 / 75)
    truth = rec.truth[keep]
    q = ComplementaryFilter().update_batch(rec.gyr[keep], rec.acc[keep], rec.mag[keep], dt)
    q_nominal = ComplementaryFilter().update_batch(rec.gyr[keep], rec.acc[keep], rec.mag[keep], 1 / 75)
    late = slice(len(t) // 2, None)
    assert rms_deg(q[late], truth[late]) < 1.5
    assert rms_deg(q_nominal[late], truth[late]) > 5.0


def test_bad_samples_are_skipped_and_counted():
    rec = imu_scene("rotating-tracker", 30.0, seed=6)[0]
    gyr, acc, mag, dt = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy(), rec.dt.copy()
    gyr[100, 1] = np.nan
    gyr[101] = [40.0, 0, 0]  # beyond the gyroscope's +-2000 dps
    acc[200, 0] = np.inf
    acc[201, 2] = 100.0  # beyond +-8 g
    mag[300] = np.nan
    mag[301, 0] = 1300.0  # beyond +-1200 uT
    dt[400] = 0.0  # a repeated timestamp
    dt[401] = -0.01
    dt[500] = 2.0  # a gap in time
    filt = ComplementaryFilter()
    q = filt.update_batch(gyr, acc, mag, dt)
    expected = {"gyr_invalid": 1, "gyr_saturated": 1, "acc_invalid": 1, "acc_saturated": 1, "mag_invalid": 1,
                "mag_saturated": 1, "dt_invalid": 2, "dt_jump": 1}
    assert {k: v for k, v in filt.skipped.items() if k in expected} == expected
    assert set(filt.skipped) == set(SKIP_REASONS)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    assert np.all(np.isfinite(q))
    # Skipped steps lose a little rotation; the corrections bring it back.
    late = slice(len(q) * 3 // 4, None)
    assert rms_deg(q[late], rec.truth[late]) < 1.5
    # All magnetometer samples bad (e.g. a non-finite calibration applied): 6-D, still unit quaternions.
    f6 = ComplementaryFilter()
    q6 = f6.update_batch(rec.gyr, rec.acc, np.full_like(mag, np.nan), rec.dt)
    assert f6.skipped["mag_invalid"] == len(q6)
    np.testing.assert_allclose(np.linalg.norm(q6, axis=1), 1.0, atol=1e-9)


def test_float32_arithmetic_follows_float64():
    rec = imu_scene("climber", 12.0, seed=7)[0]
    f32 = ComplementaryFilter(dtype="float32")
    q32 = f32.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    q64 = ComplementaryFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    assert f32._s.dtype == np.float32
    assert np.max(np.abs(q32 - q64)) < 1e-3


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="tau_acc_s"):
        ComplementaryParameters(tau_acc_s=-1.0)
    with pytest.raises(ValueError, match="dtype"):
        ComplementaryFilter(dtype="float16")
    with pytest.raises(ValueError, match="acc"):
        ComplementaryFilter().update_batch(np.zeros((3, 3)), np.zeros((2, 3)), None, 0.01)


def test_broad_goals_on_the_shipped_trials():
    """The goals on the real recordings: at most 1.25 x VQF's error on every trial and on
    average, rest jitter per axis no larger than VQF's (mean over the trials' rest segments)."""
    from vreelab.datasets import BROAD_TRIALS, load_broad_trial
    from vreelab.experiments import broad_table

    table = broad_table([load_broad_trial(name) for name in BROAD_TRIALS], methods=("complementary", "vqf"))
    filt = table[table["method"] == "complementary"].set_index("trial")
    vqf = table[table["method"] == "vqf"].set_index("trial")
    assert len(filt) == len(BROAD_TRIALS) + 1
    assert np.all(filt["ratio_to_vqf"] <= 1.25), filt["ratio_to_vqf"]
    # VQF's own figures on these trials, as published for the benchmark (about 2-4 deg).
    assert 1.5 < vqf.loc["mean", "total_deg"] < 4.5
    for axis in "xyz":
        assert filt.loc["mean", f"jitter_{axis}_deg"] <= vqf.loc["mean", f"jitter_{axis}_deg"]
    # Not slower to follow motion out of rest, and as accurate at rest.
    assert filt.loc["mean", "onset_deg"] <= vqf.loc["mean", "onset_deg"]
    assert filt.loc["mean", "rest_error_deg"] <= vqf.loc["mean", "rest_error_deg"]


def test_broad_trial_loader_checks_its_input(tmp_path):
    from vreelab.datasets import load_broad_trial

    trial = load_broad_trial("01_undisturbed_slow_rotation_A")
    assert trial["gyr"].shape == trial["acc"].shape == trial["mag"].shape
    assert len(trial["truth"]) == len(trial["truth_index"]) == -(-len(trial["gyr"]) // 4)
    assert abs(trial["rate_hz"] - 285.714) < 1e-2
    with pytest.raises(ValueError, match="not found"):
        load_broad_trial(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, gyr=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not a BROAD trial"):
        load_broad_trial(bad)


@pytest.mark.parametrize("dtype, tiny", [("float64", 1e-200), ("float32", 1e-30)])
def test_tiny_samples_are_invalid_not_a_division_by_zero(dtype, tiny):
    rec = imu_scene("rotating-tracker", 30.0, seed=6)[0]
    gyr, acc, mag, dt = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy(), rec.dt.copy()
    acc[0] = tiny  # no usable start sample: the filter waits
    acc[[300, 301, 900]] = tiny
    mag[[400, 1200]] = -tiny
    filt = ComplementaryFilter(dtype=dtype)
    with np.errstate(divide="raise", invalid="raise", over="raise"):  # no division by zero or NaN
        q = filt.update_batch(gyr, acc, mag, dt)
    assert filt.skipped["acc_invalid"] == 4 and filt.skipped["mag_invalid"] == 2
    assert filt.skipped["q_nonfinite"] == 0
    np.testing.assert_array_equal(q[0], [1.0, 0.0, 0.0, 0.0])  # not started yet
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    late = slice(len(q) * 3 // 4, None)
    assert rms_deg(q[late], rec.truth[late]) < 1.5


@pytest.mark.parametrize("dtype, huge", [("float64", 1.5e308), ("float32", 3e38)])
def test_a_reading_far_beyond_the_range_is_clipped(dtype, huge):
    """A reading far beyond twice the full scale (a fault) counts as saturated and enters the
    filter clipped there, exactly as the clipped value would; the filter goes on."""
    rec = imu_scene("rotating-tracker", 20.0, seed=6)[0]
    params = ComplementaryParameters()
    filt, clipped = ComplementaryFilter(dtype=dtype), ComplementaryFilter(dtype=dtype)
    for f in (filt, clipped):
        f.update_batch(rec.gyr[:100], rec.acc[:100], rec.mag[:100], rec.dt[:100])
    limit = params.acc_range_m_s2 * params.range_margin
    q = filt.update(rec.gyr[100], [huge, huge, -huge], rec.mag[100], rec.dt[100])
    np.testing.assert_array_equal(q, clipped.update(rec.gyr[100], [limit, limit, -limit], rec.mag[100],
                                                    rec.dt[100]))
    assert filt.state() == clipped.state()
    assert filt.skipped["acc_saturated"] == 1 and filt.skipped["q_nonfinite"] == 0
    q = filt.update_batch(rec.gyr[101:], rec.acc[101:], rec.mag[101:], rec.dt[101:])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    assert rms_deg(q[-100:], rec.truth[-100:]) < 3.0


def faulty_recording(seed=8):
    """A hard-translation recording with gaps, NaNs, saturated axes, bad steps and a magnetic
    disturbance: every path of the step."""
    model = replace(ImuModel(rate_hz=100.0), acc_range_m_s2=8.0 * 9.80665)
    disturbance = MagneticDisturbance(14.0, 5.0, (30.0, 0.0, 10.0))
    rec = imu_scene("shaking", 30.0, model, seed=seed, disturbances=(disturbance,))[0]
    rng = np.random.default_rng(seed)
    gyr, acc, mag, dt = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy(), rec.dt.copy()
    n = len(dt)
    for array, value in ((gyr, np.nan), (acc, np.inf), (mag, np.nan), (gyr, 40.0), (mag, 1300.0), (acc, 0.0)):
        rows = rng.choice(np.arange(5, n), 5, replace=False)
        array[rows, rng.integers(0, 3, 5)] = value
    dt[rng.choice(np.arange(5, n), 6, replace=False)] = [0.0, -0.01, np.nan, 0.5, 2.0, 1e-9]
    acc[:3] = np.nan  # the start waits for a usable accelerometer
    return rec, gyr, acc, mag, dt


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("six_d", [False, True])
def test_batch_is_the_per_sample_path_exactly(dtype, six_d):
    _, gyr, acc, mag, dt = faulty_recording()
    mag = None if six_d else mag
    batch = ComplementaryFilter(dtype=dtype)
    q_batch = batch.update_batch(gyr, acc, mag, dt)
    single = ComplementaryFilter(dtype=dtype)
    q_single = np.array([single.update(gyr[i], acc[i], None if mag is None else mag[i], dt[i])
                         for i in range(len(dt))])
    np.testing.assert_array_equal(q_batch, q_single)
    assert batch.state() == single.state()
    skipped = batch.skipped
    assert skipped["acc_saturated"] > 0 and skipped["gyr_saturated"] > 0 and skipped["dt_invalid"] == 3
    assert skipped["mag_disturbed"] > 0 or six_d
    # a batch cut in two continues exactly
    cut = len(dt) // 3
    parts = ComplementaryFilter(dtype=dtype)
    first = parts.update_batch(gyr[:cut], acc[:cut], None if mag is None else mag[:cut], dt[:cut])
    second = parts.update_batch(gyr[cut:], acc[cut:], None if mag is None else mag[cut:], dt[cut:])
    np.testing.assert_array_equal(np.concatenate([first, second]), q_batch)


def test_hard_translations_match_vqf_and_beat_leaving_large_samples_out():
    """The simulated hard translations (shaking beyond the +-8 g range, with and without pauses; a
    sensor with +-16 g): our error at most 1.25 x VQF's on each scene's mean and never above 2 x
    on one recording; leaving out the samples far from 1 g or with a clipped axis (as a shock
    threshold of 4 g and a saturated-means-invalid rule do) tilts the estimate several times as much."""
    from vreelab.experiments.orientation import LEFT_OUT_METHOD, hard_translation_study

    scenes = ("shaking", "shaking-continuous")
    table, summary = hard_translation_study(seconds=30.0, seeds=(1,), scenes=scenes,
                                            methods=("complementary", "vqf"), left_out=True)
    ours = summary[summary["method"] == "complementary"].set_index("scene")
    assert set(ours.index) == {*scenes, "all"}
    assert np.all(ours["ratio_of_means"] <= 1.25), ours
    assert table[table["method"] == "complementary"]["ratio_to_vqf"].max() <= 2.0
    assert table["clipped_percent"].max() > 1.0  # the class reaches beyond the sensor's range
    # The former rule on the same recordings: the large samples left out (given as invalid).
    left_out = table[table["method"] == LEFT_OUT_METHOD]["total_deg"].to_numpy()
    kept = table[table["method"] == "complementary"]["total_deg"].to_numpy()
    assert np.mean(left_out) > 3.0 * np.mean(kept), (left_out, kept)


def test_a_larger_range_than_assumed_is_used_as_reported():
    """A sensor with +-16 g read by a filter that assumes +-8 g: the samples beyond 8 g are counted
    but used as they are, exactly as by a filter told the true range."""
    model = replace(ImuModel(rate_hz=200.0), acc_range_m_s2=16.0 * 9.80665)
    rec = imu_scene("shaking-continuous", 20.0, model, seed=2)[0]
    assumed = ComplementaryFilter()
    told = ComplementaryFilter(replace(ComplementaryParameters(), acc_range_m_s2=16.0 * 9.80665))
    q = assumed.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    np.testing.assert_array_equal(q, told.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt))
    beyond = np.any(np.abs(rec.acc) >= 8.0 * 9.80665, axis=1).sum()
    assert assumed.skipped["acc_saturated"] == beyond > 0
    assert told.skipped["acc_saturated"] == 0


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_saved_state_continues_exactly(dtype):
    """Save after a rest, a disturbance and motion; a fresh filter restored from the state (through
    JSON) continues exactly as the uninterrupted filter does."""
    disturbance = MagneticDisturbance(6.0, 3.0, (25.0, 0.0, 10.0))
    rec = imu_scene("rotating-tracker", 14.0, seed=2, disturbances=(disturbance,))[0]
    cut = int(8.0 * 75)
    whole = ComplementaryFilter(dtype=dtype)
    q_whole = whole.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    first = ComplementaryFilter(dtype=dtype)
    first.update_batch(rec.gyr[:cut], rec.acc[:cut], rec.mag[:cut], rec.dt[:cut])
    # the state holds a rest and magnetometer corrections
    assert first.state()["restarted"] and first.state()["mag_count"] > 0
    saved = json.loads(json.dumps(first.state()))
    second = ComplementaryFilter(dtype=dtype).from_state(saved)
    np.testing.assert_array_equal(second.quaternion, q_whole[cut - 1])
    q_rest = second.update_batch(rec.gyr[cut:], rec.acc[cut:], rec.mag[cut:], rec.dt[cut:])
    np.testing.assert_array_equal(q_rest, q_whole[cut:])
    assert second.skipped == whole.skipped
    assert second.state() == whole.state()


def test_a_state_is_checked():
    saved = ComplementaryFilter().state()
    with pytest.raises(ValueError, match="dtype"):
        ComplementaryFilter(dtype="float32").from_state(saved)
    del saved["bias"]
    with pytest.raises(ValueError, match="bias"):
        ComplementaryFilter().from_state(saved)
