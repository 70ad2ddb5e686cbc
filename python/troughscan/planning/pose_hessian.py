"""The registration constraint of a plan: does each pair's overlap pin down the relative pose?

Point-to-plane ICP of station j onto station i minimises Σ (n·(p' − p))² over the overlap; near
the solution each correspondence contributes J = [(p − c) × n, n] to the 6×6 pose Hessian (the
information matrix) H = Σ JᵀJ, for the twist [ω, v] with rotations about the overlap centroid c.
The plan predicts it from the elements both stations see (rear face, ribs and the room): each
weighs with the points the sparser of the two puts on it (those are the correspondences), at its
centre and normal. Rotations are scaled by the overlap's RMS radius (the lever arm) so that both
blocks are in metres, exactly as :class:`~troughscan.registration.icp_result.IcpResult` does.

A pair is a registration link when

- its overlap is at least ``min_overlap`` of each station's points (0.05, the default of
  :func:`~troughscan.register_scans`, which ignores pairs below it), and
- λ_min/λ_max of the scaled Hessian is at least
  :data:`~troughscan.registration.icp.WEAK_CONSTRAINT_RATIO` (10⁻³): the ratio below which the ICP
  itself reports a weakly constrained direction (a bare trough slides along its axis). Using the
  ICP's own threshold, the plan refuses exactly the pairs whose registration would warn.

A station set registers when its links connect every station (the star and multi-view schemes
register along a spanning tree of overlapping pairs). Frame: world; metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..registration.icp import WEAK_CONSTRAINT_RATIO

#: Least overlap (fraction of each station's points) of a registration link; register_scans' default.
MIN_OVERLAP = 0.05


@dataclass(frozen=True)
class PairConstraint:
    """How well one pair's overlap constrains their relative pose.

    Attributes
    ----------
    overlap : float
        The smaller of the two stations' fractions of points in the overlap.
    eigenvalues : (6,) float64
        Of the scaled pose Hessian, ascending (correspondences).
    lever_arm : float
        RMS radius of the overlap about its centroid (m).
    """

    overlap: float
    eigenvalues: np.ndarray
    lever_arm: float

    @property
    def ratio(self) -> float:
        """λ_min / λ_max (1: isotropic, 0: a free direction)."""
        w = self.eigenvalues
        return float(w[0] / w[-1]) if w[-1] > 0 else 0.0

    def is_link(self, min_overlap: float = MIN_OVERLAP, min_ratio: float = WEAK_CONSTRAINT_RATIO) -> bool:
        return self.overlap >= min_overlap and self.ratio >= min_ratio


def pair_constraint(
    points_i: np.ndarray, points_j: np.ndarray, centre: np.ndarray, normal: np.ndarray
) -> PairConstraint:
    """The constraint of stations i and j from their expected points per element (``(E,)`` each),
    the elements' ``centre`` and ``normal`` ((E, 3), world)."""
    both = (points_i > 0) & (points_j > 0)
    w = np.minimum(points_i, points_j)[both]
    ti, tj = float(points_i.sum()), float(points_j.sum())
    overlap = min(float(points_i[both].sum()) / ti if ti else 0.0, float(points_j[both].sum()) / tj if tj else 0.0)
    if w.size == 0 or w.sum() <= 0:
        return PairConstraint(overlap, np.zeros(6), 0.0)
    p, n = centre[both], normal[both]
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    r = p - c
    lever = float(np.sqrt((w * np.einsum("ij,ij->i", r, r)).sum() / w.sum()))
    J = np.hstack([np.cross(r, n) / max(lever, 1e-9), n])
    H = (J * w[:, None]).T @ J
    return PairConstraint(overlap, np.linalg.eigvalsh(0.5 * (H + H.T)), lever)


def components(n: int, links) -> int:
    """Connected groups of ``n`` stations under the ``links`` ((i, j) pairs); 1: the set registers."""
    parent = list(range(n))

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in links:
        parent[root(i)] = root(j)
    return len({root(a) for a in range(n)})
