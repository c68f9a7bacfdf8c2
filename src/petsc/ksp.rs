//! Krylov solvers (`KSP`) configured from the options database.

use std::ffi::{CStr, CString};

use super::{check, sys, Mat, Petsc, PetscError, Vector};
use mpi::traits::AsRaw;

/// How a linear solve ended. Divergence is an outcome the caller acts on, not an error.
#[derive(Debug, Clone, PartialEq)]
pub enum KspOutcome {
    /// `KSP_CONVERGED_*`.
    Converged {
        /// PETSc's reason code (positive).
        reason: i32,
        /// Krylov iterations.
        iterations: usize,
        /// Final residual norm as KSP measures it.
        residual: f64,
    },
    /// `KSP_DIVERGED_*` (negative reason code).
    Diverged {
        /// PETSc's reason code (negative).
        reason: i32,
        /// Iterations done.
        iterations: usize,
    },
}

/// A KSP solver. Destroyed on drop.
pub struct Ksp<'p> {
    raw: sys::KSP,
    _petsc: &'p Petsc,
}

impl<'p> Ksp<'p> {
    /// `KSPCreate` with an options prefix (e.g. `"thermal_"`, so `-thermal_ksp_type` applies
    /// only here; `""` for none), operators `a`, then `KSPSetFromOptions`.
    pub fn new<C: AsRaw<Raw = mpi::ffi::MPI_Comm>>(
        petsc: &'p Petsc,
        comm: &C,
        a: &Mat<'_>,
        prefix: &str,
    ) -> Result<Self, PetscError> {
        let mut raw: sys::KSP = std::ptr::null_mut();
        let p = CString::new(prefix).map_err(|_| PetscError::BadOption(prefix.into()))?;
        unsafe {
            check("KSPCreate", sys::KSPCreate(comm.as_raw(), &mut raw))?;
            let ksp = Self { raw, _petsc: petsc };
            if !prefix.is_empty() {
                check("KSPSetOptionsPrefix", sys::KSPSetOptionsPrefix(raw, p.as_ptr()))?;
            }
            check("KSPSetOperators", sys::KSPSetOperators(raw, a.raw, a.raw))?;
            check("KSPSetFromOptions", sys::KSPSetFromOptions(raw))?;
            Ok(ksp)
        }
    }

    /// Default tolerances (overridden by `-ksp_rtol` etc. given in the options database,
    /// since `KSPSetFromOptions` is applied again after them).
    pub fn set_tolerances(&mut self, rtol: f64, atol: f64, max_it: usize) -> Result<(), PetscError> {
        unsafe {
            check(
                "KSPSetTolerances",
                sys::KSPSetTolerances(self.raw, rtol, atol, sys::PETSC_DEFAULT as f64, max_it as i32),
            )?;
            check("KSPSetFromOptions", sys::KSPSetFromOptions(self.raw))
        }
    }

    /// New operators `a` (after its values changed, or another matrix). Unless the
    /// preconditioner is reused ([`Ksp::set_reuse_preconditioner`]), the next solve rebuilds it.
    pub fn set_operators(&mut self, a: &Mat<'_>) -> Result<(), PetscError> {
        unsafe { check("KSPSetOperators", sys::KSPSetOperators(self.raw, a.raw, a.raw)) }
    }

    /// `KSPSetReusePreconditioner`: keep the preconditioner built for earlier operators.
    pub fn set_reuse_preconditioner(&mut self, reuse: bool) -> Result<(), PetscError> {
        let flag = if reuse { sys::PetscBool_PETSC_TRUE } else { sys::PetscBool_PETSC_FALSE };
        unsafe { check("KSPSetReusePreconditioner", sys::KSPSetReusePreconditioner(self.raw, flag)) }
    }

    /// Solve `A x = b` (collective).
    pub fn solve(&mut self, b: &Vector<'_>, x: &mut Vector<'_>) -> Result<KspOutcome, PetscError> {
        let mut reason: sys::KSPConvergedReason = 0;
        let mut its: sys::PetscInt = 0;
        let mut res = 0.0;
        unsafe {
            check("KSPSolve", sys::KSPSolve(self.raw, b.raw, x.raw))?;
            check("KSPGetConvergedReason", sys::KSPGetConvergedReason(self.raw, &mut reason))?;
            check("KSPGetIterationNumber", sys::KSPGetIterationNumber(self.raw, &mut its))?;
            check("KSPGetResidualNorm", sys::KSPGetResidualNorm(self.raw, &mut res))?;
        }
        let iterations = its.max(0) as usize;
        Ok(if reason > 0 {
            KspOutcome::Converged { reason, iterations, residual: res }
        } else {
            KspOutcome::Diverged { reason, iterations }
        })
    }

    /// The KSP and PC type names in use, e.g. `("cg", "hypre")`.
    pub fn types(&self) -> Result<(String, String), PetscError> {
        let mut kt: sys::KSPType = std::ptr::null();
        let mut pc: sys::PC = std::ptr::null_mut();
        let mut pt: sys::PCType = std::ptr::null();
        unsafe {
            check("KSPGetType", sys::KSPGetType(self.raw, &mut kt))?;
            check("KSPGetPC", sys::KSPGetPC(self.raw, &mut pc))?;
            check("PCGetType", sys::PCGetType(pc, &mut pt))?;
            let s = |p: *const std::os::raw::c_char| {
                if p.is_null() {
                    String::from("(unset)")
                } else {
                    CStr::from_ptr(p).to_string_lossy().into_owned()
                }
            };
            Ok((s(kt), s(pt)))
        }
    }
}

impl Drop for Ksp<'_> {
    fn drop(&mut self) {
        unsafe {
            sys::KSPDestroy(&mut self.raw);
        }
    }
}
