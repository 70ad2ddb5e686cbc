//! The optics of a measured trough: a Monte-Carlo ray tracer of sun rays reflected by a
//! [`surface::DeviationSurface`] onto a receiver tube, for the intercept factor γ (the fraction of
//! the rays on the mirror that reach the tube).
//!
//! One ray, in the order [`trace`] follows it:
//! 1. its line is drawn uniformly over the plane x = 0 (a rectangle covering the mirror's shadow
//!    along every sun direction the sunshape allows; a constant Jacobian, so uniform over the
//!    aperture projected along the ray), its direction toward the sun the central sun vector turned
//!    by the sunshape ([`sun`]);
//! 2. it meets the mirror ([`surface`]; a foot point off the grid is not a ray on the mirror and is
//!    not counted);
//! 3. optionally a cylinder about the receiver axis (the tube, or its glass envelope) shades it on
//!    its way in (`blocked`);
//! 4. it reflects about the surface's true normal, turned by a residual Gaussian slope error of σ
//!    per axis as SolTrace applies it (`surfacenormalerrors.cpp`: two independent N(0, σ) angles
//!    perturb the normal, so σ is per axis and the reflected ray's transverse spread is 2σ);
//!    and the reflected ray is turned by a Gaussian specularity error of σ per axis (SolTrace's
//!    `errors.cpp`, source 2);
//! 5. it hits the tube, leaves past its end (end loss) or misses ([`receiver`]).
//!
//! Every ray's random numbers are a pure function of (seed, chunk, index in chunk, slot) (one
//! SplitMix64 stream per chunk, [`draws::ChunkDraws`]) and the tallies are integer counts summed
//! in chunk order, so a trace is bit-identical for any number of threads. Rays are traced in
//! batches, stage by stage ([`BATCH`]). Mirror reflectivity is
//! not sampled: it scales the energy, not which rays hit (the caller applies it).
//!
//! Units: metres and radians; frame: the collector frame.

pub mod draws;
pub mod receiver;
pub mod sun;
pub mod surface;

use std::ops::Range;

use rayon::prelude::*;

use crate::error::CoreError;
use crate::geom::{dot, V3};
use draws::{ChunkDraws, SLOT_DISC, SLOT_POSITION, SLOT_SLOPE, SLOT_SPECULARITY};
use receiver::{Fate, Receiver};
use sun::{perpendicular_frame, tilt, Sunshape};
use surface::{DeviationSurface, Intersection};

/// Rays per chunk: the unit of work, and of the random streams (chunk k draws from stream k).
pub const CHUNK_RAYS: u64 = 1 << 16;
/// Most bins of any tally axis.
const MAX_BINS: usize = 4096;

/// What to trace.
#[derive(Clone, Debug)]
pub struct TraceSpec {
    /// Central sun vector (toward the sun; normalised here).
    pub sun: V3,
    pub sunshape: Sunshape,
    /// Residual slope error σ per axis (rad), Gaussian, on the normal.
    pub slope_error: f64,
    /// Specularity error σ per axis (rad), Gaussian, on the reflected ray (SolTrace's `RMSSpecError`).
    pub specularity_error: f64,
    pub receiver: Receiver,
    /// Radius (m) of the cylinder about the receiver axis that shades incoming rays; `None`: no
    /// shading modelled.
    pub shading_radius: Option<f64>,
    /// Rays drawn over the sampling rectangle, and the seed of their streams.
    pub rays: u64,
    pub seed: u64,
    /// Tally bins: strips along z and bands across the aperture (over the grid), the flux on the
    /// tube by angle (over [−π, π)) and by axial position (over the tube's length).
    pub strips: usize,
    pub bands: usize,
    pub flux_angle_bins: usize,
    pub flux_axial_bins: usize,
}

/// Counts of a trace. `on_mirror = blocked + hits + misses + end_losses + unconverged`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    pub drawn: u64,
    pub on_mirror: u64,
    pub blocked: u64,
    pub hits: u64,
    pub misses: u64,
    pub end_losses: u64,
    pub unconverged: u64,
    /// Rays on the mirror and hits, by strip of the foot point's z and by band of its y.
    pub strip_rays: Vec<u64>,
    pub strip_hits: Vec<u64>,
    pub band_rays: Vec<u64>,
    pub band_hits: Vec<u64>,
    /// Hits on the tube, row-major (angle bin, axial bin).
    pub flux: Vec<u64>,
}

impl Tally {
    fn zeros(spec: &TraceSpec) -> Self {
        Tally {
            strip_rays: vec![0; spec.strips],
            strip_hits: vec![0; spec.strips],
            band_rays: vec![0; spec.bands],
            band_hits: vec![0; spec.bands],
            flux: vec![0; spec.flux_angle_bins * spec.flux_axial_bins],
            ..Default::default()
        }
    }

    /// Add `other`'s counts to these.
    pub fn add(&mut self, other: &Tally) {
        self.drawn += other.drawn;
        self.on_mirror += other.on_mirror;
        self.blocked += other.blocked;
        self.hits += other.hits;
        self.misses += other.misses;
        self.end_losses += other.end_losses;
        self.unconverged += other.unconverged;
        let sum = |a: &mut Vec<u64>, b: &Vec<u64>| a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        sum(&mut self.strip_rays, &other.strip_rays);
        sum(&mut self.strip_hits, &other.strip_hits);
        sum(&mut self.band_rays, &other.band_rays);
        sum(&mut self.band_hits, &other.band_hits);
        sum(&mut self.flux, &other.flux);
    }
}

/// Chunks of [`CHUNK_RAYS`] that `rays` rays take.
pub fn chunk_count(rays: u64) -> u64 {
    rays.div_ceil(CHUNK_RAYS)
}

/// The rectangle of the plane x = 0 that every ray reaching the mirror crosses: `(y_lo, y_hi,
/// z_lo, z_hi)` (m).
fn sampling_rectangle(surface: &DeviationSurface, s: V3, e1: V3, e2: V3, max_angle: f64) -> [f64; 4] {
    let (y_lo, y_hi) = surface.y_range();
    let (z_lo, z_hi) = surface.z_range();
    let f = surface.focal_length;
    let x_hi = y_lo.abs().max(y_hi.abs()).powi(2) / (4.0 * f) + surface.max_deviation + 1e-3;
    let x_lo = -surface.max_deviation - 1e-3;
    // The slopes u_y/u_x, u_z/u_x over the cone of the sunshape (its rim, sampled finely, widened
    // by 1 % of the cone for the chords between samples).
    let (mut ry, mut rz) = ([f64::INFINITY, f64::NEG_INFINITY], [f64::INFINITY, f64::NEG_INFINITY]);
    for k in 0..=256 {
        let phi = std::f64::consts::TAU * k as f64 / 256.0;
        let a = if k == 256 { 0.0 } else { max_angle * 1.01 };
        let u = tilt(s, e1, e2, a * phi.cos(), a * phi.sin());
        ry = [ry[0].min(u[1] / u[0]), ry[1].max(u[1] / u[0])];
        rz = [rz[0].min(u[2] / u[0]), rz[1].max(u[2] / u[0])];
    }
    let bound = |lo: f64, hi: f64, r: [f64; 2]| {
        let mut b = [f64::INFINITY, f64::NEG_INFINITY];
        for p in [lo, hi] {
            for x in [x_lo, x_hi] {
                for q in r {
                    let v = p - x * q;
                    b = [b[0].min(v), b[1].max(v)];
                }
            }
        }
        [b[0] - 1e-6, b[1] + 1e-6]
    };
    let [a, b] = bound(y_lo, y_hi, ry);
    let [c, d] = bound(z_lo, z_hi, rz);
    [a, b, c, d]
}

/// Check a spec against the surface before tracing.
pub fn validate(spec: &TraceSpec) -> Result<(), CoreError> {
    let n = crate::geom::norm(spec.sun);
    if !(n > 0.0) || spec.sun.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::invalid("sun", "the sun vector must be finite and non-zero"));
    }
    if !(spec.sun[0] / n > 0.17) {
        return Err(CoreError::invalid("incidence", "the sun must be within 80° of the optical axis (s_x > 0.17)"));
    }
    if !(0.0..0.05).contains(&spec.slope_error) {
        return Err(CoreError::invalid("slope_error", format!("must be in [0, 0.05) rad, got {}", spec.slope_error)));
    }
    if !(0.0..0.05).contains(&spec.specularity_error) {
        return Err(CoreError::invalid(
            "specularity_error",
            format!("must be in [0, 0.05) rad, got {}", spec.specularity_error),
        ));
    }
    if let Some(r) = spec.shading_radius {
        if !(r > 0.0 && r < 1.0) {
            return Err(CoreError::invalid("shading_diameter", format!("radius must be in (0, 1) m, got {r}")));
        }
    }
    if spec.rays == 0 {
        return Err(CoreError::invalid("rays", "must be at least 1"));
    }
    for (v, name) in [
        (spec.strips, "strips"),
        (spec.bands, "bands"),
        (spec.flux_angle_bins, "flux_angle_bins"),
        (spec.flux_axial_bins, "flux_axial_bins"),
    ] {
        if !(1..=MAX_BINS).contains(&v) {
            return Err(CoreError::invalid(name, format!("must be 1 to {MAX_BINS} bins, got {v}")));
        }
    }
    Ok(())
}

/// Trace the chunks `chunks` (of [`chunk_count`]`(spec.rays)`) of the spec's rays, in parallel.
pub fn trace(surface: &DeviationSurface, spec: &TraceSpec, chunks: Range<u64>) -> Result<Tally, CoreError> {
    validate(spec)?;
    let s = crate::geom::normalize(spec.sun);
    let (e1, e2) = perpendicular_frame(s);
    let rect = sampling_rectangle(surface, s, e1, e2, spec.sunshape.max_angle());
    let end = chunks.end.min(chunk_count(spec.rays));
    let tallies: Vec<Tally> =
        (chunks.start..end).into_par_iter().map(|c| trace_chunk(surface, spec, c, s, e1, e2, rect)).collect();
    let mut total = Tally::zeros(spec);
    for t in &tallies {
        total.add(t);
    }
    Ok(total)
}

/// `n` equal bins over `[lo, hi]`; values beyond go to the end bins.
#[derive(Clone, Copy)]
struct Bins {
    lo: f64,
    per_unit: f64,
    last: usize,
}

impl Bins {
    fn new(lo: f64, hi: f64, n: usize) -> Self {
        Bins { lo, per_unit: n as f64 / (hi - lo), last: n - 1 }
    }

    #[inline(always)]
    fn of(&self, v: f64) -> usize {
        (((v - self.lo) * self.per_unit).max(0.0) as usize).min(self.last)
    }

    /// `self.of(receiver::angle(around))` for bins over [−π, π], with `atan2` only for the few
    /// angles whose cheap estimate ([`approximate_angle`], within 1.51e-3 rad) lies within
    /// [`ANGLE_MARGIN`] of a bin edge: the same bin, since elsewhere the estimate and the exact
    /// angle share it.
    #[inline(always)]
    fn of_angle(&self, around: [f64; 2]) -> usize {
        let x = (approximate_angle(around) - self.lo) * self.per_unit;
        let margin = ANGLE_MARGIN * self.per_unit;
        // ⌊x⌋ for x ≥ 0 by truncation (no libm call; x < 0 or NaN takes the exact path)
        let k = if x >= 0.0 { (x as usize) as f64 } else { -1.0 };
        if x - k > margin && k + 1.0 - x > margin && k >= 0.0 && k <= self.last as f64 {
            k as usize
        } else {
            self.of(receiver::angle(around))
        }
    }
}

/// More than [`approximate_angle`]'s largest error (1.51e-3 rad).
const ANGLE_MARGIN: f64 = 2e-3;

/// `atan2(y, x)` of `[x, y]` within 1.51e-3 rad: by octant, `atan z ≈ π/4·z − z(|z| − 1)(0.2447 +
/// 0.0663|z|)` on [−1, 1] (Rajan et al., IEEE Signal Processing Magazine 2006); no transcendental.
#[inline(always)]
fn approximate_angle([x, y]: [f64; 2]) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let atan = |z: f64| FRAC_PI_4 * z - z * (z.abs() - 1.0) * (0.2447 + 0.0663 * z.abs());
    if y.abs() <= x.abs() {
        if x == 0.0 {
            return 0.0; // x = y = 0: atan2's 0 (the exact path, as 0 is no bin edge for odd counts)
        }
        let a = atan(y / x);
        if x > 0.0 {
            a
        } else if y >= 0.0 {
            a + PI
        } else {
            a - PI
        }
    } else {
        FRAC_PI_2.copysign(y) - atan(x / y)
    }
}

/// Rays traced together, stage by stage: each stage is a short loop over the batch, so the
/// independent arithmetic of many rays overlaps (one ray's chain of square roots and divisions no
/// longer sets the pace) and the branch-free stages vectorise. Structure of arrays.
const BATCH: usize = 256;

struct Batch {
    /// Sampled lines: origin (0, o_y, o_z) and direction `u` toward the sun.
    oy: [f64; BATCH],
    oz: [f64; BATCH],
    a: [f64; BATCH],
    b: [f64; BATCH],
    u: [V3; BATCH],
    /// The mirror's hit (point, unit normal toward the focus) and whether the ray goes on.
    point: [V3; BATCH],
    normal: [V3; BATCH],
    alive: [bool; BATCH],
    /// The reflected direction, then where it ends, and the strip and band of its foot point.
    r: [V3; BATCH],
    fate: [Fate; BATCH],
    strip: [u16; BATCH],
    band: [u16; BATCH],
    /// Rays whose first unit-disc attempt fell outside.
    redo: [u16; BATCH],
}

impl Batch {
    fn new() -> Box<Self> {
        Box::new(Batch {
            oy: [0.0; BATCH],
            oz: [0.0; BATCH],
            a: [0.0; BATCH],
            b: [0.0; BATCH],
            u: [[0.0; 3]; BATCH],
            point: [[0.0; 3]; BATCH],
            normal: [[0.0; 3]; BATCH],
            alive: [false; BATCH],
            r: [[0.0; 3]; BATCH],
            fate: [Fate::Miss; BATCH],
            strip: [0; BATCH],
            band: [0; BATCH],
            redo: [0; BATCH],
        })
    }
}

/// What every batch of a chunk shares.
struct ChunkSetup<'a> {
    surface: &'a DeviationSurface,
    spec: &'a TraceSpec,
    draws: ChunkDraws,
    s: V3,
    e1: V3,
    e2: V3,
    rect: [f64; 4],
    strips: Bins,
    bands: Bins,
    angles: Bins,
    axial: Bins,
}

fn trace_chunk(
    surface: &DeviationSurface, spec: &TraceSpec, chunk: u64, s: V3, e1: V3, e2: V3, rect: [f64; 4],
) -> Tally {
    let mut t = Tally::zeros(spec);
    let first = chunk * CHUNK_RAYS;
    let n = CHUNK_RAYS.min(spec.rays - first);
    let (y_lo, y_hi) = surface.y_range();
    let (z_lo, z_hi) = surface.z_range();
    let rec = &spec.receiver;
    let setup = ChunkSetup {
        surface,
        spec,
        draws: ChunkDraws::new(spec.seed, chunk),
        s,
        e1,
        e2,
        rect,
        strips: Bins::new(z_lo, z_hi, spec.strips),
        bands: Bins::new(y_lo, y_hi, spec.bands),
        angles: Bins::new(-std::f64::consts::PI, std::f64::consts::PI, spec.flux_angle_bins),
        axial: Bins::new(rec.s_min, rec.s_max, spec.flux_axial_bins),
    };
    let mut batch = Batch::new();
    let mut start = 0;
    while start < n {
        let m = (BATCH as u64).min(n - start) as usize;
        trace_batch(&setup, &mut batch, start, m, &mut t);
        start += m as u64;
    }
    t
}

/// Trace rays `first … first + m` of the chunk (`m ≤ BATCH`) into `t`.
fn trace_batch(c: &ChunkSetup, bt: &mut Batch, first: u64, m: usize, t: &mut Tally) {
    let m = m.min(BATCH);
    let (spec, surface, draws) = (c.spec, c.surface, &c.draws);
    let rec = &spec.receiver;
    let ray = |k: usize| first + k as u64;
    // 1. The line: uniform over the sampling rectangle, turned from the sun vector by the sunshape.
    let (rect_w, rect_h) = (c.rect[1] - c.rect[0], c.rect[3] - c.rect[2]);
    for k in 0..m {
        let (p, q) = draws.uniform_pair(ray(k), SLOT_POSITION);
        bt.oy[k] = c.rect[0] + rect_w * p;
        bt.oz[k] = c.rect[2] + rect_h * q;
    }
    if let Sunshape::Pillbox { half_angle } = spec.sunshape {
        // The unit disc's first attempt for every ray, then the 21 % that fell outside again from
        // the start (the same point as sun::unit_disc).
        let mut redo = 0;
        for k in 0..m {
            let (x, y, inside) = sun::disc_attempt(draws, ray(k), SLOT_DISC);
            bt.a[k] = half_angle * x;
            bt.b[k] = half_angle * y;
            bt.redo[redo.min(BATCH - 1)] = k as u16;
            redo += usize::from(!inside);
        }
        for &k in &bt.redo[..redo.min(BATCH)] {
            let k = usize::from(k).min(BATCH - 1);
            let (x, y) = sun::unit_disc(draws, ray(k));
            bt.a[k] = half_angle * x;
            bt.b[k] = half_angle * y;
        }
    } else {
        for k in 0..m {
            (bt.a[k], bt.b[k]) = spec.sunshape.offset(draws, ray(k));
        }
    }
    for k in 0..m {
        bt.u[k] = tilt(c.s, c.e1, c.e2, bt.a[k], bt.b[k]);
    }
    // 2. The mirror: the design parabola in closed form for the whole batch, else Newton per ray.
    t.drawn += m as u64;
    if surface.is_design {
        for k in 0..m {
            let (met, h) = surface.design_hit([0.0, bt.oy[k], bt.oz[k]], bt.u[k]);
            bt.alive[k] = met && surface.contains(h.y, h.z);
            bt.point[k] = h.point;
            bt.normal[k] = h.normal;
            bt.strip[k] = c.strips.of(h.z) as u16;
            bt.band[k] = c.bands.of(h.y) as u16;
        }
    } else {
        for k in 0..m {
            bt.alive[k] = false;
            match surface.intersect([0.0, bt.oy[k], bt.oz[k]], bt.u[k]) {
                Intersection::Hit(h) => {
                    bt.alive[k] = true;
                    bt.point[k] = h.point;
                    bt.normal[k] = h.normal;
                    bt.strip[k] = c.strips.of(h.z) as u16;
                    bt.band[k] = c.bands.of(h.y) as u16;
                }
                Intersection::OffMirror => {}
                Intersection::Unconverged => {
                    t.on_mirror += 1;
                    t.unconverged += 1;
                }
            }
        }
    }
    for k in 0..m {
        if bt.alive[k] {
            t.on_mirror += 1;
            t.strip_rays[usize::from(bt.strip[k])] += 1;
            t.band_rays[usize::from(bt.band[k])] += 1;
        }
    }
    // 3. Shading by a cylinder about the receiver axis on the way in.
    if let Some(radius) = spec.shading_radius {
        for k in 0..m {
            if bt.alive[k] && rec.cylinder_t(bt.point[k], bt.u[k], radius).is_some() {
                t.blocked += 1;
                bt.alive[k] = false;
            }
        }
    }
    // 4. Reflection about the normal turned by the slope error, the reflected ray turned by the
    // specularity error.
    if spec.slope_error > 0.0 {
        for k in 0..m {
            let (ga, gb) = draws.normal_pair(ray(k), SLOT_SLOPE);
            let (n1, n2) = perpendicular_frame(bt.normal[k]);
            bt.normal[k] = tilt(bt.normal[k], n1, n2, spec.slope_error * ga, spec.slope_error * gb);
        }
    }
    for k in 0..m {
        // Incoming v = −u reflected: r = v − 2 (v·n) n.
        let (u, n) = (bt.u[k], bt.normal[k]);
        let vn = -dot(u, n);
        bt.r[k] = [-u[0] - 2.0 * vn * n[0], -u[1] - 2.0 * vn * n[1], -u[2] - 2.0 * vn * n[2]];
    }
    if spec.specularity_error > 0.0 {
        for k in 0..m {
            let (ga, gb) = draws.normal_pair(ray(k), SLOT_SPECULARITY);
            let (r1, r2) = perpendicular_frame(bt.r[k]);
            bt.r[k] = tilt(bt.r[k], r1, r2, spec.specularity_error * ga, spec.specularity_error * gb);
        }
    }
    // 5. The receiver, and the tally.
    for k in 0..m {
        bt.fate[k] = rec.fate(bt.point[k], bt.r[k]);
    }
    for k in 0..m {
        if !bt.alive[k] {
            continue;
        }
        match bt.fate[k] {
            Fate::Hit { s: s_axial, around } => {
                t.hits += 1;
                t.strip_hits[usize::from(bt.strip[k])] += 1;
                t.band_hits[usize::from(bt.band[k])] += 1;
                let ka = c.angles.of_angle(around);
                let kz = c.axial.of(s_axial);
                t.flux[ka * spec.flux_axial_bins + kz] += 1;
            }
            Fate::EndLoss => t.end_losses += 1,
            Fate::Miss => t.misses += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn design(f: f64, width: f64, length: f64) -> DeviationSurface {
        let y = [-width / 2.0, width / 2.0];
        let z = [-length / 2.0, length / 2.0];
        DeviationSurface::new(&y, &z, f, &[0.0; 4], &[0.0; 4], &[0.0; 4], &[0.0; 4]).unwrap()
    }

    fn spec(rays: u64, slope_error: f64) -> TraceSpec {
        TraceSpec {
            sun: sun::sun_vector(0.0, 0.0),
            sunshape: Sunshape::pillbox(4.65e-3).unwrap(),
            slope_error,
            specularity_error: 0.0,
            receiver: Receiver::new([1.71, 0.0, 0.0], [0.0, 0.0, 1.0], 0.035, -6.5, 6.5).unwrap(),
            shading_radius: None,
            rays,
            seed: 7,
            strips: 12,
            bands: 10,
            flux_angle_bins: 36,
            flux_axial_bins: 12,
        }
    }

    #[test]
    fn the_cheap_angle_bin_is_atan2s() {
        // Every direction on a fine circle (and the axes, and near-edge angles): the estimate is
        // within its stated error, and the bin equals the exact angle's for 72 and 7 bins.
        for n in [72, 7] {
            let bins = Bins::new(-std::f64::consts::PI, std::f64::consts::PI, n);
            for k in 0..200_000 {
                let phi = -std::f64::consts::PI + std::f64::consts::TAU * k as f64 / 200_000.0;
                for r in [0.035, 1e-300, 7.0] {
                    let around = [r * phi.cos(), r * phi.sin()];
                    let exact = receiver::angle(around);
                    let d = (approximate_angle(around) - exact).abs();
                    assert!(d < 1.51e-3 || (d - std::f64::consts::TAU).abs() < 1.51e-3, "{phi}: {d}");
                    assert_eq!(bins.of_angle(around), bins.of(exact), "{phi}");
                }
            }
            for around in [[1.0, 0.0], [-1.0, 0.0], [-1.0, -0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]] {
                assert_eq!(bins.of_angle(around), bins.of(receiver::angle(around)), "{around:?}");
            }
        }
    }

    #[test]
    fn every_ray_on_the_mirror_is_accounted_for() {
        let s = design(1.71, 5.77, 12.0);
        let sp = spec(200_000, 4e-3);
        let t = trace(&s, &sp, 0..chunk_count(sp.rays)).unwrap();
        assert_eq!(t.drawn, sp.rays);
        assert_eq!(t.on_mirror, t.blocked + t.hits + t.misses + t.end_losses + t.unconverged);
        assert_eq!(t.strip_rays.iter().sum::<u64>(), t.on_mirror);
        assert_eq!(t.flux.iter().sum::<u64>(), t.hits);
        // The sampling rectangle is barely wider than the mirror's shadow.
        assert!(t.on_mirror as f64 > 0.99 * t.drawn as f64);
    }

    #[test]
    fn a_perfect_parabola_with_a_pillbox_sun_loses_nothing() {
        // 70 mm at 2.93 m (the rim) subtends ±11.9 mrad > 4.65 mrad: every ray hits.
        let s = design(1.71, 5.77, 12.0);
        let sp = spec(100_000, 0.0);
        let t = trace(&s, &sp, 0..chunk_count(sp.rays)).unwrap();
        assert_eq!(t.hits, t.on_mirror);
    }

    #[test]
    fn the_batched_design_path_is_newtons_on_the_same_parabola() {
        // The same zero surface traced in closed form (batched) and by Newton's method per ray: the
        // same rays on the mirror, and the same fates but for rays within rounding (~1e-15 m) of
        // the tube's edge, of which 300k rays hold none in expectation (allow 2).
        let s = design(1.71, 5.77, 12.0);
        let mut newton = s.clone();
        newton.is_design = false;
        let mut sp = spec(300_000, 2e-3);
        sp.specularity_error = 1e-3;
        let (a, b) =
            (trace(&s, &sp, 0..chunk_count(sp.rays)).unwrap(), trace(&newton, &sp, 0..chunk_count(sp.rays)).unwrap());
        assert_eq!((a.drawn, a.on_mirror, a.unconverged, b.unconverged), (b.drawn, b.on_mirror, 0, 0));
        assert_eq!(a.strip_rays, b.strip_rays);
        assert!(a.hits.abs_diff(b.hits) <= 2 && a.end_losses.abs_diff(b.end_losses) <= 2, "{a:?} {b:?}");
        assert!(a.misses > 100, "2 mrad slope error loses ~0.1 % of the rays");
    }

    #[test]
    fn a_chunk_partly_filled_is_traced_to_its_last_ray() {
        // Rays not a multiple of the batch or the chunk: every drawn ray is counted once.
        let s = design(1.71, 5.77, 12.0);
        for rays in [1, 255, 257, CHUNK_RAYS + 3] {
            let sp = spec(rays, 1e-3);
            let t = trace(&s, &sp, 0..chunk_count(rays)).unwrap();
            assert_eq!(t.drawn, rays);
            assert_eq!(t.on_mirror, t.hits + t.misses + t.end_losses);
        }
    }

    #[test]
    fn the_batched_disc_is_the_per_ray_disc() {
        // The tracer's batch draws a first attempt for every ray and redraws the rays outside from
        // the start (sun::unit_disc): a ray inside at once gets that point from both.
        let draws = ChunkDraws::new(7, 0);
        let mut outside = 0;
        for ray in 0..10_000u64 {
            let (x, y, inside) = sun::disc_attempt(&draws, ray, SLOT_DISC);
            let (px, py) = sun::unit_disc(&draws, ray);
            if inside {
                assert_eq!((x, y), (px, py));
            } else {
                outside += 1;
                assert!(px * px + py * py < 1.0);
            }
        }
        // 1 − π/4 = 21.5 % fall outside at the first attempt (binomial, 5 σ)
        let f = outside as f64 / 10_000.0;
        assert!((f - (1.0 - std::f64::consts::FRAC_PI_4)).abs() < 5.0 * (0.215f64 * 0.785 / 10_000.0).sqrt());
    }

    #[test]
    fn chunks_traced_apart_sum_to_the_whole() {
        let s = design(1.71, 5.77, 12.0);
        let sp = spec(300_000, 3e-3);
        let whole = trace(&s, &sp, 0..chunk_count(sp.rays)).unwrap();
        let mut parts = trace(&s, &sp, 0..2).unwrap();
        parts.add(&trace(&s, &sp, 2..chunk_count(sp.rays)).unwrap());
        assert_eq!(whole, parts);
    }
}
