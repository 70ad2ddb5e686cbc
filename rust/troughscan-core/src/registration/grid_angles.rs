//! The directions of a scanner's (elevation, azimuth) grid, fitted to the points of a scan, and
//! the cell a direction falls in: what projective association and grid residuals look up.

use crate::error::CoreError;
use crate::geom::angle::atan2_bounded;
use crate::geom::{norm, V3};
use crate::registration::scan_grid::EMPTY;

/// At most this many points fit a grid's angles ([`crate::registration::scan_grid::ScanGrid::angles`]).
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
        samples: &[(i32, i32, V3)], right: impl Fn(i32, i32) -> Option<V3>, ncols: usize,
    ) -> Result<GridAngles, CoreError> {
        let el = |p: &V3| p[2].atan2(p[0].hypot(p[1]));
        let az = |p: &V3| p[1].atan2(p[0]);
        let s: Vec<&(i32, i32, V3)> = samples.iter().filter(|(_, _, p)| norm(*p) > 0.0).collect();
        let bad = || {
            CoreError::invalid("row", "the grid's angles cannot be fitted (need points on two rows and two columns)")
        };
        let (el_top, slope) = fit_line(s.iter().map(|(r, _, p)| (*r as f64, el(p)))).ok_or_else(bad)?;
        let del = -slope;
        let mut d: Vec<f64> = s.iter().filter_map(|(r, c, p)| right(*r, *c).map(|q| wrap_pi(az(&q) - az(p)))).collect();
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
        Ok(GridAngles { el_top, del, az0, daz, ncols })
    }

    /// [`fit`](Self::fit) on a filled cell table ([`grid_cells`], cell value `value(i)` for point
    /// `i`, `point(v)` the point of cell value `v`), from at most [`GRID_FIT_POINTS`] evenly spread
    /// points.
    pub fn fit_cells(
        rows: &[i32], cols: &[i32], cell: &[u32], ncols: usize, value: impl Fn(usize) -> u32, point: impl Fn(u32) -> V3,
    ) -> Result<GridAngles, CoreError> {
        let n = rows.len();
        let stride = n.div_ceil(GRID_FIT_POINTS).max(1);
        let samples: Vec<(i32, i32, V3)> =
            (0..n).step_by(stride).map(|i| (rows[i], cols[i], point(value(i)))).collect();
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
        Some(((rf + 0.5 + BIG) as i64 - BIG as i64, (cf + 0.5 + BIG) as i64 - BIG as i64))
    }

    /// Fractional (row, col) of the direction of `p` (scanner frame); the column is taken in
    /// the azimuth period nearest the grid's middle.
    #[inline(always)]
    pub fn cell_of(&self, p: V3) -> (f64, f64) {
        let el = atan2_bounded(p[2], (p[0] * p[0] + p[1] * p[1]).sqrt());
        let az = atan2_bounded(p[1], p[0]);
        let row = (self.el_top - el) / self.del;
        let mut col = (az - self.az0) / self.daz;
        let period = std::f64::consts::TAU / self.daz.abs();
        let mid = 0.5 * (self.ncols as f64 - 1.0);
        col -= period * (((col - mid) / period + 0.5 + 1e9) as i64 - 1_000_000_000) as f64;
        (row, col)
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
