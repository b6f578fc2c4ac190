"""Camera calibration: Zhang intrinsics with outlier-view removal, stereo and rig poses,
single-view extrinsics against the wall board.

Rebuilds thesis 3.1.2 ("Camera Calibration"), 5.1.1 ("Intrinsic Camera
Calibration", Fig. 5.7, 5.8) and 5.2.1 ("Extrinsic Camera Calibration"):

* intrinsics by Zhang's method (``cv2.calibrateCamera``) from checkerboard
  views with sub-pixel corners, the per-view mean reprojection error (mean
  pixel distance, as MATLAB's calibrator plots it), and the thesis' refinement:
  views whose mean error exceeds a threshold (1 px in the thesis) are dropped
  and the calibration is repeated;
* the relative pose of two or more cameras from simultaneous board views;
* the pose of each camera in the world frame from one view of the ChArUco
  board hung on the wall: the board's upper-left inner corner is the origin,
  x to the right, y up, z out of the wall. A ChArUco board is used instead of
  the thesis' plain checkerboard because ``findChessboardCorners`` does not
  return corners in a stable order, so portrait cameras of mirrored rigs could
  each pick a different origin; the marker ids fix the corner order.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera, reprojection_errors

#: Refinement threshold of thesis 5.1.1 step 5: views above 1 px mean error are dropped.
THESIS_MAX_VIEW_ERROR_PX = 1.0

#: Half size of cornerSubPix's window in OpenCV's calibration sample (winSize 11x11).
OPENCV_SUBPIX_WINDOW = 11

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3)


# --- boards ----------------------------------------------------------------------


@dataclass(frozen=True)
class Checkerboard:
    """A plain checkerboard for intrinsic calibration.

    Attributes
    ----------
    columns, rows : int
        Inner corners per row and per column (the real sample set is 9 x 6).
    square_mm : float
        Edge of one square, mm.
    """

    columns: int
    rows: int
    square_mm: float

    def __post_init__(self):
        if self.columns < 2 or self.rows < 2:
            raise ValueError(f"pattern: need at least 2x2 inner corners, got {self.columns}x{self.rows}")
        if not np.isfinite(self.square_mm) or self.square_mm <= 0:
            raise ValueError(f"square_mm: expected a positive size, got {self.square_mm}")

    @classmethod
    def from_pattern(cls, pattern: str, square_mm: float) -> Checkerboard:
        """Board from a pattern string such as ``"9x6"`` (inner corners)."""
        try:
            columns, rows = (int(v) for v in pattern.lower().split("x"))
        except ValueError:
            raise ValueError(f"pattern: expected COLUMNSxROWS such as 9x6, got {pattern!r}") from None
        return cls(columns, rows, float(square_mm))

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (self.columns, self.rows)

    def object_points(self) -> np.ndarray:
        """Corner positions on the board, shape (columns * rows, 3), mm, row by row, z = 0."""
        grid = np.mgrid[0 : self.columns, 0 : self.rows].T.reshape(-1, 2)
        return np.hstack([grid * self.square_mm, np.zeros((len(grid), 1))])


@dataclass(frozen=True)
class WallBoard:
    """The ChArUco board hung on the wall that defines the world frame.

    The default is 9 x 7 squares of 100 mm with 75 mm markers of the 4x4
    dictionary (900 x 700 mm, printable on A0): at the rigs' distance of
    2.5-3.5 m a C920 (f about 1360 px) sees a square as 40-55 px, above the
    about 20 px square the design asks for. The board's size matters for the
    world frame: on the simulated wall one view of a 560 x 400 mm board put
    the camera centres 2-8 mm off (true intrinsics), this board 1-3 mm.

    Attributes
    ----------
    squares_x, squares_y : int
        Squares along the board's width and height.
    square_mm, marker_mm : float
        Square edge and marker edge, mm.
    dictionary : str
        Name of a predefined ``cv2.aruco`` dictionary.
    """

    squares_x: int = 9
    squares_y: int = 7
    square_mm: float = 100.0
    marker_mm: float = 75.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"board: need at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker_mm < self.square_mm:
            raise ValueError(
                f"marker_mm: must be positive and smaller than square_mm ({self.square_mm}), "
                f"got {self.marker_mm}"
            )
        if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
            raise ValueError(f"dictionary: unknown ArUco dictionary {self.dictionary!r}")
        needed = (self.squares_x * self.squares_y) // 2
        if needed > _dictionary_size(self.dictionary):
            raise ValueError(f"dictionary: {self.dictionary} has too few markers for {needed}")

    @property
    def size_mm(self) -> tuple[float, float]:
        """(width, height) of the board, mm."""
        return (self.squares_x * self.square_mm, self.squares_y * self.square_mm)

    def cv2_board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object (cached per board)."""
        return _charuco_board(self)

    def corner_points_world(self) -> np.ndarray:
        """World position of every ChArUco corner by id, shape (M, 3), mm.

        Corner 0 is the upper-left inner corner (the world origin); x runs to
        the right along the board, y up, z out of the wall.
        """
        board_frame = np.asarray(self.cv2_board().getChessboardCorners(), dtype=float)
        return board_to_world(board_frame, self.square_mm)

    def draw(self, px_per_mm: float = 1.0, margin_mm: float = 0.0) -> np.ndarray:
        """The printable board as grey uint8, (H, W); ``margin_mm`` of white around it."""
        width, height = self.size_mm
        margin = round(margin_mm * px_per_mm)
        size = (round(width * px_per_mm) + 2 * margin, round(height * px_per_mm) + 2 * margin)
        return self.cv2_board().generateImage(size, marginSize=margin, borderBits=1)


def board_to_world(points: np.ndarray, square_mm: float) -> np.ndarray:
    """ChArUco board-frame points (OpenCV: origin at the outer top-left, y down, z into the
    wall) in the world frame (origin at the first inner corner, y up, z out), (..., 3) mm."""
    points = np.asarray(points, dtype=float)
    return np.stack(
        [points[..., 0] - square_mm, square_mm - points[..., 1], -points[..., 2]], axis=-1
    )


@functools.cache
def _charuco_board(board: WallBoard) -> cv2.aruco.CharucoBoard:
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    return cv2.aruco.CharucoBoard(
        (board.squares_x, board.squares_y), board.square_mm, board.marker_mm, dictionary
    )


def _dictionary_size(name: str) -> int:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]


# --- detection -------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BoardView:
    """One image's detected board corners.

    Attributes
    ----------
    name : str
        Name of the view (usually the image file name).
    image_points : ndarray of shape (N, 2)
        Sub-pixel corner positions, pixels.
    object_points : ndarray of shape (N, 3)
        The same corners on the board, mm.
    ids : ndarray of shape (N,)
        Corner ids, so that two cameras' views of one board can be matched.
    symmetric : bool
        True for a plain checkerboard, whose detected order may be rotated by
        180 degrees between views (``findChessboardCorners`` has no fixed origin).
    """

    name: str
    image_points: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray
    symmetric: bool = False

    @property
    def found(self) -> bool:
        """False for an image in which the board was not found (no points)."""
        return len(self.image_points) > 0

    @classmethod
    def not_found(cls, name: str) -> BoardView:
        """The view of an image in which the board was not found."""
        return cls(name, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, int))


def detect_checkerboard(
    image: np.ndarray, board: Checkerboard, subpix_window: int | str = OPENCV_SUBPIX_WINDOW
) -> np.ndarray | None:
    """Sub-pixel inner corners of a checkerboard, shape (N, 2) pixels, or None if not found.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8
    board : Checkerboard
    subpix_window : int or "auto"
        Half size of ``cv2.cornerSubPix``'s search window, px. The default 11
        is OpenCV's calibration sample's (and what its reference calibration of
        the real sample set used). ``"auto"`` takes 40 % of the smallest
        corner spacing in the image, so the window stays within the squares
        around its corner. A fixed window on a small or oblique board reaches
        past the outermost squares (printed narrower than the others on the
        sample set's board) into the board's edge and pulls the corners at
        the ends of the rows off by several pixels: that is what makes the
        sample set's ``left02`` its "outlier" view.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if not found:
        return None
    corners = np.asarray(corners, np.float32).reshape(-1, 1, 2)
    if subpix_window == "auto":
        half = int(np.clip(0.4 * corner_spacing(corners.reshape(-1, 2), board), 2, 30))
    elif isinstance(subpix_window, int | np.integer) and subpix_window >= 1:
        half = int(subpix_window)
    else:
        raise ValueError(f"subpix_window: expected a positive integer or 'auto', got {subpix_window!r}")
    corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(float)


def corner_spacing(corners: np.ndarray, board: Checkerboard) -> float:
    """Smallest distance between neighbouring corners, px; ``corners`` (N, 2) in board order."""
    grid = corners.reshape(board.rows, board.columns, 2)
    along_rows = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    along_columns = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    return float(min(along_rows.min(), along_columns.min()))


def detect_checkerboard_views(
    images, board: Checkerboard, names=None, subpix_window: int | str = OPENCV_SUBPIX_WINDOW
) -> list[BoardView]:
    """Detect the checkerboard in every image (a view without points where it was not found).

    Parameters
    ----------
    images : sequence of ndarray (H, W) uint8
    board : Checkerboard
    names : sequence of str, optional
        One name per image (default ``view0``, ``view1``, ...).
    subpix_window : int or "auto"
        See :func:`detect_checkerboard`.
    """
    images = list(images)
    names = list(names) if names is not None else [f"view{i}" for i in range(len(images))]
    if len(names) != len(images):
        raise ValueError(f"names: {len(names)} names for {len(images)} images")
    views: list[BoardView] = []
    object_points = board.object_points()
    for name, image in zip(names, images, strict=True):
        corners = detect_checkerboard(image, board, subpix_window)
        if corners is None:
            views.append(BoardView.not_found(name))
            continue
        views.append(
            BoardView(name, corners, object_points, np.arange(len(corners)), symmetric=True)
        )
    return views


def detect_wall_board(
    image: np.ndarray, board: WallBoard, camera: Camera | None = None
) -> BoardView | None:
    """ChArUco corners of the wall board with world coordinates, or None if too few.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3), uint8
    board : WallBoard
    camera : Camera, optional
        Intrinsics help the detector interpolate corners under lens distortion.

    Returns
    -------
    BoardView or None
        ``object_points`` in the world frame; None when fewer than 6 corners are found.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    detector = cv2.aruco.CharucoDetector(board.cv2_board())
    if camera is not None:
        params = detector.getCharucoParameters()
        params.cameraMatrix = camera.K
        params.distCoeffs = camera.dist
        detector.setCharucoParameters(params)
    corners, ids, _, _ = detector.detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    ids = ids.ravel().astype(int)
    corners = np.asarray(corners, np.float32).reshape(-1, 1, 2)
    corners = cv2.cornerSubPix(gray, corners, (3, 3), (-1, -1), _SUBPIX_CRITERIA)
    world = board.corner_points_world()[ids]
    return BoardView("wall-board", corners.reshape(-1, 2).astype(float), world, ids)


# --- intrinsics ------------------------------------------------------------------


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
    while True:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [v.object_points.astype(np.float32) for v in used],
            [v.image_points.astype(np.float32) for v in used],
            (width, height),
            None,
            None,
            flags=flags,
        )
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


# --- stereo and rig --------------------------------------------------------------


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
    err, *_, R, T, _, _ = cv2.stereoCalibrate(
        objects, points_a, points_b,
        cam_a.K.copy(), cam_a.dist.copy(), cam_b.K.copy(), cam_b.dist.copy(),
        cam_a.image_size,
        flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-10),
    )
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
        return sum(min(_angle(R, o[0]), _angle(R, o[1])) < 0.2 for o in options)

    reference = max((o[0] for o in options), key=agreement)
    chosen = []
    for vb, rotations in zip(views_b, options, strict=True):
        flip = _angle(reference, rotations[1]) < _angle(reference, rotations[0])
        chosen.append(_reversed_view(vb) if flip else vb)
    return chosen


def _angle(Ra, Rb) -> float:
    cos = (np.trace(Ra @ Rb.T) - 1) / 2
    return float(np.arccos(np.clip(cos, -1, 1)))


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


# --- extrinsics ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ExtrinsicCalibration:
    """Result of :func:`calibrate_extrinsics`.

    Attributes
    ----------
    camera : Camera
        The input camera with ``R``, ``t`` in the world frame.
    reprojection_error_px : float
        Mean pixel distance of the board's corners.
    view : BoardView
        The detected corners (``object_points`` in world mm).
    """

    camera: Camera
    reprojection_error_px: float
    view: BoardView


def calibrate_extrinsics(camera: Camera, image: np.ndarray, board: WallBoard | None = None,
                         *, image_name: str = "image") -> ExtrinsicCalibration:
    """Pose of a camera in the world frame from one view of the wall board (thesis 5.2.1).

    Parameters
    ----------
    camera : Camera
        Intrinsically calibrated.
    image : ndarray (H, W) or (H, W, 3), uint8
        One image of the ChArUco wall board.
    board : WallBoard, optional
        Default :class:`WallBoard`.
    image_name : str
        Used in the error message.

    Raises
    ------
    ValueError
        When the board is not found (fewer than 6 corners) in the image.
    """
    board = board or WallBoard()
    if image.shape[1] != camera.image_size[0] or image.shape[0] != camera.image_size[1]:
        raise ValueError(
            f"{image_name}: image is {image.shape[1]}x{image.shape[0]}, camera {camera.name!r} "
            f"is calibrated for {camera.image_size[0]}x{camera.image_size[1]}"
        )
    view = detect_wall_board(image, board, camera)
    if view is None:
        raise ValueError(f"{image_name}: wall board not found (fewer than 6 ChArUco corners)")
    view = BoardView(image_name, view.image_points, view.object_points, view.ids)
    ok, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, camera.K, camera.dist,
                                  flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError(f"{image_name}: no camera pose fits the detected board corners")
    rvec, tvec = cv2.solvePnPRefineLM(view.object_points, view.image_points, camera.K,
                                      camera.dist, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    posed = camera.with_pose(R, np.ravel(tvec))
    error = float(np.mean(reprojection_errors(posed, view.object_points, view.image_points)))
    return ExtrinsicCalibration(camera=posed, reprojection_error_px=error, view=view)
