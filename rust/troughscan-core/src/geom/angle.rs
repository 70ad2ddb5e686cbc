//! Angles without a library call: `atan2` to a stated error bound, for the scanner grids (a
//! direction's cell) and the footprints of triangles in them. Radians.

use std::f64::consts::{FRAC_PI_2, PI};

/// Upper bound (rad) of [`atan2_bounded`]'s error against the exact `atan2` (its polynomial's
/// largest error on [0, 1] is 6.7e-9 rad; the test samples it densely).
pub const ATAN2_ERROR: f64 = 1e-8;

/// `atan2(y, x)` (rad, in [−π, π]) to within [`ATAN2_ERROR`], without a library call: the octant
/// reduced to `atan(z)`, `z ∈ [0, 1]`, by an odd polynomial of degree 17 (least squares on
/// Chebyshev nodes). For a grid's cells and a footprint's bounds, which need the cell, not the
/// last digits of the angle. NaN in, NaN out.
#[inline(always)]
pub fn atan2_bounded(y: f64, x: f64) -> f64 {
    const C: [f64; 9] = [
        9.999_998_711_638_722e-1,
        -3.333_252_400_262_526e-1,
        1.998_488_468_557_403_4e-1,
        -1.415_480_604_186_514_5e-1,
        1.047_753_919_864_776_6e-1,
        -7.194_384_542_451_264e-2,
        3.934_541_314_781_803e-2,
        -1.415_234_803_611_426e-2,
        2.398_139_012_495_262_3e-3,
    ];
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if den == 0.0 {
        return if x < 0.0 { PI } else { 0.0 };
    }
    let z = num / den;
    let zz = z * z;
    let mut p = C[8];
    for &c in C[..8].iter().rev() {
        p = p * zz + c;
    }
    let mut a = z * p;
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn the_bounded_atan2_is_within_its_error_bound() {
        let mut worst = 0.0f64;
        let n = 400_000;
        for k in 0..=n {
            let a = -PI + TAU * k as f64 / n as f64;
            for r in [1e-300, 1e-9, 1.0, 7.3e5] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let err = (atan2_bounded(y, x) - y.atan2(x)).abs();
                // ±π are one direction: compare across the cut
                worst = worst.max(err.min((err - TAU).abs()));
            }
        }
        for (y, x) in [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 0.0), (1.0, 1.0), (-2.0, -2.0)] {
            let err = (atan2_bounded(y, x) - f64::atan2(y, x)).abs();
            worst = worst.max(err.min((err - TAU).abs()));
        }
        assert!(worst < ATAN2_ERROR, "worst error {worst:e} rad");
        assert!(atan2_bounded(f64::NAN, 1.0).is_nan() && atan2_bounded(1.0, f64::NAN).is_nan());
    }
}
