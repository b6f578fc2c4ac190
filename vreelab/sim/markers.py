"""The active IR marker as a camera sees it (thesis 4.3.2 "Active Infrared Markers", 5.1.2).

A 940 nm LED inside a diffusing sphere of about 15 mm glows almost uniformly,
so its image is a disc of the sphere's apparent size, blurred by the lens and
sensor (a Gaussian point-spread function) and clipped at the sensor's
saturation in the centre.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erfc


def spot_profile(rho, radius_px, psf_sigma_px, level_dn):
    """Grey level above the background at distance ``rho`` from the spot's centre.

    A uniform disc of radius ``radius_px`` and level ``level_dn`` convolved with
    a Gaussian of ``psf_sigma_px`` (the edge approximation, close for
    ``radius_px`` of a few sigma; the level is before clipping at saturation).

    Parameters
    ----------
    rho : array_like
        Distance from the spot centre, px.
    radius_px, psf_sigma_px, level_dn : float

    Returns
    -------
    ndarray, like ``rho``, grey levels (DN).
    """
    rho = np.asarray(rho, dtype=float)
    return level_dn * 0.5 * erfc((rho - radius_px) / (np.sqrt(2.0) * psf_sigma_px))


def apparent_radius_px(focal_px, sphere_radius_mm, distance_mm):
    """Image radius of a sphere at ``distance_mm`` from the camera centre, px.

    The sphere subtends a half angle asin(r / d); near the optical axis its
    image radius is ``f * tan(asin(r / d))``.
    """
    ratio = np.clip(np.asarray(sphere_radius_mm, float) / np.asarray(distance_mm, float), 0, 0.999)
    return focal_px * ratio / np.sqrt(1.0 - ratio**2)
