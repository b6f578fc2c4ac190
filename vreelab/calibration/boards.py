"""Calibration boards and their detection (thesis 3.1.2 "Camera Calibration", 5.1.1, 5.2.1).

* :class:`Checkerboard`: the plain board of the intrinsic calibration (the thesis' and
  MATLAB's way; corner order does not matter for intrinsics);
* :class:`WallBoard`: the ChArUco board hung on the wall that defines the world frame:
  its upper-left inner corner is the origin, x to the right, y up, z out of the wall. A
  ChArUco board is used instead of the thesis' plain checkerboard because
  ``findChessboardCorners`` does not return corners in a stable order, so portrait
  cameras of mirrored rigs could each pick a different origin; the marker ids fix the
  corner order;
* :class:`BoardView`: one image's detected corners, found with sub-pixel accuracy by
  :func:`detect_checkerboard` and :func:`detect_wall_board`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera

#: Half size of cornerSubPix's window in OpenCV's calibration sample (winSize 11x11).
OPENCV_SUBPIX_WINDOW = 11

#: Range of a board square's side, mm: from a microscope target's 0.01 mm to 10 m, beyond any
#: wall. The physical boards lie inside it, and so does the range where OpenCV's calibration
#: (board points in float32 mm, fixed tolerances on its homographies) gives the same intrinsics
#: as at 25 mm (checked on the real 9x6 set from 1e-6 to 1e5 mm; 1e6 mm shifts fx by 4 %, 1e-30 mm
#: and 1e38 mm fail inside OpenCV).
MIN_SQUARE_MM = 0.01
MAX_SQUARE_MM = 10_000.0

#: ``findChessboardCorners`` refuses a pattern with fewer than 3 inner corners along a side
#: (calibinit.cpp: "Both width and height of the pattern should have bigger than 2").
MIN_PATTERN_CORNERS = 3

#: Smallest image side ``findChessboardCorners`` takes, px: its adaptive threshold's block is a
#: tenth of the smaller side rounded to an odd number, which must exceed 1 (thresh.cpp).
MIN_BOARD_IMAGE_PX = 15

#: ``cornerSubPix`` needs an image of at least ``2 * half + SUBPIX_MARGIN_PX`` px on each side
#: for a window of half size ``half`` (cornersubpix.cpp).
SUBPIX_MARGIN_PX = 5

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
        for value in (self.columns, self.rows):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"pattern: expected whole numbers of inner corners, got "
                                 f"{self.columns!r}x{self.rows!r}")
        if self.columns < MIN_PATTERN_CORNERS or self.rows < MIN_PATTERN_CORNERS:
            raise ValueError(f"pattern: need at least {MIN_PATTERN_CORNERS}x{MIN_PATTERN_CORNERS} inner "
                             f"corners (OpenCV's chessboard detector), got {self.columns}x{self.rows}")
        object.__setattr__(self, "square_mm", check_square_mm(self.square_mm, "square_mm"))

    @classmethod
    def from_pattern(cls, pattern: str, square_mm: float) -> Checkerboard:
        """Board from a pattern string such as ``"9x6"`` (inner corners)."""
        try:
            columns, rows = (int(v) for v in str(pattern).lower().split("x"))
        except ValueError:
            raise ValueError(f"pattern: expected COLUMNSxROWS such as 9x6, got {pattern!r}") from None
        return cls(columns, rows, square_mm)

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
    world frame: the larger the board in the image, the better one view fixes
    each camera's pose (checked on the simulated wall against a 560 x 400 mm board).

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
        for value in (self.squares_x, self.squares_y):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"board: expected whole numbers of squares, got "
                                 f"{self.squares_x!r}x{self.squares_y!r}")
        if self.squares_x < 3 or self.squares_y < 3:
            raise ValueError(f"board: need at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        object.__setattr__(self, "square_mm", check_square_mm(self.square_mm, "square_mm"))
        object.__setattr__(self, "marker_mm", check_square_mm(self.marker_mm, "marker_mm"))
        if not self.marker_mm < self.square_mm:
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


def check_square_mm(value, name: str = "square_mm") -> float:
    """``value`` as a float when it is a board square's (or marker's) side in
    [:data:`MIN_SQUARE_MM`, :data:`MAX_SQUARE_MM`] mm; else a ValueError naming ``name``."""
    try:
        size = float(value) if not isinstance(value, bool | str) else None
    except (TypeError, ValueError, OverflowError):
        size = None
    if size is None:
        raise ValueError(f"{name}: expected a size in mm, got {value!r}")
    if not MIN_SQUARE_MM <= size <= MAX_SQUARE_MM:
        raise ValueError(f"{name}: expected a size between {MIN_SQUARE_MM:g} and {MAX_SQUARE_MM:g} mm, "
                         f"got {value!r}")
    return size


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

    Raises
    ------
    ValueError
        Naming ``image`` or ``subpix_window`` when the board cannot be looked for in this
        image (:func:`check_checkerboard_image`).
    """
    gray = _gray_uint8(image)
    check_checkerboard_image((gray.shape[1], gray.shape[0]), board, subpix_window)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if not found:
        return None
    corners = np.asarray(corners, np.float32).reshape(-1, 1, 2)
    if subpix_window == "auto":
        # Within the squares around the corner, and within what cornerSubPix takes of the image.
        largest = (min(gray.shape) - SUBPIX_MARGIN_PX) // 2
        half = int(np.clip(0.4 * corner_spacing(corners.reshape(-1, 2), board), 2, min(30, largest)))
    else:
        half = int(subpix_window)
    corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(float)


def check_checkerboard_image(image_size, board: Checkerboard,
                             subpix_window: int | str = OPENCV_SUBPIX_WINDOW) -> None:
    """Check that a board can be looked for in an image of ``image_size``, before detection.

    Parameters
    ----------
    image_size : (width, height), px
    board : Checkerboard
    subpix_window : int or "auto"
        See :func:`detect_checkerboard`.

    Raises
    ------
    ValueError
        ``"image: ..."`` for an image smaller than OpenCV's detector takes
        (:data:`MIN_BOARD_IMAGE_PX`) or than the board's squares at one pixel each (a square
        smaller than a pixel is not resolved); ``"subpix_window: ..."`` for a window that is
        not a positive whole number or ``"auto"``, or is too large for ``cornerSubPix`` on this
        image (:data:`SUBPIX_MARGIN_PX`).
    """
    if isinstance(subpix_window, bool) or not (
            subpix_window == "auto" if isinstance(subpix_window, str)
            else isinstance(subpix_window, int | np.integer) and subpix_window >= 1):
        raise ValueError(f"subpix_window: expected a positive integer or 'auto', got {subpix_window!r}")
    width, height = (int(v) for v in image_size)
    if min(width, height) < MIN_BOARD_IMAGE_PX:
        raise ValueError(f"image: {width}x{height} px is too small to find a board in (OpenCV's "
                         f"chessboard detector needs at least {MIN_BOARD_IMAGE_PX} px on each side)")
    short, long = sorted(board.pattern_size)
    if min(width, height) < short + 1 or max(width, height) < long + 1:
        raise ValueError(f"image: {width}x{height} px is smaller than the board's {board.columns + 1}x"
                         f"{board.rows + 1} squares at one pixel each")
    if subpix_window != "auto" and min(width, height) < 2 * int(subpix_window) + SUBPIX_MARGIN_PX:
        raise ValueError(f"subpix_window: a half size of {int(subpix_window)} px needs an image of at "
                         f"least {2 * int(subpix_window) + SUBPIX_MARGIN_PX} px on each side "
                         f"(cv2.cornerSubPix), got {width}x{height}")


def _gray_uint8(image) -> np.ndarray:
    """A grey (H, W) or BGR (H, W, 3) uint8 image as grey; ValueError naming ``image`` otherwise."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"image: expected a grey (H, W) or colour (H, W, 3) uint8 image, got dtype "
                         f"{image.dtype} and shape {image.shape}")
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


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

    Raises
    ------
    ValueError
        ``"<name>: <what is wrong>"`` for an image the board cannot be looked for in
        (:func:`check_checkerboard_image`).
    """
    images = list(images)
    names = list(names) if names is not None else [f"view{i}" for i in range(len(images))]
    if len(names) != len(images):
        raise ValueError(f"names: {len(names)} names for {len(images)} images")
    views: list[BoardView] = []
    object_points = board.object_points()
    for name, image in zip(names, images, strict=True):
        try:
            corners = detect_checkerboard(image, board, subpix_window)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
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
