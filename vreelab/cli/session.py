"""``session new | check | show FILE``: the session file of the live loop (thesis 5.2.1)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..outputs import check_output, check_outputs
from ._common import CommandError, add_json


def add_parser(subparsers) -> None:
    about = "the session file of the live loop: cameras, masks, volume, threshold, trackers"
    actions = subparsers.add_parser("session", help=about, description=about).add_subparsers(
        title="actions", metavar="ACTION")

    about = "write a session file for a camera file (or for the simulated wall)"
    new = actions.add_parser("new", help=about, description=about)
    new.add_argument("file", type=Path, help="session file to write")
    new.add_argument("--cameras", type=Path, default=None,
                     help="camera file (with --sim: where to write the simulator's; default: "
                          "none, with --sim cameras.json next to the session)")
    new.add_argument("--volume", type=_volume, default=None, metavar="X0,X1,Y0,Y1,Z0,Z1",
                     help="tracking volume, world mm; write --volume=-1500,... when it starts with a "
                          "minus (default: none, the region two cameras see between the wall and "
                          "the rigs)")
    new.add_argument("--threshold", type=_threshold, default=None, metavar="DN",
                     help="blob threshold, DN (default: none, the detector's own)")
    new.add_argument("--magcal", type=_magcal, action="append", default=None, metavar="ID=PATH",
                     help="magnetometer calibration of tracker ID 1-4, repeatable (default: none)")
    new.add_argument("--alignment", type=Path, default=None,
                     help="alignment file, ENU to wall and each tracker's mounting (default: none)")
    new.add_argument("--sim", action="store_true",
                     help="a session for the simulated wall: write its true IR and RGB cameras "
                          "(default: off)")
    new.add_argument("--seed", type=_seed, default=0,
                     help="with --sim: the simulation's seed (default: %(default)s)")
    add_json(new)
    new.set_defaults(run=run_new)

    about = "validate a session file and everything it references"
    check = actions.add_parser("check", help=about, description=about)
    check.add_argument("file", type=Path, help="session file")
    add_json(check)
    check.set_defaults(run=run_check)

    about = "summarise a session file"
    show = actions.add_parser("show", help=about, description=about)
    show.add_argument("file", type=Path, help="session file")
    add_json(show)
    show.set_defaults(run=run_show)


def run_new(args):
    from ..camera import save_cameras
    from ..live.session import new_session

    if args.file.exists() and args.file.is_dir():
        raise ValueError(f"{args.file}: is a folder, not a session file")
    inputs = [args.alignment, *(path for _, path in args.magcal or [])]
    check_output(args.file, inputs=inputs if args.sim else [args.cameras, *inputs], what="session file")
    if args.sim:
        from ..sources import SimulatedWall

        cameras_file = args.cameras or args.file.parent / "cameras.json"
        # Both outputs checked before either is written.
        check_outputs([cameras_file, args.file], what="session's file")
        save_cameras(cameras_file, SimulatedWall("climber", seconds=1.0, seed=args.seed,
                                                 include_rgb=True).cameras)
    elif args.cameras is None:
        raise CommandError("session new: give --cameras CAMS.json (or --sim)")
    else:
        cameras_file = args.cameras
    magcal = dict(args.magcal or [])
    session = new_session(cameras_file, args.file, volume=args.volume,
                          threshold_dn=args.threshold,
                          magcal=magcal, alignment=args.alignment)
    result = _summary(session)
    result["written"] = str(args.file)
    return result, f"written {args.file}\n{_text(result)}"


def run_check(args):
    from ..live.session import check_session

    problems = check_session(args.file)
    result = {"file": str(args.file), "ok": not problems, "problems": problems}
    if problems:
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        raise CommandError(problems[0] + more, result=result)
    return result, f"{args.file}: fine"


def run_show(args):
    from ..live.session import load_session

    session = load_session(args.file)
    result = _summary(session)
    return result, _text(result)


# --- output ----------------------------------------------------------------------------------

def _summary(session) -> dict:
    """The session's fields and what its camera file holds (null where it does not load)."""
    result = {"file": str(session.path), "session": session.to_dict(),
              "cameras_file": str(session.cameras_path)}
    try:
        cameras = session.load_cameras()
    except ValueError as exc:
        result["cameras"], result["cameras_error"] = None, str(exc)
    else:
        result["cameras"] = [{"name": c.name, "role": c.role, "rig": c.rig, "posed": c.has_pose,
                              "image_size": list(c.image_size)} for c in cameras]
    return result


def _text(result) -> str:
    data = result["session"]
    lines = [f"session {result['file']} (version {data['version']})",
             f"  cameras   {result['cameras_file']}"]
    if result["cameras"] is None:
        lines.append(f"            does not load: {result['cameras_error']}")
    else:
        for c in result["cameras"]:
            lines.append(f"            {c['name']:<12} {c['role']:<3} rig {c['rig'] or '-':<6} "
                         f"{c['image_size'][0]}x{c['image_size'][1]} "
                         f"{'posed' if c['posed'] else 'no extrinsics'}")
    volume = data["volume_mm"]
    lines.append("  volume    " + ("default (what two cameras see)" if volume is None else
                                   ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in zip("xyz", volume,
                                                                                          strict=True))
                                   + " mm"))
    threshold = data["threshold_dn"]
    lines.append("  threshold " + ("adaptive (each frame's background, noise and brightest spot)"
                                   if threshold is None else f"{threshold:g} DN"))
    masks = data["masks"]
    lines.append("  masks     " + (", ".join(f"{name}: {'+'.join(entry)}" for name, entry in masks.items())
                                   or "none stored (whole image, no interference filter until calibrated)"))
    lines.append("  trackers  " + ", ".join(f"{limb} {k}" for limb, k in data["tracker_ids"].items()))
    lines.append("  magcal    " + (", ".join(f"ID {k}: {v if isinstance(v, str) else 'inline'}"
                                             for k, v in data["magcal"].items()) or "none"))
    alignment = data.get("alignment")
    lines.append("  alignment " + ("none" if alignment is None else
                                   alignment if isinstance(alignment, str) else "inline"))
    if data.get("camera_ids"):
        lines.append("  devices   " + ", ".join(f"{k}: {v}" for k, v in data["camera_ids"].items()))
    if data.get("camera_settings"):
        for stage, values in data["camera_settings"].items():
            lines.append(f"  {stage:<9} " + ", ".join(f"{k} {v:g}" for k, v in values.items()))
    return "\n".join(lines)


# --- argument types --------------------------------------------------------------------------

def _volume(text: str):
    from ..optical import check_volume

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected X0,X1,Y0,Y1,Z0,Z1 in mm, got {text!r}")
    try:
        bounds = check_volume([values[0:2], values[2:4], values[4:6]], "--volume")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return tuple((float(lo), float(hi)) for lo, hi in bounds)


def _threshold(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a grey level in DN, got {text!r}") from None
    if not 0 < value < 255:
        raise argparse.ArgumentTypeError(f"expected a grey level between 0 and 255, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:  # numpy's generators take non-negative seeds only
        raise argparse.ArgumentTypeError(f"expected a non-negative whole number, got {text!r}")
    return value


def _magcal(text: str):
    key, equals, path = text.partition("=")
    if not equals or not key.strip().isdigit() or not 1 <= int(key) <= 4 or not path:
        raise argparse.ArgumentTypeError(f"expected ID=PATH with a tracker ID 1-4, got {text!r}")
    return int(key), Path(path)
