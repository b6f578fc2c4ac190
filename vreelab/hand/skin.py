"""Skin models and skin segmentation in YCbCr (thesis 3.3.1, 5.2.2 "Skin Segmentation", Fig. 5.23).

Thesis Eq. 3.7 is BT.601, whose luma weight of blue is 0.114 (misprinted there as
0.144); OpenCV's ``COLOR_BGR2YCrCb`` returns the channels in the order Y, Cr, Cb.
A window is classified by fixed thresholds (:class:`SkinThresholds`, the thesis' way)
or by a per-participant Gaussian colour model (:class:`SkinModel`) learned from a disc
on the hand (:func:`seed_skin_model`), then cleaned by a small opening and closing and
the circular mask (:func:`segment_skin`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._state import check_state
from .parameters import HandPoseParameters
from .window import _check_window, _circle, _valid_mask, circular_mask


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
        self._tables()

    def _tables(self):
        """The whitening of :meth:`mahalanobis`, from ``mean`` and ``cov``; the lookup tables of
        :meth:`classify` are built on its first call (a model that is only a step towards the
        next one, as in :meth:`updated` followed by :meth:`with_confusers`, never needs them)."""
        # Whitening: z = W (x - mean), |z| is the Mahalanobis distance.
        W = np.linalg.cholesky(np.linalg.inv(self.cov)).T
        self._transform = np.hstack([W, -(W @ self.mean)[:, None]]).astype(np.float32)
        self._bounds = None

    def _luma_tables(self):
        """The two tables of :meth:`_luma_bounds`, built once per model."""
        if self._bounds is None:
            self._bounds = self._luma_bounds()
        return self._bounds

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
        # little-endian uint16 of a pixel's (Cr, Cb) bytes. Only the chroma ellipse
        # chroma_m2 < T^2 can hold skin; its bounding box is mean +- T sqrt(diag(cc)) (two
        # cells more each side for rounding), and every cell outside it is an empty range.
        r0, r1 = _ellipse_span(mean[1], T * np.sqrt(cc[0, 0]))
        b0, b1 = _ellipse_span(mean[2], T * np.sqrt(cc[1, 1]))
        lower = np.full((256, 256), 256, np.int16)
        upper = np.full((256, 256), -1, np.int16)
        if r0 < r1 and b0 < b1:
            # Outer sums over the box, not a grid: cell by cell the same numbers as over all 256 x 256.
            dr = (np.arange(r0, r1, dtype=float) - mean[1])[None, :]
            db = (np.arange(b0, b1, dtype=float) - mean[2])[:, None]
            (a, b), (_, c) = np.linalg.inv(cc)
            chroma_m2 = a * dr * dr + 2 * b * dr * db + c * db * db
            center = mean[0] + gain[0] * dr + gain[1] * db
            half = np.sqrt(np.maximum(T ** 2 - chroma_m2, 0.0) * var_y)
            inside = chroma_m2 < T ** 2
            if self.confusers is not None:
                skin_density = np.exp(-0.5 * chroma_m2) / (2 * np.pi * np.sqrt(np.linalg.det(cc)))
                inside &= skin_density >= self.confusers.T[b0:b1, r0:r1]
            box_lower = np.where(inside, np.maximum(np.ceil(center - half), self.params.min_luma), 256)
            box_upper = np.where(inside, np.floor(center + half), -1)
            # Y never exceeds 255: an upper bound of 255 or more is 255; empty ranges stay empty.
            lower[b0:b1, r0:r1] = np.clip(box_lower, 0, 256)
            upper[b0:b1, r0:r1] = np.clip(box_upper, -1, 255)
        return lower.ravel(), upper.ravel()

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
        pixels = np.compress(self.mahalanobis(pixels) < p.max_mahalanobis, pixels, axis=0)
        if len(pixels):
            d = pixels[:, 1:].astype(float) - self.mean[1:]
            m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(self.cov[1:, 1:]), d)
            pixels = pixels[m2 >= p.min_confuser_distance ** 2]
        if len(pixels) < p.min_confuser_pixels:
            return self
        # Pixel counts per (Cr, Cb), exact in float32 (a window holds far fewer than 2^24 pixels).
        index = pixels[:, 1].astype(np.intp) * 256 + pixels[:, 2]
        counts = np.bincount(index, minlength=256 * 256).astype(np.float32).reshape(256, 256)
        counts = cv2.GaussianBlur(counts, (0, 0), p.confuser_blur_dn)
        counts /= counts.sum()
        density = counts if self.confusers is None else (1 - rate) * self.confusers + rate * counts
        return SkinModel(self.mean, self.cov - self._floor(), p, density)

    def state(self) -> dict:
        """The model as plain numbers (JSON-able); :meth:`from_state` rebuilds it.

        Returns
        -------
        dict
            ``mean`` (3,) Y, Cr, Cb, DN; ``cov`` (3, 3) DN^2, with the floor ``min_std``;
            ``confusers`` (256, 256) density over (Cr, Cb), or None.
        """
        confusers = None if self.confusers is None else self.confusers.tolist()
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist(), "confusers": confusers}

    @classmethod
    def from_state(cls, state: dict, params: SkinModelParameters | None = None) -> SkinModel:
        """The model of a :meth:`state`, equal to the saved one to the last bit.

        A model is a value (:meth:`updated` and :meth:`with_confusers` return new ones),
        so this builds a new model rather than changing one. The saved covariance already
        holds the floor, so it is taken as it is (adding the floor again would move it).

        Parameters
        ----------
        state : dict
            Of :meth:`state`.
        params : SkinModelParameters, optional
            Those of the saved model, for updates that continue exactly where it stopped.

        Raises
        ------
        ValueError
            Naming the key that is missing or has the wrong shape.
        """
        check_state(state, "SkinModel", ("mean", "cov", "confusers"))
        for key, shape in (("mean", (3,)), ("cov", (3, 3))):
            if np.shape(state[key]) != shape:
                raise ValueError(f"state: {key}: expected shape {shape}, got {np.shape(state[key])}")
        # The constructor checks the numbers and the density; its floored covariance is replaced.
        model = cls(state["mean"], state["cov"], params, state["confusers"])
        model.cov = np.asarray(state["cov"], float).reshape(3, 3)
        model._tables()
        return model

    def mahalanobis(self, ycrcb) -> np.ndarray:
        """Mahalanobis distance to the model of (H, W, 3) or (N, 3) Y, Cr, Cb values."""
        values = np.asarray(ycrcb, np.float32)
        z = cv2.transform(values.reshape(-1, 1, 3), self._transform).reshape(values.shape)
        z = z * z
        # The sum over the last axis as numpy's reduction adds it, (z0 + z1) + z2, without its
        # per-pixel overhead.
        return np.sqrt((z[..., 0] + z[..., 1]) + z[..., 2])

    def classify(self, ycrcb: np.ndarray) -> np.ndarray:
        """Skin mask of an image in OpenCV's YCrCb order (H, W, 3) uint8 -> (H, W) uint8 0/1."""
        ycrcb = np.asarray(ycrcb, np.uint8)
        y = ycrcb[..., 0]
        if ycrcb.ndim == 3 and ycrcb.shape[2] == 3 and ycrcb.flags.c_contiguous:
            # Each pixel's (Cr, Cb) bytes read in place as one little-endian uint16 (no copies).
            index = np.ndarray(ycrcb.shape[:2], "<u2", ycrcb, 1, (ycrcb.strides[0], 3))
        else:
            index = (ycrcb[..., 2].astype(np.int32) << 8) | ycrcb[..., 1]
        lower, upper = self._luma_tables()
        # One conversion of the index for both look-ups; the comparisons on a contiguous Y.
        index, y = index.astype(np.intp), np.ascontiguousarray(y)
        return ((y >= lower.take(index)) & (y <= upper.take(index))).view(np.uint8)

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


def to_ycrcb(window_bgr: np.ndarray) -> np.ndarray:
    """BT.601 YCbCr of a BGR uint8 window, in OpenCV's channel order Y, Cr, Cb (H, W, 3) uint8."""
    _check_window(window_bgr)
    return cv2.cvtColor(window_bgr, cv2.COLOR_BGR2YCrCb)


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


def seed_pixels(ycrcb: np.ndarray, center_px, radius_px: float) -> np.ndarray:
    """The pixels (N, 3) Y, Cr, Cb of a disc of the window, to learn the skin colour from."""
    disc = np.zeros(ycrcb.shape[:2], np.uint8)
    cv2.circle(disc, (round(center_px[0]), round(center_px[1])), max(1, round(radius_px)), 1, -1)
    return _pixels_where(ycrcb, disc)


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


def foreground_pixels(ycrcb, center_px, radius_px, valid=None, border_fraction: float = 0.1,
                      luma_step: int = 16) -> np.ndarray:
    """The pixels of a disc that the window's rim does not explain: the hand's, in a window centred on it.

    Only the forearm leaves the window's circle (``HandPoseParameters.max_edge_fraction``), so the
    circle's outer ring (``border_fraction`` of its radius wide) shows the background. A colour
    whose density in the disc is higher than in the ring is more than the background there (a
    likelihood ratio above 1 with the disc's own background share at most 1): the hand's. Colours
    are binned by (Y // ``luma_step``, Cr, Cb) and the densities smoothed over one chroma DN
    (about the sensor's and JPEG's chroma noise).

    Parameters
    ----------
    ycrcb : ndarray of shape (H, W, 3), uint8
    center_px : array_like of shape (2,)
        The disc's centre, px.
    radius_px : float
    valid : ndarray of shape (H, W), optional
        Nonzero where the window lies inside the image.
    border_fraction : float
    luma_step : int
        Width of a luma bin, DN: the shading over a hand spans tens of DN.

    Returns
    -------
    ndarray of shape (N, 3), uint8
        Y, Cr, Cb of the disc's foreground pixels (none when the ring is empty).
    """
    disc = seed_pixels(ycrcb, center_px, radius_px)
    ring = _border_pixels(ycrcb, valid, border_fraction)
    if len(ring) == 0 or len(disc) == 0:
        return disc[:0]
    levels = 256 // luma_step + 1

    def density(pixels):
        index = (pixels[:, 0].astype(np.intp) // luma_step) * 65536 + pixels[:, 1].astype(np.intp) * 256 \
            + pixels[:, 2]
        counts = np.bincount(index, minlength=levels * 65536).astype(np.float32).reshape(levels, 256, 256)
        for plane in counts:
            cv2.GaussianBlur(plane, (0, 0), 1.0, dst=plane)
        return counts / len(pixels), index

    inside, index = density(disc)
    outside, _ = density(ring)
    flat_inside, flat_outside = inside.reshape(-1), outside.reshape(-1)
    return disc[flat_inside[index] > flat_outside[index]]


def _border_pixels(ycrcb, valid, width_fraction):
    """The pixels (N, 3) of the circle's outer ring, ``width_fraction`` of its radius wide."""
    ring = circular_mask(ycrcb.shape)
    height, width = ycrcb.shape[:2]
    inner = round((1 - width_fraction) * 0.5 * min(width, height))
    cv2.circle(ring, (round((width - 1) / 2), round((height - 1) / 2)), inner, 0, thickness=-1)
    valid = _valid_mask(valid, ycrcb.shape)
    if valid is not None:
        ring &= valid
    return _pixels_where(ycrcb, ring)


def background_pixels(ycrcb, hand, palm_radius_px, valid=None) -> np.ndarray:
    """The pixels of the window's circle that are clearly not the hand, to learn the
    confusing background colours from (:meth:`SkinModel.with_confusers`).

    Parameters
    ----------
    ycrcb : ndarray of shape (H, W, 3), uint8
        The window in OpenCV's Y, Cr, Cb order.
    hand : ndarray of shape (H, W), uint8 0/1
        The hand's segment; it is grown by half a palm radius, so that its blurred,
        anti-aliased rim stays out.
    palm_radius_px : float
    valid : ndarray of shape (H, W), optional
        Nonzero where the window lies inside the image.

    Returns
    -------
    ndarray of shape (N, 3), uint8
        Y, Cr, Cb.
    """
    k = 2 * max(1, round(0.5 * palm_radius_px)) + 1
    keep = _circle(hand.shape[:2]).copy()
    bx, by, bw, bh = cv2.boundingRect(hand)
    if bw > 0:
        # The grown hand reaches k // 2 px past the hand's bounding box: dilate that part only.
        height, width = hand.shape[:2]
        x0, y0 = max(bx - k // 2, 0), max(by - k // 2, 0)
        x1, y1 = min(bx + bw + k // 2, width), min(by + bh + k // 2, height)
        grown = cv2.dilate(hand[y0:y1, x0:x1], cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        keep[y0:y1, x0:x1] &= grown == 0
    valid = _valid_mask(valid, ycrcb.shape)
    if valid is not None:
        keep &= valid
    return _pixels_where(ycrcb, keep)


def _pixels_where(ycrcb, mask):
    """``ycrcb[mask > 0]`` (N, 3) in the same order, without boolean indexing's per-pixel cost."""
    return np.compress(mask.ravel() > 0, ycrcb.reshape(-1, ycrcb.shape[-1]), axis=0)


def _ellipse_span(center, half_width):
    """The table cells [start, stop) of 0..255 within ``half_width`` (two cells more) of ``center``."""
    return max(0, int(np.floor(center - half_width)) - 2), min(256, int(np.ceil(center + half_width)) + 3)
