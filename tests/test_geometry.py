import json
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from synthetic import REAL_SET_DIST, portrait_c920, wall_rigs

from vreelab.camera import (
    Camera,
    SensorTiming,
    exposure_time,
    load_cameras,
    look_at,
    project_points,
    project_points_jacobian,
    reprojection_errors,
    save_cameras,
    triangulate_points,
    triangulation_covariance,
    undistort_points,
    world_to_camera,
)

RNG_SEED = 20180601


def wall_points(n, rng):
    """Points in the climbing volume in front of the wall, mm."""
    return np.column_stack([
        rng.uniform(-1200, 1700, n), rng.uniform(-1400, 1200, n), rng.uniform(50, 600, n)
    ])


def test_projection_matches_opencv():
    rng = np.random.default_rng(RNG_SEED)
    cam = portrait_c920("c", (-1200, 1000, 2500), (240, -160, 0), dist=REAL_SET_DIST * 0.3)
    points = wall_points(500, rng)
    rvec, _ = cv2.Rodrigues(cam.R)
    expected, _ = cv2.projectPoints(points, rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(project_points(cam, points), expected.reshape(-1, 2), atol=1e-8)


def test_points_behind_the_camera_do_not_project():
    cam = portrait_c920("c", (0, 0, 2500), (0, 0, 0))
    uv = project_points(cam, [[0, 0, 3000.0], [0, 0, 0.0]])
    assert np.all(np.isnan(uv[0])) and np.all(np.isfinite(uv[1]))


def test_undistortion_converges_where_opencv_default_stops_early():
    # The real sample set's camera: strong barrel distortion.
    K = np.array([[536.07, 0, 342.37], [0, 536.02, 235.54], [0, 0, 1]])
    cam = Camera("real", K, REAL_SET_DIST, (640, 480))
    grid = np.stack(np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25)), -1).reshape(-1, 2)
    xy = undistort_points(cam, grid)
    # Distorting the result again must give back the pixels.
    rvec = tvec = np.zeros(3)
    back, _ = cv2.projectPoints(np.column_stack([xy, np.ones(len(xy))]), rvec, tvec, K, cam.dist)
    ours = np.abs(back.reshape(-1, 2) - grid).max()
    opencv = cv2.undistortPoints(grid.reshape(-1, 1, 2), K, cam.dist).reshape(-1, 2)
    back_cv, _ = cv2.projectPoints(np.column_stack([opencv, np.ones(len(xy))]), rvec, tvec, K,
                                   cam.dist)
    theirs = np.abs(back_cv.reshape(-1, 2) - grid).max()
    assert ours < 1e-9
    assert theirs > 1e-3  # why we iterate ourselves
    np.testing.assert_array_equal(np.isnan(undistort_points(cam, [[np.nan, 1.0]])), [[True, True]])


def test_triangulation_is_exact_without_noise_for_any_subset_of_cameras():
    rng = np.random.default_rng(RNG_SEED)
    cameras = wall_rigs()
    points = wall_points(2000, rng)
    uv = np.stack([project_points(c, points) for c in cameras])
    # Each point is seen by a random subset of at least two cameras.
    seen = rng.random((4, len(points))) < 0.6
    seen[rng.integers(0, 4, len(points)), np.arange(len(points))] = True
    seen[(rng.integers(1, 4, len(points)) + np.argmax(seen, 0)) % 4, np.arange(len(points))] = True
    uv[~seen] = np.nan
    result = triangulate_points(cameras, uv)
    assert np.all(result.n_views >= 2)
    np.testing.assert_allclose(result.points, points, atol=1e-6)
    assert np.nanmax(result.errors_px) < 1e-6
    assert np.all(np.isnan(result.errors_px[~seen]))


def test_one_camera_of_each_rig_triangulates():
    rng = np.random.default_rng(RNG_SEED + 1)
    left_high, _, _, right_low = wall_rigs()
    points = wall_points(200, rng)
    uv = np.stack([project_points(c, points) for c in (left_high, right_low)])
    result = triangulate_points([left_high, right_low], uv)
    np.testing.assert_allclose(result.points, points, atol=1e-6)


def test_fewer_than_two_views_give_nan():
    cameras = wall_rigs()[:2]
    point = np.array([100.0, 200.0, 300.0])
    uv = np.stack([project_points(c, point) for c in cameras])
    uv[1] = np.nan
    result = triangulate_points(cameras, uv)
    assert result.n_views == 1
    assert np.all(np.isnan(result.points))


def _predicted_covariance(cameras, point, sigma_px):
    """First-order error propagation: (J^T J)^-1 sigma^2 with J the stacked pixel Jacobian."""
    jac = []
    for cam in cameras:
        h = 1e-3
        cols = [(project_points(cam, point + h * e) - project_points(cam, point - h * e)) / (2 * h)
                for e in np.eye(3)]
        jac.append(np.column_stack(cols))
    jac = np.vstack(jac)
    return np.linalg.inv(jac.T @ jac) * sigma_px**2


@pytest.mark.parametrize("sigma_px", [0.2, 0.5, 1.0])
def test_error_with_pixel_noise_follows_error_propagation(sigma_px):
    rng = np.random.default_rng(RNG_SEED + 2)
    cameras = wall_rigs()[:2]  # one rig: the thesis' stereo pair
    point = np.array([300.0, 100.0, 200.0])
    trials = 4000
    uv = np.stack([np.repeat(project_points(c, point)[None], trials, 0) for c in cameras])
    uv += rng.normal(0.0, sigma_px, uv.shape)
    result = triangulate_points(cameras, uv)
    measured = np.cov((result.points - point).T)
    predicted = _predicted_covariance(cameras, point, sigma_px)
    np.testing.assert_allclose(triangulation_covariance(cameras, point, sigma_px), predicted, rtol=1e-5)
    # Per-axis standard deviations agree within 5 % (Monte Carlo: about 1.1 % standard error).
    np.testing.assert_allclose(np.sqrt(np.diag(measured)), np.sqrt(np.diag(predicted)), rtol=0.05)
    # The estimate is unbiased to well below its spread.
    bias = np.abs(result.points.mean(axis=0) - point)
    assert np.all(bias < 4 * np.sqrt(np.diag(predicted) / trials) + 0.02 * sigma_px)


def test_refinement_lowers_the_reprojection_error_of_the_linear_estimate():
    rng = np.random.default_rng(RNG_SEED + 3)
    cameras = wall_rigs()
    points = wall_points(500, rng)
    uv = np.stack([project_points(c, points) for c in cameras]) + rng.normal(0, 1.0, (4, 500, 2))
    linear = triangulate_points(cameras, uv, refine=False)
    refined = triangulate_points(cameras, uv)
    cost_linear = np.nansum(linear.errors_px**2, axis=0)
    cost_refined = np.nansum(refined.errors_px**2, axis=0)
    assert np.all(cost_refined <= cost_linear + 1e-9)
    assert cost_refined.sum() < 0.99 * cost_linear.sum()


@settings(max_examples=60, deadline=None)
@given(
    yaw=st.floats(-0.6, 0.6), pitch=st.floats(-0.5, 0.5), roll=st.floats(-math.pi, math.pi),
    distance=st.floats(800, 6000), x=st.floats(-500, 500), y=st.floats(-500, 500),
    z=st.floats(0, 800),
)
def test_property_project_then_triangulate_recovers_the_point(yaw, pitch, roll, distance, x, y, z):
    point = np.array([x, y, z])
    cams = []
    for k, side in enumerate((-1, 1)):
        direction = np.array([math.sin(yaw + 0.4 * side), math.sin(pitch), math.cos(yaw + 0.4 * side)])
        center = point + distance * direction / np.linalg.norm(direction)
        R, t = look_at(center, point, roll=roll)
        cams.append(Camera(f"c{k}", [[1360, 0, 540], [0, 1360, 960], [0, 0, 1]], [0.05, -0.1, 0, 0, 0],
                           (1080, 1920), R, t))
    uv = np.stack([project_points(c, point) for c in cams])
    result = triangulate_points(cams, uv)
    np.testing.assert_allclose(result.points, point, atol=1e-6 * max(1.0, distance / 1000))


def test_look_at_centres_the_target_and_portrait_turns_the_image():
    cam = portrait_c920("c", (-1200, 1000, 2500), (240, -160, 0))
    np.testing.assert_allclose(project_points(cam, [240, -160, 0]), [540, 960], atol=1e-9)
    np.testing.assert_allclose(cam.center, [-1200, 1000, 2500], atol=1e-9)
    # Upright: world "up" points up the image (-y).
    up = world_to_camera(cam, [240, -160 + 100, 0]) - world_to_camera(cam, [240, -160, 0])
    assert -up[1] > 0.9 * np.linalg.norm(up)
    # Rolled by +90 degrees: world "up" points to the image's left.
    rolled = portrait_c920("r", (-1200, 1000, 2500), (240, -160, 0), roll=math.pi / 2)
    up = world_to_camera(rolled, [240, -60, 0]) - world_to_camera(rolled, [240, -160, 0])
    assert -up[0] > 0.9 * np.linalg.norm(up)
    turned = portrait_c920("d", (-1200, 1000, 2500), (240, -160, 0), roll=-math.pi / 2)
    up = world_to_camera(turned, [240, -60, 0]) - world_to_camera(turned, [240, -160, 0])
    assert up[0] > 0.9 * np.linalg.norm(up)


def test_reprojection_errors_is_pixel_distance():
    cam = portrait_c920("c", (0, 0, 2500), (0, 0, 0))
    uv = project_points(cam, [[0, 0, 0], [10, 0, 0]]) + np.array([[3.0, 4.0], [0.0, 0.0]])
    np.testing.assert_allclose(reprojection_errors(cam, [[0, 0, 0], [10, 0, 0]], uv), [5.0, 0.0],
                               atol=1e-9)


# --- camera file -----------------------------------------------------------------


def test_camera_file_round_trip(tmp_path):
    cameras = wall_rigs()
    cameras.append(Camera("rgb-left", cameras[0].K, cameras[0].dist, (1920, 1080), role="rgb"))
    path = tmp_path / "cams.json"
    save_cameras(path, cameras)
    loaded = load_cameras(path)
    assert [c.name for c in loaded] == [c.name for c in cameras]
    for a, b in zip(cameras, loaded, strict=True):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        assert a.image_size == b.image_size and a.rig == b.rig and a.role == b.role
        assert a.has_pose == b.has_pose
        if a.has_pose:
            np.testing.assert_array_equal(a.R, b.R)
            np.testing.assert_array_equal(a.t, b.t)
    data = json.loads(path.read_text())
    assert data["version"] == 1 and data["units"] == "mm"
    assert "R" not in data["cameras"][-1]


def test_sensor_timing_survives_the_camera_file(tmp_path):
    timing = SensorTiming(readout="columns-reversed", line_time_s=3.1e-5, exposure_s=0.004,
                          timestamp_offset_s=-0.012)
    camera = replace(wall_rigs()[0], timing=timing, extra={"mask": "left-high.png"})
    path = tmp_path / "cams.json"
    save_cameras(path, [camera, wall_rigs()[1]])
    loaded = load_cameras(path)
    assert loaded[0].timing == timing and loaded[0].extra == {"mask": "left-high.png"}
    assert loaded[1].timing is None
    # the time of a pixel: line k of a reversed column readout is column width-1-k
    t = exposure_time(loaded[0], 10.0, [[camera.image_size[0] - 1, 5.0], [0.0, 5.0]])
    start = 10.0 + 0.012 + 0.5 * 0.004
    np.testing.assert_allclose(t, [start, start + (camera.image_size[0] - 1) * 3.1e-5])


def _broken(tmp_path, mutate):
    path = tmp_path / "cams.json"
    save_cameras(path, wall_rigs()[:2])
    data = json.loads(path.read_text())
    mutate(data)
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["cameras"][1].pop("K"), "cameras[1].K: missing"),
        (lambda d: d["cameras"][0].update(K=[[1, 0, 0], [0, 1, 0]]), "cameras[0].K: expected shape"),
        (lambda d: d["cameras"][0].update(dist=[0.1, 0.2, 0.3]), "cameras[0].dist"),
        (lambda d: d["cameras"][1]["t"].__setitem__(2, float("nan")), "cameras[1].t: contains a non-finite"),
        (lambda d: d["cameras"][0]["R"][0].__setitem__(0, "x"), "cameras[0].R: expected numbers"),
        (lambda d: d["cameras"][0].pop("t"), "cameras[0].t: missing"),
        (lambda d: d["cameras"][0]["R"].__setitem__(0, [2.0, 0.0, 0.0]), "cameras[0].R: not a rotation"),
        (lambda d: d.pop("version"), "version: missing"),
        (lambda d: d.update(version=7), "version: unsupported"),
        (lambda d: d.update(cameras=[]), "cameras: missing or empty"),
        (lambda d: d["cameras"][1].update(name="left-high"), "cameras[1].name: duplicate"),
        (lambda d: d["cameras"][0].update(image_size=[1080]), "cameras[0].image_size"),
        (lambda d: d["cameras"][1].update(readout="diagonal"), "cameras[1].readout: expected one of"),
        (lambda d: d["cameras"][0].update(line_time_s="fast"), "cameras[0].line_time_s: expected a finite"),
        (lambda d: d["cameras"][0].update(exposure_s=-0.01), "cameras[0].exposure_s: must not be negative"),
    ],
)
def test_camera_file_errors_name_the_file_and_the_field(tmp_path, mutate, field):
    path = _broken(tmp_path, mutate)
    with pytest.raises(ValueError) as info:
        load_cameras(path)
    message = str(info.value)
    assert message.startswith(str(path)) and field in message
    assert "\n" not in message


def test_truncated_and_missing_camera_files(tmp_path):
    path = tmp_path / "cams.json"
    save_cameras(path, wall_rigs())
    path.write_text(path.read_text()[:200])
    with pytest.raises(ValueError, match=r"cams\.json: not valid JSON"):
        load_cameras(path)
    with pytest.raises(ValueError, match=r"nothing\.json: cannot read"):
        load_cameras(tmp_path / "nothing.json")


def test_projection_jacobian_matches_finite_differences():
    rng = np.random.default_rng(RNG_SEED + 4)
    cam = portrait_c920("c", (-1200, 1000, 2500), (240, -160, 0), dist=REAL_SET_DIST * 0.3)
    points = wall_points(50, rng)
    uv, jac = project_points_jacobian(cam, points)
    np.testing.assert_allclose(uv, project_points(cam, points))
    h = 1e-3
    numeric = np.stack([(project_points(cam, points + h * e) - project_points(cam, points - h * e))
                        / (2 * h) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-9)


def test_shipped_luo3cam_camera_file_agrees_with_the_sets_own_files():
    from vreelab.datasets import data_path, luo3cam_cameras

    shipped = load_cameras(data_path("ir", "luo-3cam", "cameras.json"))
    converted = luo3cam_cameras()
    assert [c.name for c in shipped] == [c.name for c in converted]
    for a, b in zip(shipped, converted, strict=True):
        np.testing.assert_allclose(a.K, b.K)
        np.testing.assert_allclose(a.dist, b.dist)
        np.testing.assert_allclose(a.R, b.R)
        np.testing.assert_allclose(a.t, b.t)
    # Poses in mm: the second camera sits some 100-1000 mm from the first.
    assert 100 < np.linalg.norm(converted[1].center - converted[0].center) < 1000
