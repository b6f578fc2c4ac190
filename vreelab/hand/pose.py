"""Markerless hand pose: the opening width of a hand in an RGB window (thesis 4.4, 5.2.2, 6.5).

The stages of the thesis' RGB tracker (Fig. 4.5, 5.23, 5.24), each a function:

1. window selection (:func:`hand_window`, :func:`cut_window`): the 3-D hand
   marker is projected into the RGB camera and a square window whose side
   follows the hand's distance is cut around it;
2. skin segmentation in YCbCr (thesis 3.3.1; Eq. 3.7 is BT.601, whose luma
   weight of blue is 0.114, misprinted there as 0.144): fixed thresholds
   (:class:`SkinThresholds`) or a per-participant Gaussian colour model
   (:class:`SkinModel`), a small opening and closing, and the thesis' circular
   mask against an arm that runs through a corner of the window (with a skin model,
   a segment over much of the circle's edge holds background: the rim's colours
   are learned as confusers and the window segmented again);
3. palm centre and radius from the distance transform; arm direction from the
   palm centre to the marker;
4. fingertips: endpoints of the thinned hand, rotated by the arm direction,
   those above the palm centre;
5. opening width (the thesis' definition: median distance palm centre to
   fingertip minus palm radius, px) and ``openness`` in [0, 1], a scale-free
   figure (distances over the palm radius) that does not depend on how far the
   hand is from the camera.

:func:`estimate_hand_pose` runs stages 2-5 on one window.
:class:`HandPoseEstimator` is the stateful version for a session: it learns the
participant's skin colour (from a short calibration pose or from the palm of
the first confident frame) and updates it slowly from confident frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
from skimage.morphology import skeletonize

from ..camera import Camera, project_points, world_to_camera

_EMPTY_POINTS = np.zeros((0, 2))
_EMPTY_POINTS.setflags(write=False)


# --------------------------------------------------------------------- parameters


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
        (:meth:`SkinModel.with_confusers`; the skin's own core colours stay skin).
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


@dataclass(frozen=True)
class SkinThresholds:
    """Fixed skin thresholds in YCbCr: the classic box of Chai and Ngan.

    D. Chai and K. N. Ngan, "Face segmentation using skin-color map in videophone
    applications", IEEE TCSVT 9(4), 1999: Cr in [133, 173], Cb in [77, 127]
    (8-bit, BT.601). The thesis combines thresholded Cb and Cr channels the
    same way (5.2.2, after Yeo et al.); it gives no numbers.
    """

    cr_range: tuple = (133, 173)
    cb_range: tuple = (77, 127)
    min_luma: int = 10  # chroma of nearly black pixels is noise

    def classify(self, ycrcb: np.ndarray) -> np.ndarray:
        """Skin mask of an image in OpenCV's YCrCb order (H, W, 3) uint8 -> (H, W) uint8 0/1."""
        lower = np.array([self.min_luma, self.cr_range[0], self.cb_range[0]], np.uint8)
        upper = np.array([255, self.cr_range[1], self.cb_range[1]], np.uint8)
        return cv2.inRange(ycrcb, lower, upper) // 255


@dataclass(frozen=True)
class SkinModelParameters:
    """Parameters of the self-calibrating skin model (a Gaussian in Y, Cr, Cb).

    Attributes
    ----------
    max_mahalanobis : float
        A pixel is skin when its Mahalanobis distance to the model is below this
        (3.5: about 99.3 % of a three-dimensional normal).
    min_std : tuple of float
        Floor of the model's standard deviation in Y, Cr, Cb, DN: luma varies with
        shading over a hand far more than chroma does; the chroma floor covers
        JPEG chroma and sensor noise, so a model learned from an even patch stays usable.
    min_luma : int
        Pixels darker than this are never skin (their chroma is noise).
    update_rate : float
        Weight of one confident frame in the running model (a slow update).
    min_confidence : float
        Frames below this confidence do not update the model.
    confuser_blur_dn : float
        Standard deviation of the Gaussian that smooths the histogram of confusing
        background colours over (Cr, Cb), DN (about the sensor and JPEG chroma noise).
    min_confuser_distance : float
        Background pixels whose chroma lies within this Mahalanobis distance of the
        skin's mean chroma never count as confusers: the core of the skin's own colour
        is never given away, whatever else in the window shares it (the face, the
        other hand, a bare forearm). Chosen on the simulated hand (60 frames per tone):
        1.0 and 1.5 cost the medium tones 0.05-0.07 median IoU (warm holds and the
        wall's tail take skin's chroma tails), 3.0 leaves the white hold on the lightest
        tone in; 2.5 keeps every tone at 0.92 or more.
    confuser_update_rate : float
        Weight of one frame's background pixels in the running confuser histogram
        (faster than the skin model: holds come into view as the hand moves).
    min_confuser_pixels : int
        A frame with fewer background pixels inside the skin model adds nothing.
    """

    max_mahalanobis: float = 3.5
    min_std: tuple = (10.0, 2.5, 2.5)
    min_luma: int = 8
    update_rate: float = 0.05
    min_confidence: float = 0.6
    confuser_blur_dn: float = 1.0
    min_confuser_distance: float = 2.5
    confuser_update_rate: float = 0.3
    min_confuser_pixels: int = 30


class SkinModel:
    """The participant's skin colour: a Gaussian in (Y, Cr, Cb), optionally against
    the colours of the background that the Gaussian also accepts (the confusers).

    Luma is part of the model because on real scenes the chroma of skin is shared
    by much of the background (beige walls, wood, warm light); the variance
    learned in Y keeps the shading of the hand.

    The Gaussian alone cannot tell the lightest skin from a white hold, nor the
    darkest from a black sweatband: on the simulated hand their chroma lies about
    4 DN from the skin's (1.5 to 2 standard deviations of the floored model) and
    their luma inside the skin's shading range, so luma does not separate them
    either. Their chroma distributions overlap little, though (each about 1.5 DN
    wide): what is missing is knowledge of the background. ``confusers`` is that
    knowledge, a density over (Cr, Cb) of background pixels that the Gaussian
    accepts, learned from the window outside the hand (:meth:`with_confusers`);
    a chroma where that density is higher than the skin's own chroma density is
    not skin (a likelihood-ratio test with equal priors, as in Jones and Rehg's
    skin / non-skin histograms, "Statistical color models with application to skin
    detection", IJCV 46(1), 2002, restricted to the colours that matter).

    Parameters
    ----------
    mean : array_like of shape (3,)
        Mean (Y, Cr, Cb), DN.
    cov : array_like of shape (3, 3)
        Covariance, DN^2 (the floor ``min_std`` is added).
    params : SkinModelParameters, optional
    confusers : ndarray of shape (256, 256), optional
        Density (sums to 1) over (Cr, Cb) of background colours the Gaussian accepts.
    """

    def __init__(self, mean, cov, params: SkinModelParameters | None = None, confusers=None):
        self.params = params or SkinModelParameters()
        if confusers is not None:
            confusers = np.asarray(confusers, np.float32)
            if confusers.shape != (256, 256) or not np.all(np.isfinite(confusers)):
                raise ValueError(f"confusers: expected a finite (256, 256) density, got {confusers.shape}")
        self.confusers = confusers
        mean = np.asarray(mean, float).reshape(3)
        cov = np.asarray(cov, float).reshape(3, 3)
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise ValueError("mean, cov: expected finite numbers")
        self.mean = mean
        self.cov = 0.5 * (cov + cov.T) + self._floor()
        # Whitening: z = W (x - mean), |z| is the Mahalanobis distance.
        W = np.linalg.cholesky(np.linalg.inv(self.cov)).T
        self._transform = np.hstack([W, -(W @ mean)[:, None]]).astype(np.float32)
        self._lower, self._upper = self._luma_bounds()

    def _luma_bounds(self):
        """Per chroma (Cr, Cb) the range of Y inside the model: two 256 x 256 lookup tables.

        The 3-D Mahalanobis distance splits into the chroma part and the luma's
        deviation from its mean given the chroma, so ``m^2 < T^2`` is a range of Y.
        """
        cov, mean, T = self.cov, self.mean, self.params.max_mahalanobis
        cc = cov[1:, 1:]
        gain = np.linalg.solve(cc, cov[1:, 0])  # regression of Y on chroma
        var_y = cov[0, 0] - cov[0, 1:] @ gain
        # Tables indexed [Cb, Cr], so that raveled they are indexed by Cb * 256 + Cr: the
        # little-endian uint16 of a pixel's (Cr, Cb) bytes. Outer sums, not a 256 x 256 x 2 grid.
        dr = (np.arange(256.0) - mean[1])[None, :]
        db = (np.arange(256.0) - mean[2])[:, None]
        (a, b), (_, c) = np.linalg.inv(cc)
        chroma_m2 = a * dr * dr + 2 * b * dr * db + c * db * db
        center = mean[0] + gain[0] * dr + gain[1] * db
        half = np.sqrt(np.maximum(T ** 2 - chroma_m2, 0.0) * var_y)
        inside = chroma_m2 < T ** 2
        if self.confusers is not None:
            skin_density = np.exp(-0.5 * chroma_m2) / (2 * np.pi * np.sqrt(np.linalg.det(cc)))
            inside &= skin_density >= self.confusers.T
        lower = np.where(inside, np.maximum(np.ceil(center - half), self.params.min_luma), 256)
        upper = np.where(inside, np.floor(center + half), -1)
        # Y never exceeds 255: an upper bound of 255 or more is 255; empty ranges stay empty.
        return (np.clip(lower, 0, 256).astype(np.int16).ravel(),
                np.clip(upper, -1, 255).astype(np.int16).ravel())

    def _floor(self):
        return np.diag(np.asarray(self.params.min_std, float) ** 2)

    @classmethod
    def fit(cls, ycrcb_pixels, params: SkinModelParameters | None = None) -> SkinModel:
        """A model from sample pixels, robust to a minority of non-skin pixels.

        Parameters
        ----------
        ycrcb_pixels : array_like of shape (N, 3)
            Y, Cr, Cb values (OpenCV order), DN; at least 10 pixels bright enough.

        Returns
        -------
        SkinModel
        """
        params = params or SkinModelParameters()
        pixels = np.asarray(ycrcb_pixels, float).reshape(-1, 3)
        pixels = pixels[pixels[:, 0] >= params.min_luma]
        if len(pixels) < 10:
            raise ValueError(f"ycrcb_pixels: expected at least 10 pixels bright enough, got {len(pixels)}")
        floor = np.diag(np.asarray(params.min_std, float) ** 2)
        mean, cov = _robust_gaussian(pixels, floor)
        return cls(mean, cov, params)

    def updated(self, ycrcb_pixels, rate: float | None = None) -> SkinModel:
        """This model moved towards the colour of new sample pixels (N, 3) by ``rate``."""
        rate = self.params.update_rate if rate is None else float(rate)
        pixels = np.asarray(ycrcb_pixels, float).reshape(-1, 3)
        pixels = pixels[pixels[:, 0] >= self.params.min_luma]
        if len(pixels) < 10:
            return self
        floor = self._floor()
        mean, cov = _robust_gaussian(pixels, floor, self.mean, self.cov - floor)
        return SkinModel((1 - rate) * self.mean + rate * mean,
                         (1 - rate) * (self.cov - floor) + rate * cov, self.params, self.confusers)

    def with_confusers(self, ycrcb_pixels, rate: float | None = None) -> SkinModel:
        """This model with background pixels (N, 3) added to its confuser density by ``rate``.

        Only pixels the Gaussian accepts and whose chroma is at least
        ``min_confuser_distance`` from the skin's count; the first call sets the density.
        """
        p = self.params
        rate = p.confuser_update_rate if rate is None else float(rate)
        pixels = np.asarray(ycrcb_pixels, np.uint8).reshape(-1, 3)
        # The Gaussian alone decides (not :meth:`classify`, which already rejects known confusers).
        pixels = pixels[self.mahalanobis(pixels) < p.max_mahalanobis]
        if len(pixels):
            d = pixels[:, 1:].astype(float) - self.mean[1:]
            m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(self.cov[1:, 1:]), d)
            pixels = pixels[m2 >= p.min_confuser_distance ** 2]
        if len(pixels) < p.min_confuser_pixels:
            return self
        counts = np.zeros((256, 256), np.float32)
        np.add.at(counts, (pixels[:, 1], pixels[:, 2]), 1.0)
        counts = cv2.GaussianBlur(counts, (0, 0), p.confuser_blur_dn)
        counts /= counts.sum()
        density = counts if self.confusers is None else (1 - rate) * self.confusers + rate * counts
        return SkinModel(self.mean, self.cov - self._floor(), p, density)

    def mahalanobis(self, ycrcb) -> np.ndarray:
        """Mahalanobis distance to the model of (H, W, 3) or (N, 3) Y, Cr, Cb values."""
        values = np.asarray(ycrcb, np.float32)
        z = cv2.transform(values.reshape(-1, 1, 3), self._transform).reshape(values.shape)
        return np.sqrt(np.sum(z * z, axis=-1))

    def classify(self, ycrcb: np.ndarray) -> np.ndarray:
        """Skin mask of an image in OpenCV's YCrCb order (H, W, 3) uint8 -> (H, W) uint8 0/1."""
        ycrcb = np.asarray(ycrcb, np.uint8)
        y = ycrcb[..., 0]
        if ycrcb.ndim == 3 and ycrcb.shape[2] == 3 and ycrcb.flags.c_contiguous:
            # Each pixel's (Cr, Cb) bytes read in place as one little-endian uint16 (no copies).
            index = np.ndarray(ycrcb.shape[:2], "<u2", ycrcb, 1, (ycrcb.strides[0], 3))
        else:
            index = (ycrcb[..., 2].astype(np.int32) << 8) | ycrcb[..., 1]
        return ((y >= self._lower.take(index)) & (y <= self._upper.take(index))).view(np.uint8)

    def __repr__(self):
        std = np.round(np.sqrt(np.diag(self.cov)), 1).tolist()
        return f"SkinModel(mean={np.round(self.mean, 1).tolist()}, std={std})"


def _robust_gaussian(pixels, floor, mean=None, cov=None, iterations=4):
    """Mean and covariance (without ``floor``) of the main cluster of (N, 3) values (trimmed refits)."""
    if mean is None:
        mean = np.median(pixels, axis=0)
        mad = np.median(np.abs(pixels - mean), axis=0) * 1.4826
        cov = np.diag(mad ** 2)
    dims = pixels.shape[1]
    for _ in range(iterations):
        d = pixels - mean
        m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov + floor), d)
        # Trim beyond 3.5 sigma; keeps 99.3 % of a 3-D normal (variance shrinks by about 0.97).
        keep = m2 < 3.5 ** 2
        if keep.sum() <= dims + 2:
            break
        mean = pixels[keep].mean(axis=0)
        cov = np.cov(pixels[keep].T) / 0.97
    return mean, cov


# --------------------------------------------------------------------- window selection


def hand_window(camera: Camera, marker_mm, params: HandPoseParameters | None = None):
    """The square window around the projected hand marker, sized by the hand's distance.

    Parameters
    ----------
    camera : Camera
        The RGB camera (with pose), same world frame as the IR cameras.
    marker_mm : array_like of shape (3,)
        Hand marker, mm, world.
    params : HandPoseParameters, optional

    Returns
    -------
    box : tuple of int
        (xmin, ymin, xmax, ymax), px, xmax/ymax exclusive; may reach outside the image.
    marker_px : ndarray of shape (2,)
        The marker in window coordinates, px.
    expected_palm_radius_px : float
        The palm radius a hand at that distance has, px.
    """
    params = params or HandPoseParameters()
    marker = np.asarray(marker_mm, float).reshape(1, 3)
    if not np.all(np.isfinite(marker)):
        raise ValueError(f"marker_mm: expected finite coordinates, got {marker.ravel().tolist()}")
    depth = float(world_to_camera(camera, marker)[0, 2])
    if not np.isfinite(depth) or depth <= 0:
        raise ValueError(f"marker_mm: the marker is not in front of camera {camera.name!r}")
    uv = project_points(camera, marker)[0]
    f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    # At least 8 px: the window then meets the estimator's 16 px minimum.
    half = max(8, round(f * params.window_radius_mm / depth))
    cx, cy = round(uv[0]), round(uv[1])
    box = (cx - half, cy - half, cx + half, cy + half)
    return box, uv - np.array([box[0], box[1]], float), f * params.palm_radius_mm / depth


def calibration_disc(camera: Camera, marker_mm, box, params: HandPoseParameters | None = None):
    """Where the palm is in a window during the calibration pose: centre (2,) px and radius px.

    Parameters
    ----------
    camera : Camera
    marker_mm : array_like of shape (3,)
        The hand marker, mm, world.
    box : (xmin, ymin, xmax, ymax)
        The window (from :func:`hand_window`).
    params : HandPoseParameters, optional
    """
    params = params or HandPoseParameters()
    palm = np.asarray(marker_mm, float).reshape(1, 3) + np.asarray(params.calibration_offset_mm, float)
    depth = float(world_to_camera(camera, palm)[0, 2])
    uv = project_points(camera, palm)[0] - np.array([box[0], box[1]], float)
    f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    return uv, f * params.calibration_radius_mm / depth


def cut_window(image: np.ndarray, box):
    """The window ``box`` of an image, padded with zeros where it leaves the image.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    box : (xmin, ymin, xmax, ymax), px, max exclusive

    Returns
    -------
    window : ndarray of shape (ymax - ymin, xmax - xmin, 3), uint8
    valid : ndarray of shape (ymax - ymin, xmax - xmin), uint8 0/1
        1 where the window lies inside the image.
    """
    x0, y0, x1, y1 = (int(v) for v in box)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"box: expected xmin < xmax and ymin < ymax, got {tuple(box)}")
    height, width = image.shape[:2]
    if x1 <= 0 or y1 <= 0 or x0 >= width or y0 >= height:
        raise ValueError(f"box: {tuple(box)} lies outside the {width}x{height} image")
    window = np.zeros((y1 - y0, x1 - x0, *image.shape[2:]), image.dtype)
    valid = np.zeros((y1 - y0, x1 - x0), np.uint8)
    ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    window[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = image[iy0:iy1, ix0:ix1]
    valid[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = 1
    return window, valid


def circular_mask(shape) -> np.ndarray:
    """The thesis' binary circular mask: the window's inscribed circle (H, W) uint8 0/1."""
    return _circle(tuple(shape[:2])).copy()


@lru_cache(maxsize=8)
def _circle(shape):
    """:func:`circular_mask`, drawn once per window size (read-only)."""
    height, width = shape
    mask = np.zeros((height, width), np.uint8)
    radius = 0.5 * min(width, height)
    cv2.circle(mask, (round(8 * (width - 1) / 2), round(8 * (height - 1) / 2)), round(8 * radius), 1,
               thickness=-1, shift=3)
    mask.setflags(write=False)
    return mask


def to_ycrcb(window_bgr: np.ndarray) -> np.ndarray:
    """BT.601 YCbCr of a BGR uint8 window, in OpenCV's channel order Y, Cr, Cb (H, W, 3) uint8."""
    _check_window(window_bgr)
    return cv2.cvtColor(window_bgr, cv2.COLOR_BGR2YCrCb)


def _check_window(window_bgr):
    """ValueError naming ``window`` unless it is a non-empty (H, W, 3) uint8 array."""
    if not isinstance(window_bgr, np.ndarray):
        raise ValueError(f"window: expected an (H, W, 3) uint8 BGR array, got {type(window_bgr).__name__}")
    if window_bgr.ndim != 3 or window_bgr.shape[2] != 3 or window_bgr.dtype != np.uint8 \
            or window_bgr.size == 0:
        raise ValueError(f"window: expected a non-empty (H, W, 3) uint8 BGR image, got {window_bgr.dtype} "
                         f"{window_bgr.shape}")


def _valid_mask(valid, shape):
    """``valid`` as a (H, W) uint8 0/1 mask (any non-zero value is inside the image), or None."""
    if valid is None:
        return None
    valid = np.asarray(valid)
    if valid.shape != tuple(shape[:2]):
        raise ValueError(f"valid: expected shape {tuple(shape[:2])}, got {valid.shape}")
    return (valid != 0).view(np.uint8)


# --------------------------------------------------------------------- the estimate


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


def segment_skin(ycrcb: np.ndarray, skin, valid=None, params: HandPoseParameters | None = None):
    """Skin segmentation of a window: classification, opening, closing, circular mask.

    Parameters
    ----------
    ycrcb : ndarray of shape (H, W, 3), uint8
        The window in OpenCV's Y, Cr, Cb order.
    skin : SkinThresholds or SkinModel
    valid : ndarray of shape (H, W), optional
        Nonzero where the window lies inside the image.
    params : HandPoseParameters, optional

    Returns
    -------
    raw, mask : ndarray of shape (H, W), uint8 0/1
        The classification, and after morphology and the circular mask.
    """
    params = params or HandPoseParameters()
    raw = skin.classify(ycrcb)
    valid = _valid_mask(valid, ycrcb.shape)
    if valid is not None:
        raw &= valid
    side = min(ycrcb.shape[:2])
    k = max(3, round(side * params.morphology_fraction) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    mask = cv2.morphologyEx(raw, cv2.MORPH_OPEN, kernel)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    mask &= _circle(mask.shape[:2])
    return raw, mask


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
        Nonzero where the window lies inside the image (see :func:`cut_window`).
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
        palm is too small or too large for the circle's part inside the image.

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
    component = _hand_component(mask, anchor, np.pi * min_radius ** 2)
    if (component is not None and isinstance(skin, SkinModel)
            and _edge_fraction(component, valid) > params.max_edge_fraction):
        # The model also accepts the background that surrounds the hand: the circle's rim
        # is background but for the arm, so its colours are confusers; segment once more.
        retry = skin.with_confusers(_border_pixels(ycrcb, valid, params.border_fraction))
        if retry is not skin:
            raw, mask = segment_skin(ycrcb, retry, valid, params)
            component = _hand_component(mask, anchor, np.pi * min_radius ** 2)
        if component is not None and _edge_fraction(component, valid) > params.max_edge_fraction:
            return HandPose(False, skin=raw, mask=component)
    if component is not None and _passes_through(component, valid):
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
    distance = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    _, radius, _, (px, py) = cv2.minMaxLoc(distance)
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
    tips = _fingertips(endpoints, center, radius, arm, params)[:params.fingers]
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


def _hand_component(mask, anchor, min_area):
    """The connected segment nearest ``anchor`` among those of at least ``min_area`` px."""
    # Labelling only the mask's bounding box gives the same segments at a fraction of the cost.
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw == 0:
        return None
    _n, labels, stats, _ = cv2.connectedComponentsWithStats(mask[by:by + bh, bx:bx + bw], connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= min_area
    big[0] = False
    if not big[1:].any():
        return None
    ys, xs = np.nonzero(big[labels])
    nearest = np.argmin((xs + bx - anchor[0]) ** 2 + (ys + by - anchor[1]) ** 2)
    component = np.zeros_like(mask)
    component[by:by + bh, bx:bx + bw] = labels == labels[ys[nearest], xs[nearest]]
    return component


def _palm_center(component):
    """The pixel (x, y) of a segment farthest from its background, and that distance, px."""
    bx, by, bw, bh = cv2.boundingRect(component)
    crop = np.zeros((bh + 2, bw + 2), np.uint8)
    crop[1:-1, 1:-1] = component[by:by + bh, bx:bx + bw]
    distance = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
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


@lru_cache(maxsize=8)
def _circle_edge(shape):
    """The pixels (ys, xs) of the circular mask's edge of a window of ``shape`` (H, W)."""
    edge = cv2.morphologyEx(_circle(shape), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    ys, xs = np.nonzero(edge)
    ys.setflags(write=False)
    xs.setflags(write=False)
    return ys, xs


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
    joined = cv2.dilate(hits, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, labels = cv2.connectedComponents(joined, connectivity=8)
    ys, xs = np.nonzero(hits)
    label = labels[ys, xs]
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
    radius = cv2.minMaxLoc(cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE))[1]
    return max(1.0, min(float(side), 2.0 * radius))


def _border_pixels(ycrcb, valid, width_fraction):
    """The pixels (N, 3) of the circle's outer ring, ``width_fraction`` of its radius wide."""
    ring = circular_mask(ycrcb.shape)
    height, width = ycrcb.shape[:2]
    inner = round((1 - width_fraction) * 0.5 * min(width, height))
    cv2.circle(ring, (round((width - 1) / 2), round((height - 1) / 2)), inner, 0, thickness=-1)
    valid = _valid_mask(valid, ycrcb.shape)
    if valid is not None:
        ring &= valid
    return ycrcb[ring > 0]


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


def _fingertips(endpoints, center, radius, arm, params):
    """Endpoints above the palm centre once the arm points down, merged, farthest first."""
    if len(endpoints) == 0:
        return _EMPTY_POINTS
    # Rotate the points (not the image) so that the arm points along +y (down in the image).
    angle = np.arctan2(arm[0], arm[1])
    c, s = np.cos(angle), np.sin(angle)
    rotated = (endpoints - center) @ np.array([[c, -s], [s, c]]).T
    distance = np.hypot(rotated[:, 0], rotated[:, 1])
    # Above the palm centre, and outside the palm's inscribed circle (nothing inside it sticks out).
    keep = (rotated[:, 1] < 0) & (distance > radius)
    candidates = endpoints[keep][np.argsort(-distance[keep])]
    tips = []
    for p in candidates:
        if all(np.hypot(*(p - q)) > params.tip_merge_fraction * radius for q in tips):
            tips.append(p)
    return np.array(tips, float).reshape(-1, 2)


# --------------------------------------------------------------------- the session


def _background_pixels(ycrcb, hand, palm_radius_px, valid=None):
    """The pixels (N, 3) of the window's circle that are clearly not the hand: outside the
    hand's segment grown by half a palm radius (its blurred, anti-aliased rim stays out)."""
    k = 2 * max(1, round(0.5 * palm_radius_px)) + 1
    grown = cv2.dilate(hand, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    keep = (grown == 0) & (_circle(hand.shape[:2]) > 0)
    valid = _valid_mask(valid, ycrcb.shape)
    if valid is not None:
        keep &= valid > 0
    return ycrcb[keep]


def seed_pixels(ycrcb: np.ndarray, center_px, radius_px: float) -> np.ndarray:
    """The pixels (N, 3) Y, Cr, Cb of a disc of the window, to learn the skin colour from."""
    disc = np.zeros(ycrcb.shape[:2], np.uint8)
    cv2.circle(disc, (round(center_px[0]), round(center_px[1])), max(1, round(radius_px)), 1, -1)
    return ycrcb[disc > 0]


def seed_skin_model(window_bgr, center_px=None, radius_px=None,
                    params: SkinModelParameters | None = None,
                    prior: SkinThresholds | None = None) -> SkinModel:
    """A skin model learned from a disc of the window that lies on the hand.

    Parameters
    ----------
    window_bgr : ndarray of shape (H, W, 3), uint8
    center_px : array_like of shape (2,), optional
        Disc centre, px, on the palm (a calibration pose: the marker plus the known
        offset to the palm; or the window centre of a photo's window). Default: the
        window centre.
    radius_px : float, optional
        Default: 1/12 of the window side.
    params : SkinModelParameters, optional
    prior : SkinThresholds, optional
        When at least a third of the disc passes these broad thresholds, only those
        pixels are learned from (a disc that catches some background); otherwise
        the disc's main colour cluster is.

    Returns
    -------
    SkinModel
    """
    ycrcb = to_ycrcb(window_bgr)
    height, width = ycrcb.shape[:2]
    center = np.array([(width - 1) / 2, (height - 1) / 2]) if center_px is None else center_px
    radius = min(width, height) / 12 if radius_px is None else radius_px
    pixels = seed_pixels(ycrcb, center, radius)
    if prior is not None:
        inside = prior.classify(pixels[None]).ravel() > 0
        if inside.sum() >= max(10, len(pixels) / 3):
            pixels = pixels[inside]
    return SkinModel.fit(pixels, params)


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
