import math

import cv2
import numpy as np
import pytest
from synthetic import REAL_SET_DIST, wall_rigs

from vreelab import calibration
from vreelab.calibration import BoardView, Checkerboard, WallBoard
from vreelab.camera import Camera, project_points, rotation_angle, triangulate_points
from vreelab.datasets import data_path
from vreelab.sim.boards import checkerboard_texture, render_texture, wall_board_texture
from vreelab.sources.images import read_gray

BOARD_9X6 = Checkerboard(9, 6, 25.0)
REAL_SET = data_path("calibration", "opencv-9x6-stereo")


@pytest.fixture(scope="module")
def real_views():
    """Detected boards of the real sample set: (left views, right views)."""
    out = []
    for side in ("left", "right"):
        paths = sorted(REAL_SET.glob(f"{side}*.jpg"))
        out.append(calibration.detect_checkerboard_views([read_gray(p) for p in paths], BOARD_9X6,
                                                         [p.name for p in paths]))
    return out


def reference_left():
    storage = cv2.FileStorage(str(REAL_SET / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K = storage.getNode("camera_matrix").mat()
    rms = storage.getNode("avg_reprojection_error").real()
    storage.release()
    return K, rms


# --- intrinsics on the real set --------------------------------------------------


def test_real_set_all_views_reproduce_opencv_reference(real_views):
    left, _ = real_views
    assert all(v.found for v in left) and len(left) == 13
    result = calibration.calibrate_intrinsics(left, (640, 480), max_view_error=None)
    K_ref, _ = reference_left()
    K = result.camera.K
    assert abs(K[0, 0] / K_ref[0, 0] - 1) < 1e-3
    assert np.hypot(K[0, 2] - K_ref[0, 2], K[1, 2] - K_ref[1, 2]) < 0.5
    assert result.dropped == () and len(result.views) == 13


def test_real_set_refinement_drops_left02_at_half_a_pixel(real_views):
    left, _ = real_views
    result = calibration.calibrate_intrinsics(left, (640, 480), max_view_error=0.5)
    assert result.dropped == ("left02.jpg",)
    first = dict(zip(result.rounds[0].names, result.rounds[0].per_view_errors, strict=True))
    assert 0.7 < first["left02.jpg"] < 1.0
    assert max(e for n, e in first.items() if n != "left02.jpg") < 0.3
    assert result.rms < 0.7 * result.rounds[0].rms
    assert max(result.per_view_errors.values()) < 0.5
    # The estimate moves as the data README describes (fx about 534.1, cy about 233.7).
    assert abs(result.camera.K[0, 0] - 534.1) < 0.5 and abs(result.camera.K[1, 2] - 233.7) < 0.5


def test_thesis_threshold_of_one_pixel_keeps_every_real_view(real_views):
    left, _ = real_views
    result = calibration.calibrate_intrinsics(left, (640, 480))
    assert result.dropped == () and len(result.rounds) == 1


def test_auto_window_removes_the_left02_artefact():
    paths = sorted(REAL_SET.glob("left*.jpg"))
    images = [read_gray(p) for p in paths]
    names = [p.name for p in paths]
    auto = calibration.detect_checkerboard_views(images, BOARD_9X6, names, subpix_window="auto")
    fixed = calibration.detect_checkerboard_views(images[1:2], BOARD_9X6, names[1:2])[0]
    assert fixed.name == "left02.jpg" == auto[1].name
    # The fixed window pulls only the corners at the row ends (next to the board's narrow
    # outer squares), by pixels; the inner corners agree to a tenth of a pixel.
    moved = np.linalg.norm(fixed.image_points - auto[1].image_points, axis=1).reshape(6, 9)
    assert moved[:, 0].min() > 1.0 and moved[:, 1:].max() < 0.2
    result = calibration.calibrate_intrinsics(auto, (640, 480), max_view_error=0.5)
    assert result.dropped == ()
    assert result.per_view_errors["left02.jpg"] < 0.3


def test_real_stereo_pair(real_views):
    left, right = real_views
    result = calibration.calibrate_stereo(left, right, (640, 480), max_view_error=None)
    assert result.rms < 0.6
    # The right camera sits to the right of the left one: x_r = R x_l + T with T mostly -x.
    assert result.T[0] < 0 and abs(result.T[0]) > 0.95 * np.linalg.norm(result.T)
    assert 70 < result.baseline_mm < 100
    np.testing.assert_allclose(result.cameras[0].R, np.eye(3))
    np.testing.assert_allclose(result.cameras[1].center, -result.R.T @ result.T)


def test_views_without_board_are_reported_by_name_and_too_few_views_fail():
    rng = np.random.default_rng(1)
    noise = [rng.integers(0, 255, (480, 640), dtype=np.uint8) for _ in range(2)]
    paths = sorted(REAL_SET.glob("left0*.jpg"))[:4]
    images = [read_gray(p) for p in paths] + noise
    names = [p.name for p in paths] + ["noise-a.png", "noise-b.png"]
    views = calibration.detect_checkerboard_views(images, BOARD_9X6, names)
    result = calibration.calibrate_intrinsics(views, (640, 480))
    assert result.not_found == ("noise-a.png", "noise-b.png")
    with pytest.raises(ValueError, match="found in 0 of 2 images"):
        calibration.calibrate_intrinsics(views[-2:], (640, 480))


# --- intrinsics and stereo on rendered boards with known truth -------------------


def _vga_camera(name="vga", R=None, t=None, dist=REAL_SET_DIST):
    K = np.array([[536.0, 0, 322.0], [0, 538.0, 244.0], [0, 0, 1]])
    return Camera(name, K, dist, (640, 480), R, t)


def _board_poses(n, rng):
    """Checkerboard poses in front of a camera at the origin looking along +z."""
    poses = []
    for _ in range(n):
        tilt = rng.uniform(-0.6, 0.6, 3) * [1, 1, 0.4]
        R, _ = cv2.Rodrigues(tilt)
        depth = rng.uniform(380, 620)
        center = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2), 1.0]) * depth
        # Place the board's centre (4 squares right, 2.5 down from corner 0) at `center`.
        t = center - R @ np.array([4 * 25.0, 2.5 * 25.0, 0.0])
        poses.append((R, t))
    return poses


def _render_views(camera, poses, rng):
    images = [render_texture(camera, checkerboard_texture(BOARD_9X6, R, t), background=90,
                             blur_sigma_px=0.7, noise_std=1.5, rng=rng) for R, t in poses]
    return calibration.detect_checkerboard_views(images, BOARD_9X6,
                                                 [f"pose{i}" for i in range(len(images))],
                                                 subpix_window="auto")


def test_rendered_checkerboards_recover_the_true_intrinsics():
    rng = np.random.default_rng(7)
    truth = _vga_camera(R=np.eye(3), t=np.zeros(3))
    views = _render_views(truth, _board_poses(14, rng), rng)
    assert sum(v.found for v in views) >= 12
    result = calibration.calibrate_intrinsics(views, (640, 480))
    K = result.camera.K
    np.testing.assert_allclose([K[0, 0], K[1, 1]], [truth.K[0, 0], truth.K[1, 1]], rtol=5e-3)
    assert np.hypot(*(K[:2, 2] - truth.K[:2, 2])) < 2.0
    # The lens model, not just its coefficients: rays over the image land within half a pixel
    # (a small principal-point offset trades against the board poses).
    estimated = Camera("est", K, result.camera.dist, (640, 480), np.eye(3), np.zeros(3))
    grid = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 15), np.linspace(-0.38, 0.38, 11)), -1)
    rays = np.concatenate([grid.reshape(-1, 2), np.ones((grid[..., 0].size, 1))], axis=1)
    delta = project_points(estimated, rays) - project_points(truth, rays)
    assert np.abs(delta).max() < 0.5
    assert result.rms < 0.2


def test_rendered_stereo_recovers_the_baseline_even_with_turned_corner_order():
    rng = np.random.default_rng(11)
    left_truth = _vga_camera("left", np.eye(3), np.zeros(3), dist=REAL_SET_DIST * 0.5)
    R_lr, _ = cv2.Rodrigues(np.array([0.01, -0.12, 0.005]))
    T_lr = np.array([-120.0, 3.0, 8.0])
    right_truth = _vga_camera("right", R_lr, T_lr, dist=REAL_SET_DIST * 0.5)
    poses = _board_poses(12, rng)
    left = _render_views(left_truth, poses, rng)
    right = _render_views(right_truth, poses, rng)
    # findChessboardCorners may start a view at the other end; do that to some right views.
    right = [BoardView(v.name, v.image_points[::-1], v.object_points, v.ids, True)
             if i % 3 == 0 and v.found else v for i, v in enumerate(right)]
    result = calibration.calibrate_stereo(left, right, (640, 480))
    assert abs(result.baseline_mm - np.linalg.norm(T_lr)) < 0.01 * np.linalg.norm(T_lr)
    assert rotation_angle(result.R @ R_lr.T) < math.radians(0.2)
    assert result.rms < 0.3


def test_rig_of_three_cameras_chains_a_camera_that_misses_the_reference():
    rng = np.random.default_rng(5)
    cams, views = [], []
    centers = [(-300.0, 0, 0), (0.0, 0, 0), (300.0, 0, 0)]
    for i, c in enumerate(centers):
        R, _ = cv2.Rodrigues(np.array([0.0, -0.3 * (i - 1), 0.0]))
        cams.append(_vga_camera(f"c{i}", R, -R @ np.array(c), dist=np.zeros(5)))
    object_points = BOARD_9X6.object_points()
    for k in range(8):
        R_b, _ = cv2.Rodrigues(rng.uniform(-0.3, 0.3, 3))
        t_b = np.array([rng.uniform(-150, 50), rng.uniform(-100, 0), rng.uniform(700, 900)])
        world = object_points @ R_b.T + t_b
        shot = []
        for i, cam in enumerate(cams):
            # Camera 2 never shares a shot with camera 0: the shots alternate.
            visible = not (i == 0 and k % 2) and not (i == 2 and k % 2 == 0)
            uv = project_points(cam, world) + rng.normal(0, 0.1, (len(world), 2))
            shot.append(BoardView(f"s{k}", uv, object_points, np.arange(len(uv)))
                        if visible else BoardView.not_found(f"s{k}"))
        views.append(shot)
    per_camera = [[views[k][i] for k in range(8)] for i in range(3)]
    intrinsic_only = [Camera(c.name, c.K, c.dist, c.image_size) for c in cams]
    rig = calibration.calibrate_rig(intrinsic_only, per_camera)
    assert rig.parent == {"c1": "c0", "c2": "c1"}
    for est, truth in zip(rig.cameras, cams, strict=True):
        # Poses are relative to camera 0.
        expected = truth.center - cams[0].center
        np.testing.assert_allclose(cams[0].R @ expected, est.center, atol=1.5)


# --- extrinsics against the ChArUco wall board -----------------------------------


@pytest.fixture(scope="module")
def wall_board_shots():
    """The wall board rendered into both rigs' portrait cameras (one upside down)."""
    rng = np.random.default_rng(3)
    board = WallBoard()
    texture = wall_board_texture(board)
    cameras = wall_rigs()
    images = [render_texture(c, texture, background=60, blur_sigma_px=0.6, noise_std=2.0,
                             gain=0.8, offset=20, rng=rng) for c in cameras]
    return board, cameras, images


def test_every_camera_gets_the_same_world_frame_from_the_wall_board(wall_board_shots):
    board, cameras, images = wall_board_shots
    estimated = []
    for truth, image in zip(cameras, images, strict=True):
        intrinsic_only = Camera(truth.name, truth.K, truth.dist, truth.image_size, rig=truth.rig)
        result = calibration.calibrate_extrinsics(intrinsic_only, image, board)
        assert len(result.view.ids) == (board.squares_x - 1) * (board.squares_y - 1)
        assert result.reprojection_error_px < 0.2
        # Origin (corner 0) and axes as seen from this camera agree with the truth.
        np.testing.assert_allclose(result.camera.t, truth.t, atol=2.0)
        assert rotation_angle(result.camera.R @ truth.R.T) < math.radians(0.15)
        estimated.append(result.camera)
    # Corner 0 seen by one camera of each rig triangulates to the world origin.
    corners = board.corner_points_world()
    uv = np.stack([project_points(c, corners) for c in cameras])
    for pair in ((0, 3), (1, 2), (0, 1)):
        points = triangulate_points([estimated[i] for i in pair], uv[list(pair)]).points
        assert np.linalg.norm(points[0]) < 3.0
        np.testing.assert_allclose(points, corners, atol=4.0)


def test_wall_board_world_frame_conventions():
    board = WallBoard()
    corners = board.corner_points_world()
    np.testing.assert_allclose(corners[0], [0, 0, 0])
    # x to the right along the first row, y up (later rows lie lower), z = 0 on the wall.
    np.testing.assert_allclose(corners[1], [board.square_mm, 0, 0])
    np.testing.assert_allclose(corners[board.squares_x - 1], [0, -board.square_mm, 0])
    assert np.all(corners[:, 2] == 0)


def test_extrinsics_without_the_board_fail_with_the_image_name():
    camera = wall_rigs()[0]
    blank = np.full((1920, 1080), 90, np.uint8)
    with pytest.raises(ValueError, match=r"shot\.png: wall board not found"):
        calibration.calibrate_extrinsics(camera, blank, image_name="shot.png")
    with pytest.raises(ValueError, match=r"shot\.png: image is 640x480"):
        calibration.calibrate_extrinsics(camera, np.zeros((480, 640), np.uint8),
                                         image_name="shot.png")


def test_board_parameters_are_validated():
    with pytest.raises(ValueError, match="pattern"):
        Checkerboard.from_pattern("9by6", 25)
    with pytest.raises(ValueError, match="square_mm"):
        Checkerboard(9, 6, -1)
    with pytest.raises(ValueError, match="marker_mm"):
        WallBoard(marker_mm=120)
    with pytest.raises(ValueError, match="dictionary"):
        WallBoard(dictionary="DICT_NOPE")
    with pytest.raises(ValueError, match="too few markers"):
        WallBoard(squares_x=12, squares_y=10, dictionary="DICT_4X4_50")
