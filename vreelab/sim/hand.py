"""The RGB camera's view of a climber's hand (thesis 4.4.2, 5.2.2, Fig. 5.23, 5.24; 6.5; Ch. 7).

A hand is rendered from its wrist's position and orientation: a palm and
five fingers of capsules whose joints flex continuously from a fully open
hand (``openness`` 1) to a fist (0), the sweatband the tracker is sewn into
(thesis 5.1.2) with the tracker and its marker sphere, a sleeve, and behind
them the wall with coloured holds (the Cb channel highlights holds and
clothing, Fig. 5.23). The skin has one of the ten tones of the Monk Skin Tone
scale (the thesis could only test light skin, 6.5 and Ch. 7). Edges are
anti-aliased, the moving hand is blurred over the exposure, and the frame gets
sensor noise and MJPEG artefacts.

Only the requested window of the camera image is rendered (the rest of a
1920 x 1080 frame does not matter to the hand pose). Every render gives the
truth: the skin mask (for IoU), the palm centre and radius of that mask, the
projected fingertips and the opening width by the thesis' definition. The
renderer is seeded and deterministic.

Geometry is drawn by projecting each part (capsules, the palm's outline) with
the camera model and painting them far to near: a silhouette model, good for
the mask the segmentation sees; it has no self-shadowing.

The windows of one instant share the hands' geometry
(:meth:`HandRenderer.render_encoded_many`); a hand that reaches no pixel of a
window is not drawn in it, and a window whose box and hands equal one of the
last few keeps its light before the noise (a climber holds still between
moves). Every window is the same, bit for bit, as when drawn on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..camera import Camera, project_points, world_to_camera
from .params import SimParameters

#: Labels of the rendered parts (0 is the wall).
WALL, SKIN, SLEEVE, BAND, TRACKER, MARKER = range(6)

#: Windows whose light a renderer keeps for a still scene (about 2 MB each).
_RECENT_WINDOWS = 8


@dataclass(frozen=True)
class HandState:
    """One hand at one instant, world frame, mm.

    Attributes
    ----------
    wrist_mm : ndarray of shape (3,)
    elbow_mm : ndarray of shape (3,)
    hand_axis : ndarray of shape (3,)
        Unit vector from the wrist towards the (straight) fingers.
    dorsal : ndarray of shape (3,)
        Unit normal of the back of the hand (the marker's side), perpendicular to ``hand_axis``.
    openness : float
        0 fist to 1 fully open: the truth the opening width follows.
    marker_mm : ndarray of shape (3,)
        The tracker's IR marker on the back of the wrist.
    velocity_mm_s : ndarray of shape (3,)
        Velocity of the hand (for motion blur).
    side : str
        ``"left"`` or ``"right"`` (which side the thumb is on).
    tone : int
        Monk Skin Tone, 1 (lightest) to 10 (darkest).
    sleeve : int
        Index of the sleeve colour.
    """

    wrist_mm: np.ndarray
    elbow_mm: np.ndarray
    hand_axis: np.ndarray
    dorsal: np.ndarray
    openness: float
    marker_mm: np.ndarray
    velocity_mm_s: np.ndarray
    side: str = "left"
    tone: int = 3
    sleeve: int = 0

    def __post_init__(self):
        _check_tone(self.tone)
        if not np.isfinite(self.openness):
            raise ValueError(f"openness: expected a finite number, got {self.openness}")


def _check_tone(tone):
    """ValueError unless ``tone`` is a Monk Skin Tone, a whole number 1 to 10."""
    if isinstance(tone, bool) or not isinstance(tone, (int, np.integer)) or not 1 <= tone <= 10:
        raise ValueError(f"tone: expected a Monk Skin Tone 1 to 10, got {tone!r}")


@dataclass(frozen=True, eq=False)
class HandTruth:
    """What the rendered window really shows of one hand (window coordinates, px).

    Attributes
    ----------
    mask : ndarray of shape (H, W), bool
        Skin of the hand.
    palm_center : ndarray of shape (2,)
        Foreground pixel of ``mask`` farthest from its background (NaN when the hand is not in view).
    palm_radius_px : float
    fingertips : ndarray of shape (5, 2)
        The five projected fingertips (centre of each distal segment's tip), thumb first.
    opening_width_px : float
        The thesis' definition on the true features: median distance from the palm centre
        to the fingertips that stick out of the palm circle minus the palm radius; 0
        without such fingertips (a fist).
    openness : float
        The hand's openness, 0 to 1.
    """

    mask: np.ndarray
    palm_center: np.ndarray
    palm_radius_px: float
    fingertips: np.ndarray
    opening_width_px: float
    openness: float


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _cross(a, b):
    """Cross product of vectors (..., 3), the products and differences of ``np.cross``."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rotate(v, axis, angle):
    """Rodrigues rotation of vectors v (..., 3) about a unit axis (3,)."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + _cross(axis, v) * s + np.outer(v @ axis, axis).reshape(v.shape) * (1 - c)


def hand_parts(state: HandState, params: SimParameters | None = None):
    """The 3-D parts of one hand: capsules, the palm's outline and the fingertips.

    Returns
    -------
    capsules : list of (label, a (3,), b (3,), radius_mm)
    palm : ndarray of shape (P, 3)
        Outline of the palm (a rounded rectangle in the plane of the back of the hand), mm.
    fingertips : ndarray of shape (5, 3)
        Thumb, index, middle, ring, little, mm.
    """
    hp = (params or SimParameters()).hand
    y = _unit(state.hand_axis)
    z = _unit(state.dorsal - (state.dorsal @ y) * y)
    side = 1.0 if state.side == "left" else -1.0
    # Seen from the back of the hand with the fingers up, the thumb of a left hand is on the right.
    x = side * _cross(y, z)
    w = np.asarray(state.wrist_mm, float)
    half, length = 0.5 * hp.palm_width_mm, hp.palm_length_mm
    corner = 0.25 * hp.palm_width_mm
    angles = np.linspace(0, 0.5 * np.pi, 6)
    outline = []
    for cx, cy, a0 in ((half - corner, length - corner, 0.0), (-half + corner, length - corner, 0.5 * np.pi),
                       (-half + corner, 8 + corner, np.pi), (half - corner, 8 + corner, 1.5 * np.pi)):
        for a in a0 + angles:
            outline.append((cx + corner * np.cos(a), cy + corner * np.sin(a)))
    outline = np.array(outline)
    palm = w + outline[:, :1] * x + outline[:, 1:] * y
    o = float(np.clip(state.openness, 0.0, 1.0))
    capsules, tips = [], []
    # Thumb: from the carpometacarpal joint at the palm's side, abducted when open, folded
    # across the palm (towards the palm side) when closed.
    base = w + 0.45 * hp.palm_width_mm * x + 0.3 * length * y - 6.0 * z
    spread = np.radians(15.0 + 40.0 * o)
    direction = np.cos(spread) * y + np.sin(spread) * x
    flex_axis = _unit(_cross(direction, z))
    point = base
    for k, seg in enumerate(hp.thumb_lengths_mm):
        bend = (1 - o) * (0.7 if k == 0 else 0.9)
        direction = _rotate(direction, flex_axis, -bend)
        nxt = point + seg * direction
        capsules.append((SKIN, point, nxt, hp.thumb_radius_mm * (1.0 if k == 0 else 0.9)))
        point = nxt
    tips.append(point)
    xs = np.array([0.375, 0.125, -0.125, -0.375]) * hp.palm_width_mm
    knuckle_y = length + np.array([-2.0, 2.0, 0.0, -6.0])
    splay = np.radians(np.array([4.0, 1.5, -1.5, -5.0]) + np.array([10.0, 3.0, -5.0, -12.0]) * o)
    for i in range(4):
        point = w + xs[i] * x + knuckle_y[i] * y
        direction = np.cos(splay[i]) * y + np.sin(splay[i]) * x
        flex_axis = _unit(_cross(direction, z))
        for seg, bend in zip((0.45, 0.30, 0.25), hp.fist_flexion_rad, strict=True):
            direction = _rotate(direction, flex_axis, (1 - o) * bend)
            nxt = point + seg * hp.finger_lengths_mm[i] * direction
            capsules.append((SKIN, point, nxt, hp.finger_radii_mm[i]))
            point = nxt
        tips.append(point)
    # The wrist between palm and band, the band, the tracker with its marker, the sleeve.
    forearm = _unit(np.asarray(state.wrist_mm, float) - state.elbow_mm)
    capsules.append((SKIN, w - 5.0 * forearm, w + 20.0 * y, 0.36 * hp.palm_width_mm))
    band_a = w - 8.0 * forearm
    band_b = w - (8.0 + hp.band_length_mm) * forearm
    capsules.append((BAND, band_a, band_b, hp.band_radius_mm))
    marker = np.asarray(state.marker_mm, float)
    mount = w + 0.6 * (marker - w)
    capsules.append((TRACKER, mount - 10.0 * forearm, mount - 40.0 * forearm, 16.0))
    capsules.append((MARKER, marker, marker, 7.5))
    capsules.append((SLEEVE, band_b - 5.0 * forearm, np.asarray(state.elbow_mm, float), hp.sleeve_radius_mm))
    return capsules, palm, np.array(tips)


class HandRenderer:
    """Renders windows of one RGB camera's view of hands in front of the wall.

    Parameters
    ----------
    camera : Camera
        The RGB camera (true model, with pose).
    params : SimParameters, optional
    seed : int
        Fixes the wall's holds and the noise stream.
    confusers : sequence of Face, SkinArea or Strip
        Skin-coloured things that stay put behind the hands (a face, a bare arm or body, a frame edge),
        drawn on the wall after the holds (:func:`confuser_scene`).
    """

    def __init__(self, camera: Camera, params: SimParameters | None = None, seed: int = 0,
                 confusers=()):
        if not camera.has_pose:
            raise ValueError(f"camera {camera.name!r}: needs a pose to render the hand")
        self.camera = camera
        self.params = params or SimParameters()
        for item in confusers:
            if not isinstance(item, (Face, SkinArea, Strip)):
                raise ValueError(f"confusers: expected Face, SkinArea or Strip items, "
                                 f"got {type(item).__name__}")
        self.confusers = tuple(confusers)
        streams = np.random.SeedSequence(seed).spawn(2)
        self._noise_rng = np.random.default_rng(streams[1])
        self.holds = _random_holds(self.params, np.random.default_rng(streams[0]))
        # What every window shares: the focal length, the wall's colour, the holds in image px.
        hp = self.params.hand
        K = camera.K
        self._focal_px = 0.5 * (K[0, 0] + K[1, 1])
        self._wall = _srgb_to_linear(np.array(hp.wall_srgb[::-1], float)).astype(np.float32)
        centers, radii, colors = self.holds
        depth = world_to_camera(camera, centers)[:, 2]
        self._holds_px = (project_points(camera, centers), self._focal_px * radii / depth,
                          [_srgb_to_linear(np.array(hp.hold_colors_srgb[c][::-1], float)).tolist()
                           for c in colors])
        # Memories of the last few windows, oldest first: (box, hands seen, truths) -> (sRGB (H, W, 3),
        # noise sigma, truths); box -> background; hand state -> geometry.
        self._recent, self._backgrounds, self._geometries = {}, {}, {}
        # Per sRGB level (the 4096 steps of _LINEAR_TO_SRGB) the noise's standard deviation, DN.
        self._sigma_lut = np.sqrt(hp.read_noise_dn ** 2 + hp.shot_noise_dn * _LINEAR_TO_SRGB)

    def render(self, hands, box, rng: np.random.Generator | None = None):
        """The window ``box`` of the camera image with the hands in it.

        Parameters
        ----------
        hands : sequence of HandState
        box : (xmin, ymin, xmax, ymax)
            px of the camera image, max exclusive (may reach outside the image).
        rng : numpy Generator, optional
            Noise stream (default: the renderer's own, so successive renders differ).

        Returns
        -------
        image : ndarray of shape (H, W, 3), uint8 BGR
        truths : list of HandTruth, one per hand
        """
        encoded, truths = self.render_encoded(hands, box, rng)
        return decode_window(encoded), truths

    def render_encoded(self, hands, box, rng: np.random.Generator | None = None):
        """:meth:`render` as the camera sends it: the window's MJPEG bytes.

        Returns
        -------
        encoded : ndarray of uint8
            The JPEG bytes (1-D) at ``HandImaging.jpeg_quality``, or the (H, W, 3) BGR image itself
            when that is None; :func:`decode_window` gives :meth:`render`'s image.
        truths : list of HandTruth, one per hand
        """
        return self.render_encoded_many(hands, [box], [rng])[0]

    def render_encoded_many(self, hands, boxes, rngs=None, truths_of=None):
        """:meth:`render_encoded` of several windows of one instant, the hands' geometry made once.

        Parameters
        ----------
        hands : sequence of HandState
        boxes : sequence of (xmin, ymin, xmax, ymax)
            px of the camera image, max exclusive.
        rngs : sequence of numpy Generator or None, optional
            Each window's noise stream (None: the renderer's own).
        truths_of : sequence of sequence of int, optional
            Per window, the hands (indices into ``hands``) whose truth to give (default: all);
            the others' truth is None.

        Returns
        -------
        list of (encoded, truths), one per box, each equal to :meth:`render_encoded`'s.
        """
        hp = self.params.hand
        rngs = [None] * len(boxes) if rngs is None else list(rngs)
        if truths_of is None:
            truths_of = [range(len(hands))] * len(boxes)
        windows = []
        for box in boxes:
            x0, y0, x1, y1 = (int(v) for v in box)
            if x1 - x0 < 2 or y1 - y0 < 2:
                raise ValueError(f"box: expected a window of at least 2 x 2 px, got {tuple(box)}")
            windows.append((x0, y0, x1, y1))
        keys = [_state_key(state) for state in hands]
        geometry = []
        for key, state in zip(keys, hands, strict=True):
            if key not in self._geometries:
                self._geometries[key] = self._hand_geometry(state)
                _forget_oldest(self._geometries, 2 * _RECENT_WINDOWS)
            geometry.append(self._geometries[key])
        out = []
        for (x0, y0, x1, y1), rng, wanted in zip(windows, rngs, truths_of, strict=True):
            rng = rng or self._noise_rng
            width, height = x1 - x0, y1 - y0
            s = int(hp.supersample)
            wanted = sorted(set(int(k) for k in wanted))
            # A still scene (a climber between moves, or a hand on its hold while the other
            # moves out of its window) gives the same window again: its light before the noise
            # is kept for the last few windows.
            seen = tuple((k, keys[k]) for k, g in enumerate(geometry)
                         if k in wanted or self._reaches(g, x0, y0, x1, y1, s))
            key = (x0, y0, x1, y1, seen, tuple(wanted))
            cached = self._recent.get(key)
            if cached is None:
                canvas = self._background(x0, y0, x1, y1, s)
                truths_geometry = [self._draw_hand(canvas, g, x0, y0, s, k in wanted)
                                   for k, g in enumerate(geometry)]
                small = cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)
                np.clip(small, 0, 1, out=small)
                small *= 4095
                index = np.rint(small, out=small).astype(np.int32)
                truths = [None] * len(hands)
                for k in wanted:
                    alpha, tips_px = truths_geometry[k]
                    truths[k] = _truth(alpha, tips_px, hands[k].openness, s, (height, width))
                cached = (_LINEAR_TO_SRGB.take(index), self._sigma_lut.take(index), truths)
                self._recent[key] = cached
                _forget_oldest(self._recent, _RECENT_WINDOWS)
            srgb, sigma, truths = cached
            noise = rng.standard_normal(srgb.shape, dtype=np.float32)
            noise *= sigma
            noise += srgb
            np.rint(noise, out=noise)
            image = np.clip(noise, 0, 255, out=noise).astype(np.uint8)
            if hp.jpeg_quality is not None:
                _ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(hp.jpeg_quality)])
                image = buffer
            out.append((image, [None if t is None else replace(t, mask=t.mask.copy()) for t in truths]))
        return out

    # ----------------------------------------------------------------- drawing

    def _canvas_px(self, uv, x0, y0, s):
        """Image px (..., 2) to the supersampled canvas of the window at (x0, y0)."""
        return (uv - [x0, y0] + 0.5) * s - 0.5

    def _background(self, x0, y0, x1, y1, s):
        """The wall with its holds and texture in the window, linear BGR (s H, s W, 3) float32 (a
        fresh copy of the last few windows' ones)."""
        key = (x0, y0, x1, y1, s)
        if key not in self._backgrounds:
            self._backgrounds[key] = self._draw_background(x0, y0, x1, y1, s)
            _forget_oldest(self._backgrounds, _RECENT_WINDOWS // 2)
        return self._backgrounds[key].copy()

    def _draw_background(self, x0, y0, x1, y1, s):
        hp = self.params.hand
        width, height = x1 - x0, y1 - y0
        # Wall: panels of slightly varying brightness (a smooth, fixed texture of the world).
        texture = 1 + hp.wall_texture * (np.cos(0.011 * np.arange(y0, y1) + 0.3)[:, None]
                                         * np.sin(0.013 * np.arange(x0, x1) + 0.7)[None, :])
        canvas = np.empty((height * s, width * s, 3), np.float32)
        canvas.reshape(height * s, -1)[:] = np.tile(self._wall, width * s)
        self._draw_holds(canvas, x0, y0, s)
        for item in self.confusers:
            self._draw_confuser(canvas, item, x0, y0, s)
        texture = cv2.resize(texture.astype(np.float32), (width * s, height * s))
        cv2.multiply(canvas, cv2.merge([texture, texture, texture]), dst=canvas)
        return canvas

    def _draw_holds(self, canvas, x0, y0, s):
        uv_image, r_image, colors = self._holds_px
        uv = self._canvas_px(uv_image, x0, y0, s)
        r_px = r_image * s
        h, w = canvas.shape[:2]
        near = (uv[:, 0] > -r_px) & (uv[:, 0] < w + r_px) & (uv[:, 1] > -r_px) & (uv[:, 1] < h + r_px)
        for k in np.nonzero(near)[0]:
            center = tuple(round(v * 16) for v in uv[k])
            axes = (round(r_px[k] * 16), round(0.75 * r_px[k] * 16))
            cv2.ellipse(canvas, center, axes, float(37 * k % 180), 0, 360, colors[k], -1,
                        cv2.LINE_AA, shift=4)

    def _draw_confuser(self, canvas, item, x0, y0, s):
        """Paint a face, a bare skin part or a strip (flat, facing the camera) into the background canvas."""
        hp = self.params.hand
        if isinstance(item, Strip):
            ends = np.array([item.a_mm, item.b_mm], float)
            depth = float(world_to_camera(self.camera, ends.mean(axis=0)[None])[0, 2])
            uv = self._canvas_px(project_points(self.camera, ends), x0, y0, s)
            half = 0.5 * self._focal_px * item.width_mm / depth * s
            along = uv[1] - uv[0]
            normal = np.array([-along[1], along[0]]) / max(1e-9, float(np.hypot(*along))) * half
            corners = np.array([uv[0] + normal, uv[1] + normal, uv[1] - normal, uv[0] - normal])
            color = (_srgb_to_linear(np.array(item.srgb[::-1], float)) * item.gain).tolist()
            cv2.fillPoly(canvas, [np.round(corners * 16).astype(np.int32)], color, cv2.LINE_AA, shift=4)
            return
        skin = (_srgb_to_linear(np.array(hp.skin_tones_srgb[item.tone - 1][::-1], float))
                * hp.skin_gain).tolist()
        if isinstance(item, SkinArea):
            ends = np.array([item.a_mm, item.b_mm], float)
            depth = float(world_to_camera(self.camera, ends.mean(axis=0)[None])[0, 2])
            uv = self._canvas_px(project_points(self.camera, ends), x0, y0, s)
            width = max(1, round(2 * self._focal_px * item.radius_mm / depth * s))
            cv2.line(canvas, tuple(round(v * 16) for v in uv[0]), tuple(round(v * 16) for v in uv[1]), skin,
                     width, cv2.LINE_AA, shift=4)
            return
        center = np.asarray(item.center_mm, float)
        depth = float(world_to_camera(self.camera, center[None])[0, 2])
        uv = self._canvas_px(project_points(self.camera, center[None])[0], x0, y0, s)
        k = self._focal_px / depth * s  # canvas px per mm at the face
        w, h = item.half_width_mm * k, item.half_height_mm * k

        def ellipse(dx, dy, ax, ay, srgb=None, color=None):
            color = color or _srgb_to_linear(np.array(srgb[::-1], float)).tolist()
            c = (round((uv[0] + dx) * 16), round((uv[1] + dy) * 16))
            cv2.ellipse(canvas, c, (max(1, round(ax * 16)), max(1, round(ay * 16))), 0.0, 0, 360, color, -1,
                        cv2.LINE_AA, shift=4)

        # Proportions of a face seen from the front (assumed, after the usual drawing canons: eyes
        # halfway down the head, brows a little above, the mouth a third of the way from the nose
        # to the chin).
        ellipse(0.0, -0.22 * h, 1.08 * w, 0.85 * h, item.hair_srgb)
        ellipse(0.0, 0.0, w, h, color=skin)
        for side in (-1.0, 1.0):
            ellipse(side * 0.38 * w, -0.05 * h, 0.2 * w, 0.07 * h, (235, 235, 230))
            ellipse(side * 0.38 * w, -0.05 * h, 0.08 * w, 0.07 * h, (45, 35, 30))
            ellipse(side * 0.38 * w, -0.2 * h, 0.24 * w, 0.03 * h, item.hair_srgb)
        ellipse(0.0, 0.5 * h, 0.3 * w, 0.07 * h, item.lips_srgb)

    def _hand_geometry(self, state):
        """One hand's parts in image px, in painting order, and its colours (all windows share them)."""
        hp = self.params.hand
        capsules, palm, tips = hand_parts(state, self.params)
        f = self._focal_px
        ends = np.array([[a, b] for _, a, b, _ in capsules])  # (K, 2, 3)
        mids = 0.5 * (ends[:, 0] + ends[:, 1])
        # Depths one point at a time and pixels in groups, as the parts are drawn (stacked, so
        # every number is the one of its own projection).
        depths = world_to_camera(self.camera, mids[:, None, :])[:, 0, 2]
        palm_depth = world_to_camera(self.camera, palm.mean(axis=0)[None])[0, 2] + 1.0
        blur = np.stack([state.wrist_mm, state.wrist_mm + np.asarray(state.velocity_mm_s) * hp.exposure_s])
        uv_ends = project_points(self.camera, ends)  # (K, 2, 2)
        uv_palm = project_points(self.camera, palm)
        uv_tips = project_points(self.camera, tips)
        uv_blur = project_points(self.camera, blur)
        items = [(float(depth), "capsule", label, k, r)
                 for k, ((label, _, _, r), depth) in enumerate(zip(capsules, depths, strict=True))]
        items.append((float(palm_depth), "palm", SKIN, None, None))
        s = int(hp.supersample)
        parts, points = [], []
        for depth, kind, label, k, r in sorted(items, key=lambda item: -item[0]):
            if kind == "palm":
                parts.append(("palm", label, 0.0))
                points.append(uv_palm)
            elif _close(capsules[k][1], capsules[k][2]):
                parts.append(("circle", label, f * r / depth * s * 16))
                points.append(uv_ends[k])
            else:
                parts.append(("line", label, max(1, round(2 * f * r / depth * s))))
                points.append(uv_ends[k])
        # Where each part's points start in one array of them all (pixels of every window at once).
        starts = np.cumsum([0] + [len(p) for p in points])
        parts = [(kind, label, size, starts[k], starts[k + 1]) for k, (kind, label, size) in enumerate(parts)]
        palette = np.zeros((6, 3), np.float32)
        tone = hp.skin_tones_srgb[state.tone - 1]
        sleeve = hp.sleeve_colors_srgb[state.sleeve % len(hp.sleeve_colors_srgb)]
        for label, rgb in ((SKIN, tone), (SLEEVE, sleeve), (BAND, hp.band_srgb),
                           (TRACKER, hp.tracker_srgb), (MARKER, hp.marker_srgb)):
            palette[label] = _srgb_to_linear(np.array(rgb[::-1], float))
        palette[SKIN] *= hp.skin_gain
        rim = max(1.0, 0.5 * f * hp.finger_radii_mm[1] / np.mean([i[0] for i in items]) * s)
        # Reach of the drawing beyond the parts' points, px of the canvas (the widest line).
        reach = 4 + max([p[2] / 16 if p[0] == "circle" else p[2] for p in parts])
        points = np.concatenate(points)
        return {"parts": parts, "points": points, "palette": palette, "rim": rim, "tips": uv_tips,
                "blur": uv_blur, "bounds": (points.min(axis=0), points.max(axis=0), reach)}

    def _reaches(self, geometry, x0, y0, x1, y1, s):
        """Whether anything of a hand (:meth:`_hand_geometry`) may be drawn in the window."""
        low, high, reach = geometry["bounds"]
        low, high = self._canvas_px(low, x0, y0, s) - reach, self._canvas_px(high, x0, y0, s) + reach
        return bool(high[0] >= 0 and high[1] >= 0 and low[0] < (x1 - x0) * s and low[1] < (y1 - y0) * s)

    def _draw_hand(self, canvas, geometry, x0, y0, s, coverage=True):
        """Paint one hand into the window's canvas; its skin coverage (None: none or not asked) and
        fingertips (5, 2), px of the window."""
        hp = self.params.hand
        h, w = canvas.shape[:2]
        tips_px = (self._canvas_px(geometry["tips"], x0, y0, s) + 0.5) / s - 0.5
        if not self._reaches(geometry, x0, y0, x0 + w // s, y0 + h // s, s):
            return None, tips_px
        labels = np.zeros((h, w), np.uint8)
        # Paint far to near.
        every = np.rint(self._canvas_px(geometry["points"], x0, y0, s) * 16).astype(np.int32)
        for kind, label, size, k0, k1 in geometry["parts"]:
            points = every[k0:k1]
            if kind == "palm":
                cv2.fillPoly(labels, [points], label, cv2.LINE_8, shift=4)
            elif kind == "circle":
                cv2.circle(labels, tuple(points[0]), round(size), label, -1, cv2.LINE_8, shift=4)
            else:
                cv2.line(labels, tuple(points[0]), tuple(points[1]), label, size, cv2.LINE_8, shift=4)
        # Motion blur: the hand's image moves during the exposure (the wall does not).
        uv0, uv1 = self._canvas_px(geometry["blur"], x0, y0, s)
        kernel = _line_kernel(uv1 - uv0)
        # Work on the part of the canvas the hand covers (plus the blur's reach).
        bx, by, bw, bh = cv2.boundingRect((labels > 0).view(np.uint8))
        if bw == 0:
            return None, tips_px
        m = 2 + (0 if kernel is None else kernel.shape[0])
        bx0, by0, bx1, by1 = max(bx - m, 0), max(by - m, 0), min(bx + bw + m, w), min(by + bh + m, h)
        roi = labels[by0:by1, bx0:bx1]
        skin = (roi == SKIN).view(np.uint8)
        # The wall's label has colour 0, so the layer is already zero where alpha is.
        layer = geometry["palette"].take(roi, axis=0)
        # Rims of the rounded hand are darker: shade by the distance to the skin's edge.
        inside = cv2.distanceTransform(skin, cv2.DIST_L2, 3)
        inside *= 1.0 / geometry["rim"]
        shade = np.minimum(inside, 1.0, out=inside)
        np.subtract(1.0, shade, out=shade)
        shade *= shade
        shade *= -hp.rim_shading
        shade += 1.0
        cv2.multiply(layer, cv2.merge([shade, shade, shade]), dst=layer)
        alpha = (roi > 0).astype(np.float32)
        target = canvas[by0:by1, bx0:bx1]
        if kernel is not None:
            layer = cv2.filter2D(layer, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            alpha = cv2.filter2D(alpha, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        keep = np.subtract(1.0, alpha, out=alpha)
        target *= cv2.merge([keep, keep, keep])
        target += layer
        if not coverage:
            return None, tips_px
        skin_roi = skin.astype(np.float32)
        if kernel is not None:
            skin_roi = cv2.filter2D(skin_roi, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        skin_alpha = np.zeros((h, w), np.float32)
        skin_alpha[by0:by1, bx0:bx1] = skin_roi
        return skin_alpha, tips_px


def _state_key(state):
    """Bytes that are equal for equal hand states (the renderer's memory of still scenes)."""
    numbers = np.concatenate([np.asarray(v, float).reshape(-1) for v in (
        state.wrist_mm, state.elbow_mm, state.hand_axis, state.dorsal, state.marker_mm,
        state.velocity_mm_s, [state.openness, state.tone, state.sleeve])])
    return numbers.tobytes() + state.side.encode()


def _forget_oldest(memory, size):
    """Drop a dict's oldest entries beyond ``size``."""
    while len(memory) > size:
        memory.pop(next(iter(memory)))


def _close(a, b):
    """``np.allclose(a, b)`` of finite vectors (its tolerances), without its overhead."""
    return bool(np.all(np.abs(a - b) <= 1e-8 + 1e-5 * np.abs(b)))


def decode_window(encoded) -> np.ndarray:
    """The (H, W, 3) BGR uint8 window of :meth:`HandRenderer.render_encoded`'s bytes."""
    encoded = np.asarray(encoded)
    return encoded if encoded.ndim == 3 else cv2.imdecode(encoded, cv2.IMREAD_COLOR)


def _truth(skin_alpha, tips_px, openness, s, shape):
    """The truth of one hand from its skin coverage (s H, s W) (None: none) in a window of shape (H, W)."""
    height, width = shape
    if skin_alpha is None:
        mask = np.zeros(shape, bool)
    else:
        mask = cv2.resize(skin_alpha, (width, height), interpolation=cv2.INTER_AREA) > 0.5
    if mask.sum() == 0:
        return HandTruth(mask, np.full(2, np.nan), float("nan"), tips_px, float("nan"), float(openness))
    distance = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    _, radius, _, (px, py) = cv2.minMaxLoc(distance)
    center = np.array([px, py], float)
    d = np.hypot(*(tips_px - center).T)
    out = d > radius
    width_px = float(np.median(d[out]) - radius) if out.any() else 0.0
    return HandTruth(mask, center, float(radius), tips_px, width_px, float(openness))


def _line_kernel(shift):
    length = float(np.hypot(*shift))
    if length < 1.0:
        return None
    n = int(np.ceil(length)) | 1
    kernel = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    d = np.asarray(shift) / length * (length / 2)
    cv2.line(kernel, (round((c - d[0]) * 16), round((c - d[1]) * 16)),
             (round((c + d[0]) * 16), round((c + d[1]) * 16)), 1.0, 1, cv2.LINE_AA, shift=4)
    return kernel / kernel.sum()


def _random_holds(params: SimParameters, rng: np.random.Generator):
    """Holds on the wall plane z = 0: centres (N, 3) mm, radii (N,) mm, colour indices (N,)."""
    layout, hp = params.layout, params.hand
    (x0, x1), (y0, y1) = layout.wall_x_mm, layout.wall_y_mm
    n = int(hp.holds_per_m2 * (x1 - x0) * (y1 - y0) / 1e6)
    centers = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.full(n, 15.0)])
    radii = rng.uniform(*hp.hold_radius_mm, n)
    colors = rng.integers(0, len(hp.hold_colors_srgb), n)
    return centers, radii, colors


def _srgb_to_linear(c):
    c = np.asarray(c, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c):
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(np.maximum(c, 0.0031308), 1 / 2.4) - 0.055)


#: Linear light (4096 steps) to sRGB DN, a lookup table.
_LINEAR_TO_SRGB = (_linear_to_srgb(np.linspace(0.0, 1.0, 4096)) * 255.0).astype(np.float32)


# ------------------------------------------------------------------ confusers


@dataclass(frozen=True)
class Face:
    """A face and head facing the camera, drawn flat: a skin ellipse with hair, eyes, brows and lips.

    Attributes
    ----------
    center_mm : tuple of float
        The face's centre, mm, world.
    tone : int
        Monk Skin Tone 1 to 10.
    half_width_mm, half_height_mm : float
        Half the face's breadth and height, mm: a head about 150 mm broad and a face (chin to
        hairline) about 190 mm high (adult anthropometry, e.g. the ANSUR survey's head breadth
        of 145-155 mm; assumed round figures).
    hair_srgb, lips_srgb : tuple of int
        sRGB colours (assumed).
    """

    center_mm: tuple
    tone: int = 3
    half_width_mm: float = 72.0
    half_height_mm: float = 95.0
    hair_srgb: tuple = (45, 32, 25)
    lips_srgb: tuple = (165, 85, 80)

    def __post_init__(self):
        _check_tone(self.tone)


@dataclass(frozen=True)
class SkinArea:
    """A bare skin part behind the hands (a forearm, an upper arm, a bare body), a flat capsule.

    Attributes
    ----------
    a_mm, b_mm : tuple of float
        The capsule's ends, mm, world.
    radius_mm : float
    tone : int
        Monk Skin Tone 1 to 10.
    """

    a_mm: tuple
    b_mm: tuple
    radius_mm: float
    tone: int = 3

    def __post_init__(self):
        _check_tone(self.tone)


@dataclass(frozen=True)
class Strip:
    """A straight flat strip with square ends behind the hands (a door or window frame, a board's
    edge, a wooden hold's edge), drawn flat facing the camera.

    Attributes
    ----------
    a_mm, b_mm : tuple of float
        The ends of its centre line, mm, world.
    width_mm : float
    srgb : tuple of int
        Its colour, sRGB.
    gain : float
        Brightness factor on the linear colour (the renderer's ``skin_gain`` for a skin tone).
    """

    a_mm: tuple
    b_mm: tuple
    width_mm: float
    srgb: tuple
    gain: float = 1.0


#: The confuser scenes of :func:`confuser_scene`.
CONFUSERS = ("none", "face", "second hand", "body", "wood wall", "strip", "bare forearm")

#: A plywood wall and wooden holds, sRGB (assumed: birch plywood and oiled beech or ash holds,
#: the colours of unstained wood): they share skin's chroma, the confuser of a home wall.
PLYWOOD_SRGB = (214, 182, 138)
WOOD_HOLDS_SRGB = ((176, 128, 80), (150, 100, 60), (200, 160, 110), (120, 80, 48))


def wood_wall(params: SimParameters | None = None) -> SimParameters:
    """The simulator's parameters with a plywood wall and wooden holds (a grain-like texture twice
    as strong as the painted panels', assumed)."""
    params = params or SimParameters()
    hand = replace(params.hand, wall_srgb=PLYWOOD_SRGB, hold_colors_srgb=WOOD_HOLDS_SRGB,
                   wall_texture=2 * params.hand.wall_texture)
    return replace(params, hand=hand)


def confuser_scene(kind: str, state: HandState, rng: np.random.Generator,
                   params: SimParameters | None = None):
    """What stands beside or behind a hand in one of the :data:`CONFUSERS` scenes.

    The positions are drawn around the hand (the palm's centre about 50 mm from the wrist along
    the hand): a face beside the hand (its edge from 20 mm over the hand's edge to 60 mm away),
    the other hand beside it (same tone, any openness), a bare arm or body behind the wrist and
    lower palm (its axis 0-100 mm below the palm centre), a plywood wall with wooden holds, a
    straight strip touching the hand (``"strip"``: a frame edge or board 15-110 mm wide at any angle,
    of the hand's skin tone or of wood, its edge from 25 mm over the fist's outline to 5 mm off it,
    running out of the window), or a bare forearm (``"bare forearm"``: sleeve and band of the
    hand's skin, the arm leaving the window).

    Parameters
    ----------
    kind : str
        One of :data:`CONFUSERS`.
    state : HandState
        The hand the window is around.
    rng : numpy Generator
    params : SimParameters, optional

    Returns
    -------
    params : SimParameters
        The renderer's parameters (the wood wall's for ``"wood wall"``).
    confusers : tuple of Face, SkinArea or Strip
        For :class:`HandRenderer`'s ``confusers``.
    hands : list of HandState
        The hands to draw, the given one first.
    """
    if kind not in CONFUSERS:
        raise ValueError(f"kind: expected one of {', '.join(CONFUSERS)}, got {kind!r}")
    params = params or SimParameters()
    wrist = np.asarray(state.wrist_mm, float)
    palm = wrist + 50.0 * _unit(state.hand_axis)
    side = rng.choice([-1.0, 1.0])
    if kind == "face":
        # The face's centre: its half breadth plus the hand's (about 45 mm) plus the gap to the hand.
        offset = np.array([side * (72.0 + 45.0 + rng.uniform(-20.0, 60.0)), rng.uniform(-40.0, 40.0),
                           -rng.uniform(20.0, 150.0)])
        face = Face(tuple(palm + offset), tone=state.tone)
        return params, (face,), [state]
    if kind == "second hand":
        offset = np.array([side * rng.uniform(140.0, 200.0), rng.uniform(-50.0, 50.0),
                           -rng.uniform(0.0, 80.0)])
        other = replace(state, wrist_mm=wrist + offset, elbow_mm=np.asarray(state.elbow_mm) + offset,
                        marker_mm=np.asarray(state.marker_mm) + offset, openness=float(rng.uniform(0.0, 1.0)),
                        side="right" if state.side == "left" else "left", velocity_mm_s=np.zeros(3))
        return params, (), [state, other]
    if kind == "body":
        y = palm[1] - rng.uniform(0.0, 100.0)
        z = palm[2] - rng.uniform(60.0, 150.0)
        tilt = rng.uniform(-40.0, 40.0)
        # A forearm is about 35-45 mm in radius, a body broader (assumed).
        area = SkinArea((palm[0] - 260.0, y - tilt, z), (palm[0] + 260.0, y + tilt, z),
                        rng.uniform(40.0, 70.0), state.tone)
        return params, (area,), [state]
    if kind == "wood wall":
        return wood_wall(params), (), [state]
    if kind == "strip":
        # Widths from a finger's breadth (15-20 mm, the thinnest strip a finger could be taken for) to a
        # broad board; the fist's half breadth about 45 mm (a palm breadth of 80-90 mm, ANSUR).
        width = float(rng.uniform(15.0, 110.0))
        angle = float(rng.uniform(0.0, np.pi))
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        normal = np.array([-np.sin(angle), np.cos(angle), 0.0]) * side
        offset = 45.0 + 0.5 * width - rng.uniform(-5.0, 25.0)
        centre = palm + offset * normal - np.array([0.0, 0.0, rng.uniform(20.0, 120.0)])
        wood = rng.random() < 0.5
        srgb = WOOD_HOLDS_SRGB[int(rng.integers(len(WOOD_HOLDS_SRGB)))] if wood else \
            params.hand.skin_tones_srgb[state.tone - 1]
        # 800 mm each way: it runs out of any window (220 mm to the side at the hand).
        strip = Strip(tuple(centre - 800.0 * direction), tuple(centre + 800.0 * direction), width,
                      tuple(srgb), 1.0 if wood else params.hand.skin_gain)
        return params, (strip,), [state]
    if kind == "bare forearm":
        # A bare forearm: the sleeve and the band take the skin's colour (dimmed as the skin is).
        skin = np.asarray(params.hand.skin_tones_srgb[state.tone - 1], float)
        dim = _linear_to_srgb(_srgb_to_linear(skin) * params.hand.skin_gain)
        dim = tuple(int(v) for v in np.round(255.0 * dim))
        hand = replace(params.hand, sleeve_colors_srgb=(dim,), band_srgb=dim)
        return replace(params, hand=hand), (), [replace(state, sleeve=0)]
    return params, (), [state]


# --------------------------------------------------------------------- motions


@dataclass(frozen=True)
class HandMotion:
    """The ``hand`` scene: one hand in front of the wall that opens and closes continuously.

    The wrist sways on a small ellipse around ``center_mm`` while the hand closes
    to a fist and opens fully once per ``period_s`` (openness 0.5 - 0.5 cos).
    """

    center_mm: tuple = (-250.0, 0.0, 300.0)  # in front of the left RGB camera, about 2.3 m away
    sway_mm: tuple = (40.0, 25.0)  # assumed
    sway_period_s: float = 5.0
    period_s: float = 4.0
    tilt_rad: float = 0.25  # fingers lean towards the wall (assumed)
    side: str = "left"
    tone: int = 3
    sleeve: int = 0
    marker_offset_mm: float = 50.0  # as the climber's wrist marker (sim/climber.py)

    def __post_init__(self):
        _check_tone(self.tone)

    def at(self, t: float) -> HandState:
        """The hand at time t, s."""
        w = 2 * np.pi / self.sway_period_s
        c = np.asarray(self.center_mm, float)
        ax, ay = self.sway_mm
        wrist = c + np.array([ax * np.sin(w * t), ay * np.sin(2 * w * t), 0.0])
        velocity = np.array([ax * w * np.cos(w * t), 2 * ay * w * np.cos(2 * w * t), 0.0])
        axis = np.array([0.0, np.cos(self.tilt_rad), -np.sin(self.tilt_rad)])
        dorsal = np.array([0.0, np.sin(self.tilt_rad), np.cos(self.tilt_rad)])
        elbow = wrist + 260.0 * _unit([0.05, -0.85, 0.5])
        openness = 0.5 - 0.5 * np.cos(2 * np.pi * t / self.period_s)
        marker = wrist + self.marker_offset_mm * dorsal
        return HandState(wrist, elbow, axis, dorsal, float(openness), marker, velocity, self.side,
                         self.tone, self.sleeve)


def climber_hands(climber, t, tones=(3, 3), sleeve: int = 0, grip_speed_mm_s: float = 150.0):
    """Both hands of the simulated climber at time t (s), keyed ``"left"``, ``"right"``.

    The wrist, elbow and grip joints and the wrist markers come from the climber;
    a hand on its hold grips (closed) and opens as it travels to the next one
    (openness rises with the marker's speed, assumed: fully open at twice
    ``grip_speed_mm_s``). Times t of shape (T,) give a list of T such dicts, from
    one pass over the climber's pose, equal to one call per time.
    """
    times = np.asarray(t, float)
    if times.ndim > 1:
        raise ValueError("t must be a scalar or a 1-D array of times in s")
    flat = np.atleast_1d(times)
    n = len(flat)
    joints = climber.joints(flat)
    markers, velocities = climber.markers_and_velocities(flat)
    out = []
    for k in range(n):
        hands = {}
        for j, (side, index) in enumerate((("left", 0), ("right", 2))):
            wrist = joints[f"{side}_wrist"][k]
            axis = _unit(joints[f"{side}_grip"][k] - wrist)
            marker = markers[k, index]
            dorsal = _unit(marker - wrist)
            speed = float(np.linalg.norm(velocities[k, index]))
            openness = float(np.clip(speed / (2 * grip_speed_mm_s), 0.0, 1.0))
            hands[side] = HandState(wrist, joints[f"{side}_elbow"][k], axis, dorsal, openness, marker,
                                    velocities[k, index], side, int(tones[j]), sleeve)
        out.append(hands)
    return out[0] if times.ndim == 0 else out
