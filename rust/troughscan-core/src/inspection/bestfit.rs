//! Rigid best-fit of a point cloud to a reference mesh: the transform `T_reference_cloud` that
//! minimises the RMS point-to-surface distance of the points within a gate (the step PolyWorks
//! IMInspect runs in Guidi et al. 2020, §4.1.1: ±20 cm, all points, iterate to convergence).
//!
//! Each iteration pairs every point with its closest point on the mesh and takes one Gauss–Newton
//! step of the point-to-surface distance, linearised as point-to-plane: the residual is the signed
//! distance `r`, its gradient the unit direction from the closest point (the face normal when the
//! closest point is inside a face). The rotation is parametrised about the centroid `c0` of the
//! initially placed cloud and scaled by its RMS radius `L`, so all six unknowns are lengths and the
//! 6×6 normal matrix is well scaled.
//!
//! **What changes little is not recomputed.** After the first step the points move by millimetres,
//! and the closest triangle of almost every point is the one it had or a neighbour. So the
//! iterations in between walk the surface from each point's last triangle across the edge or
//! vertex its closest point falls on ([`ClosestIndex::walk`]) instead of searching the hierarchy.
//! A walk finds the nearest point of one smooth patch; where another sheet is near (the two faces
//! of a crease at a rib, a fold) the walked triangle's precomputed *competitors* are checked too,
//! which makes the walked correspondence exact for every point closer to the surface than half
//! the competitor radius (3 cm); farther points get an exact search.
//! An exact search (started from the point's last triangle walked to its patch's nearest, which
//! bounds it tightly) is made at the first iteration, whenever the cloud moved by more than
//! [`EXACT_MOVE`], and always before convergence is declared: the fit has converged only when a
//! step computed from exact correspondences is below the tolerance, and the reported transform and
//! deviations are those of that exact pass.
//!
//! **Coarse to fine.** With `coarse_stride = k > 1` the iterations first pair every k-th point
//! along the Morton curve (an even subsample) until a step is below `coarse_tolerance`; then every
//! point, each walking from the triangle of the subsample point before it on the curve (a few
//! millimetres away), so the fit of every point starts without a search. The convergence rule
//! above is the fit of every point's.
//!
//! **Acceleration.** Along a weakly held direction (the slide along the trough, the rotation about
//! a line parallel to it traded against a shift) the Gauss–Newton steps shrink geometrically, by
//! about a third per step. When a step repeats the previous one's direction, Aitken's Δ²
//! extrapolation takes the rest of the series at once; the fixed point is unchanged.
//!
//! **Trimming.** With `trim_sigma > 0` the fit keeps, from the first pass on, only the points
//! within `trim_sigma` robust σ (from the median |r| of the previous pass, by a fixed-bin
//! histogram so that it is deterministic): room points and outliers inside the gate cannot pull the
//! alignment. `trim_sigma = 0` is the paper's plain least squares over the gate.
//!
//! **Weak directions.** A trough is nearly invariant to sliding along its length, and a small
//! rotation about a z-parallel axis trades off with a vertical shift. The normal matrix is
//! diagonalised at every step; directions whose eigenvalue is below `min_eigenvalue_ratio` of the
//! largest are not moved (the step is the minimum-norm solution in the others) and are reported.
//!
//! **Determinism.** Points are processed in a fixed Morton order, in fixed chunks whose partial
//! sums are added in chunk order: results do not depend on the number of threads.

use nalgebra::Vector6;
use rayon::prelude::*;

use crate::error::{CoreError, Stopped};
use crate::geom::lsq::Lsq6;
use crate::geom::morton::morton_order;
use crate::geom::rigid::{orthonormalise, rodrigues};
use crate::geom::{add, cross, dot, norm, scale, sub, Rigid, V3};
use crate::mesh::closest::{ClosestHit, ClosestIndex, COMPETITOR_RADIUS};

/// Points per chunk of the reduction (fixed, for thread-count independence).
const CHUNK: usize = 8192;
/// A step that may move a point by more than this (m) is followed by an exact search.
pub const EXACT_MOVE: f64 = 0.05;
/// Aitken's extrapolation needs a step within this cosine of the previous one's direction...
const AITKEN_COS: f64 = 0.9;
/// ...that shrank by less than this rate (the extrapolation multiplies it by at most 5).
const AITKEN_MAX_RATE: f64 = 0.8;
/// Steps of the walk from a point's last triangle before its exact search.
const HINT_WALK_STEPS: usize = 4;
/// Steps of the surface walk per point and iteration.
const WALK_STEPS: usize = 16;

/// Parameters of [`BestFit`].
#[derive(Clone, Copy, Debug)]
pub struct BestFitParams {
    /// Only points whose |signed distance| ≤ gate take part (m). The paper: 0.20.
    pub gate: f64,
    /// Stop after this many iterations (not converged).
    pub max_iterations: usize,
    /// Converged when a step moves no point of the cloud's RMS sphere by more than this (m).
    pub tolerance: f64,
    /// Leave out points whose closest point lies on the open boundary of the surface.
    pub exclude_boundary: bool,
    /// Directions with eigenvalue ≤ this fraction of the largest are held fixed.
    pub min_eigenvalue_ratio: f64,
    /// Trim: fit only the points within `trim_sigma` robust σ (1.4826 × median |r| of the points
    /// within the gate, from the previous pass; never below [`MIN_TRIM`]); 0 = every point within
    /// the gate (plain least squares, the paper's setting, right for a cloud of the collector
    /// alone).
    pub trim_sigma: f64,
    /// Coarse-to-fine: first fit every `coarse_stride`-th point of the Morton-ordered cloud (an
    /// even subsample) until a step is below `coarse_tolerance` (or `max_iterations` of them),
    /// then every point, from the subsample's pose and correspondences. 1: no coarse stage.
    pub coarse_stride: usize,
    /// Step (m) below which the coarse stage hands over to the fit of every point.
    pub coarse_tolerance: f64,
}

/// Smallest trimming threshold (m).
pub const MIN_TRIM: f64 = 1e-3;
/// Bins of the |residual| histogram over [0, gate] that gives the robust σ.
const BINS: usize = 4096;

impl Default for BestFitParams {
    fn default() -> Self {
        BestFitParams {
            gate: 0.20,
            max_iterations: 200,
            tolerance: 1e-6,
            exclude_boundary: true,
            min_eigenvalue_ratio: 1e-9,
            trim_sigma: 0.0,
            coarse_stride: 1,
            coarse_tolerance: 1e-4,
        }
    }
}

/// What one iteration saw (at the transform it started from).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iteration {
    /// Points that took part.
    pub inliers: usize,
    /// RMS and mean of their signed distances (m).
    pub rms: f64,
    pub mean: f64,
    /// Points within the gate (the fit used `inliers` of them, after trimming).
    pub in_gate: usize,
    /// Trimming threshold this iteration used (m; the gate when not trimming).
    pub threshold: f64,
    /// Length of the step taken (m, in the scaled parameters: `|(L ω, t)|`).
    pub step: f64,
    /// Correspondences came from an exact search (else from the surface walk).
    pub exact: bool,
    /// Number of directions held fixed at this step.
    pub fixed: usize,
}

/// One chunk's share of a pass: its sums, new hints, exact results (if exact) and |r| histogram.
type ChunkPass = (Lsq6, Vec<u32>, Vec<PointResult>, Vec<u64>);

/// The state of a best-fit run: call [`BestFit::iterate`] until it returns `false`.
pub struct BestFit<'a> {
    index: &'a ClosestIndex,
    params: BestFitParams,
    /// The points fitted now, in Morton order (cloud frame): the coarse subsample during the
    /// coarse stage, then every point.
    points: Vec<V3>,
    /// Every point (Morton order) while the coarse stage runs.
    full: Option<Vec<V3>>,
    order: Vec<u32>,
    /// Each point's last triangle (u32::MAX: none within the gate at the last exact search).
    hint: Vec<u32>,
    /// The current `T_reference_cloud`.
    pose: Rigid,
    c0: V3,
    radius: f64,
    max_radius: f64,
    exact_next: bool,
    /// The last step taken as computed (not extrapolated), for [`Self::accelerated`].
    plain_step: Option<Vector6<f64>>,
    /// The index's competitor lists (CSR).
    comp_start: &'a [u32],
    comp: &'a [u32],
    /// Results of the last pass if it was exact (Morton order), else empty.
    last_exact: Vec<PointResult>,
    /// Current trimming threshold (m).
    threshold: f64,
    /// Histogram of |r| of the last pass (points within the gate).
    hist: Vec<u64>,
    pub history: Vec<Iteration>,
    /// The iterations of the coarse stage (over the subsample), before `history`.
    pub coarse_history: Vec<Iteration>,
    pub converged: bool,
    done: bool,
    /// Normal matrix of the last exact pass, scaled parameters (L ω, t).
    pub normal_matrix: [[f64; 6]; 6],
    /// Directions held fixed at the last step (rows, scaled parameters).
    pub fixed_directions: Vec<[f64; 6]>,
}

/// One point's closest point at the final transform, compactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointResult {
    /// Signed distance (m); NaN beyond the gate.
    pub signed_distance: f64,
    /// Closest triangle; `u32::MAX` beyond the gate.
    pub triangle: u32,
    /// [`crate::mesh::closest::Region`] code of the closest point.
    pub region: u8,
    pub boundary: bool,
}

impl PointResult {
    pub const NONE: PointResult =
        PointResult { signed_distance: f64::NAN, triangle: u32::MAX, region: 0, boundary: false };
    fn of(hit: &Option<ClosestHit>) -> Self {
        match hit {
            Some(h) => PointResult {
                signed_distance: h.signed_distance,
                triangle: h.triangle,
                region: h.region,
                boundary: h.boundary,
            },
            None => Self::NONE,
        }
    }
    pub fn found(&self) -> bool {
        self.triangle != u32::MAX
    }
}

/// The outcome: transform, per-point results (input order) and diagnostics.
pub struct BestFitResult {
    /// `T_reference_cloud`, 4×4 row-major.
    pub transform: [[f64; 4]; 4],
    pub converged: bool,
    pub history: Vec<Iteration>,
    /// Iterations of the coarse stage.
    pub coarse_iterations: usize,
    /// Per point, at the final transform: its closest point within the gate.
    pub points: Vec<PointResult>,
    /// Per point: took part in the final pass (within the gate, not on the boundary if excluded).
    pub inlier: Vec<bool>,
    /// Rotation centre `c0` (reference frame, m) and scale `L` (m) of the parametrisation.
    pub centre: V3,
    pub radius: f64,
    pub normal_matrix: [[f64; 6]; 6],
    pub fixed_directions: Vec<[f64; 6]>,
}

impl<'a> BestFit<'a> {
    /// Start from `init` = `T_reference_cloud` (4×4, rigid). (One function: the checks of the
    /// input, then the parametrisation's centre and scale in two fixed-chunk passes.)
    pub fn new(
        index: &'a ClosestIndex, cloud: &[V3], init: [[f64; 4]; 4], params: BestFitParams,
    ) -> Result<Self, CoreError> {
        if cloud.is_empty() {
            return Err(CoreError::invalid("cloud", "is empty"));
        }
        if cloud.len() >= u32::MAX as usize {
            return Err(CoreError::invalid("cloud", "too many points (≥ 2^32)"));
        }
        if let Some(i) = cloud.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(CoreError::invalid("cloud", format!("point {i} is not finite")));
        }
        if !(params.gate > 0.0 && params.gate.is_finite()) {
            return Err(CoreError::invalid("gate", "must be > 0 and finite"));
        }
        if !(params.tolerance > 0.0) {
            return Err(CoreError::invalid("tolerance", "must be > 0"));
        }
        if !(params.trim_sigma >= 0.0 && params.trim_sigma.is_finite()) {
            return Err(CoreError::invalid("trim_sigma", "must be ≥ 0 and finite"));
        }
        if params.coarse_stride == 0 {
            return Err(CoreError::invalid("coarse_stride", "must be ≥ 1"));
        }
        if !(params.coarse_tolerance > 0.0) {
            return Err(CoreError::invalid("coarse_tolerance", "must be > 0"));
        }
        if !(0.0..1.0).contains(&params.min_eigenvalue_ratio) {
            return Err(CoreError::invalid("min_eigenvalue_ratio", "must be in [0, 1)"));
        }
        let pose = Rigid::from_m4(&init);
        if !pose.r.iter().flatten().chain(pose.t.iter()).all(|v| v.is_finite()) {
            return Err(CoreError::invalid("init", "contains NaN or inf"));
        }
        let order = morton_order(cloud);
        let points: Vec<V3> = order.par_iter().map(|&i| cloud[i as usize]).collect();
        let mut fit = BestFit {
            index,
            params,
            points,
            full: None,
            order,
            hint: Vec::new(),
            pose,
            c0: [0.0; 3],
            radius: 1.0,
            max_radius: 0.0,
            exact_next: true,
            plain_step: None,
            comp_start: &[],
            comp: &[],
            last_exact: Vec::new(),
            threshold: params.gate,
            hist: Vec::new(),
            history: Vec::new(),
            coarse_history: Vec::new(),
            converged: false,
            done: false,
            normal_matrix: [[0.0; 6]; 6],
            fixed_directions: Vec::new(),
        };
        // Centre and scale of the parametrisation: the placed cloud's centroid and RMS radius,
        // accumulated in fixed chunks (deterministic).
        let parts: Vec<(V3, usize)> = fit
            .points
            .par_chunks(CHUNK)
            .map(|c| (c.iter().fold([0.0; 3], |s, &p| add(s, fit.apply(p))), c.len()))
            .collect();
        let n = cloud.len() as f64;
        let c0 = scale(parts.iter().fold([0.0; 3], |s, p| add(s, p.0)), 1.0 / n);
        let spread: Vec<(f64, f64)> = fit
            .points
            .par_chunks(CHUNK)
            .map(|c| {
                c.iter().fold((0.0, 0.0), |(s, m), &p| {
                    let d = sub(fit.apply(p), c0);
                    (s + dot(d, d), f64::max(m, dot(d, d)))
                })
            })
            .collect();
        let (s2, m2) = spread.iter().fold((0.0, 0.0), |(s, m), p| (s + p.0, f64::max(m, p.1)));
        let (cs, cl) = index.competitor_lists();
        fit.comp_start = cs;
        fit.comp = cl;
        fit.c0 = c0;
        fit.radius = (s2 / n).sqrt().max(1e-3);
        fit.max_radius = m2.sqrt();
        if params.coarse_stride > 1 {
            let sub = fit.points.iter().step_by(params.coarse_stride).copied().collect();
            fit.full = Some(std::mem::replace(&mut fit.points, sub));
        }
        fit.hint = vec![u32::MAX; fit.points.len()];
        Ok(fit)
    }

    #[inline(always)]
    fn apply(&self, p: V3) -> V3 {
        self.pose.apply(p)
    }

    /// The current `T_reference_cloud`.
    pub fn transform(&self) -> [[f64; 4]; 4] {
        self.pose.to_m4()
    }

    /// One iteration. Returns `Ok(true)` while more are needed.
    pub fn iterate(&mut self) -> Result<bool, CoreError> {
        if self.done {
            return Ok(false);
        }
        let exact = self.exact_next;
        let mut sums = self.accumulate(exact);
        if self.params.trim_sigma > 0.0 && self.history.is_empty() && self.coarse_history.is_empty() && sums.count > 0 {
            // The first pass only gives the scale: pair again (cheaply: the hints are exact and the
            // points have not moved) with the trimming threshold it implies.
            self.threshold = self.robust_threshold();
            sums = self.accumulate(false);
        }
        let in_gate: usize = self.hist.iter().sum::<u64>() as usize;
        let threshold = self.threshold;
        if self.params.trim_sigma > 0.0 {
            self.threshold = self.robust_threshold();
        }
        if sums.count == 0 {
            self.done = true;
            return Err(self.lost_every_point());
        }
        let (x, fixed) = sums.solve_min_norm(self.params.min_eigenvalue_ratio);
        let step = x.norm();
        let n = sums.count as f64;
        let coarse = self.full.is_some();
        let history = if coarse { &mut self.coarse_history } else { &mut self.history };
        history.push(Iteration {
            inliers: sums.count,
            in_gate,
            threshold,
            rms: (sums.sum_r2 / n).sqrt(),
            mean: sums.sum_r / n,
            step,
            exact,
            fixed: fixed.len(),
        });
        self.fixed_directions = fixed;
        if exact {
            self.normal_matrix = sums.rows();
        }
        if !coarse && exact && step < self.params.tolerance {
            self.converged = true;
            self.done = true;
            return Ok(false);
        }
        if !coarse && self.history.len() >= self.params.max_iterations {
            self.done = true;
            return Ok(false);
        }
        let x = self.accelerated(x);
        let omega = [x[0] / self.radius, x[1] / self.radius, x[2] / self.radius];
        let t = [x[3], x[4], x[5]];
        self.update(omega, t);
        let moved = norm(omega) * (self.max_radius + norm(t)) + norm(t);
        // A converged-looking step under walked correspondences must be confirmed exactly.
        self.exact_next = moved > EXACT_MOVE || step < self.params.tolerance;
        if coarse && (step < self.params.coarse_tolerance || self.coarse_history.len() >= self.params.max_iterations) {
            self.end_coarse_stage();
        }
        Ok(true)
    }

    /// Hand over from the subsample to every point: each point starts its walk from the triangle
    /// of the subsample point at or before it in Morton order (a few millimetres away).
    fn end_coarse_stage(&mut self) {
        let Some(full) = self.full.take() else { return };
        let stride = self.params.coarse_stride;
        self.hint = (0..full.len()).map(|i| self.hint[i / stride]).collect();
        self.points = full;
        self.last_exact = Vec::new();
        self.plain_step = None;
    }

    /// The step to apply for Gauss–Newton step `x` (scaled parameters): Aitken's Δ² along the
    /// step's direction when it continues the previous plain step (cosine > [`AITKEN_COS`]) and
    /// shrank by a rate ρ in (0, [`AITKEN_MAX_RATE`]): `x / (1 − ρ)`, the sum of the geometric
    /// series the iteration would take; else `x` itself, remembered for the next. The fixed point
    /// (a zero step) is unchanged.
    fn accelerated(&mut self, x: Vector6<f64>) -> Vector6<f64> {
        if let Some(prev) = self.plain_step.take() {
            let (xp, pp) = (x.dot(&prev), prev.dot(&prev));
            let rate = xp / pp;
            if xp > AITKEN_COS * (x.norm() * pp.sqrt()) && rate > 0.0 && rate < AITKEN_MAX_RATE {
                return x / (1.0 - rate);
            }
        }
        self.plain_step = Some(x);
        x
    }

    /// The error when a pass finds no point within the gate: bad input at the first pass (the
    /// initial alignment, the gate or the units are off), divergence later (the fit moved the
    /// cloud out of the gate), with the iterations run and the last iteration's fitness and RMS.
    fn lost_every_point(&self) -> CoreError {
        let gate = self.params.gate;
        let away = if self.params.exclude_boundary { " away from its open boundary" } else { "" };
        let advice = "(check the initial alignment `init`, the gate and the units)";
        let Some(last) = self.history.last().or(self.coarse_history.last()) else {
            return CoreError::invalid(
                "cloud",
                format!("no point of the cloud lies within the gate of {gate} m of the reference{away} {advice}"),
            );
        };
        CoreError::Diverged(Stopped {
            iterations: self.coarse_history.len() + self.history.len(),
            fitness: last.inliers as f64 / self.points.len() as f64,
            rmse: last.rms,
            reason: format!(
                "best-fit diverged: no point any more lies within the gate of {gate} m of the reference{away} {advice}"
            ),
        })
    }

    /// Pair every point, update its hint, and sum the normal equations.
    fn accumulate(&mut self, exact: bool) -> Lsq6 {
        let gate = self.params.gate;
        let gate2 = gate * gate;
        let excl = self.params.exclude_boundary;
        let radius = self.radius;
        let this = &*self;
        let index = this.index;
        let threshold = this.threshold;
        let binw = BINS as f64 / gate;
        let partial: Vec<ChunkPass> = this
            .points
            .par_chunks(CHUNK)
            .zip(this.hint.par_chunks(CHUNK))
            .map(|(pts, hints)| {
                let mut s = Lsq6::ZERO;
                let mut new_hints = Vec::with_capacity(pts.len());
                let mut results = Vec::with_capacity(if exact { pts.len() } else { 0 });
                let mut hist = vec![0u64; BINS];
                let mut prev = u32::MAX;
                for (&p, &h) in pts.iter().zip(hints) {
                    let q = this.apply(p);
                    let hit = if exact {
                        // Start from this point's last triangle, else its predecessor's.
                        // Its own last triangle is walked to its patch's nearest first (a tight bound);
                        // a predecessor's is only a bound.
                        if h != u32::MAX {
                            index.closest_from(q, gate, h, HINT_WALK_STEPS)
                        } else {
                            index.closest(q, gate, prev)
                        }
                    } else if h != u32::MAX {
                        this.walked(q, h).filter(|c| c.d2 <= gate2).map(|c| index.finish(q, &c))
                    } else {
                        None
                    };
                    if exact {
                        results.push(PointResult::of(&hit));
                    }
                    let hit = match hit {
                        Some(hit) => hit,
                        None => {
                            new_hints.push(if exact { u32::MAX } else { h });
                            continue;
                        }
                    };
                    new_hints.push(hit.triangle);
                    prev = hit.triangle;
                    if excl && hit.boundary {
                        continue;
                    }
                    let r = hit.signed_distance;
                    hist[((r.abs() * binw) as usize).min(BINS - 1)] += 1;
                    if r.abs() > threshold {
                        continue;
                    }
                    let n = gradient(index, &hit, q);
                    let a = cross(sub(q, this.c0), n);
                    s.add_row(&[a[0] / radius, a[1] / radius, a[2] / radius, n[0], n[1], n[2]], r, 1.0);
                    s.add_residual(r);
                }
                (s, new_hints, results, hist)
            })
            .collect();
        let mut hist = vec![0u64; BINS];
        let mut total = Lsq6::ZERO;
        let mut hints = Vec::with_capacity(self.hint.len());
        let mut results = Vec::with_capacity(if exact { self.hint.len() } else { 0 });
        for (s, h, r, hh) in partial {
            for (a, b) in hist.iter_mut().zip(&hh) {
                *a += b;
            }
            total.merge(&s);
            hints.extend(h);
            results.extend(r);
        }
        self.hint = hints;
        self.last_exact = results;
        self.hist = hist;
        total
    }

    /// k × robust σ of the last pass's |r| histogram (median by linear interpolation in its bin).
    fn robust_threshold(&self) -> f64 {
        let total: u64 = self.hist.iter().sum();
        if total == 0 {
            return self.params.gate;
        }
        let half = total as f64 / 2.0;
        let w = self.params.gate / BINS as f64;
        let mut acc = 0u64;
        let mut median = self.params.gate;
        for (b, &c) in self.hist.iter().enumerate() {
            if (acc + c) as f64 >= half && c > 0 {
                median = w * (b as f64 + (half - acc as f64) / c as f64);
                break;
            }
            acc += c;
        }
        (self.params.trim_sigma * 1.4826 * median).max(MIN_TRIM).min(self.params.gate)
    }

    /// The exact closest triangle of `q` found from hint `h` by the surface walk, the walked
    /// triangle's competitors, or (for a point far from the surface) an exact search.
    #[inline]
    fn walked(&self, q: V3, h: u32) -> Option<crate::mesh::closest::Near> {
        let mut w = self.index.walk(q, h, WALK_STEPS)?;
        if 4.0 * w.d2 > COMPETITOR_RADIUS * COMPETITOR_RADIUS {
            return Some(self.index.nearest_from(q, w, f64::INFINITY));
        }
        let t = w.id as usize;
        let mut best = w;
        for &u in &self.comp[self.comp_start[t] as usize..self.comp_start[t + 1] as usize] {
            if self.index.plane_farther(q, u, best.d2) {
                continue;
            }
            if let Some(c) = self.index.near_triangle(q, u) {
                if c.d2 < best.d2 || (c.d2 == best.d2 && c.id < best.id) {
                    best = c;
                }
            }
        }
        if best.id != w.id {
            // Settle on the competitor's patch.
            w = self.index.walk(q, best.id, WALK_STEPS)?;
        }
        Some(w)
    }

    /// Apply the step: rotate by `omega` about `c0`, then translate by `t`.
    fn update(&mut self, omega: V3, t: V3) {
        let dr = Rigid::rotation(rodrigues(omega));
        let rot = dr.compose(&Rigid::rotation(self.pose.r)).r;
        // q' = dR (q − c0) + c0 + t with q = R p + T  ⇒  T' = dR (T − c0) + c0 + t.
        let rd = dr.rotate(sub(self.pose.t, self.c0));
        self.pose = Rigid { r: orthonormalise(rot), t: add(add(rd, self.c0), t) };
    }

    /// Run to the end (no interruption checks: the binding drives [`Self::iterate`] itself).
    pub fn run(mut self) -> Result<BestFitResult, CoreError> {
        while self.iterate()? {}
        Ok(self.finish())
    }

    /// Per-point results at the final transform. After convergence these are the exact pass the
    /// convergence was confirmed on; otherwise a last exact pass is made here (and gives the
    /// normal matrix).
    pub fn finish(mut self) -> BestFitResult {
        self.end_coarse_stage();
        let excl = self.params.exclude_boundary;
        let n = self.points.len();
        let sorted: Vec<PointResult> = if self.converged && self.last_exact.len() == n {
            std::mem::take(&mut self.last_exact)
        } else {
            // Not converged: an exact pass at the final transform, whose normal matrix is then the
            // last exact one (of every point, not of the coarse subsample).
            self.normal_matrix = self.accumulate(true).rows();
            std::mem::take(&mut self.last_exact)
        };
        // Back to the input order: the inverse permutation, then a parallel gather.
        let mut slot = vec![0u32; n];
        for (k, &i) in self.order.iter().enumerate() {
            slot[i as usize] = k as u32;
        }
        let points: Vec<PointResult> = slot.par_iter().map(|&k| sorted[k as usize]).collect();
        let inlier = points.par_iter().map(|r| r.found() && !(excl && r.boundary)).collect();
        BestFitResult {
            transform: self.transform(),
            converged: self.converged,
            history: self.history,
            coarse_iterations: self.coarse_history.len(),
            points,
            inlier,
            centre: self.c0,
            radius: self.radius,
            normal_matrix: self.normal_matrix,
            fixed_directions: self.fixed_directions,
        }
    }
}

/// Unit gradient of the distance at `q` (toward `+` side): the face normal inside a face, else the
/// direction from the closest point (the face normal when the point lies on the surface).
#[inline(always)]
fn gradient(index: &ClosestIndex, hit: &ClosestHit, q: V3) -> V3 {
    if hit.region != 0 {
        let d = sub(q, hit.point);
        let l = norm(d);
        if l > 0.0 {
            let s = if hit.signed_distance < 0.0 { -1.0 } else { 1.0 };
            return scale(d, s / l);
        }
    }
    index.triangle_normal(hit.triangle)
}

#[cfg(test)]
#[path = "bestfit_tests.rs"]
mod tests;
