"""The live orientation stage: the inertial trackers' samples to the ``Quat:`` streams (thesis 5.2.3,
5.1.2).

A real tracker filters on its ESP8266 and sends its quaternion; a simulated tracker yields raw
samples, and this stage runs the firmware's sample loop for it (:class:`
vreelab.sources.firmware.FirmwareTracker`: the magnetometer calibration, the complementary
filter in float32, as the sketch computes it), so that the simulated trackers send what real ones
would. Each quaternion goes out on its tracker's stream (tracker ID -> limb from the session) at
the time the sample was taken; sensor to ENU unless the session stores an alignment.
"""

from __future__ import annotations

import numpy as np

from ..conventions import ORIENTATION_STREAMS
from ..sources import ImuSample
from ..sources.firmware import FirmwareTracker


class OrientationStage:
    """IMU samples -> ``Quat:`` messages.

    Parameters
    ----------
    tracker_ids : dict
        limb -> tracker ID (1-4).
    magnetometer : dict, optional
        tracker ID -> (hard_iron (3,) uT, soft_iron (3, 3)): the calibration the firmware of a
        simulated tracker applies.
    alignment : dict, optional
        tracker ID -> quaternion (4,) applied as ``q_align * q`` (sensor to ENU becomes sensor to
        wall).
    rate_hz : float
        The trackers' sample rate (the firmware's first dt).
    """

    name = "orientation"

    def __init__(self, tracker_ids: dict, magnetometer=None, alignment=None, rate_hz: float = 100.0):
        self.limbs = {int(i): limb for limb, i in tracker_ids.items()}
        self.magnetometer = dict(magnetometer or {})
        self.alignment = dict(alignment or {})
        self.rate_hz = rate_hz
        self.firmware: dict[int, FirmwareTracker] = {}
        self.unknown = 0  # samples of a tracker ID the session does not name
        self.latest: dict[int, tuple] = {}  # tracker ID -> (t, q sensor to ENU) of its newest sample

    def handles(self, event) -> bool:
        return isinstance(event, ImuSample)

    def on_event(self, sample: ImuSample, outputs) -> None:
        limb = self.limbs.get(int(sample.tracker))
        if limb is None:
            self.unknown += 1
            return
        q = sample.quaternion
        if q is None:
            q = self._firmware(sample.tracker).update(round(sample.timestamp_s * 1e6), sample.acc,
                                                      sample.gyr, sample.mag)
        elif sample.tracker in self.alignment:
            from ..rotations import quat_multiply

            q = quat_multiply(np.asarray(self.alignment[sample.tracker], float), np.asarray(q, float))
        outputs.send(ORIENTATION_STREAMS[limb], sample.timestamp_s, q=tuple(float(v) for v in q))
        self.latest[int(sample.tracker)] = (sample.timestamp_s, self._to_enu(sample.tracker, q))

    def warm_up(self, samples) -> int:
        """Run the firmware of simulated trackers over their samples from before the session (switched
        on, at rest), sending nothing: what a real tracker's filter has done by the time the loop
        starts. Returns the samples used."""
        used = 0
        for sample in samples:
            if sample.quaternion is None and int(sample.tracker) in self.limbs:
                self._firmware(sample.tracker).update(round(sample.timestamp_s * 1e6), sample.acc, sample.gyr,
                                                      sample.mag)
                used += 1
        return used

    def finish(self, outputs) -> None:
        pass

    def _to_enu(self, tracker: int, q) -> np.ndarray:
        """A sent quaternion as sensor to ENU (the session's alignment taken off again)."""
        q = np.asarray(q, float)
        if tracker not in self.alignment:
            return q
        from ..rotations import quat_conjugate, quat_multiply

        return quat_multiply(quat_conjugate(np.asarray(self.alignment[tracker], float)), q)

    def _firmware(self, tracker: int) -> FirmwareTracker:
        if tracker not in self.firmware:
            hard, soft = self.magnetometer.get(tracker, ((0.0, 0.0, 0.0), None))
            self.firmware[tracker] = FirmwareTracker(hard, soft, self.alignment.get(tracker), self.rate_hz)
        return self.firmware[tracker]
