"""UDP transmitters, the game-engine receiver, its loss and latency statistics, and a lossy link
(thesis 5.2.1 "Data Transmission", 5.3, 6.3.2, 6.4.2).

The thesis streams every tracked quantity to Unity on its own UDP port and receives the ten
streams with one thread each; it measured 0 of 36,000 packets lost over WiFi (6.4.2) and a WiFi
round trip of about 7 ms (6.3.2). Here:

* :class:`Transmitter`: one stream; numbers its messages (``seq``) and stamps them with the
  measurement time;
* :class:`Receiver`: all ports at once in one thread (a selector; each ready port gets a bounded
  number of datagrams per turn, so a flood on one port cannot starve the others); keeps each
  stream's newest message (a latest-value store, so a slow consumer never builds a queue) and
  calls an optional callback; counts per port what arrived, what was lost, duplicated,
  reordered or malformed (by reason), the rate, the latency from the message's timestamp and
  the inter-arrival jitter. It decodes ASCII and nothing else;
* :class:`Relay` with a :class:`LinkModel`: a seeded UDP relay that drops, delays, jitters and
  reorders datagrams and logs what it did, the stand-in for a WiFi link where the kernel has no
  ``netem``.

Times are microseconds of ``CLOCK_MONOTONIC`` (:func:`now_us`), the clock the design names for
``t_us`` on a PC, so latency on one host is measured against the sender's own clock.
"""

from __future__ import annotations

import copy
import heapq
import ipaddress
import math
import random
import selectors
import socket
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from .protocol import (
    MAX_DATAGRAM_BYTES,
    MESSAGE_TYPES,
    PORTS,
    REASONS,
    SEQ_MODULUS,
    ProtocolError,
    decode,
    encode,
    port_of,
)

#: The receiver's ports (design: 2000-2014).
DEFAULT_PORTS = tuple(sorted(PORTS))
#: The receiver binds here unless asked otherwise (only this host can send to it).
DEFAULT_BIND = "127.0.0.1"
#: Datagrams read from one port per turn of the receive loop.
TURN_BUDGET = 64
#: Kernel receive buffer asked for per port, bytes (bursts of a few hundred datagrams).
RECEIVE_BUFFER_BYTES = 1 << 20
#: Datagrams a late one may be behind the newest (RFC 3550 A.1's MAX_MISORDER; 1.7 s at
#: 60 Hz); further back is a restarted sender or a stray (see :class:`SequenceCounter`).
MAX_MISORDER = 100
#: Datagrams lost in a row before a jump ahead waits for confirmation (RFC 3550 A.1's MAX_DROPOUT).
MAX_DROPOUT = 3000
#: Latencies kept per port for the percentiles (the newest ones).
LATENCY_SAMPLES = 200_000


def now_us() -> int:
    """Microseconds of the monotonic clock (``CLOCK_MONOTONIC`` on Linux)."""
    return time.monotonic_ns() // 1000


def find_free_base(count: int = 15, low: int = 20000, high: int = 60000) -> int:
    """A base port with ``count`` consecutive free UDP ports on 127.0.0.1 (probed by binding)."""
    rng = random.Random()
    for _ in range(100):
        base = rng.randrange(low, high - count)
        probes = []
        try:
            for offset in range(count):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                probes.append(sock)
                sock.bind(("127.0.0.1", base + offset))
        except OSError:
            continue
        finally:
            for sock in probes:
                sock.close()
        return base
    raise RuntimeError(f"no {count} consecutive free UDP ports between {low} and {high}")


# --- sequence accounting -------------------------------------------------------------------------

class SequenceCounter:
    """Received, lost, duplicated and reordered datagrams of one stream from its sequence numbers.

    Sequence numbers are unsigned 32-bit and wrap; they are unwrapped against the newest one
    seen (serial-number arithmetic). A datagram at most ``MAX_MISORDER`` behind the newest is
    *reordered* (late) unless it was seen before (*duplicated*); *lost* is the number of
    sequence numbers between the first and the newest that never arrived, so a late datagram
    fills its gap instead of counting as lost. Losses after the last datagram received cannot
    be seen.

    A jump back by more than ``MAX_MISORDER`` or ahead by more than ``MAX_DROPOUT`` is held
    until the next datagram (as RFC 3550 A.1 does): if that one follows it (at most
    ``MAX_MISORDER`` ahead of it), a backward jump is a sender that restarted (a new segment,
    ``restarts``; the old segment's losses are kept) and a forward jump a long outage (its gap
    is lost); otherwise the held datagram was a stray from long ago and counts as ``stale``. A
    sender that restarts within ``MAX_MISORDER`` datagrams looks like duplicates.
    """

    def __init__(self):
        self.received = 0  # unique datagrams, all segments
        self.duplicated = 0
        self.reordered = 0
        self.restarts = 0
        self.stale = 0
        self._lost_before = 0  # lost in earlier segments
        self._segment_received = 0
        self._first = self._newest = None
        self._seen = set()  # unwrapped sequence numbers >= newest - MAX_MISORDER (at least)
        self._held = None  # a datagram after a large jump, waiting for the next

    def add(self, seq: int) -> str:
        """Count one sequence number; returns ``"new"``, ``"reordered"``, ``"duplicated"`` or
        ``"held"`` (after a large jump, decided by the next datagram)."""
        if isinstance(seq, bool) or not isinstance(seq, (int, np.integer)) or not 0 <= seq < SEQ_MODULUS:
            raise ValueError(f"seq: expected an unsigned 32-bit integer, got {seq!r}")
        seq = int(seq)
        if self._newest is None:
            self._start(seq)
            return "new"
        if self._held is not None:
            if seq == self._held:
                self.duplicated += 1
                return "duplicated"
            held, self._held = self._held, None
            if 0 < (seq - held) % SEQ_MODULUS <= MAX_MISORDER:  # the jump is confirmed
                if (held - self._newest) % SEQ_MODULUS < SEQ_MODULUS // 2:
                    self._advance(held)  # a long outage: its gap is lost
                else:
                    self._lost_before = self.lost
                    self.restarts += 1
                    self._start(held)
                self._advance(seq)
                return "new"
            self.stale += 1
        ahead = (seq - self._newest) % SEQ_MODULUS
        if ahead == 0:
            self.duplicated += 1
            return "duplicated"
        if ahead < SEQ_MODULUS // 2:
            if ahead > MAX_DROPOUT:
                self._held = seq
                return "held"
            self._advance(seq)
            return "new"
        behind = SEQ_MODULUS - ahead
        if behind > MAX_MISORDER:
            self._held = seq
            return "held"
        unwrapped = self._newest - behind
        if unwrapped in self._seen:
            self.duplicated += 1
            return "duplicated"
        self._count(unwrapped)
        self.reordered += 1
        self._first = min(self._first, unwrapped)
        return "reordered"

    def _start(self, seq):
        self._first = self._newest = seq
        self._seen = set()
        self._segment_received = 0
        self._count(seq)

    def _advance(self, seq):
        self._newest += (seq - self._newest) % SEQ_MODULUS
        self._seen.add(self._newest)
        self.received += 1
        self._segment_received += 1
        if len(self._seen) > 4 * MAX_MISORDER:
            floor = self._newest - MAX_MISORDER
            self._seen = {s for s in self._seen if s >= floor}

    def _count(self, unwrapped):
        self._seen.add(unwrapped)
        self.received += 1
        self._segment_received += 1

    @property
    def lost(self) -> int:
        """Sequence numbers never received between the first and the newest (all segments)."""
        if self._newest is None:
            return 0
        return self._lost_before + (self._newest - self._first + 1) - self._segment_received


class PortStatistics:
    """Everything the receiver counts on one port (see :meth:`summary`)."""

    def __init__(self, port: int, stream: str):
        self.port = port
        self.stream = stream
        self.sequence = SequenceCounter()
        self.malformed = Counter()
        self.first_arrival_us = self.last_arrival_us = None
        self.arrivals = 0  # datagrams decoded, duplicates included
        self.latency_us = deque(maxlen=LATENCY_SAMPLES)
        self.jitter_us = 0.0  # RFC 3550 6.4.1 inter-arrival jitter estimate
        self._transit = None

    def add(self, message, arrival_us: int) -> str:
        """Count a decoded message that arrived at ``arrival_us``; returns its sequence verdict."""
        verdict = self.sequence.add(message.seq)
        self.arrivals += 1
        if self.first_arrival_us is None:
            self.first_arrival_us = arrival_us
        self.last_arrival_us = arrival_us
        transit = arrival_us - message.t_us
        self.latency_us.append(transit)
        if verdict == "new":
            if self._transit is not None:
                # RFC 3550 6.4.1: J += (|D| - J) / 16 over in-order arrivals' transit differences.
                self.jitter_us += (abs(transit - self._transit) - self.jitter_us) / 16.0
            self._transit = transit
        return verdict

    def summary(self, latency_us=None) -> dict:
        """The design's per-port summary: received, lost, duplicated, reordered, malformed,
        rate_hz, latency_ms (p50, p90, p99, max), jitter_ms, restarts, stale.

        ``latency_us``: the latencies to summarise (default the stored ones; the receiver
        passes a copy taken under its lock, so the percentiles are computed outside it).
        """
        seq = self.sequence
        latency = np.asarray(self.latency_us if latency_us is None else latency_us, float) / 1000.0
        if self.arrivals > 1 and self.last_arrival_us > self.first_arrival_us:
            rate = (self.arrivals - 1) / ((self.last_arrival_us - self.first_arrival_us) * 1e-6)
        else:
            rate = 0.0
        percentiles = ({f"p{p}": float(np.percentile(latency, p)) for p in (50, 90, 99)}
                       | {"max": float(latency.max())}) if len(latency) else {}
        return {"stream": self.stream, "received": seq.received, "lost": seq.lost,
                "duplicated": seq.duplicated, "reordered": seq.reordered, "restarts": seq.restarts,
                "stale": seq.stale,
                "malformed": {"total": sum(self.malformed.values()), "by_reason": dict(self.malformed)},
                "rate_hz": rate, "latency_ms": percentiles, "jitter_ms": self.jitter_us / 1000.0}


# --- the receiver --------------------------------------------------------------------------------

class Receiver:
    """The game-engine stand-in: listens on every port at once and counts every stream.

    Parameters
    ----------
    bind : str
        Address to bind, default ``127.0.0.1`` (this host only); ``"0.0.0.0"`` listens on every
        interface and must be asked for.
    ports : iterable of int
        The design's ports to listen for (:data:`vreelab.protocol.PORTS`), default all of
        2000-2014.
    base_port : int
        Where port 2000 is bound; the others follow at the same offsets (default 2000: the
        design's ports; tests and a second receiver on one host use another).
    allow : iterable of str, optional
        Sender addresses accepted; datagrams from any other are counted as malformed with
        reason ``"sender"`` and dropped.
    on_message : callable, optional
        ``on_message(port, message, arrival_us)``, called in the receiver's thread for every
        new or late (not duplicated) message; its exceptions are counted in
        ``callback_errors``, never raised into the loop. It must return quickly: while it
        runs no port is read (the kernel buffers a few thousand datagrams, then drops); hand
        slow work to another thread, or read :meth:`latest` from there instead. A datagram
        after a large sequence jump is held until the next one confirms it
        (:class:`SequenceCounter`) and not passed on.

    A port that cannot be bound is reported in ``errors`` (port -> reason) and the others run.
    Use as a context manager, or :meth:`start` and :meth:`close`.
    """

    def __init__(self, bind: str = DEFAULT_BIND, ports=DEFAULT_PORTS, allow=None, on_message=None,
                 base_port: int = 2000):
        if not isinstance(bind, str) or not bind:
            raise ValueError(f"bind: expected an address such as 127.0.0.1 (0.0.0.0: every interface), "
                             f"got {bind!r}")
        self.bind = bind
        design = tuple(int(p) for p in ports)
        if not design:
            raise ValueError("ports: expected at least one port")
        for port in design:
            if port not in PORTS:
                raise ValueError(f"ports: {port} is not a port of the protocol ({min(PORTS)}-{max(PORTS)})")
        offset = int(base_port) - 2000
        if not (0 < min(design) + offset and max(design) + offset < 65536):
            raise ValueError(f"base_port: {base_port} puts the ports outside 1-65535")
        if allow is not None:
            if isinstance(allow, (str, bytes)):
                raise ValueError(f"allow: expected a list of addresses, got the string {allow!r}")
            allow = list(allow)
            for address in allow:
                try:
                    ipaddress.ip_address(address)
                except ValueError:
                    raise ValueError(f"allow: {address!r} is not an IP address (senders are matched by "
                                     f"address, not by name)") from None
        #: Bound port -> the design's port (its stream and message type).
        self.design_ports = {port + offset: port for port in design}
        self.ports = tuple(self.design_ports)
        self.allow = None if allow is None else frozenset(allow)
        self.on_message = on_message
        self.stats = {port: PortStatistics(port, PORTS[self.design_ports[port]][0]) for port in self.ports}
        self.errors = {}
        self.callback_errors = 0
        self._latest = {}
        self._lock = threading.Lock()
        self._selector = selectors.DefaultSelector()
        self._sockets = []
        self._thread = None
        self._stop = threading.Event()
        self._started_us = self._stopped_us = None
        self._closed = False
        #: Why the receive thread ended, if it ended on an error (None while it runs).
        self.failed = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        for port in self.ports:
            try:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
                    sock.bind((bind, port))
                except OSError:
                    sock.close()
                    raise
            except OSError as error:
                self.errors[port] = f"cannot bind {bind}:{port}: {error.strerror or error}"
                continue
            sock.setblocking(False)
            self._sockets.append(sock)
            self._selector.register(sock, selectors.EVENT_READ, port)

    @property
    def bound_ports(self) -> tuple:
        return tuple(p for p in self.ports if p not in self.errors)

    def start(self) -> Receiver:
        """Start the receive thread."""
        if self._closed:
            raise RuntimeError("receiver: closed; make a new one")
        if self._thread is None:
            self._started_us = now_us()
            self._thread = threading.Thread(target=self._run, name="vreelab-receiver", daemon=True)
            self._thread.start()
        return self

    def close(self) -> bool:
        """Stop the thread and close the sockets (the statistics stay readable).

        Returns False if the thread did not stop within 5 s (a callback that blocks).
        """
        if self._closed:
            return True
        self._closed = True
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        stopped = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            stopped = not self._thread.is_alive()
        with self._lock:
            self._stopped_us = now_us()
        for sock in self._sockets:
            sock.close()
        self._sockets = []
        self._selector.close()
        self._wake_r.close()
        self._wake_w.close()
        return stopped

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def latest(self, stream_or_port):
        """The newest message (highest sequence number) of a stream or bound port, or None."""
        if isinstance(stream_or_port, str):
            design = port_of(stream_or_port)
            port = next((p for p, d in self.design_ports.items() if d == design), None)
        else:
            port = stream_or_port
        with self._lock:
            return self._latest.get(port)

    def summary(self) -> dict:
        """The design's ``receive`` summary: ``seconds`` and per bound port (str) its statistics;
        ``errors`` (ports that could not be bound), ``callback_errors``, ``running``."""
        with self._lock:
            end_us = self._stopped_us or now_us()
            seconds = (end_us - self._started_us) * 1e-6 if self._started_us else 0.0
            frozen = {port: (copy.copy(self.stats[port]), list(self.stats[port].latency_us))
                      for port in self.bound_ports}
            frozen = {port: (stats, latency, copy.copy(stats.sequence), Counter(stats.malformed))
                      for port, (stats, latency) in frozen.items()}
        ports = {}
        for port, (stats, latency, sequence, malformed) in frozen.items():
            stats.sequence, stats.malformed = sequence, malformed
            ports[str(port)] = stats.summary(latency)
        running = self._thread is not None and self._thread.is_alive()
        return {"seconds": seconds, "bind": self.bind, "ports": ports,
                "errors": {str(p): e for p, e in self.errors.items()},
                "callback_errors": self.callback_errors, "running": running,
                **({"failed": self.failed} if self.failed else {})}

    # The loop ---------------------------------------------------------------------------------

    def _run(self):
        try:
            self._loop()
        except BaseException as error:  # recorded for the summary, not lost silently
            self.failed = f"{type(error).__name__}: {error}"

    def _loop(self):
        size = MAX_DATAGRAM_BYTES + 1  # a longer datagram arrives cut to this: still oversized
        while not self._stop.is_set():
            for key, _ in self._selector.select(timeout=0.2):
                port = key.data
                if port is None:
                    continue  # woken to stop
                sock = key.fileobj
                for _ in range(TURN_BUDGET):
                    try:
                        data, address = sock.recvfrom(size)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break  # e.g. an ICMP error queued on the socket: the next read goes on
                    self.handle(port, data, address[0], now_us())

    def handle(self, port: int, data: bytes, sender: str, arrival_us: int):
        """Decode and count one datagram (the loop's step; public so tests can feed it)."""
        stats = self.stats[port]
        if self.allow is not None and sender not in self.allow:
            with self._lock:
                stats.malformed["sender"] += 1
            return
        try:
            message = decode(data, self.design_ports[port])
        except ProtocolError as error:
            with self._lock:
                stats.malformed[error.reason] += 1
            return
        with self._lock:
            verdict = stats.add(message, arrival_us)
            if verdict == "new":
                self._latest[port] = message
        if verdict in ("new", "reordered") and self.on_message is not None:
            try:
                self.on_message(port, message, arrival_us)
            except Exception:  # a consumer's bug must not stop the receiver
                self.callback_errors += 1


# --- transmitters --------------------------------------------------------------------------------

class Transmitter:
    """One stream to a receiver: numbers and timestamps its messages.

    Parameters
    ----------
    stream : str
        A stream name of :data:`vreelab.protocol.PORTS` (``"pos/left_hand"``); fixes the port
        and the message type.
    host : str
        The receiver's address.
    port : int, optional
        Override the stream's port (e.g. to send through a :class:`Relay`).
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
        return seq

    def close(self):
        if self._own_socket:
            self._sock.close()


# --- a lossy link --------------------------------------------------------------------------------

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


__all__ = ["DEFAULT_BIND", "DEFAULT_PORTS", "REASONS", "LinkModel", "PortStatistics", "Receiver", "Relay",
           "RelayLog", "SequenceCounter", "Transmitter", "find_free_base", "now_us"]
