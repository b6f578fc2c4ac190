import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from synthetic import wall_board_shots

from vreelab.camera import load_cameras, rotation_angle
from vreelab.cli import main
from vreelab.datasets import data_path

REAL_SET = data_path("calibration", "opencv-9x6-stereo")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def run_process(*argv):
    """The CLI as a user runs it, to see exit code and stderr with no traceback."""
    return subprocess.run([sys.executable, "-m", "vreelab", *map(str, argv)],
                          capture_output=True, text=True, timeout=300)


def test_help_lists_the_commands():
    result = run_process("--help")
    assert result.returncode == 0
    for command in ("demo", "calibrate"):
        assert command in result.stdout
    sub = run_process("calibrate", "--help")
    for kind in ("intrinsics", "stereo", "extrinsics"):
        assert kind in sub.stdout


def test_calibrate_intrinsics_json_and_camera_file(capsys, tmp_path):
    out = tmp_path / "left.json"
    left = sorted(REAL_SET.glob("left*.jpg"))
    code, stdout, _ = run(capsys, "calibrate", "intrinsics", *left, "--pattern", "9x6",
                          "--square-mm", "25", "--max-view-error", "0.5", "--out", out, "--json")
    assert code == 0
    result = json.loads(stdout)
    assert result["dropped"] == ["left02.jpg"]
    assert set(result["per_view_errors"]) == {p.name for p in left} - {"left02.jpg"}
    assert result["initial_per_view_errors"]["left02.jpg"] > 0.7
    assert result["rms"] < result["initial_rms"]
    camera = load_cameras(out)[0]
    np.testing.assert_allclose(camera.K, result["K"])
    assert camera.image_size == (640, 480) and not camera.has_pose


@pytest.mark.parametrize("keep_all", ["0", "none"])
def test_max_view_error_zero_or_none_keeps_every_view(capsys, tmp_path, keep_all):
    folder = tmp_path / "left"
    folder.mkdir()
    for path in REAL_SET.glob("left*.jpg"):
        shutil.copy(path, folder)
    code, stdout, _ = run(capsys, "calibrate", "intrinsics", folder, "--max-view-error", keep_all,
                          "--out", tmp_path / "c.json", "--json")
    result = json.loads(stdout)
    assert code == 0 and result["dropped"] == [] and len(result["per_view_errors"]) == 13
    assert result["per_view_errors"]["left02.jpg"] > 0.7


def test_calibrate_stereo_reports_baseline(capsys, tmp_path):
    out = tmp_path / "pair.json"
    code, stdout, _ = run(capsys, "calibrate", "stereo",
                          "--left", *sorted(REAL_SET.glob("left*.jpg")),
                          "--right", *sorted(REAL_SET.glob("right*.jpg")),
                          "--out", out, "--json")
    assert code == 0
    result = json.loads(stdout)
    cameras = load_cameras(out)
    assert [c.name for c in cameras] == ["left", "right"]
    baseline = np.linalg.norm(cameras[1].center - cameras[0].center)
    assert result["baseline_mm"] == pytest.approx(baseline)
    assert result["rms"] < 0.6 and len(result["T"]) == 3 and len(result["R"]) == 3


def test_readable_summary_without_json(capsys, tmp_path):
    code, stdout, _ = run(capsys, "calibrate", "intrinsics", *sorted(REAL_SET.glob("right*.jpg")),
                          "--out", tmp_path / "c.json")
    assert code == 0 and "rms" in stdout and "fx" in stdout
    with pytest.raises(json.JSONDecodeError):
        json.loads(stdout)


@pytest.fixture(scope="module")
def wall_shots(tmp_path_factory):
    """A camera file of both rigs (intrinsics only) and one wall-board image per camera."""
    return wall_board_shots(tmp_path_factory.mktemp("wall"))


def test_calibrate_extrinsics_writes_world_poses(capsys, tmp_path, wall_shots):
    truth, cams_file, images = wall_shots
    out = tmp_path / "posed.json"
    code, stdout, _ = run(capsys, "calibrate", "extrinsics", "--cameras", cams_file, *images,
                          "--out", out, "--json")
    assert code == 0
    result = json.loads(stdout)
    assert set(result["cameras"]) == {c.name for c in truth}
    for cam, loaded in zip(truth, load_cameras(out), strict=True):
        assert result["cameras"][cam.name]["reprojection_error_px"] < 0.2
        np.testing.assert_allclose(loaded.t, cam.t, atol=2.0)
        assert rotation_angle(loaded.R @ cam.R.T) < np.radians(0.15)


def test_extrinsics_go_on_for_the_other_cameras_when_one_image_lacks_the_board(tmp_path, wall_shots):
    _, cams_file, images = wall_shots
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((1920, 1080), 80, np.uint8))
    out = tmp_path / "posed.json"
    result = run_process("calibrate", "extrinsics", "--cameras", cams_file, images[0], blank,
                         *images[2:], "--out", out, "--json")
    assert result.returncode == 2
    assert "blank.png: wall board not found" in result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert "error" in summary["cameras"]["left-low"]
    posed = load_cameras(out)
    assert [c.has_pose for c in posed] == [True, False, True, True]


# --- bad input: one clear line, exit code 2, no traceback --------------------------


def _assert_clean_failure(result, *fragments):
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vreelab: error:")
    for fragment in fragments:
        assert fragment in lines[0]


def test_empty_folder(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run_process("calibrate", "intrinsics", empty, "--out", tmp_path / "c.json")
    _assert_clean_failure(result, "empty", "no image files")


def test_file_that_is_not_an_image(tmp_path):
    fake = tmp_path / "left01.jpg"
    fake.write_text("this is not a JPEG")
    result = run_process("calibrate", "intrinsics", fake, "--out", tmp_path / "c.json")
    _assert_clean_failure(result, "left01.jpg", "not a readable image")
    assert not (tmp_path / "c.json").exists()


def test_board_never_found(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"noise{i}.png"), rng.integers(0, 255, (480, 640), np.uint8))
    result = run_process("calibrate", "intrinsics", tmp_path, "--out", tmp_path / "c.json")
    _assert_clean_failure(result, "found in 0 of 3 images")


def test_truncated_camera_file(tmp_path, wall_shots):
    _, cams_file, images = wall_shots
    broken = tmp_path / "cams.json"
    broken.write_text(cams_file.read_text()[:300])
    result = run_process("calibrate", "extrinsics", "--cameras", broken, *images)
    _assert_clean_failure(result, "cams.json", "not valid JSON")


def test_camera_file_with_a_missing_field(tmp_path, wall_shots):
    _, cams_file, images = wall_shots
    data = json.loads(cams_file.read_text())
    del data["cameras"][2]["dist"]
    broken = tmp_path / "cams.json"
    broken.write_text(json.dumps(data))
    result = run_process("calibrate", "extrinsics", "--cameras", broken, *images)
    _assert_clean_failure(result, "cams.json", "cameras[2].dist: missing")


def test_missing_image_and_wrong_image_count(tmp_path, wall_shots):
    _, cams_file, images = wall_shots
    result = run_process("calibrate", "intrinsics", tmp_path / "nope.jpg", "--out", tmp_path / "c.json")
    _assert_clean_failure(result, "nope.jpg", "no such file")
    result = run_process("calibrate", "extrinsics", "--cameras", cams_file, *images[:2])
    _assert_clean_failure(result, "holds 4 cameras, got 2 images")


def test_bad_option_values_exit_with_2(tmp_path):
    result = run_process("calibrate", "intrinsics", REAL_SET, "--pattern", "nine", "--out",
                         tmp_path / "c.json")
    _assert_clean_failure(result, "pattern")
    result = run_process("calibrate", "intrinsics", REAL_SET, "--max-view-error", "-3",
                         "--out", tmp_path / "c.json")
    assert result.returncode == 2 and "Traceback" not in result.stderr


def test_demo_runs_on_the_shipped_data(capsys, tmp_path):
    code, stdout, _ = run(capsys, "demo", "--out", tmp_path, "--seconds", "1.5", "--lockstep", "--json")
    assert code == 0
    result = json.loads(stdout)
    assert (tmp_path / "cameras.json").exists() and (tmp_path / "reprojection_errors.png").exists()
    assert result["stereo"]["baseline_mm"] > 0
    assert len(load_cameras(tmp_path / "cameras.json")) == 2
    streams = result["tracking"]["streams"]
    positions = {"pos/left_hand", "pos/left_foot", "pos/right_hand", "pos/right_foot"}
    assert {s for s in streams if s.startswith("pos/")} == positions
    for name, stream in streams.items():
        if name.startswith("pos/"):
            assert stream["tracked_fraction"] > 0.8 and stream["error_mm"]["rms"] < 10.0
    # Every datagram the loop sent reached the demo's receiver.
    ports = result["received"]["ports"]
    for name, sent in result["tracking"]["streams_sent"].items():
        assert ports[str(result["tracking"]["ports"][name])]["received"] == sent
    assert (tmp_path / "live_session.png").stat().st_size > 50_000


def test_an_image_header_claiming_too_many_pixels_is_one_line(tmp_path, capsys):
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    bomb = tmp_path / "bomb.png"
    header = chunk(b"IHDR", struct.pack(">IIBBBBB", 50000, 50000, 8, 2, 0, 0, 0))
    bomb.write_bytes(b"\x89PNG\r\n\x1a\n" + header + chunk(b"IDAT", zlib.compress(b"\x00" * 10))
                     + chunk(b"IEND", b""))
    assert main(["handpose", str(bomb), "--json"]) == 2
    err = capsys.readouterr().err
    assert "bomb.png: not a readable image" in err and "Traceback" not in err


def test_a_bug_is_one_line_with_its_own_exit_code_and_json_stays_strict(monkeypatch, capsys):
    from vreelab.cli import _common, receive

    def broken(args):
        raise RuntimeError("something inside")

    monkeypatch.setattr(receive, "run", broken)
    monkeypatch.delenv("VREELAB_DEBUG", raising=False)
    assert main(["receive", "--seconds", "0.1"]) == _common.EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "RuntimeError: something inside" in err
    _common.print_json({"a": float("nan"), "b": [1.0, float("inf")], "c": np.array([np.nan, 2.0])})
    assert json.loads(capsys.readouterr().out) == {"a": None, "b": [1.0, None], "c": [None, 2.0]}


def test_version():
    import vreelab

    result = run_process("--version")
    assert result.returncode == 0 and result.stdout == f"vreelab {vreelab.__version__}\n"
    assert vreelab.__version__ == "0.1.0"


def _subparsers(parser, path=()):
    """(command path, parser) for ``parser`` and every command below it."""
    import argparse

    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                assert helps.get(name), f"{' '.join((*path, name))}: no one-line help in the list"
                yield from _subparsers(sub, (*path, name))


def _shown(default) -> list:
    """Ways a help text may show ``default``."""
    if default is False:
        return ["off"]
    forms = [str(default)]
    if isinstance(default, float):
        forms.append(f"{default:g}")
    return forms


def test_every_option_says_what_it_means_and_its_default():
    import argparse

    from vreelab.cli import build_parser

    skipped = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
    commands, checked = [], 0
    for path, parser in _subparsers(build_parser()):
        if path:
            commands.append(" ".join(path))
            assert parser.description and "\n" not in parser.description, path
        formatter = parser._get_formatter()
        for action in parser._actions:
            if isinstance(action, skipped):
                continue
            name = " ".join((*path, action.option_strings[0] if action.option_strings else action.dest))
            assert action.help and action.help != argparse.SUPPRESS, f"{name}: no help"
            text = formatter._expand_help(action)
            if action.default is not None:
                assert "default" in text, f"{name}: the default {action.default!r} is not shown"
                assert any(form in text for form in _shown(action.default)), \
                    f"{name}: the help does not show the default {action.default!r}: {text!r}"
            checked += 1
    assert {"demo", "sim", "locate", "receive", "handpose", "calibrate intrinsics", "calibrate stereo",
            "calibrate extrinsics", "orient", "magcal"} <= set(commands)
    assert checked > 40


def test_sim_shows_progress_on_stderr_and_keeps_stdout_one_json_object(capsys, tmp_path):
    code, stdout, err = run(capsys, "sim", "resting-marker", "--seconds", "0.2", "--out", tmp_path / "r",
                            "--json")
    assert code == 0
    result = json.loads(stdout)  # the whole of stdout is the one object
    assert stdout.count("\n") == 1
    total = sum(result["frames"].values())
    lines = err.strip().splitlines()
    assert 1 <= len(lines) <= 10  # captured stderr is no terminal: a line per tenth at most
    assert all(line.startswith("sim resting-marker: ") for line in lines)
    assert lines[-1] == f"sim resting-marker: 100 % ({total}/{total} frames)"
    assert "\r" not in err


class _Terminal:
    def __init__(self):
        import io

        self.buffer = io.StringIO()

    def isatty(self):
        return True

    def write(self, text):
        self.buffer.write(text)

    def flush(self):
        pass


def test_progress_rewrites_one_line_on_a_terminal_and_writes_tenths_elsewhere():
    import io

    from vreelab.cli._progress import Progress

    terminal = _Terminal()
    with Progress("job", "items", stream=terminal) as progress:
        for done in range(1, 6):
            progress(done, 5)
    assert terminal.buffer.getvalue() == "".join(f"\rjob: {100 * k // 5:3d} % ({k}/5 items)"
                                                 for k in range(1, 6)) + "\n"
    # Stopped early: the open line is closed, so the error message starts a line of its own.
    terminal = _Terminal()
    with pytest.raises(RuntimeError), Progress("job", stream=terminal) as progress:
        progress(1, 4)
        raise RuntimeError("stop")
    assert terminal.buffer.getvalue() == "\rjob:  25 % (1/4)\n"
    log = io.StringIO()
    progress = Progress("job", "frames", stream=log)
    for done in range(1, 1001):
        progress(done, 1000)
    lines = log.getvalue().splitlines()
    assert lines == [f"job: {10 * k:3d} % ({100 * k}/1000 frames)" for k in range(1, 11)]


def test_handpose_window_limits_are_the_hand_package_s_named_after_the_option(capsys, tmp_path):
    path = tmp_path / "wall.png"
    cv2.imwrite(str(path), np.full((120, 160, 3), (60, 90, 120), np.uint8))
    for box, message in [("50,50,40,60", "--box: expected xmin < xmax"),
                         ("200,10,260,70", "--box: (200, 10, 260, 70) lies outside the 160x120 image"),
                         ("0,0,10,10", "window: expected at least 16 x 16 px, got 10 x 10")]:
        code, stdout, err = run(capsys, "handpose", path, f"--box={box}", "--json")
        assert code == 2 and stdout == "", box
        assert err.count("\n") == 1 and message in err, err


def test_receive_shows_its_listening_time_as_progress_and_keeps_stdout_json(capsys):
    from vreelab.net import find_free_base

    code, out, err = run(capsys, "receive", "--seconds", "1.5", "--base-port", find_free_base(), "--json")
    assert code == 0
    assert json.loads(out)["seconds"] >= 1.5
    assert err.splitlines() == ["receive:  50 % (1/2 s)", "receive: 100 % (2/2 s)"]
