"""Runs of the thesis experiments on the simulated wall, shared by notebooks and evaluation scripts.

Each function runs the same stages as the live trackers (:mod:`vreelab.pipeline`)
on a scene of :mod:`vreelab.sim` and returns plain arrays; the figures and
tables are made by the callers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .blobs import detect_blobs
from .masks import interference_mask
from .pipeline import TrackerParameters, exposure_time, locate_frame_set, pair_frames


def interference_masks(seed: int, params=None, seconds: float = 1.0) -> dict:
    """The thesis' interference masks of every IR camera, from the empty scene of ``seed``."""
    from .sim.source import SimulatedWall

    empty = SimulatedWall("empty", seconds=seconds, seed=seed, params=params)
    return {c.name: interference_mask(empty.frames([c.name])) for c in empty.ir_cameras}


def resting_marker(seconds: float, seed: int = 0, params=None, centroid: str = "weighted") -> dict:
    """The resting-marker experiment (thesis 6.2.1 accuracy, 6.2.2 precision).

    Every frame set (frames paired by time, the thesis' way) is located by each
    rig on its own, as the thesis' two rigs did.

    Returns
    -------
    dict
        ``truth`` (3,) mm; per rig (``"left"``, ``"right"``): ``points`` (N, 3) mm (NaN
        where the rig found no marker) and ``t`` (N,) s; ``blob_xy``: per camera the
        marker's centroid in every frame (F, 2) px; ``cameras``.
    """
    from .sim.source import SimulatedWall

    wall = SimulatedWall("resting-marker", seconds=seconds, seed=seed, params=params)
    masks = interference_masks(seed, params)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    tracker = TrackerParameters(blob_options={"centroid": centroid})
    rigs = {rig: [c for c in cameras if c.rig == rig] for rig in ("left", "right")}
    out = {rig: {"points": [], "t": []} for rig in rigs}
    blob_xy = {c.name: [] for c in cameras}
    by_name = {c.name: c for c in cameras}
    for frame_set in pair_frames(wall.frames(), list(by_name), tracker.pairing_tolerance_s):
        for name, frame in frame_set.items():
            blobs = detect_blobs(frame.image, mask=masks[name], centroid=centroid)
            if len(blobs) == 1:
                blob_xy[name].append(blobs.xy[0])
        for rig, rig_cameras in rigs.items():
            subset = {c.name: frame_set[c.name] for c in rig_cameras if c.name in frame_set}
            if len(subset) < 2:
                continue
            found = locate_frame_set(rig_cameras, subset, masks, tracker)
            times = [float(exposure_time(by_name[n], f.timestamp_s, [[0.0, 0.0]])[0])
                     for n, f in subset.items()]
            out[rig]["t"].append(float(np.mean(times)))
            out[rig]["points"].append(found.points[0] if len(found) else np.full(3, np.nan))
    result = {"truth": wall.marker_positions([0.0])[0, 0], "cameras": cameras,
              "blob_xy": {k: np.array(v).reshape(-1, 2) for k, v in blob_xy.items()}}
    for rig in rigs:
        result[rig] = {"points": np.array(out[rig]["points"]).reshape(-1, 3),
                       "t": np.array(out[rig]["t"])}
    return result


def noise_variants(params=None, factors=(0.5, 1.0, 2.0)) -> dict:
    """The simulator's parameters at scaled sensor noise (the design's sensitivity check)."""
    from .sim.params import SimParams

    params = params or SimParams()
    return {factor: params.with_noise_scale(factor) if factor != 1.0 else replace(params)
            for factor in factors}
