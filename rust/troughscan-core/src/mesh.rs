//! An indexed triangle mesh (float64 vertices, u32 indices), validated on construction.

use crate::error::CoreError;
use crate::geom::{cross, norm, sub, V3};

#[derive(Clone, Debug)]
pub struct Mesh {
    pub vertices: Vec<V3>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Validate and build: at least one triangle, finite vertices, indices in range.
    pub fn new(vertices: Vec<V3>, triangles: Vec<[u32; 3]>) -> Result<Self, CoreError> {
        if triangles.is_empty() {
            return Err(CoreError::invalid("triangles", "mesh has no triangles"));
        }
        if let Some(i) = vertices.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(CoreError::invalid("vertices", format!("vertex {i} is not finite")));
        }
        let n = vertices.len() as u64;
        if let Some(i) = triangles.iter().position(|t| t.iter().any(|&k| k as u64 >= n)) {
            return Err(CoreError::invalid(
                "triangles",
                format!("triangle {i} references a vertex index ≥ {n}"),
            ));
        }
        Ok(Mesh { vertices, triangles })
    }

    #[inline(always)]
    pub fn corners(&self, tri: usize) -> [V3; 3] {
        let t = self.triangles[tri];
        [self.vertices[t[0] as usize], self.vertices[t[1] as usize], self.vertices[t[2] as usize]]
    }

    /// Unit geometric normal by the right-hand rule on the vertex order (zero if degenerate).
    pub fn face_normal(&self, tri: usize) -> V3 {
        let [a, b, c] = self.corners(tri);
        let n = cross(sub(b, a), sub(c, a));
        let l = norm(n);
        if l > 0.0 {
            [n[0] / l, n[1] / l, n[2] / l]
        } else {
            [0.0; 3]
        }
    }

    pub fn nbytes(&self) -> usize {
        self.vertices.len() * std::mem::size_of::<V3>() + self.triangles.len() * 12
    }
}
