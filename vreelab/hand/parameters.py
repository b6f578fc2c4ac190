"""The parameters of the hand-pose stages (thesis 5.2.2): one frozen dataclass that the window,
the segmentation and the pose share (lengths in mm, fractions of the window side)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HandPoseParameters:
    """Parameters of the hand-pose stages (lengths in mm, fractions of the window side).

    Attributes
    ----------
    window_radius_mm : float
        Half the window's side at the hand, mm: a hand reaches about 190 mm from the
        wrist (0.108 of body height, Winter's anthropometry) and the marker stands
        50 mm off the wrist, so 220 mm keeps an open hand inside the circular mask.
    palm_radius_mm : float
        Expected palm radius (inscribed circle of the palm), mm: half an adult palm
        breadth of about 80-85 mm (assumed); only used for the plausibility of a
        found palm when the hand's distance is known.
    palm_radius_tolerance : float
        A found palm radius more than this factor off the expected one is no hand.
    morphology_fraction : float
        Side of the opening/closing kernel over the window side (odd, at least 3 px).
    min_palm_radius_fraction, max_palm_radius_fraction : float
        Smallest and largest palm radius over the window side; outside them the window
        holds no hand (the thesis' window is about 440 mm wide at the hand, a palm radius
        about 0.09 of it; a segment that fills the window is background).
    thinning_radius_px : float
        The segment is thinned at a resolution reduced by an integer factor that keeps
        the palm radius at least this (fingers then stay several pixels wide); thinning
        cost grows with the area, and a finer skeleton finds no other endpoints.
    finger_opening_fraction : float
        Radius of the opening before thinning over the palm radius: a finger is about
        0.2-0.24 palm radii thick (radius, assumed from hand proportions), so 0.15 keeps
        every finger and removes narrower strips; 0 thins the segment as it is.
    tip_merge_fraction : float
        Endpoints closer than this times the palm radius are one fingertip.
    closed_ratio, open_ratio : float
        Fingertip distance over palm radius of a curled and of a straight finger
        (assumed from hand proportions: knuckles of a fist about 1.3 palm radii
        from the palm centre, the tips of straight long fingers about 2.6 to 3).
    fingers : int
        Fingers of a hand; those not found count as closed in ``openness``.
    calibration_offset_mm : tuple of float
        The calibration pose (an open hand held upright, its back to the cameras):
        where the palm's centre is from the marker on the back of the wrist, mm,
        world (60 mm up, 50 mm towards the wall; assumed from hand proportions).
    calibration_radius_mm : float
        Radius of the disc on the palm the skin colour is learned from, mm.
    wrist_margin_fraction : float
        With the wrist cut (``estimate_hand_pose(..., cut_at_wrist=True)``), how far past
        the marker's line the hand may reach, palm radii: the marker stands about 50 mm
        off the back of the wrist, so wrist skin shows a little beyond its image. 0.3 is
        the smallest margin that leaves the medium tones' IoU on the simulated hand as it
        was without the cut (0.2 loses 0.002, 0 loses 0.015).
    max_edge_fraction : float
        Largest fraction of the circular mask's edge a hand's segment covers: only the
        forearm leaves the circle, about 70 mm wide (assumed) against the circle's 1380 mm
        (0.05; 0.2 leaves room for an oblique or wide crossing and a wrist band). A segment
        covering more holds background that the skin model accepts.
    border_fraction : float
        With a skin model, such a segment is found again after learning the colours of the
        circle's outer ring (this fraction of its radius wide) as background
        (:meth:`vreelab.hand.SkinModel.with_confusers`; the skin's own core colours stay skin).
    """

    window_radius_mm: float = 220.0
    palm_radius_mm: float = 40.0
    palm_radius_tolerance: float = 2.0
    morphology_fraction: float = 1.0 / 80.0
    min_palm_radius_fraction: float = 0.03
    max_palm_radius_fraction: float = 0.25
    thinning_radius_px: float = 12.0
    finger_opening_fraction: float = 0.15
    tip_merge_fraction: float = 0.3
    closed_ratio: float = 1.3
    open_ratio: float = 2.6
    fingers: int = 5
    calibration_offset_mm: tuple = (0.0, 60.0, -50.0)
    calibration_radius_mm: float = 22.0
    wrist_margin_fraction: float = 0.3
    max_edge_fraction: float = 0.2
    border_fraction: float = 0.1

    def __post_init__(self):
        if not self.open_ratio > self.closed_ratio >= 1.0:
            raise ValueError("open_ratio, closed_ratio: expected open_ratio > closed_ratio >= 1")
        if self.window_radius_mm <= 0 or self.palm_radius_mm <= 0:
            raise ValueError("window_radius_mm, palm_radius_mm: expected positive lengths")
