"""The live fusion stage (vreelab.live.fusion) and the fused ``Pose:`` streams of ``track``, against
the simulator's truth: self-alignment, the IMU's rate, late optical fixes applied at their time,
bad IMU samples and a missing optical stream; the streams on their ports, recorded and replayed."""

import json
import math
import threading
import time
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from vreelab.camera import Camera, look_at, project_points
from vreelab.conventions import LIMBS, POSE_STREAMS, STREAM_PORTS
from vreelab.fusion import ImuAlignment, imu_alignment_from_json
from vreelab.live import OrientationStage, track
from vreelab.live.fusion import FusionStage
from vreelab.net import Receiver, find_free_base
from vreelab.rotations import quat_conjugate, quat_from_rotvec, quat_multiply, quat_rotate
from vreelab.sim.imu import simulate_imu, wall_to_enu
from vreelab.sim.params import ImuModel
from vreelab.sources import ImuSample

W2E = wall_to_enu()
TO_WORLD = quat_conjugate(W2E)
MODEL = replace(ImuModel(), rate_hz=100.0)  # as the simulated climber's trackers
REST_S = 5.0  # switched on at rest first: the tracker's own filter learns its gyroscope's bias
LEVER = np.array([10.0, -5.0, 25.0])  # mm, the marker in the sensor frame
CAMERA_HZ = 60.0  # the optical stream's measured outputs
NOISE_MM = 0.8
#: A blob's centroid noise, px (the optical filter's: KalmanParameters.pixel_noise_px).
PIXEL_NOISE_PX = 0.2
#: Two cameras about 2.8 m in front of the wall, left and right (C920-like: f 1360 px).
K_PX = [[1360.0, 0.0, 960.0], [0.0, 1360.0, 540.0], [0.0, 0.0, 1.0]]
CAMERAS = [Camera(name, K_PX, np.zeros(5), (1920, 1080), *look_at(center, [800.0, 1400.0, 350.0]))
           for name, center in (("left", [-700.0, 1700.0, 3000.0]), ("right", [2200.0, 1600.0, 2900.0]))]


def reaching(t):
    """A hand at rest for REST_S, then reaching about: 100 mm sinusoids near 0.5 Hz (up to about 1.5
    m/s^2), turning by up to about 30 degrees (board frame)."""
    t = np.maximum(np.asarray(t, float) - REST_S, 0.0)
    ramp = (0.5 - 0.5 * np.cos(np.pi * np.minimum(t, 2.0) / 2.0))[:, None]  # from rest over 2 s, smoothly
    p = np.array([800.0, 1400.0, 350.0]) + ramp * np.array([120.0, 90.0, 50.0]) \
        * np.sin(np.outer(t, [3.0, 3.7, 2.3]) + np.array([0.0, 1.0, 2.0]))
    rv = ramp * np.stack([0.4 * np.sin(1.3 * t), 0.3 * np.sin(1.1 * t + 1.0), 0.5 * np.sin(0.9 * t)], axis=1)
    return quat_from_rotvec(rv + np.array([0.2, -0.1, 0.3])), p


def resting(t):
    t = np.asarray(t, float)
    q = np.tile(quat_from_rotvec([0.2, 0.4, -0.3]), (len(t), 1))
    return q, np.tile([500.0, 900.0, 300.0], (len(t), 1))


class Sent:
    """An OutputStreams stand-in that keeps what is sent."""

    def __init__(self):
        self.log = {}

    def send(self, stream, t_s, **fields):
        self.log.setdefault(stream, []).append((t_s, fields))
        return len(self.log[stream]) - 1


def feed(motion, seconds, *, alignments=None, fix_delay_s=0.06, clock_offset_s=0.0, fixes=True, bad=(),
         quaternion_only=False, seed=2, gap=None, observations=False, fix_bias_mm=(0.0, 0.0, 0.0),
         background=False):
    """One tracker (ID 1, left hand) through an orientation and a fusion stage: IMU samples at 100 Hz,
    the marker's noisy positions at 60 Hz delivered ``fix_delay_s`` after their capture. Samples are
    stamped ``t - clock_offset_s`` (the tracker's clock); none of the fixes is taken in ``gap`` (t0, t1).
    With ``observations`` the stage takes the blobs too (two cameras' noisy pixels at 30 Hz each,
    delivered as late as the fixes), the fixes offset by ``fix_bias_mm``.
    Returns the stage, what it sent and the truth functions."""

    def enu(t):
        q, p = motion(t)
        return quat_multiply(W2E, q), quat_rotate(W2E, p / 1000.0)

    recording = simulate_imu(enu, seconds, MODEL, seed=seed)
    rng = np.random.default_rng(seed)
    tf = np.arange(0.0, seconds, 1.0 / CAMERA_HZ) + 0.003
    q, p = motion(tf)
    z = p + quat_rotate(q, LEVER) + rng.normal(0.0, NOISE_MM, (len(tf), 3)) + np.asarray(fix_bias_mm)
    ids = {"left_hand": 1}
    orientation = OrientationStage(ids, magnetometer={1: (recording.hard_iron, recording.soft_iron)})
    stage = FusionStage(ids, orientation, alignments=alignments, observations=observations,
                        background=background)
    out = Sent()
    events = [(t, 0, i) for i, t in enumerate(recording.t)]
    if fixes:
        seen = [gap is None or not gap[0] <= t < gap[1] for t in tf]
        events += [(t + fix_delay_s, 1, j) for j, t in enumerate(tf) if seen[j]]
    blobs = []
    if observations:
        for k, camera in enumerate(CAMERAS):
            tb = np.arange(0.0, seconds, 2.0 / CAMERA_HZ) + 0.007 + k / CAMERA_HZ
            qb, pb = motion(tb)
            uv = project_points(camera, pb + quat_rotate(qb, LEVER))
            uv = uv + rng.normal(0.0, PIXEL_NOISE_PX, uv.shape)
            blobs += [(t, camera, uv[j]) for j, t in enumerate(tb)]
        events += [(b[0] + fix_delay_s, 2, j) for j, b in enumerate(blobs)]
    for _, kind, i in sorted(events):
        if kind == 1:
            stage.on_fix("left_hand", tf[i], z[i], np.full(3, NOISE_MM))
            continue
        if kind == 2:
            stage.on_observation("left_hand", *blobs[i])
            continue
        gyr, acc = recording.gyr[i], recording.acc[i]
        if i in bad:
            gyr = np.full(3, np.nan)
        sample = ImuSample(1, float(recording.t[i] - clock_offset_s), acc, gyr, recording.mag_raw[i])
        if quaternion_only:
            sample = ImuSample(1, sample.timestamp_s, quaternion=np.array([1.0, 0.0, 0.0, 0.0]))
        orientation.on_event(sample, out)
        stage.on_event(sample, out)

    def marker(t):
        qt, pt = motion(t)
        return pt + quat_rotate(qt, LEVER)

    return stage, out, marker, motion


def poses(out):
    rows = out.log.get(POSE_STREAMS["left_hand"], [])
    t = np.array([r[0] for r in rows])
    return t, np.array([r[1]["xyz"] for r in rows]).reshape(-1, 3), np.array([r[1]["q"] for r in rows]), \
        [r[1]["flag"] for r in rows]


def angle_deg(q1, q2):
    d = quat_multiply(quat_conjugate(q2), q1)
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.atleast_2d(d)[:, 0]), 0.0, 1.0)))


@pytest.fixture(scope="module")
def reaching_run():
    return feed(reaching, REST_S + 18.0, clock_offset_s=0.012)


def test_a_self_alignment_in_its_own_process_finds_what_one_in_line_does(monkeypatch):
    """Real time fits in a worker process (the window's samples, fixes, blobs and their cameras sent
    there): the same fit as in line, where lockstep makes it."""
    from vreelab.live import fusion as live_fusion

    windows = []
    estimate = live_fusion._estimate

    def recorded(arrays, blobs=()):
        windows.append((arrays, blobs))
        return estimate(arrays, blobs)

    monkeypatch.setattr(live_fusion, "_estimate", recorded)
    stage, _, _, _ = feed(reaching, REST_S + 18.0, clock_offset_s=0.012, observations=True)
    monkeypatch.undo()  # (the worker is sent the module's own function)
    inline = stage.by_limb["left_hand"].alignment
    assert inline is not None and len(windows[-1][1]) >= live_fusion.MIN_BLOBS
    worker_stage = FusionStage({"left_hand": 1}, None, background=True)
    try:
        worker = worker_stage._pool.submit(estimate, *windows[-1]).result(timeout=300)
    finally:
        worker_stage.stop(None)
    assert worker.clock_offset_s == pytest.approx(inline.clock_offset_s, abs=1e-9)
    np.testing.assert_allclose(worker.enu_to_board, inline.enu_to_board, atol=1e-9)
    assert abs(inline.clock_offset_s - 0.012) < 0.002


def test_with_blobs_the_blend_steps_by_one_blobs_noise_at_the_marker():
    """The blend's step is one blob's noise at the marker (0.2 px at about 3 m over 1360 px: about
    0.5 mm), not the fixes' std (0.8 mm here; tens of mm for a while after a lost optical track)."""
    stage, _, marker, _ = feed(reaching, REST_S + 12.0, observations=True, alignments=GIVEN)
    tracker = stage.by_limb["left_hand"]
    position = marker(np.array([REST_S + 11.0]))[0]
    depths = [float(c.R[2] @ position + c.t[2]) for c in CAMERAS]
    assert tracker.step == pytest.approx(PIXEL_NOISE_PX * float(np.median(depths)) / K_PX[0][0], rel=0.2)
    assert tracker.step < 0.8 * NOISE_MM


def test_a_dead_alignment_worker_is_said_and_the_stage_aligns_in_line(monkeypatch):
    """The worker process dies during a fit (its future fails), then the pool refuses new jobs: the
    failure is the tracker's state until the next attempt, which is fitted in line."""
    import concurrent.futures
    from concurrent.futures.process import BrokenProcessPool

    class DyingPool:
        def __init__(self, *args, **kwargs):
            self.jobs = 0

        def submit(self, *args):
            self.jobs += 1
            if self.jobs > 1:
                raise BrokenProcessPool("a child process terminated abruptly")
            future = concurrent.futures.Future()
            future.set_exception(BrokenProcessPool("a child process terminated abruptly"))
            return future

        def shutdown(self, **kwargs):
            pass

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", DyingPool)
    errors = []
    original = FusionStage._aligned

    def aligned(self, tracker, t, result):
        if isinstance(result, str):
            errors.append(result)
        original(self, tracker, t, result)

    monkeypatch.setattr(FusionStage, "_aligned", aligned)
    stage, out, _, _ = feed(reaching, REST_S + 18.0, clock_offset_s=0.012, background=True)
    assert errors and "worker failed" in errors[0] and "BrokenProcessPool" in errors[0]
    assert stage._pool is None  # fitted in line after the pool refused
    assert stage.summary()["trackers"]["left_hand"]["state"] == "fusing"
    assert len(poses(out)[0]) > 0


def test_the_stage_aligns_itself_and_then_sends_at_the_imu_rate(reaching_run):
    stage, out, _, motion = reaching_run
    summary = stage.summary()["trackers"]["left_hand"]
    assert summary["state"] == "fusing" and summary["self_aligned"]
    alignment = imu_alignment_from_json(json.dumps(summary["alignment"]))
    # The goals: the ENU-to-board rotation within 1 degree, the clock offset within 2 ms.
    # The vertical (what the filter's gravity needs) is fitted; about the vertical the fit takes the
    # tracker's own filter's heading, whose error it inherits (and the heading reference cancels).
    up = quat_rotate(alignment.enu_to_board, [0.0, 0.0, 1.0])
    assert math.degrees(math.acos(min(1.0, up @ [0.0, 1.0, 0.0]))) < 1.0
    sent = out.log["quat/left_hand"]
    own = angle_deg(np.array([f["q"] for _, f in sent]),
                    quat_multiply(W2E, motion(np.array([t for t, _ in sent]) + 0.012)[0]))
    assert angle_deg(alignment.enu_to_board, TO_WORLD)[0] < np.median(own) + 1.0
    assert abs(alignment.clock_offset_s - 0.012) < 0.002
    t = poses(out)[0]
    # One pose per IMU sample from the alignment on (after align_s of samples).
    assert np.allclose(np.diff(t), 1.0 / MODEL.rate_hz, atol=1e-6)
    assert len(t) >= 2 * MODEL.rate_hz and t[-1] - t[0] == pytest.approx((len(t) - 1) / MODEL.rate_hz)


def test_the_fused_pose_follows_the_moving_marker_without_lag(reaching_run):
    _, out, marker, motion = reaching_run
    t, xyz, q, flags = poses(out)
    error = np.linalg.norm(xyz - marker(t), axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 2.0 * math.sqrt(3) * NOISE_MM
    # No lag: the error has no component along the velocity (a lag of d s leaves -v d).
    v = np.gradient(marker(t), t, axis=0)
    lag_s = -np.sum((xyz - marker(t)) * v) / np.sum(v * v)
    assert abs(lag_s) < 0.002, lag_s
    assert set(flags) == {"M"}  # the marker seen throughout
    # Orientation, sensor to world: within the alignment's and the heading reference's few degrees.
    assert np.percentile(angle_deg(q, motion(t)[0]), 95) < 3.0


#: The true alignment of the trackers in ``feed``.
GIVEN = {1: ImuAlignment(TO_WORLD, 0.0, LEVER, np.zeros(3), True, 1.0, np.zeros(3), False, 0.1, 0.001, 0.1,
                         100)}


def test_a_resting_tracker_stays_put():
    stage, out, marker, _ = feed(resting, 6.0, alignments=GIVEN)
    assert not stage.summary()["trackers"]["left_hand"]["self_aligned"]
    t, xyz, _, _ = poses(out)
    assert t[0] < 0.1  # a given alignment starts at the first fix
    late = t > 1.0
    assert np.linalg.norm(xyz[late].mean(axis=0) - marker(t[:1])[0]) < 0.5
    assert np.abs(xyz[late] - marker(t[late])).max() < 3.0 * NOISE_MM


def test_late_fixes_are_applied_at_their_time():
    """Fixes delivered 80 ms late give, once applied, the poses of fixes delivered on time."""
    on_time = poses(feed(reaching, REST_S + 4.0, fix_delay_s=0.0, alignments=GIVEN)[1])
    late = poses(feed(reaching, REST_S + 4.0, fix_delay_s=0.08, alignments=GIVEN)[1])
    assert len(late[0]) and on_time[0][0] <= late[0][0]
    # A pose is sent at its IMU sample, before the fixes of its last 80 ms have arrived: it differs
    # by what those fixes change, small next to the 1 mm noise; the filter's state after them is
    # the on-time one (vreelab.fusion's roll-back), so the differences do not add up.
    _, a, b = np.intersect1d(np.round(on_time[0], 6), np.round(late[0], 6), return_indices=True)
    difference = np.linalg.norm(on_time[1][a] - late[1][b], axis=1)
    assert np.median(difference) < NOISE_MM and np.max(difference[len(difference) // 2:]) < 5.0 * NOISE_MM


def test_after_a_gap_the_pose_snaps_back_in_steps_of_the_noise():
    """Through 1 s without fixes the pose drifts; when the marker is seen again the output walks
    back onto it in steps no larger than the fixes' noise (beyond its own motion), its reported std
    covering the part not yet shown."""
    gap = (REST_S + 2.0, REST_S + 3.0)  # while the reach starts: the filter's biases not settled yet
    stage, out, marker, _ = feed(reaching, REST_S + 4.5, alignments=GIVEN, gap=gap)
    t, xyz, _, _ = poses(out)
    error = xyz - marker(t)
    std = np.array(stage.trackers[1].position_std)
    after = (t >= gap[1]) & (t < gap[1] + 1.0)
    at_end = np.argmax(t >= gap[1])
    drift = np.linalg.norm(error[at_end])
    assert drift > 4.0 * NOISE_MM  # a snap in one step would be a jump
    steps = np.linalg.norm(np.diff(error, axis=0), axis=1)
    normal = (t[1:] > REST_S + 1.0) & (t[1:] < gap[0])
    assert np.max(steps[after[1:]]) <= NOISE_MM + np.max(steps[normal])
    recovered = after & (np.linalg.norm(error, axis=1) < 3.0 * NOISE_MM)
    assert recovered.any() and t[recovered][0] - gap[1] < 1.0
    # The output's offset from the filter is counted in its std: the error over it stays moderate.
    bound = 4.0 * np.linalg.norm(std[after], axis=1) + 3.0 * NOISE_MM
    assert np.all(np.linalg.norm(error[after], axis=1) < bound)


def test_with_observations_a_running_filter_takes_the_blobs_and_the_fixes_only_start_it():
    """Fixes 2 mm off in x (a bias the optical filter's smoothing could leave, within their gate) and
    true blobs: with ``observations`` the poses follow the blobs, without it the fixes."""
    bias = np.array([2.0, 0.0, 0.0])
    means = {}
    for observations in (False, True):
        stage, out, marker, _ = feed(reaching, REST_S + 4.0, alignments=GIVEN, fix_bias_mm=bias,
                                     observations=observations)
        t, xyz, _, flags = poses(out)
        late = t > 1.0
        means[observations] = (xyz[late] - marker(t[late])).mean(axis=0)
        skipped = stage.summary()["trackers"]["left_hand"]["skipped"]
        assert skipped["restarts"] == 0 and set(flags[np.argmax(late):]) == {"M"}
    np.testing.assert_allclose(means[False], bias, atol=0.3)
    np.testing.assert_allclose(means[True], np.zeros(3), atol=0.3)
    assert skipped["pixel_rejected"] <= 3  # of about 480 blobs (the gate's 1e-3)


def test_with_observations_the_clock_offset_is_refined_from_the_blobs():
    """A given alignment 6 ms off in its clock offset: the blobs' exposure times bring it back (the
    fixes alone hold it, FusionParameters.clock_offset_prior_std_s)."""
    refined = {}
    for observations in (False, True):
        stage, _, _, _ = feed(reaching, REST_S + 6.0, alignments=GIVEN, clock_offset_s=0.006,
                                     observations=observations)
        refined[observations] = stage.refined("left_hand")
    assert refined[False]["clock_offset_s"] == 0.0 and refined[False]["clock_offset_std_s"] == 0.0
    assert abs(refined[True]["clock_offset_s"] - 0.006) < 0.0015, refined[True]["clock_offset_s"]
    assert refined[True]["clock_offset_std_s"] < 0.0015


def test_bad_imu_samples_are_counted_and_the_pose_goes_on():
    bad = set(range(600, 700, 7))
    stage, out, marker, _ = feed(reaching, REST_S + 4.0, bad=bad, alignments=GIVEN)
    summary = stage.summary()["trackers"]["left_hand"]
    t, xyz, _, _ = poses(out)
    assert summary["state"] == "fusing"
    assert summary["skipped"]["imu_invalid"] == len([i for i in bad if i * 0.01 > t[0]])
    error = np.linalg.norm(xyz - marker(t), axis=1)
    assert np.all(np.isfinite(xyz)) and np.percentile(error, 95) < 5.0


def test_without_optical_fixes_nothing_is_fused_and_the_reason_is_given():
    stage, out, _, _ = feed(reaching, REST_S + 10.0, fixes=False)
    assert not out.log.get(POSE_STREAMS["left_hand"])
    assert stage.summary()["trackers"]["left_hand"]["state"].startswith("not aligned: ")
    # Quaternion-only trackers (a real tracker's Quat: stream) have nothing to fuse: counted.
    stage, out, _, _ = feed(reaching, 1.0, quaternion_only=True)
    assert stage.quaternion_only == 100 and not out.log.get(POSE_STREAMS["left_hand"])


def test_the_stage_refuses_bad_options():
    for name in ("align_s", "retry_s", "heading_period_s"):
        with pytest.raises(ValueError, match=name):
            FusionStage({"left_hand": 1}, None, **{name: 0.0})
    for name, value in (("observations", "yes"), ("pixel_std_px", 0.0), ("pixel_std_px", math.nan)):
        with pytest.raises(ValueError, match=name):
            FusionStage({"left_hand": 1}, None, **{name: value})


# --------------------------------------------------------------- track: the Pose: streams end to end

SECONDS = 6.5
FUSION = {"align_s": 4.0}


@pytest.fixture(scope="module")
def fused_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fusion") / "run"
    base = find_free_base()
    arrived = []
    lock = threading.Lock()

    def collect(port, message, arrival_us):
        with lock:
            arrived.append((port, message))

    with Receiver(base_port=base, on_message=collect) as receiver:
        result = track("sim", seconds=SECONDS, lockstep=True, seed=3, base_port=base, record=folder,
                       fusion=FUSION, details=True)
        time.sleep(0.3)
        summary = receiver.summary()
    return {"result": result, "arrived": arrived, "summary": summary, "base": base, "folder": folder}


def test_track_sends_the_fused_poses_on_their_ports(fused_run):
    result, details = fused_run["result"]
    base = fused_run["base"]
    fusing = [limb for limb, v in result["fusion"]["trackers"].items() if v["state"] == "fusing"]
    assert fusing, result["fusion"]
    for limb in fusing:
        stream = POSE_STREAMS[limb]
        assert result["ports"][stream] == STREAM_PORTS[stream] - 2000 + base
        figures = fused_run["summary"]["ports"][str(result["ports"][stream])]
        assert figures["stream"] == stream and figures["received"] == result["streams_sent"][stream]
        assert figures["lost"] == 0 and figures["malformed"]["total"] == 0
        entry = result["streams"][stream]
        assert entry["error_mm"]["rms"] < 5.0, (limb, entry)
        # One per IMU sample since the start: the fused stream's rate is the trackers' (100 Hz).
        t = np.array([m.t_s for m in details["log"][stream]])
        assert np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-4)
        assert len(details["fusion"]["position_std_mm"][limb]) == len(t)
    kinds = {type(m).__name__ for _, m in fused_run["arrived"]}
    assert kinds == {"Pos", "Quat", "Hand", "Pose"}


def test_the_fused_streams_are_recorded_and_replayed_exactly(fused_run, tmp_path):
    folder = fused_run["folder"]
    table = pd.read_csv(folder / "outputs.csv", dtype=str, keep_default_na=False)
    result, _ = fused_run["result"]
    for limb in LIMBS:
        stream = POSE_STREAMS[limb]
        assert (table["stream"] == stream).sum() == result["streams_sent"].get(stream, 0)
    replay = tmp_path / "replay"
    track(str(folder), seconds=None, lockstep=True, base_port=find_free_base(), record=replay)
    assert (folder / "outputs.csv").read_bytes() == (replay / "outputs.csv").read_bytes()


def test_track_without_fusion_sends_no_pose():
    result = track("sim", seconds=0.5, lockstep=True, seed=3, base_port=find_free_base(), fusion=False)
    assert "fusion" not in result and not any(s.startswith("pose/") for s in result["streams_sent"])
    with pytest.raises(ValueError, match="fusion"):
        track("sim", seconds=0.5, lockstep=True, seed=3, fusion={"window": 3})


def test_the_track_summary_names_the_fused_streams_and_each_trackers_state(fused_run):
    from vreelab.cli.track import summary_text

    result, _ = fused_run["result"]
    text = summary_text(result)
    assert "fusion: left_hand " in text
    assert any(line.lstrip().startswith("pose/") for line in text.splitlines())
