"""Registration benchmark: troughscan vs Open3D vs small_gicp on the same ~1M-point scan pair.

The pair is two stations of the simulated paper campaign (scan 2 = target, scan 1 = source; the
room included, as in the paper) scanned at 1/20 resolution (~1.05M points each, as the scanner
delivers them), with the simulator's approximate pose as the initial guess and its true pose to
score the result. Printed per tool: preprocessing time (KD-tree, normals or covariances),
registration time, iterations, rotation error (°) and translation error at the source centroid
(mm) against the truth, and the ratios of times to troughscan's (registration alone, and
preprocessing + registration). troughscan runs twice: as ``register_scans`` does (the target's
scan grid gives normals and projective correspondences) and from the bare cloud like the anchors
(kNN normals, KD-tree). Then KD-tree build and 1M nearest-neighbour queries against small_gicp's
and scipy's cKDTree.

    python benchmarks/bench_registration.py [--resolution 20] [--threads 2] [--campaign 12]

Needs ``open3d`` and ``small_gicp`` (a separate venv: ``pip install open3d small_gicp
libusb-package``); missing tools are skipped. ``--campaign 12`` also registers all 12 paper scans
(1/8 resolution) with ``register_scans`` and prints the wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _anchors import import_open3d  # noqa: E402


def pose_error(T, T_true, at):
    from troughscan.geometry.transforms import apply, invert, rotation_angle_deg

    E = invert(T_true) @ T
    return rotation_angle_deg(E[:3, :3]), 1e3 * float(np.linalg.norm(apply(T, at[None]) - apply(T_true, at[None])))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", type=int, default=20, help="scanner resolution 1/N of the pair (20: ~1.05M points)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--campaign", type=int, default=0, help="also register this many paper scans (0: skip)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    os.environ.setdefault("RAYON_NUM_THREADS", str(args.threads))

    from troughscan.geometry.kdtree import KdTree
    from troughscan.geometry.transforms import invert
    from troughscan.registration.icp import IcpTarget, icp
    from troughscan.scanner.instrument import Scanner
    from troughscan.scanner.simulate import simulate_campaign

    t = time.perf_counter()
    # The pair: scans 2 (target) and 1 (source) of the campaign at 1/20 resolution, ~1.05M points
    # each, as the scanner delivers them (row/column grid kept).
    pair = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=args.resolution), seed=args.seed, stations=[0, 1])
    print(f"simulated the pair at 1/{args.resolution} in {time.perf_counter() - t:.1f} s")
    tgt_scan, src_scan = pair.scans[1], pair.scans[0]
    tgt, src = tgt_scan.points, src_scan.points
    init = invert(tgt_scan.T_world_scan) @ src_scan.T_world_scan
    truth = invert(tgt_scan.truth.T_world_scan) @ src_scan.truth.T_world_scan
    at = src.mean(axis=0)
    print(
        f"pair: {len(src):,} source / {len(tgt):,} target points; initial error "
        "%.3f° %.1f mm" % pose_error(init, truth, at)
    )
    rows = []

    # troughscan, as registration runs it: the target keeps its scan grid (normals from the 3×3
    # grid window, projective association), point-to-plane, Tukey kernel, coarse-to-fine (default).
    t0 = time.perf_counter()
    target = IcpTarget.from_grid(tgt, tgt_scan.row, tgt_scan.col, tgt_scan.grid_shape)
    t1 = time.perf_counter()
    r = icp(src, target, init, max_correspondence_distance=0.2)
    t2 = time.perf_counter()
    rows.append(
        (
            "troughscan point_to_plane (grid)",
            t1 - t0,
            t2 - t1,
            r.num_iterations,
            *pose_error(r.T_target_source, truth, at),
        )
    )
    # troughscan from the bare cloud, like the anchors get it: kNN normals (16), KD-tree association.
    t0 = time.perf_counter()
    target = IcpTarget(tgt, viewpoint=[0, 0, 0], normal_neighbours=16)
    t1 = time.perf_counter()
    r = icp(src, target, init, max_correspondence_distance=0.2)
    t2 = time.perf_counter()
    rows.append(
        (
            "troughscan point_to_plane (kd-tree)",
            t1 - t0,
            t2 - t1,
            r.num_iterations,
            *pose_error(r.T_target_source, truth, at),
        )
    )

    try:
        o3d = import_open3d()
    except ImportError as exc:
        print(f"Open3D skipped ({exc})")
    else:
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        reg = o3d.pipelines.registration
        t0 = time.perf_counter()
        pt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
        ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
        pt.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
        pt.orient_normals_towards_camera_location([0.0, 0.0, 0.0])
        t1 = time.perf_counter()
        prep = t1 - t0  # the same normals serve both estimators
        crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=100)
        for name, est in (
            ("Open3D point_to_plane", reg.TransformationEstimationPointToPlane()),
            ("Open3D point_to_plane Tukey(1 cm)", reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.01))),
        ):
            t1 = time.perf_counter()
            res = reg.registration_icp(ps, pt, 0.2, init, est, crit)
            t2 = time.perf_counter()
            # Open3D does not report iterations in Python; count them by re-running one at a time is
            # too slow: report -1.
            rows.append((name, prep, t2 - t1, -1, *pose_error(np.asarray(res.transformation), truth, at)))

    try:
        import small_gicp
    except ImportError as exc:
        print(f"small_gicp skipped ({exc})")
        small_gicp = None
    else:
        t0 = time.perf_counter()
        st = small_gicp.PointCloud(tgt)
        ss = small_gicp.PointCloud(src)
        tree = small_gicp.KdTree(st, num_threads=args.threads)
        small_gicp.estimate_covariances(st, tree, num_neighbors=16, num_threads=args.threads)
        stree = small_gicp.KdTree(ss, num_threads=args.threads)
        small_gicp.estimate_covariances(ss, stree, num_neighbors=16, num_threads=args.threads)
        t1 = time.perf_counter()
        res = small_gicp.align(
            st,
            ss,
            tree,
            init,
            registration_type="GICP",
            max_correspondence_distance=0.2,
            num_threads=args.threads,
            max_iterations=100,
            rotation_epsilon=1e-6,
            translation_epsilon=1e-6,
        )
        t2 = time.perf_counter()
        rows.append(("small_gicp GICP", t1 - t0, t2 - t1, res.iterations, *pose_error(res.T_target_source, truth, at)))

    base_reg, base_all = rows[0][2], rows[0][1] + rows[0][2]
    print(
        f"\n{'tool':36s} {'prep s':>7s} {'reg s':>7s} {'iters':>5s} {'rot °':>9s} {'trans mm':>9s} "
        f"{'reg / troughscan':>17s} {'prep+reg / troughscan':>22s}"
    )
    for name, prep, reg_s, it, rot, tr in rows:
        print(
            f"{name:36s} {prep:7.2f} {reg_s:7.2f} {it:5d} {rot:9.5f} {tr:9.3f} {reg_s / base_reg:17.2f} "
            f"{(prep + reg_s) / base_all:22.2f}"
        )

    # KD-tree: build on the target, 1M nearest-neighbour queries of the source placed by the true
    # pose (what ICP asks near convergence), within 0.2 m
    from troughscan.geometry.transforms import apply

    print(f"\n{'KD-tree':24s} {'build s':>8s} {'query s':>8s} {'queries/s':>10s}")
    q = apply(truth, src)
    t0 = time.perf_counter()
    kt = KdTree(tgt)
    t1 = time.perf_counter()
    kt.query(q, max_distance=0.2)
    t2 = time.perf_counter()
    print(f"{'troughscan':24s} {t1 - t0:8.3f} {t2 - t1:8.3f} {len(q) / (t2 - t1):10.3g}")
    if small_gicp is not None:
        t0 = time.perf_counter()
        st = small_gicp.PointCloud(tgt)
        tree = small_gicp.KdTree(st, num_threads=args.threads)
        t1 = time.perf_counter()
        tree.batch_nearest_neighbor_search(q, num_threads=args.threads)
        t2 = time.perf_counter()
        print(f"{'small_gicp':24s} {t1 - t0:8.3f} {t2 - t1:8.3f} {len(q) / (t2 - t1):10.3g}")
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    ct = cKDTree(tgt)
    t1 = time.perf_counter()
    ct.query(q, distance_upper_bound=0.2, workers=args.threads)
    t2 = time.perf_counter()
    print(f"{'scipy cKDTree':24s} {t1 - t0:8.3f} {t2 - t1:8.3f} {len(q) / (t2 - t1):10.3g}")

    if args.campaign:
        from troughscan.collector.model import Collector

        sim = simulate_campaign(seed=args.seed, stations=list(range(args.campaign)))
        from troughscan.registration.register import collector_region, register_scans

        t0 = time.perf_counter()
        rg = register_scans(
            sim.scans, reference=1, residual_region=collector_region(Collector.paper_prototype().to_dict())
        )
        dt = time.perf_counter() - t0
        ref = sim.scans[1].truth.T_world_scan
        errs = [
            pose_error(rg.T_reference_scan(k), invert(ref) @ s.truth.T_world_scan, s.points[::50].mean(axis=0))
            for k, s in enumerate(sim.scans)
        ]
        print(
            f"\nregister_scans: {len(sim.scans)} scans ({sum(len(s) for s in sim.scans):,} points) in {dt:.1f} s "
            f"({', '.join(f'{k} {v:.1f}' for k, v in rg.seconds.items())}); worst pose error "
            f"{max(e[0] for e in errs):.4f}° {max(e[1] for e in errs):.3f} mm; residual σ "
            f"{min(r.sigma_mm for r in rg.residuals):.2f}–{max(r.sigma_mm for r in rg.residuals):.2f} mm "
            f"(robust {min(r.sigma_robust_mm for r in rg.residuals):.2f}–"
            f"{max(r.sigma_robust_mm for r in rg.residuals):.2f})"
        )


if __name__ == "__main__":
    main()
