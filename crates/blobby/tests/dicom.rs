//! DICOM series reader/writer: round trips of a Hounsfield phantom in every native transfer
//! syntax (oblique frame, non-unit spacing, shuffled file names), hand-built files (big
//! endian, no preamble, nested sequences) and the error cases, each of which must name the
//! file or directory and the problem.

use std::path::{Path, PathBuf};

use blobby::io::dicom::{
    DicomError, DicomOptions, SlicePixels, SliceSpec, TransferSyntax, list_series,
    read_dicom_header, read_dicom_series, read_dicom_slice, write_dicom_series, write_dicom_slice,
};
use blobby::volume::{ScalarType, Volume, VolumeData};

mod common;
use common::TempDir;

/// Rotation by `angle` about a unit `axis` (Rodrigues), as columns `R e0, R e1, R e2`.
fn rotation(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let [x, y, z] = axis.map(|a| a / n);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let m = [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ];
    // Column a of m is the image of e_a.
    std::array::from_fn(|a| [m[0][a], m[1][a], m[2][a]])
}

/// Hounsfield units of a two-ellipsoid phantom with a small texture.
fn phantom_hu(dims: [usize; 3]) -> Vec<i32> {
    let [nx, ny, nz] = dims;
    let mut out = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = [i as f64, j as f64, k as f64];
                let inside = |c: [f64; 3], r: [f64; 3]| {
                    (0..3).map(|a| ((p[a] - c[a]) / r[a]).powi(2)).sum::<f64>() <= 1.0
                };
                let base = if inside([8.0, 6.0, 3.0], [2.5, 2.5, 1.5]) {
                    900
                } else if inside([11.0, 9.0, 4.0], [9.0, 7.0, 3.5]) {
                    40
                } else {
                    -1000
                };
                out.push(base + ((i * 7 + j * 13 + k * 3) % 11) as i32);
            }
        }
    }
    out
}

const DIMS: [usize; 3] = [23, 19, 9];

/// The phantom in an oblique frame with non-unit spacing, stored as `HU + 1024` with
/// rescale intercept -1024.
fn phantom(signed: bool) -> Volume {
    let stored: Vec<i32> = phantom_hu(DIMS).iter().map(|hu| hu + 1024).collect();
    let data: VolumeData = if signed {
        stored.iter().map(|&v| v as i16).collect::<Vec<_>>().into()
    } else {
        stored.iter().map(|&v| v as u16).collect::<Vec<_>>().into()
    };
    let r = rotation([1.0, 2.0, 3.0], 0.4);
    let spacing = [0.7, 0.9, 2.5];
    let axes = std::array::from_fn(|a| r[a].map(|x| x * spacing[a]));
    Volume::new(DIMS, data)
        .unwrap()
        .with_axes(axes)
        .with_origin([-120.5, 33.25, 871.0])
        .with_rescale(1.0, -1024.0)
}

/// Same dims, type, rescale, values and corner world positions (1e-4).
fn assert_same_volume(a: &Volume, b: &Volume) {
    assert_eq!(a.dims, b.dims);
    assert_eq!(a.scalar_type(), b.scalar_type());
    assert_eq!(a.rescale, b.rescale);
    assert_eq!(a.data, b.data);
    let [nx, ny, nz] = a.dims;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                assert_eq!(a.get(i, j, k), b.get(i, j, k), "voxel ({i}, {j}, {k})");
            }
        }
    }
    for corner in 0..8 {
        let ijk = [
            if corner & 1 == 0 {
                0.0
            } else {
                (nx - 1) as f64
            },
            if corner & 2 == 0 {
                0.0
            } else {
                (ny - 1) as f64
            },
            if corner & 4 == 0 {
                0.0
            } else {
                (nz - 1) as f64
            },
        ];
        let (wa, wb) = (a.index_to_world(ijk), b.index_to_world(ijk));
        for c in 0..3 {
            assert!(
                (wa[c] - wb[c]).abs() < 1e-4,
                "corner {ijk:?}: {wa:?} vs {wb:?}"
            );
        }
    }
}

/// Renames the files so that name order is not slice order.
fn shuffle_names(dir: &Path, files: &[PathBuf]) {
    let n = files.len();
    for (k, f) in files.iter().enumerate() {
        let to = dir.join(format!("z{:03}", (k * 5 + 3) % n));
        std::fs::rename(f, to).unwrap();
    }
}

/// Writes a series into a staging sub-directory and moves its files into `dir` with a
/// prefix (so that several series can share one directory).
fn write_prefixed(
    dir: &Path,
    prefix: &str,
    vol: &Volume,
    uid: &str,
    desc: &str,
    ts: TransferSyntax,
) -> Vec<PathBuf> {
    let stage = dir.join(format!(".stage-{prefix}"));
    let files = write_dicom_series(&stage, vol, uid, desc, ts).unwrap();
    let moved = files
        .iter()
        .map(|f| {
            let to = dir.join(format!(
                "{prefix}{}",
                f.file_name().unwrap().to_str().unwrap()
            ));
            std::fs::rename(f, &to).unwrap();
            to
        })
        .collect();
    std::fs::remove_dir(&stage).unwrap();
    moved
}

#[test]
fn phantom_round_trips_in_every_transfer_syntax() {
    for ts in TransferSyntax::ALL {
        for signed in [true, false] {
            let tmp = TempDir::new("roundtrip");
            let vol = phantom(signed);
            let files =
                write_dicom_series(&tmp.0, &vol, "1.2.826.0.1.99.7", "phantom", ts).unwrap();
            assert_eq!(files.len(), DIMS[2]);
            shuffle_names(&tmp.0, &files);
            // Non-DICOM files (skipped, counted), also in a sub-folder (searched).
            tmp.write("README.txt", b"not dicom");
            std::fs::create_dir(tmp.path("sub")).unwrap();
            tmp.write("sub/notes.txt", b"not dicom either");

            let series = read_dicom_series(&tmp.0, &DicomOptions::default())
                .unwrap_or_else(|e| panic!("{ts:?} signed={signed}: {e}"));
            assert_same_volume(&series.volume, &vol);
            assert_eq!(series.slices, DIMS[2]);
            assert_eq!(series.skipped_files, 2);
            assert_eq!(series.series_uid, "1.2.826.0.1.99.7");
            assert_eq!(series.description, "phantom");
            assert_eq!(series.modality, "CT");
            let expected_type = if signed {
                ScalarType::I16
            } else {
                ScalarType::U16
            };
            assert_eq!(series.volume.scalar_type(), expected_type);
            // Voxel values in Hounsfield units.
            let hu = phantom_hu(DIMS);
            assert_eq!(series.volume.get(0, 0, 0), f64::from(hu[0]));
            assert_eq!(
                series.volume.get(11, 9, 4),
                40.0 + ((11 * 7 + 9 * 13 + 12) % 11) as f64
            );
            // Slice k = 0 is the file originally written first: z003.
            assert_eq!(series.files[0].file_name().unwrap(), "z003");

            let header = read_dicom_header(&tmp.path("z003")).unwrap();
            assert_eq!(header.transfer_syntax, ts);
            assert_eq!(header.bits_stored, 12);
            assert_eq!(header.rows as usize, DIMS[1]);
            assert_eq!(header.columns as usize, DIMS[0]);
            let ps = header.pixel_spacing.unwrap();
            assert!(
                (ps[0] - 0.9).abs() < 1e-9 && (ps[1] - 0.7).abs() < 1e-9,
                "{ps:?}"
            );
            let listed = list_series(&tmp.0).unwrap();
            assert_eq!(listed.len(), 1);
            assert_eq!(listed[0].slices, DIMS[2]);
        }
    }
}

#[test]
fn sixteen_bit_values_keep_16_bits_stored() {
    let tmp = TempDir::new("16bit");
    let data: Vec<u16> = (0..4 * 3 * 3).map(|x| 60000 - x as u16 * 999).collect();
    let vol = Volume::new([4, 3, 3], data)
        .unwrap()
        .with_spacing([0.3, 0.4, 1.25]);
    write_dicom_series(
        &tmp.0,
        &vol,
        "1.9",
        "",
        TransferSyntax::ImplicitVrLittleEndian,
    )
    .unwrap();
    assert_eq!(
        read_dicom_header(&tmp.path("IM0001.dcm"))
            .unwrap()
            .bits_stored,
        16
    );
    let back = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_same_volume(&back.volume, &vol);
}

#[test]
fn two_series_are_listed_and_selectable() {
    let tmp = TempDir::new("two-series");
    let a = phantom(true);
    let b = Volume::new([5, 4, 3], (0..60).map(|x| x as i16).collect::<Vec<_>>())
        .unwrap()
        .with_spacing([1.5, 1.5, 3.0]);
    write_prefixed(
        &tmp.0,
        "a",
        &a,
        "1.2.3.1",
        "alpha",
        TransferSyntax::ExplicitVrLittleEndian,
    );
    write_prefixed(
        &tmp.0,
        "b",
        &b,
        "1.2.3.2",
        "beta",
        TransferSyntax::ImplicitVrLittleEndian,
    );

    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(matches!(e, DicomError::MultipleSeries { .. }), "{e:?}");
    let msg = e.to_string();
    for part in [
        tmp.0.to_str().unwrap(),
        "2 series",
        "Series Number or Series Instance UID",
        "- 1.2.3.1 \"alpha\" (9 slices",
        "- 1.2.3.2 \"beta\" (3 slices",
        "series number 1",
    ] {
        assert!(msg.contains(part), "{part:?} not in {msg}");
    }
    // Both were written with Series Number 1: the number alone is ambiguous, not a position.
    let e = read_dicom_series(&tmp.0, &DicomOptions::default().with_series("1")).unwrap_err();
    assert!(matches!(e, DicomError::AmbiguousSeries { .. }), "{e:?}");
    assert!(
        e.to_string().contains("2 series have the Series Number 1"),
        "{e}"
    );
    let e = read_dicom_series(&tmp.0, &DicomOptions::default().with_series("2")).unwrap_err();
    assert!(
        matches!(e, DicomError::UnknownSeries { .. }),
        "a list position is not a number: {e:?}"
    );
    let by_uid2 =
        read_dicom_series(&tmp.0, &DicomOptions::default().with_series("1.2.3.2")).unwrap();
    assert_same_volume(&by_uid2.volume, &b);
    let by_uid =
        read_dicom_series(&tmp.0, &DicomOptions::default().with_series("1.2.3.1")).unwrap();
    assert_eq!(by_uid.description, "alpha");
    assert_same_volume(&by_uid.volume, &a);

    let e = read_dicom_series(&tmp.0, &DicomOptions::default().with_series("3")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("no series has the Series Number or Series Instance UID \"3\"")
            && msg.contains("beta"),
        "{msg}"
    );

    let listed = list_series(&tmp.0).unwrap();
    assert_eq!(listed.len(), 2);
    assert_eq!((listed[0].rows, listed[0].columns), (19, 23));
    assert_eq!(listed[1].slices, 3);
}

#[test]
fn a_missing_slice_is_a_gap() {
    let tmp = TempDir::new("gap");
    let vol = phantom(true).with_spacing([0.5, 0.5, 2.0]);
    let files = write_dicom_series(
        &tmp.0,
        &vol,
        "1.5",
        "gap",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    std::fs::remove_file(&files[4]).unwrap();
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(
        matches!(e, DicomError::MissingSlices { missing: 1, .. }),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(msg.contains(tmp.0.to_str().unwrap()), "{msg}");
    assert!(
        msg.contains("missing slice(s) between z=877 and z=881 mm"),
        "{msg}"
    );
    assert!(
        msg.contains("IM0004.dcm") && msg.contains("IM0006.dcm"),
        "{msg}"
    );
}

/// A slice spec at height `z` of an axis-aligned series.
fn spec_at<'a>(pixels: SlicePixels<'a>, rows: u16, cols: u16, z: f64, k: i32) -> SliceSpec<'a> {
    let mut s = SliceSpec::new(rows, cols, pixels);
    s.series_uid = "1.2.40.7".into();
    s.study_uid = "1.2.40".into();
    s.sop_instance_uid = format!("1.2.40.7.{k}");
    s.instance_number = k;
    s.image_position = [-10.0, 5.0, z];
    s.pixel_spacing = [0.8, 0.6];
    s
}

#[test]
fn inconsistent_rows_name_the_odd_file() {
    let tmp = TempDir::new("rows");
    let vol = phantom(true).with_spacing([1.0, 1.0, 1.0]);
    let files = write_dicom_series(
        &tmp.0,
        &vol,
        "1.2.40.7",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let small = vec![0i16; 23 * 18];
    let mut spec = spec_at(SlicePixels::I16(&small), 18, 23, 4.0, 5);
    spec.pixel_spacing = [1.0, 1.0];
    write_dicom_slice(&files[4], &spec).unwrap();
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with(files[4].to_str().unwrap()), "{msg}");
    assert!(
        msg.contains("Rows (0028,0010) is 18 but 8 other slice(s)"),
        "{msg}"
    );
    assert!(msg.contains("have 19"), "{msg}");
}

#[test]
fn non_uniform_spacing_is_refused() {
    let tmp = TempDir::new("spacing");
    let px = vec![100u16; 12];
    for (k, z) in [0.0, 1.0, 2.0, 3.5, 4.5].into_iter().enumerate() {
        let spec = spec_at(SlicePixels::U16(&px), 3, 4, z, k as i32 + 1);
        write_dicom_slice(&tmp.path(&format!("s{k}.dcm")), &spec).unwrap();
    }
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(matches!(e, DicomError::NonUniformSpacing { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains(tmp.0.to_str().unwrap()), "{msg}");
    assert!(
        msg.contains("non-uniform slice spacing: the gap between z=2 and z=3.5 mm is 1.5 mm"),
        "{msg}"
    );
    assert!(msg.contains("s2.dcm") && msg.contains("s3.dcm"), "{msg}");
}

#[test]
fn twelve_bit_values_are_masked_and_sign_extended() {
    let tmp = TempDir::new("mask");
    // Garbage above bit 11 (e.g. retired overlay planes) must be masked away.
    let unsigned: Vec<u16> = vec![0x0123, 0xF123, 0x8FFF, 0x1000, 0x0FFF, 0xFFFF];
    let spec = spec_at(SlicePixels::U16(&unsigned), 2, 3, 0.0, 1);
    write_dicom_slice(&tmp.path("u.dcm"), &spec).unwrap();
    let slice = read_dicom_slice(&tmp.path("u.dcm")).unwrap();
    assert_eq!(slice.header.bits_stored, 12);
    assert_eq!(slice.header.high_bit, 11);
    assert_eq!(
        slice.data,
        VolumeData::U16(vec![0x123, 0x123, 0xFFF, 0, 0xFFF, 0xFFF])
    );

    let words: [u16; 6] = [0x0FFF, 0xF800, 0x57FF, 0x1001, 0x0000, 0xF7FF];
    let signed: Vec<i16> = words.iter().map(|&w| w as i16).collect();
    let spec = spec_at(SlicePixels::I16(&signed), 2, 3, 0.0, 1);
    write_dicom_slice(&tmp.path("s.dcm"), &spec).unwrap();
    let slice = read_dicom_slice(&tmp.path("s.dcm")).unwrap();
    assert!(slice.header.is_signed());
    assert_eq!(
        slice.data,
        VolumeData::I16(vec![-1, -2048, 2047, 1, 0, 2047])
    );

    // The same through a series.
    let series_dir = TempDir::new("mask-series");
    for k in 0..2 {
        let mut spec = spec_at(SlicePixels::I16(&signed), 2, 3, k as f64 * 1.5, k + 1);
        spec.rescale_intercept = -1024.0;
        write_dicom_slice(&series_dir.path(&format!("{k}")), &spec).unwrap();
    }
    let s = read_dicom_series(&series_dir.0, &DicomOptions::default()).unwrap();
    assert_eq!(s.volume.get(0, 0, 1), -1.0 - 1024.0);
    assert_eq!(s.volume.get(1, 0, 0), -2048.0 - 1024.0);
    assert_eq!(s.volume.get(2, 0, 0), 2047.0 - 1024.0);
    assert_eq!(s.volume.get(2, 1, 1), 2047.0 - 1024.0);
    assert_eq!(s.volume.axes[2], [0.0, 0.0, 1.5]);
}

// ---------------------------------------------------------------------------------------
// Hand-built files.

/// A tiny DICOM encoder, independent of the library's writer.
struct Enc {
    explicit: bool,
    big: bool,
    out: Vec<u8>,
}

impl Enc {
    fn new(explicit: bool, big: bool) -> Self {
        Enc {
            explicit,
            big,
            out: Vec::new(),
        }
    }

    fn u16b(&self, v: u16) -> [u8; 2] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }

    fn u32b(&self, v: u32) -> [u8; 4] {
        if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }

    fn tag(&mut self, g: u16, e: u16) {
        let (a, b) = (self.u16b(g), self.u16b(e));
        self.out.extend(a);
        self.out.extend(b);
    }

    /// An element with an explicit length (`len` overrides the real one).
    fn el_len(&mut self, g: u16, e: u16, vr: &str, value: &[u8], len: Option<u32>) -> &mut Self {
        let mut v = value.to_vec();
        if v.len() % 2 == 1 {
            v.push(if matches!(vr, "UI" | "OB") { 0 } else { b' ' });
        }
        let n = len.unwrap_or(v.len() as u32);
        self.tag(g, e);
        if self.explicit {
            self.out.extend(vr.as_bytes());
            if matches!(vr, "OB" | "OW" | "SQ" | "UN" | "UT") {
                self.out.extend([0, 0]);
                let l = self.u32b(n);
                self.out.extend(l);
            } else {
                let l = self.u16b(n as u16);
                self.out.extend(l);
            }
        } else {
            let l = self.u32b(n);
            self.out.extend(l);
        }
        self.out.extend(v);
        self
    }

    fn el(&mut self, g: u16, e: u16, vr: &str, value: &[u8]) -> &mut Self {
        self.el_len(g, e, vr, value, None)
    }

    fn text(&mut self, g: u16, e: u16, vr: &str, s: &str) -> &mut Self {
        self.el(g, e, vr, s.as_bytes())
    }

    fn us(&mut self, g: u16, e: u16, v: u16) -> &mut Self {
        let b = self.u16b(v);
        self.el(g, e, "US", &b)
    }

    /// The header of an undefined-length sequence.
    fn open_sequence(&mut self, g: u16, e: u16) -> &mut Self {
        self.tag(g, e);
        if self.explicit {
            self.out.extend(b"SQ\0\0");
        }
        self.out.extend([0xFF; 4]);
        self
    }

    /// An item or delimiter tag with a length.
    fn marker(&mut self, e: u16, len: u32) -> &mut Self {
        self.tag(0xFFFE, e);
        let l = self.u32b(len);
        self.out.extend(l);
        self
    }

    fn pixels(&mut self, words: &[u16]) -> &mut Self {
        let bytes: Vec<u8> = words.iter().flat_map(|&w| self.u16b(w)).collect();
        self.el(0x7FE0, 0x0010, "OW", &bytes)
    }
}

/// A Part 10 file: preamble, `DICM`, a meta group naming `ts`, then `data_set`.
fn part10(ts: &str, data_set: &[u8]) -> Vec<u8> {
    let mut meta = Enc::new(true, false);
    meta.el(0x0002, 0x0001, "OB", &[0, 1])
        .text(0x0002, 0x0002, "UI", "1.2.840.10008.5.1.4.1.1.2")
        .text(0x0002, 0x0010, "UI", ts);
    let mut out = vec![0u8; 128];
    out.extend(b"DICM");
    let mut group = Enc::new(true, false);
    group.el(0x0002, 0x0000, "UL", &(meta.out.len() as u32).to_le_bytes());
    out.extend(group.out);
    out.extend(meta.out);
    out.extend(data_set);
    out
}

/// The image elements of a 2x3 16-bit unsigned slice at height `z`, before Pixel Data.
fn image_elements(enc: &mut Enc, uid: &str, z: f64) {
    enc.text(0x0008, 0x0016, "UI", "1.2.840.10008.5.1.4.1.1.2")
        .text(0x0008, 0x0060, "CS", "CT")
        .text(0x0008, 0x103E, "LO", "hand made")
        .text(0x0020, 0x000E, "UI", uid)
        .text(0x0020, 0x0032, "DS", &format!("0\\0\\{z}"))
        .text(0x0020, 0x0037, "DS", "1\\0\\0\\0\\1\\0")
        .us(0x0028, 0x0002, 1)
        .text(0x0028, 0x0004, "CS", "MONOCHROME2")
        .us(0x0028, 0x0010, 2)
        .us(0x0028, 0x0011, 3)
        .text(0x0028, 0x0030, "DS", "0.5\\0.25")
        .us(0x0028, 0x0100, 16)
        .us(0x0028, 0x0101, 16)
        .us(0x0028, 0x0102, 15)
        .us(0x0028, 0x0103, 0);
}

const WORDS: [u16; 6] = [1, 2, 3, 0x1234, 0xABCD, 65535];

#[test]
fn hand_built_big_endian_series() {
    let tmp = TempDir::new("big-endian");
    for (k, z) in [3.0, 1.0, 2.0].into_iter().enumerate() {
        let mut enc = Enc::new(true, true);
        image_elements(&mut enc, "1.7.7", z);
        let words: Vec<u16> = WORDS.iter().map(|w| w.wrapping_add(k as u16)).collect();
        enc.pixels(&words);
        tmp.write(&format!("be{k}"), &part10("1.2.840.10008.1.2.2", &enc.out));
    }
    let header = read_dicom_header(&tmp.path("be0")).unwrap();
    assert_eq!(header.transfer_syntax, TransferSyntax::ExplicitVrBigEndian);
    assert_eq!((header.rows, header.columns), (2, 3));
    let s = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_eq!(s.volume.dims, [3, 2, 3]);
    // k = 0 is z = 1 (file be1, words + 1).
    assert_eq!(s.volume.get(0, 0, 0), 2.0);
    assert_eq!(s.volume.get(1, 1, 0), f64::from(0xABCEu16));
    assert_eq!(s.volume.get(2, 1, 2), f64::from(65535u16.wrapping_add(0)));
    assert_eq!(s.volume.get(0, 1, 1), f64::from(0x1236u16));
    assert_eq!(s.volume.origin, [0.0, 0.0, 1.0]);
    assert_eq!(
        s.volume.axes,
        [[0.25, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]]
    );
}

#[test]
fn files_without_preamble_are_read() {
    let tmp = TempDir::new("bare");
    for explicit in [false, true] {
        let mut enc = Enc::new(explicit, false);
        image_elements(&mut enc, "1.8", 0.0);
        enc.pixels(&WORDS);
        let p = tmp.write(&format!("bare{explicit}"), &enc.out);
        let slice = read_dicom_slice(&p).unwrap();
        let expected = if explicit {
            TransferSyntax::ExplicitVrLittleEndian
        } else {
            TransferSyntax::ImplicitVrLittleEndian
        };
        assert_eq!(slice.header.transfer_syntax, expected);
        assert_eq!(slice.data, VolumeData::U16(WORDS.to_vec()));
        assert_eq!(slice.header.series_description, "hand made");
    }
}

#[test]
fn nested_undefined_length_sequences_are_skipped() {
    let tmp = TempDir::new("sequences");
    for (explicit, ts) in [(true, "1.2.840.10008.1.2.1"), (false, "1.2.840.10008.1.2")] {
        let mut enc = Enc::new(explicit, false);
        enc.text(0x0008, 0x0016, "UI", "1.2.840.10008.5.1.4.1.1.2");
        // Referenced Series Sequence > item > Referenced Image Sequence > two items, all of
        // undefined length, with a defined-length item in between.
        enc.open_sequence(0x0008, 0x1115)
            .marker(0xE000, 0xFFFF_FFFF);
        enc.text(0x0020, 0x000E, "UI", "9.9.9"); // inside an item: not the series UID
        enc.open_sequence(0x0008, 0x1140);
        for _ in 0..2 {
            enc.marker(0xE000, 0xFFFF_FFFF)
                .text(0x0008, 0x1155, "UI", "1.2.3.4")
                .marker(0xE00D, 0);
        }
        let mut inner = Enc::new(explicit, false);
        inner.text(0x0008, 0x1150, "UI", "1.2");
        let inner_len = inner.out.len() as u32;
        enc.marker(0xE000, inner_len);
        enc.out.extend(&inner.out);
        enc.marker(0xE0DD, 0); // end of Referenced Image Sequence
        enc.marker(0xE00D, 0).marker(0xE0DD, 0);
        image_elements(&mut enc, "1.8.1", 0.0);
        enc.pixels(&WORDS);
        let p = tmp.write(&format!("seq{explicit}"), &part10(ts, &enc.out));
        let slice = read_dicom_slice(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(slice.header.series_uid, "1.8.1");
        assert_eq!(slice.data, VolumeData::U16(WORDS.to_vec()));
    }
}

#[test]
fn compressed_syntaxes_are_checked_and_unknown_ones_named() {
    let tmp = TempDir::new("jpeg");
    // A file that says JPEG Lossless but holds native pixel data.
    for k in 0..2 {
        let mut enc = Enc::new(true, false);
        image_elements(&mut enc, "1.8.2", k as f64);
        enc.pixels(&WORDS);
        tmp.write(
            &format!("j{k}.dcm"),
            &part10("1.2.840.10008.1.2.4.70", &enc.out),
        );
    }
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(matches!(e, DicomError::Decode { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.starts_with(tmp.path("j0.dcm").to_str().unwrap()),
        "{msg}"
    );
    assert!(
        msg.contains("JPEG Lossless, First-Order Prediction"),
        "{msg}"
    );
    assert!(msg.contains("not encapsulated"), "{msg}");
    // A syntax no decoder here reads: named, with the usual conversion.
    let mut enc = Enc::new(true, false);
    image_elements(&mut enc, "1.8.9", 0.0);
    let p = tmp.write("mpeg.dcm", &part10("1.2.840.10008.1.2.4.100", &enc.out));
    let e = read_dicom_header(&p).unwrap_err();
    assert!(
        matches!(e, DicomError::UnsupportedTransferSyntax { .. }),
        "{e:?}"
    );
    assert!(
        e.to_string().contains(
            "MPEG2 Main Profile / Main Level (1.2.840.10008.1.2.4.100) is not supported; convert with e.g. `gdcmconv --raw`"
        ),
        "{e}"
    );
    let unknown = tmp.write("u.dcm", &part10("1.2.3.4.5", &[]));
    let msg = read_dicom_header(&unknown).unwrap_err().to_string();
    assert!(
        msg.contains("transfer syntax 1.2.3.4.5 is not supported"),
        "{msg}"
    );
}

#[test]
fn truncated_pixel_data_is_reported() {
    let tmp = TempDir::new("truncated");
    let vol = phantom(false);
    let files = write_dicom_series(
        &tmp.0,
        &vol,
        "1.4",
        "t",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let bytes = std::fs::read(&files[3]).unwrap();
    std::fs::write(&files[3], &bytes[..bytes.len() - 100]).unwrap();
    for e in [
        read_dicom_slice(&files[3]).unwrap_err(),
        read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err(),
    ] {
        let msg = e.to_string();
        assert!(msg.starts_with(files[3].to_str().unwrap()), "{msg}");
        assert!(msg.contains("pixel data is truncated"), "{msg}");
        assert!(msg.contains(&(23 * 19 * 2).to_string()), "{msg}");
    }

    // A complete element that is too short for the image.
    let mut enc = Enc::new(true, false);
    image_elements(&mut enc, "1.8.3", 0.0);
    enc.pixels(&WORDS[..4]);
    let p = tmp.write("short.dcm", &part10("1.2.840.10008.1.2.1", &enc.out));
    let msg = read_dicom_slice(&p).unwrap_err().to_string();
    assert!(
        msg.contains("short.dcm: pixel data is truncated: 12 bytes needed, 8"),
        "{msg}"
    );
}

#[test]
fn a_length_larger_than_the_file_is_an_error() {
    let tmp = TempDir::new("length");
    // Implicit VR: a 4-byte length near 2 GiB on Series Description.
    let mut enc = Enc::new(false, false);
    enc.text(0x0008, 0x0060, "CS", "CT")
        .el_len(0x0008, 0x103E, "LO", b"abcd", Some(0x7FFF_0000));
    let p = tmp.write("implicit.dcm", &part10("1.2.840.10008.1.2", &enc.out));
    let e = read_dicom_header(&p).unwrap_err();
    assert!(matches!(e, DicomError::Read { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.starts_with(p.to_str().unwrap()), "{msg}");
    assert!(
        msg.contains("2147418112") && msg.contains("(0008,103E)"),
        "{msg}"
    );
    // Explicit VR: a 4-byte OB length, in a directory.
    let mut enc = Enc::new(true, false);
    enc.text(0x0008, 0x0060, "CS", "CT")
        .el_len(0x0009, 0x0010, "OB", b"xy", Some(0xFFFF_FFF0));
    let p = tmp.write("explicit.dcm", &part10("1.2.840.10008.1.2.1", &enc.out));
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with(p.to_str().unwrap()), "{msg}");
    assert!(msg.contains("4294967280"), "{msg}");
    // The pixel data element itself.
    let mut enc = Enc::new(true, false);
    image_elements(&mut enc, "1.8.4", 0.0);
    enc.el_len(0x7FE0, 0x0010, "OW", &[0; 12], Some(1 << 30));
    let p = tmp.write("pixels.dcm", &part10("1.2.840.10008.1.2.1", &enc.out));
    let msg = read_dicom_slice(&p).unwrap_err().to_string();
    assert!(
        msg.contains("pixels.dcm")
            && msg.contains("pixel data is truncated")
            && msg.contains("1073741824"),
        "{msg}"
    );
}

#[test]
fn sub_folders_are_searched_and_other_files_skipped() {
    let tmp = TempDir::new("no-dicom");
    tmp.write("notes.txt", b"hello");
    std::fs::create_dir(tmp.path("nested")).unwrap();
    let vol = phantom(true);
    write_dicom_series(
        &tmp.path("nested"),
        &vol,
        "1.3",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    // A PACS export nests the series in folders: found from the top.
    let s = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_eq!((s.slices, s.skipped_files), (DIMS[2], 1));
    assert_same_volume(&s.volume, &vol);
    // A folder without any image.
    std::fs::create_dir(tmp.path("empty")).unwrap();
    tmp.write("empty/notes.txt", b"hello");
    let e = read_dicom_series(&tmp.path("empty"), &DicomOptions::default()).unwrap_err();
    assert!(
        matches!(e, DicomError::NoDicomFiles { skipped: 1, .. }),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with(tmp.path("empty").to_str().unwrap()),
        "{msg}"
    );
    assert!(
        msg.contains("no DICOM image files found (1 other file(s) skipped"),
        "{msg}"
    );
    assert!(list_series(&tmp.path("empty")).is_err());
}

#[test]
fn an_empty_file() {
    let tmp = TempDir::new("empty");
    let p = tmp.write("empty.dcm", b"");
    let e = read_dicom_header(&p).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, DicomError::NotDicom { .. }), "{e:?}");
    assert!(msg.starts_with(p.to_str().unwrap()), "{msg}");
    assert!(msg.contains("not a DICOM file: the file is empty"), "{msg}");
    assert!(read_dicom_slice(&p).is_err());
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(
        matches!(e, DicomError::NoDicomFiles { skipped: 1, .. }),
        "{e:?}"
    );
}

#[test]
fn a_single_file_or_slice_is_not_a_volume() {
    let tmp = TempDir::new("single");
    let px = vec![7u16; 6];
    let p = tmp.path("one.dcm");
    write_dicom_slice(&p, &spec_at(SlicePixels::U16(&px), 2, 3, 0.0, 1)).unwrap();
    // One file of a series stands for its series, which has one slice here.
    let msg = read_dicom_series(&p, &DicomOptions::default())
        .unwrap_err()
        .to_string();
    assert!(msg.starts_with(p.to_str().unwrap()), "{msg}");
    assert!(msg.contains("has only 1 slice(s)"), "{msg}");
    let e = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap_err();
    assert!(
        matches!(e, DicomError::TooFewSlices { slices: 1, .. }),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("1.2.40.7 has only 1 slice(s)"),
        "{e}"
    );
}

#[test]
fn multi_frame_without_positions_and_color() {
    let tmp = TempDir::new("multiframe");
    let mut enc = Enc::new(true, false);
    image_elements(&mut enc, "1.8.5", 0.0);
    enc.text(0x0028, 0x0008, "IS", "2");
    enc.pixels(&[WORDS, WORDS.map(|w| w / 2)].concat());
    let p = tmp.write("mf.dcm", &part10("1.2.840.10008.1.2.1", &enc.out));
    // Frames can be read; the first is the slice.
    let slice = read_dicom_slice(&p).unwrap();
    assert_eq!(slice.data, VolumeData::U16(WORDS.to_vec()));
    assert_eq!(read_dicom_header(&p).unwrap().number_of_frames, 2);
    // As a volume it has no geometry: the frames give no positions.
    let msg = read_dicom_series(&p, &DicomOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("mf.dcm") && msg.contains("Image Position"),
        "{msg}"
    );

    let tmp = TempDir::new("rgb");
    let mut enc = Enc::new(true, false);
    image_elements(&mut enc, "1.8.6", 0.0);
    enc.pixels(&WORDS);
    let bytes = part10("1.2.840.10008.1.2.1", &enc.out);
    // The same length as MONOCHROME2 (even, 4 bytes padded): RGB in its place.
    let at = bytes.windows(11).position(|w| w == b"MONOCHROME2").unwrap();
    let mut rgb = bytes.clone();
    rgb[at..at + 12].copy_from_slice(b"RGB         ");
    let p = tmp.write("rgb.dcm", &rgb);
    let msg = read_dicom_slice(&p).unwrap_err().to_string();
    assert!(
        msg.contains("photometric interpretation RGB not supported"),
        "{msg}"
    );
}

#[test]
fn writer_rejects_bad_input() {
    let tmp = TempDir::new("writer");
    let f = Volume::new([2, 2, 2], vec![0.5f32; 8]).unwrap();
    let e = write_dicom_series(
        &tmp.0,
        &f,
        "1.2",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap_err();
    assert!(e.to_string().contains("int16 or uint16"), "{e}");
    let v = Volume::new([2, 2, 2], vec![0i16; 8]).unwrap();
    let e = write_dicom_series(
        &tmp.0,
        &v,
        "1.02",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap_err();
    assert!(e.to_string().contains("not a valid UID"), "{e}");
    let sheared = v
        .clone()
        .with_axes([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let e = write_dicom_series(
        &tmp.0,
        &sheared,
        "1.2",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap_err();
    assert!(e.to_string().contains("not orthogonal"), "{e}");
    let px = vec![0u16; 5];
    let e = write_dicom_slice(
        &tmp.path("x.dcm"),
        &SliceSpec::new(2, 3, SlicePixels::U16(&px)),
    )
    .unwrap_err();
    assert!(e.to_string().contains("need 6 samples but 5"), "{e}");
}

#[test]
fn gantry_tilt_keeps_a_sheared_frame() {
    let tmp = TempDir::new("tilt");
    let v = Volume::new([3, 2, 4], (0..24).map(|x| x as i16).collect::<Vec<_>>())
        .unwrap()
        .with_axes([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.3, 2.0]])
        .with_origin([1.0, 2.0, 3.0]);
    write_dicom_series(
        &tmp.0,
        &v,
        "1.6",
        "tilt",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let back = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_same_volume(&back.volume, &v);
}

#[test]
fn large_slices_and_long_headers() {
    // Slices larger than the 64 KiB probe, in every syntax.
    for ts in TransferSyntax::ALL {
        let tmp = TempDir::new("large");
        let (nx, ny) = (200, 180);
        let data: Vec<u16> = (0..nx * ny * 2).map(|x| (x % 4000) as u16).collect();
        let vol = Volume::new([nx, ny, 2], data)
            .unwrap()
            .with_spacing([0.4, 0.45, 3.0]);
        write_dicom_series(&tmp.0, &vol, "1.2.77", "large", ts).unwrap();
        let back = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
        assert_same_volume(&back.volume, &vol);
    }
    // A header longer than the probe: a 100 KB private element before the image elements.
    let tmp = TempDir::new("long-header");
    for k in 0..2 {
        let mut enc = Enc::new(true, false);
        enc.text(0x0008, 0x0060, "CS", "CT")
            .el(0x0009, 0x1001, "OB", &vec![0x5A; 100_000]);
        image_elements(&mut enc, "1.8.9", k as f64 * 2.0);
        enc.pixels(&WORDS);
        tmp.write(
            &format!("long{k}"),
            &part10("1.2.840.10008.1.2.1", &enc.out),
        );
    }
    let h = read_dicom_header(&tmp.path("long1")).unwrap();
    assert_eq!(h.image_position, Some([0.0, 0.0, 2.0]));
    let s = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_eq!(s.volume.dims, [3, 2, 2]);
    assert_eq!(s.volume.get(2, 1, 1), 65535.0);
}

#[test]
fn a_mirrored_volume_reads_back_with_k_reversed() {
    let tmp = TempDir::new("mirrored");
    let v = Volume::new([3, 2, 4], (0..24).map(|x| x as i16).collect::<Vec<_>>())
        .unwrap()
        .with_axes([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, -2.0]])
        .with_origin([1.0, 2.0, 3.0]);
    assert!(v.determinant() < 0.0);
    write_dicom_series(
        &tmp.0,
        &v,
        "1.6.1",
        "",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let back = read_dicom_series(&tmp.0, &DicomOptions::default())
        .unwrap()
        .volume;
    assert_eq!(back.axes[2], [0.0, 0.0, 2.0]);
    assert_eq!(back.origin, [1.0, 2.0, -3.0]);
    for k in 0..4 {
        for j in 0..2 {
            for i in 0..3 {
                assert_eq!(back.get(i, j, k), v.get(i, j, 3 - k));
                let (a, b) = (
                    back.index_to_world([i as f64, j as f64, k as f64]),
                    v.index_to_world([i as f64, j as f64, (3 - k) as f64]),
                );
                assert_eq!(a, b);
            }
        }
    }
}

#[test]
fn stray_files_that_start_like_a_data_set_are_skipped() {
    let tmp = TempDir::new("stray");
    let vol = phantom(true);
    write_dicom_series(
        &tmp.0,
        &vol,
        "1.2.5",
        "",
        TransferSyntax::ImplicitVrLittleEndian,
    )
    .unwrap();
    // Starts with 08 00 (a group 0x0008 tag) but is garbage.
    tmp.write(
        "stray.bin",
        &[0x08, 0x00, 0x16, 0x00, 0xFF, 0xFF, 0xFF, 0x7F, 1, 2, 3],
    );
    let s = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert_eq!(s.skipped_files, 1);
    let msg = read_dicom_header(&tmp.path("stray.bin"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("stray.bin: not a DICOM file"), "{msg}");
}

/// An enhanced (multi-frame) CT written by dicom-rs, not by blobby's writer: the frames in a
/// shuffled order, each placed by its Plane Position functional group, the orientation,
/// spacing and rescale in the shared functional groups.
#[test]
fn enhanced_multi_frame_ct_is_a_volume() {
    use dicom_core::{DataElement, PrimitiveValue, VR, dicom_value};
    use dicom_dictionary_std::tags;
    use dicom_object::{FileMetaTableBuilder, InMemDicomObject};

    let tmp = TempDir::new("enhanced");
    let vol = phantom(true);
    let [nx, ny, nz] = vol.dims;
    let VolumeData::I16(samples) = &vol.data else {
        unreachable!()
    };
    let o = vol.axes;
    let unit = |v: [f64; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / n)
    };
    let (row, col) = (unit(o[0]), unit(o[1]));
    let spacing = vol.spacing();
    let ds = |s: String| PrimitiveValue::from(s);
    let item = |elements: Vec<DataElement<InMemDicomObject>>| {
        InMemDicomObject::from_element_iter(elements)
    };
    let seq = |t, items: Vec<InMemDicomObject>| {
        DataElement::new(t, VR::SQ, dicom_core::value::DataSetSequence::from(items))
    };
    // Frames stored shuffled (3, 7, 2, 6, ...): the position tells where each goes.
    let order: Vec<usize> = (0..nz).map(|k| (k * 4 + 3) % nz).collect();
    let mut sorted = order.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..nz).collect::<Vec<_>>(), "a permutation");
    let mut per_frame = Vec::new();
    let mut pixels: Vec<i16> = Vec::new();
    for &k in &order {
        let p = vol.index_to_world([0.0, 0.0, k as f64]);
        per_frame.push(item(vec![seq(
            tags::PLANE_POSITION_SEQUENCE,
            vec![item(vec![DataElement::new(
                tags::IMAGE_POSITION_PATIENT,
                VR::DS,
                ds(format!("{}\\{}\\{}", p[0], p[1], p[2])),
            )])],
        )]));
        pixels.extend_from_slice(&samples[k * nx * ny..(k + 1) * nx * ny]);
    }
    let shared = item(vec![
        seq(
            tags::PLANE_ORIENTATION_SEQUENCE,
            vec![item(vec![DataElement::new(
                tags::IMAGE_ORIENTATION_PATIENT,
                VR::DS,
                ds(format!(
                    "{}\\{}\\{}\\{}\\{}\\{}",
                    row[0], row[1], row[2], col[0], col[1], col[2]
                )),
            )])],
        ),
        seq(
            tags::PIXEL_MEASURES_SEQUENCE,
            vec![item(vec![
                DataElement::new(
                    tags::PIXEL_SPACING,
                    VR::DS,
                    ds(format!("{}\\{}", spacing[1], spacing[0])),
                ),
                DataElement::new(tags::SLICE_THICKNESS, VR::DS, ds(format!("{}", spacing[2]))),
            ])],
        ),
        seq(
            tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
            vec![item(vec![
                DataElement::new(
                    tags::RESCALE_INTERCEPT,
                    VR::DS,
                    ds(vol.rescale[1].to_string()),
                ),
                DataElement::new(tags::RESCALE_SLOPE, VR::DS, ds(vol.rescale[0].to_string())),
            ])],
        ),
    ]);
    let obj = InMemDicomObject::from_element_iter([
        DataElement::new(
            tags::SOP_CLASS_UID,
            VR::UI,
            ds("1.2.840.10008.5.1.4.1.1.2.1".into()),
        ),
        DataElement::new(
            tags::SOP_INSTANCE_UID,
            VR::UI,
            ds("1.2.826.0.1.99.20.1".into()),
        ),
        DataElement::new(tags::MODALITY, VR::CS, ds("CT".into())),
        DataElement::new(
            tags::SERIES_INSTANCE_UID,
            VR::UI,
            ds("1.2.826.0.1.99.20".into()),
        ),
        DataElement::new(tags::SERIES_NUMBER, VR::IS, ds("7".into())),
        DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, dicom_value!(U16, [1])),
        DataElement::new(
            tags::PHOTOMETRIC_INTERPRETATION,
            VR::CS,
            ds("MONOCHROME2".into()),
        ),
        DataElement::new(tags::NUMBER_OF_FRAMES, VR::IS, ds(nz.to_string())),
        DataElement::new(tags::ROWS, VR::US, dicom_value!(U16, [ny as u16])),
        DataElement::new(tags::COLUMNS, VR::US, dicom_value!(U16, [nx as u16])),
        DataElement::new(tags::BITS_ALLOCATED, VR::US, dicom_value!(U16, [16])),
        DataElement::new(tags::BITS_STORED, VR::US, dicom_value!(U16, [16])),
        DataElement::new(tags::HIGH_BIT, VR::US, dicom_value!(U16, [15])),
        DataElement::new(tags::PIXEL_REPRESENTATION, VR::US, dicom_value!(U16, [1])),
        seq(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE, vec![shared]),
        seq(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE, per_frame),
        DataElement::new(
            tags::PIXEL_DATA,
            VR::OW,
            PrimitiveValue::U16(pixels.iter().map(|&v| v as u16).collect()),
        ),
    ]);
    let file = obj
        .with_meta(FileMetaTableBuilder::new().transfer_syntax("1.2.840.10008.1.2.1"))
        .unwrap();
    let p = tmp.path("enhanced.dcm");
    file.write_to_file(&p).unwrap();
    // One file is the whole volume, by its path or its folder.
    for path in [p.clone(), tmp.0.clone()] {
        let s = read_dicom_series(&path, &DicomOptions::default()).unwrap();
        assert_eq!(s.slices, nz);
        assert_eq!(s.series_number, Some(7));
        assert_same_volume(&s.volume, &vol);
        for k in [0.0, (nz - 1) as f64] {
            let (a, b) = (
                s.volume.index_to_world([1.0, 2.0, k]),
                vol.index_to_world([1.0, 2.0, k]),
            );
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
    }
    assert_eq!(read_dicom_header(&p).unwrap().number_of_frames, nz as u32);
}

#[test]
fn monochrome1_is_inverted_to_monochrome2() {
    let tmp = TempDir::new("mono1");
    let px: Vec<u16> = (0..6).map(|x| x * 700).collect();
    let mut files = Vec::new();
    for k in 0..2 {
        let p = tmp.path(&format!("m{k}.dcm"));
        let mut spec = spec_at(SlicePixels::U16(&px), 2, 3, k as f64, k);
        spec.bits_stored = 12;
        write_dicom_slice(&p, &spec).unwrap();
        files.push(p);
    }
    let plain = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert!(!plain.inverted_monochrome1);
    for p in &files {
        let mut b = std::fs::read(p).unwrap();
        let at = b.windows(11).position(|w| w == b"MONOCHROME2").unwrap();
        b[at + 10] = b'1';
        std::fs::write(p, b).unwrap();
    }
    let inv = read_dicom_series(&tmp.0, &DicomOptions::default()).unwrap();
    assert!(inv.inverted_monochrome1);
    assert_eq!(inv.photometric, "MONOCHROME2");
    for k in 0..2 {
        for j in 0..2 {
            for i in 0..3 {
                let (a, b) = (plain.volume.get(i, j, k), inv.volume.get(i, j, k));
                // 12 bits stored: high becomes low, so the same level means the same tissue.
                assert_eq!(
                    b,
                    (4095.0 - (a - plain.volume.rescale[1])) + inv.volume.rescale[1]
                );
            }
        }
    }
}
