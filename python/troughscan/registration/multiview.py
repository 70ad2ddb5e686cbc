"""Simultaneous multi-view refinement of all scan poses (the ``"multiview"`` scheme).

The star result is refined by one point-to-plane Gauss–Newton adjustment of every pose at once
over all overlapping pairs, the reference held fixed: each step solves one 6(n−1)-unknown system,
so that no scan's error is frozen in by the order of registration (paper §3.2.1 registers
pairwise; this removes the order dependence). Poses are ``T_world_scan``; metres and radians.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConvergenceError
from ..geometry.transforms import exp_twist, invert, skew

#: An edge with fewer correspondences than this adds nothing to the joint system.
MIN_EDGE_CORRESPONDENCES = 30


def refine_poses(
    prep: list,
    poses: list,
    edges: list,
    reference: int,
    *,
    max_correspondence_distance: float,
    max_iterations: int,
    rotation_eps: float,
    translation_eps: float,
    kernel: str,
):
    """Simultaneous point-to-plane refinement of all poses (reference fixed).

    For an edge (i → j) the residual of a point of i against j's local plane depends only on the
    relative pose, so its Jacobian w.r.t. a world perturbation of pose i is the negative of that
    w.r.t. pose j: each edge adds ``[[A, −A], [−A, A]]`` and ``[b, −b]`` to the joint system, with
    A, b the edge's ICP normal equations carried from j's (centred) frame to the world frame.

    Parameters
    ----------
    prep : list of PreparedScan
        Every scan's target and multi-view sample (scanner frame).
    poses : list of (4, 4)
        ``T_world_scan`` to start from (not modified).
    edges : list of (i, j)
        Directed pairs: scan i's points against scan j's surface.
    reference : int
        The scan whose pose is held fixed.

    Returns
    -------
    poses : list of (4, 4)
        Refined ``T_world_scan``.
    iterations : int
    converged : bool
        The last step rotated every scan less than ``rotation_eps`` (rad) and moved its data
        centre less than ``translation_eps`` (m).
    """
    n = len(poses)
    free = [k for k in range(n) if k != reference]
    col = {k: m for m, k in enumerate(free)}
    # Rotations about a world point near the data keep the joint system well conditioned.
    w0 = np.mean([P[:3, 3] for P in poses], axis=0)
    poses = [P.copy() for P in poses]
    iters = 0
    converged = False
    for it in range(max_iterations):
        H, g = _joint_system(prep, poses, edges, col, w0, max_correspondence_distance, kernel)
        try:
            delta = np.linalg.solve(H, -g)
        except np.linalg.LinAlgError:
            raise ConvergenceError(
                "multi-view refinement: singular joint system (a scan is not constrained)",
                iterations=it,
                fitness=float("nan"),
                inlier_rmse=float("nan"),
            ) from None
        if not np.isfinite(delta).all():
            raise ConvergenceError(
                "multi-view refinement diverged", iterations=it, fitness=float("nan"), inlier_rmse=float("nan")
            )
        step_r, step_t = _apply_step(poses, delta, free, col, w0)
        iters = it + 1
        if step_r <= rotation_eps and step_t <= translation_eps:
            converged = True
            break
    return poses, iters, converged


def _joint_system(
    prep: list, poses: list, edges: list, col: dict, w0: np.ndarray, max_correspondence_distance: float, kernel: str
):
    """The joint Gauss–Newton system ``(H, g)`` of the free poses (world perturbations about ``w0``)."""
    H = np.zeros((6 * len(col), 6 * len(col)))
    g = np.zeros(6 * len(col))
    for i, j in edges:
        A, b = _edge_system(prep[i], prep[j], poses[i], poses[j], w0, max_correspondence_distance, kernel)
        if A is None:
            continue
        for a, sa in ((i, 1.0), (j, -1.0)):
            if a not in col:
                continue
            ia = 6 * col[a]
            g[ia : ia + 6] += sa * b
            for c, sc in ((i, 1.0), (j, -1.0)):
                if c not in col:
                    continue
                ic = 6 * col[c]
                H[ia : ia + 6, ic : ic + 6] += sa * sc * A
    return H, g


def _edge_system(
    prep_i,
    prep_j,
    pose_i: np.ndarray,
    pose_j: np.ndarray,
    w0: np.ndarray,
    max_correspondence_distance: float,
    kernel: str,
):
    """Edge (i → j)'s normal equations ``(A, b)`` for a world perturbation of pose i about ``w0``,
    or ``(None, None)`` with too few correspondences."""
    M = invert(pose_j) @ pose_i
    A_t, b_t, count = prep_j.target.normal_equations(
        prep_i.multiview_source, M, max_correspondence_distance, kernel=kernel
    )
    if count < MIN_EDGE_CORRESPONDENCES:
        return None, None
    # j's centred frame → world (rotations about w0): the adjoint of the shift and rotation.
    Rj = pose_j[:3, :3]
    s = Rj @ prep_j.target.center + pose_j[:3, 3] - w0
    B = np.zeros((6, 6))
    B[:3, :3] = Rj
    B[:3, 3:] = skew(s) @ Rj
    B[3:, 3:] = Rj
    return B @ A_t @ B.T, B @ b_t


def _apply_step(poses: list, delta: np.ndarray, free: list, col: dict, w0: np.ndarray):
    """Apply the step ``delta`` (world twists about ``w0``) to the free poses in place; returns the
    largest rotation (rad) and the largest motion of a scan's data centre (m)."""
    Tw, Tw_inv = np.eye(4), np.eye(4)
    Tw[:3, 3], Tw_inv[:3, 3] = w0, -w0
    step_r = step_t = 0.0
    for k in free:
        d = delta[6 * col[k] : 6 * col[k] + 6]
        poses[k] = Tw @ exp_twist(d) @ Tw_inv @ poses[k]
        c = poses[k][:3, 3] - w0
        step_r = max(step_r, float(np.linalg.norm(d[:3])))
        step_t = max(step_t, float(np.linalg.norm(d[3:] + np.cross(d[:3], c))))
    return step_r, step_t
