"""The live position stage: IR frames through the optical tracker to the ``Pos:`` streams (thesis
5.2.1, Fig. 4.4).

Each IR frame goes to the tracker as it comes (:class:`vreelab.optical.AsyncTracker`: masks,
blobs, correspondence, allocation, Kalman); the tracker answers with the limbs at its output
times, twice the camera rate (the thesis' 60 Hz from 30 fps: ``M`` where the limb was measured
since the previous output, ``P`` where it was predicted), and every limb that is not lost goes out
on its stream. The newest position of each hand feeds the hand-pose stage. With a moved-camera
check (:class:`vreelab.optical.CameraMotionMonitor`), every camera's residuals on the tracked
markers go to it, and a camera it flags is reported (the status board turns it red).
"""

from __future__ import annotations

import numpy as np

from ..conventions import FLAGS, LIMBS, LOST, MEASURED, POSITION_STREAMS


class PositionStage:
    """IR frames -> the tracker -> ``Pos:`` messages.

    Parameters
    ----------
    tracker : AsyncTracker
        Built with an output period (``output_period_s``), so that its outputs are the stream's.
    monitor : CameraMotionMonitor, optional
        Takes the tracker's residuals (its ``on_residual``).
    on_moved : callable, optional
        ``on_moved(camera, t_s)`` when the monitor flags a camera as moved.
    """

    name = "optical"

    def __init__(self, tracker, monitor=None, on_moved=None):
        self.tracker = tracker
        self.cameras = set(tracker.cameras)
        self.latest = {}  # limb -> (t, xyz): the newest position sent
        # Called on_fix(limb, t, xyz (3,) mm, std (3,) mm) for every measured ('M') output: the
        # fusion stage's optical fixes.
        self.fix_listeners = []
        # Called on_observation(limb, t, camera, uv (2,) px) for every blob the tracker's filter of
        # the limb takes (the fusion stage's self-alignment fits its trajectory to them).
        self.observation_listeners = []
        tracker.on_observation = self._observation
        self.monitor = monitor
        self.on_moved = on_moved
        if monitor is not None:
            tracker.on_residual = self._residual

    def _residual(self, t, camera, limb, residual):
        if self.monitor.update(t, camera, residual) and self.on_moved is not None:
            self.on_moved(camera, t)

    def _observation(self, t, camera, limb, uv):
        for listener in self.observation_listeners:
            listener(LIMBS[limb], t, camera, uv)

    def handles(self, event) -> bool:
        return getattr(event, "camera", None) in self.cameras

    def on_event(self, frame, outputs) -> None:
        xy = getattr(frame, "xy", None)  # a camera node's detections: the frame's blobs, no image
        if xy is None:
            self._send(self.tracker.update(frame), outputs)
        else:
            self._send(self.tracker.observe(frame.camera, frame.index, frame.timestamp_s, xy), outputs)

    def finish(self, outputs) -> None:
        """The outputs still held (the tracker's reorder margin) at the end of a run."""
        self._send(self.tracker.flush(), outputs)

    def _send(self, results, outputs):
        for result in results:
            for k, limb in enumerate(LIMBS):
                flag = result.flags[k]
                if flag == FLAGS[LOST] or not np.all(np.isfinite(result.positions[k])):
                    continue
                xyz = tuple(float(v) for v in result.positions[k])
                outputs.send(POSITION_STREAMS[limb], result.t, xyz=xyz, flag=flag)
                self.latest[limb] = (result.t, np.array(xyz))
                if flag == FLAGS[MEASURED] and result.position_std is not None:
                    for listener in self.fix_listeners:
                        listener(limb, result.t, self.latest[limb][1], result.position_std[k])
