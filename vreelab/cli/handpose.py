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
                        help="the window xmin,ymin,xmax,ymax in px, centred on the hand (e.g. 480 px "
                             "square around it); the hand is looked for nearest its centre (default: "
                             "the image is searched for the most hand-like window)")
    parser.add_argument("--backend", choices=("colour", "learned"), default="colour",
                        help="colour: the thesis' skin-colour pipeline (default); learned: a "
                             "hand-landmark network on the window (the optional extra, "
                             "pip install -e .[learned])")
    parser.add_argument("--fixed-thresholds", action="store_true",
                        help="colour backend: the fixed YCbCr thresholds instead of the skin colour "
                             "learned from the window's centre (default: off, learned)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..hand import HandPose, cut_window, search_hand_window
    from ..sources.images import read_image

    image = read_image(args.image)
    if image.ndim != 3:
        raise ValueError(f"{args.image}: expected a colour image, got a grey one")
    if args.fixed_thresholds and args.backend != "colour":
        raise ValueError("--fixed-thresholds: only with --backend colour")
    estimate = _estimator(args)
    height, width = image.shape[:2]
    if args.box is None:
        # The network's hand-presence gate finds the hand a user means (11 of the 12 shipped photos'
        # windows land on the labelled hand); skin colour alone does not (a face or a wall looks as
        # confident: 5 of 12), so without the extra the box must be given.
        from ..hand import LEARNED_EXTRA, learned_available

        if not learned_available():
            raise ValueError(f"{args.image}: without --box the hand is found by the learned backend's "
                             f"network, which is not installed ({LEARNED_EXTRA}); give the window "
                             f"around the hand with --box xmin,ymin,xmax,ymax (px, e.g. a 480 px "
                             f"square centred on it)")
        finder = estimate if args.backend == "learned" else _estimator(args, "learned")
        box, _ = search_hand_window(image, finder)
        if box is None:
            result = {**HandPose(False).to_dict(), "box": None, "window": "searched", "backend": args.backend}
            return result, ("no hand in the image; give the window around it with --box "
                            "xmin,ymin,xmax,ymax (px, e.g. a 480 px square centred on the hand)")
        window, valid = cut_window(image, box)
        pose = estimate(window, valid)
        searched = True
    else:
        box, searched = args.box, False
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
        pose = estimate(window, valid)
    result = pose.to_dict()
    offset = np.array(box[:2], float)
    if pose.found:
        result["palm_center"] = (pose.palm_center + offset).tolist()
    result["fingertips"] = (pose.fingertips + offset).tolist()
    result["box"] = list(box)
    result["window"] = "searched" if searched else "given"
    result["backend"] = args.backend
    where = f"window {tuple(box)} ({'searched' if searched else 'given'}), {args.backend} backend"
    if pose.found:
        text = (f"hand: opening width {pose.opening_width_px:.1f} px, openness {pose.openness:.2f}, "
                f"palm radius {pose.palm_radius_px:.1f} px at ({result['palm_center'][0]:.0f}, "
                f"{result['palm_center'][1]:.0f}), {len(pose.fingertips)} fingertip(s), "
                f"confidence {pose.confidence:.2f}; {where}")
    else:
        text = f"no hand in the window; {where}"
    return result, text


def _estimator(args, backend=None):
    """``estimate(window, valid)`` of the chosen backend (or of ``backend``)."""
    from ..hand import estimate_window_pose

    if (backend or args.backend) == "learned":
        from ..hand import LearnedHandPose

        try:
            network = LearnedHandPose()
        except ImportError as exc:
            raise ValueError(f"--backend learned: {exc}") from None
        return lambda window, valid: network.estimate(window, valid=valid)
    return lambda window, valid: estimate_window_pose(window, valid, fixed_thresholds=args.fixed_thresholds)
