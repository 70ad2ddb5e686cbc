//! M3C2-style cylinder statistics of one cloud at many core points (Lague et al. 2013), with the
//! normals given (the design surface's: no normal estimation from noisy points).
//!
//! A point `p` is in the cylinder of core point `c` with unit axis `n`, radius `r` and half
//! depth `h` when its axial coordinate `a = (p − c)·n` has `|a| ≤ h` and its distance from the
//! axis `|p − c − a n| ≤ r` — the cylinder py4dgeo's M3C2 uses (`cyl_radius`, `max_distance`).
//! Per core point the statistics of the points' `a` are returned: count, mean, median, sample
//! standard deviation (n − 1) and interquartile range (numpy's linear quantiles).
//!
//! The points are binned once by their `(y, z)` coordinates into a regular grid
//! ([`CellGrid`], cells of `r/2`) sorted by cell (a counting sort; points outside the grid
//! cannot lie in any cylinder and are dropped). A point in the cylinder has
//! `|p_y − c_y| ≤ r + h·|n_y|` and `|p_z − c_z| ≤ r + h·|n_z|` (the tangential part is at most
//! `r` along any direction, the axial at most `h·|n_k|`), so each core point reads only the
//! cells of that window: contiguous runs of the sorted points, one per y row.
//!
//! Deterministic: the candidates are visited in cell order, the mean and the sum of squares are
//! sums in that order, and the order statistics are values (selection, not a sort by thread), so
//! the number of threads never changes a result.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::memory;
use crate::surface::bins::CellGrid;

/// Per core point statistics of the axial coordinate of the points in its cylinder (m); NaN
/// where undefined (no point; the standard deviation of fewer than two).
#[derive(Debug, Clone, PartialEq)]
pub struct CylinderStats {
    pub count: Vec<u32>,
    pub mean: Vec<f64>,
    pub median: Vec<f64>,
    pub std: Vec<f64>,
    pub iqr: Vec<f64>,
}

/// A cloud binned by `(y, z)` for cylinder queries.
pub struct CylinderIndex {
    grid: CellGrid,
    /// `start[k]..start[k + 1]`: the points of cell `k` in `sorted`.
    start: Vec<usize>,
    sorted: Vec<[f64; 3]>,
}

fn finite3(p: &[f64; 3]) -> bool {
    p[0].is_finite() && p[1].is_finite() && p[2].is_finite()
}

impl CylinderIndex {
    /// Bin `points` (m) into `grid` by `(y, z)`. Errors on a non-finite point or an unusable grid.
    pub fn new(points: &[[f64; 3]], grid: CellGrid) -> Result<CylinderIndex, CoreError> {
        grid.validate()?;
        if !points.par_iter().with_min_len(1 << 14).all(finite3) {
            return Err(CoreError::invalid("points", "contains NaN or inf"));
        }
        let n_cells = grid.ny * grid.nz;
        memory::check(
            memory::bytes_of::<u32>(points.len()) + memory::bytes_of::<[f64; 3]>(points.len()),
            "the binned cloud",
        )?;
        let cells: Vec<u32> = points
            .par_iter()
            .with_min_len(1 << 14)
            .map(|p| grid.cell(p[1], p[2]).map_or(u32::MAX, |c| c as u32))
            .collect();
        let mut start = memory::filled(n_cells + 1, 0usize, "the cell offsets")?;
        for &c in &cells {
            if c != u32::MAX {
                start[c as usize + 1] += 1;
            }
        }
        for k in 0..n_cells {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut sorted = memory::filled(start[n_cells], [0.0f64; 3], "the binned cloud")?;
        for (p, &c) in points.iter().zip(&cells) {
            if c != u32::MAX {
                let slot = &mut fill[c as usize];
                sorted[*slot] = *p;
                *slot += 1;
            }
        }
        Ok(CylinderIndex { grid, start, sorted })
    }

    /// Points kept in the grid.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// No point fell in the grid.
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    /// The statistics of every cylinder (`cores[i]`, unit axis `normals[i]`, `radius`,
    /// half depth `depth`; m). Errors on mismatched lengths, non-finite or non-unit input.
    pub fn cylinders(
        &self, cores: &[[f64; 3]], normals: &[[f64; 3]], radius: f64, depth: f64,
    ) -> Result<CylinderStats, CoreError> {
        check_cylinders(cores, normals, radius, depth)?;
        let g = &self.grid;
        let r2 = radius * radius;
        let per: Vec<(u32, f64, f64, f64, f64)> = cores
            .par_iter()
            .zip(normals.par_iter())
            .with_min_len(256)
            .map_init(Vec::<f64>::new, |buf, (c, n)| {
                buf.clear();
                let wy = radius + depth * n[1].abs();
                let wz = radius + depth * n[2].abs();
                let cell_lo = |v: f64, o: f64, s: f64| ((v - o) / s).floor();
                let i0 = cell_lo(c[1] - wy, g.y0, g.dy).max(0.0);
                let i1 = cell_lo(c[1] + wy, g.y0, g.dy).min(g.ny as f64 - 1.0);
                let j0 = cell_lo(c[2] - wz, g.z0, g.dz).max(0.0);
                let j1 = cell_lo(c[2] + wz, g.z0, g.dz).min(g.nz as f64 - 1.0);
                if i1 >= i0 && j1 >= j0 {
                    let (i0, i1, j0, j1) = (i0 as usize, i1 as usize, j0 as usize, j1 as usize);
                    for i in i0..=i1 {
                        let lo = self.start[i * g.nz + j0];
                        let hi = self.start[i * g.nz + j1 + 1];
                        for p in &self.sorted[lo..hi] {
                            let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                            let a = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                            if a.abs() <= depth && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - a * a <= r2 {
                                buf.push(a);
                            }
                        }
                    }
                }
                summarize(buf)
            })
            .collect();
        let mut out = CylinderStats {
            count: Vec::with_capacity(per.len()),
            mean: Vec::with_capacity(per.len()),
            median: Vec::with_capacity(per.len()),
            std: Vec::with_capacity(per.len()),
            iqr: Vec::with_capacity(per.len()),
        };
        for (k, m, med, s, q) in per {
            out.count.push(k);
            out.mean.push(m);
            out.median.push(med);
            out.std.push(s);
            out.iqr.push(q);
        }
        Ok(out)
    }
}

fn check_cylinders(cores: &[[f64; 3]], normals: &[[f64; 3]], radius: f64, depth: f64) -> Result<(), CoreError> {
    if cores.len() != normals.len() {
        return Err(CoreError::invalid(
            "normals",
            format!("{} normals for {} core points", normals.len(), cores.len()),
        ));
    }
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(CoreError::invalid("radius", format!("must be positive, got {radius}")));
    }
    if !(depth > 0.0 && depth.is_finite()) {
        return Err(CoreError::invalid("depth", format!("must be positive, got {depth}")));
    }
    if !cores.iter().all(finite3) {
        return Err(CoreError::invalid("core_points", "contains NaN or inf"));
    }
    if !normals.iter().all(|n| finite3(n) && ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-6) {
        return Err(CoreError::invalid("normals", "must be finite unit vectors"));
    }
    Ok(())
}

/// The grid that covers every cylinder of `cores` (radius, half depth; m) with cells of
/// `radius / 2`.
pub fn covering_grid(cores: &[[f64; 3]], radius: f64, depth: f64) -> Result<CellGrid, CoreError> {
    if cores.is_empty() {
        return Err(CoreError::invalid("core_points", "no core points"));
    }
    check_cylinders(&[], &[], radius, depth)?;
    if !cores.iter().all(finite3) {
        return Err(CoreError::invalid("core_points", "contains NaN or inf"));
    }
    let reach = radius + depth;
    let (mut ylo, mut yhi, mut zlo, mut zhi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for c in cores {
        ylo = ylo.min(c[1]);
        yhi = yhi.max(c[1]);
        zlo = zlo.min(c[2]);
        zhi = zhi.max(c[2]);
    }
    let cell = 0.5 * radius;
    let (y0, z0) = (ylo - reach, zlo - reach);
    let ny = ((yhi + reach - y0) / cell).ceil() as usize + 1;
    let nz = ((zhi + reach - z0) / cell).ceil() as usize + 1;
    let grid = CellGrid { y0, dy: cell, ny, z0, dz: cell, nz };
    grid.validate()?;
    Ok(grid)
}

/// The cylinder statistics of `points` at `cores` (see the module doc), binning the points once.
pub fn cylinder_stats(
    points: &[[f64; 3]], cores: &[[f64; 3]], normals: &[[f64; 3]], radius: f64, depth: f64,
) -> Result<CylinderStats, CoreError> {
    check_cylinders(cores, normals, radius, depth)?;
    let grid = covering_grid(cores, radius, depth)?;
    CylinderIndex::new(points, grid)?.cylinders(cores, normals, radius, depth)
}

/// `(count, mean, median, std, iqr)` of the values (reordered in place).
fn summarize(v: &mut [f64]) -> (u32, f64, f64, f64, f64) {
    let n = v.len();
    if n == 0 {
        return (0, f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let std =
        if n > 1 { (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64).sqrt() } else { f64::NAN };
    let median = quantile(v, 0.5);
    let iqr = quantile(v, 0.75) - quantile(v, 0.25);
    (n as u32, mean, median, std, iqr)
}

/// The `q` quantile by linear interpolation between order statistics (numpy's default).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    let n = v.len();
    let h = q * (n - 1) as f64;
    let k = h.floor() as usize;
    let (_, &mut lo, rest) = v.select_nth_unstable_by(k, f64::total_cmp);
    if k + 1 >= n {
        return lo;
    }
    let hi = rest.iter().copied().fold(f64::INFINITY, f64::min);
    lo + (h - k as f64) * (hi - lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat patch x = a at a regular (y, z) lattice of 1 mm.
    fn plane(a: f64) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        for i in -100..=100 {
            for j in -100..=100 {
                v.push([a + 1e-4 * ((i * 7 + j * 3) % 5) as f64, i as f64 * 1e-3, j as f64 * 1e-3]);
            }
        }
        v
    }

    #[test]
    fn counts_and_statistics_match_brute_force() {
        let pts = plane(0.01);
        let cores = vec![[0.0, 0.0, 0.0], [0.0, 0.03, -0.02], [0.0, 0.2, 0.0]];
        let normals = vec![[1.0, 0.0, 0.0]; 3];
        // 20.5 mm: no lattice point lies on a rim (ties would fall either way by rounding).
        let s = cylinder_stats(&pts, &cores, &normals, 0.0205, 0.05).unwrap();
        for (k, c) in cores.iter().enumerate() {
            let mut vals: Vec<f64> = pts
                .iter()
                .filter(|p| {
                    (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2) <= 0.0205 * 0.0205 && (p[0] - c[0]).abs() <= 0.05
                })
                .map(|p| p[0] - c[0])
                .collect();
            assert_eq!(s.count[k] as usize, vals.len());
            if vals.is_empty() {
                assert!(s.mean[k].is_nan());
                continue;
            }
            vals.sort_by(f64::total_cmp);
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            assert!((s.mean[k] - mean).abs() < 1e-12);
            let n = vals.len();
            let med = if n % 2 == 1 { vals[n / 2] } else { 0.5 * (vals[n / 2 - 1] + vals[n / 2]) };
            assert!((s.median[k] - med).abs() < 1e-12);
        }
        assert_eq!(s.count[2], 0);
    }

    #[test]
    fn tilted_axis_and_depth() {
        let pts = plane(0.03);
        let t = 0.3f64;
        let n = [t.cos(), t.sin(), 0.0];
        // The tilted axis meets the plane 30/cos t ≈ 31.4 mm out; within the radius the plane stays
        // more than 25 mm away along it.
        let s = cylinder_stats(&pts, &[[0.0, 0.0, 0.0]], &[n], 0.02, 0.005).unwrap();
        assert!(s.count[0] == 0, "plane is > 20 mm away along the axis, depth 5 mm");
        // Half depth 50 mm holds it: the plane's cut is symmetric about the axis's crossing, so the
        // mean is 30/cos t mm (to the plane's ±0.4 mm texture).
        let s = cylinder_stats(&pts, &[[0.0, 0.0, 0.0]], &[n], 0.02, 0.05).unwrap();
        assert!(s.count[0] > 0 && (s.mean[0] - 0.03 / t.cos()).abs() < 1e-3);
    }

    #[test]
    fn refuses_bad_input() {
        let pts = plane(0.0);
        assert!(cylinder_stats(&pts, &[], &[], 0.02, 0.05).is_err());
        assert!(cylinder_stats(&pts, &[[0.0; 3]], &[[2.0, 0.0, 0.0]], 0.02, 0.05).is_err());
        assert!(cylinder_stats(&pts, &[[0.0; 3]], &[[1.0, 0.0, 0.0]], -1.0, 0.05).is_err());
        assert!(cylinder_stats(&[[f64::NAN, 0.0, 0.0]], &[[0.0; 3]], &[[1.0, 0.0, 0.0]], 0.02, 0.05).is_err());
        assert!(cylinder_stats(&pts, &[[0.0; 3]], &[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 0.02, 0.05).is_err());
    }

    #[test]
    fn quantiles_are_numpy_linear() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&mut v, 0.25), 1.75);
        assert_eq!(quantile(&mut v, 0.5), 2.5);
        assert_eq!(quantile(&mut v, 1.0), 4.0);
    }
}
