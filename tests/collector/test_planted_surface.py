"""The planted surface: the simulator's loaded reflective face as a deviation grid, checked against the
simulator's own mesh and against closed forms of a focal-length change and of a translated parabola."""

import numpy as np
import pytest

from troughscan.collector import AsBuilt, Collector, FocalLengthChange, LoadCase, NodalDisplacement
from troughscan.collector.planted_surface import planted_surface
from troughscan.errors import InputError
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import make

C = Collector.paper_prototype()
F0 = C.focal_length
#: A smooth focal length along z (m): no kinks, so the grid's slopes can be checked to 1e-8.
F_OF_Z = lambda z: F0 + 0.006 + 0.004 * np.sin(2 * np.pi * z / 6.0)  # noqa: E731


def reflective_vertices(load, resolution=(0.05, 0.1)):
    """The simulator's loaded reflective vertices: their foot points and normal distances (y, z, h)
    (collector frame, m), those whose foot lies on the grid (a rim vertex moved outward is left out)."""
    mesh = C.mesh(resolution, load=load, include_room=False)
    vi = np.unique(mesh.triangles[mesh.parts == int(Part.REFLECTIVE)])
    y, z, h = C.surface_coordinates(mesh.vertices[vi])
    on_grid = (np.abs(y) <= C.aperture / 2) & (np.abs(z) <= C.length / 2)
    return y[on_grid], z[on_grid], h[on_grid]


def closed_form_deviation(y, f1, dx=0.0):
    """Normal deviation (m) at foot point y of the parabola x = Y²/(4 f1) + dx from the design
    x = y²/(4 f0): the root nearest 0 of the quadratic for the normal line P(y) + t·n(y) meeting it.
    Written out here, independent of the code under test; complex arguments pass through (complex step)."""
    w = y / (2 * F0)
    s = np.sqrt(1 + w * w)
    a, b = 1 / s, -w / s
    A = b * b / (4 * f1)
    B = y * b / (2 * f1) - a
    Cq = y * y / (4 * f1) - y * y / (4 * F0) + dx
    return 2 * Cq / (-B + np.sqrt(B * B - 4 * A * Cq))


def test_the_planted_surface_holds_the_simulators_reflective_vertices_as_built():
    """The demo's as-built collector under gravity + torsion (torsion, sag, the Table 6 focal lengths,
    two dents): every reflective vertex of the simulator's mesh lies on the grid within its
    interpolation error."""
    as_built = AsBuilt()
    load = as_built.load(LoadCase.gravity_torsion())
    grid = planted_surface(C, load, spacing=0.05)
    y, z, h = reflective_vertices(load)
    d, _, _ = grid.evaluate(y, z)
    # Interpolation error bounds (the grid's C¹ Hermite cells against a surface that is not C²):
    # - f(z) is piecewise linear (knots), so d has a kink in z at each knot of jump
    #   Δs = n_x·(y²/4)·Δ(∂(1/f)/∂z); a cell with the averaged slope at its node is off by at most
    #   (2/27)·H·|Δs| (δ·H·max h10 with δ = Δs/2, max h10 = 4/27);
    # - a dent's profile ½(1 + cos(πr/R)) has a jump Δd'' = |A|(π/R)²/2 at its rim; the cubic Hermite
    #   interpolant of ½Δd''·(t − t₀)₊² on a cell of width H is off by at most 0.01615·Δd''·H² (its
    #   maximum over t₀, computed once), counted for both directions.
    # Elsewhere the fields are smooth (mm over metres) and the grid exact to a nanometre.
    knots = np.asarray(as_built.focal_knots)
    df = np.diff(knots[:, 1]) / np.diff(knots[:, 0])
    jumps = np.abs(np.diff(df)) / knots[1:-1, 1] ** 2  # |Δ(∂(1/f)/∂z)| at the inner knots (1/m²)
    w = C.aperture / 2 / (2 * F0)
    H = max(grid.spacing)
    kink = (2 / 27) * grid.spacing[1] * (C.aperture**2 / 16) / np.sqrt(1 + w * w) * jumps.max()
    rim = 2 * 0.01615 * H**2 * max(abs(dent.amplitude) * (np.pi / dent.radius) ** 2 / 2 for dent in as_built.dents)
    error = np.abs(d - h)
    assert error.max() <= kink + rim
    assert error.max() > 0.1 * kink  # the kinks are there, and the bound is not vacuous
    near_knot = np.min(np.abs(z[:, None] - knots[1:-1, 0][None, :]), axis=1) <= 2 * grid.spacing[1]
    near_dent = np.zeros_like(near_knot)
    for dent in as_built.dents:
        yc, zc = dent.center_yz
        arc = C.arc_length(y) - C.arc_length(np.asarray(yc))
        near_dent |= np.hypot(arc, z - zc) <= dent.radius + 2 * H
    smooth = ~near_knot & ~near_dent
    assert smooth.sum() > 0.5 * smooth.size
    assert error[smooth].max() <= 1e-8


def test_gravity_and_torsion_alone_are_reproduced_to_the_nanometre():
    """Smooth fields (beam and panel sag, rim droop, twist): the grid holds the vertices to far below
    the smooth bound H⁴/384·|d''''| (d'''' of mm-sized fields over metres: < 1e-9 m)."""
    load = LoadCase.gravity_torsion()
    grid = planted_surface(C, load, spacing=0.05)
    y, z, h = reflective_vertices(load)
    d, _, _ = grid.evaluate(y, z)
    assert np.abs(d - h).max() < 1e-9
    assert np.abs(grid.deviation).max() > 5e-3  # the load did move the face (mm at the rims)


def test_a_focal_length_change_matches_its_closed_form_and_first_order_formula():
    """f(z) varying smoothly: d equals the normal line's intersection with x = y²/(4f(z)) (closed
    form) to 1e-10 m, the slopes equal its complex-step derivatives to 1e-8 (truncation h²/6·|d'''|
    < 1e-12 plus rounding ~1e-10), and d ≈ y²/(4f(z)) − y²/(4f₀) along the normal to first order."""
    grid = planted_surface(C, LoadCase([FocalLengthChange(F_OF_Z)]), spacing=0.1)
    Y, Z = np.meshgrid(grid.y, grid.z, indexing="ij")
    exact = closed_form_deviation(Y, F_OF_Z(Z))
    assert np.abs(grid.deviation - exact).max() < 1e-10
    step = 1e-30
    d_y = closed_form_deviation(Y + 1j * step, F_OF_Z(Z)).imag / step
    d_z = closed_form_deviation(Y, F_OF_Z(Z + 1j * step)).imag / step
    assert np.abs(grid.slope_y - d_y).max() < 1e-8
    assert np.abs(grid.slope_z - d_z).max() < 1e-8
    # First order: d ≈ Δx·n_x. Second-order terms (from the closed form's expansion): the quadratic's
    # curvature A·C²/β³ and the normal's turn |Δx|·n_x·w²·|Δf|/f; a factor 2 covers the rest.
    fz = F_OF_Z(Z)
    dx = Y * Y / (4 * fz) - Y * Y / (4 * F0)
    w = Y / (2 * F0)
    nx = 1 / np.sqrt(1 + w * w)
    second = (w * w * nx * nx) / (4 * fz) * dx * dx / nx**3 + np.abs(dx) * nx * w * w * np.abs(fz - F0) / fz
    assert (np.abs(grid.deviation - dx * nx) <= 2 * second + 1e-12).all()
    assert np.abs(grid.deviation - dx * nx).max() > 1e-7  # the first-order formula is not exact


def test_a_transform_expresses_the_surface_in_another_frame():
    """The design face moved 2 mm along the optical axis by T_frame_collector: d is the closed form of
    a translated parabola (≈ 2 mm·n_x), and the z-nodes given are used as they are."""
    T = make(np.eye(3), [0.002, 0.0, 0.0])
    ys = np.linspace(-2.5, 2.5, 11)
    zs = np.linspace(-1.0, 1.0, 3)
    grid = planted_surface(C, None, y=ys, z=zs, T_frame_collector=T)
    np.testing.assert_array_equal(grid.y, ys)
    np.testing.assert_array_equal(grid.z, zs)
    exact = closed_form_deviation(ys, F0, dx=0.002)[:, None]
    assert np.abs(grid.deviation - exact).max() < 1e-10
    assert np.abs(grid.slope_z).max() < 1e-9
    assert grid.label == "truth"


def test_the_unloaded_collector_is_the_design():
    grid = planted_surface(C, None, spacing=0.5)
    assert np.abs(grid.deviation).max() < 1e-12
    assert np.abs(grid.slope_y).max() < 1e-9 and np.abs(grid.slope_z).max() < 1e-9
    assert grid.y[0] == -C.aperture / 2 and grid.z[-1] == C.length / 2


def test_bad_arguments_are_input_errors():
    mesh = C.mesh((0.5, 1.0), include_room=False)
    with pytest.raises(InputError, match="NodalDisplacement"):
        planted_surface(C, NodalDisplacement(np.zeros_like(mesh.vertices)))
    with pytest.raises(InputError, match="both"):
        planted_surface(C, None, y=[0.0, 1.0])
    with pytest.raises(InputError, match="collector"):
        planted_surface("prototype", None)
    with pytest.raises(InputError, match="load"):
        planted_surface(C, "gravity")
    with pytest.raises(InputError, match="spacing"):
        planted_surface(C, None, spacing=-1.0)
