from dataclasses import replace

import numpy as np
import pytest

from vreelab.camera import Camera, project_points
from vreelab.experiments import simulated_calibration
from vreelab.sim.params import SimParameters
from vreelab.sim.render import IRRenderer
from vreelab.sim.timing import frame_schedule
from vreelab.sim.wall import IR_CAMERA_NAMES, build_cameras
from vreelab.sources.simulator import SimulatedWall

QUIET = replace(SimParameters(), noise=replace(SimParameters().noise, background_dn=0.0, read_noise_dn=0.0,
                                            shot_noise_dn=0.0))


def still(points):
    points = np.asarray(points, float).reshape(-1, 3)
    return lambda t: np.broadcast_to(points, (len(np.atleast_1d(t)), *points.shape))


def centroid(image, center, half=14):
    u, v = np.round(center).astype(int)
    patch = image[v - half:v + half + 1, u - half:u + half + 1].astype(float)
    rows, cols = np.mgrid[v - half:v + half + 1, u - half:u + half + 1]
    return np.array([(patch * cols).sum() / patch.sum(), (patch * rows).sum() / patch.sum()])


def test_resting_marker_spot_centroid_is_its_projection():
    cameras = build_cameras(QUIET, seed=3, include_rgb=False)
    rng = np.random.default_rng(4)
    points = np.column_stack([rng.uniform(-900, 900, 6), rng.uniform(-1200, 900, 6),
                              rng.uniform(50, 600, 6)])
    for sim_camera in cameras:
        renderer = IRRenderer(sim_camera, QUIET, seed=1)
        for point in points:
            image = renderer.render(0.0, still(point))
            uv = project_points(sim_camera.camera, point)
            width, height = sim_camera.camera.image_size
            if not (20 < uv[0] < width - 20 and 20 < uv[1] < height - 20):
                continue
            np.testing.assert_allclose(centroid(image, uv), uv, atol=0.05)
            assert image.max() == 255  # partly saturated centre


def test_spot_diameter_follows_distance():
    sim_camera = build_cameras(QUIET, seed=0, include_rgb=False)[0]
    renderer = IRRenderer(sim_camera, QUIET, seed=1)
    camera = sim_camera.camera
    direction = np.linalg.solve(camera.K, [540, 960, 1.0])
    direction = camera.R.T @ (direction / np.linalg.norm(direction))
    radii = []
    distances = np.array([1500.0, 3000.0, 4500.0])
    for d in distances:
        image = renderer.render(0.0, still(camera.center + d * direction))
        area = np.count_nonzero(image > 0.5 * 255)  # pixels above half the saturated level
        radii.append(np.sqrt(area / np.pi))
    radii = np.array(radii)
    # The disc's radius is f * R / d; the blurred edge crosses the threshold a fixed distance
    # outside it, the same at every distance.
    expected = camera.K[0, 0] * QUIET.marker.sphere_radius_mm / distances
    offset = radii - expected
    assert np.ptp(offset) < 0.35
    assert 0 < offset.mean() < 2 * QUIET.marker.psf_sigma_px


def test_moving_marker_is_smeared_and_rolling_shutter_images_it_at_its_line_time():
    sim_camera = build_cameras(QUIET, seed=0, include_rgb=False)[0]  # portrait: lines are columns
    assert sim_camera.readout == "columns"
    camera = sim_camera.camera
    start = np.array([0.0, -300.0, 300.0])
    velocity = np.array([2000.0, 0.0, 0.0])  # 2 m/s sideways: across the readout lines (columns)

    def moving(t):
        t = np.atleast_1d(t)
        return (start + t[:, None] * velocity)[:, None, :]

    long_exposure = 0.01
    # An unsaturated marker, so that the blur is a plain convolution with the path.
    dim = replace(QUIET, marker=replace(QUIET.marker, level_dn=200.0))
    image = IRRenderer(sim_camera, dim, seed=1).render(0.0, moving, exposure_s=long_exposure)
    at_rest = IRRenderer(sim_camera, dim, seed=1).render(0.0, still(start), exposure_s=long_exposure)
    # Smear: along the motion the spot's variance grows by that of the path travelled in
    # the exposure (uniform over length L: L^2 / 12); across it, it stays.
    path_px = np.linalg.norm(project_points(camera, moving(long_exposure)[0, 0])
                             - project_points(camera, moving(0.0)[0, 0]))
    assert path_px > 5

    def spread(picture):
        ys, xs = np.nonzero(picture)
        w = picture[ys, xs].astype(float)
        return np.sqrt(np.cov(xs, aweights=w)), np.sqrt(np.cov(ys, aweights=w))

    (moving_along, moving_across), (rest_along, rest_across) = spread(image), spread(at_rest)
    substeps = dim.marker.motion_substeps
    path_std = path_px / np.sqrt(12) * np.sqrt(1 - 1 / substeps**2)
    assert np.sqrt(moving_along**2 - rest_along**2) == pytest.approx(path_std, rel=0.05)
    assert moving_across == pytest.approx(rest_across, rel=0.03)
    # Rolling shutter: the centroid of the spot lies where the marker is at the time its
    # line is exposed (mid-exposure), not where it is at the frame's start.
    ys, xs = np.nonzero(image)
    weights = image[ys, xs].astype(float)
    measured = np.array([(weights * xs).sum(), (weights * ys).sum()]) / weights.sum()
    # Solve for the line time self-consistently: the marker's image column sets its line.
    t = 0.0
    for _ in range(20):
        expected = project_points(camera, moving(t + long_exposure / 2)[0, 0])
        t = sim_camera.line_index(expected[1], expected[0]) * sim_camera.line_time_s
    assert t > 0.005  # the readout delay is large here: half a frame
    np.testing.assert_allclose(measured, expected, atol=0.6)
    frame_start = project_points(camera, moving(long_exposure / 2)[0, 0])
    assert np.linalg.norm(measured - frame_start) > 10  # a global shutter would be far off


def test_same_seed_same_frames_and_another_seed_differs():
    def first_frames(seed):
        wall = SimulatedWall("platform-horizontal", seconds=0.2, seed=seed)
        return [(f.camera, f.index, f.timestamp_s, f.image) for f in wall.frames()]

    a, b, c = first_frames(5), first_frames(5), first_frames(6)
    assert len(a) == len(b) and len(a) > 0
    for fa, fb in zip(a, b, strict=True):
        assert fa[:3] == fb[:3]
        np.testing.assert_array_equal(fa[3], fb[3])
    assert any(not np.array_equal(fa[3], fc[3]) for fa, fc in zip(a, c, strict=False))


def test_frames_come_in_exposure_order_with_truth():
    wall = SimulatedWall("resting-marker", seconds=1.0, seed=2)
    frames = list(wall.frames())
    starts = [wall.truth(f.camera, f.index).exposure_start_s for f in frames]
    assert starts == sorted(starts)
    assert {f.camera for f in frames} == set(IR_CAMERA_NAMES)
    truth = wall.truth(frames[0].camera, frames[0].index)
    assert truth.line_time_s == pytest.approx(SimParameters().camera.line_time_s)
    assert truth.visible.tolist() == [True]


def test_unsynchronised_cameras_have_their_own_phase_and_crowded_hosts_fluctuate():
    params = SimParameters()
    rng = np.random.default_rng(0)
    period = params.camera.frame_period_s
    two = [frame_schedule(60.0, params, rng, cameras_on_host=2) for _ in range(4)]
    phases = [s.exposure_start_s[0] for s in two]
    assert np.ptp(phases) > 0.1 * period
    for schedule in two:
        intervals = np.diff(schedule.exposure_start_s)
        assert np.std(intervals) < 1e-5  # a free-running camera keeps its rate
        assert np.mean(intervals) == pytest.approx(period, rel=1e-3)
        assert 0.95 < schedule.delivered.mean() <= 1.0
    crowded = frame_schedule(60.0, params, rng, cameras_on_host=4)
    assert np.std(np.diff(crowded.exposure_start_s)) > 3e-3
    assert crowded.delivered.mean() < 0.95
    ideal = frame_schedule(1.0, params, rng, synchronised=True)
    np.testing.assert_allclose(ideal.exposure_start_s, np.arange(30) * period)


def test_rendered_checkerboard_and_wall_board_recover_the_true_cameras():
    runs = simulated_calibration(("left-high", "right-low"), n_poses=14, seed=8)
    for name in ("left-high", "right-low"):
        run = runs[name]
        truth, camera = run["truth"], run["intrinsics"].camera
        assert truth.name == name and len(run["views"]) == 14
        np.testing.assert_allclose([camera.K[0, 0], camera.K[1, 1]], [truth.K[0, 0], truth.K[1, 1]],
                                   rtol=5e-3)
        assert np.linalg.norm(run["extrinsics"].camera.center - truth.center) < 5.0
        np.testing.assert_allclose(run["figures"]["fx error (%)"], 100 * (camera.K[0, 0] / truth.K[0, 0] - 1))


def test_camera_file_of_the_simulation_is_the_truth(tmp_path):
    from vreelab.camera import load_cameras, save_cameras

    wall = SimulatedWall("empty", seconds=0.1, seed=1, include_rgb=True)
    save_cameras(tmp_path / "cams.json", wall.cameras)
    loaded = load_cameras(tmp_path / "cams.json")
    assert [c.name for c in loaded] == [*IR_CAMERA_NAMES, "left-rgb", "right-rgb"]
    assert [c.image_size for c in loaded[:4]] == [(1080, 1920)] * 4
    assert loaded[4].image_size == (1920, 1080) and loaded[4].role == "rgb"
    # RGB camera at 1.4 m above the floor, IR cameras 2 m apart per rig.
    floor = SimParameters().layout.wall_y_mm[0]
    assert loaded[4].center[1] - floor == pytest.approx(1400.0)
    assert loaded[0].center[1] - loaded[1].center[1] == pytest.approx(2000.0)
    # Diagonal field of view 78 degrees at 1920 x 1080.
    f = loaded[0].K[0, 0]
    assert 2 * np.degrees(np.arctan(np.hypot(960, 540) / f)) == pytest.approx(78.0)
    assert all(isinstance(c, Camera) for c in loaded)


def test_empty_scene_shows_only_interference_and_a_flickering_spot_changes():
    wall = SimulatedWall("empty", seconds=0.5, seed=3)
    name = IR_CAMERA_NAMES[0]
    images = [wall.render_frame(name, i).image for i in range(10)]
    spots = wall.renderers[name].interference
    assert len(spots) >= 1 and any(s.flicker for s in spots)
    steady = next(s for s in spots if not s.flicker)
    flickering = next(s for s in spots if s.flicker)

    def level(image, spot):
        u, v = np.round(spot.center_px).astype(int)
        return float(image[v - 1:v + 2, u - 1:u + 2].mean())

    assert np.ptp([level(im, steady) for im in images]) < 0.1 * np.mean([level(im, steady)
                                                                          for im in images])
    assert np.ptp([level(im, flickering) for im in images]) > 20


def test_marker_behind_the_torso_is_invisible_and_not_drawn():
    wall = SimulatedWall("climber", seconds=20.0, seed=0, synchronised=True)
    name = "left-high"
    camera = next(c for c in wall.cameras if c.name == name)
    schedule = wall.schedules[name]
    hidden = None
    for index in range(len(schedule.exposure_start_s)):
        truth = wall.truth(name, index)
        if not truth.visible.all():
            hidden = truth
            break
    assert hidden is not None, "the climber never hid a marker from the left-high camera"
    m = int(np.flatnonzero(~hidden.visible)[0])
    # The occlusion is the body's: the sight line from the marker to the camera hits a solid.
    from vreelab.sim.climber import occluded

    mid = hidden.exposure_start_s + 0.015
    position = wall.marker_positions([mid])[0]
    assert occluded(wall.scene.climber.solids(mid), position[m:m + 1], camera.center[None])[0, 0]
    image = wall.render_frame(name, hidden.index).image
    uv = project_points(camera, position[m])
    u, v = np.round(uv).astype(int)
    width, height = camera.image_size
    if 10 <= u < width - 10 and 10 <= v < height - 10:
        assert image[v - 6:v + 7, u - 6:u + 7].max() < 100
    visible = int(np.flatnonzero(hidden.visible)[0]) if hidden.visible.any() else None
    if visible is not None:
        uv = project_points(camera, position[visible])
        u, v = np.round(uv).astype(int)
        if 10 <= u < width - 10 and 10 <= v < height - 10:
            assert image[v - 6:v + 7, u - 6:u + 7].max() == 255


def test_mjpeg_artefacts_change_the_frame_but_not_the_spot_centre():
    jpeg = replace(QUIET, noise=replace(QUIET.noise, jpeg_quality=80))
    sim_camera = build_cameras(QUIET, seed=0, include_rgb=False)[0]
    point = np.array([100.0, -200.0, 250.0])
    plain = IRRenderer(sim_camera, QUIET, seed=1).render(0.0, still(point))
    compressed = IRRenderer(sim_camera, jpeg, seed=1).render(0.0, still(point))
    assert not np.array_equal(plain, compressed)
    uv = project_points(sim_camera.camera, point)
    np.testing.assert_allclose(centroid(compressed, uv), uv, atol=0.1)
