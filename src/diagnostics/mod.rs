//! Quantities of interest, timing stages, run summaries.
pub mod fields;
pub mod progress;
pub mod qoi;
pub mod stages;
pub mod summary;
pub mod surface;
