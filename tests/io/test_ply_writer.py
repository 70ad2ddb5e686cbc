"""The binary PLY writer packs the vertices block by block: its files are byte for byte what plyfile
writes from the whole table at once (the header plyfile makes, then the records), for any number of
points around the block size and every property type a scan carries."""

from __future__ import annotations

import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from troughscan import Scan
from troughscan.io import ply
from troughscan.io.ply import write_points_ply
from troughscan.io.scans import write_scans


def plyfile_bytes(tmp_path, points, properties, comments) -> bytes:
    """What plyfile writes for the same cloud from one structured table (the writer before blocks)."""
    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")] + [(k, v.dtype.str.lstrip("<>|=")) for k, v in properties.items()]
    data = np.empty(len(points), dtype=fields)
    data["x"], data["y"], data["z"] = points.T
    for k, v in properties.items():
        data[k] = v
    path = tmp_path / "plyfile.ply"
    PlyData([PlyElement.describe(data, "vertex")], text=False, comments=list(comments)).write(str(path))
    return path.read_bytes()


def cloud(n, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * 7.0
    properties = {
        "intensity": rng.random(n).astype(np.float32),
        "row": rng.integers(0, 1280, n).astype(np.int32),
        "col": rng.integers(0, 5120, n).astype(np.int32),
        "true_x": rng.normal(size=n),
        "part": rng.integers(0, 6, n).astype(np.uint8),
        "flags": rng.integers(0, 8, n).astype(np.uint8),
        "count": rng.integers(-3, 3, n).astype(np.int16),
    }
    return points, properties


@pytest.mark.parametrize("n", [0, 1, 6, 7, 8, 13, 40])
def test_blocked_binary_ply_is_byte_identical_to_plyfiles(tmp_path, monkeypatch, n):
    monkeypatch.setattr(ply, "_BLOCK_ROWS", 7)  # several blocks, a partial last one, exactly one, none
    points, properties = cloud(n, seed=n)
    comments = ["troughscan T_world_scan 1.0 0.0", "troughscan name st 01"]
    write_points_ply(tmp_path / "blocks.ply", points, properties, comments=comments)
    assert (tmp_path / "blocks.ply").read_bytes() == plyfile_bytes(tmp_path, points, properties, comments)


def test_a_written_scan_is_byte_identical_at_the_default_block_size(tmp_path):
    n = 2 * ply._BLOCK_ROWS + 123
    points, properties = cloud(n)
    # a scan's columns as the simulator hands them: strided truth columns, int32 grid indices
    true_point = np.random.default_rng(1).normal(size=(n, 3))
    scan = Scan(
        points=points,
        row=properties["row"],
        col=properties["col"],
        intensity=properties["intensity"],
        name="scan_03",
        grid_shape=(1280, 5120),
        extra={"true_x": true_point[:, 0], "true_y": true_point[:, 1], "part": properties["part"]},
    )
    write_scans(tmp_path / "scan.ply", scan)
    expected = {
        "intensity": scan.intensity,
        "row": scan.row,
        "col": scan.col,
        "true_x": true_point[:, 0],
        "true_y": true_point[:, 1],
        "part": properties["part"],
    }
    header = (tmp_path / "scan.ply").read_bytes().split(b"end_header\n")[0].decode()
    comments = [line[len("comment ") :] for line in header.splitlines() if line.startswith("comment ")]
    assert (tmp_path / "scan.ply").read_bytes() == plyfile_bytes(tmp_path, points, expected, comments)
