import json
import math
import random
import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vreelab import cli
from vreelab.net import LinkModel, Pos, Quat, Receiver, Relay, SequenceCounter, Transmitter, encode, now_us
from vreelab.net import find_free_base as free_base


def wait_for(condition, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


# --- sequence accounting against a brute-force reference ------------------------------------------

@st.composite
def arrivals(draw):
    """Sent sequence numbers (from a start near the wrap) as a link delivers them."""
    n = draw(st.integers(1, 300))
    start = draw(st.sampled_from([0, 1000, 2 ** 32 - 150]))
    sent = list(range(n))
    delivered = [k for k in sent if not draw(st.booleans()) or draw(st.integers(0, 9)) > 0]
    # Reordering: each datagram may be held back by up to 5 places; some are duplicated.
    keyed = [(k + draw(st.floats(0, 5)), k) for k in delivered]
    keyed += [(position + draw(st.floats(0, 3)), k) for position, k in keyed if draw(st.integers(0, 19)) == 0]
    order = [k for _, k in sorted(keyed)]
    return start, order


def reference(order):
    seen, newest, first = set(), None, None
    duplicated = reordered = 0
    for k in order:
        if k in seen:
            duplicated += 1
            continue
        if newest is not None and k < newest:
            reordered += 1
        seen.add(k)
        newest = k if newest is None else max(newest, k)
        first = k if first is None else min(first, k)
    lost = (newest - first + 1 - len(seen)) if seen else 0
    return {"received": len(seen), "lost": lost, "duplicated": duplicated, "reordered": reordered}


@settings(max_examples=300, deadline=None)
@given(arrivals())
def test_sequence_counter_matches_a_brute_force_count_across_the_wrap(case):
    start, order = case
    counter = SequenceCounter()
    for k in order:
        counter.add((start + k) % 2 ** 32)
    expected = reference(order)
    assert {"received": counter.received, "lost": counter.lost, "duplicated": counter.duplicated,
            "reordered": counter.reordered} == expected
    assert counter.restarts == 0


def test_a_sender_that_restarts_is_a_new_segment_not_a_loss():
    counter = SequenceCounter()
    for k in list(range(5000)) + list(range(0, 100, 2)):
        counter.add(k)
    assert counter.restarts == 1
    assert counter.received == 5050
    assert counter.lost == 49  # the odd numbers of the new segment below its newest
    assert counter.reordered == 0


def test_a_short_lived_sender_that_restarts_is_not_taken_for_duplicates():
    counter = SequenceCounter()
    for k in list(range(600)) + list(range(700)):
        counter.add(k)
    assert (counter.restarts, counter.duplicated, counter.received, counter.lost) == (1, 0, 1300, 0)


def test_a_stray_from_before_a_restart_is_stale_and_a_long_outage_is_lost():
    counter = SequenceCounter()
    for k in [*range(5000), 0, 1, 4998, 2, 3]:
        counter.add(k)
    assert (counter.restarts, counter.stale, counter.lost, counter.received) == (1, 1, 0, 5004)
    outage = SequenceCounter()
    for k in list(range(100)) + list(range(5000, 5100)):
        outage.add(k)
    assert (outage.restarts, outage.lost, outage.received) == (0, 4900, 200)


def test_sequence_numbers_are_checked_and_a_repeated_held_datagram_is_a_duplicate():
    counter = SequenceCounter()
    for bad in (-1, 2 ** 32, 1.5, True, None):
        with pytest.raises(ValueError, match="seq"):
            counter.add(bad)
    for k in (0, 1, 2, 10000, 10000, 10001):
        counter.add(k)
    assert (counter.duplicated, counter.stale, counter.lost) == (1, 0, 10002 - 5)  # 5 of 0..10001


def test_receiver_refuses_unclear_addresses_and_reports_after_close():
    base = free_base()
    for bind, allow, match in (("", None, "bind"), (None, None, "bind"), ("127.0.0.1", "127.0.0.1", "allow"),
                               ("127.0.0.1", ["localhost"], "allow")):
        with pytest.raises(ValueError, match=match):
            Receiver(bind=bind, allow=allow, base_port=base)
    receiver = Receiver(base_port=65530, ports=[2000])  # only port 65530 is needed
    receiver.start()
    time.sleep(0.1)
    assert receiver.close() and receiver.close()
    first = receiver.summary()
    time.sleep(0.2)
    assert receiver.summary()["seconds"] == first["seconds"] and not first["running"]
    with pytest.raises(RuntimeError):
        receiver.start()


# --- the receiver on real sockets -------------------------------------------------------------------

def test_fuzzed_ports_count_every_bad_datagram_and_deliver_every_good_one():
    base = free_base()
    rng = random.Random(7)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    expected_bad = {2005: {}, 2001: {}}
    good = {2005: [], 2001: [], 2006: []}
    with Receiver(base_port=base) as receiver:
        for k in range(300):
            for port, make in ((2005, lambda s: Pos(s, now_us(), (1.0, 2.0, float(s)), "M")),
                               (2006, lambda s: Pos(s, now_us(), (3.0, 4.0, float(s)), "P")),
                               (2001, lambda s: Quat(s, now_us(), (1.0, 0.0, 0.0, 0.0)))):
                message = make(k)
                good[port].append(message)
                sender.sendto(encode(message), ("127.0.0.1", base + port - 2000))
            if k % 3 == 0:  # garbage on 2005 and 2001, never on 2006
                for port in (2005, 2001):
                    kind = rng.choice(["random", "huge", "nan", "wrong_port", "truncated"])
                    if kind == "random":
                        data = bytes([rng.randrange(0x80, 256)]) + rng.randbytes(rng.randrange(0, 200))
                        reason = "encoding"
                    elif kind == "huge":
                        data = b"Pos:" + b"1" * rng.randrange(300, 60000)
                        reason = "oversized"
                    elif kind == "nan":
                        data = b"Pos:1,2,nan,0,0,M;" if port == 2005 else b"Quat:1,2,nan,0,0,0;"
                        reason = "non_finite"
                    elif kind == "wrong_port":
                        data = encode(Quat(9, 9, (1.0, 0.0, 0.0, 0.0))) if port == 2005 else \
                            encode(Pos(9, 9, (0.0, 0.0, 0.0), "M"))
                        reason = "wrong_port"
                    else:
                        data = encode(Pos(9, 9, (5.0, 6.0, 7.0), "M"))[:-1] if port == 2005 else \
                            encode(Quat(9, 9, (1.0, 0.0, 0.0, 0.0)))[:-1]
                        reason = "truncated"
                    sender.sendto(data, ("127.0.0.1", base + port - 2000))
                    expected_bad[port][reason] = expected_bad[port].get(reason, 0) + 1
            if k % 50 == 0:
                time.sleep(0.005)  # let the receiver keep up with the kernel buffers
        ports = lambda: receiver.summary()["ports"]  # noqa: E731
        wait_for(lambda: all(ports()[str(base + p - 2000)]["received"] == 300 for p in good)
                 and all(ports()[str(base + p - 2000)]["malformed"]["total"] == sum(bad.values())
                         for p, bad in expected_bad.items()))
        summary = ports()
        for port, messages in good.items():
            figures = summary[str(base + port - 2000)]
            assert figures["received"] == 300 and figures["lost"] == 0 and figures["reordered"] == 0
            assert receiver.latest(base + port - 2000) == messages[-1]
        for port, bad in expected_bad.items():
            figures = summary[str(base + port - 2000)]["malformed"]
            assert figures["by_reason"] == bad and figures["total"] == sum(bad.values())
        assert summary[str(base + 6)]["malformed"]["total"] == 0
        assert receiver.latest("pos/left_hand") == good[2005][-1]
    sender.close()


def test_a_flood_on_one_port_does_not_stop_the_others():
    base = free_base()
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with Receiver(base_port=base) as receiver:
        transmitter = Transmitter("pos/right_hand", port=base + 7)
        for k in range(200):
            for _ in range(100):
                flood.sendto(b"garbage " * 20, ("127.0.0.1", base + 5))
            transmitter.send(xyz=(0.0, 0.0, float(k)), flag="M")
            time.sleep(0.0005)
        assert wait_for(lambda: receiver.summary()["ports"][str(base + 7)]["received"] == 200)
        figures = receiver.summary()["ports"]
        assert figures[str(base + 7)]["lost"] == 0
        assert figures[str(base + 5)]["malformed"]["by_reason"].get("syntax", 0) > 1000
    flood.close()


def test_allow_list_rejects_other_senders_and_bind_failure_spares_the_other_ports():
    base = free_base()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", base + 1))  # port 2001's place is taken
    with Receiver(base_port=base, allow=["127.0.0.2"]) as receiver:
        assert set(receiver.errors) == {base + 1} and str(base + 1) in receiver.errors[base + 1]
        outsider = Transmitter("pos/left_hand", port=base + 5)
        insider_socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        insider_socket.bind(("127.0.0.2", 0))
        insider = Transmitter("pos/left_hand", port=base + 5, sock=insider_socket)
        for k in range(20):
            outsider.send(xyz=(0.0, 0.0, 0.0), flag="M")
            insider.send(xyz=(1.0, 1.0, float(k)), flag="M")
        assert wait_for(lambda: receiver.summary()["ports"][str(base + 5)]["received"] == 20)
        figures = receiver.summary()["ports"][str(base + 5)]
        assert figures["malformed"]["by_reason"] == {"sender": 20}
        assert receiver.latest("pos/left_hand").xyz == (1.0, 1.0, 19.0)
        insider_socket.close()
    blocker.close()


def test_a_failing_callback_is_counted_and_the_receiver_goes_on():
    base = free_base()
    seen = []

    def callback(port, message, arrival_us):
        seen.append(message.seq)
        if message.seq % 2:
            raise RuntimeError("consumer bug")

    with Receiver(base_port=base, on_message=callback) as receiver:
        transmitter = Transmitter("hand/left", port=base + 9)
        for _ in range(10):
            transmitter.send(width_px=30.0, openness=0.5, confidence=1.0)
        assert wait_for(lambda: len(seen) == 10)
        assert receiver.callback_errors == 5


def test_a_skipped_send_leaves_a_gap_the_receiver_counts_as_lost():
    base = free_base()
    with Receiver(base_port=base) as receiver:
        transmitter = Transmitter("pos/left_foot", port=base + 6)
        sent = [transmitter.send(xyz=(0.0, math.nan if k == 4 else 0.0, 0.0), flag="M") for k in range(10)]
        assert sent[4] is None and sent[5] == 5
        assert sum(transmitter.skipped.values()) == 1
        assert wait_for(lambda: receiver.summary()["ports"][str(base + 6)]["received"] == 9)
        assert receiver.summary()["ports"][str(base + 6)]["lost"] == 1


def test_through_the_lossy_relay_receiver_counts_equal_the_relay_log():
    base, relay_base = free_base(), free_base()
    model = LinkModel(loss=0.05, delay_s=0.002, jitter_s=0.001, reorder=0.05, reorder_delay_s=0.01, seed=3)
    streams = {"pos/left_hand": 2005, "quat/right_hand": 2003}
    with Receiver(base_port=base, ports=list(streams.values())) as receiver:
        relay = Relay(model, [relay_base + p - 2000 for p in streams.values()],
                      [base + p - 2000 for p in streams.values()]).start()
        transmitters = {s: Transmitter(s, port=relay_base + p - 2000) for s, p in streams.items()}
        for k in range(600):
            transmitters["pos/left_hand"].send(xyz=(0.0, 0.0, float(k)), flag="M")
            transmitters["quat/right_hand"].send(q=(1.0, 0.0, 0.0, 0.0))
            time.sleep(0.0005)
        time.sleep(0.05)
        relay.close()
        time.sleep(0.1)
        summary = receiver.summary()["ports"]
    for port in streams.values():
        expected = relay.log.expected(base + port - 2000)
        figures = summary[str(base + port - 2000)]
        assert expected["dropped"] > 10 and expected["reordered"] > 10  # the link did something
        assert figures["lost"] == expected["lost"]
        assert figures["reordered"] == expected["reordered"]
        assert figures["received"] == expected["received"] == 600 - expected["dropped"]


def test_receive_command_reports_json_and_fails_clearly(capsys):
    base = free_base()
    assert cli.main(["receive", "--seconds", "0.3", "--base-port", str(base), "--ports", "2005-2008",
                     "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["ports"]) == {str(base + k) for k in range(5, 9)}
    assert result["ports"][str(base + 5)]["stream"] == "pos/left_hand"
    assert result["ports"][str(base + 5)]["received"] == 0
    # An address this host does not have: nothing can be bound.
    assert cli.main(["receive", "--seconds", "0.1", "--bind", "203.0.113.7", "--base-port", str(base)]) == 2
    assert "cannot bind 203.0.113.7" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["receive", "--ports", "20x5"])
