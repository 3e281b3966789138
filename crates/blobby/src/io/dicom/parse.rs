//! Low-level DICOM Part 10 parsing: file detection, the file meta group, element headers in
//! the four native transfer syntaxes, sequence skipping, the small tag dictionary, header
//! value decoding and pixel decoding.
//!
//! Everything here works on byte slices already in memory and never allocates from a length
//! field: every length is checked against the bytes that remain before it is used.

use std::io::Read;

use super::{DicomHeader, TransferSyntax};

/// The "undefined length" marker.
pub(super) const UNDEFINED: u32 = 0xFFFF_FFFF;
/// Item (FFFE,E000).
pub(super) const ITEM: u32 = 0xFFFE_E000;
/// Item Delimitation Item (FFFE,E00D).
pub(super) const ITEM_DELIM: u32 = 0xFFFE_E00D;
/// Sequence Delimitation Item (FFFE,E0DD).
pub(super) const SEQ_DELIM: u32 = 0xFFFE_E0DD;
/// Pixel Data (7FE0,0010).
pub(super) const PIXEL_DATA: u32 = 0x7FE0_0010;
/// Transfer Syntax UID (0002,0010).
const TRANSFER_SYNTAX_TAG: u32 = 0x0002_0010;

/// Deepest sequence nesting accepted (protects the stack from hostile files).
const MAX_DEPTH: usize = 64;

/// Largest inflated data set accepted for the deflated transfer syntax.
const MAX_INFLATED: u64 = 1 << 32;

/// Builds a tag from its group and element numbers.
pub(super) const fn tag(group: u16, element: u16) -> u32 {
    ((group as u32) << 16) | element as u32
}

/// Formats a tag as `(GGGG,EEEE)`.
pub(super) fn fmt_tag(t: u32) -> String {
    format!("({:04X},{:04X})", t >> 16, t & 0xFFFF)
}

/// Byte order and VR encoding of a data set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Syntax {
    /// Whether each element states its VR.
    pub explicit: bool,
    /// Whether numbers are big endian.
    pub big: bool,
}

/// Implicit VR little endian (also the encoding of the contents of an undefined-length UN).
pub(super) const IMPLICIT_LE: Syntax = Syntax {
    explicit: false,
    big: false,
};
/// Explicit VR little endian (always the encoding of the file meta group).
pub(super) const EXPLICIT_LE: Syntax = Syntax {
    explicit: true,
    big: false,
};
/// Explicit VR big endian.
pub(super) const EXPLICIT_BE: Syntax = Syntax {
    explicit: true,
    big: true,
};

/// A tag the reader uses, with its VR (for implicit VR files) and name (for messages).
pub(super) struct TagInfo {
    /// The tag.
    pub tag: u32,
    /// Its value representation.
    pub vr: [u8; 2],
    /// Its keyword-like name.
    pub name: &'static str,
}

macro_rules! dict {
    ($(($g:literal, $e:literal, $vr:literal, $name:literal)),* $(,)?) => {
        &[$(TagInfo { tag: tag($g, $e), vr: *$vr, name: $name }),*]
    };
}

/// The built-in dictionary: the tags this reader decodes, sorted by tag.
pub(super) const DICTIONARY: &[TagInfo] = dict![
    (0x0002, 0x0000, b"UL", "File Meta Information Group Length"),
    (0x0002, 0x0001, b"OB", "File Meta Information Version"),
    (0x0002, 0x0002, b"UI", "Media Storage SOP Class UID"),
    (0x0002, 0x0003, b"UI", "Media Storage SOP Instance UID"),
    (0x0002, 0x0010, b"UI", "Transfer Syntax UID"),
    (0x0002, 0x0012, b"UI", "Implementation Class UID"),
    (0x0002, 0x0013, b"SH", "Implementation Version Name"),
    (0x0008, 0x0016, b"UI", "SOP Class UID"),
    (0x0008, 0x0018, b"UI", "SOP Instance UID"),
    (0x0008, 0x0060, b"CS", "Modality"),
    (0x0008, 0x103E, b"LO", "Series Description"),
    (0x0018, 0x0050, b"DS", "Slice Thickness"),
    (0x0018, 0x0088, b"DS", "Spacing Between Slices"),
    (0x0020, 0x000D, b"UI", "Study Instance UID"),
    (0x0020, 0x000E, b"UI", "Series Instance UID"),
    (0x0020, 0x0011, b"IS", "Series Number"),
    (0x0020, 0x0013, b"IS", "Instance Number"),
    (0x0020, 0x0032, b"DS", "Image Position (Patient)"),
    (0x0020, 0x0037, b"DS", "Image Orientation (Patient)"),
    (0x0028, 0x0002, b"US", "Samples per Pixel"),
    (0x0028, 0x0004, b"CS", "Photometric Interpretation"),
    (0x0028, 0x0008, b"IS", "Number of Frames"),
    (0x0028, 0x0010, b"US", "Rows"),
    (0x0028, 0x0011, b"US", "Columns"),
    (0x0028, 0x0030, b"DS", "Pixel Spacing"),
    (0x0028, 0x0100, b"US", "Bits Allocated"),
    (0x0028, 0x0101, b"US", "Bits Stored"),
    (0x0028, 0x0102, b"US", "High Bit"),
    (0x0028, 0x0103, b"US", "Pixel Representation"),
    (0x0028, 0x1052, b"DS", "Rescale Intercept"),
    (0x0028, 0x1053, b"DS", "Rescale Slope"),
    (0x7FE0, 0x0010, b"OW", "Pixel Data"),
];

/// Dictionary entry of a tag.
pub(super) fn lookup(t: u32) -> Option<&'static TagInfo> {
    DICTIONARY
        .binary_search_by_key(&t, |info| info.tag)
        .ok()
        .and_then(|i| DICTIONARY.get(i))
}

/// `Name (GGGG,EEEE)` for a dictionary tag, `(GGGG,EEEE)` otherwise.
pub(super) fn tag_label(t: u32) -> String {
    match lookup(t) {
        Some(info) => format!("{} {}", info.name, fmt_tag(t)),
        None => fmt_tag(t),
    }
}

/// Every VR defined by the standard.
const KNOWN_VRS: [&[u8; 2]; 34] = [
    b"AE", b"AS", b"AT", b"CS", b"DA", b"DS", b"DT", b"FL", b"FD", b"IS", b"LO", b"LT", b"OB",
    b"OD", b"OF", b"OL", b"OV", b"OW", b"PN", b"SH", b"SL", b"SQ", b"SS", b"ST", b"SV", b"TM",
    b"UC", b"UI", b"UL", b"UN", b"UR", b"US", b"UT", b"UV",
];

/// VRs whose explicit encoding has 2 reserved bytes and a 4-byte length.
fn has_long_length(vr: [u8; 2]) -> bool {
    matches!(
        &vr,
        b"OB"
            | b"OW"
            | b"OF"
            | b"SQ"
            | b"UT"
            | b"UN"
            | b"OD"
            | b"OL"
            | b"UC"
            | b"UR"
            | b"UV"
            | b"SV"
            | b"OV"
    )
}

/// Name of a transfer syntax UID, for the ones this reader knows but cannot decode.
pub(super) fn transfer_syntax_name(uid: &str) -> Option<&'static str> {
    Some(match uid {
        "1.2.840.10008.1.2.1.98" => "Encapsulated Uncompressed Explicit VR Little Endian",
        "1.2.840.10008.1.2.4.50" => "JPEG Baseline (Process 1)",
        "1.2.840.10008.1.2.4.51" => "JPEG Extended (Process 2 & 4)",
        "1.2.840.10008.1.2.4.57" => "JPEG Lossless, Non-Hierarchical (Process 14)",
        "1.2.840.10008.1.2.4.70" => "JPEG Lossless, Non-Hierarchical, First-Order Prediction",
        "1.2.840.10008.1.2.4.80" => "JPEG-LS Lossless",
        "1.2.840.10008.1.2.4.81" => "JPEG-LS Lossy (Near-Lossless)",
        "1.2.840.10008.1.2.4.90" => "JPEG 2000 (Lossless Only)",
        "1.2.840.10008.1.2.4.91" => "JPEG 2000",
        "1.2.840.10008.1.2.4.92" => "JPEG 2000 Part 2 Multi-component (Lossless Only)",
        "1.2.840.10008.1.2.4.93" => "JPEG 2000 Part 2 Multi-component",
        "1.2.840.10008.1.2.4.94" => "JPIP Referenced",
        "1.2.840.10008.1.2.4.95" => "JPIP Referenced Deflate",
        "1.2.840.10008.1.2.4.100" => "MPEG2 Main Profile / Main Level",
        "1.2.840.10008.1.2.4.101" => "MPEG2 Main Profile / High Level",
        "1.2.840.10008.1.2.4.102" => "MPEG-4 AVC/H.264 High Profile / Level 4.1",
        "1.2.840.10008.1.2.4.103" => "MPEG-4 AVC/H.264 BD-compatible High Profile / Level 4.1",
        "1.2.840.10008.1.2.4.104" => "MPEG-4 AVC/H.264 High Profile / Level 4.2 For 2D Video",
        "1.2.840.10008.1.2.4.105" => "MPEG-4 AVC/H.264 High Profile / Level 4.2 For 3D Video",
        "1.2.840.10008.1.2.4.106" => "MPEG-4 AVC/H.264 Stereo High Profile / Level 4.2",
        "1.2.840.10008.1.2.4.107" => "HEVC/H.265 Main Profile / Level 5.1",
        "1.2.840.10008.1.2.4.108" => "HEVC/H.265 Main 10 Profile / Level 5.1",
        "1.2.840.10008.1.2.4.201" => "High-Throughput JPEG 2000 (Lossless Only)",
        "1.2.840.10008.1.2.4.202" => "High-Throughput JPEG 2000 with RPCL Options (Lossless Only)",
        "1.2.840.10008.1.2.4.203" => "High-Throughput JPEG 2000",
        "1.2.840.10008.1.2.5" => "RLE Lossless",
        _ => return None,
    })
}

/// A parse failure, without the file name (the caller adds it).
#[derive(Debug)]
pub(super) enum ParseError {
    /// Not a DICOM file at all: neither the `DICM` magic nor a data set at the start.
    NotDicom(&'static str),
    /// Broken structure at a byte offset.
    Malformed {
        /// Offset in the file, or in the inflated data set when `inflated`.
        offset: usize,
        /// Whether `offset` is in the inflated data set of a deflated file.
        inflated: bool,
        /// What is wrong.
        message: String,
    },
    /// A transfer syntax other than the four native ones.
    UnsupportedSyntax(String),
    /// The deflated data set cannot be inflated.
    Inflate(String),
    /// The Pixel Data element runs past the end of the data.
    PixelTruncated {
        /// Bytes its length field declares.
        declared: u64,
        /// Bytes left after its header.
        available: u64,
    },
    /// A needed element holds an invalid value.
    InvalidValue {
        /// The element.
        tag: u32,
        /// What is wrong.
        message: String,
    },
    /// A required element is absent.
    MissingTag(u32),
}

/// A read position in a byte slice.
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    inflated: bool,
}

impl<'a> Cursor<'a> {
    fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    fn err(&self, offset: usize, message: String) -> ParseError {
        ParseError::Malformed {
            offset,
            inflated: self.inflated,
            message,
        }
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n)?;
        let s = self.buf.get(self.pos..end)?;
        self.pos = end;
        Some(s)
    }

    fn peek_u16(&self, big: bool) -> Option<u16> {
        let b = self.buf.get(self.pos..self.pos.checked_add(2)?)?;
        Some(if big {
            u16::from_be_bytes([b[0], b[1]])
        } else {
            u16::from_le_bytes([b[0], b[1]])
        })
    }

    fn u16(&mut self, big: bool) -> Option<u16> {
        let v = self.peek_u16(big)?;
        self.pos += 2;
        Some(v)
    }

    fn u32(&mut self, big: bool) -> Option<u32> {
        let b = self.take(4)?;
        let a = [b[0], b[1], b[2], b[3]];
        Some(if big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }

    /// Takes the `len`-byte value of the element `t` whose header started at `start`.
    fn value(&mut self, t: u32, len: u32, start: usize) -> Result<&'a [u8], ParseError> {
        let left = self.remaining();
        match usize::try_from(len).ok().and_then(|n| self.take(n)) {
            Some(v) => Ok(v),
            None => Err(self.err(
                start,
                format!(
                    "the length field of {} says {len} bytes but only {left} bytes are left",
                    tag_label(t)
                ),
            )),
        }
    }
}

/// An element header.
#[derive(Debug, Clone, Copy)]
struct Header {
    tag: u32,
    /// The VR: stated (explicit), from the dictionary (implicit), or `None`.
    vr: Option<[u8; 2]>,
    len: u32,
    /// Offset of the header.
    start: usize,
}

/// Reads an element header (item and delimiter tags have no VR in any syntax).
fn read_header(cur: &mut Cursor<'_>, syn: Syntax) -> Result<Header, ParseError> {
    let start = cur.pos;
    let eof = |cur: &Cursor<'_>| cur.err(start, "the data ends inside an element header".into());
    let group = cur.u16(syn.big).ok_or_else(|| eof(cur))?;
    let element = cur.u16(syn.big).ok_or_else(|| eof(cur))?;
    let t = tag(group, element);
    if group == 0xFFFE || !syn.explicit {
        let len = cur.u32(syn.big).ok_or_else(|| eof(cur))?;
        let vr = if group == 0xFFFE {
            None
        } else {
            lookup(t).map(|info| info.vr)
        };
        return Ok(Header {
            tag: t,
            vr,
            len,
            start,
        });
    }
    let vr_bytes = cur.take(2).ok_or_else(|| eof(cur))?;
    let vr = [vr_bytes[0], vr_bytes[1]];
    if !KNOWN_VRS.contains(&&vr) {
        return Err(cur.err(
            start,
            format!(
                "element {} has the invalid VR bytes {:02X} {:02X} (an explicit VR was expected)",
                tag_label(t),
                vr[0],
                vr[1]
            ),
        ));
    }
    let len = if has_long_length(vr) {
        cur.take(2).ok_or_else(|| eof(cur))?;
        cur.u32(syn.big).ok_or_else(|| eof(cur))?
    } else {
        u32::from(cur.u16(syn.big).ok_or_else(|| eof(cur))?)
    };
    Ok(Header {
        tag: t,
        vr: Some(vr),
        len,
        start,
    })
}

/// Skips the contents of an undefined-length element (a sequence), choosing the encoding of
/// its contents from the VR: an undefined-length UN holds implicit VR little endian.
fn skip_undefined(
    cur: &mut Cursor<'_>,
    syn: Syntax,
    h: &Header,
    depth: usize,
) -> Result<(), ParseError> {
    let inner = if !syn.explicit {
        syn
    } else {
        match h.vr.as_ref() {
            Some(b"SQ") => syn,
            Some(b"UN") => IMPLICIT_LE,
            _ => {
                let vr = h.vr.map(|v| String::from_utf8_lossy(&v).into_owned());
                return Err(cur.err(
                    h.start,
                    format!(
                        "element {} ({}) has an undefined length, which only sequences may have",
                        tag_label(h.tag),
                        vr.unwrap_or_else(|| "no VR".into())
                    ),
                ));
            }
        }
    };
    skip_sequence(cur, inner, depth)
}

/// Skips the items of an undefined-length sequence up to and including its delimiter.
fn skip_sequence(cur: &mut Cursor<'_>, syn: Syntax, depth: usize) -> Result<(), ParseError> {
    if depth > MAX_DEPTH {
        return Err(cur.err(
            cur.pos,
            format!("sequences are nested more than {MAX_DEPTH} levels deep"),
        ));
    }
    loop {
        let h = read_header(cur, syn)?;
        match h.tag {
            SEQ_DELIM => return Ok(()),
            ITEM if h.len == UNDEFINED => skip_item(cur, syn, depth)?,
            ITEM => {
                cur.value(h.tag, h.len, h.start)?;
            }
            other => {
                return Err(cur.err(
                    h.start,
                    format!(
                        "found {} inside a sequence, where an item or a sequence delimiter \
                         was expected",
                        fmt_tag(other)
                    ),
                ));
            }
        }
    }
}

/// Skips the elements of an undefined-length item up to and including its delimiter.
fn skip_item(cur: &mut Cursor<'_>, syn: Syntax, depth: usize) -> Result<(), ParseError> {
    loop {
        let h = read_header(cur, syn)?;
        match h.tag {
            ITEM_DELIM => return Ok(()),
            ITEM | SEQ_DELIM => {
                return Err(cur.err(
                    h.start,
                    format!("found {} inside a sequence item", fmt_tag(h.tag)),
                ));
            }
            _ if h.len == UNDEFINED => skip_undefined(cur, syn, &h, depth + 1)?,
            _ => {
                cur.value(h.tag, h.len, h.start)?;
            }
        }
    }
}

/// The start of a file's data set, after detection and the file meta group.
pub(super) struct Prepared {
    /// The transfer syntax of the data set.
    pub syntax: TransferSyntax,
    /// Offset of the data set in the file (0 in `inflated`).
    pub start: usize,
    /// The inflated data set of a deflated file.
    pub inflated: Option<Vec<u8>>,
    /// Whether the file has neither a preamble nor a meta group (detected from its first
    /// element only, so a parse failure may just mean it is not DICOM).
    pub bare: bool,
}

/// Whether `b` starts like an explicit VR little endian element of group 0x0002 or 0x0008.
fn looks_explicit(b: &[u8]) -> bool {
    match b.get(4..6) {
        Some(vr) => KNOWN_VRS.contains(&&[vr[0], vr[1]]),
        None => false,
    }
}

/// Detects the file layout, parses the file meta group and inflates a deflated data set.
pub(super) fn prepare(buf: &[u8]) -> Result<Prepared, ParseError> {
    if buf.is_empty() {
        return Err(ParseError::NotDicom("the file is empty"));
    }
    let le16 = |at: usize| {
        buf.get(at..at + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
    };
    let meta_start = if buf.get(128..132) == Some(b"DICM") {
        Some(132)
    } else if buf.get(0..4) == Some(b"DICM") {
        Some(4)
    } else if le16(0) == Some(0x0002) && looks_explicit(buf) {
        Some(0)
    } else {
        None
    };
    let Some(meta_start) = meta_start else {
        // No preamble: a bare data set that starts with a group 0x0008 element.
        if buf.len() >= 8 && le16(0) == Some(0x0008) {
            let syntax = if looks_explicit(buf) {
                TransferSyntax::ExplicitVrLittleEndian
            } else {
                TransferSyntax::ImplicitVrLittleEndian
            };
            return Ok(Prepared {
                syntax,
                start: 0,
                inflated: None,
                bare: true,
            });
        }
        return Err(ParseError::NotDicom(
            "no DICM magic at byte 128 and no DICOM data set at the start",
        ));
    };
    let mut cur = Cursor {
        buf,
        pos: meta_start,
        inflated: false,
    };
    let mut ts_uid: Option<String> = None;
    while cur.peek_u16(false) == Some(0x0002) {
        let h = read_header(&mut cur, EXPLICIT_LE)?;
        if h.len == UNDEFINED {
            return Err(cur.err(
                h.start,
                format!(
                    "file meta element {} has an undefined length",
                    tag_label(h.tag)
                ),
            ));
        }
        let v = cur.value(h.tag, h.len, h.start)?;
        if h.tag == TRANSFER_SYNTAX_TAG {
            ts_uid = Some(text(v));
        }
    }
    let start = cur.pos;
    let syntax = match ts_uid.as_deref() {
        Some(uid) => TransferSyntax::from_uid(uid)
            .ok_or_else(|| ParseError::UnsupportedSyntax(uid.to_string()))?,
        // A meta group without a transfer syntax: guess from the first data set element.
        None => match buf.get(start..) {
            Some(rest) if looks_explicit(rest) => TransferSyntax::ExplicitVrLittleEndian,
            _ => TransferSyntax::ImplicitVrLittleEndian,
        },
    };
    let inflated = if syntax == TransferSyntax::DeflatedExplicitVrLittleEndian {
        let rest = buf.get(start..).unwrap_or_default();
        let mut out = Vec::new();
        flate2::read::DeflateDecoder::new(rest)
            .take(MAX_INFLATED + 1)
            .read_to_end(&mut out)
            .map_err(|e| ParseError::Inflate(e.to_string()))?;
        if out.len() as u64 > MAX_INFLATED {
            return Err(ParseError::Inflate(format!(
                "the data set inflates to more than {MAX_INFLATED} bytes"
            )));
        }
        Some(out)
    } else {
        None
    };
    Ok(Prepared {
        syntax,
        start,
        inflated,
        bare: false,
    })
}

/// A top-level element the reader keeps.
#[derive(Debug, Clone, Copy)]
pub(super) struct Element<'a> {
    /// The tag.
    pub tag: u32,
    /// The stated or dictionary VR.
    pub vr: Option<[u8; 2]>,
    /// The value bytes.
    pub value: &'a [u8],
}

/// The Pixel Data element.
#[derive(Debug, Clone, Copy)]
pub(super) struct PixelElement<'a> {
    /// Its VR (`OW` or `OB`), stated or assumed.
    pub vr: Option<[u8; 2]>,
    /// Its declared length.
    pub len: u32,
    /// Its value, when the buffer holds all of it.
    pub value: Option<&'a [u8]>,
}

/// The top-level elements of a data set, up to Pixel Data.
#[derive(Debug)]
pub(super) struct Walked<'a> {
    /// The dictionary elements found, in file order.
    pub elements: Vec<Element<'a>>,
    /// The Pixel Data element, if the data set has one.
    pub pixel: Option<PixelElement<'a>>,
}

/// Walks the top-level elements of a data set from `start`, keeping the dictionary ones and
/// skipping everything else (sequences included), and stops at Pixel Data.
///
/// `total` is the length of the whole data stream (`buf` may be only a prefix of it): the
/// Pixel Data length is checked against it.
pub(super) fn walk<'a>(
    buf: &'a [u8],
    start: usize,
    syn: Syntax,
    total: u64,
    inflated: bool,
) -> Result<Walked<'a>, ParseError> {
    let mut cur = Cursor {
        buf,
        pos: start,
        inflated,
    };
    let mut elements = Vec::new();
    while cur.remaining() > 0 {
        let h = read_header(&mut cur, syn)?;
        if h.tag == PIXEL_DATA {
            if h.len == UNDEFINED {
                return Err(cur.err(
                    h.start,
                    "the pixel data is encapsulated (compressed fragments) although the \
                     transfer syntax is uncompressed"
                        .into(),
                ));
            }
            let available = total.saturating_sub(cur.pos as u64);
            if u64::from(h.len) > available {
                return Err(ParseError::PixelTruncated {
                    declared: u64::from(h.len),
                    available,
                });
            }
            let value = usize::try_from(h.len).ok().and_then(|n| cur.take(n));
            return Ok(Walked {
                elements,
                pixel: Some(PixelElement {
                    vr: h.vr,
                    len: h.len,
                    value,
                }),
            });
        }
        if h.tag > PIXEL_DATA {
            // Trailing padding or signatures after the image: nothing more to read.
            break;
        }
        if matches!(h.tag, ITEM | ITEM_DELIM | SEQ_DELIM) {
            return Err(cur.err(
                h.start,
                format!("found {} outside any sequence", fmt_tag(h.tag)),
            ));
        }
        if h.len == UNDEFINED {
            skip_undefined(&mut cur, syn, &h, 1)?;
            continue;
        }
        let value = cur.value(h.tag, h.len, h.start)?;
        if lookup(h.tag).is_some() {
            elements.push(Element {
                tag: h.tag,
                vr: h.vr,
                value,
            });
        }
    }
    Ok(Walked {
        elements,
        pixel: None,
    })
}

/// A string value with padding (spaces, NULs) trimmed from both ends.
pub(super) fn text(v: &[u8]) -> String {
    String::from_utf8_lossy(v)
        .trim_matches(|c: char| c == ' ' || c == '\0')
        .to_string()
}

/// Decodes the header values of an image data set.
pub(super) fn decode_header(
    walked: &Walked<'_>,
    syntax: TransferSyntax,
) -> Result<DicomHeader, ParseError> {
    let big = syntax.syntax().big;
    let get = |t: u32| walked.elements.iter().find(|e| e.tag == t);
    let string = |t: u32| get(t).map(|e| text(e.value)).unwrap_or_default();
    let us = |t: u32| -> Result<Option<u16>, ParseError> {
        let Some(e) = get(t) else { return Ok(None) };
        if let Some(vr) = e.vr {
            if !matches!(&vr, b"US" | b"SS" | b"UN" | b"OW") {
                return Err(ParseError::InvalidValue {
                    tag: t,
                    message: format!("has VR {}, expected US", String::from_utf8_lossy(&vr)),
                });
            }
        }
        match e.value {
            [a, b, ..] => Ok(Some(if big {
                u16::from_be_bytes([*a, *b])
            } else {
                u16::from_le_bytes([*a, *b])
            })),
            _ => Err(ParseError::InvalidValue {
                tag: t,
                message: format!("holds {} bytes, expected 2", e.value.len()),
            }),
        }
    };
    let numbers = |t: u32| -> Result<Option<Vec<f64>>, ParseError> {
        let Some(e) = get(t) else { return Ok(None) };
        let s = text(e.value);
        if s.is_empty() {
            return Ok(None);
        }
        s.split('\\')
            .map(|part| {
                let p = part.trim_matches(|c: char| c == ' ' || c == '\0');
                match p.parse::<f64>() {
                    Ok(x) if x.is_finite() => Ok(x),
                    _ => Err(ParseError::InvalidValue {
                        tag: t,
                        message: format!("holds {s:?}, which is not a list of decimal numbers"),
                    }),
                }
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    };
    let fixed = |t: u32, n: usize| -> Result<Option<Vec<f64>>, ParseError> {
        match numbers(t)? {
            Some(v) if v.len() == n => Ok(Some(v)),
            Some(v) => Err(ParseError::InvalidValue {
                tag: t,
                message: format!("holds {} values, expected {n}", v.len()),
            }),
            None => Ok(None),
        }
    };
    let integer = |t: u32| -> Result<Option<i64>, ParseError> {
        let Some(e) = get(t) else { return Ok(None) };
        let s = text(e.value);
        if s.is_empty() {
            return Ok(None);
        }
        s.trim_start_matches('+')
            .parse::<i64>()
            .map(Some)
            .map_err(|_| ParseError::InvalidValue {
                tag: t,
                message: format!("holds {s:?}, which is not an integer"),
            })
    };
    let arr3 = |v: Vec<f64>| [v[0], v[1], v[2]];
    let rows = us(tag(0x0028, 0x0010))?.ok_or(ParseError::MissingTag(tag(0x0028, 0x0010)))?;
    let columns = us(tag(0x0028, 0x0011))?.ok_or(ParseError::MissingTag(tag(0x0028, 0x0011)))?;
    let bits_allocated =
        us(tag(0x0028, 0x0100))?.ok_or(ParseError::MissingTag(tag(0x0028, 0x0100)))?;
    let bits_stored = us(tag(0x0028, 0x0101))?.unwrap_or(bits_allocated);
    let high_bit = us(tag(0x0028, 0x0102))?.unwrap_or(bits_stored.saturating_sub(1));
    let representation = us(tag(0x0028, 0x0103))?.unwrap_or(0);
    let frames = integer(tag(0x0028, 0x0008))?.unwrap_or(1);
    let number_of_frames = u32::try_from(frames).map_err(|_| ParseError::InvalidValue {
        tag: tag(0x0028, 0x0008),
        message: format!("is {frames}"),
    })?;
    let photometric = match string(tag(0x0028, 0x0004)) {
        s if s.is_empty() => "MONOCHROME2".to_string(),
        s => s,
    };
    Ok(DicomHeader {
        transfer_syntax: syntax,
        sop_class_uid: string(tag(0x0008, 0x0016)),
        sop_instance_uid: string(tag(0x0008, 0x0018)),
        modality: string(tag(0x0008, 0x0060)),
        series_description: string(tag(0x0008, 0x103E)),
        study_uid: string(tag(0x0020, 0x000D)),
        series_uid: string(tag(0x0020, 0x000E)),
        series_number: integer(tag(0x0020, 0x0011))?,
        instance_number: integer(tag(0x0020, 0x0013))?,
        image_position: fixed(tag(0x0020, 0x0032), 3)?.map(arr3),
        image_orientation: fixed(tag(0x0020, 0x0037), 6)?
            .map(|v| [v[0], v[1], v[2], v[3], v[4], v[5]]),
        pixel_spacing: fixed(tag(0x0028, 0x0030), 2)?.map(|v| [v[0], v[1]]),
        slice_thickness: fixed(tag(0x0018, 0x0050), 1)?.map(|v| v[0]),
        spacing_between_slices: fixed(tag(0x0018, 0x0088), 1)?.map(|v| v[0]),
        rows,
        columns,
        samples_per_pixel: us(tag(0x0028, 0x0002))?.unwrap_or(1),
        photometric,
        number_of_frames,
        bits_allocated,
        bits_stored,
        high_bit,
        pixel_representation: representation,
        rescale_intercept: fixed(tag(0x0028, 0x1052), 1)?.map_or(0.0, |v| v[0]),
        rescale_slope: fixed(tag(0x0028, 0x1053), 1)?.map_or(1.0, |v| v[0]),
    })
}

/// How stored pixel words map to values.
#[derive(Debug, Clone, Copy)]
pub(super) struct PixelLayout {
    /// Bytes per sample: 1, 2 or 4.
    pub bytes: usize,
    /// Big-endian words.
    pub big: bool,
    /// 8-bit samples in a big-endian OW element: bytes swapped in pairs.
    pub swap_pairs: bool,
    /// Right shift before masking: `high bit + 1 - bits stored`.
    pub shift: u32,
    /// Bits stored.
    pub bits: u32,
    /// Two's complement samples (sign-extended from the stored bits).
    pub signed: bool,
}

/// Conversion of a masked, sign-extended 32-bit sample to an output type.
pub(super) trait FromWord: Copy + Send {
    /// Truncates the 32-bit two's complement pattern to this type.
    fn from_word(w: u32) -> Self;
}

macro_rules! impl_from_word {
    ($($t:ty => $u:ty),*) => {
        $(
            impl FromWord for $t {
                #[inline]
                fn from_word(w: u32) -> Self {
                    // Truncation to the low bits is the intent (two's complement pattern).
                    w as $u as $t
                }
            }
        )*
    };
}

impl_from_word!(u8 => u8, i8 => u8, u16 => u16, i16 => u16, u32 => u32, i32 => u32);

/// Decodes `out.len()` samples from `src` (which must hold at least `out.len() * bytes`).
pub(super) fn decode_pixels<T: FromWord>(src: &[u8], lay: &PixelLayout, out: &mut [T]) {
    let full = lay.shift == 0 && lay.bits as usize == lay.bytes * 8;
    let mask = if lay.bits >= 32 {
        u32::MAX
    } else {
        (1u32 << lay.bits) - 1
    };
    let ext = 32 - lay.bits.clamp(1, 32);
    let fix = |raw: u32| -> u32 {
        if full {
            return raw;
        }
        let v = (raw >> lay.shift) & mask;
        if lay.signed {
            (((v << ext) as i32) >> ext) as u32
        } else {
            v
        }
    };
    match lay.bytes {
        1 => {
            for (i, o) in out.iter_mut().enumerate() {
                let at = if lay.swap_pairs { i ^ 1 } else { i };
                let b = src.get(at).copied().unwrap_or(0);
                *o = T::from_word(fix(u32::from(b)));
            }
        }
        2 => {
            for (o, c) in out.iter_mut().zip(src.chunks_exact(2)) {
                let w = if lay.big {
                    u16::from_be_bytes([c[0], c[1]])
                } else {
                    u16::from_le_bytes([c[0], c[1]])
                };
                *o = T::from_word(fix(u32::from(w)));
            }
        }
        _ => {
            for (o, c) in out.iter_mut().zip(src.chunks_exact(4)) {
                let a = [c[0], c[1], c[2], c[3]];
                let w = if lay.big {
                    u32::from_be_bytes(a)
                } else {
                    u32::from_le_bytes(a)
                };
                *o = T::from_word(fix(w));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Explicit VR LE element bytes.
    fn ex(g: u16, e: u16, vr: &[u8; 2], value: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(g.to_le_bytes());
        out.extend(e.to_le_bytes());
        out.extend(vr);
        if has_long_length(*vr) {
            out.extend([0, 0]);
            out.extend((value.len() as u32).to_le_bytes());
        } else {
            out.extend((value.len() as u16).to_le_bytes());
        }
        out.extend(value);
        out
    }

    /// An item or delimiter header (always 8 bytes, little endian).
    fn marker(t: u32, len: u32) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(((t >> 16) as u16).to_le_bytes());
        out.extend(((t & 0xFFFF) as u16).to_le_bytes());
        out.extend(len.to_le_bytes());
        out
    }

    /// Explicit header of an undefined-length element.
    fn undefined(g: u16, e: u16, vr: &[u8; 2]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(g.to_le_bytes());
        out.extend(e.to_le_bytes());
        out.extend(vr);
        out.extend([0, 0]);
        out.extend(UNDEFINED.to_le_bytes());
        out
    }

    #[test]
    fn dictionary_is_sorted_and_labels() {
        assert!(DICTIONARY.windows(2).all(|w| w[0].tag < w[1].tag));
        assert_eq!(tag_label(tag(0x0028, 0x0010)), "Rows (0028,0010)");
        assert_eq!(tag_label(tag(0x0009, 0x1001)), "(0009,1001)");
        assert_eq!(lookup(PIXEL_DATA).map(|i| i.vr), Some(*b"OW"));
    }

    #[test]
    fn nested_undefined_sequences_are_skipped() {
        let mut ds = ex(0x0008, 0x0060, b"CS", b"CT");
        // SQ (undefined) > item (undefined) > SQ (undefined) > item (defined) ; UN (undefined)
        ds.extend(undefined(0x0008, 0x1115, b"SQ"));
        ds.extend(marker(ITEM, UNDEFINED));
        ds.extend(ex(0x0008, 0x1150, b"UI", b"1.2\0"));
        ds.extend(undefined(0x0008, 0x1140, b"SQ"));
        let inner = ex(0x0008, 0x1155, b"UI", b"1.2.3\0");
        ds.extend(marker(ITEM, inner.len() as u32));
        ds.extend(&inner);
        ds.extend(marker(SEQ_DELIM, 0));
        ds.extend(marker(ITEM_DELIM, 0));
        ds.extend(marker(SEQ_DELIM, 0));
        // A private UN of undefined length: its contents are implicit VR LE.
        ds.extend(undefined(0x0009, 0x1010, b"UN"));
        ds.extend(marker(ITEM, UNDEFINED));
        ds.extend(0x0009u16.to_le_bytes());
        ds.extend(0x1011u16.to_le_bytes());
        ds.extend(4u32.to_le_bytes());
        ds.extend(b"abcd");
        ds.extend(marker(ITEM_DELIM, 0));
        ds.extend(marker(SEQ_DELIM, 0));
        ds.extend(ex(0x0028, 0x0010, b"US", &7u16.to_le_bytes()));
        let w = walk(&ds, 0, EXPLICIT_LE, ds.len() as u64, false).unwrap();
        let tags: Vec<u32> = w.elements.iter().map(|e| e.tag).collect();
        assert_eq!(tags, vec![tag(0x0008, 0x0060), tag(0x0028, 0x0010)]);
        assert!(w.pixel.is_none());

        // A missing sequence delimiter: an error, not a panic or a loop.
        let cut = &ds[..ds.len() - 30];
        assert!(walk(cut, 0, EXPLICIT_LE, cut.len() as u64, false).is_err());
    }

    #[test]
    fn deep_nesting_is_refused() {
        let mut ds = Vec::new();
        for _ in 0..200 {
            ds.extend(undefined(0x0008, 0x1115, b"SQ"));
            ds.extend(marker(ITEM, UNDEFINED));
        }
        let e = walk(&ds, 0, EXPLICIT_LE, ds.len() as u64, false).unwrap_err();
        assert!(format!("{e:?}").contains("nested"), "{e:?}");
    }

    #[test]
    fn bad_lengths_and_vrs() {
        let mut ds = ex(0x0008, 0x0060, b"CS", b"CT");
        ds.extend(0x0008u16.to_le_bytes());
        ds.extend(0x103Eu16.to_le_bytes());
        ds.extend(b"LO");
        ds.extend(0xFFF0u16.to_le_bytes());
        ds.extend(b"short");
        match walk(&ds, 0, EXPLICIT_LE, ds.len() as u64, false) {
            Err(ParseError::Malformed {
                offset, message, ..
            }) => {
                assert_eq!(offset, 10);
                assert!(message.contains("Series Description"), "{message}");
                assert!(message.contains("65520"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        let bad_vr = [0x08, 0x00, 0x60, 0x00, b'x', b'y', 0, 0];
        assert!(walk(&bad_vr, 0, EXPLICIT_LE, 8, false).is_err());
        // Any fuzz-like input: no panic.
        for n in 0..ds.len() {
            let _ = walk(&ds[..n], 0, EXPLICIT_LE, n as u64, false);
            let _ = walk(&ds[..n], 0, IMPLICIT_LE, n as u64, false);
            let _ = walk(&ds[..n], 0, EXPLICIT_BE, n as u64, false);
            let _ = prepare(&ds[..n]);
        }
    }

    #[test]
    fn pixel_masking_and_sign_extension() {
        let lay = PixelLayout {
            bytes: 2,
            big: false,
            swap_pairs: false,
            shift: 0,
            bits: 12,
            signed: true,
        };
        let words: [u16; 4] = [0x0FFF, 0xF800, 0xA7FF, 0x0001];
        let src: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut out = [0i16; 4];
        decode_pixels(&src, &lay, &mut out);
        assert_eq!(out, [-1, -2048, 2047, 1]);
        let mut out = [0u16; 4];
        decode_pixels(
            &src,
            &PixelLayout {
                signed: false,
                ..lay
            },
            &mut out,
        );
        assert_eq!(out, [0x0FFF, 0x0800, 0x07FF, 1]);
        // High bit 15 with 12 bits stored: the value sits in the top bits.
        let mut out = [0u16; 4];
        decode_pixels(
            &src,
            &PixelLayout {
                signed: false,
                shift: 4,
                ..lay
            },
            &mut out,
        );
        assert_eq!(out, [0x00FF, 0x0F80, 0x0A7F, 0]);
        // 8-bit samples in a big-endian OW element.
        let mut out = [0u8; 3];
        let lay8 = PixelLayout {
            bytes: 1,
            big: true,
            swap_pairs: true,
            shift: 0,
            bits: 8,
            signed: false,
        };
        decode_pixels(&[2, 1, 4, 3], &lay8, &mut out);
        assert_eq!(out, [1, 2, 3]);
    }

    #[test]
    fn transfer_syntax_names() {
        assert_eq!(
            transfer_syntax_name("1.2.840.10008.1.2.4.70"),
            Some("JPEG Lossless, Non-Hierarchical, First-Order Prediction")
        );
        assert_eq!(transfer_syntax_name("1.2.3"), None);
    }
}
