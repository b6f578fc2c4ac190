"""The per-tracker IMU + optical error-state Kalman filter (vreelab.fusion.filter) against truth.

Truth is built in the board frame (x right, y up, z out of the wall, mm): the IMU's orientation
(sensor to board) and position; the simulator's IMU samples it after turning it to ENU with
:func:`vreelab.sim.imu.wall_to_enu`; the optical fixes are the marker (IMU + turned lever arm)
with Gaussian noise at 30 Hz.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from vreelab.camera import Camera, look_at, project_points
from vreelab.fusion.filter import SKIP_REASONS, FusionFilter, FusionParameters, _quat_matrix
from vreelab.rotations import quat_conjugate, quat_from_rotvec, quat_multiply, quat_rotate
from vreelab.sim.imu import simulate_imu, wall_to_enu
from vreelab.sim.params import ImuModel

W2E = wall_to_enu()
LEVER = np.array([20.0, -10.0, 15.0])  # mm, marker in the sensor frame (assumed, a few cm)
NOISE_MM = 1.0  # optical noise per axis, mm
CAMERA_HZ = 30.0
MODEL = replace(ImuModel(), rate_hz=200.0)  # the firmware's fused-output rate


def static_motion(t):
    t = np.asarray(t, float)
    q = np.tile(quat_from_rotvec([0.3, -0.2, 1.0]), (len(t), 1))
    return q, np.tile([400.0, 1300.0, 500.0], (len(t), 1))


def constant_velocity(t):
    t = np.asarray(t, float)
    q = quat_from_rotvec(np.outer(t, [0.0, 0.3, 0.0]) + np.array([0.2, 0.0, 0.1]))
    return q, np.array([-1000.0, 900.0, 400.0]) + np.outer(t, [800.0, 0.0, -300.0])


def hand_motion(t):
    """Smooth hand-like motion: sinusoids of 100-150 mm at about 1 Hz (peak speed about 1 m/s),
    turning by up to 30 degrees."""
    t = np.asarray(t, float)
    p = np.array([500.0, 1200.0, 400.0]) + np.array([150.0, 100.0, 60.0]) \
        * np.sin(np.outer(t, [6.0, 8.0, 5.0]) + np.array([0.0, 1.0, 2.0]))
    rv = np.stack([0.4 * np.sin(2.0 * t), 0.3 * np.sin(2.7 * t + 1.0), 0.5 * np.sin(1.7 * t)], axis=1)
    return quat_from_rotvec(rv), p


def simulate(motion, seconds, seed=1, gap=None, latency_s=0.0):
    """IMU recording, fix times, noisy fixes and their arrival times, marker truth per IMU sample."""

    def enu(t):
        q, p = motion(t)
        return quat_multiply(W2E, q), quat_rotate(W2E, p / 1000.0)

    rec = simulate_imu(enu, seconds, MODEL, seed=seed)
    rng = np.random.default_rng(seed + 100)
    tf = np.arange(0.0, seconds, 1.0 / CAMERA_HZ) + 0.004  # not on the IMU's sample times
    q, p = motion(tf)
    z = p + quat_rotate(q, LEVER) + rng.normal(0.0, NOISE_MM, (len(tf), 3))
    if gap is not None:
        keep = ~((tf > gap[0]) & (tf < gap[1]))
        tf, z = tf[keep], z[keep]
    qt, pt = motion(rec.t)
    return rec, tf, z, tf + latency_s, pt + quat_rotate(qt, LEVER), qt


def run(motion, seconds, seed=1, gap=None, latency_s=0.0, given_orientation=True, params=None):
    rec, tf, z, arrival, truth, qt = simulate(motion, seconds, seed, gap, latency_s)
    q0 = motion(np.array([tf[0]]))[0][0] if given_orientation else None
    f = FusionFilter(params, enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER, initial_orientation=q0)
    out = f.run_batch(rec.t, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM), arrival)
    return rec.t, out, truth, qt, f


def test_a_static_tracker_stays_put_from_a_tilt_start():
    t, out, truth, qt, f = run(static_motion, 10.0, given_orientation=False)
    err = out["position"] - truth
    late = t > 1.0
    drift = np.linalg.norm(err[late].mean(axis=0))
    assert drift < 0.5, drift
    assert np.abs(err[late]).max() < 3.0 * NOISE_MM
    # Tilt from the accelerometer: gravity's direction in the sensor frame as the truth's, within
    # what the accelerometer's offset allows (at rest tilt and offset are one: +-0.02 g per axis,
    # ImuModel, is up to 1.6 degrees over two axes).
    up = quat_rotate(quat_conjugate(out["quaternion"][late]), [0.0, 1.0, 0.0])
    up_truth = quat_rotate(quat_conjugate(qt[0]), [0.0, 1.0, 0.0])
    tilt = np.degrees(np.arccos(np.clip(up @ up_truth, -1, 1)))
    assert tilt.max() < 1.7, tilt.max()
    # At rest tilt and accelerometer offset are one: what the accelerometer checks is their sum, the
    # specific force the filter expects (R^T (-g) + b_a), which matches the mean reading.
    state = f.state()
    expected = quat_rotate(quat_conjugate(state["q"]), -f.gravity) + state["b_a"]
    rec = simulate(static_motion, 10.0)[0]
    np.testing.assert_allclose(expected / 1000.0, rec.acc[-400:].mean(axis=0), atol=0.01)  # m/s^2
    assert f.skipped == dict.fromkeys(SKIP_REASONS, 0)
    assert set(out["flag"][late]) == {"M"}


def test_a_constant_velocity_path_is_followed_without_lag():
    t, out, truth, _, _ = run(constant_velocity, 6.0)
    velocity = np.array([800.0, 0.0, -300.0])
    along = (out["position"] - truth) @ (velocity / np.linalg.norm(velocity))
    settled = t > 1.0
    mean_along = along[settled].mean()
    lag_ms = -mean_along / np.linalg.norm(velocity) * 1000.0
    assert abs(mean_along) < 0.2 * NOISE_MM, mean_along
    assert abs(lag_ms) < 0.5, lag_ms
    rms = np.sqrt(np.mean(np.sum((out["position"] - truth)[settled] ** 2, axis=1)))
    assert rms < math.sqrt(3) * NOISE_MM  # better than one fix


def test_a_late_fix_gives_the_same_state_as_an_on_time_one():
    on_time = run(hand_motion, 3.0)
    late = run(hand_motion, 3.0, latency_s=0.050)
    for name in ("p", "v", "q", "b_a", "b_g", "P"):
        np.testing.assert_allclose(late[4].state()[name], on_time[4].state()[name], atol=1e-6, rtol=0)
    # Outputs older than the latency agree too: the history was rewritten at the fixes' times.
    past = on_time[0][-1] - 0.3
    np.testing.assert_allclose(late[4].pose(past).position, on_time[4].pose(past).position, atol=1e-6, rtol=0)
    # While a fix is on its way, the late stream is the prediction: not the same numbers.
    both = np.isfinite(late[1]["position"][:, 0]) & np.isfinite(on_time[1]["position"][:, 0])
    assert np.abs(late[1]["position"][both] - on_time[1]["position"][both]).max() > 1e-3


def test_a_fix_older_than_the_history_is_dropped_and_counted():
    rec, tf, z, _, _, _ = simulate(hand_motion, 2.0)
    f = FusionFilter(FusionParameters(history_s=0.2), enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER,
                     initial_orientation=hand_motion(np.array([tf[0]]))[0][0])
    f.run_batch(rec.t, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM))
    before = f.state()
    f.correct(rec.t[-1] - 0.5, z[0], NOISE_MM)
    assert f.skipped["fix_too_old"] == 1
    np.testing.assert_array_equal(f.state()["p"], before["p"])


def test_nan_and_out_of_order_imu_samples_are_skipped_and_counted():
    rec, tf, z, _, truth, _ = simulate(hand_motion, 4.0)
    gyr, acc = rec.gyr.copy(), rec.acc.copy()
    bad = np.arange(50, len(gyr), 37)
    gyr[bad[::2], 1] = np.nan
    acc[bad[1::2], 0] = np.inf
    f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER,
                     initial_orientation=hand_motion(np.array([tf[0]]))[0][0])
    out = f.run_batch(rec.t, gyr, acc, tf, z, np.full(len(tf), NOISE_MM))
    assert f.skipped["imu_invalid"] == len(bad)
    f.predict(rec.t[-5], rec.gyr[-5], rec.acc[-5])
    f.predict("soon", [0, 0, 0], [0, 0, 9.8])
    f.predict(rec.t[-1] + 0.005, [0, 0], [0, 0, 9.8])
    assert f.skipped["imu_out_of_order"] == 1 and f.skipped["imu_invalid"] == len(bad) + 2
    good = np.setdiff1d(np.arange(len(gyr)), bad)
    good = good[rec.t[good] > 1.0]
    assert np.all(np.isfinite(out["position"][good]))
    err = np.linalg.norm(out["position"][good] - truth[good], axis=1)
    assert err.max() < 4.0 * NOISE_MM, err.max()


def test_an_optical_gap_grows_the_reported_std_and_snaps_back_without_a_jump():
    gap = (3.0, 3.5)
    t, out, truth, _, _ = run(hand_motion, 5.0, gap=gap)
    std = np.linalg.norm(out["position_std"], axis=1)
    err = out["position"] - truth
    inside = (t > gap[0] + 1.0 / CAMERA_HZ) & (t < gap[1])
    assert np.all(np.diff(std[inside]) > 0)  # grows at every IMU sample of the gap
    assert np.all(np.abs(err[inside]) < 4.0 * out["position_std"][inside])  # consistent
    assert set(out["flag"][inside[:] & (t > gap[0] + 2.0 / CAMERA_HZ)]) == {"P"}
    after = (t > gap[1] + 0.3) & (t < gap[1] + 1.0)
    assert np.all(out["position_std"][after] < NOISE_MM)
    # No jump: around the return, output steps differ from the truth's steps by less than about the
    # noise (twice its std per axis).
    around = (t > gap[1] - 0.05) & (t < gap[1] + 0.3)
    step_error = np.diff(err[around], axis=0)
    assert np.abs(step_error).max() < 2.0 * NOISE_MM, np.abs(step_error).max()


@pytest.mark.parametrize("gap_s", [0.2, 0.5, 1.0])
def test_gap_accuracy_on_a_hand_like_motion(gap_s):
    start = 5.0
    t, out, truth, _, _ = run(hand_motion, start + gap_s + 0.2, seed=3, gap=(start, start + gap_s))
    end = np.searchsorted(t, start + gap_s) - 1
    error = float(np.linalg.norm(out["position"][end] - truth[end]))
    print(f"gap {gap_s} s: error at its end {error:.2f} mm, reported std "
          f"{np.linalg.norm(out['position_std'][end]):.2f} mm")
    assert error < 20.0  # the goal for 0.5 s gaps (and held at 0.2 and 1 s here)
    assert error < 4.0 * np.linalg.norm(out["position_std"][end]) + NOISE_MM


@pytest.mark.parametrize("field, value", [("gyr_noise_density", -1.0), ("history_s", 0.0),
                                          ("acc_bias_walk", math.nan), ("gate_false_rejection", 1.0),
                                          ("gate_max_rejections", 0), ("measured_within_s", "fast"),
                                          ("clock_offset_prior_std_s", -0.001), ("pixel_time_std_s", 0.0)])
def test_bad_parameters_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        FusionParameters(**{field: value})


@pytest.mark.parametrize("keyword, value", [("lever_arm_mm", [1.0, 2.0]), ("enu_to_world", [1.0, 1.0, 0, 0]),
                                            ("clock_offset_s", math.inf),
                                            ("initial_orientation", [0, 0, 0, 0])])
def test_bad_arguments_are_refused_by_name(keyword, value):
    with pytest.raises(ValueError, match=keyword):
        FusionFilter(**{keyword: value})


def started_filter(seconds=3.0, params=None, **kwargs):
    rec, tf, z, _, truth, _ = simulate(hand_motion, seconds)
    f = FusionFilter(params, enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER,
                     initial_orientation=hand_motion(np.array([tf[0]]))[0][0], **kwargs)
    f.run_batch(rec.t, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM))
    return f, rec, tf, z, truth


def test_an_outlier_fix_is_rejected_by_the_gate_and_a_lost_marker_restarts():
    f, rec, _, _, truth = started_filter()
    before = f.state()
    t = rec.t[-1] - 0.01
    f.correct(t, f.pose(t).position + np.array([60.0, 0.0, 0.0]), NOISE_MM)  # a reflection 60 mm off
    assert f.skipped["fix_rejected"] == 1
    np.testing.assert_allclose(f.state()["p"], before["p"], atol=1e-9)
    # The marker jumps for good (a wrong allocation, say): after gate_max_rejections the filter follows.
    offset = np.array([0.0, 80.0, 0.0])
    dt = 1.0 / MODEL.rate_hz
    for k in range(1, 80):
        t = rec.t[-1] + k * dt
        f.predict(t, rec.gyr[-1] * 0, quat_rotate(quat_conjugate(f.pose().quaternion), -f.gravity) / 1000.0)
        if k % 6 == 0:
            f.correct(t, truth[-1] + offset, NOISE_MM)
    assert f.skipped["restarts"] == 1
    np.testing.assert_allclose(f.pose().position, truth[-1] + offset, atol=5.0)


def test_a_saved_state_continues_exactly():
    f, rec, _, _, _ = started_filter()
    g = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER).from_state(f.state())
    t = rec.t[-1] + 0.005
    for h in (f, g):
        h.predict(t, rec.gyr[-1], rec.acc[-1])
    np.testing.assert_allclose(g.pose().position, f.pose().position, atol=1e-9)
    assert g.skipped == f.skipped
    with pytest.raises(ValueError, match="P"):
        g.from_state({**f.state(), "P": [[0.0]]})


def test_the_clock_offset_moves_imu_time_onto_the_cameras_clock():
    rec, tf, z, _, _, _ = simulate(hand_motion, 3.0)
    q0 = hand_motion(np.array([tf[0]]))[0][0]
    outs = []
    for offset in (0.0, 0.250):
        f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER, initial_orientation=q0,
                         clock_offset_s=offset)
        outs.append(f.run_batch(rec.t - offset, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM)))
    np.testing.assert_allclose(outs[1]["t"], rec.t, atol=1e-12)
    np.testing.assert_allclose(outs[1]["position"][20:], outs[0]["position"][20:], atol=1e-6)


def test_the_pose_between_samples_is_extrapolated_from_the_imu():
    f, rec, _, _, _ = started_filter()
    ahead = 0.004
    t = rec.t[-1] + ahead
    q, p = hand_motion(np.array([t]))
    truth = p[0] + quat_rotate(q[0], LEVER)
    newest = f.pose()
    pose = f.pose(t)
    assert pose.t == pytest.approx(t) and newest.t == pytest.approx(rec.t[-1])
    assert np.linalg.norm(pose.position - truth) < np.linalg.norm(newest.position - truth)
    assert np.linalg.norm(pose.position - truth) < 2.0 * NOISE_MM
    assert f.pose(rec.t[-1] - 5.0) is None  # before the history


def test_fixes_during_an_imu_outage_are_applied_and_the_filter_recovers():
    rec, tf, z, _, truth, q = simulate(hand_motion, 4.0)
    keep = (rec.t < 2.0) | (rec.t > 2.3)  # the IMU's samples stop for 0.3 s
    f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER, initial_orientation=q[0])
    out = f.run_batch(rec.t[keep], rec.gyr[keep], rec.acc[keep], tf, z, np.full(len(tf), NOISE_MM))
    assert f.skipped["imu_gap"] == 1
    t = rec.t[keep]
    err = np.linalg.norm(out["position"] - truth[keep], axis=1)
    assert np.all(np.isfinite(out["position"][t > 0.1]))
    assert err[t > 2.8].max() < 3.0 * NOISE_MM, err[t > 2.8].max()


def test_the_start_waits_for_an_orientation_and_bad_fixes_are_counted():
    f = FusionFilter()
    for k in range(40):
        f.correct(0.1 * k, [0.0, 1000.0, 0.0], 1.0)  # no IMU sample yet, no given orientation
    assert not f.started and f.pose() is None
    assert f.skipped["fix_before_start"] == 40 - 11  # only the last history_s (1 s) wait
    f.correct(3.95, [0.0, np.nan, 0.0], 1.0)
    f.correct(3.95, [0.0, 0.0, 0.0], -1.0)
    f.correct(3.95, [0.0, 0.0, 0.0], "one")
    assert f.skipped["fix_invalid"] == 3
    tilt = quat_from_rotvec([0.2, 0.0, 0.0])  # sensor to world (the board frame: y up)
    for k in range(10):
        f.predict(3.92 + 0.005 * k, [0.0, 0.0, 0.0], quat_rotate(quat_conjugate(tilt), [0.0, 9.80665, 0.0]))
    assert not f.started  # every waiting fix is older than the first IMU sample: none can start it
    assert f.skipped["fix_before_start"] == 40
    f.correct(3.96, [0.0, 1000.0, 0.0], 1.0)
    assert f.started
    up = quat_rotate(quat_conjugate(f.pose().quaternion), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(up, quat_rotate(quat_conjugate(tilt), [0.0, 1.0, 0.0]), atol=1e-6)
    np.testing.assert_allclose(f.pose().position, [0.0, 1000.0, 0.0], atol=0.1)


def test_without_imu_samples_fixes_still_track_with_a_growing_std():
    f = FusionFilter(initial_orientation=[1.0, 0.0, 0.0, 0.0])
    speed = np.array([300.0, 0.0, 0.0])  # mm/s
    for k in range(30):
        f.correct(k / CAMERA_HZ, speed * k / CAMERA_HZ, NOISE_MM)
    pose = f.pose()
    np.testing.assert_allclose(pose.position, speed * 29 / CAMERA_HZ, atol=2.0 * NOISE_MM)
    assert pose.t == pytest.approx(29 / CAMERA_HZ) and pose.flag == "M"
    ahead = f.pose(pose.t + 0.5)  # a constant velocity, with an unmeasured motion's std
    assert np.all(ahead.position_std > 10.0 * pose.position_std) and ahead.flag == "P"
    np.testing.assert_allclose(ahead.position, speed * (29 / CAMERA_HZ + 0.5), atol=10.0)


def test_the_default_noise_figures_are_the_imu_models_data_sheet_figures():
    params, model = FusionParameters(), ImuModel()
    assert params.gyr_noise_density == pytest.approx(model.gyr_noise_density)
    assert params.acc_noise_density == pytest.approx(model.acc_noise_density)
    assert params.gyr_bias_walk == pytest.approx(model.gyr_bias_walk)
    assert params.gyr_bias_std == pytest.approx(model.gyr_bias_rad_s / math.sqrt(3.0))
    assert params.acc_bias_std == pytest.approx(model.acc_bias_m_s2 / math.sqrt(3.0))


def _heading_run(seconds, reference_error_deg=0.0, every=40, start_error_deg=20.0, seed=3, bad=()):
    """A resting tracker started with a wrong heading; heading references (truth turned by
    ``reference_error_deg`` about the vertical) every ``every`` samples."""
    rec, tf, z, _, _, qt = simulate(static_motion, seconds, seed)
    up_turn = quat_from_rotvec(np.array([0.0, 1.0, 0.0]) * math.radians(reference_error_deg))
    start = quat_multiply(quat_from_rotvec(np.array([0.0, 1.0, 0.0]) * math.radians(start_error_deg)), qt[0])
    f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER, initial_orientation=start)
    fixes = iter(range(len(tf)))
    j = next(fixes)
    for i, t in enumerate(rec.t):
        while j is not None and tf[j] <= t:
            f.correct(tf[j], z[j], NOISE_MM)
            j = next(fixes, None)
        reference = quat_multiply(up_turn, qt[i]) if i % every == 0 else None
        if i in bad:
            reference = [1.0, 0.0, 0.0, math.nan] if i == bad[0] else [2.0, 0.0, 0.0, 0.0]
        f.predict(t, rec.gyr[i], rec.acc[i], heading_reference=reference)
    return f, qt[-1]


def _heading_error_deg(q, truth):
    """The turn about the board's vertical (y) from truth to q, degrees."""
    d = quat_multiply(q, quat_conjugate(truth))
    return math.degrees(2.0 * math.atan2(d[2], d[0]))


def _heading_std_deg(f):
    """The filter's own standard deviation of its heading (about the board's y), degrees."""
    state = f.state()
    h = np.array([0.0, 1.0, 0.0]) @ _quat_matrix(np.asarray(state["q"]))
    return math.degrees(math.sqrt(h @ np.asarray(state["P"])[6:9, 6:9] @ h))


def test_a_heading_reference_pulls_the_heading_in_and_holds_it():
    f, truth = _heading_run(10.0)
    error = _heading_error_deg(f.pose().quaternion, truth)
    # From 20 degrees off to within the filter's own reported uncertainty, which has shrunk from
    # the 5-degree start (references of 5 degrees at 5 Hz, and the gyroscope's bias learnt).
    std = _heading_std_deg(f)
    assert std < 2.0, std
    assert abs(error) < 3.0 * std, (error, std)
    # Without references the start's error stays, drifting with the gyroscope's bias (the fixes of
    # a resting marker cannot see the heading).
    g, truth = _heading_run(10.0, every=10 ** 9)
    assert abs(_heading_error_deg(g.pose().quaternion, truth)) > 10.0


def test_a_biased_heading_reference_is_followed_and_invalid_ones_are_counted():
    f, truth = _heading_run(10.0, reference_error_deg=3.0, start_error_deg=0.0, bad=(21 * 40, 45 * 40))
    error = _heading_error_deg(f.pose().quaternion, truth)
    assert abs(error - 3.0) < 3.0 * _heading_std_deg(f), error  # the reference's heading
    assert f.skipped["heading_invalid"] == 2


def test_a_heading_reference_far_off_is_rejected():
    # A burst of references 90 degrees off (a magnet nearby), shorter than gate_max_rejections in a
    # row: every one after the start is rejected (the first sample comes before the first fix).
    f, _ = _heading_run(2.0, reference_error_deg=90.0, start_error_deg=0.0)
    assert f.skipped["heading_rejected"] == 2 * 200 // 40 - 1 < f.params.gate_max_rejections
    assert f.skipped["heading_restarts"] == 0
    # The heading is the gyroscope's alone, as without references.
    g, _ = _heading_run(2.0, every=10 ** 9, start_error_deg=0.0)
    assert abs(_heading_error_deg(f.pose().quaternion, g.pose().quaternion)) < 1e-6


def test_a_heading_far_off_from_the_start_is_turned_to_the_references():
    """A filter that started with the wrong heading (no heading at the start) rejects the references
    at first, then, after gate_max_rejections of them in a row, takes their heading."""
    f, truth = _heading_run(6.0, start_error_deg=120.0)
    assert f.skipped["heading_restarts"] == 1
    assert f.skipped["heading_rejected"] == f.params.gate_max_rejections
    assert abs(_heading_error_deg(f.pose().quaternion, truth)) < 3.0 * _heading_std_deg(f)


def test_an_unknown_lever_arm_is_estimated_from_the_fixes_as_the_tracker_turns():
    rec, tf, z, _, truth, _ = simulate(hand_motion, 20.0, seed=4)
    f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=np.zeros(3), lever_arm_std_mm=30.0,
                     initial_orientation=hand_motion(np.array([tf[0]]))[0][0])
    out = f.run_batch(rec.t, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM))
    r = np.asarray(f.state()["r"])
    # From 0 (the 25 mm lever arm entirely unknown) to within a few mm: its own reported std (3
    # sigma) and a fraction of the lever arm.
    r_std = np.sqrt(np.diag(np.asarray(f.state()["P"])[15:18, 15:18]))
    assert np.all(np.abs(r - LEVER) < 3.0 * r_std + 0.5), (r, r_std)
    assert np.linalg.norm(r - LEVER) < 0.25 * np.linalg.norm(LEVER)
    late = rec.t > 5.0
    assert np.sqrt(np.mean(np.sum((out["position"][late] - truth[late]) ** 2, axis=1))) < 2.0 * NOISE_MM
    # A lever arm held as given stays as given.
    g = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER)
    g.run_batch(rec.t[:400], rec.gyr[:400], rec.acc[:400], tf[:60], z[:60], np.full(60, NOISE_MM))
    np.testing.assert_array_equal(g.state()["r"], LEVER)


def test_a_tilted_vertical_and_a_wrong_clock_offset_are_refined_from_the_fixes():
    """An alignment 2 degrees tilted and 5 ms off (what a self-alignment on the tracker's own
    orientations can leave): the fixes of a turning tracker bring both back."""
    rec, tf, z, _, _, _ = simulate(hand_motion, 20.0, seed=5)
    true_world = quat_conjugate(W2E)
    tilted = quat_multiply(quat_from_rotvec([math.radians(2.0), 0.0, math.radians(0.5)]), true_world)
    f = FusionFilter(enu_to_world=tilted, lever_arm_mm=LEVER, gravity_tilt_std_rad=math.radians(3.0),
                     clock_offset_s=0.005, clock_offset_std_s=0.005,
                     initial_orientation=hand_motion(np.array([tf[0]]))[0][0])
    out = f.run_batch(rec.t, rec.gyr, rec.acc, tf, z, np.full(len(tf), NOISE_MM))
    refined = f.refined()
    up = quat_rotate(refined["enu_to_world"], [0.0, 0.0, 1.0])
    tilt_deg = math.degrees(math.acos(min(1.0, up @ [0.0, 1.0, 0.0])))
    assert tilt_deg < 0.3 and tilt_deg < 3.0 * refined["tilt_std_deg"] + 0.1, (tilt_deg, refined)
    assert abs(refined["clock_offset_s"]) < 0.001, refined["clock_offset_s"]
    # The poses are stamped on the cameras' clock as the filter has it (IMU time + 5 ms): the
    # marker then, which the refined offset puts right.
    q_out, p_out = hand_motion(out["t"])
    marker = p_out + quat_rotate(q_out, LEVER)
    late = rec.t > 10.0
    assert np.sqrt(np.mean(np.sum((out["position"][late] - marker[late]) ** 2, axis=1))) < 2.0 * NOISE_MM
    # Held (std 0), neither moves.
    g = FusionFilter(enu_to_world=tilted, lever_arm_mm=LEVER, clock_offset_s=0.005)
    g.run_batch(rec.t[:400], rec.gyr[:400], rec.acc[:400], tf[:60], z[:60], np.full(60, NOISE_MM))
    np.testing.assert_allclose(g.refined()["enu_to_world"], tilted, atol=1e-12)
    assert g.refined()["clock_offset_s"] == 0.005


def test_a_repeated_gravity_reference_makes_the_tilt_at_most_as_certain_as_itself():
    """The other trackers' vertical, given at 5 Hz with a 0.3 degree std: the filter's tilt moves to
    it, but its std stays near the reference's (its fixes and the accelerometer's bias prior add a
    little of their own; taken as independent, 100 references would make it 0.03 degrees: the shared
    vertical's overconfidence). A reference less certain than the filter changes nothing."""
    rec, tf, z, _, _, _ = simulate(static_motion, 20.0, seed=3)
    true_world = quat_conjugate(W2E)
    tilted = quat_multiply(quat_from_rotvec([math.radians(2.0), 0.0, 0.0]), true_world)
    f = FusionFilter(enu_to_world=tilted, lever_arm_mm=LEVER, gravity_tilt_std_rad=math.radians(3.0),
                     initial_orientation=static_motion(np.array([0.0]))[0][0])
    true_g = quat_rotate(true_world, [0.0, 0.0, -9806.65])
    std = math.radians(0.3)
    fixes = iter(zip(tf, z, strict=True))
    fix = next(fixes)
    stds = []
    for k, t in enumerate(rec.t):
        while fix is not None and fix[0] <= t:
            f.correct(fix[0], fix[1], np.full(3, NOISE_MM))
            fix = next(fixes, None)
        reference = (true_g, std) if k % 40 == 0 else None  # 5 Hz at 200 Hz
        f.predict(t, rec.gyr[k], rec.acc[k], gravity_reference=reference)
        if reference is not None and f.started:
            stds.append(f.vertical()[1])
    g, tilt_std = f.vertical()
    error = math.degrees(math.acos(min(1.0, g @ true_g / (np.linalg.norm(g) * np.linalg.norm(true_g)))))
    assert len(stds) > 90
    assert min(stds) >= 0.8 * std  # not much more certain than the reference
    assert tilt_std == pytest.approx(std, rel=0.2)
    assert error < 0.5  # (from 2 degrees) pulled to the reference
    # A reference less certain than the filter's own tilt adds nothing.
    g_before = f.vertical()[0]
    weak = ([300.0, -9800.0, 0.0], math.radians(5.0))
    f.predict(rec.t[-1] + 0.005, rec.gyr[-1], rec.acc[-1], gravity_reference=weak)
    np.testing.assert_allclose(f.vertical()[0], g_before, atol=1e-9)
    assert f.vertical()[1] == pytest.approx(tilt_std, rel=1e-3)


def test_late_fixes_applied_together_give_the_state_of_one_after_another():
    """correct_all (one roll-back for the fixes that arrived together) ends where a correct per fix does."""
    rec, tf, z, _, _, _ = simulate(hand_motion, 3.0, seed=4)
    kwargs = dict(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER,
                  initial_orientation=hand_motion(np.array([tf[0]]))[0][0])
    one, together = FusionFilter(**kwargs), FusionFilter(**kwargs)
    j = 0
    for k, t in enumerate(rec.t):
        for f in (one, together):
            f.predict(t, rec.gyr[k], rec.acc[k])
        if k % 20 == 19:  # every 100 ms the fixes of up to 100 ms ago, late, arrive at once
            arrived = [(tf[i], z[i], NOISE_MM) for i in range(j, len(tf)) if tf[i] <= t]
            j += len(arrived)
            for fix in arrived:
                one.correct(*fix)
            together.correct_all(arrived)
    a, b = one.state(), together.state()
    assert j > 50
    np.testing.assert_allclose(a["p"], b["p"], atol=1e-6)
    np.testing.assert_allclose(a["P"], b["P"], rtol=1e-6, atol=1e-9)
    assert a["skipped"] == b["skipped"]


# --------------------------------------------------------------- pixel observations (tight coupling)

PIXEL_NOISE_PX = 0.2  # the optical filter's centroid noise (KalmanParameters.pixel_noise_px)


def pixel_cameras():
    """Two cameras 2.5-3 m in front of the wall, left and right of the marker (C920-like: f 1360 px,
    some radial distortion), as the thesis' rigs."""
    K = [[1360.0, 0.0, 960.0], [0.0, 1360.0, 540.0], [0.0, 0.0, 1.0]]
    dist = [0.05, -0.1, 0.0, 0.0, 0.0]
    target = [500.0, 1200.0, 400.0]
    return [Camera(name, K, dist, (1920, 1080), *look_at(center, target))
            for name, center in (("left", [-900.0, 1600.0, 2900.0]), ("right", [1900.0, 1500.0, 2700.0]))]


def simulate_pixels(motion, seconds, seed=1, latency_s=0.0):
    """IMU recording, a first fix (3 mm off, std 5 mm) and every camera's noisy pixel of the marker
    at 30 Hz (the cameras half a frame apart), with their arrival times; marker truth per sample."""
    rec, tf, _, _, truth, qt = simulate(motion, seconds, seed)
    rng = np.random.default_rng(seed + 200)
    pixels = []
    for k, camera in enumerate(pixel_cameras()):
        t = np.arange(0.0, seconds, 1.0 / CAMERA_HZ) + 0.011 + k / (2 * CAMERA_HZ)
        q, p = motion(t)
        uv = project_points(camera, p + quat_rotate(q, LEVER)) + rng.normal(0.0, PIXEL_NOISE_PX, (len(t), 2))
        pixels += [(ti + latency_s, ti, camera, uvi) for ti, uvi in zip(t, uv, strict=True)]
    q, p = motion(tf[:1])
    first = (tf[0], p[0] + quat_rotate(q[0], LEVER) + np.array([3.0, -2.0, 3.0]), 5.0)
    return rec, first, sorted(pixels, key=lambda o: o[0]), truth, qt


def run_pixels(motion, seconds, seed=1, latency_s=0.0):
    """A filter started by one fix, then corrected by pixels only, each delivered at its arrival."""
    rec, first, pixels, truth, qt = simulate_pixels(motion, seconds, seed, latency_s)
    f = FusionFilter(enu_to_world=quat_conjugate(W2E), lever_arm_mm=LEVER, initial_orientation=qt[0])
    f.correct(*first)
    j = 0
    positions, stds = [], []
    for k, t in enumerate(rec.t):
        f.predict(t, rec.gyr[k], rec.acc[k])
        arrived = []
        while j < len(pixels) and pixels[j][0] <= t:
            arrived.append((pixels[j][1], pixels[j][2], pixels[j][3], PIXEL_NOISE_PX))
            j += 1
        f.correct_all((), arrived)
        pose = f.pose()
        positions.append(pose.position if pose is not None else np.full(3, np.nan))
        stds.append(pose.position_std if pose is not None else np.full(3, np.nan))
    # (those that arrived after the last sample)
    f.correct_all((), [(o[1], o[2], o[3], PIXEL_NOISE_PX) for o in pixels[j:]])
    return f, rec, np.array(positions), np.array(stds), truth


def test_a_static_marker_seen_by_two_cameras_converges_to_the_truth_within_its_std():
    f, rec, xyz, std, truth = run_pixels(static_motion, 5.0)
    assert f.skipped["pixel_rejected"] <= 2  # the gate's 1e-3 false rejections of some 300 pixels
    assert f.skipped == {**dict.fromkeys(SKIP_REASONS, 0), "pixel_rejected": f.skipped["pixel_rejected"]}
    # From the start fix's 3 mm off (std 5 mm) to well under a millimetre, within its reported std.
    late = rec.t > 2.0
    assert np.all(std[late] < 0.5)
    z = (xyz[late] - truth[late]) / std[late]
    assert np.abs(z).max() < 4.0, np.abs(z).max()
    assert np.linalg.norm(xyz[-1] - truth[-1]) < 0.5
    assert np.linalg.norm(xyz[rec.t > 0.2][0] - truth[rec.t > 0.2][0]) < 2.0  # the pixels correct at once


def test_a_moving_marker_is_followed_from_pixels_alone():
    f, rec, xyz, _, truth = run_pixels(hand_motion, 4.0)
    settled = rec.t > 1.0
    error = np.linalg.norm(xyz[settled] - truth[settled], axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 1.0, np.sqrt(np.mean(error ** 2))
    assert f.skipped["pixel_rejected"] <= 2  # the gate's 1e-3 false rejections of some 230 pixels


def test_a_late_pixel_gives_the_same_state_as_one_on_time():
    on_time = run_pixels(hand_motion, 3.0)[0]
    late = run_pixels(hand_motion, 3.0, latency_s=0.050)[0]
    for name in ("p", "v", "q", "b_a", "b_g", "P"):
        np.testing.assert_allclose(late.state()[name], on_time.state()[name], atol=1e-6, rtol=0)
    assert late.state()["skipped"] == on_time.state()["skipped"]


def pixel_filter():
    f, rec, _, _, truth = run_pixels(static_motion, 2.0)
    return f, rec, truth


def test_a_pixel_outside_the_gate_is_rejected_and_counted():
    f, rec, truth = pixel_filter()
    camera = pixel_cameras()[0]
    t = rec.t[-1] - 0.012  # late: applied at its time
    uv = project_points(camera, truth[-1])
    before = f.state()
    f.correct_pixel(t, camera, uv + np.array([12.0, 0.0]), PIXEL_NOISE_PX)  # a reflection 12 px off
    assert f.skipped["pixel_rejected"] == 1
    np.testing.assert_allclose(f.state()["p"], before["p"], atol=1e-9)
    f.correct_pixel(t, camera, uv + np.array([0.3, 0.0]), PIXEL_NOISE_PX)  # within the noise: taken
    assert f.skipped["pixel_rejected"] == 1
    assert np.abs(np.asarray(f.state()["p"]) - before["p"]).max() > 1e-4


def test_a_marker_behind_the_camera_is_skipped_and_bad_pixels_are_counted():
    f, rec, truth = pixel_filter()
    front = pixel_cameras()[0]
    behind = Camera("behind", front.K, front.dist, front.image_size,
                    *look_at([500.0, 1200.0, -500.0], [500.0, 1200.0, -3000.0]))  # faces away, into the wall
    assert not np.all(np.isfinite(project_points(behind, truth[-1])))
    before = f.state()
    t = rec.t[-1] - 0.012
    f.correct_pixel(t, behind, [960.0, 540.0], PIXEL_NOISE_PX)
    assert f.skipped["pixel_behind_camera"] == 1
    np.testing.assert_allclose(f.state()["p"], before["p"], atol=1e-9)  # (P: the interval split at t)
    f.correct_pixel(t, front, [np.nan, 540.0], PIXEL_NOISE_PX)
    f.correct_pixel(t, front, [960.0, 540.0], 0.0)
    assert f.skipped["pixel_invalid"] == 2
    f.correct_pixel(rec.t[-1] - 5.0, front, [960.0, 540.0], PIXEL_NOISE_PX)
    assert f.skipped["pixel_too_old"] == 1
    assert np.all(np.isfinite(f.pose().position))
    with pytest.raises(ValueError, match="camera"):
        f.correct_pixel(t, "left", [960.0, 540.0], PIXEL_NOISE_PX)
    # Before the start a pixel is counted and left: one view does not give a position.
    g = FusionFilter(initial_orientation=(1.0, 0.0, 0.0, 0.0))
    g.correct_pixel(0.0, front, [960.0, 540.0], PIXEL_NOISE_PX)
    assert not g.started and g.skipped["pixel_before_start"] == 1


def test_restart_only_fixes_start_and_restart_a_filter_the_pixels_correct():
    f, rec, truth = pixel_filter()
    camera = pixel_cameras()[0]
    before = f.state()
    t = rec.t[-1] - 0.01
    # While the pixels correct it, a fix leaves the state as it is.
    f.correct_all([(t, truth[-1] + np.array([4.0, 0.0, 0.0]), 1.0)], restart_only=True)
    np.testing.assert_allclose(f.state()["p"], before["p"], atol=1e-9)
    assert f.skipped == before["skipped"]
    # The marker is lost (its pixels 40 px off): after gate_max_rejections the next fix restarts it.
    moved = truth[-1] + np.array([0.0, 100.0, 0.0])
    dt = 1.0 / MODEL.rate_hz
    for k in range(1, 60):
        t = rec.t[-1] + k * dt
        f.predict(t, rec.gyr[-1], rec.acc[-1])
        if k % 3 == 0:
            off = project_points(camera, truth[-1]) + np.array([40.0, 0.0])
            f.correct_pixel(t, camera, off, PIXEL_NOISE_PX)
    assert f.skipped["pixel_rejected"] == f.params.gate_max_rejections + 9
    assert f.skipped["restarts"] == 0
    f.correct_all([(t, moved, 1.0)], restart_only=True)
    assert f.skipped["restarts"] == 1
    np.testing.assert_allclose(f.pose().position, moved, atol=3.0)
