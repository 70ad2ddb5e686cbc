//! Generic ray casting (arbitrary origins and directions) on the 4-wide hierarchy of [`wide`]:
//! the four children's slab tests of a node in one pass over their f32 boxes (rounded outward, so
//! every box contains its float64 box and pruning stays conservative; the tests themselves in
//! float64), the triangles in BVH leaf order beside the nodes (no index chase per triangle), and
//! the exact float64 watertight triangle test of [`ray_triangle`] with [`Bvh::cast`]'s tie rule
//! (the lower `t`, then the lower triangle index). A batch of incoherent rays is first put in Morton
//! order of their origins and directions so that neighbouring rays of a thread walk the same nodes (the
//! answer of each ray does not depend on the order, so the hits are the same for any order and
//! any number of threads).
//!
//! Rays with a direction component exactly zero take [`Bvh::cast`] (its slab test handles the
//! parallel slabs); all others a slab test without that branch. Units: those of the mesh.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::ray::ray_triangle;
use crate::geom::V3;
use crate::mesh::bvh::{Bvh, Hit};
use crate::mesh::wide::{depth, widen, Wide, W};

/// Deepest hierarchy the fixed traversal stack holds.
const MAX_DEPTH: usize = 64;
/// Entries of the traversal stack: three pushed a level at most.
const STACK: usize = (W - 1) * MAX_DEPTH + 1;
/// Rays cast per parallel task (in Morton order).
const TASK_RAYS: usize = 2048;
/// Rays in an order where fewer than one neighbour in this many jumps far in Morton order are
/// cast as given.
const COHERENT_JUMPS: usize = 16;
/// Below this many rays the Morton sort does not pay.
const SORT_MIN_RAYS: usize = 4096;

/// The hierarchy of a [`Bvh`] prepared for generic ray casting.
#[derive(Clone, Debug)]
pub struct RayIndex {
    nodes: Vec<Wide>,
    /// Each triangle's corners in BVH leaf order, and its index.
    corners: Vec<[V3; 3]>,
    ids: Vec<u32>,
}

impl RayIndex {
    pub fn new(bvh: &Bvh) -> Result<Self, CoreError> {
        let nodes = widen(&bvh.nodes);
        if depth(&nodes, 0) > MAX_DEPTH {
            return Err(CoreError::invalid(
                "mesh",
                format!("bounding-volume hierarchy deeper than {MAX_DEPTH} levels"),
            ));
        }
        let corners = bvh.order.par_iter().map(|&id| bvh.mesh.corners(id as usize)).collect();
        Ok(RayIndex { nodes, corners, ids: bvh.order.clone() })
    }

    pub fn nbytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Wide>()
            + self.corners.len() * std::mem::size_of::<[V3; 3]>()
            + self.ids.len() * 4
    }

    /// Nearest hit of `o + t d` with `0 < t < t_max` (`bvh`: the hierarchy this index was made
    /// from, for rays with a zero direction component); the same answer as [`Bvh::cast`] but for
    /// rays within rounding of a box face.
    pub fn cast(&self, bvh: &Bvh, o: V3, d: V3, t_max: f64) -> Option<Hit> {
        self.cast_with(bvh, o, d, t_max, &mut vec![(0, 0.0); STACK])
    }

    /// [`RayIndex::cast`] with the traversal stack given (reused across the rays of a task).
    #[inline]
    fn cast_with(&self, bvh: &Bvh, o: V3, d: V3, t_max: f64, stack: &mut [(u32, f64)]) -> Option<Hit> {
        if d.contains(&0.0) {
            return bvh.cast(o, d, 0.0, t_max);
        }
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best: Option<Hit> = None;
        let mut t_far = t_max;
        let mut sp = 0usize;
        let mut cur = 0u32;
        loop {
            let node = &self.nodes[cur as usize];
            let entry = slabs(node, o, inv, t_far);
            // Leaves now; inner children pushed farthest first so the nearest is walked next.
            let mut inner = [(0u32, 0.0f64); W];
            let mut n_inner = 0;
            for (k, &e) in entry.iter().enumerate() {
                let Some(t0) = e else { continue };
                if node.count[k] > 0 {
                    let s0 = node.child[k] as usize;
                    let s1 = (s0 + node.count[k] as usize).min(self.corners.len());
                    for s in s0..s1 {
                        let [a, b, c] = self.corners[s];
                        let tri = self.ids[s];
                        // `<=` bound so that an exact tie can still win on a lower index.
                        if let Some(t) = ray_triangle(o, d, a, b, c, 0.0, f64::INFINITY) {
                            if t < t_far || (t == t_far && best.is_some_and(|h| tri < h.triangle)) {
                                t_far = t;
                                best = Some(Hit { t, triangle: tri });
                            }
                        }
                    }
                } else {
                    inner[n_inner] = (node.child[k], t0);
                    n_inner += 1;
                }
            }
            // Sort the inner children by entry distance, descending (at most four).
            for i in 1..n_inner {
                let mut j = i;
                while j > 0 && inner[j].1 > inner[j - 1].1 {
                    inner.swap(j, j - 1);
                    j -= 1;
                }
            }
            for &e in &inner[..n_inner] {
                if sp < stack.len() {
                    stack[sp] = e;
                    sp += 1;
                }
            }
            // Next: the nearest pushed node still entered before the best hit.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let (next, t0) = stack[sp];
                if t0 <= t_far * (1.0 + 4.0 * f64::EPSILON) {
                    cur = next;
                    break;
                }
            }
        }
    }

    /// Cast many rays in parallel (`origins` and `dirs` of equal length), in Morton order of the
    /// rays unless their order is already coherent; the hits in the input order.
    pub fn cast_many(&self, bvh: &Bvh, origins: &[V3], dirs: &[V3], t_max: f64) -> Vec<Option<Hit>> {
        let n = origins.len().min(dirs.len());
        if n < SORT_MIN_RAYS {
            return (0..n)
                .into_par_iter()
                .map_init(|| vec![(0, 0.0); STACK], |stack, i| self.cast_with(bvh, origins[i], dirs[i], t_max, stack))
                .collect();
        }
        let Some(order) = morton_order(&origins[..n], &dirs[..n]) else {
            // Already coherent (a scan line, a bundle): the input order is as good and costs no sort.
            return (0..n)
                .into_par_iter()
                .with_min_len(TASK_RAYS)
                .map_init(|| vec![(0, 0.0); STACK], |stack, i| self.cast_with(bvh, origins[i], dirs[i], t_max, stack))
                .collect();
        };
        let sorted: Vec<Option<Hit>> = order
            .par_iter()
            .with_min_len(TASK_RAYS)
            .map_init(
                || vec![(0, 0.0); STACK],
                |stack, &i| self.cast_with(bvh, origins[i as usize], dirs[i as usize], t_max, stack),
            )
            .collect();
        let mut out = vec![None; n];
        for (&i, h) in order.iter().zip(sorted) {
            out[i as usize] = h;
        }
        out
    }
}

/// Entry distances of the ray (`inv` = 1/d, all finite) into a node's four child boxes, `None`
/// for a box it misses or enters after `t_far` (inclusive, with [`Bvh::cast`]'s tolerance, so a
/// ray in a face plane is kept); an unused child's empty box is always missed.
#[inline(always)]
fn slabs(node: &Wide, o: V3, inv: V3, t_far: f64) -> [Option<f64>; W] {
    let mut t0 = [0.0f64; W];
    let mut t1 = [t_far; W];
    for a in 0..3 {
        let (near, far) = if inv[a] >= 0.0 { (&node.lo[a], &node.hi[a]) } else { (&node.hi[a], &node.lo[a]) };
        for k in 0..W {
            t0[k] = t0[k].max((near[k] as f64 - o[a]) * inv[a]);
            t1[k] = t1[k].min((far[k] as f64 - o[a]) * inv[a]);
        }
    }
    std::array::from_fn(|k| (t0[k] <= t1[k] * (1.0 + 4.0 * f64::EPSILON)).then_some(t0[k]))
}

/// Ray indices in Morton order of (origin, direction): each of the six coordinates quantised to
/// 10 bits over the batch's range (the direction normalised), their bits interleaved; `None` when
/// the rays are already coherent in their given order (fewer than one in [`COHERENT_JUMPS`]
/// neighbours leaves its cell of the key's top 12 bits, 4 levels a coordinate).
fn morton_order(origins: &[V3], dirs: &[V3]) -> Option<Vec<u32>> {
    let (lo, hi) = origins
        .par_iter()
        .fold(
            || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(mut lo, mut hi), p| {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
                (lo, hi)
            },
        )
        .reduce(
            || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(a, b), (c, d)| (std::array::from_fn(|k| a[k].min(c[k])), std::array::from_fn(|k| b[k].max(d[k]))),
        );
    let scale: V3 = std::array::from_fn(|k| if hi[k] > lo[k] { 1023.0 / (hi[k] - lo[k]) } else { 0.0 });
    let quantise = |v: f64| -> u64 { (v.max(0.0) as u64).min(1023) };
    let mut keyed: Vec<(u64, u32)> = origins
        .par_iter()
        .zip(dirs.par_iter())
        .enumerate()
        .map(|(i, (p, d))| {
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let q = [
                quantise((p[0] - lo[0]) * scale[0]),
                quantise((p[1] - lo[1]) * scale[1]),
                quantise((p[2] - lo[2]) * scale[2]),
                quantise((d[0] / len + 1.0) * 511.5),
                quantise((d[1] / len + 1.0) * 511.5),
                quantise((d[2] / len + 1.0) * 511.5),
            ];
            let mut key = 0u64;
            for bit in (0..10).rev() {
                for &c in &q {
                    key = (key << 1) | ((c >> bit) & 1);
                }
            }
            (key, i as u32)
        })
        .collect();
    let jumps = keyed.par_windows(2).filter(|w| (w[0].0 ^ w[1].0) >> 48 != 0).count();
    if jumps * COHERENT_JUMPS < keyed.len() {
        return None;
    }
    keyed.par_sort_unstable();
    Some(keyed.into_iter().map(|(_, i)| i).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::trough_shell;

    fn rays(n: usize, seed: u64) -> (Vec<V3>, Vec<V3>) {
        // Rays from a box around the shell in all directions, a share of them axis-aligned or
        // through vertices and edges of the grid (grazing and exact-tie cases).
        let mut s = seed;
        let mut next = move || {
            s = crate::scanner::rng::mix64(s);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut o = Vec::with_capacity(n);
        let mut d = Vec::with_capacity(n);
        for i in 0..n {
            let p = [-1.0 + 4.0 * next(), -3.5 + 7.0 * next(), -7.0 + 14.0 * next()];
            let mut dir = [next() - 0.5, next() - 0.5, next() - 0.5];
            match i % 10 {
                0 => dir = [1.0, 0.0, 0.0],
                1 => dir[2] = 0.0,
                2 | 3 => {
                    // aimed at a grid vertex of the shell, or at the midpoint of an edge along z
                    let vertex = |a: usize, b: usize| {
                        let y = -2.885 + 5.77 * a as f64 / 300.0;
                        [y * y / (4.0 * 1.71), y, -6.0 + 12.0 * b as f64 / 580.0]
                    };
                    let (a, b) = (1 + (i / 10) % 298, 1 + (i / 10) % 578);
                    let v = if i % 10 == 2 {
                        vertex(a, b)
                    } else {
                        let (p, q) = (vertex(a, b), vertex(a, b + 1));
                        [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2])]
                    };
                    dir = [v[0] - p[0], v[1] - p[1], v[2] - p[2]];
                }
                _ => {}
            }
            o.push(p);
            d.push(dir);
        }
        (o, d)
    }

    #[test]
    fn the_same_hits_as_the_binary_walk() {
        // Every ray: hit or miss alike, the same triangle (or one of a tie), t within 1e-9 of it
        // (relative to |d|); misses included.
        let bvh = Bvh::build(trough_shell(300, 580, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (o, d) = rays(50_000, 3);
        let wide = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let (mut hits, mut misses) = (0, 0);
        for i in 0..o.len() {
            let binary = bvh.cast(o[i], d[i], 0.0, f64::INFINITY);
            match (binary, wide[i]) {
                (Some(a), Some(b)) => {
                    hits += 1;
                    assert!((a.t - b.t).abs() <= 1e-9 * a.t.max(1.0), "ray {i}: {a:?} {b:?}");
                }
                (None, None) => misses += 1,
                other => panic!("ray {i}: {other:?}"),
            }
        }
        assert!(hits > 10_000 && misses > 10_000, "{hits} {misses}");
        // and bounded: t_max cuts the same hits
        let capped = idx.cast_many(&bvh, &o, &d, 1.0);
        for i in 0..o.len() {
            let (a, b) = (bvh.cast(o[i], d[i], 0.0, 1.0).map(|h| h.t), capped[i].map(|h| h.t));
            assert!(a.is_some() == b.is_some() && (a.unwrap_or(0.0) - b.unwrap_or(0.0)).abs() <= 1e-9, "ray {i}");
        }
    }

    #[test]
    fn no_hit_is_pruned_far_from_the_origin() {
        // A shell in plant coordinates (UTM-like: 4e6 m, where an f32 step is 0.5 m) and rays
        // from 1 km away: the f32 boxes (rounded outward) must keep the walk conservative — the
        // brute-force nearest hit exactly, including rays within rounding of the shell's
        // vertices. (The binary walk's
        // float64 slab tolerance is relative to t, not to the coordinates: out here it can prune
        // a box a ray grazes, so the reference is the brute force.)
        let shift = [512_345.25, 4_012_345.5, 812.0];
        let mut mesh = trough_shell(30, 50, -6.0, 6.0);
        for v in &mut mesh.vertices {
            for k in 0..3 {
                v[k] += shift[k];
            }
        }
        let bvh = Bvh::build(mesh).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (mut o, mut d) = rays(4_000, 5);
        for (p, dir) in o.iter_mut().zip(d.iter_mut()) {
            // aim from 1 km out at the ray's old target, so the hits stay on the shell
            let target = [p[0] + dir[0] + shift[0], p[1] + dir[1] + shift[1], p[2] + dir[2] + shift[2]];
            *p = [target[0] - 1000.0 * dir[0], target[1] - 1000.0 * dir[1], target[2] - 1000.0 * dir[2]];
            *dir = [target[0] - p[0], target[1] - p[1], target[2] - p[2]];
        }
        let wide = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let mut hits = 0;
        for i in 0..o.len() {
            let mut best: Option<Hit> = None;
            for tri in 0..bvh.mesh.triangles.len() {
                let [a, b, c] = bvh.mesh.corners(tri);
                if let Some(t) = crate::geom::ray::ray_triangle(o[i], d[i], a, b, c, 0.0, f64::INFINITY) {
                    if best.is_none_or(|h| t < h.t || (t == h.t && (tri as u32) < h.triangle)) {
                        best = Some(Hit { t, triangle: tri as u32 });
                    }
                }
            }
            assert_eq!(best, wide[i], "ray {i}");
            hits += usize::from(best.is_some());
        }
        assert!(hits > 400, "{hits}");
    }

    #[test]
    fn the_hits_do_not_depend_on_the_order_or_the_threads() {
        let bvh = Bvh::build(trough_shell(60, 100, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (o, d) = rays(20_000, 8);
        let all = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let single = one.install(|| idx.cast_many(&bvh, &o, &d, f64::INFINITY));
        assert_eq!(all, single);
        let few = idx.cast_many(&bvh, &o[..100], &d[..100], f64::INFINITY);
        assert_eq!(&all[..100], &few[..]);
        // A coherent bundle (parallel rays in scan-line order) is cast as given: the same hits.
        let o: Vec<V3> = (0..20_000)
            .map(|k| [3.0, -3.0 + 6.0 * (k % 200) as f64 / 200.0, -6.5 + 13.0 * (k / 200) as f64 / 100.0])
            .collect();
        let d = vec![[-1.0, 0.01, 0.002]; o.len()];
        assert!(morton_order(&o, &d).is_none());
        let bundle = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let mut hits = 0;
        for i in 0..o.len() {
            let (a, b) = (bvh.cast(o[i], d[i], 0.0, f64::INFINITY).map(|h| h.t), bundle[i].map(|h| h.t));
            assert!(a.is_some() == b.is_some() && (a.unwrap_or(0.0) - b.unwrap_or(0.0)).abs() <= 1e-9, "ray {i}");
            hits += usize::from(a.is_some());
        }
        assert!(hits > 10_000 && hits < 20_000, "{hits}");
    }
}
