//! Projective association on a target scan's grid: the direction of a source point seen from the
//! target scanner gives its grid cell in O(1), and the nearest point of a small window of cells
//! around it is taken. On a 1M-point scan pair that is cheaper per iteration than the KD-tree
//! (1.5× on a 1M-point scan, `cargo bench`), needs no tree at all (a gridded target builds its
//! KD-tree only if asked), and converges to the same pose.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{dot, sub, V3};
use crate::registration::grid_angles::GridAngles;
use crate::registration::scan_grid::{for_each_window_cell, grid_cells, EMPTY};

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
    pub(crate) entries: Vec<GridEntry>,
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
pub(crate) struct GridEntry {
    pub q: V3,
    pub n: V3,
    pub off: f64,
    /// Original index of the point.
    pub index: u32,
}

impl GridIndex {
    /// Ask the memory system for the probe cells of the window around `cell` (its rows' first
    /// and last cells), so that they are in cache when [`nearest`](Self::nearest) reads them.
    /// A hint only: no effect on any result.
    #[inline]
    pub(crate) fn prefetch(&self, cell: Option<(i64, i64)>) {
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
    // (the grid's shape and window, the points and their attributes: each argument is one of them)
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        rows: &[i32], cols: &[i32], points: &[V3], center: V3, normals: Option<&[V3]>, offsets: Option<&[f64]>,
        nrows: usize, ncols: usize, wrap: bool, half: usize, cell: Option<Vec<u32>>,
    ) -> Result<GridIndex, CoreError> {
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
            if *k != EMPTY {
                occupied.push(*k);
                *k = (occupied.len() - 1) as u32;
            }
        }
        let entries: Vec<GridEntry> = occupied
            .par_iter()
            .map(|&i| {
                let i = i as usize;
                GridEntry {
                    q: sub(points[i], center),
                    n: normals.map_or([0.0; 3], |v| v[i]),
                    off: offsets.map_or(0.0, |v| v[i]),
                    index: i as u32,
                }
            })
            .collect();
        if entries.len() >= HAS_NORMAL as usize {
            return Err(CoreError::invalid("points", "more than 2^31 points on a grid"));
        }
        let probe = cell
            .par_iter()
            .map(|&k| {
                if k == EMPTY {
                    return ProbeCell { q: [f32::NAN; 3], tag: 0 };
                }
                let e = &entries[k as usize];
                ProbeCell {
                    q: [e.q[0] as f32, e.q[1] as f32, e.q[2] as f32],
                    tag: k | if e.n == [0.0; 3] { 0 } else { HAS_NORMAL },
                }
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
    pub(crate) fn nearest(
        &self, cell: Option<(i64, i64)>, pc: V3, max_d2: f64, need_normal: bool,
    ) -> Option<&GridEntry> {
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
