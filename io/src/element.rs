//! The element types a column may hold, and their HDF5 and XDMF names.

use hdf5_sys::h5i::hid_t;

/// Element type of a column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ElementKind {
    /// IEEE double, stored `H5T_IEEE_F64LE`.
    F64,
    /// Unsigned 64-bit integer, stored `H5T_STD_U64LE`.
    U64,
    /// Signed 64-bit integer, stored `H5T_STD_I64LE`.
    I64,
    /// Byte, stored `H5T_STD_U8LE` (flags, phase indicators, text blobs).
    U8,
}

impl ElementKind {
    /// Lower-case name used in messages and the README.
    pub fn name(self) -> &'static str {
        match self {
            ElementKind::F64 => "f64",
            ElementKind::U64 => "u64",
            ElementKind::I64 => "i64",
            ElementKind::U8 => "u8",
        }
    }

    /// Size of one element in bytes.
    pub fn size(self) -> usize {
        match self {
            ElementKind::U8 => 1,
            _ => 8,
        }
    }

    /// XDMF `NumberType` and `Precision`.
    pub fn xdmf_number_type(self) -> (&'static str, usize) {
        match self {
            ElementKind::F64 => ("Float", 8),
            ElementKind::U64 => ("UInt", 8),
            ElementKind::I64 => ("Int", 8),
            ElementKind::U8 => ("UChar", 1),
        }
    }

    /// The little-endian HDF5 type used both in the file and in memory.
    pub(crate) fn h5_type(self) -> hid_t {
        match self {
            ElementKind::F64 => *hdf5::globals::H5T_IEEE_F64LE,
            ElementKind::U64 => *hdf5::globals::H5T_STD_U64LE,
            ElementKind::I64 => *hdf5::globals::H5T_STD_I64LE,
            ElementKind::U8 => *hdf5::globals::H5T_STD_U8LE,
        }
    }

    /// Classifies a stored HDF5 type by class, size and sign.
    pub(crate) fn from_h5(class: i32, size: usize, signed: bool) -> Option<Self> {
        match (class, size, signed) {
            (1, 8, _) => Some(ElementKind::F64),
            (0, 8, false) => Some(ElementKind::U64),
            (0, 8, true) => Some(ElementKind::I64),
            (0, 1, false) => Some(ElementKind::U8),
            _ => None,
        }
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f64 {}
    impl Sealed for u64 {}
    impl Sealed for i64 {}
    impl Sealed for u8 {}
}

/// A plain-old-data element that can be stored in a column. Sealed: `f64`, `u64`, `i64`, `u8`.
pub trait Element: Copy + Default + Send + Sync + 'static + sealed::Sealed {
    /// Its kind.
    const KIND: ElementKind;
    /// Converts a value whose bytes are little-endian to the native representation
    /// (a no-op on little-endian machines).
    fn le_to_native(self) -> Self;
    /// Converts a native value to one whose bytes are little-endian.
    fn native_to_le(self) -> Self;
}

impl Element for f64 {
    const KIND: ElementKind = ElementKind::F64;
    fn le_to_native(self) -> Self {
        f64::from_bits(u64::from_le(self.to_bits()))
    }
    fn native_to_le(self) -> Self {
        f64::from_bits(self.to_bits().to_le())
    }
}

impl Element for u64 {
    const KIND: ElementKind = ElementKind::U64;
    fn le_to_native(self) -> Self {
        u64::from_le(self)
    }
    fn native_to_le(self) -> Self {
        self.to_le()
    }
}

impl Element for i64 {
    const KIND: ElementKind = ElementKind::I64;
    fn le_to_native(self) -> Self {
        i64::from_le(self)
    }
    fn native_to_le(self) -> Self {
        self.to_le()
    }
}

impl Element for u8 {
    const KIND: ElementKind = ElementKind::U8;
    fn le_to_native(self) -> Self {
        self
    }
    fn native_to_le(self) -> Self {
        self
    }
}

/// The bytes of a slice of elements (native order).
pub(crate) fn bytes_of<T: Element>(data: &[T]) -> &[u8] {
    // SAFETY: `Element` is sealed to f64/u64/i64/u8: no padding, every byte initialised.
    unsafe { std::slice::from_raw_parts(data.as_ptr().cast::<u8>(), std::mem::size_of_val(data)) }
}

/// The elements as little-endian data: borrowed on little-endian machines, copied otherwise.
pub(crate) fn to_le<T: Element>(data: &[T]) -> std::borrow::Cow<'_, [T]> {
    if cfg!(target_endian = "little") {
        std::borrow::Cow::Borrowed(data)
    } else {
        std::borrow::Cow::Owned(data.iter().map(|v| v.native_to_le()).collect())
    }
}

/// Converts little-endian data read from a file to native order in place.
pub(crate) fn fix_endian<T: Element>(data: &mut [T]) {
    if cfg!(target_endian = "big") {
        for v in data {
            *v = v.le_to_native();
        }
    }
}
