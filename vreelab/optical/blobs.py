"""Blob detection: the IR markers' 2-D centroids in one camera frame (thesis 5.2.1 "Tracking Stage").

The thesis' *Marker Detector* binarises each IR frame "at a very low threshold",
drops what the calibration mask removes (ROI and static interference, thesis
5.2.1 "Calibration Stage", :mod:`vreelab.optical.masks`), and takes the centroid of
every remaining blob. Two findings of the thesis shape this module:

* blob detection took 6 of the 7.5 ms per frame (thesis 6.3.2), so detection
  here reads the frame once: the maximum of each block of rows finds the few bands
  that hold anything bright, the bands' bright columns cut them into small boxes,
  and only the boxes, packed side by side into one small canvas, are labelled and
  measured; the whole frame is never labelled. The loops over the boxes are compiled
  (:mod:`vreelab.optical._blob_kernels`, numba): as numpy or OpenCV calls per box their call
  overhead cost more than the pass over the frame. ``evaluation/bench_blobs.py`` measures
  the cost against a bare ``cv2.threshold`` and against thresholding and labelling the frame;
* the positions of a resting marker fell into 2-3 discrete values (thesis 6.2.2,
  Fig. 6.3), which the thesis blames on rounded centroids. The default centroid
  here is sub-pixel and intensity-weighted; ``centroid="integer"`` keeps the
  thesis' rounded variant so the notebooks can show the difference.

The thesis' "very low threshold" was set by hand for its cameras. Real frames differ from one
set-up to the next (a lit room lifts the background, lamps and reflections add spots, recording
tools draw text into the frame), so the default threshold adapts to each frame
(:func:`adaptive_threshold`): from the frame's background and robust noise, a blob's extent is
taken at half the way to the brightest pixel and a blob is kept only when it peaks near that
brightest pixel, the marker's saturated core. A fixed ``threshold_dn`` is still the operator's
choice.

Pixel coordinates: x is the column and y the row, with pixel centres at integer
coordinates (OpenCV's and :func:`vreelab.camera.project_points`' convention).
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import cv2
import numpy as np

from ._blob_kernels import band_boxes, grow_box, measure_slots

#: A fixed binarisation threshold, DN (grey > threshold is foreground): what the operator may
#: set instead of the adaptive one (``threshold_dn=THRESHOLD_DN``), and the live session's stored
#: default. A quarter of full scale is "very low" for a saturated marker (thesis 5.2.1) on a
#: black background; it does not adapt to a brighter background or to clutter below the marker's
#: peak (see :func:`adaptive_threshold`, the detector's default).
THRESHOLD_DN = 64
#: The adaptive threshold (a blob's extent) sits this fraction of the way from the frame's
#: background to its brightest pixel: the half maximum. A blurred disc crosses its half maximum
#: at its own radius whatever the blur (the edge of a disc convolved with a symmetric PSF), so
#: the blob above it is the marker's disc, the size ``MIN_AREA_PX`` and the volume's range
#: (:data:`vreelab.optical.MIN_MARKER_RADIUS_PX`) are defined by, and half the frame's dynamic
#: range stays between the background and the threshold for noise and a raised background.
EXTENT_FRACTION = 0.5
#: A blob is kept when its peak lies above this fraction of the way from the background to the
#: frame's brightest pixel. The marker is an extended spot whose core saturates the 8-bit output
#: (the LED's surface brightness is above full scale at tracking exposure: thesis 5.2.1, 5.1.2;
#: the simulator's level of 276 DN), so its peak is at the frame's peak: a disc of 1.6 px radius,
#: the smallest the detector keeps, blurred by the simulator's PSF (0.667 px) keeps 94 % of its
#: level at its centre, 260 DN before clipping. Light that is not the LED's (reflections, coloured
#: text overlays, dim ambient spots) peaks below saturation. Chosen by the sweep over the class of
#: real-like frames (:func:`vreelab.experiments.optical.peak_fraction_sweep`, 20 frame sets of 13
#: conditions, two markers each): ghosts fall from 65 at 0.5 to 11 at 0.8 and 9 at 0.9, with
#: 511-513 of 520 markers found up to 0.9; at 0.95 markers of a short exposure beside saturated
#: lamps are lost (508). 0.9 of 255 DN is 229.5 DN: coloured overlays up to that luma drop out.
PEAK_FRACTION = 0.9
#: The adaptive threshold is at least this many noise standard deviations above the
#: background: a frame without a bright spot yields noise specks only beyond 5 sigma (a
#: Gaussian tail of 3e-7 per pixel, under one pixel per 1080p frame, far below ``MIN_AREA_PX``).
NOISE_SIGMAS = 5.0
#: Smallest noise standard deviation assumed, DN: one grey level, the 8-bit quantisation step.
#: A background clipped at black (the real webcams: 99.98 % of pixels at 0) has a MAD of 0.
NOISE_FLOOR_DN = 1.0
#: Background statistics use every this-many-th pixel in x and in y: 8 100 samples of a 1080p
#: frame (1 200 of a 640 x 480 one) put the median within 0.02 (0.04) noise standard deviations
#: (1.25 sigma / sqrt(n)), far under a grey level, at a small fraction of the cost of the
#: detector's pass over the frame (``evaluation/bench_blobs.py``).
BACKGROUND_STRIDE_PX = 16
#: Smallest blob kept, px above the threshold. A marker at 4 m covers about 29 px on the
#: simulator's C920 (sphere radius 2.5 px); noise specks and overlay/JPEG leftovers on the
#: real frames cover at most 5 px.
MIN_AREA_PX = 8
#: Largest blob kept, px above the threshold: a marker at about 0.4 m (radius 25 px);
#: larger blobs are glare (a lamp, a window) and are rejected.
MAX_AREA_PX = 2000
#: Intensity-weighted centroids use the blob's pixels plus this many pixels around it, so the
#: blurred edge below the threshold takes part (measured best, see :func:`detect_blobs`).
FRINGE_PX = 2
#: A frame with more than this fraction of its pixels above the threshold is blinded
#: (overexposed, a lamp in view): detection returns no blobs instead of labelling it.
MAX_BRIGHT_FRACTION = 0.02
#: Default half-side of a search window around a predicted position, px.
WINDOW_RADIUS_PX = 40.0

CENTROIDS = ("weighted", "binary", "integer")

# Rows per block of the first scan; boxes larger than _SPLIT_AREA_PX are cut again.
_BLOCK_ROWS = 32
_SPLIT_AREA_PX = 4096
_SHELF_PX = 512  # canvas width: slots are packed in shelves of about this width
_MAX_LABELS_16 = 32767  # with 16-bit labels, label + (n - label) must not overflow
_FRINGE_KERNEL = np.ones((2 * FRINGE_PX + 1,) * 2, np.uint8)
_RING_KERNEL = np.ones((2 * FRINGE_PX + 3,) * 2, np.uint8)
_GREY_LEVELS = np.arange(256)
_INTEGERS = (int, np.integer)
# _MINUS[b] maps a grey level g to max(g - b, 0) (cv2.LUT tables).
_MINUS = np.clip(_GREY_LEVELS[None, :] - _GREY_LEVELS[:, None], 0, 255).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class Blobs:
    """The blobs of one frame.

    Attributes
    ----------
    xy : ndarray of shape (N, 2), float
        Centroids (x = column, y = row), px; sub-pixel unless made with ``centroid="integer"``.
    area : ndarray of shape (N,), int
        Pixels above the threshold (and not masked), px.
    peak : ndarray of shape (N,), int
        Largest grey value in the blob, DN (255: saturated).
    flux : ndarray of shape (N,), float
        Sum of (grey - local background), clipped at 0, over the blob's pixels and its
        ``FRINGE_PX`` fringe, DN px: the weight of the weighted centroid. The local background
        is the mean grey of the one-pixel ring just outside the fringe, rounded to a whole DN.
        Saturated pixels count at 255, so a saturated marker's flux understates its light.

    Blobs are listed in raster order of their centroids (by row, then column).
    """

    xy: np.ndarray
    area: np.ndarray
    peak: np.ndarray
    flux: np.ndarray

    def __post_init__(self):
        xy = np.array(self.xy, dtype=float).reshape(-1, 2)
        n = len(xy)
        fields = {"xy": xy}
        for name, dtype in (("area", np.int64), ("peak", np.int64), ("flux", np.float64)):
            value = np.array(getattr(self, name), dtype=dtype)
            if value.shape != (n,):
                raise ValueError(f"{name}: expected shape ({n},) (one value per blob), got {value.shape}")
            fields[name] = value
        for name, value in fields.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.xy)

    @classmethod
    def empty(cls) -> Blobs:
        """No blobs."""
        return cls(np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))

    @classmethod
    def _from_arrays(cls, xy, area, peak, flux) -> Blobs:
        """Blobs from fresh arrays of the right shapes and types (no checks, no copies)."""
        blobs = object.__new__(cls)
        for name, value in (("xy", xy), ("area", area), ("peak", peak), ("flux", flux)):
            value.setflags(write=False)
            object.__setattr__(blobs, name, value)
        return blobs


def detect_blobs(
    image,
    *,
    threshold_dn: float | None = None,
    mask=None,
    min_area_px: int = MIN_AREA_PX,
    max_area_px: int = MAX_AREA_PX,
    centroid: str = "weighted",
    windows=None,
    window_radius_px=WINDOW_RADIUS_PX,
    max_bright_fraction: float = MAX_BRIGHT_FRACTION,
    min_peak_dn: float | None = None,
) -> Blobs:
    """Find the bright blobs (the IR markers) in one grey frame.

    A pixel is foreground when its grey value is above ``threshold_dn`` and the mask
    keeps it; foreground pixels form blobs by 8-connectivity. Blobs with fewer than
    ``min_area_px`` or more than ``max_area_px`` pixels are dropped (noise specks, glare).

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8
        IR frame, grey values (DN).
    threshold_dn : float or None
        Foreground is grey > ``threshold_dn``, DN. None (default): :func:`adaptive_threshold`
        of this frame (of the windows' pixels with ``windows``), from its background, noise and
        brightest pixel, and blobs whose peak is not above its ``min_peak_dn`` are dropped; a
        number fixes the threshold (the operator's choice, e.g. :data:`THRESHOLD_DN`).
    mask : ndarray of shape (H, W), bool, optional
        True where a pixel may be used (:mod:`vreelab.optical.masks`: ROI and interference mask).
        Masked pixels take no part in a blob, its fringe or its background.
    min_area_px, max_area_px : int
        Size limits of a kept blob, px above the threshold.
    centroid : {"weighted", "binary", "integer"}
        ``"weighted"``: intensity-weighted mean over the blob's pixels and the
        ``FRINGE_PX`` pixels around it, with weights grey - local background (clipped at 0;
        the background is the mean of the one-pixel ring outside the fringe, rounded to a
        whole DN). Pixels within reach of two blobs count for neither.
        ``"binary"``: the plain mean of the foreground pixels' coordinates (what Matlab's
        ``regionprops`` returns). ``"integer"``: that mean rounded to whole pixels, the
        thesis' variant that put a resting marker's positions into 2-3 discrete values
        (thesis 6.2.2, Fig. 6.3).
    windows : array_like of shape (K, 2), optional
        Predicted positions (x, y), px (e.g. from the Kalman filter): search only the
        windows around them, the pixels within ``window_radius_px`` of a position in x and
        in y. Every blob with a foreground pixel in a window is returned, measured whole:
        the search grows around the window until no bright pixel is near its edge, by at
        most ``sqrt(max_area_px)`` + 7 px per side (blobs near a side where it could not grow
        far enough, glare, are dropped). So the result is the subset of the full-frame blobs
        that reach into a window, at a cost that does not depend on the frame size. When a
        marker is missing from its window (lost, occluded, mispredicted) the caller searches
        the full frame again (``windows=None``), as a tracker does after losing a target.
        ``max_bright_fraction`` does not apply here (the windows bound the work).
    window_radius_px : float or array_like of shape (K,)
        Half-side of each window, px.
    max_bright_fraction : float
        If more than this fraction of the frame is foreground (before masking), the camera
        is blinded (glare, overexposure): no blobs are returned, without labelling it (an
        all-white frame costs two passes, not a labelling of millions of pixels).
    min_peak_dn : float, optional
        Keep only blobs whose peak is above this, DN (default: none with a fixed threshold, the
        adaptive one's with ``threshold_dn=None``).

    Returns
    -------
    Blobs
        In raster order of the centroids. Empty when nothing is found.

    Raises
    ------
    ValueError
        Naming the argument, for an image that is not a non-empty 2-D uint8 array, a mask of
        another shape, an unknown ``centroid``, or out-of-range limits or windows.

    Notes
    -----
    The weights of the weighted centroid (grey minus the local background, with a 2 px fringe
    outside the threshold) were chosen by their RMS error against the projected centre of
    simulated resting markers at random image positions and distances of 1-4 m, noise-free,
    with the default noise and with a raised background, beside plain grey weights, other
    fringes, the unweighted mean and the thesis' rounded centroid:
    ``evaluation/bench_blobs.py --centroids`` prints that table.

    The fringe lets the blurred edge below the threshold take part (grey - threshold is
    zero there, so it cannot); 1 px is too little at higher thresholds (0.008 px at
    128 DN), 3 px adds nothing. Subtracting the local background changes nothing where the
    background is black (the simulator's default, the real frames) and keeps the estimate
    right where it is not. At double noise the chosen weights give 0.028 px.
    """
    image = _check_image(image)
    height, width = image.shape
    if mask is not None:
        mask = _check_mask(mask, image)
    block_max = None
    if threshold_dn is None:
        if windows is None:
            block_max = _block_max(image)
            threshold_dn, adaptive_peak = _adaptive(image, mask, block_max)
        else:
            threshold_dn, adaptive_peak = _window_threshold(image, mask, windows, window_radius_px)
        if min_peak_dn is None:
            min_peak_dn = adaptive_peak
    if min_peak_dn is not None:
        try:
            min_peak_dn = float(min_peak_dn)
        except (TypeError, ValueError):
            raise ValueError(f"min_peak_dn: expected a grey level, got {min_peak_dn!r}") from None
        if not 0 <= min_peak_dn < 255:
            raise ValueError(f"min_peak_dn: expected a grey level in [0, 255), got {min_peak_dn}")
    try:
        threshold_dn = float(threshold_dn)
    except (TypeError, ValueError):
        raise ValueError(f"threshold_dn: expected a grey level, got {threshold_dn!r}") from None
    if not 0 <= threshold_dn < 255:  # also rejects NaN
        raise ValueError(f"threshold_dn: expected a grey level in [0, 255), got {threshold_dn}")
    threshold = math.floor(threshold_dn)  # grey > threshold_dn <=> grey > floor(threshold_dn)
    if not (isinstance(min_area_px, _INTEGERS) and isinstance(max_area_px, _INTEGERS)):
        raise ValueError(f"min_area_px, max_area_px: expected integers, got {min_area_px!r}, "
                         f"{max_area_px!r}")
    if min_area_px < 1 or max_area_px < min_area_px:
        raise ValueError(f"min_area_px, max_area_px: expected 1 <= min <= max, got {min_area_px}, "
                         f"{max_area_px}")
    if centroid not in CENTROIDS:
        raise ValueError(f"centroid: expected one of {CENTROIDS}, got {centroid!r}")
    if not (0 < max_bright_fraction <= 1):
        raise ValueError(f"max_bright_fraction: expected a fraction in (0, 1], got {max_bright_fraction}")
    margin = FRINGE_PX + 1
    gap = 2 * margin + 1  # boxes closer than this are merged: their margins must stay dark
    if windows is None:
        boxes = _frame_boxes(image, threshold, gap, block_max)
        area = sum(_area(box) for box in boxes)
        limit = max_bright_fraction * height * width
        if area > limit and _count_bright(image, boxes, threshold) > limit:
            return Blobs.empty()
        # Cut again what is large, or tall (a band of several blocks: its rows are loose).
        boxes = [tight for box in boxes for tight in
                 (_cut(image, box, threshold, gap) if _area(box) > _SPLIT_AREA_PX
                  or box[1] - box[0] > 2 * _BLOCK_ROWS else [box])]
        if not boxes:
            return Blobs.empty()
        return _bright_enough(_measure(image, mask, boxes, None, threshold, min_area_px, max_area_px,
                                       centroid, margin)[0], min_peak_dn)
    boxes, regions, open_sides, squares = _window_boxes(image, windows, window_radius_px, threshold, gap,
                                                        max_area_px)
    if not boxes:
        return Blobs.empty()
    if all(region in squares for region in regions):
        # No window grew or merged: every blob found lies inside its window.
        return _bright_enough(_measure(image, mask, boxes, None, threshold, min_area_px, max_area_px,
                                       centroid, margin)[0], min_peak_dn)
    blobs, extents, keep = _measure(image, mask, boxes, squares, threshold, min_area_px, max_area_px,
                                    centroid, margin)
    if len(blobs) == 0:
        return blobs
    # ``keep``: the blobs with a pixel in a window (not those met only while growing it).
    # Drop those near a side where a window could not grow far enough.
    if np.any(open_sides):
        top, bottom, left, right = (extents[:, k:k + 1] for k in range(4))
        r0, r1, c0, c1 = np.asarray(regions).T[:, None, :]
        cut = np.asarray(open_sides, bool).T[:, None, :]
        near_cut = ((cut[0] & (top < r0 + gap)) | (cut[1] & (bottom > r1 - gap))
                    | (cut[2] & (left < c0 + gap)) | (cut[3] & (right > c1 - gap)))
        overlap = (top < r1) & (bottom > r0) & (left < c1) & (right > c0)
        keep &= ~(near_cut & overlap).any(axis=1)
    return _bright_enough(Blobs(blobs.xy[keep], blobs.area[keep], blobs.peak[keep], blobs.flux[keep]),
                          min_peak_dn)


def _bright_enough(blobs: Blobs, min_peak_dn) -> Blobs:
    """The blobs whose peak is above ``min_peak_dn`` (all of them for None)."""
    if min_peak_dn is None or len(blobs) == 0:
        return blobs
    keep = blobs.peak > min_peak_dn
    if keep.all():
        return blobs
    return Blobs(blobs.xy[keep], blobs.area[keep], blobs.peak[keep], blobs.flux[keep])


def adaptive_threshold(image, mask=None) -> tuple[float, float]:
    """The detector's default threshold and peak test for one frame, DN.

    With the background ``b`` (the median grey of every ``BACKGROUND_STRIDE_PX``-th pixel in x
    and y), the noise ``s`` (1.4826 times their median absolute deviation from ``b``, at least
    ``NOISE_FLOOR_DN``) and the brightest pixel ``p``:

    * threshold ``T = b + max(NOISE_SIGMAS * s, EXTENT_FRACTION * (p - b))``: the blobs' extent;
    * peak test ``P = max(T, b + PEAK_FRACTION * (p - b))``: a blob is kept when its peak is
      above ``P`` (the marker's saturated core is at the frame's peak; reflections, coloured
      text overlays and dim ambient spots are not).

    Both are at most 254 (a saturated pixel stays foreground). A frame without a bright spot
    gets a threshold just above its noise.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8
        IR frame, DN.
    mask : ndarray of shape (H, W), bool, optional
        True where a pixel may be used; the statistics and the peak use only those.

    Returns
    -------
    threshold_dn, min_peak_dn : float
        Foreground is grey > ``threshold_dn``; kept blobs have a peak > ``min_peak_dn``.
    """
    image = _check_image(image)
    if mask is not None:
        mask = _check_mask(mask, image)
    return _adaptive(image, mask, None)


def _adaptive(image, mask, block_max):
    """:func:`adaptive_threshold` of checked inputs; ``block_max``, the maxima of the blocks of
    rows (:func:`_block_max`), when already known."""
    if block_max is None:
        block_max = _block_max(image)
    background, noise = _background(_sample_histogram(image, mask))
    if mask is None:
        peak = int(block_max.max())
    else:
        # The blocks from the brightest down, until no block can beat the masked peak so far.
        usable = mask.view(np.uint8)
        peak = 0
        for k in np.argsort(block_max)[::-1]:
            if block_max[k] <= peak:
                break
            rows = slice(k * _BLOCK_ROWS, (k + 1) * _BLOCK_ROWS)
            if usable[rows].any():
                peak = max(peak, int(cv2.minMaxLoc(image[rows], usable[rows])[1]))
    return _levels(background, noise, peak)


def _sample_histogram(image, mask):
    """Grey-level histogram (256,) of every ``BACKGROUND_STRIDE_PX``-th pixel in x and y (that
    the mask keeps)."""
    step = BACKGROUND_STRIDE_PX
    sample = np.ascontiguousarray(image[::step, ::step])
    if mask is not None:
        sample = sample[mask[::step, ::step]].reshape(1, -1)
        if sample.size == 0:
            return np.zeros(256, np.int64)
    return cv2.calcHist([sample], [0], None, [256], [0, 256]).ravel().astype(np.int64)


def frame_levels(image, mask=None) -> tuple[float, float, float]:
    """The frame's background, noise and brightest pixel, as :func:`adaptive_threshold` sees them.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8
    mask : ndarray of shape (H, W), bool, optional

    Returns
    -------
    background_dn, noise_dn, peak_dn : float
        Median grey of every ``BACKGROUND_STRIDE_PX``-th pixel in x and y, 1.4826 times their
        median absolute deviation (at least ``NOISE_FLOOR_DN``), and the largest grey value, DN.
    """
    image = _check_image(image)
    if mask is not None:
        mask = _check_mask(mask, image)
    background, noise = _background(_sample_histogram(image, mask))
    if mask is None:
        peak = int(cv2.minMaxLoc(image)[1])
    else:
        peak = int(cv2.minMaxLoc(image, mask.view(np.uint8))[1]) if mask.any() else 0
    return float(background), float(noise), float(peak)


def _background(hist):
    """Median and robust noise (1.4826 MAD, at least ``NOISE_FLOOR_DN``) of a grey-level
    histogram (256,), DN; (0, NOISE_FLOOR_DN) for an empty one."""
    n = int(hist.sum())
    if n == 0:
        return 0, NOISE_FLOOR_DN
    cdf = np.cumsum(hist)
    background = int(np.searchsorted(cdf, 0.5 * n))
    # Histogram of |grey - background|: its median is the MAD.
    low = hist[:background + 1][::-1]
    high = hist[background:]
    deviations = np.zeros(256, np.int64)
    deviations[:len(low)] += low
    deviations[:len(high)] += high
    deviations[0] -= hist[background]  # counted in both halves
    mad = int(np.searchsorted(np.cumsum(deviations), 0.5 * n))
    return background, max(1.4826 * mad, NOISE_FLOOR_DN)


def _threshold_from(hist, peak) -> tuple[float, float]:
    """The adaptive threshold and peak test from a grey-level histogram (256,) of background
    samples and the brightest pixel."""
    if int(hist.sum()) == 0:
        level = float(min(peak, 254))
        return level, level
    return _levels(*_background(hist), peak)


def _levels(background, noise, peak) -> tuple[float, float]:
    """The adaptive threshold and peak test from the background, noise and peak, DN."""
    span = max(peak - background, 0)
    threshold = min(background + max(NOISE_SIGMAS * noise, EXTENT_FRACTION * span), 254.0)
    min_peak = min(max(threshold, background + PEAK_FRACTION * span), 254.0)
    return float(threshold), float(min_peak)


def _window_threshold(image, mask, windows, radius):
    """The adaptive threshold of the pixels in the search windows (their union's statistics)."""
    height, width = image.shape
    try:
        centres = np.asarray(windows, float).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(radius, float), (len(centres),))
    except (TypeError, ValueError):
        return float(THRESHOLD_DN), None  # the window checks below name the argument
    hist = np.zeros(256, np.int64)
    peak = 0
    for (x, y), r in zip(centres, radii, strict=True):
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(r)):
            continue
        y0, y1 = max(int(y - r), 0), min(int(y + r) + 1, height)
        x0, x1 = max(int(x - r), 0), min(int(x + r) + 1, width)
        if y1 <= y0 or x1 <= x0:
            continue
        block = image[y0:y1, x0:x1]
        keep = None if mask is None else mask[y0:y1, x0:x1]
        # A window is small: every other pixel suffices for its background.
        sample = block[::2, ::2] if keep is None else block[::2, ::2][keep[::2, ::2]]
        hist += np.bincount(sample.ravel(), minlength=256)
        values = block if keep is None else block[keep]
        if values.size:
            peak = max(peak, int(values.max()))
    return _threshold_from(hist, peak)


# --- input ---------------------------------------------------------------------------------

def _check_image(image) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"image: expected a grey uint8 frame, got dtype {image.dtype}")
    if image.ndim != 2:
        raise ValueError(f"image: expected a 2-D (H, W) grey frame, got shape {image.shape}")
    if image.size == 0:
        raise ValueError(f"image: empty frame of shape {image.shape}")
    return image


def _check_mask(mask, image) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != image.shape:
        raise ValueError(f"mask: expected shape {image.shape} (the image's), got {mask.shape}")
    if mask.dtype != bool:
        raise ValueError(f"mask: expected a bool array (True = usable), got {mask.dtype}")
    return mask


# --- finding boxes around the bright pixels ------------------------------------------------

def _runs(flags: np.ndarray, gap: int) -> list:
    """Start/stop indices of the runs of True in a 1-D bool array, runs less than ``gap`` apart merged."""
    return [match.span() for match in _run_pattern(gap).finditer(flags.tobytes())]


def _frame_boxes(image, threshold, gap, block_max=None):
    """Boxes (y0, y1, x0, x1) around the bright pixels of the whole frame, in about one pass.

    The maximum of every block of ``_BLOCK_ROWS`` rows finds the bright blocks (the one
    pass); consecutive bright blocks form a band (between two bands lies a dark block, so no
    blob spans two). Each band is cut at the runs of its columns that hold a bright pixel,
    runs closer than ``gap`` merged (a compiled loop over the bands). Every box is surrounded by at
    least ``gap // 2`` dark pixels or the image edge, so no blob leaves it.
    """
    if block_max is None:
        block_max = _block_max(image)
    return [tuple(box) for box in band_boxes(image, block_max, _BLOCK_ROWS, threshold, gap).tolist()]


def _block_max(image) -> np.ndarray:
    """The largest grey value of every block of ``_BLOCK_ROWS`` rows (the last may be shorter)."""
    height, width = image.shape
    n_full = height // _BLOCK_ROWS
    blocks = image[:n_full * _BLOCK_ROWS].reshape(n_full, _BLOCK_ROWS * width)
    block_max = blocks.max(axis=1) if n_full else np.zeros(0, np.uint8)
    if n_full * _BLOCK_ROWS < height:  # the last rows, fewer than a block
        block_max = np.append(block_max, image[n_full * _BLOCK_ROWS:].max())
    return block_max


@functools.cache
def _run_pattern(gap: int) -> re.Pattern:
    """Runs of 1 bytes, merged across gaps of fewer than ``gap`` 0 bytes."""
    return re.compile(rb"\x01(?:\x00{0,%d}\x01)*" % (gap - 1))


def _area(box) -> int:
    return (box[1] - box[0]) * (box[3] - box[2])


def _count_bright(image, boxes, threshold) -> int:
    return sum(cv2.countNonZero(cv2.compare(image[y0:y1, x0:x1], threshold, cv2.CMP_GT))
               for y0, y1, x0, x1 in boxes)


def _cut(image, box, threshold, gap):
    """Split a box whose edge is dark into tight boxes around its bright pixels.

    Rows, then columns within each band of rows; a box still larger than
    ``_SPLIT_AREA_PX`` is cut again. Every returned box is surrounded, within
    ``gap // 2`` px, by dark pixels or the image edge, so no blob leaves it.
    """
    y0, y1, x0, x1 = box
    sub = image[y0:y1, x0:x1]
    out = []
    for ra, rb in _runs(sub.max(axis=1) > threshold, gap):
        col_runs = _runs(sub[ra:rb].max(axis=0) > threshold, gap)
        for ca, cb in col_runs:
            tight = (y0 + ra, y0 + rb, x0 + ca, x0 + cb)
            if (rb - ra) * (cb - ca) > _SPLIT_AREA_PX and not (len(col_runs) == 1 and tight == box):
                out.extend(_cut(image, tight, threshold, gap))
            else:
                out.append(tight)
    return out


def _window_boxes(image, windows, radius, threshold, gap, max_area_px):
    """Boxes around the blobs of the search windows, the grown windows, and their cut sides.

    Each window grows until no bright pixel lies within ``gap`` px of its edge (by at
    most ``sqrt(max_area_px)`` px per side), so every blob reaching into it lies inside,
    with dark pixels around it; its box is then the rows and columns holding a bright
    pixel. Windows that overlap once grown (one blob seen from two) are merged and grown
    again.

    Returns
    -------
    boxes : list of (y0, y1, x0, x1)
    regions : list of (y0, y1, x0, x1)
        The grown windows, one per box.
    open_sides : list of tuple of bool
        Per region (top, bottom, left, right): still bright near that side at its limit.
    squares : list of (y0, y1, x0, x1)
        The windows as asked for (clipped to the image).
    """
    centers = np.asarray(windows, float)
    if centers.ndim != 2 or centers.shape[1] != 2 or not np.all(np.isfinite(centers)):
        raise ValueError(f"windows: expected finite (x, y) positions of shape (K, 2), got "
                         f"shape {centers.shape}")
    radius = np.asarray(radius, float)
    if radius.ndim == 0:
        radius = np.full(len(centers), float(radius))
    if radius.shape != (len(centers),) or not np.all(np.isfinite(radius)) or np.any(radius <= 0):
        raise ValueError(f"window_radius_px: expected a positive radius or one per window "
                         f"({len(centers)}), got {np.asarray(radius).tolist()}")
    height, width = image.shape
    reach = math.ceil(math.sqrt(max_area_px)) + gap
    squares = []
    for (cx, cy), r in zip(centers.tolist(), radius.tolist(), strict=True):
        # The pixels whose centres lie within r of the window's centre in x and in y.
        y0, y1 = max(math.ceil(cy - r), 0), min(math.floor(cy + r) + 1, height)
        x0, x1 = max(math.ceil(cx - r), 0), min(math.floor(cx + r) + 1, width)
        if y1 > y0 and x1 > x0:
            squares.append((y0, y1, x0, x1))
    if not squares:
        return [], [], [], squares

    def limits_of(box):
        return (max(box[0] - reach, 0), min(box[1] + reach, height), max(box[2] - reach, 0),
                min(box[3] + reach, width))

    grown = [(*_grow(image, box, limits_of(box), threshold, gap), limits_of(box)) for box in squares]
    while True:  # windows that overlap once grown (one blob seen from two) are merged, grown again
        merged = _merge_overlapping([(region, limits) for region, _, _, limits in grown])
        if len(merged) == len(grown):
            break
        grown = [(*_grow(image, region, limits, threshold, gap), limits) for region, limits in merged]
    found = [g for g in grown if g[1] is not None]
    return [g[1] for g in found], [g[0] for g in found], [g[2] for g in found], squares


def _grow(image, box, limits, threshold, gap):
    """Grow ``box`` within ``limits`` until no bright pixel lies within ``gap`` px of its edge.

    Returns the grown box, the box of its bright rows and columns (None if none), and
    per side (top, bottom, left, right) whether it is still bright near it at its limit.
    """
    box, tight, near = grow_box(image, *box, *limits, threshold, gap)
    return tuple(box.tolist()), (tuple(tight.tolist()) if tight[0] >= 0 else None), tuple(near.tolist())


def _merge_overlapping(regions):
    """Replace every group of overlapping (box, limits) by one (the hull of the boxes and of the limits)."""
    regions = list(regions)
    i = 0
    while i < len(regions):
        a, la = regions[i]
        for j in range(i + 1, len(regions)):
            b, lb = regions[j]
            if a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]:
                regions[i] = ((min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])),
                              (min(la[0], lb[0]), max(la[1], lb[1]), min(la[2], lb[2]), max(la[3], lb[3])))
                del regions[j]
                break
        else:
            i += 1
    return regions


# --- measuring the blobs in the packed boxes -----------------------------------------------

def _measure(image, mask, boxes, windows, threshold, min_area_px, max_area_px, centroid, margin):
    """Label and measure the blobs of all boxes at once, packed into one small canvas.

    Each box gets a slot of its size plus ``margin`` px on every side (for the fringe and
    the background ring) holding the image's pixels there; the boxes' finders guarantee that
    the margin is dark. Slot pixels outside the image or masked take no part. With
    ``windows`` (boxes (y0, y1, x0, x1) in the image), also returns the blobs' bounding boxes
    (N, 4) as (y0, y1, x0, x1) in the image and whether each has a pixel in a window (N,).
    """
    canvas, usable, slots = _pack(image, mask, boxes, margin)
    foreground = cv2.compare(canvas, threshold, cv2.CMP_GT)
    if usable is not None:
        foreground &= usable
    # 16-bit labels (OpenCV dilates those) unless the canvas could hold more components.
    wide = canvas.size // 4 >= _MAX_LABELS_16
    ltype = cv2.CV_32S if wide else cv2.CV_16U
    if windows is not None:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(foreground, connectivity=8, ltype=ltype)
    else:
        n, labels = cv2.connectedComponents(foreground, connectivity=8, ltype=ltype)
        if n - 1 <= len(boxes):
            blobs = _measure_slots(canvas, foreground, usable, n, slots, min_area_px, max_area_px, centroid)
            if blobs is not None:
                return blobs, None, None
    if n == 1:
        return Blobs.empty(), None, None
    return _measure_labels(canvas, foreground, usable, n, labels, stats if windows is not None else None,
                           slots, windows, min_area_px, max_area_px, centroid, wide)


def _pack(image, mask, boxes, margin):
    """The boxes' slots packed in shelves into a canvas.

    Returns the canvas (uint8), its usable pixels (0/255; None: all) and per slot
    ``(row, column, height, width, origin_x, origin_y)``: the slot's place in the canvas and
    the offset from canvas to image coordinates (image x = canvas x + origin_x).
    """
    height, width = image.shape
    sizes = [(y1 - y0 + 2 * margin, x1 - x0 + 2 * margin) for y0, y1, x0, x1 in boxes]
    shelf = max(_SHELF_PX, max(w for _, w in sizes))
    # Shelves, tallest slots first (one shelf, in the boxes' order, for the usual few boxes).
    order = range(len(boxes)) if sum(w for _, w in sizes) <= shelf else \
        sorted(range(len(boxes)), key=lambda k: -sizes[k][0])
    places = [None] * len(boxes)
    row = column = shelf_height = used_width = 0
    for k in order:
        h, w = sizes[k]
        if column + w > shelf:
            row, column, shelf_height = row + shelf_height, 0, 0
        places[k] = (row, column)
        column += w
        shelf_height = max(shelf_height, h)
        used_width = max(used_width, column)
    canvas = np.zeros((row + shelf_height, used_width), np.uint8)
    usable = None if mask is None else np.zeros_like(canvas)
    slots = []
    for (y0, y1, x0, x1), (h, w), (r, c) in zip(boxes, sizes, places, strict=True):
        cy0, cy1, cx0, cx1 = y0 - margin, y1 + margin, x0 - margin, x1 + margin
        slots.append((r, c, h, w, cx0 - c, cy0 - r))
        if cy0 >= 0 and cx0 >= 0 and cy1 <= height and cx1 <= width:
            canvas[r:r + h, c:c + w] = image[cy0:cy1, cx0:cx1]
            if mask is not None:
                usable[r:r + h, c:c + w] = mask[cy0:cy1, cx0:cx1]
            continue
        # The slot leaves the image: the part outside is not usable.
        if usable is None:
            usable = np.full_like(canvas, 255)
        usable[r:r + h, c:c + w] = 0
        r0, c0 = r - min(cy0, 0), c - min(cx0, 0)
        cy0, cx0, cy1, cx1 = max(cy0, 0), max(cx0, 0), min(cy1, height), min(cx1, width)
        inside = (slice(r0, r0 + cy1 - cy0), slice(c0, c0 + cx1 - cx0))
        canvas[inside] = image[cy0:cy1, cx0:cx1]
        usable[inside] = 255 if mask is None else mask[cy0:cy1, cx0:cx1]
    if mask is not None:
        usable *= np.uint8(255)  # the mask was copied in as 0/1
    return canvas, usable, slots


def _measure_slots(canvas, foreground, usable, n, slots, min_area_px, max_area_px, centroid):
    """The blobs when every slot holds at most one (the usual case), slot by slot; else None.

    The same definitions as :func:`_measure_labels` (with one blob in a slot no pixel is
    within reach of two), with a few OpenCV calls per slot instead of array work per pixel.
    """
    near = cv2.dilate(foreground, _FRINGE_KERNEL)
    ring = cv2.subtract(cv2.dilate(foreground, _RING_KERNEL), near)
    if usable is not None:
        near &= usable
        ring &= usable
    table, occupied = measure_slots(canvas, foreground, near, ring, np.array(slots, np.int64).reshape(-1, 6),
                                    min_area_px, max_area_px, centroid == "weighted")
    if occupied != n - 1:  # a slot holds several blobs
        return None
    if len(table) == 0:
        return Blobs.empty()
    if centroid == "integer":
        table[:, :2] = np.floor(table[:, :2] + 0.5)
    table = table[np.lexsort((table[:, 0], table[:, 1]))]
    return Blobs._from_arrays(table[:, :2].copy(), table[:, 2].astype(np.int64), table[:, 3].astype(np.int64),
                              table[:, 4].copy())


def _measure_labels(canvas, foreground, usable, n, labels, stats, slots, windows, min_area_px,
                    max_area_px, centroid, wide):
    """The blobs of a canvas in which slots may hold several blobs, as array work over their pixels."""
    # Blob and fringe: the labels spread by FRINGE_PX; background ring: one pixel beyond. A
    # pixel within reach of two blobs belongs to neither (the largest and the smallest label
    # around it differ), whatever order the labelling chose.
    if wide:
        spread = labels.astype(np.float32)
        near = cv2.dilate(spread, _FRINGE_KERNEL).astype(np.int32)
        far = cv2.dilate(spread, _RING_KERNEL).astype(np.int32)
        low = cv2.erode(np.where(labels > 0, spread, np.float32(n)), _RING_KERNEL).astype(np.int32)
        alone = far == low
    else:
        near = cv2.dilate(labels, _FRINGE_KERNEL)
        far = cv2.dilate(labels, _RING_KERNEL)
        alone = far == cv2.erode(labels - 1, _RING_KERNEL) + 1  # background wraps to 65535
    used = alone | (foreground > 0)
    if usable is not None:
        used &= usable > 0
    index = np.flatnonzero(used & (far > 0))
    own = labels.take(index)
    area = np.bincount(own, minlength=n)
    keep = (area >= min_area_px) & (area <= max_area_px)
    keep[0] = False
    if not keep.any():
        return Blobs.empty(), None, None
    label = np.where(own > 0, own, near.take(index))  # 0 on the ring
    ring = label == 0
    grey = canvas.take(index)
    # One histogram per label of its blob-and-fringe grey values (rows 0..n-1) and of its
    # ring's (rows n..2n-1).
    code = np.where(ring, far.take(index).astype(np.int32) + n, label)
    hist = np.bincount((code << 8) | grey, minlength=2 * n * 256).reshape(2 * n, 256)
    peak = 255 - np.argmax(hist[:n, ::-1] > 0, axis=1)  # fringe pixels are below the threshold
    ring_count = hist[n:].sum(axis=1)
    background = np.floor(hist[n:] @ _GREY_LEVELS / np.maximum(ring_count, 1) + 0.5).astype(np.int64)
    # Ring pixels have label 0 and land in bin 0, which is not a blob.
    weight = np.maximum(grey - background[label], 0)
    flux = np.bincount(label, weight, minlength=n)
    rows, cols = np.divmod(index, canvas.shape[1])
    chosen = np.flatnonzero(keep)
    if centroid == "weighted":
        # Every foreground pixel is above its ring's mean (ring pixels are below the
        # threshold), so flux > 0 for every blob; the guard keeps any division by 0 out.
        total = np.maximum(flux, 1e-300)
        x = np.bincount(label, weight * cols, minlength=n) / total
        y = np.bincount(label, weight * rows, minlength=n) / total
    else:
        count = np.maximum(area, 1)
        x = np.bincount(own, cols, minlength=n) / count
        y = np.bincount(own, rows, minlength=n) / count
    # The slot of each blob (the slot of any of its pixels) gives its offset to the image.
    slot_map = np.zeros(canvas.shape, np.int32)
    for k, (r, c, h, w, _, _) in enumerate(slots):
        slot_map[r:r + h, c:c + w] = k
    in_blob = own > 0
    pixel_slot = slot_map.take(index[in_blob])
    slot_of = np.zeros(n, np.intp)
    slot_of[own[in_blob]] = pixel_slot
    offsets = np.array([(o_x, o_y) for _, _, _, _, o_x, o_y in slots], float)
    origin = offsets[slot_of[chosen]]
    x, y = x[chosen] + origin[:, 0], y[chosen] + origin[:, 1]
    if centroid == "integer":
        x, y = np.floor(x + 0.5), np.floor(y + 0.5)  # Matlab's round (half away from zero), x, y > 0
    order = np.lexsort((x, y))
    sel = chosen[order]
    blobs = Blobs._from_arrays(np.column_stack((x[order], y[order])), area[sel].astype(np.int64),
                               peak[sel].astype(np.int64), flux[sel].astype(np.float64))
    if windows is None:
        return blobs, None, None
    # Bounding boxes (y0, y1, x0, x1) in the image, and which blobs have a pixel in a window.
    top, left = stats[chosen, cv2.CC_STAT_TOP] + origin[:, 1], stats[chosen, cv2.CC_STAT_LEFT] + origin[:, 0]
    extents = np.column_stack((top, top + stats[chosen, cv2.CC_STAT_HEIGHT], left,
                               left + stats[chosen, cv2.CC_STAT_WIDTH]))
    pixel_origin = offsets[pixel_slot]
    x_px, y_px = cols[in_blob] + pixel_origin[:, 0], rows[in_blob] + pixel_origin[:, 1]
    y0, y1, x0, x1 = np.asarray(windows).T[:, None, :]
    inside = ((y_px[:, None] >= y0) & (y_px[:, None] < y1) & (x_px[:, None] >= x0)
              & (x_px[:, None] < x1)).any(axis=1)
    reaches = np.bincount(own[in_blob], inside, minlength=n) > 0
    return blobs, extents[order], reaches[chosen[order]]
