"""A small reader for the mesh part of Abaqus input (``.inp``) files.

meshio reads ``.inp`` too, but drops the node labels (needed to apply an Abaqus displacement
report, which is keyed by node label), keeps only the last ``*NODE`` block and stops at the first
element type it does not know. This reader keeps what the reference-mesh path needs:

- ``*NODE`` (any number of blocks; 2-D nodes get z = 0), ``*ELEMENT, TYPE=…, ELSET=…`` (continuation
  lines), ``*ELSET`` (lists, ``GENERATE``, nested set names), ``*INCLUDE, INPUT=…``;
- ``*PART`` … ``*END PART`` with ``*INSTANCE`` (translation line and rotation line applied) in
  ``*ASSEMBLY``; without instances, parts and top-level definitions are used as they are;
- element types are classified by their Abaqus name: surface elements (``S3*``, ``S4*``, ``S8R*``,
  ``S9R5``, ``STRI3``, ``STRI65``, ``M3D*``, ``R3D*``, ``SFM3D*``, ``CPS*``/``CPE*``/``CAX*``),
  solids (``C3D4/5/6/8/10/15/20*``, continuum shells ``SC6R``/``SC8R``), line elements (beams,
  trusses, pipes) and "other" (springs, connectors, masses, …, ignored).

Everything else (materials, steps, loads) is skipped. Coordinates are returned as written (the
file's unit; Abaqus has none).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ..geometry.transforms import rotation_about_axis

#: (regex on the Abaqus element type, VTK/meshio cell type, nodes per element or None)
_TYPES = [
    (r"^C3D4", "tetra", 4),
    (r"^C3D10", "tetra10", 10),
    (r"^(C3D8|SC8)", "hexahedron", 8),
    (r"^C3D20", "hexahedron20", 20),
    (r"^(C3D6|SC6)", "wedge", 6),
    (r"^C3D15", "wedge15", 15),
    (r"^C3D5", "pyramid", 5),
    (r"^(STRI65|M3D6|CPS6|CPE6|CAX6|DS6|SFM3D6)", "triangle6", 6),
    (r"^(S3|STRI3|M3D3|R3D3|SFM3D3|CPS3|CPE3|CAX3|DS3)", "triangle", 3),
    (r"^(S8|M3D8|CPS8|CPE8|CAX8|DS8|SFM3D8)", "quad8", 8),
    (r"^(S9|M3D9)", "quad9", 9),
    (r"^(S4|M3D4|R3D4|SFM3D4|CPS4|CPE4|CAX4|DS4)", "quad", 4),
    (r"^(B2[123]|B3[123]|PIPE|T2D2|T3D2|FRAME3D|ELBOW)", "line", None),
]


def element_topology(etype: str) -> tuple[str, int | None]:
    """(VTK/meshio cell type or ``"other"``, nodes per element or None) of an Abaqus element type."""
    t = etype.strip().upper()
    for pattern, cell, nn in _TYPES:
        if re.match(pattern, t):
            return cell, nn
    return "other", None


@dataclass
class InpMesh:
    """Nodes and elements of an Abaqus model, flattened over instances.

    Attributes
    ----------
    node_labels : (N,) int64
        Abaqus node label of each node (unique within its instance).
    node_instance : (N,) object
        Instance name of each node (``""`` for a flat model).
    nodes : (N, 3) float64
        Coordinates in the file's unit (instance placement applied).
    blocks : list of (abaqus_type, cell_type, (M, k) int64 node indices, (M,) element labels, instance)
    elsets : dict
        Set name (upper case) → set of ``(instance, element label)``.
    """

    node_labels: np.ndarray
    node_instance: np.ndarray
    nodes: np.ndarray
    blocks: list = field(default_factory=list)
    elsets: dict = field(default_factory=dict)


@dataclass
class _Container:
    nodes: dict = field(default_factory=dict)  # label -> (x, y, z)
    elements: list = field(default_factory=list)  # (type, [(label, [node labels])])
    elsets: dict = field(default_factory=dict)  # name -> set of element labels


def _params(line: str) -> tuple[str, dict]:
    parts = [p.strip() for p in line.lstrip("*").split(",")]
    keyword = parts[0].upper().replace(" ", "")
    params = {}
    for p in parts[1:]:
        if not p:
            continue
        k, _, v = p.partition("=")
        params[k.strip().upper()] = v.strip()
    return keyword, params


def _lines(path: Path, depth: int = 0):
    if depth > 10:
        raise FileFormatError(path, "*INCLUDE nested more than 10 deep")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise FileFormatError(path, "not an Abaqus input file (binary content)") from None
    except OSError as exc:
        raise FileFormatError(path, f"cannot read ({exc.strerror})") from None
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*") and _params(line)[0] == "INCLUDE":
            inc = _params(line)[1].get("INPUT", "").strip('"')
            if not inc:
                raise FileFormatError(path, f"line {no}: *INCLUDE without INPUT=")
            inc_path = Path(inc) if Path(inc).is_absolute() else path.parent / inc
            if not inc_path.exists():
                raise FileFormatError(path, f"line {no}: included file {inc!r} does not exist")
            yield from _lines(inc_path, depth + 1)
            continue
        yield path, no, line


def read_inp(path) -> InpMesh:
    """Read nodes, elements and element sets of an Abaqus ``.inp`` file.

    Raises
    ------
    FileFormatError
        No ``*NODE`` data, a malformed data line (naming file and line), an element referring to
        an undefined node, an instance of an undefined part.
    """
    path = Path(path)
    reader = _InpReader()
    saw_keyword = False
    for src, no, line in _lines(path):
        if line.startswith("*"):
            saw_keyword = True
            reader.keyword(src, no, line)
            continue
        if reader.mode is None:
            continue
        try:
            reader.data(line)
        except ValueError as exc:
            raise FileFormatError(src, f"line {no}: malformed data line {line[:80]!r} ({exc})") from None
    if not saw_keyword:
        raise FileFormatError(path, "not an Abaqus input file (no *KEYWORD lines)")
    return reader.mesh(path)


#: Largest node or element label read (Abaqus labels are positive 32-bit integers).
MAX_LABEL = 2**31 - 1
#: Most labels one ``*ELSET, GENERATE`` line may list (a corrupt bound would loop for hours).
MAX_GENERATED = 10**7


def _label(text: str) -> int:
    """A node or element label: an integer in ``[1, MAX_LABEL]``, else ValueError."""
    v = int(text)
    if not 1 <= v <= MAX_LABEL:
        raise ValueError(f"label {text!r} outside [1, {MAX_LABEL}]")
    return v


class _InpReader:
    """The state of reading an ``.inp`` file line by line: parts, instances, the container and the
    kind of data lines the last keyword opened (``mode``)."""

    def __init__(self):
        self.top = _Container()
        self.parts: dict[str, _Container] = {}
        self.instances: list[tuple[str, str, list]] = []  # (instance, part, placement lines)
        self.inst_elsets: dict[str, set] = {}  # assembly-level sets naming an instance: name -> {(instance, label)}
        self.cur = self.top
        self.mode = None
        self.ctx: dict = {}

    def keyword(self, src, no: int, line: str) -> None:
        """A ``*KEYWORD`` line: switch container or open a block of data lines."""
        keyword, params = _params(line)
        cur = self.cur
        self.mode = None
        if keyword == "PART":
            name = params.get("NAME", "").upper()
            self.cur = self.parts.setdefault(name, _Container())
        elif keyword in ("ENDPART", "ENDINSTANCE", "ENDASSEMBLY"):
            self.cur = self.top
        elif keyword == "ASSEMBLY":
            self.cur = self.top
        elif keyword == "INSTANCE":
            inst = params.get("NAME", "")
            part = params.get("PART", "").upper()
            self.instances.append((inst, part, []))
            self.mode = "instance"
        elif keyword == "NODE" and "INPUT" not in params:
            self.mode = "node"
        elif keyword == "ELEMENT":
            etype = params.get("TYPE", "")
            if not etype:
                raise FileFormatError(src, f"line {no}: *ELEMENT without TYPE=")
            cell, nn = element_topology(etype)
            block: list = []
            cur.elements.append((etype.upper(), block))
            elset = params.get("ELSET", "").upper()
            self.ctx = {"block": block, "nn": nn, "pending": [], "elset": elset}
            if elset:
                cur.elsets.setdefault(elset, set())
            self.mode = "element"
        elif keyword == "ELSET" and "ELSET" in params:
            name = params["ELSET"].upper()
            if "INSTANCE" in params:  # assembly-level set of one instance's elements
                inst = params["INSTANCE"]
                target = self.inst_elsets.setdefault(name, set())
                self.ctx = {
                    "add": (lambda v, t=target, i=inst: t.add((i, v))),
                    "generate": "GENERATE" in params,
                    "sets": {},
                    "set": set(),
                }
            else:
                target = cur.elsets.setdefault(name, set())
                self.ctx = {"add": target.add, "generate": "GENERATE" in params, "sets": cur.elsets, "set": target}
            self.mode = "elset"

    def data(self, line: str) -> None:
        """A data line of the open block; raises ValueError when malformed."""
        cur, ctx = self.cur, self.ctx
        toks = [t.strip() for t in line.split(",")]
        if self.mode == "node":
            vals = [t for t in toks if t]
            if len(vals) < 3:
                raise ValueError("a node needs a label and at least 2 coordinates")
            xyz = [float(v) for v in vals[1:4]] + [0.0] * (4 - len(vals[:4]))
            cur.nodes[_label(vals[0])] = xyz[:3]
        elif self.mode == "element":
            pending = ctx["pending"]
            pending += [_label(t) for t in toks if t]
            nn = ctx["nn"]
            complete = (len(pending) >= nn + 1) if nn else not line.endswith(",")
            if complete:
                label, conn = pending[0], pending[1:]
                if nn and len(conn) != nn:
                    raise ValueError(f"element {label} has {len(conn)} nodes, type needs {nn}")
                ctx["block"].append((label, conn))
                if ctx["elset"]:
                    cur.elsets[ctx["elset"]].add(label)
                ctx["pending"] = []
        elif self.mode == "elset":
            vals = [t for t in toks if t]
            if ctx["generate"]:
                a, b, *c = (_label(v) for v in vals)
                members = range(a, b + 1, c[0] if c else 1)
                if len(members) > MAX_GENERATED:
                    raise ValueError(f"GENERATE {a}, {b} lists {len(members)} labels, more than {MAX_GENERATED}")
                for v in members:
                    ctx["add"](v)
            else:
                for v in vals:
                    if re.fullmatch(r"-?\d+", v):
                        ctx["add"](_label(v))
                    else:  # a set of sets
                        for m in ctx["sets"].get(v.upper(), set()):
                            ctx["add"](m)
        elif self.mode == "instance":
            self.instances[-1][2].append([float(t) for t in toks if t])

    def mesh(self, path) -> InpMesh:
        """The whole model: every instance placed (or every part, without an assembly), flattened."""
        pieces = []  # (instance name, container, placement)
        if self.instances:
            for inst, part, placement in self.instances:
                if part not in self.parts:
                    raise FileFormatError(path, f"instance {inst!r} refers to undefined part {part!r}")
                pieces.append((inst, self.parts[part], placement))
            if self.top.nodes or self.top.elements:
                pieces.append(("", self.top, []))
        else:
            pieces = [(name, c, []) for name, c in self.parts.items()] + [("", self.top, [])]
        mesh = _flatten(path, pieces)
        for name, members in self.inst_elsets.items():
            mesh.elsets.setdefault(name, set()).update(members)
        return mesh


def _placement(coords: np.ndarray, placement: list) -> np.ndarray:
    """Abaqus *INSTANCE data: a translation line, then a rotation line (axis a→b, angle in degrees)."""
    out = coords.copy()
    if placement:
        t = placement[0]
        out = out + np.asarray((t + [0.0, 0.0, 0.0])[:3])
    if len(placement) > 1 and len(placement[1]) >= 7:
        a = np.asarray(placement[1][0:3])
        b = np.asarray(placement[1][3:6])
        ang = np.radians(placement[1][6])
        R = rotation_about_axis(b - a, ang)
        out = (out - a) @ R.T + a
    return out


def _flatten(path, pieces) -> InpMesh:
    labels, insts, coords, blocks, elsets = [], [], [], [], {}
    offset = 0
    for inst, c, placement in pieces:
        if not c.nodes and not c.elements:
            continue
        lab = np.fromiter(c.nodes.keys(), dtype=np.int64, count=len(c.nodes))
        xyz = np.asarray(list(c.nodes.values()), dtype=np.float64).reshape(-1, 3)
        xyz = _placement(xyz, placement)
        index = {int(k): offset + i for i, k in enumerate(lab.tolist())}
        for etype, elems in c.elements:
            if not elems:
                continue
            cell, _ = element_topology(etype)
            try:
                conn = [[index[n] for n in nodes] for _, nodes in elems]
            except KeyError as exc:
                raise FileFormatError(path, f"an element of type {etype} uses undefined node {exc.args[0]}") from None
            width = max(len(x) for x in conn)
            if any(len(x) != width for x in conn):  # variable-size "other" elements: keep no connectivity
                arr = np.zeros((len(conn), 0), np.int64)
            else:
                arr = np.asarray(conn, dtype=np.int64)
            blocks.append((etype, cell, arr, np.asarray([e for e, _ in elems], np.int64), inst))
        for name, members in c.elsets.items():
            elsets.setdefault(name, set()).update((inst, m) for m in members)
        labels.append(lab)
        insts.append(np.full(lab.shape[0], inst, dtype=object))
        coords.append(xyz)
        offset += lab.shape[0]
    if not labels:
        raise FileFormatError(path, "no *NODE data")
    return InpMesh(np.concatenate(labels), np.concatenate(insts), np.concatenate(coords), blocks, elsets)


def write_inp(path, mesh, *, inputs=()) -> None:
    """Write a :class:`~troughscan.geometry.mesh.TriangleMesh` as an Abaqus input file, atomically.

    ``*NODE`` labels 1…N (node k is vertex k − 1), coordinates in metres written with ``repr`` (a
    read back is bit-exact); one ``*ELEMENT, TYPE=S3`` block, element labels 1…M in triangle order;
    one ``*ELSET`` per part label named after its :class:`~troughscan.geometry.parts.Part`
    (``REAR``, ``RIB``, …), which :func:`~troughscan.io.fe.read_fe` labels back.
    """
    from .._validate import index_array, points_array
    from ..geometry.parts import Part
    from ._atomic import atomic_path

    verts = points_array(mesh.vertices, "mesh.vertices")
    tris = index_array(mesh.triangles, "mesh.triangles", columns=3)
    if tris.size and (tris.min() < 0 or tris.max() >= verts.shape[0]):
        raise InputError("mesh.triangles", f"vertex indices outside [0, {verts.shape[0] - 1}]")
    parts = np.asarray(mesh.parts)
    lines = ["*HEADING", "troughscan reference mesh: metres", "*NODE"]
    lines += [f"{k + 1}, {x!r}, {y!r}, {z!r}" for k, (x, y, z) in enumerate(verts.tolist())]
    lines.append("*ELEMENT, TYPE=S3, ELSET=SURFACE")
    lines += [f"{e + 1}, {a + 1}, {b + 1}, {c + 1}" for e, (a, b, c) in enumerate(tris.tolist())]
    for label in np.unique(parts):
        try:
            name = Part(int(label)).name
        except ValueError:
            name = f"PART{int(label)}"
        members = (np.flatnonzero(parts == label) + 1).tolist()
        lines.append(f"*ELSET, ELSET={name}")
        lines += [", ".join(map(str, members[i : i + 16])) for i in range(0, len(members), 16)]
    with atomic_path(path, inputs=inputs) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n", encoding="utf-8")
