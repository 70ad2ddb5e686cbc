"""The collector model: analytic surface, scene mesh geometry, topology, orientation, validation."""

import json

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from troughscan.collector.model import Collector
from troughscan.errors import InputError
from troughscan.geometry.parts import Part

C = Collector.paper_prototype()


@pytest.fixture(scope="module")
def scene():
    return C.mesh()


def part_vertex_ids(mesh, part):
    return np.unique(mesh.triangles[mesh.parts == part].ravel())


def grid_blocks(collector=C, resolution=None):
    """Vertex id ranges of the reflective and rear grids (the documented vertex order)."""
    _, _, n_y, n_z = collector.resolution_spacing(resolution)
    n = (n_y + 1) * (n_z + 1)
    return np.arange(n), np.arange(n, 2 * n)


def distance_to_parabola(p, f, window=0.02):
    """True distance (m) from a point (x, y) to the profile x = y²/(4f), by 1-D minimisation."""
    res = minimize_scalar(
        lambda s: (p[0] - s * s / (4 * f)) ** 2 + (p[1] - s) ** 2,
        bounds=(p[1] - window, p[1] + window),
        method="bounded",
        options={"xatol": 1e-13},
    )
    return np.sqrt(res.fun)


def first_order_gap(points, f):
    """Perpendicular distance of near-surface points to the parabola (first order, rel. err ~1e-5)."""
    x, y = points[..., 0], points[..., 1]
    return np.abs(y * y / (4 * f) - x) / np.sqrt(1 + (y / (2 * f)) ** 2)


def edges(tri):
    return np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])


def assert_closed_oriented(tri):
    e = edges(tri)
    _, counts = np.unique(np.sort(e, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2), f"edges used {np.unique(counts)} times"
    assert np.unique(e, axis=0).shape[0] == e.shape[0], "inconsistent orientation"


def signed_volume(vertices, tri):
    v0, v1, v2 = vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]]
    return np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0


def band_area(c, h1, h2):
    """Exact cross-section area between offsets h1 < h2 behind the parabola: Δh·ℓ + (h2²−h1²)/2·Θ."""
    ell = 2 * c.arc_length(c.aperture / 2)
    turning = 2 * np.arctan(c.aperture / (4 * c.focal_length))
    return (h2 - h1) * ell + 0.5 * (h2**2 - h1**2) * turning


# ---------------------------------------------------------------------- analytic surface
def test_surface_normal_is_unit_and_perpendicular_to_the_profile():
    y = np.linspace(-3, 3, 101)
    n = C.surface_normal(y)
    tangent = np.stack([y / (2 * C.focal_length), np.ones_like(y), np.zeros_like(y)], axis=1)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, tangent), 0.0, atol=1e-15)
    assert np.all(n[:, 0] > 0)  # toward the focus
    np.testing.assert_array_equal(C.surface_normal(0.0), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(C.surface_x([0.0, 1.0, -2.0]), [0.0, 1 / 6.84, 4 / 6.84], rtol=1e-15)
    assert C.surface_x(np.ones(3), z=np.zeros((2, 3))).shape == (2, 3)


def test_arc_length_matches_quadrature():
    for y in (-2.885, 0.3, 1.7, 2.885):
        exact, _ = quad(lambda s: np.sqrt(1 + (s / (2 * C.focal_length)) ** 2), 0, y, epsabs=1e-14)
        assert C.arc_length(y) == pytest.approx(exact, abs=1e-13)


def test_surface_coordinates_recover_offsets():
    rng = np.random.default_rng(1)
    y = rng.uniform(-2.885, 2.885, 500)
    z = rng.uniform(-6, 6, 500)
    h = rng.uniform(-0.3, 0.05, 500)
    P = np.column_stack([C.surface_x(y), y, z]) + h[:, None] * C.surface_normal(y)
    ys, zs, hs = C.surface_coordinates(P)
    np.testing.assert_allclose(ys, y, atol=1e-13)
    np.testing.assert_array_equal(zs, z)
    np.testing.assert_allclose(hs, h, atol=1e-13)
    with pytest.raises(InputError) as exc:
        C.surface_coordinates([[4.0, 0.0, 0.0]])  # beyond the centre of curvature 2f
    assert exc.value.argument == "points"


def test_rotation_axis_is_the_centroid_of_the_reflective_surface(scene):
    sel = scene.parts == Part.REFLECTIVE
    tri = scene.triangles[sel]
    centroids = scene.vertices[tri].mean(axis=1)
    areas = scene.areas()[sel]
    x_bar = np.sum(centroids[:, 0] * areas) / areas.sum()
    xa, ya = C.rotation_axis_xy
    assert xa == pytest.approx(x_bar, abs=1e-5)
    assert ya == 0.0
    assert 0 < xa < C.focal_length


def test_rear_offset_is_film_plus_metal():
    assert C.rear_offset == pytest.approx(0.0016, abs=1e-18)
    assert Collector(film_thickness=0.0, metal_thickness=0.002).rear_offset == 0.002


# ---------------------------------------------------------------------- mesh geometry
def test_reflective_vertices_lie_exactly_on_the_parabola(scene):
    ids = part_vertex_ids(scene, Part.REFLECTIVE)
    x, y, z = scene.vertices[ids].T
    np.testing.assert_array_equal(x, y * y / (4 * C.focal_length))
    assert y.min() == -C.aperture / 2 and y.max() == C.aperture / 2
    assert z.min() == -C.length / 2 and z.max() == C.length / 2
    assert np.any(y == 0.0)  # the vertex line is a grid line


def test_rear_vertices_lie_film_plus_metal_behind_the_reflective_surface(scene):
    _, rear = grid_blocks()
    pts = scene.vertices[rear]
    sample = pts[np.random.default_rng(2).choice(len(pts), 300, replace=False)]
    d = np.array([distance_to_parabola(p[:2], C.focal_length) for p in sample])
    np.testing.assert_allclose(d, C.rear_offset, atol=1e-7)
    assert np.all(sample[:, 0] < C.surface_x(sample[:, 1]))  # behind, away from the focus
    assert np.all(np.isin(rear, part_vertex_ids(scene, Part.REAR)))


@pytest.mark.parametrize("resolution", [None, (0.2, 0.5)])
def test_chordal_error_is_the_true_largest_deviation(resolution):
    mesh = C.mesh(resolution, include_room=False, include_ribs=False)
    bound = C.chordal_error(resolution)
    dy, _, n_y, _ = C.resolution_spacing(resolution)
    assert bound == pytest.approx((C.aperture / n_y) ** 2 / (16 * C.focal_length), rel=1e-14)
    tri = mesh.triangles[mesh.parts == Part.REFLECTIVE]
    V = mesh.vertices
    centroid_gap = first_order_gap(V[tri].mean(axis=1), C.focal_length)
    mids = np.concatenate([(V[tri[:, a]] + V[tri[:, b]]) / 2 for a, b in ((0, 1), (1, 2), (2, 0))])
    edge_gap = first_order_gap(mids, C.focal_length)
    # Edge midpoints reach the bound at the vertex chord, centroids 8/9 of it; nothing exceeds it.
    assert edge_gap.max() <= bound * (1 + 1e-4)
    assert edge_gap.max() >= 0.99 * bound
    assert 0.85 * bound <= centroid_gap.max() <= bound


def test_default_chordal_error_is_far_below_scanner_noise():
    assert C.chordal_error() < 5e-5
    assert C.chordal_error() == pytest.approx(1.447e-5, rel=1e-3)
    assert C.chordal_error(0.04) == pytest.approx(4 * C.chordal_error(), rel=0.02)


def test_default_triangle_count(scene):
    assert 300_000 <= scene.num_triangles <= 400_000
    dy, dz, n_y, n_z = C.resolution_spacing()
    assert (n_y, n_z) == (290, 247)  # 240 bay intervals + 7 rib intervals
    assert dy <= 0.02 and dz == 0.05
    counts = np.bincount(scene.parts, minlength=5)
    assert counts[Part.REFLECTIVE] == 2 * n_y * n_z
    # the rear face is left out under the 7 ribs; the rim strips add 2(n_y + n_z) each side
    assert counts[Part.REAR] == 2 * n_y * (n_z - 7) + 4 * (n_y + n_z)


def test_normals_point_toward_focus_on_reflective_and_toward_scanners_on_rear(scene):
    normals = scene.face_normals()
    centroids = scene.vertices[scene.triangles].mean(axis=1)
    refl = scene.parts == Part.REFLECTIVE
    dots = np.einsum("ij,ij->i", normals[refl], C.surface_normal(centroids[refl, 1]))
    assert dots.min() > 1 - 1e-5
    _, rear_ids = grid_blocks()
    rear_face = np.all(np.isin(scene.triangles, rear_ids), axis=1)
    assert rear_face.sum() > 100_000
    dots = np.einsum("ij,ij->i", normals[rear_face], C.surface_normal(centroids[rear_face, 1]))
    assert dots.max() < -(1 - 1e-5)
    assert np.all(normals[rear_face, 0] < 0)


def test_rim_strips_close_the_shell_outward(scene):
    normals = scene.face_normals()
    centroids = scene.vertices[scene.triangles].mean(axis=1)
    _, rear_ids = grid_blocks()
    rim = (scene.parts == Part.REAR) & ~np.all(np.isin(scene.triangles, rear_ids), axis=1)
    y, z = centroids[rim, 1], centroids[rim, 2]
    at_z_end = np.abs(np.abs(z) - C.length / 2) < 1e-12
    np.testing.assert_allclose(normals[rim][at_z_end], np.sign(z[at_z_end])[:, None] * [0, 0, 1], atol=1e-12)
    side = ~at_z_end
    assert np.all(np.abs(np.abs(y[side]) - C.aperture / 2) < 2e-3)
    tangent_y = np.sign(y[side])  # outward along the profile tangent (its y component is > 0)
    assert np.all(normals[rim][side, 1] * tangent_y > 0.7)


def test_structure_is_a_closed_outward_manifold_of_the_right_volume():
    for include_ribs in (True, False):
        mesh = C.mesh(include_room=False, include_ribs=include_ribs)
        assert_closed_oriented(mesh.triangles)
        t = C.rear_offset
        expected = C.length * band_area(C, 0.0, t)
        if include_ribs:
            expected += len(C.rib_z) * C.rib_thickness * band_area(C, t, t + C.rib_depth)
        assert signed_volume(mesh.vertices, mesh.triangles) == pytest.approx(expected, rel=1e-4)


def test_ribs_lie_in_their_planes_and_reach_rib_depth(scene):
    planes = C.rib_planes
    np.testing.assert_allclose(planes[0], [-6.0, -5.99])  # flush with the shell end
    np.testing.assert_allclose(planes[-1], [5.99, 6.0])
    np.testing.assert_allclose(planes[1:-1].mean(axis=1), C.rib_z[1:-1])
    np.testing.assert_allclose(np.diff(planes, axis=1), C.rib_thickness, atol=1e-15)
    ids = part_vertex_ids(scene, Part.RIB)
    z = scene.vertices[ids, 2]
    assert set(np.unique(z)) == set(planes.ravel())
    rib_tri = scene.triangles[scene.parts == Part.RIB]
    zt = scene.vertices[rib_tri, 2]
    normals = scene.face_normals()[scene.parts == Part.RIB]
    in_plane = np.all(zt == zt[:, :1], axis=1)  # side faces: all three vertices in one rib plane
    assert in_plane.sum() == 7 * 2 * 2 * 290 * 5
    lo_face = np.isin(zt[in_plane, 0], planes[:, 0])
    np.testing.assert_allclose(normals[in_plane][lo_face], [[0, 0, -1]] * lo_face.sum(), atol=1e-12)
    np.testing.assert_allclose(normals[in_plane][~lo_face], [[0, 0, 1]] * (~lo_face).sum(), atol=1e-12)
    _, _, h = C.surface_coordinates(scene.vertices[ids])
    assert h.max() == pytest.approx(-C.rear_offset, abs=1e-13)
    assert h.min() == pytest.approx(-C.rear_offset - C.rib_depth, abs=1e-13)
    # the outer rim strip faces away from the focus
    outer = ~in_plane & np.all(
        np.isclose(
            C.surface_coordinates(scene.vertices[rib_tri].reshape(-1, 3))[2].reshape(-1, 3),
            -C.rear_offset - C.rib_depth,
        ),
        axis=1,
    )
    y_s, _, _ = C.surface_coordinates(scene.vertices[rib_tri[outer]].mean(axis=1))
    dots = np.einsum("ij,ij->i", normals[outer], C.surface_normal(y_s))
    assert outer.sum() == 7 * 2 * 290 and dots.max() < -0.9999


def test_room_box_is_closed_and_faces_into_the_room():
    c = Collector(room_features=())
    mesh = c.mesh()
    room = mesh.parts >= Part.FLOOR
    assert_closed_oriented(mesh.triangles[room])
    (x0, x1), (z0, z1) = c.room_x, c.room_z
    height = c.ceiling_height
    assert signed_volume(mesh.vertices, mesh.triangles[room]) == pytest.approx(-(x1 - x0) * (z1 - z0) * height)
    normals = mesh.face_normals()
    floor = mesh.parts == Part.FLOOR
    np.testing.assert_allclose(normals[floor], [[0, 1, 0]] * floor.sum(), atol=1e-15)
    np.testing.assert_array_equal(mesh.vertices[mesh.triangles[floor], 1], -c.vertex_height)
    centroids = mesh.vertices[mesh.triangles].mean(axis=1)
    walls = mesh.parts == Part.WALL
    # every wall normal points toward the room's inside: (centre − centroid)·n > 0
    centre = np.array([(x0 + x1) / 2, height / 2 - c.vertex_height, (z0 + z1) / 2])
    assert np.all(np.einsum("ij,ij->i", centre - centroids[walls], normals[walls]) > 0)


def test_room_features_break_the_z_symmetry(scene):
    plain = Collector(room_features=()).mesh()
    assert scene.num_triangles > plain.num_triangles
    feature_ids = np.arange(plain.vertices.shape[0], scene.vertices.shape[0])
    z = np.unique(np.round(scene.vertices[feature_ids, 2], 9))
    assert not np.allclose(np.sort(z), np.sort(-z))
    # features face the air: a pillar's faces point away from its own centre
    pillar = np.array([-8.2, 0.0, -7.0])
    tri = scene.triangles[scene.parts == Part.WALL]
    cen = scene.vertices[tri].mean(axis=1)
    on_pillar = (np.abs(cen[:, 0] - pillar[0]) <= 0.2 + 1e-9) & (np.abs(cen[:, 2] - pillar[2]) <= 0.2 + 1e-9)
    n = scene.face_normals()[scene.parts == Part.WALL][on_pillar]
    assert on_pillar.sum() > 0
    out = cen[on_pillar] - pillar
    out[:, 1] = 0
    assert np.all(np.einsum("ij,ij->i", out, n) > 0)


def test_structure_vertices_come_first_and_room_is_separate(scene):
    bare = C.mesh(include_room=False)
    n = bare.vertices.shape[0]
    np.testing.assert_array_equal(scene.vertices[:n], bare.vertices)
    structure = np.isin(scene.parts, [int(p) for p in Part.structure()])
    assert scene.triangles[structure].max() < n
    assert scene.triangles[~structure].min() >= n


def test_structure_clears_floor_and_stays_in_the_room(scene):
    ids = np.unique(scene.triangles[np.isin(scene.parts, [0, 1, 2])].ravel())
    v = scene.vertices[ids]
    assert v[:, 1].min() > -C.vertex_height
    assert C.room_x[0] < v[:, 0].min() and v[:, 0].max() < C.room_x[1]
    assert v[:, 0].min() == pytest.approx(-(C.rear_offset + C.rib_depth), abs=1e-12)


# ---------------------------------------------------------------------- serialisation, validation
def test_to_dict_round_trips_through_json():
    for c in (C, Collector(focal_length=1.8, rib_z=(4.0, -4.0, 0.0), room_features=((-8, -7, 0, 1, 2),))):
        back = Collector.from_dict(json.loads(json.dumps(c.to_dict())))
        assert back == c
    assert Collector(rib_z=(2.0, -2.0)).rib_z == (-2.0, 2.0)
    with pytest.raises(InputError) as exc:
        Collector.from_dict({"focal_lenght": 1.7})
    assert exc.value.argument == "data"


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"focal_length": -1.71}, "focal_length"),
        ({"focal_length": 0.0}, "focal_length"),
        ({"focal_length": float("nan")}, "focal_length"),
        ({"focal_length": "long"}, "focal_length"),
        ({"length": 0.0}, "length"),
        ({"aperture": -5.77}, "aperture"),
        ({"rib_depth": 0.0}, "rib_depth"),
        ({"rib_depth": 4.0}, "rib_depth"),
        ({"rib_thickness": -0.01}, "rib_thickness"),
        ({"rib_z": (-2.0, -1.995)}, "rib_thickness"),
        ({"rib_z": (0.0, 7.0)}, "rib_z"),
        ({"rib_z": (0.0, float("inf"))}, "rib_z"),
        ({"film_thickness": -1e-4}, "film_thickness"),
        ({"metal_thickness": 0.0}, "metal_thickness"),
        ({"vertex_height": 2.9}, "vertex_height"),
        ({"ceiling_height": 5.0}, "ceiling_height"),
        ({"room_x": (-0.1, 6.0)}, "room_x"),
        ({"room_x": (6.0, -9.0)}, "room_x"),
        ({"room_z": (-5.0, 10.0)}, "room_z"),
        ({"room_features": ((-1.0, 0.5, -1.0, 1.0, 2.0),)}, "room_features"),
        ({"room_features": ((-8.0, -8.5, 0.0, 1.0, 2.0),)}, "room_features"),
        ({"room_features": ((-20.0, -19.0, 0.0, 1.0, 2.0),)}, "room_features"),
    ],
)
def test_bad_collector_parameters_name_the_argument(kwargs, argument):
    with pytest.raises(InputError) as exc:
        Collector(**kwargs)
    assert exc.value.argument == argument


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": -0.02}, "resolution"),
        ({"resolution": (0.02,)}, "resolution"),
        ({"resolution": (0.02, float("nan"))}, "resolution"),
        ({"resolution": 1e-5}, "resolution"),  # would exhaust memory
        ({"resolution": (10.0, 0.05)}, "resolution"),
        ({"load": "gravity"}, "load"),
        ({"room_tile": 0.0}, "room_tile"),
    ],
)
def test_bad_mesh_arguments_name_the_argument(kwargs, argument):
    with pytest.raises(InputError) as exc:
        C.mesh(**kwargs)
    assert exc.value.argument == argument


def _mesh_arrays(mesh):
    return mesh.vertices, mesh.triangles, mesh.parts


def test_the_structure_alone_is_the_scene_structure_part():
    # What the study's reference mesh is (no room built and cut away): the same arrays as
    # selecting the structure's parts of the whole loaded scene.
    from troughscan.collector.loads import LoadCase

    c, load = Collector.paper_prototype(), LoadCase.gravity()
    alone = c.mesh(load=load, include_room=False)
    cut = c.mesh(load=load).select(Part.structure())
    for a, b in zip(_mesh_arrays(alone), _mesh_arrays(cut)):
        assert a.dtype == b.dtype and np.array_equal(a, b)
