"""Load cases: every displacement field's formula checked numerically, composition, I/O, errors."""

import json

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from troughscan.collector.loads import (
    Dent,
    FocalLengthChange,
    GravitySag,
    LoadCase,
    NodalDisplacement,
    Torsion,
    field_from_dict,
)
from troughscan.collector.model import Collector
from troughscan.errors import InputError
from troughscan.geometry.parts import Part

C = Collector.paper_prototype()
F = C.focal_length
T = C.rear_offset


@pytest.fixture(scope="module")
def structure():
    """Reference vertices of the structure (shell + ribs) at a coarse resolution."""
    return C.mesh((0.1, 0.25), include_room=False).vertices


def grid_blocks(resolution):
    _, _, n_y, n_z = C.resolution_spacing(resolution)
    n = (n_y + 1) * (n_z + 1)
    return np.arange(n), np.arange(n, 2 * n)


def on_surface(y, z, h=0.0):
    """Points P(y) + h·n(y) at z (collector frame)."""
    y, z, h = np.broadcast_arrays(np.asarray(y, float), np.asarray(z, float), np.asarray(h, float))
    return np.column_stack([C.surface_x(y), y, z]) + h[:, None] * C.surface_normal(y)


def distance_to_parabola(p, f, window=0.02):
    res = minimize_scalar(
        lambda s: (p[0] - s * s / (4 * f)) ** 2 + (p[1] - s) ** 2,
        bounds=(p[1] - window, p[1] + window),
        method="bounded",
        options={"xatol": 1e-13},
    )
    return np.sqrt(res.fun)


# ---------------------------------------------------------------------- torsion
def test_torsion_fixes_one_end_and_rotates_the_other_by_the_angle(structure):
    angle = 0.5  # large, so that a linearised rotation would fail
    tor = Torsion(angle)
    X = structure
    u = tor.displacement(X, C)
    a = np.array(C.rotation_axis_xy)
    fixed = X[:, 2] == -6.0
    torque = X[:, 2] == 6.0
    assert fixed.sum() > 100 and torque.sum() > 100
    np.testing.assert_array_equal(u[fixed], 0.0)
    np.testing.assert_array_equal(u[:, 2], 0.0)
    r0 = X[:, :2] - a
    r1 = X[:, :2] + u[:, :2] - a
    np.testing.assert_allclose(np.linalg.norm(r1, axis=1), np.linalg.norm(r0, axis=1), rtol=0, atol=1e-14)
    turned = np.arctan2(r0[:, 0] * r1[:, 1] - r0[:, 1] * r1[:, 0], np.einsum("ij,ij->i", r0, r1))
    np.testing.assert_allclose(turned[torque], angle, atol=1e-12)
    np.testing.assert_allclose(turned, angle * (X[:, 2] + 6.0) / 12.0, atol=1e-12)  # linear in z


def test_torsion_axis_does_not_move_and_ends_can_be_swapped():
    tor = Torsion(0.01, fixed_end_z=4.0, torque_end_z=-2.0, axis_xy=(0.3, -0.1))
    on_axis = np.array([[0.3, -0.1, z] for z in (-6.0, 0.0, 6.0)])
    np.testing.assert_allclose(tor.displacement(on_axis, C), 0.0, atol=1e-18)
    np.testing.assert_allclose(tor.twist([-6.0, -2.0, 1.0, 4.0, 6.0], C), [0.01, 0.01, 0.005, 0.0, 0.0])
    # a point 1 m above the axis at the torque end moves by R(φ)·(0, 1) − (0, 1)
    u = tor.displacement([[0.3, 0.9, -3.0]], C)[0]
    np.testing.assert_allclose(u, [-np.sin(0.01), np.cos(0.01) - 1.0, 0.0], atol=1e-17)
    # the default axis is the collector's
    default = Torsion(0.01).displacement([[*C.rotation_axis_xy, 6.0]], C)
    np.testing.assert_allclose(default, 0.0, atol=1e-18)


def test_torsion_in_the_mesh_moves_structure_but_not_room():
    ref = C.mesh((0.1, 0.25))
    loaded = C.mesh((0.1, 0.25), load=Torsion(0.003))
    structure = np.isin(ref.parts, [int(p) for p in Part.structure()])
    n = ref.triangles[structure].max() + 1
    np.testing.assert_array_equal(loaded.vertices[n:], ref.vertices[n:])
    moved = np.linalg.norm(loaded.vertices[:n] - ref.vertices[:n], axis=1)
    at_fixed = ref.vertices[:n, 2] == -6.0
    np.testing.assert_array_equal(moved[at_fixed], 0.0)
    rim_top = (ref.vertices[:n, 2] == 6.0) & (ref.vertices[:n, 1] == C.aperture / 2)
    r = np.linalg.norm(ref.vertices[:n][rim_top, :2] - C.rotation_axis_xy, axis=1)
    np.testing.assert_allclose(moved[rim_top], 2 * r * np.sin(0.0015), rtol=1e-12)  # chord of the arc


# ---------------------------------------------------------------------- gravity
def test_gravity_sag_formula_at_known_points():
    g = GravitySag(midspan_sag=0.004, rim_droop=0.002, panel_sag=0.001)
    W2 = C.aperture / 2

    def beam(xi):
        return 16 / 5 * (xi - 2 * xi**3 + xi**4)

    pts = on_surface([0.0, 0.0, W2, -W2, 0.0, 1.0], [0.0, -6.0, 6.0, -6.0, 1.0, -5.0])
    u = g.displacement(pts, C)
    np.testing.assert_array_equal(u[:, [0, 2]], 0.0)
    expected = -np.array(
        [
            0.004,  # midspan, on a rib plane: beam only
            0.0,  # support
            0.002,  # rim droop at a support
            0.002,
            0.004 * beam(7 / 12) + 0.001,  # mid-bay between ribs at 0 and 2: full panel sag
            0.004 * beam(1 / 12) + 0.002 * (1 / W2) ** 2 + 0.001,
        ]
    )
    np.testing.assert_allclose(u[:, 1], expected, rtol=1e-13, atol=1e-18)
    assert beam(0.5) == pytest.approx(1.0)


def test_gravity_sag_moves_each_normal_fibre_as_one():
    y = np.linspace(-2.885, 2.885, 41)
    z = np.linspace(-5.9, 5.9, 41)
    g = GravitySag()
    u_front = g.displacement(on_surface(y, z), C)
    u_rib = g.displacement(on_surface(y, z, -T - 0.2), C)
    np.testing.assert_allclose(u_rib, u_front, atol=1e-15)


# ---------------------------------------------------------------------- focal length change
KNOTS = [(-6.0, 1.700), (0.0, 1.716), (6.0, 1.725)]


def test_focal_change_puts_the_reflective_face_on_the_new_parabola():
    res = (0.05, 0.1)
    ref = C.mesh(res, include_room=False)
    loaded = C.mesh(res, load=FocalLengthChange(KNOTS), include_room=False)
    refl, rear = grid_blocks(res)
    x, y, z = loaded.vertices[refl].T
    f_z = np.interp(z, [k[0] for k in KNOTS], [k[1] for k in KNOTS])
    np.testing.assert_allclose(x, y * y / (4 * f_z), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(loaded.vertices[:, 1:], ref.vertices[:, 1:])  # only x changes
    # the rear face follows: still film + metal behind the new surface of its section
    sample = np.random.default_rng(3).choice(rear, 200, replace=False)
    p = loaded.vertices[sample]
    f_p = np.interp(p[:, 2], [k[0] for k in KNOTS], [k[1] for k in KNOTS])
    d = np.array([distance_to_parabola(q[:2], fq) for q, fq in zip(p, f_p)])
    np.testing.assert_allclose(d, T, atol=1e-7)


def test_focal_change_constant_equals_a_collector_of_that_focal_length():
    res = (0.05, 0.1)
    loaded = C.mesh(res, load=FocalLengthChange(1.72), include_room=False)
    other = C.replace(focal_length=1.72).mesh(res, include_room=False)
    refl, rear = grid_blocks(res)
    np.testing.assert_allclose(loaded.vertices[refl], other.vertices[refl], rtol=0, atol=1e-15)
    # the rear face is the new offset surface (to t·Δθ²/2), though each vertex slides along it by
    # about t·Δθ (Δθ ≈ y·Δf/(2f²), the turn of the normal), since it rode on the old normal
    new = C.replace(focal_length=1.72)
    y_s, _, h = new.surface_coordinates(loaded.vertices[rear])
    y_ref, _, _ = new.surface_coordinates(other.vertices[rear])
    np.testing.assert_allclose(h, -T, atol=1e-8)
    np.testing.assert_allclose(y_s, y_ref, atol=T * 2.885 * 0.01 / (2 * F**2) * 1.01)


def test_focal_change_callable_and_knots_agree():
    pts = on_surface(np.linspace(-2.8, 2.8, 30), np.linspace(-6, 6, 30))
    zk, fk = np.array(KNOTS).T
    by_knots = FocalLengthChange(KNOTS).displacement(pts, C)
    by_callable = FocalLengthChange(lambda z: np.interp(z, zk, fk)).displacement(pts, C)
    np.testing.assert_allclose(by_callable, by_knots, rtol=0, atol=1e-18)
    assert np.abs(by_knots[:, 0]).max() > 1e-3  # the change is not trivially zero


# ---------------------------------------------------------------------- dent
def test_dent_centre_moves_by_amplitude_along_the_normal_and_is_compact():
    dent = Dent(-0.008, center_yz=(1.2, -2.5), radius=0.3)
    centre = on_surface([1.2], [-2.5])
    np.testing.assert_allclose(dent.displacement(centre, C)[0], -0.008 * C.surface_normal(1.2), atol=1e-18)
    assert dent.displacement(centre, C)[0, 0] < 0  # toward the scanners
    # along z: half the amplitude at half the radius, zero from the radius on
    pts = on_surface([1.2] * 4, [-2.5 + 0.15, -2.5 - 0.3, -2.5 + 0.31, -2.5 - 0.075])
    mag = np.linalg.norm(dent.displacement(pts, C), axis=1)
    np.testing.assert_allclose(mag, [0.004, 0.0, 0.0, 0.008 * 0.5 * (1 + np.cos(np.pi / 4))], atol=1e-15)
    # across the aperture the distance is the arc length, not the difference in y
    sigma_c = C.arc_length(1.2)
    y_half = brentq(lambda y: C.arc_length(y) - sigma_c - 0.15, 1.2, 2.0, xtol=1e-15)
    assert abs(y_half - 1.35) > 1e-3
    mag = np.linalg.norm(dent.displacement(on_surface([y_half], [-2.5]), C), axis=1)
    np.testing.assert_allclose(mag, 0.004, atol=1e-12)


def test_dent_moves_rear_and_reflective_faces_together():
    dent = Dent(0.006, center_yz=(-0.5, 3.0), radius=0.4)
    y = np.linspace(-0.9, -0.1, 17)
    z = np.full_like(y, 3.1)
    np.testing.assert_allclose(
        dent.displacement(on_surface(y, z, -T), C), dent.displacement(on_surface(y, z), C), atol=1e-16
    )


def test_dent_in_the_mesh_is_limited_to_its_radius():
    dent = Dent(-0.01, center_yz=(0.0, 1.0), radius=0.25)
    ref = C.mesh(include_room=False)
    loaded = C.mesh(load=dent, include_room=False)
    u = loaded.vertices - ref.vertices
    moved = np.linalg.norm(u, axis=1) > 0
    y_s, z, _ = C.surface_coordinates(ref.vertices[moved])
    d = np.hypot(C.arc_length(y_s), z - 1.0)
    assert d.max() < 0.25
    assert np.linalg.norm(u, axis=1).max() <= 0.01 + 1e-15
    assert moved.sum() > 100


# ---------------------------------------------------------------------- nodal, load cases
def test_nodal_displacement_applies_to_a_matching_mesh_only(structure):
    rng = np.random.default_rng(4)
    u = rng.normal(scale=1e-3, size=structure.shape)
    loaded = C.mesh((0.1, 0.25), load=NodalDisplacement(u))
    ref = C.mesh((0.1, 0.25))
    n = structure.shape[0]
    np.testing.assert_allclose(loaded.vertices[:n], ref.vertices[:n] + u, rtol=0, atol=0)
    np.testing.assert_array_equal(loaded.vertices[n:], ref.vertices[n:])
    with pytest.raises(InputError) as exc:
        C.mesh((0.2, 0.25), load=NodalDisplacement(u))
    assert exc.value.argument == "displacement"
    u[3, 1] = np.nan
    with pytest.raises(InputError) as exc:
        NodalDisplacement(u)
    assert exc.value.argument == "displacement"


def test_load_case_sums_its_fields(structure):
    parts = [GravitySag(), Torsion(0.002), FocalLengthChange(1.705), Dent(-0.005, (1.0, 2.0), 0.5)]
    total = LoadCase(parts, name="all").displacement(structure, C)
    np.testing.assert_allclose(total, sum(p.displacement(structure, C) for p in parts), rtol=0, atol=1e-18)
    combined = parts[0] + parts[1] + parts[2] + parts[3]
    assert isinstance(combined, LoadCase) and combined.fields == tuple(parts)
    np.testing.assert_array_equal(LoadCase().displacement(structure, C), 0.0)


def test_named_load_cases_resemble_the_paper(structure):
    g = LoadCase.gravity()
    gt = LoadCase.gravity_torsion()
    assert g.name == "gravity" and gt.name == "gravity_torsion"
    ug = g.displacement(structure, C)
    ugt = gt.displacement(structure, C)
    assert 1e-3 < np.abs(ug).max() < 1e-2  # a few mm
    tor = ugt - ug
    end = structure[:, 2] == 6.0
    assert 5e-3 < np.linalg.norm(tor[end], axis=1).max() < 2e-2  # ~8 mm at the torque-end rims
    np.testing.assert_array_equal(tor[structure[:, 2] == -6.0], 0.0)


def test_fields_and_load_cases_round_trip_through_json(structure):
    items = [
        Torsion(0.004, axis_xy=(0.5, 0.0)),
        Torsion(-0.001, fixed_end_z=6.0, torque_end_z=-6.0),
        GravitySag(0.002, 0.001, 0.0005),
        FocalLengthChange(1.72),
        FocalLengthChange(KNOTS),
        Dent(-0.007, (0.8, -1.0), 0.35),
        NodalDisplacement(np.full(structure.shape, 1e-4)),
    ]
    for item in items:
        back = field_from_dict(json.loads(json.dumps(item.to_dict())))
        assert type(back) is type(item)
        np.testing.assert_array_equal(back.displacement(structure, C), item.displacement(structure, C))
    case = LoadCase(items[:-1], name="mix")
    back = LoadCase.from_dict(json.loads(json.dumps(case.to_dict())))
    assert back == case
    with pytest.raises(InputError) as exc:
        FocalLengthChange(lambda z: 1.7 + 0 * z).to_dict()
    assert exc.value.argument == "focal_length"


@pytest.mark.parametrize(
    "make, argument",
    [
        (lambda: Torsion(float("nan")), "angle_rad"),
        (lambda: Torsion(0.01, fixed_end_z=1.0, torque_end_z=1.0), "torque_end_z"),
        (lambda: Torsion(0.01, axis_xy=(0.4,)), "axis_xy"),
        (lambda: GravitySag(midspan_sag=float("inf")), "midspan_sag"),
        (lambda: FocalLengthChange(-1.7), "focal_length"),
        (lambda: FocalLengthChange(0.0), "focal_length"),
        (lambda: FocalLengthChange([(1.0, 1.7), (0.0, 1.71)]), "focal_length"),
        (lambda: FocalLengthChange([(0.0, 1.7), (1.0, -1.71)]), "focal_length"),
        (lambda: FocalLengthChange([1.7, 1.71, 1.72]), "focal_length"),
        (lambda: FocalLengthChange(lambda z: -1.0 + 0 * z).displacement([[0, 0, 0]], C), "focal_length"),
        (lambda: Dent(0.01, (0.0, 0.0), 0.0), "radius"),
        (lambda: Dent(0.01, (0.0,), 0.3), "center_yz"),
        (lambda: Dent("deep", (0.0, 0.0), 0.3), "amplitude"),
        (lambda: NodalDisplacement(np.zeros((5, 2))), "displacement"),
        (lambda: LoadCase([GravitySag(), 3.0]), "fields"),
        (lambda: field_from_dict({"type": "Earthquake"}), "data"),
        (lambda: field_from_dict({"type": "Dent", "amplitude": 0.01}), "data"),
        (lambda: GravitySag().displacement(np.zeros((4, 2)), C), "points"),
        (lambda: GravitySag().displacement(np.zeros((4, 3)), None), "collector"),
    ],
)
def test_bad_load_input_names_the_argument(make, argument):
    with pytest.raises(InputError) as exc:
        make()
    assert exc.value.argument == argument


def test_a_load_case_solves_the_foot_points_once_for_all_its_fields(structure, monkeypatch):
    """The fields of one LoadCase.displacement call share the points' surface coordinates: one solve,
    and the same displacement as each field's own solve, bit for bit."""
    V, c = structure, C
    case = LoadCase([GravitySag(), FocalLengthChange(1.72), Dent(-0.008, (-1.9, 3.0), 0.45), Torsion(0.003)])
    alone = sum(f.displacement(V, c) for f in case.fields)
    calls = []
    solve = Collector.surface_coordinates
    monkeypatch.setattr(Collector, "surface_coordinates", lambda self, X: calls.append(len(X)) or solve(self, X))
    u = case.displacement(V, c)
    assert calls == [len(V)]
    assert np.array_equal(u, alone)
    # outside a load case's call, each field solves its own
    GravitySag().displacement(V, c)
    assert calls == [len(V), len(V)]
