"""The simulated wall as a frame source: frames of every camera, lazily, with ground truth.

A 10-minute session needs no memory for its frames: each is rendered when the
iterator reaches it. The same seed gives the same frames.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, replace

import numpy as np

from ..calibration import Checkerboard, WallBoard
from ..camera import SensorTiming
from ..sim.boards import checkerboard_texture, render_texture, wall_board_texture
from ..sim.params import SimParameters
from ..sim.render import IRRenderer, random_interference
from ..sim.scenes import build_scene, checkerboard_poses
from ..sim.timing import FrameSchedule, frame_schedule
from ..sim.wall import build_cameras
from .frame import Frame

#: Seed streams, so that changing one part of a scene leaves the others' draws unchanged.
_CAMERAS, _TIMING, _NOISE, _INTERFERENCE, _BOARDS = range(5)


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """What really happened in one frame.

    Attributes
    ----------
    camera : str
    index : int
    exposure_start_s : float
        True time the frame's first sensor line started its exposure.
    line_time_s : float
        Delay per sensor line: line k starts at ``exposure_start_s + k * line_time_s``.
    readout : str
        ``"rows"``, ``"columns"`` or ``"columns-reversed"`` (see :class:`SimCamera`).
    exposure_s : float
    visible : ndarray of bool (M,)
        Markers not occluded from this camera and lit (decided at mid-frame; see ``dark`` of
        :class:`SimulatedWall`).
    delivered : bool
    """

    camera: str
    index: int
    exposure_start_s: float
    line_time_s: float
    readout: str
    exposure_s: float
    visible: np.ndarray
    delivered: bool


def check_dark(dark, names) -> dict:
    """Checked dark intervals: marker name -> tuple of (t0, t1), s, with finite t0 < t1.

    Parameters
    ----------
    dark : dict of str -> sequence of (t0, t1), or None
    names : sequence of str, the scene's marker names

    Raises
    ------
    ValueError
        naming ``dark`` and the marker, for an unknown marker or an interval that is not finite
        ``t0 < t1``.
    """
    if dark is None:
        return {}
    if not isinstance(dark, dict):
        raise ValueError(f"dark: expected a dict of marker -> list of (t0, t1) in s, got {dark!r}")
    out = {}
    for name, windows in dark.items():
        if name not in names:
            raise ValueError(f"dark: no marker {name!r} (known: {', '.join(names)})")
        checked = []
        try:
            pairs = list(windows)
        except TypeError:
            raise ValueError(f"dark[{name!r}]: expected a list of (t0, t1) in s, got {windows!r}") from None
        for interval in pairs:
            try:
                t0, t1 = (float(v) for v in interval)
            except (TypeError, ValueError):
                raise ValueError(f"dark[{name!r}]: expected a list of (t0, t1) in s, "
                                 f"got {windows!r}") from None
            if not (np.isfinite(t0) and np.isfinite(t1) and t0 < t1):
                raise ValueError(f"dark[{name!r}]: expected finite t0 < t1 in s, got {interval!r}")
            checked.append((t0, t1))
        out[name] = tuple(checked)
    return out


class SimulatedWall:
    """Frames of the simulated climbing wall for one scene.

    Parameters
    ----------
    scene : str
        One of :data:`vreelab.sim.scenes.SCENES`.
    seconds : float
        Duration (board scenes: one board pose per second; ``wall-board`` one frame).
    seed : int
    params : SimParameters, optional
    include_rgb : bool
        Put the RGB cameras in the camera list (their frames come with the hand-pose issue;
        this source renders IR frames only).
    synchronised : bool
        Ideal cameras: no phase differences, jitter, offsets or drops.
    cameras_on_host : int
        Webcams per USB host (thesis Ch. 7: from three on the frame rate fluctuates).
    knock : Knock, optional
        One IR camera knocked during the session (:class:`vreelab.sim.wall.Knock`; default none):
        its frames from then on are taken with the turned camera, while :attr:`cameras` keeps the
        pose before the knock.
    dark : dict of str -> list of (t0, t1), optional
        Marker name -> intervals [t0, t1), s, in which its LED is off (controlled optical gaps). The
        rule: a marker is left out of a frame when the frame's visibility instant, the middle of
        its readout (where the occlusion is decided too), falls in one of its intervals; so a
        window hides the frames of about its own length, whole frames only (a real LED switched
        off mid-exposure would leave a dimmer blob, not drawn here). :attr:`FrameTruth.visible`
        says it as for an occluded marker.
    """

    def __init__(self, scene: str = "climber", seconds: float = 10.0, seed: int = 0,
                 params: SimParameters | None = None, include_rgb: bool = False,
                 synchronised: bool = False, cameras_on_host: int = 2, knock=None, dark=None):
        if not np.isfinite(seconds) or seconds <= 0:
            raise ValueError(f"seconds: expected a positive duration, got {seconds}")
        self.params = params or SimParameters()
        self.seconds = float(seconds)
        self.seed = int(seed)
        self.scene = build_scene(scene, self.params, seconds, seed)
        self.dark = check_dark(dark, self.scene.marker_names)
        streams = np.random.SeedSequence(seed).spawn(5)
        self.sim_cameras = build_cameras(self.params, int(streams[_CAMERAS].generate_state(1)[0]),
                                         include_rgb=include_rgb, knock=knock)
        self.knock = knock
        self.ir_cameras = [c for c in self.sim_cameras if c.camera.role == "ir"]
        timing_rng = np.random.default_rng(streams[_TIMING])
        self.schedules: dict[str, FrameSchedule] = {}
        for sim_camera in self.ir_cameras:
            if self.scene.kind == "board":
                self.schedules[sim_camera.name] = self._board_schedule()
            else:
                self.schedules[sim_camera.name] = frame_schedule(
                    self.seconds, self.params, timing_rng, cameras_on_host, synchronised)
        noise_seeds = streams[_NOISE].spawn(len(self.ir_cameras))
        interference_rng = np.random.default_rng(streams[_INTERFERENCE])
        self.renderers = {}
        for sim_camera, noise_seed in zip(self.ir_cameras, noise_seeds, strict=True):
            spots = random_interference(sim_camera, self.params, interference_rng) \
                if self.scene.kind == "markers" else ()
            self.renderers[sim_camera.name] = IRRenderer(sim_camera, self.params, noise_seed, spots)
        self._board_rng_seed = streams[_BOARDS]
        self._board_poses = None

    # --- cameras and truth -----------------------------------------------------------

    @property
    def cameras(self):
        """The true cameras (for the camera file), IR first.

        IR cameras carry their sensor timing (:class:`vreelab.camera.SensorTiming`), as a
        calibrated live setup would know it: ``readout`` and ``line_time_s`` (the
        rolling shutter), ``exposure_s``, and ``timestamp_offset_s``, the mean of the
        host timestamp minus the true exposure start of line 0 (its clock offset plus
        the mean delivery delay). The jitter around it stays unknown to the tracker.
        """
        mean_jitter = self.params.timing.timestamp_jitter_s * np.sqrt(2 / np.pi)
        out = []
        for sim_camera in self.sim_cameras:
            camera = sim_camera.camera
            schedule = self.schedules.get(sim_camera.name)
            if schedule is not None:
                timing = SensorTiming(readout=sim_camera.readout, line_time_s=sim_camera.line_time_s,
                                      exposure_s=self._exposure(),
                                      timestamp_offset_s=schedule.clock_offset_s + (
                                          mean_jitter if schedule.clock_offset_s else 0.0))
                camera = replace(camera, timing=timing)
            out.append(camera)
        return out

    @property
    def marker_names(self) -> tuple:
        return self.scene.marker_names

    def marker_positions(self, t) -> np.ndarray:
        """True marker positions at times ``t`` (T,), shape (T, M, 3) mm."""
        if self.scene.positions is None:
            return np.zeros((len(np.atleast_1d(t)), 0, 3))
        return np.asarray(self.scene.positions(np.atleast_1d(np.asarray(t, float))), float)

    def lit(self, t) -> np.ndarray:
        """Whether each marker's LED is on at times ``t`` (T,), s: (T, M) bool (False in its ``dark``
        intervals)."""
        times = np.atleast_1d(np.asarray(t, float))
        on = np.ones((len(times), len(self.scene.marker_names)), bool)
        for name, windows in self.dark.items():
            m = self.scene.marker_names.index(name)
            for t0, t1 in windows:
                on[:, m] &= ~((times >= t0) & (times < t1))
        return on

    def truth(self, camera: str, index: int) -> FrameTruth:
        """Ground truth of frame ``index`` of ``camera``."""
        sim_camera = self._sim_camera(camera)
        schedule = self.schedules[camera]
        start = float(schedule.exposure_start_s[index])
        exposure = self._exposure()
        visible = self._visible(sim_camera, start)
        return FrameTruth(camera, index, start, sim_camera.line_time_s, sim_camera.readout,
                          exposure, visible, bool(schedule.delivered[index]))

    def board_poses(self, camera: str):
        """(R, t) board -> world of the intrinsic checkerboard in each frame of ``camera``."""
        if self._board_poses is None:
            rng = np.random.default_rng(self._board_rng_seed)
            n = len(self._board_schedule().exposure_start_s)
            self._board_poses = {c.name: checkerboard_poses(c, self.params, n, rng)
                                 for c in self.ir_cameras}
        return self._board_poses[camera]

    @property
    def checkerboard(self) -> Checkerboard:
        columns, rows = self.params.boards.checkerboard_pattern
        return Checkerboard(columns, rows, self.params.boards.checkerboard_square_mm)

    @property
    def wall_board(self) -> WallBoard:
        return WallBoard()

    # --- frames ------------------------------------------------------------------------

    def frames(self, cameras=None):
        """Delivered frames of all (or the named) IR cameras, in the order they were taken.

        Yields
        ------
        Frame
        """
        names = [c.name for c in self.ir_cameras] if cameras is None else list(cameras)
        for name in names:
            self._sim_camera(name)
        queue = []
        for order, name in enumerate(names):
            schedule = self.schedules[name]
            for index in np.flatnonzero(schedule.delivered):
                queue.append((float(schedule.exposure_start_s[index]), order, name, int(index)))
        heapq.heapify(queue)
        while queue:
            _, _, name, index = heapq.heappop(queue)
            yield self.render_frame(name, index)

    def render_frame(self, camera: str, index: int) -> Frame:
        """Frame ``index`` of ``camera`` (also a dropped one, for inspection)."""
        sim_camera = self._sim_camera(camera)
        schedule = self.schedules[camera]
        start = float(schedule.exposure_start_s[index])
        if self.scene.kind == "board":
            image = self._render_board(sim_camera, index)
        else:
            image = self.renderers[camera].render(
                start, self.scene.positions, self._visible(sim_camera, start), self._exposure(),
                frame_key=index)
        return Frame(camera, int(index), float(schedule.timestamp_s[index]), image)

    def frame_layers(self, camera: str, index: int):
        """Frame ``index`` of ``camera`` in compact form (:meth:`vreelab.sim.render.IRRenderer.render_layers`:
        the noise bank's offset and the patches); marker scenes only. :meth:`compose_frame` gives
        :meth:`render_frame`'s frame from it."""
        sim_camera = self._sim_camera(camera)
        if self.scene.kind == "board":
            raise ValueError(f"scene: {self.scene.name!r} frames have no compact form "
                             "(a board fills the image)")
        start = float(self.schedules[camera].exposure_start_s[index])
        return self.renderers[camera].render_layers(
            start, self.scene.positions, self._visible(sim_camera, start), self._exposure(), frame_key=index)

    def frame_layers_many(self, camera: str, indices) -> list:
        """:meth:`frame_layers` of the frames ``indices`` (sequence of int) of ``camera``, equal to
        one call per frame; the scene's motion and occlusion are evaluated for all at once."""
        sim_camera = self._sim_camera(camera)
        if self.scene.kind == "board":
            raise ValueError(f"scene: {self.scene.name!r} frames have no compact form "
                             "(a board fills the image)")
        indices = [int(i) for i in indices]
        starts = self.schedules[camera].exposure_start_s[indices]
        return self.renderers[camera].render_layers_many(
            starts, self.scene.positions, self._visible_many(sim_camera, starts), self._exposure(),
            frame_keys=indices)

    def compose_frame(self, camera: str, index: int, layers) -> Frame:
        """The frame of :meth:`frame_layers`' ``layers`` (equal to :meth:`render_frame`'s)."""
        self._sim_camera(camera)
        image = self.renderers[camera].compose(layers)
        return Frame(camera, int(index), float(self.schedules[camera].timestamp_s[index]), image)

    # --- internals ---------------------------------------------------------------------

    def _sim_camera(self, name):
        for sim_camera in self.ir_cameras:
            if sim_camera.name == name:
                return sim_camera
        known = ", ".join(c.name for c in self.ir_cameras)
        raise ValueError(f"camera: no IR camera {name!r} in the simulation (known: {known})")

    def _exposure(self):
        camera = self.params.camera
        return camera.calibration_exposure_s if self.scene.kind == "board" else camera.exposure_s

    def _board_schedule(self):
        n = 1 if self.scene.name == "wall-board" else max(1, round(self.seconds))
        starts = np.arange(n, dtype=float)
        return FrameSchedule(starts, starts.copy(), np.ones(n, bool), 0.0)

    def _visible(self, sim_camera, start):
        n = len(self.scene.marker_names)
        mid = start + 0.5 * (self.params.camera.frame_period_s * self.params.camera.readout_fraction)
        if self.scene.occlusion is None or n == 0:
            return self.lit(mid)[0]
        hidden = self.scene.occlusion(mid, sim_camera.camera.center[None])
        return ~np.asarray(hidden, bool)[0] & self.lit(mid)[0]

    def _visible_many(self, sim_camera, starts):
        """:meth:`_visible` (F, M) of the frames starting at ``starts`` (F,) s, in one pass."""
        n = len(self.scene.marker_names)
        mid = starts + 0.5 * (self.params.camera.frame_period_s * self.params.camera.readout_fraction)
        if self.scene.occlusion is None or n == 0:
            return self.lit(mid)
        hidden = self.scene.occlusion(mid, sim_camera.camera.center[None])
        return ~np.asarray(hidden, bool)[:, 0] & self.lit(mid)

    def _render_board(self, sim_camera, index):
        boards = self.params.boards
        if self.scene.name == "wall-board":
            texture = wall_board_texture(self.wall_board)
        else:
            R, t = self.board_poses(sim_camera.name)[index]
            texture = checkerboard_texture(self.checkerboard, R, t, px_per_square=48)
        # Texture grey 0..255 maps to black..white of the dim IR calibration image.
        gain = (boards.white_dn - boards.black_dn) / 255.0
        surround = (boards.surround_dn - boards.black_dn) / gain
        rng = np.random.default_rng([self.seed, index, self.ir_cameras.index(sim_camera)])
        return render_texture(sim_camera.camera, texture, background=int(np.clip(surround, 0, 255)),
                              supersample=2,
                              blur_sigma_px=boards.blur_sigma_px, noise_std=boards.noise_dn,
                              gain=gain, offset=boards.black_dn, rng=rng)
