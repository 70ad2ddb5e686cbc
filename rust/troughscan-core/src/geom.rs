//! Small vector helpers and the watertight ray–triangle test shared by every ray caster.

pub type V3 = [f64; 3];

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

/// Nearest-hit test of the ray `o + t d` against triangle `(v0, v1, v2)`; double-sided.
///
/// The three edge functions are the triple products `d · (p_i × p_j)` of the vertices taken
/// relative to the ray origin. Two triangles that share an edge evaluate the *same* cross product
/// with the vertex order swapped, which in IEEE arithmetic is the exact negation; with the
/// inclusive sign test below a ray through a shared edge therefore hits at least one of the two
/// triangles and never slips through (watertight), whatever the triangles' orientation.
/// Returns `t` (in units of `|d|`) when `t_min < t < t_max`.
#[inline(always)]
pub fn ray_triangle(o: V3, d: V3, v0: V3, v1: V3, v2: V3, t_min: f64, t_max: f64) -> Option<f64> {
    let a = sub(v0, o);
    let b = sub(v1, o);
    let c = sub(v2, o);
    let w0 = dot(d, cross(b, c));
    let w1 = dot(d, cross(c, a));
    let w2 = dot(d, cross(a, b));
    if (w0 < 0.0 || w1 < 0.0 || w2 < 0.0) && (w0 > 0.0 || w1 > 0.0 || w2 > 0.0) {
        return None;
    }
    let det = w0 + w1 + w2;
    if det == 0.0 {
        return None;
    }
    // Hit point relative to o is (w0 a + w1 b + w2 c) / det; its projection on d gives t.
    let num = w0 * dot(a, d) + w1 * dot(b, d) + w2 * dot(c, d);
    let t = num / (det * dot(d, d));
    if t > t_min && t < t_max {
        Some(t)
    } else {
        None
    }
}
