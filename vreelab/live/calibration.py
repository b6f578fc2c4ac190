"""The calibration stage of the live loop (thesis 5.2.1 "Calibration Stage", Fig. 5.17-5.21).

Before tracking, the thesis' application runs three steps per IR camera, each loaded from a
file or redone as the operator chooses: the *extrinsic camera calibration* (one image of the
wall board per camera, at the calibration stage's camera settings), the *ROI selection* (the
operator's polygon) and the *IR interference filtering* (a few seconds of the empty tracking
area at the tracking settings). :func:`calibration_stage` runs them from a
:class:`~vreelab.live.session.Session`: a step is loaded from the session (or the camera
file) unless it is named in ``redo`` or missing, and then computed by the library
(:func:`vreelab.calibration.calibrate_extrinsics`, :func:`vreelab.optical.roi_mask`,
:func:`vreelab.optical.interference_mask`). A camera whose step fails is reported and left
out; the others go on, as the thesis' status signals show each step's state. Nothing is
written here; the caller saves what it wants.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..calibration import WallBoard, calibrate_extrinsics
from ..camera import mask_for_camera
from ..optical import (
    INTERFERENCE_THRESHOLD_DN,
    THRESHOLD_DN,
    combine_masks,
    interference_mask,
    roi_mask,
)

#: The calibration stage's steps per camera, in order (thesis 5.2.1).
STEPS = ("extrinsics", "roi", "interference")
#: What happened in a step: taken from the session or camera file, computed now, or failed.
LOADED, COMPUTED, FAILED = "loaded", "computed", "failed"


@dataclass(frozen=True, eq=False)
class CalibrationReport:
    """What :func:`calibration_stage` did.

    Attributes
    ----------
    steps : dict of str -> dict of str -> dict
        Camera name -> step (:data:`STEPS`) -> ``{"status": "loaded" | "computed" | "failed",
        ...}`` with ``reason`` (failed), ``source`` (where a loaded step came from),
        ``reprojection_error_px`` (computed extrinsics: mean over the board's corners, px),
        ``masked_px`` (masks: pixels masked) and ``frames`` (interference: frames used).
    left_out : tuple of str
        Cameras left out because a step failed.
    rois : dict of str -> tuple of (x, y)
        The ROI polygon of every camera whose ROI was computed (to store in the session).
    interference : dict of str -> ndarray (H, W) bool
        The interference mask of every camera whose mask was computed (to store as a PNG).
    volume_mm : tuple or None
        The tracking volume: the session's, else the default of the calibrated cameras (None
        when fewer than two cameras remain).
    """

    steps: dict
    left_out: tuple
    rois: dict = field(default_factory=dict)
    interference: dict = field(default_factory=dict, repr=False)
    volume_mm: tuple | None = None

    def to_dict(self) -> dict:
        """The report as plain JSON data (no mask bitmaps)."""
        return {"cameras": self.steps, "left_out": list(self.left_out),
                "volume_mm": None if self.volume_mm is None else [list(p) for p in self.volume_mm]}


def calibration_stage(session, cameras, board_frames=None, empty_frames=None, redo=(), rois=None,
                      board: WallBoard | None = None):
    """Load or redo each camera's extrinsics, ROI and interference mask (thesis 5.2.1).

    Parameters
    ----------
    session : Session
        Gives the stored ROI polygons, interference masks and volume, the threshold, and the
        camera file (for the masks it names).
    cameras : sequence of Camera
        The cameras to prepare (usually ``session.load_cameras()``); masks are made for the IR
        cameras only.
    board_frames : mapping of str -> image or Frame, or iterable of Frame, optional
        One image of the wall's ChArUco board per camera (grey (H, W) or BGR uint8), at the
        calibration settings.
    empty_frames : mapping of str -> iterable of images or Frames, optional
        Per IR camera, frames of the empty tracking area at the tracking settings; each
        iterable is read once and lazily.
    redo : iterable of str
        Steps (:data:`STEPS`) to compute even where the session has them.
    rois : mapping of str -> array_like (K, 2), optional
        New ROI polygons, px, for a redone ROI (a camera not given: the whole image).
    board : WallBoard, optional
        Default :class:`vreelab.calibration.WallBoard`.

    Returns
    -------
    cameras : list of Camera
        The cameras whose every step succeeded, with their extrinsics.
    masks : dict of str -> ndarray (H, W) bool
        Per IR camera kept, the filter mask (ROI and interference combined, thesis Fig. 5.21).
    report : CalibrationReport

    Raises
    ------
    ValueError
        For a step name in ``redo`` that is not one of :data:`STEPS`.
    """
    redo = set(redo)
    unknown = redo - set(STEPS)
    if unknown:
        raise ValueError(f"redo: unknown step {sorted(unknown)[0]!r} (known: {', '.join(STEPS)})")
    board_frames = _by_camera(board_frames)
    empty_frames = dict(empty_frames or {})
    new_rois = dict(rois or {})
    # The interference threshold keeps its ratio to a fixed blob threshold (see the constant); with
    # the adaptive one, the constant itself.
    threshold = INTERFERENCE_THRESHOLD_DN if session.threshold_dn is None else \
        session.threshold_dn * INTERFERENCE_THRESHOLD_DN / THRESHOLD_DN
    steps, kept, masks, computed_rois, computed_interference, left_out = {}, [], {}, {}, {}, []
    for camera in cameras:
        name = camera.name
        report = steps.setdefault(name, {})
        camera = _extrinsics(camera, board_frames, "extrinsics" in redo, board, report)
        if camera is not None and camera.role == "ir":
            roi = _roi(session, camera, new_rois, "roi" in redo, report, computed_rois)
            interference = _interference(session, camera, empty_frames, "interference" in redo,
                                         threshold, report, computed_interference)
            if roi is None or interference is None:
                camera = None
            else:
                masks[camera.name] = combine_masks(roi, interference)
        if camera is None:
            left_out.append(name)
        else:
            kept.append(camera)
    volume = session.volume_mm
    ir = [c for c in kept if c.role == "ir"]
    if volume is None and len(ir) >= 2:
        volume = session.tracking_volume(ir)
    report = CalibrationReport(steps=steps, left_out=tuple(left_out), rois=computed_rois,
                               interference=computed_interference, volume_mm=volume)
    return kept, masks, report


def simulated_calibration_frames(seed: int = 0, seconds: float = 1.0, params=None, cameras=None):
    """The simulated wall's frames for :func:`calibration_stage`: the board and the empty scene.

    Parameters
    ----------
    seed : int
    seconds : float
        Length of the empty-scene recording, s (thesis 5.2.1: "several seconds"; the
        simulator's interference is static, so one second finds it).
    params : SimParameters, optional
    cameras : sequence of str, optional
        IR camera names (default all).

    Returns
    -------
    board_frames : dict of str -> ndarray (H, W) uint8
        One image of the wall board per IR camera (scene ``wall-board``).
    empty_frames : dict of str -> iterator of Frame
        Per IR camera its frames of the scene ``empty``, rendered lazily.
    """
    from ..sources import SimulatedWall

    wall = SimulatedWall("wall-board", seed=seed, params=params)
    empty = SimulatedWall("empty", seconds=seconds, seed=seed, params=params)
    names = [c.name for c in wall.ir_cameras] if cameras is None else list(cameras)
    board_frames = {name: wall.render_frame(name, 0).image for name in names}
    return board_frames, {name: empty.frames([name]) for name in names}


# --- the steps ---------------------------------------------------------------------------------

def _extrinsics(camera, board_frames, redo, board, report):
    if camera.has_pose and not redo:
        report["extrinsics"] = {"status": LOADED, "source": "camera file"}
        return camera
    image = board_frames.get(camera.name)
    if image is None:
        reason = "no image of the wall board" + ("" if camera.has_pose else " and no stored extrinsics")
        report["extrinsics"] = {"status": FAILED, "reason": reason}
        return None
    try:
        result = calibrate_extrinsics(camera, np.asarray(getattr(image, "image", image)), board,
                                      image_name=f"{camera.name} board image")
    except ValueError as exc:
        report["extrinsics"] = {"status": FAILED, "reason": str(exc)}
        return None
    report["extrinsics"] = {"status": COMPUTED, "reprojection_error_px": result.reprojection_error_px,
                            "corners": len(result.view.image_points)}
    return result.camera


def _roi(session, camera, new_rois, redo, report, computed):
    width, height = camera.image_size
    stored = session.rois.get(camera.name)
    try:
        if stored is not None and not redo:
            mask = roi_mask(camera.image_size, stored)
            report["roi"] = {"status": LOADED, "source": "session", "masked_px": int((~mask).sum())}
            return mask
        polygon = new_rois.get(camera.name)
        if polygon is None:
            polygon = ((-0.5, -0.5), (width - 0.5, -0.5), (width - 0.5, height - 0.5), (-0.5, height - 0.5))
        mask = roi_mask(camera.image_size, polygon)
    except ValueError as exc:
        report["roi"] = {"status": FAILED, "reason": str(exc)}
        return None
    if not mask.any():
        report["roi"] = {"status": FAILED, "reason": "the ROI covers no pixel of the image"}
        return None
    computed[camera.name] = tuple((float(x), float(y)) for x, y in np.asarray(polygon, float))
    report["roi"] = {"status": COMPUTED, "masked_px": int((~mask).sum()),
                     **({} if camera.name in new_rois else {"default": "whole image"})}
    return mask


def _interference(session, camera, empty_frames, redo, threshold, report, computed):
    try:
        if not redo and camera.name in session.interference:
            mask = session.interference_masks([camera])[camera.name]
            report["interference"] = {"status": LOADED, "source": "session",
                                      "masked_px": int((~mask).sum())}
            return mask
        frames = empty_frames.get(camera.name)
        if frames is None and not redo:
            mask = mask_for_camera(camera, session.cameras_path)
            if mask is not None:
                report["interference"] = {"status": LOADED, "source": "camera file",
                                          "masked_px": int((~mask).sum())}
                return mask
        if frames is None:
            report["interference"] = {"status": FAILED, "reason": "no frames of the empty scene"}
            return None
        counted = _Counted(frames)
        mask = interference_mask(counted, threshold_dn=threshold)
    except ValueError as exc:
        report["interference"] = {"status": FAILED, "reason": str(exc)}
        return None
    width, height = camera.image_size
    if mask.shape != (height, width):
        report["interference"] = {"status": FAILED, "reason": f"frames are {mask.shape[1]} x "
                                  f"{mask.shape[0]} px, the camera's image {width} x {height}"}
        return None
    computed[camera.name] = mask
    report["interference"] = {"status": COMPUTED, "frames": counted.count, "masked_px": int((~mask).sum())}
    return mask


class _Counted:
    """An iterable that counts what it yields."""

    def __init__(self, items):
        self.items, self.count = items, 0

    def __iter__(self):
        for item in self.items:
            self.count += 1
            yield item


def _by_camera(frames) -> dict:
    """Camera name -> image from a mapping, or from an iterable of Frames (first per camera)."""
    if frames is None:
        return {}
    if isinstance(frames, Mapping):
        return dict(frames)
    out = {}
    for frame in frames:
        out.setdefault(frame.camera, frame.image)
    return out
