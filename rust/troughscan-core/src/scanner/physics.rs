//! The measurement physics of a phase-shift (AMCW) terrestrial laser scanner, applied to a cast
//! grid ([`crate::scanner::grid_cast`]): which rays return a point, and with which error.
//!
//! Every term is switchable and documented on [`ErrorModel`]; its defaults live in the Python
//! scanner profile. Random draws come from [`crate::scanner::rng::Counter`] keyed by (seed, scan, pixel),
//! so a scan is bit-identical for any number of threads.

use rayon::prelude::*;
use std::f64::consts::PI;

use crate::error::CoreError;
use crate::geom::{add, cross, dot, mat_vec, normalize, scale, V3};
use crate::memory;
use crate::mesh::bvh::Bvh;
use crate::mesh::raycast::{RayIndex, RayStack};
use crate::scanner::grid_cast::{GridHits, GridSpec, NO_HIT};
use crate::scanner::rng::Counter;

/// Bits of [`SimulatedScan::flags`].
pub const FLAG_MIXED: u8 = 1;
pub const FLAG_SPECULAR: u8 = 2;
pub const FLAG_MULTIPATH: u8 = 4;

/// Optical behaviour of one part of the scene.
#[derive(Clone, Debug)]
pub struct Material {
    /// Diffuse reflectance ρ at the laser wavelength (0..1]; 0 returns nothing.
    pub reflectance: f64,
    /// Multiplier on the datasheet ranging noise (1 for a diffuse target; several for the
    /// partially specular metal of the paper).
    pub noise_factor: f64,
    /// Near-normal specular artifacts (paper Fig. 3): within `half_angle` (rad) of normal
    /// incidence the range gets an extra error `bias·(1 − θ/half_angle) + sigma·N(0,1)` (m).
    pub specular: Option<Specular>,
}

#[derive(Clone, Copy, Debug)]
pub struct Specular {
    pub half_angle: f64,
    pub bias: f64,
    pub sigma: f64,
}

/// Beam footprint and the mixed pixels it produces at depth edges.
#[derive(Clone, Copy, Debug)]
pub struct Beam {
    /// Beam diameter at the exit window (m) — Focus3D: 3.0 mm.
    pub exit_diameter: f64,
    /// Full-angle divergence (rad) — Focus3D: 0.19 mrad.
    pub divergence: f64,
    /// Sub-rays sampling the footprint where a depth edge is near.
    pub samples: usize,
    /// Range step between neighbouring pixels that marks a depth edge (m).
    pub edge_threshold: f64,
    /// Modulation wavelength of the phase measurement (m): returns mix as phasors
    /// `Σ A_k exp(i 4π R_k / λ)`.
    pub modulation_wavelength: f64,
}

/// Multiple reflections in the corner between a rib and the shell (paper Figs. 10–12): points of
/// the listed parts within `width` of a corner plane come back too far, with probability
/// `probability·(1 − d/width)` and an excess range uniform in `(0, max_excess)`.
#[derive(Clone, Debug)]
pub struct Multipath {
    /// Corner planes as (unit normal, offset): the corner is where `n·x = offset` (world frame).
    pub planes: Vec<(V3, f64)>,
    pub width: f64,
    pub probability: f64,
    pub max_excess: f64,
    /// Bit `p` set: part `p` is affected.
    pub part_mask: u64,
}

/// The error model of one scan.
#[derive(Clone, Debug)]
pub struct ErrorModel {
    /// Ranging noise σ = a·(ρ cos θ / R²)^(−β) · noise_factor / √quality (m, R in m); off: σ = 0.
    pub range_noise: bool,
    pub noise_a: f64,
    pub noise_beta: f64,
    pub quality: u32,
    /// Systematic range offset of this scan (m), added to every range.
    pub range_offset: f64,
    /// 1σ noise of each angle encoder (rad); 0 disables.
    pub angular_sigma: f64,
    pub beam: Option<Beam>,
    pub specular: bool,
    pub multipath: Option<Multipath>,
    /// Returns outside `[min_range, max_range]` (m) or beyond `max_incidence` (rad) are dropped.
    pub min_range: f64,
    pub max_range: f64,
    pub max_incidence: f64,
}

/// Points a scanner would export plus the ground truth of each (the truth fields are empty when
/// [`simulate`] was asked for none).
#[derive(Clone, Debug, Default)]
pub struct SimulatedScan {
    /// Measured points in the scanner frame, flat `[x0, y0, z0, x1, …]` (m).
    pub points: Vec<f64>,
    pub row: Vec<i32>,
    pub col: Vec<i32>,
    pub intensity: Vec<f32>,
    /// True hit points in the world frame, flat like `points` (m).
    pub true_point: Vec<f64>,
    pub triangle: Vec<u32>,
    pub incidence: Vec<f64>,
    pub true_range: Vec<f64>,
    pub flags: Vec<u8>,
}

/// Everything the physics needs besides the grid hits.
pub struct Scene<'a> {
    pub bvh: &'a Bvh,
    /// The 4-wide ray index of `bvh` ([`RayIndex::new`]), for the sub-beams of mixed pixels.
    pub rays: &'a RayIndex,
    /// Part label of each triangle (indexes `materials`).
    pub parts: &'a [u8],
    pub materials: &'a [Material],
}

/// Refuse part labels that are not one per triangle of `bvh`'s mesh, each with a material.
pub fn check_scene(bvh: &Bvh, parts: &[u8], materials: &[Material]) -> Result<(), CoreError> {
    let ntri = bvh.mesh.triangles.len();
    if parts.len() != ntri {
        return Err(CoreError::invalid("parts", format!("expected {ntri} labels, got {}", parts.len())));
    }
    if let Some(&p) = parts.iter().find(|&&p| p as usize >= materials.len()) {
        return Err(CoreError::invalid("parts", format!("label {p} has no material")));
    }
    Ok(())
}

/// Turn the cast grid into measured points, with the truth behind each when `truth` (else the
/// truth fields of the result are empty: a campaign written without its ground truth neither
/// stores nor allocates it). The points do not depend on `truth`. (One function: the two passes
/// over the grid and the row slices of the preallocated outputs that let the second pass write in
/// place.)
// (the scene, the cast grid and the scanner's pose and model: each a separate input of one scan)
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    scene: &Scene, hits: &GridHits, spec: &GridSpec, origin: V3, r_world_scan: &[[f64; 3]; 3], model: &ErrorModel,
    seed: u64, scan_id: u64, truth: bool,
) -> Result<SimulatedScan, CoreError> {
    check_scene(scene.bvh, scene.parts, scene.materials)?;
    let ntri = scene.bvh.mesh.triangles.len();
    if hits.shape() != (spec.nrows, spec.ncols) {
        return Err(CoreError::invalid("hits", "size does not match the grid"));
    }
    if model.quality == 0 {
        return Err(CoreError::invalid("quality", "must be ≥ 1"));
    }
    let rng = Counter::new(seed, scan_id);
    let tables = Tables {
        el: (0..spec.nrows).into_par_iter().map(|r| spec.elevation(r).sin_cos()).collect(),
        az: (0..spec.ncols).into_par_iter().map(|c| spec.azimuth(c).sin_cos()).collect(),
        normals: (0..ntri).into_par_iter().map(|t| scene.bvh.mesh.face_normal(t)).collect(),
        spiral: model.beam.as_ref().map_or_else(Vec::new, |b| spiral(b.samples)),
        cos_max_incidence: model.max_incidence.cos(),
        sqrt_quality: (model.quality as f64).sqrt(),
    };
    let ctx = Ctx { scene, tables: &tables, hits, spec, origin, rot: r_world_scan, model, rng: &rng };
    // Pass 1: which pixels return (cheap geometry only); pass 2 fills preallocated slices, so
    // the output needs no concatenation and keeps row-major order for any thread count.
    let counts: Vec<usize> = (0..spec.nrows)
        .into_par_iter()
        .map(|r| (0..spec.ncols).filter(|&c| ctx.geometry(r, c).is_some()).count())
        .collect();
    let n: usize = counts.iter().sum();
    // points (3 f64), row, col, intensity (4 B); the truth: true points (3 f64), incidence, range
    // (f64), triangle (4 B), flags
    let nt = if truth { n } else { 0 };
    memory::check(
        n as u128 * (3 * 8 + 3 * 4) + nt as u128 * (5 * 8 + 4 + 1),
        &format!("the simulated scan of {n} points"),
    )?;
    let mut all = SimulatedScan {
        points: vec![0.0; 3 * n],
        row: vec![0; n],
        col: vec![0; n],
        intensity: vec![0.0; n],
        true_point: vec![0.0; 3 * nt],
        triangle: vec![0; nt],
        incidence: vec![0.0; nt],
        true_range: vec![0.0; nt],
        flags: vec![0; nt],
    };
    let mut chunks = Vec::with_capacity(spec.nrows);
    {
        let (mut p, mut rw, mut cl, mut it) =
            (&mut all.points[..], &mut all.row[..], &mut all.col[..], &mut all.intensity[..]);
        let (mut tp, mut tr, mut ic, mut rg, mut fl) = (
            &mut all.true_point[..],
            &mut all.triangle[..],
            &mut all.incidence[..],
            &mut all.true_range[..],
            &mut all.flags[..],
        );
        for &k in &counts {
            let kt = if truth { k } else { 0 };
            let (a, p2) = p.split_at_mut(3 * k);
            let (b, rw2) = rw.split_at_mut(k);
            let (c, cl2) = cl.split_at_mut(k);
            let (d, it2) = it.split_at_mut(k);
            let (e, tp2) = tp.split_at_mut(3 * kt);
            let (f, tr2) = tr.split_at_mut(kt);
            let (g, ic2) = ic.split_at_mut(kt);
            let (h, rg2) = rg.split_at_mut(kt);
            let (i, fl2) = fl.split_at_mut(kt);
            chunks.push((a, b, c, d, e, f, g, h, i));
            (p, rw, cl, it, tp, tr, ic, rg, fl) = (p2, rw2, cl2, it2, tp2, tr2, ic2, rg2, fl2);
        }
    }
    chunks.into_par_iter().enumerate().for_each_init(RayStack::new, |stack, (r, chunk)| {
        let (pts, row, col, inten, tpt, tri, inc, rng_, flg) = chunk;
        let mut i = 0;
        for c in 0..spec.ncols {
            if let Some(px) = ctx.pixel(r, c, stack) {
                pts[3 * i..3 * i + 3].copy_from_slice(&px.point);
                row[i] = r as i32;
                col[i] = c as i32;
                inten[i] = px.intensity;
                if truth {
                    tpt[3 * i..3 * i + 3].copy_from_slice(&px.true_point);
                    tri[i] = px.triangle;
                    inc[i] = px.incidence;
                    rng_[i] = px.range;
                    flg[i] = px.flags;
                }
                i += 1;
            }
        }
        debug_assert_eq!(i, row.len());
    });
    Ok(all)
}

/// Received-signal proxy ρ cos θ / R² (R in m).
#[inline]
fn signal(rho: f64, cos_inc: f64, range: f64) -> f64 {
    rho * cos_inc / (range * range)
}

/// Per-scan lookup tables: sin/cos of every row elevation and column azimuth, face normals, the
/// footprint's sub-beam spiral ([`spiral`]), the cosine of the largest incidence returned and √quality.
struct Tables {
    el: Vec<(f64, f64)>,
    az: Vec<(f64, f64)>,
    normals: Vec<V3>,
    spiral: Vec<SubBeam>,
    cos_max_incidence: f64,
    /// √quality: the ranging noise averages `quality` samples.
    sqrt_quality: f64,
}

/// Where sub-beam `s` of `n` samples a beam footprint: at radius `radius · fraction` (fraction =
/// √((s + ½)/n)) and polar angle φ = s·golden angle from the footprint's first axis, given as
/// (cos φ, sin φ). The same for every pixel of a scan.
#[derive(Clone, Copy, Debug)]
struct SubBeam {
    fraction: f64,
    cos_phi: f64,
    sin_phi: f64,
}

/// The golden-angle spiral of `samples` sub-beams (at least one).
fn spiral(samples: usize) -> Vec<SubBeam> {
    let n = samples.max(1);
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|s| {
            let phi = s as f64 * golden;
            SubBeam { fraction: ((s as f64 + 0.5) / n as f64).sqrt(), cos_phi: phi.cos(), sin_phi: phi.sin() }
        })
        .collect()
}

/// `(sin(a + δ), cos(a + δ))` from `(sin a, cos a)` for a small δ (|δ| ≪ 1e-2 rad), to double
/// precision.
#[inline(always)]
fn perturb(sc: (f64, f64), delta: f64) -> (f64, f64) {
    let d2 = delta * delta;
    let sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0));
    let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0);
    (sc.0 * cd + sc.1 * sd, sc.1 * cd - sc.0 * sd)
}

/// Everything a pixel needs, shared by both passes.
struct Ctx<'a> {
    scene: &'a Scene<'a>,
    tables: &'a Tables,
    hits: &'a GridHits,
    spec: &'a GridSpec,
    origin: V3,
    rot: &'a [[f64; 3]; 3],
    model: &'a ErrorModel,
    rng: &'a Counter,
}

/// One returned point.
struct Pixel {
    point: V3,
    intensity: f32,
    true_point: V3,
    triangle: u32,
    incidence: f64,
    range: f64,
    flags: u8,
}

impl Ctx<'_> {
    /// Does pixel `(r, c)` return at all? (triangle, range, world direction, |cos θ|)
    #[inline]
    fn geometry(&self, r: usize, c: usize) -> Option<(u32, f64, V3, f64)> {
        let tri = self.hits.triangle(r, c);
        if tri == NO_HIT {
            return None;
        }
        let range = self.hits.t(r, c);
        if range < self.model.min_range || range > self.model.max_range {
            return None;
        }
        let part = self.scene.parts[tri as usize];
        if self.scene.materials[part as usize].reflectance <= 0.0 {
            return None;
        }
        let (se, ce) = self.tables.el[r];
        let (sa, ca) = self.tables.az[c];
        let d_world = mat_vec(self.rot, [ce * ca, ce * sa, se]);
        let cos_inc = dot(self.tables.normals[tri as usize], d_world).abs().min(1.0);
        if cos_inc < self.tables.cos_max_incidence {
            return None;
        }
        Some((tri, range, d_world, cos_inc))
    }

    /// The point pixel `(r, c)` returns, if any (`stack`: the calling thread's, for the sub-beams).
    fn pixel(&self, r: usize, c: usize, stack: &mut RayStack) -> Option<Pixel> {
        let (tri, range, d_world, cos_inc) = self.geometry(r, c)?;
        let (scene, hits, spec, model, rng, origin) =
            (self.scene, self.hits, self.spec, self.model, self.rng, self.origin);
        let idx = r * spec.ncols + c;
        let part = scene.parts[tri as usize];
        let mat = &scene.materials[part as usize];
        let incidence = cos_inc.acos();
        let (se, ce) = self.tables.el[r];
        let (sa, ca) = self.tables.az[c];
        let key = idx as u64;
        let mut flags = 0u8;
        let true_point = add(origin, scale(d_world, range));

        // Mixed pixels: the footprint straddles a depth edge.
        let mut measured = range;
        if let Some(beam) = &model.beam {
            if at_depth_edge(hits, spec, r, c, range, beam.edge_threshold) {
                if let Some(mixed) = footprint_range(scene, &self.tables.spiral, origin, d_world, range, beam, stack) {
                    if (mixed - range).abs() > 1e-4 {
                        measured = mixed;
                        flags |= FLAG_MIXED;
                    }
                }
            }
        }

        // (the pair of slot 0 is the ranging noise's and the specular artifact's)
        let normals0 = if model.range_noise || model.specular { rng.normal_pair(key, 0) } else { (0.0, 0.0) };
        let mut error = model.range_offset;
        if model.range_noise {
            let sigma = model.noise_a
                * signal(mat.reflectance, cos_inc.max(1e-3), range).powf(-model.noise_beta)
                * mat.noise_factor
                / self.tables.sqrt_quality;
            error += sigma * normals0.0;
        }
        if model.specular {
            if let Some(sp) = mat.specular {
                if incidence < sp.half_angle {
                    error += sp.bias * (1.0 - incidence / sp.half_angle) + sp.sigma * normals0.1;
                    flags |= FLAG_SPECULAR;
                }
            }
        }
        if let Some(mp) = &model.multipath {
            if part < 64 && (mp.part_mask >> part) & 1 == 1 {
                let dist =
                    mp.planes.iter().map(|(n, off)| (dot(*n, true_point) - off).abs()).fold(f64::INFINITY, f64::min);
                if dist < mp.width && rng.uniform(key, 10) < mp.probability * (1.0 - dist / mp.width) {
                    error += mp.max_excess * rng.uniform(key, 11);
                    flags |= FLAG_MULTIPATH;
                }
            }
        }
        measured += error;

        // Reported angles: the encoders' readings carry their own noise.
        let ((se, ce), (sa, ca)) = if model.angular_sigma > 0.0 {
            let (n_el, n_az) = rng.normal_pair(key, 1);
            (perturb((se, ce), model.angular_sigma * n_el), perturb((sa, ca), model.angular_sigma * n_az))
        } else {
            ((se, ce), (sa, ca))
        };
        // Intensity: received signal on a log scale, 0 at 1e-6 and 1 at 1 (ρ cos θ / R²).
        let s = signal(mat.reflectance, cos_inc, range);
        Some(Pixel {
            point: [measured * ce * ca, measured * ce * sa, measured * se],
            intensity: ((s.log10() + 6.0) / 6.0).clamp(0.0, 1.0) as f32,
            true_point,
            triangle: tri,
            incidence,
            range,
            flags,
        })
    }
}

/// A depth edge: along a row or a column, the range departs from the straight-line prediction of
/// its two neighbours by more than `threshold` (a smooth surface, even at grazing incidence,
/// keeps this second difference small), or a neighbour has no return.
fn at_depth_edge(hits: &GridHits, spec: &GridSpec, r: usize, c: usize, range: f64, threshold: f64) -> bool {
    let n = spec.ncols;
    let at = |rr: usize, cc: usize| hits.t(rr, cc);
    let second = |a: f64, b: f64| !a.is_finite() || !b.is_finite() || (a + b - 2.0 * range).abs() > threshold;
    if r > 0 && r + 1 < spec.nrows && second(at(r - 1, c), at(r + 1, c)) {
        return true;
    }
    let (left, right) = match (c > 0, c + 1 < n) {
        (true, true) => (c - 1, c + 1),
        (false, true) if spec.wraps() => (n - 1, 1),
        (true, false) if spec.wraps() => (c - 1, 0),
        _ => return false,
    };
    second(at(r, left), at(r, right))
}

/// Range a phase-shift scanner reports when its footprint covers several surfaces: the phase of
/// the phasor sum of the sub-beam returns, unwrapped near the central range. Sub-beams sample a
/// Gaussian beam (1/e² radius = footprint radius) on a golden-angle spiral (`spiral`, of
/// `beam.samples`), each cast through the scene's [`RayIndex`] on the thread's `stack`.
fn footprint_range(
    scene: &Scene, spiral: &[SubBeam], origin: V3, d: V3, range: f64, beam: &Beam, stack: &mut RayStack,
) -> Option<f64> {
    let radius = 0.5 * (beam.exit_diameter + beam.divergence * range);
    let helper = if d[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let u = normalize(cross(d, helper));
    let v = cross(d, u);
    let k = 4.0 * PI / beam.modulation_wavelength;
    let (mut re, mut im) = (0.0, 0.0);
    let mut any_other = false;
    for sb in spiral {
        let rho = radius * sb.fraction;
        let off = add(scale(u, rho * sb.cos_phi), scale(v, rho * sb.sin_phi));
        // A parallel sub-beam offset at the target: aim at the offset point at the central range.
        let target = add(add(origin, scale(d, range)), off);
        let dir = normalize([target[0] - origin[0], target[1] - origin[1], target[2] - origin[2]]);
        let Some(h) = scene.rays.cast_on(scene.bvh, origin, dir, f64::INFINITY, stack) else {
            continue;
        };
        let part = scene.parts[h.triangle as usize];
        let mat = &scene.materials[part as usize];
        let nrm = scene.bvh.mesh.face_normal(h.triangle as usize);
        let cos_inc = dot(nrm, dir).abs();
        let weight = (-2.0 * (rho / radius).powi(2)).exp();
        let amp = weight * signal(mat.reflectance, cos_inc, h.t);
        if (h.t - range).abs() > 1e-3 {
            any_other = true;
        }
        let phase = k * (h.t - range);
        re += amp * phase.cos();
        im += amp * phase.sin();
    }
    if !any_other || (re == 0.0 && im == 0.0) {
        return None;
    }
    Some(range + im.atan2(re) / k)
}
