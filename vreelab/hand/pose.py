"""The hand pose in one window: palm, fingertips, opening width (thesis 5.2.2, Fig. 5.24, 6.5).

:func:`estimate_hand_pose` runs the thesis' stages on one window (:mod:`~vreelab.hand.window`):

1. skin segmentation (:func:`~vreelab.hand.segment_skin`); with a skin model, a segment
   over much of the circle's edge holds background: the rim's colours are learned as
   confusers and the window segmented again;
2. palm centre and radius from the distance transform; arm direction from the
   palm centre to the marker;
3. fingertips: endpoints of the thinned hand, rotated by the arm direction,
   those above the palm centre that end a finger-like part within a finger's reach of the palm
   along the hand, away from where the segment is cut (the window's edge, the image's border,
   the reach cut where what is cut off goes on: a frame's edge, a strip, the forearm);
4. opening width (the thesis' definition: median distance palm centre to
   fingertip minus palm radius, px) and ``openness`` in [0, 1], a scale-free
   figure (distances over the palm radius) that does not depend on how far the
   hand is from the camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from skimage.graph import MCP_Geometric
from skimage.morphology import skeletonize

from .parameters import HandPoseParameters
from .skin import SkinModel, SkinThresholds, _border_pixels, segment_skin, to_ycrcb
from .window import _check_window, _circle, _circle_edge, _valid_mask

_EMPTY_POINTS = np.zeros((0, 2))
_EMPTY_POINTS.setflags(write=False)

@dataclass(frozen=True, eq=False)
class HandPose:
    """The hand in one window.

    Attributes
    ----------
    found : bool
        False: the window holds no hand; then width and openness are NaN.
    opening_width_px : float
        Median distance palm centre to fingertip minus palm radius, px (thesis 5.2.2);
        0 when the hand is found without fingertips (a fist).
    openness : float
        0 (fist) to 1 (fully open), scale free; NaN without a hand.
    confidence : float
        In [0, 1]; 0 without a hand.
    palm_center : ndarray of shape (2,)
        px, window coordinates (x, y); NaN without a hand.
    palm_radius_px : float
    fingertips : ndarray of shape (K, 2)
        px, window coordinates, farthest from the palm centre first.
    arm_direction : ndarray of shape (2,)
        Unit vector from the palm centre towards the arm (the marker).
    mask : ndarray of shape (H, W), uint8 0/1
        The hand's segment (after morphology, circular mask and component choice);
        without a hand, the segment that was rejected (or nothing).
    skin : ndarray of shape (H, W), uint8 0/1
        The raw skin classification.
    skeleton : ndarray of shape (H, W), uint8 0/1 or None
    endpoints : ndarray of shape (E, 2)
        All endpoints of the skeleton, px.
    """

    found: bool
    opening_width_px: float = float("nan")
    openness: float = float("nan")
    confidence: float = 0.0
    palm_center: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    palm_radius_px: float = float("nan")
    fingertips: np.ndarray = field(default_factory=lambda: _EMPTY_POINTS)
    arm_direction: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    mask: np.ndarray | None = None
    skin: np.ndarray | None = None
    skeleton: np.ndarray | None = None
    endpoints: np.ndarray = field(default_factory=lambda: _EMPTY_POINTS)

    def to_dict(self) -> dict:
        """The CLI's JSON fields (``openness`` None without a hand)."""
        found = self.found
        return {
            "opening_width_px": float(self.opening_width_px) if found else None,
            "palm_center": self.palm_center.tolist() if found else None,
            "palm_radius_px": float(self.palm_radius_px) if found else None,
            "fingertips": self.fingertips.tolist(),
            "openness": float(self.openness) if found else None,
            "confidence": float(self.confidence),
        }


def skeleton_endpoints(skeleton: np.ndarray) -> np.ndarray:
    """Endpoints (pixels with exactly one 8-neighbour) of a thinned mask (H, W) 0/1 -> (E, 2) x, y."""
    neighbours = cv2.filter2D(skeleton, cv2.CV_8U, np.ones((3, 3), np.float32),
                              borderType=cv2.BORDER_CONSTANT)
    ys, xs = np.nonzero((neighbours == 2) & (skeleton > 0))
    return np.column_stack([xs, ys]).astype(float)


def estimate_hand_pose(window_bgr: np.ndarray, skin=None, marker_px=None, valid=None,
                       expected_palm_radius_px: float | None = None,
                       params: HandPoseParameters | None = None, ycrcb=None,
                       cut_at_wrist: bool = False) -> HandPose:
    """The hand pose in one window (thesis 5.2.2, Fig. 5.23, 5.24).

    Parameters
    ----------
    window_bgr : ndarray of shape (H, W, 3), uint8
        The window, BGR.
    skin : SkinThresholds or SkinModel, optional
        The skin classifier (default: the fixed thresholds).
    marker_px : array_like of shape (2,), optional
        The hand marker in window coordinates, px: the hand is the skin segment
        nearest to it, and the arm points from the palm centre to it. Without a
        marker (photos): the segment nearest the window centre, and the arm
        towards where the segment leaves the circular mask (else downwards).
    valid : ndarray of shape (H, W), optional
        Nonzero where the window lies inside the image (see :func:`~vreelab.hand.cut_window`).
    expected_palm_radius_px : float, optional
        The palm radius a hand at the marker's distance has; a palm far off it is no hand.
    params : HandPoseParameters, optional
    ycrcb : ndarray of shape (H, W, 3), optional
        The window already converted by :func:`to_ycrcb`.

    Returns
    -------
    HandPose
        At most ``params.fingers`` fingertips (the farthest). No hand when the segment
        covers much of the edge of the circle's part inside the image (with a skin model),
        passes through the circle (leaves it in two places along a straight run), or its
        palm is too small or too large for the circle's part inside the image. Without a
        marker (a window centred on the hand) the first two are judged on the part of the
        segment within the hand's reach of its palm (``params.reach_fraction``): a face, an arm
        or a wall joined to the hand is cut off first.

    Raises
    ------
    ValueError
        An empty or non-(H, W, 3) uint8 window, or one under 16 px; a ``valid`` of another
        shape; a non-finite ``marker_px``; an ``expected_palm_radius_px`` not positive and finite.
    """
    params = params or HandPoseParameters()
    skin = skin if skin is not None else SkinThresholds()
    _check_window(window_bgr)
    height, width = window_bgr.shape[:2]
    if ycrcb is None and max(height, width) <= MAX_WINDOW_PX:
        ycrcb = to_ycrcb(window_bgr)
    side = min(height, width)
    if side < 16:
        raise ValueError(f"window: expected at least 16 x 16 px, got {width} x {height}")
    if marker_px is not None:
        marker_px = np.asarray(marker_px, float).reshape(2)
        if not np.all(np.isfinite(marker_px)):
            raise ValueError(f"marker_px: expected finite coordinates, got {marker_px.tolist()}")
    if expected_palm_radius_px is not None:
        expected_palm_radius_px = float(expected_palm_radius_px)
        if not (np.isfinite(expected_palm_radius_px) and expected_palm_radius_px > 0):
            raise ValueError(f"expected_palm_radius_px: expected a positive finite radius, got "
                             f"{expected_palm_radius_px}")
    valid = _valid_mask(valid, window_bgr.shape)
    if valid is not None and valid.all():
        valid = None
    if max(height, width) > MAX_WINDOW_PX:
        # A scaled copy: the estimate's cost grows with the area (an 8000 px window took 50 s).
        return _estimate_scaled(window_bgr, skin, marker_px, valid, expected_palm_radius_px, params,
                                cut_at_wrist)
    raw, mask = segment_skin(ycrcb, skin, valid, params)
    anchor = np.array([(width - 1) / 2, (height - 1) / 2]) if marker_px is None else marker_px
    # The palm-size limits hold for the part of the circle inside the image: a segment that
    # fills a window mostly outside the image is background too.
    side = _valid_side(valid, side)
    min_radius = params.min_palm_radius_fraction * side
    component = hand_component(mask, anchor, np.pi * min_radius ** 2)
    # A window centred on the hand (no marker): what is joined to the hand is cut off beyond its
    # reach first, and the rules on the circle's edge judge what is left.
    centred = marker_px is None and params.palm_anchor_weight > 0 and params.reach_fraction > 0
    if (component is not None and isinstance(skin, SkinModel)
            and _edge_fraction(component, valid) > params.max_edge_fraction):
        # The model also accepts the background that surrounds the hand: the circle's rim
        # is background but for the arm, so its colours are confusers; segment once more.
        retry = skin.with_confusers(_border_pixels(ycrcb, valid, params.border_fraction))
        if retry is not skin:
            raw, mask = segment_skin(ycrcb, retry, valid, params)
            component = hand_component(mask, anchor, np.pi * min_radius ** 2)
        if (not centred and component is not None
                and _edge_fraction(component, valid) > params.max_edge_fraction):
            return HandPose(False, skin=raw, mask=component)
    if not centred and component is not None and _passes_through(component, valid):
        # Only the forearm leaves the circle: a segment that leaves it in two separate places
        # along a straight run is an arm passing through or a skin-coloured stripe, no hand.
        return HandPose(False, skin=raw, mask=component)
    if component is not None and cut_at_wrist and marker_px is not None:
        component = _cut_at_wrist(component, anchor, params.wrist_margin_fraction)
    if component is None:
        return HandPose(False, skin=raw, mask=np.zeros_like(mask))
    # Distance transform and thinning on the segment's bounding box with a background rim.
    bx, by, bw, bh = cv2.boundingRect(component)
    crop = np.zeros((bh + 2, bw + 2), np.uint8)
    crop[1:-1, 1:-1] = component[by:by + bh, bx:bx + bw]
    distance = _distance_transform(crop)
    if marker_px is None and params.palm_anchor_weight > 0:
        # Without a marker the window is centred on the hand: the palm is the large inscribed disc
        # near the centre, not the largest one of the segment (a face or a body joined to the hand
        # has a larger one farther away).
        px, py, radius = _palm_near(distance, anchor - (bx - 1, by - 1), params.palm_anchor_weight)
    else:
        _, radius, _, (px, py) = cv2.minMaxLoc(distance)
    # Where the segment is cut rather than ends (crop px, 0/1): a finger ends in a rounded tip inside
    # the view, so an endpoint at a cut is the end of something that goes on beyond it.
    cuts = np.zeros_like(crop)
    edge = None
    if params.cut_tip_fraction > 0:
        # The edge of the circle's part inside the image: the circular mask cuts what leaves the
        # window (the forearm, a frame's edge, a strip; the window keeps an open hand's fingertips
        # inside it, ``window_radius_mm``), the image's border what leaves the view.
        band = _edge_band(component.shape[:2], valid)
        edge = np.zeros_like(crop)
        edge[1:-1, 1:-1] = band[by:by + bh, bx:bx + bw]
    if params.reach_fraction > 0 and radius > 0:
        # Nothing of a hand lies farther from the palm centre than its longest finger reaches: what
        # does is something else joined to it (a face, the other hand, a wall of skin's colour).
        before = crop
        crop, distance = _within_reach(crop, distance, (px, py), params.reach_fraction * radius)
        if edge is not None and crop is not before:
            cuts |= _reach_cuts(before, crop, (px, py), radius, edge, params)
        component = np.zeros_like(component)
        component[by:by + bh, bx:bx + bw] = crop[1:-1, 1:-1]
    if centred and (_edge_fraction(component, valid) > params.max_edge_fraction
                    or _passes_through(component, valid)):
        return HandPose(False, skin=raw, mask=component)
    px, py = px + bx - 1, py + by - 1
    center = np.array([px, py], float)
    plausible = 1.0
    if expected_palm_radius_px is not None:
        ratio = radius / expected_palm_radius_px
        if not 1 / params.palm_radius_tolerance <= ratio <= params.palm_radius_tolerance:
            return HandPose(False, skin=raw, mask=component)
        plausible = float(np.exp(-0.5 * (np.log(ratio) / np.log(params.palm_radius_tolerance)) ** 2))
    if not min_radius <= radius <= params.max_palm_radius_fraction * side:
        return HandPose(False, skin=raw, mask=component)
    arm = _arm_direction(component, center, None if marker_px is None else anchor)
    shape_crop = crop
    if params.finger_opening_fraction > 0:
        # Opening at the fingers' scale: anything narrower than a finger (a thin strip of
        # background joined to the hand) is no finger and would end in a false endpoint.
        k = 2 * int(params.finger_opening_fraction * radius) + 1
        if k >= 3:
            disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
            _, parts = cv2.connectedComponents(cv2.morphologyEx(crop, cv2.MORPH_OPEN, disc), connectivity=8)
            label = parts[py - by + 1, px - bx + 1]
            if label > 0:
                shape_crop = (parts == label).astype(np.uint8)
    skeleton, endpoints = _thin(shape_crop, component.shape, (bx - 1, by - 1),
                                max(1, int(radius // params.thinning_radius_px)))
    # At most ``params.fingers`` tips, the farthest: the width and the openness use the same ones.
    # A finger's thickness is measured on the silhouette, holes filled: the threads of a segment
    # full of holes (a fist whose highlights the skin model missed) are no fingers.
    if edge is not None:
        cuts |= edge & crop
    silhouette = _filled(crop)
    tips = _fingertips(endpoints, center, radius, arm, params, _distance_transform(silhouette),
                       (bx - 1, by - 1), cuts if cuts.any() else None, silhouette)[:params.fingers]
    distances = np.hypot(*(tips - center).T) if len(tips) else np.zeros(0)
    width_px = float(np.median(distances) - radius) if len(tips) else 0.0
    extension = np.clip((distances / radius - params.closed_ratio)
                        / (params.open_ratio - params.closed_ratio), 0.0, 1.0)
    openness = float(np.sum(extension) / params.fingers)
    # Confidence: how much of the palm disc the raw classification calls skin (a clean
    # segment near 1), times the plausibility of the palm's size.
    r = max(1, int(radius))
    x0, y0 = max(int(px) - r, 0), max(int(py) - r, 0)
    box = raw[y0:int(py) + r + 1, x0:int(px) + r + 1]
    disc = np.zeros_like(box)
    cv2.circle(disc, (int(px) - x0, int(py) - y0), r, 1, thickness=-1)
    clean = float(np.count_nonzero(box & disc)) / max(1.0, float(np.count_nonzero(disc)))
    return HandPose(True, width_px, openness, clean * plausible, center, float(radius), tips, arm,
                    component, raw, skeleton, endpoints)


#: A window with a longer side is estimated on a copy scaled down to this side.
MAX_WINDOW_PX = 1024


def _estimate_scaled(window_bgr, skin, marker_px, valid, expected_palm_radius_px, params, cut_at_wrist):
    """:func:`estimate_hand_pose` on a copy of a large window scaled to ``MAX_WINDOW_PX``; lengths
    and positions scaled back to the window's pixels, the masks back to its size."""
    height, width = window_bgr.shape[:2]
    scale = MAX_WINDOW_PX / max(height, width)
    size = (max(16, round(width * scale)), max(16, round(height * scale)))
    sx, sy = size[0] / width, size[1] / height
    factor = np.array([sx, sy])
    small = cv2.resize(window_bgr, size, interpolation=cv2.INTER_AREA)
    small_valid = None if valid is None else cv2.resize(valid, size, interpolation=cv2.INTER_NEAREST)
    # Pixel centres: x_small + 0.5 = (x + 0.5) * s.
    small_marker = None if marker_px is None else (marker_px + 0.5) * factor - 0.5
    small_radius = None if expected_palm_radius_px is None else expected_palm_radius_px * min(sx, sy)
    pose = estimate_hand_pose(small, skin, small_marker, small_valid, small_radius, params,
                              cut_at_wrist=cut_at_wrist)
    s = 0.5 * (sx + sy)

    def back(points):
        return (np.asarray(points, float) + 0.5) / factor - 0.5

    def grow(mask):
        return None if mask is None else cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)

    if not pose.found:
        return HandPose(False, skin=grow(pose.skin), mask=grow(pose.mask))
    return HandPose(True, pose.opening_width_px / s, pose.openness, pose.confidence, back(pose.palm_center),
                    pose.palm_radius_px / s, back(pose.fingertips).reshape(-1, 2), pose.arm_direction,
                    grow(pose.mask), grow(pose.skin), grow(pose.skeleton),
                    back(pose.endpoints).reshape(-1, 2))


def hand_component(mask, anchor, min_area):
    """The connected segment nearest ``anchor`` among those of at least ``min_area`` px.

    Parameters
    ----------
    mask : ndarray of shape (H, W), uint8 0/1
        A skin segmentation (:func:`~vreelab.hand.skin.segment_skin`).
    anchor : array_like of shape (2,)
        x, y, window px: the marker, or a point on the palm.
    min_area : float
        Smallest segment that counts, px^2.

    Returns
    -------
    ndarray of shape (H, W), uint8 0/1, or None
        The segment (8-connected); None when no segment is large enough.
    """
    # Labelling only the mask's bounding box gives the same segments at a fraction of the cost.
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw == 0:
        return None
    _n, labels, stats, _ = cv2.connectedComponentsWithStats(mask[by:by + bh, bx:bx + bw], connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_area
    big[0] = False
    if not big[1:].any():
        return None
    # The squared distance of every pixel of a large segment to the anchor, the first smallest
    # in row-major order (the same numbers, row and column terms summed per pixel).
    dx2 = (np.arange(bx, bx + bw) - anchor[0]) ** 2
    dy2 = (np.arange(by, by + bh) - anchor[1]) ** 2
    distance2 = np.add.outer(dy2, dx2)
    distance2[~big[labels]] = np.inf
    nearest = np.unravel_index(np.argmin(distance2), distance2.shape)
    component = np.zeros_like(mask)
    component[by:by + bh, bx:bx + bw] = labels == labels[nearest]
    return component


def _filled(crop):
    """A segment's crop (with its background rim) with its holes filled: the hand's silhouette."""
    outside = crop.copy()
    mask = np.zeros((crop.shape[0] + 2, crop.shape[1] + 2), np.uint8)
    cv2.floodFill(outside, mask, (0, 0), 2)
    return (outside != 2).view(np.uint8)


def _palm_near(distance, anchor, weight):
    """The palm's inscribed disc near ``anchor``: chosen as the pixel (x, y) of a distance transform
    (H, W), among those at least half its maximum, that maximises its distance minus ``weight``
    times its distance to the anchor, then moved
    to the largest distance within that disc; its x, y and distance."""
    h, w = distance.shape
    dx2 = (np.arange(w) - anchor[0]) ** 2
    dy2 = (np.arange(h) - anchor[1]) ** 2
    score = distance - weight * np.sqrt(np.add.outer(dy2, dx2)).astype(np.float32)
    # Only discs at least half the largest count: a face's or a body's disc is at most about twice
    # a palm's (72 mm and 70 mm against 40 mm); smaller ones are fingers or threads of the segment.
    score[distance < 0.5 * float(distance.max())] = -np.inf
    y, x = np.unravel_index(np.argmax(score), score.shape)
    # The weight only chooses the disc: its centre is the largest disc's within it (the anchor
    # would otherwise pull the palm centre towards itself).
    for _ in range(3):
        r = float(distance[y, x])
        near = (np.arange(h)[:, None] - y) ** 2 + (np.arange(w)[None, :] - x) ** 2 <= r * r
        local = np.where(near, distance, -1.0)
        ny, nx = np.unravel_index(np.argmax(local), local.shape)
        if local[ny, nx] <= r:
            break
        y, x = ny, nx
    return int(x), int(y), float(distance[y, x])


def _within_reach(crop, distance, center, reach):
    """The part of a segment's crop (with its background rim) within ``reach`` px of ``center``
    (x, y of the crop) and joined to it, and its distance transform."""
    h, w = crop.shape
    ys, xs = np.ogrid[:h, :w]
    part = crop.copy()
    part[(xs - center[0]) ** 2 + (ys - center[1]) ** 2 > reach ** 2] = 0
    if np.array_equal(part, crop):
        return crop, distance
    _, labels = cv2.connectedComponents(part, connectivity=8)
    label = labels[int(center[1]), int(center[0])]
    if label == 0:
        return crop, distance
    part = (labels == label).astype(np.uint8)
    return part, _distance_transform(part)


def _reach_cuts(before, part, center, radius, edge, params):
    """The pixels (crop, uint8 0/1) of ``part`` (a segment's crop within its reach, see
    :func:`_within_reach`) next to the pieces the reach cut removed from ``before`` that go on:
    those that leave the view (touch ``edge``), are thicker than a finger (an inscribed radius
    over ``params.max_finger_fraction`` palm radii: a face, a board, a body) or longer than a whole
    finger beyond the cut (``reach_fraction - 1`` palm radii, a bar). The end of a real finger just
    past the reach (spread fingers, a palm found small or foreshortened) is none of these."""
    removed = before & (1 - part)
    n, labels = cv2.connectedComponents(removed, connectivity=8)
    if n <= 1:
        return np.zeros_like(part)
    going_on = np.zeros(n, bool)
    going_on[np.unique(labels[(edge > 0) & (removed > 0)])] = True
    thick = _distance_transform(removed) > params.max_finger_fraction * radius
    going_on[np.unique(labels[thick])] = True
    h, w = part.shape
    ys, xs = np.ogrid[:h, :w]
    far = (xs - center[0]) ** 2 + (ys - center[1]) ** 2 > ((2 * params.reach_fraction - 1) * radius) ** 2
    going_on[np.unique(labels[far & (removed > 0)])] = True
    going_on[0] = False
    if not going_on.any():
        return np.zeros_like(part)
    rest = going_on[labels].view(np.uint8)
    return cv2.dilate(rest, np.ones((3, 3), np.uint8)) & part


def _palm_center(component):
    """The pixel (x, y) of a segment farthest from its background, and that distance, px."""
    bx, by, bw, bh = cv2.boundingRect(component)
    crop = np.zeros((bh + 2, bw + 2), np.uint8)
    crop[1:-1, 1:-1] = component[by:by + bh, bx:bx + bw]
    distance = _distance_transform(crop)
    _, radius, _, (px, py) = cv2.minMaxLoc(distance)
    return np.array([px + bx - 1, py + by - 1], float), radius


def _cut_at_wrist(component, marker, margin_fraction):
    """The hand's segment without what lies beyond the wrist, seen from the palm.

    The marker is sewn into the sweatband on the back of the wrist (thesis 5.1.2), so
    the line through the marker perpendicular to the direction palm centre -> marker
    is the wrist: beyond it lie the band, the tracker and the forearm, none of which
    is hand. A dark band has nearly the darkest skin's colour; this cut keeps it out
    whatever its colour. The line is moved ``margin_fraction`` palm radii past the
    marker: the marker stands off the wrist towards the camera, so some wrist skin
    shows beyond its image. The palm centre is found again on the cut segment.
    """
    center, radius = _palm_center(component)
    d = marker - center
    length = np.hypot(*d)
    if length < 1.0:
        return component
    bx, by, bw, bh = cv2.boundingRect(component)
    ys, xs = np.ogrid[by:by + bh, bx:bx + bw]
    beyond = (xs - center[0]) * d[0] + (ys - center[1]) * d[1] > length * (length + margin_fraction * radius)
    part = component[by:by + bh, bx:bx + bw].copy()
    part[beyond] = 0
    _, labels = cv2.connectedComponents(part, connectivity=8)
    label = labels[int(center[1]) - by, int(center[0]) - bx]
    if label == 0:
        return component
    out = np.zeros_like(component)
    out[by:by + bh, bx:bx + bw] = labels == label
    return out


def _edge_band(shape, valid):
    """The edge (H, W) uint8 0/1 of the circle's part inside the image: the circular mask's
    edge inside the image and the image's border inside the circle (both 3 px wide bands)."""
    circle = _circle(shape)
    ys, xs = _circle_edge(shape)
    band = np.zeros(shape, np.uint8)
    band[ys, xs] = 1
    if valid is not None:
        band &= valid
        # The window's own border is no edge (morphology's default border leaves it out).
        band |= cv2.morphologyEx(valid, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) & circle
    return band


def _edge_fraction(component, valid=None):
    """Fraction of the edge of the circle's part inside the image that the segment covers."""
    if valid is None:
        ys, xs = _circle_edge(component.shape[:2])
        return float(np.count_nonzero(component[ys, xs])) / max(1, len(ys))
    band = _edge_band(component.shape[:2], valid)
    return float(np.count_nonzero(component & band)) / max(1, int(np.count_nonzero(band)))


def _passes_through(component, valid=None, inside_fraction=0.9):
    """Whether the segment leaves the circle's part inside the image in two separate places
    joined by a straight run of the segment (an arm passing through, a skin-coloured stripe).

    Contacts shorter than 2 % of the circle's circumference (a fingertip grazing the edge,
    noise) do not count; contacts closer than that are one place. Two contacts count when at
    least ``inside_fraction`` of the line between their centres lies on the segment: a hand
    joined to background that also reaches the edge (a wall, a face) does not pass through.
    """
    shape = component.shape[:2]
    # The boundary of the circle's part inside the image, closed where the circle meets the
    # window's sides (the zero rim), so that one crossing is one contact.
    region = _circle(shape) if valid is None else _circle(shape) & valid
    band = cv2.morphologyEx(np.pad(region, 1), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))[1:-1, 1:-1]
    hits = component & band
    if not hits.any():
        return False
    reach = max(3, round(0.02 * np.pi * min(shape)))
    k = reach | 1
    # The joined contacts reach k // 2 px past the contacts' bounding box: dilate and label
    # that part only. Its corner at even coordinates keeps OpenCV's labels in the same order
    # (its labelling scans blocks of 2 x 2 px).
    bx, by, bw, bh = cv2.boundingRect(hits)
    x0, y0 = max(bx - k // 2, 0) & ~1, max(by - k // 2, 0) & ~1
    x1, y1 = min(bx + bw + k // 2, shape[1]), min(by + bh + k // 2, shape[0])
    joined = cv2.dilate(hits[y0:y1, x0:x1], cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, labels = cv2.connectedComponents(joined, connectivity=8)
    ys, xs = np.nonzero(hits[y0:y1, x0:x1])
    label = labels[ys, xs]
    ys, xs = ys + y0, xs + x0
    # A contact's length, px: the segment lies on the band's inner part (about 1-2 px wide).
    lengths = np.bincount(label, minlength=n) / 1.5
    centres = [np.array([xs[label == i].mean(), ys[label == i].mean()]) for i in range(1, n)
               if lengths[i] >= reach]
    for i in range(len(centres)):
        for j in range(i + 1, len(centres)):
            count = max(2, int(np.hypot(*(centres[j] - centres[i]))))
            t = np.linspace(0.0, 1.0, count)[:, None]
            line = np.rint(centres[i] + t * (centres[j] - centres[i])).astype(int)
            if np.mean(component[line[:, 1], line[:, 0]] > 0) >= inside_fraction:
                return True
    return False


def _valid_side(valid, side):
    """The window side the palm-size limits are measured against: the diameter of the largest
    disc inside both the circular mask and the image (the side itself when all is inside)."""
    if valid is None:
        return side
    inside = np.pad(valid & _circle(valid.shape), 1)
    radius = cv2.minMaxLoc(_distance_transform(inside))[1]
    return max(1.0, min(float(side), 2.0 * radius))


def _distance_transform(mask):
    """Euclidean distance of each pixel of a (H, W) uint8 mask to the nearest zero pixel, px,
    (H, W) float32; the same numbers for the same mask wherever it lies in memory.

    OpenCV's precise transform (Felzenszwalb and Huttenlocher's exact squared distances)
    takes the square root in a way that depends on the output buffer's alignment: a distance
    comes out correctly rounded or one float32 step off, so ties for the largest distance
    (the palm centre) fall one way or the other from run to run. The squared distances are
    integers (below 2^19 for a window under ``MAX_WINDOW_PX``, where float32 squares of
    these distances are within 0.1 of them): rounded and rooted again they are the correctly
    rounded distances every time.
    """
    distance = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    np.multiply(distance, distance, out=distance)
    np.rint(distance, out=distance)
    return np.sqrt(distance, out=distance)


def _arm_direction(component, center, marker):
    """Unit vector from the palm centre towards the arm (the marker, or where the hand leaves)."""
    if marker is not None:
        d = marker - center
        if np.hypot(*d) > 1.0:
            return d / np.hypot(*d)
    # Without a marker: the arm leaves the window through the circular mask's edge.
    ys, xs = _circle_edge(component.shape[:2])
    on = component[ys, xs] > 0
    ys, xs = ys[on], xs[on]
    if len(xs):
        d = np.array([xs.mean(), ys.mean()]) - center
        if np.hypot(*d) > 1.0:
            return d / np.hypot(*d)
    return np.array([0.0, 1.0])


def _thin(crop, shape, offset, factor=1):
    """Thinning of the segment's crop (with a background rim) placed at ``offset``
    (x, y) of a window of ``shape``, at 1/``factor`` resolution.

    Returns the skeleton (window size; at a reduced resolution one pixel per skeleton cell)
    and its endpoints (E, 2) px in window coordinates.
    """
    if factor > 1:
        h, w = crop.shape
        small = cv2.resize(crop, (max(1, w // factor), max(1, h // factor)), interpolation=cv2.INTER_AREA)
        crop = np.pad(small, 1)
    # scikit-image's thinning (Zhang-Suen with Lam's lookup) is about twice as fast as OpenCV's here.
    thin = skeletonize(crop > 0).view(np.uint8)
    ends = skeleton_endpoints(thin)
    ys, xs = np.nonzero(thin)
    if factor > 1:
        # Back to window pixels: the centre of each reduced cell (the rim added one cell).
        ends = (ends - 1) * factor + (factor - 1) / 2 + 1
        xs, ys = (xs - 1) * factor + (factor - 1) // 2 + 1, (ys - 1) * factor + (factor - 1) // 2 + 1
    skeleton = np.zeros(shape, np.uint8)
    x, y = offset
    xs, ys = xs + x, ys + y
    inside = (xs >= 0) & (ys >= 0) & (xs < shape[1]) & (ys < shape[0])
    skeleton[ys[inside], xs[inside]] = 1
    return skeleton, ends + np.array([x, y], float)


def _along_silhouette(silhouette, starts, points, radius, cells=6.0, close=True):
    """Length of the shortest path within ``silhouette`` (H, W, 0/1) from the nearest of ``starts``
    (N, 2) x, y to each of ``points`` (K, 2) x, y, px; inf where none. Measured at a resolution that
    keeps the palm radius ``radius`` about ``cells`` px (8-connected steps; paths come out a few per
    cent long); ``close``: the reduced copy closed by a cell (a finger a cell wide stays joined)."""
    factor = max(1, int(radius // cells))
    h, w = silhouette.shape
    small = silhouette
    if factor > 1:
        small = cv2.resize(silhouette, (max(1, w // factor), max(1, h // factor)),
                           interpolation=cv2.INTER_AREA)
    if close:
        small = cv2.dilate(small, np.ones((3, 3), np.uint8))
    sh, sw = small.shape
    costs = np.where(small > 0, 1.0, np.inf)
    cells_of = np.rint(np.asarray(starts, float).reshape(-1, 2) / factor).astype(int)
    cells_of = np.unique(np.clip(cells_of, 0, [sw - 1, sh - 1]), axis=0)
    cells_of = cells_of[np.isfinite(costs[cells_of[:, 1], cells_of[:, 0]])]
    if len(cells_of) == 0:
        return np.full(len(points), np.inf)
    lengths, _ = MCP_Geometric(costs, fully_connected=True).find_costs([(y, x) for x, y in cells_of])
    # The smallest over each point's 3 x 3 cells: a reduced endpoint may fall just off the copy.
    lengths = cv2.erode(np.where(np.isfinite(lengths), lengths, 1e9).astype(np.float32),
                        np.ones((3, 3), np.uint8))
    ix = np.clip(np.rint(points[:, 0] / factor).astype(int), 0, sw - 1)
    iy = np.clip(np.rint(points[:, 1] / factor).astype(int), 0, sh - 1)
    return lengths[iy, ix].astype(float) * factor


def _fingertips(endpoints, center, radius, arm, params, distance_map=None, offset=(0, 0), cuts=None,
                silhouette=None):
    """Endpoints above the palm centre once the arm points down, merged, farthest first.

    With the distance transform ``distance_map`` of the segment's silhouette (holes filled; its
    crop at ``offset`` x, y of the window), only real protrusions count: an endpoint at least
    ``params.closed_ratio`` palm radii from the palm centre (beyond the knuckles of a fist) on a
    part no thicker than ``params.max_finger_fraction`` palm radii halfway between the palm
    circle and the endpoint. With the ``silhouette`` (the same crop, 0/1), no endpoint farther than
    ``params.reach_fraction`` palm radii from the palm centre along the silhouette counts, and with
    ``cuts`` too (the same crop, 0/1: where the segment was cut, not ended) none within
    ``params.cut_tip_fraction`` palm radii of a cut along it.
    """
    if len(endpoints) == 0:
        return _EMPTY_POINTS
    # Rotate the points (not the image) so that the arm points along +y (down in the image).
    angle = np.arctan2(arm[0], arm[1])
    c, s = np.cos(angle), np.sin(angle)
    rotated = (endpoints - center) @ np.array([[c, -s], [s, c]]).T
    distance = np.hypot(rotated[:, 0], rotated[:, 1])
    # Above the palm centre, and outside the palm's inscribed circle (nothing inside it sticks out).
    keep = (rotated[:, 1] < 0) & (distance > radius)
    if distance_map is not None:
        keep &= distance >= params.closed_ratio * radius
        # Halfway between where the part leaves the palm circle and its end: a finger is there a
        # finger's half-width thick, a lump of something else joined to the hand far more.
        direction = (endpoints - center) / np.maximum(distance, 1e-9)[:, None]
        middle = center + direction * (0.5 * (distance + radius))[:, None] - np.asarray(offset, float)
        ix = np.clip(np.rint(middle[:, 0]).astype(int), 0, distance_map.shape[1] - 1)
        iy = np.clip(np.rint(middle[:, 1]).astype(int), 0, distance_map.shape[0] - 1)
        keep &= distance_map[iy, ix] <= params.max_finger_fraction * radius
    if cuts is not None and silhouette is not None and keep.any():
        # The thinned end of a part cut squarely lies up to its half breadth short of the cut (or at
        # its corners); a finger's end is its own rounded tip, not a cut. Measured along the
        # silhouette: a finger beside a cut part is far from its cut along the hand.
        local = endpoints[keep] - np.asarray(offset, float)
        ys, xs = np.nonzero(cuts)
        to_cut = _along_silhouette(silhouette, np.column_stack([xs, ys]), local, radius, 12.0, False)
        keep[np.flatnonzero(keep)[to_cut <= params.cut_tip_fraction * radius]] = False
    if silhouette is not None and params.reach_fraction > 0 and keep.any():
        # A finger's reach holds along the hand too: the tip of a straight finger is as far from the
        # palm centre along the hand as in a straight line. What lies farther along the silhouette
        # is reached round a bend (a frame's edge or a strip joined to the hand elsewhere, an L of
        # a window frame) or along a bar longer than any finger.
        along = _along_silhouette(silhouette, [center - np.asarray(offset, float)], endpoints[keep]
                                  - np.asarray(offset, float), radius)
        keep[np.flatnonzero(keep)[along > params.reach_fraction * radius]] = False
    candidates = endpoints[keep][np.argsort(-distance[keep])]
    tips = []
    for p in candidates:
        if all(np.hypot(*(p - q)) > params.tip_merge_fraction * radius for q in tips):
            tips.append(p)
    return np.array(tips, float).reshape(-1, 2)
