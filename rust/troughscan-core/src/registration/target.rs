//! The registration target: points with (optionally) normals and local-plane offsets, a KD-tree
//! and, for a scan on its scanner grid, a [`GridIndex`]; and the correspondence of a source point
//! with it (nearest target point within a distance, by either association).

use std::borrow::Cow;
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{add, dot, norm, sub, Rigid, V3};
use crate::registration::grid_index::{GridEntry, GridIndex};
use crate::registration::icp::Method;
use crate::registration::kdtree::{centroid, check_points, KdTree, QUERY_CHUNK};
use crate::registration::normals::PcaNormal;
use crate::registration::scan_grid::{check_half_window, ScanGrid};

/// A registration target: its points with (optionally) normals and the offsets of their local
/// planes (see [`crate::registration::normals::PcaNormal`]), a KD-tree (built on first use when not given) and,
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

/// Correspondence of one source point.
#[derive(Clone, Copy)]
pub(crate) struct Corr {
    /// Original index of the target point ([`NO_CORR`]: none).
    pub index: u32,
    pub r: f64,
    /// Target normal (point-to-plane); the target point, centred (point-to-point).
    pub n: V3,
    /// Squared distance to the target point (m²).
    pub d2: f64,
}
pub(crate) const NO_CORR: u32 = u32::MAX;
const NONE: Corr = Corr { index: NO_CORR, r: 0.0, n: [0.0; 3], d2: f64::INFINITY };

impl Target {
    /// A target on `tree` (its points, in their original order, are the target's):
    /// `normals`/`offsets` indexed like those points. Points whose normal is zero (no estimate)
    /// take no part in point-to-plane correspondence.
    pub fn new(tree: Arc<KdTree>, normals: Option<&[V3]>, offsets: Option<&[f64]>) -> Result<Self, CoreError> {
        let c = tree.center();
        let mut points = vec![[0.0; 3]; tree.len()];
        for s in 0..tree.len() {
            points[tree.original_index(s) as usize] = tree.slot_point(s);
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
    /// span the whole grid. One pass, no temporaries beyond the thinned scan. (One function for
    /// that reason: each step hands its buffers to the next and drops them.)
    // (the scan, its grid and the thinning, normal and search parameters of one preparation)
    #[allow(clippy::too_many_arguments)]
    pub fn from_scan_grid(
        points: &[V3], rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: Option<bool>, stride: usize,
        normal_half: usize, max_range_jump: f64, window: usize,
    ) -> Result<(Target, GridSubset), CoreError> {
        if rows.len() != points.len() || cols.len() != points.len() {
            return Err(CoreError::invalid(
                "row",
                format!("{} row and {} col values for {} points", rows.len(), cols.len(), points.len()),
            ));
        }
        if stride == 0 || stride > nrows.max(ncols).max(1) || stride > i32::MAX as usize {
            return Err(CoreError::invalid(
                "stride",
                format!("must be >= 1 and <= the larger grid dimension ({}), got {stride}", nrows.max(ncols)),
            ));
        }
        check_half_window(normal_half, "normal_half")?;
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
            return Err(CoreError::invalid(
                "target",
                format!("has no finite points on every {stride}th row and column"),
            ));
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
        let target = Target::assemble(sub, center, Some(normals), Some(offsets))?.with_grid_cells(
            &sr,
            &sc,
            gr,
            gc,
            wrap,
            window,
            Some(cell),
        )?;
        Ok((target, GridSubset { index, rows: sr, cols: sc, nrows: gr, ncols: gc, wrap, num_finite }))
    }

    fn assemble(
        points: Vec<V3>, center: V3, normals: Option<Vec<V3>>, offsets: Option<Vec<f64>>,
    ) -> Result<Self, CoreError> {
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
        Ok(Target {
            center,
            len: n,
            has_normals: normals.is_some(),
            data: Some(PointData { points, normals, offsets }),
            kd: OnceLock::new(),
            grid: None,
        })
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
    fn scatter_entries<T: Copy + Default + Send>(&self, f: impl Fn(&GridEntry) -> T) -> Vec<T> {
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
    pub fn with_grid(
        self, rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: bool, half: usize,
    ) -> Result<Self, CoreError> {
        self.with_grid_cells(rows, cols, nrows, ncols, wrap, half, None)
    }

    // (with_grid's arguments and the cell table when the caller has it)
    #[allow(clippy::too_many_arguments)]
    fn with_grid_cells(
        mut self, rows: &[i32], cols: &[i32], nrows: usize, ncols: usize, wrap: bool, half: usize,
        cell: Option<Vec<u32>>,
    ) -> Result<Self, CoreError> {
        let Some(d) = &self.data else {
            return Err(CoreError::invalid("grid", "the target has a grid already"));
        };
        let g = GridIndex::new(
            rows,
            cols,
            &d.points,
            self.center,
            d.normals.as_deref(),
            d.offsets.as_deref(),
            nrows,
            ncols,
            wrap,
            half,
            cell,
        )?;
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
            None => Cow::Owned(self.scatter_entries(|e| add(e.q, self.center))),
        }
    }

    /// The normals (zero rows: none), in the points' order.
    pub fn normals(&self) -> Option<Cow<'_, [V3]>> {
        match &self.data {
            Some(d) => d.normals.as_deref().map(Cow::Borrowed),
            None => self.has_normals.then(|| Cow::Owned(self.scatter_entries(|e| e.n))),
        }
    }

    /// The offsets of the local planes (m), in the points' order.
    pub fn offsets(&self) -> Option<Cow<'_, [f64]>> {
        match &self.data {
            Some(d) => d.offsets.as_deref().map(Cow::Borrowed),
            None => self.has_normals.then(|| Cow::Owned(self.scatter_entries(|e| e.off))),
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

    /// `m` (into the target frame) followed by the shift into the target's centred frame:
    /// `y = R x + t − center`.
    pub(crate) fn centred(&self, m: &Rigid) -> Rigid {
        Rigid { r: m.r, t: sub(m.t, self.center) }
    }

    /// Correspondences of every `source` point mapped by `mc` (from [`centred`](Self::centred))
    /// within `max_distance`, one [`Corr`] each, in fixed chunks (in parallel).
    pub(crate) fn correspond_many(
        &self, source: &[V3], mc: &Rigid, method: Method, max_distance: f64, assoc: Association,
    ) -> Vec<Corr> {
        let max_d2 = max_distance * max_distance;
        let kd = self.kd_for(assoc);
        source
            .par_chunks(QUERY_CHUNK)
            .flat_map_iter(|xs| self.correspond_all(kd, method, &mc.apply_many_seq(xs), max_d2))
            .collect()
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
                let cells: Vec<Option<(i64, i64)>> =
                    ys.iter().map(|y| g.angles.nearest_cell(add(*y, self.center))).collect();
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
