"""Relative poses of two or more cameras from simultaneous board views (thesis 3.1.2 "Stereo Vision", 5.2.1).

:func:`calibrate_rig` poses every camera against a reference camera from the views they
share; :func:`calibrate_stereo` is the thesis' stereo calibration of one rig: both
intrinsics (with the outlier-view refinement) and the right camera's pose relative to
the left.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera, rotation_angle
from .boards import BoardView
from .intrinsics import THESIS_MAX_VIEW_ERROR_PX, IntrinsicCalibration, calibrate_intrinsics


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Result of :func:`calibrate_rig`.

    Attributes
    ----------
    cameras : tuple of Camera
        The input cameras with poses in the frame of the reference camera
        (the first), which has ``R = I``, ``t = 0``.
    rms : dict of str to float
        Per non-reference camera: RMS reprojection error (px) of its pairwise
        pose estimate over both cameras of the pair.
    shared_views : dict of str to int
        Per non-reference camera: views used for its pose.
    parent : dict of str to str
        The camera each pose was estimated against (the reference, or a camera
        chained to it when the two share no view).
    """

    cameras: tuple
    rms: dict
    shared_views: dict
    parent: dict

    def baseline_mm(self, a: int = 0, b: int = 1) -> float:
        """Distance between the centres of cameras ``a`` and ``b``, mm."""
        return float(np.linalg.norm(self.cameras[a].center - self.cameras[b].center))


def calibrate_rig(cameras, views) -> RigCalibration:
    """Relative pose of two or more cameras from simultaneous board views.

    Each camera's pose is estimated against the reference camera (the first)
    with ``cv2.stereoCalibrate`` on the views both saw (intrinsics fixed); a
    camera that shares no view with the reference is chained through the
    camera it shares most views with.

    For a symmetric board (plain checkerboard) the corner order of one camera
    may be turned by 180 degrees against the other's; each pair's order is
    chosen so that its relative pose agrees with the other pairs.

    Parameters
    ----------
    cameras : sequence of Camera, length C
        Intrinsically calibrated cameras.
    views : sequence of length C of sequences of BoardView
        ``views[c][k]`` is camera c's detection in the k-th simultaneous shot
        (a view without points where that camera did not find the board).

    Returns
    -------
    RigCalibration
    """
    cameras = list(cameras)
    views = [list(v) for v in views]
    if len(cameras) < 2:
        raise ValueError("cameras: a rig needs at least two cameras")
    if len(views) != len(cameras):
        raise ValueError(f"views: {len(views)} view lists for {len(cameras)} cameras")
    n_shots = {len(v) for v in views}
    if len(n_shots) != 1:
        raise ValueError(f"views: every camera needs the same number of shots, got {sorted(n_shots)}")

    def shared(a, b):
        return [k for k, (va, vb) in enumerate(zip(views[a], views[b], strict=True)) if va.found and vb.found]

    poses = {0: (np.eye(3), np.zeros(3))}
    rms, used, parent = {}, {}, {}
    queue = deque([0])
    while queue:
        a = queue.popleft()
        candidates = sorted(
            (c for c in range(len(cameras)) if c not in poses),
            key=lambda c: -len(shared(a, c)),
        )
        for b in candidates:
            shots = shared(a, b)
            if len(shots) < 1:
                continue
            R_ab, T_ab, err = _pair_pose(cameras[a], cameras[b], [views[a][k] for k in shots],
                                         [views[b][k] for k in shots])
            R_a, t_a = poses[a]
            poses[b] = (R_ab @ R_a, R_ab @ t_a + T_ab)
            name = cameras[b].name
            rms[name], used[name], parent[name] = err, len(shots), cameras[a].name
            queue.append(b)
    missing = [cameras[c].name for c in range(len(cameras)) if c not in poses]
    if missing:
        raise ValueError(f"views: cameras {missing} share no board view with the others")
    posed = tuple(cam.with_pose(*poses[i]) for i, cam in enumerate(cameras))
    return RigCalibration(cameras=posed, rms=rms, shared_views=used, parent=parent)


def _pair_pose(cam_a: Camera, cam_b: Camera, views_a, views_b):
    """Pose of b relative to a (x_b = R x_a + T) from matched views, and its RMS error."""
    if views_a[0].symmetric:
        views_b = _consistent_orders(cam_a, cam_b, views_a, views_b)
    objects, points_a, points_b = [], [], []
    for va, vb in zip(views_a, views_b, strict=True):
        common, ia, ib = np.intersect1d(va.ids, vb.ids, return_indices=True)
        if len(common) < 4:
            continue
        objects.append(va.object_points[ia].astype(np.float32))
        points_a.append(va.image_points[ia].astype(np.float32))
        points_b.append(vb.image_points[ib].astype(np.float32))
    if not objects:
        raise ValueError(f"{cam_a.name}/{cam_b.name}: no view with 4 common corners")
    try:
        err, *_, R, T, _, _ = cv2.stereoCalibrate(
            objects, points_a, points_b,
            cam_a.K.copy(), cam_a.dist.copy(), cam_b.K.copy(), cam_b.dist.copy(),
            cam_a.image_size,
            flags=cv2.CALIB_FIX_INTRINSIC,
            criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-10),
        )
    except cv2.error as exc:  # degenerate views
        reason = str(exc).strip().splitlines()[-1][:160]
        raise ValueError(f"{cam_a.name}/{cam_b.name}: the {len(objects)} shared views do not determine "
                         f"a relative pose ({reason})") from None
    return R, np.ravel(T), float(err)


def _board_pose(camera: Camera, view: BoardView):
    _, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, camera.K, camera.dist)
    R, _ = cv2.Rodrigues(rvec)
    return R, np.ravel(tvec)


def _reversed_view(view: BoardView) -> BoardView:
    return BoardView(view.name, view.image_points[::-1], view.object_points, view.ids,
                     view.symmetric)


def _consistent_orders(cam_a, cam_b, views_a, views_b):
    """Turn camera b's corner order where needed so all pairs imply one relative rotation."""
    options = []
    for va, vb in zip(views_a, views_b, strict=True):
        Ra, _ = _board_pose(cam_a, va)
        rotations = []
        for candidate in (vb, _reversed_view(vb)):
            Rb, _ = _board_pose(cam_b, candidate)
            rotations.append(Rb @ Ra.T)
        options.append(rotations)
    # The reference is the as-detected rotation that most pairs agree with.
    def agreement(R):
        return sum(min(rotation_angle(R @ o[0].T), rotation_angle(R @ o[1].T)) < 0.2 for o in options)

    reference = max((o[0] for o in options), key=agreement)
    chosen = []
    for vb, rotations in zip(views_b, options, strict=True):
        flip = rotation_angle(reference @ rotations[1].T) < rotation_angle(reference @ rotations[0].T)
        chosen.append(_reversed_view(vb) if flip else vb)
    return chosen


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Result of :func:`calibrate_stereo`: both intrinsics and the relative pose.

    ``R``, ``T`` map the left camera's frame to the right's (x_r = R x_l + T, mm);
    ``rms`` is the stereo RMS reprojection error, px.
    """

    left: IntrinsicCalibration
    right: IntrinsicCalibration
    rig: RigCalibration

    @property
    def cameras(self) -> tuple:
        return self.rig.cameras

    @property
    def R(self) -> np.ndarray:
        return self.rig.cameras[1].R

    @property
    def T(self) -> np.ndarray:
        return self.rig.cameras[1].t

    @property
    def baseline_mm(self) -> float:
        return self.rig.baseline_mm(0, 1)

    @property
    def rms(self) -> float:
        return next(iter(self.rig.rms.values()))

    @property
    def pairs(self) -> int:
        """Number of image pairs the relative pose was estimated from."""
        return self.rig.shared_views[self.cameras[1].name]

    def summary(self) -> dict:
        return {
            "left": self.left.summary(),
            "right": self.right.summary(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "baseline_mm": self.baseline_mm,
            "rms": self.rms,
            "pairs": self.pairs,
        }


def calibrate_stereo(
    left_views,
    right_views,
    left_size,
    right_size=None,
    *,
    max_view_error: float | None = THESIS_MAX_VIEW_ERROR_PX,
    names=("left", "right"),
    rig: str = "",
) -> StereoCalibration:
    """Intrinsics of both cameras and the pose of the right relative to the left.

    Parameters
    ----------
    left_views, right_views : sequences of BoardView, same length
        Detections in simultaneous image pairs.
    left_size, right_size : (width, height)
    max_view_error : float or None
        Intrinsic refinement threshold (see :func:`calibrate_intrinsics`);
        a pair is used for the pose only if neither of its views was dropped.
    names : (str, str)
        Camera names.
    """
    left_views, right_views = list(left_views), list(right_views)
    if len(left_views) != len(right_views):
        raise ValueError(
            f"right: {len(right_views)} right images for {len(left_views)} left images"
        )
    left = calibrate_intrinsics(left_views, left_size, max_view_error=max_view_error,
                                name=names[0], rig=rig)
    right = calibrate_intrinsics(right_views, right_size or left_size,
                                 max_view_error=max_view_error, name=names[1], rig=rig)
    kept_l = {v.name for v in left.views}
    kept_r = {v.name for v in right.views}
    pairs_l = [v if v.name in kept_l else BoardView.not_found(v.name) for v in left_views]
    pairs_r = [v if v.name in kept_r else BoardView.not_found(v.name) for v in right_views]
    result = calibrate_rig([left.camera, right.camera], [pairs_l, pairs_r])
    return StereoCalibration(left=left, right=right, rig=result)
