//! KD-tree build and query, one ICP iteration (point-to-plane normal equations) on ~1M points.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use troughscan_core::geom::V3;
use troughscan_core::icp::{morton_sorted, normal_equations, Association, Kernel, Method, Rigid, Target};
use troughscan_core::kdtree::KdTree;
use troughscan_core::normals::knn_normals;
use troughscan_core::rng::Counter;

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
    let src = morton_sorted(scene(1_000_000, 2));
    let mut g = c.benchmark_group("kdtree_icp");
    g.sample_size(10);
    g.bench_function("kdtree_build_1M", |b| b.iter(|| KdTree::build(&tgt).expect("tree")));
    let tree = Arc::new(KdTree::build(&tgt).expect("tree"));
    g.bench_function("kdtree_query_1M_k1", |b| b.iter(|| tree.query_many(&src, 1, 0.2).expect("query")));
    let normals: Vec<V3> = knn_normals(&tree, &tgt, 10, 0.5, None).into_iter().map(|n| n.normal).collect();
    let target = Target::new(tree.clone(), Some(&normals), None).expect("target");
    let m = Rigid::exp(&[0.001, 0.0, 0.002, 0.01, -0.01, 0.0]);
    g.bench_function("icp_iteration_point_to_plane_1M", |b| {
        b.iter(|| normal_equations(&src, &m, &target, Method::PointToPlane, 0.2, Kernel::Tukey, None, Association::KdTree))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
