//! PETSc: raw bindings ([`sys`]) and a thin safe layer over them.
//!
//! [`Petsc`] owns initialization: it sets `PETSC_COMM_WORLD` from rsmpi's world communicator
//! before `PetscInitialize`, so PETSc neither initializes nor finalizes MPI, and it must be
//! dropped before the rsmpi `Universe` (declare it after the universe). Every object borrows
//! the [`Petsc`] handle, so none can outlive `PetscFinalize`. Every error code returned by a
//! PETSc function becomes a [`PetscError`] naming that function.

pub mod error;
pub mod ksp;
pub mod mat;
pub mod sys;
pub mod vector;

pub use error::PetscError;
pub use ksp::{Ksp, KspOutcome};
pub use mat::{Mat, MatKind};
pub use vector::Vector;

use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_int};

use mpi::traits::AsRaw;

/// Check a PETSc return code, naming the function on failure.
pub(crate) fn check(function: &'static str, code: sys::PetscErrorCode) -> Result<(), PetscError> {
    if code == 0 {
        Ok(())
    } else {
        Err(PetscError::call(function, code))
    }
}

/// Versions and sizes of the PETSc library actually loaded at run time.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PetscInfo {
    /// `PetscGetVersion` string, e.g. "Petsc Release Version 3.18.5, ...".
    pub version: String,
    /// Bytes per `PetscScalar` (8: real double).
    pub scalar_bytes: usize,
    /// Bytes per `PetscInt` (4 on Debian).
    pub int_bytes: usize,
}

/// An initialized PETSc. Finalizes PETSc on drop.
pub struct Petsc {
    info: PetscInfo,
    rank: i32,
    _argv: Vec<CString>,
}

/// Error handler that only returns the code: PETSc's default handler prints a traceback and
/// may abort; meltpoint reports the error itself.
unsafe extern "C" fn quiet_error_handler(
    _comm: mpi::ffi::MPI_Comm,
    _line: c_int,
    _func: *const c_char,
    _file: *const c_char,
    code: sys::PetscErrorCode,
    _p: sys::PetscErrorType,
    _mess: *const c_char,
    _ctx: *mut std::os::raw::c_void,
) -> sys::PetscErrorCode {
    code
}

impl Petsc {
    /// Initialize PETSc on `world` with the given options (each a separate token, e.g.
    /// `["-ksp_type", "cg"]`). Later tokens override earlier ones, so pass scene options first
    /// and command-line options last. Checks that the loaded library's scalar and index sizes
    /// match the bindings.
    pub fn init<C: AsRaw<Raw = mpi::ffi::MPI_Comm>>(
        world: &C,
        options: &[String],
    ) -> Result<Self, PetscError> {
        let mut tokens = vec!["meltpoint".to_owned(), "-no_signal_handler".to_owned()];
        tokens.extend(options.iter().cloned());
        let argv: Vec<CString> = tokens
            .iter()
            .map(|t| CString::new(t.as_str()).map_err(|_| PetscError::BadOption(t.clone())))
            .collect::<Result<_, _>>()?;
        let mut ptrs: Vec<*mut c_char> = argv.iter().map(|c| c.as_ptr() as *mut c_char).collect();
        ptrs.push(std::ptr::null_mut());
        let mut argc = tokens.len() as c_int;
        let mut argv_ptr = ptrs.as_mut_ptr();
        unsafe {
            let mut already = sys::PetscBool_PETSC_FALSE;
            check("PetscInitialized", sys::PetscInitialized(&mut already))?;
            if already != sys::PetscBool_PETSC_FALSE {
                return Err(PetscError::AlreadyInitialized);
            }
            sys::PETSC_COMM_WORLD = world.as_raw();
            check(
                "PetscInitialize",
                sys::PetscInitialize(&mut argc, &mut argv_ptr, std::ptr::null(), std::ptr::null()),
            )?;
            check(
                "PetscPushErrorHandler",
                sys::PetscPushErrorHandler(Some(quiet_error_handler), std::ptr::null_mut()),
            )?;
        }
        // PETSc keeps pointers into argv; the ptr vector must live as long as the strings,
        // which `_argv` keeps. The pointer array itself is copied by PETSc (PetscOptionsInsert).
        let info = Self::query_info()?;
        let expect_scalar = std::mem::size_of::<sys::PetscScalar>();
        let expect_int = std::mem::size_of::<sys::PetscInt>();
        if info.scalar_bytes != expect_scalar || info.int_bytes != expect_int {
            return Err(PetscError::SizeMismatch {
                scalar: info.scalar_bytes,
                int: info.int_bytes,
                expect_scalar,
                expect_int,
            });
        }
        let mut rank = 0;
        unsafe {
            mpi::ffi::MPI_Comm_rank(world.as_raw(), &mut rank);
        }
        let petsc = Self { info, rank, _argv: argv };
        petsc.check_scalar_layout(world)?;
        Ok(petsc)
    }

    fn query_info() -> Result<PetscInfo, PetscError> {
        let mut buf = vec![0 as c_char; 256];
        let mut s_bytes = 0usize;
        let mut i_bytes = 0usize;
        unsafe {
            check("PetscGetVersion", sys::PetscGetVersion(buf.as_mut_ptr(), buf.len()))?;
            // PETSC_SCALAR is a C macro (PETSC_REAL or PETSC_COMPLEX); the layout of a
            // scalar is checked directly by `check_scalar_layout`.
            check(
                "PetscDataTypeGetSize",
                sys::PetscDataTypeGetSize(sys::PetscDataType_PETSC_DOUBLE, &mut s_bytes),
            )?;
            check(
                "PetscDataTypeGetSize",
                sys::PetscDataTypeGetSize(sys::PetscDataType_PETSC_INT, &mut i_bytes),
            )?;
        }
        let version = unsafe { CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned();
        Ok(PetscInfo { version, scalar_bytes: s_bytes, int_bytes: i_bytes })
    }

    /// The loaded library must store `PetscScalar` as one real f64: write two values through
    /// `VecSet`/`VecSetValues` and read them back as f64 (a complex or single-precision build
    /// reads back something else).
    fn check_scalar_layout<C: AsRaw<Raw = mpi::ffi::MPI_Comm>>(&self, world: &C) -> Result<(), PetscError> {
        let mut v = Vector::new(self, world, 2)?;
        v.set_local(&[1.5, 2.5])?;
        v.set_all(0.75)?;
        let back = v.to_local()?;
        if back != [0.75, 0.75] {
            return Err(PetscError::SizeMismatch {
                scalar: 0,
                int: self.info.int_bytes,
                expect_scalar: 8,
                expect_int: std::mem::size_of::<sys::PetscInt>(),
            });
        }
        Ok(())
    }

    /// Versions and sizes of the loaded library.
    pub fn info(&self) -> &PetscInfo {
        &self.info
    }

    /// The value of option `-<prefix><name>` (e.g. prefix `tm_`, name `mat_type`) in the
    /// options database, marking it used; `None` when it is not set.
    pub fn option_string(&self, prefix: &str, name: &str) -> Result<Option<String>, PetscError> {
        let pre = std::ffi::CString::new(prefix).map_err(|e| PetscError::Shape(e.to_string()))?;
        let key = std::ffi::CString::new(format!("-{name}")).map_err(|e| PetscError::Shape(e.to_string()))?;
        let mut buf = vec![0 as c_char; 256];
        let mut set = sys::PetscBool_PETSC_FALSE;
        unsafe {
            check(
                "PetscOptionsGetString",
                sys::PetscOptionsGetString(
                    std::ptr::null_mut(),
                    pre.as_ptr(),
                    key.as_ptr(),
                    buf.as_mut_ptr(),
                    buf.len(),
                    &mut set,
                ),
            )?;
            if set != sys::PetscBool_PETSC_TRUE {
                return Ok(None);
            }
            Ok(Some(CStr::from_ptr(buf.as_ptr()).to_string_lossy().into_owned()))
        }
    }

    /// Sets option `name` (e.g. `"-thermal_pc_type"`) to `value` (`None`: a flag) in the
    /// options database; objects created after it read it (`KSPSetFromOptions`).
    pub fn set_option(&self, name: &str, value: Option<&str>) -> Result<(), PetscError> {
        let key = CString::new(name).map_err(|_| PetscError::BadOption(name.into()))?;
        let val = value.map(|v| CString::new(v).map_err(|_| PetscError::BadOption(v.into()))).transpose()?;
        let vp = val.as_ref().map_or(std::ptr::null(), |v| v.as_ptr());
        unsafe {
            check("PetscOptionsSetValue", sys::PetscOptionsSetValue(std::ptr::null_mut(), key.as_ptr(), vp))
        }
    }

    /// Options given to PETSc that no PETSc object queried (PETSc's `-options_left`).
    pub fn unused_options(&self) -> Result<Vec<(String, Option<String>)>, PetscError> {
        let mut n: sys::PetscInt = 0;
        let mut names: *mut *mut c_char = std::ptr::null_mut();
        let mut values: *mut *mut c_char = std::ptr::null_mut();
        let mut out = Vec::new();
        unsafe {
            check(
                "PetscOptionsLeftGet",
                sys::PetscOptionsLeftGet(std::ptr::null_mut(), &mut n, &mut names, &mut values),
            )?;
            for i in 0..n as usize {
                let name = CStr::from_ptr(*names.add(i)).to_string_lossy().into_owned();
                let vp = *values.add(i);
                let value = (!vp.is_null()).then(|| CStr::from_ptr(vp).to_string_lossy().into_owned());
                out.push((name, value));
            }
            check(
                "PetscOptionsLeftRestore",
                sys::PetscOptionsLeftRestore(std::ptr::null_mut(), &mut n, &mut names, &mut values),
            )?;
        }
        Ok(out)
    }

    /// Warn (on rank 0) about every option PETSc never used, like PETSc's `-options_left`.
    pub fn report_unused_options(&self) -> Result<usize, PetscError> {
        // Options consumed by PETSc itself at finalize or by meltpoint's defaults.
        const KNOWN: &[&str] = &["no_signal_handler", "log_view"];
        let left: Vec<_> =
            self.unused_options()?.into_iter().filter(|(n, _)| !KNOWN.contains(&n.as_str())).collect();
        if self.rank == 0 {
            for (name, value) in &left {
                match value {
                    Some(v) => eprintln!("warning: PETSc option -{name} {v} was not used"),
                    None => eprintln!("warning: PETSc option -{name} was not used"),
                }
            }
        }
        Ok(left.len())
    }

    /// Register a PETSc log stage so that `-log_view` reports meltpoint's stages.
    pub fn register_stage(&self, name: &str) -> Result<LogStage, PetscError> {
        let c = CString::new(name).map_err(|_| PetscError::BadOption(name.into()))?;
        let mut stage: sys::PetscLogStage = 0;
        unsafe { check("PetscLogStageRegister", sys::PetscLogStageRegister(c.as_ptr(), &mut stage))? };
        Ok(LogStage(stage))
    }
}

/// A registered PETSc log stage.
#[derive(Debug, Clone, Copy)]
pub struct LogStage(sys::PetscLogStage);

impl LogStage {
    /// `PetscLogStagePush`.
    pub fn push(self) -> Result<(), PetscError> {
        unsafe { check("PetscLogStagePush", sys::PetscLogStagePush(self.0)) }
    }
    /// `PetscLogStagePop`.
    pub fn pop(self) -> Result<(), PetscError> {
        unsafe { check("PetscLogStagePop", sys::PetscLogStagePop()) }
    }
}

impl Drop for Petsc {
    fn drop(&mut self) {
        // PetscFinalize prints -log_view. It cannot report an error from a destructor; a failed
        // finalize is reported on stderr.
        let code = unsafe { sys::PetscFinalize() };
        if code != 0 {
            eprintln!("error: PetscFinalize: {}", PetscError::call("PetscFinalize", code));
        }
    }
}
