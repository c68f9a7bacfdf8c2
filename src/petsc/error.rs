//! Typed PETSc errors.

use std::ffi::CStr;

/// A failure reported by PETSc or by the safe layer's own checks.
#[derive(Debug, thiserror::Error)]
pub enum PetscError {
    /// A PETSc function returned a nonzero error code.
    #[error("{function} failed with PETSc error {code}: {message}")]
    Call {
        /// The PETSc function that failed.
        function: &'static str,
        /// Its error code.
        code: i32,
        /// PETSc's text for the code.
        message: String,
    },
    /// The loaded library does not have the sizes the bindings were generated for.
    #[error(
        "PETSc scalar/index sizes {scalar}/{int} bytes differ from the bindings' {expect_scalar}/{expect_int}; rebuild meltpoint against this PETSc"
    )]
    SizeMismatch {
        /// Loaded `sizeof(PetscScalar)`.
        scalar: usize,
        /// Loaded `sizeof(PetscInt)`.
        int: usize,
        /// Expected `sizeof(PetscScalar)`.
        expect_scalar: usize,
        /// Expected `sizeof(PetscInt)`.
        expect_int: usize,
    },
    /// PETSc was initialized twice in one process.
    #[error("PETSc is already initialized in this process")]
    AlreadyInitialized,
    /// An option or name with an interior NUL byte.
    #[error("invalid PETSc option or name {0:?}")]
    BadOption(String),
    /// An index does not fit PETSc's 32-bit `PetscInt`.
    #[error("{what} = {value} does not fit PETSc's 32-bit PetscInt")]
    IndexOverflow {
        /// What overflowed.
        what: &'static str,
        /// Its value.
        value: u64,
    },
    /// Sizes passed to the safe layer are inconsistent.
    #[error("{0}")]
    Shape(String),
}

impl PetscError {
    pub(crate) fn call(function: &'static str, code: i32) -> Self {
        let mut text: *const std::os::raw::c_char = std::ptr::null();
        let message = unsafe {
            if super::sys::PetscErrorMessage(code, &mut text, std::ptr::null_mut()) == 0 && !text.is_null() {
                CStr::from_ptr(text).to_string_lossy().into_owned()
            } else {
                "unknown error".into()
            }
        };
        PetscError::Call { function, code, message }
    }
}

/// Convert a count or index to `PetscInt`, refusing overflow.
pub(crate) fn to_pint(what: &'static str, v: usize) -> Result<super::sys::PetscInt, PetscError> {
    super::sys::PetscInt::try_from(v).map_err(|_| PetscError::IndexOverflow { what, value: v as u64 })
}
