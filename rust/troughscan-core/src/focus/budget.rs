//! The alignment part of the focus budget (python/troughscan/focus/budget.py, whose module notes
//! give the model): over the cloud's *shell points* — those within a band of the design's rear
//! surface — the right-hand side `Σ Jᵢ dᵢ` of the rigid motion a least-squares best-fit absorbs
//! from a focal-length change, `Jᵢ = [(pᵢ − c) × nᵢ, nᵢ]`, with `nᵢ` the design's unit normal at the
//! point and `dᵢ = (y²/4)·(1/f(z) − 1/f₀)·n_x` the model's deviation along it (`f(z)` interpolated
//! linearly between knots, constant beyond the end ones).
//!
//! One pass over the cloud, in fixed chunks whose partial sums are added in chunk order: the result
//! does not depend on the number of threads. Frames: the collector frame (x toward the focus, y up,
//! z along the collector); metres.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{add, cross, scale, sub, V3};

/// Points per chunk of the reduction (fixed, for thread-count independence).
const CHUNK: usize = 1 << 16;

/// The design and the measured focal lengths of the absorption model.
#[derive(Clone, Debug)]
pub struct FocalModel<'a> {
    /// Design focal length f₀ (m).
    pub focal_length: f64,
    /// The scanned (rear) face's offset behind the reflective one (m).
    pub rear_offset: f64,
    /// Half-width of the shell band about the rear surface (m), by the approximate orthogonal
    /// distance `(x − y²/(4f₀))·n_x + rear_offset`.
    pub band: f64,
    /// Knots of `f(z)`: non-decreasing `z` (m) and the focal length there (m).
    pub z_knots: &'a [f64],
    pub f_knots: &'a [f64],
}

/// What [`absorbed_motion_rhs`] sums: the shell points and `Σ Jᵢ dᵢ` (rotation part about the
/// centre first, m²; then the translation part, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShellSum {
    pub points: u64,
    pub jtd: [f64; 6],
}

impl FocalModel<'_> {
    fn check(&self) -> Result<(), CoreError> {
        if !(self.focal_length > 0.0 && self.focal_length.is_finite()) {
            return Err(CoreError::invalid("nominal_focal_length", "must be positive and finite"));
        }
        if !(self.rear_offset.is_finite() && self.band > 0.0 && self.band.is_finite()) {
            return Err(CoreError::invalid("band", "the offset must be finite and the band positive"));
        }
        let (z, f) = (self.z_knots, self.f_knots);
        if z.is_empty() || z.len() != f.len() {
            return Err(CoreError::invalid("focal_length_knots", "one focal length per knot, at least one"));
        }
        if z.windows(2).any(|w| !(w[0] <= w[1]))
            || z.iter().chain(f).any(|v| !v.is_finite())
            || f.iter().any(|&v| v <= 0.0)
        {
            return Err(CoreError::invalid("focal_length_knots", "knots must not decrease, focal lengths be positive"));
        }
        Ok(())
    }

    /// `f(z)`: linear between the knots, the end value beyond them (`numpy.interp`).
    #[inline]
    fn focal_length_at(&self, z: f64) -> f64 {
        let (zk, fk) = (self.z_knots, self.f_knots);
        let last = zk.len() - 1;
        if z <= zk[0] {
            return fk[0];
        }
        if z >= zk[last] {
            return fk[last];
        }
        let j = zk.partition_point(|&k| k <= z); // zk[j − 1] ≤ z < zk[j]
        let t = (z - zk[j - 1]) / (zk[j] - zk[j - 1]);
        fk[j - 1] + t * (fk[j] - fk[j - 1])
    }
}

/// The shell points of `cloud` and their `Σ Jᵢ dᵢ` about `centre` (module doc). Non-finite points
/// are refused.
pub fn absorbed_motion_rhs(cloud: &[V3], model: &FocalModel, centre: V3) -> Result<ShellSum, CoreError> {
    model.check()?;
    if !centre.iter().all(|v| v.is_finite()) {
        return Err(CoreError::invalid("rotation_center", "must be finite"));
    }
    if cloud.par_iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(CoreError::invalid("cloud", "contains NaN or inf"));
    }
    let (f0, a) = (model.focal_length, 1.0 / (4.0 * model.focal_length));
    let parts: Vec<ShellSum> = cloud
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut s = ShellSum { points: 0, jtd: [0.0; 6] };
            for &p in chunk {
                let (x, y) = (p[0], p[1]);
                let slope = 2.0 * a * y;
                let nx = 1.0 / (1.0 + slope * slope).sqrt();
                if !(((x - a * y * y) * nx + model.rear_offset).abs() <= model.band) {
                    continue;
                }
                let n = [nx, -slope * nx, 0.0];
                let d = (y * y / 4.0) * (1.0 / model.focal_length_at(p[2]) - 1.0 / f0) * nx;
                let m = scale(n, d);
                let rot = cross(sub(p, centre), m);
                let acc = add([s.jtd[0], s.jtd[1], s.jtd[2]], rot);
                let tr = add([s.jtd[3], s.jtd[4], s.jtd[5]], m);
                s.jtd = [acc[0], acc[1], acc[2], tr[0], tr[1], tr[2]];
                s.points += 1;
            }
            s
        })
        .collect();
    Ok(parts.into_iter().fold(ShellSum { points: 0, jtd: [0.0; 6] }, |mut t, s| {
        t.points += s.points;
        for k in 0..6 {
            t.jtd[k] += s.jtd[k];
        }
        t
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model<'a>(z: &'a [f64], f: &'a [f64]) -> FocalModel<'a> {
        FocalModel { focal_length: 1.71, rear_offset: 0.004, band: 0.03, z_knots: z, f_knots: f }
    }

    #[test]
    fn the_focal_length_is_interpolated_and_held_beyond_the_ends() {
        let (z, f) = ([-1.0, 1.0, 3.0], [1.70, 1.72, 1.71]);
        let m = model(&z, &f);
        assert_eq!(m.focal_length_at(-5.0), 1.70);
        assert_eq!(m.focal_length_at(9.0), 1.71);
        assert!((m.focal_length_at(0.0) - 1.71).abs() < 1e-15);
        assert!((m.focal_length_at(2.0) - 1.715).abs() < 1e-15);
        assert_eq!(m.focal_length_at(1.0), 1.72);
    }

    #[test]
    fn one_shell_point_gives_its_own_jacobian_row_times_its_deviation() {
        let (z, f) = ([0.0], [1.75]);
        let m = model(&z, &f);
        let y: f64 = 1.2;
        let on_rear = y * y / (4.0 * 1.71) - 0.004 * (1.0 + (y / (2.0 * 1.71)).powi(2)).sqrt();
        let p = [on_rear, y, 0.5];
        let far = [on_rear + 0.5, y, 0.5]; // 0.5 m off the shell: not counted
        let c = [0.1, 0.0, 0.0];
        let s = absorbed_motion_rhs(&[p, far], &m, c).unwrap();
        assert_eq!(s.points, 1);
        let slope = y / (2.0 * 1.71);
        let nx = 1.0 / (1.0 + slope * slope).sqrt();
        let d = (y * y / 4.0) * (1.0 / 1.75 - 1.0 / 1.71) * nx;
        let n = [nx, -slope * nx, 0.0];
        let rot = cross(sub(p, c), n);
        let want = [rot[0] * d, rot[1] * d, rot[2] * d, n[0] * d, n[1] * d, 0.0];
        for (k, (got, want)) in s.jtd.iter().zip(want).enumerate() {
            assert!((got - want).abs() < 1e-15, "{k}: {got} {want}");
        }
        assert!(absorbed_motion_rhs(&[[f64::NAN, 0.0, 0.0]], &m, c).is_err());
        assert!(absorbed_motion_rhs(&[p], &model(&[1.0, 0.0], &[1.7, 1.7]), c).is_err());
    }
}
