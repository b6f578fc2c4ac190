"""Rotating platform with unsynchronised cameras (thesis 6.1, Fig. 6.5): the thesis' pairing
of frames against the asynchronous (SCAAT) tracker, on the same simulated frames.

Runs :func:`vreelab.experiments.rotating_platform`; prints and writes ``platform.csv`` into
``--out`` (default ``evaluation/results``): per scene and seed the 3-D rms error against the
simulator's truth of both trackers' measured outputs (after 0.5 s to settle), and their ratio.
``VREELAB_QUICK=1`` runs 2 s and one seed.

Usage: ``python evaluation/rotating_platform.py [--seconds S] [--seeds 1 2 3] [--out FOLDER]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pandas as pd

from vreelab.experiments import platform_table, rotating_platform

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
THESIS_NOTE = "thesis Fig. 6.5: depth jitter visible in the horizontal circle (no figure in mm)"


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--seconds", type=float, default=2.0 if quick else 10.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1] if quick else [1, 2, 3])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    table = platform_table(rotating_platform(scene, args.seconds, seed)
                           for scene in ("platform-horizontal", "platform-vertical") for seed in args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "platform.csv", index=False)
    print(table.round(2).to_string(index=False))
    print(THESIS_NOTE)
    return table


if __name__ == "__main__":
    main()
