"""``receive``: the game-engine stand-in on the protocol's ports (thesis 5.3, 6.4.2)."""

from __future__ import annotations

from ..conventions import BASE_PORT
from ..net import DEFAULT_BIND, DEFAULT_PORTS, PORTS, Receiver
from ._common import CommandError, add_json, port_range, positive_seconds
from ._progress import Progress, wait_with_progress


def add_parser(subparsers) -> None:
    about = (f"the game-engine stand-in: receive every stream on ports {min(PORTS)}-{max(PORTS)} and count "
             "loss, reordering, malformed datagrams, rate and latency")
    parser = subparsers.add_parser("receive", help=about, description=about)
    parser.add_argument("--bind", default=DEFAULT_BIND,
                        help="address to listen on (default: %(default)s, this host only; 0.0.0.0: all)")
    parser.add_argument("--seconds", type=positive_seconds, default=10.0,
                        help="how long to receive, s (default: %(default)s)")
    parser.add_argument("--ports", type=port_range, default=None,
                        help=f"the protocol's ports to listen for, e.g. 2005-2008 "
                             f"(default: {min(PORTS)}-{max(PORTS)})")
    parser.add_argument("--base-port", type=int, default=BASE_PORT,
                        help=f"bind port {BASE_PORT}'s stream here and the others at the same offsets "
                             "(default: %(default)s)")
    parser.add_argument("--allow", nargs="+", default=None, metavar="ADDRESS",
                        help="accept datagrams only from these sender addresses (default: any)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    receiver = Receiver(bind=args.bind, ports=args.ports or DEFAULT_PORTS, allow=args.allow,
                        base_port=args.base_port)
    if not receiver.bound_ports:
        receiver.close()
        raise CommandError("; ".join(receiver.errors.values()))
    interrupted = False
    with receiver, Progress("receive", "s") as progress:
        try:
            wait_with_progress(args.seconds, progress)
        except KeyboardInterrupt:
            interrupted = True  # the statistics until then are the summary
    result = receiver.summary()
    if interrupted:
        result["interrupted"] = True
    lines = [f"received on {args.bind} for {result['seconds']:.1f} s:",
             f"  {'port':>5s} {'stream':18s} {'received':>8s} {'lost':>6s} {'dup':>5s} {'reord':>5s} "
             f"{'malformed':>9s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s}"]
    for port, figures in result["ports"].items():
        latency = figures["latency_ms"]
        lines.append(f"  {port:>5s} {figures['stream']:18s} {figures['received']:8d} {figures['lost']:6d} "
                     f"{figures['duplicated']:5d} {figures['reordered']:5d} "
                     f"{figures['malformed']['total']:9d} {figures['rate_hz']:8.1f} "
                     f"{latency.get('p50', float('nan')):7.2f} {latency.get('p99', float('nan')):7.2f}")
    if receiver.errors:
        raise CommandError("; ".join(receiver.errors.values()) + " (the other ports were received)",
                           result=result)
    return result, "\n".join(lines)
