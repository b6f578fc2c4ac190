"""IMU + optical fusion on the simulated climber against truth (beyond the thesis; 2.2.3, 6.3.1, 6.4.1).

Runs the whole live loop (``vreelab.live.track``, lockstep: the simulated clock; the RGB cameras
off, the hand pose plays no part) on simulated climbs whose trackers sample at 200 Hz, their
clocks a few ms behind the cameras' (drawn from the seed), with controlled optical gaps: the
marker's LED switched off for 0.2 / 0.5 / 1 s while its limb moves, after the fusion's own
alignment on the session's first seconds (``vreelab.experiments.fusion.plan_gaps``). The thesis'
Kalman-interpolated optical stream (``pos/<limb>``, 60 Hz) and the fused stream (``pose/<limb>``,
one message per IMU sample) of the same run are compared against the simulator's truth. Writes,
into ``--out``:

* ``fusion_gap_path.png``: a limb's path through a 0.5 s gap (truth, optical, fused with its
  reported +-2 std band);
* ``fusion_gap_errors.png``: the 3-D error against the time since the gap's start, per gap length;
* ``fusion_rate_latency.png``: both streams' rate and latency beside the thesis' and the Vive's;
* ``comparison.csv`` (those figures), ``rates.csv`` (per seed, limb and stream), ``latency.csv``
  (send delay p50 / p99, the fitted lag at the measurement and at the send time), ``tracking.csv``
  (normal-tracking error: the marker seen by at least two cameras, away from the gaps),
  ``gaps.csv`` (per gap and stream: coverage, share predicted, error at the end and largest
  within, NaN where the stream gave no position, the time to recover below 5 mm after it; the
  fused std at the end, the error over it, and the jump when the marker is seen again, beside
  the optical noise), ``gap_curves.csv``, ``orientation.csv`` (fused against the truth in
  the world frame, ``Quat:`` against the truth in ENU), ``alignment.csv`` (the fusion's estimates
  against the simulator's).

Summary rows and their bounds:

* fused pose rate while sending (the slowest limb; the stream stops while a marker stays unseen
  for over 2 s, ``vreelab.live.fusion.MAX_COAST_S``, the share of the span it sent beside it): at
  least the IMU rate less one message over the evaluated span (the issue: output at the IMU rate;
  a message more or less at the span's edges); beside
  the Vive controller's 366 Hz and the optical stream's rate beside the thesis' 60 Hz;
* fused latency from motion to output (the lag that best aligns the stream, at its send times,
  with the truth; the median of the limbs, the largest beside it): at most one camera frame
  period (the issue's goal), beside the Vive's 1 ms;
* fused error in 0.5 s gaps (the largest in any such gap): at most 20 mm (the issue's goal),
  beside the optical stream's coverage of those gaps and its error where it has one;
* alignment, the clock offset (the worst tracker's self-alignment, which its filter then refines
  from the blobs, beside it): at most 2 ms (the issue's goal; the optical positions it is fitted to
  are the path fitted to the marker's blobs, ``vreelab.fusion.trajectory``, not the optical
  filter's lagging outputs);
* alignment, the rotation: no bound here (the issue's 1 deg is met by
  ``vreelab.fusion.estimate_alignment`` on a waved recording, with reference orientations and with
  the orientation filter's, ``tests/test_fusion_alignment.py``): on the climb, the self-alignment's
  rotation split into its vertical (refined by the filters: each tracker's, and the one they share,
  the vertical of the tracker most certain of it) and its heading, beside the ``Quat:`` stream's
  own mean heading error: north is known only through the tracker's magnetometer (its orientation
  filter's heading), which the accelerations do not see, so the alignment takes that error on (the
  heading reference then holds the fused orientation to it); the heading error less the ``Quat:``
  stream's is the alignment's own; the lever arm;
* the largest jump when the marker is seen again (the change of the fused error from one pose to
  the next in the second after a gap) over the limb's optical noise (its normal-tracking RMS): at
  most 3 (the issue: no jump larger than the measurement noise; the output walks a correction in
  steps of the fixes' reported noise, ``vreelab.fusion.blend``; the filter's own change from one
  sample to the next, below the noise in normal tracking, comes on top, and the optical filter's
  reported std, computed for its model's process noise, exceeds its actual error on a resting
  marker: the figure is set against the actual error);
* normal-tracking error fused and optical, the fused error over its reported std and the recovery
  time after 0.5 s gaps, the orientation error fused and ``Quat:`` and the lever arm's error: no
  bound (figures to read).

Every figure is a model prediction of the simulator (its IMU model: white noise, bias and its
random walk as the data sheets; exact cameras and calibration from the wall board; the heading from
the magnetometer model): the notebook ``19_fusion`` says what that leaves out. ``--quick`` (or
``VREELAB_QUICK=1``) tracks 15 s (the fusion aligns itself on the first 8 s, then one gap of each
length).

Usage: ``python evaluation/fusion.py [--quick] [--seconds S] [--seeds N ...] [--per-length N]
[--out FOLDER]``.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

from vreelab import plots
from vreelab.conventions import LIMBS
from vreelab.experiments import fusion
from vreelab.experiments.script import ScriptParser, prepare_out, write_table
from vreelab.experiments.summary import Bound, Report, summary_row

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "fusion"
EXPERIMENT = "IMU + optical fusion (beyond the thesis)"
#: The trackers' sample rate the issue sets (the firmware's 200 Hz setting), Hz.
IMU_RATE_HZ = 200.0
#: The largest jump after a gap over the optical noise (see the module's docstring).
JUMP_NOISE_MAX = 3.0
#: The issue's goal for the position error in 0.5 s gaps, mm.
GAP_GOAL_MM = 20.0
#: The issue's goal for the alignment's clock offset, ms.
CLOCK_OFFSET_MAX_MS = 2.0


def main(argv=None) -> Report:
    parser = ScriptParser(__doc__, out=DEFAULT_OUT)
    parser.add_sized("--seconds", full=40.0, quick=15.0, type=float,
                     help="seconds of each simulated climb tracked (the fusion aligns itself on the "
                          "first 8 s)")
    parser.add_sized("--seeds", full=[1, 2], quick=[1], type=int, nargs="+",
                     help="seeds of the simulated climbs (one run each)")
    parser.add_sized("--per-length", full=3, quick=1, type=int,
                     help="gaps of each length (0.2, 0.5, 1 s) per run")
    args = parser.parse_args(argv)
    shortest = fusion.alignment_span_s() + fusion.SETTLE_S + fusion.GUARD_S
    if not args.seconds > shortest:
        parser.error(f"--seconds: expected more than {shortest:g} s (the fusion's alignment), "
                     f"got {args.seconds}")
    if args.per_length < 1:
        parser.error(f"--per-length: expected at least 1, got {args.per_length}")
    start = time.perf_counter()
    runs = [fusion.run_fusion(args.seconds, seed, per_length=args.per_length, imu_rate_hz=IMU_RATE_HZ)
            for seed in args.seeds]
    tables = fusion.all_tables(runs)
    figures = fusion.figures(tables)
    tables["comparison"] = fusion.comparison_table(figures)

    out = prepare_out(args.out)
    for name, table in tables.items():
        write_table(table.round(5), out / f"{name}.csv")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    plots.plot_fusion_gap_path(axes, fusion.gap_path(runs[0]))
    plots.save_figure(fig, out / "fusion_gap_path.png", dpi=90)
    fig, axes = plt.subplots(1, len(fusion.GAP_LENGTHS_S), figsize=(11, 3.5), sharey=True,
                             layout="constrained")
    plots.plot_fusion_gap_errors(axes, tables["gap_curves"], fusion.GAP_LENGTHS_S, GAP_GOAL_MM, 0.5)
    plots.save_figure(fig, out / "fusion_gap_errors.png", dpi=72)  # many curves: below 150 kB
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5), layout="constrained")
    plots.plot_fusion_rate_latency(axes, tables["comparison"])
    plots.save_figure(fig, out / "fusion_rate_latency.png", dpi=90)

    climb = runs[0].truth
    period_ms = 1000.0 * climb.params.camera.frame_period_s
    span = min(run.end_s - run.start(limb) for run in runs for limb in LIMBS)
    data = f"simulated climb, lockstep, {IMU_RATE_HZ:g} Hz IMU, seeds {' '.join(map(str, args.seeds))}"
    rows = [
        summary_row(EXPERIMENT, "fused pose rate while sending (slowest limb)", figures["fused_rate_hz"],
                    "Hz", thesis="vive_rate", data=data,
                    bound=Bound(low=IMU_RATE_HZ - 1.0 / span,
                                reason=f"one pose per IMU sample ({IMU_RATE_HZ:g} Hz, the issue), one "
                                       "message less at the evaluated span's edges")),
        summary_row(EXPERIMENT, "share of the span the fused stream was sending (smallest limb)",
                    figures["fused_live_fraction"], "", data=data),
        summary_row(EXPERIMENT, "optical position rate, same run (mean of four limbs)",
                    figures["optical_rate_hz"], "Hz", thesis="position_rate", data=data),
        summary_row(EXPERIMENT, "fused latency, motion to output (lag fitted at send times, median of limbs)",
                    figures["fused_latency_ms"], "ms", thesis="vive_latency", data=data,
                    bound=Bound(high=period_ms, reason=f"one camera frame period ({period_ms:.1f} ms), "
                                                       "the issue's goal")),
        summary_row(EXPERIMENT, "fused latency, motion to output (largest limb)",
                    figures["fused_latency_worst_ms"], "ms", data=data),
        summary_row(EXPERIMENT, "optical latency, motion to output, same run (median of limbs)",
                    figures["optical_latency_ms"], "ms", data=data),
        summary_row(EXPERIMENT, "fused 3-D error in 0.5 s optical gaps (largest in any gap)",
                    figures["fused_gap_max_mm"], "mm", data=data,
                    bound=Bound(high=GAP_GOAL_MM, reason=f"the issue's goal: below {GAP_GOAL_MM:g} mm in "
                                                         "0.5 s gaps")),
        summary_row(EXPERIMENT, "fused 3-D error at the end of 0.5 s gaps (worst gap)",
                    figures["fused_gap_end_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "fused: error at the end of 0.5 s gaps over its reported std (largest)",
                    figures["fused_error_over_std"], "ratio", data=data),
        summary_row(EXPERIMENT, f"fused: time after 0.5 s gaps until its error stays below "
                                f"{fusion.RECOVERED_MM:g} mm (slowest)", figures["fused_recovery_s"], "s",
                    data=data),
        summary_row(EXPERIMENT, f"optical: time after 0.5 s gaps until its error stays below "
                                f"{fusion.RECOVERED_MM:g} mm (slowest)", figures["optical_recovery_s"], "s",
                    data=data),
        summary_row(EXPERIMENT, "optical stream: share of the 0.5 s gaps it reports anything in",
                    figures["optical_gap_coverage"], "fraction", data=data),
        summary_row(EXPERIMENT, "optical 3-D error in 0.5 s gaps where it reports one (largest; blank: none)",
                    figures["optical_gap_max_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "fused 3-D RMS error, normal tracking (>= 2 cameras see it; median of limbs)",
                    figures["fused_normal_rms_mm"], "mm", thesis="vive_accuracy", data=data),
        summary_row(EXPERIMENT, "fused 3-D RMS error, normal tracking (largest limb)",
                    figures["fused_normal_worst_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "optical 3-D RMS error, normal tracking, same run (median of limbs)",
                    figures["optical_normal_rms_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "optical 3-D RMS error, normal tracking, same run (largest limb)",
                    figures["optical_normal_worst_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "largest jump when the marker is seen again / optical noise (RMS)",
                    figures["jump_noise_ratio"], "ratio", data=data,
                    bound=Bound(high=JUMP_NOISE_MAX,
                                reason="the issue: no jump larger than the measurement noise; the output "
                                       "walks a correction in steps of the fixes' reported noise "
                                       "(vreelab.fusion.blend), the filter's own change from one sample "
                                       "to the next adds up to as much again, and the optical filter's "
                                       "reported std exceeds its actual error on a resting marker")),
        summary_row(EXPERIMENT, "fused orientation RMS error (sensor to world)",
                    figures["fused_orientation_rms_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "Quat: stream orientation RMS error (sensor to ENU), same run",
                    figures["quat_orientation_rms_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "alignment refined by the filters: the world's vertical they share "
                                "(the tracker most certain of it), error",
                    figures["refined_vertical_error_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "alignment refined by the filter: the vertical, error (worst tracker)",
                    figures["refined_tilt_error_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "alignment refined by the filter: ENU-to-world rotation error, heading "
                                "included (worst tracker)", figures["refined_rotation_error_deg"], "deg",
                    data=data),
        summary_row(EXPERIMENT, "alignment: clock offset error (worst tracker)",
                    figures["clock_offset_error_ms"], "ms", data=data,
                    bound=Bound(high=CLOCK_OFFSET_MAX_MS,
                                reason="the issue's goal: a clock offset within 2 ms")),
        summary_row(EXPERIMENT, "alignment refined by the filter: clock offset error (worst tracker)",
                    figures["refined_clock_offset_error_ms"], "ms", data=data),
        summary_row(EXPERIMENT, "alignment refined by the filter: lever arm error (worst tracker)",
                    figures["refined_lever_arm_error_mm"], "mm", data=data),
        summary_row(EXPERIMENT, "self-alignment before the filter: ENU-to-world rotation error "
                                "(worst tracker)", figures["rotation_error_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "self-alignment before the filter: its vertical's error (worst tracker)",
                    figures["tilt_error_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "self-alignment before the filter: its heading error (worst tracker)",
                    figures["heading_error_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "Quat: stream's mean heading error, which the self-alignment takes on "
                                "(worst tracker)", figures["quat_heading_mean_deg"], "deg", data=data),
        summary_row(EXPERIMENT, "self-alignment's heading error less its Quat: stream's (worst tracker)",
                    figures["heading_beyond_quat_deg"], "deg", data=data),
    ]

    pd.set_option("display.width", 200)
    print(f"{args.seconds:g} s of the simulated climb per seed, seeds {args.seeds}, {IMU_RATE_HZ:g} Hz IMU, "
          f"lockstep; gaps:")
    for run in runs:
        early = run.details.get("gaps_before_fusion", ())
        print(f"  seed {run.seed}: " + ", ".join(f"{g.limb} {g.t0:.2f}-{g.t1:.2f} s" for g in run.gaps)
              + "; evaluated from " + ", ".join(f"{limb} {run.start(limb):.2f}" for limb in LIMBS)
              + f" to {run.end_s:.2f} s; left out (before the fusion had settled): "
              + (", ".join(f"{g.limb} {g.t0:.2f} s" for g in early) or "none"))
    for name in ("comparison", "rates", "latency", "tracking", "gaps", "orientation", "alignment"):
        print(f"\n{name}:")
        print(tables[name].round(3).to_string(index=False))
    print("\nfigures: " + ", ".join(f"{k} {v:.4g}" for k, v in figures.items()))
    print(f"\nwrote {out} in {time.perf_counter() - start:.0f} s")
    files = [f"{name}.csv" for name in tables] + ["fusion_gap_path.png", "fusion_gap_errors.png",
                                                  "fusion_rate_latency.png"]
    return Report(rows, tables, args.settings, files)


if __name__ == "__main__":
    main()
