"""Magnetometer calibration against a known simulated distortion, its refusals and its files."""

import json
from dataclasses import replace

import numpy as np
import pytest

from vreelab.inertial import (
    MagAccumulator,
    MagCalibration,
    fit_magnetometer,
    mag_calibration_from_json,
)
from vreelab.sim.imu import imu_scene, simulate_imu, tumbling_motion
from vreelab.sim.params import ImuModel


@pytest.fixture(scope="module")
def tumble():
    return simulate_imu(tumbling_motion(), 60.0, ImuModel(), seed=11)


def test_recovers_hard_and_soft_iron(tumble):
    fit = fit_magnetometer(tumble.mag_raw)
    assert fit.accepted, fit.refused
    c = fit.calibration
    np.testing.assert_allclose(c.hard_iron, tumble.hard_iron, atol=1.0)  # within 1 uT
    # Noise-free raw samples map onto a sphere: magnitude constant within 1 %.
    clean_raw = (np.linalg.inv(tumble.soft_iron) @ (tumble.mag - _noise(tumble)).T).T + tumble.hard_iron
    magnitude = np.linalg.norm(c.apply(clean_raw), axis=1)
    assert (magnitude.max() - magnitude.min()) / magnitude.mean() < 0.01
    assert abs(c.field_ut - 48.0) < 0.05 * 48.0
    # The correction equals the true one up to the scale (field strength) chosen.
    np.testing.assert_allclose(c.soft_iron / np.cbrt(np.linalg.det(c.soft_iron)),
                               tumble.soft_iron / np.cbrt(np.linalg.det(tumble.soft_iron)), atol=0.01)
    q = fit.quality
    assert q["gaps_percent"] < 20 and q["variance_percent"] < 3 and q["wobble_percent"] < 5


def _noise(rec):
    """The magnetometer noise of a recording: measured field minus the true field in the sensor frame."""
    from vreelab.rotations import quat_conjugate, quat_rotate

    return rec.mag - quat_rotate(quat_conjugate(rec.truth), rec.earth_field)


def test_refuses_one_plane_and_implausible_field(tumble):
    rotating = imu_scene("rotating-tracker", 20.0, seed=12, still_s=0.0)[0]
    fit = fit_magnetometer(rotating.mag_raw)
    assert not fit.accepted and "one plane" in fit.refused
    weak = fit_magnetometer(tumble.mag_raw * 0.3)
    assert not weak.accepted and "field strength" in weak.refused
    few = fit_magnetometer(tumble.mag_raw[:50])
    assert not few.accepted and "too few" in few.refused
    # Half a sphere only: gaps.
    half = tumble.mag_raw[(tumble.mag_raw - tumble.hard_iron)[:, 2] > 10.0]
    gaps = fit_magnetometer(half)
    assert not gaps.accepted and ("coverage" in gaps.refused or "ellipsoid" in gaps.refused)


def test_accumulator_feeds_blocks_from_any_source(tumble):
    acc = MagAccumulator(max_samples=5000)
    for block in np.array_split(tumble.mag_raw, 17):
        acc.add(block)
    acc.add([np.nan, 1.0, 2.0])
    assert acc.dropped == 1
    np.testing.assert_array_equal(acc.samples, tumble.mag_raw[-5000:])
    np.testing.assert_allclose(acc.fit().calibration.hard_iron, fit_magnetometer(tumble.mag_raw[-5000:])
                               .calibration.hard_iron)


def test_json_and_header_round_trip(tumble):
    c = fit_magnetometer(tumble.mag_raw).calibration
    back = mag_calibration_from_json(c.to_json(), "MAG.json")
    np.testing.assert_allclose(back.soft_iron, c.soft_iron)
    np.testing.assert_allclose(back.hard_iron, c.hard_iron)
    header = c.c_header()
    assert "MAG_HARD_IRON[3]" in header and "MAG_SOFT_IRON[3][3]" in header
    assert f"{c.hard_iron[0]:.9g}f" in header
    data = json.loads(c.to_json())
    missing = {k: v for k, v in data.items() if k != "hard_iron"}
    for broken, match in [({**data, "version": 2}, "version"), (missing, "hard_iron: missing"),
                          ({**data, "soft_iron": [[1, 0, 0], [0, 1, 0]]}, "soft_iron")]:
        with pytest.raises(ValueError, match=match):
            mag_calibration_from_json(json.dumps(broken), "MAG.json")
    text = c.to_json().replace(str(data["hard_iron"][0]), "NaN", 1)
    with pytest.raises(ValueError, match=r"MAG\.json: hard_iron"):
        mag_calibration_from_json(text, "MAG.json")
    with pytest.raises(ValueError, match="hard_iron"):
        MagCalibration([np.nan, 0, 0], np.eye(3), 48.0)
    with pytest.raises(ValueError, match="not JSON"):
        mag_calibration_from_json("{", "MAG.json")
    assert replace(ImuModel(), hard_iron_ut=0.0).hard_iron_ut == 0.0


def test_json_checks_types_and_plausibility(tumble):
    c = fit_magnetometer(tumble.mag_raw).calibration
    data = json.loads(c.to_json())
    good = mag_calibration_from_json(json.dumps(data), "MAG.json")
    np.testing.assert_allclose(good.apply(tumble.mag_raw[:5]), c.apply(tumble.mag_raw[:5]))
    skew = np.array(data["soft_iron"])
    skew[0, 1] += 0.01
    cases = [
        ({**data, "quality": [1, 2]}, "quality"),
        ({**data, "quality": "good"}, "quality"),
        ({**data, "version": True}, "version"),
        ({**data, "version": 1.0}, "version"),
        ({**data, "version": "1"}, "version"),
        ({**data, "kind": "accelerometer"}, "kind"),
        ({**data, "field_uT": "48"}, "field_uT"),
        ({**data, "field_uT": True}, "field_uT"),
        ({**data, "field_uT": -3.0}, "field_uT"),
        ({**data, "hard_iron": ["1", "2", "3"]}, "hard_iron"),
        ({**data, "hard_iron": [1200.0, 0.0, 0.0]}, "hard_iron"),
        ({**data, "hard_iron": [1, 2, [3]]}, "hard_iron"),
        ({**data, "soft_iron": skew.tolist()}, "soft_iron: expected a symmetric"),
        ({**data, "soft_iron": (-np.eye(3)).tolist()}, "soft_iron: expected a positive definite"),
        ({**data, "soft_iron": np.diag([1.0, 1.0, 0.0]).tolist()}, "soft_iron"),
        ({**data, "soft_iron": np.diag([20.0, 1.0, 1.0]).tolist()}, "soft_iron: implausible condition"),
        ({**data, "soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, True]]}, "soft_iron"),
    ]
    for broken, match in cases:
        with pytest.raises(ValueError, match=match) as info:
            mag_calibration_from_json(json.dumps(broken), "MAG.json")
        assert str(info.value).startswith("MAG.json: "), broken
    # Without the optional fields it loads; a symmetric matrix within rounding is accepted.
    minimal = {"version": 1, "hard_iron": [1, 2, 3], "soft_iron": [[1, 1e-12, 0], [0, 1, 0], [0, 0, 1]],
               "field_uT": 48}
    loaded = mag_calibration_from_json(json.dumps(minimal), "MAG.json")
    assert loaded.field_ut == 48.0 and loaded.quality == {}
    with pytest.raises(ValueError, match=r"MAG\.json: not JSON"):
        mag_calibration_from_json("[" * 100_000 + "]" * 100_000, "MAG.json")


@pytest.mark.parametrize("value", [0.0, 37.5])
def test_constant_field_is_refused_as_not_varying(value):
    fit = fit_magnetometer(np.full((500, 3), value))
    assert fit.calibration is None
    assert fit.refused.startswith("samples do not vary")
