//! The receiver: a tube (cylinder) of outer radius `radius` about an axis, of finite length along it;
//! and the same test for a cylinder shading the incoming rays (the tube itself, or its glass envelope).

use crate::error::CoreError;
use crate::geom::{cross, dot, normalize, V3};

/// Where a reflected ray ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// On the tube at axial coordinate `s` (m from the axis point), and at `around` (m): the hit's
    /// offset from the axis along the reference facing the vertex and along `axis × reference`, so
    /// its angle around the tube is [`angle`]`(around)` (rad, 0 facing the vertex, positive toward
    /// +y for the default axis).
    Hit { s: f64, around: [f64; 2] },
    /// It meets the (infinite) cylinder beyond the tube's ends.
    EndLoss,
    /// It passes the cylinder.
    Miss,
}

/// A receiver tube: axis through `point` along `axis` (unit), outer `radius`, and its extent
/// `[s_min, s_max]` along the axis from `point` (m).
#[derive(Clone, Copy, Debug)]
pub struct Receiver {
    pub point: V3,
    pub axis: V3,
    pub radius: f64,
    pub s_min: f64,
    pub s_max: f64,
    /// The angle reference: the direction perpendicular to the axis facing the vertex (−x), and
    /// `axis × reference`.
    reference: (V3, V3),
}

impl Receiver {
    pub fn new(point: V3, axis: V3, radius: f64, s_min: f64, s_max: f64) -> Result<Self, CoreError> {
        if point.iter().any(|v| !v.is_finite()) {
            return Err(CoreError::invalid("receiver_axis", "point contains NaN or inf"));
        }
        let a = normalize(axis);
        if !(a[2].abs() > 0.5) || axis.iter().any(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                "receiver_axis",
                "direction must run along the collector (|z| component > 0.5)",
            ));
        }
        if !(radius > 0.0 && radius < 1.0) {
            return Err(CoreError::invalid("receiver_diameter", format!("radius must be in (0, 1) m, got {radius}")));
        }
        if !(s_max > s_min) || !s_min.is_finite() || !s_max.is_finite() {
            return Err(CoreError::invalid("receiver_length", format!("needs s_min < s_max, got [{s_min}, {s_max}]")));
        }
        let minus_x = [-1.0, 0.0, 0.0];
        let r0 = normalize([minus_x[0] - a[0] * dot(minus_x, a), -a[1] * dot(minus_x, a), -a[2] * dot(minus_x, a)]);
        Ok(Receiver { point, axis: a, radius, s_min, s_max, reference: (r0, cross(a, r0)) })
    }

    /// The smallest `t > 0` where `h + t·r` meets the infinite cylinder of `radius` about the axis.
    #[inline(always)]
    pub fn cylinder_t(&self, h: V3, r: V3, radius: f64) -> Option<f64> {
        let e = self.axis;
        let w = [h[0] - self.point[0], h[1] - self.point[1], h[2] - self.point[2]];
        let we = dot(w, e);
        let re = dot(r, e);
        let wp = [w[0] - we * e[0], w[1] - we * e[1], w[2] - we * e[2]];
        let rp = [r[0] - re * e[0], r[1] - re * e[1], r[2] - re * e[2]];
        let a = dot(rp, rp);
        let b = 2.0 * dot(wp, rp);
        let c = dot(wp, wp) - radius * radius;
        if !(a > 0.0) || c <= 0.0 {
            return None;
        }
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 || b >= 0.0 {
            return None;
        }
        Some((-b - disc.sqrt()) / (2.0 * a))
    }

    /// Trace the ray `h + t·r` (t > 0) to the tube.
    #[inline(always)]
    pub fn fate(&self, h: V3, r: V3) -> Fate {
        let Some(t) = self.cylinder_t(h, r, self.radius) else { return Fate::Miss };
        let q = [h[0] + t * r[0] - self.point[0], h[1] + t * r[1] - self.point[1], h[2] + t * r[2] - self.point[2]];
        let s = dot(q, self.axis);
        if s < self.s_min || s > self.s_max {
            return Fate::EndLoss;
        }
        Fate::Hit { s, around: [dot(q, self.reference.0), dot(q, self.reference.1)] }
    }
}

/// The angle (rad, in [−π, π]) of a hit's `around` offset ([`Fate::Hit`]).
pub fn angle(around: [f64; 2]) -> f64 {
    around[1].atan2(around[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_at_the_axis_hits_facing_the_vertex() {
        let r = Receiver::new([1.71, 0.0, 0.0], [0.0, 0.0, 1.0], 0.035, -6.0, 6.0).unwrap();
        match r.fate([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]) {
            Fate::Hit { s, around } => {
                assert!((s - 1.0).abs() < 1e-12);
                assert!(angle(around).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(r.fate([0.0, 0.036, 0.0], [1.0, 0.0, 0.0]), Fate::Miss);
        assert_eq!(r.fate([0.0, 0.0, 5.9], [1.0, 0.0, 0.2]), Fate::EndLoss);
        assert_eq!(r.fate([3.0, 0.0, 0.0], [1.0, 0.0, 0.0]), Fate::Miss); // moving away
        assert!(Receiver::new([1.71, 0.0, 0.0], [1.0, 0.0, 0.0], 0.035, -6.0, 6.0).is_err());
    }
}
