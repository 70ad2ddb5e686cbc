"""MeshIndex.closest_points against an independent brute-force computation."""

import os
import subprocess
import sys

import numpy as np
import pytest

from troughscan import Feature, InputError, MeshIndex, TriangleMesh


def folded_sheet(n=5, seed=0):
    """An open, consistently oriented surface with smooth, concave and convex features: a bumpy
    height field over [0,1]² (normals +z) with a wall folded down along x = 1."""
    rng = np.random.default_rng(seed)
    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    Z = 0.08 * rng.standard_normal(X.shape)
    Z[:, -1] = 0.0
    top = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    wall = np.column_stack([np.full(n + 1, 1.0), xs, np.full(n + 1, -0.6)])
    V = np.concatenate([top, wall])
    w = n + 1
    T = []
    for j in range(n):
        for i in range(n):
            a = j * w + i
            T += [(a, a + 1, a + w + 1), (a, a + w + 1, a + w)]
    base = w * w
    for j in range(n):  # wall below the x = 1 rim, normal +x, continuing the top's orientation
        a, b = j * w + n, (j + 1) * w + n
        c, d = base + j, base + j + 1
        T += [(a, c, d), (a, d, b)]
    return TriangleMesh(V, np.array(T))


def brute_force(mesh, points):
    """Closest point, distance and feature by brute force: for every triangle, the projection on
    its plane if it falls inside (feature face), else the nearest point of its three segments
    (edge, or vertex at a segment end)."""
    V, T = mesh.vertices, mesh.triangles
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    N = np.cross(B - A, C - A)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    out_d = np.full(len(points), np.inf)
    out_c = np.zeros_like(points)
    out_f = np.zeros(len(points), dtype=int)
    for k, p in enumerate(points):
        q = p - np.einsum("ij,ij->i", p - A, N)[:, None] * N
        inside = np.ones(len(T), dtype=bool)
        for U, W in ((A, B), (B, C), (C, A)):
            inside &= np.einsum("ij,ij->i", np.cross(W - U, q - U), N) > 0
        cands = [(q[inside], np.zeros(inside.sum(), int))]
        for U, W in ((A, B), (B, C), (C, A)):
            e = W - U
            s = np.clip(np.einsum("ij,ij->i", p - U, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
            cands.append((U + s[:, None] * e, np.where((s > 0) & (s < 1), 1, 2)))
        pts = np.concatenate([c for c, _ in cands])
        feat = np.concatenate([f for _, f in cands])
        d = np.linalg.norm(pts - p, axis=1)
        i = np.argmin(d)
        out_d[k], out_c[k], out_f[k] = d[i], pts[i], feat[i]
    return out_c, out_d, out_f


@pytest.fixture(scope="module")
def sheet():
    return folded_sheet()


def test_closest_points_match_brute_force_including_edges_and_vertices(sheet):
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(-0.3, 1.5, 1500), rng.uniform(-0.3, 1.3, 1500), rng.uniform(-0.9, 0.4, 1500)])
    # Points just off vertices and edge midpoints, pushed outward: their nearest feature is the
    # vertex or the edge itself on convex spots.
    V, T = sheet.vertices, sheet.triangles
    mids = 0.5 * (V[T[:, 0]] + V[T[:, 1]])
    P = np.concatenate([P, V + rng.normal(0, 0.03, V.shape), mids + rng.normal(0, 0.03, mids.shape)])
    res = MeshIndex(V, T).closest_points(P)
    c, d, f = brute_force(sheet, P)
    assert np.max(np.abs(np.abs(res.signed_distance) - d)) < 1e-9
    assert np.max(np.linalg.norm(res.points - c, axis=1)) < 1e-9
    # Features agree wherever the brute force is not at a tie between a face and its own rim.
    counts = np.bincount(res.feature, minlength=3)
    assert counts.min() > 100, counts
    agree = res.feature == f
    assert agree.mean() > 0.99
    # Where they disagree the point is within rounding of the feature border.
    bad = ~agree
    assert np.all(np.abs(np.abs(res.signed_distance[bad]) - d[bad]) < 1e-12)


def test_sign_follows_the_oriented_normal(sheet):
    """Above the height field is the + side (normals up), below −; the wall continues the
    orientation (+ toward +x). Checked independently by the vertical side test."""
    rng = np.random.default_rng(2)
    n = 4000
    P = np.column_stack([rng.uniform(0.02, 0.98, n), rng.uniform(0.02, 0.98, n), rng.uniform(-0.25, 0.25, n)])
    idx = sheet.index()
    res = idx.closest_points(P)
    # Height of the piecewise-linear field below each point: a vertical ray cast.
    hits_up = idx.cast_rays(P, np.tile([0.0, 0.0, 1.0], (n, 1)))
    hits_dn = idx.cast_rays(P, np.tile([0.0, 0.0, -1.0], (n, 1)))
    # Nearest along the vertical decides which side of the graph the point is on.
    above = hits_dn.t < hits_up.t
    ok = ~res.boundary & (np.minimum(hits_dn.t, hits_up.t) > 1e-9)
    assert ok.sum() > 3000
    assert np.all((res.signed_distance[ok] > 0) == above[ok])
    # Edge and vertex features are among the signed points (the pseudo-normals are exercised).
    assert np.sum(ok & (res.feature != Feature.FACE)) > 200


def test_boundary_projections_are_flagged(sheet):
    P = np.array([[-0.5, 0.5, 0.0], [0.47, 0.55, 0.3], [0.5, -0.4, 0.0]])
    res = sheet.index().closest_points(P)
    assert res.boundary.tolist() == [True, False, True]


def test_max_distance(sheet):
    P = np.array([[0.5, 0.5, 5.0], [0.5, 0.5, 0.5]])
    res = sheet.index().closest_points(P, max_distance=1.0)
    assert res.triangle[0] == -1 and np.isnan(res.signed_distance[0]) and np.isnan(res.points[0]).all()
    assert res.feature[0] == Feature.NONE and not res.found[0]
    assert res.triangle[1] >= 0 and 0.3 < res.signed_distance[1] < 0.7
    with pytest.raises(InputError, match="max_distance"):
        sheet.index().closest_points(P, max_distance=-1.0)


def test_bad_points(sheet):
    with pytest.raises(InputError, match="points"):
        sheet.index().closest_points(np.zeros((3, 2)))
    with pytest.raises(InputError, match="NaN"):
        sheet.index().closest_points(np.array([[0.0, np.nan, 0.0]]))
    assert sheet.index().closest_points(np.zeros((0, 3))).triangle.shape == (0,)


def test_degenerate_triangles_count_by_their_edges():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0], [3, 3, 0]], float)
    T = np.array([[0, 1, 2], [3, 4, 5]])  # the second is collinear: zero area, a segment
    res = MeshIndex(V, T).closest_points(np.array([[3.0, 3.0, 0.1], [2.0, 2.0, -0.2], [0.2, 0.2, 0.3]]))
    assert res.triangle.tolist() == [1, 1, 0]
    np.testing.assert_allclose(res.distance, [0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(res.points[:2], [[3, 3, 0], [2, 2, 0]], atol=1e-12)
    assert res.feature.tolist() == [Feature.VERTEX, Feature.VERTEX, Feature.FACE]
    # An isolated segment has no side: flagged as its sign is not defined.
    assert res.boundary[:2].all()


_THREADS_SCRIPT = r"""
import hashlib, sys, numpy as np
sys.path.insert(0, sys.argv[1])
from test_closest import folded_sheet
m = folded_sheet(8, 3)
rng = np.random.default_rng(5)
P = rng.uniform(-0.3, 1.3, (200000, 3))
r = m.index().closest_points(P)
h = hashlib.sha256()
for a in (r.points, r.triangle, r.signed_distance, r.feature, r.boundary):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_results_do_not_depend_on_the_thread_count():
    here = os.path.dirname(os.path.abspath(__file__))
    digests = []
    for threads in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run(
            [sys.executable, "-c", _THREADS_SCRIPT, here], env=env, capture_output=True, text=True, check=True
        )
        digests.append(out.stdout.strip())
    assert len(set(digests)) == 1
