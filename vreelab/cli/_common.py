"""What every command shares: exit codes, the one-line failure, JSON printing, argument types."""

from __future__ import annotations

import argparse
import json

import numpy as np

EXIT_BAD_INPUT = 2
#: A bug in the toolkit (reported in one line; ``VREELAB_DEBUG=1`` shows the traceback).
EXIT_INTERNAL = 3
#: Stopped by Ctrl-C (the shell's 128 + SIGINT).
EXIT_STOPPED = 130
#: Longest duration a command accepts, s (a year; beyond, the clocks' sleep overflows).
MAX_SECONDS = 3.2e7


class CommandError(Exception):
    """A failure to report as one line and a non-zero exit code.

    Parameters
    ----------
    message : str
    code : int
        Exit code (default :data:`EXIT_BAD_INPUT`; :data:`EXIT_STOPPED` for a command stopped by
        Ctrl-C, whose message says how far it got and what it kept).
    result : dict, optional
        What was computed before the failure, printed with ``--json``.
    """

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT, result: dict | None = None):
        super().__init__(message)
        self.code = code
        self.result = result


def print_json(result: dict) -> None:
    """One strict JSON object: non-finite numbers (no JSON value) become null."""
    print(json.dumps(_finite(result), default=_json_default, allow_nan=False))


def _finite(value):
    if isinstance(value, dict):
        return {key: _finite(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def add_json(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout instead of the summary (default: off)")


# --- argument types: a bad value is argparse's one usage error, exit code 2 ----------


def positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not np.isfinite(value) or value <= 0 or value > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"expected a positive duration up to {MAX_SECONDS:g} s, "
                                         f"got {text!r}")
    return value


def seed(text: str) -> int:
    """A seed of the simulator: a whole number from 0 (numpy's generators take no negative seed)."""
    return _whole_number(text, 0, "a whole number from 0")


def _positive(text: str, what: str, positive: str) -> float:
    """A finite number above 0 (``what``: what the option holds, ``positive``: the refusal's words)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected {positive}, got {text!r}")
    return value


def positive_rate(text: str) -> float:
    return _positive(text, "a rate in Hz", "a positive rate")


def positive_length_mm(text: str) -> float:
    return _positive(text, "a length in mm", "a positive length in mm")


def host_port(text: str) -> tuple:
    host, colon, port = text.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, e.g. 127.0.0.1:2000, got {text!r}")
    return host, int(port)


def port_range(text: str) -> tuple:
    first, _, last = text.partition("-")
    try:
        ports = tuple(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port or a range such as 2005-2008, "
                                         f"got {text!r}") from None
    if not ports:
        raise argparse.ArgumentTypeError(f"empty port range {text!r}")
    return ports


def view_error_threshold(text: str) -> float | None:
    if text.lower() in ("none", "0", "off"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of pixels or none, got {text!r}") from None
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text!r}")
    return value or None


def subpix_window(text: str) -> int | str:
    return text if text == "auto" else _whole_number(text, 1, "a whole number from 1, or auto")


def _whole_number(text: str, minimum: int, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return value


def box(text: str) -> tuple[int, int, int, int]:
    """``xmin,ymin,xmax,ymax`` in px, rounded; the window's own limits are the hand package's."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected xmin,ymin,xmax,ymax in px, got {text!r}")
    xmin, ymin, xmax, ymax = (round(v) for v in values)
    return xmin, ymin, xmax, ymax
