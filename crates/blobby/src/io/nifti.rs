//! NIfTI-1 and NIfTI-2 volumes (<https://nifti.nimh.nih.gov/nifti-1/>): a reader for
//! single files (`.nii`, `.nii.gz`) and header/image pairs (`.hdr` + `.img`, either of them
//! gzipped), and a writer.
//!
//! Reader:
//!
//! * NIfTI-1 (348-byte header, magic `n+1\0` single file or `ni1\0` pair) and NIfTI-2
//!   (540-byte header, magic `n+2\0\r\n\x1a\n` or `ni2\0\r\n\x1a\n`). The byte order is
//!   detected from `sizeof_hdr`. Gzip is detected from the file contents, not the name.
//! * Data types uint8, int8, int16, uint16, int32, uint32, int64, uint64, float32, float64;
//!   others (complex, RGB, float128, binary) are refused with an error naming the code.
//! * `dim[0]` must be 3, or 4 with `dim[4] == 1`.
//! * Frame, as NIfTI chooses it: the sform (`srow_x/y/z`) when `sform_code > 0`, else the
//!   qform (quaternion `b, c, d`, `qoffset`, `qfac` = sign of `pixdim[0]`) when
//!   `qform_code > 0`, else `pixdim` scaling with origin 0 (NIfTI's "method 1"). The world
//!   frame is NIfTI's RAS+ (in the file's units, normally mm), kept as stored.
//! * `scl_slope`/`scl_inter` become [`Volume::rescale`] when the slope is finite and not 0.
//! * `vox_offset` must be at least the header size (plus the 4 extension bytes for a single
//!   file), and the data must end exactly at the end of the (decompressed) file: a shorter
//!   file is a truncated error, a longer one a size mismatch error.
//!
//! Every size is checked before any voxel memory is allocated: against the file length for
//! uncompressed data, and against deflate's maximal expansion (1032:1) for gzip; a gzip
//! stream is decompressed straight into the voxel buffer and never beyond the declared size
//! plus one byte.
//!
//! Writer ([`write_nifti`], [`write_nifti_with`]): NIfTI-1 (or NIfTI-2 with
//! [`NiftiWriteOptions::version`]), `.nii`, `.nii.gz`, `.hdr`/`.img` or `.hdr.gz`/`.img.gz`
//! by the file name; the sform and the qform both describe the frame (the qform only when
//! the axes are orthogonal), `scl_slope`/`scl_inter` hold the rescale. NIfTI-1 stores these
//! as 32-bit floats, so values not representable in `f32` are rounded.
//!
//! ```
//! use blobby::io::nifti::{read_nifti, write_nifti};
//! use blobby::volume::Volume;
//!
//! let dir = std::env::temp_dir().join(format!("blobby-nifti-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("ramp.nii.gz");
//! let vol = Volume::new([4, 3, 2], (0..24i16).collect::<Vec<_>>())
//!     .unwrap()
//!     .with_spacing([0.5, 0.5, 2.0])
//!     .with_origin([-1.0, 2.0, 3.0]);
//! write_nifti(&path, &vol).unwrap();
//! let back = read_nifti(&path).unwrap();
//! assert_eq!(back.data, vol.data);
//! assert_eq!(back.index_to_world([1.0, 1.0, 1.0]), [-0.5, 2.5, 5.0]);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::io::raw::{
    StreamFailure, UNKNOWN_LENGTH_CAPACITY, classify_decoder_error, deflate_can_hold, has_more,
    read_full, read_values, skip_bytes, voxel_count_u64, write_values,
};
use crate::volume::{Endian, ScalarType, Volume, VolumeError, det3, fmt_dims};

/// Size of a NIfTI-1 header.
pub const NIFTI1_HEADER_SIZE: usize = 348;

/// Size of a NIfTI-2 header.
pub const NIFTI2_HEADER_SIZE: usize = 540;

/// Errors from reading or writing NIfTI files. Every message names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum NiftiError {
    /// An I/O error on a file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// Not a NIfTI file, or a malformed or contradictory header.
    #[error("{}: invalid NIfTI header: {message}", path.display())]
    Header {
        /// The header file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A valid NIfTI feature this reader (or writer) does not handle.
    #[error("{}: unsupported NIfTI file: {what}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        what: String,
    },
    /// The file ends before the data the header declares.
    #[error(
        "NIfTI data in {} is truncated: {declared} at vox_offset {vox_offset} need {needed} bytes, found {found}",
        path.display()
    )]
    Truncated {
        /// The data file.
        path: PathBuf,
        /// The declared data, e.g. `40x36x32 int16`.
        declared: String,
        /// The data offset.
        vox_offset: u64,
        /// Bytes needed (offset + data).
        needed: u64,
        /// Bytes present (decompressed, for gzip).
        found: u64,
    },
    /// The file holds more bytes than the header declares.
    #[error(
        "{}: the header declares {declared} at vox_offset {vox_offset} ({needed} bytes in all) \
         but the file holds {found} bytes: the dimensions or data type contradict the file size",
        path.display()
    )]
    SizeMismatch {
        /// The data file.
        path: PathBuf,
        /// The declared data, e.g. `40x36x32 int16`.
        declared: String,
        /// The data offset.
        vox_offset: u64,
        /// Bytes needed (offset + data).
        needed: u64,
        /// Bytes present.
        found: u64,
    },
    /// The compressed data is corrupt, inflates beyond the declared size, or declares more
    /// than it can hold.
    #[error("{}: {message}", path.display())]
    Compressed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The image file of a `.hdr`/`.img` pair cannot be opened.
    #[error("{}: cannot open the image file {} of the header/image pair: {source}", path.display(), image.display())]
    ImageFile {
        /// The header file.
        path: PathBuf,
        /// The image file tried.
        image: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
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

/// How the frame of a NIfTI volume was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameSource {
    /// `sform_code > 0`: the affine rows `srow_x/y/z`.
    Sform,
    /// `qform_code > 0` (and no sform): the quaternion, `qoffset`, `pixdim` and `qfac`.
    Qform,
    /// Neither: `pixdim` scaling, origin 0.
    Pixdim,
}

/// The fields of a NIfTI-1 or NIfTI-2 header that the reader uses (NIfTI-1 values are
/// widened to the NIfTI-2 types).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct NiftiHeader {
    /// 1 or 2.
    pub version: u8,
    /// The byte order of the header and data.
    pub endian: Endian,
    /// Whether header and data share one file (`n+1`/`n+2`), rather than a `.hdr`/`.img`
    /// pair (`ni1`/`ni2`).
    pub single_file: bool,
    /// `dim[0..8]`.
    pub dim: [i64; 8],
    /// The datatype code.
    pub datatype: i32,
    /// Bits per voxel.
    pub bitpix: i32,
    /// `pixdim[0..8]` (`pixdim[0]` is `qfac`).
    pub pixdim: [f64; 8],
    /// Byte offset of the data (in the image file for a pair).
    pub vox_offset: f64,
    /// Data scaling slope (0: no scaling).
    pub scl_slope: f64,
    /// Data scaling intercept.
    pub scl_inter: f64,
    /// Units of space (bits 0-2) and time (bits 3-5).
    pub xyzt_units: i32,
    /// `qform_code`.
    pub qform_code: i32,
    /// `sform_code`.
    pub sform_code: i32,
    /// Quaternion `b, c, d`.
    pub quatern: [f64; 3],
    /// `qoffset_x, y, z`.
    pub qoffset: [f64; 3],
    /// `srow_x`, `srow_y`, `srow_z`.
    pub srow: [[f64; 4]; 3],
    /// The `descrip` text (up to the first NUL, lossy UTF-8).
    pub descrip: String,
}

impl NiftiHeader {
    /// Size of the header in bytes (348 or 540).
    pub fn header_size(&self) -> usize {
        if self.version == 1 {
            NIFTI1_HEADER_SIZE
        } else {
            NIFTI2_HEADER_SIZE
        }
    }

    /// The scalar type of the datatype code, if supported.
    pub fn scalar_type(&self) -> Option<ScalarType> {
        scalar_of_code(self.datatype)
    }

    /// The frame NIfTI prescribes: `(source, origin, axes)` with `axes[a]` the world step
    /// of index axis `a`. Not checked for finiteness or degeneracy.
    pub fn frame(&self) -> (FrameSource, [f64; 3], [[f64; 3]; 3]) {
        if self.sform_code > 0 {
            let s = &self.srow;
            let axes = [0, 1, 2].map(|a| [s[0][a], s[1][a], s[2][a]]);
            (FrameSource::Sform, [s[0][3], s[1][3], s[2][3]], axes)
        } else if self.qform_code > 0 {
            let [b, c, d] = self.quatern;
            let mut a2 = 1.0 - (b * b + c * c + d * d);
            let (mut b, mut c, mut d) = (b, c, d);
            if a2 < 1e-7 {
                // Rounding put the quaternion on (or past) the unit sphere: a = 0 and
                // (b, c, d) normalised, as nifti1_io does.
                let n = (b * b + c * c + d * d).sqrt();
                if n > 0.0 {
                    (b, c, d) = (b / n, c / n, d / n);
                }
                a2 = 0.0;
            }
            let a = a2.sqrt();
            let r = [
                [
                    a * a + b * b - c * c - d * d,
                    2.0 * (b * c - a * d),
                    2.0 * (b * d + a * c),
                ],
                [
                    2.0 * (b * c + a * d),
                    a * a + c * c - b * b - d * d,
                    2.0 * (c * d - a * b),
                ],
                [
                    2.0 * (b * d - a * c),
                    2.0 * (c * d + a * b),
                    a * a + d * d - c * c - b * b,
                ],
            ];
            let pos = |x: f64| if x > 0.0 { x } else { 1.0 };
            let qfac = if self.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
            let step = [
                pos(self.pixdim[1]),
                pos(self.pixdim[2]),
                pos(self.pixdim[3]) * qfac,
            ];
            let axes = [0, 1, 2].map(|col| [0, 1, 2].map(|row| r[row][col] * step[col]));
            (FrameSource::Qform, self.qoffset, axes)
        } else {
            let s = [1, 2, 3].map(|a| {
                let p = self.pixdim[a].abs();
                if p > 0.0 && p.is_finite() { p } else { 1.0 }
            });
            let axes = [[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]];
            (FrameSource::Pixdim, [0.0; 3], axes)
        }
    }

    /// The rescale `(slope, intercept)` to apply, or `None` for no scaling (slope 0 or not
    /// finite).
    pub fn rescale(&self) -> Option<(f64, f64)> {
        let s = self.scl_slope;
        if s == 0.0 || !s.is_finite() {
            return None;
        }
        let i = if self.scl_inter.is_finite() {
            self.scl_inter
        } else {
            0.0
        };
        Some((s, i))
    }
}

/// NIfTI datatype code of a scalar type.
fn code_of(t: ScalarType) -> i16 {
    match t {
        ScalarType::U8 => 2,
        ScalarType::I16 => 4,
        ScalarType::I32 => 8,
        ScalarType::F32 => 16,
        ScalarType::F64 => 64,
        ScalarType::I8 => 256,
        ScalarType::U16 => 512,
        ScalarType::U32 => 768,
        ScalarType::I64 => 1024,
        ScalarType::U64 => 1280,
    }
}

fn scalar_of_code(code: i32) -> Option<ScalarType> {
    Some(match code {
        2 => ScalarType::U8,
        4 => ScalarType::I16,
        8 => ScalarType::I32,
        16 => ScalarType::F32,
        64 => ScalarType::F64,
        256 => ScalarType::I8,
        512 => ScalarType::U16,
        768 => ScalarType::U32,
        1024 => ScalarType::I64,
        1280 => ScalarType::U64,
        _ => return None,
    })
}

fn code_name(code: i32) -> &'static str {
    match code {
        0 => "unknown",
        1 => "binary (1 bit)",
        32 => "complex64",
        128 => "rgb24",
        1536 => "float128",
        1792 => "complex128",
        2048 => "complex256",
        2304 => "rgba32",
        _ => "not a NIfTI datatype",
    }
}

// ---------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------

/// Reads a NIfTI-1 or NIfTI-2 volume (`.nii`, `.nii.gz`, or either file of a `.hdr`/`.img`
/// pair, gzipped or not), keeping the stored scalar type; see the module docs.
pub fn read_nifti(path: &Path) -> Result<Volume, NiftiError> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    let header_path = if name.ends_with(".img") || name.ends_with(".img.gz") {
        pair_partner(path, "hdr")
            .ok_or_else(|| header_err(path, "no .hdr file found next to this .img file"))?
    } else {
        path.to_path_buf()
    };
    let (mut reader, len, gz) = open_maybe_gz(&header_path)?;
    let h = read_header_from(&mut reader, &header_path)?;
    let base = h.header_size() as u64;
    if h.single_file {
        let plan = Plan::new(&h, &header_path)?;
        plan.check_offset_at_least(base + 4, &header_path, "a single-file NIfTI")?;
        read_data(reader, &header_path, &h, &plan, base, Some(len), gz)
    } else {
        let plan = Plan::new(&h, &header_path)?;
        let image = pair_partner(&header_path, "img").ok_or_else(|| NiftiError::ImageFile {
            path: header_path.clone(),
            image: header_path.with_extension("img"),
            source: io::ErrorKind::NotFound.into(),
        })?;
        let (reader, len, gz) = open_maybe_gz(&image).map_err(|e| match e {
            NiftiError::Io { source, .. } => NiftiError::ImageFile {
                path: header_path.clone(),
                image: image.clone(),
                source,
            },
            other => other,
        })?;
        read_data(reader, &image, &h, &plan, 0, Some(len), gz)
    }
}

/// Reads a single-file NIfTI volume (`n+1` or `n+2`, gzipped or not) from a stream (`name`
/// is used in error messages). The stream must end right after the data.
///
/// The stream length is unknown, so memory grows with the bytes actually decoded.
pub fn read_nifti_from<R: Read>(reader: R, name: &Path) -> Result<Volume, NiftiError> {
    let mut reader = sniff_gzip(BufReader::new(reader)).map_err(|e| io_err(name, e))?;
    let gz = reader.1;
    let h = read_header_from(&mut reader.0, name)?;
    if !h.single_file {
        return Err(NiftiError::Unsupported {
            path: name.to_path_buf(),
            what: "a .hdr/.img pair header cannot be read from a stream (its data is in \
                   another file)"
                .to_string(),
        });
    }
    let plan = Plan::new(&h, name)?;
    let base = h.header_size() as u64;
    plan.check_offset_at_least(base + 4, name, "a single-file NIfTI")?;
    read_data(reader.0, name, &h, &plan, base, None, gz)
}

/// Reads and parses the header of a NIfTI file (`.nii`, `.nii.gz`, `.hdr`, `.hdr.gz`).
pub fn read_nifti_header(path: &Path) -> Result<NiftiHeader, NiftiError> {
    let (mut reader, _, _) = open_maybe_gz(path)?;
    read_header_from(&mut reader, path)
}

fn io_err(path: &Path, source: io::Error) -> NiftiError {
    NiftiError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn header_err(path: &Path, message: impl Into<String>) -> NiftiError {
    NiftiError::Header {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The other file of a `.hdr`/`.img` pair: same stem with extension `ext` (and `.gz` if
/// that exists). Prefers the same compression as `path`.
fn pair_partner(path: &Path, ext: &str) -> Option<PathBuf> {
    let s = path.to_str()?;
    let lower = s.to_ascii_lowercase();
    let (stem, gz) = if let Some(st) = lower.strip_suffix(".gz") {
        (&s[..st.len()], true)
    } else {
        (s, false)
    };
    let dot = stem.rfind('.')?;
    let stem = &stem[..dot];
    let plain = PathBuf::from(format!("{stem}.{ext}"));
    let zipped = PathBuf::from(format!("{stem}.{ext}.gz"));
    let upper = PathBuf::from(format!("{stem}.{}", ext.to_ascii_uppercase()));
    let candidates = if gz {
        [zipped, plain, upper]
    } else {
        [plain, zipped, upper]
    };
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .or_else(|| candidates.first().cloned())
}

type AnyReader<'a> = Box<dyn Read + 'a>;

/// Opens a file, decompressing it if it starts with the gzip magic. Returns the reader,
/// the file length and whether it is gzipped.
fn open_maybe_gz(path: &Path) -> Result<(AnyReader<'static>, u64, bool), NiftiError> {
    let file = crate::limits::open_regular(path).map_err(|e| io_err(path, e))?;
    let len = file.metadata().map_err(|e| io_err(path, e))?.len();
    let (r, gz) = sniff_gzip(BufReader::new(file)).map_err(|e| io_err(path, e))?;
    Ok((r, len, gz))
}

fn sniff_gzip<'a, R: Read + 'a>(mut r: BufReader<R>) -> io::Result<(AnyReader<'a>, bool)> {
    use std::io::BufRead;
    let head = r.fill_buf()?;
    if head.len() >= 2 && head[0] == 0x1f && head[1] == 0x8b {
        Ok((Box::new(flate2::read::GzDecoder::new(r)), true))
    } else {
        Ok((Box::new(r), false))
    }
}

/// Reads a header field by field.
struct Fields<'a> {
    b: &'a [u8],
    big: bool,
}

impl Fields<'_> {
    fn raw<const N: usize>(&self, off: usize) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.b[off..off + N]);
        if self.big {
            a.reverse();
        }
        a
    }
    fn i16(&self, off: usize) -> i16 {
        i16::from_le_bytes(self.raw(off))
    }
    fn i32(&self, off: usize) -> i32 {
        i32::from_le_bytes(self.raw(off))
    }
    fn i64(&self, off: usize) -> i64 {
        i64::from_le_bytes(self.raw(off))
    }
    fn f32(&self, off: usize) -> f64 {
        f64::from(f32::from_le_bytes(self.raw(off)))
    }
    fn f64(&self, off: usize) -> f64 {
        f64::from_le_bytes(self.raw(off))
    }
    fn text(&self, off: usize, len: usize) -> String {
        let s = &self.b[off..off + len];
        let end = s.iter().position(|&c| c == 0).unwrap_or(len);
        String::from_utf8_lossy(&s[..end]).into_owned()
    }
}

fn read_header_from<R: Read>(r: &mut R, path: &Path) -> Result<NiftiHeader, NiftiError> {
    let mut buf = vec![0u8; NIFTI2_HEADER_SIZE];
    let got = read_full(r, &mut buf[..4]).map_err(|e| read_err(path, e))?;
    if got == 0 {
        return Err(header_err(
            path,
            "the file is empty (expected a NIfTI header)",
        ));
    }
    if got < 4 {
        return Err(header_err(
            path,
            format!("not a NIfTI file: only {got} bytes"),
        ));
    }
    let le = i32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
    let be = i32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]);
    let (size, big) = match (le, be) {
        (348 | 540, _) => (le as usize, false),
        (_, 348 | 540) => (be as usize, true),
        _ => {
            return Err(header_err(
                path,
                format!(
                    "not a NIfTI file: sizeof_hdr is {le} (expected 348 for NIfTI-1 or 540 for \
                     NIfTI-2, in either byte order)"
                ),
            ));
        }
    };
    let got = read_full(r, &mut buf[4..size]).map_err(|e| read_err(path, e))?;
    if got < size - 4 {
        return Err(header_err(
            path,
            format!(
                "the file ends inside the {size}-byte header (after {} bytes)",
                got + 4
            ),
        ));
    }
    let f = Fields { b: &buf, big };
    let endian = if big { Endian::Big } else { Endian::Little };
    let h = if size == NIFTI1_HEADER_SIZE {
        let magic = &buf[344..348];
        let single_file = match magic {
            b"n+1\0" => true,
            b"ni1\0" => false,
            _ => {
                return Err(header_err(
                    path,
                    format!(
                        "bad magic {} at byte 344 (expected \"n+1\\0\" or \"ni1\\0\"; an \
                         Analyze 7.5 file without NIfTI magic is not supported)",
                        show_bytes(magic)
                    ),
                ));
            }
        };
        let mut dim = [0i64; 8];
        let mut pixdim = [0f64; 8];
        for i in 0..8 {
            dim[i] = i64::from(f.i16(40 + 2 * i));
            pixdim[i] = f.f32(76 + 4 * i);
        }
        let srow = [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| f.f32(280 + 16 * r + 4 * c)));
        NiftiHeader {
            version: 1,
            endian,
            single_file,
            dim,
            datatype: i32::from(f.i16(70)),
            bitpix: i32::from(f.i16(72)),
            pixdim,
            vox_offset: f.f32(108),
            scl_slope: f.f32(112),
            scl_inter: f.f32(116),
            xyzt_units: i32::from(buf[123]),
            qform_code: i32::from(f.i16(252)),
            sform_code: i32::from(f.i16(254)),
            quatern: [f.f32(256), f.f32(260), f.f32(264)],
            qoffset: [f.f32(268), f.f32(272), f.f32(276)],
            srow,
            descrip: f.text(148, 80),
        }
    } else {
        let magic = &buf[4..12];
        let single_file = match magic {
            b"n+2\0\r\n\x1a\n" => true,
            b"ni2\0\r\n\x1a\n" => false,
            _ => {
                return Err(header_err(
                    path,
                    format!(
                        "bad magic {} at byte 4 (expected \"n+2\\0\\r\\n\\x1a\\n\" or \
                         \"ni2\\0\\r\\n\\x1a\\n\")",
                        show_bytes(magic)
                    ),
                ));
            }
        };
        let mut dim = [0i64; 8];
        let mut pixdim = [0f64; 8];
        for i in 0..8 {
            dim[i] = f.i64(16 + 8 * i);
            pixdim[i] = f.f64(104 + 8 * i);
        }
        let srow = [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| f.f64(400 + 32 * r + 8 * c)));
        let vox = f.i64(168);
        NiftiHeader {
            version: 2,
            endian,
            single_file,
            dim,
            datatype: i32::from(f.i16(12)),
            bitpix: i32::from(f.i16(14)),
            pixdim,
            vox_offset: vox as f64,
            scl_slope: f.f64(176),
            scl_inter: f.f64(184),
            xyzt_units: f.i32(500),
            qform_code: f.i32(344),
            sform_code: f.i32(348),
            quatern: [f.f64(352), f.f64(360), f.f64(368)],
            qoffset: [f.f64(376), f.f64(384), f.f64(392)],
            srow,
            descrip: f.text(240, 80),
        }
    };
    Ok(h)
}

/// An I/O error while reading through a possibly gzipped stream.
fn read_err(path: &Path, e: io::Error) -> NiftiError {
    match classify_decoder_error(&e) {
        StreamFailure::Io => io_err(path, e),
        StreamFailure::Truncated => NiftiError::Compressed {
            path: path.to_path_buf(),
            message: format!("truncated gzip data inside the NIfTI header: {e}"),
        },
        StreamFailure::Corrupt => NiftiError::Compressed {
            path: path.to_path_buf(),
            message: format!("corrupt gzip data: {e}"),
        },
    }
}

fn show_bytes(b: &[u8]) -> String {
    let mut s = String::from("\"");
    for &c in b {
        match c {
            b'\0' => s.push_str("\\0"),
            b'\r' => s.push_str("\\r"),
            b'\n' => s.push_str("\\n"),
            0x20..=0x7e if c != b'"' && c != b'\\' => s.push(c as char),
            _ => s.push_str(&format!("\\x{c:02x}")),
        }
    }
    s.push('"');
    s
}

/// The checked layout of the data: dimensions, type, offset and sizes.
struct Plan {
    dims: [usize; 3],
    count: usize,
    scalar_type: ScalarType,
    vox_offset: u64,
    data_bytes: u64,
    declared: String,
}

impl Plan {
    fn new(h: &NiftiHeader, path: &Path) -> Result<Plan, NiftiError> {
        let herr = |m: String| header_err(path, m);
        let nd = h.dim[0];
        if !(1..=7).contains(&nd) {
            return Err(herr(format!("dim[0] is {nd} (must be 1 to 7)")));
        }
        if nd < 3 {
            return Err(NiftiError::Unsupported {
                path: path.to_path_buf(),
                what: format!("dim[0] is {nd}: only 3-dimensional volumes are supported"),
            });
        }
        for a in 1..=nd as usize {
            if h.dim[a] < 1 {
                return Err(herr(format!(
                    "dim[{a}] is {} (must be at least 1)",
                    h.dim[a]
                )));
            }
        }
        if nd > 4 || (nd == 4 && h.dim[4] != 1) {
            let extra: Vec<String> = (4..=nd as usize).map(|a| h.dim[a].to_string()).collect();
            return Err(NiftiError::Unsupported {
                path: path.to_path_buf(),
                what: format!(
                    "dim[0] is {nd} with dim[4..] = {}: only 3D volumes (or 4D with one time \
                     point) are supported",
                    extra.join(" ")
                ),
            });
        }
        let scalar_type = scalar_of_code(h.datatype).ok_or_else(|| NiftiError::Unsupported {
            path: path.to_path_buf(),
            what: format!(
                "datatype {} ({}) is not supported (supported: uint8, int8, int16, uint16, \
                 int32, uint32, int64, uint64, float32, float64)",
                h.datatype,
                code_name(h.datatype)
            ),
        })?;
        let bits = scalar_type.size() as i32 * 8;
        if h.bitpix != bits {
            return Err(herr(format!(
                "bitpix is {} but datatype {} ({scalar_type}) has {bits} bits",
                h.bitpix, h.datatype
            )));
        }
        let d = [h.dim[1], h.dim[2], h.dim[3]].map(|x| x as u64);
        let count = voxel_count_u64(d)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| {
                herr(format!(
                    "dimensions {}x{}x{} give more than 2^40 voxels",
                    d[0], d[1], d[2]
                ))
            })?;
        let dims = d.map(|x| x as usize);
        let v = h.vox_offset;
        if !v.is_finite() || v < 0.0 || v.fract() != 0.0 || v > 9.0e15 {
            return Err(herr(format!(
                "vox_offset {v} is not a non-negative integer"
            )));
        }
        Ok(Plan {
            dims,
            count,
            scalar_type,
            vox_offset: v as u64,
            data_bytes: count as u64 * scalar_type.size() as u64,
            declared: format!("{} {scalar_type}", fmt_dims(dims)),
        })
    }

    fn check_offset_at_least(&self, min: u64, path: &Path, what: &str) -> Result<(), NiftiError> {
        if self.vox_offset < min {
            return Err(header_err(
                path,
                format!(
                    "vox_offset {} is inside the header: {what} needs vox_offset >= {min}",
                    self.vox_offset
                ),
            ));
        }
        Ok(())
    }

    fn needed(&self) -> u64 {
        self.vox_offset + self.data_bytes
    }

    fn truncated(&self, path: &Path, found: u64) -> NiftiError {
        NiftiError::Truncated {
            path: path.to_path_buf(),
            declared: self.declared.clone(),
            vox_offset: self.vox_offset,
            needed: self.needed(),
            found,
        }
    }

    fn mismatch(&self, path: &Path, found: u64) -> NiftiError {
        NiftiError::SizeMismatch {
            path: path.to_path_buf(),
            declared: self.declared.clone(),
            vox_offset: self.vox_offset,
            needed: self.needed(),
            found,
        }
    }
}

/// Reads the data: `pos` bytes of the (decompressed) stream are already consumed; `len` is
/// the file length (`None` for a stream of unknown length).
fn read_data(
    mut r: AnyReader<'_>,
    path: &Path,
    h: &NiftiHeader,
    plan: &Plan,
    pos: u64,
    len: Option<u64>,
    gz: bool,
) -> Result<Volume, NiftiError> {
    let needed = plan.needed();
    let mut cap = plan
        .count
        .min(UNKNOWN_LENGTH_CAPACITY / plan.scalar_type.size());
    if let Some(len) = len {
        if gz {
            if !deflate_can_hold(needed, len) {
                return Err(NiftiError::Compressed {
                    path: path.to_path_buf(),
                    message: format!(
                        "the header declares {} at vox_offset {} ({needed} bytes) but the file \
                         holds only {len} bytes of gzip data, which cannot expand beyond about \
                         1032:1",
                        plan.declared, plan.vox_offset
                    ),
                });
            }
        } else {
            if len < plan.vox_offset {
                return Err(header_err(
                    path,
                    format!(
                        "vox_offset {} is beyond the end of the {len}-byte file",
                        plan.vox_offset
                    ),
                ));
            }
            if len < needed {
                return Err(plan.truncated(path, len));
            }
            if len > needed {
                return Err(plan.mismatch(path, len));
            }
        }
        cap = plan.count;
    }
    let codec_err = |e: io::Error, found: u64| match classify_decoder_error(&e) {
        StreamFailure::Io => io_err(path, e),
        StreamFailure::Truncated => plan.truncated(path, found),
        StreamFailure::Corrupt => NiftiError::Compressed {
            path: path.to_path_buf(),
            message: format!("corrupt gzip data: {e}"),
        },
    };
    let skip = plan.vox_offset.saturating_sub(pos);
    let skipped = skip_bytes(&mut r, skip).map_err(|e| codec_err(e, pos))?;
    if skipped < skip {
        return Err(header_err(
            path,
            format!(
                "vox_offset {} is beyond the end of the (decompressed) file ({} bytes)",
                plan.vox_offset,
                pos + skipped
            ),
        ));
    }
    let data = read_values(&mut r, plan.scalar_type, plan.count, h.endian.is_big(), cap)
        .map_err(|f| codec_err(f.error, plan.vox_offset + f.bytes))?;
    if len.is_none() || gz {
        match has_more(&mut r) {
            Ok(false) => {}
            Ok(true) => {
                return Err(if gz {
                    NiftiError::Compressed {
                        path: path.to_path_buf(),
                        message: format!(
                            "decompressed data is larger than the declared {} at vox_offset {} \
                             ({needed} bytes)",
                            plan.declared, plan.vox_offset
                        ),
                    }
                } else {
                    plan.mismatch(path, needed + 1)
                });
            }
            Err(e) => {
                return Err(match classify_decoder_error(&e) {
                    StreamFailure::Io => io_err(path, e),
                    _ => NiftiError::Compressed {
                        path: path.to_path_buf(),
                        message: format!(
                            "corrupt gzip data after the last voxel (bad end of stream or \
                             checksum): {e}"
                        ),
                    },
                });
            }
        }
    }
    let (source, origin, axes) = h.frame();
    if source != FrameSource::Sform {
        if let Some(a) = (1..4).find(|&a| !h.pixdim[a].is_finite()) {
            return Err(header_err(
                path,
                format!(
                    "pixdim[{a}] is {}: the voxel size must be a finite number",
                    h.pixdim[a]
                ),
            ));
        }
    }
    if origin
        .iter()
        .chain(axes.iter().flatten())
        .any(|x| !x.is_finite())
        || det3(axes) == 0.0
    {
        let name = match source {
            FrameSource::Sform => "sform (srow_x/y/z)",
            FrameSource::Qform => "qform (quaternion, qoffset, pixdim)",
            FrameSource::Pixdim => "pixdim",
        };
        return Err(header_err(
            path,
            format!(
                "the {name} frame is not finite or is degenerate: axes {axes:?}, origin {origin:?}"
            ),
        ));
    }
    let mut vol = Volume::new(plan.dims, data)
        .map_err(|source| NiftiError::Volume {
            path: path.to_path_buf(),
            source,
        })?
        .with_axes(axes)
        .with_origin(origin);
    if let Some((s, i)) = h.rescale() {
        vol = vol.with_rescale(s, i);
    }
    Ok(vol)
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

/// NIfTI format version for the writer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NiftiVersion {
    /// NIfTI-1: 348-byte header, 16-bit dimensions, 32-bit float geometry (the default).
    #[default]
    One,
    /// NIfTI-2: 540-byte header, 64-bit dimensions, 64-bit float geometry.
    Two,
}

/// Options for [`write_nifti_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct NiftiWriteOptions {
    version: NiftiVersion,
    sform: bool,
    qform: bool,
    endian: Endian,
    description: String,
}

impl Default for NiftiWriteOptions {
    fn default() -> Self {
        NiftiWriteOptions {
            version: NiftiVersion::One,
            sform: true,
            qform: true,
            endian: Endian::Little,
            description: String::new(),
        }
    }
}

impl NiftiWriteOptions {
    /// NIfTI-1, little-endian, sform and qform written (the default).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the format version.
    pub fn version(mut self, version: NiftiVersion) -> Self {
        self.version = version;
        self
    }

    /// Whether to write the sform (`sform_code` 1 and `srow_x/y/z`; default `true`).
    pub fn sform(mut self, write: bool) -> Self {
        self.sform = write;
        self
    }

    /// Whether to write the qform (`qform_code` 1, quaternion, `qoffset`; default `true`).
    /// The qform can only describe orthogonal axes: for sheared axes it is left out when
    /// the sform is written, and an error otherwise.
    pub fn qform(mut self, write: bool) -> Self {
        self.qform = write;
        self
    }

    /// Sets the byte order of the header and data.
    pub fn endian(mut self, endian: Endian) -> Self {
        self.endian = endian;
        self
    }

    /// Sets the `descrip` text (at most 79 bytes are kept).
    pub fn description(mut self, text: &str) -> Self {
        self.description = text.to_string();
        self
    }
}

/// Writes a NIfTI-1 file with the default [`NiftiWriteOptions`]: `.nii` or `.nii.gz` as a
/// single file, `.hdr` or `.hdr.gz` as a header/image pair (the image next to it as `.img`
/// or `.img.gz`).
pub fn write_nifti(path: &Path, vol: &Volume) -> Result<(), NiftiError> {
    write_nifti_with(path, vol, &NiftiWriteOptions::default())
}

/// Writes a NIfTI file as `opts` says; the file name chooses the layout as in
/// [`write_nifti`].
pub fn write_nifti_with(
    path: &Path,
    vol: &Volume,
    opts: &NiftiWriteOptions,
) -> Result<(), NiftiError> {
    vol.validate()
        .and_then(|()| vol.check_geometry())
        .map_err(|source| NiftiError::Volume {
            path: path.to_path_buf(),
            source,
        })?;
    let name = path.to_string_lossy().to_ascii_lowercase();
    let gz = name.ends_with(".gz");
    let base = name.strip_suffix(".gz").unwrap_or(&name);
    let pair = if base.ends_with(".hdr") {
        true
    } else if base.ends_with(".nii") {
        false
    } else {
        return Err(NiftiError::Unsupported {
            path: path.to_path_buf(),
            what: "the file name must end in .nii, .nii.gz, .hdr or .hdr.gz".to_string(),
        });
    };
    let header = encode_header(vol, opts, !pair, path)?;
    if pair {
        let s = path.to_string_lossy();
        let cut = s.len() - if gz { 7 } else { 4 };
        let image = PathBuf::from(format!("{}.img{}", &s[..cut], if gz { ".gz" } else { "" }));
        write_file(path, gz, |w| w.write_all(&header))?;
        write_file(&image, gz, |w| {
            write_values(w, &vol.data, opts.endian.is_big())
        })
    } else {
        write_file(path, gz, |w| {
            w.write_all(&header)?;
            write_values(w, &vol.data, opts.endian.is_big())
        })
    }
}

fn write_file(
    path: &Path,
    gz: bool,
    body: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), NiftiError> {
    let file = File::create(path).map_err(|e| io_err(path, e))?;
    let mut w = BufWriter::new(file);
    let r = if gz {
        let mut z = flate2::write::GzEncoder::new(&mut w, flate2::Compression::default());
        body(&mut z).and_then(|()| z.finish().map(|_| ()))
    } else {
        body(&mut w)
    };
    r.and_then(|()| w.flush()).map_err(|e| io_err(path, e))
}

/// The qform of a frame: `(quatern b c d, pixdim 1..3, qfac)`, or `None` if the axes are
/// not orthogonal.
fn qform_of(axes: [[f64; 3]; 3]) -> Option<([f64; 3], [f64; 3], f64)> {
    let s = axes.map(|a| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt());
    if s.contains(&0.0) {
        return None;
    }
    // Columns of R are the unit axes.
    let mut col = [0, 1, 2].map(|a| axes[a].map(|x| x / s[a]));
    let qfac = if det3(col) < 0.0 { -1.0 } else { 1.0 };
    if qfac < 0.0 {
        col[2] = col[2].map(|x| -x);
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| col[i][k] * col[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > 1e-6 {
                return None;
            }
        }
    }
    // r[row][column]
    let r = |row: usize, c: usize| col[c][row];
    let (r11, r12, r13) = (r(0, 0), r(0, 1), r(0, 2));
    let (r21, r22, r23) = (r(1, 0), r(1, 1), r(1, 2));
    let (r31, r32, r33) = (r(2, 0), r(2, 1), r(2, 2));
    let trace = r11 + r22 + r33 + 1.0;
    let (b, c, d) = if trace > 0.5 {
        let a = 0.5 * trace.sqrt();
        (
            0.25 * (r32 - r23) / a,
            0.25 * (r13 - r31) / a,
            0.25 * (r21 - r12) / a,
        )
    } else {
        let xd = 1.0 + r11 - (r22 + r33);
        let yd = 1.0 + r22 - (r11 + r33);
        let zd = 1.0 + r33 - (r11 + r22);
        let (a, b, c, d) = if xd > 1.0 {
            let b = 0.5 * xd.sqrt();
            (
                0.25 * (r32 - r23) / b,
                b,
                0.25 * (r12 + r21) / b,
                0.25 * (r13 + r31) / b,
            )
        } else if yd > 1.0 {
            let c = 0.5 * yd.sqrt();
            (
                0.25 * (r13 - r31) / c,
                0.25 * (r12 + r21) / c,
                c,
                0.25 * (r23 + r32) / c,
            )
        } else {
            let d = 0.5 * zd.sqrt();
            (
                0.25 * (r21 - r12) / d,
                0.25 * (r13 + r31) / d,
                0.25 * (r23 + r32) / d,
                d,
            )
        };
        // Keep a >= 0 (q and -q are the same rotation).
        if a < 0.0 { (-b, -c, -d) } else { (b, c, d) }
    };
    Some(([b, c, d], s, qfac))
}

/// Writes header fields into a byte buffer.
struct Put {
    b: Vec<u8>,
    big: bool,
}

impl Put {
    fn bytes(&mut self, off: usize, v: &[u8]) {
        let dst = &mut self.b[off..off + v.len()];
        dst.copy_from_slice(v);
        if self.big {
            dst.reverse();
        }
    }
    fn i16(&mut self, off: usize, v: i16) {
        self.bytes(off, &v.to_le_bytes());
    }
    fn i32(&mut self, off: usize, v: i32) {
        self.bytes(off, &v.to_le_bytes());
    }
    fn i64(&mut self, off: usize, v: i64) {
        self.bytes(off, &v.to_le_bytes());
    }
    fn f32(&mut self, off: usize, v: f64) {
        self.bytes(off, &(v as f32).to_le_bytes());
    }
    fn f64(&mut self, off: usize, v: f64) {
        self.bytes(off, &v.to_le_bytes());
    }
    fn text(&mut self, off: usize, v: &[u8]) {
        self.b[off..off + v.len()].copy_from_slice(v);
    }
}

/// The header bytes (plus the 4 extension bytes) for a volume.
fn encode_header(
    vol: &Volume,
    opts: &NiftiWriteOptions,
    single: bool,
    path: &Path,
) -> Result<Vec<u8>, NiftiError> {
    let unsupported = |what: String| NiftiError::Unsupported {
        path: path.to_path_buf(),
        what,
    };
    let t = vol.scalar_type();
    let qform = qform_of(vol.axes);
    if opts.qform && qform.is_none() && !opts.sform {
        return Err(unsupported(format!(
            "the axes {:?} are not orthogonal, so a qform cannot describe them (write the sform)",
            vol.axes
        )));
    }
    let write_q = opts.qform && qform.is_some();
    let diagonal = (0..3).all(|a| (0..3).all(|c| a == c || vol.axes[a][c] == 0.0))
        && (0..3).all(|a| vol.axes[a][a] > 0.0)
        && vol.origin == [0.0; 3];
    if !opts.sform && !write_q && !diagonal {
        return Err(unsupported(
            "without a sform or qform only positive axis-aligned spacing with origin 0 can be \
             stored"
                .to_string(),
        ));
    }
    let ([qb, qc, qd], qs, qfac) = qform.unwrap_or(([0.0; 3], vol.spacing(), 1.0));
    let [nx, ny, nz] = vol.dims;
    let mut desc = opts.description.as_bytes().to_vec();
    desc.truncate(79);
    let s = &vol.axes;
    let srow = [0, 1, 2].map(|r| [s[0][r], s[1][r], s[2][r], vol.origin[r]]);
    let big = opts.endian.is_big();
    match opts.version {
        NiftiVersion::One => {
            let lim = i16::MAX as usize;
            if nx > lim || ny > lim || nz > lim {
                return Err(unsupported(format!(
                    "dimensions {} exceed NIfTI-1's limit of {lim} per axis (use NIfTI-2)",
                    fmt_dims(vol.dims)
                )));
            }
            let mut p = Put {
                b: vec![0u8; NIFTI1_HEADER_SIZE + 4],
                big,
            };
            p.i32(0, NIFTI1_HEADER_SIZE as i32);
            p.b[38] = b'r';
            for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].iter().enumerate() {
                p.i16(40 + 2 * i, *d as i16);
            }
            p.i16(70, code_of(t));
            p.i16(72, (t.size() * 8) as i16);
            let pixdim = [qfac, qs[0], qs[1], qs[2], 1.0, 1.0, 1.0, 1.0];
            for (i, v) in pixdim.iter().enumerate() {
                p.f32(76 + 4 * i, *v);
            }
            p.f32(108, if single { 352.0 } else { 0.0 });
            p.f32(112, vol.rescale[0]);
            p.f32(116, vol.rescale[1]);
            p.b[123] = 2 | 8; // mm, seconds
            p.text(148, &desc);
            p.i16(252, i16::from(write_q));
            p.i16(254, i16::from(opts.sform));
            if write_q {
                for (i, v) in [qb, qc, qd].iter().chain(&vol.origin).enumerate() {
                    p.f32(256 + 4 * i, *v);
                }
            }
            if opts.sform {
                for (r, row) in srow.iter().enumerate() {
                    for (c, v) in row.iter().enumerate() {
                        p.f32(280 + 16 * r + 4 * c, *v);
                    }
                }
            }
            p.text(344, if single { b"n+1\0" } else { b"ni1\0" });
            Ok(p.b)
        }
        NiftiVersion::Two => {
            let mut p = Put {
                b: vec![0u8; NIFTI2_HEADER_SIZE + 4],
                big,
            };
            p.i32(0, NIFTI2_HEADER_SIZE as i32);
            p.text(
                4,
                if single {
                    b"n+2\0\r\n\x1a\n"
                } else {
                    b"ni2\0\r\n\x1a\n"
                },
            );
            p.i16(12, code_of(t));
            p.i16(14, (t.size() * 8) as i16);
            for (i, d) in [3, nx, ny, nz, 1, 1, 1, 1].iter().enumerate() {
                p.i64(16 + 8 * i, *d as i64);
            }
            let pixdim = [qfac, qs[0], qs[1], qs[2], 1.0, 1.0, 1.0, 1.0];
            for (i, v) in pixdim.iter().enumerate() {
                p.f64(104 + 8 * i, *v);
            }
            p.i64(168, if single { 544 } else { 0 });
            p.f64(176, vol.rescale[0]);
            p.f64(184, vol.rescale[1]);
            p.text(240, &desc);
            p.i32(344, i32::from(write_q));
            p.i32(348, i32::from(opts.sform));
            if write_q {
                for (i, v) in [qb, qc, qd].iter().chain(&vol.origin).enumerate() {
                    p.f64(352 + 8 * i, *v);
                }
            }
            if opts.sform {
                for (r, row) in srow.iter().enumerate() {
                    for (c, v) in row.iter().enumerate() {
                        p.f64(400 + 32 * r + 8 * c, *v);
                    }
                }
            }
            p.i32(500, 2 | 8);
            Ok(p.b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_of(axes: [[f64; 3]; 3], origin: [f64; 3]) -> [[f64; 3]; 3] {
        let (q, s, qfac) = qform_of(axes).expect("orthogonal");
        let mut pixdim = [0.0; 8];
        pixdim[0] = qfac;
        pixdim[1..4].copy_from_slice(&s);
        let h = NiftiHeader {
            version: 2,
            endian: Endian::Little,
            single_file: true,
            dim: [3, 1, 1, 1, 1, 1, 1, 1],
            datatype: 2,
            bitpix: 8,
            pixdim,
            vox_offset: 544.0,
            scl_slope: 0.0,
            scl_inter: 0.0,
            xyzt_units: 10,
            qform_code: 1,
            sform_code: 0,
            quatern: q,
            qoffset: origin,
            srow: [[0.0; 4]; 3],
            descrip: String::new(),
        };
        let (src, o, a) = h.frame();
        assert_eq!(src, FrameSource::Qform);
        assert_eq!(o, origin);
        a
    }

    fn close_to(a: [[f64; 3]; 3], b: [[f64; 3]; 3], tol: f64) -> bool {
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() < tol)
    }

    fn close(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> bool {
        close_to(a, b, 1e-9)
    }

    #[test]
    fn quaternion_round_trips() {
        let (c, s) = (0.6f64, 0.8f64);
        let cases = [
            [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]],
            [[-1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 3.0]],
            [[c, s, 0.0], [-s * 2.0, c * 2.0, 0.0], [0.0, 0.0, 0.5]],
            [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, -0.5]],
            [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]],
            [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            [[0.0, -1.5, 0.0], [-1.5, 0.0, 0.0], [0.0, 0.0, -1.5]],
            [
                [0.36, 0.48, -0.8],
                [-0.8, 0.6, 0.0],
                [0.48, 0.64, 0.6].map(|x| x * 2.0),
            ],
        ];
        for axes in cases {
            let back = frame_of(axes, [1.0, -2.0, 3.0]);
            assert!(close(back, axes), "{axes:?} -> {back:?}");
        }
        assert!(qform_of([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_none());
    }

    #[test]
    fn header_codec_both_versions_and_endians() {
        let vol = Volume::new([3, 2, 2], vec![0u16; 12])
            .unwrap()
            .with_axes([[0.0, 0.5, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.0, 2.0]])
            .with_origin([10.0, -20.0, 5.5])
            .with_rescale(2.0, -1.0);
        for version in [NiftiVersion::One, NiftiVersion::Two] {
            for endian in [Endian::Little, Endian::Big] {
                let opts = NiftiWriteOptions::new().version(version).endian(endian);
                let bytes = encode_header(&vol, &opts, true, Path::new("x.nii")).unwrap();
                let h = read_header_from(&mut &bytes[..], Path::new("x.nii")).unwrap();
                assert_eq!(h.endian, endian);
                assert!(h.single_file);
                assert_eq!(h.scalar_type(), Some(ScalarType::U16));
                assert_eq!(h.rescale(), Some((2.0, -1.0)));
                assert_eq!(&h.dim[..4], &[3, 3, 2, 2]);
                let (src, o, a) = h.frame();
                assert_eq!(src, FrameSource::Sform);
                assert_eq!((o, a), (vol.origin, vol.axes));
                let mut q = h.clone();
                q.sform_code = 0;
                let (src, o, a) = q.frame();
                assert_eq!(src, FrameSource::Qform);
                assert_eq!(o, vol.origin);
                // NIfTI-1 stores the quaternion as f32.
                let tol = if version == NiftiVersion::One {
                    1e-6
                } else {
                    1e-12
                };
                assert!(close_to(a, vol.axes, tol), "{a:?}");
                q.qform_code = 0;
                let (src, o, a) = q.frame();
                assert_eq!(src, FrameSource::Pixdim);
                assert_eq!(o, [0.0; 3]);
                assert_eq!(a, [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 2.0]]);
            }
        }
    }

    #[test]
    fn header_errors() {
        let p = Path::new("bad.nii");
        let e = read_header_from(&mut &b""[..], p).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        let e = read_header_from(&mut &b"GARBAGE GARBAGE"[..], p).unwrap_err();
        assert!(e.to_string().contains("sizeof_hdr"), "{e}");
        let vol = Volume::new([1, 1, 1], vec![0u8]).unwrap();
        let mut bytes =
            encode_header(&vol, &NiftiWriteOptions::new(), true, Path::new("x.nii")).unwrap();
        bytes[344] = b'X';
        let e = read_header_from(&mut &bytes[..], p).unwrap_err();
        assert!(e.to_string().contains("bad magic \"X+1\\0\""), "{e}");
        let e = read_header_from(&mut &bytes[..200], p).unwrap_err();
        assert!(
            e.to_string().contains("ends inside the 348-byte header"),
            "{e}"
        );
        assert_eq!(show_bytes(b"n+2\0\r\n\x1a\n"), "\"n+2\\0\\r\\n\\x1a\\n\"");
    }

    #[test]
    fn pair_names() {
        let d = std::env::temp_dir().join(format!("blobby-nifti-pair-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("a.img.gz"), b"").unwrap();
        assert_eq!(
            pair_partner(&d.join("a.hdr"), "img"),
            Some(d.join("a.img.gz"))
        );
        assert_eq!(
            pair_partner(&d.join("b.hdr.gz"), "img"),
            Some(d.join("b.img.gz"))
        );
        assert_eq!(pair_partner(&d.join("b.img"), "hdr"), Some(d.join("b.hdr")));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
