"""The plan's predictions against the simulator's ground truth: coverage and noise."""

import numpy as np

import troughscan as ts
from troughscan.geometry.transforms import apply
from troughscan.planning import Candidates, SurfaceElements
from troughscan.planning.visibility import visibility

INCIDENCE_GOAL = np.radians(60.0)


def _simulated_views(plan, scene, scanner, seed=0):
    """Per element of the planner's ``scene``: stations whose simulated points reach it within 60°."""
    campaign = plan.to_campaign(seed=seed)
    campaign = ts.Campaign(campaign.stations, scanner)
    scans = campaign.simulate(scene, seed=seed, corner_z=plan.collector.rib_z)
    el = plan.elements
    pos = np.full(scene.num_triangles, -1)
    pos[el.triangle] = np.arange(len(el))
    views = np.zeros(len(el), dtype=int)
    for scan in scans:
        t = scan.truth
        ok = (t.triangle >= 0) & (t.incidence <= INCIDENCE_GOAL)
        seen = np.zeros(len(el), dtype=bool)
        e = pos[t.triangle[ok]]
        seen[e[e >= 0]] = True
        views += seen
    return views


def test_predicted_coverage_agrees_with_a_simulated_campaign_within_2_percent(coarse_plan, planner_scene, scanner32):
    # The plan decides an element by the ray to its centre; the simulation counts it seen when any
    # point of a station lands on it within 60°. They differ only on elements a visibility boundary
    # crosses (a rib's shadow, the 60° line, the field's edge), where part of the element is seen:
    # a band one element wide (h = 0.2 m) along the boundaries where the count crosses 2. Those run
    # along the top and bottom bands and the ribs' shadows (≈ 2 × 12 m + 7 × 2 × 0.6 m ≈ 32 m), so
    # the disagreement is at most ≈ 32 m × 0.2 m / 2 (half a cut element on average) ≈ 3 m² of the
    # 70 m² face (4 %) in the worst case, and much less where boundaries of different stations do
    # not coincide. At 1/32 every element gets ≥ 2 points from a station that sees it within 60° at
    # ≤ 12 m (A cos θ / (R Δ)² ≈ 0.02·0.5 / (12·4.9e-3)² ≈ 2.9), so sampling misses none.
    views = _simulated_views(coarse_plan, planner_scene, scanner32)
    el = coarse_plan.elements
    rear = el.rear
    simulated = el.area[rear & (views >= 2)].sum() / el.area[rear].sum()
    assert coarse_plan.assessment.coverage >= 0.98
    assert abs(simulated - coarse_plan.assessment.coverage) < 0.02
    # Element by element the two agree almost everywhere (the disagreeing area: the boundary band).
    predicted = coarse_plan.views >= 2
    differ = rear & (predicted != (views >= 2))
    assert el.area[differ].sum() / el.area[rear].sum() < 0.04


def _normal_residuals(scan, elements, scene):
    """Per scan point: its element, and its measured minus true position along the element normal (m)."""
    t = scan.truth
    pos = np.full(scene.num_triangles, -1)
    pos[elements.triangle] = np.arange(len(elements))
    e = pos[t.triangle]
    ok = e >= 0
    world = apply(t.T_world_scan, scan.points)
    r = np.einsum("ij,ij->i", world[ok] - t.point_world[ok], elements.normal[e[ok]])
    return e[ok], r


def test_predicted_sigma_agrees_with_the_simulated_points_spread(coarse_plan, planner_scene):
    # Ranging and angular noise only (no specular, multipath or mixed pixels: edge effects the
    # prediction leaves to the trimming), one station and two, at 1/16.
    errors = ts.ErrorModel(specular=False, multipath=False, mixed_pixels=False, range_offset_max=0.0)
    scanner = ts.Scanner.focus3d_120s(resolution=16, errors=errors)
    collector = coarse_plan.collector
    scene = planner_scene
    index = scene.index()
    el = SurfaceElements.from_scene(scene, scanner)
    stations = coarse_plan.stations[:2]
    origin = np.array([s.origin for s in stations])
    vis = visibility(Candidates(origin, origin[:, 1] + collector.vertex_height), el, index, scanner)
    campaign = ts.Campaign([ts.Station(s.name, s.T_world_scan, s.T_world_scan) for s in stations], scanner)
    scans = campaign.simulate(scene, seed=3, index=index)
    sum_r2 = np.zeros((2, len(el)))
    count = np.zeros((2, len(el)))
    for k, scan in enumerate(scans):
        e, r = _normal_residuals(scan, el, scene)
        np.add.at(sum_r2[k], e, r * r)
        np.add.at(count[k], e, 1.0)
    pred_sigma = vis.dense(2, len(el), vis.sigma)
    pred_n = vis.dense(2, len(el), vis.points)
    rear = el.rear
    # One station: the spread on each rear element with ≥ 30 points. A sample variance of n normal
    # draws has relative σ √(2/n); the prediction takes range and incidence at the centre, which vary
    # by ≤ 3 % in σ across a 20 cm element at ≥ 3 m. So each ratio lies within 3·√(2/n) + 3 % of 1
    # (99.7 % of them), and the pooled ratio over ~10⁴ points within 3 %.
    for k in range(2):
        m = rear & (count[k] >= 30) & (pred_sigma[k] > 0)
        assert m.sum() > 100
        ratio = np.sqrt(sum_r2[k, m] / count[k, m]) / pred_sigma[k, m]
        bound = 3.0 * np.sqrt(2.0 / count[k, m]) / 2 + 0.03  # σ of a std is half that of a variance
        assert np.mean(np.abs(ratio - 1.0) <= bound) > 0.97
        pooled = np.sqrt(sum_r2[k, m].sum() / (pred_sigma[k, m] ** 2 * count[k, m]).sum())
        assert abs(pooled - 1.0) < 0.03
    # Predicted points per element against the simulated counts (the grid's solid angle): within 20 %
    # on elements with ≥ 30 points (a 20 cm element's count fluctuates by the grid's aliasing, ±1 row or
    # column of ~6: ±17 % at worst), 3 % pooled.
    m = rear & (count[0] >= 30)
    assert np.median(np.abs(count[0, m] / pred_n[0, m] - 1.0)) < 0.2
    assert abs(count[0, m].sum() / pred_n[0, m].sum() - 1.0) < 0.03
    # Merged: the two stations' points on elements both see, against σ_merged from the predicted counts.
    from troughscan.planning.noise import merged_sigma

    both = rear & (count >= 30).all(axis=0)
    merged_pred, _ = merged_sigma(pred_n[:, both], pred_sigma[:, both])
    merged_sim = np.sqrt(sum_r2[:, both].sum(axis=0) / count[:, both].sum(axis=0))
    assert both.sum() > 100
    assert abs(np.sqrt((merged_sim**2).mean() / (merged_pred**2).mean()) - 1.0) < 0.03
