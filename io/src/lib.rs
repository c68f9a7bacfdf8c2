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
