"""Shared helpers of the benchmarks: importing the anchors, timing, and the machine index."""

from __future__ import annotations

import time

import numpy as np

#: The machine index the issues' time targets are scaled to (Open3D rays/s): time × index / 2.0e7.
REFERENCE_INDEX = 2.0e7


def import_open3d():
    """Open3D's wheel needs libusb at import: load the libusb-package copy first."""
    try:
        import ctypes

        import libusb_package  # noqa: F401

        path = libusb_package.get_library_path()
        if path:
            ctypes.CDLL(str(path))
    except ImportError:
        pass
    import open3d as o3d

    return o3d


def best_of(fn, repeat: int = 3):
    """Best wall time of ``repeat`` calls (s) and the last result."""
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def machine_index() -> float:
    """The machine index: Open3D RaycastingScene's rays/s casting one 1/8 paper scan (station 2 of the
    paper's campaign on the gravity-loaded prototype: bench_raycast.py's scene and rays), best of 3
    after a warm-up that builds Embree's BVH."""
    import troughscan as ts

    collector = ts.Collector.paper_prototype()
    scene = collector.mesh(load=ts.LoadCase.gravity())
    scanner = ts.Scanner.focus3d_120s(resolution=8)
    T = ts.Campaign.paper(collector, scanner, seed=0).stations[1].T_world_scan
    el_top, step, nrows, az0, daz, ncols = scanner.core_grid()
    el = el_top - step * np.arange(nrows)
    az = az0 + daz * np.arange(ncols)
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    d = np.stack([ce * np.cos(az)[None, :], ce * np.sin(az)[None, :], np.broadcast_to(se, (nrows, ncols))], -1)
    d = d.reshape(-1, 3) @ T[:3, :3].T
    o3d = import_open3d()
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(
        o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.triangles.astype(np.uint32))
    )
    rays = o3d.core.Tensor(np.hstack([np.broadcast_to(T[:3, 3], d.shape), d]).astype(np.float32))
    rs.cast_rays(rays)
    t, _ = best_of(lambda: rs.cast_rays(rays), 3)
    return d.shape[0] / t
