"""The memory refusal of a simulated campaign: the estimate covers what the run holds at its peak
(every scan kept while the last is simulated), checked against a measured small run, and a
campaign that cannot fit is refused before any work."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

import troughscan as ts
from troughscan.errors import ResourceError
from troughscan.scanner import KEPT_BYTES_PER_POINT, Scanner, campaign_peak_bytes, check_campaign_memory

MEASURE = textwrap.dedent("""
    import json, re
    import troughscan as ts
    from troughscan.scanner import Campaign, Scanner

    def status(key):
        return int(re.search(key + r":\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024

    c = ts.Collector.paper_prototype()
    scene = c.mesh(resolution=0.1, load=ts.LoadCase.gravity())
    index = scene.index()
    camp = Campaign.paper(c, Scanner.focus3d_120s(resolution=32))
    out = {"rays": camp.scanner.points_per_scan}
    open("/proc/self/clear_refs", "w").write("5")  # reset the peak (VmHWM) to the current RSS
    rss0 = status("VmRSS")
    first = camp.simulate(scene, index=index, stations=[0], corner_z=c.rib_z)
    rss1 = status("VmRSS")
    more = camp.simulate(scene, index=index, stations=[1, 2], corner_z=c.rib_z)
    out.update(peak=status("VmHWM") - rss0, kept1=rss1 - rss0, kept3=status("VmRSS") - rss0,
               points1=len(first[0]), points3=len(first[0]) + sum(len(s) for s in more))
    print(json.dumps(out))
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_peak_estimate_matches_a_measured_three_scan_campaign():
    r = subprocess.run([sys.executable, "-c", MEASURE], capture_output=True, text=True, check=True)
    m = json.loads(r.stdout.strip().splitlines()[-1])
    scanner = Scanner.focus3d_120s(resolution=32)
    assert m["rays"] == scanner.points_per_scan
    # what each further scan keeps: measured 88–90 B/point against the 86 B of its arrays (allocator
    # overhead on top); 25 % covers page granularity at this size (~35 MB per scan)
    per_point = (m["kept3"] - m["kept1"]) / (m["points3"] - m["points1"])
    assert abs(per_point / KEPT_BYTES_PER_POINT - 1) < 0.25, per_point
    # the whole peak (3 scans kept + one scan's transient): the estimate measured 0.9–1.4× the
    # peak at 1/32 (1.4× when the allocator reuses the first scan's freed transient) and 1.6× at
    # 1/16; it must cover the peak to within the ~20 MB of fixed overheads that weigh most at this
    # size (not below 0.7×) and not refuse what fits by more than 2×
    ratio = campaign_peak_bytes(scanner, 3) / m["peak"]
    assert 0.7 < ratio < 2.0, (ratio, m)


def test_campaign_that_cannot_fit_is_refused_with_the_resolution_that_fits():
    scanner = Scanner.focus3d_120s(resolution=2)  # 12 × 104.9 M rays: ~123 GB
    with pytest.raises(ResourceError, match=r"--resolution 2: 12 scans .* need ~122\.9 GB .* 12\.0 GB available") as e:
        check_campaign_memory(scanner, 12, available=12e9)
    # 1/8 needs 7.7 GB, under 80 % of 12 GB; 1/5 needs 19.7 GB
    assert "use --resolution 8" in str(e.value)
    assert e.value.needed_bytes == campaign_peak_bytes(scanner, 12) and e.value.available_bytes == 12_000_000_000
    assert isinstance(e.value, MemoryError) and isinstance(e.value, ts.TroughscanError)
    # the old check (one scan at 140 B/ray: 14.7 GB) let 1/2 pass with 24 GB; the campaign does not
    with pytest.raises(ResourceError):
        check_campaign_memory(scanner, 12, available=24e9)
    check_campaign_memory(Scanner.focus3d_120s(resolution=8), 12, available=12e9)


def test_simulate_refuses_before_meshing(monkeypatch):
    from troughscan.collector.model import Collector

    def no_meshing(*a, **k):
        raise AssertionError("meshed before the memory check")

    monkeypatch.setattr(Collector, "mesh", no_meshing)
    monkeypatch.setattr("troughscan.scanner.campaign.available_memory_bytes", lambda: 8e9)
    with pytest.raises(ResourceError, match="--resolution 4"):
        ts.simulate_campaign(scanner=Scanner.focus3d_120s(resolution=4))
