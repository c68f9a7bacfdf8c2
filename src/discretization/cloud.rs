//! Nodes and material points of all bodies, structure of arrays with stable global ids.

use crate::geometry::TetMesh;

use super::DiscretizationError;

/// One body of a scene: its mesh and reference density ρ0.
#[derive(Debug, Clone)]
pub struct Body {
    pub name: String,
    pub mesh: TetMesh,
    /// Reference density ρ0 (mass of a point = ρ0 · V of its tetrahedron).
    pub density: f64,
}

/// Supports of material points in compressed-row form: point `p` owns
/// `nodes[offsets[p]..offsets[p + 1]]` (local node indices).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Supports {
    pub offsets: Vec<usize>,
    pub nodes: Vec<u32>,
}

impl Supports {
    /// Support of point `p`.
    #[inline]
    pub fn of(&self, p: usize) -> &[u32] {
        &self.nodes[self.offsets[p]..self.offsets[p + 1]]
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Nodes (mesh vertices) and material points (one per tetrahedron, at its barycenter) of all
/// bodies. Global ids: bodies are concatenated in declaration order; nodes are numbered
/// `0..n_nodes` and, in their own id space, points `0..n_points`, each in mesh order.
/// Per-rank subsets keep the ids; everything that depends on order uses them.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cloud {
    pub node_position: Vec<[f64; 3]>,
    pub node_gid: Vec<u64>,
    pub node_body: Vec<u32>,
    pub point_position: Vec<[f64; 3]>,
    pub point_volume: Vec<f64>,
    pub point_mass: Vec<f64>,
    pub point_gid: Vec<u64>,
    pub point_body: Vec<u32>,
    /// Initial support of each point: the global ids of its tetrahedron's four vertices.
    pub point_tet_nodes: Vec<[u64; 4]>,
}

impl Cloud {
    /// Builds the cloud of `bodies` (in declaration order).
    pub fn from_bodies(bodies: &[Body]) -> Result<Cloud, DiscretizationError> {
        let mut c = Cloud::default();
        for (b, body) in bodies.iter().enumerate() {
            if !(body.density.is_finite() && body.density > 0.0) {
                return Err(DiscretizationError::InvalidInput {
                    name: "density",
                    reason: format!("body `{}`: density must be > 0, got {}", body.name, body.density),
                });
            }
            if body.mesh.n_tets() == 0 {
                return Err(DiscretizationError::InvalidInput {
                    name: "mesh",
                    reason: format!("body `{}` has no tetrahedra", body.name),
                });
            }
            let node0 = c.node_position.len() as u64;
            for v in &body.mesh.vertices {
                c.node_gid.push(c.node_position.len() as u64);
                c.node_position.push(*v);
                c.node_body.push(b as u32);
            }
            for t in 0..body.mesh.n_tets() {
                let v = body.mesh.tet_volume(t);
                if !(v > 0.0 && v.is_finite()) {
                    return Err(DiscretizationError::InvalidInput {
                        name: "mesh",
                        reason: format!("body `{}`: tetrahedron {t} has volume {v}", body.name),
                    });
                }
                c.point_gid.push(c.point_position.len() as u64);
                c.point_position.push(body.mesh.tet_barycenter(t));
                c.point_volume.push(v);
                c.point_mass.push(body.density * v);
                c.point_body.push(b as u32);
                c.point_tet_nodes.push(body.mesh.tets[t].map(|i| node0 + i as u64));
            }
        }
        Ok(c)
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.node_position.len()
    }

    /// Number of material points.
    pub fn n_points(&self) -> usize {
        self.point_position.len()
    }

    /// Local index of the node with global id `gid` (node gids are ascending).
    pub fn node_index(&self, gid: u64) -> Option<u32> {
        self.node_gid.binary_search(&gid).ok().map(|i| i as u32)
    }

    /// The initial supports (each point's tetrahedron vertices) as local node indices,
    /// sorted by global id.
    pub fn initial_supports(&self) -> Result<Supports, DiscretizationError> {
        let mut s = Supports { offsets: Vec::with_capacity(self.n_points() + 1), nodes: Vec::new() };
        s.offsets.push(0);
        for (p, tet) in self.point_tet_nodes.iter().enumerate() {
            let mut t = *tet;
            t.sort_unstable();
            for gid in t {
                let i = self.node_index(gid).ok_or_else(|| DiscretizationError::SupportSearch {
                    point_gid: self.point_gid[p],
                    reason: format!("initial support node {gid} is not in the cloud"),
                })?;
                s.nodes.push(i);
            }
            s.offsets.push(s.nodes.len());
        }
        Ok(s)
    }
}
