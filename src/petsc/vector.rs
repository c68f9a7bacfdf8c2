//! Distributed PETSc vectors (`VecMPI`).

use super::error::to_pint;
use super::{check, sys, Petsc, PetscError};
use mpi::traits::AsRaw;

/// A distributed vector with `local` entries on this rank. Destroyed on drop.
pub struct Vector<'p> {
    pub(crate) raw: sys::Vec,
    _petsc: &'p Petsc,
}

impl<'p> Vector<'p> {
    /// `VecCreateMPI` with `local` owned entries on this rank.
    pub fn new<C: AsRaw<Raw = mpi::ffi::MPI_Comm>>(
        petsc: &'p Petsc,
        comm: &C,
        local: usize,
    ) -> Result<Self, PetscError> {
        let mut raw: sys::Vec = std::ptr::null_mut();
        let n = to_pint("vector local size", local)?;
        unsafe {
            check("VecCreateMPI", sys::VecCreateMPI(comm.as_raw(), n, sys::PETSC_DETERMINE, &mut raw))?;
        }
        Ok(Self { raw, _petsc: petsc })
    }

    /// `[start, end)` of the global rows owned here (`VecGetOwnershipRange`).
    pub fn ownership(&self) -> Result<(usize, usize), PetscError> {
        let (mut lo, mut hi) = (0, 0);
        unsafe { check("VecGetOwnershipRange", sys::VecGetOwnershipRange(self.raw, &mut lo, &mut hi))? };
        Ok((lo as usize, hi as usize))
    }

    /// Global size (`VecGetSize`).
    pub fn global_size(&self) -> Result<usize, PetscError> {
        let mut n = 0;
        unsafe { check("VecGetSize", sys::VecGetSize(self.raw, &mut n))? };
        Ok(n as usize)
    }

    /// Set every entry to `v` (`VecSet`).
    pub fn set_all(&mut self, v: f64) -> Result<(), PetscError> {
        unsafe { check("VecSet", sys::VecSet(self.raw, v)) }
    }

    /// Copy `values` into the owned entries (length must equal the local size).
    pub fn set_local(&mut self, values: &[f64]) -> Result<(), PetscError> {
        let (lo, hi) = self.ownership()?;
        if values.len() != hi - lo {
            return Err(PetscError::Shape(format!(
                "set_local: {} values for {} local entries",
                values.len(),
                hi - lo
            )));
        }
        let mut ptr: *mut f64 = std::ptr::null_mut();
        unsafe {
            check("VecGetArray", sys::VecGetArray(self.raw, &mut ptr))?;
            // A rank that owns no entries may get a null array.
            if !values.is_empty() {
                std::slice::from_raw_parts_mut(ptr, values.len()).copy_from_slice(values);
            }
            check("VecRestoreArray", sys::VecRestoreArray(self.raw, &mut ptr))?;
        }
        Ok(())
    }

    /// The owned entries, copied out.
    pub fn to_local(&self) -> Result<Vec<f64>, PetscError> {
        let (lo, hi) = self.ownership()?;
        let mut ptr: *const f64 = std::ptr::null();
        let out;
        unsafe {
            check("VecGetArrayRead", sys::VecGetArrayRead(self.raw, &mut ptr))?;
            out = if hi > lo { std::slice::from_raw_parts(ptr, hi - lo).to_vec() } else { Vec::new() };
            check("VecRestoreArrayRead", sys::VecRestoreArrayRead(self.raw, &mut ptr))?;
        }
        Ok(out)
    }

    /// 2-norm over all ranks (`VecNorm`, collective).
    pub fn norm2(&self) -> Result<f64, PetscError> {
        let mut r = 0.0;
        unsafe { check("VecNorm", sys::VecNorm(self.raw, sys::NormType_NORM_2, &mut r))? };
        Ok(r)
    }

    /// A new vector with the same layout, zeroed (`VecDuplicate`).
    pub fn duplicate(&self) -> Result<Vector<'p>, PetscError> {
        let mut raw: sys::Vec = std::ptr::null_mut();
        unsafe {
            check("VecDuplicate", sys::VecDuplicate(self.raw, &mut raw))?;
            check("VecSet", sys::VecSet(raw, 0.0))?;
        }
        Ok(Vector { raw, _petsc: self._petsc })
    }
}

impl Drop for Vector<'_> {
    fn drop(&mut self) {
        unsafe {
            sys::VecDestroy(&mut self.raw);
        }
    }
}
