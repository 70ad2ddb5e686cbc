//! The random draws of one ray: slot `k` of ray `index` is the chunk's [`Counter`] draw
//! `(index, k)`, a pure function of (seed, chunk, index, slot), so a trace is the same for any
//! number of threads (and the streams are those the tracer has always drawn).

use crate::scanner::rng::{inverse_normal_cdf, Counter};

/// The draws of ray `index` of a chunk's [`Counter`].
#[derive(Clone, Copy, Debug)]
pub struct RayDraws {
    counter: Counter,
    index: u64,
}

impl RayDraws {
    #[inline(always)]
    pub fn new(chunk: &Counter, index: u64) -> Self {
        RayDraws { counter: *chunk, index }
    }

    /// Uniform in the open interval (0, 1).
    #[inline(always)]
    pub fn uniform(&self, slot: u64) -> f64 {
        self.counter.uniform(self.index, slot)
    }

    /// Two independent standard normals from slots `2 slot + 100` and `2 slot + 101`, by inversion
    /// of the normal CDF ([`inverse_normal_cdf`]: no transcendental call in the central 95 %).
    #[inline(always)]
    pub fn normal_pair(&self, slot: u64) -> (f64, f64) {
        (inverse_normal_cdf(self.uniform(2 * slot + 100)), inverse_normal_cdf(self.uniform(2 * slot + 101)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_and_rays_are_uncorrelated_uniforms() {
        // Mean 1/2 and variance 1/12 of n uniforms within 5 σ, and the lag-1 correlation between
        // neighbouring slots and between neighbouring rays within 5/√n.
        let c = Counter::new(9, 4);
        let n = 200_000u64;
        let (mut s, mut s2, mut slot_lag, mut ray_lag) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (a, b) = (RayDraws::new(&c, i), RayDraws::new(&c, i + 1));
            let x = a.uniform(0) - 0.5;
            s += x;
            s2 += x * x;
            slot_lag += x * (a.uniform(1) - 0.5);
            ray_lag += x * (b.uniform(0) - 0.5);
        }
        let nf = n as f64;
        assert!((s / nf).abs() < 5.0 * (1.0 / 12.0 / nf).sqrt());
        // var of x² for x uniform on (−1/2, 1/2): 1/80 − 1/144
        assert!((s2 / nf - 1.0 / 12.0).abs() < 5.0 * ((1.0 / 80.0 - 1.0 / 144.0) / nf).sqrt());
        for lag in [slot_lag, ray_lag] {
            assert!((lag / nf * 12.0).abs() < 5.0 / nf.sqrt(), "{lag}");
        }
    }
}
