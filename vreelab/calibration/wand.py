"""Wand calibration: one bundle adjustment of every camera and every wand pose (thesis 4.3.2, 5.2.1, 6.2.1).

The thesis calibrates each camera's pose from one view of a board at every session (4.3.2,
5.2.1), and its two rigs then disagree by 3.2 mm on the same resting marker (6.2.1). Here a
wand with two LEDs, A and B, a known distance ``wand_mm`` apart, is waved through the volume;
every camera that sees both LEDs at one instant contributes their pixels, and one bundle
adjustment refines all cameras together with the wand's poses. The wand length fixes the
scale; the starting cameras (from the wall board) fix only the world frame.

Input: :class:`WandObservations`
--------------------------------
One row per (camera, frame set) in which that camera saw both LEDs
(:func:`vreelab.calibration.wand_observations` makes them from a recording's frames, and
:mod:`vreelab.experiments.wand_bundle` synthetic ones): ``camera`` indexes ``camera_names``
(the cameras passed to :func:`calibrate_wand` are matched by name, so their order may differ),
``group`` is the wand pose (one frame set), ``uv`` LED A's and LED B's distorted pixels; A is
the same physical LED in every row of a pose (which LED is called A does not matter).

Unsynchronised cameras (``timing``): the frames of one set were exposed at different times
(their phases differ by up to half a frame period, and the rolling shutter adds up to a
readout), and the wand moves several cm in between. ``"motion"`` (the default) moves every
LED's pixel to its set's time with the LED's own exposure time and image velocity
(:meth:`WandObservations.uv_at_group_time`); ``"slow"`` keeps only the rows whose LEDs move
less than :data:`SLOW_MOTION_PX` in that time and uses their pixels as measured; ``"as-is"``
takes every set as one instant (synchronised cameras). Rows without a known timing (synthetic
ones) are used as measured in every mode.

The adjustment
--------------
Parameters: every camera's extrinsics (rotation vector, translation; optionally its
intrinsics fx, fy, cx, cy, k1, k2), except the reference camera's extrinsics, which are held
at their starting values during the optimisation (the gauge: the bundle is otherwise free up
to a rigid motion), and every wand pose: its midpoint (3) and its direction (2 degrees of
freedom: an offset in the plane perpendicular to the starting direction, normalised), LED A
at ``midpoint + wand_mm / 2 * direction`` and B at ``midpoint - wand_mm / 2 * direction``.
The length is not a parameter. Residuals: the pixel reprojection errors of both LEDs in every
camera that saw the pose, with each camera's lens distortion
(:func:`vreelab.camera.project_points`). Solved by ``scipy.optimize.least_squares`` (trust
region, finite differences over the sparse Jacobian's structure, soft-L1 loss), started from
the wand poses triangulated with the starting cameras, in two rounds: the first (extrinsics
only) finds the observations with a reprojection error above the outlier bound, which are
dropped; the second solves again without them (and refines the intrinsics if asked). When
nothing is dropped and the intrinsics are held, the first round is the result.

The world frame: after the adjustment, a rigid fit (rotation and translation, scale kept at 1:
the wand fixes the scale) of the adjusted cameras' centres and viewing axes to the starting
cameras' moves the result into the starting cameras' frame, so a single knocked camera does
not carry the whole frame with it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix
from scipy.spatial.transform import Rotation

from ..camera import Camera, project_points, rotation_angle, triangulate_points
from ._wand_observations import WandObservations

#: Scale of the robust (soft-L1) loss, px. Inliers are blob centroids with sub-pixel noise and stay
#: in its quadratic part (full least-squares weight); a wrong match (another blob, the other LED)
#: is off by at least a blob's diameter, several pixels (a 15 mm LED sphere at 3 m is about 7 px
#: across on a C920, thesis 5.1.1, 5.1.2), and is down-weighted.
ROBUST_SCALE_PX = 1.0
#: An observation is an outlier when one of its LEDs is off by more than this many times the
#: residuals' robust standard deviation (1.4826 x their median absolute value): for Gaussian
#: centroid noise a 2-D error above 5 sigma has probability exp(-12.5), about 4e-6.
OUTLIER_SIGMAS = 5.0
#: ...but never below this, px: a wrong match is off by a blob's diameter (see
#: :data:`ROBUST_SCALE_PX`), so sub-pixel residuals are never called outliers (this also keeps
#: noise-free data from rejecting its rounding errors).
MIN_OUTLIER_PX = 1.0
#: The intrinsics refined with ``refine_intrinsics``; p1, p2, k3 stay as started (a wand sweep
#: constrains the tangential and sixth-order terms poorly).
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2")

#: ``timing="slow"`` keeps rows whose LEDs move at most this far in the image between their
#: exposure and their set's time, px: the robust loss's scale (:data:`ROBUST_SCALE_PX`), so the
#: error the motion leaves stays in the loss's quadratic part. (A wand waved at 1 m/s seldom
#: moves less: 0.5 px at 2.5 m is 1 mm, 1-2 ms of motion.)
SLOW_MOTION_PX = ROBUST_SCALE_PX
#: The ways of treating unsynchronised frames (see the module docstring).
TIMINGS = ("motion", "slow", "as-is")

#: Residual evaluations per bundle round at most. Converged bundles of simulated sessions of
#: 3-60 s take 40-470 (extrinsics 40-80, intrinsics refined from rendered-board cameras 60, from
#: perturbed true cameras over 6 s 465); a bundle of a few dozen poses at the wand's turning
#: points (``timing="slow"`` on 6 s) ran to scipy's default of 100 per parameter (20,800, five
#: minutes) and diverged by degrees. Twice the largest converged count, rounded up.
MAX_EVALUATIONS = 1000

_N_EXTRINSIC = 6
_N_POSE = 5


@dataclass(frozen=True, eq=False)
class WandCalibration:
    """Result of :func:`calibrate_wand`.

    Attributes
    ----------
    cameras : list of Camera
        The adjusted cameras, in the order of the ``cameras`` given, in the starting cameras'
        world frame (rigid fit, scale 1).
    camera_names : tuple of str
        Their names.
    reprojection_error_px_before : ndarray of shape (C,), px
        Per camera, the RMS over the used observations (both LEDs) of the pixel distance between
        the observation and the LED triangulated freely (each LED from every camera that saw
        it, no length constraint) with the starting cameras.
    reprojection_error_px_after : ndarray of shape (C,), px
        Per camera, the RMS over the used observations (both LEDs) of the bundle's residuals:
        adjusted cameras, adjusted wand poses (length ``wand_mm``).
    rotation_change_deg : ndarray of shape (C,), degrees
        Angle of the rotation between each camera's starting and adjusted orientation.
    center_change_mm : ndarray of shape (C,), mm
        Distance between each camera's starting and adjusted centre.
    wand_lengths_mm : ndarray of shape (P,), mm
        Per pose, the distance of the two LEDs triangulated freely with the adjusted cameras
        from the used observations; NaN for poses not used.
    wand_length_error_mm : tuple of float
        (median, 95th percentile) of ``|wand_lengths_mm - wand_mm|`` over the used poses, mm.
    midpoints : ndarray of shape (P, 3), mm
        The adjusted wand poses' midpoints (world frame); NaN for poses not used.
    directions : ndarray of shape (P, 3)
        Unit vectors from LED B to LED A; NaN for poses not used.
    pose_used : ndarray of shape (P,), bool
        Poses in the final bundle (seen by two or more cameras without an outlier).
    observation_used : ndarray of shape (N,), bool
        Rows of the observations in the final bundle.
    residuals_px : ndarray of shape (N, 2, 2), px
        Per observation and LED, projected minus observed pixel with the adjusted cameras and
        wand poses (also for dropped rows of used poses); NaN for rows of poses not used.
    outlier_bound_px : float
        The bound above which an observation was dropped, px.
    reference_camera : int
        Index of the camera whose extrinsics were held during the optimisation.
    frame_rotation, frame_translation : ndarray of shape (3, 3), (3,) mm
        The rigid fit from the bundle's frame to the starting cameras': ``X = Q X_bundle + p``.
    refine_intrinsics : bool
        Whether fx, fy, cx, cy, k1, k2 were refined.
    n_poses_rejected : int
        Poses seen by two or more cameras that are not in the final bundle (fewer than two
        cameras left once the outliers are dropped, or no starting triangulation). Poses seen
        by a single camera are never usable and not counted.
    n_evaluations : int
        Residual evaluations of the solver, all rounds.
    success : bool
        The solver's convergence flag of the last round.
    """

    cameras: list
    camera_names: tuple
    reprojection_error_px_before: np.ndarray
    reprojection_error_px_after: np.ndarray
    rotation_change_deg: np.ndarray
    center_change_mm: np.ndarray
    wand_lengths_mm: np.ndarray
    wand_length_error_mm: tuple
    midpoints: np.ndarray
    directions: np.ndarray
    pose_used: np.ndarray
    observation_used: np.ndarray
    residuals_px: np.ndarray
    outlier_bound_px: float
    reference_camera: int
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    refine_intrinsics: bool
    n_poses_rejected: int
    n_evaluations: int
    success: bool

    @property
    def n_poses_used(self) -> int:
        """Poses in the final bundle."""
        return int(self.pose_used.sum())

# --- the bundle ------------------------------------------------------------------


class _Bundle:
    """The parameter vector, residuals and Jacobian structure of one bundle adjustment."""

    def __init__(self, cameras, cam_index, pose_index, uv, wand_mm, reference, intrinsics):
        self.cameras, self.cam_index, self.pose_index, self.uv = cameras, cam_index, pose_index, uv
        self.wand_mm = wand_mm
        n_cam = len(cameras)
        per_camera = _N_EXTRINSIC + (len(INTRINSIC_NAMES) if intrinsics else 0)
        self.per_camera = per_camera
        free = np.ones((n_cam, per_camera), bool)
        free[reference, :_N_EXTRINSIC] = False
        self.free = free
        self.n_camera_params = int(free.sum())
        # Column of each free camera entry in the parameter vector.
        columns = np.full((n_cam, per_camera), -1)
        columns[free] = np.arange(self.n_camera_params)
        self.camera_columns = columns
        self.rows_of_camera = [np.flatnonzero(cam_index == i) for i in range(n_cam)]

    def camera_vector(self, cameras) -> np.ndarray:
        """(C, per_camera) camera parameters."""
        rows = []
        for cam in cameras:
            row = [*Rotation.from_matrix(cam.R).as_rotvec(), *cam.t]
            if self.per_camera > _N_EXTRINSIC:
                row += [cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2], cam.dist[0], cam.dist[1]]
            rows.append(row)
        return np.array(rows, float)

    def set_start(self, cameras, midpoints, directions):
        self.camera_start = self.camera_vector(cameras)
        self.d0 = directions
        # An orthonormal basis of the plane perpendicular to each starting direction.
        helper = np.where(np.abs(directions[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        e1 = np.cross(directions, helper)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        self.e1, self.e2 = e1, np.cross(directions, e1)
        pose = np.zeros((len(midpoints), _N_POSE))
        pose[:, :3] = midpoints
        return np.concatenate([self.camera_start[self.free], pose.ravel()])

    def unpack(self, x):
        camera = self.camera_start.copy()
        camera[self.free] = x[: self.n_camera_params]
        pose = x[self.n_camera_params:].reshape(-1, _N_POSE)
        direction = self.d0 + pose[:, 3:4] * self.e1 + pose[:, 4:5] * self.e2
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        return camera, pose[:, :3], direction

    def make_cameras(self, camera):
        out = []
        for cam, p in zip(self.cameras, camera, strict=True):
            R = Rotation.from_rotvec(p[:3]).as_matrix()
            if self.per_camera > _N_EXTRINSIC:
                K = np.array([[p[6], cam.K[0, 1], p[8]], [0, p[7], p[9]], [0, 0, 1]])
                dist = np.array([p[10], p[11], *cam.dist[2:]])
                cam = replace(cam, K=K, dist=dist)
            out.append(cam.with_pose(R, p[3:6]))
        return out

    def leds(self, midpoints, directions):
        """(P, 2, 3) LED A and B of every pose, mm."""
        half = 0.5 * self.wand_mm * directions
        return np.stack([midpoints + half, midpoints - half], axis=1)

    def residuals(self, x):
        camera, midpoints, directions = self.unpack(x)
        leds = self.leds(midpoints, directions)
        out = np.empty_like(self.uv)
        for cam, rows in zip(self.make_cameras(camera), self.rows_of_camera, strict=True):
            out[rows] = project_points(cam, leds[self.pose_index[rows]]) - self.uv[rows]
        # A point behind a camera projects to NaN; give it a large, finite residual.
        return np.nan_to_num(out, nan=1e4).ravel()

    def sparsity(self):
        """Which parameters each residual depends on: (4 N, n_parameters) sparse 0/1 matrix."""
        n_obs = len(self.cam_index)
        n_params = self.n_camera_params + _N_POSE * len(self.d0)
        rows, columns = [], []
        camera_columns = self.camera_columns[self.cam_index]  # (N, per_camera), -1 where held
        pose_columns = self.n_camera_params + _N_POSE * self.pose_index[:, None] + np.arange(_N_POSE)
        for block in (camera_columns, pose_columns):
            obs, k = np.nonzero(block >= 0)
            for r in range(4):  # the 4 residuals of an observation
                rows.append(4 * obs + r)
                columns.append(block[obs, k])
        rows, columns = np.concatenate(rows), np.concatenate(columns)
        return csr_matrix((np.ones(len(rows), np.int8), (rows, columns)), shape=(4 * n_obs, n_params))


def _solve(bundle, x0, sparse, max_nfev):
    return least_squares(bundle.residuals, x0, jac_sparsity=bundle.sparsity() if sparse else None,
                         method="trf", loss="soft_l1", f_scale=ROBUST_SCALE_PX, x_scale="jac",
                         max_nfev=max_nfev)  # scipy's tolerances (1e-8): tighter ones cost many
    # iterations in the first round (with the outliers) and change the cameras by < 1e-6 mm


def _triangulate_wand(cameras, cam_index, pose_index, uv, n_poses):
    """Both LEDs of every pose triangulated freely: (P, 2, 3) mm and the (N, 2) pixel errors."""
    grid = np.full((len(cameras), 2 * n_poses, 2), np.nan)
    grid[cam_index, 2 * pose_index] = uv[:, 0]
    grid[cam_index, 2 * pose_index + 1] = uv[:, 1]
    result = triangulate_points(cameras, grid)
    points = result.points.reshape(n_poses, 2, 3)
    errors = np.stack([result.errors_px[cam_index, 2 * pose_index],
                       result.errors_px[cam_index, 2 * pose_index + 1]], axis=1)
    return points, errors


def _rms_per_camera(errors, cam_index, n_cameras):
    """RMS of (N, 2) pixel distances per camera, (C,); NaN for a camera without rows."""
    out = np.full(n_cameras, np.nan)
    for i in range(n_cameras):
        e = errors[cam_index == i]
        if e.size:
            out[i] = float(np.sqrt(np.mean(e**2)))
    return out


def _check_inputs(cameras, wand_mm, observations):
    if not np.isfinite(wand_mm) or wand_mm <= 0:
        raise ValueError(f"wand_mm: the wand length must be a positive number of mm, got {wand_mm}")
    if len(cameras) < 2:
        raise ValueError(f"cameras: a wand calibration needs at least 2 cameras, got {len(cameras)}")
    for cam in cameras:
        if not cam.has_pose:
            raise ValueError(f"cameras: camera {cam.name!r} has no starting pose (R, t)")
    if not isinstance(observations, WandObservations):
        raise ValueError("observations: expected a WandObservations")
    if len(observations) == 0:
        raise ValueError("observations: no observations")
    by_name = {c.name: k for k, c in enumerate(cameras)}
    missing = [n for n in observations.camera_names if n not in by_name]
    if missing:
        raise ValueError(f"observations: camera_names {missing} are not among the cameras")
    return np.array([by_name[n] for n in observations.camera_names], dtype=np.intp)


def calibrate_wand(cameras, wand_mm: float, observations: WandObservations, *,
                   timing: str = "motion", refine_intrinsics: bool = False, reference_camera: int = 0,
                   outlier_px: float | None = None, sparse: bool = True,
                   max_nfev: int = MAX_EVALUATIONS) -> WandCalibration:
    """Refine every camera and the wand's poses in one bundle adjustment (see the module docstring).

    Parameters
    ----------
    cameras : sequence of Camera, length C
        The starting cameras, with poses (from the wall board); matched to
        ``observations.camera_names`` by name. At least 2.
    wand_mm : float
        Distance between the wand's two LEDs, mm (> 0). It fixes the scale.
    observations : WandObservations
    timing : str
        How frames of unsynchronised cameras are used, one of :data:`TIMINGS` (see the module
        docstring): ``"motion"`` moves each LED to its set's time by its image velocity,
        ``"slow"`` keeps only rows that moved less than :data:`SLOW_MOTION_PX`, ``"as-is"``
        uses every pixel as measured.
    refine_intrinsics : bool
        Also refine each camera's fx, fy, cx, cy, k1, k2 (:data:`INTRINSIC_NAMES`).
    reference_camera : int
        Index into ``cameras`` of the camera whose extrinsics are held during the optimisation
        (the gauge); the result is moved to the starting cameras' frame afterwards either way.
    outlier_px : float, optional
        Drop observations with an LED's reprojection error above this, px. Default: 5 times
        the robust standard deviation of the first round's residuals, at least 1 px
        (:data:`OUTLIER_SIGMAS`, :data:`MIN_OUTLIER_PX`).
    sparse : bool
        Give the solver the Jacobian's sparsity (default); ``False`` makes it difference every
        parameter into a dense Jacobian (for comparison: much slower).
    max_nfev : int
        Residual evaluations per round at most (:data:`MAX_EVALUATIONS`); a round that needs
        more has not converged, and the calibration is refused.
    Returns
    -------
    WandCalibration

    Raises
    ------
    ValueError
        For a wand length <= 0, fewer than 2 cameras, a camera without a pose, no observations,
        camera names that do not match, an unknown ``timing``, no more than 2 (C - 1) poses
        seen by two or more cameras, or a bundle that does not converge within ``max_nfev``
        evaluations (too few or too poorly spread wand poses for the unknowns).
    """
    cameras = list(cameras)
    to_camera = _check_inputs(cameras, wand_mm, observations)
    if not 0 <= reference_camera < len(cameras):
        raise ValueError(f"reference_camera: must lie in 0 .. {len(cameras) - 1}")
    if outlier_px is not None and not outlier_px > 0:
        raise ValueError(f"outlier_px: must be > 0, got {outlier_px}")
    wand_mm = float(wand_mm)
    if timing not in TIMINGS:
        raise ValueError(f"timing: expected one of {', '.join(TIMINGS)}, got {timing!r}")
    taken = np.ones(len(observations), bool)
    if timing == "motion":
        # A row timed but without an image velocity (a track of one frame) cannot be moved.
        unknown = np.isfinite(observations.times).all(axis=1) & ~np.isfinite(
            observations.velocity_px_s).all(axis=(1, 2))
        taken = ~unknown
    elif timing == "slow":
        taken = observations.motion_px().max(axis=1) <= SLOW_MOTION_PX
        if not taken.any():
            raise ValueError(f"observations: no row whose LEDs move less than {SLOW_MOTION_PX} px "
                             "between their exposure and their frame set's time (timing='slow')")
    uv = observations.uv_at_group_time() if timing == "motion" else observations.uv
    cam_index = to_camera[observations.camera]
    pose_index = observations.group
    n_poses, n_cam = observations.n_groups, len(cameras)

    # Starting wand poses: both LEDs triangulated with the starting cameras.
    start_leds, _ = _triangulate_wand(cameras, cam_index[taken], pose_index[taken], uv[taken], n_poses)
    views = np.bincount(pose_index[taken], minlength=n_poses)
    used_obs = taken.copy()
    pose_ok = (views >= 2) & np.all(np.isfinite(start_leds), axis=(1, 2))
    pose_ok &= np.linalg.norm(start_leds[:, 0] - start_leds[:, 1], axis=1) > 0
    # More residuals (at least 8 per pose) than unknowns (5 per pose, 6 per camera not held):
    # more than 2 (C - 1) poses.
    min_poses = 2 * (n_cam - 1) + 1
    current = cameras
    mid = start_leds.mean(axis=1)
    d = start_leds[:, 0] - start_leds[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    n_evaluations, bound, solution = 0, np.inf, None
    for round_ in range(2):
        keep_obs = used_obs & pose_ok[pose_index]
        poses = np.flatnonzero(pose_ok)
        if len(poses) < min_poses:
            raise ValueError(f"observations: {len(poses)} wand poses seen by two or more cameras, "
                             f"at least {min_poses} needed")
        local = np.full(n_poses, -1)
        local[poses] = np.arange(len(poses))
        # The first round, which finds the outliers, holds the intrinsics: with the wrong matches
        # still in, freeing them costs several times the iterations for the same outliers.
        bundle = _Bundle(current, cam_index[keep_obs], local[pose_index[keep_obs]], uv[keep_obs],
                         wand_mm, reference_camera, refine_intrinsics and round_ == 1)
        x0 = bundle.set_start(current, mid[poses], d[poses])
        solution = _solve(bundle, x0, sparse, int(max_nfev))
        n_evaluations += solution.nfev
        if solution.status == 0:  # scipy: the evaluations ran out before a tolerance was met
            raise ValueError(f"observations: the bundle adjustment did not converge in {max_nfev} residual "
                             f"evaluations ({len(poses)} wand poses; too few or too poorly spread for "
                             f"{bundle.n_camera_params} camera parameters); wave the wand longer and "
                             "through the whole volume")
        camera, pose_mid, pose_dir = bundle.unpack(solution.x)
        current = bundle.make_cameras(camera)
        mid, d = np.full((n_poses, 3), np.nan), np.full((n_poses, 3), np.nan)
        mid[poses], d[poses] = pose_mid, pose_dir
        residuals = _all_residuals(current, bundle, cam_index, pose_index, uv, mid, d)
        if round_ == 1:
            break
        if outlier_px is None:
            inlier_residuals = residuals[keep_obs]
            sigma = 1.4826 * float(np.median(np.abs(inlier_residuals)))
            bound = max(OUTLIER_SIGMAS * sigma, MIN_OUTLIER_PX)
        else:
            bound = float(outlier_px)
        error = np.linalg.norm(residuals, axis=2).max(axis=1)
        used_obs = np.isfinite(error) & (error <= bound)
        pose_ok &= np.bincount(pose_index[used_obs], minlength=n_poses) >= 2
        if np.array_equal(used_obs & pose_ok[pose_index], keep_obs) and not refine_intrinsics:
            break  # nothing dropped: the first round is the answer
    keep_obs = used_obs & pose_ok[pose_index]

    # The world frame: a rigid fit of the adjusted cameras to the starting ones.
    Q, p = fit_rigid_frame(current, cameras)
    adjusted = [_move_camera(c, Q, p) for c in current]
    mid = mid @ Q.T + p
    d = d @ Q.T

    _, errors_before = _triangulate_wand(cameras, cam_index[keep_obs], pose_index[keep_obs], uv[keep_obs],
                                         n_poses)
    after = np.linalg.norm(residuals[keep_obs], axis=2)
    free_leds, _ = _triangulate_wand(adjusted, cam_index[keep_obs], pose_index[keep_obs], uv[keep_obs],
                                     n_poses)
    lengths = np.linalg.norm(free_leds[:, 0] - free_leds[:, 1], axis=1)
    lengths[~pose_ok] = np.nan
    length_error = np.abs(lengths[pose_ok] - wand_mm)
    mid[~pose_ok], d[~pose_ok] = np.nan, np.nan
    residuals = residuals.copy()
    residuals[~pose_ok[pose_index]] = np.nan
    return WandCalibration(
        cameras=adjusted,
        camera_names=tuple(c.name for c in cameras),
        reprojection_error_px_before=_rms_per_camera(errors_before, cam_index[keep_obs], n_cam),
        reprojection_error_px_after=_rms_per_camera(after, cam_index[keep_obs], n_cam),
        rotation_change_deg=np.array([np.degrees(rotation_angle(a.R @ s.R.T))
                                      for a, s in zip(adjusted, cameras, strict=True)]),
        center_change_mm=np.array([np.linalg.norm(a.center - s.center)
                                   for a, s in zip(adjusted, cameras, strict=True)]),
        wand_lengths_mm=lengths,
        wand_length_error_mm=(float(np.median(length_error)), float(np.percentile(length_error, 95))),
        midpoints=mid,
        directions=d,
        pose_used=pose_ok,
        observation_used=keep_obs,
        residuals_px=residuals,
        outlier_bound_px=float(bound),
        reference_camera=int(reference_camera),
        frame_rotation=Q,
        frame_translation=p,
        refine_intrinsics=bool(refine_intrinsics),
        n_poses_rejected=int(np.sum((views >= 2) & ~pose_ok)),
        n_evaluations=int(n_evaluations),
        success=bool(solution.success),
    )


def _all_residuals(cameras, bundle, cam_index, pose_index, uv, midpoints, directions):
    """(N, 2, 2) projected minus observed pixels of every row (NaN for poses without a wand pose)."""
    leds = bundle.leds(midpoints, directions)
    out = np.full(uv.shape, np.nan)
    for i, cam in enumerate(cameras):
        rows = np.flatnonzero(cam_index == i)
        out[rows] = project_points(cam, leds[pose_index[rows]]) - uv[rows]
    return out


# --- the world frame -------------------------------------------------------------


def fit_rigid_frame(cameras, reference):
    """The rigid motion that best carries ``cameras`` onto ``reference`` (scale 1).

    Fits the camera centres (about their mean) together with each camera's three axes scaled
    by the centres' RMS spread, so that a degree of orientation and the matching arc of
    position weigh alike, and two cameras (collinear centres) still fix the rotation about
    their baseline.

    Parameters
    ----------
    cameras, reference : sequence of Camera, same length (>= 2), with poses

    Returns
    -------
    Q : ndarray of shape (3, 3)
        Rotation.
    p : ndarray of shape (3,), mm
        Translation: a world point ``X`` of ``cameras`` is ``Q @ X + p`` in ``reference``'s frame.
    """
    cameras, reference = list(cameras), list(reference)
    if len(cameras) != len(reference) or len(cameras) < 2:
        raise ValueError("reference: needs as many cameras as cameras, at least 2")
    c_from = np.array([c.center for c in cameras])
    c_to = np.array([c.center for c in reference])
    mean_from, mean_to = c_from.mean(axis=0), c_to.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((c_to - mean_to) ** 2, axis=1))))
    vectors_from = np.vstack([c_from - mean_from, *(spread * c.R for c in cameras)])
    vectors_to = np.vstack([c_to - mean_to, *(spread * c.R for c in reference)])
    rotation, _ = Rotation.align_vectors(vectors_to, vectors_from)
    Q = rotation.as_matrix()
    return Q, mean_to - Q @ mean_from


def _move_camera(camera: Camera, Q, p) -> Camera:
    """The camera after the world moves by ``X -> Q X + p``."""
    R = camera.R @ Q.T
    return camera.with_pose(R, camera.t - R @ p)


def align_cameras(cameras, reference):
    """``cameras`` moved by :func:`fit_rigid_frame` onto ``reference`` (a list of Camera)."""
    Q, p = fit_rigid_frame(cameras, reference)
    return [_move_camera(c, Q, p) for c in cameras]


# --- a recorded wand session: the calibration and the camera file it writes ------

#: What each ``timing`` does, in the words of the command's summary.
TIMING_TEXT = {
    "motion": "LEDs moved to each frame set's time by their image velocity (unsynchronised cameras)",
    "slow": f"only frame sets whose LEDs moved less than {SLOW_MOTION_PX:g} px between their exposures, "
            "pixels as measured",
    "as-is": "every frame set taken as one instant, pixels as measured (synchronised cameras)",
}


@dataclass(frozen=True, eq=False)
class WandRecordingCalibration:
    """Result of :func:`calibrate_wand_recording`.

    Attributes
    ----------
    cameras : list of Camera
        Every camera of the starting camera file, in its order: the IR cameras that saw the wand
        adjusted, with their entries (:func:`wand_camera_entries`) in ``extra``; the others (RGB
        cameras, IR cameras without a used observation: ``unseen``) as given.
    calibration : WandCalibration
        The bundle of the IR cameras that saw the wand.
    observations : WandObservations
        The LEDs' labelled centroids (of those cameras) the bundle used.
    wand_mm : float
        The wand length, mm.
    timing : str
        One of :data:`TIMINGS`.
    frame_errors : list of str
        One message per frame whose image could not be read (skipped).
    unseen : tuple of str
        IR cameras without an observation in the final bundle, kept as started.
    """

    cameras: list
    calibration: WandCalibration
    observations: WandObservations
    wand_mm: float
    timing: str
    frame_errors: list
    unseen: tuple

    def summary(self) -> dict:
        """The command's JSON: per camera ``reprojection_error_px`` (``before``, ``after``: RMS px,
        :class:`WandCalibration`), ``mean_error_px`` (the mean written as the camera's
        ``reprojection_error_px``), ``rotation_change_deg``, ``center_change_mm``, ``rows_used``;
        ``wand_length_error_mm`` (``median``, ``p95``), ``wand_mm``, ``poses_used``,
        ``poses_rejected``, ``frames`` (the observations' counts, ``unreadable``), ``timing``,
        ``timing_text``, ``steady_clock``, ``refine_intrinsics``, ``unseen``, ``unreadable_frames``."""
        entries = wand_camera_entries(self.calibration, self.observations, self.wand_mm, self.timing)
        cameras = {name: {"reprojection_error_px": entry["wand"]["reprojection_error_px"],
                          "mean_error_px": entry["reprojection_error_px"],
                          **{key: entry["wand"][key] for key in ("rotation_change_deg", "center_change_mm",
                                                                 "rows_used")}}
                   for name, entry in entries.items()}
        stats = self.observations.stats
        frames = {key: stats[key] for key in ("frames", "two_blob_frames", "cut_blob_frames", "groups",
                                              "kept_groups", "kept", "frames_per_camera", "kept_per_camera")
                  if key in stats}
        frames["unreadable"] = len(self.frame_errors)
        median, p95 = self.calibration.wand_length_error_mm
        return {"cameras": cameras, "wand_length_error_mm": {"median": median, "p95": p95},
                "wand_mm": self.wand_mm, "poses_used": self.calibration.n_poses_used,
                "poses_rejected": self.calibration.n_poses_rejected, "frames": frames,
                "timing": self.timing, "timing_text": TIMING_TEXT[self.timing],
                "steady_clock": dict(stats.get("steady_clock", {})),
                "refine_intrinsics": self.calibration.refine_intrinsics, "unseen": list(self.unseen),
                "unreadable_frames": list(self.frame_errors)}


def wand_camera_entries(result: WandCalibration, observations: WandObservations, wand_mm: float,
                        timing: str) -> dict:
    """What a wand calibration writes into each adjusted camera's entry of the camera file.

    Parameters
    ----------
    result : WandCalibration
    observations : WandObservations
        The observations ``result`` was computed from.
    wand_mm : float
        The wand length, mm.
    timing : str
        The ``timing`` of the calibration.

    Returns
    -------
    dict of camera name -> dict
        For every camera of ``result`` with a used observation: ``reprojection_error_px``, the
        mean pixel distance of its LEDs in the final bundle (the field the live loop reads as a
        camera's mean calibration residual, :func:`vreelab.optical.calibration_error_px`, as it
        reads ``calibrate extrinsics``' mean), and ``wand``: ``reprojection_error_px``
        (``before``, ``after``: RMS px, :class:`WandCalibration`), ``rotation_change_deg``,
        ``center_change_mm``, ``wand_mm``, ``wand_length_error_mm`` (``median``, ``p95``),
        ``rows_used``, ``poses_used``, ``timing``, ``refine_intrinsics``.
    """
    names = result.camera_names
    index = {name: k for k, name in enumerate(names)}
    cam_index = np.array([index[n] for n in observations.camera_names], np.intp)[observations.camera]
    used = np.asarray(result.observation_used, bool)
    distances = np.linalg.norm(result.residuals_px, axis=2)  # (N, 2) px
    median, p95 = result.wand_length_error_mm
    entries = {}
    for k, name in enumerate(names):
        mine = used & (cam_index == k)
        if not mine.any():
            continue
        entries[name] = {
            "reprojection_error_px": float(np.mean(distances[mine])),
            "wand": {
                "reprojection_error_px": {"before": float(result.reprojection_error_px_before[k]),
                                          "after": float(result.reprojection_error_px_after[k])},
                "rotation_change_deg": float(result.rotation_change_deg[k]),
                "center_change_mm": float(result.center_change_mm[k]),
                "wand_mm": float(wand_mm),
                "wand_length_error_mm": {"median": float(median), "p95": float(p95)},
                "rows_used": int(mine.sum()),
                "poses_used": result.n_poses_used,
                "timing": timing,
                "refine_intrinsics": result.refine_intrinsics,
            },
        }
    return entries


def check_wand_cameras(cameras, recorded) -> None:
    """Check that the starting cameras' IR cameras are a recording's IR cameras.

    Parameters
    ----------
    cameras : sequence of Camera
        The starting camera file.
    recorded : sequence of Camera
        The recording's cameras (its ``cameras.json``).

    Raises
    ------
    ValueError
        ``"cameras: ..."`` naming the IR cameras only one side has, or a camera whose image
        size differs from the recorded one, or one without a pose; fewer than 2 IR cameras.
    """
    ir = {c.name: c for c in cameras if c.role == "ir"}
    recorded_ir = {c.name: c for c in recorded if c.role == "ir"}
    extra = sorted(set(ir) - set(recorded_ir))
    missing = sorted(set(recorded_ir) - set(ir))
    if extra or missing:
        parts = []
        if extra:
            parts.append(f"IR cameras {extra} are not in the recording")
        if missing:
            parts.append(f"the recording's IR cameras {missing} are missing")
        raise ValueError(f"cameras: {'; '.join(parts)} (the recording has {sorted(recorded_ir)})")
    if len(ir) < 2:
        raise ValueError(f"cameras: a wand calibration needs at least 2 IR cameras, got {sorted(ir)}")
    for name, camera in ir.items():
        if tuple(camera.image_size) != tuple(recorded_ir[name].image_size):
            raise ValueError(f"cameras: camera {name!r} is {camera.image_size[0]}x{camera.image_size[1]} px, "
                             f"the recording's is {recorded_ir[name].image_size[0]}x"
                             f"{recorded_ir[name].image_size[1]} px")
        if not camera.has_pose:
            raise ValueError(f"cameras: camera {name!r} has no starting pose (R, t)")


def calibrate_wand_recording(recording, wand_mm: float, cameras=None, masks: dict | None = None, *,
                             timing: str = "motion", refine_intrinsics: bool = False,
                             progress=None) -> WandRecordingCalibration:
    """Wand calibration of a recorded wand session: observations, bundle, the camera file's cameras.

    The recording's IR frames give the LEDs' labelled centroids
    (:func:`vreelab.calibration.wand_observations`, with the starting cameras); one bundle
    adjustment (:func:`calibrate_wand`, the camera with the most observations held as the gauge)
    refines the IR cameras. A frame whose image cannot be read is skipped (``frame_errors``).

    Parameters
    ----------
    recording : vreelab.sources.Recording
        A wand session (:func:`vreelab.sources.read_recording`).
    wand_mm : float
        Distance between the wand's LEDs, mm (> 0).
    cameras : sequence of Camera, optional
        The starting camera file (IR cameras with poses, e.g. from the wall board; others are
        passed through). Default: the recording's cameras.
    masks : dict of camera name -> ndarray (H, W) bool, optional
        Filter masks, True where a pixel may be used (the interference reflections masked).
    timing : str
        One of :data:`TIMINGS` (:data:`TIMING_TEXT`).
    refine_intrinsics : bool
        Also refine fx, fy, cx, cy, k1, k2.
    progress : callable, optional
        ``progress(done, total)`` over the recording's IR frames.

    Returns
    -------
    WandRecordingCalibration

    Raises
    ------
    ValueError
        ``wand_mm: ...``, ``timing: ...``, ``cameras: ...`` (:func:`check_wand_cameras`) before any
        frame is read; ``frames: ...`` or ``observations: ...`` when the frames hold too few
        wand poses.
    """
    from ._wand_observations import wand_observations

    try:
        length = float(wand_mm)
    except (TypeError, ValueError):
        length = np.nan
    if not np.isfinite(length) or length <= 0:
        raise ValueError(f"wand_mm: the wand length must be a positive number of mm, got {wand_mm!r}")
    wand_mm = length
    if timing not in TIMINGS:
        raise ValueError(f"timing: expected one of {', '.join(TIMINGS)}, got {timing!r}")
    cameras = list(recording.cameras if cameras is None else cameras)
    check_wand_cameras(cameras, recording.cameras)
    ir = [c for c in cameras if c.role == "ir"]
    names = {c.name for c in ir}
    table = recording.frame_table
    ir_only = replace(recording, frame_table=table[table["camera"].isin(names)])  # no RGB image decoded
    total = len(ir_only.frame_table)
    errors: list = []

    def frames():
        done = 0
        for frame in ir_only.frames(errors=errors):
            yield frame
            done += 1
            if progress is not None:
                progress(done + len(errors), total)  # frames read or skipped

    def unread():
        if not errors:
            return ""
        return f"; {len(errors)} of {total} IR frames could not be read (first: {errors[0]})"

    try:
        observations = wand_observations(ir, frames(), masks)
    except ValueError as exc:
        if str(exc).startswith("frames:"):
            raise ValueError(f"{exc}{unread()}") from None
        raise
    if len(observations) == 0:
        raise ValueError("observations: no frame set in which two or more cameras saw both LEDs of the wand "
                         f"(of {observations.stats.get('frames', 0)} IR frames, "
                         f"{observations.stats.get('two_blob_frames', 0)} held exactly two blobs){unread()}")
    rows = np.bincount(observations.camera, minlength=len(observations.camera_names))
    by_name = dict(zip(observations.camera_names, rows, strict=True))
    # A camera without an observation has nothing to refine it (its pose would be free in the bundle):
    # it stays out and is kept as started.
    seen = [c for c in ir if by_name.get(c.name, 0) > 0]
    if len(seen) < 2:
        raise ValueError(f"observations: only {[c.name for c in seen]} saw both LEDs in frame sets of two or "
                         "more cameras")
    reference = int(np.argmax([by_name[c.name] for c in seen]))
    observations_seen = observations
    if len(seen) < len(ir):
        keep = np.array([by_name[n] > 0 for n in observations.camera_names])
        renumber = np.cumsum(keep) - 1
        kept_names = tuple(n for n, k in zip(observations.camera_names, keep, strict=True) if k)
        observations_seen = replace(observations, camera_names=kept_names,
                                    camera=renumber[observations.camera])
    result = calibrate_wand(seen, wand_mm, observations_seen, timing=timing,
                            refine_intrinsics=refine_intrinsics, reference_camera=reference)
    entries = wand_camera_entries(result, observations_seen, wand_mm, timing)
    adjusted = dict(zip(result.camera_names, result.cameras, strict=True))
    out = []
    for camera in cameras:
        entry = entries.get(camera.name) if camera.role == "ir" else None
        if entry is None:
            out.append(camera)
        else:
            out.append(replace(adjusted[camera.name], extra={**camera.extra, **entry}))
    unseen = tuple(c.name for c in ir if c.name not in entries)
    return WandRecordingCalibration(out, result, observations_seen, wand_mm, timing, errors, unseen)
