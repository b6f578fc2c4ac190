"""Bad input: exit code 2 and one line on stderr naming the option, file or field, before any
work and without writing; the library's own checks raise ValueError naming the field."""

import hashlib
import json
import math
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import assert_refused, run
from synthetic import wall_rigs

from vreelab import calibration
from vreelab.calibration import Checkerboard, WallBoard
from vreelab.camera import Camera, load_cameras, save_cameras
from vreelab.cli import main
from vreelab.datasets import data_path
from vreelab.inertial import alignment_from_json, mag_calibration_from_json
from vreelab.live.session import load_session
from vreelab.sim.boards import render_texture, wall_board_texture
from vreelab.sources.images import read_gray
from vreelab.sources.imu import read_imu_file

REAL_SET = data_path("calibration", "opencv-9x6-stereo")






def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def real_pairs(tmp_path):
    """Copies of four pairs of the real 9x6 set (a test may ask to overwrite them)."""
    folder = tmp_path / "set"
    folder.mkdir()
    left, right = [], []
    for number in ("01", "03", "04", "05"):
        for side, paths in (("left", left), ("right", right)):
            paths.append(Path(shutil.copy(REAL_SET / f"{side}{number}.jpg", folder)))
    return left, right


def board_image(columns, rows, square_px=20, margin_px=20):
    """A fronto-parallel checkerboard with ``columns`` x ``rows`` inner corners, and its corners (px)."""
    squares_x, squares_y = columns + 1, rows + 1
    image = np.full((squares_y * square_px + 2 * margin_px, squares_x * square_px + 2 * margin_px),
                    255, np.uint8)
    for j in range(squares_y):
        for i in range(squares_x):
            if (i + j) % 2 == 0:
                y, x = margin_px + j * square_px, margin_px + i * square_px
                image[y:y + square_px, x:x + square_px] = 0
    grid = np.mgrid[1:squares_x, 1:squares_y].T.reshape(-1, 2)
    return image, margin_px + grid * square_px - 0.5  # corners lie between pixel centres


# --- the board's pattern: what OpenCV's detector takes -------------------------------------------

@pytest.mark.parametrize("pattern", ["2x2", "3x2", "2x9", "0x0", "-3x4"])
def test_patterns_opencv_refuses_are_refused_naming_the_option(capsys, tmp_path, real_pairs, pattern):
    left, right = real_pairs
    out = tmp_path / "cams.json"
    assert_refused(capsys, ["calibrate", "intrinsics", *left, f"--pattern={pattern}", "--out", out],
                   "--pattern", unwritten=[out])
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right,
                            f"--pattern={pattern}", "--out", out], "--pattern", unwritten=[out])
    with pytest.raises(ValueError, match=r"^pattern: need at least 3x3"):
        Checkerboard.from_pattern(pattern, 25.0)


def test_the_smallest_pattern_is_opencvs_and_it_is_found():
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    blank = np.full((100, 100), 128, np.uint8)
    for too_small in ((2, 2), (3, 2), (2, 3)):
        with pytest.raises(cv2.error):
            cv2.findChessboardCorners(blank, too_small, flags=flags)
    image, truth = board_image(3, 3)
    corners = calibration.detect_checkerboard(image, Checkerboard(3, 3, 10.0), subpix_window=5)
    assert corners is not None
    # Corner order may start at either end of the symmetric board.
    error = min(np.abs(corners - truth).max(), np.abs(corners[::-1] - truth).max())
    assert error < 0.3


# --- images too small for the board, a pair of two sizes -----------------------------------------

@pytest.mark.parametrize("side", [1, 2, 5, 10, 14])
def test_images_smaller_than_the_detector_takes_are_refused_naming_the_file(capsys, tmp_path, side):
    path = tmp_path / f"tiny{side}.png"
    cv2.imwrite(str(path), np.full((side, side), 128, np.uint8))
    out = tmp_path / "cam.json"
    assert_refused(capsys, ["calibrate", "intrinsics", path, path, path, "--out", out],
                   path, f"{side}x{side}", unwritten=[out])
    with pytest.raises(ValueError, match=r"^tiny\.png: image: .*too small"):
        calibration.detect_checkerboard_views([np.zeros((side, side), np.uint8)],
                                              Checkerboard(9, 6, 25.0), ["tiny.png"])


def test_the_smallest_image_side_is_where_opencvs_detector_stops_failing():
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    smallest = calibration.MIN_BOARD_IMAGE_PX
    for width, height in ((smallest - 1, 200), (200, smallest - 1)):
        with pytest.raises(cv2.error):
            cv2.findChessboardCorners(np.full((height, width), 128, np.uint8), (9, 6), flags=flags)
        with pytest.raises(ValueError, match=r"^image:"):
            calibration.check_checkerboard_image((width, height), Checkerboard(9, 6, 25.0), 2)
    found, _ = cv2.findChessboardCorners(np.full((smallest, 200), 128, np.uint8), (9, 6), flags=flags)
    assert not found  # no error: a blank image without a board
    calibration.check_checkerboard_image((200, smallest), Checkerboard(9, 6, 25.0), 5)
    # A board of more squares than pixels is refused even where OpenCV would take the image.
    with pytest.raises(ValueError, match=r"^image: .*smaller than the board's 41x7 squares"):
        calibration.check_checkerboard_image((30, 30), Checkerboard(40, 6, 25.0), 2)


def test_a_stereo_pair_of_two_sizes_is_refused_naming_both_images(capsys, tmp_path, real_pairs):
    left, right = real_pairs
    bigger = tmp_path / "right_big.png"
    cv2.imwrite(str(bigger), cv2.resize(read_gray(right[2]), (800, 600)))
    # Every right image the same size, but not the left ones' ...
    others = []
    for i, path in enumerate(right):
        other = tmp_path / f"r{i}.png"
        cv2.imwrite(str(other), cv2.resize(read_gray(path), (800, 600)))
        others.append(other)
    out = tmp_path / "cams.json"
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *others, "--out", out],
                   "--right", others[0], left[0], "800x600", "640x480", unwritten=[out])
    # ... or one right image differing from the others.
    mixed = [*right[:2], bigger, right[3]]
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *mixed, "--out", out],
                   bigger, "800x600", unwritten=[out])


# --- the corner refinement window: what cornerSubPix takes ----------------------------------------

def test_a_window_larger_than_the_image_takes_is_refused_naming_the_option(capsys, tmp_path, real_pairs):
    left, _ = real_pairs
    out = tmp_path / "cam.json"
    assert_refused(capsys, ["calibrate", "intrinsics", *left, "--subpix-window", "1000000", "--out", out],
                   "--subpix-window", "2000005", "640x480", left[0], unwritten=[out])
    # 640x480 takes a half size up to (480 - 5) // 2 = 237.
    assert_refused(capsys, ["calibrate", "intrinsics", *left, "--subpix-window", "238", "--out", out],
                   "--subpix-window", unwritten=[out])


def test_the_window_limit_is_cornersubpixs():
    corner = np.array([[[12.0, 12.0]]], np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
    board = Checkerboard(3, 3, 10.0)
    half = 11
    needed = 2 * half + calibration.boards.SUBPIX_MARGIN_PX
    with pytest.raises(cv2.error):
        cv2.cornerSubPix(np.zeros((needed - 1, needed - 1), np.uint8), corner.copy(), (half, half),
                         (-1, -1), criteria)
    cv2.cornerSubPix(np.zeros((needed, needed), np.uint8), corner.copy(), (half, half), (-1, -1), criteria)
    with pytest.raises(ValueError, match=r"^subpix_window: a half size of 11 px needs an image of at least "
                                         r"27"):
        calibration.check_checkerboard_image((needed - 1, 100), board, half)
    calibration.check_checkerboard_image((needed, needed), board, half)
    for bad in (0, -1, 1.5, True, "big"):
        with pytest.raises(ValueError, match=r"^subpix_window: expected a positive integer"):
            calibration.check_checkerboard_image((640, 480), board, bad)


def test_the_automatic_window_stays_within_what_cornersubpix_takes():
    # A board filling a 60 px image: 0.4 of its 12 px spacing would be 4, within (60 - 5) // 2.
    image, truth = board_image(3, 3, square_px=12, margin_px=6)
    corners = calibration.detect_checkerboard(image, Checkerboard(3, 3, 10.0), subpix_window="auto")
    assert corners is not None
    error = min(np.abs(corners - truth).max(), np.abs(corners[::-1] - truth).max())
    assert error < 0.3


# --- the square's size: a range where the calibration is scale-free ---------------------------------

@pytest.mark.parametrize("size", ["1e300", "1e-300", "nan", "inf", "-inf", "0", "-1", "0.001", "20000"])
def test_square_sizes_outside_the_range_are_refused_naming_the_option(capsys, tmp_path, real_pairs, size):
    left, right = real_pairs
    out = tmp_path / "cams.json"
    assert_refused(capsys, ["calibrate", "intrinsics", *left, f"--square-mm={size}", "--out", out],
                   "--square-mm", unwritten=[out])
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right, f"--square-mm={size}",
                            "--out", out], "--square-mm", unwritten=[out])


def test_extrinsics_board_sizes_outside_the_range_are_refused_naming_the_option(capsys, tmp_path):
    camera = Camera("cam", [[500, 0, 32], [0, 500, 24], [0, 0, 1]], [0] * 5, (64, 48))
    cams_file = tmp_path / "cams.json"
    save_cameras(cams_file, [camera])
    before = digest(cams_file)
    image = tmp_path / "shot.png"
    cv2.imwrite(str(image), np.full((48, 64), 90, np.uint8))
    for option, value in (("--square-mm", "1e300"), ("--square-mm", "1e-300"), ("--marker-mm", "1e300"),
                          ("--marker-mm", "1e-300"), ("--marker-mm", "nan"), ("--square-mm", "inf")):
        assert_refused(capsys, ["calibrate", "extrinsics", "--cameras", cams_file, image,
                                f"{option}={value}"], option)
    assert digest(cams_file) == before
    for bad in (dict(square_mm=math.inf, marker_mm=75.0), dict(square_mm=1e300, marker_mm=75.0),
                dict(square_mm=100.0, marker_mm=1e-300)):
        with pytest.raises(ValueError, match=r"^(square|marker)_mm: expected a size between 0.01 and 10000"):
            WallBoard(**bad)


def test_the_calibration_is_the_same_across_the_square_range():
    """Within [0.01 mm, 10 m] OpenCV's intrinsics do not depend on the board's scale."""
    paths = sorted(REAL_SET.glob("left*.jpg"))[:6]
    views = calibration.detect_checkerboard_views([read_gray(p) for p in paths], Checkerboard(9, 6, 25.0),
                                                  [p.name for p in paths])
    results = {}
    for size in (calibration.MIN_SQUARE_MM, 25.0, calibration.MAX_SQUARE_MM):
        scaled = [calibration.BoardView(v.name, v.image_points, v.object_points * (size / 25.0), v.ids, True)
                  if v.found else v for v in views]
        results[size] = calibration.calibrate_intrinsics(scaled, (640, 480), max_view_error=None)
    reference = results[25.0]
    for size, result in results.items():
        np.testing.assert_allclose(result.camera.K, reference.camera.K, rtol=1e-4, atol=1e-3)
        assert result.rms == pytest.approx(reference.rms, rel=1e-4)
        for (_, t), (_, t_ref) in zip(result.board_poses, reference.board_poses, strict=True):
            np.testing.assert_allclose(t, t_ref * (size / 25.0), rtol=1e-3)
    for size in (calibration.MIN_SQUARE_MM, calibration.MAX_SQUARE_MM):
        assert Checkerboard(9, 6, size).square_mm == size
    for size in (calibration.MIN_SQUARE_MM / 2, calibration.MAX_SQUARE_MM * 2, 0.0, math.nan):
        with pytest.raises(ValueError, match=r"^square_mm: expected a size between"):
            Checkerboard(9, 6, size)


# --- camera, session and calibration files: huge numbers, deep nesting, binary content ------------

def _camera_entry():
    return {"version": 1, "units": "mm", "cameras": [
        {"name": "cam", "rig": "", "role": "ir", "image_size": [640, 480],
         "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]], "dist": [0.0] * 5}]}


def _huge(data: dict, set_field) -> str:
    """``data`` as JSON text with the JSON integer 10**400 where ``set_field`` puts a marker."""
    set_field(data, "HUGE")
    return json.dumps(data).replace('"HUGE"', str(10 ** 400))


DEEP = "[" * 100_000 + "]" * 100_000
BINARY = b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x81 not text"


def test_camera_files_with_huge_numbers_deep_nesting_or_binary_content_name_file_and_field(tmp_path):
    cases = {
        "K": (lambda d, v: d["cameras"][0]["K"][0].__setitem__(0, v), r"cameras\[0\]\.K\[0\]\[0\]"),
        "image_size": (lambda d, v: d["cameras"][0]["image_size"].__setitem__(1, v),
                       r"cameras\[0\]\.image_size\[1\]"),
        "line_time_s": (lambda d, v: d["cameras"][0].__setitem__("line_time_s", v),
                        r"cameras\[0\]\.line_time_s"),
        "residual": (lambda d, v: d["cameras"][0].__setitem__("reprojection_error_px", v),
                     r"cameras\[0\]\.reprojection_error_px"),
    }
    for name, (set_field, field) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(_huge(_camera_entry(), set_field))
        with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: {field}: a number too large"):
            load_cameras(path)
    (tmp_path / "deep.json").write_text(DEEP)
    with pytest.raises(ValueError, match=r"deep\.json: not valid JSON \(nested too deeply\)"):
        load_cameras(tmp_path / "deep.json")
    (tmp_path / "binary.json").write_bytes(BINARY)
    with pytest.raises(ValueError, match=r"binary\.json: not UTF-8 text"):
        load_cameras(tmp_path / "binary.json")
    (tmp_path / "digits.json").write_text(json.dumps(_camera_entry()).replace("640", "9" * 5000))
    with pytest.raises(ValueError, match=r"digits\.json: not valid JSON \(an integer of more than"):
        load_cameras(tmp_path / "digits.json")
    # The valid file itself loads: the checks are on the numbers, not on the layout.
    (tmp_path / "good.json").write_text(json.dumps(_camera_entry()))
    assert load_cameras(tmp_path / "good.json")[0].image_size == (640, 480)


def test_commands_reading_such_camera_files_exit_2_naming_the_file(capsys, tmp_path):
    image = tmp_path / "ir.png"
    cv2.imwrite(str(image), np.zeros((480, 640), np.uint8))
    huge = tmp_path / "huge.json"
    huge.write_text(_huge(_camera_entry(), lambda d, v: d["cameras"][0]["K"][0].__setitem__(0, v)))
    deep = tmp_path / "deep.json"
    deep.write_text(DEEP)
    binary = tmp_path / "binary.json"
    binary.write_bytes(BINARY)
    for path, fragment in ((huge, "cameras[0].K[0][0]"), (deep, "nested too deeply"), (binary, "UTF-8")):
        assert_refused(capsys, ["locate", "--cameras", path, image], path, fragment)
        assert_refused(capsys, ["calibrate", "extrinsics", "--cameras", path, image], path, fragment)
        assert_refused(capsys, ["session", "new", tmp_path / "s.json", "--cameras", path], path, fragment,
                       unwritten=[tmp_path / "s.json"])


def test_session_files_with_huge_numbers_deep_nesting_or_binary_content_name_file_and_field(capsys, tmp_path):
    (tmp_path / "cams.json").write_text(json.dumps(_camera_entry()))
    base = {"version": 2, "cameras": "cams.json"}
    cases = {
        "threshold": (lambda d, v: d.__setitem__("threshold_dn", v), "threshold_dn"),
        "volume": (lambda d, v: d.__setitem__("volume_mm", [[0, v], [0, 1], [0, 1]]), "volume_mm[0][1]"),
        "roi": (lambda d, v: d.__setitem__("masks", {"cam": {"roi": [[0, 0], [v, 0], [0, 5]]}}),
                "masks.cam.roi[1][0]"),
        "settings": (lambda d, v: d.__setitem__("camera_settings", {"tracking": {"exposure": v}}),
                     "camera_settings.tracking.exposure"),
    }
    for name, (set_field, field) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(_huge(dict(base), set_field))
        with pytest.raises(ValueError, match="^" + re.escape(f"{path}: {field}: a number too large")):
            load_session(path)
        for action in ("show", "check"):
            assert_refused(capsys, ["session", action, path], path, field)
    (tmp_path / "deep.json").write_text(DEEP)
    (tmp_path / "binary.json").write_bytes(BINARY)
    for name, fragment in (("deep", "nested too deeply"), ("binary", "not UTF-8 text")):
        with pytest.raises(ValueError, match=fragment):
            load_session(tmp_path / f"{name}.json")
        assert_refused(capsys, ["session", "show", tmp_path / f"{name}.json"], f"{name}.json", fragment)


def _magcal_entry():
    return {"version": 1, "kind": "magnetometer", "hard_iron": [1.0, 2.0, 3.0],
            "soft_iron": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "field_uT": 48.0}


def test_magnetometer_calibrations_with_huge_numbers_deep_nesting_or_binary_content(capsys, tmp_path):
    assert mag_calibration_from_json(json.dumps(_magcal_entry()), "MAG.json").field_ut == 48.0
    for set_field, field in ((lambda d, v: d["hard_iron"].__setitem__(2, v), r"hard_iron\[2\]"),
                             (lambda d, v: d.__setitem__("field_uT", v), "field_uT"),
                             (lambda d, v: d.__setitem__("quality", {"gaps_percent": v}),
                              r"quality\.gaps_percent")):
        with pytest.raises(ValueError, match=rf"^MAG\.json: {field}: a number too large"):
            mag_calibration_from_json(_huge(_magcal_entry(), set_field), "MAG.json")
    with pytest.raises(ValueError, match=r"^MAG\.json: not JSON \(nested too deeply\)"):
        mag_calibration_from_json(DEEP, "MAG.json")
    with pytest.raises(ValueError, match=r"^MAG\.json: not UTF-8 text"):
        mag_calibration_from_json(BINARY, "MAG.json")
    with pytest.raises(ValueError, match=r"^ALIGN\.json: not JSON \(nested too deeply\)"):
        alignment_from_json(DEEP, "ALIGN.json")
    # In a session: inline, and as a file the session names.
    (tmp_path / "cams.json").write_text(json.dumps(_camera_entry()))
    inline = tmp_path / "inline.json"
    inline.write_text(_huge({"version": 2, "cameras": "cams.json", "magcal": {"1": _magcal_entry()}},
                            lambda d, v: d["magcal"]["1"].__setitem__("field_uT", v)))
    assert_refused(capsys, ["session", "check", inline], inline, "magcal.1.field_uT")
    (tmp_path / "mag.json").write_text(DEEP)
    named = tmp_path / "named.json"
    named.write_text(json.dumps({"version": 2, "cameras": "cams.json", "magcal": {"1": "mag.json"}}))
    assert_refused(capsys, ["session", "check", named], "mag.json", "nested too deeply")


# --- names: the writer follows the reader's rules -----------------------------------------------

def test_save_cameras_refuses_what_load_cameras_would_and_writes_nothing(tmp_path):
    good = Camera("cam", [[500, 0, 320], [0, 500, 240], [0, 0, 1]], [0] * 5, (640, 480))
    path = tmp_path / "cams.json"
    save_cameras(path, [good])
    loaded = load_cameras(path)[0]
    np.testing.assert_array_equal(loaded.K, good.K)
    before = digest(path)
    for bad, field in ((Camera("", good.K, good.dist, good.image_size), r"cameras\[0\]\.name"),
                       (Camera("cam", good.K, good.dist, good.image_size, rig=None), r"cameras\[0\]\.rig"),
                       (Camera("cam", good.K, good.dist, good.image_size, role="uv"), r"cameras\[0\]\.role"),
                       (Camera("cam", [[np.nan, 0, 320], [0, 500, 240], [0, 0, 1]], good.dist,
                               good.image_size), r"cameras\[0\]\.K")):
        with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: {field}: .*not written"):
            save_cameras(path, [bad])
        assert digest(path) == before
    new = tmp_path / "new.json"
    with pytest.raises(ValueError, match="name"):
        save_cameras(new, [Camera("", good.K, good.dist, good.image_size)])
    assert not new.exists()


def test_calibrate_refuses_names_the_camera_file_refuses_before_any_work(capsys, tmp_path):
    # The images are not images: the names are checked before any is read.
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    out = tmp_path / "cams.json"
    assert_refused(capsys, ["calibrate", "intrinsics", junk, "--name", "", "--out", out], "--name",
                   unwritten=[out])
    for names in ("", ",", "a,", "a,a", "a,b,c"):
        assert_refused(capsys, ["calibrate", "stereo", "--left", junk, "--right", junk, f"--names={names}",
                                "--out", out], "--names", unwritten=[out])


# --- outputs: checked before the images are read ----------------------------------------------------

def test_outputs_that_cannot_take_a_camera_file_are_refused_before_the_images_are_read(capsys, tmp_path):
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    folder = tmp_path / "folder"
    folder.mkdir()
    for out, fragment in (("/dev/full", "not a regular file"), ("/proc/version", "cannot write"),
                          (folder, "is a folder"), (tmp_path / "missing" / "c.json", "does not exist")):
        assert_refused(capsys, ["calibrate", "intrinsics", junk, "--out", out], out, fragment)
        assert_refused(capsys, ["calibrate", "stereo", "--left", junk, "--right", junk, "--out", out],
                       out, fragment)


def test_an_output_that_is_an_input_image_is_refused_and_the_image_kept(capsys, tmp_path, real_pairs):
    left, right = real_pairs
    before = digest(left[1])
    assert_refused(capsys, ["calibrate", "intrinsics", *left, "--out", left[1]], left[1], "also an input")
    assert_refused(capsys, ["calibrate", "intrinsics", left[0].parent, "--out", left[1]], "also an input")
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right, "--out", left[1]],
                   left[1], "also an input")
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right, "--out", right[2]],
                   right[2], "also an input")
    assert digest(left[1]) == before


@pytest.fixture(scope="module")
def wall_shot(tmp_path_factory):
    """One portrait camera of the wall rigs (intrinsics only in its file) and its wall-board image."""
    folder = tmp_path_factory.mktemp("wall")
    truth = wall_rigs()[0]
    image = folder / "shot.png"
    cv2.imwrite(str(image), render_texture(truth, wall_board_texture(WallBoard()), background=70,
                                           blur_sigma_px=0.6, noise_std=2.0,
                                           rng=np.random.default_rng(4)))
    return truth, image


def test_extrinsics_refuse_an_image_as_output_and_update_the_camera_file_in_place(capsys, tmp_path,
                                                                                 wall_shot):
    truth, shot = wall_shot
    image = shutil.copy(shot, tmp_path / "shot.png")
    cams_file = tmp_path / "cams.json"
    save_cameras(cams_file, [Camera(truth.name, truth.K, truth.dist, truth.image_size, rig=truth.rig)])
    before = digest(tmp_path / "shot.png")
    for out in (image, "/dev/full", tmp_path):
        assert_refused(capsys, ["calibrate", "extrinsics", "--cameras", cams_file, image, "--out", out], out)
    assert digest(tmp_path / "shot.png") == before
    assert not load_cameras(cams_file)[0].has_pose
    # Without --out the camera file itself is updated (the one output that is also an input).
    code, _, err = run(capsys, "calibrate", "extrinsics", "--cameras", cams_file, image)
    assert code == 0, err
    posed = load_cameras(cams_file)[0]
    np.testing.assert_allclose(posed.t, truth.t, atol=2.0)
    np.testing.assert_allclose(posed.R, truth.R, atol=2e-3)


# --- raw IMU files: only real numbers --------------------------------------------------------------

def _imu_arrays(n=120):
    rng = np.random.default_rng(5)
    return {"gyr": rng.normal(0, 0.01, (n, 3)), "acc": np.tile([0.0, 0.0, 9.81], (n, 1)),
            "mag": np.tile([20.0, 0.0, -40.0], (n, 1)), "t": np.arange(n) / 75.0}


@pytest.mark.parametrize(("name", "key", "value", "fragment"), [
    ("complex", "gyr", np.zeros((120, 3)) + 1j, "complex numbers"),
    ("complex_t", "t", np.arange(120) + 0j, "complex numbers"),
    ("bool", "acc", np.ones((120, 3), bool), "booleans"),
    ("text", "mag", np.full((120, 3), "1.0"), "text"),
    ("bytes", "mag", np.full((120, 3), b"1"), "bytes"),
    ("object", "gyr", np.array([[1.0, 2.0, None]] * 120, dtype=object), "not a readable array"),
    ("record", "gyr", np.zeros(120, dtype=[("x", float), ("y", float), ("z", float)]), "records"),
    ("dates", "t", np.arange(120).astype("datetime64[s]"), "dates"),
    ("shape", "acc", np.zeros((120, 3, 1)), "expected shape (120, 3)"),
    ("rows", "mag", np.zeros((119, 3)), "expected shape (120, 3)"),
    ("nan_time", "t", np.full(120, np.nan), "no finite time"),
])
def test_imu_npz_arrays_that_are_not_real_numbers_are_refused_naming_file_and_array(capsys, tmp_path, name,
                                                                                     key, value, fragment):
    path = tmp_path / f"{name}.npz"
    np.savez(path, **(_imu_arrays() | {key: value}))
    with pytest.raises(ValueError) as info:
        read_imu_file(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: ") and fragment in message, message
    out = tmp_path / "q.npy"
    assert_refused(capsys, ["orient", path, "--rate", "75", "--out", out], path, f"{key}:", fragment,
                   unwritten=[out])
    assert_refused(capsys, ["magcal", path, "--out", tmp_path / "MAG.json"], path, fragment,
                   unwritten=[tmp_path / "MAG.json"])


def test_imu_files_without_a_finite_reading_are_refused_and_nan_readings_stay_data(capsys, tmp_path):
    arrays = _imu_arrays()
    path = tmp_path / "nan.npz"
    np.savez(path, **{key: value if key == "t" else np.full_like(value, np.nan)
                      for key, value in arrays.items()})
    with pytest.raises(ValueError, match=r"nan\.npz: no finite reading"):
        read_imu_file(path)
    assert_refused(capsys, ["orient", path, "--rate", "75", "--out", tmp_path / "q.npy"], path, "no finite",
                   unwritten=[tmp_path / "q.npy"])
    # One sensor without a reading is data (the filters skip it); the values come back as stored.
    some = tmp_path / "no_mag.npz"
    np.savez(some, **(arrays | {"mag": np.full((120, 3), np.nan)}))
    data = read_imu_file(some)
    assert np.isnan(data["mag"]).all()
    np.testing.assert_array_equal(data["acc"], arrays["acc"])
    np.testing.assert_array_equal(data["t"], arrays["t"])
    assert_refused(capsys, ["magcal", some, "--out", tmp_path / "MAG.json"], some, "finite",
                   unwritten=[tmp_path / "MAG.json"])
    # Integer and half-precision arrays are real numbers: read as float64, values kept.
    ints = tmp_path / "ints.npz"
    np.savez(ints, gyr=np.zeros((4, 3), np.int16), acc=np.array([[0, 0, 10]] * 4, np.uint8),
             mag=np.array([[20, 0, -40]] * 4, np.float16))
    data = read_imu_file(ints)
    assert data["acc"].dtype == np.float64
    np.testing.assert_array_equal(data["mag"], [[20.0, 0.0, -40.0]] * 4)


# --- text that is not Unicode: lone surrogates from a command line or a JSON escape -----------------

def test_names_that_are_not_unicode_are_refused_on_the_command_line_and_in_files(capsys, tmp_path,
                                                                                 real_pairs):
    left, right = real_pairs
    out = tmp_path / "cams.json"
    # An undecodable byte of a command line arrives as a lone surrogate (surrogateescape).
    assert_refused(capsys, ["calibrate", "intrinsics", *left, "--name", "cam\udcff", "--out", out],
                   "--name", "not valid Unicode", unwritten=[out])
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right, "--rig", "\udcff",
                            "--out", out], "--rig", unwritten=[out])
    assert_refused(capsys, ["calibrate", "stereo", "--left", *left, "--right", *right,
                            "--names", "a,\ud800", "--out", out], "--names", unwritten=[out])
    K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
    with pytest.raises(ValueError, match=r"cameras\[0\]\.name: .*not valid Unicode"):
        save_cameras(out, [Camera("cam\udcff", K, [0.0] * 5, (640, 480))])
    assert not out.exists()
    entry = _camera_entry()
    entry["cameras"][0]["name"] = "cam\udcff"
    out.write_text(json.dumps(entry))  # json writes the surrogate as the escape \udcff
    assert "\\udcff" in out.read_text()
    with pytest.raises(ValueError, match=r"cameras\[0\]\.name: not valid Unicode"):
        load_cameras(out)
    (tmp_path / "good.json").write_text(json.dumps(_camera_entry()))
    session = tmp_path / "session.json"
    session.write_text(json.dumps({"version": 2, "cameras": "good.json", "camera_ids": {"\udcff": "usb-1"}}))
    message = assert_refused(capsys, ["session", "show", session], session, "not valid Unicode")
    assert "\\udcff" in message  # the field, written so that any output can hold it
    # A character outside the BMP, escaped as a surrogate pair, is text.
    entry["cameras"][0]["name"] = "cam\U0001f600"
    out.write_text(json.dumps(entry))
    assert load_cameras(out)[0].name == "cam\U0001f600"


# --- session new: every output checked before the first is written ---------------------------------

def test_session_new_checks_its_outputs_and_seed_before_writing_anything(capsys, tmp_path):
    cams = tmp_path / "cams.json"
    # The session file cannot be written: the simulator's camera file is not written either.
    assert_refused(capsys, ["session", "new", tmp_path / "missing" / "s.json", "--sim", "--cameras", cams],
                   "missing", "does not exist", unwritten=[cams])
    assert_refused(capsys, ["session", "new", "/dev/full", "--sim", "--cameras", cams], "/dev/full",
                   unwritten=[cams])
    # The session file over its own camera file.
    cams.write_text(json.dumps(_camera_entry()))
    before = digest(cams)
    assert_refused(capsys, ["session", "new", cams, "--cameras", cams], cams, "also an input")
    assert_refused(capsys, ["session", "new", cams, "--sim", "--cameras", cams], cams, "same file")
    assert digest(cams) == before
    # numpy's generators take non-negative seeds: argparse's usage error names the option.
    with pytest.raises(SystemExit) as info:
        main(["session", "new", str(tmp_path / "s.json"), "--sim", "--seed", "-5"])
    assert info.value.code == 2
    assert "--seed: expected a non-negative whole number" in capsys.readouterr().err.strip().splitlines()[-1]
    assert not (tmp_path / "s.json").exists() and not (tmp_path / "cameras.json").exists()


def test_extrinsics_refuse_an_unreadable_or_mis_sized_image_before_posing_any_camera(capsys, tmp_path,
                                                                                    wall_shot):
    truth, shot = wall_shot
    cams_file = tmp_path / "cams.json"
    bare = [Camera(name, truth.K, truth.dist, truth.image_size, rig=truth.rig) for name in ("a", "b")]
    save_cameras(cams_file, bare)
    before = digest(cams_file)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((48, 64), 90, np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    for second, fragment in ((tmp_path / "missing.png", "no such image file"), (junk, "not a readable image"),
                             (small, "image is 64x48, camera 'b' is calibrated for 1080x1920")):
        assert_refused(capsys, ["calibrate", "extrinsics", "--cameras", cams_file, shot, second],
                       second, fragment)
        assert digest(cams_file) == before  # camera a, whose image is fine, is not written either
