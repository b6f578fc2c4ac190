"""Fit the IR simulator's background and marker-spot parameters to real IR webcam frames.

The design asks that the simulated IR frames (:mod:`vreelab.sim.render`) get their
noise and spot parameters from real recordings, with provenance ("Honest figures").
The real frames are ``data/ir/luo-3cam``: three IR-filtered 640 x 480 USB webcams,
one active IR marker per frame (thesis 4.3.2 "Active Infrared Markers", 5.1.2 and
5.2.1 describe the same kind of camera and marker). This module fits, over plain
arrays:

* the sensor background (:func:`fit_background`): dark and clipped at 0, so a
  censored, quantised normal fitted by maximum likelihood;
* the marker spot (:func:`fit_spot`): background plus
  :func:`vreelab.sim.markers.spot_profile` (a uniform disc blurred by a Gaussian
  PSF), clipped at 255, by least squares.

Two properties of these files shape every fit:

* The recording tool drew a green text overlay "(x, y)" and a small dot (inside the
  spot, at its centroid) into each frame before saving. :func:`overlay_mask` finds
  it by colour; every fit excludes it. No single channel removes the overlay (away
  from the spot its text peaks at about 198 DN in BT.601 luma, 180 in red, 241 in
  green, 181 in blue), so it must be masked whatever the grey rule.
* The files are JPEG (quality about 95, 4:2:0 chroma subsampling, as OpenCV's
  ``imwrite`` writes them; whether the webcam also sent MJPEG is not recorded).
  The values are therefore shaped by compression: ringing within the 8 x 8 DCT blocks
  near edges, blocky 1-2 DN patches where the DC coefficient rounds up, and chroma
  at half resolution bleeding over 16 x 16 pixel blocks. :func:`jpeg_block_mask`
  widens an exclusion to the blocks it touches.

Grey rule (:func:`reduce_to_gray`): an IR image stored in colour is reduced to one
channel by BT.601 luma (``0.299 R + 0.587 G + 0.114 B``, OpenCV's ``BGR2GRAY``, as
:func:`vreelab.sources.images.read_gray` does). That is appropriate here: JPEG's
YCbCr is BT.601, so luma of the decoded frame gives back the file's own
full-resolution Y plane (on luo-3cam within 0.3 DN on average over the bright
pixels; up to 23 DN only where R, G or B clipped), while each of R, G and B is
rebuilt from it with half-resolution chroma and differs from it by 14-22 DN on
average there. The red channel does not remove the overlay (above) and the spot is
near-white, saturated in every channel, so red brings nothing for the spot either:
``evaluation/fit_ir_noise.py`` measures the same spot sizes (edge radius within
0.04 px), a slightly higher spot residual (11.1 against 10.9 DN) and the same
triangulation error (1.57 px) with red as with luma.

The analysis of the 15 frames (:func:`fit_real_frames`, run by ``evaluation/fit_ir_noise.py``)
fits every frame's background and spot, one PSF shared by all frames, triangulates the spot
centres and compares the grey rules and censoring levels.

The spot-centre guesses come from :func:`find_spots`, not from
:func:`vreelab.optical.detect_blobs`: :func:`fit_spot` cuts its patch around the rounded guess
and bounds the centre by it, and ``detect_blobs`` neither merges a spot that the masked overlay
dot cuts in two nor weights the same pixels, so its guesses would move some patches and with
them the fitted radius, PSF and level (see :func:`find_spots`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd
from scipy.optimize import least_squares, minimize, minimize_scalar
from scipy.special import erfcinv, log_ndtr

from ..camera import triangulate_points
from ..datasets import data_path, luo3cam_cameras
from ..sim.markers import spot_profile
from ..sources.images import read_image

#: Green excess G - max(R, B) above which a pixel was drawn by the overlay, DN. The IR
#: frames are near-grey (the excess stays below about 8 DN off the overlay, JPEG chroma
#: noise); the overlay's text reaches about 65 DN, its dot about 90 DN.
OVERLAY_CORE_EXCESS_DN = 30
#: A lower threshold, dilated by one pixel, for the overlay's rim: JPEG stores chroma at
#: half resolution, so a thin green stroke on black shows only part of its green excess
#: on pixels whose luma it still raises (up to about 195 DN on luo-3cam).
OVERLAY_RIM_EXCESS_DN = 12
OVERLAY_DILATION_PX = 1
#: Rim pixels at least this bright (BT.601 luma) are kept: the overlay's text never
#: reaches it (at most about 198 DN on luo-3cam), so they are marker pixels next to the
#: dot whose colour, not luma, the dot's chroma bled into.
OVERLAY_RIM_KEEP_LUMA_DN = 210
#: A pixel at or above this value is treated as "at least this" (censored) by
#: :func:`fit_spot`: compression pulls the saturated plateau of the real spots below
#: 255 (on luo-3cam the luma well inside the spots reads 227 to 251 DN, median 249,
#: and only 1 % is exactly 255), so those values are not the true level. The fitted
#: PSF and level depend on this choice; ``evaluation/fit_ir_noise.py`` shows how much.
CENSOR_DN = 220
#: The JPEG minimum coded unit with 4:2:0 chroma: 16 x 16 pixels.
JPEG_BLOCK_PX = 16

GRAY_RULES = ("luma", "red", "green", "blue")


@dataclass(frozen=True)
class BackgroundFit:
    """A censored, quantised normal fitted to the background pixels.

    Attributes
    ----------
    level_dn : float
        Mean of the normal before rounding and clipping at 0, DN (may be negative).
        NaN when the data do not identify it (see :func:`fit_background`).
    read_noise_dn : float
        Its standard deviation, DN; NaN likewise.
    zero_fraction : float
        Measured fraction of the used pixels that are exactly 0.
    above_10_fraction : float
        Measured fraction of the used pixels above 10 DN.
    n_pixels : int
        Number of pixels used.
    """

    level_dn: float
    read_noise_dn: float
    zero_fraction: float
    above_10_fraction: float
    n_pixels: int

    @property
    def margin_sigma(self) -> float:
        """How far below the first grey level the background sits, in read-noise units.

        ``(0.5 - level_dn) / read_noise_dn``: the fraction of zeros is Phi of it, so
        it is what the data fix even where level and noise trade off.
        """
        return (0.5 - self.level_dn) / self.read_noise_dn


@dataclass(frozen=True)
class SpotFit:
    """A marker spot fitted with :func:`vreelab.sim.markers.spot_profile`.

    Attributes
    ----------
    center : ndarray of shape (2,)
        Spot centre (x, y), px (pixel centres at integer coordinates).
    radius_px : float
        Radius of the disc (the sphere's image) before the PSF, px.
    psf_sigma_px : float
        Standard deviation of the Gaussian PSF, px.
    level_dn : float
        Level of the disc above the background before clipping at 255, DN.
    background_dn : float
        Background level in the patch, DN (includes any halo around the spot).
    edge_radius_px : float
        Radius at which the fitted profile crosses 127.5 DN, px
        (:func:`edge_radius_px`): the best-determined size of a saturated spot.
    saturated_fraction : float
        Fraction of the used pixels inside the fitted radius that are at or above the
        censoring level (saturated, as far as the JPEG lets one tell).
    rms_residual_dn : float
        Root-mean-square residual over the used pixels, DN (censored pixels count
        only where the model falls below the censoring level).
    n_pixels : int
        Number of pixels used.
    stderr : ndarray of shape (6,)
        Standard errors of (x, y, radius_px, psf_sigma_px, level_dn, background_dn)
        from the Jacobian at the solution, scaled by the residual variance (they
        treat the residuals as independent, which JPEG ringing is not).
    """

    center: np.ndarray
    radius_px: float
    psf_sigma_px: float
    level_dn: float
    background_dn: float
    edge_radius_px: float
    saturated_fraction: float
    rms_residual_dn: float
    n_pixels: int
    stderr: np.ndarray


def _check_bgr(bgr) -> np.ndarray:
    bgr = np.asarray(bgr)
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"bgr: expected an image of shape (H, W, 3), got {bgr.shape}")
    return bgr


def reduce_to_gray(bgr, rule: str = "luma") -> np.ndarray:
    """Reduce a colour-stored IR frame to one channel.

    Parameters
    ----------
    bgr : ndarray of shape (H, W, 3), uint8
        The frame in OpenCV's channel order.
    rule : {"luma", "red", "green", "blue"}
        ``"luma"`` (the default, and the toolkit's rule) is BT.601 luma as
        :func:`vreelab.sources.images.read_gray` computes it; the others pick one
        channel. See the module docstring for why luma.

    Returns
    -------
    ndarray of shape (H, W), uint8
    """
    bgr = _check_bgr(bgr)
    if rule == "luma":
        return cv2.cvtColor(np.ascontiguousarray(bgr, dtype=np.uint8), cv2.COLOR_BGR2GRAY)
    if rule not in GRAY_RULES:
        raise ValueError(f"rule: expected one of {GRAY_RULES}, got {rule!r}")
    return np.ascontiguousarray(bgr[:, :, {"blue": 0, "green": 1, "red": 2}[rule]])


def overlay_mask(
    bgr,
    core_excess_dn: float = OVERLAY_CORE_EXCESS_DN,
    rim_excess_dn: float = OVERLAY_RIM_EXCESS_DN,
    dilation_px: int = OVERLAY_DILATION_PX,
    keep_luma_dn: float = OVERLAY_RIM_KEEP_LUMA_DN,
) -> np.ndarray:
    """Pixels of the green text overlay and dot that the recording tool drew.

    With ``excess = G - max(R, B)``, a pixel is overlay if

    * ``excess > core_excess_dn`` (a drawn pixel: its luma is the overlay's), or
    * it lies within ``dilation_px`` of a pixel with ``excess > rim_excess_dn``
      (the text's dim rim and JPEG's half-resolution chroma around it) and its
      BT.601 luma is below ``keep_luma_dn``.

    The second rule keeps the saturated marker pixels around the dot (the dot is
    drawn at the marker's centroid): the dot's colour bleeds into them through the
    subsampled chroma, but their luma, stored at full resolution, is the marker's.

    Parameters
    ----------
    bgr : ndarray of shape (H, W, 3), uint8
    core_excess_dn, rim_excess_dn : float
        Thresholds on G - max(R, B), DN.
    dilation_px : int
        Dilation radius of the rim, px (a (2 d + 1)-square structuring element).
    keep_luma_dn : float
        Rim pixels at least this bright (luma, DN) are not overlay.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    bgr = _check_bgr(bgr)
    wide = bgr.astype(np.int16)
    excess = wide[:, :, 1] - np.maximum(wide[:, :, 0], wide[:, :, 2])
    rim = (excess > rim_excess_dn).astype(np.uint8)
    if dilation_px > 0:
        rim = cv2.dilate(rim, np.ones((2 * dilation_px + 1,) * 2, np.uint8))
    luma = reduce_to_gray(bgr, "luma")
    return (excess > core_excess_dn) | ((rim > 0) & (luma < keep_luma_dn))


def jpeg_block_mask(mask, block_px: int = JPEG_BLOCK_PX, margin_px: int = 2) -> np.ndarray:
    """Widen a mask to every JPEG block that it (grown by ``margin_px``) touches.

    JPEG's compression errors of an edge spread over the whole DCT block holding
    it, and 4:2:0 chroma (upsampled with its neighbours) over the 16 x 16 blocks
    around it, so the pixels of those blocks do not show the sensor's background.

    Parameters
    ----------
    mask : ndarray of shape (H, W), bool
    block_px : int
        Block size, px (16 for 4:2:0 JPEG, 8 for grey JPEG).
    margin_px : int
        Growth of the mask before it is mapped to blocks, px.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask: expected shape (H, W), got {mask.shape}")
    grown = mask.astype(np.uint8)
    if margin_px > 0:
        grown = cv2.dilate(grown, np.ones((2 * margin_px + 1,) * 2, np.uint8))
    h, w = mask.shape
    hb, wb = -(-h // block_px), -(-w // block_px)
    padded = np.zeros((hb * block_px, wb * block_px), bool)
    padded[:h, :w] = grown > 0
    blocks = padded.reshape(hb, block_px, wb, block_px).any(axis=(1, 3))
    return np.repeat(np.repeat(blocks, block_px, 0), block_px, 1)[:h, :w]


def disc_mask(shape, centers, radius_px: float) -> np.ndarray:
    """Pixels within ``radius_px`` of any of the ``centers``.

    Parameters
    ----------
    shape : tuple (H, W)
    centers : array_like of shape (N, 2)
        (x, y), px.
    radius_px : float

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    rows, cols = np.indices(shape)
    mask = np.zeros(shape, bool)
    for x, y in np.asarray(centers, float).reshape(-1, 2):
        mask |= (cols - x) ** 2 + (rows - y) ** 2 <= radius_px**2
    return mask


def find_spots(gray, exclude=None, threshold_dn: float = 128, min_area_px: int = 3,
               merge_px: int = OVERLAY_DILATION_PX + 1) -> np.ndarray:
    """Bright blobs outside the excluded pixels, brightest first: the spot-centre guesses.

    Pixels above ``threshold_dn`` and not excluded are grouped into blobs; blobs
    closer than ``merge_px`` are one (the overlay's dot, masked, leaves a hole that
    can cut a small spot in pieces). Each blob's centre is the intensity-weighted
    mean of its pixels, and blobs are ordered by their summed grey level.

    This is not the tracker's :func:`vreelab.optical.detect_blobs`, which keeps the two
    pieces of a cut spot apart and weights a fringe around each blob. On luo-3cam (same
    threshold and mask) its centres differ from these by up to 0.28 px (0.16 px with its
    unweighted centroid), which moves :func:`fit_spot`'s patch, cut around the rounded guess,
    by a pixel in two or three frames; one frame gets two spots instead of one, and at 20 DN
    seven frames get more blobs. ``evaluation/fit_ir_noise.py`` would then report other fits
    (free fits' radius up to 2.3 px and level up to 1e5 DN apart along their valley, the
    shared fits' radius up to 0.09 px), so this finder stays.

    Parameters
    ----------
    gray : ndarray of shape (H, W)
        Grey frame, DN.
    exclude : ndarray of shape (H, W), bool, optional
        Pixels to ignore (the overlay).
    threshold_dn : float
        Detection threshold, DN.
    min_area_px : int
        Smallest blob kept, px.
    merge_px : int
        Blobs whose pixels are at most this far apart are merged, px.

    Returns
    -------
    ndarray of shape (N, 2)
        Blob centres (x, y), px.
    """
    gray = np.asarray(gray, dtype=float)
    if gray.ndim != 2:
        raise ValueError(f"gray: expected shape (H, W), got {gray.shape}")
    bright = gray > threshold_dn
    if exclude is not None:
        bright &= ~np.asarray(exclude, bool)
    grouped = bright.astype(np.uint8)
    if merge_px > 0:
        grouped = cv2.dilate(grouped, np.ones((2 * merge_px + 1,) * 2, np.uint8))
    n, labels = cv2.connectedComponents(grouped, connectivity=8)
    labels = np.where(bright, labels, 0)
    weights = np.where(bright, gray, 0.0)
    areas = np.bincount(labels.ravel(), minlength=n)[1:]
    totals = np.bincount(labels.ravel(), weights.ravel(), minlength=n)[1:]
    rows, cols = np.indices(gray.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        xs = np.bincount(labels.ravel(), (weights * cols).ravel(), minlength=n)[1:] / totals
        ys = np.bincount(labels.ravel(), (weights * rows).ravel(), minlength=n)[1:] / totals
    keep = np.flatnonzero(areas >= min_area_px)
    keep = keep[np.argsort(-totals[keep], kind="stable")]
    return np.column_stack([xs[keep], ys[keep]])


def _log_interval_probability(a, b):
    """log(Phi(b) - Phi(a)) for a < b, accurate in both tails."""
    upper = a > 0  # reflect so that both ends lie in the lower tail where it matters
    lo, hi = np.where(upper, -b, a), np.where(upper, -a, b)
    log_hi, log_lo = log_ndtr(hi), log_ndtr(lo)
    with np.errstate(divide="ignore"):
        return log_hi + np.log1p(-np.exp(log_lo - log_hi))


def quantized_normal_log_probability(levels, mu, sigma, max_dn: int = 255) -> np.ndarray:
    """Log probability of each grey level under a rounded, clipped normal.

    A value ``v ~ N(mu, sigma)`` is rounded to the nearest integer and clipped to
    [0, ``max_dn``]: P(0) = Phi((0.5 - mu) / sigma), P(k) = Phi((k + 0.5 - mu) /
    sigma) - Phi((k - 0.5 - mu) / sigma), P(max_dn) = 1 - Phi((max_dn - 0.5 - mu) /
    sigma).

    Parameters
    ----------
    levels : array_like of int
        Grey levels, DN.
    mu, sigma : float
        Mean and standard deviation before rounding and clipping, DN.
    max_dn : int

    Returns
    -------
    ndarray like ``levels``
    """
    k = np.asarray(levels, dtype=float)
    a = np.where(k <= 0, -np.inf, (k - 0.5 - mu) / sigma)
    b = np.where(k >= max_dn, np.inf, (k + 0.5 - mu) / sigma)
    return _log_interval_probability(a, b)


def fit_background(gray_frames, exclude=None) -> BackgroundFit:
    """Fit the dark, clipped background by maximum likelihood.

    The sensor background sits near 0 and the camera clips it there, so most
    pixels are exactly 0: the mean and standard deviation of the pixel values
    would be biased. The model is a normal ``N(level_dn, read_noise_dn)`` rounded
    to integers and clipped at 0 and 255 (see
    :func:`quantized_normal_log_probability`), fitted by maximising the likelihood
    of the histogram of the used pixels (Nelder-Mead over ``(mu, log sigma)``).

    The pixels are assumed independent. In JPEG files they are not: compression
    rounds small noise to 0 and turns what survives into blocky patches, so on
    JPEG frames the fit describes the background as the file shows it, not the
    sensor before compression (exclude the blocks around bright content with
    :func:`jpeg_block_mask` to keep ringing out of it). On luo-3cam the few
    non-zero background pixels (about 2 in 10 000) are 1-2 DN patches in a handful
    of blocks: there the fit is pinned by the zero fraction, i.e. by
    :attr:`BackgroundFit.margin_sigma`, while the split into level and noise rests
    on the tail of those patches.

    When the used pixels take fewer than two distinct non-zero levels the
    likelihood has no maximum at a finite ``read_noise_dn`` (all zeros: any level
    far enough below 0 fits), and ``level_dn`` and ``read_noise_dn`` are NaN.

    Parameters
    ----------
    gray_frames : array_like of shape (H, W) or (F, H, W), integer DN
        One or more grey frames (pooled).
    exclude : array_like of bool, broadcastable to ``gray_frames``, optional
        Pixels not to use (the marker's neighbourhood, the overlay).

    Returns
    -------
    BackgroundFit
    """
    frames = np.asarray(gray_frames)
    if frames.ndim not in (2, 3):
        raise ValueError(f"gray_frames: expected shape (H, W) or (F, H, W), got {frames.shape}")
    if exclude is None:
        values = frames.ravel()
    else:
        try:
            keep = ~np.broadcast_to(np.asarray(exclude, bool), frames.shape)
        except ValueError:
            raise ValueError(
                f"exclude: shape {np.shape(exclude)} does not match gray_frames {frames.shape}"
            ) from None
        values = frames[keep]
    if values.size == 0:
        raise ValueError("gray_frames: no pixel left after the exclusion")
    values = np.clip(np.rint(values), 0, 255).astype(np.int64)
    counts = np.bincount(values, minlength=256)
    n = int(values.size)
    zero_fraction = counts[0] / n
    above_10 = counts[11:].sum() / n
    levels = np.flatnonzero(counts)
    if np.count_nonzero(levels > 0) < 2:
        return BackgroundFit(np.nan, np.nan, float(zero_fraction), float(above_10), n)
    used = counts[levels]

    def negative_log_likelihood(theta):
        return -np.dot(used, quantized_normal_log_probability(levels, theta[0], np.exp(theta[1])))

    mean = values.mean()
    start = np.array([mean, np.log(max(values.std(), 0.5))])
    result = minimize(negative_log_likelihood, start, method="Nelder-Mead",
                      options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000})
    # A second start from the other side guards against the flat region far below 0.
    other = minimize(negative_log_likelihood, np.array([-2.0, 0.0]), method="Nelder-Mead",
                     options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000})
    if other.fun < result.fun:
        result = other
    mu, log_sigma = result.x
    return BackgroundFit(float(mu), float(np.exp(log_sigma)), float(zero_fraction),
                         float(above_10), n)


def render_spot(shape, center, radius_px, psf_sigma_px, level_dn, background_dn=0.0,
                max_dn: float = 255) -> np.ndarray:
    """Background plus :func:`vreelab.sim.markers.spot_profile`, clipped to [0, max_dn].

    The model that :func:`fit_spot` fits (no noise, no rounding).

    Parameters
    ----------
    shape : tuple (H, W)
    center : array_like of shape (2,)
        (x, y), px.
    radius_px, psf_sigma_px, level_dn, background_dn : float
    max_dn : float

    Returns
    -------
    ndarray of shape (H, W), float, DN
    """
    rows, cols = np.indices(shape)
    rho = np.hypot(cols - center[0], rows - center[1])
    return np.clip(background_dn + spot_profile(rho, radius_px, psf_sigma_px, level_dn), 0, max_dn)


def edge_radius_px(radius_px, psf_sigma_px, level_dn, background_dn=0.0, crossing_dn=127.5):
    """Radius at which a fitted spot's profile crosses ``crossing_dn``, px.

    For a saturated spot the disc radius, PSF and level trade off against each
    other along a valley of almost equal fit; the radius of the half-scale
    crossing stays put along it, so it is the size the frames determine best.

    Parameters
    ----------
    radius_px, psf_sigma_px, level_dn, background_dn : float or array_like
        Parameters of :func:`vreelab.sim.markers.spot_profile` plus background.
    crossing_dn : float
        Grey level of the crossing (absolute, DN).

    Returns
    -------
    float or ndarray, px; NaN where the profile never reaches ``crossing_dn``.
    """
    fraction = (crossing_dn - np.asarray(background_dn, float)) / np.asarray(level_dn, float)
    with np.errstate(invalid="ignore"):
        offset = np.sqrt(2.0) * np.asarray(psf_sigma_px, float) * erfcinv(2.0 * fraction)
    valid = (fraction > 0) & (fraction < 1)
    return np.where(valid, np.asarray(radius_px, float) + offset, np.nan)[()]


#: Starting PSF widths of :func:`fit_spot`, px: the fit of a small saturated spot has
#: shallow valleys, so it starts from a sharp, a medium and a soft edge and keeps the best.
_SIGMA_STARTS_PX = (0.4, 0.8, 1.6)


def fit_spot(gray, center_guess, exclude=None, patch_radius: int = 15,
             censor_dn: float = CENSOR_DN, psf_sigma_px: float | None = None) -> SpotFit:
    """Least-squares fit of one marker spot over a square patch.

    The model is ``clip(b + spot_profile(|p - c|, R, sigma, L), 0, 255)`` with
    free centre ``c``, radius ``R``, PSF ``sigma``, level ``L`` and background
    ``b``, evaluated at pixel centres (as the simulator renders it; the pixel's
    own area is part of the fitted ``sigma``). Saturation is handled as
    censoring: a data pixel at or above ``censor_dn`` says only "at least
    ``censor_dn``", so its residual is ``min(model - censor_dn, 0)`` (zero
    wherever the clipped model reaches it); other pixels have residual ``model -
    data``. The level above saturation is therefore seen only through the shape
    of the edge: for a small, sharp, saturated spot ``R``, ``sigma`` and ``L``
    trade off along a shallow valley (see ``stderr``, and
    :func:`edge_radius_px` for the well-determined size); where the edge fits
    best as a step the level runs to its upper bound, 1e5 DN. The fit starts from
    several edge widths and keeps the lowest cost.

    Parameters
    ----------
    gray : ndarray of shape (H, W)
        Grey frame, DN.
    center_guess : array_like of shape (2,)
        (x, y), px, e.g. from :func:`find_spots`.
    exclude : ndarray of shape (H, W), bool, optional
        Pixels not to use (the overlay).
    patch_radius : int
        Half-size of the square patch around the guess, px.
    censor_dn : float
        Values at or above it are treated as censored, DN (255 for clean 8-bit
        frames; lower for JPEG frames, see :data:`CENSOR_DN`).
    psf_sigma_px : float, optional
        Hold the PSF at this value instead of fitting it (its ``stderr`` is then 0).

    Returns
    -------
    SpotFit
    """
    gray = np.asarray(gray, dtype=float)
    if gray.ndim != 2:
        raise ValueError(f"gray: expected shape (H, W), got {gray.shape}")
    guess = np.asarray(center_guess, dtype=float).ravel()
    if guess.shape != (2,) or not np.all(np.isfinite(guess)):
        raise ValueError(f"center_guess: expected a finite (x, y), got {center_guess!r}")
    if psf_sigma_px is not None and not psf_sigma_px > 0:
        raise ValueError(f"psf_sigma_px: expected a positive width, got {psf_sigma_px!r}")
    h, w = gray.shape
    x0, y0 = np.rint(guess).astype(int)
    r0, r1 = max(y0 - patch_radius, 0), min(y0 + patch_radius + 1, h)
    c0, c1 = max(x0 - patch_radius, 0), min(x0 + patch_radius + 1, w)
    if r0 >= r1 or c0 >= c1:
        raise ValueError(f"center_guess: {tuple(guess)} lies outside the image of shape {gray.shape}")
    rows, cols = np.mgrid[r0:r1, c0:c1]
    used = np.ones(rows.shape, bool)
    if exclude is not None:
        exclude = np.asarray(exclude, bool)
        if exclude.shape != gray.shape:
            raise ValueError(f"exclude: expected shape {gray.shape}, got {exclude.shape}")
        used = ~exclude[r0:r1, c0:c1]
    x, y, data = cols[used].astype(float), rows[used].astype(float), gray[r0:r1, c0:c1][used]
    if data.size < 12:
        raise ValueError(f"center_guess: only {data.size} usable pixels around {tuple(guess)}")
    censored = data >= censor_dn
    free = np.ones(6, bool)
    if psf_sigma_px is not None:
        free[3] = False

    def full(theta_free, sigma):
        theta = np.empty(6)
        theta[free] = theta_free
        if not free[3]:
            theta[3] = sigma
        return theta

    def residuals(theta_free, sigma):
        t = full(theta_free, sigma)
        m = np.clip(t[5] + spot_profile(np.hypot(x - t[0], y - t[1]), t[2], t[3], t[4]), 0, 255)
        return np.where(censored, np.minimum(m - censor_dn, 0.0), m - data)

    dark = data[data < 0.5 * data.max()]
    bright_area = np.count_nonzero(data > 0.5 * data.max())
    span = patch_radius / 2
    lower = np.array([guess[0] - span, guess[1] - span, 0.2, 0.1, 1.0, -64.0])
    upper = np.array([guess[0] + span, guess[1] + span, float(patch_radius), 10.0, 1e5, 255.0])
    best = None
    sigmas = _SIGMA_STARTS_PX if psf_sigma_px is None else (float(psf_sigma_px),)
    for sigma in sigmas:
        start = np.array([guess[0], guess[1], max(np.sqrt(bright_area / np.pi), 1.0), sigma,
                          max(data.max(), 1.0) * (1.5 if censored.any() else 1.0),
                          float(np.median(dark)) if dark.size else 0.0])
        start = np.clip(start, lower + 1e-6, upper - 1e-6)
        fit = least_squares(residuals, start[free], bounds=(lower[free], upper[free]),
                            x_scale="jac", args=(sigma,))
        if best is None or fit.cost < best[0].cost:
            best = (fit, sigma)
    fit, sigma = best
    theta = full(fit.x, sigma)
    r = fit.fun
    dof = max(r.size - int(free.sum()), 1)
    stderr = np.zeros(6)
    stderr[free] = np.sqrt(np.diag(np.linalg.pinv(fit.jac.T @ fit.jac)) * (r @ r) / dof)
    inside = np.hypot(x - theta[0], y - theta[1]) <= theta[2]
    saturated = float(censored[inside].mean()) if inside.any() else float("nan")
    return SpotFit(
        center=theta[:2].copy(), radius_px=float(theta[2]), psf_sigma_px=float(theta[3]),
        level_dn=float(theta[4]), background_dn=float(theta[5]),
        edge_radius_px=float(edge_radius_px(theta[2], theta[3], theta[4], theta[5])),
        saturated_fraction=saturated, rms_residual_dn=float(np.sqrt(np.mean(r**2))),
        n_pixels=int(data.size), stderr=stderr,
    )


def fit_shared_psf(gray_frames, center_guesses, excludes=None, patch_radius: int = 15,
                   censor_dn: float = CENSOR_DN, sigma_range_px=(0.15, 3.0)):
    """One PSF width for several frames of the same lens, then each spot refitted with it.

    A single frame hardly separates the PSF from the level of a saturated spot
    (see :func:`fit_spot`); the lens, though, is the same in every frame. The
    shared ``sigma`` maximises the profile likelihood of all frames with each
    frame's own unknown noise variance, i.e. minimises ``sum_i n_i log SS_i(sigma)``
    where ``SS_i`` is frame i's residual sum of squares with its other parameters
    refitted (bounded scalar search).

    Parameters
    ----------
    gray_frames : sequence of ndarray of shape (H, W)
        Grey frames, DN.
    center_guesses : array_like of shape (F, 2)
        One spot-centre guess (x, y) per frame, px.
    excludes : sequence of ndarray of shape (H, W), bool, optional
        Per-frame pixels not to use.
    patch_radius : int
    censor_dn : float
        As in :func:`fit_spot`.
    sigma_range_px : tuple of float
        Search interval for the PSF width, px.

    Returns
    -------
    psf_sigma_px : float
    fits : list of SpotFit
        Each frame fitted with the PSF held at ``psf_sigma_px``.
    """
    frames = list(gray_frames)
    guesses = np.asarray(center_guesses, float).reshape(-1, 2)
    if len(frames) != len(guesses) or not frames:
        raise ValueError(
            f"center_guesses: expected one (x, y) per frame ({len(frames)}), got {len(guesses)}"
        )
    excludes = [None] * len(frames) if excludes is None else list(excludes)
    if len(excludes) != len(frames):
        raise ValueError(f"excludes: expected one mask per frame ({len(frames)}), got {len(excludes)}")

    def fits_at(sigma):
        return [fit_spot(g, c, e, patch_radius, censor_dn, psf_sigma_px=sigma)
                for g, c, e in zip(frames, guesses, excludes, strict=True)]

    def objective(sigma):
        return sum(f.n_pixels * np.log(f.n_pixels * f.rms_residual_dn**2 + 1e-12) for f in fits_at(sigma))

    # A coarse grid first: the profile is shallow and need not be unimodal.
    grid = np.geomspace(*sigma_range_px, 12)
    values = [objective(s) for s in grid]
    k = int(np.argmin(values))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    result = minimize_scalar(objective, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3})
    sigma = float(result.x) if result.fun <= values[k] else float(grid[k])
    return sigma, fits_at(sigma)


# ---------------------------------------------------------------- the real frames (data/ir/luo-3cam)
#: The real set: three webcams, five frame sets.
REAL_CAMERAS = (0, 1, 2)
REAL_IMAGES = (0, 1, 2, 3, 4)
#: Blobs above this (luma, DN) are kept out of the background: the marker and, in
#: camera_0/image_2, a faint ambient IR source (peak about 110 DN).
BLOB_THRESHOLD_DN = 20
#: Radius around each blob kept out of the background, px: the flare of the nearest,
#: brightest spot (camera_1/image_4) reaches about 60 px.
BLOB_CLEARANCE_PX = 64


def background_exclusion(gray, overlay, centers, clearance_px: float) -> np.ndarray:
    """The overlay and the discs of ``clearance_px`` around ``centers`` (N, 2) px, widened to the
    JPEG blocks they touch (:func:`jpeg_block_mask`): the pixels that do not show the background.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    return jpeg_block_mask(overlay | disc_mask(gray.shape, centers, clearance_px))


def load_real_frames(folder=None) -> list[dict]:
    """The 15 frames of ``data/ir/luo-3cam`` with their grey image, overlay and spots.

    Returns
    -------
    list of dict
        Per frame, camera by camera: ``camera``, ``image`` (numbers), ``path``, ``bgr`` (H, W, 3)
        uint8, ``gray`` (H, W) uint8 (:func:`reduce_to_gray`), ``overlay`` (H, W) bool,
        ``spots`` (N, 2) px (:func:`find_spots` outside the overlay, brightest first),
        ``n_blobs`` (blobs above :data:`BLOB_THRESHOLD_DN`) and ``background_exclude`` (H, W)
        bool (:func:`background_exclusion` around them).
    """
    folder = data_path("ir", "luo-3cam") if folder is None else folder
    frames = []
    for c in REAL_CAMERAS:
        for i in REAL_IMAGES:
            path = folder / f"camera_{c}" / f"image_{i}.jpg"
            bgr = read_image(path)
            if bgr.ndim != 3:
                raise ValueError(f"{path}: expected a colour JPEG")
            gray = reduce_to_gray(bgr)
            overlay = overlay_mask(bgr)
            spots = find_spots(gray, overlay)
            if len(spots) == 0:
                raise ValueError(f"camera_{c}/image_{i}.jpg: no spot above 128 DN outside the overlay")
            blobs = find_spots(gray, overlay, threshold_dn=BLOB_THRESHOLD_DN)
            exclude = background_exclusion(gray, overlay, blobs, BLOB_CLEARANCE_PX)
            frames.append({"camera": c, "image": i, "path": path, "bgr": bgr, "gray": gray,
                           "overlay": overlay, "spots": spots, "n_blobs": len(blobs),
                           "background_exclude": exclude})
    return frames


def physical_radius_mm(radius_px, distance_mm, focal_px):
    """Sphere radius whose image radius is ``radius_px`` at ``distance_mm`` (the inverse of
    :func:`vreelab.sim.markers.apparent_radius_px`), mm."""
    return distance_mm * np.sin(np.arctan(np.asarray(radius_px, float) / focal_px))


def spread(values) -> dict:
    """Median, quartiles, min and max of the finite values, and their count ``n``."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": np.nan, "p25": np.nan, "p75": np.nan, "min": np.nan, "max": np.nan, "n": 0}
    p25, median, p75 = np.percentile(v, [25, 50, 75])
    return {"median": float(median), "p25": float(p25), "p75": float(p75),
            "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def nonzero_blocks(gray, exclude, block_px: int = JPEG_BLOCK_PX) -> tuple[int, int]:
    """Non-zero background pixels and the number of JPEG blocks they fall in."""
    rows, cols = np.nonzero((gray > 0) & ~exclude)
    blocks = set(zip((rows // block_px).tolist(), (cols // block_px).tolist(), strict=True))
    return int(rows.size), len(blocks)


def censor_sensitivity(frames, levels, known=None) -> pd.DataFrame:
    """The shared-PSF spot fit with different censoring levels: what the saturation rule decides.

    Parameters
    ----------
    frames : list of dict of :func:`load_real_frames`
    levels : sequence of float, DN
    known : dict of level -> ``(sigma, fits)`` of :func:`fit_shared_psf` already computed, optional

    Returns
    -------
    pandas.DataFrame
        Per level: ``censor_dn``, ``psf_sigma_px`` and the medians over the frames of
        ``radius_px``, ``edge_radius_px``, ``level_dn``, ``saturated_fraction``, ``rms_residual_dn``.
    """
    known = known or {}
    rows = []
    for level in levels:
        sigma, fits = known.get(level) or fit_shared_psf(
            [f["gray"] for f in frames], [f["spots"][0] for f in frames], [f["overlay"] for f in frames],
            censor_dn=level)
        rows.append({"censor_dn": level, "psf_sigma_px": sigma}
                    | {name: spread([getattr(fit, name) for fit in fits])["median"]
                       for name in ("radius_px", "edge_radius_px", "level_dn", "saturated_fraction",
                                    "rms_residual_dn")})
    return pd.DataFrame(rows)


def compare_gray_rules(frames, cameras, rules) -> pd.DataFrame:
    """The same fits on each grey rule: how much overlay survives, spot residual, 3-D consistency.

    Returns
    -------
    pandas.DataFrame
        Per rule: ``overlay_text_peak_dn`` (the brightest overlay pixel away from the spot),
        the medians over the frames of ``spot_rms_residual_dn``, ``edge_radius_px`` and
        ``background_zero_fraction``, and the triangulation's mean ``reprojection_error_px``
        from the rule's spot centres.
    """
    rows = []
    for rule in rules:
        text_peak, rms, edge, zeros = [], [], [], []
        uv = np.full((len(REAL_CAMERAS), len(REAL_IMAGES), 2), np.nan)
        for frame in frames:
            gray = reduce_to_gray(frame["bgr"], rule)
            overlay = frame["overlay"]
            guess = find_spots(gray, overlay)[0]
            fit = fit_spot(gray, guess, overlay)
            text = overlay & ~disc_mask(gray.shape, [fit.center], 2 * fit.edge_radius_px)
            text_peak.append(float(gray[text].max()))
            rms.append(fit.rms_residual_dn)
            edge.append(fit.edge_radius_px)
            zeros.append(fit_background(gray, frame["background_exclude"]).zero_fraction)
            uv[frame["camera"], frame["image"]] = fit.center
        seen = np.all(np.isfinite(uv), axis=(0, 2))
        triangulation = triangulate_points(cameras, uv[:, seen])
        rows.append({
            "rule": rule,
            "overlay_text_peak_dn": float(np.max(text_peak)),
            "spot_rms_residual_dn": float(np.median(rms)),
            "edge_radius_px": float(np.median(edge)),
            "background_zero_fraction": float(np.median(zeros)),
            "reprojection_error_px": float(np.nanmean(triangulation.errors_px)),
        })
    return pd.DataFrame(rows)


#: The columns of :func:`fit_real_frames`' table summarised over the frames.
SUMMARY_COLUMNS = (
    "background_level_dn", "read_noise_dn", "zero_fraction", "above_10_fraction",
    "radius_px", "psf_sigma_px", "level_dn", "edge_radius_px", "saturated_fraction",
    "rms_residual_dn", "shared_radius_px", "shared_level_dn", "shared_edge_radius_px",
    "shared_saturated_fraction", "distance_mm", "sphere_radius_mm", "sphere_radius_from_edge_mm",
    "reprojection_error_px",
)


def fit_real_frames(per_camera: bool = True, rules=GRAY_RULES,
                    censor_levels=(200, CENSOR_DN, 240, 255)) -> dict:
    """Fit the background and the marker spot of every real frame (``data/ir/luo-3cam``).

    For each of the 15 frames: the background (:func:`fit_background`, outside
    :func:`background_exclusion` around the overlay and every blob), the spot with every
    parameter free (:func:`fit_spot`) and with one PSF shared by all frames
    (:func:`fit_shared_psf`; with ``per_camera`` also one per camera), the marker triangulated
    from the shared fits' centres with the set's calibration, its distance from each camera and
    the implied physical radius of the marker; then the grey ``rules`` compared
    (:func:`compare_gray_rules`) and the shared fit at each of ``censor_levels``
    (:func:`censor_sensitivity`).

    Returns
    -------
    dict
        ``table`` (DataFrame, one row per frame), ``gray_rules`` and ``censoring`` (DataFrames),
        and ``summary``: :func:`spread` of each of :data:`SUMMARY_COLUMNS`,
        ``pooled_background`` (the fit over all frames), ``shared_psf_sigma_px``,
        ``shared_psf_sigma_px_per_camera`` (camera -> px; empty without ``per_camera``),
        ``frames``, ``spots_per_frame``, and the two comparisons as lists of records.
    """
    cameras = luo3cam_cameras()
    frames = load_real_frames()
    free = [fit_spot(f["gray"], f["spots"][0], f["overlay"]) for f in frames]
    backgrounds = [fit_background(f["gray"], f["background_exclude"]) for f in frames]
    pooled = fit_background(np.stack([f["gray"] for f in frames]),
                            np.stack([f["background_exclude"] for f in frames]))
    shared_sigma, shared = fit_shared_psf([f["gray"] for f in frames], [f["spots"][0] for f in frames],
                                          [f["overlay"] for f in frames])
    per_camera_sigma = {}
    if per_camera:
        for c in REAL_CAMERAS:
            chosen = [f for f in frames if f["camera"] == c]
            per_camera_sigma[c], _ = fit_shared_psf([f["gray"] for f in chosen],
                                                    [f["spots"][0] for f in chosen],
                                                    [f["overlay"] for f in chosen])

    uv = np.full((len(REAL_CAMERAS), len(REAL_IMAGES), 2), np.nan)
    for frame, fit in zip(frames, shared, strict=True):
        uv[frame["camera"], frame["image"]] = fit.center
    triangulation = triangulate_points(cameras, uv)

    rows = []
    for frame, fit, fit_shared, background in zip(frames, free, shared, backgrounds, strict=True):
        c, i = frame["camera"], frame["image"]
        camera = cameras[c]
        focal = float(np.mean([camera.K[0, 0], camera.K[1, 1]]))
        distance = float(np.linalg.norm(triangulation.points[i] - camera.center))
        nonzero = nonzero_blocks(frame["gray"], frame["background_exclude"])
        rows.append({
            "camera": c, "image": i, "n_spots": len(frame["spots"]), "n_blobs_20dn": frame["n_blobs"],
            "x_px": fit_shared.center[0], "y_px": fit_shared.center[1],
            "reprojection_error_px": float(triangulation.errors_px[c, i]),
            "background_level_dn": background.level_dn, "read_noise_dn": background.read_noise_dn,
            "zero_fraction": background.zero_fraction, "above_10_fraction": background.above_10_fraction,
            "background_pixels": background.n_pixels,
            "background_nonzero_pixels": nonzero[0], "background_nonzero_blocks": nonzero[1],
            "radius_px": fit.radius_px, "radius_stderr_px": fit.stderr[2],
            "psf_sigma_px": fit.psf_sigma_px, "psf_sigma_stderr_px": fit.stderr[3],
            "level_dn": fit.level_dn, "level_stderr_dn": fit.stderr[4],
            "edge_radius_px": fit.edge_radius_px, "saturated_fraction": fit.saturated_fraction,
            "spot_background_dn": fit.background_dn, "rms_residual_dn": fit.rms_residual_dn,
            "spot_pixels": fit.n_pixels,
            "shared_radius_px": fit_shared.radius_px, "shared_level_dn": fit_shared.level_dn,
            "shared_edge_radius_px": fit_shared.edge_radius_px,
            "shared_saturated_fraction": fit_shared.saturated_fraction,
            "shared_rms_residual_dn": fit_shared.rms_residual_dn,
            "distance_mm": distance, "focal_px": focal,
            "sphere_radius_mm": physical_radius_mm(fit_shared.radius_px, distance, focal),
            "sphere_radius_from_edge_mm": physical_radius_mm(fit_shared.edge_radius_px, distance, focal),
        })
    table = pd.DataFrame(rows)
    gray_rules = compare_gray_rules(frames, cameras, rules)
    censoring = censor_sensitivity(frames, censor_levels, {CENSOR_DN: (shared_sigma, shared)})

    summary = {name: spread(table[name]) for name in SUMMARY_COLUMNS}
    summary["pooled_background"] = {
        "level_dn": pooled.level_dn, "read_noise_dn": pooled.read_noise_dn,
        "margin_sigma": pooled.margin_sigma, "zero_fraction": pooled.zero_fraction,
        "above_10_fraction": pooled.above_10_fraction, "n_pixels": pooled.n_pixels,
    }
    summary["shared_psf_sigma_px"] = shared_sigma
    summary["shared_psf_sigma_px_per_camera"] = per_camera_sigma
    summary["frames"] = len(frames)
    summary["spots_per_frame"] = [int(n) for n in table["n_spots"]]
    summary["gray_rules"] = gray_rules.to_dict(orient="records")
    summary["censor_sensitivity"] = censoring.to_dict(orient="records")
    return {"table": table, "gray_rules": gray_rules, "censoring": censoring, "summary": summary}


def radial_profile(gray, center, max_radius_px: float, exclude=None) -> tuple[np.ndarray, np.ndarray]:
    """The pixels within ``max_radius_px`` of ``center`` (x, y) px as distance and grey level.

    Returns
    -------
    rho : ndarray of shape (N,), px
        Distance of each pixel centre from ``center``.
    values : ndarray of shape (N,), DN
        Its grey level; pixels in ``exclude`` (H, W) bool are left out.
    """
    gray = np.asarray(gray)
    rows, cols = np.indices(gray.shape)
    rho = np.hypot(cols - center[0], rows - center[1])
    near = rho < max_radius_px
    if exclude is not None:
        near &= ~np.asarray(exclude, bool)
    return rho[near], gray[near]


def level_fractions(gray, keep=None, levels: int = 12) -> np.ndarray:
    """Fraction of the (kept) pixels at each grey level 0 .. ``levels`` - 1, (levels,)."""
    gray = np.asarray(gray)
    values = gray[keep] if keep is not None else gray
    count = keep.sum() if keep is not None else gray.size
    return np.bincount(values.ravel(), minlength=256)[:levels] / count
