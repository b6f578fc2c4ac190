"""Alignment of the trackers' orientations to the wall and the limbs (thesis 5.2.3, 5.3).

The ``Quat:`` stream is sensor to East-North-Up; the game engine needs each
limb's orientation in the wall frame (x right, y up, z out of the wall). Two
rotations per session bridge the gap, both measured with the trackers
themselves and stored with the session:

1. **ENU to wall** (one per wall): a tracker is held flat against the wall
   board, its underside on the board, its x edge along the board's top edge
   pointing right, for about two seconds. Its sensor frame is then the wall
   frame, so ``enu_to_wall = conj(mean(q))`` (:func:`wall_rotation_from_edge`;
   ``level=True`` trusts that the wall is vertical and keeps only its heading).
   The tracker's enclosure is taken to carry the sensor's axes (x along its
   long edge, z out of its top).
2. **sensor to limb** (one per tracker): the climber stands in a T-pose
   facing the wall (arms straight out to the sides, palms towards the wall,
   feet flat, pointing at the wall) for about two seconds; the limb's
   orientation in the wall frame is then known (:data:`T_POSE`), so
   ``sensor_to_limb = conj(T_POSE[limb]) * enu_to_wall * mean(q)``
   (:func:`mount_rotation_from_tpose`).

Then ``limb_to_wall = enu_to_wall * q * conj(sensor_to_limb)``
(:func:`limb_orientations`). Limb frames: hands x along the forearm towards
the hand, z out of the back of the wrist (where the tracker sits); feet x from
heel to toe, z up from the sole; y = z x x.

Quaternions are (w, x, y, z); ``a_to_b`` turns vectors of frame a into frame b.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .._json import parse_json
from ..conventions import LIMBS
from ..rotations import (
    quat_conjugate,
    quat_from_matrix,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
)

ALIGNMENT_VERSION = 1


def _limb_quat(x, z):
    x, z = np.asarray(x, float), np.asarray(z, float)
    return quat_from_matrix(np.stack([x, np.cross(z, x), z], axis=1))


#: Limb-to-wall orientations in the T-pose facing the wall (the climber's left is the wall's -x).
T_POSE = {
    "left_hand": _limb_quat([-1, 0, 0], [0, 0, 1]),
    "right_hand": _limb_quat([1, 0, 0], [0, 0, 1]),
    "left_foot": _limb_quat([0, 0, -1], [0, 1, 0]),
    "right_foot": _limb_quat([0, 0, -1], [0, 1, 0]),
}


def _check_quats(q, name):
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0 or not np.all(np.isfinite(q)):
        raise ValueError(f"{name}: expected finite quaternions of shape (N, 4), N >= 1")
    return q


def wall_rotation_from_edge(q_sensor_to_enu, level: bool = False) -> np.ndarray:
    """ENU-to-wall rotation (4,) from a tracker held flat against the wall board's edge.

    Parameters
    ----------
    q_sensor_to_enu : array_like of shape (N, 4), the filter's output while held
    level : bool
        True: the wall is taken as vertical, only its heading is measured (the wall's y is
        ENU's up exactly).
    """
    wall_to_enu = quat_mean(_check_quats(q_sensor_to_enu, "q_sensor_to_enu"))
    if level:
        normal = quat_to_matrix(wall_to_enu)[:, 2]
        horizontal = np.array([normal[0], normal[1], 0.0])
        if np.linalg.norm(horizontal) < 1e-3:
            raise ValueError("q_sensor_to_enu: the tracker's z axis points up, not out of a wall")
        z = horizontal / np.linalg.norm(horizontal)
        y = np.array([0.0, 0.0, 1.0])
        wall_to_enu = quat_from_matrix(np.stack([np.cross(y, z), y, z], axis=1))
    return quat_normalize(quat_conjugate(wall_to_enu))


def mount_rotation_from_tpose(q_sensor_to_enu, enu_to_wall, limb: str) -> np.ndarray:
    """Sensor-to-limb rotation (4,) of one tracker from samples (N, 4) taken in the T-pose."""
    if limb not in T_POSE:
        raise ValueError(f"limb: expected one of {', '.join(LIMBS)}, got {limb!r}")
    q = quat_mean(_check_quats(q_sensor_to_enu, "q_sensor_to_enu"))
    return quat_normalize(quat_multiply(quat_conjugate(T_POSE[limb]), quat_multiply(enu_to_wall, q)))


def limb_orientations(q_sensor_to_enu, enu_to_wall, sensor_to_limb) -> np.ndarray:
    """Limb-to-wall orientations (..., 4) from the stream's sensor-to-ENU quaternions (..., 4)."""
    q = quat_multiply(enu_to_wall, quat_multiply(q_sensor_to_enu, quat_conjugate(sensor_to_limb)))
    return quat_normalize(q)


@dataclass(frozen=True)
class Alignment:
    """The session's alignment: ENU to wall, and each tracker's sensor-to-limb rotation."""

    enu_to_wall: np.ndarray
    sensor_to_limb: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "enu_to_wall", _unit_quat(self.enu_to_wall, "enu_to_wall"))
        mounts = {}
        for limb, q in self.sensor_to_limb.items():
            if limb not in LIMBS:
                raise ValueError(f"sensor_to_limb: unknown limb {limb!r} (known: {', '.join(LIMBS)})")
            mounts[limb] = _unit_quat(q, f"sensor_to_limb.{limb}")
        object.__setattr__(self, "sensor_to_limb", mounts)

    def apply(self, limb: str, q_sensor_to_enu) -> np.ndarray:
        """Limb-to-wall orientations (..., 4) of one tracker's stream."""
        if limb not in self.sensor_to_limb:
            raise ValueError(f"limb: no sensor-to-limb rotation stored for {limb!r}")
        return limb_orientations(q_sensor_to_enu, self.enu_to_wall, self.sensor_to_limb[limb])

    def to_dict(self) -> dict:
        """The alignment as plain JSON data (the file's content)."""
        mounts = {k: v.tolist() for k, v in self.sensor_to_limb.items()}
        return {"version": ALIGNMENT_VERSION, "kind": "alignment",
                "convention": "limb_to_wall = enu_to_wall * q_sensor_to_enu "
                              "* conj(sensor_to_limb); quaternions w x y z",
                "enu_to_wall": self.enu_to_wall.tolist(), "sensor_to_limb": mounts}

    def to_json(self) -> str:
        """The alignment file's text, :meth:`to_dict` as indented JSON."""
        return json.dumps(self.to_dict(), indent=2)


def _unit_quat(q, name):
    try:
        q = np.asarray(q, float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 4 numbers (w x y z)") from None
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name}: expected 4 finite numbers (w x y z)")
    norm = float(np.linalg.norm(q))
    if not math.isclose(norm, 1.0, abs_tol=1e-3):
        raise ValueError(f"{name}: expected a unit quaternion, norm {norm:.4f}")
    return q / norm


def alignment_from_json(text: str, source: str = "alignment") -> Alignment:
    """Parse and validate an alignment written by :meth:`Alignment.to_json`; errors name source and field."""
    data = parse_json(text, source, invalid="not JSON")
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object")
    if data.get("version") != ALIGNMENT_VERSION:
        raise ValueError(f"{source}: version: expected {ALIGNMENT_VERSION}, got {data.get('version')!r}")
    if "enu_to_wall" not in data:
        raise ValueError(f"{source}: enu_to_wall: missing")
    mounts = data.get("sensor_to_limb", {})
    if not isinstance(mounts, dict):
        raise ValueError(f"{source}: sensor_to_limb: expected an object of limb -> quaternion")
    try:
        return Alignment(data["enu_to_wall"], mounts)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
