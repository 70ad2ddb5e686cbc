//! The reflective surface the tracer sees: a `DeviationGrid` (python/troughscan/surface/grid.py)
//! `S(y, z) = P(y, z) + d(y, z)·n(y)` about the design parabola `P = (y²/(4f), y, z)`, with `d` the
//! same bicubic Hermite interpolant of the node values, slopes and cross derivative (the cross
//! derivative is taken from the caller, so there is one definition of it, the Python one).
//!
//! The interpolant is stored per cell as the 4×4 power-basis coefficients of `d` in the cell's local
//! coordinates (computed once from the Hermite data: the same polynomial, one Horner pass per
//! evaluation instead of sixteen basis products).
//!
//! A ray is intersected with the design parabola in closed form, then with `S` by Newton's method on
//! `(y, z, t)`: `S(y, z) = o + t·u` (its first step from the parabola hit is the first-order
//! correction along the design normal, plus the slopes' term); it stops when the residual
//! `|S − (o + t·u)|` is below the tolerance, so the evaluation that tests convergence is the
//! hit's. Units: metres; frame: the collector frame.

use crate::error::CoreError;
use crate::geom::{cross, dot, normalize, V3};

/// Newton steps before a ray is declared unconverged, and the residual (m, the 1-norm of
/// `S(y, z) − (o + t·u)`) that ends them.
const NEWTON_ITERATIONS: usize = 12;
const NEWTON_TOLERANCE: f64 = 1e-11;

/// Where a ray meets the surface.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    /// Foot-point coordinates (design aperture coordinate y, axial z; m).
    pub y: f64,
    pub z: f64,
    /// Ray parameter at the hit (`o + t·u`).
    pub t: f64,
    /// The point `S(y, z)` (m) and the unit normal toward the focus.
    pub point: V3,
    pub normal: V3,
}

/// The outcome of [`DeviationSurface::intersect`].
#[derive(Clone, Copy, Debug)]
pub enum Intersection {
    Hit(SurfaceHit),
    /// The ray meets the surface's extension beyond the grid, or the parabola not at all.
    OffMirror,
    /// Newton's method did not settle (a surface far from the design parabola).
    Unconverged,
}

/// A deviation grid prepared for the tracer: per cell, row-major `(ny − 1, nz − 1)`, the
/// coefficients `c[4p + q]` of `d = Σ c[4p + q] sᵖ tᑫ` in the local coordinates `s = (y − y_i)/dy`,
/// `t = (z − z_j)/dz`.
#[derive(Clone, Debug)]
pub struct DeviationSurface {
    pub focal_length: f64,
    pub y0: f64,
    pub dy: f64,
    pub ny: usize,
    pub z0: f64,
    pub dz: f64,
    pub nz: usize,
    cells: Vec<[f64; 16]>,
    inv_dy: f64,
    inv_dz: f64,
    /// `1/(2f)`, `1/(4f)`.
    inv_2f: f64,
    inv_4f: f64,
    /// Every node value and derivative zero: the design parabola, traced in closed form.
    pub is_design: bool,
    /// Largest |d| over the nodes (m).
    pub max_deviation: f64,
}

impl DeviationSurface {
    /// `y`, `z`: the regular node coordinates (at least 2 each); the four fields `(ny·nz)` row-major.
    pub fn new(
        y: &[f64], z: &[f64], focal_length: f64, deviation: &[f64], slope_y: &[f64], slope_z: &[f64], cross_yz: &[f64],
    ) -> Result<Self, CoreError> {
        let axis = |a: &[f64], name: &'static str| -> Result<(f64, f64), CoreError> {
            if a.len() < 2 {
                return Err(CoreError::invalid(name, "needs at least 2 nodes"));
            }
            if a.iter().any(|v| !v.is_finite()) {
                return Err(CoreError::invalid(name, "contains NaN or inf"));
            }
            let h = (a[a.len() - 1] - a[0]) / (a.len() - 1) as f64;
            if !(h > 0.0) || a.windows(2).any(|w| ((w[1] - w[0]) - h).abs() > 1e-6 * h) {
                return Err(CoreError::invalid(name, "must be regularly spaced and increasing"));
            }
            Ok((a[0], h))
        };
        let (y0, dy) = axis(y, "y")?;
        let (z0, dz) = axis(z, "z")?;
        if !(focal_length > 0.0 && focal_length.is_finite()) {
            return Err(CoreError::invalid("focal_length", format!("must be > 0, got {focal_length}")));
        }
        if y[0].abs().max(y[y.len() - 1].abs()) >= 2.0 * focal_length {
            return Err(CoreError::invalid("y", "the grid reaches |y| ≥ 2f"));
        }
        let n = y.len() * z.len();
        for (a, name) in [(deviation, "deviation"), (slope_y, "slope_y"), (slope_z, "slope_z"), (cross_yz, "cross")] {
            if a.len() != n {
                return Err(CoreError::invalid(name, format!("expected {n} values (ny·nz), got {}", a.len())));
            }
            if a.iter().any(|v| !v.is_finite()) {
                return Err(CoreError::invalid(name, "contains NaN or inf"));
            }
        }
        let nodes: Vec<[f64; 4]> = (0..n).map(|k| [deviation[k], slope_y[k], slope_z[k], cross_yz[k]]).collect();
        let is_design = nodes.iter().all(|v| v.iter().all(|&x| x == 0.0));
        let max_deviation = deviation.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if max_deviation > 0.1 * focal_length {
            return Err(CoreError::invalid("deviation", "exceeds f/10: not a deviation from this parabola"));
        }
        let (ny, nz) = (y.len(), z.len());
        let mut cells = Vec::with_capacity((ny - 1) * (nz - 1));
        for i in 0..ny - 1 {
            for j in 0..nz - 1 {
                cells.push(cell_coefficients(&nodes, nz, i, j, dy, dz));
            }
        }
        Ok(DeviationSurface {
            focal_length,
            y0,
            dy,
            ny,
            z0,
            dz,
            nz,
            cells,
            inv_dy: 1.0 / dy,
            inv_dz: 1.0 / dz,
            inv_2f: 1.0 / (2.0 * focal_length),
            inv_4f: 1.0 / (4.0 * focal_length),
            is_design,
            max_deviation,
        })
    }

    pub fn y_range(&self) -> (f64, f64) {
        (self.y0, self.y0 + self.dy * (self.ny - 1) as f64)
    }

    pub fn z_range(&self) -> (f64, f64) {
        (self.z0, self.z0 + self.dz * (self.nz - 1) as f64)
    }

    /// Whether the foot point lies on the grid (with 1e-9 m of slack, as `DeviationGrid.evaluate`).
    #[inline(always)]
    pub fn contains(&self, y: f64, z: f64) -> bool {
        let (y_lo, y_hi) = self.y_range();
        let (z_lo, z_hi) = self.z_range();
        y >= y_lo - 1e-9 && y <= y_hi + 1e-9 && z >= z_lo - 1e-9 && z <= z_hi + 1e-9
    }

    /// `(d, ∂d/∂y, ∂d/∂z)` of the bicubic Hermite interpolant at `(y, z)` (m, m/m); outside the grid
    /// the edge cell's polynomial continued (the Newton iteration may step there; a hit there is
    /// off the mirror).
    #[inline(always)]
    pub fn evaluate(&self, y: f64, z: f64) -> (f64, f64, f64) {
        if self.is_design {
            return (0.0, 0.0, 0.0);
        }
        let fy = (y - self.y0) * self.inv_dy;
        let fz = (z - self.z0) * self.inv_dz;
        // The cell: ⌊f⌋ clamped to the grid, as a truncation of max(f, 0) (the same index, no
        // call to libm's floor on a baseline x86-64 target).
        let i = (fy.max(0.0) as usize).min(self.ny - 2);
        let j = (fz.max(0.0) as usize).min(self.nz - 2);
        let (sy, sz) = (fy - i as f64, fz - j as f64);
        let c = &self.cells[i * (self.nz - 1) + j];
        // Row p: r_p(t) = Σ_q c[4p + q] tᑫ and its t-derivative, by Horner.
        let mut r = [0.0; 4];
        let mut r_t = [0.0; 4];
        for p in 0..4 {
            let k = 4 * p;
            r[p] = ((c[k + 3] * sz + c[k + 2]) * sz + c[k + 1]) * sz + c[k];
            r_t[p] = (3.0 * c[k + 3] * sz + 2.0 * c[k + 2]) * sz + c[k + 1];
        }
        let d = ((r[3] * sy + r[2]) * sy + r[1]) * sy + r[0];
        let d_s = (3.0 * r[3] * sy + 2.0 * r[2]) * sy + r[1];
        let d_t = ((r_t[3] * sy + r_t[2]) * sy + r_t[1]) * sy + r_t[0];
        (d, d_s * self.inv_dy, d_t * self.inv_dz)
    }

    /// `S(y, z)` and its tangents `∂S/∂y`, `∂S/∂z`.
    #[inline(always)]
    pub fn point_and_tangents(&self, y: f64, z: f64) -> (V3, V3, V3) {
        let (d, d_y, d_z) = self.evaluate(y, z);
        let w = -y * self.inv_2f;
        let s2 = 1.0 + w * w;
        let inv_s = 1.0 / s2.sqrt();
        let inv_s3 = inv_s / s2;
        let n = [inv_s, w * inv_s, 0.0];
        let n_y = [w * self.inv_2f * inv_s3, -self.inv_2f * inv_s3, 0.0];
        let point = [y * y * self.inv_4f + d * n[0], y + d * n[1], z];
        let s_y = [-w + d_y * n[0] + d * n_y[0], 1.0 + d_y * n[1] + d * n_y[1], 0.0];
        let s_z = [d_z * n[0], d_z * n[1], 1.0];
        (point, s_y, s_z)
    }

    /// The unit normal toward the focus at `(y, z)`.
    #[inline(always)]
    pub fn normal(&self, y: f64, z: f64) -> V3 {
        let (_, s_y, s_z) = self.point_and_tangents(y, z);
        normalize(cross(s_y, s_z))
    }

    /// The ray `o + t·u` (`u` unit, `u_x > 0`) on the design parabola `(o_x + t u_x)·4f = (o_y +
    /// t u_y)²`, the root near the vertex in closed form, with the design normal toward the focus
    /// `(1, −y/(2f), 0)/‖·‖`; `false` when the line misses the parabola (then the hit is not a
    /// number). Without branches, so a loop over rays vectorises.
    #[inline(always)]
    pub fn design_hit(&self, o: V3, u: V3) -> (bool, SurfaceHit) {
        let f = self.focal_length;
        let a = u[1] * u[1];
        let b = 2.0 * o[1] * u[1] - 4.0 * f * u[0];
        let c = o[1] * o[1] - 4.0 * f * o[0];
        let disc = b * b - 4.0 * a * c;
        let met = disc >= 0.0 && b < 0.0;
        let t = 2.0 * c / (-b + disc.sqrt());
        let point = [o[0] + t * u[0], o[1] + t * u[1], o[2] + t * u[2]];
        let w = -point[1] * self.inv_2f;
        let inv_s = 1.0 / (1.0 + w * w).sqrt();
        (met, SurfaceHit { y: point[1], z: point[2], t, point, normal: [inv_s, w * inv_s, 0.0] })
    }

    /// Intersect the ray `o + t·u` (`u` unit, `u_x > 0`; the ray is the line, met where it first
    /// crosses the parabola near the vertex side) with the surface.
    #[inline(always)]
    pub fn intersect(&self, o: V3, u: V3) -> Intersection {
        let (met, design) = self.design_hit(o, u);
        if !met {
            return Intersection::OffMirror;
        }
        if self.is_design {
            return if self.contains(design.y, design.z) { Intersection::Hit(design) } else { Intersection::OffMirror };
        }
        let (mut y, mut z, mut t) = (design.y, design.z, design.t);
        let m = [-u[0], -u[1], -u[2]];
        for step in 0..=NEWTON_ITERATIONS {
            let (p, s_y, s_z) = self.point_and_tangents(y, z);
            let r = [p[0] - o[0] - t * u[0], p[1] - o[1] - t * u[1], p[2] - o[2] - t * u[2]];
            if r[0].abs() + r[1].abs() + r[2].abs() < NEWTON_TOLERANCE {
                if !self.contains(y, z) {
                    return Intersection::OffMirror;
                }
                return Intersection::Hit(SurfaceHit { y, z, t, point: p, normal: normalize(cross(s_y, s_z)) });
            }
            if step == NEWTON_ITERATIONS {
                break;
            }
            // J = [S_y | S_z | −u]; Δ = −J⁻¹ r by Cramer's rule.
            let sz_m = cross(s_z, m);
            let det = dot(s_y, sz_m);
            if !(det.abs() > 1e-14) {
                return Intersection::Unconverged;
            }
            let inv_det = 1.0 / det;
            y -= dot(r, sz_m) * inv_det;
            z -= dot(s_y, cross(r, m)) * inv_det;
            t -= dot(s_y, cross(s_z, r)) * inv_det;
            if !(y.abs() < 2.0 * self.focal_length) {
                return Intersection::OffMirror;
            }
        }
        Intersection::Unconverged
    }
}

/// The power-basis coefficients `c[4p + q]` (of `sᵖ tᑫ`, local coordinates) of the bicubic Hermite
/// interpolant on cell `(i, j)` of `nodes` (row-major, `nz` per row, `[d, d_y, d_z, d_yz]`).
fn cell_coefficients(nodes: &[[f64; 4]], nz: usize, i: usize, j: usize, dy: f64, dz: f64) -> [f64; 16] {
    // Row k: the power coefficients of Hermite basis k (0 value at the lower node, 1 derivative
    // there, 2 value at the upper node, 3 derivative there) on a cell of width h.
    let basis = |h: f64| -> [[f64; 4]; 4] {
        [[1.0, 0.0, -3.0, 2.0], [0.0, h, -2.0 * h, h], [0.0, 0.0, 3.0, -2.0], [0.0, 0.0, -h, h]]
    };
    let (by, bz) = (basis(dy), basis(dz));
    let mut c = [0.0; 16];
    for ky in 0..4 {
        let row = (i + ky / 2) * nz;
        for kz in 0..4 {
            let v = nodes[row + j + kz / 2][(ky & 1) + 2 * (kz & 1)];
            if v == 0.0 {
                continue;
            }
            for p in 0..4 {
                for q in 0..4 {
                    c[4 * p + q] += by[ky][p] * bz[kz][q] * v;
                }
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(f: impl Fn(f64, f64) -> (f64, f64, f64, f64)) -> DeviationSurface {
        let y: Vec<f64> = (0..21).map(|k| -2.0 + 0.2 * k as f64).collect();
        let z: Vec<f64> = (0..11).map(|k| -1.0 + 0.2 * k as f64).collect();
        let mut fields = [vec![], vec![], vec![], vec![]];
        for &yy in &y {
            for &zz in &z {
                let v = f(yy, zz);
                for (k, x) in [v.0, v.1, v.2, v.3].into_iter().enumerate() {
                    fields[k].push(x);
                }
            }
        }
        DeviationSurface::new(&y, &z, 1.71, &fields[0], &fields[1], &fields[2], &fields[3]).unwrap()
    }

    #[test]
    fn a_bicubic_is_reproduced_exactly() {
        // d = 1e-3 (y³ z + y z² − z³): a bicubic, which the Hermite interpolant reproduces exactly
        // from exact node derivatives.
        let s = grid(|y, z| {
            (
                1e-3 * (y * y * y * z + y * z * z - z * z * z),
                1e-3 * (3.0 * y * y * z + z * z),
                1e-3 * (y * y * y + 2.0 * y * z - 3.0 * z * z),
                1e-3 * (3.0 * y * y + 2.0 * z),
            )
        });
        for (y, z) in [(0.13, -0.77), (-1.91, 0.95), (0.0, 0.0), (1.37, 0.41)] {
            let (d, d_y, d_z) = s.evaluate(y, z);
            assert!((d - 1e-3 * (y * y * y * z + y * z * z - z * z * z)).abs() < 1e-15);
            assert!((d_y - 1e-3 * (3.0 * y * y * z + z * z)).abs() < 1e-14);
            assert!((d_z - 1e-3 * (y * y * y + 2.0 * y * z - 3.0 * z * z)).abs() < 1e-14);
        }
    }

    #[test]
    fn newton_lands_on_the_displaced_surface() {
        // A constant offset d = 5 mm: the hit lies 5 mm along the design normal from P(y, z).
        let s = grid(|_, _| (5e-3, 0.0, 0.0, 0.0));
        let u = normalize([1.0, 0.003, 0.01]);
        match s.intersect([0.0, 1.2, 0.3], u) {
            Intersection::Hit(h) => {
                let f = 1.71;
                let w = -h.y / (2.0 * f);
                let n = normalize([1.0, w, 0.0]);
                let p = [h.y * h.y / (4.0 * f) + 5e-3 * n[0], h.y + 5e-3 * n[1], h.z];
                for k in 0..3 {
                    assert!((p[k] - h.point[k]).abs() < 1e-10);
                    assert!((h.point[k] - (h.t * u[k] + [0.0, 1.2, 0.3][k])).abs() < 1e-10);
                    assert!((h.normal[k] - n[k]).abs() < 1e-9);
                }
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(s.intersect([0.0, 3.5, 0.0], [1.0, 0.0, 0.0]), Intersection::OffMirror));
    }
}
