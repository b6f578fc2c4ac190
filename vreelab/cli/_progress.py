"""The one progress display of the long commands, on stderr (stdout keeps the summary or the JSON)."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    """A ``progress(done, total)`` callback that shows how far a long command is.

    On a terminal one line is rewritten in place (carriage return); elsewhere (a log file, a
    pipe, a test's captured stderr) a line is written each time another tenth is complete,
    so at most eleven lines per run.

    Parameters
    ----------
    label : str
        What is running, e.g. ``"sim climber"``.
    unit : str
        What is counted, e.g. ``"frames"``.
    stream : file, optional
        Default: ``sys.stderr`` at construction.

    Use as a context manager so that a line left open on a terminal is closed when the
    command stops early.
    """

    def __init__(self, label: str, unit: str = "", stream=None):
        self.label = label
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self._tenths = 0  # tenths already written (non-terminal)
        self._open = False  # a terminal line without its newline

    def __call__(self, done: int, total: int) -> None:
        if total <= 0:
            return
        done = min(max(int(done), 0), int(total))
        percent = 100 * done // total
        line = f"{self.label}: {percent:3d} % ({done}/{total}{' ' + self.unit if self.unit else ''})"
        if self.tty:
            self.stream.write("\r" + line)
            self._open = done < total
            if not self._open:
                self.stream.write("\n")
        else:
            tenths = 10 * done // total
            if tenths <= self._tenths:
                return
            self._tenths = tenths
            self.stream.write(line + "\n")
        self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


def wait_with_progress(seconds: float, progress, step_s: float = 1.0) -> None:
    """Sleep ``seconds``, reporting the elapsed whole steps through ``progress(done, total)``."""
    total = max(1, math.ceil(seconds / step_s))
    start = time.monotonic()
    for done in range(1, total + 1):
        time.sleep(max(0.0, min(done * step_s, seconds) - (time.monotonic() - start)))
        progress(done, total)
