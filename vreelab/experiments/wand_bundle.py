"""Synthetic wand sessions for the wand bundle adjustment (thesis 4.3.2, 5.2.1, 6.2.1).

The wand's two LEDs projected with the simulator's true cameras (no rendering: the pixels are
the true projections plus Gaussian centroid noise and a few wrong matches), starting cameras
perturbed from the truth, and the recovered cameras' errors against the truth after a rigid
alignment of the frame. Used by ``tests/test_wand_calibration.py`` and
``evaluation/bench_wand.py``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..calibration.wand import WandObservations, align_cameras
from ..camera import project_points, rotation_angle

#: The volume the wand is waved through, mm (world frame): the wall's width between the rigs,
#: from near the floor to about 2.4 m, 0.3-1.5 m in front of the wall, where a climber reaches
#: (the simulated room, :class:`vreelab.sim.params.Layout`).
WAND_VOLUME_MM = ((-1000.0, 1000.0), (-1200.0, 800.0), (300.0, 1500.0))
#: An LED within this many pixels of the image border is taken as unseen (its blob is cut).
BORDER_PX = 5.0


def synthetic_wand_observations(cameras, wand_mm=500.0, n_poses=200, noise_px=0.1,
                                outlier_fraction=0.0, outlier_px=20.0, seed=0):
    """Wand poses drawn in :data:`WAND_VOLUME_MM` and their LEDs' pixels in the true cameras.

    Parameters
    ----------
    cameras : sequence of Camera
        The true cameras, with poses.
    wand_mm : float
        LED distance, mm.
    n_poses : int
        Wand poses (independent draws: midpoint uniform in the volume, direction uniform on
        the sphere).
    noise_px : float
        Standard deviation of the Gaussian centroid noise of each pixel coordinate, px.
    outlier_fraction : float
        Fraction of the rows whose LED A is moved by a Gaussian of ``outlier_px`` per axis (a
        wrong match).
    seed : int

    Returns
    -------
    observations : WandObservations
        Rows where a camera sees both LEDs inside its image.
    leds : ndarray of shape (n_poses, 2, 3), mm
        The true LED positions (A, B).
    outliers : ndarray of shape (N,), bool
        The rows made wrong matches.
    """
    rng = np.random.default_rng(seed)
    low, high = np.array(WAND_VOLUME_MM).T
    midpoints = rng.uniform(low, high, (n_poses, 3))
    directions = rng.normal(size=(n_poses, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    leds = np.stack([midpoints + wand_mm / 2 * directions, midpoints - wand_mm / 2 * directions], axis=1)
    cam_index, pose_index, uv = [], [], []
    for i, cam in enumerate(cameras):
        pixels = project_points(cam, leds)
        width, height = cam.image_size
        with np.errstate(invalid="ignore"):
            inside = ((pixels[..., 0] >= BORDER_PX) & (pixels[..., 0] <= width - 1 - BORDER_PX)
                      & (pixels[..., 1] >= BORDER_PX) & (pixels[..., 1] <= height - 1 - BORDER_PX))
        seen = np.flatnonzero(inside.all(axis=1))
        cam_index.append(np.full(len(seen), i))
        pose_index.append(seen)
        uv.append(pixels[seen])
    cam_index, pose_index, uv = (np.concatenate(v) for v in (cam_index, pose_index, uv))
    uv = uv + rng.normal(0.0, noise_px, uv.shape)
    outliers = rng.random(len(uv)) < outlier_fraction
    uv[outliers, 0] += rng.normal(0.0, outlier_px, (int(outliers.sum()), 2))
    names = tuple(c.name for c in cameras)
    return WandObservations(names, cam_index, pose_index, uv), leds, outliers


def perturbed_cameras(cameras, angle_deg=1.0, shift_mm=10.0, seed=0):
    """Each camera turned by ``angle_deg`` about a random axis and its centre moved by ``shift_mm``
    in a random direction (the starting cameras of a test)."""
    rng = np.random.default_rng(seed)
    out = []
    for cam in cameras:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift = rng.normal(size=3)
        shift *= shift_mm / np.linalg.norm(shift)
        R = Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix() @ cam.R
        out.append(cam.with_pose(R, -R @ (cam.center + shift)))
    return out


def camera_errors(cameras, truth):
    """Rotation (degrees) and centre (mm) errors of ``cameras`` against ``truth`` after their
    rigid alignment (:func:`vreelab.calibration.align_cameras`), arrays of shape (C,)."""
    aligned = align_cameras(cameras, truth)
    degrees = np.array([np.degrees(rotation_angle(a.R @ t.R.T)) for a, t in zip(aligned, truth, strict=True)])
    mm = np.array([np.linalg.norm(a.center - t.center) for a, t in zip(aligned, truth, strict=True)])
    return degrees, mm
