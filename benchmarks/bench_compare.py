"""Comparing two campaigns: troughscan.compare vs py4dgeo's M3C2 on the same two clouds with the
same core points, normals, cylinder radius and depth, in the same run.

    bash benchmarks/setup_env.sh && benchmarks/.venv/bin/python benchmarks/bench_compare.py

The clouds: two synthetic rear-face clouds of the 12 m prototype at the paper's density and noise
(9.0 M points each, σ = 3 mm along the normal, 0.5 % multipath outliers, rib points; the surface
tests' generator, tests/surface/synth.py), B with the demo's planted twist (3 mrad / 0.96 over 12 m)
and a −6 mm dent. Core points: the default 2.5 cm grid (111 k), the design normals; radius 5 cm,
half depth 5 cm (py4dgeo's ``cyl_radius`` and ``max_distance``). Prints both times, the ratio, the
agreement of the distances (mean of B − mean of A along the normal), the twist recovered, and the
machine index (Open3D's RaycastingScene rays/s from bench_raycast.py, same run) with the whole
compare scaled to an index of 2e7.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests" / "surface"))
from synth import PAPER_DENSITY, PAPER_SIGMA, dent, rear_cloud, total, twist  # noqa: E402

import troughscan as ts  # noqa: E402
from _anchors import REFERENCE_INDEX, machine_index  # noqa: E402
from troughscan.compare import CoreGrid  # noqa: E402

RATE = 0.003 / 0.96 / 12.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--density", type=float, default=PAPER_DENSITY, help="points per m² (default the paper's)")
    ap.add_argument("--no-index", action="store_true", help="skip the machine index")
    ap.add_argument("--no-py4dgeo", action="store_true")
    args = ap.parse_args()
    collector = ts.Collector.paper_prototype()
    t0 = time.perf_counter()
    flat = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
    a, _ = rear_cloud(collector, flat, seed=1, density=args.density, sigma=PAPER_SIGMA)
    b, _ = rear_cloud(
        collector, total(twist(RATE), dent(0.006, -1.9, 3.0, 0.45)), seed=2, density=args.density, sigma=PAPER_SIGMA
    )
    print(f"clouds: {len(a):,} and {len(b):,} points ({time.perf_counter() - t0:.1f} s to make)")
    grid = CoreGrid.design(collector, margin=0.05)
    core, normals = grid.points_and_normals()
    print(f"core points: {grid.size:,} ({grid.shape[0]} × {grid.shape[1]}, 2.5 cm); radius 5 cm, half depth 5 cm")

    ts.compare(a[:100_000], b[:100_000], collector)  # warm-up (imports, thread pool)
    times = []
    for _ in range(3):
        t = time.perf_counter()
        res = ts.compare(a, b, collector, torque=2.0e4)
        times.append(time.perf_counter() - t)
    t_ts = min(times)
    print(
        f"troughscan.compare (whole: both clouds' cylinders, LoD, twist): {t_ts:.2f} s best of 3 "
        f"(cylinders {res.seconds['cylinders']:.2f} s)"
    )
    tw = res.twist
    print(
        f"  twist rate {1e3 * tw.rate:.5f} ± {1e3 * tw.rate_sigma:.5f} mrad/m (planted {1e3 * RATE:.5f}: "
        f"{(tw.rate - RATE) / tw.rate_sigma:+.2f} σ); significant {100 * res.significant[res.valid].mean():.1f} %"
    )

    if not args.no_py4dgeo:
        import py4dgeo

        t = time.perf_counter()
        e1, e2 = py4dgeo.Epoch(a), py4dgeo.Epoch(b)
        m3c2 = py4dgeo.M3C2(
            epochs=(e1, e2),
            corepoints=core,
            corepoint_normals=normals,
            cyl_radius=0.05,
            max_distance=0.05,
            registration_error=0.0,
        )
        dist, unc = m3c2.run()
        t_py = time.perf_counter() - t
        print(f"py4dgeo {py4dgeo.__version__} M3C2 (epochs, KD-trees, run): {t_py:.2f} s")
        print(f"ratio py4dgeo / troughscan = {t_py / t_ts:.1f}x")
        ours = res.change
        both = np.isfinite(dist) & np.isfinite(ours)
        diff = np.abs(dist[both] - ours[both])
        counts_py = unc["num_samples1"], unc["num_samples2"]
        print(
            f"distances: {both.sum():,} core points with both; within 0.1 mm: {100 * np.mean(diff < 1e-4):.3f} %; "
            f"max |Δ| {1e3 * diff.max():.1e} mm; counts equal {100 * np.mean(counts_py[0] == res.a.count):.2f} % "
            f"/ {100 * np.mean(counts_py[1] == res.b.count):.2f} %"
        )
    if not args.no_index:
        index = machine_index()
        print(f"machine index: Open3D RaycastingScene {index:.3e} rays/s (bench_raycast.py scene)")
        print(f"whole compare scaled to index {REFERENCE_INDEX:.0e}: {t_ts * index / REFERENCE_INDEX:.2f} s")


if __name__ == "__main__":
    main()
