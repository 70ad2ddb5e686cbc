//! Kabsch / Umeyama: the rigid (or similarity) transform of picked point pairs, the paper's manual
//! pre-alignment of two scans.

use super::{dot, mean, sub, Rigid, M3, V3};
use crate::error::CoreError;

/// Least-squares rigid (or similarity, `with_scale`) transform mapping `source[i]` onto
/// `target[i]` (Kabsch / Umeyama), computed about the two centroids. Returns the transform and
/// the scale factor (1 without scale).
pub fn align_point_pairs(source: &[V3], target: &[V3], with_scale: bool) -> Result<(Rigid, f64), CoreError> {
    if source.len() != target.len() {
        return Err(CoreError::invalid(
            "target_points",
            format!("{} target points for {} source points", target.len(), source.len()),
        ));
    }
    if source.len() < 3 {
        return Err(CoreError::invalid("source_points", format!("need at least 3 pairs, got {}", source.len())));
    }
    let (cs, ct) = (mean(source), mean(target));
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    let mut var_s = 0.0;
    for (a, b) in source.iter().zip(target) {
        let x = sub(*a, cs);
        let y = sub(*b, ct);
        var_s += dot(x, x);
        for i in 0..3 {
            for j in 0..3 {
                cov[(i, j)] += y[i] * x[j];
            }
        }
    }
    let n = source.len() as f64;
    cov /= n;
    var_s /= n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(CoreError::invalid("source_points", "SVD failed"));
    };
    let sv = svd.singular_values;
    // Rank: the pairs must not be collinear.
    if !(sv[1] > 1e-12 * sv[0].max(f64::MIN_POSITIVE)) {
        return Err(CoreError::invalid(
            "source_points",
            "points are collinear or coincident: the rotation is undetermined",
        ));
    }
    let d = if (u * vt).determinant() < 0.0 { -1.0 } else { 1.0 };
    let s_mat = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d));
    let rm = u * s_mat * vt;
    let scale = if with_scale { (sv[0] + sv[1] + d * sv[2]) / var_s } else { 1.0 };
    let r: M3 = [
        [rm[(0, 0)], rm[(0, 1)], rm[(0, 2)]],
        [rm[(1, 0)], rm[(1, 1)], rm[(1, 2)]],
        [rm[(2, 0)], rm[(2, 1)], rm[(2, 2)]],
    ];
    let rot = Rigid { r, t: [0.0; 3] };
    let rc = rot.apply(cs);
    let t = sub(ct, [scale * rc[0], scale * rc[1], scale * rc[2]]);
    Ok((Rigid { r, t }, scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::add;
    use crate::scanner::rng::Counter;

    fn cloud(n: u64, seed: u64) -> Vec<V3> {
        let rng = Counter::new(seed, 0);
        (0..n).map(|i| [2.0 * rng.uniform(i, 0), 2.0 * rng.uniform(i, 1), 2.0 * rng.uniform(i, 2)]).collect()
    }

    #[test]
    fn kabsch_and_umeyama() {
        let src = cloud(50, 5);
        let truth = Rigid::exp(&[0.3, -0.2, 0.9, 1.0, 2.0, -3.0]);
        for &s in &[1.0, 1.7] {
            let tgt: Vec<V3> = src
                .iter()
                .map(|p| {
                    let q = truth.rotate(*p);
                    add([s * q[0], s * q[1], s * q[2]], truth.t)
                })
                .collect();
            let (got, scale) = align_point_pairs(&src, &tgt, s != 1.0).unwrap();
            assert!((scale - s).abs() < 1e-10);
            for i in 0..3 {
                assert!((got.t[i] - truth.t[i]).abs() < 1e-9);
                for j in 0..3 {
                    assert!((got.r[i][j] - truth.r[i][j]).abs() < 1e-10);
                }
            }
        }
        assert!(align_point_pairs(&src[..2], &src[..2], false).is_err());
        let line: Vec<V3> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert!(align_point_pairs(&line, &line, false).is_err());
    }
}
