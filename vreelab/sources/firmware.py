"""Tooling for the tracker firmware in ``firmware/`` (thesis 5.1.2, 5.2.3): shared test vectors,
the Python reference of the firmware's sample loop, the samples file its host build replays,
and the builds (host build of the sketch, vector harness, ESP8266 cross-compile of the core).

The firmware's fusion core (``firmware/vreetracker/vree_fusion.c``) is a single-precision port
of :class:`vreelab.inertial.ComplementaryFilter` (and of the thesis'
:class:`vreelab.inertial.MahonyFilter`);
the two agree by test vectors (``firmware/vectors/``) that this module writes and reads.

Vector file (little-endian): 8 bytes ``VFVEC001``, uint32 rows, uint32 columns (14), then per
row float32 ``dt, gyr[3], acc[3], mag[3], q[4]`` (s, rad/s, m/s^2, uT, w x y z sensor to ENU);
a magnetometer sample (0, 0, 0) means "no magnetometer".

Builds run the system compilers (``gcc``/``g++``; ``xtensa-lx106-elf-gcc`` from Debian's
``gcc-xtensa-lx106`` with ``picolibc-xtensa-lx106-elf`` for the ESP8266).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..inertial import (
    MAHONY_SKIP_REASONS,
    SKIP_REASONS,
    ComplementaryFilter,
    ComplementaryParameters,
    MahonyFilter,
)
from ..outputs import open_output

#: The firmware folder of this source tree.
FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
SKETCH_DIR = FIRMWARE_DIR / "vreetracker"
HOST_DIR = FIRMWARE_DIR / "host"
VECTORS_DIR = FIRMWARE_DIR / "vectors"
VECTOR_MAGIC = b"VFVEC001"
#: dt of a vector row that resets the filter before the row's sample.
RESET_DT = np.float32(-1e30)
#: Compiler flags of the host builds: no contraction into fused multiply-adds, so that the C
#: arithmetic is the float32 arithmetic of the Python reference.
HOST_CFLAGS = ("-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror")

# --- test vectors ------------------------------------------------------------------------------

def write_vectors(path, dt, gyr, acc, mag, q) -> None:
    """Write a vector file: dt (N,), gyr/acc/mag (N, 3), q (N, 4); all stored as float32."""
    dt = np.asarray(dt, np.float32).reshape(-1, 1)
    table = np.hstack([dt, np.asarray(gyr, np.float32), np.asarray(acc, np.float32),
                       np.asarray(mag, np.float32), np.asarray(q, np.float32)]).astype("<f4")
    if table.shape[1] != 14:
        raise ValueError(f"vectors: expected 14 columns in all, got {table.shape[1]}")
    with open_output(path, "wb", what="vector file") as file:
        file.write(VECTOR_MAGIC)
        file.write(np.array([len(table), 14], "<u4").tobytes())
        file.write(table.tobytes())


def read_vectors(path) -> dict:
    """Read a vector file; returns ``dt`` (N,), ``gyr``, ``acc``, ``mag`` (N, 3), ``q`` (N, 4), float32."""
    data = Path(path).read_bytes()
    if data[:8] != VECTOR_MAGIC or len(data) < 16:
        raise ValueError(f"{path}: not a vector file (expected {VECTOR_MAGIC!r})")
    rows, cols = np.frombuffer(data[8:16], "<u4")
    if cols != 14 or len(data) != 16 + 4 * rows * cols:
        raise ValueError(f"{path}: expected {rows} rows of 14 float32, file has {len(data) - 16} bytes")
    table = np.frombuffer(data[16:], "<f4").reshape(rows, cols)
    return {"dt": table[:, 0], "gyr": table[:, 1:4], "acc": table[:, 4:7], "mag": table[:, 7:10],
            "q": table[:, 10:14]}


def reference_quaternions(dt, gyr, acc, mag, filter: str = "complementary"):
    """The Python float32 reference over vector inputs (a (0, 0, 0) magnetometer row: no magnetometer;
    dt = :data:`RESET_DT`: reset, then the sample with dt 0.01 s).

    Parameters
    ----------
    filter : "complementary" (:class:`vreelab.inertial.ComplementaryFilter`) or "mahony"

    Returns
    -------
    q : ndarray of shape (N, 4), w x y z sensor to ENU
    skipped : dict, :data:`vreelab.inertial.SKIP_REASONS` (Mahony: ``MAHONY_SKIP_REASONS``) -> count
        over all sessions
    """
    if filter not in ("complementary", "mahony"):
        raise ValueError(f"filter: expected 'complementary' or 'mahony', got {filter!r}")
    if filter == "complementary":
        f = ComplementaryFilter(ComplementaryParameters(), dtype="float32")
    else:
        f = MahonyFilter(dtype="float32")
    out = np.empty((len(dt), 4))
    total = dict.fromkeys(SKIP_REASONS if filter == "complementary" else MAHONY_SKIP_REASONS, 0)
    for i in range(len(dt)):
        step = dt[i]
        if step == RESET_DT:
            for reason in total:
                total[reason] += f.skipped[reason]
            f.reset()
            step = np.float32(0.01)
        m = mag[i]
        m = None if (m[0] == 0 and m[1] == 0 and m[2] == 0) else m
        out[i] = f.update(gyr[i], acc[i], m, step)
    for reason in total:
        total[reason] += f.skipped[reason]
    return out, total


# --- the firmware's sample loop in Python ------------------------------------------------------

def write_samples(path, t_s, acc, gyr, mag) -> None:
    """Write a raw IMU CSV (design: header ``t,ax,ay,az,gx,gy,gz,mx,my,mz``; s, m/s^2, rad/s, uT).

    The sensor values are written as float32 with 9 significant digits (they read back exactly
    with ``strtof``), the times with microsecond resolution; NaN is written as ``nan``.
    """
    t_s = np.asarray(t_s, float)
    values = np.hstack([np.asarray(acc, np.float32), np.asarray(gyr, np.float32),
                        np.asarray(mag, np.float32)])
    with open_output(path, what="raw IMU file") as file:
        file.write("t,ax,ay,az,gx,gy,gz,mx,my,mz\n")
        for t, row in zip(t_s, values, strict=True):
            numbers = ("nan" if not np.isfinite(v) else f"{v:.9g}" for v in row)
            file.write(f"{t:.6f}," + ",".join(numbers) + "\n")


def read_samples(path) -> dict:
    """Read a raw IMU CSV: ``t_us`` (N,) int64 and ``acc``, ``gyr``, ``mag`` (N, 3) float32."""
    table = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="ascii")
    names = ("t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz")
    if table.dtype.names is None or tuple(table.dtype.names[:10]) != names:
        raise ValueError(f"{path}: expected the header {','.join(names)}")
    t_us = np.round(table["t"].astype(float) * 1e6).astype(np.int64)

    def columns(*keys):
        return np.stack([table[k].astype(np.float32) for k in keys], axis=1)

    return {"t_us": t_us, "acc": columns("ax", "ay", "az"), "gyr": columns("gx", "gy", "gz"),
            "mag": columns("mx", "my", "mz")}


class FirmwareTracker:
    """One tracker's sample loop as the sketch runs it, sample by sample, in Python float32.

    Per sample read: the magnetometer calibration m = soft_iron @ (m_raw - hard_iron) in float32
    (the sketch's order of operations), dt from the 64-bit microsecond timestamps of the previous
    sample read (the first sample: one period), the filter, then the alignment q_align * q. The
    live loop runs it for simulated trackers (they send ``Quat:`` like the real ones);
    :func:`firmware_reference` runs it over a samples file.

    Parameters
    ----------
    hard_iron : (3,) uT
    soft_iron : (3, 3), optional (default identity)
    alignment : (4,) quaternion w x y z, optional
    rate_hz : float
        The sample rate, Hz (the first sample's dt).
    """

    def __init__(self, hard_iron=(0.0, 0.0, 0.0), soft_iron=None, alignment=None, rate_hz: float = 100.0):
        self.hard_iron = np.asarray(hard_iron, np.float32)
        self.soft_iron = np.asarray(np.eye(3) if soft_iron is None else soft_iron, np.float32)
        self.alignment = None if alignment is None else np.asarray(alignment, np.float32)
        self.rate_hz = float(rate_hz)
        self.filter = ComplementaryFilter(ComplementaryParameters(), dtype="float32")
        self._previous_us = None

    def update(self, t_us: int, acc, gyr, mag) -> np.ndarray:
        """The quaternion (4,) after one sample read at ``t_us`` (the tracker's microseconds);
        ``acc`` m/s^2, ``gyr`` rad/s, ``mag`` uT, float32 sensor values (3,) each."""
        s, d = self.soft_iron, np.asarray(mag, np.float32) - self.hard_iron
        calibrated = [s[r, 0] * d[0] + s[r, 1] * d[1] + s[r, 2] * d[2] for r in range(3)]
        if self._previous_us is None:
            dt = np.float32(1.0 / self.rate_hz)
        else:
            dt = np.float32(np.float32(t_us - self._previous_us) * np.float32(1e-6))
        self._previous_us = t_us
        out = self.filter.update(np.asarray(gyr, np.float32), np.asarray(acc, np.float32), calibrated, dt)
        if self.alignment is not None:
            out = _quat_multiply32(self.alignment, out.astype(np.float32))
        return out


def firmware_reference(samples: dict, hard_iron=(0.0, 0.0, 0.0), soft_iron=None, alignment=None,
                       read_errors=(), rate_hz: float = 100.0):
    """What the sketch computes for each sample (:class:`FirmwareTracker`), the end-to-end check.

    Samples in ``read_errors`` (indices) fail to read: not filtered, no message.

    Returns
    -------
    q : ndarray of shape (N, 4), NaN where no sample was read
    sendable : ndarray of shape (N,), bool: read, every value finite (a message is due)
    """
    t_us = samples["t_us"]
    tracker = FirmwareTracker(hard_iron, soft_iron, alignment, rate_hz)
    q = np.full((len(t_us), 4), np.nan)
    sendable = np.zeros(len(t_us), bool)
    errors = set(int(i) for i in read_errors)
    for i in range(len(t_us)):
        if i in errors:
            continue
        q[i] = tracker.update(t_us[i], samples["acc"][i], samples["gyr"][i], samples["mag"][i])
        sendable[i] = bool(np.all(np.isfinite(samples["acc"][i])) and np.all(np.isfinite(samples["gyr"][i]))
                           and np.all(np.isfinite(samples["mag"][i])))
    return q, sendable


def _quat_multiply32(p, q):
    p0, p1, p2, p3 = (np.float32(v) for v in p)
    q0, q1, q2, q3 = (np.float32(v) for v in q)
    out = np.array([p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3, p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
                    p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1, p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0], float)
    return out


# --- builds ------------------------------------------------------------------------------------

def _run(command, cwd=None):
    result = subprocess.run([str(c) for c in command], cwd=cwd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(str(c) for c in command)} failed:\n{result.stderr}")
    return result.stdout


def build_vector_harness(out_dir, cc: str = "gcc", language: str = "c") -> Path:
    """Compile ``firmware/tests/vector_harness.c`` with the core (as C, or as C++ with ``language="c++"``)."""
    out = Path(out_dir) / f"vector_harness_{language.replace('+', 'p')}"
    flags = ["-std=c99", "-Wdouble-promotion"] if language == "c" else ["-x", "c++", "-std=c++11"]
    _run([cc, *flags, *HOST_CFLAGS, "-I", SKETCH_DIR, FIRMWARE_DIR / "tests" / "vector_harness.c",
          SKETCH_DIR / "vree_fusion.c", SKETCH_DIR / "vree_message.c", "-lm", "-o", out])
    return out


def build_host(out_dir, magcal_header=None, alignment_header=None, cxx: str = "g++", cc: str = "gcc") -> Path:
    """Build the sketch against the host stand-ins (``firmware/host/``); returns the executable.

    The sketch folder is copied into ``out_dir/vreetracker`` (as the Arduino IDE copies it into
    its build folder); ``magcal_header`` / ``alignment_header`` replace its ``mag_calibration.h``
    / ``alignment.h`` there.
    """
    out_dir = Path(out_dir)
    sketch = out_dir / "vreetracker"
    if sketch.exists():
        shutil.rmtree(sketch)
    shutil.copytree(SKETCH_DIR, sketch)
    for name, source in (("mag_calibration.h", magcal_header), ("alignment.h", alignment_header)):
        if source is not None:
            shutil.copyfile(source, sketch / name)
    objects = []
    for source in ("vree_fusion.c", "vree_message.c"):
        obj = out_dir / (source + ".o")
        _run([cc, "-std=c99", "-Wdouble-promotion", *HOST_CFLAGS, "-I", sketch, "-c", sketch / source,
              "-o", obj])
        objects.append(obj)
    exe = out_dir / "vreetracker_host"
    _run([cxx, "-std=c++17", *HOST_CFLAGS, "-I", HOST_DIR, "-I", sketch,
          "-include", HOST_DIR / "host_config.h", "-x", "c++", sketch / "vreetracker.ino", "-x", "none",
          HOST_DIR / "host_main.cpp", *objects, "-lm", "-o", exe])
    return exe


def build_message_harness(out_dir, cc: str = "gcc") -> Path:
    """Compile ``firmware/tests/message_harness.c`` (message formatting, clock, ports)."""
    out = Path(out_dir) / "message_harness"
    _run([cc, "-std=c99", "-Wdouble-promotion", *HOST_CFLAGS, "-I", SKETCH_DIR,
          FIRMWARE_DIR / "tests" / "message_harness.c", SKETCH_DIR / "vree_message.c", "-lm", "-o", out])
    return out


def picolibc_specs() -> Path | None:
    """The picolibc specs file of Debian's ``picolibc-xtensa-lx106-elf`` (from ``dpkg -L``), or None."""
    try:
        listing = subprocess.run(["dpkg", "-L", "picolibc-xtensa-lx106-elf"], capture_output=True, text=True)
    except OSError:
        return None
    for line in listing.stdout.splitlines():
        if line.endswith("/picolibc.specs") and Path(line).exists():
            return Path(line)
    return None


def cross_compile_core(out_dir, cc: str = "xtensa-lx106-elf-gcc") -> dict:
    """Compile the fusion core and the message formatter for the ESP8266 (``-Os -mlongcalls``, picolibc).

    Returns
    -------
    dict with ``size`` (per object and in total: text, data, bss bytes from ``size``),
    ``update_calls`` (soft-float and libm call sites in :c:func:`vf_update`, see
    :func:`update_call_counts`; from a second build without ``-mlongcalls``, where every call
    is a direct ``call8`` with its own relocation), ``command`` and ``objects``.
    """
    specs = picolibc_specs()
    if specs is None:
        raise RuntimeError("picolibc-xtensa-lx106-elf is not installed (no picolibc.specs)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    common = ["-std=c99", "-Os", f"--specs={specs}", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
              "-ffunction-sections"]
    sizes = {}
    objects = []
    command = None
    for source in ("vree_fusion.c", "vree_message.c"):
        obj = out_dir / (Path(source).stem + ".xtensa.o")
        command = [cc, "-mlongcalls", *common, "-c", SKETCH_DIR / source, "-o", obj]
        _run(command)
        objects.append(obj)
        text, data, bss = (int(v) for v in _run([cc.replace("gcc", "size"), obj]).splitlines()[1].split()[:3])
        sizes[source] = {"text": text, "data": data, "bss": bss}
    sizes["total"] = {k: sum(v[k] for v in sizes.values()) for k in ("text", "data", "bss")}
    analysis = out_dir / "vree_fusion.calls.o"
    _run([cc, *common, "-c", SKETCH_DIR / "vree_fusion.c", "-o", analysis])
    disassembly = _run([cc.replace("gcc", "objdump"), "-dr", analysis])
    return {"objects": objects, "size": sizes, "update_calls": update_call_counts(disassembly),
            "command": " ".join(str(c) for c in command)}


#: Functions that run once (start, restart), not per update.
ONCE_PER_SESSION = ("start", "restart", "start_mag", "vf_orientation_from_vectors", "quat_from_matrix_d",
                    "norm3d", "cross3d")


def update_call_counts(disassembly: str, function: str = "vf_update", exclude=ONCE_PER_SESSION) -> dict:
    """Static call sites per soft-float/libm routine in ``function`` and the helpers it calls.

    Parses ``objdump -dr`` of an object built with ``-ffunction-sections`` and without
    ``-mlongcalls``: each ``call`` carries a relocation naming its target (a routine, or a
    static helper's ``.text.<name>`` section). A helper called k times counts k times; helpers
    in ``exclude`` (the start, which runs once per session) are left out.
    """
    calls = {}
    current = None
    for line in disassembly.splitlines():
        header = re.match(r"^[0-9a-f]+ <([^>]+)>:$", line)
        if header:
            current = header.group(1)
            calls.setdefault(current, [])
            continue
        relocation = re.search(r"R_XTENSA_SLOT0_OP\s+(\S+)", line)
        if current is None or relocation is None:
            continue
        symbol = relocation.group(1)
        if symbol.startswith(".text."):
            name, _, offset = symbol[len(".text."):].partition("+")
            if name != current and offset in ("", "0x0"):
                calls[current].append(name)
        elif not symbol.startswith("."):
            calls[current].append(symbol)

    def expand(name, depth=0):
        counts = {}
        for target in calls.get(name, []):
            if target not in calls:  # defined elsewhere: a soft-float or libm routine
                counts[target] = counts.get(target, 0) + 1
            elif target in calls and target not in exclude and depth < 8:
                for key, value in expand(target, depth + 1).items():
                    counts[key] = counts.get(key, 0) + value
        return counts

    return dict(sorted(expand(function).items()))




# --- replaying the host build to vreelab's receiver ---------------------------------------------

def run_host(exe, samples, tracker_id: int, base_port: int | None = None, rate_hz: int = 100,
             speed: float = 25.0, options=(), trace=None, timeout_s: float = 600.0) -> dict:
    """Replay a samples file through the host build and receive it with :class:`vreelab.net.Receiver`.

    Parameters
    ----------
    exe : path of :func:`build_host`'s executable
    samples : raw IMU CSV (:func:`write_samples`)
    tracker_id : the encoder's ID (0: ``Raw:`` on base+0; 1-4: ``Quat:`` on base+ID)
    base_port : the receiver's base port (default: a free one, :func:`vreelab.net.find_free_base`)
    speed : replay speed, times real time (1: the tracker's real rate; 0: as fast as possible)
    options : further command-line options of the host build (``--read-errors``, ``--wifi-loss``, ...)
    trace : path of the per-sequence-number trace (default: next to ``exe``)

    Returns
    -------
    dict with ``summary`` (the receiver's), ``messages`` (bound port -> messages in arrival
    order), ``counters`` (the build's), ``trace`` (seq -> (row, status)), ``base_port``.
    """
    import threading
    import time

    from ..net import Receiver, find_free_base

    base = find_free_base() if base_port is None else int(base_port)
    trace = Path(exe).parent / f"trace_{tracker_id}_{base}.csv" if trace is None else Path(trace)
    messages = {}
    lock = threading.Lock()

    def collect(port, message, arrival_us):
        with lock:
            messages.setdefault(port, []).append(message)

    with Receiver(base_port=base, on_message=collect) as receiver:
        command = [str(exe), "--samples", str(samples), "--host", "127.0.0.1", "--base-port", str(base),
                   "--id", str(tracker_id), "--rate", str(rate_hz), "--speed", str(speed),
                   "--trace", str(trace), *map(str, options)]
        result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
        if result.returncode != 0:
            raise RuntimeError(f"host build failed ({result.returncode}):\n{result.stderr}")
        counters = json.loads(result.stdout)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with lock:
                if sum(len(v) for v in messages.values()) >= counters["sent"]:
                    break
            time.sleep(0.02)
        time.sleep(0.1)  # anything extra (duplicates, other ports) would arrive now
        summary = receiver.summary()
    statuses = {}
    for line in trace.read_text().splitlines():
        seq, row, status = line.split(",")
        statuses[int(seq)] = (int(row), status)
    return {"summary": summary, "messages": messages, "counters": counters, "trace": statuses,
            "base_port": base}


# --- cost of an update ---------------------------------------------------------------------------

def build_op_counter(out_dir, cxx: str = "g++") -> Path:
    """The vector harness with every single-precision operation of the core counted
    (``firmware/tests/op_count.h``: ``float`` becomes a counting wrapper; same results)."""
    out = Path(out_dir) / "vector_harness_ops"
    _run([cxx, "-std=c++11", "-O2", "-ffp-contract=off", "-DVF_COUNT_OPS", "-include",
          FIRMWARE_DIR / "tests" / "op_count.h", "-x", "c++", "-I", SKETCH_DIR,
          FIRMWARE_DIR / "tests" / "vector_harness.c", SKETCH_DIR / "vree_fusion.c", "-lm", "-o", out])
    return out


def count_operations(exe, vectors) -> dict:
    """Run :func:`build_op_counter`'s harness over a vector file; returns its JSON (with
    ``ops_per_update``: mean count per :c:func:`vf_update` of each operation)."""
    return json.loads(_run([exe, vectors]))
