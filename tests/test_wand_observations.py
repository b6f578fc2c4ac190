"""The simulated wand session and the wand's labelled 2-D observations, against the simulator's truth."""

from __future__ import annotations

import itertools
from dataclasses import replace

import cv2
import numpy as np
import pytest

from vreelab.calibration import WandObservations, calibrate_wand, steady_timestamps, wand_observations
from vreelab.camera import project_points
from vreelab.experiments.optical import interference_masks
from vreelab.optical import default_volume, epipolar_distance_px, inside_volume
from vreelab.sim import SimParameters, Wand
from vreelab.sim.scenes import SCENES, WAND_MARKERS, build_scene, wand_positions
from vreelab.sim.timing import frame_schedule
from vreelab.sources.simulator import SimulatedWall

SEED = 3
SECONDS = 2.0


def _perturbed(cameras, degrees=1.0, mm=10.0, seed=0):
    """The cameras turned by ``degrees`` about a random axis and moved by ``mm``."""
    rng = np.random.default_rng(seed)
    out = []
    for camera in cameras:
        axis = rng.normal(size=3)
        turn, _ = cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(degrees))
        shift = rng.normal(size=3)
        R = turn @ camera.R
        out.append(replace(camera, R=R, t=-R @ (camera.center + shift / np.linalg.norm(shift) * mm)))
    return out


def _truth(wall, obs):
    """Per row: the true projections (2 LEDs labelled A, B -> 2 true markers), the true
    exposure time of each blob (simulation clock), and whether A is the simulator's ``wand_b``."""
    cameras = {c.name: c for c in wall.cameras}
    swapped, error, times = [], [], []
    for i in range(len(obs)):
        name = obs.camera_names[obs.camera[i]]
        sim_camera, truth = wall._sim_camera(name), wall.truth(name, int(obs.frame[i]))
        lines = sim_camera.line_index(np.round(obs.uv[i, :, 1]), np.round(obs.uv[i, :, 0]))
        t = truth.exposure_start_s + lines * truth.line_time_s + 0.5 * truth.exposure_s
        # Each blob's LEDs at that blob's time: proj[j, m] = marker m at blob j's time.
        proj = np.stack([project_points(cameras[name], wall.marker_positions([tj])[0]) for tj in t])
        straight = np.linalg.norm(obs.uv[i] - proj[[0, 1], [0, 1]], axis=1)
        crossed = np.linalg.norm(obs.uv[i] - proj[[0, 1], [1, 0]], axis=1)
        swap = crossed.sum() < straight.sum()
        swapped.append(swap)
        error.append(crossed if swap else straight)
        times.append(t)
    return np.array(swapped), np.array(error), np.array(times)


@pytest.fixture(scope="module")
def session():
    wall = SimulatedWall("wand", seconds=SECONDS, seed=SEED)
    ir = [c for c in wall.cameras if c.role == "ir"]
    masks = interference_masks(SEED)
    start = _perturbed(ir, seed=SEED)
    obs = wand_observations(start, wall.frames(), masks)
    return wall, ir, obs, _truth(wall, obs)


# --- the scene --------------------------------------------------------------------------------

def test_wand_scene_is_listed_and_has_two_leds():
    assert "wand" in SCENES
    scene = build_scene("wand")
    assert scene.kind == "markers" and scene.marker_names == WAND_MARKERS == ("wand_a", "wand_b")
    assert scene.positions(np.array([0.0, 1.0])).shape == (2, 2, 3)


def test_wand_length_is_constant_and_the_parameter():
    t = np.arange(0.0, 60.0, 1 / 30)
    for length in (500.0, 300.0):
        params = SimParameters(wand=Wand(length_mm=length))
        points = wand_positions(params, seed=1)(t)
        np.testing.assert_allclose(np.linalg.norm(points[:, 1] - points[:, 0], axis=1), length, atol=1e-9)
    assert Wand().length_mm == 500.0


def test_wand_path_stays_in_the_volume_at_hand_speed_and_turns_every_way():
    params = SimParameters()
    t = np.arange(0.0, 60.0, 1 / 30)
    points = wand_positions(params, seed=2)(t)
    box = np.asarray(params.wand.center_box_mm)
    center = points.mean(axis=1)
    assert np.all(center >= box[:, 0]) and np.all(center <= box[:, 1])
    cameras = [c.camera for c in SimulatedWall("wand", seconds=0.1, seed=2).ir_cameras]
    assert inside_volume(points.reshape(-1, 3), default_volume(cameras)).all()
    speed = np.linalg.norm(np.diff(center, axis=0), axis=1) * 30
    assert 500.0 < np.sqrt(np.mean(speed**2)) < 1500.0
    axis = points[:, 1] - points[:, 0]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # The wand points nearly along each world axis at some time (its length constrains all).
    assert np.all(np.abs(axis).max(axis=0) > 0.85)


def test_wand_path_is_deterministic_by_seed():
    t = np.linspace(0.0, 10.0, 50)
    a, b, c = (wand_positions(seed=s)(t) for s in (4, 4, 5))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 100.0


def test_wand_parameters_are_checked():
    with pytest.raises(ValueError, match=r"wand\.length_mm"):
        wand_positions(SimParameters(wand=Wand(length_mm=-1.0)))
    with pytest.raises(ValueError, match=r"wand\.center_box_mm"):
        wand_positions(SimParameters(wand=Wand(center_box_mm=((0, 1), (0, 1)))))


# --- the observations -------------------------------------------------------------------------

def test_centroids_agree_with_the_truth(session):
    _, _, obs, (_, error, _) = session
    assert isinstance(obs, WandObservations)
    # Weighted centroids of a 15 mm sphere: a few hundredths of a pixel (the rolling shutter
    # and the motion blur are in the truth's exposure time); spots cut by the border or a mask
    # (biased by up to 3 px) are dropped, so no row is off by half a pixel.
    assert np.median(error) < 0.05
    assert error.max() < 0.5
    # Most two-blob frames make it into a set (at least half of all frames).
    assert obs.stats["kept"] >= 0.5 * obs.stats["frames"]
    assert obs.uv.shape == (len(obs), 2, 2) and obs.times.shape == (len(obs), 2)


def test_labels_are_the_same_led_in_every_camera_and_over_time(session):
    _, _, obs, (swapped, _, _) = session
    for rows in obs.groups():
        assert len(set(obs.camera[rows])) == len(rows) >= 2
        assert len(set(swapped[rows])) == 1
        assert np.ptp(obs.group_time_s[rows]) == 0
    for segment in np.unique(obs.segment):
        assert len(set(swapped[obs.segment == segment])) == 1
    # A short session with 4 cameras is one family of tracks.
    assert (obs.segment == 0).mean() > 0.9


def test_blob_times_are_the_rolling_shutter_exposures(session):
    _, _, obs, (_, _, times) = session
    # The host clock's delay is known up to the timestamp jitter (2 ms std, Timing).
    assert np.median(np.abs(obs.times - times)) < 0.004
    # Frames of one set are close in time: within half a frame period plus the readout.
    for rows in obs.groups():
        assert np.ptp(obs.times[rows]) < 0.5 / 30 + 0.9 / 30


def test_observations_are_deterministic():
    def run():
        wall = SimulatedWall("wand", seconds=0.6, seed=SEED)
        return wand_observations([c for c in wall.cameras if c.role == "ir"], wall.frames(),
                                 interference_masks(SEED, seconds=0.2))

    a, b = run(), run()
    assert len(a) > 0
    for name in ("camera", "frame", "uv", "times", "group", "segment"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_bad_input_names_the_parameter(session):
    wall, ir, _, _ = session
    with pytest.raises(ValueError, match="frames"):
        wand_observations(ir, [])
    with pytest.raises(ValueError, match="cameras"):
        wand_observations(ir[:1], wall.frames())
    with pytest.raises(ValueError, match="cameras"):
        wand_observations([ir[0], replace(ir[1], R=None, t=None)], [])
    with pytest.raises(ValueError, match="epipolar_gate_px"):
        wand_observations(ir, [], epipolar_gate_px=0.0)
    with pytest.raises(ValueError, match="frames"):
        wand_observations([replace(c, name=c.name + "-x") for c in ir], wall.frames())


def test_a_recording_gives_the_same_observations(tmp_path):
    from vreelab.sources.recording import read_recording, record_simulation

    wall = SimulatedWall("wand", seconds=0.3, seed=SEED)
    record_simulation(wall, tmp_path / "wand")
    recording = read_recording(tmp_path / "wand")
    masks = interference_masks(SEED, seconds=0.2)
    direct = wand_observations([c for c in wall.cameras if c.role == "ir"], wall.frames(), masks)
    read = wand_observations([c for c in recording.cameras if c.role == "ir"], recording.frames(), masks)
    assert len(direct) > 0
    np.testing.assert_array_equal(read.uv, direct.uv)
    np.testing.assert_allclose(read.times, direct.times, atol=1e-9)


def test_moving_to_the_set_time_brings_the_cameras_into_epipolar_agreement(session):
    _, ir, obs, _ = session

    moved = obs.uv_at_group_time()
    raw, compensated = [], []
    for rows in obs.groups():
        for a, b in itertools.pairwise(rows):
            ca, cb = ir[obs.camera[a]], ir[obs.camera[b]]
            raw.append(np.diag(epipolar_distance_px(ca, cb, obs.uv[a], obs.uv[b])))
            compensated.append(np.diag(epipolar_distance_px(ca, cb, moved[a], moved[b])))
    # With the true cameras, what is left is the wand's motion between exposures.
    assert np.median(compensated) < 0.5 * np.median(raw)
    assert np.median(compensated) < 1.0


# --- the frame clock ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(4))
def test_a_steady_webcam_clock_is_recovered_from_its_jittery_timestamps(seed):
    schedule = frame_schedule(60.0, SimParameters(), np.random.default_rng(seed))
    index = np.flatnonzero(schedule.delivered)
    stamps = schedule.timestamp_s[index]
    smoothed, steady = steady_timestamps(index, stamps)
    assert steady
    # Against the true exposure clock plus the (unknown but constant) host offset and mean delay.
    truth = schedule.exposure_start_s[index]
    raw_error = stamps - truth - np.mean(stamps - truth)
    error = smoothed - truth - np.mean(smoothed - truth)
    # The delivery jitter averaged over a 61-frame line: about sqrt(61) = 8 times smaller.
    assert np.sqrt(np.mean(error**2)) < 0.25 * np.sqrt(np.mean(raw_error**2))


@pytest.mark.parametrize("cameras_on_host", [3, 4])
def test_a_crowded_usb_host_clock_is_not_smoothed(cameras_on_host):
    # Thesis Ch. 7: from three webcams on one host the frame rate wanders; a line would be far off.
    schedule = frame_schedule(30.0, SimParameters(), np.random.default_rng(0),
                              cameras_on_host=cameras_on_host)
    index = np.flatnonzero(schedule.delivered)
    smoothed, steady = steady_timestamps(index, schedule.timestamp_s[index])
    assert not steady
    np.testing.assert_array_equal(smoothed, schedule.timestamp_s[index])


def test_frame_numbers_that_skip_a_drop_without_counting_it_are_not_smoothed():
    # A source that numbers only the delivered frames: a dropped frame is a 33 ms step.
    schedule = frame_schedule(20.0, SimParameters(), np.random.default_rng(1))
    delivered = schedule.delivered.copy()
    delivered[[150, 400]] = False
    stamps = schedule.timestamp_s[delivered]
    assert steady_timestamps(np.flatnonzero(delivered), stamps)[1]
    assert not steady_timestamps(np.arange(len(stamps)), stamps)[1]


def test_timestamps_in_any_order_and_too_few_frames():
    rng = np.random.default_rng(5)
    index = np.arange(200)
    stamps = 1.7e9 + index / 30.0 + np.abs(rng.normal(0, 0.002, 200))
    order = rng.permutation(200)
    smoothed, steady = steady_timestamps(index[order], stamps[order])
    reference, _ = steady_timestamps(index, stamps)
    assert steady
    np.testing.assert_allclose(smoothed, reference[order], rtol=0, atol=1e-9)
    few, steady = steady_timestamps(index[:20], stamps[:20])
    assert not steady and np.array_equal(few, stamps[:20])


def test_the_smoothed_clock_brings_the_bundle_to_the_centroid_noise(session):
    # The rendered session: with the raw timestamps (2 ms delivery jitter) the LEDs are moved to
    # the set's time with the wrong times; with the smoothed clock the residuals fall to the
    # centroid level, and taking the sets as one instant is far worse than either.
    wall, ir, obs, _ = session
    assert all(obs.stats["steady_clock"].values())
    start = _perturbed(ir, seed=SEED)
    raw = wand_observations(start, wall.frames(), interference_masks(SEED), smooth_timestamps=False)
    after = {}
    for label, observations, timing in (("smoothed", obs, "motion"), ("raw", raw, "motion"),
                                        ("one instant", obs, "as-is")):
        result = calibrate_wand(start, wall.params.wand.length_mm, observations, timing=timing)
        after[label] = float(np.nanmedian(result.reprojection_error_px_after))
    assert after["smoothed"] < 0.5 * after["raw"] < 0.5 * after["one instant"], after
    assert after["smoothed"] < 0.15, after
