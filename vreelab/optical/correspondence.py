"""Stereo correspondence: which 2-D blob in which camera is which marker.

Rebuilds thesis 5.2.1 ("Tracking Stage", point tracker): every combination of
centroids of a rig's two cameras is triangulated, and combinations with a high
reprojection error or a 3-D position outside the tracking area (behind the
wall, say) are rejected. The general case here is any number of cameras and
markers: candidates are pruned first by their epipolar distance (a wrong pair
rarely lies on the same epipolar line), triangulated, checked against the
volume, extended by every other camera whose blob reprojects close by, and the
best non-overlapping set is kept (each blob belongs to at most one marker).
A marker seen by only one camera of each rig is still triangulated from those
two; the thesis' own rule (the two cameras of one rig) is ``same_rig_only``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..camera import Camera, project_points, undistort_points
from ..rotations import skew
from ._geometry_kernels import stack_cameras, triangulate, undistort
from .volume import default_volume

#: Per-view mean reprojection error assumed for a camera whose file stores none, px: thesis
#: 5.2.1 (Fig. 5.7, 5.8) keeps the calibration views with a mean error up to 1 px.
ASSUMED_CALIBRATION_ERROR_PX = 1.0
#: Noise of a sub-pixel centroid, px (the floor of the gates): a few times the weighted
#: centroid's RMS error on simulated markers at double noise, 0.028 px (``evaluation/
#: bench_blobs.py --centroids``), for real frames with JPEG artefacts.
CENTROID_NOISE_PX = 0.1
#: A correct view falls inside its gates with probability 99.9 %: the reprojection error is a
#: 2-D Gaussian error's length (Rayleigh, sqrt(-2 ln 0.001) = 3.72 sigma), the epipolar distance
#: a 1-D one over two views (two-sided, 3.29 sigma of the pair's combined error).
REPROJECTION_SIGMAS = 3.72
EPIPOLAR_SIGMAS = 3.29
#: A further view joins a point when its blob lies within this many times its reprojection gate
#: of the point's projection: the point, triangulated from views that it fits, carries their
#: errors into the new view (about the same variance again as the view's own: sqrt(2)).
EXTENSION_FACTOR = math.sqrt(2.0)
#: Camera-file fields read as a camera's calibration residual, px, in this order: the mean
#: reprojection error of its extrinsic calibration (``calibrate extrinsics``' JSON name), else
#: the RMS of its intrinsic calibration (``rms``, ``calibrate intrinsics``).
RESIDUAL_FIELDS = ("reprojection_error_px", "rms")


@dataclass(frozen=True)
class CorrespondenceParameters:
    """Gates of the correspondence search.

    Attributes
    ----------
    epipolar_tolerance_px : float or None
        Largest distance of a blob from the epipolar line of its partner, px
        (measured in the distortion-free image). None (default): from the two cameras'
        calibration residuals (:func:`calibration_gates`).
    max_reprojection_error_px : float or None
        Largest reprojection error of an accepted view, px. None (default): from the
        camera's calibration residual (:func:`calibration_gates`).
    volume_mm : tuple of three (min, max) pairs, or None
        The tracking volume in world x, y, z, mm (thesis 5.2.1: positions behind the wall are
        rejected). None (default): the region the cameras see
        (:func:`vreelab.optical.default_volume`).
    same_rig_only : bool
        Pair only cameras of the same rig (the thesis' rule).
    """

    epipolar_tolerance_px: float | None = None
    max_reprojection_error_px: float | None = None
    volume_mm: tuple | None = None
    same_rig_only: bool = False


def calibration_error_px(camera: Camera) -> float:
    """A camera's calibration residual as a per-axis standard deviation, px.

    Read from the camera file's entry (``camera.extra``, :data:`RESIDUAL_FIELDS`): a mean
    reprojection error ``m`` (the mean length of a 2-D Gaussian error) is ``m / sqrt(pi / 2)``,
    an RMS ``r`` is ``r / sqrt(2)``; a camera that stores neither is taken at
    :data:`ASSUMED_CALIBRATION_ERROR_PX` mean error. The centroid noise
    (:data:`CENTROID_NOISE_PX`) is added in quadrature.

    Raises
    ------
    ValueError
        Naming the camera and field when a stored residual is not a finite non-negative number.
    """
    sigma = ASSUMED_CALIBRATION_ERROR_PX / math.sqrt(math.pi / 2)
    for name in RESIDUAL_FIELDS:
        if name in camera.extra:
            value = camera.extra[name]
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                    or value < 0:
                raise ValueError(f"camera {camera.name!r}: {name}: expected a non-negative number of px, "
                                 f"got {value!r}")
            mean = name == "reprojection_error_px"
            sigma = value / math.sqrt(math.pi / 2) if mean else value / math.sqrt(2)
            break
    return math.hypot(sigma, CENTROID_NOISE_PX)


def calibration_gates(cameras) -> tuple[np.ndarray, np.ndarray]:
    """The default gates of a set of cameras, from their calibration residuals.

    Parameters
    ----------
    cameras : sequence of Camera, length C

    Returns
    -------
    epipolar_px : ndarray of shape (C, C)
        Epipolar tolerance of each pair, px: ``EPIPOLAR_SIGMAS * sqrt(s_a^2 + s_b^2)``.
    reprojection_px : ndarray of shape (C,)
        Largest reprojection error of a view in each camera, px: ``REPROJECTION_SIGMAS * s``.
        ``s`` is :func:`calibration_error_px`.
    """
    sigma = np.array([calibration_error_px(c) for c in cameras])
    return EPIPOLAR_SIGMAS * np.hypot(sigma[:, None], sigma[None, :]), REPROJECTION_SIGMAS * sigma


def resolved_gates(cameras, params: CorrespondenceParameters | None = None):
    """The gates ``correspond`` uses: the parameters' numbers, else :func:`calibration_gates`.

    Returns
    -------
    epipolar_px : ndarray of shape (C, C)
    reprojection_px : ndarray of shape (C,)
    volume_mm : tuple of three (min, max) pairs
    """
    params = params or CorrespondenceParameters()
    cameras = list(cameras)
    epipolar, reprojection = calibration_gates(cameras)
    if params.epipolar_tolerance_px is not None:
        epipolar = np.full_like(epipolar, float(params.epipolar_tolerance_px))
    if params.max_reprojection_error_px is not None:
        reprojection = np.full_like(reprojection, float(params.max_reprojection_error_px))
    volume = params.volume_mm if params.volume_mm is not None else default_volume(cameras)
    return epipolar, reprojection, volume


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Markers found by :func:`correspond`.

    Attributes
    ----------
    points : ndarray of shape (M, 3)
        World positions, mm.
    blob_index : ndarray of shape (M, C) int
        Index of the blob each camera contributed, -1 where it did not.
    errors_px : ndarray of shape (M, C)
        Reprojection error per camera, px; NaN where the camera was not used.
    camera_names : tuple of str
    """

    points: np.ndarray
    blob_index: np.ndarray
    errors_px: np.ndarray
    camera_names: tuple

    def __len__(self) -> int:
        return len(self.points)

    def to_records(self) -> list[dict]:
        """One plain record per point, as the design's ``locate`` JSON has them.

        Returns
        -------
        list of dict
            ``xyz`` (mm, world), ``reprojection_error_px`` (one per camera used), ``cameras`` (names).
        """
        out = []
        for point, index, errors in zip(self.points, self.blob_index, self.errors_px, strict=True):
            used = index >= 0
            out.append({
                "xyz": [float(v) for v in point],
                "reprojection_error_px": [float(e) for e in errors[used]],
                "cameras": [n for n, u in zip(self.camera_names, used, strict=True) if u],
            })
        return out


def epipolar_distance_px(camera_a: Camera, camera_b: Camera, uv_a, uv_b) -> np.ndarray:
    """Symmetric epipolar distance between every blob of camera a and every blob of camera b.

    Parameters
    ----------
    camera_a, camera_b : Camera
        With extrinsics.
    uv_a : array_like of shape (Na, 2), uv_b : array_like of shape (Nb, 2)
        Distorted pixel positions.

    Returns
    -------
    ndarray of shape (Na, Nb)
        The larger of the two point-to-epipolar-line distances, in pixels of the
        distortion-free image (normalised distance times the focal length).
    """
    xa = undistort_points(camera_a, np.asarray(uv_a, float).reshape(-1, 2))
    xb = undistort_points(camera_b, np.asarray(uv_b, float).reshape(-1, 2))
    return _epipolar_distance(camera_a, camera_b, xa, xb)


def _epipolar_distance(camera_a, camera_b, xy_a, xy_b):
    """:func:`epipolar_distance_px` from undistorted normalised coordinates (Na, 2), (Nb, 2)."""
    xa, xb = _homogeneous(xy_a), _homogeneous(xy_b)
    R = camera_b.R @ camera_a.R.T
    t = camera_b.t - R @ camera_a.t
    E = skew(t) @ R  # x_b^T E x_a = 0
    lines_b = xa @ E.T  # (Na, 3) epipolar lines in b
    lines_a = xb @ E  # (Nb, 3) epipolar lines in a
    residual = xb @ E @ xa.T  # (Nb, Na)
    d_b = np.abs(residual) / np.hypot(lines_b[:, 0], lines_b[:, 1])[None, :]
    d_a = np.abs(residual) / np.hypot(lines_a[:, 0], lines_a[:, 1])[:, None]
    fa = 0.5 * (camera_a.K[0, 0] + camera_a.K[1, 1])
    fb = 0.5 * (camera_b.K[0, 0] + camera_b.K[1, 1])
    return np.maximum(d_a * fa, d_b * fb).T


def correspond(cameras, blobs, params: CorrespondenceParameters | None = None) -> Correspondences:
    """Find the markers seen by two or more cameras.

    Parameters
    ----------
    cameras : sequence of Camera, length C
        With extrinsics.
    blobs : sequence of length C of array_like (N_c, 2)
        Blob centroids per camera, px (``Blobs.xy``); an empty array where a
        camera saw nothing.
    params : CorrespondenceParameters, optional

    Returns
    -------
    Correspondences
    """
    params = params or CorrespondenceParameters()
    cameras = list(cameras)
    blobs = [np.asarray(b, float).reshape(-1, 2) for b in blobs]
    if len(blobs) != len(cameras):
        raise ValueError(f"blobs: {len(blobs)} blob lists for {len(cameras)} cameras")
    n_cam = len(cameras)
    epipolar, reprojection, volume = resolved_gates(cameras, params)
    normalized = [undistort(cam.K, cam.dist, b) for cam, b in zip(cameras, blobs, strict=True)]
    hypotheses = []
    for a, b in combinations(range(n_cam), 2):
        if params.same_rig_only and (cameras[a].rig != cameras[b].rig or not cameras[a].rig):
            continue
        if len(blobs[a]) == 0 or len(blobs[b]) == 0:
            continue
        distance = _epipolar_distance(cameras[a], cameras[b], normalized[a], normalized[b])
        ia, ib = np.nonzero(distance <= epipolar[a, b])
        if len(ia) == 0:
            continue
        uv = np.full((n_cam, len(ia), 2), np.nan)
        uv[a] = blobs[a][ia]
        uv[b] = blobs[b][ib]
        index = np.full((len(ia), n_cam), -1)
        index[:, a], index[:, b] = ia, ib
        hypotheses.append((uv, index))
    if not hypotheses:
        return _empty(cameras)
    uv = np.concatenate([h[0] for h in hypotheses], axis=1)
    index = np.concatenate([h[1] for h in hypotheses], axis=0)
    if params.same_rig_only:
        points, index, errors = _accept(cameras, blobs, uv, index, reprojection, volume, extend=False)
    else:
        points, index, errors = _accept(cameras, blobs, uv, index, reprojection, volume, extend=True)
    return _select(cameras, points, index, errors)


def _triangulate(cameras, uv):
    """Points (N, 3) mm and reprojection errors (C, N) px of the hypotheses ``uv`` (C, N, 2):
    :func:`vreelab.camera.triangulate_points`, compiled (:mod:`._geometry_kernels`)."""
    centers = np.array([c.center for c in cameras])
    shift = centers.mean(axis=0)
    scale = max(float(np.linalg.norm(centers - shift, axis=1).mean()), 1.0)
    return triangulate(*stack_cameras(cameras), shift, scale, np.ascontiguousarray(uv, float), 20)


def _accept(cameras, blobs, uv, index, reprojection, volume, extend):
    """Triangulate the pair hypotheses, gate them, add agreeing views, gate again."""
    points, errors = _triangulate(cameras, uv)
    keep = _gate(points, errors, reprojection, volume)
    points, index = points[keep], index[keep]
    if not len(points):
        return points, index, np.zeros((0, len(cameras)))
    if extend:
        for c, cam in enumerate(cameras):
            if len(blobs[c]) == 0:
                continue
            free = index[:, c] < 0
            if not free.any():
                continue
            projected = project_points(cam, points[free])  # (H, 2)
            d = np.linalg.norm(projected[:, None, :] - blobs[c][None, :, :], axis=2)
            nearest = np.argmin(d, axis=1)
            # The point of two views fits them exactly, so a third view sees their errors too:
            # about twice the variance of its own (the final gate, after triangulating all
            # views, is the camera's own).
            close = d[np.arange(len(nearest)), nearest] <= EXTENSION_FACTOR * reprojection[c]
            rows = np.flatnonzero(free)[close]
            index[rows, c] = nearest[close]
        uv = np.full((len(cameras), len(points), 2), np.nan)
        for c in range(len(cameras)):
            used = index[:, c] >= 0
            uv[c, used] = blobs[c][index[used, c]]
        points, errors = _triangulate(cameras, uv)
        keep = _gate(points, errors, reprojection, volume)
        points, index = points[keep], index[keep]
        return points, index, errors[:, keep].T
    return points, index, errors[:, keep].T


def _gate(points, errors_px, reprojection, volume):
    (x0, x1), (y0, y1), (z0, z1) = volume
    inside = ((points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0)
              & (points[:, 1] <= y1) & (points[:, 2] >= z0) & (points[:, 2] <= z1))
    # Every used view within its camera's gate (NaN, an unused view, compares False).
    over = errors_px > reprojection[:, None]
    used = np.isfinite(errors_px)
    return inside & used.any(axis=0) & ~over.any(axis=0)


def _select(cameras, points, index, errors):
    """Best non-overlapping hypotheses: most views first, then the smallest mean error."""
    if not len(points):
        return _empty(cameras)
    views = (index >= 0).sum(axis=1)
    used = np.isfinite(errors)
    mean_error = np.where(used, errors, 0.0).sum(axis=1) / np.maximum(used.sum(axis=1), 1)
    order = np.lexsort((mean_error, -views))
    taken = [set() for _ in cameras]
    chosen = []
    seen_keys = set()
    for k in order:
        key = tuple(index[k])
        if key in seen_keys:
            continue
        seen_keys.add(key)
        if any(index[k, c] >= 0 and index[k, c] in taken[c] for c in range(len(cameras))):
            continue
        chosen.append(k)
        for c in range(len(cameras)):
            if index[k, c] >= 0:
                taken[c].add(int(index[k, c]))
    chosen = np.array(chosen, int)
    return Correspondences(points[chosen], index[chosen], errors[chosen],
                           tuple(c.name for c in cameras))


def _empty(cameras):
    n = len(cameras)
    return Correspondences(np.zeros((0, 3)), np.zeros((0, n), int), np.zeros((0, n)),
                           tuple(c.name for c in cameras))


def _homogeneous(xy):
    return np.column_stack([xy, np.ones(len(xy))])


