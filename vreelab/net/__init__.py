"""The network: the wire protocol, transmitters, the receiver and its statistics, a lossy link
(thesis 5.2.1 "Data Transmission", 5.3, 6.4.2).

* :mod:`~vreelab.net.protocol`: the ASCII messages (``Raw:``, ``Quat:``, ``Pos:``, ``Hand:``,
  ``Pose:``) and the port table, one stream per UDP port;
* :mod:`~vreelab.net.transmitter`: one stream each, numbered and timestamped;
* :mod:`~vreelab.net.receiver`: the game-engine stand-in on every port at once, counting
  what arrived, what was lost, duplicated, reordered or malformed, rate and latency;
* :mod:`~vreelab.net.relay`: a seeded lossy, delaying, reordering UDP relay (a WiFi link);
* :mod:`~vreelab.net.raw`: the ``Raw:`` stream collected for magnetometer calibration.
"""

from .protocol import (
    MAX_DATAGRAM_BYTES,
    MESSAGE_TYPES,
    PORTS,
    REASONS,
    SEQ_MODULUS,
    STREAM_PORTS,
    T_US_LIMIT,
    UNIT_TOLERANCE,
    WIRE_FLAGS,
    Hand,
    Pos,
    Pose,
    ProtocolError,
    Quat,
    Raw,
    decode,
    encode,
    format_number,
    message_numbers,
    port_of,
    to_unity,
)
from .raw import CollectionStopped, collect_raw
from .receiver import (
    DEFAULT_PORTS,
    LATENCY_SAMPLES,
    MAX_DROPOUT,
    MAX_MISORDER,
    RECEIVE_BUFFER_BYTES,
    TURN_BUDGET,
    PortStatistics,
    Receiver,
    SequenceCounter,
    find_free_base,
)
from .relay import LinkModel, Relay, RelayLog
from .transmitter import DEFAULT_BIND, Transmitter, now_us

__all__ = [
    "DEFAULT_BIND",
    "DEFAULT_PORTS",
    "LATENCY_SAMPLES",
    "MAX_DATAGRAM_BYTES",
    "MAX_DROPOUT",
    "MAX_MISORDER",
    "MESSAGE_TYPES",
    "PORTS",
    "REASONS",
    "RECEIVE_BUFFER_BYTES",
    "SEQ_MODULUS",
    "STREAM_PORTS",
    "TURN_BUDGET",
    "T_US_LIMIT",
    "UNIT_TOLERANCE",
    "WIRE_FLAGS",
    "CollectionStopped",
    "Hand",
    "LinkModel",
    "PortStatistics",
    "Pos",
    "Pose",
    "ProtocolError",
    "Quat",
    "Raw",
    "Receiver",
    "Relay",
    "RelayLog",
    "SequenceCounter",
    "Transmitter",
    "collect_raw",
    "decode",
    "encode",
    "find_free_base",
    "format_number",
    "message_numbers",
    "now_us",
    "port_of",
    "to_unity",
]
