"""The simulated climbing wall, the embedded default when no camera or IMU is attached.

It stands in for the thesis' setup: the tracking scenario (4.1.1), the hardware (5.1) and the
experiments' scenes (6.1).

``params`` (every physical parameter with its source), ``wall`` (room, rigs, cameras),
``timing`` (unsynchronised frame times, jitter, drops), ``markers`` and ``render`` (the IR
frames: spots, noise, interference, rolling shutter), ``boards`` (calibration boards as seen
by the cameras), ``climber`` (a body of simple solids with wrist and foot markers), ``hand``
(the RGB view of a hand in ten Monk skin tones), ``imu`` (the tracker's gyroscope,
accelerometer and magnetometer) and ``scenes`` (the experiments by name). The frames of a
scene as a source are :class:`vreelab.sources.SimulatedWall`.
"""

from .boards import PlanarTexture, checkerboard_texture, render_texture, wall_board_texture
from .climber import BodyDimensions, Climber, MotionParameters, Move, Solids, occluded
from .hand import HandMotion, HandRenderer, HandState, HandTruth, climber_hands, hand_parts
from .imu import (
    IMU_SCENES,
    ImuRecording,
    MagneticDisturbance,
    body_rates,
    climber_lever_arms,
    climber_motions,
    climber_mounts,
    earth_field,
    imu_scene,
    limb_frames,
    noise_density,
    resting_motion,
    rotating_motion,
    simulate_imu,
    tracker_poses,
    tumbling_motion,
    wall_to_enu,
)
from .markers import apparent_radius_px, spot_profile
from .params import (
    MONK_SKIN_TONES_SRGB,
    BoardImaging,
    CameraModel,
    HandImaging,
    ImuModel,
    Interference,
    Layout,
    MarkerOptics,
    Platform,
    SensorNoise,
    SimParameters,
    Timing,
    Wand,
)
from .render import IRRenderer, StaticSpot, random_interference
from .scenes import SCENES, Scene, build_scene, checkerboard_poses
from .timing import FrameSchedule, frame_schedule
from .wall import IR_CAMERA_NAMES, KNOCK_AXES, RGB_CAMERA_NAMES, Knock, SimCamera, build_cameras

__all__ = [
    "IMU_SCENES",
    "IR_CAMERA_NAMES",
    "KNOCK_AXES",
    "MONK_SKIN_TONES_SRGB",
    "RGB_CAMERA_NAMES",
    "SCENES",
    "BoardImaging",
    "BodyDimensions",
    "CameraModel",
    "Climber",
    "FrameSchedule",
    "HandImaging",
    "HandMotion",
    "HandRenderer",
    "HandState",
    "HandTruth",
    "IRRenderer",
    "ImuModel",
    "ImuRecording",
    "Interference",
    "Knock",
    "Layout",
    "MagneticDisturbance",
    "MarkerOptics",
    "MotionParameters",
    "Move",
    "PlanarTexture",
    "Platform",
    "Scene",
    "SensorNoise",
    "SimCamera",
    "SimParameters",
    "Solids",
    "StaticSpot",
    "Timing",
    "Wand",
    "apparent_radius_px",
    "body_rates",
    "build_cameras",
    "build_scene",
    "checkerboard_poses",
    "checkerboard_texture",
    "climber_hands",
    "climber_lever_arms",
    "climber_motions",
    "climber_mounts",
    "earth_field",
    "frame_schedule",
    "hand_parts",
    "imu_scene",
    "limb_frames",
    "noise_density",
    "occluded",
    "random_interference",
    "render_texture",
    "resting_motion",
    "rotating_motion",
    "simulate_imu",
    "spot_profile",
    "tracker_poses",
    "tumbling_motion",
    "wall_board_texture",
    "wall_to_enu",
]
