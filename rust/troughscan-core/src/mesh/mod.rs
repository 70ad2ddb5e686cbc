//! The reference surface: an indexed triangle mesh (float64 vertices, u32 indices), validated on
//! construction (this file); its bounding-volume hierarchy and ray casting ([`bvh`]); its edge
//! adjacency, open boundary and orientation ([`topology`]); closest points with feature and sign
//! ([`closest`], on the 4-wide query hierarchy of [`wide`]).

pub mod bvh;
pub mod closest;
pub mod raycast;
pub mod topology;
pub mod wide;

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
            return Err(CoreError::invalid("triangles", format!("triangle {i} references a vertex index ≥ {n}")));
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
        unit_normal(a, b, c)
    }

    /// A regular grid surface of `nu × nv` quads, each split into two triangles sharing the
    /// grid's vertices; vertex `(i, j)` (0 ≤ i ≤ nu, 0 ≤ j ≤ nv) is at `position(i, j)`.
    /// Triangles are counter-clockwise in (i, j).
    pub fn grid(nu: usize, nv: usize, position: impl Fn(usize, usize) -> V3) -> Result<Self, CoreError> {
        let mut v = Vec::with_capacity((nu + 1) * (nv + 1));
        for j in 0..=nv {
            for i in 0..=nu {
                v.push(position(i, j));
            }
        }
        let w = (nu + 1) as u32;
        let mut t = Vec::with_capacity(2 * nu * nv);
        for j in 0..nv as u32 {
            for i in 0..nu as u32 {
                let a = j * w + i;
                t.push([a, a + 1, a + w + 1]);
                t.push([a, a + w + 1, a + w]);
            }
        }
        Mesh::new(v, t)
    }

    pub fn nbytes(&self) -> usize {
        self.vertices.len() * std::mem::size_of::<V3>() + self.triangles.len() * 12
    }
}

/// Unit normal of triangle `(a, b, c)` by the right-hand rule (zero if degenerate):
/// [`Mesh::face_normal`] from the corners.
#[inline]
pub fn unit_normal(a: V3, b: V3, c: V3) -> V3 {
    let n = cross(sub(b, a), sub(c, a));
    let l = norm(n);
    if l > 0.0 {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0; 3]
    }
}

/// A bare parabolic shell x = y²/(4f) of the prototype's size (f = 1.71 m, aperture 5.77 m,
/// z from `z0` to `z1`), `ny × nz` quads: the test and benchmark surface of the kernels.
#[doc(hidden)]
pub fn trough_shell(ny: usize, nz: usize, z0: f64, z1: f64) -> Mesh {
    let f = 1.71;
    Mesh::grid(ny, nz, |i, j| {
        let y = -2.885 + 5.77 * i as f64 / ny as f64;
        [y * y / (4.0 * f), y, z0 + (z1 - z0) * j as f64 / nz as f64]
    })
    .expect("a finite grid")
}
