//! Regular (structured) tetrahedral meshes of boxes, for verification on regular clouds
//! (§9.3, fig. 9.6): every grid cell is split into the six Kuhn tetrahedra along its main
//! diagonal, so all tetrahedra are congruent up to reflection and the cloud is periodic.

use super::{GeometryError, TetMesh};

/// Kuhn split of the box `[min, max]` with `n[k] = ceil(extent / edge)` cells per axis.
pub fn mesh_box_structured(min: [f64; 3], max: [f64; 3], edge: f64) -> Result<TetMesh, GeometryError> {
    if !(edge > 0.0 && edge.is_finite()) {
        return Err(GeometryError::InvalidParameter {
            name: "edge",
            reason: format!("must be > 0, got {edge}"),
        });
    }
    let n: [usize; 3] = std::array::from_fn(|k| ((max[k] - min[k]) / edge).round().max(1.0) as usize);
    for k in 0..3 {
        if !(max[k] > min[k]) {
            return Err(GeometryError::InvalidParameter {
                name: "box",
                reason: format!("max must exceed min on axis {k}"),
            });
        }
    }
    let id = |i: usize, j: usize, k: usize| ((i * (n[1] + 1) + j) * (n[2] + 1) + k) as u32;
    let mut v = Vec::with_capacity((n[0] + 1) * (n[1] + 1) * (n[2] + 1));
    for i in 0..=n[0] {
        for j in 0..=n[1] {
            for k in 0..=n[2] {
                v.push([
                    min[0] + (max[0] - min[0]) * i as f64 / n[0] as f64,
                    min[1] + (max[1] - min[1]) * j as f64 / n[1] as f64,
                    min[2] + (max[2] - min[2]) * k as f64 / n[2] as f64,
                ]);
            }
        }
    }
    // Corners of a cell by bit pattern (x = bit 0, y = bit 1, z = bit 2); the six paths from
    // corner 0 to corner 7 along the axes give the Kuhn tetrahedra.
    const PATHS: [[usize; 4]; 6] =
        [[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]];
    let mut tets = Vec::with_capacity(6 * n[0] * n[1] * n[2]);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let c = |b: usize| id(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
                for p in PATHS {
                    tets.push(p.map(c));
                }
            }
        }
    }
    TetMesh::new(v, tets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kuhn_split_fills_the_box_exactly() {
        let m = mesh_box_structured([0.0; 3], [2.0, 1.0, 3.0], 0.5).unwrap();
        assert_eq!(m.n_tets(), 6 * 4 * 2 * 6);
        let vol: f64 = (0..m.n_tets()).map(|t| m.tet_volume(t)).sum();
        assert!((vol - 6.0).abs() < 1e-12);
        let v0 = m.tet_volume(0);
        assert!((0..m.n_tets()).all(|t| (m.tet_volume(t) - v0).abs() < 1e-14));
    }
}
