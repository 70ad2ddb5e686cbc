"""Nodal displacements of a finite-element model (:class:`~troughscan.io.fe.FEModel`), in the mesh
file's unit.

:func:`nodal_displacement` takes them from a point-data field of the mesh file (VTU), an ``(N, 3)``
array, or a CSV/report of node label + ux uy uz (:func:`read_displacement_csv`); table rows are
matched to the model's nodes by label (and part instance, when both have one).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ._common import check_readable, is_number
from .fe import FEModel

_UX = {
    "ux",
    "u1",
    "u-u1",
    "u.u1",
    "u_u1",
    "uu1",
    "u:0",
    "u_0",
    "dx",
    "disp_x",
    "dispx",
    "displacement_x",
    "displacementx",
    "displacement:0",
    "u_x",
}
_UY = {
    "uy",
    "u2",
    "u-u2",
    "u.u2",
    "u_u2",
    "uu2",
    "u:1",
    "u_1",
    "dy",
    "disp_y",
    "dispy",
    "displacement_y",
    "displacementy",
    "displacement:1",
    "u_y",
}
_UZ = {
    "uz",
    "u3",
    "u-u3",
    "u.u3",
    "u_u3",
    "uu3",
    "u:2",
    "u_2",
    "dz",
    "disp_z",
    "dispz",
    "displacement_z",
    "displacementz",
    "displacement:2",
    "u_z",
}
_ID = re.compile(r"^(node(label|id|no|number|_?id|_?label)?|label|id|nid|node_id|point_?id)$")
_SUMMARY = ("minimum", "maximum", "at", "total", "max", "min")


@dataclass
class Displacement:
    """A nodal displacement table as read from a file.

    Attributes
    ----------
    node_ids : (K,) int64
        Node labels.
    values : (K, 3) float64
        ux, uy, uz in the mesh file's unit.
    instance : (K,) object or None
        Abaqus part-instance name of each row, when the file has that column.
    """

    node_ids: np.ndarray
    values: np.ndarray
    instance: np.ndarray | None = None


def write_displacement_csv(path, displacement: Displacement, *, inputs=()) -> None:
    """Write a nodal displacement table as CSV (``Node Label, U-U1, U-U2, U-U3``, with ``Part
    Instance Name`` first when the table has instances), values with ``repr`` (a read back with
    :func:`read_displacement_csv` is bit-exact), atomically.

    Raises
    ------
    InputError
        Labels not integers, values not a finite ``(K, 3)`` array matching them, duplicate labels,
        instance names that a CSV cell cannot hold.
    """
    from .._validate import index_array, points_array
    from ._atomic import atomic_path

    ids = index_array(displacement.node_ids, "node_ids").ravel()
    values = points_array(displacement.values, "values")
    if values.shape[0] != ids.shape[0]:
        raise InputError("values", f"expected {ids.shape[0]} rows (one per node label), got {values.shape[0]}")
    inst = displacement.instance
    keys = list(zip(inst, ids.tolist())) if inst is not None else ids.tolist()
    if len(set(keys)) != len(keys):
        raise InputError("node_ids", "duplicate node labels")
    header = "Node Label, U-U1, U-U2, U-U3"
    rows = [f"{i}, {x!r}, {y!r}, {z!r}" for i, (x, y, z) in zip(ids.tolist(), values.tolist())]
    if inst is not None:
        names = [str(n) for n in inst]
        if len(names) != len(rows) or any(("," in n or '"' in n or not n.isprintable()) for n in names):
            raise InputError("instance", "one printable name per row, without commas or quotes")
        header = "Part Instance Name, " + header
        rows = [f"{n}, {r}" for n, r in zip(names, rows)]
    with atomic_path(path, inputs=inputs) as tmp:
        Path(tmp).write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")


def read_displacement_csv(path) -> Displacement:
    """Read node label + ux uy uz from a CSV or an Abaqus report.

    Columns are found by header names (``Node Label``/``node``/``id``; ``U-U1``/``U1``/``ux``/``U:0``…;
    optional ``Part Instance Name``); without a header the first four numeric columns are
    id, ux, uy, uz. Delimiters: comma, semicolon or whitespace. Abaqus report summary lines
    (``Minimum``, ``At Node``, …) after the table are skipped.

    Raises
    ------
    FileFormatError
        No data rows, columns not found, a malformed row (naming the line), duplicate labels.
    """
    path = check_readable(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(path, "not a text displacement table (binary content)") from None
    header, cols, rows, inst = None, None, [], []
    ended = False
    for no, raw in enumerate(text.splitlines(), 1):
        s = raw.strip()
        if not s or s.startswith("#") or s.startswith("**") or set(s) <= set("-= "):
            continue
        delim = "," if "," in s else (";" if ";" in s else None)
        toks = [t.strip().strip('"') for t in (s.split(delim) if delim else s.split())]
        if cols is None:
            numeric = [is_number(t) for t in toks]
            if all(numeric):
                if len(toks) < 4:
                    raise FileFormatError(path, f"line {no}: need node id, ux, uy, uz; got {len(toks)} columns")
                cols = (None, 0, 1, 2, 3)
            else:
                header = [t.lower().replace(" ", "") for t in toks]
                found = _columns(header)
                if found is not None:
                    cols = found
                continue
        if ended:
            continue
        if toks[0].lower() in _SUMMARY and rows:
            ended = True
            continue
        try:
            ic, idc, xc, yc, zc = cols
            label = float(toks[idc])
            if label != int(label):
                raise ValueError("node label is not an integer")
            rows.append((int(label), float(toks[xc]), float(toks[yc]), float(toks[zc])))
            if ic is not None:
                inst.append(toks[ic])
        except (ValueError, IndexError) as exc:
            raise FileFormatError(path, f"line {no}: malformed displacement row {s[:80]!r} ({exc})") from None
    if cols is None:
        raise FileFormatError(
            path,
            "no displacement columns found: need a header naming node label and "
            f"U1/U2/U3 (or ux/uy/uz), or numeric rows 'id ux uy uz' (header: {header})",
        )
    if not rows:
        raise FileFormatError(path, "no displacement rows")
    arr = np.asarray(rows, dtype=np.float64)
    ids = arr[:, 0].astype(np.int64)
    instance = np.asarray(inst, dtype=object) if inst else None
    keys = list(zip(instance, ids.tolist())) if instance is not None else ids.tolist()
    if len(set(keys)) != len(keys):
        raise FileFormatError(path, "duplicate node labels")
    if not np.isfinite(arr[:, 1:]).all():
        raise FileFormatError(path, "displacements contain NaN or inf")
    return Displacement(ids, arr[:, 1:].copy(), instance)


def _columns(header):
    def find(pred):
        hits = [i for i, h in enumerate(header) if pred(h)]
        return hits[0] if hits else None

    ux, uy, uz = find(lambda h: h in _UX), find(lambda h: h in _UY), find(lambda h: h in _UZ)
    idc = find(lambda h: bool(_ID.match(h)))
    if idc is None:
        idc = find(lambda h: "node" in h and "instance" not in h)
    ic = find(lambda h: "instance" in h)
    if None in (ux, uy, uz, idc):
        return None
    return ic, idc, ux, uy, uz


def nodal_displacement(model: FEModel, displacement) -> np.ndarray:
    """``(N, 3)`` displacement of every node of ``model`` (file unit) from a field name, a table file,
    a :class:`Displacement` or an ``(N, 3)`` array. Nodes that no triangle uses may be absent from a
    table (they get 0); a used node without a value, or a label not in the model, is an error."""
    path = model.path
    if isinstance(displacement, np.ndarray) or (isinstance(displacement, (list, tuple))):
        U = np.asarray(displacement, dtype=np.float64)
        if U.ndim == 2 and U.shape[1] == 2:
            U = np.column_stack([U, np.zeros(U.shape[0])])
        if U.shape != model.nodes.shape:
            raise InputError("displacement", f"expected shape {model.nodes.shape} (one row per node), got {U.shape}")
        if not np.isfinite(U).all():
            raise InputError("displacement", "contains NaN or inf")
        return U
    if isinstance(displacement, Displacement):
        return _map_table(model, displacement, path)
    if isinstance(displacement, (str, Path)):
        as_path = Path(displacement)
        if isinstance(displacement, Path) or as_path.exists() or as_path.suffix.lower() in (".csv", ".txt", ".rpt"):
            return _map_table(model, read_displacement_csv(as_path), as_path)
        if displacement in model.point_data:
            U = np.asarray(model.point_data[displacement], dtype=np.float64)
            if U.ndim == 1 or U.shape[0] != model.nodes.shape[0] or U.shape[1] not in (2, 3):
                raise FileFormatError(
                    path, f"point-data field {displacement!r} has shape {U.shape}, expected ({model.nodes.shape[0]}, 3)"
                )
            return nodal_displacement(model, U)
        raise FileFormatError(
            path,
            f"displacement {displacement!r}: no such file, and no such point-data field "
            f"(fields: {sorted(model.point_data) or 'none'})",
        )
    raise InputError(
        "displacement",
        f"expected None, a field name, a file path or an (N, 3) array, got {type(displacement).__name__}",
    )


def _map_table(model: FEModel, table: Displacement, table_path) -> np.ndarray:
    n = model.nodes.shape[0]
    if model.node_ids is not None:
        if table.instance is not None and model.node_instance is not None:
            keys = {
                (str(i).upper(), int(lab)): k
                for k, (i, lab) in enumerate(zip(model.node_instance.tolist(), model.node_ids.tolist(), strict=True))
            }
            rows = [
                keys.get((str(i).upper(), int(lab)), -1)
                for i, lab in zip(table.instance.tolist(), table.node_ids.tolist(), strict=True)
            ]
        else:
            labels = model.node_ids
            if np.unique(labels).size != labels.size:
                raise FileFormatError(
                    table_path,
                    "node labels repeat across part instances; the table needs a 'Part Instance Name' column",
                )
            lookup = {int(lab): k for k, lab in enumerate(labels.tolist())}
            rows = [lookup.get(int(lab), -1) for lab in table.node_ids.tolist()]
        index = np.asarray(rows, dtype=np.int64)
    else:
        ids = table.node_ids
        if set(ids.tolist()) <= set(range(n)) and ids.min() == 0:
            index = ids
        elif ids.min() >= 1 and ids.max() <= n:
            index = ids - 1  # 1-based labels, as FE tools number nodes
        else:
            index = np.full(ids.shape, -1)
    unknown = index < 0
    if unknown.any():
        raise FileFormatError(
            table_path,
            f"{int(unknown.sum())} node labels are not in the mesh (first: {int(table.node_ids[unknown][0])})",
        )
    U = np.zeros((n, 3))
    have = np.zeros(n, bool)
    U[index] = table.values
    have[index] = True
    used = np.unique(model.triangles)
    missing = used[~have[used]]
    if missing.size:
        lab = model.node_ids[missing[0]] if model.node_ids is not None else missing[0]
        raise FileFormatError(table_path, f"{missing.size} surface nodes have no displacement (first: node {int(lab)})")
    return U
