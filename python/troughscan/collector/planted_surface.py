"""The planted surface: the exact reflective face the simulator builds for a load case, as a normal
deviation from the design parabola on a regular grid (:class:`~troughscan.surface.DeviationGrid`).

The simulator (:meth:`Collector.mesh(load=...) <troughscan.collector.Collector.mesh>`) moves each
reference point ``X = P(y₀, z₀) = (y₀²/(4f), y₀, z₀)`` of the reflective face to ``X + u(X)``,
``u`` the load case's displacement field (:mod:`troughscan.collector.loads`: gravity sag, torsion,
an :class:`~troughscan.collector.AsBuilt`'s focal-length change and dents, …). The loaded face is
therefore the parametric surface ``Q(y₀, z₀) = P(y₀, z₀) + u(P(y₀, z₀))``. A :class:`DeviationGrid`
describes a surface by its normal deviation ``d`` over the *foot point* ``(y, z)`` of each surface
point on the design parabola (:meth:`Collector.surface_coordinates`), so for each grid node
``(y, z)`` this module solves

    foot(T · Q(y₀, z₀)) = (y, z)

for the material coordinates ``(y₀, z₀)`` by fixed-point iteration — ``(y₀, z₀) += (y, z) −
foot(…)``; the map ``(y₀, z₀) → foot`` is the identity plus the tangential part of ``u`` (mm over
metres) and a curvature term ``d·κ`` (``κ ≤ 1/(2f)``), so the iteration contracts by a factor of
order 10⁻³ and converges to 1e-13 m in a few steps — and takes ``d`` as the signed normal distance
``h`` of ``T · Q`` (> 0 toward the focus). ``T`` is an optional rigid transform
(``T_frame_collector``) that expresses the surface in another frame, e.g. the frame a best-fit put
the measurement in.

Slopes ``∂d/∂y``, ``∂d/∂z`` are central differences of this exact function with the step
:data:`SLOPE_STEP` (10 µm), one-sided (second order) at the grid's edges so no difference straddles
the shell's end, where the torsion and the beam sag have kinks in z. Truncation error: ``h²/6·|d'''|``
where ``d`` is smooth — below 1e-10 rad for the fields here (a dent of amplitude A and radius R has
``|d'''| ≤ A·(π/R)³ ≈ 4 m⁻²`` for 8 mm over 0.45 m) — and at most ``h·|Δd''|/2`` within ``h`` of a
jump of the second derivative (a dent's rim: ``Δd'' = A·(π/R)²/2``, so ≤ 2e-6 rad); rounding
(d to ~1e-15 m over 2h) adds ~1e-10 rad. Both far below any measurable slope (10⁻⁴ rad).

What this is *not*: the simulator's mesh is piecewise linear between its vertices, so the scanned
surface differs from this one by the mesh's chordal error (:meth:`Collector.chordal_error`, 0.014 mm
at the default resolution); its vertices lie exactly on it. Grid nodes on the rims may need material
coordinates a few millimetres beyond the shell (the face moved inward there): the load fields are
analytic and are evaluated there as they are (their continuation), which a
:class:`~troughscan.collector.loads.NodalDisplacement` (values at mesh vertices only) cannot be —
it is refused.

Frames: the collector frame (x optical axis toward the focus, y up, z along the length, origin at
the reflective vertex); metres and m/m.
"""

from __future__ import annotations

import numpy as np

from .._validate import positive, transform_matrix
from ..errors import ConvergenceError, InputError
from ..geometry.transforms import apply
from .loads import DisplacementField, LoadCase, NodalDisplacement
from .model import Collector

__all__ = ["SLOPE_STEP", "planted_surface"]

#: Step of the central differences for the slopes (m); see the module notes for the error.
SLOPE_STEP = 1e-5

#: The foot-point solve stops when every node's foot is this close to its target (m).
FOOT_TOLERANCE = 1e-13

#: Iterations of the foot-point solve before it gives up.
MAX_ITERATIONS = 50


def planted_surface(
    collector: Collector,
    load: DisplacementField | None,
    *,
    spacing: float = 0.05,
    y=None,
    z=None,
    T_frame_collector=None,
    label: str = "truth",
):
    """The reflective face of ``collector`` under ``load`` as a :class:`~troughscan.surface.DeviationGrid`.

    Parameters
    ----------
    collector : Collector
        The collector (design focal length, aperture, length); the grid's design parabola is its
        ``x = y²/(4f)``.
    load : LoadCase or DisplacementField or None
        The load case the simulator applies (e.g. ``as_built.load(LoadCase.gravity())``); None is
        the unloaded design (d ≡ 0). Not a :class:`NodalDisplacement` (defined at mesh vertices only).
    spacing : float
        Largest node spacing (m) of the default grid, which covers ``|y| ≤ W/2``, ``|z| ≤ L/2`` as
        :meth:`DeviationGrid.from_function` lays it out. Default 0.05.
    y, z : (ny,), (nz,) array_like, optional
        The grid's nodes instead (m; regular and increasing), e.g. those of a fitted surface to
        compare with. Both or neither.
    T_frame_collector : (4, 4) array_like, optional
        A rigid transform applied to the loaded face before its deviation is taken (collector frame →
        the frame the grid is in), e.g. a best-fit's alignment error. Default: none.
    label : str
        The grid's label. Default ``"truth"``.

    Returns
    -------
    DeviationGrid
        ``d`` (m, along the design normal, > 0 toward the focus) and its slopes (m/m) at the nodes.

    Raises
    ------
    InputError
        Bad arguments; a nodal displacement field.
    ConvergenceError
        The foot-point solve did not converge (a displacement far beyond a load case's millimetres).
    """
    from ..surface.grid import DeviationGrid

    if not isinstance(collector, Collector):
        raise InputError("collector", f"expected a troughscan Collector, got {type(collector).__name__}")
    load = LoadCase([]) if load is None else load
    if not isinstance(load, DisplacementField):
        raise InputError("load", f"expected a LoadCase or a displacement field, got {type(load).__name__}")
    fields = load.fields if isinstance(load, LoadCase) else (load,)
    if any(isinstance(f, NodalDisplacement) for f in fields):
        raise InputError(
            "load", "a NodalDisplacement is defined at mesh vertices only; the planted surface needs the field itself"
        )
    T = None if T_frame_collector is None else transform_matrix(T_frame_collector, "T_frame_collector")
    ys, zs = _nodes(collector, spacing, y, z)
    f = collector.focal_length
    if np.abs(ys).max() >= 2.0 * f:
        raise InputError("y", f"the grid reaches |y| ≥ 2f = {2 * f} m")

    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    h = SLOPE_STEP
    # Central differences inside, second-order one-sided ones at the grid's first and last node.
    y_lo, y_hi = _stencil(Y, ys, h, axis=0)
    z_lo, z_hi = _stencil(Z, zs, h, axis=1)
    targets_y = np.concatenate([Y.ravel(), (Y + y_lo).ravel(), (Y + y_hi).ravel(), Y.ravel(), Y.ravel()])
    targets_z = np.concatenate([Z.ravel(), Z.ravel(), Z.ravel(), (Z + z_lo).ravel(), (Z + z_hi).ravel()])
    d_all = _normal_deviation(collector, load, targets_y, targets_z, T).reshape(5, *Y.shape)
    d, dy_lo, dy_hi, dz_lo, dz_hi = d_all
    slope_y = _difference(d, dy_lo, dy_hi, y_lo, y_hi)
    slope_z = _difference(d, dz_lo, dz_hi, z_lo, z_hi)
    return DeviationGrid(ys, zs, d, slope_y, slope_z, f, label)


def _nodes(collector: Collector, spacing, y, z) -> tuple[np.ndarray, np.ndarray]:
    """The grid's node coordinates (m): given, or the layout of :meth:`DeviationGrid.from_function`."""
    if (y is None) != (z is None):
        raise InputError("y" if y is None else "z", "give both y and z nodes, or neither")
    if y is not None:
        from ..surface.grid import _axis

        return _axis(y, "y"), _axis(z, "z")
    spacing = positive(spacing, "spacing")
    half_w, half_l = 0.5 * collector.aperture, 0.5 * collector.length
    ys = np.linspace(-half_w, half_w, max(2, int(np.ceil(2 * half_w / spacing)) + 1))
    zs = np.linspace(-half_l, half_l, max(2, int(np.ceil(2 * half_l / spacing)) + 1))
    return ys, zs


def _stencil(grid: np.ndarray, nodes: np.ndarray, h: float, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (m) of the two extra samples per node along ``axis``: ``(−h, +h)`` inside, ``(+h, +2h)``
    at the first node and ``(−2h, −h)`` at the last (so every sample lies within the grid)."""
    lo = np.full(grid.shape, -h)
    hi = np.full(grid.shape, h)
    first = [slice(None)] * 2
    last = [slice(None)] * 2
    first[axis], last[axis] = 0, nodes.size - 1
    lo[tuple(first)], hi[tuple(first)] = h, 2 * h
    lo[tuple(last)], hi[tuple(last)] = -2 * h, -h
    return lo, hi


def _difference(d, d_lo, d_hi, lo, hi) -> np.ndarray:
    """First derivative from the samples at offsets ``lo`` and ``hi``: the central difference where
    ``lo = −hi``, else the three-point one-sided formula (both second order)."""
    central = (d_hi - d_lo) / (hi - lo)
    h = np.abs(np.where(np.abs(lo) < np.abs(hi), lo, hi))  # the smaller offset: the one-sided step
    sign = np.sign(hi)  # +1: forward (offsets h, 2h); −1: backward (−2h, −h)
    near = np.where(sign > 0, d_lo, d_hi)  # the sample at ±h
    far = np.where(sign > 0, d_hi, d_lo)  # the sample at ±2h
    one_sided = sign * (-3.0 * d + 4.0 * near - far) / (2.0 * h)
    return np.where(np.isclose(lo, -hi), central, one_sided)


def _normal_deviation(collector: Collector, load, y, z, T) -> np.ndarray:
    """Signed normal distance ``h`` (m) of the loaded face at foot points ``(y, z)`` (flat arrays)."""
    f = collector.focal_length
    y0, z0 = y.copy(), z.copy()
    for _ in range(MAX_ITERATIONS):
        X = np.column_stack([y0 * y0 / (4.0 * f), y0, z0])
        Q = X + np.asarray(load.displacement(X, collector), dtype=np.float64)
        if T is not None:
            Q = apply(T, Q)
        if not np.isfinite(Q).all():
            raise InputError("load", "the displacement field is not finite on the reflective face")
        foot_y, foot_z, h = collector.surface_coordinates(Q)
        ry, rz = y - foot_y, z - foot_z
        if max(np.abs(ry).max(initial=0.0), np.abs(rz).max(initial=0.0)) <= FOOT_TOLERANCE:
            return h
        y0 += ry
        z0 += rz
    worst = float(np.hypot(ry, rz).max())
    raise ConvergenceError(
        f"planted surface: the foot points did not converge (worst {worst:.3g} m from their nodes)",
        iterations=MAX_ITERATIONS,
    )
