"""Twist of the trough from a change field, and its torsional stiffness.

Each transverse strip (core points at one z) turns rigidly about an axis parallel to z by θ(z)
and shifts by (t_x, t_y): a small rotation moves the design point ``P`` by ``θ ẑ × (P − a)``,
along the design normal ``n`` by ``θ·g`` with ``g = n·(ẑ × (P − a)) = (P_x − a_x) n_y − (P_y −
a_y) n_x``, so the change of the strip's core points is

    Δ(y) = θ·g(y) + t_x n_x(y) + t_y n_y(y),

linear in (θ, t_x, t_y), fitted by weighted least squares (weights 1/se² of each core point's
change from the clouds' spread and counts). θ does not depend on the axis ``a`` (moving the axis
only trades with the translation); positive θ turns +x toward +y (right-handed about +z, as
:class:`~troughscan.collector.Torsion`). The twist rate dθ/dz is the weighted straight-line fit of
θ(z). With a torque T (N·m) applied between the ends, the torsional stiffness is
``GJ = T / (dθ/dz)`` (N·m² per radian), σ_GJ = GJ·σ_rate/|rate|.

**Independence**: neighbouring cylinders share points, so the strips and the core points of a
strip used here are ``⌈2·radius/spacing⌉`` grid steps apart — cylinders that share no point
(π/4 of the information of a tiling, and σ's that are honest). Each σ is scaled by √(χ²/dof)
when that exceeds 1 (a strip that does not move rigidly says so in its σ). A local change in a
strip (a dent) is not a rotation: the strip's fit is robust (Tukey's biweight), and core points
more than 4 robust σ off it are left out of the final weighted fit (``points`` counts those kept).

**Uncertainty not in σ**: a campaign's alignment error is a rigid motion, which adds the same θ to
every strip (rotation about z) or moves strips by translations the fit absorbs: it shifts θ(z)
but not the rate, so GJ's σ is the rate's statistical σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import finite, positive
from ..errors import InputError

__all__ = ["TwistResult", "fit_twist", "independent_stride"]

#: Fewest core points a strip needs (three parameters and a residual).
MIN_STRIP_POINTS = 4
#: A core point whose residual from its strip's rigid fit exceeds this many robust σ (the larger of
#: 1 and 1.4826·MAD of the normalised residuals) is a local change, left out of the strip's fit.
CLIP = 4.0
#: Tukey's biweight constant (95 % efficiency for Gaussian residuals) and the IRLS rounds.
BIWEIGHT = 4.685
MAX_CLIP_ROUNDS = 30


def independent_stride(radius: float, spacing: float) -> int:
    """Grid steps between core points whose cylinders of ``radius`` share no point."""
    return max(1, math.ceil(2.0 * radius / spacing - 1e-9))


@dataclass(frozen=True, eq=False)
class TwistResult:
    """The rotation of each strip about the collector axis, the twist rate and the stiffness.

    Attributes
    ----------
    z : (S,) float64
        Strip positions (m).
    theta, theta_sigma : (S,) float64
        Rotation of each strip about z (rad, right-handed) and its 1σ (rad).
    points : (S,) int64
        Core points fitted in each strip.
    rate, rate_sigma : float
        Twist rate dθ/dz (rad/m) and 1σ; NaN with fewer than two strips.
    theta0, theta0_sigma : float
        θ at z = 0 from the line (rad).
    torque : float or None
        The torque given (N·m).
    gj, gj_sigma : float
        GJ = torque / rate (N·m²/rad) and 1σ; NaN without a torque.
    model_gj : float or None
        The FE model's GJ (N·m²/rad), when given.
    chi2_dof : float
        χ²/dof of the line fit (NaN with two strips or fewer).
    """

    z: np.ndarray
    theta: np.ndarray
    theta_sigma: np.ndarray
    points: np.ndarray
    rate: float
    rate_sigma: float
    theta0: float
    theta0_sigma: float
    torque: float | None = None
    gj: float = float("nan")
    gj_sigma: float = float("nan")
    model_gj: float | None = None
    chi2_dof: float = float("nan")

    @property
    def gj_ratio(self) -> tuple[float, float]:
        """Measured / model GJ and its 1σ (NaN without both)."""
        if self.model_gj is None or not math.isfinite(self.gj):
            return float("nan"), float("nan")
        return self.gj / self.model_gj, self.gj_sigma / self.model_gj

    def to_dict(self) -> dict:
        ratio, ratio_sigma = self.gj_ratio
        return {
            "strips": int(self.z.size),
            "z_m": self.z.tolist(),
            "theta_mrad": (1e3 * self.theta).tolist(),
            "theta_sigma_mrad": (1e3 * self.theta_sigma).tolist(),
            "points": self.points.tolist(),
            "rate_mrad_per_m": 1e3 * self.rate,
            "rate_sigma_mrad_per_m": 1e3 * self.rate_sigma,
            "theta0_mrad": 1e3 * self.theta0,
            "theta0_sigma_mrad": 1e3 * self.theta0_sigma,
            "chi2_dof": self.chi2_dof,
            "torque_N_m": self.torque,
            "gj_N_m2_per_rad": self.gj,
            "gj_sigma_N_m2_per_rad": self.gj_sigma,
            "model_gj_N_m2_per_rad": self.model_gj,
            "gj_ratio_measured_to_model": ratio,
            "gj_ratio_sigma": ratio_sigma,
            "gj_difference_percent": 100.0 * (ratio - 1.0) if math.isfinite(ratio) else None,
            "convention": "theta right-handed about +z (+x toward +y); change = B − A",
        }


def _wls(G: np.ndarray, d: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted least squares: (parameters, covariance scaled by max(1, χ²/dof), χ²/dof)."""
    A = G.T @ (G * w[:, None])
    cov = np.linalg.inv(A)
    p = cov @ (G.T @ (w * d))
    dof = d.size - G.shape[1]
    chi2 = float(np.sum(w * (d - G @ p) ** 2) / dof) if dof > 0 else float("nan")
    return p, cov * max(1.0, chi2 if math.isfinite(chi2) else 1.0), chi2


def _robust_strip(G: np.ndarray, d: np.ndarray, se: np.ndarray):
    """One strip's rigid fit, robust to a local change in it (a dent): Tukey's biweight by
    iteratively reweighted least squares on the residuals normalised by each core point's se and by
    their robust scale (the larger of 1 and 1.4826·MAD), from the median-residual start; then core
    points beyond :data:`CLIP` robust σ are left out and the plain weighted fit of the rest gives
    the parameters and their covariance. ``(parameters, covariance, kept mask)`` or None when fewer
    than :data:`MIN_STRIP_POINTS` remain."""
    w0 = 1.0 / se**2
    p, _, _ = _wls(G, d, w0)
    for _ in range(MAX_CLIP_ROUNDS):
        r = (d - G @ p) / se
        scale = max(1.0, 1.4826 * float(np.median(np.abs(r - np.median(r)))))
        u = r / (BIWEIGHT * scale)
        bw = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        if (bw > 0).sum() < MIN_STRIP_POINTS:
            return None
        p_new, _, _ = _wls(G[bw > 0], d[bw > 0], (w0 * bw)[bw > 0])
        if np.allclose(p_new, p, rtol=0.0, atol=1e-12):
            p = p_new
            break
        p = p_new
    r = (d - G @ p) / se
    scale = max(1.0, 1.4826 * float(np.median(np.abs(r - np.median(r)))))
    keep = np.abs(r) <= CLIP * scale
    if keep.sum() < MIN_STRIP_POINTS:
        return None
    p, cov, _ = _wls(G[keep], d[keep], w0[keep])
    return p, cov, keep


def fit_twist(
    grid, change, standard_error, valid, *, radius: float, torque=None, model_gj=None, z_range=None
) -> TwistResult:
    """Fit θ(z), the twist rate and GJ (module doc) to a change field on a
    :class:`~troughscan.compare.core_points.CoreGrid`.

    ``change``, ``standard_error`` (m) and ``valid`` (bool) are flat (M,) arrays in the grid's
    order; ``radius`` (m) the cylinders'; ``torque`` (N·m) gives GJ, ``model_gj`` (N·m²/rad) the
    FE model's beside it; ``z_range`` (z0, z1) (m) limits the strips of the rate fit (e.g. to the
    span between the fixed end and the torque end)."""
    ny, nz = grid.shape
    if change.shape != (ny * nz,) or standard_error.shape != change.shape or valid.shape != change.shape:
        raise InputError("change", f"expected flat arrays of the grid's {ny * nz} core points")
    torque = None if torque is None else finite(torque, "torque")
    model_gj = None if model_gj is None else positive(model_gj, "model_gj")
    dy, dz = grid.spacing
    ky = independent_stride(radius, dy) if ny > 1 else 1
    kz = independent_stride(radius, dz) if nz > 1 else 1
    iy = np.arange((ny - 1) % ky // 2, ny, ky)
    jz = np.arange((nz - 1) % kz // 2, nz, kz)
    pts, nrm = grid.points_and_normals()
    g = pts[:, 0] * nrm[:, 1] - pts[:, 1] * nrm[:, 0]  # axis through the vertex line (θ does not depend on it)
    D = change.reshape(ny, nz)
    S = standard_error.reshape(ny, nz)
    V = valid.reshape(ny, nz) & np.isfinite(D) & np.isfinite(S) & (S > 0)
    Gs = np.stack([g, nrm[:, 0], nrm[:, 1]], axis=-1).reshape(ny, nz, 3)
    zs, th, ths, npts = [], [], [], []
    for j in jz:
        ok = iy[V[iy, j]]
        if ok.size < MIN_STRIP_POINTS:
            continue
        fitted = _robust_strip(Gs[ok, j], D[ok, j], S[ok, j])
        if fitted is None:
            continue
        p, cov, kept = fitted
        ok = ok[kept]
        zs.append(grid.z[j])
        th.append(p[0])
        ths.append(math.sqrt(cov[0, 0]))
        npts.append(ok.size)
    z, theta, theta_sigma = np.array(zs, dtype=float), np.array(th, dtype=float), np.array(ths, dtype=float)
    points = np.array(npts, dtype=np.int64)
    use = np.ones(z.size, dtype=bool)
    if z_range is not None:
        z0, z1 = sorted((finite(z_range[0], "z_range"), finite(z_range[1], "z_range")))
        use = (z >= z0) & (z <= z1)
    nan = float("nan")
    rate = rate_sigma = theta0 = theta0_sigma = chi2 = nan
    if use.sum() >= 2:
        G = np.column_stack([np.ones(use.sum()), z[use]])
        p, cov, chi2 = _wls(G, theta[use], 1.0 / theta_sigma[use] ** 2)
        theta0, rate = float(p[0]), float(p[1])
        theta0_sigma, rate_sigma = float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1]))
    gj = gj_sigma = nan
    if torque is not None and math.isfinite(rate) and rate != 0.0:
        gj = torque / rate
        gj_sigma = abs(gj) * rate_sigma / abs(rate)
    return TwistResult(
        z, theta, theta_sigma, points, rate, rate_sigma, theta0, theta0_sigma, torque, gj, gj_sigma, model_gj, chi2
    )
