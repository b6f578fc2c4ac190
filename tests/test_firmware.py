"""The tracker firmware (firmware/): the C core against the Python filters by shared vectors, the
message formatter, the sketch's host build end to end over real UDP with vreelab's receiver
(quaternions, ports, Raw samples for a magnetometer calibration, failures, timestamps), and the
ESP8266 cross-compile of the core."""

import dataclasses
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from vreelab.inertial import (
    ComplementaryFilter,
    ComplementaryParameters,
    MagCalibration,
    fit_magnetometer,
)
from vreelab.net import Quat, Raw, decode, find_free_base
from vreelab.rotations import quat_multiply
from vreelab.sim.imu import ImuModel, imu_scene, simulate_imu, tumbling_motion
from vreelab.sources import firmware

RATE_HZ = 100
#: Replay speed of the host build (times real time): fast, but gentle on the receive buffer.
SPEED = 25.0
#: C core against the Python float32 reference, per quaternion component (the stated goal). The
#: Python reference against its own stored vectors is compared at the same figure: float32 libm
#: routines may round differently on another CPU of the same kind (an FMA variant, say).
CORE_TOLERANCE = 1e-5
#: A message carries six decimals.
MESSAGE_ROUNDING = 5e-7
#: The build's magnetometer calibration (a soft-iron correction and hard iron of plausible size).
HARD_IRON = np.array([12.5, -7.25, 30.0])
SOFT_IRON = np.array([[0.97, 0.02, -0.01], [0.02, 1.04, 0.015], [-0.01, 0.015, 0.99]])
#: Alignment of the second build (ENU to a wall facing north: a quarter turn about x).
ALIGNMENT = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])


# --- builds (once per module) -------------------------------------------------------------------

@pytest.fixture(scope="module")
def build(tmp_path_factory):
    root = tmp_path_factory.mktemp("firmware")
    header = root / "mag_calibration.h"
    header.write_text(MagCalibration(HARD_IRON, SOFT_IRON, 48.0).c_header())  # whole numbers too
    aligned = root / "aligned"
    aligned.mkdir()
    alignment = root / "alignment.h"
    alignment.write_text("#define VREE_ALIGNMENT_Q {" + ", ".join(f"{v:.9e}f" for v in ALIGNMENT) + "}\n")
    return {"host": firmware.build_host(root, magcal_header=header),
            "aligned": firmware.build_host(aligned, magcal_header=header, alignment_header=alignment),
            "vectors_c": firmware.build_vector_harness(root),
            "vectors_cpp": firmware.build_vector_harness(root, "g++", "c++"),
            "messages": firmware.build_message_harness(root),
            "root": root}


def raw_of(calibrated):
    """What the sensor reports for a calibrated field (the inverse of the build's calibration)."""
    return np.asarray(calibrated, float) @ np.linalg.inv(SOFT_IRON).T + HARD_IRON


@pytest.fixture(scope="module")
def rotating(build):
    """20 s of the simulated rotating tracker at 100 Hz, magnetometer raw for the build's calibration."""
    recording = imu_scene("rotating-tracker", seconds=20.0, model=ImuModel(rate_hz=RATE_HZ), seed=3,
                          still_s=3.0)[0]
    path = build["root"] / "rotating.csv"
    firmware.write_samples(path, recording.t, recording.acc, recording.gyr, raw_of(recording.mag))
    return path, recording


def run_tracker(exe, samples, tracker_id, *options):
    """Replay through the host build to vreelab's receiver on a free base port."""
    run = firmware.run_host(exe, samples, tracker_id, rate_hz=RATE_HZ, speed=SPEED, options=options)
    return run["summary"], run["messages"], run["counters"], run["trace"], run["base_port"]


# --- shared vectors: C core against the Python float32 reference -------------------------------

def test_vectors_python_reference_reproduces_the_file():
    vectors = firmware.read_vectors(firmware.VECTORS_DIR / "orientation_vectors.bin")
    assert len(vectors["dt"]) == 10_000
    assert (firmware.VECTORS_DIR / "orientation_vectors.bin").stat().st_size < 600_000
    q, skipped = firmware.reference_quaternions(vectors["dt"], vectors["gyr"], vectors["acc"], vectors["mag"])
    # Same code, same numbers: only library rounding could differ (by CPU), within the core's goal.
    np.testing.assert_allclose(q, vectors["q"], rtol=0, atol=CORE_TOLERANCE)
    # The vectors reach every sample check of the filter (a non-finite result is a last guard that
    # checked inputs cannot reach).
    assert all(skipped[reason] > 0 for reason in skipped if reason != "q_nonfinite"), skipped
    assert skipped["q_nonfinite"] == 0


def test_vectors_mahony_python_reference_reproduces_the_file():
    vectors = firmware.read_vectors(firmware.VECTORS_DIR / "mahony_vectors.bin")
    q, skipped = firmware.reference_quaternions(vectors["dt"], vectors["gyr"], vectors["acc"], vectors["mag"],
                                                "mahony")
    np.testing.assert_allclose(q, vectors["q"], rtol=0, atol=CORE_TOLERANCE)
    # The faults reach each sample check; the output stays a unit quaternion.
    assert all(skipped[reason] > 0 for reason in skipped if reason != "q_nonfinite"), skipped
    np.testing.assert_allclose(np.linalg.norm(vectors["q"], axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("language", ["c", "cpp"])
def test_vectors_c_core_matches_python_over_10000_steps(build, language):
    path = firmware.VECTORS_DIR / "orientation_vectors.bin"
    result = json.loads(subprocess.run([str(build[f"vectors_{language}"]), str(path)], capture_output=True,
                                       text=True, check=True).stdout)
    vectors = firmware.read_vectors(path)
    _, skipped = firmware.reference_quaternions(vectors["dt"], vectors["gyr"], vectors["acc"], vectors["mag"])
    assert result["steps"] == 10_000
    assert result["max_abs_diff"] <= CORE_TOLERANCE, result
    assert result["skipped"] == skipped


def test_c_core_has_the_python_parameters(build):
    """Every parameter of ComplementaryParameters, with its default, exists in the C core."""
    output = subprocess.run([str(build["vectors_c"]), "--params"], capture_output=True, text=True, check=True)
    c_params = json.loads(output.stdout)
    python_params = dataclasses.asdict(ComplementaryParameters())
    assert set(c_params) == set(python_params)
    for name, value in python_params.items():
        assert c_params[name] == pytest.approx(value, rel=1e-15), name


def test_vectors_c_mahony_matches_python(build):
    path = firmware.VECTORS_DIR / "mahony_vectors.bin"
    result = json.loads(subprocess.run([str(build["vectors_c"]), str(path), "mahony"], capture_output=True,
                                       text=True, check=True).stdout)
    assert result["steps"] == 2_000
    assert result["max_abs_diff"] <= CORE_TOLERANCE, result
    vectors = firmware.read_vectors(path)
    _, skipped = firmware.reference_quaternions(vectors["dt"], vectors["gyr"], vectors["acc"], vectors["mag"],
                                                "mahony")
    assert result["skipped"] == skipped


def test_vectors_detect_a_changed_filter():
    """The check has teeth: a filter that differs slightly (tau_acc 3.0 -> 3.3 s) fails it."""
    vectors = firmware.read_vectors(firmware.VECTORS_DIR / "orientation_vectors.bin")
    f = ComplementaryFilter(ComplementaryParameters(tau_acc_s=3.3), dtype="float32")
    start, n = 2000, 2000  # the fast rotation (the file starts at rest)
    q = []
    for i in range(start + n):
        m = vectors["mag"][i]
        q.append(f.update(vectors["gyr"][i], vectors["acc"][i], m if np.any(m) else None, vectors["dt"][i]))
    assert np.abs(np.array(q[start:]) - vectors["q"][start:start + n]).max() > 100 * CORE_TOLERANCE


# --- message formatting and clock (C) -----------------------------------------------------------

def messages_harness(build, text):
    return subprocess.run([str(build["messages"])], input=text, capture_output=True, text=True,
                          check=True).stdout.splitlines()


def test_messages_are_valid_protocol_with_six_decimals(build):
    rng = np.random.default_rng(1)
    quats = rng.normal(size=(200, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    quats[0] = [1.0, -4e-7, 4e-7, 0.0]  # rounds to zero: no "-0.000000"
    extremes = [[-78.4, 78.4, 9.81, -34.9, 34.9, 0, -1199.99, 1199.99, 0.0000005]]
    raws = np.concatenate([rng.normal(0, 30, (200, 9)), extremes])
    commands = [f"quat {i} {10**15 + i} " + " ".join(f"{v:.9g}" for v in q.astype(np.float32))
                for i, q in enumerate(quats)]
    commands += [f"raw {2**32 - 1} {2**64 - 1} " + " ".join(f"{v:.9g}" for v in r.astype(np.float32))
                 for r in raws]
    lines = messages_harness(build, "\n".join(commands) + "\n")
    for i, line in enumerate(lines[:200]):
        message = decode(line.encode(), 2001)
        assert isinstance(message, Quat) and message.seq == i and message.t_us == 10**15 + i
        np.testing.assert_allclose(message.q, quats[i].astype(np.float32), rtol=0, atol=MESSAGE_ROUNDING)
        assert "e" not in line and "-0.000000" not in line
    for line, r in zip(lines[200:], raws, strict=True):
        message = decode(line.encode(), 2000)
        assert isinstance(message, Raw) and message.seq == 2**32 - 1 and message.t_us == 2**64 - 1
        np.testing.assert_allclose(message.acc + message.gyr + message.mag, r.astype(np.float32), rtol=0,
                                   atol=MESSAGE_ROUNDING + 1e-9)
        assert len(line) <= 256


def test_messages_refuse_non_finite_and_huge_values(build):
    lines = messages_harness(build, "quat 0 0 nan 0 0 0\nquat 0 0 1 inf 0 0\nraw 0 0 1 2 3 4 5 6 7 8 -inf\n"
                                    "raw 0 0 1e9 0 0 0 0 0 0 0 0\n")
    assert lines == ["-1"] * 4


def test_clock_extends_micros_past_the_wrap_and_ports_follow_the_id(build):
    lines = messages_harness(build, f"clock {2**32 - 10} {2**32 - 1} 5 {2**31} {2**32 - 3} 7\n"
                                    "clock 100 99 200\n"
                                    "port 2000 0\nport 2000 4\nport 2000 5\nport 2000 -1\nport 31000 2\n"
                                    "port 65535 4\n")
    assert [int(v) for v in lines[0].split()] == [2**32 - 10, 2**32 - 1, 2**32 + 5, 2**32 + 2**31,
                                                   2**33 - 3, 2**33 + 7]
    assert [int(v) for v in lines[1].split()] == [100, 100, 200]  # a stale read is not a wrap
    assert lines[2:] == ["2000", "2004", "0", "0", "31002", "0"]


# --- the host build end to end ------------------------------------------------------------------

def test_host_build_sends_every_quaternion_on_its_port(build, rotating):
    path, recording = rotating
    summary, messages, counters, statuses, base = run_tracker(build["host"], path, 2)
    n = len(recording.t)
    port = summary["ports"][str(base + 2)]
    assert counters["samples"] == counters["sent"] == n == 2000
    assert port["received"] == n and port["lost"] == 0 and port["duplicated"] == 0
    assert all(p["malformed"]["total"] == 0 for p in summary["ports"].values())
    assert set(messages) == {base + 2}
    assert all(status == "sent" for _, status in statuses.values())
    received = sorted(messages[base + 2], key=lambda m: m.seq)
    assert [m.seq for m in received] == list(range(n))
    t_us = np.array([m.t_us for m in received])
    assert np.all(np.diff(t_us) == 1_000_000 // RATE_HZ)
    # The firmware's quaternions are the Python reference's (same samples, same calibration).
    samples = firmware.read_samples(path)
    q_ref, _ = firmware.firmware_reference(samples, HARD_IRON, SOFT_IRON, rate_hz=RATE_HZ)
    q = np.array([m.q for m in received])
    np.testing.assert_allclose(q, q_ref, rtol=0, atol=CORE_TOLERANCE + MESSAGE_ROUNDING)
    # ... and they track the simulated truth (after the start-up seconds).
    error = quat_multiply(q, recording.truth * np.array([1, -1, -1, -1]))
    angle = np.degrees(2 * np.arccos(np.clip(np.abs(error[:, 0]), 0, 1)))
    assert np.median(angle[500:]) < 3.0, np.median(angle[500:])


@pytest.mark.parametrize("tracker_id", [1, 3, 4])
def test_host_build_port_follows_the_encoder_id(build, rotating, tracker_id):
    path = build["root"] / "short.csv"
    if not path.exists():
        lines = rotating[0].read_text().splitlines()
        path.write_text("\n".join(lines[:101]) + "\n")
    summary, messages, counters, _, base = run_tracker(build["host"], path, tracker_id)
    assert set(messages) == {base + tracker_id}
    assert summary["ports"][str(base + tracker_id)]["received"] == counters["sent"] == 100
    assert summary["ports"][str(base + tracker_id)]["stream"] == \
        ("quat/left_hand", "quat/left_foot", "quat/right_hand", "quat/right_foot")[tracker_id - 1]


def test_host_build_applies_the_stored_alignment(build, rotating):
    path = build["root"] / "short.csv"
    if not path.exists():
        lines = rotating[0].read_text().splitlines()
        path.write_text("\n".join(lines[:101]) + "\n")
    _, messages, counters, _, base = run_tracker(build["aligned"], path, 1)
    received = sorted(messages[base + 1], key=lambda m: m.seq)
    assert len(received) == counters["sent"] == 100
    samples = firmware.read_samples(path)
    q_ref, _ = firmware.firmware_reference(samples, HARD_IRON, SOFT_IRON, alignment=ALIGNMENT,
                                           rate_hz=RATE_HZ)
    np.testing.assert_allclose([m.q for m in received], q_ref, rtol=0, atol=CORE_TOLERANCE + MESSAGE_ROUNDING)
    # Not the unaligned output: the wall frame's "up" is ENU's north.
    q_enu, _ = firmware.firmware_reference(samples, HARD_IRON, SOFT_IRON, rate_hz=RATE_HZ)
    assert np.abs(np.array([m.q for m in received]) - q_enu).max() > 0.1


def test_host_build_id0_sends_raw_samples_a_magnetometer_calibration_fits(build):
    recording = simulate_imu(tumbling_motion(), 60.0, ImuModel(rate_hz=RATE_HZ), seed=11)
    path = build["root"] / "tumbling.csv"
    firmware.write_samples(path, recording.t, recording.acc, recording.gyr, recording.mag_raw)
    summary, messages, counters, _, base = run_tracker(build["host"], path, 0)
    n = len(recording.t)
    assert set(messages) == {base}
    assert summary["ports"][str(base)]["received"] == counters["sent"] == n
    assert summary["ports"][str(base)]["lost"] == 0 and summary["ports"][str(base)]["malformed"]["total"] == 0
    raw = sorted(messages[base], key=lambda m: m.seq)
    assert all(isinstance(m, Raw) for m in raw)
    mag = np.array([m.mag for m in raw])
    np.testing.assert_allclose(mag, recording.mag_raw.astype(np.float32), rtol=0,
                               atol=MESSAGE_ROUNDING + 1e-9)
    np.testing.assert_allclose([m.acc for m in raw], recording.acc.astype(np.float32), rtol=0, atol=1e-5)
    np.testing.assert_allclose([m.gyr for m in raw], recording.gyr.astype(np.float32), rtol=0, atol=1e-6)
    fit = fit_magnetometer(mag)
    assert fit.accepted, fit.refused
    np.testing.assert_allclose(fit.calibration.hard_iron, recording.hard_iron, atol=0.5)
    # The fitted correction maps the raw cloud to the true calibrated field.
    calibrated = fit.calibration.apply(mag)
    assert np.abs(np.linalg.norm(calibrated, axis=1) - np.linalg.norm(recording.mag, axis=1)).mean() < 0.5


def test_magcal_listen_calibrates_from_the_host_build_s_raw_stream(build, tmp_path):
    import json
    import subprocess
    import threading
    import time

    from vreelab.cli import main
    from vreelab.inertial import mag_calibration_from_json

    recording = simulate_imu(tumbling_motion(), 60.0, ImuModel(rate_hz=RATE_HZ), seed=11)
    path = tmp_path / "tumbling.csv"
    firmware.write_samples(path, recording.t, recording.acc, recording.gyr, recording.mag_raw)
    base = find_free_base()
    done = {}

    def tracker():
        time.sleep(0.5)  # magcal binds first
        done["run"] = subprocess.run([str(build["host"]), "--samples", str(path), "--host", "127.0.0.1",
                                      "--base-port", str(base), "--id", "0", "--rate", str(RATE_HZ),
                                      "--speed", "25", "--trace", str(tmp_path / "trace.csv")],
                                     capture_output=True, text=True, timeout=60)

    thread = threading.Thread(target=tracker)
    thread.start()
    code = main(["magcal", "--listen", f"127.0.0.1:{base}", "--seconds", "4.5", "--out",
                 str(tmp_path / "mag.json"), "--header", str(tmp_path / "mag.h"), "--json"])
    thread.join()
    assert done["run"].returncode == 0 and code == 0
    sent = json.loads(done["run"].stdout)["sent"]
    assert sent == len(recording.t)
    calibration = mag_calibration_from_json((tmp_path / "mag.json").read_text())
    np.testing.assert_allclose(calibration.hard_iron, recording.hard_iron, atol=0.5)
    assert "MAG_HARD_IRON" in (tmp_path / "mag.h").read_text()


def test_host_build_survives_read_errors_wifi_loss_and_nan(build, rotating):
    path = build["root"] / "faults.csv"
    samples = firmware.read_samples(rotating[0])
    n = 1000
    t = samples["t_us"][:n] * 1e-6
    gyr = samples["gyr"][:n].copy()
    gyr[500, 0] = np.nan
    firmware.write_samples(path, t, samples["acc"][:n], gyr, samples["mag"][:n])
    read_errors = [100, 101, 350]
    loss = (600, 700)
    reconnect_ms = 500
    summary, messages, counters, statuses, base = run_tracker(
        build["host"], path, 1, "--read-errors", ",".join(map(str, read_errors)),
        "--wifi-loss", f"{loss[0]}:{loss[1]}", "--reconnect-ms", reconnect_ms)
    # One sequence number per sample, whatever happened to it.
    assert counters["samples"] == n and sorted(statuses) == list(range(n))
    assert all(statuses[seq][0] == seq for seq in statuses)
    unsent = {seq: status for seq, (_, status) in statuses.items() if status != "sent"}
    offline = sorted(seq for seq, status in unsent.items() if status == "offline")
    assert {seq for seq, s in unsent.items() if s == "read_error"} == set(read_errors)
    assert {seq for seq, s in unsent.items() if s == "invalid"} == {500}
    # WiFi: down from the loss on, back within one reconnect interval after the link returns.
    assert offline == list(range(loss[0], offline[-1] + 1))
    assert loss[1] - 1 <= offline[-1] <= loss[1] + reconnect_ms * RATE_HZ // 1000
    assert counters["wifi_attempts"] >= 1 and counters["wifi_connects"] == 2
    # The receiver sees exactly the sent ones, and the gaps as lost.
    port = summary["ports"][str(base + 1)]
    received = sorted(messages[base + 1], key=lambda m: m.seq)
    sent = sorted(seq for seq, (_, status) in statuses.items() if status == "sent")
    assert [m.seq for m in received] == sent
    assert port["received"] == len(sent) == counters["sent"] == n - len(unsent)
    assert port["lost"] == len(unsent) and port["malformed"]["total"] == 0
    # The filter went on through all of it: the quaternions are the reference's.
    replay = firmware.read_samples(path)
    q_ref, sendable = firmware.firmware_reference(replay, HARD_IRON, SOFT_IRON, read_errors=read_errors,
                                                  rate_hz=RATE_HZ)
    assert not sendable[500] and not sendable[100]
    np.testing.assert_allclose([m.q for m in received], q_ref[sent], rtol=0,
                               atol=CORE_TOLERANCE + MESSAGE_ROUNDING)


def test_host_build_timestamps_are_64_bit_across_the_micros_wrap(build, rotating):
    path = build["root"] / "wrap.csv"
    lines = rotating[0].read_text().splitlines()
    path.write_text("\n".join(lines[:601]) + "\n")
    # micros() starts 4 s before its wrap: setup takes about 1 s, the wrap comes 3 s into the samples.
    start = 2**32 - 4_000_000
    _, messages, counters, _, base = run_tracker(build["host"], path, 4, "--micros-start", start)
    received = sorted(messages[base + 4], key=lambda m: m.seq)
    t_us = np.array([m.t_us for m in received], dtype=np.uint64)
    assert len(received) == counters["sent"] == 600
    assert np.all(np.diff(t_us.astype(np.int64)) == 1_000_000 // RATE_HZ)
    assert t_us[0] < 2**32 < t_us[-1]


# --- the ESP8266 cross-compile ------------------------------------------------------------------

def test_core_cross_compiles_for_the_esp8266(tmp_path):
    if shutil.which("xtensa-lx106-elf-gcc") is None:
        if not os.environ.get("CI"):
            pytest.skip("xtensa-lx106-elf-gcc not installed (apt-get install gcc-xtensa-lx106 "
                        "picolibc-xtensa-lx106-elf); required in CI")
        pytest.fail("xtensa-lx106-elf-gcc not installed in CI")
    result = firmware.cross_compile_core(tmp_path)
    size = result["size"]
    print(f"\nESP8266 code size (xtensa-lx106, -Os): {json.dumps(size)}\n"
          f"soft-float and libm call sites per vf_update: {json.dumps(result['update_calls'])}")
    assert 1000 < size["vree_fusion.c"]["text"] < 32_768
    assert size["vree_fusion.c"]["bss"] == 0 and size["vree_fusion.c"]["data"] == 0  # state is the caller's
    calls = result["update_calls"]
    assert calls.get("__mulsf3", 0) > 50 and calls.get("__addsf3", 0) > 20 and calls.get("sqrtf", 0) >= 4
    assert "__muldf3" not in calls  # no double arithmetic per sample
