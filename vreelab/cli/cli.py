"""`python -m vreelab ...`: the toolkit's command line.

Every command prints a readable summary, or with ``--json`` one JSON object on
stdout (logs and warnings go to stderr). Bad input gives one line on stderr
naming the file or field and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from .. import calibration, datasets
from ..camera import Camera, load_cameras, save_cameras
from ..optical import CorrespondenceParameters
from ..sim.scenes import SCENES
from ..sources.images import expand_image_paths, read_gray

EXIT_BAD_INPUT = 2
#: A bug in the toolkit (reported in one line; ``VREELAB_DEBUG=1`` shows the traceback).
EXIT_INTERNAL = 3
#: Longest duration a command accepts, s (a year; beyond, the clocks' sleep overflows).
MAX_SECONDS = 3.2e7


class CommandError(Exception):
    """A failure to report as one line and a non-zero exit code."""

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT, result: dict | None = None):
        super().__init__(message)
        self.code = code
        self.result = result


def main(argv=None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        result, text = args.run(args)
    except CommandError as exc:
        if exc.result is not None and args.json:
            _print_json(exc.result)
        print(f"vreelab: error: {exc}", file=sys.stderr)
        return exc.code
    except (ValueError, OSError) as exc:
        print(f"vreelab: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print("vreelab: error: not enough memory for this input", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # a bug: one line, and the traceback only when asked for
        if os.environ.get("VREELAB_DEBUG"):
            raise
        print(f"vreelab: internal error: {type(exc).__name__}: {exc} (set VREELAB_DEBUG=1 for the "
              f"traceback)", file=sys.stderr)
        return EXIT_INTERNAL
    if args.json:
        _print_json(result)
    else:
        print(text)
    return 0


def _print_json(result: dict) -> None:
    """One strict JSON object: non-finite numbers (no JSON value) become null."""
    print(json.dumps(_finite(result), default=_json_default, allow_nan=False))


def _finite(value):
    if isinstance(value, dict):
        return {key: _finite(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m vreelab",
        description="vreelab: hybrid optical + inertial motion capture for a VR climbing wall.",
    )
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    demo = commands.add_parser(
        "demo",
        help="the main job on the embedded data: calibration of the real stereo set, then optical "
             "tracking of the simulated climber",
    )
    demo.add_argument("--out", type=Path, default=Path("vreelab-demo"),
                      help="folder for the camera file and the pictures (default: ./vreelab-demo)")
    demo.add_argument("--seconds", type=_positive_seconds, default=3.0,
                      help="seconds of the simulated climber to track (default 3)")
    demo.add_argument("--seed", type=int, default=1, help="seed of the simulated session")
    _add_json(demo)
    demo.set_defaults(run=_run_demo)

    sim = commands.add_parser("sim", help="record a scene of the simulated climbing wall")
    sim.add_argument("scene", choices=SCENES, help="the experiment scene")
    sim.add_argument("--seconds", type=_positive_seconds, default=2.0,
                     help="duration (board scenes: one pose per second); default 2")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", type=Path, required=True, help="recording folder to write")
    sim.add_argument("--synchronised", action="store_true",
                     help="ideal cameras: no phase offsets, jitter, clock offsets or drops")
    sim.add_argument("--cameras-on-host", type=int, default=2,
                     help="webcams per USB host; from 3 on the frame rate fluctuates (thesis Ch. 7)")
    _add_json(sim)
    sim.set_defaults(run=_run_sim)

    locate = commands.add_parser(
        "locate", help="3-D marker positions from one image per camera (blobs, correspondence, "
                       "triangulation)")
    locate.add_argument("--cameras", type=Path, required=True, help="camera file (with poses)")
    locate.add_argument("images", nargs="+", type=Path,
                        help="one IR image per camera, in the camera file's order")
    locate.add_argument("--threshold", type=float, default=None,
                        help="blob threshold, grey levels (default: the blob detector's)")
    defaults_c = CorrespondenceParameters()
    locate.add_argument("--epipolar-tolerance", type=float, default=defaults_c.epipolar_tolerance_px,
                        help="largest epipolar distance of a pair, px (default %(default)s)")
    locate.add_argument("--max-reprojection-error", type=float,
                        default=defaults_c.max_reprojection_error_px,
                        help="largest reprojection error of a used view, px (default %(default)s; "
                             "raise it for cameras calibrated to about a pixel)")
    _add_json(locate)
    locate.set_defaults(run=_run_locate)

    receive = commands.add_parser(
        "receive", help="the game-engine stand-in: receive every stream on ports 2000-2014 and count "
                        "loss, reordering, malformed datagrams, rate and latency")
    receive.add_argument("--bind", default="127.0.0.1",
                         help="address to listen on (default 127.0.0.1: this host only; 0.0.0.0: all)")
    receive.add_argument("--seconds", type=_positive_seconds, default=10.0, help="how long (default 10)")
    receive.add_argument("--ports", type=_port_range, default=None,
                         help="the protocol's ports to listen for, e.g. 2005-2008 (default 2000-2014)")
    receive.add_argument("--base-port", type=int, default=2000,
                         help="bind port 2000's stream here and the others at the same offsets")
    receive.add_argument("--allow", nargs="+", default=None, metavar="ADDRESS",
                         help="accept datagrams only from these sender addresses")
    _add_json(receive)
    receive.set_defaults(run=_run_receive)
    handpose = commands.add_parser(
        "handpose", help="opening width of the hand in a window of an RGB image (thesis 5.2.2)")
    handpose.add_argument("image", type=Path, help="RGB image file")
    handpose.add_argument("--box", type=_box, default=None,
                          help="the window xmin,ymin,xmax,ymax in px (default: the whole image); "
                               "the hand is looked for nearest its centre")
    handpose.add_argument("--fixed-thresholds", action="store_true",
                          help="the fixed YCbCr thresholds instead of the skin colour learned from "
                               "the window's centre")
    _add_json(handpose)
    handpose.set_defaults(run=_run_handpose)

    calibrate = commands.add_parser("calibrate", help="camera calibration").add_subparsers(
        title="calibrations", metavar="KIND"
    )

    intrinsics = calibrate.add_parser("intrinsics", help="Zhang calibration of one camera")
    intrinsics.add_argument("images", nargs="+", type=Path, help="checkerboard images or folders")
    _add_board_options(intrinsics)
    intrinsics.add_argument("--name", default="camera", help="camera name in the file")
    intrinsics.add_argument("--rig", default="", help="rig name in the file")
    intrinsics.add_argument("--role", default="ir", choices=("ir", "rgb"))
    intrinsics.add_argument("--out", type=Path, required=True, help="camera file to write")
    _add_json(intrinsics)
    intrinsics.set_defaults(run=_run_intrinsics)

    stereo = calibrate.add_parser("stereo", help="intrinsics of two cameras and their relative pose")
    stereo.add_argument("--left", nargs="+", type=Path, required=True, help="left images or folder")
    stereo.add_argument("--right", nargs="+", type=Path, required=True,
                        help="right images or folder, paired with --left in order")
    _add_board_options(stereo)
    stereo.add_argument("--names", default="left,right", help="camera names (default left,right)")
    stereo.add_argument("--rig", default="", help="rig name in the file")
    stereo.add_argument("--out", type=Path, required=True, help="camera file to write")
    _add_json(stereo)
    stereo.set_defaults(run=_run_stereo)

    extrinsics = calibrate.add_parser(
        "extrinsics", help="world pose of each camera from one view of the wall's ChArUco board"
    )
    extrinsics.add_argument("--cameras", type=Path, required=True, help="camera file")
    extrinsics.add_argument("images", nargs="+", type=Path,
                            help="one image of the wall board per camera, in the file's order")
    defaults = calibration.WallBoard()
    extrinsics.add_argument("--board", default=f"{defaults.squares_x}x{defaults.squares_y}",
                            help="squares across x down (default %(default)s)")
    extrinsics.add_argument("--square-mm", type=float, default=defaults.square_mm)
    extrinsics.add_argument("--marker-mm", type=float, default=defaults.marker_mm)
    extrinsics.add_argument("--dictionary", default=defaults.dictionary)
    extrinsics.add_argument("--out", type=Path, help="camera file to write (default: update --cameras)")
    _add_json(extrinsics)
    extrinsics.set_defaults(run=_run_extrinsics)

    orient = commands.add_parser(
        "orient", help="orientation (sensor to ENU quaternions) from a raw IMU file (thesis 5.2.3)")
    orient.add_argument("input", type=Path, help="IMU file: npz with gyr, acc, mag (and t) or the raw CSV "
                                                  "t,ax,ay,az,gx,gy,gz,mx,my,mz")
    orient.add_argument("--rate", type=_positive_rate, required=True,
                        help="sample rate, Hz (the step for files without times, and the first step)")
    orient.add_argument("--out", type=Path, required=True, help="npy file for the (N, 4) quaternions w x y z")
    orient.add_argument("--filter", choices=("ours", "mahony"), default="ours",
                        help="our filter (default) or the thesis' Mahony filter")
    orient.add_argument("--calibration", type=Path, help="magnetometer calibration (MAG.json) to apply")
    orient.add_argument("--no-mag", action="store_true", help="leave the magnetometer out (6-D)")
    orient.add_argument("--float32", action="store_true", help="single-precision arithmetic")
    _add_json(orient)
    orient.set_defaults(run=_run_orient)

    magcal = commands.add_parser(
        "magcal", help="magnetometer hard/soft-iron calibration from raw samples (thesis 5.1.2)")
    magcal.add_argument("input", type=Path, nargs="?", default=None,
                        help="raw IMU file (CSV t,ax,...,mz or npz with mag); or --listen")
    magcal.add_argument("--listen", type=_host_port, default=None, metavar="HOST:PORT",
                        help="receive the tracker's Raw: stream (tracker ID 0, port 2000) instead")
    magcal.add_argument("--seconds", type=_positive_seconds, default=60.0,
                        help="with --listen: how long to collect (default 60; rotate the tracker "
                             "through every orientation meanwhile)")
    magcal.add_argument("--save-raw", type=Path, default=None,
                        help="with --listen: also write the received samples as a raw IMU CSV")
    magcal.add_argument("--out", type=Path, required=True, help="calibration JSON to write")
    magcal.add_argument("--header", type=Path, help="also write the calibration as a C header")
    _add_json(magcal)
    magcal.set_defaults(run=_run_magcal)
    return parser


def _positive_rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate in Hz, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive rate, got {text!r}")
    return value


def _run_orient(args):
    from ..inertial import MahonyFilter, OrientationFilter, calibration_from_json
    from ..sources.imu import read_imu_file

    data = read_imu_file(args.input)
    mag = None if args.no_mag else data["mag"]
    if args.calibration is not None and mag is not None:
        try:
            text = args.calibration.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{args.calibration}: cannot read ({exc})") from None
        except UnicodeDecodeError:
            raise ValueError(f"{args.calibration}: not a calibration file (not UTF-8 text)") from None
        mag = calibration_from_json(text, str(args.calibration)).apply(mag)
    nominal = 1.0 / args.rate
    if data["t"] is None:
        dt = np.full(len(data["gyr"]), nominal)
    else:
        dt = np.diff(data["t"], prepend=data["t"][0] - nominal)
    dtype = "float32" if args.float32 else "float64"
    filt = OrientationFilter(dtype=dtype) if args.filter == "ours" else MahonyFilter(dtype=dtype)
    q = filt.update_batch(data["gyr"], data["acc"], mag, dt)
    if not filt.used_accelerometer:
        raise CommandError(f"{args.input}: no usable accelerometer sample (finite, non-zero, in range): "
                           "the filter never started; nothing written")
    try:
        with open(args.out, "wb") as fh:  # exactly --out (np.save would append .npy to a name)
            np.save(fh, q)
    except OSError as exc:
        raise ValueError(f"{args.out}: cannot write ({exc})") from None
    skipped = getattr(filt, "skipped", {})
    result = {"samples": len(q), "filter": args.filter, "out": str(args.out), "dtype": dtype,
              "magnetometer": mag is not None, "skipped": {k: v for k, v in skipped.items() if v},
              "final_quaternion": q[-1].tolist() if len(q) else None}
    text = (f"{len(q)} samples, {args.filter} filter ({dtype}), quaternions (w x y z, sensor to ENU) in "
            f"{args.out}")
    if result["skipped"]:
        text += "; skipped: " + ", ".join(f"{k} {v}" for k, v in result["skipped"].items())
    return result, text


def _host_port(text: str) -> tuple:
    host, colon, port = text.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, e.g. 127.0.0.1:2000, got {text!r}")
    return host, int(port)


def _listen_raw(host: str, port: int, seconds: float) -> tuple:
    """Raw: samples received on ``host:port`` for ``seconds``: (N, 10) t, acc, gyr, mag and the summary."""
    import threading
    import time

    from ..net import Receiver

    rows, lock = [], threading.Lock()

    def collect(_port, message, _arrival_us):
        with lock:
            rows.append((message.t_us * 1e-6, *message.acc, *message.gyr, *message.mag))

    receiver = Receiver(bind=host, ports=[2000], base_port=port, on_message=collect)
    if receiver.errors:
        receiver.close()
        raise CommandError("; ".join(receiver.errors.values()))
    with receiver:
        time.sleep(seconds)
    with lock:
        table = np.array(rows, float).reshape(-1, 10)
    return table[np.argsort(table[:, 0], kind="stable")], receiver.summary()["ports"][str(port)]


def _run_magcal(args):
    from ..inertial import fit_magnetometer
    from ..sources.imu import read_imu_file

    if (args.input is None) == (args.listen is None):
        raise CommandError("magcal: give either a raw IMU file or --listen HOST:PORT")
    stream = None
    if args.listen is not None:
        table, stream = _listen_raw(*args.listen, args.seconds)
        source = f"{args.listen[0]}:{args.listen[1]}"
        if args.save_raw is not None:
            try:
                np.savetxt(args.save_raw, table, delimiter=",", header="t,ax,ay,az,gx,gy,gz,mx,my,mz",
                           comments="", fmt="%.9g")
            except OSError as exc:
                raise ValueError(f"{args.save_raw}: cannot write the raw samples ({exc})") from None
        if len(table) == 0:
            raise CommandError(f"{source}: no Raw: message received in {args.seconds:g} s",
                               result={"accepted": False, "stream": stream})
        mag = table[:, 7:10]
    else:
        source = str(args.input)
        mag = read_imu_file(args.input)["mag"]
    fit = fit_magnetometer(mag)
    result = {"accepted": fit.accepted, "refused": fit.refused, "samples": len(mag), **fit.quality}
    if stream is not None:
        result["stream"] = stream
    if fit.calibration is not None:
        result.update(fit.calibration.to_dict())
    if not fit.accepted:
        raise CommandError(f"{source}: calibration refused: {fit.refused}", result=result)
    outputs = [(args.out, fit.calibration.to_json() + "\n")]
    if args.header is not None:
        outputs.insert(0, (args.header, fit.calibration.c_header()))
    _write_all(outputs)
    q = fit.quality
    text = (f"hard iron {np.round(fit.calibration.hard_iron, 2).tolist()} uT, field "
            f"{fit.calibration.field_ut:.1f} uT; gaps {q['gaps_percent']:.0f} %, variance "
            f"{q['variance_percent']:.2f} %, wobble {q['wobble_percent']:.2f} %, fit error "
            f"{q['fit_error_percent']:.2f} %; written to {args.out}")
    return result, text


def _write_all(outputs) -> None:
    """Write (path, text) pairs all or none: each to a temporary file in its folder, then renamed
    in order (the last, the calibration itself, only once the others are in place)."""
    import os
    import tempfile

    temporary = []
    try:
        for path, text in outputs:
            try:
                path = Path(path)
                handle = tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.",
                                                     suffix=".tmp", delete=False, encoding="utf-8")
                with handle:
                    temporary.append(handle.name)
                    handle.write(text)
            except OSError as exc:
                raise ValueError(f"{path}: cannot write ({exc})") from None
        for (path, _), name in zip(outputs, list(temporary), strict=True):
            try:
                os.replace(name, path)
            except OSError as exc:
                raise ValueError(f"{path}: cannot write ({exc})") from None
            temporary.remove(name)
    finally:
        for name in temporary:
            try:
                os.remove(name)
            except OSError:
                pass


def _add_json(parser):
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _add_board_options(parser):
    parser.add_argument("--pattern", default="9x6", help="inner corners, COLUMNSxROWS (default 9x6)")
    parser.add_argument("--square-mm", type=float, default=25.0, help="square size, mm (default 25)")
    parser.add_argument("--max-view-error", type=_threshold, default=calibration.THESIS_MAX_VIEW_ERROR_PX,
                        help="drop views whose mean error exceeds this many px and calibrate "
                             "again (thesis 5.1.1; default 1); 0 or none keeps every view")
    parser.add_argument("--subpix-window", type=_subpix_window,
                        default=calibration.OPENCV_SUBPIX_WINDOW,
                        help="half size of the corner refinement window in px, or auto "
                             "(default 11, OpenCV's)")


def _threshold(text: str) -> float | None:
    if text.lower() in ("none", "0", "off"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of pixels or none, got {text!r}") from None
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text!r}")
    return value or None


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not np.isfinite(value) or value <= 0 or value > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"expected a positive duration up to {MAX_SECONDS:g} s, "
                                         f"got {text!r}")
    return value


def _port_range(text: str) -> tuple:
    first, _, last = text.partition("-")
    try:
        ports = tuple(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port or a range such as 2005-2008, "
                                         f"got {text!r}") from None
    if not ports:
        raise argparse.ArgumentTypeError(f"empty port range {text!r}")
    return ports
_MAX_BOX_PX = 4096  # largest side of a handpose window


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected xmin,ymin,xmax,ymax in px, got {text!r}")
    xmin, ymin, xmax, ymax = (round(v) for v in values)
    if xmax <= xmin or ymax <= ymin:
        raise argparse.ArgumentTypeError(f"expected xmin < xmax and ymin < ymax, got {text!r}")
    return xmin, ymin, xmax, ymax


def _subpix_window(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number or auto, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


# --- commands --------------------------------------------------------------------


def _load_views(items, board, subpix_window):
    paths = expand_image_paths(items)
    images = [read_gray(p) for p in paths]
    sizes = {(im.shape[1], im.shape[0]) for im in images}
    if len(sizes) > 1:
        first = (images[0].shape[1], images[0].shape[0])
        odd = next(p for p, im in zip(paths, images, strict=True)
                   if (im.shape[1], im.shape[0]) != first)
        raise ValueError(f"{odd}: image size differs from {paths[0]} ({first[0]}x{first[1]})")
    views = calibration.detect_checkerboard_views(images, board, [p.name for p in paths],
                                                  subpix_window)
    return views, sizes.pop()


def _report_not_found(result):
    for name in result.not_found:
        print(f"vreelab: warning: board not found in {name}", file=sys.stderr)


def _run_intrinsics(args):
    board = calibration.Checkerboard.from_pattern(args.pattern, args.square_mm)
    views, size = _load_views(args.images, board, args.subpix_window)
    result = calibration.calibrate_intrinsics(views, size, max_view_error=args.max_view_error,
                                              name=args.name, rig=args.rig, role=args.role)
    _report_not_found(result)
    save_cameras(args.out, [result.camera])
    summary = result.summary() | {"out": str(args.out)}
    return summary, _intrinsics_text(result) + f"\nwrote {args.out}"


def _intrinsics_text(result) -> str:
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


def _run_stereo(args):
    board = calibration.Checkerboard.from_pattern(args.pattern, args.square_mm)
    names = tuple(n.strip() for n in args.names.split(","))
    if len(names) != 2 or not all(names) or names[0] == names[1]:
        raise ValueError(f"--names: expected two different names such as left,right, got {args.names!r}")
    left, left_size = _load_views(args.left, board, args.subpix_window)
    right, right_size = _load_views(args.right, board, args.subpix_window)
    if len(left) != len(right):
        raise ValueError(f"--right: {len(right)} right images for {len(left)} left images")
    result = calibration.calibrate_stereo(left, right, left_size, right_size,
                                          max_view_error=args.max_view_error, names=names,
                                          rig=args.rig)
    _report_not_found(result.left)
    _report_not_found(result.right)
    save_cameras(args.out, result.cameras)
    text = "\n".join([
        _intrinsics_text(result.left),
        _intrinsics_text(result.right),
        f"stereo: {result.pairs} pairs, rms {result.rms:.4f} px, "
        f"baseline {result.baseline_mm:.2f} mm",
        f"wrote {args.out}",
    ])
    return result.summary() | {"out": str(args.out)}, text


def _run_extrinsics(args):
    cameras = load_cameras(args.cameras)
    if len(args.images) != len(cameras):
        raise ValueError(
            f"{args.cameras}: holds {len(cameras)} cameras, got {len(args.images)} images "
            "(one per camera, in the file's order)"
        )
    try:
        squares_x, squares_y = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board: expected SQUARESxSQUARES such as 9x7, got {args.board!r}") from None
    board = calibration.WallBoard(squares_x, squares_y, args.square_mm, args.marker_mm,
                                  args.dictionary)
    updated: list[Camera] = []
    per_camera, failures = {}, []
    for camera, path in zip(cameras, args.images, strict=True):
        try:
            image = read_gray(path)
            result = calibration.calibrate_extrinsics(camera, image, board, image_name=str(path))
        except ValueError as exc:
            # The other cameras go on; this one keeps what the file had.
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


def _run_locate(args):
    from ..optical import correspond, detect_blobs, mask_for_camera

    cameras = load_cameras(args.cameras)
    if len(args.images) != len(cameras):
        raise ValueError(f"{args.cameras}: holds {len(cameras)} cameras, got {len(args.images)} images "
                         "(one per camera, in the file's order)")
    missing_pose = [c.name for c in cameras if not c.has_pose]
    if missing_pose:
        raise ValueError(f"{args.cameras}: cameras {missing_pose} have no R, t (calibrate extrinsics first)")
    options = {} if args.threshold is None else {"threshold_dn": args.threshold}
    blobs, failures, per_camera = [], [], {}
    for camera, path in zip(cameras, args.images, strict=True):
        try:
            image = read_gray(path)
            if (image.shape[1], image.shape[0]) != camera.image_size:
                raise ValueError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, camera "
                                 f"{camera.name!r} is {camera.image_size[0]}x{camera.image_size[1]}")
            found = detect_blobs(image, mask=mask_for_camera(camera, args.cameras), **options)
        except ValueError as exc:
            # This camera contributes nothing; the others still locate.
            failures.append(str(exc))
            blobs.append(np.zeros((0, 2)))
            per_camera[camera.name] = {"image": str(path), "error": str(exc)}
            continue
        blobs.append(found.xy)
        per_camera[camera.name] = {"image": str(path), "blobs": found.xy.tolist()}
    for name in ("epipolar_tolerance", "max_reprojection_error"):
        value = getattr(args, name)
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive number of px, got {value}")
    params = CorrespondenceParameters(epipolar_tolerance_px=args.epipolar_tolerance,
                                      max_reprojection_error_px=args.max_reprojection_error)
    result = correspond(cameras, blobs, params)
    summary = {"points": result.to_json(), "cameras": per_camera}
    lines = [f"{len(result)} marker(s) located"]
    for point in summary["points"]:
        x, y, z = point["xyz"]
        errors = ", ".join(f"{e:.2f}" for e in point["reprojection_error_px"])
        lines.append(f"  ({x:.1f}, {y:.1f}, {z:.1f}) mm from {', '.join(point['cameras'])}; "
                     f"reprojection {errors} px")
    if failures:
        raise CommandError("; ".join(failures), result=summary)
    return summary, "\n".join(lines)


def _run_receive(args):
    import time

    from ..net import DEFAULT_PORTS, Receiver

    receiver = Receiver(bind=args.bind, ports=args.ports or DEFAULT_PORTS, allow=args.allow,
                        base_port=args.base_port)
    if not receiver.bound_ports:
        receiver.close()
        raise CommandError("; ".join(receiver.errors.values()))
    with receiver:
        try:
            time.sleep(args.seconds)
        except KeyboardInterrupt:
            pass
    result = receiver.summary()
    lines = [f"received on {args.bind} for {result['seconds']:.1f} s:",
             f"  {'port':>5s} {'stream':18s} {'received':>8s} {'lost':>6s} {'dup':>5s} {'reord':>5s} "
             f"{'malformed':>9s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s}"]
    for port, figures in result["ports"].items():
        latency = figures["latency_ms"]
        lines.append(f"  {port:>5s} {figures['stream']:18s} {figures['received']:8d} {figures['lost']:6d} "
                     f"{figures['duplicated']:5d} {figures['reordered']:5d} "
                     f"{figures['malformed']['total']:9d} {figures['rate_hz']:8.1f} "
                     f"{latency.get('p50', float('nan')):7.2f} {latency.get('p99', float('nan')):7.2f}")
    if receiver.errors:
        raise CommandError("; ".join(receiver.errors.values()) + " (the other ports were received)",
                           result=result)
    return result, "\n".join(lines)


def _run_sim(args):
    from ..sources.recording import record_simulation
    from ..sources.simulator import SimulatedWall

    if args.cameras_on_host < 1:
        raise ValueError(f"--cameras-on-host: expected at least 1, got {args.cameras_on_host}")
    wall = SimulatedWall(args.scene, seconds=args.seconds, seed=args.seed,
                         synchronised=args.synchronised, cameras_on_host=args.cameras_on_host)
    summary = record_simulation(wall, args.out)
    lines = [f"scene {args.scene}: {args.seconds:g} s, seed {args.seed}, recording in {args.out}"]
    for name, count in summary["frames"].items():
        lines.append(f"  {name}: {count} frames, {summary['dropped'][name]} dropped")
    return summary, "\n".join(lines)


def _run_demo(args):
    from .. import plots  # matplotlib only where a picture is drawn

    folder = datasets.data_path("calibration", "opencv-9x6-stereo")
    board = calibration.Checkerboard(9, 6, 25.0)
    left_paths = sorted(folder.glob("left*.jpg"))
    right_paths = sorted(folder.glob("right*.jpg"))
    left = calibration.detect_checkerboard_views([read_gray(p) for p in left_paths], board,
                                                 [p.name for p in left_paths])
    right = calibration.detect_checkerboard_views([read_gray(p) for p in right_paths], board,
                                                  [p.name for p in right_paths])
    size = read_gray(left_paths[0]).shape[::-1]
    result = calibration.calibrate_stereo(left, right, size, names=("left", "right"))
    args.out.mkdir(parents=True, exist_ok=True)
    cameras_file = args.out / "cameras.json"
    save_cameras(cameras_file, result.cameras)
    picture = args.out / "reprojection_errors.png"
    plots.save_view_error_figure(result.left, picture,
                                 threshold=calibration.THESIS_MAX_VIEW_ERROR_PX)
    tracking, track_picture, track_lines = _demo_tracking(args, plots)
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
        _intrinsics_text(result.left),
        _intrinsics_text(result.right),
        f"stereo: rms {result.rms:.4f} px, baseline {result.baseline_mm:.2f} mm",
        f"2. optical tracking of the simulated climber, {args.seconds:g} s, four unsynchronised "
        "IR cameras (asynchronous tracker)",
        *track_lines,
        f"wrote {cameras_file}, {picture} and {track_picture}",
    ])
    return summary, text


def _demo_tracking(args, plots):
    """Track the simulated climber with the asynchronous tracker; errors against the truth."""
    from ..experiments import interference_masks
    from ..metrics import error_statistics
    from ..optical import LIMBS, AsyncTracker, LimbAllocator
    from ..sources.simulator import SimulatedWall

    wall = SimulatedWall("climber", seconds=args.seconds, seed=args.seed)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    tracker = AsyncTracker(cameras, masks=interference_masks(args.seed), allocator=LimbAllocator())
    outputs = tracker.run(wall.frames())
    t = np.array([o.t for o in outputs])
    positions = np.array([o.positions for o in outputs]).reshape(-1, len(LIMBS), 3)
    flags = np.array([o.flags for o in outputs]).reshape(-1, len(LIMBS))
    truth = wall.marker_positions(t) if len(t) else np.zeros((0, len(LIMBS), 3))
    settled = t > 0.5
    streams, lines = {}, []
    for k, limb in enumerate(LIMBS):
        entry = {"rate_hz": float(np.sum(flags[:, k] == "M") / args.seconds),
                 "tracked_fraction": float(np.isfinite(positions[settled, k, 0]).mean())
                 if settled.any() else 0.0}
        try:
            error = error_statistics(positions[settled, k], truth[settled, k])
            entry["error_mm"] = {"rms": error["rms_mm"], "p95": error["p95_mm"]}
        except ValueError:
            entry["error_mm"] = None
        streams[f"pos/{limb}"] = entry
        err = entry["error_mm"]
        lines.append(f"  {limb:11s} updates {entry['rate_hz']:6.1f} Hz (one per camera frame), tracked "
                     f"{100 * entry['tracked_fraction']:5.1f} %, error "
                     + (f"rms {err['rms']:.2f} mm, p95 {err['p95']:.2f} mm" if err else "n/a"))
    picture = args.out / "tracking.png"
    plots.save_track_figure(truth, positions, LIMBS, picture)
    summary = {"seconds": args.seconds, "source": "sim", "streams": streams,
               "stages_ms": tracker.timer.summary()}
    return summary, picture, lines


def _run_handpose(args):
    from ..hand import (
        SkinThresholds,
        cut_window,
        estimate_hand_pose,
        seed_skin_model,
    )
    from ..sources.images import read_image

    image = read_image(args.image)
    if image.ndim != 3:
        raise ValueError(f"{args.image}: expected a colour image, got a grey one")
    height, width = image.shape[:2]
    box = args.box or (0, 0, width, height)
    if box[2] <= 0 or box[3] <= 0 or box[0] >= width or box[1] >= height:
        raise ValueError(f"--box: {','.join(map(str, box))} lies outside the {width}x{height} image")
    side = max(box[2] - box[0], box[3] - box[1])
    limit = min(_MAX_BOX_PX, 2 * max(width, height))
    if side > limit:
        # Checked before the window is allocated: a typo must not ask for gigabytes.
        raise ValueError(f"--box: a window side of {side} px exceeds {limit} px (at most twice the "
                         f"{width}x{height} image's larger side and {_MAX_BOX_PX} px)")
    window, valid = cut_window(image, box)
    if min(window.shape[:2]) < 16:
        raise ValueError(f"--box: the window must be at least 16 x 16 px, got "
                         f"{window.shape[1]}x{window.shape[0]}")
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
