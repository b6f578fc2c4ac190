"""Sources of timestamped events: camera frames and IMU samples, from files, recordings or the simulator.

Every source yields :class:`Frame` (one camera image with its capture time; thesis 5.2.1 for
the IR cameras, 5.2.2 for the RGB camera) or IMU samples (thesis 5.2.3) in time order:
``frame`` (the frame), ``images`` (image files), ``imu`` (raw IMU files, the design's CSV or
npz), ``recording`` (a recorded session written and read back, with the simulator's ground
truth) and ``simulator`` (:class:`SimulatedWall`, frames of a simulated scene rendered when
reached). ``vreelab.sources.firmware`` is the tracker firmware's side: its shared test vectors,
the Python reference of its sample loop and its builds (used as a module).
"""

from .cameras import (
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
from .climb import SimulatedClimb
from .frame import Frame, ImuSample
from .images import IMAGE_SUFFIXES, expand_image_paths, read_gray, read_image
from .imu import CSV_COLUMNS, read_imu_file, sample_intervals, write_imu_csv
from .recording import RECORDING_VERSION, Recording, RecordingWriter, read_recording, record_simulation
from .simulator import FrameTruth, SimulatedWall

__all__ = [
    "CALIBRATION",
    "CSV_COLUMNS",
    "IMAGE_SUFFIXES",
    "RECORDING_VERSION",
    "TRACKING",
    "CameraSettings",
    "CameraSource",
    "CameraSpec",
    "Frame",
    "FrameTruth",
    "ImuSample",
    "Recording",
    "RecordingWriter",
    "SimulatedClimb",
    "SimulatedWall",
    "V4L2Device",
    "apply_settings",
    "expand_image_paths",
    "open_capture",
    "read_gray",
    "read_image",
    "read_imu_file",
    "read_recording",
    "record_simulation",
    "resolve_device",
    "sample_intervals",
    "write_imu_csv",
]
