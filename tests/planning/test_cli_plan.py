"""``troughscan plan`` writes its files; ``troughscan simulate --stations`` takes the plan's campaign;
bad input ends in one line and exit status 2; the paper's stations stay the default, bit-identical."""

import json

import numpy as np
import pytest
from scipy.stats import norm

import troughscan as ts
from troughscan.cli import main
from troughscan.focus.strips import PAPER_STRIP_Z
from troughscan.io.ply import read_mesh_ply
from troughscan.scanner.simulate import load_stations


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "plan"
    # A coarse candidate grid (4 m) and a strip-σ budget of 0.6 mm given (on that grid, matching the
    # paper's stations' worst strip σ at 1/32, 0.51 mm, takes 15 stations; the library's tests check
    # that default on a 2 m grid).
    args = ["plan", "--out", str(out), "--resolution", "32", "--spacing", "4", "--max-strip-sigma", "0.6", "--quiet"]
    assert main(args) == 0
    return out


def test_plan_writes_the_plan_the_figure_and_a_campaign(plan_dir):
    doc = json.loads((plan_dir / "plan.json").read_text())
    plan, paper = doc["plan"], doc["paper"]
    assert plan["goals_met"] and plan["coverage"] >= 0.98 and plan["registration_components"] == 1
    assert paper["station_count"] == 12 and not paper["goals_met"]
    assert doc["comparison"]["plan"]["stations"] == plan["station_count"] < 12
    assert all(len(p["eigenvalues"]) == 6 for p in plan["pairs"])
    # Each strip's predicted Δx σ against the goal given, for both station sets.
    assert (
        doc["goals"]["max_strip_sigma_m"] == pytest.approx(0.6e-3) and doc["goals"]["max_strip_sigma_from"] == "given"
    )
    assert plan["max_strip_sigma_mm"] == pytest.approx(0.6) == paper["max_strip_sigma_mm"]
    assert len(plan["strips"]) == 8 and all(s["sigma_within_goal"] for s in plan["strips"])
    assert max(s["delta_x_sigma_mm"] for s in plan["strips"]) == pytest.approx(plan["strip_sigma_max_mm"])
    assert plan["strip_sigma_max_mm"] <= 0.6
    assert 0 < doc["comparison"]["paper"]["strip_sigma_max_mm"] < 0.6  # the paper's 12 stations: ≈ 0.51 mm
    assert (plan_dir / "plan.png").stat().st_size > 20_000
    camp = json.loads((plan_dir / "campaign.json").read_text())
    assert len(camp["stations"]) == len(camp["scans"]) == plan["station_count"]
    assert json.loads((plan_dir / "manifest.json").read_text())["command"] == "plan"


@pytest.fixture(scope="module")
def sim_dir(plan_dir, tmp_path_factory):
    """The plan's campaign simulated at 1/32 by ``troughscan simulate --stations``."""
    out = tmp_path_factory.mktemp("sim") / "sim"
    code = main(
        ["simulate", "--out", str(out), "--stations", str(plan_dir / "campaign.json"), "--resolution", "32", "--quiet"]
    )
    assert code == 0
    return out


def test_simulate_takes_the_plans_stations(plan_dir, sim_dir):
    planned = json.loads((plan_dir / "campaign.json").read_text())["stations"]
    written = json.loads((sim_dir / "campaign.json").read_text())["scans"]
    assert len(written) == len(planned)
    for p, w in zip(planned, written):
        assert np.allclose(p["T_world_scan"], w["T_world_scan"])  # the planned pose is the true one
        assert w["points"] > 10_000 and (sim_dir / w["file"]).is_file()


def test_run_measures_the_plans_campaign(sim_dir, tmp_path, planted_delta_x):
    # The plan's campaign through `troughscan run` (registration from the approximate station poses,
    # alignment to the reference by its shape, the crop above the floor found in the data, best-fit,
    # focus): every strip's Δx within the σ the focus stage reports of the planted Δx (the noise-free
    # strip fit of the reference), at a family-wise 95 % over the 8 strips (Bonferroni, two-sided:
    # k = 2.73). Measured at 1/32: errors −0.53…+1.11 mm, at most 2.0 σ (σ 0.5–0.6 mm); the best-fit's
    # mean deviation −0.04 mm (the floor cut off: its points would pull it to ≈ −0.4 mm).
    out = tmp_path / "run"
    reference = sim_dir / "reference.ply"
    code = main(["run", str(sim_dir / "campaign.json"), "--reference", str(reference), "--out", str(out), "--quiet"])
    assert code == 0 and (out / "report.html").is_file()
    strips = json.loads((out / "focus" / "focus.json").read_text())["strips"]
    assert [s["z_m"] for s in strips] == list(PAPER_STRIP_Z)
    err = np.array([s["delta_x_mm"] for s in strips]) - planted_delta_x(read_mesh_ply(reference))
    sigma = np.array([s["delta_x_sigma_total_mm"] for s in strips])
    k = norm.ppf(1.0 - 0.05 / (2 * len(strips)))
    assert np.all(np.abs(err) <= k * sigma), (err, sigma)
    crop = json.loads((out / "alignment" / "alignment.json").read_text())["crop"]
    assert crop["floor_y_m"] == pytest.approx(-ts.Collector.paper_prototype().vertex_height, abs=0.01)
    assert abs(json.loads((out / "inspection" / "inspection.json").read_text())["mean_mm"]) < 0.2


def test_the_papers_campaign_stays_the_default_and_bit_identical(scanner32):
    collector = ts.Collector.paper_prototype()
    a = ts.simulate_campaign(collector, scanner=scanner32, seed=4, stations=[1], resolution=(0.1, 0.25))
    paper = ts.Campaign.paper(collector, scanner32, seed=4)
    b = ts.simulate_campaign(collector, scanner=scanner32, seed=4, stations=[1], resolution=(0.1, 0.25), campaign=paper)
    assert np.array_equal(a.scans[0].points, b.scans[0].points)
    assert np.array_equal(a.scans[0].T_world_scan, b.scans[0].T_world_scan)


def test_bad_input_ends_in_one_line_and_status_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[collector\n")
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[collector]\nfocal_length = -1.0\n")
    cases = [
        (["--collector", str(bad)], "not valid TOML"),
        (["--collector", str(wrong)], "[collector] focal_length: must be > 0"),
        (["--max-stations", "0"], "must be an integer ≥ 1, got 0 (--max-stations)"),
        (["--coverage", "1.5"], "must lie in (0, 1], got 1.5 (--coverage)"),
        (["--max-strip-sigma", "-0.2"], "must be > 0 mm and finite, got -0.2 (--max-strip-sigma)"),
    ]
    for extra, message in cases:
        code = main(["plan", "--out", str(tmp_path / "out"), "--quiet", *extra])
        err = capsys.readouterr().err.strip()
        assert code == 2
        assert len(err.splitlines()) == 1 and err.startswith("troughscan plan: error: ") and message in err
    stations = tmp_path / "stations.json"
    stations.write_text('{"stations": [{"name": "a", "T_world_scan": [[1, 0], [0, 1]]}]}')
    with pytest.raises(ts.FileFormatError, match=r"stations\[0\]\.T_world_scan: expected a 4x4 matrix"):
        load_stations(stations)
    code = main(["simulate", "--out", str(tmp_path / "sim"), "--stations", str(stations), "--quiet"])
    assert code == 2 and "expected a 4x4 matrix" in capsys.readouterr().err
