"""The trackers' saved state: a restart continues exactly where the tracker stopped."""

import json

import numpy as np
import pytest

from vreelab.camera import frame_time
from vreelab.live import StageTimer
from vreelab.optical import AsyncTracker, PairedTracker, pair_frames
from vreelab.sources import SimulatedWall


def assert_same_outputs(got, expected):
    assert len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        assert a.t == b.t and a.flags == b.flags
        np.testing.assert_array_equal(a.positions, b.positions)


def restored(tracker, cameras):
    """A fresh tracker of the same kind and cameras, continued from ``tracker``'s state through JSON."""
    return type(tracker)(cameras).from_state(json.loads(json.dumps(tracker.state())))


def test_both_trackers_continue_exactly_from_a_saved_state():
    """One pass over 1.5 s of the climber: each tracker runs uninterrupted beside a copy that is
    saved half-way and restored into a fresh tracker."""
    wall = SimulatedWall("climber", seconds=1.5, seed=1)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    by_name = {c.name: c for c in cameras}
    tolerance_s = PairedTracker(cameras).params.pairing_tolerance_s
    cut_s = 0.75
    # The uninterrupted trackers are timed, the others not: timing the stages changes no result.
    whole = {"async": AsyncTracker(cameras, timer=StageTimer()),
             "paired": PairedTracker(cameras, timer=StageTimer())}
    split = {"async": AsyncTracker(cameras), "paired": PairedTracker(cameras)}
    outputs = {kind: {"whole": [], "split": []} for kind in whole}
    restarted = set()

    def step(kind, item, t):
        # The asynchronous tracker is cut while it holds observations back for time order.
        if t >= cut_s and kind not in restarted and (kind == "paired" or split[kind].state()["pending"]):
            split[kind] = restored(split[kind], cameras)
            restarted.add(kind)
        outputs[kind]["whole"].extend(whole[kind].update(item))
        outputs[kind]["split"].extend(split[kind].update(item))

    def frames():
        for frame in wall.frames():
            step("async", frame, frame.timestamp_s)
            yield frame

    def taken(frame):
        return frame_time(by_name[frame.camera], frame.timestamp_s)

    for frame_set in pair_frames(frames(), list(by_name), tolerance_s, taken):
        step("paired", frame_set, min(f.timestamp_s for f in frame_set.values()))
    outputs["async"]["whole"].extend(whole["async"].flush())
    outputs["async"]["split"].extend(split["async"].flush())
    assert restarted == {"async", "paired"}
    for kind, run in outputs.items():
        assert_same_outputs(run["split"], run["whole"])
        assert any("M" in o.flags for o in run["whole"] if o.t > cut_s + 0.1), kind  # tracked after the cut
    stages = {"blobs", "correspondence", "allocation", "kalman"}
    assert set(whole["paired"].timer.summary()) == stages == set(whole["async"].timer.summary())
    n_sets = whole["paired"].timer.summary()["allocation"]["n"]
    assert n_sets == whole["paired"].timer.summary()["blobs"]["n"] > 0
    assert split["paired"].timer.summary() == {} == split["async"].timer.summary()


def test_a_tracker_state_is_checked():
    wall = SimulatedWall("climber", seconds=0.2, seed=1)
    cameras = [c for c in wall.cameras if c.role == "ir"]
    with pytest.raises(ValueError, match="allocator"):
        PairedTracker(cameras).from_state({"last_t": None})
    with pytest.raises(ValueError, match="pool"):
        AsyncTracker(cameras).from_state({"allocator": {}, "pending": [], "now": None})
