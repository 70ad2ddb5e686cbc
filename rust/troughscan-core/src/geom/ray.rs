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

/// [`ray_triangle`] (with `t_min = 0`, `t_max = ∞`) on `L` triangles at once, lane `i` being the
/// triangle of corners `(v[0][·][i], v[1][·][i], v[2][·][i])` (corner, axis, lane): the same
/// float64 operations in the same order lane by lane, so each lane's `t` is bit for bit the one
/// [`ray_triangle`] returns, and `f64::INFINITY` where it returns `None`. No branch per lane, so
/// the lanes vectorise; for leaves of a hierarchy stored lane-major.
#[inline(always)]
pub fn ray_triangles<const L: usize>(o: V3, d: V3, v: &[[[f64; L]; 3]; 3]) -> [f64; L] {
    let dd = dot(d, d);
    let mut out = [f64::INFINITY; L];
    for (i, t_out) in out.iter_mut().enumerate() {
        let a = [v[0][0][i] - o[0], v[0][1][i] - o[1], v[0][2][i] - o[2]];
        let b = [v[1][0][i] - o[0], v[1][1][i] - o[1], v[1][2][i] - o[2]];
        let c = [v[2][0][i] - o[0], v[2][1][i] - o[1], v[2][2][i] - o[2]];
        let w0 = dot(d, cross(b, c));
        let w1 = dot(d, cross(c, a));
        let w2 = dot(d, cross(a, b));
        // edge_determinant's test without its branches
        let mixed = ((w0 < 0.0) | (w1 < 0.0) | (w2 < 0.0)) & ((w0 > 0.0) | (w1 > 0.0) | (w2 > 0.0));
        let det = w0 + w1 + w2;
        let num = w0 * dot(a, d) + w1 * dot(b, d) + w2 * dot(c, d);
        let t = num / (det * dd);
        let hit = !mixed & (det != 0.0) & (t > 0.0) & (t < f64::INFINITY);
        *t_out = if hit { t } else { f64::INFINITY };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lanes_are_bitwise_the_single_test() {
        // Random triangles and rays, and rays through their corners and edge midpoints (the
        // ties and grazing cases), with zero direction components among them.
        let rng = crate::scanner::rng::Counter::new(17, 0);
        let mut hits = 0;
        for k in 0..20_000u64 {
            let u = |j: u64| rng.uniform(k, j) * 2.0 - 1.0;
            let v: [[[f64; 4]; 3]; 3] = std::array::from_fn(|c| {
                std::array::from_fn(|a| std::array::from_fn(|i| u(9 * i as u64 + 3 * c as u64 + a as u64)))
            });
            let o = [u(40) * 3.0, u(41) * 3.0, u(42) * 3.0];
            let corner = |c: usize, i: usize| [v[c][0][i], v[c][1][i], v[c][2][i]];
            let mut d = match k % 4 {
                0 => [u(43), u(44), u(45)],
                1 => sub(corner(0, 0), o),
                2 => {
                    let (p, q) = (corner(1, 1), corner(2, 1));
                    [0.5 * (p[0] + q[0]) - o[0], 0.5 * (p[1] + q[1]) - o[1], 0.5 * (p[2] + q[2]) - o[2]]
                }
                _ => sub(corner(2, 3), o),
            };
            if k % 7 == 0 {
                d[(k / 7 % 3) as usize] = 0.0;
            }
            let lanes = ray_triangles(o, d, &v);
            for (i, &lane) in lanes.iter().enumerate() {
                let one = ray_triangle(o, d, corner(0, i), corner(1, i), corner(2, i), 0.0, f64::INFINITY);
                assert_eq!(one.map(f64::to_bits), (lane < f64::INFINITY).then_some(lane.to_bits()), "{k} {i}");
                hits += usize::from(one.is_some());
            }
        }
        assert!(hits > 8_000, "{hits}");
    }
}
