"""The predicted noise of a plan: per station and element, and of the merged cloud per element.

One station's points on an element scatter about the surface along the beam with the scanner's
ranging noise σ_r (:meth:`~troughscan.scanner.instrument.ErrorModel.noise_sigma`, the kernel's own
formula, with the part's material: reflectance, noise factor, quality); seen along the element's
normal that is σ_r·cos θ (θ the incidence). Each angle encoder's noise σ_a moves the point by
R·σ_a across the beam, R·σ_a·sin θ of it along the normal; within a material's specular half-angle
the artefacts add their σ and bias (a bias falling linearly to 0 at the half-angle, counted as
spread). So a station's normal spread is

    σ_n² = (σ_r cos θ)² + (R σ_a sin θ)² [+ σ_spec² + (b·(1 − θ/θ_spec))² within θ_spec].

The merged cloud's points on an element come from every station that sees it, n_s of them from
station s (:mod:`.visibility`), so their spread about the surface is the point-weighted RMS

    σ_merged² = Σ n_s σ_s² / Σ n_s,

(what a deviation map of the element shows), and the element's mean position is known to
σ_mean = (Σ n_s / σ_s²)^(−1/2). Mixed pixels and multipath are edge and corner effects the
registration and inspection trim; they are not in this prediction. Metres and radians.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.parts import Part
from ..scanner.instrument import Scanner


def ranging_sigma(scanner: Scanner, part, incidence, range_m) -> np.ndarray:
    """Ranging noise 1σ (m) along the beam of returns on ``part`` at ``incidence`` (rad) and
    ``range_m`` (m): :meth:`ErrorModel.noise_sigma` with the part's material and the scanner's quality.

    The model is a power law in the received signal ρ·cos θ / R², so it is tabulated once per
    material through ``noise_sigma`` itself on a log grid of the signal and interpolated in log–log
    (exact for a power law, to float rounding) instead of being called once per return."""
    part = np.asarray(part)
    incidence, range_m = np.broadcast_arrays(np.asarray(incidence, float), np.asarray(range_m, float))
    out = np.zeros(incidence.shape)
    if not scanner.errors.range_noise or not incidence.size:
        return out
    part = np.broadcast_to(part, incidence.shape)
    q = int(scanner.quality)
    for p in np.unique(part):
        m = scanner.materials[Part(int(p))]
        sel = part == p
        if m.reflectance <= 0:
            continue
        log_s = np.log(m.reflectance * np.maximum(np.cos(incidence[sel]), 1e-3) / range_m[sel] ** 2)
        grid = np.linspace(log_s.min() - 1e-9, log_s.max() + 1e-9, 65)
        table = [
            scanner.errors.noise_sigma(m.reflectance, 0.0, math.sqrt(m.reflectance / math.exp(g)), q, m.noise_factor)
            for g in grid
        ]
        out[sel] = np.exp(np.interp(log_s, grid, np.log(table)))
    return out


def normal_sigma(scanner: Scanner, part, incidence, range_m) -> np.ndarray:
    """Spread (1σ, m) of one station's points along the element normal (see the module notes)."""
    incidence = np.asarray(incidence, dtype=np.float64)
    range_m = np.asarray(range_m, dtype=np.float64)
    var = (ranging_sigma(scanner, part, incidence, range_m) * np.cos(incidence)) ** 2
    sa = math.radians(scanner.errors.angular_sigma_deg)
    var = var + (range_m * sa * np.sin(incidence)) ** 2
    if scanner.errors.specular:
        part = np.broadcast_to(np.asarray(part), incidence.shape)
        for p in np.unique(part):
            sp = scanner.materials[Part(int(p))].specular
            if sp is None:
                continue
            half = math.radians(sp.half_angle_deg)
            sel = (part == p) & (incidence < half)
            var[sel] += sp.sigma**2 + (sp.bias * (1.0 - incidence[sel] / half)) ** 2
    return np.sqrt(var)


def merged_sigma(points: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merged-cloud noise per element from ``points`` and ``sigma`` ((S, E): expected points and
    normal σ (m) of each of S stations on each element; 0 points where a station does not see it).

    Returns
    -------
    sigma_merged, sigma_mean : (E,) float64
        Spread of the merged points about the surface and σ of the element's mean (m); NaN where no
        station sees the element.
    """
    n = np.asarray(points, dtype=np.float64)
    s2 = np.asarray(sigma, dtype=np.float64) ** 2
    total = n.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.sqrt((n * s2).sum(axis=0) / total)
        info = np.where(n > 0, n / np.where(s2 > 0, s2, np.inf), 0.0).sum(axis=0)
        mean = 1.0 / np.sqrt(info)
    seen = total > 0
    return np.where(seen, spread, np.nan), np.where(seen, mean, np.nan)
