"""``magcal``: magnetometer hard/soft-iron calibration from raw samples (thesis 5.1.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..net import STREAM_PORTS, collect_raw
from ._common import EXIT_STOPPED, CommandError, add_json, host_port, positive_seconds
from ._progress import Progress, wait_with_progress


def add_parser(subparsers) -> None:
    about = "magnetometer hard/soft-iron calibration from raw samples (thesis 5.1.2)"
    parser = subparsers.add_parser("magcal", help=about, description=about)
    parser.add_argument("input", type=Path, nargs="?", default=None,
                        help="raw IMU file (CSV t,ax,...,mz or npz with mag); default: none, give --listen")
    parser.add_argument("--listen", type=host_port, default=None, metavar="HOST:PORT",
                        help=f"receive the tracker's Raw: stream (tracker ID 0, port "
                             f"{STREAM_PORTS['raw']}) instead of reading a file (default: off)")
    parser.add_argument("--seconds", type=positive_seconds, default=60.0,
                        help="with --listen: how long to collect, s (default: %(default)s; rotate the "
                             "tracker through every orientation meanwhile)")
    parser.add_argument("--save-raw", type=Path, default=None,
                        help="with --listen: also write the received samples as a raw IMU CSV "
                             "(default: not written)")
    parser.add_argument("--out", type=Path, required=True, help="calibration JSON to write")
    parser.add_argument("--header", type=Path,
                        help="also write the calibration as a C header for the firmware (default: none)")
    add_json(parser)
    parser.set_defaults(run=run)


def run(args):
    from ..inertial import fit_magnetometer
    from ..net import CollectionStopped
    from ..outputs import check_outputs, write_files
    from ..sources.imu import read_imu_file, write_imu_csv

    if (args.input is None) == (args.listen is None):
        raise CommandError("magcal: give either a raw IMU file or --listen HOST:PORT")
    if args.save_raw is not None and args.listen is None:
        raise CommandError("--save-raw: only with --listen (the samples received)")
    outputs = [p for p in (args.save_raw, args.header, args.out) if p is not None]
    # Every output is checked before the listening starts: a bad path must not cost the samples.
    check_outputs(outputs, inputs=[args.input], what="output")
    stream = None
    if args.listen is not None:
        source = f"{args.listen[0]}:{args.listen[1]}"
        try:
            with Progress("magcal: listening", "s") as progress:
                table, stream = collect_raw(*args.listen, args.seconds,
                                            wait=lambda seconds: wait_with_progress(seconds, progress))
        except CollectionStopped as stopped:
            # Ctrl-C: keep what was received; the fit is left to a later run on the saved samples.
            kept = _save_raw(args, stopped.table, write_imu_csv)
            raise CommandError(f"{source}: listening stopped after {stopped.seconds:.1f} s with "
                               f"{len(stopped.table)} samples; {kept}; no calibration written",
                               code=EXIT_STOPPED,
                               result={"accepted": False, "stopped": True, "samples": len(stopped.table),
                                       "stream": stopped.stream}) from None
        _save_raw(args, table, write_imu_csv)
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
    files = [(args.out, fit.calibration.to_json() + "\n")]
    if args.header is not None:
        files.insert(0, (args.header, fit.calibration.c_header()))
    write_files(files, inputs=[args.input])
    q = fit.quality
    text = (f"hard iron {np.round(fit.calibration.hard_iron, 2).tolist()} uT, field "
            f"{fit.calibration.field_ut:.1f} uT; gaps {q['gaps_percent']:.0f} %, variance "
            f"{q['variance_percent']:.2f} %, wobble {q['wobble_percent']:.2f} %, fit error "
            f"{q['fit_error_percent']:.2f} %; written to {args.out}")
    return result, text


def _save_raw(args, table, write_imu_csv) -> str:
    """Write the received samples to ``--save-raw`` (if given); says what was kept."""
    if args.save_raw is None:
        return "the samples were not saved (no --save-raw)"
    if len(table) == 0:
        return f"nothing to write to {args.save_raw}"
    write_imu_csv(args.save_raw, table[:, 0], table[:, 1:4], table[:, 4:7], table[:, 7:10])
    return f"samples written to {args.save_raw} (magcal {args.save_raw} --out FILE fits them)"
