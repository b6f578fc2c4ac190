"""The frame: one camera image with its capture timestamp, as every source yields it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Frame:
    """One image of one camera.

    Attributes
    ----------
    camera : str
        Camera name, as in the camera file.
    index : int
        Frame number of that camera, counting from 0 (gaps where frames were dropped).
    timestamp_s : float
        Capture timestamp of the host, s (monotonic clock).
    image : ndarray
        (H, W) uint8 for IR, (H, W, 3) BGR uint8 for RGB.
    """

    camera: str
    index: int
    timestamp_s: float
    image: np.ndarray
