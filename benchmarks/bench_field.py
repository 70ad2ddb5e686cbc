"""Scaling of ``troughscan field`` (issue 17): the same simulated field run as a plain loop in one process,
then on Dask with 1 and 2 worker processes.

    cd benchmarks && PYTHONPATH=../python .venv/bin/python bench_field.py [--collectors 4] [--length 4]

Reports: wall time and throughput (collectors per minute) of each; the speed-up from 1 to 2 workers
(target ≥ 1.8× on 2 cores); Dask's overhead, 1 worker against the plain loop over the same collectors
(target ≤ 5 %); the peak resident memory of each worker process (``ru_maxrss`` at the end of its last
task); per collector the input (scans, campaign) and output bytes and the mean task time, the inputs of
the docs' worked estimate; the machine index (Open3D rays/s, bench_raycast.py's scene, same run) and
the load average before and after; the CPU seconds of each mode (this process and the workers), which
a loaded machine does not change as it changes the wall times. Each mode writes into a fresh folder
(nothing is skipped as done).
The plain loop runs the same task function in this process, with every core's threads for its Rust
kernels, as one Dask worker has them.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _anchors import REFERENCE_INDEX, machine_index  # noqa: E402
from troughscan.field import load_field, run_field  # noqa: E402
from troughscan.field.simulate import simulate_field  # noqa: E402
from troughscan.field.task import run_collector  # noqa: E402


def _bytes(paths) -> int:
    return sum(Path(p).stat().st_size for p in paths)


def _tree_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _cpu() -> float:
    """CPU seconds (user + system) of this process and of its children that ended (Dask's workers,
    reaped when the cluster closes)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--collectors", type=int, default=4)
    ap.add_argument("--length", type=float, default=4.0, help="collector length (m): 4 for quick, 12 the paper's")
    ap.add_argument("--resolution", type=int, default=32)
    ap.add_argument("--rays", type=int, default=200_000)
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="the simulated field's seed (0: every collector converges)")
    ap.add_argument("--work", default=None, help="scratch folder (default: a temporary one, removed)")
    a = ap.parse_args()

    load0 = os.getloadavg()
    index = machine_index()
    work = Path(a.work or tempfile.mkdtemp(prefix="bench_field_"))
    try:
        t0 = time.perf_counter()
        options = {"rays": a.rays, "samples": a.samples}
        sim = work / "sim"
        simulate_field(a.collectors, sim, length_m=a.length, resolution=a.resolution, seed=a.seed, options=options)
        t_sim = time.perf_counter() - t0
        spec = load_field(work / "sim")
        inputs = _bytes({p for c in spec.collectors for p in c.input_files()}) / len(spec)

        t0, c0 = time.perf_counter(), _cpu()
        loop = [run_collector(c, str(work / "loop")) for c in spec.collectors]
        t_loop, cpu = time.perf_counter() - t0, {0: _cpu() - c0}
        failed = [f"{s['id']}: {s.get('error')}" for s in loop if s["status"] != "ok"]
        outputs = _tree_bytes(work / "loop" / "collectors") / len(spec)

        walls, results = {}, {}
        for n in (1, 2):
            t0, c0 = time.perf_counter(), _cpu()
            results[n] = run_field(spec, work / f"dask{n}", workers=n)
            walls[n], cpu[n] = time.perf_counter() - t0, _cpu() - c0
        # The same collectors measured whichever way they ran (the numbers themselves: tests/field).
        status = {s["id"]: s["status"] for s in loop}
        assert all(status[s["id"]] == s["status"] for n in (1, 2) for s in results[n].collectors)
    finally:
        if a.work is None:
            shutil.rmtree(work, ignore_errors=True)
    load1 = os.getloadavg()

    n = len(spec)
    task_mean = sum(s["seconds"] for s in loop) / n
    for line in failed:
        print(f"not measured (the same in every mode): {line}")
    print(f"machine index {index:.3g} Open3D rays/s (reference {REFERENCE_INDEX:.2g}); cores {os.cpu_count()}")
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f}")
    print(
        f"field: {n} collectors of {a.length:g} m at 1/{a.resolution}, rays {a.rays:g}, samples {a.samples}; "
        f"simulated in {t_sim:.0f} s"
    )
    print(f"per collector: inputs {inputs / 1e6:.1f} MB, outputs {outputs / 1e6:.1f} MB, task {task_mean:.1f} s (loop)")
    print(f"{'mode':<22}{'wall s':>9}{'coll/min':>10}{'scaled s':>10}{'CPU s':>9}{'CPU %':>7}")
    rows = [("plain loop", t_loop, cpu[0]), ("dask, 1 worker", walls[1], cpu[1]), ("dask, 2 workers", walls[2], cpu[2])]
    for name, t, c in rows:
        scaled = t * index / REFERENCE_INDEX
        print(f"{name:<22}{t:>9.1f}{60 * n / t:>10.2f}{scaled:>10.1f}{c:>9.1f}{100 * c / t:>7.0f}")
    print(f"speed-up 1 → 2 workers: {walls[1] / walls[2]:.2f}x (target ≥ 1.8)")
    print(f"Dask overhead, 1 worker against the loop: {100 * (walls[1] / t_loop - 1):+.1f} % (target ≤ 5 %)")
    # CPU seconds do not depend on what else runs on the machine (wall times do, when it is loaded).
    print(
        f"Dask CPU overhead against the loop: 1 worker {100 * (cpu[1] / cpu[0] - 1):+.1f} %, "
        f"2 workers {100 * (cpu[2] / cpu[0] - 1):+.1f} %"
    )
    for k in (1, 2):
        peaks = {}
        for s in results[k].collectors:
            peaks[s["pid"]] = max(peaks.get(s["pid"], 0), s["peak_rss_bytes"])
        print(f"peak RSS per worker ({k} worker(s)): " + ", ".join(f"{v / 2**30:.2f} GiB" for v in peaks.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
