//! A static 3-D KD-tree over float64 points: exact k-nearest-neighbour queries with a distance bound.
//!
//! Layout: the points are copied as given and reordered so that every leaf is a contiguous bucket
//! of at most [`LEAF_SIZE`] points. Nodes are stored in pre-order; the shape of the tree depends on
//! the number of points only (every split is at the median by count), so each subtree owns a known,
//! contiguous range of the node array and the two halves are built in parallel without locks.
//!
//! **Exact.** Distances are computed from the coordinates as given, `Σ (q − p)²` in that order,
//! so a query's answer is exactly the brute-force minimum over all points of (squared distance,
//! original index) in float64, whatever the coordinates: site coordinates (1e6 m), one far
//! outlier (1e15 m), exact ties on a grid. (An earlier version stored the points shifted to their
//! centroid: one outlier moved that centre far from every other point and the shift rounded them
//! all.) The pruning bound `(q_d − split)²` never exceeds the squared distance of a point beyond
//! the split in float arithmetic (subtraction, squaring and adding non-negative terms are
//! monotone), so no point that wins, or ties, is ever pruned. Coordinates are limited to
//! ±[`MAX_COORDINATE`] so that squared distances stay finite.
//!
//! Many points sharing a coordinate (a scan line, a floor at one height) are no problem: splits are
//! by position in the sorted order, never by value, so the tree stays balanced whatever the ties.
//!
//! **Ties.** Equal distances are broken by the smaller original index, so a query's answer does
//! not depend on the tree's shape or on the number of threads.
//!
//! [`KdTree::center`] (the centroid) is kept for the registration target, whose ICP works in
//! coordinates relative to it; the tree itself does not use it.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{sub, V3};
use crate::memory;

/// Maximum number of points in a leaf bucket.
pub const LEAF_SIZE: usize = 12;
/// Queries per parallel task: fixed, so that nothing depends on the number of threads.
pub const QUERY_CHUNK: usize = 4096;
/// Below this many points a subtree is built on the current thread.
const PAR_BUILD: usize = 1 << 15;
/// Marks a leaf in [`Node::dim`].
const LEAF: u8 = 3;
/// Largest coordinate magnitude accepted (m): 3·(2·1e150)² < f64::MAX, so every squared distance
/// between accepted points is finite.
pub const MAX_COORDINATE: f64 = 1e150;

#[derive(Clone, Copy, Debug, Default)]
struct Node {
    /// Split coordinate (inner node); unused in a leaf.
    split: f64,
    /// Inner: index of the right child (the left child is the next node). Leaf: first point.
    a: u32,
    /// Leaf: one past the last point.
    b: u32,
    /// Split axis 0..2, or [`LEAF`].
    dim: u8,
}

/// The KD-tree. Build once with [`KdTree::build`], query from many threads.
pub struct KdTree {
    /// Points as given, in leaf order.
    pts: Vec<V3>,
    /// Original index of each point in `pts`.
    idx: Vec<u32>,
    nodes: Vec<Node>,
    center: V3,
}

/// Number of nodes of a tree over `n` points.
fn node_count(n: usize) -> usize {
    if n <= LEAF_SIZE {
        1
    } else {
        1 + node_count(n / 2) + node_count(n - n / 2)
    }
}

impl KdTree {
    /// Build the tree. Errors on an empty set, on non-finite coordinates or beyond
    /// ±[`MAX_COORDINATE`], beyond 2³² − 1 points, and when the copy would not fit in memory.
    pub fn build(points: &[V3]) -> Result<KdTree, CoreError> {
        check_points(points)?;
        let center = centroid(points);
        let n_nodes = node_count(points.len());
        // The items, then the points and indices they are split into, and the nodes.
        memory::check(
            2 * memory::bytes_of::<(V3, u32)>(points.len()) + memory::bytes_of::<Node>(n_nodes),
            "the KD-tree",
        )?;
        let mut items: Vec<(V3, u32)> = points.par_iter().enumerate().map(|(i, p)| (*p, i as u32)).collect();
        let mut nodes = vec![Node::default(); n_nodes];
        build_rec(&mut items, 0, &mut nodes, 0);
        let (pts, idx) = items.into_iter().unzip();
        Ok(KdTree { pts, idx, nodes, center })
    }

    pub fn len(&self) -> usize {
        self.pts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The points' centroid: the origin of the registration target's centred coordinates (the
    /// tree stores and compares the points as given).
    pub fn center(&self) -> V3 {
        self.center
    }

    /// Memory held (bytes).
    pub fn nbytes(&self) -> usize {
        self.pts.len() * (24 + 4) + self.nodes.len() * std::mem::size_of::<Node>()
    }

    /// Nearest neighbour of `q` (caller's frame) within squared distance `max_d2` (inclusive).
    /// Returns `(squared distance, original index)`.
    #[inline]
    pub fn nearest(&self, q: V3, max_d2: f64) -> Option<(f64, u32)> {
        self.nearest_slot(q, max_d2).map(|(d2, s)| (d2, self.idx[s as usize]))
    }

    /// Squared distance from the point of slot `s` to `q`: `Σ (q − p)²`, the order a brute force
    /// over `(q − p)²` sums in.
    #[inline(always)]
    fn slot_d2(&self, s: usize, q: V3) -> f64 {
        let p = self.pts[s];
        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// Stored point of internal slot `s` (as given).
    #[inline(always)]
    pub fn slot_point(&self, s: usize) -> V3 {
        self.pts[s]
    }

    /// Stored point of internal slot `s`, relative to [`center`](Self::center).
    #[inline(always)]
    pub fn slot_point_centered(&self, s: usize) -> V3 {
        sub(self.pts[s], self.center)
    }

    /// Original index of the point in internal slot `s`.
    #[inline(always)]
    pub fn original_index(&self, s: usize) -> u32 {
        self.idx[s]
    }

    /// Per-point values given in original order, rearranged into slot order.
    pub fn slot_order<T: Copy + Send + Sync>(&self, values: &[T]) -> Vec<T> {
        self.idx.par_iter().map(|&i| values[i as usize]).collect()
    }

    /// Nearest neighbour as `(squared distance, slot)` of a query given relative to
    /// [`center`](Self::center) (the registration target's coordinates); the squared distance is
    /// measured in those coordinates too.
    #[inline]
    pub fn nearest_slot_centered(&self, q: V3, max_d2: f64) -> Option<(f64, u32)> {
        let c = self.center;
        let (_, s) = self.nearest_slot([q[0] + c[0], q[1] + c[1], q[2] + c[2]], max_d2)?;
        let d = sub(q, self.slot_point_centered(s as usize));
        Some((d[0] * d[0] + d[1] * d[1] + d[2] * d[2], s))
    }

    /// Nearest neighbour as `(squared distance, slot)` (caller's frame). Ties are broken by the
    /// smaller original index.
    #[inline]
    pub fn nearest_slot(&self, q: V3, max_d2: f64) -> Option<(f64, u32)> {
        if !(q[0].is_finite() && q[1].is_finite() && q[2].is_finite()) {
            return None;
        }
        let mut best = (max_d2, u32::MAX);
        let mut best_slot = u32::MAX;
        let mut stack: [(u32, f64); 64] = [(0, 0.0); 64];
        let mut sp = 1usize;
        stack[0] = (0, 0.0);
        while sp > 0 {
            sp -= 1;
            let (mut ni, lb) = stack[sp];
            if lb > best.0 {
                continue;
            }
            loop {
                let node = self.nodes[ni as usize];
                if node.dim == LEAF {
                    for s in node.a as usize..node.b as usize {
                        let d2 = self.slot_d2(s, q);
                        if d2 < best.0 || (d2 == best.0 && self.idx[s] < best.1) {
                            best = (d2, self.idx[s]);
                            best_slot = s as u32;
                        }
                    }
                    break;
                }
                let diff = q[node.dim as usize] - node.split;
                let (near, far) = if diff < 0.0 { (ni + 1, node.a) } else { (node.a, ni + 1) };
                let far_d2 = diff * diff;
                if far_d2 <= best.0 && sp < stack.len() {
                    stack[sp] = (far, far_d2);
                    sp += 1;
                }
                ni = near;
            }
        }
        if best_slot == u32::MAX {
            None
        } else {
            Some((best.0, best_slot))
        }
    }

    /// The `k` nearest neighbours of `q` (caller's frame) within squared distance `max_d2`
    /// (inclusive), nearest first, written to `out` as `(squared distance, original index)`.
    pub fn knn(&self, q: V3, k: usize, max_d2: f64, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 || !(q[0].is_finite() && q[1].is_finite() && q[2].is_finite()) {
            return;
        }
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        stack.push((0, 0.0));
        let worst = |out: &Vec<(f64, u32)>| if out.len() == k { out[k - 1] } else { (max_d2, u32::MAX) };
        while let Some((mut ni, lb)) = stack.pop() {
            if lb > worst(out).0 {
                continue;
            }
            loop {
                let node = self.nodes[ni as usize];
                if node.dim == LEAF {
                    for s in node.a as usize..node.b as usize {
                        let cand = (self.slot_d2(s, q), self.idx[s]);
                        let w = worst(out);
                        if cand.0 < w.0 || (cand.0 == w.0 && cand.1 < w.1) {
                            // insertion into the sorted list, (d², index) lexicographic
                            let pos = out.partition_point(|e| e.0 < cand.0 || (e.0 == cand.0 && e.1 < cand.1));
                            if out.len() == k {
                                out.pop();
                            }
                            out.insert(pos, cand);
                        }
                    }
                    break;
                }
                let diff = q[node.dim as usize] - node.split;
                let (near, far) = if diff < 0.0 { (ni + 1, node.a) } else { (node.a, ni + 1) };
                let far_d2 = diff * diff;
                if far_d2 <= worst(out).0 {
                    stack.push((far, far_d2));
                }
                ni = near;
            }
        }
    }

    /// Check the arguments of a batch query of `n_queries` points: `1 ≤ k ≤ len()`, `max_distance ≥ 0`
    /// (not NaN), the `(n_queries, k)` result within memory.
    pub fn check_query(&self, n_queries: usize, k: usize, max_distance: f64) -> Result<(), CoreError> {
        if k == 0 {
            return Err(CoreError::invalid("k", "must be >= 1"));
        }
        if k > self.len() {
            return Err(CoreError::invalid(
                "k",
                format!("must be <= the number of points in the tree ({}), got {k}", self.len()),
            ));
        }
        if max_distance.is_nan() || max_distance < 0.0 {
            return Err(CoreError::invalid("max_distance", "must be >= 0"));
        }
        // distances (f64) and indices (i64)
        memory::check(16 * n_queries as u128 * k as u128, &format!("a KD-tree query of {n_queries} points, k={k}"))
    }

    /// Batch query into row-major `(n, k)` buffers (see [`query_many`](Self::query_many)), parallel
    /// in fixed chunks. Arguments as [`check_query`](Self::check_query) accepts; query rows with a
    /// coordinate beyond ±[`MAX_COORDINATE`] are refused, rows with NaN have no neighbours.
    pub fn query_into(
        &self, queries: &[V3], k: usize, max_distance: f64, dist: &mut [f64], index: &mut [i64],
    ) -> Result<(), CoreError> {
        self.check_query(0, k, max_distance)?;
        if dist.len() != queries.len() * k || index.len() != queries.len() * k {
            return Err(CoreError::invalid("k", "result buffers do not hold (n, k) values"));
        }
        if let Some(i) = queries.iter().position(|q| q.iter().any(|c| c.abs() > MAX_COORDINATE && c.is_finite())) {
            return Err(CoreError::invalid(
                "points",
                format!("point {i} has a coordinate beyond ±{MAX_COORDINATE:e} m (squared distances would overflow)"),
            ));
        }
        let max_d2 = max_distance * max_distance;
        dist.fill(f64::INFINITY);
        index.fill(-1);
        dist.par_chunks_mut(QUERY_CHUNK * k)
            .zip(index.par_chunks_mut(QUERY_CHUNK * k))
            .zip(queries.par_chunks(QUERY_CHUNK))
            .for_each(|((d, ix), qs)| {
                let mut buf = Vec::with_capacity(k);
                for (j, q) in qs.iter().enumerate() {
                    if k == 1 {
                        if let Some((d2, i)) = self.nearest(*q, max_d2) {
                            d[j] = d2.sqrt();
                            ix[j] = i as i64;
                        }
                    } else {
                        self.knn(*q, k, max_d2, &mut buf);
                        for (m, (d2, i)) in buf.iter().enumerate() {
                            d[j * k + m] = d2.sqrt();
                            ix[j * k + m] = *i as i64;
                        }
                    }
                }
            });
        Ok(())
    }

    /// Batch query, parallel in fixed chunks: `(distances, indices)` row-major `(n, k)`, Euclidean
    /// distances, `inf` / `-1` where fewer than `k` points lie within `max_distance`. Equal
    /// distances: the smaller index first. `1 ≤ k ≤ len()`; a result that would not fit in memory
    /// is [`CoreError::OutOfMemory`].
    pub fn query_many(&self, queries: &[V3], k: usize, max_distance: f64) -> Result<(Vec<f64>, Vec<i64>), CoreError> {
        self.check_query(queries.len(), k, max_distance)?;
        let n = queries.len() * k;
        let what = "KD-tree query results";
        let mut dist = memory::filled(n, f64::INFINITY, what)?;
        let mut index = memory::filled(n, -1i64, what)?;
        self.query_into(queries, k, max_distance, &mut dist, &mut index)?;
        Ok((dist, index))
    }

    /// Every stored point lies inside the box its ancestors' splits define.
    #[cfg(test)]
    fn check_invariants(&self) {
        fn rec(t: &KdTree, ni: usize, lo: [f64; 3], hi: [f64; 3]) {
            let node = t.nodes[ni];
            if node.dim == LEAF {
                for s in node.a as usize..node.b as usize {
                    for d in 0..3 {
                        assert!(t.pts[s][d] >= lo[d] && t.pts[s][d] <= hi[d]);
                    }
                }
                return;
            }
            let d = node.dim as usize;
            let mut h = hi;
            h[d] = node.split;
            rec(t, ni + 1, lo, h);
            let mut l = lo;
            l[d] = node.split;
            rec(t, node.a as usize, l, hi);
        }
        rec(self, 0, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3]);
    }
}

/// What [`KdTree::build`] accepts: at least one and fewer than 2³² − 1 points, all finite and
/// within ±[`MAX_COORDINATE`].
pub fn check_points(points: &[V3]) -> Result<(), CoreError> {
    if points.is_empty() {
        return Err(CoreError::invalid("points", "is empty (0 points)"));
    }
    if points.len() >= u32::MAX as usize {
        return Err(CoreError::invalid("points", "more than 2^32 - 1 points"));
    }
    if let Some(i) = points.iter().position(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite())) {
        return Err(CoreError::invalid("points", format!("point {i} is not finite (NaN or inf)")));
    }
    if let Some(i) = points.iter().position(|p| p.iter().any(|c| c.abs() > MAX_COORDINATE)) {
        return Err(CoreError::invalid(
            "points",
            format!("point {i} has a coordinate beyond ±{MAX_COORDINATE:e} m (squared distances would overflow)"),
        ));
    }
    Ok(())
}

pub fn centroid(points: &[V3]) -> V3 {
    // Two-pass mean: a first point as pivot keeps the sum small for site coordinates.
    let p0 = points[0];
    let s = points
        .par_chunks(QUERY_CHUNK)
        .map(|c| c.iter().fold([0.0; 3], |a, p| [a[0] + (p[0] - p0[0]), a[1] + (p[1] - p0[1]), a[2] + (p[2] - p0[2])]))
        .collect::<Vec<_>>()
        .into_iter()
        .fold([0.0; 3], |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2]]);
    let n = points.len() as f64;
    [p0[0] + s[0] / n, p0[1] + s[1] / n, p0[2] + s[2] / n]
}

/// Build the subtree over `items` (first point at global slot `start`) into `nodes`, its pre-order
/// range of the node array, whose first node has global index `base`.
fn build_rec(items: &mut [(V3, u32)], start: usize, nodes: &mut [Node], base: usize) {
    let n = items.len();
    if n <= LEAF_SIZE {
        nodes[0] = Node { split: 0.0, a: start as u32, b: (start + n) as u32, dim: LEAF };
        return;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    // The extent from an even sample of ~4096 items picks the same longest side as all of them
    // but for near-ties, and costs a fraction of a pass over a large node.
    for (p, _) in items.iter().step_by((n / 4096).max(1)) {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let dim = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let m = n / 2;
    items.select_nth_unstable_by(m, |a, b| a.0[dim].total_cmp(&b.0[dim]));
    let split = items[m].0[dim];
    let n_left = node_count(m);
    nodes[0] = Node { split, a: (base + 1 + n_left) as u32, b: 0, dim: dim as u8 };
    let (left_nodes, right_nodes) = nodes[1..].split_at_mut(n_left);
    let (left, right) = items.split_at_mut(m);
    if n >= PAR_BUILD {
        rayon::join(
            || build_rec(left, start, left_nodes, base + 1),
            || build_rec(right, start + m, right_nodes, base + 1 + n_left),
        );
    } else {
        build_rec(left, start, left_nodes, base + 1);
        build_rec(right, start + m, right_nodes, base + 1 + n_left);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scanner::rng;

    fn brute(points: &[V3], q: V3, k: usize, max_d2: f64) -> Vec<(f64, u32)> {
        let mut all: Vec<(f64, u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = sub(*p, q);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2], i as u32)
            })
            .filter(|e| e.0 <= max_d2)
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(k);
        all
    }

    fn cloud(n: usize, seed: u64) -> Vec<V3> {
        let c = rng::Counter::new(seed, 0);
        (0..n as u64).map(|i| [c.uniform(i, 0), c.uniform(i, 1), c.uniform(i, 2)]).collect()
    }

    fn same(a: &[(f64, u32)], b: &[(f64, u32)]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.1 == y.1 && (x.0 - y.0).abs() <= 1e-14)
    }

    #[test]
    fn matches_brute_force() {
        let pts = cloud(5000, 1);
        let t = KdTree::build(&pts).unwrap();
        t.check_invariants();
        let mut out = Vec::new();
        for (j, q) in cloud(300, 2).into_iter().enumerate() {
            for &(k, r) in &[(1usize, f64::INFINITY), (7, f64::INFINITY), (5, 0.05), (40, 0.2)] {
                t.knn(q, k, r * r, &mut out);
                assert!(same(&out, &brute(&pts, q, k, r * r)), "query {j} k={k}");
            }
            let nn = t.nearest(q, f64::INFINITY).unwrap();
            assert!(same(&[nn], &brute(&pts, q, 1, f64::INFINITY)));
        }
    }

    #[test]
    fn many_equal_coordinates() {
        // A grid with only 3 distinct x and 4 distinct y values; duplicates of whole points too.
        let mut pts = Vec::new();
        for i in 0..3000u64 {
            pts.push([(i % 3) as f64, (i % 4) as f64 * 0.5, 0.0]);
        }
        let t = KdTree::build(&pts).unwrap();
        t.check_invariants();
        let mut out = Vec::new();
        for q in [[0.1, 0.4, 0.0], [1.0, 0.5, 0.0], [2.6, 1.6, 1.0]] {
            t.knn(q, 20, f64::INFINITY, &mut out);
            assert!(same(&out, &brute(&pts, q, 20, f64::INFINITY)));
        }
        let all_same = vec![[5.0, 5.0, 5.0]; 1000];
        let t = KdTree::build(&all_same).unwrap();
        assert_eq!(t.nearest([5.0, 5.0, 6.0], 2.0), Some((1.0, 0)));
    }

    #[test]
    fn site_coordinates_keep_precision() {
        let pts = cloud(2000, 3);
        let off = [4.5e6, 5.3e6, 300.0];
        let shifted: Vec<V3> = pts.iter().map(|p| [p[0] + off[0], p[1] + off[1], p[2] + off[2]]).collect();
        let a = KdTree::build(&pts).unwrap();
        let b = KdTree::build(&shifted).unwrap();
        for q in cloud(100, 4) {
            let qs = [q[0] + off[0], q[1] + off[1], q[2] + off[2]];
            let (da, ia) = a.nearest(q, f64::INFINITY).unwrap();
            let (db, ib) = b.nearest(qs, f64::INFINITY).unwrap();
            assert_eq!(ia, ib);
            assert!((da.sqrt() - db.sqrt()).abs() < 1e-9);
        }
    }

    #[test]
    fn max_distance_and_bad_input() {
        let pts = cloud(100, 5);
        let t = KdTree::build(&pts).unwrap();
        let (d, i) = t.query_many(&[[10.0, 10.0, 10.0], [f64::NAN, 0.0, 0.0]], 2, 1.0).unwrap();
        assert!(d.iter().all(|x| x.is_infinite()) && i.iter().all(|&x| x == -1));
        assert!(KdTree::build(&[]).is_err());
        assert!(KdTree::build(&[[0.0, f64::NAN, 0.0]]).is_err());
        assert!(t.query_many(&[[0.0; 3]], 0, 1.0).is_err());
        assert!(t.query_many(&[[0.0; 3]], 1, -1.0).is_err());
        assert!(t.query_many(&[[0.0; 3]], 1, f64::NAN).is_err());
        // Every point, but not more neighbours than points exist.
        let (d, i) = t.query_many(&[[0.5; 3]], 100, f64::INFINITY).unwrap();
        assert_eq!(i.iter().filter(|&&x| x >= 0).count(), 100);
        assert!(d[99].is_finite());
        match t.query_many(&[[0.5; 3]], 101, f64::INFINITY) {
            Err(CoreError::InvalidInput { arg: "k", msg }) => assert!(msg.contains("100"), "{msg}"),
            other => panic!("{other:?}"),
        }
        // k = 2^63 (the binding's usize) is refused before any allocation.
        assert!(matches!(t.query_many(&[[0.5; 3]], 1 << 63, 1.0), Err(CoreError::InvalidInput { arg: "k", .. })));
        // A result that cannot fit is refused, not attempted.
        assert!(matches!(t.check_query(1 << 60, 100, 1.0), Err(CoreError::OutOfMemory { .. })));
        // Coordinates beyond MAX_COORDINATE: squared distances would overflow.
        assert!(KdTree::build(&[[0.0, 2e150, 0.0]]).is_err());
        assert!(t.query_many(&[[0.0, -2e150, 0.0]], 1, f64::INFINITY).is_err());
    }

    #[test]
    fn one_far_outlier_changes_nothing() {
        // The centroid of these points is ~1e12 m from all but one: answers must not depend on it.
        let mut pts = cloud(1000, 6);
        pts.push([1e15, -1e15, 1e15]);
        let t = KdTree::build(&pts).unwrap();
        t.check_invariants();
        let mut out = Vec::new();
        for q in cloud(200, 7).into_iter().chain([[1e15, -1e15, 1e15 + 1.0]]) {
            for k in [1, 4] {
                t.knn(q, k, f64::INFINITY, &mut out);
                let b = brute(&pts, q, k, f64::INFINITY);
                assert_eq!(out, b, "{q:?}");
            }
        }
    }

    #[test]
    fn exact_ties_go_to_the_lowest_index() {
        // An integer grid, shuffled, with duplicates: many queries are equidistant from several
        // points, exactly (small integers and halves are exact in float64).
        let c = rng::Counter::new(8, 0);
        let pts: Vec<V3> = (0..3000u64)
            .map(|i| {
                [(c.uniform(i, 0) * 9.0).floor(), (c.uniform(i, 1) * 9.0).floor(), (c.uniform(i, 2) * 3.0).floor()]
            })
            .collect();
        let t = KdTree::build(&pts).unwrap();
        let mut out = Vec::new();
        for i in 0..400u64 {
            let q = [(c.uniform(i, 3) * 18.0).floor() / 2.0, (c.uniform(i, 4) * 18.0).floor() / 2.0, 0.5];
            for k in [1, 3, 30] {
                t.knn(q, k, f64::INFINITY, &mut out);
                assert_eq!(out, brute(&pts, q, k, f64::INFINITY));
            }
            let nn = t.nearest(q, f64::INFINITY).unwrap();
            assert_eq!(nn, brute(&pts, q, 1, f64::INFINITY)[0]);
        }
    }
}
