"""``troughscan field`` on a simulated field of 4 short collectors (4 m, 4 stations at 1/32), one of them
with a corrupt scan, on a LocalCluster of 2 worker processes (issue 17): each collector's results are
those of ``troughscan run`` on the same inputs, the failure is reported and does not stop the others,
the ranking follows the planted truth, a re-run skips what is done and re-runs a changed collector,
and a worker killed in the middle of a collector leaves no corrupt or duplicate result. One LocalCluster
of 2 workers serves the module; a done collector's files are hashed again only when their size or
modification time changed."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from troughscan.field import load_field, run_field
from troughscan.field import task as field_task
from troughscan.field.cluster import THREAD_VARIABLES, field_client, rust_threads
from troughscan.field.simulate import planted_optics_as_aligned, simulate_field
from troughscan.field.spec import run_arguments
from troughscan.io import run_folder
from troughscan.io.run_folder import read_manifest, verify_outputs

#: The corrupt collector: its second scan cut to a few bytes after its header.
CORRUPT = "C004"
#: Quick runs: few rays, a few posterior samples (γ's measurement σ from 8 samples).
OPTIONS = {"rays": 20000, "samples": 8}
#: Coverage factor of a measured loss against the planted one: a 3σ band of the measured trace's
#: uncertainty u = √(σ² + se²) (σ over posterior surfaces, se the Monte-Carlo error), 3 rather than
#: the study's 2 because σ comes from only 8 posterior samples (its own relative error ≈ 1/√(2·7) ≈ 27 %).
K = 3.0


@pytest.fixture(scope="module")
def field_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("field") / "sim"
    simulate_field(4, out, length_m=4.0, resolution=32, seed=0, options=OPTIONS, truth_rays=200_000)
    scan = out / CORRUPT / "scan_02.ply"
    data = scan.read_bytes()
    scan.write_bytes(data[: data.index(b"end_header") + 64])
    return out


@pytest.fixture(scope="module")
def client():
    """The module's cluster: 2 worker processes, each with cores // 2 native threads."""
    with field_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def alone_run(field_dir):
    """``troughscan run`` of C002 in its own process, with the native threads a worker of a 2-worker
    cluster has (the surface model's σ sums in parallel: another thread count changes its last bit).
    Started before the field so that it runs beside it (3 collectors on 2 workers leave one idle)."""
    collector = next(c for c in load_field(field_dir).collectors if c.id == "C002")
    alone = field_dir.parent / "alone"
    env = {**os.environ, **dict.fromkeys(THREAD_VARIABLES, str(rust_threads(2)))}
    argv = [sys.executable, "-m", "troughscan", *collector.argv(alone)]
    p = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield alone, p
    if p.poll() is None:
        p.kill()
        p.communicate()


@pytest.fixture(scope="module")
def first_run(field_dir, client, alone_run):
    out = field_dir.parent / "out"
    result = run_field(field_dir, out, client=client)
    return out, result


def _by_id(result):
    return {s["id"]: s for s in result.collectors}


def test_every_collector_gets_its_folder_and_the_corrupt_one_its_error(first_run):
    out, result = first_run
    got = _by_id(result)
    assert sorted(got) == ["C001", "C002", "C003", "C004"]
    assert result.workers == 2
    assert got[CORRUPT]["status"] == "failed" and "scan_02.ply" in got[CORRUPT]["error"]
    assert "\n" not in got[CORRUPT]["error"]
    assert not (out / "collectors" / CORRUPT).exists()
    for cid in ("C001", "C002", "C003"):
        assert got[cid]["status"] == "ok" and not got[cid]["skipped"]
        verify_outputs(out / "collectors" / cid)
    # Two worker processes shared the work.
    assert len({got[c]["pid"] for c in ("C001", "C002", "C003")}) == 2
    doc = json.loads((out / "field.json").read_text())
    assert doc["format"] == "troughscan-field/1" and doc["counts"]["failed"] == 1
    assert [c["id"] for c in doc["collectors"]][-1] == CORRUPT  # failures rank last
    rows = (out / "field.csv").read_text().splitlines()
    assert rows[0].startswith("rank,id,status") and len(rows) == 5
    page = (out / "field.html").read_text()
    assert 'id="field-map"' in page and 'id="failures"' in page and "collectors/C001/report.html" in page
    assert not list((out / "collectors").glob(".*.partial-*"))


def test_a_collector_equals_troughscan_run_on_the_same_inputs(first_run, alone_run):
    out, result = first_run
    s = _by_id(result)["C002"]
    alone, p = alone_run
    argv = s["argv"][1:]
    argv[argv.index("--out") + 1] = str(alone)
    assert p.args[3:] == argv  # the very command line the field's task ran
    err = p.communicate(timeout=1200)[1]
    assert p.returncode == 0, err
    field_m, alone_m = read_manifest(out / "collectors" / "C002"), read_manifest(alone)
    assert field_m["results"] == json.loads(json.dumps(alone_m["results"]).replace(str(alone), s["folder"]))
    for stage in ("registration", "inspection", "focus", "surface", "optics"):
        a = read_manifest(out / "collectors" / "C002" / stage)["results"]
        b = json.loads(json.dumps(read_manifest(alone / stage)["results"]).replace(str(alone), s["folder"]))
        a.pop("fit_seconds", None), b.pop("fit_seconds", None)
        a.pop("rays_per_second", None), b.pop("rays_per_second", None)
        assert a == b, stage


def test_the_ranking_follows_the_planted_loss(first_run, field_dir):
    out, result = first_run
    measured = [s for s in result.collectors if s["status"] == "ok"]
    assert [s["rank"] for s in measured] == [1, 2, 3]
    truth = {s["id"]: planted_optics_as_aligned(field_dir, s["id"], s["folder"], rays=200_000) for s in measured}
    u = {s["id"]: float(np.hypot(s["intercept_factor_sigma"], s["intercept_factor_se"])) for s in measured}
    for s in measured:
        planted = truth[s["id"]]
        assert abs(s["optical_loss"] - planted["optical_loss"]) <= K * np.hypot(u[s["id"]], planted["optical_loss_se"])
    # Every pair whose planted losses differ by more than K combined uncertainties is ranked in that order.
    separated = 0
    for a in measured:
        for b in measured:
            gap = truth[a["id"]]["optical_loss"] - truth[b["id"]]["optical_loss"]
            if gap > K * np.hypot(u[a["id"]], u[b["id"]]):
                separated += 1
                assert a["rank"] < b["rank"], (a["id"], b["id"])
    assert separated >= 1  # the planted field is spread enough for the check to bite


def _kill_worker_running(client, key, collectors, done, killed):
    """Wait until ``key`` runs and its temporary folder exists, then end that worker's process."""
    while not done.is_set():
        running = [w for w, keys in client.processing().items() if key in keys]
        if running and list(collectors.glob(f".{key.split('-', 1)[1]}.partial-*")):
            time.sleep(2.0)  # well inside the run: scans read, registration under way
            killed.append(running[0])
            try:
                client.run(os._exit, 1, workers=running)
            except Exception:  # the worker died before it could answer
                pass
            return
        time.sleep(0.2)


def _flip_first_value(path):
    """Change a scan's content without changing its size: the lowest bit of its first point's x
    (a binary PLY's first byte after the header; ~1e-16 of the coordinate)."""
    data = bytearray(path.read_bytes())
    k = data.index(b"end_header\n") + len(b"end_header\n")
    data[k] ^= 1
    path.write_bytes(bytes(data))


def test_a_done_collector_is_hashed_again_only_where_size_or_time_changed(first_run, field_dir, monkeypatch):
    out, _ = first_run
    folder = out / "collectors" / "C002"
    collector = next(c for c in load_field(field_dir).collectors if c.id == "C002")
    args = run_arguments(collector, folder)
    hashed = []
    real = run_folder.sha256_file

    def counting(path):
        if path != folder / "manifest.json":  # (the stat record is tied to its folder by the manifest's hash)
            hashed.append(path.name)
        return real(path)

    monkeypatch.setattr(run_folder, "sha256_file", counting)
    assert field_task.is_done(folder, args)  # files written just before their record was made are hashed
    assert field_task.stat_path(folder).is_file()
    hashed.clear()
    assert field_task.is_done(folder, args) and hashed == []  # unchanged: nothing hashed
    n_files = len(read_manifest(folder)["inputs"]) + len(read_manifest(folder)["outputs"])
    assert field_task.is_done(folder, args, verify=True) and len(hashed) == n_files  # --verify-inputs
    # Touched (a new modification time, the same content): hashed again, still done, then trusted.
    scan = field_dir / "C002" / "scan_01.ply"
    st = scan.stat()
    os.utime(scan, ns=(st.st_atime_ns, st.st_mtime_ns - 10**10))
    hashed.clear()
    assert field_task.is_done(folder, args) and hashed == ["scan_01.ply"]
    hashed.clear()
    assert field_task.is_done(folder, args) and hashed == []
    # An input's content changed, its size kept (a new modification time): hashed, not done — the
    # collector would be run again; put back: done again.
    _flip_first_value(scan)
    assert not field_task.is_done(folder, args)
    _flip_first_value(scan)
    assert field_task.is_done(folder, args)
    # A result changed in place, same size: hashed, not done; put back: done again.
    page = folder / "report.html"
    original = page.read_bytes()
    page.write_bytes(original.replace(b"<", b"(", 1))
    assert not field_task.is_done(folder, args)
    page.write_bytes(original)
    assert field_task.is_done(folder, args)
    # A file added to the folder since its manifest: not done (without hashing anything).
    (folder / "extra.txt").write_text("x")
    assert not field_task.is_done(folder, args)
    (folder / "extra.txt").unlink()
    assert field_task.is_done(folder, args)


def test_a_rerun_skips_what_is_done_and_a_killed_worker_leaves_no_half_result(first_run, field_dir, client):
    out, first = first_run
    before = _by_id(first)
    # A changed input of a done collector (same content, one more key: its SHA-256 changes).
    campaign = field_dir / "C001" / "campaign.json"
    doc = json.loads(campaign.read_text())
    doc["note"] = "re-exported"
    campaign.write_text(json.dumps(doc))
    collectors = out / "collectors"
    # Each worker's native threads bounded so that workers × threads ≤ cores.
    env = client.run(lambda: os.environ.get("RAYON_NUM_THREADS"))
    assert set(env.values()) == {str(rust_threads(2))} and len(env) == 2
    # … and glibc's sliding mmap threshold left on (field/cluster.py: Dask's fixed trim threshold
    # made every large array a fresh mmap, ~7× the page faults).
    assert set(client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == {None}
    done, killed = threading.Event(), []
    args = (client, "collector-C001", collectors, done, killed)
    killer = threading.Thread(target=_kill_worker_running, args=args)
    killer.start()
    try:
        result = run_field(load_field(field_dir), out, client=client)
    finally:
        done.set()
        killer.join()
    assert killed, "the worker running C001 was not killed: the test did not test that"
    got = _by_id(result)
    assert got["C002"]["skipped"] and got["C003"]["skipped"]
    assert got["C002"]["optical_loss"] == before["C002"]["optical_loss"]
    assert not got["C001"]["skipped"] and got["C001"]["status"] == "ok"
    # The killed run was retried from the start: same inputs → the same numbers, one complete folder.
    for key in ("optical_loss", "intercept_factor_sigma", "sdx_rms_mrad", "mean_delta_x_mm", "rms_deviation_mm"):
        assert got["C001"][key] == before["C001"][key], key
    m = verify_outputs(collectors / "C001")
    assert any(i["path"].endswith("campaign.json") and i["sha256"] for i in m["inputs"])
    assert not list(collectors.glob(".*.partial-*"))
    assert sorted(p.name for p in collectors.iterdir() if not p.name.startswith(".")) == ["C001", "C002", "C003"]
    assert [c["id"] for c in json.loads((out / "field.json").read_text())["collectors"]].count("C001") == 1
    assert got[CORRUPT]["status"] == "failed"


def test_ctrl_c_ends_the_field_cleanly_with_status_130(field_dir, tmp_path):
    out = tmp_path / "stopped"
    argv = [sys.executable, "-m", "troughscan", "field", str(field_dir), "--out", str(out), "--workers", "2", "--quiet"]
    # Its own process group with SIGINT at its default (a background shell ignores it), as a terminal's is.
    p = subprocess.Popen(
        argv,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not (out / "collectors").is_dir() or not list((out / "collectors").glob(".*.partial-*")):
            assert p.poll() is None and time.monotonic() < deadline, "no collector started"
            time.sleep(0.2)
        time.sleep(2.0)  # inside a collector's run
        os.killpg(p.pid, signal.SIGINT)  # what Ctrl-C sends: the whole foreground group
        err = p.communicate(timeout=120)[1]
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130
    assert err.strip().splitlines()[-1] == "troughscan field: interrupted"
    # Only complete folders: no temporary one, each collector folder whole with its manifest.
    left = [q for q in (out / "collectors").iterdir() if not q.name.endswith((".lock", ".stat.json"))]
    assert all(not q.name.startswith(".") for q in left), left
    for q in left:
        verify_outputs(q)
    # The cluster's processes are gone with it.
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.5)
    else:
        pytest.fail("worker processes outlived the interrupted field")
