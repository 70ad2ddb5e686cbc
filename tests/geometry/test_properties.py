"""Property-based tests of the geometry kernels against brute force (hypothesis, deterministic).

``KdTree.query``, ``MeshIndex.closest_points`` and ``MeshIndex.cast_rays`` on small random
inputs — integer lattices (exact ties, duplicate points, degenerate triangles), random floats and
far offsets (1e6–1e15 m) — compared with a brute force over every point or triangle:

- the KD-tree bit for bit with numpy's float64 ``Σ (q − p)²`` (the tree computes exactly that),
  ties to the lowest index;
- closest points with exact rational arithmetic (``fractions.Fraction``: every float is a
  rational, so the brute force has no rounding at all). Tolerances come from float64's spacing
  at the coordinates' magnitude: the kernel rounds each coordinate of a closest point once or
  twice, so its distance may be off by a few ``np.spacing(|x|)``;
- ray casts with exact rationals too, robust to the watertight test's choice at shared edges.

The same kernels give the same bytes on 1 and 3 threads (a subprocess each, as the thread pool
is fixed per process).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from troughscan import Feature, InputError, KdTree, MeshIndex  # noqa: E402

SETTINGS = settings(
    derandomize=True,
    max_examples=40,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# Offsets of the whole scene: none, site coordinates, far (float64 spacing 0.125 m at 1e15).
OFFSETS = [0.0, 1e6, 1e10, 1e15]


def lattice(draw, n, lo, hi, step):
    """``n`` points on the lattice ``step·ℤ³`` within [lo, hi] (duplicates likely)."""
    k = int(round((hi - lo) / step))
    v = draw(st.lists(st.integers(0, k), min_size=3 * n, max_size=3 * n))
    return lo + step * np.array(v, dtype=np.float64).reshape(n, 3)


@st.composite
def clouds(draw):
    """(tree points, query points, offset): an integer lattice (ties, duplicates) or uniform
    floats, then a common far offset, sometimes with one far outlier."""
    n = draw(st.integers(1, 30))
    m = draw(st.integers(0, 12))
    kind = draw(st.sampled_from(["lattice", "float"]))
    if kind == "lattice":
        pts, q = lattice(draw, n, -3, 3, 1.0), lattice(draw, m, -4, 4, 0.5)
    else:
        seed = draw(st.integers(0, 2**32 - 1))
        rng = np.random.default_rng(seed)
        pts, q = rng.uniform(-3, 3, (n, 3)), rng.uniform(-4, 4, (m, 3))
    off = draw(st.sampled_from(OFFSETS))
    pts, q = pts + off, q + off
    if draw(st.booleans()):
        pts = np.concatenate([pts, [[1e15, -1e15, 1e15]]])
    return pts, q


def brute_knn(pts, q, k, max_distance):
    """Brute-force k nearest in float64 as the tree computes them: d² = (dx² + dy²) + dz²,
    stable by (d², index), within max_distance² inclusive; padded with inf / -1."""
    d = q[:, None, :] - pts[None, :, :]
    d2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
    dist = np.full((q.shape[0], k), np.inf)
    idx = np.full((q.shape[0], k), -1, dtype=np.int64)
    for j in range(q.shape[0]):
        order = np.lexsort((np.arange(pts.shape[0]), d2[j]))[:k]
        keep = order[d2[j, order] <= max_distance * max_distance]
        dist[j, : keep.size] = np.sqrt(d2[j, keep])
        idx[j, : keep.size] = keep
    return dist, idx


@SETTINGS
@given(clouds(), st.data())
def test_kdtree_query_is_the_brute_force_bit_for_bit(cloud, data):
    pts, q = cloud
    n = pts.shape[0]
    k = data.draw(st.integers(1, n))
    max_distance = data.draw(st.sampled_from([np.inf, 0.0, 0.5, 1.0, 2.5]))
    tree = KdTree(pts)
    d, i = tree.query(q, k=k, max_distance=max_distance)
    bd, bi = brute_knn(pts, q, k, max_distance)
    if k == 1:
        bd, bi = bd[:, 0], bi[:, 0]
    # Exact: the same float64 operations in the same order, ties to the lowest index.
    np.testing.assert_array_equal(i, bi)
    np.testing.assert_array_equal(d, bd)


def test_kdtree_refuses_what_it_cannot_answer():
    tree = KdTree(np.arange(30.0).reshape(10, 3))
    for k in (11, 10**8, 10**9, 2**63):
        with pytest.raises(InputError, match="k"):
            tree.query(np.zeros((5, 3)), k=k)
    with pytest.raises(InputError, match="points"):
        KdTree([[0.0, 2e150, 0.0]])
    with pytest.raises(InputError, match="points"):
        tree.query([[0.0, -2e150, 0.0]])


# --- exact closest points ------------------------------------------------------------------------

F = Fraction


def fvec(p):
    return [F(float(c)) for c in p]


def fsub(a, b):
    return [x - y for x, y in zip(a, b)]


def fdot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def fcross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def exact_segment(p, u, v):
    e = fsub(v, u)
    ee = fdot(e, e)
    s = F(0) if ee == 0 else min(F(1), max(F(0), fdot(fsub(p, u), e) / ee))
    q = [u[k] + s * e[k] for k in range(3)]
    return fdot(fsub(p, q), fsub(p, q)), q


def exact_closest(p, a, b, c):
    """Exact (squared distance, closest point, where) of triangle abc to p: the projection on
    the plane when it falls inside the closed triangle (a face point), else the nearest point
    of the three edges; a zero-area triangle by its edges only. ``where`` is "vertex", "edge" or
    "face" by the exact closest point."""
    n = fcross(fsub(b, a), fsub(c, a))
    nn = fdot(n, n)
    best = None
    if nn != 0:
        h = fdot(fsub(p, a), n) / nn
        q = [p[k] - h * n[k] for k in range(3)]
        signs = [fdot(fcross(fsub(y, x), fsub(q, x)), n) for x, y in ((a, b), (b, c), (c, a))]
        if all(s >= 0 for s in signs):
            best = (fdot(fsub(p, q), fsub(p, q)), q)
    if best is None:
        best = min((exact_segment(p, u, v) for u, v in ((a, b), (b, c), (c, a))), key=lambda r: r[0])
    q = best[1]
    if any(q == x for x in (a, b, c)):
        where = "vertex"
    elif nn != 0 and any(fdot(fcross(fsub(y, x), fsub(q, x)), n) == 0 for x, y in ((a, b), (b, c), (c, a))):
        where = "edge"
    elif nn == 0:
        where = "edge"
    else:
        where = "face"
    return best[0], q, where


@st.composite
def lattice_meshes(draw):
    """A small triangle soup on an integer lattice: shared vertices and edges, duplicate and
    reversed triangles, zero-area ones (repeated or collinear corners); queries on the
    half-integer lattice (exact ties); a common far offset."""
    nv = draw(st.integers(3, 8))
    v = lattice(draw, nv, -2, 2, 1.0)
    nt = draw(st.integers(1, 10))
    tris = np.array(draw(st.lists(st.integers(0, nv - 1), min_size=3 * nt, max_size=3 * nt))).reshape(nt, 3)
    if draw(st.booleans()):  # a duplicate of a triangle, reversed
        tris = np.concatenate([tris, tris[:1, ::-1]])
    m = draw(st.integers(1, 10))
    q = lattice(draw, m, -3, 3, 0.5)
    off = draw(st.sampled_from(OFFSETS))
    return v + off, tris, q + off, off


def closest_tolerance(off):
    """|error| of a kernel distance or closest-point coordinate: the closest point is u + s·e with
    small s·e, so its final sum rounds each coordinate by ≤ ½ float64 spacing at |coordinate|;
    p − q then holds that error, ≤ √3/2 spacing in length: 4 spacings bound it with margin. 1e-12 m
    covers the rounding of the small terms near the origin."""
    return 4 * np.spacing(max(off, 8.0)) + 1e-12


@SETTINGS
@given(lattice_meshes())
def test_closest_points_are_the_exact_minimum_with_ties_to_the_lowest_index(mesh):
    v, tris, q, off = mesh
    res = MeshIndex(v, tris).closest_points(q)
    tol = closest_tolerance(off)
    V = [fvec(x) for x in v]
    for j in range(q.shape[0]):
        p = fvec(q[j])
        exact = [exact_closest(p, V[t[0]], V[t[1]], V[t[2]]) for t in tris]
        d2 = [e[0] for e in exact]
        best = min(d2)
        dmin = float(best) ** 0.5
        r = int(res.triangle[j])
        assert r >= 0
        # The distance is the exact minimum (to rounding), and the reported triangle is at it.
        assert abs(abs(res.signed_distance[j]) - dmin) <= tol, (j, res.signed_distance[j], dmin)
        assert abs(float(d2[r]) ** 0.5 - dmin) <= 2 * tol
        # The point is that triangle's exact closest point.
        np.testing.assert_allclose(res.points[j], [float(c) for c in exact[r][1]], rtol=0, atol=tol)
        # Ties at a shared feature (the same closest point, the same distance): the lowest index.
        shared = [t for t in range(len(tris)) if d2[t] == d2[r] and exact[t][1] == exact[r][1]]
        assert r == min(shared), (j, r, shared)
        # Exactly tied elsewhere too when off the float64 grid no rounding can reorder them.
        if off == 0.0:
            assert d2[r] == best
        # Feature and sign where they are defined.
        where = exact[r][2]
        assert Feature(int(res.feature[j])).name.lower() == where, (j, where, res.feature[j])
        if where == "face" and dmin > tol:
            a, b, c = (V[k] for k in tris[r])
            side = fdot(fsub(p, a), fcross(fsub(b, a), fsub(c, a)))
            assert np.sign(res.signed_distance[j]) == np.sign(float(side))


@settings(SETTINGS, max_examples=25)  # (exact rationals of random floats are slow)
@given(st.integers(0, 2**32 - 1), st.sampled_from(OFFSETS[:3]))
def test_closest_points_on_random_float_meshes(seed, off):
    rng = np.random.default_rng(seed)
    nv, nt = rng.integers(3, 12), rng.integers(1, 12)
    v = rng.uniform(-1, 1, (nv, 3))
    tris = rng.integers(0, nv, (nt, 3))
    if rng.random() < 0.5:  # a sliver: a corner moved 1e-14 of the edge off its opposite edge
        a, b = v[tris[0, 0]], v[tris[0, 1]]
        v = np.concatenate([v, [0.5 * (a + b) + 1e-14 * np.linalg.norm(b - a) * np.array([0.0, 0.0, 1.0])]])
        tris[0, 2] = nv
    q = rng.uniform(-1.5, 1.5, (6, 3))
    res = MeshIndex(v + off, tris).closest_points(q + off)
    V = [fvec(x) for x in v + off]
    tol = closest_tolerance(off) + 1e-13
    for j in range(q.shape[0]):
        p = fvec(q[j] + off)
        d = [float(exact_closest(p, V[t[0]], V[t[1]], V[t[2]])[0]) ** 0.5 for t in tris]
        assert abs(abs(res.signed_distance[j]) - min(d)) <= tol
        gap = sorted(d)[1] - min(d) if len(d) > 1 else np.inf
        if gap > 2 * tol:
            assert res.triangle[j] == int(np.argmin(d))


def test_a_point_on_a_sliver_is_on_the_surface():
    # The case: a sliver (relative altitude 1e-14) carries the surface where a point lies;
    # the next triangle is 8.38 m away. cast_rays hits the sliver; closest_points must see it too.
    v = np.array([[0, 0, 0], [10, 0, 0], [5, 1e-13, 0], [0, 0, 8.38], [1, 0, 8.38], [0, 1, 8.38]], float)
    idx = MeshIndex(v, [[0, 1, 2], [3, 4, 5]])
    hit = idx.cast_rays([[5.0, 0.5e-13, 1.0]], [[0.0, 0.0, -1.0]])
    assert hit.triangle[0] == 0 and abs(hit.t[0] - 1.0) < 1e-12
    res = idx.closest_points([[5.0, 0.0, 0.0], [5.0, 0.0, 0.3]])
    assert res.triangle.tolist() == [0, 0]
    np.testing.assert_allclose(res.distance, [0.0, 0.3], atol=1e-12)


# --- ray casting ---------------------------------------------------------------------------------


def exact_ray(o, d, a, b, c):
    """Exact (t, strictly inside) of the ray o + t·d against the closed triangle abc (double
    sided), or None: Cramer's rule in rationals."""
    e1, e2 = fsub(b, a), fsub(c, a)
    pv = fcross(d, e2)
    det = fdot(e1, pv)
    if det == 0:
        return None
    s = fsub(o, a)
    u = fdot(s, pv) / det
    qv = fcross(s, e1)
    w = fdot(d, qv) / det
    t = fdot(e2, qv) / det
    if u < 0 or w < 0 or u + w > 1 or t <= 0:
        return None
    return t, (u > 0 and w > 0 and u + w < 1)


@SETTINGS
@given(lattice_meshes(), st.integers(0, 2**32 - 1), st.sampled_from([np.inf, 2.0, 5.0]))
def test_cast_rays_match_the_exact_nearest_hit(mesh, seed, t_max):
    v, tris, _, off = mesh
    if off > 1e6:  # the watertight test's own rounding at 1e10+ m is beyond a meaningful check
        off = 0.0
        v = v - v.min()
    rng = np.random.default_rng(seed)
    n = 16
    # Half from lattice points along lattice directions (through vertices and edges), half random.
    o = np.concatenate([np.round(rng.uniform(-3, 3, (n // 2, 3)) * 2) / 2, rng.uniform(-3, 3, (n // 2, 3))]) + off
    d = np.concatenate([rng.integers(-2, 3, (n // 2, 3)).astype(float), rng.normal(size=(n // 2, 3))])
    d[np.all(d == 0, axis=1)] = [0.0, 0.0, 1.0]
    hits = MeshIndex(v, tris).cast_rays(o, d, t_max=t_max)
    V = [fvec(x) for x in v]
    tol = 1e-9 * (1 + np.abs(o).max())
    for j in range(n):
        oj, dj = fvec(o[j]), fvec(d[j])
        found = [exact_ray(oj, dj, V[t[0]], V[t[1]], V[t[2]]) for t in tris]
        closed = [(float(f[0]), t) for t, f in enumerate(found) if f is not None and float(f[0]) < t_max]
        inner = [tt for tt, t in closed if found[t][1]]
        r = int(hits.triangle[j])
        if r < 0:
            # A miss only when nothing is hit inside a triangle (edges may go to a neighbour).
            assert not inner, (j, inner)
            continue
        tr = hits.t[j]
        assert found[r] is not None and abs(float(found[r][0]) - tr) <= tol, (j, r, tr, found[r])
        assert tr < t_max
        # The nearest: no triangle is hit inside closer.
        assert all(tt >= tr - tol for tt in inner), (j, tr, inner)


def test_cast_rays_refuses_nan_t_max():
    idx = MeshIndex(np.eye(3), [[0, 1, 2]])
    for bad in (np.nan, 0.0, -1.0, "far"):
        with pytest.raises(InputError, match="t_max"):
            idx.cast_rays(np.zeros((1, 3)), np.ones((1, 3)), t_max=bad)


# --- threads -------------------------------------------------------------------------------------

_THREADS_SCRIPT = r"""
import hashlib, sys, numpy as np
from troughscan import KdTree, MeshIndex
rng = np.random.default_rng(7)
# enough queries for several parallel chunks (KD-tree: 4096 per task; closest points: 1024)
pts = np.concatenate([rng.integers(-20, 20, (10000, 3)).astype(float), [[1e15, 0.0, 0.0]]])
q = rng.integers(-40, 40, (12000, 3)) / 2.0
h = hashlib.sha256()
for k in (1, 5):
    for a in KdTree(pts).query(q, k=k, max_distance=3.0):
        h.update(np.ascontiguousarray(a).tobytes())
v = rng.integers(-5, 5, (60, 3)).astype(float)
tris = rng.integers(0, 60, (200, 3))
idx = MeshIndex(v, tris)
r = idx.closest_points(q / 4.0)
for a in (r.points, r.triangle, r.signed_distance, r.feature, r.boundary):
    h.update(np.ascontiguousarray(a).tobytes())
hits = idx.cast_rays(q / 4.0, np.tile([0.3, -0.2, 1.0], (q.shape[0], 1)))
for a in (hits.t, hits.triangle, hits.normal):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_results_do_not_depend_on_the_number_of_threads():
    digests = []
    for threads in ("1", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run(
            [sys.executable, "-c", _THREADS_SCRIPT], env=env, capture_output=True, text=True, timeout=120, check=True
        )
        digests.append(out.stdout.strip())
    assert digests[0] == digests[1] and len(digests[0]) == len(hashlib.sha256().hexdigest())
