//! The 6×6 least-squares accumulator of the Gauss–Newton solvers (ICP and the best-fit): the
//! normal equations `Σ w JᵀJ δ = −Σ w Jᵀ r` in a twist `δ = [ω, v]`, summed row by row.
//!
//! Only the upper triangle of `h` is summed (half the work of the inner loop of every pass); it
//! is mirrored once, after the partial sums of all chunks are merged ([`Lsq6::symmetrise`]).
//! Callers merge their chunks' partial sums in a fixed order, so the result does not depend on the
//! number of threads.

use nalgebra::{Matrix6, SymmetricEigen, Vector6};

use super::M6;

/// `Σ w JᵀJ` (upper triangle until [`symmetrise`](Self::symmetrise)d), `Σ w Jᵀ r`, and the
/// statistics of the residuals ([`add_residual`](Self::add_residual): a residual may span several
/// rows, as the three of a point-to-point distance do).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Lsq6 {
    pub h: M6,
    pub g: [f64; 6],
    /// Residuals added.
    pub count: usize,
    /// Σ r² and Σ r of the residuals added (m², m).
    pub sum_r2: f64,
    pub sum_r: f64,
}

impl Lsq6 {
    pub const ZERO: Lsq6 = Lsq6 { h: [[0.0; 6]; 6], g: [0.0; 6], count: 0, sum_r2: 0.0, sum_r: 0.0 };

    /// Count residual `r` in the statistics.
    #[inline(always)]
    pub fn add_residual(&mut self, r: f64) {
        self.count += 1;
        self.sum_r2 += r * r;
        self.sum_r += r;
    }

    /// Add the row `j` with residual `r` and weight `w`.
    #[inline(always)]
    pub fn add_row(&mut self, j: &[f64; 6], r: f64, w: f64) {
        for (a, &ja) in j.iter().enumerate() {
            let wja = w * ja;
            for (b, &jb) in j.iter().enumerate().skip(a) {
                self.h[a][b] += wja * jb;
            }
            self.g[a] += wja * r;
        }
    }

    /// Add `j jᵀ` to `h` alone (unit weight, no residual): the information matrix.
    #[inline(always)]
    pub fn add_outer(&mut self, j: &[f64; 6]) {
        for (a, &ja) in j.iter().enumerate() {
            for (b, &jb) in j.iter().enumerate().skip(a) {
                self.h[a][b] += ja * jb;
            }
        }
    }

    /// Add another chunk's sums.
    pub fn merge(&mut self, o: &Lsq6) {
        for a in 0..6 {
            for b in 0..6 {
                self.h[a][b] += o.h[a][b];
            }
            self.g[a] += o.g[a];
        }
        self.count += o.count;
        self.sum_r2 += o.sum_r2;
        self.sum_r += o.sum_r;
    }

    /// Mirror the upper triangle of `h` into the lower.
    pub fn symmetrise(&mut self) {
        for a in 0..6 {
            for b in 0..a {
                self.h[a][b] = self.h[b][a];
            }
        }
    }

    /// `h` as a symmetric matrix, from its upper triangle.
    pub fn matrix(&self) -> Matrix6<f64> {
        Matrix6::from_fn(|a, b| if a <= b { self.h[a][b] } else { self.h[b][a] })
    }

    /// The Gauss–Newton step `δ = −h⁻¹ g` by Cholesky (of a symmetrised `h`); `None` when `h` is
    /// not positive definite (the rows do not constrain all six degrees of freedom).
    pub fn solve_cholesky(&self) -> Option<[f64; 6]> {
        let chol = Matrix6::from_fn(|i, j| self.h[i][j]).cholesky()?;
        let d = chol.solve(&(-Vector6::from_column_slice(&self.g)));
        Some([d[0], d[1], d[2], d[3], d[4], d[5]])
    }

    /// The minimum-norm Gauss–Newton step in the well-determined directions: `h` is diagonalised
    /// and the directions whose eigenvalue is not above `min_ratio` × the largest are not moved.
    /// Returns the step and those fixed directions (unit rows).
    pub fn solve_min_norm(&self, min_ratio: f64) -> (Vector6<f64>, Vec<[f64; 6]>) {
        let g = Vector6::from_column_slice(&self.g);
        let eig = SymmetricEigen::new(self.matrix());
        let lmax = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
        let mut x = Vector6::zeros();
        let mut fixed = Vec::new();
        for k in 0..6 {
            let l = eig.eigenvalues[k];
            let v = eig.eigenvectors.column(k);
            if !(l > min_ratio * lmax) || lmax <= 0.0 {
                fixed.push([v[0], v[1], v[2], v[3], v[4], v[5]]);
                continue;
            }
            x -= v * (v.dot(&g) / l);
        }
        (x, fixed)
    }

    /// `h` as rows, symmetric (from its upper triangle).
    pub fn rows(&self) -> M6 {
        let m = self.matrix();
        std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_known_system_and_reports_a_free_direction() {
        // Rows e_k with residual −x_k for a known x: h = I·w, g = −w x, so δ = x.
        let x = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6];
        let mut s = Lsq6::ZERO;
        for k in 0..6 {
            let mut j = [0.0; 6];
            j[k] = 1.0;
            s.add_row(&j, -x[k], 2.0);
        }
        let mut half = Lsq6::ZERO;
        half.merge(&s);
        half.symmetrise();
        let d = half.solve_cholesky().unwrap();
        assert!(d.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-15), "{d:?}");
        // Drop the last direction: singular for Cholesky, held fixed by the minimum-norm step.
        let mut s = Lsq6::ZERO;
        for k in 0..5 {
            let mut j = [0.0; 6];
            j[k] = 1.0;
            s.add_row(&j, -x[k], 1.0);
        }
        s.symmetrise();
        assert!(s.solve_cholesky().is_none());
        let (step, fixed) = s.solve_min_norm(1e-9);
        assert_eq!(fixed.len(), 1);
        assert!((fixed[0][5].abs() - 1.0).abs() < 1e-12 && step[5] == 0.0);
        assert!((0..5).all(|k| (step[k] - x[k]).abs() < 1e-15));
    }
}
