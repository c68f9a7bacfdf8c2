//! Discretization (chapter 6): nodes and material points from tetrahedral meshes, the support
//! domain search (6.36)–(6.37), fig. 6.5, and local maximum-entropy (LME) shape functions
//! (6.38)–(6.41) with automatic recovery (support enlargement) instead of the manual restarts
//! of fig. D.3.
//!
//! Kernels (one material point, pure functions on slices) live in [`hull`], [`lme`] and
//! [`search`]; the loops over points (rayon, deterministic) in [`shape`]; the clouds in
//! [`cloud`].

pub mod cell_list;
pub mod cloud;
mod error;
pub mod hull;
pub mod lme;
pub mod search;
pub mod shape;

pub use crate::geometry::random;
pub use cell_list::CellList;
pub use cloud::{Body, Cloud, Supports};
pub use error::DiscretizationError;
pub use lme::{lme_shape_functions, push_forward_gradients, LmeFailure, LmeOutcome, LmeParams};
pub use search::{
    nearest_node_distance, search_support, SearchOutcome, SearchParams, SearchScratch,
    MOVED_CLOUD_VOLUME_MARGIN,
};
pub use shape::{
    compute_shape_functions, evaluate_lme_on_supports, probe_weights, search_supports, ShapeFunctions,
    ShapeParams, ShapeStats,
};
