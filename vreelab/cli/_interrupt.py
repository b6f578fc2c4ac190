"""Ctrl-C: every command stops within a second, in one line, with exit code 130.

Python turns SIGINT into ``KeyboardInterrupt`` only between bytecodes, so a command inside a
long native call (OpenCV's calibration runs for tens of seconds) would not see it until the call
returns. :func:`install` adds a watcher thread: the signal also wakes it (``signal.set_wakeup_fd``,
written by the interpreter's C handler even while the main thread is busy), and if the main
thread has not taken the ``KeyboardInterrupt`` within :data:`GRACE_S`, the watcher removes the
temporary files not yet renamed (:func:`vreelab.outputs.remove_pending`; finished outputs are
whole, unfinished ones absent) and ends the process. A second Ctrl-C ends it at once the same way.
"""

from __future__ import annotations

import os
import signal
import socket
import threading

from ._common import EXIT_STOPPED

#: How long the main thread has to take the interrupt before the process is ended from outside, s.
GRACE_S = 0.5

_state = {"installed": False, "taken": threading.Event()}


def install() -> None:
    """Route SIGINT through the guard (main thread only; a second call does nothing)."""
    if _state["installed"] or threading.current_thread() is not threading.main_thread():
        return
    reader, writer = socket.socketpair()
    reader.setblocking(True)
    writer.setblocking(False)
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    signal.signal(signal.SIGINT, _handler)
    _state.update(installed=True, sockets=(reader, writer))
    threading.Thread(target=_watch, args=(reader,), name="vreelab-interrupt", daemon=True).start()


def _handler(signum, frame):
    """The main thread's part: the first Ctrl-C is a ``KeyboardInterrupt``, the second ends at once."""
    if _state["taken"].is_set():
        _end()
    _state["taken"].set()
    raise KeyboardInterrupt


def _watch(reader) -> None:
    seen = 0
    while True:
        try:
            data = reader.recv(64)
        except OSError:
            return
        if not data:
            return
        seen += data.count(signal.SIGINT)
        if seen > 1 or (seen == 1 and not _state["taken"].wait(GRACE_S)):
            _end()


def _end() -> None:
    """Remove unfinished outputs and end the process with :data:`EXIT_STOPPED`."""
    from ..outputs import remove_pending

    remove_pending()
    try:
        os.write(2, b"\nvreelab: stopped\n")
    finally:
        os._exit(EXIT_STOPPED)
