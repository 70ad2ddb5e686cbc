//! Iterative closest point: rigid registration of a source cloud onto a [`Target`].
//!
//! Frames: the result is `T_target_source` (`p_target = T_target_source · p_source`). Internally
//! the source is shifted to its centroid and the target to its own (its centroid), so that site
//! coordinates (1e6 m) neither cost precision nor make the normal equations ill-conditioned; the
//! rotation of each Gauss–Newton step is about the target's centre.
//!
//! Each iteration is one pass over the source ([`normal_equations`]): transform, nearest target
//! point within `max_correspondence_distance`, residual, robust weight, and the 6×6 Gauss–Newton
//! system in the increment `δ = [ω, v]` (rad, m) of a left perturbation `exp(δ)·T`. The robust
//! scale is re-estimated every pass from the median absolute residual (MAD), so the kernel adapts
//! from the coarse start to the noise floor. Partial sums are taken over fixed chunks and added in
//! order: the result does not depend on the number of threads.
//!
//! Correspondences come from the target's KD-tree (exact nearest neighbour), or, for a target that
//! is a scan on its scanner's (elevation, azimuth) grid, by projective association
//! ([`crate::registration::grid_index`]); see [`Target`].
//!
//! A run ends converged, at the iteration limit, or with an error ([`Icp::error`]):
//! [`CoreError::NotConverged`] when too few correspondences are found or the normal equations are
//! singular, [`CoreError::Diverged`] when the pose leaves the divergence bounds.

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::lsq::Lsq6;
use crate::geom::morton::morton_sorted;
use crate::geom::{add, cross, mean, norm, sub, transpose, Rigid, V3};
use crate::registration::kdtree::QUERY_CHUNK;
use crate::registration::target::{Association, Target, NO_CORR};

/// The residual being minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Euclidean distance to the nearest target point.
    PointToPoint,
    /// Distance along the target normal to the target's local plane.
    PointToPlane,
}

/// Robust kernel (IRLS weight function) applied to residuals in units of the robust scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Plain least squares within the correspondence distance.
    L2,
    Huber,
    Tukey,
    Cauchy,
}

impl Kernel {
    /// Tuning constant (in robust σ) giving 95 % efficiency on Gaussian residuals.
    pub fn tuning(self) -> f64 {
        match self {
            Kernel::L2 => f64::INFINITY,
            Kernel::Huber => 1.345,
            Kernel::Tukey => 4.685,
            Kernel::Cauchy => 2.385,
        }
    }

    #[inline]
    fn weight(self, r: f64, c: f64) -> f64 {
        let a = r.abs();
        match self {
            Kernel::L2 => 1.0,
            Kernel::Huber => {
                if a <= c {
                    1.0
                } else {
                    c / a
                }
            }
            Kernel::Tukey => {
                if a >= c {
                    0.0
                } else {
                    let u = 1.0 - (a / c) * (a / c);
                    u * u
                }
            }
            Kernel::Cauchy => 1.0 / (1.0 + (a / c) * (a / c)),
        }
    }
}

/// One pass's Gauss–Newton system and statistics (target-centred frame, `δ = [ω, v]`).
#[derive(Clone, Debug, Default)]
pub struct System {
    /// Σ w JᵀJ and Σ w Jᵀ r (robust weights), with the correspondences found (the inliers of the
    /// distance gate) and Σ r², Σ r over them (point-to-point: r is the distance).
    pub lsq: Lsq6,
    /// Σ JᵀJ with unit weights (`h` only): the information matrix.
    pub information: Lsq6,
    /// Robust scale used (m): tuning × 1.4826 × median |r|, or the fixed scale given.
    pub scale: f64,
}

impl System {
    fn merge(&mut self, o: &System) {
        self.lsq.merge(&o.lsq);
        self.information.merge(&o.information);
    }

    #[inline(always)]
    fn add_row(&mut self, j: &[f64; 6], r: f64, w: f64) {
        self.lsq.add_row(j, r, w);
        self.information.add_outer(j);
    }

    fn symmetrise(&mut self) {
        self.lsq.symmetrise();
        self.information.symmetrise();
    }
}

/// The Gauss–Newton system of `source` under `x ↦ m(x)` (source frame → target frame, the
/// target's own coordinates, not centred) against `target`.
///
/// `scale`: the robust scale (m); `None` estimates it from this pass's residuals (MAD).
///
/// `assoc`: [`Association::Grid`] uses the target's scanner grid when it has one (and the KD-tree
/// otherwise).
// (one pass's full configuration: the Python multi-view refinement calls it directly)
#[allow(clippy::too_many_arguments)]
pub fn normal_equations(
    source: &[V3],
    m: &Rigid,
    target: &Target,
    method: Method,
    max_correspondence_distance: f64,
    kernel: Kernel,
    scale: Option<f64>,
    assoc: Association,
) -> System {
    let mc = target.centred(m);
    let corr = target.correspond_many(source, &mc, method, max_correspondence_distance, assoc);
    let tuning = kernel.tuning();
    let scale = match (kernel, scale) {
        (Kernel::L2, _) => f64::INFINITY,
        (_, Some(s)) => s,
        (_, None) => {
            // The median of an even subsample (every k-th pass point, ≥ MAD_SAMPLES of them) fixes
            // the scale to ~0.3 %, far inside what the kernel cares about.
            let k = (corr.len() / MAD_SAMPLES).max(1);
            let mut a: Vec<f64> = corr
                .iter()
                .step_by(k)
                .filter(|c| c.index != NO_CORR)
                .map(|c| c.r.abs())
                .collect();
            if a.is_empty() {
                f64::INFINITY
            } else {
                let mid = a.len() / 2;
                let (_, med, _) = a.select_nth_unstable_by(mid, f64::total_cmp);
                (tuning * 1.4826 * *med).max(1e-6)
            }
        }
    };
    let parts: Vec<System> = source
        .par_chunks(QUERY_CHUNK)
        .zip(corr.par_chunks(QUERY_CHUNK))
        .map(|(xs, cs)| {
            let mut s = System::default();
            for (x, cr) in xs.iter().zip(cs) {
                if cr.index == NO_CORR {
                    continue;
                }
                let y = mc.apply(*x);
                s.lsq.add_residual(cr.r);
                let w = kernel.weight(cr.r, scale);
                match method {
                    Method::PointToPlane => {
                        let n = cr.n;
                        let a = cross(y, n);
                        s.add_row(&[a[0], a[1], a[2], n[0], n[1], n[2]], cr.r, w);
                    }
                    Method::PointToPoint => {
                        let q = cr.n;
                        let d = sub(y, q);
                        // rows of −[y]× (d(ω × y)/dω) beside the identity
                        let rows = [
                            [0.0, y[2], -y[1], 1.0, 0.0, 0.0],
                            [-y[2], 0.0, y[0], 0.0, 1.0, 0.0],
                            [y[1], -y[0], 0.0, 0.0, 0.0, 1.0],
                        ];
                        for k in 0..3 {
                            s.add_row(&rows[k], d[k], w);
                        }
                    }
                }
            }
            s
        })
        .collect();
    let mut total = System::default();
    for p in &parts {
        total.merge(p);
    }
    total.symmetrise();
    total.scale = scale;
    total
}

/// Signed residuals of every source point against the target's local surface (point-to-plane) or
/// nearest point (point-to-point), `NaN` where no target point lies within `max_distance`; the
/// original index of the target point, −1 where none; and the distance to it (m, `inf` where none).
/// `assoc` as in [`normal_equations`].
pub fn residuals(
    source: &[V3],
    m: &Rigid,
    target: &Target,
    method: Method,
    max_distance: f64,
    assoc: Association,
) -> (Vec<f64>, Vec<i64>, Vec<f64>) {
    let out = target.correspond_many(source, &target.centred(m), method, max_distance, assoc);
    let mut r = Vec::with_capacity(out.len());
    let mut i = Vec::with_capacity(out.len());
    let mut d = Vec::with_capacity(out.len());
    for cr in out {
        let found = cr.index != NO_CORR;
        r.push(if found { cr.r } else { f64::NAN });
        i.push(if found { cr.index as i64 } else { -1 });
        d.push(if found { cr.d2.sqrt() } else { f64::INFINITY });
    }
    (r, i, d)
}

/// Parameters of [`Icp`]; see `troughscan.icp` for their meaning and defaults.
#[derive(Clone, Copy, Debug)]
pub struct IcpParams {
    pub method: Method,
    pub max_correspondence_distance: f64,
    pub max_iterations: usize,
    /// Convergence when one step rotates less than this (rad) …
    pub rotation_eps: f64,
    /// … and translates the source centroid less than this (m).
    pub translation_eps: f64,
    pub kernel: Kernel,
    /// Fixed robust scale (m), or adaptive (MAD) when `None`.
    pub kernel_scale: Option<f64>,
    pub min_correspondences: usize,
    /// Divergence when the source centroid has moved farther than this from its initial place (m) …
    pub max_translation: f64,
    /// … or the rotation from the initial guess exceeds this (rad).
    pub max_rotation: f64,
    /// Correspondence search ([`Association::Grid`] falls back to the KD-tree for a target
    /// without a grid).
    pub association: Association,
    /// Coarse-to-fine: iterate first on every `coarse_stride`-th source point (along the Morton
    /// curve, so spread evenly over the cloud) until a step is below [`COARSE_EPS_FACTOR`] × the
    /// tolerances, then on all points until converged. 1: all points from the start.
    pub coarse_stride: usize,
}

/// The coarse stage of [`IcpParams::coarse_stride`] ends at steps below this multiple of
/// `rotation_eps`/`translation_eps`.
pub const COARSE_EPS_FACTOR: f64 = 10.0;

/// The robust (MAD) scale of a pass is the median over at least this many of its points.
pub const MAD_SAMPLES: usize = 131_072;

impl IcpParams {
    pub fn validate(&self) -> Result<(), CoreError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.max_correspondence_distance) {
            return Err(CoreError::invalid(
                "max_correspondence_distance",
                "must be finite and > 0",
            ));
        }
        if !(self.rotation_eps >= 0.0 && self.translation_eps >= 0.0) {
            return Err(CoreError::invalid("rotation_eps", "tolerances must be >= 0"));
        }
        if let Some(s) = self.kernel_scale {
            if !pos(s) {
                return Err(CoreError::invalid("kernel_scale", "must be finite and > 0"));
            }
        }
        if !(self.max_translation > 0.0 && self.max_rotation > 0.0) {
            return Err(CoreError::invalid("max_translation", "divergence bounds must be > 0"));
        }
        Ok(())
    }
}

/// How an ICP run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Running,
    Converged,
    MaxIterations,
    TooFewCorrespondences,
    /// The normal equations are singular: the correspondences do not constrain all six degrees.
    Degenerate,
    Diverged,
}

/// An ICP run, advanced one iteration at a time (so that a caller can check for interruption).
pub struct Icp<'a> {
    source: Vec<V3>,
    /// The coarse stage's subset of `source` (empty: none, or finished).
    coarse: Vec<V3>,
    source_center: V3,
    target: &'a Target,
    params: IcpParams,
    /// Source-centred → target-centred transform.
    current: Rigid,
    initial: Rigid,
    pub iterations: usize,
    pub status: Status,
    pub last: System,
}

impl<'a> Icp<'a> {
    /// Start from `init` = `T_target_source`. Non-finite source points must have been removed.
    pub fn new(source: &[V3], target: &'a Target, init: &Rigid, params: IcpParams) -> Result<Self, CoreError> {
        params.validate()?;
        if source.is_empty() {
            return Err(CoreError::invalid("source", "is empty (0 points)"));
        }
        if source
            .iter()
            .any(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()))
        {
            return Err(CoreError::invalid("source", "contains NaN or inf"));
        }
        if params.method == Method::PointToPlane && !target.has_normals() {
            return Err(CoreError::invalid(
                "target_normals",
                "point-to-plane needs target normals",
            ));
        }
        let sc = mean(source);
        let centred: Vec<V3> = source.iter().map(|p| sub(*p, sc)).collect();
        let src = morton_sorted(&centred);
        let coarse = if params.coarse_stride > 1 {
            src.iter().step_by(params.coarse_stride).copied().collect()
        } else {
            Vec::new()
        };
        let tc = target.center();
        // y_c = R (x_c + sc) + t − tc
        let current = Rigid {
            r: init.r,
            t: sub(add(init.rotate(sc), init.t), tc),
        };
        Ok(Icp {
            source: src,
            coarse,
            source_center: sc,
            target,
            params,
            current,
            initial: current,
            iterations: 0,
            status: Status::Running,
            last: System::default(),
        })
    }

    /// One Gauss–Newton iteration. Returns the status after it.
    pub fn step(&mut self) -> Status {
        if self.status != Status::Running {
            return self.status;
        }
        let p = &self.params;
        // The source is centred: hand the pass the transform from centred source to the target's frame.
        let tc = self.target.center();
        let m = Rigid {
            r: self.current.r,
            t: add(self.current.t, tc),
        };
        let coarse = !self.coarse.is_empty();
        let src = if coarse { &self.coarse } else { &self.source };
        let sys = normal_equations(
            src,
            &m,
            self.target,
            p.method,
            p.max_correspondence_distance,
            p.kernel,
            p.kernel_scale,
            p.association,
        );
        self.iterations += 1;
        let enough = sys.lsq.count >= p.min_correspondences.max(6);
        self.last = sys;
        if !enough {
            self.status = Status::TooFewCorrespondences;
            return self.status;
        }
        let Some(delta) = self.last.lsq.solve_cholesky() else {
            self.status = Status::Degenerate;
            return self.status;
        };
        if delta.iter().any(|v| !v.is_finite()) {
            self.status = Status::Diverged;
            return self.status;
        }
        let before = self.current;
        self.current = Rigid::exp(&delta).compose(&self.current);
        // Motion of the source centroid (x_c = 0) and rotation of this step.
        let moved = norm(sub(self.current.t, before.t));
        let step_rot = norm([delta[0], delta[1], delta[2]]);
        let total_t = norm(sub(self.current.t, self.initial.t));
        let rel = Rigid::rotation(transpose(&self.initial.r)).compose(&Rigid::rotation(self.current.r));
        if total_t > p.max_translation || rel.angle() > p.max_rotation {
            self.status = Status::Diverged;
        } else if coarse
            && step_rot <= COARSE_EPS_FACTOR * p.rotation_eps
            && moved <= COARSE_EPS_FACTOR * p.translation_eps
        {
            // on to all points (not yet converged: the last system is the subset's)
            self.coarse = Vec::new();
            if self.iterations >= p.max_iterations {
                self.status = Status::MaxIterations;
            }
        } else if !coarse && step_rot <= p.rotation_eps && moved <= p.translation_eps {
            self.status = Status::Converged;
        } else if self.iterations >= p.max_iterations {
            self.status = Status::MaxIterations;
        }
        self.status
    }

    /// Run to the end: `Converged` or `MaxIterations`, else the error of [`error`](Self::error).
    pub fn run(&mut self) -> Result<Status, CoreError> {
        while self.step() == Status::Running {}
        self.error().map_or(Ok(self.status), Err)
    }

    /// What went wrong, once the run has ended without a trustworthy pose:
    /// [`CoreError::NotConverged`] (too few correspondences, singular normal equations) or
    /// [`CoreError::Diverged`], with the iterations run and the last pass's fitness (the fraction
    /// of source points with a correspondence) and inlier RMS. `None` while running, after
    /// convergence and at the iteration limit (a usable, if unconverged, pose).
    pub fn error(&self) -> Option<CoreError> {
        let p = &self.params;
        let (iterations, count) = (self.iterations, self.last.lsq.count);
        let fitness = count as f64 / self.source.len() as f64;
        let rmse = if count > 0 {
            (self.last.lsq.sum_r2 / count as f64).sqrt()
        } else {
            f64::NAN
        };
        let reason = match self.status {
            Status::Running | Status::Converged | Status::MaxIterations => return None,
            Status::TooFewCorrespondences => format!(
                "too few correspondences: {count} source points within max_correspondence_distance={} m of the target (need {})",
                p.max_correspondence_distance,
                p.min_correspondences.max(6)
            ),
            Status::Degenerate => "singular normal equations: the overlap does not constrain all six degrees of freedom".into(),
            Status::Diverged => {
                let reason = format!(
                    "diverged: the pose moved beyond {} m or {:.4} degrees from init",
                    p.max_translation,
                    p.max_rotation.to_degrees()
                );
                return Some(CoreError::Diverged { iterations, fitness, rmse, reason });
            }
        };
        Some(CoreError::NotConverged {
            iterations,
            fitness,
            rmse,
            reason,
        })
    }

    /// The current estimate of `T_target_source`.
    pub fn t_target_source(&self) -> Rigid {
        let tc = self.target.center();
        let r = self.current.r;
        // p_t = R (p_s − sc) + t + tc
        let t = add(sub(self.current.t, Rigid::rotation(r).apply(self.source_center)), tc);
        Rigid { r, t }
    }

    /// Centre of rotation of the information matrix (target frame): the target's centre.
    pub fn rotation_center(&self) -> V3 {
        self.target.center()
    }

    pub fn num_source(&self) -> usize {
        self.source.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    use crate::geom::{dot, transpose};
    use crate::registration::kdtree::KdTree;
    use crate::registration::normals::knn_normals;
    use crate::scanner::rng::Counter;

    /// Three orthogonal planes with a bump: fully constrained.
    fn corner(n: usize, seed: u64, noise: f64) -> Vec<V3> {
        let rng = Counter::new(seed, 0);
        (0..n as u64)
            .map(|i| {
                let a = 2.0 * rng.uniform(i, 0);
                let b = 2.0 * rng.uniform(i, 1);
                let e = noise * rng.normal(i, 2);
                match i % 3 {
                    0 => [a, b, e + 0.1 * (a * b).sin()],
                    1 => [a, e, b],
                    _ => [e, a, b],
                }
            })
            .collect()
    }

    fn params(method: Method) -> IcpParams {
        IcpParams {
            method,
            max_correspondence_distance: 0.3,
            max_iterations: 60,
            rotation_eps: 1e-8,
            translation_eps: 1e-8,
            kernel: Kernel::Tukey,
            kernel_scale: None,
            min_correspondences: 10,
            max_translation: 3.0,
            max_rotation: 0.8,
            association: Association::KdTree,
            coarse_stride: 1,
        }
    }

    #[test]
    fn recovers_a_known_transform() {
        let off = [3.1e5, 4.2e6, 120.0];
        let tgt: Vec<V3> = corner(20000, 1, 0.0).into_iter().map(|p| add(p, off)).collect();
        let truth = Rigid::exp(&[0.02, -0.03, 0.04, 0.05, -0.03, 0.02]);
        // Source points: target points mapped by truth⁻¹, so that truth maps them back.
        let inv = truth.inverse();
        // truth is about the world origin; express it about `off` for a realistic site pose
        let shift = |p: V3| sub(p, off);
        let map = |seed: u64| -> Vec<V3> {
            corner(20000, seed, 0.0)
                .into_iter()
                .map(|p| add(inv.apply(shift(add(p, off))), off))
                .collect()
        };
        let tree = Arc::new(KdTree::build(&tgt).unwrap());
        let nrm: Vec<V3> = knn_normals(&tree, &tgt, 10, 1.0, None)
            .into_iter()
            .map(|n| n.normal)
            .collect();
        let target = Target::new(tree, Some(&nrm), None).unwrap();
        // T_target_source: p ↦ truth(p − off) + off
        let expected = Rigid {
            r: truth.r,
            t: add(sub(truth.t, truth.rotate(off)), off),
        };
        for method in [Method::PointToPoint, Method::PointToPlane] {
            // point-to-point needs the same samples to converge exactly; point-to-plane does not
            let src = map(if method == Method::PointToPoint { 1 } else { 2 });
            let mut icp = Icp::new(&src, &target, &Rigid::IDENTITY, params(method)).unwrap();
            let st = icp.run();
            assert!(
                matches!(st, Ok(Status::Converged | Status::MaxIterations)),
                "{method:?} {st:?}"
            );
            let got = icp.t_target_source();
            let err_r = (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| (got.r[i][j] - expected.r[i][j]).abs())
                .fold(0.0, f64::max);
            // translation error where the data are (a rotation error moves the origin, 1e6 m away)
            let err_t = norm(sub(got.apply(off), expected.apply(off)));
            // Point-to-plane on other samples of the curved bump keeps a second-order sampling
            // bias of order κ·spacing² ≈ 1e-5 m; the same samples converge to round-off.
            let tol = if method == Method::PointToPlane { 1e-5 } else { 1e-9 };
            assert!(
                err_r < tol && err_t < tol,
                "{method:?}: {err_r} rad {err_t} m after {} iterations",
                icp.iterations
            );
        }
    }

    #[test]
    fn plane_is_degenerate_and_no_overlap_is_reported() {
        let rng = Counter::new(4, 0);
        let plane: Vec<V3> = (0..5000u64)
            .map(|i| [rng.uniform(i, 0), rng.uniform(i, 1), 0.0])
            .collect();
        let tree = Arc::new(KdTree::build(&plane).unwrap());
        let nrm = vec![[0.0, 0.0, 1.0]; plane.len()];
        let target = Target::new(tree, Some(&nrm), None).unwrap();
        let mut icp = Icp::new(&plane, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
        assert!(matches!(icp.run(), Err(CoreError::NotConverged { iterations: 1, .. })));
        assert_eq!(icp.status, Status::Degenerate);
        let far: Vec<V3> = plane.iter().map(|p| add(*p, [0.0, 0.0, 10.0])).collect();
        let mut icp = Icp::new(&far, &target, &Rigid::IDENTITY, params(Method::PointToPlane)).unwrap();
        let err = icp.run().unwrap_err();
        assert_eq!(icp.status, Status::TooFewCorrespondences);
        assert!(
            matches!(err, CoreError::NotConverged { iterations: 1, fitness, .. } if fitness == 0.0),
            "{err:?}"
        );
    }

    /// A full-turn scan of the inside of a box room from `origin` (world frame) on a grid of
    /// 1° steps, rows from +60° down; points in the frame of a scanner at `origin` rotated by `r`.
    fn room_scan(origin: V3, r: &Rigid, noise: f64, seed: u64) -> (Vec<V3>, Vec<i32>, Vec<i32>) {
        let (lo, hi) = ([-5.0, -4.0, -2.0], [6.0, 5.0, 3.0]);
        let rng = Counter::new(seed, 0);
        let (mut p, mut rows, mut cols) = (Vec::new(), Vec::new(), Vec::new());
        let step = 1f64.to_radians();
        for i in 0..120 {
            for j in 0..360 {
                if (i * 7 + j * 3) % 11 == 0 {
                    continue; // holes, as in a subsampled scan
                }
                let (el, az) = (60f64.to_radians() - i as f64 * step, j as f64 * step);
                let d = r.rotate([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]);
                let t = (0..3)
                    .map(|k| {
                        if d[k].abs() < 1e-12 {
                            f64::INFINITY
                        } else if d[k] > 0.0 {
                            (hi[k] - origin[k]) / d[k]
                        } else {
                            (lo[k] - origin[k]) / d[k]
                        }
                    })
                    .fold(f64::INFINITY, f64::min);
                // a bump on the floor breaks the box's symmetries
                let k = p.len() as u64;
                let t = t + noise * rng.normal(k, 0);
                let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
                // (along the beam, as a scanner measures: shortened by the bump's height / |d_z|)
                let t = if w[2] < lo[2] + 1e-9 {
                    t - 0.2 * (-(w[0] - 1.0).powi(2) - w[1].powi(2)).exp() / -d[2]
                } else {
                    t
                };
                let w = add(origin, [t * d[0], t * d[1], t * d[2]]);
                // scanner frame: rᵀ (w − origin)
                let q = sub(w, origin);
                let rt = transpose(&r.r);
                p.push([dot(rt[0], q), dot(rt[1], q), dot(rt[2], q)]);
                rows.push(i);
                cols.push(j);
            }
        }
        (p, rows, cols)
    }

    #[test]
    fn grid_association_agrees_with_the_kd_tree() {
        let (tp, tr, tc) = room_scan([0.0; 3], &Rigid::IDENTITY, 0.002, 1);
        let pose = Rigid::exp(&[0.0, 0.0, 0.3, 0.0, 0.0, 0.0]);
        let origin = [1.5, -0.8, 0.3];
        let (sp, _, _) = room_scan(origin, &pose, 0.002, 2);
        let truth = Rigid { r: pose.r, t: origin };
        let tree = Arc::new(KdTree::build(&tp).unwrap());
        let g = crate::registration::scan_grid::ScanGrid::new(&tp, &tr, &tc, 120, 360, true).unwrap();
        let pn = g.normals(1, 0.05);
        let nrm: Vec<V3> = pn.iter().map(|n| n.normal).collect();
        let off: Vec<f64> = pn.iter().map(|n| n.offset).collect();
        let target = Target::new(tree, Some(&nrm), Some(&off))
            .unwrap()
            .with_grid(&tr, &tc, 120, 360, true, 1)
            .unwrap();
        let gi = target.grid().unwrap();
        let ga = gi.angles;
        assert!(
            (ga.del - 1f64.to_radians()).abs() < 1e-9 && (ga.daz - 1f64.to_radians()).abs() < 1e-9,
            "{} {}",
            ga.del,
            ga.daz
        );
        assert!((ga.el_top - 60f64.to_radians()).abs() < 1e-7 && ga.az0.abs() < 1e-7);
        let init = Rigid::exp(&[0.01, -0.005, 0.012, 0.03, -0.02, 0.02]).compose(&truth);
        let mut got = Vec::new();
        for assoc in [Association::KdTree, Association::Grid] {
            let mut p = params(Method::PointToPlane);
            p.association = assoc;
            p.rotation_eps = 1e-7;
            p.translation_eps = 1e-7;
            let mut icp = Icp::new(&sp, &target, &init, p).unwrap();
            let st = icp.run();
            assert!(matches!(st, Ok(Status::Converged)), "{assoc:?} {st:?}");
            let t = icp.t_target_source();
            // error against the truth where the data are (2 mm noise, ~40k points: ≪ 1 mm)
            let err_t = norm(sub(t.apply([2.0, 1.0, 0.0]), truth.apply([2.0, 1.0, 0.0])));
            let err_r = Rigid::rotation(transpose(&truth.r))
                .compose(&Rigid::rotation(t.r))
                .angle();
            assert!(err_t < 2e-3 && err_r < 5e-4, "{assoc:?}: {err_t} m {err_r} rad");
            assert!(
                icp.last.lsq.count as f64 > 0.5 * sp.len() as f64,
                "{assoc:?}: {} correspondences",
                icp.last.lsq.count
            );
            got.push(t);
        }
        // the two associations agree to a fraction of the noise-derived uncertainty
        let d = norm(sub(got[0].apply([2.0, 1.0, 0.0]), got[1].apply([2.0, 1.0, 0.0])));
        assert!(d < 1e-3, "grid vs kd-tree: {d} m");
        // a target without a grid: Grid falls back to the KD-tree (same result bit for bit)
        let plain = Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), Some(&off)).unwrap();
        let a = normal_equations(
            &sp,
            &init,
            &plain,
            Method::PointToPlane,
            0.2,
            Kernel::Tukey,
            None,
            Association::Grid,
        );
        let b = normal_equations(
            &sp,
            &init,
            &plain,
            Method::PointToPlane,
            0.2,
            Kernel::Tukey,
            None,
            Association::KdTree,
        );
        assert_eq!(a.lsq.h, b.lsq.h);
        // bad grids
        assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None)
            .unwrap()
            .with_grid(&tr[1..], &tc, 120, 360, true, 1)
            .is_err());
        assert!(Target::new(Arc::new(KdTree::build(&tp).unwrap()), Some(&nrm), None)
            .unwrap()
            .with_grid(&tr, &tc, 100, 360, true, 1)
            .is_err());
    }
}
