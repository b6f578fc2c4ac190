"""``sim``: record a scene of the simulated climbing wall (the simulator's recording format)."""

from __future__ import annotations

from pathlib import Path

from ..sim.scenes import SCENES
from ._common import EXIT_STOPPED, CommandError, add_json, positive_seconds, seed
from ._progress import Progress


def add_parser(subparsers) -> None:
    about = "record a scene of the simulated climbing wall"
    parser = subparsers.add_parser("sim", help=about, description=about)
    parser.add_argument("scene", choices=SCENES, help="the experiment scene")
    parser.add_argument("--seconds", type=positive_seconds, default=2.0,
                        help="duration, s, at least one frame period (board scenes: one pose per "
                             "second; default: %(default)s)")
    parser.add_argument("--seed", type=seed, default=0,
                        help="seed of the simulated session (default: %(default)s)")
    parser.add_argument("--out", type=Path, required=True,
                        help="recording folder to write: new or empty (or --force)")
    parser.add_argument("--force", action="store_true",
                        help="replace the recording already in --out (default: off, a folder that "
                             "holds files is refused)")
    parser.add_argument("--synchronised", action="store_true",
                        help="ideal cameras: no phase offsets, jitter, clock offsets or drops "
                             "(default: off, the webcams' own timing)")
    parser.add_argument("--cameras-on-host", type=int, default=2,
                        help="webcams per USB host; from 3 on the frame rate fluctuates, thesis Ch. 7 "
                             "(default: %(default)s)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..outputs import prepare_folder
    from ..sources.recording import RecordingInterrupted, record_simulation
    from ..sources.simulator import SimulatedWall

    if args.cameras_on_host < 1:
        raise ValueError(f"--cameras-on-host: expected at least 1, got {args.cameras_on_host}")
    wall = SimulatedWall(args.scene, seconds=args.seconds, seed=args.seed,
                         synchronised=args.synchronised, cameras_on_host=args.cameras_on_host)
    period = wall.params.camera.frame_period_s
    if wall.scene.kind == "markers" and args.seconds < period:
        # Shorter than one frame period, no camera takes a frame: a recording of nothing.
        raise CommandError(f"--seconds: {args.seconds:g} s is shorter than one frame period "
                           f"({period:.4g} s), no frame would be recorded; give at least {period:.4g}")
    prepare_folder(args.out, force=args.force, what="recording")
    try:
        with Progress(f"sim {args.scene}", "frames") as progress:
            summary = record_simulation(wall, args.out, progress=progress)
        if wall.scene.kind == "markers":
            summary["masks"] = _write_masks(args.out, args.seed, wall.params)
    except RecordingInterrupted as exc:
        raise CommandError(f"{exc}; it reads back as an incomplete recording", EXIT_STOPPED,
                           result={"folder": str(args.out), "status": exc.meta["status"],
                                   "recorded_s": exc.meta["recorded_s"],
                                   "recorded_frames": exc.meta["recorded_frames"],
                                   "seconds": args.seconds}) from None
    lines = [f"scene {args.scene}: {args.seconds:g} s, seed {args.seed}, recording in {args.out}"]
    for name, count in summary["frames"].items():
        lines.append(f"  {name}: {count} frames, {summary['dropped'][name]} dropped")
    if "masks" in summary:
        lines.append(f"  interference masks of the empty room: {Path(args.out) / 'masks'}")
    return summary, "\n".join(lines)


def _write_masks(folder, seed, params) -> dict:
    """The IR cameras' interference masks, from one second of the empty room of the same seed (the
    thesis' masks, 5.2.1), into the recording's ``masks`` folder as the live loop's recordings keep
    them (read back by a replay and by ``calibrate wand``); returns camera name -> file."""
    from ..camera import save_mask
    from ..experiments.optical import interference_masks

    (Path(folder) / "masks").mkdir(exist_ok=True)
    files = {}
    for name, mask in interference_masks(seed, params).items():
        files[name] = str(Path(folder) / "masks" / f"{name}.png")
        save_mask(files[name], mask)
    return files
