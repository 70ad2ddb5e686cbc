//! M3C2 cylinder statistics of a 2M-point trough-like cloud at 25k core points on the design
//! surface (radius 5 cm, half depth 5 cm; the demo's density), binning included.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use troughscan_core::compare::cylinders::cylinder_stats;
use troughscan_core::scanner::rng::Counter;

fn bench(c: &mut Criterion) {
    let f = 1.71;
    let rng = Counter::new(7, 0);
    // 2M points over 5.77 m × 2.4 m: about the demo's 1.3e5 points/m².
    let pts: Vec<[f64; 3]> = (0..2_000_000u64)
        .map(|k| {
            let y = -2.885 + 5.77 * rng.uniform(k, 0);
            let z = -1.2 + 2.4 * rng.uniform(k, 1);
            [y * y / (4.0 * f) + 0.003 * rng.normal(k, 2), y, z]
        })
        .collect();
    let (mut cores, mut normals) = (Vec::new(), Vec::new());
    for i in 0..231 {
        for j in 0..97 {
            let y = -2.875 + 0.025 * i as f64;
            let z = -1.2 + 0.025 * j as f64;
            let w = -y / (2.0 * f);
            let s = (1.0 + w * w).sqrt();
            cores.push([y * y / (4.0 * f), y, z]);
            normals.push([1.0 / s, w / s, 0.0]);
        }
    }
    let mut g = c.benchmark_group("compare");
    g.sample_size(10);
    g.bench_function("cylinders_2M_points_22k_cores", |b| {
        b.iter(|| cylinder_stats(&pts, &cores, &normals, 0.05, 0.05).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
