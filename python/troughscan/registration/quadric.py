"""The local planes of a grid target from the quadric patch of each point's 3×3 window (issue 18).

Point-to-plane ICP measures each source point against the local plane of its nearest target point. The
window planes of :meth:`IcpTarget.from_grid` (a PCA plane of the 3×3 grid window) are biased on a curved
surface (the trough's rear face: curvature up to 1/(2f) ≈ 0.3 m⁻¹), ∝ the target's spacing², and the
bias does not average out over the points because it has one sign:

- height: on a patch ``P(α, β) = P₀ + P_α α + P_β β + P_αα α² + P_αβ αβ + P_ββ β²`` (α, β the grid steps to
  the neighbouring row and column), the 3×3 window's plane passes through the window's centroid, which
  sits ``2/3 (P_αα + P_ββ)·n`` from the point's surface, while the source points associated with the
  point — spread over its cell, α, β uniform in ``[−½, ½]`` — lie ``1/12 (P_αα + P_ββ)·n`` from it on
  average;
- tilt: where depth edges (a range jump above ``max_range_jump``) leave the window one-sided — on
  the rear face seen at grazing incidence, most windows of a coarse target — the PCA plane of the
  remaining points is tilted and offset by the curvature.

On the stride-3 target of a 1/32 scan this put the near stations' poses 0.2–0.35 mm off along the rear
face's normal and the paper's far stations up to 1.1 mm; a stride-1 target (9× smaller bias) took them to
≤ 0.05 mm, at 9× the memory.

:func:`cell_mean_planes` fits the quadric patch to the window by least squares (one linear operator per
pattern of usable window points, since the design is the fixed grid) and gives each point the plane with
the patch's normal ``P_α × P_β`` at the point and the patch's mean height over the cell. A window point is
usable when its range differs from the centre's by at most ``max_range_jump`` *or* changes at most that
much less linearly through the centre (with the opposite point): a grazing surface steps far in range
from row to row but straight, a depth edge steps on one side only. The quadric's offset is noisier than
the plane's (≈ 0.67 against 0.33 of the ranging σ on a full window), zero-mean: averaged by the thousands
of correspondences of a pose it costs little, whereas the bias it removes is common to all of them.
Frames: the target's (scanner frame); metres.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import _core
from .target import IcpTarget

#: The quadric's terms in the grid coordinates (α, β) of a window point: 1, α, β, α², αβ, β².
_WINDOW = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
_TERMS = np.array([[1.0, a, b, a * a, a * b, b * b] for a, b in _WINDOW])


def cell_mean_planes(target: IcpTarget, max_range_jump: float = 0.05) -> tuple:
    """Local planes of a grid target's points that hold the mean of the surface over each point's grid cell:
    the quadric patch ``P(α, β)`` fitted (least squares, per coordinate) to the point's 3×3 grid window,
    its normal ``∂P/∂α × ∂P/∂β`` at the point and its offset the patch's mean height over the cell
    (module notes).

    Parameters
    ----------
    target : IcpTarget
        A target on its scanner grid (:meth:`IcpTarget.from_grid`).
    max_range_jump : float
        A neighbour is on the centre point's surface when its range differs from the centre's by at most
        this (m), or when the range changes by at most this much *less linearly* across the centre (the
        second difference of the ranges with the opposite neighbour: a surface seen at grazing incidence
        steps far in range from row to row, a depth edge steps on one side only).

    Returns
    -------
    normals : (M, 3) float64
        Unit normals facing the scanner (the origin of the target frame).
    offsets : (M,) float64
        Signed distances (m) along them from each point to its plane.
        Where the window's points do not fix a quadric (fewer than six, or all on two lines) both are the
        target's own (its window plane).

    The patterns' operators are made here (:func:`_operators`); each point's window, pattern and plane in
    Rust (``_core.grid_quadric_planes``, in parallel).
    """
    # (fetched from the native target, not kept on it: the arrays go when this returns)
    pts = np.asarray(target.native.points())
    planes = target.native.normals()
    if planes is None:  # (a target without normals: it gets none here either)
        planes = (np.zeros_like(pts), np.zeros(pts.shape[0]))
    nrm, off = (np.ascontiguousarray(a, dtype=np.float64) for a in planes)
    operators, fits = _operators()
    return _core.grid_quadric_planes(
        np.ascontiguousarray(pts, dtype=np.float64),
        np.ascontiguousarray(target.row, dtype=np.int32),
        np.ascontiguousarray(target.col, dtype=np.int32),
        tuple(int(v) for v in target.grid_shape),
        bool(target.wrap),
        nrm,
        off,
        operators,
        fits,
        float(max_range_jump),
    )


@functools.cache
def _operators() -> tuple[np.ndarray, np.ndarray]:
    """Every window pattern's :func:`_patch_operator` (zeros where it fixes no quadric) and whether it
    fixes one: ``(512, 3, 9)`` and ``(512,)``, made once (read-only)."""
    table, fits = np.zeros((512, 3, 9)), np.zeros(512, dtype=bool)
    for code in range(512):
        rows = _patch_operator(code)
        if rows is not False:
            table[code], fits[code] = rows, True
    table.flags.writeable = fits.flags.writeable = False
    return table, fits


def _patch_operator(code: int):
    """For the window points of pattern ``code`` (bit j: point j of :data:`_WINDOW` is used), the rows
    ``(3, 9)`` that map the points' coordinates to the least-squares quadric patch's ``∂P/∂α``, ``∂P/∂β`` and
    mean over the centre cell (``P₀ + (P_αα + P_ββ)/12``); ``False`` when the points do not fix a quadric."""
    on = np.array([(code >> j) & 1 for j in range(9)], dtype=bool)
    X = _TERMS[on]
    A = X.T @ X
    # (integer design: the quadric is fixed exactly when the normal matrix's determinant is ≥ 1)
    if np.linalg.det(A) < 0.5:
        return False
    coef = np.linalg.solve(A, X.T)  # (6, used points)
    rows = np.zeros((3, 9))
    rows[0, on], rows[1, on] = coef[1], coef[2]
    rows[2, on] = coef[0] + (coef[3] + coef[5]) / 12.0
    return rows
