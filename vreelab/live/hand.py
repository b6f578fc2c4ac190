"""The live hand-pose component: always the newest frame with the newest hand position.

The thesis' RGB tracker queued every hand position it received and worked
through the queue, so its latency grew with every frame (6.5, footnote 4: over
a second after a minute). Here a worker thread keeps only the latest value of
each input: a new RGB frame replaces one that is still waiting (it is counted
as dropped), and a frame is processed with the newest marker position. The
latency of each result is measured from the RGB frame's capture time.

The worker does no maths: it calls a ``process(frame, marker)`` function, for
example :func:`hand_pose_stage` (window selection and
:class:`vreelab.hand.HandPoseEstimator`). Frames are :class:`vreelab.sources.Frame`: an RGB
frame, or the window of it that was read out (``origin``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..hand import HandPoseEstimator, HandPoseParameters, cut_window, hand_window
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
                    params: HandPoseParameters | None = None) -> Callable:
    """The live stage for one hand: window around the projected marker, then the estimator.

    Returns
    -------
    callable
        ``process(frame: Frame, marker_mm)`` -> HandPose (no hand when there is no marker
        yet or its window misses the frame).
    """
    from ..hand import HandPose

    estimator = estimator or HandPoseEstimator(params)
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
