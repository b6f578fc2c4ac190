"""Fits of the IR simulator's background and spot parameters, against synthetic truth and on real frames."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.special import ndtr

from vreelab import datasets
from vreelab.experiments import ir_noise
from vreelab.sim.markers import spot_profile
from vreelab.sources.images import read_gray, read_image

RNG_SEED = 20180601
EVALUATION = Path(__file__).resolve().parent.parent / "evaluation"


def clipped_normal_frames(mu, sigma, shape, seed):
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(mu + sigma * rng.standard_normal(shape)), 0, 255).astype(np.uint8)


def synthetic_spot(center, radius_px, psf_sigma_px, level_dn, background_dn=6.0, noise_dn=2.0,
                   shape=(64, 80), seed=RNG_SEED):
    """A spot as the simulator draws it: profile plus noise, rounded and clipped to 8 bits."""
    rng = np.random.default_rng(seed)
    clean = ir_noise.render_spot(shape, center, radius_px, psf_sigma_px, level_dn, background_dn, max_dn=1e9)
    return np.clip(np.rint(clean + rng.normal(0.0, noise_dn, shape)), 0, 255).astype(np.uint8)


# --- background ------------------------------------------------------------------------------

@pytest.mark.parametrize(("mu", "sigma"), [(-1.0, 1.5), (3.0, 2.0), (-4.0, 2.5)])
def test_fit_background_recovers_clipped_quantised_normal(mu, sigma):
    frames = clipped_normal_frames(mu, sigma, (4, 240, 320), RNG_SEED)
    fit = ir_noise.fit_background(frames)
    np.testing.assert_allclose(fit.level_dn, mu, atol=0.05)
    np.testing.assert_allclose(fit.read_noise_dn, sigma, rtol=0.05, atol=0.05)
    assert fit.n_pixels == frames.size
    np.testing.assert_allclose(fit.zero_fraction, np.mean(frames == 0))
    np.testing.assert_allclose(fit.zero_fraction, ndtr((0.5 - mu) / sigma), atol=0.005)
    if mu < 0:  # there the mean of the clipped values is far off; the fit is not
        assert frames.mean() - mu > 0.5


def test_fit_background_ignores_excluded_pixels():
    frames = clipped_normal_frames(-1.0, 1.5, (240, 320), RNG_SEED + 1)
    exclude = np.zeros(frames.shape, bool)
    exclude[100:130, 150:190] = True
    frames[exclude] = 255  # a saturated marker the exclusion must keep out
    fit = ir_noise.fit_background(frames, exclude)
    np.testing.assert_allclose([fit.level_dn, fit.read_noise_dn], [-1.0, 1.5], rtol=0.05, atol=0.05)
    assert fit.n_pixels == frames.size - exclude.sum()
    assert fit.above_10_fraction == 0.0
    unmasked = ir_noise.fit_background(frames)
    assert unmasked.above_10_fraction > 0.01


def test_fit_background_all_zero_is_not_identified():
    fit = ir_noise.fit_background(np.zeros((50, 60), np.uint8))
    assert np.isnan(fit.level_dn) and np.isnan(fit.read_noise_dn)
    assert fit.zero_fraction == 1.0


def test_fit_background_rejects_mismatched_exclusion():
    with pytest.raises(ValueError, match="exclude"):
        ir_noise.fit_background(np.zeros((3, 10, 10)), np.zeros((5, 5), bool))


@pytest.mark.parametrize(("mu", "sigma"), [(-1.0, 1.5), (-30.0, 2.0), (128.0, 30.0), (300.0, 5.0)])
def test_quantised_normal_probabilities_sum_to_one(mu, sigma):
    levels = np.arange(256)
    log_p = ir_noise.quantized_normal_log_probability(levels, mu, sigma)
    np.testing.assert_allclose(np.exp(log_p).sum(), 1.0, rtol=1e-9)
    direct = ndtr((levels + 0.5 - mu) / sigma) - ndtr((levels - 0.5 - mu) / sigma)
    direct[0], direct[-1] = ndtr((0.5 - mu) / sigma), 1 - ndtr((254.5 - mu) / sigma)
    ok = direct > 1e-9  # where the plain difference is still accurate
    np.testing.assert_allclose(np.exp(log_p[ok]), direct[ok], rtol=1e-6)
    assert np.all(np.isfinite(log_p[levels < mu + 20 * sigma]))


# --- spot -----------------------------------------------------------------------------------

@pytest.mark.parametrize(("radius", "sigma", "level"),
                         [(5.2, 1.0, 450.0), (4.0, 0.7, 300.0), (6.0, 1.3, 200.0)])
def test_fit_spot_recovers_synthetic_spot(radius, sigma, level):
    center = np.array([40.37, 31.71])
    image = synthetic_spot(center, radius, sigma, level)
    fit = ir_noise.fit_spot(image, center + np.array([0.8, -0.6]), censor_dn=255)
    np.testing.assert_allclose(fit.center, center, atol=0.05)
    np.testing.assert_allclose(fit.radius_px, radius, rtol=0.02)
    np.testing.assert_allclose(fit.psf_sigma_px, sigma, rtol=0.05)
    np.testing.assert_allclose(fit.level_dn, level, rtol=0.06)
    np.testing.assert_allclose(fit.background_dn, 6.0, atol=0.5)
    np.testing.assert_allclose(fit.rms_residual_dn, 2.0, rtol=0.15)
    np.testing.assert_allclose(spot_profile(fit.edge_radius_px, fit.radius_px, fit.psf_sigma_px,
                                            fit.level_dn) + fit.background_dn, 127.5, atol=1e-6)
    # Saturated fraction against the truth: disc pixels whose true value clips at 255.
    rows, cols = np.indices(image.shape)
    rho = np.hypot(cols - center[0], rows - center[1])
    inside = rho <= radius
    truth = np.mean(6.0 + spot_profile(rho[inside], radius, sigma, level) >= 255)
    np.testing.assert_allclose(fit.saturated_fraction, truth, atol=0.08)


def test_fit_spot_with_censoring_and_masked_dot():
    """The real frames' handling: a dot masked at the centre, values >= 220 censored."""
    center = np.array([30.62, 28.15])
    image = synthetic_spot(center, 4.5, 0.8, 400.0, shape=(60, 60), seed=RNG_SEED + 2)
    dot = np.zeros(image.shape, bool)
    dot[27:30, 29:32] = True
    image[dot] = 150  # what the overlay's dot does to the luma
    fit = ir_noise.fit_spot(image, center + 0.5, exclude=dot, censor_dn=ir_noise.CENSOR_DN)
    np.testing.assert_allclose(fit.center, center, atol=0.05)
    np.testing.assert_allclose(fit.radius_px, 4.5, rtol=0.03)
    np.testing.assert_allclose(fit.psf_sigma_px, 0.8, rtol=0.1)
    np.testing.assert_allclose(fit.level_dn, 400.0, rtol=0.15)
    assert fit.n_pixels == 31 * 31 - dot.sum()
    # Without the mask the dot drags the fit.
    unmasked = ir_noise.fit_spot(image, center + 0.5, censor_dn=ir_noise.CENSOR_DN)
    assert unmasked.rms_residual_dn > 2 * fit.rms_residual_dn


def test_fit_spot_with_fixed_psf():
    center = np.array([40.37, 31.71])
    image = synthetic_spot(center, 5.2, 1.0, 450.0)
    fit = ir_noise.fit_spot(image, center, censor_dn=255, psf_sigma_px=1.0)
    assert fit.psf_sigma_px == 1.0 and fit.stderr[3] == 0.0
    np.testing.assert_allclose([fit.radius_px, fit.level_dn], [5.2, 450.0], rtol=0.03)
    wrong = ir_noise.fit_spot(image, center, censor_dn=255, psf_sigma_px=2.0)
    assert wrong.rms_residual_dn > 1.2 * fit.rms_residual_dn


def test_fit_shared_psf_recovers_the_common_width():
    centers = [np.array([40.37, 31.71]), np.array([38.9, 30.2]), np.array([41.6, 33.05])]
    images = [synthetic_spot(c, r, 0.9, level, seed=RNG_SEED + k)
              for k, (c, r, level) in enumerate(zip(centers, (4.0, 5.0, 6.5), (300.0, 400.0, 600.0),
                                                   strict=True))]
    sigma, fits = ir_noise.fit_shared_psf(images, [c + 0.4 for c in centers], censor_dn=255)
    np.testing.assert_allclose(sigma, 0.9, rtol=0.05)
    np.testing.assert_allclose([f.radius_px for f in fits], [4.0, 5.0, 6.5], rtol=0.02)
    for fit, c in zip(fits, centers, strict=True):
        np.testing.assert_allclose(fit.center, c, atol=0.05)


def test_edge_radius_crosses_half_scale():
    edge = ir_noise.edge_radius_px(4.0, 0.8, 510.0, 0.0)
    np.testing.assert_allclose(spot_profile(edge, 4.0, 0.8, 510.0), 127.5)
    assert np.isnan(ir_noise.edge_radius_px(4.0, 0.8, 100.0, 0.0))  # never reaches half scale


def test_fit_spot_rejects_bad_input():
    image = np.zeros((20, 20))
    with pytest.raises(ValueError, match="center_guess"):
        ir_noise.fit_spot(image, [np.nan, 3])
    with pytest.raises(ValueError, match="center_guess"):
        ir_noise.fit_spot(image, [500, 500])
    with pytest.raises(ValueError, match="psf_sigma_px"):
        ir_noise.fit_spot(image, [10, 10], psf_sigma_px=0.0)


def test_jpeg_block_mask_covers_whole_blocks():
    mask = np.zeros((48, 64), bool)
    mask[20, 37] = True
    blocks = ir_noise.jpeg_block_mask(mask, block_px=16, margin_px=2)
    expected = np.zeros_like(mask)
    expected[16:32, 32:48] = True
    np.testing.assert_array_equal(blocks, expected)
    mask[20, 33] = True  # within 2 px of the block to the left
    assert ir_noise.jpeg_block_mask(mask, 16, 2)[16:32, 16:32].all()


def test_find_spots_orders_by_brightness_and_merges_a_cut_spot():
    image = np.zeros((60, 80))
    image += ir_noise.render_spot(image.shape, (20.3, 30.6), 4.0, 0.6, 300.0)
    image += ir_noise.render_spot(image.shape, (60.0, 15.0), 2.0, 0.6, 200.0)
    cut = np.zeros(image.shape, bool)
    cut[:, 20] = True  # a one-pixel gap through the first spot
    centers = ir_noise.find_spots(image, cut)
    assert len(centers) == 2
    np.testing.assert_allclose(centers[0], (20.3, 30.6), atol=0.15)
    np.testing.assert_allclose(centers[1], (60.0, 15.0), atol=0.15)


# --- the real frames -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def real_frames():
    frames = ir_noise.load_real_frames()
    for frame in frames:
        frame["fit"] = ir_noise.fit_spot(frame["gray"], frame["spots"][0], frame["overlay"])
    return frames


def test_real_frames_are_the_set_in_camera_order(real_frames):
    folder = datasets.data_path("ir", "luo-3cam")
    assert [(f["camera"], f["image"]) for f in real_frames] == [(c, i) for c in range(3) for i in range(5)]
    for frame in real_frames[::4]:
        path = folder / f"camera_{frame['camera']}" / f"image_{frame['image']}.jpg"
        np.testing.assert_array_equal(frame["bgr"], read_image(path))
        assert frame["path"] == path


def test_real_frames_one_spot_outside_the_overlay(real_frames):
    for frame in real_frames:
        assert len(frame["spots"]) == 1, (frame["camera"], frame["image"])
        # A plain grey threshold also picks up the overlay's text.
        assert len(ir_noise.find_spots(frame["gray"])) > 1
        np.testing.assert_allclose(frame["fit"].center, frame["spots"][0], atol=0.5)


def test_real_spot_centre_matches_the_recording_tools_dot(real_frames):
    """The tool drew its dot at its own centroid of the marker: an independent check of the centre.

    It printed and drew integer coordinates (truncated: its "(265, 276)" for our (265.5, 276.5)), so
    the dot sits half a pixel up and left of the centre on average.
    """
    offsets = []
    for frame in real_frames:
        bgr = frame["bgr"].astype(int)
        excess = bgr[:, :, 1] - np.maximum(bgr[:, :, 0], bgr[:, :, 2])
        near = ir_noise.disc_mask(excess.shape, [frame["fit"].center], 4.0)
        rows, cols = np.nonzero(near & (excess > ir_noise.OVERLAY_CORE_EXCESS_DN))
        w = excess[rows, cols]
        dot = np.array([np.average(cols, weights=w), np.average(rows, weights=w)])
        offsets.append(frame["fit"].center - dot)
    offsets = np.array(offsets)
    np.testing.assert_allclose(offsets, 0.5, atol=1.0)
    np.testing.assert_allclose(offsets.mean(axis=0), 0.5, atol=0.25)


def test_overlay_mask_covers_the_green_text(real_frames):
    for frame in real_frames:
        bgr, mask, gray = frame["bgr"].astype(int), frame["overlay"], frame["gray"]
        excess = bgr[:, :, 1] - np.maximum(bgr[:, :, 0], bgr[:, :, 2])
        assert 300 < mask.sum() < 800
        assert np.all(mask[excess > ir_noise.OVERLAY_CORE_EXCESS_DN])
        # Away from the marker, nothing unmasked is bright: the text is covered.
        away = ~ir_noise.disc_mask(gray.shape, frame["spots"], 12)
        assert gray[away & ~mask].max() < 128
        assert gray[away & mask].max() > 180
        # The marker's pixels around the dot are kept.
        assert np.count_nonzero(~mask & ir_noise.disc_mask(gray.shape, frame["spots"], 3) & (gray >= 210)) > 5


def test_gray_rule_is_read_gray(real_frames):
    frame = real_frames[0]
    np.testing.assert_array_equal(frame["gray"], read_gray(frame["path"]))
    np.testing.assert_array_equal(ir_noise.reduce_to_gray(frame["bgr"], "red"), frame["bgr"][:, :, 2])
    with pytest.raises(ValueError, match="rule"):
        ir_noise.reduce_to_gray(frame["bgr"], "infrared")


def test_real_spot_size_consistent_within_each_camera(real_frames):
    """The half-scale edge radius is stable; image_0 and image_1 repeat the same marker position."""
    for c in range(3):
        frames = [f for f in real_frames if f["camera"] == c]
        edge = np.array([f["fit"].edge_radius_px for f in frames])
        assert np.all((edge > 3.0) & (edge < 10.0))
        assert np.median(np.abs(edge - np.median(edge))) < 0.3
        first, second = frames[0]["fit"], frames[1]["fit"]
        np.testing.assert_allclose(first.edge_radius_px, second.edge_radius_px, atol=0.15)
        np.testing.assert_allclose(first.center, second.center, atol=0.5)


def test_real_background_is_black(real_frames):
    grays = np.stack([f["gray"] for f in real_frames])
    exclude = np.stack([f["background_exclude"] for f in real_frames])
    for f in real_frames:
        # The exclusion covers the overlay and every blob above 20 DN with a margin.
        assert np.all(f["background_exclude"][f["overlay"]])
        assert not np.any((f["gray"] > 20) & ~f["background_exclude"])
    fit = ir_noise.fit_background(grays, exclude)
    assert fit.zero_fraction > 0.999
    assert fit.above_10_fraction < 1e-5
    assert np.isfinite(fit.level_dn) and fit.level_dn < 0
    np.testing.assert_allclose(ndtr(fit.margin_sigma), fit.zero_fraction, atol=2e-5)


def test_evaluation_script_returns_finite_fits(tmp_path):
    spec = importlib.util.spec_from_file_location("fit_ir_noise", EVALUATION / "fit_ir_noise.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    summary = module.main(["--out", str(tmp_path)])
    assert summary["frames"] == 15 and summary["spots_per_frame"] == [1] * 15
    table = pd.read_csv(tmp_path / "ir_noise_fit.csv")
    assert len(table) == 15 and set(table["camera"]) == {0, 1, 2}
    np.testing.assert_allclose(table["edge_radius_px"].median(), summary["edge_radius_px"]["median"],
                               atol=1e-3)
    for name in ("edge_radius_px", "psf_sigma_px", "level_dn", "saturated_fraction", "distance_mm",
                 "sphere_radius_mm", "zero_fraction", "reprojection_error_px"):
        assert np.isfinite(summary[name]["median"]), name
    assert 3.0 < summary["edge_radius_px"]["median"] < 6.0
    assert 500 < summary["distance_mm"]["median"] < 2000
    assert 3.0 < summary["sphere_radius_from_edge_mm"]["median"] < 20.0
    assert summary["reprojection_error_px"]["median"] < 3.0
    pooled = summary["pooled_background"]
    assert np.isfinite(pooled["level_dn"]) and pooled["read_noise_dn"] > 0
    assert 0.1 < summary["shared_psf_sigma_px"] < 3.0
    rules = {row["rule"]: row for row in summary["gray_rules"]}
    assert rules["luma"]["overlay_text_peak_dn"] > 128  # no rule removes the overlay
