"""The wire protocol to the game engine: messages, their encoding and the port table (thesis 5.2.1
"Data Transmission", 5.3).

The thesis sends one stream per UDP port (left hand position on 2005, left foot on 2006, ...)
as short ASCII messages such as its ``Raw:`` message for MotionCal. vreelab keeps that form and
adds a sequence number and the measurement's timestamp to every message, so that a receiver can
count loss, duplicates and reordering and measure latency (``docs/protocol.md``):

``Raw:<seq>,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>;`` (port 2000),
``Quat:<seq>,<t_us>,<w>,<x>,<y>,<z>;`` (2001-2004), ``Pos:<seq>,<t_us>,<x>,<y>,<z>,<flag>;``
(2005-2008), ``Hand:<seq>,<t_us>,<width_px>,<openness>,<confidence>;`` (2009-2010) and
``Pose:<seq>,<t_us>,<x>,<y>,<z>,<w>,<x>,<y>,<z>,<flag>;`` (2011-2014).

The port table and the flags are :mod:`vreelab.conventions`' (``PORTS``, ``STREAM_PORTS``,
``WIRE_FLAGS``). Numbers are plain decimal ASCII (no exponent, no ``nan``/``inf``), written as the shortest
decimal that reads back to the same double, so :func:`decode` inverts :func:`encode` exactly.
Decoding is strict (one trailing line ending is tolerated, for senders that print lines):
anything else raises :class:`ProtocolError` with one reason from :data:`REASONS`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..conventions import FLAGS, MEASURED, PORTS, STREAM_PORTS, WIRE_FLAGS

#: Largest datagram, bytes (design: "at most 256 bytes").
MAX_DATAGRAM_BYTES = 256
#: Sequence numbers are unsigned 32-bit and wrap.
SEQ_MODULUS = 2 ** 32
#: Timestamps are unsigned 64-bit microseconds of the sender's clock.
T_US_LIMIT = 2 ** 64
#: A ``Quat:`` or ``Pose:`` quaternion may differ from unit norm by this much (a sender printing
#: six decimals is off by about 1e-6).
UNIT_TOLERANCE = 1e-3

#: Why a datagram was rejected (the receiver counts each under one of these).
REASONS = (
    "oversized",       # more than MAX_DATAGRAM_BYTES
    "empty",           # no bytes
    "encoding",        # not printable ASCII
    "truncated",       # no closing ';' (cut off), or fewer fields than the type has
    "syntax",          # no 'Type:' prefix, text after ';', empty or extra fields
    "unknown_type",    # a type other than Raw, Quat, Pos, Hand, Pose
    "number",          # a field that is not a plain decimal number (or integer where one is due)
    "non_finite",      # nan or inf
    "range",           # seq, t_us, flag, quaternion norm, openness or confidence out of range
    "wrong_port",      # a valid message of a type that does not belong on the port
    "sender",          # from an address the receiver does not accept
)


class ProtocolError(ValueError):
    """A datagram that is not a valid message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Raw:
    """Raw IMU sample for magnetometer calibration, SI units before any calibration (port 2000).

    ``acc`` m/s^2, ``gyr`` rad/s, ``mag`` uT: tuples of 3 floats, sensor axes.
    """

    seq: int
    t_us: int
    acc: tuple
    gyr: tuple
    mag: tuple


@dataclass(frozen=True)
class Quat:
    """Orientation of a tracker: unit quaternion (w, x, y, z), sensor to ENU (or to the wall frame
    once an alignment is stored)."""

    seq: int
    t_us: int
    q: tuple


@dataclass(frozen=True)
class Pos:
    """Optical position of a marker, world mm; ``flag`` "M" measured or "P" predicted (:data:`WIRE_FLAGS`)."""

    seq: int
    t_us: int
    xyz: tuple
    flag: str = FLAGS[MEASURED]


@dataclass(frozen=True)
class Hand:
    """Hand pose: opening width (px), openness in [0, 1], confidence in [0, 1] (0: no hand)."""

    seq: int
    t_us: int
    width_px: float
    openness: float
    confidence: float


@dataclass(frozen=True)
class Pose:
    """Fused 6-DoF pose: position (world mm), unit quaternion (w, x, y, z), flag "M" or "P"."""

    seq: int
    t_us: int
    xyz: tuple
    q: tuple
    flag: str = FLAGS[MEASURED]


MESSAGE_TYPES = {"Raw": Raw, "Quat": Quat, "Pos": Pos, "Hand": Hand, "Pose": Pose}
_FIELD_COUNT = {"Raw": 11, "Quat": 6, "Pos": 6, "Hand": 5, "Pose": 10}


def port_of(stream: str) -> int:
    """The port of a stream name (``"pos/left_hand"`` -> 2005)."""
    try:
        return STREAM_PORTS[stream]
    except KeyError:
        raise ValueError(f"stream: unknown stream {stream!r} (known: {', '.join(STREAM_PORTS)})") from None


# --- encoding ----------------------------------------------------------------------------------

def format_number(value: float) -> str:
    """The shortest plain decimal that reads back as the same double (no exponent)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"non-finite number {value!r}: the protocol carries finite numbers only")
    if value == 0.0:
        return "0"  # also -0.0: the protocol has no signed zero
    return np.format_float_positional(value, unique=True, trim="-")


def encode(message, decimals: int | None = None) -> bytes:
    """The datagram of one message.

    With ``decimals``, every number is first rounded to that many decimals (a sensor's
    resolution; six fit any message in 256 bytes at the protocol's magnitudes); without, the
    encoding is exact and a message of many long numbers may not fit.

    Raises
    ------
    ValueError
        For a non-finite number, an out-of-range seq, t_us, flag, norm or fraction, or a message
        longer than :data:`MAX_DATAGRAM_BYTES` (naming the field).
    """
    kind = type(message).__name__
    if MESSAGE_TYPES.get(kind) is not type(message):
        raise ValueError(f"message: expected one of {', '.join(MESSAGE_TYPES)}, got {type(message).__name__}")
    seq, t_us = message.seq, message.t_us
    if isinstance(seq, bool) or not (isinstance(seq, (int, np.integer)) and 0 <= seq < SEQ_MODULUS):
        raise ValueError(f"seq: expected an unsigned 32-bit integer, got {seq!r}")
    if isinstance(t_us, bool) or not (isinstance(t_us, (int, np.integer)) and 0 <= t_us < T_US_LIMIT):
        raise ValueError(f"t_us: expected an unsigned 64-bit integer of microseconds, got {t_us!r}")
    numbers = _numbers(message)
    for name, value in numbers:
        if not math.isfinite(float(value)):
            raise ValueError(f"{name}: non-finite value {value!r}")
    _check_ranges(message, ValueError)
    if decimals is not None:
        numbers = [(name, round(float(value), decimals)) for name, value in numbers]
    fields = [str(int(seq)), str(int(t_us))] + [format_number(v) for _, v in numbers]
    if kind in ("Pos", "Pose"):
        fields.append(message.flag)
    data = f"{kind}:{','.join(fields)};".encode("ascii")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise ValueError(f"message: {len(data)} bytes encoded, more than {MAX_DATAGRAM_BYTES}")
    return data


def message_numbers(message) -> list:
    """The numbers of a message in wire order, after ``seq`` and ``t_us`` (floats)."""
    return [float(value) for _, value in _numbers(message)]


def _numbers(message) -> list:
    """(name, value) of the message's numbers in wire order."""
    def vector(name, values, size):
        values = tuple(values)
        if len(values) != size:
            raise ValueError(f"{name}: expected {size} values, got {len(values)}")
        return [(f"{name}[{k}]", values[k]) for k in range(size)]

    if isinstance(message, Raw):
        return vector("acc", message.acc, 3) + vector("gyr", message.gyr, 3) + vector("mag", message.mag, 3)
    if isinstance(message, Quat):
        return vector("q", message.q, 4)
    if isinstance(message, Pos):
        return vector("xyz", message.xyz, 3)
    if isinstance(message, Hand):
        return [("width_px", message.width_px), ("openness", message.openness),
                ("confidence", message.confidence)]
    return vector("xyz", message.xyz, 3) + vector("q", message.q, 4)


def _check_ranges(message, error):
    """Raise ``error`` for a flag, quaternion norm or fraction out of range."""
    def fail(detail):
        raise error("range", detail) if error is ProtocolError else error(detail)

    flag = getattr(message, "flag", None)
    if flag is not None and flag not in WIRE_FLAGS:
        fail(f"flag: expected one of {WIRE_FLAGS}, got {flag!r}")
    q = getattr(message, "q", None)
    if q is not None:
        w, x, y, z = q
        norm = math.sqrt(float(w) * w + float(x) * x + float(y) * y + float(z) * z)
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            fail(f"q: expected a unit quaternion, norm {norm:.6g}")
    if isinstance(message, Hand):
        for name in ("openness", "confidence"):
            value = getattr(message, name)
            if not 0.0 <= float(value) <= 1.0:
                fail(f"{name}: expected a value in [0, 1], got {value!r}")
        if float(message.width_px) < 0:
            fail(f"width_px: expected a width >= 0, got {message.width_px!r}")


# --- decoding ----------------------------------------------------------------------------------

_PRINTABLE = re.compile(rb"[\x20-\x7e]*\Z")
_DECIMAL = re.compile(r"-?[0-9]+(?:\.[0-9]+)?\Z")
_INTEGER = re.compile(r"[0-9]+\Z")
_NON_FINITE = re.compile(r"[-+]?(?:nan|inf|infinity)\Z", re.IGNORECASE)


_NUMBER = r"(-?[0-9]+(?:\.[0-9]+)?)"
# Per type name (bytes): the pattern of a valid message and the name.
_FAST = {kind.encode(): (re.compile((f"{kind}:([0-9]+),([0-9]+)" + ("," + _NUMBER) * (count - 2 - flagged)
                                     + (f",([{''.join(WIRE_FLAGS)}])" if flagged else "") + ";").encode()
                                    + rb"\Z"), kind)
         for kind, count, flagged in (("Raw", 11, 0), ("Quat", 6, 0), ("Pos", 6, 1), ("Hand", 5, 0),
                                      ("Pose", 10, 1))}
_PORT_TYPES = {port: kind for port, (_, kind) in PORTS.items()}


def decode(data: bytes, port: int | None = None):
    """The message of one datagram; with ``port`` (a port of :data:`PORTS`), it must be that port's type.

    Returns
    -------
    Raw, Quat, Pos, Hand or Pose

    Raises
    ------
    ProtocolError
        With ``reason`` one of :data:`REASONS` and a detail naming the field.
    """
    if not isinstance(data, bytes):
        if isinstance(data, str):
            raise TypeError("data: expected the datagram's bytes, got str")
        data = bytes(data)  # bytearray, memoryview
    if len(data) > MAX_DATAGRAM_BYTES:
        raise ProtocolError("oversized", f"{len(data)} bytes, more than {MAX_DATAGRAM_BYTES}")
    if data.endswith(b"\n"):  # a sender that prints lines: one line ending is tolerated
        data = data[:-2] if data.endswith(b"\r\n") else data[:-1]
    fast = _FAST.get(data[:data.find(b":", 0, 5)])
    match = fast[0].match(data) if fast is not None else None
    if match is None:
        _diagnose(data, port)  # raises with the reason
    kind = fast[1]
    if port is not None and _PORT_TYPES.get(port) != kind:
        _diagnose(data, port)
    groups = match.groups()
    seq, t_us = int(groups[0]), int(groups[1])
    if seq >= SEQ_MODULUS or t_us >= T_US_LIMIT:
        raise ProtocolError("range", f"seq {seq} or t_us {t_us} does not fit its unsigned width")
    if kind == "Pos":
        return Pos(seq, t_us, (float(groups[2]), float(groups[3]), float(groups[4])), groups[5].decode())
    if kind == "Quat":
        message = Quat(seq, t_us, (float(groups[2]), float(groups[3]), float(groups[4]), float(groups[5])))
        _check_ranges(message, ProtocolError)
        return message
    values = [float(g) for g in groups[2:len(groups) - (kind == "Pose")]]
    if kind == "Raw":
        return Raw(seq, t_us, tuple(values[0:3]), tuple(values[3:6]), tuple(values[6:9]))
    elif kind == "Hand":
        message = Hand(seq, t_us, *values)
    else:
        message = Pose(seq, t_us, tuple(values[0:3]), tuple(values[3:7]), groups[-1].decode())
    _check_ranges(message, ProtocolError)
    return message


def _diagnose(data: bytes, port: int | None):
    """Raise the :class:`ProtocolError` that says why ``data`` is not a valid message for ``port``."""
    if not data:
        raise ProtocolError("empty", "empty datagram")
    if not _PRINTABLE.match(data):
        raise ProtocolError("encoding", "not printable ASCII")
    text = data.decode("ascii")
    kind, colon, body = text.partition(":")
    if not colon:
        raise ProtocolError("syntax", "no 'Type:' prefix")
    if kind not in MESSAGE_TYPES:
        raise ProtocolError("unknown_type", f"type {kind[:16]!r}")
    if port is not None and PORTS.get(port, (None, None))[1] != kind:
        expected = PORTS[port][1] if port in PORTS else "nothing"
        raise ProtocolError("wrong_port", f"a {kind} message on port {port}, which carries {expected}")
    body, semicolon, rest = body.partition(";")
    if not semicolon:
        raise ProtocolError("truncated", f"{kind}: no closing ';'")
    if rest:
        raise ProtocolError("syntax", f"{kind}: {len(rest)} characters after ';'")
    fields = body.split(",")
    count = _FIELD_COUNT[kind]
    if len(fields) < count:
        raise ProtocolError("truncated", f"{kind}: {len(fields)} fields, expected {count}")
    if len(fields) > count:
        raise ProtocolError("syntax", f"{kind}: {len(fields)} fields, expected {count}")
    _integer(fields[0], "seq", SEQ_MODULUS)
    _integer(fields[1], "t_us", T_US_LIMIT)
    flagged = kind in ("Pos", "Pose")
    for k, field in enumerate(fields[2:-1] if flagged else fields[2:]):
        _decimal(field, k + 2)
    if flagged and fields[-1] not in WIRE_FLAGS:
        raise ProtocolError("range", f"flag: expected one of {WIRE_FLAGS}, got {fields[-1][:8]!r}")
    raise ProtocolError("syntax", f"{kind}: not a valid message")


def _integer(text: str, name: str, limit: int) -> int:
    if not _INTEGER.match(text):
        raise ProtocolError("number", f"{name}: {text[:24]!r} is not an unsigned integer")
    value = int(text)
    if value >= limit:
        raise ProtocolError("range", f"{name}: {value} does not fit ({limit} and above)")
    return value


def _decimal(text: str, index: int) -> float:
    if _DECIMAL.match(text):
        return float(text)
    if _NON_FINITE.match(text):
        raise ProtocolError("non_finite", f"field {index}: {text!r}")
    raise ProtocolError("number", f"field {index}: {text[:24]!r} is not a plain decimal number")


# --- game-engine frames ------------------------------------------------------------------------

def to_unity(xyz_mm=None, q=None, frame: str = "wall"):
    """Position and rotation in Unity's left-handed, y-up frame (metres; quaternion x, y, z, w).

    ``frame`` is the frame the values are in: ``"wall"`` (the world frame: x right, y up, z out
    of the wall) maps to Unity's x right, y up, z into the wall, by negating z; ``"enu"``
    (a ``Quat:`` stream before alignment: x east, y north, z up) maps to Unity's x east, y up,
    z north. A reflection R' = S R S of the rotation matrix becomes, on the quaternion, the
    reflected axis negated with the same angle.

    Returns
    -------
    position : ndarray of shape (3,), m, or None
    rotation : ndarray of shape (4,), (x, y, z, w), or None
    """
    if frame not in ("wall", "enu"):
        raise ValueError(f"frame: expected 'wall' or 'enu', got {frame!r}")
    position = rotation = None
    if xyz_mm is not None:
        x, y, z = np.asarray(xyz_mm, float) / 1000.0
        position = np.array([x, y, -z]) if frame == "wall" else np.array([x, z, y])
    if q is not None:
        w, x, y, z = np.asarray(q, float)
        rotation = np.array([-x, -y, z, w]) if frame == "wall" else np.array([-x, -z, -y, w])
    return position, rotation
