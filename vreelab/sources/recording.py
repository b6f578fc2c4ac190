"""Recordings: sessions on disk in one schema for simulated and live frames (docs/recording.md).

:class:`RecordingWriter` writes frames as they come; :func:`record_simulation`
writes a whole simulated session with its ground truth; :func:`read_recording`
reads either back as a frame source, validating every file it needs.

A recording says whether it is complete: ``recording.json`` is written first with ``status``
``"recording"`` and rewritten, whole, when the writer closes, as ``"complete"`` or (Ctrl-C, an
error, a full disk) ``"interrupted"`` with how far it got. A recording still marked
``"recording"`` was never closed (its process was killed). An incomplete recording reads up to
where it was cut.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from .._json import parse_json
from ..camera import load_cameras, save_cameras
from ..outputs import open_output, prepare_folder, write_file
from .frame import Frame
from .images import read_image

RECORDING_VERSION = 2
#: Versions :func:`read_recording` reads (1: frames and truth; 2 adds IMU samples, the outputs sent
#: and what each stage used, for replay).
READABLE_VERSIONS = (1, 2)
#: ``status`` of ``recording.json``: being written (or never closed: its process was killed),
#: closed at its end, closed early. A file without the field (written before it existed) is complete.
RECORDING, COMPLETE, INTERRUPTED = "recording", "complete", "interrupted"
STATUSES = (RECORDING, COMPLETE, INTERRUPTED)
#: What the writer adds to ``recording.json`` when it closes (a replay's meta drops the original's).
_CLOSING_FIELDS = ("status", "recorded_s", "recorded_frames", "recorded_imu_samples", "reason")
#: Why a recording closed early after Ctrl-C.
STOPPED_BY_OPERATOR = "stopped by the operator (Ctrl-C)"
_FRAME_COLUMNS = ("camera", "index", "timestamp_s", "path")
#: Version 2: where a read-out region starts in the full image, and whether the loop used the frame
#: (0: dropped, it came too late).
_FRAME_COLUMNS_V2 = (*_FRAME_COLUMNS, "origin_x", "origin_y", "used")
IMU_COLUMNS = ("tracker", "timestamp_s", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz",
               "qw", "qx", "qy", "qz")
OUTPUT_COLUMNS = ("stream", "port", "seq", "t_us", "datagram")
HAND_JOB_COLUMNS = ("hand", "camera", "index", "origin_x", "origin_y", "marker_x_mm", "marker_y_mm",
                    "marker_z_mm")
_TRUTH_FRAME_COLUMNS = ("camera", "index", "exposure_start_s", "line_time_s", "readout",
                        "exposure_s", "delivered")


def interruption_reason(exc: BaseException) -> str:
    """The ``reason`` of ``recording.json`` for a recording closed by ``exc``."""
    if isinstance(exc, KeyboardInterrupt):
        return STOPPED_BY_OPERATOR
    return str(exc) or type(exc).__name__


class RecordingInterrupted(KeyboardInterrupt):
    """Ctrl-C while :func:`record_simulation` wrote a recording; the recording is closed and marked
    ``"interrupted"``. ``folder`` and ``meta`` (``recording.json`` as written) say how far it got."""

    def __init__(self, folder: Path, meta: dict):
        super().__init__(_incomplete_text(folder, meta, meta.get("recorded_s", 0.0)))
        self.folder = folder
        self.meta = meta


class RecordingWriter:
    """Writes a recording folder event by event (format version 2, ``docs/recording.md``).

    Parameters
    ----------
    folder : path
        Created if missing; it must be empty (``vreelab.outputs.prepare_folder`` empties an old
        recording first when asked to).
    cameras : sequence of Camera
    meta : dict
        Extra fields of ``recording.json`` (``source`` at least; ``seconds``, the duration asked
        for, when known).
    store_frames : bool
        Write each frame's image (False: only its row, ``path`` empty; a simulated session can be
        rendered again from its seed).

    The live loop's recorder: :meth:`event` takes every frame (used or dropped) and IMU sample,
    :meth:`output` every datagram sent (``outputs.csv``), :meth:`hand_job` what the hand stage
    estimated (``hand_jobs.csv``), so that a replay feeds every stage what it had.
    ``recording.json`` says ``"recording"`` until :meth:`close` marks it ``"complete"`` or
    ``"interrupted"``; rows are written line by line, so a killed process loses at most the one
    being written.

    Raises
    ------
    ValueError
        Naming the folder (not empty, not writable) or the file that could not be written.
    """

    def __init__(self, folder, cameras, meta: dict, store_frames: bool = True):
        self.folder = prepare_folder(folder, what="recording")
        self.names = {c.name for c in cameras}
        self.store_frames = bool(store_frames)
        save_cameras(self.folder / "cameras.json", cameras)
        fields = {key: value for key, value in meta.items() if key not in _CLOSING_FIELDS}
        self.meta = {"version": RECORDING_VERSION, "frames_stored": self.store_frames, **fields,
                     "status": RECORDING}
        self._write_meta()
        self._file = self._open_rows("frames.csv", _FRAME_COLUMNS_V2)
        self._csv = csv.writer(self._file)
        self._imu_file = self._imu = None
        self._outputs = []
        self._hand_jobs = []
        self.count = 0
        self.imu_count = 0
        self.first_s = self.last_s = None
        self.closed = False

    @property
    def recorded_s(self) -> float:
        """The span of the timestamps written so far (frames and IMU samples), s."""
        return 0.0 if self.first_s is None else self.last_s - self.first_s

    def add(self, frame: Frame, used: bool = True) -> None:
        """Write one frame's row in ``frames.csv`` (and its image when frames are stored)."""
        if frame.camera not in self.names:
            raise ValueError(f"frame: camera {frame.camera!r} is not in the recording's camera file")
        x0, y0 = (int(v) for v in frame.origin)
        relative = ""
        if self.store_frames and frame.image.size:  # an empty read-out region has no image to store
            suffix = "" if (x0, y0) == (0, 0) else f"_{x0}_{y0}"
            path = Path(frame.camera) / f"{frame.index:06d}{suffix}.png"
            (self.folder / frame.camera).mkdir(exist_ok=True)
            # The image before its row: a row is only ever written for an image on the disk.
            if not cv2.imwrite(str(self.folder / path), frame.image):
                raise ValueError(f"{self.folder / path}: could not write the image")
            relative = path.as_posix()
        self._row(self._csv, "frames.csv", [frame.camera, frame.index, repr(float(frame.timestamp_s)),
                                            relative, x0, y0, int(bool(used))])
        self.count += 1
        self._reached(frame.timestamp_s)

    def add_imu(self, sample) -> None:
        """Write one IMU sample's row in ``imu.csv`` (every value as the shortest exact decimal)."""
        if self._imu is None:
            self._imu_file = self._open_rows("imu.csv", IMU_COLUMNS)
            self._imu = csv.writer(self._imu_file)

        def values(v, n):
            return [""] * n if v is None else [repr(float(x)) for x in np.asarray(v, float)]

        self._row(self._imu, "imu.csv", [int(sample.tracker), repr(float(sample.timestamp_s)),
                                         *values(sample.acc, 3), *values(sample.gyr, 3),
                                         *values(sample.mag, 3), *values(sample.quaternion, 4)])
        self.imu_count += 1
        self._reached(sample.timestamp_s)

    def event(self, event, used: bool = True) -> None:
        """The loop's hook: a frame or an IMU sample."""
        if isinstance(event, Frame):
            self.add(event, used)
        else:
            self.add_imu(event)

    def output(self, stream: str, port: int, seq: int, t_us: int, datagram: bytes) -> None:
        """One datagram sent (a sink of :class:`vreelab.live.OutputStreams`)."""
        self._outputs.append((port, stream, seq, t_us, datagram.decode("ascii")))

    def hand_job(self, job) -> None:
        """One window the hand stage estimated: the hand, its frame and the marker position used."""
        frame = job.frame
        self._hand_jobs.append((job.hand, frame.camera, frame.index, *(int(v) for v in frame.origin),
                                *(repr(float(v)) for v in job.marker_mm)))

    def close(self, interrupted: str | None = None) -> None:
        """Finish the files and mark the recording complete, or interrupted.

        Parameters
        ----------
        interrupted : str, optional
            Why the recording stopped before its end (``reason`` in ``recording.json``); None for
            a recording that ran to its end. A file that cannot be finished marks it interrupted too.

        ``outputs.csv`` (per port, in the order each stream sent) and ``hand_jobs.csv`` are written
        whole, also for an interrupted recording (what was sent until then).
        """
        if self.closed:
            return
        self.closed = True
        failure = None
        for name, file in (("frames.csv", self._file), ("imu.csv", self._imu_file)):
            try:
                if file is not None:
                    file.close()
            except OSError as exc:  # the last rows could not be flushed (a full disk)
                failure = failure or ValueError(f"{self.folder / name}: cannot write the recording "
                                                f"({exc.strerror or exc})")
        try:
            self._write_outputs()
        except ValueError as exc:
            failure = failure or exc
        if interrupted is None and failure is not None:
            interrupted = str(failure)
        self.meta.update(status=COMPLETE if interrupted is None else INTERRUPTED,
                         recorded_s=self.recorded_s, recorded_frames=self.count,
                         recorded_imu_samples=self.imu_count)
        if interrupted is not None:
            self.meta["reason"] = str(interrupted)
        self._write_meta()
        if failure is not None:
            raise failure

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, traceback):
        self.close(None if exc is None else interruption_reason(exc))

    # --- helpers ---------------------------------------------------------------------------------

    def _write_meta(self) -> None:
        write_file(self.folder / "recording.json", json.dumps(self.meta, indent=1) + "\n",
                   what="recording file")

    def _open_rows(self, name: str, columns):
        # Line-buffered: each row reaches the file when it is written.
        file = open(self.folder / name, "w", newline="", buffering=1, encoding="utf-8")
        csv.writer(file).writerow(columns)
        return file

    def _row(self, writer, name: str, row) -> None:
        try:
            writer.writerow(row)
        except OSError as exc:
            raise ValueError(f"{self.folder / name}: cannot write the recording "
                             f"({exc.strerror or exc})") from None

    def _reached(self, t_s: float) -> None:
        t_s = float(t_s)
        self.first_s = t_s if self.first_s is None else min(self.first_s, t_s)
        self.last_s = t_s if self.last_s is None else max(self.last_s, t_s)

    def _write_outputs(self) -> None:
        if not (self._outputs or self._hand_jobs):
            return
        with open_output(self.folder / "outputs.csv", newline="", what="recording") as file:
            writer = csv.writer(file)
            writer.writerow(OUTPUT_COLUMNS)
            for port, stream, seq, t_us, datagram in sorted(self._outputs, key=lambda row: row[0]):
                writer.writerow([stream, port, seq, t_us, datagram])
        with open_output(self.folder / "hand_jobs.csv", newline="", what="recording") as file:
            writer = csv.writer(file)
            writer.writerow(HAND_JOB_COLUMNS)
            writer.writerows(self._hand_jobs)


def record_simulation(wall, folder, truth_rate_hz: float = 1000.0, progress=None) -> dict:
    """Write a :class:`vreelab.sources.SimulatedWall` session as a recording.

    The truth files are written first, whole, for the whole session; then the frames. Ctrl-C
    leaves a recording marked ``"interrupted"`` that reads back up to its last frame, and raises
    :class:`RecordingInterrupted`; another failure marks it interrupted and propagates.

    Parameters
    ----------
    folder : path
        An empty or new folder (:class:`RecordingWriter`).
    progress : callable, optional
        ``progress(done, total)``, called after each frame is written (``total``: the
        delivered frames of the session); the caller decides how to show it.

    Returns
    -------
    dict
        A summary: frames per camera, dropped frames, the folder, ``status``.
    """
    folder = Path(folder)
    meta = {
        "source": "sim",
        "scene": wall.scene.name,
        "seed": wall.seed,
        "seconds": wall.seconds,
        "markers": list(wall.marker_names),
        "truth_rate_hz": truth_rate_hz,
        "created_by": "vreelab",
        "params": dataclasses.asdict(wall.params),
    }
    per_camera = {name: 0 for name in wall.schedules}
    dropped = {name: int(np.count_nonzero(~s.delivered)) for name, s in wall.schedules.items()}
    total = sum(int(np.count_nonzero(s.delivered)) for s in wall.schedules.values())
    writer = RecordingWriter(folder, wall.cameras, meta)
    try:
        with writer:
            _write_truth(wall, folder / "truth", truth_rate_hz)
            for frame in wall.frames():
                writer.add(frame)
                per_camera[frame.camera] += 1
                if progress is not None:
                    progress(writer.count, total)
    except KeyboardInterrupt:
        raise RecordingInterrupted(folder, dict(writer.meta)) from None
    return {"folder": str(folder), "frames": per_camera, "dropped": dropped,
            "scene": wall.scene.name, "seconds": wall.seconds, "status": writer.meta["status"]}


def _write_truth(wall, truth_dir: Path, truth_rate_hz: float) -> None:
    """``truth/frames.csv`` and ``truth/markers.csv``, each written whole (with its header also
    when it has no rows)."""
    truth_dir.mkdir(exist_ok=True)
    columns = [*_TRUTH_FRAME_COLUMNS, *(f"visible_{m}" for m in wall.marker_names)]
    rows = []
    for name, schedule in wall.schedules.items():
        for index in range(len(schedule.exposure_start_s)):
            truth = wall.truth(name, index)
            rows.append([name, index, truth.exposure_start_s, truth.line_time_s, truth.readout,
                         truth.exposure_s, int(truth.delivered), *(int(v) for v in truth.visible)])
    with open_output(truth_dir / "frames.csv", newline="", what="truth table") as file:
        pd.DataFrame(rows, columns=columns).to_csv(file, index=False, float_format="%.12g")
    times = np.arange(0.0, wall.seconds, 1.0 / truth_rate_hz)
    positions = wall.marker_positions(times)
    table = {"t_s": times}
    for m, marker in enumerate(wall.marker_names):
        for k, axis in enumerate("xyz"):
            table[f"{marker}_{axis}_mm"] = positions[:, m, k]
    with open_output(truth_dir / "markers.csv", newline="", what="truth table") as file:
        pd.DataFrame(table).to_csv(file, index=False, float_format="%.6f")


@dataclass(frozen=True, eq=False)
class Recording:
    """A recording read back (see :func:`read_recording`).

    Attributes
    ----------
    folder : Path
    meta : dict
        ``recording.json``.
    cameras : list of Camera
    frame_table : pandas.DataFrame
        ``frames.csv`` (of an incomplete recording: up to its last whole row whose image is there).
    truth_frames, truth_markers : pandas.DataFrame or None
        The simulator's truth tables (None for a live session).
    """

    folder: Path
    meta: dict
    cameras: list
    frame_table: pd.DataFrame
    truth_frames: pd.DataFrame | None
    truth_markers: pd.DataFrame | None

    @property
    def marker_names(self) -> list:
        return list(self.meta.get("markers", []))

    @property
    def status(self) -> str:
        """``"complete"``, ``"interrupted"`` (closed early) or ``"recording"`` (never closed)."""
        return self.meta.get("status", COMPLETE)

    @property
    def complete(self) -> bool:
        """Whether the recording ran to its end (a recording without ``status`` did)."""
        return self.status == COMPLETE

    @property
    def seconds(self) -> float | None:
        """The duration asked for, s (None when not known: a live run until Ctrl-C)."""
        value = self.meta.get("seconds")
        return None if value is None else float(value)

    @functools.cached_property
    def recorded_s(self) -> float:
        """How far the recording got: the span of its timestamps (frames and IMU samples), s.

        As the writer counted it when it closed; for a recording never closed, of the rows it holds.
        """
        if "recorded_s" in self.meta and self.status != RECORDING:
            return float(self.meta["recorded_s"])
        times = [self.frame_table["timestamp_s"].to_numpy(float),
                 np.array([s.timestamp_s for s in self.imu_samples()], float)]
        times = np.concatenate(times)
        return float(times.max() - times.min()) if len(times) else 0.0

    @property
    def warning(self) -> str | None:
        """The one-line warning for work done on an incomplete recording (None when complete)."""
        if self.complete:
            return None
        return f"{_incomplete_text(self.folder, self.meta, self.recorded_s)}; using what it holds"

    def frames(self, errors: list | None = None, used_only: bool = False) -> Iterator[Frame]:
        """The frames in recorded order, each image read when reached.

        Parameters
        ----------
        errors : list, optional
            If given, a frame whose image cannot be read is skipped and its message appended
            here (the other frames go on); otherwise the ValueError is raised.
        used_only : bool
            Only the frames the live loop used (``used`` 1; a replay skips what the loop dropped).
        """
        for row in self.frame_table.itertuples(index=False):
            if used_only and not row.used:
                continue
            if not row.path and self.meta.get("frames_stored"):
                # A read-out region that held nothing (a camera that saw no hand).
                camera = next((c for c in self.cameras if c.name == row.camera), None)
                shape = (0, 0, 3) if camera is not None and camera.role == "rgb" else (0, 0)
                yield Frame(row.camera, int(row.index), float(row.timestamp_s), np.zeros(shape, np.uint8),
                            (int(row.origin_x), int(row.origin_y)))
                continue
            if not row.path:
                message = f"{self.folder / 'frames.csv'}: frame {row.camera} {row.index}: image not stored"
                if errors is None:
                    raise ValueError(message)
                errors.append(message)
                continue
            path = self.folder / row.path
            try:
                image = read_image(path)
            except ValueError as exc:
                if errors is None:
                    raise
                errors.append(str(exc))
                continue
            yield Frame(row.camera, int(row.index), float(row.timestamp_s), image,
                        (int(row.origin_x), int(row.origin_y)))

    def imu_samples(self) -> list:
        """The IMU samples of ``imu.csv`` (version 2; empty without the file), in recorded order.

        Of an incomplete recording, a last row cut in the middle is left out.
        """
        from .frame import ImuSample

        path = self.folder / "imu.csv"
        if not path.exists():
            return []
        text = _read_text(path, cut_ok=not self.complete)
        rows = list(csv.reader(io.StringIO(text, newline="")))
        if not rows and not self.complete:
            return []
        if not rows or tuple(rows[0]) != IMU_COLUMNS:
            raise ValueError(f"{path}: header: expected {','.join(IMU_COLUMNS)}")
        samples = []
        for line, row in enumerate(rows[1:], start=2):
            if len(row) != len(IMU_COLUMNS):
                raise ValueError(f"{path}: line {line}: expected {len(IMU_COLUMNS)} fields, got {len(row)}")
            try:
                tracker, t = int(row[0]), float(row[1])
                vectors = [None if all(not v for v in row[a:b]) else np.array([float(v) for v in row[a:b]])
                           for a, b in ((2, 5), (5, 8), (8, 11), (11, 15))]
            except ValueError:
                raise ValueError(f"{path}: line {line}: expected numbers (or a vector left empty)") from None
            if not np.isfinite(t) or any(v is not None and not np.all(np.isfinite(v)) for v in vectors):
                raise ValueError(f"{path}: line {line}: expected finite numbers")
            samples.append(ImuSample(tracker, t, *vectors))
        return samples

    def hand_jobs(self) -> pd.DataFrame | None:
        """``hand_jobs.csv`` (version 2): what the hand stage estimated, or None without it."""
        path = self.folder / "hand_jobs.csv"
        return _read_table(path, HAND_JOB_COLUMNS, text=("hand", "camera")) if path.exists() else None

    def marker_positions(self, t) -> np.ndarray:
        """True marker positions at times ``t`` (T,), (T, M, 3) mm, linearly interpolated."""
        if self.truth_markers is None:
            raise ValueError(f"{self.folder}: a live recording has no ground truth")
        t = np.atleast_1d(np.asarray(t, float))
        table = self.truth_markers
        out = np.empty((len(t), len(self.marker_names), 3))
        for m, marker in enumerate(self.marker_names):
            for k, axis in enumerate("xyz"):
                out[:, m, k] = np.interp(t, table["t_s"], table[f"{marker}_{axis}_mm"])
        return out


def read_recording(folder) -> Recording:
    """Read and validate a recording folder.

    A complete recording must be whole. An incomplete one (``status`` ``"interrupted"`` or
    ``"recording"``) reads up to where it was cut: a last row of a table cut in the middle, and
    frames at the end whose image is missing, are left out; :attr:`Recording.warning` says so.

    Raises
    ------
    ValueError
        Naming the file and the field (and for a table, the line and column) that is missing or wrong.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such recording folder")
    meta_path = folder / "recording.json"
    meta = _read_meta(meta_path)
    complete = meta.get("status", COMPLETE) == COMPLETE
    cameras = load_cameras(folder / "cameras.json")
    names = {c.name for c in cameras}
    frames_path = folder / "frames.csv"
    frame_table = _read_table(frames_path, _FRAME_COLUMNS, text=("camera", "path"), cut_ok=not complete)
    for column, default in (("origin_x", 0), ("origin_y", 0), ("used", 1)):
        if column not in frame_table.columns or not len(frame_table):
            frame_table[column] = default
        else:
            _check_numbers(frame_table, frames_path, column)
    for column in ("index", "origin_x", "origin_y", "used"):
        _check_whole(frame_table, frames_path, column, allowed=(0, 1) if column == "used" else None,
                     minimum=0 if column == "index" else None)
    unknown = sorted(set(frame_table["camera"]) - names)
    if unknown:
        raise ValueError(f"{frames_path}: camera: {unknown} not in cameras.json")
    # Rows are in arrival order; one camera's frames (and the regions read out of each) come in
    # the order they were taken.
    _check_order(frame_table, frames_path, "index", by="camera", strict=False)
    if not complete and meta.get("frames_stored"):
        frame_table = _without_missing_images_at_end(frame_table, folder)
    truth_frames = truth_markers = None
    if meta["source"] == "sim" and (meta["version"] == 1 or (folder / "truth").is_dir()):
        # Version 2 may leave the truth out: a simulated session is rendered again from its seed.
        markers = meta.get("markers")
        if markers is None:
            raise ValueError(f"{meta_path}: markers: missing (expected a list of names)")
        truth_frames_path = folder / "truth" / "frames.csv"
        truth_markers_path = folder / "truth" / "markers.csv"
        if meta["version"] == 1 or truth_frames_path.exists():
            truth_frames = _read_table(truth_frames_path,
                                       (*_TRUTH_FRAME_COLUMNS, *(f"visible_{m}" for m in markers)),
                                       cut_ok=not complete)
            _check_whole(truth_frames, truth_frames_path, "index", minimum=0)
            _check_whole(truth_frames, truth_frames_path, "delivered", allowed=(0, 1))
            _check_order(truth_frames, truth_frames_path, "index", by="camera", strict=True)
        # An incomplete recording may have stopped before its truth was written (each file whole).
        if complete or truth_markers_path.exists():
            truth_markers = _read_table(truth_markers_path,
                                        ("t_s", *(f"{m}_{a}_mm" for m in markers for a in "xyz")),
                                        cut_ok=not complete)
            # Interpolation needs the times in order (np.interp silently gives wrong values otherwise).
            _check_order(truth_markers, truth_markers_path, "t_s", strict=True)
    return Recording(folder, meta, cameras, frame_table, truth_frames, truth_markers)


# --- reading and checking ----------------------------------------------------------------------

def _incomplete_text(folder: Path, meta: dict, recorded_s: float) -> str:
    """How far an incomplete recording got, in one line (the reader's warning, the writer's stop)."""
    of = "" if meta.get("seconds") is None else f" of {float(meta['seconds']):g} s"
    if meta.get("status") == RECORDING:
        why = "never closed, the process writing it stopped"
    else:
        why = meta.get("reason") or "stopped before its end"
    return f"{folder}: recording interrupted at {recorded_s:.1f} s{of}: {why}"


#: Fields of ``recording.json`` and what each must be: a type check and its description.
def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


#: Fields of ``recording.json`` and what each must be: a check and its description.
_META_FIELDS = {
    "frames_stored": (lambda v: isinstance(v, bool), "true or false"),
    "status": (lambda v: v in STATUSES, f"one of {list(STATUSES)}"),
    "seconds": (lambda v: _is_number(v) and v > 0, "a positive number of seconds"),
    "truth_rate_hz": (lambda v: _is_number(v) and v > 0, "a positive rate in Hz"),
    "recorded_s": (lambda v: _is_number(v) and v >= 0, "a number of seconds, at least 0"),
    "clock_offset_s": (_is_number, "a number of seconds"),
    "seed": (_is_whole, "a whole number"),
    "recorded_frames": (lambda v: _is_whole(v) and v >= 0, "a count, at least 0"),
    "recorded_imu_samples": (lambda v: _is_whole(v) and v >= 0, "a count, at least 0"),
    "markers": (lambda v: isinstance(v, list) and all(isinstance(m, str) and m for m in v),
                "a list of marker names"),
    "scene": (lambda v: isinstance(v, str), "a scene name"),
    "created_by": (lambda v: isinstance(v, str), "text"),
    "reason": (lambda v: isinstance(v, str), "text"),
    "params": (lambda v: isinstance(v, dict), "an object"),
    "live": (lambda v: isinstance(v, dict), "an object"),
    "sim": (lambda v: isinstance(v, dict), "an object"),
}


def _read_meta(path: Path) -> dict:
    """``recording.json``, parsed and checked field by field."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{path}: missing (not a recording folder)") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    meta = parse_json(data, str(path))
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    version = meta.get("version")
    if not _is_whole(version) or version not in READABLE_VERSIONS:
        raise ValueError(f"{path}: version: expected one of {list(READABLE_VERSIONS)}, got {version!r}")
    if meta.get("source") not in ("sim", "cameras"):
        raise ValueError(f"{path}: source: expected 'sim' or 'cameras', got {meta.get('source')!r}")
    for name, (check, expected) in _META_FIELDS.items():
        if name in meta and not check(meta[name]):
            raise ValueError(f"{path}: {name}: expected {expected}, got {_short(meta[name])}")
    return meta


def _number(value: float) -> str:
    return str(int(value)) if value == round(value) and abs(value) < 1e15 else repr(value)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_text(path: Path, cut_ok: bool = False) -> str:
    """A table's text; with ``cut_ok``, a last line without its line end (cut while written) left out."""
    data = _read_bytes(path, cut_ok)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a readable CSV table (not UTF-8 text)") from None


def _read_bytes(path: Path, cut_ok: bool) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if cut_ok and data and not data.endswith(b"\n"):
        data = data[:data.rfind(b"\n") + 1]
    return data


def _read_table(path: Path, columns, text=("camera", "path", "readout"),
                cut_ok: bool = False) -> pd.DataFrame:
    """A CSV table with the named columns; numeric ones checked finite, text ones read as text.

    ``cut_ok`` (an incomplete recording): a last row cut in the middle is left out, and a file
    cut before its header reads as a table without rows.
    """
    data = _read_bytes(path, cut_ok)
    if cut_ok and not data.strip():
        return pd.DataFrame({c: pd.Series(dtype=str if c in text else float) for c in columns})
    try:
        # pandas 3 parses decimals exactly (the shortest repr of a float reads back to it). Text
        # columns are read as text: an empty cell is "", never a float NaN.
        table = pd.read_csv(io.BytesIO(data), keep_default_na=False,
                            na_values={c: [""] for c in columns if c not in text},
                            dtype={c: str for c in text})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV table ({exc})") from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: column {missing[0]!r} missing")
    for column in (c for c in columns if c not in text):
        if not len(table):
            table[column] = table[column].astype(float)  # no rows: nothing to check
        else:
            _check_numbers(table, path, column)
    return table


def _check_numbers(table: pd.DataFrame, path: Path, column: str) -> None:
    values = table[column]
    if not pd.api.types.is_numeric_dtype(values) or pd.api.types.is_bool_dtype(values):
        bad = next(i for i, v in enumerate(values) if not _parses_as_number(v))
        raise ValueError(f"{path}: line {bad + 2}: column {column!r}: expected a number, got "
                         f"{_short(values.iloc[bad])}")
    finite = np.isfinite(values.to_numpy(float))
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{path}: line {bad + 2}: column {column!r}: expected a finite number, got "
                         f"{values.iloc[bad]!r}")


def _parses_as_number(value) -> bool:
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return not isinstance(value, bool) and value != ""


def _check_whole(table: pd.DataFrame, path: Path, column: str, allowed=None, minimum=None) -> None:
    values = table[column].to_numpy(float)
    bad = values != np.round(values)
    if allowed is not None:
        bad |= ~np.isin(values, allowed)
    if minimum is not None:
        bad |= values < minimum
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        expected = f"one of {list(allowed)}" if allowed is not None else \
            "a whole number" + ("" if minimum is None else f" from {minimum}")
        raise ValueError(f"{path}: line {i + 2}: column {column!r}: expected {expected}, got "
                         f"{table[column].iloc[i]!r}")
    if len(table):
        table[column] = values.astype(np.int64)


def _check_order(table: pd.DataFrame, path: Path, column: str, by: str | None = None,
                 strict: bool = True) -> None:
    """Refuse a column that does not increase (within each ``by`` group), naming the first line."""
    if len(table) < 2:
        return
    values = table[column]
    previous = values.groupby(table[by], sort=False).shift() if by else values.shift()
    bad = (values <= previous) if strict else (values < previous)
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        within = f" within camera {table[by].iloc[i]!r}" if by else ""
        order = "increasing" if strict else "non-decreasing"
        raise ValueError(f"{path}: line {i + 2}: column {column!r}: {_number(float(values.iloc[i]))} after "
                         f"{_number(float(previous.iloc[i]))}; expected {order} values{within}")


def _without_missing_images_at_end(table: pd.DataFrame, folder: Path) -> pd.DataFrame:
    """The frame table without the rows at its end whose image is not there (cut while written)."""
    keep = len(table)
    paths = table["path"].to_list()
    while keep and paths[keep - 1] and not (folder / paths[keep - 1]).is_file():
        keep -= 1
    return table.iloc[:keep].reset_index(drop=True) if keep < len(table) else table
