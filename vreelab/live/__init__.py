"""The live tracking loop."""

from .hand import (
    LatestValue,
    RgbFrame,
    LiveResult,
    HandPoseWorker,
    hand_pose_stage,
)

__all__ = [
    "HandPoseWorker",
    "LatestValue",
    "LiveResult",
    "RgbFrame",
    "hand_pose_stage",
]
