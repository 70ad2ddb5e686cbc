//! Closest points on a triangle mesh and their signed distance, for many points at once.
//!
//! A query descends the [`Bvh`] nearest box first and keeps the best triangle so far as its bound;
//! the closest point on one triangle and the *feature* it falls on (the face interior, one of the
//! three edges, one of the three vertices) come from the Voronoi-region test of Ericson
//! (Real-Time Collision Detection, §5.1.5), with the triangle's dot products precomputed.
//!
//! **Sign.** The reference is an *open* surface (a reflector is a sheet, not a solid), so the sign
//! is the side of the oriented surface the point lies on: `+` on the side the triangle normals
//! (right-hand rule on the vertex order) point to. At an edge or a vertex the side is decided by
//! the angle-weighted pseudo-normal (Bærentzen & Aanæs, IEEE TVCG 11(3), 2005): the sum of the
//! adjacent face normals weighted by their angle at the feature, which gives the correct side for
//! every point whose closest feature is interior to a consistently oriented surface. Where the
//! closest point lies on the open boundary the side is ill-defined (the point may be beyond the
//! rim, nearly in the surface's plane): such results carry `boundary = true` so a caller can
//! exclude them.
//!
//! **Degenerate triangles** (slivers: smallest altitude below 1e-12 of the longest edge, see
//! [`crate::mesh::topology::is_degenerate`]) have no normal but still occupy space: their closest
//! point is the nearest point of their three edges (a vertex when they collapse to one), exactly
//! as a ray cast hits them. Their sign comes from the pseudo-normals of their vertices; where
//! none exists (an isolated sliver) the result is flagged `boundary` (sign ill-defined).
//!
//! **Determinism and ties.** Each query returns the minimum over all triangles of the pair
//! (squared distance, triangle index), so ties go to the lower index and the answer does not
//! depend on the traversal order, the hint, the batch order or the number of threads. Pruning is
//! conservative (a relative 1e-9 of the squared bound plus the rounding of the plane distance).
//! For ties to be exact the distances are computed canonically: a vertex's distance from its
//! coordinates, an edge's from its endpoints taken in one fixed order (lexicographic), whichever
//! triangle they belong to, and a face's as `((p − a)·N)² / |N|²` with the unnormalised normal
//! `N` (exact on a grid of small integers). Every triangle around a shared vertex or edge thus
//! reports the bit-identical distance, and the lowest index wins.
//!
//! float64 throughout; metres.

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::morton::morton_order;
use crate::geom::{add, cross, dot, norm, scale, sub, V3};
use crate::mesh::bvh::Bvh;
use crate::mesh::topology::{Topology, NO_NEIGHBOR};
use crate::mesh::wide::{depth, widen, Wide, W};
use crate::mesh::Mesh;

/// Where on its triangle a closest point fell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feature {
    Face,
    Edge,
    Vertex,
}

/// Region code of a closest point on a triangle: 0 face, 1 + k edge k (corner k → k+1),
/// 4 + k vertex k.
pub type Region = u8;

#[inline]
pub fn feature_of(region: Region) -> Feature {
    match region {
        0 => Feature::Face,
        1..=3 => Feature::Edge,
        _ => Feature::Vertex,
    }
}

/// One point's closest point on the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestHit {
    /// The closest point on the surface (m).
    pub point: V3,
    /// Triangle index in the mesh.
    pub triangle: u32,
    pub region: Region,
    /// Distance, positive on the side the normals point to (m).
    pub signed_distance: f64,
    /// The closest point lies on an open-boundary edge or vertex.
    pub boundary: bool,
}

impl ClosestHit {
    pub fn feature(&self) -> Feature {
        feature_of(self.region)
    }
}

/// A triangle prepared for closest-point queries.
#[derive(Clone, Copy, Debug)]
struct Tri {
    a: V3,
    b: V3,
    c: V3,
    ab: V3,
    ac: V3,
    /// Unit normal (zero if degenerate).
    n: V3,
    /// `ab × ac` and its squared length.
    nn: V3,
    nn2: f64,
    aa: f64,
    bc: f64,
    cc: f64,
    id: u32,
    usable: bool,
}

/// The closest point of one triangle, before the sign.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Near {
    pub d2: f64,
    pub id: u32,
    pub region: Region,
    /// The closest point (m).
    pub q: V3,
}

impl Near {
    const NONE: Near = Near { d2: f64::INFINITY, id: u32::MAX, region: 0, q: [0.0; 3] };
    #[inline(always)]
    pub(crate) fn better(&self, o: &Near) -> bool {
        self.d2 < o.d2 || (self.d2 == o.d2 && self.id < o.id)
    }
}

/// Slack of the pruning tests: a box or a plane whose squared distance exceeds the bound by this
/// relative margin cannot hold a triangle that wins, whatever the rounding.
const PRUNE: f64 = 1.0 + 1e-9;

/// Deepest hierarchy a query's stack can hold.
const MAX_DEPTH: usize = 64;

/// The BVH of a mesh prepared for closest-point queries, with the pseudo-normals of its features.
#[derive(Clone, Debug)]
pub struct ClosestIndex {
    /// The hierarchy, four children per node with their boxes in the parent.
    nodes: Vec<Wide>,
    /// Triangles in BVH leaf order.
    tris: Vec<Tri>,
    /// Position in `tris` of each triangle index.
    slot: Vec<u32>,
    pub mesh: Mesh,
    pub topology: Topology,
    /// Angle-weighted pseudo-normal of each triangle's local edges (unit; boundary: the face).
    edge_normal: Vec<[V3; 3]>,
    /// Angle-weighted pseudo-normal of each vertex (unit).
    vertex_normal: Vec<V3>,
    /// Per triangle, per local edge: the side of the triangle's plane the neighbour across it
    /// bends to (the sign of its far corner's height along the normal; 0: flat, or no
    /// neighbour), which lets [`Self::walk`] skip the neighbours that cannot be nearer.
    bend: Vec<[i8; 3]>,
    /// The competitor lists of [`Self::competitor_lists`], made on first use.
    competitor_cache: OnceLock<(Vec<u32>, Vec<u32>)>,
}

/// Radius of the competitor lists (m): a point walked to within half of it of the surface is
/// checked against the competitors of its triangle (see [`ClosestIndex::competitors`]).
pub const COMPETITOR_RADIUS: f64 = 0.03;
/// Edges whose dihedral angle exceeds this are creases for the competitor lists (rad, 20°).
pub const CREASE: f64 = 0.35;

impl ClosestIndex {
    /// Prepare a built hierarchy (the mesh is copied).
    pub fn new(bvh: &Bvh) -> Result<Self, CoreError> {
        let mesh = bvh.mesh.clone();
        let topology = Topology::build(&mesh)?;
        let nt = mesh.triangles.len();
        let tris: Vec<Tri> = bvh
            .order
            .par_iter()
            .map(|&id| {
                let [a, b, c] = mesh.corners(id as usize);
                let (ab, ac) = (sub(b, a), sub(c, a));
                let usable = !topology.degenerate[id as usize];
                let nn = cross(ab, ac);
                let l = norm(nn);
                let n = if usable { scale(nn, 1.0 / l) } else { [0.0; 3] };
                let (aa, bc, cc, nn2) = (dot(ab, ab), dot(ab, ac), dot(ac, ac), dot(nn, nn));
                Tri { a, b, c, ab, ac, n, nn, nn2, aa, bc, cc, id, usable }
            })
            .collect();
        let mut slot = vec![0u32; nt];
        for (s, &id) in bvh.order.iter().enumerate() {
            slot[id as usize] = s as u32;
        }
        let nodes = widen(&bvh.nodes);
        if depth(&nodes, 0) > MAX_DEPTH {
            return Err(CoreError::invalid(
                "mesh",
                format!("bounding-volume hierarchy deeper than {MAX_DEPTH} levels"),
            ));
        }
        let mut idx = ClosestIndex {
            nodes,
            tris,
            slot,
            mesh,
            topology,
            edge_normal: Vec::new(),
            vertex_normal: Vec::new(),
            bend: Vec::new(),
            competitor_cache: OnceLock::new(),
        };
        idx.pseudo_normals();
        idx.bend = idx.bends();
        Ok(idx)
    }

    /// Build the hierarchy and prepare it.
    pub fn from_mesh(mesh: Mesh) -> Result<Self, CoreError> {
        Self::new(&Bvh::build(mesh)?)
    }

    /// Unit normal of triangle `id` (zero if degenerate).
    pub fn triangle_normal(&self, id: u32) -> V3 {
        self.tris[self.slot[id as usize] as usize].n
    }

    fn pseudo_normals(&mut self) {
        let nt = self.mesh.triangles.len();
        let mut vn = vec![[0.0; 3]; self.mesh.vertices.len()];
        let mut en = vec![[[0.0; 3]; 3]; nt];
        for (t, en_t) in en.iter_mut().enumerate() {
            if self.topology.degenerate[t] {
                continue;
            }
            let n = self.triangle_normal(t as u32);
            let c = self.mesh.corners(t);
            let tri = self.mesh.triangles[t];
            for k in 0..3 {
                let (e1, e2) = (sub(c[(k + 1) % 3], c[k]), sub(c[(k + 2) % 3], c[k]));
                let angle = norm(cross(e1, e2)).atan2(dot(e1, e2));
                vn[tri[k] as usize] = add(vn[tri[k] as usize], scale(n, angle));
                let o = self.topology.neighbor[t][k];
                // Both faces at an edge subtend π there: equal weights.
                en_t[k] = if o == NO_NEIGHBOR { n } else { add(n, self.triangle_normal(o)) };
            }
        }
        let unit = |v: V3| {
            let l = norm(v);
            if l > 0.0 {
                scale(v, 1.0 / l)
            } else {
                v
            }
        };
        let vn: Vec<V3> = vn.into_iter().map(unit).collect();
        // A degenerate triangle's edge lies where its vertices are: the side from theirs (zero
        // where neither has one).
        for (t, en_t) in en.iter_mut().enumerate() {
            if self.topology.degenerate[t] {
                let tri = self.mesh.triangles[t];
                for (k, e) in en_t.iter_mut().enumerate() {
                    *e = add(vn[tri[k] as usize], vn[tri[(k + 1) % 3] as usize]);
                }
            }
        }
        self.vertex_normal = vn;
        self.edge_normal = en.into_iter().map(|e| [unit(e[0]), unit(e[1]), unit(e[2])]).collect();
    }

    /// The side each edge neighbour bends to (see the field `bend`).
    fn bends(&self) -> Vec<[i8; 3]> {
        (0..self.mesh.triangles.len())
            .into_par_iter()
            .map(|t| {
                let tt = &self.tris[self.slot[t] as usize];
                let mut out = [0i8; 3];
                if !tt.usable {
                    return out;
                }
                for (k, &o) in self.topology.neighbor[t].iter().enumerate() {
                    if o == NO_NEIGHBOR {
                        continue;
                    }
                    // The neighbour's corner off the shared edge.
                    let shared = [self.mesh.triangles[t][k], self.mesh.triangles[t][(k + 1) % 3]];
                    let far = self.mesh.triangles[o as usize].iter().copied().find(|v| !shared.contains(v));
                    if let Some(v) = far {
                        let h = dot(sub(self.mesh.vertices[v as usize], tt.a), tt.n);
                        out[k] = if h > 0.0 {
                            1
                        } else if h < 0.0 {
                            -1
                        } else {
                            0
                        };
                    }
                }
                out
            })
            .collect()
    }

    pub fn num_triangles(&self) -> usize {
        self.mesh.triangles.len()
    }

    pub fn nbytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Wide>()
            + self.tris.len() * std::mem::size_of::<Tri>()
            + self.slot.len() * 4
            + self.mesh.nbytes()
            + self.edge_normal.len() * 72
            + self.vertex_normal.len() * 24
            + self.topology.ring.len() * 4
            + self.topology.neighbor.len() * 12
            + self.bend.len() * 3
    }

    /// Closest point of triangle `id` (a mesh index) to `p` (degenerate ones too: on their edges).
    #[inline]
    pub(crate) fn near_triangle(&self, p: V3, id: u32) -> Option<Near> {
        Some(near_any(&self.tris[self.slot[id as usize] as usize], p))
    }

    /// Triangle `id`'s plane lies farther from `p` than `sqrt(d2)` (with the pruning slack), so no
    /// point of the triangle is nearer.
    #[inline]
    pub(crate) fn plane_farther(&self, p: V3, id: u32, d2: f64) -> bool {
        let t = &self.tris[self.slot[id as usize] as usize];
        let ap = sub(p, t.a);
        let h = dot(ap, t.n).abs() - 1e-12 * (ap[0].abs() + ap[1].abs() + ap[2].abs());
        h > 0.0 && h * h > d2 * PRUNE
    }

    /// The competitor lists of [`Self::competitors`] at [`COMPETITOR_RADIUS`] and [`CREASE`],
    /// CSR `(start, list)`, made once per index on first use.
    pub(crate) fn competitor_lists(&self) -> (&[u32], &[u32]) {
        let (start, list) = self.competitor_cache.get_or_init(|| self.competitors(COMPETITOR_RADIUS, CREASE));
        (start, list)
    }

    /// Exact nearest triangle within `sqrt(bound2)`, starting from `best` (which must be a true
    /// candidate or [`Near::NONE`]).
    pub(crate) fn nearest_from(&self, p: V3, best: Near, bound2: f64) -> Near {
        // One traversal stack per thread, reused: clearing 2 KB per query would cost as much as a
        // third of the query.
        thread_local! {
            static STACK: std::cell::RefCell<Vec<(u32, f64)>> = std::cell::RefCell::new(vec![(0, 0.0); (W - 1) * MAX_DEPTH]);
        }
        STACK.with(|s| self.nearest_with(p, best, bound2, &mut s.borrow_mut()))
    }

    fn nearest_with(&self, p: V3, mut best: Near, bound2: f64, stack: &mut [(u32, f64)]) -> Near {
        let mut limit = best.d2.min(bound2);
        let skip = best.id;
        let mut sp = 0usize;
        let mut cur = 0u32;
        loop {
            let node = &self.nodes[cur as usize];
            let d = node.box_d2(p);
            // Children nearest first (insertion sort of four).
            let mut ord = [0usize, 1, 2, 3];
            for i in 1..W {
                let mut j = i;
                while j > 0 && d[ord[j]] < d[ord[j - 1]] {
                    ord.swap(j, j - 1);
                    j -= 1;
                }
            }
            let mut inner = [0usize; W];
            let mut n_inner = 0;
            for &k in &ord {
                // Sorted ascending and `limit` only shrinks: the rest are farther still.
                if d[k] > limit * PRUNE || d[k] == f64::INFINITY {
                    break;
                }
                if node.count[k] > 0 {
                    let s0 = node.child[k] as usize;
                    for t in &self.tris[s0..s0 + node.count[k] as usize] {
                        if t.id == skip {
                            continue;
                        }
                        // The plane's distance bounds the triangle's from below, up to the
                        // rounding of `h` (a few ulps of |p − a|): a tie is never pruned.
                        let ap = sub(p, t.a);
                        let h = dot(ap, t.n).abs() - 1e-12 * (ap[0].abs() + ap[1].abs() + ap[2].abs());
                        if h > 0.0 && h * h > limit * PRUNE {
                            continue;
                        }
                        let c = near_any(t, p);
                        if c.d2 <= bound2 && c.better(&best) {
                            best = c;
                            limit = best.d2;
                        }
                    }
                } else {
                    inner[n_inner] = k;
                    n_inner += 1;
                }
            }
            if n_inner > 0 {
                // Descend into the nearest; push the others farthest first. At most W−1 entries per
                // level: the stack holds (W−1)·MAX_DEPTH, checked at build time.
                for m in (1..n_inner).rev() {
                    let k = inner[m];
                    stack[sp] = (node.child[k], d[k]);
                    sp += 1;
                }
                cur = node.child[inner[0]];
                continue;
            }
            // Pop the next box still within the bound.
            let mut next = None;
            while sp > 0 {
                sp -= 1;
                let (i, dd) = stack[sp];
                if dd <= limit * PRUNE {
                    next = Some(i);
                    break;
                }
            }
            match next {
                Some(i) => cur = i,
                None => break,
            }
        }
        best
    }

    /// Exact closest point of `p` within `max_distance`, using triangle `hint` (any index, or
    /// `u32::MAX`) as the first bound. The answer does not depend on the hint.
    pub fn closest(&self, p: V3, max_distance: f64, hint: u32) -> Option<ClosestHit> {
        self.closest_from(p, max_distance, hint, 0)
    }

    /// [`Self::closest`] whose first bound is the end of a walk of up to `walk_steps` from `hint`:
    /// tighter when the hint is the point's own triangle of a moment ago (the best-fit's exact
    /// passes), wasted work when it is a neighbour's (a batch in Morton order). Same answer.
    pub(crate) fn closest_from(&self, p: V3, max_distance: f64, hint: u32, walk_steps: usize) -> Option<ClosestHit> {
        let bound2 = max_distance * max_distance;
        let start = match (hint != u32::MAX && (hint as usize) < self.slot.len())
            .then(|| if walk_steps > 0 { self.walk(p, hint, walk_steps) } else { self.near_triangle(p, hint) })
            .flatten()
        {
            Some(c) if c.d2 <= bound2 => c,
            _ => Near::NONE,
        };
        let best = self.nearest_from(p, start, bound2);
        (best.id != u32::MAX).then(|| self.finish(p, &best))
    }

    /// The closest point, its sign and boundary flag from a triangle's `Near`.
    pub(crate) fn finish(&self, p: V3, c: &Near) -> ClosestHit {
        let t = &self.tris[self.slot[c.id as usize] as usize];
        let point = c.q;
        let (signed_distance, boundary) = match c.region {
            0 => (dot(sub(p, t.a), t.n), false),
            r => {
                let d = c.d2.sqrt();
                let tri = self.mesh.triangles[c.id as usize];
                let (pn, boundary) = if r <= 3 {
                    let k = (r - 1) as usize;
                    let on_rim = if t.usable {
                        self.topology.boundary_edges[c.id as usize] >> k & 1 == 1
                    } else {
                        let bv = &self.topology.boundary_vertex;
                        bv[tri[k] as usize] || bv[tri[(k + 1) % 3] as usize]
                    };
                    (self.edge_normal[c.id as usize][k], on_rim)
                } else {
                    let v = tri[(r - 4) as usize];
                    (self.vertex_normal[v as usize], self.topology.boundary_vertex[v as usize])
                };
                // No pseudo-normal (an isolated sliver): no side to tell.
                let undefined = pn == [0.0; 3];
                (if dot(sub(p, point), pn) < 0.0 { -d } else { d }, boundary || undefined)
            }
        };
        ClosestHit { point, triangle: c.id, region: c.region, signed_distance, boundary }
    }

    /// Descend the surface from triangle `start` to a strictly better triangle while there is one:
    /// across the edge or around the vertex the closest point falls on, or, inside a face, to an
    /// edge neighbour (at most `max_steps` moves). A local
    /// minimum of the distance, exact for a point near a smooth surface; used between exact
    /// searches by the best-fit iterations, where points move by millimetres.
    pub(crate) fn walk(&self, p: V3, start: u32, max_steps: usize) -> Option<Near> {
        let mut cur = self.near_triangle(p, start)?;
        for _ in 0..max_steps {
            let t = cur.id as usize;
            let mut best = cur;
            match cur.region {
                // On the concave side of a bend the face regions of neighbours overlap (by about
                // distance × bend angle): a neighbour across an edge may still be closer.
                // A neighbour that is flat or bends away from p's side of the plane lies beyond
                // it, no nearer than the face (ties aside); one bending toward p is no nearer
                // than its own plane.
                0 => {
                    let tt = &self.tris[self.slot[t] as usize];
                    let h = dot(sub(p, tt.a), tt.n);
                    for (k, &o) in self.topology.neighbor[t].iter().enumerate() {
                        let b = self.bend[t][k];
                        if o == NO_NEIGHBOR || (h >= 0.0 && b <= 0) || (h <= 0.0 && b >= 0) {
                            continue;
                        }
                        if self.plane_farther(p, o, best.d2) {
                            continue;
                        }
                        if let Some(c) = self.near_triangle(p, o) {
                            if c.better(&best) {
                                best = c;
                            }
                        }
                    }
                }
                r @ 1..=3 => {
                    let o = self.topology.neighbor[t][(r - 1) as usize];
                    if o != NO_NEIGHBOR {
                        if let Some(c) = self.near_triangle(p, o) {
                            if c.better(&best) {
                                best = c;
                            }
                        }
                    }
                }
                r => {
                    let v = self.mesh.triangles[t][(r - 4) as usize];
                    for &o in self.topology.ring(v) {
                        if o != cur.id {
                            if let Some(c) = self.near_triangle(p, o) {
                                if c.better(&best) {
                                    best = c;
                                }
                            }
                        }
                    }
                }
            }
            if best.id == cur.id {
                break;
            }
            cur = best;
        }
        Some(cur)
    }

    /// Triangles (mesh indices) whose bounding box lies within `r` of the box `[lo, hi]`: a
    /// superset of the triangles within `r` of anything inside the box.
    fn triangles_near_box(&self, lo: V3, hi: V3, r: f64, out: &mut Vec<u32>) {
        let r2 = r * r;
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i as usize];
            for k in 0..W {
                if !node.used(k) {
                    continue;
                }
                let mut d2 = 0.0;
                for a in 0..3 {
                    let e = (node.lo[a][k] as f64 - hi[a]).max(lo[a] - node.hi[a][k] as f64).max(0.0);
                    d2 += e * e;
                }
                if d2 > r2 {
                    continue;
                }
                if node.count[k] > 0 {
                    let s0 = node.child[k] as usize;
                    for t in &self.tris[s0..s0 + node.count[k] as usize] {
                        let (tl, th) = tri_box(t);
                        let mut d2 = 0.0;
                        for a in 0..3 {
                            let e = (tl[a] - hi[a]).max(lo[a] - th[a]).max(0.0);
                            d2 += e * e;
                        }
                        if d2 <= r2 {
                            out.push(t.id);
                        }
                    }
                } else {
                    stack.push(node.child[k]);
                }
            }
        }
    }

    /// For every triangle `t`, its *competitors*: triangles within `r` of it (by bounding boxes)
    /// that cannot be reached from `t` across smooth edges (dihedral angle below `max_crease`
    /// radians) without leaving that neighbourhood — the other side of a crease or fold, a
    /// parallel sheet. On a smooth patch the distance to a nearby point has one local minimum,
    /// which [`Self::walk`] finds; a closer triangle elsewhere within `r` must be a competitor.
    /// CSR arrays `(start, list)`.
    pub(crate) fn competitors(&self, r: f64, max_crease: f64) -> (Vec<u32>, Vec<u32>) {
        let cos_max = max_crease.cos();
        let nt = self.mesh.triangles.len();
        let lists: Vec<Vec<u32>> = (0..nt)
            .into_par_iter()
            .map(|t| {
                if self.topology.degenerate[t] {
                    return Vec::new();
                }
                let tri = &self.tris[self.slot[t] as usize];
                let (lo, hi) = tri_box(tri);
                let mut cand = Vec::new();
                self.triangles_near_box(lo, hi, r, &mut cand);
                cand.sort_unstable();
                let mut seen = vec![false; cand.len()];
                let mut queue = vec![t as u32];
                if let Ok(i) = cand.binary_search(&(t as u32)) {
                    seen[i] = true;
                }
                while let Some(u) = queue.pop() {
                    let nu = self.triangle_normal(u);
                    for &o in &self.topology.neighbor[u as usize] {
                        if o == NO_NEIGHBOR || dot(nu, self.triangle_normal(o)) < cos_max {
                            continue;
                        }
                        if let Ok(i) = cand.binary_search(&o) {
                            if !seen[i] {
                                seen[i] = true;
                                queue.push(o);
                            }
                        }
                    }
                }
                cand.into_iter().zip(seen).filter(|&(_, s)| !s).map(|(c, _)| c).collect()
            })
            .collect();
        let mut start = Vec::with_capacity(nt + 1);
        start.push(0u32);
        let mut list = Vec::new();
        for l in lists {
            list.extend_from_slice(&l);
            start.push(list.len() as u32);
        }
        (start, list)
    }

    /// Closest points of many points, in parallel. Results are in input order; `None` where no
    /// triangle lies within `max_distance`.
    ///
    /// Points are visited along a Morton (Z-order) curve so that consecutive queries are near
    /// each other: each starts from its predecessor's triangle as the bound, which prunes most of
    /// the hierarchy, and the triangles it touches are still in cache.
    pub fn closest_many(&self, points: &[V3], max_distance: f64) -> Result<Vec<Option<ClosestHit>>, CoreError> {
        if !(max_distance >= 0.0) {
            return Err(CoreError::invalid("max_distance", "must be ≥ 0"));
        }
        if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(CoreError::invalid("points", format!("point {i} is not finite")));
        }
        let order = morton_order(points);
        let sorted: Vec<Option<ClosestHit>> = order
            .par_chunks(1024)
            .flat_map_iter(|chunk| {
                let mut hint = u32::MAX;
                chunk.iter().map(move |&i| {
                    let r = self.closest(points[i as usize], max_distance, hint);
                    if let Some(h) = &r {
                        hint = h.triangle;
                    }
                    r
                })
            })
            .collect();
        // Back to input order by a parallel gather through the inverse permutation.
        let mut rank = vec![0u32; points.len()];
        for (k, &i) in order.iter().enumerate() {
            rank[i as usize] = k as u32;
        }
        Ok(rank.par_iter().map(|&k| sorted[k as usize]).collect())
    }
}

/// Bounding box of a prepared triangle.
#[inline]
fn tri_box(t: &Tri) -> (V3, V3) {
    let (b, c) = (t.b, t.c);
    let lo = [0, 1, 2].map(|k| t.a[k].min(b[k]).min(c[k]));
    let hi = [0, 1, 2].map(|k| t.a[k].max(b[k]).max(c[k]));
    (lo, hi)
}

/// Squared distance from `p` to `q`.
#[inline(always)]
fn dist2(p: V3, q: V3) -> f64 {
    let d = sub(p, q);
    dot(d, d)
}

/// `u ≤ v` lexicographically (finite coordinates).
#[inline(always)]
fn lex_le(u: V3, v: V3) -> bool {
    u[0] < v[0] || (u[0] == v[0] && (u[1] < v[1] || (u[1] == v[1] && u[2] <= v[2])))
}

/// Closest point of the segment `uv` to `p` and its squared distance, computed from the endpoints
/// in lexicographic order, so that every triangle sharing the edge (in either direction) gets the
/// bit-identical answer; an endpoint exactly when the projection falls on or beyond it.
#[inline(always)]
fn near_segment(p: V3, u: V3, v: V3) -> (f64, V3) {
    let (u, v) = if lex_le(u, v) { (u, v) } else { (v, u) };
    let e = sub(v, u);
    let ee = dot(e, e);
    let s = if ee > 0.0 { dot(sub(p, u), e) / ee } else { 0.0 };
    let q = if !(s > 0.0) {
        u
    } else if s >= 1.0 {
        v
    } else {
        add(u, scale(e, s))
    };
    (dist2(p, q), q)
}

/// Closest point of any triangle to `p`.
#[inline(always)]
fn near_any(t: &Tri, p: V3) -> Near {
    if t.usable {
        near_tri(t, p)
    } else {
        near_degenerate(t, p)
    }
}

/// Closest point of a degenerate triangle: the nearest point of its three edges (the first edge on
/// a tie); a vertex region where that point is one of its corners (a collinear triangle's middle
/// corner included), an edge region otherwise.
fn near_degenerate(t: &Tri, p: V3) -> Near {
    let corners = [t.a, t.b, t.c];
    let mut best = Near { id: t.id, ..Near::NONE };
    for k in 0..3 {
        let (d2, q) = near_segment(p, corners[k], corners[(k + 1) % 3]);
        if k == 0 || d2 < best.d2 {
            best = Near { d2, id: t.id, region: 1 + k as Region, q };
        }
    }
    if let Some(k) = corners.iter().position(|&c| c == best.q) {
        best.region = 4 + k as Region;
    }
    best
}

/// Closest point of a usable triangle to `p`: Voronoi regions of the vertices, edges and face
/// (the classification of Ericson; the distances computed canonically, see the module notes).
#[inline(always)]
fn near_tri(t: &Tri, p: V3) -> Near {
    let ap = sub(p, t.a);
    let d1 = dot(t.ab, ap);
    let d2 = dot(t.ac, ap);
    let vertex = |region: Region, q: V3| Near { d2: dist2(p, q), id: t.id, region, q };
    let edge = |region: Region, u: V3, v: V3| {
        let (d2, q) = near_segment(p, u, v);
        Near { d2, id: t.id, region, q }
    };
    if d1 <= 0.0 && d2 <= 0.0 {
        return vertex(4, t.a);
    }
    let d3 = d1 - t.aa;
    let d4 = d2 - t.bc;
    if d3 >= 0.0 && d4 <= d3 {
        return vertex(5, t.b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return edge(1, t.a, t.b);
    }
    let d5 = d1 - t.bc;
    let d6 = d2 - t.cc;
    if d6 >= 0.0 && d5 <= d6 {
        return vertex(6, t.c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return edge(3, t.c, t.a);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return edge(2, t.b, t.c);
    }
    let inv = 1.0 / (va + vb + vc);
    let q = add(t.a, add(scale(t.ab, vb * inv), scale(t.ac, vc * inv)));
    // ((p − a)·N)² / |N|²: exact on small-integer grids, so parallel faces at equal distances tie.
    let num = dot(ap, t.nn);
    let mut d2 = num * num / t.nn2;
    if !d2.is_finite() {
        let h = dot(ap, t.n);
        d2 = h * h;
    }
    Near { d2, id: t.id, region: 0, q }
}

#[cfg(test)]
#[path = "closest_tests.rs"]
mod tests;
