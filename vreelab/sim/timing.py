"""Frame timing of unsynchronised webcams (thesis Ch. 7).

Each camera runs on its own free-running clock: its own frame phase, a small
rate error, a host-clock offset of its timestamps, timestamp jitter and
dropped frames. With three or more webcams on one USB host the thesis saw the
frame rate fluctuate; that is modelled as extra period jitter and drops for
each camera beyond the second on a host.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import SimParameters


@dataclass(frozen=True, eq=False)
class FrameSchedule:
    """When one camera's frames were exposed, and what its host stamped on them.

    Attributes
    ----------
    exposure_start_s : ndarray (F,)
        True time (simulation clock) when the first sensor line of frame k started its exposure.
    timestamp_s : ndarray (F,)
        The capture timestamp the host reports, s (its clock: offset plus jitter).
    delivered : ndarray (F,) bool
        False for dropped frames (exposed, never delivered).
    clock_offset_s : float
        Host clock minus simulation clock for this camera.
    """

    exposure_start_s: np.ndarray
    timestamp_s: np.ndarray
    delivered: np.ndarray
    clock_offset_s: float


def frame_schedule(
    duration_s: float,
    params: SimParameters,
    rng: np.random.Generator,
    cameras_on_host: int = 2,
    synchronised: bool = False,
) -> FrameSchedule:
    """Frame times of one camera over ``duration_s`` seconds.

    Parameters
    ----------
    duration_s : float
    params : SimParameters
    rng : numpy Generator
        Draws phase, rate error, offset, jitter and drops.
    cameras_on_host : int
        Webcams sharing this camera's USB host; from three on, the frame rate
        fluctuates (thesis Ch. 7). The thesis' final setup has two per host.
    synchronised : bool
        An ideal camera: phase 0, no jitter, no drops, no offset (for tests
        and for the ideal-case figures).
    """
    timing, period = params.timing, params.camera.frame_period_s
    if synchronised:
        starts = np.arange(0.0, duration_s, period)
        return FrameSchedule(starts, starts.copy(), np.ones(len(starts), bool), 0.0)
    crowding = max(0, cameras_on_host - 2)
    phase = rng.uniform(0, period)
    rate_error = rng.normal(0, 1e-4)  # assumed: crystal tolerance of about 100 ppm
    n = int(np.ceil((duration_s - phase) / period)) + 1
    periods = period * (1 + rate_error) + rng.normal(
        0, crowding * timing.crowding_period_jitter_s, n)
    periods = np.maximum(periods, 0.5 * period)
    starts = phase + np.concatenate([[0.0], np.cumsum(periods[:-1])])
    starts = starts[starts < duration_s]
    drop = timing.drop_probability + crowding * timing.crowding_drop_probability
    delivered = rng.random(len(starts)) >= drop
    offset = rng.uniform(0.0, timing.clock_offset_s)
    stamps = starts + offset + np.abs(rng.normal(0, timing.timestamp_jitter_s, len(starts)))
    return FrameSchedule(starts, stamps, delivered, float(offset))
