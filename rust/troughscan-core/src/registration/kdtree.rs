//! A static 3-D KD-tree over float64 points: exact k-nearest-neighbour queries with a distance bound.
//!
//! Layout: the points are copied, shifted to their centroid (site coordinates of 1e6 m keep full
//! precision in the distance arithmetic) and reordered so that every leaf is a contiguous bucket of
//! at most [`LEAF_SIZE`] points. Nodes are stored in pre-order; the shape of the tree depends on
//! the number of points only (every split is at the median by count), so each subtree owns a known,
//! contiguous range of the node array and the two halves are built in parallel without locks.
//!
//! Many points sharing a coordinate (a scan line, a floor at one height) are no problem: splits are
//! by position in the sorted order, never by value, so the tree stays balanced whatever the ties.
//!
//! Results are deterministic: equal distances are broken by the smaller original index, so a
//! query's answer does not depend on the tree's shape or on the number of threads.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{sub, V3};

/// Maximum number of points in a leaf bucket.
pub const LEAF_SIZE: usize = 12;
/// Queries per parallel task: fixed, so that nothing depends on the number of threads.
pub const QUERY_CHUNK: usize = 4096;
/// Below this many points a subtree is built on the current thread.
const PAR_BUILD: usize = 1 << 15;
/// Marks a leaf in [`Node::dim`].
const LEAF: u8 = 3;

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
    /// Points shifted by `-center`, in leaf order.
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
    /// Build the tree. Errors on an empty set, on non-finite coordinates and beyond 2³² − 1 points.
    pub fn build(points: &[V3]) -> Result<KdTree, CoreError> {
        check_points(points)?;
        let center = centroid(points);
        let mut items: Vec<(V3, u32)> =
            points.par_iter().enumerate().map(|(i, p)| (sub(*p, center), i as u32)).collect();
        let mut nodes = vec![Node::default(); node_count(points.len())];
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

    /// The shift applied to the stored points (their centroid).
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
        let q = sub(q, self.center);
        self.nearest_centered(q, max_d2)
    }

    /// [`nearest`](Self::nearest) for a query already shifted by `-center()`.
    #[inline]
    pub fn nearest_centered(&self, q: V3, max_d2: f64) -> Option<(f64, u32)> {
        self.nearest_slot_centered(q, max_d2).map(|(d2, s)| (d2, self.idx[s as usize]))
    }

    /// Squared distance from the point of slot `s` to `q` (both shifted by `-center()`).
    #[inline(always)]
    fn slot_d2(&self, s: usize, q: V3) -> f64 {
        let p = self.pts[s];
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// Stored point of internal slot `s`, shifted by `-center()`.
    #[inline(always)]
    pub fn slot_point_centered(&self, s: usize) -> V3 {
        self.pts[s]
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

    /// Nearest neighbour as `(squared distance, slot)`, query shifted by `-center()`. Ties are
    /// broken by the smaller original index.
    #[inline]
    pub fn nearest_slot_centered(&self, q: V3, max_d2: f64) -> Option<(f64, u32)> {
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
        let q = sub(q, self.center);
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

    /// Batch query, parallel in fixed chunks: `(distances, indices)` row-major `(n, k)`, Euclidean
    /// distances, `inf` / `-1` where fewer than `k` points lie within `max_distance`.
    pub fn query_many(&self, queries: &[V3], k: usize, max_distance: f64) -> Result<(Vec<f64>, Vec<i64>), CoreError> {
        if k == 0 {
            return Err(CoreError::invalid("k", "must be >= 1"));
        }
        if max_distance.is_nan() || max_distance < 0.0 {
            return Err(CoreError::invalid("max_distance", "must be >= 0"));
        }
        let max_d2 = max_distance * max_distance;
        let n = queries.len();
        let mut dist = vec![f64::INFINITY; n * k];
        let mut index = vec![-1i64; n * k];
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

/// What [`KdTree::build`] accepts: at least one and fewer than 2³² − 1 points, all finite.
pub fn check_points(points: &[V3]) -> Result<(), CoreError> {
    if points.is_empty() {
        return Err(CoreError::invalid("points", "is empty (0 points)"));
    }
    if points.len() >= u32::MAX as usize {
        return Err(CoreError::invalid("points", "more than 2^32 - 1 points"));
    }
    if let Some(i) = points.iter().position(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite())) {
        return Err(CoreError::invalid("points", format!("point {i} is not finite")));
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
        // More neighbours asked than points exist: the rest is padded.
        let (d, i) = t.query_many(&[[0.5; 3]], 150, f64::INFINITY).unwrap();
        assert_eq!(i.iter().filter(|&&x| x >= 0).count(), 100);
        assert!(d[99].is_finite() && d[100].is_infinite());
    }
}
