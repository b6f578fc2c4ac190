"""Output files written whole or not at all (DESIGN: a reader never sees half a calibration)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_all(outputs) -> None:
    """Write (path, text) pairs all or none: each to a temporary file in its folder, then renamed
    in order (the last, the calibration itself, only once the others are in place).

    Parameters
    ----------
    outputs : sequence of (path, str)
        UTF-8 text per target file.

    Raises
    ------
    ValueError
        Naming the file that cannot be written. If a temporary file fails, no target is touched;
        if a rename fails, the targets renamed before it stay replaced.
    """
    temporary = []
    try:
        for path, text in outputs:
            try:
                path = Path(path)
                handle = tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.",
                                                     suffix=".tmp", delete=False, encoding="utf-8")
                with handle:
                    temporary.append(handle.name)
                    handle.write(text)
            except OSError as exc:
                raise ValueError(f"{path}: cannot write ({exc})") from None
        for (path, _), name in zip(outputs, list(temporary), strict=True):
            try:
                os.replace(name, path)
            except OSError as exc:
                raise ValueError(f"{path}: cannot write ({exc})") from None
            temporary.remove(name)
    finally:
        for name in temporary:
            try:
                os.remove(name)
            except OSError:
                pass
