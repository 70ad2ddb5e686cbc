//! Ray casting of one scanner grid against a trough-like scene: grid rasteriser vs BVH walk.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use std::f64::consts::{FRAC_PI_4, TAU};
use troughscan_core::mesh::bvh::Bvh;
use troughscan_core::mesh::raycast::RayIndex;
use troughscan_core::mesh::trough_shell;
use troughscan_core::scanner::grid_cast::{cast_grid, GridSpec};
use troughscan_core::scanner::physics::{simulate, Beam, ErrorModel, Material, Scene};

fn bench(c: &mut Criterion) {
    let mesh = trough_shell(300, 580, -6.0, 6.0); // ≈ 350k triangles
                                                  // Scanner 5 m behind the vertex, z up mapped to world y up.
    let rot = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]];
    let origin = [-5.0, 0.4, -1.0];
    let del = TAU / 5120.0;
    let spec = GridSpec {
        el_top: FRAC_PI_4,
        del,
        nrows: (2.0 * FRAC_PI_4 / del) as usize + 1,
        az0: 0.0,
        daz: del,
        ncols: 5120,
    };
    let mut g = c.benchmark_group("raycast");
    g.sample_size(10);
    g.bench_function("grid_1_8_scan", |b| b.iter(|| cast_grid(&mesh, origin, &rot, &spec).unwrap()));
    let bvh = Bvh::build(mesh.clone()).unwrap();
    let dirs: Vec<[f64; 3]> = (0..200_000)
        .map(|k| {
            let d = spec.direction(spec.nrows / 2 + (k / 1000) % 200, 1000 + k % 1000);
            [d[0], d[2], -d[1]]
        })
        .collect();
    let origins = vec![origin; dirs.len()];
    g.bench_function("bvh_200k_rays", |b| b.iter(|| bvh.cast_many(&origins, &dirs, f64::INFINITY)));
    let wide = RayIndex::new(&bvh).unwrap();
    g.bench_function("wide_200k_rays", |b| b.iter(|| wide.cast_many(&bvh, &origins, &dirs, f64::INFINITY)));
    // Incoherent: origins uniform in a box around the shell, directions uniform on the sphere.
    // Coherent: a bundle of parallel rays (the sun's, 10 mrad off the axis) from a 6 × 12 m plane
    // in front of the aperture, in scan-line order.
    let (inc_o, inc_d) = incoherent(200_000);
    g.bench_function("bvh_incoherent_200k", |b| b.iter(|| bvh.cast_many(&inc_o, &inc_d, f64::INFINITY)));
    g.bench_function("wide_incoherent_200k", |b| b.iter(|| wide.cast_many(&bvh, &inc_o, &inc_d, f64::INFINITY)));
    let coh_o: Vec<[f64; 3]> = (0..200_000)
        .map(|k| [3.0, -3.0 + 6.0 * (k % 400) as f64 / 400.0, -6.0 + 12.0 * (k / 400) as f64 / 500.0])
        .collect();
    let coh_d = vec![[-1.0, 0.01, 0.002]; coh_o.len()];
    g.bench_function("bvh_coherent_200k", |b| b.iter(|| bvh.cast_many(&coh_o, &coh_d, f64::INFINITY)));
    g.bench_function("wide_coherent_200k", |b| b.iter(|| wide.cast_many(&bvh, &coh_o, &coh_d, f64::INFINITY)));
    g.bench_function("bvh_build_350k", |b| b.iter(|| Bvh::build(mesh.clone()).unwrap()));

    // Scanner physics on the cast grid (noise, angles, mixed pixels at depth edges).
    let hits = cast_grid(&bvh.mesh, origin, &rot, &spec).unwrap();
    let parts = vec![0u8; bvh.mesh.triangles.len()];
    let materials = [Material { reflectance: 0.5, noise_factor: 14.5, specular: None }];
    let scene = Scene { bvh: &bvh, rays: &wide, parts: &parts, materials: &materials };
    let model = ErrorModel {
        range_noise: true,
        noise_a: 0.124e-3,
        noise_beta: 0.325,
        quality: 4,
        range_offset: 0.0,
        angular_sigma: 3.5e-5,
        beam: Some(Beam {
            exit_diameter: 3e-3,
            divergence: 0.19e-3,
            samples: 8,
            edge_threshold: 0.02,
            modulation_wavelength: 2.4,
        }),
        specular: false,
        multipath: None,
        min_range: 0.6,
        max_range: 120.0,
        max_incidence: 85f64.to_radians(),
    };
    g.bench_function("scanner_physics_1_8_scan", |b| {
        b.iter(|| simulate(&scene, &hits, &spec, origin, &rot, &model, 1, 0, true).unwrap())
    });
    g.finish();
}

/// `n` rays from origins uniform in the box around the shell (x −1…3 m, y ±3.5 m, z ±7 m) along
/// directions uniform on the sphere (normalised Gaussian triples), from a fixed seed.
fn incoherent(n: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut s = 11u64;
    let mut uniform = move || {
        s = troughscan_core::scanner::rng::mix64(s);
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let mut o = Vec::with_capacity(n);
    let mut d = Vec::with_capacity(n);
    for _ in 0..n {
        o.push([-1.0 + 4.0 * uniform(), -3.5 + 7.0 * uniform(), -7.0 + 14.0 * uniform()]);
        let g = [0, 1, 2].map(|_| troughscan_core::scanner::rng::inverse_normal_cdf(uniform()));
        d.push(g);
    }
    (o, d)
}

criterion_group!(benches, bench);
criterion_main!(benches);
