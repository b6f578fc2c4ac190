"""Transmitters: one UDP stream each, numbered and stamped with the measurement time
(thesis 5.2.1 "Data Transmission", 5.3).

The thesis streams every tracked quantity to the game engine on its own UDP port. A
:class:`Transmitter` numbers its messages (``seq``) and stamps them with the time the
measurement was taken, in microseconds of ``CLOCK_MONOTONIC`` (:func:`now_us`), the clock
the design names for ``t_us`` on a PC; the receiver stamps arrivals with the same clock, so
latency on one host is measured against the sender's own clock.
"""

from __future__ import annotations

import socket
import time
from collections import Counter

from .protocol import MESSAGE_TYPES, PORTS, SEQ_MODULUS, encode, port_of

#: The address a receiver binds and a transmitter sends to unless asked otherwise (only this
#: host can send to it).
DEFAULT_BIND = "127.0.0.1"


def now_us() -> int:
    """Microseconds of the monotonic clock (``CLOCK_MONOTONIC`` on Linux)."""
    return time.monotonic_ns() // 1000


class Transmitter:
    """One stream to a receiver: numbers and timestamps its messages.

    Parameters
    ----------
    stream : str
        A stream name of :data:`vreelab.net.PORTS` (``"pos/left_hand"``); fixes the port
        and the message type.
    host : str
        The receiver's address.
    port : int, optional
        Override the stream's port (e.g. to send through a :class:`~vreelab.net.Relay`).
    decimals : int, optional
        Round every number to this many decimals (a sensor's resolution); default exact,
        where a message of many long numbers may not fit a datagram (then it is skipped).

    Every call of :meth:`send` takes the next sequence number, also when the message cannot
    be sent (a non-finite value, a socket error): the receiver then sees the gap, and
    ``skipped`` counts why.
    """

    def __init__(self, stream: str, host: str = DEFAULT_BIND, port: int | None = None, sock=None,
                 decimals: int | None = None):
        self.stream = stream
        self.decimals = decimals
        self.port = port_of(stream) if port is None else int(port)
        self.message_type = MESSAGE_TYPES[PORTS[port_of(stream)][1]]
        self.address = (host, self.port)
        self.seq = 0
        self.sent = 0
        #: The bytes of the last message sent (None before the first): what a recorder keeps.
        self.last_datagram: bytes | None = None
        self.skipped = Counter()
        self._own_socket = sock is None
        self._sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, t_us: int | None = None, **fields) -> int | None:
        """Send one message with the next sequence number; returns it, or None if skipped.

        ``fields`` are the message's fields without ``seq`` and ``t_us`` (``xyz=..., flag="M"``
        for ``Pos``); ``t_us`` defaults to now (:func:`now_us`).
        """
        seq = self.seq
        self.seq = (self.seq + 1) % SEQ_MODULUS
        try:
            message = self.message_type(seq=seq, t_us=now_us() if t_us is None else int(t_us), **fields)
            data = encode(message, self.decimals)
        except (TypeError, ValueError) as error:
            self.skipped[f"invalid: {str(error).split(':')[0]}"] += 1
            return None
        try:
            self._sock.sendto(data, self.address)
        except OSError as error:
            self.skipped[f"socket: {error.strerror or error}"] += 1
            return None
        self.sent += 1
        self.last_datagram = data
        return seq

    def close(self):
        if self._own_socket:
            self._sock.close()
