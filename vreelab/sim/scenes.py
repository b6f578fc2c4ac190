"""The experiment scenes of the simulated wall, by name.

* ``resting-marker``: one marker at rest (thesis 6.2.1, 6.2.2: accuracy and jitter);
* ``platform-horizontal`` / ``platform-vertical``: a marker on the edge of the
  rotating platform of thesis 6.1 (Fig. 6.1a), circling in a horizontal
  (x-z) or vertical (x-y) plane (Fig. 6.5);
* ``climber``: a climber of simple solids with markers on both wrists and both
  feet, whose body occludes markers (thesis 6.4.1, Fig. 6.12);
* ``checkerboard``: the intrinsic checkerboard held at many poses in front of
  each camera (thesis 5.1.1, Fig. 5.7);
* ``wall-board``: the ChArUco wall board, one frame per camera (thesis 5.2.1,
  Fig. 5.19);
* ``empty``: the tracking area without markers, only ambient IR interference
  (thesis 5.2.1 "IR Interference Filtering");
* ``hand``: one hand in front of the wall that closes to a fist and opens fully,
  continuously, with its wrist marker (thesis 5.2.2, 6.5; the RGB view is
  :mod:`vreelab.sim.hand`).

Scenes with hands (``hand``, ``climber``) carry ``hands(t)``: the state of each
hand for the RGB camera's view (:class:`vreelab.sim.hand.HandState`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ..conventions import LIMBS
from .params import SimParameters

SCENES = ("resting-marker", "platform-horizontal", "platform-vertical", "climber",
          "checkerboard", "wall-board", "empty", "hand")


@dataclass(frozen=True, eq=False)
class Scene:
    """What a scene puts in front of the cameras.

    Attributes
    ----------
    name : str
    kind : str
        ``"markers"`` (tracking exposure), or ``"board"`` (calibration exposure).
    marker_names : tuple of str
    positions : callable
        ``positions(t)``, t of shape (T,) s -> (T, M, 3) world mm; None without markers.
    occlusion : callable or None
        ``occlusion(t, viewpoints)`` with viewpoints (C, 3) mm -> (C, M) bool, True where a
        marker is hidden from that camera centre at time t; t of shape (T,) gives (T, C, M)
        in one pass.
    climber : object or None
        The climber of the ``climber`` scene (its solids and joints, for drawing).
    hands : callable or None
        ``hands(t)``, t a scalar s -> dict ``"left"``/``"right"`` -> HandState (the climber's
        also takes t of shape (T,) and gives a list of T such dicts).
    """

    name: str
    kind: str
    marker_names: tuple = ()
    positions: Callable | None = None
    occlusion: Callable | None = None
    climber: object = None
    hands: Callable | None = None


def build_scene(name: str, params: SimParameters | None = None, seconds: float = 10.0,
                seed: int = 0) -> Scene:
    """The scene called ``name`` (one of :data:`SCENES`)."""
    params = params or SimParameters()
    if name == "resting-marker":
        point = np.asarray(params.resting_marker_mm, float)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise ValueError(f"resting_marker_mm: expected a finite (x, y, z) in mm, got "
                             f"{params.resting_marker_mm!r}")
        return Scene(name, "markers", ("marker",), _constant(point[None]))
    if name in ("platform-horizontal", "platform-vertical"):
        return Scene(name, "markers", ("marker",),
                     _platform(params, vertical=name.endswith("vertical")))
    if name == "climber":
        from .climber import Climber, occluded

        climber = Climber(duration_s=max(float(seconds), 1.0), seed=seed)

        def occlusion(t, viewpoints):
            viewpoints = np.asarray(viewpoints, float)
            solids, markers = climber.solids_and_markers(np.asarray(t, float))
            if np.ndim(t) == 0:
                return occluded(solids, markers, viewpoints)
            return np.array([occluded(s, m, viewpoints) for s, m in zip(solids, markers, strict=True)],
                            bool).reshape(len(solids), len(viewpoints), len(LIMBS))

        from .hand import climber_hands

        return Scene(name, "markers", LIMBS, climber.marker_positions, occlusion,
                     climber, hands=lambda t: climber_hands(climber, np.asarray(t, float)))
    if name in ("checkerboard", "wall-board"):
        return Scene(name, "board")
    if name == "empty":
        return Scene(name, "markers")
    if name == "hand":
        return _hand_scene(name)
    raise ValueError(f"scene: unknown scene {name!r} (known: {', '.join(SCENES)})")


def _hand_scene(name):
    from .hand import HandMotion

    motion = HandMotion()

    def positions(t):
        t = np.atleast_1d(np.asarray(t, float))
        return np.stack([motion.at(float(ti)).marker_mm for ti in t])[:, None, :]

    return Scene(name, "markers", ("left_hand",), positions,
                 hands=lambda t: {motion.side: motion.at(float(t))})


def _constant(points):
    def positions(t):
        t = np.atleast_1d(np.asarray(t, float))
        return np.broadcast_to(points, (len(t), *points.shape))

    return positions


def _platform(params: SimParameters, vertical: bool):
    platform = params.platform
    center = np.asarray(platform.center_mm, float)
    omega = platform.speed_mm_s / platform.radius_mm

    def positions(t):
        t = np.atleast_1d(np.asarray(t, float))
        a, b = platform.radius_mm * np.cos(omega * t), platform.radius_mm * np.sin(omega * t)
        zero = np.zeros_like(a)
        offset = np.stack([a, b, zero] if vertical else [a, zero, b], axis=-1)
        return (center + offset)[:, None, :]

    return positions


def checkerboard_poses(sim_camera, params: SimParameters, n: int, rng: np.random.Generator):
    """Poses (R, t) board -> world of the intrinsic board held in front of one camera.

    The board faces the camera at a random distance and tilt, placed so that it
    lands anywhere in the image (the corners of the image matter for distortion).
    """
    camera = sim_camera.camera
    boards = params.boards
    columns, rows = boards.checkerboard_pattern
    half = 0.5 * boards.checkerboard_square_mm * np.array([columns - 1, rows - 1, 0.0])
    width, height = camera.image_size
    poses = []
    for _ in range(n):
        depth = rng.uniform(*boards.checkerboard_distance_mm)
        # A target pixel for the board's centre, kept away from the edges by the board's size.
        board_px = camera.K[0, 0] * 2 * half[0] / depth
        margin_x = min(0.5 * width, 0.6 * board_px + 20)
        margin_y = min(0.5 * height, 0.6 * board_px + 20)
        u = rng.uniform(margin_x, width - margin_x)
        v = rng.uniform(margin_y, height - margin_y)
        ray = np.linalg.solve(camera.K, [u, v, 1.0])
        center_cam = ray / ray[2] * depth
        tilt, _ = cv2.Rodrigues(rng.uniform(-1, 1, 3) * np.array(
            [boards.checkerboard_tilt_rad, boards.checkerboard_tilt_rad, np.pi]))
        R_cam = tilt  # board axes in the camera frame
        t_cam = center_cam - R_cam @ half
        R_world = camera.R.T @ R_cam
        t_world = camera.R.T @ (t_cam - camera.t)
        poses.append((R_world, t_world))
    return poses
