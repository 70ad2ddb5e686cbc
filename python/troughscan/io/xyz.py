"""Text point clouds: XYZ / TXT / CSV / ASC (one point per line) and Leica PTS.

XYZ-like files: columns separated by whitespace, commas or semicolons; ``#`` and ``//`` lines are
comments. Column names come from troughscan's own header (``# columns: x y z …``), a CloudCompare
style header line (``//X,Y,Z,R,G,B``) or a first line of names; without names, the column count
decides: 3 = x y z, 4 = + intensity, 6 = + r g b, 7 = + intensity r g b. troughscan writes every
float with ``repr`` (shortest string that parses back to the same float64), so a write → read round
trip is bit-exact, and puts the pose, name and grid shape in ``# key: value`` header lines.

PTS (Leica): blocks of ``count`` then ``count`` lines ``x y z [intensity [r g b]]``, intensity an
integer −2048..2047 mapped to 0..1 (quantised to 1/4095). Each block is one scan; PTS has no pose,
so :func:`write_pts` writes world-frame coordinates.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from ._atomic import atomic_path
from ._common import (
    check_readable,
    checked_scan,
    frame_points,
    is_number,
    make_scan,
    normalise_color,
    normalise_intensity,
    point_properties,
    pose_from_text,
    pose_to_text,
    safe_name,
    standard_columns,
)

_ALIASES = {
    "x": "x",
    "y": "y",
    "z": "z",
    "//x": "x",
    "intensity": "intensity",
    "i": "intensity",
    "scalar_intensity": "intensity",
    "reflectance": "intensity",
    "r": "red",
    "red": "red",
    "g": "green",
    "green": "green",
    "b": "blue",
    "blue": "blue",
    "row": "row",
    "col": "col",
    "column": "col",
}


def _sniff_delimiter(line: str):
    if "," in line:
        return ","
    if ";" in line:
        return ";"
    return None


def xyz_read_bytes(path) -> int:
    """Bytes of memory :func:`read_xyz` needs, from the file size and the first lines' length."""
    path = check_readable(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    lines = [ln for ln in head.splitlines() if ln.strip() and not ln.lstrip().startswith((b"#", b"//"))]
    if not lines:
        return 0
    avg = sum(len(ln) + 1 for ln in lines) / len(lines)
    ncol = max(3, len(lines[-1].replace(b",", b" ").replace(b";", b" ").split()))
    n = size / avg
    return int(n * (ncol * 8 * 2 + 24))


def read_xyz(path):
    """Read an XYZ/TXT/CSV/ASC text cloud as one :class:`~troughscan.scan.Scan` (points in m as written)."""
    path = check_readable(path)
    meta, names, header_lines, first_data = _read_header(path)
    if "columns" in meta:
        names = meta["columns"].split()
    data = _load_table(path, names, header_lines, first_data)
    names = _column_names(path, names, data.shape[1])
    return _scan_from_table(path, data, names, meta)


def _read_header(path):
    """``(meta, names, header_lines, first_data)``: the ``# key: value`` header, the column names of
    a ``//`` or text header line (or None), how many lines precede the data, the first data line."""
    meta: dict[str, str] = {}
    names = None
    header_lines = 0
    first_data = None
    try:
        with open(path, encoding="utf-8", errors="strict") as f:
            for line in f:
                s = line.strip()
                if not s:
                    header_lines += 1
                    continue
                if s.startswith("#") or s.startswith("//"):
                    header_lines += 1
                    body = s.lstrip("#").strip()
                    if s.startswith("//"):
                        names = [t.strip().lower() for t in s[2:].replace(",", " ").replace(";", " ").split()]
                    elif ":" in body:
                        k, _, v = body.partition(":")
                        meta[k.strip().lower()] = v.strip()
                    continue
                toks = s.replace(",", " ").replace(";", " ").split()
                if not all(is_number(t) for t in toks):
                    if names is None and first_data is None:
                        names = [t.lower() for t in toks]
                        header_lines += 1
                        continue
                    raise FileFormatError(path, f"line {header_lines + 1}: not numeric: {s[:80]!r}")
                first_data = s
                break
    except UnicodeDecodeError:
        raise FileFormatError(path, "not a text point cloud (binary content)") from None
    return meta, names, header_lines, first_data


def _load_table(path, names, header_lines: int, first_data) -> np.ndarray:
    """The numeric rows below the header, ``(N, ncol)`` float64."""
    delim = _sniff_delimiter(first_data) if first_data else None
    if first_data is None:
        return np.zeros((0, len(names) if names else 3))
    try:
        return np.loadtxt(path, dtype=np.float64, delimiter=delim, comments=("#", "//"), skiprows=header_lines, ndmin=2)
    except ValueError as exc:
        raise FileFormatError(path, f"malformed text cloud: {exc}") from None


def _column_names(path, names, ncol: int) -> list:
    """The column names: the header's, or the usual layouts by column count (x y z [intensity] [r g b])."""
    if names is None:
        names = {
            3: ["x", "y", "z"],
            4: ["x", "y", "z", "intensity"],
            6: ["x", "y", "z", "red", "green", "blue"],
            7: ["x", "y", "z", "intensity", "red", "green", "blue"],
        }.get(ncol)
        if names is None:
            names = ["x", "y", "z", "intensity"] + [f"col{k}" for k in range(4, ncol)] if ncol > 4 else None
        if names is None:
            raise FileFormatError(path, f"{ncol} columns per line; a point cloud needs at least x y z")
    if len(names) != ncol:
        raise FileFormatError(path, f"header names {len(names)} columns ({' '.join(names)}) but lines have {ncol}")
    return names


def _scan_from_table(path, data: np.ndarray, names: list, meta: dict):
    """Map the named columns and the header to a Scan (standard columns, extras, pose, grid)."""
    canon = [_ALIASES.get(n, n) for n in names]
    idx = {n: i for i, n in enumerate(canon)}
    for c in "xyz":
        if c not in idx:
            raise FileFormatError(path, f"no {c!r} column (columns: {' '.join(names)})")
    pts = np.ascontiguousarray(data[:, [idx["x"], idx["y"], idx["z"]]])
    source = {"path": str(path), "format": "xyz", "columns": names}
    used = {"x", "y", "z"}
    intensity = None
    dtypes = _header_dtypes(path, meta.get("dtypes", ""))
    if "intensity" in idx:
        raw = data[:, idx["intensity"]]
        if dtypes.get("intensity") == "float32":
            raw = raw.astype(np.float32)
        intensity, lim = normalise_intensity(raw)
        if lim is not None:
            source["intensity_limits"] = lim
        used.add("intensity")
    color = None
    if all(c in idx for c in ("red", "green", "blue")):
        rgb = data[:, [idx["red"], idx["green"], idx["blue"]]]
        color = normalise_color(rgb.astype(np.int64) if np.all(np.mod(rgb, 1) == 0) else rgb)
        used |= {"red", "green", "blue"}
    row = col = None
    if "row" in idx and "col" in idx:
        row = data[:, idx["row"]].astype(np.int32)
        col = data[:, idx["col"]].astype(np.int32)
        used |= {"row", "col"}
    extra = {"source": source}
    for n, i in idx.items():
        if n not in used:
            arr = data[:, i]
            dt = dtypes.get(n)
            extra[n] = arr.astype(dt) if dt else arr
    T = pose_from_text(meta["t_world_scan"], path) if "t_world_scan" in meta else np.eye(4)
    grid_shape = None
    if "grid_shape" in meta:
        try:
            r, c = (int(v) for v in meta["grid_shape"].split())
            grid_shape = (r, c)
        except ValueError:
            raise FileFormatError(path, f"bad grid_shape header {meta['grid_shape']!r}") from None
    return make_scan(
        path,
        pts,
        T_world_scan=T,
        row=row,
        col=col,
        intensity=intensity,
        color=color,
        name=meta.get("name", Path(path).stem),
        grid_shape=grid_shape,
        extra=extra,
    )


def _header_dtypes(path, text: str) -> dict:
    """The ``# dtypes: name=dtype …`` header as name → numeric numpy dtype."""
    out = {}
    for tok in text.split():
        name, sep, value = tok.partition("=")
        if not sep:
            continue
        try:
            dt = np.dtype(value)
        except (TypeError, ValueError, SyntaxError):  # numpy parses some strings as Python expressions
            raise FileFormatError(path, f"dtypes header: {tok!r} is not a numpy dtype") from None
        if dt.kind not in "biuf":
            raise FileFormatError(path, f"dtypes header: {tok!r} is not a numeric dtype")
        out[name] = dt
    return out


def _fmt_column(arr: np.ndarray) -> list[str]:
    if arr.dtype.kind == "f":
        return [repr(v) for v in arr.astype(np.float64).tolist()]  # exact for float32 too
    return [str(v) for v in arr.astype(np.int64).tolist()]


def write_xyz(path, scan, *, frame: str = "scan", delimiter: str = " ", inputs=()) -> None:
    """Write one scan as a text cloud with a troughscan header (bit-exact float64 round trip).

    Columns: ``x y z`` then ``intensity``, ``red green blue``, ``row col`` and the other per-point
    properties, whichever the scan has. ``frame`` as in :func:`~troughscan.io.ply.write_scan_ply`.
    """
    pts, T = frame_points(checked_scan(scan), frame)
    cols: dict[str, np.ndarray] = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], **standard_columns(scan)}
    for name, arr in point_properties(scan).items():
        key = safe_name(name)
        if key not in cols and _ALIASES.get(key.lower(), key) not in cols:
            cols[key] = arr
    header = [
        "# troughscan point cloud: coordinates in metres",
        f"# name: {scan.name}",
        f"# T_world_scan: {pose_to_text(T)}",
    ]
    if scan.grid_shape is not None:
        header.append(f"# grid_shape: {int(scan.grid_shape[0])} {int(scan.grid_shape[1])}")
    header.append("# dtypes: " + " ".join(f"{k}={np.asarray(v).dtype}" for k, v in cols.items()))
    header.append("# columns: " + " ".join(cols))
    with atomic_path(path, inputs=inputs) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write("\n".join(header) + "\n")
        n = pts.shape[0]
        step = 200_000
        for start in range(0, n, step):
            sl = slice(start, min(n, start + step))
            strs = [_fmt_column(np.asarray(v)[sl]) for v in cols.values()]
            f.write("\n".join(delimiter.join(t) for t in zip(*strs, strict=True)))
            f.write("\n")


# --------------------------------------------------------------------------------------------------
# PTS


def read_pts(path):
    """Read a Leica PTS file: one :class:`~troughscan.scan.Scan` per block, identity poses."""
    path = check_readable(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(path, "not a PTS file (binary content)") from None
    lines = text.splitlines()
    scans = []
    i = 0
    block = 0
    while i < len(lines):
        s = lines[i].strip()
        if not s:
            i += 1
            continue
        toks = s.split()
        if len(toks) != 1 or not toks[0].isdigit():
            raise FileFormatError(path, f"line {i + 1}: expected the point count of a PTS block, got {s[:80]!r}")
        count = int(toks[0])
        body = lines[i + 1 : i + 1 + count]
        if len(body) < count:
            raise FileFormatError(path, f"block {block} announces {count} points but the file ends after {len(body)}")
        try:
            data = np.loadtxt(io.StringIO("\n".join(body)), dtype=np.float64, ndmin=2) if count else np.zeros((0, 3))
        except ValueError as exc:
            raise FileFormatError(path, f"block {block}: malformed point line ({exc})") from None
        ncol = data.shape[1]
        if ncol not in (3, 4, 6, 7):
            raise FileFormatError(path, f"block {block}: {ncol} columns; PTS has 3, 4, 6 or 7")
        intensity = color = None
        if ncol in (4, 7):
            intensity = ((np.clip(data[:, 3], -2048, 2047) + 2048.0) / 4095.0).astype(np.float32)
        if ncol in (6, 7):
            color = normalise_color(data[:, ncol - 3 :].astype(np.int64))
        scans.append(
            make_scan(
                path,
                np.ascontiguousarray(data[:, :3]),
                intensity=intensity,
                color=color,
                name=f"{path.stem}_{block}",
                extra={"source": {"path": str(path), "format": "pts", "block": block}},
            )
        )
        i += 1 + count
        block += 1
    if not scans:
        raise FileFormatError(path, "no PTS block found")
    if len(scans) == 1:
        scans[0].name = path.stem
    return scans


def write_pts(path, scans, *, inputs=()) -> None:
    """Write scans as Leica PTS blocks (world-frame coordinates; intensity −2048..2047)."""
    scans = [checked_scan(s, f"scans[{k}]") for k, s in enumerate(scans)]
    with atomic_path(path, inputs=inputs) as tmp, open(tmp, "w", encoding="utf-8") as f:
        for scan in scans:
            pts = scan.points_world()
            cols = [_fmt_column(pts[:, k]) for k in range(3)]
            has_rgb = scan.color is not None
            if scan.intensity is not None or has_rgb:
                inten = (
                    np.asarray(scan.intensity, dtype=np.float64) if scan.intensity is not None else np.ones(len(scan))
                )
                cols.append([str(v) for v in np.rint(np.clip(inten, 0, 1) * 4095.0 - 2048.0).astype(np.int64).tolist()])
            if has_rgb:
                c = np.asarray(scan.color, dtype=np.uint8)
                cols += [_fmt_column(c[:, k]) for k in range(3)]
            f.write(f"{len(scan)}\n")
            if len(scan):
                f.write("\n".join(" ".join(t) for t in zip(*cols, strict=True)) + "\n")
