"""The live tracking loop."""

from .hand import (
    HandPoseWorker,
    LatestValue,
    LiveResult,
    RgbFrame,
    hand_pose_stage,
)

__all__ = [
    "HandPoseWorker",
    "LatestValue",
    "LiveResult",
    "RgbFrame",
    "hand_pose_stage",
]
