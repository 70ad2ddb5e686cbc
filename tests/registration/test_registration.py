"""Registration of the simulated paper campaign against the simulator's truth (§3.2.1, Table 3)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from troughscan import ConvergenceError, InputError, Scan, register_scans
from troughscan.collector.model import Collector
from troughscan.geometry.transforms import apply, invert, rotation_angle_deg
from troughscan.io.ply import read_points_ply
from troughscan.registration.merge import collector_region, merge_scans
from troughscan.scanner.instrument import Scanner
from troughscan.scanner.simulate import simulate_campaign

# 1/32 resolution keeps the 12-scan campaign small (0.4 M points per scan); the full-density
# targets (stride 1) then match the point density the default stride 3 gives at the paper's 1/8.
FAST = dict(target_stride=1, source_points=30_000, residual_points=40_000)
REGION = collector_region(Collector.paper_prototype().to_dict())


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(load="gravity", scanner=Scanner.focus3d_120s(resolution=32), seed=0)


@pytest.fixture(scope="module")
def registered(campaign):
    return {
        scheme: register_scans(campaign.scans, reference=1, scheme=scheme, residual_region=REGION, **FAST)
        for scheme in ("star", "multiview")
    }


def pose_errors(reg, scans):
    """Per scan: rotation error (deg) and translation error at the scan's data centre (mm) of the
    pose relative to the reference scan."""
    ref = scans[reg.reference].truth.T_world_scan
    out = []
    for k, s in enumerate(scans):
        est = reg.T_reference_scan(k)
        tru = invert(ref) @ s.truth.T_world_scan
        c = s.points[::20].mean(axis=0)[None]
        out.append(
            (
                rotation_angle_deg((invert(tru) @ est)[:3, :3]),
                1e3 * float(np.linalg.norm(apply(est, c) - apply(tru, c))),
            )
        )
    return np.array(out)


def test_poses_recovered_to_paper_accuracy(campaign, registered):
    # The approximate poses start centimetres and about a degree off.
    start = pose_errors(
        type(
            "R",
            (),
            {
                "reference": 1,
                "T_reference_scan": lambda self, k: (
                    invert(campaign.scans[1].T_world_scan) @ campaign.scans[k].T_world_scan
                ),
            },
        )(),
        campaign.scans,
    )
    assert start[:, 0].max() > 0.5 and start[:, 1].max() > 30
    for scheme, reg in registered.items():
        err = pose_errors(reg, campaign.scans)
        assert err[1, 0] < 1e-5 and err[1, 1] < 1e-9  # the reference itself (acos round-off)
        # Requirement: 0.01° and 1 mm. Reached: ≈ 0.002° and 0.5 mm, the floor being the scans'
        # systematic range offsets (±0.5 mm), which no rigid pose can absorb.
        assert err[:, 0].max() < 0.005, (scheme, err)
        assert err[:, 1].max() < 0.8, (scheme, err)
        assert all(reg.converged)


def test_multiview_not_worse_than_star(campaign, registered):
    e_star = pose_errors(registered["star"], campaign.scans)
    e_mv = pose_errors(registered["multiview"], campaign.scans)
    rms = lambda e: np.sqrt(np.mean(e**2, axis=0))  # noqa: E731
    assert registered["multiview"].multiview_iterations >= 1
    assert (rms(e_mv) <= rms(e_star) * 1.02).all(), (rms(e_mv), rms(e_star))


def test_residuals_measure_the_scanner_noise(campaign, registered):
    """Table 3: the residual σ of each scan is its own noise along the surface normal (plus the
    other scan's local plane, ~1/3 of its noise), read from the simulator's truth."""
    reg = registered["multiview"]
    for k, s in enumerate(campaign.scans):
        r = reg.residuals[k]
        pw = apply(s.truth.T_world_scan, s.points)
        inside = np.all((pw >= REGION[0]) & (pw <= REGION[1]), axis=1) & (s.truth.flags == 0)
        e = (np.linalg.norm(s.points, axis=1) - s.truth.range - s.truth.range_offset)[inside]
        e_n = e * np.cos(s.truth.incidence[inside])
        own = 1.4826 * np.median(np.abs(e_n - np.median(e_n)))
        expected = 1e3 * own * np.sqrt(1 + 1 / 9)
        # On top of that: the angular noise (0.002° ≈ 0.3 mm at 8 m), the tilt of the other scan's
        # local plane over the tangential offset to its nearest point (≈ 0.3 mm at 1/32) and the
        # plane's sagitta on the curved shell: up to ~25 % more, never less.
        assert 0.95 < r.sigma_robust_mm / expected < 1.3, (k, r.sigma_robust_mm, expected)
        assert r.count > 3000 and r.sigma_mm >= r.sigma_robust_mm
        # Mean: the per-scan range offsets (|offset| ≤ 0.5 mm) show up, nothing larger.
        assert abs(r.mean_mm) < 1.0
    assert reg.uncertainty_mm == max(r.sigma_mm for r in reg.residuals)


def test_residual_means_vanish_without_range_offsets():
    from troughscan.scanner.instrument import ErrorModel

    sc = Scanner.focus3d_120s(resolution=32, errors=ErrorModel(range_offset_max=0.0))
    sim = simulate_campaign(scanner=sc, seed=1, stations=[0, 1, 2, 3])
    reg = register_scans(sim.scans, reference=1, residual_region=REGION, **FAST)
    for r in reg.residuals:
        # σ ≈ 2.8 mm over ~4e3 points: the standard error of a mean is 0.05 mm; the multipath
        # returns (always too far: a one-sided tail inside the ±20 mm gate, ~1 % of the points)
        # pull the mean by up to −0.15 mm — the sign of the paper's Table 3 means.
        assert -0.3 < r.mean_mm < 0.15, r
    assert pose_errors(reg, sim.scans)[:, 1].max() < 0.3


def test_lowpass_filter_keeps_the_poses(campaign):
    sub = campaign.scans[:4]
    reg = register_scans(sub, reference=1, lowpass=True, scheme="star", **FAST)
    err = pose_errors(reg, sub)
    assert err[:, 0].max() < 0.005 and err[:, 1].max() < 0.8
    # The residual statistics are of the raw points (on the raw full-resolution surfaces, with a
    # region): filtered sources (noise down ~3× on a 3×3 window) would shrink σ by up to
    # √((1 + 1/9)/2) ≈ 0.75; the raw points' σ moves only with the slightly different poses.
    lp = register_scans(sub, reference=1, lowpass=True, scheme="star", residual_region=REGION, **FAST)
    plain = register_scans(sub, reference=1, scheme="star", residual_region=REGION, **FAST)
    for a, b in zip(lp.residuals, plain.residuals):
        if b.count:
            assert abs(a.sigma_mm / b.sigma_mm - 1.0) < 0.05, (a.sigma_mm, b.sigma_mm)


def test_merge_has_scan_ids(campaign, registered):
    reg = registered["multiview"]
    pts, ids = merge_scans(campaign.scans[:3], reg.T_world_scan[:3], stride=10)
    assert pts.shape[0] == ids.shape[0] == sum(len(s.points[::10]) for s in campaign.scans[:3])
    assert ids.dtype == np.uint16 and set(np.unique(ids)) == {0, 1, 2}


def test_bad_input_and_no_overlap(campaign):
    scans = campaign.scans[:3]
    with pytest.raises(InputError, match="reference"):
        register_scans(scans, reference=3)
    with pytest.raises(InputError, match="scheme"):
        register_scans(scans, scheme="chain")
    far = Scan(
        points=scans[2].points,
        T_world_scan=scans[2].T_world_scan @ np.diag([1.0, 1, 1, 1])
        + np.array([[0, 0, 0, 500.0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]),
        name="lost",
    )
    with pytest.raises(ConvergenceError, match="overlap"):
        register_scans([scans[0], scans[1], far], **FAST)


SCRIPT = textwrap.dedent("""
    import numpy as np
    from troughscan.registration import register_scans
    from troughscan.scanner import Scanner
    from troughscan.simulate import simulate_campaign
    sim = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=2, stations=[0, 1, 2])
    reg = register_scans(sim.scans, reference=1, target_stride=1, source_points=20000, residual_points=20000)
    print(np.stack(reg.T_world_scan).tobytes().hex(), [r.sigma_mm for r in reg.residuals])
""")


def test_results_do_not_depend_on_thread_count():
    outs = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        outs.append(
            subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True).stdout
        )
    assert outs[0] == outs[1]


def test_cli_register(tmp_path):
    from troughscan.cli import main

    sim = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=3, stations=[0, 1, 2])
    path = sim.write(tmp_path / "campaign")
    out = tmp_path / "reg"
    assert main(["register", str(path), "--out", str(out), "--reference", "1", "--quiet"]) == 0
    doc = json.loads((out / "registration.json").read_text())
    assert doc["reference_scan"] == 1 and len(doc["scans"]) == 3
    for k, e in enumerate(doc["scans"]):
        assert {"file", "T_world_scan", "residual_mean_mm", "residual_sigma_mm", "overlap_points", "converged"} <= set(
            e
        )
        est = invert(np.array(doc["scans"][1]["T_world_scan"])) @ np.array(e["T_world_scan"])
        tru = invert(sim.scans[1].truth.T_world_scan) @ sim.scans[k].truth.T_world_scan
        assert rotation_angle_deg((invert(tru) @ est)[:3, :3]) < 0.01
    pts, props = read_points_ply(out / "merged.ply")
    assert "scan" in props and set(np.unique(props["scan"])) == {0, 1, 2}
    # Cropped to the collector box (the campaign describes the collector).
    assert (pts[:, 2] >= REGION[0][2]).all() and (pts[:, 2] <= REGION[1][2]).all()
    assert (out / "residual_histograms.png").stat().st_size > 10_000
    assert main(["register", str(path), "--out", str(out), "--reference", "7", "--quiet"]) == 2


def test_grid_plane_residuals_agree_with_the_kd_tree(campaign):
    """Residuals found projectively on the full-resolution scan grid (what Table 3 uses) match
    those of an exact KD-tree search onto the same 3×3 local planes."""
    from troughscan import _core
    from troughscan.registration.icp import IcpTarget

    tgt, src = campaign.scans[1], campaign.scans[0]
    M = invert(tgt.truth.T_world_scan) @ src.truth.T_world_scan
    q = np.ascontiguousarray(src.points[::7])
    wrap = bool(tgt.col.min() == 0 and tgt.col.max() == tgt.grid_shape[1] - 1)
    rows = np.ascontiguousarray(tgt.row, dtype=np.int32)
    cols = np.ascontiguousarray(tgt.col, dtype=np.int32)
    ((r_grid, d_grid),) = _core.grid_plane_residuals(tgt.points, rows, cols, tuple(tgt.grid_shape), wrap, [q], [M], 0.1)
    exact = IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, tgt.grid_shape)
    r_kd, d_kd = exact.plane_residuals(q, M, 0.1, association="kdtree")
    both = np.isfinite(r_grid) & np.isfinite(r_kd)
    # nearly every point matched by the tree is matched on the grid
    assert both.sum() > 0.97 * np.isfinite(r_kd).sum() > 1000
    # the grid's match is the tree's nearest point (same distance) for the vast majority; where it
    # is not, it is a grid neighbour of it and lies on the same local surface
    same = np.isclose(d_grid[both], d_kd[both], rtol=0, atol=1e-12)
    assert same.mean() > 0.95, same.mean()
    np.testing.assert_allclose(r_grid[both][same], r_kd[both][same], rtol=0, atol=1e-12)
    # the residual distributions agree to far below the scanner noise (σ ≈ 3 mm)
    inside = both & (np.abs(r_kd) < 0.02)
    assert abs(np.mean(r_grid[inside]) - np.mean(r_kd[inside])) < 1e-4
    assert abs(np.std(r_grid[inside]) - np.std(r_kd[inside])) < 1e-4
    with pytest.raises(ValueError, match="transforms"):
        _core.grid_plane_residuals(tgt.points, rows, cols, tuple(tgt.grid_shape), wrap, [q], [], 0.1)
