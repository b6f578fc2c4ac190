"""``demo``: the main job on the embedded data (thesis 5.1.1, 5.2.1).

Calibration of the shipped real stereo set, then optical tracking of the simulated climber
with four unsynchronised IR cameras, with a summary and pictures.
"""

from __future__ import annotations

from pathlib import Path

from .. import calibration
from ..camera import save_cameras
from ._common import add_json, positive_seconds
from ._progress import Progress
from .calibrate import intrinsics_text


def add_parser(subparsers) -> None:
    about = ("the main job on the embedded data: calibration of the real stereo set, then optical "
             "tracking of the simulated climber")
    parser = subparsers.add_parser("demo", help=about, description=about)
    parser.add_argument("--out", type=Path, default=Path("vreelab-demo"),
                        help="folder for the camera file and the pictures (default: ./%(default)s)")
    parser.add_argument("--seconds", type=positive_seconds, default=3.0,
                        help="seconds of the simulated climber to track (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1,
                        help="seed of the simulated session (default: %(default)s)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from .. import plots  # matplotlib only where a picture is drawn
    from ..experiments import SAMPLE_IMAGE_SIZE, sample_views

    result = calibration.calibrate_stereo(sample_views("left"), sample_views("right"), SAMPLE_IMAGE_SIZE,
                                          names=("left", "right"))
    args.out.mkdir(parents=True, exist_ok=True)
    cameras_file = args.out / "cameras.json"
    save_cameras(cameras_file, result.cameras)
    picture = args.out / "reprojection_errors.png"
    plots.save_view_error_figure(result.left, picture,
                                 threshold=calibration.THESIS_MAX_VIEW_ERROR_PX)
    with Progress("demo: tracking the simulated climber", "frames") as progress:
        tracking, track_picture, track_lines = _demo_tracking(args, plots, progress)
    summary = {
        "data": "calibration/opencv-9x6-stereo (13 real stereo pairs)",
        "stereo": result.summary(),
        "cameras_file": str(cameras_file),
        "picture": str(picture),
        "tracking": tracking,
        "tracking_picture": str(track_picture),
    }
    text = "\n".join([
        "vreelab demo",
        "1. calibration of the real 9x6 stereo sample set (thesis 5.1.1, Fig. 5.8)",
        intrinsics_text(result.left),
        intrinsics_text(result.right),
        f"stereo: rms {result.rms:.4f} px, baseline {result.baseline_mm:.2f} mm",
        f"2. optical tracking of the simulated climber, {args.seconds:g} s, four unsynchronised "
        "IR cameras (asynchronous tracker)",
        *track_lines,
        f"wrote {cameras_file}, {picture} and {track_picture}",
    ])
    return summary, text


def _demo_tracking(args, plots, progress):
    """Track the simulated climber with the asynchronous tracker; errors against the truth."""
    from ..experiments import POSITION_STREAMS, track_scene

    run = track_scene("climber", seconds=args.seconds, seed=args.seed, tracker="async", progress=progress)
    streams, lines = {}, []
    for limb, figures in run["limbs"].items():
        error = figures["error"]
        entry = {"rate_hz": figures["rate_hz"], "tracked_fraction": figures["tracked_fraction"],
                 "error_mm": {"rms": error["rms_mm"], "p95": error["p95_mm"]} if error else None}
        streams[POSITION_STREAMS[limb]] = entry
        err = entry["error_mm"]
        lines.append(f"  {limb:11s} updates {entry['rate_hz']:6.1f} Hz (one per camera frame), tracked "
                     f"{100 * entry['tracked_fraction']:5.1f} %, error "
                     + (f"rms {err['rms']:.2f} mm, p95 {err['p95']:.2f} mm" if err else "n/a"))
    picture = args.out / "tracking.png"
    plots.save_track_figure(run["truth"], run["positions"], run["names"], picture)
    summary = {"seconds": args.seconds, "source": "sim", "streams": streams, "stages_ms": run["stages_ms"]}
    return summary, picture, lines
