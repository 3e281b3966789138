//! Volume formats: every writer's output read back (NRRD, NIfTI, .npy, raw, legacy VTK,
//! .vti) with the same dimensions, the same typed data and the same world frame, and the
//! bad-input cases (each error must name the file and the problem).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use blobby::io::nifti::{
    NiftiError, NiftiVersion, NiftiWriteOptions, read_nifti, read_nifti_from, read_nifti_header,
    write_nifti, write_nifti_with,
};
use blobby::io::npy::{NpyWriteOptions, read_npy, write_npy, write_npy_with};
use blobby::io::nrrd::{
    Encoding, NrrdWriteOptions, read_nrrd, write_nrrd_detached_with, write_nrrd_with,
};
use blobby::io::raw::{RawError, RawOptions, read_raw, read_raw_from, write_raw};
use blobby::io::vtk::{
    VtiEncoding, VtiWriteOptions, read_vti, read_vtk_legacy, write_vti, write_vti_with,
    write_vtk_legacy,
};
use blobby::volume::{Endian, ScalarType, Volume, VolumeData, VolumeError};

// ---------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------

mod common;
use common::TempDir;

const DIMS: [usize; 3] = [40, 36, 32];

/// A 3D Shepp-Logan-like head phantom in int16 Hounsfield units (12-bit range -1024..3071):
/// air outside, a bone shell, brain, ventricles and small lesions; voxel (0,0,0) is -1024
/// and one voxel holds the maximum 3071.
fn phantom_values(dims: [usize; 3]) -> Vec<i16> {
    // (centre, semi-axes, rotation about z in degrees, HU added) in [-1, 1]^3.
    let ellipsoids: [([f64; 3], [f64; 3], f64, f64); 10] = [
        ([0.0, 0.0, 0.0], [0.69, 0.92, 0.81], 0.0, 2024.0), // skull: air + 2024 = 1000
        ([0.0, -0.0184, 0.0], [0.6624, 0.874, 0.78], 0.0, -960.0), // brain: 40
        ([0.22, 0.0, 0.0], [0.11, 0.31, 0.22], -18.0, -40.0), // ventricle: 0
        ([-0.22, 0.0, 0.0], [0.16, 0.41, 0.28], 18.0, -40.0),
        ([0.0, 0.35, -0.15], [0.21, 0.25, 0.41], 0.0, 30.0),
        ([0.0, 0.1, 0.25], [0.046, 0.046, 0.05], 0.0, 20.0),
        ([0.0, -0.1, 0.25], [0.046, 0.046, 0.05], 0.0, 20.0),
        ([-0.08, -0.605, 0.0], [0.046, 0.023, 0.05], 0.0, 60.0),
        ([0.0, -0.606, 0.0], [0.023, 0.023, 0.02], 0.0, 60.0),
        ([0.06, -0.605, 0.0], [0.023, 0.046, 0.02], 0.0, 2000.0), // a dense calcification
    ];
    let [nx, ny, nz] = dims;
    let mut out = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = [
                    2.0 * (i as f64 + 0.5) / nx as f64 - 1.0,
                    2.0 * (j as f64 + 0.5) / ny as f64 - 1.0,
                    2.0 * (k as f64 + 0.5) / nz as f64 - 1.0,
                ];
                let mut hu = -1024.0;
                for (c, a, deg, v) in ellipsoids {
                    let (s, co) = deg.to_radians().sin_cos();
                    let (dx, dy, dz) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
                    let (x, y) = (co * dx + s * dy, -s * dx + co * dy);
                    if (x / a[0]).powi(2) + (y / a[1]).powi(2) + (dz / a[2]).powi(2) <= 1.0 {
                        hu += v;
                    }
                }
                out.push(hu.clamp(-1024.0, 3071.0) as i16);
            }
        }
    }
    out[0] = -1024;
    let last = out.len() / 2 + 7;
    out[last] = 3071;
    out
}

/// Rounds to the nearest `f32` (NIfTI-1 stores geometry as `f32`).
fn f32r(x: f64) -> f64 {
    x as f32 as f64
}

/// Rotation by `deg` about the (normalised) axis `u`, as columns.
fn rotation(u: [f64; 3], deg: f64) -> [[f64; 3]; 3] {
    let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let [x, y, z] = u.map(|c| c / n);
    let (s, c) = deg.to_radians().sin_cos();
    let t = 1.0 - c;
    let r = [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ];
    // Column a of r is axis a.
    [0, 1, 2].map(|a| [r[0][a], r[1][a], r[2][a]])
}

const SPACING: [f64; 3] = [0.75, 0.875, 1.25];
const ORIGIN: [f64; 3] = [-15.5, 20.25, -7.125];

/// Axis-aligned phantom with non-unit spacing and a non-zero origin.
fn phantom() -> Volume {
    Volume::new(DIMS, phantom_values(DIMS))
        .unwrap()
        .with_spacing(SPACING)
        .with_origin(ORIGIN)
}

/// Phantom with an oblique frame (rotated 25 degrees about (1, 2, 3)), geometry rounded to
/// `f32` so that NIfTI-1 stores it exactly.
fn oblique() -> Volume {
    let r = rotation([1.0, 2.0, 3.0], 25.0);
    let axes = [0, 1, 2].map(|a| r[a].map(|x| f32r(x * SPACING[a])));
    phantom().with_axes(axes).with_origin(ORIGIN.map(f32r))
}

/// Phantom with a mirrored (left-handed) oblique frame: negative determinant.
fn mirrored() -> Volume {
    let r = rotation([0.0, 0.0, 1.0], 30.0);
    let sign = [1.0, 1.0, -1.0];
    let axes = [0, 1, 2].map(|a| r[a].map(|x| f32r(x * SPACING[a] * sign[a])));
    let v = phantom().with_axes(axes).with_origin([10.5, -3.25, 40.0]);
    assert!(v.determinant() < 0.0);
    v
}

/// World positions of the 8 corner voxels.
fn corners(v: &Volume) -> Vec<[f64; 3]> {
    let [nx, ny, nz] = v.dims.map(|d| (d - 1) as f64);
    let mut out = Vec::new();
    for k in [0.0, nz] {
        for j in [0.0, ny] {
            for i in [0.0, nx] {
                out.push(v.index_to_world([i, j, k]));
            }
        }
    }
    out
}

fn assert_same_frame(a: &Volume, b: &Volume, tol: f64, what: &str) {
    for (p, q) in corners(a).iter().zip(corners(b)) {
        for c in 0..3 {
            assert!(
                (p[c] - q[c]).abs() <= tol,
                "{what}: corner {p:?} vs {q:?} (tolerance {tol})"
            );
        }
    }
}

/// Same dims, same typed data (exactly), same frame within `tol`.
fn assert_round_trip(orig: &Volume, back: &Volume, tol: f64, what: &str) {
    assert_eq!(back.dims, orig.dims, "{what}: dims");
    assert_eq!(back.scalar_type(), orig.scalar_type(), "{what}: type");
    assert!(back.data == orig.data, "{what}: data differs");
    assert_same_frame(orig, back, tol, what);
}

/// The error message names the file and contains every fragment.
fn assert_err_mentions(e: &dyn std::fmt::Display, path: &Path, fragments: &[&str]) {
    let msg = e.to_string();
    let name = path.file_name().unwrap().to_string_lossy();
    assert!(msg.contains(&*name), "message does not name {name}: {msg}");
    for f in fragments {
        assert!(msg.contains(f), "message lacks '{f}': {msg}");
    }
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(bytes).unwrap();
    z.finish().unwrap()
}

/// A version 1.0 `.npy` file: the dict (padded with a newline) and `data_bytes` zeros.
fn npy_bytes(dict: &str, data_bytes: usize) -> Vec<u8> {
    let mut f = b"\x93NUMPY\x01\x00".to_vec();
    f.extend(((dict.len() + 1) as u16).to_le_bytes());
    f.extend(dict.as_bytes());
    f.push(b'\n');
    f.extend(vec![0u8; data_bytes]);
    f
}

fn every_type_volumes() -> Vec<Volume> {
    let dims = [3, 4, 5];
    let n = 60usize;
    let datas: Vec<VolumeData> = vec![
        (0..n).map(|x| (x * 4) as u8).collect::<Vec<_>>().into(),
        (0..n).map(|x| x as i8 - 30).collect::<Vec<_>>().into(),
        (0..n).map(|x| x as u16 * 1000).collect::<Vec<_>>().into(),
        (0..n).map(|x| x as i16 * -500).collect::<Vec<_>>().into(),
        (0..n)
            .map(|x| x as u32 * 70_000_000)
            .collect::<Vec<_>>()
            .into(),
        (0..n)
            .map(|x| -(x as i32) * 30_000_000)
            .collect::<Vec<_>>()
            .into(),
        (0..n)
            .map(|x| x as u64 * 300_000_000_000_000_000)
            .collect::<Vec<_>>()
            .into(),
        (0..n)
            .map(|x| (x as i64 - 30) * 300_000_000_000_000_000)
            .collect::<Vec<_>>()
            .into(),
        (0..n)
            .map(|x| x as f32 * 0.1 - 2.0)
            .collect::<Vec<_>>()
            .into(),
        (0..n)
            .map(|x| (x as f64).sqrt() * -1e300)
            .collect::<Vec<_>>()
            .into(),
    ];
    datas
        .into_iter()
        .map(|d| {
            Volume::new(dims, d)
                .unwrap()
                .with_spacing([0.5, 2.0, 0.25])
                .with_origin([1.0, -2.0, 3.5])
        })
        .collect()
}

fn nan_volume() -> Volume {
    let mut v: Vec<f32> = (0..24).map(|x| x as f32).collect();
    v[5] = f32::NAN;
    v[17] = f32::INFINITY;
    Volume::new([2, 3, 4], v)
        .unwrap()
        .with_spacing([1.0, 2.0, 3.0])
}

fn assert_nan_read_and_reported(back: &Volume, what: &str) {
    assert_eq!(back.dims, [2, 3, 4], "{what}");
    let VolumeData::F32(v) = &back.data else {
        panic!("{what}: {:?}", back.data)
    };
    assert!(v[5].is_nan() && v[17] == f32::INFINITY, "{what}");
    match back.check_finite() {
        Err(VolumeError::NonFinite { index, value }) => {
            assert_eq!(index, [1, 2, 0], "{what}");
            assert!(value.is_nan(), "{what}");
        }
        other => panic!("{what}: {other:?}"),
    }
}

/// A reader that counts the bytes taken from it.
struct Counting<R> {
    inner: R,
    taken: std::rc::Rc<std::cell::Cell<usize>>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.taken.set(self.taken.get() + n);
        Ok(n)
    }
}

// ---------------------------------------------------------------------------------------
// The phantom
// ---------------------------------------------------------------------------------------

#[test]
fn phantom_is_a_12_bit_ct_head() {
    let v = phantom();
    assert_eq!(v.dims, DIMS);
    assert_eq!(v.scalar_type(), ScalarType::I16);
    assert_eq!(v.value_range(), (-1024.0, 3071.0));
    // Air, bone, brain and ventricles are all present.
    let VolumeData::I16(d) = &v.data else {
        unreachable!()
    };
    for hu in [-1024i16, 1000, 40, 0] {
        assert!(d.contains(&hu), "{hu}");
    }
    assert!(oblique().determinant() > 0.0);
    assert!(mirrored().determinant() < 0.0);
}

// ---------------------------------------------------------------------------------------
// Round trips
// ---------------------------------------------------------------------------------------

#[test]
fn nrrd_round_trips_every_encoding_attached_and_detached() {
    let d = TempDir::new("nrrd");
    for (vn, vol) in [
        ("aligned", phantom()),
        ("oblique", oblique()),
        ("mirrored", mirrored()),
    ] {
        for enc in [
            Encoding::Raw,
            Encoding::Gzip,
            Encoding::Bzip2,
            Encoding::Ascii,
        ] {
            for endian in [Endian::Little, Endian::Big] {
                let opts = NrrdWriteOptions::new().encoding(enc).endian(endian);
                let what = format!("{vn} {} {endian:?}", enc.name());
                let p = d.path(&format!("{vn}-{}-{endian:?}.nrrd", enc.name()));
                write_nrrd_with(&p, &vol, &opts).unwrap();
                assert_round_trip(&vol, &read_nrrd(&p).unwrap(), 0.0, &what);
                let h = d.path(&format!("{vn}-{}-{endian:?}.nhdr", enc.name()));
                let data = d.path(&format!("{vn}-{}-{endian:?}.data", enc.name()));
                write_nrrd_detached_with(&h, &data, &vol, &opts).unwrap();
                assert_round_trip(
                    &vol,
                    &read_nrrd(&h).unwrap(),
                    0.0,
                    &format!("{what} detached"),
                );
            }
        }
    }
    for vol in every_type_volumes() {
        for enc in [Encoding::Gzip, Encoding::Bzip2] {
            let p = d.path("types.nrrd");
            write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(enc)).unwrap();
            assert_round_trip(&vol, &read_nrrd(&p).unwrap(), 0.0, vol.scalar_type_name());
        }
    }
}

#[test]
fn nrrd_gzip_with_byte_skip_and_hand_written_header() {
    let d = TempDir::new("nrrd-skip");
    // byte skip applies to the decompressed data.
    let mut payload = vec![0xEEu8; 5];
    payload.extend(0..8u8);
    let mut file =
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gz\nbyte skip: 5\n\n"
            .to_vec();
    file.extend(gzip(&payload));
    let p = d.write("skip.nrrd", &file);
    let v = read_nrrd(&p).unwrap();
    assert_eq!(v.data, VolumeData::U8((0..8).collect()));
}

#[test]
fn nifti_round_trips_every_layout_and_frame() {
    let d = TempDir::new("nifti");
    let layouts = ["a.nii", "b.nii.gz", "c.hdr", "d.hdr.gz"];
    let vols = [
        ("aligned", phantom()),
        ("oblique", oblique()),
        ("mirrored", mirrored()),
    ];
    for version in [NiftiVersion::One, NiftiVersion::Two] {
        for (vn, vol) in &vols {
            for name in layouts {
                for endian in [Endian::Little, Endian::Big] {
                    let p = d.path(name);
                    let what = format!("{vn} {name} {version:?} {endian:?}");
                    // sform + qform: the sform is used, exact.
                    let opts = NiftiWriteOptions::new().version(version).endian(endian);
                    write_nifti_with(&p, vol, &opts).unwrap();
                    let back = read_nifti(&p).unwrap();
                    assert_round_trip(vol, &back, 1e-6, &format!("{what} sform"));
                    assert!(!back.is_rescaled(), "{what}");
                    // qform only (the quaternion is f32 in NIfTI-1).
                    let tol = match version {
                        NiftiVersion::One => 2e-5,
                        NiftiVersion::Two => 1e-6,
                    };
                    write_nifti_with(&p, vol, &opts.clone().sform(false)).unwrap();
                    let h = read_nifti_header(&p).unwrap();
                    assert_eq!((h.sform_code, h.qform_code), (0, 1), "{what}");
                    let back = read_nifti(&p).unwrap();
                    assert_round_trip(vol, &back, tol, &format!("{what} qform"));
                    assert_eq!(back.determinant() < 0.0, vol.determinant() < 0.0, "{what}");
                }
            }
        }
    }
    // A .hdr/.img pair can be opened from either file.
    write_nifti(&d.path("e.hdr"), &phantom()).unwrap();
    assert!(d.path("e.img").is_file());
    assert_round_trip(
        &phantom(),
        &read_nifti(&d.path("e.img")).unwrap(),
        1e-6,
        "from .img",
    );
    for vol in every_type_volumes() {
        for name in ["t.nii", "t.nii.gz"] {
            let p = d.path(name);
            write_nifti_with(
                &p,
                &vol,
                &NiftiWriteOptions::new().version(NiftiVersion::Two),
            )
            .unwrap();
            assert_round_trip(
                &vol,
                &read_nifti(&p).unwrap(),
                1e-12,
                vol.scalar_type_name(),
            );
            write_nifti(&p, &vol).unwrap();
            assert_round_trip(&vol, &read_nifti(&p).unwrap(), 1e-6, vol.scalar_type_name());
        }
    }
}

#[test]
fn nifti_rescale_and_pixdim_frame() {
    let d = TempDir::new("nifti-scale");
    let raw: Vec<u16> = (0..24).map(|x| x * 100).collect();
    let vol = Volume::new([2, 3, 4], raw.clone())
        .unwrap()
        .with_spacing([0.5, 1.0, 2.0])
        .with_rescale(0.5, -1024.0);
    let p = d.path("scaled.nii");
    write_nifti(&p, &vol).unwrap();
    let back = read_nifti(&p).unwrap();
    assert_eq!(back.data, VolumeData::U16(raw));
    assert_eq!(back.rescale, [0.5, -1024.0]);
    assert_eq!(back.get(1, 0, 0), 100.0 * 0.5 - 1024.0);
    assert_eq!(back.value_range(), (-1024.0, 2300.0 * 0.5 - 1024.0));
    // Slope 0 means no scaling.
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[112..116].copy_from_slice(&0f32.to_le_bytes());
    bytes[116..120].copy_from_slice(&5f32.to_le_bytes());
    let q = d.write("slope0.nii", &bytes);
    assert!(!read_nifti(&q).unwrap().is_rescaled());
    // Neither sform nor qform: pixdim scaling, origin 0.
    let plain = Volume::new([2, 3, 4], vec![1u8; 24])
        .unwrap()
        .with_spacing([0.5, 1.0, 2.0]);
    let opts = NiftiWriteOptions::new().sform(false).qform(false);
    write_nifti_with(&p, &plain, &opts).unwrap();
    assert_round_trip(&plain, &read_nifti(&p).unwrap(), 0.0, "pixdim");
    // Sheared axes: qform alone cannot hold them.
    let sheared = plain
        .clone()
        .with_axes([[1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let e = write_nifti_with(&p, &sheared, &NiftiWriteOptions::new().sform(false)).unwrap_err();
    assert_err_mentions(&e, &p, &["not orthogonal"]);
    write_nifti(&p, &sheared).unwrap();
    let h = read_nifti_header(&p).unwrap();
    assert_eq!((h.sform_code, h.qform_code), (1, 0));
    assert_round_trip(&sheared, &read_nifti(&p).unwrap(), 0.0, "sheared sform");
}

#[test]
fn npy_round_trips_c_and_fortran_order() {
    let d = TempDir::new("npy");
    let vol = phantom();
    let plain = Volume::new(vol.dims, vol.data.clone()).unwrap();
    for fortran in [false, true] {
        for endian in [Endian::Little, Endian::Big] {
            let p = d.path("p.npy");
            let opts = NpyWriteOptions::new().fortran_order(fortran).endian(endian);
            write_npy_with(&p, &vol, &opts).unwrap();
            let back = read_npy(&p).unwrap();
            let what = format!("fortran {fortran} {endian:?}");
            if fortran {
                // .npy has no geometry: unit spacing, origin 0.
                assert_round_trip(&plain, &back, 0.0, &what);
            } else {
                // Stored z fastest, with the frame that puts array axis a on world axis a:
                // every voxel at the same world point with the same value.
                let [nx, ny, nz] = vol.dims;
                assert_eq!(back.dims, [nz, ny, nx], "{what}");
                assert_eq!(back.axes, blobby::io::npy::C_ORDER_AXES, "{what}");
                for (i, j, k) in [(0, 0, 0), (3, 5, 7), (nx - 1, ny - 1, nz - 1), (1, 30, 2)] {
                    let a = plain.data.get_f64(i + nx * (j + ny * k));
                    let b = back.data.get_f64(k + nz * (j + ny * i));
                    assert_eq!(a, b, "{what}: voxel ({i}, {j}, {k})");
                    let w = back.index_to_world([k as f64, j as f64, i as f64]);
                    assert_eq!(w, plain.index_to_world([i as f64, j as f64, k as f64]));
                }
            }
        }
    }
    // The header says what NumPy would see: shape (nx, ny, nz) in either order.
    write_npy(&d.path("c.npy"), &vol).unwrap();
    let bytes = std::fs::read(d.path("c.npy")).unwrap();
    let text = String::from_utf8_lossy(&bytes[..128]);
    assert!(text.contains("'shape': (40, 36, 32)"), "{text}");
    assert!(text.contains("'descr': '<i2'"), "{text}");
    write_npy_with(
        &d.path("f.npy"),
        &vol,
        &NpyWriteOptions::new().fortran_order(true),
    )
    .unwrap();
    let bytes = std::fs::read(d.path("f.npy")).unwrap();
    let text = String::from_utf8_lossy(&bytes[..128]);
    assert!(text.contains("'shape': (40, 36, 32)"), "{text}");
    assert!(text.contains("'fortran_order': True"), "{text}");
    // Hand-written version 2.0 and 3.0 headers, '>f8', C order.
    for major in [2u8, 3] {
        let dict = "{'descr': '>f8', 'fortran_order': False, 'shape': (2, 1, 3), }\n";
        let mut f = b"\x93NUMPY".to_vec();
        f.extend([major, 0]);
        f.extend((dict.len() as u32).to_le_bytes());
        f.extend(dict.as_bytes());
        for x in 0..6 {
            f.extend((x as f64 * 1.5).to_be_bytes());
        }
        let p = d.write("v2.npy", &f);
        let v = read_npy(&p).unwrap();
        assert_eq!(v.dims, [3, 1, 2]);
        // Stored as it is: array[1, 0, 2] is element 5, storage voxel (2, 0, 1), placed at
        // world (1, 0, 2) as NumPy indexes it.
        assert_eq!(v.get(2, 0, 1), 7.5);
        assert_eq!(v.index_to_world([2.0, 0.0, 1.0]), [1.0, 0.0, 2.0]);
    }
    for vol in every_type_volumes() {
        let p = d.path("t.npy");
        write_npy(&p, &vol).unwrap();
        let plain = Volume::new(vol.dims, vol.data.clone()).unwrap();
        assert_round_trip(&plain, &read_npy(&p).unwrap(), 0.0, vol.scalar_type_name());
    }
}

#[test]
fn raw_round_trips_with_options() {
    let d = TempDir::new("raw");
    let vol = oblique();
    for endian in [Endian::Little, Endian::Big] {
        let p = d.path("p.raw");
        write_raw(&p, &vol, endian).unwrap();
        let opts = RawOptions::new(DIMS)
            .dtype_name("i16")
            .unwrap()
            .endian(endian)
            .axes(vol.axes)
            .origin(vol.origin);
        assert_round_trip(
            &vol,
            &read_raw(&p, &opts).unwrap(),
            0.0,
            &format!("{endian:?}"),
        );
        // With a header to skip.
        let mut bytes = vec![7u8; 100];
        bytes.extend(std::fs::read(&p).unwrap());
        let q = d.write("h.raw", &bytes);
        let back = read_raw(&q, &opts.clone().header_bytes(100)).unwrap();
        assert_round_trip(&vol, &back, 0.0, "header bytes");
        let back = read_raw_from(&bytes[..], &q, &opts.clone().header_bytes(100)).unwrap();
        assert_round_trip(&vol, &back, 0.0, "stream");
    }
    let opts = RawOptions::new([2, 2, 2])
        .dtype(ScalarType::U16)
        .spacing([1.0, 2.0, 3.0]);
    let p = d.write("t.raw", &[1u8; 17]);
    let e = read_raw(&p, &opts).unwrap_err();
    assert!(matches!(e, RawError::Trailing { .. }), "{e}");
    assert_err_mentions(&e, &p, &["17 bytes", "exactly 16", "wrong dimensions"]);
    assert!(
        !e.to_string().contains("allow_trailing"),
        "a library name in a message: {e}"
    );
    let v = read_raw(&p, &opts.clone().allow_trailing(true)).unwrap();
    assert_eq!(v.data, VolumeData::U16(vec![0x0101; 8]));
    assert_eq!(v.spacing(), [1.0, 2.0, 3.0]);
    for vol in every_type_volumes() {
        let p = d.path("types.raw");
        write_raw(&p, &vol, Endian::Big).unwrap();
        let opts = RawOptions::new(vol.dims)
            .dtype(vol.scalar_type())
            .endian(Endian::Big)
            .axes(vol.axes)
            .origin(vol.origin);
        assert_round_trip(
            &vol,
            &read_raw(&p, &opts).unwrap(),
            0.0,
            vol.scalar_type_name(),
        );
    }
}

#[test]
fn legacy_vtk_round_trips_axis_aligned() {
    let d = TempDir::new("vtk");
    let vol = phantom();
    let p = d.path("p.vtk");
    write_vtk_legacy(&p, &vol).unwrap();
    assert_round_trip(&vol, &read_vtk_legacy(&p).unwrap(), 0.0, "binary");
    // Negative spacing (a mirrored but axis-aligned frame) is representable.
    let flipped = vol.clone().with_spacing([-0.75, 0.875, 1.25]);
    write_vtk_legacy(&p, &flipped).unwrap();
    assert_round_trip(&flipped, &read_vtk_legacy(&p).unwrap(), 0.0, "flipped");
    // An oblique frame is not.
    let e = write_vtk_legacy(&p, &oblique()).unwrap_err();
    assert_err_mentions(&e, &p, &["no direction", ".vti"]);
    // ASCII, written by hand, keywords in another order and case, CRLF line ends.
    let VolumeData::I16(vals) = &vol.data else {
        unreachable!()
    };
    let mut text = format!(
        "# vtk DataFile Version 2.0\r\nphantom\r\nASCII\r\ndataset structured_points\r\n\
         ORIGIN {} {} {}\r\nASPECT_RATIO {} {} {}\r\nDIMENSIONS 40 36 32\r\n\r\n\
         POINT_DATA {}\r\nSCALARS hu short 1\r\nLOOKUP_TABLE default\r\n",
        ORIGIN[0],
        ORIGIN[1],
        ORIGIN[2],
        SPACING[0],
        SPACING[1],
        SPACING[2],
        vals.len()
    );
    for row in vals.chunks(9) {
        let line: Vec<String> = row.iter().map(i16::to_string).collect();
        text.push_str(&line.join(" "));
        text.push_str("\r\n");
    }
    text.push_str("VECTORS ignored float\r\n");
    let p = d.write("a.vtk", text.as_bytes());
    assert_round_trip(&vol, &read_vtk_legacy(&p).unwrap(), 0.0, "ascii");
    for vol in every_type_volumes() {
        let p = d.path("t.vtk");
        write_vtk_legacy(&p, &vol).unwrap();
        assert_round_trip(
            &vol,
            &read_vtk_legacy(&p).unwrap(),
            0.0,
            vol.scalar_type_name(),
        );
    }
}

#[test]
fn vti_round_trips_every_encoding() {
    let d = TempDir::new("vti");
    let encodings = [
        VtiEncoding::AppendedRaw,
        VtiEncoding::AppendedBase64,
        VtiEncoding::InlineBase64,
        VtiEncoding::Ascii,
    ];
    for (vn, vol) in [
        ("aligned", phantom()),
        ("oblique", oblique()),
        ("mirrored", mirrored()),
    ] {
        for enc in encodings {
            for zlib in [false, true] {
                for (h64, endian) in [(true, Endian::Little), (false, Endian::Big)] {
                    let opts = VtiWriteOptions::new()
                        .encoding(enc)
                        .zlib(zlib)
                        .header_uint64(h64)
                        .endian(endian)
                        .block_size(10_000);
                    let p = d.path("p.vti");
                    write_vti_with(&p, &vol, &opts).unwrap();
                    let what = format!("{vn} {enc:?} zlib {zlib} uint64 {h64} {endian:?}");
                    assert_round_trip(&vol, &read_vti(&p).unwrap(), 1e-9, &what);
                }
            }
        }
    }
    for vol in every_type_volumes() {
        let p = d.path("t.vti");
        write_vti(&p, &vol).unwrap();
        assert_round_trip(&vol, &read_vti(&p).unwrap(), 0.0, vol.scalar_type_name());
    }
}

#[test]
fn vti_hand_written_extent_offset_and_named_array() {
    let d = TempDir::new("vti-hand");
    // The extent starts at (1, 2, 0); the Scalars attribute picks the second array; the
    // first array is appended after it in the file.
    let data: Vec<u8> = (0..8).collect();
    let mut appended = Vec::new();
    appended.extend(4u32.to_le_bytes());
    appended.extend([9u8, 9, 9, 9]);
    appended.extend(8u32.to_le_bytes());
    appended.extend(&data);
    let mut f = br#"<?xml version="1.0"?>
<VTKFile type="ImageData" version="0.1" byte_order="LittleEndian">
  <ImageData WholeExtent="1 2 2 3 0 1" Origin="10 20 30" Spacing="2 3 4">
    <Piece Extent="1 2 2 3 0 1">
      <PointData Scalars="density">
        <DataArray type="UInt8" Name="other" format="appended" offset="0"/>
        <DataArray type="UInt8" Name="density" format="appended" offset="8"/>
      </PointData>
    </Piece>
  </ImageData>
  <AppendedData encoding="raw">
   _"#
    .to_vec();
    f.extend(&appended);
    f.extend(b"\n  </AppendedData>\n</VTKFile>\n");
    let p = d.write("hand.vti", &f);
    let v = read_vti(&p).unwrap();
    assert_eq!(v.dims, [2, 2, 2]);
    assert_eq!(v.data, VolumeData::U8(data));
    assert_eq!(v.origin, [12.0, 26.0, 30.0]);
    assert_eq!(v.index_to_world([1.0, 1.0, 1.0]), [14.0, 29.0, 34.0]);
}

#[test]
fn nan_and_inf_voxels_are_read_and_reported() {
    let d = TempDir::new("nan");
    let vol = nan_volume();
    let p = d.path("n.nrrd");
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(Encoding::Gzip)).unwrap();
    assert_nan_read_and_reported(&read_nrrd(&p).unwrap(), "nrrd");
    let p = d.path("n.nii.gz");
    write_nifti(&p, &vol).unwrap();
    assert_nan_read_and_reported(&read_nifti(&p).unwrap(), "nifti");
    let p = d.path("n.npy");
    write_npy(&p, &vol).unwrap();
    assert_nan_read_and_reported(&read_npy(&p).unwrap(), "npy");
    let p = d.path("n.raw");
    write_raw(&p, &vol, Endian::Little).unwrap();
    let opts = RawOptions::new([2, 3, 4]).dtype(ScalarType::F32);
    assert_nan_read_and_reported(&read_raw(&p, &opts).unwrap(), "raw");
    let p = d.path("n.vtk");
    write_vtk_legacy(&p, &vol).unwrap();
    assert_nan_read_and_reported(&read_vtk_legacy(&p).unwrap(), "vtk");
    for enc in [VtiEncoding::AppendedRaw, VtiEncoding::Ascii] {
        let p = d.path("n.vti");
        write_vti_with(&p, &vol, &VtiWriteOptions::new().encoding(enc)).unwrap();
        assert_nan_read_and_reported(&read_vti(&p).unwrap(), "vti");
    }
}

// ---------------------------------------------------------------------------------------
// Bad input
// ---------------------------------------------------------------------------------------

/// Every reader, by name, for the "every format" error tests.
fn read_any(p: &Path) -> Result<Volume, String> {
    let name = p.file_name().unwrap().to_string_lossy().to_string();
    if name.ends_with(".nrrd") {
        read_nrrd(p).map_err(|e| e.to_string())
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        read_nifti(p).map_err(|e| e.to_string())
    } else if name.ends_with(".npy") {
        read_npy(p).map_err(|e| e.to_string())
    } else if name.ends_with(".raw") {
        read_raw(p, &RawOptions::new(DIMS).dtype(ScalarType::I16)).map_err(|e| e.to_string())
    } else if name.ends_with(".vtk") {
        read_vtk_legacy(p).map_err(|e| e.to_string())
    } else if name.ends_with(".vti") {
        read_vti(p).map_err(|e| e.to_string())
    } else {
        panic!("{name}")
    }
}

fn assert_read_fails(p: &Path, fragments: &[&str]) {
    let e = read_any(p).expect_err(&p.display().to_string());
    assert_err_mentions(&e, p, fragments);
}

#[test]
fn empty_files_fail_everywhere() {
    let d = TempDir::new("empty");
    for (name, frag) in [
        ("e.nrrd", "empty"),
        ("e.nii", "empty"),
        ("e.nii.gz", "empty"),
        ("e.npy", "empty"),
        ("e.raw", "truncated"),
        ("e.vtk", "empty"),
        ("e.vti", "empty"),
    ] {
        let p = d.write(name, b"");
        assert_read_fails(&p, &[frag]);
    }
}

#[test]
fn garbage_magic_fails_everywhere() {
    let d = TempDir::new("magic");
    let junk = [b'Z'; 600];
    for (name, frag) in [
        ("g.nrrd", "not a NRRD file"),
        ("g.nii", "not a NIfTI file"),
        ("g.npy", "not a .npy file"),
        ("g.vtk", "not a legacy VTK file"),
        ("g.vti", "not a VTK XML file"),
    ] {
        let p = d.write(name, &junk);
        assert_read_fails(&p, &[frag]);
    }
    // Right sizeof_hdr, wrong magic.
    let p = d.path("m.nii");
    write_nifti(&p, &Volume::new([1, 1, 1], vec![0u8]).unwrap()).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b[344..348].copy_from_slice(b"ABC\0");
    let p = d.write("m.nii", &b);
    assert_read_fails(&p, &["bad magic \"ABC\\0\""]);
    let p = d.write("m.vti", b"<?xml version=\"1.0\"?>\n<html><body/></html>");
    assert_read_fails(&p, &["<html>", "not <VTKFile>"]);
    let p = d.write("u.vti", b"<VTKFile type=\"UnstructuredGrid\"></VTKFile>");
    assert_read_fails(&p, &["UnstructuredGrid", "only ImageData"]);
    let p = d.write(
        "u.vtk",
        b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\n",
    );
    assert_read_fails(&p, &["POLYDATA", "only STRUCTURED_POINTS"]);
}

/// Writes the phantom in every format, cuts `cut` bytes off the end and reads it back.
#[test]
fn truncated_data_fails_everywhere() {
    let d = TempDir::new("trunc");
    let vol = phantom();
    let cut = |p: &Path, n: usize| {
        let b = std::fs::read(p).unwrap();
        std::fs::write(p, &b[..b.len() - n]).unwrap();
    };
    let p = d.path("t.nrrd");
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new()).unwrap();
    cut(&p, 10);
    assert_read_fails(&p, &["truncated", "needs 92160 bytes", "found 92150"]);
    for enc in [Encoding::Gzip, Encoding::Bzip2] {
        let p = d.path("t.nrrd");
        write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(enc)).unwrap();
        cut(&p, std::fs::metadata(&p).unwrap().len() as usize / 2);
        assert_read_fails(&p, &["truncated"]);
    }
    let p = d.path("t.nii");
    write_nifti(&p, &vol).unwrap();
    cut(&p, 2);
    assert_read_fails(&p, &["truncated", "40x36x32 int16", "vox_offset 352"]);
    let p = d.path("t.nii.gz");
    write_nifti(&p, &vol).unwrap();
    cut(&p, std::fs::metadata(&p).unwrap().len() as usize / 2);
    assert_read_fails(&p, &["truncated", "40x36x32 int16"]);
    let p = d.path("t.npy");
    write_npy(&p, &vol).unwrap();
    cut(&p, 1);
    assert_read_fails(&p, &["truncated", "(40, 36, 32)"]);
    let p = d.path("t.raw");
    write_raw(&p, &vol, Endian::Little).unwrap();
    cut(&p, 1);
    assert_read_fails(&p, &["truncated", "needs 92160 bytes", "found 92159"]);
    let p = d.path("t.vtk");
    write_vtk_legacy(&p, &vol).unwrap();
    cut(&p, 3); // the final newline and two data bytes
    assert_read_fails(&p, &["truncated", "40x36x32 int16"]);
    for (enc, zlib, frag) in [
        (VtiEncoding::AppendedRaw, false, "truncated"),
        (VtiEncoding::AppendedRaw, true, "truncated zlib data"),
        (VtiEncoding::InlineBase64, false, "truncated"),
        (VtiEncoding::Ascii, false, "values"),
    ] {
        let p = d.path("t.vti");
        write_vti_with(&p, &vol, &VtiWriteOptions::new().encoding(enc).zlib(zlib)).unwrap();
        // Cut inside the data, keeping the closing tags so only the data is short.
        let b = std::fs::read(&p).unwrap();
        let tail = if enc == VtiEncoding::AppendedRaw {
            b"\n  </AppendedData>\n</VTKFile>\n".len()
        } else {
            b.len() - b.windows(12).position(|w| w == b"</DataArray>").unwrap()
        };
        let keep = b.len() - tail - 100;
        let mut t = b[..keep].to_vec();
        t.extend_from_slice(&b[b.len() - tail..]);
        std::fs::write(&p, &t).unwrap();
        assert_read_fails(&p, &[frag]);
    }
}

#[test]
fn contradictory_headers_fail() {
    let d = TempDir::new("contra");
    let vol = Volume::new([4, 4, 4], vec![1i16; 64]).unwrap();
    // NIfTI dims vs file size, both ways.
    let p = d.path("c.nii");
    write_nifti(&p, &vol).unwrap();
    let good = std::fs::read(&p).unwrap();
    let mut b = good.clone();
    b[42..44].copy_from_slice(&5i16.to_le_bytes()); // dim[1] = 5
    let p = d.write("c5.nii", &b);
    assert_read_fails(
        &p,
        &["truncated", "5x4x4 int16", "need 512 bytes", "found 480"],
    );
    b[42..44].copy_from_slice(&3i16.to_le_bytes()); // dim[1] = 3
    let p = d.write("c3.nii", &b);
    assert_read_fails(&p, &["3x4x4 int16", "contradict the file size"]);
    // bitpix vs datatype.
    let mut b = good.clone();
    b[72..74].copy_from_slice(&8i16.to_le_bytes());
    let p = d.write("bitpix.nii", &b);
    assert_read_fails(&p, &["bitpix is 8", "16 bits"]);
    // Unsupported datatype and 4D series.
    let mut b = good.clone();
    b[70..72].copy_from_slice(&32i16.to_le_bytes());
    let p = d.write("complex.nii", &b);
    assert_read_fails(&p, &["datatype 32 (complex64)"]);
    let mut b = good.clone();
    b[40..42].copy_from_slice(&4i16.to_le_bytes());
    b[48..50].copy_from_slice(&2i16.to_le_bytes());
    let p = d.write("4d.nii", &b);
    assert_read_fails(&p, &["dim[0] is 4", "one time point"]);
    let mut b = good.clone();
    b[40..42].copy_from_slice(&4i16.to_le_bytes());
    b[48..50].copy_from_slice(&1i16.to_le_bytes());
    let p = d.write("4d1.nii", &b);
    assert_eq!(read_nifti(&p).unwrap().dims, [4, 4, 4]);
    // vti extent vs array length.
    let p = d.path("c.vti");
    for enc in [
        VtiEncoding::AppendedRaw,
        VtiEncoding::InlineBase64,
        VtiEncoding::Ascii,
    ] {
        for zlib in [false, true] {
            write_vti_with(&p, &vol, &VtiWriteOptions::new().encoding(enc).zlib(zlib)).unwrap();
            // WholeExtent and the Piece extent say 5 voxels along x, the array holds 4.
            let mut b = std::fs::read(&p).unwrap();
            let pat = b"Extent=\"0 3 ";
            let hits: Vec<usize> = (0..b.len() - pat.len())
                .filter(|&i| &b[i..i + pat.len()] == pat)
                .collect();
            assert_eq!(hits.len(), 2);
            for i in hits {
                b[i + pat.len() - 2] = b'4';
            }
            let q = d.write("c5.vti", &b);
            let frag = if enc == VtiEncoding::Ascii {
                "holds 64 values but the WholeExtent needs 80"
            } else if zlib {
                "the zlib blocks hold 128 bytes but the WholeExtent needs 160"
            } else {
                "holds 128 bytes but the WholeExtent needs 160"
            };
            assert_read_fails(&q, &[frag]);
        }
    }
    // Legacy VTK: POINT_DATA vs DIMENSIONS.
    let p = d.write(
        "c.vtk",
        b"# vtk DataFile Version 3.0\nt\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 2 2 2\nPOINT_DATA 9\n",
    );
    assert_read_fails(&p, &["line 6", "POINT_DATA 9 contradicts DIMENSIONS 2x2x2"]);
    // .npy shape vs file size.
    let p = d.path("c.npy");
    write_npy(&p, &vol).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b.push(0);
    let p = d.write("c.npy", &b);
    assert_read_fails(&p, &["129 data bytes", "(4, 4, 4)", "exactly 128"]);
    let p = d.write(
        "bad.npy",
        &npy_bytes(
            "{'descr': '<c8', 'fortran_order': False, 'shape': (1,1,1)}",
            8,
        ),
    );
    assert_read_fails(&p, &["dtype '<c8'"]);
    let p = d.write(
        "2d.npy",
        &npy_bytes(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1)}",
            4,
        ),
    );
    assert_read_fails(&p, &["2 dimensions"]);
}

#[test]
fn absurd_declared_sizes_fail_fast() {
    let d = TempDir::new("absurd");
    let start = Instant::now();
    // NRRD raw and gzip: 16 GB declared in a tiny file.
    let p = d.write(
        "a.nrrd",
        b"NRRD0004\ntype: short\ndimension: 3\nsizes: 2000 2000 2000\nendian: little\nencoding: raw\n\n1234",
    );
    assert_read_fails(&p, &["truncated", "needs 16000000000 bytes"]);
    let mut f = b"NRRD0004\ntype: short\ndimension: 3\nsizes: 2000 2000 2000\nendian: little\nencoding: gzip\n\n".to_vec();
    f.extend(gzip(&[0u8; 1000]));
    let p = d.write("g.nrrd", &f);
    assert_read_fails(&p, &["declares 16000000000 bytes", "1032:1"]);
    // NIfTI, plain and gzipped.
    let tiny = Volume::new([1, 1, 1], vec![0i16]).unwrap();
    let p = d.path("a.nii");
    write_nifti(&p, &tiny).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    for a in 0..3 {
        b[42 + 2 * a..44 + 2 * a].copy_from_slice(&10000i16.to_le_bytes());
    }
    let p = d.write("a.nii", &b);
    assert_read_fails(&p, &["truncated", "10000x10000x10000 int16"]);
    let p = d.write("a.nii.gz", &gzip(&b));
    assert_read_fails(&p, &["gzip", "1032:1"]);
    for a in 0..3 {
        b[42 + 2 * a..44 + 2 * a].copy_from_slice(&30000i16.to_le_bytes());
    }
    let p = d.write("b.nii", &b);
    assert_read_fails(&p, &["30000x30000x30000", "2^40"]);
    // .npy, legacy VTK, vti.
    let p = d.write(
        "a.npy",
        &npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (9000, 9000, 9000)}",
            8,
        ),
    );
    assert_read_fails(&p, &["truncated"]);
    let p = d.write(
        "a.vtk",
        b"# vtk DataFile Version 3.0\nt\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 5000 5000 5000\nPOINT_DATA 125000000000\nSCALARS s double\nLOOKUP_TABLE default\n\x00\x00",
    );
    assert_read_fails(&p, &["truncated", "5000x5000x5000 float64"]);
    let p = d.write(
        "a.vti",
        br#"<VTKFile type="ImageData" header_type="UInt64" compressor="vtkZLibDataCompressor"><ImageData WholeExtent="0 4999 0 4999 0 4999"><Piece><PointData><DataArray type="Float64" format="appended" offset="0"/></PointData></Piece></ImageData><AppendedData encoding="raw">_AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA</AppendedData></VTKFile>"#,
    );
    assert_read_fails(&p, &[]);
    let p = d.write(
        "b.vti",
        br#"<VTKFile type="ImageData"><ImageData WholeExtent="0 99999999 0 99999999 0 99999999"><Piece/></ImageData></VTKFile>"#,
    );
    assert_read_fails(&p, &["2^40"]);
    // Raw options.
    let p = d.write("a.raw", b"1234");
    let e = read_raw(
        &p,
        &RawOptions::new([5000, 5000, 5000]).dtype(ScalarType::F64),
    )
    .unwrap_err();
    assert_err_mentions(&e, &p, &["truncated", "needs 1000000000000 bytes"]);
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn corrupt_gzip_streams_fail() {
    let d = TempDir::new("corrupt");
    let vol = phantom();
    // Mid-stream damage: always an error naming the file (which one depends on how the
    // damaged stream decodes: a deflate error, a wrong length or a bad checksum).
    let corrupt_middle = |p: &Path| {
        let mut b = std::fs::read(p).unwrap();
        let n = b.len();
        for x in &mut b[n / 2..n / 2 + 40] {
            *x ^= 0x5A;
        }
        std::fs::write(p, &b).unwrap();
    };
    // A reserved deflate block type (BTYPE = 11) in the first block: always corrupt.
    let corrupt_block_type = |p: &Path| {
        let mut b = std::fs::read(p).unwrap();
        let gz = b.windows(3).position(|w| w == [0x1f, 0x8b, 0x08]).unwrap();
        b[gz + 10] |= 0b110;
        std::fs::write(p, &b).unwrap();
    };
    let p = d.path("c.nii.gz");
    write_nifti(&p, &vol).unwrap();
    corrupt_block_type(&p);
    assert_read_fails(&p, &["corrupt gzip data"]);
    write_nifti(&p, &vol).unwrap();
    corrupt_middle(&p);
    assert_read_fails(&p, &[]);
    let p = d.path("c.nrrd");
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(Encoding::Gzip)).unwrap();
    corrupt_block_type(&p);
    assert_read_fails(&p, &["corrupt gzip data"]);
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(Encoding::Gzip)).unwrap();
    corrupt_middle(&p);
    assert_read_fails(&p, &[]);
    // bzip2: a damaged block magic right after the stream header.
    let p = d.path("b.nrrd");
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(Encoding::Bzip2)).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    let bz = b.windows(3).position(|w| w == b"BZh").unwrap();
    b[bz + 4] ^= 0xFF;
    std::fs::write(&p, &b).unwrap();
    assert_read_fails(&p, &["corrupt bzip2 data"]);
    write_nrrd_with(&p, &vol, &NrrdWriteOptions::new().encoding(Encoding::Bzip2)).unwrap();
    corrupt_middle(&p);
    assert_read_fails(&p, &[]);
    let p = d.path("c.vti");
    write_vti_with(&p, &vol, &VtiWriteOptions::new().zlib(true)).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    let n = b.len();
    for x in &mut b[n - 2000..n - 1960] {
        *x ^= 0x5A;
    }
    std::fs::write(&p, &b).unwrap();
    assert_read_fails(&p, &["corrupt zlib data"]);
    // A bad gzip CRC after otherwise complete data.
    let raw = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n\n";
    let mut f = raw.to_vec();
    let mut z = gzip(&[1u8; 8]);
    let n = z.len();
    z[n - 8] ^= 0xFF; // CRC32
    f.extend(z);
    let p = d.write("crc.nrrd", &f);
    assert_read_fails(&p, &["corrupt gzip data"]);
}

#[test]
fn gzip_bombs_stop_at_the_declared_size() {
    let d = TempDir::new("bomb");
    // 64 MiB of zeros behind a header that declares 64 bytes.
    let zeros = vec![0u8; 1 << 20];
    let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    for _ in 0..64 {
        z.write_all(&zeros).unwrap();
    }
    let bomb = z.finish().unwrap();
    let mut f = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n\n".to_vec();
    f.extend(&bomb);
    let p = d.write("bomb.nrrd", &f);
    let start = Instant::now();
    assert_read_fails(
        &p,
        &["decompressed data is larger than the declared 4x4x4 uint8"],
    );
    // Detached.
    let h = d.write(
        "bomb.nhdr",
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\ndata file: bomb.gz\n",
    );
    d.write("bomb.gz", &bomb);
    let e = read_nrrd(&h).unwrap_err();
    assert_err_mentions(
        &e,
        Path::new("bomb.gz"),
        &["larger than the declared 4x4x4 uint8"],
    );
    // NIfTI: header + 64 declared bytes, then the zeros, all in one gzip stream.
    let tiny = Volume::new([4, 4, 4], vec![0u8; 64]).unwrap();
    let p = d.path("bomb.nii");
    write_nifti(&p, &tiny).unwrap();
    let header = std::fs::read(&p).unwrap();
    let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(&header).unwrap();
    for _ in 0..64 {
        z.write_all(&zeros).unwrap();
    }
    let nii_bomb = z.finish().unwrap();
    let p = d.write("bomb.nii.gz", &nii_bomb);
    assert_read_fails(
        &p,
        &["decompressed data is larger than the declared 4x4x4 uint8"],
    );
    // Through the stream reader: only a small prefix of the compressed bytes is consumed.
    let taken = std::rc::Rc::new(std::cell::Cell::new(0));
    let r = Counting {
        inner: &nii_bomb[..],
        taken: taken.clone(),
    };
    let e = read_nifti_from(r, Path::new("stream.nii.gz")).unwrap_err();
    assert!(matches!(e, NiftiError::Compressed { .. }), "{e}");
    assert!(
        taken.get() < nii_bomb.len() / 4,
        "consumed {} of {} compressed bytes",
        taken.get(),
        nii_bomb.len()
    );
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn wrong_vox_offset_fails() {
    let d = TempDir::new("vox");
    let vol = Volume::new([2, 2, 2], vec![3u8; 8]).unwrap();
    let p = d.path("v.nii");
    write_nifti(&p, &vol).unwrap();
    let good = std::fs::read(&p).unwrap();
    for (value, frags) in [
        (
            100.0f32,
            &["vox_offset 100 is inside the header", ">= 352"][..],
        ),
        (348.0, &["vox_offset 348", ">= 352"][..]),
        (
            352.5,
            &["vox_offset 352.5 is not a non-negative integer"][..],
        ),
        (-16.0, &["vox_offset -16"][..]),
        (f32::NAN, &["vox_offset NaN"][..]),
        (
            4096.0,
            &["vox_offset 4096 is beyond the end of the 360-byte file"][..],
        ),
        (
            356.0,
            &["truncated", "vox_offset 356", "need 364 bytes", "found 360"][..],
        ),
    ] {
        let mut b = good.clone();
        b[108..112].copy_from_slice(&value.to_le_bytes());
        let p = d.write("v.nii", &b);
        assert_read_fails(&p, frags);
        let p = d.write("v.nii.gz", &gzip(&b));
        if value == 4096.0 {
            assert_read_fails(&p, &["vox_offset 4096 is beyond the end"]);
        } else if value == 356.0 {
            assert_read_fails(&p, &["truncated"]);
        } else {
            assert_read_fails(&p, frags);
        }
    }
    // NIfTI-2: 540 + 4.
    write_nifti_with(
        &p,
        &vol,
        &NiftiWriteOptions::new().version(NiftiVersion::Two),
    )
    .unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b[168..176].copy_from_slice(&540i64.to_le_bytes());
    let p = d.write("v2.nii", &b);
    assert_read_fails(&p, &["vox_offset 540", ">= 544"]);
}

#[test]
fn non_utf8_header_text_fails() {
    let d = TempDir::new("utf8");
    let p = d.write(
        "u.nrrd",
        b"NRRD0004\ntype: uchar\ndimension: 3\ncontent: caf\xe9\nsizes: 1 1 1\nencoding: raw\n\n1",
    );
    assert_read_fails(&p, &["line 4", "not valid UTF-8"]);
    let p = d.write(
        "u.vtk",
        b"# vtk DataFile Version 3.0\ntitle\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 1 1 1 \xff\nPOINT_DATA 1\n",
    );
    assert_read_fails(&p, &["line 5", "not valid UTF-8"]);
    let p = d.write(
        "u.vti",
        b"<VTKFile type=\"ImageData\"><ImageData WholeExtent=\"0 0 0 0 0 0\" Origin=\"0 0 \xff\"/></VTKFile>",
    );
    assert_read_fails(&p, &["not valid UTF-8"]);
    // A non-UTF-8 legacy title is only a title.
    let mut f = b"# vtk DataFile Version 3.0\nt\xe9te\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 1 1 1\nPOINT_DATA 1\nSCALARS s unsigned_char\nLOOKUP_TABLE default\n".to_vec();
    f.push(42);
    let p = d.write("t.vtk", &f);
    assert_eq!(read_vtk_legacy(&p).unwrap().get(0, 0, 0), 42.0);
}

#[test]
fn writers_refuse_what_the_format_cannot_store() {
    let d = TempDir::new("refuse");
    let scaled = phantom().with_rescale(2.0, 1.0);
    let p = d.path("s.nrrd");
    let e = write_nrrd_with(&p, &scaled, &NrrdWriteOptions::new()).unwrap_err();
    assert_err_mentions(&e, &p, &["rescale"]);
    let p = d.path("s.npy");
    assert_err_mentions(&write_npy(&p, &scaled).unwrap_err(), &p, &["rescale"]);
    let p = d.path("s.raw");
    assert_err_mentions(
        &write_raw(&p, &scaled, Endian::Little).unwrap_err(),
        &p,
        &["rescale"],
    );
    let p = d.path("s.vti");
    assert_err_mentions(&write_vti(&p, &scaled).unwrap_err(), &p, &["rescale"]);
    let p = d.path("s.img");
    assert_err_mentions(&write_nifti(&p, &phantom()).unwrap_err(), &p, &[".nii"]);
    let big = Volume::new([40000, 1, 1], vec![0u8; 40000]).unwrap();
    let p = d.path("big.nii");
    assert_err_mentions(&write_nifti(&p, &big).unwrap_err(), &p, &["NIfTI-2"]);
    write_nifti_with(
        &p,
        &big,
        &NiftiWriteOptions::new().version(NiftiVersion::Two),
    )
    .unwrap();
    assert_eq!(read_nifti(&p).unwrap().dims, [40000, 1, 1]);
}

/// Random damage (byte changes, cuts, insertions) to valid files of every format: the
/// readers return errors or volumes, never panic.
#[test]
fn damaged_files_never_panic() {
    let d = TempDir::new("damage");
    let vol = Volume::new(
        [5, 4, 3],
        (0..60).map(|x| x as i16 * 37 - 900).collect::<Vec<_>>(),
    )
    .unwrap()
    .with_spacing([0.5, 1.0, 2.0])
    .with_origin([1.0, 2.0, 3.0]);
    let mut files: Vec<PathBuf> = Vec::new();
    let mut add = |name: &str, f: &dyn Fn(&Path)| {
        let p = d.path(name);
        f(&p);
        files.push(p);
    };
    for enc in [
        Encoding::Raw,
        Encoding::Gzip,
        Encoding::Bzip2,
        Encoding::Ascii,
    ] {
        add(&format!("{}.nrrd", enc.name()), &|p| {
            write_nrrd_with(p, &vol, &NrrdWriteOptions::new().encoding(enc)).unwrap()
        });
    }
    add("a.nii", &|p| write_nifti(p, &vol).unwrap());
    add("b.nii.gz", &|p| write_nifti(p, &vol).unwrap());
    add("c2.nii", &|p| {
        write_nifti_with(
            p,
            &vol,
            &NiftiWriteOptions::new().version(NiftiVersion::Two),
        )
        .unwrap()
    });
    add("d.npy", &|p| write_npy(p, &vol).unwrap());
    add("e.vtk", &|p| write_vtk_legacy(p, &vol).unwrap());
    for (i, enc) in [
        VtiEncoding::AppendedRaw,
        VtiEncoding::AppendedBase64,
        VtiEncoding::InlineBase64,
        VtiEncoding::Ascii,
    ]
    .into_iter()
    .enumerate()
    {
        for zlib in [false, true] {
            add(&format!("f{i}{zlib}.vti"), &|p| {
                write_vti_with(p, &vol, &VtiWriteOptions::new().encoding(enc).zlib(zlib)).unwrap()
            });
        }
    }
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut rand = move |n: usize| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed % n.max(1) as u64) as usize
    };
    for p in &files {
        let back = read_any(p).unwrap();
        assert!(back.data == vol.data, "{}", p.display());
        let good = std::fs::read(p).unwrap();
        let damaged = d.path(&format!("x-{}", p.file_name().unwrap().to_string_lossy()));
        for _ in 0..150 {
            let mut b = good.clone();
            match rand(4) {
                0 => b.truncate(rand(b.len())),
                1 => {
                    let at = rand(b.len());
                    let junk: Vec<u8> = (0..1 + rand(8)).map(|_| rand(256) as u8).collect();
                    b.splice(at..at, junk);
                }
                _ => {
                    // Damage the first 600 bytes (the headers) more often than the rest.
                    for _ in 0..1 + rand(3) {
                        let at = if rand(2) == 0 {
                            rand(b.len().min(600))
                        } else {
                            rand(b.len())
                        };
                        b[at] = match rand(3) {
                            0 => rand(256) as u8,
                            1 => b"0123456789 -.e\n"[rand(15)],
                            _ => b[at] ^ (1 << rand(8)),
                        };
                    }
                }
            }
            std::fs::write(&damaged, &b).unwrap();
            let _ = read_any(&damaged);
        }
    }
}
