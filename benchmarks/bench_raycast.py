"""Ray casting: one paper scan (1/8, ±45°, 6.55 M rays) from a paper station against the trough
scene, troughscan vs Open3D RaycastingScene (Embree), same mesh, same rays, same run.

    bash benchmarks/setup_env.sh && benchmarks/.venv/bin/python benchmarks/bench_raycast.py

Prints the rate of each and the ratio; also times the whole 12-station campaign simulation.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import troughscan as ts  # noqa: E402
from _anchors import best_of, import_open3d  # noqa: E402
from troughscan.scanner.instrument import cast_scan  # noqa: E402


def incoherent_rays(scene, n: int, seed: int = 0):
    """``n`` rays from origins uniform in the scene's bounding box grown by 1 m, along directions
    uniform on the sphere: no two neighbours alike (world frame, m)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.vertices.min(0) - 1.0, scene.vertices.max(0) + 1.0
    o = rng.uniform(lo, hi, size=(n, 3))
    d = rng.normal(size=(n, 3))
    return "incoherent (box origins, sphere directions)", o, d / np.linalg.norm(d, axis=1)[:, None]


def coherent_bundle(scene, side: int):
    """A ``side`` × ``side`` bundle of parallel rays (sun-like) onto the scene along minus its mean
    face normal, from a plane 10 m out covering the scene, in scan-line order (world frame, m)."""
    v, f = scene.vertices, scene.triangles
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).sum(0)
    normal /= np.linalg.norm(normal)
    e1 = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    centre = 0.5 * (v.min(0) + v.max(0))
    half = 0.5 * np.linalg.norm(v.max(0) - v.min(0))
    a = np.linspace(-half, half, side)
    A, B = np.meshgrid(a, a, indexing="ij")
    o = centre + 10.0 * normal + A.reshape(-1, 1) * e1 + B.reshape(-1, 1) * e2
    return f"coherent bundle ({side}x{side} parallel rays)", o, np.broadcast_to(-normal, o.shape).copy()


def main() -> None:
    collector = ts.Collector.paper_prototype()
    scene = collector.mesh(load=ts.LoadCase.gravity())
    scanner = ts.Scanner.focus3d_120s(resolution=8)
    camp = ts.Campaign.paper(collector, scanner, seed=0)
    T = camp.stations[1].T_world_scan
    rows, cols = scanner.grid_shape
    n_rays = rows * cols
    print(f"scene: {scene.num_triangles:,} triangles; scan grid {rows} x {cols} = {n_rays:,} rays")

    t_build, index = best_of(scene.index, 3)
    t_ts, (t_grid, tri_grid) = best_of(lambda: cast_scan(index, T, scanner), 3)

    # The same rays as explicit origins/directions (world frame).
    el_top, step, nrows, az0, daz, ncols = scanner.core_grid()
    el = el_top - step * np.arange(nrows)
    az = az0 + daz * np.arange(ncols)
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    d_scan = np.stack([ce * np.cos(az)[None, :], ce * np.sin(az)[None, :], np.broadcast_to(se, (nrows, ncols))], -1)
    d_world = d_scan.reshape(-1, 3) @ T[:3, :3].T
    o = np.broadcast_to(T[:3, 3], d_world.shape)

    o3d = import_open3d()
    t0 = time.perf_counter()
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.triangles.astype(np.uint32))
    )
    rays = o3d.core.Tensor(np.hstack([o, d_world]).astype(np.float32))
    t_o3d_setup = time.perf_counter() - t0
    rs.cast_rays(rays)  # warm-up builds Embree's BVH
    t_o3d, ans = best_of(lambda: rs.cast_rays(rays), 3)
    t_hit = ans["t_hit"].numpy()

    # Agreement (Open3D is float32: compare within its precision).
    both = np.isfinite(t_hit) & np.isfinite(t_grid.ravel())
    diff = np.abs(t_hit[both] - t_grid.ravel()[both])
    agree = np.mean(diff < 1e-3)

    # BVH walk (one ray at a time) on a 1 M-ray subset, for reference.
    sub = np.random.default_rng(0).choice(n_rays, 1_000_000, replace=False)
    t_bvh, _ = best_of(lambda: index.cast_rays(np.ascontiguousarray(o[sub]), np.ascontiguousarray(d_world[sub])), 3)

    r_ts, r_o3d, r_bvh = n_rays / t_ts, n_rays / t_o3d, sub.size / t_bvh
    generic = [("1 M rays of the scan, shuffled", np.ascontiguousarray(o[sub]), np.ascontiguousarray(d_world[sub]))]
    generic += [incoherent_rays(scene, 1_000_000), coherent_bundle(scene, 1000)]
    for name, go, gd in generic:
        t_g, hits = best_of(lambda go=go, gd=gd: index.cast_rays(go, gd), 3)
        g_rays = o3d.core.Tensor(np.hstack([go, gd]).astype(np.float32))
        rs.cast_rays(g_rays)
        t_g3, g_ans = best_of(lambda g_rays=g_rays: rs.cast_rays(g_rays), 3)
        g_hit = g_ans["t_hit"].numpy()
        same = np.mean(np.isfinite(g_hit) == np.isfinite(hits.t))
        print(
            f"MeshIndex.cast_rays, {name}: {len(go) / t_g:10.3e} rays/s vs Open3D {len(go) / t_g3:10.3e}: "
            f"ratio {t_g3 / t_g:.2f}x (hit/miss agree on {same * 100:.2f} %, Open3D float32)"
        )
    print(f"troughscan grid cast : {r_ts:10.3e} rays/s  ({t_ts * 1e3:.0f} ms)")
    print(f"troughscan BVH walk  : {r_bvh:10.3e} rays/s  (generic MeshIndex.cast_rays, 1 M random rays of the scan)")
    print(f"Open3D RaycastingScene: {r_o3d:10.3e} rays/s  ({t_o3d * 1e3:.0f} ms, float32)")
    print(f"ratio troughscan grid / Open3D = {r_ts / r_o3d:.2f}x ; BVH walk / Open3D = {r_bvh / r_o3d:.2f}x")
    print(f"hits agreeing within 1 mm: {agree * 100:.3f} %  (of {both.sum():,} rays hit by both)")
    print(f"index build: troughscan {t_build * 1e3:.0f} ms; Open3D scene+rays setup {t_o3d_setup * 1e3:.0f} ms")
    print(f"index memory: {index.nbytes() / scene.num_triangles:.0f} bytes/triangle")

    t0 = time.perf_counter()
    camp.simulate(scene, index=index, seed=0, corner_z=collector.rib_z)
    t_campaign = time.perf_counter() - t0
    print(f"12-station campaign at 1/8 (cast + scanner physics): {t_campaign:.1f} s")


if __name__ == "__main__":
    main()
