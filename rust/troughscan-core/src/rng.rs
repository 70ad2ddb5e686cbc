//! Counter-based random numbers: every draw is a pure function of (seed, stream, index), so a
//! simulation gives bit-identical results for any number of threads and any work order.

/// SplitMix64 finaliser: a bijective 64-bit mixer with good avalanche.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A deterministic source keyed by a seed; `key` selects an independent sub-stream.
#[derive(Clone, Copy, Debug)]
pub struct Counter {
    key: u64,
}

impl Counter {
    pub fn new(seed: u64, stream: u64) -> Self {
        Counter { key: mix64(mix64(seed) ^ mix64(stream.wrapping_add(0x632B_E59B_D9B4_E019))) }
    }

    /// The 64 random bits of draw `(index, slot)`.
    #[inline(always)]
    pub fn bits(&self, index: u64, slot: u64) -> u64 {
        mix64(self.key ^ mix64(index.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ slot))
    }

    /// Uniform in the open interval (0, 1).
    #[inline(always)]
    pub fn uniform(&self, index: u64, slot: u64) -> f64 {
        ((self.bits(index, slot) >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller on two uniforms of slots `2 slot` and `2 slot + 1`).
    #[inline(always)]
    pub fn normal(&self, index: u64, slot: u64) -> f64 {
        let u1 = self.uniform(index, 2 * slot);
        let u2 = self.uniform(index, 2 * slot + 1);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl Counter {
    /// Two independent standard normals from one Box–Muller transform of slot pair `slot`.
    #[inline(always)]
    pub fn normal_pair(&self, index: u64, slot: u64) -> (f64, f64) {
        let u1 = self.uniform(index, 2 * slot + 100);
        let u2 = self.uniform(index, 2 * slot + 101);
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_moments() {
        let c = Counter::new(42, 7);
        let n = 200_000u64;
        let (mut s, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let x = c.normal(i, 0);
            s += x;
            s2 += x * x;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        // 5-sigma bounds of the sample mean and variance of n standard normals.
        assert!(mean.abs() < 5.0 / (n as f64).sqrt(), "mean {mean}");
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt(), "var {var}");
    }

    #[test]
    fn streams_differ() {
        let a = Counter::new(1, 0);
        let b = Counter::new(1, 1);
        assert_ne!(a.bits(0, 0), b.bits(0, 0));
        assert_eq!(a.bits(5, 3), Counter::new(1, 0).bits(5, 3));
    }
}
