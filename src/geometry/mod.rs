//! Initial geometry of a scene: tetrahedral meshes of boxes (substrate) and spheres (powder
//! particles) made by TetGen, import of gmsh `.msh` v4 ASCII meshes, and seeded rain-deposition
//! packings of powder beds, their settling under gravity and their diagnostics (density,
//! coordination). Bodies are meshed separately; the meshfree search connects them.

mod icosphere;
mod mesh;
mod msh;
mod packing;
pub mod packing_stats;
pub mod random;
mod settle;
mod spheres_csv;
mod structured;
mod tetgen;
pub(crate) mod vec3;

pub use icosphere::icosphere;
pub use mesh::{tet_signed_volume, TetMesh};
pub use msh::{parse_msh4, read_msh4};
pub use packing::{
    rain_deposition, BuiltinPacking, DiameterDistribution, DistributionKind, PackedBed, Particle, RainParams,
    Z90,
};
pub use packing_stats::{packing_report, PackingReport, PackingWindow};
pub use settle::{settle_bed, SettleParams};
pub use spheres_csv::{parse_spheres_csv, read_spheres_csv, write_spheres_csv, SPHERES_CSV_HEADER};
pub use structured::mesh_box_structured;
pub use tetgen::{mesh_box, mesh_closed_surface, mesh_sphere};

/// Hard errors of geometry creation (meshing, mesh import, packing input).
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// TetGen (through `tritet`) refused the input or produced no tetrahedra.
    #[error("mesher failed for {what}: {reason}")]
    Mesher { what: String, reason: String },
    /// A gmsh `.msh` file could not be parsed.
    #[error("msh parse error at line {line}: {reason}")]
    MshParse { line: usize, reason: String },
    /// A sphere CSV file could not be parsed.
    #[error("spheres csv line {line}: {reason}")]
    SpheresCsv { line: usize, reason: String },
    /// An input value is outside its valid range.
    #[error("invalid geometry parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// Reading a file failed.
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}
