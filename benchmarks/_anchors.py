"""Shared helpers of the benchmarks: importing the anchors and timing."""

from __future__ import annotations

import time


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
