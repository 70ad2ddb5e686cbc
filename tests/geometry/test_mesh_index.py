"""MeshIndex: ray casting against the BVH, watertightness, bad input."""

import numpy as np
import pytest

import troughscan as ts


def grid_plane(n=10):
    """Unit square in z = 0, 2 n² triangles sharing edges and vertices."""
    ij = np.stack(np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="xy"), -1).reshape(-1, 2)
    v = np.column_stack([ij / n, np.zeros(len(ij))])
    a = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    tris = np.concatenate([np.column_stack([a, a + 1, a + n + 2]), np.column_stack([a, a + n + 2, a + n + 1])])
    return v, tris


def brute_force(v, tris, o, d):
    """Independent nearest hit by Möller–Trumbore on every triangle (numpy)."""
    p0, p1, p2 = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    best = np.full(len(o), np.inf)
    for k in range(len(o)):
        pv = np.cross(d[k], e2)
        det = np.einsum("ij,ij->i", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o[k] - p0
            u = np.einsum("ij,ij->i", tv, pv) * inv
            qv = np.cross(tv, e1)
            w = np.einsum("j,ij->i", d[k], qv) * inv
            t = np.einsum("ij,ij->i", e2, qv) * inv
        ok = (np.abs(det) > 1e-14) & (u >= -1e-12) & (w >= -1e-12) & (u + w <= 1 + 1e-12) & (t > 0)
        if ok.any():
            best[k] = t[ok].min()
    return best


def test_cast_rays_matches_brute_force(rng):
    v, tris = grid_plane(6)
    v = v + np.column_stack([np.zeros((len(v), 2)), 0.1 * np.sin(7 * v[:, 0]) * np.cos(5 * v[:, 1])])
    idx = ts.MeshIndex(v, tris)
    o = np.column_stack([rng.uniform(-0.2, 1.2, 500), rng.uniform(-0.2, 1.2, 500), rng.uniform(1, 2, 500)])
    d = np.column_stack([rng.normal(0, 0.3, 500), rng.normal(0, 0.3, 500), -np.ones(500)])
    hits = idx.cast_rays(o, d)
    ref = brute_force(v, tris, o, d)
    assert np.array_equal(np.isfinite(hits.t), np.isfinite(ref))
    np.testing.assert_allclose(hits.t[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=0, atol=1e-12)
    assert (hits.triangle[~np.isfinite(ref)] == -1).all()
    n = hits.normal[hits.hit]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


def test_rays_through_shared_edges_and_vertices_hit_exactly_once():
    n = 10
    v, tris = grid_plane(n)
    idx = ts.MeshIndex(v, tris)
    # Aim at every interior vertex, every edge midpoint and diagonal point, from oblique origins.
    g = np.arange(1, 4 * n) / (4 * n)
    targets = np.column_stack([np.repeat(g, len(g)), np.tile(g, len(g)), np.zeros(len(g) ** 2)])
    for origin in ([0.3, 0.7, 2.0], [-1.0, 0.5, 0.5], [0.5, 0.5, -3.0]):
        o = np.broadcast_to(np.asarray(origin, float), targets.shape).copy()
        hits = idx.cast_rays(o, targets - o)
        assert hits.hit.all(), f"{(~hits.hit).sum()} rays slipped through from {origin}"
        np.testing.assert_allclose(hits.t, 1.0, atol=1e-12)
        # Exactly one hit per ray: summed over triangles, the area hit-count of a dense bundle
        # equals the bundle size (no double counting is possible with a nearest-hit query);
        # check the winner is one of the triangles touching the target.
        p = o + hits.t[:, None] * (targets - o)
        tri = tris[hits.triangle]
        lo = v[tri].min(axis=1) - 1e-12
        hi = v[tri].max(axis=1) + 1e-12
        assert ((p >= lo) & (p <= hi)).all()


def test_bad_input():
    v, tris = grid_plane(2)
    with pytest.raises(ts.InputError, match="vertices"):
        ts.MeshIndex(v[:, :2], tris)
    bad = v.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ts.InputError, match="vertices"):
        ts.MeshIndex(bad, tris)
    with pytest.raises(ts.MeshError, match="triangles"):
        ts.MeshIndex(v, np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="triangles"):
        ts.MeshIndex(v, tris + 100)
    with pytest.raises(ValueError, match="triangles"):
        ts.MeshIndex(v, -tris - 1)
    idx = ts.MeshIndex(v, tris)
    o = np.zeros((3, 3))
    with pytest.raises(ts.InputError, match="zero-length"):
        idx.cast_rays(o, np.zeros((3, 3)))
    with pytest.raises(ts.InputError, match="directions"):
        idx.cast_rays(o, np.ones((2, 3)))
    with pytest.raises(ts.InputError, match="origins"):
        idx.cast_rays(np.full((3, 3), np.inf), np.ones((3, 3)))
    # (refused by the core: NaN directions, and a direction whose square underflows to zero)
    with pytest.raises(ts.InputError, match="directions.*1 rows with NaN"):
        idx.cast_rays(o, np.array([[1.0, 0, 0], [np.nan, 0, 0], [0, 1.0, 0]]))
    with pytest.raises(ts.InputError, match="zero-length"):
        idx.cast_rays(o, np.array([[1.0, 0, 0], [1e-170, 0, 0], [0, 1.0, 0]]))
    with pytest.raises(ts.InputError, match="origins"):
        idx.cast_rays(np.zeros((3, 3), dtype=complex), np.ones((3, 3)))
    empty = idx.cast_rays(np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty.t.shape == (0,)


def test_degenerate_triangles_never_hit():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], float)
    tris = np.array([[0, 1, 2], [0, 1, 3]])  # the first is a zero-area sliver
    idx = ts.MeshIndex(v, tris)
    hits = idx.cast_rays(np.array([[0.5, 0.0, 1.0], [0.2, 0.2, 1.0]]), np.array([[0, 0, -1.0], [0, 0, -1.0]]))
    assert hits.triangle.tolist() == [1, 1]


def test_memory_per_triangle(scene, scene_index):
    # The scene and its BVH within ~200 bytes per triangle (issue 2 §6).
    assert scene_index.nbytes() / scene.num_triangles < 200


def test_topology_counts_the_edges_of_a_grid_and_finds_the_flipped_triangles():
    n = 4
    v, tris = grid_plane(n)
    index = ts.MeshIndex(v, tris)
    topo = index.topology()
    # An n×n grid of split squares: n(n+1) edges each way plus n² diagonals, 4n on the rim.
    assert (topo["triangles"], topo["edges"], topo["boundary_edges"]) == (2 * n * n, 2 * n * (n + 1) + n * n, 4 * n)
    assert topo["inconsistent_edges"] == topo["non_manifold_edges"] == 0
    assert not index.orientation_flips().any()
    flipped = tris.copy()
    flipped[[5, 10]] = flipped[[5, 10]][:, [0, 2, 1]]  # two interior triangles, no edge in common
    bad = ts.MeshIndex(v, flipped)
    assert bad.topology()["inconsistent_edges"] == 6  # the three edges of each
    assert set(np.flatnonzero(bad.orientation_flips())) == {5, 10}


def test_a_mesh_s_own_topology_is_its_index_s(tmp_path):
    # TriangleMesh.topology / orientation_flips (the edge adjacency alone, no index built) give the
    # index's answers, on a consistent mesh and on one with two triangles reversed.
    import troughscan as ts

    mesh = ts.Collector(length=4.0, rib_z=(-2.0, 0.0, 2.0)).mesh(include_room=False)
    bad_tri = mesh.triangles.copy()
    bad_tri[[5, 10]] = bad_tri[[5, 10]][:, [0, 2, 1]]
    for m in (mesh, ts.TriangleMesh(mesh.vertices, bad_tri, mesh.parts)):
        index = m.index()
        assert m.topology() == index.topology()
        assert np.array_equal(m.orientation_flips(), index.orientation_flips())
