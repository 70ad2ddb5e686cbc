"""A plan's campaign, simulated and put through the library pipeline (register → inspect → focus),
measures the collector as well as the paper's 12 stations do at the same resolution."""

import math

import numpy as np
import pytest
from scipy.stats import binom

import troughscan as ts
from troughscan.alignment import CollectorBox
from troughscan.focus.parabola import alignment_displacement_m
from troughscan.focus.strips import strip_focus
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import apply, invert
from troughscan.planning import assess_stations
from troughscan.registration.merge import merge_scans
from troughscan.report.truth import true_collector_pose

#: Strip width of the Δx fits (m): the paper's.
STRIP_WIDTH = 0.05


def _specular_shift(sim):
    """Per strip, how far the specular returns move the fitted Δx (mm): the fit of every scan's rear
    points at their true poses, minus the same fit with the flagged specular returns put back at
    their true positions."""
    measured, restored = [], []
    for s in sim.scans:
        rear = s.truth.part == int(Part.REAR)
        world = apply(s.truth.T_world_scan, s.points)
        measured.append(world[rear])
        spec = (s.truth.flags & 2) > 0
        world[spec] = s.truth.point_world[spec]
        restored.append(world[rear])
    a, b = (strip_focus(np.concatenate(p), width=STRIP_WIDTH, nominal_focal_length=1.71) for p in (measured, restored))
    return np.array([x.delta_x_mm - y.delta_x_mm for x, y in zip(a, b)])


def _rear_face_offsets(sim, reg, T_cw):
    """Per scan, the registration's offset of its rear face along x (mm: the mean over its rear-face points
    of where the registered pose puts them minus where the true pose does) and that offset's noise (mm, 1σ):
    a point's σ (the pair residual σ of Table 3 over √2) over the square root of the scan's rear-face points
    in its ICP sample (every 3rd row and column of the scan: a ninth of them)."""
    offsets, noise = [], []
    for k, s in enumerate(sim.scans):
        rear = s.points[s.truth.part == int(Part.REAR)]
        moved = apply(T_cw @ reg.T_world_scan[k], rear[::10]) - apply(s.truth.T_world_scan, rear[::10])
        offsets.append(1e3 * float(moved[:, 0].mean()))
        noise.append(reg.residuals[k].sigma_mm / np.sqrt(2.0) / np.sqrt(len(rear) / 9.0))
    return np.array(offsets), np.array(noise)


def _measure(sim, planted_delta_x):
    """Registration residual σ per scan (mm); the largest registration error (mm: how far a scan's
    registered pose puts its rear-face points from where its true pose does); per strip the Δx error
    against the planted (noise-free) Δx and its σ (mm); per strip the specular returns' Δx shift (mm);
    per scan the rear face's registration offset along x and its noise (mm, :func:`_rear_face_offsets`)."""
    reg = ts.register_scans(sim.scans, reference=1, scheme="star", seed=0)
    T_cw = true_collector_pose(sim.scans, 1)
    on_shell = [s.points[s.truth.part == int(Part.REAR)][::50] for s in sim.scans]  # the collector's points
    pose_mm = max(
        1e3 * np.abs(apply(T_cw @ reg.T_world_scan[k], p) - apply(s.truth.T_world_scan, p)).max()
        for k, (s, p) in enumerate(zip(sim.scans, on_shell))
    )
    rear_offsets = _rear_face_offsets(sim, reg, T_cw)
    # The collector's box as `run` crops it (CollectorBox: the structure grown by 10 cm, cut 8 cm above the
    # floor): the lowest rib edges come within ~15 cm of the floor, and floor points inside the best-fit's
    # ±20 cm gate would pull its mean deviation, which the focus correction subtracts.
    box = CollectorBox.from_collector(sim.collector, T_cloud_collector=invert(T_cw))
    cloud, _ = merge_scans(sim.scans, reg.T_world_scan, region=box)
    ins = ts.inspect(cloud, sim.reference, init=T_cw)
    measured = strip_focus(
        ins.aligned(cloud),
        width=STRIP_WIDTH,
        nominal_focal_length=1.71,
        alignment_displacement=alignment_displacement_m(ins.statistics.mean_mm),
        alignment=ins,
    )
    err = np.array([m.delta_x_mm for m in measured]) - planted_delta_x(sim.reference)
    sigma = np.array([m.delta_x_sigma_total_mm for m in measured])
    return np.array([r.sigma_mm for r in reg.residuals]), pose_mm, err, sigma, _specular_shift(sim), rear_offsets


@pytest.fixture(scope="module")
def measured(coarse_plan, scanner32, planted_delta_x):
    plan = ts.simulate_campaign(scanner=scanner32, seed=0, campaign=coarse_plan.to_campaign(seed=0))
    paper = ts.simulate_campaign(scanner=scanner32, seed=0)
    assert len(plan.scans) == len(coarse_plan) < len(paper.scans) == 12
    return _measure(plan, planted_delta_x), _measure(paper, planted_delta_x)


@pytest.fixture(scope="module")
def paper_assessment(scanner32, element_size):
    return assess_stations(scanner=scanner32, element_size=element_size)


def test_a_plans_campaign_registers_and_inspects_within_the_budget(measured):
    (sig_plan, pose_plan, err_plan, s_plan, *_), (sig_paper, pose_paper, err_paper, s_paper, *_) = measured
    # Registration: every scan's rear-face points within 2 mm of where its true pose puts them (the
    # paper's uncertainty budget is 3.2 mm per point), for both station sets.
    assert pose_plan < 2.0 and pose_paper < 2.0
    # Table 3: the residual σ per scan. The plan's stations stand farther back (fewer, so each sees
    # more): its predicted merged σ is a few % above the paper's (plan.json), so the residual σ may be
    # up to 10 % higher, not more (measured at 1/32, seed 0: 2.56 against 2.53 mm on the final pass's
    # quadric planes; 5.88 against 5.72 mm on the window planes, whose tilt at grazing incidence added to it).
    assert sig_plan.mean() <= 1.10 * sig_paper.mean()
    # Δx against the planted (noise-free) truth: within 3 mm on every strip for both sets (Δx itself runs
    # from +3 to +13 mm; the paper's overall 3D uncertainty is < 3.6 mm). Measured at 1/32, seed 0: plan
    # ≤ 0.88 mm, paper ≤ 1.09 mm (the last test compares them over seeds).
    assert np.abs(err_plan).max() < 3.0 and np.abs(err_paper).max() < 3.0
    assert np.all(s_plan > 0) and np.all(s_paper > 0)


def test_the_registration_does_not_offset_the_curved_rear_face(measured):
    # Each scan's rear face along x, registered against where its true pose puts it: within 3σ of the
    # offset's noise (_rear_face_offsets: 0.05–0.07 mm here), for both station sets. The final pass on the
    # quadric-patch planes (registration.quadric) is what holds it: on the window planes of the stride-3
    # target the curvature put the plan's near stations 0.21–0.34 mm and the paper's far ones up to
    # 1.08 mm off (seeds 0–6), far beyond this bound; measured with the quadric, seeds 0–6: ≤ 0.07 mm.
    for offsets, noise in (measured[0][5], measured[1][5]):
        assert np.all(np.abs(offsets) <= 3.0 * noise), (offsets, noise)


def test_the_specular_bias_of_the_strips_is_predicted_and_within_the_goal(measured, coarse_plan, paper_assessment):
    shift_plan, shift_paper = measured[0][4], measured[1][4]
    goal = coarse_plan.goals.max_strip_bias
    # The plan holds its predicted strip bias within the goal (a fraction of each strip's predicted σ),
    # and so, at 1/32, do the paper's stations.
    assert 0 < coarse_plan.assessment.strip_bias_ratio_max <= goal
    assert paper_assessment.assessment.strip_bias_ratio_max <= goal
    # Measured: the specular returns move each strip's Δx by their bias plus the noise of their own
    # σ = 6 mm (a few tens of returns per strip: ≈ 0.1 mm on Δx), so by at most the predicted bias
    # plus 0.2 mm (2 of that σ) — far less than the Δx errors of up to 1.1 mm.
    for shift, pred in ((shift_plan, coarse_plan), (shift_paper, paper_assessment)):
        bound = np.nan_to_num(np.abs(pred.strip_bias) * 1e3, nan=0.0) + 0.2
        assert np.all(np.abs(shift) <= bound), (shift, bound)


#: Seeds of the comparison with the paper's stations: the module's seed 0 and three more, each station set
#: simulated afresh (≈ 16 s a campaign at 1/32). One seed decides nothing: the RMS of 8 strips' errors
#: scatters by a quarter of itself from seed to seed (_rms_spread).
SEEDS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def measured_seeds(measured, coarse_plan, scanner32, planted_delta_x):
    """``{seed: (plan's _measure, paper's _measure)}`` for :data:`SEEDS` (seed 0: the module's)."""
    out = {0: measured}
    for seed in SEEDS[1:]:
        plan = ts.simulate_campaign(scanner=scanner32, seed=seed, campaign=coarse_plan.to_campaign(seed=seed))
        paper = ts.simulate_campaign(scanner=scanner32, seed=seed)
        out[seed] = (_measure(plan, planted_delta_x), _measure(paper, planted_delta_x))
    return out


def _rms_spread(sigma):
    """Relative sampling spread (1σ) of the RMS of independent errors e_k ~ N(0, c·σ_k) over the
    strips: the mean square has variance 2c⁴Σσ_k⁴/T² about c²Σσ_k²/T, so its relative spread is
    √(2Σσ⁴)/Σσ², the RMS's half that — 1/√(2T) = 0.25 for T = 8 equal σ. The scale c cancels."""
    s2 = np.asarray(sigma) ** 2
    return float(np.sqrt((s2**2).sum() / 2.0) / s2.sum())


def _rms_sd(err, sigma):
    """Sampling spread (1σ, mm) of the offset-inclusive RMS of the strips' errors ``err`` (mm) with their
    σ ``sigma`` (mm): RMS² = m² + s² with m the campaign's mean error, whose spread σ_m = √(Σσ²)/T is the
    strips' own (var(m²) = 4m²σ_m² + 2σ_m⁴), and s² the mean square about it (T − 1 degrees of freedom:
    relative sd √(2/(T − 1)))."""
    m, s2, T = float(np.mean(err)), float(np.var(err)), len(err)
    sd_m = float(np.sqrt(np.sum(np.square(sigma)))) / T
    var = 4.0 * m**2 * sd_m**2 + 2.0 * sd_m**4 + s2**2 * 2.0 / (T - 1)
    return float(np.sqrt(var) / (2.0 * np.sqrt(m**2 + s2)))


def test_the_strips_delta_x_sigma_covers_their_error_over_seeds(measured_seeds):
    # Every strip's Δx error against the planted Δx in units of the σ the focus stage reports
    # (delta_x_sigma_total_mm: noise, pose and alignment), pooled over both station sets and SEEDS (64
    # strips; their errors are independent: disjoint points, and the shared registration moves each
    # scan's rear face by ≤ 0.07 mm, a seventh of a strip's σ): within 1σ and 2σ at the normal's rates,
    # to within the binomial's 0.5 % and 99.5 % quantiles — σ neither understated nor overstated.
    # Measured: 39 within 1σ (bounds 34–53), 61 within 2σ (56–64); seeds 0–6, 112 strips: 66 % and 97 %.
    z = np.concatenate([np.abs(m[2] / m[3]) for pair in measured_seeds.values() for m in pair])
    for k in (1.0, 2.0):
        p = math.erf(k / math.sqrt(2.0))
        lo, hi = binom.ppf(0.005, z.size, p), binom.ppf(0.995, z.size, p)
        assert lo <= np.count_nonzero(z <= k) <= hi, (k, np.count_nonzero(z <= k), z.size, lo, hi)


def test_a_plans_campaign_measures_the_focus_in_mm_as_well_as_the_papers_stations(
    measured, measured_seeds, coarse_plan, paper_assessment
):
    (_, _, _, s_plan, *_), (_, _, _, s_paper, *_) = measured
    # The strip-σ goal: by default the paper's stations' largest predicted strip σ, which the plan meets.
    goal = coarse_plan.goals.max_strip_sigma
    assert goal == pytest.approx(paper_assessment.assessment.strip_sigma_max, rel=1e-12)
    assert coarse_plan.assessment.strip_sigma_max <= goal
    assert np.nanmax(coarse_plan.strip_sigma) <= goal
    # Δx error against the planted Δx in mm over SEEDS (n = 4), each bound the two sets' combined sampling
    # spread, 2σ of the mean over the seeds. (1) The scatter about each campaign's mean error, which the
    # stations' strip σ decides: the plan's mean at most the paper's times 1 + that (each mean scatters by
    # _rms_spread/√n ≈ 0.125 of itself). Measured, seeds 0–3: 0.46 against 0.40 mm (bound ×1.35); seeds
    # 0–6: 0.44 against 0.39 mm, per seed −0.13 +0.13 −0.05 +0.29 −0.02 +0.21 −0.06 (0.05 ± 0.06 mm).
    n = len(SEEDS)
    plan = [measured_seeds[seed][0] for seed in SEEDS]
    paper = [measured_seeds[seed][1] for seed in SEEDS]
    scatter_plan, scatter_paper = (np.mean([np.std(m[2]) for m in ms]) for ms in (plan, paper))
    spread = np.hypot(*(np.sqrt(np.sum([_rms_spread(m[3]) ** 2 for m in ms])) / n for ms in (plan, paper)))
    assert scatter_plan <= scatter_paper * (1.0 + 2.0 * spread), (scatter_plan, scatter_paper, spread)
    # (2) The RMS with the campaign's mean error in it (_rms_sd), the plan's at most the paper's plus that
    # bound. Measured, seeds 0–3: 0.51 against 0.48 mm (bound +0.20); seeds 0–6: 0.48 against 0.44 mm,
    # per seed −0.22 +0.17 −0.06 +0.25 +0.00 +0.18 −0.05 (0.04 ± 0.06 mm), max |error| 1.06 and 1.09 mm.
    # The campaigns' mean errors, +0.13 (plan) and +0.09 mm (paper) over seeds 0–6 with seed-to-seed sd
    # 0.15 and 0.20 mm, are the strips' noise (σ/√8 ≈ 0.17 mm), not an offset of the method: the crop
    # cuts the floor (8 cm above it) as `run` does — without it, floor points in the ±20 cm gate below
    # the lowest rib edges put the best-fit's mean deviation at −0.42 (paper) and −0.49 mm (plan),
    # which the focus correction subtracts: RMS 0.77 against 0.59 mm then.
    rms_plan, rms_paper = (np.mean([np.sqrt(np.mean(m[2] ** 2)) for m in ms]) for ms in (plan, paper))
    bound = 2.0 * np.sqrt(sum(_rms_sd(m[2], m[3]) ** 2 for m in plan + paper)) / n
    assert rms_plan <= rms_paper + bound, (rms_plan, rms_paper, bound)
    # And in units of each strip's σ, with the same spread (1/√(2T) a campaign).
    rms_s_plan, rms_s_paper = (np.mean([np.sqrt(np.mean((m[2] / m[3]) ** 2)) for m in ms]) for ms in (plan, paper))
    assert rms_s_plan <= rms_s_paper * (1.0 + 2.0 * np.sqrt(2.0 / (2 * len(s_plan))) / np.sqrt(n))
    # The planner predicts the strips' σ (the linearised strip fit): the measured σ ratio follows
    # the predicted one within 20 % (the measured σ adds the alignment's share).
    ratio_measured = np.mean(s_plan) / np.mean(s_paper)
    ratio_predicted = np.nanmean(coarse_plan.strip_sigma) / np.nanmean(paper_assessment.strip_sigma)
    assert ratio_measured == pytest.approx(ratio_predicted, rel=0.2)
