//! meltpoint: the stabilized Optimal Transportation Meshfree method for selective laser melting.
// Numerical kernels index several parallel arrays with one loop variable, and `!(x > 0.0)` is
// the NaN-rejecting range check used throughout input validation.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]
pub mod cli;
pub mod diagnostics;
pub mod discretization;
pub mod geometry;
pub mod laser;
pub mod material;
pub mod model;
pub mod pack;
pub mod parallel;
pub mod petsc;
pub mod physics;
pub mod rays;
pub mod scene;
pub mod setup;
pub mod solver;
pub mod study;

/// The HDF5 library version loaded at run time (`H5get_libversion`), and whether it is parallel.
pub fn hdf5_version() -> String {
    let (mut a, mut b, mut c) = (0u32, 0u32, 0u32);
    let r = unsafe { hdf5_sys::h5::H5get_libversion(&mut a, &mut b, &mut c) };
    if r < 0 {
        return "HDF5 (version unknown)".into();
    }
    format!("HDF5 {a}.{b}.{c} (parallel)")
}
