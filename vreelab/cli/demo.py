"""``demo``: the main job on the embedded data (thesis 5.1.1, 5.2, 6.3).

Calibration of the shipped real stereo set, then the live loop on the simulated climbing wall
(four IR cameras, two RGB cameras, four inertial trackers) streaming to a receiver on this host
for about 20 s, with a progress display, a summary table against the thesis' figures and the
simulator's truth, and a picture of the session.
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import calibration
from ..camera import save_cameras
from ..outputs import prepare_folder
from ._common import add_json, positive_seconds, seed
from ._progress import Progress
from .calibrate import intrinsics_text
from .track import summary_text


def add_parser(subparsers) -> None:
    about = ("the main job on the embedded data: calibration of the real stereo set, then the live loop on "
             "the simulated climbing wall streaming to a receiver, a summary and a picture")
    parser = subparsers.add_parser("demo", help=about, description=about)
    parser.add_argument("--out", type=Path, default=Path("vreelab-demo"),
                        help="folder for the camera file and the pictures, new or empty "
                             "(default: ./%(default)s)")
    parser.add_argument("--force", action="store_true",
                        help="replace an earlier demo's output in --out (default: off, a folder that "
                             "holds files is refused)")
    parser.add_argument("--seconds", type=positive_seconds, default=20.0,
                        help="seconds of the simulated climb to track live (default: %(default)s)")
    parser.add_argument("--seed", type=seed, default=1,
                        help="seed of the simulated session (default: %(default)s)")
    parser.add_argument("--lockstep", action="store_true",
                        help="a simulated clock instead of real time (default: off, real time)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from .. import plots  # matplotlib only where a picture is drawn
    from ..experiments import SAMPLE_IMAGE_SIZE, sample_views

    prepare_folder(args.out, force=args.force, owned=_only_demo_files, what="demo's output folder")
    result = calibration.calibrate_stereo(sample_views("left"), sample_views("right"), SAMPLE_IMAGE_SIZE,
                                          names=("left", "right"))
    cameras_file = args.out / DEMO_FILES[0]
    save_cameras(cameras_file, result.cameras)
    picture = args.out / DEMO_FILES[1]
    plots.save_view_error_figure(result.left, picture,
                                 threshold=calibration.THESIS_MAX_VIEW_ERROR_PX)
    tracking, received, details = _live(args)
    live_picture = args.out / DEMO_FILES[2]
    stopped = bool(tracking.get("interrupted"))
    if not stopped:  # after Ctrl-C the summary so far, without the picture (drawing it takes seconds)
        from ..sim.params import SimParameters

        plots.save_live_figure(details["cameras"], SimParameters().layout, details, tracking, live_picture)
    summary = {
        "data": "calibration/opencv-9x6-stereo (13 real stereo pairs)",
        "stereo": result.summary(),
        "cameras_file": str(cameras_file),
        "picture": str(picture),
        "tracking": tracking,
        "received": received,
        "live_picture": None if stopped else str(live_picture),
        "interrupted": stopped,
    }
    lost = sum(p["lost"] for p in received["ports"].values())
    got = sum(p["received"] for p in received["ports"].values())
    text = "\n".join([
        "vreelab demo",
        "1. calibration of the real 9x6 stereo sample set (thesis 5.1.1, Fig. 5.8)",
        intrinsics_text(result.left),
        intrinsics_text(result.right),
        f"stereo: rms {result.rms:.4f} px, baseline {result.baseline_mm:.2f} mm",
        f"2. the live loop on the simulated wall, {tracking['seconds']:.1f} s: four unsynchronised IR "
        "cameras, two RGB cameras, four inertial trackers, every stream to a receiver on this host",
        summary_text(tracking),
        f"the receiver got {got} datagrams, {lost} lost",
        f"wrote {cameras_file} and {picture}" + ("" if stopped else f" and {live_picture}"),
    ])
    return summary, text


#: What the demo writes in its folder (``--force`` replaces a folder holding only these).
DEMO_FILES = ("cameras.json", "reprojection_errors.png", "live_session.png")


def _only_demo_files(folder: Path) -> bool:
    return all(entry.name in DEMO_FILES and entry.is_file() for entry in folder.iterdir())


def _live(args):
    """The live loop on the simulated climb, to a receiver of our own, with a progress display."""
    from ..live import track
    from ..net import Receiver, find_free_base

    base = find_free_base()
    with Progress("demo: rendering the simulated climb ahead", "frames") as prepare, \
            Progress("demo: tracking live", "s") as progress, Receiver(base_port=base) as receiver:
        shown, first = [time.monotonic()], []

        def hook(event, now, board):
            if not first:
                first.append(now)
            wall = time.monotonic()
            if wall - shown[0] > 0.5:
                shown[0] = wall
                progress(round(now - first[0]), round(args.seconds))

        tracking, details = track("sim", seconds=args.seconds, lockstep=args.lockstep, seed=args.seed,
                                  base_port=base, prepare_progress=prepare, hook=hook, details=True,
                                  show_board=False)
        if not tracking["interrupted"]:  # after Ctrl-C, what arrived so far
            progress(round(args.seconds), round(args.seconds))
            time.sleep(0.2)  # the last datagrams on their way
        received = receiver.summary()
    return tracking, received, details
