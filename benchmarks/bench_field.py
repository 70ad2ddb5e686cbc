"""Scaling of ``troughscan field`` (issue 17): the same simulated field run as a plain loop in one process
and on Dask's local cluster, with the same native threads per process.

    cd benchmarks && PYTHONPATH=../python .venv/bin/python bench_field.py [--collectors 4] [--length 4]

Modes, in one run, each into a fresh folder (nothing skipped as done):

- ``loop ×1``, ``loop ×2``: the field's task function over the collectors in a fresh process whose Rust
  (rayon) and BLAS threads are 1, or 2 (what one process gets on the 2-core machine);
- ``dask 1w×1``, ``dask 2w×1``: a LocalCluster of 1 or 2 worker processes of 1 native thread each —
  the same resources per worker, so 1w×1 → 2w×1 is the distribution's own scaling (target ≥ 1.8×);
- ``dask 1w×2``: 1 worker with 2 native threads, what ``troughscan field --workers 1`` gives a user.

Reports, for each: wall time (cluster start and shutdown included), throughput, CPU seconds of every
process (user + system, from ``getrusage`` of this process and its reaped children) and CPU %; for the
Dask modes the CPU split by process and thread (psutil, read just before the cluster closes): the
tasks' Python thread, their native threads (rayon, BLAS), the worker's event loop and Dask's other
threads, and this process (the scheduler, the nannies, the client); the time of each task and which
worker ran it. Then the scaling 1w×1 → 2w×1, Dask's overhead against the loop at the same threads
(wall and CPU-s; target ≤ 5 %), the peak resident memory of each worker, per collector the input and
output bytes (the docs' worked estimate), the machine index (Open3D rays/s, bench_raycast.py's scene,
same run) and the load average before and after each mode (a loaded machine changes the wall times,
and the CPU seconds too, by less).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _anchors import REFERENCE_INDEX, machine_index  # noqa: E402
from troughscan.field import load_field, run_field  # noqa: E402
from troughscan.field.cluster import THREAD_VARIABLES, field_client  # noqa: E402
from troughscan.field.simulate import simulate_field  # noqa: E402
from troughscan.field.task import run_collector  # noqa: E402

#: (name, workers or 0 for the plain loop, native threads per process)
MODES = (("loop ×1", 0, 1), ("loop ×2", 0, 2), ("dask 1w×1", 1, 1), ("dask 2w×1", 2, 1), ("dask 1w×2", 1, 2))


def _bytes(paths) -> int:
    return sum(Path(p).stat().st_size for p in paths)


def _tree_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _cpu() -> float:
    """CPU seconds (user + system) of this process and of its children that ended (the loop's process,
    Dask's workers: reaped when the cluster closes)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def thread_times() -> dict:
    """This process's threads: ``{native id: (kind, CPU seconds)}`` and ``"total"``: the process's CPU
    seconds. Kinds: ``task`` (Dask's executor thread running the collector's Python), ``native``
    (threads Python does not know: rayon, BLAS, Open3D), ``main`` (the main thread: a worker's event
    loop; the loop's collectors), else the thread's name without its numbers (``Profile``, ``IO loop``,
    ``Dask-Offload``, …)."""
    import re
    import threading

    import psutil

    names = {t.native_id: t.name for t in threading.enumerate()}
    p = psutil.Process()
    out: dict = {}
    for th in p.threads():
        name = names.get(th.id)
        if name is None:
            kind = "native"
        elif "Dask-Default-Threads" in name or "Dask-Worker-Threads" in name:
            kind = "task"
        elif name == "MainThread":
            kind = "main"
        else:
            kind = re.sub(r"[-_ ]*[0-9]+$", "", re.sub(r"[0-9]+", "", name)).strip() or "unnamed"
        out[th.id] = (kind, th.user_time + th.system_time)
    t = p.cpu_times()
    out["total"] = t.user + t.system
    return out


def thread_split(after: dict, before: dict | None = None) -> dict:
    """CPU seconds by kind of thread between two :func:`thread_times` readings (``ended``: threads
    gone before ``after``)."""
    before = before or {}
    out: dict = {}
    for tid, v in after.items():
        if tid != "total":
            out[v[0]] = out.get(v[0], 0.0) + v[1] - (before[tid][1] if tid in before else 0.0)
    out["total"] = after["total"] - before.get("total", 0.0)
    out["ended"] = max(0.0, out["total"] - sum(v for k, v in out.items() if k != "total"))
    return out


def _loop_child(field: str, out: str) -> int:
    """The plain loop (in its own process, its native threads set by the parent's environment): one
    JSON line of the summaries and this process's CPU split."""
    spec = load_field(field)
    summaries = [run_collector(c, out) for c in spec.collectors]
    print(json.dumps({"summaries": summaries, "threads": thread_split(thread_times())}))
    return 0


def _loop_server(field: str) -> int:
    """The plain loop as a server (its native threads set by the parent's environment): for each line
    ``<collector id> <out>`` on stdin, that collector run into ``out``; one JSON line back with its
    summary and this process's CPU seconds over it."""
    spec = {c.id: c for c in load_field(field).collectors}
    print(json.dumps({"ready": os.getpid()}), flush=True)
    for line in sys.stdin:
        cid, out = line.split()
        c0 = _own_cpu()
        summary = run_collector(spec[cid], out)
        print(json.dumps({"summary": summary, "cpu": _own_cpu() - c0}), flush=True)
    return 0


def _own_cpu() -> float:
    t = os.times()
    return t.user + t.system


def run_paired(sim: Path, spec, work: Path, rounds: int) -> list[dict]:
    """Dask's overhead per task with the machine's drift taken out: one collector at a time, alternately
    in the plain loop's process (a server kept running, 1 native thread) and on a running 1-worker ×
    1-thread cluster, the order swapped every other pair (ABBA), each into a fresh folder. Per pair: the
    wall time seen from here (the request's round trip: the pipe, or Dask's submit → result) and the CPU
    seconds of the process that ran it (psutil, read around the task)."""
    import psutil

    env = {**os.environ, **dict.fromkeys(THREAD_VARIABLES, "1")}
    argv = [sys.executable, __file__, "--loop-server", str(sim)]
    server = subprocess.Popen(argv, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    json.loads(server.stdout.readline())
    pairs = []
    try:
        with field_client(workers=1, threads=1) as client:
            (worker_pid,) = client.run(os.getpid).values()
            worker = psutil.Process(worker_pid)

            def on_dask(c, out):
                c0, t0 = worker.cpu_times(), time.perf_counter()
                summary = client.submit(
                    run_collector, c, str(out), key=f"paired-{out.name}-{c.id}", pure=False
                ).result()
                t, c1 = time.perf_counter() - t0, worker.cpu_times()
                return summary, t, (c1.user + c1.system) - (c0.user + c0.system)

            def on_loop(c, out):
                t0 = time.perf_counter()
                server.stdin.write(f"{c.id} {out}\n")
                server.stdin.flush()
                doc = json.loads(server.stdout.readline())
                return doc["summary"], time.perf_counter() - t0, doc["cpu"]

            k = 0
            for r in range(rounds):
                for c in spec.collectors:
                    order = (("loop", on_loop), ("dask", on_dask))
                    row = {"id": c.id, "round": r, "first": order[k % 2][0], "load": os.getloadavg()[0]}
                    for name, run in order if k % 2 == 0 else order[::-1]:
                        summary, t, cpu = run(c, work / f"paired_{name}_{r}")
                        row[name] = {"wall": t, "cpu": cpu, "task": summary["seconds"], "status": summary["status"]}
                    pairs.append(row)
                    k += 1
    finally:
        server.stdin.close()
        server.wait(timeout=60)
    return pairs


def print_paired(pairs: list[dict]) -> None:
    import statistics

    print(f"paired (one collector at a time, ABBA; {len(pairs)} pairs): loop ×1 vs dask 1w×1 on a running cluster")
    head = (("id", 6), ("round", 6), ("first", 6), ("load", 6), ("loop s", 8), ("dask s", 8), ("wall %", 8))
    head += (("loop CPU", 9), ("dask CPU", 9), ("CPU %", 7))
    print("".join(f"{h:<{w}}" if h == "id" else f"{h:>{w}}" for h, w in head))
    wall, cpu = [], []
    for p in pairs:
        lo, da = p["loop"], p["dask"]
        wall.append(da["wall"] / lo["wall"] - 1)
        cpu.append(da["cpu"] / lo["cpu"] - 1)
        print(
            f"{p['id']:<6}{p['round']:>6}{p['first']:>6}{p['load']:>6.2f}{lo['wall']:>8.1f}{da['wall']:>8.1f}"
            f"{100 * wall[-1]:>+8.1f}{lo['cpu']:>9.1f}{da['cpu']:>9.1f}{100 * cpu[-1]:>+7.1f}"
        )
    n = len(pairs)
    se = (lambda v: statistics.stdev(v) / n**0.5) if n > 1 else (lambda v: float("nan"))
    tot = sum(p["dask"]["wall"] for p in pairs) / sum(p["loop"]["wall"] for p in pairs) - 1
    print(
        f"Dask overhead per task: wall {100 * statistics.mean(wall):+.1f} ± {100 * se(wall):.1f} % (mean ± SE), "
        f"median {100 * statistics.median(wall):+.1f} %, total {100 * tot:+.1f} %; "
        f"CPU-s {100 * statistics.mean(cpu):+.1f} ± {100 * se(cpu):.1f} % (target ≤ 5 %)"
    )


def run_loop(field: Path, out: Path, threads: int) -> tuple[list, dict]:
    env = {**os.environ, **dict.fromkeys(THREAD_VARIABLES, str(threads))}
    argv = [sys.executable, __file__, "--loop-child", str(field), str(out)]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
    doc = json.loads(done.stdout.strip().splitlines()[-1])
    return doc["summaries"], {"loop process": doc["threads"]}


def run_dask(spec, out: Path, workers: int, threads: int) -> tuple[list, dict]:
    """The field on a local cluster; its summaries and the CPU split of its processes, read before the
    cluster closes (the rest — its shutdown — is in the mode's total only)."""
    before = thread_times()
    with field_client(workers=workers, threads=threads) as client:
        result = run_field(spec, out, client=client)
        split = {f"worker {pid}": v for pid, v in client.run(_pid_and_split).values()}
        split["this process (scheduler, nannies, client)"] = thread_split(thread_times(), before)
    return result.collectors, split


def _pid_and_split():
    return os.getpid(), thread_split(thread_times())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--collectors", type=int, default=4)
    ap.add_argument("--length", type=float, default=4.0, help="collector length (m): 4 for quick, 12 the paper's")
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--rays", type=int, default=50_000)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0, help="the simulated field's seed (0: every collector converges)")
    ap.add_argument(
        "--modes", default=",".join(m[0] for m in MODES), help="comma-separated subset of the modes ('' for none)"
    )
    ap.add_argument("--work", default=None, help="scratch folder (default: a temporary one, removed)")
    ap.add_argument(
        "--paired",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="also measure Dask's overhead per task, loop and 1-worker cluster alternating (ROUNDS over the field)",
    )
    ap.add_argument("--loop-child", nargs=2, metavar=("FIELD", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--loop-server", metavar="FIELD", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.loop_child:
        return _loop_child(*a.loop_child)
    if a.loop_server:
        return _loop_server(a.loop_server)
    modes = [m for m in MODES if m[0] in a.modes.split(",")]

    load0 = os.getloadavg()
    index = machine_index()
    work = Path(a.work or tempfile.mkdtemp(prefix="bench_field_"))
    rows, splits, summaries = [], {}, {}
    try:
        t0 = time.perf_counter()
        sim = work / "sim"
        options = {"rays": a.rays, "samples": a.samples}
        simulate_field(a.collectors, sim, length_m=a.length, resolution=a.resolution, seed=a.seed, options=options)
        t_sim = time.perf_counter() - t0
        spec = load_field(sim)
        inputs = _bytes({p for c in spec.collectors for p in c.input_files()}) / len(spec)
        for k, (name, workers, threads) in enumerate(modes):
            out = work / f"mode{k}"
            t0, c0, l0 = time.perf_counter(), _cpu(), os.getloadavg()[0]
            if workers == 0:
                summaries[name], splits[name] = run_loop(sim, out, threads)
            else:
                summaries[name], splits[name] = run_dask(spec, out, workers, threads)
            rows.append((name, workers, threads, time.perf_counter() - t0, _cpu() - c0, l0, os.getloadavg()[0]))
        pairs = run_paired(sim, spec, work, a.paired) if a.paired else []
        done = work / ("mode0" if modes else "paired_loop_0") / "collectors"
        outputs = _tree_bytes(done) / len(spec)
        # The same collectors measured whichever way they ran (the numbers themselves: tests/field).
        every = [*((s["id"], s["status"]) for v in summaries.values() for s in v)]
        every += [(p["id"], p[m]["status"]) for p in pairs for m in ("loop", "dask")]
        assert all(status == dict(every)[cid] for cid, status in every)
    finally:
        if a.work is None:
            shutil.rmtree(work, ignore_errors=True)
    load1 = os.getloadavg()

    n = len(spec)
    for s in summaries[modes[0][0]] if modes else []:
        if s["status"] != "ok":
            print(f"not measured (the same in every mode): {s['id']}: {s.get('error')}")
    print(f"machine index {index:.3g} Open3D rays/s (reference {REFERENCE_INDEX:.2g}); cores {os.cpu_count()}")
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f}")
    print(
        f"field: {n} collectors of {a.length:g} m at 1/{a.resolution}, rays {a.rays:g}, samples {a.samples}; "
        f"simulated in {t_sim:.0f} s"
    )
    print(f"per collector: inputs {inputs / 1e6:.1f} MB, outputs {outputs / 1e6:.1f} MB")
    print(f"{'mode':<12}{'wall s':>8}{'coll/min':>10}{'scaled s':>10}{'CPU s':>8}{'CPU %':>7}{'load':>11}  tasks (s)")
    wall, cpu = {}, {}
    for name, _, _, t, c, l0, l1 in rows:
        wall[name], cpu[name] = t, c
        tasks = " ".join(f"{s['seconds']:.1f}" for s in sorted(summaries[name], key=lambda s: s["id"]))
        scaled = t * index / REFERENCE_INDEX
        print(
            f"{name:<12}{t:>8.1f}{60 * n / t:>10.2f}{scaled:>10.1f}{c:>8.1f}{100 * c / t:>7.0f}"
            f"{l0:>6.2f}→{l1:<4.2f}  {tasks}"
        )
    for name, split in splits.items():
        for proc, parts in split.items():
            text = ", ".join(f"{k} {v:.1f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v >= 0.05)
            print(f"CPU-s {name}, {proc}: {text}")
    for name in wall:
        pids = {}
        for s in summaries[name]:
            pids.setdefault(s["pid"], []).append(s["id"])
        if len(pids) > 1:
            print(f"{name}: tasks per worker " + "; ".join(", ".join(v) for v in pids.values()))

    def ratio(a_, b_, what):
        if a_ in wall and b_ in wall:
            print(
                f"{what}: wall {100 * (wall[a_] / wall[b_] - 1):+.1f} %, CPU-s {100 * (cpu[a_] / cpu[b_] - 1):+.1f} %"
                " (target ≤ 5 %)"
            )

    if "dask 1w×1" in wall and "dask 2w×1" in wall:
        print(f"scaling 1 → 2 workers at 1 thread each: {wall['dask 1w×1'] / wall['dask 2w×1']:.2f}x (target ≥ 1.8)")
    if "loop ×1" in wall and "dask 2w×1" in wall:
        print(f"dask 2w×1 against the loop at 1 thread: {wall['loop ×1'] / wall['dask 2w×1']:.2f}x")
    if "dask 1w×2" in wall and "dask 2w×1" in wall:
        print(f"2 workers × 1 thread against 1 worker × 2 threads: {wall['dask 1w×2'] / wall['dask 2w×1']:.2f}x")
    ratio("dask 1w×1", "loop ×1", "Dask overhead, 1 worker × 1 thread against the loop × 1")
    ratio("dask 1w×2", "loop ×2", "Dask overhead, 1 worker × 2 threads against the loop × 2")
    ratio("dask 2w×1", "loop ×1", "2 workers × 1 thread against the loop × 1 (CPU-s: the work; wall: ideal −50 %)")
    if pairs:
        print_paired(pairs)
    for name, workers, _, *_ in rows:
        if workers:
            peaks = {}
            for s in summaries[name]:
                peaks[s["pid"]] = max(peaks.get(s["pid"], 0), s["peak_rss_bytes"])
            print(f"peak RSS per worker ({name}): " + ", ".join(f"{v / 2**30:.2f} GiB" for v in peaks.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
