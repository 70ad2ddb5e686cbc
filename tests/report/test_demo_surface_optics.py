"""The demo's surface and optics stages and their truth, on a cloud sampled from the planted surface.

The demo fits the surface model to the inspection's aligned cloud and ray-traces it; its truth section
compares the fit with the exact planted surface (:func:`planted_surface`) and the measured γ with the
planted surface's. Here the cloud is drawn directly from the planted as-built collector (the demo's
gravity + torsion case: sag, twist, Table 6 focal lengths, two dents) — its rear face, as the scanners
see it, with Gaussian noise — so the test runs in seconds and knows what the answer must be.
"""

import json
from html.parser import HTMLParser

import numpy as np
import pytest
import tomllib

from troughscan.collector import AsBuilt, Collector, LoadCase
from troughscan.collector.planted_surface import planted_surface
from troughscan.geometry.transforms import make, rotation_about_axis
from troughscan.optics import write_outputs as write_optics
from troughscan.report.config import StudyConfig
from troughscan.report.study import optics_options, shape_truth
from troughscan.report.truth import SHAPE_COVERAGE_K, surface_truth, transverse_and_axial_slopes
from troughscan.report.user_report import write_user_report
from troughscan.surface import fit_surface
from troughscan.surface import write_outputs as write_surface

C = Collector.paper_prototype()
LOAD = AsBuilt().load(LoadCase.gravity_torsion())
#: Point noise (m) of the synthetic cloud: the paper's ~3 mm.
NOISE = 0.003
#: Points per m² of the synthetic cloud: the quick demo's (~600,000 merged points on the 69 m² shell). The fit
#: needs ≥ 5 points in a 3 cm cell, and the dents (slopes to 28 mrad, most of γ's loss) need them all.
DENSITY = 9000


def rear_cloud(rng, load, T=None):
    """Noisy points of the loaded rear face (collector frame, m): the simulator's construction — the
    reference rear point P(y₀) − t·n(y₀) moved by the load's field at it — at DENSITY per m², with
    NOISE along the normal; ``T`` moves the cloud rigidly (a best-fit's error)."""
    n = int(DENSITY * C.aperture * C.length)
    y0 = rng.uniform(-C.aperture / 2, C.aperture / 2, n)
    z0 = rng.uniform(-C.length / 2, C.length / 2, n)
    normal = C.surface_normal(y0)
    X = np.column_stack([C.surface_x(y0), y0, z0]) - C.rear_offset * normal
    Q = X + load.displacement(X, C) + rng.normal(0.0, NOISE, n)[:, None] * normal
    if T is not None:
        Q = Q @ T[:3, :3].T + T[:3, 3]
    return Q


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(7)
    # A best-fit error of the size the quick demo reports (≈ 0.01°, ≈ 0.5 mm): the surface is compared
    # in the frame the cloud is in, γ in the true frame.
    T = make(rotation_about_axis([0.0, 0.0, 1.0], 1.5e-4), [0.0004, -0.0003, 0.0])
    cloud = rear_cloud(rng, LOAD, T)
    # Lengthscales from 0.4 m, not the quick demo's 0.35 m: 3× faster, and on this cloud (normal noise
    # only, no scanner artefacts) γ comes out within 0.4 of its uncertainty of the planted γ (measured).
    surf = fit_surface(cloud, C, min_lengthscale=0.4)
    okw = optics_options(StudyConfig(quick=True, seed=3))
    from troughscan.optics import intercept_factor

    opt = intercept_factor(surf, **okw)
    surface, optics = shape_truth(surf, opt, C, LOAD, T, okw)
    return surf, opt, surface, optics


def test_the_fitted_surface_matches_the_planted_one_within_its_sigma(fitted):
    """Deviation and slope errors against the exact planted surface: about 95 % of the nodes within
    2σ (a calibrated posterior; the fit's rejection of no real artefacts here leaves nothing to bias
    it), the deviation to a fraction of the 3 mm noise, and the module's RMS SDx to the issue's 0.2 mrad."""
    _, _, st, _ = fitted
    k = SHAPE_COVERAGE_K
    for name in ("deviation", "sdx", "sdy"):
        # ≥ 85 %: the nominal 95 % less the deficit of a posterior that is calibrated on average but
        # not at the dents' rims and the knots' kinks (a few % of the nodes), which a smooth kernel rounds.
        assert st[f"{name}_within_{k:g}sigma"] >= 0.85, (name, st)
        assert st[f"{name}_within_1sigma"] >= 0.5, (name, st)
    assert st["deviation_rms_error_mm"] < 0.5
    # The model's module RMS SDx (posterior mean over samples, area-weighted) within the 0.2 mrad.
    assert abs(st["model_statistics"]["sdx_rms_mrad"] - st["sdx_rms_planted_mrad"]) < 0.2
    assert st["sdx_rms_planted_mrad"] > 1.0  # the dents and the focal lengths make real slopes


def test_the_measured_intercept_factor_is_within_its_uncertainty_of_the_planted(fitted):
    """γ of the measured surface against γ of the exact planted surface traced the same way: within
    k = 2 of the stated uncertainty (posterior σ ⊕ Monte-Carlo error), and below the design's."""
    _, opt, _, ot = fitted
    assert ot["within_uncertainty"], ot
    assert ot["intercept_factor_measured_sigma"] is not None and ot["intercept_factor_measured_sigma"] > 0
    assert ot["intercept_factor_planted"] < ot["intercept_factor_design"]
    assert ot["intercept_factor_measured"] == pytest.approx(opt.gamma)
    assert 0.5 < ot["intercept_factor_planted"] < 1.0


def test_surface_truth_counts_errors_against_sigma():
    """The node fractions are what they say: a planted grid offset by exactly 1.5σ everywhere is within
    2σ at every node and within 1σ at none."""
    g = planted_surface(C, LOAD, spacing=0.25)
    sigma = {"deviation": np.full(g.deviation.shape, 1e-3), "sdx": np.full(g.deviation.shape, 1e-4)}
    sigma["sdy"] = sigma["sdx"]
    shifted = type(g)(g.y, g.z, g.deviation + 1.5e-3, g.slope_y, g.slope_z, g.focal_length, "shifted")
    st = surface_truth(shifted, sigma, g)
    assert st["deviation_within_2sigma"] == 1.0 and st["deviation_within_1sigma"] == 0.0
    assert st["deviation_rms_error_mm"] == pytest.approx(1.5)
    assert st["sdx_rms_error_mrad"] == 0.0 and st["sdx_within_1sigma"] == 1.0
    sdx, _ = transverse_and_axial_slopes(g)
    # Area-weighted over the aperture (trapezoid rule, as the model's own statistics).
    area = np.ptp(g.y) * np.ptp(g.z)
    mean_square = np.trapezoid(np.trapezoid(sdx**2, g.z, axis=1), g.y) / area
    assert st["sdx_rms_planted_mrad"] == pytest.approx(1e3 * np.sqrt(mean_square))


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.figures = set(), set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and "id" in a:
            self.tables.add(a["id"])
        elif tag == "figure" and "id" in a:
            self.figures.add(a["id"])


def test_the_user_report_has_the_surface_and_optics_sections(fitted, tmp_path):
    surf, opt, _, _ = fitted
    write_surface(tmp_path / "surface", surf, name="synthetic")
    write_optics(tmp_path / "optics", opt, name="synthetic")
    doc = json.loads((tmp_path / "optics" / "optics.json").read_text())
    assert doc["intercept_factor"] == pytest.approx(opt.gamma)
    rep = write_user_report(
        tmp_path / "report.html", surface_dir=tmp_path / "surface", optics_dir=tmp_path / "optics", argv=[]
    )
    p = _Collect()
    p.feed(rep.html.read_text())
    assert {"surface", "surface-bays", "optics", "optics-strips"} <= p.tables
    assert any(f.startswith("surface-") for f in p.figures) and any(f.startswith("optics-") for f in p.figures)
    assert (rep.tables_dir / "optics.csv").is_file()
    # The same folders through `troughscan report --surface D --optics D`.
    from troughscan.cli import main

    out = tmp_path / "cli.html"
    assert (
        main(
            [
                "report",
                "--out",
                str(out),
                "--surface",
                str(tmp_path / "surface"),
                "--optics",
                str(tmp_path / "optics"),
                "--quiet",
            ]
        )
        == 0
    )
    p = _Collect()
    p.feed(out.read_text())
    assert {"surface", "optics"} <= p.tables


def test_the_optics_table_of_the_study_config():
    """``[optics]`` keys reach intercept_factor (a sun as {shape, parameter}), over the quick defaults;
    ``[surface]`` and ``[optics]`` survive the TOML round trip; a malformed sun is an InputError."""
    from troughscan.errors import InputError
    from troughscan.optics import Sun
    from troughscan.report.study import QUICK_OPTICS

    cfg = StudyConfig(quick=True, seed=5, optics={"rays": 1000, "sun": {"shape": "buie", "parameter": 0.1}})
    okw = optics_options(cfg)
    assert okw["rays"] == 1000 and okw["seed"] == 5 and okw["samples"] == QUICK_OPTICS["samples"]
    assert okw["sun"] == Sun("buie", 0.1)
    assert optics_options(StudyConfig()) == {"seed": 0}
    cfg.surface = {"min_lengthscale": 0.5}
    again = StudyConfig.from_dict(tomllib.loads(cfg.to_toml()))
    assert again.surface == {"min_lengthscale": 0.5} and again.optics["sun"] == {"shape": "buie", "parameter": 0.1}
    with pytest.raises(InputError, match="sun"):
        optics_options(StudyConfig(optics={"sun": {"kind": "pillbox"}}))


def test_shape_truth_reuses_the_measurement_design_trace_without_changing_it(fitted, monkeypatch):
    """The planted and the aligned surfaces' traces reuse the measured one's design trace; tracing the
    design again in each gives the very same truth."""
    import troughscan.optics as optics

    surf, opt, _, optics_doc = fitted
    given = []
    original = optics.intercept_factor

    def fresh(surface, **kw):
        given.append(kw.pop("design_from", None))
        return original(surface, **kw)

    monkeypatch.setattr(optics, "intercept_factor", fresh)
    T = make(rotation_about_axis([0.0, 0.0, 1.0], 1.5e-4), [0.0004, -0.0003, 0.0])
    _, again = shape_truth(surf, opt, C, LOAD, T, optics_options(StudyConfig(quick=True, seed=3)))
    assert given == [opt, opt]
    assert json.dumps(again) == json.dumps(optics_doc)
