"""The selection reaches its goals and is minimal; unreachable goals and bad input are refused clearly."""

import itertools

import numpy as np
import pytest

import troughscan as ts
from troughscan.planning import PlanGoals, plan_stations
from troughscan.planning.plan import _Predictor
from troughscan.planning.selection import select_stations


def test_the_plan_reaches_every_goal_with_fewer_stations_than_the_paper(coarse_plan, scanner32, element_size):
    a = coarse_plan.assessment
    goals = coarse_plan.goals
    assert a.met(goals) and a.coverage >= goals.coverage and a.sigma_coverage >= goals.coverage
    assert a.components == 1
    # Every station is linked to the set by a well-constrained pair (the links connect them).
    linked = {n for p in coarse_plan.pairs if p["link"] for n in p["stations"]}
    assert linked == {s.name for s in coarse_plan.stations}
    assert all(p["constraint_ratio"] >= goals.min_constraint_ratio for p in coarse_plan.pairs if p["link"])
    # The registration reference, second (scan_02: run's default reference scan), is the one whose pairs
    # with the others have the least summed 1/λ_min (the star scheme's pose variance in the weakest
    # directions; here every pair overlaps, so every pair is listed).
    assert len(coarse_plan.pairs) == len(coarse_plan) * (len(coarse_plan) - 1) // 2
    weak = {
        s.name: sum(1.0 / min(p["eigenvalues"]) for p in coarse_plan.pairs if s.name in p["stations"])
        for s in coarse_plan.stations
    }
    assert min(weak, key=weak.get) == "scan_02" == coarse_plan.stations[1].name
    paper = ts.assess_stations(scanner=scanner32, element_size=element_size)
    assert len(paper) == 12 and paper.assessment.coverage < goals.coverage  # the paper's misses the rims
    assert len(coarse_plan) < len(paper) and coarse_plan.seconds < paper.seconds
    # The strip-σ goal defaults to the paper's stations' largest predicted strip σ, and the plan
    # meets it on every strip (so its Δx is no less precise in mm; tests/planning/test_plan_campaign.py).
    assert goals.max_strip_sigma == pytest.approx(paper.assessment.strip_sigma_max, rel=1e-12)
    assert goals.strip_sigma_from and np.all(coarse_plan.strip_sigma <= goals.max_strip_sigma)
    # Dropping any one station breaks a goal (the exchange step left no redundant station).
    pred = _Predictor(None, scanner32, goals, None, element_size)
    origins = np.array([s.origin for s in coarse_plan.stations])
    problem, _ = pred.problem(ts.planning.Candidates(origins, origins[:, 1] + 3.2), drop_blind=False)
    for k in range(len(origins)):
        assert not problem.assess([j for j in range(len(origins)) if j != k]).met(goals)


@pytest.mark.parametrize("max_strip_sigma", [None, 1.3e-3, 1.1e-3])
def test_the_selection_is_minimal_on_a_case_checked_by_brute_force(scanner32, element_size, max_strip_sigma):
    # Ten candidates behind the collector (tripod and scaffold heights, near and far), a goal of
    # 90 % coverage: every subset is tried, smallest first. Without a strip-σ goal 3 stations do
    # (their worst strip σ 1.76 mm at 1/32); 1.3 and 1.1 mm need more (5 and 7: the repairs and
    # exchanges of the strip-σ goal, against exhaustive search).
    xs, zs = (-7.5, -4.5), (-5.0, -1.0, 3.0)
    cand = [(x, h - 3.2, z) for x in xs for z in zs for h in (1.6, 3.6)][:10]
    goals = PlanGoals(coverage=0.90, max_sigma=0.005, max_strip_sigma=max_strip_sigma)
    pred = _Predictor(None, scanner32, goals, None, element_size)
    origins = np.array(cand)
    problem, _ = pred.problem(ts.planning.Candidates(origins, origins[:, 1] + 3.2), drop_blind=False)
    chosen = select_stations(problem)
    assert problem.assess(chosen).met(goals)
    best = None
    for k in range(1, len(cand) + 1):
        sets = [S for S in itertools.combinations(range(len(cand)), k) if problem.assess(list(S)).met(goals)]
        if sets:
            best = (k, min(problem.seconds[list(S)].sum() for S in sets))
            break
    assert best is not None
    assert len(chosen) == best[0]
    assert problem.seconds[chosen].sum() == pytest.approx(best[1])
    if max_strip_sigma is not None:
        assert best[0] > 3 and problem.assess(chosen).strip_sigma_max <= max_strip_sigma


def test_no_candidate_seeing_the_rear_face_is_refused(scanner32, element_size):
    in_front = [(4.0, 0.4, z) for z in (-5.0, 0.0, 5.0)]  # the mirror side returns nothing
    with pytest.raises(ts.InputError, match="none of the 3 candidates sees the rear face") as exc:
        plan_stations(candidates=in_front, scanner=scanner32, element_size=element_size)
    assert exc.value.argument == "candidates"
    with pytest.raises(ts.InputError, match="no candidate position is clear") as exc:
        plan_stations(candidates=[(0.5, 0.0, 0.0)], scanner=scanner32, element_size=element_size)  # in the shell


def test_unreachable_goals_name_the_goal_and_the_best_reached(scanner32, element_size):
    with pytest.raises(ts.InputError, match=r"coverage: at most \d+\.\d+% .* within 10° incidence \(goal 98%\)") as exc:
        plan_stations(
            scanner=scanner32, element_size=element_size, spacing=3.0, goals=PlanGoals(max_incidence_deg=10.0)
        )
    assert exc.value.argument == "goals"
    with pytest.raises(ts.InputError, match=r"noise: \d+\.\d+% of the rear face covered with merged σ ≤ 1 mm") as exc:
        plan_stations(scanner=scanner32, element_size=element_size, spacing=3.0, goals=PlanGoals(max_sigma=0.001))
    with pytest.raises(
        ts.InputError, match=r"strip σ: 8 strips with a predicted Δx σ above 0\.05 mm \(largest fitted 0\.\d+ mm\)"
    ) as exc:
        plan_stations(scanner=scanner32, element_size=element_size, spacing=3.0, goals=PlanGoals(max_strip_sigma=5e-5))
    assert exc.value.argument == "goals"
    with pytest.raises(
        ts.InputError, match=r"the goals need \d+ stations, 2 allowed; with 2 the best reached is coverage"
    ) as exc:
        plan_stations(scanner=scanner32, element_size=element_size, spacing=3.0, goals=PlanGoals(max_stations=2))
    assert exc.value.argument == "max_stations"
    for bad in (
        {"coverage": 0.0},
        {"max_stations": 0},
        {"max_incidence_deg": 90.0},
        {"views": 0},
        {"max_strip_sigma": 0},
    ):
        with pytest.raises(ts.InputError):
            PlanGoals(**bad)


def test_the_time_model_follows_the_datasheet_and_the_papers_hour(scanner32):
    from troughscan.planning import TimeModel

    tm = TimeModel()
    paper = ts.Scanner.focus3d_120s()  # 1/8, quality 4: 11.1 M full-field points (Table 2), 4 observations each
    rows, cols = paper.full_grid_shape
    assert tm.scan_seconds(paper) == pytest.approx(rows * cols * 4 / 976_000 + 30.0)
    assert tm.scan_seconds(paper.with_(quality=2)) < tm.scan_seconds(paper)
    hour = 6 * tm.station_seconds(paper, 1.6) + 6 * tm.station_seconds(paper, 3.6)
    assert 50 * 60 < hour < 70 * 60  # §3.1: "the whole procedure took about 1 h"
