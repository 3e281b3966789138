//! NRRD volumes (<http://teem.sourceforge.net/nrrd/format.html>): a reader for attached
//! (`.nrrd`) and detached (`.nhdr` + data file) headers, and a raw writer.
//!
//! Supported: 3D volumes of every standard scalar type, `raw`, `ascii`/`text`/`txt`,
//! `gzip`/`gz` and `bzip2`/`bz2` encodings (attached or detached), both endians,
//! `line skip`, `byte skip` (including `-1` for raw; for compressed data the skip applies
//! to the decompressed bytes), `spacings`, `space directions`, `space origin`. The world
//! frame is kept exactly as the file states it (an LPS file stays LPS; the space name is
//! recorded in [`NrrdHeader::space`]).
//!
//! Not supported yet (clear [`NrrdError::Unsupported`] errors): the `hex` encoding, the
//! `block` type, dimensions other than 3, and the multi-file `data file` forms (`LIST` and
//! format strings).
//!
//! Before any voxel memory is allocated the reader checks the sizes (at most 2^40 voxels)
//! and that the data file holds enough bytes, so a bogus header on a small file fails fast.
//! Compressed data is decompressed as a stream straight into the typed voxel buffer; at
//! most the declared size plus one byte is decompressed, so a stream that inflates beyond
//! the declared size (a "gzip bomb") stops there with an error. A gzip header that declares
//! more than deflate's maximal expansion (1032:1) of the compressed bytes is rejected before
//! allocating; for bzip2 (whose expansion is not bounded usefully) the buffer grows with the
//! data actually decompressed.
//!
//! ```
//! use blobby::io::nrrd::{read_nrrd, write_nrrd};
//! use blobby::volume::Volume;
//!
//! let dir = std::env::temp_dir().join(format!("blobby-nrrd-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("ramp.nrrd");
//! let vol = Volume::new([4, 3, 2], (0..24u16).collect::<Vec<_>>())
//!     .unwrap()
//!     .with_spacing([0.5, 0.5, 2.0]);
//! write_nrrd(&path, &vol).unwrap();
//! let back = read_nrrd(&path).unwrap();
//! assert_eq!(back, vol);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use crate::limits::open_regular;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::io::raw::{
    Sample, StreamFailure, UNKNOWN_LENGTH_CAPACITY, classify_decoder_error, deflate_can_hold,
    has_more, read_values, shorten, skip_bytes, with_scalar, write_text_values, write_values,
};
use crate::volume::{ScalarType, Volume, VolumeData, VolumeError, det3, fmt_dims};

/// Largest header accepted, in bytes.
pub const MAX_HEADER_BYTES: usize = 1 << 20;

/// Largest voxel count accepted (2^40).
pub const MAX_VOXELS: u64 = crate::io::raw::MAX_VOXELS;

/// Path used in errors from [`parse_header`], which has no file.
const TEXT_PATH: &str = "<header text>";

/// Longest ascii value token accepted.
const MAX_TOKEN: usize = 256;

/// Errors from reading or writing NRRD files. Every message names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum NrrdError {
    /// An I/O error on a file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// A malformed or invalid header line.
    #[error("{}: NRRD header line {line}: {message}", path.display())]
    Header {
        /// The header file (`<header text>` for [`parse_header`]).
        path: PathBuf,
        /// 1-based line number in the header.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A required header field is absent.
    #[error("{}: NRRD header has no '{field}' field{note}", path.display())]
    MissingField {
        /// The header file.
        path: PathBuf,
        /// The missing field.
        field: &'static str,
        /// Why it is required, when that depends on other fields (may be empty).
        note: &'static str,
    },
    /// A valid NRRD feature this reader does not handle (yet).
    #[error("{}{}: {what}", path.display(), at_line(*line))]
    Unsupported {
        /// The header file.
        path: PathBuf,
        /// Header line of the field, when there is one.
        line: Option<usize>,
        /// What is not supported.
        what: String,
    },
    /// The data file holds fewer bytes (raw) or values (ascii) than the header needs.
    #[error(
        "NRRD data in {} is truncated: needs {needed} {unit} for {} {scalar_type}, found {found}",
        path.display(), fmt_dims(*sizes)
    )]
    Truncated {
        /// The data file.
        path: PathBuf,
        /// Bytes or values needed.
        needed: u64,
        /// Bytes or values present.
        found: u64,
        /// `"bytes"` or `"values"`.
        unit: &'static str,
        /// The volume sizes.
        sizes: [usize; 3],
        /// The scalar type.
        scalar_type: ScalarType,
    },
    /// The detached data file cannot be opened.
    #[error(
        "{}: NRRD header line {line}: cannot open data file {}: {source}",
        path.display(), data_path.display()
    )]
    DataFile {
        /// The header file.
        path: PathBuf,
        /// Header line of the `data file` field.
        line: usize,
        /// The data file, resolved against the header's directory.
        data_path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// Invalid data contents (a bad ascii value, a `line skip` past the end).
    #[error("{}: invalid NRRD data: {message}", path.display())]
    Data {
        /// The data file.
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

fn at_line(line: Option<usize>) -> String {
    line.map(|l| format!(": NRRD header line {l}"))
        .unwrap_or_default()
}

/// Byte order of multi-byte raw data (shared with the other volume formats).
pub use crate::volume::Endian;

/// Data encoding named by the `encoding` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Encoding {
    /// Raw binary values.
    Raw,
    /// Whitespace-separated decimal text (`ascii`, `text`, `txt`).
    Ascii,
    /// Hexadecimal bytes (not supported by the reader or writer yet).
    Hex,
    /// Gzip-compressed raw.
    Gzip,
    /// Bzip2-compressed raw.
    Bzip2,
}

impl Encoding {
    /// The canonical NRRD name.
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Raw => "raw",
            Encoding::Ascii => "ascii",
            Encoding::Hex => "hex",
            Encoding::Gzip => "gzip",
            Encoding::Bzip2 => "bzip2",
        }
    }
}

/// The `byte skip` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteSkip {
    /// Skip this many bytes (after `line skip`) before the data.
    Bytes(u64),
    /// `-1`: the data is the last bytes of the file (raw only).
    FromEnd,
}

/// The parsed fields of a NRRD header.
///
/// Per-axis fields are in index-axis order (x fastest). Unknown fields are ignored;
/// `key:=value` pairs are kept in [`NrrdHeader::key_values`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct NrrdHeader {
    /// Format version from the magic line (`NRRD0004` -> 4).
    pub version: u8,
    /// The `type` field.
    pub scalar_type: ScalarType,
    /// The `sizes` field.
    pub sizes: [usize; 3],
    /// The `spacings` field (finite and non-zero; refused together with `space directions`).
    pub spacings: Option<[f64; 3]>,
    /// The `space` field, as written (e.g. `left-posterior-superior`).
    pub space: Option<String>,
    /// The `space dimension` field (or the dimension implied by `space`).
    pub space_dimension: Option<usize>,
    /// The `space directions` field: world step of each index axis.
    pub space_directions: Option<[[f64; 3]; 3]>,
    /// The `space origin` field.
    pub space_origin: Option<[f64; 3]>,
    /// The `space units` field.
    pub space_units: Option<Vec<String>>,
    /// The `endian` field.
    pub endian: Option<Endian>,
    /// The `encoding` field.
    pub encoding: Encoding,
    /// The `line skip` field (0 if absent).
    pub line_skip: u64,
    /// The `byte skip` field (`Bytes(0)` if absent).
    pub byte_skip: ByteSkip,
    /// The `data file` field as written (relative to the header's directory).
    pub data_file: Option<String>,
    /// The `content` field.
    pub content: Option<String>,
    /// The `kinds` field.
    pub kinds: Option<Vec<String>>,
    /// The `centers` (or `centerings`) field.
    pub centers: Option<Vec<String>>,
    /// The `units` field.
    pub units: Option<Vec<String>>,
    /// The `labels` field.
    pub labels: Option<Vec<String>>,
    /// `key:=value` pairs, in file order.
    pub key_values: Vec<(String, String)>,
    encoding_line: usize,
    data_file_line: usize,
    last_line: usize,
}

impl NrrdHeader {
    /// Number of voxels (at most [`MAX_VOXELS`]).
    pub fn voxel_count(&self) -> u64 {
        self.sizes.iter().map(|&s| s as u64).product()
    }

    /// Bytes of raw data the header describes.
    pub fn data_bytes(&self) -> u64 {
        self.voxel_count() * self.scalar_type.size() as u64
    }

    /// World step of each index axis: `space directions` if present, else the diagonal of
    /// `spacings` (unknown spacings read as 1), else identity.
    pub fn axes(&self) -> [[f64; 3]; 3] {
        if let Some(d) = self.space_directions {
            return d;
        }
        let s = self
            .spacings
            .unwrap_or([1.0; 3])
            .map(|x| if x.is_nan() { 1.0 } else { x });
        [[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]]
    }

    /// World position of voxel `(0, 0, 0)`: `space origin`, or 0.
    pub fn origin(&self) -> [f64; 3] {
        self.space_origin.unwrap_or([0.0; 3])
    }
}

/// Parses header text (from the magic line up to the first blank line or the end of the
/// text). Errors name the path `<header text>`.
pub fn parse_header(text: &str) -> Result<NrrdHeader, NrrdError> {
    parse_header_text(text, Path::new(TEXT_PATH))
}

/// Reads and parses the header of a NRRD file (`.nrrd` or `.nhdr`) without its data.
pub fn read_header(path: &Path) -> Result<NrrdHeader, NrrdError> {
    let file = open_regular(path).map_err(|e| io_err(path, e))?;
    let mut reader = BufReader::new(file);
    let (text, _) = read_header_lines(&mut reader, path)?;
    parse_header_text(&text, path)
}

/// Reads a 3D NRRD volume, keeping the stored scalar type.
///
/// A detached header's `data file` is resolved against the header's directory. The frame
/// comes from `space directions` (else `spacings`, else unit spacing) and `space origin`
/// (else 0).
pub fn read_nrrd(path: &Path) -> Result<Volume, NrrdError> {
    let file = open_regular(path).map_err(|e| io_err(path, e))?;
    let mut reader = BufReader::new(file);
    let (text, ended_by_blank) = read_header_lines(&mut reader, path)?;
    let header = parse_header_text(&text, path)?;
    match header.encoding {
        Encoding::Raw | Encoding::Ascii | Encoding::Gzip | Encoding::Bzip2 => {}
        other => {
            return Err(NrrdError::Unsupported {
                path: path.to_path_buf(),
                line: Some(header.encoding_line),
                what: format!(
                    "encoding '{}' is not supported yet (supported: raw, ascii, gzip, bzip2)",
                    other.name()
                ),
            });
        }
    }
    let data = match &header.data_file {
        Some(name) => {
            let data_path = crate::limits::confined_path(path, name)
                .map_err(|e| header_err(path, header.data_file_line, format!("data file {e}")))?;
            let file = open_regular(&data_path).map_err(|source| NrrdError::DataFile {
                path: path.to_path_buf(),
                line: header.data_file_line,
                data_path: data_path.clone(),
                source,
            })?;
            read_data(BufReader::new(file), &data_path, &header)?
        }
        None => {
            if !ended_by_blank {
                return Err(header_err(
                    path,
                    header.last_line,
                    "the header ends at the end of the file without a blank line and has no \
                     'data file' field, so there is no data",
                ));
            }
            read_data(reader, path, &header)?
        }
    };
    let volume = Volume::new(header.sizes, data).map_err(|source| NrrdError::Volume {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(volume.with_axes(header.axes()).with_origin(header.origin()))
}

/// Options for the NRRD writers: data encoding and byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NrrdWriteOptions {
    encoding: Encoding,
    endian: Endian,
}

impl Default for NrrdWriteOptions {
    fn default() -> Self {
        NrrdWriteOptions {
            encoding: Encoding::Raw,
            endian: Endian::Little,
        }
    }
}

impl NrrdWriteOptions {
    /// Raw little-endian data (the default).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the data encoding: [`Encoding::Raw`], [`Encoding::Ascii`], [`Encoding::Gzip`]
    /// or [`Encoding::Bzip2`] ([`Encoding::Hex`] is refused by the writers).
    pub fn encoding(mut self, encoding: Encoding) -> Self {
        self.encoding = encoding;
        self
    }

    /// Sets the byte order of multi-byte binary values.
    pub fn endian(mut self, endian: Endian) -> Self {
        self.endian = endian;
        self
    }
}

/// Writes a NRRD file with an attached header and raw little-endian data, the frame as
/// `space directions` and `space origin` in `space: 3D-right-handed`.
pub fn write_nrrd(path: &Path, vol: &Volume) -> Result<(), NrrdError> {
    write_nrrd_with(path, vol, &NrrdWriteOptions::default())
}

/// Writes a NRRD file with an attached header and the data encoded as `opts` says.
pub fn write_nrrd_with(
    path: &Path,
    vol: &Volume,
    opts: &NrrdWriteOptions,
) -> Result<(), NrrdError> {
    check_writable(path, vol, opts)?;
    let header = header_text(vol, None, opts);
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(file);
    w.write_all(header.as_bytes())
        .and_then(|()| w.write_all(b"\n"))
        .and_then(|()| write_encoded_data(&mut w, &vol.data, opts))
        .and_then(|()| w.flush())
        .map_err(|e| io_err(path, e))
}

/// Writes a detached header at `nhdr_path` and the raw little-endian data at `raw_path`.
///
/// The header's `data file` is the bare file name when both files are in the same
/// directory, else the data file's absolute path.
pub fn write_nrrd_detached(
    nhdr_path: &Path,
    raw_path: &Path,
    vol: &Volume,
) -> Result<(), NrrdError> {
    write_nrrd_detached_with(nhdr_path, raw_path, vol, &NrrdWriteOptions::default())
}

/// Writes a detached header at `nhdr_path` and the data, encoded as `opts` says, at
/// `data_path` (see [`write_nrrd_detached`]).
pub fn write_nrrd_detached_with(
    nhdr_path: &Path,
    data_path: &Path,
    vol: &Volume,
    opts: &NrrdWriteOptions,
) -> Result<(), NrrdError> {
    check_writable(nhdr_path, vol, opts)?;
    let name = data_file_name(nhdr_path, data_path)?;
    let file = File::create(data_path).map_err(|e| io_err(data_path, e))?;
    let mut w = BufWriter::new(file);
    write_encoded_data(&mut w, &vol.data, opts)
        .and_then(|()| w.flush())
        .map_err(|e| io_err(data_path, e))?;
    let header = header_text(vol, Some(&name), opts);
    std::fs::write(nhdr_path, header).map_err(|e| io_err(nhdr_path, e))
}

// ---------------------------------------------------------------------------------------
// Header reading and parsing
// ---------------------------------------------------------------------------------------

fn io_err(path: &Path, source: io::Error) -> NrrdError {
    NrrdError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn header_err(path: &Path, line: usize, message: impl Into<String>) -> NrrdError {
    NrrdError::Header {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// Reads header lines up to a blank line (`true`) or the end of the file (`false`),
/// checking size, magic prefix and UTF-8. The returned text has one line per header line
/// (so line numbers match) and no blank line.
fn read_header_lines<R: BufRead>(r: &mut R, path: &Path) -> Result<(String, bool), NrrdError> {
    let mut text = String::new();
    let mut total = 0usize;
    let mut buf = Vec::new();
    let mut n = 0usize;
    loop {
        buf.clear();
        n += 1;
        let limit = (MAX_HEADER_BYTES - total) as u64 + 1;
        let got = r
            .by_ref()
            .take(limit)
            .read_until(b'\n', &mut buf)
            .map_err(|e| io_err(path, e))?;
        if got == 0 {
            if n == 1 {
                return Err(header_err(
                    path,
                    1,
                    "the file is empty (expected a NRRD header)",
                ));
            }
            return Ok((text, false));
        }
        if n == 1 && !buf.starts_with(b"NRRD") {
            return Err(header_err(
                path,
                1,
                "not a NRRD file: it does not start with the magic 'NRRD000X'",
            ));
        }
        total += got;
        if total > MAX_HEADER_BYTES {
            return Err(header_err(
                path,
                n,
                format!(
                    "the header is longer than {} bytes without a blank line ending it",
                    MAX_HEADER_BYTES
                ),
            ));
        }
        let had_newline = buf.last() == Some(&b'\n');
        if had_newline {
            buf.pop();
        }
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
        let line =
            std::str::from_utf8(&buf).map_err(|_| header_err(path, n, "not valid UTF-8 text"))?;
        if line.is_empty() && had_newline {
            return Ok((text, true));
        }
        text.push_str(line);
        text.push('\n');
        if !had_newline {
            return Ok((text, false));
        }
    }
}

/// A known field: canonical name, header line, value (trimmed).
struct Field<'a> {
    name: &'static str,
    line: usize,
    value: &'a str,
}

/// Canonical name of a known field (lower-cased input), or `None` for fields this reader
/// ignores.
fn canonical_field(key: &str) -> Option<&'static str> {
    Some(match key {
        "type" => "type",
        "dimension" => "dimension",
        "sizes" => "sizes",
        "spacings" => "spacings",
        "space" => "space",
        "space dimension" => "space dimension",
        "space directions" => "space directions",
        "space origin" => "space origin",
        "space units" => "space units",
        "endian" => "endian",
        "encoding" => "encoding",
        "line skip" | "lineskip" => "line skip",
        "byte skip" | "byteskip" => "byte skip",
        "data file" | "datafile" => "data file",
        "content" => "content",
        "kinds" => "kinds",
        "centers" | "centerings" => "centers",
        "units" => "units",
        "labels" => "labels",
        _ => return None,
    })
}

/// Scalar type from a NRRD `type` value (whitespace-normalised, lower case).
fn parse_type(value: &str) -> Option<ScalarType> {
    let v = value
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_ascii_lowercase();
    Some(match v.as_str() {
        "signed char" | "int8" | "int8_t" => ScalarType::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => ScalarType::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            ScalarType::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            ScalarType::U16
        }
        "int" | "signed int" | "int32" | "int32_t" => ScalarType::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => ScalarType::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => ScalarType::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            ScalarType::U64
        }
        "float" => ScalarType::F32,
        "double" => ScalarType::F64,
        _ => return None,
    })
}

/// The NRRD `type` name written for a scalar type.
fn nrrd_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
        other => other.name(),
    }
}

/// Dimension of a named space (case-insensitive), or `None` if unknown.
fn space_dim(name: &str) -> Option<usize> {
    let n = name.to_ascii_lowercase();
    Some(match n.as_str() {
        "right-anterior-superior"
        | "ras"
        | "left-anterior-superior"
        | "las"
        | "left-posterior-superior"
        | "lps"
        | "scanner-xyz"
        | "3d-right-handed"
        | "3d-left-handed" => 3,
        "right-anterior-superior-time"
        | "rast"
        | "left-anterior-superior-time"
        | "last"
        | "left-posterior-superior-time"
        | "lpst"
        | "scanner-xyz-time"
        | "3d-right-handed-time"
        | "3d-left-handed-time" => 4,
        _ => return None,
    })
}

/// Parses `(a,b,c) (d,e,f) none ...` into vectors (`None` for `none`).
fn parse_vectors(s: &str) -> Result<Vec<Option<Vec<f64>>>, String> {
    let mut out = Vec::new();
    let mut rest = s.trim_start();
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("none") {
            out.push(None);
            rest = r.trim_start();
            continue;
        }
        let Some(r) = rest.strip_prefix('(') else {
            return Err(format!("expected '(' or 'none' at '{}'", shorten(rest)));
        };
        let Some(close) = r.find(')') else {
            return Err(format!("missing ')' after '({}'", shorten(r)));
        };
        let comps = r[..close]
            .split(',')
            .map(|c| {
                let c = c.trim();
                c.parse::<f64>()
                    .map_err(|_| format!("'{}' is not a number", shorten(c)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        out.push(Some(comps));
        rest = r[close + 1..].trim_start();
    }
    Ok(out)
}

/// Parses `"a" "b c" ...` (backslash escapes `\"` and `\\`); a value without any quote is
/// split on whitespace.
fn parse_quoted(s: &str) -> Result<Vec<String>, String> {
    if !s.contains('"') {
        return Ok(s.split_whitespace().map(str::to_string).collect());
    }
    let mut out = Vec::new();
    let mut chars = s.chars();
    loop {
        let c = loop {
            match chars.next() {
                Some(c) if c.is_whitespace() => continue,
                other => break other,
            }
        };
        match c {
            None => return Ok(out),
            Some('"') => {
                let mut item = String::new();
                loop {
                    match chars.next() {
                        None => return Err("unterminated quoted string".to_string()),
                        Some('"') => break,
                        Some('\\') => match chars.next() {
                            Some(e) => item.push(e),
                            None => return Err("unterminated quoted string".to_string()),
                        },
                        Some(c) => item.push(c),
                    }
                }
                out.push(item);
            }
            Some(c) => return Err(format!("expected a quoted string, found '{c}'")),
        }
    }
}

/// Whether a `data file` value uses a multi-file form (`LIST`, or `FORMAT MIN MAX STEP
/// [SUBDIM]`).
fn is_multi_file(value: &str) -> bool {
    let tokens: Vec<&str> = value.split_whitespace().collect();
    if tokens.first() == Some(&"LIST") {
        return true;
    }
    (4..=5).contains(&tokens.len())
        && tokens[0].contains('%')
        && tokens[1..].iter().all(|t| t.parse::<i64>().is_ok())
}

fn parse_header_text(text: &str, path: &Path) -> Result<NrrdHeader, NrrdError> {
    let herr = |line: usize, msg: String| header_err(path, line, msg);
    let unsupported = |line: usize, what: String| NrrdError::Unsupported {
        path: path.to_path_buf(),
        line: Some(line),
        what,
    };
    let missing = |field: &'static str, note: &'static str| NrrdError::MissingField {
        path: path.to_path_buf(),
        field,
        note,
    };

    let mut lines = text
        .split('\n')
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .enumerate()
        .map(|(i, l)| (i + 1, l));
    let magic = lines.next().map(|(_, l)| l.trim_end()).unwrap_or("");
    if magic.is_empty() {
        return Err(herr(
            1,
            "empty header: expected the magic line 'NRRD000X'".to_string(),
        ));
    }
    let version = magic
        .strip_prefix("NRRD000")
        .and_then(|v| v.parse::<u8>().ok())
        .filter(|v| (1..=5).contains(v) && magic.len() == 8)
        .ok_or_else(|| {
            herr(
                1,
                format!(
                    "not a NRRD file: expected the magic 'NRRD0001' to 'NRRD0005', found '{}'",
                    shorten(magic)
                ),
            )
        })?;

    let mut fields: Vec<Field<'_>> = Vec::new();
    let mut key_values = Vec::new();
    let mut last_line = 1;
    for (n, line) in lines {
        if line.is_empty() {
            break;
        }
        last_line = n;
        if line.starts_with('#') {
            continue;
        }
        let malformed = || {
            herr(
                n,
                format!(
                    "malformed line '{}': expected 'field: value', 'key:=value' or a '#' comment",
                    shorten(line)
                ),
            )
        };
        let Some(colon) = line.find(':') else {
            return Err(malformed());
        };
        let rest = &line[colon + 1..];
        if let Some(value) = rest.strip_prefix('=') {
            key_values.push((line[..colon].to_string(), value.to_string()));
            continue;
        }
        let key = line[..colon].trim().to_ascii_lowercase();
        if key.is_empty() {
            return Err(malformed());
        }
        let Some(name) = canonical_field(&key) else {
            continue; // Unknown fields are allowed and ignored.
        };
        if let Some(prev) = fields.iter().find(|f| f.name == name) {
            return Err(herr(
                n,
                format!("field '{name}' appears twice (first on line {})", prev.line),
            ));
        }
        fields.push(Field {
            name,
            line: n,
            value: rest.trim(),
        });
        if name == "data file" && rest.split_whitespace().next() == Some("LIST") {
            // The remaining lines are data file names, not fields.
            break;
        }
    }
    let field = |name: &str| fields.iter().find(|f| f.name == name);

    // dimension
    let f = field("dimension").ok_or_else(|| missing("dimension", ""))?;
    let dimension: usize = f.value.parse().map_err(|_| {
        herr(
            f.line,
            format!("dimension '{}' is not an integer", shorten(f.value)),
        )
    })?;
    if dimension != 3 {
        return Err(unsupported(
            f.line,
            format!("dimension {dimension} is not supported (only 3-dimensional volumes are)"),
        ));
    }

    // type
    let f = field("type").ok_or_else(|| missing("type", ""))?;
    let scalar_type = match parse_type(f.value) {
        Some(t) => t,
        None if f.value.eq_ignore_ascii_case("block") => {
            return Err(unsupported(
                f.line,
                "type 'block' is not supported (only scalar types are)".to_string(),
            ));
        }
        None => {
            return Err(herr(f.line, format!("unknown type '{}'", shorten(f.value))));
        }
    };

    // sizes
    let f = field("sizes").ok_or_else(|| missing("sizes", ""))?;
    let tokens: Vec<&str> = f.value.split_whitespace().collect();
    if tokens.len() != dimension {
        return Err(herr(
            f.line,
            format!(
                "sizes has {} values, dimension is {dimension}",
                tokens.len()
            ),
        ));
    }
    let mut sizes = [0usize; 3];
    for (a, t) in tokens.iter().enumerate() {
        let s: usize = t
            .parse()
            .map_err(|_| herr(f.line, format!("size '{}' is not an integer", shorten(t))))?;
        if s == 0 {
            return Err(herr(f.line, format!("size of axis {a} is 0")));
        }
        sizes[a] = s;
    }
    let count = sizes
        .iter()
        .try_fold(1u64, |acc, &s| acc.checked_mul(u64::try_from(s).ok()?));
    if count.is_none_or(|c| c > MAX_VOXELS) {
        let count = count.map_or_else(|| "more than 2^64".to_string(), |c| c.to_string());
        return Err(herr(
            f.line,
            format!(
                "sizes {} give {count} voxels, more than the limit of 2^40",
                fmt_dims(sizes)
            ),
        ));
    }

    // encoding
    let f = field("encoding").ok_or_else(|| missing("encoding", ""))?;
    let encoding_line = f.line;
    let encoding = match f.value.to_ascii_lowercase().as_str() {
        "raw" => Encoding::Raw,
        "ascii" | "text" | "txt" => Encoding::Ascii,
        "hex" => Encoding::Hex,
        "gzip" | "gz" => Encoding::Gzip,
        "bzip2" | "bz2" => Encoding::Bzip2,
        _ => {
            return Err(unsupported(
                f.line,
                format!("unknown encoding '{}'", shorten(f.value)),
            ));
        }
    };

    // endian
    let endian = match field("endian") {
        None => None,
        Some(f) => Some(match f.value.to_ascii_lowercase().as_str() {
            "little" => Endian::Little,
            "big" => Endian::Big,
            _ => {
                return Err(herr(
                    f.line,
                    format!(
                        "endian '{}' is neither 'little' nor 'big'",
                        shorten(f.value)
                    ),
                ));
            }
        }),
    };
    if endian.is_none() && scalar_type.size() > 1 && encoding != Encoding::Ascii {
        return Err(missing(
            "endian",
            " (required for multi-byte types in binary encodings)",
        ));
    }

    // space / space dimension
    let space = field("space").map(|f| f.value.to_string());
    let mut space_dimension = None;
    if let Some(f) = field("space") {
        let d = space_dim(f.value)
            .ok_or_else(|| herr(f.line, format!("unknown space '{}'", shorten(f.value))))?;
        if d != 3 {
            return Err(unsupported(
                f.line,
                format!(
                    "space '{}' has {d} dimensions (only 3 are supported)",
                    f.value
                ),
            ));
        }
        space_dimension = Some(d);
    }
    if let Some(f) = field("space dimension") {
        let d: usize = f.value.parse().map_err(|_| {
            herr(
                f.line,
                format!("space dimension '{}' is not an integer", shorten(f.value)),
            )
        })?;
        if d != 3 {
            return Err(unsupported(
                f.line,
                format!("space dimension {d} is not supported (only 3 is)"),
            ));
        }
        space_dimension = Some(d);
    }

    // space directions
    let space_directions = match field("space directions") {
        None => None,
        Some(f) => {
            let vecs = parse_vectors(f.value).map_err(|m| herr(f.line, m))?;
            if vecs.len() != dimension {
                return Err(herr(
                    f.line,
                    format!(
                        "space directions has {} entries, dimension is {dimension}",
                        vecs.len()
                    ),
                ));
            }
            let mut dirs = [[0.0; 3]; 3];
            for (a, v) in vecs.into_iter().enumerate() {
                let Some(v) = v else {
                    return Err(herr(
                        f.line,
                        format!(
                            "axis {a} has space direction 'none': every axis of a 3D volume \
                             must be spatial"
                        ),
                    ));
                };
                if v.len() != 3 {
                    return Err(herr(
                        f.line,
                        format!(
                            "space direction of axis {a} has {} components, not 3",
                            v.len()
                        ),
                    ));
                }
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(herr(
                        f.line,
                        format!("space direction of axis {a} is not finite"),
                    ));
                }
                dirs[a] = [v[0], v[1], v[2]];
            }
            if det3(dirs) == 0.0 {
                return Err(herr(
                    f.line,
                    "space directions are degenerate (determinant 0)".to_string(),
                ));
            }
            Some(dirs)
        }
    };

    // space origin
    let space_origin = match field("space origin") {
        None => None,
        Some(f) => {
            let vecs = parse_vectors(f.value).map_err(|m| herr(f.line, m))?;
            match vecs.as_slice() {
                [Some(v)] if v.len() == 3 && v.iter().all(|x| x.is_finite()) => {
                    Some([v[0], v[1], v[2]])
                }
                _ => {
                    return Err(herr(
                        f.line,
                        format!(
                            "space origin '{}' is not one finite vector '(x,y,z)'",
                            shorten(f.value)
                        ),
                    ));
                }
            }
        }
    };

    // spacings
    let spacings = match field("spacings") {
        None => None,
        Some(f) if space_directions.is_some() => {
            return Err(herr(
                f.line,
                "spacings and space directions are both given; the NRRD format allows only \
                 one (space directions hold the spacing)"
                    .to_string(),
            ));
        }
        Some(f) => {
            let tokens: Vec<&str> = f.value.split_whitespace().collect();
            if tokens.len() != dimension {
                return Err(herr(
                    f.line,
                    format!(
                        "spacings has {} values, dimension is {dimension}",
                        tokens.len()
                    ),
                ));
            }
            let mut s = [0.0; 3];
            for (a, t) in tokens.iter().enumerate() {
                let v: f64 = t.parse().map_err(|_| {
                    herr(f.line, format!("spacing '{}' is not a number", shorten(t)))
                })?;
                if !v.is_finite() || v == 0.0 {
                    return Err(herr(
                        f.line,
                        format!(
                            "spacing of axis {a} is {v} (a volume to mesh needs a finite, \
                             non-zero spacing on every axis)"
                        ),
                    ));
                }
                s[a] = v;
            }
            Some(s)
        }
    };

    // skips
    let line_skip = match field("line skip") {
        None => 0,
        Some(f) => f.value.parse::<u64>().map_err(|_| {
            herr(
                f.line,
                format!(
                    "line skip '{}' is not a non-negative integer",
                    shorten(f.value)
                ),
            )
        })?,
    };
    let byte_skip = match field("byte skip") {
        None => ByteSkip::Bytes(0),
        Some(f) => match f.value.parse::<i64>() {
            Ok(-1) => {
                if encoding != Encoding::Raw {
                    return Err(herr(
                        f.line,
                        format!(
                            "byte skip -1 is only allowed with raw encoding, not {}",
                            encoding.name()
                        ),
                    ));
                }
                ByteSkip::FromEnd
            }
            Ok(n) if n >= 0 => ByteSkip::Bytes(n as u64),
            _ => {
                return Err(herr(
                    f.line,
                    format!(
                        "byte skip '{}' is not -1 or a non-negative integer",
                        shorten(f.value)
                    ),
                ));
            }
        },
    };

    // data file
    let (data_file, data_file_line) = match field("data file") {
        None => (None, 0),
        Some(f) => {
            if f.value.is_empty() {
                return Err(herr(f.line, "data file is empty".to_string()));
            }
            if is_multi_file(f.value) {
                return Err(unsupported(
                    f.line,
                    format!(
                        "multi-file data ('data file: {}') is not supported (only one data file)",
                        shorten(f.value)
                    ),
                ));
            }
            (Some(f.value.to_string()), f.line)
        }
    };

    // Per-axis string lists.
    let per_axis = |name: &'static str, quoted: bool| -> Result<Option<Vec<String>>, NrrdError> {
        let Some(f) = field(name) else {
            return Ok(None);
        };
        let items = if quoted {
            parse_quoted(f.value).map_err(|m| herr(f.line, m))?
        } else {
            f.value.split_whitespace().map(str::to_string).collect()
        };
        if items.len() != dimension {
            return Err(herr(
                f.line,
                format!(
                    "{name} has {} entries, dimension is {dimension}",
                    items.len()
                ),
            ));
        }
        Ok(Some(items))
    };
    let kinds = per_axis("kinds", false)?;
    let centers = per_axis("centers", false)?;
    let units = per_axis("units", true)?;
    let labels = per_axis("labels", true)?;
    let space_units = match field("space units") {
        None => None,
        Some(f) => Some(parse_quoted(f.value).map_err(|m| herr(f.line, m))?),
    };
    let content = field("content").map(|f| f.value.to_string());

    Ok(NrrdHeader {
        version,
        scalar_type,
        sizes,
        spacings,
        space,
        space_dimension,
        space_directions,
        space_origin,
        space_units,
        endian,
        encoding,
        line_skip,
        byte_skip,
        data_file,
        content,
        kinds,
        centers,
        units,
        labels,
        key_values,
        encoding_line,
        data_file_line,
        last_line,
    })
}

// ---------------------------------------------------------------------------------------
// Data reading
// ---------------------------------------------------------------------------------------

/// Skips `n` lines; returns how many were skipped (fewer at end of file).
fn skip_lines<R: BufRead>(r: &mut R, n: u64) -> io::Result<u64> {
    for done in 0..n {
        loop {
            let buf = r.fill_buf()?;
            if buf.is_empty() {
                return Ok(done);
            }
            match buf.iter().position(|&b| b == b'\n') {
                Some(p) => {
                    r.consume(p + 1);
                    break;
                }
                None => {
                    let len = buf.len();
                    r.consume(len);
                }
            }
        }
    }
    Ok(n)
}

fn read_data(mut r: BufReader<File>, path: &Path, h: &NrrdHeader) -> Result<VolumeData, NrrdError> {
    let ioe = |e| io_err(path, e);
    let file_len = r.get_ref().metadata().map_err(ioe)?.len();
    let count = h.voxel_count();
    let truncated = |needed: u64, found: u64, unit: &'static str| NrrdError::Truncated {
        path: path.to_path_buf(),
        needed,
        found,
        unit,
        sizes: h.sizes,
        scalar_type: h.scalar_type,
    };
    let too_big = || NrrdError::Data {
        path: path.to_path_buf(),
        message: format!(
            "{} voxels do not fit in memory on this platform",
            fmt_dims(h.sizes)
        ),
    };

    let skipped = skip_lines(&mut r, h.line_skip).map_err(ioe)?;
    if skipped < h.line_skip {
        return Err(NrrdError::Data {
            path: path.to_path_buf(),
            message: format!(
                "line skip {} runs past the end of the file (only {skipped} lines)",
                h.line_skip
            ),
        });
    }
    let pos = r.stream_position().map_err(ioe)?;
    let avail = file_len.saturating_sub(pos);

    match h.encoding {
        Encoding::Ascii => {
            let skip = match h.byte_skip {
                ByteSkip::Bytes(n) => n,
                ByteSkip::FromEnd => 0, // rejected by the header parser
            };
            if skip > avail {
                return Err(truncated(count, 0, "values"));
            }
            r.seek_relative(skip as i64).map_err(ioe)?;
            let n = usize::try_from(count).map_err(|_| too_big())?;
            // Each value takes at least one byte: cap the initial allocation by file size.
            let cap = usize::try_from(avail - skip).unwrap_or(usize::MAX).min(n);
            with_scalar!(h.scalar_type, T => {
                let v = read_ascii::<T, _>(&mut r, n, cap, path, h)?;
                Ok(T::wrap(v))
            })
        }
        Encoding::Gzip | Encoding::Bzip2 => read_compressed(r, path, h, avail),
        _ => {
            let needed = h.data_bytes();
            match h.byte_skip {
                ByteSkip::Bytes(skip) => {
                    let found = avail.saturating_sub(skip);
                    if found < needed {
                        return Err(truncated(needed, found, "bytes"));
                    }
                    // skip <= avail <= file length, so it fits in i64.
                    r.seek_relative(skip as i64).map_err(ioe)?;
                }
                ByteSkip::FromEnd => {
                    if avail < needed {
                        return Err(truncated(needed, avail, "bytes"));
                    }
                    r.seek(SeekFrom::Start(file_len - needed)).map_err(ioe)?;
                }
            }
            let n = usize::try_from(count).map_err(|_| too_big())?;
            let big = h.endian == Some(Endian::Big);
            // The declared size was checked against the file length: allocate it at once.
            read_values(&mut r, h.scalar_type, n, big, n).map_err(|f| {
                if f.error.kind() == io::ErrorKind::UnexpectedEof {
                    truncated(needed, f.bytes, "bytes")
                } else {
                    ioe(f.error)
                }
            })
        }
    }
}

/// Reads gzip or bzip2 data (`avail` compressed bytes left in the file): exactly the
/// declared size, decompressing at most one byte more to check that the stream ends there.
fn read_compressed<R: Read>(
    r: R,
    path: &Path,
    h: &NrrdHeader,
    avail: u64,
) -> Result<VolumeData, NrrdError> {
    let gzip = h.encoding == Encoding::Gzip;
    let codec = if gzip { "gzip" } else { "bzip2" };
    let skip = match h.byte_skip {
        ByteSkip::Bytes(n) => n,
        ByteSkip::FromEnd => 0, // rejected by the header parser
    };
    let data_bytes = h.data_bytes();
    let declared = format!("{} {}", fmt_dims(h.sizes), h.scalar_type);
    let data_err = |message: String| NrrdError::Data {
        path: path.to_path_buf(),
        message,
    };
    let needed = data_bytes.saturating_add(skip);
    if gzip && !deflate_can_hold(needed, avail) {
        return Err(data_err(format!(
            "the header declares {needed} bytes ({declared}) but the file holds only {avail} \
             bytes of gzip data, which cannot expand beyond about 1032:1"
        )));
    }
    let count = usize::try_from(h.voxel_count()).map_err(|_| {
        data_err(format!(
            "{} voxels do not fit in memory on this platform",
            fmt_dims(h.sizes)
        ))
    })?;
    // Gzip: the declared size is bounded by the compressed size (checked above), so the
    // whole buffer is allocated at once. Bzip2: grow with the data actually decompressed.
    let cap = if gzip {
        count
    } else {
        count.min(UNKNOWN_LENGTH_CAPACITY / h.scalar_type.size())
    };
    let mut dec: Box<dyn Read> = if gzip {
        Box::new(flate2::read::GzDecoder::new(r))
    } else {
        Box::new(bzip2::read::BzDecoder::new(r))
    };
    let stream_err = |e: io::Error, found: u64| match classify_decoder_error(&e) {
        StreamFailure::Corrupt => data_err(format!("corrupt {codec} data: {e}")),
        StreamFailure::Truncated => NrrdError::Truncated {
            path: path.to_path_buf(),
            needed,
            found,
            unit: "decompressed bytes",
            sizes: h.sizes,
            scalar_type: h.scalar_type,
        },
        StreamFailure::Io => io_err(path, e),
    };
    let skipped = skip_bytes(&mut dec, skip).map_err(|e| stream_err(e, 0))?;
    if skipped < skip {
        return Err(stream_err(io::ErrorKind::UnexpectedEof.into(), skipped));
    }
    let big = h.endian == Some(Endian::Big);
    let data = read_values(&mut dec, h.scalar_type, count, big, cap)
        .map_err(|f| stream_err(f.error, skip + f.bytes))?;
    match has_more(&mut dec) {
        Ok(false) => Ok(data),
        Ok(true) => Err(data_err(format!(
            "decompressed data is larger than the declared {declared} ({data_bytes} bytes{})",
            if skip > 0 {
                format!(" after a byte skip of {skip}")
            } else {
                String::new()
            }
        ))),
        Err(e) => match classify_decoder_error(&e) {
            StreamFailure::Io => Err(io_err(path, e)),
            _ => Err(data_err(format!(
                "corrupt {codec} data after the last voxel (bad end of stream or checksum): {e}"
            ))),
        },
    }
}

/// Reads exactly `count` raw values (the read behind [`read_data`]); on error also returns
/// how many bytes were read.
#[cfg(test)]
fn read_raw<T: Sample, R: Read>(
    r: &mut R,
    count: usize,
    big: bool,
) -> Result<Vec<T>, (io::Error, u64)> {
    crate::io::raw::read_vec(r, count, big, count).map_err(|f| (f.error, f.bytes))
}

/// Reads `count` whitespace- or comma-separated values.
fn read_ascii<T: Sample, R: BufRead>(
    r: &mut R,
    count: usize,
    cap: usize,
    path: &Path,
    h: &NrrdHeader,
) -> Result<Vec<T>, NrrdError> {
    let mut out: Vec<T> = Vec::with_capacity(cap);
    let mut tok: Vec<u8> = Vec::with_capacity(64);
    let bad = |index: usize, tok: &[u8]| NrrdError::Data {
        path: path.to_path_buf(),
        message: format!(
            "ascii value {} ('{}') is not a valid {}",
            index + 1,
            shorten(&String::from_utf8_lossy(tok)),
            h.scalar_type
        ),
    };
    let push = |out: &mut Vec<T>, tok: &mut Vec<u8>| -> Result<(), NrrdError> {
        let v = std::str::from_utf8(tok)
            .ok()
            .and_then(T::parse_text)
            .ok_or_else(|| bad(out.len(), tok))?;
        out.push(v);
        tok.clear();
        Ok(())
    };
    while out.len() < count {
        let buf = r.fill_buf().map_err(|e| io_err(path, e))?;
        if buf.is_empty() {
            if !tok.is_empty() {
                push(&mut out, &mut tok)?;
            }
            break;
        }
        let mut used = 0;
        for &b in buf {
            used += 1;
            if b.is_ascii_whitespace() || b == b',' {
                if !tok.is_empty() {
                    push(&mut out, &mut tok)?;
                    if out.len() == count {
                        break;
                    }
                }
            } else {
                tok.push(b);
                if tok.len() > MAX_TOKEN {
                    return Err(NrrdError::Data {
                        path: path.to_path_buf(),
                        message: format!(
                            "ascii value {} is longer than {MAX_TOKEN} characters",
                            out.len() + 1
                        ),
                    });
                }
            }
        }
        r.consume(used);
    }
    if out.len() < count {
        return Err(NrrdError::Truncated {
            path: path.to_path_buf(),
            needed: count as u64,
            found: out.len() as u64,
            unit: "values",
            sizes: h.sizes,
            scalar_type: h.scalar_type,
        });
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

fn check_writable(path: &Path, vol: &Volume, opts: &NrrdWriteOptions) -> Result<(), NrrdError> {
    vol.validate()
        .and_then(|()| vol.check_geometry())
        .map_err(|source| NrrdError::Volume {
            path: path.to_path_buf(),
            source,
        })?;
    if vol.is_rescaled() {
        return Err(NrrdError::Unsupported {
            path: path.to_path_buf(),
            line: None,
            what: crate::io::raw::rescale_message(vol, "NRRD files"),
        });
    }
    if opts.encoding == Encoding::Hex {
        return Err(NrrdError::Unsupported {
            path: path.to_path_buf(),
            line: None,
            what: "the writer does not support the hex encoding".to_string(),
        });
    }
    Ok(())
}

/// `(x,y,z)` with round-trip float formatting.
fn fmt_vec(v: [f64; 3]) -> String {
    format!("({:?},{:?},{:?})", v[0], v[1], v[2])
}

fn header_text(vol: &Volume, data_file: Option<&str>, opts: &NrrdWriteOptions) -> String {
    let t = vol.scalar_type();
    let mut h = String::new();
    h.push_str("NRRD0004\n");
    h.push_str("# Complete NRRD file format specification at:\n");
    h.push_str("# http://teem.sourceforge.net/nrrd/format.html\n");
    h.push_str(&format!("type: {}\n", nrrd_type_name(t)));
    h.push_str("dimension: 3\n");
    h.push_str("space: 3D-right-handed\n");
    let [nx, ny, nz] = vol.dims;
    h.push_str(&format!("sizes: {nx} {ny} {nz}\n"));
    h.push_str(&format!(
        "space directions: {} {} {}\n",
        fmt_vec(vol.axes[0]),
        fmt_vec(vol.axes[1]),
        fmt_vec(vol.axes[2])
    ));
    h.push_str("kinds: domain domain domain\n");
    if t.size() > 1 && opts.encoding != Encoding::Ascii {
        let e = if opts.endian.is_big() {
            "big"
        } else {
            "little"
        };
        h.push_str(&format!("endian: {e}\n"));
    }
    h.push_str(&format!("encoding: {}\n", opts.encoding.name()));
    h.push_str(&format!("space origin: {}\n", fmt_vec(vol.origin)));
    if let Some(name) = data_file {
        h.push_str(&format!("data file: {name}\n"));
    }
    h
}

fn write_encoded_data<W: Write>(
    w: &mut W,
    data: &VolumeData,
    opts: &NrrdWriteOptions,
) -> io::Result<()> {
    let big = opts.endian.is_big();
    match opts.encoding {
        Encoding::Ascii => write_text_values(w, data, 16),
        Encoding::Gzip => {
            let mut z = flate2::write::GzEncoder::new(w, flate2::Compression::default());
            write_values(&mut z, data, big)?;
            z.finish().map(|_| ())
        }
        Encoding::Bzip2 => {
            let mut z = bzip2::write::BzEncoder::new(w, bzip2::Compression::default());
            write_values(&mut z, data, big)?;
            z.finish().map(|_| ())
        }
        Encoding::Raw | Encoding::Hex => write_values(w, data, big),
    }
}

/// The `data file` value that makes `raw_path` readable from `nhdr_path`.
fn data_file_name(nhdr_path: &Path, raw_path: &Path) -> Result<String, NrrdError> {
    let same_dir =
        nhdr_path.parent().unwrap_or(Path::new("")) == raw_path.parent().unwrap_or(Path::new(""));
    let p: PathBuf = match raw_path.file_name() {
        Some(name) if same_dir => PathBuf::from(name),
        _ if raw_path.is_absolute() => raw_path.to_path_buf(),
        _ => std::path::absolute(raw_path).map_err(|e| io_err(raw_path, e))?,
    };
    let bad = |why: &str| NrrdError::Unsupported {
        path: nhdr_path.to_path_buf(),
        line: None,
        what: format!(
            "the data file name {} cannot be written in a NRRD header ({why})",
            raw_path.display()
        ),
    };
    let s = p.to_str().ok_or_else(|| bad("not valid UTF-8"))?;
    if s.contains(['\n', '\r']) {
        return Err(bad("it contains a line break"));
    }
    if s.trim() != s || s.is_empty() {
        return Err(bad("it starts or ends with white space"));
    }
    if is_multi_file(s) {
        // A single file whose name looks like a multi-file form: make it unambiguous.
        return Ok(format!("./{s}"));
    }
    Ok(s.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str =
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 2 3 4\nendian: little\nencoding: raw\n";

    fn header_with(extra: &str) -> Result<NrrdHeader, NrrdError> {
        parse_header(&format!("{BASE}{extra}"))
    }

    #[test]
    fn minimal_header() {
        let h = header_with("").unwrap();
        assert_eq!(h.version, 4);
        assert_eq!(h.scalar_type, ScalarType::I16);
        assert_eq!(h.sizes, [2, 3, 4]);
        assert_eq!(h.encoding, Encoding::Raw);
        assert_eq!(h.endian, Some(Endian::Little));
        assert_eq!(h.byte_skip, ByteSkip::Bytes(0));
        assert_eq!(h.line_skip, 0);
        assert_eq!(
            h.axes(),
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        assert_eq!(h.origin(), [0.0; 3]);
        assert_eq!(h.voxel_count(), 24);
        assert_eq!(h.data_bytes(), 48);
    }

    #[test]
    fn every_type_spelling() {
        let cases: &[(&str, ScalarType)] = &[
            ("signed char", ScalarType::I8),
            ("int8", ScalarType::I8),
            ("int8_t", ScalarType::I8),
            ("uchar", ScalarType::U8),
            ("unsigned char", ScalarType::U8),
            ("uint8", ScalarType::U8),
            ("uint8_t", ScalarType::U8),
            ("short", ScalarType::I16),
            ("short int", ScalarType::I16),
            ("signed short", ScalarType::I16),
            ("signed short int", ScalarType::I16),
            ("int16", ScalarType::I16),
            ("int16_t", ScalarType::I16),
            ("ushort", ScalarType::U16),
            ("unsigned short", ScalarType::U16),
            ("unsigned short int", ScalarType::U16),
            ("uint16", ScalarType::U16),
            ("uint16_t", ScalarType::U16),
            ("int", ScalarType::I32),
            ("signed int", ScalarType::I32),
            ("int32", ScalarType::I32),
            ("int32_t", ScalarType::I32),
            ("uint", ScalarType::U32),
            ("unsigned int", ScalarType::U32),
            ("uint32", ScalarType::U32),
            ("uint32_t", ScalarType::U32),
            ("longlong", ScalarType::I64),
            ("long long", ScalarType::I64),
            ("long long int", ScalarType::I64),
            ("signed long long", ScalarType::I64),
            ("signed long long int", ScalarType::I64),
            ("int64", ScalarType::I64),
            ("int64_t", ScalarType::I64),
            ("ulonglong", ScalarType::U64),
            ("unsigned long long", ScalarType::U64),
            ("unsigned long long int", ScalarType::U64),
            ("uint64", ScalarType::U64),
            ("uint64_t", ScalarType::U64),
            ("float", ScalarType::F32),
            ("double", ScalarType::F64),
        ];
        for &(name, t) in cases {
            let text = format!(
                "NRRD0005\ntype: {name}\ndimension: 3\nsizes: 1 1 1\nendian: big\nencoding: raw\n"
            );
            assert_eq!(parse_header(&text).unwrap().scalar_type, t, "{name}");
            assert_eq!(parse_type(nrrd_type_name(t)), Some(t));
        }
        let e = parse_header("NRRD0004\ntype: block\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n")
            .unwrap_err();
        assert!(
            matches!(e, NrrdError::Unsupported { line: Some(2), .. }),
            "{e}"
        );
        let e = parse_header("NRRD0004\ntype: char\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n")
            .unwrap_err();
        assert!(e.to_string().contains("unknown type 'char'"), "{e}");
        assert!(e.to_string().contains(TEXT_PATH), "{e}");
    }

    #[test]
    fn comments_key_values_unknown_fields() {
        let h = header_with(
            "# a comment: with colon\nmy key:=my value\nthicknesses: 1 1 1\nmeasurement frame: (1,0,0) (0,1,0) (0,0,1)\n",
        )
        .unwrap();
        assert_eq!(
            h.key_values,
            vec![("my key".to_string(), "my value".to_string())]
        );
        // The blank line ends the header: anything after is data.
        let h = header_with("\nnot a header line at all").unwrap();
        assert_eq!(h.sizes, [2, 3, 4]);
        // CRLF line ends.
        let crlf = BASE.replace('\n', "\r\n");
        assert_eq!(parse_header(&crlf).unwrap().sizes, [2, 3, 4]);
    }

    #[test]
    fn geometry_fields() {
        let h = header_with(
            "space: left-posterior-superior\nspace directions: (0.5, 0,0) (0,-0.5,0)   (0,0.1,2.5)\nspace origin: (-10,20.5,3e2)\n",
        )
        .unwrap();
        assert_eq!(h.space.as_deref(), Some("left-posterior-superior"));
        assert_eq!(h.space_dimension, Some(3));
        assert_eq!(
            h.axes(),
            [[0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.1, 2.5]]
        );
        assert_eq!(h.origin(), [-10.0, 20.5, 300.0]);
        let h = header_with("spacings: 0.5 1 -2\n").unwrap();
        assert_eq!(
            h.axes(),
            [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -2.0]]
        );
        // An unknown (NaN) spacing would be a silent guess, and the format forbids both
        // fields at once.
        assert!(header_with("spacings: 0.5 nan -2\n").is_err());
        let both = "space directions: (1,0,0) (0,1,0) (0,0,1)\nspacings: 1 1 1\n";
        assert!(
            header_with(both)
                .unwrap_err()
                .to_string()
                .contains("only one")
        );
        for bad in [
            "space directions: (1,0,0) (0,1,0) none\n",
            "space directions: (1,0,0) (0,1,0)\n",
            "space directions: (1,0,0) (0,1,0) (0,0)\n",
            "space directions: (1,0,0) (0,1,0) (1,1,0)\n",
            "space directions: (1,0,0) (0,1,0) (0,0,inf)\n",
            "space directions: (1,0,0) (0,1,0) (0,0,x)\n",
            "space directions: (1,0,0) (0,1,0) (0,0,1\n",
            "space origin: (1,2)\n",
            "space origin: (1,2,3) (4,5,6)\n",
            "spacings: 1 0 1\n",
            "spacings: 1 1\n",
            "space: north-east-up\n",
        ] {
            let e = header_with(bad).unwrap_err();
            assert!(matches!(e, NrrdError::Header { line: 7, .. }), "{bad}: {e}");
        }
        let e = header_with("space: scanner-xyz-time\n").unwrap_err();
        assert!(matches!(e, NrrdError::Unsupported { .. }), "{e}");
        let e = header_with("space dimension: 2\n").unwrap_err();
        assert!(matches!(e, NrrdError::Unsupported { .. }), "{e}");
    }

    #[test]
    fn string_lists() {
        let h = header_with(
            "labels: \"x axis\" \"y \\\"q\\\"\" \"z\"\nunits: mm mm mm\nkinds: space space space\ncenters: cell cell cell\ncontent: a ct scan\nspace units: \"mm\" \"mm\" \"mm\"\n",
        )
        .unwrap();
        assert_eq!(
            h.labels,
            Some(vec!["x axis".into(), "y \"q\"".into(), "z".into()])
        );
        assert_eq!(h.units, Some(vec!["mm".into(), "mm".into(), "mm".into()]));
        assert_eq!(h.kinds.as_ref().map(Vec::len), Some(3));
        assert_eq!(h.centers.as_ref().map(Vec::len), Some(3));
        assert_eq!(h.content.as_deref(), Some("a ct scan"));
        assert_eq!(h.space_units.as_ref().map(Vec::len), Some(3));
        assert!(header_with("labels: \"x\" \"y\n").is_err());
        assert!(header_with("labels: \"x\" y \"z\"\n").is_err());
        assert!(header_with("kinds: space space\n").is_err());
    }

    #[test]
    fn structural_errors() {
        let e = parse_header("").unwrap_err();
        assert!(matches!(e, NrrdError::Header { line: 1, .. }), "{e}");
        for magic in ["NRRD0006", "NRRD004", "nrrd0004", "NRRD00040", "P6"] {
            let e = parse_header(&format!("{magic}\n")).unwrap_err();
            assert!(e.to_string().contains("not a NRRD file"), "{e}");
        }
        let e = header_with("this line has no colon\n").unwrap_err();
        assert!(matches!(e, NrrdError::Header { line: 7, .. }), "{e}");
        let e = header_with(": value\n").unwrap_err();
        assert!(matches!(e, NrrdError::Header { line: 7, .. }), "{e}");
        let e = header_with("sizes: 1 1 1\n").unwrap_err();
        assert!(
            e.to_string().contains("appears twice (first on line 4)"),
            "{e}"
        );
        let e = parse_header("NRRD0004\ntype: short\ndimension: 3\nsizes: 2 3 4\nencoding: raw\n")
            .unwrap_err();
        assert!(
            matches!(
                e,
                NrrdError::MissingField {
                    field: "endian",
                    ..
                }
            ),
            "{e}"
        );
        // Single-byte and ascii data need no endian.
        parse_header("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 3 4\nencoding: raw\n").unwrap();
        parse_header("NRRD0004\ntype: short\ndimension: 3\nsizes: 2 3 4\nencoding: txt\n").unwrap();
        let e = parse_header("NRRD0004\ntype: short\ndimension: 3\nendian: big\nencoding: raw\n")
            .unwrap_err();
        assert!(
            matches!(e, NrrdError::MissingField { field: "sizes", .. }),
            "{e}"
        );
        let e = parse_header("NRRD0004\ntype: short\ndimension: 2\nsizes: 2 3\nencoding: raw\n")
            .unwrap_err();
        assert!(
            matches!(e, NrrdError::Unsupported { line: Some(3), .. }),
            "{e}"
        );
        for bad in [
            "sizes: 2 0 4",
            "sizes: 2 3",
            "sizes: 2 3 -4",
            "sizes: 100000 100000 100000",
        ] {
            let text = BASE.replace("sizes: 2 3 4", bad);
            let e = parse_header(&text).unwrap_err();
            assert!(matches!(e, NrrdError::Header { line: 4, .. }), "{bad}: {e}");
        }
        let e = header_with("byte skip: -2\n").unwrap_err();
        assert!(matches!(e, NrrdError::Header { .. }), "{e}");
        let e = parse_header(
            "NRRD0004\ntype: short\ndimension: 3\nsizes: 2 3 4\nencoding: ascii\nbyte skip: -1\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("only allowed with raw"), "{e}");
        let e = header_with("encoding: raw\n").unwrap_err();
        assert!(e.to_string().contains("twice"), "{e}");
        let e = parse_header(&BASE.replace("encoding: raw", "encoding: zrl")).unwrap_err();
        assert!(e.to_string().contains("unknown encoding 'zrl'"), "{e}");
    }

    #[test]
    fn compressed_encodings_parse_but_are_flagged() {
        for (name, enc) in [
            ("gzip", Encoding::Gzip),
            ("gz", Encoding::Gzip),
            ("bzip2", Encoding::Bzip2),
            ("bz2", Encoding::Bzip2),
            ("hex", Encoding::Hex),
            ("text", Encoding::Ascii),
        ] {
            let h =
                parse_header(&BASE.replace("encoding: raw", &format!("encoding: {name}"))).unwrap();
            assert_eq!(h.encoding, enc);
        }
    }

    #[test]
    fn data_file_forms() {
        let h = header_with("data file: sub dir/scan.raw\n").unwrap();
        assert_eq!(h.data_file.as_deref(), Some("sub dir/scan.raw"));
        let h = header_with("datafile: scan.raw\n").unwrap();
        assert_eq!(h.data_file.as_deref(), Some("scan.raw"));
        for multi in [
            "data file: LIST",
            "data file: LIST 2",
            "data file: slice%03d.raw 1 4 1",
            "data file: s%d.raw 0 9 1 2",
        ] {
            let e = header_with(&format!("{multi}\n")).unwrap_err();
            assert!(
                matches!(e, NrrdError::Unsupported { line: Some(7), .. }),
                "{multi}: {e}"
            );
        }
        assert_eq!(
            crate::limits::confined_path(Path::new("/a/b/c.nhdr"), "d.raw").unwrap(),
            PathBuf::from("/a/b/d.raw")
        );
        assert_eq!(
            crate::limits::confined_path(Path::new("c.nhdr"), "d.raw").unwrap(),
            PathBuf::from("d.raw")
        );
        assert!(crate::limits::confined_path(Path::new("/a/b/c.nhdr"), "/x/d.raw").is_err());
    }

    #[test]
    fn data_file_names_for_writing() {
        assert_eq!(
            data_file_name(Path::new("/t/a.nhdr"), Path::new("/t/a.raw")).unwrap(),
            "a.raw"
        );
        assert_eq!(
            data_file_name(Path::new("a.nhdr"), Path::new("a.raw")).unwrap(),
            "a.raw"
        );
        assert_eq!(
            data_file_name(Path::new("/t/a.nhdr"), Path::new("/u/a.raw")).unwrap(),
            "/u/a.raw"
        );
        assert!(
            Path::new(&data_file_name(Path::new("/t/a.nhdr"), Path::new("u/a.raw")).unwrap())
                .is_absolute()
        );
        assert_eq!(
            data_file_name(Path::new("/t/a.nhdr"), Path::new("/t/LIST")).unwrap(),
            "./LIST"
        );
        assert!(data_file_name(Path::new("/t/a.nhdr"), Path::new("/t/a\nb.raw")).is_err());
        assert!(data_file_name(Path::new("/t/a.nhdr"), Path::new("/t/ a.raw")).is_err());
    }

    #[test]
    fn vector_and_quote_parsers() {
        assert_eq!(
            parse_vectors("(1,2,3) none (4, 5 ,6)").unwrap(),
            vec![Some(vec![1.0, 2.0, 3.0]), None, Some(vec![4.0, 5.0, 6.0])]
        );
        assert!(parse_vectors("1,2,3").is_err());
        assert_eq!(parse_quoted("a b").unwrap(), vec!["a", "b"]);
        assert_eq!(parse_quoted(r#""a\\b""#).unwrap(), vec![r"a\b"]);
    }

    #[test]
    fn written_header_parses_back() {
        let vol = Volume::new([3, 2, 1], vec![1.5f64; 6])
            .unwrap()
            .with_axes([[0.1, 0.0, 0.0], [0.0, 1e-9, 0.0], [0.0, 0.0, -3.0]])
            .with_origin([1.0 / 3.0, -2.0, 1e300]);
        let h = parse_header(&header_text(&vol, Some("x.raw"), &NrrdWriteOptions::new())).unwrap();
        assert_eq!(h.scalar_type, ScalarType::F64);
        assert_eq!(h.axes(), vol.axes);
        assert_eq!(h.origin(), vol.origin);
        assert_eq!(h.space.as_deref(), Some("3D-right-handed"));
        assert_eq!(h.data_file.as_deref(), Some("x.raw"));
    }

    #[test]
    fn raw_decoding_both_endians() {
        let bytes = [0x01u8, 0x02, 0x03, 0x04];
        assert_eq!(u16::from_bytes(&bytes, false), 0x0201);
        assert_eq!(u16::from_bytes(&bytes, true), 0x0102);
        let v = read_raw::<u32, _>(&mut &bytes[..], 1, true).unwrap();
        assert_eq!(v, vec![0x01020304]);
        let e = read_raw::<u32, _>(&mut &bytes[..], 2, false).unwrap_err();
        assert_eq!(e.0.kind(), io::ErrorKind::UnexpectedEof);
        assert_eq!(e.1, 4);
    }

    #[test]
    fn line_skipping() {
        let mut r = &b"a\nbb\n\nrest"[..];
        assert_eq!(skip_lines(&mut r, 3).unwrap(), 3);
        assert_eq!(r, b"rest");
        let mut r = &b"a\nb"[..];
        assert_eq!(skip_lines(&mut r, 5).unwrap(), 1);
    }
}
