//! DICOM (Part 10) image series: a focused reader for uncompressed single-frame slices, the
//! assembly of a directory of slices into a 3D [`Volume`], and a minimal writer.
//!
//! Supported:
//!
//! * Part 10 files (128-byte preamble + `DICM` + file meta group), and bare data sets without
//!   a preamble that start with a group 0x0008 element (implicit or explicit VR LE).
//! * The native transfer syntaxes: Implicit VR Little Endian, Explicit VR Little Endian,
//!   Deflated Explicit VR Little Endian and Explicit VR Big Endian. Compressed ones (JPEG,
//!   JPEG-LS, JPEG 2000, RLE, ...) fail with [`DicomError::UnsupportedTransferSyntax`],
//!   which names the syntax and suggests a conversion.
//! * Single-frame grayscale images (`MONOCHROME1`/`MONOCHROME2`, one sample per pixel) with
//!   8, 16 or 32 bits allocated, signed or unsigned. Samples are masked to Bits Stored (at
//!   High Bit) and sign-extended; the volume keeps the stored type (`int16`/`uint16` for
//!   16-bit data, no `f32` copy) and Rescale Slope/Intercept become [`Volume::rescale`].
//!   MONOCHROME1 values are kept as stored (not inverted).
//! * Sequences of defined and undefined length (nested, with delimiters) are skipped, as are
//!   private elements; parsing stops at Pixel Data.
//!
//! Every length field is checked against the bytes that remain before it is used, so a bad
//! or hostile file fails with an error that names it, without a large allocation.
//!
//! Series ([`read_dicom_series`]): every file of a directory is probed (non-DICOM files and
//! DICOM files without pixel data are skipped and counted; sub-directories are not
//! searched), slices are grouped by Series Instance UID and sorted along the slice normal
//! (row cosine x column cosine). The world frame is the patient frame as stored (LPS, mm):
//! `origin` is the first slice's Image Position, `axes[0]` the row cosine times the column
//! spacing, `axes[1]` the column cosine times the row spacing, and `axes[2]` the step between
//! slice positions (the normal times the slice spacing, or a sheared step for a gantry
//! tilt). Slice positions must be evenly spaced: a gap of a whole number of spacings is
//! reported as missing slices.
//!
//! Not supported: multi-frame images (enhanced CT/MR), color, compressed transfer syntaxes,
//! overlays, palette and VOI LUTs.
//!
//! ```
//! use blobby::io::dicom::{DicomOptions, TransferSyntax, read_dicom_series, write_dicom_series};
//! use blobby::volume::Volume;
//!
//! let dir = std::env::temp_dir().join(format!("blobby-dicom-doc-{}", std::process::id()));
//! let data: Vec<i16> = (0..4 * 3 * 2).map(|x| x as i16 * 10).collect();
//! let vol = Volume::new([4, 3, 2], data)
//!     .unwrap()
//!     .with_spacing([0.5, 0.5, 2.0])
//!     .with_rescale(1.0, -1024.0);
//! write_dicom_series(&dir, &vol, "1.2.3.4", "ramp", TransferSyntax::ExplicitVrLittleEndian)
//!     .unwrap();
//! let series = read_dicom_series(&dir, &DicomOptions::default()).unwrap();
//! assert_eq!(series.volume.dims, [4, 3, 2]);
//! assert_eq!(series.volume.get(1, 0, 0), 10.0 - 1024.0);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

mod parse;
mod write;

use std::fmt;
use std::fs::File;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use thiserror::Error;

use crate::volume::{Volume, VolumeData, VolumeError};
use parse::{FromWord, ParseError, PixelLayout, Syntax, tag_label};

pub use write::{
    CT_IMAGE_STORAGE, SlicePixels, SliceSpec, dicom_slice_bytes, write_dicom_series,
    write_dicom_slice,
};

/// Bytes read first when probing a file: enough for the header of almost every slice. When
/// the header goes on past it, the whole file is read.
const PROBE_BYTES: u64 = 64 * 1024;

/// The transfer syntaxes this module reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum TransferSyntax {
    /// Implicit VR Little Endian, `1.2.840.10008.1.2` (the DICOM default).
    ImplicitVrLittleEndian,
    /// Explicit VR Little Endian, `1.2.840.10008.1.2.1`.
    ExplicitVrLittleEndian,
    /// Deflated Explicit VR Little Endian, `1.2.840.10008.1.2.1.99` (raw deflate of the data
    /// set).
    DeflatedExplicitVrLittleEndian,
    /// Explicit VR Big Endian, `1.2.840.10008.1.2.2` (retired, still found in old archives).
    ExplicitVrBigEndian,
}

impl TransferSyntax {
    /// Every supported syntax.
    pub const ALL: [TransferSyntax; 4] = [
        TransferSyntax::ImplicitVrLittleEndian,
        TransferSyntax::ExplicitVrLittleEndian,
        TransferSyntax::DeflatedExplicitVrLittleEndian,
        TransferSyntax::ExplicitVrBigEndian,
    ];

    /// The UID.
    pub fn uid(self) -> &'static str {
        match self {
            TransferSyntax::ImplicitVrLittleEndian => "1.2.840.10008.1.2",
            TransferSyntax::ExplicitVrLittleEndian => "1.2.840.10008.1.2.1",
            TransferSyntax::DeflatedExplicitVrLittleEndian => "1.2.840.10008.1.2.1.99",
            TransferSyntax::ExplicitVrBigEndian => "1.2.840.10008.1.2.2",
        }
    }

    /// The standard name.
    pub fn name(self) -> &'static str {
        match self {
            TransferSyntax::ImplicitVrLittleEndian => "Implicit VR Little Endian",
            TransferSyntax::ExplicitVrLittleEndian => "Explicit VR Little Endian",
            TransferSyntax::DeflatedExplicitVrLittleEndian => "Deflated Explicit VR Little Endian",
            TransferSyntax::ExplicitVrBigEndian => "Explicit VR Big Endian",
        }
    }

    /// The syntax of a UID (padding trimmed), if it is one of the supported four.
    pub fn from_uid(uid: &str) -> Option<Self> {
        let uid = uid.trim_matches(|c: char| c == ' ' || c == '\0');
        TransferSyntax::ALL.into_iter().find(|t| t.uid() == uid)
    }

    /// Byte order and VR encoding of the data set.
    fn syntax(self) -> Syntax {
        match self {
            TransferSyntax::ImplicitVrLittleEndian => parse::IMPLICIT_LE,
            TransferSyntax::ExplicitVrBigEndian => parse::EXPLICIT_BE,
            _ => parse::EXPLICIT_LE,
        }
    }
}

impl fmt::Display for TransferSyntax {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name(), self.uid())
    }
}

/// Formats a transfer syntax UID with its name when known.
fn fmt_syntax(uid: &str, name: Option<&str>) -> String {
    match name {
        Some(n) => format!("{n} ({uid})"),
        None => format!("transfer syntax {uid}"),
    }
}

/// Formats a list of series for messages, one per line, numbered from 1.
fn fmt_series_list(series: &[SeriesSummary]) -> String {
    series
        .iter()
        .enumerate()
        .map(|(i, s)| format!("\n  {}. {s}", i + 1))
        .collect()
}

/// Formats a millimetre value compactly (up to 4 decimals).
fn mm(x: f64) -> String {
    let s = format!("{x:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// Errors from reading or writing DICOM files. Every message names the file or directory.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DicomError {
    /// An I/O error.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The file is not DICOM.
    #[error("{}: not a DICOM file: {reason}", path.display())]
    NotDicom {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: &'static str,
    },
    /// A DICOM file without pixel data (a DICOMDIR, a structured report, ...).
    #[error("{}: DICOM file without pixel data (not an image)", path.display())]
    NotAnImage {
        /// The file.
        path: PathBuf,
    },
    /// Broken file structure.
    #[error("{}: malformed DICOM at byte {offset}{}: {message}",
        path.display(), if *inflated { " of the inflated data set" } else { "" })]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: usize,
        /// Whether `offset` is in the inflated data set (deflated transfer syntax).
        inflated: bool,
        /// What is wrong.
        message: String,
    },
    /// The deflated data set cannot be inflated.
    #[error("{}: cannot inflate the deflated data set: {message}", path.display())]
    Inflate {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// A compressed (or otherwise unsupported) transfer syntax.
    #[error(
        "{}: {} is not supported; convert with e.g. `gdcmconv --raw`",
        path.display(), fmt_syntax(uid, *name)
    )]
    UnsupportedTransferSyntax {
        /// The file.
        path: PathBuf,
        /// The transfer syntax UID.
        uid: String,
        /// Its name, when known.
        name: Option<&'static str>,
    },
    /// A valid DICOM feature this reader does not handle (multi-frame, color, ...).
    #[error("{}: {what}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        what: String,
    },
    /// A required element is absent.
    #[error("{}: required element {} is missing", path.display(), tag_label(*tag))]
    MissingTag {
        /// The file.
        path: PathBuf,
        /// The element's tag, `group << 16 | element`.
        tag: u32,
    },
    /// An element holds an invalid value.
    #[error("{}: {} {message}", path.display(), tag_label(*tag))]
    InvalidValue {
        /// The file.
        path: PathBuf,
        /// The element's tag, `group << 16 | element`.
        tag: u32,
        /// What is wrong.
        message: String,
    },
    /// The pixel data is shorter than the image needs, or runs past the end of the file.
    #[error("{}: pixel data is truncated: {needed} bytes needed, {found} present", path.display())]
    TruncatedPixelData {
        /// The file.
        path: PathBuf,
        /// Bytes needed (declared by the element, or by rows x columns x bits).
        needed: u64,
        /// Bytes present.
        found: u64,
    },
    /// A single file was given where a series directory is needed.
    #[error(
        "{} is a single file: a 3D volume needs a series of at least 2 slices; pass the \
         directory that holds the series",
        path.display()
    )]
    SingleFile {
        /// The file.
        path: PathBuf,
    },
    /// The directory holds no DICOM image.
    #[error(
        "{}: no DICOM image files found ({skipped} other file(s) skipped; sub-directories are \
         not searched)",
        dir.display()
    )]
    NoDicomFiles {
        /// The directory.
        dir: PathBuf,
        /// Files skipped as non-DICOM or non-image.
        skipped: usize,
    },
    /// Several series and no selection.
    #[error(
        "{}: holds {} series; choose one by Series Instance UID or 1-based index:{}",
        dir.display(), series.len(), fmt_series_list(series)
    )]
    MultipleSeries {
        /// The directory.
        dir: PathBuf,
        /// The series found.
        series: Vec<SeriesSummary>,
    },
    /// The selected series does not exist.
    #[error(
        "{}: no series matches {selection:?} (give a Series Instance UID or an index from 1 \
         to {}):{}",
        dir.display(), series.len(), fmt_series_list(series)
    )]
    UnknownSeries {
        /// The directory.
        dir: PathBuf,
        /// The selection given.
        selection: String,
        /// The series found.
        series: Vec<SeriesSummary>,
    },
    /// The series has fewer than 2 slices.
    #[error(
        "{}: series {uid} has only {slices} slice(s); a 3D volume needs at least 2",
        dir.display()
    )]
    TooFewSlices {
        /// The directory.
        dir: PathBuf,
        /// The Series Instance UID.
        uid: String,
        /// Its slice count.
        slices: usize,
    },
    /// One slice differs from the rest of its series.
    #[error(
        "{}: {} is {found} but {count} other slice(s) of the series (e.g. {}) have {expected}",
        path.display(), tag_label(*tag), reference.display()
    )]
    Inconsistent {
        /// The odd file.
        path: PathBuf,
        /// A file with the common value.
        reference: PathBuf,
        /// The element that differs, `group << 16 | element` (e.g. Rows, 0x0028_0010).
        tag: u32,
        /// The odd file's value.
        found: String,
        /// The common value.
        expected: String,
        /// How many slices have the common value.
        count: usize,
    },
    /// Two slices at the same position.
    #[error(
        "{}: {} and {} are both at z={} mm along the slice normal (duplicate slice, or two \
         acquisitions in one series)",
        dir.display(), first.display(), second.display(), mm(*z)
    )]
    DuplicatePosition {
        /// The directory.
        dir: PathBuf,
        /// Position along the slice normal.
        z: f64,
        /// One file.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// A gap of a whole number of slice spacings.
    #[error(
        "{}: missing slice(s) between z={} and z={} mm: the gap of {} mm is {} slice spacings \
         of {} mm ({} missing; after {}, before {})",
        dir.display(), mm(*from_z), mm(*to_z), mm(to_z - from_z),
        missing + 1, mm(*spacing), missing, before.display(), after.display()
    )]
    MissingSlices {
        /// The directory.
        dir: PathBuf,
        /// Position of the slice before the gap, along the normal.
        from_z: f64,
        /// Position of the slice after the gap.
        to_z: f64,
        /// The regular spacing.
        spacing: f64,
        /// How many slices are missing.
        missing: usize,
        /// The file before the gap.
        before: PathBuf,
        /// The file after the gap.
        after: PathBuf,
    },
    /// A gap that is not a whole number of slice spacings.
    #[error(
        "{}: non-uniform slice spacing: the gap between z={} and z={} mm is {} mm but the \
         spacing is {} mm ({} and {})",
        dir.display(), mm(*from_z), mm(*to_z), mm(to_z - from_z), mm(*spacing),
        before.display(), after.display()
    )]
    NonUniformSpacing {
        /// The directory.
        dir: PathBuf,
        /// Position of the slice before the gap.
        from_z: f64,
        /// Position of the slice after the gap.
        to_z: f64,
        /// The regular spacing.
        spacing: f64,
        /// The file before the gap.
        before: PathBuf,
        /// The file after the gap.
        after: PathBuf,
    },
    /// Slice geometry that cannot form a volume (bad orientation, positions off a line).
    #[error("{}: {message}", path.display())]
    Geometry {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Invalid writer input.
    #[error("{}: cannot write DICOM: {message}", path.display())]
    InvalidInput {
        /// The target file or directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The assembled volume is invalid.
    #[error("{}: {source}", dir.display())]
    Volume {
        /// The directory.
        dir: PathBuf,
        /// The volume error.
        #[source]
        source: VolumeError,
    },
}

impl DicomError {
    /// Attaches a path to a parse error.
    fn parse(path: &Path, e: ParseError) -> Self {
        let path = path.to_path_buf();
        match e {
            ParseError::NotDicom(reason) => DicomError::NotDicom { path, reason },
            ParseError::Malformed {
                offset,
                inflated,
                message,
            } => DicomError::Malformed {
                path,
                offset,
                inflated,
                message,
            },
            ParseError::UnsupportedSyntax(uid) => DicomError::UnsupportedTransferSyntax {
                path,
                name: parse::transfer_syntax_name(&uid),
                uid,
            },
            ParseError::Inflate(message) => DicomError::Inflate { path, message },
            ParseError::PixelTruncated {
                declared,
                available,
            } => DicomError::TruncatedPixelData {
                path,
                needed: declared,
                found: available,
            },
            ParseError::InvalidValue { tag, message } => {
                DicomError::InvalidValue { path, tag, message }
            }
            ParseError::MissingTag(tag) => DicomError::MissingTag { path, tag },
        }
    }

    fn io(path: &Path, source: io::Error) -> Self {
        DicomError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The header values of one DICOM image file.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct DicomHeader {
    /// The transfer syntax of the data set.
    pub transfer_syntax: TransferSyntax,
    /// SOP Class UID (0008,0016).
    pub sop_class_uid: String,
    /// SOP Instance UID (0008,0018).
    pub sop_instance_uid: String,
    /// Modality (0008,0060).
    pub modality: String,
    /// Series Description (0008,103E).
    pub series_description: String,
    /// Study Instance UID (0020,000D).
    pub study_uid: String,
    /// Series Instance UID (0020,000E); empty when absent.
    pub series_uid: String,
    /// Series Number (0020,0011).
    pub series_number: Option<i64>,
    /// Instance Number (0020,0013).
    pub instance_number: Option<i64>,
    /// Image Position (Patient) (0020,0032), mm.
    pub image_position: Option<[f64; 3]>,
    /// Image Orientation (Patient) (0020,0037): row cosines, then column cosines.
    pub image_orientation: Option<[f64; 6]>,
    /// Pixel Spacing (0028,0030): (row spacing, column spacing), mm.
    pub pixel_spacing: Option<[f64; 2]>,
    /// Slice Thickness (0018,0050), mm.
    pub slice_thickness: Option<f64>,
    /// Spacing Between Slices (0018,0088), mm.
    pub spacing_between_slices: Option<f64>,
    /// Rows (0028,0010).
    pub rows: u16,
    /// Columns (0028,0011).
    pub columns: u16,
    /// Samples per Pixel (0028,0002); 1 when absent.
    pub samples_per_pixel: u16,
    /// Photometric Interpretation (0028,0004); `MONOCHROME2` when absent.
    pub photometric: String,
    /// Number of Frames (0028,0008); 1 when absent.
    pub number_of_frames: u32,
    /// Bits Allocated (0028,0100).
    pub bits_allocated: u16,
    /// Bits Stored (0028,0101); Bits Allocated when absent.
    pub bits_stored: u16,
    /// High Bit (0028,0102); Bits Stored - 1 when absent.
    pub high_bit: u16,
    /// Pixel Representation (0028,0103): 0 unsigned, 1 two's complement.
    pub pixel_representation: u16,
    /// Rescale Intercept (0028,1052); 0 when absent.
    pub rescale_intercept: f64,
    /// Rescale Slope (0028,1053); 1 when absent.
    pub rescale_slope: f64,
}

impl DicomHeader {
    /// Whether the samples are two's complement.
    pub fn is_signed(&self) -> bool {
        self.pixel_representation == 1
    }

    /// Number of pixels in one frame.
    pub fn pixel_count(&self) -> usize {
        usize::from(self.rows) * usize::from(self.columns)
    }

    /// Bytes of pixel data one frame needs.
    pub fn frame_bytes(&self) -> u64 {
        self.pixel_count() as u64 * u64::from(self.bits_allocated / 8)
    }

    /// Checks that this reader can decode the image: one frame, one sample, grayscale, 8, 16
    /// or 32 bits allocated, a valid Bits Stored / High Bit and Pixel Representation.
    fn check_format(&self, path: &Path) -> Result<PixelLayoutInfo, DicomError> {
        let unsupported = |what: String| DicomError::Unsupported {
            path: path.to_path_buf(),
            what,
        };
        let invalid = |t: u32, message: String| DicomError::InvalidValue {
            path: path.to_path_buf(),
            tag: t,
            message,
        };
        if self.number_of_frames > 1 {
            return Err(unsupported(format!(
                "multi-frame not supported ({} frames); only single-frame slices can be read",
                self.number_of_frames
            )));
        }
        if self.samples_per_pixel != 1 {
            return Err(unsupported(format!(
                "{} samples per pixel (color) not supported; only grayscale (1 sample)",
                self.samples_per_pixel
            )));
        }
        if !matches!(self.photometric.as_str(), "MONOCHROME1" | "MONOCHROME2") {
            return Err(unsupported(format!(
                "photometric interpretation {} not supported; only MONOCHROME1/MONOCHROME2",
                self.photometric
            )));
        }
        if self.rows == 0 || self.columns == 0 {
            return Err(unsupported(format!(
                "empty image ({} rows, {} columns)",
                self.rows, self.columns
            )));
        }
        let bits = self.bits_allocated;
        if !matches!(bits, 8 | 16 | 32) {
            return Err(invalid(
                parse::tag(0x0028, 0x0100),
                format!("is {bits}; only 8, 16 and 32 are supported"),
            ));
        }
        if self.bits_stored == 0 || self.bits_stored > bits {
            return Err(invalid(
                parse::tag(0x0028, 0x0101),
                format!("is {} with {bits} bits allocated", self.bits_stored),
            ));
        }
        if self.high_bit >= bits || self.high_bit + 1 < self.bits_stored {
            return Err(invalid(
                parse::tag(0x0028, 0x0102),
                format!(
                    "is {} with {} bits stored in {bits} bits allocated",
                    self.high_bit, self.bits_stored
                ),
            ));
        }
        if self.pixel_representation > 1 {
            return Err(invalid(
                parse::tag(0x0028, 0x0103),
                format!("is {}; expected 0 or 1", self.pixel_representation),
            ));
        }
        if !(self.rescale_slope.is_finite() && self.rescale_slope != 0.0) {
            return Err(invalid(
                parse::tag(0x0028, 0x1053),
                format!("is {}; expected a non-zero number", self.rescale_slope),
            ));
        }
        Ok(PixelLayoutInfo {
            bytes: usize::from(bits / 8),
            shift: u32::from(self.high_bit + 1 - self.bits_stored),
            bits: u32::from(self.bits_stored),
            signed: self.is_signed(),
        })
    }
}

/// The part of [`PixelLayout`] that comes from the header.
#[derive(Debug, Clone, Copy)]
struct PixelLayoutInfo {
    bytes: usize,
    shift: u32,
    bits: u32,
    signed: bool,
}

/// One decoded slice: its header and its pixels (columns fastest), in the stored type.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct DicomSlice {
    /// The header values.
    pub header: DicomHeader,
    /// `rows * columns` values: `u8`/`i8`, `u16`/`i16` or `u32`/`i32`, masked to Bits Stored
    /// and sign-extended (no rescale applied).
    pub data: VolumeData,
}

/// Options of [`read_dicom_series`].
#[derive(Debug, Clone, PartialEq)]
pub struct DicomOptions {
    /// The series to read when the directory holds several: a Series Instance UID, or a
    /// 1-based index into [`list_series`]'s order.
    pub series: Option<String>,
    /// Relative tolerance on slice gaps (default 0.01: gaps must agree within 1 % of the
    /// slice spacing, or 1e-4 mm, whichever is larger).
    pub spacing_tolerance: f64,
}

impl Default for DicomOptions {
    fn default() -> Self {
        DicomOptions {
            series: None,
            spacing_tolerance: 0.01,
        }
    }
}

impl DicomOptions {
    /// Selects a series by UID or 1-based index.
    pub fn with_series(mut self, series: impl Into<String>) -> Self {
        self.series = Some(series.into());
        self
    }
}

/// A series found in a directory.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SeriesSummary {
    /// Series Instance UID (empty when the files have none).
    pub uid: String,
    /// Series Description.
    pub description: String,
    /// Modality.
    pub modality: String,
    /// Series Number.
    pub series_number: Option<i64>,
    /// Study Instance UID (of the first slice).
    pub study_uid: String,
    /// Number of image files.
    pub slices: usize,
    /// Rows of the first slice.
    pub rows: u16,
    /// Columns of the first slice.
    pub columns: u16,
}

impl fmt::Display for SeriesSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let uid = if self.uid.is_empty() {
            "(no Series Instance UID)"
        } else {
            &self.uid
        };
        write!(
            f,
            "{uid} {:?} ({} slice{}, {}x{}",
            self.description,
            self.slices,
            if self.slices == 1 { "" } else { "s" },
            self.columns,
            self.rows
        )?;
        if !self.modality.is_empty() {
            write!(f, ", {}", self.modality)?;
        }
        if let Some(n) = self.series_number {
            write!(f, ", series number {n}")?;
        }
        f.write_str(")")
    }
}

/// A series read into a volume.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct DicomSeries {
    /// The volume: `dims = [columns, rows, slices]`, the stored type, the patient frame
    /// (LPS mm, as stored) and the rescale.
    pub volume: Volume,
    /// Series Instance UID.
    pub series_uid: String,
    /// Series Description.
    pub description: String,
    /// Modality.
    pub modality: String,
    /// Study Instance UID.
    pub study_uid: String,
    /// Photometric Interpretation (`MONOCHROME1` means high values display dark).
    pub photometric: String,
    /// Number of slices (`volume.dims[2]`).
    pub slices: usize,
    /// Files in the directory that were skipped: not DICOM, or DICOM without pixel data.
    pub skipped_files: usize,
    /// The slice files in volume order (k = 0 first).
    pub files: Vec<PathBuf>,
}

/// What probing a file found.
enum Probe {
    /// Not DICOM (skipped in directories).
    NotDicom(&'static str),
    /// DICOM without pixel data (skipped in directories).
    NotImage,
    /// An image.
    Image(Box<DicomHeader>),
}

/// Parses a buffer (the whole file, or a prefix of a file of `total` bytes) down to Pixel
/// Data, checking the pixel length against `total`.
///
/// On the final pass (`whole`: the buffer is the whole file), a file without preamble or
/// meta group whose structure does not parse is taken as not DICOM: it was recognised only
/// by its first two bytes.
fn probe_bytes(buf: &[u8], total: u64, whole: bool) -> Result<Probe, ParseError> {
    let prep = match parse::prepare(buf) {
        Ok(p) => p,
        Err(ParseError::NotDicom(reason)) => return Ok(Probe::NotDicom(reason)),
        Err(e) => return Err(e),
    };
    let syn = prep.syntax.syntax();
    let walked = match &prep.inflated {
        Some(v) => parse::walk(v, 0, syn, v.len() as u64, true),
        None => parse::walk(buf, prep.start, syn, total, false),
    };
    let walked = match walked {
        Ok(w) => w,
        Err(ParseError::Malformed { .. }) if whole && prep.bare => {
            return Ok(Probe::NotDicom(
                "no DICM magic at byte 128, and the data set it seems to start with is \
                 malformed",
            ));
        }
        Err(e) => return Err(e),
    };
    let Some(pixel) = walked.pixel else {
        return Ok(Probe::NotImage);
    };
    let header = parse::decode_header(&walked, prep.syntax)?;
    if u64::from(pixel.len) < header.frame_bytes() {
        return Err(ParseError::PixelTruncated {
            declared: header.frame_bytes(),
            available: u64::from(pixel.len),
        });
    }
    Ok(Probe::Image(Box::new(header)))
}

/// Probes a file: reads its first [`PROBE_BYTES`], and the rest only when the header needs
/// it.
fn probe(path: &Path) -> Result<Probe, DicomError> {
    let mut file = File::open(path).map_err(|e| DicomError::io(path, e))?;
    let len = file.metadata().map_err(|e| DicomError::io(path, e))?.len();
    let mut buf = Vec::with_capacity(len.min(PROBE_BYTES) as usize);
    (&mut file)
        .take(PROBE_BYTES)
        .read_to_end(&mut buf)
        .map_err(|e| DicomError::io(path, e))?;
    if (buf.len() as u64) < PROBE_BYTES {
        return probe_bytes(&buf, buf.len() as u64, true).map_err(|e| DicomError::parse(path, e));
    }
    match probe_bytes(&buf, len, false) {
        Ok(p @ (Probe::NotDicom(_) | Probe::Image(_))) => return Ok(p),
        Ok(Probe::NotImage) | Err(_) => {}
    }
    file.read_to_end(&mut buf)
        .map_err(|e| DicomError::io(path, e))?;
    probe_bytes(&buf, buf.len() as u64, true).map_err(|e| DicomError::parse(path, e))
}

/// Reads the header of one DICOM image file, without its pixel data (only the start of the
/// file is read when the header fits in it).
pub fn read_dicom_header(path: &Path) -> Result<DicomHeader, DicomError> {
    match probe(path)? {
        Probe::Image(h) => Ok(*h),
        Probe::NotImage => Err(DicomError::NotAnImage {
            path: path.to_path_buf(),
        }),
        Probe::NotDicom(reason) => Err(DicomError::NotDicom {
            path: path.to_path_buf(),
            reason,
        }),
    }
}

/// Reads a whole file, parses it and decodes its pixels into `out` (`rows * columns`
/// values of the type matching the header). Returns the header.
fn read_pixels_into<T: FromWord>(
    path: &Path,
    bytes: &[u8],
    expected: Option<&DicomHeader>,
    out: &mut [T],
) -> Result<DicomHeader, DicomError> {
    let fail = |e| DicomError::parse(path, e);
    let prep = parse::prepare(bytes).map_err(fail)?;
    let syn = prep.syntax.syntax();
    let walked = match &prep.inflated {
        Some(v) => parse::walk(v, 0, syn, v.len() as u64, true),
        None => parse::walk(bytes, prep.start, syn, bytes.len() as u64, false),
    }
    .map_err(fail)?;
    let Some(pixel) = walked.pixel else {
        return Err(DicomError::NotAnImage {
            path: path.to_path_buf(),
        });
    };
    let header = parse::decode_header(&walked, prep.syntax).map_err(fail)?;
    let info = header.check_format(path)?;
    if let Some(exp) = expected {
        let same = exp.rows == header.rows
            && exp.columns == header.columns
            && exp.bits_allocated == header.bits_allocated
            && exp.bits_stored == header.bits_stored
            && exp.high_bit == header.high_bit
            && exp.pixel_representation == header.pixel_representation;
        if !same {
            return Err(DicomError::Unsupported {
                path: path.to_path_buf(),
                what: "the file changed while the series was read".into(),
            });
        }
    }
    let needed = header.frame_bytes();
    let value = match pixel.value {
        Some(v) if v.len() as u64 >= needed => v,
        Some(v) => {
            return Err(DicomError::TruncatedPixelData {
                path: path.to_path_buf(),
                needed,
                found: v.len() as u64,
            });
        }
        None => {
            return Err(DicomError::TruncatedPixelData {
                path: path.to_path_buf(),
                needed: u64::from(pixel.len),
                found: 0,
            });
        }
    };
    if out.len() != header.pixel_count() {
        return Err(DicomError::Unsupported {
            path: path.to_path_buf(),
            what: "the file changed while the series was read".into(),
        });
    }
    let ow = pixel.vr.as_ref().is_none_or(|vr| vr == b"OW");
    let big = syn.big;
    let layout = PixelLayout {
        bytes: info.bytes,
        big,
        swap_pairs: big && ow && info.bytes == 1,
        shift: info.shift,
        bits: info.bits,
        signed: info.signed,
    };
    parse::decode_pixels(value, &layout, out);
    Ok(header)
}

/// Allocates a buffer for `n` values of the type a header describes.
fn alloc_data(h: &DicomHeader, n: usize) -> VolumeData {
    match (h.bits_allocated, h.is_signed()) {
        (8, false) => vec![0u8; n].into(),
        (8, true) => vec![0i8; n].into(),
        (16, false) => vec![0u16; n].into(),
        (16, true) => vec![0i16; n].into(),
        (_, false) => vec![0u32; n].into(),
        (_, true) => vec![0i32; n].into(),
    }
}

/// Reads one DICOM image file with its pixels (masked to Bits Stored, sign-extended, in the
/// stored type, without the rescale).
pub fn read_dicom_slice(path: &Path) -> Result<DicomSlice, DicomError> {
    let bytes = std::fs::read(path).map_err(|e| DicomError::io(path, e))?;
    let header = match probe_bytes(&bytes, bytes.len() as u64, true) {
        Ok(Probe::Image(h)) => *h,
        Ok(Probe::NotImage) => {
            return Err(DicomError::NotAnImage {
                path: path.to_path_buf(),
            });
        }
        Ok(Probe::NotDicom(reason)) => {
            return Err(DicomError::NotDicom {
                path: path.to_path_buf(),
                reason,
            });
        }
        Err(e) => return Err(DicomError::parse(path, e)),
    };
    header.check_format(path)?;
    let mut data = alloc_data(&header, header.pixel_count());
    let header = decode_into(path, &bytes, Some(&header), &mut data)?;
    Ok(DicomSlice { header, data })
}

/// Decodes a file's pixels into a typed buffer of the right type and length.
fn decode_into(
    path: &Path,
    bytes: &[u8],
    expected: Option<&DicomHeader>,
    data: &mut VolumeData,
) -> Result<DicomHeader, DicomError> {
    match data {
        VolumeData::U8(v) => read_pixels_into(path, bytes, expected, v),
        VolumeData::I8(v) => read_pixels_into(path, bytes, expected, v),
        VolumeData::U16(v) => read_pixels_into(path, bytes, expected, v),
        VolumeData::I16(v) => read_pixels_into(path, bytes, expected, v),
        VolumeData::U32(v) => read_pixels_into(path, bytes, expected, v),
        VolumeData::I32(v) => read_pixels_into(path, bytes, expected, v),
        _ => Err(DicomError::Unsupported {
            path: path.to_path_buf(),
            what: "internal: unexpected buffer type".into(),
        }),
    }
}

/// The image files of a directory, probed.
struct Scan {
    images: Vec<(PathBuf, DicomHeader)>,
    skipped: usize,
}

/// Probes every regular file of a directory (sub-directories are ignored).
fn scan_dir(dir: &Path) -> Result<Scan, DicomError> {
    let meta = std::fs::metadata(dir).map_err(|e| DicomError::io(dir, e))?;
    if meta.is_file() {
        return Err(DicomError::SingleFile {
            path: dir.to_path_buf(),
        });
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DicomError::io(dir, e))? {
        let entry = entry.map_err(|e| DicomError::io(dir, e))?;
        let path = entry.path();
        // Follows symbolic links; broken links and special files are skipped.
        if std::fs::metadata(&path).is_ok_and(|m| m.is_file()) {
            files.push(path);
        }
    }
    files.sort();
    let probed: Vec<Result<Probe, DicomError>> = files.par_iter().map(|p| probe(p)).collect();
    let mut images = Vec::new();
    let mut skipped = 0;
    for (path, p) in files.into_iter().zip(probed) {
        match p? {
            Probe::Image(h) => images.push((path, *h)),
            Probe::NotDicom(_) | Probe::NotImage => skipped += 1,
        }
    }
    if images.is_empty() {
        return Err(DicomError::NoDicomFiles {
            dir: dir.to_path_buf(),
            skipped,
        });
    }
    Ok(Scan { images, skipped })
}

/// A series: its summary and the indices of its files in the scan.
struct Group {
    summary: SeriesSummary,
    members: Vec<usize>,
}

/// Groups image files by Series Instance UID, ordered by Series Number, then UID.
fn group_series(images: &[(PathBuf, DicomHeader)]) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    for (i, (_, h)) in images.iter().enumerate() {
        match groups.iter_mut().find(|g| g.summary.uid == h.series_uid) {
            Some(g) => {
                g.members.push(i);
                g.summary.slices += 1;
            }
            None => groups.push(Group {
                summary: SeriesSummary {
                    uid: h.series_uid.clone(),
                    description: h.series_description.clone(),
                    modality: h.modality.clone(),
                    series_number: h.series_number,
                    study_uid: h.study_uid.clone(),
                    slices: 1,
                    rows: h.rows,
                    columns: h.columns,
                },
                members: vec![i],
            }),
        }
    }
    groups.sort_by(|a, b| {
        let key = |g: &Group| (g.summary.series_number.is_none(), g.summary.series_number);
        key(a)
            .cmp(&key(b))
            .then_with(|| a.summary.uid.cmp(&b.summary.uid))
    });
    groups
}

/// Lists the image series of a directory (for `blobby info`): UID, description, modality,
/// slice count and image size, in the order [`DicomOptions::series`] indexes.
pub fn list_series(dir: &Path) -> Result<Vec<SeriesSummary>, DicomError> {
    let scan = scan_dir(dir)?;
    Ok(group_series(&scan.images)
        .into_iter()
        .map(|g| g.summary)
        .collect())
}

/// Checks that a property agrees across slices: finds the value most slices share and
/// reports the first slice that differs from it.
fn check_same<T>(
    slices: &[(&Path, &DicomHeader)],
    tag: u32,
    get: impl Fn(&DicomHeader) -> T,
    eq: impl Fn(&T, &T) -> bool,
    show: impl Fn(&T) -> String,
) -> Result<(), DicomError> {
    // (value, count, first slice index)
    let mut clusters: Vec<(T, usize, usize)> = Vec::new();
    for (i, (_, h)) in slices.iter().enumerate() {
        let v = get(h);
        match clusters.iter_mut().find(|c| eq(&c.0, &v)) {
            Some(c) => c.1 += 1,
            None => clusters.push((v, 1, i)),
        }
    }
    if clusters.len() <= 1 {
        return Ok(());
    }
    let mut best = 0;
    for (i, c) in clusters.iter().enumerate() {
        if c.1 > clusters[best].1 {
            best = i;
        }
    }
    let (common, count, first) = &clusters[best];
    for (path, h) in slices {
        let v = get(h);
        if !eq(common, &v) {
            return Err(DicomError::Inconsistent {
                path: path.to_path_buf(),
                reference: slices[*first].0.to_path_buf(),
                tag,
                found: show(&v),
                expected: show(common),
                count: *count,
            });
        }
    }
    Ok(())
}

/// Whether two float lists agree within `tol` (absolute), both absent counting as equal.
fn close<const N: usize>(a: &Option<[f64; N]>, b: &Option<[f64; N]>, tol: f64) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol),
        (None, None) => true,
        _ => false,
    }
}

fn show_list<const N: usize>(v: &Option<[f64; N]>) -> String {
    match v {
        Some(v) => v.iter().map(|&x| mm(x)).collect::<Vec<_>>().join("\\"),
        None => "absent".into(),
    }
}

/// Checks that every slice of a series has the same image format and frame.
fn check_consistent(slices: &[(&Path, &DicomHeader)]) -> Result<(), DicomError> {
    let u16_eq = |a: &u16, b: &u16| a == b;
    let u16_show = |v: &u16| v.to_string();
    check_same(
        slices,
        parse::tag(0x0028, 0x0010),
        |h| h.rows,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0011),
        |h| h.columns,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0100),
        |h| h.bits_allocated,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0101),
        |h| h.bits_stored,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0102),
        |h| h.high_bit,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0103),
        |h| h.pixel_representation,
        u16_eq,
        u16_show,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0004),
        |h| h.photometric.clone(),
        |a, b| a == b,
        |s| s.clone(),
    )?;
    check_same(
        slices,
        parse::tag(0x0020, 0x0037),
        |h| h.image_orientation,
        |a, b| close(a, b, 1e-4),
        show_list,
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x0030),
        |h| h.pixel_spacing,
        |a, b| match (a, b) {
            (Some(a), Some(b)) => a
                .iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-4 * x.abs().max(y.abs()).max(1.0)),
            (None, None) => true,
            _ => false,
        },
        show_list,
    )?;
    let rel = |a: &f64, b: &f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
    check_same(
        slices,
        parse::tag(0x0028, 0x1053),
        |h| h.rescale_slope,
        rel,
        |v| v.to_string(),
    )?;
    check_same(
        slices,
        parse::tag(0x0028, 0x1052),
        |h| h.rescale_intercept,
        rel,
        |v| v.to_string(),
    )?;
    Ok(())
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// The volume frame of a series.
#[derive(Debug)]
struct SeriesFrame {
    /// Slice indices in volume order (k = 0 first).
    order: Vec<usize>,
    /// World position of voxel (0, 0, 0).
    origin: [f64; 3],
    /// World step of each index axis.
    axes: [[f64; 3]; 3],
}

/// The volume frame of a consistent series: the slice order, the origin and the axes.
fn series_geometry(
    dir: &Path,
    slices: &[(&Path, &DicomHeader)],
    rel_tol: f64,
) -> Result<SeriesFrame, DicomError> {
    let (path0, h0) = slices[0];
    let missing = |path: &Path, g, e| DicomError::MissingTag {
        path: path.to_path_buf(),
        tag: parse::tag(g, e),
    };
    let iop = h0
        .image_orientation
        .ok_or_else(|| missing(path0, 0x0020, 0x0037))?;
    let ps = h0
        .pixel_spacing
        .ok_or_else(|| missing(path0, 0x0028, 0x0030))?;
    let bad_geometry = |message: String| DicomError::Geometry {
        path: path0.to_path_buf(),
        message,
    };
    let (r, c) = ([iop[0], iop[1], iop[2]], [iop[3], iop[4], iop[5]]);
    let (nr, nc) = (norm(r), norm(c));
    if (nr - 1.0).abs() > 0.01 || (nc - 1.0).abs() > 0.01 || dot(r, c).abs() > 0.01 {
        return Err(bad_geometry(format!(
            "Image Orientation (Patient) {} is not a pair of orthogonal unit vectors",
            show_list(&Some(iop))
        )));
    }
    if ps.iter().any(|&s| s <= 0.0) {
        return Err(bad_geometry(format!(
            "Pixel Spacing {} must be positive",
            show_list(&Some(ps))
        )));
    }
    let (r, c) = (r.map(|x| x / nr), c.map(|x| x / nc));
    let n = cross(r, c);
    let n = n.map(|x| x / norm(n));
    let mut placed = Vec::with_capacity(slices.len());
    for (i, (path, h)) in slices.iter().enumerate() {
        let p = h
            .image_position
            .ok_or_else(|| missing(path, 0x0020, 0x0032))?;
        placed.push((dot(n, p), h.instance_number, i, p));
    }
    placed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let path_of = |k: usize| slices[placed[k].2].0.to_path_buf();
    let mut gaps: Vec<f64> = Vec::with_capacity(placed.len());
    for k in 1..placed.len() {
        let gap = placed[k].0 - placed[k - 1].0;
        if gap < 1e-4 {
            return Err(DicomError::DuplicatePosition {
                dir: dir.to_path_buf(),
                z: placed[k].0,
                first: path_of(k - 1),
                second: path_of(k),
            });
        }
        gaps.push(gap);
    }
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let spacing = sorted[(sorted.len() - 1) / 2];
    let tol = (rel_tol * spacing).max(1e-4);
    for (k, &gap) in gaps.iter().enumerate() {
        if (gap - spacing).abs() <= tol {
            continue;
        }
        let ratio = (gap / spacing).round();
        let (from_z, to_z) = (placed[k].0, placed[k + 1].0);
        if ratio >= 2.0 && (gap - ratio * spacing).abs() <= tol * ratio {
            return Err(DicomError::MissingSlices {
                dir: dir.to_path_buf(),
                from_z,
                to_z,
                spacing,
                missing: ratio as usize - 1,
                before: path_of(k),
                after: path_of(k + 1),
            });
        }
        return Err(DicomError::NonUniformSpacing {
            dir: dir.to_path_buf(),
            from_z,
            to_z,
            spacing,
            before: path_of(k),
            after: path_of(k + 1),
        });
    }
    let last = placed.len() - 1;
    let origin = placed[0].3;
    let step = sub(placed[last].3, origin).map(|x| x / last as f64);
    for (k, item) in placed.iter().enumerate() {
        let expected: [f64; 3] = std::array::from_fn(|i| origin[i] + k as f64 * step[i]);
        let off = norm(sub(item.3, expected));
        if off > tol + 1e-3 * spacing {
            return Err(DicomError::Geometry {
                path: path_of(k),
                message: format!(
                    "Image Position (Patient) {} is {} mm off the line through the first and \
                     last slices",
                    show_list(&Some(item.3)),
                    mm(off)
                ),
            });
        }
    }
    let axes = [r.map(|x| x * ps[1]), c.map(|x| x * ps[0]), step];
    Ok(SeriesFrame {
        order: placed.iter().map(|p| p.2).collect(),
        origin,
        axes,
    })
}

/// Reads a directory of DICOM slices into a volume.
///
/// Every regular file in `dir` is probed; files that are not DICOM images are skipped and
/// counted in [`DicomSeries::skipped_files`]. When the directory holds several series,
/// `opts.series` selects one (by UID or 1-based index), else the error lists them. The
/// series must have at least 2 slices with the same size, format, orientation, pixel spacing
/// and rescale, evenly spaced along the slice normal. See the module docs for the frame.
pub fn read_dicom_series(dir: &Path, opts: &DicomOptions) -> Result<DicomSeries, DicomError> {
    let scan = scan_dir(dir)?;
    let groups = group_series(&scan.images);
    let group = match (&opts.series, groups.len()) {
        (None, 1) => &groups[0],
        (None, _) => {
            return Err(DicomError::MultipleSeries {
                dir: dir.to_path_buf(),
                series: groups.into_iter().map(|g| g.summary).collect(),
            });
        }
        (Some(sel), _) => {
            let by_uid = groups.iter().find(|g| g.summary.uid == sel.trim());
            let by_index = || {
                sel.trim()
                    .parse::<usize>()
                    .ok()
                    .and_then(|i| i.checked_sub(1))
                    .and_then(|i| groups.get(i))
            };
            match by_uid.or_else(by_index) {
                Some(g) => g,
                None => {
                    return Err(DicomError::UnknownSeries {
                        dir: dir.to_path_buf(),
                        selection: sel.clone(),
                        series: groups.into_iter().map(|g| g.summary).collect(),
                    });
                }
            }
        }
    };
    if group.members.len() < 2 {
        return Err(DicomError::TooFewSlices {
            dir: dir.to_path_buf(),
            uid: group.summary.uid.clone(),
            slices: group.members.len(),
        });
    }
    let slices: Vec<(&Path, &DicomHeader)> = group
        .members
        .iter()
        .map(|&i| (scan.images[i].0.as_path(), &scan.images[i].1))
        .collect();
    for (path, h) in &slices {
        h.check_format(path)?;
    }
    check_consistent(&slices)?;
    let SeriesFrame {
        order,
        origin,
        axes,
    } = series_geometry(dir, &slices, opts.spacing_tolerance)?;
    let ordered: Vec<(&Path, &DicomHeader)> = order.iter().map(|&i| slices[i]).collect();
    let h0 = ordered[0].1;
    let per_slice = h0.pixel_count();
    let nz = ordered.len();
    let dims = [usize::from(h0.columns), usize::from(h0.rows), nz];
    let total = per_slice
        .checked_mul(nz)
        .ok_or_else(|| DicomError::Volume {
            dir: dir.to_path_buf(),
            source: VolumeError::DimsOverflow { dims },
        })?;
    // Every file was checked to hold its slice's pixel bytes, so this allocation is backed
    // by data on disk.
    let mut data = alloc_data(h0, total);
    fill_slices(&mut data, per_slice, &ordered)?;
    let volume = Volume::new(dims, data)
        .map_err(|source| DicomError::Volume {
            dir: dir.to_path_buf(),
            source,
        })?
        .with_origin(origin)
        .with_axes(axes)
        .with_rescale(h0.rescale_slope, h0.rescale_intercept);
    volume
        .check_geometry()
        .map_err(|source| DicomError::Volume {
            dir: dir.to_path_buf(),
            source,
        })?;
    Ok(DicomSeries {
        series_uid: h0.series_uid.clone(),
        description: h0.series_description.clone(),
        modality: h0.modality.clone(),
        study_uid: h0.study_uid.clone(),
        photometric: h0.photometric.clone(),
        slices: nz,
        skipped_files: scan.skipped,
        files: ordered.iter().map(|(p, _)| p.to_path_buf()).collect(),
        volume,
    })
}

/// Reads the slices in parallel, each into its part of the volume buffer.
fn fill_slices(
    data: &mut VolumeData,
    per_slice: usize,
    ordered: &[(&Path, &DicomHeader)],
) -> Result<(), DicomError> {
    fn fill<T: FromWord>(
        out: &mut [T],
        per_slice: usize,
        ordered: &[(&Path, &DicomHeader)],
    ) -> Result<(), DicomError> {
        let results: Vec<Result<(), DicomError>> = out
            .par_chunks_mut(per_slice)
            .zip(ordered.par_iter())
            .map(|(chunk, (path, h))| {
                let bytes = std::fs::read(path).map_err(|e| DicomError::io(path, e))?;
                read_pixels_into(path, &bytes, Some(h), chunk).map(|_| ())
            })
            .collect();
        results.into_iter().collect()
    }
    match data {
        VolumeData::U8(v) => fill(v, per_slice, ordered),
        VolumeData::I8(v) => fill(v, per_slice, ordered),
        VolumeData::U16(v) => fill(v, per_slice, ordered),
        VolumeData::I16(v) => fill(v, per_slice, ordered),
        VolumeData::U32(v) => fill(v, per_slice, ordered),
        VolumeData::I32(v) => fill(v, per_slice, ordered),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(pos: [f64; 3]) -> DicomHeader {
        DicomHeader {
            transfer_syntax: TransferSyntax::ExplicitVrLittleEndian,
            sop_class_uid: String::new(),
            sop_instance_uid: String::new(),
            modality: "CT".into(),
            series_description: String::new(),
            study_uid: String::new(),
            series_uid: "1.2".into(),
            series_number: None,
            instance_number: None,
            image_position: Some(pos),
            image_orientation: Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
            pixel_spacing: Some([0.5, 0.25]),
            slice_thickness: None,
            spacing_between_slices: None,
            rows: 4,
            columns: 3,
            samples_per_pixel: 1,
            photometric: "MONOCHROME2".into(),
            number_of_frames: 1,
            bits_allocated: 16,
            bits_stored: 12,
            high_bit: 11,
            pixel_representation: 1,
            rescale_intercept: -1024.0,
            rescale_slope: 1.0,
        }
    }

    fn geometry(zs: &[f64]) -> Result<SeriesFrame, DicomError> {
        let headers: Vec<DicomHeader> = zs.iter().map(|&z| header([1.0, 2.0, z])).collect();
        let names: Vec<PathBuf> = (0..zs.len())
            .map(|i| PathBuf::from(format!("f{i}")))
            .collect();
        let slices: Vec<(&Path, &DicomHeader)> =
            names.iter().map(|p| p.as_path()).zip(&headers).collect();
        series_geometry(Path::new("dir"), &slices, 0.01)
    }

    #[test]
    fn slices_are_sorted_along_the_normal() {
        let f = geometry(&[4.0, 0.0, 2.0, 6.0]).unwrap();
        assert_eq!(f.order, vec![1, 2, 0, 3]);
        assert_eq!(f.origin, [1.0, 2.0, 0.0]);
        assert_eq!(f.axes, [[0.25, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 2.0]]);
    }

    #[test]
    fn gaps_duplicates_and_non_uniform_spacing() {
        let e = geometry(&[0.0, 2.0, 6.0, 8.0]).unwrap_err().to_string();
        assert!(e.contains("missing slice(s) between z=2 and z=6"), "{e}");
        assert!(e.contains("1 missing"), "{e}");
        let e = geometry(&[0.0, 2.0, 2.0, 4.0]).unwrap_err().to_string();
        assert!(e.contains("both at z=2"), "{e}");
        let e = geometry(&[0.0, 2.0, 4.0, 5.1]).unwrap_err().to_string();
        assert!(e.contains("non-uniform"), "{e}");
        // Within 1 %: accepted.
        geometry(&[0.0, 2.0, 4.01, 6.0]).unwrap();
    }

    #[test]
    fn odd_slices_are_named() {
        let mut hs: Vec<DicomHeader> = (0..4).map(|k| header([0.0, 0.0, k as f64])).collect();
        hs[2].rows = 5;
        let names: Vec<PathBuf> = (0..4).map(|i| PathBuf::from(format!("f{i}"))).collect();
        let slices: Vec<(&Path, &DicomHeader)> =
            names.iter().map(|p| p.as_path()).zip(&hs).collect();
        let e = check_consistent(&slices).unwrap_err().to_string();
        assert!(
            e.starts_with("f2: Rows (0028,0010) is 5 but 3 other"),
            "{e}"
        );
        hs[2].rows = 4;
        hs[0].rescale_intercept = 0.0;
        let slices: Vec<(&Path, &DicomHeader)> =
            names.iter().map(|p| p.as_path()).zip(&hs).collect();
        let e = check_consistent(&slices).unwrap_err().to_string();
        assert!(e.starts_with("f0: Rescale Intercept"), "{e}");
    }

    #[test]
    fn syntax_uids() {
        for t in TransferSyntax::ALL {
            assert_eq!(TransferSyntax::from_uid(t.uid()), Some(t));
        }
        assert_eq!(
            TransferSyntax::from_uid("1.2.840.10008.1.2.1\0"),
            Some(TransferSyntax::ExplicitVrLittleEndian)
        );
        assert_eq!(TransferSyntax::from_uid("1.2.840.10008.1.2.4.70"), None);
        assert_eq!(mm(2.0), "2");
        assert_eq!(mm(-0.00001), "0");
        assert_eq!(mm(1.25), "1.25");
    }
}
