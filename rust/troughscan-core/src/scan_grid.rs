//! The scanner's row/column grid as a neighbourhood structure.
//!
//! A terrestrial laser scan is a range image: point `(row, col)` has its grid neighbours at
//! `(row ± i, col ± j)`. Neighbourhoods on the grid cost no search, so normals and the paper's mild
//! low-pass filter (§3.2.1) are cheap on a raw scan. Neighbours across a depth edge (range jump
//! larger than `max_range_jump`) are not neighbours on the surface and are left out. Points are in
//! the scanner frame (the beam leaves the origin), metres.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{add, dot, norm, scale, V3};
use crate::normals::{pca_normal, PcaNormal};

const EMPTY: u32 = u32::MAX;
/// Rows per parallel task.
const ROW_CHUNK: usize = 8;

/// Point indices arranged on the grid: `cell[row * ncols + col]`, [`EMPTY`] where nothing returned.
pub struct ScanGrid<'a> {
    points: &'a [V3],
    rows: &'a [i32],
    cols: &'a [i32],
    nrows: usize,
    ncols: usize,
    cell: Vec<u32>,
    /// Range (distance from the scanner) of every point.
    range: Vec<f64>,
    /// Columns wrap around (a full 360° scan).
    wrap: bool,
}

impl<'a> ScanGrid<'a> {
    /// Index `points` by their grid cells. Errors on mismatched lengths, out-of-range cells and
    /// two points in one cell.
    pub fn new(points: &'a [V3], rows: &'a [i32], cols: &'a [i32], nrows: usize, ncols: usize, wrap: bool) -> Result<Self, CoreError> {
        if rows.len() != points.len() || cols.len() != points.len() {
            return Err(CoreError::invalid("row", "row/col lengths differ from the number of points"));
        }
        if nrows == 0 || ncols == 0 || nrows.saturating_mul(ncols) >= EMPTY as usize {
            return Err(CoreError::invalid("grid_shape", format!("unusable grid shape ({nrows}, {ncols})")));
        }
        if points.len() >= EMPTY as usize {
            return Err(CoreError::invalid("points", "too many points"));
        }
        let mut cell = vec![EMPTY; nrows * ncols];
        for (i, (&r, &c)) in rows.iter().zip(cols).enumerate() {
            if r < 0 || c < 0 || r as usize >= nrows || c as usize >= ncols {
                return Err(CoreError::invalid("row", format!("point {i} at ({r}, {c}) lies outside the grid ({nrows}, {ncols})")));
            }
            let k = r as usize * ncols + c as usize;
            if cell[k] != EMPTY {
                return Err(CoreError::invalid("row", format!("points {} and {i} share grid cell ({r}, {c})", cell[k])));
            }
            cell[k] = i as u32;
        }
        let range = points.par_iter().map(|p| norm(*p)).collect();
        Ok(ScanGrid { points, rows, cols, nrows, ncols, cell, range, wrap })
    }

    /// Grid neighbours of point `i` within `half` cells (itself included) whose range differs from
    /// point `i`'s by at most `max_range_jump`, written to `out` (cleared first).
    fn neighbours(&self, i: usize, half: usize, max_range_jump: f64, out: &mut Vec<V3>) {
        out.clear();
        let r0 = self.rows[i] as i64;
        let c0 = self.cols[i] as i64;
        let range0 = self.range[i];
        let h = half as i64;
        let (nr, nc) = (self.nrows as i64, self.ncols as i64);
        for r in (r0 - h).max(0)..=(r0 + h).min(nr - 1) {
            let base = (r * nc) as usize;
            for dc in -h..=h {
                let c = c0 + dc;
                let c = if self.wrap {
                    c.rem_euclid(nc)
                } else if c < 0 || c >= nc {
                    continue;
                } else {
                    c
                };
                let k = self.cell[base + c as usize];
                if k != EMPTY && (self.range[k as usize] - range0).abs() <= max_range_jump {
                    out.push(self.points[k as usize]);
                }
            }
        }
    }

    /// PCA normals from each point's `(2 half + 1)²` grid window, facing the scanner (origin).
    /// `[0, 0, 0]` (variation NaN) where fewer than 3 neighbours remain.
    pub fn normals(&self, half: usize, max_range_jump: f64) -> Vec<PcaNormal> {
        self.per_point(half, |i, nb| pca_normal(nb.iter().copied(), Some([0.0; 3]), self.points[i]).unwrap_or_default(), max_range_jump)
    }

    /// The mild low-pass filter: each point moved along its beam onto the least-squares plane of
    /// its grid window (depth edges excluded). The high-spatial-frequency ranging noise drops (by
    /// about the square root of the window's point count) while a smooth shape is kept; unlike a
    /// plain mean of ranges, the plane fit is unbiased on slanted surfaces and one-sided windows.
    /// Points with fewer than 3 neighbours, or whose beam grazes the plane, are kept as they are.
    pub fn lowpass(&self, half: usize, max_range_jump: f64) -> Vec<V3> {
        self.per_point(half, |i, nb| {
            let p = self.points[i];
            let Some(plane) = pca_normal(nb.iter().copied(), None, p) else { return p };
            let rn = dot(plane.normal, p);
            if !(rn.abs() > 0.1 * norm(p)) {
                return p;
            }
            // p + s p lies on the plane: normal · (s p) = offset (the plane's distance from p).
            add(p, scale(p, plane.offset / rn))
        }, max_range_jump)
    }

    /// Apply `f(i, neighbours of i)` to every point, in parallel over fixed blocks of points.
    fn per_point<T: Send + Copy + Default, F: Fn(usize, &[V3]) -> T + Sync>(&self, half: usize, f: F, max_range_jump: f64) -> Vec<T> {
        let mut out = vec![T::default(); self.points.len()];
        let block = ROW_CHUNK * self.ncols;
        out.par_chunks_mut(block).enumerate().for_each(|(b, o)| {
            let mut nb = Vec::with_capacity((2 * half + 1) * (2 * half + 1));
            for (j, v) in o.iter_mut().enumerate() {
                let i = b * block + j;
                self.neighbours(i, half, max_range_jump, &mut nb);
                *v = f(i, &nb);
            }
        });
        out
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::dot;

    /// A wall x = 5 scanned on a small grid from the origin.
    fn wall(nr: usize, nc: usize, noise: impl Fn(usize) -> f64) -> (Vec<V3>, Vec<i32>, Vec<i32>) {
        let (mut p, mut r, mut c) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..nr {
            for j in 0..nc {
                let el = (i as f64 - nr as f64 / 2.0) * 0.01;
                let az = (j as f64 - nc as f64 / 2.0) * 0.01;
                let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
                let t = 5.0 / d[0];
                let k = p.len();
                p.push(scale(d, t + noise(k)));
                r.push(i as i32);
                c.push(j as i32);
            }
        }
        (p, r, c)
    }

    #[test]
    fn grid_normals_face_the_scanner() {
        let (p, r, c) = wall(20, 30, |_| 0.0);
        let g = ScanGrid::new(&p, &r, &c, 20, 30, false).unwrap();
        for n in g.normals(2, 0.1) {
            assert!((dot(n.normal, [-1.0, 0.0, 0.0]) - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn lowpass_reduces_noise_and_keeps_edges() {
        let rng = crate::rng::Counter::new(3, 0);
        let noise = |k: usize| 0.003 * rng.normal(k as u64, 0);
        let (clean, _, _) = wall(40, 60, |_| 0.0);
        let (mut p, r, c) = wall(40, 60, noise);
        let step = |k: usize| if c[k] >= 30 { 1.0 } else { 0.0 };
        // A depth edge: the right half is 1 m farther.
        for (k, q) in p.iter_mut().enumerate() {
            *q = scale(*q, (norm(*q) + step(k)) / norm(*q));
        }
        let g = ScanGrid::new(&p, &r, &c, 40, 60, false).unwrap();
        let f = g.lowpass(1, 0.1);
        let (mut before, mut after, mut worst, mut n) = (0.0, 0.0, 0.0f64, 0.0);
        for k in 0..p.len() {
            let truth = norm(clean[k]) + step(k);
            before += (norm(p[k]) - truth).powi(2);
            after += (norm(f[k]) - truth).powi(2);
            worst = worst.max((norm(f[k]) - truth).abs());
            n += 1.0;
        }
        let (before, after) = ((before / n).sqrt(), (after / n).sqrt());
        // A 3×3 mean divides white noise by 3 in the interior (less at the borders).
        assert!(after < 0.45 * before, "{after} vs {before}");
        assert!(worst < 0.012, "the edge leaked: {worst}");
    }

    #[test]
    fn bad_grids_are_refused() {
        let p = vec![[1.0, 0.0, 0.0]; 2];
        assert!(ScanGrid::new(&p, &[0, 0], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0, 5], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0, 1], &[0, 0], 0, 2, false).is_err());
    }
}
