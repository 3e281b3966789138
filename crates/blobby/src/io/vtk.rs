//! VTK image data: legacy `.vtk` STRUCTURED_POINTS files and XML `.vti` ImageData files
//! (<https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html>).
//!
//! Legacy reader ([`read_vtk_legacy`]): `ASCII` or `BINARY` (big-endian, as VTK writes it),
//! `DATASET STRUCTURED_POINTS` with `DIMENSIONS`, `SPACING` (or `ASPECT_RATIO`) and
//! `ORIGIN` in any order, then `POINT_DATA n`, `SCALARS name type [1]` and `LOOKUP_TABLE
//! name`. Types `unsigned_char char short unsigned_short int unsigned_int float double`
//! (and `vtktypeint64`/`vtktypeuint64`). Keywords are case-insensitive; header lines must
//! be UTF-8 (the title line may be anything). Anything after the scalars (more attributes)
//! is ignored. Legacy files have no direction: the axes are axis-aligned.
//!
//! XML reader ([`read_vti`]): `VTKFile type="ImageData"` with `byte_order` `LittleEndian`
//! or `BigEndian`, `header_type` `UInt32` (the default) or `UInt64`, and no compressor or
//! `vtkZLibDataCompressor`; `ImageData` `WholeExtent`, `Origin`, `Spacing` and optional
//! `Direction` (row-major 3x3); one `Piece` whose `PointData` holds the scalars (the array
//! named by its `Scalars` attribute, else the first `DataArray`, one component). A
//! `DataArray` may be `format="ascii"`, `"binary"` (base64, with the byte-count header or
//! the zlib block header) or `"appended"` (into `<AppendedData encoding="raw">` or
//! `encoding="base64"`). The world position of index `(i, j, k)` of the extent is
//! `Origin + Direction * ((x0 + i) * sx, (y0 + j) * sy, (z0 + k) * sz)`.
//!
//! The XML is read with a small scanner that handles what VTK writes (declarations,
//! comments, elements, attributes with `&amp;`-style entities, text); the whole file is read
//! into memory. Declared sizes are checked against the bytes present (and, for zlib blocks,
//! against deflate's maximal expansion) before voxel memory is allocated.
//!
//! Writers: [`write_vtk_legacy`] (binary, axis-aligned volumes only) and [`write_vti`] /
//! [`write_vti_with`] (appended raw by default; base64 or ascii, zlib, header type and byte
//! order by [`VtiWriteOptions`]).
//!
//! ```
//! use blobby::io::vtk::{read_vti, write_vti};
//! use blobby::volume::Volume;
//!
//! let dir = std::env::temp_dir().join(format!("blobby-vti-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("ramp.vti");
//! let vol = Volume::new([4, 3, 2], (0..24i16).collect::<Vec<_>>())
//!     .unwrap()
//!     .with_spacing([0.5, 0.5, 2.0])
//!     .with_origin([1.0, 2.0, 3.0]);
//! write_vti(&path, &vol).unwrap();
//! assert_eq!(read_vti(&path).unwrap(), vol);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::io::raw::{
    COMPRESSED_SLACK, DEFLATE_MAX_RATIO, TextFail, UNKNOWN_LENGTH_CAPACITY, has_more,
    parse_text_values, read_full, read_values, rescale_message, shorten, values_to_bytes,
    voxel_count_u64, write_text_values, write_values,
};
use crate::volume::{Endian, ScalarType, Volume, VolumeError, det3, fmt_dims};

/// Longest legacy header line accepted, in bytes.
const MAX_LINE: usize = 1 << 16;

/// Most legacy header lines accepted before the data.
const MAX_HEADER_LINES: usize = 1000;

/// Errors from reading or writing VTK files. Every message names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum VtkError {
    /// An I/O error on the file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// Not a legacy VTK file, or a malformed legacy header line.
    #[error("{}: VTK header line {line}: {message}", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Not a VTK XML file, or malformed or contradictory XML.
    #[error("{}: invalid VTK XML file: {message}", path.display())]
    Xml {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A valid VTK feature this reader (or writer) does not handle.
    #[error("{}: unsupported VTK file: {what}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        what: String,
    },
    /// The file ends before the data it declares.
    #[error(
        "VTK data in {} is truncated: {declared} need {needed} {unit}, found {found}",
        path.display()
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The declared data, e.g. `40x36x32 int16`.
        declared: String,
        /// Bytes or values needed.
        needed: u64,
        /// Bytes or values present.
        found: u64,
        /// `"bytes"` or `"values"`.
        unit: &'static str,
    },
    /// Bad data contents (a bad ascii value, a bad base64 character, an array whose length
    /// contradicts the extent).
    #[error("{}: invalid VTK data: {message}", path.display())]
    Data {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The compressed data is corrupt, inflates beyond its declared size, or declares more
    /// than it can hold.
    #[error("{}: {message}", path.display())]
    Compressed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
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

fn io_err(path: &Path, source: io::Error) -> VtkError {
    VtkError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn unsupported(path: &Path, what: impl Into<String>) -> VtkError {
    VtkError::Unsupported {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

fn data_err(path: &Path, message: impl Into<String>) -> VtkError {
    VtkError::Data {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn xml_err(path: &Path, message: impl Into<String>) -> VtkError {
    VtkError::Xml {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn build_volume(
    path: &Path,
    dims: [usize; 3],
    data: crate::volume::VolumeData,
    origin: [f64; 3],
    axes: [[f64; 3]; 3],
) -> Result<Volume, VtkError> {
    Ok(Volume::new(dims, data)
        .map_err(|source| VtkError::Volume {
            path: path.to_path_buf(),
            source,
        })?
        .with_axes(axes)
        .with_origin(origin))
}

fn check_writable(path: &Path, vol: &Volume, format: &str) -> Result<(), VtkError> {
    vol.validate()
        .and_then(|()| vol.check_geometry())
        .map_err(|source| VtkError::Volume {
            path: path.to_path_buf(),
            source,
        })?;
    if vol.is_rescaled() {
        return Err(unsupported(path, rescale_message(vol, format)));
    }
    Ok(())
}

/// Checked voxel count of dimensions given as `u64`.
fn count_of(path: &Path, dims: [u64; 3], what: &str) -> Result<([usize; 3], usize), VtkError> {
    let n = voxel_count_u64(dims)
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| {
            data_err(
                path,
                format!(
                    "{what} {}x{}x{} give more than 2^40 voxels",
                    dims[0], dims[1], dims[2]
                ),
            )
        })?;
    Ok((dims.map(|d| d as usize), n))
}

// ---------------------------------------------------------------------------------------
// Legacy format
// ---------------------------------------------------------------------------------------

/// Scalar type of a legacy type name.
fn legacy_type(name: &str) -> Option<ScalarType> {
    Some(match name.to_ascii_lowercase().as_str() {
        "unsigned_char" => ScalarType::U8,
        "char" | "signed_char" => ScalarType::I8,
        "unsigned_short" => ScalarType::U16,
        "short" => ScalarType::I16,
        "unsigned_int" => ScalarType::U32,
        "int" => ScalarType::I32,
        "vtktypeuint64" | "unsigned_long_long" => ScalarType::U64,
        "vtktypeint64" | "long_long" => ScalarType::I64,
        "float" => ScalarType::F32,
        "double" => ScalarType::F64,
        _ => return None,
    })
}

fn legacy_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "unsigned_char",
        ScalarType::I8 => "char",
        ScalarType::U16 => "unsigned_short",
        ScalarType::I16 => "short",
        ScalarType::U32 => "unsigned_int",
        ScalarType::I32 => "int",
        ScalarType::U64 => "vtktypeuint64",
        ScalarType::I64 => "vtktypeint64",
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
    }
}

/// The parsed header of a legacy structured-points file.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct VtkLegacyHeader {
    /// The version from the first line (e.g. `3.0`).
    pub version: String,
    /// The title line (lossy UTF-8).
    pub title: String,
    /// Whether the data is binary (else ASCII).
    pub binary: bool,
    /// `DIMENSIONS`.
    pub dims: [usize; 3],
    /// `SPACING` or `ASPECT_RATIO` (1 if absent).
    pub spacing: [f64; 3],
    /// `ORIGIN` (0 if absent).
    pub origin: [f64; 3],
    /// The `SCALARS` array name.
    pub name: String,
    /// The `SCALARS` type.
    pub scalar_type: ScalarType,
    /// Bytes of header before the data.
    pub data_offset: u64,
}

/// Reads a legacy `.vtk` STRUCTURED_POINTS volume (see the module docs).
pub fn read_vtk_legacy(path: &Path) -> Result<Volume, VtkError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    let len = file.metadata().map_err(|e| io_err(path, e))?.len();
    legacy_inner(BufReader::new(file), path, Some(len))
}

/// Reads a legacy `.vtk` STRUCTURED_POINTS volume from a stream (`name` is used in error
/// messages). Memory grows with the bytes actually read.
pub fn read_vtk_legacy_from<R: Read>(reader: R, name: &Path) -> Result<Volume, VtkError> {
    legacy_inner(BufReader::new(reader), name, None)
}

/// Reads the header of a legacy `.vtk` file without its data.
pub fn read_vtk_legacy_header(path: &Path) -> Result<VtkLegacyHeader, VtkError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    read_legacy_header(&mut BufReader::new(file), path)
}

fn legacy_inner<R: Read>(
    mut r: BufReader<R>,
    path: &Path,
    len: Option<u64>,
) -> Result<Volume, VtkError> {
    let h = read_legacy_header(&mut r, path)?;
    let (dims, count) = count_of(path, h.dims.map(|d| d as u64), "DIMENSIONS")?;
    let declared = format!("{} {}", fmt_dims(dims), h.scalar_type);
    let avail = len.map(|l| l.saturating_sub(h.data_offset));
    let truncated = |needed: u64, found: u64, unit| VtkError::Truncated {
        path: path.to_path_buf(),
        declared: declared.clone(),
        needed,
        found,
        unit,
    };
    let data = if h.binary {
        let needed = count as u64 * h.scalar_type.size() as u64;
        let cap = match avail {
            Some(a) if a < needed => return Err(truncated(needed, a, "bytes")),
            Some(_) => count,
            None => count.min(UNKNOWN_LENGTH_CAPACITY / h.scalar_type.size()),
        };
        read_values(&mut r, h.scalar_type, count, true, cap).map_err(|f| {
            if f.error.kind() == io::ErrorKind::UnexpectedEof {
                truncated(needed, f.bytes, "bytes")
            } else {
                io_err(path, f.error)
            }
        })?
    } else {
        // Each value but the last takes at least two bytes (a digit and a separator).
        if let Some(a) = avail {
            if a < 2 * count as u64 - 1 {
                return Err(truncated(count as u64, a.div_ceil(2), "values (at most)"));
            }
        }
        let mut text = Vec::new();
        r.read_to_end(&mut text).map_err(|e| io_err(path, e))?;
        match parse_text_values(h.scalar_type, &text, count) {
            Ok((v, _)) => v,
            Err(TextFail::Short { found }) => {
                return Err(truncated(count as u64, found as u64, "values"));
            }
            Err(TextFail::Bad { index, token }) => {
                return Err(data_err(
                    path,
                    format!(
                        "ascii value {} ('{token}') is not a valid {}",
                        index + 1,
                        h.scalar_type
                    ),
                ));
            }
        }
    };
    let s = h.spacing;
    let axes = [[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]];
    build_volume(path, dims, data, h.origin, axes)
}

fn read_legacy_header<R: BufRead>(r: &mut R, path: &Path) -> Result<VtkLegacyHeader, VtkError> {
    let herr = |line: usize, message: String| VtkError::Header {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut offset = 0u64;
    let mut n = 0usize;
    let mut buf = Vec::new();
    // Reads the next line as bytes (without the line end); `None` at end of file.
    let mut next_raw = |buf: &mut Vec<u8>, n: &mut usize| -> Result<Option<()>, VtkError> {
        buf.clear();
        *n += 1;
        if *n > MAX_HEADER_LINES {
            return Err(herr(
                *n,
                format!("no data after {MAX_HEADER_LINES} header lines"),
            ));
        }
        let got = r
            .by_ref()
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', buf)
            .map_err(|e| io_err(path, e))?;
        offset += got as u64;
        if got == 0 {
            return Ok(None);
        }
        if buf.len() > MAX_LINE {
            return Err(herr(*n, format!("line longer than {MAX_LINE} bytes")));
        }
        if buf.last() == Some(&b'\n') {
            buf.pop();
        }
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
        Ok(Some(()))
    };

    // Line 1: magic.
    if next_raw(&mut buf, &mut n)?.is_none() {
        return Err(herr(
            1,
            "the file is empty (expected '# vtk DataFile Version x.x')".to_string(),
        ));
    }
    let first = String::from_utf8_lossy(&buf).into_owned();
    let version = first
        .trim()
        .to_ascii_lowercase()
        .strip_prefix("# vtk datafile version")
        .map(|v| v.trim().to_string())
        .ok_or_else(|| {
            herr(
                1,
                format!(
                    "not a legacy VTK file: expected '# vtk DataFile Version x.x', found '{}'",
                    shorten(first.trim())
                ),
            )
        })?;
    // Line 2: title (any bytes).
    if next_raw(&mut buf, &mut n)?.is_none() {
        return Err(herr(2, "the file ends after the first line".to_string()));
    }
    let title = String::from_utf8_lossy(&buf).into_owned();

    // The remaining header lines: keyword lines, blank lines skipped.
    let mut binary = None;
    let mut dataset = false;
    let mut dims = None;
    let mut spacing = None;
    let mut origin = None;
    let mut point_data: Option<(usize, u64)> = None;
    let mut scalars: Option<(String, ScalarType)> = None;
    loop {
        if next_raw(&mut buf, &mut n)?.is_none() {
            return Err(herr(
                n,
                "the file ends before the scalar data (no 'LOOKUP_TABLE' line)".to_string(),
            ));
        }
        let line = std::str::from_utf8(&buf)
            .map_err(|_| herr(n, "not valid UTF-8 text".to_string()))?
            .trim();
        if line.is_empty() {
            continue;
        }
        let tokens: Vec<&str> = line.split_whitespace().collect();
        let key = tokens[0].to_ascii_uppercase();
        let args = &tokens[1..];
        let nums = |count: usize| -> Result<[f64; 3], VtkError> {
            if args.len() != count {
                return Err(herr(
                    n,
                    format!("{key} needs {count} numbers, found {}", args.len()),
                ));
            }
            let mut out = [0.0; 3];
            for (o, a) in out.iter_mut().zip(args) {
                *o = a
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        herr(n, format!("{key}: '{}' is not a finite number", shorten(a)))
                    })?;
            }
            Ok(out)
        };
        if binary.is_none() {
            binary = Some(match key.as_str() {
                "BINARY" => true,
                "ASCII" => false,
                _ => {
                    return Err(herr(
                        n,
                        format!("expected ASCII or BINARY, found '{}'", shorten(line)),
                    ));
                }
            });
            continue;
        }
        if !dataset {
            if key != "DATASET" {
                return Err(herr(
                    n,
                    format!(
                        "expected 'DATASET STRUCTURED_POINTS', found '{}'",
                        shorten(line)
                    ),
                ));
            }
            let kind = args
                .first()
                .map(|s| s.to_ascii_uppercase())
                .unwrap_or_default();
            if kind != "STRUCTURED_POINTS" {
                return Err(unsupported(
                    path,
                    format!(
                        "line {n}: dataset '{}' is not supported (only STRUCTURED_POINTS)",
                        shorten(args.first().unwrap_or(&""))
                    ),
                ));
            }
            dataset = true;
            continue;
        }
        match (key.as_str(), point_data.is_some(), scalars.is_some()) {
            ("DIMENSIONS", false, _) => {
                if args.len() != 3 {
                    return Err(herr(
                        n,
                        format!("DIMENSIONS needs 3 integers, found {}", args.len()),
                    ));
                }
                let mut d = [0usize; 3];
                for (o, a) in d.iter_mut().zip(args) {
                    *o = a.parse::<usize>().ok().filter(|&x| x > 0).ok_or_else(|| {
                        herr(
                            n,
                            format!("DIMENSIONS: '{}' is not a positive integer", shorten(a)),
                        )
                    })?;
                }
                dims = Some(d);
            }
            ("SPACING" | "ASPECT_RATIO", false, _) => {
                let s = nums(3)?;
                if s.contains(&0.0) {
                    return Err(herr(n, format!("{key} {s:?} contains a zero")));
                }
                spacing = Some(s);
            }
            ("ORIGIN", false, _) => origin = Some(nums(3)?),
            ("POINT_DATA", false, _) => {
                let d = dims.ok_or_else(|| herr(n, "POINT_DATA before DIMENSIONS".to_string()))?;
                let v = match args {
                    [a] => a.parse::<u64>().ok(),
                    _ => None,
                }
                .ok_or_else(|| herr(n, "POINT_DATA needs one integer".to_string()))?;
                let expected = d.iter().map(|&x| x as u64).try_fold(1u64, u64::checked_mul);
                if expected != Some(v) {
                    return Err(herr(
                        n,
                        format!(
                            "POINT_DATA {v} contradicts DIMENSIONS {} ({} points)",
                            fmt_dims(d),
                            expected.map_or("too many".to_string(), |e| e.to_string())
                        ),
                    ));
                }
                point_data = Some((n, v));
            }
            ("SCALARS", true, false) => {
                if !(2..=3).contains(&args.len()) {
                    return Err(herr(
                        n,
                        "SCALARS needs a name, a type and optionally a component count".to_string(),
                    ));
                }
                let t = legacy_type(args[1]).ok_or_else(|| {
                    unsupported(
                        path,
                        format!(
                            "line {n}: scalar type '{}' is not supported (supported: \
                             unsigned_char char short unsigned_short int unsigned_int float \
                             double vtktypeint64 vtktypeuint64)",
                            shorten(args[1])
                        ),
                    )
                })?;
                if let Some(c) = args.get(2) {
                    if *c != "1" {
                        return Err(unsupported(
                            path,
                            format!("line {n}: SCALARS with {c} components (only 1 is supported)"),
                        ));
                    }
                }
                scalars = Some((args[0].to_string(), t));
            }
            ("LOOKUP_TABLE", true, true) => break,
            ("FIELD", _, _) | ("CELL_DATA", _, _) => {
                return Err(unsupported(
                    path,
                    format!("line {n}: {key} data is not supported (only POINT_DATA SCALARS)"),
                ));
            }
            (
                k @ ("VECTORS" | "NORMALS" | "TENSORS" | "COLOR_SCALARS" | "TEXTURE_COORDINATES"),
                true,
                false,
            ) => {
                return Err(unsupported(
                    path,
                    format!("line {n}: {k} before SCALARS (only POINT_DATA SCALARS are read)"),
                ));
            }
            _ => {
                let expected = match (point_data.is_some(), scalars.is_some()) {
                    (false, _) => "DIMENSIONS, SPACING, ORIGIN or POINT_DATA",
                    (true, false) => "SCALARS",
                    (true, true) => "LOOKUP_TABLE",
                };
                return Err(herr(
                    n,
                    format!("expected {expected}, found '{}'", shorten(line)),
                ));
            }
        }
    }
    let (name, scalar_type) =
        scalars.ok_or_else(|| herr(n, "LOOKUP_TABLE before SCALARS".to_string()))?;
    Ok(VtkLegacyHeader {
        version,
        title,
        binary: binary.unwrap_or(false),
        dims: dims.unwrap_or([1, 1, 1]),
        spacing: spacing.unwrap_or([1.0; 3]),
        origin: origin.unwrap_or([0.0; 3]),
        name,
        scalar_type,
        data_offset: offset,
    })
}

/// Round-trip float text.
fn fnum(x: f64) -> String {
    format!("{x:?}")
}

/// Writes a legacy binary `.vtk` STRUCTURED_POINTS file (big-endian data, scalars named
/// `scalars`).
///
/// Legacy files cannot store a direction: the volume's axes must be axis-aligned
/// (diagonal); use [`write_vti`] otherwise.
pub fn write_vtk_legacy(path: &Path, vol: &Volume) -> Result<(), VtkError> {
    check_writable(path, vol, "legacy VTK files")?;
    let a = vol.axes;
    if (0..3).any(|i| (0..3).any(|j| i != j && a[i][j] != 0.0)) {
        return Err(unsupported(
            path,
            format!(
                "legacy VTK files have no direction, so the axes {a:?} (rotated or sheared) \
                 cannot be written; use .vti"
            ),
        ));
    }
    let [nx, ny, nz] = vol.dims;
    let o = vol.origin;
    let header = format!(
        "# vtk DataFile Version 3.0\nblobby volume\nBINARY\nDATASET STRUCTURED_POINTS\n\
         DIMENSIONS {nx} {ny} {nz}\nSPACING {} {} {}\nORIGIN {} {} {}\nPOINT_DATA {}\n\
         SCALARS scalars {} 1\nLOOKUP_TABLE default\n",
        fnum(a[0][0]),
        fnum(a[1][1]),
        fnum(a[2][2]),
        fnum(o[0]),
        fnum(o[1]),
        fnum(o[2]),
        vol.len(),
        legacy_type_name(vol.scalar_type())
    );
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(file);
    w.write_all(header.as_bytes())
        .and_then(|()| write_values(&mut w, &vol.data, true))
        .and_then(|()| w.write_all(b"\n"))
        .and_then(|()| w.flush())
        .map_err(|e| io_err(path, e))
}

// ---------------------------------------------------------------------------------------
// Base64
// ---------------------------------------------------------------------------------------

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with `=` padding.
pub(crate) fn base64_encode(data: &[u8]) -> String {
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(B64[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn b64_value(c: u8) -> Option<u32> {
    Some(match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => return None,
    } as u32)
}

/// A streaming base64 decoder over text: whitespace is skipped, and a padded quad may be
/// followed by more quads (VTK encodes a compressed array's header and data as separate
/// base64 runs). It stops at the end of the text or at a `<`.
struct Base64Reader<'a> {
    s: &'a [u8],
    pos: usize,
    out: [u8; 3],
    out_len: usize,
    out_pos: usize,
}

impl<'a> Base64Reader<'a> {
    fn new(s: &'a [u8]) -> Self {
        Base64Reader {
            s,
            pos: 0,
            out: [0; 3],
            out_len: 0,
            out_pos: 0,
        }
    }

    /// Upper bound of the bytes left to decode.
    fn max_remaining(&self) -> u64 {
        let end = self.s[self.pos..]
            .iter()
            .position(|&c| c == b'<')
            .map_or(self.s.len(), |p| self.pos + p);
        ((end - self.pos) as u64).div_ceil(4) * 3 + (self.out_len - self.out_pos) as u64
    }

    /// Decodes the next quad into `out`; `false` at the end.
    fn next_quad(&mut self) -> io::Result<bool> {
        let mut q = [0u8; 4];
        let mut k = 0;
        while k < 4 {
            let Some(&c) = self.s.get(self.pos) else {
                break;
            };
            if c == b'<' {
                break;
            }
            self.pos += 1;
            if c.is_ascii_whitespace() {
                continue;
            }
            q[k] = c;
            k += 1;
        }
        if k == 0 {
            return Ok(false);
        }
        let bad = |msg: String| io::Error::new(io::ErrorKind::InvalidData, msg);
        if k < 4 {
            return Err(bad(format!(
                "base64 text ends inside a 4-character group (at character {})",
                self.pos
            )));
        }
        let pad = q.iter().rev().take_while(|&&c| c == b'=').count();
        if pad > 2 {
            return Err(bad(format!(
                "bad base64 padding before character {}",
                self.pos
            )));
        }
        let mut n = 0u32;
        for &c in &q[..4 - pad] {
            let v = b64_value(c).ok_or_else(|| {
                bad(format!(
                    "'{}' is not a base64 character (before character {})",
                    c.escape_ascii(),
                    self.pos
                ))
            })?;
            n = (n << 6) | v;
        }
        n <<= 6 * pad as u32;
        self.out = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        self.out_len = 3 - pad;
        self.out_pos = 0;
        Ok(true)
    }
}

impl Read for Base64Reader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let mut n = 0;
        while n < buf.len() {
            if self.out_pos == self.out_len && !self.next_quad()? {
                break;
            }
            let take = (self.out_len - self.out_pos).min(buf.len() - n);
            buf[n..n + take].copy_from_slice(&self.out[self.out_pos..self.out_pos + take]);
            self.out_pos += take;
            n += take;
        }
        Ok(n)
    }
}

// ---------------------------------------------------------------------------------------
// XML scanning
// ---------------------------------------------------------------------------------------

/// One element of the scanned XML.
#[derive(Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    parent: Option<usize>,
    /// Byte range of the text directly inside the element (first text run).
    text: Range<usize>,
}

impl Element {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// The scanned document: elements in document order, and where the appended data starts
/// (the byte after the `_`), if any.
struct Doc {
    elements: Vec<Element>,
    appended: Option<(usize, String)>,
}

fn decode_entities(s: &str) -> String {
    if !s.contains('&') {
        return s.to_string();
    }
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

fn scan_xml(b: &[u8], path: &Path) -> Result<Doc, VtkError> {
    let err = |pos: usize, m: &str| xml_err(path, format!("{m} at byte {pos}"));
    let find = |from: usize, pat: &[u8]| -> Option<usize> {
        b.get(from..)?
            .windows(pat.len())
            .position(|w| w == pat)
            .map(|p| from + p)
    };
    let mut elements: Vec<Element> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    let mut pos = 0;
    // Skip a UTF-8 byte-order mark.
    if b.starts_with(&[0xEF, 0xBB, 0xBF]) {
        pos = 3;
    }
    loop {
        let lt = match b[pos..].iter().position(|&c| c == b'<') {
            Some(p) => pos + p,
            None => {
                if let Some(&top) = stack.last() {
                    return Err(xml_err(
                        path,
                        format!("the file ends inside <{}>", elements[top].name),
                    ));
                }
                if elements.is_empty() {
                    return Err(xml_err(path, "no XML elements (not a VTK XML file)"));
                }
                return Ok(Doc {
                    elements,
                    appended: None,
                });
            }
        };
        if lt > pos {
            if let Some(&top) = stack.last() {
                let e = &mut elements[top];
                if e.text.is_empty() {
                    e.text = pos..lt;
                }
            } else if b[pos..lt].iter().any(|c| !c.is_ascii_whitespace()) {
                return Err(err(
                    pos,
                    "text outside the root element (not a VTK XML file)",
                ));
            }
        }
        let rest = &b[lt..];
        if rest.starts_with(b"<?") {
            pos = find(lt, b"?>").ok_or_else(|| err(lt, "unterminated '<?'"))? + 2;
            continue;
        }
        if rest.starts_with(b"<!--") {
            pos = find(lt, b"-->").ok_or_else(|| err(lt, "unterminated comment"))? + 3;
            continue;
        }
        if rest.starts_with(b"<![CDATA[") {
            let end = find(lt, b"]]>").ok_or_else(|| err(lt, "unterminated CDATA"))?;
            if let Some(&top) = stack.last() {
                let e = &mut elements[top];
                if e.text.is_empty() {
                    e.text = lt + 9..end;
                }
            }
            pos = end + 3;
            continue;
        }
        if rest.starts_with(b"<!") {
            pos = find(lt, b">").ok_or_else(|| err(lt, "unterminated '<!'"))? + 1;
            continue;
        }
        let name_of = |from: usize| -> (usize, &[u8]) {
            let mut p = from;
            while p < b.len() && !b[p].is_ascii_whitespace() && b[p] != b'>' && b[p] != b'/' {
                p += 1;
            }
            (p, &b[from..p])
        };
        let text = |r: &[u8], at: usize| -> Result<String, VtkError> {
            std::str::from_utf8(r)
                .map(str::to_string)
                .map_err(|_| err(at, "not valid UTF-8 text"))
        };
        if rest.starts_with(b"</") {
            let (p, name) = name_of(lt + 2);
            let name = text(name, lt)?;
            let close = find(p, b">").ok_or_else(|| err(lt, "unterminated end tag"))?;
            match stack.pop() {
                Some(top) if elements[top].name == name => {}
                Some(top) => {
                    return Err(err(
                        lt,
                        &format!("</{name}> closes <{}>", elements[top].name),
                    ));
                }
                None => return Err(err(lt, &format!("</{name}> without a start tag"))),
            }
            pos = close + 1;
            if stack.is_empty() {
                return Ok(Doc {
                    elements,
                    appended: None,
                });
            }
            continue;
        }
        // A start tag.
        let (mut p, name) = name_of(lt + 1);
        if name.is_empty() {
            return Err(err(lt, "'<' not followed by a tag name"));
        }
        let name = text(name, lt)?;
        if elements.is_empty() && name != "VTKFile" {
            return Err(xml_err(
                path,
                format!("the root element is <{}>, not <VTKFile>", shorten(&name)),
            ));
        }
        let mut attrs = Vec::new();
        let self_closing;
        loop {
            while p < b.len() && b[p].is_ascii_whitespace() {
                p += 1;
            }
            match b.get(p) {
                None => return Err(err(lt, &format!("unterminated <{name}> tag"))),
                Some(b'>') => {
                    self_closing = false;
                    p += 1;
                    break;
                }
                Some(b'/') if b.get(p + 1) == Some(&b'>') => {
                    self_closing = true;
                    p += 2;
                    break;
                }
                _ => {}
            }
            let start = p;
            while p < b.len() && b[p] != b'=' && !b[p].is_ascii_whitespace() && b[p] != b'>' {
                p += 1;
            }
            let key = text(&b[start..p], start)?;
            while p < b.len() && b[p].is_ascii_whitespace() {
                p += 1;
            }
            if b.get(p) != Some(&b'=') || key.is_empty() {
                return Err(err(p, &format!("malformed attribute in <{name}>")));
            }
            p += 1;
            while p < b.len() && b[p].is_ascii_whitespace() {
                p += 1;
            }
            let q = match b.get(p) {
                Some(&q @ (b'"' | b'\'')) => q,
                _ => return Err(err(p, &format!("unquoted value of attribute '{key}'"))),
            };
            let vstart = p + 1;
            let vend = b[vstart..]
                .iter()
                .position(|&c| c == q)
                .map(|e| vstart + e)
                .ok_or_else(|| err(p, &format!("unterminated value of attribute '{key}'")))?;
            let value = decode_entities(&text(&b[vstart..vend], vstart)?);
            attrs.push((key, value));
            p = vend + 1;
        }
        let idx = elements.len();
        elements.push(Element {
            name: name.clone(),
            attrs,
            parent: stack.last().copied(),
            text: p..p,
        });
        if name == "AppendedData" {
            let encoding = elements[idx].attr("encoding").unwrap_or("raw").to_string();
            let us = b[p..]
                .iter()
                .position(|&c| c == b'_')
                .map(|u| p + u + 1)
                .ok_or_else(|| err(p, "<AppendedData> without the '_' that starts the data"))?;
            if b[p..us - 1].iter().any(|c| !c.is_ascii_whitespace()) {
                return Err(err(p, "unexpected text before the '_' in <AppendedData>"));
            }
            return Ok(Doc {
                elements,
                appended: Some((us, encoding)),
            });
        }
        if !self_closing {
            stack.push(idx);
        } else if stack.is_empty() {
            return Ok(Doc {
                elements,
                appended: None,
            });
        }
        pos = p;
    }
}

// ---------------------------------------------------------------------------------------
// VTI reading
// ---------------------------------------------------------------------------------------

fn vti_type(name: &str) -> Option<ScalarType> {
    Some(match name {
        "Int8" | "Char" => ScalarType::I8,
        "UInt8" | "UnsignedChar" => ScalarType::U8,
        "Int16" | "Short" => ScalarType::I16,
        "UInt16" | "UnsignedShort" => ScalarType::U16,
        "Int32" | "Int" => ScalarType::I32,
        "UInt32" | "UnsignedInt" => ScalarType::U32,
        "Int64" => ScalarType::I64,
        "UInt64" => ScalarType::U64,
        "Float32" | "Float" => ScalarType::F32,
        "Float64" | "Double" => ScalarType::F64,
        _ => return None,
    })
}

fn vti_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "UInt8",
        ScalarType::I8 => "Int8",
        ScalarType::U16 => "UInt16",
        ScalarType::I16 => "Int16",
        ScalarType::U32 => "UInt32",
        ScalarType::I32 => "Int32",
        ScalarType::U64 => "UInt64",
        ScalarType::I64 => "Int64",
        ScalarType::F32 => "Float32",
        ScalarType::F64 => "Float64",
    }
}

fn parse_numbers<const N: usize>(
    path: &Path,
    element: &str,
    attr: &str,
    value: &str,
) -> Result<[f64; N], VtkError> {
    let tokens: Vec<&str> = value.split_whitespace().collect();
    if tokens.len() != N {
        return Err(xml_err(
            path,
            format!(
                "<{element}> {attr}=\"{}\" has {} numbers, not {N}",
                shorten(value),
                tokens.len()
            ),
        ));
    }
    let mut out = [0.0; N];
    for (o, t) in out.iter_mut().zip(&tokens) {
        *o = t
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                xml_err(
                    path,
                    format!(
                        "<{element}> {attr}: '{}' is not a finite number",
                        shorten(t)
                    ),
                )
            })?;
    }
    Ok(out)
}

fn parse_extent(path: &Path, element: &str, value: &str) -> Result<[i64; 6], VtkError> {
    let tokens: Vec<&str> = value.split_whitespace().collect();
    let bad = || {
        xml_err(
            path,
            format!(
                "<{element}> extent \"{}\" is not six integers 'x0 x1 y0 y1 z0 z1' with x0 <= x1, ...",
                shorten(value)
            ),
        )
    };
    if tokens.len() != 6 {
        return Err(bad());
    }
    let mut e = [0i64; 6];
    for (o, t) in e.iter_mut().zip(&tokens) {
        *o = t.parse().map_err(|_| bad())?;
    }
    if (0..3).any(|a| e[2 * a] > e[2 * a + 1]) {
        return Err(bad());
    }
    Ok(e)
}

/// Reads an XML `.vti` ImageData volume (see the module docs).
pub fn read_vti(path: &Path) -> Result<Volume, VtkError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    read_vti_from(file, path)
}

/// Reads an XML `.vti` ImageData volume from a stream (`name` is used in error messages);
/// the whole stream is read into memory first.
pub fn read_vti_from<R: Read>(mut reader: R, name: &Path) -> Result<Volume, VtkError> {
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .map_err(|e| io_err(name, e))?;
    vti_from_bytes(&bytes, name)
}

/// The header fields that control binary decoding.
struct Codec {
    big: bool,
    /// 4 (UInt32) or 8 (UInt64).
    header_size: usize,
    zlib: bool,
}

fn vti_from_bytes(b: &[u8], path: &Path) -> Result<Volume, VtkError> {
    if b.iter().all(|c| c.is_ascii_whitespace()) {
        return Err(xml_err(path, "the file is empty (expected <VTKFile>)"));
    }
    let start = b.iter().position(|c| !c.is_ascii_whitespace()).unwrap_or(0);
    if b[start] != b'<' && !b.starts_with(&[0xEF, 0xBB, 0xBF]) {
        return Err(xml_err(
            path,
            "not a VTK XML file: it does not start with '<'",
        ));
    }
    let doc = scan_xml(b, path)?;
    let els = &doc.elements;
    let root = &els[0];
    let file_type = root.attr("type").unwrap_or("");
    if file_type != "ImageData" {
        return Err(unsupported(
            path,
            format!(
                "VTKFile type '{}' is not supported (only ImageData)",
                shorten(file_type)
            ),
        ));
    }
    let big = match root.attr("byte_order").unwrap_or("LittleEndian") {
        "LittleEndian" => false,
        "BigEndian" => true,
        other => {
            return Err(xml_err(
                path,
                format!(
                    "byte_order '{}' is neither LittleEndian nor BigEndian",
                    shorten(other)
                ),
            ));
        }
    };
    let header_size = match root.attr("header_type").unwrap_or("UInt32") {
        "UInt32" => 4,
        "UInt64" => 8,
        other => {
            return Err(xml_err(
                path,
                format!(
                    "header_type '{}' is neither UInt32 nor UInt64",
                    shorten(other)
                ),
            ));
        }
    };
    let zlib = match root.attr("compressor") {
        None | Some("") => false,
        Some("vtkZLibDataCompressor") => true,
        Some(other) => {
            return Err(unsupported(
                path,
                format!(
                    "compressor '{}' is not supported (only vtkZLibDataCompressor)",
                    shorten(other)
                ),
            ));
        }
    };
    let codec = Codec {
        big,
        header_size,
        zlib,
    };
    let children = |parent: usize, name: &str| -> Vec<usize> {
        (0..els.len())
            .filter(|&i| els[i].parent == Some(parent) && els[i].name == name)
            .collect()
    };
    let image = *children(0, "ImageData")
        .first()
        .ok_or_else(|| xml_err(path, "no <ImageData> element inside <VTKFile>"))?;
    let im = &els[image];
    let whole = parse_extent(
        path,
        "ImageData",
        im.attr("WholeExtent")
            .ok_or_else(|| xml_err(path, "<ImageData> has no WholeExtent"))?,
    )?;
    let origin = match im.attr("Origin") {
        Some(v) => parse_numbers::<3>(path, "ImageData", "Origin", v)?,
        None => [0.0; 3],
    };
    let spacing = match im.attr("Spacing") {
        Some(v) => parse_numbers::<3>(path, "ImageData", "Spacing", v)?,
        None => [1.0; 3],
    };
    let direction = match im.attr("Direction") {
        Some(v) => parse_numbers::<9>(path, "ImageData", "Direction", v)?,
        None => [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    let pieces = children(image, "Piece");
    let piece = match pieces.as_slice() {
        [p] => *p,
        [] => return Err(xml_err(path, "<ImageData> has no <Piece>")),
        _ => {
            return Err(unsupported(
                path,
                format!("{} pieces (only one piece is supported)", pieces.len()),
            ));
        }
    };
    if let Some(pe) = els[piece].attr("Extent") {
        let pe = parse_extent(path, "Piece", pe)?;
        if pe != whole {
            return Err(unsupported(
                path,
                format!("the piece extent {pe:?} differs from the WholeExtent {whole:?}"),
            ));
        }
    }
    let mut dims_u64 = [0u64; 3];
    for a in 0..3 {
        // x0 <= x1 (checked), so the difference is non-negative; it may not fit in i64.
        dims_u64[a] = whole[2 * a + 1].abs_diff(whole[2 * a]).saturating_add(1);
    }
    let (dims, count) = count_of(path, dims_u64, "WholeExtent")?;
    let point_data = children(piece, "PointData");
    let arrays: Vec<usize> = point_data
        .first()
        .map(|&pd| children(pd, "DataArray"))
        .unwrap_or_default();
    if arrays.is_empty() {
        let cell = children(piece, "CellData")
            .first()
            .is_some_and(|&cd| !children(cd, "DataArray").is_empty());
        return Err(if cell {
            unsupported(path, "the piece has only cell data (point data is needed)")
        } else {
            xml_err(path, "the piece has no <PointData> <DataArray>")
        });
    }
    let wanted = point_data.first().and_then(|&pd| els[pd].attr("Scalars"));
    let array = wanted
        .and_then(|w| {
            arrays
                .iter()
                .copied()
                .find(|&a| els[a].attr("Name") == Some(w))
        })
        .unwrap_or(arrays[0]);
    let da = &els[array];
    let tname = da.attr("type").unwrap_or("");
    let scalar_type = vti_type(tname).ok_or_else(|| {
        unsupported(
            path,
            format!(
                "DataArray type '{}' is not supported (supported: Int8 UInt8 Int16 UInt16 \
                 Int32 UInt32 Int64 UInt64 Float32 Float64)",
                shorten(tname)
            ),
        )
    })?;
    let ncomp = da.attr("NumberOfComponents").unwrap_or("1");
    if ncomp.trim() != "1" {
        return Err(unsupported(
            path,
            format!(
                "DataArray '{}' has {} components (only 1 is supported)",
                da.attr("Name").unwrap_or(""),
                shorten(ncomp)
            ),
        ));
    }
    let declared = format!("{} {scalar_type}", fmt_dims(dims));
    let format = da.attr("format").unwrap_or("ascii");
    let data = match format {
        "ascii" => {
            let text = &b[da.text.clone()];
            match parse_text_values(scalar_type, text, count) {
                Ok((v, end)) => {
                    if text[end..].iter().any(|c| !c.is_ascii_whitespace()) {
                        return Err(data_err(
                            path,
                            format!(
                                "the ascii DataArray holds more values than the extent's \
                                 {count} ({declared})"
                            ),
                        ));
                    }
                    v
                }
                Err(TextFail::Short { found }) => {
                    return Err(data_err(
                        path,
                        format!(
                            "the ascii DataArray holds {found} values but the WholeExtent \
                             needs {count} ({declared})"
                        ),
                    ));
                }
                Err(TextFail::Bad { index, token }) => {
                    return Err(data_err(
                        path,
                        format!(
                            "ascii value {} ('{token}') is not a valid {scalar_type}",
                            index + 1
                        ),
                    ));
                }
            }
        }
        "binary" => {
            let mut src = Base64Reader::new(&b[da.text.clone()]);
            let avail = src.max_remaining();
            let v = read_binary(&mut src, avail, path, &codec, scalar_type, count, &declared)?;
            check_only_whitespace(&mut src, path)?;
            v
        }
        "appended" => {
            let (start, encoding) = doc.appended.as_ref().ok_or_else(|| {
                xml_err(
                    path,
                    "a DataArray is appended but there is no <AppendedData>",
                )
            })?;
            let offset: usize = da
                .attr("offset")
                .and_then(|o| o.trim().parse().ok())
                .ok_or_else(|| xml_err(path, "an appended DataArray needs an integer offset"))?;
            let at = start
                .checked_add(offset)
                .filter(|&a| a <= b.len())
                .ok_or_else(|| VtkError::Truncated {
                    path: path.to_path_buf(),
                    declared: declared.clone(),
                    needed: (*start as u64).saturating_add(offset as u64),
                    found: b.len() as u64,
                    unit: "bytes (the DataArray offset is past the end of the file)",
                })?;
            match encoding.as_str() {
                "raw" => {
                    let mut src = &b[at..];
                    let avail = src.len() as u64;
                    read_binary(&mut src, avail, path, &codec, scalar_type, count, &declared)?
                }
                "base64" => {
                    let mut src = Base64Reader::new(&b[at..]);
                    let avail = src.max_remaining();
                    read_binary(&mut src, avail, path, &codec, scalar_type, count, &declared)?
                }
                other => {
                    return Err(unsupported(
                        path,
                        format!(
                            "AppendedData encoding '{}' (supported: raw, base64)",
                            shorten(other)
                        ),
                    ));
                }
            }
        }
        other => {
            return Err(unsupported(
                path,
                format!(
                    "DataArray format '{}' (supported: ascii, binary, appended)",
                    shorten(other)
                ),
            ));
        }
    };
    // axes[c][r] = Direction[r][c] * spacing[c]; the extent may start away from 0.
    let axes = [0, 1, 2].map(|c| [0, 1, 2].map(|r| direction[3 * r + c] * spacing[c]));
    if det3(axes) == 0.0 {
        return Err(xml_err(
            path,
            format!("Spacing {spacing:?} and Direction {direction:?} are degenerate"),
        ));
    }
    let mut o = origin;
    for c in 0..3 {
        for r in 0..3 {
            o[r] += whole[2 * c] as f64 * axes[c][r];
        }
    }
    build_volume(path, dims, data, o, axes)
}

/// After an inline base64 array, only padding runs may follow (VTK pads nothing else).
fn check_only_whitespace(src: &mut Base64Reader<'_>, path: &Path) -> Result<(), VtkError> {
    match has_more(src) {
        Ok(false) => Ok(()),
        Ok(true) => Err(data_err(
            path,
            "the base64 DataArray holds more bytes than its header declares",
        )),
        Err(e) => Err(data_err(path, e.to_string())),
    }
}

/// Reads one binary array (the byte-count header, or the zlib block header, then the
/// data) from `src`, which holds at most `avail` bytes.
fn read_binary<R: Read>(
    src: &mut R,
    avail: u64,
    path: &Path,
    codec: &Codec,
    t: ScalarType,
    count: usize,
    declared: &str,
) -> Result<crate::volume::VolumeData, VtkError> {
    let hs = codec.header_size;
    let needed = count as u64 * t.size() as u64;
    let truncated = |needed: u64, found: u64| VtkError::Truncated {
        path: path.to_path_buf(),
        declared: declared.to_string(),
        needed,
        found,
        unit: "bytes",
    };
    let src_err = |e: io::Error| {
        if e.kind() == io::ErrorKind::InvalidData {
            data_err(path, e.to_string())
        } else {
            io_err(path, e)
        }
    };
    let read_uint = |src: &mut R, what: &'static str| -> Result<u64, VtkError> {
        let mut buf = [0u8; 8];
        let got = read_full(src, &mut buf[..hs]).map_err(src_err)?;
        if got < hs {
            return Err(truncated(needed, 0).with_unit(what));
        }
        let v = &mut buf[..hs];
        if codec.big {
            v.reverse();
        }
        Ok(if hs == 4 {
            u64::from(u32::from_le_bytes([v[0], v[1], v[2], v[3]]))
        } else {
            u64::from_le_bytes(buf)
        })
    };
    if !codec.zlib {
        let nbytes = read_uint(
            src,
            "bytes (the file ends inside the array's byte-count header)",
        )?;
        if nbytes != needed {
            return Err(data_err(
                path,
                format!(
                    "the DataArray holds {nbytes} bytes but the WholeExtent needs {needed} \
                     ({declared})"
                ),
            ));
        }
        let left = avail.saturating_sub(hs as u64);
        if left < needed {
            return Err(truncated(needed, left));
        }
        return read_values(src, t, count, codec.big, count).map_err(|f| {
            if f.error.kind() == io::ErrorKind::UnexpectedEof {
                truncated(needed, f.bytes)
            } else {
                src_err(f.error)
            }
        });
    }
    // zlib: [nblocks, block size, last block size, compressed sizes...] then the blocks.
    let nblocks = read_uint(src, "bytes (the file ends inside the zlib block header)")?;
    let block = read_uint(src, "bytes (the file ends inside the zlib block header)")?;
    let last = read_uint(src, "bytes (the file ends inside the zlib block header)")?;
    let header_left = avail.saturating_sub(3 * hs as u64);
    if nblocks.saturating_mul(hs as u64) > header_left {
        return Err(truncated(
            (3 * hs as u64).saturating_add(nblocks.saturating_mul(hs as u64)),
            avail,
        )
        .with_unit("bytes (the zlib block header declares more blocks than the file holds)"));
    }
    let total = if nblocks == 0 {
        0
    } else {
        let last_size = if last == 0 { block } else { last };
        if last_size > block {
            return Err(data_err(
                path,
                format!("the zlib last block size {last} is larger than the block size {block}"),
            ));
        }
        (nblocks - 1)
            .saturating_mul(block)
            .saturating_add(last_size)
    };
    if total != needed {
        return Err(data_err(
            path,
            format!(
                "the zlib blocks hold {total} bytes but the WholeExtent needs {needed} ({declared})"
            ),
        ));
    }
    let mut csizes = Vec::with_capacity(nblocks as usize);
    for _ in 0..nblocks {
        csizes.push(read_uint(
            src,
            "bytes (the file ends inside the zlib block header)",
        )?);
    }
    let csum = csizes.iter().fold(0u64, |a, &c| a.saturating_add(c));
    let data_left = header_left - nblocks * hs as u64;
    if csum > data_left {
        return Err(VtkError::Compressed {
            path: path.to_path_buf(),
            message: format!(
                "truncated zlib data: the block header declares {csum} compressed bytes but \
                 only {data_left} follow"
            ),
        });
    }
    if total
        > csum
            .saturating_mul(DEFLATE_MAX_RATIO)
            .saturating_add(COMPRESSED_SLACK)
    {
        return Err(VtkError::Compressed {
            path: path.to_path_buf(),
            message: format!(
                "the zlib blocks declare {total} bytes ({declared}) from only {csum} compressed \
                 bytes, which cannot expand beyond about 1032:1"
            ),
        });
    }
    let mut blocks = ZlibBlocks {
        src,
        csizes,
        block,
        total,
        index: 0,
        done: 0,
        current: None,
        current_left: 0,
    };
    read_values(&mut blocks, t, count, codec.big, count).map_err(|f| match f.error.kind() {
        io::ErrorKind::UnexpectedEof => VtkError::Compressed {
            path: path.to_path_buf(),
            message: format!(
                "truncated zlib data: the blocks inflate to {} of the declared {needed} bytes",
                f.bytes
            ),
        },
        io::ErrorKind::InvalidData | io::ErrorKind::InvalidInput | io::ErrorKind::Other => {
            VtkError::Compressed {
                path: path.to_path_buf(),
                message: format!("corrupt zlib data: {}", f.error),
            }
        }
        _ => io_err(path, f.error),
    })
}

trait WithUnit {
    fn with_unit(self, unit: &'static str) -> Self;
}

impl WithUnit for VtkError {
    fn with_unit(self, new: &'static str) -> Self {
        match self {
            VtkError::Truncated {
                path,
                declared,
                needed,
                found,
                ..
            } => VtkError::Truncated {
                path,
                declared,
                needed,
                found,
                unit: new,
            },
            other => other,
        }
    }
}

/// Reads the inflated bytes of consecutive zlib blocks, each exactly its declared size.
struct ZlibBlocks<'a, R: Read> {
    src: &'a mut R,
    csizes: Vec<u64>,
    block: u64,
    total: u64,
    index: usize,
    done: u64,
    current: Option<flate2::read::ZlibDecoder<io::Cursor<Vec<u8>>>>,
    current_left: u64,
}

impl<R: Read> Read for ZlibBlocks<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let bad = |m: String| io::Error::new(io::ErrorKind::InvalidData, m);
        loop {
            if buf.is_empty() {
                return Ok(0);
            }
            if self.current.is_none() {
                if self.index >= self.csizes.len() {
                    return Ok(0);
                }
                let csize = self.csizes[self.index];
                // csize was checked against the bytes present.
                let mut c = vec![0u8; csize as usize];
                if read_full(self.src, &mut c)? < c.len() {
                    return Err(io::ErrorKind::UnexpectedEof.into());
                }
                self.current = Some(flate2::read::ZlibDecoder::new(io::Cursor::new(c)));
                self.current_left = self.block.min(self.total - self.done);
            }
            let Some(dec) = self.current.as_mut() else {
                return Ok(0);
            };
            if self.current_left == 0 {
                if has_more(dec).map_err(|e| bad(format!("block {}: {e}", self.index + 1)))? {
                    return Err(bad(format!(
                        "block {} inflates beyond its declared size",
                        self.index + 1
                    )));
                }
                self.current = None;
                self.index += 1;
                continue;
            }
            let want = buf
                .len()
                .min(usize::try_from(self.current_left).unwrap_or(usize::MAX));
            let got = dec
                .read(&mut buf[..want])
                .map_err(|e| bad(format!("block {}: {e}", self.index + 1)))?;
            if got == 0 {
                return Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    format!(
                        "block {} inflates to less than its declared size",
                        self.index + 1
                    ),
                ));
            }
            self.current_left -= got as u64;
            self.done += got as u64;
            return Ok(got);
        }
    }
}

// ---------------------------------------------------------------------------------------
// VTI writing
// ---------------------------------------------------------------------------------------

/// How [`write_vti_with`] stores the array.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum VtiEncoding {
    /// `<AppendedData encoding="raw">` (the default).
    #[default]
    AppendedRaw,
    /// `<AppendedData encoding="base64">`.
    AppendedBase64,
    /// `format="binary"` inside the DataArray (base64).
    InlineBase64,
    /// `format="ascii"` inside the DataArray (never compressed).
    Ascii,
}

/// Options for [`write_vti_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VtiWriteOptions {
    encoding: VtiEncoding,
    zlib: bool,
    header64: bool,
    endian: Endian,
    block_size: usize,
}

impl Default for VtiWriteOptions {
    fn default() -> Self {
        VtiWriteOptions {
            encoding: VtiEncoding::AppendedRaw,
            zlib: false,
            header64: true,
            endian: Endian::Little,
            block_size: 1 << 15,
        }
    }
}

impl VtiWriteOptions {
    /// Appended raw, uncompressed, UInt64 headers, little-endian (the default).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets how the array is stored.
    pub fn encoding(mut self, encoding: VtiEncoding) -> Self {
        self.encoding = encoding;
        self
    }

    /// Whether binary data is compressed with `vtkZLibDataCompressor` (ignored for ascii).
    pub fn zlib(mut self, zlib: bool) -> Self {
        self.zlib = zlib;
        self
    }

    /// `header_type="UInt64"` (`true`, the default) or `"UInt32"`.
    pub fn header_uint64(mut self, uint64: bool) -> Self {
        self.header64 = uint64;
        self
    }

    /// Sets the byte order (`byte_order`).
    pub fn endian(mut self, endian: Endian) -> Self {
        self.endian = endian;
        self
    }

    /// Sets the uncompressed size of a zlib block (default 32768 bytes; at least 1).
    pub fn block_size(mut self, bytes: usize) -> Self {
        self.block_size = bytes.max(1);
        self
    }
}

/// Writes an XML `.vti` file with the default [`VtiWriteOptions`] (appended raw data).
pub fn write_vti(path: &Path, vol: &Volume) -> Result<(), VtkError> {
    write_vti_with(path, vol, &VtiWriteOptions::default())
}

/// Writes an XML `.vti` file as `opts` says. The frame is stored as `Origin`, `Spacing`
/// (the axis lengths) and `Direction` (the unit axes as columns), with the extent starting
/// at 0.
pub fn write_vti_with(path: &Path, vol: &Volume, opts: &VtiWriteOptions) -> Result<(), VtkError> {
    check_writable(path, vol, ".vti files")?;
    let big = opts.endian.is_big();
    let zlib = opts.zlib && opts.encoding != VtiEncoding::Ascii;
    let put_uint = |out: &mut Vec<u8>, v: u64| {
        if opts.header64 {
            out.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        } else {
            let v = v as u32;
            out.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
    };
    if !opts.header64 && (vol.len() * vol.scalar_type().size()) as u64 > u64::from(u32::MAX) {
        return Err(unsupported(
            path,
            "the data is larger than 4 GiB: use UInt64 headers",
        ));
    }
    // The header and the payload (uncompressed data or the concatenated zlib blocks).
    let (head, payload) = if opts.encoding == VtiEncoding::Ascii {
        (Vec::new(), Vec::new())
    } else {
        let raw = values_to_bytes(&vol.data, big);
        let mut head = Vec::new();
        if zlib {
            let mut body = Vec::new();
            let chunks: Vec<&[u8]> = raw.chunks(opts.block_size).collect();
            put_uint(&mut head, chunks.len() as u64);
            put_uint(&mut head, opts.block_size as u64);
            put_uint(&mut head, (raw.len() % opts.block_size) as u64);
            for c in &chunks {
                let mut z =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                z.write_all(c).map_err(|e| io_err(path, e))?;
                let comp = z.finish().map_err(|e| io_err(path, e))?;
                put_uint(&mut head, comp.len() as u64);
                body.extend_from_slice(&comp);
            }
            (head, body)
        } else {
            put_uint(&mut head, raw.len() as u64);
            (head, raw)
        }
    };
    let s = vol.spacing();
    let dir: Vec<String> = (0..9)
        .map(|k| fnum(vol.axes[k % 3][k / 3] / s[k % 3]))
        .collect();
    let [nx, ny, nz] = vol.dims;
    let extent = format!("0 {} 0 {} 0 {}", nx - 1, ny - 1, nz - 1);
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\"?>\n");
    x.push_str(&format!(
        "<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"{}\" header_type=\"{}\"{}>\n",
        if big { "BigEndian" } else { "LittleEndian" },
        if opts.header64 { "UInt64" } else { "UInt32" },
        if zlib {
            " compressor=\"vtkZLibDataCompressor\""
        } else {
            ""
        }
    ));
    let o = vol.origin;
    x.push_str(&format!(
        "  <ImageData WholeExtent=\"{extent}\" Origin=\"{} {} {}\" Spacing=\"{} {} {}\" Direction=\"{}\">\n",
        fnum(o[0]),
        fnum(o[1]),
        fnum(o[2]),
        fnum(s[0]),
        fnum(s[1]),
        fnum(s[2]),
        dir.join(" ")
    ));
    x.push_str(&format!("    <Piece Extent=\"{extent}\">\n"));
    x.push_str("      <PointData Scalars=\"scalars\">\n");
    let tname = vti_type_name(vol.scalar_type());
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(file);
    let tail =
        "      </PointData>\n      <CellData>\n      </CellData>\n    </Piece>\n  </ImageData>\n";
    let res = (|| -> io::Result<()> {
        match opts.encoding {
            VtiEncoding::Ascii => {
                x.push_str(&format!(
                    "        <DataArray type=\"{tname}\" Name=\"scalars\" NumberOfComponents=\"1\" format=\"ascii\">\n"
                ));
                w.write_all(x.as_bytes())?;
                write_text_values(&mut w, &vol.data, 12)?;
                w.write_all(b"        </DataArray>\n")?;
                w.write_all(tail.as_bytes())?;
                w.write_all(b"</VTKFile>\n")
            }
            VtiEncoding::InlineBase64 => {
                x.push_str(&format!(
                    "        <DataArray type=\"{tname}\" Name=\"scalars\" NumberOfComponents=\"1\" format=\"binary\">\n          "
                ));
                w.write_all(x.as_bytes())?;
                write_b64(&mut w, &head, &payload, zlib)?;
                w.write_all(b"\n        </DataArray>\n")?;
                w.write_all(tail.as_bytes())?;
                w.write_all(b"</VTKFile>\n")
            }
            VtiEncoding::AppendedRaw | VtiEncoding::AppendedBase64 => {
                let b64 = opts.encoding == VtiEncoding::AppendedBase64;
                x.push_str(&format!(
                    "        <DataArray type=\"{tname}\" Name=\"scalars\" NumberOfComponents=\"1\" format=\"appended\" offset=\"0\"/>\n"
                ));
                x.push_str(tail);
                x.push_str(&format!(
                    "  <AppendedData encoding=\"{}\">\n   _",
                    if b64 { "base64" } else { "raw" }
                ));
                w.write_all(x.as_bytes())?;
                if b64 {
                    write_b64(&mut w, &head, &payload, zlib)?;
                } else {
                    w.write_all(&head)?;
                    w.write_all(&payload)?;
                }
                w.write_all(b"\n  </AppendedData>\n</VTKFile>\n")
            }
        }
    })();
    res.and_then(|()| w.flush()).map_err(|e| io_err(path, e))
}

/// Base64 of header and payload: one run when uncompressed, two runs (header, then
/// blocks) when compressed, as VTK writes them.
fn write_b64<W: Write>(w: &mut W, head: &[u8], payload: &[u8], zlib: bool) -> io::Result<()> {
    if zlib {
        w.write_all(base64_encode(head).as_bytes())?;
        w.write_all(base64_encode(payload).as_bytes())
    } else {
        let mut all = Vec::with_capacity(head.len() + payload.len());
        all.extend_from_slice(head);
        all.extend_from_slice(payload);
        w.write_all(base64_encode(&all).as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(s: &str) -> io::Result<Vec<u8>> {
        let mut out = Vec::new();
        Base64Reader::new(s.as_bytes()).read_to_end(&mut out)?;
        Ok(out)
    }

    #[test]
    fn base64_round_trip() {
        for n in 0..20usize {
            let data: Vec<u8> = (0..n).map(|i| (i * 37 + 11) as u8).collect();
            let enc = base64_encode(&data);
            assert_eq!(enc.len(), n.div_ceil(3) * 4);
            assert_eq!(decode(&enc).unwrap(), data);
        }
        assert_eq!(base64_encode(b"Man"), "TWFu");
        assert_eq!(base64_encode(b"Ma"), "TWE=");
        assert_eq!(base64_encode(b"M"), "TQ==");
        // Whitespace and concatenated padded runs.
        assert_eq!(decode(" TQ==\n TWE= TWFu ").unwrap(), b"MMaMan");
        assert!(decode("TW!u").is_err());
        assert!(decode("TWF").is_err());
        assert!(decode("T===").is_err());
        // Stops at '<'.
        assert_eq!(decode("TWFu</DataArray>").unwrap(), b"Man");
    }

    #[test]
    fn xml_scanner() {
        let x = br#"<?xml version="1.0"?>
<!-- comment <b> -->
<VTKFile type="ImageData" a='x &amp; y'>
  <ImageData WholeExtent="0 1 0 1 0 0">
    <Piece><PointData><DataArray Name="n" format="ascii"> 1 2 3 4 </DataArray></PointData></Piece>
  </ImageData>
</VTKFile>
trailing ignored"#;
        let doc = scan_xml(x, Path::new("t.vti")).unwrap();
        let names: Vec<&str> = doc.elements.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(
            names,
            ["VTKFile", "ImageData", "Piece", "PointData", "DataArray"]
        );
        assert_eq!(doc.elements[0].attr("a"), Some("x & y"));
        assert_eq!(doc.elements[4].parent, Some(3));
        assert_eq!(&x[doc.elements[4].text.clone()], b" 1 2 3 4 ");
        for bad in [
            &b"<VTKFile><ImageData></VTKFile>"[..],
            b"<VTKFile a=b>",
            b"<VTKFile a=\"b>",
            b"<Other/>",
            b"<VTKFile>",
            b"<VTKFile><AppendedData>no underscore",
        ] {
            let e = scan_xml(bad, Path::new("t.vti"));
            assert!(e.is_err(), "{}", String::from_utf8_lossy(bad));
            assert!(e.err().unwrap().to_string().contains("t.vti"));
        }
        let doc = scan_xml(
            b"<VTKFile><AppendedData encoding=\"raw\">\n _\x00<\xff",
            Path::new("t"),
        )
        .unwrap();
        assert_eq!(doc.appended, Some((41, "raw".to_string())));
    }

    #[test]
    fn legacy_header_parse() {
        let text = b"# vtk DataFile Version 3.0\n\xfftitle\nASCII\n\nDATASET STRUCTURED_POINTS\nSPACING 1 2 3\nDIMENSIONS 2 1 1\nORIGIN -1 0 0\nPOINT_DATA 2\nSCALARS v float\nLOOKUP_TABLE default\n1.5 nan\n";
        let h = read_legacy_header(&mut &text[..], Path::new("a.vtk")).unwrap();
        assert_eq!(h.dims, [2, 1, 1]);
        assert_eq!(h.spacing, [1.0, 2.0, 3.0]);
        assert_eq!(h.origin, [-1.0, 0.0, 0.0]);
        assert!(!h.binary);
        assert_eq!(h.version, "3.0");
        let v = read_vtk_legacy_from(&text[..], Path::new("a.vtk")).unwrap();
        assert_eq!(v.get(0, 0, 0), 1.5);
        assert!(v.get(1, 0, 0).is_nan());
        assert!(v.check_finite().is_err());
    }
}
