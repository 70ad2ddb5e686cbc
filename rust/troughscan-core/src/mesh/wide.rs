//! The query hierarchy of closest-point search and ray casting: the binary BVH re-packed as 4-wide
//! nodes whose children's boxes sit in the parent as f32 per axis, so that the four box distances
//! of a node vectorise and a node is two cache lines. (Ray casting takes the boxes relative to the
//! mesh's centre: [`widen_about`].)

use crate::geom::V3;
use crate::mesh::bvh::Node;

/// Children per node of the query hierarchy.
pub(crate) const W: usize = 4;

/// A node of the query hierarchy holding the boxes of its (up to four) children, coordinates
/// stored per axis so the four box distances vectorise. The boxes are f32, rounded outward so
/// that each contains the float64 box: pruning stays conservative. A child is a leaf when its
/// `count` is non-zero (`child` is then its first slot in `tris`), else an index into the node
/// array; an unused child has an empty box (lo = +inf, hi = −inf).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub(crate) struct Wide {
    pub lo: [[f32; W]; 3],
    pub hi: [[f32; W]; 3],
    pub child: [u32; W],
    pub count: [u32; W],
}

impl Wide {
    const EMPTY: Wide =
        Wide { lo: [[f32::INFINITY; W]; 3], hi: [[f32::NEG_INFINITY; W]; 3], child: [0; W], count: [0; W] };

    /// Squared distances from `p` to the children's boxes (0 inside; inf for an unused child).
    #[inline(always)]
    pub fn box_d2(&self, p: V3) -> [f64; W] {
        let mut d2 = [0.0; W];
        for (a, &pa) in p.iter().enumerate() {
            for (k, d) in d2.iter_mut().enumerate() {
                let e = (self.lo[a][k] as f64 - pa).max(pa - self.hi[a][k] as f64).max(0.0);
                *d += e * e;
            }
        }
        d2
    }

    pub fn used(&self, k: usize) -> bool {
        self.hi[0][k] >= self.lo[0][k]
    }

    /// Child `k`'s box: node `n`'s, less `centre`, rounded outward to f32 (one more f32 step
    /// outward for a non-zero centre, which covers the rounding of the float64 difference).
    fn set_box(&mut self, k: usize, n: &Node, centre: V3) {
        for (a, &c) in centre.iter().enumerate() {
            let (lo, hi) = (f32_down(n.bmin[a] - c), f32_up(n.bmax[a] - c));
            (self.lo[a][k], self.hi[a][k]) = if c == 0.0 { (lo, hi) } else { (step_down(lo), -step_down(-hi)) };
        }
    }
}

/// Largest f32 ≤ x.
fn f32_down(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) <= x {
        f
    } else {
        step_down(f)
    }
}

/// Smallest f32 ≥ x.
fn f32_up(x: f64) -> f32 {
    -f32_down(-x)
}

/// The next f32 below `f` (−inf and NaN stay).
fn step_down(f: f32) -> f32 {
    if f.is_nan() || f == f32::NEG_INFINITY {
        f
    } else if f > 0.0 {
        f32::from_bits(f.to_bits() - 1)
    } else if f == 0.0 {
        -f32::from_bits(1)
    } else {
        f32::from_bits(f.to_bits() + 1)
    }
}

/// Depth of the subtree under wide node `i`.
pub(crate) fn depth(nodes: &[Wide], i: usize) -> usize {
    let n = &nodes[i];
    1 + (0..W).filter(|&k| n.count[k] == 0 && n.used(k)).map(|k| depth(nodes, n.child[k] as usize)).max().unwrap_or(0)
}

/// Re-pack the binary BVH as 4-wide [`Wide`] nodes (each takes the grandchildren of a binary
/// node), depth first, the root first.
pub(crate) fn widen(nodes: &[Node]) -> Vec<Wide> {
    widen_about(nodes, [0.0; 3])
}

/// [`widen`] with the boxes taken relative to `centre` (so that f32 keeps their precision for a
/// mesh far from the origin, e.g. in plant coordinates).
pub(crate) fn widen_about(nodes: &[Node], centre: V3) -> Vec<Wide> {
    let mut out = Vec::with_capacity(nodes.len() / 3 + 1);
    if nodes[0].count > 0 {
        let mut w = Wide::EMPTY;
        w.set_box(0, &nodes[0], centre);
        w.child[0] = nodes[0].first_or_right;
        w.count[0] = nodes[0].count;
        out.push(w);
        return out;
    }
    fn rec(nodes: &[Node], i: usize, centre: V3, out: &mut Vec<Wide>) -> u32 {
        let me = out.len();
        let mut kids = vec![i + 1, nodes[i].first_or_right as usize];
        // Open inner children until there are four (or only leaves).
        while kids.len() < W {
            match kids.iter().position(|&c| nodes[c].count == 0) {
                Some(j) => {
                    let c = kids.remove(j);
                    kids.push(c + 1);
                    kids.push(nodes[c].first_or_right as usize);
                }
                None => break,
            }
        }
        let mut w = Wide::EMPTY;
        for (k, &c) in kids.iter().enumerate() {
            w.set_box(k, &nodes[c], centre);
            if nodes[c].count > 0 {
                w.child[k] = nodes[c].first_or_right;
                w.count[k] = nodes[c].count;
            }
        }
        out.push(w);
        for (k, &c) in kids.iter().enumerate() {
            if nodes[c].count == 0 {
                let j = rec(nodes, c, centre, out);
                out[me].child[k] = j;
            }
        }
        me as u32
    }
    rec(nodes, 0, centre, &mut out);
    out
}
