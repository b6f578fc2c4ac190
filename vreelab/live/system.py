"""``track``: the whole VreeTracker on one host, from a source to the game engine (thesis 4.2, 5.2,
6.3; design "The live loop").

:func:`track` composes the live loop: the session (cameras, masks, tracking volume, threshold,
tracker IDs, magnetometer calibrations), the calibration stage (extrinsics from the wall board,
interference mask; :func:`vreelab.live.calibration.calibration_stage`), the stages (optical
tracker on the IR frames, hand pose on the RGB frames in its own process, orientations of the
inertial trackers), the outputs on the protocol's ports, the recorder, the status board, and the
summary. Sources: the simulated climb (:class:`vreelab.sources.SimulatedClimb`, the default), a
recording (replayed; in lockstep its outputs are the original's), or real cameras.
"""

from __future__ import annotations

import dataclasses
import gc
import heapq
import itertools
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..conventions import BASE_PORT, HAND_STREAMS, ORIENTATION_STREAMS, POSE_STREAMS, POSITION_STREAMS
from ..net.transmitter import DEFAULT_BIND
from ..optical import (
    AsyncTracker,
    CameraMotionMonitor,
    CorrespondenceParameters,
    TrackerParameters,
    calibration_error_px,
)
from ..sources.recording import STOPPED_BY_OPERATOR, interruption_reason
from .board import DONE, ERROR, RUNNING, BoardPrinter, CameraMonitor, StatusBoard
from .clock import LockstepClock, RealTimeClock
from .fusion import FusionStage
from .hand import HandPoseProcess, HandStage, InlineHandPose, ReplayHandStage
from .loop import run_loop, shift_events
from .orientation import OrientationStage
from .outputs import OutputStreams
from .position import PositionStage
from .summary import summarize
from .timing import StageTimer

#: The board's steps (thesis Fig. 5.17: one signal per step).
STEPS = ("session", "calibration", "prepare", "tracking")
#: Real time starts this long after the set-up, so that the first events are not already late.
START_LEAD_S = 0.5
#: How long the empty tracking area is recorded for a camera's interference filter, s (thesis 5.2.1:
#: a few seconds; static sources show in every frame, flickering ones within a second).
INTERFERENCE_CAPTURE_S = 2.0
#: Outputs measured within this time of the start are left out of errors and tracked fractions
#: (the filters' start and the first track starts; as the experiments' ``track_scene``).
SETTLE_S = 0.5


@dataclass
class Setup:
    """What the loop runs on: cameras with poses, masks, volume, tracker settings, events, truth."""

    source: str
    ir_cameras: list
    rgb_cameras: list
    masks: dict
    volume_mm: tuple | None
    threshold_dn: float | None  # None: the detector's adaptive threshold
    tracker_ids: dict
    magnetometer: dict
    alignment: dict
    events: object  # callable(offset_s) -> iterator of events
    frame_period_s: float = 1 / 30
    imu_rate_hz: float = 100.0
    truth: object = None
    truth_offset_s: float = 0.0
    meta: dict = field(default_factory=dict)
    hand_jobs: object = None  # replay: the original's hand jobs
    imu_history: list = field(default_factory=list)  # simulated trackers' samples before the session
    calibration: dict = field(default_factory=dict)
    close: object = None
    hand_backend: str = "colour"  # the session's (vreelab.hand.BACKENDS)
    recording: object = None  # replay: the Recording replayed
    fusion: object = True  # True: as track asks; a replay: the original's (False or its options)
    latency_s: float = 0.0  # how long after its capture the source gives a frame (camera nodes' delay)
    report: object = None  # callable() -> dict: the source's own summary (camera nodes)


def track(source: str = "sim", *, seconds: float | None = 30.0, lockstep: bool = False, seed: int = 0,
          session=None, host: str = DEFAULT_BIND, base_port: int = BASE_PORT, record=None,
          record_frames: bool = False, outages=None, hand_in_process: bool | None = None,
          board_stream=None, show_board: bool | None = None, prepare_progress=None, hook=None,
          details: bool = False, fusion: bool | dict = True, lsl: bool | dict = False,
          nodes: dict | None = None):
    """Run the live loop and return the design's ``track`` object.

    Parameters
    ----------
    source : str or SimulatedClimb
        ``"sim"`` (the simulated climb), ``"cameras"`` (real cameras named in the session), ``"lsl"``
        (camera nodes' detections over the Lab Streaming Layer, :class:`vreelab.sources.lsl.CameraNodes`;
        real time only), a recording folder (replayed), or a :class:`vreelab.sources.SimulatedClimb`
        (prepared or not; its seed and outages are used).
    seconds : float or None
        How long to track (None: until the source ends or Ctrl-C).
    lockstep : bool
        A simulated clock: every event handled, deterministic (default real time).
    seed : int
        The simulated climb's seed.
    session : Session or path, optional
        The session (default for the simulator: its cameras, calibrated from its wall board).
    host, base_port : str, int
        Where the streams go (``base_port`` is the protocol's 2000).
    record : path, optional
        Write the run as a recording (format version 2) there: a new or empty folder, checked
        before the set-up. Marked ``"interrupted"`` when the loop is stopped (Ctrl-C) or fails.
    record_frames : bool
        Also store every frame's image in the recording.
    outages : dict, optional
        Simulator: camera name -> (t0, t1) s in which it delivers nothing.
    hand_in_process : bool, optional
        Hand pose in its own process (default: in real time).
    board_stream, show_board
        Where and whether the status board is drawn (default: stderr when it is a terminal).
    prepare_progress : callable, optional
        ``progress(done, total)`` while the simulated session is rendered ahead (real time).
    hook : callable, optional
        ``hook(event, now_s, board)`` after each event (see :func:`vreelab.live.run_loop`).
    details : bool
        Also return the run's details (for pictures and notebooks).
    fusion : bool or dict
        Fuse each tracker's raw IMU samples with its marker's optical positions into the
        ``Pose:`` streams (:class:`vreelab.live.FusionStage`; each tracker aligns itself on the
        session's first seconds); a dict: on, with these of its options (``align_s``,
        ``retry_s``, ``heading_period_s``). A replay runs as its original did.
    lsl : bool or dict
        Also send every stream as a Lab Streaming Layer outlet (:class:`vreelab.live.lsl.LslOutlets`);
        a dict: on, with ``name`` (the outlets' name and source_id prefix, default ``"vreelab"``) and
        ``wait_s`` (before tracking, wait up to this long for a consumer on every outlet, default 0).
    nodes : dict, optional
        With ``source="lsl"``: ``name`` (the nodes' stream prefix, default ``"vreelab"``), ``wait_s``
        (how long to look for nodes, default 10 s, less once every IR camera is served) and
        ``delay_s`` (how long detections are held so that all nodes' come in time order, default
        0.1 s). The cameras' poses come from the session (default, for simulated nodes: the
        simulator's cameras calibrated from its wall board, as ``source="sim"``).

    Returns
    -------
    dict
        ``seconds``, ``source``, ``mode``, ``realtime_fraction``, ``streams`` (per stream
        ``rate_hz``, ``latency_ms``, position ``tracked_fraction`` and, with truth, ``error_mm``;
        orientation ``error_deg``; hand ``openness_error``), ``stages_ms``, ``cameras`` (per
        camera ``frames``, ``dropped``, ``stalls``, ``state`` and ``moved_at_s``: when the
        moved-camera check flagged it, s on the loop's clock, or None), ``dropped``,
        ``calibration``, ``interrupted``; a replay adds ``source_recording``
        (``folder``, ``complete``, ``status``, ``recorded_s``, ``seconds``: whether the recording
        replayed ran to its end; an incomplete one is also warned about on stderr); with ``lsl``,
        ``lsl`` (``name``, ``clock_offset_s``, ``consumers``, per stream ``source_id`` and ``samples``);
        from camera nodes, ``nodes`` (per node its cameras, samples, ``clock_correction_s`` (host minus
        node clock), ``round_trip_s``, ``lsl_time_correction_s``, ``lost``). With
        ``details``, ``(summary, details)``: ``log`` (stream -> the messages sent,
        :class:`vreelab.live.SentMessage`), ``truth`` (the simulated climb, or None),
        ``truth_offset_s`` (the loop's clock minus the truth's), ``cameras`` (the cameras tracked
        with, with their calibrated poses), ``stage_times_ms`` (stage -> every call's time, ms, in
        the order of the calls: the samples ``stages_ms`` summarises).
    """
    requested_fusion = _fusion_options(fusion)  # before the set-up: a bad option is refused at once
    lsl_options = _lsl_options(lsl)
    node_options = _node_options(nodes) if source == "lsl" else None
    if source == "lsl" and lockstep:
        raise ValueError("lockstep: camera nodes run in real time (track --source lsl without --lockstep)")
    if source == "lsl" and record is not None:
        raise ValueError("record: a fusion host records no frames (record at the camera nodes)")
    if record is not None:
        from ..outputs import prepare_folder

        prepare_folder(record, what="recording")  # before the set-up: a non-empty folder is refused
    clock = LockstepClock() if lockstep else RealTimeClock()
    board = StatusBoard(steps=STEPS)
    printer = BoardPrinter(board, stream=board_stream, enabled=show_board)
    board.step("session", RUNNING)
    setup = _setup(source, seconds, seed, session, outages, lockstep, board, prepare_progress, node_options)
    board.cameras = {c.name: CameraMonitor(c.name, setup.frame_period_s)
                     for c in (*setup.ir_cameras, *setup.rgb_cameras)}
    timer = StageTimer()
    params = TrackerParameters(blob_options={} if setup.threshold_dn is None else
                               {"threshold_dn": setup.threshold_dn},
                               correspondence=CorrespondenceParameters(
                                   **({"volume_mm": setup.volume_mm} if setup.volume_mm else {})))
    tracker = AsyncTracker(setup.ir_cameras, masks=setup.masks, params=params, timer=timer,
                           output_period_s=0.5 * setup.frame_period_s)
    if not lockstep:
        board.step("prepare", RUNNING, "warming up")
        _warm_up(setup, params)
        if requested_fusion is not False:
            from .fusion import warm_up

            warm_up()
        board.step("prepare", DONE)
    monitor = CameraMotionMonitor(_calibration_residuals(setup))
    position = PositionStage(tracker, monitor, on_moved=board.moved)
    in_process = (not lockstep) if hand_in_process is None else bool(hand_in_process)
    executor = None
    if setup.rgb_cameras:
        runner = HandPoseProcess if in_process else InlineHandPose
        executor = runner(setup.rgb_cameras, backend=setup.hand_backend)
    fusion_options = requested_fusion if setup.fusion is True else _fusion_options(setup.fusion)
    outlets, consumers = None, None
    if lsl_options is not None:
        from .lsl import LslOutlets, output_streams

        rates = {"pos": 2.0 / setup.frame_period_s, "quat": setup.imu_rate_hz, "pose": setup.imu_rate_hz}
        # Lockstep: the simulated clock's 0 is the LSL clock's now.
        outlets = LslOutlets(output_streams(fusion_options is not False), lsl_options["name"], rates,
                             clock_offset_s=_lsl_clock() - clock.now() if lockstep else 0.0)
        consumers = outlets.wait_for_consumers(lsl_options["wait_s"]) if lsl_options["wait_s"] else None
    # The clock starts now: everything that takes long (rendering ahead, the hand process) is ready.
    offset = 0.0 if lockstep or setup.source != "sim" else clock.now() + START_LEAD_S
    setup.meta["clock_offset_s"] = offset
    setup.meta["live"]["fusion"] = fusion_options  # a replay fuses as this run did
    setup.meta.pop("seconds", None)  # a replay's: the original's duration
    if seconds is not None:
        setup.meta["seconds"] = float(seconds)
    recorder = None
    if record is not None:
        from ..sources.recording import RecordingWriter

        recorder = RecordingWriter(record, [*setup.ir_cameras, *setup.rgb_cameras], setup.meta,
                                   store_frames=record_frames)
        _save_masks(Path(record), setup.masks)

    def show(message):
        board.sent(message.stream, message.t_s, message.sent_s, message.fields.get("flag", ""))

    outputs = OutputStreams(clock, host, base_port, sinks=[recorder.output] if recorder else [],
                            listeners=[show] + ([outlets] if outlets is not None else []))
    stages = [position]
    if executor is not None:
        on_job = recorder.hand_job if recorder else None
        if setup.hand_jobs is not None:
            hand = ReplayHandStage(setup.rgb_cameras, executor, setup.hand_jobs, on_job=on_job)
        else:
            hand = HandStage(setup.rgb_cameras, executor, _hand_position(position), setup.frame_period_s,
                             on_job=on_job)
        stages.append(hand)
    orientation = OrientationStage(setup.tracker_ids, setup.magnetometer, setup.alignment, setup.imu_rate_hz)
    orientation.warm_up(shift_events(setup.imu_history, offset))
    stages.append(orientation)
    fuser = None
    if fusion_options is not False:
        fuser = FusionStage(setup.tracker_ids, orientation, background=not lockstep, **fusion_options)
        position.fix_listeners.append(fuser.on_fix)
        position.observation_listeners.append(fuser.on_observation)
        stages.append(fuser)
    board.step("tracking", RUNNING)
    if not lockstep:
        # What the set-up made (the session rendered ahead: many small objects) stays out of the
        # garbage collector's full passes, which would otherwise stall the loop for tens of ms.
        gc.collect()
        gc.freeze()
    stopped = "the loop stopped before its end"  # replaced when the loop returns
    try:
        counts = run_loop(setup.events(offset), stages, outputs, clock, seconds=seconds,
                          stale_s=setup.frame_period_s + setup.latency_s, board=board, printer=printer,
                          recorder=recorder,
                          timer=timer, hook=None if hook is None else (lambda e, now: hook(e, now, board)))
        stopped = STOPPED_BY_OPERATOR if counts.interrupted else None
    except BaseException as exc:
        stopped = interruption_reason(exc)
        raise
    finally:
        if not lockstep:
            gc.unfreeze()
        if executor is not None:
            executor.close()
        outputs.close()
        if outlets is not None:
            outlets.close()
        if recorder is not None:
            recorder.close(interrupted=stopped)
        if setup.close is not None:
            setup.close()
    board.step("tracking", DONE if not counts.interrupted else ERROR, "stopped" if counts.interrupted else "")
    printer.refresh(0.0, force=True)
    duration = counts.seconds
    streams = summarize(outputs.log, counts, duration,
                        output_times=getattr(position.tracker, "output_times", None), truth=setup.truth,
                        truth_offset_s=setup.truth_offset_s + offset, settle_s=SETTLE_S)
    cameras = {name: monitor.summary() for name, monitor in board.cameras.items()}
    for name, stale in counts.stale_by_camera.items():
        cameras.setdefault(name, {})["stale"] = stale
    summary = {
        "seconds": duration, "source": setup.source, "mode": "lockstep" if lockstep else "realtime",
        "realtime_fraction": counts.realtime_fraction, "streams": streams, "stages_ms": timer.summary(),
        "cameras": cameras,
        "dropped": {"stale_frames": counts.stale_frames, "hand_frames": getattr(executor, "dropped", 0),
                    "hand_errors": getattr(executor, "errors", 0), "unsent": outputs.skipped(),
                    "unknown_trackers": orientation.unknown},
        "frames": counts.frames, "imu_samples": counts.imu_samples, "calibration": setup.calibration,
        "interrupted": counts.interrupted, "streams_sent": {s: len(v) for s, v in outputs.log.items()},
        "ports": {s: outputs.port(s) for s in (*POSITION_STREAMS.values(), *ORIENTATION_STREAMS.values(),
                                               *HAND_STREAMS.values(),
                                               *(POSE_STREAMS.values() if fuser is not None else ()))}}
    if fuser is not None:
        summary["fusion"] = fuser.summary()
    if outlets is not None:
        summary["lsl"] = {**outlets.summary(), "consumers": consumers}
    if setup.report is not None:
        summary["nodes"] = setup.report()
    if setup.recording is not None:
        replayed = setup.recording
        summary["source_recording"] = {"folder": str(replayed.folder), "complete": replayed.complete,
                                       "status": replayed.status, "recorded_s": replayed.recorded_s,
                                       "seconds": replayed.seconds}
    if not details:
        return summary
    return summary, {"log": dict(outputs.log), "truth": setup.truth,
                     "truth_offset_s": setup.truth_offset_s + offset,
                     "cameras": [*setup.ir_cameras, *setup.rgb_cameras],
                     "stage_times_ms": {stage: list(values) for stage, values in timer.samples.items()},
                     "fusion": None if fuser is None else {
                         "alignment": {t.limb: None if t.alignment is None else t.alignment.to_dict()
                                       for t in fuser.trackers.values()},
                         "refined": {limb: fuser.refined(limb) for limb in fuser.by_limb},
                         "position_std_mm": {t.limb: np.array(t.position_std).reshape(-1, 3)
                                             for t in fuser.trackers.values()},
                         "skipped": {t.limb: {} if t.filter is None else dict(t.filter.skipped)
                                     for t in fuser.trackers.values()}}}


def _fusion_options(fusion):
    """``track``'s ``fusion`` (or a recording's) as FusionStage's options, or False (off)."""
    if fusion is False or fusion is None:
        return False
    if fusion is True:
        return {}
    known = ("align_s", "retry_s", "heading_period_s", "observations", "pixel_std_px")
    if not isinstance(fusion, dict) or any(k not in known for k in fusion):
        raise ValueError(f"fusion: expected True, False or a dict of {', '.join(known)}, got {fusion!r}")
    return dict(fusion)


def _lsl_options(lsl):
    """``track``'s ``lsl`` as the outlets' options (``name``, ``wait_s``), or None (off)."""
    if lsl is False or lsl is None:
        return None
    from .lsl import DEFAULT_NAME

    options = {"name": DEFAULT_NAME, "wait_s": 0.0}
    if lsl is not True:
        if not isinstance(lsl, dict) or any(k not in options for k in lsl):
            raise ValueError(f"lsl: expected True, False or a dict of name, wait_s, got {lsl!r}")
        options.update(lsl)
    wait = options["wait_s"]
    if not (isinstance(wait, (int, float)) and np.isfinite(wait) and wait >= 0):
        raise ValueError(f"lsl: wait_s: expected a time >= 0 in s, got {wait!r}")
    name = options["name"]
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "\r\n"):
        raise ValueError(f"lsl: name: expected a non-empty one-line stream name, got {name!r}")
    return options


def _lsl_clock() -> float:
    import pylsl

    return pylsl.local_clock()


def _warm_up(setup, params, frames_per_camera: int = 6):
    """Run a throwaway tracker on synthetic frames (a few spots projected from inside the volume), so
    that compiled kernels and first-use tables are ready before real time starts."""
    import cv2

    from ..camera import project_points
    from ..sources import Frame

    if not setup.ir_cameras:
        return
    volume = np.asarray(setup.volume_mm or ((-500.0, 500.0), (-500.0, 500.0), (100.0, 800.0)), float)
    centre = volume.mean(axis=1)
    points = centre + np.array([[-300.0, 300.0, 0.0], [300.0, 300.0, 0.0], [-200.0, -400.0, 0.0],
                                [200.0, -400.0, 0.0]])
    tracker = AsyncTracker(setup.ir_cameras, params=params, output_period_s=0.5 * setup.frame_period_s)
    frames = []
    for k, camera in enumerate(setup.ir_cameras):
        width, height = camera.image_size
        image = np.zeros((height, width), np.uint8)
        for uv in project_points(camera, points):
            if np.all(np.isfinite(uv)) and 0 <= uv[0] < width and 0 <= uv[1] < height:
                cv2.circle(image, (round(uv[0]), round(uv[1])), 6, 255, -1)
        for i in range(frames_per_camera):
            t = i * setup.frame_period_s + k * setup.frame_period_s / len(setup.ir_cameras)
            lag = camera.timing.timestamp_offset_s if camera.timing else 0.0
            frames.append(Frame(camera.name, i, t + lag, image))
    for frame in sorted(frames, key=lambda f: f.timestamp_s):
        tracker.update(frame)
    tracker.flush()


def _calibration_residuals(setup) -> dict:
    """Each IR camera's calibration residual, per-axis px: the calibration stage's, when it computed
    the extrinsics now, else the camera file's (:func:`vreelab.optical.calibration_error_px`)."""
    steps = setup.calibration.get("cameras", {}) if isinstance(setup.calibration, dict) else {}
    out = {}
    for camera in setup.ir_cameras:
        computed = steps.get(camera.name, {}).get("extrinsics", {}).get("reprojection_error_px")
        if computed is not None:
            camera = dataclasses.replace(camera, extra={**camera.extra, "reprojection_error_px": computed})
        out[camera.name] = calibration_error_px(camera)
    return out


def _hand_position(position):
    limbs = {"left": "left_hand", "right": "right_hand"}

    def newest(hand):
        entry = position.latest.get(limbs[hand])
        return None if entry is None else entry[1]

    return newest


def _save_masks(folder: Path, masks: dict) -> None:
    from ..camera import save_mask

    (folder / "masks").mkdir(parents=True, exist_ok=True)
    for name, mask in masks.items():
        save_mask(folder / "masks" / f"{name}.png", mask)


# --- sources -------------------------------------------------------------------------------------

def _setup(source, seconds, seed, session, outages, lockstep, board, prepare_progress, nodes=None) -> Setup:
    from ..sources import SimulatedClimb

    if isinstance(source, SimulatedClimb):
        return _setup_sim(seconds, seed, session, outages, lockstep, board, prepare_progress, climb=source)
    if source == "sim":
        return _setup_sim(seconds, seed, session, outages, lockstep, board, prepare_progress)
    if source == "cameras":
        return _setup_cameras(session, board)
    if source == "lsl":
        return _setup_lsl(seconds, session, board, nodes)
    return _setup_recording(Path(source), board)


def _node_options(nodes) -> dict:
    """``track``'s ``nodes`` (``source="lsl"``) with the defaults filled in."""
    from ..sources.lsl import check_prefix
    from .lsl import DEFAULT_NAME

    options = {"name": DEFAULT_NAME, "wait_s": 10.0, "delay_s": 0.1}
    if nodes is not None:
        if not isinstance(nodes, dict) or any(k not in options for k in nodes):
            raise ValueError(f"nodes: expected a dict of name, wait_s, delay_s, got {nodes!r}")
        options.update(nodes)
    for key in ("wait_s", "delay_s"):
        value = options[key]
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
            raise ValueError(f"nodes: {key}: expected a time >= 0 in s, got {value!r}")
    check_prefix(options["name"], "nodes: name")
    return options


#: The latency of a node's detection, in frame periods past the hold (``delay_s``): a node publishes
#: a frame up to a period after its capture (later ones it drops as stale), its blob detection keeps
#: up with the frame rate (up to a period), and a period for the transfer and the host's loop turn.
NODE_LATENCY_PERIODS = 3


def _check_epochs(nodes, period_s) -> float | None:
    """The spread of simulated nodes' starts (their ``epoch_s`` on the host's clock), s; a warning
    when it is more than a frame period (their climbers are not at the same place at one time)."""
    starts = {n.node: n.sim["epoch_s"] + n.correction_s for n in nodes
              if n.dropped is None and n.correction_s is not None and n.sim.get("epoch_s") is not None}
    if len(starts) < 2:
        return None
    spread = max(starts.values()) - min(starts.values())
    if spread > period_s:
        print(f"vreelab: warning: the camera nodes' simulations start {spread:.3f} s apart on this host's "
              f"clock (more than a frame period): {', '.join(f'{k} at {v:.3f}' for k, v in starts.items())} "
              f"(give them the same camera-node --start-at)", file=sys.stderr)
    return spread


def _setup_lsl(seconds, session, board, options) -> Setup:
    """Camera nodes' detections over LSL (:class:`vreelab.sources.lsl.CameraNodes`): the cameras' poses
    from the session, or for simulated nodes the simulator's cameras calibrated from its wall board."""
    from ..sources.lsl import REPLY_WAIT_S, CameraNodes, resolve_nodes
    from .session import load_session

    prefix = options["name"]
    board.step("session", RUNNING, "looking for camera nodes")
    if isinstance(session, (str, Path)):
        session = load_session(session)
    names = None
    if session is not None:
        names = [c.name for c in session.load_cameras() if c.role == "ir"]
    found = resolve_nodes(prefix, options["wait_s"], names)
    if not found:
        raise ValueError(f"source: lsl: no camera node found under the name {prefix!r} within "
                         f"{options['wait_s']:g} s (camera-node --lsl-name {prefix})")
    sims = {(n.sim.get("seed"), n.sim.get("seconds")) for n in found if n.sim}
    truth = None
    if session is None:
        if len(sims) != 1 or any(not n.sim for n in found):
            raise ValueError("session: camera nodes of real cameras (or of different simulations) need the "
                             "session with their cameras' poses (track --session FILE)")
        from ..sources import SimulatedClimb
        from .calibration import calibration_stage, simulated_calibration_frames
        from .session import Session

        node_seed, node_seconds = next(iter(sims))
        truth = SimulatedClimb(seconds=node_seconds, seed=node_seed)
        session = Session("<simulator>")
        board.step("session", DONE, f"{len(found)} camera nodes, simulated")
        board.step("calibration", RUNNING)
        ir = [c for c in truth.cameras if c.role == "ir"]
        unposed = [dataclasses.replace(c, R=None, t=None) for c in ir]
        board_frames, empty_frames = simulated_calibration_frames(seed=node_seed, params=truth.params)
        kept, _, report = calibration_stage(session, unposed, board_frames, empty_frames,
                                            redo=("extrinsics", "interference"))
        period = truth.params.camera.frame_period_s
    else:
        from .calibration import calibration_stage

        board.step("session", DONE, f"{len(found)} camera nodes, {session.path}")
        board.step("calibration", RUNNING)
        from ..sources.cameras import DEFAULT_FPS

        kept, _, report = calibration_stage(session, [c for c in session.load_cameras() if c.role == "ir"])
        period = 1.0 / DEFAULT_FPS  # the rate the nodes' camera source opens the cameras at
    board.step("calibration", DONE if not report.left_out else ERROR,
               f"left out: {', '.join(report.left_out)}" if report.left_out else "")
    served = {name for n in found for name in n.cameras}
    ir = [c for c in kept if c.role == "ir"]
    missing = [c.name for c in ir if c.name not in served]
    if missing:
        print(f"vreelab: warning: no camera node serves {', '.join(missing)}", file=sys.stderr)
    source = CameraNodes(found, prefix, [c.name for c in ir], delay_s=options["delay_s"],
                         frame_period_s=period)
    board.step("prepare", RUNNING, "measuring the nodes' clocks")
    # A node answers the clock probes once its own set-up is done (masks, rendering ahead): it is
    # given as long as the nodes are looked for.
    if not source.wait_for_clocks(max(REPLY_WAIT_S, options["wait_s"])):
        source.close()
        raise ValueError(f"source: lsl: no camera node under the name {prefix!r} answered the clock probes "
                         f"(camera-node and track --source lsl of one version, LSL reachable both ways?)")
    _check_epochs(source.nodes, period)
    board.step("prepare", DONE)
    meta = {"source": "lsl", "created_by": "vreelab track", "nodes": [n.source_id for n in found]}
    setup = Setup("lsl", ir, [], {}, report.volume_mm, session.threshold_dn, dict(session.tracker_ids),
                  {}, {}, None, period, meta=meta, calibration=report.to_dict(), close=source.close,
                  fusion=False, report=source.report, truth=truth,
                  # A detection comes a delay after its capture; a loaded host gets a few frames more.
                  latency_s=options["delay_s"] + NODE_LATENCY_PERIODS * period)

    def truth_offset():
        # The simulation's 0 on the host's clock: a node's announced epoch (its clock) mapped as
        # its detections are.
        for node in source.nodes:
            if node.dropped is None and node.sim.get("epoch_s") is not None and node.correction_s is not None:
                setup.truth_offset_s = node.sim["epoch_s"] + node.correction_s
                return

    def events(offset):
        import time

        from ..sources.lsl import TAIL_S

        truth_offset()
        # With no detection ever given the run still ends: ``seconds`` after its start, or after the
        # simulated nodes' announced start when that is later (their --start-at).
        first_s = 60.0
        if seconds is not None:
            starts = [n.sim["epoch_s"] + n.correction_s for n in source.nodes if n.dropped is None
                      and n.correction_s is not None and n.sim.get("epoch_s") is not None]
            ahead = max(0.0, max(starts) - time.monotonic()) if starts else 0.0
            first_s = ahead + seconds + options["delay_s"] + TAIL_S
        try:
            yield from source.events(seconds, first_s=first_s)
        finally:
            truth_offset()

    setup.events = events
    setup.meta["live"] = _live_meta(setup)
    return setup


def _setup_sim(seconds, seed, session, outages, lockstep, board, prepare_progress, climb=None) -> Setup:
    from ..sources import SimulatedClimb
    from .calibration import calibration_stage, simulated_calibration_frames
    from .session import Session, load_session

    if climb is None:
        # Half a second more than asked, so that the run ends on the clock, not on the source.
        climb = SimulatedClimb(seconds=(seconds or 30.0) + 0.5, seed=seed, outages=outages)
    seed = climb.seed
    cameras = climb.cameras
    if isinstance(session, (str, Path)):
        session = load_session(session)
    session = session or Session("<simulator>")
    board.step("session", DONE, "simulator")
    board.step("calibration", RUNNING)
    ir = [c for c in cameras if c.role == "ir"]
    # The calibration stage as the thesis runs it: extrinsics from one image of the wall board per
    # camera, the interference mask from the empty wall (the simulator's true poses are dropped).
    unposed = [dataclasses.replace(c, R=None, t=None) for c in ir]
    board_frames, empty_frames = simulated_calibration_frames(seed=seed, params=climb.params)
    kept, masks, report = calibration_stage(session, unposed, board_frames, empty_frames,
                                            redo=("extrinsics", "interference"))
    board.step("calibration", DONE if not report.left_out else ERROR,
               f"{len(kept)} of {len(ir)} cameras" if report.left_out else "")
    rgb = [c for c in cameras if c.role == "rgb"]
    if not lockstep and not climb.prepared:
        board.step("prepare", RUNNING)
        climb.prepare(progress=prepare_progress)
    board.step("prepare", DONE)
    magnetometer = {climb.tracker_ids[limb]: (cal.hard_iron, cal.soft_iron)
                    for limb, cal in climb.magnetometer_calibrations.items()}
    meta = {"source": "sim", "created_by": "vreelab track", "markers": list(climb.marker_names),
            "sim": {"scene": "climber", "seconds": climb.seconds, "seed": int(seed),
                    "imu_rate_hz": climb.imu_rate_hz, "still_s": climb.still_s,
                    "outages": {k: list(v) for k, v in climb.outages.items()},
                    "params": dataclasses.asdict(climb.params)}}
    if climb.knock is not None:  # a replay renders the knocked camera again
        meta["sim"]["knock"] = dataclasses.asdict(climb.knock)
    if climb.dark:  # ... and the markers switched off
        meta["sim"]["dark"] = {limb: [list(w) for w in windows] for limb, windows in climb.dark.items()}
    if np.any(climb.imu_clock_offsets_s):
        meta["sim"]["imu_clock_offsets_s"] = [float(v) for v in climb.imu_clock_offsets_s]
    setup = Setup("sim", kept, rgb, masks, report.volume_mm, session.threshold_dn, dict(session.tracker_ids),
                  magnetometer, {}, None, climb.params.camera.frame_period_s, climb.imu_rate_hz,
                  truth=climb, meta=meta, calibration=report.to_dict(), hand_backend=session.hand_backend)
    setup.events = lambda offset: shift_events(climb.events(), offset) if offset else climb.events()
    setup.imu_history = climb.imu_history()
    setup.meta["live"] = _live_meta(setup)
    return setup


def _capture(source, names, seconds: float) -> dict:
    """``seconds`` of frames of the named cameras, per camera (the rest of what arrives is dropped)."""
    import time

    frames = {name: [] for name in names}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for frame in source.poll(0.05):
            if frame.camera in frames:
                frames[frame.camera].append(frame)
    return frames


def _live_meta(setup) -> dict:
    """What a replay needs to rebuild the stages as they were (recording.json ``live``)."""
    return {"volume_mm": None if setup.volume_mm is None else [list(p) for p in setup.volume_mm],
            "threshold_dn": setup.threshold_dn, "tracker_ids": setup.tracker_ids,
            "hand_backend": setup.hand_backend,
            "magnetometer": {str(k): [np.asarray(h, float).tolist(),
                                      None if s is None else np.asarray(s, float).tolist()]
                             for k, (h, s) in setup.magnetometer.items()},
            "alignment": {str(k): list(v) for k, v in setup.alignment.items()},
            "frame_period_s": setup.frame_period_s, "imu_rate_hz": setup.imu_rate_hz}


def _setup_recording(folder: Path, board) -> Setup:
    from ..camera import load_mask
    from ..sources import read_recording

    recording = read_recording(folder)
    if not recording.complete:
        print(f"vreelab: warning: {recording.warning}", file=sys.stderr)
    meta = recording.meta
    live = meta.get("live")
    if meta.get("version") != 2 or not isinstance(live, dict):
        raise ValueError(f"{folder / 'recording.json'}: live: not a recording of the live loop "
                         "(track --record writes one)")
    board.step("session", DONE, f"recording {folder.name}")
    ir = [c for c in recording.cameras if c.role == "ir"]
    rgb = [c for c in recording.cameras if c.role == "rgb"]
    masks = {}
    for camera in ir:
        path = folder / "masks" / f"{camera.name}.png"
        if path.exists():
            masks[camera.name] = load_mask(path, camera.image_size)
    board.step("calibration", DONE, "from the recording")
    volume = live.get("volume_mm")
    magnetometer = {int(k): (np.asarray(h, float), None if s is None else np.asarray(s, float))
                    for k, (h, s) in live.get("magnetometer", {}).items()}
    setup = Setup(str(folder), ir, rgb, masks, None if volume is None else tuple(tuple(p) for p in volume),
                  None if live["threshold_dn"] is None else float(live["threshold_dn"]),
                  {k: int(v) for k, v in live["tracker_ids"].items()},
                  magnetometer, {int(k): v for k, v in live.get("alignment", {}).items()}, None,
                  float(live["frame_period_s"]), float(live["imu_rate_hz"]), meta=dict(meta),
                  hand_jobs=recording.hand_jobs(), hand_backend=str(live.get("hand_backend", "colour")),
                  recording=recording, fusion=live.get("fusion", False))
    setup.meta.pop("version", None)
    setup.meta.pop("frames_stored", None)
    imu = recording.imu_samples()
    if meta.get("frames_stored"):
        def frames():
            return recording.frames(used_only=True)
    elif meta.get("source") == "sim":
        frames = _regenerated_frames(recording)
    else:
        raise ValueError(f"{folder / 'recording.json'}: frames_stored: a live session recorded without its "
                         "frames cannot be replayed")
    if meta.get("source") == "sim":
        setup.truth = _sim_truth(meta)
        setup.truth_offset_s = float(meta.get("clock_offset_s", 0.0))
        # On the original's clock, as its loop warmed the trackers up.
        setup.imu_history = list(shift_events(setup.truth.imu_history(), setup.truth_offset_s))
    board.step("prepare", DONE)
    setup.events = lambda offset: _merge(frames(), imu)
    return setup


def _regenerated_frames(recording):
    """The frames of a simulated recording rendered again from its seed, only those the run used."""
    from ..sources import SimulatedClimb

    sim = recording.meta["sim"]
    offset = float(recording.meta.get("clock_offset_s", 0.0))
    used = recording.frame_table[recording.frame_table["used"] == 1]
    wanted = set(zip(used["camera"], used["index"].astype(int), used["origin_x"].astype(int),
                     used["origin_y"].astype(int), strict=True))

    def frames():
        climb = SimulatedClimb(seconds=float(sim["seconds"]), seed=int(sim["seed"]),
                               imu_rate_hz=float(sim["imu_rate_hz"]), still_s=float(sim.get("still_s", 0.0)),
                               outages={k: tuple(v) for k, v in sim.get("outages", {}).items()} or None,
                               knock=_knock(sim), **_sim_extras(sim))
        for event in climb.events():
            if hasattr(event, "camera") and (event.camera, event.index, *event.origin) in wanted:
                yield dataclasses.replace(event, timestamp_s=event.timestamp_s + offset) if offset else event

    return frames


def _knock(sim: dict):
    """The knocked camera of a simulated recording's ``sim`` entry, or None."""
    from ..sim import Knock

    return Knock(**sim["knock"]) if sim.get("knock") else None


def _sim_extras(sim: dict) -> dict:
    """The dark markers and the trackers' clock offsets of a simulated recording's ``sim`` entry."""
    extras = {}
    if sim.get("dark"):
        extras["dark"] = {limb: [tuple(w) for w in windows] for limb, windows in sim["dark"].items()}
    if sim.get("imu_clock_offsets_s"):
        extras["imu_clock_offsets_s"] = sim["imu_clock_offsets_s"]
    return extras


def _sim_truth(meta):
    from ..sources import SimulatedClimb

    sim = meta["sim"]
    return SimulatedClimb(seconds=float(sim["seconds"]), seed=int(sim["seed"]),
                          imu_rate_hz=float(sim["imu_rate_hz"]), still_s=float(sim.get("still_s", 0.0)),
                          **_sim_extras(sim))


def _merge(frames, imu):
    """Frames and IMU samples in time order (each already in order)."""
    counter = itertools.count()
    return (event for _, _, event in heapq.merge(((f.timestamp_s, next(counter), f) for f in frames),
                                                 ((s.timestamp_s, next(counter), s) for s in imu)))


def _setup_cameras(session, board) -> Setup:
    """Real cameras named in the session (``camera_ids``), calibrated as the session stores them."""
    from ..camera import mask_for_camera
    from ..sources.cameras import CameraSettings, CameraSource, CameraSpec
    from .calibration import calibration_stage
    from .session import load_session

    if session is None:
        raise ValueError("session: real cameras need a session naming them (track --session FILE)")
    session = load_session(session) if isinstance(session, (str, Path)) else session
    cameras = session.load_cameras()
    missing = [c.name for c in cameras if c.name not in session.camera_ids]
    if missing:
        raise ValueError(f"{session.path}: camera_ids: no device named for camera {missing[0]!r}")
    board.step("session", DONE, str(session.path))
    settings = session.camera_settings.get("tracking")
    tracking = CameraSettings.from_dict(settings, where=f"{session.path}: camera_settings.tracking") \
        if settings else None
    specs = [CameraSpec(c.name, session.camera_ids[c.name], c.role, int(c.extra.get("rotation", 0)),
                        tracking if c.role == "ir" else None) for c in cameras]
    source = CameraSource(specs)
    board.step("calibration", RUNNING)
    # The interference filter of a camera the session has none for is recorded now, at the tracking
    # settings, of the empty tracking area (thesis 5.2.1: the operator keeps it empty meanwhile).
    missing = [c.name for c in cameras if c.role == "ir" and c.name not in session.interference
               and mask_for_camera(c, session.cameras_path) is None]
    empty = _capture(source, missing, INTERFERENCE_CAPTURE_S) if missing else {}
    kept, masks, report = calibration_stage(session, cameras, empty_frames=empty)
    board.step("calibration", DONE if not report.left_out else ERROR,
               f"left out: {', '.join(report.left_out)}" if report.left_out else "")
    board.step("prepare", DONE)
    meta = {"source": "cameras", "created_by": "vreelab track"}
    kept_names = {c.name for c in kept}
    setup = Setup("cameras", [c for c in kept if c.role == "ir"], [c for c in kept if c.role == "rgb"], masks,
                  report.volume_mm, session.threshold_dn, dict(session.tracker_ids), {}, {}, None,
                  meta=meta, calibration=report.to_dict(), close=source.close,
                  hand_backend=session.hand_backend)
    setup.events = lambda offset: (f for f in source.frames() if f.camera in kept_names)
    setup.meta["live"] = _live_meta(setup)
    return setup
