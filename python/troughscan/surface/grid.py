"""The reflective surface as a normal-deviation field on a regular (y, z) grid: the one form in which
a surface (design, planted truth, the fitted model's mean or one posterior sample) reaches the ray
tracer and the exports.

Frame: the collector frame (DOMAIN.md). The design reflective surface is the parabolic cylinder
``P(y, z) = (y²/(4f), y, z)`` with unit normal ``n(y) = (1, −y/(2f), 0)/√(1 + (y/2f)²)`` toward the
focus. A surface of this class is

    S(y, z) = P(y, z) + d(y, z) · n(y),

``d`` in metres, positive toward the focus (the inspection's sign), on the *reflective* face (a
rear-face deviation becomes a reflective one by the rear offset, film + metal, which a constant
thickness leaves unchanged in d). ``y`` is the design foot-point coordinate (the aperture
coordinate), not arc length.

The grid stores ``d`` and its first derivatives ``d_y = ∂d/∂y``, ``d_z = ∂d/∂z`` (m/m) at the nodes;
between nodes ``d`` is the bicubic Hermite interpolant of those values and derivatives, with the
cross derivative ``∂²d/∂y∂z`` at a node taken as the mean of the central differences of ``d_y``
along z and of ``d_z`` along y (second-order one-sided at the edges, so every cubic
polynomial d(y, z) is reproduced exactly). The interpolant is C¹: its slope, and so
the reflected ray, is continuous across cells. Every consumer (Python :meth:`evaluate`, the Rust
tracer, the exports) uses this same interpolant.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import positive
from ..errors import FileFormatError, InputError

__all__ = ["DeviationGrid"]

FORMAT = "troughscan-deviation-grid/1"


def _axis(values, name: str) -> np.ndarray:
    a = np.ascontiguousarray(values, dtype=np.float64)
    if a.ndim != 1 or a.size < 2:
        raise InputError(name, f"expected a 1-D array of at least 2 nodes, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(name, "contains NaN or inf")
    step = np.diff(a)
    if not (step > 0).all():
        raise InputError(name, "must be strictly increasing")
    if np.ptp(step) > 1e-9 * max(1.0, float(np.abs(a).max())):
        raise InputError(name, "must be regularly spaced")
    return a


def _field(values, name: str, shape: tuple[int, int]) -> np.ndarray:
    a = np.ascontiguousarray(values, dtype=np.float64)
    if a.shape != shape:
        raise InputError(name, f"expected shape {shape} (len(y), len(z)), got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(name, "contains NaN or inf")
    return a


def _cross_derivative(d_y: np.ndarray, d_z: np.ndarray, dy: float, dz: float) -> np.ndarray:
    """∂²d/∂y∂z at the nodes: mean of ∂(d_y)/∂z and ∂(d_z)/∂y by central differences."""

    def diff(a, h, axis):
        return np.gradient(a, h, axis=axis, edge_order=2 if a.shape[axis] > 2 else 1)

    return 0.5 * (diff(d_y, dz, 1) + diff(d_z, dy, 0))


def _hermite(t: np.ndarray, h: float):
    """Cubic Hermite basis on a cell of width h at local coordinate t ∈ [0, 1]: values
    (h00, h10·h, h01, h11·h) and their derivatives with respect to the global coordinate."""
    t2, t3 = t * t, t * t * t
    v = (2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h)
    dv = ((6 * t2 - 6 * t) / h, 3 * t2 - 4 * t + 1, (-6 * t2 + 6 * t) / h, 3 * t2 - 2 * t)
    return v, dv


@dataclass(frozen=True, eq=False)
class DeviationGrid:
    """A reflective surface as a normal deviation from the design parabola on a regular grid.

    Attributes
    ----------
    y, z : (ny,), (nz,) float64
        Regular, increasing node coordinates (m): aperture (design foot point) and axial.
    deviation : (ny, nz) float64
        ``d`` at the nodes (m, along the design normal, > 0 toward the focus; reflective face).
    slope_y, slope_z : (ny, nz) float64
        ``∂d/∂y`` and ``∂d/∂z`` at the nodes (m/m). The transverse slope deviation of the surface
        is ``cos φ(y) · ∂d/∂y`` rad with ``tan φ = y/(2f)`` (to first order in d/f), the axial one
        ``∂d/∂z`` rad.
    focal_length : float
        Focal length ``f`` of the design parabola the deviation is measured from (m).
    label : str
        What this surface is ("design", "truth", "mean", "sample 3", ...), for reports.
    """

    y: np.ndarray
    z: np.ndarray
    deviation: np.ndarray
    slope_y: np.ndarray
    slope_z: np.ndarray
    focal_length: float
    label: str = ""

    def __post_init__(self):
        y = _axis(self.y, "y")
        z = _axis(self.z, "z")
        shape = (y.size, z.size)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "z", z)
        for name in ("deviation", "slope_y", "slope_z"):
            object.__setattr__(self, name, _field(getattr(self, name), name, shape))
        f = positive(self.focal_length, "focal_length")
        object.__setattr__(self, "focal_length", f)
        if np.abs(y).max() >= 2.0 * f:
            raise InputError("y", f"the grid reaches |y| ≥ 2f = {2 * f} m, beyond any trough aperture")
        object.__setattr__(self, "label", str(self.label))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_function(
        cls, fn, *, focal_length: float, aperture: float, length: float, spacing: float = 0.05, label: str = ""
    ) -> DeviationGrid:
        """Sample ``fn(Y, Z) -> (d, d_y, d_z)`` (arrays of the broadcast shape, m and m/m) on a grid
        covering ``|y| ≤ aperture/2``, ``|z| ≤ length/2`` with nodes at most ``spacing`` apart (m)."""
        half_w = positive(aperture, "aperture") / 2
        half_l = positive(length, "length") / 2
        spacing = positive(spacing, "spacing")
        y = np.linspace(-half_w, half_w, max(2, int(np.ceil(2 * half_w / spacing)) + 1))
        z = np.linspace(-half_l, half_l, max(2, int(np.ceil(2 * half_l / spacing)) + 1))
        Y, Z = np.meshgrid(y, z, indexing="ij")
        d, d_y, d_z = (np.broadcast_to(np.asarray(a, dtype=np.float64), Y.shape) for a in fn(Y, Z))
        return cls(y, z, d, d_y, d_z, focal_length, label)

    @classmethod
    def design(cls, collector, *, spacing: float = 0.25) -> DeviationGrid:
        """The design surface of ``collector`` (a :class:`~troughscan.collector.Collector`): d ≡ 0."""
        zero = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
        return cls.from_function(
            zero,
            focal_length=collector.focal_length,
            aperture=collector.aperture,
            length=collector.length,
            spacing=spacing,
            label="design",
        )

    # ------------------------------------------------------------------ geometry
    @property
    def spacing(self) -> tuple[float, float]:
        """Node spacing (dy, dz) (m)."""
        return float(self.y[1] - self.y[0]), float(self.z[1] - self.z[0])

    @property
    def cross_derivative(self) -> np.ndarray:
        """``∂²d/∂y∂z`` at the nodes as the interpolant uses it (1/m); see the module docstring."""
        dy, dz = self.spacing
        return _cross_derivative(self.slope_y, self.slope_z, dy, dz)

    def evaluate(self, y, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d, ∂d/∂y, ∂d/∂z)`` of the bicubic Hermite interpolant at points ``(y, z)`` (m) inside
        the grid (broadcast together). Points outside raise :class:`InputError`."""
        y, z = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(z, dtype=np.float64))
        tol = 1e-9
        if (
            (y < self.y[0] - tol).any()
            or (y > self.y[-1] + tol).any()
            or (z < self.z[0] - tol).any()
            or (z > self.z[-1] + tol).any()
        ):
            raise InputError("y, z", "points outside the grid")
        dy, dz = self.spacing
        i = np.clip(((y - self.y[0]) / dy).astype(np.int64), 0, self.y.size - 2)
        j = np.clip(((z - self.z[0]) / dz).astype(np.int64), 0, self.z.size - 2)
        ty = np.clip((y - self.y[i]) / dy, 0.0, 1.0)
        tz = np.clip((z - self.z[j]) / dz, 0.0, 1.0)
        (a0, a1, a2, a3), (da0, da1, da2, da3) = _hermite(ty, dy)
        (b0, b1, b2, b3), (db0, db1, db2, db3) = _hermite(tz, dz)
        F, Fy, Fz, Fyz = self.deviation, self.slope_y, self.slope_z, self.cross_derivative
        d = np.zeros(y.shape)
        d_y = np.zeros(y.shape)
        d_z = np.zeros(y.shape)
        for ii, ay, day, fy_pick in ((i, a0, da0, 0), (i, a1, da1, 1), (i + 1, a2, da2, 0), (i + 1, a3, da3, 1)):
            for jj, bz, dbz, fz_pick in ((j, b0, db0, 0), (j, b1, db1, 1), (j + 1, b2, db2, 0), (j + 1, b3, db3, 1)):
                node = (F, Fz, Fy, Fyz)[fy_pick * 2 + fz_pick][ii, jj]
                d += ay * bz * node
                d_y += day * bz * node
                d_z += ay * dbz * node
        return d, d_y, d_z

    def points_and_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """The surface points ``S`` and unit normals (toward the focus) at the nodes, each
        ``(ny, nz, 3)`` in the collector frame (m), exact to first order in d/f for the normal."""
        Y, Z = np.meshgrid(self.y, self.z, indexing="ij")
        return self.surface_at(Y, Z)

    def surface_at(self, y, z) -> tuple[np.ndarray, np.ndarray]:
        """The surface point ``S(y, z)`` and its unit normal (toward the focus) at foot points
        ``(y, z)`` (m, broadcast together, inside the grid), each ``shape + (3,)`` in the collector
        frame (m), from the interpolant (:meth:`evaluate`); at the nodes it is :meth:`points_and_normals`."""
        f = self.focal_length
        d, d_y, d_z = self.evaluate(y, z)
        Y, Z = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(z, dtype=np.float64))
        w = -Y / (2 * f)
        s = np.sqrt(1 + w * w)
        n = np.stack([1 / s, w / s, np.zeros_like(Y)], axis=-1)
        P = np.stack([Y * Y / (4 * f), Y, Z], axis=-1)
        S = P + d[..., None] * n
        # Tangents of S: ∂S/∂y = P_y + d_y n + d n_y, ∂S/∂z = e_z + d_z n.
        P_y = np.stack([Y / (2 * f), np.ones_like(Y), np.zeros_like(Y)], axis=-1)
        n_y = np.stack([(Y / (4 * f * f)) / s**3 * -1, -1 / (2 * f) / s**3, np.zeros_like(Y)], axis=-1)
        S_y = P_y + d_y[..., None] * n + d[..., None] * n_y
        S_z = np.stack([np.zeros_like(Y), np.zeros_like(Y), np.ones_like(Y)], axis=-1) + d_z[..., None] * n
        N = np.cross(S_y, S_z)  # toward the focus: at the vertex e_y × e_z = +e_x
        N /= np.linalg.norm(N, axis=-1, keepdims=True)
        return S, N

    # ------------------------------------------------------------------ files
    def save(self, path) -> None:
        """Write the grid to an ``.npz`` file (atomic)."""
        from ..io._atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh,
                    format=np.array(FORMAT),
                    y=self.y,
                    z=self.z,
                    deviation=self.deviation,
                    slope_y=self.slope_y,
                    slope_z=self.slope_z,
                    focal_length=np.array(self.focal_length),
                    label=np.array(self.label),
                )

    @classmethod
    def load(cls, path) -> DeviationGrid:
        """Read a grid written by :meth:`save`."""
        from ..io._common import open_npz

        path = Path(path)
        try:
            with open_npz(path, "deviation grid") as data:
                if str(data["format"]) != FORMAT:
                    raise FileFormatError(path, f"not a {FORMAT} file (format {str(data['format'])!r})")
                return cls(
                    data["y"],
                    data["z"],
                    data["deviation"],
                    data["slope_y"],
                    data["slope_z"],
                    float(data["focal_length"]),
                    str(data["label"]),
                )
        except FileFormatError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise FileFormatError(path, f"cannot read a deviation grid ({exc})") from None
