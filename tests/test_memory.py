"""The streamed campaign and its peak memory (troughscan.memory, troughscan.scanner.store): scans read back
from a store are the scans that were stored, registration on a store gives the registration of the list,
a streamed run completes under an address-space limit set from the estimate (and fails under a tighter
one, so the limit binds), and a run whose estimate exceeds the memory available is refused before any work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest

import troughscan as ts
from troughscan.errors import ResourceError
from troughscan.memory import FIXED_BYTES, check_run_memory, run_peak_bytes
from troughscan.registration import merge_scans, register_scans
from troughscan.scanner import Scanner
from troughscan.scanner.store import ScanStore

STATIONS = [0, 1, 2, 3]  # two bays, upper and lower: each scan overlaps the reference (scan 1)


@pytest.fixture(scope="module")
def campaign():
    c = ts.Collector.paper_prototype()
    scene = c.mesh(resolution=0.1, load=ts.LoadCase.gravity())
    camp = ts.Campaign.paper(c, Scanner.focus3d_120s(resolution=32))
    return c, scene, camp


def test_a_store_gives_back_the_scans_it_was_given(campaign, tmp_path):
    c, scene, camp = campaign
    scans = camp.simulate(scene, stations=STATIONS[:2], corner_z=c.rib_z)
    with ScanStore(tmp_path / "spool") as store:
        streamed = camp.simulate(scene, stations=STATIONS[:2], corner_z=c.rib_z, store=store)
        assert streamed is store and len(store) == 2 and store.names == [s.name for s in scans]
        assert store.point_counts == [len(s) for s in scans]
        assert store.nbytes >= sum(len(s) for s in scans) * 62  # 36 B of scan and 26 B of truth a point
        for a, b in zip(scans, store):
            # same seed, same scan, bit for bit: coordinates stay float64
            assert b.points.dtype == np.float64 and np.array_equal(a.points, b.points)
            assert np.array_equal(a.row, b.row) and np.array_equal(a.col, b.col)
            assert np.array_equal(a.intensity, b.intensity) and a.grid_shape == b.grid_shape
            assert np.array_equal(a.T_world_scan, b.T_world_scan)
            assert np.array_equal(a.truth.point_world, b.truth.point_world)
            assert np.array_equal(a.truth.part, b.truth.part) and np.array_equal(a.truth.flags, b.truth.flags)
            assert np.array_equal(a.truth.T_world_scan, b.truth.T_world_scan)
            assert a.truth.range_offset == b.truth.range_offset
            assert not b.points.flags.writeable  # read back memory-mapped, read-only
        with pytest.raises(ts.InputError):
            store[2]
    assert not any((tmp_path / "spool").glob("*.npy"))


def test_a_store_closed_without_waiting_removes_its_files_in_the_background(campaign):
    c, scene, camp = campaign
    store = ScanStore()
    camp.simulate(scene, stations=STATIONS[:1], corner_z=c.rib_z, store=store)
    directory = store.directory
    kept = store[0].points  # a scan read back keeps its memory map after the close
    assert any(directory.glob("*.npy"))
    store.close(wait=False)
    assert len(store) == 0 and store.cleanup is not None
    store.cleanup.join(timeout=60)
    assert not store.cleanup.is_alive() and not directory.exists()
    assert np.isfinite(kept).all(axis=1).any()


def test_registration_and_merge_of_a_store_equal_those_of_the_list(campaign):
    c, scene, camp = campaign
    scans = camp.simulate(scene, stations=STATIONS, corner_z=c.rib_z)
    region = ts.registration.collector_region(c, margin=0.35)
    kw = {"reference": 1, "residual_region": region, "source_points": 20_000, "residual_points": 20_000}
    with ScanStore() as store:
        for s in scans:
            store.append(s)
        a, b = register_scans(scans, **kw), register_scans(store, **kw)
        for Ta, Tb in zip(a.T_world_scan, b.T_world_scan):
            assert np.array_equal(Ta, Tb)
        for ra, rb in zip(a.residuals, b.residuals):
            assert ra.to_dict() == rb.to_dict()
        pa, ia = merge_scans(scans, a.T_world_scan, region=region)
        pb, ib = merge_scans(store, b.T_world_scan, region=region)
        assert np.array_equal(pa, pb) and np.array_equal(ia, ib)


RUN = textwrap.dedent("""
    import json, re, resource, sys
    import troughscan as ts
    from troughscan.geometry.parts import Part
    from troughscan.inspection.reference import prepare_reference
    from troughscan.memory import run_peak_bytes, streamed_bytes
    from troughscan.registration import collector_region, merge_scans, register_scans
    from troughscan.scanner import Scanner
    from troughscan.scanner.simulate import oriented_reference
    from troughscan.scanner.store import ScanStore

    def status(key):
        return int(re.search(key + r":\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024

    factor = float(sys.argv[1])
    c = ts.Collector.paper_prototype()
    scanner = Scanner.focus3d_120s(resolution=32)
    # the fixed part, made before the limit: the scene, its index and the reference (prepared once, so the
    # libraries and the core's thread pool are loaded and each thread's allocator arena is reserved)
    scene = c.mesh(resolution=0.1, load=ts.LoadCase.gravity())
    index = scene.index()
    reference = oriented_reference(scene.select(Part.structure()))
    prepare_reference(reference, warn=False)
    camp = ts.Campaign.paper(c, scanner)
    # the limit: what is mapped now plus `factor` × the estimate's resolution-dependent part
    limit = status("VmSize") + int(factor * streamed_bytes(scanner.points_per_scan, 12))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    with ScanStore() as store:
        camp.simulate(scene, index=index, corner_z=c.rib_z, store=store)
        region = collector_region(c, margin=0.35)
        reg = register_scans(store, reference=1, residual_region=region)
        cloud, _ = merge_scans(store, reg.T_world_scan, region=region)
        ins = ts.inspect(cloud, reference, gate=0.2)
    print(json.dumps({"points": int(cloud.shape[0]), "uncertainty_mm": reg.uncertainty_mm,
                      "analyzed": int(ins.analyzed.sum()), "peak": status("VmHWM"),
                      "estimate": run_peak_bytes(scanner.points_per_scan, 12)}))
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS and /proc/self/status")
def test_a_streamed_campaign_runs_within_its_estimate_and_not_within_a_third_of_it():
    # The estimate is of the resident set; an address-space limit also counts what is reserved and never
    # touched (the core reserves its per-ray outputs for every ray of a scan, the store maps whole files):
    # measured at 1/32, the address space grows 2.0× the streamed estimate (253 MB for 128 MB) while the
    # resident set stays within it. Hence the limit: 3× the streamed estimate on top of the warmed-up process
    # (allocator arenas capped, so that more cores reserve no more), and a third of that must fail.
    env = {**os.environ, "MALLOC_ARENA_MAX": "2"}
    ok = subprocess.run([sys.executable, "-c", RUN, "3.0"], capture_output=True, text=True, env=env)
    assert ok.returncode == 0, ok.stderr[-2000:]
    doc = json.loads(ok.stdout.strip().splitlines()[-1])
    # the campaign is real: 12 scans registered to the simulator's noise (the largest per-scan residual σ
    # is 4.1 mm at 1/32, quality 4, as in the quick demo; a failed registration gives centimetres)
    assert doc["points"] > 100_000 and doc["analyzed"] > 0.8 * doc["points"]
    assert 0.5 < doc["uncertainty_mm"] < 6.0
    # and the estimate is an upper bound of the resident peak it ran at
    assert doc["peak"] <= doc["estimate"], doc
    tight = subprocess.run([sys.executable, "-c", RUN, "1.0"], capture_output=True, text=True, env=env)
    # (numpy raises MemoryError, the core's checked allocations ResourceError; an allocation the core does
    # not check aborts the process with Rust's "memory allocation of N bytes failed")
    out_of_memory = ("MemoryError", "ResourceError", "memory allocation of")
    assert tight.returncode != 0 and any(m in tight.stderr for m in out_of_memory), (
        tight.stdout[-500:],
        tight.stderr[-2000:],
    )


def test_a_run_over_the_memory_available_is_refused_with_the_resolution_that_fits():
    scanner = Scanner.focus3d_120s(resolution=2)
    need = run_peak_bytes(scanner.points_per_scan, 12)
    with pytest.raises(ResourceError, match=r"--resolution 2: 12 scans of 104,8\d\d,\d\d\d rays need") as e:
        check_run_memory(scanner, 12, available=8e9)
    assert e.value.needed_bytes == need and e.value.available_bytes == 8_000_000_000
    fits = [
        k
        for k in (1, 2, 4, 5, 8, 10, 16, 20, 32)
        if run_peak_bytes(scanner.with_(resolution=k).points_per_scan, 12) <= 6.4e9
    ]
    assert f"use --resolution {fits[0]}" in str(e.value)
    check_run_memory(scanner.with_(resolution=fits[0]), 12, available=8e9)
    # a campaign read from files: named by its largest scan
    with pytest.raises(ResourceError, match=r"12 scans of up to 200,000,000 points need"):
        check_run_memory(200_000_000, 12, available=8e9)
    assert need > FIXED_BYTES


def test_the_demo_refuses_before_meshing(monkeypatch):
    from troughscan.collector.model import Collector
    from troughscan.report.config import StudyConfig
    from troughscan.report.study import run_study

    def no_meshing(*a, **k):
        raise AssertionError("meshed before the memory check")

    monkeypatch.setattr(Collector, "mesh", no_meshing)
    monkeypatch.setattr("troughscan.io._common.available_memory_bytes", lambda: 4e9)
    cfg = StudyConfig()
    cfg.scanner = {**cfg.scanner, "resolution": 4}
    with pytest.raises(ResourceError, match="--resolution 4: 12 scans"):
        run_study(cfg)


def test_the_figure_workers_count_in_the_estimate():
    from troughscan.memory import FIGURE_POOL_TRACKER_BYTES, FIGURE_WORKER_BYTES, figure_pool_bytes

    scanner = Scanner.focus3d_120s(resolution=8)
    need = run_peak_bytes(scanner.points_per_scan, 12)
    pool = figure_pool_bytes(2)
    assert figure_pool_bytes(0) == 0 and pool == 2 * FIGURE_WORKER_BYTES + FIGURE_POOL_TRACKER_BYTES
    available = (need + pool / 2) / 0.8  # the run alone fits, not with its two workers
    check_run_memory(scanner, 12, available=available)
    with pytest.raises(ResourceError, match=r"rays and 2 figure workers need") as e:
        check_run_memory(scanner, 12, available=available, figure_workers=2)
    assert e.value.needed_bytes == need + pool
    assert "--resolution 8" not in str(e.value).split(";")[1]  # the hint names a coarser one that fits
    with pytest.raises(ResourceError, match=r"points and 2 figure workers need"):
        check_run_memory(scanner.points_per_scan, 12, available=available, figure_workers=2)


def test_the_study_counts_its_pool_s_workers(monkeypatch):
    import troughscan.report.study as study
    from troughscan.report.config import StudyConfig

    asked = []

    class Stop(Exception):
        pass

    def check(scanner, scans, available=None, *, figure_workers=0):
        asked.append(figure_workers)
        raise Stop

    monkeypatch.setattr(study, "check_run_memory", check)
    for pool in (None, types.SimpleNamespace(workers=3), types.SimpleNamespace(workers=0)):
        with pytest.raises(Stop):
            study.run_study(StudyConfig(quick=True), pool=pool)
    assert asked == [0, 3, 0]


def test_a_figure_worker_stays_within_its_share():
    """FIGURE_WORKER_BYTES bounds a worker's peak resident set after it has rendered a figure."""
    from troughscan.io.figure_jobs import FigureJob
    from troughscan.io.figure_pool import FigurePool
    from troughscan.memory import FIGURE_WORKER_BYTES
    from troughscan.optics.outputs import _draw_strips

    z = np.linspace(-5.0, 5.0, 8)
    with FigurePool(1) as pool:
        if not pool.parallel:
            pytest.skip("no worker processes here")
        pool.submit(FigureJob(("s.png",), _draw_strips, (z, 0.95 + 0.001 * np.cos(z), 0.97, "s", None))).pngs()
        (worker,) = pool._processes
        status = open(f"/proc/{worker.pid}/status").read()
    hwm = int(next(line for line in status.splitlines() if line.startswith("VmHWM")).split()[1]) * 1024
    assert 20e6 < hwm < FIGURE_WORKER_BYTES
