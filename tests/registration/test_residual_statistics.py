"""The residual statistics of Table 3 agree with scipy.stats' definitions."""

import numpy as np
import pytest
from scipy import stats

from troughscan.registration.residuals import ScanResiduals, _skewness_kurtosis, ks_normal_statistic


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("draw", ["normal", "student", "shifted", "ties"])
def test_ks_statistic_is_scipys(seed, draw):
    rng = np.random.default_rng(seed)
    n = 5000
    z = {
        "normal": lambda: rng.standard_normal(n),
        "student": lambda: rng.standard_t(3, n),
        "shifted": lambda: rng.standard_normal(n) + 0.2,
        "ties": lambda: np.round(rng.standard_normal(n), 1),
    }[draw]()
    assert ks_normal_statistic(z) == pytest.approx(stats.kstest(z, "norm").statistic, abs=1e-12)


def test_ks_statistic_of_one_point_and_none():
    assert ks_normal_statistic(np.array([0.0])) == pytest.approx(0.5)
    assert np.isnan(ks_normal_statistic(np.array([])))


@pytest.mark.parametrize("seed", [0, 3])
def test_skewness_and_kurtosis_are_scipys(seed):
    x = np.random.default_rng(seed).gamma(2.0, 1e-3, 20000)
    skew, kurt = _skewness_kurtosis(x)
    assert skew == pytest.approx(stats.skew(x), rel=1e-10)
    assert kurt == pytest.approx(stats.kurtosis(x), rel=1e-10)


def test_scan_residuals_of_gaussian_residuals_read_gaussian_and_of_skewed_not():
    rng = np.random.default_rng(7)
    g = ScanResiduals.from_residuals(rng.normal(0.0, 2e-3, 50000))
    assert g.gaussian and g.ks_statistic < 0.01 and abs(g.sigma_mm - 2.0) < 0.05
    s = ScanResiduals.from_residuals(rng.exponential(2e-3, 50000) - 2e-3)
    assert not s.gaussian and s.skewness > 1.0
