"""Real cameras as a source: Logitech C920 webcams over V4L2 (thesis 5.1.1, 5.2.1, Ch. 7).

The thesis' rigs are C920 webcams, the IR ones with the IR-cut filter removed and a visible-light
blocking filter in front (5.1.1), turned by 90 degrees on their mounts (Fig. 5.3, 5.6). Its
position tracker sets the cameras' exposure, gain, brightness, contrast and focus per stage:
raised for the calibration stage, so the printed board shows in IR, and low for the tracking
stage, so only the LEDs and strong IR sources show (5.2.1, "Calibration Stage"). With three or
more webcams on one host their frame rate fluctuated (Ch. 7), so each camera here has its own
status: frames delivered, measured rate, frames dropped.

Four parts, each usable alone:

* :class:`CameraSettings`: the V4L2 control values of one stage, with the thesis' two stages as
  :data:`CALIBRATION` and :data:`TRACKING`; auto exposure, auto white balance and autofocus are
  always switched off.
* :func:`resolve_device`: a camera's stable identity (its ``/dev/v4l/by-id`` name or serial) to
  its ``/dev/videoN``, which changes from boot to boot.
* :class:`V4L2Device` and :func:`apply_settings`: the controls through ``v4l2-ctl``, in an
  order that works (a manual value after its automatic mode is off), for both spellings of
  the control names (Linux renamed them in 5.15: ``exposure_absolute`` became
  ``exposure_time_absolute``, ...).
* :func:`open_capture` and :class:`CameraSource`: frames through ``cv2.VideoCapture`` (MJPEG,
  since a C920 sends 1080p at 30 fps only compressed), a reader thread per camera, a
  :class:`~vreelab.sources.Frame` per image stamped with the host's monotonic clock at grab.
  A video file stands in for a camera through the same code.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import threading
import time
from collections import deque
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

import cv2

from ..camera.files import _ROLES as ROLES
from ..sim.params import CameraModel
from .frame import Frame

# ---------------------------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------------------------

#: Logical control -> its V4L2 names, the current spelling first (Linux >= 5.15, v4l2-ctl
#: prints the name derived from the control's title) and the older one second.
CONTROL_NAMES = {
    "auto_exposure": ("auto_exposure", "exposure_auto"),
    "exposure_dynamic_framerate": ("exposure_dynamic_framerate", "exposure_auto_priority"),
    "exposure": ("exposure_time_absolute", "exposure_absolute"),
    "auto_white_balance": ("white_balance_automatic", "white_balance_temperature_auto"),
    "white_balance_temperature": ("white_balance_temperature",),
    "autofocus": ("focus_automatic_continuous", "focus_auto"),
    "focus": ("focus_absolute",),
    "gain": ("gain",),
    "brightness": ("brightness",),
    "contrast": ("contrast",),
    "saturation": ("saturation",),
    "sharpness": ("sharpness",),
}

#: A manual value and the automatic mode that must be off before it is set.
REQUIRES_MANUAL = {"exposure": "auto_exposure", "focus": "autofocus",
                   "white_balance_temperature": "auto_white_balance"}

# V4L2_EXPOSURE_MANUAL: the value of the auto exposure menu for a manual exposure time (the
# C920 offers 1 "Manual Mode" and 3 "Aperture Priority Mode").
EXPOSURE_MANUAL = 1
# V4L2_CID_EXPOSURE_ABSOLUTE counts in units of 100 us (V4L2 camera control reference).
EXPOSURE_UNIT_S = 1e-4

_SETTING_FIELDS = ("exposure_100us", "gain", "brightness", "contrast", "focus",
                   "white_balance_k", "saturation", "sharpness")


@dataclass(frozen=True)
class CameraSettings:
    """The V4L2 control values of one stage (thesis 5.2.1: calibration or tracking).

    Auto exposure, auto white balance, autofocus and the dynamic frame rate are always switched
    off: a camera that adapts by itself changes the blobs' brightness, the grey conversion of
    its channels, its intrinsics (focus) or its frame rate behind the tracker's back.

    Attributes
    ----------
    stage : str
        What the settings are for ("calibration", "tracking", or a name of one's own).
    exposure_100us : int
        Exposure time in V4L2 units of 100 us (C920: 3-2047). Above one frame period (333 at
        30 fps) the camera cannot keep its frame rate.
    gain, brightness, contrast : int
        C920: 0-255 (gain default 0, brightness and contrast default 128).
    focus : int
        ``focus_absolute`` (C920: 0-250 in steps of 5, 0 the far end). The intrinsics hold for
        one focus only: keep it the same in every stage and in the intrinsic calibration.
    white_balance_k : int
        Fixed white balance temperature, K (C920: 2000-6500, default 4000); fixed so the
        channels' gains, and with them an IR frame's grey values, stay put.
    saturation, sharpness : int or None
        Set only when given (C920: 0-255, default 128).
    """

    stage: str
    exposure_100us: int
    gain: int
    brightness: int
    contrast: int
    focus: int
    white_balance_k: int = 4000  # the C920's default temperature
    saturation: int | None = None
    sharpness: int | None = None

    def __post_init__(self):
        if not isinstance(self.stage, str) or not self.stage:
            raise ValueError(f"stage: expected a non-empty name, got {self.stage!r}")
        for name in _SETTING_FIELDS:
            value = getattr(self, name)
            if value is None and name in ("saturation", "sharpness"):
                continue
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{self.stage} settings: {name}: expected a whole number, got {value!r}")
            if value < 0 or (name == "exposure_100us" and value < 1):
                raise ValueError(f"{self.stage} settings: {name}: out of range, got {value!r}")

    @property
    def exposure_s(self) -> float:
        """The exposure time, s."""
        return self.exposure_100us * EXPOSURE_UNIT_S

    def controls(self) -> list[tuple[str, int]]:
        """The logical controls and values to set, in the order they must be set.

        Each automatic mode comes before the manual value it blocks (exposure after auto
        exposure is manual, focus after autofocus is off, the temperature after auto white
        balance is off).
        """
        plan = [
            ("auto_exposure", EXPOSURE_MANUAL),
            ("exposure_dynamic_framerate", 0),  # keep the frame rate when the scene is dark
            ("exposure", self.exposure_100us),
            ("auto_white_balance", 0),
            ("white_balance_temperature", self.white_balance_k),
            ("autofocus", 0),
            ("focus", self.focus),
            ("gain", self.gain),
            ("brightness", self.brightness),
            ("contrast", self.contrast),
        ]
        plan += [(name, getattr(self, name)) for name in ("saturation", "sharpness")
                 if getattr(self, name) is not None]
        return plan

    def to_dict(self) -> dict:
        """The settings as plain data (for a session file)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, entry, where: str = "settings") -> CameraSettings:
        """Settings from plain data, validated.

        Raises
        ------
        ValueError
            Naming ``where`` and the field that is missing, unknown or wrong.
        """
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: expected an object, got {type(entry).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(entry) - known)
        if unknown:
            raise ValueError(f"{where}: unknown field {unknown[0]!r} (known: {', '.join(sorted(known))})")
        for f in fields(cls):
            if f.default is MISSING and f.name not in entry:
                raise ValueError(f"{where}.{f.name}: missing")
        try:
            return cls(**entry)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None


_CAMERA = CameraModel()

#: Tracking stage: a short exposure at no gain, so the background is black and only the LEDs
#: and strong IR sources show (thesis 5.2.1; the same settings serve its IR interference
#: filtering, "only strong ambient IR light and IR emitting light sources are visible"). The
#: thesis gives no numbers: the exposure is the simulator's assumed tracking exposure (2 ms),
#: gain 0 is the C920's least noise, brightness and contrast its defaults.
TRACKING = CameraSettings(
    stage="tracking",
    exposure_100us=round(_CAMERA.exposure_s / EXPOSURE_UNIT_S),
    gain=0,
    brightness=128,
    contrast=128,
    focus=0,  # assumed: the far end; the wall is 2.5 m or more away (thesis 5.1.1)
)

#: Calibration stage: exposure, gain and contrast raised until the printed board, which only
#: reflects ambient IR, shows clearly (thesis 5.2.1, Fig. 5.19). The thesis gives no numbers:
#: the exposure is the simulator's assumed calibration exposure (30 ms, inside the 33 ms frame
#: period, so 30 fps hold); gain at half its range and contrast raised by half are assumed,
#: to be tuned on site. Focus as in tracking: the intrinsics hold for one focus.
CALIBRATION = CameraSettings(
    stage="calibration",
    exposure_100us=round(_CAMERA.calibration_exposure_s / EXPOSURE_UNIT_S),
    gain=128,
    brightness=128,
    contrast=192,
    focus=TRACKING.focus,
)

#: The thesis' stages by name.
STAGES = {s.stage: s for s in (CALIBRATION, TRACKING)}

# ---------------------------------------------------------------------------------------------
# Devices
# ---------------------------------------------------------------------------------------------

BY_ID_DIR = "/dev/v4l/by-id"
# uvcvideo gives each webcam a capture node (-video-index0) and, since Linux 4.16, a metadata
# node (-video-index1); only the first delivers frames.
_CAPTURE_NODE_SUFFIX = "-video-index0"


def resolve_device(identity: str, by_id_dir=BY_ID_DIR) -> str:
    """A camera's stable identity -> its device path (``/dev/videoN``).

    Parameters
    ----------
    identity : str
        A ``by_id_dir`` entry's name (``usb-046d_HD_Pro_Webcam_C920_ABCD1234-video-index0``),
        a part of one such as the serial (``ABCD1234``: when it matches a webcam's capture and
        metadata nodes, the capture node), or an explicit device path (``/dev/video2``,
        ``/dev/v4l/by-path/...``), returned with its links resolved; whether it exists is
        found when it is opened.
    by_id_dir : str or Path
        The folder of udev's stable links.

    Returns
    -------
    str
        The device path the by-id link points to.

    Raises
    ------
    ValueError
        Naming the identity when no entry or several match, or when there is no by-id folder.
    """
    if not isinstance(identity, str) or not identity.strip():
        raise ValueError(f"camera identity: expected a by-id name, serial or device path, got {identity!r}")
    if identity.startswith("/"):
        return os.path.realpath(identity)
    folder = Path(by_id_dir)
    if not folder.is_dir():
        raise ValueError(f"camera {identity!r}: no {folder} (no V4L2 camera is connected)")
    names = sorted(p.name for p in folder.iterdir())
    if identity in names:
        return os.path.realpath(folder / identity)
    found = [n for n in names if identity in n]
    if len(found) > 1:
        capture = [n for n in found if n.endswith(_CAPTURE_NODE_SUFFIX)]
        found = capture if len(capture) == 1 else found
    if not found:
        listing = ", ".join(names) or "none"
        raise ValueError(f"camera {identity!r}: no entry of {folder} matches (entries: {listing})")
    if len(found) > 1:
        raise ValueError(f"camera {identity!r}: several entries of {folder} match ({', '.join(found)}); "
                         "give the full name")
    return os.path.realpath(folder / found[0])


class V4L2Error(ValueError):
    """A control that a device does not have (``missing``) or would not take (``refused``)."""

    def __init__(self, message: str, kind: str = "refused"):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Control:
    """One control as ``v4l2-ctl --list-ctrls`` prints it.

    ``minimum``, ``maximum``, ``step``, ``default`` and ``value`` are None where the listing
    has none (a button, a string); ``flags`` e.g. ("inactive",).
    """

    name: str
    type: str
    minimum: int | None = None
    maximum: int | None = None
    step: int | None = None
    default: int | None = None
    value: int | None = None
    flags: tuple = ()


_CONTROL_LINE = re.compile(
    r"^\s*(?P<name>[a-z0-9_]+)\s+(?:0x[0-9a-f]+\s+)?\((?P<type>[a-z0-9 ]+)\)\s*:\s*(?P<rest>.*)$")


def parse_controls(text: str) -> dict[str, Control]:
    """``v4l2-ctl --list-ctrls`` output -> control name -> :class:`Control`.

    Both layouts are read: with the control's hex id (v4l-utils since 2014) and without.
    Headers ("User Controls") and menu entries ("1: Manual Mode") are skipped.
    """
    controls = {}
    for line in text.splitlines():
        m = _CONTROL_LINE.match(line)
        if not m:
            continue
        rest, _, flags = m["rest"].partition("flags=")
        numbers = {}
        for key, raw in re.findall(r"(min|max|step|default|value)=(-?\d+)\b", rest):
            numbers[key] = int(raw)
        controls[m["name"]] = Control(
            m["name"], m["type"].strip(), numbers.get("min"), numbers.get("max"), numbers.get("step"),
            numbers.get("default"), numbers.get("value"),
            tuple(f.strip() for f in flags.split(",") if f.strip()))
    return controls


class V4L2Device:
    """A V4L2 device's controls through ``v4l2-ctl``.

    Parameters
    ----------
    path : str
        The device, e.g. ``/dev/video2``.
    run : callable
        ``subprocess.run`` or a stand-in with its signature (``argv, capture_output=True,
        text=True, timeout=...``) returning an object with ``returncode``, ``stdout``,
        ``stderr``.
    timeout_s : float
        Longest a ``v4l2-ctl`` call may take, s.
    """

    def __init__(self, path: str, run=subprocess.run, timeout_s: float = 5.0):
        self.path = str(path)
        self._run = run
        self.timeout_s = timeout_s

    def _call(self, *args: str):
        argv = ["v4l2-ctl", "-d", self.path, *args]
        try:
            result = self._run(argv, capture_output=True, text=True, timeout=self.timeout_s)
        except FileNotFoundError:
            raise V4L2Error("v4l2-ctl not found: install v4l-utils", "failed") from None
        except (OSError, subprocess.SubprocessError) as exc:
            raise V4L2Error(f"{self.path}: v4l2-ctl failed: {exc}", "failed") from None
        return result

    def list_controls(self) -> dict[str, Control]:
        """The device's controls (``--list-ctrls``).

        Raises
        ------
        V4L2Error
            When the device cannot be queried (kind ``failed``).
        """
        result = self._call("--list-ctrls")
        if result.returncode != 0:
            raise V4L2Error(f"{self.path}: cannot list controls: {_first_line(result)}", "failed")
        return parse_controls(result.stdout)

    def set_control(self, name: str, value: int) -> None:
        """Set one control (``--set-ctrl name=value``).

        Raises
        ------
        V4L2Error
            ``missing`` when the device has no such control, ``refused`` when it would not
            take the value (v4l2-ctl reports that on stderr, older versions with exit code 0).
        """
        result = self._call("--set-ctrl", f"{name}={int(value)}")
        message = (result.stderr or "").strip()
        if "unknown control" in message:
            raise V4L2Error(f"{self.path}: no control {name!r}", "missing")
        if result.returncode != 0 or message:
            raise V4L2Error(f"{self.path}: {name}={value} refused: {_first_line(result)}", "refused")

    def get_control(self, name: str) -> int:
        """One control's value (``--get-ctrl name``).

        Raises
        ------
        V4L2Error
            ``missing`` for an unknown control, ``failed`` for an answer that is not a number.
        """
        result = self._call("--get-ctrl", name)
        message = (result.stderr or "").strip()
        if "unknown control" in message:
            raise V4L2Error(f"{self.path}: no control {name!r}", "missing")
        m = re.search(rf"^\s*{re.escape(name)}:\s*(-?\d+)", result.stdout or "", re.MULTILINE)
        if result.returncode != 0 or m is None:
            raise V4L2Error(f"{self.path}: cannot read {name}: {_first_line(result)}", "failed")
        return int(m[1])


def _first_line(result) -> str:
    text = (result.stderr or "").strip() or (result.stdout or "").strip()
    return text.splitlines()[0] if text else f"exit code {result.returncode}"


@dataclass(frozen=True)
class SettingsReport:
    """What :func:`apply_settings` did, keyed by logical control name (:data:`CONTROL_NAMES`).

    Attributes
    ----------
    device : str
    stage : str
    names : dict
        Logical name -> the V4L2 name the device uses for it.
    set : dict
        Logical name -> the value the device holds afterwards (read back).
    adjusted : dict
        Logical name -> (requested, held) where the device kept another value (clamped to its
        range or rounded to its step).
    missing : tuple of str
        Logical names the device has no control for (in neither spelling).
    refused : dict
        Logical name -> the reason the device did not take it.
    error : str
        Why nothing could be set (the controls could not be listed); empty otherwise.
    """

    device: str
    stage: str
    names: dict = field(default_factory=dict)
    set: dict = field(default_factory=dict)
    adjusted: dict = field(default_factory=dict)
    missing: tuple = ()
    refused: dict = field(default_factory=dict)
    error: str = ""

    @property
    def complete(self) -> bool:
        """Every control was set to exactly the requested value."""
        return not (self.error or self.missing or self.refused or self.adjusted)


def apply_settings(device: V4L2Device, settings: CameraSettings) -> SettingsReport:
    """Set a stage's controls on a device, in :meth:`CameraSettings.controls` order.

    The device's control list decides each control's spelling. A manual value whose automatic
    mode could not be switched off is not set (refused, with that reason). Each value set is
    read back.

    Returns
    -------
    SettingsReport
        Never raises for a device that misbehaves: that is in the report.
    """
    try:
        available = device.list_controls()
    except V4L2Error as exc:
        return SettingsReport(device.path, settings.stage, error=str(exc))
    names, done, adjusted, missing, refused = {}, {}, {}, [], {}
    for logical, value in settings.controls():
        name = next((n for n in CONTROL_NAMES[logical] if n in available), None)
        if name is None:
            missing.append(logical)
            continue
        names[logical] = name
        auto = REQUIRES_MANUAL.get(logical)
        if auto in refused:
            refused[logical] = f"not set: {auto} could not be switched off"
            continue
        try:
            device.set_control(name, value)
        except V4L2Error as exc:
            if exc.kind == "missing":
                missing.append(logical)
                names.pop(logical)
            else:
                refused[logical] = str(exc)
            continue
        try:
            held = device.get_control(name)
        except V4L2Error:
            held = value  # set without complaint; a device that cannot be read is trusted
        done[logical] = held
        if held != value:
            adjusted[logical] = (value, held)
    return SettingsReport(device.path, settings.stage, names, done, adjusted, tuple(missing), refused)


# ---------------------------------------------------------------------------------------------
# Capture
# ---------------------------------------------------------------------------------------------

# Table 5.1: the C920 delivers 1080p at 30 fps; it does so only as MJPEG (uncompressed YUYV
# 1920x1080 at 2 bytes a pixel is about 5 fps over its USB 2.0 link).
DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FPS, DEFAULT_FOURCC = 1920, 1080, 30.0, "MJPG"


@dataclass(frozen=True)
class CaptureFormat:
    """Frame size (px), rate (frames/s) and pixel format (a four-character code)."""

    width: int
    height: int
    fps: float
    fourcc: str

    def describe(self) -> str:
        return f"{self.width}x{self.height} {self.fourcc} at {self.fps:g} fps"


@dataclass(frozen=True)
class CaptureReport:
    """What :func:`open_capture` asked for and what the device or file gives.

    ``requested`` is None for a file (its format is what it is). ``frame_count`` is the
    file's number of frames, None for a device.
    """

    source: str
    backend: str
    requested: CaptureFormat | None
    actual: CaptureFormat
    frame_count: int | None = None

    @property
    def differences(self) -> tuple:
        """Each requested property the device did not accept, as ``"fps: asked 30, got 5"``."""
        if self.requested is None:
            return ()
        out = []
        for name in ("width", "height", "fps", "fourcc"):
            asked, got = getattr(self.requested, name), getattr(self.actual, name)
            same = math.isclose(asked, got, rel_tol=0.01) if name == "fps" else asked == got
            if not same:
                out.append(f"{name}: asked {asked:g}, got {got:g}" if name == "fps"
                           else f"{name}: asked {asked}, got {got}")
        return tuple(out)


def _fourcc_text(code: float) -> str:
    code = int(code)
    return "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)).strip("\0 ") if code > 0 else ""


def _actual_format(capture) -> CaptureFormat:
    return CaptureFormat(int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
                         int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                         float(capture.get(cv2.CAP_PROP_FPS)),
                         _fourcc_text(capture.get(cv2.CAP_PROP_FOURCC)))


def is_device_path(source) -> bool:
    """A V4L2 device (``/dev/...``) rather than a video file."""
    return str(source).startswith("/dev/")


def open_capture(device_or_path, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 fps: float = DEFAULT_FPS, fourcc: str = DEFAULT_FOURCC, read_timeout_s: float = 1.0):
    """Open a camera (V4L2 backend) or a video file (OpenCV's default backend).

    On a device the pixel format is set before the size (a C920 left at YUYV negotiates
    1080p at about 5 fps), then the rate; what the device accepted is read back and reported
    (``report.differences``), never silently taken. A file keeps its own format.

    Parameters
    ----------
    device_or_path : str or Path
        ``/dev/videoN`` (or a link to it) or a video file.
    width, height : int
        Frame size, px.
    fps : float
        Frames per second.
    fourcc : str
        Pixel format, four characters ("MJPG", "YUYV").
    read_timeout_s : float
        Longest a grab may wait on a device, s (where OpenCV supports it), so a camera that
        stops delivering is noticed.

    Returns
    -------
    capture : cv2.VideoCapture
    report : CaptureReport

    Raises
    ------
    ValueError
        Naming the device or file that cannot be opened, or a format value that is wrong.
    """
    source = str(device_or_path)
    if isinstance(width, bool) or not isinstance(width, int) or width <= 0 \
            or isinstance(height, bool) or not isinstance(height, int) or height <= 0:
        raise ValueError(f"{source}: frame size must be positive whole numbers, got {width!r}x{height!r}")
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"{source}: fps must be a positive number, got {fps!r}")
    if not isinstance(fourcc, str) or len(fourcc) != 4:
        raise ValueError(f"{source}: fourcc must be four characters, got {fourcc!r}")
    if not is_device_path(source):
        if not Path(source).is_file():
            raise ValueError(f"{source}: no such video file")
        capture = cv2.VideoCapture(source)
        if not capture.isOpened():
            capture.release()
            raise ValueError(f"{source}: cannot be read as a video file")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        return capture, CaptureReport(source, "file", None, _actual_format(capture),
                                      count if count > 0 else None)
    capture = cv2.VideoCapture(source, cv2.CAP_V4L2)
    if not capture.isOpened():
        capture.release()
        raise ValueError(f"{source}: cannot be opened as a V4L2 camera")
    capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc))
    capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    capture.set(cv2.CAP_PROP_FPS, fps)
    if hasattr(cv2, "CAP_PROP_READ_TIMEOUT_MSEC"):
        capture.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, read_timeout_s * 1000.0)
    requested = CaptureFormat(width, height, float(fps), fourcc)
    return capture, CaptureReport(source, "v4l2", requested, _actual_format(capture))


# ---------------------------------------------------------------------------------------------
# The source
# ---------------------------------------------------------------------------------------------

#: Mounting rotations, degrees clockwise: the turn that makes a camera's frames upright.
ROTATIONS = (0, 90, 180, 270)
_CV2_ROTATE = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


def readout_for_rotation(rotation: int) -> str:
    """The rolling-shutter readout (:data:`vreelab.camera.timing.READOUTS`) of a rotated camera.

    The sensor's rows run top to bottom; turned by 90 degrees clockwise they become the
    image's columns from right to left (``columns-reversed``), by 270 degrees from left to
    right (``columns``).

    Raises
    ------
    ValueError
        For 180 degrees (rows from the bottom up have no readout name) or another angle.
    """
    readouts = {0: "rows", 90: "columns-reversed", 270: "columns"}
    if rotation not in readouts:
        raise ValueError(f"rotation: no readout for {rotation!r} degrees (one of 0, 90, 270)")
    return readouts[rotation]


def rotate_image(image, rotation: int):
    """A frame turned by ``rotation`` degrees clockwise (0, 90, 180, 270); (H, W[, 3]) -> same kind."""
    return image if rotation == 0 else cv2.rotate(image, _CV2_ROTATE[rotation])


def to_gray(image):
    """An IR frame as one grey channel (H, W) uint8.

    The project's rule for an IR frame stored in colour (:func:`vreelab.sources.read_gray`):
    OpenCV's BGR -> grey, BT.601 luma. The IR webcam's three channels carry the same
    near-infrared signal, so the luma is that signal.
    """
    if image.ndim == 2:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(image, code)


@dataclass(frozen=True)
class CameraSpec:
    """One camera of a :class:`CameraSource`.

    Attributes
    ----------
    name : str
        The camera's name, as in the camera file.
    identity : str
        Its by-id name or serial (:func:`resolve_device`), a device path, or a video file that
        stands in for it.
    role : str
        "ir" (frames become one grey channel) or "rgb" (BGR frames).
    rotation : int
        Degrees clockwise that make its frames upright (:data:`ROTATIONS`; the thesis'
        portrait IR cameras: 90 or 270).
    settings : CameraSettings or None
        Controls applied to a device when it is opened (None: left as they are).
    width, height, fps, fourcc
        The capture format asked of a device (see :func:`open_capture`).
    """

    name: str
    identity: str
    role: str = "ir"
    rotation: int = 0
    settings: CameraSettings | None = None
    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    fps: float = DEFAULT_FPS
    fourcc: str = DEFAULT_FOURCC

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"camera name: expected a non-empty name, got {self.name!r}")
        if not isinstance(self.identity, str | os.PathLike) or not str(self.identity):
            raise ValueError(f"camera {self.name}: identity: expected a by-id name, serial, device "
                             f"or file, got {self.identity!r}")
        object.__setattr__(self, "identity", str(self.identity))
        if self.role not in ROLES:
            raise ValueError(f"camera {self.name}: role: expected one of {ROLES}, got {self.role!r}")
        if self.rotation not in ROTATIONS or isinstance(self.rotation, bool):
            raise ValueError(f"camera {self.name}: rotation: expected one of {ROTATIONS} degrees, "
                             f"got {self.rotation!r}")
        if self.settings is not None and not isinstance(self.settings, CameraSettings):
            raise ValueError(f"camera {self.name}: settings: expected CameraSettings, got "
                             f"{type(self.settings).__name__}")


#: Camera states: opening, delivering, not delivering (being reopened; a file that ended),
#: cannot be opened (retried), stopped by :meth:`CameraSource.close`.
STARTING, RUNNING, STALLED, FAILED, CLOSED = "starting", "running", "stalled", "failed", "closed"
CAMERA_STATES = (STARTING, RUNNING, STALLED, FAILED, CLOSED)


@dataclass(frozen=True)
class CameraStatus:
    """One camera's state, a snapshot (:meth:`CameraSource.status`).

    Attributes
    ----------
    camera : str
    state : str
        One of :data:`CAMERA_STATES`.
    reason : str
        Why it is stalled or failed; empty while running.
    device : str or None
        The resolved device path or file.
    frames : int
        Frames delivered.
    dropped : int
        Frames missing between delivered ones: an interval of more than 1.5 frame periods
        counts the whole periods it spans beyond the first.
    discarded : int
        Frames delivered by the camera but dropped because the consumer had not taken them.
    fps : float
        Measured rate over the recent frames, frames/s (0 before two frames).
    last_timestamp_s : float or None
        The newest frame's timestamp, s.
    opens : int
        Times the camera was opened (1 + reopens).
    capture : CaptureReport or None
    settings : SettingsReport or None
    """

    camera: str
    state: str
    reason: str
    device: str | None
    frames: int
    dropped: int
    discarded: int
    fps: float
    last_timestamp_s: float | None
    opens: int
    capture: CaptureReport | None = None
    settings: SettingsReport | None = None


# Measured rate over the last second of frames at 30 fps.
_RATE_WINDOW = 30
# An interval over 1.5 frame periods means at least one frame is missing (between 1 and 2
# periods it is the nearest whole number of periods).
_DROP_FACTOR = 1.5


class _Reader:
    """One camera's thread and its counters (all guarded by ``lock``)."""

    def __init__(self, spec: CameraSpec, source: CameraSource):
        self.spec = spec
        self.source = source
        self.lock = threading.Lock()
        self.is_file = not is_device_path(spec.identity) and Path(spec.identity).is_file()
        self.state, self.reason = STARTING, ""
        self.device = None
        self.frames = self.dropped = self.discarded = self.opens = 0
        self.index = -1
        self.times = deque(maxlen=_RATE_WINDOW)
        self.capture_report = None
        self.settings_report = None
        self.finished = False
        self.thread = threading.Thread(target=self._run, name=f"camera-{spec.name}", daemon=True)

    # -- the thread ------------------------------------------------------------------------
    def _run(self):
        capture = None
        stop = self.source._stop
        try:
            while not stop.is_set():
                if capture is None:
                    capture = self._open()
                    if capture is None:
                        stop.wait(self.source.reopen_interval_s)
                        continue
                    due = self.source._clock()
                try:
                    ok = capture.grab()
                    timestamp = self.source._clock()
                    image = capture.retrieve()[1] if ok else None
                except Exception as exc:  # a backend that raises is a read that failed
                    ok, image, timestamp = False, None, None
                    self._set_state(STALLED, f"read failed: {exc}")
                if not ok or image is None or getattr(image, "size", 0) == 0:
                    capture.release()
                    capture = None
                    if self.is_file:
                        self._set_state(STALLED, f"end of file after {self.frames} frames")
                        break
                    with self.lock:
                        if self.state != STALLED:
                            self.state, self.reason = STALLED, "read failed"
                    stop.wait(self.source.reopen_interval_s)
                    continue
                try:
                    frame = self._frame(image, timestamp)
                except Exception as exc:  # a frame that cannot be converted is skipped
                    self._set_state(RUNNING, f"frame skipped: {exc}")
                    continue
                self.source._deliver(self, frame)
                if self.is_file and self.source.pace_files:
                    due += 1.0 / self._nominal_fps()
                    stop.wait(max(0.0, due - self.source._clock()))
        finally:
            if capture is not None:
                capture.release()
            with self.lock:
                self.finished = True
                if stop.is_set():
                    self.state, self.reason = CLOSED, ""
            self.source._wake()

    def _open(self):
        spec = self.spec
        try:
            path = spec.identity if self.is_file else resolve_device(spec.identity, self.source.by_id_dir)
            with self.lock:
                self.device = path
            capture, report = self.source._open(path, width=spec.width, height=spec.height,
                                                fps=spec.fps, fourcc=spec.fourcc)
        except Exception as exc:  # a camera that cannot be opened is a status, retried
            self._set_state(FAILED, str(exc))
            return None
        settings_report = None
        if spec.settings is not None and not self.is_file:
            try:
                settings_report = apply_settings(self.source._device(path), spec.settings)
            except Exception as exc:  # settings that fail leave the camera running
                settings_report = SettingsReport(path, spec.settings.stage, error=str(exc))
        with self.lock:
            self.opens += 1
            self.capture_report = report
            self.settings_report = settings_report
            if self.state in (STARTING, FAILED):
                self.state, self.reason = STARTING, ""
        return capture

    def _nominal_fps(self) -> float:
        report = self.capture_report
        fps = report.actual.fps if report is not None else 0.0
        return fps if fps > 0 else self.spec.fps

    def _frame(self, image, timestamp: float) -> Frame:
        if self.spec.role == "ir":
            image = to_gray(image)
        image = rotate_image(image, self.spec.rotation)
        period = 1.0 / self._nominal_fps()
        with self.lock:
            step = 1
            if self.times and not self.is_file:  # a file drops nothing; its reading is not paced by time
                interval = timestamp - self.times[-1]
                if interval > _DROP_FACTOR * period:
                    step = max(2, round(interval / period))
            self.index += step
            self.dropped += step - 1
            self.frames += 1
            self.times.append(timestamp)
            self.state, self.reason = RUNNING, ""
            return Frame(self.spec.name, self.index, float(timestamp), image)

    def _set_state(self, state: str, reason: str):
        with self.lock:
            self.state, self.reason = state, reason

    # -- snapshots -------------------------------------------------------------------------
    def status(self, now: float) -> CameraStatus:
        with self.lock:
            state, reason = self.state, self.reason
            last = self.times[-1] if self.times else None
            if state == RUNNING and last is not None and now - last > self.source.stall_after_s:
                state, reason = STALLED, f"no frame for {now - last:.1f} s"
            n = len(self.times)
            span = self.times[-1] - self.times[0] if n > 1 else 0.0
            fps = (n - 1) / span if span > 0 else 0.0
            return CameraStatus(self.spec.name, state, reason, self.device, self.frames, self.dropped,
                                self.discarded, fps, last, self.opens, self.capture_report,
                                self.settings_report)


class CameraSource:
    """Frames from several cameras at once, in arrival order (thesis 5.2.1, Ch. 7).

    A reader thread per camera grabs frames as the camera delivers them (webcams are not
    synchronised), stamps each with ``clock()`` right after the grab, converts an IR frame to
    one grey channel (:func:`to_gray`), turns it upright (:func:`rotate_image`) and queues it.
    A camera that cannot be opened, or stops delivering, is a status, never an exception: it is
    reopened every ``reopen_interval_s`` while the others go on. A video file given as a
    camera's identity is read through the same code; it ends (state "stalled") instead of
    being reopened, and its reader waits for the consumer instead of discarding.

    Parameters
    ----------
    cameras : sequence of CameraSpec
    clock : callable
        The host's monotonic clock, s (DESIGN "One clock").
    open : callable
        :func:`open_capture` or a stand-in with its signature.
    device : callable
        ``path -> V4L2Device`` for the settings of a device.
    by_id_dir : str or Path
        Where :func:`resolve_device` looks.
    reopen_interval_s : float
        Wait between attempts to open a camera that failed or stopped, s.
    stall_after_s : float
        A running camera with no frame for this long is reported stalled, s.
    max_queued : int or None
        Frames held for the consumer (default 8 per camera, a quarter of a second at 30 fps:
        a 1080p BGR frame is 6 MB); a camera's frame that does not fit pushes out the oldest
        (counted as discarded).
    pace_files : bool
        Deliver a file's frames at its frame rate (True), or as fast as they are taken.

    Examples
    --------
    >>> source = CameraSource([CameraSpec("left-high", "usb-046d_HD_Pro_Webcam_C920_ABCD1234-video-index0",
    ...                                   rotation=270, settings=TRACKING)])  # doctest: +SKIP
    >>> with source:                                                           # doctest: +SKIP
    ...     for frame in source.poll(0.05): ...
    """

    def __init__(self, cameras, clock=time.monotonic, open=open_capture, device=V4L2Device,
                 by_id_dir=BY_ID_DIR, reopen_interval_s: float = 1.0, stall_after_s: float = 1.0,
                 max_queued: int | None = None, pace_files: bool = True):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("cameras: no camera given")
        for spec in cameras:
            if not isinstance(spec, CameraSpec):
                raise ValueError(f"cameras: expected CameraSpec, got {type(spec).__name__}")
        names = [spec.name for spec in cameras]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"cameras: name {twice[0]!r} given more than once")
        for name, value in (("reopen_interval_s", reopen_interval_s), ("stall_after_s", stall_after_s)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"{name}: expected a positive number of seconds, got {value!r}")
        if max_queued is None:
            max_queued = 8 * len(cameras)
        if isinstance(max_queued, bool) or not isinstance(max_queued, int) or max_queued < 1:
            raise ValueError(f"max_queued: expected a positive whole number, got {max_queued!r}")
        self._clock = clock
        self._open = open
        self._device = device
        self.by_id_dir = by_id_dir
        self.reopen_interval_s = float(reopen_interval_s)
        self.stall_after_s = float(stall_after_s)
        self.max_queued = max_queued
        self.pace_files = pace_files
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._queue: deque[Frame] = deque()
        self._readers = {spec.name: _Reader(spec, self) for spec in cameras}
        self._started = False

    @property
    def cameras(self) -> tuple:
        """The camera names, in the order given."""
        return tuple(self._readers)

    def start(self) -> CameraSource:
        """Start the reader threads (once; :meth:`poll` and :meth:`frames` start them too)."""
        with self._cond:
            if self._started or self._stop.is_set():
                return self
            self._started = True
        for reader in self._readers.values():
            reader.thread.start()
        return self

    def _deliver(self, reader: _Reader, frame: Frame):
        with self._cond:
            if reader.is_file:
                while len(self._queue) >= self.max_queued and not self._stop.is_set():
                    self._cond.wait(0.1)
            while len(self._queue) >= self.max_queued:
                old = self._queue.popleft()
                pushed = self._readers[old.camera]
                with pushed.lock:
                    pushed.discarded += 1
            self._queue.append(frame)
            self._cond.notify_all()

    def _wake(self):
        with self._cond:
            self._cond.notify_all()

    def _done(self) -> bool:
        return self._stop.is_set() or all(r.finished for r in self._readers.values())

    def poll(self, timeout_s: float = 0.0) -> list[Frame]:
        """The frames that have arrived, oldest first; waits up to ``timeout_s`` for a first one.

        Returns an empty list when none came (or the source is closed or every camera ended).
        """
        self.start()
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._queue and not self._done():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            frames = list(self._queue)
            self._queue.clear()
            self._cond.notify_all()
        return frames

    def frames(self):
        """Yield every frame in arrival order until :meth:`close` or until every camera ended.

        Devices never end by themselves (they are reopened), so with devices this runs until
        closed.
        """
        while True:
            batch = self.poll(0.1)
            yield from batch
            if not batch and self._done():
                with self._cond:
                    if not self._queue:
                        return

    def status(self) -> dict[str, CameraStatus]:
        """Camera name -> its :class:`CameraStatus` now."""
        now = self._clock()
        return {name: reader.status(now) for name, reader in self._readers.items()}

    def close(self, timeout_s: float = 2.0):
        """Stop every reader thread and release the cameras (waits up to ``timeout_s`` each)."""
        self._stop.set()
        self._wake()
        for reader in self._readers.values():
            if reader.thread.is_alive():
                reader.thread.join(timeout_s)
            with reader.lock:
                reader.state, reader.reason = CLOSED, ""

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
