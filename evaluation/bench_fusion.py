"""Benchmark of the fusion (beyond the thesis): its cost per IMU sample and its load on the live loop.

Two sections, each side by side in one run:

* ``filter``: on the same samples (one simulated climber tracker at 200 Hz, its marker's
  positions at 60 Hz, as the optical stream's measured outputs), IMU samples per second of
  :class:`vreelab.fusion.FusionFilter` (``predict`` and ``pose`` per sample, the live stage's
  path) with the fixes on time and with the fixes 60 ms late (each late fix rolls the filter
  back and applies the samples since again: the live loop's case, the optical tracker waiting for
  later frames), and with the blobs instead of the fixes, 60 ms late (the stage's ``observations``:
  every IR camera's pixel of the marker at 30 Hz where it projects into the image, occlusion left
  out, so an upper bound of their number), one at a time and applied together once per frame
  period (the stage's ``CORRECT_PERIOD_S``: one roll-back each), beside the tracker's own filter per sample
  (:meth:`vreelab.inertial.ComplementaryFilter.update`, the orientation stage's work). Prints the
  ratio to the complementary filter and the share of one core four trackers at 200 Hz take.
* ``loop``: the live loop in real time (:func:`vreelab.live.track`) on one simulated climb
  rendered ahead, with and without the fusion stage, one after the other: the share of frames
  handled in real time, frames dropped as stale, the optical stream's and the fused stream's
  latency (p50, p99, capture or sample to datagram), and the fusion stage's time per call.

Usage: ``python evaluation/bench_fusion.py [--quick] [--seconds S] [--loop-seconds S] [--section NAME ...]``;
``--quick`` (or ``VREELAB_QUICK=1``) runs short scenes.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from vreelab.conventions import LIMBS as LIMB_NAMES
from vreelab.experiments.script import ScriptParser

RATE_HZ = 200.0  # the fused stream's rate in the simulator's setting (the issue's >= 200 Hz)
CAMERA_HZ = 60.0  # the optical stream's outputs (thesis 6.3.1)
LATE_S = 0.06  # about the optical stream's delay in the live loop (two frames)
TRACKERS = 4


def _scene(seconds: float, seed: int):
    """One tracker of the simulated climber: its IMU recording, lever arm, and the marker's fixes."""
    from vreelab.sources import SimulatedClimb

    climb = SimulatedClimb(seconds=seconds, seed=seed, imu_rate_hz=RATE_HZ, still_s=0.0)
    recording = climb.imu_recordings[2]  # the right hand: it reaches
    tf = np.arange(0.05, seconds - 0.05, 1.0 / CAMERA_HZ)
    rng = np.random.default_rng(seed)
    fixes = climb.marker_positions(tf)[:, 2] + rng.normal(0.0, 0.8, (len(tf), 3))
    return climb, recording, tf, fixes


def _blobs(climb, seconds: float, seed: int):
    """Every IR camera's pixel of the right hand's marker at 30 Hz (cameras out of phase), where it
    falls inside the image: [(t, camera, uv (2,))] in time order, centroid noise 0.2 px."""
    from vreelab.camera import project_points

    rng = np.random.default_rng(seed + 1)
    blobs = []
    for k, c in enumerate(climb.wall.ir_cameras):
        camera = c.camera
        t = np.arange(0.05 + k / (4 * CAMERA_HZ), seconds - 0.05, 2.0 / CAMERA_HZ)
        uv = project_points(camera, climb.marker_positions(t)[:, 2])
        w, h = camera.image_size
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) \
            & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        uv = uv + rng.normal(0.0, 0.2, uv.shape)
        blobs += [(t[i], camera, uv[i]) for i in np.flatnonzero(inside)]
    return sorted(blobs, key=lambda b: b[0])


def filter_section(seconds: float = 20.0, seed: int = 1) -> pd.DataFrame:
    """IMU samples per second of the fusion filter (fixes on time, late) and of the complementary filter."""
    from vreelab.fusion import FusionFilter
    from vreelab.inertial import ComplementaryFilter

    climb, recording, tf, fixes = _scene(seconds, seed)
    q0 = climb.orientations_world(tf[:1])[0, 2]

    blobs = _blobs(climb, seconds, seed)

    def fused(late_s, pixels=False, batch_s=None):
        """With ``batch_s`` the blobs that arrived wait, as in the live stage, until an IMU sample
        at least ``batch_s`` after the last batch applies them together (one roll-back)."""
        f = FusionFilter(enu_to_world=climb.enu_to_world, lever_arm_mm=climb.imu_lever_arms_mm[2],
                         initial_orientation=q0)
        events = sorted([(t, 0, i) for i, t in enumerate(recording.t)]
                        + [(t + late_s, 1, j) for j, t in enumerate(tf[:1] if pixels else tf)]
                        + ([(b[0] + late_s, 2, j) for j, b in enumerate(blobs)] if pixels else []))
        waiting, next_batch = [], -np.inf
        start = time.perf_counter()
        for _, kind, i in events:
            if kind == 2 and batch_s is not None:
                waiting.append((*blobs[i], 0.2))
            elif kind == 2:
                f.correct_pixel(*blobs[i], 0.2)
            elif kind:
                f.correct(tf[i], fixes[i], 0.8)
            else:
                if waiting and recording.t[i] >= next_batch:
                    f.correct_all((), waiting)
                    waiting, next_batch = [], recording.t[i] + batch_s
                f.predict(recording.t[i], recording.gyr[i], recording.acc[i])
                f.pose(recording.t[i])
        if waiting:
            f.correct_all((), waiting)  # what arrived after the last batch
        return time.perf_counter() - start, f

    def complementary():
        c = ComplementaryFilter()
        # Compiled before timing.
        c.update(recording.gyr[0], recording.acc[0], recording.mag[0], 1.0 / RATE_HZ)
        start = time.perf_counter()
        for i in range(len(recording.t)):
            c.update(recording.gyr[i], recording.acc[i], recording.mag[i], 1.0 / RATE_HZ)
        return time.perf_counter() - start

    n = len(recording.t)
    from vreelab.live.fusion import CORRECT_PERIOD_S, warm_up

    warm_up()  # compiled before timing
    base = complementary()
    on_time, f_on = fused(0.0)
    late, f_late = fused(LATE_S)
    pixels, f_pixels = fused(LATE_S, pixels=True)
    batched, f_batched = fused(LATE_S, pixels=True, batch_s=CORRECT_PERIOD_S)
    rows = [{"method": "complementary update per sample", "samples": n, "seconds": base},
            {"method": "fusion predict + pose, fixes on time", "samples": n, "seconds": on_time},
            {"method": f"fusion predict + pose, fixes {1000 * LATE_S:.0f} ms late", "samples": n,
             "seconds": late},
            {"method": f"fusion predict + pose, {len(blobs) / seconds:.0f} blobs/s, "
                       f"{1000 * LATE_S:.0f} ms late",
             "samples": n, "seconds": pixels},
            {"method": f"the same, applied together every {1000 * CORRECT_PERIOD_S:.1f} ms (the stage's)",
             "samples": n, "seconds": batched}]
    table = pd.DataFrame(rows)
    table["samples_per_s"] = table["samples"] / table["seconds"]
    table["ratio_to_complementary"] = table["samples_per_s"] / (n / base)
    table["core_share_4_trackers"] = TRACKERS * RATE_HZ / table["samples_per_s"]
    # The same answer either way (the roll-back is exact): the last states agree.
    table.attrs["late_minus_on_time_mm"] = float(np.linalg.norm(np.subtract(f_late.state()["p"],
                                                                            f_on.state()["p"])))
    table.attrs["batched_minus_single_mm"] = float(np.linalg.norm(np.subtract(f_batched.state()["p"],
                                                                              f_pixels.state()["p"])))
    return table


def loop_section(seconds: float = 16.0, seed: int = 1) -> pd.DataFrame:
    """The live loop in real time with and without the fusion stage, on one climb rendered ahead."""
    from vreelab.live import track
    from vreelab.sources import SimulatedClimb

    climb = SimulatedClimb(seconds=seconds + 0.5, seed=seed)
    climb.prepare()
    rows = []
    for fusion in (False, True):
        summary = track(climb, seconds=seconds, show_board=False, fusion=fusion)
        streams = summary["streams"]
        pose = [s for name, s in streams.items() if name.startswith("pose/")]
        stage = summary["stages_ms"].get("fusion", {})
        rows.append({
            "fusion": fusion, "realtime_fraction": summary["realtime_fraction"],
            "stale_frames": summary["dropped"]["stale_frames"],
            "pos_latency_p50_ms": float(np.median([streams[f"pos/{k}"]["latency_ms"]["p50"]
                                                   for k in LIMB_NAMES])),
            "pos_latency_p99_ms": max(streams[f"pos/{k}"]["latency_ms"]["p99"] for k in LIMB_NAMES),
            "pose_streams": len(pose),
            "pose_latency_p99_ms": max((s["latency_ms"]["p99"] for s in pose), default=np.nan),
            "fusion_stage_p50_ms": stage.get("p50", np.nan), "fusion_stage_p99_ms": stage.get("p99", np.nan)})
    return pd.DataFrame(rows)




def main(argv=None) -> dict:
    parser = ScriptParser(__doc__)
    parser.add_sized("--seconds", full=60.0, quick=5.0, type=float, metavar="S",
                     help="seconds of the tracker's samples the filter section times")
    parser.add_sized("--loop-seconds", full=30.0, quick=12.0, type=float, metavar="S",
                     help="seconds of the simulated climb per real-time run (the fusion starts once a "
                          "tracker has aligned itself, after about 8 s)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the simulated climb")
    parser.add_argument("--section", nargs="*", choices=("filter", "loop"), default=["filter", "loop"],
                        help="which sections to run")
    args = parser.parse_args(argv)
    out = {}
    if "filter" in args.section:
        table = filter_section(args.seconds, args.seed)
        print(f"fusion filter, one tracker at {RATE_HZ:g} Hz for {args.seconds:g} s, "
              f"fixes at {CAMERA_HZ:g} Hz")
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        print(f"late fixes end in the on-time state within {table.attrs['late_minus_on_time_mm']:.2g} mm; "
              f"blobs applied together end within {table.attrs['batched_minus_single_mm']:.2g} mm of "
              "blobs applied one by one")
        out["filter"] = table
    if "loop" in args.section:
        table = loop_section(args.loop_seconds, args.seed)
        print(f"the live loop in real time, {args.loop_seconds:g} s of the simulated climb, without and with "
              "the fusion stage")
        print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        out["loop"] = table
    return out


if __name__ == "__main__":
    main()
