"""Rendering planar calibration targets into a simulated camera.

A printed board is a texture on a plane in the world. Each output pixel is
traced back through the camera's lens model (undistorted to a ray), the ray is
intersected with the plane, and the texture is sampled there; pixels are
supersampled so that edges are anti-aliased as a real sensor integrates them.
This gives calibration images whose true cameras are known, so calibrating
from them can be checked against the truth (thesis 5.1.1, 5.2.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import RectBivariateSpline

from ..camera import Camera, project_points, undistort_points


@dataclass(frozen=True, eq=False)
class PlanarTexture:
    """A texture placed on a plane in the world.

    Attributes
    ----------
    image : ndarray of shape (H, W), uint8
        The printed pattern.
    origin : ndarray of shape (3,)
        World position of the texture's top-left pixel corner, mm.
    x_axis, y_axis : ndarray of shape (3,)
        World displacement of one texture pixel along its columns and rows, mm.
    """

    image: np.ndarray
    origin: np.ndarray
    x_axis: np.ndarray
    y_axis: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.x_axis, self.y_axis)
        return n / np.linalg.norm(n)


def wall_board_texture(board, px_per_mm: float = 2.0) -> PlanarTexture:
    """The ChArUco wall board hung upright on the wall (z = 0), its corner 0 at the origin.

    Parameters
    ----------
    board : vreelab.calibration.WallBoard
    px_per_mm : float
        Texture resolution.
    """
    margin_mm = board.square_mm / 2  # the white quiet zone of a printed board
    image = board.draw(px_per_mm, margin_mm=margin_mm)
    mm = 1.0 / px_per_mm
    # The board's outer top-left corner lies one square left of and above the origin.
    edge = board.square_mm + margin_mm
    origin = np.array([-edge, edge, 0.0])
    return PlanarTexture(image, origin, np.array([mm, 0, 0]), np.array([0, -mm, 0]))


def checkerboard_texture(board, R, t, px_per_square: int = 40, margin_squares: float = 1.0):
    """A checkerboard held in front of a camera at pose (R, t) board -> world.

    Parameters
    ----------
    board : vreelab.calibration.Checkerboard
    R : ndarray (3, 3), t : ndarray (3,)
        Board frame -> world (mm). The board frame has its first inner corner at
        the origin, x along the rows of corners, y along the columns, z = 0 on the board.
    px_per_square : int
    margin_squares : float
        White margin around the squares, in squares.

    Returns
    -------
    PlanarTexture
    """
    squares_x, squares_y = board.columns + 1, board.rows + 1
    margin = round(margin_squares * px_per_square)
    cells = (np.indices((squares_y, squares_x)).sum(axis=0) % 2 == 0)
    image = np.kron(np.where(cells, 0, 255), np.ones((px_per_square, px_per_square)))
    image = np.pad(image, margin, constant_values=255).astype(np.uint8)
    mm = board.square_mm / px_per_square
    R, t = np.asarray(R, float), np.asarray(t, float)
    # Texture pixel (0, 0) sits one square plus the margin before the first inner corner.
    corner0_offset = (board.square_mm + margin * mm) * np.array([-1.0, -1.0, 0.0])
    origin = R @ corner0_offset + t
    return PlanarTexture(image, origin, R[:, 0] * mm, R[:, 1] * mm)


def render_texture(
    camera: Camera,
    texture: PlanarTexture,
    *,
    background: int = 128,
    supersample: int = 3,
    blur_sigma_px: float = 0.0,
    noise_std: float = 0.0,
    gain: float = 1.0,
    offset: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Render a planar texture into a camera with its lens distortion.

    Parameters
    ----------
    camera : Camera
        With extrinsics; the output has its ``image_size``.
    texture : PlanarTexture
    background : int
        Grey level where the ray misses the texture.
    supersample : int
        Samples per pixel along each axis (box filter, like a sensor pixel).
    blur_sigma_px : float
        Gaussian blur of the optics, px.
    noise_std : float
        Standard deviation of additive Gaussian noise, grey levels.
    gain, offset : float
        Grey-level mapping ``gain * value + offset`` (for the dim IR view of a
        printed board, thesis Fig. 5.19).
    rng : numpy Generator, optional
        For the noise (required when ``noise_std > 0`` for reproducibility).

    Returns
    -------
    ndarray of shape (height, width), uint8
    """
    width, height = camera.image_size
    s = int(supersample)
    offsets = (np.arange(s) + 0.5) / s - 0.5
    x0, y0, x1, y1 = _texture_bounds(camera, texture)
    accumulated = np.zeros((y1 - y0, x1 - x0), np.float32)
    rows, cols = np.mgrid[y0:y1, x0:x1].astype(float)
    tex = texture.image.astype(np.float32)
    x_axis, y_axis = texture.x_axis, texture.y_axis
    basis = np.stack([x_axis, y_axis, texture.normal], axis=1)
    inverse_basis = np.linalg.inv(basis)
    to_local = camera.R @ inverse_basis.T
    local_origin = inverse_basis @ (camera.center - texture.origin)
    lens = _UndistortionGrid(camera, x0, y0, x1, y1) if accumulated.size else None
    for dy in offsets if accumulated.size else ():
        for dx in offsets:
            xy = lens(cols[0] + dx, rows[:, 0] + dy)
            x, y = xy[..., 0], xy[..., 1]
            # Ray-plane intersection in the texture's own coordinates: the ray (x, y, 1) in
            # the camera frame has the direction (x, y, 1) @ A there.
            dir_u = x * to_local[0, 0] + y * to_local[1, 0] + to_local[2, 0]
            dir_v = x * to_local[0, 1] + y * to_local[1, 1] + to_local[2, 1]
            dir_n = x * to_local[0, 2] + y * to_local[1, 2] + to_local[2, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                depth = -local_origin[2] / dir_n
            hit = np.isfinite(depth) & (depth > 0)
            map_x = np.where(hit, local_origin[0] - 0.5 + depth * dir_u, -10).astype(np.float32)
            map_y = np.where(hit, local_origin[1] - 0.5 + depth * dir_v, -10).astype(np.float32)
            accumulated += cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
    image = np.full((height, width), float(background), np.float32)
    image[y0:y1, x0:x1] = accumulated / (s * s)
    if blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur_sigma_px)
    image = gain * image + offset
    if noise_std > 0:
        if rng is None:
            raise ValueError("rng: a seeded numpy Generator is needed when noise_std > 0")
        image = image + rng.normal(0.0, noise_std, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _texture_bounds(camera: Camera, texture: PlanarTexture, pad: int = 4):
    """Pixel box (x0, y0, x1, y1) that holds the texture's image (the whole image if unsure)."""
    width, height = camera.image_size
    h, w = texture.image.shape[:2]
    edge = np.linspace(0.0, 1.0, 200)
    a = np.concatenate([edge * w, np.full_like(edge, w), edge[::-1] * w, np.zeros_like(edge)])
    b = np.concatenate([np.zeros_like(edge), edge * h, np.full_like(edge, h), edge[::-1] * h])
    outline = texture.origin + a[:, None] * texture.x_axis + b[:, None] * texture.y_axis
    uv = project_points(camera, outline)
    if not np.all(np.isfinite(uv)):
        return 0, 0, width, height
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + pad
    x0, x1 = int(np.clip(x0, 0, width)), int(np.clip(x1, 0, width))
    y0, y1 = int(np.clip(y0, 0, height)), int(np.clip(y1, 0, height))
    if x1 <= x0 or y1 <= y0:
        return 0, 0, 0, 0
    return x0, y0, x1, y1


class _UndistortionGrid:
    """Undistorted normalised coordinates over a pixel box: exact on a coarse grid, a
    bicubic spline in between (the lens model is smooth: at an 8 px step the spline errs by
    well under a thousandth of a pixel, even for a strong barrel lens)."""

    def __init__(self, camera: Camera, x0, y0, x1, y1, step: int = 8):
        xs = np.arange(x0 - 2 * step, x1 + 2 * step + 1, step, dtype=float)
        ys = np.arange(y0 - 2 * step, y1 + 2 * step + 1, step, dtype=float)
        table = undistort_points(camera, np.stack(np.meshgrid(xs, ys), axis=-1))
        self.splines = [RectBivariateSpline(ys, xs, table[..., k]) for k in range(2)]

    def __call__(self, u, v):
        """Normalised coordinates on the grid of columns ``u`` (W,) and rows ``v`` (H,): (H, W, 2)."""
        return np.stack([spline(v, u, grid=True) for spline in self.splines], axis=-1)
