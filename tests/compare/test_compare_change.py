"""M3C2 along the design normals against planted truth: the kernel's cylinders against brute force,
a planted dent recovered within its LoD95, the false-significant rate on unchanged core points at
the nominal 5 %, the registration/alignment propagation against Monte Carlo, the median's robustness."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synth import SHORT, dent, rear_cloud

import troughscan as ts
from troughscan import _core
from troughscan.compare import CampaignUncertainty, CoreGrid

FLAT = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731


def test_cylinders_match_brute_force():
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.normal(0, 0.01, 20_000), rng.uniform(-0.5, 0.5, 20_000), rng.uniform(-0.5, 0.5, 20_000)])
    core = np.column_stack([np.zeros(60), rng.uniform(-0.4, 0.4, 60), rng.uniform(-0.4, 0.4, 60)])
    t = rng.uniform(-0.6, 0.6, 60)
    normals = np.column_stack([np.cos(t), np.sin(t), np.zeros(60)])
    r, h = 0.04, 0.015
    count, mean, median, std, iqr = _core.compare_cylinders(pts, core, normals, r, h)
    for k in range(60):
        d = pts - core[k]
        a = d @ normals[k]
        inside = (np.abs(a) <= h) & (np.einsum("ij,ij->i", d, d) - a * a <= r * r)
        v = a[inside]
        assert count[k] == v.size
        if v.size >= 2:
            q1, q3 = np.percentile(v, [25, 75])
            assert mean[k] == pytest.approx(v.mean(), abs=1e-12)
            assert median[k] == pytest.approx(np.median(v), abs=1e-12)
            assert std[k] == pytest.approx(v.std(ddof=1), abs=1e-12)
            assert iqr[k] == pytest.approx(q3 - q1, abs=1e-12)


def test_planted_dent_is_recovered_within_its_lod():
    depth_m, y0, z0, radius = 0.006, 0.8, 0.5, 0.35
    a, _ = rear_cloud(SHORT, FLAT, seed=11)
    b, _ = rear_cloud(SHORT, dent(depth_m, y0, z0, radius), seed=12)
    res = ts.compare(a, b, SHORT, spacing=0.05)
    y, z = res.grid.foot()
    planted = dent(depth_m, y0, z0, radius)(y, z)[0]
    v = res.valid
    assert v.mean() > 0.99
    inside = v & (planted < -1e-3)
    # Each change is a noisy estimate of the planted d with a 95 % bound: ≥ 90 % within it (the
    # cylinder's average of the Gaussian differs from its centre value by < 1 % of its depth, 0.06 mm).
    err = np.abs(res.change[inside] - planted[inside])
    assert np.mean(err <= res.lod95[inside]) >= 0.9
    centre = v & (np.hypot(y - y0, z - z0) < 0.15)
    assert res.significant[centre].all()
    assert res.change[centre].min() == pytest.approx(-depth_m, abs=5e-4)
    # Away from the dent the change is noise: about 5 % significant (overlapping cylinders: a loose bound).
    far = v & (planted > -1e-6)
    assert res.significant[far].mean() < 0.1
    assert abs(np.median(res.change[far])) < 1e-4


def test_false_significant_rate_is_nominal():
    """Unchanged clouds, Gaussian noise, core points 2·radius apart (cylinders share no point, so
    their detections are independent): over 8 seeds × 2,223 core points the rate's binomial σ is
    √(0.05·0.95/17,784) = 0.0016; ±4σ around 0.05 (the sample σ of ~130 points per cylinder adds
    < 0.1 % to the nominal rate)."""
    hits = total = 0
    for seed in range(8):
        a, _ = rear_cloud(SHORT, FLAT, seed=100 + 2 * seed, outliers=0.0, ribs=False)
        b, _ = rear_cloud(SHORT, FLAT, seed=101 + 2 * seed, outliers=0.0, ribs=False)
        res = ts.compare(a, b, SHORT, spacing=0.1, radius=0.05)
        hits += int(res.significant[res.valid].sum())
        total += int(res.valid.sum())
    rate = hits / total
    sigma = np.sqrt(0.05 * 0.95 / total)
    assert total > 17_000
    assert abs(rate - 0.05) < 4 * sigma, (rate, sigma)


def test_pose_covariance_propagates_like_monte_carlo():
    """J Σ Jᵀ at each core point against the normal displacement of the core points under 20,000
    rigid motions drawn from Σ (exact rotations, scipy's rotation vectors): variances agree within 5 % (the Monte-Carlo
    variance of a variance is √(2/20000) = 1 %)."""
    rng = np.random.default_rng(5)
    L = rng.normal(size=(6, 6)) * np.array([2e-5, 2e-5, 2e-5, 1e-4, 1e-4, 1e-4])
    cov = L @ L.T
    centre = np.array([0.4, 0.1, -0.3])
    u = CampaignUncertainty(cov, centre, registration_sigma=0.0)
    grid = CoreGrid.design(SHORT, spacing=0.5)
    core, normals = grid.points_and_normals()
    xi = rng.multivariate_normal(np.zeros(6), cov, size=20_000)
    R = Rotation.from_rotvec(xi[:, :3])
    disp = np.empty((xi.shape[0], core.shape[0]))
    for m in range(core.shape[0]):
        moved = R.apply(core[m] - centre) + centre + xi[:, 3:]
        disp[:, m] = (moved - core[m]) @ normals[m]
    assert np.allclose(disp.var(axis=0), u.alignment_variance(core, normals), rtol=0.05)


def test_median_resists_outliers_the_mean_does_not():
    """B with 5 % multipath outliers (+5…+20 mm, mean 12.5 mm): the mean shifts by ≈ 0.05·12.5 =
    0.6 mm, the median by ≈ 1.25·σ·0.05 ≈ 0.06 mm (σ = 0.95 mm)."""
    a, _ = rear_cloud(SHORT, FLAT, seed=21, outliers=0.0, ribs=False)
    b, _ = rear_cloud(SHORT, FLAT, seed=22, outliers=0.05, ribs=False)
    by_mean = ts.compare(a, b, SHORT, spacing=0.1)
    by_median = ts.compare(a, b, SHORT, spacing=0.1, statistic="median")
    assert np.median(by_mean.change[by_mean.valid]) == pytest.approx(6.25e-4, abs=1.5e-4)
    assert abs(np.median(by_median.change[by_median.valid])) < 2e-4
