"""The wand bundle adjustment (vreelab.calibration.wand) on synthetic wand sessions."""

from dataclasses import replace

import numpy as np
import pytest

from vreelab.calibration import WandObservations, calibrate_wand
from vreelab.camera import project_points
from vreelab.experiments.wand_bundle import camera_errors, perturbed_cameras, synthetic_wand_observations
from vreelab.sim.wall import build_cameras

WAND_MM = 500.0
# Centroid noise, px: assumed. The simulator's resting marker jitters by about 0.011 px
# (evaluation/results/jitter/error_propagation.csv); a waved wand's blobs are motion-blurred and
# the webcams unsynchronised, so ten times that is taken.
NOISE_PX = 0.1
#: The issue's "done" figures.
MAX_DEG, MAX_MM, MAX_LENGTH_MM = 0.05, 1.0, 0.5


@pytest.fixture(scope="module")
def truth():
    return [s.camera for s in build_cameras(seed=0) if s.camera.role == "ir"]


@pytest.fixture(scope="module")
def session(truth):
    observations, _leds, outliers = synthetic_wand_observations(
        truth, WAND_MM, n_poses=200, noise_px=NOISE_PX, outlier_fraction=0.03, seed=1)
    start = perturbed_cameras(truth, angle_deg=1.0, shift_mm=10.0, seed=2)
    return observations, outliers, start


@pytest.fixture(scope="module")
def result(session):
    observations, _, start = session
    return calibrate_wand(start, WAND_MM, observations)


def test_recovers_the_cameras_and_the_wand_length(truth, session, result):
    start = session[2]
    degrees_before, mm_before = camera_errors(start, truth)
    degrees, mm = camera_errors(result.cameras, truth)
    assert np.all(degrees_before > 0.3) and np.all(mm_before > 2.0)  # the start is really off
    assert np.all(degrees < MAX_DEG), degrees
    assert np.all(mm < MAX_MM), mm
    median, p95 = result.wand_length_error_mm
    assert median < MAX_LENGTH_MM and p95 < MAX_LENGTH_MM, (median, p95)
    # The scale is the wand's: the mean length is unbiased well below the noise of one pose.
    assert abs(np.nanmean(result.wand_lengths_mm) - WAND_MM) < 0.1
    assert result.n_poses_used > 100


def test_reprojection_error_after_is_the_centroid_noise(session, result):
    # Two coordinates of noise NOISE_PX each: the RMS pixel distance is sqrt(2) * NOISE_PX, less by
    # the parameters fitted (a wand pose seen by two cameras: 5 parameters for 8 residuals).
    n_residuals = 4 * result.observation_used.sum()
    n_parameters = 6 * (len(result.cameras) - 1) + 5 * result.n_poses_used
    expected = np.sqrt(2) * NOISE_PX * np.sqrt(1 - n_parameters / n_residuals)
    n_rows = np.bincount(session[0].camera[result.observation_used])
    overall = np.sqrt(np.sum(n_rows * result.reprojection_error_px_after**2) / n_rows.sum())
    np.testing.assert_allclose(overall, expected, rtol=0.1)
    np.testing.assert_allclose(result.reprojection_error_px_after, expected, rtol=0.2)
    assert np.all(result.reprojection_error_px_before > 10 * result.reprojection_error_px_after)


def test_pose_changes_undo_the_perturbation(truth, session, result):
    # The starting cameras were each turned by 1 deg and moved by 10 mm; the frame fit shares part of
    # that among them, so each change lies near, not at, the perturbation.
    assert np.all(result.rotation_change_deg < 2.0) and np.mean(result.rotation_change_deg) > 0.3
    assert np.all(result.center_change_mm < 20.0) and np.mean(result.center_change_mm) > 3.0


def test_drops_the_wrong_matches(truth, session, result):
    observations, outliers, _ = session
    _, leds, _ = synthetic_wand_observations(truth, WAND_MM, n_poses=200, noise_px=NOISE_PX,
                                             outlier_fraction=0.03, seed=1)
    true_uv = np.stack([project_points(truth[i], leds[j]) for i, j in
                        zip(observations.camera, observations.group, strict=True)])
    off = np.linalg.norm(observations.uv - true_uv, axis=2).max(axis=1)
    assert np.sum(off > 3.0) >= 10  # the session has wrong matches...
    assert not np.any(result.observation_used & (off > 3.0))  # ...and none is used
    # A pose is lost only where a wrong match leaves it fewer than two good cameras.
    assert 0 < result.n_poses_rejected <= outliers.sum()
    # Outside the dropped poses few good rows are lost.
    kept_poses = result.pose_used[observations.group]
    assert np.mean(result.observation_used[kept_poses & ~outliers]) > 0.98
    assert result.outlier_bound_px >= 1.0
    residual = np.linalg.norm(result.residuals_px, axis=2).max(axis=1)
    assert np.all(residual[result.observation_used] <= result.outlier_bound_px)
    assert result.residuals_px.shape == observations.uv.shape


def test_refining_the_intrinsics_keeps_the_result(truth, session):
    observations, _, start = session
    refined = calibrate_wand(start, WAND_MM, observations, refine_intrinsics=True)
    degrees, mm = camera_errors(refined.cameras, truth)
    assert np.all(degrees < MAX_DEG) and np.all(mm < MAX_MM), (degrees, mm)
    assert max(refined.wand_length_error_mm) < MAX_LENGTH_MM
    for cam, true in zip(refined.cameras, truth, strict=True):
        np.testing.assert_allclose(cam.K, true.K, atol=3.0)  # px, against a focal length of 1360 px


def test_labelling_the_leds_the_other_way_gives_the_same_cameras(session, result):
    observations, _, start = session
    swapped = calibrate_wand(start, WAND_MM, observations.swapped())
    for a, b in zip(swapped.cameras, result.cameras, strict=True):
        np.testing.assert_allclose(a.center, b.center, atol=1e-3)
        np.testing.assert_allclose(a.R, b.R, atol=1e-7)
    np.testing.assert_allclose(swapped.directions, -result.directions, atol=1e-6)


def test_the_camera_order_does_not_matter(session, result):
    observations, _, start = session
    reordered = calibrate_wand(start[::-1], WAND_MM, observations, reference_camera=3)
    for a, b in zip(reordered.cameras[::-1], result.cameras, strict=True):
        assert a.name == b.name
        np.testing.assert_allclose(a.center, b.center, atol=1e-3)


@pytest.mark.parametrize("wand_mm", [0.0, -500.0, np.nan])
def test_a_wand_length_that_is_not_positive_is_refused(session, wand_mm):
    observations, _, start = session
    with pytest.raises(ValueError, match="wand_mm"):
        calibrate_wand(start, wand_mm, observations)


def test_bad_input_is_refused_with_its_name(session):
    observations, _, start = session
    with pytest.raises(ValueError, match="cameras"):
        calibrate_wand(start[:1], WAND_MM, observations)
    with pytest.raises(ValueError, match="cameras"):
        calibrate_wand([start[0], replace(start[1], R=None, t=None)], WAND_MM, observations)
    empty = WandObservations(observations.camera_names, np.zeros(0, int), np.zeros(0, int),
                             np.zeros((0, 2, 2)))
    with pytest.raises(ValueError, match="observations"):
        calibrate_wand(start, WAND_MM, empty)
    with pytest.raises(ValueError, match="observations"):
        calibrate_wand(start[:2], WAND_MM, observations)  # names of cameras not given
    uv = observations.uv.copy()
    uv[3, 1, 0] = np.nan
    with pytest.raises(ValueError, match="uv"):
        WandObservations(observations.camera_names, observations.camera, observations.group, uv)
    with pytest.raises(ValueError, match="uv"):
        WandObservations(observations.camera_names, observations.camera, observations.group, uv[:, 0])
    with pytest.raises(ValueError, match="camera"):
        WandObservations(observations.camera_names, observations.camera + 4, observations.group,
                         observations.uv)
    with pytest.raises(ValueError, match="group"):
        WandObservations(observations.camera_names, observations.camera,
                         np.zeros_like(observations.group), observations.uv)
    with pytest.raises(ValueError, match="timing"):
        calibrate_wand(start, WAND_MM, observations, timing="fast")


def test_a_bundle_that_does_not_converge_is_refused(session):
    observations, _, start = session
    with pytest.raises(ValueError, match="did not converge in 3 residual evaluations"):
        calibrate_wand(start, WAND_MM, observations, max_nfev=3)
