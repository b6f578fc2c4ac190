"""The live loop's runtime parts: stages that run on streams of frames and samples (thesis 4.2, 5.2, 6.3).

So far the hand-pose worker (thesis 5.2.2, 6.5): a thread that always processes the newest RGB
frame with the newest hand-marker position, so that its latency does not grow with a queue.
It holds no maths of its own; the stages it calls live in the algorithm packages.
"""

from .hand import (
    HandPoseWorker,
    LatestValue,
    LiveResult,
    hand_pose_stage,
)

__all__ = [
    "HandPoseWorker",
    "LatestValue",
    "LiveResult",
    "hand_pose_stage",
]
