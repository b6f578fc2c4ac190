"""The game-engine receiver and its loss and latency statistics (thesis 5.3, 6.3.2, 6.4.2).

The thesis receives its ten streams with one thread each; it measured 0 of 36,000 packets
lost over WiFi (6.4.2) and a WiFi round trip of about 7 ms (6.3.2). :class:`Receiver`
listens on all ports at once in one thread (a selector; each ready port gets a bounded
number of datagrams per turn, so a flood on one port cannot starve the others); keeps each
stream's newest message (a latest-value store, so a slow consumer never builds a queue) and
calls an optional callback; counts per port (:class:`PortStatistics`) what arrived, what was
lost, duplicated or reordered (:class:`SequenceCounter`) or malformed (by reason), the rate,
the latency from the message's timestamp and the inter-arrival jitter. It decodes ASCII and
nothing else.
"""

from __future__ import annotations

import copy
import ipaddress
import random
import selectors
import socket
import threading
from collections import Counter, deque

import numpy as np

from ..conventions import BASE_PORT
from .protocol import MAX_DATAGRAM_BYTES, PORTS, SEQ_MODULUS, ProtocolError, decode, port_of
from .transmitter import DEFAULT_BIND, now_us

#: The receiver's ports (design: 2000-2014).
DEFAULT_PORTS = tuple(sorted(PORTS))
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


def find_free_base(count: int = len(PORTS), low: int = 20000, high: int = 60000) -> int:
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
        The design's ports to listen for (:data:`vreelab.net.PORTS`), default all of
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
                 base_port: int = BASE_PORT):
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
        offset = int(base_port) - BASE_PORT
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
