"""The hand pose over a session, with a skin model learned from the participant (thesis 5.2.2, 6.5).

The thesis segments every window with fixed thresholds; :class:`HandPoseEstimator`
learns the participant's skin colour (from a short calibration pose or from the palm of
the first confident frame) and updates it slowly from confident frames.
"""

from __future__ import annotations

import numpy as np

from .._state import check_state
from . import skin
from .parameters import HandPoseParameters
from .pose import HandPose, estimate_hand_pose, hand_component
from .skin import SkinModel, SkinModelParameters, SkinThresholds, seed_skin_model


class HandPoseEstimator:
    """Hand pose over a session, with a skin model learned from the participant.

    Until :meth:`calibrate` is called, the first frame in which the fixed
    thresholds find a confident hand seeds the model from its palm disc (the
    palm side of the marker, beyond the sweatband); from then on the model is
    used, and confident frames move it slowly (``SkinModelParameters.update_rate``).
    :meth:`state` and :meth:`from_state` save and restore what it has learned.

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
        self.reset()

    def reset(self) -> None:
        """Forget the participant: back to the fixed thresholds until a model is learned."""
        self.model: SkinModel | None = None

    def state(self) -> dict:
        """What the estimator has learned, as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``model``: the skin model's :meth:`SkinModel.state`, or None before one is learned.
        """
        return {"model": None if self.model is None else self.model.state()}

    def from_state(self, state: dict) -> HandPoseEstimator:
        """Continue from a state of :meth:`state`; returns self.

        The parameters stay this estimator's own, so
        ``HandPoseEstimator(params, skin_params).from_state(saved)`` continues exactly where
        the saved estimator (with the same parameters) stopped.

        Raises
        ------
        ValueError
            Naming the key that is missing or wrong.
        """
        check_state(state, "HandPoseEstimator", ("model",))
        saved = state["model"]
        self.model = None if saved is None else SkinModel.from_state(saved, self.skin_params)
        return self

    def calibrate(self, window_bgr, palm_px, radius_px) -> SkinModel:
        """Learn the skin colour from a calibration pose: a disc on the palm, px; and the
        confusing background colours from the window outside the segment on the palm."""
        self.model = skin.seed_skin_model(window_bgr, palm_px, radius_px, self.skin_params)
        ycrcb = skin.to_ycrcb(window_bgr)
        _raw, mask = skin.segment_skin(ycrcb, self.model, params=self.params)
        hand = hand_component(mask, np.asarray(palm_px, float), 0.0)
        if hand is not None:
            self.model = self.model.with_confusers(skin.background_pixels(ycrcb, hand, radius_px), rate=1.0)
        return self.model

    def update(self, window_bgr, marker_px=None, valid=None,
               expected_palm_radius_px: float | None = None) -> HandPose:
        """The hand pose in the next window; moves the skin model on a confident frame."""
        ycrcb = skin.to_ycrcb(window_bgr)
        classifier = self.model if (self.adaptive and self.model is not None) else self.thresholds
        pose = estimate_hand_pose(window_bgr, classifier, marker_px, valid, expected_palm_radius_px,
                                  self.params, ycrcb=ycrcb, cut_at_wrist=self.adaptive)
        if self.adaptive and pose.found and pose.confidence >= self.skin_params.min_confidence:
            pixels = skin.seed_pixels(ycrcb, pose.palm_center, 0.7 * pose.palm_radius_px)
            if self.model is None:
                self.model = SkinModel.fit(pixels, self.skin_params)
            else:
                self.model = self.model.updated(pixels)
            background = skin.background_pixels(ycrcb, pose.mask, pose.palm_radius_px, valid)
            self.model = self.model.with_confusers(background)
        return pose

    def update_batch(self, windows, markers_px=None, expected_palm_radius_px=None) -> list[HandPose]:
        """:meth:`update` over a sequence of windows (markers and radii per window, or None)."""
        n = len(windows)
        markers_px = [None] * n if markers_px is None else markers_px
        radii = [None] * n if expected_palm_radius_px is None else expected_palm_radius_px
        return [self.update(w, m, expected_palm_radius_px=r)
                for w, m, r in zip(windows, markers_px, radii, strict=True)]


def estimate_window_pose(window_bgr, valid=None, fixed_thresholds: bool = False,
                         params: HandPoseParameters | None = None, marker_px=None) -> HandPose:
    """The colour pipeline on one window without a session (a photo, ``handpose --box``).

    The skin colour is learned from a disc at the window's centre (where the hand is: the
    window is centred on it), restricted to the pixels the fixed thresholds accept when they
    are a third of it or more (:func:`~vreelab.hand.seed_skin_model`); a disc with nothing to
    learn from (black) falls back to the fixed thresholds.

    Parameters
    ----------
    window_bgr : ndarray of shape (H, W, 3), uint8
    valid : ndarray of shape (H, W), optional
        Nonzero where the window lies inside the image.
    fixed_thresholds : bool
        The thesis' fixed thresholds only.
    params : HandPoseParameters, optional
    marker_px : array_like of shape (2,), optional
        The marker in the window, px (default: the hand is looked for nearest the centre).

    Returns
    -------
    HandPose
    """
    skin_model = SkinThresholds()
    if not fixed_thresholds:
        try:
            skin_model = seed_skin_model(window_bgr, prior=SkinThresholds())
        except ValueError:
            skin_model = SkinThresholds()  # the window's centre is black: nothing to learn from
    return estimate_hand_pose(window_bgr, skin_model, marker_px, valid, params=params)
