//! Tetrahedral meshing through TetGen (crate `tritet`, feature `with_tetgen`; TetGen is AGPL).
//!
//! TetGen keeps process-wide state, so every call is serialized by one process-wide mutex.

use std::sync::Mutex;

use super::icosphere::icosphere;
use super::{GeometryError, TetMesh};

static TETGEN_LOCK: Mutex<()> = Mutex::new(());

/// Radius-edge ratio bound passed to TetGen's `-q` switch (quality refinement).
const RADIUS_EDGE_RATIO: f64 = 1.5;

/// Max-volume constraint in units of the regular tetrahedron of the target edge: TetGen's
/// quality tetrahedra are much smaller than the bound, and this factor makes the mean edge
/// length come out close to the target (calibrated on boxes and spheres).
const VOLUME_FACTOR: f64 = 4.0;

/// Volume of the regular tetrahedron of edge `h`: `h³ / (6√2)`; the max-volume constraint
/// that targets edge length `h`.
pub fn regular_tet_volume(h: f64) -> f64 {
    h * h * h / (6.0 * std::f64::consts::SQRT_2)
}

fn mesher_error(what: &str, reason: impl ToString) -> GeometryError {
    GeometryError::Mesher { what: what.to_string(), reason: reason.to_string() }
}

fn check_positive(name: &'static str, v: f64) -> Result<(), GeometryError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(GeometryError::InvalidParameter { name, reason: format!("must be > 0, got {v}") })
    }
}

/// Fills the closed, outward-oriented triangulated surface `(vertices, triangles)` with
/// quality tetrahedra (TetGen `-pq1.5a<max_volume>`).
pub fn mesh_closed_surface(
    what: &str,
    vertices: &[[f64; 3]],
    triangles: &[[u32; 3]],
    max_volume: f64,
) -> Result<TetMesh, GeometryError> {
    check_positive("max_volume", max_volume)?;
    if vertices.len() < 4 || triangles.len() < 4 {
        return Err(mesher_error(what, "a closed surface needs at least 4 vertices and 4 facets"));
    }
    // tritet passes the volume bound to TetGen as "a%.15f": work in coordinates scaled by a
    // power of two (exact) so that the bound is O(1) whatever the physical units.
    let scale = 2f64.powi(max_volume.cbrt().log2().round() as i32);
    let inv = 1.0 / scale;
    let max_volume = max_volume * inv * inv * inv;
    let _guard = TETGEN_LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut tg = tritet::Tetgen::new(vertices.len(), Some(vec![3; triangles.len()]), None, None)
        .map_err(|e| mesher_error(what, e))?;
    for (i, p) in vertices.iter().enumerate() {
        // TetGen reserves marker 1 for boundary points; input points get marker 0.
        tg.set_point(i, 0, p[0] * inv, p[1] * inv, p[2] * inv).map_err(|e| mesher_error(what, e))?;
    }
    for (f, tri) in triangles.iter().enumerate() {
        for (m, &p) in tri.iter().enumerate() {
            if p as usize >= vertices.len() {
                return Err(mesher_error(what, format!("facet {f} references vertex {p}")));
            }
            tg.set_facet_point(f, m, p as usize).map_err(|e| mesher_error(what, e))?;
        }
    }
    tg.generate_mesh(false, false, Some(max_volume), Some(RADIUS_EDGE_RATIO))
        .map_err(|e| mesher_error(what, e))?;
    let (np, nc) = (tg.out_npoint(), tg.out_ncell());
    if nc == 0 || np < 4 || tg.out_cell_npoint() != 4 {
        return Err(mesher_error(what, format!("TetGen produced {nc} tetrahedra, {np} points")));
    }
    let verts: Vec<[f64; 3]> = (0..np)
        .map(|i| [tg.out_point(i, 0) * scale, tg.out_point(i, 1) * scale, tg.out_point(i, 2) * scale])
        .collect();
    let tets: Vec<[u32; 4]> = (0..nc)
        .map(|c| {
            [
                tg.out_cell_point(c, 0) as u32,
                tg.out_cell_point(c, 1) as u32,
                tg.out_cell_point(c, 2) as u32,
                tg.out_cell_point(c, 3) as u32,
            ]
        })
        .collect();
    drop(tg);
    TetMesh::new(verts, tets).map_err(|e| mesher_error(what, e))
}

/// Tetrahedral mesh of the axis-aligned box `[min, max]` with target edge length `edge`.
/// The six faces are triangulated on a uniform grid of spacing ≤ `edge` (so the surface is
/// resolved as finely as the interior), and TetGen fills the box with the max-volume
/// constraint of the regular tetrahedron of edge `edge`.
pub fn mesh_box(min: [f64; 3], max: [f64; 3], edge: f64) -> Result<TetMesh, GeometryError> {
    check_positive("edge", edge)?;
    for k in 0..3 {
        check_positive("box extent", max[k] - min[k])?;
    }
    let n: [usize; 3] = std::array::from_fn(|k| ((max[k] - min[k]) / edge).ceil().max(1.0) as usize);
    let lattice = |i: usize, j: usize, k: usize| (i * (n[1] + 1) + j) * (n[2] + 1) + k;
    let mut index = vec![u32::MAX; (n[0] + 1) * (n[1] + 1) * (n[2] + 1)];
    let mut verts = Vec::new();
    for i in 0..=n[0] {
        for j in 0..=n[1] {
            for k in 0..=n[2] {
                if i == 0 || j == 0 || k == 0 || i == n[0] || j == n[1] || k == n[2] {
                    index[lattice(i, j, k)] = verts.len() as u32;
                    verts.push([
                        min[0] + (max[0] - min[0]) * i as f64 / n[0] as f64,
                        min[1] + (max[1] - min[1]) * j as f64 / n[1] as f64,
                        min[2] + (max[2] - min[2]) * k as f64 / n[2] as f64,
                    ]);
                }
            }
        }
    }
    let mut tris = Vec::new();
    // Each face: axis `a` fixed at lattice value `fixed`; (b, c) span the face.
    for a in 0..3 {
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for fixed in [0, n[a]] {
            for ib in 0..n[b] {
                for ic in 0..n[c] {
                    let id = |db: usize, dc: usize| {
                        let mut ijk = [0; 3];
                        ijk[a] = fixed;
                        ijk[b] = ib + db;
                        ijk[c] = ic + dc;
                        index[lattice(ijk[0], ijk[1], ijk[2])]
                    };
                    let (p00, p10, p11, p01) = (id(0, 0), id(1, 0), id(1, 1), id(0, 1));
                    tris.push([p00, p10, p11]);
                    tris.push([p00, p11, p01]);
                }
            }
        }
    }
    mesh_closed_surface("box", &verts, &tris, VOLUME_FACTOR * regular_tet_volume(edge))
}

/// Tetrahedral mesh of the sphere `(center, radius)` with target edge length `edge`: the
/// surface is an icosphere with edges ≤ about `edge` ([`icosphere`]), filled by TetGen.
pub fn mesh_sphere(center: [f64; 3], radius: f64, edge: f64) -> Result<TetMesh, GeometryError> {
    check_positive("radius", radius)?;
    check_positive("edge", edge)?;
    let (verts, tris) = icosphere(center, radius, edge);
    mesh_closed_surface("sphere", &verts, &tris, VOLUME_FACTOR * regular_tet_volume(edge))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_mesh_fills_the_box() {
        let m = mesh_box([0.0, 0.0, 0.0], [1.0, 2.0, 0.5], 0.25).unwrap();
        assert!((m.total_volume() - 1.0).abs() < 1e-12, "{}", m.total_volume());
        assert!(m.n_tets() > 100, "{}", m.n_tets());
        let h = m.mean_edge_length();
        assert!(h > 0.15 && h < 0.4, "mean edge {h}");
        for v in &m.vertices {
            assert!(v[0] >= 0.0 && v[0] <= 1.0 && v[1] >= 0.0 && v[1] <= 2.0 && v[2] >= 0.0 && v[2] <= 0.5);
        }
    }

    #[test]
    fn sphere_mesh_has_nearly_the_sphere_volume() {
        let m = mesh_sphere([0.0, 0.0, 0.0], 1.0, 0.3).unwrap();
        let exact = 4.0 / 3.0 * std::f64::consts::PI;
        assert!(
            m.total_volume() < exact && m.total_volume() > 0.95 * exact,
            "{} {} {}",
            m.total_volume(),
            m.n_tets(),
            m.n_vertices()
        );
    }

    #[test]
    fn micrometre_units_mesh_like_unit_ones() {
        let a = mesh_sphere([0.0; 3], 1.0, 0.5).unwrap();
        let b = mesh_sphere([0.0; 3], 1.0 / 1024.0 / 64.0, 0.5 / 1024.0 / 64.0).unwrap();
        assert_eq!((a.n_vertices(), a.n_tets()), (b.n_vertices(), b.n_tets()));
        let c = mesh_sphere([10e-6, 0.0, 20e-6], 15e-6, 7e-6).unwrap();
        assert!(c.n_tets() > 20 && c.n_tets() < 5000, "{}", c.n_tets());
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(
            mesh_box([0.0; 3], [1.0, 1.0, 0.0], 0.1),
            Err(GeometryError::InvalidParameter { .. })
        ));
        assert!(mesh_sphere([0.0; 3], 1.0, -1.0).is_err());
        assert!(mesh_closed_surface("x", &[[0.0; 3]; 3], &[[0, 1, 2]; 4], 1.0).is_err());
    }
}
