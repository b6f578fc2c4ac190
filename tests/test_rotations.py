import numpy as np

from vreelab.rotations import (
    orientation_from_vectors,
    quat_conjugate,
    quat_from_matrix,
    quat_from_rotvec,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
    rotvec_from_quat,
    skew,
)
from vreelab.sim.imu import earth_field


def test_quaternion_helpers_agree_with_matrices():
    rng = np.random.default_rng(0)
    q = quat_normalize(rng.normal(size=(50, 4)))
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(quat_rotate(q, v), np.einsum("nij,nj->ni", quat_to_matrix(q), v), atol=1e-12)
    r = rng.uniform(-2, 2, (50, 3))
    np.testing.assert_allclose(rotvec_from_quat(quat_from_rotvec(r)), r, atol=1e-12)
    identity = np.tile([1.0, 0, 0, 0], (50, 1))
    np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), identity, atol=1e-12)
    np.testing.assert_allclose([quat_from_matrix(m) for m in quat_to_matrix(q)], q, atol=1e-12)
    # The mean of rotations spread symmetrically about one rotation is that rotation.
    centre = quat_from_rotvec([0.3, -0.2, 1.0])
    spread = quat_from_rotvec(np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0.05, 0], [0, -0.05, 0]]))
    np.testing.assert_allclose(quat_mean(quat_multiply(centre, spread)), centre, atol=1e-9)


def test_a_quarter_turn_about_z_turns_x_into_y():
    q = quat_from_rotvec([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(quat_rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)


def test_orientation_from_one_sample_is_exact():
    truth = quat_from_rotvec([0.4, -0.3, 2.0])
    acc = quat_rotate(quat_conjugate(truth), [0, 0, 9.81])
    mag = quat_rotate(quat_conjugate(truth), earth_field())
    np.testing.assert_allclose(orientation_from_vectors(acc, mag), truth, atol=1e-12)
    # Without a magnetometer the heading puts the sensor's x axis east (projected).
    level = orientation_from_vectors([0.0, 0.0, 9.81])
    np.testing.assert_allclose(level, [1.0, 0.0, 0.0, 0.0], atol=1e-15)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(a), b), np.cross(a, b), atol=1e-12)
    np.testing.assert_allclose(skew(a[0]) @ b[0], np.cross(a[0], b[0]), atol=1e-12)
    assert skew(a[0]).shape == (3, 3)
