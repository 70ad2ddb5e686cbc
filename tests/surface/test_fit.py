"""fit_surface against planted truth (tests/surface/synth.py): coverage of the posterior σ,
slope statistics, focal length from the surface beside the strip fits, samples, files, errors.

The clouds carry the paper's information per area (a tenth of its density at 3 mm/√10 noise) on a
4 m module of the prototype's cross-section, with 0.5 % multipath outliers and points on the
ribs' faces, so every σ here is the σ the paper's data would have.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from synth import SHORT, dent, focal_change, rear_cloud, total, twist, waviness

from troughscan import SurfaceModel, fit_surface
from troughscan.errors import InputError
from troughscan.focus import strip_focus
from troughscan.surface import Kernel, MaternTerm
from troughscan.surface.model import _concurrence

HERE = Path(__file__).parent


def shape(collector):
    """Waviness (1.5 m across, 3 m along), a 6 mm dent, a twist and a focal length growing with z."""
    return total(
        waviness(0.002, 1.5, 3.0),
        dent(0.006, 0.8, 1.0, 0.25),
        twist(1e-4),
        focal_change(collector, lambda Z: (0.003 + 0.001 * Z, 0.001 + 0 * Z)),
    )


SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def fits():
    field = shape(SHORT)
    return field, [fit_surface(rear_cloud(SHORT, field, seed=s)[0], SHORT) for s in SEEDS]


def _interior(model, spacing=0.05, margin=0.1):
    g = model.grid(spacing)
    Y, Z = np.meshgrid(g.y, g.z, indexing="ij")
    inner = (np.abs(Y) < SHORT.aperture / 2 - margin) & (np.abs(Z) < SHORT.length / 2 - margin)
    return g, Y, Z, inner


def test_posterior_sigma_has_its_coverage(fits):
    # Errors are correlated over the fitted lengthscales (~0.5 m), so one 5.8 × 4 m module holds
    # only ~100 independent values: over three seeds ~300, whose binomial σ on a 68 % (95 %)
    # coverage is ~2.7 % (~1.3 %). The bands are ±3 of those σ.
    field, models = fits
    within1 = {k: [] for k in ("d", "dy", "dz")}
    within2 = {k: [] for k in ("d", "dy", "dz")}
    for m in models:
        g, Y, Z, inner = _interior(m)
        truth = dict(zip(("d", "dy", "dz"), field(Y, Z), strict=True))
        est = {"d": g.deviation, "dy": g.slope_y, "dz": g.slope_z}
        sig = dict(zip(("d", "dy", "dz"), m.grid_sigma(0.05), strict=True))
        for k in est:
            e = np.abs(est[k] - truth[k])[inner] / sig[k][inner]
            within1[k].append(np.mean(e < 1))
            within2[k].append(np.mean(e < 2))
    for k in within1:
        c1, c2 = np.mean(within1[k]), np.mean(within2[k])
        assert 0.60 <= c1 <= 0.80, (k, c1)
        assert 0.91 <= c2 <= 0.995, (k, c2)


def test_slope_deviation_and_statistics_match_truth(fits):
    field, models = fits
    m = models[0]
    g, Y, Z, inner = _interior(m)
    cos_phi = 1 / np.sqrt(1 + (Y / (2 * SHORT.focal_length)) ** 2)
    _, dy, dz = field(Y, Z)
    s = m.slope_deviation(Y[inner], Z[inner])
    # the point functionals agree with the grid's (same posterior) and are within 4σ everywhere
    assert np.allclose(s.transverse_mrad, 1e3 * (cos_phi * g.slope_y)[inner], atol=1e-9)
    assert np.all(np.abs(s.transverse_mrad - 1e3 * (cos_phi * dy)[inner]) < 4.5 * s.transverse_sigma_mrad)
    assert np.all(np.abs(s.axial_mrad - 1e3 * dz[inner]) < 4.5 * s.axial_sigma_mrad)
    # RMS SDx / SDy of the module: the 0.2 mrad (the posterior σ of the RMS is ~0.01 mrad)
    st = m.statistics(3.0, samples=32)
    w = np.full(Y.shape, 1.0)
    w[[0, -1], :] *= 0.5
    w[:, [0, -1]] *= 0.5
    true_sdx = 1e3 * np.sqrt(np.sum(w * (cos_phi * dy) ** 2) / w.sum())
    true_sdy = 1e3 * np.sqrt(np.sum(w * dz**2) / w.sum())
    assert abs(st["module"]["sdx_rms_mrad"] - true_sdx) < 0.2
    assert abs(st["module"]["sdy_rms_mrad"] - true_sdy) < 0.2
    assert [b["bay"] for b in st["bays"]] == [1, 2]
    assert 0 < st["module"]["sdx_rms_sigma_mrad"] < 0.1


def test_dent_depth_recovered(fits):
    field, models = fits
    for m in models:
        mean, sigma = m.deviation(0.8, 1.0)
        assert abs(mean - field(np.array(0.8), np.array(1.0))[0]) < 3 * sigma
        assert sigma < 1e-4  # 0.1 mm: the dent (−6 mm) is measured, not smoothed away


def test_noise_is_the_planted_noise(fits):
    # in-cell σ from 3 mm/√10 noise: within 2 %; the fit's noise variance agrees with the within-cell one
    _, models = fits
    for m in models:
        assert abs(m.info["noise_sigma_within_cells_m"] - 0.003 / np.sqrt(10)) < 0.02 * 0.003 / np.sqrt(10)
        assert abs(np.sqrt(m.noise_var) / m.info["noise_sigma_within_cells_m"] - 1) < 0.02


def _strip_truth(field, z, f):
    y = np.linspace(-SHORT.aperture / 2, SHORT.aperture / 2, int(np.ceil(SHORT.aperture / 0.01)) + 1)
    d, dy, _ = field(y, np.full_like(y, z))
    return _concurrence(y[:, None], d[:, None], dy[:, None], f)[0, 0]


def test_focal_length_on_a_parabola_matches_the_strip_fits():
    # A parabola whose focal length grows along z: strip fits are exact for it, so the surface's
    # best-concurrence focal length must agree with them (0.5 mm, the bound) and with the truth.
    field = focal_change(SHORT, lambda Z: (0.004 + 0.001 * Z, 0.001 + 0 * Z))
    pts, _ = rear_cloud(SHORT, field, seed=7)
    m = fit_surface(pts, SHORT)
    zs = [-1.0, 1.0]
    fl = m.focal_length(zs, samples=16)
    table = strip_focus(pts, z=zs, nominal_focal_length=SHORT.focal_length, check_frame=False)
    for k, s in enumerate(table):
        truth = SHORT.focal_length + 0.004 + 0.001 * zs[k]
        assert abs(fl.focal_length[k] - 1e-3 * s.focal_length_mm) < 5e-4
        assert abs(fl.focal_length[k] - truth) < max(3 * fl.focal_length_sigma[k], 2e-4)


def test_focal_length_on_a_wavy_surface_is_closer_to_truth_than_the_strip_fits():
    # Waviness across the aperture (3 m): not a parabola. The truth is the best-concurrence focal
    # length of the planted surface itself; a strip's parabola fit averages the waviness into 1/(4a).
    field = total(waviness(0.0015, 3.0, None, phase=1.1), focal_change(SHORT, lambda Z: (0.003 + 0 * Z, 0 * Z)))
    pts, _ = rear_cloud(SHORT, field, seed=8)
    m = fit_surface(pts, SHORT)
    zs = [-1.0, 1.0]
    fl = m.focal_length(zs, samples=16)
    table = strip_focus(pts, z=zs, nominal_focal_length=SHORT.focal_length, check_frame=False)
    for k, s in enumerate(table):
        truth = _strip_truth(field, zs[k], SHORT.focal_length)
        assert abs(fl.focal_length[k] - truth) < abs(1e-3 * s.focal_length_mm - truth)
        assert abs(fl.focal_length[k] - truth) < max(3 * fl.focal_length_sigma[k], 2e-4)


def test_samples_reproducible_and_consistent_with_sigma(fits):
    _, models = fits
    m = models[0]
    a = m.sample(3, seed=5, y=[0.1, -1.0], z=[0.3, 1.2])
    b = m.sample(6, seed=5, y=[0.1, -1.0], z=[0.3, 1.2])
    assert np.array_equal(a, b[:3])
    g2 = m.grid(sample=2, seed=5)
    grids = m.sample_grids(3, seed=5)
    assert np.array_equal(g2.deviation, grids[2].deviation) and grids[2].label == "sample 2"
    assert not np.array_equal(grids[0].deviation, grids[1].deviation)
    # the spread of 400 samples is the posterior σ (sampling error of a σ from 400 draws: 3.5 %)
    y, z = np.array([0.5, -2.0, 1.5]), np.array([0.2, -1.5, 1.9])
    s = m.sample(400, seed=1, y=y, z=z)
    _, sigma = m.deviation(y, z)
    assert np.allclose(s.std(axis=0, ddof=1), sigma, rtol=0.15)


def test_grid_fields_of_stacked_weights_are_each_rows_fields(fits):
    """The statistics evaluate the mean and every sample in one call: each row's fields are the
    fields of that row alone (to round-off), one row gives grid()'s arrays bit for bit."""
    _, models = fits
    m = models[0]
    W = np.concatenate([m.mean_weights[None, :], m.sample_weights(5, seed=2)])
    stacked = m._grid_fields(W)
    g = m.grid()
    for k, w in enumerate(W):
        for F, one in zip(stacked, m._grid_fields(w), strict=True):
            assert F.shape == (W.shape[0],) + g.deviation.shape
            assert np.allclose(F[k], one, rtol=0, atol=1e-15 * np.abs(one).max())
    assert not np.allclose(stacked[1][1], stacked[1][2])  # the rows are different samples
    assert all(
        np.array_equal(a, b)
        for a, b in zip(m._grid_fields(m.mean_weights), (g.deviation, g.slope_y, g.slope_z), strict=True)
    )


def test_samples_drawn_again_are_the_samples_of_a_fresh_draw(fits):
    """sample_weights keeps the samples it drew per seed: a second, longer or shorter draw returns
    what a model that never drew would (sample k from default_rng([seed, k]) alone), as a copy."""
    _, models = fits
    m = models[1]
    fresh = SurfaceModel(
        collector=m.collector,
        basis=m.basis,
        kernel=m.kernel,
        noise_var=m.noise_var,
        mean_weights=m.mean_weights,
        inv_factor=m.inv_factor,
        cell_y=m.cell_y,
        cell_z=m.cell_z,
        cell_count=m.cell_count,
        info=m.info,
    )
    a = m.sample_weights(3, seed=11)
    a[:] = 0.0  # the caller's copy: the kept samples are untouched
    b = m.sample_weights(7, seed=11)
    assert np.array_equal(b, fresh.sample_weights(7, seed=11))
    assert np.array_equal(m.sample_weights(2, seed=11), b[:2])
    assert not np.array_equal(m.sample_weights(2, seed=12), b[:2])
    eps = np.random.default_rng([11, 6]).standard_normal(m.basis.size)
    assert np.allclose(b[6], m.mean_weights + m.inv_factor.T @ eps, rtol=0, atol=1e-15)


def test_statistics_and_grid_sigma_asked_again_are_the_first_answers_as_copies(fits):
    """The study, its optics and its files ask for the same statistics and grid σ: the second answer
    is the first (kept), a caller changing its copy changes neither, other arguments are computed."""
    _, models = fits
    m = models[2]
    st = m.statistics(3.0, samples=8, seed=4)
    st["module"]["sdx_rms_mrad"] = -1.0
    st["bays"].clear()
    again = m.statistics(3.0, samples=8, seed=4)
    assert again["module"]["sdx_rms_mrad"] > 0 and again["bays"]
    assert again == m._statistics(3.0, 8, 4, *m._grid_axes(0.05), 0.05)
    other = m.statistics(2.0, samples=8, seed=4)["module"]
    assert other["sdx_fraction_above_tolerance"] > again["module"]["sdx_fraction_above_tolerance"]
    s_d, s_y, s_z = m.grid_sigma()
    s_d[:] = 0.0
    first = m.grid_sigma()
    assert first[0].min() > 0 and first[0].shape == s_y.shape
    assert m.grid_sigma(0.1)[0].shape != first[0].shape


def test_save_load_round_trip(fits, tmp_path):
    _, models = fits
    m = models[0]
    p = tmp_path / "model.npz"
    m.save(p)
    m2 = SurfaceModel.load(p)
    y, z = np.array([0.3, -2.5]), np.array([1.0, -1.9])
    for a, b in zip(m.deviation(y, z), m2.deviation(y, z), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(m.grid().slope_y, m2.grid().slope_y)
    assert np.array_equal(m.sample(2, seed=3, y=y, z=z), m2.sample(2, seed=3, y=y, z=z))
    assert m2.to_dict() == m.to_dict()
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    from troughscan.errors import FileFormatError

    with pytest.raises(FileFormatError):
        SurfaceModel.load(tmp_path / "bad.npz")


def test_the_factor_is_stored_as_its_lower_triangle_and_format_1_files_still_load(fits, tmp_path):
    import json
    import zipfile

    _, models = fits
    m = models[0]
    m.save(tmp_path / "new.npz")
    with np.load(tmp_path / "new.npz") as data:
        assert (
            "inv_factor" not in data
            and data["inv_factor_lower"].size == m.mean_weights.size * (m.mean_weights.size + 1) // 2
        )
    with zipfile.ZipFile(tmp_path / "new.npz") as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_STORED}  # nothing to inflate or deflate
    # a model saved before the packed factor: format /1, the factor whole, deflated
    with np.load(tmp_path / "new.npz") as data:
        meta = json.loads(str(data["meta"]))
        old = {k: data[k] for k in data.files if k != "inv_factor_lower"}
    meta["format"] = "troughscan-surface-model/1"
    old["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(tmp_path / "old.npz", inv_factor=m.inv_factor, **old)
    for name in ("new.npz", "old.npz"):
        back = SurfaceModel.load(tmp_path / name)
        assert np.array_equal(back.inv_factor, m.inv_factor) and back.to_dict() == m.to_dict()
    old["meta"] = np.array(json.dumps({**meta, "format": "troughscan-surface-model/2"}))
    np.savez(tmp_path / "short.npz", inv_factor_lower=np.zeros(3), **old)  # a packed factor of the wrong size
    from troughscan.errors import FileFormatError

    with pytest.raises(FileFormatError, match="inv_factor_lower"):
        SurfaceModel.load(tmp_path / "short.npz")


def test_bad_input_is_input_error(fits):
    _, models = fits
    pts = np.zeros((10, 2))
    with pytest.raises(InputError):
        fit_surface(pts, SHORT)
    with pytest.raises(InputError):
        fit_surface(np.full((100, 3), np.nan), SHORT)
    good = rear_cloud(SHORT, lambda Y, Z: (0 * Y, 0 * Y, 0 * Y), seed=0, density=2000, sigma=0.001)[0]
    with pytest.raises(InputError, match="cell"):
        fit_surface(good, SHORT, cell=-0.01)
    with pytest.raises(InputError, match="min_lengthscale"):
        fit_surface(good, SHORT, min_lengthscale=5.0)  # beyond what the basis can hold
    with pytest.raises(InputError, match="kernel"):
        fit_surface(good, SHORT, kernel=Kernel((MaternTerm(1e-3, 0.05, 0.5),)))  # 5 cm: below the basis
    with pytest.raises(InputError, match="collector frame"):
        fit_surface(good + [0.5, 0.0, 0.0], SHORT)  # 0.5 m off the design: no usable cell
    with pytest.raises(InputError):
        models[0].deviation(10.0, 0.0)
    with pytest.raises(InputError):
        models[0].sample(-1)


def test_threads_do_not_change_results():
    code = (
        f"import sys; sys.path.insert(0, {str(HERE)!r})\n"
        "import hashlib\n"
        "from synth import SHORT, rear_cloud, waviness\n"
        "from troughscan import fit_surface\n"
        "pts = rear_cloud(SHORT, waviness(0.002, 1.5, 3.0), seed=4, density=3000, sigma=0.0015)[0]\n"
        "m = fit_surface(pts, SHORT, cell=0.05, min_lengthscale=0.5, max_evaluations=8)\n"
        "h = hashlib.sha256(m.mean_weights.tobytes() + m.inv_factor.tobytes() + m.grid_sigma()[1].tobytes())\n"
        "print(h.hexdigest())\n"
    )
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
        outs.append(r.stdout)
    assert outs[0] == outs[1]


def test_the_hyperparameter_search_reaches_the_likelihood_maximum():
    # The Fisher-scoring search stops where its next step is predicted to gain < 0.05 nats; a
    # quasi-Newton search polished to a far tighter tolerance, from that point or from the search's
    # own start, must not find half a nat more (half a nat: one σ of a hyperparameter; the old
    # L-BFGS-B search, on a coarse then the full basis, stopped 30–60 nats short on the demo's
    # clouds). A search of more than 25 evaluations (the old one took up to 75) is not working.
    import math

    from scipy.optimize import minimize

    from troughscan.surface import fit as F
    from troughscan.surface.kernel import Basis

    pts = rear_cloud(SHORT, shape(SHORT), seed=5)[0]
    basis = Basis.for_rectangle((-SHORT.aperture / 2, SHORT.aperture / 2), (-2.0, 2.0), 0.3, F.BOUNDARY_FACTOR)
    cells = F.bin_cloud(pts, SHORT, cell=0.03, gate=0.1, clip=3.5, rib_margin=0.01)
    use = cells.usable
    n = np.where(use, cells.kept, 0).astype(np.float64)
    v = np.where(use, cells.mean, 0.0)
    Gf, rf, q = F._core.surface_gram(basis.y.evaluate(cells.y), basis.z.evaluate(cells.z), n, v)
    sel = basis.selection
    ss, dof = float(cells.sum_sq[use].sum()), float((cells.kept[use] - 1).sum())
    ev = F._Evidence(
        basis,
        F._default_kernel(basis, float(np.std(cells.mean[use]))),
        np.ascontiguousarray(Gf[np.ix_(sel, sel)]),
        np.ascontiguousarray(rf[sel]),
        q,
        int(use.sum()),
        float(np.log(n[use]).sum()),
        ss,
        dof,
    )
    start = ev.kernel
    kernel, noise, evaluations = F._optimise(ev, start, basis, ss / dof, 60)
    assert evaluations <= 25
    x_found = np.concatenate([kernel.theta, [math.log(noise)]])
    f_found = ev(x_found)[0]
    (ly0, ly1), (lz0, lz1) = np.log(basis.lengthscale_bounds)
    s0 = math.log(ss / dof)
    bounds = [(math.log(1e-6), 0.0), (ly0, ly1), (lz0, lz1)] * len(start.terms) + [
        (s0 - math.log(100), s0 + math.log(100))
    ]
    scale = 1e3  # nats per unit of the objective below: L-BFGS-B's tolerances then apply to ~1e-3 nats

    def polished(x0):
        f0 = ev(x0)[0]
        r = minimize(
            lambda x: tuple(a / scale for a in ((ev(x)[0] - f0), ev(x)[1])),
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxfun": 400, "ftol": 1e-12, "gtol": 1e-9},
        )
        return f0 + scale * r.fun

    assert polished(x_found) > f_found - 0.5
    x_start = np.clip(np.concatenate([start.theta, [s0]]), [b[0] for b in bounds], [b[1] for b in bounds])
    assert polished(x_start) > f_found - 0.5
