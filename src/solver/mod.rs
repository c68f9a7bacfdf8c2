//! Time steppers and the PETSc-backed solves.
pub mod checkpoint;
pub mod driver;
pub mod mechanics;
pub mod newton;
pub mod run;
pub mod sources;
pub mod stack_test;
pub mod thermal;
