"""Blob detection against the simulator's truth, a plain reference implementation and real frames."""

from dataclasses import replace
from functools import cache

import cv2
import numpy as np
import pytest

from vreelab import datasets
from vreelab.camera import project_points, undistort_points
from vreelab.experiments import ir_noise
from vreelab.optical import THRESHOLD_DN, Blobs, adaptive_threshold, detect_blobs, interference_mask
from vreelab.sim.markers import spot_profile
from vreelab.sim.params import SimParameters
from vreelab.sim.render import IRRenderer
from vreelab.sim.wall import IR_CAMERA_NAMES, build_cameras
from vreelab.sources.images import read_image
from vreelab.sources.simulator import SimulatedWall

QUIET = replace(SimParameters(), noise=replace(SimParameters().noise, background_dn=0.0, read_noise_dn=0.0,
                                            shot_noise_dn=0.0))
MASK_FRAMES = 60  # two seconds of the empty tracking area (thesis 5.2.1: "several seconds")


def still(points):
    points = np.asarray(points, float).reshape(-1, 3)
    return lambda t: np.broadcast_to(points, (len(np.atleast_1d(t)), *points.shape))


@cache
def wall(scene, seed, quiet=False):
    seconds = 3 if scene == "empty" else 2  # the empty area: the mask's frames and fresh ones
    return SimulatedWall(scene, seconds=seconds, seed=seed, params=QUIET if quiet else None)


@cache
def empty_area_mask(seed, camera):
    empty = wall("empty", seed)
    return interference_mask(empty.render_frame(camera, i).image for i in range(MASK_FRAMES))


def true_image_positions(sim, camera, index):
    """Where each marker is imaged: at the time its own sensor line was exposed (rolling shutter)."""
    truth = sim.truth(camera, index)
    sim_camera = sim._sim_camera(camera)
    n = len(sim.marker_names)
    t = np.full(n, truth.exposure_start_s + 0.5 / sim.params.camera.fps)
    for _ in range(4):
        points = np.array([sim.marker_positions(t[m])[0, m] for m in range(n)])
        uv = project_points(sim_camera.camera, points)
        line = sim_camera.line_index(uv[:, 1], uv[:, 0])
        t = truth.exposure_start_s + line * truth.line_time_s + 0.5 * truth.exposure_s
    return uv, truth.visible


def match_markers(sim, camera, index, blobs, mask, clearance_px=12):
    """Errors of the markers that must be found, the number missed and the number of extra blobs.

    A marker must be found when it is visible, inside the frame and no masked pixel lies
    within ``clearance_px`` of it; a blob near a marker that fails only the last test may
    or may not be found (it is partly masked) and counts neither way.
    """
    uv, visible = true_image_positions(sim, camera, index)
    width, height = sim._sim_camera(camera).camera.image_size
    inside = visible & np.all((uv > 10) & (uv < np.array([width, height]) - 10), axis=1)
    errors, missed, claimed = [], 0, set()
    for m in np.flatnonzero(inside):
        u, v = np.round(uv[m]).astype(int)
        clear = mask[max(v - clearance_px, 0):v + clearance_px + 1,
                     max(u - clearance_px, 0):u + clearance_px + 1].all()
        distance = np.linalg.norm(blobs.xy - uv[m], axis=1) if len(blobs) else np.array([np.inf])
        j = int(np.argmin(distance))
        if distance[j] < 2.0:
            claimed.add(j)
            if clear:
                errors.append(blobs.xy[j] - uv[m])
        elif clear:
            missed += 1
    return np.array(errors).reshape(-1, 2), missed, len(blobs) - len(claimed)


# --- the simulated wall --------------------------------------------------------------------

@pytest.mark.parametrize("scene", ["climber", "platform-vertical"])
def test_every_visible_marker_found_once_with_a_small_error(scene):
    errors, missed, extra = [], 0, 0
    for seed in (0, 1):
        sim = wall(scene, seed)
        for camera in IR_CAMERA_NAMES:
            mask = empty_area_mask(seed, camera)
            for index in range(0, 60, 6):
                blobs = detect_blobs(sim.render_frame(camera, index).image, mask=mask)
                e, m, x = match_markers(sim, camera, index, blobs, mask)
                errors.append(e)
                missed += m
                extra += x
    errors = np.concatenate(errors)
    assert missed == 0
    assert extra == 0
    assert len(errors) > (150 if scene == "climber" else 60)
    # Default noise, moving markers, rolling shutter and motion blur: measured RMS 0.015 px,
    # largest 0.044 px (climber); the bounds leave room for other seeds.
    distance = np.linalg.norm(errors, axis=1)
    assert np.sqrt(np.mean(distance**2)) < 0.03
    assert distance.max() < 0.1


def test_noise_free_resting_marker_centroid_is_its_projection():
    sim = wall("resting-marker", 0, quiet=True)
    for camera in IR_CAMERA_NAMES:
        image = sim.render_frame(camera, 0).image
        truth = project_points(sim._sim_camera(camera).camera, sim.marker_positions(0.0)[0])
        blobs = detect_blobs(image)  # no mask needed away from the interference
        near = np.linalg.norm(blobs.xy - truth, axis=1) < 2
        assert near.sum() == 1
        np.testing.assert_allclose(blobs.xy[near], truth, atol=0.01)  # measured <= 0.002 px
        integer = detect_blobs(image, centroid="integer")
        np.testing.assert_array_equal(integer.xy, np.round(integer.xy))
        np.testing.assert_array_equal(integer.area, blobs.area)


def test_noise_free_markers_anywhere_at_one_to_four_metres():
    rng = np.random.default_rng(7)
    errors = []
    for k, sim_camera in enumerate(build_cameras(QUIET, seed=2, include_rgb=False)):
        camera = sim_camera.camera
        renderer = IRRenderer(sim_camera, QUIET, seed=k)
        width, height = camera.image_size
        for _ in range(10):
            target = rng.uniform([40, 40], [width - 40, height - 40])
            ray = np.append(undistort_points(camera, target), 1.0)
            point = camera.R.T @ (ray / np.linalg.norm(ray) * rng.uniform(1000, 4000) - camera.t)
            blobs = detect_blobs(renderer.render(0.0, still(point)))
            assert len(blobs) == 1
            errors.append(blobs.xy[0] - project_points(camera, point))
    assert np.abs(errors).max() < 0.01


def test_weighted_centroids_are_continuous_and_rounded_ones_discrete():
    """Thesis 6.2.2, Fig. 6.3: a resting marker's positions fell into 2-3 discrete values."""
    sim = wall("resting-marker", 0)
    weighted_errors, integer_errors, flipped = [], [], []
    for camera in IR_CAMERA_NAMES:
        mask = empty_area_mask(0, camera)
        truth = project_points(sim._sim_camera(camera).camera, sim.marker_positions(0.0)[0])
        frames = [sim.render_frame(camera, i).image for i in range(60)]
        weighted = np.array([detect_blobs(f, mask=mask).xy[0] for f in frames])
        integer = np.array([detect_blobs(f, mask=mask, centroid="integer").xy[0] for f in frames])
        assert len(np.unique(weighted, axis=0)) == 60
        np.testing.assert_array_equal(integer, np.round(integer))
        for axis in range(2):
            assert len(np.unique(integer[:, axis])) <= 2
        assert len(np.unique(integer, axis=0)) <= 3
        assert np.all(weighted.std(axis=0) < 0.03)  # measured 0.010-0.012 px
        # Rounding either freezes a resting marker (no jitter, up to half a pixel off) or,
        # near a half pixel, flips it between two values: then it jitters far more.
        for axis in range(2):
            if len(np.unique(integer[:, axis])) > 1:
                flipped.append(integer[:, axis].std() / weighted[:, axis].std())
        weighted_errors.append(weighted - truth)
        integer_errors.append(integer - truth)
    rms = [np.sqrt(np.mean(np.sum(np.concatenate(e) ** 2, axis=1))) for e in (weighted_errors,
                                                                          integer_errors)]
    assert rms[0] < 0.02
    assert rms[1] > 10 * rms[0]
    assert len(flipped) >= 1 and min(flipped) > 10  # right-low's y sits near a half pixel


def test_rounded_centroid_jumps_where_the_marker_sits_on_a_half_pixel():
    """Where rounding flips, the integer centroid jitters by a whole pixel; the weighted one does not."""
    params = SimParameters()
    sim_camera = build_cameras(params, seed=0, include_rgb=False)[0]
    camera = sim_camera.camera
    renderer = IRRenderer(sim_camera, params, seed=3)
    target = np.array([500.5, 900.0])  # a half pixel in x
    ray = np.append(undistort_points(camera, target), 1.0)
    point = camera.R.T @ (ray / np.linalg.norm(ray) * 2500.0 - camera.t)
    np.testing.assert_allclose(project_points(camera, point), target, atol=1e-9)
    frames = [renderer.render(k / 30, still(point), frame_key=k) for k in range(60)]
    weighted = np.array([detect_blobs(f).xy[0] for f in frames])
    integer = np.array([detect_blobs(f, centroid="integer").xy[0] for f in frames])
    assert set(np.unique(integer[:, 0])) == {500.0, 501.0}
    assert len(np.unique(integer, axis=0)) == 2
    assert len(np.unique(weighted, axis=0)) == 60
    assert integer[:, 0].std() > 10 * weighted[:, 0].std()
    np.testing.assert_allclose(weighted.mean(axis=0), target, atol=0.01)


def test_interference_mask_removes_the_spots_and_keeps_the_markers():
    for seed in (0, 1):
        sim, empty = wall("climber", seed), wall("empty", seed)
        for camera in IR_CAMERA_NAMES:
            spots = sim.renderers[camera].interference
            # Same seed, same camera: the empty scene has the same interference.
            assert [s.center_px for s in empty.renderers[camera].interference] == \
                [s.center_px for s in spots]
            centers = np.array([s.center_px for s in spots])
            reach = np.array([s.radius_px for s in spots]) + 5
            mask = empty_area_mask(seed, camera)
            for index in (MASK_FRAMES, MASK_FRAMES + 7):  # frames not used for the mask
                image = empty.render_frame(camera, index).image
                unmasked = detect_blobs(image)
                assert len(unmasked) >= 1
                to_spot = np.linalg.norm(unmasked.xy[:, None] - centers, axis=2)
                assert np.all((to_spot < reach).any(axis=1))
                assert len(detect_blobs(image, mask=mask)) == 0
            for index in (0, 20, 40):
                blobs = detect_blobs(sim.render_frame(camera, index).image, mask=mask)
                if len(blobs):
                    to_spot = np.linalg.norm(blobs.xy[:, None] - centers, axis=2)
                    assert np.all(to_spot > reach)
                _, missed, extra = match_markers(sim, camera, index, blobs, mask)
                assert missed == 0 and extra == 0
            # Nothing else is masked: every masked pixel lies near a spot.
            rows, cols = np.nonzero(~mask)
            to_spot = np.linalg.norm(np.column_stack([cols, rows])[:, None] - centers, axis=2)
            assert np.all((to_spot < reach + 3).any(axis=1))


# --- search windows --------------------------------------------------------------------------

def test_windows_find_the_same_blobs_as_the_full_frame():
    sim = wall("climber", 0)
    camera = IR_CAMERA_NAMES[0]
    mask = empty_area_mask(0, camera)
    checked = 0
    for index in (0, 15, 30):
        image = sim.render_frame(camera, index).image
        full = detect_blobs(image, mask=mask)
        uv, visible = true_image_positions(sim, camera, index)
        for offset in (np.zeros(2), np.array([9.0, -7.0])):
            predicted = uv[visible] + offset  # a prediction a few pixels off
            near = detect_blobs(image, mask=mask, windows=predicted, window_radius_px=20)
            inside = (np.abs(full.xy[:, None] - predicted).max(axis=2) < 20).any(axis=1)
            assert inside.sum() == visible.sum()
            np.testing.assert_allclose(near.xy, full.xy[inside], atol=1e-9)
            np.testing.assert_array_equal(near.area, full.area[inside])
            np.testing.assert_array_equal(near.peak, full.peak[inside])
            checked += 1
        # Two windows on the same marker find it once; a window on empty wall finds nothing.
        twice = detect_blobs(image, mask=mask, windows=[uv[0], uv[0] + 3], window_radius_px=[15, 15])
        assert len(twice) == 1
        nearest = np.argmin(np.linalg.norm(full.xy - uv[0], axis=1))
        np.testing.assert_allclose(twice.xy, full.xy[[nearest]])
        assert len(detect_blobs(image, mask=mask, windows=[[30.0, 30.0]])) == 0
    assert checked == 6


def test_a_window_cutting_a_blob_measures_it_whole():
    image = np.zeros((200, 300), np.uint8)
    rows, cols = np.mgrid[0:200, 0:300]
    image[:] = np.clip(spot_profile(np.hypot(cols - 150.3, rows - 100.6), 9.0, 0.7, 300.0), 0, 255)
    # A fixed threshold: the windows' own adaptive one would see other pixels than the frame's.
    full = detect_blobs(image, threshold_dn=THRESHOLD_DN)
    assert len(full) == 1
    for center, radius in (((150, 100), 3), ((162, 100), 4), ((150, 90), 2.5)):
        cut = detect_blobs(image, threshold_dn=THRESHOLD_DN, windows=[center], window_radius_px=radius)
        np.testing.assert_allclose(cut.xy, full.xy, atol=1e-12)
        np.testing.assert_array_equal(cut.area, full.area)
    # A window beside the blob (not touching it) finds nothing.
    assert len(detect_blobs(image, windows=[(150, 130)], window_radius_px=5)) == 0


def test_glare_larger_than_a_window_can_grow_to_is_dropped():
    image = np.zeros((400, 400), np.uint8)
    image[50:350, 100:110] = 255  # a long streak: more pixels than a marker, beyond the reach
    image[200:210, 300:310] = 255
    blobs = detect_blobs(image, windows=[(105, 200), (305, 205)], window_radius_px=10)
    np.testing.assert_allclose(blobs.xy, [[304.5, 204.5]])


# --- against a plain reference ---------------------------------------------------------------

def reference_blobs(image, mask, threshold, min_area, max_area, centroid):
    """The definition of :func:`detect_blobs`, computed over the whole frame, blob by blob."""
    foreground = (image > threshold) & mask
    n, labels = cv2.connectedComponents(foreground.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    spread = labels.astype(np.float32)
    near = cv2.dilate(spread, np.ones((5, 5), np.uint8)).astype(int)
    far = cv2.dilate(spread, np.ones((7, 7), np.uint8)).astype(int)
    # Pixels within 3 px of two blobs take part in neither.
    lowest = np.full(labels.shape, n)
    for k in range(n - 1, 0, -1):
        lowest[cv2.dilate((labels == k).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0] = k
    shared = (lowest != far) & (far > 0) & (labels == 0)
    usable = mask & ~shared
    extended = np.where(labels > 0, labels, near) * usable
    ring = np.where((extended == 0) & usable, far, 0)
    rows, cols = np.mgrid[0:image.shape[0], 0:image.shape[1]]
    out = []
    for k in range(1, n):
        blob = labels == k
        if not min_area <= blob.sum() <= max_area:
            continue
        values = image[ring == k]
        background = np.floor(values.mean() + 0.5) if len(values) else 0
        weight = np.where(extended == k, np.maximum(image.astype(int) - background, 0), 0)
        flux = weight.sum()
        if centroid == "weighted":
            xy = [(weight * cols).sum() / flux, (weight * rows).sum() / flux]
        else:
            xy = [cols[blob].mean(), rows[blob].mean()]
            if centroid == "integer":
                xy = np.floor(np.array(xy) + 0.5)
        out.append((*xy, blob.sum(), image[blob].max(), flux, k))
    out = np.array(out).reshape(-1, 6)
    return out[np.lexsort((out[:, 0], out[:, 1]))], labels


def synthetic_frame(rng, height, width):
    image = rng.integers(0, 4, (height, width)).astype(float)
    rows, cols = np.mgrid[0:height, 0:width]
    for _ in range(rng.integers(1, 12)):
        if rng.random() < 0.3:  # on or near an edge
            center = rng.choice([-2.0, 1.0, width - 2.0, width + 1.0]), rng.uniform(0, height)
            center = center if rng.random() < 0.5 else (rng.uniform(0, width), rng.choice([-1.0, height]))
        else:
            center = rng.uniform(0, width), rng.uniform(0, height)
        radius = rng.uniform(0.8, 9.0)
        image += spot_profile(np.hypot(cols - center[0], rows - center[1]), radius, 0.7,
                              rng.uniform(90, 400))
        if rng.random() < 0.3:  # a close neighbour
            image += spot_profile(np.hypot(cols - center[0] - 2 * radius - rng.uniform(1, 6),
                                           rows - center[1]), radius, 0.7, 250)
    for _ in range(rng.integers(0, 6)):  # specks
        image[rng.integers(0, height), rng.integers(0, width)] = 200
    image += rng.random() * 12  # a raised background
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("shape", [(37, 53), (64, 100), (97, 161), (200, 333), (1, 50), (50, 1),
                                   (130, 66)])
def test_matches_the_reference_definition(shape):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    for trial in range(6):
        image = synthetic_frame(rng, *shape)
        mask = np.ones(shape, bool)
        if trial % 2:
            y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
            mask[max(y - 6, 0):y + 6, max(x - 9, 0):x + 9] = False
        threshold = int(rng.choice([40, 64, 100]))
        for centroid in ("weighted", "binary", "integer"):
            blobs = detect_blobs(image, threshold_dn=threshold, mask=mask, min_area_px=3, max_area_px=400,
                                 centroid=centroid, max_bright_fraction=1.0)
            expected, _ = reference_blobs(image, mask, threshold, 3, 400, centroid)
            assert len(blobs) == len(expected), (trial, centroid)
            np.testing.assert_allclose(blobs.xy, expected[:, :2], atol=1e-9)
            np.testing.assert_array_equal(blobs.area, expected[:, 2])
            np.testing.assert_array_equal(blobs.peak, expected[:, 3])
            np.testing.assert_allclose(blobs.flux, expected[:, 4])


def test_windows_match_the_reference_definition():
    """Windows give the full frame's blobs with a pixel in a window, measured whole."""
    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(30):
        shape = (int(rng.integers(40, 160)), int(rng.integers(40, 160)))
        image = synthetic_frame(rng, *shape)
        mask = np.ones(shape, bool)
        expected, labels = reference_blobs(image, mask, 64, 3, 400, "weighted")
        if len(expected) == 0:
            continue
        picked = expected[rng.choice(len(expected), min(3, len(expected)), replace=False)]
        centers = np.vstack([picked[:, :2] + rng.uniform(-6, 6, (len(picked), 2)),
                             rng.uniform(0, shape[::-1], (1, 2))])
        radius = rng.uniform(2, 12, len(centers))
        blobs = detect_blobs(image, threshold_dn=64, mask=mask, min_area_px=3, max_area_px=400,
                             windows=centers, window_radius_px=radius, max_bright_fraction=1.0)
        rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
        in_window = np.zeros(shape, bool)
        for (cx, cy), r in zip(centers, radius, strict=True):
            in_window |= (np.abs(cols - cx) <= r) & (np.abs(rows - cy) <= r)
        reaches = np.array([np.any(in_window[labels == k]) for k in expected[:, 5]], bool)
        assert len(blobs) == reaches.sum(), trial
        np.testing.assert_allclose(blobs.xy, expected[reaches, :2], atol=1e-9)
        np.testing.assert_array_equal(blobs.area, expected[reaches, 2])
        np.testing.assert_allclose(blobs.flux, expected[reaches, 4])
        checked += reaches.sum()
    assert checked > 40


# --- real frames -----------------------------------------------------------------------------

def test_real_frames_one_blob_outside_the_overlay():
    folder = datasets.data_path("ir", "luo-3cam")
    offsets = []
    for c in range(3):
        for i in range(5):
            bgr = read_image(folder / f"camera_{c}" / f"image_{i}.jpg")
            gray = ir_noise.reduce_to_gray(bgr)
            overlay = ir_noise.overlay_mask(bgr)
            blobs = detect_blobs(gray, mask=~overlay)
            assert len(blobs) == 1, (c, i)
            assert blobs.peak[0] >= 250
            # The overlay's text is bright too: a fixed low threshold picks it up, the adaptive
            # one (a fraction of the way to the saturated marker) does not.
            assert len(detect_blobs(gray, threshold_dn=THRESHOLD_DN)) > 1
            assert len(detect_blobs(gray)) == 1
            fit = ir_noise.fit_spot(gray, ir_noise.find_spots(gray, overlay)[0], overlay)
            offsets.append(np.linalg.norm(blobs.xy[0] - fit.center))
    # The spot-model fit and the weighted centroid agree (the overlay's dot punches a hole
    # into the spot that the fit bridges; camera_1/image_4 is a glaring near marker).
    assert max(offsets) < 1.0
    assert np.median(offsets) < 0.2


# --- bad input -------------------------------------------------------------------------------

def test_bad_frames_raise_or_give_no_blobs():
    for empty in (np.zeros((0, 0), np.uint8), np.zeros((0, 10), np.uint8), np.zeros((10, 0), np.uint8)):
        with pytest.raises(ValueError, match="image"):
            detect_blobs(empty)
    with pytest.raises(ValueError, match="image"):
        detect_blobs(np.zeros((20, 20), np.float32))
    with pytest.raises(ValueError, match="image"):
        detect_blobs(np.zeros((20, 20, 3), np.uint8))
    with pytest.raises(ValueError, match="image"):
        detect_blobs(np.zeros(20, np.uint8))
    white = np.full((1920, 1080), 255, np.uint8)
    assert len(detect_blobs(white)) == 0
    assert len(detect_blobs(white, windows=[[500.0, 900.0]])) == 0
    assert len(detect_blobs(np.zeros((1920, 1080), np.uint8))) == 0
    # More than 2 % of the frame above the threshold: blinded, no blobs, even if scattered.
    speckled = np.zeros((480, 640), np.uint8)
    speckled.ravel()[np.random.default_rng(0).choice(speckled.size, speckled.size // 30, replace=False)] = 200
    assert len(detect_blobs(speckled, min_area_px=1)) == 0
    assert len(detect_blobs(speckled, min_area_px=1, max_bright_fraction=1.0)) > 100


def test_bad_arguments_name_themselves():
    image = np.zeros((40, 40), np.uint8)
    for kwargs, name in [({"mask": np.ones((40, 41), bool)}, "mask"),
                         ({"mask": np.ones((40, 40), np.uint8)}, "mask"),
                         ({"centroid": "median"}, "centroid"),
                         ({"threshold_dn": 255}, "threshold_dn"),
                         ({"threshold_dn": float("nan")}, "threshold_dn"),
                         ({"min_area_px": 0}, "min_area_px"),
                         ({"min_area_px": 10, "max_area_px": 5}, "max_area_px"),
                         ({"max_bright_fraction": 0.0}, "max_bright_fraction"),
                         ({"windows": [1.0, 2.0]}, "windows"),
                         ({"windows": [[np.nan, 2.0]]}, "windows"),
                         ({"windows": [[1.0, 2.0]], "window_radius_px": 0}, "window_radius_px"),
                         ({"windows": [[1.0, 2.0]], "window_radius_px": [3, 4]}, "window_radius_px")]:
        with pytest.raises(ValueError, match=name):
            detect_blobs(image, **kwargs)


def test_noise_gives_finite_results():
    rng = np.random.default_rng(5)
    for _ in range(5):
        image = rng.integers(0, 256, (120, 90)).astype(np.uint8)
        for centroid in ("weighted", "binary", "integer"):
            blobs = detect_blobs(image, threshold_dn=200, centroid=centroid, min_area_px=1,
                                 max_bright_fraction=1.0)
            assert len(blobs) > 0
            assert np.all(np.isfinite(blobs.xy)) and np.all(np.isfinite(blobs.flux))
            assert np.all(blobs.flux > 0)


def test_blobs_container():
    empty = Blobs.empty()
    assert len(empty) == 0 and empty.xy.shape == (0, 2)
    blobs = Blobs([[1.0, 2.0], [3.0, 4.0]], [5, 6], [255, 200], [10.0, 20.0])
    assert len(blobs) == 2
    assert blobs.area.dtype == np.int64
    with pytest.raises(ValueError):
        blobs.xy[0, 0] = 7.0  # read-only
    with pytest.raises(ValueError, match="area"):
        Blobs([[1.0, 2.0]], [5, 6], [255], [10.0])


# --- the adaptive threshold ------------------------------------------------------------------

def test_adaptive_threshold_follows_background_noise_and_peak():
    rng = np.random.default_rng(5)
    for background, noise in ((0.0, 0.0), (40.0, 4.0), (90.0, 8.0)):
        image = np.clip(np.rint(background + noise * rng.standard_normal((480, 640))), 0, 255)
        image[200:210, 300:310] = 255  # a saturated spot
        image = image.astype(np.uint8)
        threshold, min_peak = adaptive_threshold(image)
        b, s, p = background, max(1.4826 * round(0.6745 * noise), 1.0), 255.0
        np.testing.assert_allclose(threshold, b + max(5 * s, 0.5 * (p - b)), atol=1.5)
        np.testing.assert_allclose(min_peak, b + 0.9 * (p - b), atol=1.5)
        blobs = detect_blobs(image)
        np.testing.assert_allclose(blobs.xy, [[304.5, 204.5]], atol=0.05)


def test_adaptive_threshold_without_a_spot_stays_above_the_noise():
    rng = np.random.default_rng(6)
    image = np.clip(np.rint(30 + 6 * rng.standard_normal((1080, 1920))), 0, 255).astype(np.uint8)
    threshold, _ = adaptive_threshold(image)
    assert threshold > 30 + 4 * 6  # 5 robust sigmas (the MAD rounds to whole grey levels)
    assert len(detect_blobs(image)) == 0
    assert len(detect_blobs(image, threshold_dn=THRESHOLD_DN)) == 0  # noise alone, no spot


def test_peak_test_drops_what_peaks_below_the_saturated_marker():
    image = np.zeros((200, 300), np.uint8)
    rows, cols = np.mgrid[0:200, 0:300]
    image[:] = np.clip(spot_profile(np.hypot(cols - 60.3, rows - 50.6), 4.0, 0.667, 276.0), 0, 255)
    image[120:126, 100:140] = 195  # a text-like bar of an overlay, below the marker's core
    image[150:170, 200:220] = np.maximum(image[150:170, 200:220], 120)  # a dim reflection
    blobs = detect_blobs(image)
    np.testing.assert_allclose(blobs.xy, [[60.3, 50.6]], atol=0.02)
    assert len(detect_blobs(image, threshold_dn=THRESHOLD_DN)) == 3
    # The operator may fix the threshold and still ask for the peak test.
    assert len(detect_blobs(image, threshold_dn=THRESHOLD_DN, min_peak_dn=200)) == 1


def test_adaptive_threshold_with_a_mask_uses_the_usable_pixels():
    image = np.zeros((256, 256), np.uint8)
    image[20:30, 20:30] = 255  # a masked lamp
    image[150:158, 150:158] = 180  # the only usable spot: the peak test follows it
    mask = np.ones(image.shape, bool)
    mask[10:40, 10:40] = False
    threshold, min_peak = adaptive_threshold(image, mask)
    np.testing.assert_allclose((threshold, min_peak), (90.0, 162.0))
    np.testing.assert_allclose(detect_blobs(image, mask=mask).xy, [[153.5, 153.5]])
    assert adaptive_threshold(image) == (127.5, 229.5)


def test_windows_take_the_adaptive_threshold_of_their_pixels():
    image = np.zeros((300, 300), np.uint8)
    rows, cols = np.mgrid[0:300, 0:300]
    image[:] = np.clip(spot_profile(np.hypot(cols - 100.4, rows - 80.2), 5.0, 0.667, 300.0), 0, 255)
    full = detect_blobs(image)
    cut = detect_blobs(image, windows=[(102, 78)], window_radius_px=20)
    np.testing.assert_allclose(cut.xy, full.xy, atol=1e-9)


def test_simulated_real_like_class_found_without_ghosts_on_defaults():
    from vreelab.experiments.optical import METHODS, clutter_conditions, clutter_sweep

    kept = ("bright background", "noisy", "text overlay", "reflections", "JPEG", "far markers")
    conditions = {k: v for k, v in clutter_conditions().items() if k in kept}
    table = clutter_sweep(trials=3, seed=2, conditions=conditions).set_index(["condition", "method"])
    defaults = table.xs("defaults", level="method")
    tuned = table.xs(next(k for k in METHODS if k != "defaults"), level="method")
    assert (defaults["found"] >= defaults["markers"] - 1).all()
    assert defaults["ghosts"].sum() == 0
    # The earlier simulator-tuned defaults: ghosts from the overlay, far markers outside the box.
    assert tuned.loc["text overlay", "ghosts"] > 0
    assert tuned.loc["far markers", "found"] < defaults.loc["far markers", "found"]
