"""The hand pose over a session, with a skin model learned from the participant (thesis 5.2.2, 6.5).

The thesis segments every window with fixed thresholds; :class:`HandPoseEstimator`
learns the participant's skin colour (from a short calibration pose or from the palm of
the first confident frame) and updates it slowly from confident frames.
"""

from __future__ import annotations

import numpy as np

from .parameters import HandPoseParameters
from .pose import HandPose, _hand_component, estimate_hand_pose
from .skin import (
    SkinModel,
    SkinModelParameters,
    SkinThresholds,
    _background_pixels,
    seed_pixels,
    seed_skin_model,
    segment_skin,
    to_ycrcb,
)


class HandPoseEstimator:
    """Hand pose over a session, with a skin model learned from the participant.

    Until :meth:`calibrate` is called, the first frame in which the fixed
    thresholds find a confident hand seeds the model from its palm disc (the
    palm side of the marker, beyond the sweatband); from then on the model is
    used, and confident frames move it slowly (``SkinModelParameters.update_rate``).

    Parameters
    ----------
    params : HandPoseParameters, optional
    skin_params : SkinModelParameters, optional
    adaptive : bool
        False: fixed thresholds only (the thesis' way).
    """

    def __init__(self, params: HandPoseParameters | None = None,
                 skin_params: SkinModelParameters | None = None, adaptive: bool = True):
        self.params = params or HandPoseParameters()
        self.skin_params = skin_params or SkinModelParameters()
        self.adaptive = adaptive
        self.thresholds = SkinThresholds()
        self.model: SkinModel | None = None

    def calibrate(self, window_bgr, palm_px, radius_px) -> SkinModel:
        """Learn the skin colour from a calibration pose: a disc on the palm, px; and the
        confusing background colours from the window outside the segment on the palm."""
        self.model = seed_skin_model(window_bgr, palm_px, radius_px, self.skin_params)
        ycrcb = to_ycrcb(window_bgr)
        _raw, mask = segment_skin(ycrcb, self.model, params=self.params)
        hand = _hand_component(mask, np.asarray(palm_px, float), 0.0)
        if hand is not None:
            self.model = self.model.with_confusers(_background_pixels(ycrcb, hand, radius_px), rate=1.0)
        return self.model

    def update(self, window_bgr, marker_px=None, valid=None,
               expected_palm_radius_px: float | None = None) -> HandPose:
        """The hand pose in the next window; moves the skin model on a confident frame."""
        ycrcb = to_ycrcb(window_bgr)
        skin = self.model if (self.adaptive and self.model is not None) else self.thresholds
        pose = estimate_hand_pose(window_bgr, skin, marker_px, valid, expected_palm_radius_px,
                                  self.params, ycrcb=ycrcb, cut_at_wrist=self.adaptive)
        if self.adaptive and pose.found and pose.confidence >= self.skin_params.min_confidence:
            pixels = seed_pixels(ycrcb, pose.palm_center, 0.7 * pose.palm_radius_px)
            if self.model is None:
                self.model = SkinModel.fit(pixels, self.skin_params)
            else:
                self.model = self.model.updated(pixels)
            self.model = self.model.with_confusers(_background_pixels(ycrcb, pose.mask, pose.palm_radius_px,
                                                                      valid))
        return pose

    def update_batch(self, windows, markers_px=None, expected_palm_radius_px=None) -> list[HandPose]:
        """:meth:`update` over a sequence of windows (markers and radii per window, or None)."""
        n = len(windows)
        markers_px = [None] * n if markers_px is None else markers_px
        radii = [None] * n if expected_palm_radius_px is None else expected_palm_radius_px
        return [self.update(w, m, expected_palm_radius_px=r)
                for w, m, r in zip(windows, markers_px, radii, strict=True)]
