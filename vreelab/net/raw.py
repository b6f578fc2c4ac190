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
    """
    rows, lock = [], threading.Lock()

    def collect(_port, message, _arrival_us):
        with lock:
            rows.append((message.t_us * 1e-6, *message.acc, *message.gyr, *message.mag))

    receiver = Receiver(bind=host, ports=[STREAM_PORTS["raw"]], base_port=port, on_message=collect)
    if receiver.errors:
        receiver.close()
        raise OSError("; ".join(receiver.errors.values()))
    with receiver:
        wait(seconds)
    with lock:
        table = np.array(rows, float).reshape(-1, 10)
    return table[np.argsort(table[:, 0], kind="stable")], receiver.summary()["ports"][str(port)]
