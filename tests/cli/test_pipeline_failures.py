"""A failed registration is named when the alignment then fails on its merged cloud (pipeline.run_campaign):
the user reads the cause (which scans, their residual σ), not only the symptom (no trough found)."""

from types import SimpleNamespace

import numpy as np
import pytest

import troughscan.pipeline as pipeline
from troughscan.collector.model import Collector
from troughscan.errors import ConvergenceError
from troughscan.geometry.parts import Part
from troughscan.scanner.scan import Scan


def _plane_scans(rng) -> list:
    """Two scans of a flat floor (nothing curved like a trough in them)."""
    pts = np.column_stack([rng.uniform(-3, 3, 20_000), rng.uniform(-3, 3, 20_000), np.full(20_000, -1.5)])
    return [Scan(pts.copy(), name="a"), Scan(pts.copy(), name="b")]


def _registration(converged):
    return SimpleNamespace(
        converged=converged,
        T_world_scan=[np.eye(4), np.eye(4)],
        residuals=[SimpleNamespace(sigma_mm=3.0), SimpleNamespace(sigma_mm=7.93)],
    )


@pytest.mark.parametrize("converged", [[True, False], [True, True]])
def test_the_alignment_error_names_the_scans_that_did_not_register(monkeypatch, converged):
    rng = np.random.default_rng(0)
    monkeypatch.setattr(pipeline, "_registration", lambda *a, **k: _registration(converged))
    reference = Collector.paper_prototype().mesh().select(Part.structure())
    with pytest.raises(ConvergenceError) as info:
        pipeline.run_campaign(_plane_scans(rng), reference, focal_length=1.71)
    message = str(info.value)
    if all(converged):
        assert "registration" not in message  # the alignment's own error, untouched
    else:
        assert "registration did not converge for scan(s) [1]" in message and "7.9 mm" in message
        assert message.count("(iterations=") == 1  # one solver summary, at the end
