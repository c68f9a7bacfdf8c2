//! Hard errors of the discretization.

use crate::geometry::GeometryError;

/// Hard errors of the discretization: bad input, or a point for which no admissible support
/// and converged shape functions were found even after every automatic enlargement.
#[derive(Debug, thiserror::Error)]
pub enum DiscretizationError {
    /// Meshing, mesh import or packing failed (`Mesher`, `MshParse`, …).
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// No admissible support domain (6.36)–(6.37) for a material point.
    #[error("support search failed for material point {point_gid}: {reason}")]
    SupportSearch { point_gid: u64, reason: String },
    /// The LME Newton iteration (6.40)–(6.41) failed on every enlarged support.
    #[error("LME shape functions failed for material point {point_gid} after {enlargements} support enlargements: {reason}")]
    Lme { point_gid: u64, enlargements: u32, reason: String },
    /// An input value is outside its valid range.
    #[error("invalid discretization input `{name}`: {reason}")]
    InvalidInput { name: &'static str, reason: String },
}
