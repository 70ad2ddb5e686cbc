//! Binned sufficient statistics of the normal deviation of a cloud from the design parabola.
//!
//! Each point `p = (x, y, z)` (collector frame, metres) gets its foot point `y_s` on the profile
//! `x = y²/(4f)`: the single real root of `y_s³/(8f²) + y_s(1 − x/(2f)) − y = 0` (unique for
//! `x < 2f`), by Newton's method from `y_s = y`, as `Collector.surface_coordinates` computes it.
//! Its signed distance along the unit normal `n(y_s)` toward the focus is `h`; on the rear face
//! `h = −rear_offset`, so `d = h + rear_offset` is the deviation of the reflective face (a
//! constant thickness leaves the normal deviation unchanged).
//!
//! Points with `|d| > gate` or outside the grid are dropped. In each cell the kept values are
//! those within `clip · σ_c` of the cell median, `σ_c` the larger of the cell's robust σ
//! (1.4826 · MAD, the median absolute deviation) and the median of that σ over the module's cells
//! (a cell of a few dozen points draws a MAD well below its noise often enough to truncate the
//! variance by a few per cent otherwise); a floor of 1e-7 m keeps noise-free data. This removes multipath outliers, mixed pixels and rib
//! faces that share a cell with the shell as long as they are a minority. The statistics of each
//! cell are the number of points it received, the number kept, their mean and the sum of their
//! squared deviations from that mean: for independent Gaussian noise of variance `σ²` they are
//! sufficient for any field that is constant over the cell, and the sum of squares gives the
//! pooled within-cell estimate of `σ²`.
//!
//! Deterministic: the points of a cell are sorted by value before the median, so neither their
//! order nor the number of threads changes a result.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::memory;

/// A regular grid of cells over `(y_s, z)`: cell `(i, j)` spans `[y0 + i·dy, y0 + (i+1)·dy)` ×
/// `[z0 + j·dz, z0 + (j+1)·dz)`, stored row-major (`i·nz + j`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellGrid {
    pub y0: f64,
    pub dy: f64,
    pub ny: usize,
    pub z0: f64,
    pub dz: f64,
    pub nz: usize,
}

impl CellGrid {
    /// Check the grid: finite origin, positive finite spacings, at least one cell each way and at
    /// most 2³¹ cells.
    pub fn validate(&self) -> Result<(), CoreError> {
        if !(self.y0.is_finite() && self.z0.is_finite()) {
            return Err(CoreError::invalid("grid", "origin must be finite"));
        }
        if !(self.dy > 0.0 && self.dy.is_finite() && self.dz > 0.0 && self.dz.is_finite()) {
            return Err(CoreError::invalid(
                "cell",
                format!("cell sizes must be positive, got {} × {}", self.dy, self.dz),
            ));
        }
        if self.ny == 0 || self.nz == 0 || (self.ny as u128) * (self.nz as u128) > (1u128 << 31) {
            return Err(CoreError::invalid("cell", format!("{} × {} cells is not a usable grid", self.ny, self.nz)));
        }
        Ok(())
    }

    /// Index of the cell holding `(y, z)`, or `None` outside the grid.
    #[inline]
    pub fn cell(&self, y: f64, z: f64) -> Option<usize> {
        let u = (y - self.y0) / self.dy;
        let v = (z - self.z0) / self.dz;
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (i, j) = (u as usize, v as usize);
        (i < self.ny && j < self.nz).then_some(i * self.nz + j)
    }
}

/// The per-cell statistics (each `ny·nz`, row-major as [`CellGrid`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CellStats {
    /// Points that fell in the cell within the gate.
    pub received: Vec<u32>,
    /// Points kept by the in-cell rejection.
    pub kept: Vec<u32>,
    /// Mean deviation `d` of the kept points (m; 0 for an empty cell).
    pub mean: Vec<f64>,
    /// Sum of squared deviations of the kept points from `mean` (m²).
    pub sum_sq: Vec<f64>,
}

/// `(y_s, h)` of the point `(x, y)` for the parabola of focal length `f` (see the module doc).
#[inline]
pub fn foot_point(x: f64, y: f64, f: f64) -> (f64, f64) {
    let c1 = 1.0 - x / (2.0 * f);
    let k = 1.0 / (8.0 * f * f);
    let mut u = y;
    for _ in 0..60 {
        let g = u * (k * u * u + c1) - y;
        let du = g / (3.0 * k * u * u + c1);
        u -= du;
        if du.abs() <= 1e-15 * (1.0 + u.abs()) {
            break;
        }
    }
    let w = -u / (2.0 * f);
    let inv = 1.0 / (1.0 + w * w).sqrt();
    let h = (x - u * u / (4.0 * f)) * inv + (y - u) * w * inv;
    (u, h)
}

/// Bin `points` (collector frame, m) into `grid` by their foot point and z, with the in-cell
/// rejection described in the module doc. `f` focal length (m), `rear_offset` (m) added to `h`,
/// `gate` (m) the largest `|d|` considered, `clip` the rejection threshold in robust σ.
pub fn bin_deviation(
    points: &[[f64; 3]], f: f64, rear_offset: f64, grid: &CellGrid, gate: f64, clip: f64,
) -> Result<CellStats, CoreError> {
    if !(f > 0.0 && f.is_finite()) {
        return Err(CoreError::invalid("focal_length", format!("must be positive, got {f}")));
    }
    if !rear_offset.is_finite() {
        return Err(CoreError::invalid("rear_offset", "must be finite"));
    }
    if !(gate > 0.0 && gate.is_finite()) {
        return Err(CoreError::invalid("gate", format!("must be positive, got {gate}")));
    }
    if !(clip > 0.0) {
        return Err(CoreError::invalid("clip", format!("must be positive, got {clip}")));
    }
    grid.validate()?;
    if points.iter().any(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite())) {
        return Err(CoreError::invalid("points", "contains NaN or inf"));
    }
    if points.iter().any(|p| p[0] >= 2.0 * f) {
        return Err(CoreError::invalid(
            "points",
            format!(
                "surface coordinates need x < 2f = {} m (foot point not unique beyond the centre of curvature)",
                2.0 * f
            ),
        ));
    }
    let n_cells = grid.ny * grid.nz;
    memory::check(memory::bytes_of::<(u32, f64)>(points.len()) * 2, "the binned deviations")?;
    // Cell and deviation of every point (u32::MAX: dropped).
    let tagged: Vec<(u32, f64)> = points
        .par_iter()
        .with_min_len(1 << 14)
        .map(|p| {
            let (ys, h) = foot_point(p[0], p[1], f);
            let d = h + rear_offset;
            match grid.cell(ys, p[2]) {
                Some(c) if d.abs() <= gate => (c as u32, d),
                _ => (u32::MAX, 0.0),
            }
        })
        .collect();
    // Counting sort by cell.
    let mut start = memory::filled(n_cells + 1, 0usize, "the cell offsets")?;
    for &(c, _) in &tagged {
        if c != u32::MAX {
            start[c as usize + 1] += 1;
        }
    }
    for k in 0..n_cells {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut values = memory::filled(start[n_cells], 0.0f64, "the binned deviations")?;
    for &(c, d) in &tagged {
        if c != u32::MAX {
            let slot = &mut fill[c as usize];
            values[*slot] = d;
            *slot += 1;
        }
    }
    drop(tagged);
    let mut chunks: Vec<&mut [f64]> = Vec::with_capacity(n_cells);
    let mut rest: &mut [f64] = &mut values;
    for k in 0..n_cells {
        let (head, tail) = rest.split_at_mut(start[k + 1] - start[k]);
        chunks.push(head);
        rest = tail;
    }
    // Pass 1: each cell's median and robust σ (1.4826 MAD); the module's typical robust σ (median
    // over the cells with at least MIN_SCALE_POINTS points) floors every cell's, so that a cell
    // whose few points happen to be tight is not truncated inside its own noise.
    let scales: Vec<(f64, f64)> = chunks.par_iter_mut().with_min_len(64).map(|v| robust_scale(v)).collect();
    let mut typical: Vec<f64> =
        chunks.iter().zip(&scales).filter(|(v, _)| v.len() >= MIN_SCALE_POINTS).map(|(_, s)| s.1).collect();
    typical.sort_unstable_by(f64::total_cmp);
    let floor = if typical.is_empty() { 0.0 } else { median_sorted(&typical) };
    let per_cell: Vec<(u32, u32, f64, f64)> = chunks
        .into_par_iter()
        .zip(scales)
        .with_min_len(64)
        .map(|(v, (med, sigma))| kept_stats(v, med, (clip * sigma.max(floor)).max(1e-7)))
        .collect();
    let mut out = CellStats {
        received: Vec::with_capacity(n_cells),
        kept: Vec::with_capacity(n_cells),
        mean: Vec::with_capacity(n_cells),
        sum_sq: Vec::with_capacity(n_cells),
    };
    for (r, k, m, s) in per_cell {
        out.received.push(r);
        out.kept.push(k);
        out.mean.push(m);
        out.sum_sq.push(s);
    }
    Ok(out)
}

/// Median of a sorted slice.
fn median_sorted(v: &[f64]) -> f64 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fewest points of a cell whose robust σ enters the module's typical σ.
const MIN_SCALE_POINTS: usize = 5;

/// `(median, 1.4826·MAD)` of one cell's values (sorted in place); `(0, 0)` when empty.
fn robust_scale(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_unstable_by(f64::total_cmp);
    let med = median_sorted(v);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    dev.sort_unstable_by(f64::total_cmp);
    (med, 1.4826 * median_sorted(&dev))
}

/// `(received, kept, mean, sum of squares)` of the values within `bound` of `med`.
fn kept_stats(v: &[f64], med: f64, bound: f64) -> (u32, u32, f64, f64) {
    let n = v.len();
    if n == 0 {
        return (0, 0, 0.0, 0.0);
    }
    let (mut k, mut sum) = (0u32, 0.0);
    for &x in v.iter() {
        if (x - med).abs() <= bound {
            k += 1;
            sum += x;
        }
    }
    let mean = sum / k as f64;
    let mut ss = 0.0;
    for &x in v.iter() {
        if (x - med).abs() <= bound {
            ss += (x - mean) * (x - mean);
        }
    }
    (n as u32, k, mean, ss)
}

/// One cell on its own (its own robust σ, no floor).
#[cfg(test)]
fn robust_cell(v: &mut [f64], clip: f64) -> (u32, u32, f64, f64) {
    let (med, sigma) = robust_scale(v);
    kept_stats(v, med, (clip * sigma).max(1e-7))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foot_point_of_offset_points() {
        let f = 1.71;
        for &(ys, h) in &[(0.0, -0.0016), (1.2, 0.003), (-2.8, -0.01)] {
            let w: f64 = -ys / (2.0 * f);
            let s = (1.0 + w * w).sqrt();
            let x = ys * ys / (4.0 * f) + h / s;
            let y = ys + h * w / s;
            let (u, hh) = foot_point(x, y, f);
            assert!((u - ys).abs() < 1e-12 && (hh - h).abs() < 1e-12, "{u} {hh}");
        }
    }

    #[test]
    fn robust_cell_drops_outliers() {
        let mut v: Vec<f64> = (0..101).map(|k| 1e-3 * ((k as f64) / 50.0 - 1.0)).collect();
        v.push(0.5);
        let (r, k, m, _) = robust_cell(&mut v, 3.0);
        assert_eq!((r, k), (102, 101));
        assert!(m.abs() < 1e-12);
    }

    #[test]
    fn bins_are_deterministic_and_gated() {
        let grid = CellGrid { y0: -1.0, dy: 0.5, ny: 4, z0: -1.0, dz: 1.0, nz: 2 };
        let pts: Vec<[f64; 3]> = (0..1000)
            .map(|k| {
                let y = -0.99 + 1.98 * (k as f64) / 999.0;
                [y * y / (4.0 * 1.71), y, if k % 2 == 0 { -0.5 } else { 0.5 }]
            })
            .collect();
        let mut far = pts.clone();
        far.push([-1.0, 0.0, 0.0]); // |d| ≈ 1 m: outside the gate
        let a = bin_deviation(&pts, 1.71, 0.0, &grid, 0.1, 3.0).unwrap();
        let b = bin_deviation(&far, 1.71, 0.0, &grid, 0.1, 3.0).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.received.iter().sum::<u32>(), 1000);
        assert!(bin_deviation(&pts, 1.71, 0.0, &grid, 0.0, 3.0).is_err());
    }
}
