"""The compiled kernels of the filters and the correspondence against their definitions."""

import math

import cv2
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from vreelab.camera import Camera, look_at, project_points_jacobian, triangulate_points, undistort_points
from vreelab.optical import KalmanParameters, MarkerFilter, process_noise, transition_matrix
from vreelab.optical._filter_kernels import (
    combine,
    imm_propagate,
    pixel_distance,
    pixel_update,
    project_point,
)
from vreelab.optical._geometry_kernels import stack_cameras, triangulate, undistort


def random_camera(rng, name="c"):
    """A portrait C920-like camera about 2.5 m from the wall with a random pose and distortion."""
    K = np.array([[rng.uniform(1200, 1500), 0.0, rng.uniform(500, 580)],
                  [0.0, rng.uniform(1200, 1500), rng.uniform(920, 1000)], [0.0, 0.0, 1.0]])
    dist = np.array([rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.2), rng.uniform(-2e-3, 2e-3),
                     rng.uniform(-2e-3, 2e-3), rng.uniform(-0.05, 0.05)])
    center = np.array([rng.uniform(-1500, 1500), rng.uniform(-500, 1500), rng.uniform(2000, 2800)])
    R, t = look_at(center, [rng.uniform(-300, 300), rng.uniform(0, 600), 0.0], roll=rng.uniform(-2, 2))
    return Camera(name, K, dist, (1080, 1920), R, t)


def points_in_view(rng, n):
    return np.column_stack([rng.uniform(-600, 600, n), rng.uniform(-200, 900, n), rng.uniform(0, 900, n)])


def test_projection_kernel_is_opencv_projection_and_its_jacobian_the_derivative():
    rng = np.random.default_rng(3)
    for _ in range(20):
        cam = random_camera(rng)
        for point in points_in_view(rng, 5):
            uv, J = project_point(cam.K, cam.dist, cam.R, cam.t, point)
            expected, _ = cv2.projectPoints(point[None], cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)
            np.testing.assert_allclose(uv, expected[0, 0], atol=1e-6)
            uv_np, J_np = project_points_jacobian(cam, point)
            np.testing.assert_allclose(uv, uv_np, rtol=0, atol=1e-9)
            np.testing.assert_allclose(J, J_np, rtol=1e-10, atol=1e-12)
            h = 1e-3  # mm: central differences, error ~h^2 times the third derivative
            numeric = np.column_stack([
                (project_point(cam.K, cam.dist, cam.R, cam.t, point + h * e)[0]
                 - project_point(cam.K, cam.dist, cam.R, cam.t, point - h * e)[0]) / (2 * h)
                for e in np.eye(3)])
            np.testing.assert_allclose(J, numeric, rtol=1e-6, atol=1e-8)
    behind = cam.center - 100.0 * cam.R[2]  # 100 mm behind the camera on its optical axis
    uv, J = project_point(cam.K, cam.dist, cam.R, cam.t, behind)
    assert np.all(np.isnan(uv)) and np.all(np.isnan(J))


def reference_propagate(xs, Ps, mu, dt, params):
    """The IMM mixing and time update written out with the module's public matrices."""
    switch = params.switching_matrix(dt)
    c = mu @ switch
    mixing = switch * mu[:, None] / c[None, :]
    F = transition_matrix(dt, params.velocity_time_constant_s)
    out_x, out_P = np.empty_like(xs), np.empty_like(Ps)
    for j, q in enumerate(params.process_noise_densities):
        x0 = mixing[:, j] @ xs
        d = xs - x0
        P0 = sum(mixing[i, j] * (Ps[i] + np.outer(d[i], d[i])) for i in range(2))
        out_x[j] = F @ x0
        out_P[j] = F @ P0 @ F.T + process_noise(dt, q, params.velocity_time_constant_s)
    return out_x, out_P, c


def random_state(rng):
    xs = np.column_stack([rng.normal(0, 500, (2, 3)), rng.normal(0, 800, (2, 3))])
    A = rng.normal(size=(2, 6, 6))
    Ps = A @ np.swapaxes(A, 1, 2) * 10 + np.eye(6)
    mu = rng.dirichlet([1, 1])
    return xs, Ps, mu


@pytest.mark.parametrize("tau", [0.15, 0.01, math.inf])
def test_imm_kernel_is_the_mixing_and_time_update(tau):
    rng = np.random.default_rng(4)
    params = KalmanParameters(velocity_time_constant_s=tau)
    q = np.array(params.process_noise_densities)
    for dt in (1e-4, 0.004, 1 / 30, 0.3):  # dt / tau on both sides of the series' switch at 0.1
        xs, Ps, mu = random_state(rng)
        got = imm_propagate(xs, Ps, mu, dt, q, tau, params.mean_hold_s, params.mean_move_s)
        expected = reference_propagate(xs, Ps, mu, dt, params)
        for g, e in zip(got, expected, strict=True):
            np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-9)
    x, P = combine(mu, xs, Ps)
    d = xs - mu @ xs
    np.testing.assert_allclose(x, mu @ xs, rtol=1e-14)
    np.testing.assert_allclose(P, sum(mu[i] * (Ps[i] + np.outer(d[i], d[i])) for i in range(2)), rtol=1e-12)


def test_pixel_kernels_are_the_extended_kalman_gate_and_update():
    rng = np.random.default_rng(5)
    cam = random_camera(rng)
    R_px = np.array([[0.05, 0.01], [0.01, 0.04]])
    for _ in range(10):
        xs, Ps, mu = random_state(rng)
        xs[:, :3] = points_in_view(rng, 1) + rng.normal(0, 5, (2, 3))
        uv = project_points_jacobian(cam, xs[0, :3])[0] + rng.normal(0, 3, 2)
        distances, log_likelihood, updated = [], [], []
        for x, P in zip(xs, Ps, strict=True):
            uv_pred, J = project_points_jacobian(cam, x[:3])
            H = np.hstack([J, np.zeros((2, 3))])
            S = H @ P @ H.T + R_px
            y = uv - uv_pred
            distances.append(math.sqrt(y @ np.linalg.solve(S, y)))
            log_likelihood.append(-0.5 * (y @ np.linalg.solve(S, y) + np.log(np.linalg.det(S))
                                          + 2 * math.log(2 * math.pi)))
            kf = KalmanFilter(dim_x=6, dim_z=2)  # filterpy's update is the reference
            kf.x, kf.P, kf.H, kf.R = x[:, None].copy(), P.copy(), H, R_px
            kf.update((y + H @ x)[:, None])
            updated.append((kf.x[:, 0], kf.P))
        assert pixel_distance(cam.K, cam.dist, cam.R, cam.t, xs, Ps, uv, R_px) == pytest.approx(
            min(distances), rel=1e-9)
        new_x, new_P, new_mu, ok = pixel_update(cam.K, cam.dist, cam.R, cam.t, xs, Ps, mu, uv, R_px)
        assert ok
        for j, (x, P) in enumerate(updated):
            np.testing.assert_allclose(new_x[j], x, rtol=1e-9, atol=1e-7)
            np.testing.assert_allclose(new_P[j], P, rtol=1e-7, atol=1e-7)
        w = mu * np.exp(np.array(log_likelihood) - max(log_likelihood))
        np.testing.assert_allclose(new_mu, w / w.sum(), rtol=1e-9)
    behind = xs.copy()
    behind[:, :3] = cam.center - 100.0 * cam.R[2]
    assert pixel_distance(cam.K, cam.dist, cam.R, cam.t, behind, Ps, uv, R_px) == math.inf
    assert not pixel_update(cam.K, cam.dist, cam.R, cam.t, behind, Ps, mu, uv, R_px)[3]


def test_a_filter_asked_many_questions_ends_where_one_asked_none():
    """The reuse of a prediction never serves a stale one: queries between updates change nothing."""
    rng = np.random.default_rng(6)
    cam = random_camera(rng)
    quiet, asked = MarkerFilter(), MarkerFilter()
    start = points_in_view(rng, 1)[0]
    for f in (quiet, asked):
        f.initialize(0.0, start)
    for k in range(1, 60):
        t = k / 120.0
        truth = start + np.array([300.0, -100.0, 50.0]) * t
        uv = project_points_jacobian(cam, truth)[0] + rng.normal(0, 0.2, 2)
        for dt in (0.0, 0.002, 0.004, 0.002):  # the same instants twice, as the tracker asks
            asked.peek(t + dt)
            asked.mahalanobis_pixel(t + dt, cam, uv)
        assert quiet.update_pixel(t, cam, uv) == asked.update_pixel(t, cam, uv)
        if k % 10 == 0:
            for f in (quiet, asked):
                f.update_position(t, truth)
        asked.peek(t + 0.01)
    np.testing.assert_array_equal(asked.x, quiet.x)
    np.testing.assert_array_equal(asked.P, quiet.P)
    np.testing.assert_array_equal(asked.mu, quiet.mu)
    # and it tracked: one camera fixes depth only through the motion, a 3-D point every tenth step
    np.testing.assert_allclose(asked.x[:3], start + np.array([300.0, -100.0, 50.0]) * 59 / 120, atol=10.0)


def test_triangulation_kernel_is_the_camera_triangulation():
    rng = np.random.default_rng(7)
    cameras = [random_camera(rng, f"c{k}") for k in range(4)]
    truth = points_in_view(rng, 30)
    uv = np.stack([project_points_jacobian(c, truth)[0] for c in cameras])
    noisy = uv + rng.normal(0, 0.3, uv.shape)
    hidden = rng.random((4, 30)) < 0.3
    noisy[hidden] = np.nan
    noisy[:, 0] = np.nan  # no view
    noisy[1:, 1] = np.nan  # one view
    centers = np.array([c.center for c in cameras])
    shift = centers.mean(axis=0)
    scale = float(np.linalg.norm(centers - shift, axis=1).mean())
    for observed in (uv, noisy):
        points, errors = triangulate(*stack_cameras(cameras), shift, scale, observed, 20)
        reference = triangulate_points(cameras, observed)
        np.testing.assert_allclose(points, reference.points, rtol=0, atol=1e-6)
        np.testing.assert_allclose(errors, reference.errors_px, rtol=0, atol=1e-6)
    points, _ = triangulate(*stack_cameras(cameras), shift, scale, uv, 20)
    np.testing.assert_allclose(points, truth, atol=1e-6)  # exact observations: the true points
    assert np.all(np.isnan(triangulate(*stack_cameras(cameras), shift, scale, noisy, 20)[0][:2]))


def test_undistortion_kernel_inverts_the_distortion():
    rng = np.random.default_rng(8)
    cam = random_camera(rng)
    uv = np.column_stack([rng.uniform(0, 1080, 50), rng.uniform(0, 1920, 50)])
    xy = undistort(cam.K, cam.dist, uv)
    np.testing.assert_allclose(xy, undistort_points(cam, uv), rtol=0, atol=1e-12)
    # projecting the undistorted ray gives the pixel back
    rays = np.column_stack([xy, np.ones(len(xy))])
    back = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), cam.K, cam.dist)[0][:, 0]
    np.testing.assert_allclose(back, uv, atol=1e-6)
