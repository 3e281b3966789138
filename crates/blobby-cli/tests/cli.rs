//! The `blobby` binary end to end: exit codes, messages, no partial output, determinism.

mod common;

use common::*;
use std::path::Path;

#[test]
fn bad_scenes_exit_2_with_a_located_message() {
    let d = tmpdir("bad-scenes");
    let ball = |body: &str| {
        format!("[[group]]\nkernel = \"blender\"\nthreshold = 0.6\n[[group.element]]\n{body}\n")
    };
    let cases: Vec<(String, Vec<&str>)> = vec![
        ("[[group]\nthreshold = 0.6\n".into(), vec!["bad.toml:1:"]),
        (
            ball("type = \"blob\"\ncenter = [0, 0, 0]"),
            vec!["bad.toml:5:", "blob"],
        ),
        (
            ball("type = \"ball\"\nradius = -1.0"),
            vec!["bad.toml:6:", "radius"],
        ),
        (
            ball("type = \"ball\"\nradius = nan"),
            vec!["bad.toml:6:", "radius"],
        ),
        (
            ball("type = \"ball\"\nstiffness = 11.0"),
            vec!["bad.toml:6:", "stiffness"],
        ),
        (
            ball("type = \"cube\"\nsize = [1.0, 0.0, 1.0]"),
            vec!["bad.toml:6:", "size"],
        ),
        (
            ball("type = \"ball\"\ncolour = 3"),
            vec!["bad.toml:6:", "colour"],
        ),
    ];
    for (text, needles) in cases {
        let p = write(&d, "bad.toml", text.as_bytes());
        expect_bad_input(&d, &["mesh", &p], &needles);
    }
}

#[test]
fn absurd_resolution_is_refused_before_allocating() {
    let d = tmpdir("absurd");
    let scene = examples().join("blobs.toml");
    let s = scene.to_str().unwrap();
    expect_bad_input(
        &d,
        &["mesh", s, "--resolution", "1000000000"],
        &["resolution"],
    );
    expect_bad_input(&d, &["mesh", s, "--cell-size", "1e-9"], &["would need"]);
    expect_bad_input(&d, &["mesh", s, "--cell-size", "-1"], &["cell-size"]);
}

#[test]
fn bad_volumes_exit_2() {
    let d = tmpdir("bad-volumes");
    // Truncated: 4x4x4 float needs 256 bytes.
    let mut t =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 4 4 4\nencoding: raw\nendian: little\n\n"
            .to_vec();
    t.extend(vec![0u8; 100]);
    let p = write(&d, "trunc.nrrd", &t);
    expect_bad_input(
        &d,
        &["mesh", "--volume", &p, "--iso", "0.5"],
        &["trunc.nrrd", "truncated"],
    );
    // NaN voxel.
    let mut t =
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: little\n\n"
            .to_vec();
    for i in 0..8 {
        let v = if i == 5 { f32::NAN } else { i as f32 };
        t.extend(v.to_le_bytes());
    }
    let p = write(&d, "nan.nrrd", &t);
    expect_bad_input(&d, &["mesh", "--volume", &p, "--iso", "0.5"], &["nan.nrrd"]);
    let p = write(&d, "empty.nrrd", b"");
    expect_bad_input(
        &d,
        &["mesh", "--volume", &p, "--iso", "0.5"],
        &["empty.nrrd"],
    );
}

#[test]
fn bad_flags_exit_2() {
    let d = tmpdir("flags");
    let scene = examples().join("blobs.toml");
    let s = scene.to_str().unwrap();
    expect_bad_input(&d, &["mesh", s, "--method", "mc99"], &["mc99"]);
    expect_bad_input(&d, &["mesh", s, "--threads", "0"], &["threads"]);
    let r = blobby(&["mesh", s, "-o", d.join("x.xyz").to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(!d.join("x.xyz").exists());
    let r = blobby(&[
        "mesh",
        "missing.toml",
        "-o",
        d.join("x.ply").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("missing.toml"));
}

#[test]
fn one_and_two_threads_give_the_same_bytes() {
    let d = tmpdir("threads");
    let scene = examples().join("blobs.toml");
    let s = scene.to_str().unwrap();
    let mut outputs = Vec::new();
    for (threads, ext) in [("1", "ply"), ("2", "ply"), ("1", "glb"), ("2", "glb")] {
        let out = d.join(format!("t{threads}.{ext}"));
        let r = blobby(&[
            "mesh",
            s,
            "-o",
            out.to_str().unwrap(),
            "--threads",
            threads,
            "--quiet",
        ]);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        outputs.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(outputs[0], outputs[1]);
    assert_eq!(outputs[2], outputs[3]);
}

/// The `--timings` object a run printed on stderr, and its line.
fn timings(r: &std::process::Output) -> (serde_json::Value, String) {
    let line = stderr(r)
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_default()
        .to_owned();
    let t = serde_json::from_str(&line).expect("timings JSON");
    (t, line)
}

#[test]
fn mesh_then_info_reports_a_closed_manifold() {
    let d = tmpdir("info");
    let scene = examples().join("blobs.toml");
    let out = d.join("blobs.obj");
    let r = blobby(&[
        "mesh",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--timings",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let (t, _) = timings(&r);
    assert!(t["extract"].as_f64().is_some());
    let r = blobby(&["info", out.to_str().unwrap(), "--json"]);
    assert_eq!(r.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["boundary_edges"], 0);
    assert_eq!(v["non_manifold_edges"], 0);
    assert!(v["components"].as_array().is_some_and(|c| !c.is_empty()));
}

#[test]
fn volume_is_meshed_in_world_coordinates() {
    let d = tmpdir("volume");
    // A ball of radius 6 voxels in a 24^3 int16 volume, spacing 0.5, origin (10, 20, 30),
    // written with a mirrored x axis: the mesh must sit there, closed and outward.
    let n = 24usize;
    let mut hdr = format!(
        "NRRD0004\ntype: short\ndimension: 3\nsizes: {n} {n} {n}\nspace: 3D-right-handed\nspace directions: (-0.5,0,0) (0,0.5,0) (0,0,0.5)\nspace origin: (10,20,30)\nencoding: raw\nendian: little\n\n"
    )
    .into_bytes();
    let c = (n as f32 - 1.0) / 2.0;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f32 - c).powi(2) + (j as f32 - c).powi(2) + (k as f32 - c).powi(2))
                    .sqrt();
                hdr.extend(((1000.0 * (6.0 - r)) as i16).to_le_bytes());
            }
        }
    }
    let p = write(&d, "ball.nrrd", &hdr);
    let out = d.join("ball.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        &p,
        "--iso",
        "0",
        "-o",
        out.to_str().unwrap(),
        "--timings",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    // A volume is meshed in row passes: their two passes are timed, and no brick stage.
    let (t, line) = timings(&r);
    for key in ["count_cpu", "write_cpu", "normals"] {
        assert!(t[key].as_f64().is_some(), "{key} in {line}");
    }
    for key in ["sample_cpu", "polygonize_cpu", "merge"] {
        assert!(t.get(key).is_none(), "{key} in {line}");
    }
    let mesh = blobby::io::read_mesh(&out).unwrap();
    let rep = blobby::mesh::validate(&mesh);
    assert!(rep.is_closed_manifold(), "{rep}");
    // Radius 6 voxels = 3 world units; volume positive (outward) after the mirror.
    let vol = 4.0 / 3.0 * std::f64::consts::PI * 27.0;
    assert!(
        (rep.volume - vol).abs() / vol < 0.03,
        "volume {}",
        rep.volume
    );
    let bb = rep.bbox.unwrap();
    let centre = [10.0 - 0.5 * c, 20.0 + 0.5 * c, 30.0 + 0.5 * c];
    for a in 0..3 {
        let mid = (bb.min[a] + bb.max[a]) / 2.0;
        assert!(
            (mid - centre[a]).abs() < 0.05,
            "axis {a}: centre {mid} vs {}",
            centre[a]
        );
    }
    // Cut by the boundary: an iso level the corner voxels exceed, with and without --close.
    let r = blobby(&[
        "mesh",
        "--volume",
        &p,
        "--iso",
        "-20000",
        "-o",
        out.to_str().unwrap(),
        "--close",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let rep = blobby::mesh::validate(&blobby::io::read_mesh(&out).unwrap());
    assert!(rep.is_closed_manifold(), "{rep}");
}

#[test]
fn surfaces_reaching_the_grid_edge_mesh_with_a_warning() {
    let d = tmpdir("edge");
    // A plane clipped by explicit bounds at 8 cells per axis (a multiple of the brick size).
    let scene = write(
        &d,
        "plane.toml",
        b"[mesh]\ncell_size = 0.5\nbounds = { min = [-1.5, -1.5, -1.5], max = [1.5, 1.5, 1.5] }\n\n[[shape]]\ntype = \"plane\"\nnormal = [0, 0, 1]\noffset = 0.1\n",
    );
    let out = d.join("plane.ply");
    let r = blobby(&["mesh", &scene, "-o", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(stderr(&r).contains("edge"), "{}", stderr(&r));
    let rep = blobby::mesh::validate(&blobby::io::read_mesh(&out).unwrap());
    assert!(
        rep.is_manifold() && rep.is_oriented() && rep.boundary_edges > 0,
        "{rep}"
    );
    // A 9x9x9 volume whose surface leaves it, without --close.
    let mut t = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 9 9 9\nencoding: raw\n\n".to_vec();
    for _k in 0..9 {
        for _j in 0..9 {
            for i in 0..9u8 {
                t.push(i);
            }
        }
    }
    let p = write(&d, "ramp.nrrd", &t);
    let r = blobby(&[
        "mesh",
        "--volume",
        &p,
        "--iso",
        "3.5",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let rep = blobby::mesh::validate(&blobby::io::read_mesh(&out).unwrap());
    assert!(rep.is_manifold() && rep.boundary_edges > 0, "{rep}");
    let r = blobby(&[
        "mesh",
        "--volume",
        &p,
        "--iso",
        "3.5",
        "--close",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let rep = blobby::mesh::validate(&blobby::io::read_mesh(&out).unwrap());
    assert!(rep.is_closed_manifold(), "{rep}");
}

#[test]
fn skin_and_bone_from_one_scan() {
    let d = tmpdir("skin-bone");
    let vol = blobby::phantom::head_phantom([48, 56, 44], [0.9, 0.8, 1.1]);
    let p = d.join("head.nrrd");
    blobby::io::nrrd::write_nrrd(&p, &vol).unwrap();
    let ps = p.to_str().unwrap();
    // Two iso levels into one glTF file with two named meshes.
    let glb = d.join("head.glb");
    let r = blobby(&[
        "mesh",
        "--volume",
        ps,
        "--iso",
        "skin=-500,bone=300",
        "-o",
        glb.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let bytes = std::fs::read(&glb).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(
        text.contains("\"skin\"") && text.contains("\"bone\""),
        "mesh names in the glTF JSON"
    );
    // ... and into one PLY per level, each closed.
    let ply = d.join("head.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        ps,
        "--iso",
        "-500",
        "--iso",
        "300",
        "-o",
        ply.to_str().unwrap(),
        "--close",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let skin = blobby::io::read_mesh(&d.join("head.iso_m500.ply")).unwrap();
    let bone = blobby::io::read_mesh(&d.join("head.iso_300.ply")).unwrap();
    let (rs, rb) = (blobby::mesh::validate(&skin), blobby::mesh::validate(&bone));
    assert!(
        rs.is_closed_manifold() && rb.is_closed_manifold(),
        "{rs}\n{rb}"
    );
    assert_eq!(rs.component_count(), 1, "{rs}");
    assert!(rb.volume < rs.volume);
    // Post-processing keeps the mesh closed.
    let out = d.join("bone.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        ps,
        "--iso",
        "300",
        "-o",
        out.to_str().unwrap(),
        "--smooth",
        "0.8",
        "--step",
        "1",
        "--roi",
        "2,2,2,46,54,42",
        "--keep-largest",
        "--mesh-smooth",
        "5",
        "--decimate",
        "3000",
        "--close",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let m = blobby::io::read_mesh(&out).unwrap();
    let rep = blobby::mesh::validate(&m);
    assert!(rep.is_closed_manifold(), "{rep}");
    assert!(m.triangles.len() <= 3300, "{}", m.triangles.len());
    // info on the volume suggests levels.
    let r = blobby(&["info", ps, "--json"]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["dims"], serde_json::json!([48, 56, 44]));
    assert_eq!(v["scalar_type"], "int16");
    let t = v["otsu_two_levels"].as_array().unwrap();
    assert!(
        t[0].as_f64().unwrap() > -1000.0 && t[0].as_f64().unwrap() < 40.0,
        "{v}"
    );
    let r = blobby(&["info", ps]);
    assert!(String::from_utf8_lossy(&r.stdout).contains("Otsu"));
}

#[test]
fn bad_scans_exit_2_with_the_file_named() {
    use blobby::io::dicom::TransferSyntax;
    use blobby::io::nrrd::{Encoding, NrrdWriteOptions};
    let d = tmpdir("bad-scans");
    let vol = blobby::phantom::head_phantom([12, 14, 10], [1.0, 1.0, 1.0]);
    let iso = ["--iso", "0"];
    let run = |p: &Path, needles: &[&str]| {
        let mut args = vec!["mesh", "--volume", p.to_str().unwrap()];
        args.extend(iso);
        expect_bad_input(&d, &args, needles);
    };
    // Truncated NIfTI, wrong vox_offset, empty file.
    let nii = d.join("trunc.nii");
    blobby::io::nifti::write_nifti(&nii, &vol).unwrap();
    let mut b = std::fs::read(&nii).unwrap();
    let full = b.clone();
    b.truncate(b.len() - 100);
    std::fs::write(&nii, &b).unwrap();
    run(&nii, &["trunc.nii"]);
    let mut b = full.clone();
    b[108..112].copy_from_slice(&100_000f32.to_le_bytes());
    let off = d.join("offset.nii");
    std::fs::write(&off, &b).unwrap();
    run(&off, &["offset.nii", "vox_offset"]);
    let empty = d.join("empty.nii");
    std::fs::write(&empty, b"").unwrap();
    run(&empty, &["empty.nii"]);
    // Corrupt gzip stream.
    let gz = d.join("corrupt.nii.gz");
    blobby::io::nifti::write_nifti(&gz, &vol).unwrap();
    let mut b = std::fs::read(&gz).unwrap();
    let mid = b.len() / 2;
    for x in &mut b[mid..mid + 16] {
        *x ^= 0x5a;
    }
    std::fs::write(&gz, &b).unwrap();
    run(&gz, &["corrupt.nii.gz"]);
    // A gzip bomb: a large compressed volume whose header declares 2x2x2.
    let zeros = blobby::volume::Volume::new([128, 128, 128], vec![0u8; 128 * 128 * 128]).unwrap();
    let bomb = d.join("bomb.nrrd");
    blobby::io::nrrd::write_nrrd_with(
        &bomb,
        &zeros,
        &NrrdWriteOptions::new().encoding(Encoding::Gzip),
    )
    .unwrap();
    let text = std::fs::read(&bomb).unwrap();
    let s = String::from_utf8_lossy(&text).into_owned();
    let at = s.find("sizes: 128 128 128").unwrap();
    let mut b = text.clone();
    b.splice(at..at + 18, b"sizes: 2 2 2".iter().copied());
    std::fs::write(&bomb, &b).unwrap();
    run(&bomb, &["bomb.nrrd", "larger than"]);
    // Absurd declared sizes; a non-UTF-8 header.
    let absurd = write(&d, "absurd.nrrd", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 100000 100000 100000\nendian: little\nencoding: raw\n\n\0\0");
    run(Path::new(&absurd), &["absurd.nrrd"]);
    let latin = write(
        &d,
        "latin1.nrrd",
        b"NRRD0004\n# caf\xe9\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n12345678",
    );
    run(Path::new(&latin), &["latin1.nrrd", "UTF-8"]);
    // Infinite voxels.
    let mut v = vec![0f32; 64];
    v[9] = f32::INFINITY;
    let inf = d.join("inf.npy");
    blobby::io::npy::write_npy(&inf, &blobby::volume::Volume::new([4, 4, 4], v).unwrap()).unwrap();
    run(&inf, &["inf.npy"]);
    // DICOM: two series in one directory; a missing slice.
    let dir = d.join("mixed");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::create_dir_all(dir.join("a")).unwrap();
    blobby::io::dicom::write_dicom_series(
        &dir.join("a"),
        &vol,
        "1.2.3.4.1",
        "first",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    std::fs::create_dir_all(dir.join("b")).unwrap();
    blobby::io::dicom::write_dicom_series(
        &dir.join("b"),
        &vol,
        "1.2.3.4.2",
        "second",
        TransferSyntax::ImplicitVrLittleEndian,
    )
    .unwrap();
    for sub in ["a", "b"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap().flatten() {
            std::fs::rename(
                e.path(),
                dir.join(format!("{sub}-{}", e.file_name().to_string_lossy())),
            )
            .unwrap();
        }
        std::fs::remove_dir(dir.join(sub)).unwrap();
    }
    run(&dir, &["mixed", "1.2.3.4.1", "1.2.3.4.2"]);
    let gap = d.join("gap");
    std::fs::create_dir_all(&gap).unwrap();
    let files = blobby::io::dicom::write_dicom_series(
        &gap,
        &vol,
        "1.2.3.4.3",
        "gap",
        TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    std::fs::remove_file(&files[4]).unwrap();
    run(&gap, &["gap", "missing"]);
    // info lists both series; selecting one of them works.
    let r = blobby(&["info", dir.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let text = String::from_utf8_lossy(&r.stdout).into_owned();
    assert!(
        text.contains("2 DICOM series") && text.contains("second"),
        "{text}"
    );
    let r = blobby(&["info", dir.to_str().unwrap(), "--series", "1.2.3.4.1"]);
    assert!(
        String::from_utf8_lossy(&r.stdout).contains("first"),
        "{}",
        stderr(&r)
    );
    let out = d.join("ok.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        dir.to_str().unwrap(),
        "--iso",
        "300",
        "--series",
        "1.2.3.4.2",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
}

#[test]
fn volume_flags_are_checked_not_ignored() {
    let d = tmpdir("vol-flags");
    let vol = blobby::phantom::head_phantom([16, 18, 14], [1.0, 1.0, 1.0]);
    // Raw samples under any extension, read because --dims says so.
    let bin = d.join("scan.bin");
    blobby::io::raw::write_raw(&bin, &vol, blobby::volume::Endian::Big).unwrap();
    let out = d.join("raw.ply");
    let b = bin.to_str().unwrap();
    let r = blobby(&[
        "mesh",
        "--volume",
        b,
        "--dims",
        "16,18,14",
        "--dtype",
        "i16",
        "--endian",
        "big",
        "--iso",
        "300",
        "--close",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(blobby::mesh::validate(&blobby::io::read_mesh(&out).unwrap()).is_closed_manifold());
    let nrrd = d.join("v.nrrd");
    blobby::io::nrrd::write_nrrd(&nrrd, &vol).unwrap();
    let n = nrrd.to_str().unwrap();
    expect_bad_input(
        &d,
        &["mesh", "--volume", n, "--iso", "300", "--iso", "3e2"],
        &["twice"],
    );
    expect_bad_input(
        &d,
        &["mesh", "--volume", n, "--iso", "300", "--series", "2"],
        &["DICOM folder"],
    );
    expect_bad_input(
        &d,
        &["mesh", "--volume", n, "--iso", "300", "--endian", "big"],
        &["--dims"],
    );
    expect_bad_input(
        &d,
        &["mesh", "--volume", n, "--iso", "300", "--dims", "1,2"],
        &["--dims"],
    );
    let scene = examples().join("blobs.toml");
    expect_bad_input(
        &d,
        &["mesh", scene.to_str().unwrap(), "--inside", "below"],
        &["--volume only"],
    );
    expect_bad_input(
        &d,
        &[
            "mesh",
            "--volume",
            n,
            "--iso",
            "300",
            "--sampling",
            "bricks",
        ],
        &["--sampling", "scenes only"],
    );
    let sc = scene.to_str().unwrap();
    expect_bad_input(
        &d,
        &["mesh", sc, "--sampling", "dense", "--normals", "grid"],
        &["grid differences", "brick"],
    );
    // Both samplings of a scene: the same closed mesh.
    let meshes: Vec<_> = ["bricks", "dense", "auto"]
        .iter()
        .map(|s| {
            let out = d.join(format!("sampled-{s}.ply"));
            let r = blobby(&["mesh", sc, "--sampling", s, "-o", out.to_str().unwrap()]);
            assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
            blobby::io::read_mesh(&out).unwrap()
        })
        .collect();
    for m in &meshes {
        assert!(blobby::mesh::validate(m).is_closed_manifold());
        assert_eq!(m.triangles.len(), meshes[0].triangles.len());
        assert_eq!(m.positions.len(), meshes[0].positions.len());
    }
    // Values beyond 32-bit floats are refused rather than meshed into NaN.
    let mut v = vec![0f64; 27];
    v[13] = 1e300;
    let big = d.join("big.npy");
    blobby::io::npy::write_npy(&big, &blobby::volume::Volume::new([3, 3, 3], v).unwrap()).unwrap();
    expect_bad_input(
        &d,
        &["mesh", "--volume", big.to_str().unwrap(), "--iso", "0.5"],
        &["big.npy", "32-bit"],
    );
    // Several levels to separate files, and no staging files left behind.
    let out = d.join("multi.stl");
    let r = blobby(&[
        "mesh",
        "--volume",
        n,
        "--iso",
        "-500",
        "--iso",
        "300",
        "--close",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("iso_m500") && stderr(&r).contains("iso_300"),
        "{}",
        stderr(&r)
    );
    let names: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.contains(&"multi.iso_m500.stl".to_owned())
            && names.contains(&"multi.iso_300.stl".to_owned()),
        "{names:?}"
    );
    assert!(!names.iter().any(|n| n.contains(".part-")), "{names:?}");
}

#[test]
fn every_method_meshes_every_example_and_a_scan_closed() {
    let d = tmpdir("methods");
    // A ball of radius 5 voxels in a 20^3 float volume with a mirrored x axis.
    let n = 20usize;
    let mut vol = format!(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: {n} {n} {n}\nspace: 3D-right-handed\nspace directions: (-0.5,0,0) (0,0.5,0) (0,0,0.5)\nspace origin: (10,20,30)\nencoding: raw\nendian: little\n\n"
    )
    .into_bytes();
    let c = (n as f32 - 1.0) / 2.0;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f32 - c).powi(2) + (j as f32 - c).powi(2) + (k as f32 - c).powi(2))
                    .sqrt();
                vol.extend((5.0 - r).to_le_bytes());
            }
        }
    }
    let scan = write(&d, "ball.nrrd", &vol);
    let mut inputs: Vec<Vec<String>> = std::fs::read_dir(examples())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            vec![
                p.to_str().unwrap().to_owned(),
                "--resolution".into(),
                "48".into(),
            ]
        })
        .collect();
    inputs.sort();
    inputs.push(vec!["--volume".into(), scan, "--iso".into(), "0".into()]);
    for method in [
        "mc33",
        "mc",
        "mt6",
        "mt5",
        "rmt",
        "surface-nets",
        "dc",
        "continuation",
        "octree",
    ] {
        for input in &inputs {
            let out = d.join("m.ply");
            let mut args: Vec<&str> = vec!["mesh"];
            args.extend(input.iter().map(|s| s.as_str()));
            args.extend(["--method", method, "-o", out.to_str().unwrap(), "--quiet"]);
            let r = blobby(&args);
            assert_eq!(
                r.status.code(),
                Some(0),
                "{method} {input:?}: {}",
                stderr(&r)
            );
            let r = blobby(&["info", out.to_str().unwrap(), "--json"]);
            let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
            let what = format!("{method} on {input:?}");
            assert_eq!(v["boundary_edges"], 0, "{what}");
            assert_eq!(v["non_manifold_edges"], 0, "{what}");
            assert!(v["volume"].as_f64().is_some_and(|x| x > 0.0), "{what}: {v}");
        }
    }
    // Bad input to a method: a name it does not know, a resolution too fine, refinement
    // past its limit or of a volume.
    expect_bad_input(&d, &["mesh", &inputs[0][0], "--method", "mt4"], &["mt4"]);
    expect_bad_input(
        &d,
        &["mesh", &inputs[0][0], "--refine", "17"],
        &["--refine"],
    );
    expect_bad_input(
        &d,
        &[
            "mesh",
            &inputs[0][0],
            "--method",
            "octree",
            "--resolution",
            "5000",
        ],
        &["octree", "depth 13", "limit of 12"],
    );
    // An unbounded scene, refused alike by every method.
    let plane = write(
        &d,
        "plane.toml",
        b"[[shape]]\ntype = \"plane\"\nnormal = [0, 0, 1]\n",
    );
    for method in ["mc33", "mt5", "dc", "continuation", "octree"] {
        expect_bad_input(&d, &["mesh", &plane, "--method", method], &["bounds"]);
    }
    let scan_args = &inputs.last().unwrap()[..];
    let mut refine_scan: Vec<&str> = vec!["mesh"];
    refine_scan.extend(scan_args.iter().map(|s| s.as_str()));
    refine_scan.extend(["--refine", "3"]);
    expect_bad_input(&d, &refine_scan, &["--refine", "scenes only"]);
    expect_bad_input(
        &d,
        &[
            "mesh",
            &inputs[0][0],
            "--method",
            "dc",
            "--resolution",
            "1000000000",
        ],
        &["resolution"],
    );
}

#[test]
fn compare_measures_every_method_against_a_fine_reference() {
    let scene = examples().join("csg.toml");
    let r = blobby(&[
        "compare",
        scene.to_str().unwrap(),
        "--resolution",
        "32",
        "--repeat",
        "1",
        "--json",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let rows = v["methods"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "mc33",
            "mc",
            "mt6",
            "mt5",
            "rmt",
            "surface-nets",
            "dc",
            "continuation",
            "octree"
        ]
    );
    for m in rows {
        let what = &m["method"];
        assert_eq!(m["closed"], true, "{what}");
        assert_eq!(m["genus"], 1, "{what}: the slab's hole");
        // Within a cell of the fine reference everywhere, far nearer on average.
        let (mean, max) = (
            m["distance_mean_cells"].as_f64().unwrap(),
            m["distance_max_cells"].as_f64().unwrap(),
        );
        assert!(mean < 0.05 && max < 1.0, "{what}: distance {mean} / {max}");
        let angle = m["min_angle_p50"].as_f64().unwrap();
        assert!(angle > 20.0 && angle <= 60.0, "{what}: {angle}");
    }
    // Tetrahedra make more triangles than cubes, regularised ones far fewer than plain; dual
    // methods and regularised tetrahedra better-shaped ones.
    let row = |name: &str| rows.iter().find(|m| m["method"] == name).unwrap();
    let tris = |name: &str| row(name)["triangles"].as_u64().unwrap();
    assert!(tris("mt6") > 2 * tris("mc33") && tris("mt5") > tris("mc33"));
    assert!(
        tris("rmt") * 2 < tris("mt5"),
        "{} vs {}",
        tris("rmt"),
        tris("mt5")
    );
    let p5 = |name: &str| row(name)["min_angle_p5"].as_f64().unwrap();
    assert!(p5("surface-nets") > 2.0 * p5("mc33") && p5("dc") > 2.0 * p5("mc33"));
    assert!(p5("rmt") > p5("mt5"));
    // A table for people, and bad method names refused.
    let r = blobby(&[
        "compare",
        scene.to_str().unwrap(),
        "--resolution",
        "24",
        "--repeat",
        "1",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(String::from_utf8_lossy(&r.stdout).contains("surface-nets"));
    // A scan: every method against MC33 on the same samples, which is its own reference.
    let d = tmpdir("compare-scan");
    let n = 16usize;
    let mut vol = format!(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: {n} {n} {n}\nspacings: 0.5 0.5 0.5\nencoding: raw\nendian: little\n\n"
    )
    .into_bytes();
    let c = (n as f32 - 1.0) / 2.0;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let r = ((i as f32 - c).powi(2) + (j as f32 - c).powi(2) + (k as f32 - c).powi(2))
                    .sqrt();
                vol.extend((4.0 - r).to_le_bytes());
            }
        }
    }
    let scan = write(&d, "ball.nrrd", &vol);
    let r = blobby(&[
        "compare", "--volume", &scan, "--iso", "0", "--repeat", "1", "--json",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for m in v["methods"].as_array().unwrap() {
        assert_eq!(m["closed"], true, "{}", m["method"]);
        assert_eq!(m["genus"], 0, "{}", m["method"]);
        assert!(m["distance_max_cells"].as_f64().unwrap() < 0.5, "{m}");
    }
    assert_eq!(v["methods"][0]["distance_max_cells"], 0.0);
    let r = blobby(&[
        "compare",
        scene.to_str().unwrap(),
        "--methods",
        "mc33,marching",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("`marching`, expected one of mc33, mc, mt6"));
}

#[test]
fn a_blob_between_the_nodes_is_meshed_and_said_and_refinement_moves_the_vertices() {
    let d = tmpdir("blobs");
    // Two weak balls whose blob (about 0.2 across) has neither centre in it, at cube size
    // 0.2: found from the elements and meshed on a finer grid, unless asked not to.
    let scene = write(
        &d,
        "weak.toml",
        b"[mesh]\ncell_size = 0.2\n[[group]]\nkernel = \"blender\"\nthreshold = 0.6\nelement = [\n  { center = [0, 0, 0], radius = 1.0, stiffness = 0.41 },\n  { center = [0.5543277195067721, 0.22961005941905386, 0], radius = 1.0, stiffness = 0.41 },\n]\n",
    );
    let out = d.join("m.ply");
    let o = out.to_str().unwrap();
    let info = |o: &str| -> serde_json::Value {
        serde_json::from_slice(&blobby(&["info", o, "--json"]).stdout).unwrap()
    };
    let r = blobby(&["mesh", &scene, "-o", o]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("1 blob between the grid's nodes"),
        "{}",
        stderr(&r)
    );
    let v = info(o);
    assert_eq!(v["components"].as_array().unwrap().len(), 1, "{v}");
    assert_eq!(v["boundary_edges"], 0);
    let r = blobby(&["mesh", &scene, "--no-blobs", "-o", o, "--quiet"]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert_eq!(info(o)["triangle_count"], 0);
    // Refinement keeps the mesh closed and its counts, and moves its vertices.
    let ring = examples().join("blobs.toml");
    let mut sizes = Vec::new();
    for refine in ["0", "3"] {
        let r = blobby(&[
            "mesh",
            ring.to_str().unwrap(),
            "--resolution",
            "40",
            "--refine",
            refine,
            "-o",
            o,
            "--quiet",
        ]);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        let v = info(o);
        assert_eq!(v["boundary_edges"], 0, "{v}");
        sizes.push((v["triangle_count"].clone(), v["area"].as_f64().unwrap()));
    }
    assert_eq!(sizes[0].0, sizes[1].0);
    assert_ne!(sizes[0].1, sizes[1].1);
}

#[test]
fn render_writes_a_png_and_refuses_bad_flags() {
    let d = tmpdir("render");
    let scene = examples().join("blobs.toml");
    let s = scene.to_str().unwrap();
    let out = d.join("blobs.png");
    let o = out.to_str().unwrap();
    let r = blobby(&["render", s, "-o", o, "--size", "64x48", "--samples", "1"]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // Width and height in the header's IHDR chunk.
    assert_eq!(&bytes[16..24], &[0, 0, 0, 64, 0, 0, 0, 48]);
    let bad = |args: &[&str], needles: &[&str]| {
        let target = d.join("bad.png");
        let t = target.to_str().unwrap();
        let mut a = vec!["render", s, "-o", t];
        a.extend_from_slice(args);
        let r = blobby(&a);
        let msg = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{args:?}: {msg:?} lacks {n:?}");
        }
        assert!(!target.exists(), "{args:?} left an output file");
    };
    bad(&["--size", "0x10"], &["0 x 10"]);
    bad(&["--size", "100000x100000"], &["100000 x 100000"]);
    bad(&["--size", "big"], &["WIDTHxHEIGHT"]);
    bad(&["--samples", "0"], &["samples"]);
    bad(
        &["--eye", "0,0,0", "--target", "1,0,0"],
        &["inside the surface"],
    );
    bad(&["--eye", "1,2", "--target", "0,0,0"], &["X,Y,Z"]);
    bad(&["--frames", "0"], &["frames"]);
    expect_bad_input(&d, &["render", s], &[".png"]);
    let nowhere = d.join("missing/x.png");
    let r = blobby(&["render", s, "-o", nowhere.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("does not exist"), "{}", stderr(&r));
    // A turntable: numbered frames, each a different view of the same scene.
    let spin = d.join("spin.png");
    let r = blobby(&[
        "render",
        s,
        "-o",
        spin.to_str().unwrap(),
        "--size",
        "40x30",
        "--samples",
        "1",
        "--frames",
        "3",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    assert!(!spin.exists());
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|k| std::fs::read(d.join(format!("spin_{k:04}.png"))).unwrap())
        .collect();
    assert!(frames[0] != frames[1] && frames[1] != frames[2]);
    // Depth and normal images beside the picture: 16-bit grey and 8-bit RGB PNGs.
    let (depth, normals) = (d.join("depth.png"), d.join("normals.png"));
    let r = blobby(&[
        "render",
        s,
        "-o",
        o,
        "--size",
        "64x48",
        "--samples",
        "1",
        "--depth",
        depth.to_str().unwrap(),
        "--normals",
        normals.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let header = |p: &Path| std::fs::read(p).unwrap()[16..26].to_vec();
    assert_eq!(header(&depth), [0, 0, 0, 64, 0, 0, 0, 48, 16, 0]);
    assert_eq!(header(&normals), [0, 0, 0, 64, 0, 0, 0, 48, 8, 2]);
    bad(
        &["--depth", d.join("depth.jpg").to_str().unwrap()],
        &[".png"],
    );
}

/// `blobby render` of a mesh (rasterized, with a wireframe), a scene's `[camera]`, and a
/// turntable as one animated PNG.
#[test]
fn render_meshes_scene_cameras_and_animated_pngs() {
    let d = tmpdir("render-mesh");
    let scene = examples().join("shapes.toml");
    let s = scene.to_str().unwrap();
    let ply = d.join("shapes.ply");
    let r = blobby(&["mesh", s, "-o", ply.to_str().unwrap(), "--resolution", "48"]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let png = |name: &str| d.join(name).to_str().unwrap().to_string();
    let small = ["--size", "64x48", "--samples", "1"];
    let run = |args: &[&str]| {
        let r = blobby(args);
        assert_eq!(r.status.code(), Some(0), "{args:?}: {}", stderr(&r));
    };
    let (plain, wire) = (png("plain.png"), png("wire.png"));
    run(&[&["render", ply.to_str().unwrap(), "-o", &plain][..], &small].concat());
    run(&[
        &["render", ply.to_str().unwrap(), "-o", &wire, "--wireframe"][..],
        &small,
    ]
    .concat());
    let (a, b) = (
        std::fs::read(&plain).unwrap(),
        std::fs::read(&wire).unwrap(),
    );
    assert_eq!(&a[16..24], &[0, 0, 0, 64, 0, 0, 0, 48]);
    assert_ne!(a, b, "the wireframe changes the picture");
    // The scene's camera is the one its [camera] table names.
    let (own, given) = (png("own.png"), png("given.png"));
    run(&[&["render", s, "-o", &own][..], &small].concat());
    run(&[
        &[
            "render", s, "-o", &given, "--eye", "4.2,-6,4", "--target", "0,0,0.35", "--fov", "30",
        ][..],
        &small,
    ]
    .concat());
    assert_eq!(std::fs::read(&own).unwrap(), std::fs::read(&given).unwrap());
    // A turntable in one animated PNG: its acTL chunk counts the frames.
    let anim = png("spin.apng");
    run(&[
        &["render", s, "-o", &anim, "--frames", "3", "--fps", "10"][..],
        &small,
    ]
    .concat());
    let bytes = std::fs::read(&anim).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == b"acTL")
        .expect("an acTL chunk");
    assert_eq!(&bytes[at + 4..at + 8], &[0, 0, 0, 3]);
    assert_eq!(bytes.windows(4).filter(|w| *w == b"fcTL").count(), 3);
    // Bad input: a wireframe of a scene, an .apng where only .png goes, a broken mesh.
    let refuse = |args: &[&str], target: &str, needles: &[&str]| {
        let r = blobby(args);
        let msg = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{args:?}: {msg:?} lacks {n:?}");
        }
        assert!(!Path::new(target).exists(), "{args:?} left {target}");
    };
    let out = png("bad.png");
    refuse(
        &["render", s, "-o", &out, "--wireframe"],
        &out,
        &["--wireframe", "not a mesh"],
    );
    refuse(
        &["render", ply.to_str().unwrap(), "-o", &out, "--ao", "4"],
        &out,
        &["--ao"],
    );
    refuse(
        &["render", s, "-o", &out, "--ao", "1000"],
        &out,
        &["ambient occlusion"],
    );
    let ao = png("ao.png");
    run(&[&["render", s, "-o", &ao, "--ao", "8"][..], &small].concat());
    assert_ne!(std::fs::read(&ao).unwrap(), std::fs::read(&own).unwrap());
    let broken = d.join("broken.ply");
    std::fs::write(&broken, "ply\nformat ascii 1.0\nelement vertex 1\n").unwrap();
    refuse(
        &["render", broken.to_str().unwrap(), "-o", &out],
        &out,
        &["broken.ply"],
    );
    let depth = png("depth.apng");
    refuse(
        &["render", s, "-o", &out, "--depth", &depth],
        &depth,
        &[".png"],
    );
}

/// `blobby contour` (SVG and PNG) and `blobby animate` (one animated PNG, numbered frames,
/// the frame rate), and their bad input.
#[test]
fn contour_and_animate() {
    let d = tmpdir("flat");
    let scene = examples().join("2d/shapes.toml");
    let s = scene.to_str().unwrap();
    let path = |name: &str| d.join(name).to_str().unwrap().to_string();
    let ok = |args: &[&str]| {
        let r = blobby(args);
        assert_eq!(r.status.code(), Some(0), "{args:?}: {}", stderr(&r));
        stderr(&r)
    };
    let svg = path("shapes.svg");
    let said = ok(&["contour", s, "-o", &svg, "--resolution", "200"]);
    assert!(said.contains("3 contours (3 closed)"), "{said}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
    assert_eq!(
        text.matches(" Z").count(),
        6,
        "three closed loops, filled and stroked"
    );
    let png = path("shapes.png");
    ok(&["contour", s, "-o", &png, "--resolution", "200"]);
    let bytes = std::fs::read(&png).unwrap();
    // 200 cells along the longer side of an 8 x 6 view.
    assert_eq!(&bytes[16..24], &[0, 0, 0, 200, 0, 0, 0, 150]);
    let anim = path("bounce.apng");
    let said = ok(&[
        "animate",
        "-o",
        &anim,
        "--frames",
        "5",
        "--size",
        "140x100",
        "--circles",
        "8",
    ]);
    assert!(said.contains("frames a second"), "{said}");
    let bytes = std::fs::read(&anim).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == b"acTL")
        .expect("an acTL chunk");
    assert_eq!(&bytes[at + 4..at + 8], &[0, 0, 0, 5]);
    // The same frames every time.
    let again = path("again.apng");
    ok(&[
        "animate",
        "-o",
        &again,
        "--frames",
        "5",
        "--size",
        "140x100",
        "--circles",
        "8",
    ]);
    assert_eq!(bytes, std::fs::read(&again).unwrap());
    let frames = path("f.png");
    ok(&[
        "animate", "-o", &frames, "--frames", "2", "--size", "40x30", "-q",
    ]);
    assert!(d.join("f_0000.png").exists() && d.join("f_0001.png").exists());
    let refuse = |args: &[&str], target: &str, needle: &str| {
        let r = blobby(args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
        assert!(stderr(&r).contains(needle), "{args:?}: {}", stderr(&r));
        assert!(!Path::new(target).exists(), "{args:?} left {target}");
    };
    let out = path("bad.pdf");
    refuse(&["contour", s, "-o", &out], &out, ".svg or .png");
    let three_d = examples().join("blobs.toml");
    let out = path("bad.svg");
    refuse(
        &["contour", three_d.to_str().unwrap(), "-o", &out],
        &out,
        "blobs.toml",
    );
    let out = path("bad.apng");
    refuse(&["animate", "-o", &out, "--size", "0x10"], &out, "0 x 10");
    refuse(&["animate", "-o", &out, "--circles", "0"], &out, "circles");
    let out = path("bad.gif");
    refuse(&["animate", "-o", &out], &out, ".apng");
}

/// `blobby render --volume`: a volume rendering, a maximum intensity projection and an
/// isosurface of a scan, and bad transfer functions refused with no picture left.
#[test]
fn render_volumes() {
    let d = tmpdir("render-volume");
    let vol = blobby::phantom::head_phantom([32, 36, 30], [2.0, 2.0, 2.0]);
    let p = d.join("head.nrrd");
    blobby::io::nrrd::write_nrrd(&p, &vol).unwrap();
    let ps = p.to_str().unwrap();
    let out = |name: &str| d.join(name).to_str().unwrap().to_string();
    let small = ["--size", "48x40", "--samples", "1"];
    let mut pictures = Vec::new();
    for (name, extra) in [
        ("bone.png", &[][..]),
        ("skin.png", &["--transfer", "ct-skin"][..]),
        ("mip.png", &["--mip"][..]),
        ("iso.png", &["--iso", "300"][..]),
    ] {
        let o = out(name);
        let args = [&["render", "--volume", ps, "-o", &o][..], &small, extra].concat();
        let r = blobby(&args);
        assert_eq!(r.status.code(), Some(0), "{args:?}: {}", stderr(&r));
        let bytes = std::fs::read(&o).unwrap();
        assert_eq!(&bytes[16..24], &[0, 0, 0, 48, 0, 0, 0, 40]);
        pictures.push(bytes);
    }
    for i in 0..pictures.len() {
        for j in i + 1..pictures.len() {
            assert_ne!(pictures[i], pictures[j], "pictures {i} and {j}");
        }
    }
    let tf = d.join("bad.tf");
    std::fs::write(&tf, "100 1 1 1 0.5\n50 1 1 1 0.5\n").unwrap();
    let target = out("bad.png");
    for (args, needle) in [
        (vec!["--transfer", tf.to_str().unwrap()], "bad.tf:2"),
        (vec!["--transfer", "bone-ish"], "not a preset"),
        (vec!["--mip", "--iso", "300"], "--iso"),
    ] {
        let all = [&["render", "--volume", ps, "-o", &target][..], &args].concat();
        let r = blobby(&all);
        assert_eq!(r.status.code(), Some(2), "{all:?}: {}", stderr(&r));
        assert!(stderr(&r).contains(needle), "{all:?}: {}", stderr(&r));
        assert!(!Path::new(&target).exists());
    }
    let r = blobby(&["render", "--iso", "300", "-o", &target]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
}
