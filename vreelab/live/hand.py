"""The live hand-pose component: always the newest frame with the newest hand position.

The thesis' RGB tracker queued every hand position it received and worked
through the queue, so its latency grew with every frame (6.5, footnote 4: over
a second after a minute). Here a worker thread keeps only the latest value of
each input: a new RGB frame replaces one that is still waiting (it is counted
as dropped), and a frame is processed with the newest marker position. The
latency of each result is measured from the RGB frame's capture time.

The worker does no maths: it calls a ``process(frame, marker)`` function, for
example :func:`hand_pose_stage` (window selection and the estimator of the session's
backend: :class:`vreelab.hand.HandPoseEstimator`, the colour pipeline, or
:class:`vreelab.hand.LearnedHandPoseEstimator`, the optional learned backend; the session
file's ``hand_backend``). Frames are :class:`vreelab.sources.Frame`: an RGB
frame, or the window of it that was read out (``origin``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..conventions import HAND_STREAMS
from ..hand import BACKENDS, HandPoseEstimator, HandPoseParameters, cut_window, hand_estimator, hand_window
from ..sources import Frame


class LatestValue:
    """A slot that holds only the newest value; a value replaced before it was taken is dropped."""

    def __init__(self):
        self._condition = threading.Condition()
        self._value = None
        self._fresh = False
        self.dropped = 0

    def put(self, value) -> None:
        with self._condition:
            if self._fresh:
                self.dropped += 1
            self._value, self._fresh = value, True
            self._condition.notify_all()

    def peek(self):
        """The newest value (taken or not), or None.

        A peeked value counts as seen: replacing it is no drop (the worker peeks the newest
        marker, which the next one replaces), and :meth:`take` waits for a newer value.
        """
        with self._condition:
            self._fresh = False
            return self._value

    def take(self, timeout: float | None = None):
        """Wait for a value not taken yet and take it; None on timeout."""
        with self._condition:
            if not self._condition.wait_for(lambda: self._fresh, timeout):
                return None
            self._fresh = False
            return self._value


@dataclass(frozen=True)
class LiveResult:
    """One result of the worker: what ``process`` returned, the frame's capture time and the latency (s)."""

    value: object
    timestamp_s: float
    latency_s: float


class HandPoseWorker:
    """A thread that runs ``process(frame, marker)`` on the newest frame and marker.

    Parameters
    ----------
    process : callable
        ``process(frame: Frame, marker)`` -> a result (e.g. a HandPose); ``frame.timestamp_s``
        is on ``clock``.
    on_result : callable, optional
        Called in the worker thread with each :class:`LiveResult`.
    clock : callable
        The clock frame timestamps are on (default ``time.monotonic``).
    """

    def __init__(self, process: Callable, on_result: Callable | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.process = process
        self.on_result = on_result
        self.clock = clock
        self.frames = LatestValue()
        self.markers = LatestValue()
        self.latest: LiveResult | None = None
        self.processed = 0
        self.errors = 0
        self.last_error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def dropped_frames(self) -> int:
        """Frames replaced by a newer one before the worker took them."""
        return self.frames.dropped

    def submit_frame(self, frame: Frame) -> None:
        self.frames.put(frame)

    def submit_marker(self, marker) -> None:
        """The newest hand-marker position (mm, world) from the position tracker."""
        self.markers.put(marker)

    @property
    def alive(self) -> bool:
        """Whether the worker thread is running."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> HandPoseWorker:
        """Start the thread; again after :meth:`stop` once the previous thread has ended."""
        if self._thread is not None:
            if self._thread.is_alive():
                raise ValueError("worker: already running (stop it first; a stopped thread that has "
                                 "not ended yet cannot be restarted)")
            self._thread = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="hand-pose", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> bool:
        """Ask the thread to end and wait up to ``timeout`` s; True when it has ended (or never ran)."""
        self._stop.set()
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _run(self):
        while not self._stop.is_set():
            frame = self.frames.take(timeout=0.05)
            if frame is None:
                continue
            # A failing frame or callback is counted and kept (``errors``, ``last_error``);
            # the worker goes on with the next frame rather than dying silently.
            try:
                value = self.process(frame, self.markers.peek())
            except Exception as exc:
                self._failed(exc)
                continue
            result = LiveResult(value, frame.timestamp_s, self.clock() - frame.timestamp_s)
            self.latest = result
            self.processed += 1
            if self.on_result is not None:
                try:
                    self.on_result(result)
                except Exception as exc:
                    self._failed(exc)

    def _failed(self, exc: BaseException) -> None:
        self.errors += 1
        self.last_error = exc


def hand_pose_stage(camera, estimator: HandPoseEstimator | None = None,
                    params: HandPoseParameters | None = None, backend: str = "colour") -> Callable:
    """The live stage for one hand: window around the projected marker, then the estimator.

    Parameters
    ----------
    camera : Camera
        The RGB camera (with pose).
    estimator : HandPoseEstimator or LearnedHandPoseEstimator, optional
        Default: a new one of ``backend``.
    params : HandPoseParameters, optional
    backend : str
        ``"colour"`` or ``"learned"`` (:data:`vreelab.hand.BACKENDS`), when no estimator is given.

    Returns
    -------
    callable
        ``process(frame: Frame, marker_mm)`` -> HandPose (no hand when there is no marker
        yet or its window misses the frame).
    """
    from ..hand import HandPose

    estimator = estimator or hand_estimator(backend, params)
    params = estimator.params

    def process(frame: Frame, marker_mm):
        # A bad frame (no marker, a NaN marker or one behind the camera, a window that misses
        # the frame or is too small for the estimator) holds no hand.
        if marker_mm is None:
            return HandPose(False)
        try:
            box, marker_px, palm_px = hand_window(camera, marker_mm, params)
            x0, y0 = frame.origin
            local = (box[0] - x0, box[1] - y0, box[2] - x0, box[3] - y0)
            window, valid = cut_window(frame.image, local)
            return estimator.update(window, marker_px, valid, palm_px)
        except ValueError:
            return HandPose(False)

    return process


# --- the loop's hand stage ----------------------------------------------------------------------

#: A hand moves to another RGB camera when its own has delivered no frame holding it for this many
#: frame periods (one missed frame is ordinary for a webcam; thesis Ch. 7).
SWITCH_AFTER_PERIODS = 1.5


@dataclass(frozen=True)
class HandJob:
    """One hand's window to estimate: the hand, the RGB frame (or its read-out region) and the
    newest hand-marker position, mm."""

    hand: str
    frame: Frame
    marker_mm: tuple


@dataclass(frozen=True)
class HandResult:
    """What the stage sends for a job: the pose's scalar figures, and the job's frame time."""

    hand: str
    camera: str
    index: int
    timestamp_s: float
    found: bool
    opening_width_px: float
    openness: float
    confidence: float


class HandEstimators:
    """One :func:`hand_pose_stage` per (hand, RGB camera): each learns its hand's skin in its view.

    Parameters
    ----------
    cameras : sequence of Camera
    params : HandPoseParameters, optional
    backend : str
        ``"colour"`` or ``"learned"`` (the session's ``hand_backend``).
    """

    def __init__(self, cameras, params: HandPoseParameters | None = None, backend: str = "colour"):
        self.cameras = {c.name: c for c in cameras}
        self.params = params
        self.backend = _checked_backend(backend)
        self.stages = {}

    def run(self, job: HandJob) -> HandResult:
        key = (job.hand, job.frame.camera)
        if key not in self.stages:
            self.stages[key] = hand_pose_stage(self.cameras[job.frame.camera], params=self.params,
                                               backend=self.backend)
        pose = self.stages[key](job.frame, job.marker_mm)
        found = bool(pose.found)
        return HandResult(job.hand, job.frame.camera, job.frame.index, job.frame.timestamp_s, found,
                          float(pose.opening_width_px) if found else 0.0,
                          float(pose.openness) if found else 0.0, float(pose.confidence) if found else 0.0)


def _checked_backend(backend):
    """The backend, or ValueError naming it; ImportError naming the extra when ``"learned"`` is
    not installed (before a worker process starts)."""
    if backend not in BACKENDS:
        raise ValueError(f"hand_backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "learned":
        from ..hand import LEARNED_EXTRA, learned_available

        if not learned_available():
            raise ImportError(f"hand_backend: the learned backend needs the optional extra: {LEARNED_EXTRA}")
    return backend


class InlineHandPose:
    """Runs each job at once in the loop's own thread (lockstep: every frame, deterministic)."""

    def __init__(self, cameras, params=None, backend: str = "colour"):
        self.estimators = HandEstimators(cameras, params, backend)
        self._done: list[HandResult] = []
        self.dropped = 0
        self.errors = 0

    def submit(self, job: HandJob) -> None:
        self._done.append((job, self.estimators.run(job)))

    def results(self) -> list[tuple]:
        """The (job, result) pairs done since the last call."""
        done, self._done = self._done, []
        return done

    def drain(self, timeout_s: float = 0.0) -> list[tuple]:
        return self.results()

    def close(self) -> None:
        pass


def _hand_process_main(connection, cameras, params, backend="colour"):
    """The hand-pose process: jobs in, results out, one at a time (the parent sends a job only when
    this process is idle, always the newest)."""
    estimators = HandEstimators(cameras, params, backend)
    connection.send("ready")
    while True:
        job = connection.recv()
        if job is None:
            break
        try:
            connection.send(estimators.run(job))
        except Exception as exc:  # one bad window is counted by the parent; the process goes on
            connection.send(f"{type(exc).__name__}: {exc}")


class HandPoseProcess:
    """Hand pose in its own process, so that the loop's two cores are both used (real time).

    The loop submits jobs as frames come; only the newest job per hand waits (an older one it
    replaces is dropped and counted), and the process is given the hand that has waited longest as
    soon as it is idle, so the latency never grows with a queue (the thesis' RGB tracker queued
    every position, 6.5). ``backend`` is the session's ``hand_backend`` (``"colour"`` or
    ``"learned"``), checked here, before the process starts.
    """

    def __init__(self, cameras, params=None, start_timeout_s: float = 120.0, backend: str = "colour"):
        import multiprocessing

        backend = _checked_backend(backend)
        context = multiprocessing.get_context("spawn")
        self._connection, child = context.Pipe()
        self.process = context.Process(target=_hand_process_main,
                                       args=(child, list(cameras), params, backend),
                                       name="hand-pose", daemon=True)
        self.process.start()
        child.close()
        # A fresh interpreter imports for seconds; a job sent before it reads would block the loop.
        if not self._connection.poll(start_timeout_s) or self._connection.recv() != "ready":
            self.process.terminate()
            raise RuntimeError(f"hand pose: the worker process did not start within {start_timeout_s:g} s")
        self._waiting: dict[str, HandJob] = {}
        self._order: list[str] = []
        self._busy: HandJob | None = None
        self.dropped = 0
        self.errors = 0
        self.last_error = None
        self._broken = False  # a send or receive cut mid-message: no more messages on the pipe

    def submit(self, job: HandJob) -> None:
        if job.hand in self._waiting:
            self.dropped += 1
        else:
            self._order.append(job.hand)
        self._waiting[job.hand] = job
        self._dispatch()

    def results(self, wait_s: float = 0.0) -> list[tuple]:
        """The (job, result) pairs done since the last call (waiting up to ``wait_s`` for one)."""
        out = []
        while self._busy is not None and not self._broken and self._connection.poll(wait_s):
            try:
                result = self._connection.recv()
            except BaseException:
                # Cut mid-message (Ctrl-C): the pipe no longer starts at a message boundary.
                self._broken = True
                raise
            job, self._busy = self._busy, None
            if isinstance(result, HandResult):
                out.append((job, result))
            else:
                self.errors += 1
                self.last_error = result
            self._dispatch()
            wait_s = 0.0
        return out

    def drain(self, timeout_s: float = 2.0) -> list[tuple]:
        """Every result still due (the job in flight and those waiting), up to ``timeout_s``."""
        import time

        end = time.monotonic() + timeout_s
        out = []
        while self._busy is not None and not self._broken and time.monotonic() < end:
            out.extend(self.results(wait_s=max(0.0, end - time.monotonic())))
        return out

    def close(self) -> None:
        if self._broken:
            self.process.terminate()
        try:
            self._connection.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.process.join(5.0)
        if self.process.is_alive():
            self.process.terminate()

    def _dispatch(self):
        if self._busy is not None or not self._order:
            return
        if self._broken:
            return
        hand = self._order.pop(0)
        self._busy = self._waiting.pop(hand)
        try:
            self._connection.send(self._busy)
        except BaseException:
            self._broken = True
            raise


class HandStage:
    """RGB frames and hand positions -> ``Hand:`` messages of both hands.

    Each hand is estimated from one RGB camera at a time: its own side's (the camera of the rig on
    the hand's side) while that camera's frames hold the hand, else the other; the window is the
    one around the newest hand-marker position (:func:`vreelab.hand.hand_window`), cut from the
    frame or from the region of it that was read out (``Frame.origin``).

    Parameters
    ----------
    cameras : sequence of Camera
        The RGB cameras (with poses).
    executor : InlineHandPose or HandPoseProcess
    hand_position : callable
        ``hand_position(hand)`` -> the newest marker position (3,) mm of that hand, or None.
    frame_period_s : float
        The RGB cameras' frame period, s (a hand changes camera after 1.5 of them without a frame).
    params : HandPoseParameters, optional
    on_job : callable, optional
        Called with each :class:`HandJob` whose result is sent (the recorder's ``hand_jobs.csv``).
    """

    name = "hand"

    def __init__(self, cameras, executor, hand_position: Callable, frame_period_s: float = 1 / 30,
                 params: HandPoseParameters | None = None, on_job: Callable | None = None):
        self.cameras = {c.name: c for c in cameras}
        self.executor = executor
        self.on_job = on_job
        self.hand_position = hand_position
        self.params = params or HandPoseParameters()
        self.switch_after_s = SWITCH_AFTER_PERIODS * frame_period_s
        self.active = {hand: self._preferred(hand) for hand in HAND_STREAMS}
        self.last_seen: dict[tuple, float] = {}  # (hand, camera) -> time of the newest frame holding it
        self.last_index: dict[str, tuple] = {}  # hand -> (camera, frame index) of its newest job

    def handles(self, event) -> bool:
        return getattr(event, "camera", None) in self.cameras

    def on_event(self, frame: Frame, outputs) -> None:
        camera = self.cameras[frame.camera]
        for hand in HAND_STREAMS:
            marker = self.hand_position(hand)
            if marker is None or not self._holds(camera, frame, marker):
                continue
            self.last_seen[(hand, camera.name)] = frame.timestamp_s
            active = self.active[hand]
            if camera.name != active and camera.name != self._preferred(hand):
                seen = self.last_seen.get((hand, active))
                if seen is not None and frame.timestamp_s - seen <= self.switch_after_s:
                    continue  # the hand's camera still holds it
            self.active[hand] = camera.name
            if self.last_index.get(hand) == (camera.name, frame.index):
                continue  # another read-out region of the same frame
            self.last_index[hand] = (camera.name, frame.index)
            self.executor.submit(HandJob(hand, frame, tuple(float(v) for v in marker)))
        self.poll(outputs)

    def poll(self, outputs) -> None:
        """Send the results that are ready (the loop calls this between events too)."""
        self._send(self.executor.results(), outputs)

    def finish(self, outputs) -> None:
        self._send(self.executor.drain(), outputs)

    def stop(self, outputs) -> None:
        """The end after Ctrl-C: the results already there, without waiting for the job in flight."""
        self._send(self.executor.results(), outputs)

    def _send(self, done, outputs):
        for job, result in done:
            if self.on_job is not None:
                self.on_job(job)
            outputs.send(HAND_STREAMS[result.hand], result.timestamp_s, width_px=result.opening_width_px,
                         openness=result.openness, confidence=result.confidence)

    def _preferred(self, hand):
        own = [name for name, camera in self.cameras.items() if camera.rig == hand]
        return own[0] if own else next(iter(self.cameras))

    def _holds(self, camera, frame, marker):
        """Whether the frame (or its read-out region) holds the centre of the hand's window."""
        try:
            box, _, _ = hand_window(camera, marker, self.params)
        except ValueError:
            return False
        cx, cy = 0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])
        x0, y0 = frame.origin
        height, width = frame.image.shape[:2]
        return x0 <= cx < x0 + width and y0 <= cy < y0 + height


class ReplayHandStage(HandStage):
    """The hand stage of a replay: each recorded frame gets the jobs the original run estimated on
    it (``hand_jobs.csv``: hand and marker position), so the replay's results are the original's."""

    def __init__(self, cameras, executor, jobs, on_job: Callable | None = None):
        super().__init__(cameras, executor, hand_position=lambda hand: None, on_job=on_job)
        self.jobs: dict[tuple, list] = {}
        for row in jobs.itertuples(index=False):
            key = (row.camera, int(row.index), int(row.origin_x), int(row.origin_y))
            marker = (float(row.marker_x_mm), float(row.marker_y_mm), float(row.marker_z_mm))
            self.jobs.setdefault(key, []).append((row.hand, marker))

    def on_event(self, frame: Frame, outputs) -> None:
        key = (frame.camera, frame.index, *(int(v) for v in frame.origin))
        for hand, marker in self.jobs.get(key, ()):
            self.executor.submit(HandJob(hand, frame, marker))
        self.poll(outputs)
