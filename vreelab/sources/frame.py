"""The frame: one camera image with its capture timestamp, as every source yields it (thesis 5.2).

The same event for every camera: an IR frame for the position tracker (thesis 5.2.1) and an
RGB frame, or the window of it that was read out, for the hand-pose stage (5.2.2).
"""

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
    origin : tuple of int
        Image coordinates (x, y) of ``image[0, 0]`` in the camera's full frame, px: (0, 0)
        for a full frame, the window's corner when only a window was read out.
    """

    camera: str
    index: int
    timestamp_s: float
    image: np.ndarray
    origin: tuple = (0, 0)
