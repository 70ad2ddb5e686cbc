//! A bounding-volume hierarchy over a [`Mesh`]: binned-SAH build, nearest-hit ray queries.
//!
//! Nodes are stored flat, depth-first: an inner node's left child follows it, `right` names the
//! other. Leaves reference a run of `order`, the permutation of triangle indices.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::ray::ray_triangle;
use crate::geom::V3;
use crate::mesh::Mesh;

const LEAF_SIZE: usize = 4;
const BINS: usize = 16;

#[derive(Clone, Copy, Debug)]
pub struct Node {
    pub bmin: V3,
    pub bmax: V3,
    /// Leaf: first index into `order`. Inner: index of the right child.
    pub first_or_right: u32,
    /// Number of triangles of a leaf; 0 for an inner node.
    pub count: u32,
}

/// The mesh and its hierarchy.
#[derive(Clone, Debug)]
pub struct Bvh {
    pub mesh: Mesh,
    pub nodes: Vec<Node>,
    pub order: Vec<u32>,
}

/// One ray's nearest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub triangle: u32,
}

#[derive(Clone, Copy)]
struct Aabb {
    min: V3,
    max: V3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb { min: [f64::INFINITY; 3], max: [f64::NEG_INFINITY; 3] };
    #[inline]
    fn grow(&mut self, p: V3) {
        for (k, &v) in p.iter().enumerate() {
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
        }
    }
    #[inline]
    fn merge(&mut self, o: &Aabb) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
        }
    }
    #[inline]
    fn area(&self) -> f64 {
        let d = [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]];
        if d[0] < 0.0 {
            return 0.0;
        }
        2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])
    }
}

impl Bvh {
    /// Build the hierarchy (binned surface-area heuristic).
    pub fn build(mesh: Mesh) -> Result<Self, CoreError> {
        let n = mesh.triangles.len();
        if n >= u32::MAX as usize / 2 {
            return Err(CoreError::invalid("triangles", "too many triangles (≥ 2^31)"));
        }
        let boxes: Vec<Aabb> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut b = Aabb::EMPTY;
                for p in mesh.corners(i) {
                    b.grow(p);
                }
                b
            })
            .collect();
        let centroids: Vec<V3> = boxes
            .iter()
            .map(|b| [0.5 * (b.min[0] + b.max[0]), 0.5 * (b.min[1] + b.max[1]), 0.5 * (b.min[2] + b.max[2])])
            .collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes: Vec<Node> = Vec::with_capacity(2 * n / LEAF_SIZE + 1);
        build_tree(&boxes, &centroids, &mut order, 0, &mut nodes);
        Ok(Bvh { mesh, nodes, order })
    }

    pub fn nbytes(&self) -> usize {
        self.mesh.nbytes() + self.nodes.len() * std::mem::size_of::<Node>() + self.order.len() * 4
    }

    /// Nearest hit of `o + t d` with `t_min < t < t_max`. Ties in `t` go to the lower triangle
    /// index, so the answer does not depend on traversal order.
    pub fn cast(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<Hit> {
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best: Option<Hit> = None;
        let mut t_far = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let mut idx = 0u32;
        loop {
            let node = &self.nodes[idx as usize];
            if node.count > 0 {
                let first = node.first_or_right as usize;
                for &tri in &self.order[first..first + node.count as usize] {
                    let [a, b, c] = self.mesh.corners(tri as usize);
                    // `<=` bound so that an exact tie can still win on a lower index.
                    if let Some(t) = ray_triangle(o, d, a, b, c, t_min, f64::INFINITY) {
                        if t < t_far || (t == t_far && best.is_some_and(|h| tri < h.triangle)) {
                            t_far = t;
                            best = Some(Hit { t, triangle: tri });
                        }
                    }
                }
            } else {
                let l = idx + 1;
                let r = node.first_or_right;
                let tl = slab(&self.nodes[l as usize], o, inv, t_far);
                let tr = slab(&self.nodes[r as usize], o, inv, t_far);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        if sp < stack.len() {
                            stack[sp] = far;
                            sp += 1;
                        }
                        idx = near;
                        continue;
                    }
                    (Some(_), None) => {
                        idx = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        idx = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            idx = stack[sp];
        }
        best
    }

    /// Cast many rays in parallel. `origins` and `dirs` have equal length.
    pub fn cast_many(&self, origins: &[V3], dirs: &[V3], t_max: f64) -> Vec<Option<Hit>> {
        origins.par_iter().zip(dirs.par_iter()).with_min_len(1024).map(|(&o, &d)| self.cast(o, d, 0.0, t_max)).collect()
    }
}

/// Entry distance of a ray into a node's box, if it enters before `t_far`.
/// The comparison is inclusive so that rays in a box's face plane are not lost.
#[inline(always)]
fn slab(node: &Node, o: V3, inv: V3, t_far: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_far;
    for k in 0..3 {
        if inv[k].is_infinite() {
            // Ray parallel to this slab: inside iff the origin is (inclusive).
            if o[k] < node.bmin[k] || o[k] > node.bmax[k] {
                return None;
            }
            continue;
        }
        let a = (node.bmin[k] - o[k]) * inv[k];
        let b = (node.bmax[k] - o[k]) * inv[k];
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        t0 = t0.max(lo);
        t1 = t1.min(hi);
    }
    if t0 <= t1 * (1.0 + 4.0 * f64::EPSILON) {
        Some(t0)
    } else {
        None
    }
}

/// One node of the binned-SAH build and, recursively, its children. (One function: the
/// binning, the cost sweep and the partition share the node's bounds and bins.)
/// Subtrees of at least this many triangles are built beside their sibling, in parallel.
const PARALLEL_BUILD: usize = 16_384;

/// Append the hierarchy of the triangles `order` (a run of the whole permutation that starts at
/// `base`) to `nodes`, depth-first, as [`build_node`] would: large subtrees are built into their own
/// vectors in parallel and then placed after their parent with their node indices shifted, so the
/// tree and its layout are the same as the serial build's for any number of threads.
fn build_tree(boxes: &[Aabb], cent: &[V3], order: &mut [u32], base: usize, nodes: &mut Vec<Node>) {
    if order.len() < PARALLEL_BUILD {
        build_node(boxes, cent, order, base, nodes);
        return;
    }
    let (bb, mid) = split(boxes, cent, order);
    let me = nodes.len();
    nodes.push(Node { bmin: bb.min, bmax: bb.max, first_or_right: 0, count: 0 });
    let (left, right) = order.split_at_mut(mid);
    let (mut l, mut r) = rayon::join(
        || {
            let mut v = Vec::new();
            build_tree(boxes, cent, left, base, &mut v);
            v
        },
        || {
            let mut v = Vec::new();
            build_tree(boxes, cent, right, base + mid, &mut v);
            v
        },
    );
    let (l_at, r_at) = (me + 1, me + 1 + l.len());
    for (sub, at) in [(&mut l, l_at), (&mut r, r_at)] {
        for nd in sub.iter_mut().filter(|nd| nd.count == 0) {
            nd.first_or_right += at as u32;
        }
    }
    nodes[me].first_or_right = r_at as u32;
    nodes.append(&mut l);
    nodes.append(&mut r);
}

/// The serial build of [`build_tree`]: the node of `order` (starting at `base` in the whole
/// permutation), then its children, depth-first; returns its index in `nodes`.
fn build_node(boxes: &[Aabb], cent: &[V3], order: &mut [u32], base: usize, nodes: &mut Vec<Node>) -> usize {
    let n = order.len();
    let me = nodes.len();
    if n <= LEAF_SIZE {
        let mut bb = Aabb::EMPTY;
        for &i in order.iter() {
            bb.merge(&boxes[i as usize]);
        }
        nodes.push(Node { bmin: bb.min, bmax: bb.max, first_or_right: base as u32, count: n as u32 });
        return me;
    }
    let (bb, mid) = split(boxes, cent, order);
    nodes.push(Node { bmin: bb.min, bmax: bb.max, first_or_right: 0, count: 0 });
    let (left, right) = order.split_at_mut(mid);
    build_node(boxes, cent, left, base, nodes);
    let r = build_node(boxes, cent, right, base + mid, nodes);
    nodes[me].first_or_right = r as u32;
    me
}

/// The box of the triangles `order` (more than [`LEAF_SIZE`]) and where to split them: `order` is
/// partitioned in place so that `order[..mid]` and `order[mid..]` are the two children (binned
/// SAH over the three centroid axes; by count when the centroids coincide or the best split leaves
/// a side empty).
fn split(boxes: &[Aabb], cent: &[V3], order: &mut [u32]) -> (Aabb, usize) {
    let mut bb = Aabb::EMPTY;
    let mut cb = Aabb::EMPTY;
    for &i in order.iter() {
        bb.merge(&boxes[i as usize]);
        cb.grow(cent[i as usize]);
    }
    let n = order.len();
    let mut best_cost = f64::INFINITY;
    let mut best_axis = usize::MAX;
    let mut best_split = 0usize;
    for (axis, (&c_lo, &c_hi)) in cb.min.iter().zip(&cb.max).enumerate() {
        let extent = c_hi - c_lo;
        if extent <= 0.0 {
            continue;
        }
        let mut bins = [Aabb::EMPTY; BINS];
        let mut counts = [0usize; BINS];
        let k = BINS as f64 / extent;
        for &i in order.iter() {
            let b = (((cent[i as usize][axis] - c_lo) * k) as usize).min(BINS - 1);
            counts[b] += 1;
            bins[b].merge(&boxes[i as usize]);
        }
        let mut right_area = [0.0; BINS];
        let mut right_count = [0usize; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in (1..BINS).rev() {
            acc.merge(&bins[b]);
            cnt += counts[b];
            right_area[b] = acc.area();
            right_count[b] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in 0..BINS - 1 {
            acc.merge(&bins[b]);
            cnt += counts[b];
            if cnt == 0 || right_count[b + 1] == 0 {
                continue;
            }
            let cost = acc.area() * cnt as f64 + right_area[b + 1] * right_count[b + 1] as f64;
            if cost < best_cost {
                best_cost = cost;
                best_axis = axis;
                best_split = b + 1;
            }
        }
    }
    if best_axis == usize::MAX {
        // All centroids coincide: split by count.
        return (bb, n / 2);
    }
    let axis = best_axis;
    let k = BINS as f64 / (cb.max[axis] - cb.min[axis]);
    let (mut i, mut j) = (0, n);
    while i < j {
        let b = (((cent[order[i] as usize][axis] - cb.min[axis]) * k) as usize).min(BINS - 1);
        if b < best_split {
            i += 1;
        } else {
            j -= 1;
            order.swap(i, j);
        }
    }
    (bb, if i == 0 || i == n { n / 2 } else { i })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_mesh(n: usize) -> Mesh {
        // A unit square in the z = 0 plane split into 2 n² triangles sharing edges.
        Mesh::grid(n, n, |i, j| [i as f64 / n as f64, j as f64 / n as f64, 0.0]).unwrap()
    }

    #[test]
    fn rays_through_shared_edges_and_vertices_never_slip() {
        let n = 8;
        let bvh = Bvh::build(grid_mesh(n)).unwrap();
        // Rays aimed exactly at vertices, edge midpoints and diagonals, from oblique origins.
        let mut misses = 0;
        // Interior points only: the open outer boundary may legitimately be missed by rounding.
        for j in 1..4 * n {
            for i in 1..4 * n {
                let p = [i as f64 / (4 * n) as f64, j as f64 / (4 * n) as f64, 0.0];
                let o = [0.3, 0.7, 2.0];
                let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
                match bvh.cast(o, d, 0.0, f64::INFINITY) {
                    Some(h) => assert!((h.t - 1.0).abs() < 1e-12),
                    None => misses += 1,
                }
            }
        }
        assert_eq!(misses, 0);
    }

    #[test]
    fn agrees_with_brute_force() {
        let bvh = Bvh::build(grid_mesh(16)).unwrap();
        let rng = crate::scanner::rng::Counter::new(3, 0);
        for k in 0..2000u64 {
            let o = [rng.uniform(k, 0) * 2.0 - 0.5, rng.uniform(k, 1) * 2.0 - 0.5, 1.0 + rng.uniform(k, 2)];
            let d = [rng.normal(k, 2), rng.normal(k, 3), -1.0];
            let got = bvh.cast(o, d, 0.0, f64::INFINITY);
            let mut best: Option<Hit> = None;
            for tri in 0..bvh.mesh.triangles.len() {
                let [a, b, c] = bvh.mesh.corners(tri);
                if let Some(t) = ray_triangle(o, d, a, b, c, 0.0, f64::INFINITY) {
                    if best.is_none_or(|h| t < h.t || (t == h.t && (tri as u32) < h.triangle)) {
                        best = Some(Hit { t, triangle: tri as u32 });
                    }
                }
            }
            assert_eq!(got, best, "ray {k}");
        }
    }

    #[test]
    fn the_parallel_build_is_the_serial_one() {
        // 80 000 triangles: two levels of subtrees built in parallel
        let bvh = Bvh::build(grid_mesh(200)).unwrap();
        let n = bvh.mesh.triangles.len();
        assert!(n >= 4 * PARALLEL_BUILD);
        let boxes: Vec<Aabb> = (0..n)
            .map(|i| {
                let mut b = Aabb::EMPTY;
                for p in bvh.mesh.corners(i) {
                    b.grow(p);
                }
                b
            })
            .collect();
        let cent: Vec<V3> = boxes.iter().map(|b| std::array::from_fn(|k| 0.5 * (b.min[k] + b.max[k]))).collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::new();
        build_node(&boxes, &cent, &mut order, 0, &mut nodes);
        assert_eq!(order, bvh.order);
        assert_eq!(nodes.len(), bvh.nodes.len());
        for (k, (a, b)) in nodes.iter().zip(&bvh.nodes).enumerate() {
            assert_eq!(
                (a.bmin, a.bmax, a.first_or_right, a.count),
                (b.bmin, b.bmax, b.first_or_right, b.count),
                "node {k}"
            );
        }
    }
}
