"""The uncertainty budget of Δx (troughscan.focus.budget) against known truth.

A synthetic as-built collector: the paper's prototype (reference = its unloaded design, shell and
ribs) whose reflector's focal length grew by a planted Δf(z) of a few mm (the paper's Table 6 size),
the vertex line kept at the design's. Points sampled uniformly on its rear face and ribs, 3 mm
isotropic noise (the paper's per-scan residual), moved by a known rigid offset; the inspection
best-fits them to the design, which absorbs part of the focal-length change into the pose, and the
strips measure Δx in that frame. The planted Δx is exact: f(z) − f₀ (the vertex stays at x = 0).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.stats import norm

from troughscan import inspect
from troughscan.collector.loads import FocalLengthChange, LoadCase
from troughscan.collector.model import Collector
from troughscan.errors import FileFormatError, InputError
from troughscan.focus.strips import PAPER_STRIP_Z, strip_focus
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import apply, invert, make, rotation_about_axis
from troughscan.inspection.reference import ReferenceWarning
from troughscan.io.inspection_files import read_best_fit_pose, write_inspection_json

COLLECTOR = Collector.paper_prototype()
F0 = COLLECTOR.focal_length
NOISE = 0.003
POINTS = 300_000  # ≈ 2 000 points in a 5 cm strip: σ(Δx) ≈ 0.7 mm, near the demo's --quick regime
SEEDS = (1, 2)


def planted_knots(seed):
    """(z, f) knots: f₀ + 3…13 mm at the paper's strips, different for every seed."""
    rng = np.random.default_rng([seed, 17])
    zs = np.array(sorted(PAPER_STRIP_Z))
    return tuple((float(z), F0 + float(df)) for z, df in zip(zs, rng.uniform(0.003, 0.013, zs.size)))


def sample_scanned(mesh, n, rng):
    """``n`` points uniformly (by area) on the rear face and ribs of ``mesh``, with their part labels."""
    m = mesh.select((Part.REAR, Part.RIB))
    A = m.areas()
    tri = rng.choice(len(A), n, p=A / A.sum())
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    V, T = m.vertices, m.triangles[tri]
    pts = V[T[:, 0]] + (V[T[:, 1]] - V[T[:, 0]]) * u[:, :1] + (V[T[:, 2]] - V[T[:, 0]]) * u[:, 1:]
    return pts, m.parts[tri]


@pytest.fixture(scope="module")
def design():
    return COLLECTOR.mesh(include_room=False).select(Part.structure())


def measure(design, seed):
    """Planted knots, true and measured clouds, the known offset, the inspection and the strips."""
    knots = planted_knots(seed)
    built = COLLECTOR.mesh(include_room=False, load=LoadCase((FocalLengthChange(knots),)))
    rng = np.random.default_rng(seed)
    truth, _ = sample_scanned(built, POINTS, rng)
    T_true = make(rotation_about_axis(rng.normal(size=3), np.radians(0.3)), rng.uniform(-0.03, 0.03, 3))  # ref ← cloud
    cloud = apply(invert(T_true), truth + rng.normal(0.0, NOISE, truth.shape))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        ins = inspect(cloud, design, coarse_stride=4)  # the coarse stage only saves the early iterations
    table = strip_focus(
        ins.aligned(cloud),
        alignment=ins,
        alignment_displacement=ins.statistics.mean_mm * 1e-3,
        rear_offset=COLLECTOR.rear_offset,
    )
    return knots, T_true, cloud, ins, table


@pytest.fixture(scope="module")
def measured(design):
    return {seed: measure(design, seed) for seed in SEEDS}


def planted_delta_x_mm(knots, z):
    zs, fs = np.array(knots).T
    return 1e3 * (float(np.interp(z, zs, fs)) - F0)


def test_budget_covers_the_delta_x_error_over_seeds_and_strips(measured):
    """|Δx measured − planted| ≤ k·σ_total for every strip of every seed, k derived for a family-wise
    coverage of 95 % over the m comparisons (Bonferroni, two-sided normal: k = Φ⁻¹(1 − 0.05/(2m)),
    3.0 for m = 16); while the statistical σ alone leaves a bias many standard errors wide."""
    rows = [(knots, s) for knots, _, _, _, table in measured.values() for s in table]
    assert all(s.ok for _, s in rows), [s.error for _, s in rows if not s.ok]
    k = norm.ppf(1 - 0.05 / (2 * len(rows)))
    errors = np.array([s.delta_x_mm - planted_delta_x_mm(knots, s.z_m) for knots, s in rows])
    total = np.array([s.delta_x_sigma_total_mm for _, s in rows])
    statistical = np.array([s.delta_x_sigma_mm for _, s in rows])
    assert np.all(np.abs(errors) <= k * total), (errors / total).round(2)
    # The frame's share is real: the mean error is a bias the statistical σ cannot explain (its
    # standard error over the m strips is ≈ mean σ / √m; one-sided, 99.9 %).
    bias_limit = norm.ppf(0.999) * statistical.mean() / np.sqrt(errors.size)
    assert errors.mean() > bias_limit, (errors.mean(), bias_limit)
    # The total is the quadrature sum of its parts.
    for _, s in rows:
        assert s.delta_x_sigma_total_mm == pytest.approx(np.hypot(s.delta_x_sigma_mm, s.delta_x_sigma_alignment_mm))
        assert s.delta_x_sigma_alignment_mm == pytest.approx(
            np.hypot(s.delta_x_sigma_pose_mm, s.delta_x_alignment_shift_mm)
        )


def test_modelled_shift_is_the_frame_error_the_best_fit_made(measured):
    """The model's absorbed shift, strip by strip, against the x motion of the strip's vertex under the
    true frame error ``T_reference_cloud · T_true⁻¹`` (what the best-fit really put into Δx).

    The model takes f(z) from the strips (σ_f ≈ 0.4 mm each, ≈ 15 % of which reaches the shift) and
    is first order in the deformation; it must land within 0.25 mm of the true shift (≈ 1 mm)."""
    for _, T_true, _, ins, table in measured.values():
        E = ins.T_reference_cloud @ invert(T_true)
        model, actual = [], []
        for s in table:
            vertex = np.array([[s.vertex_x_mm * 1e-3, s.vertex_y_mm * 1e-3, s.z_m]])
            actual.append(1e3 * float(apply(E, vertex)[0, 0] - vertex[0, 0]))
            model.append(s.delta_x_alignment_shift_mm)
        model, actual = np.array(model), np.array(actual)
        assert np.all(actual > 0.3), actual  # a longer focal length pulls the fitted frame toward the focus
        assert np.abs(model - actual).max() < 0.25, (model.round(3), actual.round(3))
        # The pose's statistical part is small beside it (micrometres from 300k points).
        assert all(0 < s.delta_x_sigma_pose_mm < 0.05 for s in table)


def test_the_budget_from_inspection_json_is_the_same(measured, tmp_path):
    """The CLI's path: the pose read back from inspection.json gives the same budget."""
    _, _, cloud, ins, table = measured[SEEDS[0]]
    path = write_inspection_json(tmp_path / "inspection.json", ins)
    pose = read_best_fit_pose(path)
    again = strip_focus(
        ins.aligned(cloud),
        alignment=pose,
        alignment_displacement=ins.statistics.mean_mm * 1e-3,
        rear_offset=COLLECTOR.rear_offset,
    )
    for a, b in zip(table, again):
        assert b.delta_x_sigma_total_mm == pytest.approx(a.delta_x_sigma_total_mm, rel=1e-9)
        assert b.delta_x_alignment_shift_mm == pytest.approx(a.delta_x_alignment_shift_mm, rel=1e-9)
    (tmp_path / "old.json").write_text('{"mean_mm": 0.1}')
    with pytest.raises(FileFormatError, match="pose"):
        read_best_fit_pose(tmp_path / "old.json")


def test_without_alignment_the_budget_is_unknown_not_zero(measured):
    _, _, cloud, ins, table = measured[SEEDS[0]]
    bare = strip_focus(ins.aligned(cloud), z=[1.0], rear_offset=COLLECTOR.rear_offset)[0]
    assert np.isfinite(bare.delta_x_sigma_mm)
    assert np.isnan(bare.delta_x_sigma_total_mm) and np.isnan(bare.delta_x_alignment_shift_mm)
    assert "σ_total" in table.summary() and table.alignment_budget["shell_points"] > 0.5 * POINTS


def test_a_pose_of_another_cloud_is_refused(measured):
    """The absorption is summed over the cloud's shell points with the fit's own normal matrix: a
    cloud that is not the one fitted (here a third of it) would scale it wrongly."""
    _, _, cloud, ins, _ = measured[SEEDS[0]]
    with pytest.raises(InputError, match="shell points") as info:
        strip_focus(ins.aligned(cloud)[::3], alignment=ins, rear_offset=COLLECTOR.rear_offset)
    assert info.value.argument == "alignment"
    with pytest.raises(InputError) as info:
        strip_focus(ins.aligned(cloud), alignment="inspection.json")
    assert info.value.argument == "alignment"


def _numpy_absorbed_pose(strips, cloud, ins, f0, rear_offset):
    """The absorbed motion θ and the shell points as the package computed them before its Rust pass
    (numpy over the whole cloud): the reference."""
    from troughscan.focus.budget import SHELL_BAND, _pinv
    from troughscan.focus.parabola import gate_distance

    fitted = [s for s in strips if s.ok]
    zk = np.array([s.z_m for s in fitted])
    fk = np.array([s.focal_length_mm for s in fitted]) * 1e-3
    order = np.argsort(zk)
    zk, fk = zk[order], fk[order]
    y, x = cloud[:, 1], cloud[:, 0]
    p = cloud[np.abs(gate_distance(y, x, (1.0 / (4.0 * f0), 0.0, 0.0), rear_offset)) <= SHELL_BAND]
    slope = p[:, 1] / (2.0 * f0)
    nx = 1.0 / np.sqrt(1.0 + slope * slope)
    n = np.column_stack([nx, -slope * nx, np.zeros_like(nx)])
    d = (p[:, 1] ** 2 / 4.0) * (1.0 / np.interp(p[:, 2], zk, fk) - 1.0 / f0) * nx
    m = n * d[:, None]
    jtd = np.concatenate([np.cross(p - np.asarray(ins.rotation_center), m).sum(axis=0), m.sum(axis=0)])
    return -_pinv(np.asarray(ins.information)) @ jtd, p.shape[0]


def test_the_one_pass_budget_is_the_numpy_reference(measured):
    _, _, cloud, ins, table = measured[SEEDS[0]]
    theta, shell = _numpy_absorbed_pose(table.strips, ins.aligned(cloud), ins, F0, COLLECTOR.rear_offset)
    assert table.alignment_budget["shell_points"] == shell
    np.testing.assert_allclose(table.alignment_budget["absorbed_pose"], theta, rtol=1e-9, atol=1e-15)
    assert np.abs(theta).max() > 1e-6  # (a motion to compare: the planted Δf moves the fit)
