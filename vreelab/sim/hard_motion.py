"""Hard translations of a climber's tracker: shaking, slaps onto a hold, falls caught by the rope.

Climbing is full of short, violent accelerations: a hand slapping onto a hold stops within a
few hundredths of a second, a dyno throws the body upwards, a fall into the rope is free fall
followed by a hard catch. Such motions reach several g and can go beyond the accelerometer's
range (the FXOS8700CQ set to +-8 g clips each axis there). BROAD's translation trials (Laidig
et al., Data 6(7), 2021) shake the IMU by hand at up to about 10.7 g.

A motion here is a sum of acceleration pulses (raised cosines, each with a direction, height
and width) on top of a slow wobble of the orientation: the pulses are chosen so that every
movement ends at rest again (the velocity gains sum to zero), their double integral is closed
form (so the simulated accelerometer of :func:`vreelab.sim.imu.simulate_imu` sees exactly the
accelerations of the pulses; the shortest, 20 ms, span several samples at BROAD's 286 Hz). The
heights and widths are assumed from the physics of each motion (stated beside each one); the
peak accelerations span about 2 to 25 g, so that the class reaches beyond the sensor's range.

Scenes (:data:`HARD_SCENES`): ``shaking`` (back-and-forth shaking in bouts with pauses, as in
BROAD's fast-translation trials with breaks), ``shaking-continuous`` (the same without pauses),
``slaps`` (reaches that end with a hard stop at a hold, and back), ``falls`` (short falls into
the rope with a bounce).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..inertial import GRAVITY
from ..rotations import quat_from_rotvec, quat_multiply

HARD_SCENES = ("shaking", "shaking-continuous", "slaps", "falls")


@dataclass(frozen=True)
class Pulses:
    """Raised-cosine acceleration pulses: a(t) = height/2 * (1 - cos(2 pi (t - start) / width)) * direction.

    start_s, width_s, height_m_s2 : ndarray (P,), s, s, m/s^2
    direction : ndarray (P, 3), unit vectors, ENU
    """

    start_s: np.ndarray
    width_s: np.ndarray
    height_m_s2: np.ndarray
    direction: np.ndarray

    def position(self, t) -> np.ndarray:
        """Displacement (N, 3), m, ENU, at times t (N,) s: the double integral of the pulses."""
        t = np.asarray(t, float)[:, None]
        tau = t - self.start_s[None, :]
        w, h = self.width_s[None, :], self.height_m_s2[None, :]
        inside = np.clip(tau, 0.0, w)
        k = 2.0 * np.pi / w
        # Within the pulse: h/2 * (tau^2 / 2 + (cos(k tau) - 1) / k^2); after it the velocity h w / 2
        # carries on.
        during = 0.5 * h * (0.5 * inside**2 + (np.cos(k * inside) - 1.0) / k**2)
        after = 0.5 * h * w * np.maximum(tau - w, 0.0)
        return (during + after) @ self.direction

    def acceleration(self, t) -> np.ndarray:
        """Acceleration (N, 3), m/s^2, ENU (the pulses' sum, for checks)."""
        t = np.asarray(t, float)[:, None]
        tau = t - self.start_s[None, :]
        w = self.width_s[None, :]
        on = (tau >= 0) & (tau <= w)
        a = np.where(on, 0.5 * self.height_m_s2[None, :] * (1.0 - np.cos(2.0 * np.pi * tau / w)), 0.0)
        return a @ self.direction


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _random_direction(rng, vertical_weight=1.0):
    d = rng.normal(size=3)
    d[2] *= vertical_weight
    return _unit(d)


def shaking_pulses(rng, seconds: float, start_s: float, pauses: bool = True) -> Pulses:
    """Bouts of back-and-forth shaking by hand.

    Each cycle is four pulses (+, -, -, +: out and back) along one direction; one bout lasts
    3-8 s, the direction changes between bouts. The pulses of a half-cycle differ in width (a
    sharper stop on one side, as a hand shakes), so the peaks are asymmetric. Peak
    accelerations are drawn from 3 to 14 g (BROAD's fast translations reach about 10.7 g) and
    the stroke from 0.1 to 0.3 m (assumed: a forearm's swing); the period follows (about 3 to
    8 Hz). With ``pauses`` the bouts are separated by 1.5-4 s of holding still.
    """
    starts, widths, heights, directions = [], [], [], []
    t = start_s
    while t < seconds - 1.0:
        bout = rng.uniform(3.0, 8.0)
        peak = rng.uniform(3.0, 14.0) * GRAVITY
        stroke = rng.uniform(0.1, 0.3)
        direction = _random_direction(rng)
        sharp = rng.uniform(0.5, 1.0)  # the sharp pulse's width over the broad one's
        # The stroke of a half-cycle of quarter periods q: peak * sharp * (1 + sharp) * q^2.
        quarter = math.sqrt(stroke / (peak * sharp * (1.0 + sharp)))
        end = min(t + bout, seconds - 0.5)
        while t + 4 * quarter < end:
            # out: accelerate (broad), stop (sharp); back: accelerate (sharp), stop (broad)
            for sign, sharp_pulse in ((1.0, False), (-1.0, True), (-1.0, True), (1.0, False)):
                width = 2.0 * quarter * (sharp if sharp_pulse else 1.0)
                height = peak if sharp_pulse else peak * sharp  # equal velocity gains
                starts.append(t)
                widths.append(width)
                heights.append(sign * height)
                directions.append(direction)
                t += width
        t += rng.uniform(1.5, 4.0) if pauses else rng.uniform(0.0, 0.1)
    return _pulses(starts, widths, heights, directions)


def slap_pulses(rng, seconds: float, start_s: float) -> Pulses:
    """Reaches that end in a slap onto a hold, then back.

    A reach accelerates over 0.15-0.3 s to 1-2.5 m/s (assumed: a fast move between holds) and
    stops within 20-40 ms on the hold (a hand slapping onto a hold; the peak deceleration,
    2 * speed / stop time, is about 5 to 25 g), then rests 0.3-1.5 s on the hold and returns
    smoothly (two 0.4 s pulses). Mostly upward and sideways (towards the next hold).
    """
    starts, widths, heights, directions = [], [], [], []
    t = start_s
    while t < seconds - 2.5:
        direction = _unit(rng.normal(size=3) + np.array([0.0, 0.0, 1.5]))
        speed = rng.uniform(1.0, 2.5)
        reach = rng.uniform(0.15, 0.3)
        stop = rng.uniform(0.02, 0.04)
        for width, gain in ((reach, speed), (stop, -speed)):
            _append(starts, widths, heights, directions, t, width, gain, direction)
            t += width
        t += rng.uniform(0.3, 1.5)
        back = 0.4
        velocity = speed * (reach + stop) / 2.0 / back  # the same displacement back over 2 pulses
        for gain in (-velocity, velocity):
            _append(starts, widths, heights, directions, t, back, gain, direction)
            t += back
        t += rng.uniform(0.5, 1.5)
    return _pulses(starts, widths, heights, directions)


def fall_pulses(rng, seconds: float, start_s: float) -> Pulses:
    """Short falls into the rope.

    Free fall for 0.2-0.5 s (the specific force drops to nearly zero: a -g pulse of twice that
    width has the same velocity gain), then the rope's catch over 0.15-0.35 s (assumed; its peak,
    from the fall's speed and the catch's duration, is about 2 to 17 g), a bounce (a third of the
    speed up and caught again), a swing into the wall and back (0.3 s pulses of up to 6 m/s^2
    horizontal),
    then 2-4 s hanging still while the belayer takes the rope back in (the climber rises by the
    fall's height over 2 s).
    """
    starts, widths, heights, directions = [], [], [], []
    t = start_s
    down = np.array([0.0, 0.0, -1.0])
    while t < seconds - 6.0:
        fall = rng.uniform(0.2, 0.5)
        speed = GRAVITY * fall
        catch = rng.uniform(0.15, 0.35)
        bounce = speed / 3.0
        swing_start = t + 2.0 * fall + catch
        for width, gain in ((2.0 * fall, speed), (catch, -speed - bounce), (0.4, bounce)):
            _append(starts, widths, heights, directions, t, width, gain, down)
            t += width
        # Depth after the bounce: each pulse moves by gain * (time since its middle).
        depth = sum(h * w / 2.0 * (t - s - w / 2.0)
                    for s, w, h in zip(starts[-3:], widths[-3:], heights[-3:], strict=True))
        swing = _unit(np.r_[rng.normal(size=2), 0.0])
        swing_speed = rng.uniform(0.2, 0.45)
        for gain in (swing_speed, -2.0 * swing_speed, swing_speed):  # out, back, stop: ends where it began
            _append(starts, widths, heights, directions, swing_start, 0.3, gain, swing)
            swing_start += 0.3
        t += rng.uniform(0.5, 1.0)
        rise = 2.0
        for gain in (depth / rise, -depth / rise):  # two pulses of width rise: up by depth
            _append(starts, widths, heights, directions, t, rise, gain, -down)
            t += rise
        t += rng.uniform(0.5, 2.0)
    return _pulses(starts, widths, heights, directions)


def _append(starts, widths, heights, directions, start, width, gain, direction):
    """A pulse of width ``width`` s that changes the velocity by ``gain`` m/s along ``direction``."""
    starts.append(start)
    widths.append(width)
    heights.append(2.0 * gain / width)
    directions.append(direction)


def _pulses(starts, widths, heights, directions) -> Pulses:
    return Pulses(np.asarray(starts, float), np.asarray(widths, float), np.asarray(heights, float),
                  np.asarray(directions, float).reshape(-1, 3))


def wobble(rng, amplitude_rad: float = 1.2, frequencies_hz=(0.15, 0.4, 0.9)):
    """A slow seeded rotation: rotation vector (N, 3) of t (N,) as sums of sines per axis (assumed:
    the wrist turns while it moves)."""
    phases = rng.uniform(0.0, 2.0 * np.pi, (len(frequencies_hz), 3))
    weights = rng.uniform(0.3, 1.0, (len(frequencies_hz), 3)) / len(frequencies_hz)
    f = np.asarray(frequencies_hz, float)

    def rotvec(t):
        t = np.asarray(t, float)
        angles = 2.0 * np.pi * f[None, :, None] * t[:, None, None] + phases[None]
        return amplitude_rad * np.einsum("kj,nkj->nj", weights, np.sin(angles))

    return rotvec


def hard_motion(name: str, seconds: float, seed: int = 0, still_s: float = 5.0):
    """The motion of a hard-translation scene of :data:`HARD_SCENES`.

    Returns
    -------
    motion : callable t (N,) s -> (q (N, 4) sensor to ENU, p (N, 3) m, ENU), still for ``still_s``
    pulses : Pulses
    """
    rng = np.random.default_rng([seed, 14])
    if name == "shaking":
        pulses = shaking_pulses(rng, seconds, still_s, pauses=True)
    elif name == "shaking-continuous":
        pulses = shaking_pulses(rng, seconds, still_s, pauses=False)
    elif name == "slaps":
        pulses = slap_pulses(rng, seconds, still_s)
    elif name == "falls":
        pulses = fall_pulses(rng, seconds, still_s)
    else:
        raise ValueError(f"name: unknown hard-translation scene {name!r} (known: {', '.join(HARD_SCENES)})")
    base = quat_from_rotvec(rng.uniform(-0.6, 0.6, 3) + np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
    turn = wobble(rng)

    def motion(t):
        t = np.asarray(t, float)
        moving = np.maximum(t - still_s, 0.0)
        turned = quat_from_rotvec(turn(moving) - turn(np.zeros(1)))
        q = quat_multiply(np.broadcast_to(base, (len(t), 4)), turned)
        return q, np.array([0.0, 0.0, 1.0]) + pulses.position(t)

    return motion, pulses


def peak_g(pulses: Pulses, seconds: float, rate_hz: float = 1000.0) -> float:
    """The largest acceleration (without gravity) of the pulses over ``seconds``, in g."""
    t = np.arange(0.0, seconds, 1.0 / rate_hz)
    return float(np.linalg.norm(pulses.acceleration(t), axis=1).max() / GRAVITY)
