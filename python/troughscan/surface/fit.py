"""``fit_surface``: the reflector's normal-deviation field d(y, z) from an aligned cloud, as a
reduced-rank Gaussian process on binned sufficient statistics.

Why this method
---------------
The paper's cloud has ~9 M points with ~3 mm noise, about 10⁵ points/m². A GP on the points needs
an N×N solve (impossible at 9 M); inducing points or SKI still touch every point in each
likelihood evaluation. But the field is smooth on the scale of a few centimetres (lengthscales
≥ 0.2 m, slopes of mrad), so:

1. **Binning is (almost) lossless.** Every point gets its surface coordinates ``(y_s, z, h)``
   (:meth:`Collector.surface_coordinates`, in Rust) and its reflective deviation
   ``d = h + rear_offset``; on a regular grid of cells (default 3 cm, ~120 points each at the
   paper's density) the count, the mean and the within-cell sum of squares of the points kept by a
   robust median/MAD rejection (multipath, mixed pixels) are sufficient statistics for the
   likelihood of any field constant over a cell. The field varies within a 3 cm cell by
   ~slope × cell ≈ 0.03 mm, 1 % of the noise: the approximation is far below the noise.
2. **A Hilbert-space GP** (Solin & Särkkä 2020; Riutort-Mayol et al. 2023) on the binned values
   turns the GP into Bayesian linear regression on M ≈ 2000 separable basis functions
   (:mod:`.kernel`): its Gram ``ΦᵀWΦ`` is assembled from the grid in Kronecker-separable matrix
   products, in Rust (faer), once: it does not depend on the kernel's σ or ℓ. Each likelihood
   evaluation is then one M×M Cholesky (plus a triangular inverse for the analytic gradient), not a
   pass over the data. Cost: O(N) to bin, O(ny·a²b²) for the Gram, O(M³) per evaluation.
3. **Artefacts** the in-cell rejection cannot remove — cells on the ribs (a rib's faces fill its
   cells), at the shell's edges (mixed pixels), or where an artefact dominates a cell — are dropped:
   the cells overlapping the ribs' planes and the rim (by the collector's geometry, ``rib_margin``
   wide), then iteratively the cells whose standardized residual against the fitted field exceeds
   ``cell_clip``.

Hyperparameters (the kernel's σ and anisotropic lengthscales per term, and the noise variance)
maximise the exact marginal likelihood of the points under this model: the cell means' evidence
(Rust, analytic gradient and Fisher information) plus the within-cell term
``−½ SS/s − ½ dof·log(2πs)``, by Fisher scoring in a trust region on log parameters bounded to
the lengthscales the basis represents, from the panel term near the longest lengthscales and the
structure term near the shortest: 6–12 evaluations (a quasi-Newton search from gradients alone took
15 on the full basis after 20–30 on a coarse one, and stopped tens of nats short of the optimum).

Frames and units: collector frame (DOMAIN.md), metres; ``y`` the design foot-point (aperture)
coordinate, ``z`` along the collector; d along the design normal, > 0 toward the focus, on the
reflective face.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from .. import _core
from .._validate import points_array, positive
from ..errors import ConvergenceError, InputError
from .kernel import BOUNDARY_FACTOR, Basis, Kernel, MaternTerm

__all__ = ["fit_surface"]

#: Fewest kept points for a cell to enter the fit.
MIN_CELL_POINTS = 5
#: Rejection rounds of the standardized-residual cell test.
MAX_REJECTION_ROUNDS = 4
#: A rejection round that drops more than this fraction of the cells searches the hyperparameters again.
REOPTIMISE_FRACTION = 0.01
#: The hyperparameter search stops when its next step is predicted to gain less than this (nats of
#: log likelihood: far below the likelihood's curvature at its optimum, a few nats wide).
SEARCH_TOLERANCE = 0.05
#: Largest change of a log parameter in one step of the search (the trust radius' most)...
SEARCH_MAX_STEP = 1.0
#: ...and its least: the search stops when its trust radius shrinks below it.
SEARCH_MIN_STEP = 1e-3
#: Least Levenberg–Marquardt damping of a step (relative to the Fisher information's diagonal).
SEARCH_DAMPING = 1e-3


class CellData:
    """The binned statistics of a cloud on the cell grid (see :func:`bin_cloud`)."""

    def __init__(self, y_edges, z_edges, received, kept, mean, sum_sq, usable):
        self.y_edges, self.z_edges = y_edges, z_edges
        self.received, self.kept, self.mean, self.sum_sq = received, kept, mean, sum_sq
        self.usable = usable

    @property
    def y(self) -> np.ndarray:
        return 0.5 * (self.y_edges[1:] + self.y_edges[:-1])

    @property
    def z(self) -> np.ndarray:
        return 0.5 * (self.z_edges[1:] + self.z_edges[:-1])


def bin_cloud(points, collector, *, cell: float, gate: float, clip: float, rib_margin: float) -> CellData:
    """Bin ``points`` (collector frame, m) on a grid of cells of about ``cell`` m over the aperture
    and length of ``collector``; mark the cells usable for the fit (enough points, off the ribs and
    the rim)."""
    W, L = collector.aperture, collector.length
    ny, nz = max(2, int(math.ceil(W / cell))), max(2, int(math.ceil(L / cell)))
    y_edges = np.linspace(-W / 2, W / 2, ny + 1)
    z_edges = np.linspace(-L / 2, L / 2, nz + 1)
    received, kept, mean, ss = _core.surface_bin(
        points,
        collector.focal_length,
        collector.rear_offset,
        float(y_edges[0]),
        W / ny,
        ny,
        float(z_edges[0]),
        L / nz,
        nz,
        gate,
        clip,
    )
    usable = kept >= MIN_CELL_POINTS
    zlo, zhi = z_edges[:-1], z_edges[1:]
    off = np.ones(nz, bool)
    for a, b in collector.rib_planes:
        off &= ~((zhi > a - rib_margin) & (zlo < b + rib_margin))
    off &= (zlo > -L / 2 + rib_margin) & (zhi < L / 2 - rib_margin)
    ylo, yhi = y_edges[:-1], y_edges[1:]
    on = (ylo > -W / 2 + rib_margin) & (yhi < W / 2 - rib_margin)
    usable &= on[:, None] & off[None, :]
    return CellData(y_edges, z_edges, received, kept, mean, ss, usable)


def _default_kernel(basis: Basis, spread: float) -> Kernel:
    """Start of the search: the panel term near the longest representable lengthscales, the structure
    term near the shortest, σ from the spread of the cell means."""
    (ly0, ly1), (lz0, lz1) = basis.lengthscale_bounds
    s = max(spread, 1e-5)
    return Kernel(
        (
            MaternTerm(s, float(np.clip(0.7 * ly1, ly0, ly1)), float(np.clip(0.7 * lz1, lz0, lz1)), "panel"),
            MaternTerm(s / 3, float(np.clip(1.5 * ly0, ly0, ly1)), float(np.clip(1.5 * lz0, lz0, lz1)), "structure"),
        )
    )


class _Evidence:
    """The negative log marginal likelihood of the points (and its gradient) as a function of the
    kernel's log parameters and the log noise variance."""

    def __init__(self, basis, kernel, G, r, q, n_cells, sum_log_n, ss, dof):
        self.basis, self.kernel = basis, kernel
        self.G, self.r, self.q = G, r, q
        self.n_cells, self.sum_log_n, self.ss, self.dof = n_cells, sum_log_n, ss, dof
        self.evaluations = 0

    def __call__(self, x, fisher: bool = False):
        """``(−log p, its gradient)`` at ``x`` (the kernel's log parameters, then the log noise
        variance); with ``fisher`` also the Fisher information of ``−log p`` there."""
        self.evaluations += 1
        kern = self.kernel.with_theta(x[:-1])
        s = math.exp(x[-1])
        prior = kern.prior_variances(self.basis)
        jac = kern.prior_gradient(self.basis)
        ll, d_prior, d_noise, info, _, _ = _core.surface_evidence(
            self.G,
            self.r,
            self.q,
            self.n_cells,
            self.sum_log_n,
            prior,
            s,
            np.ascontiguousarray(jac) if fisher else None,
        )
        ll += self._within_cells(s)
        d_noise += 0.5 * self.ss / s**2 - 0.5 * self.dof / s
        grad = np.concatenate([jac @ d_prior, [d_noise * s]])
        if not fisher:
            return -ll, -grad
        # the within-cell term's: −½ SS/s − ½ dof·log s has expected −∂²/∂(log s)² = ½ dof
        info[-1, -1] += 0.5 * self.dof
        return -ll, -grad, info

    def posterior(self, kernel: Kernel, s: float):
        """``(log p, posterior mean of the weights, inverse Cholesky factor L⁻¹ of their
        precision)`` of ``kernel`` and the noise variance ``s``."""
        prior = kernel.prior_variances(self.basis)
        ll, _, _, _, mean, inv_factor = _core.surface_evidence(
            self.G, self.r, self.q, self.n_cells, self.sum_log_n, prior, s, posterior=True
        )
        return ll + self._within_cells(s), mean, inv_factor

    def _within_cells(self, s: float) -> float:
        """The within-cell part of ``log p`` (the points about their cell means) at noise variance ``s``."""
        return -0.5 * self.ss / s - 0.5 * self.dof * math.log(2 * math.pi * s) - 0.5 * self.sum_log_n


def fit_surface(
    points,
    collector=None,
    *,
    cell: float = 0.03,
    min_lengthscale=0.3,
    kernel: Kernel | None = None,
    optimize: bool = True,
    boundary_factor: float = BOUNDARY_FACTOR,
    gate: float = 0.1,
    clip: float = 3.5,
    cell_clip: float = 5.0,
    rib_margin: float = 0.01,
    max_evaluations: int = 60,
    progress: bool | Callable[[int, int], None] = False,
):
    """Fit the normal-deviation field of the reflector to an aligned cloud (see the module docstring).

    Parameters
    ----------
    points : (N, 3) array_like
        The inspection's aligned cloud in the collector frame (m): the rear face, with whatever rib,
        edge and outlier artefacts the scan has.
    collector : Collector, optional
        The design (focal length, aperture, length, ribs, rear offset); default the prototype.
    cell : float
        Cell size of the binning grid (m), about 2–5 cm; well below ``min_lengthscale``.
    min_lengthscale : float or (float, float)
        Smallest lengthscale (m; along y, z) the basis must represent: sets the basis size
        (:class:`~troughscan.surface.kernel.Basis`). Default 0.3 m (slopes resolved to sub-mrad
        over ≳ 0.2–0.3 m at 3 mm noise).
    kernel : Kernel, optional
        Start (or, with ``optimize=False``, the value) of the kernel; default two Matérn-5/2 terms
        (panel, structure) scaled from the data. Lengthscales the basis cannot represent are an
        :class:`InputError`.
    optimize : bool
        Maximise the marginal likelihood over the kernel's parameters and the noise (default).
    boundary_factor : float
        ``c_b`` of the extended domain (≥ 1.2).
    gate : float
        Largest ``|d|`` of a point considered (m): floor, walls and the far parts of ribs are out.
    clip : float
        In-cell rejection threshold (robust σ, median/MAD).
    cell_clip : float
        Cells whose mean lies more than this many standard errors from the fitted field are
        dropped and the field refitted (up to :data:`MAX_REJECTION_ROUNDS` rounds).
    rib_margin : float
        Cells within this distance (m) of a rib's faces or of the shell's rim are not used.
    max_evaluations : int
        Most likelihood evaluations per optimisation.
    progress : bool or callable(done, total)
        ``True`` draws a bar on stderr; a callable is called after each step.

    Returns
    -------
    SurfaceModel

    Raises
    ------
    InputError
        Malformed points or options; fewer usable cells than the model has functions; a kernel
        the basis cannot represent.
    ConvergenceError
        The posterior could not be factored (round-off).
    """
    from ..collector import Collector
    from ..progress import progress_bar
    from .model import SurfaceModel

    t0 = time.perf_counter()
    X = points_array(points, "points")
    if collector is None:
        collector = Collector()
    if not isinstance(collector, Collector):
        raise InputError("collector", f"expected a Collector, got {type(collector).__name__}")
    cell = positive(cell, "cell")
    if cell > 0.2:
        raise InputError("cell", f"{cell} m cells are too coarse for the field (at most 0.2 m; 2–5 cm intended)")
    for name, v in (("gate", gate), ("clip", clip), ("cell_clip", cell_clip)):
        positive(v, name)
    positive(rib_margin, "rib_margin", allow_zero=True)
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int) or max_evaluations < 1:
        raise InputError("max_evaluations", f"expected a positive integer, got {max_evaluations!r}")
    W, L = collector.aperture, collector.length
    basis = Basis.for_rectangle((-W / 2, W / 2), (-L / 2, L / 2), min_lengthscale, boundary_factor)
    if kernel is not None:
        if not isinstance(kernel, Kernel):
            raise InputError("kernel", f"expected a Kernel, got {type(kernel).__name__}")
        kernel.check(basis)
    steps = 2 + MAX_REJECTION_ROUNDS
    enabled = progress is True
    with progress_bar(steps, "surface fit", enabled, unit="step") as bar:
        report = progress if callable(progress) else bar
        done = 0

        def tick():
            nonlocal done
            done += 1
            report(done, steps)

        cells = bin_cloud(X, collector, cell=cell, gate=positive(gate, "gate"), clip=clip, rib_margin=rib_margin)
        tick()
        Fy = basis.y.evaluate(cells.y)
        Fz = basis.z.evaluate(cells.z)
        sel = basis.selection
        use = cells.usable.copy()
        if int(use.sum()) < basis.size:
            raise InputError(
                "points",
                f"{int(use.sum())} usable cells (≥ {MIN_CELL_POINTS} points within {gate} m of the design surface) "
                f"for a model of {basis.size} functions: is the cloud in the collector frame, and does it cover the "
                "aperture?",
            )
        if kernel is None:
            kernel = _default_kernel(basis, float(np.std(cells.mean[use])))
        kernel.check(basis)
        rounds = []
        evaluations = 0
        for _ in range(MAX_REJECTION_ROUNDS):
            n = np.where(use, cells.kept, 0).astype(np.float64)
            v = np.where(use, cells.mean, 0.0)
            Gf, rf, q = _core.surface_gram(Fy, Fz, n, v)
            G = np.ascontiguousarray(Gf[np.ix_(sel, sel)])
            r = np.ascontiguousarray(rf[sel])
            ss = float(cells.sum_sq[use].sum())
            dof = float((cells.kept[use] - 1).sum())
            s0 = ss / dof
            ev = _Evidence(basis, kernel, G, r, q, int(use.sum()), float(np.log(n[use]).sum()), ss, dof)
            if not rounds:
                noise = s0
            # The first round searches the hyperparameters; a later one (after dropping cells) starts
            # from them and searches again only when it dropped more than REOPTIMISE_FRACTION of the cells.
            again = not rounds or rounds[-1]["rejected"] > REOPTIMISE_FRACTION * rounds[-1]["cells"]
            if optimize and again:
                budget = max_evaluations if not rounds else max(5, max_evaluations // 4)
                kernel, noise, nev = _optimise(ev, _clip_kernel(kernel, basis), basis, noise, budget)
                evaluations += nev
            ll, mean_w, inv_factor = ev.posterior(kernel, noise)
            B = basis.embed(mean_w).reshape(basis.shape)
            pred = Fy @ B @ Fz.T
            z_res = (cells.mean - pred) * np.sqrt(np.maximum(cells.kept, 1) / noise)
            new_use = cells.usable & (np.abs(z_res) <= cell_clip)
            rounds.append({"cells": int(use.sum()), "rejected": int((use & ~new_use).sum())})
            tick()
            if np.array_equal(new_use, use):
                break
            use = new_use
        if not np.isfinite(ll):
            raise ConvergenceError("the surface model's marginal likelihood is not finite")
        report(steps, steps)
    info = {
        "points": int(X.shape[0]),
        "points_in_gate": int(cells.received.sum()),
        "points_kept": int(cells.kept[use].sum()),
        "cell_m": [float(cells.y_edges[1] - cells.y_edges[0]), float(cells.z_edges[1] - cells.z_edges[0])],
        "cells": int(cells.usable.size),
        "cells_used": int(use.sum()),
        "cells_on_ribs_or_rim_or_empty": int((~cells.usable).sum()),
        "rejection_rounds": rounds,
        "likelihood_evaluations": evaluations,
        "log_marginal_likelihood": float(ll),
        "noise_sigma_within_cells_m": math.sqrt(s0),
        "fit_seconds": time.perf_counter() - t0,
    }
    return SurfaceModel(
        collector=collector,
        basis=basis,
        kernel=kernel,
        noise_var=float(noise),
        mean_weights=mean_w,
        inv_factor=inv_factor,
        cell_y=cells.y,
        cell_z=cells.z,
        cell_count=np.where(use, cells.kept, 0),
        info=info,
    )


def _clip_kernel(kernel: Kernel, basis: Basis) -> Kernel:
    """``kernel`` with its lengthscales moved into the range ``basis`` represents."""
    (ly0, ly1), (lz0, lz1) = basis.lengthscale_bounds
    return Kernel(
        tuple(
            MaternTerm(t.sigma, float(np.clip(t.ly, ly0, ly1)), float(np.clip(t.lz, lz0, lz1)), t.name)
            for t in kernel.terms
        )
    )


def _optimise(ev: _Evidence, kernel: Kernel, basis: Basis, s0: float, max_evaluations: int):
    """Maximise the marginal likelihood over the log parameters, within the basis' lengthscale
    bounds, from ``kernel`` and the noise variance ``s0``, by Fisher scoring in a trust region;
    returns ``(kernel, noise, evaluations)``.

    A step solves ``(F + μ·diag F) δ = −g`` on the parameters not held at a bound (``F`` the Fisher
    information, the expected Hessian, of ``−log p`` and ``g`` its gradient), with the least
    damping ``μ`` that keeps every log parameter's change within the trust radius (at most
    :data:`SEARCH_MAX_STEP`; halved after a step that gained less than a quarter of its prediction,
    doubled after one that gained more than three quarters). The search stops when the next step is
    predicted to gain less than :data:`SEARCH_TOLERANCE` nats, or after ``max_evaluations``.
    (Fisher scoring takes a few steps where a quasi-Newton search from gradients alone takes tens;
    each costs one more triangular product than an evaluation of the gradient.)"""
    bounds_l = np.log(basis.lengthscale_bounds)
    bounds = []
    for _ in kernel.terms:
        bounds += [(math.log(1e-6), math.log(1.0)), tuple(bounds_l[0]), tuple(bounds_l[1])]
    bounds.append((math.log(s0) - math.log(100.0), math.log(s0) + math.log(100.0)))
    lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    x = np.clip(np.concatenate([kernel.theta, [math.log(s0)]]), lo, hi)
    before = ev.evaluations
    f, g, F = ev(x, fisher=True)
    radius = SEARCH_MAX_STEP
    while ev.evaluations - before < max_evaluations and radius > SEARCH_MIN_STEP:
        # held: at a bound with the descent direction pointing out of the box
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        if not free.any():
            break
        # (a parameter at its bound that the step would take out of the box is held too)
        for _ in range(x.size):
            full = np.zeros_like(x)
            full[free] = _damped_step(F[np.ix_(free, free)], g[free], radius)
            blocked = free & (((x <= lo) & (full < 0)) | ((x >= hi) & (full > 0)))
            if not blocked.any() or blocked.sum() == free.sum():
                break
            free &= ~blocked
        clipped = np.clip(x + full, lo, hi) - x
        gain = -(g @ clipped + 0.5 * clipped @ F @ clipped)
        if not gain > SEARCH_TOLERANCE:
            if np.array_equal(clipped, full):
                break
            # a step cut short at a bound: a shorter one
            radius *= 0.5
            continue
        full = clipped
        f1, g1, F1 = ev(x + full, fisher=True)
        rho = (f - f1) / gain
        if rho < 0.25:
            radius = 0.5 * min(radius, float(np.max(np.abs(full))))
        elif rho > 0.75:
            radius = min(2.0 * radius, SEARCH_MAX_STEP)
        if f1 < f:
            x, f, g, F = x + full, f1, g1, F1
    return kernel.with_theta(x[:-1]), float(math.exp(x[-1])), ev.evaluations - before


def _damped_step(F: np.ndarray, g: np.ndarray, radius: float) -> np.ndarray:
    """The Levenberg–Marquardt step ``(F + μ·diag F)⁻¹(−g)`` with the least ``μ ≥``
    :data:`SEARCH_DAMPING` (×4 at a time) whose largest component is within ``radius``."""
    d = np.diag(F).copy()
    d = np.where(d > 0, d, 1.0)
    damping = SEARCH_DAMPING
    for _ in range(64):
        try:
            step = np.linalg.solve(F + damping * np.diag(d), -g)
        except np.linalg.LinAlgError:
            step = None
        if step is not None and np.all(np.isfinite(step)) and float(np.max(np.abs(step))) <= radius:
            return step
        damping *= 4.0
    return np.clip(-g / d, -radius, radius)
