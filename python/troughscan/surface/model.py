"""``SurfaceModel``: the fitted normal-deviation field d(y, z) of the reflector with its posterior,
and what users quote from it — deviation and slope-deviation maps with σ, posterior samples, the
grids the ray tracer consumes, the focal length of each strip from the surface itself, SDx/SDy
statistics per module and bay — and its file.

The posterior over the basis weights β (:mod:`.kernel`, :mod:`.fit`) is Gaussian, ``N(μ, A⁻¹)``
with ``A⁻¹ = L⁻ᵀL⁻¹`` (``L⁻¹`` the inverse Cholesky factor, kept): so every linear functional of
the field — d, ∂d/∂y, ∂d/∂z at any point — has mean ``φᵀμ`` and variance ``‖L⁻¹φ‖²`` exactly
(derivatives of the basis functions, never grid differences), and a posterior sample is
``μ + L⁻ᵀε`` with ε standard normal from ``numpy.random.default_rng([seed, k])`` for sample k.

Frames and units: collector frame, metres; ``y`` the design foot-point (aperture) coordinate,
``z`` along the collector; d along the design normal (> 0 toward the focus) on the reflective face.
Slope deviations: transverse ``SDx = cos φ(y)·∂d/∂y`` (``tan φ = y/(2f)``), axial ``SDy = ∂d/∂z``,
in mrad in every public result (to first order in d/f, as :class:`DeviationGrid` states).
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _core
from .._validate import positive
from ..errors import FileFormatError, InputError
from .grid import DeviationGrid
from .kernel import Basis, Kernel

__all__ = ["FocalLengths", "SlopeDeviation", "SurfaceModel"]

#: The format :meth:`SurfaceModel.save` writes: /2 stores the factor's packed lower triangle.
FORMAT = "troughscan-surface-model/2"
#: The formats :meth:`SurfaceModel.load` reads (/1: the factor whole, deflated).
_READ_FORMATS = ("troughscan-surface-model/1", FORMAT)
#: Points per block when a functional is evaluated at scattered points (memory: block × M × 8 B).
_BLOCK = 4096
#: Spacing (m) of the profile on which the reflected rays of a strip are traced.
PROFILE_SPACING = 0.01
#: The coverage note every output carries (DOMAIN.md).
COVERAGE_NOTE = (
    "with ~3 mm point noise, slopes are resolved to sub-mrad only over ≳ 0.2–0.3 m: the maps are the "
    "field smoothed at the fitted lengthscales, and their σ says how well each value is known"
)


@dataclass(frozen=True)
class SlopeDeviation:
    """Slope deviations at points (mrad): transverse (``cos φ ∂d/∂y``) and axial (``∂d/∂z``), each
    with its posterior σ."""

    transverse_mrad: np.ndarray
    transverse_sigma_mrad: np.ndarray
    axial_mrad: np.ndarray
    axial_sigma_mrad: np.ndarray


@dataclass(frozen=True)
class FocalLengths:
    """The focus of each strip from the surface (see :meth:`SurfaceModel.focal_length`), metres:
    posterior-mean surface values and σ over posterior samples."""

    z: np.ndarray
    focal_length: np.ndarray
    focal_length_sigma: np.ndarray
    focus_x: np.ndarray
    focus_x_sigma: np.ndarray
    focus_y: np.ndarray
    focus_y_sigma: np.ndarray
    rms_miss: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready rows in millimetres."""
        rows = []
        for k in range(self.z.size):
            rows.append(
                {
                    "z_m": float(self.z[k]),
                    "focal_length_mm": 1e3 * float(self.focal_length[k]),
                    "focal_length_sigma_mm": 1e3 * float(self.focal_length_sigma[k]),
                    "focus_x_mm": 1e3 * float(self.focus_x[k]),
                    "focus_x_sigma_mm": 1e3 * float(self.focus_x_sigma[k]),
                    "focus_y_mm": 1e3 * float(self.focus_y[k]),
                    "focus_y_sigma_mm": 1e3 * float(self.focus_y_sigma[k]),
                    "rms_miss_mm": 1e3 * float(self.rms_miss[k]),
                }
            )
        return {"method": "best concurrence of the reflected axis-parallel rays", "strips": rows}


def _nodes(half: float, spacing: float) -> np.ndarray:
    return np.linspace(-half, half, max(2, int(np.ceil(2 * half / spacing)) + 1))


def _xy(y, z) -> tuple[np.ndarray, np.ndarray, tuple]:
    y, z = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(z, dtype=np.float64))
    if not (np.isfinite(y).all() and np.isfinite(z).all()):
        raise InputError("y, z", "contain NaN or inf")
    return y.reshape(-1), z.reshape(-1), y.shape


class SurfaceModel:
    """The posterior of the normal-deviation field (built by :func:`~troughscan.fit_surface` or
    :meth:`load`; see the module docstring)."""

    def __init__(
        self, *, collector, basis, kernel, noise_var, mean_weights, inv_factor, cell_y, cell_z, cell_count, info
    ):
        self.collector = collector
        self.basis: Basis = basis
        self.kernel: Kernel = kernel
        self.noise_var = float(noise_var)
        self.mean_weights = np.ascontiguousarray(mean_weights, dtype=np.float64)
        self.inv_factor = np.ascontiguousarray(inv_factor, dtype=np.float64)
        self.cell_y = np.asarray(cell_y, dtype=np.float64)
        self.cell_z = np.asarray(cell_z, dtype=np.float64)
        self.cell_count = np.asarray(cell_count, dtype=np.int64)
        self.info = dict(info)
        #: What the posterior (fixed once fitted) gave so far, so that the study, its optics and its
        #: files compute each once: the samples of the weights drawn per seed (:meth:`sample_weights`),
        #: the grid σ per spacing (:meth:`grid_sigma`) and the statistics per arguments (:meth:`statistics`).
        self._memo: dict[tuple, object] = {}
        M = self.basis.size
        if self.mean_weights.shape != (M,) or self.inv_factor.shape != (M, M):
            raise InputError("mean_weights", f"expected {M} weights and a {M}×{M} factor")

    # ------------------------------------------------------------------ point functionals
    def _check_inside(self, y, z) -> None:
        W, L = self.collector.aperture, self.collector.length
        tol = 1e-9
        if (np.abs(y) > W / 2 + tol).any() or (np.abs(z) > L / 2 + tol).any():
            raise InputError("y, z", f"points outside the aperture |y| ≤ {W / 2} m, |z| ≤ {L / 2} m")

    def _functional(self, y, z, dy: int, dz: int, weights=None) -> tuple[np.ndarray, np.ndarray | None]:
        """Mean (or, with ``weights`` (K, M), the samples' values) and σ of a functional at points."""
        self._check_inside(y, z)
        out, sig = [], []
        for a in range(0, y.size, _BLOCK):
            F = self.basis.features(y[a : a + _BLOCK], z[a : a + _BLOCK], dy, dz)
            if weights is None:
                out.append(F @ self.mean_weights)
                V = F @ self.inv_factor.T
                sig.append(np.sqrt(np.einsum("ij,ij->i", V, V)))
            else:  # per sample, so that a sample's values do not depend on how many are drawn
                out.append(np.stack([F @ w for w in weights], axis=1))
        if weights is None:
            return np.concatenate(out), np.concatenate(sig)
        return np.concatenate(out, axis=0).T, None

    def deviation(self, y, z) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and σ of d at points ``(y, z)`` (m, broadcast), both m."""
        y, z, shape = _xy(y, z)
        m, s = self._functional(y, z, 0, 0)
        return m.reshape(shape), s.reshape(shape)

    def _cos_phi(self, y) -> np.ndarray:
        return 1.0 / np.sqrt(1.0 + (np.asarray(y) / (2.0 * self.collector.focal_length)) ** 2)

    def slope_deviation(self, y, z) -> SlopeDeviation:
        """Transverse (``cos φ ∂d/∂y``) and axial (``∂d/∂z``) slope deviation at ``(y, z)`` (m), mrad,
        with σ from the weights' posterior covariance."""
        y, z, shape = _xy(y, z)
        c = self._cos_phi(y)
        my, sy = self._functional(y, z, 1, 0)
        mz, sz = self._functional(y, z, 0, 1)
        return SlopeDeviation(
            (1e3 * c * my).reshape(shape),
            (1e3 * c * sy).reshape(shape),
            (1e3 * mz).reshape(shape),
            (1e3 * sz).reshape(shape),
        )

    # ------------------------------------------------------------------ samples
    def sample_weights(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, M)`` posterior samples of the weights; sample ``k`` uses ``default_rng([seed, k])``
        (so the first samples of a longer draw are the same)."""
        n = _count(n, "n")
        seed = _seed(seed)
        # sample k does not depend on n nor on the threads (the core sums each in a fixed order; a
        # BLAS product's blocking would change its round-off with the number of samples); so the
        # samples drawn so far are kept per seed and reused (the statistics, the focal lengths and
        # the report all draw the same 64)
        drawn = self._memo.get(("samples", seed), np.empty((0, self.basis.size)))
        if drawn.shape[0] < n:
            eps = np.stack(
                [np.random.default_rng([seed, k]).standard_normal(self.basis.size) for k in range(drawn.shape[0], n)]
            )
            more = _core.surface_posterior_samples(self.mean_weights, self.inv_factor, eps)
            drawn = self._memo["samples", seed] = np.concatenate([drawn, more])
        return drawn[:n].copy()

    def sample(self, n: int, seed: int = 0, y=None, z=None) -> np.ndarray:
        """``n`` posterior samples of d (m): at points ``(y, z)`` (shape ``(n,) + broadcast``), or,
        without points, on the nodes of :meth:`grid` (``(n, ny, nz)``)."""
        W = self.sample_weights(n, seed)
        if y is None and z is None:
            return np.stack([self._grid_fields(w)[0] for w in W]) if n else np.zeros((0,) + self._grid_shape(0.05))
        if y is None or z is None:
            raise InputError("y, z", "give both or neither")
        y, z, shape = _xy(y, z)
        vals, _ = self._functional(y, z, 0, 0, W)
        return vals.reshape((W.shape[0],) + shape)

    # ------------------------------------------------------------------ grids
    def _grid_axes(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        spacing = positive(spacing, "spacing")
        return _nodes(self.collector.aperture / 2, spacing), _nodes(self.collector.length / 2, spacing)

    def _grid_shape(self, spacing: float) -> tuple[int, int]:
        y, z = self._grid_axes(spacing)
        return y.size, z.size

    def _grid_fields(self, weights, spacing: float = 0.05):
        """``(d, ∂d/∂y, ∂d/∂z)`` (m, m/m) on the grid nodes, each ``(ny, nz)`` for weights ``(M,)`` or
        ``(K, ny, nz)`` for ``K`` rows of weights ``(K, M)``: separable products ``Fy B Fzᵀ`` with
        the axes' functions evaluated once and the ``K`` coefficient matrices side by side, so that
        each field is two matrix products whatever ``K`` (one ``M``-vector gives the products of
        one coefficient matrix, as before)."""
        y, z = self._grid_axes(spacing)
        W = np.asarray(weights, dtype=np.float64)
        a, b = self.basis.shape
        B = self.basis.embed(W.reshape(-1, W.shape[-1])).reshape(-1, a, b)
        K = B.shape[0]
        B_side = B[0] if K == 1 else B.transpose(1, 0, 2).reshape(a, K * b)  # (a, K·b)
        Fy, Fz = self.basis.y.evaluate(y), self.basis.z.evaluate(z)
        Fy1, Fz1 = self.basis.y.evaluate(y, 1), self.basis.z.evaluate(z, 1)

        def rows(F_y):  # F_y B for every coefficient matrix, as (K·ny, b)
            G = F_y @ B_side
            return G if K == 1 else G.reshape(y.size, K, b).transpose(1, 0, 2).reshape(K * y.size, b)

        G0 = rows(Fy)
        fields = [G0 @ Fz.T, rows(Fy1) @ Fz.T, G0 @ Fz1.T]
        if W.ndim == 1:
            return tuple(fields)
        return tuple(F.reshape(K, y.size, z.size) for F in fields)

    def grid(self, spacing: float = 0.05, sample: int | None = None, *, seed: int = 0) -> DeviationGrid:
        """The posterior mean (``sample=None``) or posterior sample ``sample`` (of the sequence
        :meth:`sample_grids` draws with ``seed``) as a :class:`DeviationGrid` with nodes at most
        ``spacing`` m apart over the aperture and length; slopes analytic at the nodes."""
        if sample is None:
            w, label = self.mean_weights, "mean"
        else:
            k = _count(sample, "sample")
            w, label = self.sample_weights(k + 1, seed)[k], f"sample {k}"
        y, z = self._grid_axes(spacing)
        d, d_y, d_z = self._grid_fields(w, spacing)
        return DeviationGrid(y, z, d, d_y, d_z, self.collector.focal_length, label)

    def sample_grids(self, n: int, *, seed: int = 0, spacing: float = 0.05) -> list[DeviationGrid]:
        """``n`` posterior samples as :class:`DeviationGrid` (sample k as ``grid(sample=k, seed=seed)``)."""
        y, z = self._grid_axes(spacing)
        out = []
        for k, w in enumerate(self.sample_weights(n, seed)):
            d, d_y, d_z = self._grid_fields(w, spacing)
            out.append(DeviationGrid(y, z, d, d_y, d_z, self.collector.focal_length, f"sample {k}"))
        return out

    def grid_sigma(self, spacing: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Posterior σ of ``(d, ∂d/∂y, ∂d/∂z)`` at the grid nodes (m, m/m), shape ``(ny, nz)`` each
        (exact: ``‖L⁻¹φ‖`` by separable products in Rust)."""
        y, z = self._grid_axes(spacing)
        key = ("grid_sigma", float(spacing))
        if key not in self._memo:
            R = np.ascontiguousarray(self.basis.embed(self.inv_factor))
            Fy, Fz = self.basis.y.evaluate(y), self.basis.z.evaluate(z)
            Fy1, Fz1 = self.basis.y.evaluate(y, 1), self.basis.z.evaluate(z, 1)
            pairs = ((Fy, Fz), (Fy1, Fz), (Fy, Fz1))
            self._memo[key] = tuple(np.sqrt(_core.surface_grid_variance(R, a, b)) for a, b in pairs)
        return tuple(a.copy() for a in self._memo[key])

    # ------------------------------------------------------------------ focal length
    def focal_length(self, z, *, samples: int = 64, seed: int = 0) -> FocalLengths:
        """The focus and focal length of the strip at each ``z`` (m) from the surface itself.

        Axis-parallel rays (direction −x, evenly spaced in y across the aperture) are reflected
        at the surface ``S(y) = P(y) + d·n(y)`` by its normal (from d and ∂d/∂y); the focus is the
        point of the x–y plane of best concurrence of the reflected rays (least squares of the
        perpendicular distances, equal weights per unit aperture), the focal length its x minus
        the x of the profile's vertex (where the normal is parallel to the axis). No parabola is
        assumed; for a parabola both are exact. σ: standard deviation over ``samples`` posterior
        samples (seeded as :meth:`sample_weights`). ``rms_miss`` is the RMS distance of the rays
        from the focus (0 for a parabola)."""
        zs = np.atleast_1d(np.asarray(z, dtype=np.float64)).reshape(-1)
        if zs.size == 0 or not np.isfinite(zs).all():
            raise InputError("z", "expected finite strip centres")
        self._check_inside(np.zeros_like(zs), zs)
        W = np.concatenate([self.mean_weights[None, :], self.sample_weights(samples, seed)])
        f = self.collector.focal_length
        half = self.collector.aperture / 2
        y = _nodes(half, PROFILE_SPACING)
        res = np.zeros((zs.size, W.shape[0], 4))
        # separable: d(y, z_k) = Fy(y) B fz(z_k) for each weights' coefficient matrix B
        a, b = self.basis.shape
        B = self.basis.embed(W).reshape(W.shape[0], a, b)
        Fy, Fy1 = self.basis.y.evaluate(y), self.basis.y.evaluate(y, 1)
        Fz = self.basis.z.evaluate(zs)
        for k in range(zs.size):
            V = (B @ Fz[k]).T  # (a, K)
            res[k] = _concurrence(y[:, None], Fy @ V, Fy1 @ V, f).T
        mean, smp = res[:, 0], res[:, 1:]
        sd = smp.std(axis=1, ddof=1) if samples > 1 else np.full_like(mean, np.nan)
        return FocalLengths(zs, mean[:, 0], sd[:, 0], mean[:, 1], sd[:, 1], mean[:, 2], sd[:, 2], mean[:, 3])

    # ------------------------------------------------------------------ statistics
    def bays(self) -> list[tuple[float, float]]:
        """The bays between consecutive ribs ``(z_lo, z_hi)`` (m); the whole length without ribs."""
        L = self.collector.length
        edges = sorted({-L / 2, L / 2, *self.collector.rib_z})
        return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b - a > 1e-9]

    def statistics(self, tolerance_mrad: float = 3.0, *, samples: int = 64, seed: int = 0, spacing: float = 0.05):
        """RMS transverse and axial slope deviation (SDx, SDy; mrad) over the module and per bay,
        and the fraction of the aperture whose |SDx| (|SDy|) exceeds ``tolerance_mrad``.

        Each number is the posterior mean over ``samples`` posterior samples with its σ (standard
        deviation over them): the Bayes estimate, which includes the slope the data leave
        uncertain (the RMS of the mean field alone, ``*_of_mean``, is biased low by smoothing).
        Area-weighted (trapezoid) over the grid nodes at ``spacing``."""
        tol = positive(tolerance_mrad, "tolerance_mrad")
        n = _count(samples, "samples")
        if n < 2:
            raise InputError("samples", "at least 2 samples for a σ")
        y, z = self._grid_axes(spacing)
        key = ("statistics", tol, n, _seed(seed), float(spacing))
        if key not in self._memo:
            self._memo[key] = self._statistics(tol, n, seed, y, z, spacing)
        return copy.deepcopy(self._memo[key])

    def _statistics(self, tol: float, n: int, seed: int, y: np.ndarray, z: np.ndarray, spacing: float) -> dict:
        """:meth:`statistics` on the grid nodes ``y``, ``z`` at ``spacing`` (arguments checked)."""
        wy = np.full(y.size, y[1] - y[0])
        wy[[0, -1]] *= 0.5
        c = self._cos_phi(y)[:, None]
        W = np.concatenate([self.mean_weights[None, :], self.sample_weights(n, seed)])
        _, d_y, d_z = self._grid_fields(W, spacing)
        sdx, sdy = 1e3 * c * d_y, 1e3 * d_z
        # squares and exceedances once for the module and every bay
        fields = [(name, F * F, (np.abs(F) > tol).astype(float)) for name, F in (("sdx", sdx), ("sdy", sdy))]

        def region(zmask):
            wz = np.full(z.size, z[1] - z[0])
            wz[[0, -1]] *= 0.5
            wz = wz * zmask
            A = wy[:, None] * wz[None, :]
            A = A / A.sum()
            out = {}
            for name, F2, above in fields:
                rms = np.sqrt(np.einsum("kij,ij->k", F2, A))
                frac = np.einsum("kij,ij->k", above, A)
                out[f"{name}_rms_mrad"] = float(rms[1:].mean())
                out[f"{name}_rms_sigma_mrad"] = float(rms[1:].std(ddof=1))
                out[f"{name}_rms_of_mean_mrad"] = float(rms[0])
                out[f"{name}_fraction_above_tolerance"] = float(frac[1:].mean())
                out[f"{name}_fraction_above_tolerance_sigma"] = float(frac[1:].std(ddof=1))
            return out

        bays = []
        for k, (a, b) in enumerate(self.bays()):
            mask = ((z >= a - 1e-9) & (z <= b + 1e-9)).astype(float)
            if mask.sum() < 2:
                continue
            bays.append({"bay": k + 1, "z_from_m": a, "z_to_m": b, **region(mask)})
        return {
            "tolerance_mrad": tol,
            "samples": n,
            "seed": seed,
            "spacing_m": float(y[1] - y[0]),
            "module": region(np.ones(z.size)),
            "bays": bays,
            "coverage_note": COVERAGE_NOTE,
        }

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """JSON-ready description: kernel and hyperparameters, noise, basis, fit diagnostics."""
        (ly0, ly1), (lz0, lz1) = self.basis.lengthscale_bounds
        return {
            "format": FORMAT,
            "method": "reduced-rank (Hilbert-space) GP on binned sufficient statistics, evidence-maximised",
            "kernel": self.kernel.to_dict(),
            "noise_sigma_m": math.sqrt(self.noise_var),
            "basis": {
                **self.basis.to_dict(),
                "functions": self.basis.size,
                "trend_functions": self.basis.n_trend,
                "lengthscale_y_range_m": [ly0, ly1],
                "lengthscale_z_range_m": [lz0, lz1],
            },
            "collector": self.collector.to_dict(),
            "fit": self.info,
            "coverage_note": COVERAGE_NOTE,
        }

    def save(self, path) -> None:
        """Write the model to an ``.npz`` file (arrays + a JSON metadata string; atomic).

        The arrays are stored, not deflated: the posterior factor (``M × M`` float64, 24 MB at
        the quick demo's 1746 basis functions) is lower-triangular and is stored as its packed
        lower triangle (``inv_factor_lower``, row by row), half the bytes with no compression
        time; deflating the whole square took 1.4 s for the same size (its zeros are all that
        compresses). A factor that is not triangular is stored whole (``inv_factor``)."""
        from ..io._atomic import atomic_path

        path = Path(path)
        meta = json.dumps(
            {
                "format": FORMAT,
                "collector": self.collector.to_dict(),
                "basis": self.basis.to_dict(),
                "kernel": self.kernel.to_dict(),
                "noise_var": self.noise_var,
                "info": self.info,
            }
        )
        L = self.inv_factor
        lower = np.tril_indices(L.shape[0])
        factor = {"inv_factor_lower": L[lower]} if not np.triu(L, 1).any() else {"inv_factor": L}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    meta=np.array(meta),
                    mean_weights=self.mean_weights,
                    **factor,
                    cell_y=self.cell_y,
                    cell_z=self.cell_z,
                    cell_count=self.cell_count,
                )

    @classmethod
    def load(cls, path) -> SurfaceModel:
        """Read a model written by :meth:`save` (answers identical to the saved model's)."""
        from ..collector import Collector
        from ..io._common import open_npz

        path = Path(path)
        try:
            with open_npz(path, "surface model") as data:
                meta = json.loads(str(data["meta"]))
                if meta.get("format") not in _READ_FORMATS:
                    raise FileFormatError(path, f"not a {FORMAT} file (format {meta.get('format')!r})")
                return cls(
                    collector=Collector.from_dict(meta["collector"]),
                    basis=Basis.from_dict(meta["basis"]),
                    kernel=Kernel.from_dict(meta["kernel"]),
                    noise_var=meta["noise_var"],
                    mean_weights=data["mean_weights"],
                    inv_factor=_inv_factor(data, len(data["mean_weights"])),
                    cell_y=data["cell_y"],
                    cell_z=data["cell_z"],
                    cell_count=data["cell_count"],
                    info=meta["info"],
                )
        except FileFormatError:
            raise
        except (OSError, KeyError, ValueError, TypeError, InputError) as exc:
            raise FileFormatError(path, f"cannot read a surface model ({exc})") from None


def _inv_factor(data, m: int) -> np.ndarray:
    """The ``m × m`` posterior factor of a saved model: whole, or unpacked from its lower triangle."""
    if "inv_factor" in data:
        return data["inv_factor"]
    packed = data["inv_factor_lower"]
    if packed.shape != (m * (m + 1) // 2,):
        raise ValueError(
            f"inv_factor_lower: expected {m * (m + 1) // 2} values for {m} basis functions, got {packed.shape}"
        )
    L = np.zeros((m, m))
    L[np.tril_indices(m)] = packed
    return L


def _concurrence(y, D, Dy, f):
    """Best-concurrence focus of the reflected axis-parallel rays: ``(focal length, focus x,
    focus y, RMS miss)`` per column of ``D``/``Dy`` (d and ∂d/∂y along the profile ``y``), m."""
    w = -y / (2 * f)
    s = np.sqrt(1 + w * w)
    nx, ny = 1 / s, w / s
    wp = -1 / (2 * f)
    nyx, nyy = wp * (-w) / s**3, wp / s**3
    Sx = y * y / (4 * f) + D * nx
    Sy = y + D * ny
    Tx = y / (2 * f) + Dy * nx + D * nyx
    Ty = 1 + Dy * ny + D * nyy
    tn = np.sqrt(Tx * Tx + Ty * Ty)
    Nx, Ny = Ty / tn, -Tx / tn
    # r = i − 2(i·N)N with i = (−1, 0)
    rx = -1 + 2 * Nx * Nx
    ry = 2 * Nx * Ny
    # Σ (I − r rᵀ) p = Σ (I − r rᵀ) S
    a11 = (1 - rx * rx).sum(0)
    a12 = (-rx * ry).sum(0)
    a22 = (1 - ry * ry).sum(0)
    b1 = ((1 - rx * rx) * Sx - rx * ry * Sy).sum(0)
    b2 = (-rx * ry * Sx + (1 - ry * ry) * Sy).sum(0)
    det = a11 * a22 - a12 * a12
    px = (a22 * b1 - a12 * b2) / det
    py = (a11 * b2 - a12 * b1) / det
    ex, ey = px - Sx, py - Sy
    along = ex * rx + ey * ry
    miss = np.sqrt(((ex - along * rx) ** 2 + (ey - along * ry) ** 2).mean(0))
    # vertex: where the normal's y component changes sign along the profile
    xv = np.empty(D.shape[1])
    for k in range(D.shape[1]):
        g = Ny[:, k]
        i = np.nonzero(np.diff(np.sign(g)) != 0)[0]
        if i.size == 0:
            xv[k] = Sx[np.argmin(np.abs(g)), k]
        else:
            j = i[np.argmin(np.abs(Sy[i, k]))]
            t = g[j] / (g[j] - g[j + 1])
            xv[k] = Sx[j, k] + t * (Sx[j + 1, k] - Sx[j, k])
    return np.stack([px - xv, px, py, miss])


def _count(n, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise InputError(name, f"expected a non-negative integer, got {n!r}")
    return int(n)


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("seed", f"expected a non-negative integer, got {seed!r}")
    return int(seed)
