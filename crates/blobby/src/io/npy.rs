//! NumPy `.npy` arrays (<https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html>)
//! holding a 3D volume.
//!
//! Reader: format versions 1.0, 2.0 and 3.0; `descr` type codes `u1 i1 u2 i2 u4 i4 u8 i8
//! f4 f8` with the byte order `<` (little), `>` (big), `=` (native) or `|` (single-byte
//! types), e.g. `'<i2'`, `'>f8'`, `'|u1'`; `fortran_order` `True` or `False`; a `shape` of
//! exactly three integers. Other dtypes (bool, float16, complex, strings, records) are refused with
//! an error naming the `descr`.
//!
//! Axes follow NumPy's indexing and `skimage.measure.marching_cubes`: array axis `a` is
//! world axis `a`, so `array[i, j, k]` sits at world `(i, j, k)` (times the spacing), and the
//! same array saved in C order or in Fortran order gives the same volume in the world. The
//! bytes are used as they are, without transposing:
//!
//! * Fortran order (`fortran_order: True`): the first index varies fastest, so the storage
//!   is x fastest with the identity frame and dims `shape`.
//! * C order (`fortran_order: False`, NumPy's default): the last index varies fastest, so
//!   storage axis 0 is array axis 2: the volume has dims `shape` reversed and the frame
//!   [`C_ORDER_AXES`] (storage axis 0 steps along world z, storage axis 2 along world x).
//!
//! A `.npy` file has no geometry beyond that: unit spacing and origin 0 (set them with
//! [`Volume::with_axes`], [`Volume::with_origin`]; the command line's `--spacing` is in
//! array-axis order).
//!
//! Writer: version 1.0 (2.0 if the header needs it), little-endian, Fortran order by default
//! (C order transposes the values), `shape = (nx, ny, nz)`, header padded to a multiple of 64
//! bytes.
//!
//! ```
//! use blobby::io::npy::{read_npy, write_npy};
//! use blobby::volume::Volume;
//!
//! let dir = std::env::temp_dir().join(format!("blobby-npy-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("ramp.npy");
//! let vol = Volume::new([4, 3, 2], (0..24).map(|x| x as f32).collect::<Vec<_>>()).unwrap();
//! write_npy(&path, &vol).unwrap();
//! assert_eq!(read_npy(&path).unwrap(), vol);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::io::raw::{
    UNKNOWN_LENGTH_CAPACITY, has_more, read_full, read_values, rescale_message, shorten,
    voxel_count_u64, write_values,
};
use crate::volume::{Endian, ScalarType, Volume, VolumeData, VolumeError};

/// The magic string at the start of every `.npy` file.
pub const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// Largest header accepted, in bytes.
pub const MAX_HEADER_BYTES: usize = 1 << 20;

/// Errors from reading or writing `.npy` files. Every message names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum NpyError {
    /// An I/O error on the file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The file is not a `.npy` file, or its header is malformed.
    #[error("{}: invalid .npy header: {message}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A valid `.npy` feature this reader does not handle.
    #[error("{}: unsupported .npy array: {what}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        what: String,
    },
    /// The data is shorter than the header declares.
    #[error(
        "{}: .npy data is truncated: shape {shape} of {scalar_type} needs {needed} bytes, found {found}",
        path.display()
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The shape as written in the header.
        shape: String,
        /// The scalar type.
        scalar_type: ScalarType,
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        found: u64,
    },
    /// The file holds more bytes than the header declares.
    #[error(
        "{}: the file holds {found} data bytes but shape {shape} of {scalar_type} needs exactly {needed}",
        path.display()
    )]
    Trailing {
        /// The file.
        path: PathBuf,
        /// The shape as written in the header.
        shape: String,
        /// The scalar type.
        scalar_type: ScalarType,
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        found: u64,
    },
    /// The volume cannot be built (reading) or is inconsistent (writing).
    #[error("{}: {source}", path.display())]
    Volume {
        /// The file.
        path: PathBuf,
        /// The volume error.
        #[source]
        source: VolumeError,
    },
}

/// The parsed header of a `.npy` file.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct NpyHeader {
    /// Format version `(major, minor)`.
    pub version: (u8, u8),
    /// The `descr` string as written (e.g. `<i2`).
    pub descr: String,
    /// The scalar type of `descr`.
    pub scalar_type: ScalarType,
    /// Whether the values are big-endian.
    pub big_endian: bool,
    /// The `fortran_order` flag.
    pub fortran_order: bool,
    /// The `shape`, in file order.
    pub shape: [u64; 3],
    /// Bytes before the data (magic, version, length field and header text).
    pub data_offset: u64,
}

impl NpyHeader {
    /// Volume dimensions `[nx, ny, nz]`: the shape reversed for C order, as is for Fortran
    /// order.
    pub fn dims(&self) -> [u64; 3] {
        if self.fortran_order {
            self.shape
        } else {
            [self.shape[2], self.shape[1], self.shape[0]]
        }
    }

    fn shape_text(&self) -> String {
        format!("({}, {}, {})", self.shape[0], self.shape[1], self.shape[2])
    }
}

/// Reads a 3D `.npy` array as a volume (see the module docs for the axis order), keeping
/// the stored scalar type.
///
/// The data size is checked against the file length before any voxel memory is allocated;
/// a file with more or fewer data bytes than the header declares is an error.
pub fn read_npy(path: &Path) -> Result<Volume, NpyError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    let len = file.metadata().map_err(|e| io_err(path, e))?.len();
    let mut r = BufReader::new(file);
    let h = read_header_from(&mut r, path)?;
    let (dims, count, needed) = sizes(&h, path)?;
    let found = len.saturating_sub(h.data_offset);
    if found < needed {
        return Err(truncated(&h, path, needed, found));
    }
    if found > needed {
        return Err(NpyError::Trailing {
            path: path.to_path_buf(),
            shape: h.shape_text(),
            scalar_type: h.scalar_type,
            needed,
            found,
        });
    }
    read_body(r, path, &h, dims, count, count, false)
}

/// Reads a 3D `.npy` array from a stream (`name` is used in error messages). The stream
/// must end right after the data.
///
/// The stream length is unknown, so memory grows with the bytes actually read.
pub fn read_npy_from<R: Read>(mut reader: R, name: &Path) -> Result<Volume, NpyError> {
    let h = read_header_from(&mut reader, name)?;
    let (dims, count, _) = sizes(&h, name)?;
    let cap = count.min(UNKNOWN_LENGTH_CAPACITY / h.scalar_type.size());
    read_body(reader, name, &h, dims, count, cap, true)
}

/// Reads and parses the header of a `.npy` file without its data.
pub fn read_npy_header(path: &Path) -> Result<NpyHeader, NpyError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    read_header_from(&mut BufReader::new(file), path)
}

/// Options for [`write_npy_with`]: memory order and byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NpyWriteOptions {
    fortran_order: bool,
    endian: Endian,
}

impl Default for NpyWriteOptions {
    fn default() -> Self {
        NpyWriteOptions {
            fortran_order: true,
            endian: Endian::Little,
        }
    }
}

impl NpyWriteOptions {
    /// Fortran order, little-endian (the default).
    pub fn new() -> Self {
        Self::default()
    }

    /// Fortran order (the default: the volume's bytes as they are, x fastest) or C order (the
    /// values transposed, z fastest). Either way `shape = (nx, ny, nz)` and `array[i, j, k]`
    /// is voxel `(i, j, k)`, as NumPy and scikit-image index it.
    pub fn fortran_order(mut self, fortran: bool) -> Self {
        self.fortran_order = fortran;
        self
    }

    /// Sets the byte order of multi-byte values.
    pub fn endian(mut self, endian: Endian) -> Self {
        self.endian = endian;
        self
    }
}

/// Writes a volume as a little-endian, Fortran-order `.npy` file with `shape = (nx, ny, nz)`
/// (`array[i, j, k]` is voxel `(i, j, k)`; NumPy reads it as any other array).
///
/// The geometry is not stored. A volume with a rescale is refused.
pub fn write_npy(path: &Path, vol: &Volume) -> Result<(), NpyError> {
    write_npy_with(path, vol, &NpyWriteOptions::default())
}

/// Writes a volume as a `.npy` file in the memory and byte order of `opts`.
pub fn write_npy_with(path: &Path, vol: &Volume, opts: &NpyWriteOptions) -> Result<(), NpyError> {
    vol.validate().map_err(|source| NpyError::Volume {
        path: path.to_path_buf(),
        source,
    })?;
    if vol.is_rescaled() {
        return Err(NpyError::Unsupported {
            path: path.to_path_buf(),
            what: rescale_message(vol, ".npy files"),
        });
    }
    // Either way array[i, j, k] is voxel (i, j, k): C order stores the values transposed.
    let shape = vol.dims;
    let transposed;
    let data = if opts.fortran_order {
        &vol.data
    } else {
        transposed =
            crate::volume::with_data!(&vol.data, v => VolumeData::from(reversed(v, vol.dims)));
        &transposed
    };
    let big = opts.endian.is_big();
    let head = header_bytes(vol.scalar_type(), opts.fortran_order, shape, big);
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(file);
    w.write_all(&head)
        .and_then(|()| write_values(&mut w, data, big))
        .and_then(|()| w.flush())
        .map_err(|e| io_err(path, e))
}

/// The complete header (magic to the padded dict).
fn header_bytes(t: ScalarType, fortran: bool, shape: [usize; 3], big: bool) -> Vec<u8> {
    let mut descr = descr_of(t).to_string();
    if big && t.size() > 1 {
        descr.replace_range(..1, ">");
    }
    let dict = format!(
        "{{'descr': '{}', 'fortran_order': {}, 'shape': ({}, {}, {}), }}",
        descr,
        if fortran { "True" } else { "False" },
        shape[0],
        shape[1],
        shape[2]
    );
    // Version 1.0 has a 2-byte length field, 2.0 a 4-byte one; pad magic + version + length
    // + dict + '\n' to a multiple of 64.
    let (version, len_bytes) = if dict.len() + 1 + 10 <= u16::MAX as usize {
        (1u8, 2)
    } else {
        (2u8, 4)
    };
    let unpadded = 6 + 2 + len_bytes + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let text_len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(unpadded + pad);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[version, 0]);
    if version == 1 {
        out.extend_from_slice(&(text_len as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(text_len as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    out
}

/// The little-endian `descr` of a scalar type.
fn descr_of(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "|u1",
        ScalarType::I8 => "|i1",
        ScalarType::U16 => "<u2",
        ScalarType::I16 => "<i2",
        ScalarType::U32 => "<u4",
        ScalarType::I32 => "<i4",
        ScalarType::U64 => "<u8",
        ScalarType::I64 => "<i8",
        ScalarType::F32 => "<f4",
        ScalarType::F64 => "<f8",
    }
}

fn io_err(path: &Path, source: io::Error) -> NpyError {
    NpyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn header_err(path: &Path, message: impl Into<String>) -> NpyError {
    NpyError::Header {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn truncated(h: &NpyHeader, path: &Path, needed: u64, found: u64) -> NpyError {
    NpyError::Truncated {
        path: path.to_path_buf(),
        shape: h.shape_text(),
        scalar_type: h.scalar_type,
        needed,
        found,
    }
}

/// Dimensions, voxel count and data bytes, checked (at most 2^40 voxels, no zero).
fn sizes(h: &NpyHeader, path: &Path) -> Result<([usize; 3], usize, u64), NpyError> {
    let d = h.dims();
    if d.contains(&0) {
        return Err(NpyError::Unsupported {
            path: path.to_path_buf(),
            what: format!(
                "shape {} has a zero dimension (an empty array)",
                h.shape_text()
            ),
        });
    }
    let count = voxel_count_u64(d)
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| {
            header_err(
                path,
                format!(
                    "shape {} gives more than 2^40 voxels (or more than fit in memory)",
                    h.shape_text()
                ),
            )
        })?;
    // Each dimension is at most the count, so they fit in usize.
    let dims = d.map(|x| x as usize);
    Ok((dims, count, count as u64 * h.scalar_type.size() as u64))
}

fn read_body<R: Read>(
    mut r: R,
    path: &Path,
    h: &NpyHeader,
    dims: [usize; 3],
    count: usize,
    cap: usize,
    check_end: bool,
) -> Result<Volume, NpyError> {
    let needed = count as u64 * h.scalar_type.size() as u64;
    let data = read_values(&mut r, h.scalar_type, count, h.big_endian, cap).map_err(|f| {
        if f.error.kind() == io::ErrorKind::UnexpectedEof {
            truncated(h, path, needed, f.bytes)
        } else {
            io_err(path, f.error)
        }
    })?;
    if check_end && has_more(&mut r).map_err(|e| io_err(path, e))? {
        return Err(NpyError::Header {
            path: path.to_path_buf(),
            message: format!(
                "the stream holds more than the {needed} data bytes of shape {} of {}",
                h.shape_text(),
                h.scalar_type
            ),
        });
    }
    let vol = Volume::new(dims, data).map_err(|source| NpyError::Volume {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(if h.fortran_order {
        vol
    } else {
        vol.with_axes(C_ORDER_AXES)
    })
}

/// Reads a 2-dimensional `.npy` array (a table: rows of `columns` numbers, any numeric
/// dtype, either order) as `f64` values row by row; returns the values and the number of
/// columns. The size is checked against the file and the memory budget first.
pub fn read_npy_table(path: &Path) -> Result<(Vec<f64>, usize), NpyError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    let len = file.metadata().map_err(|e| io_err(path, e))?.len();
    let mut r = io::BufReader::new(file);
    let h = read_header_dims(&mut r, path, 2)?;
    let (rows, cols) = (h.shape[0], h.shape[1]);
    let count = rows
        .checked_mul(cols)
        .filter(|&c| c <= crate::io::raw::MAX_VOXELS);
    let needed = count.map(|c| c.saturating_mul(h.scalar_type.size() as u64));
    let Some((count, needed)) = count.zip(needed) else {
        return Err(header_err(
            path,
            format!("shape ({rows}, {cols}) is too large"),
        ));
    };
    if len.saturating_sub(h.data_offset) != needed {
        return Err(truncated(
            &h,
            path,
            needed,
            len.saturating_sub(h.data_offset),
        ));
    }
    crate::limits::check_io(count.saturating_mul(8), || {
        format!("a table of {rows} x {cols} numbers")
    })
    .map_err(|e| io_err(path, e))?;
    let count = count as usize;
    let data = read_values(&mut r, h.scalar_type, count, h.big_endian, count)
        .map_err(|f| io_err(path, f.error))?;
    let (rows, cols) = (rows as usize, cols as usize);
    let mut out = Vec::with_capacity(count);
    for row in 0..rows {
        for col in 0..cols {
            // C order: a row is contiguous; Fortran order: a column is.
            let i = if h.fortran_order {
                col * rows + row
            } else {
                row * cols + col
            };
            out.push(data.get_f64(i).unwrap_or(f64::NAN));
        }
    }
    Ok((out, cols))
}

/// The frame of a C-order array read as it is stored: storage axis 0 (fastest) is array axis
/// 2, so it steps along world z; storage axis 2 is array axis 0, world x.
pub const C_ORDER_AXES: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];

/// The values of `v` (x fastest, dims `d`) with the axis order reversed (z fastest).
fn reversed<T: Copy>(v: &[T], d: [usize; 3]) -> Vec<T> {
    let mut out = Vec::with_capacity(v.len());
    for i in 0..d[0] {
        for j in 0..d[1] {
            for k in 0..d[2] {
                out.push(v[i + d[0] * (j + d[1] * k)]);
            }
        }
    }
    out
}

fn read_header_from<R: Read>(r: &mut R, path: &Path) -> Result<NpyHeader, NpyError> {
    read_header_dims(r, path, 3)
}

/// Reads a header whose shape has `ndim` dimensions (3: a volume, 2: a table, its shape
/// kept as `[rows, columns, 1]`).
fn read_header_dims<R: Read>(r: &mut R, path: &Path, ndim: usize) -> Result<NpyHeader, NpyError> {
    let mut pre = [0u8; 12];
    let got = read_full(r, &mut pre[..8]).map_err(|e| io_err(path, e))?;
    if got == 0 {
        return Err(header_err(
            path,
            "the file is empty (expected a .npy header)",
        ));
    }
    if got < 6 || &pre[..6] != MAGIC {
        return Err(header_err(
            path,
            "not a .npy file: it does not start with the magic '\\x93NUMPY'",
        ));
    }
    if got < 8 {
        return Err(header_err(path, "the file ends inside the header"));
    }
    let version = (pre[6], pre[7]);
    let len_bytes = match version {
        (1, 0) => 2,
        (2, 0) | (3, 0) => 4,
        (a, b) => {
            return Err(NpyError::Unsupported {
                path: path.to_path_buf(),
                what: format!("format version {a}.{b} (supported: 1.0, 2.0, 3.0)"),
            });
        }
    };
    if read_full(r, &mut pre[8..8 + len_bytes]).map_err(|e| io_err(path, e))? < len_bytes {
        return Err(header_err(path, "the file ends inside the header"));
    }
    let text_len = if len_bytes == 2 {
        u16::from_le_bytes([pre[8], pre[9]]) as usize
    } else {
        let mut b = [0u8; 4];
        b.copy_from_slice(&pre[8..12]);
        u32::from_le_bytes(b) as usize
    };
    if text_len > MAX_HEADER_BYTES {
        return Err(header_err(
            path,
            format!("the header length {text_len} is more than the limit of {MAX_HEADER_BYTES}"),
        ));
    }
    let mut text = vec![0u8; text_len];
    if read_full(r, &mut text).map_err(|e| io_err(path, e))? < text_len {
        return Err(header_err(
            path,
            format!("the file ends inside the {text_len}-byte header"),
        ));
    }
    // Versions 1 and 2 are latin-1 (in practice ASCII); 3 is UTF-8.
    let text: String = if version.0 == 3 {
        String::from_utf8(text).map_err(|_| header_err(path, "the header is not valid UTF-8"))?
    } else {
        text.iter().map(|&b| b as char).collect()
    };
    let dict = parse_dict(&text).map_err(|m| header_err(path, m))?;
    let get = |key: &str| {
        dict.iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
            .ok_or_else(|| header_err(path, format!("the header has no '{key}' key")))
    };
    let descr = match get("descr")? {
        PyValue::Str(s) => s.clone(),
        other => {
            return Err(NpyError::Unsupported {
                path: path.to_path_buf(),
                what: format!(
                    "descr {} is not a simple dtype string (structured arrays are not supported)",
                    other.describe()
                ),
            });
        }
    };
    let (scalar_type, big_endian) = parse_descr(&descr).ok_or_else(|| NpyError::Unsupported {
        path: path.to_path_buf(),
        what: format!(
            "dtype '{}' (supported: u1 i1 u2 i2 u4 i4 u8 i8 f4 f8, either byte order)",
            shorten(&descr)
        ),
    })?;
    let fortran_order = match get("fortran_order")? {
        PyValue::Bool(b) => *b,
        other => {
            return Err(header_err(
                path,
                format!("fortran_order is {}, not True or False", other.describe()),
            ));
        }
    };
    let shape = match get("shape")? {
        PyValue::Tuple(v) if v.len() == 3 && ndim == 3 => [v[0], v[1], v[2]],
        PyValue::Tuple(v) if v.len() == 2 && ndim == 2 => [v[0], v[1], 1],
        PyValue::Tuple(v) => {
            return Err(NpyError::Unsupported {
                path: path.to_path_buf(),
                what: format!(
                    "the array has {} dimensions (shape {}); {}",
                    v.len(),
                    PyValue::Tuple(v.clone()).describe(),
                    if ndim == 2 {
                        "a table of elements has 2 (rows, columns)"
                    } else {
                        "only 3-dimensional arrays are volumes"
                    }
                ),
            });
        }
        other => {
            return Err(header_err(
                path,
                format!("shape is {}, not a tuple of integers", other.describe()),
            ));
        }
    };
    Ok(NpyHeader {
        version,
        descr,
        scalar_type,
        big_endian,
        fortran_order,
        shape,
        data_offset: (8 + len_bytes + text_len) as u64,
    })
}

/// Scalar type and big-endianness of a dtype string.
fn parse_descr(d: &str) -> Option<(ScalarType, bool)> {
    let (order, code) = match d.as_bytes().first()? {
        b'<' | b'>' | b'|' | b'=' => (d.as_bytes()[0], &d[1..]),
        _ => (b'=', d),
    };
    let t = match code {
        "u1" | "B" => ScalarType::U8,
        "i1" | "b" => ScalarType::I8,
        "u2" => ScalarType::U16,
        "i2" => ScalarType::I16,
        "u4" => ScalarType::U32,
        "i4" => ScalarType::I32,
        "u8" => ScalarType::U64,
        "i8" => ScalarType::I64,
        "f4" => ScalarType::F32,
        "f8" => ScalarType::F64,
        _ => return None,
    };
    let big = match order {
        b'>' => true,
        b'<' => false,
        b'|' if t.size() == 1 => false,
        b'|' => return None,
        _ => cfg!(target_endian = "big"),
    };
    Some((t, big))
}

/// A value in the header dict (only what `.npy` headers use).
#[derive(Debug, Clone, PartialEq)]
enum PyValue {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
    /// Anything else (a list for a structured dtype, a number): kept as text.
    Other(String),
}

impl PyValue {
    fn describe(&self) -> String {
        match self {
            PyValue::Str(s) => format!("'{}'", shorten(s)),
            PyValue::Bool(b) => if *b { "True" } else { "False" }.to_string(),
            PyValue::Tuple(v) => {
                let items: Vec<String> = v.iter().map(u64::to_string).collect();
                if items.len() == 1 {
                    format!("({},)", items[0])
                } else {
                    format!("({})", items.join(", "))
                }
            }
            PyValue::Other(s) => shorten(s),
        }
    }
}

/// Parses a Python dict literal of the form `{'key': value, ...}` as written by NumPy.
fn parse_dict(text: &str) -> Result<Vec<(String, PyValue)>, String> {
    let mut p = Parser {
        s: text.as_bytes(),
        pos: 0,
    };
    p.ws();
    p.expect(b'{')?;
    let mut out: Vec<(String, PyValue)> = Vec::new();
    loop {
        p.ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.ws();
        p.expect(b':')?;
        p.ws();
        let value = p.value()?;
        if out.iter().any(|(k, _)| *k == key) {
            return Err(format!("key '{}' appears twice", shorten(&key)));
        }
        out.push((key, value));
        p.ws();
        if p.eat(b',') {
            continue;
        }
        p.ws();
        p.expect(b'}')?;
        break;
    }
    p.ws();
    if p.pos != p.s.len() {
        return Err(format!(
            "unexpected text after the header dict at byte {}",
            p.pos
        ));
    }
    Ok(out)
}

struct Parser<'a> {
    s: &'a [u8],
    pos: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.pos < self.s.len() && self.s[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        if self.s.get(self.pos) == Some(&c) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: u8) -> Result<(), String> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(format!(
                "expected '{}' at byte {} of the header dict, found {}",
                c as char,
                self.pos,
                self.found()
            ))
        }
    }

    fn found(&self) -> String {
        match self.s.get(self.pos) {
            None => "the end".to_string(),
            Some(&c) if c.is_ascii_graphic() => format!("'{}'", c as char),
            Some(&c) => format!("byte 0x{c:02x}"),
        }
    }

    fn string(&mut self) -> Result<String, String> {
        let q = match self.s.get(self.pos) {
            Some(&q @ (b'\'' | b'"')) => q,
            _ => {
                return Err(format!(
                    "expected a quoted string at byte {} of the header dict, found {}",
                    self.pos,
                    self.found()
                ));
            }
        };
        self.pos += 1;
        let start = self.pos;
        while self.pos < self.s.len() && self.s[self.pos] != q {
            if self.s[self.pos] == b'\\' {
                self.pos += 1;
            }
            self.pos += 1;
        }
        if self.pos >= self.s.len() {
            return Err("unterminated string in the header dict".to_string());
        }
        let v = String::from_utf8_lossy(&self.s[start..self.pos]).into_owned();
        self.pos += 1;
        Ok(v)
    }

    fn value(&mut self) -> Result<PyValue, String> {
        match self.s.get(self.pos) {
            Some(b'\'' | b'"') => Ok(PyValue::Str(self.string()?)),
            Some(b'(') => {
                self.pos += 1;
                let mut items = Vec::new();
                loop {
                    self.ws();
                    if self.eat(b')') {
                        break;
                    }
                    let start = self.pos;
                    while self.pos < self.s.len() && self.s[self.pos].is_ascii_alphanumeric() {
                        self.pos += 1;
                    }
                    let tok = std::str::from_utf8(&self.s[start..self.pos]).unwrap_or("");
                    // Python 2 wrote longs as `12L`.
                    let tok = tok.strip_suffix('L').unwrap_or(tok);
                    let n: u64 = tok.parse().map_err(|_| {
                        format!(
                            "shape entry at byte {start} is not a non-negative integer (found {})",
                            if tok.is_empty() {
                                self.found()
                            } else {
                                format!("'{}'", shorten(tok))
                            }
                        )
                    })?;
                    items.push(n);
                    self.ws();
                    if self.eat(b',') {
                        continue;
                    }
                    self.ws();
                    self.expect(b')')?;
                    break;
                }
                Ok(PyValue::Tuple(items))
            }
            _ => {
                // A bare word (True, False, a number) or a nested structure.
                let start = self.pos;
                let mut depth = 0i32;
                while self.pos < self.s.len() {
                    let c = self.s[self.pos];
                    match c {
                        b'[' | b'(' | b'{' => depth += 1,
                        b']' | b')' | b'}' if depth > 0 => depth -= 1,
                        b',' | b'}' if depth == 0 => break,
                        _ => {}
                    }
                    self.pos += 1;
                }
                let tok = String::from_utf8_lossy(&self.s[start..self.pos])
                    .trim()
                    .to_string();
                Ok(match tok.as_str() {
                    "True" => PyValue::Bool(true),
                    "False" => PyValue::Bool(false),
                    "" => return Err(format!("missing value at byte {start} of the header dict")),
                    _ => PyValue::Other(tok),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dict_parser() {
        let d = parse_dict("{'descr': '<i2', 'fortran_order': False, 'shape': (3, 4, 5), }  \n")
            .unwrap();
        assert_eq!(d[0], ("descr".into(), PyValue::Str("<i2".into())));
        assert_eq!(d[1], ("fortran_order".into(), PyValue::Bool(false)));
        assert_eq!(d[2], ("shape".into(), PyValue::Tuple(vec![3, 4, 5])));
        let d = parse_dict("{\"shape\": (7L,), \"descr\": [('a', '<f4')]}").unwrap();
        assert_eq!(d[0].1, PyValue::Tuple(vec![7]));
        assert_eq!(d[0].1.describe(), "(7,)");
        assert!(matches!(d[1].1, PyValue::Other(_)));
        assert!(parse_dict("{'shape': (3, -4)}").is_err());
        assert!(parse_dict("{'a': 1, 'a': 2}").is_err());
        assert!(parse_dict("{'a': 'x").is_err());
        assert!(parse_dict("['a']").is_err());
        assert!(parse_dict("{'a': }").is_err());
    }

    #[test]
    fn descr_codes() {
        assert_eq!(parse_descr("<i2"), Some((ScalarType::I16, false)));
        assert_eq!(parse_descr(">f8"), Some((ScalarType::F64, true)));
        assert_eq!(parse_descr("|u1"), Some((ScalarType::U8, false)));
        assert_eq!(parse_descr(">u1"), Some((ScalarType::U8, true)));
        assert_eq!(parse_descr("|i4"), None);
        assert_eq!(parse_descr("<f2"), None);
        assert_eq!(parse_descr("<c8"), None);
        assert_eq!(parse_descr(""), None);
        for t in ScalarType::ALL {
            assert_eq!(parse_descr(descr_of(t)), Some((t, false)));
        }
    }

    #[test]
    fn written_header_is_aligned_and_parses() {
        let h = header_bytes(ScalarType::U16, true, [40, 36, 32], false);
        assert_eq!(h.len() % 64, 0);
        assert_eq!(*h.last().unwrap(), b'\n');
        let back = read_header_from(&mut &h[..], Path::new("h.npy")).unwrap();
        assert_eq!(back.shape, [40, 36, 32]);
        assert!(back.fortran_order);
        assert_eq!(back.dims(), [40, 36, 32]);
        assert_eq!(back.data_offset, h.len() as u64);
        let c = header_bytes(ScalarType::U16, false, [32, 36, 40], true);
        let back = read_header_from(&mut &c[..], Path::new("h.npy")).unwrap();
        assert_eq!(back.dims(), [40, 36, 32]);
        assert_eq!(back.descr, ">u2");
        assert!(back.big_endian);
    }

    #[test]
    fn stream_reader() {
        let mut bytes = header_bytes(ScalarType::I8, false, [1, 2, 3], false);
        bytes.extend_from_slice(&[1, 2, 3, 0xFF, 5, 6]);
        let v = read_npy_from(&bytes[..], Path::new("s.npy")).unwrap();
        assert_eq!(v.dims, [3, 2, 1]);
        assert_eq!(v.get(0, 1, 0), -1.0);
        bytes.push(0);
        let e = read_npy_from(&bytes[..], Path::new("s.npy")).unwrap_err();
        assert!(e.to_string().contains("more than the 6 data bytes"), "{e}");
        let e = read_npy_from(&bytes[..bytes.len() - 3], Path::new("s.npy")).unwrap_err();
        assert!(matches!(e, NpyError::Truncated { found: 4, .. }), "{e}");
    }
}
