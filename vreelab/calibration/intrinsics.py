"""Intrinsic calibration: Zhang's method, the thesis' removal of outlier views (thesis 5.1.1, Fig. 5.7, 5.8).

Intrinsics by Zhang's method (``cv2.calibrateCamera``) from checkerboard views with
sub-pixel corners, the per-view mean reprojection error (mean pixel distance, as
MATLAB's calibrator plots it), and the thesis' refinement: views whose mean error
exceeds a threshold (1 px in the thesis) are dropped and the calibration is repeated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera, reprojection_errors
from .boards import BoardView

#: Refinement threshold of thesis 5.1.1 step 5: views above 1 px mean error are dropped.
THESIS_MAX_VIEW_ERROR_PX = 1.0


@dataclass(frozen=True, eq=False)
class CalibrationRound:
    """One pass of the calibration: the views used and their mean errors (px)."""

    names: tuple[str, ...]
    per_view_errors: np.ndarray
    rms: float


@dataclass(frozen=True, eq=False)
class IntrinsicCalibration:
    """Result of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    camera : Camera
        K, dist and image size (no pose).
    rms : float
        OpenCV's RMS reprojection error over all corners of the used views, px.
    per_view_errors : dict of str to float
        Mean pixel distance per used view of the final calibration.
    rounds : tuple of CalibrationRound
        Every pass, the first with all views found (thesis Fig. 5.8a), the last
        the final one (Fig. 5.8b).
    dropped : tuple of str
        Views removed by the refinement, in the order they were removed.
    not_found : tuple of str
        Views in which the board was not found.
    views : tuple of BoardView
        The views of the final calibration.
    board_poses : tuple of (rvec, tvec)
        Board pose in the camera frame per used view (mm).
    """

    camera: Camera
    rms: float
    per_view_errors: dict
    rounds: tuple
    dropped: tuple
    not_found: tuple
    views: tuple
    board_poses: tuple = field(repr=False, default=())

    def summary(self) -> dict:
        """Plain-JSON summary (the CLI's ``--json`` object)."""
        return {
            "camera": self.camera.name,
            "image_size": list(self.camera.image_size),
            "rms": self.rms,
            "K": self.camera.K.tolist(),
            "dist": self.camera.dist.tolist(),
            "per_view_errors": dict(self.per_view_errors),
            "initial_per_view_errors": dict(
                zip(self.rounds[0].names, self.rounds[0].per_view_errors.tolist(), strict=True)
            ),
            "initial_rms": self.rounds[0].rms,
            "dropped": list(self.dropped),
            "not_found": list(self.not_found),
        }


def calibrate_intrinsics(
    views,
    image_size,
    *,
    max_view_error: float | None = THESIS_MAX_VIEW_ERROR_PX,
    name: str = "camera",
    rig: str = "",
    role: str = "ir",
    flags: int = 0,
    min_views: int = 3,
) -> IntrinsicCalibration:
    """Zhang calibration with the thesis' removal of views with a high mean error.

    Parameters
    ----------
    views : sequence of BoardView
        Detected boards; views without points (board not found) are reported
        by name in ``not_found``.
    image_size : (width, height)
    max_view_error : float or None
        Views whose mean pixel distance exceeds this are dropped and the
        calibration repeated until none does (thesis 5.1.1 steps 4-5). None
        or 0 keeps every view.
    name, rig, role : str
        Written into the resulting camera.
    flags : int
        ``cv2.calibrateCamera`` flags (default: the full 5-coefficient model).
    min_views : int
        The refinement never leaves fewer views than this.

    Returns
    -------
    IntrinsicCalibration

    Raises
    ------
    ValueError
        When fewer than ``min_views`` views have the board.
    """
    views = list(views)
    found = [v for v in views if v.found]
    not_found = tuple(v.name for v in views if not v.found)
    if len(found) < min_views:
        raise ValueError(
            f"{name}: the board was found in {len(found)} of {len(views)} images; "
            f"intrinsic calibration needs at least {min_views}"
        )
    width, height = (int(v) for v in image_size)
    threshold = max_view_error if max_view_error else None
    used, dropped, rounds = found, [], []
    if width < 1 or height < 1:
        raise ValueError(f"image_size: expected a positive width and height, got {width}x{height}")
    while True:
        try:
            rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
                [v.object_points.astype(np.float32) for v in used],
                [v.image_points.astype(np.float32) for v in used],
                (width, height),
                None,
                None,
                flags=flags,
            )
        except cv2.error as exc:  # degenerate views (e.g. every board in one plane through the lens)
            reason = str(exc).strip().splitlines()[-1][:160]
            raise ValueError(f"{name}: the {len(used)} views with the board do not determine a "
                             f"calibration ({reason})") from None
        camera = Camera(name, K, dist.ravel()[:5], (width, height), rig=rig, role=role)
        errors = np.array(
            [_view_error(camera, v, r, t) for v, r, t in zip(used, rvecs, tvecs, strict=True)]
        )
        rounds.append(CalibrationRound(tuple(v.name for v in used), errors, float(rms)))
        if threshold is None:
            break
        bad = errors > threshold
        if not bad.any() or len(used) - bad.sum() < min_views:
            break
        dropped.extend(v.name for v, b in zip(used, bad, strict=True) if b)
        used = [v for v, b in zip(used, bad, strict=True) if not b]
    return IntrinsicCalibration(
        camera=camera,
        rms=float(rms),
        per_view_errors=dict(zip(rounds[-1].names, errors.tolist(), strict=True)),
        rounds=tuple(rounds),
        dropped=tuple(dropped),
        not_found=not_found,
        views=tuple(used),
        board_poses=tuple(
            (np.ravel(r), np.ravel(t)) for r, t in zip(rvecs, tvecs, strict=True)
        ),
    )


def _view_error(camera: Camera, view: BoardView, rvec, tvec) -> float:
    """Mean pixel distance of one view (MATLAB's per-view bar)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    posed = camera.with_pose(R, np.ravel(tvec))
    return float(np.mean(reprojection_errors(posed, view.object_points, view.image_points)))
