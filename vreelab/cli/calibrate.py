"""``calibrate intrinsics | stereo | extrinsics | wand``: camera calibration (thesis 4.3.2, 5.1.1, 5.2.1)."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

from .. import calibration
from ..calibration.wand import TIMINGS
from ..camera import Camera, load_cameras, load_mask, mask_for_camera, save_cameras
from ..camera.files import check_camera_labels
from ..outputs import check_output
from ..sources.images import expand_image_paths, read_gray
from ._common import CommandError, add_json, positive_length_mm, subpix_window, view_error_threshold
from ._progress import Progress


def add_parser(subparsers) -> None:
    about = "camera calibration: intrinsics, a stereo pair, world poses from the wall board"
    kinds = subparsers.add_parser("calibrate", help=about, description=about).add_subparsers(
        title="calibrations", metavar="KIND"
    )

    about = "Zhang calibration of one camera from checkerboard images"
    intrinsics = kinds.add_parser("intrinsics", help=about, description=about)
    intrinsics.add_argument("images", nargs="+", type=Path, help="checkerboard images or folders")
    _add_board_options(intrinsics)
    intrinsics.add_argument("--name", default="camera",
                            help="camera name in the file (default: %(default)s)")
    intrinsics.add_argument("--rig", default="", help="rig name in the file (default: none)")
    intrinsics.add_argument("--role", default="ir", choices=("ir", "rgb"),
                            help="what the camera sees, IR markers or the RGB hand view "
                                 "(default: %(default)s)")
    intrinsics.add_argument("--out", type=Path, required=True, help="camera file to write")
    add_json(intrinsics)
    intrinsics.set_defaults(run=run_intrinsics)

    about = "intrinsics of two cameras and their relative pose from paired checkerboard images"
    stereo = kinds.add_parser("stereo", help=about, description=about)
    stereo.add_argument("--left", nargs="+", type=Path, required=True, help="left images or folder")
    stereo.add_argument("--right", nargs="+", type=Path, required=True,
                        help="right images or folder, paired with --left in order")
    _add_board_options(stereo)
    stereo.add_argument("--names", default="left,right",
                        help="camera names, left first (default: %(default)s)")
    stereo.add_argument("--rig", default="", help="rig name in the file (default: none)")
    stereo.add_argument("--out", type=Path, required=True, help="camera file to write")
    add_json(stereo)
    stereo.set_defaults(run=run_stereo)

    about = "world pose of each camera from one view of the wall's ChArUco board"
    extrinsics = kinds.add_parser("extrinsics", help=about, description=about)
    extrinsics.add_argument("--cameras", type=Path, required=True, help="camera file")
    extrinsics.add_argument("images", nargs="+", type=Path,
                            help="one image of the wall board per camera, in the file's order")
    defaults = calibration.WallBoard()
    extrinsics.add_argument("--board", default=f"{defaults.squares_x}x{defaults.squares_y}",
                            help="squares of the board, across x down (default: %(default)s)")
    extrinsics.add_argument("--square-mm", type=float, default=defaults.square_mm,
                            help="side of a chessboard square, mm (default: %(default)s)")
    extrinsics.add_argument("--marker-mm", type=float, default=defaults.marker_mm,
                            help="side of an ArUco marker, mm (default: %(default)s)")
    extrinsics.add_argument("--dictionary", default=defaults.dictionary,
                            help="the markers' ArUco dictionary (default: %(default)s)")
    extrinsics.add_argument("--out", type=Path,
                            help="camera file to write (default: update the --cameras file)")
    add_json(extrinsics)
    extrinsics.set_defaults(run=run_extrinsics)

    about = "every IR camera refined together from a recording of a two-LED wand waved through the volume"
    wand = kinds.add_parser("wand", help=about, description=about)
    wand.add_argument("--recording", type=Path, required=True,
                      help="recording folder of the wand session (its cameras.json: the starting cameras)")
    wand.add_argument("--wand-mm", type=positive_length_mm, required=True,
                      help="distance between the centres of the wand's two LEDs, mm")
    wand.add_argument("--out", type=Path, required=True,
                      help="camera file to write: the starting camera file with its IR cameras adjusted")
    wand.add_argument("--cameras", type=Path, default=None,
                      help="starting camera file, e.g. from the wall board (default: the recording's "
                           "cameras.json)")
    wand.add_argument("--timing", choices=TIMINGS, default="motion",
                      help="frames of unsynchronised cameras: motion moves each LED to its frame set's time "
                           "by its image velocity, slow keeps only frame sets whose LEDs hardly moved, "
                           "as-is takes each set as one instant (default: %(default)s)")
    wand.add_argument("--refine-intrinsics", action="store_true",
                      help="also refine each IR camera's fx, fy, cx, cy, k1, k2 (default: off)")
    add_json(wand)
    wand.set_defaults(run=run_wand)


def _add_board_options(parser) -> None:
    parser.add_argument("--pattern", default="9x6",
                        help="inner corners of the checkerboard, COLUMNSxROWS (default: %(default)s)")
    parser.add_argument("--square-mm", type=float, default=25.0,
                        help="side of a square, mm (default: %(default)s)")
    parser.add_argument("--max-view-error", type=view_error_threshold,
                        default=calibration.THESIS_MAX_VIEW_ERROR_PX,
                        help="drop views whose mean error exceeds this many px and calibrate "
                             "again (thesis 5.1.1; default: %(default)s); 0 or none keeps every view")
    parser.add_argument("--subpix-window", type=subpix_window,
                        default=calibration.OPENCV_SUBPIX_WINDOW,
                        help="half size of the corner refinement window in px, or auto "
                             "(default: %(default)s, OpenCV's)")


#: The library's field names and the options that set them, for the messages.
_OPTIONS = {"pattern": "--pattern", "square_mm": "--square-mm", "subpix_window": "--subpix-window",
            "board": "--board", "marker_mm": "--marker-mm", "dictionary": "--dictionary",
            "name": "--name", "rig": "--rig"}


def _as_option(exc: ValueError, options=None) -> ValueError:
    """The library's ``"field: ..."`` message as ``"--option: ..."`` (``options`` maps fields)."""
    field, separator, rest = str(exc).partition(": ")
    option = (options or _OPTIONS).get(field) if separator else None
    return ValueError(f"{option}: {rest}") if option else exc


def _checkerboard(args):
    try:
        return calibration.Checkerboard.from_pattern(args.pattern, args.square_mm)
    except ValueError as exc:
        raise _as_option(exc) from None


def _check_labels(options, **labels) -> None:
    """Camera names and rig with the camera file's rules, before any work."""
    try:
        check_camera_labels(**labels)
    except ValueError as exc:
        raise _as_option(exc, options) from None


def _read_images(paths, board, window):
    """Every image read and checked (one size, large enough for the board): (images, size)."""
    images = [read_gray(p) for p in paths]
    first = (images[0].shape[1], images[0].shape[0])
    for path, image in zip(paths, images, strict=True):
        if (image.shape[1], image.shape[0]) != first:
            raise ValueError(f"{path}: image size {image.shape[1]}x{image.shape[0]} differs from "
                             f"{paths[0]} ({first[0]}x{first[1]})")
    try:
        calibration.check_checkerboard_image(first, board, window)
    except ValueError as exc:
        field, _, rest = str(exc).partition(": ")
        if field == "subpix_window":
            raise ValueError(f"--subpix-window: {rest} ({paths[0]})") from None
        raise ValueError(f"{paths[0]}: {rest}") from None
    return images, first


def _detect(paths, images, board, window):
    return calibration.detect_checkerboard_views(images, board, [p.name for p in paths], window)


def _report_not_found(result) -> None:
    for name in result.not_found:
        print(f"vreelab: warning: board not found in {name}", file=sys.stderr)


def intrinsics_text(result) -> str:
    """The readable summary of a one-camera calibration (also the demo's)."""
    K = result.camera.K
    lines = [
        f"camera {result.camera.name}: {len(result.views)} views used, rms {result.rms:.4f} px",
        f"  fx {K[0, 0]:.2f}  fy {K[1, 1]:.2f}  cx {K[0, 2]:.2f}  cy {K[1, 2]:.2f} px",
        "  dist " + " ".join(f"{d:+.5f}" for d in result.camera.dist),
    ]
    if result.dropped:
        lines.append(f"  dropped (mean error above threshold): {', '.join(result.dropped)}")
    if result.not_found:
        lines.append(f"  board not found: {', '.join(result.not_found)}")
    worst = max(result.per_view_errors.items(), key=lambda kv: kv[1])
    lines.append(f"  worst view {worst[0]}: {worst[1]:.3f} px mean")
    return "\n".join(lines)


def run_intrinsics(args):
    board = _checkerboard(args)
    _check_labels({"name": "--name", "rig": "--rig", "role": "--role"},
                  name=args.name, rig=args.rig, role=args.role)
    paths = expand_image_paths(args.images)
    check_output(args.out, inputs=paths, what="camera file")
    images, size = _read_images(paths, board, args.subpix_window)
    views = _detect(paths, images, board, args.subpix_window)
    result = calibration.calibrate_intrinsics(views, size, max_view_error=args.max_view_error,
                                              name=args.name, rig=args.rig, role=args.role)
    _report_not_found(result)
    save_cameras(args.out, [result.camera])
    summary = result.summary() | {"out": str(args.out)}
    return summary, intrinsics_text(result) + f"\nwrote {args.out}"


def run_stereo(args):
    board = _checkerboard(args)
    names = tuple(n.strip() for n in args.names.split(","))
    if len(names) != 2 or not all(names) or names[0] == names[1]:
        raise ValueError(f"--names: expected two different names such as left,right, got {args.names!r}")
    for name in names:
        _check_labels({"name": "--names", "rig": "--rig"}, name=name, rig=args.rig)
    left_paths, right_paths = expand_image_paths(args.left), expand_image_paths(args.right)
    if len(left_paths) != len(right_paths):
        raise ValueError(f"--right: {len(right_paths)} right images for {len(left_paths)} left images")
    check_output(args.out, inputs=left_paths + right_paths, what="camera file")
    left_images, left_size = _read_images(left_paths, board, args.subpix_window)
    right_images, right_size = _read_images(right_paths, board, args.subpix_window)
    for left_path, right_path, a, b in zip(left_paths, right_paths, left_images, right_images, strict=True):
        if a.shape != b.shape:
            raise ValueError(f"--right: {right_path} is {b.shape[1]}x{b.shape[0]} px, its pair {left_path} "
                             f"is {a.shape[1]}x{a.shape[0]} px (a pair is two images of one size)")
    left = _detect(left_paths, left_images, board, args.subpix_window)
    right = _detect(right_paths, right_images, board, args.subpix_window)
    result = calibration.calibrate_stereo(left, right, left_size, right_size,
                                          max_view_error=args.max_view_error, names=names,
                                          rig=args.rig)
    _report_not_found(result.left)
    _report_not_found(result.right)
    save_cameras(args.out, result.cameras)
    text = "\n".join([
        intrinsics_text(result.left),
        intrinsics_text(result.right),
        f"stereo: {result.pairs} pairs, rms {result.rms:.4f} px, "
        f"baseline {result.baseline_mm:.2f} mm",
        f"wrote {args.out}",
    ])
    return result.summary() | {"out": str(args.out)}, text


def run_extrinsics(args):
    try:
        squares_x, squares_y = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board: expected SQUARESxSQUARES such as 9x7, got {args.board!r}") from None
    try:
        board = calibration.WallBoard(squares_x, squares_y, args.square_mm, args.marker_mm,
                                      args.dictionary)
    except ValueError as exc:
        raise _as_option(exc) from None
    cameras = load_cameras(args.cameras)
    if len(args.images) != len(cameras):
        raise ValueError(
            f"{args.cameras}: holds {len(cameras)} cameras, got {len(args.images)} images "
            "(one per camera, in the file's order)"
        )
    # Without --out the camera file is updated in place (written whole, after the work).
    check_output(args.out or args.cameras, inputs=args.images, what="camera file")
    # An image that cannot be read, or is not of its camera's size, is refused before any work.
    images = [read_gray(path) for path in args.images]
    for camera, path, image in zip(cameras, args.images, images, strict=True):
        if (image.shape[1], image.shape[0]) != camera.image_size:
            raise ValueError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, camera {camera.name!r} "
                             f"is calibrated for {camera.image_size[0]}x{camera.image_size[1]}")
    updated: list[Camera] = []
    per_camera, failures = {}, []
    for camera, path, image in zip(cameras, args.images, images, strict=True):
        try:
            result = calibration.calibrate_extrinsics(camera, image, board, image_name=str(path))
        except ValueError as exc:
            # A board not found: the other cameras go on; this one keeps what the file had.
            failures.append(str(exc))
            per_camera[camera.name] = {"image": str(path), "error": str(exc)}
            updated.append(camera)
            continue
        updated.append(result.camera)
        per_camera[camera.name] = {
            "image": str(path),
            "reprojection_error_px": result.reprojection_error_px,
            "corners": len(result.view.ids),
            "center_mm": result.camera.center.tolist(),
        }
    out = args.out or args.cameras
    if len(failures) < len(cameras):
        save_cameras(out, updated)
    summary = {"cameras": per_camera, "out": str(out) if len(failures) < len(cameras) else None}
    lines = []
    for name, entry in per_camera.items():
        if "error" in entry:
            lines.append(f"camera {name}: FAILED: {entry['error']}")
        else:
            x, y, z = entry["center_mm"]
            lines.append(f"camera {name}: {entry['corners']} corners, reprojection "
                         f"{entry['reprojection_error_px']:.3f} px, centre "
                         f"({x:.0f}, {y:.0f}, {z:.0f}) mm")
    if failures:
        raise CommandError("; ".join(failures), result=summary)
    lines.append(f"wrote {out}")
    return summary, "\n".join(lines)


# --- calibrate wand ------------------------------------------------------------------

#: The library's fields of ``calibrate_wand_recording`` and the options that set them.
_WAND_OPTIONS = {"wand_mm": "--wand-mm", "timing": "--timing"}
#: Unreadable frames named one by one on stderr; the rest are counted.
_SHOWN_FRAME_ERRORS = 5


def _mask_sources(cameras, cameras_file: Path, folder: Path) -> dict:
    """Where each IR camera's filter mask is: its camera file entry's ``mask`` (as ``locate``
    reads it), else the recording's ``masks/NAME.png`` (``track --record`` writes them), else None."""
    sources = {}
    for camera in cameras:
        if camera.role != "ir":
            continue
        if camera.extra.get("mask") is not None:
            sources[camera.name] = ("entry", cameras_file)
        elif (folder / "masks" / f"{camera.name}.png").is_file():
            sources[camera.name] = ("recording", folder / "masks" / f"{camera.name}.png")
        else:
            sources[camera.name] = None
    return sources


def _load_masks(cameras, sources) -> dict:
    masks = {}
    for camera in cameras:
        source = sources.get(camera.name)
        if source is None:
            continue
        kind, path = source
        masks[camera.name] = (mask_for_camera(camera, path) if kind == "entry"
                              else load_mask(path, camera.image_size))
    return masks


def _masks_moved_to(cameras, source_file: Path, out: Path) -> list:
    """The cameras with their ``mask`` file names made relative to ``out``'s folder (they are
    relative to the camera file they came from)."""
    moved = []
    start, end = source_file.resolve().parent, out.resolve().parent
    for camera in cameras:
        name = camera.extra.get("mask")
        if isinstance(name, str) and name.strip() and start != end:
            relative = os.path.relpath(start / name, end)
            camera = replace(camera, extra={**camera.extra, "mask": Path(relative).as_posix()})
        moved.append(camera)
    return moved


def run_wand(args):
    from ..calibration.wand import calibrate_wand_recording
    from ..sources import read_recording

    cameras_file = args.cameras if args.cameras is not None else args.recording / "cameras.json"
    inputs = [cameras_file, args.recording / "cameras.json", args.recording / "frames.csv",
              args.recording / "recording.json"]
    check_output(args.out, inputs=inputs, what="camera file")
    recording = read_recording(args.recording)
    if not recording.complete:
        print(f"vreelab: warning: {recording.warning}", file=sys.stderr)
    cameras = recording.cameras if args.cameras is None else load_cameras(args.cameras)
    sources = _mask_sources(cameras, cameras_file, args.recording)
    # The mask files are inputs too.
    check_output(args.out, what="camera file", inputs=[
        *(source[1] for source in sources.values() if source and source[0] == "recording"),
        *(cameras_file.parent / c.extra["mask"] for c in cameras
          if isinstance(c.extra.get("mask"), str) and c.extra["mask"].strip())])
    masks = _load_masks(cameras, sources)
    try:
        with Progress("calibrate wand: the LEDs in every frame", "frames") as progress:
            result = calibrate_wand_recording(recording, args.wand_mm, cameras, masks, timing=args.timing,
                                              refine_intrinsics=args.refine_intrinsics, progress=progress)
    except ValueError as exc:
        field, separator, rest = str(exc).partition(": ")
        if separator and field in _WAND_OPTIONS:
            raise ValueError(f"{_WAND_OPTIONS[field]}: {rest}") from None
        if separator and field == "cameras":
            raise ValueError(f"{cameras_file}: {rest}") from None
        if separator and field in ("frames", "observations"):
            unmasked = [name for name, source in sources.items() if source is None]
            hint = (f" (no filter mask for {', '.join(unmasked)}: blobs of reflections are not masked out; "
                    "give masks in the camera file or the recording's masks folder)" if unmasked else "")
            raise ValueError(f"{args.recording}: {rest}{hint}") from None
        raise
    for message in result.frame_errors[:_SHOWN_FRAME_ERRORS]:
        print(f"vreelab: warning: frame skipped: {message}", file=sys.stderr)
    if len(result.frame_errors) > _SHOWN_FRAME_ERRORS:
        print(f"vreelab: warning: {len(result.frame_errors) - _SHOWN_FRAME_ERRORS} more frames skipped",
              file=sys.stderr)
    save_cameras(args.out, _masks_moved_to(result.cameras, cameras_file, args.out))
    summary = result.summary() | {
        "out": str(args.out), "recording": str(args.recording), "cameras_file": str(cameras_file),
        "recording_complete": recording.complete,
        "masks": {name: None if source is None else str(source[1]) for name, source in sources.items()},
    }
    text = wand_text(summary)
    failures = []
    if result.frame_errors:
        failures.append(f"{len(result.frame_errors)} frames of {args.recording} could not be read "
                        f"(first: {result.frame_errors[0]}); calibrated from the others")
    if result.unseen:
        failures.append(f"cameras {list(result.unseen)} saw no wand pose used; written as they were in "
                        f"{cameras_file}")
    if failures:
        raise CommandError("; ".join(failures) + f"; wrote {args.out}", result=summary)
    return summary, text


def wand_text(summary: dict) -> str:
    """The readable summary of ``calibrate wand``: per camera residuals and pose change, the wand."""
    cameras = summary["cameras"]
    lines = [f"wand calibration of {len(cameras)} IR cameras from {summary['poses_used']} wand poses "
             f"({summary['poses_rejected']} rejected), recording {summary['recording']}",
             f"  timing: {summary['timing']}: {summary['timing_text']}"]
    unsteady = [name for name, steady in summary["steady_clock"].items() if not steady]
    if unsteady:
        lines.append(f"  frame times: host timestamps as they are for {', '.join(unsteady)} (frame clock not "
                     "steady), the smoothed frame clock for the others")
    else:
        lines.append("  frame times: each camera's smoothed frame clock")
    unmasked = [name for name, source in summary["masks"].items() if source is None]
    if unmasked:
        lines.append(f"  no filter mask for {', '.join(unmasked)}: reflections are not masked out")
    lines.append(f"  {'camera':14s} {'rows':>5s} {'before px':>10s} {'after px':>9s} {'turned deg':>11s} "
                 f"{'moved mm':>9s}")
    for name, entry in cameras.items():
        error = entry["reprojection_error_px"]
        lines.append(f"  {name:14s} {entry['rows_used']:5d} {error['before']:10.3f} {error['after']:9.3f} "
                     f"{entry['rotation_change_deg']:11.3f} {entry['center_change_mm']:9.2f}")
    lines.append("  (px: RMS reprojection error, before with the starting cameras, after with the adjusted)")
    for name in summary["unseen"]:
        lines.append(f"  {name}: saw no wand pose used, kept as started")
    length = summary["wand_length_error_mm"]
    lines.append(f"  wand length {summary['wand_mm']:g} mm: error median {length['median']:.3f} mm, "
                 f"p95 {length['p95']:.3f} mm")
    lines.append(f"wrote {summary['out']}")
    return "\n".join(lines)
