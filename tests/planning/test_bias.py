"""The predicted specular bias against the simulator: which returns of a station fall within the
metal's near-normal cone, and how much they are pushed, from the same material model."""

import numpy as np
import pytest

import troughscan as ts
from troughscan.geometry.parts import Part
from troughscan.planning.bias import _subtriangle_barycentrics, merged_bias, specular_views
from troughscan.planning.candidates import Candidates
from troughscan.planning.plan import _Predictor
from troughscan.planning.visibility import visibility
from troughscan.scanner.campaign import Campaign, Station, level_pose

#: A low tripod close behind the collector (2.5 m, at z = 1 m): it sees a patch of the rear face
#: near normal incidence, the geometry that the plan's near stations have.
ORIGIN = (-2.5, -1.6, 1.0)


def test_the_sub_triangles_are_equal_and_tile_the_element():
    b = _subtriangle_barycentrics(6)
    assert b.shape == (36, 3) and np.allclose(b.sum(axis=1), 1.0) and (b > 0).all()
    assert np.allclose(b.mean(axis=0), 1 / 3)  # equal areas: the mean of the centroids is the centroid


def test_merged_bias_is_the_point_weighted_mean():
    points = np.array([[10.0, 0.0, 1.0], [30.0, 0.0, 0.0]])
    bias = np.array([[0.004, 0.0, 0.001], [0.0, 0.0, 0.0]])
    out = merged_bias(points, bias)
    assert out[0] == pytest.approx(0.001) and np.isnan(out[1]) and out[2] == pytest.approx(0.001)


def test_the_specular_returns_of_a_station_match_the_simulator():
    scanner = ts.Scanner.focus3d_120s(resolution=16)
    pred = _Predictor(None, scanner, None, None, 0.1)
    origin = np.array([ORIGIN])
    cands = Candidates(origin, origin[:, 1] + pred.collector.vertex_height)
    vis = visibility(cands, pred.elements, pred.index, scanner)
    bias, frac = specular_views(scanner, pred.elements, vis, origin, pred.collector.focal_length)
    rear = pred.elements.rear[vis.element]
    n_pred = float((vis.points * frac)[rear].sum())
    push_pred = float((vis.points * bias)[rear].sum())  # Σ over the flagged returns of bias·(1 − θ/θ_s)·cos θ

    station = Station("near", level_pose(origin[0], 0.0), level_pose(origin[0], 0.0))
    sim = ts.simulate_campaign(scanner=scanner, seed=0, campaign=Campaign([station], scanner))
    t = sim.scans[0].truth
    flagged = (t.part == int(Part.REAR)) & ((t.flags & 2) > 0)
    sp = scanner.materials[Part.REAR].specular
    half = np.radians(sp.half_angle_deg)
    theta = t.incidence[flagged]
    push_sim = float((sp.bias * (1 - theta / half) * np.cos(theta)).sum())
    # Some 200 returns fall in the cone at 1/16: their count scatters by √n ≈ 7 % about its
    # expectation, and the pixel grid against a patch a few pixels across adds as much; 25 % is
    # over 2.5 of those combined σ. The push is weighted towards the cone's centre: the same bound.
    assert flagged.sum() > 100
    assert n_pred == pytest.approx(flagged.sum(), rel=0.25)
    assert push_pred == pytest.approx(push_sim, rel=0.25)
