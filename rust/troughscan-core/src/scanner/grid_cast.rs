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
use crate::geom::angle::{atan2_bounded, ATAN2_ERROR};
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

/// The nearest hit of every grid ray, row-major (`nrows × ncols`): range `t` (m, `inf` where
/// none) and triangle ([`NO_HIT`] where none).
#[derive(Clone, Debug)]
pub struct GridHits {
    nrows: usize,
    ncols: usize,
    t: Vec<f64>,
    triangle: Vec<u32>,
}

impl GridHits {
    /// Range of ray `(r, c)` (m), `inf` where it hits nothing.
    #[inline(always)]
    pub fn t(&self, r: usize, c: usize) -> f64 {
        self.t[r * self.ncols + c]
    }

    /// Triangle hit by ray `(r, c)`, [`NO_HIT`] where none.
    #[inline(always)]
    pub fn triangle(&self, r: usize, c: usize) -> u32 {
        self.triangle[r * self.ncols + c]
    }

    /// `(nrows, ncols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.nrows, self.ncols)
    }

    /// Row-major `(t, triangle)` arrays.
    pub fn into_row_major(self) -> (Vec<f64>, Vec<u32>) {
        (self.t, self.triangle)
    }
}

/// What a grid cell records of the triangle its ray hits: the triangle's index, or [`NONE`](Self::NONE)
/// where the ray hits nothing (`u32` with [`NO_HIT`], `i64` with −1 as NumPy users index).
pub trait HitId: Copy + Send + PartialOrd {
    const NONE: Self;
    fn of(triangle: u32) -> Self;
}

impl HitId for u32 {
    const NONE: u32 = NO_HIT;
    fn of(triangle: u32) -> u32 {
        triangle
    }
}

impl HitId for i64 {
    const NONE: i64 = -1;
    fn of(triangle: u32) -> i64 {
        i64::from(triangle)
    }
}

/// A triangle prepared in the scanner frame: edge normals, the triple product, the rows it can touch.
#[derive(Clone, Copy)]
struct Prepared {
    e: [V3; 3],
    num: f64,
    tri: u32,
    rows: (u32, u32),
}

/// Up to three column spans `(first, last)` of one footprint (a partial sweep can meet a triangle
/// in three turns' windows, a full one in two).
#[derive(Clone, Copy, Default)]
struct Spans {
    n: usize,
    s: [(usize, usize); 3],
}

impl Spans {
    fn push(&mut self, span: (usize, usize)) {
        self.s[self.n] = span;
        self.n += 1;
    }

    fn as_slice(&self) -> &[(usize, usize)] {
        &self.s[..self.n]
    }
}

/// The triangles of one chunk of the mesh, prepared, and their footprints binned by column tile:
/// `bins[k]` holds `(index into prepared, first column, last column)` inside tile `k`.
struct Chunk {
    prepared: Vec<Prepared>,
    bins: Vec<Vec<(u32, u32, u32)>>,
}

/// Triangles prepared and binned per parallel task.
const CHUNK: usize = 4096;

/// Angular margin (rad) added to a footprint's bounds: ten times [`atan2_bounded`]'s error bound,
/// far above the rounding of the grid's directions (≈ 1e-15 rad) and far below a scanner's grid
/// step (a Focus3D's finest is 1.5e-4 rad), so a footprint holds every ray that can hit its
/// triangle and few more.
const FOOTPRINT_MARGIN: f64 = 10.0 * ATAN2_ERROR;

/// Map mesh vertices to the scanner frame: `p_scan = Rᵀ (v − o)` with `R = R_world_scan`.
pub fn to_scanner_frame(mesh: &Mesh, origin: V3, r_world_scan: &[[f64; 3]; 3]) -> Vec<V3> {
    mesh.vertices.par_iter().with_min_len(4096).map(|&v| mat_t_vec(r_world_scan, sub(v, origin))).collect()
}

/// Cast every ray of `spec` from `origin` with scanner orientation `r_world_scan`.
pub fn cast_grid(
    mesh: &Mesh, origin: V3, r_world_scan: &[[f64; 3]; 3], spec: &GridSpec,
) -> Result<GridHits, CoreError> {
    spec.validate()?;
    let n = spec.nrows * spec.ncols;
    // range (f64) and triangle (u32) of every cell
    memory::check(n as u128 * 12, "the scanner grid's hits")?;
    let mut t = vec![0.0; n];
    let mut triangle = vec![0u32; n];
    cast_grid_into(mesh, origin, r_world_scan, spec, &mut t, &mut triangle)?;
    Ok(GridHits { nrows: spec.nrows, ncols: spec.ncols, t, triangle })
}

/// [`cast_grid`] into the caller's row-major buffers of `nrows × ncols` cells: the range `t` (m,
/// `inf` where none) and the triangle hit (`I::NONE` where none). Every cell is written.
///
/// Each triangle's footprint (the rows and column spans whose rays can hit it) is found from its
/// vertices' directions; the grid is cut into column tiles of `TILE` columns, rasterised in
/// parallel, each into its own part of the buffers. Along a row the direction is
/// `(ce·ca, ce·sa, se)`, so edge function k is `(ce·e_kx)·ca + (ce·e_ky)·sa + se·e_kz`: the row's
/// coefficients once, two products a ray. A shared edge's coefficients are the exact negations of
/// each other in its two triangles (as its cross product is), so the test stays watertight.
pub fn cast_grid_into<I: HitId>(
    mesh: &Mesh, origin: V3, r_world_scan: &[[f64; 3]; 3], spec: &GridSpec, t: &mut [f64], triangle: &mut [I],
) -> Result<(), CoreError> {
    spec.validate()?;
    if !origin.iter().all(|c| c.is_finite()) {
        return Err(CoreError::invalid("origin", "not finite"));
    }
    if !r_world_scan.iter().flatten().all(|c| c.is_finite()) {
        return Err(CoreError::invalid("R_world_scan", "contains NaN or inf"));
    }
    let n = spec.nrows * spec.ncols;
    if t.len() != n || triangle.len() != n {
        return Err(CoreError::invalid("grid", "the output buffers do not hold nrows × ncols cells"));
    }
    let verts = to_scanner_frame(mesh, origin, r_world_scan);
    let ntiles = spec.ncols.div_ceil(TILE);

    // 1. Prepare triangles and bin their footprints by tile, a chunk of triangles per task.
    let chunks: Vec<Chunk> = mesh
        .triangles
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(ci, tris)| {
            let mut chunk = Chunk { prepared: Vec::with_capacity(tris.len()), bins: vec![Vec::new(); ntiles] };
            for (j, &tri) in tris.iter().enumerate() {
                let Some((p, spans)) = prepare(&verts, tri, (ci * CHUNK + j) as u32, spec) else {
                    continue;
                };
                let id = chunk.prepared.len() as u32;
                chunk.prepared.push(p);
                for &(c0, c1) in spans.as_slice() {
                    for k in c0 / TILE..=c1 / TILE {
                        let lo = c0.max(k * TILE) as u32;
                        let hi = c1.min(k * TILE + TILE - 1) as u32;
                        chunk.bins[k].push((id, lo, hi));
                    }
                }
            }
            chunk
        })
        .collect();

    // Direction tables.
    let el: Vec<(f64, f64)> = (0..spec.nrows).map(|r| spec.elevation(r).sin_cos()).collect();
    let az: Vec<(f64, f64)> = (0..spec.ncols).map(|c| spec.azimuth(c).sin_cos()).collect();

    // 2. Each tile's rows of the buffers, then rasterise the tiles in parallel (the nearest hit
    // wins, an exact tie goes to the lower triangle index: independent of the order and threads).
    let mut t_tiles: Vec<Vec<&mut [f64]>> = (0..ntiles).map(|_| Vec::with_capacity(spec.nrows)).collect();
    let mut i_tiles: Vec<Vec<&mut [I]>> = (0..ntiles).map(|_| Vec::with_capacity(spec.nrows)).collect();
    for (trow, irow) in t.chunks_mut(spec.ncols).zip(triangle.chunks_mut(spec.ncols)) {
        for (k, (tp, ip)) in trow.chunks_mut(TILE).zip(irow.chunks_mut(TILE)).enumerate() {
            t_tiles[k].push(tp);
            i_tiles[k].push(ip);
        }
    }
    t_tiles.into_par_iter().zip(i_tiles).enumerate().for_each(|(k, (mut tb, mut ib))| {
        let c_base = k * TILE;
        tb.iter_mut().for_each(|row| row.fill(f64::INFINITY));
        ib.iter_mut().for_each(|row| row.fill(I::NONE));
        for chunk in &chunks {
            for &(id, lo, hi) in &chunk.bins[k] {
                let p = &chunk.prepared[id as usize];
                let tri = I::of(p.tri);
                let (r0, r1) = (p.rows.0 as usize, p.rows.1 as usize);
                let (c0, c1) = (lo as usize, hi as usize);
                for r in r0..=r1 {
                    let (se, ce) = el[r];
                    let coef = p.e.map(|e| (ce * e[0], ce * e[1], se * e[2]));
                    let (trow, irow) = (&mut *tb[r], &mut *ib[r]);
                    for (&(sa, ca), c) in az[c0..=c1].iter().zip(c0 - c_base..) {
                        let w0 = coef[0].0 * ca + coef[0].1 * sa + coef[0].2;
                        let w1 = coef[1].0 * ca + coef[1].1 * sa + coef[1].2;
                        let w2 = coef[2].0 * ca + coef[2].1 * sa + coef[2].2;
                        let Some(det) = edge_determinant(w0, w1, w2) else {
                            continue;
                        };
                        let t = p.num / det;
                        if !(t > 0.0 && t < f64::INFINITY) {
                            continue;
                        }
                        if t < trow[c] || (t == trow[c] && tri < irow[c]) {
                            trow[c] = t;
                            irow[c] = tri;
                        }
                    }
                }
            }
        }
    });
    Ok(())
}

/// A prepared triangle and the column spans of its footprint.
type Footprint = (Prepared, Spans);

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
    let full = north || south || u.iter().any(|v| v[0] * v[0] + v[1] * v[1] < 1e-24);
    let spans = column_spans(&u, full, spec);
    if spans.n == 0 {
        return None;
    }
    Some((Prepared { e, num, tri: idx, rows }, spans))
}

/// The grid rows `(first, last)` a triangle with unit vertex directions `u` can touch, `None` when
/// none: the rows whose elevation lies in the triangle's elevation range widened by
/// [`FOOTPRINT_MARGIN`]. That range is the vertices', plus the interior extremum of an edge whose
/// great circle peaks (or dips) between its ends, and reaches ±90° when the triangle contains a pole.
fn row_range(u: &[V3; 3], north: bool, south: bool, spec: &GridSpec) -> Option<(u32, u32)> {
    let mut el_min = f64::INFINITY;
    let mut el_max = f64::NEG_INFINITY;
    for v in u {
        let el = atan2_bounded(v[2], (v[0] * v[0] + v[1] * v[1]).sqrt());
        el_min = el_min.min(el);
        el_max = el_max.max(el);
    }
    for k in 0..3 {
        let (p, q) = (u[k], u[(k + 1) % 3]);
        // The rate of z leaving each end toward the other: both up, a peak between them; both
        // down, a dip (an arc shorter than 180° holds at most one extremum of z).
        let pq = dot(p, q);
        let (up_p, up_q) = (q[2] - pq * p[2], p[2] - pq * q[2]);
        if (up_p > 0.0) != (up_q > 0.0) || up_p == 0.0 || up_q == 0.0 {
            continue;
        }
        // The great circle's highest elevation is the complement of its normal's tilt from z.
        let n = cross(p, q);
        let peak = atan2_bounded((n[0] * n[0] + n[1] * n[1]).sqrt(), n[2].abs());
        if up_p > 0.0 {
            el_max = el_max.max(peak);
        } else {
            el_min = el_min.min(-peak);
        }
    }
    if north {
        el_max = FRAC_PI_2;
    }
    if south {
        el_min = -FRAC_PI_2;
    }
    let r0 = ((spec.el_top - el_max - FOOTPRINT_MARGIN) / spec.del).ceil();
    let r1 = ((spec.el_top - el_min + FOOTPRINT_MARGIN) / spec.del).floor();
    let last_row = spec.nrows as f64 - 1.0;
    if r1 < 0.0 || r0 > last_row || r1 < r0 {
        return None;
    }
    Some((r0.max(0.0) as u32, r1.min(last_row) as u32))
}

/// The grid column spans a triangle with unit vertex directions `u` can touch: the columns whose
/// azimuth lies in the vertices' azimuth range widened by [`FOOTPRINT_MARGIN`] (all columns when
/// `full`, a triangle around a pole). A triangle that does not contain a pole spans < 180° of
/// azimuth, and azimuth is monotonic along each of its edges, so the vertices bound it.
fn column_spans(u: &[V3; 3], full: bool, spec: &GridSpec) -> Spans {
    let mut spans = Spans::default();
    let nc_f = spec.ncols as f64;
    let (j0, j1) = if full {
        (0.0, nc_f - 1.0)
    } else {
        let az_ref = atan2_bounded(u[0][1], u[0][0]);
        let mut lo = 0.0f64;
        let mut hi = 0.0f64;
        for v in &u[1..] {
            let mut d = atan2_bounded(v[1], v[0]) - az_ref;
            if d > PI {
                d -= TAU;
            } else if d < -PI {
                d += TAU;
            }
            lo = lo.min(d);
            hi = hi.max(d);
        }
        let j0 = ((az_ref + lo - FOOTPRINT_MARGIN - spec.az0) / spec.daz).ceil();
        let j1 = ((az_ref + hi + FOOTPRINT_MARGIN - spec.az0) / spec.daz).floor();
        if j1 < j0 {
            return spans; // between two columns
        }
        (j0, j1)
    };
    if spec.wraps() {
        if j1 - j0 + 1.0 >= nc_f {
            spans.push((0, spec.ncols - 1));
        } else {
            let s = j0.rem_euclid(nc_f) as usize;
            let e = s + (j1 - j0) as usize;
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
            let (a0, a1) = ((j0 + off).ceil(), (j1 + off).floor());
            if a1 < 0.0 || a0 > nc_f - 1.0 || a1 < a0 {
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

    /// The nearest hit of every ray of `spec` by the BVH walk, and the grid's, agree: hit or miss,
    /// the range within 1e-9 (relative), and the grid's triangle is one the ray meets at that range.
    fn assert_grid_matches_bvh(mesh: &Mesh, o: V3, rot: &[[f64; 3]; 3], spec: &GridSpec) -> usize {
        let hits = cast_grid(mesh, o, rot, spec).unwrap();
        let mut t_i64 = vec![0.0; spec.nrows * spec.ncols];
        let mut id_i64 = vec![0i64; spec.nrows * spec.ncols];
        cast_grid_into(mesh, o, rot, spec, &mut t_i64, &mut id_i64).unwrap();
        let bvh = Bvh::build(mesh.clone()).unwrap();
        let mut n_hit = 0;
        for r in 0..spec.nrows {
            for c in 0..spec.ncols {
                let d = mat_vec(rot, spec.direction(r, c));
                let (t, k) = (hits.t(r, c), hits.triangle(r, c));
                let i = r * spec.ncols + c;
                assert_eq!(t_i64[i], t);
                assert_eq!(id_i64[i], if k == NO_HIT { -1 } else { i64::from(k) });
                match bvh.cast(o, d, 0.0, f64::INFINITY) {
                    None => assert_eq!(k, NO_HIT, "ray ({r},{c}): the grid hits, the BVH misses"),
                    Some(h) => {
                        assert_ne!(k, NO_HIT, "ray ({r},{c}): the BVH hits at {}, the grid misses", h.t);
                        assert!((h.t - t).abs() < 1e-9 * h.t, "ray ({r},{c}): {} vs {}", h.t, t);
                        let [a, b, cc] = mesh.triangles[k as usize].map(|v| mesh.vertices[v as usize]);
                        let own = crate::geom::ray::ray_triangle(o, d, a, b, cc, 0.0, f64::INFINITY);
                        assert!(own.is_some_and(|tk| (tk - t).abs() < 1e-9 * t), "ray ({r},{c}) misses its triangle");
                        n_hit += 1;
                    }
                }
            }
        }
        n_hit
    }

    #[test]
    fn footprints_hold_every_ray_of_small_and_large_triangles() {
        // A trough shell whose triangles (≈ 2.5 cm) span from a fraction of a grid step to many,
        // seen from 5 m behind the vertex by a tilted, rotated scanner, edges and all.
        let mesh = crate::mesh::trough_shell(230, 240, -3.0, 3.0);
        let (s, c) = 0.3f64.sin_cos();
        // scanner z up = world y, turned 0.3 rad about its vertical axis
        let rot = [[c, -s, 0.0], [0.0, 0.0, 1.0], [-s, -c, 0.0]];
        let o = [-5.0, 0.4, -1.0];
        for (step, nrows, ncols, az0) in [(2e-3, 400, 700, -1.0), (4e-3, 200, 350, -1.01), (1.1e-2, 80, 128, -1.1)] {
            let spec = GridSpec { el_top: 0.5, del: step, nrows, az0, daz: step * 1.01, ncols };
            let n_hit = assert_grid_matches_bvh(&mesh, o, &rot, &spec);
            assert!(n_hit > spec.nrows * spec.ncols / 4, "{n_hit} of {} rays hit", spec.nrows * spec.ncols);
        }
    }

    #[test]
    fn footprints_at_the_poles_and_across_the_seam() {
        // A closed room and a full sweep from +90° to −90°: rows at both poles and the azimuth seam.
        let mesh = room(23);
        let del = PI / 240.0;
        let spec = GridSpec { el_top: FRAC_PI_2, del, nrows: 241, az0: -PI + 0.001, daz: TAU / 480.0, ncols: 480 };
        let n_hit = assert_grid_matches_bvh(&mesh, [0.2, -0.1, 0.4], &ID, &spec);
        assert_eq!(n_hit, spec.nrows * spec.ncols);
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
