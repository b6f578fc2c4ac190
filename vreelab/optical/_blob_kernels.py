"""Compiled inner loops of :mod:`vreelab.optical.blobs` (numba).

Blob detection is the thesis' bottleneck (6 of 7.5 ms per frame, thesis 6.3.2). Its work
after the one pass over the frame is a few thousand pixels in small boxes; written as numpy or
OpenCV calls per box, the per-call overhead (microseconds each) cost more than the pass itself.
These loops do that work in one call each, with the same definitions as the array code they
replace (see :func:`vreelab.optical.detect_blobs`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def band_boxes(image, block_max, block_rows, threshold, gap):  # pragma: no cover - compiled
    """Boxes (y0, y1, x0, x1) of the runs of bright columns of each band of bright blocks.

    Consecutive blocks of ``block_rows`` rows whose maximum is above ``threshold`` form a
    band; a column of a band is bright when one of its pixels is above ``threshold``; runs of
    bright columns separated by fewer than ``gap`` dark columns are one run.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8
    block_max : ndarray of shape (ceil(H / block_rows),), uint8
        The maximum of each block of rows.
    block_rows, threshold, gap : int

    Returns
    -------
    ndarray of shape (K, 4), int64
    """
    height, width = image.shape
    band_y0 = np.empty(len(block_max), np.int64)
    band_y1 = np.empty(len(block_max), np.int64)
    bands = 0
    previous = False
    for k in range(len(block_max)):
        bright = block_max[k] > threshold
        if bright and not previous:
            band_y0[bands] = k * block_rows
            bands += 1
        if bright:
            band_y1[bands - 1] = min((k + 1) * block_rows, height)
        previous = bright
    out = np.empty((bands * (width // (gap + 1) + 1), 4), np.int64)
    column_max = np.zeros(width, np.uint8)
    count = 0
    for b in range(bands):
        y0, y1 = band_y0[b], band_y1[b]
        column_max[:] = image[y0]
        for y in range(y0 + 1, y1):
            row = image[y]
            for x in range(width):  # a max over rows: vectorised by the compiler
                column_max[x] = max(column_max[x], row[x])
        start = -1
        last = -1
        for x in range(width):
            if column_max[x] > threshold:
                if start < 0:
                    start = x
                elif x - last - 1 >= gap:
                    out[count, 0], out[count, 1], out[count, 2], out[count, 3] = y0, y1, start, last + 1
                    count += 1
                    start = x
                last = x
        if start >= 0:
            out[count, 0], out[count, 1], out[count, 2], out[count, 3] = y0, y1, start, last + 1
            count += 1
    return out[:count]


@njit(cache=True, nogil=True)
def measure_slots(canvas, foreground, near, ring, slots, min_area, max_area, weighted):  # pragma: no cover
    """Per slot holding one blob: centroid, area, peak and flux (see ``blobs._measure_slots``).

    Parameters
    ----------
    canvas : ndarray of shape (Hc, Wc), uint8
        The packed boxes' grey values.
    foreground, near, ring : ndarray of shape (Hc, Wc), uint8
        Non-zero where a pixel is above the threshold, in a blob's fringe (usable), in its
        background ring (usable).
    slots : ndarray of shape (K, 6), int64
        Per slot (row, column, height, width, origin_x, origin_y) in the canvas.
    min_area, max_area : int
    weighted : bool
        Intensity-weighted centroids (else the binary mean of the foreground pixels).

    Returns
    -------
    table : ndarray of shape (N, 5), float64
        Per kept blob x, y (image px), area, peak, flux, in slot order.
    occupied : int
        Slots holding foreground.
    """
    table = np.empty((len(slots), 5))
    kept = 0
    occupied = 0
    for i in range(len(slots)):
        r, c, h, w, origin_x, origin_y = slots[i]
        area = 0
        peak = 0
        ring_sum = 0
        ring_count = 0
        sum_x = 0.0
        sum_y = 0.0
        for y in range(r, r + h):
            for x in range(c, c + w):
                grey = canvas[y, x]
                if foreground[y, x]:
                    area += 1
                    sum_x += x - c
                    sum_y += y - r
                    if grey > peak:
                        peak = grey
                if ring[y, x]:
                    ring_sum += grey
                    ring_count += 1
        if area == 0:
            continue
        occupied += 1
        if area < min_area or area > max_area:
            continue
        background = math.floor(ring_sum / ring_count + 0.5) if ring_count else 0
        flux = 0.0
        m10 = 0.0
        m01 = 0.0
        for y in range(r, r + h):
            for x in range(c, c + w):
                if near[y, x]:
                    above = np.int64(canvas[y, x]) - background
                    if above > 0:
                        flux += above
                        m10 += above * (x - c)
                        m01 += above * (y - r)
        if weighted and flux > 0:
            cx, cy = m10 / flux, m01 / flux
        else:
            cx, cy = sum_x / area, sum_y / area
        table[kept, 0] = cx + c + origin_x
        table[kept, 1] = cy + r + origin_y
        table[kept, 2] = area
        table[kept, 3] = peak
        table[kept, 4] = flux
        kept += 1
    return table[:kept], occupied


@njit(cache=True, nogil=True)
def grow_box(image, y0, y1, x0, x1, limit_y0, limit_y1, limit_x0, limit_x1, threshold, gap):
    """Grow a box within limits until no bright pixel lies within ``gap`` px of its edge.

    Returns
    -------
    box : ndarray of shape (4,), int64
        The grown box (y0, y1, x0, x1).
    tight : ndarray of shape (4,), int64
        The box of its bright rows and columns; all -1 when it holds no bright pixel.
    near : ndarray of shape (4,), bool
        Per side (top, bottom, left, right): still bright near it at its limit.
    """
    height, width = image.shape
    step = 2 * gap
    tight = np.full(4, -1, np.int64)
    near = np.zeros(4, np.bool_)
    while True:
        first_row = last_row = first_col = last_col = -1
        for y in range(y0, y1):
            for x in range(x0, x1):
                if image[y, x] > threshold:
                    if first_row < 0:
                        first_row = y
                    last_row = y
                    if first_col < 0 or x < first_col:
                        first_col = x
                    if x > last_col:
                        last_col = x
        if first_row < 0:
            near[:] = False
            return np.array([y0, y1, x0, x1], np.int64), tight, near
        near[0] = y0 > 0 and first_row - y0 < gap
        near[1] = y1 < height and last_row >= y1 - gap
        near[2] = x0 > 0 and first_col - x0 < gap
        near[3] = x1 < width and last_col >= x1 - gap
        g0 = max(y0 - step, limit_y0) if near[0] else y0
        g1 = min(y1 + step, limit_y1) if near[1] else y1
        g2 = max(x0 - step, limit_x0) if near[2] else x0
        g3 = min(x1 + step, limit_x1) if near[3] else x1
        if g0 == y0 and g1 == y1 and g2 == x0 and g3 == x1:
            tight[0], tight[1], tight[2], tight[3] = first_row, last_row + 1, first_col, last_col + 1
            return np.array([y0, y1, x0, x1], np.int64), tight, near
        y0, y1, x0, x1 = g0, g1, g2, g3
