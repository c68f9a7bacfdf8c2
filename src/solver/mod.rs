//! Time steppers and the PETSc-backed solves.
pub mod stack_test;
