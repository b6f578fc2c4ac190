"""The inertial component: the orientation of each 9-DoF tracker (thesis 4.5, 5.1.2, 5.2.3, 6.2.3).

``mahony`` (the thesis' filter, Adafruit's Mahony AHRS), ``complementary`` (a complementary
filter with gyroscope-bias estimation and a gated magnetometer heading), ``magcal`` (hard- and
soft-iron calibration of the magnetometer, thesis 3.2.3, Fig. 3.9) and ``alignment`` (ENU to
the wall frame and each tracker's mounting on its limb). Quaternion helpers are in
:mod:`vreelab.rotations`, the orientation error metrics in :mod:`vreelab.metrics`.
"""

from ._sample import MIN_NORM_SQ
from .alignment import (
    ALIGNMENT_VERSION,
    T_POSE,
    Alignment,
    alignment_from_json,
    limb_orientations,
    mount_rotation_from_tpose,
    wall_rotation_from_edge,
)
from .complementary import (
    GRAVITY,
    SKIP_REASONS,
    ComplementaryFilter,
    ComplementaryParameters,
)
from .magcal import (
    FIELD_RANGE_UT,
    GAP_REGIONS,
    MAG_CALIBRATION_VERSION,
    MAX_HARD_IRON_UT,
    MAX_SOFT_IRON_CONDITION,
    MagAccumulator,
    MagCalibration,
    MagCalParameters,
    MagFit,
    fit_magnetometer,
    mag_calibration_from_json,
    sphere_coverage,
)
from .mahony import (
    MAHONY_SKIP_REASONS,
    MahonyFilter,
    MahonyParameters,
)

__all__ = [
    "ALIGNMENT_VERSION",
    "FIELD_RANGE_UT",
    "GAP_REGIONS",
    "GRAVITY",
    "MAG_CALIBRATION_VERSION",
    "MAHONY_SKIP_REASONS",
    "MAX_HARD_IRON_UT",
    "MAX_SOFT_IRON_CONDITION",
    "MIN_NORM_SQ",
    "SKIP_REASONS",
    "T_POSE",
    "Alignment",
    "ComplementaryFilter",
    "ComplementaryParameters",
    "MagAccumulator",
    "MagCalParameters",
    "MagCalibration",
    "MagFit",
    "MahonyFilter",
    "MahonyParameters",
    "alignment_from_json",
    "fit_magnetometer",
    "limb_orientations",
    "mag_calibration_from_json",
    "mount_rotation_from_tpose",
    "sphere_coverage",
    "wall_rotation_from_edge",
]
