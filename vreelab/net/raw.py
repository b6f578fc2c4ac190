"""The tracker's ``Raw:`` stream collected for magnetometer calibration (thesis 5.1.2).

Tracker ID 0 sends its uncalibrated samples on the protocol's port 2000 while it is turned
through every orientation; :func:`collect_raw` receives them for a while and returns them as
one table in the column order of the raw IMU file (``t,ax,ay,az,gx,gy,gz,mx,my,mz``).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from .protocol import STREAM_PORTS
from .receiver import Receiver


class CollectionStopped(KeyboardInterrupt):
    """Ctrl-C while :func:`collect_raw` listened: what was received until then is kept.

    Attributes
    ----------
    table : ndarray of shape (N, 10)
        The samples received, as :func:`collect_raw` returns them.
    stream : dict
        The port's receive statistics.
    seconds : float
        How long it listened, s.
    """

    def __init__(self, table, stream, seconds):
        super().__init__(f"stopped after {seconds:.1f} s with {len(table)} samples")
        self.table = table
        self.stream = stream
        self.seconds = seconds


def collect_raw(host: str, port: int, seconds: float, wait=time.sleep) -> tuple[np.ndarray, dict]:
    """The ``Raw:`` samples received on ``host:port`` during ``seconds``.

    Parameters
    ----------
    host : str
        Address to bind.
    port : int
        Where the ``Raw:`` stream (the protocol's port 2000) is bound.
    seconds : float
        How long to listen, s.
    wait : callable, optional
        ``wait(seconds)`` returns when the listening time is over (default: :func:`time.sleep`;
        a command passes one that shows its progress).

    Returns
    -------
    table : ndarray of shape (N, 10)
        ``t`` (s, the tracker's clock), ``acc`` (m/s^2), ``gyr`` (rad/s), ``mag`` (uT), in the
        order of the samples' times (stable: equal times keep their arrival order).
    stream : dict
        The port's receive statistics (:meth:`Receiver.summary`'s entry for ``port``).

    Raises
    ------
    OSError
        When the port cannot be bound (the receiver's reason).
    CollectionStopped
        On Ctrl-C (a ``KeyboardInterrupt``), holding what was received until then.
    """
    rows, lock = [], threading.Lock()

    def collect(_port, message, _arrival_us):
        with lock:
            rows.append((message.t_us * 1e-6, *message.acc, *message.gyr, *message.mag))

    receiver = Receiver(bind=host, ports=[STREAM_PORTS["raw"]], base_port=port, on_message=collect)
    if receiver.errors:
        receiver.close()
        raise OSError("; ".join(receiver.errors.values()))
    start = time.monotonic()
    try:
        with receiver:
            wait(seconds)
    except KeyboardInterrupt:
        raise CollectionStopped(*_table(rows, lock, receiver, port), time.monotonic() - start) from None
    return _table(rows, lock, receiver, port)


def _table(rows, lock, receiver, port):
    with lock:
        table = np.array(rows, float).reshape(-1, 10)
    return table[np.argsort(table[:, 0], kind="stable")], receiver.summary()["ports"][str(port)]
