"""The thesis' reported results (Ch. 5, 6): the one place they are written down.

Light (no numpy): the command line's summaries read it as well as the experiments
(:mod:`vreelab.experiments.thesis` re-exports it).

Every table, figure and summary row that sets a vreelab figure beside the thesis' reads the
thesis' value from :data:`THESIS`; none is retyped elsewhere. They are references to compare
with, never targets the simulator is tuned to (design: "Honest figures").
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Reference:
    """One result as the thesis reports it.

    Attributes
    ----------
    section : str
        Where the thesis reports it, e.g. ``"6.2.2, Fig. 6.3"``.
    what : str
        What was measured, in the thesis' terms.
    value : float, tuple of float or None
        The number(s); a tuple is per axis (x, y, z of the world frame). None where the thesis
        reports no number (a qualitative observation).
    unit : str
        The unit of ``value``.
    text : str
        The result as the thesis states it (its "±" kept: it does not say what it means).
    """

    section: str
    what: str
    value: float | tuple | None
    unit: str
    text: str


THESIS = {
    "calibration_view_error": Reference(
        "5.1.1, Fig. 5.7, 5.8", "views removed from the intrinsic calibration", 1.0, "px",
        "images with a mean reprojection error above 1 px removed"),
    "rig_distance": Reference(
        "6.2.1", "mean distance between the two rigs' positions of a resting marker", 3.2, "mm",
        "mean 3.2 mm (±1.6 mm)"),
    "rig_distance_depth": Reference(
        "6.2.1", "the rigs' disagreement in depth (z)", 2.6, "mm", "depth 2.6 mm"),
    "rig_distance_plane": Reference(
        "6.2.1", "the rigs' disagreement horizontally and vertically (x, y)", 1.4, "mm",
        "horizontal/vertical 1.4 mm"),
    "resting_jitter": Reference(
        "6.2.2, Fig. 6.3", "jitter of a resting marker over 60 s, per axis", (0.4, 0.26, 0.75), "mm",
        "±0.4 / 0.26 / 0.75 mm (x / y / z)"),
    "resting_jitter_3d": Reference(
        "6.2.2, Fig. 6.3", "jitter of a resting marker over 60 s, 3-D", 0.8, "mm", "3-D ±0.8 mm"),
    "resting_bins": Reference(
        "6.2.2, Fig. 6.3", "distinct values per axis of a resting marker's position", 3.0, "values",
        "values in 2-3 discrete bins"),
    "platform": Reference(
        "6.1, Fig. 6.5-6.7", "a marker on the rotating platform, horizontal and vertical circles", None, "",
        "depth jitter visible in the horizontal circle"),
    "orientation_jitter": Reference(
        "6.2.3, Fig. 6.8", "orientation jitter of a resting tracker, per axis", (0.25, 1.15, 0.44), "deg",
        "±0.25 / 1.15 / 0.44 deg"),
    "orientation_rotating": Reference(
        "6.2.3, Fig. 6.9, 6.10", "orientation of a rotating tracker near electronics", None, "",
        "the heading drifts with magnetic disturbances while rotating"),
    "position_rate": Reference(
        "6.3.1", "update rate of the position streams", 60.0, "Hz", "30 fps cameras -> 60 Hz positions"),
    "orientation_rate": Reference(
        "6.3.1", "update rate of the orientation streams", 75.0, "Hz", "75 Hz orientations"),
    "frame_latency": Reference(
        "6.3.2", "processing time of one frame set, capture to transmission", 7.5, "ms", "7.5 ms per frame"),
    "blob_latency": Reference(
        "6.3.2", "blob detection's share of a frame set", 6.0, "ms", "blob detection 6 ms"),
    "dead_zone": Reference(
        "6.4.1, Fig. 6.12", "width of the dead zone in front of the torso, centred climber", 1.0 / 3.0,
        "shoulder widths", "about 1/3 of the shoulder width"),
    "packet_rate": Reference(
        "6.4.2", "datagrams per second of one 6DoF tracker over WiFi", 60.0, "Hz", "60 packets/s"),
    "packets_sent": Reference(
        "6.4.2", "datagrams sent of one tracker in 10 min", 36000.0, "datagrams", "36,000 sent in 10 min"),
    "packet_loss": Reference(
        "6.4.2", "datagrams lost of one tracker's 60 packets/s over 10 min (36,000 sent)", 0.0, "datagrams",
        "36,000 sent, 0 lost"),
    "hand_fingertips": Reference(
        "6.5", "fingertips found on an open hand", 3.0, "fingertips",
        "at least three fingertips recognised most of the time"),
    "hand_latency": Reference(
        "6.5", "latency of the hand-pose estimation after one minute", 1.0, "s",
        "not real-time: latency above 1 s after 1 min"),
    # The HTC Vive, the thesis' reference system (2.2.3, 6.3.1, quoting [37]): not measured by the thesis.
    "vive_accuracy": Reference(
        "2.2.3, 6.2.1", "the HTC Vive's accuracy as published [37]", 1.0, "mm",
        "HTC Vive: accuracy ±1 mm [37]"),
    "vive_precision": Reference(
        "2.2.3, 6.2.2", "the HTC Vive's precision as published [37]", 0.15, "mm",
        "HTC Vive: precision ±0.15 mm [37]"),
    "vive_latency": Reference(
        "2.2.3", "the HTC Vive's latency as published [37]", 1.0, "ms", "HTC Vive: latency 1 ms [37]"),
    "vive_update_rate": Reference(
        "2.2.3", "the HTC Vive's update rate as published [37] (its IMU between laser sweeps)", 1000.0, "Hz",
        "HTC Vive: update rate over 1,000 Hz [37]"),
    "vive_rate": Reference(
        "6.3.1", "update rate of the HTC Vive's controller [37]", 366.0, "Hz",
        "HTC Vive controller: 366 Hz [37]"),
}


def thesis_text(key: str) -> str:
    """The thesis' result ``key`` as it states it, with its section: ``"3-D ±0.8 mm (6.2.2)"``."""
    reference = THESIS[key]
    return f"{reference.text} ({reference.section})"
