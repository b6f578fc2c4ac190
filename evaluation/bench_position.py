"""Benchmark of the optical position tracking (thesis 6.3.2: 7.5 ms per frame, 6 ms of it blobs).

In one run with OpenCV pinned to one thread:

* blob detection on a 1080 x 1920 simulated frame with four markers, noise and
  interference spots: full frame against a bare ``cv2.threshold`` (goal: at most 3x),
  against threshold + ``cv2.connectedComponentsWithStats`` (goal: at least 10x
  faster), and window mode (``evaluation/bench_blobs.py``);
* the whole pipeline per frame set of four cameras and four markers (the climber):
  each stage's median time, and the pipeline's share of the 33 ms frame period, for
  the thesis' paired tracker and for the asynchronous one.

Usage: ``python evaluation/bench_position.py [--seconds S] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
from bench_blobs import run_timing

from vreelab.experiments import interference_masks
from vreelab.live import StageTimer
from vreelab.optical import AsyncTracker, LimbAllocator, PairedTracker
from vreelab.sources.simulator import SimulatedWall


def bench_pipeline(seconds: float, seed: int = 1):
    wall = SimulatedWall("climber", seconds=seconds, seed=seed)
    masks = interference_masks(seed)
    frames = list(wall.frames())  # rendered before timing: the simulator is not the tracker
    cameras = [c for c in wall.cameras if c.role == "ir"]
    period_ms = 1000.0 / 30.0
    print(f"\nWhole pipeline on {seconds:g} s of the climber ({len(frames)} frames of 4 cameras):")
    print(f"  {'tracker':24s} {'stage':16s} {'p50 ms':>8s} {'p99 ms':>8s}")
    for name, tracker_class in (("paired (thesis)", PairedTracker), ("asynchronous", AsyncTracker)):
        tracker = tracker_class(cameras, masks=masks, allocator=LimbAllocator(), timer=StageTimer())
        start = time.perf_counter()
        tracker.run(iter(frames))
        total_ms = 1000.0 * (time.perf_counter() - start)
        for stage, figures in tracker.timer.summary().items():
            print(f"  {name:24s} {stage:16s} {figures['p50']:8.2f} {figures['p99']:8.2f}")
        frame_sets = len(frames) / 4
        per_set = total_ms / frame_sets
        print(f"  {name:24s} {'per frame set':16s} {per_set:8.2f}    = {per_set / period_ms:.2f} "
              f"of the frame period")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    quick = os.environ.get("VREELAB_QUICK") == "1"
    parser.add_argument("--repeats", type=int, default=50 if quick else 1000)
    parser.add_argument("--seconds", type=float, default=2.0 if quick else 10.0)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    figures = run_timing(args.repeats)
    bench_pipeline(args.seconds)
    return figures


if __name__ == "__main__":
    main()
