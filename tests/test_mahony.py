import json

import numpy as np
import pytest

from vreelab.inertial import MahonyFilter, MahonyParameters
from vreelab.metrics import orientation_errors
from vreelab.rotations import orientation_from_vectors, quat_conjugate, quat_from_rotvec, quat_rotate
from vreelab.sim.imu import earth_field, imu_scene


def rms_deg(q, truth):
    return float(np.degrees(np.sqrt(np.mean(orientation_errors(q, truth)[0] ** 2))))


def test_a_first_sample_start_is_exact():
    truth = quat_from_rotvec([0.4, -0.3, 2.0])
    acc = quat_rotate(quat_conjugate(truth), [0, 0, 9.81])
    mag = quat_rotate(quat_conjugate(truth), earth_field())
    first = MahonyFilter(MahonyParameters(start="first-sample")).update([0, 0, 0], acc, mag, 0.01)
    np.testing.assert_allclose(first, truth, atol=1e-12)


def test_float32_arithmetic_follows_float64():
    rec = imu_scene("climber", 12.0, seed=7)[0]
    m32 = MahonyFilter(dtype="float32").update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    m64 = MahonyFilter().update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    assert np.max(np.abs(m32 - m64)) < 1e-3


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="start"):
        MahonyParameters(start="zero")
    with pytest.raises(ValueError, match="kp"):
        MahonyParameters(kp=-0.5)


@pytest.mark.parametrize("dtype, tiny", [("float64", 1e-200), ("float32", 1e-30)])
def test_mahony_skips_and_counts_bad_samples(dtype, tiny):
    rec = imu_scene("rotating-tracker", 30.0, seed=6)[0]
    gyr, acc, mag, dt = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy(), rec.dt.copy()
    gyr[100, 1] = np.nan
    gyr[101, 0] = np.inf
    acc[200, 0] = np.nan
    acc[201] = 0.0
    acc[202] = tiny
    mag[300, 2] = np.inf
    mag[301] = tiny
    dt[400] = 0.0
    dt[401] = -0.01
    dt[402] = np.nan
    filt = MahonyFilter(MahonyParameters(kp=1.0, start="first-sample"), dtype=dtype)
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        q = filt.update_batch(gyr, acc, mag, dt)
    assert dict(filt.skipped) == {"dt_invalid": 3, "gyr_invalid": 2, "acc_invalid": 3, "mag_invalid": 2,
                                  "q_nonfinite": 0}
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    # A skipped sample leaves the orientation where it was.
    np.testing.assert_array_equal(q[100], q[99])
    np.testing.assert_array_equal(q[400], q[399])
    clean = MahonyFilter(MahonyParameters(kp=1.0, start="first-sample"), dtype=dtype)
    q_clean = clean.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    late = slice(len(q) * 3 // 4, None)
    assert rms_deg(q[late], rec.truth[late]) < rms_deg(q_clean[late], rec.truth[late]) + 0.5
    # A start without a usable accelerometer sample waits for one.
    f = MahonyFilter(MahonyParameters(start="first-sample"), dtype=dtype)
    np.testing.assert_array_equal(f.update(rec.gyr[0], [tiny] * 3, rec.mag[0], 0.01),
                                  MahonyFilter().quaternion)
    assert f.skipped["acc_invalid"] == 1
    q0 = f.update(rec.gyr[0], rec.acc[0], rec.mag[0], 0.01)
    np.testing.assert_allclose(q0, orientation_from_vectors(rec.acc[0], rec.mag[0]) * np.sign(
        q0 @ orientation_from_vectors(rec.acc[0], rec.mag[0])), atol=1e-5)


def test_mahony_keeps_the_previous_quaternion_when_an_update_overflows():
    filt = MahonyFilter(dtype="float32")
    filt.update([0.1, 0.0, 0.0], [0.0, 0.0, 9.81], None, 0.01)
    before = filt.quaternion
    with np.errstate(over="ignore", invalid="ignore"):
        q = filt.update([3.0, 2.0, 1.0], [0.0, 0.0, 9.81], None, 1e38)  # finite but absurd
    np.testing.assert_array_equal(q, before)
    assert filt.skipped["q_nonfinite"] == 1


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_saved_state_continues_exactly(dtype):
    rec = imu_scene("rotating-tracker", 10.0, seed=3)[0]
    params = MahonyParameters(ki=0.1, start="first-sample")  # the integral is part of the state
    cut = 400
    whole = MahonyFilter(params, dtype)
    q_whole = whole.update_batch(rec.gyr, rec.acc, rec.mag, rec.dt)
    first = MahonyFilter(params, dtype)
    first.update_batch(rec.gyr[:cut], rec.acc[:cut], rec.mag[:cut], rec.dt[:cut])
    saved = json.loads(json.dumps(first.state()))
    assert any(v != 0.0 for v in saved["integral"])
    second = MahonyFilter(params, dtype).from_state(saved)
    q_rest = second.update_batch(rec.gyr[cut:], rec.acc[cut:], rec.mag[cut:], rec.dt[cut:])
    np.testing.assert_array_equal(q_rest, q_whole[cut:])
    assert second.state() == whole.state()
    # reset() forgets it all: the same as a new filter.
    second.reset()
    assert second.state() == MahonyFilter(params, dtype).state()
