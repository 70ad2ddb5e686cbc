"""Which scans overlap, and the order the star registers them in (paper §3.2.1).

The overlap of scan i on scan j is the fraction of i's sample lying within 5 cm of j at the
approximate poses. The star scheme registers every scan onto the reference when they overlap
enough, the others onto their best-overlapping neighbour already placed (a maximum-overlap
spanning tree); the multi-view refinement uses each scan's best-overlapping neighbours.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConvergenceError
from ..geometry.transforms import invert


def overlap_graph(prep: list, poses: list, probe: int = 4000, radius: float = 0.05) -> np.ndarray:
    """``(n, n)``: fraction of each scan's sample that lies within ``radius`` (m) of every other scan."""
    n = len(prep)
    ov = np.zeros((n, n))
    for i in range(n):
        s = prep[i].source
        s = s[:: max(1, s.shape[0] // probe)]
        for j in range(n):
            if i == j:
                continue
            M = invert(poses[j]) @ poses[i]
            d = prep[j].target.distances(s, M, radius)
            ov[i, j] = float(np.isfinite(d).mean())
    return ov


def spanning_parents(ov: np.ndarray, reference: int, min_overlap: float) -> dict:
    """Maximum-overlap spanning tree rooted at the reference (Prim): scan → scan it registers onto.
    Scans overlapping the reference directly (≥ ``min_overlap``) register onto it (the star)."""
    n = ov.shape[0]
    sym = np.minimum(ov, ov.T)
    parent = {}
    placed = {reference}
    for k in range(n):
        if k != reference and sym[k, reference] >= min_overlap:
            parent[k] = reference
            placed.add(k)
    while len(placed) < n:
        best = (-1.0, None, None)
        for k in range(n):
            if k in placed:
                continue
            for p in placed:
                if sym[k, p] > best[0]:
                    best = (sym[k, p], k, p)
        o, k, p = best
        if o < min_overlap:
            missing = sorted(set(range(n)) - placed)
            raise ConvergenceError(
                f"scans {missing} overlap no placed scan (best overlap {o:.3f} < "
                f"min_overlap={min_overlap}); check their approximate poses",
                iterations=0,
                fitness=float(o),
                inlier_rmse=float("nan"),
            )
        parent[k] = p
        placed.add(k)
    return parent


def breadth_first_order(parent: dict, reference: int) -> list:
    """The scans of the spanning tree breadth-first from the reference: a parent comes before its
    children (the reference itself is not listed)."""
    order = []
    frontier = [reference]
    while frontier:
        nxt = []
        for p in frontier:
            for k in sorted(c for c, q in parent.items() if q == p):
                order.append(k)
                nxt.append(k)
        frontier = nxt
    return order


def overlap_edges(ov: np.ndarray, min_overlap: float) -> list:
    """``[(i, j, overlap of i on j)]`` of every pair overlapping at least ``min_overlap`` both ways."""
    n = ov.shape[0]
    return [
        (i, j, float(ov[i, j])) for i in range(n) for j in range(n) if i != j and min(ov[i, j], ov[j, i]) >= min_overlap
    ]


def multiview_pairs(ov: np.ndarray, parent: dict, reference: int, min_overlap: float, max_neighbours: int) -> list:
    """Directed pairs ``(i, j)`` (i's points against j's surface) of the multi-view refinement:
    each scan with its ``max_neighbours`` best-overlapping others and the reference, plus the
    spanning tree; both directions of every pair, sorted."""
    n = ov.shape[0]
    sym = np.minimum(ov, ov.T)
    pairs = set()
    for i in range(n):
        cand = [j for j in np.argsort(-sym[i]) if j != i and sym[i, j] >= min_overlap][: int(max_neighbours)]
        if reference != i and sym[i, reference] >= min_overlap:
            cand.append(reference)
        for j in cand:
            pairs.add((min(i, j), max(i, j)))
    pairs |= {(min(k, p), max(k, p)) for k, p in parent.items()}
    return sorted([(i, j) for i, j in pairs] + [(j, i) for i, j in pairs])
