"""Sensor timing: when each pixel of a frame was exposed (thesis Ch. 7: unsynchronised webcams).

A webcam's frame timestamp is the host's arrival time, not the exposure: the C920's rolling
shutter exposes line k ``k * line_time_s`` after line 0, for ``exposure_s``, and the frame
reaches the host ``timestamp_offset_s`` after line 0 started (clock offset plus delivery
delay). The camera file carries these four fields per camera; they are validated when the
file is read (:func:`vreelab.camera.load_cameras`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

READOUTS = ("rows", "columns", "columns-reversed")

# The camera file's fields of a camera's sensor timing.
TIMING_FIELDS = ("readout", "line_time_s", "exposure_s", "timestamp_offset_s")


@dataclass(frozen=True)
class SensorTiming:
    """A camera's shutter and clock, as the camera file stores them.

    Attributes
    ----------
    readout : str
        Order in which the rolling shutter exposes the image lines: ``"rows"`` (top to
        bottom), ``"columns"`` (left to right) or ``"columns-reversed"`` (a sensor rotated
        by 90 degrees).
    line_time_s : float
        Delay between the exposure starts of successive lines, s (0: global shutter).
    exposure_s : float
        Exposure time of a line, s.
    timestamp_offset_s : float
        Frame timestamp minus the exposure start of line 0, s (clock offset plus delivery).
    """

    readout: str = "rows"
    line_time_s: float = 0.0
    exposure_s: float = 0.0
    timestamp_offset_s: float = 0.0

    def __post_init__(self):
        if self.readout not in READOUTS:
            raise ValueError(f"readout: expected one of {READOUTS}, got {self.readout!r}")
        for name in TIMING_FIELDS[1:]:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("line_time_s", "exposure_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must not be negative, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        """The camera file's fields."""
        return {name: getattr(self, name) for name in TIMING_FIELDS}


def timing_from_dict(entry: dict, where: str = "camera") -> SensorTiming | None:
    """The sensor timing among a camera file entry's fields; None when it holds none of them.

    Raises
    ------
    ValueError
        Naming ``where`` and the field that is wrong.
    """
    present = {k: entry[k] for k in TIMING_FIELDS if k in entry}
    if not present:
        return None
    try:
        return SensorTiming(**present)
    except ValueError as exc:
        raise ValueError(f"{where}.{exc}") from None


def exposure_time(camera, timestamp_s: float, xy) -> np.ndarray:
    """When the pixels ``xy`` (N, 2) of a frame were exposed, on the timestamp clock, s.

    Without a sensor timing every pixel gets the frame's timestamp (a global-shutter camera
    with no known delay).

    Returns
    -------
    ndarray of shape (N,)
        Mid-exposure time of each pixel's line.
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    timing = camera.timing or SensorTiming()
    start = timestamp_s - timing.timestamp_offset_s
    if timing.readout == "rows":
        lines = xy[:, 1]
    elif timing.readout == "columns":
        lines = xy[:, 0]
    else:
        lines = camera.image_size[0] - 1 - xy[:, 0]
    return start + np.round(lines) * timing.line_time_s + 0.5 * timing.exposure_s


def frame_time(camera, timestamp_s: float) -> float:
    """Mid-exposure time of a frame's line at pixel (0, 0), s: the time that stands for the frame."""
    return float(exposure_time(camera, timestamp_s, [[0.0, 0.0]])[0])


def exposure_start(camera, timestamp_s: float) -> float:
    """When the exposure of the frame's line at pixel (0, 0) started, s."""
    exposure = camera.timing.exposure_s if camera.timing is not None else 0.0
    return frame_time(camera, timestamp_s) - 0.5 * exposure
