//! The intercept-factor ray tracer on the benchmark trough (5.77 m aperture, f = 1.71 m, 12 m,
//! 70 mm tube): the design parabola (closed-form intersection) and a measured-like surface
//! (Newton on the bicubic Hermite grid), pillbox and tabulated (Buie-like) suns, 1 M rays per
//! iteration.

// A benchmark panics on a broken fixture: there is no caller to report to.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use troughscan_core::optics::receiver::Receiver;
use troughscan_core::optics::sun::{sun_vector, Sunshape};
use troughscan_core::optics::surface::DeviationSurface;
use troughscan_core::optics::{chunk_count, trace, TraceSpec};

fn surface(measured: bool) -> DeviationSurface {
    let (ny, nz) = (116, 241); // 5 cm nodes
    let y: Vec<f64> = (0..ny).map(|k| -2.885 + 5.77 * k as f64 / (ny - 1) as f64).collect();
    let z: Vec<f64> = (0..nz).map(|k| -6.0 + 12.0 * k as f64 / (nz - 1) as f64).collect();
    let mut f = [vec![], vec![], vec![], vec![]];
    for &a in &y {
        for &b in &z {
            let (d, dy, dz, dyz) = if measured {
                let (s, c) = (3.0 * a).sin_cos();
                let (sz, cz) = (0.7 * b).sin_cos();
                (1e-3 * s * cz, 3e-3 * c * cz, -0.7e-3 * s * sz, -2.1e-3 * c * sz)
            } else {
                (0.0, 0.0, 0.0, 0.0)
            };
            f[0].push(d);
            f[1].push(dy);
            f[2].push(dz);
            f[3].push(dyz);
        }
    }
    DeviationSurface::new(&y, &z, 1.71, &f[0], &f[1], &f[2], &f[3]).unwrap()
}

/// A tabulated sun of the size Python passes for Buie's (a disc and a power-law aureole to 43.6 mrad,
/// 6000 points): what the sampler costs, not Buie's profile itself (its formula lives in Python).
fn aureole_table() -> Sunshape {
    let mut theta = vec![];
    let mut radiance = vec![];
    for k in 0..2000 {
        theta.push(4.65e-3 * k as f64 / 1999.0);
        radiance.push(1.0 - 0.3 * (k as f64 / 1999.0).powi(2));
    }
    for k in 0..4000 {
        let t = 4.65e-3 * (43.6f64 / 4.65).powf(k as f64 / 3999.0);
        theta.push(t);
        radiance.push(0.003 * (t / 4.65e-3).powf(-2.2));
    }
    Sunshape::tabulated(&theta, &radiance).unwrap()
}

fn spec(sunshape: Sunshape, rays: u64) -> TraceSpec {
    TraceSpec {
        sun: sun_vector(0.0, 0.0),
        sunshape,
        slope_error: 2e-3,
        specularity_error: 0.0,
        receiver: Receiver::new([1.71, 0.0, 0.0], [0.0, 0.0, 1.0], 0.035, -6.0, 6.0).unwrap(),
        shading_radius: None,
        rays,
        seed: 1,
        strips: 12,
        bands: 10,
        flux_angle_bins: 72,
        flux_axial_bins: 48,
    }
}

fn bench(c: &mut Criterion) {
    let rays = 1_000_000;
    let mut g = c.benchmark_group("optics");
    g.sample_size(10);
    g.throughput(Throughput::Elements(rays));
    for (name, measured) in [("design", false), ("measured", true)] {
        let s = surface(measured);
        for (sun, shape) in [("pillbox", Sunshape::pillbox(4.65e-3).unwrap()), ("table", aureole_table())] {
            let sp = spec(shape, rays);
            g.bench_function(format!("{name}_{sun}_1M"), |b| b.iter(|| trace(&s, &sp, 0..chunk_count(rays)).unwrap()));
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
