//! Distributed sparse matrices: MPIAIJ and block-size-4 MPIBAIJ with exact preallocation.

use super::error::to_pint;
use super::{check, sys, Petsc, PetscError, Vector};
use mpi::traits::AsRaw;

/// Storage format of a [`Mat`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatKind {
    /// Scalar compressed rows (`MATMPIAIJ`): one dof per node (thermal).
    Aij,
    /// Blocked rows with the given block size (`MATMPIBAIJ`), e.g. 4 for `ux uy uz θ`.
    Baij(usize),
    /// Scalar compressed rows with a block size set (`MATMPIAIJ` + `MatSetBlockSize`): the
    /// same pattern as [`MatKind::Baij`] for the preconditioners that need AIJ (GAMG,
    /// SuperLU_DIST); preallocation is given per block row and expanded.
    AijBlocks(usize),
}

/// A distributed sparse matrix. Destroyed on drop.
pub struct Mat<'p> {
    pub(crate) raw: sys::Mat,
    kind: MatKind,
    _petsc: &'p Petsc,
}

impl<'p> Mat<'p> {
    /// Create a square matrix with `local_rows` owned (block) rows and exact preallocation:
    /// `d_nnz[i]`/`o_nnz[i]` are the nonzero (block) columns of owned row `i` inside/outside
    /// the diagonal block. Any entry outside the preallocated pattern is an error
    /// (`MAT_NEW_NONZERO_ALLOCATION_ERR`), so no mallocs can happen during assembly.
    pub fn new_square<C: AsRaw<Raw = mpi::ffi::MPI_Comm>>(
        petsc: &'p Petsc,
        comm: &C,
        kind: MatKind,
        local_rows: usize,
        d_nnz: &[usize],
        o_nnz: &[usize],
    ) -> Result<Self, PetscError> {
        if d_nnz.len() != local_rows || o_nnz.len() != local_rows {
            return Err(PetscError::Shape(format!(
                "preallocation arrays have {}/{} rows, expected {local_rows}",
                d_nnz.len(),
                o_nnz.len()
            )));
        }
        let d: Vec<sys::PetscInt> = d_nnz.iter().map(|&v| to_pint("d_nnz", v)).collect::<Result<_, _>>()?;
        let o: Vec<sys::PetscInt> = o_nnz.iter().map(|&v| to_pint("o_nnz", v)).collect::<Result<_, _>>()?;
        let mut raw: sys::Mat = std::ptr::null_mut();
        unsafe {
            match kind {
                MatKind::Aij => {
                    let m = to_pint("local rows", local_rows)?;
                    check(
                        "MatCreateAIJ",
                        sys::MatCreateAIJ(
                            comm.as_raw(),
                            m,
                            m,
                            sys::PETSC_DETERMINE,
                            sys::PETSC_DETERMINE,
                            0,
                            d.as_ptr(),
                            0,
                            o.as_ptr(),
                            &mut raw,
                        ),
                    )?;
                }
                MatKind::Baij(bs) => {
                    let m = to_pint("local rows", local_rows * bs)?;
                    check(
                        "MatCreateBAIJ",
                        sys::MatCreateBAIJ(
                            comm.as_raw(),
                            to_pint("block size", bs)?,
                            m,
                            m,
                            sys::PETSC_DETERMINE,
                            sys::PETSC_DETERMINE,
                            0,
                            d.as_ptr(),
                            0,
                            o.as_ptr(),
                            &mut raw,
                        ),
                    )?;
                }
                MatKind::AijBlocks(bs) => {
                    let m = to_pint("local rows", local_rows * bs)?;
                    let bsi = to_pint("block size", bs)?;
                    let expand = |v: &[sys::PetscInt]| -> Vec<sys::PetscInt> {
                        v.iter().flat_map(|&k| std::iter::repeat_n(k * bsi, bs)).collect()
                    };
                    let (de, oe) = (expand(&d), expand(&o));
                    check("MatCreate", sys::MatCreate(comm.as_raw(), &mut raw))?;
                    check(
                        "MatSetSizes",
                        sys::MatSetSizes(raw, m, m, sys::PETSC_DETERMINE, sys::PETSC_DETERMINE),
                    )?;
                    check("MatSetType", sys::MatSetType(raw, c"aij".as_ptr()))?;
                    check("MatSetBlockSize", sys::MatSetBlockSize(raw, bsi))?;
                    check("MatSeqAIJSetPreallocation", sys::MatSeqAIJSetPreallocation(raw, 0, de.as_ptr()))?;
                    check(
                        "MatMPIAIJSetPreallocation",
                        sys::MatMPIAIJSetPreallocation(raw, 0, de.as_ptr(), 0, oe.as_ptr()),
                    )?;
                }
            }
            check(
                "MatSetOption",
                sys::MatSetOption(
                    raw,
                    sys::MatOption_MAT_NEW_NONZERO_ALLOCATION_ERR,
                    sys::PetscBool_PETSC_TRUE,
                ),
            )?;
        }
        Ok(Self { raw, kind, _petsc: petsc })
    }

    /// Storage format.
    pub fn kind(&self) -> MatKind {
        self.kind
    }

    /// Add a dense `rows.len() × cols.len()` block (row-major) at global indices
    /// (`MatSetValues` with `ADD_VALUES`; for BAIJ, indices are scalar, not block, indices).
    /// Off-rank rows are sent by PETSc at assembly.
    pub fn add_values(&mut self, rows: &[i32], cols: &[i32], values: &[f64]) -> Result<(), PetscError> {
        if values.len() != rows.len() * cols.len() {
            return Err(PetscError::Shape(format!(
                "add_values: {} values for a {}x{} block",
                values.len(),
                rows.len(),
                cols.len()
            )));
        }
        unsafe {
            check(
                "MatSetValues",
                sys::MatSetValues(
                    self.raw,
                    rows.len() as i32,
                    rows.as_ptr(),
                    cols.len() as i32,
                    cols.as_ptr(),
                    values.as_ptr(),
                    sys::InsertMode_ADD_VALUES,
                ),
            )
        }
    }

    /// Zero all entries, keeping the pattern (`MatZeroEntries`).
    pub fn zero(&mut self) -> Result<(), PetscError> {
        unsafe { check("MatZeroEntries", sys::MatZeroEntries(self.raw)) }
    }

    /// `MatAssemblyBegin`/`End` with `MAT_FINAL_ASSEMBLY` (collective).
    pub fn assemble(&mut self) -> Result<(), PetscError> {
        unsafe {
            check(
                "MatAssemblyBegin",
                sys::MatAssemblyBegin(self.raw, sys::MatAssemblyType_MAT_FINAL_ASSEMBLY),
            )?;
            check("MatAssemblyEnd", sys::MatAssemblyEnd(self.raw, sys::MatAssemblyType_MAT_FINAL_ASSEMBLY))
        }
    }

    /// Mallocs during assembly summed over ranks (`MatGetInfo`, `MAT_GLOBAL_SUM`); zero with
    /// exact preallocation.
    pub fn assembly_mallocs(&self) -> Result<u64, PetscError> {
        let mut info = std::mem::MaybeUninit::<sys::MatInfo>::zeroed();
        unsafe {
            check(
                "MatGetInfo",
                sys::MatGetInfo(self.raw, sys::MatInfoType_MAT_GLOBAL_SUM, info.as_mut_ptr()),
            )?;
            Ok(info.assume_init().mallocs as u64)
        }
    }

    /// y = A x (`MatMult`).
    pub fn mult(&self, x: &Vector<'_>, y: &mut Vector<'_>) -> Result<(), PetscError> {
        unsafe { check("MatMult", sys::MatMult(self.raw, x.raw, y.raw)) }
    }
}

impl Drop for Mat<'_> {
    fn drop(&mut self) {
        unsafe {
            sys::MatDestroy(&mut self.raw);
        }
    }
}
