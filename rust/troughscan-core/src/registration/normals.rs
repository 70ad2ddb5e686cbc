//! Surface normals by principal component analysis of a point's neighbourhood.
//!
//! The normal is the eigenvector of the smallest eigenvalue of the neighbourhood covariance; the
//! sign is chosen so that the normal faces a viewpoint (the scanner centre: a scanned surface is
//! always seen from its front). The neighbourhood comes either from a [`KdTree`] (any cloud) or
//! from the scanner's row/column grid ([`crate::registration::scan_grid`], much faster on a raw scan).

use rayon::prelude::*;

use crate::geom::{cross, dot, norm, scale, sub, V3};
use crate::registration::kdtree::{KdTree, QUERY_CHUNK};

/// Normal, surface variation `λ_min / (λ0 + λ1 + λ2)` (0 on a plane, 1/3 for isotropic noise)
/// and `offset`: signed distance along the normal from the point to its neighbourhood's
/// least-squares plane (the local surface the point's noise scatters about).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PcaNormal {
    pub normal: V3,
    pub variation: f64,
    pub offset: f64,
}

impl Default for PcaNormal {
    fn default() -> Self {
        PcaNormal { normal: [0.0; 3], variation: f64::NAN, offset: 0.0 }
    }
}

/// Unit eigenvector of the smallest eigenvalue of the symmetric 3×3 matrix
/// `[[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]`, and the three eigenvalues' sum and
/// minimum. Closed form (trigonometric eigenvalues, eigenvector from cross products of the rows of
/// `A − λI`), with a Jacobi fallback for (near-)repeated eigenvalues.
pub fn smallest_eigenvector(c: [f64; 6]) -> (V3, f64, f64) {
    let [a00, a01, a02, a11, a12, a22] = c;
    let tr = a00 + a11 + a22;
    let q = tr / 3.0;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let b00 = a00 - q;
    let b11 = a11 - q;
    let b22 = a22 - q;
    let p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if !(p > 0.0) {
        return ([0.0, 0.0, 1.0], tr, q);
    }
    let det_b = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02);
    let r = (det_b / (2.0 * p * p * p)).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let l_max = q + 2.0 * p * phi.cos();
    let l_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let rows = [[a00 - l_min, a01, a02], [a01, a11 - l_min, a12], [a02, a12, a22 - l_min]];
    let cands = [cross(rows[0], rows[1]), cross(rows[0], rows[2]), cross(rows[1], rows[2])];
    let (mut best, mut best_n2) = (cands[0], dot(cands[0], cands[0]));
    for v in &cands[1..] {
        let n2 = dot(*v, *v);
        if n2 > best_n2 {
            best = *v;
            best_n2 = n2;
        }
    }
    // A well-separated smallest eigenvalue gives a cross product of size ~ (λ_mid − λ_min)·(λ_max − λ_min).
    let mid = tr - l_max - l_min;
    let gap = (mid - l_min) * (l_max - l_min);
    if best_n2 > 0.0 && best_n2.sqrt() > 1e-6 * gap.abs().max(f64::MIN_POSITIVE) && gap > 1e-12 * p * p {
        return (scale(best, 1.0 / best_n2.sqrt()), tr, l_min.max(0.0));
    }
    let m = nalgebra::Matrix3::new(a00, a01, a02, a01, a11, a12, a02, a12, a22);
    let e = nalgebra::SymmetricEigen::new(m);
    let (mut k, mut lk) = (0, e.eigenvalues[0]);
    for i in 1..3 {
        if e.eigenvalues[i] < lk {
            k = i;
            lk = e.eigenvalues[i];
        }
    }
    let v = e.eigenvectors.column(k);
    ([v[0], v[1], v[2]], tr, lk.max(0.0))
}

/// PCA normal of `neighbours` (at least 3 points), facing `viewpoint` when given.
pub fn pca_normal(neighbours: impl Iterator<Item = V3> + Clone, viewpoint: Option<V3>, at: V3) -> Option<PcaNormal> {
    // Centre on the query point first (site coordinates), then on the neighbourhood mean.
    let mut n = 0usize;
    let mut s = [0.0; 3];
    for p in neighbours.clone() {
        let d = sub(p, at);
        s = [s[0] + d[0], s[1] + d[1], s[2] + d[2]];
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let m = scale(s, 1.0 / n as f64);
    let mut c = [0.0; 6];
    for p in neighbours {
        let d = sub(sub(p, at), m);
        c[0] += d[0] * d[0];
        c[1] += d[0] * d[1];
        c[2] += d[0] * d[2];
        c[3] += d[1] * d[1];
        c[4] += d[1] * d[2];
        c[5] += d[2] * d[2];
    }
    let (mut normal, tr, l_min) = smallest_eigenvector(c);
    if !(tr > 0.0) || !(norm(normal) > 0.5) {
        return None;
    }
    if let Some(v) = viewpoint {
        if dot(normal, sub(v, at)) < 0.0 {
            normal = scale(normal, -1.0);
        }
    }
    Some(PcaNormal { normal, variation: l_min / tr, offset: dot(normal, m) })
}

/// Normals of every point of `points` from its `k` nearest neighbours in `tree` (built on the
/// same points) within `max_radius` (`k` is taken as at least 3 and at most the number of points); `[0, 0, 0]` where fewer than 3 neighbours are found.
/// The points are visited in the tree's leaf order (neighbouring queries touch neighbouring
/// memory), and the results scattered back to the input order.
pub fn knn_normals(tree: &KdTree, points: &[V3], k: usize, max_radius: f64, viewpoint: Option<V3>) -> Vec<PcaNormal> {
    // At most every point of the tree: a larger k can mean nothing more (and must not size a
    // buffer from it).
    let k = k.max(3).min(tree.len());
    let max_d2 = max_radius * max_radius;
    let n = points.len().min(tree.len());
    let by_slot: Vec<PcaNormal> = (0..n)
        .into_par_iter()
        .chunks(QUERY_CHUNK)
        .flat_map_iter(|slots| {
            let mut buf = Vec::with_capacity(k);
            let mut nb: Vec<V3> = Vec::with_capacity(k);
            slots
                .into_iter()
                .map(|s| {
                    tree.knn(tree.slot_point(s), k, max_d2, &mut buf);
                    nb.clear();
                    nb.extend(buf.iter().map(|&(_, i)| points[i as usize]));
                    pca_normal(nb.iter().copied(), viewpoint, points[tree.original_index(s) as usize])
                        .unwrap_or_default()
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let mut out = vec![PcaNormal::default(); points.len()];
    for (s, v) in by_slot.into_iter().enumerate() {
        out[tree.original_index(s) as usize] = v;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scanner::rng::Counter;

    #[test]
    fn eigenvector_of_known_matrices() {
        // Diagonal, repeated, rotated.
        let (v, _, l) = smallest_eigenvector([3.0, 0.0, 0.0, 2.0, 0.0, 1.0]);
        assert!((v[2].abs() - 1.0).abs() < 1e-12 && (l - 1.0).abs() < 1e-12);
        let (v, _, l) = smallest_eigenvector([1.0, 0.0, 0.0, 1.0, 0.0, 1e-9]);
        assert!((v[2].abs() - 1.0).abs() < 1e-9 && l < 1e-8);
        let (v, _, _) = smallest_eigenvector([2.0, 0.0, 0.0, 2.0, 0.0, 2.0]);
        assert!((norm(v) - 1.0).abs() < 1e-12);
        // Plane with normal (1, 2, 2)/3 sampled randomly.
        let nrm = [1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0];
        let u = [2.0 / 3.0, 1.0 / 3.0, -2.0 / 3.0];
        let w = cross(nrm, u);
        let rng = Counter::new(7, 0);
        let pts: Vec<V3> = (0..200)
            .map(|i| {
                let a = rng.uniform(i, 0) - 0.5;
                let b = rng.uniform(i, 1) - 0.5;
                [1e6 + a * u[0] + b * w[0], 2e6 + a * u[1] + b * w[1], a * u[2] + b * w[2]]
            })
            .collect();
        let at = pts[0];
        let r = pca_normal(pts.iter().copied(), Some([at[0] - 10.0, at[1] - 10.0, at[2] - 10.0]), at).unwrap();
        assert!((dot(r.normal, nrm) + 1.0).abs() < 1e-9, "{:?}", r.normal);
        assert!(r.variation < 1e-12);
    }
}
