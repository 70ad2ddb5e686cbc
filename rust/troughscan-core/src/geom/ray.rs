//! The watertight ray–triangle test shared by every ray caster.

use super::{cross, dot, sub, V3};

/// The edge-function sign test of a watertight ray–triangle test: with `w` the three edge
/// functions, the ray passes through the triangle when they do not have mixed signs (zero
/// counts as either sign, so a ray through a shared edge hits at least one of its two
/// triangles). Returns their sum (the determinant) then, `None` on a miss or a zero determinant.
#[inline(always)]
pub fn edge_determinant(w0: f64, w1: f64, w2: f64) -> Option<f64> {
    if (w0 < 0.0 || w1 < 0.0 || w2 < 0.0) && (w0 > 0.0 || w1 > 0.0 || w2 > 0.0) {
        return None;
    }
    let det = w0 + w1 + w2;
    (det != 0.0).then_some(det)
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
    let det = edge_determinant(w0, w1, w2)?;
    // Hit point relative to o is (w0 a + w1 b + w2 c) / det; its projection on d gives t.
    let num = w0 * dot(a, d) + w1 * dot(b, d) + w2 * dot(c, d);
    let t = num / (det * dot(d, d));
    if t > t_min && t < t_max {
        Some(t)
    } else {
        None
    }
}
