"""``orient``: sensor-to-ENU quaternions from a raw IMU file (thesis 5.2.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._common import CommandError, add_json, positive_rate


def add_parser(subparsers) -> None:
    about = "orientation (sensor to ENU quaternions) from a raw IMU file (thesis 5.2.3)"
    parser = subparsers.add_parser("orient", help=about, description=about)
    parser.add_argument("input", type=Path, help="IMU file: npz with gyr, acc, mag (and t) or the raw CSV "
                                                 "t,ax,ay,az,gx,gy,gz,mx,my,mz")
    parser.add_argument("--rate", type=positive_rate, required=True,
                        help="sample rate, Hz (the step for files without times, and the first step)")
    parser.add_argument("--out", type=Path, required=True, help="npy file for the (N, 4) quaternions w x y z")
    parser.add_argument("--filter", choices=("complementary", "mahony"), default="complementary",
                        help="complementary: gyro-bias estimation and gated magnetometer heading; "
                             "mahony: the thesis' filter (default: %(default)s)")
    parser.add_argument("--calibration", type=Path,
                        help="magnetometer calibration (MAG.json) to apply (default: none, the raw field)")
    parser.add_argument("--no-mag", action="store_true",
                        help="leave the magnetometer out, 6-D (default: off, 9-D)")
    parser.add_argument("--float32", action="store_true",
                        help="single-precision arithmetic, as on the tracker (default: off, float64)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..inertial import ComplementaryFilter, MahonyFilter, mag_calibration_from_json
    from ..outputs import check_output, open_output
    from ..sources.imu import read_imu_file, sample_intervals

    check_output(args.out, inputs=[args.input, args.calibration], what="quaternion file")
    data = read_imu_file(args.input)
    mag = None if args.no_mag else data["mag"]
    if args.calibration is not None and mag is not None:
        try:
            text = args.calibration.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{args.calibration}: cannot read ({exc})") from None
        except UnicodeDecodeError:
            raise ValueError(f"{args.calibration}: not a calibration file (not UTF-8 text)") from None
        mag = mag_calibration_from_json(text, str(args.calibration)).apply(mag)
    dt = sample_intervals(data["t"], args.rate, len(data["gyr"]))
    dtype = "float32" if args.float32 else "float64"
    filt = ComplementaryFilter(dtype=dtype) if args.filter == "complementary" else MahonyFilter(dtype=dtype)
    q = filt.update_batch(data["gyr"], data["acc"], mag, dt)
    if not filt.used_accelerometer:
        raise CommandError(f"{args.input}: no usable accelerometer sample (finite, non-zero, in range): "
                           "the filter never started; nothing written")
    with open_output(args.out, "wb", what="quaternion file") as handle:
        np.save(handle, q)  # to exactly --out (np.save would append .npy to a file name)
    skipped = getattr(filt, "skipped", {})
    result = {"samples": len(q), "filter": args.filter, "out": str(args.out), "dtype": dtype,
              "magnetometer": mag is not None, "skipped": {k: v for k, v in skipped.items() if v},
              "final_quaternion": q[-1].tolist() if len(q) else None}
    text = (f"{len(q)} samples, {args.filter} filter ({dtype}), quaternions (w x y z, sensor to ENU) in "
            f"{args.out}")
    if result["skipped"]:
        text += "; skipped: " + ", ".join(f"{k} {v}" for k, v in result["skipped"].items())
    return result, text
