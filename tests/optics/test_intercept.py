"""The ray tracer's intercept factor against independent predictions.

The predictions are written here, not taken from the code under test: a 2-D model of the trough's
cross-section (exact for a surface that does not vary along z, traced at normal incidence: the
reflection on a cylinder projects onto the cross-section), integrated by Gauss–Legendre quadrature
over the aperture and over the projected sun angle β, whose density for a pillbox sun of half-angle
δ is the semicircle 2√(δ² − β²)/(πδ²). A Monte-Carlo γ of N rays has the binomial standard error
√(γ(1 − γ)/N): agreement within 3 of those is the criterion (a false alarm about 1 time in 370).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import ndtr

import troughscan as ts
from troughscan.errors import InputError
from troughscan.optics import MirrorOptics, Receiver, Sun, trace
from troughscan.surface import DeviationGrid

F, W, L, D = 1.71, 5.77, 12.0, 0.07
DELTA = 4.65e-3
#: A tube longer than the mirror: no end loss at normal incidence (rays near the mirror's ends
#: leave it by the sun's axial spread, a few mm).
LONG = Receiver(diameter=D, length=(-7.0, 7.0))

Y_NODES, Y_WEIGHTS = np.polynomial.legendre.leggauss(400)
PHI, PHI_W = np.polynomial.legendre.leggauss(96)
#: β = δ sin φ: the semicircle density becomes (2/π) cos² φ dφ, smooth for Gauss–Legendre.
BETA = DELTA * np.sin(PHI * np.pi / 2)
BETA_W = (2 / np.pi) * np.cos(PHI * np.pi / 2) ** 2 * PHI_W * np.pi / 2


def design(spacing=0.5):
    zero = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
    return DeviationGrid.from_function(zero, focal_length=F, aperture=W, length=L, spacing=spacing, label="design")


def gamma_parabola(sigma):
    """γ of the perfect parabola with a Gaussian slope error σ per axis: the reflected ray's
    transverse error is β + 2ε, ε ~ N(0, σ); it hits when |β + 2ε| < asin(R/r), r = f + y²/(4f)
    the distance to the focus."""
    y = Y_NODES * W / 2
    alpha = np.arcsin(D / 2 / (F + y**2 / (4 * F)))[:, None]
    if sigma == 0:
        p = ((np.abs(BETA)[None] < alpha) * BETA_W).sum(1)
    else:
        p = ((ndtr((alpha - BETA) / (2 * sigma)) - ndtr((-alpha - BETA) / (2 * sigma))) * BETA_W).sum(1)
    return float((p * Y_WEIGHTS / 2).sum())


def semicircle_cdf(x):
    x = np.clip(x / DELTA, -1, 1)
    return 0.5 + (x * np.sqrt(1 - x * x) + np.arcsin(x)) / np.pi


def per_cell_quadrature(nodes, k=32):
    """Gauss–Legendre with ``k`` points in each interval between ``nodes`` (m): the interpolant's
    second derivative jumps at the nodes, which one rule over the whole aperture integrates to only
    ~5e-4 for a tilted grid; per cell, 32 points converge to ~1e-7 (checked against 128)."""
    x, w = np.polynomial.legendre.leggauss(k)
    lo, hi = np.asarray(nodes)[:-1, None], np.asarray(nodes)[1:, None]
    return ((lo + hi) / 2 + (hi - lo) / 2 * x).ravel(), ((hi - lo) / 2 * w).ravel()


def gamma_cross_section(grid, quadrature=None):
    """γ of a z-independent surface by exact 2-D geometry: at each aperture node the point
    H = P + d n and the normal of the curve, the central ray (sun at +x) reflected; it misses the
    focus's direction by Δ, and a sun ray at β hits when |Δ − β| < asin(R/|F − H|) (reflection turns
    β into −β). Rays are uniform in H_y, so each node weighs dH_y/dy. ``quadrature``: the aperture
    nodes y (m) and weights (default: Gauss–Legendre of 400 points over the aperture)."""
    y, weights = (Y_NODES * W / 2, Y_WEIGHTS) if quadrature is None else quadrature
    d, d_y, _ = grid.evaluate(y, np.zeros_like(y))
    w = -y / (2 * F)
    s = np.sqrt(1 + w * w)
    n = np.stack([1 / s, w / s], -1)
    n_y = np.stack([-y / (4 * F * F) / s**3, -1 / (2 * F) / s**3], -1)
    H = np.stack([y * y / (4 * F), y], -1) + d[:, None] * n
    T = np.stack([y / (2 * F), np.ones_like(y)], -1) + d_y[:, None] * n + d[:, None] * n_y
    N = np.stack([T[:, 1], -T[:, 0]], -1) / np.linalg.norm(T, axis=1)[:, None]
    v = np.array([-1.0, 0.0])
    r = v - 2 * (N @ v)[:, None] * N
    to_f = np.array([F, 0.0]) - H
    rho = np.linalg.norm(to_f, axis=1)
    offset = np.arctan2(r[:, 0] * to_f[:, 1] - r[:, 1] * to_f[:, 0], (r * to_f).sum(1))
    half = np.arcsin(D / 2 / rho)
    p = semicircle_cdf(offset + half) - semicircle_cdf(offset - half)
    weight = T[:, 1] * weights
    return float((p * weight).sum() / weight.sum())


def within_3_se(measured, predicted, n):
    se = math.sqrt(max(predicted * (1 - predicted), 0.0) / n)
    return abs(measured - predicted) <= 3 * se + 1e-12, se


@pytest.mark.parametrize("sigma_mrad", [0, 1, 2, 3, 4])
def test_perfect_parabola_matches_the_semi_analytic_gamma(sigma_mrad):
    t = trace(
        design(),
        sun=Sun.pillbox(),
        receiver=LONG,
        rays=400_000,
        seed=11,
        mirror=MirrorOptics(slope_error=1e-3 * sigma_mrad),
    )
    predicted = gamma_parabola(1e-3 * sigma_mrad)
    ok, se = within_3_se(t.gamma, predicted, t.on_mirror)
    assert ok, f"σ {sigma_mrad} mrad: γ {t.gamma:.5f} vs {predicted:.5f} (3 SE = {3 * se:.5f})"
    assert t.end_losses == 0 and t.blocked == 0


def test_semi_analytic_model_reproduces_soltrace():
    # The task's SolTrace runs of the same trough (5.77 m, f 1.71 m, 70 mm tube, pillbox 4.65 mrad):
    # γ = 0.9988 / 0.9851 / 0.9474 at 2 / 3 / 4 mrad, given to 4 decimals. SolTrace perturbs the
    # normal by two N(0, σ) angles (coretrace/surfacenormalerrors.cpp): σ per axis, as here.
    for sigma, soltrace in ((2e-3, 0.9988), (3e-3, 0.9851), (4e-3, 0.9474)):
        assert abs(gamma_parabola(sigma) - soltrace) < 1e-4


def test_a_planted_transverse_slope_error_lowers_gamma_as_predicted():
    # d = A sin(2π y / 0.5 m), A = 0.8 mm: transverse slopes up to ±10 mrad (cos φ · ∂d/∂y).
    A, k = 0.8e-3, 2 * np.pi / 0.5

    def wavy(Y, Z):
        return A * np.sin(k * Y), A * k * np.cos(k * Y), np.zeros_like(Y)

    grid = DeviationGrid.from_function(wavy, focal_length=F, aperture=W, length=L, spacing=0.02, label="wavy")
    t = trace(grid, sun=Sun.pillbox(), receiver=LONG, rays=400_000, seed=5)
    predicted = gamma_cross_section(grid)
    assert predicted < 0.97  # the planted error costs several per cent
    ok, se = within_3_se(t.gamma, predicted, t.on_mirror)
    assert ok, f"γ {t.gamma:.5f} vs predicted {predicted:.5f} (3 SE = {3 * se:.5f})"
    # the same model gives the design's γ = 1
    assert gamma_cross_section(design()) == pytest.approx(1.0, abs=1e-12)


def test_rust_interpolant_and_intersection_agree_with_the_grid():
    rng = np.random.default_rng(3)
    y = np.linspace(-W / 2, W / 2, 13)
    z = np.linspace(-L / 2, L / 2, 9)
    shape = (y.size, z.size)
    grid = DeviationGrid(
        y, z, 1e-3 * rng.normal(size=shape), 1e-3 * rng.normal(size=shape), 1e-3 * rng.normal(size=shape), F, "random"
    )
    from troughscan.optics.trace import prepare_surface

    surf = prepare_surface(grid)
    py, pz = rng.uniform(-W / 2, W / 2, 500), rng.uniform(-L / 2, L / 2, 500)
    for mine, theirs in zip(surf.evaluate(py, pz), grid.evaluate(py, pz)):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-15)
    # Rays toward the sun from the plane x = 0: each hit lies on S(foot) and on its ray.
    o = np.stack([np.zeros(200), rng.uniform(-2.5, 2.5, 200), rng.uniform(-5, 5, 200)], -1)
    u = np.stack([np.ones(200), rng.normal(0, 0.01, 200), rng.normal(0, 0.2, 200)], -1)
    u /= np.linalg.norm(u, axis=1)[:, None]
    hit = surf.intersect(o, u)
    assert (hit["status"] == 0).all()
    fy, fz = hit["foot"].T
    d, d_y, d_z = grid.evaluate(fy, fz)
    w = -fy / (2 * F)
    s = np.sqrt(1 + w * w)
    S = np.stack([fy * fy / (4 * F) + d / s, fy + d * w / s, fz], -1)
    np.testing.assert_allclose(hit["points"], S, atol=1e-10)
    t = ((hit["points"] - o) * u).sum(1)
    np.testing.assert_allclose(hit["points"], o + t[:, None] * u, atol=1e-10)


def test_every_ray_is_accounted_for():
    # Incidence 20° (end losses), the tube's shadow modelled: blocked + hits + misses + end losses
    # = rays on the mirror. The tube's shadow on the aperture is D wide in y at any incidence along
    # z, so the blocked fraction is D/W (binomial 3 SE).
    grid = DeviationGrid.from_function(
        lambda Y, Z: (1e-3 * np.cos(Z), np.zeros_like(Y), -1e-3 * np.sin(Z)),
        focal_length=F,
        aperture=W,
        length=L,
        spacing=0.25,
    )
    rec = Receiver(diameter=D, shading_diameter=D)
    t = trace(grid, sun=Sun.buie(0.2), receiver=rec, rays=300_000, seed=2, incidence=math.radians(20))
    assert t.on_mirror == t.blocked + t.hits + t.misses + t.end_losses
    # The sampling rectangle covers the mirror's shadow along every sun ray: at 20° it is longer
    # than the mirror by tan 20° × the rim's height (0.44 m of 12 m) and some of the drawn rays miss.
    assert t.drawn >= t.on_mirror > 0.9 * t.drawn
    assert int(t.strip_rays.sum()) == t.on_mirror == int(t.band_rays.sum())
    assert int(t.flux.sum()) == t.hits == int(t.strip_hits.sum())
    frac = D / W
    assert abs(t.blocked / t.on_mirror - frac) < 3 * math.sqrt(frac * (1 - frac) / t.on_mirror)
    # End loss at 20°: rays from the last tan(20°)·r of the mirror pass the tube's end.
    assert t.end_losses > 0.01 * t.on_mirror


_DETERMINISM = """
import json, numpy as np
from troughscan.optics import MirrorOptics, Receiver, Sun, trace
from troughscan.surface import DeviationGrid
g = DeviationGrid.from_function(lambda Y, Z: (1e-3 * np.sin(Y) * np.cos(Z), 1e-3 * np.cos(Y) * np.cos(Z),
    -1e-3 * np.sin(Y) * np.sin(Z)), focal_length=1.71, aperture=5.77, length=12.0, spacing=0.3)
t = trace(g, sun=Sun.buie(0.1), receiver=Receiver(), rays=500_000, seed=9,
          mirror=MirrorOptics(slope_error=2e-3, specularity_error=1e-3))
print(json.dumps([t.hits, t.misses, t.end_losses, t.flux.tolist(), t.strip_hits.tolist()]))
"""


def test_the_trace_does_not_depend_on_the_number_of_threads():
    outs = []
    for threads in ("1", "2"):
        env = {**os.environ, "RAYON_NUM_THREADS": threads}
        done = subprocess.run([sys.executable, "-c", _DETERMINISM], env=env, capture_output=True, text=True, check=True)
        outs.append(json.loads(done.stdout))
    assert outs[0] == outs[1]


def test_intercept_factor_reports_the_loss_against_the_design():
    A, k = 0.8e-3, 2 * np.pi / 0.5
    grid = DeviationGrid.from_function(
        lambda Y, Z: (A * np.cos(k * Y), -A * k * np.sin(k * Y), np.zeros_like(Y)),
        focal_length=F,
        aperture=W,
        length=L,
        spacing=0.02,
        label="wavy",
    )
    r = ts.intercept_factor(
        grid, rays=200_000, seed=1, receiver=LONG, curve_rays=50_000, tracking_errors=np.linspace(-12e-3, 12e-3, 13)
    )
    assert r.gamma_design == 1.0  # perfect parabola, pillbox, 70 mm: every ray hits
    assert r.loss == pytest.approx(1.0 - r.gamma)
    assert r.loss > 5 * r.gamma_se
    # γ per strip: the surface does not vary along z, so every strip agrees with the whole (5 SE
    # of a strip's binomial error; 12 strips).
    n = r.tally.strip_rays
    assert np.all(np.abs(r.strip_gamma - r.gamma) < 5 * np.sqrt(r.gamma * (1 - r.gamma) / n))
    # FDx of the planted slope: the central ray turned by 2·slope crosses the receiver plane about
    # 2·slope·r off the axis; of the design: nothing.
    assert np.abs(r.fdx).max() > 5e-3
    # The central rays' closest approach to the axis: ±10 mrad slopes turn them by 20 mrad, 35–60 mm
    # at 1.7–2.9 m, past the tube's 35 mm radius; where the slope crosses zero they pass the axis.
    assert np.abs(r.miss).max() > D / 2
    assert np.abs(r.miss).min() < 1e-3
    assert np.abs(ts.intercept_factor(design(), rays=1000, curves=False).fdx).max() < 1e-12
    # The acceptance curve of a surface symmetric in y (d even) is symmetric about τ = 0.
    acc95 = r.acceptance[0]
    assert acc95.minus < 0 < acc95.plus
    assert abs(acc95.plus + acc95.minus) < 1.5e-3
    d = r.to_dict()
    assert d["rays"] == r.tally.on_mirror and d["intercept_factor_design"] == 1.0


def test_posterior_samples_give_a_measurement_sigma():
    rng = np.random.default_rng(8)
    y, z = np.linspace(-W / 2, W / 2, 30), np.linspace(-L / 2, L / 2, 7)

    def sample(i):
        a = rng.normal(0, 3e-3, size=(y.size, 1)) * np.ones((1, z.size))
        return DeviationGrid(y, z, np.zeros_like(a), a, np.zeros_like(a), F, f"sample {i}")

    grids = [sample(i) for i in range(4)]
    r = ts.intercept_factor(grids, rays=100_000, curves=False)
    assert r.samples_gamma.size == 4
    assert r.gamma == pytest.approx(r.samples_gamma.mean())
    assert r.gamma_sigma == pytest.approx(r.samples_gamma.std(ddof=1))
    assert r.gamma_sigma > 0


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"rays": 0}, "rays"),
        ({"rays": 1.5}, "rays"),
        ({"seed": -1}, "seed"),
        ({"slope_error": float("nan")}, "slope_error"),
        ({"slope_error": 0.2}, "slope_error"),
        ({"incidence": math.radians(85)}, "incidence"),
        ({"tracking_error": float("inf")}, "tracking_error"),
        ({"receiver_diameter": 0.0}, "receiver_diameter"),
        ({"receiver_diameter": 70.0}, "receiver_diameter"),
        ({"reflectivity": 1.5}, "reflectivity"),
        ({"specularity_error": -1e-3}, "specularity_error"),
        ({"sun": "pillbox"}, "sun"),
    ],
)
def test_bad_input_is_an_input_error(kwargs, argument):
    with pytest.raises(InputError) as err:
        ts.intercept_factor(design(), **{"curves": False, "rays": 1000, **kwargs})
    assert err.value.argument == argument


def test_bad_sunshapes_and_surfaces_are_input_errors():
    with pytest.raises(InputError):
        Sun("square", 1.0)
    with pytest.raises(InputError):
        Sun.buie(1.2)
    with pytest.raises(InputError):
        Sun.buie(0.0)
    with pytest.raises(InputError):
        Sun.pillbox(float("nan"))
    with pytest.raises(InputError):
        ts.intercept_factor("grid.npz")
    with pytest.raises(InputError):
        ts.intercept_factor([])
    from troughscan import _core

    g = design()
    with pytest.raises(InputError):
        _core.TraceSurface(g.y, g.z, F, g.deviation[:, :-1], g.slope_y, g.slope_z, g.cross_derivative)
    with pytest.raises(InputError):
        _core.TraceSurface(g.y, g.z, -1.0, g.deviation, g.slope_y, g.slope_z, g.cross_derivative)
    surf = _core.TraceSurface(g.y, g.z, F, g.deviation, g.slope_y, g.slope_z, g.cross_derivative)
    with pytest.raises(InputError):
        surf.intersect(np.zeros((3, 3)), np.zeros((2, 3)))
    common = dict(
        sun_vector=[1.0, 0.0, 0.0],
        sunshape_name="pillbox",
        sunshape_parameter=DELTA,
        sunshape_table=None,
        slope_error=0.0,
        specularity_error=0.0,
        receiver_point=[F, 0, 0],
        receiver_axis=[0, 0, 1],
        receiver_radius=0.035,
        receiver_range=(-6.0, 6.0),
        shading_radius=None,
        rays=10,
        seed=0,
        strips=1,
        bands=1,
        flux_angle_bins=1,
        flux_axial_bins=1,
    )
    for bad in (
        {"sunshape_name": "disc"},
        {"sunshape_name": "table"},
        {"sunshape_table": ([0.0, 1e-3], [1.0, 1.0])},
        {"sunshape_name": "table", "sunshape_table": ([0.0, 1e-3], [1.0, -1.0])},
        {"specularity_error": float("nan")},
        {"receiver_axis": [1, 0, 0]},
        {"strips": 0},
        {"receiver_range": (1.0, 0.0)},
        {"sun_vector": [0.0, 0.0, 0.0]},
        {"sun_vector": [0.1, 0.0, 1.0]},
        {"shading_radius": -1.0},
    ):
        with pytest.raises(InputError):
            _core.trace_intercept(surf, **{**common, **bad})


class _Posterior:
    """A stand-in with a surface model's two methods: a mean grid (the design parabola) and posterior
    samples (zero deviation at the nodes and a random transverse slope a ~ N(0, 12 mrad), the same at
    every node: between nodes the Hermite interpolant's slope runs from a to −a/2), enough for
    intercept_factor's model path."""

    def __init__(self):
        self.y, self.z = np.linspace(-W / 2, W / 2, 30), np.linspace(-L / 2, L / 2, 7)

    def _grid(self, tilt, label):
        a = np.full((self.y.size, self.z.size), tilt)
        return DeviationGrid(self.y, self.z, np.zeros_like(a), a, np.zeros_like(a), F, label)

    def grid(self, spacing=0.05):
        return self._grid(0.0, "mean")

    def sample_grids(self, n, *, seed=0, spacing=0.05):
        rng = np.random.default_rng(seed)
        return [self._grid(rng.normal(0, 12e-3), f"sample {i}") for i in range(n)]


def test_a_surface_model_gives_its_mean_and_the_spread_of_its_samples():
    # The samples do not vary along z and the tube is longer than the mirror, so each sample's γ is
    # the exact cross-section model's (gamma_cross_section): within 3 binomial SE of that prediction
    # (√(γ(1 − γ)/N) for N rays on the mirror; 5 comparisons, a false alarm ~1 % of seeds). A slope
    # whose reflected ray stays inside the tube's angular half-width loses nothing: there the
    # prediction is 1 and the trace must hit with every ray. The tilts of seed 0 are 1.5, −1.6, 7.7,
    # 1.3 and −6.4 mrad: the two large ones lose rays at the rim (2·7.7 + 4.65 > 11.9 mrad; γ 0.9945
    # and 0.9991), so the spread is positive. 200k rays × 7 traces cost about half a second.
    model = _Posterior()
    r = ts.intercept_factor(model, rays=200_000, samples=5, curves=False, receiver=LONG)
    assert r.grid.label == "mean" and r.samples_gamma.size == 5
    assert r.gamma == r.gamma_design == 1.0  # the mean is the design parabola: every ray hits
    assert r.gamma_sigma == pytest.approx(np.std(r.samples_gamma, ddof=1))
    predicted = [gamma_cross_section(g, per_cell_quadrature(g.y)) for g in model.sample_grids(5, seed=r.seed)]
    n = r.tally.on_mirror  # the samples' traces draw the same rays over the same aperture
    for measured, expected in zip(r.samples_gamma, predicted):
        ok, se = within_3_se(measured, expected, n)
        assert ok, f"γ {measured:.5f} vs the cross-section model's {expected:.5f} (3 SE = {3 * se:.5f})"
    assert min(predicted) < 0.999 and r.gamma_sigma > 0


def test_progress_counts_every_trace_and_does_not_change_the_answer():
    # Two posterior samples and the curves: main + design + 2 samples + one trace per curve point.
    grids = [design(), design(), design()]
    calls = []
    kw = dict(rays=2000, curve_rays=2000, tracking_errors=(0.0, 1e-3), added_slope_errors=(0.0,))
    r = ts.intercept_factor(grids, progress=lambda done, total: calls.append((done, total)), **kw)
    total = 2 + 2 + 2 + 1
    assert calls == [(k, total) for k in range(1, total + 1)]
    assert r.gamma == ts.intercept_factor(grids, **kw).gamma


def _wavy(amplitude, spacing=0.25):
    k = 2 * np.pi / 0.5
    return DeviationGrid.from_function(
        lambda Y, Z: (amplitude * np.cos(k * Y), -amplitude * k * np.sin(k * Y), np.zeros_like(Y)),
        focal_length=F,
        aperture=W,
        length=L,
        spacing=spacing,
        label=f"wavy {amplitude}",
    )


def _same_tally(a, b):
    return all(
        np.array_equal(getattr(a, f), getattr(b, f))
        for f in ("drawn", "on_mirror", "blocked", "hits", "misses", "end_losses")
        + ("strip_rays", "strip_hits", "band_rays", "band_hits", "flux")
    )


def test_design_from_reuses_the_design_trace_and_changes_nothing():
    # The design trace depends on the nodes, rays and optics only: a second surface on the same nodes
    # gets the same design tally from an earlier result as from its own trace, and one trace fewer.
    kw = dict(rays=20_000, seed=4, sun=Sun.gaussian(2e-3), slope_error=1e-3, tracking_error=1e-3, curves=False)
    first = ts.intercept_factor(_wavy(0.8e-3), **kw)
    calls = []
    fresh = ts.intercept_factor(_wavy(0.4e-3), **kw)
    reused = ts.intercept_factor(
        _wavy(0.4e-3), design_from=first, progress=lambda done, total: calls.append(total), **kw
    )
    assert calls == [1]
    assert _same_tally(reused.design_tally, fresh.design_tally)
    assert _same_tally(reused.tally, fresh.tally)
    timing = ("rays_per_second",)  # of the main trace: the clock's, not the trace's
    doc = lambda r: json.dumps({k: v for k, v in r.to_dict().items() if k not in timing})  # noqa: E731
    assert doc(reused) == doc(fresh)
    assert fresh.gamma != first.gamma  # the surfaces differ, their designs do not


@pytest.mark.parametrize(
    "change",
    [
        {"rays": 20_001},
        {"seed": 5},
        {"sun": Sun.pillbox()},
        {"slope_error": 2e-3},
        {"tracking_error": 0.0},
        {"incidence": 0.1},
        {"strips": 6},
        {"receiver": LONG},
        {"grid": _wavy(0.4e-3, spacing=0.2)},
        {
            "grid": DeviationGrid.from_function(
                lambda Y, Z: (np.zeros_like(Y),) * 3, focal_length=1.8, aperture=W, length=L, spacing=0.25
            )
        },
    ],
)
def test_design_from_of_another_trace_is_an_input_error(change):
    kw = dict(rays=20_000, seed=4, sun=Sun.gaussian(2e-3), slope_error=1e-3, tracking_error=1e-3, curves=False)
    first = ts.intercept_factor(_wavy(0.8e-3), **kw)
    change = dict(change)
    grid = change.pop("grid", _wavy(0.4e-3))
    with pytest.raises(InputError) as err:
        ts.intercept_factor(grid, design_from=first, **{**kw, **change})
    assert err.value.argument == "design_from"
    with pytest.raises(InputError):
        ts.intercept_factor(grid, design_from=first.to_dict(), **kw)
