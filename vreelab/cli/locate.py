"""``locate``: 3-D marker positions from one IR image per camera (thesis 4.3.3, 5.2.1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..camera import load_cameras, mask_for_camera
from ..optical import CorrespondenceParameters
from ..sources.images import read_gray
from ._common import CommandError, add_json


def add_parser(subparsers) -> None:
    about = "3-D marker positions from one image per camera (blobs, correspondence, triangulation)"
    parser = subparsers.add_parser("locate", help=about, description=about)
    parser.add_argument("--cameras", type=Path, required=True, help="camera file (with poses)")
    parser.add_argument("images", nargs="+", type=Path,
                        help="one IR image per camera, in the camera file's order")
    parser.add_argument("--threshold", type=float, default=None,
                        help="blob threshold, grey levels (default: the blob detector's)")
    defaults = CorrespondenceParameters()
    parser.add_argument("--epipolar-tolerance", type=float, default=defaults.epipolar_tolerance_px,
                        help="largest epipolar distance of a pair, px (default: %(default)s)")
    parser.add_argument("--max-reprojection-error", type=float,
                        default=defaults.max_reprojection_error_px,
                        help="largest reprojection error of a used view, px (default: %(default)s; "
                             "raise it for cameras calibrated to about a pixel)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..optical import TrackerParameters, detect_all, locate_frame_set
    from ..sources import Frame

    cameras = load_cameras(args.cameras)
    if len(args.images) != len(cameras):
        raise ValueError(f"{args.cameras}: holds {len(cameras)} cameras, got {len(args.images)} images "
                         "(one per camera, in the file's order)")
    missing_pose = [c.name for c in cameras if not c.has_pose]
    if missing_pose:
        raise ValueError(f"{args.cameras}: cameras {missing_pose} have no R, t (calibrate extrinsics first)")
    for name in ("epipolar_tolerance", "max_reprojection_error"):
        value = getattr(args, name)
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive number of px, got {value}")
    params = TrackerParameters(
        blob_options={} if args.threshold is None else {"threshold_dn": args.threshold},
        correspondence=CorrespondenceParameters(epipolar_tolerance_px=args.epipolar_tolerance,
                                                max_reprojection_error_px=args.max_reprojection_error))
    blobs, failures, per_camera = {}, [], {}
    for index, (camera, path) in enumerate(zip(cameras, args.images, strict=True)):
        try:
            image = read_gray(path)
            if (image.shape[1], image.shape[0]) != camera.image_size:
                raise ValueError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, camera "
                                 f"{camera.name!r} is {camera.image_size[0]}x{camera.image_size[1]}")
            frame = Frame(camera.name, index, 0.0, image)
            mask = mask_for_camera(camera, args.cameras)
            blobs.update(detect_all({camera.name: frame}, {camera.name: mask}, params))
        except ValueError as exc:
            # This camera contributes nothing; the others still locate.
            failures.append(str(exc))
            per_camera[camera.name] = {"image": str(path), "error": str(exc)}
            continue
        per_camera[camera.name] = {"image": str(path), "blobs": blobs[camera.name].xy.tolist()}
    result = locate_frame_set(cameras, None, None, params, blobs=blobs)
    summary = {"points": result.to_records(), "cameras": per_camera}
    lines = [f"{len(result)} marker(s) located"]
    for point in summary["points"]:
        x, y, z = point["xyz"]
        errors = ", ".join(f"{e:.2f}" for e in point["reprojection_error_px"])
        lines.append(f"  ({x:.1f}, {y:.1f}, {z:.1f}) mm from {', '.join(point['cameras'])}; "
                     f"reprojection {errors} px")
    if failures:
        raise CommandError("; ".join(failures), result=summary)
    return summary, "\n".join(lines)
