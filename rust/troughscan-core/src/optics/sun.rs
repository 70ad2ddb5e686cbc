//! The sun: its central direction from the incidence angle and the tracking error, and the
//! sunshapes (pillbox, Gaussian, a tabulated radial profile such as Buie's) as angular offsets
//! about it.
//!
//! Frame: the collector frame (x optical axis toward the focus, y up, z along the collector).
//! The sun vector `s` points from the collector toward the sun; at normal incidence and perfect
//! tracking it is +x. The incidence angle θ rotates it in the x–z plane (toward +z: cosine loss,
//! end loss), the tracking error τ about z in the x–y plane (toward +y):
//! `s = (cos θ cos τ, cos θ sin τ, sin θ)`.

use super::draws::{ChunkDraws, SLOTS, SLOT_DISC, SLOT_SUNSHAPE};
use crate::error::CoreError;
use crate::geom::{cross, normalize, V3};

/// The central sun vector (unit, toward the sun) for incidence `theta` and tracking error `tau` (rad).
pub fn sun_vector(theta: f64, tau: f64) -> V3 {
    [theta.cos() * tau.cos(), theta.cos() * tau.sin(), theta.sin()]
}

/// Points of the tabulated inverse CDF of a tabulated sunshape's radial angle.
const INVERSE_CDF_POINTS: usize = 16_384;

/// The angular distribution of sun rays about the central sun vector.
#[derive(Clone, Debug)]
pub enum Sunshape {
    /// Uniform over a disc of angular radius `half_angle` (rad).
    Pillbox { half_angle: f64 },
    /// Two independent Gaussian angles of standard deviation `sigma` (rad) per axis, as SolTrace's
    /// `'g'` sunshape.
    Gaussian { sigma: f64 },
    /// A radial radiance profile given as a table (SolTrace's user sunshape; the Buie sunshape comes
    /// this way from `troughscan.optics.sun.buie_radiance`, the one home of its formula): the
    /// radial angle sampled by inverse CDF from `inverse_cdf` (rad at `u = k/(n−1)`), built once by
    /// [`Sunshape::tabulated`].
    Tabulated { inverse_cdf: Vec<f64> },
}

impl Sunshape {
    pub fn pillbox(half_angle: f64) -> Result<Self, CoreError> {
        if !(0.0..0.1).contains(&half_angle) {
            return Err(CoreError::invalid("half_angle", format!("must be in [0, 0.1) rad, got {half_angle}")));
        }
        Ok(Sunshape::Pillbox { half_angle })
    }

    pub fn gaussian(sigma: f64) -> Result<Self, CoreError> {
        if !(0.0..0.05).contains(&sigma) {
            return Err(CoreError::invalid("sigma", format!("must be in [0, 0.05) rad, got {sigma}")));
        }
        Ok(Sunshape::Gaussian { sigma })
    }

    /// A sunshape from its radial radiance profile: `radiance[k]` (relative, ≥ 0) at angle `theta[k]`
    /// (rad from the sun's centre; increasing from 0; equal neighbours mark a step), linear between
    /// points and zero beyond the last. The radial density is radiance × θ (small angles).
    pub fn tabulated(theta: &[f64], radiance: &[f64]) -> Result<Self, CoreError> {
        if theta.len() < 2 || theta.len() != radiance.len() {
            return Err(CoreError::invalid(
                "sun",
                "a sunshape table needs ≥ 2 (angle, radiance) pairs of equal length",
            ));
        }
        if theta[0] != 0.0 || theta.windows(2).any(|w| !(w[1] >= w[0])) || !(theta[theta.len() - 1] < 0.1) {
            return Err(CoreError::invalid("sun", "sunshape angles must rise from 0 to below 0.1 rad"));
        }
        if radiance.iter().any(|r| !(r.is_finite() && *r >= 0.0)) {
            return Err(CoreError::invalid("sun", "sunshape radiance must be finite and ≥ 0"));
        }
        // CDF of the radial density r(θ)·θ, r linear on each segment: ∫ (r0 + (r1−r0)s/h)(θ0 + s) ds.
        let mut cdf = vec![0.0; theta.len()];
        for k in 1..theta.len() {
            let (t0, h) = (theta[k - 1], theta[k] - theta[k - 1]);
            let (r0, r1) = (radiance[k - 1], radiance[k]);
            cdf[k] = cdf[k - 1] + h * (r0 * t0 + r0 * h / 2.0 + (r1 - r0) * t0 / 2.0 + (r1 - r0) * h / 3.0);
        }
        let total = cdf[cdf.len() - 1];
        if !(total > 0.0) {
            return Err(CoreError::invalid("sun", "the sunshape table carries no energy"));
        }
        let mut inverse_cdf = Vec::with_capacity(INVERSE_CDF_POINTS);
        let mut j = 1;
        for k in 0..INVERSE_CDF_POINTS {
            let u = total * k as f64 / (INVERSE_CDF_POINTS - 1) as f64;
            while j < cdf.len() - 1 && cdf[j] < u {
                j += 1;
            }
            let (c0, c1) = (cdf[j - 1], cdf[j]);
            let w = if c1 > c0 { ((u - c0) / (c1 - c0)).clamp(0.0, 1.0) } else { 0.0 };
            inverse_cdf.push(theta[j - 1] + w * (theta[j] - theta[j - 1]));
        }
        Ok(Sunshape::Tabulated { inverse_cdf })
    }

    /// The largest angle (rad) a ray of this sunshape makes with the sun vector (8 σ for the
    /// Gaussian, beyond which no draw of 2⁻⁵³ resolution lands).
    pub fn max_angle(&self) -> f64 {
        match self {
            Sunshape::Pillbox { half_angle } => *half_angle,
            Sunshape::Gaussian { sigma } => 9.0 * sigma,
            Sunshape::Tabulated { inverse_cdf } => inverse_cdf[inverse_cdf.len() - 1],
        }
    }

    /// The angular offset `(a, b)` (rad, along the two axes perpendicular to the sun vector) of
    /// ray `ray` of a chunk's `draws`: the unit disc's slots ([`unit_disc`]) and the first uniform
    /// of [`SLOT_SUNSHAPE`] (the table's radius), or that slot's normal pair (Gaussian).
    #[inline(always)]
    pub fn offset(&self, draws: &ChunkDraws, ray: u64) -> (f64, f64) {
        match self {
            Sunshape::Pillbox { half_angle } => {
                let (x, y) = unit_disc(draws, ray);
                (half_angle * x, half_angle * y)
            }
            Sunshape::Gaussian { sigma } => {
                let (a, b) = draws.normal_pair(ray, SLOT_SUNSHAPE);
                (sigma * a, sigma * b)
            }
            Sunshape::Tabulated { inverse_cdf } => {
                let x = draws.uniform_pair(ray, SLOT_SUNSHAPE).0 * (inverse_cdf.len() - 1) as f64;
                let k = (x as usize).min(inverse_cdf.len() - 2);
                let w = x - k as f64;
                let r = inverse_cdf[k] + w * (inverse_cdf[k + 1] - inverse_cdf[k]);
                // the direction: a point on the unit disc scaled to the unit circle
                let (x, y) = unit_disc(draws, ray);
                let scale = r / (x * x + y * y).sqrt().max(1e-300);
                (x * scale, y * scale)
            }
        }
    }
}

/// Two unit vectors completing `v` (unit) to an orthonormal frame: the first perpendicular to z
/// (transverse for a trough), the second `v × first`.
pub fn perpendicular_frame(v: V3) -> (V3, V3) {
    let e1 = if v[0].abs() + v[1].abs() > 1e-12 { normalize([-v[1], v[0], 0.0]) } else { [1.0, 0.0, 0.0] };
    (e1, cross(v, e1))
}

/// `v` (unit) turned by the small angles `(a, b)` toward `e1`, `e2`: the exact rotation by
/// `θ = √(a² + b²)` (SolTrace's construction, `cos θ v + sin θ (a e1 + b e2)/θ`). Below 0.1 rad
/// (every sun and error angle) `cos θ` and `sin θ / θ` are their Taylor series in θ² to θ⁸ (error
/// < 1e-13), with neither a square root nor a sine.
#[inline(always)]
pub fn tilt(v: V3, e1: V3, e2: V3, a: f64, b: f64) -> V3 {
    let t2 = a * a + b * b;
    if t2 == 0.0 {
        return v;
    }
    let (c, k) = if t2 < 0.01 {
        (
            1.0 - t2 / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0))),
            1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0))),
        )
    } else {
        let t = t2.sqrt();
        let (s, c) = t.sin_cos();
        (c, s / t)
    };
    [
        c * v[0] + k * (a * e1[0] + b * e2[0]),
        c * v[1] + k * (a * e1[1] + b * e2[1]),
        c * v[2] + k * (a * e1[2] + b * e2[2]),
    ]
}

/// A point uniform on the unit disc for ray `ray`, by rejection from the square: attempt `k` is
/// the uniform pair of slot [`SLOT_DISC`]` + k` (4/π attempts on average; [`disc_attempt`] is the
/// first, which the tracer makes for a whole batch at once): no square root, no sine.
#[inline(always)]
pub fn unit_disc(draws: &ChunkDraws, ray: u64) -> (f64, f64) {
    for slot in SLOT_DISC..SLOTS {
        let (x, y, inside) = disc_attempt(draws, ray, slot);
        if inside {
            return (x, y);
        }
    }
    (0.0, 0.0) // 60 misses in a row: probability 0.215⁶⁰ ≈ 1e-40
}

/// One attempt of [`unit_disc`]: the point of the square `(−1, 1)²` from `slot`, and whether it
/// lies inside the unit disc.
#[inline(always)]
pub fn disc_attempt(draws: &ChunkDraws, ray: u64, slot: u64) -> (f64, f64, bool) {
    let (u, v) = draws.uniform_pair(ray, slot);
    let (x, y) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    (x, y, x * x + y * y < 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_table_is_the_pillbox() {
        // Uniform radiance to 4.65 mrad: the radial CDF is (θ/δ)², so the median is δ/√2 and the
        // largest angle δ.
        let theta: Vec<f64> = (0..=1000).map(|k| 4.65e-3 * k as f64 / 1000.0).collect();
        let s = Sunshape::tabulated(&theta, &vec![1.0; theta.len()]).unwrap();
        let Sunshape::Tabulated { inverse_cdf } = &s else { unreachable!() };
        assert!((inverse_cdf[inverse_cdf.len() - 1] - 4.65e-3).abs() < 1e-15);
        let mid = inverse_cdf[(inverse_cdf.len() - 1) / 2];
        assert!((mid - 4.65e-3 / 2f64.sqrt()).abs() < 1e-6, "{mid}");
    }

    #[test]
    fn a_step_in_the_table_puts_its_share_beyond() {
        // Radiance 1 to 4 mrad, then 0.01 to 40 mrad (a step: two points at 4 mrad): the share of the
        // energy beyond 4 mrad is 0.01(40² − 4²) / (4² + 0.01(40² − 4²)) = 0.4975.
        let s = Sunshape::tabulated(&[0.0, 4e-3, 4e-3, 40e-3], &[1.0, 1.0, 0.01, 0.01]).unwrap();
        let rng = ChunkDraws::new(3, 0);
        let n = 200_000u64;
        let out = (0..n)
            .filter(|&i| {
                let (a, b) = s.offset(&rng, i);
                (a * a + b * b).sqrt() > 4e-3
            })
            .count() as f64
            / n as f64;
        let share = 0.01 * (1600.0 - 16.0) / (16.0 + 0.01 * (1600.0 - 16.0));
        assert!((out - share).abs() < 5.0 * (share * (1.0 - share) / n as f64).sqrt(), "{out} vs {share}");
    }

    #[test]
    fn pillbox_is_uniform_over_the_disc() {
        let s = Sunshape::pillbox(4.65e-3).unwrap();
        let rng = ChunkDraws::new(1, 0);
        let n = 100_000u64;
        let inner = (0..n)
            .filter(|&i| {
                let (a, b) = s.offset(&rng, i);
                a * a + b * b < 0.25 * 4.65e-3 * 4.65e-3
            })
            .count() as f64
            / n as f64;
        // a quarter of the disc's area within half its radius; 5 binomial σ
        assert!((inner - 0.25).abs() < 5.0 * (0.25 * 0.75 / n as f64).sqrt(), "{inner}");
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert!(Sunshape::pillbox(f64::NAN).is_err());
        assert!(Sunshape::gaussian(-1.0).is_err());
        assert!(Sunshape::tabulated(&[0.0, 1e-3], &[1.0, -1.0]).is_err());
        assert!(Sunshape::tabulated(&[1e-3, 2e-3], &[1.0, 1.0]).is_err());
        assert!(Sunshape::tabulated(&[0.0, 1e-3], &[0.0, 0.0]).is_err());
    }
}
