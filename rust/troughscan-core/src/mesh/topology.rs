//! The surface topology of a triangle mesh: which triangles share an edge, where the surface is
//! open, whether its orientation is consistent, and how to make it so.
//!
//! An edge used by one triangle is a *boundary* edge (the open rim of the reflector, the gaps of a
//! shell cut around the ribs); by two, a *manifold* edge, whose orientation is *consistent* when the
//! two triangles traverse it in opposite directions (their normals then lie on the same side of the
//! surface); by three or more, a *non-manifold* edge. Degenerate triangles take no part.

use std::collections::VecDeque;

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{cross, dot, norm, sub, V3};
use crate::mesh::Mesh;

/// No neighbour across this edge (boundary or non-manifold edge).
pub const NO_NEIGHBOR: u32 = u32::MAX;

/// Whether a triangle is too thin to carry a normal: its smallest altitude is below 1e-12 of its
/// longest edge (this includes exactly zero area and repeated vertices). Such triangles are
/// ignored by closest-point queries; `troughscan.inspection` removes them and says so.
#[inline]
pub fn is_degenerate(a: V3, b: V3, c: V3) -> bool {
    let (ab, ac, bc) = (sub(b, a), sub(c, a), sub(c, b));
    let longest2 = dot(ab, ab).max(dot(ac, ac)).max(dot(bc, bc));
    // |ab × ac| = 2·area = longest·altitude_min.
    let twice_area = norm(cross(ab, ac));
    !(twice_area > 1e-12 * longest2)
}

/// Edge adjacency and vertex rings of a mesh.
#[derive(Clone, Debug)]
pub struct Topology {
    /// Per triangle, per local edge `k` (from corner `k` to corner `k+1 mod 3`): the triangle
    /// across it for a manifold edge, else [`NO_NEIGHBOR`].
    pub neighbor: Vec<[u32; 3]>,
    /// Per triangle, bit `k` set when local edge `k` is a boundary edge.
    pub boundary_edges: Vec<u8>,
    /// Per vertex: lies on at least one boundary edge.
    pub boundary_vertex: Vec<bool>,
    /// Triangles around each vertex (CSR): `ring[ring_start[v]..ring_start[v+1]]`.
    pub ring_start: Vec<u32>,
    pub ring: Vec<u32>,
    /// Per triangle: degenerate (see [`is_degenerate`]).
    pub degenerate: Vec<bool>,
    pub report: TopologyReport,
}

/// Counts that tell whether a mesh is a clean, consistently oriented surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TopologyReport {
    pub triangles: usize,
    pub degenerate_triangles: usize,
    pub edges: usize,
    pub boundary_edges: usize,
    pub non_manifold_edges: usize,
    /// Manifold edges whose two triangles traverse them in the same direction.
    pub inconsistent_edges: usize,
}

impl Topology {
    /// Build the adjacency. (One function: the half-edge sort, the edge classification and the
    /// vertex rings share the degenerate flags and fill one report.)
    pub fn build(mesh: &Mesh) -> Result<Self, CoreError> {
        let nt = mesh.triangles.len();
        let nv = mesh.vertices.len();
        let degenerate: Vec<bool> = (0..nt)
            .into_par_iter()
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                is_degenerate(a, b, c)
            })
            .collect();
        // Directed half-edges of the usable triangles, keyed by their undirected edge.
        let mut half: Vec<(u64, u32)> = Vec::with_capacity(3 * nt);
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if degenerate[t] {
                continue;
            }
            for k in 0..3 {
                let (u, v) = (tri[k], tri[(k + 1) % 3]);
                let key = ((u.min(v) as u64) << 32) | u.max(v) as u64;
                half.push((key, (t as u32) << 2 | k as u32));
            }
        }
        half.par_sort_unstable();
        let mut neighbor = vec![[NO_NEIGHBOR; 3]; nt];
        let mut boundary_edges = vec![0u8; nt];
        let mut boundary_vertex = vec![false; nv];
        let mut report = TopologyReport {
            triangles: nt,
            degenerate_triangles: degenerate.iter().filter(|&&d| d).count(),
            ..Default::default()
        };
        let forward = |h: u32| {
            let (t, k) = ((h >> 2) as usize, (h & 3) as usize);
            let tri = mesh.triangles[t];
            tri[k] < tri[(k + 1) % 3]
        };
        let mut i = 0;
        while i < half.len() {
            let mut j = i + 1;
            while j < half.len() && half[j].0 == half[i].0 {
                j += 1;
            }
            report.edges += 1;
            match j - i {
                1 => {
                    let h = half[i].1;
                    boundary_edges[(h >> 2) as usize] |= 1 << (h & 3);
                    let key = half[i].0;
                    boundary_vertex[(key >> 32) as usize] = true;
                    boundary_vertex[(key & 0xFFFF_FFFF) as usize] = true;
                    report.boundary_edges += 1;
                }
                2 => {
                    let (h0, h1) = (half[i].1, half[i + 1].1);
                    let (t0, k0, t1, k1) =
                        ((h0 >> 2) as usize, (h0 & 3) as usize, (h1 >> 2) as usize, (h1 & 3) as usize);
                    neighbor[t0][k0] = t1 as u32;
                    neighbor[t1][k1] = t0 as u32;
                    if forward(h0) == forward(h1) {
                        report.inconsistent_edges += 1;
                    }
                }
                _ => report.non_manifold_edges += 1,
            }
            i = j;
        }
        // Vertex rings.
        let mut count = vec![0u32; nv + 1];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if !degenerate[t] {
                for &v in tri {
                    count[v as usize + 1] += 1;
                }
            }
        }
        for v in 0..nv {
            count[v + 1] += count[v];
        }
        let ring_start = count.clone();
        let mut fill = count;
        let mut ring = vec![0u32; ring_start[nv] as usize];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if !degenerate[t] {
                for &v in tri {
                    ring[fill[v as usize] as usize] = t as u32;
                    fill[v as usize] += 1;
                }
            }
        }
        Ok(Topology { neighbor, boundary_edges, boundary_vertex, ring_start, ring, degenerate, report })
    }

    /// Triangles around vertex `v`, in increasing index order.
    #[inline]
    pub fn ring(&self, v: u32) -> &[u32] {
        &self.ring[self.ring_start[v as usize] as usize..self.ring_start[v as usize + 1] as usize]
    }

    /// Which triangles to flip so that every manifold edge is consistently oriented.
    ///
    /// Orientation is propagated across manifold edges from a seed in each connected component;
    /// of the two orientations of a component the one that keeps the larger total area unflipped
    /// wins (so the normals of the dominant surface, e.g. the rear face of a trough, keep their
    /// direction). Fails when a component is not orientable (a Möbius-like band, or a
    /// non-manifold fold that forces a contradiction).
    pub fn orientation_flips(&self, mesh: &Mesh) -> Result<Vec<bool>, CoreError> {
        let nt = mesh.triangles.len();
        let area: Vec<f64> = (0..nt)
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                0.5 * norm(cross(sub(b, a), sub(c, a)))
            })
            .collect();
        // flip[t]: 0 unvisited, 1 keep, 2 flip.
        let mut state = vec![0u8; nt];
        let mut flips = vec![false; nt];
        let mut queue = VecDeque::new();
        let mut component = Vec::new();
        for seed in 0..nt {
            if state[seed] != 0 || self.degenerate[seed] {
                continue;
            }
            component.clear();
            state[seed] = 1;
            queue.push_back(seed);
            while let Some(t) = queue.pop_front() {
                component.push(t);
                let tri = mesh.triangles[t];
                for k in 0..3 {
                    let o = self.neighbor[t][k];
                    if o == NO_NEIGHBOR {
                        continue;
                    }
                    let o = o as usize;
                    let (u, v) = (tri[k], tri[(k + 1) % 3]);
                    // Does `o` traverse u→v in the same direction as `t`?
                    let ot = mesh.triangles[o];
                    let same = (0..3).any(|m| ot[m] == u && ot[(m + 1) % 3] == v);
                    // Consistent iff directions differ once both final orientations are applied.
                    let want = if same { 3 - state[t] } else { state[t] };
                    if state[o] == 0 {
                        state[o] = want;
                        queue.push_back(o);
                    } else if state[o] != want {
                        return Err(CoreError::invalid(
                            "mesh",
                            format!(
                                "the surface is not orientable: triangles {t} and {o} cannot be oriented consistently"
                            ),
                        ));
                    }
                }
            }
            let flipped_area: f64 = component.iter().filter(|&&t| state[t] == 2).map(|&t| area[t]).sum();
            let kept_area: f64 = component.iter().filter(|&&t| state[t] == 1).map(|&t| area[t]).sum();
            let invert = flipped_area > kept_area;
            for &t in &component {
                flips[t] = (state[t] == 2) != invert;
            }
        }
        Ok(flips)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_pair(consistent: bool) -> Mesh {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let t = if consistent { vec![[0, 1, 2], [0, 2, 3]] } else { vec![[0, 1, 2], [0, 3, 2]] };
        Mesh::new(v, t).unwrap()
    }

    #[test]
    fn counts_boundary_and_inconsistent_edges() {
        let good = Topology::build(&square_pair(true)).unwrap();
        assert_eq!(good.report.edges, 5);
        assert_eq!(good.report.boundary_edges, 4);
        assert_eq!(good.report.inconsistent_edges, 0);
        assert_eq!(good.neighbor[0][2], 1);
        let bad = Topology::build(&square_pair(false)).unwrap();
        assert_eq!(bad.report.inconsistent_edges, 1);
        let flips = bad.orientation_flips(&square_pair(false)).unwrap();
        assert_eq!(flips.iter().filter(|&&f| f).count(), 1);
    }

    #[test]
    fn degenerate_triangles_are_left_out() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 0.0, 0.0]];
        let m = Mesh::new(v, vec![[0, 1, 2], [0, 1, 3]]).unwrap();
        let top = Topology::build(&m).unwrap();
        assert_eq!(top.report.degenerate_triangles, 1);
        assert_eq!(top.report.boundary_edges, 3);
        assert!(top.ring(3).is_empty());
    }
}
