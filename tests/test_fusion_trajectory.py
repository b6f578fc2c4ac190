"""Tests of vreelab.fusion.trajectory: a marker's path fitted to its blobs, against the truth."""

import math

import numpy as np
import pytest

from vreelab.camera import project_points
from vreelab.fusion.trajectory import fit_trajectory
from vreelab.sim.wall import build_cameras

FRAME_S = 1.0 / 30.0
CAMERAS = [s.camera for s in build_cameras(include_rgb=False)]
START = np.array([-300.0, -600.0, 200.0])  # in front of the wall, seen by all four IR cameras


def reach(t, seed):
    """Reaches between holds within 250 mm of START (minimum jerk, 0.4-0.7 s each: up to about
    2 m/s, a climber's reach), pauses of 0.2-0.6 s between, plus a sway of a few mm."""
    rng = np.random.default_rng(seed)
    sway = 3.0 * np.sin(2 * np.pi * rng.uniform(0.5, 1.5, 3) * t[:, None] + rng.uniform(0, 6, 3))
    p = np.tile(START, (len(t), 1))
    here, start = START.copy(), 0.3
    while start < 30.0:  # the same reaches whatever the times asked for
        duration = rng.uniform(0.4, 0.7)
        direction = rng.normal(0.0, 1.0, 3) * np.array([1.0, 1.0, 0.3])
        hold = START + rng.uniform(100.0, 250.0) * direction / np.linalg.norm(direction)
        s = np.clip((t - start) / duration, 0.0, 1.0)[:, None]
        p = p + (hold - here) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        here, start = hold, start + duration + rng.uniform(0.2, 0.6)
    return p + sway


def blobs(seconds, seed, noise_px=0.2, dark=()):
    """Every camera's blob of the marker at its own frame times (phases up to a frame apart)."""
    rng = np.random.default_rng([seed, 7])
    times, cams, uv = [], [], []
    for k, camera in enumerate(CAMERAS):
        t = np.arange(0.05 + 0.25 * k * FRAME_S, seconds, FRAME_S)
        for a, b in dark:
            t = t[(t < a) | (t > b)]
        times.append(t)
        cams += [camera] * len(t)
        uv.append(project_points(camera, reach(t, seed)) + rng.normal(0.0, noise_px, (len(t), 2)))
    times = np.concatenate(times)
    order = np.argsort(times)
    return times[order], [cams[i] for i in order], np.concatenate(uv)[order]


def lagged(times, seed, lag_s):
    """The optical filter's outputs as a start: the truth late by ``lag_s``, at 60 Hz."""
    t = np.arange(0.05, times.max(), 0.5 * FRAME_S)
    return t, reach(np.maximum(t - lag_s, 0.0), seed)


def lag_of(t, fitted, truth):
    """The lag (s) of the fitted path behind the truth, least squares: fitted(t) = truth(t - lag)
    to first order, so fitted - truth = -lag v."""
    v = np.gradient(truth, t, axis=0)
    return -float(np.sum((fitted - truth) * v) / np.sum(v * v))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_fitted_path_follows_reaches_without_the_start_s_lag(seed):
    times, cams, uv = blobs(8.0, seed)
    t0, p0 = lagged(times, seed, 0.02)
    path = fit_trajectory(times, cams, uv, t0, p0)
    grid = np.arange(0.3, 7.7, 1.0 / 240.0)
    fitted, truth = path.positions(grid), reach(grid, seed)
    error = np.linalg.norm(fitted - truth, axis=1)
    start_error = np.linalg.norm(reach(np.maximum(grid - 0.02, 0.0), seed) - truth, axis=1)
    print(seed, np.sqrt(np.mean(error ** 2)), error.max(), np.sqrt(np.mean(start_error ** 2)),
          lag_of(grid, fitted, truth), path.residual_rms_px, path.iterations)
    # 0.2 px at about 2.5 m is about 0.3 mm per camera; four cameras: a few tenths of a mm.
    assert np.sqrt(np.mean(error ** 2)) < 0.5
    assert np.sqrt(np.mean(start_error ** 2)) > 10 * np.sqrt(np.mean(error ** 2))
    # No lag left: well under a millisecond (the alignment's clock offset goal is 2 ms).
    assert abs(lag_of(grid, fitted, truth)) < 0.3e-3
    # Reprojection errors as the blobs' noise (2-D RMS of 0.2 px per axis: 0.28 px).
    assert 0.2 < path.residual_rms_px < 0.4
    assert path.observations == len(times)


def test_a_gap_is_bridged_and_the_path_is_nan_outside_the_blobs():
    seed = 4
    times, cams, uv = blobs(6.0, seed, dark=[(2.0, 2.3)])
    t0, p0 = lagged(times, seed, 0.0)
    path = fit_trajectory(times, cams, uv, t0, p0)
    seen = np.arange(0.3, 1.9, 0.01)
    assert np.sqrt(np.mean(np.sum((path.positions(seen) - reach(seen, seed)) ** 2, 1))) < 0.5
    bridge = path.positions(np.arange(2.0, 2.3, 0.01))
    assert np.all(np.isfinite(bridge))
    assert np.all(np.isnan(path.positions([times.min() - 0.01, times.max() + 0.01])))


def test_a_blob_behind_its_camera_is_left_out():
    seed = 5
    times, cams, uv = blobs(4.0, seed)
    t0, p0 = lagged(times, seed, 0.0)
    # The start puts the first positions behind every camera (far behind the wall): those blobs
    # do not project at first, the others pull the path back.
    p0 = p0.copy()
    p0[:3] = p0[:3] - np.array([0.0, 0.0, 20000.0])
    path = fit_trajectory(times, cams, uv, t0, p0)
    grid = np.arange(0.3, 3.7, 0.01)
    assert np.sqrt(np.mean(np.sum((path.positions(grid) - reach(grid, seed)) ** 2, 1))) < 0.5


@pytest.mark.parametrize("change, message", [
    (lambda a: {**a, "uv": a["uv"][:, :1]}, "uv"),
    (lambda a: {**a, "cameras": a["cameras"][:-1]}, "cameras"),
    (lambda a: {**a, "initial_positions": a["initial_positions"][:-1]}, "initial_positions"),
    (lambda a: {**a, "times": np.full(len(a["times"]), math.nan)}, "times"),
    (lambda a: {**a, "initial_positions": np.full_like(a["initial_positions"], math.nan)},
     "initial_positions"),
    (lambda a: {**a, "initial_times": a["initial_times"] + 100.0}, "initial_times"),
    (lambda a: {**a, "knot_rate_hz": 0.0}, "knot_rate_hz"),
    (lambda a: {**a, "cutoff_hz": True}, "cutoff_hz"),
])
def test_bad_input_raises_value_errors_naming_the_argument(change, message):
    times, cams, uv = blobs(2.0, 6)
    t0, p0 = lagged(times, 6, 0.0)
    args = {"times": times, "cameras": cams, "uv": uv, "initial_times": t0, "initial_positions": p0}
    with pytest.raises(ValueError, match=message):
        fit_trajectory(**change(args))
