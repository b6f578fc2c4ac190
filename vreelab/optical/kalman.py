"""Predictive filtering of one marker's position: the thesis' Kalman filter, on real timestamps.

Rebuilds the *Predictive Filtering* module of the thesis (3.1 "Predictive
Filtering", Fig. 3.7 and 3.8: a Kalman filter that smooths jitter and bridges
occlusions; 4.3.3, Fig. 4.4; 5.2.1 "Tracking Stage": a position predicted
between two camera frames doubles the 30 fps of the IR cameras to the 60 Hz of
6.3.1). Beyond the thesis:

* the filter runs on the frames' real capture times (variable dt: jitter,
  dropped frames), never on an assumed frame rate;
* a marker hidden from the cameras is predicted with a covariance that grows,
  until ``max_prediction_s`` without a measurement makes it "lost";
* measurements are gated by their Mahalanobis distance (chi-square);
* besides triangulated 3-D points it takes single 2-D observations of one
  camera at that camera's own exposure time (SCAAT, "single constraint at a
  time": Welch & Bishop, "SCAAT: Incremental Tracking with Incomplete
  Information", SIGGRAPH 1997), an extended Kalman update linearised with
  the camera's projection Jacobian (:func:`vreelab.camera.project_points_jacobian`).
  Unsynchronised webcams with rolling shutters then need no pairing of frames by timestamp.

Model. The state is position and velocity in 3-D, ``x = (x, y, z, vx, vy, vz)``
(mm, mm/s), driven by continuous white acceleration noise of spectral
density q (mm^2/s^3) on each axis, with a velocity that decays with a time
constant tau (an integrated Ornstein-Uhlenbeck velocity, between the white
acceleration model and Singer's correlated acceleration; Bar-Shalom, Li &
Kirubarajan, "Estimation with Applications to Tracking and Navigation", 2001,
ch. 6 and 8): climbing limbs do not coast, a reach stops at its hold. ``tau = inf`` is the
constant-velocity model (the thesis' filter), whose ``Q`` is filterpy's
``Q_continuous_white_noise``. Both discretisations are exact for any dt, so
predicting to t1 and then to t2 equals predicting to t2 at once, which
irregular timestamps and many small SCAAT steps need (filterpy's
``Q_discrete_white_noise``, constant acceleration within each step, lacks that
property).

A climbing limb either holds on or moves fast (reaches at up to 2 m/s), and no
single q serves both: a q that follows a reach (at 30 Hz its tracking index is
about 14) leaves the measurement noise unfiltered at rest and amplifies it in
the mid-frame prediction. So two such models, "hold" (small q) and "move"
(large q), run as an interacting multiple model (IMM, Blom & Bar-Shalom 1988;
Bar-Shalom et al. 2001, ch. 11) with a Markov switch between them whose rates
are per second, so it too works for any dt. Each model is a filterpy
:class:`~filterpy.kalman.KalmanFilter`; the output is their
probability-weighted combination.

The per-sample arithmetic on these 6-vectors and 6 x 6 matrices (the IMM's mixing and time
update, the pixel gate and update) runs as compiled kernels (:mod:`vreelab.optical._filter_kernels`)
with the same definitions: as numpy calls on such small arrays their overhead was a hundred times
the arithmetic.

Per sample (``update_position``, ``update_pixel``, ``predict``) and over a recording
(``update_batch``, ``update_pixel_batch``) on the same code; :meth:`MarkerFilter.state` and
:meth:`MarkerFilter.from_state` save and restore the filter.

Units: mm, s, px. Times are on one clock (the capture timestamps after clock
offsets are removed) and must not run backwards.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from .._state import check_state
from ..camera import Camera
from ..conventions import FLAGS, LOST, MEASURED, PREDICTED
from . import _filter_kernels as kernels

#: The models of the IMM, in the order of :attr:`MarkerFilter.mu`.
MODELS = ("hold", "move")

_TIME_EPSILON_S = 1e-9  # times this close count as the same instant


@dataclass(frozen=True)
class KalmanParameters:
    """Noise model and limits of :class:`MarkerFilter`.

    Attributes
    ----------
    acceleration_psd_mm2_s3 : float
        Spectral density q of the white acceleration noise of the "move"
        model on each axis, mm^2/s^3: the velocity changes by about
        ``sqrt(q T)`` over a time T (Bar-Shalom et al. 2001, ch. 6), so an
        acceleration a sustained over a frame period T = 1/30 s asks for
        q ~ a^2 T. The simulated climber's hands reach 250-600 mm at peak
        speeds of up to 2 m/s along minimum-jerk paths (``sim.climber``),
        which peak at 11-38 m/s^2: a of 10-20 m/s^2 gives 3e6-1.3e7
        mm^2/s^3. The upper end: with too small a q the gate rejects good
        measurements of fast reaches and the filter falls behind, while a
        larger q changes the errors on the simulated climber little.
    hold_acceleration_psd_mm2_s3 : float
        q of the "hold" model, mm^2/s^3: a limb on a hold sways with the body,
        a few mm at about 1 Hz (assumed), a ~ 0.1-0.3 m/s^2, q ~ a^2 T:
        3e2-3e3.
    velocity_time_constant_s : float
        tau of the velocity's decay in both models, s; ``math.inf`` for
        constant velocity. A minimum-jerk reach seen at its peak speed v stops
        after another v T / 3.75 (T its duration, 0.25-1.4 s on the simulated
        wall): tau = T / 3.75, 0.07-0.37 s, about 0.15 s for a typical reach.
        A reach hidden by an occlusion is then predicted far better than with
        constant velocity; steady motion (a straight line, the rotating
        platform's circle) is followed a little less well: use ``math.inf``
        for such experiments.
    mean_hold_s, mean_move_s : float
        Mean time a limb stays in each model, s, the rates of the Markov
        switch (1 / mean). Three points of contact: one limb moves at a time,
        reaches last 0.25-1.4 s (simulator, ``MotionParameters``), a limb holds
        for a few of its neighbours' moves.
    position_noise_mm : float
        Standard deviation of a triangulated point on each axis, mm. The
        thesis measured a jitter of about 0.4 / 0.26 / 0.75 mm per axis
        (6.2.2); rounded up to 1 mm for the larger errors of a moving marker
        seen by unsynchronised cameras. Pass a point's own covariance to
        :meth:`MarkerFilter.update_position` where it is known.
    pixel_noise_px : float
        Standard deviation of a marker centroid on each image axis, px (SCAAT
        updates): 0.4 mm at about 2.7 m with the C920's focal length of about
        1360 px is 0.2 px, the thesis' jitter (6.2.2) as a centroid precision.
    initial_speed_mm_s : float
        Standard deviation of each velocity component of a newly initialised
        marker, mm/s: a hand may be anywhere between rest and 2 m/s (the
        simulator's peak hand speed); 1 m/s puts 2 m/s at two sigma.
    max_prediction_s : float
        Longest time a marker is predicted without a measurement before it is
        "lost", s. Half a second covers a hand passing in front of the torso
        (the thesis' dead zone, 6.4.1); much longer and a prediction of a
        reaching hand is hundreds of mm off.
    gate_probability : float
        Probability mass of the chi-square gate on the innovation's squared
        Mahalanobis distance (3 degrees of freedom for a 3-D point, 2 for a
        pixel observation); 0.999 rejects one good measurement in a thousand.
    """

    acceleration_psd_mm2_s3: float = 1.0e7
    hold_acceleration_psd_mm2_s3: float = 1.0e3
    velocity_time_constant_s: float = 0.15
    mean_hold_s: float = 1.0
    mean_move_s: float = 0.5
    position_noise_mm: float = 1.0
    pixel_noise_px: float = 0.2
    initial_speed_mm_s: float = 1000.0
    max_prediction_s: float = 0.5
    gate_probability: float = 0.999

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            infinite_ok = f.name == "velocity_time_constant_s"  # inf: constant velocity
            if not (number and value > 0 and (math.isfinite(value) or (infinite_ok and value == math.inf))):
                raise ValueError(f"{f.name} must be a positive number, got {value!r}")
        if not self.gate_probability < 1.0:
            raise ValueError(f"gate_probability must lie in (0, 1), got {self.gate_probability!r}")
        if self.hold_acceleration_psd_mm2_s3 > self.acceleration_psd_mm2_s3:
            raise ValueError("hold_acceleration_psd_mm2_s3 must not exceed acceleration_psd_mm2_s3")

    @property
    def process_noise_densities(self) -> tuple[float, float]:
        """q of the models of :data:`MODELS`, mm^2/s^3."""
        return (self.hold_acceleration_psd_mm2_s3, self.acceleration_psd_mm2_s3)

    def gate(self, dof: int) -> float:
        """Largest accepted Mahalanobis distance (not squared) for ``dof`` degrees of freedom."""
        return gate_distance(self.gate_probability, dof)

    def switching_matrix(self, dt: float) -> np.ndarray:
        """Model transition probabilities (2, 2) over dt s, row: from, column: to."""
        # expm([[-a, a], [b, -b]] dt) of the two-state Markov chain with rates a = 1/hold, b = 1/move.
        a, b = 1.0 / self.mean_hold_s, 1.0 / self.mean_move_s
        stationary = np.array([b, a]) / (a + b)
        return stationary[None, :] + math.exp(-(a + b) * dt) * (np.eye(2) - stationary[None, :])

    @property
    def stationary_probabilities(self) -> np.ndarray:
        """Long-run model probabilities (2,): the time fractions mean_hold : mean_move."""
        total = self.mean_hold_s + self.mean_move_s
        return np.array([self.mean_hold_s, self.mean_move_s]) / total


@functools.lru_cache(maxsize=64)
def gate_distance(probability: float, dof: int) -> float:
    """Mahalanobis distance (not squared) within which ``probability`` of a chi-square(dof) lies."""
    return float(np.sqrt(chi2.ppf(probability, dof)))


def transition_matrix(dt: float, tau: float = math.inf) -> np.ndarray:
    """Transition F (6, 6) over ``dt`` s of x = (position mm, velocity mm/s), velocity decaying with tau s."""
    F = np.eye(6)
    if math.isinf(tau):
        F[:3, 3:] = dt * np.eye(3)
    else:
        F[:3, 3:] = -tau * math.expm1(-dt / tau) * np.eye(3)
        F[3:, 3:] = math.exp(-dt / tau) * np.eye(3)
    return F


def process_noise(dt: float, q: float, tau: float = math.inf) -> np.ndarray:
    """Process noise Q (6, 6) (mm^2, mm^2/s, mm^2/s^2) over dt of white acceleration of spectral density q.

    ``tau = inf``: constant velocity (filterpy's ``Q_continuous_white_noise``);
    otherwise the velocity decays with time constant tau s (integrated
    Ornstein-Uhlenbeck), the integral of ``F(s) G q G' F(s)'`` over [0, dt].
    """
    if math.isinf(tau):
        return Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q, block_size=3, order_by_dim=False)
    x = dt / tau
    one, two = -math.expm1(-x), -math.expm1(-2 * x)  # 1 - exp(-x), 1 - exp(-2x)
    if x < 0.1:  # the closed form of q_pp cancels for small x: sum its series, sum_n>=3 of
        # (-1)^(n+1) (2^(n-1) - 2) x^n / n!  = x^3/3 - x^4/4 + 7 x^5/60 - ...
        f = sum((-1) ** (n + 1) * (2 ** (n - 1) - 2) * x**n / math.factorial(n) for n in range(3, 14))
    else:
        f = x - 2 * one + 0.5 * two
    q_pp = q * tau**3 * f
    q_pv = 0.5 * q * tau**2 * one**2
    q_vv = 0.5 * q * tau * two
    return np.kron(np.array([[q_pp, q_pv], [q_pv, q_vv]]), np.eye(3))


def _check_time(t, name: str = "t") -> float:
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a time in s, got {t!r}") from None
    if not math.isfinite(t):
        raise ValueError(f"{name} must be a finite time in s, got {t!r}")
    return t


def _check_vector(value, n: int, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {value.shape}")
    if not np.all(np.isfinite(value)):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _check_covariance(value, n: int, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.shape != (n, n) or not np.all(np.isfinite(value)):
        raise ValueError(f"{name} must be a finite ({n}, {n}) covariance, got shape {value.shape}")
    if not np.allclose(value, value.T) or np.any(np.linalg.eigvalsh(0.5 * (value + value.T)) <= 0):
        raise ValueError(f"{name} must be symmetric positive definite")
    return value


def _combine(mu, xs, Ps):
    """Moment-matched mean (6,) and covariance (6, 6) of a Gaussian mixture with weights mu."""
    return kernels.combine(mu, xs, Ps)


def _log_gaussian(y, S):
    _, logdet = np.linalg.slogdet(S)
    return -0.5 * (y @ np.linalg.solve(S, y) + logdet + len(y) * math.log(2 * math.pi))


class MarkerFilter:
    """Kalman filter of one marker on real timestamps (thesis "Predictive Filtering").

    ``x = (x, y, z, vx, vy, vz)`` (mm, mm/s), a velocity that decays with
    ``velocity_time_constant_s`` (constant velocity if infinite), as an
    interacting multiple model of a "hold" and a "move" process noise (see
    the module docstring); :attr:`x` and :attr:`P` are the combined estimate.
    Every call carries the time of its sample: the filter predicts from its
    own time to that time with ``F(dt)`` and ``Q(dt)`` (times must not
    decrease).

    Parameters
    ----------
    params : KalmanParameters, optional
        Default: the defaults of :class:`KalmanParameters`.

    Attributes
    ----------
    t : float or None
        Time of the state, s (None before :meth:`initialize`).
    t_measured : float or None
        Time of the last accepted measurement, s.
    last_measured_position : ndarray of shape (3,) or None
        Filtered position right after the last accepted measurement, mm.
    models : list of filterpy.kalman.KalmanFilter
        One per entry of :data:`MODELS` (``kf.x`` (6, 1), ``kf.P`` (6, 6)).
    mu : ndarray of shape (2,)
        Model probabilities.
    """

    def __init__(self, params: KalmanParameters | None = None):
        params = KalmanParameters() if params is None else params
        if not isinstance(params, KalmanParameters):
            raise ValueError("params must be a KalmanParameters")
        self.params = params
        self.models = []
        for _ in MODELS:
            kf = KalmanFilter(dim_x=6, dim_z=3)
            kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
            kf.R = params.position_noise_mm**2 * np.eye(3)
            self.models.append(kf)
        self.mu = params.stationary_probabilities
        self.t: float | None = None
        self.t_measured: float | None = None
        self.last_measured_position: np.ndarray | None = None
        self._q = np.array(params.process_noise_densities, float)
        self._pixel_R = params.pixel_noise_px**2 * np.eye(2)
        # The last stacked state and the last prediction from it: the tracker asks every filter
        # several questions (where, how far is this blob, update) about the same instant.
        self._stacked = None  # (state key, xs, Ps, the state's arrays)
        self._predicted = None  # (state key, t, dt, (xs, Ps, mu), the state's arrays)

    # ------------------------------------------------------------------ state
    @property
    def initialized(self) -> bool:
        return self.t is not None

    def _state_key(self) -> tuple:
        # Every update assigns new arrays (this class and filterpy alike), so the identity of the
        # state's arrays tells whether it changed; the cache holds the arrays, so no new array
        # can take the id of a cached one.
        hold, move = self.models  # the two of MODELS, spelled out: this runs for every question
        return id(self.mu), id(hold.x), id(hold.P), id(move.x), id(move.P)

    def _stack(self):
        """Model means (M, 6) and covariances (M, 6, 6) (not to be written to)."""
        key = self._state_key()
        if self._stacked is None or self._stacked[0] != key:
            xs = np.ascontiguousarray([kf.x[:, 0] for kf in self.models], dtype=float)
            Ps = np.ascontiguousarray([kf.P for kf in self.models], dtype=float)
            objects = (self.mu, *(a for kf in self.models for a in (kf.x, kf.P)))
            self._stacked = (key, xs, Ps, objects)
        return self._stacked[1], self._stacked[2]

    def _set_models(self, xs, Ps, mu) -> None:
        for kf, x, P in zip(self.models, xs, Ps, strict=True):
            kf.x, kf.P = x[:, None], P
        self.mu = mu
        objects = (self.mu, *(a for kf in self.models for a in (kf.x, kf.P)))
        self._stacked = (self._state_key(), xs, Ps, objects)

    @property
    def x(self) -> np.ndarray:
        """Combined state (6,): position mm, velocity mm/s."""
        return _combine(self.mu, *self._stack())[0]

    @property
    def P(self) -> np.ndarray:
        """Combined state covariance (6, 6)."""
        return _combine(self.mu, *self._stack())[1]

    @property
    def position(self) -> np.ndarray:
        """Position (3,) mm at :attr:`t`; NaN when lost."""
        return np.full(3, np.nan) if self.track_state == LOST else self.x[:3]

    @property
    def velocity(self) -> np.ndarray:
        """Velocity (3,) mm/s at :attr:`t`; NaN when lost."""
        return np.full(3, np.nan) if self.track_state == LOST else self.x[3:]

    @property
    def track_state(self) -> str:
        """A track state of :data:`vreelab.conventions.TRACK_STATES` at :attr:`t`.

        ``"measured"`` (a measurement was accepted at :attr:`t`), ``"predicted"`` or ``"lost"``
        (never initialised, or more than ``max_prediction_s`` since the last accepted
        measurement).
        """
        return self.track_state_at(self.t)

    def track_state_at(self, t: float | None) -> str:
        """The track state the filter would have after predicting to ``t`` (s)."""
        if self.t_measured is None or t is None:
            return LOST
        age = t - self.t_measured
        if age > self.params.max_prediction_s:
            return LOST
        return MEASURED if abs(age) <= _TIME_EPSILON_S else PREDICTED

    def initialize(self, t: float, position, covariance=None) -> None:
        """Start (or restart) the filter at ``position`` (3,) mm at time ``t`` s, at rest.

        ``covariance`` (3, 3) mm^2 of the position defaults to the 3-D
        measurement noise; each velocity component gets ``initial_speed_mm_s``.
        Counts as a measurement (track state "measured").
        """
        t = _check_time(t)
        position = _check_vector(position, 3, "position")
        if covariance is None:
            covariance = self.params.position_noise_mm**2 * np.eye(3)
        covariance = _check_covariance(covariance, 3, "covariance")
        P = np.zeros((6, 6))
        P[:3, :3] = covariance
        P[3:, 3:] = self.params.initial_speed_mm_s**2 * np.eye(3)
        for kf in self.models:
            kf.x = np.concatenate([position, np.zeros(3)])[:, None]
            kf.P = P.copy()
        self.mu = self.params.stationary_probabilities
        self.t = self.t_measured = t
        self.last_measured_position = position.copy()

    def _dt(self, t: float) -> float:
        if self.t is None:
            raise ValueError("the filter is not initialised: call initialize(t, position) first")
        dt = t - self.t
        if dt < -_TIME_EPSILON_S:
            raise ValueError(f"t = {t!r} s is earlier than the filter's time {self.t!r} s")
        return max(dt, 0.0)

    def _propagate(self, dt: float):
        """IMM mixing and time update over dt: model means (2, 6), covariances (2, 6, 6), mu (2,).

        The arrays returned are shared with a cache: not to be written to.
        """
        xs, Ps = self._stack()
        if dt == 0.0:
            return xs, Ps, self.mu.copy()
        key = self._stacked[0]
        cached = self._predicted
        if cached is not None and cached[0] == key and cached[1] == self.t and cached[2] == dt:
            return cached[3]
        # The mixing (P(model i then | model j now)), then each model's F x, F P F' + Q(dt):
        # transition_matrix and process_noise in one compiled call.
        p = self.params
        result = kernels.imm_propagate(xs, Ps, np.asarray(self.mu, float), dt, self._q,
                                       p.velocity_time_constant_s, p.mean_hold_s, p.mean_move_s)
        self._predicted = (key, self.t, dt, result, self._stacked[3])  # holds the arrays: ids stay unique
        return result

    def _propagated(self, t: float):
        """Combined state (6,) and covariance (6, 6) at t; the filter is unchanged."""
        xs, Ps, mu = self._propagate(self._dt(t))
        return _combine(mu, xs, Ps)

    def predict(self, t: float):
        """Advance the state to time ``t`` s (the Kalman time update).

        Returns
        -------
        position : ndarray of shape (3,)
            mm; NaN once the marker is lost.
        covariance : ndarray of shape (3, 3)
            mm^2; NaN once the marker is lost.
        """
        t = _check_time(t)
        dt = self._dt(t)
        if dt > 0.0:
            if self.track_state_at(t) != LOST:
                self._set_models(*self._propagate(dt))
            self.t = t
        x, P = _combine(self.mu, *self._stack())
        return self._output(x[:3], P[:3, :3], self.track_state)

    def peek(self, t: float):
        """The prediction at ``t`` s without changing the filter (the thesis' mid-frame value).

        Returns position (3,) mm and covariance (3, 3) mm^2, NaN if the
        marker would be lost at ``t``.
        """
        t = _check_time(t)
        x, P = self._propagated(t)
        return self._output(x[:3], P[:3, :3], self.track_state_at(t))

    @staticmethod
    def _output(position, covariance, track_state):
        if track_state == LOST:
            return np.full(3, np.nan), np.full((3, 3), np.nan)
        return position, covariance  # parts of a fresh combination: the caller's to keep

    # --------------------------------------------------------------- gating
    def innovation_covariance(self, t: float, R=None) -> np.ndarray:
        """Covariance S (3, 3) mm^2 of a 3-D measurement's innovation at ``t`` s (filter unchanged)."""
        t = _check_time(t)
        R = self.models[0].R if R is None else _check_covariance(R, 3, "R")
        _, P = self._propagated(t)
        return P[:3, :3] + R

    def _model_predictions(self, t: float):
        """Model means (2, 6), covariances (2, 6, 6) and probabilities (2,) at t (filter unchanged)."""
        return self._propagate(self._dt(t))

    def _points_innovations(self, t: float, z, R):
        """Innovations (2, N, 3) and covariances S (2, 3, 3) of points z (N, 3) at t, per model."""
        xs, Ps, mu = self._model_predictions(t)
        y = z[None, :, :] - xs[:, None, :3]
        S = Ps[:, :3, :3] + R[None]
        return y, S, mu

    def _check_points(self, z, R):
        z = np.asarray(z, dtype=float)
        single = z.ndim == 1
        z = np.atleast_2d(z)
        if z.ndim != 2 or z.shape[1] != 3 or not np.all(np.isfinite(z)):
            raise ValueError(f"z must be finite points of shape (3,) or (N, 3), got shape {z.shape}")
        R = self.models[0].R if R is None else _check_covariance(R, 3, "R")
        return z, single, R

    def mahalanobis(self, t: float, z, R=None):
        """Mahalanobis distance of 3-D measurement(s) from the prediction at ``t`` (filter unchanged).

        The gate's quantity: the smallest distance over the IMM's models, so
        that a measurement that the "move" model explains passes even while
        the filter believes the limb holds on (the start of a reach).

        Parameters
        ----------
        t : float
            s.
        z : array_like of shape (3,) or (N, 3)
            mm.
        R : array_like of shape (3, 3), optional
            Measurement covariance, mm^2 (default: ``position_noise_mm``).

        Returns
        -------
        float or ndarray of shape (N,)
            Distance (not squared); inf if the marker is lost at ``t``.
        """
        t = _check_time(t)
        z, single, R = self._check_points(z, R)
        if self.track_state_at(t) == LOST:
            d = np.full(len(z), np.inf)
        else:
            y, S, _ = self._points_innovations(t, z, R)
            d2 = np.einsum("jni,jni->jn", y, np.linalg.solve(S, np.swapaxes(y, 1, 2)).swapaxes(1, 2))
            d = np.sqrt(d2.min(axis=0))
        return float(d[0]) if single else d

    def log_likelihood(self, t: float, z, R=None):
        """Log density (mm^-3) of 3-D measurement(s) ``z`` (3,) or (N, 3) at ``t`` under the IMM mixture.

        -inf if the marker is lost at ``t``. The filter is unchanged.
        """
        t = _check_time(t)
        z, single, R = self._check_points(z, R)
        if self.track_state_at(t) == LOST:
            out = np.full(len(z), -np.inf)
        else:
            y, S, mu = self._points_innovations(t, z, R)
            d2 = np.einsum("jni,jni->jn", y, np.linalg.solve(S, np.swapaxes(y, 1, 2)).swapaxes(1, 2))
            logdet = np.linalg.slogdet(S)[1]
            log_n = -0.5 * (d2 + logdet[:, None] + 3 * math.log(2 * math.pi))
            out = np.logaddexp.reduce(log_n + np.log(np.maximum(mu, 1e-300))[:, None], axis=0)
        return float(out[0]) if single else out

    def mahalanobis_pixel(self, t: float, camera: Camera, uv, R_px=None) -> float:
        """Mahalanobis distance of a 2-D observation ``uv`` (2,) px of ``camera`` at ``t`` (unchanged).

        The smallest over the IMM's models; inf when the marker is lost at
        ``t`` or its prediction is behind the camera.
        """
        t = _check_time(t)
        uv = _check_vector(uv, 2, "uv")
        if self.track_state_at(t) == LOST:
            return math.inf
        xs, Ps, _ = self._model_predictions(t)
        return self._pixel_distance(xs, Ps, camera, uv, R_px)

    def _pixel_distance(self, xs, Ps, camera, uv, R_px) -> float:
        R = self._pixel_R if R_px is None else _check_covariance(R_px, 2, "R_px")
        return float(kernels.pixel_distance(camera.K, camera.dist, camera.R, camera.t, xs, Ps,
                                            np.asarray(uv, float), R))

    # --------------------------------------------------------- measurements
    def update_position(self, t: float, z, R=None, gate: bool = True) -> bool:
        """Measurement update with a triangulated point ``z`` (3,) mm taken at ``t`` s.

        The filter first predicts to ``t``. A lost (or never initialised)
        filter restarts at ``z``. Otherwise ``z`` is rejected when its
        Mahalanobis distance exceeds the chi-square gate (if ``gate``).

        Parameters
        ----------
        t : float
            s.
        z : array_like of shape (3,)
            mm.
        R : array_like of shape (3, 3), optional
            Covariance of ``z``, mm^2 (default ``position_noise_mm`` on each axis).
        gate : bool
            Apply the chi-square gate (False: always use ``z``).

        Returns
        -------
        bool
            True if the measurement was used.
        """
        t = _check_time(t)
        z = _check_vector(z, 3, "z")
        R = self.models[0].R if R is None else _check_covariance(R, 3, "R")
        if self.t is not None:
            self._dt(t)  # times must not run backwards, lost or not
        if self.track_state_at(t) == LOST:
            self.initialize(t, z, R)
            return True
        self.predict(t)
        if gate and self.mahalanobis(t, z, R) > self.params.gate(3):
            return False
        H = self.models[0].H
        updates = []
        for kf in self.models:
            y = z - kf.x[:3, 0]
            updates.append((z[:, None], H, y))
        self._update_models(updates, R)
        self._measured(t)
        return True

    def update_pixel(self, t: float, camera: Camera, uv, R_px=None, gate: bool = True) -> bool:
        """SCAAT update with one camera's 2-D observation ``uv`` (2,) px exposed at ``t`` s.

        An extended Kalman update: the measurement function is the camera's
        projection (with distortion), linearised at each model's predicted
        position with :func:`~vreelab.camera.project_points_jacobian`. ``t``
        is the time this pixel was exposed: the frame's exposure start plus the
        rolling shutter's delay of the marker's line (plus half the exposure).

        Parameters
        ----------
        t : float
            s.
        camera : Camera
            With extrinsics.
        uv : array_like of shape (2,)
            Distorted pixel coordinates of the marker's centroid.
        R_px : array_like of shape (2, 2), optional
            Covariance of ``uv``, px^2 (default ``pixel_noise_px`` on each axis).
        gate : bool

        Returns
        -------
        bool
            True if used; False if gated out, if the prediction lies behind
            the camera, or if the filter is lost (one view cannot restart it:
            initialise it from a triangulated point).
        """
        t = _check_time(t)
        if not isinstance(camera, Camera) or not camera.has_pose:
            raise ValueError("camera must be a Camera with extrinsics")
        uv = _check_vector(uv, 2, "uv")
        if self.t is None:
            raise ValueError("the filter is not initialised: call initialize(t, position) first")
        self.predict(t)
        if self.track_state == LOST:
            return False
        R = self._pixel_R if R_px is None else _check_covariance(R_px, 2, "R_px")
        xs, Ps = self._stack()
        if gate and self._pixel_distance(xs, Ps, camera, uv, R) > self.params.gate(2):
            return False
        # Each model's extended Kalman update (filterpy's Joseph form) and the IMM probabilities.
        xs, Ps, mu, ok = kernels.pixel_update(camera.K, camera.dist, camera.R, camera.t, xs, Ps,
                                              np.asarray(self.mu, float), uv, R)
        if not ok:
            return False
        self._set_models(xs, Ps, mu)
        self._measured(t)
        return True

    def _update_models(self, updates, R) -> None:
        """Kalman update of each model with its (z, H, innovation) and the IMM probability update."""
        log_likelihood = np.empty(len(self.models))
        for j, (kf, (z, H, y)) in enumerate(zip(self.models, updates, strict=True)):
            log_likelihood[j] = _log_gaussian(y, H @ kf.P @ H.T + R)
            kf.update(z, R=R, H=H)
        w = self.mu * np.exp(log_likelihood - log_likelihood.max())
        self.mu = w / w.sum()

    def _measured(self, t: float) -> None:
        self.t_measured = t
        self.last_measured_position = self.x[:3]


    # --------------------------------------------------------- batch
    def update_batch(self, times, measurements, output_times=None, covariances=None,
                     gate: bool = True) -> dict:
        """Filter a recording of the marker's triangulated positions (:meth:`update_position` per row).

        The first measurement initialises the filter (as does the first after
        the marker was lost).

        Parameters
        ----------
        times : array_like of shape (T,)
            Capture times of the frames, s, non-decreasing (the real timestamps).
        measurements : array_like of shape (T, 3)
            Triangulated positions, mm; a row of NaN where the marker was not seen.
        output_times : array_like of shape (M,), optional
            Where to report the estimate, s, sorted; default
            ``midframe_times(times)`` (the thesis' doubled rate).
        covariances : array_like of shape (T, 3, 3), optional
            Per-measurement covariance, mm^2.
        gate : bool
            Apply the chi-square gate.

        Returns
        -------
        dict
            ``t`` (M,) s; ``position`` (M, 3) mm; ``velocity`` (M, 3) mm/s;
            ``covariance`` (M, 3, 3) mm^2; ``flag`` (M,) str, the flag of the
            track state (:data:`vreelab.conventions.FLAGS`): ``"M"`` where a
            measurement was taken at that time, ``"P"`` where the value is a
            prediction, ``"L"`` where the marker is lost (position NaN; the wire
            protocol sends nothing); ``accepted`` (T,) bool, which measurements
            passed the gate.
        """
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise ValueError(f"times must be a 1-D array of finite times, got shape {times.shape}")
        if np.any(np.diff(times) < 0):
            raise ValueError("times must be non-decreasing")
        z = np.asarray(measurements, dtype=float)
        if z.shape != (len(times), 3):
            raise ValueError(f"measurements must have shape ({len(times)}, 3), got {z.shape}")
        seen = np.all(np.isfinite(z), axis=1)
        if np.any(~seen & np.any(np.isfinite(z), axis=1)):
            raise ValueError("measurements: a row must be all finite or all NaN")
        if covariances is not None:
            covariances = np.asarray(covariances, dtype=float)
            if covariances.shape != (len(times), 3, 3):
                raise ValueError(f"covariances must have shape ({len(times)}, 3, 3), got {covariances.shape}")
        if output_times is None:
            output_times = midframe_times(np.unique(times))

        def update(k):
            R = None if covariances is None else covariances[k]
            return lambda f: f.update_position(times[k], z[k], R, gate=gate)

        return self._run_selected(times, seen, update, output_times)

    def update_pixel_batch(self, times, cameras, camera_index, uv, output_times=None,
                           gate: bool = True) -> dict:
        """Filter the marker's 2-D observations, one camera at a time at its own time (SCAAT).

        :meth:`update_pixel` per observation. The filter must be initialised
        (:meth:`initialize`, e.g. from a triangulated point of the first
        frames); observations up to its time :attr:`t` are skipped.

        Parameters
        ----------
        times : array_like of shape (K,)
            Exposure time of each observation, s (frame exposure start plus the
            rolling shutter's line delay), non-decreasing.
        cameras : sequence of Camera, length C
        camera_index : array_like of int, shape (K,)
            Which camera made each observation.
        uv : array_like of shape (K, 2)
            Distorted pixel coordinates.
        output_times : array_like of shape (M,), optional
            Default: the filter's time, then the observation times after it.
        gate : bool

        Returns
        -------
        dict
            As :meth:`update_batch`, ``accepted`` (K,) per observation.
        """
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise ValueError(f"times must be a 1-D array of finite times, got shape {times.shape}")
        if np.any(np.diff(times) < 0):
            raise ValueError("times must be non-decreasing (sort the observations by time)")
        cameras = list(cameras)
        camera_index = np.asarray(camera_index)
        if camera_index.shape != times.shape or not np.issubdtype(camera_index.dtype, np.integer) \
                or np.any((camera_index < 0) | (camera_index >= len(cameras))):
            raise ValueError(f"camera_index must be {len(times)} integers in [0, {len(cameras)})")
        uv = np.asarray(uv, dtype=float)
        if uv.shape != (len(times), 2) or not np.all(np.isfinite(uv)):
            raise ValueError(f"uv must be finite pixels of shape ({len(times)}, 2), got {uv.shape}")
        if self.t is None:
            raise ValueError("the filter is not initialised: call initialize(t, position) first")
        keep = times > self.t
        if output_times is None:
            output_times = np.concatenate([[self.t], times[keep]])

        def update(k):
            return lambda f: f.update_pixel(times[k], cameras[camera_index[k]], uv[k], gate=gate)

        return self._run_selected(times, keep, update, output_times)

    def _run_selected(self, times, selected, update, output_times) -> dict:
        """:meth:`_run_events` over the samples ``selected`` (bool (N,)); ``accepted`` for all N."""
        events = [(times[k], update(k)) for k in np.flatnonzero(selected)]
        result = self._run_events(events, output_times)
        accepted = np.zeros(len(times), bool)
        accepted[selected] = result["accepted"]
        result["accepted"] = accepted
        return result

    def _run_events(self, events, output_times) -> dict:
        """Run ``events`` (sorted (time, update(filter) -> bool)) and sample the filter at ``output_times``.

        Causal: an output at time t sees every event at a time <= t.
        """
        output_times = np.asarray(output_times, dtype=float)
        if output_times.ndim != 1 or not np.all(np.isfinite(output_times)):
            raise ValueError("output_times must be a 1-D array of finite times")
        if np.any(np.diff(output_times) < 0):
            raise ValueError("output_times must be sorted")
        m = len(output_times)
        position = np.full((m, 3), np.nan)
        covariance = np.full((m, 3, 3), np.nan)
        velocity = np.full((m, 3), np.nan)
        flag = np.full(m, FLAGS[LOST])
        accepted = np.zeros(len(events), bool)
        k = 0
        for j, t_out in enumerate(output_times):
            while k < len(events) and events[k][0] <= t_out + _TIME_EPSILON_S:
                accepted[k] = events[k][1](self)
                k += 1
            if not self.initialized or t_out < self.t - _TIME_EPSILON_S:
                continue
            track_state = self.track_state_at(t_out)
            if track_state == LOST:
                continue
            x, P = self._propagated(t_out)
            position[j], covariance[j], velocity[j] = x[:3], P[:3, :3], x[3:]
            flag[j] = FLAGS[track_state]
        # Events after the last output still say whether they pass the gate.
        for rest in range(k, len(events)):
            accepted[rest] = events[rest][1](self)
        return {"t": output_times.copy(), "position": position, "covariance": covariance,
                "velocity": velocity, "flag": flag, "accepted": accepted}

    # ------------------------------------------------------------ save and restore
    def state(self) -> dict:
        """The filter's state as plain numbers (JSON-able); :meth:`from_state` restores it.

        Returns
        -------
        dict
            ``t``, ``t_measured`` (s or None), ``last_measured_position`` ((3,) mm or None),
            ``mu`` (2,), and per model of :data:`MODELS` its ``x`` (6,) and ``P`` (6, 6).
        """
        last = self.last_measured_position
        return {"t": self.t, "t_measured": self.t_measured,
                "last_measured_position": None if last is None else [float(v) for v in last],
                "mu": [float(v) for v in self.mu],
                "models": [{"x": [float(v) for v in kf.x[:, 0]], "P": np.asarray(kf.P, float).tolist()}
                           for kf in self.models]}

    def from_state(self, state: dict) -> MarkerFilter:
        """Continue from a state of :meth:`state`; returns self.

        The parameters stay this filter's own, so ``MarkerFilter(params).from_state(saved)``
        continues exactly where the saved filter stopped.
        """
        check_state(state, "MarkerFilter", ("t", "t_measured", "last_measured_position", "mu", "models"))
        if not isinstance(state["models"], list) or len(state["models"]) != len(self.models):
            raise ValueError(f"state: models: expected {len(self.models)} models ({', '.join(MODELS)})")
        for kf, model in zip(self.models, state["models"], strict=True):
            kf.x = np.array(model["x"], float)[:, None]
            kf.P = np.array(model["P"], float)
        self.mu = np.array(state["mu"], float)
        self.t = None if state["t"] is None else float(state["t"])
        self.t_measured = None if state["t_measured"] is None else float(state["t_measured"])
        last = state["last_measured_position"]
        self.last_measured_position = None if last is None else np.array(last, float)
        return self

# ------------------------------------------------------------------ batch
def midframe_times(frame_times, period_s: float | None = None) -> np.ndarray:
    """Output times at twice the frame rate: every frame time and predictions in between.

    The thesis' 60 Hz output (5.2.1, 6.3.1): one position per camera frame
    (flag "M") and one predicted half-way to the next (flag "P"). A gap of
    several frame periods (dropped frames, an occlusion) is filled at the same
    half-period spacing, so the output keeps its rate. A live loop, which
    does not know the next frame's time yet, predicts at ``t_k + period / 2``;
    offline the half-way point of the actual gap is used.

    Parameters
    ----------
    frame_times : array_like of shape (F,)
        Capture times, s, strictly increasing.
    period_s : float, optional
        Nominal frame period, s; default the median frame interval.

    Returns
    -------
    ndarray of shape (M,)
        Sorted output times, s, starting and ending with a frame time.
    """
    t = np.asarray(frame_times, dtype=float)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError(f"frame_times must be a 1-D array of finite times, got shape {t.shape}")
    if len(t) < 2:
        return t.copy()
    gaps = np.diff(t)
    if np.any(gaps <= 0):
        raise ValueError("frame_times must be strictly increasing")
    if period_s is None:
        period_s = float(np.median(gaps))
    elif not math.isfinite(period_s) or period_s <= 0:
        raise ValueError(f"period_s must be a positive duration, got {period_s!r}")
    out = [t[:1]]
    for t0, gap in zip(t[:-1], gaps, strict=True):
        n = max(1, round(gap / (0.5 * period_s)) - 1)
        out.append(t0 + gap * np.arange(1, n + 2) / (n + 1))
    return np.concatenate(out)
