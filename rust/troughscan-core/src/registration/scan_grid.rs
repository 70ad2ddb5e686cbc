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
use crate::registration::normals::{pca_normal, PcaNormal};

/// An empty cell of a cell table.
pub const EMPTY: u32 = u32::MAX;
/// Rows per parallel task.
const ROW_CHUNK: usize = 8;

/// Visit the cells of the `(2 half + 1)²` window around `(r0, c0)` on an `nrows × ncols` grid,
/// as `row * ncols + col`, row by row: rows clipped at the grid's edges, columns wrapped around
/// when `wrap` (a full turn) and clipped otherwise. (Plain loops: this is the inner loop of every
/// grid lookup, and a chained iterator here cost half the time of an ICP pass.)
#[inline(always)]
pub fn for_each_window_cell(
    r0: i64,
    c0: i64,
    half: usize,
    nrows: usize,
    ncols: usize,
    wrap: bool,
    mut f: impl FnMut(usize),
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
    rows: &[i32],
    cols: &[i32],
    nrows: usize,
    ncols: usize,
    value: impl Fn(usize) -> u32,
) -> Result<Vec<u32>, CoreError> {
    if rows.len() != cols.len() {
        return Err(CoreError::invalid(
            "row",
            format!("{} rows but {} cols", rows.len(), cols.len()),
        ));
    }
    if nrows == 0 || ncols == 0 || nrows.saturating_mul(ncols) >= EMPTY as usize || rows.len() >= EMPTY as usize {
        return Err(CoreError::invalid(
            "grid_shape",
            format!("unusable grid shape ({nrows}, {ncols}) for {} points", rows.len()),
        ));
    }
    let mut cell = vec![EMPTY; nrows * ncols];
    for (i, (&r, &c)) in rows.iter().zip(cols).enumerate() {
        if r < 0 || c < 0 || r as usize >= nrows || c as usize >= ncols {
            return Err(CoreError::invalid(
                "row",
                format!("point {i} at ({r}, {c}) lies outside the grid ({nrows}, {ncols})"),
            ));
        }
        let k = r as usize * ncols + c as usize;
        if cell[k] != EMPTY {
            return Err(CoreError::invalid(
                "row",
                format!("two points share grid cell ({r}, {c})"),
            ));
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
        points: &'a [V3],
        rows: &'a [i32],
        cols: &'a [i32],
        nrows: usize,
        ncols: usize,
        wrap: bool,
    ) -> Result<Self, CoreError> {
        if rows.len() != points.len() || cols.len() != points.len() {
            return Err(CoreError::invalid(
                "row",
                "row/col lengths differ from the number of points",
            ));
        }
        if nrows == 0 || ncols == 0 || nrows.saturating_mul(ncols) >= EMPTY as usize {
            return Err(CoreError::invalid(
                "grid_shape",
                format!("unusable grid shape ({nrows}, {ncols})"),
            ));
        }
        if points.len() >= EMPTY as usize {
            return Err(CoreError::invalid("points", "too many points"));
        }
        let cell = grid_cells(rows, cols, nrows, ncols, |i| i as u32)?;
        Ok(ScanGrid {
            points,
            rows,
            cols,
            nrows,
            ncols,
            cell,
            wrap,
        })
    }

    /// The cell table: `cell[row * ncols + col]` = index of the point there, `u32::MAX` where none.
    pub fn into_cells(self) -> Vec<u32> {
        self.cell
    }

    /// The grid's directions fitted to its points (at most [`GRID_FIT_POINTS`] of them, evenly
    /// spread): see [`GridAngles::fit`].
    pub fn angles(&self) -> Result<GridAngles, CoreError> {
        GridAngles::fit_cells(
            self.rows,
            self.cols,
            &self.cell,
            self.ncols,
            |i| i as u32,
            |k| self.points[k as usize],
        )
    }

    /// Point-to-plane residuals of `queries` (scanner frame) against this scan's surface, found
    /// projectively: each query's direction gives its cell ([`GridAngles::cell_of`]), the nearest
    /// point of the `(2 search_half + 1)²` window around it within `max_distance` is its match,
    /// and the residual is the signed distance (along the normal facing the scanner) to the
    /// least-squares plane of the match's `(2 normal_half + 1)²` grid window — the local planes of
    /// [`normals`](Self::normals), evaluated only where asked. Returns (residual m, `NaN` where
    /// no match or no plane; distance to the match m, `inf` where none).
    pub fn plane_residuals(
        &self,
        angles: &GridAngles,
        queries: &[V3],
        search_half: usize,
        normal_half: usize,
        max_range_jump: f64,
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
        &self,
        half: usize,
        f: F,
        max_range_jump: f64,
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

/// At most this many points fit a grid's angles ([`ScanGrid::angles`]).
pub const GRID_FIT_POINTS: usize = 200_000;

/// The directions of a scanner's (elevation, azimuth) grid: row `i` looks at elevation
/// `el_top − i·del`, column `j` at azimuth `az0 + j·daz` (rad; the convention of
/// [`crate::scanner::grid_cast::GridSpec`]).
#[derive(Clone, Copy, Debug)]
pub struct GridAngles {
    pub el_top: f64,
    pub del: f64,
    pub az0: f64,
    pub daz: f64,
    pub ncols: usize,
}

impl GridAngles {
    /// Least squares of elevation on row and of unwrapped azimuth on column over `samples`
    /// (row, col, point in the scanner frame); the azimuth step is first estimated as the median
    /// difference to the right neighbour (`right(row, col)`: the point at `(row, col + 1)`). Errors
    /// when the angles cannot be fitted (points on fewer than two rows or columns).
    pub fn fit(
        samples: &[(i32, i32, V3)],
        right: impl Fn(i32, i32) -> Option<V3>,
        ncols: usize,
    ) -> Result<GridAngles, CoreError> {
        let el = |p: &V3| p[2].atan2(p[0].hypot(p[1]));
        let az = |p: &V3| p[1].atan2(p[0]);
        let s: Vec<&(i32, i32, V3)> = samples.iter().filter(|(_, _, p)| norm(*p) > 0.0).collect();
        let bad = || {
            CoreError::invalid(
                "row",
                "the grid's angles cannot be fitted (need points on two rows and two columns)",
            )
        };
        let (el_top, slope) = fit_line(s.iter().map(|(r, _, p)| (*r as f64, el(p)))).ok_or_else(bad)?;
        let del = -slope;
        let mut d: Vec<f64> = s
            .iter()
            .filter_map(|(r, c, p)| right(*r, *c).map(|q| wrap_pi(az(&q) - az(p))))
            .collect();
        if d.is_empty() || !(del.is_finite() && del != 0.0) {
            return Err(bad());
        }
        let mid = d.len() / 2;
        let daz0 = *d.select_nth_unstable_by(mid, f64::total_cmp).1;
        let (_, c0, p0) = s[0];
        let a0 = az(p0) - *c0 as f64 * daz0;
        let (az0, daz) = fit_line(s.iter().map(|(_, c, p)| {
            let pred = a0 + *c as f64 * daz0;
            (*c as f64, pred + wrap_pi(az(p) - pred))
        }))
        .ok_or_else(bad)?;
        if !(daz.is_finite() && daz != 0.0 && el_top.is_finite() && az0.is_finite()) {
            return Err(bad());
        }
        Ok(GridAngles {
            el_top,
            del,
            az0,
            daz,
            ncols,
        })
    }

    /// [`fit`](Self::fit) on a filled cell table ([`grid_cells`], cell value `value(i)` for point
    /// `i`, `point(v)` the point of cell value `v`), from at most [`GRID_FIT_POINTS`] evenly spread
    /// points.
    pub fn fit_cells(
        rows: &[i32],
        cols: &[i32],
        cell: &[u32],
        ncols: usize,
        value: impl Fn(usize) -> u32,
        point: impl Fn(u32) -> V3,
    ) -> Result<GridAngles, CoreError> {
        let n = rows.len();
        let stride = n.div_ceil(GRID_FIT_POINTS).max(1);
        let samples: Vec<(i32, i32, V3)> = (0..n)
            .step_by(stride)
            .map(|i| (rows[i], cols[i], point(value(i))))
            .collect();
        let right = |r: i32, c: i32| {
            let c1 = c as usize + 1;
            if c1 >= ncols {
                return None;
            }
            let k = cell[r as usize * ncols + c1];
            (k != EMPTY).then(|| point(k))
        };
        GridAngles::fit(&samples, right, ncols)
    }

    /// The cell `(row, col)` nearest the direction of `p` (scanner frame; it may lie outside the
    /// grid), `None` for no direction (`p` at the origin or not finite).
    #[inline(always)]
    pub fn nearest_cell(&self, p: V3) -> Option<(i64, i64)> {
        let (rf, cf) = self.cell_of(p);
        if !(rf.abs() < 1e9 && cf.abs() < 1e9) {
            return None;
        }
        // round half up, without a libm call
        const BIG: f64 = 1e9;
        Some((
            (rf + 0.5 + BIG) as i64 - BIG as i64,
            (cf + 0.5 + BIG) as i64 - BIG as i64,
        ))
    }

    /// Fractional (row, col) of the direction of `p` (scanner frame); the column is taken in
    /// the azimuth period nearest the grid's middle.
    #[inline(always)]
    pub fn cell_of(&self, p: V3) -> (f64, f64) {
        let el = fast_atan2(p[2], (p[0] * p[0] + p[1] * p[1]).sqrt());
        let az = fast_atan2(p[1], p[0]);
        let row = (self.el_top - el) / self.del;
        let mut col = (az - self.az0) / self.daz;
        let period = std::f64::consts::TAU / self.daz.abs();
        let mid = 0.5 * (self.ncols as f64 - 1.0);
        col -= period * (((col - mid) / period + 0.5 + 1e9) as i64 - 1_000_000_000) as f64;
        (row, col)
    }
}

/// `atan2(y, x)` to ~1e-5 rad (a minimax polynomial on one octant): the grid lookup needs the
/// cell, not the angle, and a cell is ≥ 1e-4 rad wide. `NaN` in, `NaN` out.
#[inline(always)]
fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den, swap) = if ay > ax { (ax, ay, true) } else { (ay, ax, false) };
    if den == 0.0 {
        return if x.is_nan() || y.is_nan() { f64::NAN } else { 0.0 };
    }
    let t = num / den;
    let t2 = t * t;
    let mut a = t
        * (0.99997726
            + t2 * (-0.33262347 + t2 * (0.19354346 + t2 * (-0.11643287 + t2 * (0.05265332 + t2 * -0.01172120)))));
    if swap {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        -a
    } else {
        a
    }
}

#[inline(always)]
fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    a - t * ((a + std::f64::consts::PI) / t).floor()
}

/// Least-squares line `y ≈ a + b x`; `None` when `x` does not vary.
fn fit_line(xy: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64)> {
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut first = None;
    for (x, y) in xy {
        // shifted sums for conditioning
        let (x0, y0) = *first.get_or_insert((x, y));
        let (dx, dy) = (x - x0, y - y0);
        n += 1.0;
        sx += dx;
        sy += dy;
        sxx += dx * dx;
        sxy += dx * dy;
    }
    let (x0, y0) = first?;
    let den = n * sxx - sx * sx;
    if !(den > 0.0) {
        return None;
    }
    let b = (n * sxy - sx * sy) / den;
    let a = (sy - b * sx) / n;
    Some((y0 + a - b * x0, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::dot;

    #[test]
    fn fast_atan2_is_close() {
        let rng = crate::scanner::rng::Counter::new(9, 0);
        for i in 0..100_000u64 {
            let (y, x) = (rng.normal(i, 0), rng.normal(i, 1));
            assert!((fast_atan2(y, x) - y.atan2(x)).abs() < 2e-5, "{y} {x}");
        }
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
        ] {
            assert!((fast_atan2(y, x) - f64::atan2(y, x)).abs() < 2e-5);
        }
        assert!(fast_atan2(f64::NAN, 1.0).is_nan());
    }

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
        let mut q: Vec<V3> = (0..50)
            .map(|k| [5.003, -0.2 + 0.008 * k as f64, 0.1 - 0.003 * k as f64])
            .collect();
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
    }
}
