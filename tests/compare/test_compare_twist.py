"""The twist recovered from a change field: the rotation of each strip about the axis, the planted
twist rate within its σ over seeds (coverage), GJ from a torque beside the model's."""

from __future__ import annotations

import numpy as np
import pytest
from synth import PAPER_DENSITY, SHORT, dent, rear_cloud, total, twist

import troughscan as ts
from troughscan.compare.twist import independent_stride

FLAT = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
#: The demo's planted rate: 3 mrad / 0.96 over 12 m (rad/m).
RATE = 0.003 / 0.96 / 12.0


def test_planted_twist_rate_is_covered_by_its_sigma():
    """Over 24 seeds the normalised errors z = (rate − planted)/σ: |z| < 1 for 68 % of seeds expected
    (binomial σ over 24 seeds: 0.095, so ≥ 0.45 and ≤ 0.92, ±2.4σ), |z| < 2 for ≥ 20 of 24 (95 %
    expected: P(fewer than 20) < 1 %), and their mean within ±0.65 (3/√24)."""
    zs = []
    for seed in range(24):
        # A quarter of the tests' usual density and 5 cm core spacing (the twist fit uses strips and
        # core points 2·radius = 10 cm apart either way): coverage does not depend on the counts.
        a, _ = rear_cloud(SHORT, FLAT, seed=300 + 2 * seed, density=PAPER_DENSITY / 40)
        b, _ = rear_cloud(SHORT, twist(RATE), seed=301 + 2 * seed, density=PAPER_DENSITY / 40)
        tw = ts.compare(a, b, SHORT, spacing=0.05).twist
        zs.append((tw.rate - RATE) / tw.rate_sigma)
    zs = np.array(zs)
    assert 0.45 <= np.mean(np.abs(zs) < 1) <= 0.92, zs
    assert np.sum(np.abs(zs) < 2) >= 20, zs
    assert abs(zs.mean()) < 0.65, zs


def test_strip_rotation_and_stiffness_with_a_dent_beside():
    """Each strip turns by rate·z (the synthetic twist's rotation about the vertex line); a 3 mm dent
    in the change field is a local change, not a rotation: its core points are left out of their
    strips' fits (4 robust σ), so every strip's θ stays within 3σ of the line (≥ 90 %: 99.7 % expected
    for Gaussian errors) and the rate within 3σ of the planted. GJ = T / rate within 3σ of T /
    planted, its ratio to the model's (planted 0.96) as given."""
    a, _ = rear_cloud(SHORT, FLAT, seed=41)
    b, _ = rear_cloud(SHORT, total(twist(RATE), dent(0.003, -1.0, 1.0, 0.15)), seed=42)
    torque = 2.0e4
    model_gj = torque / (0.003 / 12.0)
    res = ts.compare(a, b, SHORT, torque=torque, model_gj=model_gj)
    tw = res.twist
    assert tw.z.size >= 15
    # Strips one cylinder diameter apart: independent.
    assert np.all(np.diff(tw.z) >= 2 * res.parameters["radius_m"] - 1e-9)
    zscore = (tw.theta - RATE * tw.z - tw.theta0) / tw.theta_sigma
    assert np.mean(np.abs(zscore) < 3) >= 0.9
    assert abs(tw.rate - RATE) < 3 * tw.rate_sigma
    gj_true = torque / RATE
    assert abs(tw.gj - gj_true) < 3 * tw.gj_sigma
    ratio, ratio_sigma = tw.gj_ratio
    assert ratio == pytest.approx(tw.gj / model_gj)
    assert abs(ratio - 0.96) < 3 * ratio_sigma
    doc = tw.to_dict()
    assert doc["gj_difference_percent"] == pytest.approx(100 * (ratio - 1))
    assert doc["rate_mrad_per_m"] == pytest.approx(1e3 * tw.rate)


def test_no_torque_no_gj_and_independent_stride():
    a, _ = rear_cloud(SHORT, FLAT, seed=51, ribs=False)
    b, _ = rear_cloud(SHORT, FLAT, seed=52, ribs=False)
    tw = ts.compare(a, b, SHORT).twist
    assert np.isnan(tw.gj) and tw.torque is None
    assert abs(tw.rate) < 4 * tw.rate_sigma
    assert independent_stride(0.05, 0.025) == 4 and independent_stride(0.05, 0.03) == 4
    assert independent_stride(0.05, 0.2) == 1
