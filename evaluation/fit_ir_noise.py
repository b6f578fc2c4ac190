"""Fit the IR simulator's background and marker-spot parameters to the real frames of ``data/ir/luo-3cam``.

The provenance of the simulator's noise and spot numbers (design: "Honest figures"). For
each of the 15 frames (3 webcams x 5 triplets, 640 x 480 JPEG, one active IR marker) it
runs :mod:`vreelab.sim.ir_fit`:

* the overlay mask (the recording tool's green text and dot), the grey rule (BT.601
  luma) and the marker spot (the brightest blob outside the overlay);
* the background: a censored, quantised normal (:func:`~vreelab.experiments.ir_noise.fit_background`)
  over the pixels outside the JPEG blocks around the overlay and around every blob
  (the marker, its flare and any ambient IR source), per frame and pooled;
* the spot: :func:`~vreelab.experiments.ir_noise.fit_spot` with every parameter free, then with one
  PSF width shared by all frames (:func:`~vreelab.experiments.ir_noise.fit_shared_psf`), because a
  single small saturated spot hardly separates PSF, radius and level;
* the marker's 3-D position, triangulated from the three cameras with the set's
  calibration (poses in metres, converted to mm), its distance from each camera, and the
  implied physical radius of the real marker ``d * sin(atan(radius_px / f))`` (from the
  fitted disc radius and from the better-determined half-scale edge radius);
* the grey rules compared (luma, red, green, blue): overlay peak, spot residual, and
  the triangulation's reprojection error from each rule's spot centres;
* the spot fit's sensitivity to the censoring level (which values count as saturated).

Writes ``ir_noise_fit.csv`` (one row per frame), ``ir_gray_rules.csv`` and
``ir_spot_censoring.csv`` into ``--out`` and prints the tables and the medians with their
spread (quartiles, min, max; frames image_0 and image_1 of each camera show the marker at
the same place, so the 15 frames hold 12 positions). ``VREELAB_QUICK=1`` skips the
per-camera shared-PSF fits, the green and blue rules and the other censoring levels
(about ten seconds instead of thirty).

Usage: ``python evaluation/fit_ir_noise.py [--out FOLDER]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import pandas as pd

from vreelab import camera as geometry
from vreelab import datasets
from vreelab.experiments import ir_noise as ir_fit
from vreelab.sources.images import read_image

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
CAMERAS = (0, 1, 2)
IMAGES = (0, 1, 2, 3, 4)
#: Blobs above this (luma, DN) are kept out of the background: the marker and, in
#: camera_0/image_2, a faint ambient IR source (peak about 110 DN).
BLOB_THRESHOLD_DN = 20
#: Radius around each blob kept out of the background, px: the flare of the nearest,
#: brightest spot (camera_1/image_4) reaches about 60 px.
BLOB_CLEARANCE_PX = 64


def physical_radius_mm(radius_px, distance_mm, focal_px):
    """Sphere radius whose image radius is ``radius_px`` (inverse of markers.apparent_radius_px), mm."""
    return distance_mm * np.sin(np.arctan(np.asarray(radius_px, float) / focal_px))


def spread(values) -> dict:
    """Median, quartiles, min and max of the finite values."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": np.nan, "p25": np.nan, "p75": np.nan, "min": np.nan, "max": np.nan, "n": 0}
    p25, median, p75 = np.percentile(v, [25, 50, 75])
    return {"median": float(median), "p25": float(p25), "p75": float(p75),
            "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def background_exclusion(gray, overlay):
    """Overlay and blob neighbourhoods, widened to the JPEG blocks they touch."""
    blobs = ir_fit.find_spots(gray, overlay, threshold_dn=BLOB_THRESHOLD_DN)
    near = ir_fit.disc_mask(gray.shape, blobs, BLOB_CLEARANCE_PX)
    return ir_fit.jpeg_block_mask(overlay | near), len(blobs)


def nonzero_blocks(gray, exclude, block_px=ir_fit.JPEG_BLOCK_PX) -> tuple[int, int]:
    """Non-zero background pixels and the number of JPEG blocks they fall in."""
    rows, cols = np.nonzero((gray > 0) & ~exclude)
    blocks = set(zip((rows // block_px).tolist(), (cols // block_px).tolist(), strict=True))
    return int(rows.size), len(blocks)


def censor_sensitivity(frames, levels, known=None) -> pd.DataFrame:
    """The shared-PSF spot fit with different censoring levels: what the saturation rule decides.

    ``known`` maps a level to an already computed ``(sigma, fits)``.
    """
    known = known or {}
    rows = []
    for level in levels:
        sigma, fits = known.get(level) or ir_fit.fit_shared_psf(
            [f["gray"] for f in frames], [f["spots"][0] for f in frames], [f["overlay"] for f in frames],
            censor_dn=level)
        rows.append({"censor_dn": level, "psf_sigma_px": sigma}
                    | {name: spread([getattr(fit, name) for fit in fits])["median"]
                       for name in ("radius_px", "edge_radius_px", "level_dn", "saturated_fraction",
                                    "rms_residual_dn")})
    return pd.DataFrame(rows)


def compare_gray_rules(frames, cameras, rules) -> pd.DataFrame:
    """The same fits on each grey rule: how much overlay survives, spot residual, 3-D consistency."""
    rows = []
    for rule in rules:
        text_peak, rms, edge, zeros, uv = [], [], [], [], np.full((len(CAMERAS), len(IMAGES), 2), np.nan)
        for frame in frames:
            gray = ir_fit.reduce_to_gray(frame["bgr"], rule)
            overlay = frame["overlay"]
            guess = ir_fit.find_spots(gray, overlay)[0]
            fit = ir_fit.fit_spot(gray, guess, overlay)
            text = overlay & ~ir_fit.disc_mask(gray.shape, [fit.center], 2 * fit.edge_radius_px)
            text_peak.append(float(gray[text].max()))
            rms.append(fit.rms_residual_dn)
            edge.append(fit.edge_radius_px)
            zeros.append(ir_fit.fit_background(gray, frame["background_exclude"]).zero_fraction)
            uv[frame["camera"], frame["image"]] = fit.center
        seen = np.all(np.isfinite(uv), axis=(0, 2))
        triangulation = geometry.triangulate_points(cameras, uv[:, seen])
        rows.append({
            "rule": rule,
            "overlay_text_peak_dn": float(np.max(text_peak)),
            "spot_rms_residual_dn": float(np.median(rms)),
            "edge_radius_px": float(np.median(edge)),
            "background_zero_fraction": float(np.median(zeros)),
            "reprojection_error_px": float(np.nanmean(triangulation.errors_px)),
        })
    return pd.DataFrame(rows)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="folder for the CSV tables (default: evaluation/results)")
    args = parser.parse_args(argv)
    quick = os.environ.get("VREELAB_QUICK") == "1"

    folder = datasets.data_path("ir", "luo-3cam")
    cameras = datasets.luo3cam_cameras(folder)
    frames = []
    for c in CAMERAS:
        for i in IMAGES:
            bgr = read_image(folder / f"camera_{c}" / f"image_{i}.jpg")
            if bgr.ndim != 3:
                raise ValueError(f"{folder / f'camera_{c}' / f'image_{i}.jpg'}: expected a colour JPEG")
            gray = ir_fit.reduce_to_gray(bgr)
            overlay = ir_fit.overlay_mask(bgr)
            spots = ir_fit.find_spots(gray, overlay)
            if len(spots) == 0:
                raise ValueError(f"camera_{c}/image_{i}.jpg: no spot above 128 DN outside the overlay")
            exclude, n_blobs = background_exclusion(gray, overlay)
            frames.append({"camera": c, "image": i, "bgr": bgr, "gray": gray, "overlay": overlay,
                           "spots": spots, "n_blobs": n_blobs, "background_exclude": exclude})

    free = [ir_fit.fit_spot(f["gray"], f["spots"][0], f["overlay"]) for f in frames]
    backgrounds = [ir_fit.fit_background(f["gray"], f["background_exclude"]) for f in frames]
    pooled = ir_fit.fit_background(np.stack([f["gray"] for f in frames]),
                                   np.stack([f["background_exclude"] for f in frames]))
    shared_sigma, shared = ir_fit.fit_shared_psf([f["gray"] for f in frames],
                                                 [f["spots"][0] for f in frames],
                                                 [f["overlay"] for f in frames])
    per_camera_sigma = {}
    if not quick:
        for c in CAMERAS:
            chosen = [f for f in frames if f["camera"] == c]
            per_camera_sigma[c], _ = ir_fit.fit_shared_psf([f["gray"] for f in chosen],
                                                           [f["spots"][0] for f in chosen],
                                                           [f["overlay"] for f in chosen])

    uv = np.full((len(CAMERAS), len(IMAGES), 2), np.nan)
    for frame, fit in zip(frames, shared, strict=True):
        uv[frame["camera"], frame["image"]] = fit.center
    triangulation = geometry.triangulate_points(cameras, uv)

    rows = []
    for frame, fit, fit_shared, background in zip(frames, free, shared, backgrounds, strict=True):
        c, i = frame["camera"], frame["image"]
        camera = cameras[c]
        focal = float(np.mean([camera.K[0, 0], camera.K[1, 1]]))
        distance = float(np.linalg.norm(triangulation.points[i] - camera.center))
        nonzero = nonzero_blocks(frame["gray"], frame["background_exclude"])
        rows.append({
            "camera": c, "image": i, "n_spots": len(frame["spots"]), "n_blobs_20dn": frame["n_blobs"],
            "x_px": fit_shared.center[0], "y_px": fit_shared.center[1],
            "reprojection_error_px": float(triangulation.errors_px[c, i]),
            "background_level_dn": background.level_dn, "read_noise_dn": background.read_noise_dn,
            "zero_fraction": background.zero_fraction, "above_10_fraction": background.above_10_fraction,
            "background_pixels": background.n_pixels,
            "background_nonzero_pixels": nonzero[0], "background_nonzero_blocks": nonzero[1],
            "radius_px": fit.radius_px, "radius_stderr_px": fit.stderr[2],
            "psf_sigma_px": fit.psf_sigma_px, "psf_sigma_stderr_px": fit.stderr[3],
            "level_dn": fit.level_dn, "level_stderr_dn": fit.stderr[4],
            "edge_radius_px": fit.edge_radius_px, "saturated_fraction": fit.saturated_fraction,
            "spot_background_dn": fit.background_dn, "rms_residual_dn": fit.rms_residual_dn,
            "spot_pixels": fit.n_pixels,
            "shared_radius_px": fit_shared.radius_px, "shared_level_dn": fit_shared.level_dn,
            "shared_edge_radius_px": fit_shared.edge_radius_px,
            "shared_saturated_fraction": fit_shared.saturated_fraction,
            "shared_rms_residual_dn": fit_shared.rms_residual_dn,
            "distance_mm": distance, "focal_px": focal,
            "sphere_radius_mm": physical_radius_mm(fit_shared.radius_px, distance, focal),
            "sphere_radius_from_edge_mm": physical_radius_mm(fit_shared.edge_radius_px, distance, focal),
        })
    table = pd.DataFrame(rows)

    rules = ("luma", "red") if quick else ir_fit.GRAY_RULES
    gray_rules = compare_gray_rules(frames, cameras, rules)
    censor_levels = (ir_fit.CENSOR_DN,) if quick else (200, ir_fit.CENSOR_DN, 240, 255)
    censoring = censor_sensitivity(frames, censor_levels, {ir_fit.CENSOR_DN: (shared_sigma, shared)})

    summary_columns = [
        "background_level_dn", "read_noise_dn", "zero_fraction", "above_10_fraction",
        "radius_px", "psf_sigma_px", "level_dn", "edge_radius_px", "saturated_fraction",
        "rms_residual_dn", "shared_radius_px", "shared_level_dn", "shared_edge_radius_px",
        "shared_saturated_fraction", "distance_mm", "sphere_radius_mm", "sphere_radius_from_edge_mm",
        "reprojection_error_px",
    ]
    summary = {name: spread(table[name]) for name in summary_columns}
    summary["pooled_background"] = {
        "level_dn": pooled.level_dn, "read_noise_dn": pooled.read_noise_dn,
        "margin_sigma": pooled.margin_sigma, "zero_fraction": pooled.zero_fraction,
        "above_10_fraction": pooled.above_10_fraction, "n_pixels": pooled.n_pixels,
    }
    summary["shared_psf_sigma_px"] = shared_sigma
    summary["shared_psf_sigma_px_per_camera"] = per_camera_sigma
    summary["frames"] = len(frames)
    summary["spots_per_frame"] = [int(n) for n in table["n_spots"]]
    summary["gray_rules"] = gray_rules.to_dict(orient="records")
    summary["censor_sensitivity"] = censoring.to_dict(orient="records")

    args.out.mkdir(parents=True, exist_ok=True)
    table.round(4).to_csv(args.out / "ir_noise_fit.csv", index=False)
    gray_rules.round(4).to_csv(args.out / "ir_gray_rules.csv", index=False)
    censoring.round(4).to_csv(args.out / "ir_spot_censoring.csv", index=False)

    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print("Per frame, spot with every parameter free (background outside the JPEG blocks near "
              "the overlay and the blobs):")
        print(table[["camera", "image", "n_spots", "background_level_dn", "read_noise_dn", "zero_fraction",
                     "radius_px", "psf_sigma_px", "level_dn", "level_stderr_dn", "edge_radius_px",
                     "saturated_fraction", "rms_residual_dn"]].round(3).to_string(index=False))
        per_camera = ", ".join(f"{c}: {s:.3f}" for c, s in per_camera_sigma.items())
        print(f"\nShared PSF sigma {shared_sigma:.3f} px (all frames)"
              + (f", per camera {per_camera}" if per_camera else "")
              + "; spots refitted with it, and the marker's distance and implied radius:")
        print(table[["camera", "image", "shared_radius_px", "shared_level_dn", "shared_edge_radius_px",
                     "shared_saturated_fraction", "distance_mm", "reprojection_error_px",
                     "sphere_radius_mm", "sphere_radius_from_edge_mm"]].round(3).to_string(index=False))
        print("\nMedians and spread over the frames:")
        print(pd.DataFrame({k: summary[k] for k in summary_columns}).T.round(4).to_string())
        p = summary["pooled_background"]
        print(f"\nPooled background ({p['n_pixels']} px): level {p['level_dn']:.2f} DN, read noise "
              f"{p['read_noise_dn']:.2f} DN, (0.5 - level) / noise = {p['margin_sigma']:.2f}, "
              f"zeros {p['zero_fraction']:.6f}, above 10 DN {p['above_10_fraction']:.2e}; the "
              f"{table['background_nonzero_pixels'].sum()} non-zero pixels fall in "
              f"{table['background_nonzero_blocks'].sum()} JPEG blocks")
        print("\nGrey rules (median over frames; overlay peak is the brightest overlay pixel away from "
              "the spot):")
        print(gray_rules.round(4).to_string(index=False))
        print("\nShared-PSF spot fit against the censoring level (medians over the frames): only the "
              "edge radius stays put")
        print(censoring.round(4).to_string(index=False))
    print(f"\nwrote {args.out / 'ir_noise_fit.csv'}, ir_gray_rules.csv and ir_spot_censoring.csv"
          + (" (quick mode: no per-camera PSF, two grey rules, one censoring level)" if quick else ""))
    return summary


if __name__ == "__main__":
    main()
