"""The default tracking volume (vreelab.optical.volume): what two cameras see between wall and rigs."""

import numpy as np
import pytest

from vreelab.camera import Camera, look_at, project_points
from vreelab.optical import check_volume, inside_volume, tracking_volume
from vreelab.sim.wall import build_cameras

# The simulator-wall box that was the correspondence default before the volume came from the cameras.
OLD_BOX = ((-1700.0, 1700.0), (-1700.0, 1600.0), (-20.0, 1500.0))
VOLUME_STEP = 100.0


def views(cameras, points):
    """How many cameras see each point, by the camera model's own projection (the truth here)."""
    points = np.asarray(points, float)
    count = np.zeros(points.shape[:-1], int)
    for camera in cameras:
        uv = project_points(camera, points)  # NaN behind the camera
        width, height = camera.image_size
        count += (uv[..., 0] >= -0.5) & (uv[..., 0] <= width - 0.5) & (uv[..., 1] >= -0.5) \
            & (uv[..., 1] <= height - 0.5)
    return count


@pytest.fixture(scope="module")
def sim_cameras():
    return [c.camera for c in build_cameras(include_rgb=False)]


@pytest.fixture(scope="module")
def sim_volume(sim_cameras):
    return tracking_volume(sim_cameras)


def test_two_cameras_analytic():
    # Two distortion-free cameras 1 m from the wall at x = -500 and +500, looking straight at
    # it; 100 px wide with f = 50 px: each sees a half-width equal to its distance s. Their
    # views overlap where s >= 500 mm (z <= 500), over x in [500 - s, s - 500] and
    # y in [-s, s]: at the volume's back (z = -20, s = 1020) x +-520 and y +-1020.
    K = [[50.0, 0, 49.5], [0, 50.0, 49.5], [0, 0, 1]]
    cameras = [Camera(name, K, np.zeros(5), (100, 100), *look_at((x, 0, 1000), (x, 0, 0)))
               for name, x in (("a", -500.0), ("b", 500.0))]
    step = 10.0
    volume = tracking_volume(cameras, margin_mm=20.0, step_mm=step)
    np.testing.assert_allclose(np.array(volume), [[-520, 520], [-1020, 1020], [-20, 500]], atol=step)
    # A point only one camera sees, and one behind the wall both see, lie outside.
    assert views(cameras, [[-1000.0, 0.0, 400.0]]) == 1
    assert not inside_volume([-1000.0, 0.0, 400.0], volume)
    assert views(cameras, [[0.0, 0.0, -200.0]]) == 2
    assert not inside_volume([0.0, 0.0, -200.0], volume)


def test_contains_every_point_two_cameras_see(sim_cameras, sim_volume):
    # Random points between the wall and the rigs: every one that two cameras see is inside.
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-3000, 3000, 100_000), rng.uniform(-4000, 4000, 100_000),
                              rng.uniform(0, 2400, 100_000)])
    seen = views(sim_cameras, points) >= 2
    assert seen.sum() > 10_000
    assert np.all(inside_volume(points[seen], sim_volume))
    # Some of them the old built-in box drops: above the wall's top (y > 1600) or far out (z > 1500).
    dropped_by_old = seen & ~inside_volume(points, OLD_BOX)
    assert dropped_by_old.sum() > 100


@pytest.mark.parametrize("point", [(0.0, 1700.0, 300.0), (0.0, -300.0, 1550.0)])
def test_keeps_points_the_old_box_dropped(sim_cameras, sim_volume, point):
    # A hand over the wall's top edge, a marker 1.55 m out from the wall: two cameras see it.
    assert views(sim_cameras, [point])[0] >= 2
    assert not inside_volume(point, OLD_BOX)
    assert inside_volume(point, sim_volume)


def test_x_1800_is_not_seen_by_two_cameras(sim_cameras, sim_volume):
    # 1.8 m right of the board's corner (0.3 m beyond the wall's edge): no two of the simulated
    # IR cameras see it at any height or depth, so neither box loses a marker there.
    y, z = np.meshgrid(np.arange(-3000, 3001, 50.0), np.arange(-20, 2500, 50.0), indexing="ij")
    points = np.stack([np.full_like(y, 1800.0), y, z], axis=-1)
    assert views(sim_cameras, points).max() <= 1
    assert not inside_volume(points, sim_volume).any()


def test_excludes_behind_the_wall_and_single_views(sim_cameras, sim_volume):
    behind = [0.0, 0.0, -100.0]  # every camera sees it, through the wall
    assert views(sim_cameras, [behind])[0] == 4
    assert not inside_volume(behind, sim_volume)
    single = [930.0, -1263.0, 2218.0]  # near the rigs, inside one camera's view only
    assert views(sim_cameras, [single])[0] == 1
    assert not inside_volume(single, sim_volume)
    # The back face is the wall plane less the margin; the front face no nearer than the rigs.
    assert sim_volume[2][0] == pytest.approx(-20.0)
    assert sim_volume[2][1] <= 2500.0


def test_step_changes_the_box_by_less_than_a_step(sim_cameras, sim_volume):
    fine = tracking_volume(sim_cameras, step_mm=50.0)
    np.testing.assert_allclose(np.array(fine), np.array(sim_volume), atol=50.0)


def test_inside_volume_shapes_and_nan():
    volume = ((0, 1), (0, 1), (0, 1))
    points = np.array([[[0.5, 0.5, 0.5], [1.0, 1.0, 1.0]], [[1.5, 0.5, 0.5], [np.nan, 0.5, 0.5]]])
    np.testing.assert_array_equal(inside_volume(points, volume), [[True, True], [False, False]])


@pytest.mark.parametrize("volume, field", [
    (((0, 1), (0, 1)), "volume"),
    (((0, 1), (0, 1), (2, 1)), "volume: z"),
    (((0, np.inf), (0, 1), (0, 1)), "finite"),
    ("box", "volume"),
])
def test_check_volume_names_the_problem(volume, field):
    with pytest.raises(ValueError, match=field):
        check_volume(volume)


def test_bad_cameras_and_parameters(sim_cameras):
    with pytest.raises(ValueError, match="cameras: 2 cameras"):
        tracking_volume(sim_cameras[:1])
    unposed = Camera("bare", sim_cameras[0].K, sim_cameras[0].dist, sim_cameras[0].image_size)
    with pytest.raises(ValueError, match="no extrinsics"):
        tracking_volume([sim_cameras[0], unposed])
    with pytest.raises(ValueError, match="step_mm"):
        tracking_volume(sim_cameras, step_mm=0.0)
    with pytest.raises(ValueError, match="margin_mm"):
        tracking_volume(sim_cameras, margin_mm=-1.0)


def test_cameras_that_do_not_face_a_wall_get_their_range():
    from vreelab.optical import MARKER_RADIUS_MM, MIN_MARKER_RADIUS_PX, camera_volume
    from vreelab.sim.scenes import triplet_markers, webcam_triplet

    cameras = webcam_triplet()  # the world is the first camera's frame, as in the real set
    volume = camera_volume(cameras)
    assert np.all(inside_volume(triplet_markers(200, seed=1, depth_mm=(400.0, 2000.0))[
        views(cameras, triplet_markers(200, seed=1, depth_mm=(400.0, 2000.0))) >= 2], volume))
    reach = 500.0 * MARKER_RADIUS_MM / MIN_MARKER_RADIUS_PX
    assert volume[2][1] <= reach + 400 + VOLUME_STEP  # no deeper than the marker's range allows
    assert not inside_volume([0.0, 0.0, 5000.0], volume)


def test_independent_wall_keeps_every_marker():
    from vreelab.optical import default_volume
    from vreelab.sim.scenes import independent_cameras, independent_markers

    cameras = independent_cameras()
    markers = independent_markers(12)
    assert np.all(views(cameras, markers) >= 2)
    assert np.all(inside_volume(markers, default_volume(cameras)))
    assert np.sum(~inside_volume(markers, OLD_BOX)) >= 4  # the simulator's box drops them
