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

RECORDING_VERSION = 1
_FRAME_COLUMNS = ("camera", "index", "timestamp_s", "path")
_TRUTH_FRAME_COLUMNS = ("camera", "index", "exposure_start_s", "line_time_s", "readout",
                        "exposure_s", "delivered")


class RecordingWriter:
    """Writes a recording folder frame by frame.

    Parameters
    ----------
    folder : path
        Created if missing; an existing recording in it is overwritten.
    cameras : sequence of Camera
    meta : dict
        Extra fields of ``recording.json`` (``source`` at least).
    """

    def __init__(self, folder, cameras, meta: dict):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.names = {c.name for c in cameras}
        save_cameras(self.folder / "cameras.json", cameras)
        self.meta = {"version": RECORDING_VERSION, **meta}
        (self.folder / "recording.json").write_text(json.dumps(self.meta, indent=1) + "\n")
        self._file = open(self.folder / "frames.csv", "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(_FRAME_COLUMNS)
        self.count = 0

    def add(self, frame: Frame) -> None:
        """Write one frame's image and its row in ``frames.csv``."""
        if frame.camera not in self.names:
            raise ValueError(f"frame: camera {frame.camera!r} is not in the recording's camera file")
        relative = Path(frame.camera) / f"{frame.index:06d}.png"
        (self.folder / frame.camera).mkdir(exist_ok=True)
        if not cv2.imwrite(str(self.folder / relative), frame.image):
            raise ValueError(f"{self.folder / relative}: could not write the image")
        self._csv.writerow([frame.camera, frame.index, repr(float(frame.timestamp_s)),
                            relative.as_posix()])
        self.count += 1

    def close(self) -> None:
        self._file.close()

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

    def frames(self, errors: list | None = None) -> Iterator[Frame]:
        """The frames in recorded order, each image read when reached.

        Parameters
        ----------
        errors : list, optional
            If given, a frame whose image cannot be read is skipped and its message appended
            here (the other frames go on); otherwise the ValueError is raised.
        """
        for row in self.frame_table.itertuples(index=False):
            path = self.folder / row.path
            try:
                image = read_image(path)
            except ValueError as exc:
                if errors is None:
                    raise
                errors.append(str(exc))
                continue
            yield Frame(row.camera, int(row.index), float(row.timestamp_s), image)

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
    if not isinstance(meta, dict) or meta.get("version") != RECORDING_VERSION:
        raise ValueError(f"{meta_path}: version: expected {RECORDING_VERSION}, "
                         f"got {meta.get('version') if isinstance(meta, dict) else meta!r}")
    if meta.get("source") not in ("sim", "cameras"):
        raise ValueError(f"{meta_path}: source: expected 'sim' or 'cameras', got {meta.get('source')!r}")
    cameras = load_cameras(folder / "cameras.json")
    names = {c.name for c in cameras}
    frame_table = _read_table(folder / "frames.csv", _FRAME_COLUMNS)
    unknown = sorted(set(frame_table["camera"]) - names)
    if unknown:
        raise ValueError(f"{folder / 'frames.csv'}: camera: {unknown} not in cameras.json")
    truth_frames = truth_markers = None
    if meta["source"] == "sim":
        markers = meta.get("markers")
        if not isinstance(markers, list):
            raise ValueError(f"{meta_path}: markers: missing (expected a list of names)")
        truth_frames = _read_table(folder / "truth" / "frames.csv",
                                   (*_TRUTH_FRAME_COLUMNS, *(f"visible_{m}" for m in markers)))
        truth_markers = _read_table(folder / "truth" / "markers.csv",
                                    ("t_s", *(f"{m}_{a}_mm" for m in markers for a in "xyz")))
    return Recording(folder, meta, cameras, frame_table, truth_frames, truth_markers)


def _read_table(path: Path, columns) -> pd.DataFrame:
    try:
        table = pd.read_csv(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV table ({exc})") from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: column {missing[0]!r} missing")
    numeric = [c for c in columns if c not in ("camera", "path", "readout")]
    for column in numeric:
        if not pd.api.types.is_numeric_dtype(table[column]) or not np.all(np.isfinite(table[column])):
            raise ValueError(f"{path}: column {column!r}: expected finite numbers")
    return table
