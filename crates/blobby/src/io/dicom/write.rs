//! A minimal DICOM Part 10 writer: single-frame 16-bit CT slices, and whole volumes as one
//! file per slice.

use std::io::Write;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::parse::{Syntax, tag};
use super::{DicomError, TransferSyntax};
use crate::volume::{Volume, VolumeData};

/// CT Image Storage.
pub const CT_IMAGE_STORAGE: &str = "1.2.840.10008.5.1.4.1.1.2";

/// Implementation Class UID written in the file meta group.
const IMPLEMENTATION_CLASS_UID: &str = "2.25.160944219823405712306981634287190713377";

/// Implementation Version Name written in the file meta group (at most 16 characters).
const IMPLEMENTATION_VERSION: &str = concat!("BLOBBY_", env!("CARGO_PKG_VERSION"));

/// The 16-bit samples of one slice, row by row (columns fastest).
#[derive(Debug, Clone, Copy)]
pub enum SlicePixels<'a> {
    /// Unsigned samples (Pixel Representation 0).
    U16(&'a [u16]),
    /// Two's complement samples (Pixel Representation 1).
    I16(&'a [i16]),
}

impl SlicePixels<'_> {
    fn len(&self) -> usize {
        match self {
            SlicePixels::U16(v) => v.len(),
            SlicePixels::I16(v) => v.len(),
        }
    }

    fn signed(&self) -> bool {
        matches!(self, SlicePixels::I16(_))
    }

    /// The stored 16-bit words.
    fn words(&self) -> Box<dyn Iterator<Item = u16> + '_> {
        match self {
            SlicePixels::U16(v) => Box::new(v.iter().copied()),
            SlicePixels::I16(v) => Box::new(v.iter().map(|&x| x as u16)),
        }
    }
}

/// Everything [`write_dicom_slice`] writes: one CT Image Storage slice with 16-bit samples.
///
/// [`SliceSpec::new`] fills in defaults (identity orientation, 1 mm spacing, 12 bits stored,
/// generated UIDs); change the public fields as needed.
#[derive(Debug, Clone)]
pub struct SliceSpec<'a> {
    /// Transfer syntax of the data set (all four native syntaxes can be written).
    pub transfer_syntax: TransferSyntax,
    /// Study Instance UID (0020,000D).
    pub study_uid: String,
    /// Series Instance UID (0020,000E).
    pub series_uid: String,
    /// SOP Instance UID (0008,0018), also the Media Storage SOP Instance UID.
    pub sop_instance_uid: String,
    /// Series Description (0008,103E), at most 64 characters.
    pub series_description: String,
    /// Modality (0008,0060), e.g. `CT`.
    pub modality: String,
    /// Series Number (0020,0011).
    pub series_number: i32,
    /// Instance Number (0020,0013).
    pub instance_number: i32,
    /// Image Position (Patient) (0020,0032): world position of the first pixel, in mm.
    pub image_position: [f64; 3],
    /// Image Orientation (Patient) (0020,0037): row direction cosines, then column ones.
    pub image_orientation: [f64; 6],
    /// Pixel Spacing (0028,0030): (row spacing, column spacing) in mm, as DICOM orders it.
    pub pixel_spacing: [f64; 2],
    /// Slice Thickness (0018,0050), also written as Spacing Between Slices (0018,0088).
    pub slice_thickness: f64,
    /// Rows (0028,0010).
    pub rows: u16,
    /// Columns (0028,0011).
    pub columns: u16,
    /// Bits Stored (0028,0101), 1 to 16; High Bit is `bits_stored - 1`. The samples are
    /// written verbatim: bits above `bits_stored` are not cleared (readers mask them).
    pub bits_stored: u16,
    /// Rescale Slope (0028,1053).
    pub rescale_slope: f64,
    /// Rescale Intercept (0028,1052).
    pub rescale_intercept: f64,
    /// The `rows * columns` samples, columns fastest.
    pub pixels: SlicePixels<'a>,
}

impl<'a> SliceSpec<'a> {
    /// A slice with defaults: explicit VR little endian, modality `CT`, identity orientation
    /// at the world origin, 1 mm spacing and thickness, 12 bits stored, rescale `1, 0`, and
    /// fresh `2.25.` UIDs.
    pub fn new(rows: u16, columns: u16, pixels: SlicePixels<'a>) -> Self {
        SliceSpec {
            transfer_syntax: TransferSyntax::ExplicitVrLittleEndian,
            study_uid: fresh_uid(),
            series_uid: fresh_uid(),
            sop_instance_uid: fresh_uid(),
            series_description: String::new(),
            modality: "CT".into(),
            series_number: 1,
            instance_number: 1,
            image_position: [0.0; 3],
            image_orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            pixel_spacing: [1.0, 1.0],
            slice_thickness: 1.0,
            rows,
            columns,
            bits_stored: 12,
            rescale_slope: 1.0,
            rescale_intercept: 0.0,
            pixels,
        }
    }
}

/// A `2.25.` UID from the time, the process id and a counter.
fn fresh_uid() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let seed = format!("{nanos}-{}-{n}", std::process::id());
    hashed_uid(&seed)
}

/// A deterministic `2.25.` UID from a string (128-bit FNV-1a).
fn hashed_uid(seed: &str) -> String {
    let mut h: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    for b in seed.bytes() {
        h ^= u128::from(b);
        h = h.wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013B);
    }
    format!("2.25.{h}")
}

/// Checks a UID: 1 to 64 characters, dot-separated numeric components without leading zeros.
fn check_uid(what: &str, uid: &str) -> Result<(), String> {
    let ok = !uid.is_empty()
        && uid.len() <= 64
        && uid.split('.').all(|c| {
            !c.is_empty()
                && c.bytes().all(|b| b.is_ascii_digit())
                && (c == "0" || !c.starts_with('0'))
        });
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{what} {uid:?} is not a valid UID (up to 64 digits and dots, no empty or \
             zero-padded components)"
        ))
    }
}

/// Checks a text value: at most `max` characters, printable ASCII without backslashes.
fn check_text(what: &str, s: &str, max: usize) -> Result<(), String> {
    if s.len() > max || !s.bytes().all(|b| (0x20..0x7F).contains(&b) && b != b'\\') {
        return Err(format!(
            "{what} {s:?} must be at most {max} printable ASCII characters without '\\'"
        ));
    }
    Ok(())
}

/// Formats a Decimal String value in at most 16 characters, as precisely as they allow.
pub(super) fn format_ds(x: f64) -> Option<String> {
    if !x.is_finite() {
        return None;
    }
    let x = if x == 0.0 { 0.0 } else { x };
    let s = format!("{x}");
    if s.len() <= 16 {
        return Some(s);
    }
    let mut best: Option<(f64, String)> = None;
    let mut consider = |s: String| {
        if s.len() > 16 {
            return;
        }
        let back = match s.parse::<f64>() {
            Ok(b) if b.is_finite() => b,
            _ => return,
        };
        let err = (back - x).abs();
        if best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, s));
        }
    };
    if let Some(p) = (0..=15).rev().find(|&p| format!("{x:.p$}").len() <= 16) {
        consider(format!("{x:.p$}"));
    }
    if let Some(p) = (0..=15).rev().find(|&p| format!("{x:.p$e}").len() <= 16) {
        consider(format!("{x:.p$e}"));
    }
    best.map(|(_, s)| s)
}

/// Multiple DS values joined by backslashes.
fn ds_list(what: &str, xs: &[f64]) -> Result<String, String> {
    xs.iter()
        .map(|&x| format_ds(x).ok_or_else(|| format!("{what} {xs:?} is not finite")))
        .collect::<Result<Vec<_>, _>>()
        .map(|v| v.join("\\"))
}

/// A value to encode.
enum Value<'a> {
    /// A text value, padded with a space.
    Text(String),
    /// A UID, padded with a NUL.
    Uid(String),
    /// One unsigned short.
    Us(u16),
    /// One unsigned long.
    Ul(u32),
    /// Bytes (OB), padded with a NUL.
    Bytes(Vec<u8>),
    /// 16-bit words (OW).
    Words(&'a SlicePixels<'a>),
}

/// An element to encode.
struct Element<'a> {
    tag: u32,
    vr: [u8; 2],
    value: Value<'a>,
}

fn el<'a>(g: u16, e: u16, vr: &[u8; 2], value: Value<'a>) -> Element<'a> {
    Element {
        tag: tag(g, e),
        vr: *vr,
        value,
    }
}

/// Appends one element in the given syntax.
fn encode(out: &mut Vec<u8>, e: &Element<'_>, syn: Syntax) {
    let u16b = |v: u16| {
        if syn.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u32b = |v: u32| {
        if syn.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut value: Vec<u8> = match &e.value {
        Value::Text(s) | Value::Uid(s) => s.as_bytes().to_vec(),
        Value::Us(v) => u16b(*v).to_vec(),
        Value::Ul(v) => u32b(*v).to_vec(),
        Value::Bytes(b) => b.clone(),
        Value::Words(p) => {
            let mut v = Vec::with_capacity(p.len() * 2);
            for w in p.words() {
                v.extend(u16b(w));
            }
            v
        }
    };
    if value.len() % 2 == 1 {
        value.push(if matches!(e.value, Value::Text(_)) {
            b' '
        } else {
            0
        });
    }
    out.extend(u16b((e.tag >> 16) as u16));
    out.extend(u16b((e.tag & 0xFFFF) as u16));
    // Values here are far below 4 GiB (at most 65535^2 16-bit samples is 8 GiB, which the
    // callers rule out by checking the sample count against u32).
    let len = value.len() as u32;
    if syn.explicit {
        out.extend(e.vr);
        if matches!(&e.vr, b"OB" | b"OW" | b"SQ" | b"UN" | b"UT") {
            out.extend([0, 0]);
            out.extend(u32b(len));
        } else {
            out.extend(u16b(len as u16));
        }
    } else {
        out.extend(u32b(len));
    }
    out.extend(value);
}

/// Encodes a whole Part 10 file.
fn encode_slice(spec: &SliceSpec<'_>) -> Result<Vec<u8>, String> {
    for (what, uid) in [
        ("study UID", &spec.study_uid),
        ("series UID", &spec.series_uid),
        ("SOP instance UID", &spec.sop_instance_uid),
    ] {
        check_uid(what, uid)?;
    }
    check_text("series description", &spec.series_description, 64)?;
    check_text("modality", &spec.modality, 16)?;
    if spec.rows == 0 || spec.columns == 0 {
        return Err(format!(
            "a slice needs at least one row and column (got {} rows, {} columns)",
            spec.rows, spec.columns
        ));
    }
    let n = usize::from(spec.rows) * usize::from(spec.columns);
    if spec.pixels.len() != n {
        return Err(format!(
            "{} rows x {} columns need {n} samples but {} were given",
            spec.rows,
            spec.columns,
            spec.pixels.len()
        ));
    }
    if n > (u32::MAX as usize - 1) / 2 {
        return Err(format!("{n} samples do not fit in one pixel data element"));
    }
    if !(1..=16).contains(&spec.bits_stored) {
        return Err(format!(
            "bits stored {} must be between 1 and 16",
            spec.bits_stored
        ));
    }
    if spec
        .pixel_spacing
        .iter()
        .any(|&s| !(s > 0.0 && s.is_finite()))
    {
        return Err(format!(
            "pixel spacing {:?} must be positive",
            spec.pixel_spacing
        ));
    }
    let syn = spec.transfer_syntax.syntax();
    let ts = Value::Uid(spec.transfer_syntax.uid().into());
    let ds = |what: &str, x: f64| ds_list(what, &[x]);
    let data_set = [
        el(
            0x0008,
            0x0008,
            b"CS",
            Value::Text("ORIGINAL\\PRIMARY\\AXIAL".into()),
        ),
        el(0x0008, 0x0016, b"UI", Value::Uid(CT_IMAGE_STORAGE.into())),
        el(
            0x0008,
            0x0018,
            b"UI",
            Value::Uid(spec.sop_instance_uid.clone()),
        ),
        el(0x0008, 0x0060, b"CS", Value::Text(spec.modality.clone())),
        el(
            0x0008,
            0x103E,
            b"LO",
            Value::Text(spec.series_description.clone()),
        ),
        el(
            0x0018,
            0x0050,
            b"DS",
            Value::Text(ds("slice thickness", spec.slice_thickness)?),
        ),
        el(
            0x0018,
            0x0088,
            b"DS",
            Value::Text(ds("slice thickness", spec.slice_thickness)?),
        ),
        el(0x0020, 0x000D, b"UI", Value::Uid(spec.study_uid.clone())),
        el(0x0020, 0x000E, b"UI", Value::Uid(spec.series_uid.clone())),
        el(
            0x0020,
            0x0011,
            b"IS",
            Value::Text(spec.series_number.to_string()),
        ),
        el(
            0x0020,
            0x0013,
            b"IS",
            Value::Text(spec.instance_number.to_string()),
        ),
        el(
            0x0020,
            0x0032,
            b"DS",
            Value::Text(ds_list("image position", &spec.image_position)?),
        ),
        el(
            0x0020,
            0x0037,
            b"DS",
            Value::Text(ds_list("image orientation", &spec.image_orientation)?),
        ),
        el(0x0028, 0x0002, b"US", Value::Us(1)),
        el(0x0028, 0x0004, b"CS", Value::Text("MONOCHROME2".into())),
        el(0x0028, 0x0010, b"US", Value::Us(spec.rows)),
        el(0x0028, 0x0011, b"US", Value::Us(spec.columns)),
        el(
            0x0028,
            0x0030,
            b"DS",
            Value::Text(ds_list("pixel spacing", &spec.pixel_spacing)?),
        ),
        el(0x0028, 0x0100, b"US", Value::Us(16)),
        el(0x0028, 0x0101, b"US", Value::Us(spec.bits_stored)),
        el(0x0028, 0x0102, b"US", Value::Us(spec.bits_stored - 1)),
        el(
            0x0028,
            0x0103,
            b"US",
            Value::Us(u16::from(spec.pixels.signed())),
        ),
        el(
            0x0028,
            0x1052,
            b"DS",
            Value::Text(ds("rescale intercept", spec.rescale_intercept)?),
        ),
        el(
            0x0028,
            0x1053,
            b"DS",
            Value::Text(ds("rescale slope", spec.rescale_slope)?),
        ),
        el(0x7FE0, 0x0010, b"OW", Value::Words(&spec.pixels)),
    ];

    let meta = [
        el(0x0002, 0x0001, b"OB", Value::Bytes(vec![0, 1])),
        el(0x0002, 0x0002, b"UI", Value::Uid(CT_IMAGE_STORAGE.into())),
        el(
            0x0002,
            0x0003,
            b"UI",
            Value::Uid(spec.sop_instance_uid.clone()),
        ),
        el(0x0002, 0x0010, b"UI", ts),
        el(
            0x0002,
            0x0012,
            b"UI",
            Value::Uid(IMPLEMENTATION_CLASS_UID.into()),
        ),
        el(
            0x0002,
            0x0013,
            b"SH",
            Value::Text(IMPLEMENTATION_VERSION.into()),
        ),
    ];
    let explicit_le = TransferSyntax::ExplicitVrLittleEndian.syntax();
    let mut meta_bytes = Vec::new();
    for e in &meta {
        encode(&mut meta_bytes, e, explicit_le);
    }
    let mut out = vec![0u8; 128];
    out.extend(b"DICM");
    let group_len = el(0x0002, 0x0000, b"UL", Value::Ul(meta_bytes.len() as u32));
    encode(&mut out, &group_len, explicit_le);
    out.extend(meta_bytes);

    let mut body = Vec::with_capacity(n * 2 + 2048);
    for e in &data_set {
        encode(&mut body, e, syn);
    }
    if spec.transfer_syntax == TransferSyntax::DeflatedExplicitVrLittleEndian {
        let mut enc = flate2::write::DeflateEncoder::new(&mut out, flate2::Compression::default());
        enc.write_all(&body)
            .and_then(|()| enc.finish().map(|_| ()))
            .map_err(|e| format!("deflate failed: {e}"))?;
    } else {
        out.extend(body);
    }
    Ok(out)
}

/// Encodes one slice as the bytes of a DICOM Part 10 file (what [`write_dicom_slice`]
/// writes).
pub fn dicom_slice_bytes(spec: &SliceSpec<'_>) -> Result<Vec<u8>, DicomError> {
    encode_slice(spec).map_err(|message| DicomError::InvalidInput {
        path: PathBuf::from("<in-memory slice>"),
        message,
    })
}

/// Writes one slice as a DICOM Part 10 file: a 128-byte preamble, `DICM`, the file meta
/// group, then the CT Image Storage data set in `spec.transfer_syntax` with 16-bit pixel
/// data.
pub fn write_dicom_slice(path: &Path, spec: &SliceSpec<'_>) -> Result<(), DicomError> {
    let bytes = encode_slice(spec).map_err(|message| DicomError::InvalidInput {
        path: path.to_path_buf(),
        message,
    })?;
    std::fs::write(path, bytes).map_err(|source| DicomError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Length of a 3-vector.
fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Dot product.
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Writes an `int16` or `uint16` volume as a DICOM series: one file per k-slice, named
/// `IM0001.dcm`, `IM0002.dcm`, ... in `dir` (created if needed). Returns the paths written.
///
/// The frame comes from the volume: Image Position is `origin + k * axes[2]`, the row and
/// column cosines are `axes[0]` and `axes[1]` normalised, Pixel Spacing is
/// `(|axes[1]|, |axes[0]|)`, and the slice thickness is the component of `axes[2]` along the
/// slice normal `axes[0] x axes[1]`. `axes[0]` and `axes[1]` must be orthogonal; `axes[2]`
/// must leave the slice plane (a shear along it, like a gantry tilt, is kept and read back
/// by [`super::read_dicom_series`]). Readers order slices along the normal, so a mirrored
/// volume (negative [`Volume::determinant`]) reads back with k reversed (same world
/// positions).
///
/// `volume.rescale` becomes Rescale Slope/Intercept. Bits Stored is 12 when every value
/// fits in 12 bits (unsigned `0..=4095`, signed `-2048..=2047`), else 16. The Study UID and
/// SOP Instance UIDs are derived from `series_uid`, so the output is deterministic.
pub fn write_dicom_series(
    dir: &Path,
    volume: &Volume,
    series_uid: &str,
    description: &str,
    transfer_syntax: TransferSyntax,
) -> Result<Vec<PathBuf>, DicomError> {
    let invalid = |message: String| DicomError::InvalidInput {
        path: dir.to_path_buf(),
        message,
    };
    volume
        .validate()
        .and_then(|()| volume.check_geometry())
        .map_err(|e| invalid(e.to_string()))?;
    check_uid("series UID", series_uid).map_err(invalid)?;
    check_text("series description", description, 64).map_err(invalid)?;
    let [nx, ny, nz] = volume.dims;
    let (Ok(columns), Ok(rows)) = (u16::try_from(nx), u16::try_from(ny)) else {
        return Err(invalid(format!(
            "a DICOM slice holds at most 65535 x 65535 pixels; the volume is {nx} x {ny}"
        )));
    };
    let [slope, intercept] = volume.rescale;
    if !(slope.is_finite() && intercept.is_finite()) || slope == 0.0 {
        return Err(invalid(format!(
            "rescale slope {slope} and intercept {intercept} must be finite with a non-zero \
             slope"
        )));
    }
    let [a0, a1, a2] = volume.axes;
    let (cs, rs) = (norm(a0), norm(a1));
    let r = a0.map(|x| x / cs);
    let c = a1.map(|x| x / rs);
    if dot(r, c).abs() > 1e-6 {
        return Err(invalid(format!(
            "axes[0] {a0:?} and axes[1] {a1:?} are not orthogonal; DICOM rows and columns \
             must be"
        )));
    }
    let normal = [
        r[1] * c[2] - r[2] * c[1],
        r[2] * c[0] - r[0] * c[2],
        r[0] * c[1] - r[1] * c[0],
    ];
    let thickness = dot(a2, normal).abs();
    let (bits_stored, slices): (u16, Vec<SlicePixels<'_>>) = match &volume.data {
        VolumeData::U16(v) => {
            let fits = v.iter().all(|&x| x < 4096);
            (
                if fits { 12 } else { 16 },
                v.chunks_exact(nx * ny).map(SlicePixels::U16).collect(),
            )
        }
        VolumeData::I16(v) => {
            let fits = v.iter().all(|&x| (-2048..2048).contains(&x));
            (
                if fits { 12 } else { 16 },
                v.chunks_exact(nx * ny).map(SlicePixels::I16).collect(),
            )
        }
        other => {
            return Err(invalid(format!(
                "DICOM series are written from int16 or uint16 volumes; this one is {}",
                other.scalar_type()
            )));
        }
    };
    std::fs::create_dir_all(dir).map_err(|source| DicomError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let width = nz.to_string().len().max(4);
    let study_uid = hashed_uid(&format!("{series_uid}/study"));
    let orientation = [r[0], r[1], r[2], c[0], c[1], c[2]];
    let results: Vec<Result<PathBuf, DicomError>> = slices
        .par_iter()
        .enumerate()
        .map(|(k, pixels)| {
            let path = dir.join(format!("IM{:0width$}.dcm", k + 1));
            let kf = k as f64;
            let spec = SliceSpec {
                transfer_syntax,
                study_uid: study_uid.clone(),
                series_uid: series_uid.to_string(),
                sop_instance_uid: hashed_uid(&format!("{series_uid}/{k}")),
                series_description: description.to_string(),
                modality: "CT".into(),
                series_number: 1,
                instance_number: i32::try_from(k + 1).unwrap_or(i32::MAX),
                image_position: std::array::from_fn(|i| volume.origin[i] + kf * a2[i]),
                image_orientation: orientation,
                pixel_spacing: [rs, cs],
                slice_thickness: thickness,
                rows,
                columns,
                bits_stored,
                rescale_slope: slope,
                rescale_intercept: intercept,
                pixels: *pixels,
            };
            write_dicom_slice(&path, &spec).map(|()| path)
        })
        .collect();
    results.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_strings_fit_in_16_characters() {
        for x in [
            0.0,
            -0.0,
            1.0,
            -1024.0,
            0.1,
            -std::f64::consts::FRAC_1_SQRT_2,
            1.0 / 3.0,
            123456.789012345,
            1e-20,
            -3.5e30,
            -1.234567890123e300,
            f64::MIN_POSITIVE,
        ] {
            let s = format_ds(x).unwrap();
            assert!(s.len() <= 16, "{x} -> {s}");
            let back: f64 = s.parse().unwrap();
            assert!((back - x).abs() <= 1e-9 * x.abs(), "{x} -> {s}");
        }
        assert_eq!(format_ds(-0.0).unwrap(), "0");
        assert_eq!(format_ds(2.5).unwrap(), "2.5");
        assert!(format_ds(f64::NAN).is_none());
    }

    #[test]
    fn uids_are_checked() {
        assert!(check_uid("x", "1.2.840.10008.1.2").is_ok());
        assert!(check_uid("x", "1.02").is_err());
        assert!(check_uid("x", "1..2").is_err());
        assert!(check_uid("x", "1.a").is_err());
        assert!(check_uid("x", &"1".repeat(65)).is_err());
        let u = fresh_uid();
        assert!(check_uid("x", &u).is_ok(), "{u}");
        assert_ne!(u, fresh_uid());
        assert!(check_uid("x", &hashed_uid("abc")).is_ok());
    }
}
