"""One simulated climber as a live source: IR frames, RGB hand windows and IMU samples (thesis 5.2.1-5.2.3).

:class:`SimulatedClimb` yields, in time order, every event the live loop receives from one
climber on the simulated wall:

* the four IR cameras' frames (thesis 5.2.1), exactly those of
  ``SimulatedWall("climber", seconds, seed, params)``: the same images and timestamps, so its
  truth (:meth:`SimulatedWall.truth`, the schedules) applies to them;
* the two RGB cameras' frames of the hands (thesis 5.2.2). A real C920 delivers the whole
  1920 x 1080 image; rendering that is far too slow, so each RGB frame yields one
  :class:`Frame` per hand the camera sees: a *region* of the image, the hand-pose window
  around the true wrist marker (:func:`vreelab.hand.hand_window`) grown by a margin
  (``WINDOW_MARGIN_MM`` at the marker's distance), rendered with both hands in it, its
  ``origin`` the region's corner in the full image. The two regions of one frame share
  ``camera``, ``index`` and ``timestamp_s``. A hand hidden from the camera by the climber's
  body (the IR markers' occlusion test, :func:`vreelab.sim.climber.occluded`, from the camera
  centre) or out of the image gives no region; a frame in which the camera sees neither hand
  is one empty region (0 x 0 px), so that the camera still delivers a frame as a real one
  does. A consumer cuts its own window, around its *tracked* marker, from the region;
  whatever of that window lies outside the region is invalid pixels, as outside a real image;
* the four inertial trackers' raw samples (thesis 5.2.3) at ``imu_rate_hz`` (the firmware's
  default rate), each tracker with its own phase: :func:`vreelab.sim.imu.simulate_imu` of the
  same climber, mounted with :func:`vreelab.sim.imu.climber_mounts`, each IMU rigidly attached a
  seeded lever arm away from its marker (:func:`vreelab.sim.imu.climber_lever_arms`:
  ``marker = imu + R(q) lever_arm``, sensor frame; the accelerometer feels the IMU's point, the
  cameras see the marker), the feet turning (:meth:`vreelab.sim.climber.Climber.foot_rotations`),
  with the simulator's noise, bias, hard and soft iron. The trackers were switched on ``still_s``
  before the session, on the climber at rest: those samples are :meth:`SimulatedClimb.imu_history`.

Timestamps are the simulation clock in seconds from 0 (cameras: the host's capture timestamp,
with each camera's clock offset and jitter; trackers: the sampling instant on the tracker's own
clock, the true instant minus ``imu_clock_offsets_s``, zero by default). The truth
(:meth:`~SimulatedClimb.marker_positions`, :meth:`~SimulatedClimb.orientations`,
:meth:`~SimulatedClimb.imu_positions`, ...) is on the true clock: compare a sample with it at
``timestamp_s + imu_clock_offsets_s[tracker - 1]`` (``t_camera = t_tracker + offset``, the
convention of :mod:`vreelab.fusion.alignment`). A camera can be unplugged for a while
(``outages``): it then delivers nothing in that interval. A marker's LED can be switched off for
a while (``dark``): the IR frames of that interval do not show it (:class:`SimulatedWall`'s rule).

Rendering costs milliseconds per IR frame and about ten per RGB region, more than real time
allows. Without :meth:`SimulatedClimb.prepare` the events are rendered when reached (lockstep
runs, notebooks, tests); :meth:`~SimulatedClimb.prepare` renders the whole session ahead in worker
processes into a compact form (per IR frame the noise bank's offset and the small patches the
markers and interference spots change; per RGB region the JPEG bytes a C920's MJPEG stream
carries anyway), from which playback composes bit-identical events. Its batches of frames take
the climber's motion, occlusion and hands of all their instants from one pass over the pose
(:meth:`SimulatedWall.frame_layers_many`, :meth:`vreelab.sim.hand.HandRenderer.render_encoded_many`),
with the same numbers as one frame at a time.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..conventions import HAND_INDICES, HANDS, LIMBS
from ..hand import hand_window
from ..rotations import quat_conjugate, quat_multiply, quat_rotate
from ..sim.hand import HandRenderer, decode_window
from ..sim.imu import (
    climber_lever_arms,
    climber_motions,
    climber_mounts,
    simulate_imu,
    tracker_poses,
    wall_to_enu,
)
from ..sim.timing import frame_schedule
from .frame import Frame, ImuSample
from .simulator import SimulatedWall

#: Seed streams after SimulatedWall's five (SeedSequence.spawn is positional, so its five
#: children stay the wall's): RGB timing, RGB renderers (the wall's holds), RGB noise, IMU.
_RGB_TIMING, _RGB_SCENE, _RGB_NOISE, _IMU = range(5, 9)

#: How long the trackers run before the session, at rest (as ``imu_scene``'s ``still_s``): the
#: firmware's gyro-bias estimate settles at rest (the complementary filter's rest detection).
STILL_S = 5.0
#: A consumer's window follows its tracked marker, not the true one; the region reaches this far
#: beyond the true window so that a tracked marker this far off still has its whole window inside
#: (assumed: the optical tracker's error while tracking is a few mm to a few tens of mm).
WINDOW_MARGIN_MM = 60.0


class SimulatedClimb:
    """IR frames, RGB hand regions and IMU samples of one simulated climber, in time order.

    Parameters
    ----------
    seconds : float
        Duration, s.
    seed : int
    params : SimParameters, optional
    imu_rate_hz : float
        Sample rate of each inertial tracker, Hz (the firmware's ``VREE_RATE_HZ``, 100).
    outages : dict of str -> (t0, t1), optional
        Camera name -> interval [t0, t1) of capture timestamps, s, in which the camera delivers
        nothing (unplugged).
    still_s : float
        The inertial trackers were switched on this long before the session, on the climber at
        rest in the start pose (as a tracker is switched on before the climb and rests while its
        filter settles, as :func:`vreelab.sim.imu.imu_scene` simulates): their samples before
        t = 0 are :meth:`imu_history`, not events.
    knock : Knock, optional
        One IR camera knocked during the session (:class:`vreelab.sim.wall.Knock`; default none).
    dark : dict of str -> list of (t0, t1), optional
        Limb -> intervals [t0, t1), s, in which that marker's LED is off: it is not drawn in the IR
        frames whose visibility instant (mid-readout, as the occlusion) falls inside (see
        :class:`SimulatedWall`); :meth:`marker_views` counts no camera for it then. The RGB
        regions and the IMU samples do not change.
    imu_clock_offsets_s : array_like of shape (4,), optional
        Each tracker's clock offset, s (default zeros): a sample's ``timestamp_s`` is its true
        sampling instant minus the offset (``t_camera = t_tracker + offset``).

    Attributes
    ----------
    wall : SimulatedWall
        The underlying IR simulation (its ``truth``, ``schedules``, ``scene``).
    rgb_schedules : dict of str -> FrameSchedule
        The RGB cameras' frame times.
    marker_names : tuple of str
        :data:`vreelab.conventions.LIMBS`.
    tracker_ids : dict of str -> int
        Limb -> tracker ID, 1-4 in :data:`~vreelab.conventions.LIMBS` order.
    mounts : ndarray of shape (4, 4)
        Each tracker's sensor-to-limb quaternion (w, x, y, z).
    imu_lever_arms_mm : ndarray of shape (4, 3)
        Each tracker's marker in its sensor frame, mm: ``marker = imu + R(q_sensor) lever_arm``.
    enu_to_world : ndarray of shape (4,)
        The true rotation (w, x, y, z) from ENU to the world (board) frame.
    imu_phases_s : ndarray of shape (4,)
        True time of each tracker's first sample, s.
    imu_clock_offsets_s : ndarray of shape (4,)
        Each tracker's clock offset, s (``t_camera = t_tracker + offset``).
    dark : dict of str -> tuple of (t0, t1)
        The checked dark intervals, s.
    """

    def __init__(self, seconds: float = 30.0, seed: int = 0, params=None, imu_rate_hz: float = 100.0,
                 outages=None, still_s: float = STILL_S, knock=None, dark=None, imu_clock_offsets_s=None):
        if not (isinstance(imu_rate_hz, (int, float)) and np.isfinite(imu_rate_hz) and imu_rate_hz > 0):
            raise ValueError(f"imu_rate_hz: expected a positive rate in Hz, got {imu_rate_hz!r}")
        if not (isinstance(still_s, (int, float)) and np.isfinite(still_s) and still_s >= 0):
            raise ValueError(f"still_s: expected a duration >= 0 in s, got {still_s!r}")
        self.still_s = float(still_s)
        offsets = np.zeros(len(LIMBS)) if imu_clock_offsets_s is None else np.asarray(imu_clock_offsets_s)
        if offsets.shape != (len(LIMBS),) or not np.issubdtype(offsets.dtype, np.number) \
                or not np.all(np.isfinite(offsets)):
            raise ValueError(f"imu_clock_offsets_s: expected {len(LIMBS)} finite offsets in s, "
                             f"got {imu_clock_offsets_s!r}")
        self.imu_clock_offsets_s = offsets.astype(float)
        self.wall = SimulatedWall("climber", seconds, seed, params, include_rgb=True, knock=knock, dark=dark)
        self.dark = self.wall.dark
        self.knock = knock
        self.params, self.seconds, self.seed = self.wall.params, self.wall.seconds, int(seed)
        self.marker_names = tuple(LIMBS)
        self.tracker_ids = {limb: k + 1 for k, limb in enumerate(LIMBS)}
        self.mounts = climber_mounts(self.seed)
        self.imu_lever_arms_mm = climber_lever_arms(self.wall.scene.climber, self.mounts, self.seed)
        self.enu_to_world = quat_conjugate(wall_to_enu(self.params.imu))
        self.imu_rate_hz = float(imu_rate_hz)
        streams = np.random.SeedSequence(self.seed).spawn(_IMU + 1)
        self._rgb = [c for c in self.wall.sim_cameras if c.camera.role == "rgb"]
        timing_rng = np.random.default_rng(streams[_RGB_TIMING])
        self.rgb_schedules = {c.name: frame_schedule(self.seconds, self.params, timing_rng)
                              for c in self._rgb}
        # One seed for both renderers: the holds are on the one wall both cameras see.
        scene_seed = int(streams[_RGB_SCENE].generate_state(1)[0])
        self.hand_renderers = {c.name: HandRenderer(c.camera, self.params, scene_seed) for c in self._rgb}
        self._rgb_noise = streams[_RGB_NOISE]
        imu_streams = streams[_IMU].spawn(len(LIMBS) + 1)
        self.imu_phases_s = np.random.default_rng(imu_streams[-1]).uniform(0.0, 1.0 / self.imu_rate_hz,
                                                                           len(LIMBS))
        self._imu_streams = imu_streams[:len(LIMBS)]
        self._imu = None
        self._prepared = None
        self.outages = self._check_outages(outages)

    # --- cameras and truth -----------------------------------------------------------

    @property
    def cameras(self):
        """The four IR cameras (with their :class:`~vreelab.camera.SensorTiming`), then the two RGB
        cameras (true, with pose)."""
        return self.wall.cameras

    def marker_positions(self, t) -> np.ndarray:
        """True marker positions at times ``t`` (T,), shape (T, 4, 3) mm, world."""
        return self.wall.marker_positions(t)

    def marker_views(self, t) -> np.ndarray:
        """How many IR cameras see each marker at times ``t`` (T,), s: (T, 4) counts of the cameras
        the marker is in front of, inside the image of, and not hidden from by the body (the
        dead zones: a marker no camera sees cannot be tracked, one camera cannot start a track)."""
        from ..camera import project_points, world_to_camera

        times = np.atleast_1d(np.asarray(t, float))
        cameras = [c.camera for c in self.wall.ir_cameras]
        hidden = np.asarray(self.wall.scene.occlusion(times, np.array([c.center for c in cameras])), bool)
        markers = self.marker_positions(times)
        hidden = hidden | ~self.wall.lit(times)[:, None, :]  # a dark marker is seen by no camera
        views = np.zeros((len(times), len(LIMBS)), int)
        for k, camera in enumerate(cameras):
            points = markers.reshape(-1, 3)
            width, height = camera.image_size
            uv = project_points(camera, points)
            seen = (world_to_camera(camera, points)[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < width) \
                & (uv[:, 1] >= 0) & (uv[:, 1] < height)
            views += (seen.reshape(len(times), -1) & ~hidden[:, k]).astype(int)
        return views

    def hand_openness(self, t) -> np.ndarray:
        """True openness (T, 2) of the left and right hand at times ``t`` (T,), s: 0 fist, 1 open.

        The openness the RGB regions draw (:func:`vreelab.sim.hand.climber_hands`): closed on a
        hold, open while reaching.
        """
        times = np.atleast_1d(np.asarray(t, float))
        out = np.empty((len(times), len(HANDS)))
        for k, ti in enumerate(times):
            hands = self.wall.scene.hands(float(ti))
            out[k] = [hands[side].openness for side in HANDS]
        return out

    def orientations(self, t) -> np.ndarray:
        """True orientation (T, 4, 4) of each tracker's sensor to ENU (w, x, y, z) at times ``t`` (T,), s
        (true clock)."""
        return self._poses(t)[0]

    def orientations_world(self, t) -> np.ndarray:
        """True orientation (T, 4, 4) of each tracker's sensor to the world (board) frame (w, x, y, z):
        :attr:`enu_to_world` times :meth:`orientations`."""
        return quat_multiply(self.enu_to_world, self.orientations(t))

    def imu_positions(self, t) -> np.ndarray:
        """True positions (T, 4, 3), mm, world, of the trackers' IMUs at times ``t`` (T,), s (true clock):
        ``marker - R(q_world) lever_arm``, the point whose acceleration the accelerometer feels."""
        times = np.atleast_1d(np.asarray(t, float))
        return self.marker_positions(times) - quat_rotate(self.orientations_world(times),
                                                          self.imu_lever_arms_mm[None])

    def _poses(self, t):
        """The sensors' orientations (T, 4, 4) to ENU and the IMUs' positions (T, 4, 3), m, ENU: the
        numbers :meth:`_motions` gives the IMU simulation."""
        model = replace(self.params.imu, rate_hz=self.imu_rate_hz)
        return tracker_poses(self.wall.scene.climber, np.atleast_1d(np.asarray(t, float)), self.mounts,
                             self.imu_lever_arms_mm, model)

    @property
    def imu_recordings(self):
        """The trackers' simulated recordings (list of :class:`vreelab.sim.imu.ImuRecording`, in
        :data:`~vreelab.conventions.LIMBS` order); ``t`` is each tracker's sample timestamps, s, from
        ``-still_s`` (switched on before the session), on its own clock: the true sampling instants
        minus :attr:`imu_clock_offsets_s` (``truth`` is at the true instants)."""
        if self._imu is None:
            model = replace(self.params.imu, rate_hz=self.imu_rate_hz)
            recordings = []
            for motion, phase, stream, limb, offset in zip(self._motions(), self.imu_phases_s,
                                                           self._imu_streams, LIMBS,
                                                           self.imu_clock_offsets_s, strict=True):
                start = float(phase) - self.still_s  # the first sample's time; at rest until t = 0

                def shifted(t, motion=motion, start=start):
                    return motion(np.maximum(np.asarray(t, float) + start, 0.0))

                n = max(2, math.ceil((self.seconds - start) * self.imu_rate_hz))
                recording = simulate_imu(shifted, n / self.imu_rate_hz, model, name=limb,
                                         rng=np.random.default_rng(stream))
                recordings.append(replace(recording, t=recording.t + start - offset))
            self._imu = recordings
        return self._imu

    @property
    def magnetometer_calibrations(self) -> dict:
        """Limb -> the true :class:`vreelab.inertial.MagCalibration` of its tracker (what a
        perfect magnetometer calibration finds: ``soft_iron @ (m_raw - hard_iron)`` is the field)."""
        from ..inertial import MagCalibration

        return {limb: MagCalibration(r.hard_iron, r.soft_iron, float(np.linalg.norm(r.earth_field)))
                for limb, r in zip(LIMBS, self.imu_recordings, strict=True)}

    # --- rendering ahead -------------------------------------------------------------

    def prepare(self, progress=None, processes: int = 2) -> None:
        """Render every delivered frame ahead, so that :meth:`events` only composes and decodes.

        Keeps per IR frame the noise bank's offset and its patches, per RGB region its JPEG
        bytes (tens of MB for 30 s); playback gives the same events bit for bit. The IMU
        samples are simulated here too.

        Parameters
        ----------
        progress : callable, optional
            ``progress(done, total)`` after each batch of frames.
        processes : int
            Worker processes; 0 or 1 renders in this process. The workers are fresh interpreters
            (``spawn``), which import the caller's main module: a script that calls this keeps
            its work under ``if __name__ == "__main__":``.
        """
        if not isinstance(processes, (int, np.integer)) or processes < 0:
            raise ValueError(f"processes: expected a number of worker processes >= 0, got {processes!r}")
        tasks = []
        for kind, cameras in (("ir", [(c.name, self.wall.schedules[c.name]) for c in self.wall.ir_cameras]),
                              ("rgb", [(c.name, self.rgb_schedules[c.name]) for c in self._rgb])):
            for name, schedule in cameras:
                index = self._delivered(name, schedule)
                tasks += [(kind, name, [int(i) for i in index[k:k + _BATCH]])
                          for k in range(0, len(index), _BATCH)]
        total = sum(len(task[2]) for task in tasks)
        prepared = {"ir": {}, "rgb": {}}
        done = 0
        if processes <= 1:
            results = (_render_task(self, task) for task in tasks)
            pool = None
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # A fresh interpreter per worker: the caller may already run threads.
            pool = ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_start_worker,
                                       initargs=(self.seconds, self.seed, self.params, self.imu_rate_hz,
                                                 self.knock, self.dark))
            results = pool.map(_worker_task, tasks)
        # The IMU samples while the workers start and render.
        self.imu_recordings  # noqa: B018 - simulated now, not at the first sample
        try:
            for (kind, name, _), rendered in zip(tasks, results, strict=True):
                for index, value in rendered:
                    prepared[kind][name, index] = value
                done += len(rendered)
                if progress is not None:
                    progress(done, total)
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
        self.imu_recordings  # noqa: B018 - simulated now (if not yet), not at the first sample
        self._prepared = prepared

    # --- events ------------------------------------------------------------------------

    def events(self):
        """Every delivered event in order of ``timestamp_s``.

        Ties keep a fixed order: IR frames (camera order), RGB regions (camera order, left hand
        first), IMU samples (tracker order).

        Yields
        ------
        Frame or ImuSample
        """
        times, kinds, sources, indices = self._schedule()
        order = np.lexsort((indices, sources, kinds, times))
        ir_names = [c.name for c in self.wall.ir_cameras]
        rgb_names = [c.name for c in self._rgb]
        for k in order:
            kind, source, index = int(kinds[k]), int(sources[k]), int(indices[k])
            if kind == 0:
                yield self.ir_frame(ir_names[source], index)
            elif kind == 1:
                windows = self.rgb_windows(rgb_names[source], index)
                if not windows:  # the camera sees no hand: an empty region, still a frame
                    stamp = float(self.rgb_schedules[rgb_names[source]].timestamp_s[index])
                    yield Frame(rgb_names[source], index, stamp, np.zeros((0, 0, 3), np.uint8))
                for window in windows:
                    yield window["frame"]
            else:
                yield self.imu_sample(source, index)

    def imu_history(self) -> list:
        """The trackers' samples before the session (true time < 0: switched on, at rest), in time order
        (ties: tracker order); a live loop runs the trackers' filters over them before it starts."""
        samples = [(float(r.t[i]), k, i) for k, r in enumerate(self.imu_recordings)
                   for i in np.flatnonzero(self._before_session(k))]
        return [self.imu_sample(k, i) for _, k, i in sorted(samples)]

    @property
    def prepared(self) -> bool:
        """Whether :meth:`prepare` has rendered the session ahead."""
        return self._prepared is not None

    def ir_frame(self, camera: str, index: int) -> Frame:
        """Frame ``index`` of IR camera ``camera`` (as :meth:`SimulatedWall.render_frame`)."""
        if self._prepared is not None and (camera, index) in self._prepared["ir"]:
            return self.wall.compose_frame(camera, index, self._prepared["ir"][camera, index])
        return self.wall.render_frame(camera, index)

    def rgb_windows(self, camera: str, index: int) -> list:
        """The hand regions of frame ``index`` of RGB camera ``camera``.

        Returns
        -------
        list of dict
            One per hand the camera sees (left first): ``hand`` (``"left"``/``"right"``),
            ``frame`` (the region, :class:`Frame` with its ``origin``), ``box`` (the hand-pose
            window of the true marker, px of the full image), ``marker_px`` (2,) (the true
            marker in the full image, px), ``t`` (the instant drawn, s) and, when rendered on
            the fly, ``truth`` (:class:`vreelab.sim.hand.HandTruth` of that hand, region px).
        """
        if self._prepared is not None and (camera, index) in self._prepared["rgb"]:
            return self._window_frames(camera, index, self._prepared["rgb"][camera, index])
        return self._window_frames(camera, index, self._render_rgb(camera, index))

    def imu_sample(self, tracker: int, index: int) -> ImuSample:
        """Sample ``index`` of tracker number ``tracker`` (0-3 in LIMBS order): raw acc, gyr, mag."""
        recording = self.imu_recordings[tracker]
        return ImuSample(tracker + 1, float(recording.t[index]), recording.acc[index],
                         recording.gyr[index], recording.mag_raw[index])

    # --- internals ---------------------------------------------------------------------

    def _motions(self):
        return climber_motions(self.wall.scene.climber, self.mounts,
                               replace(self.params.imu, rate_hz=self.imu_rate_hz), self.imu_lever_arms_mm)

    def _before_session(self, tracker):
        """Which samples (N,) bool of a tracker were taken before t = 0 (true clock): the history."""
        return self.imu_recordings[tracker].t + self.imu_clock_offsets_s[tracker] < 0.0

    def _check_outages(self, outages):
        names = [c.name for c in self.wall.sim_cameras]
        out = {}
        for name, interval in dict(outages or {}).items():
            if name not in names:
                raise ValueError(f"outages: no camera {name!r} (known: {', '.join(names)})")
            try:
                t0, t1 = (float(v) for v in interval)
            except (TypeError, ValueError):
                raise ValueError(f"outages[{name!r}]: expected (t0, t1) in s, got {interval!r}") from None
            if not (np.isfinite(t0) and np.isfinite(t1) and t0 < t1):
                raise ValueError(f"outages[{name!r}]: expected finite t0 < t1 in s, got {interval!r}")
            out[name] = (t0, t1)
        return out

    def _delivered(self, name, schedule):
        keep = np.asarray(schedule.delivered, bool).copy()
        if name in self.outages:
            t0, t1 = self.outages[name]
            keep &= ~((schedule.timestamp_s >= t0) & (schedule.timestamp_s < t1))
        return np.flatnonzero(keep)

    def _schedule(self):
        """Every event's (timestamp, kind 0 IR / 1 RGB / 2 IMU, source, index), as arrays."""
        parts = []
        for kind, schedules in ((0, [(c.name, self.wall.schedules[c.name]) for c in self.wall.ir_cameras]),
                                (1, [(c.name, self.rgb_schedules[c.name]) for c in self._rgb])):
            for source, (name, schedule) in enumerate(schedules):
                index = self._delivered(name, schedule)
                parts.append((schedule.timestamp_s[index], kind, source, index))
        for source, recording in enumerate(self.imu_recordings):
            index = np.flatnonzero(~self._before_session(source))  # before t = 0: the history
            parts.append((recording.t[index], 2, source, index))
        times = np.concatenate([p[0] for p in parts])
        kinds = np.concatenate([np.full(len(p[0]), p[1]) for p in parts])
        sources = np.concatenate([np.full(len(p[0]), p[2]) for p in parts])
        indices = np.concatenate([p[3] for p in parts])
        return times, kinds, sources, indices

    def _rgb_camera(self, name):
        for sim_camera in self._rgb:
            if sim_camera.name == name:
                return sim_camera.camera
        known = ", ".join(c.name for c in self._rgb)
        raise ValueError(f"camera: no RGB camera {name!r} in the simulation (known: {known})")

    def _rgb_regions(self, name, index, hands=None, hidden=None):
        """The instant, the hands and per seen hand (k, side, box, region, marker_px) of one RGB frame.

        ``hands`` (side -> HandState) and ``hidden`` (4,) bool, the scene's at the frame's instant,
        may be given when already known (:meth:`_rgb_scenes`)."""
        camera = self._rgb_camera(name)
        schedule = self.rgb_schedules[name]
        # The renderer draws no rolling shutter: the hands as at the frame's exposure start.
        t = float(schedule.exposure_start_s[index])
        if hands is None:
            hands = self.wall.scene.hands(t)
            hidden = np.asarray(self.wall.scene.occlusion(t, camera.center[None]), bool)[0]
        f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
        width, height = camera.image_size
        regions = []
        for k, (side, limb) in enumerate(zip(HANDS, HAND_INDICES, strict=True)):
            marker = hands[side].marker_mm
            depth = float((camera.R @ marker + camera.t)[2])
            if hidden[limb] or depth <= 0:
                continue
            box, marker_px, _ = hand_window(camera, marker)
            uv = marker_px + np.array(box[:2], float)
            if not (0 <= uv[0] < width and 0 <= uv[1] < height):
                continue
            grow = math.ceil(f * WINDOW_MARGIN_MM / depth) + 1  # +1: the window's own rounding
            region = (box[0] - grow, box[1] - grow, box[2] + grow, box[3] + grow)
            regions.append((k, side, box, region, uv))
        return t, hands, regions

    def _rgb_scenes(self, name, indices):
        """The hands and the occlusion (4,) bool of RGB frames ``indices`` of ``name``, in one pass."""
        camera = self._rgb_camera(name)
        t = np.asarray(self.rgb_schedules[name].exposure_start_s, float)[list(indices)]
        hands = self.wall.scene.hands(t)
        hidden = np.asarray(self.wall.scene.occlusion(t, camera.center[None]), bool)[:, 0]
        return list(zip(hands, hidden, strict=True))

    def _render_rgb(self, name, index, scene=None, truth=True):
        """The regions of RGB frame ``index`` (``scene``: its (hands, hidden) when known; without
        ``truth`` their ``truth`` is None)."""
        t, hands, regions = self._rgb_regions(name, index, *(scene or (None, None)))
        if not regions:
            return []
        renderer = self.hand_renderers[name]
        camera_key = [c.name for c in self._rgb].index(name)
        stamp = float(self.rgb_schedules[name].timestamp_s[index])
        rngs = [np.random.default_rng(np.random.SeedSequence(
            self._rgb_noise.entropy, spawn_key=(*self._rgb_noise.spawn_key, camera_key, int(index), k)))
            for k, *_ in regions]
        # Both hands are drawn in every region (one may reach into the other's).
        rendered = renderer.render_encoded_many([hands[s] for s in HANDS], [r[3] for r in regions], rngs,
                                                truths_of=[[r[0]] if truth else [] for r in regions])
        return [{"hand": side, "encoded": encoded, "origin": (int(region[0]), int(region[1])),
                 "timestamp_s": stamp, "box": box, "marker_px": uv, "t": t, "truth": truths[k]}
                for (k, side, box, region, uv), (encoded, truths) in zip(regions, rendered, strict=True)]

    def _window_frames(self, camera, index, windows):
        return [dict({k: v for k, v in w.items() if k != "encoded"},
                     frame=Frame(camera, index, w["timestamp_s"], decode_window(w["encoded"]), w["origin"]))
                for w in windows]


#: Frames per task of :meth:`SimulatedClimb.prepare` (one second of one camera).
_BATCH = 30

#: The worker process's own climb (:func:`_start_worker`).
_WORKER = None


def _start_worker(seconds, seed, params, imu_rate_hz, knock=None, dark=None):
    global _WORKER
    import cv2

    cv2.setNumThreads(1)  # one core per worker
    _WORKER = SimulatedClimb(seconds, seed, params, imu_rate_hz, knock=knock, dark=dark)


def _worker_task(task):
    return _render_task(_WORKER, task)


def _render_task(climb, task):
    """Compact renders [(index, value)] of one task (kind, camera, indices)."""
    kind, name, indices = task
    if kind == "ir":
        return list(zip(indices, climb.wall.frame_layers_many(name, indices), strict=True))
    scenes = climb._rgb_scenes(name, indices)
    return [(i, [{k: v for k, v in w.items() if k != "truth"}
                 for w in climb._render_rgb(name, i, scene, truth=False)])
            for i, scene in zip(indices, scenes, strict=True)]


__all__ = ["WINDOW_MARGIN_MM", "SimulatedClimb"]
