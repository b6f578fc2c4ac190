"""Resting-marker precision over many positions (thesis 6.2.2, Fig. 6.3): sub-pixel against
rounded centroids on the same simulated frames, at half, the default and double sensor noise.

Rounded centroids freeze a resting marker (no jitter, up to half a pixel off) or flip it
between two pixels, depending on where its image falls on the pixel grid, so one position
says little; the mean over positions compares the estimators. Prints and writes
``resting_jitter.csv`` into ``--out`` (default ``evaluation/results``): per noise factor and
centroid, the per-axis standard deviation (mean over positions and both rigs), the share of
positions and rigs where the position froze on every axis, the largest number of distinct
values per axis, and the 3-D rms error against the truth. ``VREELAB_QUICK=1`` runs 4
positions of 1 s at the default noise only.

Usage: ``python evaluation/resting_jitter.py [--positions P] [--seconds S] [--noise 0.5 1 2]
[--out FOLDER]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pandas as pd

from vreelab.experiments import noise_variants, resting_positions, resting_positions_summary

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
THESIS_NOTE = ("thesis 6.2.2: ±0.4 / 0.26 / 0.75 mm (x / y / z, read as half-ranges), values in "
               "2-3 discrete bins")


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--positions", type=int, default=4 if quick else 20)
    parser.add_argument("--seconds", type=float, default=1.0 if quick else 3.0)
    parser.add_argument("--noise", type=float, nargs="+", default=[1.0] if quick else [0.5, 1.0, 2.0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    rows = []
    for noise, params in noise_variants(factors=tuple(args.noise)).items():
        rows += resting_positions_summary(resting_positions(args.positions, args.seconds, args.seed, params),
                                          noise)
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "resting_jitter.csv", index=False)
    print(table.round(3).to_string(index=False))
    print(THESIS_NOTE)
    return table


if __name__ == "__main__":
    main()
