//! One head phantom written in every volume format blobby reads (NRRD raw, gzip, bzip2 and
//! detached; NIfTI .nii, .nii.gz and .hdr/.img; a DICOM series; .npy in C and Fortran order;
//! raw; legacy VTK; .vti) gives the same skin and bone meshes at the same world coordinates,
//! through the one dispatch `blobby::io::read_volume`.

mod common;

use blobby::extract::{ExtractOptions, NormalMode, VolumeOptions, extract_volume};
use blobby::io::dicom::TransferSyntax;
use blobby::io::nrrd::{Encoding, NrrdWriteOptions};
use blobby::io::raw::RawOptions;
use blobby::io::{VolumeReadOptions, read_volume};
use blobby::mesh::{Mesh, validate};
use blobby::phantom::{BONE_HU, SKIN_HU, head_phantom};
use blobby::volume::{Endian, Volume};
use std::path::{Path, PathBuf};

fn meshes(vol: &Volume) -> Vec<Mesh> {
    let opts = VolumeOptions {
        extract: ExtractOptions {
            normals: NormalMode::None,
            ..Default::default()
        },
        close: true,
        ..Default::default()
    };
    [SKIN_HU, BONE_HU]
        .iter()
        .map(|&iso| extract_volume(vol, iso, &opts).unwrap())
        .collect()
}

fn same(a: &Mesh, b: &Mesh, what: &str) {
    assert_eq!(a.triangles, b.triangles, "{what}: triangles differ");
    assert_eq!(a.positions.len(), b.positions.len(), "{what}");
    let worst = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| (0..3).map(|i| (p[i] - q[i]).abs()).fold(0.0f32, f32::max))
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-3, "{what}: positions differ by up to {worst} mm");
}

/// Writes `vol` in every format; returns (what, path, read options).
fn write_all(dir: &Path, vol: &Volume) -> Vec<(&'static str, PathBuf, VolumeReadOptions)> {
    let mut out = Vec::new();
    let none = VolumeReadOptions::default;
    let p = dir.join("head.nrrd");
    blobby::io::nrrd::write_nrrd(&p, vol).unwrap();
    out.push(("NRRD raw", p, none()));
    for (what, enc, name) in [
        ("NRRD gzip", Encoding::Gzip, "head-gz.nrrd"),
        ("NRRD bzip2", Encoding::Bzip2, "head-bz2.nrrd"),
    ] {
        let p = dir.join(name);
        blobby::io::nrrd::write_nrrd_with(&p, vol, &NrrdWriteOptions::new().encoding(enc)).unwrap();
        out.push((what, p, none()));
    }
    let p = dir.join("head.nhdr");
    blobby::io::nrrd::write_nrrd_detached(&p, &dir.join("head-data.raw"), vol).unwrap();
    out.push(("NRRD detached", p, none()));
    for (what, name) in [
        ("NIfTI .nii", "head.nii"),
        ("NIfTI .nii.gz", "head.nii.gz"),
        ("NIfTI .hdr/.img", "head.hdr"),
    ] {
        let p = dir.join(name);
        blobby::io::nifti::write_nifti(&p, vol).unwrap();
        out.push((what, p, none()));
    }
    let p = dir.join("dicom");
    std::fs::create_dir_all(&p).unwrap();
    blobby::io::dicom::write_dicom_series(
        &p,
        vol,
        "1.2.826.0.1.3680043.2.1125.1",
        "head phantom",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    out.push(("DICOM series", p, none()));
    let p = dir.join("head.npy");
    blobby::io::npy::write_npy(&p, vol).unwrap();
    out.push(("npy C order", p, none()));
    let p = dir.join("head-f.npy");
    blobby::io::npy::write_npy_with(
        &p,
        vol,
        &blobby::io::npy::NpyWriteOptions::new().fortran_order(true),
    )
    .unwrap();
    out.push(("npy Fortran order", p, none()));
    let p = dir.join("head.raw");
    blobby::io::raw::write_raw(&p, vol, Endian::Big).unwrap();
    let sp = vol.spacing();
    let raw = RawOptions::new(vol.dims)
        .dtype(vol.scalar_type())
        .endian(Endian::Big)
        .spacing(sp)
        .origin(vol.origin);
    out.push((
        "raw",
        p,
        VolumeReadOptions {
            raw: Some(raw),
            ..Default::default()
        },
    ));
    let p = dir.join("head.vtk");
    blobby::io::vtk::write_vtk_legacy(&p, vol).unwrap();
    out.push(("VTK legacy", p, none()));
    let p = dir.join("head.vti");
    blobby::io::vtk::write_vti_with(&p, vol, &blobby::io::vtk::VtiWriteOptions::new().zlib(true))
        .unwrap();
    out.push(("VTK .vti", p, none()));
    out
}

#[test]
fn every_format_gives_the_same_meshes_in_the_same_place() {
    let tmp = common::TempDir::new("scan-all");
    let dir = tmp.0.as_path();
    let vol = head_phantom([40, 44, 36], [0.9, 0.8, 1.1]).with_origin([-12.0, 30.5, 100.25]);
    let reference = meshes(&vol);
    for m in &reference {
        let r = validate(m);
        assert!(r.is_closed_manifold() && r.volume > 0.0, "{r}");
    }
    let files = write_all(dir, &vol);
    assert_eq!(files.len(), 13);
    for (what, path, ro) in files {
        let f = read_volume(&path, &ro).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(f.volume.dims, vol.dims, "{what}");
        let mut v = f.volume;
        if f.format == blobby::io::VolumeFormat::Npy {
            // .npy holds samples only: the frame is the user's to give.
            v = v.with_axes(vol.axes).with_origin(vol.origin);
        }
        let got = meshes(&v);
        for (a, b) in reference.iter().zip(&got) {
            same(a, b, what);
        }
    }
}

#[test]
fn oblique_and_mirrored_frames_place_the_mesh_and_keep_it_outward() {
    let tmp = common::TempDir::new("scan-frames");
    let dir = tmp.0.as_path();
    let base = head_phantom([36, 40, 32], [1.0, 1.0, 1.0]);
    let (c, s) = (0.6f64, 0.8f64);
    let frames: [(&str, [[f64; 3]; 3]); 3] = [
        (
            "oblique",
            [
                [0.9 * c, 0.9 * s, 0.0],
                [-0.8 * s, 0.8 * c, 0.0],
                [0.0, 0.0, 1.1],
            ],
        ),
        (
            "mirrored x",
            [[-0.9, 0.0, 0.0], [0.0, 0.8, 0.0], [0.0, 0.0, 1.1]],
        ),
        (
            "mirrored oblique",
            [
                [0.9 * c, 0.9 * s, 0.0],
                [-0.8 * s, 0.8 * c, 0.0],
                [0.0, 0.0, -1.1],
            ],
        ),
    ];
    for (what, axes) in frames {
        let vol = base.clone().with_axes(axes).with_origin([5.0, -7.0, 40.0]);
        // The centre of the phantom, in world coordinates.
        let mid = [0, 1, 2].map(|a| (vol.dims[a] - 1) as f64 / 2.0);
        let centre = vol.index_to_world(mid);
        for (fmt, path) in [
            ("NRRD", dir.join("f.nrrd")),
            ("NIfTI", dir.join("f.nii.gz")),
        ] {
            match fmt {
                "NRRD" => blobby::io::nrrd::write_nrrd(&path, &vol).unwrap(),
                _ => blobby::io::nifti::write_nifti(&path, &vol).unwrap(),
            }
            let f = read_volume(&path, &VolumeReadOptions::default()).unwrap();
            let skin = &meshes(&f.volume)[0];
            let r = validate(skin);
            assert!(r.is_closed_manifold(), "{what} {fmt}: {r}");
            assert!(
                r.volume > 0.0,
                "{what} {fmt}: triangles face inward after the mirror"
            );
            // The skin is symmetric about the phantom's centre along its own axes: the
            // vertex centroid sits at the world centre.
            let n = skin.positions.len() as f64;
            let mut g = [0.0f64; 3];
            for p in &skin.positions {
                for a in 0..3 {
                    g[a] += p[a] as f64 / n;
                }
            }
            for a in 0..3 {
                assert!(
                    (g[a] - centre[a]).abs() < 0.5,
                    "{what} {fmt}: centroid {g:?} vs {centre:?}"
                );
            }
        }
    }
}
