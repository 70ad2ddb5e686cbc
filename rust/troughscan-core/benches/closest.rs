//! Closest points of 200k points near a trough-like shell (≈ 140k triangles), exact and bounded,
//! the Morton order, and the rigid best-fit of 1 M points with 3 mm noise moved by a few
//! centimetres, coarse to fine (every 4th point first), to convergence.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use troughscan_core::geom::rigid::rodrigues;
use troughscan_core::geom::Rigid;
use troughscan_core::inspection::bestfit::{BestFit, BestFitParams};
use troughscan_core::mesh::closest::ClosestIndex;
use troughscan_core::mesh::trough_shell;
use troughscan_core::scanner::rng::Counter;

fn bench(c: &mut Criterion) {
    let idx = ClosestIndex::from_mesh(trough_shell(290, 240, -6.0, 6.0)).unwrap();
    let rng = Counter::new(5, 0);
    let pts: Vec<[f64; 3]> = (0..200_000u64)
        .map(|k| {
            let y = -2.885 + 5.77 * rng.uniform(k, 0);
            let z = -6.0 + 12.0 * rng.uniform(k, 1);
            [y * y / (4.0 * 1.71) + 0.02 * rng.normal(k, 2), y + 0.02 * rng.normal(k, 3), z + 0.02 * rng.normal(k, 4)]
        })
        .collect();
    let mut g = c.benchmark_group("closest");
    g.sample_size(10);
    g.bench_function("exact_200k", |b| b.iter(|| idx.closest_many(&pts, f64::INFINITY).unwrap()));
    g.bench_function("gated_200k", |b| b.iter(|| idx.closest_many(&pts, 0.2).unwrap()));
    g.bench_function("morton_order_200k", |b| b.iter(|| troughscan_core::geom::morton::morton_order(&pts)));
    let cloud: Vec<[f64; 3]> = {
        let moved = Rigid { r: rodrigues([0.003, -0.002, 0.004]), t: [0.02, -0.015, 0.01] };
        (0..1_000_000u64)
            .map(|k| {
                let y = -2.885 + 5.77 * rng.uniform(k, 5);
                let z = -6.0 + 12.0 * rng.uniform(k, 6);
                moved.apply([y * y / (4.0 * 1.71) + 0.003 * rng.normal(k, 7), y, z])
            })
            .collect()
    };
    let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let params = BestFitParams { coarse_stride: 4, trim_sigma: 3.0, ..BestFitParams::default() };
    g.bench_function("bestfit_1M_coarse_to_fine", |b| {
        b.iter(|| BestFit::new(&idx, &cloud, eye, params).unwrap().run().unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
