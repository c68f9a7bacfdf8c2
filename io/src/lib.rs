//! Parallel HDF5 checkpoints, XDMF field output and quantity-of-interest tables.
//!
//! The crate is generic: it knows named, typed columns (`f64`, `u64`, `i64`, `u8`, with a row
//! width), per-rank row counts, attributes and text blobs, never the solver's types.
//! See `README.md` for the on-disk layout.

pub mod element;
pub mod error;
pub mod file;
pub mod hash;
pub mod layout;

pub use element::{Element, ElementKind};
pub use error::{IoError, Result};
pub use file::{AttrValue, ColumnInfo, ParFile, TransferMode};
pub use layout::{even_partition, exclusive_offsets, ChunkEntry};
pub mod checkpoint;
pub mod qoi;
pub mod xdmf;

pub use checkpoint::{CheckpointMeta, CheckpointReader, CheckpointWriter, PendingCheckpoint, FORMAT_VERSION};
pub use qoi::QoiTable;
pub use xdmf::{ArrayData, PointArray, PointGrid, XdmfSeries};

/// The environment variable that selects Open MPI's MPI-IO component.
pub const MPI_IO_COMPONENT_VAR: &str = "OMPI_MCA_io";

/// The MPI-IO component meltpoint asks Open MPI for unless the user chose one.
///
/// Open MPI's default component, OMPIO, opens a shared-file-pointer module on every
/// `MPI_File_open`; its `sm` module keeps a named POSIX semaphore `/dev/shm/sem.OMPIO_<file>`
/// that a process killed inside the open leaves behind, and every later open of a file of that
/// name then waits forever in a barrier (seen with a SIGKILLed checkpoint writer). Its other
/// modules write sidecar files beside the file (`.lock`, `.locktest.N`, `.data.N`,
/// `.metadata.N`). meltpoint never uses shared file pointers; ROMIO opens nothing but the file.
pub const MPI_IO_COMPONENT: &str = "romio321";

/// Select [`MPI_IO_COMPONENT`] for this process, unless `OMPI_MCA_io` is already set (the
/// user's choice is kept). Call before `MPI_Init`, while the process has a single thread:
/// Open MPI reads its MCA variables from the environment during initialization. Returns the
/// component in effect.
pub fn select_mpi_io_component() -> String {
    match std::env::var(MPI_IO_COMPONENT_VAR) {
        Ok(chosen) if !chosen.is_empty() => chosen,
        _ => {
            std::env::set_var(MPI_IO_COMPONENT_VAR, MPI_IO_COMPONENT);
            MPI_IO_COMPONENT.to_owned()
        }
    }
}
