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
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares, minimize, minimize_scalar
from scipy.special import erfcinv, log_ndtr

from ..sim.markers import spot_profile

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
