"""Raw IMU files: the design's CSV ``t,ax,ay,az,gx,gy,gz,mx,my,mz`` (s, m/s^2, rad/s, uT) or an npz.

An npz holds ``gyr`` (N, 3) rad/s, ``acc`` (N, 3) m/s^2, ``mag`` (N, 3) uT and optionally
``t`` (N,) s, each of real numbers (integers or floats; not complex, bool, text or objects).
A NaN or infinite reading is data (a sample the filters skip); a non-finite time, or a file
without one finite reading, is refused.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

CSV_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz")


def read_imu_file(path) -> dict:
    """Read a raw IMU file.

    Returns
    -------
    dict with ``gyr``, ``acc``, ``mag`` (N, 3) float64 and ``t`` (N,) s or None.

    Raises
    ------
    ValueError
        Naming the file and what is wrong with it.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    if path.suffix.lower() == ".npz":
        arrays, t = _read_npz(path)
    else:
        arrays, t = _read_csv(path)
    n = len(arrays["gyr"])
    for key, value in arrays.items():
        if value.ndim != 2 or value.shape != (n, 3):
            raise ValueError(f"{path}: {key}: expected shape ({n}, 3), got {value.shape}")
    if t is not None and t.shape != (n,):
        raise ValueError(f"{path}: t: expected shape ({n},), got {t.shape}")
    if n == 0:
        raise ValueError(f"{path}: no samples")
    if t is not None and not np.all(np.isfinite(t)):
        first = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValueError(f"{path}: t: sample {first} has no finite time ({t[first]})")
    if not any(np.isfinite(value).any() for value in arrays.values()):
        raise ValueError(f"{path}: no finite reading (every gyr, acc and mag value is NaN or infinite)")
    return {**arrays, "t": t}


def _read_npz(path: Path):
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ValueError(f"{path}: not a readable npz ({exc})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not an npz archive (a single array; expected gyr, acc, mag)")
    with data:
        missing = [key for key in ("gyr", "acc", "mag") if key not in data]
        if missing:
            raise ValueError(f"{path}: missing array {', '.join(map(repr, missing))} (expected gyr, acc, "
                             "mag)")
        arrays = {key: _real_array(data, key, path) for key in ("gyr", "acc", "mag")}
        t = _real_array(data, "t", path) if "t" in data else None
    for key, value in arrays.items():
        if value.ndim == 0:
            raise ValueError(f"{path}: {key}: expected shape (N, 3), got a scalar")
    if t is not None and t.ndim == 0:
        raise ValueError(f"{path}: t: expected shape (N,), got a scalar")
    return arrays, t


def _real_array(data, key: str, path: Path) -> np.ndarray:
    """One array of the archive as float64; a ValueError naming the file and the array."""
    try:
        value = data[key]
    except (OSError, ValueError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        # allow_pickle=False: an object array is refused here, as is a corrupt member.
        raise ValueError(f"{path}: {key}: not a readable array ({exc})") from None
    if value.dtype.kind not in "iuf":
        kinds = {"c": "complex numbers", "b": "booleans", "U": "text", "S": "bytes", "O": "objects",
                 "V": "records", "M": "dates", "m": "time spans"}
        raise ValueError(f"{path}: {key}: expected real numbers, got {kinds.get(value.dtype.kind, 'data')} "
                         f"(dtype {value.dtype})")
    return value.astype(float)


def _read_csv(path: Path):
    rows = []
    try:
        with path.open() as handle:
            header = [c.strip() for c in handle.readline().strip().split(",")]
            if tuple(header) != CSV_COLUMNS:
                raise ValueError(f"{path}: header: expected {','.join(CSV_COLUMNS)}, "
                                 f"got {','.join(header)}")
            for number, line in enumerate(handle, start=2):
                if not line.strip():
                    continue
                fields = line.strip().split(",")
                if len(fields) != len(CSV_COLUMNS):
                    raise ValueError(f"{path}: line {number}: expected {len(CSV_COLUMNS)} columns, "
                                     f"got {len(fields)}")
                row = []
                for name, field in zip(CSV_COLUMNS, fields, strict=True):
                    try:
                        row.append(float(field))
                    except ValueError:
                        raise ValueError(f"{path}: line {number}: {name}: not a number: "
                                         f"{field.strip()!r}") from None
                rows.append(row)
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read ({exc})") from None
    if not rows:
        raise ValueError(f"{path}: no samples")
    table = np.array(rows, float)
    t = table[:, 0]
    return {"acc": table[:, 1:4], "gyr": table[:, 4:7], "mag": table[:, 7:10]}, t


def sample_intervals(t, rate_hz: float, count: int) -> np.ndarray:
    """The time step before each sample, s, for a filter's ``dt``.

    Parameters
    ----------
    t : ndarray of shape (N,), s, or None
        The samples' times, as :func:`read_imu_file` returns them (None: the file has none).
    rate_hz : float
        The nominal sample rate: every step of a file without times, and the first step
        of one with times (before the first sample there is no difference to take).
    count : int
        N, the number of samples (used when ``t`` is None).

    Returns
    -------
    ndarray of shape (N,), s
    """
    nominal = 1.0 / rate_hz
    if t is None:
        return np.full(count, nominal)
    return np.diff(t, prepend=t[0] - nominal)


def write_imu_csv(path, t, acc, gyr, mag) -> None:
    """Write samples in the design's CSV format (t s, acc m/s^2, gyr rad/s, mag uT)."""
    from ..outputs import open_output

    table = np.column_stack([t, acc, gyr, mag])
    with open_output(path, what="raw IMU file") as handle:
        np.savetxt(handle, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.9g")
