"""The session file of the live loop: what one tracking session needs (thesis 5.1.1, 5.1.2, 5.2.1).

The thesis' operator GUI (5.2.1, Fig. 5.17) loads per camera rig the parameters that vary
between sessions, and offers each step of the calibration stage (extrinsic calibration from
the wall board, ROI selection, IR interference filtering) either loaded from a file or redone;
the inertial trackers' magnetometers are recalibrated before each session (5.1.2). The session
file (JSON, ``"version": 2``, ``docs/session.md``; version 1 files, without ``hand_backend``,
are still read) gathers these:

* ``cameras``: the camera file (:func:`vreelab.camera.load_cameras`), a path relative to the
  session file;
* ``masks``: per IR camera the ROI polygon (the operator's clicked corners, px) and the
  interference mask (a PNG), kept apart because the thesis redoes them apart: the ROI stays
  valid while the cameras stay put, the interference filter is recorded again whenever the
  lighting changes; the tracker uses their combination (:func:`vreelab.optical.combine_masks`);
* ``volume_mm``: the tracking volume, x, y, z (min, max), mm, or null for the default
  (:func:`vreelab.optical.default_volume` of the calibrated cameras);
* ``threshold_dn``: the blob threshold, DN, or null (the default) for the detector's own, which
  adapts to each frame (:func:`vreelab.optical.adaptive_threshold`);
* ``tracker_ids``: limb -> tracker ID 1-4 (default the wire protocol's order,
  :data:`vreelab.conventions.LIMBS`);
* ``magcal``: tracker ID -> magnetometer calibration (:func:`vreelab.inertial.mag_calibration_from_json`),
  a path or the calibration inline;
* ``alignment``: the ENU-to-wall and sensor-to-limb rotations
  (:func:`vreelab.inertial.alignment_from_json`), a path or inline;
* ``camera_ids``: per camera name its stable device identity (a ``/dev/v4l/by-id`` name or a
  serial) for real cameras;
* ``camera_settings``: per stage (``calibration``, ``tracking``; thesis 5.2.1 "Camera Mode")
  the device settings of Table 5.1 (exposure, gain, brightness, contrast, focus, saturation);
* ``hand_backend``: the hand-pose backend of the live loop, ``"colour"`` (the thesis' skin-colour
  pipeline, default) or ``"learned"`` (a hand-landmark network, the optional extra;
  :data:`vreelab.hand.BACKENDS`); version 2.

:func:`load_session` validates the file itself (one error naming the file and the field);
:func:`check_session` also opens everything it references and lists the problems.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._json import number_too_large, parse_json
from ..camera import load_cameras, load_mask, mask_for_camera
from ..conventions import LIMBS
from ..inertial import alignment_from_json, mag_calibration_from_json
from ..optical import check_volume, default_volume, roi_mask
from ..outputs import write_file

SESSION_VERSION = 2
#: The versions read: 1 is 2 without ``hand_backend``.
SESSION_VERSIONS = (1, 2)
SESSION_KIND = "session"
#: The camera modes of the thesis' GUI, each with its own device settings (thesis 5.2.1).
CAMERA_STAGES = ("calibration", "tracking")
#: The device settings an operator sets per stage (thesis Table 5.1, the C920's parameters).
CAMERA_SETTINGS = ("exposure", "gain", "brightness", "contrast", "focus", "saturation")
#: Tracker IDs: 1-4 one per limb (thesis 5.1.2 rotary encoder; ID 0 is the raw IMU stream).
TRACKER_IDS = tuple(range(1, len(LIMBS) + 1))
#: The default limb -> tracker ID: the wire protocol's order (ports 2001-2004).
DEFAULT_TRACKER_IDS = {limb: k for limb, k in zip(LIMBS, TRACKER_IDS, strict=True)}

_FIELDS = ("version", "kind", "cameras", "masks", "volume_mm", "threshold_dn", "tracker_ids",
           "magcal", "alignment", "camera_ids", "camera_settings", "hand_backend")


@dataclass(frozen=True, eq=False)
class Session:
    """One tracking session's configuration, as its file holds it (see the module docstring).

    Paths are kept as written (relative to the session file's folder); :meth:`resolve` turns
    them into paths to open.

    Attributes
    ----------
    cameras_file : str
        The camera file.
    path : Path or None
        The session file, the base of relative paths (None: the working directory).
    rois : dict of str -> tuple of (x, y)
        Camera name -> ROI polygon corners, px (a camera not named: the whole image).
    interference : dict of str -> str
        Camera name -> interference mask PNG.
    volume_mm : tuple of three (min, max) pairs, or None
        The tracking volume, world mm; None: :func:`vreelab.optical.default_volume` of the
        calibrated cameras.
    threshold_dn : float or None
        Blob threshold, DN; None: the detector's threshold, adapted to each frame.
    tracker_ids : dict of str -> int
        Limb -> tracker ID, all four limbs, IDs 1-4 once each.
    magcal : dict of int -> str or dict
        Tracker ID -> magnetometer calibration file, or the calibration's JSON object.
    alignment : str, dict or None
        The alignment file, or its JSON object; None: not aligned yet.
    camera_ids : dict of str -> str
        Camera name -> stable device identity (real cameras).
    camera_settings : dict of str -> dict of str -> float
        Stage -> setting -> value (device units).
    hand_backend : str
        The hand-pose backend, ``"colour"`` or ``"learned"`` (:data:`vreelab.hand.BACKENDS`).
    """

    cameras_file: str
    path: Path | None = None
    rois: dict = field(default_factory=dict)
    interference: dict = field(default_factory=dict)
    volume_mm: tuple | None = None
    threshold_dn: float | None = None
    tracker_ids: dict = field(default_factory=lambda: dict(DEFAULT_TRACKER_IDS))
    magcal: dict = field(default_factory=dict)
    alignment: str | dict | None = None
    camera_ids: dict = field(default_factory=dict)
    camera_settings: dict = field(default_factory=dict)
    hand_backend: str = "colour"

    @property
    def folder(self) -> Path:
        """The folder relative paths start from."""
        return Path(self.path).parent if self.path is not None else Path(".")

    def resolve(self, name) -> Path:
        """A path of the session (as written in it) to open."""
        return self.folder / name

    @property
    def cameras_path(self) -> Path:
        return self.resolve(self.cameras_file)

    def load_cameras(self) -> list:
        """The cameras of the session's camera file (:func:`vreelab.camera.load_cameras`)."""
        return load_cameras(self.cameras_path)

    def limb_of(self, tracker_id: int) -> str:
        """The limb a tracker ID is worn on."""
        for limb, k in self.tracker_ids.items():
            if k == tracker_id:
                return limb
        raise ValueError(f"tracker_ids: no limb has tracker ID {tracker_id!r}")

    def mag_calibrations(self) -> dict:
        """Tracker ID -> :class:`vreelab.inertial.MagCalibration`, files read and validated.

        Raises
        ------
        ValueError
            Naming the file (or the session's field) that is missing or malformed.
        """
        out = {}
        for tracker_id, entry in self.magcal.items():
            where = f"{self._source}: magcal.{tracker_id}"
            if isinstance(entry, dict):
                out[tracker_id] = mag_calibration_from_json(json.dumps(entry), where)
            else:
                path = self.resolve(entry)
                out[tracker_id] = mag_calibration_from_json(_read_text(path, "magnetometer calibration"),
                                                            str(path))
        return out

    def load_alignment(self):
        """The :class:`vreelab.inertial.Alignment`, or None when the session holds none."""
        if self.alignment is None:
            return None
        if isinstance(self.alignment, dict):
            return alignment_from_json(json.dumps(self.alignment), f"{self._source}: alignment")
        path = self.resolve(self.alignment)
        return alignment_from_json(_read_text(path, "alignment"), str(path))

    def roi_masks(self, cameras) -> dict:
        """Camera name -> ROI mask (H, W) bool of each given camera (whole image if none stored)."""
        out = {}
        for camera in cameras:
            polygon = self.rois.get(camera.name)
            width, height = camera.image_size
            out[camera.name] = np.ones((height, width), bool) if polygon is None \
                else roi_mask(camera.image_size, polygon)
        return out

    def interference_masks(self, cameras) -> dict:
        """Camera name -> stored interference mask (H, W) bool, for the given cameras that have one."""
        return {c.name: load_mask(self.resolve(self.interference[c.name]), c.image_size)
                for c in cameras if c.name in self.interference}

    def tracking_volume(self, cameras) -> tuple:
        """The stored volume, or the default one of the calibrated IR ``cameras``."""
        if self.volume_mm is not None:
            return self.volume_mm
        return default_volume([c for c in cameras if c.role == "ir"])

    def to_dict(self) -> dict:
        """The session file's JSON object (paths as written)."""
        masks = {}
        for name in sorted(set(self.rois) | set(self.interference)):
            entry = {}
            if name in self.rois:
                entry["roi"] = [list(corner) for corner in self.rois[name]]
            if name in self.interference:
                entry["interference"] = self.interference[name]
            masks[name] = entry
        data = {"version": SESSION_VERSION, "kind": SESSION_KIND, "cameras": self.cameras_file,
                "masks": masks,
                "volume_mm": None if self.volume_mm is None else [list(p) for p in self.volume_mm],
                "threshold_dn": self.threshold_dn, "tracker_ids": dict(self.tracker_ids),
                "magcal": {str(k): v for k, v in sorted(self.magcal.items())}}
        if self.alignment is not None:
            data["alignment"] = self.alignment
        if self.camera_ids:
            data["camera_ids"] = dict(self.camera_ids)
        if self.camera_settings:
            data["camera_settings"] = {stage: dict(values) for stage, values in self.camera_settings.items()}
        data["hand_backend"] = self.hand_backend
        return data

    @property
    def _source(self) -> str:
        return str(self.path) if self.path is not None else "session"


# --- reading and writing ---------------------------------------------------------------------

def load_session(path) -> Session:
    """Read and validate a session file.

    Only the file itself is validated; :func:`check_session` also opens what it references.

    Raises
    ------
    ValueError
        One message naming the file and the field (also for a file that cannot be read or is
        not JSON).
    """
    path = Path(path)
    return session_from_dict(_parse(path), path)


def session_from_dict(data, source=None) -> Session:
    """Validate a session file's JSON object and build the :class:`Session`.

    Parameters
    ----------
    data : dict
    source : str or Path, optional
        The session file: named in the messages and the base of relative paths.

    Raises
    ------
    ValueError
        ``"<source>: <field>: <what is wrong>"`` for the first wrong field.
    """
    where = str(source) if source is not None else "session"

    def fail(name, message):
        raise ValueError(f"{where}: {name}: {message}")

    if not isinstance(data, dict):
        fail("(top level)", "expected a JSON object")
    too_large = number_too_large(data)
    if too_large is not None:
        fail(too_large, "a number too large for a float")
    for key in data:
        if key not in _FIELDS:
            fail(key, f"unknown field (known: {', '.join(_FIELDS)})")
    if "version" not in data:
        fail("version", "missing")
    if not _is_int(data["version"]) or data["version"] not in SESSION_VERSIONS:
        fail("version", f"unsupported version {data['version']!r} (expected one of "
                        f"{', '.join(map(str, SESSION_VERSIONS))})")
    if data["version"] < 2 and "hand_backend" in data:
        fail("hand_backend", "needs version 2")
    if data.get("kind", SESSION_KIND) != SESSION_KIND:
        fail("kind", f"expected {SESSION_KIND!r}, got {data['kind']!r}")
    if "cameras" not in data:
        fail("cameras", "missing (the camera file, relative to the session file)")
    cameras_file = _file_name(data["cameras"], "cameras", fail)

    rois, interference = {}, {}
    masks = data.get("masks", {})
    if not isinstance(masks, dict):
        fail("masks", "expected an object of camera name -> {roi, interference}")
    for name, entry in masks.items():
        key = f"masks.{name}"
        if not name:
            fail("masks", "a camera name is empty")
        if not isinstance(entry, dict):
            fail(key, "expected an object with 'roi' and/or 'interference'")
        for part in entry:
            if part not in ("roi", "interference"):
                fail(f"{key}.{part}", "unknown field (known: roi, interference)")
        if entry.get("roi") is not None:
            rois[name] = _polygon(entry["roi"], f"{key}.roi", fail)
        if entry.get("interference") is not None:
            interference[name] = _file_name(entry["interference"], f"{key}.interference", fail)
            if not interference[name].lower().endswith(".png"):
                fail(f"{key}.interference", f"expected a .png mask file, got {interference[name]!r}")

    volume = data.get("volume_mm")
    if volume is not None:
        try:
            bounds = check_volume(volume, "volume_mm") if _all_numbers(volume) else None
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        if bounds is None:
            fail("volume_mm", "expected three (min, max) pairs of numbers, mm, for x, y and z")
        volume = tuple((float(lo), float(hi)) for lo, hi in bounds)

    threshold = data.get("threshold_dn")
    if threshold is not None and (not _is_number(threshold) or not 0 < threshold < 255):
        fail("threshold_dn", f"expected a grey level between 0 and 255, DN, or null, got {threshold!r}")

    tracker_ids = data.get("tracker_ids", DEFAULT_TRACKER_IDS)
    if not isinstance(tracker_ids, dict):
        fail("tracker_ids", "expected an object of limb -> tracker ID")
    for limb, k in tracker_ids.items():
        if limb not in LIMBS:
            fail(f"tracker_ids.{limb}", f"unknown limb (known: {', '.join(LIMBS)})")
        if not _is_int(k) or k not in TRACKER_IDS:
            fail(f"tracker_ids.{limb}", f"expected a tracker ID 1-{TRACKER_IDS[-1]}, got {k!r}")
    missing = [limb for limb in LIMBS if limb not in tracker_ids]
    if missing:
        fail("tracker_ids", f"missing {', '.join(missing)} (every limb has a tracker ID)")
    if len(set(tracker_ids.values())) != len(tracker_ids):
        fail("tracker_ids", f"each tracker ID once, got {tracker_ids}")

    magcal = {}
    entries = data.get("magcal", {})
    if not isinstance(entries, dict):
        fail("magcal", "expected an object of tracker ID -> calibration file or object")
    for key, entry in entries.items():
        if not (isinstance(key, str) and key.isdigit() and int(key) in TRACKER_IDS):
            fail(f"magcal.{key}", f"expected a tracker ID 1-{TRACKER_IDS[-1]} as key")
        if isinstance(entry, dict):
            try:
                mag_calibration_from_json(json.dumps(entry), f"{where}: magcal.{key}")
            except (ValueError, TypeError) as exc:
                raise ValueError(str(exc)) from None
            magcal[int(key)] = entry
        else:
            magcal[int(key)] = _file_name(entry, f"magcal.{key}", fail)

    alignment = data.get("alignment")
    if isinstance(alignment, dict):
        try:
            alignment_from_json(json.dumps(alignment), f"{where}: alignment")
        except (ValueError, TypeError) as exc:
            raise ValueError(str(exc)) from None
    elif alignment is not None:
        alignment = _file_name(alignment, "alignment", fail)

    camera_ids = data.get("camera_ids", {})
    if not isinstance(camera_ids, dict):
        fail("camera_ids", "expected an object of camera name -> device identity")
    for name, identity in camera_ids.items():
        if not isinstance(identity, str) or not identity.strip():
            fail(f"camera_ids.{name}", f"expected a device name or serial, got {identity!r}")

    settings = data.get("camera_settings", {})
    if not isinstance(settings, dict):
        fail("camera_settings", f"expected an object of stage ({', '.join(CAMERA_STAGES)}) -> settings")
    for stage, values in settings.items():
        if stage not in CAMERA_STAGES:
            fail(f"camera_settings.{stage}", f"unknown stage (known: {', '.join(CAMERA_STAGES)})")
        if not isinstance(values, dict):
            fail(f"camera_settings.{stage}", "expected an object of setting -> number")
        for setting, value in values.items():
            if setting not in CAMERA_SETTINGS:
                fail(f"camera_settings.{stage}.{setting}",
                     f"unknown setting (known: {', '.join(CAMERA_SETTINGS)})")
            if not _is_number(value):
                fail(f"camera_settings.{stage}.{setting}", f"expected a finite number, got {value!r}")

    from ..hand.learned import BACKENDS

    hand_backend = data.get("hand_backend", "colour")
    if hand_backend not in BACKENDS:
        fail("hand_backend", f"expected one of {', '.join(BACKENDS)}, got {hand_backend!r}")

    return Session(cameras_file=cameras_file, path=Path(source) if source is not None else None,
                   rois=rois, interference=interference, volume_mm=volume,
                   threshold_dn=None if threshold is None else float(threshold),
                   tracker_ids=dict(tracker_ids), magcal=magcal,
                   alignment=alignment, camera_ids=dict(camera_ids),
                   camera_settings={stage: {k: float(v) for k, v in values.items()}
                                    for stage, values in settings.items()},
                   hand_backend=hand_backend)


def save_session(path, session: Session) -> Session:
    """Write a session file, whole or not at all; returns the session as saved (``path`` set).

    Relative paths in the session are rewritten relative to the new file's folder, so they
    keep naming the same files.

    Raises
    ------
    ValueError
        Naming the file when it cannot be written.
    """
    path = Path(path)
    rebased = rebase_session(session, path)
    write_file(path, json.dumps(rebased.to_dict(), indent=1) + "\n", what="session file")
    return rebased


def rebase_session(session: Session, path) -> Session:
    """The session with its relative paths rewritten for a session file at ``path``."""
    path = Path(path)
    old, new = session.folder, path.parent

    def move(name):
        if Path(name).is_absolute():
            return name
        return Path(os.path.relpath(os.path.abspath(old / name), os.path.abspath(new))).as_posix()

    return replace(session, path=path, cameras_file=move(session.cameras_file),
                   interference={k: move(v) for k, v in session.interference.items()},
                   magcal={k: v if isinstance(v, dict) else move(v) for k, v in session.magcal.items()},
                   alignment=session.alignment if not isinstance(session.alignment, str)
                   else move(session.alignment))


def new_session(cameras_file, path, *, volume=None, threshold_dn: float | None = None, magcal=None,
                tracker_ids=None, alignment=None, camera_ids=None, camera_settings=None,
                hand_backend: str = "colour") -> Session:
    """Write a session for a camera file and return it.

    Parameters
    ----------
    cameras_file : str or Path
        The camera file (as a path from the working directory); stored relative to the session.
    path : str or Path
        The session file to write.
    volume : tuple of three (min, max) pairs, optional
        The tracking volume, mm; default :func:`vreelab.optical.default_volume` of the file's
        IR cameras when they all have extrinsics, else null (computed once they are calibrated).
    threshold_dn : float, optional
        Blob threshold, DN; default None: the detector's, adapted to each frame.
    magcal : dict of int -> path or dict, optional
        Tracker ID -> magnetometer calibration file (path from the working directory) or object.
    tracker_ids : dict of str -> int, optional
        Default :data:`DEFAULT_TRACKER_IDS`.
    alignment : path or dict, optional
    camera_ids : dict of str -> str, optional
    camera_settings : dict of str -> dict, optional
    hand_backend : str
        ``"colour"`` (default) or ``"learned"``.

    Raises
    ------
    ValueError
        When the camera file does not load, or a field is wrong (naming it).
    """
    cameras = load_cameras(cameras_file)
    ir = [c for c in cameras if c.role == "ir"]
    if volume is None and len(ir) >= 2 and all(c.has_pose for c in ir):
        volume = default_volume(ir)
    draft = Session(cameras_file=str(cameras_file), path=None)
    data = draft.to_dict()
    data.update({"volume_mm": None if volume is None else [list(p) for p in volume],
                 "threshold_dn": threshold_dn,
                 "tracker_ids": dict(tracker_ids) if tracker_ids is not None else dict(DEFAULT_TRACKER_IDS),
                 "magcal": {str(k): (v if isinstance(v, dict) else str(v))
                            for k, v in (magcal or {}).items()}})
    if alignment is not None:
        data["alignment"] = alignment if isinstance(alignment, dict) else str(alignment)
    if camera_ids:
        data["camera_ids"] = dict(camera_ids)
    if camera_settings:
        data["camera_settings"] = camera_settings
    data["hand_backend"] = hand_backend
    names = {c.name for c in cameras}
    for name in data.get("camera_ids", {}):
        if name not in names:
            raise ValueError(f"camera_ids.{name}: no camera {name!r} in {cameras_file}")
    session = session_from_dict(data, None)
    return save_session(path, session)


# --- checking what it references -------------------------------------------------------------

def check_session(path) -> list:
    """Every problem of a session file and of what it references; empty when all is well.

    Checks the file (:func:`load_session`), that the camera file loads, that each camera the
    masks, ``camera_ids`` name is in it (masks: an IR camera), that each ROI covers part of
    its camera's image, that each interference mask and each mask the camera file names loads
    with its camera's size, that the magnetometer calibrations and the alignment parse, and
    that a default volume can be computed once the IR cameras have extrinsics.

    Returns
    -------
    list of str
        One line per problem, naming the file and the field.
    """
    try:
        session = load_session(path)
    except ValueError as exc:
        return [str(exc)]
    problems = []
    source = str(path)
    if session.hand_backend == "learned":
        from ..hand.learned import LEARNED_EXTRA, learned_available

        if not learned_available():
            problems.append(f"{source}: hand_backend: the learned backend is not installed ({LEARNED_EXTRA})")
    try:
        cameras = session.load_cameras()
    except ValueError as exc:
        problems.append(f"{source}: cameras: {exc}")
        cameras = None
    if cameras is not None:
        by_name = {c.name: c for c in cameras}
        for name in sorted(set(session.rois) | set(session.interference)):
            camera = by_name.get(name)
            if camera is None:
                problems.append(f"{source}: masks.{name}: no camera {name!r} in {session.cameras_path}")
                continue
            if camera.role != "ir":
                problems.append(f"{source}: masks.{name}: {name!r} is not an IR camera")
            if name in session.rois and not roi_mask(camera.image_size, session.rois[name]).any():
                problems.append(f"{source}: masks.{name}.roi: the polygon covers no pixel of the "
                                f"{camera.image_size[0]} x {camera.image_size[1]} image")
            if name in session.interference:
                try:
                    load_mask(session.resolve(session.interference[name]), camera.image_size)
                except ValueError as exc:
                    problems.append(f"{source}: masks.{name}.interference: {exc}")
        for camera in cameras:
            try:
                mask_for_camera(camera, session.cameras_path)
            except ValueError as exc:
                problems.append(f"{source}: cameras: {exc}")
        for name in session.camera_ids:
            if name not in by_name:
                problems.append(f"{source}: camera_ids.{name}: no camera {name!r} in {session.cameras_path}")
        ir = [c for c in cameras if c.role == "ir"]
        if session.volume_mm is None and ir and all(c.has_pose for c in ir):
            try:
                default_volume(ir)
            except ValueError as exc:
                problems.append(f"{source}: volume_mm: no default volume: {exc}")
    for tracker_id in session.magcal:
        try:
            replace(session, magcal={tracker_id: session.magcal[tracker_id]}).mag_calibrations()
        except ValueError as exc:
            problems.append(f"{source}: magcal.{tracker_id}: {exc}" if not str(exc).startswith(source)
                            else str(exc))
    try:
        session.load_alignment()
    except ValueError as exc:
        problems.append(f"{source}: alignment: {exc}" if not str(exc).startswith(source) else str(exc))
    return problems


# --- helpers ---------------------------------------------------------------------------------

def _parse(path: Path):
    try:
        text = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read session file ({exc.strerror or exc})") from None
    return parse_json(text, str(path))


def _read_text(path: Path, what: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise ValueError(f"{path}: cannot read {what} file ({reason})") from None


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _all_numbers(value) -> bool:
    if isinstance(value, list | tuple):
        return all(_all_numbers(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def _file_name(value, name, fail) -> str:
    if not isinstance(value, str) or not value.strip():
        fail(name, f"expected a file name, got {value!r}")
    return value


def _polygon(value, name, fail) -> tuple:
    if not isinstance(value, list) or len(value) < 3 or not all(
            isinstance(corner, list) and len(corner) == 2 and all(_is_number(v) for v in corner)
            for corner in value):
        fail(name, "expected at least 3 corners [x, y] of finite numbers, px")
    return tuple((float(x), float(y)) for x, y in value)
