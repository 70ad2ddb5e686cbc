//! Generic ray casting (arbitrary origins and directions) on the 4-wide hierarchy of [`wide`].
//!
//! - The boxes are f32 relative to the mesh's centre (rounded outward, so each contains its
//!   float64 box), and the four children's slab tests of a node run in f32 in one pass (they
//!   vectorise) on the ray's origin and inverse direction rounded to f32. Every rounding of that
//!   test is bounded ([`RayF32`]): the entry distance is lowered and the exit raised by the bound, so
//!   the test is conservative (it may keep a box the ray misses, never drop one it meets).
//! - The triangles of each leaf sit beside the nodes in packets of four, lane-major, tested together
//!   by the exact float64 watertight test of [`ray_triangles`] (bit for bit [`ray_triangle`]'s), with
//!   [`Bvh::cast`]'s tie rule (the lower `t`, then the lower triangle index).
//! - The children are walked nearest first and a child entered after the best hit so far is
//!   skipped.
//! - The rays of a batch are cast in their given order, tasks of consecutive rays: a sort of
//!   incoherent rays (Morton order of origin and direction, gathered, answers put back in the input
//!   order) cost more than it saved in the walk on scenes of some 10⁵–10⁶ triangles, whose
//!   upper hierarchy stays in cache anyway.
//! - Coherent rays walk as packets ([`RayIndex::walk_packet`]): each [`K`] consecutive rays of a
//!   batch whose origins and directions stay near the first's ([`COHERENT_SPREAD`]: a bundle of
//!   parallel rays, the neighbours of a scan line) and whose directions share their signs traverse
//!   the hierarchy once together. A node is loaded once for the packet; an interval slab test of
//!   the whole packet ([`slabs_span`], bounds on [`slabs`]' own f32 values for any of its rays)
//!   decides which inner children it enters and orders them; at a leaf each ray makes its own slab
//!   test ([`slabs_lanes`], lane by lane [`slabs`]) and its own triangle tests, and keeps its own
//!   best hit and `far32`. Both walks are conservative, so each ray gets the least (t, triangle)
//!   of its own walk, bit for bit, whatever the packet, the task split or the threads; other
//!   packets (incoherent rays) and the scanner's single rays ([`RayIndex::cast_on`]) take the
//!   single walk. On 1 M rays of a scan in scan order it cut the CPU time per ray by ~30 %, on a
//!   bundle by ~10 % (`benchmarks/README.md`): the per-ray setup, the float64 triangle tests and
//!   the outputs are left, not the node loads.
//! - The normal of a hit is taken from the packet the walk has just read ([`RayIndex::cast_many_into`]).
//!
//! Rays with a direction component exactly zero (or so small or large that f32 cannot bound the
//! slab distances) take [`Bvh::cast`], the float64 binary walk. Units: those of the mesh; `t` in
//! units of `|d|`.
//!
//! [`ray_triangle`]: crate::geom::ray::ray_triangle

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::ray::ray_triangles;
use crate::geom::V3;
use crate::mesh::bvh::{Bvh, Hit};
use crate::mesh::unit_normal;
use crate::mesh::wide::{depth, widen_about, Wide, W};

/// Deepest hierarchy the fixed traversal stack holds.
const MAX_DEPTH: usize = 64;
/// Entries of the traversal stack: three pushed a level at most.
const STACK: usize = (W - 1) * MAX_DEPTH + 1;
/// Rays cast per parallel task.
const TASK_RAYS: usize = 2048;
/// Below this many rays each ray may be a task of its own (a balanced split of a few slow rays).
const SMALL_BATCH: usize = 4096;
/// Relative bound on the rounding of an f32 slab distance and of its widening (2⁻²¹: eight f32
/// half-ulps; the distance takes three roundings, the widening two).
const GAMMA: f32 = 1.0 / (1u32 << 21) as f32;
/// Largest slab distance (units of `|d|`) a ray may reach for the f32 test, far below f32's overflow.
const REACH_MAX: f64 = 1e30;
/// Rays of a packet walk ([`RayIndex::walk_packet`]): consecutive rays of a batch, one walk.
const K: usize = 16;
/// A packet is walked together when each of its rays stays near its first: the origin within this
/// share of the mesh's radius (largest coordinate), the direction within this angle (rad, as its
/// sine): a bundle of parallel rays, the neighbours of a scan line.
const COHERENT_SPREAD: f64 = 1.0 / 16.0;

/// An f32 ≥ `x` (≥ 0 or +inf), within two f32 steps: without the branches of an exact rounding.
#[inline(always)]
fn f32_above(x: f64) -> f32 {
    // nearest rounding is off by at most half a step; the product and the floor cover it and
    // their own rounding, the floor also a subnormal x
    (x as f32) * (1.0 + 2.0 * f32::EPSILON) + f32::MIN_POSITIVE
}

/// The triangles of (part of) a leaf: up to four, corners lane-major (corner, axis, lane), float64
/// as in the mesh; a leaf of fewer fills its lanes with copies of its last triangle (the same
/// answer twice).
#[derive(Clone, Copy, Debug)]
struct Packet {
    corner: [[[f64; W]; 3]; 3],
    id: [u32; W],
}

/// The hierarchy of a [`Bvh`] prepared for generic ray casting.
#[derive(Clone, Debug)]
pub struct RayIndex {
    /// Boxes relative to `centre`; a leaf child's `child` is its first packet, `count` the
    /// number of its packets.
    nodes: Vec<Wide>,
    packets: Vec<Packet>,
    /// Centre of the mesh's box and the largest coordinate distance from it of any box corner (mesh
    /// units).
    centre: V3,
    radius: f64,
}

/// The traversal stack of a walk ([`RayIndex::cast_on`]): made once by a thread that casts many
/// rays one at a time, and reused by each.
#[derive(Clone, Debug)]
pub struct RayStack(Vec<(u32, f32)>);

impl RayStack {
    pub fn new() -> Self {
        RayStack(vec![(0, 0.0); STACK])
    }
}

impl Default for RayStack {
    fn default() -> Self {
        Self::new()
    }
}

/// A walk's answer: the hit, and its lane among the packets' (`packet · W + lane`), [`NO_SLOT`]
/// for a ray cast by [`Bvh::cast`].
#[derive(Clone, Copy, Debug)]
struct Found {
    hit: Hit,
    slot: u32,
}

/// [`Found::slot`] of a hit not found in a packet.
const NO_SLOT: u32 = u32::MAX;

/// A ray for the f32 slab test: origin relative to the centre and inverse direction rounded to
/// f32, which of each axis' slab planes is the near one, and `eps[a]`, a bound (units of `|d|`) on
/// the error that the origin's rounding (and float64 rounding relative to the scene's size) puts
/// in an f32 slab distance of axis `a`.
#[derive(Clone, Copy, Debug)]
struct RayF32 {
    o: [f32; 3],
    inv: [f32; 3],
    neg: [bool; 3],
    eps: [f32; 3],
}

/// The rays of a packet for the f32 slab test, lane-major ([`RayF32`]'s fields, `far32` the f32
/// bound of each ray's best hit so far; −inf for a lane not walked, so that it never enters).
#[derive(Clone, Copy, Debug)]
struct Lanes {
    o: [[f32; K]; 3],
    inv: [[f32; K]; 3],
    eps: [[f32; K]; 3],
    far32: [f32; K],
}

/// The traversal stacks of the casts of a task: the single walk's, and the packet walk's entries
/// (node, mask of the rays that entered it, their least entry distance).
struct Stacks {
    single: Vec<(u32, f32)>,
    packet: Vec<(u32, u32, f32)>,
}

impl Stacks {
    fn new() -> Self {
        Stacks { single: vec![(0, 0.0); STACK], packet: vec![(0, 0, 0.0); STACK] }
    }
}

impl RayIndex {
    pub fn new(bvh: &Bvh) -> Result<Self, CoreError> {
        let root = &bvh.nodes[0];
        let centre: V3 = std::array::from_fn(|a| 0.5 * (root.bmin[a] + root.bmax[a]));
        let radius = (0..3).map(|a| (root.bmax[a] - centre[a]).max(centre[a] - root.bmin[a])).fold(0.0, f64::max);
        let mut nodes = widen_about(&bvh.nodes, centre);
        if depth(&nodes, 0) > MAX_DEPTH {
            return Err(CoreError::invalid(
                "mesh",
                format!("bounding-volume hierarchy deeper than {MAX_DEPTH} levels"),
            ));
        }
        // Each binary leaf as packets of four, in node order; `first[s]`: the first packet of the
        // leaf starting at slot `s` of `bvh.order`.
        let mut packets = Vec::with_capacity(bvh.order.len() / 2 + 1);
        let mut first = vec![0u32; bvh.order.len()];
        for leaf in bvh.nodes.iter().filter(|n| n.count > 0) {
            let s0 = leaf.first_or_right as usize;
            let ids = &bvh.order[s0..s0 + leaf.count as usize];
            first[s0] = packets.len() as u32;
            for part in ids.chunks(W) {
                let id: [u32; W] = std::array::from_fn(|i| part[i.min(part.len() - 1)]);
                let tri = id.map(|t| bvh.mesh.corners(t as usize));
                let corner = std::array::from_fn(|c| std::array::from_fn(|a| std::array::from_fn(|i| tri[i][c][a])));
                packets.push(Packet { corner, id });
            }
        }
        if packets.len() as u64 * W as u64 >= NO_SLOT as u64 {
            return Err(CoreError::invalid("mesh", "too many leaf packets for the ray index"));
        }
        for node in &mut nodes {
            for k in 0..W {
                if node.count[k] > 0 {
                    node.count[k] = node.count[k].div_ceil(W as u32);
                    node.child[k] = first[node.child[k] as usize];
                }
            }
        }
        Ok(RayIndex { nodes, packets, centre, radius })
    }

    pub fn nbytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Wide>() + self.packets.len() * std::mem::size_of::<Packet>()
    }

    /// Nearest hit of `o + t d` with `0 < t < t_max` (`bvh`: the hierarchy this index was made
    /// from, for rays with a zero direction component); the same answer as [`Bvh::cast`] but for
    /// rays within rounding of a box face. (It allocates a traversal stack: a caller casting ray
    /// after ray takes [`RayIndex::cast_on`].)
    pub fn cast(&self, bvh: &Bvh, o: V3, d: V3, t_max: f64) -> Option<Hit> {
        self.cast_on(bvh, o, d, t_max, &mut RayStack::new())
    }

    /// [`RayIndex::cast`] on the caller's traversal stack, reused from ray to ray (one per
    /// thread): no allocation per ray.
    #[inline]
    pub fn cast_on(&self, bvh: &Bvh, o: V3, d: V3, t_max: f64, stack: &mut RayStack) -> Option<Hit> {
        self.cast_with(bvh, o, d, t_max, &mut stack.0).map(|f| f.hit)
    }

    /// The ray prepared for the f32 slab test, `None` when f32 cannot bound its slab distances
    /// (a direction component zero, or its inverse beyond 10^±30, or a slab distance that could
    /// reach [`REACH_MAX`]).
    #[inline]
    fn ray_f32(&self, o: V3, d: V3) -> Option<RayF32> {
        let mut r = RayF32 { o: [0.0; 3], inv: [0.0; 3], neg: [false; 3], eps: [0.0; 3] };
        for a in 0..3 {
            let inv = 1.0 / d[a];
            let s = o[a] - self.centre[a];
            let reach = (s.abs() + self.radius) * inv.abs();
            if !(inv.abs() >= 1e-30 && reach <= REACH_MAX) {
                return None;
            }
            r.o[a] = s as f32;
            r.inv[a] = inv as f32;
            r.neg[a] = inv < 0.0;
            // the origin's rounding to f32, and float64's (of `s`, of the hit's t) well covered;
            // four f32 half-ulps more for the rounding of its own addition in `slabs`; and an
            // absolute floor for f32 products in the subnormal range
            let eps = ((s - r.o[a] as f64).abs() + (s.abs() + self.radius) * 2f64.powi(-40)) * inv.abs();
            r.eps[a] = f32_above(eps * (1.0 + 2f64.powi(-20)) + 1e-37);
        }
        Some(r)
    }

    /// [`RayIndex::cast`] with the traversal stack given (reused across the rays of a task).
    #[inline]
    fn cast_with(&self, bvh: &Bvh, o: V3, d: V3, t_max: f64, stack: &mut [(u32, f32)]) -> Option<Found> {
        let Some(r) = self.ray_f32(o, d) else {
            return bvh.cast(o, d, 0.0, t_max).map(|hit| Found { hit, slot: NO_SLOT });
        };
        let mut best: Option<Hit> = None;
        let mut slot = NO_SLOT;
        let mut t_far = t_max;
        // t_far rounded up to f32: the bound of the f32 box tests
        let mut far32 = f32_above(t_far);
        let mut sp = 0usize;
        let mut cur = 0u32;
        loop {
            let node = &self.nodes[cur as usize];
            let (entry, enters) = slabs(node, &r, far32);
            let leaves = (0..W).fold(0u32, |m, k| m | u32::from(node.count[k] > 0) << k);
            // Leaves now (they may bring the best hit nearer)...
            let mut mask = enters & leaves;
            while mask != 0 {
                let k = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let p0 = node.child[k] as usize;
                let p1 = (p0 + node.count[k] as usize).min(self.packets.len());
                for (p_index, p) in (p0..p1).zip(&self.packets[p0..p1]) {
                    let ts = ray_triangles(o, d, &p.corner);
                    // (most packets miss in every lane: one test for them)
                    if ts.iter().fold(f64::INFINITY, |m, &t| if t < m { t } else { m }) > t_far {
                        continue;
                    }
                    for (lane, (&t, &tri)) in ts.iter().zip(&p.id).enumerate() {
                        // `<=` bound so that an exact tie can still win on a lower index.
                        if t < t_far || (t == t_far && best.is_some_and(|h| tri < h.triangle)) {
                            t_far = t;
                            best = Some(Hit { t, triangle: tri });
                            slot = (p_index * W + lane) as u32;
                        }
                    }
                }
                far32 = f32_above(t_far);
            }
            // ... then the inner children entered before the best hit: the nearest next, the others
            // pushed farthest first.
            let mut mask = enters & !leaves;
            if mask != 0 {
                let mut inner = [(0u32, 0.0f32); W];
                let mut n_inner = 0;
                while mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    if entry[k] <= far32 {
                        inner[n_inner] = (node.child[k], entry[k]);
                        n_inner += 1;
                    }
                }
                if n_inner > 0 {
                    cur = push_farther(&mut inner[..n_inner], |e| e.1, stack, &mut sp).0;
                    continue;
                }
            }
            // Else the nearest pushed node still entered before the best hit.
            loop {
                if sp == 0 {
                    return best.map(|hit| Found { hit, slot });
                }
                sp -= 1;
                let (next, t0) = stack[sp];
                if t0 <= far32 {
                    cur = next;
                    break;
                }
            }
        }
    }
    /// Whether the rays of a packet (at most [`K`]) are coherent enough for one walk: each within
    /// [`COHERENT_SPREAD`] of the first (see there).
    fn coherent(&self, o: &[V3], d: &[V3]) -> bool {
        let (o0, d0) = (o[0], d[0]);
        let dd0 = d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2];
        let (limit, s2) = (self.radius * COHERENT_SPREAD, COHERENT_SPREAD * COHERENT_SPREAD);
        // (a NaN fails: such rays are refused before, but never walked together)
        o.iter().zip(d).skip(1).all(|(o, d)| {
            let so = (0..3).fold(0.0f64, |m, a| m.max((o[a] - o0[a]).abs()));
            let c = [d[1] * d0[2] - d[2] * d0[1], d[2] * d0[0] - d[0] * d0[2], d[0] * d0[1] - d[1] * d0[0]];
            let (cc, dot) = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2], d[0] * d0[0] + d[1] * d0[1] + d[2] * d0[2]);
            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            so <= limit && dot > 0.0 && cc <= s2 * dd * dd0
        })
    }

    /// The answers of up to [`K`] consecutive rays into `out`: one packet walk when they are
    /// coherent ([`RayIndex::coherent`]), else each ray's own walk. The same answers either way.
    #[inline]
    fn cast_group(&self, bvh: &Bvh, o: &[V3], d: &[V3], t_max: f64, stacks: &mut Stacks, out: &mut [Option<Found>]) {
        if o.len() > 1 && self.coherent(o, d) {
            self.walk_packet(bvh, o, d, t_max, stacks, out);
        } else {
            for ((&o, &d), f) in o.iter().zip(d).zip(out.iter_mut()) {
                *f = self.cast_with(bvh, o, d, t_max, &mut stacks.single);
            }
        }
    }

    /// The walk of up to [`K`] rays together (`o`, `d` and `out` of one length): each node is
    /// loaded once for the packet and its four child boxes tested against every ray that entered
    /// it (the f32 slab test of [`slabs`] lane by lane, the same arithmetic); a child is entered
    /// by the rays that may meet it before their own best hit, leaf packets are tested against
    /// each of those rays ([`ray_triangles`], the same tie rule). Children are walked nearest
    /// first by the least entry distance of their rays; a popped node keeps the rays whose best
    /// hit is not nearer than that distance. Rays the f32 test cannot bound take [`Bvh::cast`],
    /// rays of other direction signs than the first walked ray their own walk. Every answer is
    /// that of [`RayIndex::cast_with`]: both walks are conservative (a box a ray meets before its
    /// best hit so far is always entered), so each finds the least (t, triangle) of its ray.
    fn walk_packet(&self, bvh: &Bvh, o: &[V3], d: &[V3], t_max: f64, stacks: &mut Stacks, out: &mut [Option<Found>]) {
        let n = o.len().min(d.len()).min(out.len()).min(K);
        let mut lanes =
            Lanes { o: [[0.0; K]; 3], inv: [[1.0; K]; 3], eps: [[0.0; K]; 3], far32: [f32::NEG_INFINITY; K] };
        let mut signs = None;
        let mut active = 0u32;
        for i in 0..n {
            // (the signs of `inv`, from `d`: `inv` of a zero `d` is refused)
            let sign = u8::from(d[i][0] < 0.0) | u8::from(d[i][1] < 0.0) << 1 | u8::from(d[i][2] < 0.0) << 2;
            match self.ray_f32(o[i], d[i]) {
                Some(r) if signs.is_none_or(|s| s == sign) => {
                    signs = Some(sign);
                    for a in 0..3 {
                        (lanes.o[a][i], lanes.inv[a][i], lanes.eps[a][i]) = (r.o[a], r.inv[a], r.eps[a]);
                    }
                    lanes.far32[i] = f32_above(t_max);
                    active |= 1 << i;
                }
                // (recast alone: the f32 test again, or Bvh::cast)
                _ => out[i] = self.cast_with(bvh, o[i], d[i], t_max, &mut stacks.single),
            }
        }
        // (`RayF32::neg` of the walked rays, not read back from them: a stall on its bytes)
        let Some(signs) = signs else { return };
        let neg = [signs & 1 != 0, signs & 2 != 0, signs & 4 != 0];
        let span = Span::of(&lanes, active);
        let mut best: [Option<Hit>; K] = [None; K];
        let mut slot = [NO_SLOT; K];
        let mut t_far = [t_max; K];
        let stack = &mut stacks.packet;
        let mut sp = 0usize;
        let (mut cur, mut rays) = (0u32, active);
        loop {
            let node = &self.nodes[cur as usize];
            let (entry, enters) = slabs_span(node, &span, neg, far_max(&lanes.far32));
            // Leaves now, tested ray by ray (each ray's own slab test, then its triangles)...
            for k in 0..W {
                if node.count[k] == 0 || enters >> k & 1 == 0 {
                    continue;
                }
                let mut mask = slabs_lanes(node, k, &lanes, neg) & rays;
                if mask == 0 {
                    continue;
                }
                let p0 = node.child[k] as usize;
                let p1 = (p0 + node.count[k] as usize).min(self.packets.len());
                for (p_index, p) in (p0..p1).zip(&self.packets[p0..p1]) {
                    let mut m = mask;
                    while m != 0 {
                        let i = m.trailing_zeros() as usize;
                        m &= m - 1;
                        let ts = ray_triangles(o[i], d[i], &p.corner);
                        if ts.iter().fold(f64::INFINITY, |m, &t| if t < m { t } else { m }) > t_far[i] {
                            continue;
                        }
                        for (lane, (&t, &tri)) in ts.iter().zip(&p.id).enumerate() {
                            if t < t_far[i] || (t == t_far[i] && best[i].is_some_and(|h| tri < h.triangle)) {
                                t_far[i] = t;
                                best[i] = Some(Hit { t, triangle: tri });
                                slot[i] = (p_index * W + lane) as u32;
                            }
                        }
                    }
                }
                while mask != 0 {
                    let i = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    lanes.far32[i] = f32_above(t_far[i]);
                }
            }
            // ... then the inner children the packet enters, with its rays whose best hit is not
            // nearer than the packet's entry: the nearest next, the others pushed farthest first.
            let mut inner = [(0u32, 0u32, 0.0f32); W];
            let mut n_inner = 0;
            for (k, &e) in entry.iter().enumerate() {
                if node.count[k] > 0 || enters >> k & 1 == 0 {
                    continue;
                }
                let mask = rays & below(e, &lanes.far32);
                if mask != 0 {
                    inner[n_inner] = (node.child[k], mask, e);
                    n_inner += 1;
                }
            }
            if n_inner > 0 {
                let (next, mask, _) = push_farther(&mut inner[..n_inner], |e| e.2, stack, &mut sp);
                (cur, rays) = (next, mask);
                continue;
            }
            // Else the nearest pushed node with a ray whose best hit is not nearer than its entry.
            loop {
                if sp == 0 {
                    for i in 0..n {
                        if active >> i & 1 != 0 {
                            out[i] = best[i].map(|hit| Found { hit, slot: slot[i] });
                        }
                    }
                    return;
                }
                sp -= 1;
                let (next, mask, key) = stack[sp];
                let keep = mask & below(key, &lanes.far32);
                if keep != 0 {
                    (cur, rays) = (next, keep);
                    break;
                }
            }
        }
    }

    /// Cast many rays in parallel (`origins` and `dirs` of equal length); the hits in their order.
    pub fn cast_many(&self, bvh: &Bvh, origins: &[V3], dirs: &[V3], t_max: f64) -> Vec<Option<Hit>> {
        let n = origins.len().min(dirs.len());
        let mut hits = vec![None; n];
        hits.par_chunks_mut(K).enumerate().with_min_len(task_packets(n)).for_each_init(
            Stacks::new,
            |stacks, (c, hits)| {
                let (i0, i1) = (c * K, c * K + hits.len());
                let mut found = [None; K];
                self.cast_group(bvh, &origins[i0..i1], &dirs[i0..i1], t_max, stacks, &mut found[..hits.len()]);
                for (h, f) in hits.iter_mut().zip(found) {
                    *h = f.map(|f| f.hit);
                }
            },
        );
        hits
    }

    /// [`RayIndex::cast_many`] with the unit normal of each triangle hit, written into arrays of
    /// the rays' length: `t[i]` (`inf` on a miss), `triangle[i]` (−1) and `normal[i]` (zero). The
    /// normal is [`Mesh::face_normal`]'s bit for bit, taken from the leaf packet the walk has just
    /// read rather than from the mesh.
    ///
    /// [`Mesh::face_normal`]: crate::mesh::Mesh::face_normal
    #[allow(clippy::too_many_arguments)]
    pub fn cast_many_into(
        &self, bvh: &Bvh, origins: &[V3], dirs: &[V3], t_max: f64, t: &mut [f64], triangle: &mut [i64],
        normal: &mut [V3],
    ) {
        let n = origins.len().min(dirs.len()).min(t.len()).min(triangle.len()).min(normal.len());
        let outs = t[..n].par_chunks_mut(K).zip(triangle[..n].par_chunks_mut(K)).zip(normal[..n].par_chunks_mut(K));
        outs.enumerate().with_min_len(task_packets(n)).for_each_init(Stacks::new, |stacks, (c, ((t, tri), nrm))| {
            let (i0, i1) = (c * K, c * K + t.len());
            let mut found = [None; K];
            self.cast_group(bvh, &origins[i0..i1], &dirs[i0..i1], t_max, stacks, &mut found[..t.len()]);
            // (the normals right after the walk, while their packets are in cache)
            for (((t, tri), nrm), f) in t.iter_mut().zip(tri.iter_mut()).zip(nrm.iter_mut()).zip(found) {
                (*t, *tri, *nrm) = match f {
                    Some(f) => (f.hit.t, f.hit.triangle as i64, self.normal(bvh, f)),
                    None => (f64::INFINITY, -1, [0.0; 3]),
                };
            }
        });
    }

    /// The unit normal of a walk's triangle hit (from its packet when it has one).
    fn normal(&self, bvh: &Bvh, f: Found) -> V3 {
        if f.slot == NO_SLOT {
            return bvh.mesh.face_normal(f.hit.triangle as usize);
        }
        let (p, lane) = (&self.packets[f.slot as usize / W], f.slot as usize % W);
        let [a, b, c] = p.corner.map(|c| [c[0][lane], c[1][lane], c[2][lane]]);
        unit_normal(a, b, c)
    }
}

/// The entered children `inner` (at least one) ordered by their entry distance `entry`, the
/// farther ones pushed on `stack` (from `sp`) farthest first; returns the nearest, walked next.
/// (An insertion sort: at most four.)
#[inline(always)]
fn push_farther<T: Copy>(inner: &mut [T], entry: impl Fn(&T) -> f32, stack: &mut [T], sp: &mut usize) -> T {
    for i in 1..inner.len() {
        let mut j = i;
        while j > 0 && entry(&inner[j]) > entry(&inner[j - 1]) {
            inner.swap(j, j - 1);
            j -= 1;
        }
    }
    let (nearest, farther) = inner.split_last().expect("at least one entered child");
    for &e in farther {
        if *sp < stack.len() {
            stack[*sp] = e;
            *sp += 1;
        }
    }
    *nearest
}

/// Packets of [`K`] rays per parallel task in a batch of `n` rays.
fn task_packets(n: usize) -> usize {
    if n < SMALL_BATCH {
        1
    } else {
        TASK_RAYS / K
    }
}

/// Refuse a batch of rays that [`RayIndex::cast_many_into`] cannot answer: a non-finite
/// coordinate of an origin or a direction, or a direction of zero length (`d · d` zero in
/// float64, so a direction whose square underflows too). One parallel pass each.
pub fn check_rays(origins: &[V3], dirs: &[V3]) -> Result<(), CoreError> {
    let finite = |p: &V3| p.iter().all(|x| x.is_finite());
    if !origins.par_iter().all(finite) {
        let bad = origins.par_iter().filter(|p| !finite(p)).count();
        return Err(CoreError::invalid("origins", format!("contains {bad} rows with NaN or inf")));
    }
    if !dirs.par_iter().all(finite) {
        let bad = dirs.par_iter().filter(|p| !finite(p)).count();
        return Err(CoreError::invalid("directions", format!("contains {bad} rows with NaN or inf")));
    }
    if dirs.par_iter().any(|d| d[0] * d[0] + d[1] * d[1] + d[2] * d[2] == 0.0) {
        return Err(CoreError::invalid("directions", "contains zero-length directions"));
    }
    Ok(())
}

/// Lower bounds on the entry distances (units of `|d|`) of ray `r` into a node's four child
/// boxes, and the mask of those it may enter before `t_far` (bit `k`: child `k`): the f32 slab
/// distances widened by their rounding bound (absolute `r.eps` per axis, relative [`GAMMA`]), so
/// that a box the ray meets in exact arithmetic, even only in a face plane, is always entered.
/// An unused child's empty box (lo = +inf, hi = −inf) gives an entry of +inf and an exit of −inf
/// or NaN: never entered.
#[inline(always)]
fn slabs(node: &Wide, r: &RayF32, t_far: f32) -> ([f32; W], u32) {
    let mut t0 = [0.0f32; W];
    let mut t1 = [t_far; W];
    for a in 0..3 {
        let (near, far) = if r.neg[a] { (&node.hi[a], &node.lo[a]) } else { (&node.lo[a], &node.hi[a]) };
        for k in 0..W {
            let tn = (near[k] - r.o[a]) * r.inv[a] - r.eps[a];
            let tf = (far[k] - r.o[a]) * r.inv[a] + r.eps[a];
            // (branch forms that compile to maxps / minps)
            t0[k] = if tn > t0[k] { tn } else { t0[k] };
            t1[k] = if tf < t1[k] { tf } else { t1[k] };
        }
    }
    let mut enters = 0;
    for k in 0..W {
        // t0 ≥ 0, so lowering it by its relative bound is a product
        t0[k] *= 1.0 - GAMMA;
        enters |= u32::from(t0[k] <= t1[k] + t1[k].abs() * GAMMA) << k;
    }
    (t0, enters)
}

/// The bounds of a packet's rays for [`slabs_span`]: per axis the least and greatest f32 origin
/// and inverse direction of its rays, and their greatest `eps`.
#[derive(Clone, Copy, Debug)]
struct Span {
    o: [[f32; 2]; 3],
    inv: [[f32; 2]; 3],
    eps: [f32; 3],
}

impl Span {
    fn of(r: &Lanes, active: u32) -> Self {
        let mut s = Span {
            o: [[f32::INFINITY, f32::NEG_INFINITY]; 3],
            inv: [[f32::INFINITY, f32::NEG_INFINITY]; 3],
            eps: [0.0; 3],
        };
        for i in (0..K).filter(|&i| active >> i & 1 != 0) {
            for a in 0..3 {
                s.o[a] = [s.o[a][0].min(r.o[a][i]), s.o[a][1].max(r.o[a][i])];
                s.inv[a] = [s.inv[a][0].min(r.inv[a][i]), s.inv[a][1].max(r.inv[a][i])];
                s.eps[a] = s.eps[a].max(r.eps[a][i]);
            }
        }
        s
    }
}

/// The greatest `far32` of the packet's rays (a bound for those in any mask).
#[inline(always)]
fn far_max(far32: &[f32; K]) -> f32 {
    far32.iter().fold(f32::NEG_INFINITY, |m, &f| if f > m { f } else { m })
}

/// The mask of the rays whose `far32` is not below `e`.
#[inline(always)]
fn below(e: f32, far32: &[f32; K]) -> u32 {
    let le: [bool; K] = std::array::from_fn(|i| e <= far32[i]);
    le.iter().enumerate().fold(0, |m, (i, &b)| m | u32::from(b) << i)
}

/// [`slabs`] for a whole packet at once: a lower bound on the entry distance of every ray of
/// `span` into each child box, and the mask of the children some ray of it may enter before `far`
/// (the greatest `far32` of its rays). Each f32 operation of [`slabs`] is monotone in its operands
/// (a difference in each, a product in each for operands of fixed sign), so the least of a
/// product over the span's intervals is at one of their four corners and every bound here is
/// that of [`slabs`]' own value for any ray of the span: a child one of them enters, the packet
/// enters, at an entry no farther than that ray's.
#[inline(always)]
fn slabs_span(node: &Wide, s: &Span, neg: [bool; 3], far: f32) -> ([f32; W], u32) {
    let mut t0 = [0.0f32; W];
    let mut t1 = [far; W];
    for (a, &neg) in neg.iter().enumerate() {
        let (near, far) = if neg { (&node.hi[a], &node.lo[a]) } else { (&node.lo[a], &node.hi[a]) };
        let ([ol, oh], [il, ih], e) = (s.o[a], s.inv[a], s.eps[a]);
        for k in 0..W {
            let (xl, xh) = (near[k] - oh, near[k] - ol);
            let (p, q, r, u) = (xl * il, xl * ih, xh * il, xh * ih);
            let pq = if p < q { p } else { q };
            let ru = if r < u { r } else { u };
            let tn = (if pq < ru { pq } else { ru }) - e;
            let (yl, yh) = (far[k] - oh, far[k] - ol);
            let (p, q, r, u) = (yl * il, yl * ih, yh * il, yh * ih);
            let pq = if p > q { p } else { q };
            let ru = if r > u { r } else { u };
            let tf = (if pq > ru { pq } else { ru }) + e;
            t0[k] = if tn > t0[k] { tn } else { t0[k] };
            t1[k] = if tf < t1[k] { tf } else { t1[k] };
        }
    }
    let mut enters = 0;
    for k in 0..W {
        t0[k] *= 1.0 - GAMMA;
        enters |= u32::from(t0[k] <= t1[k] + t1[k].abs() * GAMMA && node.used(k)) << k;
    }
    (t0, enters)
}

/// [`slabs`] of child `k` for each ray of a packet, lane by lane the same f32 operations: bit `i`
/// when ray `i` may enter it before its `far32`. `neg`: the packet's direction signs.
#[inline(always)]
fn slabs_lanes(node: &Wide, k: usize, r: &Lanes, neg: [bool; 3]) -> u32 {
    let mut t0 = [0.0f32; K];
    let mut t1 = r.far32;
    for (a, &neg) in neg.iter().enumerate() {
        let (near, far) = if neg { (node.hi[a][k], node.lo[a][k]) } else { (node.lo[a][k], node.hi[a][k]) };
        for i in 0..K {
            let tn = (near - r.o[a][i]) * r.inv[a][i] - r.eps[a][i];
            let tf = (far - r.o[a][i]) * r.inv[a][i] + r.eps[a][i];
            t0[i] = if tn > t0[i] { tn } else { t0[i] };
            t1[i] = if tf < t1[i] { tf } else { t1[i] };
        }
    }
    let mut m = 0;
    for i in 0..K {
        m |= u32::from(t0[i] * (1.0 - GAMMA) <= t1[i] + t1[i].abs() * GAMMA) << i;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{trough_shell, Mesh};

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
    fn a_reused_stack_gives_each_ray_the_answer_of_its_own() {
        // One stack for every ray, as a thread's sub-beams use it: no state carries over from one
        // walk to the next (deep walks, misses and fallbacks to the binary walk in between).
        let bvh = Bvh::build(trough_shell(300, 580, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (o, d) = rays(20_000, 7);
        let mut stack = RayStack::new();
        for i in 0..o.len() {
            let t_max = if i % 3 == 0 { 1.0 } else { f64::INFINITY };
            assert_eq!(idx.cast_on(&bvh, o[i], d[i], t_max, &mut stack), idx.cast(&bvh, o[i], d[i], t_max), "ray {i}");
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
            let best = brute_force(&bvh, o[i], d[i]);
            assert_eq!(best, wide[i], "ray {i}");
            hits += usize::from(best.is_some());
        }
        assert!(hits > 400, "{hits}");
    }

    #[test]
    fn the_normals_are_the_meshs() {
        // cast_many_into: the hits cast_many's, the normals taken from the packets Mesh::face_normal's
        // bit for bit, the misses inf / -1 / 0, on incoherent rays, a coherent bundle, a small batch, and rays of the
        // binary walk (a zero direction component).
        let bvh = Bvh::build(trough_shell(60, 100, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (o, d) = rays(20_000, 13);
        let bundle_o: Vec<V3> =
            (0..8000).map(|k| [3.0, -3.0 + 6.0 * (k % 80) as f64 / 80.0, -6.0 + 0.12 * (k / 80) as f64]).collect();
        let bundle_d = vec![[-1.0, 0.01, 0.002]; bundle_o.len()];
        for (o, d) in [(&o[..], &d[..]), (&bundle_o[..], &bundle_d[..]), (&o[..500], &d[..500])] {
            let plain = idx.cast_many(&bvh, o, d, f64::INFINITY);
            let (mut t, mut tri, mut normal) = (vec![0.0; o.len()], vec![0; o.len()], vec![[1.0; 3]; o.len()]);
            idx.cast_many_into(&bvh, o, d, f64::INFINITY, &mut t, &mut tri, &mut normal);
            let mut hits = 0;
            for i in 0..o.len() {
                match plain[i] {
                    Some(h) => {
                        assert_eq!((t[i], tri[i]), (h.t, h.triangle as i64), "ray {i}");
                        let n = bvh.mesh.face_normal(h.triangle as usize);
                        assert_eq!(normal[i].map(f64::to_bits), n.map(f64::to_bits), "ray {i}");
                        hits += 1;
                    }
                    None => assert_eq!((t[i], tri[i], normal[i]), (f64::INFINITY, -1, [0.0; 3]), "ray {i}"),
                }
            }
            assert!(hits > o.len() / 10, "{hits}");
        }
    }

    /// The nearest hit by testing every triangle (the tie rule of [`Bvh::cast`]).
    fn brute_force(bvh: &Bvh, o: V3, d: V3) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for tri in 0..bvh.mesh.triangles.len() {
            let [a, b, c] = bvh.mesh.corners(tri);
            if let Some(t) = crate::geom::ray::ray_triangle(o, d, a, b, c, 0.0, f64::INFINITY) {
                if best.is_none_or(|h| t < h.t || (t == h.t && (tri as u32) < h.triangle)) {
                    best = Some(Hit { t, triangle: tri as u32 });
                }
            }
        }
        best
    }

    #[test]
    fn rays_in_box_planes_and_nearly_axis_parallel_keep_every_hit() {
        // A flat grid (its boxes have zero thickness, their faces on the grid lines) and a shell:
        // rays in the planes of box faces (origins and directions on grid lines), through grid
        // vertices and edge midpoints, with direction components tiny (1e-25 … 1e-6), huge
        // (1e6), exactly zero, or of mixed sign. The f32 slab test must keep every box such a ray
        // meets: the hits are the brute force's exactly.
        let n = 16;
        let flat = Mesh::grid(n, n, |i, j| [i as f64 / n as f64, j as f64 / n as f64, 0.5]).unwrap();
        let shell = trough_shell(12, 20, -1.0, 1.0);
        let base = flat.vertices.len() as u32;
        let mut vertices = flat.vertices;
        vertices.extend(shell.vertices);
        let mut triangles = flat.triangles;
        triangles.extend(shell.triangles.iter().map(|t| t.map(|k| k + base)));
        let bvh = Bvh::build(Mesh::new(vertices, triangles).unwrap()).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let rng = crate::scanner::rng::Counter::new(23, 0);
        let tiny = [0.0, 1e-25, 1e-12, 1e-6, 1e6];
        let (mut o, mut d) = (Vec::new(), Vec::new());
        for k in 0..6000u64 {
            let grid = |j: u64| (rng.uniform(k, j) * (n + 1) as f64).floor() / n as f64;
            let target = match k % 3 {
                0 => [grid(0), grid(1), 0.5],
                1 => [grid(0) + 0.5 / n as f64, grid(1), 0.5],
                _ => [rng.uniform(k, 0), grid(1), 0.5],
            };
            let lift = 0.1 + rng.uniform(k, 2);
            let mut dir = [rng.uniform(k, 3) - 0.5, rng.uniform(k, 4) - 0.5, -1.0];
            // one component tiny or huge (of either sign), or the ray in the plane z = 0.5 or x = const
            let a = (k / 3 % 3) as usize;
            dir[a] = tiny[(k / 9 % 5) as usize] * if k % 2 == 0 { 1.0 } else { -1.0 };
            let p = if a == 2 {
                [target[0] - dir[0], target[1] - dir[1], 0.5]
            } else {
                [target[0] - lift * dir[0], target[1] - lift * dir[1], 0.5 + lift]
            };
            o.push(p);
            d.push([dir[0], dir[1], if a == 2 { dir[2] } else { -lift }]);
        }
        let wide = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let mut hits = 0;
        for i in 0..o.len() {
            assert_eq!(wide[i], brute_force(&bvh, o[i], d[i]), "ray {i}: {:?} {:?}", o[i], d[i]);
            assert_eq!(idx.cast(&bvh, o[i], d[i], f64::INFINITY), wide[i], "ray {i}");
            hits += usize::from(wide[i].is_some());
        }
        assert!(hits > 2000, "{hits}");
    }

    #[test]
    fn rays_that_cannot_be_cast_are_refused() {
        let ok = vec![[0.0, 1.0, 2.0]; 10];
        let dir = vec![[1.0, 0.0, -1e-300]; 10];
        assert!(check_rays(&ok, &dir).is_ok());
        let bad = |a: &[V3], d: &[V3]| match check_rays(a, d) {
            Err(CoreError::InvalidInput { arg, msg }) => format!("{arg}: {msg}"),
            other => panic!("{other:?}"),
        };
        let mut o = ok.clone();
        (o[3][1], o[7][0]) = (f64::NAN, f64::NEG_INFINITY);
        assert_eq!(bad(&o, &dir), "origins: contains 2 rows with NaN or inf");
        let mut d = dir.clone();
        d[9][2] = f64::INFINITY;
        assert_eq!(bad(&ok, &d), "directions: contains 1 rows with NaN or inf");
        // zero, and so small that d · d underflows to zero
        for tiny in [[0.0; 3], [1e-170, 0.0, -1e-170]] {
            let mut d = dir.clone();
            d[5] = tiny;
            assert_eq!(bad(&ok, &d), "directions: contains zero-length directions");
        }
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
        // the rays in reverse order (each task then walks other neighbours): the same answers
        let (ro, rd): (Vec<V3>, Vec<V3>) = o.iter().rev().zip(d.iter().rev()).map(|(&o, &d)| (o, d)).unzip();
        let mut reversed = idx.cast_many(&bvh, &ro, &rd, f64::INFINITY);
        reversed.reverse();
        assert_eq!(all, reversed);
        // A coherent bundle (parallel rays in scan-line order): the binary walk's hits.
        let o: Vec<V3> = (0..20_000)
            .map(|k| [3.0, -3.0 + 6.0 * (k % 200) as f64 / 200.0, -6.5 + 13.0 * (k / 200) as f64 / 100.0])
            .collect();
        let d = vec![[-1.0, 0.01, 0.002]; o.len()];
        let bundle = idx.cast_many(&bvh, &o, &d, f64::INFINITY);
        let mut hits = 0;
        for i in 0..o.len() {
            let (a, b) = (bvh.cast(o[i], d[i], 0.0, f64::INFINITY).map(|h| h.t), bundle[i].map(|h| h.t));
            assert!(a.is_some() == b.is_some() && (a.unwrap_or(0.0) - b.unwrap_or(0.0)).abs() <= 1e-9, "ray {i}");
            hits += usize::from(a.is_some());
        }
        assert!(hits > 10_000 && hits < 20_000, "{hits}");
    }

    /// Each ray's answer (t's bits, triangle, packet slot) by its own walk.
    fn single_walks(idx: &RayIndex, bvh: &Bvh, o: &[V3], d: &[V3], t_max: f64) -> Vec<Option<(u64, u32, u32)>> {
        let mut stack = vec![(0, 0.0); STACK];
        (0..o.len())
            .map(|i| {
                idx.cast_with(bvh, o[i], d[i], t_max, &mut stack).map(|f| (f.hit.t.to_bits(), f.hit.triangle, f.slot))
            })
            .collect()
    }

    /// Each ray's answer by packet walks of [`K`] consecutive rays from ray `skip` on (the rays
    /// before it one packet), whatever their coherence.
    fn packet_walks(
        idx: &RayIndex, bvh: &Bvh, o: &[V3], d: &[V3], t_max: f64, skip: usize,
    ) -> Vec<Option<(u64, u32, u32)>> {
        let mut stacks = Stacks::new();
        let mut out = vec![None; o.len()];
        let mut start = 0;
        while start < o.len() {
            let end = if start == 0 && skip > 0 { skip.min(o.len()) } else { (start + K).min(o.len()) };
            let mut found = [None; K];
            idx.walk_packet(bvh, &o[start..end], &d[start..end], t_max, &mut stacks, &mut found[..end - start]);
            for (j, f) in found[..end - start].iter().enumerate() {
                out[start + j] = f.map(|f| (f.hit.t.to_bits(), f.hit.triangle, f.slot));
            }
            start = end;
        }
        out
    }

    /// A scanner's fan: rays from one point on an angular grid, in scan-line order (`cols` a line),
    /// about +x (`sx` = 1) or −x (−1).
    fn fan(origin: V3, rows: usize, cols: usize, sx: f64) -> (Vec<V3>, Vec<V3>) {
        let mut d = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            let el = 0.6 - 1.2 * r as f64 / rows as f64;
            for c in 0..cols {
                let az = -1.0 + 2.0 * c as f64 / cols as f64;
                d.push([sx * el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]);
            }
        }
        (vec![origin; d.len()], d)
    }

    /// A bundle of parallel rays from a plane in front of the shell, in scan-line order.
    fn bundle(n: usize, line: usize, dir: V3) -> (Vec<V3>, Vec<V3>) {
        let o = (0..n)
            .map(|k| {
                [3.0, -3.0 + 6.0 * (k % line) as f64 / line as f64, -6.5 + 13.0 * (k / line) as f64 / (n / line) as f64]
            })
            .collect();
        (o, vec![dir; n])
    }

    #[test]
    fn a_packet_walk_gives_each_ray_its_own_walks_answer() {
        // Bit for bit (t, triangle and the packet lane of the normal), hits and misses, with and
        // without t_max: bundles (one with a zero direction component: every ray to Bvh::cast),
        // scanner fans (from inside the trough and from behind, direction signs changing within
        // packets), the incoherent test rays (grazing, vertex and edge rays, zero components),
        // packets shifted by a partial first one, and a partial last packet.
        let bvh = Bvh::build(trough_shell(120, 200, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let mut cases = vec![
            bundle(20_003, 200, [-1.0, 0.01, 0.002]),
            bundle(4_000, 80, [-1.0, -0.3, 0.05]),
            bundle(2_000, 40, [-1.0, 0.0, 0.002]),
            fan([0.8, 0.1, -0.5], 60, 333, -1.0),
            fan([-5.0, 0.4, -1.0], 60, 301, 1.0),
            rays(20_001, 21),
        ];
        // grid vertices and edge midpoints along a scan line of a bundle (exact ties between triangles)
        let (mut o, d) = bundle(4_000, 100, [-1.0, 0.0125, 0.001]);
        for (k, p) in o.iter_mut().enumerate() {
            let y = -2.885 + 5.77 * (k % 100 + 100) as f64 / 300.0 * 0.5;
            p[1] = y + 3.0 * 0.0125;
            p[2] = -6.0 + 12.0 * (k / 100) as f64 / 200.0;
        }
        cases.push((o, d));
        for (c, (o, d)) in cases.iter().enumerate() {
            for t_max in [f64::INFINITY, 3.5] {
                let want = single_walks(&idx, &bvh, o, d, t_max);
                let hits = want.iter().filter(|h| h.is_some()).count();
                assert!(hits > o.len() / 20 || t_max < 4.0, "case {c}: {hits}");
                for skip in [0, 3] {
                    let got = packet_walks(&idx, &bvh, o, d, t_max, skip);
                    for i in 0..o.len() {
                        assert_eq!(
                            got[i], want[i],
                            "case {c}, t_max {t_max}, skip {skip}, ray {i}: {:?} {:?}",
                            o[i], d[i]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn packets_with_rays_of_the_binary_walk_and_other_signs() {
        // Packets of a bundle where some rays have a zero direction component (Bvh::cast) or a
        // direction of other signs (their own walk), at every lane: the single walks' answers.
        let bvh = Bvh::build(trough_shell(60, 100, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (o, mut d) = bundle(8_000, 80, [-1.0, 0.01, 0.002]);
        for (i, d) in d.iter_mut().enumerate() {
            match (i * 7 + i / K) % 11 {
                0 => d[2] = 0.0,
                1 => d[1] = -0.01,
                2 => *d = [-1.0, 1e-31, 0.002],
                _ => {}
            }
        }
        let want = single_walks(&idx, &bvh, &o, &d, f64::INFINITY);
        assert!(want.iter().filter(|h| h.is_some_and(|h| h.2 == NO_SLOT)).count() > 100);
        for skip in [0, 1, 5] {
            assert_eq!(packet_walks(&idx, &bvh, &o, &d, f64::INFINITY, skip), want, "skip {skip}");
        }
        // packets of one ray, and a whole packet of rays the f32 test cannot take
        let flat = vec![[-1.0, 0.0, 0.002]; 9];
        assert_eq!(
            packet_walks(&idx, &bvh, &o[..9], &flat, f64::INFINITY, 1),
            single_walks(&idx, &bvh, &o[..9], &flat, f64::INFINITY)
        );
    }

    #[test]
    fn batches_take_packets_where_coherent_and_answer_alike_on_any_split() {
        // cast_many / cast_many_into on bundles and fans (packet walks), incoherent rays (single
        // walks) and a mix of them: each ray the single walk's answer, on one thread or all, and
        // with the batch cut at another offset (other packets, other tasks).
        let bvh = Bvh::build(trough_shell(60, 100, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (bo, bd) = bundle(12_000, 400, [-1.0, 0.01, 0.002]);
        let (fo, fd) = fan([-5.0, 0.4, -1.0], 20, 1000, 1.0);
        let (ro, rd) = rays(6_000, 4);
        // (all but the packets across the end of a line of the bundle)
        assert!(bo.chunks(K).zip(bd.chunks(K)).filter(|(o, d)| idx.coherent(o, d)).count() > bo.len() / K * 8 / 10);
        assert!(fo.chunks(K).zip(fd.chunks(K)).filter(|(o, d)| idx.coherent(o, d)).count() > fo.len() / K * 9 / 10);
        assert!(ro.chunks(K).zip(rd.chunks(K)).filter(|(o, d)| idx.coherent(o, d)).count() < 10);
        let mut mo = [&bo[..4001], &ro[..], &fo[..], &bo[4001..]].concat();
        let mut md = [&bd[..4001], &rd[..], &fd[..], &bd[4001..]].concat();
        mo.truncate(mo.len() - 5);
        md.truncate(mo.len());
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        for (o, d) in [(&bo, &bd), (&fo, &fd), (&ro, &rd), (&mo, &md)] {
            let want: Vec<Option<Hit>> = single_walks(&idx, &bvh, o, d, f64::INFINITY)
                .iter()
                .map(|h| h.map(|(t, triangle, _)| Hit { t: f64::from_bits(t), triangle }))
                .collect();
            assert_eq!(idx.cast_many(&bvh, o, d, f64::INFINITY), want);
            assert_eq!(one.install(|| idx.cast_many(&bvh, o, d, f64::INFINITY)), want);
            assert_eq!(idx.cast_many(&bvh, &o[3..], &d[3..], f64::INFINITY), want[3..]);
            assert_eq!(idx.cast_many(&bvh, &o[..3000], &d[..3000], f64::INFINITY), want[..3000]);
            let n = o.len() - 3;
            let (mut t, mut tri, mut normal) = (vec![0.0; n], vec![0; n], vec![[0.0; 3]; n]);
            one.install(|| idx.cast_many_into(&bvh, &o[3..], &d[3..], f64::INFINITY, &mut t, &mut tri, &mut normal));
            for i in 0..n {
                let h = want[i + 3];
                assert_eq!(
                    (t[i].to_bits(), tri[i]),
                    h.map_or((f64::INFINITY.to_bits(), -1), |h| (h.t.to_bits(), h.triangle as i64))
                );
                let nrm = h.map_or([0.0; 3], |h| bvh.mesh.face_normal(h.triangle as usize));
                assert_eq!(normal[i].map(f64::to_bits), nrm.map(f64::to_bits), "ray {i}");
            }
        }
    }

    #[test]
    #[ignore]
    fn time_packet_walk_against_single_walk() {
        // cargo test --release -p troughscan-core --lib time_packet -- --ignored --nocapture
        let bvh = Bvh::build(trough_shell(300, 580, -6.0, 6.0)).unwrap();
        let idx = RayIndex::new(&bvh).unwrap();
        let (bo, bd) = bundle(200_000, 400, [-1.0, 0.01, 0.002]);
        let (fo, fd) = fan([-5.0, 0.4, -1.0], 200, 1000, 1.0);
        let (ro, rd) = rays(2_000, 4);
        for round in 0..3 {
            // (the packet walk on incoherent rays: a few, it enters nearly every node)
            for (name, o, d) in
                [("bundle", &bo, &bd), ("fan", &fo, &fd), ("incoherent", &ro[..2000].to_vec(), &rd[..2000].to_vec())]
            {
                let t0 = std::time::Instant::now();
                let a = single_walks(&idx, &bvh, o, d, f64::INFINITY);
                let t1 = t0.elapsed().as_secs_f64() / o.len() as f64 * 1e9;
                let t0 = std::time::Instant::now();
                let b = packet_walks(&idx, &bvh, o, d, f64::INFINITY, 0);
                let t2 = t0.elapsed().as_secs_f64() / o.len() as f64 * 1e9;
                assert_eq!(a, b);
                println!("round {round} {name:10} single {t1:6.1} ns/ray  packet {t2:6.1} ns/ray");
            }
        }
    }
}
