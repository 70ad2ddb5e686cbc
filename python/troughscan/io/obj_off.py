"""Wavefront OBJ and Geomview OFF meshes, read line by line so every error names its line.

OBJ: ``v x y z [w | r g b]`` vertices, ``f`` faces of 3 or more vertex references (``i``, ``i/t``,
``i//n``, ``i/t/n``), 1-based, negative = relative to the vertices read so far; index 0 and indices
past the vertex count are errors (a reader that subtracts 1 and indexes would wrap 0 to the last
vertex). Other statements (``vt``, ``vn``, ``g``, ``o``, ``s``, ``usemtl``, ``l``, ``p``, …) are
ignored. OFF: an ``[C|N|ST]OFF`` header, ``nv nf ne``, ``nv`` vertex lines, ``nf`` face lines
``k i1 … ik [colour]`` with 0-based indices. ``#`` starts a comment in both.

Faces are grouped by vertex count into ``triangle``, ``quad`` and ``polygon`` blocks (the cell
types :mod:`troughscan.io.fe` triangulates); coordinates are returned as written (the file's unit).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from ._common import check_readable

__all__ = ["read_obj", "read_off"]


def read_obj(path) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Read an OBJ mesh.

    Returns
    -------
    points : (N, 3) float64
        Vertex coordinates as written.
    cells : list of (cell type, (M, k) int64)
        Faces as 0-based vertex indices, grouped by vertex count.

    Raises
    ------
    FileFormatError
        ``line N: …`` for a malformed vertex or face, index 0 or an index outside the vertices;
        binary content; no vertices or no faces.
    """
    path = check_readable(path)
    vertices: list[tuple[float, float, float]] = []
    faces: list[list[int]] = []
    face_lines: list[int] = []
    for no, toks in _lines(path):
        key = toks[0]
        if key == "v":
            vertices.append(_coordinates(path, no, toks[1:], "vertex"))
        elif key == "f":
            if len(toks) < 4:
                raise FileFormatError(path, f"line {no}: a face needs at least 3 vertices, got {len(toks) - 1}")
            faces.append([_obj_index(path, no, t, len(vertices)) for t in toks[1:]])
            face_lines.append(no)
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if points.shape[0] == 0:
        raise FileFormatError(path, "no vertices ('v' lines)")
    # A positive index may refer to a vertex defined further down; only the whole file's count decides.
    for f, no in zip(faces, face_lines):
        if max(f) >= points.shape[0]:
            raise FileFormatError(
                path, f"line {no}: face refers to vertex {max(f) + 1}, the file has {points.shape[0]} (1-based)"
            )
    return points, _cell_blocks(path, faces)


def read_off(path) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Read an OFF mesh; returns ``(points, cells)`` as :func:`read_obj` (indices 0-based in the file).

    Raises
    ------
    FileFormatError
        ``line N: …`` for a bad header or counts, a malformed vertex or face line, an index outside
        ``[0, nv)``; fewer vertex or face lines than the header announces (a file cut short).
    """
    path = check_readable(path)
    body = list(_lines(path))
    lines = iter(body)
    no, toks = next(lines, (1, []))
    if not toks or not toks[0].upper().endswith("OFF"):
        raise FileFormatError(path, f"line {no}: not an OFF file (expected an OFF header)")
    counts = toks[1:]
    if not counts:
        no, counts = next(lines, (no, []))
    if len(counts) < 2 or not all(t.isdigit() for t in counts[:3]):
        raise FileFormatError(path, f"line {no}: expected the counts 'vertices faces edges', got {' '.join(counts)!r}")
    nv, nf = int(counts[0]), int(counts[1])
    left = len(body) - (1 if toks[1:] else 2)
    if nv + nf > left:
        raise FileFormatError(path, f"the header announces {nv} vertices and {nf} faces but {left} lines follow")
    points = np.empty((nv, 3), dtype=np.float64)
    for i in range(nv):
        no, toks = next(lines, (None, None))
        if toks is None:
            raise FileFormatError(path, f"the header announces {nv} vertices but the file ends after {i}")
        points[i] = _coordinates(path, no, toks, "vertex")
    faces: list[list[int]] = []
    for i in range(nf):
        no, toks = next(lines, (None, None))
        if toks is None:
            raise FileFormatError(path, f"the header announces {nf} faces but the file ends after {i}")
        if not toks[0].isdigit() or int(toks[0]) < 3:
            raise FileFormatError(path, f"line {no}: expected a vertex count ≥ 3 to start the face, got {toks[0]!r}")
        k = int(toks[0])
        if len(toks) < k + 1:
            raise FileFormatError(path, f"line {no}: face announces {k} vertices but lists {len(toks) - 1}")
        idx = []
        for t in toks[1 : k + 1]:
            if not t.isdigit() or int(t) >= nv:
                raise FileFormatError(path, f"line {no}: vertex index {t!r} outside [0, {nv - 1}]")
            idx.append(int(t))
        faces.append(idx)
    if nv == 0:
        raise FileFormatError(path, "no vertices")
    return points, _cell_blocks(path, faces)


def _lines(path: Path):
    """``(line number, tokens)`` of every non-empty line, comments removed."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(path, "not a text mesh (binary content)") from None
    for no, line in enumerate(text.splitlines(), start=1):
        toks = line.split("#", 1)[0].split()
        if toks:
            yield no, toks


def _coordinates(path, no: int, toks: list, what: str) -> tuple[float, float, float]:
    if len(toks) < 3:
        raise FileFormatError(path, f"line {no}: a {what} needs x y z, got {' '.join(toks)!r}")
    try:
        xyz = (float(toks[0]), float(toks[1]), float(toks[2]))
    except ValueError:
        raise FileFormatError(path, f"line {no}: {what} coordinates are not numbers: {' '.join(toks[:3])!r}") from None
    if not all(np.isfinite(xyz)):
        raise FileFormatError(path, f"line {no}: {what} coordinates are not finite: {' '.join(toks[:3])!r}")
    return xyz


def _obj_index(path, no: int, token: str, seen: int) -> int:
    """0-based vertex index of an OBJ face reference ``i[/t[/n]]`` (``seen`` vertices read so far)."""
    head = token.split("/", 1)[0]
    try:
        i = int(head)
    except ValueError:
        raise FileFormatError(path, f"line {no}: face vertex {token!r} is not an index") from None
    if i == 0:
        raise FileFormatError(path, f"line {no}: face vertex index 0 (OBJ indices start at 1)")
    if i < 0:
        if -i > seen:
            raise FileFormatError(path, f"line {no}: relative index {i} points before the first vertex ({seen} so far)")
        return seen + i
    return i - 1


def _cell_blocks(path, faces: list[list[int]]) -> list[tuple[str, np.ndarray]]:
    if not faces:
        raise FileFormatError(path, "no faces")
    by_size: dict[int, list[list[int]]] = {}
    for f in faces:
        by_size.setdefault(len(f), []).append(f)
    names = {3: "triangle", 4: "quad"}
    return [(names.get(k, "polygon"), np.asarray(v, dtype=np.int64)) for k, v in sorted(by_size.items())]
