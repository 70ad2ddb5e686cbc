//! The local planes of a grid target from the least-squares quadric patch of each point's 3×3 grid
//! window (the registration's final pass; the model and why it is needed are in
//! `python/troughscan/registration/quadric.py`, which also makes the patterns' operators).
//!
//! A window point `j` (`j = 3(a + 1) + (b + 1)` for the grid steps `(a, b) ∈ {−1, 0, 1}²`, so the
//! opposite of `j` is `8 − j`) is on the centre's surface when its range (distance from the scanner,
//! the origin of the target frame) differs from the centre's by at most `max_range_jump`, or when the
//! range changes at most that much less linearly through the centre with the opposite point. The
//! pattern of usable points (bit `j`) selects an operator `W` (3 × 9): its rows map the window's
//! coordinates about the centre to the patch's `∂P/∂α`, `∂P/∂β` and its mean over the centre cell.
//! The plane is the normal `∂P/∂α × ∂P/∂β` (unit, facing the scanner) and its offset the normal's
//! product with that mean. Where the pattern fixes no quadric, the normal vanishes or the point had
//! no plane, the point keeps the plane it had. Frames: the target's (scanner frame); metres.
//!
//! Each point's plane depends on its window only: the result does not depend on the number of
//! threads, and the sums run in the window's order.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{cross, dot, sub, V3};
use crate::registration::scan_grid::ScanGrid;

/// Patterns of usable window points (bit `j`: point `j` is used).
pub const PATTERNS: usize = 512;

/// The rows of a pattern's patch fit: `∂P/∂α`, `∂P/∂β` and the mean over the centre cell, as weights
/// of the nine window points (zero for the points not used).
pub type Operator = [[f64; 9]; 3];

/// `(normals, offsets)` of the grid's points: the quadric planes where a patch is fixed (module
/// doc), else `normals[i]`, `offsets[i]` as given. `operators[code]` and `fits[code]` (whether the
/// pattern fixes a quadric) for every one of the [`PATTERNS`].
pub fn quadric_planes(
    grid: &ScanGrid, normals: &[V3], offsets: &[f64], operators: &[Operator], fits: &[bool], max_range_jump: f64,
) -> Result<(Vec<V3>, Vec<f64>), CoreError> {
    let pts = grid.points();
    if normals.len() != pts.len() || offsets.len() != pts.len() {
        return Err(CoreError::invalid("normals", "one normal and one offset per point"));
    }
    if operators.len() != PATTERNS || fits.len() != PATTERNS {
        return Err(CoreError::invalid("operators", format!("expected {PATTERNS} operators and fits")));
    }
    if !(max_range_jump >= 0.0) {
        return Err(CoreError::invalid("max_range_jump", format!("must be >= 0, got {max_range_jump}")));
    }
    let planes: Vec<(V3, f64)> = (0..pts.len())
        .into_par_iter()
        .map(|i| {
            let kept = (normals[i], offsets[i]);
            if normals[i].iter().all(|&v| v == 0.0) {
                return kept;
            }
            let (r, c) = grid.cell_of(i);
            let mut window = [None; 9];
            let mut range = [f64::NAN; 9];
            for (j, w) in window.iter_mut().enumerate() {
                let (a, b) = (j as i64 / 3 - 1, j as i64 % 3 - 1);
                *w = grid.at(r + a, c + b);
                if let Some(k) = *w {
                    range[j] = dot(pts[k], pts[k]).sqrt();
                }
            }
            let step: [f64; 9] = std::array::from_fn(|j| range[j] - range[4]);
            let mut code = 0usize;
            for j in 0..9 {
                // (NaN, a missing point, is not on the surface)
                if step[j].abs() <= max_range_jump || (step[j] + step[8 - j]).abs() <= max_range_jump {
                    code |= 1 << j;
                }
            }
            if !fits[code] {
                return kept;
            }
            let w = &operators[code];
            let centre = pts[i];
            // each window point's offset from the centre once, for the three rows (each row still
            // sums over the window in its order)
            let mut rows = [[0.0; 3]; 3];
            for j in 0..9 {
                if let (Some(k), true) = (window[j], code >> j & 1 == 1) {
                    let q = sub(pts[k], centre);
                    for (out, weights) in rows.iter_mut().zip(w) {
                        for (o, v) in out.iter_mut().zip(q) {
                            *o += weights[j] * v;
                        }
                    }
                }
            }
            let [d_a, d_b, mean] = rows;
            let n = cross(d_a, d_b);
            let len = dot(n, n).sqrt();
            if !(len > 0.0) {
                return kept;
            }
            let mut n = [n[0] / len, n[1] / len, n[2] / len];
            if dot(n, centre) > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            (n, dot(n, mean))
        })
        .collect();
    Ok(planes.into_iter().unzip())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The operator of a full window for a planar patch: `∂P/∂α` and `∂P/∂β` are the central
    /// differences, the mean the window's mean (exact on a plane).
    fn full_window_operators() -> (Vec<Operator>, Vec<bool>) {
        let mut ops = vec![[[0.0; 9]; 3]; PATTERNS];
        let mut fits = vec![false; PATTERNS];
        let step = |j: usize| ((j / 3) as f64 - 1.0, (j % 3) as f64 - 1.0);
        ops[PATTERNS - 1] =
            [std::array::from_fn(|j| step(j).0 / 6.0), std::array::from_fn(|j| step(j).1 / 6.0), [1.0 / 9.0; 9]];
        fits[PATTERNS - 1] = true;
        (ops, fits)
    }

    #[test]
    fn a_plane_seen_from_the_origin_gets_its_own_normal_and_offset() {
        // a wall x = 2 on a 5×5 grid: rows along z, columns along y
        let (n_r, n_c) = (5usize, 5usize);
        let mut pts = Vec::new();
        let (mut rows, mut cols) = (Vec::new(), Vec::new());
        for r in 0..n_r {
            for c in 0..n_c {
                pts.push([2.0, 0.1 * c as f64, 0.1 * r as f64]);
                rows.push(r as i32);
                cols.push(c as i32);
            }
        }
        let grid = ScanGrid::new(&pts, &rows, &cols, n_r, n_c, false).unwrap();
        let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
        let offsets = vec![7.0; pts.len()];
        let (ops, fits) = full_window_operators();
        let (n, off) = quadric_planes(&grid, &normals, &offsets, &ops, &fits, 0.05).unwrap();
        for i in 0..pts.len() {
            let (r, c) = (rows[i], cols[i]);
            let inner = r > 0 && c > 0 && r < 4 && c < 4;
            if inner {
                // facing the scanner: −x; the patch's mean is the centre (a plane): offset 0
                assert!((n[i][0] + 1.0).abs() < 1e-12 && n[i][1].abs() < 1e-12 && n[i][2].abs() < 1e-12, "{i}");
                assert!(off[i].abs() < 1e-12);
            } else {
                // the border's windows are not full: the pattern fixes nothing here, the plane is kept
                assert_eq!((n[i], off[i]), (normals[i], offsets[i]));
            }
        }
    }

    #[test]
    fn a_depth_edge_or_a_point_without_a_plane_keeps_the_old_plane() {
        let (n_r, n_c) = (3usize, 3usize);
        let mut pts = Vec::new();
        let (mut rows, mut cols) = (Vec::new(), Vec::new());
        for r in 0..n_r {
            for c in 0..n_c {
                // one corner 0.5 m behind: a depth edge on one side only
                let x = if (r, c) == (0, 0) { 2.5 } else { 2.0 };
                pts.push([x, 0.1 * c as f64, 0.1 * r as f64]);
                rows.push(r as i32);
                cols.push(c as i32);
            }
        }
        let grid = ScanGrid::new(&pts, &rows, &cols, n_r, n_c, false).unwrap();
        let mut normals = vec![[0.0, 0.0, 1.0]; pts.len()];
        let offsets = vec![7.0; pts.len()];
        let (ops, fits) = full_window_operators();
        let (n, off) = quadric_planes(&grid, &normals, &offsets, &ops, &fits, 0.05).unwrap();
        assert_eq!((n[4], off[4]), (normals[4], offsets[4]), "pattern 0b111111110 has no operator here");
        normals[4] = [0.0; 3];
        let (n, _) = quadric_planes(&grid, &normals, &offsets, &ops, &fits, 0.05).unwrap();
        assert_eq!(n[4], [0.0; 3]);
        let bad = quadric_planes(&grid, &normals[..3], &offsets, &ops, &fits, 0.05);
        assert!(bad.is_err());
        assert!(quadric_planes(&grid, &normals, &offsets, &ops[..3], &fits, 0.05).is_err());
        assert!(quadric_planes(&grid, &normals, &offsets, &ops, &fits, f64::NAN).is_err());
    }
}
