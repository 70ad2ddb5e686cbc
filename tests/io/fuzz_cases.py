"""Byte-level fuzzing of every troughscan reader: valid small seed files, their readers, and the
corruptions applied to them. Shared by ``tests/io/test_fuzz_readers.py`` (a fixed example budget in
the suite) and ``benchmarks/fuzz_readers.py`` (long runs, one subprocess per batch).

The contract checked: a reader given any bytes returns, or raises a
:class:`~troughscan.errors.TroughscanError` (warnings allowed) — never another exception, never an
abort. No ``OSError`` is expected from file *content* (the seed files are readable regular files);
one would count as a failure.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Corruption kinds (see :func:`corrupt`).
KINDS = ("truncate", "bitflip", "insert", "delete", "overwrite", "text_number", "binary_number")

#: Replacements for a number in a header (text): empty, signs, huge, non-finite, off by one.
TEXT_NUMBERS = (b"", b"0", b"-1", b"1", b"2", b"999999999999", b"18446744073709551617", b"1e308", b"nan", b"-0", b"x")
#: Values written over 4 or 8 bytes of a binary header.
BINARY_NUMBERS = (0, 1, 2**31 - 1, 2**31, 2**32 - 1, 2**63 - 1, 2**64 - 1)


@dataclass(frozen=True)
class Target:
    """A seed file and the reader under test."""

    name: str
    filename: str
    read: Callable


def corrupt(data: bytes, kind: str, pos: int, value: int, length: int) -> bytes:
    """``data`` corrupted once.

    Parameters
    ----------
    kind : one of :data:`KINDS`
        ``truncate`` at ``pos``; ``bitflip`` bit ``value % 8`` of byte ``pos``; ``insert`` ``length``
        bytes ``value`` at ``pos``; ``delete`` ``length`` bytes at ``pos``; ``overwrite`` ``length``
        bytes at ``pos`` with ``value``; ``text_number``: the ``value``-th decimal number of the
        first 4 KiB replaced by :data:`TEXT_NUMBERS` ``[length]``; ``binary_number``: 4 or 8 bytes
        (``length`` odd/even) at ``pos`` within the first 512 bytes set to :data:`BINARY_NUMBERS`
        ``[value]`` (little-endian).
    pos, value, length : int
        Any non-negative integers (reduced to the data's size).
    """
    n = len(data)
    p = pos % (n + 1)
    if kind == "truncate":
        return data[:p]
    if kind == "bitflip":
        if n == 0:
            return data
        b = bytearray(data)
        b[pos % n] ^= 1 << (value % 8)
        return bytes(b)
    if kind == "insert":
        return data[:p] + bytes([value % 256]) * (1 + length % 64) + data[p:]
    if kind == "delete":
        return data[:p] + data[p + 1 + length % 64 :]
    if kind == "overwrite":
        k = 1 + length % 16
        return data[:p] + bytes([value % 256]) * k + data[p + k :]
    if kind == "text_number":
        hits = list(re.finditer(rb"-?\d+(\.\d+)?", data[:4096]))
        if not hits:
            return data
        m = hits[value % len(hits)]
        return data[: m.start()] + TEXT_NUMBERS[length % len(TEXT_NUMBERS)] + data[m.end() :]
    if kind == "binary_number":
        width = 8 if length % 2 == 0 else 4
        if n < width:
            return data
        q = pos % (min(n, 512) - width + 1)
        v = BINARY_NUMBERS[value % len(BINARY_NUMBERS)] % (2 ** (8 * width))
        return data[:q] + v.to_bytes(width, "little") + data[q + width :]
    raise ValueError(f"unknown corruption kind {kind!r}")


def _scan(n: int, seed: int, name: str):
    from troughscan import Scan
    from troughscan.geometry.transforms import make, rotation_about_axis

    rng = np.random.default_rng(seed)
    return Scan(
        points=rng.normal(size=(n, 3)) * [5.0, 5.0, 1.5] + [6.0, 0.0, 0.0],
        T_world_scan=make(rotation_about_axis([0.1, -0.2, 1.0], 0.83), [1.5, -2.0, 3.6]),
        row=rng.integers(0, 40, n).astype(np.int32),
        col=rng.integers(0, 80, n).astype(np.int32),
        intensity=rng.random(n).astype(np.float32),
        color=rng.integers(0, 256, (n, 3)).astype(np.uint8),
        name=name,
        grid_shape=(40, 80),
        extra={"part": rng.integers(0, 5, n).astype(np.uint8)},
    )


def _mesh():
    from troughscan import Part, TriangleMesh

    g = np.stack(np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 3)), -1).reshape(-1, 2)
    v = np.column_stack([g, 0.1 * g[:, 0] ** 2])
    tris = []
    for j in range(2):
        for i in range(3):
            a = j * 4 + i
            tris += [(a, a + 1, a + 5), (a, a + 5, a + 4)]
    parts = np.array([Part.REAR, Part.RIB] * 6, np.uint8)
    return TriangleMesh(v, np.array(tris), parts)


def build_corpus(folder) -> list[Target]:
    """Write the seed files into ``folder`` and return the targets reading them."""
    from troughscan.io import read_displacement_csv, read_mesh, read_scans, write_mesh, write_scans
    from troughscan.io.abaqus import write_inp
    from troughscan.io.campaign_files import load_campaign
    from troughscan.io.displacements import Displacement, write_displacement_csv
    from troughscan.io.inspection_files import read_transform_json
    from troughscan.io.registration_files import read_registration_json

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    s, s2 = _scan(40, 1, "station 1"), _scan(30, 2, "station 2")
    mesh = _mesh()
    write_scans(d / "scan.xyz", s)
    write_scans(d / "scan.csv", s)
    (d / "foreign.txt").write_text("//X,Y,Z,R,G,B\n1.5,2,3,1,2,3\n4,5,6,7,8,9\n7.25,8,9,10,11,12\n")
    write_scans(d / "scans.pts", [s, s2])
    write_scans(d / "scan.ply", s)
    write_scans(d / "scan_ascii.ply", s, binary=False)
    write_scans(d / "scan.las", s)
    write_scans(d / "scan.laz", s)
    write_scans(d / "scan.e57", s)
    write_scans(d / "scans.e57", [s, s2])
    write_mesh(d / "mesh.ply", mesh)
    write_mesh(d / "mesh.stl", mesh)
    facets = "".join(
        "facet normal 0 0 1\n outer loop\n"
        + "".join(f"  vertex {x!r} {y!r} {z!r}\n" for x, y, z in mesh.vertices[t].tolist())
        + " endloop\nendfacet\n"
        for t in mesh.triangles[:4]
    )
    (d / "mesh_ascii.stl").write_text(f"solid m\n{facets}endsolid m\n")
    write_mesh(d / "mesh.obj", mesh)
    write_mesh(d / "mesh.off", mesh)
    write_mesh(d / "mesh.vtu", mesh)
    write_inp(d / "mesh.inp", mesh)
    n = mesh.vertices.shape[0]
    write_displacement_csv(d / "u.csv", Displacement(np.arange(1, n + 1), np.full((n, 3), 1e-3)))
    write_scans(d / "campaign_scan.ply", s)
    (d / "campaign.json").write_text(
        json.dumps(
            {
                "scans": [
                    {"file": "campaign_scan.ply", "T_world_scan_approx": s.T_world_scan.tolist()},
                    {"file": "scans.e57", "scan_index": 1, "T_world_scan_approx": np.eye(4).tolist()},
                ],
                "collector": {"focal_length": 1.71},
            },
            indent=1,
        )
    )
    reg = {
        "reference_scan": 1,
        "scans": [
            {"file": f"s{k}.ply", "T_world_scan": np.eye(4).tolist(), "converged": True, "overlap_points": 100 + k}
            | {"residual_mean_mm": -0.05, "residual_sigma_mm": 3.1, "outlier_fraction": 0.01}
            for k in range(2)
        ],
        "uncertainty_mm": 3.1,
    }
    (d / "registration.json").write_text(json.dumps(reg, indent=1))
    (d / "init.json").write_text(json.dumps({"T_reference_cloud": s.T_world_scan.tolist()}))

    def scans(p):
        return read_scans(p)

    def mesh_of(p):
        return read_mesh(p)

    def deformed(p):  # the mesh is the seed; the corrupted file is the displacement table
        return read_mesh(d / "mesh.inp", displacement=p)

    targets = [
        Target("xyz", "scan.xyz", scans),
        Target("csv", "scan.csv", scans),
        Target("txt", "foreign.txt", scans),
        Target("pts", "scans.pts", scans),
        Target("ply", "scan.ply", scans),
        Target("ply_ascii", "scan_ascii.ply", scans),
        Target("las", "scan.las", scans),
        Target("laz", "scan.laz", scans),
        Target("e57", "scan.e57", scans),
        Target("e57_multi", "scans.e57", scans),
        Target("mesh_ply", "mesh.ply", mesh_of),
        Target("stl", "mesh.stl", mesh_of),
        Target("stl_ascii", "mesh_ascii.stl", mesh_of),
        Target("obj", "mesh.obj", mesh_of),
        Target("off", "mesh.off", mesh_of),
        Target("vtu", "mesh.vtu", mesh_of),
        Target("inp", "mesh.inp", mesh_of),
        Target("displacement_csv", "u.csv", read_displacement_csv),
        Target("displacement_applied", "u.csv", deformed),
        Target("campaign_json", "campaign.json", load_campaign),
        Target("registration_json", "registration.json", read_registration_json),
        Target("transform_json", "init.json", read_transform_json),
    ]
    for t in targets:  # every seed is valid: the readers accept it as written
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t.read(d / t.filename)
    return targets


def run_case(target: Target, seed_bytes: bytes, folder, kind: str, pos: int, value: int, length: int) -> str:
    """Read one corrupted copy of ``target``'s seed (written beside the seed under the same
    extension, so references in it still resolve); returns ``"ok"`` or the TroughscanError's class
    name. Any other exception propagates: that is a failure."""
    from troughscan.errors import TroughscanError

    data = corrupt(seed_bytes, kind, pos, value, length)
    path = Path(folder) / f"fuzz_{target.name}{Path(target.filename).suffix}"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            target.read(path)
        except TroughscanError as exc:
            return type(exc).__name__
    return "ok"
