"""Memory and time of the streamed campaign across scanner resolutions: ``troughscan simulate`` then
``troughscan run`` on its files, each stage a separate process under ``/usr/bin/time -v``.

    cd benchmarks && PYTHONPATH=../python .venv/bin/python bench_memory.py --resolutions 32 16 8 [4]

Per resolution and stage: wall time, CPU utilisation (user + system over wall, of 2 cores = 200 %), peak
resident set (``Maximum resident set size``), major and minor page faults; beside them the estimate of
:func:`troughscan.memory.run_peak_bytes` and the machine index (Open3D RaycastingScene rays/s on
bench_raycast.py's scene: one 1/8 paper scan, same run) with each wall time scaled to an index of 2.0e7
(time × index / 2.0e7, the issue's convention). The scratch folders go in ``--work`` (default a temporary
directory) and are removed after each resolution.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import troughscan as ts  # noqa: E402
from _anchors import REFERENCE_INDEX, machine_index  # noqa: E402
from troughscan.memory import run_peak_bytes  # noqa: E402

FIELDS = {
    "wall": r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)",
    "cpu": r"Percent of CPU this job got: (\d+)%",
    "rss_kb": r"Maximum resident set size \(kbytes\): (\d+)",
    "major": r"Major \(requiring I/O\) page faults: (\d+)",
    "minor": r"Minor \(reclaiming a frame\) page faults: (\d+)",
}


def _seconds(text: str) -> float:
    parts = [float(p) for p in text.split(":")]
    return sum(p * 60**k for k, p in enumerate(reversed(parts)))


def timed(cmd: list[str], log: Path) -> dict:
    """Run ``cmd`` under ``/usr/bin/time -v``; its figures (wall s, CPU %, peak RSS GB, page faults)."""
    env = {**os.environ, "PYTHONPATH": str(Path(ts.__file__).parents[1])}
    with open(log, "w") as f:
        r = subprocess.run(["/usr/bin/time", "-v", *cmd], stdout=f, stderr=subprocess.STDOUT, env=env)
    text = log.read_text()
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}); see {log}:\n{text[-3000:]}")
    got = {k: re.search(p, text).group(1) for k, p in FIELDS.items()}
    return {
        "wall": _seconds(got["wall"]),
        "cpu": int(got["cpu"]),
        "rss_gb": int(got["rss_kb"]) * 1024 / 1e9,
        "major": int(got["major"]),
        "minor": int(got["minor"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolutions", type=int, nargs="+", default=[32, 16, 8])
    ap.add_argument("--work", type=Path, default=None, help="scratch folder (default: a temporary one)")
    args = ap.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-memory-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    index = machine_index()
    took = time.perf_counter() - t0
    print(f"machine index: Open3D RaycastingScene {index:.3e} rays/s (one 1/8 scan; measured in {took:.0f} s)")
    exe = [sys.executable, "-m", "troughscan"]
    rows = []
    for k in args.resolutions:
        sim_dir, run_dir = work / f"sim_{k}", work / f"run_{k}"
        scanner = ts.Scanner.focus3d_120s(resolution=k)
        est = run_peak_bytes(scanner.points_per_scan, 12) / 1e9
        sim = timed([*exe, "simulate", "--resolution", str(k), "--out", str(sim_dir), "--quiet"], work / f"sim_{k}.log")
        points = sum(e["points"] for e in json.loads((sim_dir / "campaign.json").read_text())["scans"])
        run = timed(
            [*exe, "run", str(sim_dir / "campaign.json"), "--reference", str(sim_dir / "reference.ply"),
             "--out", str(run_dir), "--quiet"],
            work / f"run_{k}.log",
        )  # fmt: skip
        for stage, m in (("simulate", sim), ("run", run)):
            rows.append((k, stage, points, m, est))
        shutil.rmtree(sim_dir, ignore_errors=True)
        shutil.rmtree(run_dir, ignore_errors=True)
        _print(rows, index)
    print(f"\n(total {time.perf_counter() - t0:.0f} s; scaled = wall × {index:.3e} / {REFERENCE_INDEX:.1e})")


def _print(rows: list, index: float) -> None:
    print(
        "\n| resolution | stage | points | wall s | scaled s | CPU % | peak RSS GB | estimate GB "
        "| major / minor faults |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for k, stage, points, m, est in rows:
        print(
            f"| 1/{k} | {stage} | {points / 1e6:.1f} M | {m['wall']:.1f} | {m['wall'] * index / REFERENCE_INDEX:.1f} | "
            f"{m['cpu']} | {m['rss_gb']:.2f} | {est:.2f} | {m['major']:,} / {m['minor']:,} |"
        )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
