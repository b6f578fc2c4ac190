"""``handpose``: the hand's opening width in a window of an RGB image (thesis 5.2.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._common import add_json, box

#: Largest side of a window, px: a typo in --box must not ask for gigabytes.
MAX_BOX_PX = 4096


def add_parser(subparsers) -> None:
    about = "opening width of the hand in a window of an RGB image (thesis 5.2.2)"
    parser = subparsers.add_parser("handpose", help=about, description=about)
    parser.add_argument("image", type=Path, help="RGB image file")
    parser.add_argument("--box", type=box, default=None,
                        help="the window xmin,ymin,xmax,ymax in px (default: the whole image); "
                             "the hand is looked for nearest its centre")
    parser.add_argument("--fixed-thresholds", action="store_true",
                        help="the fixed YCbCr thresholds instead of the skin colour learned from "
                             "the window's centre (default: off, learned)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..hand import SkinThresholds, cut_window, estimate_hand_pose, seed_skin_model
    from ..sources.images import read_image

    image = read_image(args.image)
    if image.ndim != 3:
        raise ValueError(f"{args.image}: expected a colour image, got a grey one")
    height, width = image.shape[:2]
    box = args.box or (0, 0, width, height)
    side = max(box[2] - box[0], box[3] - box[1])
    limit = min(MAX_BOX_PX, 2 * max(width, height))
    if side > limit:
        # Checked before the window is allocated (cut_window would allocate it).
        raise ValueError(f"--box: a window side of {side} px exceeds {limit} px (at most twice the "
                         f"{width}x{height} image's larger side and {MAX_BOX_PX} px)")
    try:
        window, valid = cut_window(image, box)
    except ValueError as exc:  # the hand package names the box or the window; here it is the option
        message = str(exc)
        raise ValueError(f"--{message}" if message.startswith("box:") else f"--box: {message}") from None
    if args.fixed_thresholds:
        skin = SkinThresholds()
    else:
        try:
            skin = seed_skin_model(window, prior=SkinThresholds())
        except ValueError:
            skin = SkinThresholds()  # the window's centre is black: nothing to learn from
    pose = estimate_hand_pose(window, skin, valid=valid)
    result = pose.to_dict()
    offset = np.array(box[:2], float)
    if pose.found:
        result["palm_center"] = (pose.palm_center + offset).tolist()
    result["fingertips"] = (pose.fingertips + offset).tolist()
    result["box"] = list(box)
    if pose.found:
        text = (f"hand: opening width {pose.opening_width_px:.1f} px, openness {pose.openness:.2f}, "
                f"palm radius {pose.palm_radius_px:.1f} px at ({result['palm_center'][0]:.0f}, "
                f"{result['palm_center'][1]:.0f}), {len(pose.fingertips)} fingertip(s), "
                f"confidence {pose.confidence:.2f}")
    else:
        text = "no hand in the window"
    return result, text
