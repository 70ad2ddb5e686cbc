//! The sun: its central direction from the incidence angle and the tracking error, and the
//! sunshapes (pillbox, Gaussian, Buie) as angular offsets about it.
//!
//! Frame: the collector frame (x optical axis toward the focus, y up, z along the collector).
//! The sun vector `s` points from the collector toward the sun; at normal incidence and perfect
//! tracking it is +x. The incidence angle θ rotates it in the x–z plane (toward +z: cosine loss,
//! end loss), the tracking error τ about z in the x–y plane (toward +y):
//! `s = (cos θ cos τ, cos θ sin τ, sin θ)`.

use crate::error::CoreError;
use crate::geom::{cross, normalize, V3};
use crate::scanner::rng::Counter;

/// The central sun vector (unit, toward the sun) for incidence `theta` and tracking error `tau` (rad).
pub fn sun_vector(theta: f64, tau: f64) -> V3 {
    [theta.cos() * tau.cos(), theta.cos() * tau.sin(), theta.sin()]
}

/// Points of the tabulated inverse CDF of the Buie sunshape's radial angle.
const BUIE_TABLE: usize = 16_384;
/// The Buie profile's disc edge and circumsolar limit (mrad).
const BUIE_DISC_MRAD: f64 = 4.65;
const BUIE_LIMIT_MRAD: f64 = 43.6;

/// The angular distribution of sun rays about the central sun vector.
#[derive(Clone, Debug)]
pub enum Sunshape {
    /// Uniform over a disc of angular radius `half_angle` (rad).
    Pillbox { half_angle: f64 },
    /// Two independent Gaussian angles of standard deviation `sigma` (rad) per axis, as SolTrace's
    /// `'g'` sunshape.
    Gaussian { sigma: f64 },
    /// Buie et al. (2003): solar disc `cos(0.326θ)/cos(0.308θ)` to 4.65 mrad, circumsolar aureole
    /// `e^κ θ^γ` to 43.6 mrad, with circumsolar ratio `csr`; the radial angle sampled by inverse
    /// CDF from `inverse_cdf` (rad at `u = k/(n−1)`), built once by [`Sunshape::buie`].
    Buie { csr: f64, inverse_cdf: Vec<f64> },
}

impl Sunshape {
    pub fn pillbox(half_angle: f64) -> Result<Self, CoreError> {
        if !(half_angle >= 0.0 && half_angle < 0.1) {
            return Err(CoreError::invalid("half_angle", format!("must be in [0, 0.1) rad, got {half_angle}")));
        }
        Ok(Sunshape::Pillbox { half_angle })
    }

    pub fn gaussian(sigma: f64) -> Result<Self, CoreError> {
        if !(sigma >= 0.0 && sigma < 0.05) {
            return Err(CoreError::invalid("sigma", format!("must be in [0, 0.05) rad, got {sigma}")));
        }
        Ok(Sunshape::Gaussian { sigma })
    }

    /// The Buie sunshape of circumsolar ratio `csr` (0 ≤ csr < 1; 0 is the bare disc).
    pub fn buie(csr: f64) -> Result<Self, CoreError> {
        if !(csr >= 0.0 && csr < 1.0) {
            return Err(CoreError::invalid("csr", format!("must be in [0, 1), got {csr}")));
        }
        // Radial density φ(θ)·θ (small angles: sin θ ≈ θ), integrated by the trapezoid rule on a
        // fine grid with a node at the disc edge, where the profile jumps.
        let (kappa, gamma) = if csr > 0.0 {
            (0.9 * (13.5 * csr).ln() * csr.powf(-0.3), 2.2 * (0.52 * csr).ln() * csr.powf(0.43) - 0.1)
        } else {
            (f64::NEG_INFINITY, 0.0)
        };
        let profile = |t: f64, disc: bool| {
            if disc {
                (0.326 * t).cos() / (0.308 * t).cos()
            } else {
                (kappa + gamma * t.ln()).exp()
            }
        };
        let n_disc = 4000;
        let n_aureole = if csr > 0.0 { 12000 } else { 0 };
        let mut theta = Vec::with_capacity(n_disc + n_aureole + 2);
        let mut density = Vec::with_capacity(theta.capacity());
        for k in 0..=n_disc {
            let t = BUIE_DISC_MRAD * k as f64 / n_disc as f64;
            theta.push(t);
            density.push(profile(t, true) * t);
        }
        for k in 0..=n_aureole {
            if n_aureole == 0 {
                break;
            }
            // The aureole's density falls steeply: nodes denser near the disc (quadratic spacing).
            let s = k as f64 / n_aureole as f64;
            let t = BUIE_DISC_MRAD + (BUIE_LIMIT_MRAD - BUIE_DISC_MRAD) * s * s;
            theta.push(t);
            density.push(profile(t, false) * t);
        }
        let mut cdf = vec![0.0; theta.len()];
        for k in 1..theta.len() {
            // At the disc edge two nodes share θ: the step adds nothing.
            cdf[k] = cdf[k - 1] + 0.5 * (density[k] + density[k - 1]) * (theta[k] - theta[k - 1]);
        }
        let total = cdf[cdf.len() - 1];
        let mut inverse_cdf = Vec::with_capacity(BUIE_TABLE);
        let mut j = 1;
        for k in 0..BUIE_TABLE {
            let u = total * k as f64 / (BUIE_TABLE - 1) as f64;
            while j < cdf.len() - 1 && cdf[j] < u {
                j += 1;
            }
            let (c0, c1) = (cdf[j - 1], cdf[j]);
            let w = if c1 > c0 { ((u - c0) / (c1 - c0)).clamp(0.0, 1.0) } else { 0.0 };
            inverse_cdf.push(1e-3 * (theta[j - 1] + w * (theta[j] - theta[j - 1])));
        }
        Ok(Sunshape::Buie { csr, inverse_cdf })
    }

    /// The largest angle (rad) a ray of this sunshape makes with the sun vector (8 σ for the
    /// Gaussian, beyond which no draw of 2⁻⁵³ resolution lands).
    pub fn max_angle(&self) -> f64 {
        match self {
            Sunshape::Pillbox { half_angle } => *half_angle,
            Sunshape::Gaussian { sigma } => 9.0 * sigma,
            Sunshape::Buie { csr, .. } => 1e-3 * if *csr > 0.0 { BUIE_LIMIT_MRAD } else { BUIE_DISC_MRAD },
        }
    }

    /// The angular offset `(a, b)` (rad, along the two axes perpendicular to the sun vector) of draw
    /// `index` of `rng`, from uniform slots 2, 3 (pillbox, Buie) or normal slot 1 (Gaussian).
    #[inline(always)]
    pub fn offset(&self, rng: &Counter, index: u64) -> (f64, f64) {
        match self {
            Sunshape::Pillbox { half_angle } => {
                let r = half_angle * rng.uniform(index, 2).sqrt();
                let (s, c) = (std::f64::consts::TAU * rng.uniform(index, 3)).sin_cos();
                (r * c, r * s)
            }
            Sunshape::Gaussian { sigma } => {
                let (a, b) = rng.normal_pair(index, 1);
                (sigma * a, sigma * b)
            }
            Sunshape::Buie { inverse_cdf, .. } => {
                let x = rng.uniform(index, 2) * (inverse_cdf.len() - 1) as f64;
                let k = (x as usize).min(inverse_cdf.len() - 2);
                let w = x - k as f64;
                let r = inverse_cdf[k] + w * (inverse_cdf[k + 1] - inverse_cdf[k]);
                let (s, c) = (std::f64::consts::TAU * rng.uniform(index, 3)).sin_cos();
                (r * c, r * s)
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
/// `θ = √(a² + b²)` (SolTrace's construction, `cos θ v + sin θ (a e1 + b e2)/θ`).
#[inline(always)]
pub fn tilt(v: V3, e1: V3, e2: V3, a: f64, b: f64) -> V3 {
    let t2 = a * a + b * b;
    if t2 == 0.0 {
        return v;
    }
    let t = t2.sqrt();
    let (s, c) = t.sin_cos();
    let k = s / t;
    [
        c * v[0] + k * (a * e1[0] + b * e2[0]),
        c * v[1] + k * (a * e1[1] + b * e2[1]),
        c * v[2] + k * (a * e1[2] + b * e2[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buie_disc_only_matches_the_disc_profile() {
        // csr = 0: all rays within 4.65 mrad, median where half the disc's radial mass lies.
        let s = Sunshape::buie(0.0).unwrap();
        let Sunshape::Buie { inverse_cdf, .. } = &s else { unreachable!() };
        assert!((inverse_cdf[inverse_cdf.len() - 1] - 4.65e-3).abs() < 1e-9);
        assert_eq!(inverse_cdf[0], 0.0);
    }

    #[test]
    fn buie_csr_is_the_aureole_fraction() {
        // CSR = aureole energy / total energy; Buie's fit reproduces the nominal χ only roughly
        // (SolTrace calibrates it), so within 30 % of the nominal value at 0.1 and 0.3.
        for csr in [0.1, 0.3] {
            let s = Sunshape::buie(csr).unwrap();
            let rng = Counter::new(3, 0);
            let n = 200_000u64;
            let out = (0..n)
                .filter(|&i| {
                    let (a, b) = s.offset(&rng, i);
                    (a * a + b * b).sqrt() > 4.65e-3
                })
                .count() as f64
                / n as f64;
            assert!((out - csr).abs() < 0.3 * csr, "csr {csr}: aureole fraction {out}");
        }
    }

    #[test]
    fn pillbox_is_uniform_over_the_disc() {
        let s = Sunshape::pillbox(4.65e-3).unwrap();
        let rng = Counter::new(1, 0);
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
        assert!(Sunshape::buie(1.5).is_err());
    }
}
