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
    reach_fraction : float
        Farthest a hand reaches from its palm centre, palm radii: the middle fingertip of a
        straight hand lies half a palm length (46 mm) plus the middle finger (80 mm) from the palm
        centre, 3.2 radii of a 40 mm palm (the simulator's hand, after Winter's anthropometry);
        3.5 leaves a margin for spread fingers and a palm radius found a little small. What lies
        farther is cut off (something joined to the hand); 0 cuts nothing.
    palm_anchor_weight : float
        Without a marker (a photo's window centred on the hand), the palm is the inscribed disc
        that maximises its radius minus this times its distance to the window centre (0: the
        largest disc, the thesis' way). A face beside the hand has a disc about 1.7 times the
        palm's (72 mm against 40 mm) whose centre lies at least 3 palm radii from the hand's
        centre: any weight above 0.25 prefers the palm; 0.5 also keeps a palm 1.5 radii off the
        centre against such a face.
    max_finger_fraction : float
        Thickest a fingertip's part may be halfway between the palm circle and its end, palm
        radii (distance to its edge): a finger's radius is about 0.25 palm radii (10 mm against
        40 mm), two fingers held together 0.5; 0.6 keeps both and rejects a lump of a face or a
        body joined to the hand, or the curled fingers of a fist.
    cut_tip_fraction : float
        No fingertip lies within this many palm radii, along the hand's silhouette, of where its
        segment is cut rather than ends: the edge of the circle's part inside the image, and the
        reach cut (``reach_fraction``) where the piece cut off goes on (it leaves the view, is
        thicker than a finger or longer than one). A finger ends in a rounded tip inside the view,
        while a frame's edge, a strip, a bar or the forearm goes on out of it, and the thinned end
        of a part cut squarely lies up to its half breadth short of the cut: a forearm's near the
        wrist is about 30-35 mm (wrist breadth about 60-70 mm against a palm breadth of 80-90 mm,
        ANSUR-type hand anthropometry), 0.8-0.9 palm radii. 0.9; on the simulated confusers
        (:func:`vreelab.experiments.confuser_study`, 7 kinds, 5 tones x 20 windows each) 0.6, 0.9 and
        1.2 gave a mean AUC of 0.954, 0.957 and 0.955, fists read with two fingertips or more in
        5.1 %, 4.9 % and 4.9 % of the windows (0: no such rule).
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
    reach_fraction: float = 3.5
    palm_anchor_weight: float = 0.5
    max_finger_fraction: float = 0.6
    cut_tip_fraction: float = 0.9
    max_edge_fraction: float = 0.2
    border_fraction: float = 0.1

    def __post_init__(self):
        if not self.open_ratio > self.closed_ratio >= 1.0:
            raise ValueError("open_ratio, closed_ratio: expected open_ratio > closed_ratio >= 1")
        if self.window_radius_mm <= 0 or self.palm_radius_mm <= 0:
            raise ValueError("window_radius_mm, palm_radius_mm: expected positive lengths")
