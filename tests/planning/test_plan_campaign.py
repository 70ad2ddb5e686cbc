"""A plan's campaign, simulated and put through the library pipeline (register → inspect → focus),
measures the collector as well as the paper's 12 stations do at the same resolution."""

import numpy as np
import pytest

import troughscan as ts
from troughscan.focus.parabola import alignment_displacement_m
from troughscan.focus.strips import strip_focus
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import apply
from troughscan.registration.merge import merge_scans
from troughscan.report.truth import true_collector_pose

#: Strip width of the Δx fits (m): the paper's.
STRIP_WIDTH = 0.05


def _measure(sim):
    """Registration residual σ per scan (mm); the largest registration error (mm: how far a scan's
    registered pose puts its rear-face points from where its true pose does); per strip the Δx error
    against the planted (noise-free) Δx and its σ (mm)."""
    reg = ts.register_scans(sim.scans, reference=1, scheme="star", seed=0)
    T_cw = true_collector_pose(sim.scans, 1)
    on_shell = [s.points[s.truth.part == int(Part.REAR)][::50] for s in sim.scans]  # the collector's points
    pose_mm = max(
        1e3 * np.abs(apply(T_cw @ reg.T_world_scan[k], p) - apply(s.truth.T_world_scan, p)).max()
        for k, (s, p) in enumerate(zip(sim.scans, on_shell))
    )
    cloud, _ = merge_scans(sim.scans, reg.T_world_scan)
    local = apply(T_cw, cloud)  # the room is beyond the gate anyway; cut it before the best-fit to save time
    cloud = cloud[(local[:, 0] > -1.0) & (local[:, 0] < 3.0) & (np.abs(local[:, 2]) < 6.5)]
    ins = ts.inspect(cloud, sim.reference, init=T_cw)
    measured = strip_focus(
        ins.aligned(cloud),
        width=STRIP_WIDTH,
        nominal_focal_length=1.71,
        alignment_displacement=alignment_displacement_m(ins.statistics.mean_mm),
        alignment=ins,
    )
    truth = np.concatenate([s.truth.point_world[s.truth.part == int(Part.REAR)] for s in sim.scans])
    planted = strip_focus(truth, width=STRIP_WIDTH, nominal_focal_length=1.71)
    err = np.array([m.delta_x_mm - p.delta_x_mm for m, p in zip(measured, planted)])
    sigma = np.array([m.delta_x_sigma_total_mm for m in measured])
    return np.array([r.sigma_mm for r in reg.residuals]), pose_mm, err, sigma


@pytest.fixture(scope="module")
def measured(coarse_plan, scanner32):
    plan = ts.simulate_campaign(scanner=scanner32, seed=0, campaign=coarse_plan.to_campaign(seed=0))
    paper = ts.simulate_campaign(scanner=scanner32, seed=0)
    assert len(plan.scans) == len(coarse_plan) < len(paper.scans) == 12
    return _measure(plan), _measure(paper)


def test_a_plans_campaign_registers_and_inspects_as_well_as_the_papers_stations(measured):
    (sig_plan, pose_plan, err_plan, s_plan), (sig_paper, pose_paper, err_paper, s_paper) = measured
    # Registration: every scan's rear-face points within 2 mm of where its true pose puts them (the
    # paper's uncertainty budget is 3.2 mm per point), for both station sets.
    assert pose_plan < 2.0 and pose_paper < 2.0
    # Table 3: the residual σ per scan. The plan's stations stand farther back (fewer, so each sees
    # more): its predicted merged σ is ≈ 8 % above the paper's (plan.json), so the residual σ may be
    # up to 10 % higher, not more.
    assert sig_plan.mean() <= 1.10 * sig_paper.mean()
    # Δx against the planted (noise-free) truth: within 3 mm on every strip for both sets (Δx itself runs
    # from +3 to +13 mm; the paper's overall 3D uncertainty is < 3.6 mm). Measured at 1/32: plan ≤ 2.2 mm,
    # paper ≤ 1.2 mm; in units of each strip's σ the plan's are larger (RMS 2.6 against 1.2), half of it
    # from the specular artefacts' bias, which the planner counts as spread only (see the issue's note).
    assert np.abs(err_plan).max() < 3.0 and np.abs(err_paper).max() < 3.0
    assert np.all(s_plan > 0) and np.all(s_paper > 0)
