"""Markerless hand pose: the opening width of a hand in an RGB window (thesis 3.3, 4.4, 5.2.2).

The stages of the thesis' RGB tracker (Fig. 4.5), one module each:

* :mod:`~vreelab.hand.window`: the square window around the projected hand marker, sized
  by the hand's distance, and the thesis' circular mask;
* :mod:`~vreelab.hand.skin`: skin segmentation in YCbCr with fixed thresholds or a
  per-participant Gaussian colour model learned from the palm;
* :mod:`~vreelab.hand.pose`: palm centre and radius, fingertips, opening width and a
  scale-free openness in one window (:func:`estimate_hand_pose`);
* :mod:`~vreelab.hand.estimator`: :class:`HandPoseEstimator`, the same over a session,
  learning and updating the participant's skin colour;
* :mod:`~vreelab.hand.parameters`: :class:`HandPoseParameters`, shared by the stages;
* :mod:`~vreelab.hand.learned`: the learned backend (a hand-landmark network on the same
  window, the optional extra ``pip install -e .[learned]``), behind the same :class:`HandPose`.
"""

from .estimator import HandPoseEstimator, estimate_window_pose, search_hand_window, window_skin_model
from .learned import (
    BACKENDS,
    LEARNED_EXTRA,
    LearnedHandPose,
    LearnedHandPoseEstimator,
    finger_extension,
    hand_estimator,
    learned_available,
    pose_from_landmarks,
)
from .parameters import HandPoseParameters
from .pose import MAX_WINDOW_PX, HandPose, estimate_hand_pose, hand_component, skeleton_endpoints
from .skin import (
    SkinModel,
    SkinModelParameters,
    SkinThresholds,
    background_pixels,
    foreground_pixels,
    seed_pixels,
    seed_skin_model,
    segment_skin,
    to_ycrcb,
)
from .window import calibration_disc, circular_mask, cut_window, hand_window

__all__ = [
    "BACKENDS",
    "LEARNED_EXTRA",
    "MAX_WINDOW_PX",
    "HandPose",
    "HandPoseEstimator",
    "HandPoseParameters",
    "LearnedHandPose",
    "LearnedHandPoseEstimator",
    "SkinModel",
    "SkinModelParameters",
    "SkinThresholds",
    "background_pixels",
    "calibration_disc",
    "circular_mask",
    "cut_window",
    "estimate_hand_pose",
    "estimate_window_pose",
    "finger_extension",
    "foreground_pixels",
    "hand_component",
    "hand_estimator",
    "hand_window",
    "learned_available",
    "pose_from_landmarks",
    "search_hand_window",
    "seed_pixels",
    "seed_skin_model",
    "segment_skin",
    "skeleton_endpoints",
    "to_ycrcb",
    "window_skin_model",
]
