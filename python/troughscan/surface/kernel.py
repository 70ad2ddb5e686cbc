"""The prior of the deviation field: a sum of anisotropic Matérn-5/2 terms in its reduced-rank
(Hilbert-space) form on a rectangle of the ``(y, z)`` plane, plus a low-order polynomial trend.

Kernel
------
``k(Δy, Δz) = Σ_t σ_t² · M52(r_t)``, ``r_t = √((Δy/ℓ_{t,y})² + (Δz/ℓ_{t,z})²)``,
``M52(r) = (1 + √5 r + 5r²/3) e^{−√5 r}``. Two terms by default: the *panel* scale (the panels'
shape between ribs and edges, ℓ ~ 1 m) and the *structure* scale (dents, rib imprints, local
waviness, ℓ ~ 0.3–0.5 m). The 2-D spectral density of one term is

    S_t(ω) = σ_t² ℓ_y ℓ_z · 10π·5^{5/2} · (5 + ℓ_y²ω_y² + ℓ_z²ω_z²)^{−7/2}

(it integrates to σ_t² over ω/(2π)).

Reduced-rank form (Solin & Särkkä 2020, Stat. Comput. 30; Riutort-Mayol et al. 2023, Stat.
Comput. 33)
------------------------------------------------------------------------------------------------
On an interval of half-width ``S`` about its centre ``c`` the basis is the Laplacian's Dirichlet
eigenfunctions on the *extended* half-width ``L = c_b·S`` (``c_b`` the boundary factor):
``φ_j(x) = L^{−1/2} sin(πj(x − c + L)/(2L))``, ``√λ_j = πj/(2L)``, ``j = 1…m``. On the rectangle
the basis is the products ``φ_j(y)·ψ_k(z)`` and the weight of each has prior variance
``Σ_t S_t(√λ_j, √λ_k)``: the GP's covariance is approximated by ``Φ diag(S) Φᵀ``.

Basis size rule (Riutort-Mayol et al. 2023, §4.3, Matérn-5/2): ``c_b ≥ 3.86·ℓ/S`` (and ≥ 1.2), and
``m ≥ 2.65·c_b/(ℓ/S)`` functions represent a lengthscale ``ℓ`` with a small error. Here ``c_b``
is fixed (default 1.3, as small as the rule allows, which keeps ``m`` small), so per axis the
representable lengthscales are ``[2.65·c_b·S/m, c_b·S/3.86]``; ``m`` is chosen from the smallest
lengthscale asked for (``min_lengthscale``). Lengthscales outside that range are refused
(:class:`InputError`) rather than silently misrepresented, and the marginal-likelihood search is
bounded to it.

Trend
-----
What the bounded lengthscales cannot carry (the module's offset and tilt, a change of focal length,
a twist, their linear change along z) is the trend ``Σ β_pq ŷ^p ẑ^q``, ``p ≤ 2``, ``q ≤ 1``
(``ŷ = (y − c_y)/S_y``, ``ẑ = (z − c_z)/S_z``), the same separable structure (polynomials
appended to each axis' basis), with a broad Gaussian prior (σ = :data:`TREND_SIGMA` m per term):
part of the one model, so the marginal likelihood and the posterior include it exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["BOUNDARY_FACTOR", "Axis", "Basis", "Kernel", "MaternTerm"]

#: Default boundary factor c_b of the extended domain (see the module docstring).
BOUNDARY_FACTOR = 1.3
#: Riutort-Mayol et al. (2023) constants for Matérn-5/2: m ≥ M_RULE·c/(ℓ/S), c ≥ C_RULE·ℓ/S.
M_RULE = 2.65
C_RULE = 3.86
#: Prior σ of each polynomial trend coefficient (m): broad against any trough's deviation.
TREND_SIGMA = 0.05
#: Polynomial degrees of the trend along y and z.
TREND_DEGREE_Y = 2
TREND_DEGREE_Z = 1
_C52 = 10.0 * math.pi * 5.0**2.5


@dataclass(frozen=True)
class Axis:
    """One axis of the basis: data centre ``centre`` and half-width ``half`` (m), boundary factor
    ``factor``, ``m`` sine functions, polynomial trend of ``degree``."""

    centre: float
    half: float
    factor: float
    m: int
    degree: int

    @property
    def extent(self) -> float:
        """Half-width L of the extended domain (m)."""
        return self.factor * self.half

    @property
    def frequencies(self) -> np.ndarray:
        """``√λ_j`` (rad/m), ``j = 1…m``."""
        return math.pi * np.arange(1, self.m + 1) / (2.0 * self.extent)

    @property
    def size(self) -> int:
        """Columns of :meth:`evaluate`: the polynomials first, then the sines."""
        return self.degree + 1 + self.m

    @property
    def lengthscale_range(self) -> tuple[float, float]:
        """Lengthscales (m) this axis represents by the basis size rule."""
        return M_RULE * self.factor * self.half / self.m, self.factor * self.half / C_RULE

    def evaluate(self, x, derivative: int = 0) -> np.ndarray:
        """``(len(x), size)`` values (or first derivatives, 1/m per unit) of the axis' functions."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        u = (x - self.centre) / self.half
        L = self.extent
        w = self.frequencies
        arg = np.outer(x - self.centre + L, w)
        if derivative == 0:
            poly = np.stack([u**p for p in range(self.degree + 1)], axis=1)
            sines = np.sin(arg) / math.sqrt(L)
        elif derivative == 1:
            poly = np.stack([p * u ** max(p - 1, 0) / self.half for p in range(self.degree + 1)], axis=1)
            sines = np.cos(arg) * w / math.sqrt(L)
        else:
            raise InputError("derivative", f"expected 0 or 1, got {derivative!r}")
        return np.ascontiguousarray(np.concatenate([poly, sines], axis=1))

    def to_dict(self) -> dict:
        return {"centre": self.centre, "half": self.half, "factor": self.factor, "m": self.m, "degree": self.degree}


@dataclass(frozen=True)
class Basis:
    """The separable basis on the rectangle: ``y`` and ``z`` axes; the model's functions are the
    products of the two axes' functions selected by :attr:`selection` (polynomial × polynomial —
    the trend — and sine × sine — the GP), indexed ``α·b + β`` in the full tensor product."""

    y: Axis
    z: Axis

    @classmethod
    def for_rectangle(cls, y_range, z_range, min_lengthscale, factor: float = BOUNDARY_FACTOR) -> Basis:
        """The basis for data in ``y_range × z_range`` (m) representing lengthscales down to
        ``min_lengthscale`` (m; one number or ``(ℓ_y, ℓ_z)``) by the size rule."""
        ly, lz = np.broadcast_to(np.asarray(min_lengthscale, dtype=np.float64), (2,))
        if not (np.isfinite([ly, lz]).all() and ly > 0 and lz > 0):
            raise InputError("min_lengthscale", f"must be positive, got {min_lengthscale!r}")
        if not (math.isfinite(factor) and factor >= 1.2):
            raise InputError("boundary_factor", f"must be ≥ 1.2 (Riutort-Mayol et al. 2023), got {factor!r}")
        axes = []
        for (lo, hi), ell, deg, name in ((y_range, ly, TREND_DEGREE_Y, "y"), (z_range, lz, TREND_DEGREE_Z, "z")):
            half = 0.5 * (hi - lo)
            if ell > factor * half / C_RULE:
                raise InputError(
                    "min_lengthscale",
                    f"{ell} m along {name} is beyond the basis' largest representable lengthscale "
                    f"{factor * half / C_RULE:.3g} m (boundary factor {factor}, half-width {half} m)",
                )
            m = int(math.ceil(M_RULE * factor * half / ell))
            axes.append(Axis(0.5 * (lo + hi), half, float(factor), m, deg))
        return cls(*axes)

    @property
    def shape(self) -> tuple[int, int]:
        """``(a, b)``: columns of each axis."""
        return self.y.size, self.z.size

    @property
    def selection(self) -> np.ndarray:
        """Indices (into the ``a·b`` tensor product) of the model's functions: trend first."""
        a, b = self.shape
        py, pz = self.y.degree + 1, self.z.degree + 1
        idx = np.arange(a * b).reshape(a, b)
        return np.concatenate([idx[:py, :pz].ravel(), idx[py:, pz:].ravel()])

    @property
    def n_trend(self) -> int:
        return (self.y.degree + 1) * (self.z.degree + 1)

    @property
    def size(self) -> int:
        """Number of model functions M."""
        return self.n_trend + self.y.m * self.z.m

    @property
    def lengthscale_bounds(self) -> np.ndarray:
        """``[[ℓ_y min, ℓ_y max], [ℓ_z min, ℓ_z max]]`` (m) the basis represents."""
        return np.array([self.y.lengthscale_range, self.z.lengthscale_range])

    def features(self, y, z, dy: int = 0, dz: int = 0) -> np.ndarray:
        """``(N, M)`` model functions (or their derivatives) at points ``(y, z)`` (m)."""
        Fy = self.y.evaluate(y, dy)
        Fz = self.z.evaluate(z, dz)
        if Fy.shape[0] != Fz.shape[0]:
            raise InputError("y, z", f"{Fy.shape[0]} y and {Fz.shape[0]} z values")
        a, b = self.shape
        sel = self.selection
        return np.ascontiguousarray(Fy[:, sel // b] * Fz[:, sel % b])

    def embed(self, rows: np.ndarray) -> np.ndarray:
        """``rows`` over the model functions (last axis M) as rows over the full tensor product
        (last axis a·b, zeros elsewhere)."""
        rows = np.asarray(rows, dtype=np.float64)
        a, b = self.shape
        out = np.zeros(rows.shape[:-1] + (a * b,))
        out[..., self.selection] = rows
        return out

    def to_dict(self) -> dict:
        return {"y": self.y.to_dict(), "z": self.z.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> Basis:
        return cls(Axis(**d["y"]), Axis(**d["z"]))


@dataclass(frozen=True)
class MaternTerm:
    """One Matérn-5/2 term: ``sigma`` (m), lengthscales ``ly``, ``lz`` (m), a ``name``."""

    sigma: float
    ly: float
    lz: float
    name: str = ""

    def spectral(self, wy: np.ndarray, wz: np.ndarray) -> np.ndarray:
        """``S(ω_y, ω_z)`` (m² · m²) on the broadcast frequencies (rad/m)."""
        u = 5.0 + (self.ly * wy) ** 2 + (self.lz * wz) ** 2
        return self.sigma**2 * self.ly * self.lz * _C52 * u**-3.5

    def log_gradient(self, wy, wz) -> np.ndarray:
        """``∂S/∂(log σ, log ℓ_y, log ℓ_z)``: ``(3,) + broadcast`` array."""
        s = self.spectral(wy, wz)
        u = 5.0 + (self.ly * wy) ** 2 + (self.lz * wz) ** 2
        return np.stack([2.0 * s, s * (1 - 7 * (self.ly * wy) ** 2 / u), s * (1 - 7 * (self.lz * wz) ** 2 / u)])

    def to_dict(self) -> dict:
        return {"name": self.name, "sigma_m": self.sigma, "lengthscale_y_m": self.ly, "lengthscale_z_m": self.lz}


@dataclass(frozen=True)
class Kernel:
    """A sum of :class:`MaternTerm` (see the module docstring)."""

    terms: tuple

    def __post_init__(self):
        if not self.terms:
            raise InputError("kernel", "needs at least one Matérn term")
        for t in self.terms:
            if not isinstance(t, MaternTerm):
                raise InputError("kernel", f"terms must be MaternTerm, got {type(t).__name__}")
            if not all(math.isfinite(v) and v > 0 for v in (t.sigma, t.ly, t.lz)):
                raise InputError("kernel", f"σ and lengthscales must be positive, got {t}")

    @property
    def theta(self) -> np.ndarray:
        """Log parameters ``(log σ, log ℓ_y, log ℓ_z)`` per term, flattened."""
        return np.log([[t.sigma, t.ly, t.lz] for t in self.terms]).ravel()

    def with_theta(self, theta) -> Kernel:
        th = np.exp(np.asarray(theta, dtype=np.float64).reshape(-1, 3))
        return Kernel(tuple(MaternTerm(*map(float, v), t.name) for v, t in zip(th, self.terms, strict=True)))

    def check(self, basis: Basis) -> None:
        """Refuse lengthscales the basis cannot represent (see the module docstring)."""
        bounds = basis.lengthscale_bounds
        for t in self.terms:
            for k, (ell, axis) in enumerate(((t.ly, "y"), (t.lz, "z"))):
                lo, hi = bounds[k]
                if not lo * (1 - 1e-9) <= ell <= hi * (1 + 1e-9):
                    raise InputError(
                        "kernel",
                        f"term {t.name or '?'}: lengthscale {ell:.4g} m along {axis} is outside what the basis "
                        f"represents, [{lo:.4g}, {hi:.4g}] m (lower min_lengthscale or raise the boundary factor)",
                    )

    def prior_variances(self, basis: Basis) -> np.ndarray:
        """Prior variance of each model function's weight (M,): the trend's, then ``Σ_t S_t``."""
        wy, wz = np.meshgrid(basis.y.frequencies, basis.z.frequencies, indexing="ij")
        s = sum(t.spectral(wy, wz) for t in self.terms).ravel()
        return np.concatenate([np.full(basis.n_trend, TREND_SIGMA**2), s])

    def prior_gradient(self, basis: Basis) -> np.ndarray:
        """``∂(prior variances)/∂theta``: ``(len(theta), M)`` (zero on the trend)."""
        wy, wz = np.meshgrid(basis.y.frequencies, basis.z.frequencies, indexing="ij")
        rows = []
        for t in self.terms:
            g = t.log_gradient(wy, wz).reshape(3, -1)
            rows.append(np.concatenate([np.zeros((3, basis.n_trend)), g], axis=1))
        return np.concatenate(rows, axis=0)

    def to_dict(self) -> dict:
        return {"family": "sum of anisotropic Matérn-5/2", "terms": [t.to_dict() for t in self.terms]}

    @classmethod
    def from_dict(cls, d: dict) -> Kernel:
        return cls(
            tuple(
                MaternTerm(float(t["sigma_m"]), float(t["lengthscale_y_m"]), float(t["lengthscale_z_m"]), t["name"])
                for t in d["terms"]
            )
        )
