"""No argument list makes the command line fail with a bug: every run ends with exit code 0
(done) or 2 (bad input, one line naming it), never 3 (an internal error).

The arguments mix valid values with extreme and malformed ones (0, -1, nan, inf, 1e300, 1e-300,
huge integers, empty strings, unicode, folders, devices, missing, binary and truncated files)
for the commands that finish in a moment: ``calibrate``, ``locate``, ``handpose --box``,
``orient``, ``magcal FILE``, ``session new|check|show`` and ``sim`` of a few frames. Left out:
``receive``, ``track``, ``demo`` and ``magcal --listen`` (they run for seconds, waiting on a
network or a clock).
"""

import json
import os
import shutil

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from vreelab.calibration import WallBoard
from vreelab.camera import Camera, look_at, save_cameras
from vreelab.cli import main
from vreelab.datasets import data_path
from vreelab.inertial import MagCalibration
from vreelab.sim.boards import render_texture, wall_board_texture
from vreelab.sim.imu import simulate_imu, tumbling_motion

REAL_SET = data_path("calibration", "opencv-9x6-stereo")
ALLOWED = {0, 2}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Every input the arguments name, good and bad, in one folder; outputs go to ``out/``."""
    root = tmp_path_factory.mktemp("property")
    paths = {}
    for side in ("left", "right"):
        for number in ("01", "03", "04"):
            paths[f"{side}{number}"] = shutil.copy(REAL_SET / f"{side}{number}.jpg", root)
    for side in (1, 10, 20):
        paths[f"tiny{side}"] = root / f"tiny{side}.png"
        cv2.imwrite(str(paths[f"tiny{side}"]), np.full((side, side), 128, np.uint8))
    paths["big"] = root / "big.png"
    cv2.imwrite(str(paths["big"]), np.full((600, 800), 90, np.uint8))
    paths["ir"] = root / "ir.png"
    ir = np.full((480, 640), 20, np.uint8)
    cv2.circle(ir, (320, 240), 4, 255, -1)
    cv2.imwrite(str(paths["ir"]), ir)
    paths["rgb"] = root / "rgb.png"
    cv2.imwrite(str(paths["rgb"]), (np.random.default_rng(0).random((64, 64, 3)) * 255).astype(np.uint8))
    paths["binary"] = root / "binary.json"
    paths["binary"].write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x81 binary")
    paths["empty"] = root / "empty.json"
    paths["empty"].write_text("")

    K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
    posed = []
    for name, x in (("a", -300.0), ("b", 300.0)):
        R, t = look_at([x, 0.0, 2000.0], [0.0, 0.0, 0.0])
        posed.append(Camera(name, K, [0.0] * 5, (640, 480), R, t))
    paths["cams"] = root / "cams.json"
    save_cameras(paths["cams"], posed)
    texture = wall_board_texture(WallBoard())
    for camera in posed:
        paths[f"wall_{camera.name}"] = root / f"wall_{camera.name}.png"
        cv2.imwrite(str(paths[f"wall_{camera.name}"]),
                    render_texture(camera, texture, background=70, rng=np.random.default_rng(1)))
    paths["bare"] = root / "bare.json"
    save_cameras(paths["bare"], [Camera("a", K, [0.0] * 5, (640, 480))])
    text = paths["cams"].read_text()
    paths["truncated"] = root / "truncated.json"
    paths["truncated"].write_text(text[: len(text) // 2])
    paths["huge"] = root / "huge.json"
    paths["huge"].write_text(text.replace("500.0", str(10 ** 400), 1))
    paths["deep"] = root / "deep.json"
    paths["deep"].write_text("[" * 100_000 + "]" * 100_000)

    paths["session"] = root / "session.json"
    assert main(["session", "new", str(paths["session"]), "--cameras", str(paths["cams"])]) == 0
    text = paths["session"].read_text()
    paths["session_truncated"] = root / "session_truncated.json"
    paths["session_truncated"].write_text(text[: len(text) // 2])

    sim = simulate_imu(tumbling_motion(3.0), 20.0, seed=3)  # turned enough for magcal to accept it
    paths["imu_npz"] = root / "imu.npz"
    np.savez(paths["imu_npz"], gyr=sim.gyr, acc=sim.acc, mag=sim.mag_raw, t=sim.t)
    paths["imu_csv"] = root / "imu.csv"
    table = np.column_stack([sim.t, sim.acc, sim.gyr, sim.mag_raw])
    np.savetxt(paths["imu_csv"], table, delimiter=",", header="t,ax,ay,az,gx,gy,gz,mx,my,mz",
               comments="", fmt="%.9g")
    paths["imu_complex"] = root / "complex.npz"
    np.savez(paths["imu_complex"], gyr=sim.gyr + 1j, acc=sim.acc, mag=sim.mag_raw)
    paths["imu_nan"] = root / "nan.npz"
    np.savez(paths["imu_nan"], gyr=np.full((50, 3), np.nan), acc=np.full((50, 3), np.nan),
             mag=np.full((50, 3), np.nan))
    paths["mag"] = root / "MAG.json"
    paths["mag"].write_text(MagCalibration([1.0, 2.0, 3.0], np.eye(3), 48.0).to_json())
    paths["mag_truncated"] = root / "MAG_truncated.json"
    paths["mag_truncated"].write_text(paths["mag"].read_text()[:20])
    paths["recording"] = root / "recording"
    assert main(["sim", "resting-marker", "--seconds", "0.2", "--out", str(paths["recording"])]) == 0
    paths["folder"] = root / "folder"
    paths["folder"].mkdir()
    (root / "out").mkdir()
    return root, {key: str(value) for key, value in paths.items()}


# --- arguments: each run breaks at most two of them, the others keep valid values ---------------

NUMBERS = ["0", "-1", "nan", "inf", "-inf", "1e300", "1e-300", "-1e300", str(10 ** 30), "9" * 400, "",
           "abc", "٣", "1e5", "auto", "none", "0x10", "1_000"]
NAMES = ["", " ", "ü", "名前", "a" * 300, "\x00", "\udcff", "a,", ",", "a,a", "a,b,c", "right,left"]
PATTERNS = ["2x2", "3x2", "x", "9x6x1", "0x0", "-3x4", "1000000x1000000", "", "9×6", "nan", "3x3", "6x9"]
BOXES = ["50,50,10,10", "-5,-5,5,5", "0,0,1e300,1", "nan,0,1,1", "1,2,3", "0,0,100000,100000", "",
         "0,0,0,0", "30,30,31,31", "-100000,-100000,100000,100000", "1e300,1e300,1e300,1e300"]
VOLUMES = ["0,0,0,0,0,0", "1,2,3", "nan,0,0,1,1,1", "-1e300,-1e300,-1e300,1e300,1e300,1e300", "",
           "a,b,c,d,e,f", "1000,1000,1000,0,0,0", "0,1e-300,0,1e-300,0,1e-300"]
BAD_PATHS = ["folder", "/dev/null", "missing.json", "binary", "empty", "", "deep", "huge"]
#: An option left out (its default used).
OMIT = None
#: A flag given (no value).
FLAG = "FLAG"
#: Where an output may be the run's first input.
INPUT = "INPUT"


def _paths(files, keys):
    _, paths = files
    return [paths.get(key, key) for key in keys]


def _bad_outs(files):
    root, paths = files
    return [paths["folder"], "/dev/null", "/dev/full", "/proc/version", str(root / "nowhere" / "x.json"), "",
            INPUT]


@st.composite
def _arguments(draw, spec):
    """An argument list from ``spec``, (name, valid values, bad values) in order; a name that does
    not start with ``--`` is positional, a value that is a list is several arguments."""
    broken = draw(st.sets(st.sampled_from([name for name, _, _ in spec]), max_size=2))
    argv, inputs = [], []
    for name, valid, bad in spec:
        value = draw(st.sampled_from(bad if name in broken and bad else valid))
        if value is OMIT:
            continue
        if value == INPUT:
            value = inputs[0] if inputs else "/dev/null"
        values = value if isinstance(value, list) else [value]
        if not name.startswith("--"):
            argv += values
            inputs += values
        elif value == FLAG:
            argv.append(name)
        elif isinstance(value, list):
            argv += [name, *values]
            inputs += values
        else:
            argv.append(f"{name}={value}")  # the = form: a value may start with a minus
    return argv


def _image_lists(files, good, others):
    """Valid lists of the good images, and lists mixing in the others."""
    good_paths, other_paths = _paths(files, good), _paths(files, others)
    return ([good_paths, good_paths[:3], good_paths[::-1]],
            [[p] for p in other_paths] + [[*good_paths[:2], p] for p in other_paths] + [good_paths[:1], []])


def commands(files):
    root, paths = files
    out = str(root / "out" / "result.json")
    left, left_bad = _image_lists(files, ["left01", "left03", "left04"],
                                  ["tiny1", "tiny10", "tiny20", "big", "rgb", "right01", *BAD_PATHS])
    right, right_bad = _image_lists(files, ["right01", "right03", "right04"],
                                    ["tiny1", "tiny20", "big", "left01", *BAD_PATHS])
    board = [("--pattern", [OMIT, "9x6"], PATTERNS), ("--square-mm", [OMIT, "25", "0.01", "10000"], NUMBERS),
             ("--subpix-window", [OMIT, "11", "auto", "5"], [*NUMBERS, "238", "1000000"]),
             ("--max-view-error", [OMIT, "1", "none", "0.2"], NUMBERS)]
    cameras = [OMIT, paths["cams"]], _paths(files, ["bare", "truncated", *BAD_PATHS])
    intrinsics = _arguments([("images", left, left_bad), *board, ("--name", [OMIT, "cam"], NAMES),
                             ("--rig", [OMIT, "rig"], NAMES), ("--role", [OMIT, "rgb"], ["uv", ""]),
                             ("--json", [OMIT, FLAG], []), ("--out", [out], _bad_outs(files))])
    stereo = _arguments([("--left", left, left_bad), ("--right", right, right_bad), *board,
                         ("--names", [OMIT, "l,r"], NAMES), ("--rig", [OMIT, "rig"], NAMES),
                         ("--out", [out], _bad_outs(files))])
    extrinsics = _arguments([
        ("--cameras", [[paths["cams"]]], [[p] for p in cameras[1]]),
        ("images", [[paths["wall_a"], paths["wall_b"]], [paths["ir"], paths["wall_b"]]],
         [[paths["wall_a"]], [paths["big"], paths["ir"]], [paths["tiny1"], paths["ir"]],
          [paths["binary"], paths["ir"]], [paths["wall_b"], paths["wall_a"]]]),
        ("--board", [OMIT, "9x7", "5x5"], ["3x3", "2x2", "100x100", "x", "", "9x7x1", "-9x7", "1e3x3"]),
        ("--square-mm", [OMIT, "100"], NUMBERS), ("--marker-mm", [OMIT, "75"], NUMBERS),
        ("--dictionary", [OMIT, "DICT_4X4_50", "DICT_ARUCO_ORIGINAL"],
         ["DICT_NOPE", "", "dict_4x4_50", "__class__", "DICT_4X4_50\x00", "DICT_4X4_50 "]),
        ("--out", [OMIT, out], _bad_outs(files))])
    gates = [("--threshold", [OMIT, "100"], [*NUMBERS, "255", "256"]),
             ("--epipolar-tolerance", [OMIT, "2"], NUMBERS),
             ("--max-reprojection-error", [OMIT, "2"], NUMBERS),
             ("--volume", [OMIT, "-1000,-1000,-10,1000,1000,3000"], VOLUMES), ("--json", [OMIT, FLAG], [])]
    locate_images = _arguments([
        ("--cameras", [[paths["cams"]]], [OMIT, *[[p] for p in cameras[1]]]),
        ("images", [[paths["ir"], paths["ir"]]], [[paths["ir"]], [paths["big"], paths["ir"]],
                                                  [paths["rgb"], paths["ir"]], [paths["folder"], paths["ir"]],
                                                  [paths["tiny1"], paths["ir"]], OMIT]),
        *gates, ("--time", [OMIT], ["0", "nan"])])
    locate_recording = _arguments([
        ("--recording", [[paths["recording"]]],
         [[p] for p in _paths(files, ["folder", "missing", "binary"])]),
        ("--time", ["0.1", "0", "0.2"], [OMIT, *NUMBERS, "-1e300", "1e300"]),
        ("--cameras", [OMIT], [[paths["cams"]], [paths["bare"]], [paths["huge"]]]),
        ("images", [OMIT], [[paths["ir"]]]), *gates])
    locate = st.one_of(locate_images, locate_recording)
    # Always with --box: without it the hand is searched for with the learned network (seconds).
    handpose = _arguments([
        ("image", [paths["rgb"]], _paths(files, ["ir", "tiny1", "left01", *BAD_PATHS])),
        ("--box", ["0,0,64,64", "10,10,50,50", "-20,-20,40,40", "60,60,90,90"], BOXES),
        ("--fixed-thresholds", [OMIT, FLAG], []), ("--json", [OMIT, FLAG], [])])
    imu_bad = _paths(files, ["imu_complex", "imu_nan", "cams", "rgb", *BAD_PATHS])
    orient = _arguments([
        ("input", _paths(files, ["imu_npz", "imu_csv"]), imu_bad),
        ("--rate", ["100", "75", "1"], NUMBERS),
        # Not an input as --out: the fixtures stay as they are for the other runs.
        ("--out", [str(root / "out" / "q.npy")], ["/dev/full", "/proc/version", paths["folder"],
                                                   str(root / "nowhere" / "q.npy")]),
        ("--filter", [OMIT, "complementary", "mahony"], ["kalman", ""]),
        ("--calibration", [OMIT, paths["mag"]], _paths(files, ["mag_truncated", "cams", *BAD_PATHS])),
        ("--no-mag", [OMIT, FLAG], []), ("--float32", [OMIT, FLAG], []), ("--json", [OMIT, FLAG], [])])
    magcal = _arguments([
        ("input", _paths(files, ["imu_npz", "imu_csv"]), imu_bad),
        ("--out", [str(root / "out" / "MAG.json")], _bad_outs(files)),
        ("--header", [OMIT, str(root / "out" / "mag.h")], _bad_outs(files)), ("--json", [OMIT, FLAG], [])])
    session_new = _arguments([
        ("file", [str(root / "out" / "s.json")], [paths["folder"], "/dev/full", "/proc/version",
                                                  str(root / "nowhere" / "s.json"), ""]),
        ("--cameras", [[paths["cams"]]], [OMIT, *[[p] for p in cameras[1]]]),
        ("--volume", [OMIT, "-1000,1000,-1000,1000,0,3000"], VOLUMES),
        ("--threshold", [OMIT, "80"], [*NUMBERS, "255"]),
        ("--magcal", [OMIT, f"1={paths['mag']}"], [f"2={paths['deep']}", f"5={paths['mag']}", "1=", "x=y",
                                                   f"1={paths['folder']}", f"1={paths['huge']}"]),
        ("--alignment", [OMIT], _paths(files, ["mag", *BAD_PATHS])), ("--json", [OMIT, FLAG], [])])
    session_read = _arguments([
        ("file", [paths["session"]], _paths(files, ["session_truncated", "cams", *BAD_PATHS])),
        ("--json", [OMIT, FLAG], [])])
    # Short recordings of the scenes that render fast (a quarter of a second each). Never "" or "."
    # as --out: the recording would go into the folder the tests run in.
    sim = _arguments([
        ("scene", ["resting-marker", "empty", "hand", "climber"], []),
        ("--seconds", ["0.05", "0.02"], ["0", "-1", "nan", "inf", "1e-300", "1e300", "", "abc", "9" * 400]),
        ("--seed", [OMIT, "7"], ["-1", str(10 ** 30), "abc", "", "1e3"]),
        ("--cameras-on-host", [OMIT, "1", "4"], ["0", "-1", "abc"]),
        ("--synchronised", [OMIT, FLAG], []), ("--json", [OMIT, FLAG], []),
        ("--out", [str(root / "out" / "recording")],
         ["/dev/null", "/proc/recording", str(root / "out" / "q.npy"), str(root / "out" / "result.json")])])
    return st.one_of(
        sim.map(lambda a: ["sim", *a]),
        intrinsics.map(lambda a: ["calibrate", "intrinsics", *a]),
        stereo.map(lambda a: ["calibrate", "stereo", *a]),
        extrinsics.map(lambda a: ["calibrate", "extrinsics", *a]),
        locate.map(lambda a: ["locate", *a]),
        handpose.map(lambda a: ["handpose", *a]),
        orient.map(lambda a: ["orient", *a]),
        magcal.map(lambda a: ["magcal", *a]),
        session_new.map(lambda a: ["session", "new", *a]),
        st.tuples(st.sampled_from(["check", "show"]), session_read).map(lambda a: ["session", a[0], *a[1]]),
    )


def _copy_cameras_updated_in_place(argv, files):
    """``calibrate extrinsics`` without --out updates its --cameras file: give it a copy."""
    root, paths = files
    if argv[:2] != ["calibrate", "extrinsics"] or "--out" in argv:
        return argv
    index = argv.index("--cameras") + 1
    if argv[index] in (paths["cams"], paths["bare"]):
        copy = root / "out" / "cams_copy.json"
        shutil.copy(argv[index], copy)
        argv = [*argv[:index], str(copy), *argv[index + 1:]]
    return argv


#: Argument lists per run: 600 take about half a minute; VREELAB_PROPERTY_EXAMPLES asks for more.
@settings(max_examples=int(os.environ.get("VREELAB_PROPERTY_EXAMPLES", "600")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@given(data=st.data())
def test_no_argument_list_ends_in_an_internal_error(capsys, files, data):
    argv = _copy_cameras_updated_in_place(data.draw(commands(files), label="argv"), files)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage error
        code = exc.code
    _, err = capsys.readouterr()
    event(f"{' '.join(argv[:2] if argv[0] in ('calibrate', 'session') else argv[:1])}: exit {code}")
    assert code in ALLOWED, f"exit {code} for {argv!r}: {err.strip()[-400:]}"
    assert "Traceback" not in err, err
    if code == 2 and "usage:" not in err:
        # One line naming what is wrong, after any warnings or progress of the run.
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith("vreelab: error:"), err


def test_the_valid_choices_run_and_give_the_truth(capsys, files):
    """The valid values among the choices run to exit 0 with the right result (the property is not
    about refusals only)."""
    root, paths = files

    def run_json(*argv):
        code = main([*argv, "--json"])
        out, err = capsys.readouterr()
        assert code == 0, (argv, err)
        return json.loads(out)

    result = run_json("calibrate", "intrinsics", paths["left01"], paths["left03"], paths["left04"],
                      "--out", str(root / "out" / "valid.json"))
    assert result["image_size"] == [640, 480] and result["rms"] < 0.5
    # The blob at the image centre of both cameras, which look at the origin: the origin.
    points = run_json("locate", "--cameras", paths["cams"], paths["ir"], paths["ir"])["points"]
    assert len(points) == 1
    np.testing.assert_allclose(points[0]["xyz"], [0.0, 0.0, 0.0], atol=5.0)
    posed = run_json("calibrate", "extrinsics", "--cameras", paths["cams"], paths["wall_a"], paths["wall_b"],
                     "--out", str(root / "out" / "posed.json"))["cameras"]
    np.testing.assert_allclose(posed["a"]["center_mm"], [-300.0, 0.0, 2000.0], atol=15.0)
    np.testing.assert_allclose(posed["b"]["center_mm"], [300.0, 0.0, 2000.0], atol=15.0)
    samples = run_json("orient", paths["imu_npz"], "--rate", "75", "--out", str(root / "out" / "valid.npy"))
    assert samples["samples"] == len(np.load(paths["imu_npz"])["t"])
    assert run_json("session", "check", paths["session"])["ok"] is True
