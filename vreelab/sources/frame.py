"""The events every source yields: a camera frame with its capture time (thesis 5.2), an IMU sample (5.2.3).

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


@dataclass(frozen=True, eq=False)
class ImuSample:
    """One sample of one inertial tracker (thesis 5.2.3), raw or already filtered.

    Attributes
    ----------
    tracker : int
        The tracker ID, 1-4 (left hand, left foot, right hand, right foot; the wire protocol's
        ``Quat:`` port is base + ID); 0 is the magnetometer-calibration tracker.
    timestamp_s : float
        When the sample was taken, s, on the host's monotonic clock (a tracker's own clock
        mapped to it).
    acc : ndarray of shape (3,), m/s^2, or None
    gyr : ndarray of shape (3,), rad/s, or None
    mag : ndarray of shape (3,), uT, or None
        Sensor axes, before any calibration; None in a sample that carries only a quaternion.
    quaternion : ndarray of shape (4,), or None
        (w, x, y, z) sensor to ENU, when the tracker sent its own orientation (``Quat:``).
    """

    tracker: int
    timestamp_s: float
    acc: np.ndarray | None = None
    gyr: np.ndarray | None = None
    mag: np.ndarray | None = None
    quaternion: np.ndarray | None = None
