"""The session file (vreelab.live.session), the calibration stage (vreelab.live.calibration) and
``python -m vreelab session``."""

import json
from dataclasses import replace

import numpy as np
import pytest

from vreelab.camera import load_cameras, rotation_angle, save_cameras, save_mask
from vreelab.cli import main
from vreelab.conventions import LIMBS
from vreelab.experiments.optical import interference_masks
from vreelab.inertial import MagCalibration
from vreelab.live.calibration import calibration_stage, simulated_calibration_frames
from vreelab.live.session import (
    DEFAULT_TRACKER_IDS,
    check_session,
    load_session,
    new_session,
    save_session,
    session_from_dict,
)
from vreelab.sources import SimulatedWall

SEED = 0
#: The wall board's corners are found to about 0.1 px (the report's reprojection error) at about
#: 2.6 m with f = 1360 px: a pose to a few tenths of a millimetre across and a few millimetres in
#: depth, a few hundredths of a degree. The bounds leave a factor of about three.
MAX_ROTATION_DEG = 0.2
MAX_CENTRE_MM = 10.0


@pytest.fixture(scope="module")
def wall():
    return SimulatedWall("climber", seconds=1.0, seed=SEED, include_rgb=True)


@pytest.fixture()
def cams_file(tmp_path, wall):
    path = tmp_path / "cameras.json"
    save_cameras(path, wall.cameras)
    return path


def magcal_dict(offset=1.0):
    return MagCalibration([offset, -2.0, 3.0], np.diag([1.0, 1.1, 0.9]), 48.0).to_dict()


# --- the file ----------------------------------------------------------------------------------

def test_round_trip(tmp_path, cams_file):
    (tmp_path / "mag").mkdir()
    (tmp_path / "mag" / "one.json").write_text(json.dumps(magcal_dict()))
    save_mask(tmp_path / "lh.png", np.ones((1920, 1080), bool))
    data = {"version": 1, "kind": "session", "cameras": "cameras.json",
            "masks": {"left-high": {"roi": [[10, 10], [1000, 12], [900, 1800]], "interference": "lh.png"}},
            "volume_mm": [[-1000, 1000], [-1500, 1500], [-20, 1500]], "threshold_dn": 80,
            "tracker_ids": {"left_hand": 2, "left_foot": 1, "right_hand": 3, "right_foot": 4},
            "magcal": {"1": "mag/one.json", "2": magcal_dict(5.0)},
            "alignment": {"version": 1, "enu_to_wall": [1, 0, 0, 0], "sensor_to_limb": {}},
            "camera_ids": {"left-high": "usb-046d_HD_Pro_Webcam_C920_0123ABCD-video-index0"},
            "camera_settings": {"calibration": {"exposure": 300, "gain": 100},
                                "tracking": {"exposure": 3, "focus": 0}}}
    path = tmp_path / "session.json"
    path.write_text(json.dumps(data))
    session = load_session(path)
    assert check_session(path) == []
    assert session.volume_mm == ((-1000.0, 1000.0), (-1500.0, 1500.0), (-20.0, 1500.0))
    assert session.limb_of(2) == "left_hand"
    calibrations = session.mag_calibrations()
    np.testing.assert_allclose(calibrations[1].hard_iron, [1, -2, 3])
    np.testing.assert_allclose(calibrations[2].hard_iron, [5, -2, 3])
    np.testing.assert_allclose(session.load_alignment().enu_to_wall, [1, 0, 0, 0])
    roi = session.roi_masks(load_cameras(cams_file)[:1])["left-high"]
    assert roi[900, 500] and not roi[1900, 10]
    # Saved elsewhere, the relative paths are rewritten to name the same files.
    (tmp_path / "elsewhere").mkdir()
    moved = save_session(tmp_path / "elsewhere" / "s.json", session)
    assert moved.cameras_file == "../cameras.json" and moved.magcal[1] == "../mag/one.json"
    assert check_session(tmp_path / "elsewhere" / "s.json") == []
    again = load_session(tmp_path / "elsewhere" / "s.json")
    assert again.to_dict() == {**session.to_dict(), "cameras": "../cameras.json",
                               "masks": {"left-high": {**session.to_dict()["masks"]["left-high"],
                                                       "interference": "../lh.png"}},
                               "magcal": {"1": "../mag/one.json", "2": magcal_dict(5.0)}}


def test_defaults_and_new_session(tmp_path, cams_file, wall):
    session = new_session(cams_file, tmp_path / "s.json")
    assert session.tracker_ids == DEFAULT_TRACKER_IDS == {limb: k + 1 for k, limb in enumerate(LIMBS)}
    assert session.threshold_dn is None  # the adaptive threshold
    # The default volume is that of the file's IR cameras (the RGB cameras do not triangulate).
    from vreelab.optical import tracking_volume

    assert session.volume_mm == tracking_volume([c for c in wall.cameras if c.role == "ir"])
    assert load_session(tmp_path / "s.json").to_dict() == session.to_dict()
    # Cameras without extrinsics: no volume yet, computed once they are calibrated.
    bare = tmp_path / "bare.json"
    save_cameras(bare, [replace(c, R=None, t=None) for c in wall.cameras])
    assert new_session(bare, tmp_path / "b.json").volume_mm is None


BASE = {"version": 1, "cameras": "cameras.json"}


@pytest.mark.parametrize("change, field", [
    ({"version": 3}, "version"),
    ({"hand_backend": "learned"}, "hand_backend"),  # version 1 has no backend
    ({"version": 2, "hand_backend": "neural"}, "hand_backend"),
    ({"cameras": 3}, "cameras"),
    ({"colour": 1}, "colour"),
    ({"kind": "camera file"}, "kind"),
    ({"masks": {"left-high": {"roi": [[0, 0], [1, 1]]}}}, "masks.left-high.roi"),
    ({"masks": {"left-high": {"roi": [[0, 0], [1, 1], [2, "x"]]}}}, "masks.left-high.roi"),
    ({"masks": {"left-high": {"interference": "mask.jpg"}}}, "masks.left-high.interference"),
    ({"masks": {"left-high": {"polygon": []}}}, "masks.left-high.polygon"),
    ({"volume_mm": [[0, 1], [0, 1]]}, "volume_mm"),
    ({"volume_mm": [[0, 1], [0, 1], [1, 0]]}, "volume_mm: z"),
    ({"volume_mm": [[0, 1], [0, 1], [0, "far"]]}, "volume_mm"),
    ({"threshold_dn": 300}, "threshold_dn"),
    ({"threshold_dn": True}, "threshold_dn"),
    ({"tracker_ids": {**DEFAULT_TRACKER_IDS, "left_hand": 2}}, "tracker_ids"),
    ({"tracker_ids": {**DEFAULT_TRACKER_IDS, "left_hand": 5}}, "tracker_ids.left_hand"),
    ({"tracker_ids": {"left_hand": 1}}, "tracker_ids"),
    ({"tracker_ids": {**DEFAULT_TRACKER_IDS, "tail": 1}}, "tracker_ids.tail"),
    ({"magcal": {"0": "raw.json"}}, "magcal.0"),
    ({"magcal": {"1": {**magcal_dict(), "field_uT": -1}}}, "magcal.1: field_uT"),
    ({"magcal": {"1": 7}}, "magcal.1"),
    ({"alignment": {"version": 1, "enu_to_wall": [2, 0, 0, 0]}}, "alignment: enu_to_wall"),
    ({"camera_ids": {"left-high": ""}}, "camera_ids.left-high"),
    ({"camera_settings": {"warmup": {}}}, "camera_settings.warmup"),
    ({"camera_settings": {"tracking": {"iso": 100}}}, "camera_settings.tracking.iso"),
    ({"camera_settings": {"tracking": {"gain": "high"}}}, "camera_settings.tracking.gain"),
])
def test_every_wrong_field_is_named(change, field):
    with pytest.raises(ValueError) as error:
        session_from_dict({**BASE, **change}, "my-session.json")
    message = str(error.value)
    assert message.startswith("my-session.json: ") and f" {field}" in message, message
    assert "\n" not in message


def test_unreadable_files_name_the_file(tmp_path):
    with pytest.raises(ValueError, match=r"missing\.json: cannot read"):
        load_session(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text('{"version": 1,')
    with pytest.raises(ValueError, match=r"broken\.json: not valid JSON"):
        load_session(tmp_path / "broken.json")
    assert check_session(tmp_path / "missing.json")[0].startswith(str(tmp_path / "missing.json"))


def test_check_finds_what_the_references_get_wrong(tmp_path, cams_file):
    save_mask(tmp_path / "small.png", np.ones((10, 10), bool))
    (tmp_path / "bad-mag.json").write_text(json.dumps({**magcal_dict(), "soft_iron": [[1, 0, 0]]}))
    data = {**BASE, "masks": {"left-high": {"interference": "small.png"},
                              "right-low": {"roi": [[-50, -50], [-10, -50], [-10, -10]]},
                              "left-rgb": {"interference": "small.png"},
                              "nobody": {"roi": [[0, 0], [5, 0], [5, 5]]}},
            "magcal": {"3": "bad-mag.json", "4": "absent.json"}, "alignment": "no-alignment.json",
            "camera_ids": {"ghost": "usb-1"}}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    problems = check_session(path)
    expected = ["masks.left-high.interference", "masks.right-low.roi", "masks.left-rgb",
                "masks.nobody", "magcal.3", "magcal.4", "alignment", "camera_ids.ghost"]
    for field in expected:
        assert any(f"{path}: {field}" in p for p in problems), (field, problems)
    assert len(problems) == len(expected) + 1  # left-rgb: not an IR camera, and the wrong size
    # A camera file that does not load is one problem naming the cameras field.
    path.write_text(json.dumps({**BASE, "cameras": "nowhere.json"}))
    assert check_session(path) == [f"{path}: cameras: {tmp_path / 'nowhere.json'}: cannot read camera "
                                   f"file (No such file or directory)"]


# --- the calibration stage ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibrated(tmp_path_factory, wall):
    folder = tmp_path_factory.mktemp("stage")
    save_cameras(folder / "bare.json", [replace(c, R=None, t=None) for c in wall.cameras if c.role == "ir"])
    session = new_session(folder / "bare.json", folder / "session.json")
    board, empty = simulated_calibration_frames(seed=SEED, seconds=1.0)
    return session, calibration_stage(session, session.load_cameras(), board, empty)


def test_stage_recovers_the_true_extrinsics(calibrated, wall):
    _, (cameras, _, report) = calibrated
    truth = {c.name: c for c in wall.cameras}
    assert [c.name for c in cameras] == [c.name for c in wall.ir_cameras]
    for camera in cameras:
        true = truth[camera.name]
        assert np.degrees(rotation_angle(camera.R @ true.R.T)) < MAX_ROTATION_DEG
        assert np.linalg.norm(camera.center - true.center) < MAX_CENTRE_MM
        step = report.steps[camera.name]["extrinsics"]
        assert step["status"] == "computed" and step["reprojection_error_px"] < 0.5
    # No volume stored: the default one of the calibrated cameras, close to the true cameras'.
    from vreelab.optical import tracking_volume

    np.testing.assert_allclose(np.array(report.volume_mm),
                               np.array(tracking_volume([c for c in wall.cameras if c.role == "ir"])),
                               atol=100.0)


def test_stage_masks_the_interference_spots(calibrated):
    _, (cameras, masks, report) = calibrated
    empty = SimulatedWall("empty", seconds=1.0, seed=SEED)
    # The same masks as the optical experiments' (one procedure).
    reference = interference_masks(SEED)
    for camera in cameras:
        np.testing.assert_array_equal(masks[camera.name], reference[camera.name])
        spots = empty.renderers[camera.name].interference
        assert spots
        for spot in spots:
            x, y = (round(v) for v in spot.center_px)
            assert not masks[camera.name][y, x], (camera.name, spot)
        # Only the spots: well under 1 % of the image is masked.
        assert (~masks[camera.name]).mean() < 0.01
        assert report.steps[camera.name]["interference"] == {
            "status": "computed", "frames": 30, "masked_px": int((~masks[camera.name]).sum())}
        assert report.steps[camera.name]["roi"]["status"] == "computed"


def test_a_failing_camera_is_reported_and_the_rest_go_on(calibrated, tmp_path):
    session = calibrated[0]
    board, empty = simulated_calibration_frames(seed=SEED, seconds=0.2)
    board["left-low"] = np.zeros_like(board["left-low"])  # the board hidden from one camera
    del empty["right-high"]  # no empty-scene frames for another
    bare = session.load_cameras()
    kept, masks, report = calibration_stage(session, bare, board, empty)
    assert [c.name for c in kept] == ["left-high", "right-low"]
    assert set(masks) == {"left-high", "right-low"}
    assert report.left_out == ("left-low", "right-high")
    left_low = report.steps["left-low"]["extrinsics"]
    assert left_low["status"] == "failed" and "wall board not found" in left_low["reason"]
    assert report.steps["right-high"]["interference"] == {"status": "failed",
                                                          "reason": "no frames of the empty scene"}


def test_loaded_steps_are_reused_and_redo_recomputes(calibrated, tmp_path):
    session, (cameras, masks, report) = calibrated
    # Store the computed interference masks and an ROI; the stage then loads them.
    for name, mask in report.interference.items():
        save_mask(tmp_path / f"{name}.png", mask)
    polygon = ((100.0, 100.0), (1000.0, 100.0), (1000.0, 1800.0), (100.0, 1800.0))
    stored = replace(save_session(tmp_path / "s.json", session),
                     interference={n: f"{n}.png" for n in report.interference}, rois={"left-high": polygon})
    kept, loaded_masks, loaded = calibration_stage(stored, cameras)
    assert [c.name for c in kept] == [c.name for c in cameras]
    for name in loaded_masks:
        steps = loaded.steps[name]
        assert steps["extrinsics"]["status"] == "loaded" and steps["interference"]["status"] == "loaded"
    roi = loaded_masks["left-high"] | ~masks["left-high"]  # the ROI alone, spots aside
    assert not roi[50, 50] and roi[900, 500]
    assert loaded.steps["left-high"]["roi"]["status"] == "loaded"
    # Named in redo, a step is computed again even though stored; with no frames it fails.
    _, _, again = calibration_stage(stored, cameras, redo=("interference",))
    assert again.left_out == tuple(c.name for c in cameras)
    with pytest.raises(ValueError, match="redo: unknown step 'mask'"):
        calibration_stage(stored, cameras, redo=("mask",))


# --- the command line --------------------------------------------------------------------------

def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_new_sim_check_show(capsys, tmp_path, wall):
    code, out, _ = run(capsys, "session", "new", tmp_path / "s.json", "--sim", "--threshold", "70", "--json")
    assert code == 0
    written = json.loads(out)
    assert written["session"]["threshold_dn"] == 70.0
    assert [c["name"] for c in written["cameras"]] == [c.name for c in wall.cameras]
    # The simulator's true cameras are written next to the session.
    for camera, true in zip(load_cameras(tmp_path / "cameras.json"), wall.cameras, strict=True):
        np.testing.assert_allclose(camera.R, true.R)
        np.testing.assert_allclose(camera.t, true.t)
    code, out, _ = run(capsys, "session", "check", tmp_path / "s.json", "--json")
    assert code == 0 and json.loads(out) == {"file": str(tmp_path / "s.json"), "ok": True, "problems": []}
    code, out, _ = run(capsys, "session", "show", tmp_path / "s.json")
    assert code == 0 and "threshold 70 DN" in out and "left_hand 1" in out


def test_cli_new_with_options(capsys, tmp_path, cams_file):
    (tmp_path / "m.json").write_text(json.dumps(magcal_dict()))
    code, _, _ = run(capsys, "session", "new", tmp_path / "sub.json", "--cameras", cams_file,
                     "--volume=-1000,1000,-1500,1500,-20,1200", "--magcal", f"3={tmp_path / 'm.json'}",
                     "--json")
    assert code == 0
    session = load_session(tmp_path / "sub.json")
    assert session.volume_mm == ((-1000, 1000), (-1500, 1500), (-20, 1200))
    assert session.magcal == {3: str(tmp_path / "m.json")}  # an absolute path stays absolute
    assert check_session(tmp_path / "sub.json") == []


def test_cli_bad_input_exits_2_naming_the_field(capsys, tmp_path, cams_file):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({**BASE, "threshold_dn": -1}))
    code, out, err = run(capsys, "session", "show", path)
    assert code == 2 and err.strip() == (f"vreelab: error: {path}: threshold_dn: expected a grey level "
                                         f"between 0 and 255, DN, or null, got -1")
    path.write_text(json.dumps({**BASE, "magcal": {"2": "none.json"}}))
    code, out, err = run(capsys, "session", "check", path, "--json")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "magcal.2" in err
    result = json.loads(out)
    assert not result["ok"] and len(result["problems"]) == 1
    with pytest.raises(SystemExit) as exit_info:
        main(["session", "new", str(path), "--cameras", str(cams_file), "--volume", "0,1,0,1,1,0"])
    assert exit_info.value.code == 2
    code, _, err = run(capsys, "session", "new", tmp_path / "t.json")
    assert code == 2 and "--cameras" in err


def test_hand_backend_is_read_written_and_checked(tmp_path, monkeypatch):
    # Version 1 files stay readable (colour backend); version 2 holds the backend and keeps it.
    assert session_from_dict(BASE).hand_backend == "colour"
    session = session_from_dict({**BASE, "version": 2, "hand_backend": "learned"}, tmp_path / "s.json")
    assert session.hand_backend == "learned"
    data = session.to_dict()
    assert data["version"] == 2 and data["hand_backend"] == "learned"
    assert session_from_dict(data).hand_backend == "learned"
    # Without the extra installed, check_session names the field and the install command.
    import vreelab.hand.learned as learned
    from vreelab.live.session import check_session, save_session

    path = tmp_path / "learned.json"
    save_session(path, session)
    monkeypatch.setattr(learned, "learned_available", lambda: False)
    problems = check_session(path)
    assert any("hand_backend" in p and "pip install -e .[learned]" in p for p in problems), problems
