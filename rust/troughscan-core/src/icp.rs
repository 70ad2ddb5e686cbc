//! Iterative closest point: rigid registration of a source cloud onto a [`Target`].
//!
//! Frames: the result is `T_target_source` (`p_target = T_target_source · p_source`). Internally
//! the source is shifted to its centroid and the target to its own (its centroid), so that site
//! coordinates (1e6 m) neither cost precision nor make the normal equations ill-conditioned; the
//! rotation of each Gauss–Newton step is about the target's centre.
//!
//! Each iteration is one pass over the source ([`normal_equations`]): transform, nearest target
//! point within `max_correspondence_distance`, residual, robust weight, and the 6×6 Gauss–Newton
//! system in the increment `δ = [ω, v]` (rad, m) of a left perturbation `exp(δ)·T`. The robust
//! scale is re-estimated every pass from the median absolute residual (MAD), so the kernel adapts
//! from the coarse start to the noise floor. Partial sums are taken over fixed chunks and added in
//! order: the result does not depend on the number of threads.
//!
//! Correspondences come from the KD-tree (exact nearest neighbour), or, for a target that is a
//! scan on its scanner's (elevation, azimuth) grid, by projective association ([`GridIndex`]): the
//! direction of the source point seen from the target scanner gives its grid cell in O(1), and the
//! nearest point of a small window of cells around it is taken. On a 1M-point scan pair that is
//! cheaper per iteration than the tree (1.5× on a 1M-point scan, `cargo bench`), needs no tree at
//! all (a gridded target builds its KD-tree only if asked), and converges to the same pose.

use std::borrow::Cow;
use std::sync::{Arc, OnceLock};

use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{add, cross, dot, norm, sub, V3};
use crate::kdtree::{centroid, check_points, KdTree, QUERY_CHUNK};
use crate::normals::PcaNormal;
use crate::scan_grid::{for_each_window_cell, grid_cells, GridAngles, ScanGrid};

pub type M3 = [[f64; 3]; 3];
pub type M6 = [[f64; 6]; 6];

/// The residual being minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Euclidean distance to the nearest target point.
    PointToPoint,
    /// Distance along the target normal to the target's local plane.
    PointToPlane,
}

/// Robust kernel (IRLS weight function) applied to residuals in units of the robust scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Plain least squares within the correspondence distance.
    L2,
    Huber,
    Tukey,
    Cauchy,
}

impl Kernel {
    /// Tuning constant (in robust σ) giving 95 % efficiency on Gaussian residuals.
    pub fn tuning(self) -> f64 {
        match self {
            Kernel::L2 => f64::INFINITY,
            Kernel::Huber => 1.345,
            Kernel::Tukey => 4.685,
            Kernel::Cauchy => 2.385,
        }
    }

    #[inline]
    fn weight(self, r: f64, c: f64) -> f64 {
        let a = r.abs();
        match self {
            Kernel::L2 => 1.0,
            Kernel::Huber => {
                if a <= c {
                    1.0
                } else {
                    c / a
                }
            }
            Kernel::Tukey => {
                if a >= c {
                    0.0
                } else {
                    let u = 1.0 - (a / c) * (a / c);
                    u * u
                }
            }
            Kernel::Cauchy => 1.0 / (1.0 + (a / c) * (a / c)),
        }
    }
}

/// A rigid transform `y = R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub r: M3,
    pub t: V3,
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    #[inline(always)]
    pub fn apply(&self, x: V3) -> V3 {
        add(self.rotate(x), self.t)
    }

    /// [`apply`](Self::apply) to every point, in parallel.
    pub fn apply_many(&self, points: &[V3]) -> Vec<V3> {
        points.par_iter().map(|p| self.apply(*p)).collect()
    }

    /// [`apply`](Self::apply) to each point, on this thread.
    pub fn apply_many_seq(&self, points: &[V3]) -> Vec<V3> {
        points.iter().map(|p| self.apply(*p)).collect()
    }

    /// Whether each mapped point lies in the axis-aligned box `lo ≤ p ≤ hi` (false for NaN).
    pub fn in_box_many(&self, points: &[V3], lo: V3, hi: V3) -> Vec<bool> {
        points
            .par_iter()
            .map(|p| {
                let q = self.apply(*p);
                (0..3).all(|d| q[d] >= lo[d] && q[d] <= hi[d])
            })
            .collect()
    }

    #[inline(always)]
    pub fn rotate(&self, x: V3) -> V3 {
        let r = &self.r;
        [dot(r[0], x), dot(r[1], x), dot(r[2], x)]
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Rigid { r, t: self.apply(other.t) }
    }

    /// From a 4×4 homogeneous matrix (row-major).
    pub fn from_m4(m: &[[f64; 4]; 4]) -> Rigid {
        Rigid { r: [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]], t: [m[0][3], m[1][3], m[2][3]] }
    }

    pub fn to_m4(&self) -> [[f64; 4]; 4] {
        let (r, t) = (&self.r, &self.t);
        [[r[0][0], r[0][1], r[0][2], t[0]], [r[1][0], r[1][1], r[1][2], t[1]], [r[2][0], r[2][1], r[2][2], t[2]], [0.0, 0.0, 0.0, 1.0]]
    }

    /// `exp(δ)` for `δ = [ω, v]`: rotation by `|ω|` about `ω` (Rodrigues), then translation `v`.
    pub fn exp(delta: &[f64; 6]) -> Rigid {
        let w = [delta[0], delta[1], delta[2]];
        let th = norm(w);
        let k = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]];
        let (a, b) = if th < 1e-8 { (1.0 - th * th / 6.0, 0.5 - th * th / 24.0) } else { (th.sin() / th, (1.0 - th.cos()) / (th * th)) };
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
                r[i][j] = if i == j { 1.0 } else { 0.0 } + a * k[i][j] + b * kk;
            }
        }
        Rigid { r, t: [delta[3], delta[4], delta[5]] }
    }

    /// Rotation angle (rad).
    pub fn angle(&self) -> f64 {
        let tr = self.r[0][0] + self.r[1][1] + self.r[2][2];
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }
}

/// A registration target: its points with (optionally) normals and the offsets of their local
/// planes (see [`crate::normals::PcaNormal`]), a KD-tree (built on first use when not given) and,
/// for a scan on its scanner grid, a [`GridIndex`] for projective association. Everything is
/// stored shifted by [`center`](Self::center) (the points' centroid).
pub struct Target {
    center: V3,
    len: usize,
    has_normals: bool,
    /// Points (target frame, not shifted), normals (zero rows: none) and offsets in their original
    /// order; `None` once a grid holds them (its entries carry all three: a target scan is
    /// large, and memory first touched costs more here than the copy saves).
    data: Option<PointData>,
    kd: OnceLock<KdPart>,
    /// The scanner's (elevation, azimuth) grid, when the target is a scan seen from its origin.
    grid: Option<GridIndex>,
}

/// A target's points with their normals and offsets, in their original order.
struct PointData {
    points: Vec<V3>,
    normals: Option<Vec<V3>>,
    offsets: Option<Vec<f64>>,
}

/// The KD-tree of a target with its normals and offsets in the tree's slot order.
struct KdPart {
    tree: Arc<KdTree>,
    normals: Option<Vec<V3>>,
    offsets: Option<Vec<f64>>,
}

/// What [`Target::from_scan_grid`] kept of a scan: the indices of the target's points in the
/// scan, their cells on the thinned grid, its shape, whether its columns wrap, and the number of
/// finite points the scan had.
pub struct GridSubset {
    pub index: Vec<u32>,
    pub rows: Vec<i32>,
    pub cols: Vec<i32>,
    pub nrows: usize,
    pub ncols: usize,
    pub wrap: bool,
    pub num_finite: usize,
}

/// How source points find their target point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Association {
    /// Exact nearest neighbour in the KD-tree (any target).
    KdTree,
    /// Projective: the source point's direction from the target scanner (the origin of the target
    /// frame) gives its grid cell in O(1); the nearest point of a small window of cells around it
    /// is the correspondence. Needs a target built [`Target::with_grid`].
    Grid,
}

/// A dense (row, col) lookup of a gridded target scan, with the grid's angles.
///
/// The angles ([`GridAngles`]) are fitted to the points themselves, so a caller only needs to know
/// the row/column of every point.
pub struct GridIndex {
    /// The grid's fitted directions.
    pub angles: GridAngles,
    pub nrows: usize,
    pub ncols: usize,
    pub wrap: bool,
    /// Half width of the searched window (cells).
    pub half: usize,
    /// Per cell (`row * ncols + col`): the point there in single precision (centred frame) and
    /// its entry. The window search reads only this (16 bytes a cell, so a window row is one or
    /// two cache lines) and the winner's exact entry afterwards: the search is memory-bound, and
    /// this way it misses the cache about a third as often as on the full entries.
    probe: Vec<ProbeCell>,
    /// The target's points with their normals and offsets in grid (row-major) order.
    entries: Vec<GridEntry>,
}

/// A grid cell as the window search reads it.
#[derive(Clone, Copy, Debug)]
struct ProbeCell {
    /// The point (target-centred frame, single precision); NaN in an empty cell.
    q: [f32; 3],
    /// Index into the entries, with [`HAS_NORMAL`] set when the point has a normal.
    tag: u32,
}
const HAS_NORMAL: u32 = 1 << 31;

/// A target point as the grid path reads it (target-centred frame).
#[derive(Clone, Copy, Debug, Default)]
struct GridEntry {
    q: V3,
    n: V3,
    off: f64,
    /// Original index of the point.
    index: u32,
}

impl GridIndex {
    /// Ask the memory system for the probe cells of the window around `cell` (its rows' first
    /// and last cells), so that they are in cache when [`nearest`](Self::nearest) reads them.
    /// A hint only: no effect on any result.
    #[inline]
    fn prefetch(&self, cell: Option<(i64, i64)>) {
        let Some((r0, c0)) = cell else { return };
        let h = self.half as i64;
        let (nr, nc) = (self.nrows as i64, self.ncols as i64);
        let (clo, chi) = ((c0 - h).clamp(0, nc - 1), (c0 + h).clamp(0, nc - 1));
        for r in (r0 - h).max(0)..=(r0 + h).min(nr - 1) {
            for c in [clo, chi] {
                let k = (r * nc + c) as usize;
                if let Some(cell) = self.probe.get(k) {
                    prefetch_read(cell);
                }
            }
        }
    }

    /// The grid `rows`/`cols` of every one of `points` (target frame, scanner at the origin), with
    /// their normals and offsets; entries are stored shifted by `center`. `cell`: the cell table of
    /// `rows`/`cols` ([`grid_cells`] with value `i` for point `i`) when the caller has it already.
    /// Errors on mismatched lengths, cells outside the grid, two points in one cell, a grid whose
    /// angles cannot be fitted (fewer than two distinct rows or columns).
    #[allow(clippy::too_many_arguments)]
    fn new(rows: &[i32], cols: &[i32], points: &[V3], center: V3, normals: Option<&[V3]>, offsets: Option<&[f64]>, nrows: usize,
           ncols: usize, wrap: bool, half: usize, cell: Option<Vec<u32>>) -> Result<GridIndex, CoreError> {
        if rows.len() != points.len() {
            return Err(CoreError::invalid("row", format!("{} row values for {} points", rows.len(), points.len())));
        }
        if half > 8 {
            return Err(CoreError::invalid("window", "half window must be <= 8 cells"));
        }
        let mut cell = match cell {
            Some(c) => c,
            None => grid_cells(rows, cols, nrows, ncols, |i| i as u32)?,
        };
        let angles = GridAngles::fit_cells(rows, cols, &cell, ncols, |i| i as u32, |k| points[k as usize])?;
        // Cells now hold original indices: renumber them in grid order and pack the entries.
        let mut occupied: Vec<u32> = Vec::with_capacity(points.len());
        for k in cell.iter_mut() {
            if *k != NO_CORR {
                occupied.push(*k);
                *k = (occupied.len() - 1) as u32;
            }
        }
        let entries: Vec<GridEntry> = occupied
            .par_iter()
            .map(|&i| {
                let i = i as usize;
                GridEntry { q: sub(points[i], center), n: normals.map_or([0.0; 3], |v| v[i]), off: offsets.map_or(0.0, |v| v[i]), index: i as u32 }
            })
            .collect();
        if entries.len() >= HAS_NORMAL as usize {
            return Err(CoreError::invalid("points", "more than 2^31 points on a grid"));
        }
        let probe = cell
            .par_iter()
            .map(|&k| {
                if k == NO_CORR {
                    return ProbeCell { q: [f32::NAN; 3], tag: 0 };
                }
                let e = &entries[k as usize];
                ProbeCell { q: [e.q[0] as f32, e.q[1] as f32, e.q[2] as f32], tag: k | if e.n == [0.0; 3] { 0 } else { HAS_NORMAL } }
            })
            .collect();
        Ok(GridIndex { angles, nrows, ncols, wrap, half, probe, entries })
    }

    /// Nearest point among the entries of the window around `cell` (from
    /// [`GridAngles::nearest_cell`]) that `need_normal` allows, within `max_d2`. `pc`: the query
    /// in the target's centred frame. Cells are visited in a fixed order and ties keep the first:
    /// deterministic. The candidates are
    /// compared in single precision (a few µm; the points are mm apart), the winner's distance is
    /// checked exactly.
    #[inline]
    fn nearest(&self, cell: Option<(i64, i64)>, pc: V3, max_d2: f64, need_normal: bool) -> Option<&GridEntry> {
        let (r0, c0) = cell?;
        let q = [pc[0] as f32, pc[1] as f32, pc[2] as f32];
        let need = if need_normal { HAS_NORMAL } else { 0 };
        // (the f32 gate is a hair wider than the exact one checked below)
        let mut best = ((max_d2 * (1.0 + 1e-5)) as f32, u32::MAX);
        for_each_window_cell(r0, c0, self.half, self.nrows, self.ncols, self.wrap, |cell| {
            let e = self.probe[cell];
            let (dx, dy, dz) = (q[0] - e.q[0], q[1] - e.q[1], q[2] - e.q[2]);
            let d2 = dx * dx + dy * dy + dz * dz;
            // (NaN: an empty cell, never taken)
            if d2 <= best.0 && (d2 < best.0 || best.1 == u32::MAX) && e.tag & need == need {
                best = (d2, e.tag & !HAS_NORMAL);
            }
        });
        if best.1 == u32::MAX {
            return None;
        }
        let e = &self.entries[best.1 as usize];
        let d = sub(pc, e.q);
        (dot(d, d) <= max_d2).then_some(e)
    }
}

impl Target {
    /// A target on `tree` (its points, in their original order, are the target's):
    /// `normals`/`offsets` indexed like those points. Points whose normal is zero (no estimate)
    /// take no part in point-to-plane correspondence.
    pub fn new(tree: Arc<KdTree>, normals: Option<&[V3]>, offsets: Option<&[f64]>) -> Result<Self, CoreError> {
        let c = tree.center();
        let mut points = vec![[0.0; 3]; tree.len()];
        for s in 0..tree.len() {
            points[tree.original_index(s) as usize] = add(tree.slot_point_centered(s), c);
        }
        let t = Target::assemble(points, c, normals.map(<[V3]>::to_vec), offsets.map(<[f64]>::to_vec))?;
        let kd = t.kd_part(tree);
        let _ = t.kd.set(kd);
        Ok(t)
    }

    /// A target on `points` (target frame); its KD-tree is built when first needed (KD-tree
    /// association), so a gridded target that only associates on its grid never builds one.
    /// Errors on no points, non-finite points and beyond 2³² − 1 points.
    pub fn from_points(points: &[V3], normals: Option<&[V3]>, offsets: Option<&[f64]>) -> Result<Self, CoreError> {
        // (what the KD-tree, built later, needs)
        check_points(points)?;
        Target::assemble(points.to_vec(), centroid(points), normals.map(<[V3]>::to_vec), offsets.map(<[f64]>::to_vec))
    }

    /// A target scan (scanner frame) thinned to every `stride`-th row and column of its grid:
    /// the finite points there, their normals and local-plane offsets from the
    /// `(2 normal_half + 1)²` window of the thinned grid (neighbours across a range jump above
    /// `max_range_jump` m left out), and projective association with a `(2 window + 1)²` search
    /// window. `wrap`: the columns wrap around (a full turn); `None`: when the finite points' columns
    /// span the whole grid. One pass, no temporaries beyond the thinned scan.
    #[allow(clippy::too_many_arguments)]
    pub fn from_scan_grid(points: &[V3], rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: Option<bool>, stride: usize,
                          normal_half: usize, max_range_jump: f64, window: usize) -> Result<(Target, GridSubset), CoreError> {
        if rows.len() != points.len() || cols.len() != points.len() {
            return Err(CoreError::invalid("row", format!("{} row and {} col values for {} points", rows.len(), cols.len(), points.len())));
        }
        if stride == 0 {
            return Err(CoreError::invalid("stride", "must be >= 1"));
        }
        if points.len() >= u32::MAX as usize {
            return Err(CoreError::invalid("points", "more than 2^32 - 1 points"));
        }
        let finite = |p: &V3| p[0].is_finite() && p[1].is_finite() && p[2].is_finite();
        // One pass: the finite points on the thinned grid, how many points are finite at all, and
        // the finite points' column range (for the default `wrap`).
        let s = stride as i32;
        let parts: Vec<(usize, Vec<u32>, i32, i32)> = points
            .par_chunks(QUERY_CHUNK)
            .enumerate()
            .map(|(k, chunk)| {
                let base = k * QUERY_CHUNK;
                let mut kept = Vec::with_capacity(chunk.len() / (stride * stride) + 1);
                let (mut count, mut lo, mut hi) = (0, i32::MAX, i32::MIN);
                for (j, p) in chunk.iter().enumerate() {
                    if finite(p) {
                        let i = base + j;
                        count += 1;
                        (lo, hi) = (lo.min(cols[i]), hi.max(cols[i]));
                        if rows[i] % s == 0 && cols[i] % s == 0 {
                            kept.push(i as u32);
                        }
                    }
                }
                (count, kept, lo, hi)
            })
            .collect();
        let num_finite = parts.iter().map(|p| p.0).sum::<usize>();
        if num_finite == 0 {
            return Err(CoreError::invalid("target", "has no finite points"));
        }
        let mut index = Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum());
        let (mut lo, mut hi) = (i32::MAX, i32::MIN);
        for (_, kept, l, h) in &parts {
            index.extend_from_slice(kept);
            (lo, hi) = (lo.min(*l), hi.max(*h));
        }
        drop(parts);
        let wrap = wrap.unwrap_or(ncols > 0 && lo == 0 && hi as i64 == ncols as i64 - 1);
        if index.is_empty() {
            return Err(CoreError::invalid("target", format!("has no finite points on every {stride}th row and column")));
        }
        let sub: Vec<V3> = index.par_iter().map(|&i| points[i as usize]).collect();
        let sr: Vec<i32> = index.par_iter().map(|&i| rows[i as usize] / s).collect();
        let sc: Vec<i32> = index.par_iter().map(|&i| cols[i as usize] / s).collect();
        let (gr, gc) = (nrows.div_ceil(stride), ncols.div_ceil(stride));
        let scan_grid = ScanGrid::new(&sub, &sr, &sc, gr, gc, wrap)?;
        let pn = scan_grid.normals(normal_half, max_range_jump);
        // (its cell table is the grid index's: built once)
        let cell = scan_grid.into_cells();
        let ok = |n: &PcaNormal| n.normal.iter().all(|v| v.is_finite()) && n.offset.is_finite();
        let normals: Vec<V3> = pn.par_iter().map(|n| if ok(n) { n.normal } else { [0.0; 3] }).collect();
        let offsets: Vec<f64> = pn.par_iter().map(|n| if ok(n) { n.offset } else { 0.0 }).collect();
        drop(pn);
        let center = centroid(&sub);
        let target = Target::assemble(sub, center, Some(normals), Some(offsets))?.with_grid_cells(&sr, &sc, gr, gc, wrap, window, Some(cell))?;
        Ok((target, GridSubset { index, rows: sr, cols: sc, nrows: gr, ncols: gc, wrap, num_finite }))
    }

    fn assemble(points: Vec<V3>, center: V3, normals: Option<Vec<V3>>, offsets: Option<Vec<f64>>) -> Result<Self, CoreError> {
        let n = points.len();
        if let Some(nr) = &normals {
            if nr.len() != n {
                return Err(CoreError::invalid("normals", format!("{} normals for {n} target points", nr.len())));
            }
            if nr.iter().any(|v| !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite())) {
                return Err(CoreError::invalid("normals", "contain NaN or inf"));
            }
        }
        if let Some(o) = &offsets {
            if o.len() != n {
                return Err(CoreError::invalid("offsets", format!("{} offsets for {n} target points", o.len())));
            }
            if normals.is_none() {
                return Err(CoreError::invalid("offsets", "need normals"));
            }
        }
        let offsets = offsets.map(|o| o.into_iter().map(|v| if v.is_finite() { v } else { 0.0 }).collect());
        Ok(Target { center, len: n, has_normals: normals.is_some(), data: Some(PointData { points, normals, offsets }), kd: OnceLock::new(), grid: None })
    }

    fn kd_part(&self, tree: Arc<KdTree>) -> KdPart {
        let normals = self.normals().map(|v| tree.slot_order(&v));
        let offsets = self.offsets().map(|v| tree.slot_order(&v));
        KdPart { tree, normals, offsets }
    }

    /// The KD-tree part, built on first use.
    fn kd(&self) -> &KdPart {
        self.kd.get_or_init(|| {
            // (the points were checked when the target was made: the build cannot fail)
            let tree = KdTree::build(&self.points()).expect("target points are finite and non-empty");
            self.kd_part(Arc::new(tree))
        })
    }

    /// `f(entry)` of every grid entry, scattered to the original order.
    fn from_entries<T: Copy + Default + Send>(&self, f: impl Fn(&GridEntry) -> T) -> Vec<T> {
        let g = self.grid.as_ref().expect("a target without its data has a grid");
        let mut out = vec![T::default(); self.len];
        for e in &g.entries {
            out[e.index as usize] = f(e);
        }
        out
    }

    /// The target's KD-tree (built now if it was not yet).
    pub fn tree(&self) -> Arc<KdTree> {
        self.kd().tree.clone()
    }

    /// The shift applied to every stored point (the points' centroid; the KD-tree's centre).
    pub fn center(&self) -> V3 {
        self.center
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Add the scanner grid of a target scan for [`Association::Grid`]: `rows`/`cols` of every
    /// point (indexed like the points), the grid shape, whether columns wrap (a full turn) and the
    /// half width of the searched window. The target frame must be the scanner frame (beams
    /// leave the origin).
    pub fn with_grid(self, rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: bool, half: usize) -> Result<Self, CoreError> {
        self.with_grid_cells(rows, cols, nrows, ncols, wrap, half, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn with_grid_cells(mut self, rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: bool, half: usize,
                       cell: Option<Vec<u32>>) -> Result<Self, CoreError> {
        let Some(d) = &self.data else {
            return Err(CoreError::invalid("grid", "the target has a grid already"));
        };
        let g = GridIndex::new(rows, cols, &d.points, self.center, d.normals.as_deref(), d.offsets.as_deref(), nrows, ncols, wrap, half,
                               cell)?;
        self.grid = Some(g);
        // (every point is on the grid: its entries hold them now)
        self.data = None;
        Ok(self)
    }

    pub fn has_normals(&self) -> bool {
        self.has_normals
    }

    /// The target's points (target frame), in their original order.
    pub fn points(&self) -> Cow<'_, [V3]> {
        match &self.data {
            Some(d) => Cow::Borrowed(&d.points),
            None => Cow::Owned(self.from_entries(|e| add(e.q, self.center))),
        }
    }

    /// The normals (zero rows: none), in the points' order.
    pub fn normals(&self) -> Option<Cow<'_, [V3]>> {
        match &self.data {
            Some(d) => d.normals.as_deref().map(Cow::Borrowed),
            None => self.has_normals.then(|| Cow::Owned(self.from_entries(|e| e.n))),
        }
    }

    /// The offsets of the local planes (m), in the points' order.
    pub fn offsets(&self) -> Option<Cow<'_, [f64]>> {
        match &self.data {
            Some(d) => d.offsets.as_deref().map(Cow::Borrowed),
            None => self.has_normals.then(|| Cow::Owned(self.from_entries(|e| e.off))),
        }
    }

    pub fn grid(&self) -> Option<&GridIndex> {
        self.grid.as_ref()
    }

    /// The KD-tree part when `assoc` needs it (KD-tree association, or a target without a grid);
    /// `None` when the pass associates on the grid. Call once per pass, outside the parallel loop.
    fn kd_for(&self, assoc: Association) -> Option<&KdPart> {
        match (assoc, &self.grid) {
            (Association::Grid, Some(_)) => None,
            _ => Some(self.kd()),
        }
    }

    /// Correspondences of `ys` (target-centred frame), one [`Corr`] each ([`NONE`] where
    /// nothing lies within `max_d2` or the residual is unusable). `kd` from
    /// [`kd_for`](Self::kd_for): `None` associates on the grid.
    fn correspond_all(&self, kd: Option<&KdPart>, method: Method, ys: &[V3], max_d2: f64) -> Vec<Corr> {
        match (kd, &self.grid) {
            (None, Some(g)) => {
                // Cells first, then the searches with the windows a few queries ahead already
                // requested from memory: the search is bound by memory latency, not arithmetic.
                const AHEAD: usize = 8;
                let cells: Vec<Option<(i64, i64)>> = ys.iter().map(|y| g.angles.nearest_cell(add(*y, self.center))).collect();
                for c in cells.iter().take(AHEAD) {
                    g.prefetch(*c);
                }
                (0..ys.len())
                    .map(|i| {
                        if let Some(c) = cells.get(i + AHEAD) {
                            g.prefetch(*c);
                        }
                        Self::grid_correspond(g, cells[i], ys[i], method, max_d2).unwrap_or(NONE)
                    })
                    .collect()
            }
            (kd, _) => {
                let kd = kd.unwrap_or_else(|| self.kd());
                ys.iter().map(|y| Self::kd_correspond(kd, method, *y, max_d2).unwrap_or(NONE)).collect()
            }
        }
    }

    #[inline]
    fn grid_correspond(g: &GridIndex, cell: Option<(i64, i64)>, y: V3, method: Method, max_d2: f64) -> Option<Corr> {
        let e = g.nearest(cell, y, max_d2, method == Method::PointToPlane)?;
        let d = sub(y, e.q);
        let d2 = dot(d, d);
        let (r, n) = match method {
            Method::PointToPoint => (d2.sqrt(), e.q),
            Method::PointToPlane => (dot(e.n, d) - e.off, e.n),
        };
        r.is_finite().then_some(Corr { index: e.index, r, n, d2 })
    }

    #[inline]
    fn kd_correspond(kd: &KdPart, method: Method, y: V3, max_d2: f64) -> Option<Corr> {
        let (d2, s) = kd.tree.nearest_slot_centered(y, max_d2)?;
        let s = s as usize;
        let q = kd.tree.slot_point_centered(s);
        let (r, n) = match method {
            Method::PointToPoint => (norm(sub(y, q)), q),
            Method::PointToPlane => {
                let n = kd.normals.as_ref()?[s];
                if n == [0.0; 3] {
                    return None;
                }
                let off = kd.offsets.as_ref().map_or(0.0, |o| o[s]);
                (dot(n, sub(y, q)) - off, n)
            }
        };
        r.is_finite().then_some(Corr { index: kd.tree.original_index(s), r, n, d2 })
    }
}

/// One pass's Gauss–Newton system and statistics (target-centred frame, `δ = [ω, v]`).
#[derive(Clone, Debug, Default)]
pub struct System {
    /// Σ w JᵀJ (robust weights).
    pub h: M6,
    /// Σ w Jᵀ r.
    pub g: [f64; 6],
    /// Σ JᵀJ with unit weights: the information matrix.
    pub information: M6,
    /// Correspondences found (the inliers of the distance gate).
    pub count: usize,
    /// Σ r² and Σ r over the correspondences (point-to-point: r is the distance).
    pub sum_r2: f64,
    pub sum_r: f64,
    /// Robust scale used (m): tuning × 1.4826 × median |r|, or the fixed scale given.
    pub scale: f64,
}

impl System {
    fn add(&mut self, o: &System) {
        for i in 0..6 {
            for j in 0..6 {
                self.h[i][j] += o.h[i][j];
                self.information[i][j] += o.information[i][j];
            }
            self.g[i] += o.g[i];
        }
        self.count += o.count;
        self.sum_r2 += o.sum_r2;
        self.sum_r += o.sum_r;
    }

    #[inline(always)]
    fn accumulate(&mut self, j: &[f64; 6], r: f64, w: f64) {
        for a in 0..6 {
            let wja = w * j[a];
            for b in a..6 {
                self.h[a][b] += wja * j[b];
                self.information[a][b] += j[a] * j[b];
            }
            self.g[a] += wja * r;
        }
    }

    fn symmetrise(&mut self) {
        for a in 0..6 {
            for b in 0..a {
                self.h[a][b] = self.h[b][a];
                self.information[a][b] = self.information[b][a];
            }
        }
    }
}

/// A read hint for the cache line holding `v` (no effect on results; a no-op off x86-64).
/// The crate's one `unsafe`: the intrinsic is marked so for its target feature (SSE, part of
/// every x86-64), and a prefetch neither faults nor reads anything into the program.
#[inline(always)]
#[allow(unsafe_code)]
fn prefetch_read<T>(v: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is baseline on x86-64; `v` is a valid reference and a prefetch has no effect
    // on memory or program state.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(v as *const T as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = v;
}

/// Correspondence of one source point.
#[derive(Clone, Copy)]
struct Corr {
    /// Original index of the target point ([`NO_CORR`]: none).
    index: u32,
    r: f64,
    /// Target normal (point-to-plane); the target point, centred (point-to-point).
    n: V3,
    /// Squared distance to the target point (m²).
    d2: f64,
}
const NO_CORR: u32 = u32::MAX;
const NONE: Corr = Corr { index: NO_CORR, r: 0.0, n: [0.0; 3], d2: f64::INFINITY };

/// The Gauss–Newton system of `source` under `x ↦ m(x)` (source frame → target frame, the
/// target's own coordinates, not centred) against `target`.
///
/// `scale`: the robust scale (m); `None` estimates it from this pass's residuals (MAD).
///
/// `assoc`: [`Association::Grid`] uses the target's scanner grid when it has one (and the KD-tree
/// otherwise).
#[allow(clippy::too_many_arguments)]
pub fn normal_equations(source: &[V3], m: &Rigid, target: &Target, method: Method, max_correspondence_distance: f64,
                        kernel: Kernel, scale: Option<f64>, assoc: Association) -> System {
    let c = target.center();
    // y = R x + t − c in the target's centred frame.
    let mc = Rigid { r: m.r, t: sub(m.t, c) };
    let max_d2 = max_correspondence_distance * max_correspondence_distance;
    let kd = target.kd_for(assoc);
    let corr: Vec<Corr> = source
        .par_chunks(QUERY_CHUNK)
        .flat_map_iter(|xs| target.correspond_all(kd, method, &mc.apply_many_seq(xs), max_d2))
        .collect();
    let tuning = kernel.tuning();
    let scale = match (kernel, scale) {
        (Kernel::L2, _) => f64::INFINITY,
        (_, Some(s)) => s,
        (_, None) => {
            // The median of an even subsample (every k-th pass point, ≥ MAD_SAMPLES of them) fixes
            // the scale to ~0.3 %, far inside what the kernel cares about.
            let k = (corr.len() / MAD_SAMPLES).max(1);
            let mut a: Vec<f64> = corr.iter().step_by(k).filter(|c| c.index != NO_CORR).map(|c| c.r.abs()).collect();
            if a.is_empty() {
                f64::INFINITY
            } else {
                let mid = a.len() / 2;
                let (_, med, _) = a.select_nth_unstable_by(mid, f64::total_cmp);
                (tuning * 1.4826 * *med).max(1e-6)
            }
        }
    };
    let parts: Vec<System> = source
        .par_chunks(QUERY_CHUNK)
        .zip(corr.par_chunks(QUERY_CHUNK))
        .map(|(xs, cs)| {
            let mut s = System::default();
            for (x, cr) in xs.iter().zip(cs) {
                if cr.index == NO_CORR {
                    continue;
                }
                let y = mc.apply(*x);
                s.count += 1;
                s.sum_r2 += cr.r * cr.r;
                s.sum_r += cr.r;
                let w = kernel.weight(cr.r, scale);
                match method {
                    Method::PointToPlane => {
                        let n = cr.n;
                        let a = cross(y, n);
                        s.accumulate(&[a[0], a[1], a[2], n[0], n[1], n[2]], cr.r, w);
                    }
                    Method::PointToPoint => {
                        let q = cr.n;
                        let d = sub(y, q);
                        // rows of −[y]× (d(ω × y)/dω) beside the identity
                        let rows = [[0.0, y[2], -y[1], 1.0, 0.0, 0.0], [-y[2], 0.0, y[0], 0.0, 1.0, 0.0], [y[1], -y[0], 0.0, 0.0, 0.0, 1.0]];
                        for k in 0..3 {
                            s.accumulate(&rows[k], d[k], w);
                        }
                    }
                }
            }
            s
        })
        .collect();
    let mut total = System::default();
    for p in &parts {
        total.add(p);
    }
    total.symmetrise();
    total.scale = scale;
    total
}

/// Signed residuals of every source point against the target's local surface (point-to-plane) or
/// nearest point (point-to-point), `NaN` where no target point lies within `max_distance`; the
/// original index of the target point, −1 where none; and the distance to it (m, `inf` where none).
/// `assoc` as in [`normal_equations`].
pub fn residuals(source: &[V3], m: &Rigid, target: &Target, method: Method, max_distance: f64, assoc: Association)
                 -> (Vec<f64>, Vec<i64>, Vec<f64>) {
    let c = target.center();
    let mc = Rigid { r: m.r, t: sub(m.t, c) };
    let max_d2 = max_distance * max_distance;
    let kd = target.kd_for(assoc);
    let out: Vec<Corr> = source
        .par_chunks(QUERY_CHUNK)
        .flat_map_iter(|xs| target.correspond_all(kd, method, &mc.apply_many_seq(xs), max_d2))
        .collect();
    let mut r = Vec::with_capacity(out.len());
    let mut i = Vec::with_capacity(out.len());
    let mut d = Vec::with_capacity(out.len());
    for cr in out {
        let found = cr.index != NO_CORR;
        r.push(if found { cr.r } else { f64::NAN });
        i.push(if found { cr.index as i64 } else { -1 });
        d.push(if found { cr.d2.sqrt() } else { f64::INFINITY });
    }
    (r, i, d)
}

/// Parameters of [`Icp`]; see `troughscan.icp` for their meaning and defaults.
#[derive(Clone, Copy, Debug)]
pub struct IcpParams {
    pub method: Method,
    pub max_correspondence_distance: f64,
    pub max_iterations: usize,
    /// Convergence when one step rotates less than this (rad) …
    pub rotation_eps: f64,
    /// … and translates the source centroid less than this (m).
    pub translation_eps: f64,
    pub kernel: Kernel,
    /// Fixed robust scale (m), or adaptive (MAD) when `None`.
    pub kernel_scale: Option<f64>,
    pub min_correspondences: usize,
    /// Divergence when the source centroid has moved farther than this from its initial place (m) …
    pub max_translation: f64,
    /// … or the rotation from the initial guess exceeds this (rad).
    pub max_rotation: f64,
    /// Correspondence search ([`Association::Grid`] falls back to the KD-tree for a target
    /// without a grid).
    pub association: Association,
    /// Coarse-to-fine: iterate first on every `coarse_stride`-th source point (along the Morton
    /// curve, so spread evenly over the cloud) until a step is below [`COARSE_EPS_FACTOR`] × the
    /// tolerances, then on all points until converged. 1: all points from the start.
    pub coarse_stride: usize,
}

/// The coarse stage of [`IcpParams::coarse_stride`] ends at steps below this multiple of
/// `rotation_eps`/`translation_eps`.
pub const COARSE_EPS_FACTOR: f64 = 10.0;

/// The robust (MAD) scale of a pass is the median over at least this many of its points.
pub const MAD_SAMPLES: usize = 131_072;

impl IcpParams {
    pub fn validate(&self) -> Result<(), CoreError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.max_correspondence_distance) {
            return Err(CoreError::invalid("max_correspondence_distance", "must be finite and > 0"));
        }
        if !(self.rotation_eps >= 0.0 && self.translation_eps >= 0.0) {
            return Err(CoreError::invalid("rotation_eps", "tolerances must be >= 0"));
        }
        if let Some(s) = self.kernel_scale {
            if !pos(s) {
                return Err(CoreError::invalid("kernel_scale", "must be finite and > 0"));
            }
        }
        if !(self.max_translation > 0.0 && self.max_rotation > 0.0) {
            return Err(CoreError::invalid("max_translation", "divergence bounds must be > 0"));
        }
        Ok(())
    }
}

/// How an ICP run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Running,
    Converged,
    MaxIterations,
    TooFewCorrespondences,
    /// The normal equations are singular: the correspondences do not constrain all six degrees.
    Degenerate,
    Diverged,
}

/// An ICP run, advanced one iteration at a time (so that a caller can check for interruption).
pub struct Icp<'a> {
    source: Vec<V3>,
    /// The coarse stage's subset of `source` (empty: none, or finished).
    coarse: Vec<V3>,
    source_center: V3,
    target: &'a Target,
    params: IcpParams,
    /// Source-centred → target-centred transform.
    current: Rigid,
    initial: Rigid,
    pub iterations: usize,
    pub status: Status,
    pub last: System,
}

impl<'a> Icp<'a> {
    /// Start from `init` = `T_target_source`. Non-finite source points must have been removed.
    pub fn new(source: &[V3], target: &'a Target, init: &Rigid, params: IcpParams) -> Result<Self, CoreError> {
        params.validate()?;
        if source.is_empty() {
            return Err(CoreError::invalid("source", "is empty (0 points)"));
        }
        if source.iter().any(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite())) {
            return Err(CoreError::invalid("source", "contains NaN or inf"));
        }
        if params.method == Method::PointToPlane && !target.has_normals() {
            return Err(CoreError::invalid("target_normals", "point-to-plane needs target normals"));
        }
        let p0 = source[0];
        let mut s = [0.0; 3];
        for p in source {
            s = add(s, sub(*p, p0));
        }
        let n = source.len() as f64;
        let sc = [p0[0] + s[0] / n, p0[1] + s[1] / n, p0[2] + s[2] / n];
        let src = morton_sorted(source.iter().map(|p| sub(*p, sc)).collect());
        let coarse = if params.coarse_stride > 1 { src.iter().step_by(params.coarse_stride).copied().collect() } else { Vec::new() };
        let tc = target.center();
        // y_c = R (x_c + sc) + t − tc
        let current = Rigid { r: init.r, t: sub(add(init.rotate(sc), init.t), tc) };
        Ok(Icp { source: src, coarse, source_center: sc, target, params, current, initial: current, iterations: 0, status: Status::Running, last: System::default() })
    }

    /// One Gauss–Newton iteration. Returns the status after it.
    pub fn step(&mut self) -> Status {
        if self.status != Status::Running {
            return self.status;
        }
        let p = &self.params;
        // The source is centred: hand the pass the transform from centred source to the target's frame.
        let tc = self.target.center();
        let m = Rigid { r: self.current.r, t: add(self.current.t, tc) };
        let coarse = !self.coarse.is_empty();
        let src = if coarse { &self.coarse } else { &self.source };
        let sys = normal_equations(src, &m, self.target, p.method, p.max_correspondence_distance, p.kernel, p.kernel_scale, p.association);
        self.iterations += 1;
        let enough = sys.count >= p.min_correspondences.max(6);
        self.last = sys;
        if !enough {
            self.status = Status::TooFewCorrespondences;
            return self.status;
        }
        let h = Matrix6::from_fn(|i, j| self.last.h[i][j]);
        let g = Vector6::from_fn(|i, _| self.last.g[i]);
        let Some(chol) = h.cholesky() else {
            self.status = Status::Degenerate;
            return self.status;
        };
        let d = chol.solve(&(-g));
        let delta = [d[0], d[1], d[2], d[3], d[4], d[5]];
        if delta.iter().any(|v| !v.is_finite()) {
            self.status = Status::Diverged;
            return self.status;
        }
        let before = self.current;
        self.current = Rigid::exp(&delta).compose(&self.current);
        // Motion of the source centroid (x_c = 0) and rotation of this step.
        let moved = norm(sub(self.current.t, before.t));
        let step_rot = norm([delta[0], delta[1], delta[2]]);
        let total_t = norm(sub(self.current.t, self.initial.t));
        let rel = Rigid { r: transpose(&self.initial.r), t: [0.0; 3] }.compose(&Rigid { r: self.current.r, t: [0.0; 3] });
        if total_t > p.max_translation || rel.angle() > p.max_rotation {
            self.status = Status::Diverged;
        } else if coarse && step_rot <= COARSE_EPS_FACTOR * p.rotation_eps && moved <= COARSE_EPS_FACTOR * p.translation_eps {
            // on to all points (not yet converged: the last system is the subset's)
            self.coarse = Vec::new();
            if self.iterations >= p.max_iterations {
                self.status = Status::MaxIterations;
            }
        } else if !coarse && step_rot <= p.rotation_eps && moved <= p.translation_eps {
            self.status = Status::Converged;
        } else if self.iterations >= p.max_iterations {
            self.status = Status::MaxIterations;
        }
        self.status
    }

    /// Run to the end.
    pub fn run(&mut self) -> Status {
        while self.step() == Status::Running {}
        self.status
    }

    /// The current estimate of `T_target_source`.
    pub fn t_target_source(&self) -> Rigid {
        let tc = self.target.center();
        let r = self.current.r;
        // p_t = R (p_s − sc) + t + tc
        let t = add(sub(self.current.t, Rigid { r, t: [0.0; 3] }.apply(self.source_center)), tc);
        Rigid { r, t }
    }

    /// Centre of rotation of the information matrix (target frame): the target's centre.
    pub fn rotation_center(&self) -> V3 {
        self.target.center()
    }

    pub fn num_source(&self) -> usize {
        self.source.len()
    }
}

/// Points reordered along a Z-order (Morton) curve, so that consecutive nearest-neighbour queries
/// touch nearby tree nodes (3× faster than a random order on 1M points). Deterministic.
pub fn morton_sorted(pts: Vec<V3>) -> Vec<V3> {
    if pts.is_empty() {
        return pts;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &pts {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let ext = (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let spread = |v: u64| {
        // 21 bits → every third bit of 63
        let mut x = v & 0x1f_ffff;
        x = (x | (x << 32)) & 0x1f_0000_0000_ffff;
        x = (x | (x << 16)) & 0x1f_0000_ff00_00ff;
        x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
        x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
        (x | (x << 2)) & 0x1249_2492_4924_9249
    };
    let scale = ((1u64 << 21) - 1) as f64 / ext;
    let key = |p: &V3| {
        let q = |d: usize| ((p[d] - lo[d]) * scale) as u64;
        spread(q(0)) | (spread(q(1)) << 1) | (spread(q(2)) << 2)
    };
    // Sort (key, index) pairs, ties by index (deterministic), then gather: half the bytes moved
    // of sorting the points themselves.
    let mut keyed: Vec<(u64, u32)> = pts.par_iter().enumerate().map(|(i, p)| (key(p), i as u32)).collect();
    keyed.par_sort_unstable();
    keyed.par_iter().map(|&(_, i)| pts[i as usize]).collect()
}

pub fn transpose(r: &M3) -> M3 {
    [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]]
}

/// Least-squares rigid (or similarity, `with_scale`) transform mapping `source[i]` onto
/// `target[i]` (Kabsch / Umeyama), computed about the two centroids. Returns the transform and
/// the scale factor (1 without scale).
pub fn align_point_pairs(source: &[V3], target: &[V3], with_scale: bool) -> Result<(Rigid, f64), CoreError> {
    if source.len() != target.len() {
        return Err(CoreError::invalid("target_points", format!("{} target points for {} source points", target.len(), source.len())));
    }
    if source.len() < 3 {
        return Err(CoreError::invalid("source_points", format!("need at least 3 pairs, got {}", source.len())));
    }
    let mean = |v: &[V3]| {
        let p0 = v[0];
        let mut s = [0.0; 3];
        for p in v {
            s = add(s, sub(*p, p0));
        }
        let n = v.len() as f64;
        [p0[0] + s[0] / n, p0[1] + s[1] / n, p0[2] + s[2] / n]
    };
    let (cs, ct) = (mean(source), mean(target));
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    let mut var_s = 0.0;
    for (a, b) in source.iter().zip(target) {
        let x = sub(*a, cs);
        let y = sub(*b, ct);
        var_s += dot(x, x);
        for i in 0..3 {
            for j in 0..3 {
                cov[(i, j)] += y[i] * x[j];
            }
        }
    }
    let n = source.len() as f64;
    cov /= n;
    var_s /= n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(CoreError::invalid("source_points", "SVD failed"));
    };
    let sv = svd.singular_values;
    // Rank: the pairs must not be collinear.
    if !(sv[1] > 1e-12 * sv[0].max(f64::MIN_POSITIVE)) {
        return Err(CoreError::invalid("source_points", "points are collinear or coincident: the rotation is undetermined"));
    }
    let d = if (u * vt).determinant() < 0.0 { -1.0 } else { 1.0 };
    let s_mat = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d));
    let rm = u * s_mat * vt;
    let scale = if with_scale { (sv[0] + sv[1] + d * sv[2]) / var_s } else { 1.0 };
    let r: M3 = [[rm[(0, 0)], rm[(0, 1)], rm[(0, 2)]], [rm[(1, 0)], rm[(1, 1)], rm[(1, 2)]], [rm[(2, 0)], rm[(2, 1)], rm[(2, 2)]]];
    let rot = Rigid { r, t: [0.0; 3] };
    let rc = rot.apply(cs);
    let t = sub(ct, [scale * rc[0], scale * rc[1], scale * rc[2]]);
    Ok((Rigid { r, t }, scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::normals::knn_normals;
    use crate::rng::Counter;

    /// Three orthogonal planes with a bump: fully constrained.
    fn corner(n: usize, seed: u64, noise: f64) -> Vec<V3> {
        let rng = Counter::new(seed, 0);
        (0..n as u64)
            .map(|i| {
                let a = 2.0 * rng.uniform(i, 0);
                let b = 2.0 * rng.uniform(i, 1);
                let e = noise * rng.normal(i, 2);
                match i % 3 {
                    0 => [a, b, e + 0.1 * (a * b).sin()],
                    1 => [a, e, b],
                    _ => [e, a, b],
                }
            })
            .collect()
    }

    fn params(method: Method) -> IcpParams {
        IcpParams { method, max_correspondence_distance: 0.3, max_iterations: 60, rotation_eps: 1e-8, translation_eps: 1e-8,
                    kernel: Kernel::Tukey, kernel_scale: None, min_correspondences: 10, max_translation: 3.0, max_rotation: 0.8,
                    association: Association::KdTree, coarse_stride: 1 }
    }

    #[test]
    fn recovers_a_known_transform() {
        let off = [3.1e5, 4.2e6, 120.0];
        let tgt: Vec<V3> = corner(20000, 1, 0.0).into_iter().map(|p| add(p, off)).collect();
        let truth = Rigid::exp(&[0.02, -0.03, 0.04, 0.05, -0.03, 0.02]);
        // Source points: target points mapped by truth⁻¹, so that truth maps them back.
        let inv = Rigid { r: transpose(&truth.r), t: [0.0; 3] };
        let inv = Rigid { r: inv.r, t: sub([0.0; 3], inv.rotate(truth.t)) };
        // truth is about the world origin; express it about `off` for a realistic site pose
        let shift = |p: V3| sub(p, off);
        let map = |seed: u64| -> Vec<V3> { corner(20000, seed, 0.0).into_iter().map(|p| add(inv.apply(shift(add(p, off))), off)).collect() };
        let tree = Arc::new(KdTree::build(&tgt).unwrap());
        let nrm: Vec<V3> = knn_normals(&tree, &tgt, 10, 1.0, None).into_iter().map(|n| n.normal).collect();
        let target = Target::new(tree, Some(&nrm), None).unwrap();
        // T_target_source: p ↦ truth(p − off) + off
        let expected = Rigid { r: truth.r, t: add(sub(truth.t, truth.rotate(off)), off) };
        for method in [Method::PointToPoint, Method::PointToPlane] {
            // point-to-point needs the same samples to converge exactly; point-to-plane does not
            let src = map(if method == Method::PointToPoint { 1 } else { 2 });
            let mut icp = Icp::new(&src, &target, &Rigid::IDENTITY, params(method)).unwrap();
            let st = icp.run();
            assert!(matches!(st, Status::Converged | Status::MaxIterations), "{method:?} {st:?}");
            let got = icp.t_target_source();
            let err_r = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| (got.r[i][j] - expected.r[i][j]).abs()).fold(0.0, f64::max);
            // translation error where the data are (a rotation error moves the origin, 1e6 m away)
            let err_t = norm(sub(got.apply(off), expected.apply(off)));
            // Point-to-plane on other samples of the curved bump keeps a second-order sampling
            // bias of order κ·spacing² ≈ 1e-5 m; the same samples converge to round-off.
            let tol = if method == Method::PointToPlane { 1e-5 } else { 1e-9 };
            assert!(err_r < tol && err_t < tol, "{method:?}: {err_r} rad {err_t} m after {} iterations", icp.iterations);
        }
    }

    #[test]
    fn plane_is_degenerate_and_no_overlap_is_reported() {
        let rng = Counter::new(4, 0);
        let plane: Vec<V3> = (0..5000u64).map(|i| [rng.uniform(i, 0), rng.uniform(i, 1), 0.0]).collect();
        let tree = Arc::new(KdTree::build(&plane).unwrap());
        let nrm = vec![[0.0, 0.0, 1.0]; plane.len()];
        let target = Target::new(tree, Some(&nrm), None).unwrap();
        let mut icp = Icp::new(&plane, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
        assert_eq!(icp.run(), Status::Degenerate);
        let far: Vec<V3> = plane.iter().map(|p| add(*p, [0.0, 0.0, 10.0])).collect();
        let mut icp = Icp::new(&far, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
        assert_eq!(icp.run(), Status::TooFewCorrespondences);
        assert_eq!(icp.iterations, 1);
    }

    /// A full-turn scan of the inside of a box room from `origin` (world frame) on a grid of
    /// 1° steps, rows from +60° down; points in the frame of a scanner at `origin` rotated by `r`.
    fn room_scan(origin: V3, r: &Rigid, noise: f64, seed: u64) -> (Vec<V3>, Vec<i32>, Vec<i32>) {
        let (lo, hi) = ([-5.0, -4.0, -2.0], [6.0, 5.0, 3.0]);
        let rng = Counter::new(seed, 0);
        let (mut p, mut rows, mut cols) = (Vec::new(), Vec::new(), Vec::new());
        let step = 1f64.to_radians();
        for i in 0..120 {
            for j in 0..360 {
                if (i * 7 + j * 3) % 11 == 0 {
                    continue; // holes, as in a subsampled scan
                }
                let (el, az) = (60f64.to_radians() - i as f64 * step, j as f64 * step);
                let d = r.rotate([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]);
                let t = (0..3).map(|k| if d[k].abs() < 1e-12 { f64::INFINITY } else if d[k] > 0.0 { (hi[k] - origin[k]) / d[k] } else { (lo[k] - origin[k]) / d[k] }).fold(f64::INFINITY, f64::min);
                // a bump on the floor breaks the box's symmetries
                let k = p.len() as u64;
                let t = t + noise * rng.normal(k, 0);
                let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
                // (along the beam, as a scanner measures: shortened by the bump's height / |d_z|)
                let t = if w[2] < lo[2] + 1e-9 { t - 0.2 * (-(w[0] - 1.0).powi(2) - w[1].powi(2)).exp() / -d[2] } else { t };
                let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
                // scanner frame: rᵀ (w − origin)
                let q = sub(w, origin);
                let rt = transpose(&r.r);
                p.push([dot(rt[0], q), dot(rt[1], q), dot(rt[2], q)]);
                rows.push(i);
                cols.push(j);
            }
        }
        (p, rows, cols)
    }

    #[test]
    fn grid_association_agrees_with_the_kd_tree() {
        let (tp, tr, tc) = room_scan([0.0; 3], &Rigid::IDENTITY, 0.002, 1);
        let pose = Rigid::exp(&[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]);
        let origin = [1.5, -0.8, 0.3];
        let (sp, _, _) = room_scan(origin, &pose, 0.002, 2);
        let truth = Rigid { r: pose.r, t: origin };
        let tree = Arc::new(KdTree::build(&tp).unwrap());
        let g = crate::scan_grid::ScanGrid::new(&tp, &tr, &tc, 120, 360, true).unwrap();
        let pn = g.normals(1, 0.05);
        let nrm: Vec<V3> = pn.iter().map(|n| n.normal).collect();
        let off: Vec<f64> = pn.iter().map(|n| n.offset).collect();
        let target = Target::new(tree, Some(&nrm), Some(&off)).unwrap().with_grid(&tr, &tc, 120, 360, true, 1).unwrap();
        let gi = target.grid().unwrap();
        let ga = gi.angles;
        assert!((ga.del - 1f64.to_radians()).abs() < 1e-9 && (ga.daz - 1f64.to_radians()).abs() < 1e-9, "{} {}", ga.del, ga.daz);
        assert!((ga.el_top - 60f64.to_radians()).abs() < 1e-7 && ga.az0.abs() < 1e-7);
        let init = Rigid::exp(&[0.01, -0.005, 0.012, 0.03, -0.02, 0.02]).compose(&truth);
        let mut got = Vec::new();
        for assoc in [Association::KdTree, Association::Grid] {
            let mut p = params(Method::PointToPlane);
            p.association = assoc;
            p.rotation_eps = 1e-7;
            p.translation_eps = 1e-7;
            let mut icp = Icp::new(&sp, &target, &init, p).unwrap();
            let st = icp.run();
            assert!(matches!(st, Status::Converged), "{assoc:?} {st:?}");
            let t = icp.t_target_source();
            // error against the truth where the data are (2 mm noise, ~40k points: ≪ 1 mm)
            let err_t = norm(sub(t.apply([2.0, 1.0, 0.0]), truth.apply([2.0, 1.0, 0.0])));
            let err_r = Rigid { r: transpose(&truth.r), t: [0.0; 3] }.compose(&Rigid { r: t.r, t: [0.0; 3] }).angle();
            assert!(err_t < 2e-3 && err_r < 5e-4, "{assoc:?}: {err_t} m {err_r} rad");
            assert!(icp.last.count as f64 > 0.5 * sp.len() as f64, "{assoc:?}: {} correspondences", icp.last.count);
            got.push(t);
        }
        // the two associations agree to a fraction of the noise-derived uncertainty
        let d = norm(sub(got[0].apply([2.0, 1.0, 0.0]), got[1].apply([2.0, 1.0, 0.0])));
        assert!(d < 1e-3, "grid vs kd-tree: {d} m");
        // a target without a grid: Grid falls back to the KD-tree (same result bit for bit)
        let plain = Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), Some(&off)).unwrap();
        let a = normal_equations(&sp, &init, &plain, Method::PointToPlane, 0.2, Kernel::Tukey, None, Association::Grid);
        let b = normal_equations(&sp, &init, &plain, Method::PointToPlane, 0.2, Kernel::Tukey, None, Association::KdTree);
        assert_eq!(a.h, b.h);
        // bad grids
        assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None).unwrap().with_grid(&tr[1..], &tc, 120, 360, true, 1).is_err());
        assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None).unwrap().with_grid(&tr, &tc, 100, 360, true, 1).is_err());
    }

    #[test]
    fn kabsch_and_umeyama() {
        let src = corner(50, 5, 0.0);
        let truth = Rigid::exp(&[0.3, -0.2, 0.9, 1.0, 2.0, -3.0]);
        for &s in &[1.0, 1.7] {
            let tgt: Vec<V3> = src.iter().map(|p| {
                let q = truth.rotate(*p);
                add([s * q[0], s * q[1], s * q[2]], truth.t)
            }).collect();
            let (got, scale) = align_point_pairs(&src, &tgt, s != 1.0).unwrap();
            assert!((scale - s).abs() < 1e-10);
            for i in 0..3 {
                assert!((got.t[i] - truth.t[i]).abs() < 1e-9);
                for j in 0..3 {
                    assert!((got.r[i][j] - truth.r[i][j]).abs() < 1e-10);
                }
            }
        }
        assert!(align_point_pairs(&src[..2], &src[..2], false).is_err());
        let line: Vec<V3> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert!(align_point_pairs(&line, &line, false).is_err());
    }
}
