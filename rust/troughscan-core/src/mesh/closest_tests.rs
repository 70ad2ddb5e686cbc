//! Tests of the closest-point queries: brute force agreement, hint independence, the distance
//! bound, the surface walk.

use super::*;
use crate::scanner::rng::Counter;

/// A bumpy height field over the unit square: z = h(i, j), 2 n² triangles, normals +z-ish.
fn bumpy(n: usize, seed: u64) -> Mesh {
    height_field(n, seed, 0.05, 0.0)
}

/// z = amp·N(0,1) per vertex + wave·sin(3x)·cos(2y).
fn height_field(n: usize, seed: u64, amp: f64, wave: f64) -> Mesh {
    let rng = Counter::new(seed, 0);
    Mesh::grid(n, n, |i, j| {
        let k = (j * (n + 1) + i) as u64;
        let (x, y) = (i as f64 / n as f64, j as f64 / n as f64);
        [x, y, amp * rng.normal(k, 0) + wave * (3.0 * x).sin() * (2.0 * y).cos()]
    })
    .unwrap()
}

/// Brute force by a different route: project on the plane, keep it if inside (barycentric
/// by areas), else the nearest of the three segments.
fn brute(m: &Mesh, p: V3) -> (f64, V3) {
    let mut best = (f64::INFINITY, [0.0; 3]);
    for t in 0..m.triangles.len() {
        let [a, b, c] = m.corners(t);
        let n = m.face_normal(t);
        let q = sub(p, scale(n, dot(sub(p, a), n)));
        let inside = [(a, b), (b, c), (c, a)].iter().all(|&(u, v)| dot(cross(sub(v, u), sub(q, u)), n) >= 0.0);
        let mut cands = vec![];
        if inside {
            cands.push(q);
        }
        for (u, v) in [(a, b), (b, c), (c, a)] {
            let e = sub(v, u);
            let s = (dot(sub(p, u), e) / dot(e, e)).clamp(0.0, 1.0);
            cands.push(add(u, scale(e, s)));
        }
        for c in cands {
            let d = norm(sub(p, c));
            if d < best.0 {
                best = (d, c);
            }
        }
    }
    best
}

#[test]
fn agrees_with_brute_force_and_is_hint_independent() {
    let m = bumpy(6, 1);
    let idx = ClosestIndex::from_mesh(m.clone()).unwrap();
    let rng = Counter::new(9, 1);
    let mut seen = [0usize; 3];
    for k in 0..3000u64 {
        let p = [rng.uniform(k, 0) * 1.4 - 0.2, rng.uniform(k, 1) * 1.4 - 0.2, rng.normal(k, 2) * 0.2];
        let (d, c) = brute(&m, p);
        let h = idx.closest(p, f64::INFINITY, u32::MAX).unwrap();
        assert!((h.signed_distance.abs() - d).abs() < 1e-12, "point {k}");
        assert!(norm(sub(h.point, c)) < 1e-9, "point {k}");
        for hint in [0u32, 17, 71] {
            assert_eq!(idx.closest(p, f64::INFINITY, hint), Some(h));
            assert_eq!(idx.closest_from(p, f64::INFINITY, hint, 4), Some(h));
        }
        seen[feature_of(h.region) as usize] += 1;
    }
    assert!(seen.iter().all(|&s| s > 100), "{seen:?}");
}

#[test]
fn max_distance_and_batch() {
    let idx = ClosestIndex::from_mesh(bumpy(4, 2)).unwrap();
    let pts = vec![[0.5, 0.5, 3.0], [0.5, 0.5, 0.4], [0.3, 0.2, -0.5]];
    let got = idx.closest_many(&pts, 1.0).unwrap();
    assert!(got[0].is_none());
    assert!(got[1].unwrap().signed_distance > 0.0);
    assert!(got[2].unwrap().signed_distance < 0.0);
    assert!(idx.closest_many(&pts, -1.0).is_err());
}

#[test]
fn walk_reaches_the_nearest_on_a_smooth_surface() {
    let idx = ClosestIndex::from_mesh(height_field(20, 3, 0.0, 0.1)).unwrap();
    let p = [0.71, 0.33, 0.02];
    let exact = idx.closest(p, f64::INFINITY, u32::MAX).unwrap();
    // Start two triangles away.
    let n1 = idx.topology.neighbor[exact.triangle as usize].into_iter().find(|&o| o != NO_NEIGHBOR).unwrap();
    let n2 = idx.topology.neighbor[n1 as usize].into_iter().find(|&o| o != NO_NEIGHBOR && o != exact.triangle).unwrap();
    let w = idx.walk(p, n2, 16).unwrap();
    assert_eq!(w.id, exact.triangle);
}

/// The walk skips the neighbours that cannot be nearer (those bending away from the point's side
/// of the face, those whose plane is farther): from two triangles away it still reaches the exact
/// nearest triangle, on the convex and the concave side of a curved surface alike.
#[test]
fn walk_reaches_the_nearest_on_both_sides_of_a_curved_surface() {
    let m = height_field(20, 3, 0.0, 0.1);
    let idx = ClosestIndex::from_mesh(m.clone()).unwrap();
    let rng = Counter::new(5, 2);
    let mut sides = [0usize; 2];
    for k in 0..4000u64 {
        let (x, y) = (0.1 + 0.8 * rng.uniform(k, 0), 0.1 + 0.8 * rng.uniform(k, 1));
        let z = 0.1 * (3.0 * x).sin() * (2.0 * y).cos() + 0.01 * rng.normal(k, 2);
        let p = [x, y, z];
        let exact = idx.closest(p, f64::INFINITY, u32::MAX).unwrap();
        let t = exact.triangle as usize;
        let n1 = idx.topology.neighbor[t][(k % 3) as usize];
        let n1 = if n1 == NO_NEIGHBOR { exact.triangle } else { n1 };
        let n2 = idx.topology.neighbor[n1 as usize].into_iter().find(|&o| o != NO_NEIGHBOR && o as usize != t);
        let w = idx.walk(p, n2.unwrap_or(n1), 16).unwrap();
        assert_eq!(w.id, exact.triangle, "point {k}");
        assert!((w.d2.sqrt() - exact.signed_distance.abs()).abs() < 1e-15, "point {k}");
        sides[(exact.signed_distance > 0.0) as usize] += 1;
    }
    assert!(sides.iter().all(|&s| s > 1000), "{sides:?}");
}

#[test]
fn sliver_triangles_are_part_of_the_surface() {
    // Triangle 0 is a sliver 10 m long and 1e-13 m wide (relative altitude 1e-14: degenerate);
    // triangle 1 lies 8.38 m away. A point on the sliver is on the surface, as a ray cast sees it.
    let v = vec![
        [0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0],
        [5.0, 1e-13, 0.0],
        [0.0, 0.0, 8.38],
        [1.0, 0.0, 8.38],
        [0.0, 1.0, 8.38],
    ];
    let m = Mesh::new(v, vec![[0, 1, 2], [3, 4, 5]]).unwrap();
    let idx = ClosestIndex::from_mesh(m).unwrap();
    assert!(idx.topology.degenerate[0]);
    let h = idx.closest([5.0, 0.0, 0.0], f64::INFINITY, u32::MAX).unwrap();
    assert_eq!(h.triangle, 0);
    assert!(h.signed_distance.abs() < 1e-12, "{h:?}");
    // Off the sliver, along its long edge: the distance to that edge.
    let h = idx.closest([3.0, -0.25, 0.0], f64::INFINITY, u32::MAX).unwrap();
    assert_eq!(h.triangle, 0);
    assert!((h.signed_distance.abs() - 0.25).abs() < 1e-12, "{h:?}");
    assert_eq!(h.feature(), Feature::Edge);
    // An isolated sliver has no side: flagged.
    assert!(h.boundary);
    // Beyond its end: its vertex.
    let h = idx.closest([11.0, 0.0, 0.0], f64::INFINITY, u32::MAX).unwrap();
    assert_eq!((h.triangle, h.feature()), (0, Feature::Vertex));
    assert!((h.signed_distance.abs() - 1.0).abs() < 1e-12);
    // A mesh of slivers only is still a surface to measure from.
    let only = Mesh::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], vec![[0, 1, 2]]).unwrap();
    let idx = ClosestIndex::from_mesh(only).unwrap();
    let got = idx.closest_many(&[[1.5, 2.0, 0.0]], f64::INFINITY).unwrap();
    assert!((got[0].unwrap().signed_distance.abs() - 2.0).abs() < 1e-12);
}

/// Distance from `p` to triangle `t` by another route (projection or the nearest of the three
/// segments; segments only for a degenerate triangle).
fn brute_one(m: &Mesh, t: usize, p: V3) -> f64 {
    let [a, b, c] = m.corners(t);
    let n = m.face_normal(t);
    let mut best = f64::INFINITY;
    if n != [0.0; 3] && !crate::mesh::topology::is_degenerate(a, b, c) {
        let q = sub(p, scale(n, dot(sub(p, a), n)));
        if [(a, b), (b, c), (c, a)].iter().all(|&(u, v)| dot(cross(sub(v, u), sub(q, u)), n) >= 0.0) {
            best = norm(sub(p, q));
        }
    }
    for (u, v) in [(a, b), (b, c), (c, a)] {
        let e = sub(v, u);
        let ee = dot(e, e);
        let s = if ee > 0.0 { (dot(sub(p, u), e) / ee).clamp(0.0, 1.0) } else { 0.0 };
        best = best.min(norm(sub(p, add(u, scale(e, s)))));
    }
    best
}

#[test]
fn ties_go_to_the_lowest_triangle_index() {
    // A folded integer grid (many triangles share each vertex and edge) with a duplicate sheet and
    // a degenerate triangle on it; queries on an integer/half-integer lattice meet exact ties at
    // vertices, edges and between the duplicate faces.
    let base = Mesh::grid(4, 4, |i, j| [i as f64, j as f64, if i >= 2 { (i - 2) as f64 } else { 0.0 }]).unwrap();
    let nv = base.vertices.len() as u32;
    let mut v = base.vertices.clone();
    v.extend(base.vertices.iter().copied());
    let mut t: Vec<[u32; 3]> = base.triangles.iter().rev().copied().collect();
    t.extend(base.triangles.iter().map(|x| [x[0] + nv, x[1] + nv, x[2] + nv]));
    t.insert(5, [0, 1, 2]);
    let m = Mesh::new(v, t).unwrap();
    let idx = ClosestIndex::from_mesh(m.clone()).unwrap();
    let rng = Counter::new(11, 0);
    let mut ties = 0;
    for k in 0..800u64 {
        let p = [
            (rng.uniform(k, 0) * 12.0).floor() / 2.0 - 0.5,
            (rng.uniform(k, 1) * 12.0).floor() / 2.0 - 0.5,
            (rng.uniform(k, 2) * 6.0).floor() / 2.0 - 1.0,
        ];
        let d: Vec<f64> = (0..m.triangles.len()).map(|t| brute_one(&m, t, p)).collect();
        let min = d.iter().copied().fold(f64::INFINITY, f64::min);
        // Mathematically tied distances on this lattice agree to rounding; others differ by far more.
        let tied: Vec<usize> = (0..d.len()).filter(|&t| d[t] <= min + 1e-12).collect();
        ties += (tied.len() > 1) as usize;
        let h = idx.closest(p, f64::INFINITY, u32::MAX).unwrap();
        assert_eq!(h.triangle as usize, tied[0], "{p:?}: tied {tied:?}");
        assert!((h.signed_distance.abs() - min).abs() < 1e-12);
        for hint in [0u32, 9, 30] {
            assert_eq!(idx.closest(p, f64::INFINITY, hint), Some(h));
        }
    }
    assert!(ties > 400, "{ties} ties");
}
