"""Filter masks of the IR cameras: ROI selection and IR interference filtering (thesis 5.2.1).

In the thesis' *Calibration Stage* the operator marks the corners of the tracking
area in each camera's calibration image (*ROI Selection*, Fig. 5.20), and the empty
tracking area is recorded for several seconds to find static ambient IR sources
(*IR Interference Filtering*): every frame is binarised, the foreground dilated
slightly and summed over the frames, and the result inverted, so the interferences
are black spots on a white canvas. The two combine into one filter mask per camera
(Fig. 5.21) that the *Tracking Stage* applies before blob detection
(:func:`vreelab.optical.detect_blobs` takes it as ``mask``).

A mask here is a bool array of shape (H, W), True where a pixel may be used. On
disk it is a PNG next to the camera file (:func:`vreelab.camera.save_mask`,
:func:`vreelab.camera.load_mask`, :func:`vreelab.camera.mask_for_camera`).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Grey level above which a pixel of an empty-area frame counts as interference, DN: half the
#: blob detector's threshold (:data:`vreelab.optical.THRESHOLD_DN`), so that the mask also
#: covers the dim rim of a source and the dim phase of a flickering lamp.
INTERFERENCE_THRESHOLD_DN = 32
#: Dilation radius of the detected interference, px (thesis 5.2.1: "dilated slightly").
INTERFERENCE_DILATE_PX = 3


def roi_mask(image_size, polygon) -> np.ndarray:
    """The operator's region of interest as a mask (thesis 5.2.1 "ROI Selection", Fig. 5.20).

    A pixel is inside when its centre lies inside the polygon (even-odd rule; a centre
    exactly on a left or top edge counts as inside, on a right or bottom edge as outside,
    so two polygons sharing an edge share no pixel).

    Parameters
    ----------
    image_size : tuple of int
        (width, height) of the image, px, as in the camera file.
    polygon : array_like of shape (K, 2)
        Corners (x, y) of the tracking area in the image, px (pixel centres at integer
        coordinates), K >= 3, in order around it (either direction).

    Returns
    -------
    ndarray of shape (height, width), bool
        True inside the polygon.

    Raises
    ------
    ValueError
        Naming ``image_size`` or ``polygon`` when they are malformed.
    """
    width, height = _check_image_size(image_size)
    vertices = np.asarray(polygon, dtype=float) if _is_numeric(polygon) else None
    if vertices is None or vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 3:
        got = f"shape {vertices.shape}" if vertices is not None else repr(polygon)[:60]
        raise ValueError(f"polygon: expected at least 3 corners (x, y) of shape (K, 2), got {got}")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("polygon: corners must be finite numbers")
    # Scanline fill: for each row of pixel centres, the crossings of the polygon's edges.
    x0, y0 = vertices[:, 0], vertices[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    rows = np.arange(height, dtype=float)[:, None]
    low, high = np.minimum(y0, y1), np.maximum(y0, y1)
    crosses = (rows >= low) & (rows < high)  # half-open: each vertex counted once
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(crosses, x0 + (rows - y0) * (x1 - x0) / (y1 - y0), np.inf)
    if x.shape[1] % 2:
        x = np.column_stack([x, np.full(height, np.inf)])
    x.sort(axis=1)
    # Pairs of crossings bound the inside spans: columns c with left <= c < right.
    left, right = x[:, 0::2], x[:, 1::2]
    spans = np.isfinite(right)
    start = np.clip(np.ceil(left[spans]), 0, width).astype(np.intp)
    stop = np.clip(np.ceil(right[spans]), 0, width).astype(np.intp)
    row_index = np.broadcast_to(np.arange(height)[:, None], spans.shape)[spans]
    # Mark span starts +1 and stops -1 in a row-wise difference array, then cumulate.
    edges = np.zeros((height, width + 1), np.int32)
    np.add.at(edges, (row_index, start), 1)
    np.add.at(edges, (row_index, stop), -1)
    return np.cumsum(edges, axis=1)[:, :width] > 0


def interference_mask(frames, threshold_dn: float = INTERFERENCE_THRESHOLD_DN,
                      dilate_px: int = INTERFERENCE_DILATE_PX) -> np.ndarray:
    """The static IR interference filter from frames of the empty tracking area (thesis 5.2.1).

    Every frame is binarised (grey > ``threshold_dn``), the binary images are accumulated
    (a pixel that was foreground in any frame is interference), dilated by ``dilate_px``
    and inverted (dilating the union equals the union of the dilations, so the dilation
    runs once).

    Parameters
    ----------
    frames : iterable
        Grey frames of shape (H, W) (uint8, or any real dtype in DN), or objects with an
        ``image`` attribute holding one (:class:`vreelab.sources.frame.Frame`); read once
        and lazily, so a generator over a few seconds of video needs no memory for them.
    threshold_dn : float
        Interference is grey > ``threshold_dn``, DN.
    dilate_px : int
        Radius of the disc by which the interference grows, px (0: no dilation).

    Returns
    -------
    ndarray of shape (H, W), bool
        True where a pixel is usable: no interference was seen there.

    Raises
    ------
    ValueError
        For no frames, a frame that is not a 2-D array, or frames of different sizes
        (naming the frame's index).
    """
    if not np.isfinite(threshold_dn):
        raise ValueError(f"threshold_dn: expected a finite grey level, got {threshold_dn}")
    if not isinstance(dilate_px, int | np.integer) or dilate_px < 0:
        raise ValueError(f"dilate_px: expected a non-negative integer, got {dilate_px!r}")
    seen = None
    for k, frame in enumerate(frames):
        image = np.asarray(getattr(frame, "image", frame))
        if image.ndim != 2 or image.size == 0:
            raise ValueError(f"frames[{k}]: expected a non-empty grey image of shape (H, W), got "
                             f"shape {image.shape}")
        if seen is None:
            seen = np.zeros(image.shape, bool)
        elif image.shape != seen.shape:
            raise ValueError(f"frames[{k}]: shape {image.shape} differs from the first frame's "
                             f"{seen.shape}")
        seen |= image > threshold_dn
    if seen is None:
        raise ValueError("frames: no frames given")
    if dilate_px > 0:
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1,) * 2)
        seen = cv2.dilate(seen.view(np.uint8), disc).view(bool)
    return ~seen


def combine_masks(*masks) -> np.ndarray:
    """Pixels usable in every mask (thesis Fig. 5.21: ROI and interference filter in one).

    Parameters
    ----------
    *masks : ndarray of shape (H, W), bool
        One or more masks of the same shape; ``None`` entries are skipped.

    Returns
    -------
    ndarray of shape (H, W), bool
        A new array.
    """
    given = [(k, m) for k, m in enumerate(masks) if m is not None]
    if not given:
        raise ValueError("masks: no masks given")
    result = None
    for k, mask in given:
        mask = _check_mask(mask, f"masks[{k}]")
        if result is None:
            result = mask.copy()
        elif mask.shape != result.shape:
            raise ValueError(f"masks[{k}]: shape {mask.shape} differs from {result.shape}")
        else:
            result &= mask
    return result


def apply_mask(image, mask) -> np.ndarray:
    """A copy of ``image`` with the masked pixels set to 0 (thesis 5.2.1: frame times filter mask).

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C)
    mask : ndarray of shape (H, W), bool
        True where a pixel is kept.

    Returns
    -------
    ndarray like ``image``
    """
    image = np.asarray(image)
    mask = _check_mask(mask, "mask")
    if image.shape[:2] != mask.shape:
        raise ValueError(f"mask: shape {mask.shape} does not match the image's {image.shape[:2]}")
    out = image.copy()
    out[~mask] = 0
    return out


# --- checks ----------------------------------------------------------------------------------

def _is_numeric(value) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def _check_image_size(image_size) -> tuple[int, int]:
    size = np.asarray(image_size) if _is_numeric(image_size) else None
    if size is None or size.shape != (2,) or not np.all(np.isfinite(size)) or np.any(size <= 0) \
            or np.any(size != np.round(size)):
        raise ValueError(f"image_size: expected two positive integers (width, height), got {image_size!r}")
    return int(size[0]), int(size[1])


def _check_mask(mask, name) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D bool mask, got dtype {mask.dtype} and shape {mask.shape}")
    return mask
