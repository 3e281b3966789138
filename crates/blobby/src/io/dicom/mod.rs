//! DICOM (Part 10) images and series: files are parsed by dicom-rs (`dicom-object`) and
//! compressed pixel data decoded by `dicom-pixeldata`; blobby keeps its own series grouping,
//! slice ordering and checks on top (gaps, tilt, consistency), and a minimal writer.
//!
//! Supported:
//!
//! * Part 10 files (128-byte preamble + `DICM` + file meta group), and bare data sets without
//!   a preamble that start with a group 0x0008 element (implicit or explicit VR LE).
//! * Transfer syntaxes ([`TransferSyntax`]): the four native ones; with the default feature
//!   `dicom-codecs`, JPEG baseline and lossless (8 and 16 bits; 12-bit JPEG Extended is beyond
//!   the pure-Rust JPEG decoder and fails with a clear error), JPEG 2000 and RLE; JPEG-LS with
//!   the feature `jpeg-ls` (CharLS, needs CMake). Others fail with
//!   [`DicomError::UnsupportedTransferSyntax`], which names the syntax and the way out.
//!   A decoder's own failure on malformed data (some panic) is an error, not a crash.
//! * Grayscale images (`MONOCHROME1`/`MONOCHROME2`, one sample per pixel) with 8, 16 or 32
//!   bits allocated, signed or unsigned, single- or multi-frame. Samples are masked to Bits
//!   Stored (at High Bit) and sign-extended; the volume keeps the stored type (`int16`/
//!   `uint16` for 16-bit data, no `f32` copy) and Rescale Slope/Intercept become
//!   [`Volume::rescale`]. A MONOCHROME1 series is inverted within Bits Stored so that high
//!   values are bright, as in MONOCHROME2, and the same level means the same tissue.
//! * Multi-frame images: enhanced CT/MR (the Per-frame and Shared Functional Groups: plane
//!   position, orientation, pixel measures, pixel value transformation) and multi-frame
//!   images placed by Image Position and the Grid Frame Offset Vector (RT Dose) or the slice
//!   spacing. Each frame becomes a slice of the series.
//! * Elements stored with VR `UN` (unknown) hold their standard values as text.
//!
//! Before any volume memory is allocated, every file's size is checked against the pixel data
//! its header declares (all of it for native syntaxes, a bounded ratio for compressed ones),
//! and an RLE frame's header is checked before its decoder trusts it.
//!
//! Series ([`read_dicom_series`]): the path is a folder (searched with its sub-folders, as a
//! PACS export nests patient, study and series), a DICOMDIR (its folder is searched), or one
//! file (a multi-frame file is its own series; a single-frame file stands for its series in
//! its folder). Non-DICOM files and DICOM files without an image are skipped and counted.
//! Slices are grouped by Series Instance UID (one is chosen by its Series Number or UID) and
//! sorted along the slice normal (row cosine x column cosine). The world frame is the patient
//! frame as stored (LPS, mm): `origin` is the first slice's Image Position, `axes[0]` the
//! row cosine times the column spacing, `axes[1]` the column cosine times the row spacing,
//! and `axes[2]` the step between slice positions (the normal times the slice spacing, or a
//! sheared step for a gantry tilt). Slice positions must be evenly spaced: a gap of a whole
//! number of spacings is reported as missing slices.
//!
//! Not supported: color, overlays, palette and VOI LUTs, JPEG XL and HTJ2K, video syntaxes.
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

mod object;
mod parse;
mod write;

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use thiserror::Error;

use crate::volume::{Volume, VolumeData, VolumeError};
use object::Probe;
use parse::{FromWord, Syntax, tag_label};

pub use write::{
    CT_IMAGE_STORAGE, SlicePixels, SliceSpec, dicom_slice_bytes, write_dicom_series,
    write_dicom_slice,
};

/// The transfer syntaxes this module reads: the four native ones (which it also writes) and,
/// with the default feature `dicom-codecs`, the compressed ones dicom-rs decodes in Rust
/// (JPEG baseline, extended and lossless, JPEG 2000, RLE); JPEG-LS with the feature
/// `jpeg-ls` (CharLS, built with CMake).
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
    /// JPEG Baseline (Process 1), `1.2.840.10008.1.2.4.50`: lossy, 8 bits.
    JpegBaseline,
    /// JPEG Extended (Process 2 & 4), `1.2.840.10008.1.2.4.51`: lossy, 12 bits.
    JpegExtended,
    /// JPEG Lossless, Non-Hierarchical (Process 14), `1.2.840.10008.1.2.4.57`.
    JpegLossless,
    /// JPEG Lossless, First-Order Prediction (Process 14, SV1), `1.2.840.10008.1.2.4.70`.
    JpegLosslessSv1,
    /// JPEG-LS Lossless, `1.2.840.10008.1.2.4.80`.
    JpegLsLossless,
    /// JPEG-LS Near-Lossless, `1.2.840.10008.1.2.4.81`.
    JpegLsNearLossless,
    /// JPEG 2000 Lossless Only, `1.2.840.10008.1.2.4.90`.
    Jpeg2000Lossless,
    /// JPEG 2000, `1.2.840.10008.1.2.4.91`.
    Jpeg2000,
    /// RLE Lossless, `1.2.840.10008.1.2.5`.
    RleLossless,
}

impl TransferSyntax {
    /// The native (uncompressed) syntaxes, which [`write_dicom_series`] writes.
    pub const ALL: [TransferSyntax; 4] = [
        TransferSyntax::ImplicitVrLittleEndian,
        TransferSyntax::ExplicitVrLittleEndian,
        TransferSyntax::DeflatedExplicitVrLittleEndian,
        TransferSyntax::ExplicitVrBigEndian,
    ];

    /// The compressed syntaxes the reader knows (decoded when built with their codec).
    pub const COMPRESSED: [TransferSyntax; 9] = [
        TransferSyntax::JpegBaseline,
        TransferSyntax::JpegExtended,
        TransferSyntax::JpegLossless,
        TransferSyntax::JpegLosslessSv1,
        TransferSyntax::JpegLsLossless,
        TransferSyntax::JpegLsNearLossless,
        TransferSyntax::Jpeg2000Lossless,
        TransferSyntax::Jpeg2000,
        TransferSyntax::RleLossless,
    ];

    /// The UID.
    pub fn uid(self) -> &'static str {
        match self {
            TransferSyntax::ImplicitVrLittleEndian => "1.2.840.10008.1.2",
            TransferSyntax::ExplicitVrLittleEndian => "1.2.840.10008.1.2.1",
            TransferSyntax::DeflatedExplicitVrLittleEndian => "1.2.840.10008.1.2.1.99",
            TransferSyntax::ExplicitVrBigEndian => "1.2.840.10008.1.2.2",
            TransferSyntax::JpegBaseline => "1.2.840.10008.1.2.4.50",
            TransferSyntax::JpegExtended => "1.2.840.10008.1.2.4.51",
            TransferSyntax::JpegLossless => "1.2.840.10008.1.2.4.57",
            TransferSyntax::JpegLosslessSv1 => "1.2.840.10008.1.2.4.70",
            TransferSyntax::JpegLsLossless => "1.2.840.10008.1.2.4.80",
            TransferSyntax::JpegLsNearLossless => "1.2.840.10008.1.2.4.81",
            TransferSyntax::Jpeg2000Lossless => "1.2.840.10008.1.2.4.90",
            TransferSyntax::Jpeg2000 => "1.2.840.10008.1.2.4.91",
            TransferSyntax::RleLossless => "1.2.840.10008.1.2.5",
        }
    }

    /// The standard name.
    pub fn name(self) -> &'static str {
        match self {
            TransferSyntax::ImplicitVrLittleEndian => "Implicit VR Little Endian",
            TransferSyntax::ExplicitVrLittleEndian => "Explicit VR Little Endian",
            TransferSyntax::DeflatedExplicitVrLittleEndian => "Deflated Explicit VR Little Endian",
            TransferSyntax::ExplicitVrBigEndian => "Explicit VR Big Endian",
            TransferSyntax::JpegBaseline => "JPEG Baseline (Process 1)",
            TransferSyntax::JpegExtended => "JPEG Extended (Process 2 & 4)",
            TransferSyntax::JpegLossless => "JPEG Lossless, Non-Hierarchical (Process 14)",
            TransferSyntax::JpegLosslessSv1 => "JPEG Lossless, First-Order Prediction",
            TransferSyntax::JpegLsLossless => "JPEG-LS Lossless",
            TransferSyntax::JpegLsNearLossless => "JPEG-LS Near-Lossless",
            TransferSyntax::Jpeg2000Lossless => "JPEG 2000 Lossless Only",
            TransferSyntax::Jpeg2000 => "JPEG 2000",
            TransferSyntax::RleLossless => "RLE Lossless",
        }
    }

    /// The syntax of a UID (padding trimmed), if this reader knows it.
    pub fn from_uid(uid: &str) -> Option<Self> {
        let uid = uid.trim_matches(|c: char| c == ' ' || c == '\0');
        TransferSyntax::ALL
            .into_iter()
            .chain(TransferSyntax::COMPRESSED)
            .find(|t| t.uid() == uid)
    }

    /// Whether the pixel data is compressed (encapsulated).
    pub fn is_compressed(self) -> bool {
        TransferSyntax::COMPRESSED.contains(&self)
    }

    /// Whether this build decodes the syntax (the native ones always; compressed ones with
    /// their codec's feature).
    pub fn is_decoded(self) -> bool {
        match self {
            TransferSyntax::JpegLsLossless | TransferSyntax::JpegLsNearLossless => {
                cfg!(feature = "jpeg-ls")
            }
            t if t.is_compressed() => cfg!(feature = "dicom-codecs"),
            _ => true,
        }
    }

    /// Byte order and VR encoding of the data set (the writer's).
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

/// What a build would need for a syntax it knows but does not decode.
fn codec_hint(uid: &str) -> &'static str {
    match TransferSyntax::from_uid(uid) {
        Some(TransferSyntax::JpegLsLossless | TransferSyntax::JpegLsNearLossless) => {
            " by this build (JPEG-LS needs blobby built with `--features jpeg-ls`, which requires CMake)"
        }
        Some(t) if t.is_compressed() => {
            " by this build (it was built without the default feature `dicom-codecs`)"
        }
        _ => "",
    }
}

/// Formats a list of series for messages, one per line, numbered from 1.
fn fmt_series_list(series: &[SeriesSummary]) -> String {
    series.iter().map(|s| format!("\n  - {s}")).collect()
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
    /// The file does not parse as DICOM (dicom-rs's message).
    #[error("{}: cannot read the DICOM file: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Compressed pixel data that does not decode.
    #[error("{}: cannot decode the {} pixel data: {message}", path.display(), syntax.name())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Its transfer syntax.
        syntax: TransferSyntax,
        /// The decoder's message.
        message: String,
    },
    /// A transfer syntax this build does not decode.
    #[error(
        "{}: {} is not supported{}; convert with e.g. `gdcmconv --raw`",
        path.display(), fmt_syntax(uid, *name), codec_hint(uid)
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
    /// The directory holds no DICOM image.
    #[error(
        "{}: no DICOM image files found ({skipped} other file(s) skipped, sub-folders included)",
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
        "{}: holds {} series; choose one by its Series Number or Series Instance UID:{}",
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
        "{}: no series has the Series Number or Series Instance UID {selection:?}; the {} series:{}",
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
    /// Several series have the selected Series Number.
    #[error(
        "{}: {} series have the Series Number {selection}; choose one by its Series Instance UID:{}",
        dir.display(), series.len(), fmt_series_list(series)
    )]
    AmbiguousSeries {
        /// The directory.
        dir: PathBuf,
        /// The selection given.
        selection: String,
        /// The series with that number.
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
    /// Which frame of its file this header describes (0 for single-frame files; in a series
    /// read from a multi-frame file each frame gets its own header with its own position).
    pub frame: u32,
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
    /// The series to read when the files hold several: its Series Instance UID, or its
    /// Series Number (an error when several series share it).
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
    /// Selects a series by Series Instance UID or Series Number.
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
    /// Photometric Interpretation of the volume: `MONOCHROME2` (high values bright), also for
    /// a MONOCHROME1 series, whose samples are inverted ([`DicomSeries::inverted_monochrome1`]).
    pub photometric: String,
    /// Whether the series was MONOCHROME1 and its samples were inverted within Bits Stored
    /// (`v -> min + max - v` of the stored range) before the rescale.
    pub inverted_monochrome1: bool,
    /// Series Number.
    pub series_number: Option<i64>,
    /// Number of slices (`volume.dims[2]`).
    pub slices: usize,
    /// Files in the directory that were skipped: not DICOM, or DICOM without pixel data.
    pub skipped_files: usize,
    /// Files in the folder that could not be read (a broken DICOM file, no permission),
    /// each with why: skipped, and worth a warning.
    pub unreadable_files: Vec<String>,
    /// The slice files in volume order (k = 0 first).
    pub files: Vec<PathBuf>,
}

/// Reads the header of one DICOM image file, without its pixel data.
pub fn read_dicom_header(path: &Path) -> Result<DicomHeader, DicomError> {
    match object::probe(path)? {
        Probe::Image(h, _) => Ok(*h),
        Probe::NotImage => Err(DicomError::NotAnImage {
            path: path.to_path_buf(),
        }),
        Probe::NotDicom(reason) => Err(DicomError::NotDicom {
            path: path.to_path_buf(),
            reason,
        }),
    }
}

/// Runs `$body` on the typed vector of one of the sample types DICOM images have (8, 16 or
/// 32 bits, signed or not); other types (never allocated here) are an internal error.
macro_rules! dicom_data {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            VolumeData::U8($v) => $body,
            VolumeData::I8($v) => $body,
            VolumeData::U16($v) => $body,
            VolumeData::I16($v) => $body,
            VolumeData::U32($v) => $body,
            VolumeData::I32($v) => $body,
            _ => Err(DicomError::Unsupported {
                path: PathBuf::new(),
                what: "internal: unexpected buffer type".into(),
            }),
        }
    };
}

/// Allocates a buffer for `n` values of the type a header describes.
fn alloc_data(path: &Path, h: &DicomHeader, n: usize) -> Result<VolumeData, DicomError> {
    let size = u64::from(h.bits_allocated.div_ceil(8).clamp(1, 4));
    crate::limits::check_io((n as u64).saturating_mul(size), || format!("{n} voxels"))
        .map_err(|e| DicomError::io(path, e))?;
    Ok(match (h.bits_allocated, h.is_signed()) {
        (8, false) => vec![0u8; n].into(),
        (8, true) => vec![0i8; n].into(),
        (16, false) => vec![0u16; n].into(),
        (16, true) => vec![0i16; n].into(),
        (_, false) => vec![0u32; n].into(),
        (_, true) => vec![0i32; n].into(),
    })
}

/// Refuses a transfer syntax this build cannot decode.
fn check_decodable(path: &Path, h: &DicomHeader) -> Result<(), DicomError> {
    if h.transfer_syntax.is_decoded() {
        return Ok(());
    }
    Err(DicomError::UnsupportedTransferSyntax {
        path: path.to_path_buf(),
        uid: h.transfer_syntax.uid().to_owned(),
        name: Some(h.transfer_syntax.name()),
    })
}

/// Decodes frame `frame` of an opened file into a typed buffer of the right type and length.
fn decode_into(
    path: &Path,
    obj: &dicom_object::DefaultDicomObject,
    px: &object::Pixels,
    h: &DicomHeader,
    frame: u32,
    data: &mut [impl FromWord],
) -> Result<(), DicomError> {
    object::decode_frame(path, obj, px, h, frame, data)
}

/// Reads one DICOM image file with its pixels (the first frame of a multi-frame file),
/// masked to Bits Stored, sign-extended, in the stored type, without the rescale and, for
/// MONOCHROME1, not inverted.
pub fn read_dicom_slice(path: &Path) -> Result<DicomSlice, DicomError> {
    // The header first: its checks (the file holds the declared pixels) come before the
    // pixel data is read.
    object::probe(path)?;
    let obj = object::open(path, false)?.map_err(|reason| DicomError::NotDicom {
        path: path.to_path_buf(),
        reason,
    })?;
    let header = match object::header(path, &obj)? {
        Probe::Image(h, _) => *h,
        Probe::NotImage | Probe::NotDicom(_) => {
            return Err(DicomError::NotAnImage {
                path: path.to_path_buf(),
            });
        }
    };
    header.check_format(path)?;
    check_decodable(path, &header)?;
    let px = object::pixels(path, &obj, &header)?;
    let mut data = alloc_data(path, &header, header.pixel_count())?;
    dicom_data!(&mut data, v => decode_into(path, &obj, &px, &header, 0, v))?;
    Ok(DicomSlice { header, data })
}

/// The image frames found under a path, probed: one entry per frame (a multi-frame file
/// gives several, each with its frame's position).
struct Scan {
    images: Vec<(PathBuf, DicomHeader)>,
    skipped: usize,
    /// Files of a folder that could not be read, with why (skipped, with a warning).
    unreadable: Vec<DicomError>,
}

/// Folders are searched this deep (a PACS export nests patient, study, series).
const MAX_DEPTH: usize = 16;

/// The regular files below `dir`, sorted, in sub-folders too (symbolic links to files are
/// followed when they lead to a file below `dir`, or anywhere with
/// [`crate::limits::allow_outside_data`]; links to folders are not, so no loop is possible).
fn collect_files(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), DicomError> {
    let top = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    collect_below(&top, dir, depth, out)
}

fn collect_below(
    top: &Path,
    dir: &Path,
    depth: usize,
    out: &mut Vec<PathBuf>,
) -> Result<(), DicomError> {
    let mut entries = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DicomError::io(dir, e))? {
        let entry = entry.map_err(|e| DicomError::io(dir, e))?;
        entries.push(entry.path());
    }
    entries.sort();
    for path in entries {
        let is_link_or_dir = std::fs::symlink_metadata(&path)
            .map(|m| (m.file_type().is_symlink(), m.is_dir()))
            .unwrap_or((false, false));
        match is_link_or_dir {
            (false, true) if depth < MAX_DEPTH => collect_below(top, &path, depth + 1, out)?,
            (false, true) => {}
            (link, _) => {
                // Follows symbolic links to files within the folder; broken links, links out
                // and special files are skipped.
                let within = !link
                    || crate::limits::allow_outside_data()
                    || path.canonicalize().is_ok_and(|c| c.starts_with(top));
                if within && std::fs::metadata(&path).is_ok_and(|m| m.is_file()) {
                    out.push(path);
                }
            }
        }
    }
    Ok(())
}

/// Whether a path names a DICOMDIR (the index file of DICOM media).
fn is_dicomdir(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.eq_ignore_ascii_case("DICOMDIR"))
}

/// The files a path stands for: a folder's files (sub-folders too); a DICOMDIR's folder.
fn files_of(path: &Path) -> Result<Vec<PathBuf>, DicomError> {
    let meta = std::fs::metadata(path).map_err(|e| DicomError::io(path, e))?;
    let dir = if meta.is_dir() {
        path.to_path_buf()
    } else if is_dicomdir(path) {
        path.parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf()
    } else {
        return Ok(vec![path.to_path_buf()]);
    };
    let mut files = Vec::new();
    collect_files(&dir, 0, &mut files)?;
    Ok(files)
}

/// Probes files in parallel; images are expanded into their frames. With `tolerant`, a file
/// that fails to parse is skipped like a non-DICOM one (the siblings of a file a series is
/// opened from: only the files of its series matter); otherwise it is listed as unreadable
/// (one broken or unreadable file in a folder costs no series).
fn probe_files(files: Vec<PathBuf>, tolerant: bool) -> Result<Scan, DicomError> {
    let probed: Vec<Result<Probe, DicomError>> =
        files.par_iter().map(|p| object::probe(p)).collect();
    let mut images = Vec::new();
    let mut skipped = 0;
    let mut unreadable = Vec::new();
    for (path, p) in files.into_iter().zip(probed) {
        match p {
            Ok(Probe::Image(h, frames)) => {
                for f in frames {
                    let mut fh = (*h).clone();
                    fh.frame = f.index;
                    fh.image_position = f.position;
                    fh.image_orientation = f.orientation.or(h.image_orientation);
                    images.push((path.clone(), fh));
                }
            }
            Ok(Probe::NotDicom(_) | Probe::NotImage) => skipped += 1,
            Err(_) if tolerant => skipped += 1,
            Err(e) => unreadable.push(e),
        }
    }
    Ok(Scan {
        images,
        skipped,
        unreadable,
    })
}

/// The image frames a path stands for: every image file below a folder (or a DICOMDIR's
/// folder); for a single file, the file itself when it holds several frames, else the series
/// it belongs to in its folder (as viewers open a series from one of its files).
fn scan(path: &Path) -> Result<Scan, DicomError> {
    let files = files_of(path)?;
    let single = files.len() == 1 && files[0] == path;
    let mut scan = probe_files(files, false)?;
    if single {
        if let Some(e) = scan.unreadable.pop() {
            return Err(e);
        }
        let Some((_, h)) = scan.images.first() else {
            return Err(match object::probe(path)? {
                Probe::NotDicom(reason) => DicomError::NotDicom {
                    path: path.to_path_buf(),
                    reason,
                },
                _ => DicomError::NotAnImage {
                    path: path.to_path_buf(),
                },
            });
        };
        if h.number_of_frames == 1 {
            let uid = h.series_uid.clone();
            let dir = path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            let mut siblings = Vec::new();
            collect_files(dir, MAX_DEPTH, &mut siblings)?;
            let mut all = probe_files(siblings, true)?;
            all.images.retain(|(_, h)| h.series_uid == uid);
            return Ok(all);
        }
    }
    if scan.images.is_empty() {
        // Nothing else to read: the reason a file failed is the most useful message.
        if let Some(e) = scan.unreadable.into_iter().next() {
            return Err(e);
        }
        return Err(DicomError::NoDicomFiles {
            dir: path.to_path_buf(),
            skipped: scan.skipped,
        });
    }
    Ok(scan)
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
    let scan = scan(dir)?;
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

/// Reads a DICOM series into a volume, from a folder (with its sub-folders), a DICOMDIR, or
/// one file (see the module docs).
///
/// Every regular file found is probed; files that are not DICOM images are skipped and
/// counted in [`DicomSeries::skipped_files`]. When the files hold several series,
/// `opts.series` selects one (by Series Instance UID or Series Number), else the error lists
/// them. The
/// series must have at least 2 slices with the same size, format, orientation, pixel spacing
/// and rescale, evenly spaced along the slice normal. See the module docs for the frame.
pub fn read_dicom_series(dir: &Path, opts: &DicomOptions) -> Result<DicomSeries, DicomError> {
    let mut scan = scan(dir)?;
    let unreadable: Vec<String> = scan.unreadable.iter().map(|e| e.to_string()).collect();
    let first_unreadable = scan.unreadable.drain(..).next();
    // A series that cannot be made while a file could not be read (a missing slice, most
    // likely that file): the file's own error says more.
    assemble_series(dir, opts, scan, unreadable).map_err(|e| first_unreadable.unwrap_or(e))
}

fn assemble_series(
    dir: &Path,
    opts: &DicomOptions,
    scan: Scan,
    unreadable_files: Vec<String>,
) -> Result<DicomSeries, DicomError> {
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
            let sel_t = sel.trim();
            let by_uid: Vec<&Group> = groups.iter().filter(|g| g.summary.uid == sel_t).collect();
            let by_number: Vec<&Group> = match sel_t.parse::<i64>() {
                Ok(n) => groups
                    .iter()
                    .filter(|g| g.summary.series_number == Some(n))
                    .collect(),
                Err(_) => Vec::new(),
            };
            match (by_uid.first().copied(), by_number.as_slice()) {
                (Some(g), _) | (None, &[g]) => g,
                (None, []) => {
                    return Err(DicomError::UnknownSeries {
                        dir: dir.to_path_buf(),
                        selection: sel.clone(),
                        series: groups.into_iter().map(|g| g.summary).collect(),
                    });
                }
                (None, _) => {
                    return Err(DicomError::AmbiguousSeries {
                        dir: dir.to_path_buf(),
                        selection: sel.clone(),
                        series: by_number.iter().map(|g| g.summary.clone()).collect(),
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
    let mut data = alloc_data(dir, h0, total)?;
    fill_slices(&mut data, per_slice, &ordered)?;
    // MONOCHROME1 shows high values dark: inverted, the same level means the same tissue as
    // in MONOCHROME2 images.
    let inverted = h0.photometric == "MONOCHROME1";
    if inverted {
        invert_stored(&mut data, h0.bits_stored, h0.is_signed());
    }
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
        photometric: if inverted {
            "MONOCHROME2".into()
        } else {
            h0.photometric.clone()
        },
        inverted_monochrome1: inverted,
        series_number: h0.series_number,
        slices: nz,
        skipped_files: scan.skipped,
        unreadable_files,
        files: ordered.iter().map(|(p, _)| p.to_path_buf()).collect(),
        volume,
    })
}

/// Inverts stored samples within the range of `bits` bits: `v -> lo + hi - v`.
fn invert_stored(data: &mut VolumeData, bits: u16, signed: bool) {
    let bits = u32::from(bits.clamp(1, 32));
    let (lo, hi): (i64, i64) = if signed {
        (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
    } else {
        (0, (1i64 << bits) - 1)
    };
    let _ = dicom_data!(data, v => {
        for x in v.iter_mut() {
            *x = (lo + hi - i64::from(*x)) as _;
        }
        Ok(())
    });
}

/// Reads the frames in parallel, each into its part of the volume buffer; a file is opened
/// and decoded once for all of its frames.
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
        // The volume's slots, handed to the files that hold them.
        type Slots<'a, T> = Vec<(&'a DicomHeader, &'a mut [T])>;
        let mut files: Vec<(&Path, Slots<'_, T>)> = Vec::new();
        for ((path, h), chunk) in ordered.iter().zip(out.chunks_mut(per_slice)) {
            match files.iter_mut().find(|(p, _)| p == path) {
                Some((_, slots)) => slots.push((h, chunk)),
                None => files.push((path, vec![(h, chunk)])),
            }
        }
        let results: Vec<Result<(), DicomError>> = files
            .into_par_iter()
            .map(|(path, slots)| {
                let obj = object::open(path, false)?.map_err(|reason| DicomError::NotDicom {
                    path: path.to_path_buf(),
                    reason,
                })?;
                let px = object::pixels(path, &obj, slots[0].0)?;
                for (h, chunk) in slots {
                    decode_into(path, &obj, &px, h, h.frame, chunk)?;
                }
                Ok(())
            })
            .collect();
        results.into_iter().collect()
    }
    dicom_data!(data, v => fill(v, per_slice, ordered))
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
            frame: 0,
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
        for t in TransferSyntax::ALL
            .into_iter()
            .chain(TransferSyntax::COMPRESSED)
        {
            assert_eq!(TransferSyntax::from_uid(t.uid()), Some(t));
            assert_eq!(t.is_compressed(), TransferSyntax::COMPRESSED.contains(&t));
        }
        assert_eq!(
            TransferSyntax::from_uid("1.2.840.10008.1.2.1\0"),
            Some(TransferSyntax::ExplicitVrLittleEndian)
        );
        assert_eq!(
            TransferSyntax::from_uid("1.2.840.10008.1.2.4.70"),
            Some(TransferSyntax::JpegLosslessSv1)
        );
        // Video: known by name, not read.
        assert_eq!(TransferSyntax::from_uid("1.2.840.10008.1.2.4.100"), None);
        assert_eq!(mm(2.0), "2");
        assert_eq!(mm(-0.00001), "0");
        assert_eq!(mm(1.25), "1.25");
    }
}
