//! Tests of ICP: recovery of known transforms, degenerate and disjoint inputs, grid vs KD-tree
//! association.

use super::*;
use std::sync::Arc;

use crate::geom::{dot, transpose};
use crate::registration::kdtree::KdTree;
use crate::registration::normals::knn_normals;
use crate::scanner::rng::Counter;

/// Three orthogonal planes with a bump: fully constrained.
fn corner(n: usize, seed: u64, noise: f64) -> Vec<V3> {
    let rng = Counter::new(seed, 0);
    (0..n as u64)
        .map(|i| {
            let a = 2.0 * rng.uniform(i, 0);
            let b = 2.0 * rng.uniform(i, 1);
            let e = noise * rng.normal(i, 2);
            match i % 3 {
                0 => [a, b, e + 0.1 * (a * b).sin()],
                1 => [a, e, b],
                _ => [e, a, b],
            }
        })
        .collect()
}

fn params(method: Method) -> IcpParams {
    IcpParams {
        method,
        max_correspondence_distance: 0.3,
        max_iterations: 60,
        rotation_eps: 1e-8,
        translation_eps: 1e-8,
        kernel: Kernel::Tukey,
        kernel_scale: None,
        min_correspondences: 10,
        max_translation: 3.0,
        max_rotation: 0.8,
        association: Association::KdTree,
        coarse_stride: 1,
    }
}

#[test]
fn recovers_a_known_transform() {
    let off = [3.1e5, 4.2e6, 120.0];
    let tgt: Vec<V3> = corner(20000, 1, 0.0).into_iter().map(|p| add(p, off)).collect();
    let truth = Rigid::exp(&[0.02, -0.03, 0.04, 0.05, -0.03, 0.02]);
    // Source points: target points mapped by truth⁻¹, so that truth maps them back.
    let inv = truth.inverse();
    // truth is about the world origin; express it about `off` for a realistic site pose
    let shift = |p: V3| sub(p, off);
    let map = |seed: u64| -> Vec<V3> {
        corner(20000, seed, 0.0).into_iter().map(|p| add(inv.apply(shift(add(p, off))), off)).collect()
    };
    let tree = Arc::new(KdTree::build(&tgt).unwrap());
    let nrm: Vec<V3> = knn_normals(&tree, &tgt, 10, 1.0, None).into_iter().map(|n| n.normal).collect();
    let target = Target::new(tree, Some(&nrm), None).unwrap();
    // T_target_source: p ↦ truth(p − off) + off
    let expected = Rigid { r: truth.r, t: add(sub(truth.t, truth.rotate(off)), off) };
    for method in [Method::PointToPoint, Method::PointToPlane] {
        // point-to-point needs the same samples to converge exactly; point-to-plane does not
        let src = map(if method == Method::PointToPoint { 1 } else { 2 });
        let mut icp = Icp::new(&src, &target, &Rigid::IDENTITY, params(method)).unwrap();
        let st = icp.run();
        assert!(matches!(st, Ok(Status::Converged | Status::MaxIterations)), "{method:?} {st:?}");
        let got = icp.t_target_source();
        let err_r = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| (got.r[i][j] - expected.r[i][j]).abs())
            .fold(0.0, f64::max);
        // translation error where the data are (a rotation error moves the origin, 1e6 m away)
        let err_t = norm(sub(got.apply(off), expected.apply(off)));
        // Point-to-plane on other samples of the curved bump keeps a second-order sampling
        // bias of order κ·spacing² ≈ 1e-5 m; the same samples converge to round-off.
        let tol = if method == Method::PointToPlane { 1e-5 } else { 1e-9 };
        assert!(err_r < tol && err_t < tol, "{method:?}: {err_r} rad {err_t} m after {} iterations", icp.iterations);
    }
}

#[test]
fn plane_is_degenerate_and_no_overlap_is_reported() {
    let rng = Counter::new(4, 0);
    let plane: Vec<V3> = (0..5000u64).map(|i| [rng.uniform(i, 0), rng.uniform(i, 1), 0.0]).collect();
    let tree = Arc::new(KdTree::build(&plane).unwrap());
    let nrm = vec![[0.0, 0.0, 1.0]; plane.len()];
    let target = Target::new(tree, Some(&nrm), None).unwrap();
    let mut icp = Icp::new(&plane, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
    assert!(matches!(icp.run(), Err(CoreError::NotConverged(Stopped { iterations: 1, .. }))));
    assert_eq!(icp.status, Status::Degenerate);
    let far: Vec<V3> = plane.iter().map(|p| add(*p, [0.0, 0.0, 10.0])).collect();
    let mut icp = Icp::new(&far, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
    let err = icp.run().unwrap_err();
    assert_eq!(icp.status, Status::TooFewCorrespondences);
    assert!(
        matches!(err, CoreError::NotConverged(Stopped { iterations: 1, fitness, .. }) if fitness == 0.0),
        "{err:?}"
    );
}

/// A full-turn scan of the inside of a box room from `origin` (world frame) on a grid of
/// 1° steps, rows from +60° down; points in the frame of a scanner at `origin` rotated by `r`.
fn room_scan(origin: V3, r: &Rigid, noise: f64, seed: u64) -> (Vec<V3>, Vec<i32>, Vec<i32>) {
    let (lo, hi) = ([-5.0, -4.0, -2.0], [6.0, 5.0, 3.0]);
    let rng = Counter::new(seed, 0);
    let (mut p, mut rows, mut cols) = (Vec::new(), Vec::new(), Vec::new());
    let step = 1f64.to_radians();
    for i in 0..120 {
        for j in 0..360 {
            if (i * 7 + j * 3) % 11 == 0 {
                continue; // holes, as in a subsampled scan
            }
            let (el, az) = (60f64.to_radians() - i as f64 * step, j as f64 * step);
            let d = r.rotate([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]);
            let t = (0..3)
                .map(|k| {
                    if d[k].abs() < 1e-12 {
                        f64::INFINITY
                    } else if d[k] > 0.0 {
                        (hi[k] - origin[k]) / d[k]
                    } else {
                        (lo[k] - origin[k]) / d[k]
                    }
                })
                .fold(f64::INFINITY, f64::min);
            // a bump on the floor breaks the box's symmetries
            let k = p.len() as u64;
            let t = t + noise * rng.normal(k, 0);
            let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
            // (along the beam, as a scanner measures: shortened by the bump's height / |d_z|)
            let t =
                if w[2] < lo[2] + 1e-9 { t - 0.2 * (-(w[0] - 1.0).powi(2) - w[1].powi(2)).exp() / -d[2] } else { t };
            let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
            // scanner frame: rᵀ (w − origin)
            let q = sub(w, origin);
            let rt = transpose(&r.r);
            p.push([dot(rt[0], q), dot(rt[1], q), dot(rt[2], q)]);
            rows.push(i);
            cols.push(j);
        }
    }
    (p, rows, cols)
}

#[test]
fn grid_association_agrees_with_the_kd_tree() {
    let (tp, tr, tc) = room_scan([0.0; 3], &Rigid::IDENTITY, 0.002, 1);
    let pose = Rigid::exp(&[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]);
    let origin = [1.5, -0.8, 0.3];
    let (sp, _, _) = room_scan(origin, &pose, 0.002, 2);
    let truth = Rigid { r: pose.r, t: origin };
    let tree = Arc::new(KdTree::build(&tp).unwrap());
    let g = crate::registration::scan_grid::ScanGrid::new(&tp, &tr, &tc, 120, 360, true).unwrap();
    let pn = g.normals(1, 0.05);
    let nrm: Vec<V3> = pn.iter().map(|n| n.normal).collect();
    let off: Vec<f64> = pn.iter().map(|n| n.offset).collect();
    let target = Target::new(tree, Some(&nrm), Some(&off)).unwrap().with_grid(&tr, &tc, 120, 360, true, 1).unwrap();
    let gi = target.grid().unwrap();
    let ga = gi.angles;
    assert!(
        (ga.del - 1f64.to_radians()).abs() < 1e-9 && (ga.daz - 1f64.to_radians()).abs() < 1e-9,
        "{} {}",
        ga.del,
        ga.daz
    );
    assert!((ga.el_top - 60f64.to_radians()).abs() < 1e-7 && ga.az0.abs() < 1e-7);
    let init = Rigid::exp(&[0.01, -0.005, 0.012, 0.03, -0.02, 0.02]).compose(&truth);
    let mut got = Vec::new();
    for assoc in [Association::KdTree, Association::Grid] {
        let mut p = params(Method::PointToPlane);
        p.association = assoc;
        p.rotation_eps = 1e-7;
        p.translation_eps = 1e-7;
        let mut icp = Icp::new(&sp, &target, &init, p).unwrap();
        let st = icp.run();
        assert!(matches!(st, Ok(Status::Converged)), "{assoc:?} {st:?}");
        let t = icp.t_target_source();
        // error against the truth where the data are (2 mm noise, ~40k points: ≪ 1 mm)
        let err_t = norm(sub(t.apply([2.0, 1.0, 0.0]), truth.apply([2.0, 1.0, 0.0])));
        let err_r = Rigid::rotation(transpose(&truth.r)).compose(&Rigid::rotation(t.r)).angle();
        assert!(err_t < 2e-3 && err_r < 5e-4, "{assoc:?}: {err_t} m {err_r} rad");
        assert!(icp.last.lsq.count as f64 > 0.5 * sp.len() as f64, "{assoc:?}: {} correspondences", icp.last.lsq.count);
        got.push(t);
    }
    // the two associations agree to a fraction of the noise-derived uncertainty
    let d = norm(sub(got[0].apply([2.0, 1.0, 0.0]), got[1].apply([2.0, 1.0, 0.0])));
    assert!(d < 1e-3, "grid vs kd-tree: {d} m");
    // a target without a grid: Grid falls back to the KD-tree (same result bit for bit)
    let plain = Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), Some(&off)).unwrap();
    let pass = |assoc| normal_equations(&sp, &init, &plain, Method::PointToPlane, 0.2, Kernel::Tukey, None, assoc);
    let (a, b) = (pass(Association::Grid), pass(Association::KdTree));
    assert_eq!(a.lsq.h, b.lsq.h);
    // bad grids
    assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None)
        .unwrap()
        .with_grid(&tr[1..], &tc, 120, 360, true, 1)
        .is_err());
    assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None)
        .unwrap()
        .with_grid(&tr, &tc, 100, 360, true, 1)
        .is_err());
}
