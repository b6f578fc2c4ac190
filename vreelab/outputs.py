"""Every file the toolkit writes, written whole or not at all (``docs/files.md``).

One output layer for the library and the command line:

- :func:`check_output` checks, before any work, that a path can take a regular file (a folder
  that exists and takes new files; not a folder, device or pipe itself; not one of the inputs)
  and returns the path written, a symbolic link's target (a link is followed, not replaced).
- :func:`write_file` and :func:`open_output` write to a temporary file in the target's folder,
  flush it to the disk (fsync) and rename it over the target only when it is complete, so the
  old file survives any failure (a full disk, a file-size limit, Ctrl-C). The new file gets the
  old file's permissions, or for a new file what the user's umask allows.
- :func:`write_files` writes several files all or none: every path is checked and every
  temporary file written before the first rename.
- :func:`prepare_folder` makes an output folder (a recording): an existing non-empty one is
  refused unless forced, and forced only over what the toolkit wrote.

Temporary files not yet renamed are listed in :data:`PENDING`, so that a process stopped from
outside (Ctrl-C inside a long native call) removes them before it exits
(:func:`remove_pending`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
import threading
from pathlib import Path

#: Temporary files written but not yet renamed over their targets.
PENDING: set[str] = set()
_lock = threading.Lock()


def check_output(path, inputs=(), what: str = "output") -> Path:
    """Check that ``path`` can be written as a regular file, before any work is done.

    Parameters
    ----------
    path : str or Path
    inputs : sequence of paths
        Files the same run reads: an output that is one of them is refused (it would be
        overwritten before, or while, it is read).
    what : str
        What the file is, for the messages (e.g. ``"camera file"``).

    Returns
    -------
    Path
        The file that will be written: ``path``, or a symbolic link's final target.

    Raises
    ------
    ValueError
        One line naming ``path`` and the reason.
    """
    path = Path(path)
    if not str(path) or path.name in ("", ".", ".."):
        raise ValueError(f"{path}: not a file name for the {what}")
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        info = os.stat(target)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise ValueError(f"{path}: cannot write the {what} ({exc.strerror or exc})") from None
    if info is not None and stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{path}: is a folder; give a file name for the {what}")
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{path}: not a regular file (a device, pipe or socket); the {what} is "
                         "written to regular files only")
    folder = target.parent
    if not folder.is_dir():
        raise ValueError(f"{path}: the folder {folder} does not exist")
    for item in inputs:
        if item is not None and _same_file(target, Path(item)):
            raise ValueError(f"{path}: is also an input ({item}); write the {what} to another file")
    # The one reliable test that the folder takes a new file (permissions, a read-only or
    # pseudo file system such as /proc): make one and remove it.
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise ValueError(f"{path}: cannot write the {what}: the folder {folder} takes no new file "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.remove(probe)
    return target


def check_outputs(paths, inputs=(), what: str = "output") -> list[Path]:
    """:func:`check_output` for several outputs of one run, which must be different files."""
    targets = []
    for path in paths:
        target = check_output(path, inputs, what)
        for earlier, checked in zip(paths, targets, strict=False):
            if _same_file(target, checked):
                raise ValueError(f"{path}: the same file as {earlier}; give each output its own file")
        targets.append(target)
    return targets


@contextlib.contextmanager
def open_output(path, mode: str = "w", what: str = "output", **kwargs):
    """A file object for writing ``path`` whole or not at all.

    Everything is written to a temporary file in the target's folder; when the block ends
    normally the file is flushed to the disk and renamed over the target. If the block raises
    (or the process is stopped), the temporary file is removed and the old file stays.

    Parameters
    ----------
    mode : "w" (text, UTF-8 unless ``encoding`` is given) or "wb"
    kwargs
        Passed to :func:`open` (``newline``, ``encoding``).

    Raises
    ------
    ValueError
        Naming ``path`` when it cannot be written.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: expected 'w' or 'wb', got {mode!r}")
    target = check_output(path, what=what)
    if mode == "w":
        kwargs.setdefault("encoding", "utf-8")
    name = None
    try:
        fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        with _lock:
            PENDING.add(name)
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(name, _mode_for(target))
        os.replace(name, target)
        with _lock:
            PENDING.discard(name)
        name = None
        _sync_folder(target.parent)
    except OSError as exc:
        raise ValueError(f"{path}: cannot write the {what} ({exc.strerror or exc})") from None
    finally:
        if name is not None:
            _remove(name)


def write_file(path, data: str | bytes, what: str = "output") -> None:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` whole or not at all."""
    with open_output(path, "wb" if isinstance(data, bytes) else "w", what=what) as handle:
        handle.write(data)


def write_files(outputs, inputs=(), what: str = "output") -> None:
    """Write several files all or none.

    Parameters
    ----------
    outputs : sequence of (path, str or bytes)
        Renamed in this order once every temporary file is complete, so put the file that a
        reader takes as the sign of a finished run (the calibration itself) last.
    inputs : sequence of paths
        Files the run read (refused as outputs).

    Raises
    ------
    ValueError
        Naming the file. If a path is refused or a temporary file fails, no target is touched.
    """
    outputs = list(outputs)
    targets = check_outputs([path for path, _ in outputs], inputs, what)
    written = []
    try:
        for (path, data), target in zip(outputs, targets, strict=True):
            try:
                fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
                with _lock:
                    PENDING.add(name)
                written.append(name)
                with os.fdopen(fd, "wb") as handle:
                    handle.write(data.encode("utf-8") if isinstance(data, str) else data)
                    handle.flush()
                    os.fsync(handle.fileno())
                os.chmod(name, _mode_for(target))
            except OSError as exc:
                raise ValueError(f"{path}: cannot write the {what} ({exc.strerror or exc})") from None
        for (path, _), target, name in zip(outputs, targets, list(written), strict=True):
            try:
                os.replace(name, target)
            except OSError as exc:
                raise ValueError(f"{path}: cannot write the {what} ({exc.strerror or exc})") from None
            written.remove(name)
            with _lock:
                PENDING.discard(name)
        for folder in {target.parent for target in targets}:
            _sync_folder(folder)
    finally:
        for name in written:
            _remove(name)


def prepare_folder(folder, force: bool = False, owned=None, what: str = "output folder") -> Path:
    """Make an output folder for a run; refuse to write into one that holds files.

    Parameters
    ----------
    folder : str or Path
        Created (with its parents) if missing.
    force : bool
        Empty a non-empty folder first, but only one that holds what the toolkit writes there:
        a recording (``recording.json``) or nothing but the names in ``owned``.
    owned : callable, optional
        ``owned(folder) -> bool``: whether the folder holds only what this command writes.

    Raises
    ------
    ValueError
        Naming the folder: not a folder, not empty (and not forced), or forced over files
        the toolkit did not write.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder}: not a folder; give a folder for the {what}")
    if folder.is_dir():
        entries = sorted(p.name for p in folder.iterdir())
        if entries and not force:
            raise ValueError(f"{folder}: not empty ({len(entries)} "
                             f"{'entry' if len(entries) == 1 else 'entries'}, e.g. {entries[0]}); give "
                             f"another folder for the {what}, or --force to replace what is there")
        if entries:
            if not (folder / "recording.json").is_file() and not (owned is not None and owned(folder)):
                raise ValueError(f"{folder}: holds files the toolkit did not write there (e.g. "
                                 f"{entries[0]}); --force replaces only a recording or an earlier "
                                 f"output of the same command")
            for entry in folder.iterdir():
                try:
                    if entry.is_dir() and not entry.is_symlink():
                        shutil.rmtree(entry)
                    else:
                        entry.unlink()
                except OSError as exc:
                    raise ValueError(f"{entry}: cannot remove ({exc.strerror or exc})") from None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe.", suffix=".tmp")
    except OSError as exc:
        raise ValueError(f"{folder}: cannot write the {what} ({exc.strerror or exc})") from None
    os.close(fd)
    os.remove(probe)
    return folder


def remove_pending() -> None:
    """Remove every temporary file not yet renamed (a process stopped from outside)."""
    with _lock:
        names = list(PENDING)
        PENDING.clear()
    for name in names:
        _remove(name)


# --- helpers -------------------------------------------------------------------------------------

def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _mode_for(target: Path) -> int:
    """The old file's permission bits, or what the umask leaves of rw for everyone."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        with _lock:
            umask = os.umask(0o022)
            os.umask(umask)
        return 0o666 & ~umask


def _sync_folder(folder: Path) -> None:
    """Flush a rename to the disk (the folder's entry); best effort where a folder cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove(name: str) -> None:
    with _lock:
        PENDING.discard(name)
    try:
        os.remove(name)
    except OSError:
        pass
