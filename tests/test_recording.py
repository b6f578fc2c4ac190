import json
import subprocess
import sys

import numpy as np
import pytest

from vreelab.cli import main
from vreelab.sources.recording import read_recording, record_simulation
from vreelab.sources.simulator import SimulatedWall


@pytest.fixture(scope="module")
def platform_recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    wall = SimulatedWall("platform-vertical", seconds=0.4, seed=3)
    summary = record_simulation(wall, folder)
    return wall, folder, summary


def test_recording_round_trip_keeps_frames_timestamps_and_truth(platform_recording):
    wall, folder, summary = platform_recording
    recording = read_recording(folder)
    frames = list(recording.frames())
    assert len(frames) == sum(summary["frames"].values())
    expected = list(wall.frames())
    for got, want in zip(frames, expected, strict=True):
        assert (got.camera, got.index) == (want.camera, want.index)
        assert got.timestamp_s == want.timestamp_s
        np.testing.assert_array_equal(got.image, want.image)
    assert [c.name for c in recording.cameras] == [c.name for c in wall.cameras]
    # Truth: exposure times, and marker positions interpolated to within 0.01 mm.
    first = recording.truth_frames.iloc[0]
    truth = wall.truth(first["camera"], int(first["index"]))
    assert first["exposure_start_s"] == pytest.approx(truth.exposure_start_s, abs=1e-9)
    t = np.random.default_rng(0).uniform(0, 0.39, 50)
    np.testing.assert_allclose(recording.marker_positions(t), wall.marker_positions(t), atol=0.01)


def test_broken_recordings_name_the_file_and_field(platform_recording, tmp_path):
    _, folder, _ = platform_recording
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    table = (copy / "frames.csv").read_text().replace("timestamp_s", "time")
    (copy / "frames.csv").write_text(table)
    with pytest.raises(ValueError, match=r"frames\.csv: column 'timestamp_s' missing"):
        read_recording(copy)
    shutil.rmtree(copy)
    shutil.copytree(folder, copy)
    (copy / "recording.json").write_text('{"version": 1, "source": "sim"')
    with pytest.raises(ValueError, match=r"recording\.json: not valid JSON"):
        read_recording(copy)
    shutil.rmtree(copy)
    shutil.copytree(folder, copy)
    (copy / "truth" / "markers.csv").unlink()
    with pytest.raises(ValueError, match=r"markers\.csv: missing"):
        read_recording(copy)


def test_an_unreadable_frame_is_skipped_and_reported_when_asked(platform_recording, tmp_path):
    _, folder, _ = platform_recording
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    recording = read_recording(copy)
    victim = copy / recording.frame_table["path"].iloc[2]
    victim.write_bytes(b"not a png")
    errors = []
    frames = list(recording.frames(errors))
    assert len(frames) == len(recording.frame_table) - 1
    assert len(errors) == 1 and victim.name in errors[0]
    with pytest.raises(ValueError, match="not a readable image"):
        list(recording.frames())


def test_sim_command_writes_a_recording(capsys, tmp_path):
    code = main(["sim", "resting-marker", "--seconds", "0.3", "--out", str(tmp_path / "r"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out["frames"]) == {"left-high", "left-low", "right-high", "right-low"}
    recording = read_recording(tmp_path / "r")
    assert recording.meta["scene"] == "resting-marker" and recording.marker_names == ["marker"]
    assert len(recording.frame_table) == sum(out["frames"].values())


def test_sim_command_rejects_bad_input_cleanly(tmp_path):
    for argv in (["sim", "nowhere", "--out", str(tmp_path)],
                 ["sim", "empty", "--seconds", "-1", "--out", str(tmp_path)]):
        result = subprocess.run([sys.executable, "-m", "vreelab", *argv], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2 and "Traceback" not in result.stderr
