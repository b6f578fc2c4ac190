"""The live run's summary: per stream rate, latency, tracked fraction and (on the simulator) error
against truth; per stage time; per camera frames and drops (design: the ``track`` JSON object;
thesis 6.3: 60 Hz positions, 75 Hz orientations, 7.5 ms per frame).

Latency is the send time minus the measurement's time (``t_us``), both on the loop's clock: in
real time, capture (the frame's host timestamp, the IMU sample's time) to datagram; in lockstep,
how long the stage's output waits for later input (the tracker's reorder margin), with no
processing time.
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import (
    FLAGS,
    HAND_STREAMS,
    HANDS,
    LIMBS,
    MEASURED,
    ORIENTATION_STREAMS,
    POSE_STREAMS,
    POSITION_STREAMS,
    PREDICTED,
)
from ..metrics import error_statistics
from ..rotations import quat_multiply


def _percentiles_ms(values_s) -> dict:
    if not len(values_s):
        return {"p50": None, "p99": None}
    values = 1000.0 * np.asarray(values_s, float)
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}


def _angle_deg(q, truth):
    """Angle of q_true^-1 * q per row, degrees."""
    conj = truth * np.array([1.0, -1.0, -1.0, -1.0])
    d = quat_multiply(conj, q)
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(d[:, 0]), 0.0, 1.0)))


def summarize(log: dict, counts, seconds: float, output_times=None, truth=None,
              truth_offset_s: float = 0.0, settle_s: float = 0.5) -> dict:
    """The ``streams`` part of the ``track`` object.

    Parameters
    ----------
    log : dict
        stream -> list of :class:`vreelab.live.outputs.SentMessage` (``OutputStreams.log``).
    counts : LoopCounts
    seconds : float
        The run's duration, s (rates are messages per second of it).
    output_times : array_like, optional
        The position tracker's output times, s (the tracked fraction's denominator: the outputs at
        which a limb was sent, of all after the settling time).
    truth : optional
        On the simulator: ``marker_positions(t)``, ``orientations(t)``, ``hand_openness(t)`` on its
        own clock.
    truth_offset_s : float
        The loop's clock minus the truth's.
    settle_s : float
        Messages measured within this time of the first event are left out of the errors and the
        tracked fraction (the filters' start).
    """
    start = (counts.first_s or 0.0) + settle_s
    ticks = None if output_times is None else np.asarray(output_times, float)
    ticks = None if ticks is None else ticks[ticks > start]
    views = None
    if truth is not None and ticks is not None and len(ticks) and hasattr(truth, "marker_views"):
        views = truth.marker_views(ticks - truth_offset_s)
    streams = {}
    for k, limb in enumerate(LIMBS):
        stream = POSITION_STREAMS[limb]
        messages = log.get(stream, [])
        entry = _common(messages, seconds)
        settled = [m for m in messages if m.t_s > start]
        if ticks is not None and len(ticks):
            entry["tracked_fraction"] = min(1.0, len(settled) / len(ticks))
        if views is not None:
            # The dead zones: what the cameras could see at all (one camera keeps a track, two start one).
            entry["visible_fraction"] = float(np.mean(views[:, k] >= 1))
        predicted = sum(m.fields["flag"] == FLAGS[PREDICTED] for m in settled)
        entry["predicted_fraction"] = predicted / len(settled) if settled else None
        if truth is not None and settled:
            t = np.array([m.t_s for m in settled]) - truth_offset_s
            xyz = np.array([m.fields["xyz"] for m in settled])
            true = truth.marker_positions(t)[:, k]
            stats = error_statistics(xyz, true)
            entry["error_mm"] = {"rms": stats["rms_mm"], "p95": stats["p95_mm"]}
            # Apart: the outputs measured since the previous one, and those only predicted (between
            # frames, and coasting into an occlusion for up to the filter's max_prediction_s).
            parts = ((FLAGS[MEASURED], "measured_error_mm"), (FLAGS[PREDICTED], "predicted_error_mm"))
            for flag, key in parts:
                chosen = np.array([m.fields["flag"] == flag for m in settled])
                if chosen.any():
                    part = error_statistics(xyz[chosen], true[chosen])
                    entry[key] = {"rms": part["rms_mm"], "p95": part["p95_mm"]}
        streams[stream] = entry
    for k, limb in enumerate(LIMBS):
        stream = ORIENTATION_STREAMS[limb]
        messages = log.get(stream, [])
        entry = _common(messages, seconds)
        settled = [m for m in messages if m.t_s > start]
        if truth is not None and settled:
            t = np.array([m.t_s for m in settled]) - truth_offset_s
            q = np.array([m.fields["q"] for m in settled])
            angle = _angle_deg(q, truth.orientations(t)[:, k])
            entry["error_deg"] = {"rms": float(np.sqrt(np.mean(angle ** 2))),
                                  "p95": float(np.percentile(angle, 95))}
        streams[stream] = entry
    for k, limb in enumerate(LIMBS):
        stream = POSE_STREAMS[limb]
        messages = log.get(stream, [])
        if not messages:
            continue  # no fusion in this run, or this tracker never started
        entry = _common(messages, seconds)
        settled = [m for m in messages if m.t_s > start]
        predicted = sum(m.fields["flag"] == FLAGS[PREDICTED] for m in settled)
        entry["predicted_fraction"] = predicted / len(settled) if settled else None
        if truth is not None and settled:
            t = np.array([m.t_s for m in settled]) - truth_offset_s
            xyz = np.array([m.fields["xyz"] for m in settled])
            stats = error_statistics(xyz, truth.marker_positions(t)[:, k])
            entry["error_mm"] = {"rms": stats["rms_mm"], "p95": stats["p95_mm"]}
            to_world = getattr(truth, "enu_to_world", None)
            if to_world is not None:
                true_q = quat_multiply(np.asarray(to_world, float), truth.orientations(t)[:, k])
                angle = _angle_deg(np.array([m.fields["q"] for m in settled]), true_q)
                entry["error_deg"] = {"rms": float(np.sqrt(np.mean(angle ** 2))),
                                      "p95": float(np.percentile(angle, 95))}
        streams[stream] = entry
    for h, hand in enumerate(HANDS):
        stream = HAND_STREAMS[hand]
        messages = log.get(stream, [])
        entry = _common(messages, seconds)
        settled = [m for m in messages if m.t_s > start]
        if settled:
            entry["found_fraction"] = float(np.mean([m.fields["confidence"] > 0 for m in settled]))
        found = [m for m in settled if m.fields["confidence"] > 0]
        if truth is not None and found:
            t = np.array([m.t_s for m in found]) - truth_offset_s
            error = np.array([m.fields["openness"] for m in found]) - truth.hand_openness(t)[:, h]
            entry["openness_error"] = {"rms": float(np.sqrt(np.mean(error ** 2))),
                                       "mean_abs": float(np.mean(np.abs(error)))}
        streams[stream] = entry
    return streams


def _common(messages, seconds) -> dict:
    latency = [m.sent_s - m.t_s for m in messages]
    return {"messages": len(messages), "rate_hz": len(messages) / seconds if seconds > 0 else math.nan,
            "latency_ms": _percentiles_ms(latency)}
