//! Physics terms as kernels over slices: one file per term.
pub mod boundary;
pub mod constitutive;
pub mod limiter;
pub mod mechanics;
pub mod surface;
pub mod terms;
pub mod thermal;
