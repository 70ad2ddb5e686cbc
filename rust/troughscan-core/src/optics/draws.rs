//! The random draws of the tracer: chunk `c` of a trace seeded `seed` is one SplitMix64 stream
//! (Steele, Lea & Flood, OOPSLA 2014; it passes BigCrush) started at a key hashed from
//! `(seed, c)`, and ray `i` of the chunk owns its [`SLOTS`] consecutive 64-bit outputs
//! `i·SLOTS … i·SLOTS + SLOTS − 1`. Output `n` is `mix64(key + n·γ)` (γ the golden-ratio increment),
//! a pure function of (seed, chunk, ray, slot) reached in one mixing step (two multiplies) with
//! no state carried between rays, so a trace is the same for any number of threads and the rays of
//! a batch draw independently. Each output gives two 32-bit uniforms (resolution 2⁻³², ample for
//! positions of 1.4 nm on a 6 m rectangle and for angles; the normal quantile of the smallest
//! reaches 6.2 σ).

use crate::scanner::rng::{inverse_normal_cdf, mix64};

/// 64-bit outputs owned by one ray (slot 0: its position on the sampling rectangle; 1: the
/// slope-error normals; 2: the specularity-error normals; 3: the sunshape's Gaussian pair or
/// tabulated radius; 4…: the unit disc's rejection attempts, one pair each).
pub const SLOTS: u64 = 64;
pub const SLOT_POSITION: u64 = 0;
pub const SLOT_SLOPE: u64 = 1;
pub const SLOT_SPECULARITY: u64 = 2;
pub const SLOT_SUNSHAPE: u64 = 3;
pub const SLOT_DISC: u64 = 4;

/// The golden-ratio increment of SplitMix64 (what [`mix64`] adds before mixing).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// The stream of one chunk of a trace.
#[derive(Clone, Copy, Debug)]
pub struct ChunkDraws {
    key: u64,
}

impl ChunkDraws {
    pub fn new(seed: u64, chunk: u64) -> Self {
        // A key for the pair, distinct from the scanner's streams (another offset constant).
        ChunkDraws {
            key: mix64(mix64(seed ^ 0x0971_C5D3_F00D_5EED) ^ mix64(chunk.wrapping_add(0x7A3E_1B29_64C8_D05F))),
        }
    }

    /// The 64 random bits of `slot` of ray `ray` (`slot < SLOTS`).
    #[inline(always)]
    pub fn bits(&self, ray: u64, slot: u64) -> u64 {
        mix64(self.key.wrapping_add(ray.wrapping_mul(SLOTS).wrapping_add(slot).wrapping_mul(GOLDEN)))
    }

    /// Two independent uniforms in the open interval (0, 1) from `slot` of ray `ray`.
    #[inline(always)]
    pub fn uniform_pair(&self, ray: u64, slot: u64) -> (f64, f64) {
        split(self.bits(ray, slot))
    }

    /// Two independent standard normals from `slot` of ray `ray`, by inversion of the normal CDF
    /// ([`inverse_normal_cdf`]: no transcendental call in the central 95 %).
    #[inline(always)]
    pub fn normal_pair(&self, ray: u64, slot: u64) -> (f64, f64) {
        let (a, b) = self.uniform_pair(ray, slot);
        (inverse_normal_cdf(a), inverse_normal_cdf(b))
    }
}

/// The high and low 32 bits of `bits` as uniforms in (0, 1) (each `(k + 1/2)·2⁻³²`).
#[inline(always)]
pub fn split(bits: u64) -> (f64, f64) {
    const SCALE: f64 = 1.0 / (1u64 << 32) as f64;
    (((bits >> 32) as f64 + 0.5) * SCALE, ((bits & 0xFFFF_FFFF) as f64 + 0.5) * SCALE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halves_slots_and_rays_are_uncorrelated_uniforms() {
        // Mean 1/2 and variance 1/12 of n uniforms within 5 σ, and the correlation between the two
        // halves of an output, between neighbouring slots and between neighbouring rays (lag 1)
        // within 5/√n.
        let c = ChunkDraws::new(9, 4);
        let n = 200_000u64;
        let (mut s, mut s2, mut half_lag, mut slot_lag, mut ray_lag) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (x, h) = c.uniform_pair(i, 0);
            let (x, h) = (x - 0.5, h - 0.5);
            s += x;
            s2 += x * x;
            half_lag += x * h;
            slot_lag += x * (c.uniform_pair(i, 1).0 - 0.5);
            ray_lag += x * (c.uniform_pair(i + 1, 0).0 - 0.5);
        }
        let nf = n as f64;
        assert!((s / nf).abs() < 5.0 * (1.0 / 12.0 / nf).sqrt());
        // var of x² for x uniform on (−1/2, 1/2): 1/80 − 1/144
        assert!((s2 / nf - 1.0 / 12.0).abs() < 5.0 * ((1.0 / 80.0 - 1.0 / 144.0) / nf).sqrt());
        for lag in [half_lag, slot_lag, ray_lag] {
            assert!((lag / nf * 12.0).abs() < 5.0 / nf.sqrt(), "{lag}");
        }
    }

    #[test]
    fn chunks_and_seeds_are_different_streams() {
        let a = ChunkDraws::new(1, 0);
        let same = (0..1000).filter(|&i| a.bits(i, 0) == ChunkDraws::new(1, 1).bits(i, 0)).count();
        let seeds = (0..1000).filter(|&i| a.bits(i, 0) == ChunkDraws::new(2, 0).bits(i, 0)).count();
        assert_eq!((same, seeds), (0, 0));
        // the extreme uniforms stay inside (0, 1)
        assert_eq!(split(0), (0.5 / 4294967296.0, 0.5 / 4294967296.0));
        let (hi, lo) = split(u64::MAX);
        assert!(hi < 1.0 && lo < 1.0);
    }

    #[test]
    fn normal_pairs_have_the_normal_moments() {
        let c = ChunkDraws::new(5, 2);
        let n = 200_000u64;
        let (mut s, mut s2, mut s4, mut cross) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (a, b) = c.normal_pair(i, SLOT_SLOPE);
            for x in [a, b] {
                s += x;
                s2 += x * x;
                s4 += x * x * x * x;
            }
            cross += a * b;
        }
        let m = 2.0 * n as f64;
        assert!((s / m).abs() < 5.0 / m.sqrt());
        assert!((s2 / m - 1.0).abs() < 5.0 * (2.0 / m).sqrt());
        assert!((s4 / m - 3.0).abs() < 5.0 * (96.0 / m).sqrt()); // kurtosis of a normal
        assert!((cross / n as f64).abs() < 5.0 / (n as f64).sqrt());
    }
}
