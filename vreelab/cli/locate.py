"""``locate``: 3-D marker positions from one IR image per camera (thesis 4.3.3, 5.2.1)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..camera import load_cameras, mask_for_camera
from ..optical import CorrespondenceParameters
from ..sources.images import read_gray
from ._common import CommandError, add_json

_EPILOG = """defaults: the blob threshold adapts to each image (half-way from its background to its
brightest pixel; a blob is kept when it peaks within a tenth of the brightest, the marker's
saturated core); the gates follow each camera's calibration residual stored in the camera file
("reprojection_error_px" or "rms", else 1.41 px mean is assumed); the tracking volume is the
region two cameras see (between the wall and the cameras when they face the wall at z = 0, else
within the marker's range). A path that names another camera than its place in the list (a
folder "camera_1" given first, say) is warned about. With --recording, each camera's frame
nearest --time is used and, where the recording has truth, every point gets its error against
the nearest true marker and that marker's name."""


def add_parser(subparsers) -> None:
    about = "3-D marker positions from one image per camera (blobs, correspondence, triangulation)"
    parser = subparsers.add_parser("locate", help=about, description=about, epilog=_EPILOG)
    parser.add_argument("--cameras", type=Path, default=None,
                        help="camera file (with poses); default with --recording: the recording's")
    parser.add_argument("images", nargs="*", type=Path,
                        help="one IR image per camera, in the camera file's order (or --recording)")
    parser.add_argument("--recording", type=Path, default=None, metavar="DIR",
                        help="take the frames from a recording folder instead of images (default: none)")
    parser.add_argument("--time", type=float, default=None, metavar="T",
                        help="with --recording: the moment, s on the recording's frame clock; each "
                             "camera's frame nearest it is used")
    parser.add_argument("--threshold", type=float, default=None,
                        help="fix the blob threshold, grey levels (default: adapted to each image)")
    parser.add_argument("--epipolar-tolerance", type=float, default=None,
                        help="largest epipolar distance of a pair, px (default: from the cameras' "
                             "calibration residuals)")
    parser.add_argument("--max-reprojection-error", type=float, default=None,
                        help="largest reprojection error of a used view, px (default: from the "
                             "cameras' calibration residuals)")
    parser.add_argument("--volume", type=str, default=None, metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
                        help="tracking volume, world mm (default: the region two cameras see); "
                             "write --volume=-500,... when the first number is negative")
    add_json(parser)
    parser.set_defaults(run=run)


def _volume(text):
    from ..optical import check_volume

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6:
        raise ValueError(f"--volume: expected six numbers xmin,ymin,zmin,xmax,ymax,zmax in mm, got {text!r}")
    bounds = check_volume(list(zip(values[:3], values[3:], strict=True)), "--volume")
    return tuple((float(lo), float(hi)) for lo, hi in bounds)


def _sources(args):
    """The cameras and, per camera, where its image comes from: (cameras, [(camera, path or
    error, extra)], recording, frame set)."""
    from ..experiments.optical import recording_frame_set
    from ..sources.recording import read_recording

    if args.recording is None:
        if args.time is not None:
            raise ValueError("--time: only with --recording")
        if args.cameras is None:
            raise ValueError("--cameras: required (or --recording DIR --time T)")
        if not args.images:
            raise ValueError("images: expected one IR image per camera (or --recording DIR --time T)")
        cameras = load_cameras(args.cameras)
        if len(args.images) != len(cameras):
            raise ValueError(f"{args.cameras}: holds {len(cameras)} cameras, got {len(args.images)} images "
                             "(one per camera, in the file's order)")
        return cameras, [(c, p, {}) for c, p in zip(cameras, args.images, strict=True)], None, None
    if args.images:
        raise ValueError("images: give either images or --recording, not both")
    if args.time is None:
        raise ValueError("--time: required with --recording (s, on the recording's frame clock)")
    if not np.isfinite(args.time):
        raise ValueError(f"--time: expected a finite time, s on the recording's frame clock, got {args.time}")
    recording = read_recording(args.recording)
    if not recording.complete:
        print(f"vreelab: warning: {recording.warning}", file=sys.stderr)
    cameras = load_cameras(args.cameras) if args.cameras is not None else \
        [c for c in recording.cameras if c.role == "ir"]
    frame_set = recording_frame_set(recording, args.time, cameras)
    sources = []
    for camera in cameras:
        chosen = frame_set[camera.name]
        if "error" in chosen:
            sources.append((camera, None, {"error": chosen["error"]}))
        else:
            sources.append((camera, Path(chosen["path"]),
                            {"index": chosen["index"], "timestamp_s": chosen["timestamp_s"]}))
    return cameras, sources, recording, frame_set


def run(args):
    from ..experiments.optical import camera_names_in_path, match_points, recording_truth
    from ..optical import (
        TrackerParameters,
        adaptive_threshold,
        detect_all,
        locate_frame_set,
        resolved_gates,
    )
    from ..sources import Frame

    for name in ("epipolar_tolerance", "max_reprojection_error"):
        value = getattr(args, name)
        if value is not None and (not np.isfinite(value) or value <= 0):
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive number of px, got {value}")
    volume = None if args.volume is None else _volume(args.volume)
    cameras, sources, recording, frame_set = _sources(args)
    cameras_file = args.cameras if args.cameras is not None else args.recording / "cameras.json"
    missing_pose = [c.name for c in cameras if not c.has_pose]
    if missing_pose:
        raise ValueError(f"{cameras_file}: cameras {missing_pose} have no R, t (calibrate extrinsics first)")
    correspondence = CorrespondenceParameters(epipolar_tolerance_px=args.epipolar_tolerance,
                                              max_reprojection_error_px=args.max_reprojection_error,
                                              volume_mm=volume)
    params = TrackerParameters(
        blob_options={} if args.threshold is None else {"threshold_dn": args.threshold},
        correspondence=correspondence)
    names = [c.name for c in cameras]
    blobs, failures, warnings, per_camera = {}, [], [], {}
    for index, (camera, path, extra) in enumerate(sources):
        entry = {"image": None if path is None else str(path), **extra}
        per_camera[camera.name] = entry
        if path is None:
            failures.append(extra["error"])
            continue
        if args.recording is None:
            named = camera_names_in_path(path, names)
            if named and camera.name not in named:
                message = (f"{path}: the path names camera {', '.join(map(repr, named))}, but it is "
                           f"image {index + 1}, for camera {camera.name!r} (images go in the camera "
                           f"file's order)")
                warnings.append(message)
                entry["warning"] = message
                print(f"vreelab: warning: {message}", file=sys.stderr)
        try:
            image = read_gray(path)
            if (image.shape[1], image.shape[0]) != camera.image_size:
                raise ValueError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, camera "
                                 f"{camera.name!r} is {camera.image_size[0]}x{camera.image_size[1]}")
            mask = mask_for_camera(camera, cameras_file)
            blobs.update(detect_all({camera.name: Frame(camera.name, index, 0.0, image)},
                                    {camera.name: mask}, params))
        except ValueError as exc:
            # This camera contributes nothing; the others still locate.
            failures.append(str(exc))
            entry.pop("blobs", None)
            entry["error"] = str(exc)
            continue
        entry["blobs"] = blobs[camera.name].xy.tolist()
        if args.threshold is None:
            threshold, min_peak = adaptive_threshold(image, mask)
            entry.update({"threshold_dn": threshold, "min_peak_dn": min_peak})
        else:
            entry["threshold_dn"] = float(args.threshold)
    result = locate_frame_set(cameras, None, None, params, blobs=blobs)
    epipolar, reprojection, used_volume = resolved_gates(cameras, correspondence)
    records = result.to_records()
    summary = {"points": records, "cameras": per_camera, "warnings": warnings,
               "volume_mm": [list(p) for p in used_volume],
               "max_reprojection_error_px": dict(zip(names, reprojection.tolist(), strict=True)),
               "epipolar_tolerance_px": {f"{a}/{b}": float(epipolar[i, j]) for i, a in enumerate(names)
                                         for j, b in enumerate(names) if i < j}}
    truth = None if recording is None else recording_truth(recording, frame_set, args.time)
    if recording is not None:
        summary["recording"] = {"folder": str(args.recording), "time_s": float(args.time),
                                "truth": truth is not None, "complete": recording.complete}
    if truth is not None:
        positions, marker_names, moment, spread = truth
        match = match_points(result.points, positions, marker_names)
        for record, error, limb in zip(records, match["error_mm"], match["limb"], strict=True):
            record.update({"error_mm": float(error), "limb": limb})
        summary["recording"].update({"truth_time_s": moment, "frames_spread_s": spread,
                                     "markers_found": int(match["found"].sum()),
                                     "markers": len(marker_names)})
    lines = [f"{len(result)} marker(s) located"]
    for point in records:
        x, y, z = point["xyz"]
        errors = ", ".join(f"{e:.2f}" for e in point["reprojection_error_px"])
        line = (f"  ({x:.1f}, {y:.1f}, {z:.1f}) mm from {', '.join(point['cameras'])}; "
                f"reprojection {errors} px")
        if "limb" in point:
            line += f"; {point['limb']}, {point['error_mm']:.1f} mm from the truth"
        lines.append(line)
    if failures:
        raise CommandError("; ".join(failures), result=summary)
    return summary, "\n".join(lines)
