//! Geometry shared by every stage: 3-vectors and 3×3 matrices (this file), the one rigid
//! transform ([`rigid`]), the Morton order ([`morton`]), the 6×6 least-squares accumulator of the
//! Gauss–Newton solvers ([`lsq`]), Kabsch/Umeyama for point pairs ([`kabsch`]) and the watertight
//! ray–triangle test ([`ray`]), `atan2` to a bound without libm ([`angle`]). Units: metres and radians.

pub mod angle;
pub mod kabsch;
pub mod lsq;
pub mod morton;
pub mod ray;
pub mod rigid;

pub use rigid::Rigid;

pub type V3 = [f64; 3];
/// A 3×3 matrix, row-major.
pub type M3 = [[f64; 3]; 3];
/// A 6×6 matrix, row-major.
pub type M6 = [[f64; 6]; 6];

#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline(always)]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        [0.0; 3]
    }
}

/// `r · v`.
#[inline(always)]
pub fn mat_vec(r: &M3, v: V3) -> V3 {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

/// `rᵀ · v` (the inverse rotation when `r` is one).
#[inline(always)]
pub fn mat_t_vec(r: &M3, v: V3) -> V3 {
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

pub fn transpose(r: &M3) -> M3 {
    [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]]
}

/// Mean of `points` (at least one), summed in order relative to the first point so that site
/// coordinates (1e6 m) keep their precision.
pub fn mean(points: &[V3]) -> V3 {
    let p0 = points[0];
    let mut s = [0.0; 3];
    for p in points {
        s = add(s, sub(*p, p0));
    }
    let n = points.len() as f64;
    [p0[0] + s[0] / n, p0[1] + s[1] / n, p0[2] + s[2] / n]
}
