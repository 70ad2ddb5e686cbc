"""The collector region as an oriented box (issue 12, item 1): register_scans, merge_scans and the
Table 3 residuals of an already-registered campaign accept a CollectorBox posed in any world frame."""

import numpy as np
import pytest

from troughscan import register_scans
from troughscan.alignment import CollectorBox
from troughscan.collector.model import Collector
from troughscan.errors import InputError
from troughscan.geometry.transforms import apply, make, rotation_about_axis
from troughscan.registration.merge import collector_region, merge_scans
from troughscan.registration.residuals import campaign_residuals
from troughscan.scanner.instrument import Scanner
from troughscan.scanner.scan import Scan
from troughscan.scanner.simulate import simulate_campaign

# Three stations at 1/32 keep the campaign small; full-density targets as in test_registration.
FAST = dict(target_stride=1, source_points=30_000, residual_points=40_000)
COLLECTOR = Collector.paper_prototype()
REGION = collector_region(COLLECTOR)
# A world frame far from the collector's, turned about a slanted axis.
M = make(rotation_about_axis([0.2, 1.0, 0.4], 2.2), [120.0, -40.0, 7.5])


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(load="gravity", scanner=Scanner.focus3d_120s(resolution=32), seed=0, stations=[0, 1, 2])


@pytest.fixture(scope="module")
def registered(campaign):
    return register_scans(campaign.scans, reference=1, residual_region=REGION, **FAST)


def moved(scans, poses):
    """The scans with their poses in the world frame M (points unchanged, in each scanner's frame)."""
    return [
        Scan(s.points, M @ T, s.row, s.col, s.intensity, name=s.name, grid_shape=s.grid_shape)
        for s, T in zip(scans, poses)
    ]


def statistics(residuals):
    return np.array([[r.mean_mm, r.sigma_mm, r.count] for r in residuals])


def test_collector_region_is_the_collector_box(campaign):
    box = CollectorBox.from_collector(COLLECTOR)
    np.testing.assert_array_equal(box.lo, REGION[0])
    np.testing.assert_array_equal(box.hi, REGION[1])
    # The floor cut: 8 cm above the floor (y = −vertex height), above the structure's extent − margin.
    assert REGION[0][1] == pytest.approx(-COLLECTOR.vertex_height + 0.08)


def test_campaign_residuals_reproduce_table_3_without_icp(campaign, registered):
    again = campaign_residuals(campaign.scans, registered.T_world_scan, REGION, **FAST)
    np.testing.assert_array_equal(statistics(again), statistics(registered.residuals))
    as_box = campaign_residuals(campaign.scans, registered.T_world_scan, CollectorBox.from_collector(COLLECTOR), **FAST)
    np.testing.assert_array_equal(statistics(as_box), statistics(registered.residuals))


def test_an_oriented_box_in_another_world_frame_gives_the_same_table_3(campaign, registered):
    scans = moved(campaign.scans, registered.T_world_scan)
    box = CollectorBox.from_collector(COLLECTOR, T_cloud_collector=M)
    poses = [s.T_world_scan for s in scans]
    there = campaign_residuals(scans, poses, box, **FAST)
    here = statistics(registered.residuals)
    # Same points, same samples; the residuals differ only by rounding in the far-off frame (< 1 nm).
    np.testing.assert_array_equal(statistics(there)[:, 2], here[:, 2])
    np.testing.assert_allclose(statistics(there)[:, :2], here[:, :2], atol=1e-5)
    # register_scans takes the posed box as residual_region too: started at the registered poses
    # it stays there (sub-µm), so its Table 3 is the same to well below the 0.01 mm printed.
    reg = register_scans(scans, reference=1, residual_region=box, **FAST)
    np.testing.assert_allclose(statistics(reg.residuals)[:, :2], here[:, :2], atol=0.01)
    np.testing.assert_allclose(statistics(reg.residuals)[:, 2], here[:, 2], rtol=0.005)


def test_merge_scans_crops_to_a_posed_box(campaign, registered):
    here, ids_here = merge_scans(campaign.scans, registered.T_world_scan, region=REGION)
    scans = moved(campaign.scans, registered.T_world_scan)
    box = CollectorBox.from_collector(COLLECTOR, T_cloud_collector=M)
    there, ids_there = merge_scans(scans, [s.T_world_scan for s in scans], region=box)
    np.testing.assert_array_equal(ids_there, ids_here)
    np.testing.assert_allclose(there, apply(M, here), atol=1e-8)
    everything, _ = merge_scans(campaign.scans, registered.T_world_scan)
    assert 0 < here.shape[0] < everything.shape[0]  # the room is cut


def test_a_bad_region_is_an_input_error(campaign):
    with pytest.raises(InputError, match="residual_region"):
        register_scans(campaign.scans, residual_region="collector", **FAST)
    with pytest.raises(InputError, match="region"):
        campaign_residuals(campaign.scans, [s.T_world_scan for s in campaign.scans], None)


def test_merge_scans_takes_the_kept_indices_and_the_truth_follows_them(campaign, registered):
    from troughscan.registration.merge import kept_indices
    from troughscan.report.truth import merged_truth

    T = registered.T_world_scan
    kept = kept_indices(campaign.scans, T, region=REGION)
    cloud, ids = merge_scans(campaign.scans, T, region=REGION)
    again, ids_again = merge_scans(campaign.scans, T, region=REGION, kept=kept)
    np.testing.assert_array_equal(again, cloud)
    np.testing.assert_array_equal(ids_again, ids)
    truth, parts = merged_truth(campaign.scans, kept)
    assert truth.shape == cloud.shape and parts.shape == ids.shape
    # in merge order: the first scan's kept points come first, with their own truth and parts
    first = int(kept[0].size)
    np.testing.assert_array_equal(truth[:first], campaign.scans[0].truth.point_world[kept[0]])
    np.testing.assert_array_equal(parts[:first], campaign.scans[0].truth.part[kept[0]])
    with pytest.raises(InputError, match="kept"):
        merge_scans(campaign.scans, T, region=REGION, kept=kept[:-1])
