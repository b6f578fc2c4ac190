"""The live loop's outputs: every stream on its UDP port, each datagram logged (thesis 5.2.1 "Data
Transmission", 5.3; design "Wire protocol").

:class:`OutputStreams` owns one :class:`vreelab.net.Transmitter` per stream on the protocol's
port table shifted to a base port (``--base-port``), stamps each message with the time its
measurement was taken (``t_us``, the loop's clock in microseconds), and hands every datagram it
sent to the sinks that keep them (the recorder's ``outputs.csv``) and to the log the summary is
computed from (rate, latency from measurement to send, error against truth).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from ..conventions import BASE_PORT, STREAM_PORTS
from ..net import Transmitter
from ..net.transmitter import DEFAULT_BIND


@dataclass(frozen=True)
class SentMessage:
    """One message the loop sent: its stream, measurement time and send time (s, the loop's clock),
    and its fields (``xyz`` and ``flag``, ``q``, or ``width_px``, ``openness``, ``confidence``)."""

    stream: str
    t_s: float
    sent_s: float
    fields: dict


def to_t_us(t_s: float) -> int:
    """The wire's timestamp of a time on the loop's clock: integer microseconds."""
    return round(t_s * 1e6)


class OutputStreams:
    """The loop's senders, one UDP stream per protocol port.

    Parameters
    ----------
    clock : RealTimeClock or LockstepClock
        Send times are read from it (the latency is send time minus measurement time).
    host : str
        Where the game engine listens (default 127.0.0.1).
    base_port : int
        The port of the protocol's 2000; every stream moves with it.
    sinks : sequence of callables
        Each called ``sink(stream, port, seq, t_us, datagram)`` for every datagram sent (``port``
        is the design's port, so that a run on another base port records the same rows).
    listeners : sequence of callables
        Each called with the :class:`SentMessage` of every message sent (the status board).
    """

    def __init__(self, clock, host: str = DEFAULT_BIND, base_port: int = BASE_PORT, sinks=(), listeners=()):
        self.clock = clock
        self.host = host
        self.base_port = int(base_port)
        self.sinks = list(sinks)
        self.listeners = list(listeners)
        self.transmitters: dict[str, Transmitter] = {}
        self.log: dict[str, list[SentMessage]] = defaultdict(list)

    def port(self, stream: str) -> int:
        """The port ``stream`` is sent to (the design's port moved to the base port)."""
        return STREAM_PORTS[stream] - BASE_PORT + self.base_port

    def send(self, stream: str, t_s: float, **fields) -> int | None:
        """Send one message of ``stream`` measured at ``t_s``; returns its sequence number, or None
        when it could not be sent (counted by the stream's transmitter)."""
        transmitter = self.transmitters.get(stream)
        if transmitter is None:
            transmitter = Transmitter(stream, self.host, port=self.port(stream))
            self.transmitters[stream] = transmitter
        t_us = to_t_us(t_s)
        seq = transmitter.send(t_us=t_us, **fields)
        if seq is None:
            return None
        message = SentMessage(stream, t_s, self.clock.now(), fields)
        self.log[stream].append(message)
        for listener in self.listeners:
            listener(message)
        for sink in self.sinks:
            sink(stream, STREAM_PORTS[stream], seq, t_us, transmitter.last_datagram)
        return seq

    def skipped(self) -> dict:
        """Per stream, the messages that could not be sent, by reason."""
        return {stream: dict(t.skipped) for stream, t in self.transmitters.items() if t.skipped}

    def close(self) -> None:
        for transmitter in self.transmitters.values():
            transmitter.close()
