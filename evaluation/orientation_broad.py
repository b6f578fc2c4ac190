"""Orientation on the real BROAD recordings (thesis 6.2.3 rebuilt on a benchmark with a reference):
our filter against the ``vqf`` package and the thesis' Mahony filter, in one table.

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, Data 6(7), 2021 (CC BY 4.0). Its metric:
RMS over the moving samples of the total, heading and inclination error of
q_est * conj(q_truth). Also per method: the per-axis jitter on the rest segments
(``vreelab.experiments.broad_rest_segments``) and the error in the first 5 s of each movement
phase (how fast a filter follows motion out of rest).

Then the class BROAD's shipped trials lack: simulated hard translations (shaking beyond the
+-8 g range with and without pauses, slaps onto holds, falls into the rope;
``vreelab.experiments.orientation.hard_translation_study``) at BROAD's rate, with an accelerometer
of +-8 g and one of +-16 g, the same three filters and the former rule (large samples left out)
against the truth: per scene the mean error, its ratio to VQF's and the largest ratio on one
recording.

Reads the original ``.mat`` files when ``--source`` holds them (default ``../shared/data/imu/broad``
beside the repository, if present), else the compact copies in ``data/imu/broad`` (float32 IMU
samples, every 4th reference sample). Writes ``orientation_broad.csv`` and
``orientation_hard_translations.csv`` into ``--out`` (default ``evaluation/results``).
``VREELAB_QUICK=1`` runs the first 60 s of each trial and 30 s of one seed per simulated scene.

Usage: ``python evaluation/orientation_broad.py [--source FOLDER] [--dtype float32] [--out FOLDER]
[--hard-seconds S] [--hard-seeds N]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pandas as pd

from vreelab.datasets import BROAD_TRIALS, load_broad_trial
from vreelab.experiments import broad_table
from vreelab.experiments.orientation import hard_translation_study

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "evaluation" / "results"
DEFAULT_SOURCE = ROOT.parent / "shared" / "data" / "imu" / "broad"
GOAL_RATIO = 1.25  # our total error at most 1.25 x VQF's on every trial and on average


def load_trials(source: Path | None, seconds: float | None) -> tuple[list, str]:
    trials, origin = [], "data/imu/broad (float32, every 4th reference sample)"
    for name in BROAD_TRIALS:
        if source is not None and (source / f"{name}.mat").exists():
            trial, origin = load_broad_trial(source / f"{name}.mat"), "original .mat files"
        else:
            trial = load_broad_trial(name)
        if seconds is not None:
            n = round(seconds * trial["rate_hz"])
            keep = trial["truth_index"] < n
            trial = {**trial, "gyr": trial["gyr"][:n], "acc": trial["acc"][:n], "mag": trial["mag"][:n],
                     "movement": trial["movement"][:n], "truth": trial["truth"][keep],
                     "truth_index": trial["truth_index"][keep]}
        trials.append(trial)
    return trials, origin


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--source", type=Path, default=DEFAULT_SOURCE if DEFAULT_SOURCE.exists() else None)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--seconds", type=float, default=60.0 if quick else None,
                        help="only the first S seconds of each trial")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--hard-seconds", type=float, default=30.0 if quick else 60.0,
                        help="seconds of each simulated hard-translation recording (0: none)")
    parser.add_argument("--hard-seeds", type=int, default=1 if quick else 3)
    args = parser.parse_args(argv)
    trials, origin = load_trials(args.source, args.seconds)
    table = broad_table(trials, dtype=args.dtype)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "orientation_broad.csv", index=False, float_format="%.4f")
    print(f"BROAD, {len(trials)} trials from {origin}, arithmetic {args.dtype}")
    wide = table.pivot(index="trial", columns="method", values="total_deg")
    print(wide.round(2).to_string())
    ratio = table[table["method"] == "complementary"].set_index("trial")["ratio_to_vqf"]
    print(f"complementary / vqf: max {ratio.drop('mean').max():.2f} over trials, "
          f"mean row {ratio['mean']:.2f} (goal <= {GOAL_RATIO})")
    columns = ["jitter_x_deg", "jitter_y_deg", "jitter_z_deg", "rest_error_deg", "onset_deg"]
    jitter = table[table["trial"] == "mean"].set_index("method")[columns]
    print("rest jitter, error at rest and in the first 5 s of motion (deg, mean over the trials):")
    print(jitter.round(3).to_string())
    if args.hard_seconds > 0:
        seeds = tuple(range(args.hard_seeds))
        hard, summary = hard_translation_study(args.hard_seconds, seeds, dtype=args.dtype, left_out=True)
        hard.to_csv(args.out / "orientation_hard_translations.csv", index=False, float_format="%.4f")
        print(f"simulated hard translations ({args.hard_seeds} seeds x {args.hard_seconds:g} s per scene and "
              f"range, at BROAD's rate), total error against the truth (deg):")
        print(summary.round(2).to_string(index=False))
        ours = summary[summary["method"] == "complementary"]
        print(f"complementary / vqf: ratio of means at most {ours['ratio_of_means'].max():.2f}, "
              f"largest on one recording {ours['max_ratio'].max():.2f} (goal <= {GOAL_RATIO}, none above 2)")
    return table


if __name__ == "__main__":
    main()
