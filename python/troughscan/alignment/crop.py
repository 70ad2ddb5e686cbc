"""The collector's region, found from the data: a box around the reference model in the collector
frame, posed in the cloud's frame, and the crop of a cloud to it with what was cut counted.

The paper's merged cloud held the collector alone; a site's scans hold the room too (floor, walls,
ceiling), and left in they pull the best-fit and swamp the statistics. Once a cloud is aligned to the
model (:mod:`.align`), the model's own extent says where the collector is: the box is that extent
grown by a margin on every side (default 0.1 m), cut :data:`~troughscan.registration.merge.FLOOR_CLEARANCE`
above the floor when the floor's height is known (the one rule of
:func:`troughscan.registration.merge.collector_bounds`, which
:func:`~troughscan.registration.merge.collector_region` uses too).

Frames: ``lo``/``hi`` in the collector (reference) frame, metres; ``T_cloud_collector`` maps the
collector frame into the cloud's (for an aligned cloud the identity; for a registered cloud the
inverse of the alignment's ``T_reference_cloud``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import points_array, positive, transform_matrix
from ..collector.model import Collector
from ..errors import InputError
from ..geometry.mesh import TriangleMesh
from ..geometry.parts import Part
from ..geometry.transforms import in_box, invert
from ..registration.merge import collector_bounds, collector_region

#: Margin of the automatic box around the model (m), as :func:`~troughscan.registration.merge.collector_region`'s.
CROP_MARGIN = 0.1


@dataclass(frozen=True)
class CollectorBox:
    """An oriented box around the collector: ``lo ≤ p ≤ hi`` in the collector frame, posed in the
    cloud's frame by ``T_cloud_collector``.

    Accepted wherever a region is (:func:`troughscan.registration.merge_scans`'s ``region``,
    :func:`troughscan.register_scans`'s ``residual_region``,
    :func:`troughscan.registration.residuals.campaign_residuals`), through :meth:`mask`.

    Attributes
    ----------
    lo, hi : (3,) float64
        Corners in the collector frame (m).
    T_cloud_collector : (4, 4) float64
        Collector frame → the frame of the clouds it crops. Default identity.
    """

    lo: np.ndarray
    hi: np.ndarray
    T_cloud_collector: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        lo = np.asarray(self.lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(self.hi, dtype=np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise InputError("lo/hi", f"expected two finite 3-vectors, got {lo.tolist()} and {hi.tolist()}")
        if not (lo < hi).all():
            raise InputError(
                "lo/hi", f"every lower bound must lie below its upper bound, got {lo.tolist()} – {hi.tolist()}"
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "T_cloud_collector", transform_matrix(self.T_cloud_collector, "T_cloud_collector"))

    @classmethod
    def from_mesh(
        cls, mesh: TriangleMesh, margin: float = CROP_MARGIN, *, floor_y: float | None = None, T_cloud_collector=None
    ) -> CollectorBox:
        """The box around a reference mesh's structure (shell and ribs when the mesh carries part
        labels, else every vertex), grown by ``margin`` (m) and, when the floor's height ``floor_y``
        (collector frame, m) is known, cut 8 cm above it."""
        if not isinstance(mesh, TriangleMesh):
            raise InputError("mesh", f"expected a TriangleMesh, got {type(mesh).__name__}")
        margin = positive(margin, "margin", allow_zero=True)
        structure = np.isin(mesh.parts, [int(p) for p in Part.structure()])
        tri = mesh.triangles[structure] if structure.any() else mesh.triangles
        v = mesh.vertices[np.unique(tri)]
        lo, hi = collector_bounds(v.min(axis=0), v.max(axis=0), margin, floor_y)
        return cls(lo, hi, np.eye(4) if T_cloud_collector is None else T_cloud_collector)

    @classmethod
    def from_collector(cls, collector: Collector, margin: float = CROP_MARGIN, *, T_cloud_collector=None):
        """The box of :func:`~troughscan.registration.merge.collector_region` (a parametric
        collector: its floor is known), posed by ``T_cloud_collector``."""
        lo, hi = collector_region(collector, margin)
        return cls(lo, hi, np.eye(4) if T_cloud_collector is None else T_cloud_collector)

    def posed(self, T_cloud_collector) -> CollectorBox:
        """The same box posed in another cloud frame (e.g. ``invert(alignment.T_reference_cloud)``)."""
        return CollectorBox(self.lo, self.hi, T_cloud_collector)

    def mask(self, points, T_cloud_points=None) -> np.ndarray:
        """``(N,)`` bool: which ``points`` lie in the box (False for non-finite ones); the points are
        in a frame that ``T_cloud_points`` maps into the cloud frame (default: the cloud frame)."""
        T = invert(self.T_cloud_collector)
        if T_cloud_points is not None:
            T = T @ np.asarray(T_cloud_points, dtype=np.float64)
        return in_box(T, points, self.lo, self.hi)

    def crop(self, points) -> Crop:
        """The points of a cloud (cloud frame, m) inside the box, with the counts kept and cut."""
        pts = points_array(points, "points", allow_empty=True, finite=False)
        inside = self.mask(pts)
        return Crop(inside, int(inside.sum()), int(inside.size - inside.sum()), self)

    def to_dict(self) -> dict:
        return {
            "lo_m": self.lo.tolist(),
            "hi_m": self.hi.tolist(),
            "T_cloud_collector": self.T_cloud_collector.tolist(),
            "frame": "lo/hi in the collector frame; T_cloud_collector poses the box in the cloud's frame; metres",
        }


@dataclass(frozen=True)
class Crop:
    """A cloud cropped to a :class:`CollectorBox`: ``mask`` over the cloud's points, the counts
    ``kept`` and ``cut`` (what the outputs record), and the box."""

    mask: np.ndarray
    kept: int
    cut: int
    box: CollectorBox

    def to_dict(self) -> dict:
        return {"kept_points": self.kept, "cut_points": self.cut, "box": self.box.to_dict()}


def parse_crop(text: str, reference: TriangleMesh | None = None, *, margin: float = CROP_MARGIN):
    """The CLI's ``--crop``: ``"auto"`` (the box around ``reference``, :meth:`CollectorBox.from_mesh`),
    ``"none"`` (no crop: returns None) or ``"x0,x1,y0,y1,z0,z1"`` (metres, collector frame).

    The returned box is in the collector frame (``T_cloud_collector`` the identity): pose it with
    :meth:`CollectorBox.posed` for a cloud that is not aligned yet.
    """
    if not isinstance(text, str):
        raise InputError("crop", f"expected 'auto', 'none' or 'x0,x1,y0,y1,z0,z1', got {text!r}")
    word = text.strip().lower()
    if word == "none":
        return None
    if word == "auto":
        if reference is None:
            raise InputError("crop", "'auto' needs the reference model to take the collector's extent from")
        return CollectorBox.from_mesh(reference, margin)
    try:
        v = [float(s) for s in word.split(",")]
    except ValueError:
        raise InputError(
            "crop", f"expected 'auto', 'none' or six numbers x0,x1,y0,y1,z0,z1 (m), got {text!r}"
        ) from None
    if len(v) != 6:
        raise InputError("crop", f"expected six numbers x0,x1,y0,y1,z0,z1 (m), got {len(v)} in {text!r}")
    return CollectorBox(v[0::2], v[1::2])
