"""Rotating platform with unsynchronised cameras (thesis 6.1, Fig. 6.5): the thesis' pairing
of frames against the asynchronous (SCAAT) tracker, on the same simulated frames.

Prints and writes ``platform.csv`` into ``--out`` (default ``evaluation/results``): per scene
and seed the 3-D rms error against the simulator's truth of both trackers' measured outputs
(after 0.5 s to settle), and their ratio. ``VREELAB_QUICK=1`` runs 2 s and one seed.

Usage: ``python evaluation/rotating_platform.py [--seconds S] [--seeds 1 2 3] [--out FOLDER]``.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from vreelab.experiments import interference_masks
from vreelab.metrics import error_statistics
from vreelab.optical import (
    AllocationParameters,
    AsyncTracker,
    KalmanParameters,
    PairedTracker,
    SingleMarkerAllocator,
)
from vreelab.sources.simulator import SimulatedWall

DEFAULT_OUT = Path(__file__).resolve().parent / "results"
THESIS_NOTE = "thesis Fig. 6.5: depth jitter visible in the horizontal circle (no figure in mm)"


def run(scene: str, seconds: float, seed: int) -> dict:
    wall = SimulatedWall(scene, seconds=seconds, seed=seed)
    masks = interference_masks(seed)
    frames = list(wall.frames())
    cameras = [c for c in wall.cameras if c.role == "ir"]
    out = {"scene": scene, "seed": seed, "seconds": seconds,
           "speed_mm_s": wall.params.platform.speed_mm_s}
    for name, tracker in (("paired", PairedTracker), ("async", AsyncTracker)):
        # A circle at constant speed: no velocity decay (that is for climbing moves).
        kalman = KalmanParameters(velocity_time_constant_s=math.inf)
        allocator = SingleMarkerAllocator(AllocationParameters(kalman=kalman))
        outputs = [o for o in tracker(cameras, masks=masks, allocator=allocator).run(iter(frames))
                   if o.flags[0] == "M" and o.t > 0.5]
        t = np.array([o.t for o in outputs])
        positions = np.array([o.positions[0] for o in outputs]).reshape(-1, 3)
        error = error_statistics(positions, wall.marker_positions(t)[:, 0])
        out[f"{name}_rms_mm"] = error["rms_mm"]
        out[f"{name}_p95_mm"] = error["p95_mm"]
        out[f"{name}_outputs"] = error["n"]
    out["ratio_paired_to_async"] = out["paired_rms_mm"] / out["async_rms_mm"]
    return out


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--seconds", type=float, default=2.0 if quick else 10.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1] if quick else [1, 2, 3])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    rows = [run(scene, args.seconds, seed)
            for scene in ("platform-horizontal", "platform-vertical") for seed in args.seeds]
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "platform.csv", index=False)
    print(table.round(2).to_string(index=False))
    print(THESIS_NOTE)
    return table


if __name__ == "__main__":
    main()
