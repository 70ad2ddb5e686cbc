"""The predicted specular bias of a plan: per station and element, of the merged cloud, and of each strip's Δx.

Partially specular metal (the rear face, the ribs) returns a biased range near normal incidence:
within the material's ``half_angle`` the kernel adds ``bias·(1 − θ/half_angle)`` (and a σ the
spread already counts, :mod:`.noise`) to the range (:class:`~troughscan.scanner.instrument.Specular`,
the parameters read from the scanner's materials, the formula of
``rust/troughscan-core/src/scanner/physics.rs``). The cone is small (2° for the paper's metal)
beside an element (10–20 cm, several degrees of beam and of normal across it at 3–6 m; the rear
face's normal turns by 1/(2f) rad per metre across), so an element's bias is the mean of the
formula over ``SUBDIVISIONS``² equal-area sub-triangles, each with the beam from the station and
the *surface's* normal there (the design parabola's for the rear face, the triangle's for flat
parts). A near-normal return moves the point along the beam, ≈ along the normal: the bias is
counted along the normal, positive into the material (away from the scanner).

Merged cloud: the element's points average, so its bias is the point-weighted mean
``Σ n_s b_s / Σ n_s``. Strip Δx: the paper's strip fit (:func:`~troughscan.focus.strips.strip_focus`,
the orthogonal fit of ``x = a y² + b y + c`` to the 5 cm strip's rear points, focus
``F = (1 − b² + 4ac)/(4a)``) linearised about the design (a = 1/(4f), b = c = 0): with the strip's
points per element N_e (every station's, the strip's share of the element), a normal offset β_e
of those points moves the parameters by ``δθ = A⁻¹ Σ N_e β_e j_e`` (``j_e = |n_x|(y², y, 1)``,
``A = Σ N_e j_e j_eᵀ``) and the focus by ``δF = δc − 4f² δa``; the same sums with the points'
normal σ give the strip's noise σ_F (``σ_F² = gᵀA⁻¹BA⁻¹g``, ``B = Σ N_e σ_e² j_e j_eᵀ``,
``g = (−4f², 0, 1)``). The sums add over stations (:func:`strip_sums` per station,
:func:`strip_solve` of a set's total), which lets the selection try every candidate at once. Metres;
collector frame (x optical axis, y up, z along).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.parts import Part
from ..scanner.instrument import Scanner

#: Sub-triangles per side of an element for the bias (SUBDIVISIONS² equal-area samples).
SUBDIVISIONS = 6


def _subtriangle_barycentrics(m: int) -> np.ndarray:
    """(m², 3) barycentric centroids of the m² equal sub-triangles of a triangle."""
    out = []
    for i in range(m):
        for j in range(m - i):
            out.append(((i + 1 / 3) / m, (j + 1 / 3) / m))
            if i + j <= m - 2:
                out.append(((i + 2 / 3) / m, (j + 2 / 3) / m))
    uv = np.array(out)
    return np.column_stack([1.0 - uv.sum(axis=1), uv])


def surface_normals(points: np.ndarray, part: np.ndarray, face_normal: np.ndarray, focal_length: float) -> np.ndarray:
    """Unit normals (into the air) at ``points`` (…, 3) on elements of ``part`` with flat ``face_normal``:
    the design parabola's on the rear face (``(−1, y/(2f), 0)`` normalised, turned to the face
    normal's side), the face normal elsewhere."""
    n = np.broadcast_to(face_normal, points.shape).copy()
    rear = np.broadcast_to(np.asarray(part) == int(Part.REAR), points.shape[:-1])
    if rear.any():
        y = points[..., 1][rear]
        p = np.stack([-np.ones_like(y), y / (2.0 * focal_length), np.zeros_like(y)], axis=-1)
        p /= np.linalg.norm(p, axis=-1, keepdims=True)
        side = np.sign(np.einsum("ij,ij->i", p, n[rear]))
        n[rear] = p * np.where(side == 0, 1.0, side)[:, None]
    return n


def station_bias(scanner: Scanner, elements, vis, origins: np.ndarray, focal_length: float) -> np.ndarray:
    """(P,) predicted mean specular bias (m, along the normal into the material) of each seen pair
    of ``vis`` (:class:`~.visibility.Visibility`; its candidates at ``origins``, (K, 3) m) on
    ``elements``; 0 where the part has no specular artefacts or the pair's incidence stays outside
    the cone everywhere on the element."""
    return specular_views(scanner, elements, vis, origins, focal_length)[0]


def specular_views(scanner: Scanner, elements, vis, origins: np.ndarray, focal_length: float):
    """Per seen pair of ``vis``: the mean specular bias (m, see :func:`station_bias`) and the
    fraction of the element's area the station sees within the cone (its points flagged
    ``SPECULAR`` by the simulator); both (P,) float64."""
    out, frac = np.zeros(len(vis)), np.zeros(len(vis))
    if not scanner.errors.specular or not len(vis):
        return out, frac
    bary = _subtriangle_barycentrics(SUBDIVISIONS)
    e_all = vis.element
    reach = np.linalg.norm(elements.corners - elements.centre[:, None, :], axis=2).max(axis=1)
    for p in np.unique(elements.part[e_all]):
        sp = scanner.materials[Part(int(p))].specular
        if sp is None or sp.bias == 0.0:
            continue
        half = math.radians(sp.half_angle_deg)
        L = reach[e_all]
        # The element's incidences span at most its angular size from the station plus the turn of
        # the rear face's normal across it (1/(2f) rad per metre at most): only those pairs can reach the cone.
        margin = np.arctan(L / vis.range) + (L / (2.0 * focal_length) if int(p) == int(Part.REAR) else 0.0)
        sel = np.flatnonzero((elements.part[e_all] == p) & (vis.incidence < half + margin))
        if not sel.size:
            continue
        e = e_all[sel]
        pts = np.einsum("sk,ekd->esd", bary, elements.corners[e])  # (P', S, 3)
        nrm = surface_normals(pts, np.full(pts.shape[:2], p), elements.normal[e][:, None, :], focal_length)
        origin = np.asarray(origins, dtype=np.float64)[vis.candidate[sel]][:, None, :]
        d = pts - origin
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        theta = np.arccos(np.clip(-np.einsum("esd,esd->es", d, nrm), -1.0, 1.0))
        b = sp.bias * np.clip(1.0 - theta / half, 0.0, None) * np.cos(theta)
        out[sel] = b.mean(axis=1)
        frac[sel] = (theta < half).mean(axis=1)
    return out, frac


def merged_bias(points: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(E,) point-weighted mean bias of the merged cloud per element from ``points`` and ``bias``
    ((S, E) per station); NaN where no station sees the element."""
    n = np.asarray(points, dtype=np.float64)
    total = n.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (n * np.asarray(bias, dtype=np.float64)).sum(axis=0) / total
    return np.where(total > 0, out, np.nan)


def strip_sums(
    points: np.ndarray,
    bias: np.ndarray,
    sigma: np.ndarray,
    elements,
    focal_length: float,
    z,
    width: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each station's share of the linearised strip fit's sums (see the module notes) for the strips
    centred at ``z`` (m, ``width`` wide), from its ``points``, ``bias`` and ``sigma`` ((S, E) each, m)
    on ``elements``. The sums add over stations, so a station set's are the sum of its stations'.

    Returns
    -------
    A, B : (S, T, 3, 3) float64
        ``Σ_e N_e j_e j_eᵀ`` and ``Σ_e N_e σ_e² j_e j_eᵀ`` (N_e: the station's points in the strip on
        rear element e, σ_e their normal σ).
    r : (S, T, 3) float64
        ``Σ_e N_e β_e j_e`` (β_e the station's specular bias on e).
    """
    z = np.atleast_1d(np.asarray(z, dtype=np.float64))
    rear = np.flatnonzero(elements.rear)
    cz = elements.corners[rear][:, :, 2]
    lo, hi = cz.min(axis=1), cz.max(axis=1)
    y = elements.centre[rear, 1]
    nx = 1.0 / np.sqrt(1.0 + (y / (2.0 * focal_length)) ** 2)
    J = nx[:, None] * np.column_stack([y**2, y, np.ones_like(y)])
    n = np.asarray(points, dtype=np.float64)[:, rear]
    nb = n * np.asarray(bias, dtype=np.float64)[:, rear]
    nv = n * np.asarray(sigma, dtype=np.float64)[:, rear] ** 2
    S = n.shape[0]
    A, B, r = np.zeros((S, z.size, 3, 3)), np.zeros((S, z.size, 3, 3)), np.zeros((S, z.size, 3))
    for k, zk in enumerate(z):
        inside = np.flatnonzero((lo <= zk) & (hi >= zk))
        # The strip's share of an element's points: its width over the element's extent along z.
        share = np.minimum(1.0, width / np.maximum(hi[inside] - lo[inside], 1e-12))
        Jk = J[inside]
        JJ = Jk[:, :, None] * Jk[:, None, :]
        A[:, k] = np.einsum("se,eij->sij", n[:, inside] * share, JJ)
        B[:, k] = np.einsum("se,eij->sij", nv[:, inside] * share, JJ)
        r[:, k] = (nb[:, inside] * share) @ Jk
    return A, B, r


def strip_solve(A: np.ndarray, B: np.ndarray, r: np.ndarray, focal_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Predicted bias and noise σ (m) of each strip's focus from the summed :func:`strip_sums`
    (``A``, ``B`` (…, 3, 3), ``r`` (…, 3); any leading shape): ``δF = gᵀA⁻¹r`` and
    ``σ_F² = gᵀA⁻¹BA⁻¹g`` with ``g = (−4f², 0, 1)``. NaN where the strip's points cannot fix the
    three parameters (A singular to 1e12: fewer than three rows of elements seen)."""
    A, B, r = (np.asarray(x, dtype=np.float64) for x in (A, B, r))
    lead = A.shape[:-2]
    A, B, r = A.reshape(-1, 3, 3), B.reshape(-1, 3, 3), r.reshape(-1, 3)
    ok = np.isfinite(A).all(axis=(1, 2)) & (np.abs(A).sum(axis=(1, 2)) > 0)
    ok[ok] = np.linalg.cond(A[ok]) <= 1e12
    grad = np.array([-4.0 * focal_length**2, 0.0, 1.0])
    out_b, out_s = np.full(A.shape[0], np.nan), np.full(A.shape[0], np.nan)
    if ok.any():
        g = np.linalg.solve(A[ok], np.broadcast_to(grad, (int(ok.sum()), 3))[..., None])[..., 0]  # A⁻¹g (A symmetric)
        out_b[ok] = np.einsum("ti,ti->t", g, r[ok])
        out_s[ok] = np.sqrt(np.maximum(np.einsum("ti,tij,tj->t", g, B[ok], g), 0.0))
    return out_b.reshape(lead), out_s.reshape(lead)


def strip_delta_x(
    points: np.ndarray,
    bias: np.ndarray,
    sigma: np.ndarray,
    elements,
    focal_length: float,
    z,
    width: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted bias and noise σ (m) of the focus of the strips centred at ``z`` (m, ``width`` wide)
    from the stations' ``points``, ``bias`` and ``sigma`` ((S, E) each) on ``elements`` (see the
    module notes): :func:`strip_solve` of the stations' summed :func:`strip_sums`. NaN where a
    strip is not seen enough for the three-parameter fit."""
    A, B, r = strip_sums(points, bias, sigma, elements, focal_length, z, width)
    return strip_solve(A.sum(axis=0), B.sum(axis=0), r.sum(axis=0), focal_length)
