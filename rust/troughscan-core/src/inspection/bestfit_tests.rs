//! Tests of the rigid best-fit: a known offset undone with the free slide held fixed, a cloud
//! outside the gate refused.

use super::*;
use crate::mesh::Mesh;
use crate::scanner::rng::Counter;

/// A parabolic trough x = y²/(4f) (f = 1.71 m), 4 m long, open: sliding along z is free.
fn trough() -> Mesh {
    crate::mesh::trough_shell(300, 40, -2.0, 2.0) // chordal error 0.014 mm
}

fn sample(n: u64, seed: u64) -> Vec<V3> {
    let rng = Counter::new(seed, 0);
    (0..n)
        .map(|k| {
            let y = -2.8 + 5.6 * rng.uniform(k, 0);
            let z = -1.9 + 3.8 * rng.uniform(k, 1);
            [y * y / (4.0 * 1.71) + 0.001 * rng.normal(k, 2), y, z]
        })
        .collect()
}

#[test]
fn undoes_a_rigid_offset_and_holds_the_free_slide_fixed() {
    let idx = ClosestIndex::from_mesh(trough()).unwrap();
    let truth = sample(20000, 4);
    // Move the cloud: rotate 0.3° about x and y, shift by (2, -3, 0) cm.
    let th = 0.3f64.to_radians();
    let r = Rigid { r: rodrigues([th, th, 0.0]), t: [0.02, -0.03, 0.0] };
    let cloud: Vec<V3> = truth.iter().map(|&p| r.apply(p)).collect();
    let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let fit = BestFit::new(&idx, &cloud, eye, BestFitParams::default()).unwrap();
    let res = fit.run().unwrap();
    assert!(res.converged);
    // Sliding along z is free on an open cylinder: it must be reported and held fixed.
    assert_eq!(res.fixed_directions.len(), 1);
    assert!(res.fixed_directions[0][5].abs() > 0.99);
    let t = res.transform;
    for (p, q) in cloud.iter().zip(&truth) {
        let m = [0, 1, 2].map(|i| t[i][0] * p[0] + t[i][1] * p[1] + t[i][2] * p[2] + t[i][3]);
        // x and y are recovered; z may slide by the (fixed) amount it started with, 0 here
        // up to the rotation's z component.
        assert!((m[0] - q[0]).abs() < 2e-4 && (m[1] - q[1]).abs() < 2e-4, "{m:?} vs {q:?}");
    }
}

/// The coarse stage (every 8th point in Morton order, then every point from the subsample's pose and
/// triangles) lands on the fit of every point: the same transform to within the tolerance's effect.
#[test]
fn coarse_to_fine_lands_on_the_fit_of_every_point() {
    let idx = ClosestIndex::from_mesh(trough()).unwrap();
    let truth = sample(40000, 7);
    let th = 0.2f64.to_radians();
    let r = Rigid { r: rodrigues([th, -th, 0.5 * th]), t: [0.015, 0.02, 0.0] };
    let cloud: Vec<V3> = truth.iter().map(|&p| r.apply(p)).collect();
    let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let plain = BestFit::new(&idx, &cloud, eye, BestFitParams::default()).unwrap().run().unwrap();
    let params = BestFitParams { coarse_stride: 8, coarse_tolerance: 1e-4, ..BestFitParams::default() };
    let coarse = BestFit::new(&idx, &cloud, eye, params).unwrap().run().unwrap();
    assert!(plain.converged && coarse.converged);
    assert_eq!(plain.coarse_iterations, 0);
    assert!(coarse.coarse_iterations > 0);
    assert_eq!(coarse.history.last().map(|h| h.exact), Some(true));
    let apply =
        |t: &[[f64; 4]; 4], p: V3| [0, 1, 2].map(|i| t[i][0] * p[0] + t[i][1] * p[1] + t[i][2] * p[2] + t[i][3]);
    // x and y agree; z slides freely on the open trough (held fixed, so path-dependent).
    for p in cloud.iter().step_by(97) {
        let (a, b) = (apply(&plain.transform, *p), apply(&coarse.transform, *p));
        assert!((a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5, "{a:?} vs {b:?}");
    }
    for (a, b) in plain.points.iter().zip(&coarse.points) {
        assert_eq!(a.found(), b.found());
        assert!(!a.found() || (a.signed_distance - b.signed_distance).abs() < 1e-5);
    }
    assert!(BestFit::new(&idx, &cloud, eye, BestFitParams { coarse_stride: 0, ..params }).is_err());
}

/// Stopped before converging, with no exact pass on every point, the normal matrix is still that of
/// every point at the final transform (the last exact pass, made by `finish`), not the subsample's.
#[test]
fn an_unconverged_coarse_to_fine_fit_reports_the_normal_matrix_of_every_point() {
    let idx = ClosestIndex::from_mesh(trough()).unwrap();
    let truth = sample(40000, 8);
    let r = Rigid { r: rodrigues([0.002, -0.003, 0.001]), t: [0.01, 0.012, 0.0] };
    let cloud: Vec<V3> = truth.iter().map(|&p| r.apply(p)).collect();
    let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let params = BestFitParams { coarse_stride: 8, max_iterations: 2, ..BestFitParams::default() };
    let short = BestFit::new(&idx, &cloud, eye, params).unwrap().run().unwrap();
    assert!(!short.converged && short.history.iter().all(|h| !h.exact));
    let full = BestFit::new(&idx, &cloud, eye, BestFitParams::default()).unwrap().run().unwrap();
    let trace = |m: &[[f64; 6]; 6]| (0..6).map(|i| m[i][i]).sum::<f64>();
    let ratio = trace(&short.normal_matrix) / trace(&full.normal_matrix);
    assert!((ratio - 1.0).abs() < 0.01, "{ratio}");
}

#[test]
fn no_point_within_the_gate_is_an_error() {
    let idx = ClosestIndex::from_mesh(trough()).unwrap();
    let cloud: Vec<V3> = sample(100, 1).into_iter().map(|p| add(p, [5.0, 0.0, 0.0])).collect();
    let eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let err = BestFit::new(&idx, &cloud, eye, BestFitParams::default()).unwrap().run().err().unwrap();
    assert!(matches!(&err, CoreError::InvalidInput { arg: "cloud", msg } if msg.contains("gate")), "{err:?}");
}
