//! A parallel HDF5 file opened collectively with the MPI-IO driver.
//!
//! All dataset transfers use `H5Pset_dxpl_mpio(H5FD_MPIO_COLLECTIVE)`. Every method that
//! creates or writes something, and every read, is **collective**: all ranks of the
//! communicator call it in the same order with the same names (the data and row ranges differ).
//!
//! Layout written for a column `g/name` by `P` writer ranks:
//! - `g/name`: the global array, `[rows]` (width 1) or `[rows, width]`, little-endian.
//! - `_meltpoint_io/chunks/g/name`: `u64 [P, 3]`, row `r` = (offset, count, xxh64) of the rows
//!   writer rank `r` wrote; the hash is over the little-endian bytes of those rows.
//! - attribute `columns` on `_meltpoint_io`: newline-separated list of all columns, written by
//!   [`ParFile::close`] (its absence means the writer did not finish).

use std::ffi::CString;
use std::ops::Range;
use std::os::raw::{c_int, c_void};
use std::path::{Path, PathBuf};

use hdf5_sys::h5::{hsize_t, HADDR_UNDEF};
use hdf5_sys::h5a::{H5Aclose, H5Acreate2, H5Adelete, H5Aexists, H5Aget_type, H5Aopen, H5Aread, H5Awrite};
use hdf5_sys::h5d::{
    H5Dclose, H5Dcreate2, H5Dget_offset, H5Dget_space, H5Dget_type, H5Dopen2, H5Dread, H5Dwrite,
    H5D_FILL_TIME_NEVER,
};
use hdf5_sys::h5f::{
    H5Fclose, H5Fcreate, H5Fopen, H5F_ACC_RDONLY, H5F_ACC_RDWR, H5F_ACC_TRUNC, H5F_LIBVER_LATEST,
    H5F_LIBVER_V18,
};
use hdf5_sys::h5g::{H5Gclose, H5Gcreate2};
use hdf5_sys::h5i::hid_t;
use hdf5_sys::h5l::H5Lexists;
use hdf5_sys::h5o::{H5Oclose, H5Oopen};
use hdf5_sys::h5p::{
    H5FD_mpio_xfer_t, H5Pclose, H5Pcreate, H5Pset_create_intermediate_group, H5Pset_dxpl_mpio,
    H5Pset_fapl_mpio, H5Pset_fill_time, H5Pset_libver_bounds, H5P_DEFAULT,
};
use hdf5_sys::h5s::{
    H5Sclose, H5Screate, H5Screate_simple, H5Sget_simple_extent_dims, H5Sget_simple_extent_ndims,
    H5Sselect_hyperslab, H5Sselect_none, H5S_SCALAR, H5S_SELECT_SET,
};
use hdf5_sys::h5t::{
    H5Tclose, H5Tcopy, H5Tget_class, H5Tget_sign, H5Tget_size, H5Tis_variable_str, H5Tset_size, H5T_SGN_2,
};
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

use crate::element::{bytes_of, fix_endian, to_le, Element, ElementKind};
use crate::error::{h5call, IoError, Result};
use crate::hash::xxh64;
use crate::layout::{check_table, chunk_span, chunks_touching, even_partition, ChunkEntry};

/// Group holding this crate's bookkeeping (chunk tables, column index).
pub const META_GROUP: &str = "_meltpoint_io";
/// Group under [`META_GROUP`] mirroring every column path with its chunk table.
pub const CHUNKS_GROUP: &str = "_meltpoint_io/chunks";

unsafe extern "C" {
    // In libhdf5 (parallel builds) but not declared by hdf5-metno-sys.
    fn H5Pget_mpio_actual_io_mode(plist_id: hid_t, actual_io_mode: *mut c_int) -> c_int;
}

/// `H5D_mpio_actual_io_mode_t` as reported for the last transfer of this rank.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransferMode {
    /// No transfer yet.
    None,
    /// `H5D_MPIO_NO_COLLECTIVE`: the library fell back to independent I/O.
    Independent,
    /// `H5D_MPIO_CONTIGUOUS_COLLECTIVE` or one of the chunk-collective modes.
    Collective,
    /// Another value.
    Other(i32),
}

/// An owned HDF5 identifier, closed on drop with the matching `H5?close`.
struct Hid {
    id: hid_t,
    close: unsafe extern "C" fn(hid_t) -> c_int,
}

impl Drop for Hid {
    fn drop(&mut self) {
        let (id, close) = (self.id, self.close);
        // SAFETY: `id` was returned by the matching create/open call and is closed once.
        hdf5::sync::sync(|| unsafe {
            close(id);
        });
    }
}

/// A scalar or string attribute value.
#[derive(Clone, Debug, PartialEq)]
pub enum AttrValue {
    /// Stored `H5T_STD_U32LE`.
    U32(u32),
    /// Stored `H5T_STD_U64LE`.
    U64(u64),
    /// Stored `H5T_STD_I64LE`.
    I64(i64),
    /// Stored `H5T_IEEE_F64LE`.
    F64(f64),
    /// Stored as a fixed-length, NUL-terminated, UTF-8 `H5T_C_S1` string.
    Str(String),
}

impl AttrValue {
    fn type_name(&self) -> &'static str {
        match self {
            AttrValue::U32(_) => "u32",
            AttrValue::U64(_) => "u64",
            AttrValue::I64(_) => "i64",
            AttrValue::F64(_) => "f64",
            AttrValue::Str(_) => "string",
        }
    }
}

/// Shape, type and writer layout of a stored column.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnInfo {
    /// Dataset path (no leading `/`).
    pub name: String,
    /// Element type.
    pub kind: ElementKind,
    /// Global row count.
    pub rows: u64,
    /// Elements per row (1 for a 1-D dataset).
    pub width: u64,
    /// One entry per writer rank: its offset, count and checksum.
    pub chunks: Vec<ChunkEntry>,
}

impl ColumnInfo {
    /// Writer offsets, one per writer rank.
    pub fn writer_offsets(&self) -> Vec<u64> {
        self.chunks.iter().map(|c| c.offset).collect()
    }
    /// Writer row counts, one per writer rank.
    pub fn writer_counts(&self) -> Vec<u64> {
        self.chunks.iter().map(|c| c.count).collect()
    }
}

fn cstr(s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| IoError::invalid(s, "name contains a NUL byte"))
}

fn normalize(name: &str) -> String {
    name.trim_matches('/').to_string()
}

fn chunk_table_name(column: &str) -> String {
    format!("{CHUNKS_GROUP}/{column}")
}

/// A collectively opened parallel HDF5 file.
pub struct ParFile {
    comm: SimpleCommunicator,
    path: PathBuf,
    fid: Option<Hid>,
    writable: bool,
    columns: Vec<String>,
    last_mode: TransferMode,
}

impl std::fmt::Debug for ParFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParFile")
            .field("path", &self.path)
            .field("writable", &self.writable)
            .field("ranks", &self.comm.size())
            .finish()
    }
}

impl ParFile {
    /// Creates (truncating) `path` collectively on `comm`.
    pub fn create<C: Communicator>(comm: &C, path: impl AsRef<Path>) -> Result<Self> {
        Self::open_mode(comm, path.as_ref(), Mode::Create)
    }

    /// Opens an existing file read-only, collectively.
    pub fn open<C: Communicator>(comm: &C, path: impl AsRef<Path>) -> Result<Self> {
        Self::open_mode(comm, path.as_ref(), Mode::Read)
    }

    /// Opens an existing file read-write, collectively (to add or replace attributes).
    pub fn open_rw<C: Communicator>(comm: &C, path: impl AsRef<Path>) -> Result<Self> {
        Self::open_mode(comm, path.as_ref(), Mode::ReadWrite)
    }

    fn open_mode<C: Communicator>(comm: &C, path: &Path, mode: Mode) -> Result<Self> {
        let comm = comm.duplicate();
        let mut me = ParFile {
            comm,
            path: path.to_path_buf(),
            fid: None,
            writable: mode != Mode::Read,
            columns: Vec::new(),
            last_mode: TransferMode::None,
        };
        let pre = if mode == Mode::Create {
            cstr(&path.to_string_lossy())
        } else {
            match std::fs::metadata(path) {
                Ok(m) if m.is_file() => cstr(&path.to_string_lossy()),
                Ok(_) => Err(IoError::invalid(path.display().to_string(), "not a file")),
                Err(e) => Err(IoError::fs("open", path, e)),
            }
        };
        let cpath = me.agree("open", pre)?;
        let fapl = me.plist(*hdf5::globals::H5P_FILE_ACCESS, "H5Pcreate(fapl)")?;
        let raw_comm = me.comm.as_raw();
        me.call("H5Pset_fapl_mpio", || unsafe {
            H5Pset_fapl_mpio(fapl.id, raw_comm, mpi::ffi::RSMPI_INFO_NULL)
        })?;
        if mode == Mode::Create {
            me.call("H5Pset_libver_bounds", || unsafe {
                H5Pset_libver_bounds(fapl.id, H5F_LIBVER_V18, H5F_LIBVER_LATEST)
            })?;
        }
        let opened = match mode {
            Mode::Create => h5call(
                path,
                || "H5Fcreate".into(),
                || unsafe { H5Fcreate(cpath.as_ptr(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.id) },
            ),
            Mode::Read | Mode::ReadWrite => {
                let flags = if mode == Mode::Read { H5F_ACC_RDONLY } else { H5F_ACC_RDWR };
                h5call(path, || "H5Fopen".into(), || unsafe { H5Fopen(cpath.as_ptr(), flags, fapl.id) })
                    .map_err(|e| classify_open_error(path, e))
            }
        };
        let id = opened?;
        me.fid = Some(Hid { id, close: H5Fclose });
        if mode != Mode::Create {
            me.columns = me.read_index().unwrap_or_default();
        }
        Ok(me)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The (duplicated) communicator the file was opened on.
    pub fn comm(&self) -> &SimpleCommunicator {
        &self.comm
    }

    /// How this rank's last dataset transfer was actually carried out by HDF5.
    pub fn last_transfer_mode(&self) -> TransferMode {
        self.last_mode
    }

    /// The columns written so far (writer) or listed in the file's index (reader).
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    fn fid(&self) -> Result<hid_t> {
        self.fid
            .as_ref()
            .map(|h| h.id)
            .ok_or_else(|| IoError::invalid(self.path.display().to_string(), "file already closed"))
    }

    fn call<T: crate::error::H5Ret>(&self, op: &str, f: impl FnOnce() -> T) -> Result<T> {
        h5call(&self.path, || op.to_string(), f)
    }

    fn plist(&self, class: hid_t, op: &str) -> Result<Hid> {
        let id = self.call(op, || unsafe { H5Pcreate(class) })?;
        Ok(Hid { id, close: H5Pclose })
    }

    /// Makes every rank fail if any rank failed locally (so no rank enters a collective HDF5
    /// call that the others skip).
    fn agree<T>(&self, op: &str, local: Result<T>) -> Result<T> {
        agree_all(&self.comm, &format!("{op} on {}", self.path.display()), local)
    }

    fn require_writable(&self, what: &str) -> Result<()> {
        if self.writable {
            Ok(())
        } else {
            Err(IoError::invalid(what, "file is open read-only"))
        }
    }

    /// Whether a link (group or dataset) exists at `path` (`/`-separated; the root exists).
    pub fn exists(&self, path: &str) -> Result<bool> {
        let fid = self.fid()?;
        let mut prefix = String::new();
        for part in path.split('/').filter(|p| !p.is_empty()) {
            if !prefix.is_empty() {
                prefix.push('/');
            }
            prefix.push_str(part);
            let c = cstr(&prefix)?;
            let r = self.call(&format!("H5Lexists({prefix})"), || unsafe {
                H5Lexists(fid, c.as_ptr(), H5P_DEFAULT)
            })?;
            if r == 0 {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Creates a group (and its parents) collectively; existing groups are left alone.
    pub fn create_group(&mut self, path: &str) -> Result<()> {
        self.require_writable(path)?;
        let path = normalize(path);
        if path.is_empty() || self.exists(&path)? {
            return Ok(());
        }
        let fid = self.fid()?;
        let lcpl = self.lcpl()?;
        let c = cstr(&path)?;
        let id = self.call(&format!("H5Gcreate({path})"), || unsafe {
            H5Gcreate2(fid, c.as_ptr(), lcpl.id, H5P_DEFAULT, H5P_DEFAULT)
        })?;
        drop(Hid { id, close: H5Gclose });
        Ok(())
    }

    fn lcpl(&self) -> Result<Hid> {
        let lcpl = self.plist(*hdf5::globals::H5P_LINK_CREATE, "H5Pcreate(lcpl)")?;
        self.call("H5Pset_create_intermediate_group", || unsafe {
            H5Pset_create_intermediate_group(lcpl.id, 1)
        })?;
        Ok(lcpl)
    }

    fn create_dataset(&self, name: &str, kind: ElementKind, dims: &[u64]) -> Result<Hid> {
        let fid = self.fid()?;
        let dims_h: Vec<hsize_t> = dims.to_vec();
        let space = self.call(&format!("H5Screate_simple({name})"), || unsafe {
            H5Screate_simple(dims_h.len() as c_int, dims_h.as_ptr(), std::ptr::null())
        })?;
        let space = Hid { id: space, close: H5Sclose };
        let lcpl = self.lcpl()?;
        let dcpl = self.plist(*hdf5::globals::H5P_DATASET_CREATE, "H5Pcreate(dcpl)")?;
        self.call("H5Pset_fill_time", || unsafe { H5Pset_fill_time(dcpl.id, H5D_FILL_TIME_NEVER) })?;
        let c = cstr(name)?;
        let ty = kind.h5_type();
        let id = self.call(&format!("H5Dcreate({name})"), || unsafe {
            H5Dcreate2(fid, c.as_ptr(), ty, space.id, lcpl.id, dcpl.id, H5P_DEFAULT)
        })?;
        Ok(Hid { id, close: H5Dclose })
    }

    fn open_dataset(&self, name: &str) -> Result<Hid> {
        if !self.exists(name)? {
            return Err(IoError::Missing { path: self.path.clone(), dataset: name.to_string() });
        }
        let fid = self.fid()?;
        let c = cstr(name)?;
        let id =
            self.call(&format!("H5Dopen({name})"), || unsafe { H5Dopen2(fid, c.as_ptr(), H5P_DEFAULT) })?;
        Ok(Hid { id, close: H5Dclose })
    }

    /// Collective transfer of global rows `rows` of a `[rows, width]` dataset from/to `buf`.
    fn transfer(&mut self, dset: &Hid, name: &str, shape: Shape, rows: Range<u64>, buf: Buf) -> Result<()> {
        let Shape { kind, ndims, width } = shape;
        let fspace = self.call(&format!("H5Dget_space({name})"), || unsafe { H5Dget_space(dset.id) })?;
        let fspace = Hid { id: fspace, close: H5Sclose };
        let n = rows.end - rows.start;
        let mspace = if n == 0 {
            self.call(&format!("H5Sselect_none({name})"), || unsafe { H5Sselect_none(fspace.id) })?;
            let one: [hsize_t; 1] = [1];
            let m = self.call("H5Screate_simple(mem)", || unsafe {
                H5Screate_simple(1, one.as_ptr(), std::ptr::null())
            })?;
            let m = Hid { id: m, close: H5Sclose };
            self.call("H5Sselect_none(mem)", || unsafe { H5Sselect_none(m.id) })?;
            m
        } else {
            let (start, count): (Vec<hsize_t>, Vec<hsize_t>) =
                if ndims == 1 { (vec![rows.start], vec![n]) } else { (vec![rows.start, 0], vec![n, width]) };
            self.call(&format!("H5Sselect_hyperslab({name})"), || unsafe {
                H5Sselect_hyperslab(
                    fspace.id,
                    H5S_SELECT_SET,
                    start.as_ptr(),
                    std::ptr::null(),
                    count.as_ptr(),
                    std::ptr::null(),
                )
            })?;
            let m = self.call("H5Screate_simple(mem)", || unsafe {
                H5Screate_simple(count.len() as c_int, count.as_ptr(), std::ptr::null())
            })?;
            Hid { id: m, close: H5Sclose }
        };
        let dxpl = self.plist(*hdf5::globals::H5P_DATASET_XFER, "H5Pcreate(dxpl)")?;
        self.call("H5Pset_dxpl_mpio(COLLECTIVE)", || unsafe {
            H5Pset_dxpl_mpio(dxpl.id, H5FD_mpio_xfer_t::H5FD_MPIO_COLLECTIVE)
        })?;
        let ty = kind.h5_type();
        match buf {
            Buf::Write(p) => self.call(&format!("H5Dwrite({name})"), || unsafe {
                H5Dwrite(dset.id, ty, mspace.id, fspace.id, dxpl.id, p)
            })?,
            Buf::Read(p) => self.call(&format!("H5Dread({name})"), || unsafe {
                H5Dread(dset.id, ty, mspace.id, fspace.id, dxpl.id, p)
            })?,
        };
        let mut mode: c_int = -1;
        let r = hdf5::sync::sync(|| unsafe { H5Pget_mpio_actual_io_mode(dxpl.id, &mut mode) });
        self.last_mode = match (r, mode) {
            (r, _) if r < 0 => TransferMode::Other(-1),
            (_, 0) => TransferMode::Independent,
            (_, 2) | (_, 4) => TransferMode::Collective,
            (_, m) => TransferMode::Other(m),
        };
        Ok(())
    }

    /// Writes a distributed column collectively.
    ///
    /// Each rank passes its own rows (`local.len()` must be a multiple of `width`); rank `r`'s
    /// rows land after those of ranks `0..r` (offsets from an MPI exclusive scan of the
    /// counts). The dataset is `[rows]` for `width == 1`, else `[rows, width]`. The writer
    /// layout and the per-chunk XXH64 go to `_meltpoint_io/chunks/<name>`.
    pub fn write_column<T: Element>(&mut self, name: &str, width: usize, local: &[T]) -> Result<()> {
        let name = normalize(name);
        let pre = self.require_writable(&name).and_then(|_| {
            if width == 0 || local.len() % width != 0 {
                Err(IoError::invalid(
                    &name,
                    format!("{} elements is not a multiple of width {width}", local.len()),
                ))
            } else if name.is_empty() || name.starts_with(META_GROUP) {
                Err(IoError::invalid(&name, "reserved or empty dataset name"))
            } else {
                Ok(())
            }
        });
        self.agree(&format!("write_column({name})"), pre)?;
        let count = (local.len() / width) as u64;
        let mut offset = 0u64;
        self.comm.exclusive_scan_into(&count, &mut offset, SystemOperation::sum());
        if self.comm.rank() == 0 {
            offset = 0; // MPI leaves rank 0's exclusive-scan result undefined.
        }
        let mut total = 0u64;
        self.comm.all_reduce_into(&count, &mut total, SystemOperation::sum());
        let le = to_le(local);
        let hash = xxh64(bytes_of(&le));

        let width64 = width as u64;
        let ndims = if width == 1 { 1 } else { 2 };
        let dims: Vec<u64> = if ndims == 1 { vec![total] } else { vec![total, width64] };
        let dset = self.create_dataset(&name, T::KIND, &dims)?;
        // An empty column (e.g. no ray in flight) is a zero-row dataset: HDF5 refuses a
        // transfer into it (address overflow), and there is nothing to move. `total` is the
        // same on every rank, so all skip the collective call together.
        if total > 0 {
            self.transfer(
                &dset,
                &name,
                Shape { kind: T::KIND, ndims, width: width64 },
                offset..offset + count,
                Buf::Write(le.as_ptr().cast()),
            )?;
        }
        drop(dset);
        let mode = self.last_mode;

        let size = self.comm.size() as u64;
        let rank = self.comm.rank() as u64;
        let tname = chunk_table_name(&name);
        let table = self.create_dataset(&tname, ElementKind::U64, &[size, 3])?;
        let row = to_le(&[offset, count, hash]).into_owned();
        self.transfer(
            &table,
            &tname,
            Shape { kind: ElementKind::U64, ndims: 2, width: 3 },
            rank..rank + 1,
            Buf::Write(row.as_ptr().cast()),
        )?;
        self.last_mode = mode;
        self.columns.push(name);
        Ok(())
    }

    /// Writes a text blob (UTF-8 bytes as a `u8` column written by rank 0; every rank passes
    /// the same text, only rank 0's is stored). Checksummed like any column.
    pub fn write_text(&mut self, name: &str, text: &str) -> Result<()> {
        let bytes: &[u8] = if self.comm.rank() == 0 { text.as_bytes() } else { &[] };
        self.write_column(name, 1, bytes)
    }

    /// Reads a text blob written by [`ParFile::write_text`] on every rank.
    pub fn read_text(&mut self, name: &str) -> Result<String> {
        let info = self.column_info(name)?;
        let bytes = self.read_rows::<u8>(name, 0..info.rows)?;
        String::from_utf8(bytes).map_err(|e| IoError::Corrupt {
            path: self.path.clone(),
            dataset: normalize(name),
            detail: format!("text is not UTF-8: {e}"),
        })
    }

    /// Shape, type and writer layout of a column (collective: reads the chunk table).
    pub fn column_info(&mut self, name: &str) -> Result<ColumnInfo> {
        let name = normalize(name);
        let dset = self.open_dataset(&name)?;
        let (kind, dims) = self.dataset_type_and_dims(&dset, &name)?;
        let (rows, width) = match dims.as_slice() {
            [r] => (*r, 1),
            [r, w] => (*r, *w),
            _ => {
                return Err(IoError::Corrupt {
                    path: self.path.clone(),
                    dataset: name,
                    detail: format!("expected 1 or 2 dimensions, found {}", dims.len()),
                })
            }
        };
        drop(dset);
        let tname = chunk_table_name(&name);
        let table = self.open_dataset(&tname).map_err(|e| match e {
            IoError::Missing { path, .. } => IoError::Corrupt {
                path,
                dataset: name.clone(),
                detail: "no chunk table (not written by meltpoint-io?)".into(),
            },
            e => e,
        })?;
        let (tkind, tdims) = self.dataset_type_and_dims(&table, &tname)?;
        let fpath = self.path.clone();
        let corrupt =
            |detail: String| IoError::Corrupt { path: fpath.clone(), dataset: tname.clone(), detail };
        if tkind != ElementKind::U64 || tdims.len() != 2 || tdims[1] != 3 {
            return Err(corrupt(format!("chunk table has type {tkind:?} and shape {tdims:?}")));
        }
        let p = tdims[0];
        let mut raw = vec![0u64; (p * 3) as usize];
        self.transfer(
            &table,
            &tname,
            Shape { kind: ElementKind::U64, ndims: 2, width: 3 },
            0..p,
            Buf::Read(raw.as_mut_ptr().cast()),
        )?;
        fix_endian(&mut raw);
        let chunks: Vec<ChunkEntry> =
            raw.chunks_exact(3).map(|c| ChunkEntry { offset: c[0], count: c[1], hash: c[2] }).collect();
        check_table(&chunks, rows).map_err(corrupt)?;
        Ok(ColumnInfo { name, kind, rows, width, chunks })
    }

    fn dataset_type_and_dims(&self, dset: &Hid, name: &str) -> Result<(ElementKind, Vec<u64>)> {
        let ty = self.call(&format!("H5Dget_type({name})"), || unsafe { H5Dget_type(dset.id) })?;
        let ty = Hid { id: ty, close: H5Tclose };
        let class = hdf5::sync::sync(|| unsafe { H5Tget_class(ty.id) }) as i32;
        let size = hdf5::sync::sync(|| unsafe { H5Tget_size(ty.id) });
        let signed = hdf5::sync::sync(|| unsafe { H5Tget_sign(ty.id) }) == H5T_SGN_2;
        let kind = ElementKind::from_h5(class, size, signed).ok_or_else(|| IoError::TypeMismatch {
            path: self.path.clone(),
            dataset: name.to_string(),
            expected: "f64, u64, i64 or u8".into(),
            found: format!("HDF5 class {class}, {size} bytes"),
        })?;
        let space = self.call(&format!("H5Dget_space({name})"), || unsafe { H5Dget_space(dset.id) })?;
        let space = Hid { id: space, close: H5Sclose };
        let nd =
            self.call("H5Sget_simple_extent_ndims", || unsafe { H5Sget_simple_extent_ndims(space.id) })?;
        let mut dims = vec![0 as hsize_t; nd as usize];
        self.call("H5Sget_simple_extent_dims", || unsafe {
            H5Sget_simple_extent_dims(space.id, dims.as_mut_ptr(), std::ptr::null_mut())
        })?;
        Ok((kind, dims))
    }

    /// Reads global rows `rows` of a column on this rank (collective; each rank asks for its
    /// own range, possibly empty, independent of how many ranks wrote the file).
    ///
    /// The whole writer chunks overlapping the range are read and their checksums verified;
    /// if any rank finds a damaged chunk, every rank returns [`IoError::ChecksumMismatch`]
    /// for the lowest damaged chunk index.
    pub fn read_rows<T: Element>(&mut self, name: &str, rows: Range<u64>) -> Result<Vec<T>> {
        let info = self.column_info(name)?;
        if info.kind != T::KIND {
            return Err(IoError::TypeMismatch {
                path: self.path.clone(),
                dataset: info.name,
                expected: T::KIND.name().into(),
                found: info.kind.name().into(),
            });
        }
        let pre = if rows.start > rows.end || rows.end > info.rows {
            Err(IoError::invalid(&info.name, format!("rows {rows:?} outside 0..{}", info.rows)))
        } else {
            Ok(())
        };
        self.agree(&format!("read_rows({})", info.name), pre)?;
        if info.rows == 0 {
            return Ok(Vec::new()); // a zero-row dataset: nothing to read (see write_column)
        }
        let touched = chunks_touching(&info.chunks, rows.clone());
        let span = chunk_span(&info.chunks, touched.clone());
        let w = info.width;
        let mut buf = vec![T::default(); ((span.end - span.start) * w) as usize];
        let dset = self.open_dataset(&info.name)?;
        let ndims = if w == 1 && self.dataset_ndims(&dset)? == 1 { 1 } else { 2 };
        self.transfer(
            &dset,
            &info.name,
            Shape { kind: T::KIND, ndims, width: w },
            span.clone(),
            Buf::Read(buf.as_mut_ptr().cast()),
        )?;
        let mut bad = u64::MAX;
        for (i, e) in info.chunks[touched.clone()].iter().enumerate() {
            let a = ((e.offset - span.start) * w) as usize;
            let b = a + (e.count * w) as usize;
            if xxh64(bytes_of(&buf[a..b])) != e.hash {
                bad = (touched.start + i) as u64;
                break;
            }
        }
        let mut first_bad = u64::MAX;
        self.comm.all_reduce_into(&bad, &mut first_bad, SystemOperation::min());
        if first_bad != u64::MAX {
            let e = info.chunks[first_bad as usize];
            return Err(IoError::ChecksumMismatch {
                path: self.path.clone(),
                dataset: info.name,
                chunk: first_bad,
                rows_start: e.offset,
                rows_end: e.offset + e.count,
            });
        }
        if rows.start >= rows.end {
            return Ok(Vec::new());
        }
        fix_endian(&mut buf);
        let a = ((rows.start - span.start) * w) as usize;
        let b = a + ((rows.end - rows.start) * w) as usize;
        buf.truncate(b);
        buf.drain(..a);
        Ok(buf)
    }

    fn dataset_ndims(&self, dset: &Hid) -> Result<usize> {
        let space = self.call("H5Dget_space", || unsafe { H5Dget_space(dset.id) })?;
        let space = Hid { id: space, close: H5Sclose };
        let nd =
            self.call("H5Sget_simple_extent_ndims", || unsafe { H5Sget_simple_extent_ndims(space.id) })?;
        Ok(nd as usize)
    }

    /// Reads a whole column on every rank.
    pub fn read_all<T: Element>(&mut self, name: &str) -> Result<Vec<T>> {
        let info = self.column_info(name)?;
        self.read_rows(name, 0..info.rows)
    }

    /// Verifies the checksum of every chunk of every column in the file's index, the chunks
    /// spread over the ranks (collective). Fails with [`IoError::Corrupt`] if the index is
    /// missing (the writer never finished) and [`IoError::ChecksumMismatch`] on damage.
    pub fn verify_all(&mut self) -> Result<()> {
        let index = self.read_index()?;
        let (size, rank) = (self.comm.size() as u64, self.comm.rank() as u64);
        for name in &index {
            let info = self.column_info(name)?;
            let mine = even_partition(info.chunks.len() as u64, size, rank);
            let rows = chunk_span(&info.chunks, mine.start as usize..mine.end as usize);
            match info.kind {
                ElementKind::F64 => self.read_rows::<f64>(name, rows).map(|_| ())?,
                ElementKind::U64 => self.read_rows::<u64>(name, rows).map(|_| ())?,
                ElementKind::I64 => self.read_rows::<i64>(name, rows).map(|_| ())?,
                ElementKind::U8 => self.read_rows::<u8>(name, rows).map(|_| ())?,
            }
        }
        Ok(())
    }

    fn read_index(&self) -> Result<Vec<String>> {
        match self.attr(META_GROUP, "columns")? {
            AttrValue::Str(s) => Ok(s.lines().filter(|l| !l.is_empty()).map(String::from).collect()),
            other => Err(IoError::TypeMismatch {
                path: self.path.clone(),
                dataset: format!("{META_GROUP}@columns"),
                expected: "string".into(),
                found: other.type_name().into(),
            }),
        }
    }

    /// File offset of a contiguous dataset's data (`H5Dget_offset`), `None` if it has no
    /// storage yet. Useful to test corruption handling.
    pub fn data_offset(&self, name: &str) -> Result<Option<u64>> {
        let dset = self.open_dataset(&normalize(name))?;
        let off = hdf5::sync::sync(|| unsafe { H5Dget_offset(dset.id) });
        Ok(if off == HADDR_UNDEF { None } else { Some(off) })
    }

    fn open_object(&self, object: &str) -> Result<Hid> {
        let object = normalize(object);
        if !self.exists(&object)? {
            return Err(IoError::Missing { path: self.path.clone(), dataset: object });
        }
        let fid = self.fid()?;
        let c = cstr(if object.is_empty() { "/" } else { &object })?;
        let id =
            self.call(&format!("H5Oopen({object})"), || unsafe { H5Oopen(fid, c.as_ptr(), H5P_DEFAULT) })?;
        Ok(Hid { id, close: H5Oclose })
    }

    /// Sets (creates or replaces) attribute `name` on the group or dataset `object` (`/` for
    /// the root). Collective: every rank passes the same value.
    pub fn set_attr(&mut self, object: &str, name: &str, value: &AttrValue) -> Result<()> {
        self.require_writable(name)?;
        let obj = self.open_object(object)?;
        let cname = cstr(name)?;
        let exists =
            self.call(&format!("H5Aexists({name})"), || unsafe { H5Aexists(obj.id, cname.as_ptr()) })?;
        if exists > 0 {
            self.call(&format!("H5Adelete({name})"), || unsafe { H5Adelete(obj.id, cname.as_ptr()) })?;
        }
        let space = self.call("H5Screate(scalar)", || unsafe { H5Screate(H5S_SCALAR) })?;
        let space = Hid { id: space, close: H5Sclose };
        let (ty, owned_ty): (hid_t, Option<Hid>) = match value {
            AttrValue::U32(_) => (*hdf5::globals::H5T_STD_U32LE, None),
            AttrValue::U64(_) => (*hdf5::globals::H5T_STD_U64LE, None),
            AttrValue::I64(_) => (*hdf5::globals::H5T_STD_I64LE, None),
            AttrValue::F64(_) => (*hdf5::globals::H5T_IEEE_F64LE, None),
            AttrValue::Str(s) => {
                if s.contains('\0') {
                    return Err(IoError::invalid(name, "string attribute contains NUL"));
                }
                let t = self.call("H5Tcopy(C_S1)", || unsafe { H5Tcopy(*hdf5::globals::H5T_C_S1) })?;
                let t = Hid { id: t, close: H5Tclose };
                let len = s.len() + 1;
                self.call("H5Tset_size", || unsafe { H5Tset_size(t.id, len) })?;
                (t.id, Some(t))
            }
        };
        let attr = self.call(&format!("H5Acreate({name})"), || unsafe {
            H5Acreate2(obj.id, cname.as_ptr(), ty, space.id, H5P_DEFAULT, H5P_DEFAULT)
        })?;
        let attr = Hid { id: attr, close: H5Aclose };
        let op = format!("H5Awrite({name})");
        match value {
            AttrValue::U32(v) => {
                let v = v.to_le();
                self.call(&op, || unsafe { H5Awrite(attr.id, ty, (&v as *const u32).cast()) })?
            }
            AttrValue::U64(v) => {
                let v = v.to_le();
                self.call(&op, || unsafe { H5Awrite(attr.id, ty, (&v as *const u64).cast()) })?
            }
            AttrValue::I64(v) => {
                let v = v.to_le();
                self.call(&op, || unsafe { H5Awrite(attr.id, ty, (&v as *const i64).cast()) })?
            }
            AttrValue::F64(v) => {
                let v = v.native_to_le();
                self.call(&op, || unsafe { H5Awrite(attr.id, ty, (&v as *const f64).cast()) })?
            }
            AttrValue::Str(s) => {
                let mut bytes = s.as_bytes().to_vec();
                bytes.push(0);
                self.call(&op, || unsafe { H5Awrite(attr.id, ty, bytes.as_ptr().cast()) })?
            }
        };
        drop(attr);
        drop(owned_ty);
        Ok(())
    }

    /// Reads attribute `name` of `object` (`/` for the root); [`IoError::Missing`] (named
    /// `object@name`) if it does not exist.
    pub fn attr(&self, object: &str, name: &str) -> Result<AttrValue> {
        let obj = self.open_object(object)?;
        let label = format!("{}@{name}", normalize(object));
        let cname = cstr(name)?;
        let exists =
            self.call(&format!("H5Aexists({label})"), || unsafe { H5Aexists(obj.id, cname.as_ptr()) })?;
        if exists == 0 {
            return Err(IoError::Missing { path: self.path.clone(), dataset: label });
        }
        let attr = self
            .call(&format!("H5Aopen({label})"), || unsafe { H5Aopen(obj.id, cname.as_ptr(), H5P_DEFAULT) })?;
        let attr = Hid { id: attr, close: H5Aclose };
        let ty = self.call(&format!("H5Aget_type({label})"), || unsafe { H5Aget_type(attr.id) })?;
        let ty = Hid { id: ty, close: H5Tclose };
        let class = hdf5::sync::sync(|| unsafe { H5Tget_class(ty.id) }) as i32;
        let size = hdf5::sync::sync(|| unsafe { H5Tget_size(ty.id) });
        let signed = hdf5::sync::sync(|| unsafe { H5Tget_sign(ty.id) }) == H5T_SGN_2;
        let op = format!("H5Aread({label})");
        let mismatch = |found: String| IoError::TypeMismatch {
            path: self.path.clone(),
            dataset: label.clone(),
            expected: "u32, u64, i64, f64 or fixed-length string".into(),
            found,
        };
        match class {
            0 if !signed && size == 4 => {
                let mut v = 0u32;
                let t = *hdf5::globals::H5T_NATIVE_UINT32;
                self.call(&op, || unsafe { H5Aread(attr.id, t, (&mut v as *mut u32).cast()) })?;
                Ok(AttrValue::U32(v))
            }
            0 if !signed => {
                let mut v = 0u64;
                let t = *hdf5::globals::H5T_NATIVE_UINT64;
                self.call(&op, || unsafe { H5Aread(attr.id, t, (&mut v as *mut u64).cast()) })?;
                Ok(AttrValue::U64(v))
            }
            0 => {
                let mut v = 0i64;
                let t = *hdf5::globals::H5T_NATIVE_INT64;
                self.call(&op, || unsafe { H5Aread(attr.id, t, (&mut v as *mut i64).cast()) })?;
                Ok(AttrValue::I64(v))
            }
            1 => {
                let mut v = 0f64;
                let t = *hdf5::globals::H5T_NATIVE_DOUBLE;
                self.call(&op, || unsafe { H5Aread(attr.id, t, (&mut v as *mut f64).cast()) })?;
                Ok(AttrValue::F64(v))
            }
            3 => {
                let var = hdf5::sync::sync(|| unsafe { H5Tis_variable_str(ty.id) });
                if var != 0 {
                    return Err(mismatch("variable-length string".into()));
                }
                let mut bytes = vec![0u8; size];
                self.call(&op, || unsafe { H5Aread(attr.id, ty.id, bytes.as_mut_ptr().cast()) })?;
                let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                bytes.truncate(end);
                String::from_utf8(bytes).map(AttrValue::Str).map_err(|e| IoError::Corrupt {
                    path: self.path.clone(),
                    dataset: label.clone(),
                    detail: format!("string is not UTF-8: {e}"),
                })
            }
            _ => Err(mismatch(format!("HDF5 class {class}, {size} bytes"))),
        }
    }

    /// Reads an unsigned integer attribute (stored u32 or u64).
    pub fn attr_u64(&self, object: &str, name: &str) -> Result<u64> {
        match self.attr(object, name)? {
            AttrValue::U64(v) => Ok(v),
            AttrValue::U32(v) => Ok(u64::from(v)),
            other => Err(self.attr_mismatch(object, name, "u64", &other)),
        }
    }

    /// Reads an `f64` attribute.
    pub fn attr_f64(&self, object: &str, name: &str) -> Result<f64> {
        match self.attr(object, name)? {
            AttrValue::F64(v) => Ok(v),
            other => Err(self.attr_mismatch(object, name, "f64", &other)),
        }
    }

    /// Reads a string attribute.
    pub fn attr_str(&self, object: &str, name: &str) -> Result<String> {
        match self.attr(object, name)? {
            AttrValue::Str(v) => Ok(v),
            other => Err(self.attr_mismatch(object, name, "string", &other)),
        }
    }

    fn attr_mismatch(&self, object: &str, name: &str, expected: &str, found: &AttrValue) -> IoError {
        IoError::TypeMismatch {
            path: self.path.clone(),
            dataset: format!("{}@{name}", normalize(object)),
            expected: expected.into(),
            found: found.type_name().into(),
        }
    }

    /// Finishes the file collectively: writes the column index (writers), closes the file
    /// and reports any error of `H5Fclose`.
    pub fn close(mut self) -> Result<()> {
        if self.writable && self.fid.is_some() {
            self.create_group(META_GROUP)?;
            let index = self.columns.join("\n");
            self.set_attr(META_GROUP, "columns", &AttrValue::Str(index))?;
        }
        if let Some(mut h) = self.fid.take() {
            let id = h.id;
            // Disarm the drop guard: close explicitly to see the error.
            h.id = -1;
            h.close = noop_close;
            self.call("H5Fclose", || unsafe { H5Fclose(id) })?;
        }
        Ok(())
    }
}

/// Makes every rank of `comm` fail if any rank's `local` is an error (collective).
pub(crate) fn agree_all<C: Communicator, T>(comm: &C, op: &str, local: Result<T>) -> Result<T> {
    let mine = i32::from(local.is_err());
    let mut any = 0i32;
    comm.all_reduce_into(&mine, &mut any, SystemOperation::max());
    match local {
        Err(e) => Err(e),
        Ok(_) if any != 0 => {
            Err(IoError::Mpi { op: op.to_string(), detail: "failed on another rank".into() })
        }
        Ok(v) => Ok(v),
    }
}

unsafe extern "C" fn noop_close(_: hid_t) -> c_int {
    0
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    Create,
    Read,
    ReadWrite,
}

/// Element type, rank and row width of a dataset transfer.
#[derive(Clone, Copy)]
struct Shape {
    kind: ElementKind,
    ndims: usize,
    width: u64,
}

enum Buf {
    Write(*const c_void),
    Read(*mut c_void),
}

/// Maps an `H5Fopen` failure to `Truncated`/`Corrupt` when the HDF5 error stack says so.
fn classify_open_error(path: &Path, e: IoError) -> IoError {
    match e {
        IoError::Hdf5 { detail, .. } if detail.contains("truncated") => {
            IoError::Truncated { path: path.to_path_buf(), detail }
        }
        IoError::Hdf5 { detail, .. }
            if detail.contains("signature")
                || detail.contains("checksum")
                || detail.contains("superblock") =>
        {
            IoError::Corrupt { path: path.to_path_buf(), dataset: "/".into(), detail }
        }
        e => e,
    }
}
