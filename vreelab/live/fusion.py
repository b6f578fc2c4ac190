"""The live fusion stage: each tracker's IMU samples and its marker's optical positions to the
``Pose:`` streams (beyond the thesis, whose positions and orientations travel apart, Fig. 4.2;
design "Wire protocol", ports 2011-2014).

Per tracker a :class:`vreelab.fusion.FusionFilter`: every raw IMU sample propagates it and sends
the marker's pose at the sample's time (the IMU's rate); every blob of the marker the optical
tracker's filter takes (the position stage's observations: camera, pixel, exposure time) corrects
it, at its time (:meth:`vreelab.fusion.FusionFilter.correct_pixel`, a tight coupling): it arrives
after later IMU samples (the optical tracker waits for later frames), and the filter rolls back
for it. The measured optical outputs of the marker (the position stage's ``M`` outputs, at their
capture time, with the optical filter's standard deviation) start the filter and restart it when
it has lost the marker. They are the optical filter's smoothed estimates, their errors correlated
from one output to the next: taken as independent measurements (``observations=False``, the
loose coupling) they leave the fused stream more overconfident and less precise (on the
simulated climb, 40 s, seeds 1 and 2, 18 gaps: errors at the end of 0.5 s gaps up to 2.4 times
their reported std, against 1.5 with the blobs; normal-tracking error 0.45 mm median against 0.26
mm; a lag of 0.9 ms against 0.07 ms); and with blobs, whose times are their exposures', each
filter refines its clock offset (to 0.5 ms against the alignment's 1.2 ms there), which it holds
with fixes (:func:`_filter`). Through an optical gap (dead zone, occlusion) the pose goes on from the IMU,
flagged ``P``, its uncertainty growing, for up to ``MAX_COAST_S``. A correction of the filter (a
fix after a gap, a heading or vertical reference) is not shown at once: the output walks onto
the filter's estimate by at most the marker's measurement noise (its fixes' std) per pose beyond
the filter's own motion (:class:`vreelab.fusion.blend.CorrectionBlend`), the offset not yet shown
counted in the pose's std. The tracker's own orientation (the orientation stage's quaternion, heading from the
magnetometer) is the filter's heading reference a few times a second; the world's vertical, a
state of each filter, is shared: each tracker takes the others' median vertical as a reference as
often (a foot that rests gets the hands', which turn), which can make it at most as certain as
that reference (:meth:`vreelab.fusion.FusionFilter.predict`).

Alignment. A tracker whose alignment (:class:`vreelab.fusion.ImuAlignment`: ENU to the board
frame, clock offset, lever arm) is not given aligns itself on the session's first seconds:
:func:`vreelab.fusion.estimate_alignment` over its samples, its orientations and its marker's
path at the fixes' times (fitted to the blobs the optical tracker took for it,
:func:`vreelab.fusion.trajectory.fit_trajectory`: the fixes themselves lag a moving marker, a lag
the alignment would take for a clock offset) once ``align_s`` of them are kept, tried again every
``retry_s`` on all kept (the newest ``MAX_ALIGN_S``) until the climber has moved enough for a fit
whose standard errors are small enough (``ACCEPT_ROTATION_STD_DEG``, ``ACCEPT_OFFSET_STD_S``);
meanwhile it sends nothing. The filter then starts on the last second of what was kept.
A tracker that sends only quaternions (a real tracker's ``Quat:``) has no raw samples: nothing is
fused for it (counted).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..conventions import POSE_STREAMS
from ..fusion import FusionFilter, FusionParameters, estimate_alignment, fit_trajectory
from ..fusion.blend import CorrectionBlend
from ..optical import KalmanParameters
from ..rotations import quat_multiply
from ..sources import ImuSample

#: Seconds of a tracker's samples and fixes the self-alignment uses: a few reaches of a climber
#: (a move takes 1-3 s) turn the tracker and accelerate it in more than one direction, which the
#: rotation and the lever arm need (vreelab.fusion.alignment refuses a motion along one line, and
#: needs 3 s of overlap away from the optical gaps and the window's ends).
ALIGN_S = 8.0
#: The clock offset is searched within this much: the samples' timestamps are already on the
#: host's clock (design "The live loop": mapped by their arrival times), so what is left is the
#: link's latency and its jitter (Wi-Fi about 3.5 ms one way, thesis 6.3.2), not seconds.
SEARCH_S = 0.1
#: A self-alignment that failed (too little motion yet) is tried again this much later, s, on
#: everything kept since (up to MAX_ALIGN_S: more motion, a better fit).
RETRY_S = 2.0
MAX_ALIGN_S = 20.0
#: A self-alignment is refused while its own standard errors exceed these, twice the goals of a
#: rotation within 1 degree and a clock offset within 2 ms (each of those errors alone moves a pose
#: by about 10 mm after 0.5 s without the marker, half of the 20 mm allowed then). Twice: the
#: tracker's own filter's orientation errors dominate the fit's residuals and so its standard
#: errors, and its heading error, which the rotation takes on, the heading reference cancels.
ACCEPT_ROTATION_STD_DEG = 2.0
ACCEPT_OFFSET_STD_S = 0.005
#: A running filter's waiting fixes and blobs are applied together at most this often, s: one
#: frame period of the 30 fps cameras (thesis 5.1). They reach the stage one to two frame periods
#: after their exposure (the optical tracker waits for later frames), and each application rolls
#: the filter back to the earliest of them and applies the IMU samples since again (a dozen at
#: 200 Hz): once per frame period instead of once per camera frame (four cameras: 120 Hz; the
#: filter section of evaluation/bench_fusion.py measures the saving). The output moves with the IMU
#: at every sample; a correction shows up to one frame period later (and then in steps of the
#: noise, CorrectionBlend).
CORRECT_PERIOD_S = 1.0 / 30.0
#: A fused pose is flagged ``M`` while a fix was accepted within this long: the optical tracker
#: gives an output once the next frames of every camera have come (up to two frame periods of the
#: 30 fps cameras after it, vreelab.optical.AsyncTracker), plus one frame, plus CORRECT_PERIOD_S:
#: four frame periods.
MEASURED_WITHIN_S = 4.0 / 30.0
#: A tracker whose marker has not been seen for this long stops sending (as the optical stream
#: stops after its filter's max_prediction_s, 0.5 s), until a fix comes: twice the longest gap the
#: fusion is evaluated on (1 s); an IMU-only position drifts with the square of the time, so the
#: 5-20 mm of a 0.5 s gap become about 16 times that in 2 s, more than a game can use.
MAX_COAST_S = 2.0
#: The shared vertical's std is at least this (the median of a few trackers' estimates, each a
#: few tenths of a degree off on the simulated climb: assumed 0.3 deg).
SHARE_FLOOR_RAD = math.radians(0.3)
#: The fused output never moves by more than the measurement noise off the filter's motion (the issue:
#: a snap back without a jump larger than the noise; vreelab.fusion.blend): the noise is the median
#: over the marker's newest this many measurements. With blobs (``observations``) a measurement's is
#: what one blob measures at the marker: its centroid's std times the marker's depth in that camera
#: over the focal length (0.2 px at 2.5 m and 1360 px: 0.37 mm). With fixes it is each fix's std
#: (RMS of its axes), the optical filter's covariance, which after the marker was lost for a while
#: stays large for many fixes (a 47 mm median seen on the simulated climb, which let a 16 mm
#: correction through at once). 60: a second of the optical stream's 60 Hz (half a second of two
#: cameras' blobs), so that the newest measurements after a gap do not set it alone.
NOISE_FIXES = 60
#: The tracker's own orientation corrects the heading this often, s (its error is slow: a
#: reference at every sample would be trusted as if its errors were independent).
HEADING_PERIOD_S = 0.2
#: The self-alignment fits the marker's path to its blobs when it has at least this many (a
#: second of one camera's 30 fps); with fewer it takes the optical tracker's outputs.
MIN_BLOBS = 30


class _Tracker:
    """One tracker's fusion: its alignment (given or being estimated), its filter, its log."""

    def __init__(self, limb, alignment, params):
        self.limb = limb
        self.alignment = alignment
        self.params = params
        self.filter = None if alignment is None else _filter(alignment, params)
        self.imu = deque()  # while aligning: (t, gyr, acc, q sensor to ENU)
        self.fixes = deque()  # while aligning: (t, xyz, std)
        self.observations = deque()  # while aligning: (t, camera, uv), the blobs behind the fixes
        self.next_attempt = -math.inf
        self.error = None  # why the last self-alignment failed
        self.next_heading = -math.inf
        self.next_correction = -math.inf  # a running filter's waiting fixes and blobs wait until then
        self.position_std = []  # per Pose message sent
        self.job = None  # a self-alignment running in the background
        self.coasted_out = 0  # poses not sent: the marker unseen for longer than MAX_COAST_S
        self.waiting = []  # fixes since the tracker's last IMU sample
        self.pixels = []  # blobs since the tracker's last IMU sample, once its filter runs (observations)
        self.estimated = alignment is None
        # The output's offset from the filter (its corrections spread over the next outputs); its
        # step per output is the marker's measurement noise while tracked (NOISE_FIXES).
        self.blend = CorrectionBlend()
        self.noise = deque(maxlen=NOISE_FIXES)
        self.step = math.inf  # the median of noise, as of the newest fixes
        self.sending = False  # whether the previous sample's pose went out


def warm_up() -> None:
    """Compile the filter's step (numba, cached) before real time starts: a few samples and a fix."""
    f = FusionFilter(initial_orientation=(1.0, 0.0, 0.0, 0.0))
    for k in range(3):
        f.predict(0.01 * k, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
    f.correct(0.005, (0.0, 0.0, 0.0), 1.0)
    f.pose()


def _estimate(arrays, blobs=()):
    """The alignment of one window (t_imu, gyr, acc, q, t_optical, positions), or why it failed.

    With the marker's blobs (t, camera, uv) the optical positions are those of the path fitted to
    them (:func:`vreelab.fusion.trajectory.fit_trajectory`: the optical tracker's outputs lag a
    moving marker, a lag the fit would take for a clock offset); without, or where that fit fails,
    the tracker's outputs themselves."""
    arrays = list(arrays)
    if len(blobs) >= MIN_BLOBS:
        try:
            path = fit_trajectory([b[0] for b in blobs], [b[1] for b in blobs], [b[2] for b in blobs],
                                  arrays[4], arrays[5])
        except ValueError:
            path = None
        if path is not None:
            fitted = path.positions(arrays[4])
            arrays[5] = np.where(np.isfinite(arrays[5]), fitted, np.nan)
    try:
        alignment = estimate_alignment(*arrays, search_s=SEARCH_S)
    except ValueError as exc:
        return str(exc)
    if alignment.rotation_std_deg > ACCEPT_ROTATION_STD_DEG \
            or alignment.clock_offset_std_s > ACCEPT_OFFSET_STD_S:
        return (f"too uncertain yet (rotation {alignment.rotation_std_deg:.2f} deg, clock offset "
                f"{1000 * alignment.clock_offset_std_s:.2f} ms standard errors; wants at most "
                f"{ACCEPT_ROTATION_STD_DEG} deg and {1000 * ACCEPT_OFFSET_STD_S} ms): more motion needed")
    return alignment


def _filter(alignment, params, initial_orientation=None):
    """A tracker's filter: the alignment's rotation and clock offset; its lever arm where it was
    determined (the filter refines it within its std), else estimated from zero by the filter; the
    world's vertical refined from the alignment's. The clock offset is refined within
    ``params.clock_offset_prior_std_s`` (0: held). Refining it from the fixes made it worse on the
    simulated climb's hands (2-7 ms off, against 0.6-3 ms held), the optical stream's own timing
    errors taken for the offset's; from the blobs (their exposure times) it comes within about 0.5
    ms (:class:`FusionStage`'s ``observations``)."""
    if alignment.lever_arm_determined:
        lever, std = alignment.lever_arm_mm, float(np.max(alignment.lever_arm_std_mm))
    else:
        lever, std = np.zeros(3), params.lever_arm_prior_std_mm
    return FusionFilter(params, enu_to_world=alignment.enu_to_board, lever_arm_mm=lever, lever_arm_std_mm=std,
                        gravity_tilt_std_rad=params.gravity_tilt_prior_std_rad,
                        clock_offset_s=alignment.clock_offset_s,
                        clock_offset_std_s=params.clock_offset_prior_std_s,
                        initial_orientation=initial_orientation)


class FusionStage:
    """Raw IMU samples and optical fixes -> ``Pose:`` messages, one filter per tracker.

    Parameters
    ----------
    tracker_ids : dict
        limb -> tracker ID (1-4).
    orientation : OrientationStage
        Runs before this stage on every sample; its newest quaternion of a tracker (sensor to ENU)
        is the self-alignment's orientation and the filter's heading reference.
    alignments : dict, optional
        tracker ID -> :class:`vreelab.fusion.ImuAlignment`; a tracker without one aligns itself.
    params : FusionParameters, optional
    align_s, retry_s, heading_period_s : float
        :data:`ALIGN_S`, :data:`RETRY_S`, :data:`HEADING_PERIOD_S`.
    observations : bool
        A running filter is corrected by its marker's blobs (:meth:`on_observation`,
        :meth:`vreelab.fusion.FusionFilter.correct_pixel`) instead of its fixes, which then only
        start or restart it, and refines its clock offset (the default ``params``:
        ``clock_offset_prior_std_s`` :data:`ACCEPT_OFFSET_STD_S`); False: by the fixes, the clock
        offset held.
    pixel_std_px : float, px
        The blobs' centroid noise per image axis (default the optical filter's own,
        ``KalmanParameters().pixel_noise_px``, 0.2 px: the thesis' 0.4 mm jitter at 2.7 m; the
        simulator's centroids scatter by about 0.1 px against the truth at rest), to which the
        filter adds the blob's image motion over the exposure time's jitter
        (``FusionParameters.pixel_time_std_s``: 0.2-0.5 px in the simulator at 0.2-2 m/s).
    background : bool
        Estimate the alignments in a worker process (real time: a fit takes a few hundred ms, which
        would stall the loop); False (lockstep) fits in line, so that a run is reproducible.
    """

    name = "fusion"

    def __init__(self, tracker_ids: dict, orientation, alignments=None,
                 params: FusionParameters | None = None, align_s: float = ALIGN_S, retry_s: float = RETRY_S,
                 heading_period_s: float = HEADING_PERIOD_S, background: bool = False,
                 observations: bool = True, pixel_std_px: float | None = None):
        durations = (("align_s", align_s), ("retry_s", retry_s), ("heading_period_s", heading_period_s))
        for name, value in durations:
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a positive duration in s, got {value!r}")
        if not isinstance(observations, bool):
            raise ValueError(f"observations: expected True or False, got {observations!r}")
        self.observations = observations
        pixel_std_px = KalmanParameters().pixel_noise_px if pixel_std_px is None else pixel_std_px
        if isinstance(pixel_std_px, bool) or not (isinstance(pixel_std_px, int | float)
                                                  and math.isfinite(pixel_std_px) and pixel_std_px > 0):
            raise ValueError(f"pixel_std_px: expected a positive number (px), got {pixel_std_px!r}")
        self.pixel_std_px = float(pixel_std_px)
        self.params = params or FusionParameters(
            measured_within_s=MEASURED_WITHIN_S,
            clock_offset_prior_std_s=ACCEPT_OFFSET_STD_S if observations else 0.0)
        self.orientation = orientation
        self.align_s, self.retry_s = float(align_s), float(retry_s)
        self.heading_period_s = float(heading_period_s)
        alignments = dict(alignments or {})
        self.limbs = {int(i): limb for limb, i in tracker_ids.items()}
        self.trackers = {i: _Tracker(limb, alignments.get(i), self.params) for i, limb in self.limbs.items()}
        self.by_limb = {t.limb: t for t in self.trackers.values()}
        self.quaternion_only = 0  # samples without raw readings (nothing to fuse)
        self._pool = None
        if background:
            # Its own process: a fit is mostly Python (the least-squares callbacks), which in a thread
            # would hold the interpreter's lock against the loop for most of its few hundred ms.
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))

    def handles(self, event) -> bool:
        return isinstance(event, ImuSample)

    def on_fix(self, limb: str, t: float, xyz, std) -> None:
        """One measured optical position of ``limb`` at capture time ``t`` (the position stage's).

        Kept until the tracker's next IMU sample, whose event applies it (the filter's roll-back
        is this stage's work, not the optical stage's, and no pose is made in between)."""
        tracker = self.by_limb.get(limb)
        if tracker is not None:
            tracker.waiting.append((float(t), np.array(xyz, float), np.array(std, float)))

    def on_observation(self, limb: str, t: float, camera, uv) -> None:
        """One blob the optical tracker's filter of ``limb`` took (the position stage's): kept while
        the tracker aligns itself, whose trajectory is fitted to them."""
        tracker = self.by_limb.get(limb)
        if tracker is not None and tracker.filter is None:
            tracker.observations.append((float(t), camera, np.array(uv, float)))
        elif tracker is not None:
            self._observed(tracker, t, camera, uv)

    def _observed(self, tracker: _Tracker, t: float, camera, uv) -> None:
        """A blob of a tracker whose filter runs: kept, as its fixes, until its next IMU sample (with
        ``observations``; without, the fixes correct the filter)."""
        if self.observations:
            tracker.pixels.append((float(t), camera, np.array(uv, float), self.pixel_std_px))

    def _correct(self, tracker: _Tracker, fixes, pixels) -> None:
        """Correct a tracker's filter with what came since its last IMU sample: its fixes, or (with
        ``observations``) its blobs, the fixes then only starting or restarting it."""
        tracker.filter.correct_all(fixes, pixels, restart_only=self.observations)

    def on_event(self, sample: ImuSample, outputs) -> None:
        tracker = self.trackers.get(int(sample.tracker))
        if tracker is None:
            return  # the orientation stage counts unknown trackers
        if sample.gyr is None or sample.acc is None:
            self.quaternion_only += 1  # (and its fixes: nothing to fuse them with)
            tracker.waiting, tracker.pixels = [], []
            return
        t = float(sample.timestamp_s)
        waiting = pixels = ()
        if tracker.filter is None or t >= tracker.next_correction:
            waiting, tracker.waiting = tracker.waiting, []
            pixels, tracker.pixels = tracker.pixels, []
            if tracker.filter is not None and (waiting or pixels):
                tracker.next_correction = t + CORRECT_PERIOD_S
        # Where the pose would be without this sample's corrections (the newest state moved on):
        # the output keeps to it (CorrectionBlend). Only a fix or a reference corrects the state;
        # after a pause the stream restarts as it is.
        predicted = None
        corrected = waiting or pixels or t >= tracker.next_heading
        if tracker.filter is not None and tracker.sending and corrected:
            predicted = tracker.filter.pose(t + tracker.filter.clock_offset_s)
        tracker.sending = False
        self._measurement_noise(tracker, waiting, pixels)
        if tracker.filter is None:
            tracker.fixes.extend(waiting)
        elif waiting or pixels:
            self._correct(tracker, waiting, pixels)
        newest = self.orientation.latest.get(int(sample.tracker))
        q_enu = newest[1] if newest is not None and newest[0] == sample.timestamp_s else None
        if tracker.filter is None:
            if q_enu is not None:
                tracker.imu.append((t, np.asarray(sample.gyr, float), np.asarray(sample.acc, float), q_enu))
            self._align(tracker, t)
            if tracker.filter is None:
                return
        else:
            if q_enu is not None and not tracker.filter.started:
                # A given alignment: the filter starts (at its first fix) in the tracker's own orientation.
                tracker.filter.initial_orientation = quat_multiply(tracker.alignment.enu_to_board, q_enu)
            reference = gravity = None
            if q_enu is not None and t >= tracker.next_heading:
                reference = quat_multiply(tracker.alignment.enu_to_board, q_enu)
                tracker.next_heading = t + self.heading_period_s
                gravity = self._shared_gravity(tracker)
            tracker.filter.predict(t, sample.gyr, sample.acc, heading_reference=reference,
                                   gravity_reference=gravity)
        pose = tracker.filter.pose(t + tracker.filter.clock_offset_s)
        if pose is None:
            return
        if pose.since_fix_s > MAX_COAST_S:
            tracker.coasted_out += 1
            tracker.blend.reset()
            return
        tracker.sending = True
        step = tracker.step
        before = None if predicted is None else predicted.position
        xyz, offset = tracker.blend.output(pose.position, before, step)
        # The offset kept is a known error of the output: added to the filter's std per axis.
        std = np.sqrt(pose.position_std ** 2 + offset ** 2)
        seq = outputs.send(POSE_STREAMS[tracker.limb], pose.t, xyz=tuple(float(v) for v in xyz),
                           q=tuple(float(v) for v in pose.quaternion), flag=pose.flag)
        if seq is not None:
            tracker.position_std.append(std)

    def _measurement_noise(self, tracker: _Tracker, fixes, pixels) -> None:
        """Keep the newest measurements' noise (:data:`NOISE_FIXES`), mm, and its median, the blend's
        step: with blobs, each blob's centroid std at the marker's depth in its camera (the filter's
        marker position); with fixes, each fix's std."""
        noises = []
        if self.observations:
            newest = tracker.filter.pose() if pixels and tracker.filter is not None else None
            for _, camera, _, std_px in pixels if newest is not None else ():
                depth = float(camera.R[2] @ newest.position + camera.t[2])
                if depth > 0:
                    noises.append(float(np.max(std_px)) * depth / float(camera.K[0, 0]))
        else:
            noises = [float(np.sqrt(np.mean(fix[2] ** 2))) for fix in fixes]
        kept = [n for n in noises if math.isfinite(n) and n > 0]
        if kept:
            tracker.noise.extend(kept)
            tracker.step = float(np.median(tracker.noise))

    def _shared_gravity(self, tracker: _Tracker):
        """The world's vertical as the other trackers have it, as ``(g, std)`` for
        :meth:`FusionFilter.predict`, or None (fewer than two others fusing).

        The trackers of one climber share the vertical; each filter's own estimate can be wrong
        with a small std (a foot that mostly rests cannot tell a tilt from its accelerometer's
        offset), so the reference is the others' median direction (robust to one of them wrong),
        with their median std, at least SHARE_FLOOR_RAD.
        """
        others = [o.filter.vertical() for o in self.trackers.values()
                  if o is not tracker and o.filter is not None]
        others = [v for v in others if v is not None]
        if len(others) < 2:
            return None
        directions = np.array([g / np.linalg.norm(g) for g, _ in others])
        median = np.median(directions, axis=0)
        std = max(float(np.median([s for _, s in others])), SHARE_FLOOR_RAD)
        return median * np.linalg.norm(others[0][0]) / np.linalg.norm(median), std

    def finish(self, outputs) -> None:
        self.stop(outputs)

    def stop(self, outputs) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def _align(self, tracker: _Tracker, t: float) -> None:
        """Try the self-alignment on the newest ``align_s`` of the tracker's samples and fixes."""
        horizon = t - max(self.align_s, MAX_ALIGN_S)
        for kept in (tracker.imu, tracker.fixes, tracker.observations):
            while kept and kept[0][0] < horizon:
                kept.popleft()
        if tracker.job is not None:
            if not tracker.job.done():
                return
            job, tracker.job = tracker.job, None
            try:
                result = job.result()
            except Exception as exc:  # the worker process died (killed, out of memory): said, tried again
                result = f"the alignment's worker failed ({type(exc).__name__}: {exc})"
            self._aligned(tracker, t, result)
            return
        if not tracker.imu or t - tracker.imu[0][0] < self.align_s or t < tracker.next_attempt:
            return
        tracker.next_attempt = t + self.retry_s
        imu, fixes, blobs = list(tracker.imu), list(tracker.fixes), list(tracker.observations)
        if len(fixes) < 2:
            tracker.error = "no optical fixes of its marker"
            return
        arrays = (*(np.array([s[k] for s in imu]) for k in range(4)),
                  *(np.array([f[k] for f in fixes]) for k in range(2)))
        if self._pool is not None:
            try:
                tracker.job = self._pool.submit(_estimate, arrays, blobs)
                return
            except RuntimeError:  # a broken pool (its worker died): fitted in line from now on
                self._pool = None
        self._aligned(tracker, t, _estimate(arrays, blobs))

    def _aligned(self, tracker: _Tracker, t: float, result) -> None:
        """Start the tracker's filter with a self-alignment's result (or keep its error)."""
        if isinstance(result, str):
            tracker.error = result
            return
        alignment = result
        tracker.error = None
        tracker.alignment = alignment
        # Start on the last second kept (the filter's history): samples and fixes in time order, the
        # orientation at the first fix from the tracker's own filter turned to the world.
        start = t - self.params.history_s
        replay_fixes = [f for f in tracker.fixes if f[0] >= start]
        replay_imu = [s for s in tracker.imu if s[0] + alignment.clock_offset_s >= start]
        q0 = None
        if replay_fixes and replay_imu:
            nearest = min(replay_imu, key=lambda s: abs(s[0] + alignment.clock_offset_s - replay_fixes[0][0]))
            q0 = quat_multiply(alignment.enu_to_board, nearest[3])
        tracker.filter = _filter(alignment, self.params, q0)
        events = sorted([(s[0] + alignment.clock_offset_s, 0, k) for k, s in enumerate(replay_imu)]
                        + [(f[0], 1, k) for k, f in enumerate(replay_fixes)])
        for _, kind, k in events:
            if kind == 0:
                s = replay_imu[k]
                tracker.filter.predict(s[0], s[1], s[2])
            else:
                f = replay_fixes[k]
                tracker.filter.correct(f[0], f[1], f[2])
        tracker.imu.clear()
        tracker.fixes.clear()
        tracker.observations.clear()

    def refined(self, limb: str) -> dict | None:
        """The alignment as the limb's filter has refined it from the fixes so far
        (:meth:`vreelab.fusion.FusionFilter.refined`, plain numbers), or None before its start."""
        tracker = self.by_limb[limb]
        refined = None if tracker.filter is None else tracker.filter.refined()
        if refined is None:
            return None
        return {k: (v.tolist() if isinstance(v, np.ndarray) else float(v)) for k, v in refined.items()}

    def summary(self) -> dict:
        """Per limb: ``state`` ("fusing", "aligning", "not aligned: <why>"), ``alignment`` (its
        :meth:`~vreelab.fusion.ImuAlignment.to_dict`, or None), ``self_aligned``, ``refined``
        (:meth:`refined`), ``coasted_out`` (poses not sent: the marker unseen for longer than
        :data:`MAX_COAST_S`), ``skipped`` (the filter's counts); and ``quaternion_only`` samples."""
        out = {}
        for tracker in self.trackers.values():
            if tracker.filter is not None and tracker.filter.started:
                state = "fusing"
            elif tracker.filter is not None:
                state = "waiting for optical fixes"
            elif tracker.error is not None:
                state = f"not aligned: {tracker.error}"
            else:
                state = "aligning"
            alignment = None if tracker.alignment is None else tracker.alignment.to_dict()
            out[tracker.limb] = {"state": state, "alignment": alignment, "self_aligned": tracker.estimated,
                                 "refined": self.refined(tracker.limb), "coasted_out": tracker.coasted_out,
                                 "skipped": {} if tracker.filter is None else dict(tracker.filter.skipped)}
        return {"trackers": out, "quaternion_only": self.quaternion_only}
