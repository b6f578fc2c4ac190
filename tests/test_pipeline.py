import json
import math

import numpy as np
import pytest

from vreelab.camera import exposure_time
from vreelab.cli import main
from vreelab.datasets import data_path
from vreelab.experiments import rotating_platform, track_scene
from vreelab.optical import (
    AllocationParameters,
    KalmanParameters,
    SingleMarkerAllocator,
    pair_frames,
)
from vreelab.sources.simulator import SimulatedWall


def single_marker():
    # A circle at constant speed: no velocity decay (that is for climbing moves).
    kalman = KalmanParameters(velocity_time_constant_s=math.inf)
    return SingleMarkerAllocator(AllocationParameters(kalman=kalman))


@pytest.fixture(scope="module")
def platform():
    return rotating_platform("platform-horizontal", 3.0, seed=1)


def test_async_tracking_of_the_platform_beats_the_thesis_pairing(platform):
    marker = platform["async"]["names"][0]
    scaat = platform["async"]["limbs"][marker]
    paired = platform["paired"]["limbs"][marker]
    assert scaat["tracked_fraction"] > 0.95
    assert scaat["error"]["rms_mm"] < 3.0  # 1 m/s, unsynchronised cameras (phases within a frame period)
    assert scaat["error"]["rms_mm"] < paired["measured_error"]["rms_mm"]
    # The statistics are those of the outputs against the truth at their times.
    run = platform["async"]
    keep = run["settled"]
    e = np.linalg.norm(run["positions"][keep, 0] - run["truth"][keep, 0], axis=1)
    np.testing.assert_allclose(scaat["error"]["rms_mm"], np.sqrt(np.nanmean(e**2)))
    wall = SimulatedWall("platform-horizontal", seconds=3.0, seed=1)
    np.testing.assert_allclose(run["truth"], wall.marker_positions(run["t"]))


def test_paired_tracker_doubles_the_rate_with_midframe_predictions(platform):
    run = platform["paired"]
    flags = list(run["flags"][10:, 0])
    assert set(flags[1::2]) == {"P"}  # every second output is the mid-frame prediction
    assert flags[::2].count("M") > 0.95 * len(flags[::2])
    t = run["t"]
    assert np.all(np.diff(t[1::2] - t[0::2]) < 0.02)
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert 50 < rate < 70  # frame sets at about 30 Hz, outputs at about 60 Hz
    measured = run["limbs"][run["names"][0]]["rate_hz"]
    assert measured == pytest.approx(np.sum(run["flags"][:, 0] == "M") / 3.0)
    assert 25 < measured < 35


def test_async_tracker_keeps_the_climbers_four_limbs_apart():
    run = track_scene("climber", 6.0, seed=1, settle_s=1.0)
    keep = run["settled"]
    e = np.linalg.norm(run["positions"][keep] - run["truth"][keep], axis=2)
    tracked = np.isfinite(run["positions"][keep][..., 0])
    assert tracked.mean() > 0.9
    # A swapped or misallocated limb would be off by hundreds of mm.
    assert np.nanpercentile(e, 99) < 30.0
    assert np.sqrt(np.nanmean(e**2)) < 5.0
    assert set(run["stages_ms"]) >= {"blobs", "kalman"}
    for k, limb in enumerate(run["names"]):
        figures = run["limbs"][limb]
        np.testing.assert_allclose(figures["tracked_fraction"], tracked[:, k].mean())
        assert figures["error"]["rms_mm"] < 5.0


def test_track_scene_reports_progress_in_frames():
    calls = []
    run = track_scene("platform-vertical", 0.3, seed=2, tracker="paired", allocator=single_marker(),
                      progress=lambda done, total: calls.append((done, total)))
    total = calls[-1][1]
    assert calls == [(k, total) for k in range(1, total + 1)]
    assert total > 30  # four cameras at about 30 fps for 0.3 s
    assert len(run["t"]) > 0
    with pytest.raises(ValueError, match="tracker"):
        track_scene("climber", 0.2, tracker="scaat")


def test_exposure_time_follows_the_rolling_shutter():
    wall = SimulatedWall("resting-marker", seconds=0.2, seed=3)
    camera = wall.cameras[0]
    frame = next(wall.frames([camera.name]))
    truth = wall.truth(camera.name, frame.index)
    xy = np.array([[0.0, 500.0], [1079.0, 500.0]])
    t = exposure_time(camera, frame.timestamp_s, xy)
    lines = np.array([0, 1079]) if truth.readout == "columns" else np.array([1079, 0])
    expected = truth.exposure_start_s + lines * truth.line_time_s + truth.exposure_s / 2
    np.testing.assert_allclose(t, expected, atol=0.006)  # within the timestamp jitter
    assert abs(np.diff(t)[0]) == pytest.approx(1079 * truth.line_time_s)


def test_pair_frames_takes_one_frame_per_camera():
    wall = SimulatedWall("resting-marker", seconds=0.5, seed=2)
    sets = list(pair_frames(wall.frames(), [c.name for c in wall.ir_cameras], 0.5 / 30))
    assert all(len(s) <= 4 for s in sets)
    assert sum(len(s) for s in sets) == sum(1 for _ in wall.frames())


def test_locate_on_the_real_ir_frames_finds_the_one_marker(capsys):
    folder = data_path("ir", "luo-3cam")
    errors_px, three_views = [], 0
    for index in range(5):
        images = [folder / f"camera_{c}" / f"image_{index}.jpg" for c in range(3)]
        # The burned-in text overlay peaks at about 198 DN in grey; the marker saturates. The
        # set's cameras reproject to about a pixel or two, so the gates are wider than the
        # simulator's defaults.
        code = main(["locate", "--cameras", str(folder / "cameras.json"), *map(str, images),
                     "--threshold", "220", "--max-reprojection-error", "4",
                     "--epipolar-tolerance", "6", "--json"])
        result = json.loads(capsys.readouterr().out)
        assert code == 0 and len(result["points"]) == 1
        assert all(len(c["blobs"]) == 1 for c in result["cameras"].values())
        point = result["points"][0]
        three_views += point["cameras"] == ["camera_0", "camera_1", "camera_2"]
        errors_px.extend(point["reprojection_error_px"])
    assert three_views >= 4  # image_4 has a flare: camera_0's view misses the 4 px gate
    assert np.mean(errors_px) < 2.0


def test_locate_rejects_bad_input_without_a_traceback(tmp_path, capsys):
    import cv2

    folder = data_path("ir", "luo-3cam")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100), np.uint8))
    images = [str(folder / "camera_0" / "image_0.jpg"), str(small),
              str(folder / "camera_2" / "image_0.jpg")]
    code = main(["locate", "--cameras", str(folder / "cameras.json"), *images, "--json"])
    captured = capsys.readouterr()
    assert code == 2 and "small.png: image is 100x100" in captured.err
    assert "Traceback" not in captured.err
    broken = tmp_path / "cams.json"
    broken.write_text((folder / "cameras.json").read_text().replace("499.35992739", "NaN", 1))
    code = main(["locate", "--cameras", str(broken), *images])
    assert code == 2 and "non-finite" in capsys.readouterr().err
