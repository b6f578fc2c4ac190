"""SimulatedClimb: a simulated climber's IR frames, RGB hand regions and IMU samples, against the truth."""

import numpy as np
import pytest

from vreelab.camera import project_points
from vreelab.conventions import HAND_INDICES, HANDS, LIMBS
from vreelab.rotations import quat_conjugate, quat_from_rotvec, quat_multiply
from vreelab.sim.hand import climber_hands, decode_window
from vreelab.sources import Frame, ImuSample, SimulatedClimb, SimulatedWall
from vreelab.sources.climb import _render_task

SECONDS = 1.2


@pytest.fixture(scope="module")
def climb():
    return SimulatedClimb(seconds=SECONDS, seed=3)


@pytest.fixture(scope="module")
def events(climb):
    return list(climb.events())


def _key(event):
    if isinstance(event, Frame):
        return ("frame", event.camera, event.index, event.timestamp_s, event.origin)
    return ("imu", event.tracker, event.timestamp_s)


def test_events_in_time_order_and_deterministic(climb, events):
    times = np.array([e.timestamp_s for e in events])
    assert np.all(np.diff(times) >= 0)
    again = SimulatedClimb(seconds=SECONDS, seed=3)
    for mine, other in zip(climb._schedule(), again._schedule(), strict=True):
        np.testing.assert_array_equal(mine, other)
    first = [e for e in events if isinstance(e, Frame)][:6]
    for event in first:
        if event.camera.endswith("rgb"):
            mine = next(w["frame"] for w in again.rgb_windows(event.camera, event.index)
                        if w["frame"].origin == event.origin)
        else:
            mine = again.ir_frame(event.camera, event.index)
        np.testing.assert_array_equal(mine.image, event.image)
    kinds = {type(e).__name__ + ("" if isinstance(e, ImuSample) else e.camera) for e in events}
    assert kinds == {"ImuSample"} | {f"Frame{c.name}" for c in climb.cameras}


def test_ir_frames_equal_simulated_wall(climb, events):
    wall = SimulatedWall("climber", SECONDS, 3)
    ir = {(e.camera, e.index): e for e in events if isinstance(e, Frame) and not e.camera.endswith("rgb")}
    delivered = {(name, int(i)) for name, schedule in wall.schedules.items()
                 for i in np.flatnonzero(schedule.delivered)}
    assert set(ir) == delivered
    for name, index in sorted(delivered)[::15]:
        frame = wall.render_frame(name, index)
        mine = ir[name, index]
        assert mine.timestamp_s == frame.timestamp_s and mine.origin == (0, 0)
        np.testing.assert_array_equal(mine.image, frame.image)
    assert [c.name for c in climb.cameras] == [c.name for c in wall.cameras] + ["left-rgb", "right-rgb"]
    assert climb.cameras[0].timing == wall.cameras[0].timing
    assert climb.marker_names == LIMBS and climb.tracker_ids == dict(zip(LIMBS, (1, 2, 3, 4), strict=True))


def test_prepared_playback_equals_rendering_on_the_fly():
    on_the_fly = SimulatedClimb(seconds=0.3, seed=5)
    prepared = SimulatedClimb(seconds=0.3, seed=5)
    calls = []
    prepared.prepare(progress=lambda done, total: calls.append((done, total)), processes=2)
    assert calls[-1][0] == calls[-1][1] > 0
    a, b = list(on_the_fly.events()), list(prepared.events())
    assert [_key(e) for e in a] == [_key(e) for e in b]
    frames = [(x, y) for x, y in zip(a, b, strict=True) if isinstance(x, Frame)]
    assert any(x.camera.endswith("rgb") for x, _ in frames)
    for x, y in frames:
        np.testing.assert_array_equal(x.image, y.image)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, ImuSample):
            np.testing.assert_array_equal(np.concatenate([x.acc, x.gyr, x.mag]),
                                          np.concatenate([y.acc, y.gyr, y.mag]))


def test_rgb_regions_hold_the_true_hand_and_none_for_hidden_hands(climb):
    seen = hidden = 0
    for camera in climb.cameras[4:]:
        for index in range(0, len(climb.rgb_schedules[camera.name].timestamp_s), 4):
            windows = climb.rgb_windows(camera.name, index)
            t = float(climb.rgb_schedules[camera.name].exposure_start_s[index])
            markers = climb.marker_positions(t)[0]
            blocked = climb.wall.scene.occlusion(t, camera.center[None])[0]
            hands = {w["hand"]: w for w in windows}
            for side, limb in zip(HANDS, HAND_INDICES, strict=True):
                if blocked[limb]:
                    assert side not in hands
                    hidden += 1
                    continue
                uv = project_points(camera, markers[limb])
                w, h = camera.image_size
                if not (0 <= uv[0] < w and 0 <= uv[1] < h):
                    assert side not in hands
                    continue
                window = hands[side]
                frame = window["frame"]
                x0, y0 = frame.origin
                inside = uv - (x0, y0)
                height, width = frame.image.shape[:2]
                assert 0 <= inside[0] < width and 0 <= inside[1] < height
                # The region holds the true window with room on every side.
                bx0, by0, bx1, by1 = window["box"]
                assert x0 < bx0 and y0 < by0 and x0 + width > bx1 and y0 + height > by1
                # The rendered hand's skin lies around the marker.
                truth = window["truth"]
                assert truth.mask.any()
                assert np.hypot(*(truth.palm_center - inside)) < 0.5 * width
                openness = climb.hand_openness(t)[0, HANDS.index(side)]
                assert truth.openness == pytest.approx(openness, abs=1e-12)
                assert frame.image.shape[2] == 3 and frame.timestamp_s == \
                    climb.rgb_schedules[camera.name].timestamp_s[index]
                seen += 1
    assert seen > 20 and hidden > 0


def test_imu_samples_at_the_rate_and_integrate_to_the_truth(climb, events):
    samples = [e for e in events if isinstance(e, ImuSample)]
    for tracker in (1, 2, 3, 4):
        t = np.array([s.timestamp_s for s in samples if s.tracker == tracker])
        np.testing.assert_allclose(np.diff(t), 1 / 100.0, rtol=1e-9)
        assert 0 <= t[0] < 0.01 and t[-1] < SECONDS and len(t) == pytest.approx(SECONDS * 100, abs=1)
    # Gyro-only dead reckoning over 0.5 s, where a tracker turns most, against the true orientation.
    def turn_deg(q0, q1):
        delta = quat_multiply(quat_conjugate(q1), q0)
        return np.degrees(2 * np.arcsin(min(1.0, np.linalg.norm(delta[1:]))))

    n = 50
    stamps = {k: np.array([s.timestamp_s for s in samples if s.tracker == k]) for k in (1, 2, 3, 4)}

    def turned_in(tracker, start):
        return turn_deg(*climb.orientations(stamps[tracker][[start, start + n - 1]])[:, tracker - 1])

    tracker, start = max(((k, i) for k in (1, 2, 3, 4) for i in range(0, len(stamps[k]) - n, 5)),
                         key=lambda pair: turned_in(*pair))
    mine = [s for s in samples if s.tracker == tracker]
    span = mine[start:start + n]
    t = np.array([s.timestamp_s for s in span])
    truth = climb.orientations(t)[:, tracker - 1]
    q = truth[0]
    for k in range(1, len(span)):
        rate = 0.5 * (span[k - 1].gyr + span[k].gyr)
        q = quat_multiply(q, quat_from_rotvec(rate * (t[k] - t[k - 1])))
    angle, turned = turn_deg(q, truth[-1]), turn_deg(truth[0], truth[-1])
    assert turned > 10.0
    assert angle < 1.5  # gyro bias (<= ~1 deg/s, FXAS21002C) and noise over 0.5 s
    # The raw magnetometer with the true calibration gives the Earth field's strength.
    calibration = climb.magnetometer_calibrations[LIMBS[tracker - 1]]
    field = np.linalg.norm(calibration.apply(np.array([s.mag for s in mine])), axis=1)
    np.testing.assert_allclose(field.mean(), calibration.field_ut, rtol=0.02)


def test_outage_delivers_nothing_in_the_interval_and_resumes():
    climb = SimulatedClimb(seconds=1.5, seed=3, outages={"left-high": (0.4, 0.9), "right-rgb": (0.2, 0.6)})
    times, kinds, sources, _ = climb._schedule()
    frames = {}
    for name, kind, source in (("left-high", 0, 0), ("right-rgb", 1, 1)):
        frames[name] = times[(kinds == kind) & (sources == source)]
    stamps = frames["left-high"]
    assert not np.any((stamps >= 0.4) & (stamps < 0.9))
    assert np.any(stamps < 0.4) and np.any(stamps >= 0.9)
    rgb = frames["right-rgb"]
    assert not np.any((rgb >= 0.2) & (rgb < 0.6)) and np.any(rgb >= 0.6)
    with pytest.raises(ValueError, match="outages"):
        SimulatedClimb(seconds=1.0, outages={"middle-high": (0, 1)})
    with pytest.raises(ValueError, match="outages"):
        SimulatedClimb(seconds=1.0, outages={"left-high": (1.0, 0.5)})


def test_batched_renders_equal_one_frame_at_a_time():
    """prepare's batches (motion, occlusion and hands of many frames in one pass, windows of a
    still scene kept) give each frame's own render bit for bit."""
    climb = SimulatedClimb(seconds=1.0, seed=7)
    wall, scene = climb.wall, climb.wall.scene
    fresh = SimulatedWall("climber", 1.0, 7)
    for camera in ("left-high", "right-low"):
        delivered = [int(i) for i in np.flatnonzero(wall.schedules[camera].delivered)][:24]
        for index, layers in zip(delivered, wall.frame_layers_many(camera, delivered), strict=True):
            alone = fresh.frame_layers(camera, index)
            assert layers[0] == alone[0] and len(layers[1]) == len(alone[1])
            for (y0, x0, block), (y1, x1, other) in zip(layers[1], alone[1], strict=True):
                assert (y0, x0) == (y1, x1)
                np.testing.assert_array_equal(block, other)
            np.testing.assert_array_equal(wall.compose_frame(camera, index, layers).image,
                                          fresh.render_frame(camera, index).image)
    # Scenes of many instants at once.
    t = np.array([0.1, 0.35, 0.35, 0.8])
    viewpoints = np.array([c.center for c in climb.cameras])
    hidden = scene.occlusion(t, viewpoints)
    for k, tk in enumerate(t):
        np.testing.assert_array_equal(hidden[k], scene.occlusion(float(tk), viewpoints))
        for side, state in climber_hands(scene.climber, t)[k].items():
            one = scene.hands(float(tk))[side]
            for name in ("wrist_mm", "elbow_mm", "hand_axis", "dorsal", "marker_mm", "velocity_mm_s"):
                np.testing.assert_array_equal(getattr(state, name), getattr(one, name))
            assert state.openness == one.openness
    # RGB batches (a second pass over the same frames answers from the windows kept) against
    # regions rendered by a fresh climb, one at a time.
    other = SimulatedClimb(seconds=1.0, seed=7)
    indices = list(range(0, 30, 2))
    for _ in range(2):
        for index, windows in _render_task(climb, ("rgb", "left-rgb", indices)):
            alone = other.rgb_windows("left-rgb", index)
            assert [w["hand"] for w in windows] == [w["hand"] for w in alone]
            for window, one in zip(windows, alone, strict=True):
                assert window["origin"] == one["frame"].origin and window["box"] == one["box"]
                np.testing.assert_array_equal(decode_window(window["encoded"]), one["frame"].image)
    # A still climber gives equal light in the windows of successive frames, different noise;
    # the window kept gives the fresh render's bytes.
    box = next(w for w in climb.rgb_windows("left-rgb", 0) if w["hand"] == "left")["box"]
    hands = [scene.hands(-1.0)[side] for side in HANDS]
    renderer = climb.hand_renderers["left-rgb"]
    (first, truths), (second, again) = renderer.render_encoded_many(
        hands, [box, box], [np.random.default_rng(1), np.random.default_rng(2)])
    (kept, _), = renderer.render_encoded_many(hands, [box], [np.random.default_rng(1)])
    fresh_bytes, fresh_truths = other.hand_renderers["left-rgb"].render_encoded(hands, box,
                                                                               np.random.default_rng(1))
    np.testing.assert_array_equal(first, kept)
    np.testing.assert_array_equal(first, fresh_bytes)
    np.testing.assert_array_equal(truths[0].mask, fresh_truths[0].mask)
    np.testing.assert_array_equal(truths[0].mask, again[0].mask)
    assert truths[0].mask.any()
    a, b = decode_window(first).astype(int), decode_window(second).astype(int)
    assert not np.array_equal(a, b) and abs(a.mean() - b.mean()) < 0.5  # the noise's mean is 0


def test_trackers_were_switched_on_at_rest_before_the_session():
    climb = SimulatedClimb(seconds=1.0, seed=3, still_s=2.0)
    history = climb.imu_history()
    events = [e for e in climb.events() if isinstance(e, ImuSample)]
    assert history and all(s.timestamp_s < 0 for s in history)
    assert all(e.timestamp_s >= 0 for e in events)
    # Together they are every sample of every tracker, 2 s before the session included.
    for k, recording in enumerate(climb.imu_recordings):
        mine = [s for s in history + events if s.tracker == k + 1]
        assert len(mine) == len(recording.t)
        assert min(s.timestamp_s for s in mine) == pytest.approx(-2.0, abs=1.0 / climb.imu_rate_hz)
        rest = np.array([s.gyr for s in mine if s.timestamp_s < 0])
        # At rest the gyroscope reads its bias and noise: no turn beyond the datasheet's bias.
        assert np.all(np.abs(rest.mean(axis=0)) <= climb.params.imu.gyr_bias_rad_s + 0.01)
        acc = np.linalg.norm([s.acc for s in mine if s.timestamp_s < 0], axis=1)
        assert np.std(acc) < 0.05 and abs(np.mean(acc) - 9.81) < 0.5


def test_an_rgb_frame_without_a_hand_is_an_empty_region():
    climb = SimulatedClimb(seconds=2.0, seed=2)
    frames = [e for e in climb.events() if isinstance(e, Frame) and e.camera.endswith("rgb")]
    for name, schedule in climb.rgb_schedules.items():
        delivered = {int(i) for i in np.flatnonzero(schedule.delivered)}
        assert {f.index for f in frames if f.camera == name} == delivered
    empty = [f for f in frames if f.image.size == 0]
    for frame in empty:
        assert frame.image.shape == (0, 0, 3) and not climb.rgb_windows(frame.camera, frame.index)


def test_marker_views_count_the_cameras_that_see_a_marker():
    climb = SimulatedClimb(seconds=2.0, seed=0)
    wall = climb.wall
    mid = 0.5 * climb.params.camera.frame_period_s * climb.params.camera.readout_fraction
    for sim_camera in wall.ir_cameras:
        camera = sim_camera.camera
        width, height = camera.image_size
        for index in range(0, 50, 7):
            truth = wall.truth(sim_camera.name, index)
            t = truth.exposure_start_s + mid  # where the truth decides visibility
            views = climb.marker_views([t])[0]
            uv = project_points(camera, climb.marker_positions([t])[0])
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
            # Seen by this camera: at least one view; hidden from it: at most the other three.
            assert np.all(views[truth.visible & inside] >= 1)
            assert np.all(views[~truth.visible] <= len(wall.ir_cameras) - 1)
    t = np.linspace(0.1, 1.9, 20)
    views = climb.marker_views(t)
    assert views.shape == (20, 4) and views.min() >= 0 and views.max() <= 4
