"""IMU + optical fusion per tracker (beyond the thesis, whose positions and orientations travel as
separate streams, Fig. 4.2): the alignment of each tracker's IMU to the optical world frame, and
a filter whose state the IMU propagates at its rate and the optical positions correct at their
capture times.

* :mod:`~vreelab.fusion.alignment`: the ENU-to-board rotation, the IMU-to-marker lever arm and
  the tracker's clock offset from a short recording;
* :mod:`~vreelab.fusion.trajectory`: a marker's path fitted to its blobs (no filter's lag), the
  alignment's optical positions;
* :mod:`~vreelab.fusion.filter`: the per-tracker error-state Kalman filter;
* :mod:`~vreelab.fusion.blend`: the filter's corrections spread over its next outputs (no jump).
"""

from .alignment import IMU_ALIGNMENT_VERSION, ImuAlignment, estimate_alignment, imu_alignment_from_json
from .filter import ENU_TO_BOARD, SKIP_REASONS, FusedPose, FusionFilter, FusionParameters
from .trajectory import Trajectory, fit_trajectory

__all__ = [
    "ENU_TO_BOARD",
    "IMU_ALIGNMENT_VERSION",
    "SKIP_REASONS",
    "FusedPose",
    "FusionFilter",
    "FusionParameters",
    "ImuAlignment",
    "Trajectory",
    "estimate_alignment",
    "fit_trajectory",
    "imu_alignment_from_json",
]
