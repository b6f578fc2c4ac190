"""Recordings: sessions on disk in one schema for simulated and live frames (docs/recording.md).

:class:`RecordingWriter` writes frames as they come; :func:`record_simulation`
writes a whole simulated session with its ground truth; :func:`read_recording`
reads either back as a frame source, validating every file it needs.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..camera import load_cameras, save_cameras
from .frame import Frame
from .images import read_image

RECORDING_VERSION = 2
#: Versions :func:`read_recording` reads (1: frames and truth; 2 adds IMU samples, the outputs sent
#: and what each stage used, for replay).
READABLE_VERSIONS = (1, 2)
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


class RecordingWriter:
    """Writes a recording folder event by event (format version 2, ``docs/recording.md``).

    Parameters
    ----------
    folder : path
        Created if missing; an existing recording in it is overwritten.
    cameras : sequence of Camera
    meta : dict
        Extra fields of ``recording.json`` (``source`` at least).
    store_frames : bool
        Write each frame's image (False: only its row, ``path`` empty; a simulated session can be
        rendered again from its seed).

    The live loop's recorder: :meth:`event` takes every frame (used or dropped) and IMU sample,
    :meth:`output` every datagram sent (``outputs.csv``), :meth:`hand_job` what the hand stage
    estimated (``hand_jobs.csv``), so that a replay feeds every stage what it had.
    """

    def __init__(self, folder, cameras, meta: dict, store_frames: bool = True):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.names = {c.name for c in cameras}
        self.store_frames = bool(store_frames)
        save_cameras(self.folder / "cameras.json", cameras)
        self.meta = {"version": RECORDING_VERSION, "frames_stored": self.store_frames, **meta}
        (self.folder / "recording.json").write_text(json.dumps(self.meta, indent=1) + "\n")
        self._file = open(self.folder / "frames.csv", "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(_FRAME_COLUMNS_V2)
        self._imu_file = self._imu = None
        self._outputs = []
        self._hand_jobs = []
        self.count = 0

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
            if not cv2.imwrite(str(self.folder / path), frame.image):
                raise ValueError(f"{self.folder / path}: could not write the image")
            relative = path.as_posix()
        self._csv.writerow([frame.camera, frame.index, repr(float(frame.timestamp_s)), relative, x0, y0,
                            int(bool(used))])
        self.count += 1

    def add_imu(self, sample) -> None:
        """Write one IMU sample's row in ``imu.csv`` (every value as the shortest exact decimal)."""
        if self._imu is None:
            self._imu_file = open(self.folder / "imu.csv", "w", newline="")
            self._imu = csv.writer(self._imu_file)
            self._imu.writerow(IMU_COLUMNS)

        def values(v, n):
            return [""] * n if v is None else [repr(float(x)) for x in np.asarray(v, float)]

        self._imu.writerow([int(sample.tracker), repr(float(sample.timestamp_s)), *values(sample.acc, 3),
                            *values(sample.gyr, 3), *values(sample.mag, 3), *values(sample.quaternion, 4)])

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

    def close(self) -> None:
        """Finish the files: ``outputs.csv`` per port, in the order each stream sent."""
        self._file.close()
        if self._imu_file is not None:
            self._imu_file.close()
        if self._outputs or self._hand_jobs:
            with open(self.folder / "outputs.csv", "w", newline="") as file:
                writer = csv.writer(file)
                writer.writerow(OUTPUT_COLUMNS)
                for port, stream, seq, t_us, datagram in sorted(self._outputs, key=lambda row: row[0]):
                    writer.writerow([stream, port, seq, t_us, datagram])
            with open(self.folder / "hand_jobs.csv", "w", newline="") as file:
                writer = csv.writer(file)
                writer.writerow(HAND_JOB_COLUMNS)
                writer.writerows(self._hand_jobs)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def record_simulation(wall, folder, truth_rate_hz: float = 1000.0, progress=None) -> dict:
    """Write a :class:`vreelab.sources.SimulatedWall` session as a recording.

    Parameters
    ----------
    progress : callable, optional
        ``progress(done, total)``, called after each frame is written (``total``: the
        delivered frames of the session); the caller decides how to show it.

    Returns
    -------
    dict
        A summary: frames per camera, dropped frames, the folder.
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
    per_camera: dict[str, int] = {}
    total = sum(int(np.count_nonzero(s.delivered)) for s in wall.schedules.values())
    with RecordingWriter(folder, wall.cameras, meta) as writer:
        for frame in wall.frames():
            writer.add(frame)
            per_camera[frame.camera] = per_camera.get(frame.camera, 0) + 1
            if progress is not None:
                progress(writer.count, total)
    truth_dir = folder / "truth"
    truth_dir.mkdir(exist_ok=True)
    rows = []
    dropped = {}
    for name, schedule in wall.schedules.items():
        dropped[name] = int(np.count_nonzero(~schedule.delivered))
        for index in range(len(schedule.exposure_start_s)):
            truth = wall.truth(name, index)
            row = {"camera": name, "index": index, "exposure_start_s": truth.exposure_start_s,
                   "line_time_s": truth.line_time_s, "readout": truth.readout,
                   "exposure_s": truth.exposure_s, "delivered": int(truth.delivered)}
            for marker, visible in zip(wall.marker_names, truth.visible, strict=True):
                row[f"visible_{marker}"] = int(visible)
            rows.append(row)
    pd.DataFrame(rows).to_csv(truth_dir / "frames.csv", index=False, float_format="%.12g")
    times = np.arange(0.0, wall.seconds, 1.0 / truth_rate_hz)
    positions = wall.marker_positions(times)
    columns = {"t_s": times}
    for m, marker in enumerate(wall.marker_names):
        for k, axis in enumerate("xyz"):
            columns[f"{marker}_{axis}_mm"] = positions[:, m, k]
    pd.DataFrame(columns).to_csv(truth_dir / "markers.csv", index=False, float_format="%.6f")
    return {"folder": str(folder), "frames": per_camera, "dropped": dropped,
            "scene": wall.scene.name, "seconds": wall.seconds}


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
        ``frames.csv``.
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
        """The IMU samples of ``imu.csv`` (version 2; empty without the file), in recorded order."""
        from .frame import ImuSample

        path = self.folder / "imu.csv"
        if not path.exists():
            return []
        with open(path, newline="") as file:
            rows = list(csv.reader(file))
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

    Raises
    ------
    ValueError
        Naming the file and the field that is missing or wrong.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such recording folder")
    meta_path = folder / "recording.json"
    try:
        meta = json.loads(meta_path.read_text())
    except OSError:
        raise ValueError(f"{meta_path}: missing (not a recording folder)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(meta, dict) or meta.get("version") not in READABLE_VERSIONS:
        raise ValueError(f"{meta_path}: version: expected one of {list(READABLE_VERSIONS)}, "
                         f"got {meta.get('version') if isinstance(meta, dict) else meta!r}")
    if meta.get("source") not in ("sim", "cameras"):
        raise ValueError(f"{meta_path}: source: expected 'sim' or 'cameras', got {meta.get('source')!r}")
    cameras = load_cameras(folder / "cameras.json")
    names = {c.name for c in cameras}
    frame_table = _read_table(folder / "frames.csv", _FRAME_COLUMNS, text=("camera", "path"))
    for column, default in (("origin_x", 0), ("origin_y", 0), ("used", 1)):
        if column not in frame_table.columns or not len(frame_table):
            frame_table[column] = default
        elif not pd.api.types.is_numeric_dtype(frame_table[column]) \
                or not np.all(np.isfinite(frame_table[column])):
            raise ValueError(f"{folder / 'frames.csv'}: column {column!r}: expected finite numbers")
    frame_table["path"] = frame_table["path"].fillna("").astype(str)
    unknown = sorted(set(frame_table["camera"]) - names)
    if unknown:
        raise ValueError(f"{folder / 'frames.csv'}: camera: {unknown} not in cameras.json")
    truth_frames = truth_markers = None
    if meta["source"] == "sim" and (meta["version"] == 1 or (folder / "truth").is_dir()):
        # Version 2 may leave the truth out: a simulated session is rendered again from its seed.
        markers = meta.get("markers")
        if not isinstance(markers, list):
            raise ValueError(f"{meta_path}: markers: missing (expected a list of names)")
        if meta["version"] == 1 or (folder / "truth" / "frames.csv").exists():
            truth_frames = _read_table(folder / "truth" / "frames.csv",
                                       (*_TRUTH_FRAME_COLUMNS, *(f"visible_{m}" for m in markers)))
        truth_markers = _read_table(folder / "truth" / "markers.csv",
                                    ("t_s", *(f"{m}_{a}_mm" for m in markers for a in "xyz")))
    return Recording(folder, meta, cameras, frame_table, truth_frames, truth_markers)


def _read_table(path: Path, columns, text=("camera", "path", "readout")) -> pd.DataFrame:
    try:
        # pandas 3 parses decimals exactly (the shortest repr of a float reads back to it).
        table = pd.read_csv(path, keep_default_na=False,
                            na_values={c: [""] for c in columns if c not in text})
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV table ({exc})") from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: column {missing[0]!r} missing")
    numeric = [c for c in columns if c not in text]
    for column in numeric:
        if not len(table):
            table[column] = table[column].astype(float)  # no rows: nothing to check
        elif not pd.api.types.is_numeric_dtype(table[column]) or not np.all(np.isfinite(table[column])):
            raise ValueError(f"{path}: column {column!r}: expected finite numbers")
    return table
