//! The surface model's kernels at the sizes of the paper's cloud: binning 1 M points (of the 9 M)
//! into 3 cm cells with the in-cell rejection; the separable Gram of the default basis over the
//! module's cells; one evidence evaluation (Cholesky, triangular inverse, gradient), one with the
//! Fisher information (a step of the hyperparameter search) and the grid
//! variance on the 5 cm output grid.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use faer::Mat;
use troughscan_core::scanner::rng::Counter;
use troughscan_core::surface::bins::{bin_deviation, CellGrid};
use troughscan_core::surface::hsgp::{evidence, evidence_fisher, posterior, separable_gram, separable_variance};

/// Laplacian eigenfunctions of `[-half, half]`, `m` of them, at `n` cell centres of the data range.
fn sine_basis(n: usize, m: usize, range: f64, half: f64) -> Mat<f64> {
    Mat::from_fn(n, m, |i, k| {
        let x = -range + 2.0 * range * (i as f64 + 0.5) / n as f64;
        let w = std::f64::consts::PI * (k + 1) as f64 / (2.0 * half);
        (w * (x + half)).sin() / half.sqrt()
    })
}

fn bench(c: &mut Criterion) {
    let f = 1.71;
    let rng = Counter::new(7, 0);
    let pts: Vec<[f64; 3]> = (0..1_000_000u64)
        .map(|k| {
            let y = -2.885 + 5.77 * rng.uniform(k, 0);
            let z = -6.0 + 12.0 * rng.uniform(k, 1);
            [y * y / (4.0 * f) + 0.003 * rng.normal(k, 2), y, z]
        })
        .collect();
    let grid = CellGrid { y0: -2.885, dy: 0.03, ny: 193, z0: -6.0, dz: 0.03, nz: 400 };
    let (a, b) = (32, 62);
    let py = sine_basis(grid.ny, a, 2.885, 1.3 * 2.885);
    let pz = sine_basis(grid.nz, b, 6.0, 1.3 * 6.0);
    let n = grid.ny * grid.nz;
    let w: Vec<f64> = (0..n).map(|c| 100.0 + (c % 7) as f64).collect();
    let v: Vec<f64> = (0..n).map(|c| 1e-3 * (c as f64 * 0.01).sin()).collect();
    let (g0, r0, q0) = separable_gram(py.as_ref(), pz.as_ref(), &w, &v).unwrap();
    let prior: Vec<f64> = (0..a * b).map(|k| 1e-6 / (1.0 + k as f64)).collect();
    let out_y = sine_basis(117, a, 2.885, 1.3 * 2.885);
    let out_z = sine_basis(241, b, 6.0, 1.3 * 6.0);
    let post = posterior(g0.as_ref(), &r0, &prior, 9e-6).unwrap();

    let mut grp = c.benchmark_group("surface");
    grp.sample_size(10);
    grp.bench_function("bin_1M_points_3cm", |bch| {
        bch.iter(|| bin_deviation(&pts, f, 0.0016, &grid, 0.1, 3.0).unwrap())
    });
    grp.bench_function("gram_32x62_basis_77k_cells", |bch| {
        bch.iter(|| separable_gram(py.as_ref(), pz.as_ref(), &w, &v).unwrap())
    });
    grp.bench_function("evidence_1984", |bch| {
        bch.iter(|| evidence(g0.as_ref(), &r0, q0, n, 0.0, &prior, 9e-6).unwrap())
    });
    // the Fisher information in six kernel parameters and the noise (one step of the search)
    let jac = Mat::<f64>::from_fn(6, a * b, |j, k| prior[k] * ((j * 7 + k) as f64 * 0.01).cos());
    grp.bench_function("evidence_fisher_1984_6_parameters", |bch| {
        bch.iter(|| evidence_fisher(g0.as_ref(), &r0, q0, n, 0.0, &prior, 9e-6, jac.as_ref()).unwrap())
    });
    grp.bench_function("grid_variance_117x241", |bch| {
        bch.iter(|| separable_variance(post.inv_factor.as_ref(), out_y.as_ref(), out_z.as_ref()).unwrap())
    });
    grp.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
