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
use crate::memory;
use crate::registration::grid_angles::GridAngles;
use crate::registration::normals::{pca_normal, PcaNormal};

/// An empty cell of a cell table.
pub const EMPTY: u32 = u32::MAX;
/// Rows per parallel task.
const ROW_CHUNK: usize = 8;
/// Largest half window of a grid neighbourhood: `(2·8 + 1)² = 289` cells around a point, far
/// beyond any useful normal or filter window (the paper's is 3×3).
pub const MAX_HALF_WINDOW: usize = 8;

/// Refuse a half window (`name`) beyond [`MAX_HALF_WINDOW`].
pub fn check_half_window(half: usize, name: &'static str) -> Result<(), CoreError> {
    if half > MAX_HALF_WINDOW {
        return Err(CoreError::invalid(name, format!("half window must be <= {MAX_HALF_WINDOW} cells, got {half}")));
    }
    Ok(())
}

/// Visit the cells of the `(2 half + 1)²` window around `(r0, c0)` on an `nrows × ncols` grid,
/// as `row * ncols + col`, row by row: rows clipped at the grid's edges, columns wrapped around
/// when `wrap` (a full turn) and clipped otherwise. (Plain loops: this is the inner loop of every
/// grid lookup, and a chained iterator here cost half the time of an ICP pass.)
#[inline(always)]
pub fn for_each_window_cell(
    r0: i64, c0: i64, half: usize, nrows: usize, ncols: usize, wrap: bool, mut f: impl FnMut(usize),
) {
    let h = half as i64;
    let (nr, nc) = (nrows as i64, ncols as i64);
    let (rlo, rhi) = ((r0 - h).max(0), (r0 + h).min(nr - 1));
    let (clo, chi) = (c0 - h, c0 + h);
    if clo >= 0 && chi < nc {
        for r in rlo..=rhi {
            let base = r * nc;
            for c in clo..=chi {
                f((base + c) as usize);
            }
        }
        return;
    }
    for r in rlo..=rhi {
        for c in clo..=chi {
            let c = if wrap {
                c.rem_euclid(nc)
            } else if c < 0 || c >= nc {
                continue;
            } else {
                c
            };
            f((r * nc + c) as usize);
        }
    }
}

/// The cell table of a grid: `cell[row * ncols + col]` = `value(i)` of the point `i` there,
/// `u32::MAX` where none. Errors on mismatched lengths, an unusable shape, cells outside the grid
/// and two points in one cell.
pub fn grid_cells(
    rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, value: impl Fn(usize) -> u32,
) -> Result<Vec<u32>, CoreError> {
    if rows.len() != cols.len() {
        return Err(CoreError::invalid("row", format!("{} rows but {} cols", rows.len(), cols.len())));
    }
    if nrows == 0 || ncols == 0 || nrows.saturating_mul(ncols) >= EMPTY as usize || rows.len() >= EMPTY as usize {
        return Err(CoreError::invalid(
            "grid_shape",
            format!("unusable grid shape ({nrows}, {ncols}) for {} points", rows.len()),
        ));
    }
    let mut cell = memory::filled(nrows * ncols, EMPTY, "the scan grid's cell table")?;
    for (i, (&r, &c)) in rows.iter().zip(cols).enumerate() {
        if r < 0 || c < 0 || r as usize >= nrows || c as usize >= ncols {
            return Err(CoreError::invalid(
                "row",
                format!("point {i} at ({r}, {c}) lies outside the grid ({nrows}, {ncols})"),
            ));
        }
        let k = r as usize * ncols + c as usize;
        if cell[k] != EMPTY {
            return Err(CoreError::invalid("row", format!("two points share grid cell ({r}, {c})")));
        }
        cell[k] = value(i);
    }
    Ok(cell)
}

/// Point indices arranged on the grid: `cell[row * ncols + col]`, [`EMPTY`] where nothing returned.
pub struct ScanGrid<'a> {
    points: &'a [V3],
    rows: &'a [i32],
    cols: &'a [i32],
    nrows: usize,
    ncols: usize,
    cell: Vec<u32>,
    /// Columns wrap around (a full 360° scan).
    wrap: bool,
}

impl<'a> ScanGrid<'a> {
    /// Index `points` by their grid cells. Errors on mismatched lengths, out-of-range cells and
    /// two points in one cell.
    pub fn new(
        points: &'a [V3], rows: &'a [i32], cols: &'a [i32], nrows: usize, ncols: usize, wrap: bool,
    ) -> Result<Self, CoreError> {
        if rows.len() != points.len() || cols.len() != points.len() {
            return Err(CoreError::invalid("row", "row/col lengths differ from the number of points"));
        }
        if nrows == 0 || ncols == 0 || nrows.saturating_mul(ncols) >= EMPTY as usize {
            return Err(CoreError::invalid("grid_shape", format!("unusable grid shape ({nrows}, {ncols})")));
        }
        if points.len() >= EMPTY as usize {
            return Err(CoreError::invalid("points", "too many points"));
        }
        let cell = grid_cells(rows, cols, nrows, ncols, |i| i as u32)?;
        Ok(ScanGrid { points, rows, cols, nrows, ncols, cell, wrap })
    }

    /// The points, in the order of `rows` and `cols`.
    pub fn points(&self) -> &'a [V3] {
        self.points
    }

    /// The grid cell `(row, col)` of point `i`.
    #[inline]
    pub fn cell_of(&self, i: usize) -> (i64, i64) {
        (self.rows[i] as i64, self.cols[i] as i64)
    }

    /// The point in cell `(r, c)`, if any: `None` outside the grid's rows, and outside its columns
    /// unless they wrap (a full turn), where `c` is taken modulo the columns.
    #[inline]
    pub fn at(&self, r: i64, c: i64) -> Option<usize> {
        let nc = self.ncols as i64;
        if r < 0 || r >= self.nrows as i64 {
            return None;
        }
        let c = if self.wrap {
            c.rem_euclid(nc)
        } else if c < 0 || c >= nc {
            return None;
        } else {
            c
        };
        let k = self.cell[r as usize * self.ncols + c as usize];
        (k != EMPTY).then_some(k as usize)
    }

    /// The cell table: `cell[row * ncols + col]` = index of the point there, `u32::MAX` where none.
    pub fn into_cells(self) -> Vec<u32> {
        self.cell
    }

    /// The grid's directions fitted to its points (at most [`crate::registration::grid_angles::GRID_FIT_POINTS`] of them, evenly
    /// spread): see [`GridAngles::fit`].
    pub fn angles(&self) -> Result<GridAngles, CoreError> {
        GridAngles::fit_cells(self.rows, self.cols, &self.cell, self.ncols, |i| i as u32, |k| self.points[k as usize])
    }

    /// Point-to-plane residuals of `queries` (scanner frame) against this scan's surface, found
    /// projectively: each query's direction gives its cell ([`GridAngles::cell_of`]), the nearest
    /// point of the `(2 search_half + 1)²` window around it within `max_distance` is its match,
    /// and the residual is the signed distance (along the normal facing the scanner) to the
    /// least-squares plane of the match's `(2 normal_half + 1)²` grid window — the local planes of
    /// [`normals`](Self::normals), evaluated only where asked. Returns (residual m, `NaN` where
    /// no match or no plane; distance to the match m, `inf` where none).
    pub fn plane_residuals(
        &self, angles: &GridAngles, queries: &[V3], search_half: usize, normal_half: usize, max_range_jump: f64,
        max_distance: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let max_d2 = max_distance * max_distance;
        let out: Vec<(f64, f64)> = queries
            .par_chunks(4096)
            .flat_map_iter(|qs| {
                let mut nb = Vec::with_capacity((2 * normal_half + 1) * (2 * normal_half + 1));
                qs.iter()
                    .map(|&q| {
                        let Some((r0, c0)) = angles.nearest_cell(q) else {
                            return (f64::NAN, f64::INFINITY);
                        };
                        let mut best = (max_d2, EMPTY);
                        for_each_window_cell(r0, c0, search_half, self.nrows, self.ncols, self.wrap, |cell| {
                            let k = self.cell[cell];
                            if k == EMPTY {
                                return;
                            }
                            let d = crate::geom::sub(q, self.points[k as usize]);
                            let d2 = dot(d, d);
                            if d2 < best.0 || (d2 == best.0 && best.1 == EMPTY) {
                                best = (d2, k);
                            }
                        });
                        if best.1 == EMPTY {
                            return (f64::NAN, f64::INFINITY);
                        }
                        let k = best.1 as usize;
                        self.neighbours(k, normal_half, max_range_jump, &mut nb);
                        let at = self.points[k];
                        let r = match pca_normal(nb.iter().copied(), Some([0.0; 3]), at) {
                            Some(pl) => dot(pl.normal, crate::geom::sub(q, at)) - pl.offset,
                            None => f64::NAN,
                        };
                        (r, best.0.sqrt())
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        out.into_iter().unzip()
    }

    /// Grid neighbours of point `i` within `half` cells (itself included) whose range differs from
    /// point `i`'s by at most `max_range_jump`, written to `out` (cleared first).
    fn neighbours(&self, i: usize, half: usize, max_range_jump: f64, out: &mut Vec<V3>) {
        out.clear();
        // (ranges computed here rather than stored: a table for a full scan is 50 MB of memory
        // to fill, a square root per neighbour is cheaper)
        let range0 = norm(self.points[i]);
        for_each_window_cell(
            self.rows[i] as i64,
            self.cols[i] as i64,
            half,
            self.nrows,
            self.ncols,
            self.wrap,
            |cell| {
                let k = self.cell[cell];
                if k != EMPTY {
                    let q = self.points[k as usize];
                    if (norm(q) - range0).abs() <= max_range_jump {
                        out.push(q);
                    }
                }
            },
        );
    }

    /// PCA normals from each point's `(2 half + 1)²` grid window, facing the scanner (origin).
    /// `[0, 0, 0]` (variation NaN) where fewer than 3 neighbours remain.
    pub fn normals(&self, half: usize, max_range_jump: f64) -> Vec<PcaNormal> {
        self.per_point(
            half,
            |i, nb| pca_normal(nb.iter().copied(), Some([0.0; 3]), self.points[i]).unwrap_or_default(),
            max_range_jump,
        )
    }

    /// The mild low-pass filter: each point moved along its beam onto the least-squares plane of
    /// its grid window (depth edges excluded). The high-spatial-frequency ranging noise drops (by
    /// about the square root of the window's point count) while a smooth shape is kept; unlike a
    /// plain mean of ranges, the plane fit is unbiased on slanted surfaces and one-sided windows.
    /// Points with fewer than 3 neighbours, or whose beam grazes the plane, are kept as they are.
    pub fn lowpass(&self, half: usize, max_range_jump: f64) -> Vec<V3> {
        self.per_point(
            half,
            |i, nb| {
                let p = self.points[i];
                let Some(plane) = pca_normal(nb.iter().copied(), None, p) else {
                    return p;
                };
                let rn = dot(plane.normal, p);
                if !(rn.abs() > 0.1 * norm(p)) {
                    return p;
                }
                // p + s p lies on the plane: normal · (s p) = offset (the plane's distance from p).
                add(p, scale(p, plane.offset / rn))
            },
            max_range_jump,
        )
    }

    /// Apply `f(i, neighbours of i)` to every point, in parallel over fixed blocks of points.
    fn per_point<T: Send + Copy + Default, F: Fn(usize, &[V3]) -> T + Sync>(
        &self, half: usize, f: F, max_range_jump: f64,
    ) -> Vec<T> {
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
        let rng = crate::scanner::rng::Counter::new(3, 0);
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
    fn grid_angles_and_plane_residuals_on_a_wall() {
        let (p, r, c) = wall(40, 60, |_| 0.0);
        let g = ScanGrid::new(&p, &r, &c, 40, 60, false).unwrap();
        let a = g.angles().unwrap();
        // wall(): elevation (i − 20)·0.01, so el_top = −0.2 and del = −0.01; azimuth (j − 30)·0.01
        assert!((a.del + 0.01).abs() < 1e-12 && (a.el_top + 0.2).abs() < 1e-12, "{a:?}");
        assert!((a.daz - 0.01).abs() < 1e-12 && (a.az0 + 0.3).abs() < 1e-12, "{a:?}");
        let (rf, cf) = a.cell_of(p[13 * 60 + 17]);
        assert!((rf - 13.0).abs() < 1e-3 && (cf - 17.0).abs() < 1e-3, "{rf} {cf}");
        // Points 3 mm behind the wall (x = 5.003), off the grid's rays; one far off, one behind the scanner.
        let mut q: Vec<V3> = (0..50).map(|k| [5.003, -0.2 + 0.008 * k as f64, 0.1 - 0.003 * k as f64]).collect();
        q.push([6.0, 0.0, 0.0]);
        q.push([-5.0, 0.0, 0.0]);
        let (res, dist) = g.plane_residuals(&a, &q, 1, 1, 0.1, 0.1);
        for k in 0..50 {
            // the normal faces the scanner (−x): a point farther away is on the negative side
            assert!((res[k] + 0.003).abs() < 1e-9, "{k}: {}", res[k]);
            assert!(dist[k] >= 0.003 - 1e-12 && dist[k] < 0.05, "{k}: {}", dist[k]);
        }
        assert!(res[50].is_nan() && dist[50].is_infinite());
        assert!(res[51].is_nan() && dist[51].is_infinite());
    }

    #[test]
    fn bad_grids_are_refused() {
        let p = vec![[1.0, 0.0, 0.0]; 2];
        assert!(ScanGrid::new(&p, &[0, 0], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0, 5], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0], &[0, 0], 2, 2, false).is_err());
        assert!(ScanGrid::new(&p, &[0, 1], &[0, 0], 0, 2, false).is_err());
        assert!(check_half_window(MAX_HALF_WINDOW, "half_window").is_ok());
        assert!(matches!(
            check_half_window(1 << 40, "half_window"),
            Err(CoreError::InvalidInput { arg: "half_window", .. })
        ));
    }

    #[test]
    fn thinning_and_windows_are_checked_before_use() {
        use crate::registration::target::Target;
        let p = vec![[1.0, 0.0, 0.0], [1.0, 0.1, 0.0]];
        let (r, c) = ([0, 0], [0, 1]);
        let run = |stride, half| Target::from_scan_grid(&p, &r, &c, 1, 2, Some(false), stride, half, 0.05, 1);
        for (stride, half, arg) in
            [(0, 1, "stride"), (3, 1, "stride"), (1 << 33, 1, "stride"), (1, 1 << 40, "normal_half")]
        {
            match run(stride, half) {
                Err(CoreError::InvalidInput { arg: a, .. }) => assert_eq!(a, arg),
                Err(e) => panic!("{e}"),
                Ok(_) => panic!("stride {stride} half {half} accepted"),
            }
        }
    }
}
