"""A lossy link: a seeded UDP relay that drops, delays, jitters and reorders datagrams
(thesis 6.3.2, 6.4.2).

The thesis measured its packet loss over WiFi; :class:`Relay` with a :class:`LinkModel` is
the stand-in for a WiFi link where the kernel has no ``netem``, and logs what it did
(:class:`RelayLog`) so that a receiver's counts can be checked against it.
"""

from __future__ import annotations

import heapq
import math
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .protocol import SEQ_MODULUS
from .receiver import RECEIVE_BUFFER_BYTES, TURN_BUDGET, SequenceCounter
from .transmitter import DEFAULT_BIND, now_us


@dataclass(frozen=True)
class LinkModel:
    """What the :class:`Relay` does to each datagram, independently and seeded.

    Dropped with probability ``loss``; otherwise delayed by ``delay_s`` plus the absolute value
    of a normal jitter of standard deviation ``jitter_s``; with probability ``reorder`` held an
    extra ``reorder_delay_s``, so that later datagrams overtake it. Datagrams leave in order of
    their release times. Defaults: 1 % loss, the thesis' 3.5 ms one way (half its 7 ms WiFi
    round trip, 6.3.2), 1 ms jitter, 1 % of datagrams held 40 ms (more than the 17 ms between
    two datagrams of a 60 Hz stream).
    """

    loss: float = 0.01
    delay_s: float = 0.0035
    jitter_s: float = 0.001
    reorder: float = 0.01
    reorder_delay_s: float = 0.04
    seed: int = 0

    def __post_init__(self):
        for name in ("loss", "reorder"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {value}")
        for name in ("delay_s", "jitter_s", "reorder_delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a time >= 0, got {value}")


@dataclass
class RelayLog:
    """What the relay did, per port: sequence numbers dropped, and forwarded in leaving order."""

    dropped: dict = field(default_factory=dict)
    forwarded: dict = field(default_factory=dict)
    unparsed: int = 0  # datagrams without a readable sequence number (forwarded as they are)

    def expected(self, port: int) -> dict:
        """What a receiver should count on ``port`` from this log: received, lost, reordered.

        Drops after the last forwarded datagram cannot be seen by a receiver and are not lost.
        """
        order = self.forwarded.get(port, [])
        counter = SequenceCounter()
        for seq in order:
            counter.add(seq)
        return {"received": counter.received, "lost": counter.lost, "reordered": counter.reordered,
                "dropped": len(self.dropped.get(port, []))}


class Relay:
    """A seeded UDP relay between senders and a receiver: listens on ``listen_ports`` and forwards
    each datagram to the same-index port of ``forward_ports`` on ``forward_host``, by a
    :class:`LinkModel`. Runs in a thread (:meth:`start`, :meth:`close`) or in the caller's
    (:meth:`run`); :attr:`log` records every decision."""

    def __init__(self, model: LinkModel, listen_ports, forward_ports, bind: str = DEFAULT_BIND,
                 forward_host: str = DEFAULT_BIND):
        self.model = model
        listen_ports, forward_ports = tuple(listen_ports), tuple(forward_ports)
        if len(listen_ports) != len(forward_ports):
            raise ValueError("forward_ports: expected one per listen port")
        self.routes = dict(zip(listen_ports, forward_ports, strict=True))
        self.forward_host = forward_host
        self.log = RelayLog()
        # One generator per port: each stream's fate does not depend on how the streams interleave.
        self._rng = dict(zip(listen_ports, (np.random.default_rng(s) for s in
                                            np.random.SeedSequence(model.seed).spawn(len(listen_ports))),
                             strict=True))
        self._selector = selectors.DefaultSelector()
        self._sockets = []
        try:
            for port in listen_ports:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sockets.append(sock)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
                sock.bind((bind, port))
                sock.setblocking(False)
                self._selector.register(sock, selectors.EVENT_READ, port)
        except OSError:
            for sock in self._sockets:
                sock.close()
            self._selector.close()
            raise
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._queue = []  # (release_us, order, forward port, data, seq)
        self._order = 0
        self._stop = threading.Event()
        self._thread = None

    def start(self) -> Relay:
        self._thread = threading.Thread(target=self.run, name="vreelab-relay", daemon=True)
        self._thread.start()
        return self

    def close(self, flush: bool = True):
        """Stop; with ``flush``, first take what waits in the sockets and send what is still
        held (each after its delay)."""
        if self._stop.is_set() and not self._sockets:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if flush:
            for sock in self._sockets:
                self._read(sock, self._selector.get_key(sock).data, budget=None)
            while self._queue:
                self._release(wait=True)
        for sock in self._sockets:
            sock.close()
        self._sockets = []
        self._out.close()
        self._selector.close()

    def run(self, seconds: float | None = None):
        end = None if seconds is None else time.monotonic() + seconds
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            timeout = 0.05
            if self._queue:
                timeout = max(0.0, min(timeout, (self._queue[0][0] - now_us()) * 1e-6))
            for key, _ in self._selector.select(timeout=timeout):
                self._read(key.fileobj, key.data, TURN_BUDGET)
            while self._queue and self._queue[0][0] <= now_us():
                self._release()

    def _read(self, sock, port: int, budget: int | None):
        count = 0
        while budget is None or count < budget:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. a queued ICMP error: the next read goes on
            self._accept(port, data)
            count += 1

    def _accept(self, port: int, data: bytes):
        model = self.model
        forward = self.routes[port]
        seq = _peek_seq(data)
        if seq is None:
            self.log.unparsed += 1
        rng = self._rng[port]
        drop, jitter, hold = rng.random(), rng.normal(), rng.random()
        if drop < model.loss:
            self.log.dropped.setdefault(forward, []).append(seq)
            return
        delay = model.delay_s + abs(jitter) * model.jitter_s + (model.reorder_delay_s if hold < model.reorder
                                                                 else 0.0)
        heapq.heappush(self._queue, (now_us() + int(delay * 1e6), self._order, forward, data, seq))
        self._order += 1

    def _release(self, wait: bool = False):
        release_us, _, forward, data, seq = heapq.heappop(self._queue)
        if wait and release_us > now_us():
            time.sleep((release_us - now_us()) * 1e-6)
        try:
            self._out.sendto(data, (self.forward_host, forward))
        except OSError:
            self.log.dropped.setdefault(forward, []).append(seq)
            return
        if seq is not None:
            self.log.forwarded.setdefault(forward, []).append(seq)


def _peek_seq(data: bytes) -> int | None:
    """The sequence number of a datagram, without decoding the rest; None if unreadable."""
    _, colon, rest = data.partition(b":")
    text = rest.split(b",", 1)[0]
    if colon and text.isdigit() and len(text) <= 10:
        value = int(text)
        return value if value < SEQ_MODULUS else None
    return None
