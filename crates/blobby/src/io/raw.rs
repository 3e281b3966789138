//! Headerless raw volumes: the layout comes from [`RawOptions`], not from the file.
//!
//! The file holds `header_bytes` bytes to skip, then `nx * ny * nz` values of the given type
//! and byte order, x fastest (`i + nx * (j + ny * k)`). The reader is strict: a file shorter
//! than `header_bytes` + data is a truncated error, and a longer one is an error too unless
//! [`RawOptions::allow_trailing`] is set (a size mismatch usually means wrong dimensions or a
//! wrong type).
//!
//! ```
//! use blobby::io::raw::{RawOptions, read_raw, write_raw};
//! use blobby::volume::{Endian, ScalarType, Volume};
//!
//! let dir = std::env::temp_dir().join(format!("blobby-raw-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("ramp.raw");
//! let vol = Volume::new([4, 3, 2], (0..24i16).collect::<Vec<_>>()).unwrap();
//! write_raw(&path, &vol, Endian::Big).unwrap();
//! let opts = RawOptions::new([4, 3, 2])
//!     .dtype(ScalarType::I16)
//!     .endian(Endian::Big)
//!     .spacing([0.5, 0.5, 2.0]);
//! let back = read_raw(&path, &opts).unwrap();
//! assert_eq!(back.data, vol.data);
//! assert_eq!(back.spacing(), [0.5, 0.5, 2.0]);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::volume::{Endian, ScalarType, Volume, VolumeData, VolumeError, fmt_dims, with_data};

/// Largest voxel count any volume reader accepts (2^40).
pub const MAX_VOXELS: u64 = 1 << 40;

/// Errors from reading or writing raw volumes. Every message names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RawError {
    /// An I/O error on the file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The options describe no valid volume (zero or huge dimensions, a bad type name).
    #[error("{}: bad raw volume options: {message}", path.display())]
    Options {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The file is shorter than the header plus the data.
    #[error(
        "raw data in {} is truncated: needs {needed} bytes ({header_bytes} header + {} {scalar_type}), found {found}",
        path.display(), fmt_dims(*dims)
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes needed (header + data).
        needed: u64,
        /// Bytes present.
        found: u64,
        /// Header bytes skipped.
        header_bytes: u64,
        /// The dimensions.
        dims: [usize; 3],
        /// The scalar type.
        scalar_type: ScalarType,
    },
    /// The file is longer than the header plus the data (and trailing bytes are not allowed).
    #[error(
        "{}: the file holds {found} bytes but {header_bytes} header + {} {scalar_type} need exactly {needed} \
         (wrong dimensions, type or header size?)",
        path.display(), fmt_dims(*dims)
    )]
    Trailing {
        /// The file.
        path: PathBuf,
        /// Bytes needed (header + data).
        needed: u64,
        /// Bytes present.
        found: u64,
        /// Header bytes skipped.
        header_bytes: u64,
        /// The dimensions.
        dims: [usize; 3],
        /// The scalar type.
        scalar_type: ScalarType,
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

/// Layout of a raw volume file: dimensions (required), scalar type, byte order, geometry
/// and the bytes to skip before the data.
#[derive(Debug, Clone, PartialEq)]
pub struct RawOptions {
    dims: [usize; 3],
    dtype: ScalarType,
    endian: Endian,
    axes: [[f64; 3]; 3],
    origin: [f64; 3],
    header_bytes: u64,
    allow_trailing: bool,
}

impl RawOptions {
    /// Options for a volume of `dims` voxels: `u8`, little-endian, unit spacing, origin 0,
    /// no header, no trailing bytes allowed.
    pub fn new(dims: [usize; 3]) -> Self {
        RawOptions {
            dims,
            dtype: ScalarType::U8,
            endian: Endian::Little,
            axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            origin: [0.0; 3],
            header_bytes: 0,
            allow_trailing: false,
        }
    }

    /// Sets the scalar type of the stored values.
    pub fn dtype(mut self, dtype: ScalarType) -> Self {
        self.dtype = dtype;
        self
    }

    /// Sets the scalar type from a name such as `u8`, `i16`, `f32`, `uint16`, `float64`
    /// (see [`ScalarType::from_str`](std::str::FromStr)).
    pub fn dtype_name(self, name: &str) -> Result<Self, crate::volume::ParseScalarTypeError> {
        Ok(self.dtype(name.parse()?))
    }

    /// Sets the byte order of multi-byte values (default little-endian).
    pub fn endian(mut self, endian: Endian) -> Self {
        self.endian = endian;
        self
    }

    /// Sets axis-aligned voxel spacing (replacing any axes set before).
    pub fn spacing(mut self, spacing: [f64; 3]) -> Self {
        self.axes = [
            [spacing[0], 0.0, 0.0],
            [0.0, spacing[1], 0.0],
            [0.0, 0.0, spacing[2]],
        ];
        self
    }

    /// Sets general axes: `axes[a]` is the world step of index axis `a` (see
    /// [`Volume::axes`]).
    pub fn axes(mut self, axes: [[f64; 3]; 3]) -> Self {
        self.axes = axes;
        self
    }

    /// Sets the world position of voxel `(0, 0, 0)`.
    pub fn origin(mut self, origin: [f64; 3]) -> Self {
        self.origin = origin;
        self
    }

    /// Sets the number of bytes to skip at the start of the file.
    pub fn header_bytes(mut self, bytes: u64) -> Self {
        self.header_bytes = bytes;
        self
    }

    /// Whether bytes after the data are ignored (default `false`: they are an error).
    pub fn allow_trailing(mut self, allow: bool) -> Self {
        self.allow_trailing = allow;
        self
    }

    /// The dimensions.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The scalar type.
    pub fn scalar_type(&self) -> ScalarType {
        self.dtype
    }

    /// Bytes of voxel data described (`None` if it overflows or exceeds [`MAX_VOXELS`]).
    pub fn data_bytes(&self) -> Option<u64> {
        voxel_count_u64(self.dims.map(|d| d as u64)).map(|n| n * self.dtype.size() as u64)
    }

    fn check(&self, path: &Path) -> Result<usize, RawError> {
        let bad = |message: String| RawError::Options {
            path: path.to_path_buf(),
            message,
        };
        if self.dims.contains(&0) {
            return Err(bad(format!(
                "dimensions {} contain a zero",
                fmt_dims(self.dims)
            )));
        }
        let count = voxel_count_u64(self.dims.map(|d| d as u64)).ok_or_else(|| {
            bad(format!(
                "dimensions {} give more than 2^40 voxels",
                fmt_dims(self.dims)
            ))
        })?;
        usize::try_from(count).map_err(|_| {
            bad(format!(
                "{} voxels do not fit in memory on this platform",
                fmt_dims(self.dims)
            ))
        })
    }
}

/// Reads a raw volume file laid out as `opts` describes.
///
/// Sizes are checked against the file length before any voxel memory is allocated.
pub fn read_raw(path: &Path, opts: &RawOptions) -> Result<Volume, RawError> {
    let count = opts.check(path)?;
    let file = crate::limits::open_regular(path).map_err(|e| raw_io(path, e))?;
    let len = file.metadata().map_err(|e| raw_io(path, e))?.len();
    let data_bytes = count as u64 * opts.dtype.size() as u64;
    let needed = opts.header_bytes.saturating_add(data_bytes);
    if len < needed {
        return Err(raw_truncated(path, opts, needed, len));
    }
    if len > needed && !opts.allow_trailing {
        return Err(RawError::Trailing {
            path: path.to_path_buf(),
            needed,
            found: len,
            header_bytes: opts.header_bytes,
            dims: opts.dims,
            scalar_type: opts.dtype,
        });
    }
    read_raw_inner(BufReader::new(file), path, opts, count, count)
}

/// Reads a raw volume from a stream (`name` is used in error messages). Only the header
/// and data bytes are read; what follows is left unread.
///
/// The stream length is unknown, so memory grows with the bytes actually read rather than
/// being allocated up front from the options.
pub fn read_raw_from<R: Read>(
    reader: R,
    name: &Path,
    opts: &RawOptions,
) -> Result<Volume, RawError> {
    let count = opts.check(name)?;
    let cap = count.min(UNKNOWN_LENGTH_CAPACITY / opts.dtype.size());
    read_raw_inner(reader, name, opts, count, cap)
}

fn read_raw_inner<R: Read>(
    mut r: R,
    path: &Path,
    opts: &RawOptions,
    count: usize,
    cap: usize,
) -> Result<Volume, RawError> {
    let data_bytes = count as u64 * opts.dtype.size() as u64;
    let needed = opts.header_bytes.saturating_add(data_bytes);
    let skipped = skip_bytes(&mut r, opts.header_bytes).map_err(|e| raw_io(path, e))?;
    if skipped < opts.header_bytes {
        return Err(raw_truncated(path, opts, needed, skipped));
    }
    let data = read_values(&mut r, opts.dtype, count, opts.endian.is_big(), cap).map_err(|f| {
        if f.error.kind() == io::ErrorKind::UnexpectedEof {
            raw_truncated(path, opts, needed, opts.header_bytes + f.bytes)
        } else {
            raw_io(path, f.error)
        }
    })?;
    let vol = Volume::new(opts.dims, data).map_err(|source| RawError::Volume {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(vol.with_axes(opts.axes).with_origin(opts.origin))
}

/// Writes the voxel values (no header) in the given byte order.
///
/// The geometry is not stored: read it back with [`RawOptions::axes`] and
/// [`RawOptions::origin`]. A volume with a rescale ([`Volume::rescale`] other than `[1, 0]`)
/// is refused, as the file could not record it.
pub fn write_raw(path: &Path, vol: &Volume, endian: Endian) -> Result<(), RawError> {
    vol.validate().map_err(|source| RawError::Volume {
        path: path.to_path_buf(),
        source,
    })?;
    if vol.is_rescaled() {
        return Err(RawError::Options {
            path: path.to_path_buf(),
            message: rescale_message(vol, "raw files"),
        });
    }
    let file = File::create(path).map_err(|e| raw_io(path, e))?;
    let mut w = BufWriter::new(file);
    write_values(&mut w, &vol.data, endian.is_big())
        .and_then(|()| w.flush())
        .map_err(|e| raw_io(path, e))
}

fn raw_io(path: &Path, source: io::Error) -> RawError {
    RawError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn raw_truncated(path: &Path, opts: &RawOptions, needed: u64, found: u64) -> RawError {
    RawError::Truncated {
        path: path.to_path_buf(),
        needed,
        found,
        header_bytes: opts.header_bytes,
        dims: opts.dims,
        scalar_type: opts.dtype,
    }
}

// ---------------------------------------------------------------------------------------
// Shared helpers for the volume readers and writers
// ---------------------------------------------------------------------------------------

/// Initial capacity (bytes) of a voxel buffer whose source length is unknown (a stream, a
/// bzip2 file): the buffer then grows with the data actually decoded.
pub(crate) const UNKNOWN_LENGTH_CAPACITY: usize = 64 << 20;

/// Chunk size for reads and writes (a multiple of every scalar size).
const CHUNK: usize = 1 << 16;

/// The largest expansion of deflate (zlib, gzip) is about 1032:1.
pub(crate) const DEFLATE_MAX_RATIO: u64 = 1032;

/// Slack added to compressed-size bounds (headers, small files).
pub(crate) const COMPRESSED_SLACK: u64 = 1 << 20;

/// Whether `declared` decompressed bytes are possible from `compressed` deflate bytes.
pub(crate) fn deflate_can_hold(declared: u64, compressed: u64) -> bool {
    declared
        <= compressed
            .saturating_mul(DEFLATE_MAX_RATIO)
            .saturating_add(COMPRESSED_SLACK)
}

/// Product of dimensions if it is at most [`MAX_VOXELS`].
pub(crate) fn voxel_count_u64(dims: [u64; 3]) -> Option<u64> {
    dims.iter()
        .try_fold(1u64, |acc, &d| acc.checked_mul(d))
        .filter(|&n| n <= MAX_VOXELS)
}

/// The message for writers of formats that cannot store a rescale.
pub(crate) fn rescale_message(vol: &Volume, format: &str) -> String {
    format!(
        "{format} cannot store the rescale (slope {}, intercept {}): apply it to the data or \
         reset it with with_rescale(1.0, 0.0) first",
        vol.rescale[0], vol.rescale[1]
    )
}

/// A failed typed read: the error and the number of bytes read before it.
#[derive(Debug)]
pub(crate) struct ReadFail {
    pub(crate) error: io::Error,
    pub(crate) bytes: u64,
}

/// Per-type byte and text conversions.
pub(crate) trait Sample: Copy {
    const SIZE: usize;
    fn from_bytes(b: &[u8], big: bool) -> Self;
    fn put(self, out: &mut Vec<u8>, big: bool);
    fn parse_text(s: &str) -> Option<Self>;
    fn wrap(v: Vec<Self>) -> VolumeData;
}

macro_rules! impl_sample {
    ($($t:ty => $variant:ident),* $(,)?) => {
        $(
            impl Sample for $t {
                const SIZE: usize = std::mem::size_of::<$t>();
                #[inline]
                fn from_bytes(b: &[u8], big: bool) -> Self {
                    let mut a = [0u8; std::mem::size_of::<$t>()];
                    a.copy_from_slice(&b[..Self::SIZE]);
                    if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }
                }
                #[inline]
                fn put(self, out: &mut Vec<u8>, big: bool) {
                    if big {
                        out.extend_from_slice(&self.to_be_bytes());
                    } else {
                        out.extend_from_slice(&self.to_le_bytes());
                    }
                }
                fn parse_text(s: &str) -> Option<Self> {
                    s.parse::<$t>().ok()
                }
                fn wrap(v: Vec<Self>) -> VolumeData {
                    VolumeData::$variant(v)
                }
            }
        )*
    };
}

impl_sample!(
    u8 => U8, i8 => I8, u16 => U16, i16 => I16, u32 => U32,
    i32 => I32, u64 => U64, i64 => I64, f32 => F32, f64 => F64,
);

/// Runs `$body` with the type alias `$T` set to the Rust type of a [`ScalarType`].
macro_rules! with_scalar {
    ($ty:expr, $T:ident => $body:expr) => {
        $crate::io::raw::with_scalar!(@arms $ty, $T, $body;
            U8 u8, I8 i8, U16 u16, I16 i16, U32 u32, I32 i32, U64 u64, I64 i64, F32 f32, F64 f64)
    };
    (@arms $ty:expr, $T:ident, $body:expr; $($variant:ident $t:ty),*) => {
        match $ty {
            $(
                $crate::volume::ScalarType::$variant => {
                    type $T = $t;
                    $body
                }
            )*
        }
    };
}

pub(crate) use with_scalar;

/// Reads exactly `count` values of type `ty` from `r`, chunk by chunk, into a buffer with
/// an initial capacity of `cap` values (it grows as data arrives, so a lying size cannot
/// force a huge allocation unless `cap` was checked).
pub(crate) fn read_values<R: Read>(
    r: &mut R,
    ty: ScalarType,
    count: usize,
    big: bool,
    cap: usize,
) -> Result<VolumeData, ReadFail> {
    with_scalar!(ty, T => read_vec::<T, R>(r, count, big, cap).map(T::wrap))
}

/// Reads exactly `count` values of type `T` (see [`read_values`]).
pub(crate) fn read_vec<T: Sample, R: Read>(
    r: &mut R,
    count: usize,
    big: bool,
    cap: usize,
) -> Result<Vec<T>, ReadFail> {
    let bytes = (count as u64).saturating_mul(T::SIZE as u64);
    crate::limits::check_io(bytes, || {
        format!(
            "{count} values of {} byte{}",
            T::SIZE,
            if T::SIZE == 1 { "" } else { "s" }
        )
    })
    .map_err(|error| ReadFail { error, bytes: 0 })?;
    let mut out: Vec<T> = Vec::with_capacity(cap.min(count));
    crate::mem::advise_huge_pages(out.spare_capacity_mut());
    let mut buf = vec![0u8; CHUNK.min(count.saturating_mul(T::SIZE))];
    let mut remaining = count;
    while remaining > 0 {
        let n = remaining.min(CHUNK / T::SIZE);
        let bytes = &mut buf[..n * T::SIZE];
        let mut got = 0;
        while got < bytes.len() {
            match r.read(&mut bytes[got..]) {
                Ok(0) => {
                    return Err(ReadFail {
                        error: io::Error::from(io::ErrorKind::UnexpectedEof),
                        bytes: (out.len() * T::SIZE + got) as u64,
                    });
                }
                Ok(k) => got += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(ReadFail {
                        error: e,
                        bytes: (out.len() * T::SIZE + got) as u64,
                    });
                }
            }
        }
        out.extend(bytes.chunks_exact(T::SIZE).map(|c| T::from_bytes(c, big)));
        remaining -= n;
    }
    Ok(out)
}

/// A failed text decode.
#[derive(Debug)]
pub(crate) enum TextFail {
    /// Value `index` (0-based) is not a valid number of the type.
    Bad { index: usize, token: String },
    /// Only `found` values were present.
    Short { found: usize },
}

/// Parses `count` whitespace-separated values from text; returns them and the byte offset
/// just after the last one (anything after is the caller's business).
pub(crate) fn parse_text_values(
    ty: ScalarType,
    text: &[u8],
    count: usize,
) -> Result<(VolumeData, usize), TextFail> {
    fn go<T: Sample>(text: &[u8], count: usize) -> Result<(Vec<T>, usize), TextFail> {
        // Every value takes at least two bytes (digit and separator) but the last.
        let mut out: Vec<T> = Vec::with_capacity(count.min(text.len() / 2 + 1));
        let mut pos = 0;
        while out.len() < count {
            while pos < text.len() && text[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos == text.len() {
                return Err(TextFail::Short { found: out.len() });
            }
            let start = pos;
            while pos < text.len() && !text[pos].is_ascii_whitespace() {
                pos += 1;
            }
            let tok = &text[start..pos];
            let v = std::str::from_utf8(tok)
                .ok()
                .and_then(T::parse_text)
                .ok_or_else(|| TextFail::Bad {
                    index: out.len(),
                    token: shorten(&String::from_utf8_lossy(tok)),
                })?;
            out.push(v);
        }
        Ok((out, pos))
    }
    with_scalar!(ty, T => go::<T>(text, count).map(|(v, p)| (T::wrap(v), p)))
}

/// Writes the values in the given byte order.
pub(crate) fn write_values<W: Write + ?Sized>(
    w: &mut W,
    data: &VolumeData,
    big: bool,
) -> io::Result<()> {
    fn go<T: Sample, W: Write + ?Sized>(w: &mut W, v: &[T], big: bool) -> io::Result<()> {
        let mut buf = Vec::with_capacity(CHUNK);
        for chunk in v.chunks(CHUNK / T::SIZE) {
            buf.clear();
            for &x in chunk {
                x.put(&mut buf, big);
            }
            w.write_all(&buf)?;
        }
        Ok(())
    }
    match data {
        // Bytes need no conversion.
        VolumeData::U8(v) => w.write_all(v),
        other => with_data!(other, v => go(w, v, big)),
    }
}

/// The values as bytes in the given byte order.
pub(crate) fn values_to_bytes(data: &VolumeData, big: bool) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() * data.scalar_type().size());
    // Writing to a Vec cannot fail.
    let _ = write_values(&mut out, data, big);
    out
}

/// Writes the values as text, `per_line` values to a line; floats use the shortest
/// round-trip form (`NaN`, `inf`, `-inf` for non-finite values).
pub(crate) fn write_text_values<W: Write>(
    w: &mut W,
    data: &VolumeData,
    per_line: usize,
) -> io::Result<()> {
    fn go<T: Copy + std::fmt::Display, W: Write>(
        w: &mut W,
        v: &[T],
        per_line: usize,
    ) -> io::Result<()> {
        let mut s = String::new();
        for row in v.chunks(per_line.max(1)) {
            s.clear();
            for (n, x) in row.iter().enumerate() {
                if n > 0 {
                    s.push(' ');
                }
                s.push_str(&x.to_string());
            }
            s.push('\n');
            w.write_all(s.as_bytes())?;
        }
        Ok(())
    }
    with_data!(data, v => go(w, v, per_line))
}

/// Skips up to `n` bytes; returns how many were skipped (fewer at the end of the stream).
pub(crate) fn skip_bytes<R: Read>(r: &mut R, n: u64) -> io::Result<u64> {
    io::copy(&mut r.by_ref().take(n), &mut io::sink())
}

/// Reads up to `buf.len()` bytes, fewer only at the end of the stream.
pub(crate) fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Whether the stream has at least one more byte (reads at most one).
pub(crate) fn has_more<R: Read>(r: &mut R) -> io::Result<bool> {
    let mut b = [0u8; 1];
    Ok(read_full(r, &mut b)? == 1)
}

/// At most 40 characters of `s`, control characters escaped, for messages.
pub(crate) fn shorten(s: &str) -> String {
    crate::limits::escape_cut(s, 40)
}

/// How a compressed stream failed, from the decoder's I/O error.
pub(crate) enum StreamFailure {
    /// The compressed data is malformed (bad header, bad checksum, bad block).
    Corrupt,
    /// The compressed stream ends early.
    Truncated,
    /// Another I/O error.
    Io,
}

/// Classifies an error from a decompressing reader.
pub(crate) fn classify_decoder_error(e: &io::Error) -> StreamFailure {
    match e.kind() {
        io::ErrorKind::InvalidInput | io::ErrorKind::InvalidData | io::ErrorKind::Other => {
            StreamFailure::Corrupt
        }
        io::ErrorKind::UnexpectedEof => StreamFailure::Truncated,
        _ => StreamFailure::Io,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_round_trip_both_endians() {
        let data = VolumeData::I16(vec![-1024, 3071, 0, 7]);
        for big in [false, true] {
            let bytes = values_to_bytes(&data, big);
            assert_eq!(bytes.len(), 8);
            let back = read_values(&mut &bytes[..], ScalarType::I16, 4, big, 4).unwrap();
            assert_eq!(back, data);
        }
        assert_eq!(values_to_bytes(&data, true)[..2], [0xFC, 0x00]);
        let e = read_values(&mut &[1u8, 2, 3][..], ScalarType::U16, 2, false, 0).unwrap_err();
        assert_eq!(e.error.kind(), io::ErrorKind::UnexpectedEof);
        assert_eq!(e.bytes, 3);
    }

    #[test]
    fn text_values() {
        let (v, end) = parse_text_values(ScalarType::F32, b" 1 -2.5\nnan inf rest", 4).unwrap();
        match v {
            VolumeData::F32(v) => {
                assert_eq!(v[..2], [1.0, -2.5]);
                assert!(v[2].is_nan() && v[3] == f32::INFINITY);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(end, 15);
        assert!(matches!(
            parse_text_values(ScalarType::U8, b"1 256", 2),
            Err(TextFail::Bad { index: 1, .. })
        ));
        assert!(matches!(
            parse_text_values(ScalarType::U8, b"1 2 ", 3),
            Err(TextFail::Short { found: 2 })
        ));
        let mut out = Vec::new();
        write_text_values(&mut out, &VolumeData::I8(vec![-1, 2, 3]), 2).unwrap();
        assert_eq!(out, b"-1 2\n3\n");
    }

    #[test]
    fn options_are_checked() {
        let p = Path::new("x.raw");
        assert!(RawOptions::new([0, 1, 1]).check(p).is_err());
        let e = RawOptions::new([1 << 20, 1 << 20, 2]).check(p).unwrap_err();
        assert!(e.to_string().contains("x.raw"), "{e}");
        assert!(e.to_string().contains("2^40"), "{e}");
        let o = RawOptions::new([2, 3, 4]).dtype_name("uint16").unwrap();
        assert_eq!(o.data_bytes(), Some(48));
        assert!(RawOptions::new([1, 1, 1]).dtype_name("f16").is_err());
        assert!(deflate_can_hold(1032 * 10 + COMPRESSED_SLACK, 10));
        assert!(!deflate_can_hold(1032 * 10 + COMPRESSED_SLACK + 1, 10));
    }

    #[test]
    fn stream_reader_stops_after_the_data() {
        let bytes = [9u8, 9, 1, 2, 3, 4, 5, 6, 7, 8, 0xAA];
        let opts = RawOptions::new([2, 2, 1])
            .dtype(ScalarType::U16)
            .endian(Endian::Big)
            .header_bytes(2);
        let mut r = &bytes[..];
        let v = read_raw_from(&mut r, Path::new("s"), &opts).unwrap();
        assert_eq!(
            v.data,
            VolumeData::U16(vec![0x0102, 0x0304, 0x0506, 0x0708])
        );
        assert_eq!(r, [0xAA]);
        let e = read_raw_from(&bytes[..5], Path::new("s"), &opts).unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}
