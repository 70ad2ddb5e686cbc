"""The files ``simulate`` writes, read back: the reference mesh needs no re-orientation, and a
strided read of the scans keeps a scanner grid, so the campaign still registers to the truth."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from troughscan.geometry.transforms import invert
from troughscan.inspection.reference import prepare_reference
from troughscan.io import read_mesh, read_scans
from troughscan.io.campaign_files import load_campaign
from troughscan.registration import register_scans
from troughscan.scanner import Scanner, simulate_campaign


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    # 3 stations at 1/32 on a coarse mesh: enough overlap to register, a few seconds to simulate
    sim = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=3, stations=[0, 1, 2], resolution=0.1)
    out = tmp_path_factory.mktemp("sim")
    return sim, sim.write(out / "ply"), sim.write(out / "e57", format="e57")


def test_reference_written_by_simulate_reads_back_without_reorientation(written):
    sim, campaign, _ = written
    back = read_mesh(campaign.parent / "reference.ply")
    assert np.array_equal(back.triangles, sim.reference.triangles) and np.array_equal(back.parts, sim.reference.parts)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # it used to warn "reversed N triangles so that the normals face the focus"
        for parts in ("scanned", "all"):
            _, _, report = prepare_reference(back, parts=parts)
            assert report.flipped_triangles == 0 and report.turned_to_focus == 0 and report.inconsistent_edges == 0
    # the orientation is the deviation sign's: the scanned rear face's normals point to the focus (+x)
    rear = back.parts == 1
    assert (back.face_normals()[rear, 0] * back.areas()[rear]).sum() > 0.8 * back.areas()[rear].sum()


@pytest.mark.parametrize("fmt", ["ply", "e57"])
def test_strided_campaign_keeps_a_grid_and_registers(written, fmt):
    sim, campaign_ply, campaign_e57 = written
    campaign = campaign_ply if fmt == "ply" else campaign_e57
    full = load_campaign(campaign)[1]
    stride = 4
    doc, scans, _ = load_campaign(campaign)
    scans = [read_scans(campaign.parent / e["file"], stride=stride)[e.get("scan_index", 0)] for e in doc["scans"]]
    for s, f, e in zip(scans, full, doc["scans"]):
        s.T_world_scan = np.array(e["T_world_scan_approx"])
        # every 2nd row and column, renumbered: the coarser grid 1/64 would have recorded
        assert s.grid_shape == (-(-f.grid_shape[0] // 2), -(-f.grid_shape[1] // 2))
        keep = (f.row % 2 == 0) & (f.col % 2 == 0)
        assert np.array_equal(s.points, f.points[keep])
        assert np.array_equal(s.row, f.row[keep] // 2) and np.array_equal(s.col, f.col[keep] // 2)
        assert abs(len(s) / len(f) - 1 / stride) < 0.01
    reg = register_scans(scans, reference=1)  # used to fail: "need points on two rows and two columns"
    for k in range(3):
        est = invert(reg.T_world_scan[1]) @ reg.T_world_scan[k]
        true = invert(sim.scans[1].truth.T_world_scan) @ sim.scans[k].truth.T_world_scan
        d = invert(true) @ est
        angle = np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))
        # measured 0.007° / 0.43 mm (stride 4 at 1/32: ~1e5 points per scan, residual σ ≈ 6 mm);
        # the bounds leave ~3× that for the seed, well below the approximate poses' 1° / 3 cm
        assert angle < 0.02 and np.linalg.norm(d[:3, 3]) < 2e-3, (k, angle, d[:3, 3])
