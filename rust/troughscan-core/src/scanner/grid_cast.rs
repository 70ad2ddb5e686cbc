//! Ray casting of a scanner's whole (elevation × azimuth) grid from one centre.
//!
//! A terrestrial scanner's rays all leave one point and sit on a regular angular grid. Instead of
//! walking a BVH once per ray, each triangle is projected into the grid, its exact angular
//! bounding box is found, and only the rays inside it are tested (a z-buffer keeps the nearest).
//! The grid is cut into column tiles processed in parallel; within a pixel the nearest hit wins
//! and exact ties go to the lower triangle index, so the result does not depend on the number of
//! threads. The per-ray test is the same watertight edge-function test as [`crate::geom::ray`].
//!
//! Scanner frame: origin at the scanner centre, z up (the scanner's vertical axis), azimuth
//! measured from +x toward +y; direction `(cos el cos az, cos el sin az, sin el)`.

use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

use crate::error::CoreError;
use crate::geom::ray::edge_determinant;
use crate::geom::{cross, dot, mat_t_vec, norm, scale, sub, V3};
use crate::memory;
use crate::mesh::Mesh;

/// Column tile width of the parallel rasteriser.
const TILE: usize = 64;
/// Sentinel of "no triangle" in [`GridHits::triangle`].
pub const NO_HIT: u32 = u32::MAX;

/// A regular scanner grid: row `i` looks at elevation `el_top - i·del`, column `j` at azimuth
/// `az0 + j·daz` (radians). `wrap` when the columns close the full circle.
#[derive(Clone, Debug)]
pub struct GridSpec {
    pub el_top: f64,
    pub del: f64,
    pub nrows: usize,
    pub az0: f64,
    pub daz: f64,
    pub ncols: usize,
}

impl GridSpec {
    pub fn validate(&self) -> Result<(), CoreError> {
        if !(self.del > 0.0 && self.daz > 0.0 && self.del.is_finite() && self.daz.is_finite()) {
            return Err(CoreError::invalid("grid", "angular steps must be positive and finite"));
        }
        if !(self.el_top.is_finite() && self.az0.is_finite()) {
            return Err(CoreError::invalid("grid", "the first elevation and azimuth must be finite"));
        }
        if self.nrows == 0 || self.ncols == 0 {
            return Err(CoreError::invalid("grid", "grid has no rows or no columns"));
        }
        if (self.nrows as u128) * (self.ncols as u128) > (1u128 << 31) {
            return Err(CoreError::invalid("grid", "more than 2^31 rays in one grid"));
        }
        if self.el_top > FRAC_PI_2 + 1e-9 || self.el_top - (self.nrows as f64 - 1.0) * self.del < -FRAC_PI_2 - 1e-9 {
            return Err(CoreError::invalid("grid", "elevations outside [-90°, 90°]"));
        }
        if self.ncols as f64 * self.daz > TAU + 1e-9 {
            return Err(CoreError::invalid("grid", "columns cover more than 360°"));
        }
        Ok(())
    }

    pub fn wraps(&self) -> bool {
        (self.ncols as f64 * self.daz - TAU).abs() < 1e-9
    }

    pub fn elevation(&self, row: usize) -> f64 {
        self.el_top - row as f64 * self.del
    }

    pub fn azimuth(&self, col: usize) -> f64 {
        self.az0 + col as f64 * self.daz
    }

    /// Unit direction of grid ray `(row, col)` in the scanner frame.
    pub fn direction(&self, row: usize, col: usize) -> V3 {
        let (se, ce) = self.elevation(row).sin_cos();
        let (sa, ca) = self.azimuth(col).sin_cos();
        [ce * ca, ce * sa, se]
    }
}

/// The nearest hit of every grid ray: range `t` (m, `inf` where none) and triangle ([`NO_HIT`]).
/// Kept in the column tiles the caster filled (`TILE` columns each, row-major inside a tile):
/// [`t`](Self::t) and [`triangle`](Self::triangle) read one ray, [`into_row_major`](Self::into_row_major)
/// assembles `nrows × ncols` arrays (a full scan's are 130 MB: not made unless asked for).
#[derive(Clone, Debug)]
pub struct GridHits {
    nrows: usize,
    ncols: usize,
    tiles: Vec<(Vec<f64>, Vec<u32>)>,
}

impl GridHits {
    #[inline(always)]
    fn slot(&self, r: usize, c: usize) -> (usize, usize) {
        let k = c / TILE;
        let width = TILE.min(self.ncols - k * TILE);
        (k, r * width + (c - k * TILE))
    }

    /// Range of ray `(r, c)` (m), `inf` where it hits nothing.
    #[inline(always)]
    pub fn t(&self, r: usize, c: usize) -> f64 {
        let (k, i) = self.slot(r, c);
        self.tiles[k].0[i]
    }

    /// Triangle hit by ray `(r, c)`, [`NO_HIT`] where none.
    #[inline(always)]
    pub fn triangle(&self, r: usize, c: usize) -> u32 {
        let (k, i) = self.slot(r, c);
        self.tiles[k].1[i]
    }

    /// `(nrows, ncols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.nrows, self.ncols)
    }

    /// Row-major `(t, triangle)` arrays.
    pub fn into_row_major(self) -> (Vec<f64>, Vec<u32>) {
        let n = self.nrows * self.ncols;
        let mut t = vec![f64::INFINITY; n];
        let mut triangle = vec![NO_HIT; n];
        let ncols = self.ncols;
        t.par_chunks_mut(ncols).zip(triangle.par_chunks_mut(ncols)).enumerate().for_each(|(r, (trow, irow))| {
            for (k, (tb, ib)) in self.tiles.iter().enumerate() {
                let c_base = k * TILE;
                let width = TILE.min(ncols - c_base);
                trow[c_base..c_base + width].copy_from_slice(&tb[r * width..(r + 1) * width]);
                irow[c_base..c_base + width].copy_from_slice(&ib[r * width..(r + 1) * width]);
            }
        });
        (t, triangle)
    }
}

/// A triangle prepared in the scanner frame: edge normals and the triple product.
#[derive(Clone, Copy)]
struct Prepared {
    e: [V3; 3],
    num: f64,
    tri: u32,
    rows: (u32, u32),
}

/// Map mesh vertices to the scanner frame: `p_scan = Rᵀ (v − o)` with `R = R_world_scan`.
pub fn to_scanner_frame(mesh: &Mesh, origin: V3, r_world_scan: &[[f64; 3]; 3]) -> Vec<V3> {
    mesh.vertices.par_iter().with_min_len(4096).map(|&v| mat_t_vec(r_world_scan, sub(v, origin))).collect()
}

/// Cast every ray of `spec` from `origin` with scanner orientation `r_world_scan`.
pub fn cast_grid(
    mesh: &Mesh, origin: V3, r_world_scan: &[[f64; 3]; 3], spec: &GridSpec,
) -> Result<GridHits, CoreError> {
    spec.validate()?;
    if !origin.iter().all(|c| c.is_finite()) {
        return Err(CoreError::invalid("origin", "not finite"));
    }
    if !r_world_scan.iter().flatten().all(|c| c.is_finite()) {
        return Err(CoreError::invalid("R_world_scan", "contains NaN or inf"));
    }
    // range (f64) and triangle (u32) of every cell
    memory::check(spec.nrows as u128 * spec.ncols as u128 * 12, "the scanner grid's hits")?;
    let verts = to_scanner_frame(mesh, origin, r_world_scan);
    let ntiles = spec.ncols.div_ceil(TILE);

    // 1. Prepare triangles and their grid footprints (parallel), 2. bin them by tile.
    let footprints: Vec<Option<Footprint>> = (0..mesh.triangles.len())
        .into_par_iter()
        .with_min_len(2048)
        .map(|i| prepare(&verts, mesh.triangles[i], i as u32, spec))
        .collect();
    let mut bins: Vec<Vec<(Prepared, u32, u32)>> = vec![Vec::new(); ntiles];
    for (p, spans) in footprints.into_iter().flatten() {
        for (c0, c1) in spans {
            let (k0, k1) = (c0 / TILE, c1 / TILE);
            for (k, bin) in bins.iter_mut().enumerate().take(k1 + 1).skip(k0) {
                let lo = c0.max(k * TILE) as u32;
                let hi = c1.min(k * TILE + TILE - 1) as u32;
                bin.push((p, lo, hi));
            }
        }
    }

    // Direction tables.
    let el: Vec<(f64, f64)> = (0..spec.nrows).map(|r| spec.elevation(r).sin_cos()).collect();
    let az: Vec<(f64, f64)> = (0..spec.ncols).map(|c| spec.azimuth(c).sin_cos()).collect();

    // 3. Rasterise each tile into its own z-buffer.
    let tiles: Vec<(Vec<f64>, Vec<u32>)> = bins
        .par_iter()
        .enumerate()
        .map(|(k, bin)| {
            let c_base = k * TILE;
            let width = TILE.min(spec.ncols - c_base);
            let mut tb = vec![f64::INFINITY; spec.nrows * width];
            let mut ib = vec![NO_HIT; spec.nrows * width];
            for &(p, lo, hi) in bin {
                let (r0, r1) = (p.rows.0 as usize, p.rows.1 as usize);
                for (&(se, ce), r) in el[r0..=r1].iter().zip(r0..) {
                    let row = r * width;
                    let (c0, c1) = (lo as usize, hi as usize);
                    for (&(sa, ca), c) in az[c0..=c1].iter().zip(c0..) {
                        let d = [ce * ca, ce * sa, se];
                        let w0 = dot(d, p.e[0]);
                        let w1 = dot(d, p.e[1]);
                        let w2 = dot(d, p.e[2]);
                        let Some(det) = edge_determinant(w0, w1, w2) else {
                            continue;
                        };
                        let t = p.num / det;
                        if t <= 0.0 {
                            continue;
                        }
                        let slot = row + (c - c_base);
                        if t < tb[slot] || (t == tb[slot] && p.tri < ib[slot]) {
                            tb[slot] = t;
                            ib[slot] = p.tri;
                        }
                    }
                }
            }
            (tb, ib)
        })
        .collect();

    Ok(GridHits { nrows: spec.nrows, ncols: spec.ncols, tiles })
}

/// A prepared triangle and the column spans `(first, last)` of its footprint.
type Footprint = (Prepared, Vec<(usize, usize)>);

/// Prepare one triangle: edge normals, and its footprint as a row range and column spans.
fn prepare(verts: &[V3], tri: [u32; 3], idx: u32, spec: &GridSpec) -> Option<Footprint> {
    let a = verts[tri[0] as usize];
    let b = verts[tri[1] as usize];
    let c = verts[tri[2] as usize];
    let e = [cross(b, c), cross(c, a), cross(a, b)];
    let num = dot(a, e[0]);
    if num == 0.0 || !num.is_finite() {
        return None; // degenerate, or its plane passes through the scanner centre
    }
    let (na, nb, nc) = (norm(a), norm(b), norm(c));
    if na == 0.0 || nb == 0.0 || nc == 0.0 {
        return None;
    }
    let u = [scale(a, 1.0 / na), scale(b, 1.0 / nb), scale(c, 1.0 / nc)];
    // Does the triangle contain a pole (the ray along ±z)?
    let contains =
        |sign: f64| edge_determinant(sign * e[0][2], sign * e[1][2], sign * e[2][2]).is_some_and(|det| num / det > 0.0);
    let (north, south) = (contains(1.0), contains(-1.0));
    let rows = row_range(&u, north, south, spec)?;
    let full = north || south || u.iter().any(|v| v[0].hypot(v[1]) < 1e-12);
    let spans = column_spans(&u, full, spec);
    if spans.is_empty() {
        return None;
    }
    Some((Prepared { e, num, tri: idx, rows }, spans))
}

/// The grid rows `(first, last)` a triangle with unit vertex directions `u` can touch (one row of
/// margin each side), `None` when none: its elevation range is that of the vertices, plus the
/// interior extremum of each great-circle edge, and reaches ±90° when it contains a pole.
fn row_range(u: &[V3; 3], north: bool, south: bool, spec: &GridSpec) -> Option<(u32, u32)> {
    let mut el_min = f64::INFINITY;
    let mut el_max = f64::NEG_INFINITY;
    for v in u {
        let el = v[2].clamp(-1.0, 1.0).asin();
        el_min = el_min.min(el);
        el_max = el_max.max(el);
    }
    for k in 0..3 {
        let (p, q) = (u[k], u[(k + 1) % 3]);
        let n = cross(p, q);
        let ln = norm(n);
        if ln < 1e-15 {
            continue;
        }
        let nh = scale(n, 1.0 / ln);
        let m = [-nh[0] * nh[2], -nh[1] * nh[2], 1.0 - nh[2] * nh[2]];
        let lm = norm(m);
        if lm < 1e-15 {
            continue;
        }
        let m = scale(m, 1.0 / lm);
        for (s, top) in [(1.0, true), (-1.0, false)] {
            let x = scale(m, s);
            if dot(cross(p, x), n) >= 0.0 && dot(cross(x, q), n) >= 0.0 {
                let el = x[2].clamp(-1.0, 1.0).asin();
                if top {
                    el_max = el_max.max(el);
                } else {
                    el_min = el_min.min(el);
                }
            }
        }
    }
    if north {
        el_max = FRAC_PI_2;
    }
    if south {
        el_min = -FRAC_PI_2;
    }
    let r0 = ((spec.el_top - el_max) / spec.del).floor() - 1.0;
    let r1 = ((spec.el_top - el_min) / spec.del).ceil() + 1.0;
    let last_row = spec.nrows as f64 - 1.0;
    if r1 < 0.0 || r0 > last_row {
        return None;
    }
    Some((r0.max(0.0) as u32, r1.min(last_row) as u32))
}

/// The grid column spans `(first, last)` a triangle with unit vertex directions `u` can touch
/// (one column of margin each side; all columns when `full`, a triangle around a pole). A
/// triangle that does not contain a pole spans < 180° of azimuth, and azimuth is monotonic
/// along each of its edges, so the vertices bound it.
fn column_spans(u: &[V3; 3], full: bool, spec: &GridSpec) -> Vec<(usize, usize)> {
    let mut spans = Vec::with_capacity(2);
    let nc_f = spec.ncols as f64;
    let (j0, j1) = if full {
        (0.0, nc_f - 1.0)
    } else {
        let az_ref = u[0][1].atan2(u[0][0]);
        let mut lo = 0.0f64;
        let mut hi = 0.0f64;
        for v in &u[1..] {
            let mut d = v[1].atan2(v[0]) - az_ref;
            if d > PI {
                d -= TAU;
            } else if d < -PI {
                d += TAU;
            }
            lo = lo.min(d);
            hi = hi.max(d);
        }
        (((az_ref + lo - spec.az0) / spec.daz).floor() - 1.0, ((az_ref + hi - spec.az0) / spec.daz).ceil() + 1.0)
    };
    if spec.wraps() {
        if j1 - j0 + 1.0 >= nc_f {
            spans.push((0, spec.ncols - 1));
        } else {
            let s = j0.rem_euclid(nc_f) as usize;
            let len = (j1 - j0) as usize;
            let e = s + len;
            if e < spec.ncols {
                spans.push((s, e));
            } else {
                spans.push((s, spec.ncols - 1));
                spans.push((0, e - spec.ncols));
            }
        }
    } else {
        // A partial sweep: shift the azimuth window by whole turns to find overlaps.
        for turn in [-1.0, 0.0, 1.0] {
            let off = turn * TAU / spec.daz;
            let (a0, a1) = (j0 + off, j1 + off);
            if a1 < 0.0 || a0 > nc_f - 1.0 {
                continue;
            }
            spans.push((a0.max(0.0) as usize, a1.min(nc_f - 1.0) as usize));
        }
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::mat_vec;
    use crate::mesh::bvh::Bvh;

    const ID: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

    /// A closed, welded box around the origin, split into a fine grid of triangles.
    fn room(n: usize) -> Mesh {
        use std::collections::HashMap;
        let lo = [-2.0, -1.5, -1.0];
        let hi = [3.0, 2.5, 4.0];
        let mut index: HashMap<[usize; 3], u32> = HashMap::new();
        let mut v = Vec::new();
        let mut vid = |k: [usize; 3], v: &mut Vec<V3>| -> u32 {
            *index.entry(k).or_insert_with(|| {
                v.push([0, 1, 2].map(|a| lo[a] + (hi[a] - lo[a]) * k[a] as f64 / n as f64));
                (v.len() - 1) as u32
            })
        };
        let mut t = Vec::new();
        for axis in 0..3 {
            for side in [0, n] {
                let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                for j in 0..n {
                    for i in 0..n {
                        let key = |di: usize, dj: usize| {
                            let mut k = [0usize; 3];
                            k[axis] = side;
                            k[u] = i + di;
                            k[w] = j + dj;
                            k
                        };
                        let a = vid(key(0, 0), &mut v);
                        let b = vid(key(1, 0), &mut v);
                        let c = vid(key(1, 1), &mut v);
                        let d = vid(key(0, 1), &mut v);
                        t.push([a, b, c]);
                        t.push([a, c, d]);
                    }
                }
            }
        }
        Mesh::new(v, t).unwrap()
    }

    #[test]
    fn grid_cast_matches_bvh_and_is_watertight() {
        let mesh = room(10);
        let spec = GridSpec { el_top: FRAC_PI_2, del: PI / 180.0, nrows: 181, az0: 0.0, daz: PI / 90.0, ncols: 180 };
        let hits = cast_grid(&mesh, [0.0; 3], &ID, &spec).unwrap();
        let (t, triangle) = hits.clone().into_row_major();
        // Closed room around the centre: every ray hits (poles and seam included).
        assert!(triangle.iter().all(|&t| t != NO_HIT));
        let bvh = Bvh::build(mesh).unwrap();
        for r in 0..spec.nrows {
            for c in 0..spec.ncols {
                let d = spec.direction(r, c);
                let h = bvh.cast([0.0; 3], d, 0.0, f64::INFINITY).unwrap_or_else(|| panic!("bvh miss {r} {c} {d:?}"));
                let i = r * spec.ncols + c;
                assert!((h.t - t[i]).abs() < 1e-9 * h.t, "ray ({r},{c}): {} vs {}", h.t, t[i]);
                assert_eq!(hits.t(r, c), t[i]);
                assert_eq!(hits.triangle(r, c), triangle[i]);
            }
        }
    }

    #[test]
    fn rotated_scanner_and_partial_grid() {
        let mesh = room(7);
        // Scanner rotated 30° about its vertical axis, looking at a partial 90° window.
        let (s, c) = (30f64.to_radians()).sin_cos();
        let rot = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let o = [0.1, 0.2, 0.3];
        let spec = GridSpec { el_top: 0.7, del: 0.01, nrows: 140, az0: -0.3, daz: 0.01, ncols: 157 };
        let hits = cast_grid(&mesh, o, &rot, &spec).unwrap();
        let bvh = Bvh::build(mesh).unwrap();
        for r in (0..spec.nrows).step_by(3) {
            for cc in (0..spec.ncols).step_by(3) {
                let d = spec.direction(r, cc);
                let dw = mat_vec(&rot, d);
                let h = bvh.cast(o, dw, 0.0, f64::INFINITY).unwrap();
                assert!((h.t - hits.t(r, cc)).abs() < 1e-9 * h.t);
            }
        }
    }

    #[test]
    fn grid_values_are_checked() {
        let good = GridSpec { el_top: 0.5, del: 0.01, nrows: 10, az0: 0.0, daz: 0.01, ncols: 10 };
        assert!(good.validate().is_ok());
        for bad in [
            GridSpec { el_top: f64::NAN, ..good },
            GridSpec { az0: f64::INFINITY, ..good },
            GridSpec { del: f64::NAN, ..good },
            GridSpec { nrows: 0, ..good },
            GridSpec { nrows: 1 << 20, ncols: 1 << 20, daz: 1e-7, del: 1e-7, ..good },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
