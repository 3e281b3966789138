//! DICOM files written by other tools: pydicom's test files (from its wheel on PyPI; CI
//! unpacks them and names the folder in `BLOBBY_PYDICOM_TEST_FILES`). The same MR image in
//! every syntax must decode to the same samples; multi-frame RT Dose files and a DICOMDIR
//! archive with nested folders must read as volumes.

mod common;

use std::path::{Path, PathBuf};

use blobby::io::dicom::{
    DicomError, DicomOptions, TransferSyntax, list_series, read_dicom_header, read_dicom_series,
    read_dicom_slice,
};
use blobby::volume::VolumeData;
use common::TempDir;

/// pydicom's `data/test_files`, or `None` (with a note) when the environment does not have
/// them; CI always does (`.ci/run`).
fn test_files() -> Option<PathBuf> {
    match std::env::var_os("BLOBBY_PYDICOM_TEST_FILES") {
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(
                p.join("MR_small.dcm").is_file(),
                "{} lacks MR_small.dcm",
                p.display()
            );
            Some(p)
        }
        None => {
            eprintln!("BLOBBY_PYDICOM_TEST_FILES is not set: pydicom's test files are not checked");
            None
        }
    }
}

/// Copies `names` (files or folders) of `from` into a new scratch folder.
fn copied(from: &Path, names: &[&str], tag: &str) -> TempDir {
    let tmp = TempDir::new(tag);
    fn copy(a: &Path, b: &Path) {
        if a.is_dir() {
            std::fs::create_dir_all(b).unwrap();
            for e in std::fs::read_dir(a).unwrap().flatten() {
                copy(&e.path(), &b.join(e.file_name()));
            }
        } else {
            std::fs::copy(a, b).unwrap();
        }
    }
    for n in names {
        copy(&from.join(n), &tmp.0.join(n));
    }
    tmp
}

#[test]
fn one_mr_image_in_every_transfer_syntax_gives_the_same_samples() {
    let Some(d) = test_files() else { return };
    let reference = read_dicom_slice(&d.join("MR_small.dcm")).unwrap();
    assert_eq!((reference.header.rows, reference.header.columns), (64, 64));
    assert!(matches!(reference.data, VolumeData::I16(_)));
    let variants = [
        (
            "MR_small_implicit.dcm",
            TransferSyntax::ImplicitVrLittleEndian,
        ),
        (
            "MR_small_bigendian.dcm",
            TransferSyntax::ExplicitVrBigEndian,
        ),
        ("MR_small_expb.dcm", TransferSyntax::ExplicitVrBigEndian),
        ("MR_small_RLE.dcm", TransferSyntax::RleLossless),
        (
            "MR_small_jp2klossless.dcm",
            TransferSyntax::Jpeg2000Lossless,
        ),
    ];
    for (name, ts) in variants {
        let s = read_dicom_slice(&d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.header.transfer_syntax, ts, "{name}");
        assert!(
            s.data == reference.data,
            "{name}: samples differ from MR_small.dcm"
        );
    }
    // JPEG-LS needs CharLS: decoded with the feature, named and explained without it.
    let jls = d.join("MR_small_jpeg_ls_lossless.dcm");
    match read_dicom_slice(&jls) {
        Ok(s) => {
            assert!(TransferSyntax::JpegLsLossless.is_decoded());
            assert!(s.data == reference.data);
        }
        Err(e) => {
            assert!(!TransferSyntax::JpegLsLossless.is_decoded(), "{e}");
            assert!(
                matches!(e, DicomError::UnsupportedTransferSyntax { .. }),
                "{e:?}"
            );
            assert!(e.to_string().contains("--features jpeg-ls"), "{e}");
        }
    }
}

#[test]
fn lossy_jpeg_and_jpeg_2000_decode() {
    let Some(d) = test_files() else { return };
    // 12-bit JPEG Extended is beyond the pure-Rust JPEG decoder: a clear error naming it.
    for name in ["JPEG-lossy.dcm", "JPGExtended.dcm"] {
        let e = read_dicom_slice(&d.join(name)).unwrap_err();
        assert!(matches!(e, DicomError::Decode { .. }), "{name}: {e:?}");
        assert!(e.to_string().contains("JPEG Extended"), "{e}");
    }
    for (name, ts) in [
        ("JPEG2000.dcm", TransferSyntax::Jpeg2000),
        ("693_J2KI.dcm", TransferSyntax::Jpeg2000),
    ] {
        let s = read_dicom_slice(&d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let h = &s.header;
        assert_eq!(h.transfer_syntax, ts, "{name}");
        assert_eq!(s.data.len(), h.pixel_count(), "{name}");
        // Decoded samples fill the stored range, not a constant (a failed decode) and not
        // beyond Bits Stored.
        let vals: Vec<f64> = (0..s.data.len())
            .map(|i| s.data.get_f64(i).unwrap())
            .collect();
        let (lo, hi) = vals
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi > lo, "{name}: constant image");
        let top = if h.is_signed() {
            (1u64 << (h.bits_stored - 1)) as f64
        } else {
            (1u64 << h.bits_stored) as f64
        };
        assert!(
            hi < top,
            "{name}: {hi} beyond {} bits stored",
            h.bits_stored
        );
    }
}

#[test]
fn rt_dose_multi_frame_files_are_volumes() {
    let Some(d) = test_files() else { return };
    let tmp = copied(&d, &["rtdose.dcm", "rtdose_expb.dcm"], "rtdose");
    let le = read_dicom_series(&tmp.0.join("rtdose.dcm"), &DicomOptions::default()).unwrap();
    let be = read_dicom_series(&tmp.0.join("rtdose_expb.dcm"), &DicomOptions::default()).unwrap();
    assert_eq!(le.volume.dims, [10, 10, 15]);
    assert_eq!(le.slices, 15);
    assert!(
        le.volume.data == be.volume.data,
        "little and big endian differ"
    );
    // The frames are placed by the Grid Frame Offset Vector, 5 mm apart along the normal.
    let sp = le.volume.spacing();
    assert!((sp[2] - 5.0).abs() < 1e-9, "{sp:?}");
    assert_eq!(le.volume.origin, be.volume.origin);
    assert_eq!(
        read_dicom_header(&tmp.0.join("rtdose.dcm"))
            .unwrap()
            .number_of_frames,
        15
    );
}

#[test]
fn a_dicomdir_archive_with_nested_folders() {
    let Some(d) = test_files() else { return };
    let dd = d.join("dicomdirtests");
    let tmp = copied(
        &dd,
        &["DICOMDIR", "77654033", "98892001", "98892003"],
        "dicomdir",
    );
    let dicomdir = tmp.0.join("DICOMDIR");
    let by_file = list_series(&dicomdir).unwrap();
    let by_folder = list_series(&tmp.0).unwrap();
    assert_eq!(by_file, by_folder);
    assert_eq!(by_file.len(), 13, "{by_file:#?}");
    // Series Number 5 is one CT series of 5 slices, three folders down.
    let ct = read_dicom_series(&dicomdir, &DicomOptions::default().with_series("5")).unwrap();
    assert_eq!(ct.volume.dims, [16, 16, 5]);
    assert_eq!(ct.modality, "CT");
    assert!(
        ct.files
            .iter()
            .all(|f| f.starts_with(tmp.0.join("98892001")))
    );
    // Series Number 2 names five series: the UID picks one.
    let e = read_dicom_series(&dicomdir, &DicomOptions::default().with_series("2")).unwrap_err();
    assert!(matches!(e, DicomError::AmbiguousSeries { .. }), "{e:?}");
    // "Routine Brain" keeps 4 slices of a long scan: a gap, named, not a volume.
    let brain = by_file
        .iter()
        .find(|s| s.description == "Routine Brain")
        .unwrap();
    assert_eq!(brain.slices, 4);
    let e = read_dicom_series(
        &dicomdir,
        &DicomOptions::default().with_series(brain.uid.clone()),
    )
    .unwrap_err();
    assert!(matches!(e, DicomError::MissingSlices { .. }), "{e:?}");
    assert!(e.to_string().contains("77654033"), "{e}");
    // The CR images of the archive are MONOCHROME1.
    let cr = read_dicom_header(&tmp.0.join("77654033/CR1/6154")).unwrap();
    assert_eq!(cr.photometric, "MONOCHROME1");
    // A file set without images.
    let tiny = copied(&dd, &["TINY_ALPHA"], "tiny");
    let e = read_dicom_series(
        &tiny.0.join("TINY_ALPHA/DICOMDIR"),
        &DicomOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, DicomError::NoDicomFiles { .. }), "{e:?}");
}

#[test]
fn malformed_rle_is_an_error_not_a_panic() {
    let Some(d) = test_files() else { return };
    let tmp = TempDir::new("bad-rle");
    let good = std::fs::read(d.join("MR_small_RLE.dcm")).unwrap();
    // The first fragment follows the (empty) basic offset table item: its RLE header starts
    // 8 bytes after the second item tag.
    let item = [0xFE, 0xFF, 0x00, 0xE0];
    let items: Vec<usize> = good
        .windows(4)
        .enumerate()
        .filter(|(_, w)| *w == item)
        .map(|(i, _)| i)
        .collect();
    let header = items[1] + 8;
    for (what, at, value) in [
        ("segment count", 0usize, u32::MAX),
        ("segment count", 0, 16),
        ("offset", 4, u32::MAX - 3),
        ("offset", 4, 10),
    ] {
        let mut b = good.clone();
        b[header + at..header + at + 4].copy_from_slice(&value.to_le_bytes());
        let p = tmp.0.join("bad.dcm");
        std::fs::write(&p, &b).unwrap();
        let e = read_dicom_slice(&p).unwrap_err();
        assert!(
            matches!(e, DicomError::Decode { .. }),
            "{what} {value}: {e:?}"
        );
        assert!(e.to_string().contains("RLE"), "{e}");
    }
}

/// A few files of the pydicom-data package (CI: `BLOBBY_PYDICOM_DATA`).
fn data_files() -> Option<PathBuf> {
    match std::env::var_os("BLOBBY_PYDICOM_DATA") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!("BLOBBY_PYDICOM_DATA is not set: pydicom-data's files are not checked");
            None
        }
    }
}

#[test]
fn jpeg_lossless_decodes() {
    let Some(d) = data_files() else { return };
    for (name, ts, bits) in [
        ("JPEG-LL.dcm", TransferSyntax::JpegLosslessSv1, 16),
        (
            "JPGLosslessP14SV1_1s_1f_8b.dcm",
            TransferSyntax::JpegLosslessSv1,
            8,
        ),
    ] {
        let s = read_dicom_slice(&d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.header.transfer_syntax, ts, "{name}");
        assert_eq!(s.header.bits_allocated, bits, "{name}");
        let vals: Vec<f64> = (0..s.data.len())
            .map(|i| s.data.get_f64(i).unwrap())
            .collect();
        let distinct = {
            let mut v: Vec<u64> = vals.iter().map(|x| x.to_bits()).collect();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        assert!(
            distinct > 16,
            "{name}: {distinct} distinct values (a failed decode?)"
        );
    }
}

#[test]
fn one_multi_frame_mr_in_every_transfer_syntax() {
    let Some(d) = data_files() else { return };
    let reference = read_dicom_slice(&d.join("emri_small.dcm")).unwrap();
    assert_eq!(
        read_dicom_header(&d.join("emri_small.dcm"))
            .unwrap()
            .number_of_frames,
        10
    );
    for (name, ts) in [
        (
            "emri_small_big_endian.dcm",
            TransferSyntax::ExplicitVrBigEndian,
        ),
        ("emri_small_RLE.dcm", TransferSyntax::RleLossless),
        (
            "emri_small_jpeg_2k_lossless.dcm",
            TransferSyntax::Jpeg2000Lossless,
        ),
        (
            "emri_small_jpeg_ls_lossless.dcm",
            TransferSyntax::JpegLsLossless,
        ),
    ] {
        if !ts.is_decoded() {
            continue;
        }
        let s = read_dicom_slice(&d.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.header.number_of_frames, 10, "{name}");
        assert!(
            s.data == reference.data,
            "{name}: the first frame differs from emri_small.dcm"
        );
    }
    // Without Image Orientation the frames make no volume, and the message says why.
    let tmp = copied(&d, &["emri_small.dcm"], "emri");
    let e = read_dicom_series(&tmp.0.join("emri_small.dcm"), &DicomOptions::default()).unwrap_err();
    assert!(e.to_string().contains("Image Orientation"), "{e}");
}
