//! Thermal boundaries on the initial surface triangulation (6.49)–(6.53): nodal surface
//! increments dA_I, the Robin penalty flux α (θ_I − θ0) dA_I applied once per boundary node,
//! and fixed-temperature node sets.

use std::collections::HashMap;

use crate::geometry::TetMesh;

/// Boundary data on local nodes (on a rank of a distributed run: Robin entries of owned nodes,
/// fixed entries of all local nodes).
#[derive(Debug, Clone, Default)]
pub struct ThermalBoundary {
    /// (node, α dA_I) of Robin nodes (6.51)–(6.53), one entry per node.
    pub robin: Vec<(u32, f64)>,
    /// Ambient θ0 of the Robin flux.
    pub ambient: f64,
    /// (node, θ) of fixed-temperature nodes, sorted by node.
    pub fixed: Vec<(u32, f64)>,
    /// (node, σ ε dA_I) of radiating nodes (4.38)₂, one entry per node, sorted (owned nodes on
    /// a rank).
    pub radiation: Vec<(u32, f64)>,
}

/// The boundary triangles of a tetrahedral mesh: faces that belong to exactly one
/// tetrahedron, oriented outward (vertex indices into the mesh).
pub fn surface_triangles(mesh: &TetMesh) -> Vec<[u32; 3]> {
    // Faces of a positively oriented tet (a,b,c,d) with outward normals.
    const FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]];
    let mut seen: HashMap<[u32; 3], (u32, [u32; 3])> = HashMap::new();
    for t in &mesh.tets {
        for f in FACES {
            let tri = [t[f[0]], t[f[1]], t[f[2]]];
            let mut key = tri;
            key.sort_unstable();
            seen.entry(key).and_modify(|e| e.0 += 1).or_insert((1, tri));
        }
    }
    let mut out: Vec<[u32; 3]> = seen.into_values().filter(|(n, _)| *n == 1).map(|(_, t)| t).collect();
    out.sort_unstable();
    out
}

/// Area of a triangle (6.50): |(x2 − x1) × (x3 − x1)| / 2.
pub fn triangle_area(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let w = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    0.5 * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt()
}

/// Which part of a body's surface a condition applies to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SurfaceSelect {
    /// The whole free surface.
    All,
    /// Triangles lying in the plane `x_axis = value` (a box face), within `tol`.
    Plane {
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// Coordinate of the plane.
        value: f64,
        /// Tolerance.
        tol: f64,
    },
}

impl SurfaceSelect {
    /// A box face `"x-" … "z+"` of a mesh (its bounding box), or the whole surface.
    pub fn from_face(face: Option<&str>, mesh: &TetMesh) -> Self {
        let Some(face) = face else { return SurfaceSelect::All };
        let axis = match &face[..1] {
            "x" => 0,
            "y" => 1,
            _ => 2,
        };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in &mesh.vertices {
            lo = lo.min(v[axis]);
            hi = hi.max(v[axis]);
        }
        let tol = 1e-9 * (hi - lo).abs().max(f64::MIN_POSITIVE);
        let value = if face.ends_with('-') { lo } else { hi };
        SurfaceSelect::Plane { axis, value, tol }
    }

    fn takes(&self, tri: &[[f64; 3]; 3]) -> bool {
        match *self {
            SurfaceSelect::All => true,
            SurfaceSelect::Plane { axis, value, tol } => tri.iter().all(|p| (p[axis] - value).abs() <= tol),
        }
    }
}

/// Nodal surface increments dA_I (6.51): a third of each selected boundary triangle's area
/// to each of its vertices. Returns (mesh vertex index, dA) sorted by vertex.
pub fn nodal_areas(mesh: &TetMesh, select: SurfaceSelect) -> Vec<(u32, f64)> {
    let mut acc: HashMap<u32, f64> = HashMap::new();
    for tri in surface_triangles(mesh) {
        let x = tri.map(|i| mesh.vertices[i as usize]);
        if select.takes(&x) {
            let a = triangle_area(&x[0], &x[1], &x[2]) / 3.0;
            for i in tri {
                *acc.entry(i).or_insert(0.0) += a;
            }
        }
    }
    let mut v: Vec<(u32, f64)> = acc.into_iter().collect();
    v.sort_unstable_by_key(|e| e.0);
    v
}

/// Vertices of the selected surface (for fixed temperatures), sorted.
pub fn surface_vertices(mesh: &TetMesh, select: SurfaceSelect) -> Vec<u32> {
    nodal_areas(mesh, select).into_iter().map(|(i, _)| i).collect()
}

/// The laser-facing boundary triangles of the bodies `(first global node, mesh)` for a beam
/// along −x3 (5.3): outward normal with n·e3 > 1e-12 |n|, and not shadowed — a triangle whose
/// centroid lies below another laser-facing triangle (of any body) gets no flux. Shadowing is
/// decided per triangle at its centroid, so along a shadow's edge the lit set is the union of
/// whole triangles (an O(h) band). Vertices are global node indices; sorted by them.
pub fn laser_facing_triangles(bodies: &[(u64, &TetMesh)]) -> Vec<crate::laser::SurfaceTriangle> {
    use crate::laser::SurfaceTriangle;
    let mut up: Vec<SurfaceTriangle> = Vec::new();
    for &(first, mesh) in bodies {
        for tri in surface_triangles(mesh) {
            let x = tri.map(|i| mesh.vertices[i as usize]);
            let u = [x[1][0] - x[0][0], x[1][1] - x[0][1], x[1][2] - x[0][2]];
            let v = [x[2][0] - x[0][0], x[2][1] - x[0][1], x[2][2] - x[0][2]];
            let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if n[2] > 1e-12 * len {
                up.push(SurfaceTriangle { nodes: tri.map(|i| (first + i as u64) as u32), x });
            }
        }
    }
    if up.is_empty() {
        return up;
    }
    // Cell list in (x1, x2) of the triangles' bounding boxes.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut size = 0.0;
    for t in &up {
        for a in 0..2 {
            let (l, h) =
                t.x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p[a]), h.max(p[a])));
            lo[a] = lo[a].min(l);
            hi[a] = hi[a].max(h);
            size += h - l;
        }
    }
    let cell = (size / (2.0 * up.len() as f64)).max(1e-12 * (hi[0] - lo[0]).max(hi[1] - lo[1]));
    let key = |p: [f64; 2]| (((p[0] - lo[0]) / cell).floor() as i64, ((p[1] - lo[1]) / cell).floor() as i64);
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (k, t) in up.iter().enumerate() {
        let (mut a, mut b) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &t.x {
            for d in 0..2 {
                a[d] = a[d].min(p[d]);
                b[d] = b[d].max(p[d]);
            }
        }
        let (ka, kb) = (key(a), key(b));
        for i in ka.0..=kb.0 {
            for j in ka.1..=kb.1 {
                cells.entry((i, j)).or_default().push(k);
            }
        }
    }
    let tol = 1e-9 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
    // Height of triangle t above (x1, x2) when the point lies in its projection.
    let height = |t: &crate::laser::SurfaceTriangle, p: [f64; 2]| -> Option<f64> {
        let [a, b, c] = t.x;
        let det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        let l1 = ((p[0] - a[0]) * (c[1] - a[1]) - (p[1] - a[1]) * (c[0] - a[0])) / det;
        let l2 = ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) / det;
        let l0 = 1.0 - l1 - l2;
        (l0 >= -1e-12 && l1 >= -1e-12 && l2 >= -1e-12).then(|| l0 * a[2] + l1 * b[2] + l2 * c[2])
    };
    let lit: Vec<bool> = up
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let c = [
                (t.x[0][0] + t.x[1][0] + t.x[2][0]) / 3.0,
                (t.x[0][1] + t.x[1][1] + t.x[2][1]) / 3.0,
                (t.x[0][2] + t.x[1][2] + t.x[2][2]) / 3.0,
            ];
            let others = cells.get(&key([c[0], c[1]])).map(|v| v.as_slice()).unwrap_or(&[]);
            !others.iter().any(|&o| o != k && height(&up[o], [c[0], c[1]]).is_some_and(|z| z > c[2] + tol))
        })
        .collect();
    let mut out: Vec<SurfaceTriangle> = up.into_iter().zip(lit).filter(|(_, l)| *l).map(|(t, _)| t).collect();
    out.sort_by_key(|t| t.nodes);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube() -> TetMesh {
        // Kuhn split of the unit cube into 6 tetrahedra.
        let v: Vec<[f64; 3]> =
            (0..8).map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64]).collect();
        let tets = vec![[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]];
        TetMesh::new(v, tets).unwrap()
    }

    #[test]
    fn cube_surface_has_twelve_triangles_and_area_six() {
        let m = unit_cube();
        let tris = surface_triangles(&m);
        assert_eq!(tris.len(), 12);
        let total: f64 = nodal_areas(&m, SurfaceSelect::All).iter().map(|e| e.1).sum();
        assert!((total - 6.0).abs() < 1e-14, "{total}");
    }

    #[test]
    fn surface_triangles_point_outward() {
        let m = unit_cube();
        for t in surface_triangles(&m) {
            let x = t.map(|i| m.vertices[i as usize]);
            let u = [x[1][0] - x[0][0], x[1][1] - x[0][1], x[1][2] - x[0][2]];
            let v = [x[2][0] - x[0][0], x[2][1] - x[0][1], x[2][2] - x[0][2]];
            let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            let c = [
                (x[0][0] + x[1][0] + x[2][0]) / 3.0 - 0.5,
                (x[0][1] + x[1][1] + x[2][1]) / 3.0 - 0.5,
                (x[0][2] + x[1][2] + x[2][2]) / 3.0 - 0.5,
            ];
            assert!(n[0] * c[0] + n[1] * c[1] + n[2] * c[2] > 0.0, "inward triangle {t:?}");
        }
    }

    #[test]
    fn a_box_face_selects_its_plane_only() {
        let m = unit_cube();
        let bottom = nodal_areas(&m, SurfaceSelect::from_face(Some("z-"), &m));
        let total: f64 = bottom.iter().map(|e| e.1).sum();
        assert!((total - 1.0).abs() < 1e-14);
        assert_eq!(bottom.iter().map(|e| e.0).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    }

    #[test]
    fn the_laser_sees_the_top_face_only_and_not_what_lies_below_another_body() {
        let m = unit_cube();
        let top = laser_facing_triangles(&[(0, &m)]);
        assert_eq!(top.len(), 2);
        let a: f64 = top.iter().map(|t| t.projected_area()).sum();
        assert!((a - 1.0).abs() < 1e-14);
        // A second cube above the first, shifted by half a side: it shadows part of the top.
        let mut m2 = unit_cube();
        for v in &mut m2.vertices {
            v[0] += 0.5;
            v[2] += 2.0;
        }
        let both = laser_facing_triangles(&[(0, &m), (8, &m2)]);
        let upper = both.iter().filter(|t| t.nodes[0] >= 8).count();
        let lower = both.iter().filter(|t| t.nodes[0] < 8).count();
        assert_eq!(upper, 2);
        assert!(lower < 2, "the lower top face is partly shadowed: {lower} triangles lit");
    }
}
