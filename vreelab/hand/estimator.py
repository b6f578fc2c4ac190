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
        return update_each(self.update, windows, markers_px, expected_palm_radius_px)


def estimate_window_pose(window_bgr, valid=None, fixed_thresholds: bool = False,
                         params: HandPoseParameters | None = None, marker_px=None) -> HandPose:
    """The colour pipeline on one window without a session (a photo, ``handpose --box``).

    The skin colour is learned from what the window's centre holds and its rim does not
    (:func:`window_skin_model`: the window is centred on the hand); the palm is the disc near
    the window's centre and the rules of :func:`~vreelab.hand.estimate_hand_pose` without a
    marker apply.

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
        skin_model = window_skin_model(window_bgr, valid)
    return estimate_hand_pose(window_bgr, skin_model, marker_px, valid, params=params)


def window_skin_model(window_bgr, valid=None, skin_params: SkinModelParameters | None = None):
    """The skin model of a window centred on the hand (:func:`estimate_window_pose`).

    Learned from the pixels of the central disc (a sixth of the window side in radius: an adult
    palm, 0.09 of the window side, anywhere within a palm radius of the centre) that the window's
    rim does not explain (:func:`~vreelab.hand.skin.foreground_pixels`), and of those the ones the
    fixed thresholds accept when they are a third or more; with fewer than a tenth of the disc in
    the foreground (a hand the colour of its background), the disc's own main colour, as before.
    The fixed thresholds when there is nothing to learn from (a black centre).
    """
    ycrcb = skin.to_ycrcb(window_bgr)
    height, width = ycrcb.shape[:2]
    center = np.array([(width - 1) / 2, (height - 1) / 2])
    side = min(width, height)
    pixels = skin.foreground_pixels(ycrcb, center, side / 6, valid)
    disc = skin.seed_pixels(ycrcb, center, side / 6)
    try:
        if len(pixels) < 0.1 * len(disc):
            return seed_skin_model(window_bgr, prior=SkinThresholds(), params=skin_params)
        inside = SkinThresholds().classify(pixels[None]).ravel() > 0
        if inside.sum() >= max(10, len(pixels) / 3):
            pixels = pixels[inside]
        return SkinModel.fit(pixels, skin_params)
    except ValueError:
        return SkinThresholds()  # nothing bright enough to learn from


def search_hand_window(image_bgr, estimate, side_px: int | None = None, stride_fraction: float = 0.25):
    """The window of a whole image that holds the hand a user means, when no box is given.

    Square windows of ``side_px`` on a grid (a quarter of the side apart) are estimated; the
    window kept is the one whose hand is the most confident (ties: the palm nearest its window's
    centre), then centred again on that hand's segment (or, for a backend without a segment, its
    palm) and estimated once more, as a labelled box's window would be. With the learned
    backend's network as ``estimate`` it finds the hand of 11 of the 12 shipped photos; with
    the colour pipeline only 5 (a face or a wall looks as confident), so ``handpose`` uses the
    network for the search.

    Parameters
    ----------
    image_bgr : ndarray of shape (H, W, 3), uint8
    estimate : callable
        ``estimate(window_bgr, valid)`` -> HandPose (a backend).
    side_px : int, optional
        Default: 0.8 of the image's smaller side, even (480 px of an 800 x 600 photo, the
        photos' fixed window).
    stride_fraction : float
        Grid step over the side.

    Returns
    -------
    box : tuple of int or None
        (xmin, ymin, xmax, ymax), px; None when no window holds a hand.
    pose : HandPose or None
        The pose in that window.
    """
    from .window import cut_window

    height, width = image_bgr.shape[:2]
    side = side_px or max(16, 2 * round(0.4 * min(height, width)))
    step = max(1, round(stride_fraction * side))

    def starts(length):
        last = max(0, length - side)
        return sorted({*range(0, last + 1, step), last})

    best = None
    for y0 in starts(height):
        for x0 in starts(width):
            box = (x0, y0, x0 + side, y0 + side)
            window, valid = cut_window(image_bgr, box)
            pose = estimate(window, valid)
            if not pose.found:
                continue
            off = float(np.hypot(*(pose.palm_center - (side - 1) / 2)))
            key = (round(float(pose.confidence), 2), -off)
            if best is None or key > best[0]:
                best = (key, box, pose)
    if best is None:
        return None, None
    _, box, pose = best
    if pose.mask is not None and pose.mask.any():
        ys, xs = np.nonzero(pose.mask)
        center = np.array([(xs.min() + xs.max() + 1) / 2, (ys.min() + ys.max() + 1) / 2])
    else:
        center = pose.palm_center
    cx, cy = round(box[0] + center[0]), round(box[1] + center[1])
    half = side // 2
    box = (cx - half, cy - half, cx + half, cy + half)
    window, valid = cut_window(image_bgr, box)
    again = estimate(window, valid)
    return box, again


def update_each(update, windows, markers_px=None, expected_palm_radius_px=None) -> list[HandPose]:
    """``update(window, marker, expected_palm_radius_px=radius)`` over a sequence of windows, with
    markers and radii per window, or None for all."""
    n = len(windows)
    markers_px = [None] * n if markers_px is None else markers_px
    radii = [None] * n if expected_palm_radius_px is None else expected_palm_radius_px
    return [update(w, m, expected_palm_radius_px=r)
            for w, m, r in zip(windows, markers_px, radii, strict=True)]
