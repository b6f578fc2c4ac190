"""The ``locate`` command: defaults on real frames, refusals, warnings and recordings."""

import json
import shutil

import cv2
import numpy as np
import pytest

from vreelab.cli import main
from vreelab.datasets import data_path
from vreelab.experiments.optical import camera_names_in_path, recording_frame_set
from vreelab.sources.recording import read_recording, record_simulation
from vreelab.sources.simulator import SimulatedWall

LUO = data_path("ir", "luo-3cam")


def locate(capsys, *args):
    code = main(["locate", *map(str, args), "--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if captured.out.strip() else None), captured.err


def luo_images(index, order=(0, 1, 2)):
    return [LUO / f"camera_{c}" / f"image_{index}.jpg" for c in order]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec") / "climb"
    record_simulation(SimulatedWall("climber", seconds=0.4, seed=3), folder)
    return folder


def test_real_frames_on_defaults_one_marker_per_set(capsys):
    errors = []
    for index in range(5):
        code, result, err = locate(capsys, "--cameras", LUO / "cameras.json", *luo_images(index))
        assert code == 0, err
        assert len(result["points"]) == 1, index  # the marker, no ghost from the text overlay
        assert all(len(c["blobs"]) == 1 for c in result["cameras"].values())
        assert result["warnings"] == []
        point = result["points"][0]
        assert len(point["cameras"]) >= 2
        errors.extend(point["reprojection_error_px"])
        # The adaptive threshold: half-way to the saturated marker, above the overlay (about 198 DN).
        assert all(c["min_peak_dn"] > 200 for c in result["cameras"].values())
    assert np.mean(errors) < 2.0


def test_a_fixed_threshold_of_64_picks_up_the_overlay(capsys):
    # The earlier fixed default: the overlay's letters pass it and pair into ghosts.
    code, result, _ = locate(capsys, "--cameras", LUO / "cameras.json", *luo_images(0), "--threshold", "64")
    assert code == 0
    assert all(len(c["blobs"]) > 5 for c in result["cameras"].values())
    assert len(result["points"]) > 1


def test_an_image_of_the_wrong_size_is_refused_and_the_others_reported(tmp_path, capsys):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 120), np.uint8))
    images = luo_images(2)
    images[1] = small
    code, result, err = locate(capsys, "--cameras", LUO / "cameras.json", *images)
    assert code == 2
    assert "small.png: image is 120x100, camera 'camera_1' is 640x480" in err
    assert "Traceback" not in err
    assert "error" in result["cameras"]["camera_1"]
    assert [len(result["cameras"][c]["blobs"]) for c in ("camera_0", "camera_2")] == [1, 1]
    # The two other cameras still locate the marker.
    assert len(result["points"]) == 1 and result["points"][0]["cameras"] == ["camera_0", "camera_2"]


def test_images_in_the_wrong_order_are_warned_about(capsys):
    code, result, err = locate(capsys, "--cameras", LUO / "cameras.json", *luo_images(1, order=(1, 0, 2)))
    assert code == 0
    assert len(result["warnings"]) == 2
    assert "names camera 'camera_1'" in result["cameras"]["camera_0"]["warning"]
    assert "names camera 'camera_0'" in result["cameras"]["camera_1"]["warning"]
    assert "warning" not in result["cameras"]["camera_2"]
    assert err.count("vreelab: warning:") == 2


def test_a_name_in_the_file_name_is_read_too(tmp_path, capsys):
    for c in range(3):
        shutil.copy(LUO / f"camera_{c}" / "image_3.jpg", tmp_path / f"shot_camera_{c}.jpg")
    images = [tmp_path / f"shot_camera_{c}.jpg" for c in (2, 1, 0)]
    code, result, _ = locate(capsys, "--cameras", LUO / "cameras.json", *images)
    assert code == 0
    assert sorted(n for n, c in result["cameras"].items() if "warning" in c) == ["camera_0", "camera_2"]


@pytest.mark.parametrize(("path", "expected"), [
    ("data/camera_1/image_0.jpg", ["camera_1"]),
    ("camera_10/image_0.jpg", []),
    ("run/left-high_000012.png", ["left-high"]),
    ("left/left-low.png", ["left-low"]),  # the file name is the innermost component
    ("frames/0001.png", []),
])
def test_camera_names_in_path(path, expected):
    names = ["camera_0", "camera_1", "camera_2", "left-high", "left-low", "left"]
    assert camera_names_in_path(path, names) == expected


def test_volume_option(capsys):
    cams = LUO / "cameras.json"
    # A first number below zero needs the "=" form (else it reads as an option).
    code, result, _ = locate(capsys, "--cameras", cams, *luo_images(2), "--volume=-500,-500,0,500,500,900")
    # The marker of image_2 is 1.1 m from camera_0: outside this volume.
    assert code == 0 and result["points"] == []
    assert result["volume_mm"] == [[-500, 500], [-500, 500], [0, 900]]
    code, result, _ = locate(capsys, "--cameras", cams, *luo_images(2), "--volume=-500,-500,0,500,500,1500")
    assert code == 0 and len(result["points"]) == 1
    for bad in ("1,2,3", "0,0,0,-1,1,1", "a,b,c,d,e,f"):
        code, _, err = locate(capsys, "--cameras", cams, *luo_images(2), f"--volume={bad}")
        assert code == 2 and "--volume" in err


def test_default_volume_and_gates_are_reported(capsys):
    code, result, _ = locate(capsys, "--cameras", LUO / "cameras.json", *luo_images(0))
    assert code == 0
    (x0, x1), (y0, y1), (z0, z1) = result["volume_mm"]
    x, y, z = result["points"][0]["xyz"]
    assert x0 < x < x1 and y0 < y < y1 and z0 < z < z1
    # The file stores no residual: the assumed 1 px mean error (sigma 0.80 px with the centroid
    # noise), 99.9 % gates: 3.72 sigma and 3.29 sqrt(2) sigma.
    assert result["max_reprojection_error_px"]["camera_0"] == pytest.approx(2.99, abs=0.01)
    assert result["epipolar_tolerance_px"]["camera_0/camera_1"] == pytest.approx(3.74, abs=0.01)


def test_recording_at_a_time_reports_error_and_limb(recording, capsys):
    code, result, err = locate(capsys, "--recording", recording, "--time", "0.2")
    assert code == 0, err
    names = {p["limb"] for p in result["points"]}
    assert names == {"left_hand", "left_foot", "right_hand", "right_foot"}
    assert all(p["error_mm"] < 5.0 for p in result["points"])
    assert result["recording"]["markers_found"] == 4
    # Each camera's frame is its nearest to the time, not the same index.
    table = read_recording(recording).frame_table
    for name, entry in result["cameras"].items():
        rows = table[table["camera"] == name]
        nearest = rows.iloc[int(np.argmin(np.abs(rows["timestamp_s"] - 0.2)))]
        assert entry["index"] == int(nearest["index"])
        assert abs(entry["timestamp_s"] - 0.2) <= 0.5 / 30 + 0.01
    indices = {e["index"] for e in result["cameras"].values()}
    stamps = [e["timestamp_s"] for e in result["cameras"].values()]
    assert len(indices) > 1 or np.ptp(stamps) > 0  # the cameras are not in step


def test_recording_frame_set_skips_a_camera_without_images(recording, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(recording, copy)
    frames = (copy / "frames.csv").read_text().splitlines()
    kept = [line for line in frames if not line.startswith("right-low,")]
    (copy / "frames.csv").write_text("\n".join(kept) + "\n")
    chosen = recording_frame_set(read_recording(copy), 0.2)
    assert "error" in chosen["right-low"] and "index" in chosen["left-high"]


def test_recording_arguments_are_checked(recording, capsys):
    code, _, err = locate(capsys, "--recording", recording)
    assert code == 2 and "--time" in err
    code, _, err = locate(capsys, "--recording", recording, "--time", "0.2", *luo_images(0))
    assert code == 2 and "not both" in err
    code, _, err = locate(capsys, "--cameras", LUO / "cameras.json", *luo_images(0), "--time", "1")
    assert code == 2 and "--recording" in err
    code, _, err = locate(capsys, "--recording", recording.parent / "missing", "--time", "0.2")
    assert code == 2 and "no such recording folder" in err


def test_help_documents_the_new_options(capsys):
    with pytest.raises(SystemExit):
        main(["locate", "--help"])
    text = capsys.readouterr().out
    for option in ("--recording", "--time", "--volume", "--threshold", "adapts to each image"):
        assert option in text
