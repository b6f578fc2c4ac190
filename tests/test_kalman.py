import json
import math
from dataclasses import replace

import numpy as np
import pytest

from vreelab.camera import project_points, triangulate_points
from vreelab.optical import (
    KalmanParameters,
    MarkerFilter,
    midframe_times,
    process_noise,
    transition_matrix,
)
from vreelab.sim.climber import Climber
from vreelab.sim.params import SimParameters
from vreelab.sim.scenes import build_scene
from vreelab.sim.timing import frame_schedule
from vreelab.sim.wall import build_cameras

RNG_SEED = 20180601
FRAME_S = 1.0 / 30.0
#: Constant velocity, both IMM models alike: one constant-velocity filter, as the thesis describes.
SINGLE_CV = KalmanParameters(hold_acceleration_psd_mm2_s3=KalmanParameters().acceleration_psd_mm2_s3,
                             velocity_time_constant_s=math.inf)
#: The defaults with constant velocity (no decay): for motion that does not stop.
COASTING = KalmanParameters(velocity_time_constant_s=math.inf)


def rms(errors):
    """3-D root mean square of error vectors (..., 3), ignoring rows with NaN."""
    e = np.asarray(errors, float).reshape(-1, 3)
    e = e[np.all(np.isfinite(e), axis=1)]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def linear_truth(t, p0=(-300.0, 200.0, 350.0), v=(800.0, -300.0, 200.0)):
    return np.asarray(p0) + np.asarray(t, float)[:, None] * np.asarray(v)


@pytest.fixture(scope="module")
def climber():
    return Climber(duration_s=20.0, seed=1)


# ---------------------------------------------------------------- parameters
def test_parameters_are_validated_by_name():
    with pytest.raises(ValueError, match="max_prediction_s"):
        KalmanParameters(max_prediction_s=0.0)
    with pytest.raises(ValueError, match="pixel_noise_px"):
        KalmanParameters(pixel_noise_px=float("nan"))
    with pytest.raises(ValueError, match="gate_probability"):
        KalmanParameters(gate_probability=1.0)
    with pytest.raises(ValueError, match="hold_acceleration_psd_mm2_s3"):
        KalmanParameters(hold_acceleration_psd_mm2_s3=1e9)


@pytest.mark.parametrize("tau", [math.inf, 0.15, 1e4])
def test_process_noise_is_exact_for_any_split_of_dt(tau):
    q = 1e6
    for dt1, dt2 in ((0.013, 0.021), (0.0004, 0.0007)):  # the second pair: the series branch
        F1, F2 = transition_matrix(dt1, tau), transition_matrix(dt2, tau)
        split = F2 @ process_noise(dt1, q, tau) @ F2.T + process_noise(dt2, q, tau)
        np.testing.assert_allclose(split, process_noise(dt1 + dt2, q, tau), rtol=1e-9)
        np.testing.assert_allclose(F2 @ F1, transition_matrix(dt1 + dt2, tau), rtol=1e-12)
    # A decay much slower than dt is constant velocity.
    np.testing.assert_allclose(process_noise(0.03, q, 1e6), process_noise(0.03, q), rtol=1e-6)


def test_switching_probabilities_compose_over_time():
    p = KalmanParameters()
    np.testing.assert_allclose(p.switching_matrix(0.01) @ p.switching_matrix(0.03), p.switching_matrix(0.04))
    np.testing.assert_allclose(p.switching_matrix(0.2).sum(axis=1), 1.0)
    np.testing.assert_allclose(p.switching_matrix(100.0)[0], p.stationary_probabilities, atol=1e-12)


# ------------------------------------------------------------------ filtering
def test_constant_velocity_truth_converges_well_below_the_measurement_noise():
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 4.0, FRAME_S)
    truth = linear_truth(t)
    runs = 10
    z = truth + rng.normal(0.0, 1.0, (runs, *truth.shape))  # 1 mm per axis: 1.73 mm 3-D rms
    noise = rms(z[:, 30:] - truth[30:])
    assert noise == pytest.approx(np.sqrt(3), rel=0.05)
    # A model that matches the truth (no acceleration, no decay: q -> 0, tau -> inf) averages the noise away.
    matched = KalmanParameters(acceleration_psd_mm2_s3=1.0, hold_acceleration_psd_mm2_s3=1.0,
                               velocity_time_constant_s=math.inf)
    results = [MarkerFilter(matched).update_batch(t, z[r], output_times=t) for r in range(runs)]
    error = np.stack([r["position"] for r in results]) - truth
    assert rms(error[:, 30:]) < 0.4 * noise  # after the first second
    # ... and the filter knows its error: the rms matches its own covariance.
    predicted_rms = np.sqrt(np.mean(np.trace(results[0]["covariance"][30:], axis1=1, axis2=2)))
    assert rms(error[:, 30:]) == pytest.approx(predicted_rms, rel=0.2)
    velocity = np.stack([r["velocity"][-1] for r in results])
    np.testing.assert_allclose(velocity.mean(axis=0), (800.0, -300.0, 200.0), atol=3.0)
    assert all(np.all(r["flag"] == "M") and r["accepted"].all() for r in results)
    # The default noise models without the decay (a hold model that allows sway): still well below.
    # (The climbing defaults, whose velocity decays, expect every motion to stop: about 1.8 mm here.)
    coasting = np.stack([MarkerFilter(COASTING).update_batch(t, z[r], output_times=t)["position"]
                         for r in range(runs)])
    assert rms(coasting[:, 30:] - truth[30:]) < 0.65 * noise


def test_peek_does_not_change_the_filter_and_predict_matches_it():
    f = MarkerFilter(COASTING)  # the truth below coasts
    f.initialize(0.0, (0.0, 0.0, 300.0))
    for k in range(1, 10):
        f.update_position(k * FRAME_S, (k * 30.0, 0.0, 300.0))
    x, P = f.x, f.P
    position, covariance = f.peek(f.t + 0.5 * FRAME_S)
    np.testing.assert_array_equal(f.x, x)
    np.testing.assert_array_equal(f.P, P)
    assert f.track_state == "measured"
    np.testing.assert_allclose(position, (9.5 * 30.0, 0.0, 300.0), atol=2.0)
    predicted, predicted_covariance = f.predict(f.t + 0.5 * FRAME_S)
    np.testing.assert_allclose(predicted, position)
    np.testing.assert_allclose(predicted_covariance, covariance)
    assert f.track_state == "predicted"


def test_single_model_prediction_in_steps_equals_one_step():
    a, b = MarkerFilter(SINGLE_CV), MarkerFilter(SINGLE_CV)
    for f in (a, b):
        f.initialize(0.0, (0.0, 0.0, 300.0))
        f.update_position(FRAME_S, (20.0, 5.0, 300.0))
    a.predict(0.05)
    a.predict(0.09)
    b.predict(0.09)
    np.testing.assert_allclose(a.x, b.x)
    np.testing.assert_allclose(a.P, b.P, atol=1e-9)


def test_midframe_output_doubles_the_rate_and_predicts_smooth_motion():
    """The thesis' 60 Hz (6.3.1): frames at 30 Hz flagged M, a prediction half-way flagged P."""
    positions = build_scene("platform-horizontal").positions  # a circle at 1 m/s, radius 150 mm
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 6.0, FRAME_S)
    z = positions(t)[:, 0] + rng.normal(0.0, 1.0, (len(t), 3))
    result = MarkerFilter().update_batch(t, z)
    out = result["t"]
    assert len(out) == 2 * len(t) - 1
    np.testing.assert_allclose(np.diff(out), FRAME_S / 2)
    assert "".join(result["flag"]) == "MP" * (len(t) - 1) + "M"
    truth = positions(out)[:, 0]
    error = result["position"] - truth
    measured, predicted = error[60::2], error[61::2]  # after the first second
    held = z[30:-1] - positions(t[30:-1] + FRAME_S / 2)[:, 0]  # repeating the last frame instead
    # The circle's 6.7 m/s^2 and the noise (1.7 mm 3-D) extrapolated half a frame: 4.2 mm.
    assert rms(predicted) < 5.0
    assert rms(predicted) < 0.3 * rms(held)  # the hold is 16.7 mm behind at 1 m/s
    assert rms(measured) < 2.2


def test_midframe_times_keep_the_rate_through_dropped_frames():
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0]) * FRAME_S  # frame 3 dropped
    out = midframe_times(t)
    np.testing.assert_allclose(np.diff(out), FRAME_S / 2)
    np.testing.assert_allclose(out[[0, 2, 4, 8, 10]], t)
    jittery = midframe_times([0.0, 0.031, 0.069])
    np.testing.assert_allclose(jittery, [0.0, 0.0155, 0.031, 0.05, 0.069])
    with pytest.raises(ValueError, match="frame_times"):
        midframe_times([0.0, 0.03, 0.02])
    with pytest.raises(ValueError, match="frame_times"):
        midframe_times([[0.0, 0.03]])


def test_real_timestamps_beat_an_assumed_frame_rate(climber):
    """Crowded USB host (thesis Ch. 7): jittery frame periods and dropped frames.

    The filter on the real capture times (the host's stamps with their delivery
    jitter, clock offset removed) against the same filter fed k / 30 s.
    """
    params = SimParameters()
    schedule = frame_schedule(20.0, params, np.random.default_rng(RNG_SEED), cameras_on_host=4)
    exposed = schedule.exposure_start_s[schedule.delivered]
    stamps = schedule.timestamp_s[schedule.delivered] - schedule.clock_offset_s
    assert (~schedule.delivered).mean() > 0.05  # frames were dropped
    truth = climber.marker_positions(exposed)
    rng = np.random.default_rng(RNG_SEED + 1)
    assumed = np.arange(len(stamps)) * FRAME_S
    errors = {"real": [], "fixed": []}
    for m in range(4):
        z = truth[:, m] + rng.normal(0.0, 1.0, (len(stamps), 3))
        for name, times in (("real", stamps), ("fixed", assumed)):
            result = MarkerFilter().update_batch(times, z, output_times=midframe_times(times))
            # The estimate at each frame and half-way to the next, against the truth at the true times.
            true_times = np.interp(result["t"], times, exposed)
            errors[name].append(result["position"] - climber.marker_positions(true_times)[:, m])
    real, fixed = rms(np.concatenate(errors["real"])), rms(np.concatenate(errors["fixed"]))
    assert real < 0.6 * fixed  # 4.4 against 9.6 mm rms
    assert real < 6.0


@pytest.mark.parametrize("params", [KalmanParameters(), COASTING], ids=["default", "coasting"])
def test_occlusion_predicts_with_growing_covariance_then_loses_the_marker(params):
    """Thesis Fig. 3.8: the prediction continues through an occlusion."""
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 3.0, FRAME_S)
    truth = linear_truth(t)
    z = truth + rng.normal(0.0, 1.0, truth.shape)
    hidden = (t > 1.0) & (t < 1.8)  # 0.8 s without a measurement
    z[hidden] = np.nan
    result = MarkerFilter(params).update_batch(t, z)
    out, flag = result["t"], result["flag"]
    gap = (out > 1.0) & (out < 1.8)
    last_seen = t[~hidden & (t <= 1.0)][-1]
    age = out - last_seen
    predicted = gap & (age <= 0.5)
    assert np.all(flag[predicted] == "P")
    assert np.all(flag[gap & (age > 0.5)] == "L")
    assert np.all(np.isnan(result["position"][flag == "L"]))
    trace = np.trace(result["covariance"][predicted], axis1=1, axis2=2)
    assert np.all(np.diff(trace) > 0)
    assert trace[-1] > 100 * trace[0]
    error = np.linalg.norm(result["position"][predicted] - linear_truth(out[predicted]), axis=1)
    if math.isinf(params.velocity_time_constant_s):  # the truth coasts, and so does the prediction
        assert error.max() < 20.0
    else:  # the prediction stops after about tau: v tau behind the coasting truth, then more
        assert error[0] < 20.0 and error.max() < 0.88 * 500.0
    # It restarts at the first measurement after the gap.
    assert flag[np.searchsorted(out, t[~hidden & (t > 1.8)][0])] == "M"


def test_marker_filter_track_state_through_an_occlusion():
    p = KalmanParameters()
    f = MarkerFilter(p)
    assert f.track_state == "lost"
    f.initialize(0.0, (0.0, 0.0, 300.0))
    assert f.track_state == "measured"
    f.update_position(FRAME_S, (10.0, 0.0, 300.0))
    traces = []
    for dt in (0.1, 0.2, 0.3, 0.4, 0.5):
        position, covariance = f.predict(FRAME_S + dt)
        assert f.track_state == "predicted"
        assert np.all(np.isfinite(position))
        traces.append(np.trace(covariance))
    assert np.all(np.diff(traces) > 0)
    position, covariance = f.predict(FRAME_S + p.max_prediction_s + 0.01)
    assert f.track_state == "lost"
    assert np.all(np.isnan(position)) and np.all(np.isnan(covariance))
    assert np.all(np.isnan(f.peek(2.0)[0]))
    # A pixel cannot restart a lost marker; a 3-D point does.
    camera = build_cameras(include_rgb=False)[0].camera
    assert not f.update_pixel(1.0, camera, (500.0, 900.0))
    assert f.update_position(1.1, (50.0, 0.0, 300.0))
    assert f.track_state == "measured"
    np.testing.assert_allclose(f.position, (50.0, 0.0, 300.0))


def test_a_saved_state_continues_exactly():
    """Saved inside an occlusion, restored through JSON into a fresh filter: the rest of the run
    (3-D points, then a camera's pixels) is the uninterrupted run's, to the last bit."""
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 3.0, FRAME_S)
    truth = Climber(duration_s=3.0, seed=2).marker_positions(t)[:, 0]
    z = truth + rng.normal(0.0, 1.0, truth.shape)
    z[40:52] = np.nan  # hidden for 0.4 s: predicted, not lost
    out = midframe_times(t)
    cut = 46
    whole = MarkerFilter()
    expected = whole.update_batch(t, z, output_times=out)
    first = MarkerFilter()
    first.update_batch(t[:cut], z[:cut], output_times=out[out <= t[cut - 1]])
    saved = json.loads(json.dumps(first.state()))
    second = MarkerFilter().from_state(saved)
    assert second.track_state_at(t[cut - 1]) == "predicted"
    rest = second.update_batch(t[cut:], z[cut:], output_times=out[out > t[cut - 1]])
    for key in ("position", "covariance", "velocity", "flag"):
        np.testing.assert_array_equal(rest[key], expected[key][out > t[cut - 1]])
    camera = build_cameras(include_rgb=False)[0].camera
    uv = project_points(camera, truth[-1])
    for f in (whole, second):
        f.update_pixel(t[-1] + 0.01, camera, uv)
    np.testing.assert_array_equal(second.x, whole.x)
    np.testing.assert_array_equal(second.P, whole.P)
    assert second.state() == whole.state()


def test_gate_rejects_a_gross_outlier():
    rng = np.random.default_rng(RNG_SEED)
    f = MarkerFilter(COASTING)  # the truth coasts
    t = np.arange(0.0, 1.0, FRAME_S)
    truth = linear_truth(t)
    f.initialize(t[0], truth[0])
    for k in range(1, len(t)):
        assert f.update_position(t[k], truth[k] + rng.normal(0.0, 1.0, 3))
    t_next = t[-1] + FRAME_S
    good = linear_truth([t_next])[0]
    outlier = good + np.array([0.0, 80.0, 0.0])
    assert f.mahalanobis(t_next, outlier) > f.params.gate(3) > f.mahalanobis(t_next, good)
    np.testing.assert_allclose(f.mahalanobis(t_next, [good, outlier]),
                               [f.mahalanobis(t_next, good), f.mahalanobis(t_next, outlier)])
    assert not f.update_position(t_next, outlier)
    assert f.track_state == "predicted"
    assert np.linalg.norm(f.position - good) < 5.0
    assert f.update_position(t_next + FRAME_S, linear_truth([t_next + FRAME_S])[0])
    assert f.track_state == "measured"
    # The same for one camera's pixel: 30 px off is far outside 0.2 px noise.
    camera = build_cameras(include_rgb=False)[0].camera
    t_pixel = t_next + 1.5 * FRAME_S
    uv = project_points(camera, linear_truth([t_pixel])[0])
    assert f.mahalanobis_pixel(t_pixel, camera, uv + np.array([30.0, 0.0])) > f.params.gate(2)
    assert not f.update_pixel(t_pixel, camera, uv + np.array([30.0, 0.0]))
    assert f.update_pixel(t_pixel, camera, uv)
    # Without the gate the outlier is taken.
    assert f.update_position(t_pixel + FRAME_S, linear_truth([t_pixel + FRAME_S])[0] + 80.0, gate=False)


def test_process_noise_and_two_models_on_the_climber(climber):
    """The parameter choice, measured: climbing limbs at 30 Hz with 1 mm noise per axis.

    Too small a q of the move model and the gate throws away good measurements
    of fast reaches; the two-model filter beats one constant-velocity model
    (the thesis' Kalman filter) on both the frame and the mid-frame output.
    """
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 20.0, FRAME_S)
    truth = climber.marker_positions(t)
    z = truth + rng.normal(0.0, 1.0, truth.shape)
    out = midframe_times(t)
    truth_out = climber.marker_positions(out)

    def score(params):
        errors, rejected = [], 0
        for m in range(4):
            result = MarkerFilter(params).update_batch(t, z[:, m], output_times=out)
            errors.append(result["position"][30:] - truth_out[30:, m])
            rejected += int((~result["accepted"]).sum())
        errors = np.stack(errors)
        return rms(errors[:, 0::2]), rms(errors[:, 1::2]), rejected

    imm = score(KalmanParameters())
    single = score(SINGLE_CV)
    too_small = score(KalmanParameters(acceleration_psd_mm2_s3=1e6))
    assert imm[2] == 0 and single[2] == 0
    assert too_small[2] > 0 and too_small[1] > 2 * imm[1]
    assert imm[0] < 0.8 * single[0]  # frames
    assert imm[1] < 0.7 * single[1]  # mid-frame predictions
    assert imm[1] < 2.5


def test_velocity_decay_predicts_reaches_through_occlusions(climber):
    """A hand hidden during a reach: the prediction 0.5 s on, with and without the velocity's decay.

    Reaches stop at their holds; a constant-velocity prediction coasts past
    them. Against repeating the last measurement as a third choice.
    """
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0.0, 20.0, FRAME_S)
    truth = climber.marker_positions(t)
    speed = np.linalg.norm(np.gradient(truth, t, axis=0), axis=2)
    horizon = 15  # frames: 0.5 s, the longest prediction before a marker is lost
    errors = {"decay": [], "coasting": [], "hold": []}
    for m in (0, 2):  # the hands
        z = truth[:, m] + rng.normal(0.0, 1.0, (len(t), 3))
        starts = [k for k in range(30, len(t) - horizon) if speed[k, m] > 800.0]
        for name, params in (("decay", KalmanParameters()), ("coasting", COASTING)):
            f = MarkerFilter(params)
            f.initialize(t[0], z[0])
            for k in range(1, starts[-1] + 1):
                f.update_position(t[k], z[k])
                if k in starts:
                    errors[name].append(f.peek(t[k + horizon])[0] - truth[k + horizon, m])
        errors["hold"].extend(z[k] - truth[k + horizon, m] for k in starts)
    assert len(errors["hold"]) > 30
    decay, coasting, hold = (rms(np.array(errors[name])) for name in ("decay", "coasting", "hold"))
    assert decay < 0.5 * coasting  # 173 against 654 mm rms
    assert decay < 1.2 * hold  # about as good as holding the last value (161 mm) this far ahead


# ---------------------------------------------------------------------- SCAAT
def platform_observations(duration_s, phases, noise_px, seed):
    """2-D observations of the platform marker by the four IR cameras, each at its own time.

    Each camera's frame k starts its exposure at ``phase + k / 30 s``; the
    rolling shutter exposes the marker's line ``line_time_s`` per line later
    (solved by iterating projection and line), plus half the exposure. Pixel
    noise is normal, ``noise_px`` per axis.

    Returns
    -------
    sims : list of SimCamera
    frames : list of dicts, one per camera frame (camera, start, mid, t, uv)
    positions : callable, the truth
    """
    params = SimParameters()
    positions = build_scene("platform-horizontal", params).positions
    sims = build_cameras(params, include_rgb=False)
    exposure = params.camera.exposure_s
    rng = np.random.default_rng(seed)
    frames = []
    for c, sim in enumerate(sims):
        width, height = sim.camera.image_size
        lines = width if sim.readout.startswith("columns") else height
        for start in np.arange(phases[c], duration_s, FRAME_S):
            t = start + exposure / 2
            for _ in range(4):
                uv = project_points(sim.camera, positions(np.array([t]))[0, 0])
                t = start + float(sim.line_index(uv[1], uv[0])) * sim.line_time_s + exposure / 2
            assert 0 <= uv[0] < width and 0 <= uv[1] < height
            frames.append({"camera": c, "start": start, "t": t, "uv": uv + rng.normal(0.0, noise_px, 2),
                           # the frame's nominal time: the middle of its readout and exposure
                           "mid": start + 0.5 * lines * sim.line_time_s + exposure / 2})
    return sims, frames, positions


def paired_points(sims, frames):
    """The thesis' way: frames of all cameras paired by nearest timestamp, then triangulated.

    Reference camera 0; each other camera's frame nearest in time (within half a
    period) joins; the point's time is the group's mean nominal frame time.
    """
    by_camera = [[f for f in frames if f["camera"] == c] for c in range(len(sims))]
    times, points = [], []
    for ref in by_camera[0]:
        group = [ref]
        for others in by_camera[1:]:
            nearest = min(others, key=lambda f: abs(f["start"] - ref["start"]))
            if abs(nearest["start"] - ref["start"]) <= FRAME_S / 2:
                group.append(nearest)
        uv = np.full((len(sims), 1, 2), np.nan)
        for f in group:
            uv[f["camera"], 0] = f["uv"]
        points.append(triangulate_points([s.camera for s in sims], uv).points[0])
        times.append(np.mean([f["mid"] for f in group]))
    order = np.argsort(times)
    return np.asarray(times)[order], np.asarray(points)[order]


def scaat_and_paired_rms(noise_px=0.2, seed=RNG_SEED, duration_s=6.0):
    phases = np.array([0.0, 0.5, 0.2, 0.35]) * FRAME_S  # unsynchronised, up to half a period apart
    sims, frames, positions = platform_observations(duration_s, phases, noise_px, seed)
    frames.sort(key=lambda f: f["t"])
    times = np.array([f["t"] for f in frames])
    camera_index = np.array([f["camera"] for f in frames])
    uv = np.array([f["uv"] for f in frames])
    grid = np.arange(0.5, duration_s - 0.1, 1.0 / 60.0)  # the 60 Hz output, after half a second
    truth = positions(grid)[:, 0]
    t0 = 0.2
    x0 = positions(np.array([t0]))[0, 0] + np.random.default_rng(seed).normal(0.0, 2.0, 3)
    params = KalmanParameters(pixel_noise_px=noise_px)
    cameras = [s.camera for s in sims]
    filters = [MarkerFilter(params), MarkerFilter(params)]
    for f in filters:
        f.initialize(t0, x0)
    scaat = filters[0].update_pixel_batch(times, cameras, camera_index, uv, output_times=grid)
    scaat_own = filters[1].update_pixel_batch(times, cameras, camera_index, uv)
    late = scaat_own["t"] >= 0.5
    result = {"scaat": rms(scaat["position"] - truth),
              "scaat_own": rms(scaat_own["position"][late] - positions(scaat_own["t"][late])[:, 0]),
              "scaat_accepted": float(scaat_own["accepted"][times > t0].mean())}
    pt, pz = paired_points(sims, frames)
    result["paired_raw"] = rms(pz[pt >= 0.5] - positions(pt[pt >= 0.5])[:, 0])
    paired, paired_own = [], []
    for sigma in (1.0, 3.0, 10.0):  # the paired points' noise is unknown: give it its best R
        p = replace(params, position_noise_mm=sigma)
        paired.append(rms(MarkerFilter(p).update_batch(pt, pz, output_times=grid)["position"] - truth))
        own = MarkerFilter(p).update_batch(pt, pz, output_times=pt)
        paired_own.append(rms(own["position"][pt >= 0.5] - positions(pt[pt >= 0.5])[:, 0]))
    result["paired"], result["paired_own"] = min(paired), min(paired_own)
    return result


def test_scaat_beats_triangulating_frames_paired_by_timestamp():
    """Four unsynchronised rolling-shutter cameras, the platform marker circling at 1 m/s.

    SCAAT (each camera's pixel at its own exposure time) against the thesis'
    pairing of frames by nearest timestamp, triangulation and the same filter
    on the triangulated points (given its best measurement noise of three).
    Both are scored on the 60 Hz output grid, and each at its own update times.
    """
    r = scaat_and_paired_rms()
    assert r["scaat_accepted"] > 0.99
    assert r["scaat"] < 3.0
    assert r["scaat"] < 0.5 * r["paired"]
    assert r["scaat_own"] < 0.5 * r["paired_own"]
    assert r["scaat_own"] < r["paired_raw"]


# ------------------------------------------------------------------- checking
def test_bad_input_raises_value_errors_naming_the_argument():
    f = MarkerFilter()
    with pytest.raises(ValueError, match="not initialised"):
        f.predict(0.0)
    with pytest.raises(ValueError, match="position"):
        f.initialize(0.0, (0.0, np.nan, 1.0))
    f.initialize(1.0, (0.0, 0.0, 300.0))
    with pytest.raises(ValueError, match="earlier"):
        f.predict(0.5)
    with pytest.raises(ValueError, match="t must be a finite"):
        f.predict(np.nan)
    with pytest.raises(ValueError, match="z must have shape"):
        f.update_position(1.1, (0.0, 0.0))
    with pytest.raises(ValueError, match="R must be"):
        f.update_position(1.1, (0.0, 0.0, 300.0), R=np.eye(2))
    with pytest.raises(ValueError, match="camera"):
        f.update_pixel(1.1, "left-high", (1.0, 2.0))
    with pytest.raises(ValueError, match="measurements"):
        MarkerFilter().update_batch([0.0, 0.1], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="all NaN"):
        MarkerFilter().update_batch([0.0, 0.1], [[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]])
    with pytest.raises(ValueError, match="times"):
        MarkerFilter().update_batch([0.1, 0.0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="params"):
        MarkerFilter(params={"max_prediction_s": 1.0})
    with pytest.raises(ValueError, match="not initialised"):
        camera = build_cameras(include_rgb=False)[0].camera
        MarkerFilter().update_pixel_batch([0.1], [camera], [0], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="mu"):
        MarkerFilter().from_state({"t": None, "t_measured": None, "last_measured_position": None,
                                   "models": []})
