import numpy as np
import pytest

from vreelab.metrics import (
    error_statistics,
    jitter_statistics,
    orientation_errors,
    rest_deviation,
    rest_jitter,
)
from vreelab.rotations import quat_from_rotvec, quat_multiply


def test_orientation_errors_split_heading_and_inclination():
    truth = quat_from_rotvec(np.array([[0.3, -0.2, 1.0]] * 3))
    # Errors applied in the world frame: about the vertical (heading), about a horizontal axis.
    error = quat_from_rotvec(np.array([[0.0, 0.0, 0.1], [0.05, 0.0, 0.0], [0.0, -0.02, 0.0]]))
    total, heading, inclination = orientation_errors(quat_multiply(error, truth), truth)
    np.testing.assert_allclose(total, [0.1, 0.05, 0.02], atol=1e-12)
    np.testing.assert_allclose(heading, [0.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(inclination, [0.0, 0.05, 0.02], atol=1e-12)


def test_rest_jitter_is_the_spread_about_the_mean():
    rng = np.random.default_rng(3)
    rest = quat_from_rotvec([0.2, 0.1, -2.0])
    deviation = rng.normal(0.0, [1e-3, 2e-3, 4e-3], (4000, 3))
    q = quat_multiply(rest, quat_from_rotvec(deviation))
    np.testing.assert_allclose(rest_jitter(q), deviation.std(axis=0), rtol=0.02)
    np.testing.assert_allclose(rest_deviation(q).mean(axis=0), 0.0, atol=1e-4)


def test_position_figures_against_known_values():
    points = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    jitter = jitter_statistics(points)
    assert jitter["n"] == 2 and jitter["rms_3d_mm"] == pytest.approx(1.0)
    np.testing.assert_allclose(jitter["half_range_mm"], [1.0, 0.0, 0.0])
    errors = error_statistics(points, np.zeros((3, 3)))
    assert errors["missing"] == 1 and errors["rms_mm"] == pytest.approx(np.sqrt(2.0))
