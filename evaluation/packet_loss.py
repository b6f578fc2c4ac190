"""Packet loss, duplicates, reordering and latency of the UDP streams (thesis 6.4.2, 5.2.1, 6.3.2).

The thesis sent one tracker's 60 packets/s over WiFi for ten minutes and received all 36,000
(6.4.2). This script (over :mod:`vreelab.experiments.network`) rebuilds that row on loopback
with the real sockets, then runs every stream at its real rate from separate sender processes,
then sends the same streams through a lossy link and checks the receiver's counts against the
truth:

1. **Thesis row**: ``pos/left_hand`` at 60 packets/s for ``--thesis-seconds`` (600: 36,000
   packets), beside the thesis' 36,000 sent / 0 lost.
2. **All streams on loopback**: positions 4 x 60 Hz, orientations 4 x 75 Hz, hand poses
   2 x 30 Hz, fused poses 4 x 60 Hz (with ``--raw`` also the raw IMU stream, 75 Hz), one sender
   process per message type, paced on an absolute schedule (packet k of a stream is due at
   ``start + k / rate``, so sleep overshoot does not accumulate).
3. **Lossy link**: the same senders through a :class:`vreelab.net.Relay` in its own process
   (the default :class:`vreelab.net.LinkModel`: 1 % loss, 3.5 ms delay, 1 ms jitter, 1 % of
   datagrams held 40 ms, seeded). The relay logs every datagram it drops and the order it
   forwards them in; the receiver's lost and reordered counts per stream must equal what that
   log implies (:meth:`vreelab.net.RelayLog.expected`, which leaves out drops after the last
   forwarded datagram, invisible to any receiver), and the log itself must account for every
   datagram sent.

Where the kernel has ``tc netem`` a link could be shaped in a network namespace instead; the
relay is used either way, since only its log gives a per-datagram truth to check against.

Latency is arrival minus the message's ``t_us`` (both ``CLOCK_MONOTONIC`` of this host), so it
covers the sender's ``sendto``, the kernel, the relay if any, and the receiver's decode.

Prints and writes into ``--out`` (default ``evaluation/results``): ``packet_loss_thesis.csv``,
``packet_loss_loopback.csv`` and ``packet_loss_relay.csv``. ``VREELAB_QUICK=1`` runs 5 s for
the thesis row and 3 s for the others.

Usage: ``python evaluation/packet_loss.py [--thesis-seconds S] [--seconds S] [--raw]
[--loss P] [--seed N] [--base-port PORT (0: pick free ports)] [--out FOLDER]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pandas as pd

from vreelab.experiments import (
    THESIS_RATE_HZ,
    THESIS_STREAM,
    netem_status,
    relay_table,
    run_streams,
    stream_rates,
    stream_table,
    thesis_table,
)
from vreelab.net import LinkModel

DEFAULT_OUT = Path(__file__).resolve().parent / "results"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--thesis-seconds", type=float, default=5.0 if quick else 600.0)
    parser.add_argument("--seconds", type=float, default=3.0 if quick else 60.0)
    parser.add_argument("--raw", action="store_true", help="also send the raw IMU stream (port 2000, 75 Hz)")
    parser.add_argument("--loss", type=float, default=LinkModel.loss)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--per-process", choices=("type", "stream"), default="type")
    parser.add_argument("--base-port", type=int, default=2000, help="the receiver's port 2000; 0: free ports")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 30)
    rates = stream_rates(args.raw)
    tables = {}

    print(f"1. thesis 6.4.2: {THESIS_STREAM} at {THESIS_RATE_HZ:g} packets/s for {args.thesis_seconds:g} s, "
          "loopback")
    run = run_streams({THESIS_STREAM: THESIS_RATE_HZ}, args.thesis_seconds, args.base_port)
    tables["thesis"] = thesis_table(run, args.thesis_seconds)
    print(tables["thesis"].round(3).to_string(index=False), "\n")

    total = sum(rates.values())
    print(f"2. all streams on loopback: {len(rates)} streams, {total:g} datagrams/s in all, "
          f"{args.seconds:g} s, one sender process per {args.per_process}")
    run = run_streams(rates, args.seconds, args.base_port, per_process=args.per_process)
    tables["loopback"] = stream_table(run, rates)
    tables["loopback_arrivals"] = run["arrivals"]
    print(tables["loopback"].round(3).to_string(index=False), "\n")

    model = LinkModel(loss=args.loss, seed=args.seed)
    print(f"3. lossy link: {netem_status()}; using the seeded user-space relay: {model}")
    run = run_streams(rates, args.seconds, args.base_port, model=model, per_process=args.per_process)
    tables["relay"] = relay_table(run, rates)
    tables["relay_arrivals"] = run["arrivals"]
    print(tables["relay"].round(3).to_string(index=False))
    relay = tables["relay"]
    print(f"relay dropped {relay.relay_dropped.sum()} of {relay.sent.sum()} datagrams, the receiver counts "
          f"{relay.lost.sum()} lost (expected {relay.lost_expected.sum()}) and {relay.reordered.sum()} "
          f"reordered (expected {relay.reordered_expected.sum()})")

    for name in ("thesis", "loopback", "relay"):
        tables[name].to_csv(args.out / f"packet_loss_{name}.csv", index=False)
    names = ", ".join(f"packet_loss_{name}.csv" for name in ("thesis", "loopback", "relay"))
    print(f"written: {names} in {args.out}")
    return tables


if __name__ == "__main__":
    main()
