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

use crate::error::{CoreError, Stopped};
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
    source: &[V3], m: &Rigid, target: &Target, method: Method, max_correspondence_distance: f64, kernel: Kernel,
    scale: Option<f64>, assoc: Association,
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
            let mut a: Vec<f64> = corr.iter().step_by(k).filter(|c| c.index != NO_CORR).map(|c| c.r.abs()).collect();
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
    source: &[V3], m: &Rigid, target: &Target, method: Method, max_distance: f64, assoc: Association,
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
            return Err(CoreError::invalid("max_correspondence_distance", "must be finite and > 0"));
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
        if source.iter().any(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite())) {
            return Err(CoreError::invalid("source", "contains NaN or inf"));
        }
        if params.method == Method::PointToPlane && !target.has_normals() {
            return Err(CoreError::invalid("target_normals", "point-to-plane needs target normals"));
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
        let current = Rigid { r: init.r, t: sub(add(init.rotate(sc), init.t), tc) };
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
        let m = Rigid { r: self.current.r, t: add(self.current.t, tc) };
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
        let rmse = if count > 0 { (self.last.lsq.sum_r2 / count as f64).sqrt() } else { f64::NAN };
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
                return Some(CoreError::Diverged(Stopped { iterations, fitness, rmse, reason }));
            }
        };
        Some(CoreError::NotConverged(Stopped { iterations, fitness, rmse, reason }))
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
#[path = "icp_tests.rs"]
mod tests;
