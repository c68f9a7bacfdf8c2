//! The crate's error type and the single helper that checks every HDF5 C call.
//!
//! Every HDF5 call goes through [`h5call`]: it runs the call under hdf5-metno's global
//! reentrant lock (the Debian library is not thread-safe), and turns a negative return into
//! [`IoError::Hdf5`] with the library's error stack rendered into `detail`.

use std::path::{Path, PathBuf};

/// Result alias used throughout the crate.
pub type Result<T, E = IoError> = std::result::Result<T, E>;

/// Everything that can go wrong while writing or reading meltpoint files.
///
/// Bad files never panic: a truncated file, a wrong format version and a flipped byte in a
/// dataset each map to their own variant.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// An HDF5 library call failed.
    #[error("HDF5 {op} failed on {file}: {detail}")]
    Hdf5 {
        /// File the call was about (empty when no file is involved).
        file: String,
        /// The call and the object it touched, e.g. `H5Dopen(nodes/temperature)`.
        op: String,
        /// The HDF5 error stack, outermost frame first.
        detail: String,
    },
    /// The file is shorter than its superblock says: it was cut while being written or copied.
    #[error("{path} is truncated: {detail}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What HDF5 reported.
        detail: String,
    },
    /// The file or one of its objects is not what meltpoint wrote (bad signature, bad metadata,
    /// inconsistent chunk table).
    #[error("{path} is corrupt at {dataset}: {detail}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The dataset or group concerned (`/` for the file itself).
        dataset: String,
        /// What is wrong.
        detail: String,
    },
    /// The stored checksum of one writer chunk does not match its data.
    #[error("checksum mismatch in {path}:{dataset}, writer chunk {chunk} (rows {rows_start}..{rows_end})")]
    ChecksumMismatch {
        /// The file.
        path: PathBuf,
        /// The dataset whose data is damaged.
        dataset: String,
        /// Index of the damaged writer chunk (= writer rank).
        chunk: u64,
        /// First global row of that chunk.
        rows_start: u64,
        /// One past the last global row of that chunk.
        rows_end: u64,
    },
    /// The file was written with another checkpoint format version.
    #[error("{path} has format_version {found}, this build reads {expected}")]
    FormatVersion {
        /// The file.
        path: PathBuf,
        /// Version stored in the file.
        found: u32,
        /// Version this crate writes and reads ([`crate::FORMAT_VERSION`]).
        expected: u32,
    },
    /// A required dataset, group or attribute does not exist.
    #[error("{path} has no {dataset}")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The dataset, group or attribute (attributes are written `@name` or `obj@name`).
        dataset: String,
    },
    /// A dataset or attribute is stored with another element type than the one asked for.
    #[error("{path}:{dataset} holds {found}, asked for {expected}")]
    TypeMismatch {
        /// The file.
        path: PathBuf,
        /// The dataset or attribute.
        dataset: String,
        /// The type asked for.
        expected: String,
        /// The type stored.
        found: String,
    },
    /// The caller passed something inconsistent (slice length not a multiple of the row width,
    /// a row range beyond the dataset, `keep = 0`, ...).
    #[error("invalid argument for {what}: {detail}")]
    Invalid {
        /// The dataset or operation concerned.
        what: String,
        /// What is wrong.
        detail: String,
    },
    /// An MPI operation failed, or another rank failed inside a collective operation.
    #[error("MPI {op}: {detail}")]
    Mpi {
        /// The collective operation.
        op: String,
        /// What happened.
        detail: String,
    },
    /// A file-system operation (rename, symlink, remove, write) failed.
    #[error("{op} {path}: {source}")]
    Fs {
        /// The operation.
        op: &'static str,
        /// The path it was applied to.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl IoError {
    /// Short machine-readable name of the variant, used to agree on errors across ranks.
    pub fn kind(&self) -> &'static str {
        match self {
            IoError::Hdf5 { .. } => "hdf5",
            IoError::Truncated { .. } => "truncated",
            IoError::Corrupt { .. } => "corrupt",
            IoError::ChecksumMismatch { .. } => "checksum",
            IoError::FormatVersion { .. } => "format_version",
            IoError::Missing { .. } => "missing",
            IoError::TypeMismatch { .. } => "type",
            IoError::Invalid { .. } => "invalid",
            IoError::Mpi { .. } => "mpi",
            IoError::Fs { .. } => "fs",
        }
    }

    /// Builds an [`IoError::Fs`].
    pub(crate) fn fs(op: &'static str, path: &Path, source: std::io::Error) -> Self {
        IoError::Fs { op, path: path.to_path_buf(), source }
    }

    /// Builds an [`IoError::Invalid`].
    pub(crate) fn invalid(what: impl Into<String>, detail: impl Into<String>) -> Self {
        IoError::Invalid { what: what.into(), detail: detail.into() }
    }
}

/// Return codes of HDF5 calls that signal failure with a sentinel.
pub trait H5Ret: Copy {
    /// Whether this value is the failure sentinel.
    fn is_failure(self) -> bool;
}

impl H5Ret for i32 {
    fn is_failure(self) -> bool {
        self < 0
    }
}

impl H5Ret for i64 {
    fn is_failure(self) -> bool {
        self < 0
    }
}

/// Renders the current HDF5 error stack (outermost frame first) as one line.
///
/// Must be called under the HDF5 lock, right after the failing call.
fn current_stack() -> String {
    match hdf5::Error::query() {
        Ok(err) => match err.stack() {
            Some(stack) if !stack.is_empty() => {
                stack.iter().map(|f| format!("{}(): {}", f.func(), f.desc())).collect::<Vec<_>>().join("; ")
            }
            _ => err.to_string(),
        },
        Err(e) => format!("(no HDF5 error stack: {e})"),
    }
}

/// Runs one HDF5 C call under the library lock and checks its return value.
///
/// `op` names the call and its object (it is only formatted on failure); `file` is the file
/// the call is about. A failure sentinel becomes [`IoError::Hdf5`] with the error stack.
pub fn h5call<T, F, O>(file: &Path, op: O, call: F) -> Result<T>
where
    T: H5Ret,
    F: FnOnce() -> T,
    O: FnOnce() -> String,
{
    hdf5::sync::sync(|| {
        let value = call();
        if value.is_failure() {
            Err(IoError::Hdf5 { file: file.display().to_string(), op: op(), detail: current_stack() })
        } else {
            Ok(value)
        }
    })
}
