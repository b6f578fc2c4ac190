"""Wall-clock timing of the tracking stages (thesis 6.3.2: latency per stage).

The trackers of :mod:`vreelab.optical` take a timer as a hook (``timer.time(stage)`` around
each stage) and keep no clock of their own; the live loop, the experiments and the benchmarks
pass this one.
"""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np


class StageTimer:
    """Wall-clock time per stage, ms, for every processed frame (set)."""

    # perf_counter: the highest-resolution monotonic clock, made for measuring durations.

    def __init__(self):
        self.samples = defaultdict(list)

    def time(self, stage: str):
        return _Timed(self.samples[stage])

    def summary(self) -> dict:
        """Per stage ``{"p50": ms, "p99": ms, "max": ms, "n": count}``."""
        out = {}
        for stage, values in self.samples.items():
            values = np.asarray(values)
            out[stage] = {"p50": float(np.percentile(values, 50)),
                          "p99": float(np.percentile(values, 99)), "max": float(values.max()),
                          "n": len(values)}
        return out


class _Timed:
    def __init__(self, sink):
        self.sink = sink

    def __enter__(self):
        self.start = time.perf_counter()

    def __exit__(self, *exc):
        self.sink.append(1000.0 * (time.perf_counter() - self.start))
