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
    /// Two independent standard normals from draws `(index, 2 slot)` and `(index, 2 slot + 1)`
    /// by inversion of the normal CDF ([`inverse_normal_cdf`]).
    #[inline(always)]
    pub fn normal_pair(&self, index: u64, slot: u64) -> (f64, f64) {
        (
            inverse_normal_cdf(self.uniform(index, 2 * slot + 100)),
            inverse_normal_cdf(self.uniform(index, 2 * slot + 101)),
        )
    }
}

/// The standard normal quantile function by Acklam's rational approximation (relative error
/// < 1.2e-9 over (0, 1), far below what a noise model needs). The central 95 % costs no
/// transcendental call.
#[inline(always)]
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] =
        [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    const P_LOW: f64 = 0.02425;
    if p > P_LOW && p < 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        let x = (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0);
        return x;
    }
    let tail = |p: f64| {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p <= P_LOW {
        tail(p)
    } else {
        -tail(1.0 - p)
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
    fn inverse_cdf_quantiles() {
        // Known quantiles of the standard normal; Acklam's approximation: |error| < 1.2e-9.
        for (p, x) in [
            (0.5, 0.0),
            (0.975, 1.959963984540054),
            (0.8413447460685429, 1.0),
            (0.001, -3.090232306167814),
            (1e-10, -6.361340902404056),
        ] {
            assert!((inverse_normal_cdf(p) - x).abs() < 1.2e-9 * x.abs().max(1.0), "p={p}");
        }
        let c = Counter::new(9, 1);
        let n = 200_000u64;
        let (mut s, mut s2, mut s4) = (0.0, 0.0, 0.0);
        for i in 0..n {
            let (a, b) = c.normal_pair(i, 0);
            for x in [a, b] {
                s += x;
                s2 += x * x;
                s4 += x * x * x * x;
            }
        }
        let m = 2.0 * n as f64;
        assert!((s / m).abs() < 5.0 / m.sqrt());
        assert!((s2 / m - 1.0).abs() < 5.0 * (2.0 / m).sqrt());
        assert!((s4 / m - 3.0).abs() < 5.0 * (96.0 / m).sqrt()); // kurtosis of a normal
    }

    #[test]
    fn streams_differ() {
        let a = Counter::new(1, 0);
        let b = Counter::new(1, 1);
        assert_ne!(a.bits(0, 0), b.bits(0, 0));
        assert_eq!(a.bits(5, 3), Counter::new(1, 0).bits(5, 3));
    }
}
