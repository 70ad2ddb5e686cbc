"""Inspection benchmarks: closest points against Open3D, and the best-fit of a full-size cloud.

1. Closest points of 1 M points near the trough shell of the foundation benchmark (x = y²/(4f),
   12 m × 5.77 m, 300 × 580 quads = 348k triangles), in random order, by
   ``troughscan.MeshIndex.closest_points`` (float64) and by Open3D's
   ``RaycastingScene.compute_closest_points`` (float32), in the same run, interleaved, best of
   ``--repeat``. Two spreads: 3 mm (the scanner's noise: what inspection sees) and 2 cm.
2. Best-fit of a 9 M-point cloud (the paper's 8.9 M) sampled on the rear face and ribs of the
   paper prototype with 3 mm noise and moved by a known offset, ``troughscan.inspect`` to
   convergence; time, iterations and the error of the recovered transform.

Open3D lives in the benchmarks' own venv, with troughscan installed there::

    bash benchmarks/setup_env.sh && benchmarks/.venv/bin/python benchmarks/bench_inspection.py

(Open3D needs libusb: the ``libusb-package`` wheel, loaded first by ``_anchors.import_open3d``.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _anchors import REFERENCE_INDEX, import_open3d, machine_index  # noqa: E402


def trough_shell(ny=300, nz=580, f=1.71):
    y = np.linspace(-2.885, 2.885, ny + 1)
    z = np.linspace(-6.0, 6.0, nz + 1)
    Z, Y = np.meshgrid(z, y, indexing="ij")
    V = np.column_stack([(Y * Y / (4 * f)).ravel(), Y.ravel(), Z.ravel()])
    w = ny + 1
    j, i = np.meshgrid(np.arange(nz), np.arange(ny), indexing="ij")
    a = (j * w + i).ravel()
    T = np.concatenate([np.column_stack([a, a + 1, a + w + 1]), np.column_stack([a, a + w + 1, a + w])])
    return V, T


def near_points(n, sigma, rng, f=1.71):
    y = rng.uniform(-2.885, 2.885, n)
    z = rng.uniform(-6.0, 6.0, n)
    return np.column_stack([y * y / (4 * f), y, z]) + rng.normal(0.0, sigma, (n, 3))


def bench_closest(n, repeat):
    o3d = import_open3d()

    from troughscan import MeshIndex

    V, T = trough_shell()
    t0 = time.perf_counter()
    idx = MeshIndex(V, T)
    idx.closest_points(np.zeros((1, 3)))  # builds the closest-point structure
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(T.astype(np.uint32)))
    scene.compute_closest_points(o3d.core.Tensor(np.zeros((1, 3), np.float32)))  # builds the BVH
    t_build_o3d = time.perf_counter() - t0
    print(f"mesh: {T.shape[0]:,} triangles; build: troughscan {t_build:.3f} s, Open3D {t_build_o3d:.3f} s")
    rng = np.random.default_rng(0)
    for sigma in (0.003, 0.02):
        P = near_points(n, sigma, rng)
        P32 = o3d.core.Tensor(P.astype(np.float32))
        best_ts, best_o3d = np.inf, np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = idx.closest_points(P)
            best_ts = min(best_ts, time.perf_counter() - t0)
            t0 = time.perf_counter()
            ans = scene.compute_closest_points(P32)
            best_o3d = min(best_o3d, time.perf_counter() - t0)
        d_o3d = np.linalg.norm(ans["points"].numpy().astype(np.float64) - P, axis=1)
        agree = np.max(np.abs(d_o3d - res.distance))
        print(
            f"σ = {sigma * 1e3:g} mm, {n:,} points: troughscan {n / best_ts / 1e6:.2f} M points/s (float64), "
            f"Open3D {n / best_o3d / 1e6:.2f} M points/s (float32), ratio {best_o3d / best_ts:.2f}; "
            f"max |Δdistance| {agree:.2e} m"
        )


def bench_bestfit(n, index_too=True):
    from troughscan import inspect
    from troughscan.collector.model import Collector
    from troughscan.geometry.parts import Part
    from troughscan.geometry.transforms import apply, invert, make, rotation_about_axis, rotation_angle_deg

    collector = Collector.paper_prototype()
    ref = collector.mesh(include_room=False).select(Part.structure())
    scanned = ref.select((Part.REAR, Part.RIB))
    rng = np.random.default_rng(1)
    A = scanned.areas()
    tri = rng.choice(len(A), n, p=A / A.sum())
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    Vt = scanned.vertices[scanned.triangles[tri]]
    truth = Vt[:, 0] + (Vt[:, 1] - Vt[:, 0]) * u[:, :1] + (Vt[:, 2] - Vt[:, 0]) * u[:, 1:]
    del Vt, u, tri
    truth += rng.normal(0.0, 0.003, truth.shape)
    T_true = make(rotation_about_axis([0.2, -0.5, 1.0], np.radians(0.4)), [0.03, -0.02, 0.05])
    cloud = apply(invert(T_true), truth)
    del truth
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        r = inspect(cloud, ref)
        dt = time.perf_counter() - t0
    index = machine_index() if index_too else None
    E = r.T_reference_cloud @ invert(T_true)
    err = np.abs(apply(E, cloud[::100]) - apply(np.eye(4), cloud[::100]))
    exact = int(np.sum(r.history["exact"]))
    print(
        f"best-fit of {n:,} points: {dt:.1f} s, {r.iterations} iterations ({exact} with exact search), "
        f"converged={r.converged}; {r.statistics.points_analyzed:,} analysed, RMS {r.statistics.rms_mm:.3f} mm; "
        f"rotation error {rotation_angle_deg(E[:3, :3]):.5f}°, max point error {err.max() * 1e3:.3f} mm"
    )
    if index is not None:
        print(
            f"machine index (Open3D rays/s, bench_raycast.py's scene, right after): {index:.3e}; "
            f"best-fit scaled to {REFERENCE_INDEX:.1e}: {dt * index / REFERENCE_INDEX:.1f} s (target 10 s)"
        )


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--points", type=int, default=1_000_000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--bestfit-points", type=int, default=9_000_000)
    p.add_argument("--skip-open3d", action="store_true")
    p.add_argument("--skip-bestfit", action="store_true")
    p.add_argument("--no-index", action="store_true", help="skip the machine index after the best-fit")
    a = p.parse_args()
    print(
        f"{os.cpu_count()} CPUs, RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'all')}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    if not a.skip_open3d:
        bench_closest(a.points, a.repeat)
    if not a.skip_bestfit:
        bench_bestfit(a.bestfit_points, index_too=not a.no_index)


if __name__ == "__main__":
    main()
