import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vreelab.net import (
    MAX_DATAGRAM_BYTES,
    PORTS,
    REASONS,
    Hand,
    Pos,
    Pose,
    ProtocolError,
    Quat,
    Raw,
    decode,
    encode,
    protocol,
)

# Realistic magnitudes with full double precision (the encoding is exact for any double that fits).
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
small = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
seq = st.integers(0, 2 ** 32 - 1)
t_us = st.integers(0, 2 ** 64 - 1)
vector3 = st.tuples(finite, finite, finite)
fraction = st.floats(0.0, 1.0)


@st.composite
def unit_quaternions(draw):
    q = np.array(draw(st.tuples(*[st.floats(-1, 1)] * 4)))
    if np.linalg.norm(q) < 1e-3:
        q = np.array([1.0, 0, 0, 0])
    return tuple(float(v) for v in q / np.linalg.norm(q))


messages = st.one_of(
    st.builds(Raw, seq, t_us, st.tuples(small, small, small), st.tuples(small, small, small),
              st.tuples(small, small, small)),
    st.builds(Quat, seq, t_us, unit_quaternions()),
    st.builds(Pos, seq, t_us, vector3, st.sampled_from("MP")),
    st.builds(Hand, seq, t_us, st.floats(0, 5000), fraction, fraction),
    st.builds(Pose, seq, t_us, vector3, unit_quaternions(), st.sampled_from("MP")),
)


@settings(max_examples=400, deadline=None)
@given(messages)
def test_decode_inverts_encode_exactly(message):
    try:
        data = encode(message)
    except ValueError as error:  # e.g. nine 17-digit numbers near 1e-300 do not fit 256 bytes
        assert "bytes encoded" in str(error)
        return
    assert len(data) <= MAX_DATAGRAM_BYTES
    assert data.endswith(b";") and b"e" not in data.split(b":", 1)[1]  # plain decimal, no exponent
    decoded = decode(data)
    assert decoded == message
    assert encode(decoded) == data
    port = next(p for p, (_, kind) in PORTS.items() if kind == type(message).__name__)
    assert decode(data, port) == message


def test_worked_example_and_port_table():
    data = encode(Pos(7, 1_000_000, (12.5, -300.0, 2500.25), "P"))
    assert data == b"Pos:7,1000000,12.5,-300,2500.25,P;"
    assert PORTS[2005] == ("pos/left_hand", "Pos") and PORTS[2006] == ("pos/left_foot", "Pos")
    assert PORTS[2000] == ("raw", "Raw") and PORTS[2010] == ("hand/right", "Hand")
    assert sorted(PORTS) == list(range(2000, 2015))
    assert protocol.port_of("quat/right_foot") == 2004


@settings(max_examples=200, deadline=None)
@given(messages)
def test_sensor_resolution_messages_always_fit(message):
    data = encode(message, decimals=6)  # what a tracker sends: six decimals
    decoded = decode(data)
    assert encode(decoded) == data
    for got, sent in zip(protocol.message_numbers(decoded), protocol.message_numbers(message), strict=True):
        assert abs(got - sent) <= 5e-7 * (1 + 1e-9)


@pytest.mark.parametrize("data, reason", [
    (b"", "empty"),
    (b"x" * 300, "oversized"),
    (b"Pos:1,2,3,4,5,M;\xff", "encoding"),
    (b"Pos:1,2,3\x00,4,5,M;", "encoding"),
    (b"hello", "syntax"),
    (b"Foo:1,2,3;", "unknown_type"),
    (b"Pos:1,2,3,4,5,M", "truncated"),
    (b"Pos:1,2,3,4;", "truncated"),
    (b"Pos:1,2,3,4,5,6,M;", "syntax"),
    (b"Pos:1,2,3,4,5,M;Pos:1,2,3,4,5,M;", "syntax"),
    (b"Pos:1,2,nan,4,5,M;", "non_finite"),
    (b"Pos:1,2,-inf,4,5,M;", "non_finite"),
    (b"Pos:1,2,1e3,4,5,M;", "number"),
    (b"Pos:1,2,+3,4,5,M;", "number"),
    (b"Pos:1,2,,4,5,M;", "number"),
    (b"Pos:1,2,1_0,4,5,M;", "number"),
    (b"Pos:-1,2,3,4,5,M;", "number"),
    (b"Pos:4294967296,2,3,4,5,M;", "range"),
    (b"Pos:1,18446744073709551616,3,4,5,M;", "range"),
    (b"Pos:1,2,3,4,5,X;", "range"),
    (b"Quat:1,2,1,1,0,0;", "range"),
    (b"Hand:1,2,30,1.5,1;", "range"),
    (b"Hand:1,2,-3,0.5,1;", "range"),
])
def test_each_malformed_datagram_raises_its_reason(data, reason):
    assert reason in REASONS
    with pytest.raises(ProtocolError) as error:
        decode(data)
    assert error.value.reason == reason


def test_one_trailing_line_ending_is_tolerated():
    message = Pos(3, 4, (1.0, 2.0, 3.0), "M")
    assert decode(encode(message) + b"\n") == message == decode(encode(message) + b"\r\n")
    with pytest.raises(ProtocolError):
        decode(encode(message) + b"\n\n")


def test_a_valid_message_on_another_stream_s_port_is_wrong_port():
    data = encode(Quat(0, 0, (1.0, 0.0, 0.0, 0.0)))
    assert decode(data, 2001).q == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ProtocolError) as error:
        decode(data, 2005)
    assert error.value.reason == "wrong_port"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_crash_the_decoder(data):
    try:
        message = decode(data)
    except ProtocolError as error:
        assert error.reason in REASONS
    else:
        assert encode(message) is not None  # whatever decodes is a valid message


@settings(max_examples=200, deadline=None)
@given(messages, st.integers(0, 300), st.binary(min_size=1, max_size=3))
def test_corrupted_valid_messages_are_rejected_or_still_valid(message, position, junk):
    data = bytearray(encode(message, decimals=6))
    position = position % len(data)
    corrupted = bytes(data[:position] + junk + data[position + 1:])
    try:
        decoded = decode(corrupted)
    except ProtocolError as error:
        assert error.reason in REASONS
    else:
        assert encode(decoded) == corrupted or decode(encode(decoded)) == decoded


@pytest.mark.parametrize("message, field", [
    (Pos(0, 0, (math.nan, 0.0, 0.0), "M"), "xyz[0]"),
    (Pos(0, 0, (0.0, 0.0, 0.0), "Q"), "flag"),
    (Pos(2 ** 32, 0, (0.0, 0.0, 0.0), "M"), "seq"),
    (Pos(0, -1, (0.0, 0.0, 0.0), "M"), "t_us"),
    (Pos(True, 0, (0.0, 0.0, 0.0), "M"), "seq"),
    (Quat(0, 0, (2.0, 0.0, 0.0, 0.0)), "q"),
    (Hand(0, 0, 10.0, 2.0, 1.0), "openness"),
    (Pos(0, 0, (1e300, 0.0, 0.0), "M"), "bytes"),
])
def test_encode_refuses_what_the_protocol_cannot_carry(message, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        encode(message)


def _matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@pytest.mark.parametrize("frame, S", [
    ("wall", np.diag([1.0, 1.0, -1.0])),
    ("enu", np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])),
])
def test_unity_conversion_is_the_reflected_rotation(frame, S):
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        position, rotation = protocol.to_unity(xyz_mm=[100.0, 200.0, 300.0], q=q, frame=frame)
        np.testing.assert_allclose(position, S @ [0.1, 0.2, 0.3])
        x, y, z, w = rotation  # Unity's order
        np.testing.assert_allclose(_matrix((w, x, y, z)), S @ _matrix(q) @ S, atol=1e-12)
