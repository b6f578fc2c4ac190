"""``calibrate wand``: a simulated wand session from perturbed starting cameras, end to end, and
its bad input (one line naming the file or option, exit code 2)."""

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
from dataclasses import replace

import numpy as np
import pytest
from cli_helpers import assert_refused, run

from vreelab.camera import load_cameras, load_mask, mask_for_camera, rotation_angle, save_cameras, save_mask
from vreelab.cli import main
from vreelab.cli.calibrate import wand_text
from vreelab.experiments.optical import interference_masks
from vreelab.experiments.wand_bundle import camera_errors, perturbed_cameras
from vreelab.optical import calibration_error_px
from vreelab.optical.correspondence import CENTROID_NOISE_PX

SEED = 3
SECONDS = 3.0
WAND_MM = 500.0
#: The issue's targets for a session from starting cameras off by 1 degree and 10 mm: the
#: recovered cameras within 0.05 degrees and 1 mm of the truth (after the frame's alignment),
#: the wand length within 0.5 mm.
MAX_ROTATION_DEG = 0.05
MAX_CENTER_MM = 1.0
MAX_LENGTH_MM = 0.5


def run_quietly(*argv):
    """``main`` in-process with stdout and stderr captured: (code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()




def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def copy_recording(source, target, rows=None, masks=True):
    """A recording's files linked into ``target`` (``frames.csv`` copied, cut to its first
    ``rows`` frames; without its truth, and without its masks folder unless ``masks``)."""
    target.mkdir()
    for item in source.iterdir():
        if item.name in ("frames.csv", "truth") or (item.name == "masks" and not masks):
            continue
        if item.is_dir():
            shutil.copytree(item, target / item.name, copy_function=os.symlink)
        else:
            shutil.copy(item, target / item.name)
    lines = (source / "frames.csv").read_text().splitlines(keepends=True)
    (target / "frames.csv").write_text("".join(lines if rows is None else lines[: rows + 1]))
    return target


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A 3 s simulated wand session with its interference masks, starting cameras turned by 1 degree
    and moved by 10 mm plus an RGB camera, and ``calibrate wand --json`` run on it once."""
    root = tmp_path_factory.mktemp("wand")
    recording = root / "recording"
    code, _, err = run_quietly("sim", "wand", "--seconds", SECONDS, "--seed", SEED, "--out", recording)
    assert code == 0, err
    truth = load_cameras(recording / "cameras.json")
    # The simulator's recording keeps the interference masks of its empty room, as the live loop's do.
    masks = {c.name: load_mask(recording / "masks" / f"{c.name}.png", c.image_size) for c in truth}
    expected = interference_masks(SEED)
    assert all(np.array_equal(masks[name], expected[name]) for name in expected)
    start = perturbed_cameras(truth, angle_deg=1.0, shift_mm=10.0, seed=1)
    rgb = replace(truth[0], name="hand-left", rig="left", role="rgb", extra={"note": "the hand view"})
    (root / "start").mkdir()
    start_file = root / "start" / "cameras.json"
    save_cameras(start_file, [*start, rgb])
    (root / "out").mkdir()
    out = root / "out" / "cameras.json"
    code, stdout, err = run_quietly("calibrate", "wand", "--recording", recording, "--wand-mm", WAND_MM,
                                    "--cameras", start_file, "--out", out, "--json")
    assert code == 0, err
    return {"root": root, "recording": recording, "truth": truth, "masks": masks, "start_file": start_file,
            "start": load_cameras(start_file), "out": out, "result": json.loads(stdout), "stderr": err}


def test_written_cameras_are_near_the_truth(session):
    truth = session["truth"]
    adjusted = [c for c in load_cameras(session["out"]) if c.role == "ir"]
    start = [c for c in session["start"] if c.role == "ir"]
    assert [c.name for c in adjusted] == [c.name for c in truth]
    start_deg, start_mm = camera_errors(start, truth)
    deg, mm = camera_errors(adjusted, truth)
    assert np.all(start_deg > 0.5) and np.all(start_mm > 5.0)  # the perturbation is there
    assert np.all(deg < MAX_ROTATION_DEG), deg
    assert np.all(mm < MAX_CENTER_MM), mm
    assert np.all(deg < 0.1 * start_deg) and np.all(mm < 0.1 * start_mm)
    length = session["result"]["wand_length_error_mm"]
    assert 0 <= length["median"] <= length["p95"] and length["median"] < MAX_LENGTH_MM


def test_json_agrees_with_the_written_camera_file(session):
    result = session["result"]
    start = {c.name: c for c in session["start"]}
    written = {c.name: c for c in load_cameras(session["out"])}
    ir = [name for name, c in start.items() if c.role == "ir"]
    assert set(result["cameras"]) == set(ir)
    assert result["wand_mm"] == WAND_MM and result["timing"] == "motion"
    assert "image velocity" in result["timing_text"]
    assert result["out"] == str(session["out"]) and result["recording_complete"] is True
    assert result["poses_used"] > 2 * (len(ir) - 1) and result["poses_rejected"] >= 0
    assert set(result["steady_clock"]) == set(ir) and all(result["steady_clock"].values())
    assert result["frames"]["frames"] == sum(result["frames"]["frames_per_camera"].values()) > 0
    assert result["frames"]["unreadable"] == 0 and result["unseen"] == []
    assert all(result["masks"][name].endswith(f"{name}.png") for name in ir)
    rows = 0
    for name in ir:
        entry, camera = result["cameras"][name], written[name]
        wand = camera.extra["wand"]
        assert wand["reprojection_error_px"] == entry["reprojection_error_px"]
        assert wand["rows_used"] == entry["rows_used"] > 0
        assert wand["wand_mm"] == WAND_MM and wand["timing"] == "motion"
        assert wand["wand_length_error_mm"] == result["wand_length_error_mm"]
        assert wand["poses_used"] == result["poses_used"]
        # The pose change the JSON states is the one between the two files.
        turned = math.degrees(rotation_angle(camera.R @ start[name].R.T))
        assert entry["rotation_change_deg"] == pytest.approx(turned, abs=1e-6)
        assert entry["center_change_mm"] == pytest.approx(np.linalg.norm(camera.center - start[name].center),
                                                          abs=1e-6)
        assert entry["rotation_change_deg"] == pytest.approx(wand["rotation_change_deg"])
        before, after = entry["reprojection_error_px"]["before"], entry["reprojection_error_px"]["after"]
        assert after < 0.5 < before  # sub-pixel once adjusted; the starting cameras are px off
        # The monitor's field: the mean residual (at most the RMS), read back as a per-axis sigma.
        mean = camera.extra["reprojection_error_px"]
        assert mean == entry["mean_error_px"] and 0 < mean <= after
        assert calibration_error_px(camera) == pytest.approx(math.hypot(mean / math.sqrt(math.pi / 2),
                                                                        CENTROID_NOISE_PX))
        rows += entry["rows_used"]
    assert rows <= result["frames"]["kept"]


def test_rgb_cameras_are_written_back_unchanged(session):
    start = {c.name: c for c in session["start"]}
    written = {c.name: c for c in load_cameras(session["out"])}
    assert list(written) == list(start)
    rgb, before = written["hand-left"], start["hand-left"]
    assert rgb.role == "rgb" and rgb.extra == before.extra == {"note": "the hand view"}
    for field in ("K", "dist", "R", "t"):
        np.testing.assert_array_equal(getattr(rgb, field), getattr(before, field))


def test_summary_text_names_the_cameras_the_wand_and_the_timing(session):
    result = session["result"]
    text = wand_text(result)
    for name, entry in result["cameras"].items():
        line = next(line for line in text.splitlines() if line.strip().startswith(name))
        assert f"{entry['reprojection_error_px']['after']:.3f}" in line
    assert f"wand length {WAND_MM:g} mm" in text and "image velocity" in text
    assert "no filter mask" not in text and f"wrote {session['out']}" in text
    unmasked = wand_text(result | {"masks": dict.fromkeys(result["masks"])})
    assert "no filter mask for " + ", ".join(result["masks"]) in unmasked


def test_an_incomplete_recording_with_an_unreadable_frame_goes_on_and_says_so(session, tmp_path):
    # Interrupted, one image broken, the masks named in the camera file (not in the recording):
    # a warning for each, the cameras written from the other frames, and exit code 2.
    recording = copy_recording(session["recording"], tmp_path / "recording", masks=False)
    meta = json.loads((recording / "recording.json").read_text())
    meta.update(status="interrupted", reason="stopped by the operator (Ctrl-C)")
    (recording / "recording.json").write_text(json.dumps(meta))
    broken = recording / "left-high" / "000010.png"
    broken.unlink()
    broken.write_bytes(b"not a png")
    (tmp_path / "start" / "masks").mkdir(parents=True)
    for name, mask in session["masks"].items():
        save_mask(tmp_path / "start" / "masks" / f"{name}.png", mask)
    start = [replace(c, extra={**c.extra, "mask": f"masks/{c.name}.png"}) if c.role == "ir" else c
             for c in session["start"]]
    start_file = tmp_path / "start" / "cameras.json"
    save_cameras(start_file, start)
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "cameras.json"
    code, stdout, err = run_quietly("calibrate", "wand", "--recording", recording, "--wand-mm", WAND_MM,
                                    "--cameras", start_file, "--out", out, "--json")
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.startswith("vreelab:")]
    assert any("warning" in line and "interrupted" in line for line in lines), err
    assert any("warning: frame skipped" in line and str(broken) in line for line in lines), err
    assert lines[-1].startswith("vreelab: error: 1 frames of") and str(recording) in lines[-1]
    assert f"wrote {out}" in lines[-1]
    result = json.loads(stdout)
    assert result["frames"]["unreadable"] == 1 and str(broken) in result["unreadable_frames"][0]
    assert result["recording_complete"] is False
    assert result["masks"] == {c.name: str(start_file) for c in start if c.role == "ir"}
    written = load_cameras(out)
    deg, mm = camera_errors([c for c in written if c.role == "ir"], session["truth"])
    assert np.all(deg < MAX_ROTATION_DEG) and np.all(mm < MAX_CENTER_MM)
    # The mask entries still find their files from the new camera file's folder.
    for camera in written:
        if camera.role == "ir":
            np.testing.assert_array_equal(mask_for_camera(camera, out), session["masks"][camera.name])


@pytest.mark.parametrize("masks", [True, False])
def test_too_few_wand_poses_is_one_line_naming_the_recording(session, tmp_path, capsys, masks):
    # Three frames per camera: fewer poses than the bundle's unknowns (with masks), or no two-blob
    # frame set at all, the reflections unmasked (without).
    recording = copy_recording(session["recording"], tmp_path / "short", rows=12, masks=masks)
    out = tmp_path / "out.json"
    code, _, err = run(capsys, "calibrate", "wand", "--recording", recording, "--wand-mm", WAND_MM,
                       "--cameras", session["start_file"], "--out", out)
    line = err.strip().splitlines()[-1]
    assert code == 2 and line.startswith(f"vreelab: error: {recording}: "), err
    assert ("wand poses seen by two or more cameras" in line) if masks else ("no filter mask" in line)
    assert "Traceback" not in err and not out.exists()




def test_a_missing_or_unreadable_recording_is_named(session, tmp_path, capsys):
    out = tmp_path / "out.json"
    missing = tmp_path / "nowhere"
    assert_refused(capsys, ["calibrate", "wand", "--recording", missing, "--wand-mm", WAND_MM, "--out", out],
                   missing)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_refused(capsys, ["calibrate", "wand", "--recording", empty, "--wand-mm", WAND_MM, "--out", out],
                   empty / "recording.json")
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-500", "abc", "nan", "inf"])
def test_a_wand_length_that_is_not_a_positive_number_is_refused(session, tmp_path, capsys, value):
    out = tmp_path / "out.json"
    with pytest.raises(SystemExit) as info:
        main(["calibrate", "wand", "--recording", str(session["recording"]), f"--wand-mm={value}",
              "--out", str(out)])
    assert info.value.code == 2
    assert "--wand-mm" in capsys.readouterr().err.strip().splitlines()[-1]
    assert not out.exists()


def test_a_camera_file_of_other_cameras_names_them(session, tmp_path, capsys):
    start = session["start"]
    other = tmp_path / "other.json"
    save_cameras(other, [replace(start[0], name="left-top"), *start[1:]])
    out = tmp_path / "out.json"
    argv = ["calibrate", "wand", "--recording", session["recording"], "--wand-mm", WAND_MM, "--out", out]
    assert_refused(capsys, [*argv, "--cameras", other], other, "left-top", start[0].name)
    assert_refused(capsys, [*argv, "--cameras", tmp_path / "none.json"], tmp_path / "none.json")
    assert not out.exists()


def test_the_inputs_are_never_overwritten(session, capsys):
    recording_cameras = session["recording"] / "cameras.json"
    before = digest(recording_cameras), digest(session["start_file"])
    base = ["calibrate", "wand", "--recording", session["recording"], "--wand-mm", WAND_MM]
    assert_refused(capsys, [*base, "--out", recording_cameras], recording_cameras)
    assert_refused(capsys, [*base, "--cameras", session["start_file"], "--out", session["start_file"]],
                   session["start_file"])
    assert (digest(recording_cameras), digest(session["start_file"])) == before


def test_a_recording_without_its_images_says_that_no_frame_could_be_read(session, tmp_path, capsys):
    # A live recording made without --record-frames keeps only the frames' rows.
    recording = copy_recording(session["recording"], tmp_path / "rows-only", rows=40)
    meta = json.loads((recording / "recording.json").read_text())
    (recording / "recording.json").write_text(json.dumps(meta | {"frames_stored": False}))
    lines = (recording / "frames.csv").read_text().splitlines()
    header = lines[0].split(",")
    path = header.index("path")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        row[path] = ""
    (recording / "frames.csv").write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    out = tmp_path / "out.json"
    assert_refused(capsys, ["calibrate", "wand", "--recording", recording, "--wand-mm", WAND_MM,
                            "--cameras", session["start_file"], "--out", out],
                   recording, "40 of 40 IR frames could not be read", "image not stored")
    assert not out.exists()
