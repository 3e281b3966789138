//! Reading DICOM files through dicom-rs (`dicom-object` parses, `dicom-pixeldata` decodes
//! compressed pixel data): the header values blobby uses, the frames of a file with their
//! positions, and the samples of a frame in the stored type.

use std::io::{BufReader, Read};
use std::path::Path;

use dicom_core::Tag;
use dicom_core::header::HasLength;
use dicom_core::value::{PrimitiveValue, Value};
use dicom_dictionary_std::tags;
use dicom_encoding::TransferSyntaxIndex;
use dicom_object::{DefaultDicomObject, FileMetaTableBuilder, InMemDicomObject, OpenFileOptions};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxRegistry;

use super::parse::{FromWord, PixelLayout, decode_pixels, decode_words, tag};
use super::{DicomError, DicomHeader, TransferSyntax};

/// What opening a file found.
pub(super) enum Probe {
    /// Not DICOM (skipped in directories).
    NotDicom(&'static str),
    /// DICOM without an image (a report, a structure set, a DICOMDIR): skipped.
    NotImage,
    /// An image: its header, and one entry per frame (a single-frame file has one).
    Image(Box<DicomHeader>, Vec<Frame>),
}

/// One frame of a file: its index and, for multi-frame files, its own position (and
/// orientation, when the file gives one per frame).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Frame {
    pub index: u32,
    pub position: Option<[f64; 3]>,
    pub orientation: Option<[f64; 6]>,
}

/// How a file starts.
enum Start {
    /// Part 10: preamble (or not) and the `DICM` magic with a file meta group.
    Part10,
    /// A bare data set in this transfer syntax (no preamble, no meta group).
    Bare(&'static str),
}

const IMPLICIT_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_LE: &str = "1.2.840.10008.1.2.1";

/// Looks at the first bytes: Part 10 (magic at 128, or at 0 without a preamble), a bare data
/// set starting with a group 0x0008 element, or not DICOM.
fn start(path: &Path) -> Result<Result<Start, &'static str>, DicomError> {
    let mut head = Vec::with_capacity(132);
    crate::limits::open_regular(path)
        .and_then(|f| f.take(132).read_to_end(&mut head))
        .map_err(|e| DicomError::io(path, e))?;
    if head.len() >= 132 && &head[128..132] == b"DICM" || head.starts_with(b"DICM") {
        return Ok(Ok(Start::Part10));
    }
    if head.is_empty() {
        return Ok(Err("the file is empty"));
    }
    if head.len() < 8 {
        return Ok(Err("too short for DICOM"));
    }
    if head[0] == 0x08 && head[1] == 0x00 {
        let explicit = head[4..6].iter().all(u8::is_ascii_uppercase);
        return Ok(Ok(Start::Bare(if explicit {
            EXPLICIT_LE
        } else {
            IMPLICIT_LE
        })));
    }
    Ok(Err(
        "no DICM magic at byte 128, and no data set starting at byte 0",
    ))
}

/// Walks the element headers of the data set (and the file meta group) and checks that no
/// defined length goes past the end of the file, before dicom-rs reads it: dicom-rs fills a
/// buffer of the declared length first, so a 104-byte file declaring a 1.7 GB value took
/// 1.7 GB. Sequences and items are walked into; the walk stops, leaving the rest to dicom-rs,
/// where it cannot follow (a deflated data set, an unknown VR, a UN of undefined length).
fn check_lengths(path: &Path, start: &Start) -> Result<(), String> {
    use std::io::{Seek, SeekFrom};
    let file = crate::limits::open_regular(path).map_err(|e| e.to_string())?;
    let len = file.metadata().map_err(|e| e.to_string())?.len();
    let mut r = BufReader::new(file);
    let mut head = [0u8; 132];
    let got = r.read(&mut head).map_err(|e| e.to_string())?;
    let (mut pos, mut explicit, mut big, mut meta) = match start {
        Start::Part10 if got >= 132 && &head[128..132] == b"DICM" => (132u64, true, false, true),
        Start::Part10 => (4, true, false, true),
        Start::Bare(ts) => (0, *ts != IMPLICIT_LE, false, false),
    };
    r.seek(SeekFrom::Start(pos)).map_err(|e| e.to_string())?;
    let mut syntax = Vec::new();
    let mut buf = [0u8; 12];
    const LONG: [&[u8; 2]; 13] = [
        b"OB", b"OD", b"OF", b"OL", b"OV", b"OW", b"SQ", b"SV", b"UC", b"UN", b"UR", b"UT", b"UV",
    ];
    // A bare data set is recognised by two bytes only, so it must also walk as one: tags in
    // ascending order (up to the first sequence) and elements that end where the file does.
    let bare = matches!(start, Start::Bare(_));
    let (mut last_tag, mut nested) = (0u32, false);
    while pos + 8 <= len {
        let rd = |r: &mut BufReader<std::fs::File>, b: &mut [u8]| {
            r.read_exact(b).map_err(|e| e.to_string())
        };
        rd(&mut r, &mut buf[..4])?;
        let u16_at = |b: &[u8], i: usize, big: bool| {
            let w = [b[i], b[i + 1]];
            if big {
                u16::from_be_bytes(w)
            } else {
                u16::from_le_bytes(w)
            }
        };
        let mut group = u16_at(&buf, 0, big && !meta);
        if meta && group != 0x0002 {
            // The data set starts: its transfer syntax says how it is written.
            meta = false;
            let ts = String::from_utf8_lossy(&syntax);
            let ts = ts.trim_end_matches(['\0', ' ']);
            match ts {
                "1.2.840.10008.1.2" => explicit = false,
                "1.2.840.10008.1.2.2" => big = true,
                "1.2.840.10008.1.2.1.99" => return Ok(()),
                _ => {}
            }
            group = u16_at(&buf, 0, big);
        }
        let b = big && !meta;
        let element = u16_at(&buf, 2, b);
        let tag = u32::from(group) << 16 | u32::from(element);
        if bare && !nested {
            if tag < last_tag {
                return Err(format!(
                    "element ({group:04X},{element:04X}) comes after a later tag"
                ));
            }
            last_tag = tag;
        }
        let u32_at = |x: &[u8]| {
            let w = [x[0], x[1], x[2], x[3]];
            if b {
                u32::from_be_bytes(w)
            } else {
                u32::from_le_bytes(w)
            }
        };
        pos += 4;
        let (length, sequence) = if group == 0xFFFE {
            rd(&mut r, &mut buf[4..8])?;
            pos += 4;
            // An item is walked into; delimiters have no value.
            (u32_at(&buf[4..8]), true)
        } else if explicit || meta {
            rd(&mut r, &mut buf[4..6])?;
            let vr = [buf[4], buf[5]];
            if !vr.iter().all(u8::is_ascii_uppercase) {
                return if bare {
                    Err("a value representation that is not two letters".into())
                } else {
                    Ok(())
                };
            }
            if LONG.contains(&&vr) {
                rd(&mut r, &mut buf[6..12])?;
                pos += 8;
                let l = u32_at(&buf[8..12]);
                if &vr == b"UN" && l == u32::MAX {
                    return Ok(());
                }
                (l, &vr == b"SQ")
            } else {
                rd(&mut r, &mut buf[6..8])?;
                pos += 4;
                (u32::from(u16_at(&buf, 6, b)), false)
            }
        } else {
            rd(&mut r, &mut buf[4..8])?;
            pos += 4;
            let l = u32_at(&buf[4..8]);
            // Implicit VR: a value that starts with an item tag is a sequence.
            let mut peek = [0u8; 4];
            let is_seq = l != u32::MAX && u64::from(l) >= 8 && r.read_exact(&mut peek).is_ok() && {
                r.seek_relative(-4).map_err(|e| e.to_string())?;
                u32_at(&peek) == 0xE000_FFFE || peek == [0xFE, 0xFF, 0x00, 0xE0]
            };
            (l, is_seq)
        };
        if length == u32::MAX {
            nested = true;
            continue; // undefined: its contents follow
        }
        nested |= sequence;
        let left = len - pos.min(len);
        if u64::from(length) > left && (group, element) == (0x7FE0, 0x0010) {
            return Err(format!(
                "pixel data is truncated: (7FE0,0010) declares {length} bytes, but only {left} \
                 remain in the file"
            ));
        }
        if u64::from(length) > left {
            return Err(format!(
                "element ({group:04X},{element:04X}) declares {length} bytes, but only {left} \
                 remain in the file"
            ));
        }
        if meta && group == 0x0002 && element == 0x0010 && length <= 64 {
            syntax = vec![0u8; length as usize];
            rd(&mut r, &mut syntax)?;
            pos += u64::from(length);
        } else if !sequence {
            r.seek_relative(i64::from(length))
                .map_err(|e| e.to_string())?;
            pos += u64::from(length);
        }
    }
    if bare && pos != len {
        return Err(format!(
            "{} bytes after the last element",
            len.saturating_sub(pos)
        ));
    }
    Ok(())
}

/// A read error of dicom-rs as blobby's error for `path`, with its causes.
fn read_error(path: &Path, e: impl std::error::Error) -> DicomError {
    let mut message = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let t = s.to_string();
        if !message.contains(&t) {
            message.push_str(": ");
            message.push_str(&t);
        }
        source = s.source();
    }
    if message.contains("(7FE0,0010)") && message.contains("fill whole buffer") {
        message = format!("pixel data is truncated ({message})");
    }
    DicomError::Read {
        path: path.to_path_buf(),
        message,
    }
}

/// The most a compressed frame is taken to shrink (the allocation a small file can ask for
/// is bounded by it): far beyond what JPEG, JPEG 2000 or RLE give on real images.
const MAX_COMPRESSION: u64 = 4096;

/// Checks that the file can hold the pixel data its header declares, before the volume is
/// allocated: every byte for native syntaxes, a bounded ratio for compressed ones.
fn check_size(path: &Path, h: &DicomHeader, frames: u32) -> Result<(), DicomError> {
    let len = std::fs::metadata(path)
        .map_err(|e| DicomError::io(path, e))?
        .len();
    let needed = h.frame_bytes().saturating_mul(u64::from(frames));
    // The file is held in memory while its frames are decoded.
    crate::limits::check_io(needed.saturating_add(len), || {
        format!("{frames} frame(s) of {}x{} pixels", h.columns, h.rows)
    })
    .map_err(|e| DicomError::io(path, e))?;
    let packed = h.transfer_syntax.is_compressed()
        || h.transfer_syntax == TransferSyntax::DeflatedExplicitVrLittleEndian;
    if packed {
        if needed / MAX_COMPRESSION > len {
            return Err(DicomError::Unsupported {
                path: path.to_path_buf(),
                what: format!(
                    "{frames} compressed frame(s) of {}x{} declare {needed} bytes of pixels from a {len}-byte file (more than {MAX_COMPRESSION}:1): the header is wrong",
                    h.columns, h.rows
                ),
            });
        }
    } else if len < needed {
        return Err(DicomError::TruncatedPixelData {
            path: path.to_path_buf(),
            needed,
            found: len,
        });
    }
    Ok(())
}

/// A message as an error.
#[derive(Debug)]
struct Msg(&'static str);

impl std::fmt::Display for Msg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0)
    }
}

impl std::error::Error for Msg {}

/// Opens a file. `header_only` stops before Pixel Data (Part 10 files only).
pub(super) fn open(
    path: &Path,
    header_only: bool,
) -> Result<Result<DefaultDicomObject, &'static str>, DicomError> {
    let start = match start(path)? {
        Ok(s) => s,
        Err(reason) => return Ok(Err(reason)),
    };
    if let Err(message) = check_lengths(path, &start) {
        return match start {
            // Recognised by two bytes only: what does not walk as a data set is not DICOM.
            Start::Bare(_) => {
                let _ = message;
                Ok(Err(
                    "no DICM magic at byte 128, and what follows does not walk as a data set \
                     (an element's length, order or end is wrong)",
                ))
            }
            Start::Part10 => Err(DicomError::Read {
                path: path.to_path_buf(),
                message,
            }),
        };
    }
    match start {
        Start::Part10 => {
            let mut o = OpenFileOptions::new();
            if header_only {
                o = o.read_until(tags::PIXEL_DATA);
            }
            o.open_file(path)
                .map(Ok)
                .map_err(|e| unknown_syntax(path).unwrap_or_else(|| read_error(path, e)))
        }
        Start::Bare(ts_uid) => {
            let ts = TransferSyntaxRegistry
                .get(ts_uid)
                .ok_or_else(|| read_error(path, Msg("no transfer syntax")))?;
            let file = crate::limits::open_regular(path).map_err(|e| DicomError::io(path, e))?;
            let obj = match InMemDicomObject::read_dataset_with_ts(BufReader::new(file), ts) {
                Ok(o) => o,
                // Recognised by two bytes only: a file that does not parse is not DICOM.
                Err(_) => {
                    return Ok(Err(
                        "no DICM magic at byte 128, and the data set it seems to start with is malformed",
                    ));
                }
            };
            let meta = FileMetaTableBuilder::new()
                .transfer_syntax(ts_uid)
                .media_storage_sop_class_uid("1.2.840.10008.5.1.4.1.1.7")
                .media_storage_sop_instance_uid("2.25.0");
            obj.with_meta(meta).map(Ok).map_err(|e| read_error(path, e))
        }
    }
}

/// When a Part 10 file does not open, whether its meta group names a transfer syntax that no
/// decoder here knows: the error then names the syntax.
fn unknown_syntax(path: &Path) -> Option<DicomError> {
    let mut head = Vec::new();
    crate::limits::open_regular(path)
        .ok()?
        .take(64 * 1024)
        .read_to_end(&mut head)
        .ok()?;
    let at = if head.len() >= 132 && &head[128..132] == b"DICM" {
        128
    } else {
        0
    };
    let meta = dicom_object::meta::FileMetaTable::from_reader(&head[at..]).ok()?;
    let uid = meta.transfer_syntax().trim_end_matches('\0').to_owned();
    if TransferSyntaxRegistry.get(&uid).is_some() && TransferSyntax::from_uid(&uid).is_some() {
        return None;
    }
    Some(DicomError::UnsupportedTransferSyntax {
        path: path.to_path_buf(),
        name: super::parse::transfer_syntax_name(&uid),
        uid,
    })
}

fn get(obj: &InMemDicomObject, t: Tag) -> Option<&dicom_object::mem::InMemElement> {
    obj.get(t)
}

/// The bytes of an element read without a known VR (`UN`, as some writers store standard
/// elements), if it is one.
fn unknown_bytes(e: &dicom_object::mem::InMemElement) -> Option<&[u8]> {
    match e.value() {
        Value::Primitive(PrimitiveValue::U8(b)) if e.vr() == dicom_core::VR::UN => Some(b),
        _ => None,
    }
}

/// An element as text: its string value, or the text of an `UN` element.
fn elem_text(e: &dicom_object::mem::InMemElement) -> Option<String> {
    let s = match unknown_bytes(e) {
        Some(b) => String::from_utf8_lossy(b).into_owned(),
        None => e.to_str().ok()?.into_owned(),
    };
    Some(
        s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
            .to_owned(),
    )
}

fn text(obj: &InMemDicomObject, t: Tag) -> String {
    get(obj, t).and_then(elem_text).unwrap_or_default()
}

fn tag_u32(t: Tag) -> u32 {
    tag(t.group(), t.element())
}

/// The element `t` when present and not empty.
fn present(obj: &InMemDicomObject, t: Tag) -> Option<&dicom_object::mem::InMemElement> {
    get(obj, t).filter(|e| !e.is_empty())
}

/// An invalid value of element `t`.
fn invalid(path: &Path, t: Tag, message: String) -> DicomError {
    DicomError::InvalidValue {
        path: path.to_path_buf(),
        tag: tag_u32(t),
        message,
    }
}

/// An integer element, `None` when absent or empty; an error when present but not a number.
fn int<T: num_traits::NumCast + Copy>(
    path: &Path,
    obj: &InMemDicomObject,
    t: Tag,
) -> Result<Option<T>, DicomError> {
    let Some(e) = present(obj, t) else {
        return Ok(None);
    };
    let v: i64 = match unknown_bytes(e) {
        // An IS written as text, or a binary US, in an UN element.
        Some(b) if b.iter().all(|c| c.is_ascii_digit() || b" +-\0".contains(c)) => {
            let s = elem_text(e).unwrap_or_default();
            s.parse()
                .map_err(|_| invalid(path, t, format!("is not an integer ({s:?})")))?
        }
        Some(&[a, b]) => i64::from(u16::from_le_bytes([a, b])),
        Some(b) => {
            return Err(invalid(
                path,
                t,
                format!("is {} bytes of no integer", b.len()),
            ));
        }
        None => e
            .to_int()
            .map_err(|err| invalid(path, t, format!("is not an integer ({err})")))?,
    };
    num_traits::cast(v)
        .map(Some)
        .ok_or_else(|| invalid(path, t, format!("is {v}, out of range")))
}

/// A list of numbers, `None` when absent or empty.
fn float_list(path: &Path, obj: &InMemDicomObject, t: Tag) -> Result<Option<Vec<f64>>, DicomError> {
    let Some(e) = present(obj, t) else {
        return Ok(None);
    };
    let bad = |message: String| invalid(path, t, message);
    let v: Vec<f64> = match unknown_bytes(e) {
        Some(_) => {
            let s = elem_text(e).unwrap_or_default();
            s.split('\\')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad(format!("is not a list of numbers ({s:?})")))?
        }
        None => e
            .to_multi_float64()
            .map_err(|err| bad(format!("is not a list of numbers ({err})")))?,
    };
    if v.iter().any(|x| !x.is_finite()) {
        return Err(bad(format!("is not finite: {v:?}")));
    }
    Ok(Some(v))
}

/// A list of `N` numbers (extra values ignored), `None` when absent or empty.
fn floats<const N: usize>(
    path: &Path,
    obj: &InMemDicomObject,
    t: Tag,
) -> Result<Option<[f64; N]>, DicomError> {
    let Some(v) = float_list(path, obj, t)? else {
        return Ok(None);
    };
    if v.len() < N {
        return Err(invalid(
            path,
            t,
            format!("has {} values; expected {N}", v.len()),
        ));
    }
    let mut out = [0.0; N];
    out.copy_from_slice(&v[..N]);
    Ok(Some(out))
}

fn float(path: &Path, obj: &InMemDicomObject, t: Tag) -> Result<Option<f64>, DicomError> {
    Ok(floats::<1>(path, obj, t)?.map(|v| v[0]))
}

/// The first item of a sequence.
fn first_item(obj: &InMemDicomObject, t: Tag) -> Option<&InMemDicomObject> {
    get(obj, t).and_then(|e| e.items()).and_then(|i| i.first())
}

/// The values of a header element looked up in a frame's functional groups first (per-frame,
/// then shared), then at the top level.
struct Groups<'a> {
    top: &'a InMemDicomObject,
    shared: Option<&'a InMemDicomObject>,
}

impl<'a> Groups<'a> {
    /// `seq` > first item > `t`, in `item`, else in the shared groups.
    fn find<T>(
        &self,
        item: Option<&'a InMemDicomObject>,
        seq: Tag,
        f: impl Fn(&'a InMemDicomObject) -> Result<Option<T>, DicomError>,
    ) -> Result<Option<T>, DicomError> {
        for g in [item, self.shared].into_iter().flatten() {
            if let Some(s) = first_item(g, seq) {
                if let Some(v) = f(s)? {
                    return Ok(Some(v));
                }
            }
        }
        Ok(None)
    }
}

/// The header values of an opened file, and its frames.
pub(super) fn header(path: &Path, obj: &DefaultDicomObject) -> Result<Probe, DicomError> {
    let ts_uid = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches('\0')
        .to_owned();
    let ds: &InMemDicomObject = obj;
    let rows: Option<u16> = int(path, ds, tags::ROWS)?;
    let columns: Option<u16> = int(path, ds, tags::COLUMNS)?;
    let bits_allocated: Option<u16> = int(path, ds, tags::BITS_ALLOCATED)?;
    let (Some(rows), Some(columns), Some(bits_allocated)) = (rows, columns, bits_allocated) else {
        return Ok(Probe::NotImage);
    };
    let transfer_syntax =
        TransferSyntax::from_uid(&ts_uid).ok_or_else(|| DicomError::UnsupportedTransferSyntax {
            path: path.to_path_buf(),
            uid: ts_uid.clone(),
            name: super::parse::transfer_syntax_name(&ts_uid),
        })?;
    let bits_stored = int(path, ds, tags::BITS_STORED)?.unwrap_or(bits_allocated);
    let number_of_frames: u32 = int(path, ds, tags::NUMBER_OF_FRAMES)?.unwrap_or(1).max(1);
    let shared = first_item(ds, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let groups = Groups { top: ds, shared };
    let per_frame: Vec<&InMemDicomObject> = get(ds, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items())
        .map(|i| i.iter().collect())
        .unwrap_or_default();
    let orientation_of = |item: Option<&InMemDicomObject>| {
        groups.find(item, tags::PLANE_ORIENTATION_SEQUENCE, |s| {
            floats::<6>(path, s, tags::IMAGE_ORIENTATION_PATIENT)
        })
    };
    let image_orientation = match orientation_of(per_frame.first().copied())? {
        Some(o) => Some(o),
        None => floats::<6>(path, groups.top, tags::IMAGE_ORIENTATION_PATIENT)?,
    };
    let measure = |t: Tag| -> Result<Option<f64>, DicomError> {
        match groups.find(
            per_frame.first().copied(),
            tags::PIXEL_MEASURES_SEQUENCE,
            |s| float(path, s, t),
        )? {
            Some(v) => Ok(Some(v)),
            None => float(path, ds, t),
        }
    };
    let pixel_spacing = match groups.find(
        per_frame.first().copied(),
        tags::PIXEL_MEASURES_SEQUENCE,
        |s| floats::<2>(path, s, tags::PIXEL_SPACING),
    )? {
        Some(v) => Some(v),
        None => floats::<2>(path, ds, tags::PIXEL_SPACING)?,
    };
    let slice_thickness = measure(tags::SLICE_THICKNESS)?;
    let spacing_between_slices = measure(tags::SPACING_BETWEEN_SLICES)?;
    // Rescale: the top level, or the Pixel Value Transformation functional group.
    let rescale = |t: Tag| -> Result<Option<f64>, DicomError> {
        match float(path, ds, t)? {
            Some(v) => Ok(Some(v)),
            None => groups.find(
                per_frame.first().copied(),
                tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
                |s| float(path, s, t),
            ),
        }
    };
    let image_position = floats::<3>(path, ds, tags::IMAGE_POSITION_PATIENT)?;
    let mut frames: Vec<Frame> = Vec::new();
    if number_of_frames > 1 {
        if !per_frame.is_empty() {
            if per_frame.len() as u32 != number_of_frames {
                return Err(DicomError::InvalidValue {
                    path: path.to_path_buf(),
                    tag: tag_u32(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE),
                    message: format!(
                        "has {} items for {number_of_frames} frames",
                        per_frame.len()
                    ),
                });
            }
            for (k, item) in per_frame.iter().enumerate() {
                let position = groups.find(Some(item), tags::PLANE_POSITION_SEQUENCE, |s| {
                    floats::<3>(path, s, tags::IMAGE_POSITION_PATIENT)
                })?;
                frames.push(Frame {
                    index: k as u32,
                    position,
                    orientation: orientation_of(Some(item))?,
                });
            }
        } else if let (Some(p), Some(o)) = (image_position, image_orientation) {
            // RT Dose and other multi-frame images: frames along the slice normal, at the
            // Grid Frame Offset Vector, or at the slice spacing.
            let offsets: Option<Vec<f64>> = float_list(path, ds, tags::GRID_FRAME_OFFSET_VECTOR)?
                .filter(|v| v.len() as u32 == number_of_frames);
            let step = spacing_between_slices.or(slice_thickness);
            let offsets: Vec<f64> = match (offsets, step) {
                (Some(v), _) => v,
                (None, Some(s)) => (0..number_of_frames).map(|k| f64::from(k) * s).collect(),
                // No frame positions: the frames can be read one by one, but a series of
                // them has no geometry (the series reader says so).
                (None, None) => Vec::new(),
            };
            let n = super::cross([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
            let len = super::norm(n).max(f64::MIN_POSITIVE);
            for k in 0..number_of_frames {
                let pos = offsets
                    .get(k as usize)
                    .map(|d| [0, 1, 2].map(|c| p[c] + d * n[c] / len));
                frames.push(Frame {
                    index: k,
                    position: pos,
                    orientation: Some(o),
                });
            }
        } else {
            for k in 0..number_of_frames {
                frames.push(Frame {
                    index: k,
                    position: None,
                    orientation: image_orientation,
                });
            }
        }
    } else {
        frames.push(Frame {
            index: 0,
            position: match image_position {
                Some(p) => Some(p),
                None => groups.find(
                    per_frame.first().copied(),
                    tags::PLANE_POSITION_SEQUENCE,
                    |s| floats::<3>(path, s, tags::IMAGE_POSITION_PATIENT),
                )?,
            },
            orientation: image_orientation,
        });
    }
    let header = DicomHeader {
        transfer_syntax,
        sop_class_uid: text(ds, tags::SOP_CLASS_UID),
        sop_instance_uid: text(ds, tags::SOP_INSTANCE_UID),
        modality: text(ds, tags::MODALITY),
        series_description: text(ds, tags::SERIES_DESCRIPTION),
        study_uid: text(ds, tags::STUDY_INSTANCE_UID),
        series_uid: text(ds, tags::SERIES_INSTANCE_UID),
        series_number: int(path, ds, tags::SERIES_NUMBER)?,
        instance_number: int(path, ds, tags::INSTANCE_NUMBER)?,
        image_position: frames[0].position,
        image_orientation: frames[0].orientation.or(image_orientation),
        pixel_spacing,
        slice_thickness,
        spacing_between_slices,
        rows,
        columns,
        samples_per_pixel: int(path, ds, tags::SAMPLES_PER_PIXEL)?.unwrap_or(1),
        photometric: {
            let p = text(ds, tags::PHOTOMETRIC_INTERPRETATION);
            if p.is_empty() {
                "MONOCHROME2".into()
            } else {
                p
            }
        },
        number_of_frames,
        frame: 0,
        bits_allocated,
        bits_stored,
        high_bit: int(path, ds, tags::HIGH_BIT)?.unwrap_or(bits_stored.saturating_sub(1)),
        pixel_representation: int(path, ds, tags::PIXEL_REPRESENTATION)?.unwrap_or(0),
        rescale_intercept: rescale(tags::RESCALE_INTERCEPT)?.unwrap_or(0.0),
        rescale_slope: rescale(tags::RESCALE_SLOPE)?.unwrap_or(1.0),
    };
    Ok(Probe::Image(Box::new(header), frames))
}

/// Opens a file's header (stopping before its pixel data), and checks that the file is
/// large enough for the pixel data the header declares.
pub(super) fn probe(path: &Path) -> Result<Probe, DicomError> {
    match open(path, true)? {
        Err(reason) => Ok(Probe::NotDicom(reason)),
        Ok(obj) => {
            let p = header(path, &obj)?;
            if let Probe::Image(h, frames) = &p {
                check_size(path, h, frames.len() as u32)?;
            }
            Ok(p)
        }
    }
}

/// The pixel data of an opened file, ready to cut into frames: native samples as
/// little-endian bytes or as the 16-bit words dicom-rs read (no copy), or the object itself
/// for encapsulated data.
pub(super) enum Pixels<'a> {
    Native(std::borrow::Cow<'a, [u8]>),
    Words(&'a [u16]),
    Encapsulated,
}

/// The pixel data of `obj` for [`decode_frame`].
///
/// An OW element is read as 16-bit words in the file's byte order; samples of other sizes
/// in a big-endian file need their bytes put back: 8-bit samples are the words' bytes in
/// stored order, 32-bit samples two words, high word first.
pub(super) fn pixels<'a>(
    path: &Path,
    obj: &'a DefaultDicomObject,
    h: &DicomHeader,
) -> Result<Pixels<'a>, DicomError> {
    let e = obj
        .get(tags::PIXEL_DATA)
        .ok_or_else(|| DicomError::NotAnImage {
            path: path.to_path_buf(),
        })?;
    let big = h.transfer_syntax == TransferSyntax::ExplicitVrBigEndian;
    Ok(match e.value() {
        Value::PixelSequence(_) => Pixels::Encapsulated,
        Value::Primitive(PrimitiveValue::U8(v)) => Pixels::Native(std::borrow::Cow::Borrowed(v)),
        Value::Primitive(PrimitiveValue::U16(v)) => match (big, h.bits_allocated) {
            (_, 16) => Pixels::Words(v),
            (true, 8) => Pixels::Native(v.iter().flat_map(|w| w.to_be_bytes()).collect()),
            (true, 32) => Pixels::Native(
                v.chunks(2)
                    .flat_map(|p| {
                        let (hi, lo) = (p[0], p.get(1).copied().unwrap_or(0));
                        lo.to_le_bytes().into_iter().chain(hi.to_le_bytes())
                    })
                    .collect(),
            ),
            _ => Pixels::Native(v.iter().flat_map(|w| w.to_le_bytes()).collect()),
        },
        Value::Primitive(p) => Pixels::Native(p.to_bytes().into_owned().into()),
        Value::Sequence(_) => {
            return Err(read_error(
                path,
                Msg("Pixel Data is a sequence, not pixels"),
            ));
        }
    })
}

/// Checks the RLE header of a frame (DICOM PS3.5 G.5: a segment count of at most 15 and
/// offsets inside the fragment) before the decoder trusts it: a hostile count would make it
/// allocate from the count alone.
fn check_rle(obj: &DefaultDicomObject, frame: u32) -> Result<(), &'static str> {
    let Some(Value::PixelSequence(seq)) = obj.get(tags::PIXEL_DATA).map(|e| e.value()) else {
        return Err("no encapsulated pixel data");
    };
    let fragment = seq
        .fragments()
        .get(frame as usize)
        .ok_or("fewer RLE fragments than frames")?;
    if fragment.len() < 64 {
        return Err("an RLE fragment shorter than its 64-byte header");
    }
    let word = |i: usize| {
        u32::from_le_bytes([
            fragment[i],
            fragment[i + 1],
            fragment[i + 2],
            fragment[i + 3],
        ])
    };
    let n = word(0) as usize;
    if n == 0 || n > 15 {
        return Err("an RLE header with a segment count outside 1..=15");
    }
    let mut last = 63u32;
    for s in 0..n {
        let off = word(4 + 4 * s);
        if off <= last || off as usize >= fragment.len() {
            return Err("an RLE header with a segment offset outside its fragment");
        }
        last = off;
    }
    Ok(())
}

thread_local! {
    /// Whether this thread is inside a codec call of [`contained`].
    static IN_CODEC: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs a third-party codec, turning a panic of its own (some decoders index out of bounds
/// on malformed data) into `None`. The panic's message is not printed: the panic hook is
/// wrapped, once, to stay silent while a thread is inside a codec, and to behave as before
/// everywhere else.
fn contained<R>(f: impl FnOnce() -> R) -> Option<R> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_CODEC.with(|c| c.get()) {
                previous(info);
            }
        }));
    });
    IN_CODEC.with(|c| c.set(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    IN_CODEC.with(|c| c.set(false));
    r.ok()
}

/// Decodes frame `frame` of `obj` into `out` (`rows * columns` samples of the stored type),
/// masked to Bits Stored at High Bit and sign-extended; MONOCHROME1 is not inverted here.
pub(super) fn decode_frame<T: FromWord>(
    path: &Path,
    obj: &DefaultDicomObject,
    pixels: &Pixels,
    h: &DicomHeader,
    frame: u32,
    out: &mut [T],
) -> Result<(), DicomError> {
    let info = h.check_format(path)?;
    let needed = h.frame_bytes();
    let layout = PixelLayout {
        bytes: info.bytes,
        big: false,
        swap_pairs: false,
        shift: info.shift,
        bits: info.bits,
        signed: info.signed,
    };
    if out.len() != h.pixel_count() {
        return Err(DicomError::Unsupported {
            path: path.to_path_buf(),
            what: "the file changed while the series was read".into(),
        });
    }
    let decoded;
    let bytes: &[u8] = match pixels {
        Pixels::Native(_) | Pixels::Words(_) if h.transfer_syntax.is_compressed() => {
            return Err(DicomError::Decode {
                path: path.to_path_buf(),
                syntax: h.transfer_syntax,
                message: "the pixel data is not encapsulated, as this transfer syntax requires"
                    .into(),
            });
        }
        Pixels::Native(all) => {
            let start = needed * u64::from(frame);
            let end = start + needed;
            if (all.len() as u64) < end {
                return Err(DicomError::TruncatedPixelData {
                    path: path.to_path_buf(),
                    needed: end,
                    found: all.len() as u64,
                });
            }
            &all[start as usize..end as usize]
        }
        Pixels::Words(words) => {
            let n = h.pixel_count();
            let start = n * frame as usize;
            let Some(w) = words.get(start..start + n) else {
                return Err(DicomError::TruncatedPixelData {
                    path: path.to_path_buf(),
                    needed: 2 * (start + n) as u64,
                    found: 2 * words.len() as u64,
                });
            };
            decode_words(w, &layout, out);
            return Ok(());
        }
        Pixels::Encapsulated => {
            let fail = |message: String| DicomError::Decode {
                path: path.to_path_buf(),
                syntax: h.transfer_syntax,
                message,
            };
            if h.transfer_syntax == TransferSyntax::RleLossless {
                check_rle(obj, frame).map_err(|m| fail(m.into()))?;
            }
            decoded = contained(|| obj.decode_pixel_data_frame(frame))
                .ok_or_else(|| fail("the decoder failed on malformed compressed data".into()))?
                .map_err(|e| fail(e.to_string()))?;
            let d = decoded.data();
            if (d.len() as u64) < needed {
                return Err(DicomError::TruncatedPixelData {
                    path: path.to_path_buf(),
                    needed,
                    found: d.len() as u64,
                });
            }
            d
        }
    };
    decode_pixels(bytes, &layout, out);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dicom_core::{DataElement, VR};

    #[test]
    fn unknown_vr_elements_are_read_as_their_standard_values() {
        let p = Path::new("f.dcm");
        let obj = InMemDicomObject::from_element_iter([
            // IS and DS written as text, and a binary US, each with VR UN.
            DataElement::new(
                tags::NUMBER_OF_FRAMES,
                VR::UN,
                PrimitiveValue::U8(b"12".to_vec().into()),
            ),
            DataElement::new(
                tags::ROWS,
                VR::UN,
                PrimitiveValue::U8(vec![0x00, 0x02].into()),
            ),
            DataElement::new(
                tags::IMAGE_POSITION_PATIENT,
                VR::UN,
                PrimitiveValue::U8(b"1.5\\-2\\3e1 ".to_vec().into()),
            ),
            DataElement::new(
                tags::COLUMNS,
                VR::UN,
                PrimitiveValue::U8(vec![1, 2, 3].into()),
            ),
        ]);
        assert_eq!(
            int::<u32>(p, &obj, tags::NUMBER_OF_FRAMES).unwrap(),
            Some(12)
        );
        assert_eq!(int::<u16>(p, &obj, tags::ROWS).unwrap(), Some(512));
        assert_eq!(
            floats::<3>(p, &obj, tags::IMAGE_POSITION_PATIENT).unwrap(),
            Some([1.5, -2.0, 30.0])
        );
        assert!(int::<u16>(p, &obj, tags::COLUMNS).is_err());
        assert_eq!(int::<u16>(p, &obj, tags::BITS_STORED).unwrap(), None);
    }
}
