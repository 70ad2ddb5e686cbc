"""A campaign simulated without its per-point truth (``truth=False``, what ``troughscan simulate`` does
without ``--truth``): the same points, only the pose truth kept, and no writer or store that asks for the
per-point truth accepts it."""

from __future__ import annotations

import numpy as np
import pytest

import troughscan as ts
from troughscan.scanner import Scanner
from troughscan.scanner.simulate import CampaignWriter
from troughscan.scanner.store import ScanStore


@pytest.fixture(scope="module")
def pair():
    kw = dict(scanner=Scanner.focus3d_120s(resolution=32), seed=3, stations=[0, 5])
    return ts.simulate_campaign(**kw).scans, ts.simulate_campaign(**kw, truth=False).scans


def test_the_points_are_those_of_the_campaign_with_truth(pair):
    with_truth, without = pair
    for a, b in zip(with_truth, without, strict=True):
        for name in ("points", "row", "col", "intensity", "T_world_scan"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.truth.has_points and not b.truth.has_points
        assert b.truth.point_world is None and b.truth.part is None and b.truth.flags is None
        assert np.array_equal(a.truth.T_world_scan, b.truth.T_world_scan)
        assert a.truth.range_offset == b.truth.range_offset


def test_a_writer_or_store_asking_for_the_truth_refuses_a_scan_without_it(pair, tmp_path):
    _, without = pair
    with pytest.raises(ts.InputError, match="without its per-point truth"):
        CampaignWriter(tmp_path / "w", truth=True).append(without[0])
    with ScanStore(truth=True) as store, pytest.raises(ts.InputError, match="without its per-point truth"):
        store.append(without[0])
    # without truth asked for, both take it
    CampaignWriter(tmp_path / "v", truth=False).append(without[0])
