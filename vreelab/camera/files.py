"""Camera files: the camera file (JSON) and the mask PNGs next to it (thesis 5.1.1, 5.2.1).

The one file format inside an algorithm package (see the design): every
calibration (intrinsic, stereo, rig, wall board) reads and writes the one camera
file, version 1, with :func:`load_cameras` and :func:`save_cameras`; a wrong or
truncated file gives one error naming the file and the field.

A camera's filter mask (ROI and interference filter, :mod:`vreelab.optical.masks`)
is a PNG (0 = masked, 255 = usable) next to the camera file, named in the camera's
entry by the extra field ``"mask"`` (e.g. ``"mask": "left-high.png"``; design:
"Masks ... are stored as PNG (one per camera) next to the camera file, referenced
from it by name"); :func:`save_mask`, :func:`load_mask` and :func:`mask_for_camera`
write and read it.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .._json import is_unicode, not_text, number_too_large, parse_json
from ..outputs import write_file
from .model import Camera
from .timing import TIMING_FIELDS, timing_from_dict

CAMERA_FILE_VERSION = 1

_ROLES = ("ir", "rgb")


# --- camera file -----------------------------------------------------------------


def cameras_to_dict(cameras) -> dict:
    """The camera file's JSON object for a sequence of cameras."""
    entries = []
    for cam in cameras:
        entry = {
            "name": cam.name,
            "rig": cam.rig,
            "role": cam.role,
            "image_size": list(cam.image_size),
            "K": cam.K.tolist(),
            "dist": cam.dist.tolist(),
        }
        if cam.has_pose:
            entry["R"] = cam.R.tolist()
            entry["t"] = cam.t.tolist()
        if cam.timing is not None:
            entry.update(cam.timing.to_dict())
        entry.update(cam.extra)
        entries.append(entry)
    return {"version": CAMERA_FILE_VERSION, "units": "mm", "cameras": entries}


def save_cameras(path, cameras) -> None:
    """Write cameras to a camera file (JSON, version 1).

    The text is checked with the reader's rules (:func:`cameras_from_dict`) before it is
    written, so the toolkit never writes a camera file it would refuse to read.

    Raises
    ------
    ValueError
        Naming the file and the field the reader would refuse (nothing is written), or the
        file when it cannot be written.
    """
    cameras = list(cameras)
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: camera names must be unique, got {names}")
    text = json.dumps(cameras_to_dict(cameras), indent=1)
    try:
        cameras_from_dict(parse_json(text, str(path)), source=str(path))
    except ValueError as exc:
        raise ValueError(f"{exc} (not written: the camera file would not load)") from None
    write_file(path, text + "\n", what="camera file")


def load_cameras(path) -> list[Camera]:
    """Read and validate a camera file.

    Raises
    ------
    ValueError
        One message naming the file and the field that is missing, of the
        wrong shape or not finite (also for a file that is not JSON, not UTF-8
        text, nested too deeply, holds a number too large for a float, or
        cannot be read).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise not_text(str(path), exc) from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read camera file ({exc.strerror or exc})") from None
    return cameras_from_dict(parse_json(text, str(path)), source=str(path))


def check_camera_labels(name, rig="", role="ir") -> None:
    """Check a camera's name, rig and role with the camera file's rules.

    Raises
    ------
    ValueError
        ``"name: ..."``, ``"rig: ..."`` or ``"role: ..."``: a name that is not a non-empty
        string, a rig that is not a string, a role other than ``"ir"`` or ``"rgb"``.
    """
    problem = _label_problem("name", name) or _label_problem("rig", rig) or _label_problem("role", role)
    if problem is not None:
        raise ValueError(": ".join(problem))


def _label_problem(field_name, value) -> tuple[str, str] | None:
    """(field, what is wrong) for a camera label the camera file refuses, else None."""
    if field_name == "name" and (not isinstance(value, str) or not value):
        return field_name, f"expected a non-empty string, got {value!r}"
    if field_name == "rig" and not isinstance(value, str):
        return field_name, f"expected a string, got {value!r}"
    if field_name == "role" and value not in _ROLES:
        return field_name, f"expected one of {_ROLES}, got {value!r}"
    if field_name in ("name", "rig") and not is_unicode(value):
        # A lone surrogate (an undecodable byte of a command line, or "\udcff" in a file) is
        # no text: it cannot be written as UTF-8 (a summary, a log, the game engine's names).
        return field_name, f"expected text, got {value!r} (not valid Unicode)"
    return None


_KNOWN_FIELDS = {"name", "rig", "role", "image_size", "K", "dist", "R", "t", *TIMING_FIELDS}


def cameras_from_dict(data, source: str = "camera file") -> list[Camera]:
    """Validate a camera file's JSON object and build its cameras (see :func:`load_cameras`)."""

    def fail(field_name, message):
        raise ValueError(f"{source}: {field_name}: {message}")

    if not isinstance(data, dict):
        fail("(top level)", "expected a JSON object")
    too_large = number_too_large(data)
    if too_large is not None:
        fail(too_large, "a number too large for a float")
    if "version" not in data:
        fail("version", "missing")
    if data["version"] != CAMERA_FILE_VERSION:
        fail("version", f"unsupported version {data['version']!r} (expected {CAMERA_FILE_VERSION})")
    if data.get("units", "mm") != "mm":
        fail("units", f"expected 'mm', got {data['units']!r}")
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        fail("cameras", "missing or empty (expected a list of cameras)")
    cameras, names = [], set()
    for i, entry in enumerate(entries):
        where = f"cameras[{i}]"
        if not isinstance(entry, dict):
            fail(where, "expected a JSON object")
        for key in ("name", "image_size", "K", "dist"):
            if key not in entry:
                fail(f"{where}.{key}", "missing")
        name, rig, role = entry["name"], entry.get("rig", ""), entry.get("role", "ir")
        for label, value in (("name", name), ("rig", rig), ("role", role)):
            problem = _label_problem(label, value)
            if problem is not None:
                fail(f"{where}.{label}", problem[1])
        if name in names:
            fail(f"{where}.name", f"duplicate camera name {name!r}")
        names.add(name)
        size = _numbers(entry["image_size"], (2,), f"{where}.image_size", fail)
        if np.any(size <= 0) or np.any(size != np.round(size)):
            fail(f"{where}.image_size", "expected two positive integers [width, height]")
        K = _numbers(entry["K"], (3, 3), f"{where}.K", fail)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
            fail(f"{where}.K", "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        dist = np.asarray(entry["dist"], dtype=object)
        if dist.ndim != 1 or dist.size not in (4, 5):
            fail(f"{where}.dist", f"expected 4 or 5 numbers, got shape {dist.shape}")
        dist = _numbers(entry["dist"], (dist.size,), f"{where}.dist", fail)
        R = t = None
        if ("R" in entry) != ("t" in entry):
            missing = "t" if "R" in entry else "R"
            fail(f"{where}.{missing}", "missing (R and t come together)")
        if "R" in entry:
            R = _numbers(entry["R"], (3, 3), f"{where}.R", fail)
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                fail(f"{where}.R", "not a rotation matrix")
            t = _numbers(entry["t"], (3,), f"{where}.t", fail)
        extra = {k: v for k, v in entry.items() if k not in _KNOWN_FIELDS}
        try:
            timing = timing_from_dict(entry, where)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
        cameras.append(
            Camera(
                name=name,
                K=K,
                dist=dist,
                image_size=(int(size[0]), int(size[1])),
                R=R,
                t=t,
                rig=rig,
                role=role,
                timing=timing,
                extra=extra,
            )
        )
    return cameras


def _numbers(value, shape, field_name, fail) -> np.ndarray:
    def is_number(v):
        return isinstance(v, int | float) and not isinstance(v, bool)

    array = np.asarray(value, dtype=object)
    if array.shape != shape:
        fail(field_name, f"expected shape {shape}, got {array.shape}")
    if not all(is_number(v) for v in array.ravel()):
        fail(field_name, "expected numbers")
    array = array.astype(float)
    if not np.all(np.isfinite(array)):
        fail(field_name, "contains a non-finite number")
    return array


# --- mask files ------------------------------------------------------------------


def save_mask(path, mask) -> None:
    """Write a mask as a PNG, 255 where usable and 0 where masked.

    Parameters
    ----------
    path : str or Path
        Ends in ``.png``.
    mask : ndarray of shape (H, W), bool
        True where a pixel is usable.

    Raises
    ------
    ValueError
        For a mask that is not a 2-D bool array, a file name not ending in ``.png``, or a
        file that cannot be written (naming the file).
    """
    path = Path(path)
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.ndim != 2:
        raise ValueError(f"mask: expected a 2-D bool mask, got dtype {mask.dtype} and shape {mask.shape}")
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: a mask file must be a .png")
    ok, encoded = cv2.imencode(".png", np.where(mask, 255, 0).astype(np.uint8))
    if not ok:
        raise ValueError(f"{path}: could not encode the mask")
    write_file(path, encoded.tobytes(), what="mask file")


def load_mask(path, image_size=None) -> np.ndarray:
    """Read a mask PNG written by :func:`save_mask`.

    Parameters
    ----------
    path : str or Path
    image_size : tuple of int, optional
        Expected (width, height), px (a camera's ``image_size``).

    Returns
    -------
    ndarray of shape (H, W), bool
        True where usable (255 in the file).

    Raises
    ------
    ValueError
        Naming the file when it is missing or unreadable, not a single-channel 8-bit image,
        holds values other than 0 and 255, or has another size than ``image_size``.
    """
    path = Path(path)
    image = decode_image_file(path, "mask")
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: expected an 8-bit mask, got {image.dtype}")
    if image.ndim == 3:
        if not np.all(image == image[:, :, :1]):
            raise ValueError(f"{path}: expected a grey mask, got {image.shape[2]} different channels")
        image = image[:, :, 0]
    values = np.unique(image)
    if not np.all(np.isin(values, (0, 255))):
        extra = [int(v) for v in values if v not in (0, 255)][:5]
        raise ValueError(f"{path}: not a binary mask (values other than 0 and 255: {extra})")
    if image_size is not None:
        width, height = _mask_size(image_size)
        if image.shape != (height, width):
            raise ValueError(f"{path}: mask is {image.shape[1]} x {image.shape[0]} px, expected "
                             f"{width} x {height} (the camera's image_size)")
    return image == 255


def mask_for_camera(camera: Camera, cameras_file_path):
    """The mask a camera's entry names in its camera file, or None if it names none.

    Parameters
    ----------
    camera : Camera
        A camera loaded from the file (:func:`load_cameras`); its ``extra["mask"]`` is a
        file name relative to the camera file's folder.
    cameras_file_path : str or Path
        The camera file.

    Returns
    -------
    ndarray of shape (H, W), bool, or None

    Raises
    ------
    ValueError
        When the field is not a non-empty file name, or the mask file is missing, malformed
        or of another size than the camera's ``image_size``.
    """
    name = camera.extra.get("mask")
    if name is None:
        return None
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{cameras_file_path}: camera {camera.name!r}: mask: expected a file name, "
                         f"got {name!r}")
    return load_mask(Path(cameras_file_path).parent / name, camera.image_size)


def decode_image_file(path, what: str = "image") -> np.ndarray:
    """An image file decoded as stored (any depth and channel count), no conversion.

    Parameters
    ----------
    path : path-like
    what : str
        What the file should be, for the messages (``"image"``, ``"mask"``).

    Raises
    ------
    ValueError
        Naming the file when it is missing, a folder or not a readable image.
    """
    path = Path(path)
    if path.is_dir():
        article = "an" if what[:1] in "aeiou" else "a"
        raise ValueError(f"{path}: is a folder, not {article} {what} file")
    if not path.is_file():
        raise ValueError(f"{path}: no such {what} file")
    data = np.fromfile(path, dtype=np.uint8)
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except cv2.error as exc:  # e.g. a header claiming more pixels than OpenCV decodes
        reason = str(exc).strip().splitlines()[-1][:120]
        raise ValueError(f"{path}: not a readable image ({reason})") from None
    if image is None:
        raise ValueError(f"{path}: not a readable image")
    return image


def _mask_size(image_size) -> tuple[int, int]:
    """(width, height) of an expected mask, px; ValueError naming ``image_size``."""
    try:
        size = np.asarray(image_size, dtype=float)
    except (TypeError, ValueError):
        size = np.zeros(0)
    if size.shape != (2,) or not np.all(np.isfinite(size) & (size > 0) & (size == np.round(size))):
        raise ValueError(f"image_size: expected two positive integers (width, height), got {image_size!r}")
    return int(size[0]), int(size[1])
