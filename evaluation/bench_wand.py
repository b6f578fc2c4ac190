"""Benchmark of the wand bundle adjustment: sparse against dense Jacobian on the same problem.

Prints, measured side by side in one run on the same synthetic wand session (the simulator's
four true IR cameras, a 500 mm wand, 0.1 px centroid noise, no wrong matches; starting cameras
turned by 1 deg and moved by 10 mm):

* :func:`vreelab.calibration.calibrate_wand` with the Jacobian's sparsity given to
  ``scipy.optimize.least_squares`` (finite differences over groups of columns that share no
  residual, a sparse trust-region solver) against ``jac_sparsity=None`` (every parameter
  differenced, a dense Jacobian and solver): the time as a ratio, the residual evaluations, and
  the largest difference of the two results' cameras (they solve the same problem);
* both results' camera errors against the truth after a rigid alignment.

The problem is small (``--poses``) so that the dense solver finishes; the dense cost grows with
the square of the number of poses (every pose's 5 parameters differenced separately), the sparse
one about linearly. Writes nothing. ``--quick`` (or ``VREELAB_QUICK=1``) uses 20 poses and one
timed run instead of 40 and the best of 2.

Usage: ``python evaluation/bench_wand.py [--quick] [--poses N] [--repeats R]``.
"""

from __future__ import annotations

import time

import numpy as np

from vreelab.calibration import calibrate_wand
from vreelab.experiments.script import ScriptParser
from vreelab.experiments.wand_bundle import camera_errors, perturbed_cameras, synthetic_wand_observations
from vreelab.sim.wall import build_cameras

WAND_MM = 500.0
NOISE_PX = 0.1  # assumed centroid noise, as tests/test_wand_calibration.py


def best_time(function, repeats):
    """Fastest of ``repeats`` calls, seconds, and the last call's result."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def bench(n_poses, repeats, seed=0):
    """Time both Jacobians on one problem; a dict per method."""
    truth = [s.camera for s in build_cameras(seed=0) if s.camera.role == "ir"]
    observations, _, _ = synthetic_wand_observations(truth, WAND_MM, n_poses=n_poses, noise_px=NOISE_PX,
                                                     seed=seed)
    start = perturbed_cameras(truth, angle_deg=1.0, shift_mm=10.0, seed=seed + 1)
    rows = {}
    methods = (("sparse Jacobian (jac_sparsity)", True), ("dense Jacobian (jac_sparsity=None)", False))
    for name, sparse in methods:
        seconds, result = best_time(lambda sparse=sparse: calibrate_wand(start, WAND_MM, observations,
                                                                           sparse=sparse), repeats)
        degrees, mm = camera_errors(result.cameras, truth)
        rows[name] = {"seconds": seconds, "result": result, "max_deg": degrees.max(), "max_mm": mm.max()}
    return rows, observations


def main(argv=None):
    parser = ScriptParser(__doc__)
    parser.add_sized("--poses", full=40, quick=20, type=int, metavar="N",
                     help="wand poses drawn in the volume (those seen by two or more cameras are used)")
    parser.add_sized("--repeats", full=2, quick=1, type=int, metavar="R",
                     help="timed runs per method, the fastest is kept")
    args = parser.parse_args(argv)
    rows, observations = bench(args.poses, args.repeats)
    first = next(iter(rows.values()))
    reference = first["seconds"]
    n_params = 6 * 3 + 5 * first["result"].n_poses_used
    print(f"Wand bundle adjustment: 4 cameras, {first['result'].n_poses_used} wand poses used, "
          f"{len(observations.camera)} observations, {n_params} parameters, best of {args.repeats}:")
    print(f"  {'method':36s} {'time ratio':>10s} {'seconds':>8s} {'evaluations':>12s} "
          f"{'max deg':>8s} {'max mm':>7s}")
    for name, row in rows.items():
        print(f"  {name:36s} {row['seconds'] / reference:10.1f} {row['seconds']:8.2f} "
              f"{row['result'].n_evaluations:12d} {row['max_deg']:8.4f} {row['max_mm']:7.3f}")
    a, b = (row["result"] for row in rows.values())
    difference = max(np.linalg.norm(x.center - y.center) for x, y in zip(a.cameras, b.cameras, strict=True))
    print(f"  largest difference between the two results' camera centres: {difference:.2e} mm")
    print("  (evaluations: residual evaluations outside the Jacobian; the dense Jacobian costs one per "
          "parameter, the sparse one about 11)")
    return rows


if __name__ == "__main__":
    main()
