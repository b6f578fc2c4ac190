"""Real cameras as a source (vreelab.sources.cameras): video files through the same capture code,
a fake v4l2-ctl for the controls, fake captures for stalls and reopening, by-id links in a folder."""

import os
import threading
import time

import cv2
import numpy as np
import pytest

from vreelab.sources import (
    CALIBRATION,
    TRACKING,
    CameraSettings,
    CameraSource,
    CameraSpec,
    V4L2Device,
    apply_settings,
    open_capture,
    resolve_device,
)
from vreelab.sources.cameras import (
    CONTROL_NAMES,
    FAILED,
    RUNNING,
    STALLED,
    parse_controls,
    readout_for_rotation,
    rotate_image,
)

W, H = 160, 120
PERIOD = 1 / 30


# ---------------------------------------------------------------------------------------------
# Video files standing in for cameras
# ---------------------------------------------------------------------------------------------

def written_frame(index: int) -> np.ndarray:
    """A grey gradient (asymmetric, so a rotation shows) with the frame number drawn, BGR."""
    y, x = np.mgrid[0:H, 0:W]
    gray = (40 + x * 0.8 + y * 0.4 + 3 * index).clip(0, 255).astype(np.uint8)
    cv2.putText(gray, str(index), (10, 80), cv2.FONT_HERSHEY_SIMPLEX, 1.8, 255, 4)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def write_video(path, count: int, fps: float = 30.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert writer.isOpened()
    for i in range(count):
        writer.write(written_frame(i))
    writer.release()
    return path


class StepClock:
    """A monotonic clock that moves one frame period on each call (thread-safe)."""

    def __init__(self, step=PERIOD):
        self.step, self.t, self.lock = step, 0.0, threading.Lock()

    def __call__(self):
        with self.lock:
            self.t += self.step
            return self.t


def nearest_written(image, count, transform):
    """Index of the written frame (after ``transform``) closest to ``image``, and its mean error."""
    errors = [np.mean((image.astype(float) - transform(written_frame(i)).astype(float)) ** 2)
              for i in range(count)]
    best = int(np.argmin(errors))
    mae = np.mean(np.abs(image.astype(float) - transform(written_frame(best)).astype(float)))
    return best, mae


def collect(source, want: dict, limit_s=30.0):
    """Poll until every camera in ``want`` delivered that many frames (or the source ends)."""
    frames, deadline = [], time.monotonic() + limit_s
    while time.monotonic() < deadline:
        frames += source.poll(0.05)
        counts = {name: sum(f.camera == name for f in frames) for name in want}
        if all(counts[n] >= want[n] for n in want):
            break
    return frames


def wait_for(predicate, limit_s=30.0):
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_open_capture_reads_a_file_and_reports_its_own_format(tmp_path):
    path = write_video(tmp_path / "cam.avi", 12)
    capture, report = open_capture(path)
    try:
        assert report.backend == "file" and report.requested is None and report.differences == ()
        assert (report.actual.width, report.actual.height, report.actual.fourcc) == (W, H, "MJPG")
        assert report.actual.fps == pytest.approx(30.0)
        assert report.frame_count == 12
        ok, image = capture.read()
        assert ok and image.shape == (H, W, 3)
    finally:
        capture.release()


def test_open_capture_names_what_is_wrong(tmp_path):
    with pytest.raises(ValueError, match=r"nothing\.avi: no such video file"):
        open_capture(tmp_path / "nothing.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(ValueError, match=r"junk\.avi: cannot be read"):
        open_capture(tmp_path / "junk.avi")
    path = write_video(tmp_path / "cam.avi", 2)
    with pytest.raises(ValueError, match="fourcc must be four characters"):
        open_capture(path, fourcc="MJPEG")
    with pytest.raises(ValueError, match="fps must be a positive number"):
        open_capture(path, fps=0)
    with pytest.raises(ValueError, match="frame size"):
        open_capture(path, width=-1)


def test_a_capture_report_names_what_a_device_did_not_accept():
    from vreelab.sources.cameras import CaptureFormat, CaptureReport

    # A C920 left at YUYV: 1080p negotiated at 5 fps.
    report = CaptureReport("/dev/video0", "v4l2", CaptureFormat(1920, 1080, 30.0, "MJPG"),
                           CaptureFormat(1920, 1080, 5.0, "YUYV"))
    assert report.differences == ("fps: asked 30, got 5", "fourcc: asked MJPG, got YUYV")
    same = CaptureReport("/dev/video0", "v4l2", CaptureFormat(1920, 1080, 30.0, "MJPG"),
                         CaptureFormat(1920, 1080, 30.0, "MJPG"))
    assert same.differences == ()


def test_ir_frames_arrive_in_order_grey_and_upright(tmp_path):
    count = 12
    path = write_video(tmp_path / "left-high.avi", count)
    spec = CameraSpec("left-high", str(path), role="ir", rotation=90)
    with CameraSource([spec], clock=StepClock(), pace_files=False) as source:
        frames = list(source.frames())
        status = source.status()["left-high"]
    assert [f.index for f in frames] == list(range(count))
    assert all(f.camera == "left-high" for f in frames)
    clockwise_grey = lambda bgr: np.rot90(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), -1)  # noqa: E731
    for frame in frames:
        assert frame.image.dtype == np.uint8 and frame.image.shape == (W, H)  # portrait, one channel
        best, mae = nearest_written(frame.image, count, clockwise_grey)
        assert best == frame.index
        assert mae < 3.0  # MJPEG artefacts only
    times = np.array([f.timestamp_s for f in frames])
    np.testing.assert_allclose(np.diff(times), PERIOD)  # one grab, one clock reading
    assert status.frames == count and status.dropped == 0 and status.opens == 1
    assert status.fps == pytest.approx(30.0)
    assert status.state == STALLED and status.reason == f"end of file after {count} frames"
    assert source.status()["left-high"].state == "closed"


def test_rgb_frames_stay_bgr_and_turn_the_other_way(tmp_path):
    count = 6
    path = write_video(tmp_path / "rgb.avi", count)
    spec = CameraSpec("left-rgb", str(path), role="rgb", rotation=270)
    with CameraSource([spec], clock=StepClock(), pace_files=False) as source:
        frames = list(source.frames())
    assert [f.index for f in frames] == list(range(count))
    counter_clockwise = lambda bgr: np.rot90(bgr, 1)  # noqa: E731
    for frame in frames:
        assert frame.image.shape == (W, H, 3)
        best, mae = nearest_written(frame.image, count, counter_clockwise)
        assert best == frame.index and mae < 3.0


def test_when_one_file_ends_the_other_goes_on_and_the_ended_one_is_stalled(tmp_path):
    short = write_video(tmp_path / "a.avi", 5)
    long = write_video(tmp_path / "b.avi", 40)
    specs = [CameraSpec("a", str(short)), CameraSpec("b", str(long))]
    with CameraSource(specs, clock=StepClock(), pace_files=False, max_queued=2) as source:
        frames = collect(source, {"b": 40})
        assert wait_for(lambda: source.status()["a"].state == STALLED)
        status = source.status()
    a = [f.index for f in frames if f.camera == "a"]
    b = [f.index for f in frames if f.camera == "b"]
    assert a == list(range(5)) and b == list(range(40))
    assert status["a"].state == STALLED and status["a"].reason == "end of file after 5 frames"
    assert status["a"].frames == 5 and status["b"].frames == 40
    assert status["a"].discarded == status["b"].discarded == 0  # files wait for the consumer


def test_a_camera_that_cannot_be_found_is_a_status_while_the_others_deliver(tmp_path):
    video = write_video(tmp_path / "b.avi", 8)
    by_id = tmp_path / "by-id"
    by_id.mkdir()
    specs = [CameraSpec("a", "NOSUCHSERIAL"), CameraSpec("b", str(video))]
    with CameraSource(specs, clock=StepClock(), by_id_dir=by_id, pace_files=False,
                      reopen_interval_s=0.01) as source:
        frames = collect(source, {"b": 8})
        status = source.status()
    assert [f.index for f in frames if f.camera == "b"] == list(range(8))
    assert not [f for f in frames if f.camera == "a"]
    assert status["a"].state == FAILED and "'NOSUCHSERIAL'" in status["a"].reason
    assert status["a"].frames == 0 and status["a"].opens == 0


# ---------------------------------------------------------------------------------------------
# Fake devices: stalls, gaps, reopening
# ---------------------------------------------------------------------------------------------

class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class FakeCapture:
    """A capture whose grabs move the clock by the given intervals, then fail (or block)."""

    def __init__(self, clock, intervals, block: threading.Event | None = None):
        self.clock, self.intervals, self.block = clock, list(intervals), block
        self.grabs = 0
        self.released = False

    def grab(self):
        if self.grabs >= len(self.intervals):
            if self.block is not None:
                self.block.wait(10)
            return False
        self.clock.t += self.intervals[self.grabs]
        self.grabs += 1
        return True

    def retrieve(self):
        image = np.full((4, 6, 3), self.grabs, np.uint8)
        return True, image

    def release(self):
        self.released = True


def fake_opener(captures):
    """An ``open`` that hands out the captures in turn, then refuses like a missing device."""
    from vreelab.sources.cameras import CaptureFormat, CaptureReport

    calls = []

    def open_(path, **format_):
        calls.append((path, format_))
        if not captures:
            raise ValueError(f"{path}: cannot be opened as a V4L2 camera")
        fmt = CaptureFormat(format_["width"], format_["height"], float(format_["fps"]), format_["fourcc"])
        return captures.pop(0), CaptureReport(path, "v4l2", fmt, fmt)

    return open_, calls


def test_a_device_that_stops_is_reopened_and_its_gaps_count_as_dropped_frames():
    clock = FakeClock()
    # First session: 5 frames, a gap of three periods (two frames missing), 2 more, then the
    # read fails. Second: after a second without frames (30 periods: 29 missing), 3 frames.
    first = FakeCapture(clock, [PERIOD] * 5 + [3 * PERIOD] + [PERIOD] * 2)
    second = FakeCapture(clock, [1.0] + [PERIOD] * 2)
    open_, calls = fake_opener([first, second])
    spec = CameraSpec("left-low", "/dev/video7", settings=None)
    with CameraSource([spec], clock=clock, open=open_, reopen_interval_s=0.01) as source:
        frames = collect(source, {"left-low": 11})
        assert wait_for(lambda: source.status()["left-low"].state == FAILED)
        status = source.status()["left-low"]
    assert [f.index for f in frames] == [0, 1, 2, 3, 4, 7, 8, 9, 39, 40, 41]
    assert status.frames == 11 and status.dropped == 2 + 29
    assert status.opens == 2 and status.reason == "/dev/video7: cannot be opened as a V4L2 camera"
    assert calls[0] == ("/dev/video7", {"width": 1920, "height": 1080, "fps": 30.0, "fourcc": "MJPG"})
    assert first.released and second.released
    # each frame stamped with the clock at its grab
    np.testing.assert_allclose(np.diff([f.timestamp_s for f in frames[:5]]), PERIOD)


def test_a_camera_that_delivers_nothing_for_a_second_is_reported_stalled():
    clock = FakeClock()
    hold = threading.Event()
    capture = FakeCapture(clock, [PERIOD] * 3, block=hold)
    open_, _ = fake_opener([capture])
    source = CameraSource([CameraSpec("right-high", "/dev/video3")], clock=clock, open=open_)
    try:
        frames = collect(source, {"right-high": 3})
        assert [f.index for f in frames] == [0, 1, 2]
        assert source.status()["right-high"].state == RUNNING
        clock.t += 2.0  # the grab hangs: two seconds without a frame
        status = source.status()["right-high"]
        assert status.state == STALLED and status.reason == "no frame for 2.0 s"
    finally:
        hold.set()
        source.close()


def test_the_source_refuses_a_bad_camera_list():
    with pytest.raises(ValueError, match="no camera given"):
        CameraSource([])
    with pytest.raises(ValueError, match="'a' given more than once"):
        CameraSource([CameraSpec("a", "/dev/video0"), CameraSpec("a", "/dev/video2")])
    with pytest.raises(ValueError, match="rotation"):
        CameraSpec("a", "/dev/video0", rotation=45)
    with pytest.raises(ValueError, match="role"):
        CameraSpec("a", "/dev/video0", role="depth")
    with pytest.raises(ValueError, match="settings"):
        CameraSpec("a", "/dev/video0", settings={"gain": 0})


def test_the_readout_names_match_the_rotation_of_the_image():
    sensor = np.repeat(np.arange(H)[:, None], W, axis=1).astype(np.uint8)  # pixel = sensor line
    for rotation in (90, 270):
        upright = rotate_image(sensor, rotation)
        columns = np.arange(upright.shape[1])
        line = columns if readout_for_rotation(rotation) == "columns" else upright.shape[1] - 1 - columns
        np.testing.assert_array_equal(upright, np.broadcast_to(line, upright.shape))
    assert readout_for_rotation(0) == "rows"
    with pytest.raises(ValueError, match="180"):
        readout_for_rotation(180)


# ---------------------------------------------------------------------------------------------
# Controls through a fake v4l2-ctl
# ---------------------------------------------------------------------------------------------

# A C920's controls as v4l2-ctl --list-ctrls prints them, with the names of Linux >= 5.15 ...
C920_CONTROLS = """
User Controls

                     brightness 0x00980900 (int)    : min=0 max=255 step=1 default=128 value=128
                       contrast 0x00980901 (int)    : min=0 max=255 step=1 default=128 value=128
                     saturation 0x00980902 (int)    : min=0 max=255 step=1 default=128 value=128
        white_balance_automatic 0x0098090c (bool)   : default=1 value=1
                           gain 0x00980913 (int)    : min=0 max=255 step=1 default=0 value=0
           power_line_frequency 0x00980918 (menu)   : min=0 max=2 default=2 value=2 (60 Hz)
      white_balance_temperature 0x0098091a (int)    : min=2000 max=6500 step=1 default=4000 value=4000 flags=inactive
                      sharpness 0x0098091b (int)    : min=0 max=255 step=1 default=128 value=128
         backlight_compensation 0x0098091c (int)    : min=0 max=1 step=1 default=0 value=0

Camera Controls

                  auto_exposure 0x009a0901 (menu)   : min=0 max=3 default=3 value=3 (Aperture Priority Mode)
         exposure_time_absolute 0x009a0902 (int)    : min=3 max=2047 step=1 default=250 value=250 flags=inactive
     exposure_dynamic_framerate 0x009a0903 (bool)   : default=0 value=1
                   pan_absolute 0x009a0908 (int)    : min=-36000 max=36000 step=3600 default=0 value=0
                  tilt_absolute 0x009a0909 (int)    : min=-36000 max=36000 step=3600 default=0 value=0
                 focus_absolute 0x009a090a (int)    : min=0 max=250 step=5 default=0 value=0 flags=inactive
     focus_automatic_continuous 0x009a090c (bool)   : default=1 value=1
                  zoom_absolute 0x009a090d (int)    : min=100 max=500 step=1 default=100 value=100
"""  # noqa: E501 (v4l2-ctl's own line length)

# ... and before (the same controls under their older names, an older v4l2-ctl without ids).
OLD_NAMES = {
    "white_balance_automatic": "white_balance_temperature_auto",
    "auto_exposure": "exposure_auto",
    "exposure_time_absolute": "exposure_absolute",
    "exposure_dynamic_framerate": "exposure_auto_priority",
    "focus_automatic_continuous": "focus_auto",
}


def old_listing(text=C920_CONTROLS):
    import re

    out = []
    for line in text.splitlines():
        m = re.match(r"^\s*([a-z_]+) 0x[0-9a-f]+ (.*)$", line)
        if m:
            line = f"{OLD_NAMES.get(m[1], m[1]):>31} {m[2]}"
        out.append(line)
    return "\n".join(out)


class Done:
    def __init__(self, returncode=0, stdout="", stderr=""):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


class FakeV4L2Ctl:
    """Answers like v4l2-ctl over a uvcvideo camera: unknown controls, refusals, manual values
    refused while their automatic mode is on, values clamped to the range and rounded to the step.
    """

    def __init__(self, listing=C920_CONTROLS, refuse=(), old_exit_codes=False):
        self.listing = listing
        self.controls = parse_controls(listing)
        self.values = {name: c.value for name, c in self.controls.items()}
        self.refuse = set(refuse)
        self.old_exit_codes = old_exit_codes  # v4l-utils before 1.20 exit 0 after a failed ioctl
        self.calls = []

    def automatic(self, name):
        auto_of = {"exposure_time_absolute": ("auto_exposure", 3), "exposure_absolute": ("exposure_auto", 3),
                   "focus_absolute": ("focus_automatic_continuous", 1),
                   "white_balance_temperature": ("white_balance_automatic", 1)}
        auto, on = auto_of.get(name, (None, None))
        if auto not in self.values:
            auto = OLD_NAMES.get(auto, auto)
        return auto in self.values and self.values[auto] == on

    def __call__(self, argv, capture_output=True, text=True, timeout=None):
        assert argv[:2] == ["v4l2-ctl", "-d"] and capture_output and text
        self.calls.append(argv[2:])
        args = argv[3:]
        if args == ["--list-ctrls"]:
            return Done(stdout=self.listing)
        if args[0] == "--set-ctrl":
            name, _, raw = args[1].partition("=")
            if name not in self.controls:
                return Done(1, stderr=f"unknown control '{name}'\n")
            if name in self.refuse:
                return Done(0 if self.old_exit_codes else 255, stderr=f"{name}: Input/output error\n")
            if self.automatic(name):
                return Done(0 if self.old_exit_codes else 255, stderr=f"{name}: Permission denied\n")
            c, value = self.controls[name], int(raw)
            if c.minimum is not None:
                value = min(max(value, c.minimum), c.maximum)
                value = c.minimum + round((value - c.minimum) / c.step) * c.step if c.step else value
            self.values[name] = value
            return Done()
        if args[0] == "--get-ctrl":
            name = args[1]
            if name not in self.controls:
                return Done(1, stderr=f"unknown control '{name}'\n")
            return Done(stdout=f"{name}: {self.values[name]}\n")
        raise AssertionError(f"unexpected v4l2-ctl call {argv}")

    def sets(self):
        return [call[2] for call in self.calls if call[1] == "--set-ctrl"]


TRACKING_SETS = ["auto_exposure=1", "exposure_dynamic_framerate=0", "exposure_time_absolute=20",
                 "white_balance_automatic=0", "white_balance_temperature=4000",
                 "focus_automatic_continuous=0", "focus_absolute=0", "gain=0", "brightness=128",
                 "contrast=128"]


def rename_old(command):
    name, _, value = command.partition("=")
    return f"{OLD_NAMES.get(name, name)}={value}"


@pytest.mark.parametrize("spelling", ["current", "old"])
def test_apply_settings_sets_each_control_after_its_automatic_mode_is_off(spelling):
    fake = FakeV4L2Ctl(C920_CONTROLS if spelling == "current" else old_listing())
    report = apply_settings(V4L2Device("/dev/video2", run=fake), TRACKING)
    expected = TRACKING_SETS if spelling == "current" else [rename_old(c) for c in TRACKING_SETS]
    assert fake.calls[0] == ["/dev/video2", "--list-ctrls"]
    assert fake.sets() == expected
    # every set is read back, right after it
    for i, call in enumerate(fake.calls[1:]):
        assert call[1] == ("--set-ctrl" if i % 2 == 0 else "--get-ctrl")
    assert report.complete and report.missing == () and report.refused == {} and report.adjusted == {}
    assert report.set == dict(TRACKING.controls())
    assert report.names["exposure"] == \
        ("exposure_time_absolute" if spelling == "current" else "exposure_absolute")
    assert fake.values[report.names["exposure"]] == 20 and fake.values[report.names["auto_exposure"]] == 1


def test_a_manual_value_set_before_its_automatic_mode_would_be_refused():
    # The ordering matters: the fake camera, like uvcvideo, refuses exposure in auto mode.
    fake = FakeV4L2Ctl()
    device = V4L2Device("/dev/video2", run=fake)
    with pytest.raises(ValueError, match=r"exposure_time_absolute=20 refused: .*Permission denied"):
        device.set_control("exposure_time_absolute", 20)
    assert device.get_control("exposure_time_absolute") == 250


@pytest.mark.parametrize("old_exit_codes", [False, True])
def test_apply_settings_reports_missing_and_refused_controls(old_exit_codes):
    # A webcam without focus controls whose gain fails.
    listing = "\n".join(line for line in C920_CONTROLS.splitlines() if "focus" not in line)
    fake = FakeV4L2Ctl(listing, refuse={"gain"}, old_exit_codes=old_exit_codes)
    report = apply_settings(V4L2Device("/dev/video4", run=fake), CALIBRATION)
    assert report.missing == ("autofocus", "focus")
    assert list(report.refused) == ["gain"] and "Input/output error" in report.refused["gain"]
    assert "/dev/video4" in report.refused["gain"]
    assert not report.complete
    assert report.set == {k: v for k, v in CALIBRATION.controls() if k not in ("autofocus", "focus", "gain")}
    assert not any(c.startswith("focus") for c in fake.sets())


def test_a_manual_value_is_not_sent_when_its_automatic_mode_stays_on():
    fake = FakeV4L2Ctl(refuse={"auto_exposure"})
    report = apply_settings(V4L2Device("/dev/video2", run=fake), TRACKING)
    assert set(report.refused) == {"auto_exposure", "exposure"}
    assert report.refused["exposure"] == "not set: auto_exposure could not be switched off"
    assert not any(c.startswith("exposure_time_absolute") for c in fake.sets())
    assert report.set["focus"] == 0 and report.set["gain"] == 0


def test_values_the_device_clamps_or_rounds_are_reported_as_adjusted():
    settings = CameraSettings("tracking", exposure_100us=5000, gain=0, brightness=128, contrast=128, focus=12)
    fake = FakeV4L2Ctl()
    report = apply_settings(V4L2Device("/dev/video2", run=fake), settings)
    assert report.adjusted == {"exposure": (5000, 2047), "focus": (12, 10)}  # C920: max 2047, step 5
    assert report.set["exposure"] == 2047 and report.set["focus"] == 10 and not report.complete


def test_a_device_that_cannot_be_listed_or_no_v4l2_ctl_is_a_report_not_an_exception():
    gone = V4L2Device("/dev/video9", run=lambda argv, **kw: Done(1, stderr="Cannot open device /dev/video9, "
                                                                              "exiting.\n"))
    report = apply_settings(gone, TRACKING)
    assert report.error == "/dev/video9: cannot list controls: Cannot open device /dev/video9, exiting."
    assert report.set == {} and not report.complete

    def missing(argv, **kw):
        raise FileNotFoundError(argv[0])

    report = apply_settings(V4L2Device("/dev/video0", run=missing), TRACKING)
    assert report.error == "v4l2-ctl not found: install v4l-utils"


def test_both_listing_layouts_parse_to_the_same_controls():
    current, old = parse_controls(C920_CONTROLS), parse_controls(old_listing())
    assert len(current) == len(old) == 17
    focus = current["focus_absolute"]
    assert (focus.type, focus.minimum, focus.maximum, focus.step, focus.default, focus.value) == \
        ("int", 0, 250, 5, 0, 0)
    assert focus.flags == ("inactive",) and current["brightness"].flags == ()
    assert current["auto_exposure"].value == 3 and old["exposure_auto"].value == 3
    assert old["focus_auto"].type == "bool" and old["focus_auto"].minimum is None
    # every logical control a setting uses has a C920 control in each spelling
    for logical, names in CONTROL_NAMES.items():
        assert any(n in current for n in names) and any(n in old for n in names), logical


def test_the_stage_presets_keep_30_fps_and_one_focus_and_read_back_from_data():
    frame_period_100us = round(1 / 30 / 1e-4)
    assert TRACKING.exposure_100us < CALIBRATION.exposure_100us <= frame_period_100us
    assert CALIBRATION.gain > TRACKING.gain and CALIBRATION.contrast > TRACKING.contrast
    assert CALIBRATION.focus == TRACKING.focus
    assert TRACKING.exposure_s == pytest.approx(0.002)
    assert CameraSettings.from_dict(CALIBRATION.to_dict()) == CALIBRATION
    with pytest.raises(ValueError, match="settings: unknown field 'exposure'"):
        CameraSettings.from_dict({**TRACKING.to_dict(), "exposure": 3})
    with pytest.raises(ValueError, match=r"session.cameras\[0\].settings.focus: missing"):
        CameraSettings.from_dict({k: v for k, v in TRACKING.to_dict().items() if k != "focus"},
                                 "session.cameras[0].settings")
    with pytest.raises(ValueError, match="gain: expected a whole number"):
        CameraSettings("tracking", 20, True, 128, 128, 0)
    with pytest.raises(ValueError, match="exposure_100us: out of range"):
        CameraSettings("tracking", 0, 0, 128, 128, 0)


# ---------------------------------------------------------------------------------------------
# by-id names
# ---------------------------------------------------------------------------------------------

CAM1 = "usb-046d_HD_Pro_Webcam_C920_ABCD1234-video-index"
CAM2 = "usb-046d_HD_Pro_Webcam_C920_EFGH5678-video-index"


@pytest.fixture
def by_id(tmp_path):
    folder = tmp_path / "v4l" / "by-id"
    folder.mkdir(parents=True)
    for name, target in ((CAM1 + "0", "video2"), (CAM1 + "1", "video3"),
                         (CAM2 + "0", "video4"), (CAM2 + "1", "video5")):
        (tmp_path / target).touch()
        os.symlink(os.path.join("..", "..", target), folder / name)  # udev's relative links
    return folder


def test_resolve_device_finds_a_camera_by_its_name_or_serial(by_id, tmp_path):
    real = lambda name: os.path.realpath(tmp_path / name)  # noqa: E731
    assert resolve_device(CAM1 + "0", by_id) == real("video2")
    assert resolve_device(CAM1 + "1", by_id) == real("video3")  # asked for by name: given
    assert resolve_device("ABCD1234", by_id) == real("video2")  # the capture node, not metadata
    assert resolve_device("EFGH5678", by_id) == real("video4")
    assert resolve_device("/dev/video7", by_id) == "/dev/video7"


def test_resolve_device_names_the_identity_that_matches_none_or_several(by_id, tmp_path):
    with pytest.raises(ValueError, match=r"camera 'C920': several entries .*ABCD1234-video-index0.*EFGH5678"):
        resolve_device("C920", by_id)
    with pytest.raises(ValueError, match=r"camera 'ZZZZ9999': no entry of .* matches"):
        resolve_device("ZZZZ9999", by_id)
    with pytest.raises(ValueError, match=r"camera 'ABCD1234': no .*nothing .*no V4L2 camera is connected"):
        resolve_device("ABCD1234", tmp_path / "nothing")
    with pytest.raises(ValueError, match="camera identity"):
        resolve_device("  ", by_id)


def test_a_camera_spec_resolves_through_its_serial_when_opened(by_id, tmp_path):
    clock = FakeClock()
    open_, calls = fake_opener([FakeCapture(clock, [PERIOD] * 2)])
    spec = CameraSpec("right-low", "EFGH5678", width=1280, height=720)
    with CameraSource([spec], clock=clock, open=open_, by_id_dir=by_id, reopen_interval_s=0.01) as source:
        frames = collect(source, {"right-low": 2})
        status = source.status()["right-low"]
    assert [f.index for f in frames] == [0, 1]
    assert calls[0] == (os.path.realpath(tmp_path / "video4"),
                        {"width": 1280, "height": 720, "fps": 30.0, "fourcc": "MJPG"})
    assert status.device == os.path.realpath(tmp_path / "video4")


def test_settings_are_applied_to_a_device_when_it_opens(tmp_path):
    clock = FakeClock()
    open_, _ = fake_opener([FakeCapture(clock, [PERIOD] * 2)])
    fakes = {}

    def device(path):
        fakes[path] = FakeV4L2Ctl(old_listing())
        return V4L2Device(path, run=fakes[path])

    spec = CameraSpec("left-high", "/dev/video2", settings=CALIBRATION)
    with CameraSource([spec], clock=clock, open=open_, device=device, reopen_interval_s=0.01) as source:
        collect(source, {"left-high": 2})
        status = source.status()["left-high"]
    assert status.settings.complete and status.settings.stage == "calibration"
    assert fakes["/dev/video2"].values["exposure_absolute"] == 300
    assert fakes["/dev/video2"].values["gain"] == 128


# ---------------------------------------------------------------------------------------------
# Hardware (opt-in: VREELAB_CAMERA=<by-id name or serial of a connected C920>)
# ---------------------------------------------------------------------------------------------

@pytest.mark.skipif(not os.environ.get("VREELAB_CAMERA"), reason="needs a C920: set VREELAB_CAMERA")
def test_a_connected_c920_gives_1080p30_mjpeg_and_takes_the_tracking_settings():
    path = resolve_device(os.environ["VREELAB_CAMERA"])
    report = apply_settings(V4L2Device(path), TRACKING)
    assert report.missing == () and report.refused == {}
    capture, opened = open_capture(path)
    try:
        assert opened.differences == ()
    finally:
        capture.release()
    spec = CameraSpec("c920", os.environ["VREELAB_CAMERA"], rotation=90, settings=TRACKING)
    with CameraSource([spec]) as source:
        frames = collect(source, {"c920": 60})
        status = source.status()["c920"]
    assert frames[-1].image.shape == (1920, 1080)
    assert status.fps == pytest.approx(30.0, rel=0.1)
