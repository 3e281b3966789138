//! DICOM vocabulary shared by the reader and the writer: tags and their names, the byte order
//! and VR encoding of the native transfer syntaxes (the writer's), transfer syntax names, and
//! the unpacking of stored pixel samples (masking to Bits Stored, sign extension). Files are
//! parsed by dicom-rs (`object.rs`).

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

/// A tag blobby uses, with its name (for messages). The VRs in the table document the
/// elements; dicom-rs reads them.
pub(super) struct TagInfo {
    /// The tag.
    pub tag: u32,
    /// Its keyword-like name.
    pub name: &'static str,
}

macro_rules! dict {
    ($(($g:literal, $e:literal, $vr:literal, $name:literal)),* $(,)?) => {
        &[$(TagInfo { tag: tag($g, $e), name: $name }),*]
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
    let fix = sample_fix(lay);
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

/// [`decode_pixels`] for 16-bit samples already read as words.
pub(super) fn decode_words<T: FromWord>(src: &[u16], lay: &PixelLayout, out: &mut [T]) {
    let fix = sample_fix(lay);
    for (o, &w) in out.iter_mut().zip(src) {
        *o = T::from_word(fix(u32::from(w)));
    }
}

/// Masks a stored word to Bits Stored at High Bit and sign-extends it.
fn sample_fix(lay: &PixelLayout) -> impl Fn(u32) -> u32 + '_ {
    let full = lay.shift == 0 && lay.bits as usize == lay.bytes * 8;
    let mask = if lay.bits >= 32 {
        u32::MAX
    } else {
        (1u32 << lay.bits) - 1
    };
    let ext = 32 - lay.bits.clamp(1, 32);
    move |raw: u32| -> u32 {
        if full {
            return raw;
        }
        let v = (raw >> lay.shift) & mask;
        if lay.signed {
            (((v << ext) as i32) >> ext) as u32
        } else {
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dictionary_is_sorted_and_labels() {
        assert!(DICTIONARY.windows(2).all(|w| w[0].tag < w[1].tag));
        assert_eq!(tag_label(tag(0x0028, 0x0010)), "Rows (0028,0010)");
        assert_eq!(tag_label(tag(0x0009, 0x1001)), "(0009,1001)");
        assert_eq!(
            lookup(tag(0x7FE0, 0x0010)).map(|i| i.name),
            Some("Pixel Data")
        );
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
