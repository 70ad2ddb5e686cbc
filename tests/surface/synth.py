"""Synthetic clouds of a trough's rear face with a planted normal deviation (the tests' truth).

Points are drawn uniformly over the aperture at ``density`` points/m² with noise ``sigma`` along the
design normal. The information per unit area of a cloud is ``density / sigma²``: the paper's
cloud (~9 M points over 5.77 × 12 m², ~1.3e5/m², σ ≈ 3 mm) is matched at a tenth of the points by
``PAPER_DENSITY / 10`` with ``3 mm / √10``, which keeps the tests fast while their σ's are those of the
paper's data.
"""

from __future__ import annotations

import numpy as np

from troughscan.collector import Collector

PAPER_DENSITY = 9.0e6 / (5.77 * 12.0)
PAPER_SIGMA = 0.003
#: A short module (two bays) for fast tests: same aperture and focal length as the prototype.
SHORT = Collector(length=4.0, rib_z=(-2.0, 0.0, 2.0))


def rear_cloud(
    collector,
    field,
    *,
    seed,
    density=PAPER_DENSITY / 10,
    sigma=PAPER_SIGMA / 10**0.5,
    outliers=0.005,
    ribs=True,
):
    """``(points, truth)``: the rear-face cloud of the surface ``P + d·n`` (``field(Y, Z) -> (d,
    d_y, d_z)``, m) with Gaussian noise ``sigma`` along n, a fraction ``outliers`` of multipath
    outliers (+5…+20 mm along n), and, with ``ribs``, points on each rib's faces (within 0.15 m
    behind the shell, 2 % of the points, in the rib's z slab)."""
    rng = np.random.default_rng(seed)
    W, L, t = collector.aperture, collector.length, collector.rear_offset
    n = int(density * W * L)
    y = rng.uniform(-W / 2, W / 2, n)
    z = rng.uniform(-L / 2, L / 2, n)
    d = field(y, z)[0]
    h = d - t + sigma * rng.standard_normal(n)
    out = rng.random(n) < outliers
    h[out] += rng.uniform(0.005, 0.02, out.sum())
    pts = [_at(collector, y, z, h)]
    if ribs:
        planes = collector.rib_planes
        m = int(0.02 * n)
        k = rng.integers(0, planes.shape[0], m)
        yr = rng.uniform(-W / 2, W / 2, m)
        zr = planes[k, rng.integers(0, 2, m)]
        hr = field(yr, zr)[0] - t - rng.uniform(0.0, 0.15, m)
        pts.append(_at(collector, yr, zr, hr))
    return np.concatenate(pts), field


def _at(collector, y, z, h):
    f = collector.focal_length
    nrm = collector.surface_normal(y)
    return np.column_stack([y * y / (4 * f), y, z]) + h[:, None] * nrm


# ---------------------------------------------------------------------- planted fields (d, d_y, d_z)
def waviness(amplitude, wavelength_y, wavelength_z=None, phase=0.3):
    """``a·sin(2πy/λy + φ)·cos(2πz/λz)`` (λz None: constant along z)."""
    ky = 2 * np.pi / wavelength_y
    kz = 0.0 if wavelength_z is None else 2 * np.pi / wavelength_z

    def fn(Y, Z):
        sy, cy = np.sin(ky * Y + phase), np.cos(ky * Y + phase)
        cz, sz = np.cos(kz * Z), np.sin(kz * Z)
        return amplitude * sy * cz, amplitude * ky * cy * cz, -amplitude * kz * sy * sz

    return fn


def dent(depth, y0, z0, radius):
    """A Gaussian dent ``−depth·exp(−r²/(2 radius²))`` (toward the rear, negative d)."""

    def fixed(Y, Z):
        g = -depth * np.exp(-((Y - y0) ** 2 + (Z - z0) ** 2) / (2 * radius**2))
        return g, -g * (Y - y0) / radius**2, -g * (Z - z0) / radius**2

    return fixed


def focal_change(collector, df_of_z):
    """The normal deviation of the parabola of focal length ``f + df(z)`` from the design's, to
    first order: ``d = −y²/(4f²)·df·cos φ`` (the design normal's x component times the x change)."""
    f = collector.focal_length

    def fn(Y, Z):
        df, ddf = df_of_z(Z)
        c = 1 / np.sqrt(1 + (Y / (2 * f)) ** 2)
        d = -(Y**2) / (4 * f * f) * df * c
        # ∂/∂y of y²·c: 2y c + y² c', c' = −(y/(4f²)) c³
        dy = -(df / (4 * f * f)) * (2 * Y * c - Y**2 * (Y / (4 * f * f)) * c**3)
        dz = -(Y**2) / (4 * f * f) * ddf * c
        return d, dy, dz

    return fn


def twist(rate):
    """A twist: each section turned by ``rate·z`` (rad) about the vertex line; d is the normal
    component of the small rotation's displacement ``rate·z·(−y, x)`` (first order)."""

    def fn(Y, Z, f=1.71):
        w = -Y / (2 * f)
        s = np.sqrt(1 + w * w)
        x = Y * Y / (4 * f)
        # displacement (−θ y, θ x) with θ = rate·z, normal n = (1, w)/s
        u = (-Y + x * w) / s
        d = rate * Z * u
        # ∂u/∂y analytically: u = (−y − y³/(8f²)) / s
        g = -Y - Y**3 / (8 * f * f)
        gp = -1 - 3 * Y**2 / (8 * f * f)
        sp = (Y / (4 * f * f)) / s
        uy = (gp * s - g * sp) / s**2
        return d, rate * Z * uy, rate * u

    return fn


def total(*fields):
    def fn(Y, Z):
        parts = [f(Y, Z) for f in fields]
        return tuple(sum(p[k] for p in parts) for k in range(3))

    return fn
