//! The tetrahedral mesh of one body (vertices + 4-node tetrahedra).

use super::random::{streams, uniform};
use super::GeometryError;

/// A linear tetrahedral mesh of one body. Tetrahedra are positively oriented
/// (`tet_signed_volume > 0`) after any constructor of this module.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TetMesh {
    /// Vertex coordinates.
    pub vertices: Vec<[f64; 3]>,
    /// Vertex indices of each tetrahedron.
    pub tets: Vec<[u32; 4]>,
}

/// Signed volume of the tetrahedron `(a, b, c, d)`: `det[b−a, c−a, d−a] / 6`.
#[inline]
pub fn tet_signed_volume(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3], d: &[f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let w = [d[0] - a[0], d[1] - a[1], d[2] - a[2]];
    (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0])
        + u[2] * (v[0] * w[1] - v[1] * w[0]))
        / 6.0
}

impl TetMesh {
    /// Builds a mesh, checking indices and orienting every tetrahedron positively.
    /// Degenerate (zero-volume) tetrahedra are rejected.
    pub fn new(vertices: Vec<[f64; 3]>, mut tets: Vec<[u32; 4]>) -> Result<Self, GeometryError> {
        let n = vertices.len();
        for (t, tet) in tets.iter_mut().enumerate() {
            if tet.iter().any(|&i| i as usize >= n) {
                return Err(GeometryError::InvalidParameter {
                    name: "tets",
                    reason: format!("tetrahedron {t} references a vertex beyond {n}"),
                });
            }
            let v = tet_signed_volume(
                &vertices[tet[0] as usize],
                &vertices[tet[1] as usize],
                &vertices[tet[2] as usize],
                &vertices[tet[3] as usize],
            );
            if v == 0.0 || !v.is_finite() {
                return Err(GeometryError::InvalidParameter {
                    name: "tets",
                    reason: format!("tetrahedron {t} is degenerate (volume {v})"),
                });
            }
            if v < 0.0 {
                tet.swap(2, 3);
            }
        }
        Ok(TetMesh { vertices, tets })
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }

    /// Number of tetrahedra.
    pub fn n_tets(&self) -> usize {
        self.tets.len()
    }

    /// The four corner coordinates of tetrahedron `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [[f64; 3]; 4] {
        let tet = self.tets[t];
        [
            self.vertices[tet[0] as usize],
            self.vertices[tet[1] as usize],
            self.vertices[tet[2] as usize],
            self.vertices[tet[3] as usize],
        ]
    }

    /// Volume of tetrahedron `t` (absolute value, so it stays meaningful after jitter).
    pub fn tet_volume(&self, t: usize) -> f64 {
        let c = self.corners(t);
        tet_signed_volume(&c[0], &c[1], &c[2], &c[3]).abs()
    }

    /// Barycenter of tetrahedron `t`.
    pub fn tet_barycenter(&self, t: usize) -> [f64; 3] {
        let c = self.corners(t);
        let mut b = [0.0; 3];
        for k in 0..3 {
            b[k] = 0.25 * (c[0][k] + c[1][k] + c[2][k] + c[3][k]);
        }
        b
    }

    /// Sum of the tetrahedron volumes.
    pub fn total_volume(&self) -> f64 {
        (0..self.n_tets()).map(|t| self.tet_volume(t)).sum()
    }

    /// Mean edge length over all tetrahedron edges (each edge counted once per tetrahedron).
    pub fn mean_edge_length(&self) -> f64 {
        let mut s = 0.0;
        for t in 0..self.n_tets() {
            let c = self.corners(t);
            for (i, j) in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] {
                s += dist(&c[i], &c[j]);
            }
        }
        s / (6 * self.n_tets().max(1)) as f64
    }

    /// Translates every vertex by `d`.
    pub fn translate(&mut self, d: [f64; 3]) {
        for v in &mut self.vertices {
            for k in 0..3 {
                v[k] += d[k];
            }
        }
    }

    /// A copy whose vertices are displaced by independent uniform amounts in
    /// `[−amplitude, amplitude]` per component, drawn from the counter-based generator keyed by
    /// `(seed, NODE_JITTER, 3·vertex + component)`. Connectivity is kept; tetrahedra may become
    /// badly shaped or inverted (volumes are taken in absolute value). Used to build
    /// deliberately distorted clouds.
    pub fn jittered(&self, amplitude: f64, seed: u64) -> TetMesh {
        let mut out = self.clone();
        for (i, v) in out.vertices.iter_mut().enumerate() {
            for (k, x) in v.iter_mut().enumerate() {
                let u = uniform(seed, streams::NODE_JITTER, 3 * i as u64 + k as u64);
                *x += amplitude * (2.0 * u - 1.0);
            }
        }
        out
    }
}

#[inline]
pub(crate) fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_is_fixed_and_bad_indices_rejected() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let m = TetMesh::new(v.clone(), vec![[0, 1, 3, 2]]).unwrap();
        let c = m.corners(0);
        assert!(tet_signed_volume(&c[0], &c[1], &c[2], &c[3]) > 0.0);
        assert!((m.total_volume() - 1.0 / 6.0).abs() < 1e-15);
        assert!(TetMesh::new(v.clone(), vec![[0, 1, 2, 4]]).is_err());
        assert!(TetMesh::new(v, vec![[0, 1, 2, 2]]).is_err());
    }
}
