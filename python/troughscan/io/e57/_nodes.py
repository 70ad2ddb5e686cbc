"""libE57 node access shared by E57 reading and writing: the binding, typed children, opening a
file, troughscan's extension namespace."""

from __future__ import annotations

import numpy as np

from ...errors import FileFormatError
from .._common import check_readable

#: Namespace of troughscan's E57 extension elements (declared in every file troughscan writes).
NAMESPACE_PREFIX = "troughscan"
NAMESPACE_URI = "urn:troughscan:e57:1"

#: The first 8 bytes of every E57 file.
SIGNATURE = b"ASTM-E57"
#: Point field names of the E57 standard: coordinates, colour, invalid-state flags.
CARTESIAN = ("cartesianX", "cartesianY", "cartesianZ")
SPHERICAL = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
COLOR = ("colorRed", "colorGreen", "colorBlue")
INVALID_STATE = ("cartesianInvalidState", "sphericalInvalidState")
#: Point fields troughscan maps to Scan attributes (every other field goes to ``Scan.extra``).
MAPPED = set(CARTESIAN) | set(SPHERICAL) | set(COLOR) | set(INVALID_STATE) | {"intensity", "rowIndex", "columnIndex"}


def libe57():
    """The libE57 binding of ``pye57``."""
    try:
        from pye57 import libe57
    except ImportError as exc:  # pragma: no cover - dependency missing
        raise ImportError("E57 support needs the 'pye57' package (pip install pye57)") from exc
    return libe57


def first_line(exc) -> str:
    """The first line of a libE57 error message (or its type name)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def cast(node):
    """Downcast a generic libE57 node to its concrete type."""
    lib = libe57()
    concrete = {
        lib.NodeType.E57_BLOB: lib.BlobNode,
        lib.NodeType.E57_COMPRESSED_VECTOR: lib.CompressedVectorNode,
        lib.NodeType.E57_FLOAT: lib.FloatNode,
        lib.NodeType.E57_INTEGER: lib.IntegerNode,
        lib.NodeType.E57_SCALED_INTEGER: lib.ScaledIntegerNode,
        lib.NodeType.E57_STRING: lib.StringNode,
        lib.NodeType.E57_STRUCTURE: lib.StructureNode,
        lib.NodeType.E57_VECTOR: lib.VectorNode,
    }
    return concrete[node.type()](node)


def child(node, name):
    """Child ``name`` of a structure node (concrete type), or None if undefined."""
    if not node.isDefined(name):
        return None
    return cast(node.get(name))


def children(node) -> dict:
    """Children of a structure node by element name (concrete types)."""
    return {c.elementName(): c for c in (cast(node.get(i)) for i in range(node.childCount()))}


def number(node, name, default=None):
    """Numeric value of child ``name`` as a float, or ``default``."""
    c = child(node, name)
    if c is None or not hasattr(c, "value"):
        return default
    v = c.value()
    return float(v) if not isinstance(v, str) else default


def string(node, name, default=""):
    """String value of child ``name``, or ``default``."""
    c = child(node, name)
    lib = libe57()
    return c.value() if isinstance(c, lib.StringNode) else default


def open_e57(path):
    """``(path, ImageFile)`` of an E57 file opened for reading, its signature checked."""
    path = check_readable(path)
    with open(path, "rb") as f:
        head = f.read(8)
    if head != SIGNATURE:
        raise FileFormatError(path, f"not an E57 file (signature {head!r}, expected {SIGNATURE!r})")
    lib = libe57()
    try:
        return path, lib.ImageFile(str(path), "r")
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"not a readable E57 file: {first_line(exc)}") from None


def our_prefix(imf):
    """The prefix this file declares for troughscan's namespace, or None."""
    for i in range(imf.extensionsCount()):
        if imf.extensionsUri(i) == NAMESPACE_URI:
            return imf.extensionsPrefix(i)
    return None


def data3d_node(path, imf):
    """The ``data3D`` vector of an open file (one child per scan)."""
    root = imf.root()
    if not root.isDefined("data3D"):
        raise FileFormatError(path, "E57 file has no data3D section")
    return cast(root.get("data3D"))


# pye57 0.4 hands numpy's int64 (type char 'l') to libE57 as a 32-bit C long and decodes garbage;
# 'q' (long long) is the same 64-bit integer and is handled correctly.
I64 = np.dtype("q")


def field_dtype(node):
    """numpy dtype a point field of this node type is read into."""
    lib = libe57()
    if isinstance(node, lib.IntegerNode):
        return I64
    return np.float64
