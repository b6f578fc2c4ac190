import numpy as np
import pytest

from vreelab.camera import project_points
from vreelab.optical import CorrespondenceParameters, correspond, epipolar_distance_px
from vreelab.sim.climber import Climber, occluded
from vreelab.sim.wall import build_cameras

CAMERAS = [c.camera for c in build_cameras(include_rgb=False)]


def observe(points, rng, noise_px=0.2, ghosts=0, hide=None):
    """Blobs per camera: the markers' projections with noise, in shuffled order, plus ghosts.

    Returns the blob lists and, per camera, the marker index of every blob (-1 for a ghost).
    """
    blobs, owners = [], []
    for c, cam in enumerate(CAMERAS):
        uv = project_points(cam, points)
        width, height = cam.image_size
        seen = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < width) \
            & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        if hide is not None:
            seen &= ~hide[c]
        owner = list(np.flatnonzero(seen))
        xy = uv[seen] + rng.normal(0, noise_px, (seen.sum(), 2))
        if ghosts:
            xy = np.vstack([xy, rng.uniform([0, 0], [width, height], (ghosts, 2))])
            owner += [-1] * ghosts
        order = rng.permutation(len(xy))
        blobs.append(xy[order])
        owners.append(np.asarray(owner, int)[order] if len(owner) else np.zeros(0, int))
    return blobs, owners


def check(result, points, owners, ghost_points=None):
    """Every found point uses the blobs of one true marker only, or of ghosts only (two ghosts
    that happen to lie on each other's epipolar line are geometrically a point; later stages
    reject it); return the markers found."""
    found = set()
    for k in range(len(result)):
        markers = {int(owners[c][i]) for c, i in enumerate(result.blob_index[k]) if i >= 0}
        assert len(markers) == 1, f"wrong pairing: {markers}"
        m = markers.pop()
        if m == -1:
            assert ghost_points is not None, "a ghost point where no ghost blob was made"
            assert (result.blob_index[k] >= 0).sum() == 2  # never confirmed by a third camera
            ghost_points.append(result.points[k])
            continue
        assert m not in found
        found.add(m)
        assert np.linalg.norm(result.points[k] - points[m]) < 5.0
    return found


def test_epipolar_distance_is_zero_for_true_pairs_and_large_for_others():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-800, 800, 6), rng.uniform(-1000, 800, 6),
                              rng.uniform(50, 500, 6)])
    a, b = CAMERAS[0], CAMERAS[2]
    d = epipolar_distance_px(a, b, project_points(a, points), project_points(b, points))
    assert np.all(np.diag(d) < 1e-6)
    off = d[~np.eye(6, dtype=bool)]
    assert np.median(off) > 20


def test_climber_markers_with_ghost_blobs_are_never_mispaired():
    climber = Climber(duration_s=30.0, seed=1)
    rng = np.random.default_rng(2)
    centers = np.array([c.center for c in CAMERAS])
    found_total = expected_total = frames = 0
    ghost_points = []
    for t in np.arange(0.0, 30.0, 0.25):
        points = climber.marker_positions(t)
        hide = occluded(climber.solids(t), points, centers)
        blobs, owners = observe(points, rng, ghosts=3, hide=hide)
        result = correspond(CAMERAS, blobs)
        found = check(result, points, owners, ghost_points)
        visible_twice = (~hide).sum(axis=0) >= 2
        expected_total += int(visible_twice.sum())
        found_total += len(found & set(np.flatnonzero(visible_twice)))
        frames += 1
    assert found_total >= 0.98 * expected_total
    # Three ghost blobs per camera: a ghost point in fewer than one frame in four.
    assert len(ghost_points) < 0.25 * frames


def test_one_camera_of_each_rig_still_triangulates_and_the_thesis_rule_does_not():
    rng = np.random.default_rng(3)
    point = np.array([[150.0, -300.0, 250.0]])
    hide = np.array([[False], [True], [True], [False]])  # left-high and right-low only
    blobs, owners = observe(point, rng, hide=hide)
    result = correspond(CAMERAS, blobs)
    assert check(result, point, owners) == {0}
    assert result.to_records()[0]["cameras"] == ["left-high", "right-low"]
    thesis = correspond(CAMERAS, blobs, CorrespondenceParameters(same_rig_only=True))
    assert len(thesis) == 0


def test_points_outside_the_volume_are_rejected():
    rng = np.random.default_rng(4)
    behind_wall = np.array([[0.0, -200.0, -400.0]])
    blobs, _ = observe(behind_wall, rng)
    assert len(correspond(CAMERAS, blobs)) == 0


def test_empty_and_mismatched_input():
    assert len(correspond(CAMERAS, [np.zeros((0, 2))] * 4)) == 0
    with pytest.raises(ValueError, match="blobs"):
        correspond(CAMERAS, [np.zeros((0, 2))] * 3)


# --- gates from the calibration ----------------------------------------------------------------

def test_gates_follow_the_stored_residual():
    from dataclasses import replace

    from vreelab.optical import calibration_error_px, calibration_gates, resolved_gates

    good = replace(CAMERAS[0], extra={"reprojection_error_px": 0.25})
    rms = replace(CAMERAS[1], extra={"rms": 0.5})
    unknown = CAMERAS[2]
    sigma = [calibration_error_px(c) for c in (good, rms, unknown)]
    np.testing.assert_allclose(sigma, np.hypot([0.25 / np.sqrt(np.pi / 2), 0.5 / np.sqrt(2),
                                                1.0 / np.sqrt(np.pi / 2)], 0.1))
    epipolar, reprojection = calibration_gates([good, rms, unknown])
    np.testing.assert_allclose(reprojection, 3.72 * np.array(sigma))
    np.testing.assert_allclose(epipolar[0, 2], 3.29 * np.hypot(sigma[0], sigma[2]))
    # Numbers in the parameters win.
    epipolar, reprojection, volume = resolved_gates([good, unknown], CorrespondenceParameters(
        epipolar_tolerance_px=2.0, max_reprojection_error_px=1.5, volume_mm=((0, 1), (0, 1), (0, 1))))
    assert np.all(epipolar == 2.0) and np.all(reprojection == 1.5) and volume == ((0, 1), (0, 1), (0, 1))
    with pytest.raises(ValueError, match="'left-high': reprojection_error_px"):
        calibration_error_px(replace(CAMERAS[0], extra={"reprojection_error_px": "bad"}))


def test_default_volume_comes_from_the_cameras():
    # A marker 1.8 m out from the wall, which the simulator's old box (z <= 1500) dropped.
    point = np.array([[0.0, -300.0, 1800.0]])
    blobs = [project_points(c, point) for c in CAMERAS]
    assert len(correspond(CAMERAS, blobs)) == 1
    old = CorrespondenceParameters(volume_mm=((-1700.0, 1700.0), (-1700.0, 1600.0), (-20.0, 1500.0)))
    assert len(correspond(CAMERAS, blobs, old)) == 0


def test_a_calibration_a_pixel_off_keeps_every_marker():
    from vreelab.experiments.optical import match_points
    from vreelab.sim.scenes import miscalibrated

    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-1200, 1200, 30), rng.uniform(-1400, 1200, 30),
                              rng.uniform(50, 1000, 30)])
    found = ghosts = 0
    for k in range(10):
        believed = miscalibrated(CAMERAS, 1.0, seed=k)
        blobs, _ = observe(points[3 * k:3 * k + 3], rng, noise_px=0.1)
        # The file stores no residual: the gates assume the thesis' 1 px (3 px with the old
        # fixed gate of 2.5 px would drop views).
        match = match_points(correspond(believed, blobs).points, points[3 * k:3 * k + 3])
        found += int(match["found"].sum())
        ghosts += int(match["ghost"].sum())
    assert found >= 29 and ghosts == 0
