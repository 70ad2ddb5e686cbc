"""The orthogonal strip model's foot points (Rust) against the numpy Newton iteration they replaced."""

import numpy as np
import pytest

from troughscan.errors import InputError
from troughscan.focus.parabola import OrthogonalModel


def numpy_feet(y, x, theta, s):
    """The foot points as the package found them before (numpy; every point until the largest step is
    below 1e-13): the reference."""
    a, b, c = theta
    s = s.copy()
    for _ in range(30):
        slope = 2 * a * s + b
        dx = (a * s + b) * s + c - x
        g = dx * slope + (s - y)
        gp = slope * slope + 2 * a * dx + 1.0
        step = g / np.where(gp > 0.1, gp, 0.1)
        s -= step
        if np.max(np.abs(step)) < 1e-13:
            break
    return s, 1.0 / np.sqrt(1.0 + (2 * a * s + b) ** 2)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_feet_and_residuals_are_the_numpy_references(seed):
    rng = np.random.default_rng(seed)
    theta = np.array([0.146, 0.02, -0.003])
    y = rng.uniform(-2.9, 2.9, 20000)
    # near the curve (the strips' points) and some far (floor, walls: the damped branch)
    x = np.polyval(theta, y) + np.where(
        rng.random(y.size) < 0.95, rng.normal(0, 0.005, y.size), rng.uniform(-3, 3, y.size)
    )
    model = OrthogonalModel(y, x, 0.004)
    s, nx = model._foot(theta)
    s_ref, nx_ref = numpy_feet(y, x, theta, y)
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nx, nx_ref, rtol=0, atol=1e-12)
    # from the last feet, at nearby parameters (as LM steps)
    moved = theta * (1 + 1e-4)
    s2, _ = model._foot(moved)
    np.testing.assert_allclose(s2, numpy_feet(y, x, moved, s_ref)[0], rtol=0, atol=1e-12)


def test_a_diverged_step_gives_nan_residuals_for_the_fit_to_report():
    model = OrthogonalModel(np.zeros(3), np.zeros(3), 0.0)
    assert np.isnan(model.residuals(np.array([np.nan, 0.0, 0.0]))).all()
    # (the kernel itself refuses such parameters)
    from troughscan import _core

    with pytest.raises(InputError):
        _core.parabola_foot(np.zeros(3), np.zeros(3), [np.inf, 0.0, 0.0], np.zeros(3))
