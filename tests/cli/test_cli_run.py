"""``troughscan run`` end to end on a site-style E57 (issue 12): the scans of a simulated 12-station
campaign written as one E57 (header poses = the approximate ones, no collector description), run
with nothing but the reference model, give the same Tables 3/5/6 as the demo's path on the same
scans, where the collector is known.

The demo's path crops with the collector box in the world frame, which is the reference scan's
*approximate* pose (≈1° and ≈12 cm off the collector frame in this campaign); ``run`` finds the
collector frame by the alignment. So Table 3 is compared with the residuals inside the collector
box posed by the simulation's truth (the same samples: identical when the two boxes agree), and
Tables 5/6 with the demo's best-fit and strip fits, which do not depend on the box to first order
(the gate and the strips' own rejection decide which points count).
"""

import json

import numpy as np
import pytest

import troughscan as ts
from troughscan.alignment import CollectorBox
from troughscan.cli import main
from troughscan.focus.strips import PAPER_STRIP_Z, strip_focus
from troughscan.geometry.transforms import invert
from troughscan.io.campaign_files import load_campaign
from troughscan.io.inspection_files import read_reference_mesh
from troughscan.pipeline import design_focal_length, floor_height, strip_centres
from troughscan.registration import collector_region, merge_scans
from troughscan.registration.residuals import campaign_residuals
from troughscan.scanner.instrument import Scanner

#: The issue's criterion for the same tables (mm).
SAME_MM = 0.05


@pytest.fixture(scope="module")
def e57_campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "sim"
    # The collector's default mesh: on the coarse (0.1, 0.25) one the multi-view refinement reaches its
    # 30-iteration limit before its convergence test (measured), and `run` rightly exits 1.
    sim = ts.simulate_campaign(load="gravity", scanner=Scanner.focus3d_120s(resolution=32), seed=0)
    sim.write(out, format="e57")
    return out


@pytest.fixture(scope="module")
def run_dir(e57_campaign):
    out = e57_campaign.parent / "run"
    code = main(
        [
            "run",
            str(e57_campaign / "scans.e57"),
            "--reference",
            str(e57_campaign / "reference.ply"),
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    return out


def _json(path):
    return json.loads(path.read_text())


def test_run_writes_every_stage_as_a_run_folder(run_dir):
    for stage in ("registration", "alignment", "inspection", "focus"):
        assert _json(run_dir / stage / "manifest.json")["format"] == "troughscan-run/1"
    top = _json(run_dir / "manifest.json")
    assert top["command"] == "run"
    assert (run_dir / "report.html").stat().st_size > 10_000
    assert (run_dir / "inspection" / "aligned.las").is_file()
    crop = top["results"]["crop"]
    assert crop["kept"] > 0 and crop["cut"] > crop["kept"]  # the room is most of a scan
    # The design focal length was taken because the model agrees with it, and said so.
    assert any("design focal length 1.7100 m" in n for n in top["results"]["notes"])


def test_run_gives_the_demo_paths_tables(e57_campaign, run_dir):
    doc = _json(e57_campaign / "campaign.json")
    _, scans, _ = load_campaign(e57_campaign / "scans.e57")
    mesh = read_reference_mesh(e57_campaign / "reference.ply")
    collector = ts.Collector.paper_prototype()
    reg = _json(run_dir / "registration" / "registration.json")
    T_world_scan = [np.array(s["T_world_scan"]) for s in reg["scans"]]

    # Table 3 inside the collector box posed by the truth.
    k = reg["reference_scan"]
    T_world_collector = T_world_scan[k] @ invert(np.array(doc["scans"][k]["T_world_scan"]))
    box = CollectorBox(*collector_region(collector, margin=0.35), T_world_collector)
    truth_box = campaign_residuals(scans, T_world_scan, box, seed=0)
    for r, s in zip(truth_box, reg["scans"]):
        assert abs(r.sigma_mm - s["residual_sigma_mm"]) <= SAME_MM
        assert abs(r.mean_mm - s["residual_mean_mm"]) <= SAME_MM

    # Tables 5 and 6 the demo's way: world-frame box, best-fit from the identity, strips.
    region = collector_region(collector, margin=0.35)
    cloud, _ = merge_scans(scans, T_world_scan, region=region)
    ins = ts.inspect(cloud, mesh, gate=0.20)
    got = _json(run_dir / "inspection" / "inspection.json")
    for key in ("mean_mm", "sigma_mm", "rms_mm"):
        assert abs(getattr(ins.statistics, key) - got[key]) <= SAME_MM, key
    table = strip_focus(
        ins.aligned(cloud),
        z=PAPER_STRIP_Z,
        rear_offset=collector.rear_offset,
        alignment_displacement=ins.statistics.mean_mm * 1e-3,
        nominal_focal_length=collector.focal_length,
        alignment=ins,
    )
    strips = _json(run_dir / "focus" / "focus.json")["strips"]
    assert [s["z_m"] for s in strips] == list(PAPER_STRIP_Z)
    for a, b in zip(table, strips):
        assert abs(a.delta_x_mm - b["delta_x_mm"]) <= SAME_MM
        assert abs(a.focal_length_mm - b["focal_length_mm"]) <= SAME_MM


def test_each_stage_reruns_alone_on_the_run_folder(e57_campaign, run_dir, tmp_path):
    """``inspect`` on the run's merged cloud from the alignment's pose, then ``focus`` on its aligned
    cloud, reproduce the run's inspection (the stage folders carry what the next stage needs)."""
    insp, foc = tmp_path / "insp", tmp_path / "focus"
    args = [str(run_dir / "registration" / "merged.ply"), "--reference", str(e57_campaign / "reference.ply")]
    init = str(run_dir / "alignment" / "T_reference_cloud.json")
    assert main(["inspect", *args, "--init", init, "--out", str(insp), "--quiet", "--no-figures"]) == 0
    a, b = _json(insp / "inspection.json"), _json(run_dir / "inspection" / "inspection.json")
    assert abs(a["rms_mm"] - b["rms_mm"]) <= 1e-3
    assert main(["focus", str(insp / "aligned.ply"), "--out", str(foc), "--quiet"]) == 0
    dx = [s["delta_x_mm"] for s in _json(foc / "focus.json")["strips"]]
    ref = [s["delta_x_mm"] for s in _json(run_dir / "focus" / "focus.json")["strips"]]
    assert np.allclose(dx, ref, atol=0.01)


def test_the_models_own_strips_and_focal_length():
    collector = ts.Collector.paper_prototype()
    mesh = collector.mesh(load=ts.LoadCase.gravity(), resolution=(0.1, 0.25)).select(ts.Part.structure())
    assert strip_centres(mesh) == PAPER_STRIP_Z  # midway between the ribs, 0.2 m inside the ends
    assert design_focal_length(1.7093) == collector.focal_length
    with pytest.raises(ts.errors.InputError, match="--focal-length"):
        design_focal_length(1.49)  # an LS-2-class model: Δx against 1.71 m would be garbage


def test_floor_height_from_the_data(rng):
    lo, hi = np.array([-1.0, -3.0, -6.0]), np.array([1.0, 3.0, 6.0])
    floor = np.column_stack(
        [rng.uniform(-1, 1, 5000), -3.2 + 0.003 * rng.standard_normal(5000), rng.uniform(-6, 6, 5000)]
    )
    shell = rng.uniform(lo, hi, (20000, 3))
    assert abs(floor_height(np.vstack([floor, shell]), lo, hi) + 3.2) < 0.005
    assert floor_height(shell, lo, hi) is None  # nothing below the structure: no floor


def test_inspect_crops_the_room_it_is_given(tmp_path, rng):
    """A merged cloud with the room in it (floor under the collector, a wall, scaffolding near the
    shell): ``inspect`` cuts everything outside the collector box and the floor it finds, counts it,
    and reads the deviations of the structure alone; ``--crop none`` keeps the room."""
    from troughscan.alignment.align import _surface_samples
    from troughscan.io.meshes import write_mesh
    from troughscan.io.ply import write_points_ply

    collector = ts.Collector.paper_prototype()
    mesh = collector.mesh(load=ts.LoadCase.gravity(), resolution=(0.1, 0.25)).select(ts.Part.structure())
    shell = _surface_samples(mesh.select([ts.Part.REAR]), 0.05)
    shell = shell + 0.003 * rng.standard_normal(shell.shape)
    floor_y = -collector.vertex_height
    n = 20_000
    floor = np.column_stack([rng.uniform(-3, 3, n), floor_y + 0.003 * rng.standard_normal(n), rng.uniform(-8, 8, n)])
    wall = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(floor_y, 2, n), np.full(n, 7.5)])
    # A scaffold pole behind the shell, outside the box.
    pole = np.column_stack([np.full(2000, -0.95), rng.uniform(-2, 2, 2000), np.full(2000, 0.5)])
    room = np.vstack([floor, wall, pole])
    write_mesh(tmp_path / "reference.ply", mesh)
    write_points_ply(tmp_path / "cloud.ply", np.vstack([shell, room]))
    args = [str(tmp_path / "cloud.ply"), "--reference", str(tmp_path / "reference.ply"), "--quiet", "--no-figures"]
    assert main(["inspect", *args, "--out", str(tmp_path / "auto")]) == 0
    assert main(["inspect", *args, "--crop", "none", "--out", str(tmp_path / "none")]) == 0
    auto = _json(tmp_path / "auto" / "manifest.json")["results"]
    assert abs(auto["crop"]["floor_y_m"] - floor_y) < 0.005
    assert auto["crop"]["kept"] == shell.shape[0]  # every structure point, no room point
    assert auto["crop"]["cut"] == room.shape[0]
    # The shell's noise is 3 mm: with the room cut the RMS is that noise (to its sampling error).
    assert abs(auto["rms_mm"] - 3.0) < 0.15
    none = _json(tmp_path / "none" / "manifest.json")["results"]
    assert none["crop"]["cut"] == 0 and none["rms_mm"] > auto["rms_mm"]


def test_registered_scans_skip_the_icp_and_give_the_same_tables(e57_campaign, run_dir):
    """Scans whose poses are final (here: the run's own registration) go through ``run_campaign``
    with ``registered=True``: no ICP, and the same Tables 3 and 5 (the same poses, the same box)."""
    from troughscan.pipeline import run_campaign

    _, scans, _ = load_campaign(e57_campaign / "scans.e57")
    reg = _json(run_dir / "registration" / "registration.json")
    for s, r in zip(scans, reg["scans"]):
        s.T_world_scan = np.array(r["T_world_scan"])
    mesh = read_reference_mesh(e57_campaign / "reference.ply")
    result = run_campaign(scans, mesh, registered=True, focal_length=1.71)
    assert result.registration.scheme == "given" and result.registration.pairwise == {}
    for a, b in zip(result.registration.residuals, reg["scans"]):
        assert abs(a.sigma_mm - b["residual_sigma_mm"]) < 1e-9
    got = _json(run_dir / "inspection" / "inspection.json")
    assert abs(result.inspection.statistics.rms_mm - got["rms_mm"]) < 1e-6


@pytest.mark.parametrize("crop", ["1,2,3", "0,1,0,1,1,0", "a,b"])
@pytest.mark.parametrize("command", ["run", "inspect"])
def test_a_bad_crop_is_refused_before_any_work(command, crop, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(
            [
                command,
                str(tmp_path / "absent.e57"),
                "--reference",
                "absent.ply",
                "--out",
                str(tmp_path / "o"),
                "--crop",
                crop,
            ]
        )
    assert exc.value.code == 2
    assert "--crop" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_run_models_the_surface_and_traces_it_against_the_planted_truth(run_dir):
    """The surface and optics stages of ``run``: run folders of their own (optics reading the surface
    stage's model), the surface within its σ of the simulator's exact loaded face, and γ of the measured
    surface within its stated uncertainty of γ of that face traced the same way."""
    from troughscan.collector import LoadCase
    from troughscan.collector.planted_surface import planted_surface
    from troughscan.optics import intercept_factor
    from troughscan.surface import SurfaceModel

    for stage in ("surface", "optics"):
        assert _json(run_dir / stage / "manifest.json")["format"] == "troughscan-run/1"
    inputs = [i["path"] for i in _json(run_dir / "optics" / "manifest.json")["inputs"]]
    assert any(p.endswith("surface_model.npz") for p in inputs)
    top = _json(run_dir / "manifest.json")["results"]
    optics = _json(run_dir / "optics" / "optics.json")
    assert top["intercept_factor"] == optics["intercept_factor"]

    # The campaign is the gravity case with no as-built deviation: the run's frame is the true one
    # to the best-fit's error (≈ 0.01°, < 1 mm), and the planted surface is the gravity-loaded face.
    collector = ts.Collector.paper_prototype()
    model = SurfaceModel.load(run_dir / "surface" / "surface_model.npz")
    grid = model.grid()
    planted = planted_surface(collector, LoadCase.gravity(), y=grid.y, z=grid.z)
    err = grid.deviation - planted.deviation
    s_d, _, _ = model.grid_sigma()
    # 3 mm point noise at the 1/32 campaign's density: the mean is known to a fraction of a millimetre;
    # about 95 % of the nodes within 2σ for a calibrated posterior (≥ 85 %: the frame error of the
    # best-fit is not in the model's σ).
    assert np.sqrt(np.mean(err**2)) < 0.5e-3
    assert np.mean(np.abs(err) <= 2 * s_d) >= 0.85
    truth = intercept_factor(planted, rays=optics["rays_drawn"], seed=0, curves=False)
    u = np.hypot(optics["intercept_factor_sigma"], optics["intercept_factor_se"])
    assert abs(optics["intercept_factor"] - truth.gamma) <= 2 * u
    html = (run_dir / "report.html").read_text()
    assert 'id="surface"' in html and 'id="optics"' in html
