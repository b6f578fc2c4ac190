"""The live loop's one clock (design: "One clock"): the host's monotonic clock, or a simulated one.

Real time: events are handled when the wall clock reaches their timestamp; a stage that falls
behind drops stale input and counts it. Lockstep: the clock is the newest event's timestamp,
every event is handled and nothing waits, so a run is deterministic (tests, replay, notebooks).
"""

from __future__ import annotations

import time


class RealTimeClock:
    """The host's monotonic clock, s (``t_us`` on the wire is this clock in microseconds)."""

    realtime = True

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, t: float) -> float:
        """Sleep until ``t``; returns how late the clock is then, s (0 when on time)."""
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        return max(0.0, time.monotonic() - t)


class LockstepClock:
    """A simulated clock that jumps to each event's time and never runs backwards."""

    realtime = False

    def __init__(self, start: float = 0.0):
        self.t = float(start)

    def now(self) -> float:
        return self.t

    def wait_until(self, t: float) -> float:
        self.t = max(self.t, float(t))
        return 0.0
