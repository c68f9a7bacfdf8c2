//! Convex hull of a support domain: its volume `v_sup` (6.37) and the depth of the material
//! point inside it (the "point inside the convex hull" requirement of fig. 6.5).
//!
//! Fig. 6.5 checks all combinations of four support nodes for a tetrahedron enclosing the
//! point; by Carathéodory's theorem such a tetrahedron exists exactly when the point lies in
//! the convex hull of the support, so we build the hull once (incremental hull, farthest
//! points first, O(n·F) per support) and test the point against every face. This gives the
//! volume criterion (6.37) with the hull volume as `v_sup` at the same time.

use crate::geometry::vec3::{cross, dot, norm};

/// Reusable buffers of [`hull_volume_and_depth`]; no allocation once warmed up.
#[derive(Debug, Default, Clone)]
pub struct HullScratch {
    order: Vec<(f64, u32)>,
    faces: Vec<Face>,
    visible: Vec<usize>,
    horizon: Vec<(u32, u32)>,
}

#[derive(Debug, Clone, Copy)]
struct Face {
    v: [u32; 3],
    /// unit outward normal and offset: a point `y` is outside when `n·y > d`
    n: [f64; 3],
    d: f64,
}

/// Volume of the hull and depth of the origin inside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HullInfo {
    /// Volume of the convex hull of the points.
    pub volume: f64,
    /// Distance from the origin to the nearest hull face, positive inside, negative outside.
    pub depth: f64,
}

#[inline]
fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn make_face(y: &[[f64; 3]], v: [u32; 3], interior: &[f64; 3]) -> Option<Face> {
    let (a, b, c) = (&y[v[0] as usize], &y[v[1] as usize], &y[v[2] as usize]);
    let n = cross(&sub(b, a), &sub(c, a));
    let l = norm(&n);
    if l == 0.0 || !l.is_finite() {
        return None;
    }
    let n = [n[0] / l, n[1] / l, n[2] / l];
    let d = dot(&n, a);
    if dot(&n, interior) > d {
        return None; // orientation broken (degenerate input)
    }
    Some(Face { v, n, d })
}

/// Convex hull of the points `y` (coordinates relative to the material point, so the
/// material point is the origin): its volume and the depth of the origin.
/// `eps` is the coplanarity tolerance in the units of `y`. Returns `None` when fewer than
/// 4 points are given or all points are (nearly) coplanar — the hull has no volume.
pub fn hull_volume_and_depth(y: &[[f64; 3]], eps: f64, s: &mut HullScratch) -> Option<HullInfo> {
    let n = y.len();
    if n < 4 {
        return None;
    }
    // Initial simplex from extreme points.
    let far = |from: &[f64; 3]| -> usize {
        let mut best = (f64::NEG_INFINITY, 0usize);
        for (i, p) in y.iter().enumerate() {
            let d = norm(&sub(p, from));
            if d > best.0 {
                best = (d, i);
            }
        }
        best.1
    };
    let i0 = far(&[0.0; 3]);
    let i1 = far(&y[i0]);
    let e01 = sub(&y[i1], &y[i0]);
    if norm(&e01) <= eps {
        return None;
    }
    let mut best = (0.0, usize::MAX);
    for (i, p) in y.iter().enumerate() {
        let d = norm(&cross(&e01, &sub(p, &y[i0]))) / norm(&e01);
        if d > best.0 {
            best = (d, i);
        }
    }
    if best.0 <= eps {
        return None;
    }
    let i2 = best.1;
    let nrm = cross(&e01, &sub(&y[i2], &y[i0]));
    let nl = norm(&nrm);
    let mut best = (0.0, usize::MAX);
    for (i, p) in y.iter().enumerate() {
        let d = (dot(&nrm, &sub(p, &y[i0])) / nl).abs();
        if d > best.0 {
            best = (d, i);
        }
    }
    if best.0 <= eps {
        return None;
    }
    let i3 = best.1;
    let interior: [f64; 3] = std::array::from_fn(|k| 0.25 * (y[i0][k] + y[i1][k] + y[i2][k] + y[i3][k]));
    s.faces.clear();
    let (a, b, c, d) = (i0 as u32, i1 as u32, i2 as u32, i3 as u32);
    for tri in [[a, b, c], [a, b, d], [a, c, d], [b, c, d]] {
        let f = make_face(y, tri, &interior).or_else(|| make_face(y, [tri[0], tri[2], tri[1]], &interior))?;
        s.faces.push(f);
    }
    // Remaining points, farthest from the interior point first (most likely hull vertices).
    s.order.clear();
    for (i, p) in y.iter().enumerate() {
        if i != i0 && i != i1 && i != i2 && i != i3 {
            s.order.push((norm(&sub(p, &interior)), i as u32));
        }
    }
    s.order.sort_unstable_by(|p, q| q.0.total_cmp(&p.0).then(p.1.cmp(&q.1)));
    for k in 0..s.order.len() {
        let pi = s.order[k].1;
        let p = y[pi as usize];
        s.visible.clear();
        for (f, face) in s.faces.iter().enumerate() {
            if dot(&face.n, &p) - face.d > eps {
                s.visible.push(f);
            }
        }
        if s.visible.is_empty() {
            continue;
        }
        // Horizon: directed edges of visible faces whose reverse is not in a visible face.
        s.horizon.clear();
        for &f in &s.visible {
            let v = s.faces[f].v;
            for (ea, eb) in [(v[0], v[1]), (v[1], v[2]), (v[2], v[0])] {
                let shared = s.visible.iter().any(|&g| {
                    let w = s.faces[g].v;
                    (w[0] == eb && w[1] == ea) || (w[1] == eb && w[2] == ea) || (w[2] == eb && w[0] == ea)
                });
                if !shared {
                    s.horizon.push((ea, eb));
                }
            }
        }
        // Remove visible faces (descending index keeps the other indices valid).
        s.visible.sort_unstable();
        for &f in s.visible.iter().rev() {
            s.faces.swap_remove(f);
        }
        for &(ea, eb) in &s.horizon {
            if let Some(f) = make_face(y, [ea, eb, pi], &interior) {
                s.faces.push(f);
            }
        }
    }
    let mut volume = 0.0;
    let mut depth = f64::INFINITY;
    for f in &s.faces {
        let (a, b, c) = (&y[f.v[0] as usize], &y[f.v[1] as usize], &y[f.v[2] as usize]);
        let (u, v, w) = (sub(a, &interior), sub(b, &interior), sub(c, &interior));
        volume += dot(&u, &cross(&v, &w)) / 6.0;
        depth = depth.min(f.d);
    }
    Some(HullInfo { volume, depth })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::random::uniform;

    #[test]
    fn cube_corners_and_inner_points() {
        let mut y = Vec::new();
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    y.push([i as f64 - 0.25, j as f64 - 0.25, k as f64 - 0.25]);
                }
            }
        }
        for q in 0..40u64 {
            // inner points and points on faces (coplanar)
            let mut p = [uniform(5, 0, q) - 0.25, uniform(5, 1, q) - 0.25, uniform(5, 2, q) - 0.25];
            if q % 3 == 0 {
                p[(q % 2) as usize] = 0.75;
            }
            y.push(p);
        }
        let mut s = HullScratch::default();
        let h = hull_volume_and_depth(&y, 1e-12, &mut s).unwrap();
        assert!((h.volume - 1.0).abs() < 1e-12, "{}", h.volume);
        assert!((h.depth - 0.25).abs() < 1e-12);
        // shift so the origin lies outside
        let z: Vec<[f64; 3]> = y.iter().map(|p| [p[0] + 0.5, p[1], p[2]]).collect();
        let h = hull_volume_and_depth(&z, 1e-12, &mut s).unwrap();
        assert!((h.depth + 0.25).abs() < 1e-12, "{}", h.depth);
    }

    #[test]
    fn random_ball_volume_and_degenerate_input() {
        let mut y = Vec::new();
        for q in 0..4000u64 {
            let p =
                [2.0 * uniform(9, 0, q) - 1.0, 2.0 * uniform(9, 1, q) - 1.0, 2.0 * uniform(9, 2, q) - 1.0];
            if norm(&p) <= 1.0 {
                y.push(p);
            }
        }
        let mut s = HullScratch::default();
        let h = hull_volume_and_depth(&y, 1e-12, &mut s).unwrap();
        let ball = 4.0 / 3.0 * std::f64::consts::PI;
        assert!(h.volume < ball && h.volume > 0.9 * ball, "{}", h.volume);
        assert!(h.depth > 0.8 && h.depth < 1.0);
        let flat = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.3, 0.3, 0.0]];
        assert!(hull_volume_and_depth(&flat, 1e-12, &mut s).is_none());
        assert!(hull_volume_and_depth(&flat[..3], 1e-12, &mut s).is_none());
    }
}
