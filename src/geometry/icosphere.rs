//! Surface triangulation of a sphere: a geodesic (class I) subdivision of the icosahedron
//! projected to the sphere, used as the facets TetGen fills with tetrahedra.

use std::collections::HashMap;

/// Surface triangulation of the sphere `(center, radius)` whose edges are at most about
/// `edge` long: every icosahedron face is split into `n²` triangles with
/// `n = ceil(1.0515·radius / edge)` (1.0515·R is the icosahedron edge), then projected.
/// Returns vertices and outward-oriented triangles.
#[allow(clippy::needless_range_loop)]
pub fn icosphere(center: [f64; 3], radius: f64, edge: f64) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let n = ((1.0515 * radius / edge).ceil() as usize).max(1);
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let base: [[f64; 3]; 12] = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    const FACES: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let unit = |p: [f64; 3]| {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        [p[0] / l, p[1] / l, p[2] / l]
    };
    let mut verts: Vec<[f64; 3]> = Vec::new();
    let mut key_to_index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let q = 1e9;
    let mut index_of = |p: [f64; 3], verts: &mut Vec<[f64; 3]>| -> u32 {
        let u = unit(p);
        let key = [(u[0] * q).round() as i64, (u[1] * q).round() as i64, (u[2] * q).round() as i64];
        *key_to_index.entry(key).or_insert_with(|| {
            verts.push(u);
            (verts.len() - 1) as u32
        })
    };
    for f in FACES {
        let (a, b, c) = (base[f[0]], base[f[1]], base[f[2]]);
        let mut grid = vec![vec![0u32; n + 1]; n + 1];
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (s, r) = (i as f64 / n as f64, j as f64 / n as f64);
                let p = [
                    a[0] + (b[0] - a[0]) * s + (c[0] - a[0]) * r,
                    a[1] + (b[1] - a[1]) * s + (c[1] - a[1]) * r,
                    a[2] + (b[2] - a[2]) * s + (c[2] - a[2]) * r,
                ];
                grid[i][j] = index_of(p, &mut verts);
            }
        }
        for i in 0..n {
            for j in 0..(n - i) {
                tris.push([grid[i][j], grid[i + 1][j], grid[i][j + 1]]);
                if i + j + 1 < n {
                    tris.push([grid[i + 1][j], grid[i + 1][j + 1], grid[i][j + 1]]);
                }
            }
        }
    }
    // orient outward
    for tri in &mut tris {
        let (a, b, c) = (verts[tri[0] as usize], verts[tri[1] as usize], verts[tri[2] as usize]);
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nrm = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        if nrm[0] * a[0] + nrm[1] * a[1] + nrm[2] * a[2] < 0.0 {
            tri.swap(1, 2);
        }
    }
    for v in &mut verts {
        for k in 0..3 {
            v[k] = center[k] + radius * v[k];
        }
    }
    (verts, tris)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_closed_and_on_the_sphere() {
        let (v, t) = icosphere([1.0, 2.0, 3.0], 2.0, 0.5);
        let n = (1.0515f64 * 2.0 / 0.5).ceil() as usize;
        assert_eq!(t.len(), 20 * n * n);
        assert_eq!(v.len(), 10 * n * n + 2); // Euler: V − E + F = 2
        for p in &v {
            let r = ((p[0] - 1.0).powi(2) + (p[1] - 2.0).powi(2) + (p[2] - 3.0).powi(2)).sqrt();
            assert!((r - 2.0).abs() < 1e-12);
        }
        // enclosed volume by the divergence theorem approaches 4/3 π r³ from below
        let mut vol = 0.0;
        for tri in &t {
            let (a, b, c) = (v[tri[0] as usize], v[tri[1] as usize], v[tri[2] as usize]);
            vol += crate::geometry::tet_signed_volume(&[1.0, 2.0, 3.0], &a, &b, &c);
        }
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 8.0;
        assert!(vol < exact && vol > 0.95 * exact, "{vol} vs {exact}");
    }
}
