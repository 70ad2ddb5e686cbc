//! KD-tree build and query, one ICP iteration (point-to-plane normal equations) on ~1M points with
//! KD-tree and with projective (scan-grid) association, and the grid target's preparation.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use troughscan_core::geom::morton::morton_sorted;
use troughscan_core::geom::{Rigid, V3};
use troughscan_core::registration::icp::{normal_equations, Kernel, Method};
use troughscan_core::registration::kdtree::KdTree;
use troughscan_core::registration::normals::knn_normals;
use troughscan_core::registration::target::{Association, Target};
use troughscan_core::scanner::rng::Counter;

/// A scan of a closed box room (walls at ±6 m, floor and ceiling at −2/+4 m) from the origin on a
/// `rows × cols` (elevation, azimuth) grid, 2 mm range noise: points, rows, columns.
fn grid_scene(rows: usize, cols: usize, seed: u64) -> (Vec<V3>, Vec<i32>, Vec<i32>) {
    let r = Counter::new(seed, 0);
    let (mut p, mut rr, mut cc) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..rows {
        let el = 1.2 - 2.2 * i as f64 / rows as f64;
        for j in 0..cols {
            let az = std::f64::consts::TAU * j as f64 / cols as f64;
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let bound = [6.0, 6.0, if d[2] > 0.0 { 4.0 } else { 2.0 }];
            let t = (0..3).filter(|&k| d[k] != 0.0).map(|k| bound[k] / d[k].abs()).fold(f64::INFINITY, f64::min);
            let t = t + 0.002 * r.normal((i * cols + j) as u64, 0);
            p.push([t * d[0], t * d[1], t * d[2]]);
            rr.push(i as i32);
            cc.push(j as i32);
        }
    }
    (p, rr, cc)
}

/// A room-like cloud: floor, walls and a parabolic shell, noisy.
fn scene(n: usize, seed: u64) -> Vec<V3> {
    let r = Counter::new(seed, 0);
    (0..n as u64)
        .map(|i| {
            let a = r.uniform(i, 0);
            let b = r.uniform(i, 1);
            let e = 0.002 * r.normal(i, 2);
            match i % 4 {
                0 => [20.0 * a - 10.0, -3.2 + e, 20.0 * b - 10.0],
                1 => [-9.0 + e, 8.0 * a - 3.2, 20.0 * b - 10.0],
                2 => [15.0 * a - 9.0, 8.0 * b - 3.2, -10.0 + e],
                _ => {
                    let y = 5.77 * a - 2.885;
                    [y * y / (4.0 * 1.71) + e, y, 12.0 * b - 6.0]
                }
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let tgt = scene(1_000_000, 1);
    // ICP visits its source along a Morton curve (Icp::new); do the same here.
    let src = morton_sorted(&scene(1_000_000, 2));
    let mut g = c.benchmark_group("kdtree_icp");
    g.sample_size(10);
    g.bench_function("kdtree_build_1M", |b| b.iter(|| KdTree::build(&tgt).expect("tree")));
    let tree = Arc::new(KdTree::build(&tgt).expect("tree"));
    g.bench_function("kdtree_query_1M_k1", |b| b.iter(|| tree.query_many(&src, 1, 0.2).expect("query")));
    let normals: Vec<V3> = knn_normals(&tree, &tgt, 10, 0.5, None).into_iter().map(|n| n.normal).collect();
    let target = Target::new(tree.clone(), Some(&normals), None).expect("target");
    let m = Rigid::exp(&[0.001, 0.0, 0.002, 0.01, -0.01, 0.0]);
    g.bench_function("icp_iteration_point_to_plane_1M", |b| {
        b.iter(|| {
            normal_equations(&src, &m, &target, Method::PointToPlane, 0.2, Kernel::Tukey, None, Association::KdTree)
        })
    });
    // A 1M-point scan as a gridded target: thinning, grid normals and the grid index; then one
    // iteration of 1M source points (the same scan moved slightly) associated on the grid.
    let (gp, gr, gc) = grid_scene(800, 1280, 3);
    g.bench_function("grid_target_prepare_1M", |b| {
        b.iter(|| Target::from_scan_grid(&gp, &gr, &gc, 800, 1280, Some(true), 1, 1, 0.05, 1).expect("grid target"))
    });
    let (grid_target, _) =
        Target::from_scan_grid(&gp, &gr, &gc, 800, 1280, Some(true), 1, 1, 0.05, 1).expect("grid target");
    let gsrc = morton_sorted(&gp);
    g.bench_function("icp_iteration_point_to_plane_grid_1M", |b| {
        b.iter(|| {
            normal_equations(&gsrc, &m, &grid_target, Method::PointToPlane, 0.2, Kernel::Tukey, None, Association::Grid)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
