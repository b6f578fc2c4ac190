"""Wand calibration (thesis 4.3.2, 5.2.1, 6.2.1): all four IR cameras refined together from a rendered
wand session started from deliberately perturbed cameras, checked against the simulator's truth.

The thesis calibrates each camera from one view of a board at every session, and its two rigs then
disagree by 3.2 mm on a resting marker (6.2.1). Here the simulator's ``wand`` scene (a 500 mm wand
with two LEDs waved through the volume by a person) is rendered for ``--seconds`` per seed; the
starting cameras are the true ones each turned by ``--angle-deg`` and moved by ``--shift-mm``; the
LEDs are found, labelled and matched in every frame, then one bundle adjustment refines every
camera (:func:`vreelab.experiments.wand.wand_session`). On the same observations the three ways of
treating the unsynchronised cameras' frames are compared (``motion``: each LED moved to its frame
set's time by its image velocity, the default; ``slow``: only frames whose LEDs hardly moved;
``as-is``: every frame set taken as one instant). Then the two rigs' disagreement on a resting
marker is measured on the same frames with the starting, the wand-calibrated and the
board-calibrated cameras (the thesis' way: intrinsics from checkerboards, each pose from one view
of the wall board; ``--board-poses`` checkerboard views per camera) and, with ``--from-board
yes`` (full mode), the wand started from those board-calibrated cameras (their intrinsics refined
too) at ``--positions`` positions,
and a camera knocked by 0.5 degrees mid-session is tracked by the live loop, whose moved-camera
alarm must flag it.

Writes into ``--out``:

* ``wand_cameras.csv``: per seed and camera, rotation and centre error against the truth (after
  the frame's rigid alignment) before and after, reprojection RMS before and after, px;
* ``wand_timings.csv``: per seed and timing mode, poses used, worst camera errors, wand-length
  error median and p95, mean reprojection RMS;
* ``wand_rigs.csv``: per seed, camera set and position the rigs' mean 3-D distance, the distance
  of their mean points, their exact-projection distance (calibration alone), mm;
* ``wand_knock.csv``: per seed when the knocked camera was flagged, the delay (s and frames);
* ``wand_from_board.csv`` (``--from-board yes``): per seed and camera, the same wand observations
  calibrated from the board-calibrated cameras instead (their intrinsics refined too): errors
  before and after;
* ``wand_residual_maps.png``: the first seed's residual maps per camera before and after;
* ``wand_length_maps.png``: its wand-length error over the volume before and after (front and
  top view);
* ``wand_camera_errors.png``: its cameras' errors before and after, with the bounds.

Bounds and why (the issue's "done" figures, for a 1 degree / 10 mm perturbation):

* every recovered camera within 0.05 degrees and 1 mm of the truth, and the wand length within
  0.5 mm (median and 95th percentile of the free triangulation with the adjusted cameras);
* the rigs' mean 3-D distance with the wand-calibrated cameras below 1 mm (the thesis' boards give
  3.2 mm), and the rigs' exact-projection distance with them below that with the starting cameras
  (ratio < 1: the calibration must improve what it started from);
* the knocked camera flagged within one second of frames (delay <= 1 s, at most 30 frames of its
  30 fps) and no other camera flagged.

Usage: ``python evaluation/wand_calibration.py [--quick] [--out FOLDER] [--seconds S]
[--seeds SEED ...] [--angle-deg D] [--shift-mm MM] [--positions N] [--resting-seconds S]
[--board-poses N] [--knock-seconds S] [--from-board yes|no]``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from vreelab import plots
from vreelab.experiments import wand
from vreelab.experiments.accuracy import accuracy_positions, calibrated_cameras
from vreelab.experiments.script import ScriptParser, prepare_out, write_table
from vreelab.experiments.summary import Bound, Report, summary_row
from vreelab.experiments.thesis import THESIS

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "wand_calibration"
EXPERIMENT = "wand calibration"
ISSUE = "the issue's figure for a 1 degree / 10 mm start"
ROTATION_BOUND = Bound(high=0.05, reason=f"every camera within 0.05 deg of the truth ({ISSUE})")
CENTRE_BOUND = Bound(high=1.0, reason=f"every camera centre within 1 mm of the truth ({ISSUE})")
LENGTH_BOUND = Bound(high=0.5, reason=f"the wand's length within 0.5 mm ({ISSUE})")
RIGS_BOUND = Bound(high=1.0, reason="the rigs agree within 1 mm (the issue's figure; the thesis' boards: "
                                    f"{THESIS['rig_distance'].value:g} mm)")
IMPROVES_BOUND = Bound(high=1.0, reason="the calibration improves on the cameras it started from")
KNOCK_BOUND = Bound(high=1.0, reason="a camera knocked by 0.5 deg is flagged within one second (the issue)")
FRAMES_BOUND = Bound(high=30.0, reason="within one second of a 30 fps camera's frames (the issue)")
FALSE_ALARM_BOUND = Bound(0, 0, reason="only the knocked camera is flagged")
KNOCK_DEG = 0.5  # the issue's knock
KNOCK_S = 2.0  # from the moved-camera test (tests/test_camera_moved.py): after the monitor's start


def main(argv=None) -> Report:
    parser = ScriptParser(__doc__, out=DEFAULT_OUT)
    parser.add_sized("--seconds", full=60.0, quick=4.0, type=float,
                     help="wand session per seed, s (the issue: waved for a minute)")
    parser.add_sized("--seeds", full=[3, 4], quick=[3], type=int, nargs="+",
                     help="seeds: camera installation, wand path, noise, perturbation, knocked climb")
    parser.add_argument("--angle-deg", type=float, default=1.0, help="starting cameras' rotation error, deg")
    parser.add_argument("--shift-mm", type=float, default=10.0, help="starting cameras' centre error, mm")
    parser.add_sized("--positions", full=4, quick=2, type=int, help="resting-marker positions per seed")
    parser.add_sized("--resting-seconds", full=2.0, quick=0.5, type=float,
                     help="resting-marker recording per position, s")
    parser.add_sized("--board-poses", full=12, quick=8, type=int,
                     help="checkerboard views per camera of the board-calibrated baseline")
    parser.add_sized("--knock-seconds", full=3.0, quick=2.0, type=float,
                     help="knocked climb tracked per seed, s (knocked at 2 s; at 1 s when shorter than 3 s)")
    parser.add_sized("--from-board", full="yes", quick="no", choices=["yes", "no"],
                     help="also calibrate the same wand observations from the board-calibrated cameras, "
                          "intrinsics refined (a minute or more per seed)")
    args = parser.parse_args(argv)
    with_board = args.from_board == "yes"
    knock_s = KNOCK_S if args.knock_seconds >= KNOCK_S + 1.0 else 1.0

    cameras, timings, rigs, knocks, from_board, first = [], [], [], [], [], None
    for seed in args.seeds:
        session = wand.wand_session(args.seconds, seed, args.angle_deg, args.shift_mm)
        first = first or session
        cameras.append(session["cameras"].assign(seed=seed, **{
            "wand length error median (mm)": session["length_error_mm"]["wand"][0],
            "wand length error p95 (mm)": session["length_error_mm"]["wand"][1],
            "start length error median (mm)": session["length_error_mm"]["start"][0]}))
        timings.append(wand.compare_timings(session).assign(seed=seed))
        board = calibrated_cameras(seed, args.board_poses)["cameras"]
        sets = {"start": session["start"], "wand": session["result"].cameras, "board": board,
                "true": session["truth"]}
        if with_board:
            # The same wand observations from the board-calibrated cameras, intrinsics refined: the
            # perturbed true cameras carry exact intrinsics, the board's do not.
            board_wand = wand.wand_from_cameras(session, board, refine_intrinsics=True)
            sets["board + wand"] = board_wand["result"].cameras
            from_board.append(pd.DataFrame({
                "seed": seed, "camera": board_wand["result"].camera_names,
                "rotation error before (deg)": board_wand["rotation error before (deg)"],
                "rotation error after (deg)": board_wand["rotation error (deg)"],
                "centre error before (mm)": board_wand["centre error before (mm)"],
                "centre error after (mm)": board_wand["centre error (mm)"],
                "wand length error median (mm)": board_wand["wand length error (mm)"][0],
                "wand length error p95 (mm)": board_wand["wand length error (mm)"][1]}))
        positions = accuracy_positions(args.positions, seed)
        rigs.append(wand.rig_disagreement(sets, positions, args.resting_seconds, seed).assign(seed=seed))
        knocks.append({"seed": seed, **wand.knock_detection(seed, KNOCK_DEG, knock_s, args.knock_seconds)})
    cameras, timings, rigs = (pd.concat(t, ignore_index=True) for t in (cameras, timings, rigs))
    from_board = pd.concat(from_board, ignore_index=True) if with_board else None
    knocks = pd.DataFrame(knocks)
    knocks["false_alarms"] = knocks["false_alarms"].map(len)
    rig_summary = wand.rig_disagreement_summary(rigs)

    prepare_out(args.out)
    plots.save_figure(plots.plot_residual_maps(wand.all_residual_maps(first)),
                      args.out / "wand_residual_maps.png", dpi=80)
    plots.save_figure(plots.plot_wand_length_maps(wand.wand_length_planes(first)),
                      args.out / "wand_length_maps.png", dpi=80)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), layout="constrained")
    plots.plot_camera_errors(axes, first["cameras"], (ROTATION_BOUND.high, CENTRE_BOUND.high))
    plots.save_figure(fig, args.out / "wand_camera_errors.png", dpi=80)
    write_table(cameras.round(5), args.out / "wand_cameras.csv")
    write_table(timings.round(5), args.out / "wand_timings.csv")
    write_table(rigs.round(4), args.out / "wand_rigs.csv")
    write_table(knocks.round(4), args.out / "wand_knock.csv")
    files = ["wand_residual_maps.png", "wand_length_maps.png", "wand_camera_errors.png", "wand_cameras.csv",
             "wand_timings.csv", "wand_rigs.csv", "wand_knock.csv"]
    if with_board:
        write_table(from_board.round(5), args.out / "wand_from_board.csv")
        files.append("wand_from_board.csv")
        print(from_board.round(4).to_string(index=False))
    pd.set_option("display.width", 200)
    print(cameras.round(4).to_string(index=False))
    print(timings.drop(columns="note").round(4).to_string(index=False))
    print(rig_summary.round(4).to_string(index=False))
    print(knocks.round(3).to_string(index=False))

    def rig(label, column):
        return float(rig_summary.loc[rig_summary["cameras"] == label, column].iloc[0])

    motion = timings[timings["timing"] == "motion"]
    as_is = timings[timings["timing"] == "as-is"]
    slow = timings[timings["timing"] == "slow"]
    poses = int(motion["poses used"].sum())
    data = f"simulated ({len(args.seeds)} wand sessions of {args.seconds:g} s, {poses} wand poses)"
    rest = f"simulated ({int(np.sum(rigs['cameras'] == 'wand'))} resting positions)"
    wand_error = float(np.mean(rigs.loc[rigs["cameras"] == "wand", ["left error (mm)", "right error (mm)"]]))
    rows = [
        summary_row(EXPERIMENT, "worst camera rotation error after the wand, against the truth",
                    float(cameras["rotation error after (deg)"].max()), "deg", data=data,
                    bound=ROTATION_BOUND),
        summary_row(EXPERIMENT, "worst camera centre error after the wand, against the truth",
                    float(cameras["centre error after (mm)"].max()), "mm", data=data, bound=CENTRE_BOUND),
        summary_row(EXPERIMENT, "worst starting camera rotation error (the perturbation)",
                    float(cameras["rotation error before (deg)"].max()), "deg", data=data),
        summary_row(EXPERIMENT, "worst starting camera centre error (the perturbation)",
                    float(cameras["centre error before (mm)"].max()), "mm", data=data),
        summary_row(EXPERIMENT, "wand length error, median over poses (worst seed)",
                    float(motion["wand length error median (mm)"].max()), "mm", data=data,
                    bound=LENGTH_BOUND),
        summary_row(EXPERIMENT, "wand length error, 95th percentile over poses (worst seed)",
                    float(motion["wand length error p95 (mm)"].max()), "mm", data=data, bound=LENGTH_BOUND),
        summary_row(EXPERIMENT, "mean reprojection RMS after the wand",
                    float(cameras["reprojection after (px)"].mean()), "px", data=data),
        summary_row(EXPERIMENT, "rigs' mean 3-D distance on a resting marker, wand-calibrated cameras",
                    rig("wand", "mean distance (mm)"), "mm", thesis="rig_distance", data=rest,
                    bound=RIGS_BOUND),
        summary_row(EXPERIMENT, "wand-calibrated rigs' mean point against the truth (world frame fitted to "
                    "the starting cameras)", wand_error, "mm", truth_error=wand_error, data=rest),
        summary_row(EXPERIMENT, "rigs' mean 3-D distance on a resting marker, board-calibrated cameras "
                    "(the thesis' way)", rig("board", "mean distance (mm)"), "mm", thesis="rig_distance",
                    data=rest),
        summary_row(EXPERIMENT, "rigs' mean 3-D distance on a resting marker, true cameras (centroids only)",
                    rig("true", "mean distance (mm)"), "mm", data=rest),
        summary_row(EXPERIMENT, "rigs' exact-projection distance, starting cameras",
                    rig("start", "exact-projection distance (mm)"), "mm", data=rest),
        summary_row(EXPERIMENT, "rigs' exact-projection distance, wand over starting cameras",
                    rig("wand", "exact-projection distance (mm)")
                    / rig("start", "exact-projection distance (mm)"), "ratio", data=rest,
                    bound=IMPROVES_BOUND),
        summary_row(EXPERIMENT, "worst camera rotation error, frames taken as one instant (as-is)",
                    float(as_is["max rotation error (deg)"].max()), "deg", data=data),
        summary_row(EXPERIMENT, "wand length error p95, frames taken as one instant (as-is, worst seed)",
                    float(as_is["wand length error p95 (mm)"].max()), "mm", data=data),
        summary_row(EXPERIMENT, "wand poses left with only slow frames (slow), fewest over seeds",
                    float(slow["poses used"].min()), "poses", data=data),
        summary_row(EXPERIMENT, f"knocked camera ({KNOCK_DEG:g} deg) flagged after, worst seed",
                    float(knocks["delay_s"].max()), "s", data=f"simulated ({len(knocks)} knocked climbs)",
                    bound=KNOCK_BOUND),
        summary_row(EXPERIMENT, "knocked camera's frames until flagged, worst seed",
                    float(knocks["frames"].max()), "frames", data=f"simulated ({len(knocks)} knocked climbs)",
                    bound=FRAMES_BOUND),
        summary_row(EXPERIMENT, "other cameras flagged in the knocked climbs",
                    int(knocks["false_alarms"].sum()), "cameras",
                    data=f"simulated ({len(knocks)} knocked climbs)", bound=FALSE_ALARM_BOUND),
    ]
    if with_board:
        rows[10:10] = [
            summary_row(EXPERIMENT, "worst camera rotation error, wand started from the board-calibrated "
                        "cameras (intrinsics refined)", float(from_board["rotation error after (deg)"].max()),
                        "deg", data=data),
            summary_row(EXPERIMENT, "worst camera centre error, wand started from the board-calibrated "
                        "cameras (intrinsics refined)", float(from_board["centre error after (mm)"].max()),
                        "mm", data=data),
            summary_row(EXPERIMENT, "rigs' mean 3-D distance on a resting marker, wand started from the "
                        "board-calibrated cameras", rig("board + wand", "mean distance (mm)"), "mm",
                        thesis="rig_distance", data=rest)]
    return Report(rows, {"cameras": cameras, "timings": timings, "rigs": rigs, "rig_summary": rig_summary,
                         "knock": knocks, "from_board": from_board}, args.settings, files)


if __name__ == "__main__":
    main()
