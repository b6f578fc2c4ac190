"""Magnetometer calibration: hard and soft iron from raw samples (thesis 3.2.3, 5.1.2, Fig. 3.9, 5.15).

The thesis calibrates each tracker's magnetometer with MotionCal before every
session: the tracker is turned through every pose, the raw samples form a
point cloud on an ellipsoid (shifted by the hard iron, stretched by the soft
iron), and a fit maps it back to a sphere. Here: a least-squares fit of a
general quadric to the samples (algebraic distance, the data scaled for
conditioning), checked to be an ellipsoid, whose centre is the hard iron and
whose shape gives the soft-iron correction, in the design's convention

    m_cal = soft_iron @ (m_raw - hard_iron)

with ``soft_iron`` symmetric and scaled so that the calibrated field keeps the
ellipsoid's geometric-mean radius (``field_ut``). The quality figures follow
the ones MotionCal shows (defined below); the fit is refused, with a
reason, when the samples cannot determine it: too few, turned in one plane
only, too many gaps on the sphere, not an ellipsoid, or a field strength
outside what the Earth has (about 22 to 67 uT).

:func:`fit_magnetometer` works on an array; :class:`MagAccumulator` collects
(N, 3) blocks from any source (a file, the UDP ``Raw:`` stream) and fits them.
Files: :meth:`MagCalibration.to_json` / :func:`mag_calibration_from_json` (versioned,
validated) and :meth:`MagCalibration.c_header` for the firmware.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .._json import parse_json

MAG_CALIBRATION_VERSION = 1
#: Plausible strength of the Earth's field, uT (about 22 at the weakest, 67 at the strongest).
FIELD_RANGE_UT = (22.0, 67.0)
GAP_REGIONS = 100  # MotionCal divides the sphere into 100 regions


@dataclass(frozen=True)
class MagCalParameters:
    """Acceptance limits of the fit (vreelab's; MotionCal shows the same figures without a rule)."""

    min_samples: int = 100
    max_gap_percent: float = 25.0  # empty regions of the sphere
    min_thickness: float = 0.1  # smallest / largest spread of the cloud: below it, one plane
    max_fit_error_percent: float = 5.0
    field_range_ut: tuple = FIELD_RANGE_UT


@dataclass(frozen=True)
class MagCalibration:
    """A magnetometer calibration.

    Attributes
    ----------
    hard_iron : ndarray (3,), uT
    soft_iron : ndarray (3, 3), the correction: m_cal = soft_iron @ (m_raw - hard_iron)
    field_ut : float, the calibrated field strength
    quality : dict
        ``gaps_percent`` (regions of :data:`GAP_REGIONS` equal-area regions of the sphere
        without a sample), ``variance_percent`` (std of the calibrated magnitude over
        ``field_ut``), ``wobble_percent`` (distance of the mean of the per-region mean
        calibrated vectors from the origin over ``field_ut``: a lopsided cloud),
        ``fit_error_percent`` (RMS of the calibrated magnitude's deviation from ``field_ut``
        over ``field_ut``), ``samples``.
    """

    hard_iron: np.ndarray
    soft_iron: np.ndarray
    field_ut: float
    quality: dict = field(default_factory=dict)

    def __post_init__(self):
        hard = np.asarray(self.hard_iron, float)
        soft = np.asarray(self.soft_iron, float)
        if hard.shape != (3,) or not np.all(np.isfinite(hard)):
            raise ValueError(f"hard_iron: expected 3 finite numbers (uT), got {self.hard_iron!r}")
        if soft.shape != (3, 3) or not np.all(np.isfinite(soft)):
            raise ValueError("soft_iron: expected a finite 3 x 3 matrix")
        strength = self.field_ut
        if not (isinstance(strength, int | float) and math.isfinite(strength) and strength > 0):
            raise ValueError(f"field_ut: expected a finite positive number, got {self.field_ut!r}")
        object.__setattr__(self, "hard_iron", hard)
        object.__setattr__(self, "soft_iron", soft)

    def apply(self, m_raw) -> np.ndarray:
        """Calibrated samples (..., 3), uT, from raw samples (..., 3)."""
        return (np.asarray(m_raw, float) - self.hard_iron) @ self.soft_iron.T

    def to_dict(self) -> dict:
        """The calibration as plain JSON data (the file's content)."""
        return {"version": MAG_CALIBRATION_VERSION, "kind": "magnetometer", "units": "uT",
                "convention": "m_cal = soft_iron @ (m_raw - hard_iron)",
                "hard_iron": self.hard_iron.tolist(), "soft_iron": self.soft_iron.tolist(),
                "field_uT": float(self.field_ut), "quality": dict(self.quality)}

    def to_json(self) -> str:
        """The calibration file's text (:meth:`to_dict` as indented JSON); :func:`mag_calibration_from_json`
        reads it."""
        return json.dumps(self.to_dict(), indent=2)

    def c_header(self, guard: str = "VREELAB_MAG_CALIBRATION_H") -> str:
        """The calibration as a C header for the firmware (single-precision constants)."""
        def f(v):
            # A C float literal needs a '.' or an exponent before the suffix ("48f" is not C).
            text = f"{float(v):.9g}"
            return (text if any(c in text for c in ".en") else text + ".0") + "f"
        rows = ",\n    ".join("{" + ", ".join(f(v) for v in row) + "}" for row in self.soft_iron)
        return (f"/* Magnetometer calibration (vreelab magcal, version {MAG_CALIBRATION_VERSION}).\n"
                " * m_cal = MAG_SOFT_IRON * (m_raw - MAG_HARD_IRON), uT. */\n"
                f"#ifndef {guard}\n#define {guard}\n\n"
                f"static const float MAG_HARD_IRON[3] = {{{', '.join(f(v) for v in self.hard_iron)}}};\n"
                f"static const float MAG_SOFT_IRON[3][3] = {{\n    {rows}}};\n"
                f"static const float MAG_FIELD_UT = {f(self.field_ut)};\n\n#endif /* {guard} */\n")


#: Largest plausible hard-iron offset, uT (sensors' ranges are about +-1200 uT).
MAX_HARD_IRON_UT = 1000.0
#: Largest condition number of a plausible soft-iron matrix.
MAX_SOFT_IRON_CONDITION = 10.0


def _is_real(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _real_array(value, shape, source, key, what):
    """A list (of lists) of real JSON numbers of the given shape, as floats; else a ValueError."""
    def flat(v, depth):
        if depth == 0:
            if not _is_real(v):
                raise ValueError
            return [v]
        if not isinstance(v, list):
            raise ValueError
        return [x for item in v for x in flat(item, depth - 1)]
    try:
        values = np.array(flat(value, len(shape)), float)
    except (ValueError, OverflowError):
        raise ValueError(f"{source}: {key}: expected {what}") from None
    if values.size != int(np.prod(shape)) or not np.all(np.isfinite(values)):
        raise ValueError(f"{source}: {key}: expected {what}")
    values = values.reshape(shape)
    if shape == (3, 3) and not all(len(row) == 3 for row in value):
        raise ValueError(f"{source}: {key}: expected {what}")
    return values


def mag_calibration_from_json(text: str, source: str = "calibration") -> MagCalibration:
    """Parse and validate a calibration written by :meth:`MagCalibration.to_json`.

    Checks: ``version`` the integer :data:`MAG_CALIBRATION_VERSION`; ``kind``, if present,
    "magnetometer"; ``hard_iron`` 3 finite numbers of size below :data:`MAX_HARD_IRON_UT`;
    ``soft_iron`` a finite 3 x 3 matrix, symmetric (1e-6 relative), positive definite, condition
    number below :data:`MAX_SOFT_IRON_CONDITION`; ``field_uT`` a finite positive number;
    ``quality``, if present, an object.

    Raises
    ------
    ValueError
        Naming ``source`` and the field that is missing, of the wrong version or implausible.
    """
    data = parse_json(text, source, invalid="not JSON")
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object")
    version = data.get("version")
    if not (isinstance(version, int) and not isinstance(version, bool)
            and version == MAG_CALIBRATION_VERSION):
        raise ValueError(f"{source}: version: expected {MAG_CALIBRATION_VERSION}, got {version!r}")
    if "kind" in data and data["kind"] != "magnetometer":
        raise ValueError(f"{source}: kind: expected 'magnetometer', got {data['kind']!r}")
    for key in ("hard_iron", "soft_iron", "field_uT"):
        if key not in data:
            raise ValueError(f"{source}: {key}: missing")
    hard = _real_array(data["hard_iron"], (3,), source, "hard_iron", "3 finite numbers (uT)")
    if not np.linalg.norm(hard) < MAX_HARD_IRON_UT:
        raise ValueError(f"{source}: hard_iron: implausible offset of {np.linalg.norm(hard):.4g} uT "
                         f"(expected below {MAX_HARD_IRON_UT:g} uT)")
    soft = _real_array(data["soft_iron"], (3, 3), source, "soft_iron", "a finite 3 x 3 matrix")
    scale = np.abs(soft).max()
    if not (scale > 0 and np.abs(soft - soft.T).max() <= 1e-6 * scale):
        raise ValueError(f"{source}: soft_iron: expected a symmetric matrix")
    eigenvalues = np.linalg.eigvalsh(0.5 * (soft + soft.T))
    if not eigenvalues[0] > 0:
        raise ValueError(f"{source}: soft_iron: expected a positive definite matrix "
                         f"(smallest eigenvalue {eigenvalues[0]:.4g})")
    condition = eigenvalues[-1] / eigenvalues[0]
    if not condition < MAX_SOFT_IRON_CONDITION:
        raise ValueError(f"{source}: soft_iron: implausible condition number {condition:.4g} "
                         f"(expected below {MAX_SOFT_IRON_CONDITION:g})")
    strength = data["field_uT"]
    try:
        finite = _is_real(strength) and math.isfinite(float(strength))
    except OverflowError:
        finite = False
    if not (finite and strength > 0):
        raise ValueError(f"{source}: field_uT: expected a finite positive number, got {strength!r}")
    quality = data.get("quality", {})
    if not isinstance(quality, dict):
        raise ValueError(f"{source}: quality: expected a JSON object, got {type(quality).__name__}")
    return MagCalibration(hard, soft, float(strength), dict(quality))


@dataclass(frozen=True)
class MagFit:
    """The result of :func:`fit_magnetometer`: a calibration, or the reason it was refused.

    ``calibration`` is None when the fit itself failed; ``refused`` is None when accepted.
    ``quality`` holds the figures that could be computed.
    """

    calibration: MagCalibration | None
    refused: str | None
    quality: dict

    @property
    def accepted(self) -> bool:
        return self.refused is None


def _region_centres(n: int = GAP_REGIONS) -> np.ndarray:
    """n nearly equal-area regions of the unit sphere, as centres (n, 3) (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + math.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def sphere_coverage(directions) -> tuple[float, np.ndarray]:
    """Gaps and per-region occupancy of unit directions (N, 3).

    Returns
    -------
    gaps_percent : float, share of the :data:`GAP_REGIONS` regions without a direction
    region : ndarray (N,), the region of each direction
    """
    region = np.argmax(np.asarray(directions, float) @ _region_centres().T, axis=1)
    occupied = np.unique(region)
    return 100.0 * (1.0 - len(occupied) / GAP_REGIONS), region


def _quality(calibrated, strength) -> dict:
    magnitude = np.linalg.norm(calibrated, axis=1)
    gaps, region = sphere_coverage(calibrated / magnitude[:, None])
    means = np.array([calibrated[region == r].mean(axis=0) for r in np.unique(region)])
    return {"gaps_percent": float(gaps),
            "variance_percent": float(100.0 * magnitude.std() / strength),
            "wobble_percent": float(100.0 * np.linalg.norm(means.mean(axis=0)) / strength),
            "fit_error_percent": float(100.0 * np.sqrt(np.mean((magnitude - strength) ** 2)) / strength),
            "samples": len(calibrated)}


def fit_magnetometer(samples, params: MagCalParameters | None = None) -> MagFit:
    """Fit hard and soft iron to raw magnetometer samples.

    Parameters
    ----------
    samples : array_like of shape (N, 3), uT, raw; rows with non-finite values are left out
    params : MagCalParameters, optional
        Default: the defaults of :class:`MagCalParameters`.

    Returns
    -------
    MagFit
    """
    params = MagCalParameters() if params is None else params
    m = np.asarray(samples, float)
    if m.ndim != 2 or m.shape[1] != 3:
        raise ValueError(f"samples: expected shape (N, 3), got {m.shape}")
    m = m[np.all(np.isfinite(m), axis=1)]
    if len(m) < params.min_samples:
        return MagFit(None, f"too few samples: {len(m)} finite (at least {params.min_samples})",
                      {"samples": len(m)})
    centre0 = m.mean(axis=0)
    try:
        spread = np.linalg.svd(m - centre0, compute_uv=False)
    except np.linalg.LinAlgError:
        spread = np.full(3, np.nan)
    if not np.all(np.isfinite(spread)):
        return MagFit(None, "samples out of range: their spread is not finite", {"samples": len(m)})
    if not spread[0] > 1e-9 * max(1.0, float(np.abs(centre0).max())):
        return MagFit(None, "samples do not vary: the field is constant (a stuck or missing sensor?)",
                      {"samples": len(m)})
    thickness = float(spread[-1] / spread[0])
    if thickness < params.min_thickness:
        return MagFit(None, f"coverage too poor: the samples lie in one plane (thickness {thickness:.3f}, "
                            f"at least {params.min_thickness}); turn the tracker through all poses",
                      {"samples": len(m), "thickness": thickness})
    scale = float(np.sqrt(np.mean(np.sum((m - centre0) ** 2, axis=1))))
    x, y, z = ((m - centre0) / scale).T
    design = np.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z,
                       np.ones_like(x)], axis=1)
    v = np.linalg.svd(design, full_matrices=False)[2][-1]
    A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    g = v[6:9]
    try:
        centre = -np.linalg.solve(A, g)
    except np.linalg.LinAlgError:
        return MagFit(None, "not an ellipsoid: the fitted quadric is singular", {"samples": len(m)})
    k = centre @ A @ centre - v[9]
    M = A / k
    eigenvalues, eigenvectors = np.linalg.eigh(M)
    if not np.all(eigenvalues > 0):
        return MagFit(None, "not an ellipsoid: the fitted quadric is not closed (coverage too poor?)",
                      {"samples": len(m)})
    # Back to uT: x_scaled = (m - centre0) / scale.
    hard = centre0 + scale * centre
    radii = scale / np.sqrt(eigenvalues)
    strength = float(np.prod(radii) ** (1.0 / 3.0))
    soft = eigenvectors @ np.diag(strength / radii) @ eigenvectors.T
    calibration = MagCalibration(hard, soft, strength)
    quality = _quality(calibration.apply(m), strength)
    quality["thickness"] = thickness
    calibration = MagCalibration(hard, soft, strength, quality)
    low, high = params.field_range_ut
    refused = None
    if not low <= strength <= high:
        refused = f"implausible field strength {strength:.1f} uT (expected {low:g} to {high:g} uT)"
    elif quality["gaps_percent"] > params.max_gap_percent:
        refused = (f"coverage too poor: {quality['gaps_percent']:.0f} % of the sphere without samples "
                   f"(at most {params.max_gap_percent:g} %)")
    elif quality["fit_error_percent"] > params.max_fit_error_percent:
        refused = (f"fit error {quality['fit_error_percent']:.1f} % (at most "
                   f"{params.max_fit_error_percent:g} %): a disturbance during the recording?")
    return MagFit(calibration, refused, quality)


class MagAccumulator:
    """Collects raw magnetometer samples from any source and fits them on demand.

    Parameters
    ----------
    max_samples : int, the newest samples kept
    params : MagCalParameters, optional
        Default: the defaults of :class:`MagCalParameters`.
    """

    def __init__(self, max_samples: int = 20000, params: MagCalParameters | None = None):
        if max_samples < 1:
            raise ValueError(f"max_samples: expected at least 1, got {max_samples}")
        self.max_samples = int(max_samples)
        self.params = MagCalParameters() if params is None else params
        self._buffer = np.empty((self.max_samples, 3))
        self._count = 0  # samples held
        self._next = 0
        self.dropped = 0  # non-finite samples left out

    def add(self, samples) -> None:
        """Add raw samples, shape (3,) or (N, 3), uT."""
        m = np.atleast_2d(np.asarray(samples, float))
        if m.ndim != 2 or m.shape[1] != 3:
            raise ValueError(f"samples: expected shape (N, 3), got {np.shape(samples)}")
        finite = np.all(np.isfinite(m), axis=1)
        self.dropped += int(np.sum(~finite))
        for row in m[finite][-self.max_samples:]:
            self._buffer[self._next] = row
            self._next = (self._next + 1) % self.max_samples
            self._count = min(self._count + 1, self.max_samples)

    @property
    def samples(self) -> np.ndarray:
        """The samples held (n, 3), oldest first."""
        if self._count < self.max_samples:
            return self._buffer[:self._count].copy()
        return np.roll(self._buffer, -self._next, axis=0)

    def fit(self) -> MagFit:
        return fit_magnetometer(self.samples, self.params)
