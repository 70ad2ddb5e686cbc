//! Closest points of 200k points near a trough-like shell (≈ 140k triangles), exact and bounded,
//! and one surface walk per point (what the best-fit iterations do between exact searches).

use criterion::{criterion_group, criterion_main, Criterion};
use troughscan_core::closest::ClosestIndex;
use troughscan_core::mesh::Mesh;
use troughscan_core::rng::Counter;

/// A parabolic shell x = y²/(4f), 12 m long, `ny × nz` quads.
fn trough(ny: usize, nz: usize) -> Mesh {
    let f = 1.71;
    let mut v = Vec::new();
    for j in 0..=nz {
        for i in 0..=ny {
            let y = -2.885 + 5.77 * i as f64 / ny as f64;
            let z = -6.0 + 12.0 * j as f64 / nz as f64;
            v.push([y * y / (4.0 * f), y, z]);
        }
    }
    let mut t = Vec::new();
    let w = (ny + 1) as u32;
    for j in 0..nz as u32 {
        for i in 0..ny as u32 {
            let a = j * w + i;
            t.push([a, a + 1, a + w + 1]);
            t.push([a, a + w + 1, a + w]);
        }
    }
    Mesh::new(v, t).unwrap()
}

fn bench(c: &mut Criterion) {
    let idx = ClosestIndex::from_mesh(trough(290, 240)).unwrap();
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
    g.bench_function("morton_order_200k", |b| b.iter(|| troughscan_core::closest::morton_order(&pts)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
