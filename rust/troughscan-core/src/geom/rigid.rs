//! The one rigid transform of the crate, `y = R x + t`, and the rotation maths around it.
//!
//! Two closed forms of the rotation by a rotation vector live here: [`Rigid::exp`] (`I + a K +
//! b K²`, with a series near zero: the ICP step) and [`rodrigues`] (`c I + (1 − c) k kᵀ + s [k]×`:
//! the best-fit step). They agree to rounding; both are kept so that each solver's results stay
//! bit for bit what they were.

use rayon::prelude::*;

use super::{add, cross, dot, mat_vec, norm, scale, sub, transpose, M3, V3};

/// The 3×3 identity.
pub const IDENTITY3: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A rigid transform `y = R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub r: M3,
    pub t: V3,
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid { r: IDENTITY3, t: [0.0; 3] };

    /// The rotation `r` alone.
    pub fn rotation(r: M3) -> Rigid {
        Rigid { r, t: [0.0; 3] }
    }

    /// The inverse transform `x = Rᵀ (y − t)`.
    pub fn inverse(&self) -> Rigid {
        let r = transpose(&self.r);
        Rigid { r, t: sub([0.0; 3], mat_vec(&r, self.t)) }
    }

    #[inline(always)]
    pub fn apply(&self, x: V3) -> V3 {
        add(self.rotate(x), self.t)
    }

    /// [`apply`](Self::apply) to every point, in parallel.
    pub fn apply_many(&self, points: &[V3]) -> Vec<V3> {
        points.par_iter().map(|p| self.apply(*p)).collect()
    }

    /// [`apply`](Self::apply) to each point, on this thread.
    pub fn apply_many_seq(&self, points: &[V3]) -> Vec<V3> {
        points.iter().map(|p| self.apply(*p)).collect()
    }

    /// Whether each mapped point lies in the axis-aligned box `lo ≤ p ≤ hi` (false for NaN).
    pub fn in_box_many(&self, points: &[V3], lo: V3, hi: V3) -> Vec<bool> {
        points
            .par_iter()
            .map(|p| {
                let q = self.apply(*p);
                (0..3).all(|d| q[d] >= lo[d] && q[d] <= hi[d])
            })
            .collect()
    }

    /// `R x`.
    #[inline(always)]
    pub fn rotate(&self, x: V3) -> V3 {
        mat_vec(&self.r, x)
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Rigid { r, t: self.apply(other.t) }
    }

    /// From a 4×4 homogeneous matrix (row-major).
    pub fn from_m4(m: &[[f64; 4]; 4]) -> Rigid {
        Rigid {
            r: [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]],
            t: [m[0][3], m[1][3], m[2][3]],
        }
    }

    pub fn to_m4(&self) -> [[f64; 4]; 4] {
        let (r, t) = (&self.r, &self.t);
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// `exp(δ)` for `δ = [ω, v]` (the Gauss–Newton increment of ICP): rotation by `|ω|` about `ω` (Rodrigues), then translation `v`.
    pub fn exp(delta: &[f64; 6]) -> Rigid {
        let w = [delta[0], delta[1], delta[2]];
        let th = norm(w);
        let k = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]];
        let (a, b) = if th < 1e-8 {
            (1.0 - th * th / 6.0, 0.5 - th * th / 24.0)
        } else {
            (th.sin() / th, (1.0 - th.cos()) / (th * th))
        };
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
                r[i][j] = if i == j { 1.0 } else { 0.0 } + a * k[i][j] + b * kk;
            }
        }
        Rigid { r, t: [delta[3], delta[4], delta[5]] }
    }

    /// Rotation angle (rad).
    pub fn angle(&self) -> f64 {
        let tr = self.r[0][0] + self.r[1][1] + self.r[2][2];
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }
}

/// The rotation by `|w|` (rad) about `w`, by Rodrigues' formula.
pub fn rodrigues(w: V3) -> M3 {
    let th = norm(w);
    if th < 1e-300 {
        return IDENTITY3;
    }
    let k = scale(w, 1.0 / th);
    let (s, c) = th.sin_cos();
    let v = 1.0 - c;
    [
        [c + k[0] * k[0] * v, k[0] * k[1] * v - k[2] * s, k[0] * k[2] * v + k[1] * s],
        [k[1] * k[0] * v + k[2] * s, c + k[1] * k[1] * v, k[1] * k[2] * v - k[0] * s],
        [k[2] * k[0] * v - k[1] * s, k[2] * k[1] * v + k[0] * s, c + k[2] * k[2] * v],
    ]
}

/// Gram–Schmidt on the rows, so that rounding never accumulates into a non-rotation.
pub fn orthonormalise(r: M3) -> M3 {
    let a = scale(r[0], 1.0 / norm(r[0]));
    let b = sub(r[1], scale(a, dot(a, r[1])));
    let b = scale(b, 1.0 / norm(b));
    [a, b, cross(a, b)]
}
