"""Synthetic cameras with known truth, shared by the tests."""

import math

import numpy as np

from vreelab.camera import Camera, look_at

#: A Logitech C920 at 1920x1080: 78 degree diagonal field of view (datasheet).
C920_FOCAL_PX = (math.hypot(1920, 1080) / 2) / math.tan(math.radians(78 / 2))

#: The real sample set's left-camera distortion (strong barrel with a large k3).
REAL_SET_DIST = np.array([-0.2651, -0.0467, 0.00183, -0.00031, 0.2523])

C920_DIST = np.array([0.08, -0.2, 0.001, -0.0005, 0.1])


def portrait_c920(name, center, target, roll=0.0, rig="", dist=C920_DIST):
    """A C920 turned to portrait (1080 x 1920), as in the thesis' rigs; ``roll`` turns it
    further about its optical axis (pi: mounted upside down)."""
    K = np.array([[C920_FOCAL_PX, 0, 540.0], [0, C920_FOCAL_PX, 960.0], [0, 0, 1]])
    R, t = look_at(center, target, roll=roll)
    return Camera(name, K, dist, (1080, 1920), R, t, rig=rig)


def wall_rigs(target=(240.0, -160.0, 0.0)):
    """Two mirrored rigs 2.5 m in front of the wall, each a high and a low portrait camera
    2 m apart, tilted inwards; ``right-high`` is turned sideways on its mount and
    ``right-low`` mounted upside down, so that frames are seen in every orientation."""
    return [
        portrait_c920("left-high", (-1200, 1000, 2500), target, rig="left"),
        portrait_c920("left-low", (-1200, -1000, 2500), target, rig="left"),
        portrait_c920("right-high", (1700, 1000, 2500), target, roll=-math.pi / 2, rig="right"),
        portrait_c920("right-low", (1700, -1000, 2500), target, roll=math.pi, rig="right"),
    ]


def wall_board_shots(folder, seed=9):
    """A camera file of both rigs (intrinsics only) and one rendered wall-board image per camera.

    Returns
    -------
    truth : list of Camera
        The rigs' true cameras (with their poses).
    cams_file : Path
        ``folder/cams.json``, the cameras without poses.
    images : list of Path
        One PNG per camera, in the file's order.
    """
    import cv2

    from vreelab.calibration import WallBoard
    from vreelab.camera import save_cameras
    from vreelab.sim.boards import render_texture, wall_board_texture

    rng = np.random.default_rng(seed)
    texture = wall_board_texture(WallBoard())
    truth = wall_rigs()
    images = []
    for cam in truth:
        path = folder / f"{cam.name}.png"
        cv2.imwrite(str(path), render_texture(cam, texture, background=70, blur_sigma_px=0.6,
                                              noise_std=2.0, rng=rng))
        images.append(path)
    cams_file = folder / "cams.json"
    save_cameras(cams_file, [Camera(c.name, c.K, c.dist, c.image_size, rig=c.rig) for c in truth])
    return truth, cams_file, images
