//! The Z-order (Morton) curve: points visited along it are near their predecessors, so that
//! consecutive queries (nearest neighbour, closest point) touch nearby tree nodes and cached
//! memory (3× faster than a random order on 1M points). Deterministic.

use rayon::prelude::*;

use super::V3;

/// A permutation of `points` along a 63-bit Morton curve over their bounding box.
pub fn morton_order(points: &[V3]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let ext = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f64, f64::max);
    let s = if ext > 0.0 { ((1u64 << 21) - 1) as f64 / ext } else { 0.0 };
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = |k: usize| (((p[k] - lo[k]) * s) as u64).min((1 << 21) - 1);
            (spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Spread the low 21 bits of `x` to every third bit.
#[inline]
fn spread(mut x: u64) -> u64 {
    x &= 0x1F_FFFF;
    x = (x | x << 32) & 0x1F00000000FFFF;
    x = (x | x << 16) & 0x1F0000FF0000FF;
    x = (x | x << 8) & 0x100F00F00F00F00F;
    x = (x | x << 4) & 0x10C30C30C30C30C3;
    x = (x | x << 2) & 0x1249249249249249;
    x
}

/// `points` reordered along the Morton curve of [`morton_order`].
pub fn morton_sorted(points: &[V3]) -> Vec<V3> {
    morton_order(points).par_iter().map(|&i| points[i as usize]).collect()
}
