"""The optical component: IR marker positions from the IR cameras (thesis 4.3, 5.2.1, Fig. 4.4).

One module per stage of the tracking pipeline: ``masks`` (region of interest and IR
interference), ``blobs`` (marker detection, compiled kernels in ``_blob_kernels``),
``correspondence`` (epipolar matching and triangulation), ``allocation`` (which point is which
limb), ``kalman`` (predictive filtering of each marker) and ``tracker`` (the stages composed:
frame sets paired by timestamp as in the thesis, or asynchronous single-camera updates).
"""

from .allocation import (
    Allocation,
    AllocationParameters,
    LimbAllocator,
    NearestPointAllocator,
    SingleMarkerAllocator,
    check_points,
    labels_of,
)
from .blobs import (
    CENTROIDS,
    FRINGE_PX,
    MAX_AREA_PX,
    MAX_BRIGHT_FRACTION,
    MIN_AREA_PX,
    THRESHOLD_DN,
    WINDOW_RADIUS_PX,
    Blobs,
    detect_blobs,
)
from .correspondence import (
    CorrespondenceParameters,
    Correspondences,
    correspond,
    epipolar_distance_px,
)
from .kalman import (
    MODELS,
    KalmanParameters,
    MarkerFilter,
    gate_distance,
    midframe_times,
    process_noise,
    transition_matrix,
)
from .masks import (
    INTERFERENCE_DILATE_PX,
    INTERFERENCE_THRESHOLD_DN,
    apply_mask,
    combine_masks,
    interference_mask,
    roi_mask,
)
from .tracker import (
    AsyncTracker,
    PairedTracker,
    TrackerParameters,
    TrackOutput,
    detect_all,
    locate_frame_set,
    pair_frames,
)
from .volume import (
    MIN_VIEWS,
    VOLUME_STEP_MM,
    WALL_MARGIN_MM,
    check_volume,
    inside_volume,
    tracking_volume,
)

__all__ = [
    "CENTROIDS",
    "FRINGE_PX",
    "INTERFERENCE_DILATE_PX",
    "INTERFERENCE_THRESHOLD_DN",
    "MAX_AREA_PX",
    "MAX_BRIGHT_FRACTION",
    "MIN_AREA_PX",
    "MIN_VIEWS",
    "MODELS",
    "THRESHOLD_DN",
    "VOLUME_STEP_MM",
    "WALL_MARGIN_MM",
    "WINDOW_RADIUS_PX",
    "Allocation",
    "AllocationParameters",
    "AsyncTracker",
    "Blobs",
    "CorrespondenceParameters",
    "Correspondences",
    "KalmanParameters",
    "LimbAllocator",
    "MarkerFilter",
    "NearestPointAllocator",
    "PairedTracker",
    "SingleMarkerAllocator",
    "TrackOutput",
    "TrackerParameters",
    "apply_mask",
    "check_points",
    "check_volume",
    "combine_masks",
    "correspond",
    "detect_all",
    "detect_blobs",
    "epipolar_distance_px",
    "gate_distance",
    "inside_volume",
    "interference_mask",
    "labels_of",
    "locate_frame_set",
    "midframe_times",
    "pair_frames",
    "process_noise",
    "roi_mask",
    "tracking_volume",
    "transition_matrix",
]
