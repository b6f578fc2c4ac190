"""The live loop's runtime parts: stages that run on streams of frames and samples (thesis 4.2, 5.2, 6.3).

So far ``hand``, the hand-pose worker (thesis 5.2.2, 6.5): a thread that always processes the
newest RGB frame with the newest hand-marker position, so that its latency does not grow with a
queue; and ``timing``, the stage timer (thesis 6.3.2) that the trackers take as a hook, so that
no algorithm keeps a clock. Neither holds maths of its own; the stages they call live in the
algorithm packages.
"""

from .hand import (
    HandPoseWorker,
    LatestValue,
    LiveResult,
    hand_pose_stage,
)
from .timing import StageTimer

__all__ = [
    "HandPoseWorker",
    "LatestValue",
    "LiveResult",
    "StageTimer",
    "hand_pose_stage",
]
