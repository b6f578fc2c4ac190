"""Recordings never lose or misrepresent data (vreelab.sources.recording, the sim and track commands):
an output folder is checked before the work, an interrupted recording says so and reads up to its
cut, and the reader refuses what it cannot trust, naming the file, the line and the column."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vreelab.cli import main
from vreelab.net import find_free_base
from vreelab.sources import Frame, ImuSample, read_recording
from vreelab.sources.recording import RecordingInterrupted, RecordingWriter, record_simulation
from vreelab.sources.simulator import SimulatedWall

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """A short simulated recording with its truth, and the wall it came from."""
    folder = tmp_path_factory.mktemp("rec") / "r"
    wall = SimulatedWall("platform-vertical", seconds=0.5, seed=4)
    summary = record_simulation(wall, folder)
    return wall, folder, summary


@pytest.fixture
def copy(simulated, tmp_path):
    """A copy of the simulated recording to break."""
    target = tmp_path / "copy"
    shutil.copytree(simulated[1], target)
    return target


def _cameras(n=2):
    from vreelab.sim.wall import build_cameras

    return [c.camera for c in build_cameras() if c.camera.role == "ir"][:n]


def _frames(cameras, n, period=1 / 30):
    """``n`` small frames per camera in time order, each with its own pixel values."""
    frames = []
    for i in range(n):
        for k, camera in enumerate(cameras):
            image = np.full((6, 8), 10 * i + k, np.uint8)
            frames.append(Frame(camera.name, i, 1.0 + i * period + 0.001 * k, image))
    return frames


def _meta(folder):
    return json.loads((Path(folder) / "recording.json").read_text())


def _set_meta(folder, **fields):
    meta = _meta(folder)
    meta.update(fields)
    (Path(folder) / "recording.json").write_text(json.dumps(meta))


# --- the output folder, checked before the work -------------------------------------------------

def test_sim_refuses_a_folder_holding_a_recording_and_force_replaces_it_whole(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["sim", "resting-marker", "--seconds", "0.5", "--out", str(out)]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert main(["sim", "resting-marker", "--seconds", "0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "--force" in err[0]
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    # --force empties the folder first: nothing of the longer session is left behind.
    assert main(["sim", "resting-marker", "--seconds", "0.2", "--out", str(out), "--force", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    recording = read_recording(out)
    assert recording.complete and recording.meta["seconds"] == 0.2
    listed = {out / p for p in recording.frame_table["path"]}
    images = {p for p in out.glob("*/*.png") if p.parent.name != "masks"}
    assert images == listed and len(listed) == sum(summary["frames"].values())
    # Beside the frames, one interference mask per IR camera (the empty room of the same seed).
    assert {p.stem for p in (out / "masks").glob("*.png")} == {c.name for c in recording.cameras
                                                              if c.role == "ir"}
    wall = SimulatedWall("resting-marker", seconds=0.2, seed=0)
    assert len(recording.truth_frames) == sum(len(s.exposure_start_s) for s in wall.schedules.values())
    np.testing.assert_allclose(recording.truth_markers["t_s"], np.arange(0.0, 0.2, 1e-3), atol=1e-9)


def test_force_does_not_empty_a_folder_the_toolkit_did_not_write(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    assert main(["sim", "resting-marker", "--seconds", "0.2", "--out", str(out), "--force"]) == 2
    assert (out / "thesis.tex").read_text() == "keep me" and sorted(os.listdir(out)) == ["thesis.tex"]
    assert str(out) in capsys.readouterr().err


def test_track_record_is_checked_before_any_work(tmp_path, monkeypatch, capsys, simulated):
    import vreelab.live

    calls = []
    monkeypatch.setattr(vreelab.live, "track", lambda *a, **k: calls.append(1) or {})
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("x")
    assert main(["track", "--source", "sim", "--lockstep", "--seconds", "0.3", "--record", str(full)]) == 2
    assert str(full) in capsys.readouterr().err and calls == []
    # The recording replayed is never the one written, not even with --force.
    source = simulated[1]
    before = sorted(p.name for p in source.rglob("*"))
    for record in (source, source / "replay"):
        code = main(["track", "--source", str(source), "--record", str(record), "--force"])
        assert code == 2 and "--source" in capsys.readouterr().err
    assert calls == [] and sorted(p.name for p in source.rglob("*")) == before


def test_the_library_writer_refuses_a_non_empty_folder(tmp_path, simulated):
    (tmp_path / "old.csv").write_text("a")
    with pytest.raises(ValueError, match="not empty"):
        RecordingWriter(tmp_path, _cameras(), {"source": "cameras"})
    with pytest.raises(ValueError, match="not empty"):
        record_simulation(simulated[0], simulated[1])
    assert read_recording(simulated[1]).complete


# --- complete and interrupted recordings --------------------------------------------------------

def test_a_recording_is_marked_recording_until_closed_then_complete(tmp_path):
    cameras = _cameras()
    frames = _frames(cameras, 3)
    writer = RecordingWriter(tmp_path, cameras, {"source": "cameras", "seconds": 5.0})
    assert _meta(tmp_path)["status"] == "recording"
    for frame in frames:
        writer.add(frame)
    writer.add_imu(ImuSample(1, 0.9, np.ones(3), np.ones(3), np.ones(3)))
    writer.close()
    meta = _meta(tmp_path)
    assert meta["status"] == "complete" and "reason" not in meta
    assert meta["recorded_frames"] == len(frames) and meta["recorded_imu_samples"] == 1
    times = [f.timestamp_s for f in frames] + [0.9]
    assert meta["recorded_s"] == pytest.approx(max(times) - min(times))
    recording = read_recording(tmp_path)
    assert recording.complete and recording.status == "complete" and recording.warning is None


def test_an_exception_leaves_an_interrupted_recording_that_reads_what_it_holds(tmp_path):
    cameras = _cameras()
    frames = _frames(cameras, 5)
    with pytest.raises(RuntimeError):
        with RecordingWriter(tmp_path, cameras, {"source": "cameras", "seconds": 10.0}) as writer:
            for frame in frames[:7]:
                writer.add(frame)
            raise RuntimeError("the camera went away")
    recording = read_recording(tmp_path)
    assert not recording.complete and recording.status == "interrupted"
    assert recording.meta["reason"] == "the camera went away"
    assert recording.recorded_s == pytest.approx(frames[6].timestamp_s - frames[0].timestamp_s)
    back = list(recording.frames())
    assert [(f.camera, f.index) for f in back] == [(f.camera, f.index) for f in frames[:7]]
    for got, want in zip(back, frames, strict=False):
        np.testing.assert_array_equal(got.image, want.image)
    assert recording.warning == (f"{tmp_path}: recording interrupted at {recording.recorded_s:.1f} s of "
                                 f"10 s: the camera went away; using what it holds")


def test_old_recordings_without_status_are_complete(copy):
    meta = _meta(copy)
    for field in ("status", "recorded_s", "recorded_frames", "recorded_imu_samples"):
        meta.pop(field)
    (copy / "recording.json").write_text(json.dumps(meta))
    recording = read_recording(copy)
    assert recording.complete and recording.status == "complete"


def test_a_killed_writer_leaves_recording_and_the_reader_drops_the_cut_row(tmp_path):
    """A process killed hard (no close, no flush by Python) keeps every row but the one cut."""
    script = f"""
import os, sys
import numpy as np
sys.path.insert(0, {str(ROOT)!r})
from vreelab.sim.wall import build_cameras
from vreelab.sources import Frame, ImuSample
from vreelab.sources.recording import RecordingWriter
cameras = [c.camera for c in build_cameras() if c.camera.role == "ir"][:2]
writer = RecordingWriter({str(tmp_path / 'r')!r}, cameras, {{"source": "cameras"}})
for i in range(4):
    for k, camera in enumerate(cameras):
        writer.add(Frame(camera.name, i, 1.0 + i / 30 + 0.001 * k, np.full((6, 8), 10 * i + k, np.uint8)))
    writer.add_imu(ImuSample(1, 1.0 + i / 30, np.ones(3), np.ones(3), np.ones(3)))
os._exit(9)
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 9, result.stderr
    folder = tmp_path / "r"
    assert _meta(folder)["status"] == "recording"
    recording = read_recording(folder)
    assert not recording.complete and recording.status == "recording"
    assert len(recording.frame_table) == 8 and len(recording.imu_samples()) == 4
    assert recording.recorded_s == pytest.approx(3 / 30 + 0.001)
    assert "never closed" in recording.warning
    # The row being written when the process died: cut in the middle.
    with open(folder / "frames.csv", "a") as file:
        file.write("left-high,4,1.13")
    with open(folder / "imu.csv", "a") as file:
        file.write("1,1.2,1.0,")
    recording = read_recording(folder)
    assert len(recording.frame_table) == 8 and len(recording.imu_samples()) == 4
    assert len(list(recording.frames())) == 8
    # A complete recording must be whole: the same cut row is refused.
    _set_meta(folder, status="complete")
    with pytest.raises(ValueError, match=r"frames\.csv: line 10: column 'origin_x': expected a number"):
        read_recording(folder)


def test_an_interrupted_recording_drops_frames_at_its_end_whose_image_is_missing(copy):
    table = pd.read_csv(copy / "frames.csv")
    for path in table["path"].iloc[-3:]:
        (copy / path).unlink()
    with pytest.raises(ValueError, match=r"\.png: no such image file"):
        list(read_recording(copy).frames())  # complete: a missing image is an error
    _set_meta(copy, status="interrupted", reason="disk full")
    recording = read_recording(copy)
    assert len(recording.frame_table) == len(table) - 3
    assert len(list(recording.frames())) == len(table) - 3


def test_a_failing_disk_marks_a_simulated_recording_interrupted(tmp_path):
    """A file-size limit (as a full disk) while the truth is written: the recording says why."""
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    out = tmp_path / "r"
    result = subprocess.run([sys.executable, "-m", "vreelab", "sim", "resting-marker", "--seconds", "1",
                             "--out", str(out)], capture_output=True, text=True, timeout=120, env=ENV,
                            preexec_fn=limit)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    recording = read_recording(out)
    assert recording.status == "interrupted" and "markers.csv" in recording.meta["reason"]
    assert recording.truth_markers is None or len(recording.truth_markers) == 1000
    assert not list(out.glob("truth/.*.tmp"))  # no temporary file left behind


def test_ctrl_c_during_sim_leaves_an_interrupted_recording_that_reads_back(tmp_path):
    out = tmp_path / "r"
    process = subprocess.Popen([sys.executable, "-m", "vreelab", "sim", "climber", "--seconds", "20",
                                "--out", str(out)], env=ENV, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and process.poll() is None:
        path = out / "frames.csv"
        if path.exists() and len(path.read_text().splitlines()) > 12:
            break
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=90)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("vreelab:")]
    assert len(lines) == 1 and "interrupted at" in lines[0] and "of 20 s" in lines[0]
    recording = read_recording(out)
    assert not recording.complete and recording.status == "interrupted"
    assert recording.meta["reason"] == "stopped by the operator (Ctrl-C)"
    frames = list(recording.frames())
    assert 12 <= len(frames) == len(recording.frame_table) == recording.meta["recorded_frames"]
    assert 0 < recording.recorded_s < 20
    # The truth was written whole, for the whole session, before the frames.
    wall = SimulatedWall("climber", seconds=20, seed=0)
    assert len(recording.truth_markers) == 20_000
    want = wall.frames()
    for got in frames[:3]:
        expected = next(want)
        assert (got.camera, got.index) == (expected.camera, expected.index)
        np.testing.assert_array_equal(got.image, expected.image)


def test_the_live_loop_stopped_leaves_an_interrupted_recording_and_its_replay_warns(tmp_path, capsys):
    from vreelab.live import track

    stop_after = 60
    seen = []

    def hook(event, now, board):
        seen.append(event)
        if len(seen) == stop_after:
            raise KeyboardInterrupt

    folder = tmp_path / "run"
    result = track("sim", seconds=0.5, lockstep=True, seed=5, base_port=find_free_base(), record=folder,
                   hook=hook)
    assert result["interrupted"]
    recording = read_recording(folder)
    assert recording.status == "interrupted"
    assert recording.meta["reason"] == "stopped by the operator (Ctrl-C)" and recording.meta["seconds"] == 0.5
    held = len(recording.frame_table) + len(recording.imu_samples())
    assert held == stop_after == recording.meta["recorded_frames"] + recording.meta["recorded_imu_samples"]
    assert recording.recorded_s < 0.5
    capsys.readouterr()
    replay = track(str(folder), seconds=None, lockstep=True, base_port=find_free_base())
    err = capsys.readouterr().err
    assert f"vreelab: warning: {recording.warning}" in err
    assert replay["source_recording"]["complete"] is False
    assert replay["source_recording"]["recorded_s"] == pytest.approx(recording.recorded_s)


def test_an_error_in_the_live_loop_marks_its_recording_interrupted(tmp_path):
    from vreelab.live import track

    def hook(event, now, board):
        raise ValueError("a stage failed")

    folder = tmp_path / "run"
    with pytest.raises(ValueError, match="a stage failed"):
        track("sim", seconds=0.5, lockstep=True, seed=5, base_port=find_free_base(), record=folder, hook=hook)
    recording = read_recording(folder)
    assert recording.status == "interrupted" and recording.meta["reason"] == "a stage failed"
    assert len(recording.frame_table) + len(recording.imu_samples()) == 1


def test_locate_warns_about_an_incomplete_recording(simulated, tmp_path, capsys):
    wall, _, _ = simulated
    folder = tmp_path / "cut"
    frames = wall.frames()
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(folder, wall.cameras, {"source": "sim", "markers": ["marker"], "seconds": 0.5}) \
                as writer:
            for _ in range(8):
                writer.add(next(frames))
            raise KeyboardInterrupt
    recording = read_recording(folder)
    main(["locate", "--recording", str(folder), "--time", "0.05", "--json"])
    captured = capsys.readouterr()
    assert f"vreelab: warning: {recording.warning}" in captured.err
    assert "interrupted at" in recording.warning and "of 0.5 s" in recording.warning
    assert json.loads(captured.out)["recording"]["complete"] is False


# --- what the writer writes, the reader reads -----------------------------------------------------

@pytest.mark.parametrize("seconds", [1e-9, 1e-3, 1 / 30, 0.05, 0.5])
@pytest.mark.parametrize("scene", ["resting-marker", "checkerboard"])
def test_sim_refuses_a_duration_before_writing_or_writes_a_readable_recording(scene, seconds, tmp_path,
                                                                             capsys):
    out = tmp_path / "r"
    code = main(["sim", scene, "--seconds", repr(seconds), "--out", str(out), "--json"])
    captured = capsys.readouterr()
    if code != 0:
        assert code == 2 and not out.exists()
        assert "--seconds" in captured.err
        return
    summary = json.loads(captured.out)
    recording = read_recording(out)
    assert recording.complete
    assert len(recording.frame_table) == sum(summary["frames"].values())
    assert len(list(recording.frames())) == len(recording.frame_table)


def test_an_empty_simulated_session_reads_back(tmp_path):
    """The library writes a session too short for a frame; its reader reads it (no rows)."""
    wall = SimulatedWall("resting-marker", seconds=1e-9, seed=0)
    summary = record_simulation(wall, tmp_path / "r")
    recording = read_recording(tmp_path / "r")
    assert sum(summary["frames"].values()) == len(recording.frame_table) == 0
    assert list(recording.truth_markers["t_s"]) == [0.0]
    np.testing.assert_allclose(recording.marker_positions([0.0]), wall.marker_positions([0.0]), atol=1e-6)


def test_record_simulation_interrupted_raises_a_keyboard_interrupt_saying_how_far(tmp_path):
    wall = SimulatedWall("resting-marker", seconds=0.5, seed=0)

    def progress(done, total):
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(RecordingInterrupted) as caught:
        record_simulation(wall, tmp_path / "r", progress=progress)
    assert isinstance(caught.value, KeyboardInterrupt)
    recording = read_recording(tmp_path / "r")
    assert str(caught.value).startswith(f"{tmp_path / 'r'}: recording interrupted at")
    assert len(recording.frame_table) == 5 == caught.value.meta["recorded_frames"]
    expected = list(wall.frames())[:5]
    assert list(recording.frame_table["timestamp_s"]) == [f.timestamp_s for f in expected]


# --- the reader refuses what it cannot trust ---------------------------------------------------

def test_truth_times_out_of_order_are_refused_with_file_line_and_column(copy):
    path = copy / "truth" / "markers.csv"
    table = pd.read_csv(path)
    table.loc[200, "t_s"] = table.loc[100, "t_s"]
    table.to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"truth/markers\.csv: line 202: column 't_s'"):
        read_recording(copy)


def test_frames_out_of_order_within_a_camera_are_refused(copy):
    path = copy / "frames.csv"
    table = pd.read_csv(path, keep_default_na=False)
    camera = table["camera"].iloc[0]
    rows = np.flatnonzero(table["camera"] == camera)
    table.loc[rows[3], "index"] = table.loc[rows[1], "index"]
    table.to_csv(path, index=False)
    with pytest.raises(ValueError, match=rf"frames\.csv: line {rows[3] + 2}: column 'index'.*{camera}"):
        read_recording(copy)


def test_frames_of_different_cameras_may_arrive_in_any_time_order(tmp_path):
    cameras = _cameras()
    frames = _frames(cameras, 3)
    with RecordingWriter(tmp_path, cameras, {"source": "cameras"}) as writer:
        for frame in reversed(frames[:2]):  # the second camera's frame arrived first
            writer.add(frame)
        for frame in frames[2:]:
            writer.add(frame)
    assert len(read_recording(tmp_path).frame_table) == len(frames)


def test_empty_path_cells_are_text(copy):
    _set_meta(copy, frames_stored=False)
    table = pd.read_csv(copy / "frames.csv", keep_default_na=False)
    table["path"] = ""
    table.to_csv(copy / "frames.csv", index=False)
    recording = read_recording(copy)
    assert list(recording.frame_table["path"]) == [""] * len(table)
    errors = []
    assert list(recording.frames(errors)) == [] and len(errors) == len(table)
    assert "image not stored" in errors[0]


@pytest.mark.parametrize("field, value", [
    ("seconds", "10"), ("seconds", -1.0), ("markers", [1, 2]), ("markers", "marker"), ("version", True),
    ("frames_stored", "yes"), ("status", "done"), ("seed", 1.5), ("truth_rate_hz", 0),
    ("recorded_s", None), ("live", []),
])
def test_recording_json_fields_of_the_wrong_type_name_the_file_and_field(copy, field, value):
    _set_meta(copy, **{field: value})
    with pytest.raises(ValueError, match=rf"recording\.json: {field}: expected"):
        read_recording(copy)


@pytest.mark.parametrize("text", ["[" * 100_000, '{"version": 2, "source": "sim", "seconds": NaN}',
                                  '{"version": 2, "source": "sim", "seed": ' + "9" * 5000 + "}"])
def test_hostile_recording_json_is_one_value_error(copy, text):
    (copy / "recording.json").write_text(text)
    with pytest.raises(ValueError, match=r"recording\.json: "):
        read_recording(copy)


def test_a_recording_json_that_is_not_utf8_names_the_file(copy):
    (copy / "recording.json").write_bytes(b'{"version": 2, "source": "\xff\xfe"}')
    with pytest.raises(ValueError, match=r"recording\.json: not UTF-8"):
        read_recording(copy)


def test_a_broken_camera_file_is_the_camera_readers_value_error(copy):
    (copy / "cameras.json").write_text('{"version": 1, "cameras": [')
    with pytest.raises(ValueError, match=r"cameras\.json"):
        read_recording(copy)
