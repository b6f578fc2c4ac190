"""The ``orient`` and ``magcal`` commands: files in, quaternions and calibrations out, bad input."""

import json
import subprocess
import sys

import numpy as np

from vreelab.cli import main
from vreelab.inertial import mag_calibration_from_json
from vreelab.metrics import orientation_errors
from vreelab.sim.imu import imu_scene, simulate_imu, tumbling_motion
from vreelab.sources.imu import write_imu_csv


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_orient_npz_and_csv_follow_the_truth(capsys, tmp_path):
    rec = imu_scene("rotating-tracker", 20.0, seed=21)[0]
    np.savez(tmp_path / "in.npz", gyr=rec.gyr, acc=rec.acc, mag=rec.mag)
    code, out, _ = run(capsys, "orient", tmp_path / "in.npz", "--rate", 75, "--out", tmp_path / "q.npy",
                       "--json")
    assert code == 0
    summary = json.loads(out)
    q = np.load(tmp_path / "q.npy")
    assert q.shape == (len(rec.t), 4) and summary["samples"] == len(q)
    late = slice(len(q) // 2, None)
    assert np.degrees(np.sqrt(np.mean(orientation_errors(q[late], rec.truth[late])[0] ** 2))) < 1.5
    # The raw CSV with times and a magnetometer calibration file give the same result.
    write_imu_csv(tmp_path / "raw.csv", rec.t, rec.acc, rec.gyr, rec.mag_raw)
    calibration = {"version": 1, "hard_iron": rec.hard_iron.tolist(), "soft_iron": rec.soft_iron.tolist(),
                   "field_uT": 48.0}
    (tmp_path / "mag.json").write_text(json.dumps(calibration))
    code, _, _ = run(capsys, "orient", tmp_path / "raw.csv", "--rate", 75, "--out", tmp_path / "q2.npy",
                     "--calibration", tmp_path / "mag.json")
    assert code == 0
    np.testing.assert_allclose(np.load(tmp_path / "q2.npy"), q, atol=1e-6)


def test_orient_bad_input_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "bad.csv").write_text("t,ax,ay\n1,2,3\n")
    calibration = {"version": 1, "hard_iron": [float("nan"), 0, 0], "soft_iron": np.eye(3).tolist(),
                   "field_uT": 48.0}
    (tmp_path / "nan.json").write_text(json.dumps(calibration))
    rec = imu_scene("resting-tracker", 2.0, seed=22)[0]
    np.savez(tmp_path / "in.npz", gyr=rec.gyr, acc=rec.acc, mag=rec.mag)
    cases = [(("orient", tmp_path / "bad.csv", "--rate", "75", "--out", tmp_path / "q.npy"), "header"),
             (("orient", tmp_path / "gone.npz", "--rate", "75", "--out", tmp_path / "q.npy"), "no such file"),
             (("orient", tmp_path / "in.npz", "--rate", "75", "--out", tmp_path / "q.npy",
               "--calibration", tmp_path / "nan.json"), "hard_iron")]
    for argv, message in cases:
        result = subprocess.run([sys.executable, "-m", "vreelab", *map(str, argv)], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2, result.stderr
        assert message in result.stderr and "Traceback" not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_magcal_writes_json_and_header_and_refuses_one_plane(capsys, tmp_path):
    tumble = simulate_imu(tumbling_motion(), 60.0, seed=23)
    write_imu_csv(tmp_path / "raw.csv", tumble.t, tumble.acc, tumble.gyr, tumble.mag_raw)
    code, out, _ = run(capsys, "magcal", tmp_path / "raw.csv", "--out", tmp_path / "mag.json",
                       "--header", tmp_path / "mag.h", "--json")
    assert code == 0
    summary = json.loads(out)
    assert summary["accepted"] and {"gaps_percent", "variance_percent", "wobble_percent",
                                    "fit_error_percent"} <= set(summary)
    calibration = mag_calibration_from_json((tmp_path / "mag.json").read_text())
    np.testing.assert_allclose(calibration.hard_iron, tumble.hard_iron, atol=1.0)
    np.testing.assert_allclose(summary["hard_iron"], calibration.hard_iron)
    assert "MAG_SOFT_IRON" in (tmp_path / "mag.h").read_text()
    rotating = imu_scene("rotating-tracker", 20.0, seed=24, still_s=0.0)[0]
    np.savez(tmp_path / "plane.npz", gyr=rotating.gyr, acc=rotating.acc, mag=rotating.mag_raw)
    code, out, err = run(capsys, "magcal", tmp_path / "plane.npz", "--out", tmp_path / "plane.json", "--json")
    assert code == 2 and "one plane" in err
    assert json.loads(out)["accepted"] is False
    assert not (tmp_path / "plane.json").exists()


def test_magcal_listens_to_the_raw_stream(capsys, tmp_path):
    import threading
    import time

    from vreelab.net import Transmitter
    from vreelab.net import find_free_base as free_base

    tumble = simulate_imu(tumbling_motion(), 60.0, seed=23)
    step = max(1, len(tumble.t) // 1500)  # 1500 samples of the tumble, sent in about a second
    base = free_base(1)
    transmitter = Transmitter("raw", port=base, decimals=6)

    def send():
        time.sleep(0.3)
        for k in range(0, len(tumble.t), step):
            transmitter.send(t_us=int(tumble.t[k] * 1e6), acc=tumble.acc[k], gyr=tumble.gyr[k],
                             mag=tumble.mag_raw[k])
            if k % (50 * step) == 0:
                time.sleep(0.02)

    sender = threading.Thread(target=send)
    sender.start()
    code, out, err = run(capsys, "magcal", "--listen", f"127.0.0.1:{base}", "--seconds", "2.5",
                         "--out", tmp_path / "mag.json", "--save-raw", tmp_path / "raw.csv", "--json")
    sender.join()
    assert code == 0, err
    summary = json.loads(out)
    sent = len(range(0, len(tumble.t), step))
    assert summary["samples"] == sent == summary["stream"]["received"] and summary["stream"]["lost"] == 0
    calibration = mag_calibration_from_json((tmp_path / "mag.json").read_text())
    np.testing.assert_allclose(calibration.hard_iron, tumble.hard_iron, atol=1.0)
    saved = np.loadtxt(tmp_path / "raw.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(saved[:, 7:10], tumble.mag_raw[::step], rtol=1e-6, atol=1e-6)
    # Nothing arrives: a clear refusal, not a crash.
    code, _, err = run(capsys, "magcal", "--listen", f"127.0.0.1:{base}", "--seconds", "0.2",
                       "--out", tmp_path / "none.json")
    assert code == 2 and "no Raw: message" in err
    code, _, err = run(capsys, "magcal", "--out", tmp_path / "x.json")
    assert code == 2 and "either a raw IMU file or --listen" in err


def test_sample_intervals_from_times_or_the_nominal_rate():
    from vreelab.sources.imu import sample_intervals

    t = np.array([10.0, 10.01, 10.03, 10.04])
    np.testing.assert_allclose(sample_intervals(t, 50.0, 4), [0.02, 0.01, 0.02, 0.01], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sample_intervals(None, 75.0, 3), np.full(3, 1 / 75))


# --- read_imu_file: bad files are a ValueError naming the file (and line) -----------------------

def _read_error(path):
    import pytest

    from vreelab.sources.imu import read_imu_file
    with pytest.raises(ValueError) as info:
        read_imu_file(path)
    assert str(path) in str(info.value)
    return str(info.value)


def test_read_imu_file_refuses_broken_npz_files(tmp_path):
    good = tmp_path / "good.npz"
    np.savez_compressed(good, gyr=np.zeros((50, 3)), acc=np.ones((50, 3)), mag=np.ones((50, 3)))
    blob = good.read_bytes()
    (tmp_path / "garbage.npz").write_bytes(b"PK\x03\x04 this is not a zip at all" * 3)
    _read_error(tmp_path / "garbage.npz")
    (tmp_path / "truncated.npz").write_bytes(blob[: len(blob) // 2])
    _read_error(tmp_path / "truncated.npz")
    # A corrupt compressed member (zlib error) in an otherwise valid archive.
    corrupt = bytearray(blob)
    middle = len(corrupt) // 3
    corrupt[middle:middle + 40] = b"\xff" * 40
    (tmp_path / "corrupt.npz").write_bytes(bytes(corrupt))
    _read_error(tmp_path / "corrupt.npz")
    with open(tmp_path / "array.npz", "wb") as fh:  # a .npy renamed .npz
        np.save(fh, np.zeros((5, 3)))
    assert "not an npz" in _read_error(tmp_path / "array.npz")
    np.savez(tmp_path / "scalar.npz", gyr=np.float64(1.0), acc=np.float64(1.0), mag=np.float64(1.0))
    assert "gyr" in _read_error(tmp_path / "scalar.npz")
    np.savez(tmp_path / "empty.npz", gyr=np.zeros((0, 3)), acc=np.zeros((0, 3)), mag=np.zeros((0, 3)))
    assert "no samples" in _read_error(tmp_path / "empty.npz")


def test_read_imu_file_csv_text_empty_and_ragged_fields_name_the_line(tmp_path):
    from vreelab.sources.imu import read_imu_file
    header = "t,ax,ay,az,gx,gy,gz,mx,my,mz\n"
    row = "0.0,0,0,9.8,0,0,0,20,0,-40\n"
    path = tmp_path / "ok.csv"
    path.write_text(header + row + "0.01,nan,0,9.8,0,0,inf,20,0,-40\n")
    data = read_imu_file(path)  # literal nan / inf stay data
    assert np.isnan(data["acc"][1, 0]) and np.isinf(data["gyr"][1, 2])
    np.testing.assert_array_equal(data["mag"][0], [20, 0, -40])
    for name, bad in (("text", "0.01,0,abc,9.8,0,0,0,20,0,-40\n"),
                      ("empty", "0.01,0,0,9.8,,0,0,20,0,-40\n"),
                      ("ragged", "0.01,0,0,9.8,0,0,0,20,0\n")):
        path = tmp_path / f"{name}.csv"
        path.write_text(header + row + row + bad + row)
        assert "line 4" in _read_error(path), name
    (tmp_path / "header_only.csv").write_text(header)
    assert "no samples" in _read_error(tmp_path / "header_only.csv")


def test_orient_writes_exactly_out_and_refuses_no_accelerometer(capsys, tmp_path):
    rec = imu_scene("resting-tracker", 2.0, seed=22)[0]
    np.savez(tmp_path / "in.npz", gyr=rec.gyr, acc=rec.acc, mag=rec.mag)
    out = tmp_path / "quaternions.bin"  # no .npy suffix: still exactly this file
    code, _, _ = run(capsys, "orient", tmp_path / "in.npz", "--rate", 75, "--out", out)
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npz", "quaternions.bin"]
    q = np.load(out)
    assert q.shape == (len(rec.t), 4)
    assert np.degrees(orientation_errors(q[-10:], rec.truth[-10:])[0]).max() < 2.0
    # No valid accelerometer sample: exit 2, nothing written (not identity quaternions).
    acc = np.zeros_like(rec.acc)
    acc[::2] = np.nan
    np.savez(tmp_path / "noacc.npz", gyr=rec.gyr, acc=acc, mag=rec.mag)
    for name in ("complementary", "mahony"):
        code, _, err = run(capsys, "orient", tmp_path / "noacc.npz", "--rate", 75,
                           "--out", tmp_path / "x.npy", "--filter", name)
        assert code == 2 and "noacc.npz" in err and "accelerometer" in err
        assert len(err.strip().splitlines()) == 1
        assert not (tmp_path / "x.npy").exists()


def test_orient_binary_calibration_is_one_line(tmp_path):
    rec = imu_scene("resting-tracker", 2.0, seed=22)[0]
    np.savez(tmp_path / "in.npz", gyr=rec.gyr, acc=rec.acc, mag=rec.mag)
    (tmp_path / "mag.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00binary")
    result = subprocess.run([sys.executable, "-m", "vreelab", "orient", str(tmp_path / "in.npz"),
                             "--rate", "75", "--out", str(tmp_path / "q.npy"),
                             "--calibration", str(tmp_path / "mag.json")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "mag.json" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "q.npy").exists()


def test_magcal_leaves_no_json_when_the_header_cannot_be_written(capsys, tmp_path):
    sim = simulate_imu(tumbling_motion(), 60.0, seed=11)
    write_imu_csv(tmp_path / "raw.csv", sim.t, sim.acc, sim.gyr, sim.mag_raw)
    code, _, err = run(capsys, "magcal", tmp_path / "raw.csv", "--out", tmp_path / "MAG.json",
                       "--header", tmp_path / "missing" / "mag_calibration.h")
    assert code == 2 and "mag_calibration.h" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw.csv"]  # no JSON, no temporary files
    code, _, _ = run(capsys, "magcal", tmp_path / "raw.csv", "--out", tmp_path / "MAG.json",
                     "--header", tmp_path / "mag_calibration.h")
    assert code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["MAG.json", "mag_calibration.h", "raw.csv"]
    back = mag_calibration_from_json((tmp_path / "MAG.json").read_text(), "MAG.json")
    np.testing.assert_allclose(back.hard_iron, sim.hard_iron, atol=2.0)
