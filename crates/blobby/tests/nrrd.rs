//! NRRD reader/writer: round trips, hand-written files in every form the reader supports,
//! and the error cases (each message must name the file).

use std::path::Path;
use std::time::{Duration, Instant};

use blobby::io::nrrd::{
    MAX_HEADER_BYTES, NrrdError, read_header, read_nrrd, write_nrrd, write_nrrd_detached,
};
use blobby::volume::{ScalarType, Volume, VolumeData};

mod common;
use common::TempDir;

const DIMS: [usize; 3] = [3, 4, 5];
const N: usize = 60;

/// Distinctive values for every scalar type, including the type's extremes.
fn sample_data(t: ScalarType) -> VolumeData {
    macro_rules! ints {
        ($t:ty) => {{
            let mut v: Vec<$t> = (0..N).map(|i| (i as $t).wrapping_mul(37)).collect();
            v[1] = <$t>::MIN;
            v[2] = <$t>::MAX;
            v.into()
        }};
    }
    match t {
        ScalarType::U8 => ints!(u8),
        ScalarType::I8 => ints!(i8),
        ScalarType::U16 => ints!(u16),
        ScalarType::I16 => ints!(i16),
        ScalarType::U32 => ints!(u32),
        ScalarType::I32 => ints!(i32),
        ScalarType::U64 => ints!(u64),
        ScalarType::I64 => ints!(i64),
        ScalarType::F32 => {
            let mut v: Vec<f32> = (0..N).map(|i| i as f32 * -0.3 + 1e-3).collect();
            v[1] = f32::MIN_POSITIVE;
            v[2] = f32::MAX;
            v[3] = f32::INFINITY;
            v.into()
        }
        ScalarType::F64 => {
            let mut v: Vec<f64> = (0..N).map(|i| i as f64 / 7.0 - 3.0).collect();
            v[1] = f64::MIN_POSITIVE;
            v[2] = f64::MIN;
            v[3] = f64::NEG_INFINITY;
            v.into()
        }
    }
}

/// The values' bytes in either byte order.
fn data_bytes(data: &VolumeData, big: bool) -> Vec<u8> {
    macro_rules! bytes {
        ($v:expr) => {
            $v.iter()
                .flat_map(|x| {
                    if big {
                        x.to_be_bytes().to_vec()
                    } else {
                        x.to_le_bytes().to_vec()
                    }
                })
                .collect()
        };
    }
    match data {
        VolumeData::U8(v) => bytes!(v),
        VolumeData::I8(v) => bytes!(v),
        VolumeData::U16(v) => bytes!(v),
        VolumeData::I16(v) => bytes!(v),
        VolumeData::U32(v) => bytes!(v),
        VolumeData::I32(v) => bytes!(v),
        VolumeData::U64(v) => bytes!(v),
        VolumeData::I64(v) => bytes!(v),
        VolumeData::F32(v) => bytes!(v),
        VolumeData::F64(v) => bytes!(v),
    }
}

/// The values as ascii text, `per_line` to a line.
fn data_ascii(data: &VolumeData, per_line: usize) -> String {
    macro_rules! text {
        ($v:expr) => {
            $v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .chunks(per_line)
                .map(|c| c.join(" "))
                .collect::<Vec<_>>()
                .join("\n")
        };
    }
    match data {
        VolumeData::U8(v) => text!(v),
        VolumeData::I8(v) => text!(v),
        VolumeData::U16(v) => text!(v),
        VolumeData::I16(v) => text!(v),
        VolumeData::U32(v) => text!(v),
        VolumeData::I32(v) => text!(v),
        VolumeData::U64(v) => text!(v),
        VolumeData::I64(v) => text!(v),
        VolumeData::F32(v) => text!(v),
        VolumeData::F64(v) => text!(v),
    }
}

/// A NRRD type spelling that is not the one the writer uses.
fn alt_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "unsigned char",
        ScalarType::I8 => "signed char",
        ScalarType::U16 => "unsigned short int",
        ScalarType::I16 => "short",
        ScalarType::U32 => "unsigned int",
        ScalarType::I32 => "int",
        ScalarType::U64 => "unsigned long long",
        ScalarType::I64 => "long long int",
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
    }
}

fn sample_volume(t: ScalarType) -> Volume {
    Volume::new(DIMS, sample_data(t))
        .unwrap()
        .with_axes([[0.5, 0.0, 0.1], [0.0, -1.25, 0.0], [0.2, 0.0, 3.0]])
        .with_origin([-12.5, 1.0 / 3.0, 1e-7])
}

fn header(type_name: &str, extra: &str) -> String {
    format!(
        "NRRD0004\n# hand written\ntype: {type_name}\ndimension: 3\nsizes: {} {} {}\n{extra}",
        DIMS[0], DIMS[1], DIMS[2]
    )
}

fn err_string(r: Result<Volume, NrrdError>) -> String {
    match r {
        Ok(v) => panic!("expected an error, read {v:?}"),
        Err(e) => e.to_string(),
    }
}

/// The error message, checked to name the file.
fn err_naming(r: Result<Volume, NrrdError>, path: &Path) -> String {
    let msg = err_string(r);
    let name = path.file_name().unwrap().to_str().unwrap();
    assert!(msg.contains(name), "message does not name {name}: {msg}");
    msg
}

#[test]
fn round_trip_every_type_attached() {
    let dir = TempDir::new("rt-attached");
    for t in ScalarType::ALL {
        let vol = sample_volume(t);
        let path = dir.path(&format!("{}.nrrd", t.name()));
        write_nrrd(&path, &vol).unwrap();
        let back = read_nrrd(&path).unwrap();
        assert_eq!(back.scalar_type(), t);
        assert_eq!(back, vol, "{t}");
        let h = read_header(&path).unwrap();
        assert_eq!(h.space.as_deref(), Some("3D-right-handed"));
        assert_eq!(h.data_file, None);
    }
}

#[test]
fn round_trip_every_type_detached() {
    let dir = TempDir::new("rt-detached");
    for t in ScalarType::ALL {
        let vol = sample_volume(t);
        // Same directory: the header names the bare file.
        let nhdr = dir.path(&format!("{}.nhdr", t.name()));
        let raw = dir.path(&format!("{}.raw", t.name()));
        write_nrrd_detached(&nhdr, &raw, &vol).unwrap();
        assert_eq!(
            read_header(&nhdr).unwrap().data_file.as_deref(),
            Some(format!("{}.raw", t.name()).as_str())
        );
        assert_eq!(read_nrrd(&nhdr).unwrap(), vol, "{t}");
        // Another directory: the header names an absolute path, which is read only with
        // --allow-outside-data (`limits::set_allow_outside_data`).
        let other = dir.path("elsewhere");
        std::fs::create_dir_all(&other).unwrap();
        let nhdr2 = dir.path(&format!("sub/{}.nhdr", t.name()));
        std::fs::create_dir_all(nhdr2.parent().unwrap()).unwrap();
        let raw2 = other.join(format!("{}.raw", t.name()));
        write_nrrd_detached(&nhdr2, &raw2, &vol).unwrap();
        let e = read_nrrd(&nhdr2).unwrap_err().to_string();
        assert!(e.contains("outside the header's folder"), "{e}");
        blobby::limits::set_allow_outside_data(true);
        let back = read_nrrd(&nhdr2);
        blobby::limits::set_allow_outside_data(false);
        assert_eq!(back.unwrap(), vol, "{t}");
    }
}

#[test]
fn hand_written_both_endians_every_type() {
    let dir = TempDir::new("endians");
    for t in ScalarType::ALL {
        let data = sample_data(t);
        for big in [false, true] {
            let endian = if big { "big" } else { "little" };
            let mut bytes = header(
                alt_type_name(t),
                &format!("endian: {endian}\nencoding: raw\n\n"),
            )
            .into_bytes();
            bytes.extend(data_bytes(&data, big));
            let path = dir.write(&format!("{}-{endian}.nrrd", t.name()), &bytes);
            let vol = read_nrrd(&path).unwrap();
            assert_eq!(vol.data, data, "{t} {endian}");
            assert_eq!(vol.dims, DIMS);
            assert_eq!(vol.origin, [0.0; 3]);
            assert_eq!(vol.spacing(), [1.0; 3]);
        }
    }
}

#[test]
fn detached_header_forms() {
    let dir = TempDir::new("detached");
    let data = sample_data(ScalarType::I16);
    let bytes = data_bytes(&data, true);
    dir.write("sub/scan.raw", &bytes);
    // `data file` relative to the header's directory, and the `datafile` spelling; the
    // detached header needs no blank line.
    for field in ["data file: sub/scan.raw", "datafile: sub/scan.raw"] {
        let text = header("int16", &format!("endian: big\nencoding: raw\n{field}"));
        let nhdr = dir.write("scan.nhdr", text.as_bytes());
        assert_eq!(read_nrrd(&nhdr).unwrap().data, data, "{field}");
    }
    // Absolute data file path.
    let abs = dir.path("sub/scan.raw");
    let text = header(
        "int16",
        &format!("endian: big\nencoding: raw\ndata file: {}\n", abs.display()),
    );
    let nhdr = dir.write("abs.nhdr", text.as_bytes());
    assert_eq!(read_nrrd(&nhdr).unwrap().data, data);
    // An attached-style header (blank line, junk after it) with a data file reads the file.
    let mut text = header(
        "int16",
        "endian: big\nencoding: raw\ndata file: sub/scan.raw\n\n",
    )
    .into_bytes();
    text.extend_from_slice(b"ignored trailing junk");
    let nhdr = dir.write("blank.nhdr", &text);
    assert_eq!(read_nrrd(&nhdr).unwrap().data, data);
}

#[test]
fn byte_skip_and_line_skip() {
    let dir = TempDir::new("skips");
    let data = sample_data(ScalarType::U16);
    let raw = data_bytes(&data, false);

    // Attached, byte skip.
    let mut bytes =
        header("ushort", "endian: little\nencoding: raw\nbyte skip: 13\n\n").into_bytes();
    bytes.extend_from_slice(&[0xAB; 13]);
    bytes.extend_from_slice(&raw);
    let p = dir.write("byteskip.nrrd", &bytes);
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // Detached, line skip then byte skip (applied in that order).
    let mut file = b"first line\n\xff\xfe binary second line\n".to_vec();
    file.extend_from_slice(&[0u8; 5]);
    file.extend_from_slice(&raw);
    file.extend_from_slice(b"trailing bytes are ignored");
    dir.write("lines.raw", &file);
    let text = header(
        "ushort",
        "endian: little\nencoding: raw\nline skip: 2\nbyte skip: 5\ndata file: lines.raw\n",
    );
    let p = dir.write("lines.nhdr", text.as_bytes());
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // Attached, line skip.
    let mut bytes = header("ushort", "endian: little\nencoding: raw\nlineskip: 1\n\n").into_bytes();
    bytes.extend_from_slice(b"a comment line in the data\n");
    bytes.extend_from_slice(&raw);
    let p = dir.write("lineskip.nrrd", &bytes);
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // byte skip -1: the data is at the end, whatever precedes it.
    let mut file = vec![0x55u8; 1001];
    file.extend_from_slice(&raw);
    dir.write("end.raw", &file);
    let text = header(
        "ushort",
        "endian: little\nencoding: raw\nbyte skip: -1\ndata file: end.raw\n",
    );
    let p = dir.write("end.nhdr", text.as_bytes());
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // Attached with byte skip -1 and junk between header and data.
    let mut bytes =
        header("ushort", "endian: little\nencoding: raw\nbyte skip: -1\n\n").into_bytes();
    bytes.extend_from_slice(b"junk junk junk");
    bytes.extend_from_slice(&raw);
    let p = dir.write("end.nrrd", &bytes);
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // byte skip -1 on a too-short file.
    dir.write("short.raw", &raw[..raw.len() - 1]);
    let text = header(
        "ushort",
        "endian: little\nencoding: raw\nbyte skip: -1\ndata file: short.raw\n",
    );
    let p = dir.write("short.nhdr", text.as_bytes());
    let msg = err_naming(read_nrrd(&p), Path::new("short.raw"));
    assert!(msg.contains("truncated"), "{msg}");

    // line skip past the end of the file.
    dir.write("oneline.raw", b"only one line\n");
    let text = header(
        "uchar",
        "encoding: raw\nline skip: 3\ndata file: oneline.raw\n",
    );
    let p = dir.write("oneline.nhdr", text.as_bytes());
    let msg = err_naming(read_nrrd(&p), Path::new("oneline.raw"));
    assert!(msg.contains("line skip 3"), "{msg}");
}

#[test]
fn spacings_directions_and_origin() {
    let dir = TempDir::new("geometry");
    let data = sample_data(ScalarType::U8);
    let raw = data_bytes(&data, false);
    let read = |name: &str, extra: &str| {
        let mut bytes = header("uint8", &format!("encoding: raw\n{extra}\n")).into_bytes();
        bytes.extend_from_slice(&raw);
        read_nrrd(&dir.write(name, &bytes)).unwrap()
    };

    let v = read("spacings.nrrd", "spacings: 0.5 0.75 2.5\n");
    assert_eq!(v.axes, [[0.5, 0.0, 0.0], [0.0, 0.75, 0.0], [0.0, 0.0, 2.5]]);
    assert_eq!(v.origin, [0.0; 3]);

    let v = read("neg.nrrd", "spacings: 1 2 -1\n");
    assert_eq!(v.spacing(), [1.0, 2.0, 1.0]);
    assert!(v.determinant() < 0.0);
    // An unknown (NaN) spacing is refused rather than read as 1; so are spacings beside
    // space directions, which the NRRD format forbids.
    let mut nan = header("uint8", "encoding: raw\nspacings: NaN 2 -1\n\n").into_bytes();
    nan.extend_from_slice(&raw);
    assert!(read_nrrd(&dir.write("nan.nrrd", &nan)).is_err());
    let mut both = header(
        "uint8",
        "encoding: raw\nspacings: 9 9 9\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n\n",
    )
    .into_bytes();
    both.extend_from_slice(&raw);
    assert!(read_nrrd(&dir.write("both.nrrd", &both)).is_err());

    // The frame is kept exactly as written (LPS stays LPS, mirrored axes stay mirrored).
    let v = read(
        "lps.nrrd",
        "space: left-posterior-superior\n\
         space directions: (-0.5,0,0) (0,-0.5,0) (0,0,1.5)\nspace origin: (100.5,-20,3)\n",
    );
    assert_eq!(
        v.axes,
        [[-0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 1.5]]
    );
    assert_eq!(v.origin, [100.5, -20.0, 3.0]);
    assert_eq!(v.index_to_world([2.0, 2.0, 2.0]), [99.5, -21.0, 6.0]);
    assert_eq!(v.determinant(), 0.375);

    let v = read(
        "ras.nrrd",
        "space dimension: 3\nspace directions: (0,1,0) (1,0,0) (0,0,1)\n",
    );
    assert_eq!(v.determinant(), -1.0);

    // Fields stored or ignored.
    let mut bytes = header(
        "uint8",
        "encoding: raw\nspace: right-anterior-superior\nkinds: domain domain domain\n\
         centers: cell cell cell\nunits: \"mm\" \"mm\" \"mm\"\nlabels: \"x\" \"y\" \"z\"\n\
         content: test\nthicknesses: 1 1 1\nfoo:=bar\n\n",
    )
    .into_bytes();
    bytes.extend_from_slice(&raw);
    let p = dir.write("fields.nrrd", &bytes);
    let h = read_header(&p).unwrap();
    assert_eq!(h.space.as_deref(), Some("right-anterior-superior"));
    assert_eq!(h.content.as_deref(), Some("test"));
    assert_eq!(h.labels, Some(vec!["x".into(), "y".into(), "z".into()]));
    assert_eq!(h.key_values, vec![("foo".to_string(), "bar".to_string())]);
    assert_eq!(read_nrrd(&p).unwrap().data, data);
}

#[test]
fn ascii_encoding() {
    let dir = TempDir::new("ascii");
    for t in ScalarType::ALL {
        let data = sample_data(t);
        for (i, enc) in ["ascii", "text", "txt"].iter().enumerate() {
            let text = format!(
                "{}\n{}\n",
                header(alt_type_name(t), &format!("encoding: {enc}\n")),
                data_ascii(&data, 7 + i)
            );
            let p = dir.write(&format!("{}-{enc}.nrrd", t.name()), text.as_bytes());
            assert_eq!(read_nrrd(&p).unwrap().data, data, "{t} {enc}");
        }
    }
    // Detached, commas, CRLF, a line skip and extra values after the needed ones.
    let data = sample_data(ScalarType::F32);
    let body = data_ascii(&data, 4)
        .replace(' ', ", ")
        .replace('\n', "\r\n");
    dir.write(
        "vals.txt",
        format!("a title line\r\n{body}\r\n1 2 3\r\n").as_bytes(),
    );
    let p = dir.write(
        "vals.nhdr",
        header(
            "float",
            "encoding: txt\nline skip: 1\ndata file: vals.txt\n",
        )
        .as_bytes(),
    );
    assert_eq!(read_nrrd(&p).unwrap().data, data);

    // Too few values.
    let text = format!("{}\n1 2 3\n", header("int", "encoding: ascii\n"));
    let p = dir.write("few.nrrd", text.as_bytes());
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(
        msg.contains("truncated") && msg.contains("needs 60 values") && msg.contains("found 3"),
        "{msg}"
    );
    // A bad value, and a value out of the type's range.
    for (name, bad) in [("bad.nrrd", "1 2 x3"), ("range.nrrd", "1 2 300")] {
        let text = format!("{}\n{bad}\n", header("uchar", "encoding: ascii\n"));
        let p = dir.write(name, text.as_bytes());
        let msg = err_naming(read_nrrd(&p), &p);
        assert!(msg.contains("ascii value 3"), "{msg}");
    }
}

#[test]
fn truncated_raw_data() {
    let dir = TempDir::new("truncated");
    let mut bytes = header("int16", "endian: little\nencoding: raw\n\n").into_bytes();
    bytes.extend_from_slice(&[0u8; 100]);
    let p = dir.write("short.nrrd", &bytes);
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(
        msg.contains("NRRD data in")
            && msg.contains("is truncated: needs 120 bytes for 3x4x5 int16, found 100"),
        "{msg}"
    );
    // Byte skip past the end.
    let mut bytes = header(
        "int16",
        "endian: little\nencoding: raw\nbyte skip: 1000\n\n",
    )
    .into_bytes();
    bytes.extend_from_slice(&[0u8; 120]);
    let p = dir.write("skip.nrrd", &bytes);
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("truncated"), "{msg}");
    // Attached header with no blank line: no data at all.
    let p = dir.write(
        "noblank.nrrd",
        header("int16", "endian: little\nencoding: raw").as_bytes(),
    );
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("no data"), "{msg}");
}

#[test]
fn absurd_sizes_fail_fast() {
    let dir = TempDir::new("absurd");
    let start = Instant::now();
    for (name, sizes) in [
        ("huge.nrrd", "100000 100000 100000"),
        ("big.nrrd", "10000 10000 10000"),
        (
            "overflow.nrrd",
            "18446744073709551615 18446744073709551615 2",
        ),
        ("zero.nrrd", "512 0 300"),
    ] {
        let mut bytes = format!(
            "NRRD0004\ntype: int16\ndimension: 3\nsizes: {sizes}\nendian: little\nencoding: raw\n\n"
        )
        .into_bytes();
        bytes.extend_from_slice(&[0u8; 64]);
        let p = dir.write(name, &bytes);
        let msg = err_naming(read_nrrd(&p), &p);
        assert!(
            msg.contains("line 4") || msg.contains("truncated"),
            "{name}: {msg}"
        );
    }
    assert!(start.elapsed() < Duration::from_secs(2));
}

#[test]
fn header_errors_name_the_file() {
    let dir = TempDir::new("errors");
    let cases: &[(&str, &[u8], &str)] = &[
        ("empty.nrrd", b"", "empty"),
        ("magic.nrrd", b"P6\n3 4\n255\n", "not a NRRD file"),
        ("version.nrrd", b"NRRD0009\ntype: uchar\n\n", "not a NRRD file"),
        (
            "nosizes.nrrd",
            b"NRRD0004\ntype: uchar\ndimension: 3\nencoding: raw\n\n",
            "no 'sizes' field",
        ),
        (
            "dim2.nrrd",
            b"NRRD0004\ntype: uchar\ndimension: 2\nsizes: 2 2\nencoding: raw\n\n1234",
            "dimension 2",
        ),
        (
            "dim4.nrrd",
            b"NRRD0004\ntype: uchar\ndimension: 4\nsizes: 1 2 2 2\nencoding: raw\n\n12345678",
            "dimension 4",
        ),
        (
            "type.nrrd",
            b"NRRD0004\ntype: quaternion\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n1",
            "unknown type 'quaternion'",
        ),
        (
            "gzip.nrrd",
            b"NRRD0004\ntype: short\ndimension: 3\nsizes: 1 1 1\nendian: little\nencoding: gzip\n\n\x1f\x8b",
            "truncated",
        ),
        (
            "bzip2.nrrd",
            b"NRRD0004\ntype: short\ndimension: 3\nsizes: 1 1 1\nendian: little\nencoding: bz2\n\nBZh",
            "bzip2",
        ),
        (
            "utf8.nrrd",
            b"NRRD0004\ntype: uchar\n# caf\xe9\ndimension: 3\n\n",
            "line 3: not valid UTF-8",
        ),
        (
            "malformed.nrrd",
            b"NRRD0004\ntype: uchar\ndimension 3\n\n",
            "line 3: malformed line",
        ),
        (
            "noendian.nrrd",
            b"NRRD0004\ntype: float\ndimension: 3\nsizes: 1 1 1\nencoding: raw\n\n1234",
            "no 'endian' field",
        ),
        (
            "none.nrrd",
            b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1 1 1\nencoding: raw\nspace dimension: 3\nspace directions: (1,0,0) none (0,0,1)\n\n1",
            "'none'",
        ),
        (
            "list.nhdr",
            b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1 1 2\nencoding: raw\ndata file: LIST\na.raw\nb.raw\n",
            "multi-file data",
        ),
    ];
    for &(name, bytes, expected) in cases {
        let p = dir.write(name, bytes);
        let msg = err_naming(read_nrrd(&p), &p);
        assert!(
            msg.contains(expected),
            "{name}: expected '{expected}' in: {msg}"
        );
    }
}

#[test]
fn header_size_is_limited() {
    let dir = TempDir::new("long");
    // No newline at all: stops reading after the limit.
    let mut bytes = b"NRRD0004".to_vec();
    bytes.resize(MAX_HEADER_BYTES + 100, b'a');
    let p = dir.write("long.nrrd", &bytes);
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("longer than"), "{msg}");
    // Many comment lines without a blank line.
    let mut text = String::from("NRRD0004\n");
    while text.len() <= MAX_HEADER_BYTES {
        text.push_str("# a comment line that is repeated many times\n");
    }
    let p = dir.write("comments.nrrd", text.as_bytes());
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("longer than"), "{msg}");
    // Binary junk with no magic is rejected at once.
    let p = dir.write("junk.bin", &[0u8; 4096]);
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("not a NRRD file"), "{msg}");
}

#[test]
fn missing_files_name_the_file() {
    let dir = TempDir::new("missing");
    let p = dir.path("does-not-exist.nrrd");
    err_naming(read_nrrd(&p), &p);
    let text = header("uchar", "encoding: raw\ndata file: nowhere.raw\n");
    let p = dir.write("detached.nhdr", text.as_bytes());
    let msg = err_naming(read_nrrd(&p), &p);
    assert!(msg.contains("nowhere.raw"), "{msg}");
    assert!(matches!(read_nrrd(&p), Err(NrrdError::DataFile { .. })));
}

#[test]
fn writer_rejects_bad_volumes() {
    let dir = TempDir::new("write");
    let mut vol = sample_volume(ScalarType::U8);
    vol.dims = [4, 4, 4];
    let p = dir.path("bad.nrrd");
    let e = write_nrrd(&p, &vol).unwrap_err().to_string();
    assert!(e.contains("bad.nrrd"), "{e}");
    let vol = sample_volume(ScalarType::U8).with_spacing([1.0, 0.0, 1.0]);
    let e = write_nrrd(&p, &vol).unwrap_err().to_string();
    assert!(e.contains("degenerate"), "{e}");
    let vol = sample_volume(ScalarType::U8).with_origin([f64::NAN, 0.0, 0.0]);
    assert!(write_nrrd(&p, &vol).is_err());
    let e = write_nrrd(
        &dir.path("no/such/dir/x.nrrd"),
        &sample_volume(ScalarType::U8),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("x.nrrd"), "{e}");
}
