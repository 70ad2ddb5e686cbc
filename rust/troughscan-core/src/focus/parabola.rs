//! The foot points of the strip fit's orthogonal model (python/troughscan/focus/parabola.py,
//! `OrthogonalModel`): for each point `(y, x)` the parameter `s` of its nearest point on the parabola
//! `x = a·s² + b·s + c`, by Newton's method on `g(s) = (q(s) − p)·q'(s)`, and the x component
//! `n_x = 1/√(1 + (2as + b)²)` of the parabola's unit normal there.
//!
//! Each point is independent (the result does not depend on the number of threads). Frames: the
//! strip's projection on the collector's x–y plane; metres.

use rayon::prelude::*;

use crate::error::CoreError;

/// Newton steps at most, and the step (m) below which a point's foot has converged.
const MAX_STEPS: usize = 30;
const STEP_TOLERANCE: f64 = 1e-13;
/// Least `g'(s)` divided by: only points far from the curve (never inside the strip's gate) reach it.
const MIN_SLOPE_TERM: f64 = 0.1;
/// Points per parallel task.
const CHUNK: usize = 4096;

/// `(s, n_x)` of every point; Newton from `start` (e.g. the last parameters' feet; `y` itself when
/// there are none).
pub fn parabola_feet(
    y: &[f64], x: &[f64], [a, b, c]: [f64; 3], start: &[f64],
) -> Result<(Vec<f64>, Vec<f64>), CoreError> {
    if x.len() != y.len() || start.len() != y.len() {
        return Err(CoreError::invalid("x", "y, x and the start need one value per point"));
    }
    if ![a, b, c].iter().all(|v| v.is_finite()) {
        return Err(CoreError::invalid("theta", "the parabola's coefficients must be finite"));
    }
    let mut s = start.to_vec();
    let mut nx = vec![0.0; y.len()];
    s.par_chunks_mut(CHUNK).zip(nx.par_chunks_mut(CHUNK)).enumerate().for_each(|(k, (s, nx))| {
        let at = k * CHUNK;
        for (i, (s, nx)) in s.iter_mut().zip(nx.iter_mut()).enumerate() {
            let (py, px) = (y[at + i], x[at + i]);
            for _ in 0..MAX_STEPS {
                let slope = 2.0 * a * *s + b;
                let dx = (a * *s + b) * *s + c - px;
                let g = dx * slope + (*s - py);
                let gp = slope * slope + 2.0 * a * dx + 1.0;
                let step = g / if gp > MIN_SLOPE_TERM { gp } else { MIN_SLOPE_TERM };
                *s -= step;
                if !(step.abs() >= STEP_TOLERANCE) {
                    break;
                }
            }
            let slope = 2.0 * a * *s + b;
            *nx = 1.0 / (1.0 + slope * slope).sqrt();
        }
    });
    Ok((s, nx))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_foot_is_the_nearest_point_of_the_curve() {
        let (a, b, c) = (0.146, 0.01, -0.004);
        let y: Vec<f64> = (0..200).map(|i| -2.9 + 5.8 * i as f64 / 199.0).collect();
        // points 3 cm off the curve along its normal, on both sides
        let (mut py, mut px) = (Vec::new(), Vec::new());
        for (i, &s) in y.iter().enumerate() {
            let slope = 2.0 * a * s + b;
            let nx = 1.0 / (1.0 + slope * slope).sqrt();
            let off = if i % 2 == 0 { 0.03 } else { -0.03 };
            py.push(s - off * slope * nx);
            px.push((a * s + b) * s + c + off * nx);
        }
        let (feet, nx) = parabola_feet(&py, &px, [a, b, c], &py).unwrap();
        for (i, &s) in y.iter().enumerate() {
            assert!((feet[i] - s).abs() < 1e-12, "{i}: {} vs {s}", feet[i]);
            let slope = 2.0 * a * s + b;
            assert!((nx[i] - 1.0 / (1.0 + slope * slope).sqrt()).abs() < 1e-12);
        }
        assert!(parabola_feet(&py, &px[..3], [a, b, c], &py).is_err());
        assert!(parabola_feet(&py, &px, [f64::NAN, b, c], &py).is_err());
    }
}
