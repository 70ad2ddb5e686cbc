"""Which candidate sees which element, at what range and incidence, with how many points.

A candidate sees an element when the ray from the scanner centre to the element's centre reaches
that element first (:meth:`MeshIndex.cast_rays` against the whole scene, the one the simulator
casts against: mirror faces occlude although they return nothing), within the scanner's range
(``min_range``…``max_range``), inside its vertical field (a level scanner: elevation
``asin(d_y/R)`` within ``elevation_range``; 360° horizontally), on the element's air side and at an
incidence the scanner still returns (≤ ``max_incidence_deg``, the kernel's own cut).

Points per element: the grid's pixel covers the solid angle Δ²·cos(elevation) (Δ the angular step),
the element A·cos θ / R², so a station puts n = A cos θ / (R² Δ² cos el) points on it. Each seen
pair also carries its predicted normal noise (:func:`~.noise.normal_sigma`).

Frame: world (collector); metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import MeshIndex
from ..scanner.instrument import FULL_ELEVATION_RANGE, Scanner
from .candidates import Candidates
from .elements import SurfaceElements
from .noise import normal_sigma

#: Rays cast per batch (bounds the memory of one batch to ~0.5 GB).
RAYS_PER_BATCH = 4_000_000


@dataclass(frozen=True)
class Visibility:
    """The seen (candidate, element) pairs, sorted by candidate.

    Attributes
    ----------
    candidate, element : (P,) int64
    range : (P,) float64
        Scanner centre to element centre (m).
    incidence : (P,) float64
        Angle between the beam and the element normal (rad).
    elevation : (P,) float64
        Beam elevation above the horizontal (rad).
    points : (P,) float64
        Expected points of the candidate's scan on the element.
    sigma : (P,) float64
        Predicted spread of those points along the normal (m).
    """

    candidate: np.ndarray
    element: np.ndarray
    range: np.ndarray
    incidence: np.ndarray
    elevation: np.ndarray
    points: np.ndarray
    sigma: np.ndarray

    def __len__(self) -> int:
        return int(self.candidate.shape[0])

    def dense(self, n_candidates: int, n_elements: int, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """``values`` per pair as a ``(n_candidates, n_elements)`` float64 array (``fill`` where unseen)."""
        out = np.full((n_candidates, n_elements), fill, dtype=np.float64)
        out[self.candidate, self.element] = values
        return out


def visibility(candidates: Candidates, elements: SurfaceElements, index: MeshIndex, scanner: Scanner) -> Visibility:
    """The pairs each candidate of ``candidates`` sees among ``elements`` of the scene ``index`` with
    ``scanner`` (its range, field, incidence cut and grid step)."""
    er = scanner.errors
    lo_el, hi_el = (math.radians(v) for v in (scanner.elevation_range or FULL_ELEVATION_RANGE))
    max_inc = math.radians(er.max_incidence_deg)
    step = math.radians(scanner.step_deg)
    per_batch = max(1, RAYS_PER_BATCH // max(1, len(elements)))
    out: dict[str, list] = {k: [] for k in ("candidate", "element", "range", "incidence", "elevation")}
    for k0 in range(0, len(candidates), per_batch):
        ks, es, ds = [], [], []
        for k in range(k0, min(len(candidates), k0 + per_batch)):
            d = elements.centre - candidates.origin[k]
            R = np.sqrt(np.einsum("ij,ij->i", d, d))
            cos_inc = -np.einsum("ij,ij->i", d, elements.normal) / R
            el = np.arcsin(np.clip(d[:, 1] / R, -1.0, 1.0))
            ok = (R >= er.min_range) & (R <= er.max_range) & (cos_inc >= math.cos(max_inc))
            ok &= (el >= lo_el) & (el <= hi_el)
            e = np.flatnonzero(ok)
            ks.append(np.full(e.size, k, dtype=np.int64))
            es.append(e)
            ds.append(d[e])
        k_arr, e_arr, d_arr = np.concatenate(ks), np.concatenate(es), np.concatenate(ds)
        if not k_arr.size:
            continue
        hits = index.cast_rays(candidates.origin[k_arr], d_arr, t_max=1.0 + 1e-6)
        seen = hits.triangle == elements.triangle[e_arr]
        k_arr, e_arr, d_arr = k_arr[seen], e_arr[seen], d_arr[seen]
        R = np.sqrt(np.einsum("ij,ij->i", d_arr, d_arr))
        cos_inc = np.clip(-np.einsum("ij,ij->i", d_arr, elements.normal[e_arr]) / R, -1.0, 1.0)
        out["candidate"].append(k_arr)
        out["element"].append(e_arr)
        out["range"].append(R)
        out["incidence"].append(np.arccos(cos_inc))
        out["elevation"].append(np.arcsin(np.clip(d_arr[:, 1] / R, -1.0, 1.0)))
    cols = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in out.items()}
    cols["candidate"] = cols["candidate"].astype(np.int64)
    cols["element"] = cols["element"].astype(np.int64)
    inc, R, el = cols["incidence"], cols["range"], cols["elevation"]
    points = elements.area[cols["element"]] * np.cos(inc) / (R**2 * step**2 * np.maximum(np.cos(el), 1e-6))
    sigma = normal_sigma(scanner, elements.part[cols["element"]], inc, R)
    return Visibility(points=points, sigma=sigma, **cols)
