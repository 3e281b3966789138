//! Issue 20, real-world use: files never lost, the conventions of glTF, scans and NumPy, and
//! messages that say how to fix things. Each test failed before its fix.

mod common;

use blobby::mesh::{Mesh, validate};
use blobby::volume::Volume;
use common::*;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_blobby"))
}

fn scene(name: &str) -> String {
    examples().join(name).to_str().unwrap().to_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Files in `dir` whose name contains `part` (temporaries and staging files).
fn leftovers(dir: &Path, part: &str) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(part))
        .collect()
}

/// The head phantom of `dims` voxels of 1 mm as an NRRD file in `d`.
fn phantom_nrrd(d: &Path, name: &str, dims: [usize; 3]) -> PathBuf {
    let p = d.join(name);
    blobby::io::nrrd::write_nrrd(&p, &blobby::phantom::head_phantom(dims, [1.0; 3])).unwrap();
    p
}

fn bbox(m: &Mesh) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &m.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

#[test]
fn an_output_that_is_an_input_is_refused_before_any_work() {
    let d = tmpdir("rw-same");
    let sc = d.join("s.stl");
    std::fs::copy(examples().join("blobs.toml"), &sc).unwrap();
    let before = std::fs::read(&sc).unwrap();
    // The same path, and the same file under another name (a hard link).
    let link = d.join("h.stl");
    std::fs::hard_link(&sc, &link).unwrap();
    for out in [&sc, &link] {
        let r = blobby(&["mesh", s(&sc), "-o", s(out)]);
        assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
        assert!(stderr(&r).contains("overwrite the input"), "{}", stderr(&r));
    }
    assert_eq!(
        std::fs::read(&sc).unwrap(),
        before,
        "the scene was overwritten"
    );
    // A volume, with --format for an extension that is not a mesh's.
    let vol = phantom_nrrd(&d, "v.nrrd", [12, 12, 12]);
    let vb = std::fs::read(&vol).unwrap();
    let r = blobby(&[
        "mesh",
        "--volume",
        s(&vol),
        "--iso",
        "300",
        "--format",
        "ply",
        "-o",
        s(&vol),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert_eq!(std::fs::read(&vol).unwrap(), vb);
    // A slice of a DICOM folder.
    let dcm = d.join("dicom");
    std::fs::create_dir(&dcm).unwrap();
    let files = blobby::io::dicom::write_dicom_series(
        &dcm,
        &blobby::phantom::head_phantom([12, 12, 6], [1.0; 3]),
        "1.2.826.0.1.99.20",
        "phantom",
        blobby::io::dicom::TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let slice = &files[2];
    let sb = std::fs::read(slice).unwrap();
    let r = blobby(&[
        "mesh",
        "--volume",
        s(&dcm),
        "--iso",
        "300",
        "--format",
        "stl",
        "-o",
        s(slice),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("input folder"), "{}", stderr(&r));
    assert_eq!(&std::fs::read(slice).unwrap(), &sb);
    // Several levels: each file of the set is checked too.
    let multi = d.join("m.stl");
    let taken = d.join("m.iso_300.stl");
    std::fs::hard_link(&vol, &taken).unwrap();
    let r = blobby(&[
        "mesh",
        "--volume",
        s(&vol),
        "--iso",
        "-500,300",
        "-o",
        s(&multi),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(!d.join("m.iso_m500.stl").exists());
    assert_eq!(std::fs::read(&vol).unwrap(), vb);
}

#[test]
fn the_output_folder_is_checked_first_and_named() {
    let d = tmpdir("rw-folder");
    // A scene that takes a while to mesh: the refusal must come before the work.
    let t = Instant::now();
    let missing = d.join("no-such-dir").join("out.ply");
    let r = blobby(&[
        "mesh",
        &scene("figure.toml"),
        "--resolution",
        "400",
        "-o",
        s(&missing),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    let msg = stderr(&r);
    assert!(
        msg.contains("no-such-dir") && msg.contains("does not exist"),
        "{msg}"
    );
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "refused only after meshing"
    );
    let file = d.join("plain");
    std::fs::write(&file, b"x").unwrap();
    let r = blobby(&["mesh", &scene("blobs.toml"), "-o", s(&file.join("out.ply"))]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("is not a folder"), "{}", stderr(&r));
    let r = blobby(&["mesh", &scene("blobs.toml"), "-o", s(&d)]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    // A folder that cannot be written (unless this runs as root, whom modes do not stop).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let ro = d.join("ro");
        std::fs::create_dir(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        let root = std::fs::write(ro.join("probe"), b"").is_ok();
        if !root {
            let r = blobby(&["mesh", &scene("blobs.toml"), "-o", s(&ro.join("o.ply"))]);
            assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
            assert!(
                stderr(&r).contains("cannot write in the output folder"),
                "{}",
                stderr(&r)
            );
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

#[cfg(unix)]
#[test]
fn sigterm_and_sigint_during_a_write_leave_no_temporary_file() {
    let d = tmpdir("rw-signal");
    for sig in ["-TERM", "-INT"] {
        let out = d.join("big.obj");
        // A large text mesh on one thread: the write takes long enough to be caught in it.
        let mut child = bin()
            .args([
                "--threads",
                "1",
                "mesh",
                &scene("figure.toml"),
                "--resolution",
                "500",
            ])
            .args(["--normals", "faces", "-o", s(&out)])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t = Instant::now();
        let seen = loop {
            if !leftovers(&d, ".tmp-").is_empty() {
                break true;
            }
            if child.try_wait().unwrap().is_some() || t.elapsed() > Duration::from_secs(120) {
                break false;
            }
            std::thread::sleep(Duration::from_micros(200));
        };
        assert!(seen, "the write ended before it could be interrupted");
        let kill = Command::new("kill")
            .args([sig, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let status = child.wait().unwrap();
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let code = if sig == "-TERM" { 143 } else { 130 };
        assert_eq!(status.code(), Some(code), "{err}");
        assert!(leftovers(&d, ".tmp-").is_empty(), "{:?}", leftovers(&d, ""));
        assert!(!out.exists(), "a half-written output");
    }
}

#[cfg(unix)]
#[test]
fn a_full_disk_leaves_no_temporary_file_and_names_the_output() {
    let d = tmpdir("rw-full");
    let out = d.join("out.stl");
    // A file-size limit stands for a full disk: the write fails part way.
    let r = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -f 64 && exec '{}' mesh '{}' --resolution 200 -o '{}'",
            env!("CARGO_BIN_EXE_blobby"),
            scene("figure.toml"),
            out.display()
        ))
        .output()
        .unwrap();
    let msg = stderr(&r);
    assert_eq!(r.status.code(), Some(1), "{msg}");
    assert!(msg.contains("out.stl") && !msg.contains(".tmp-"), "{msg}");
    assert!(leftovers(&d, "").is_empty(), "{:?}", leftovers(&d, ""));
}

#[test]
fn a_closed_pipe_is_not_a_bug() {
    let d = tmpdir("rw-pipe");
    let ply = d.join("figure.ply");
    let r = blobby(&["mesh", &scene("figure.toml"), "-o", s(&ply)]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    for args in [
        vec!["info", s(&ply), "--json"],
        vec!["mesh", &scene("blobs.toml"), "-o", "-", "--format", "ply"],
    ] {
        let mut child = bin()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader takes one byte and goes away, as `| head -c 1` does.
        let mut out = child.stdout.take().unwrap();
        let mut one = [0u8; 1];
        out.read_exact(&mut one).unwrap();
        drop(out);
        let o = child.wait_with_output().unwrap();
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {msg}");
        assert!(
            !msg.contains("internal error") && !msg.contains("panicked"),
            "{msg}"
        );
    }
}

#[test]
fn a_scene_from_standard_input_to_a_mesh_on_standard_output() {
    let d = tmpdir("rw-stdio");
    let file = d.join("b.ply");
    let r = blobby(&["mesh", &scene("blobs.toml"), "-o", s(&file)]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let mut child = bin()
        .args(["mesh", "-", "-o", "-", "--format", "ply"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let text = std::fs::read(examples().join("blobs.toml")).unwrap();
    child.stdin.take().unwrap().write_all(&text).unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(
        o.stdout,
        std::fs::read(&file).unwrap(),
        "the same bytes as the file"
    );
    assert!(stderr(&o).contains("standard output"), "{}", stderr(&o));
    // Standard output has no extension: the format must be named.
    let r = blobby(&["mesh", &scene("blobs.toml"), "-o", "-"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("--format"), "{}", stderr(&r));
    // --format also names the format of a file without a known extension.
    let noext = d.join("mesh.out");
    let r = blobby(&[
        "mesh",
        &scene("blobs.toml"),
        "--format",
        "stl",
        "-o",
        s(&noext),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let m = blobby::io::MeshFormat::Stl
        .read(std::io::BufReader::new(
            std::fs::File::open(&noext).unwrap(),
        ))
        .unwrap();
    assert!(validate(&m).is_closed_manifold());
    expect_bad_input(
        &d,
        &["mesh", &scene("blobs.toml"), "--format", "stl"],
        &["contradicts"],
    );
}

/// Runs the Khronos glTF validator on `file` when the test environment has it (CI installs
/// it from npm and names it in `BLOBBY_GLTF_VALIDATOR`); returns whether it ran.
fn khronos_validate(file: &Path) -> bool {
    let Ok(module) = std::env::var("BLOBBY_GLTF_VALIDATOR") else {
        return false;
    };
    let script = "const v = require(process.argv[1]);\
        const b = new Uint8Array(require('fs').readFileSync(process.argv[2]));\
        v.validateBytes(b).then(r => { console.log(JSON.stringify(r.issues));\
        process.exit(r.issues.numErrors > 0 ? 1 : 0); })\
        .catch(e => { console.error(String(e)); process.exit(2); });";
    let o = Command::new("node")
        .args(["-e", script, &module, s(file)])
        .output()
        .expect("node, for the glTF validator");
    assert!(
        o.status.success(),
        "Khronos validator on {}: {}{}",
        file.display(),
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    true
}

/// The glTF JSON chunk of a .glb file.
fn glb_json(path: &Path) -> serde_json::Value {
    let b = std::fs::read(path).unwrap();
    let len = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
    serde_json::from_slice(&b[20..20 + len]).unwrap()
}

#[test]
fn gltf_is_y_up_in_metres_and_round_trips_exactly() {
    let d = tmpdir("rw-gltf");
    let (glb, ply, zglb) = (d.join("f.glb"), d.join("f.ply"), d.join("z.glb"));
    let fig = scene("figure.toml");
    for (out, extra) in [(&glb, None), (&ply, None), (&zglb, Some("z"))] {
        let mut args = vec!["mesh", &fig, "-o", s(out)];
        if let Some(up) = extra {
            args.extend(["--up", up]);
        }
        let r = blobby(&args);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    }
    // The figure stands along +z (about 8 units tall): in the file, along +y.
    let j = glb_json(&glb);
    let (min, max) = (&j["accessors"][0]["min"], &j["accessors"][0]["max"]);
    let ext = |k: usize| max[k].as_f64().unwrap() - min[k].as_f64().unwrap();
    assert!(
        ext(1) > 7.0 && ext(1) > ext(0) && ext(1) > 4.0 * ext(2),
        "{min} {max}"
    );
    assert!(j["asset"].get("extras").is_none());
    // Read back into blobby's z-up world exactly: the same positions as the PLY.
    let (g, p) = (
        blobby::io::read_mesh(&glb).unwrap(),
        blobby::io::read_mesh(&ply).unwrap(),
    );
    assert_eq!(g.positions, p.positions);
    assert_eq!(g.triangles, p.triangles);
    assert_eq!(blobby::io::read_mesh(&zglb).unwrap().positions, p.positions);
    // Blender's importer turns glTF's (x, y, z) into (x, -z, y): the figure stands again.
    let r = blobby(&["info", s(&glb), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let (lo, hi) = (&v["bbox"]["min"], &v["bbox"]["max"]);
    assert!(
        hi[2].as_f64().unwrap() - lo[2].as_f64().unwrap() > 7.0,
        "{v}"
    );
    // --up z keeps z-up and says so.
    let zj = glb_json(&zglb);
    assert_eq!(zj["asset"]["extras"]["up"], "z");
    // A scan in millimetres becomes metres with --units m.
    let vol = d.join("head.nii");
    blobby::io::nifti::write_nifti(
        &vol,
        &blobby::phantom::head_phantom([24, 28, 22], [0.9, 0.8, 1.1]),
    )
    .unwrap();
    let (mm, m) = (d.join("mm.glb"), d.join("m.glb"));
    for (out, units) in [(&mm, "mm"), (&m, "m")] {
        let r = blobby(&[
            "mesh",
            "--volume",
            s(&vol),
            "--iso",
            "300",
            "--units",
            units,
            "-o",
            s(out),
        ]);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    }
    let (a, b) = (
        blobby::io::read_mesh(&mm).unwrap(),
        blobby::io::read_mesh(&m).unwrap(),
    );
    for (p, q) in a.positions.iter().zip(&b.positions) {
        for k in 0..3 {
            assert!(
                (p[k] * 1e-3 - q[k]).abs() <= 1e-6 * p[k].abs().max(1.0),
                "{p:?} {q:?}"
            );
        }
    }
    assert!(validate(&b).is_closed_manifold() || !b.triangles.is_empty());
    // --up y on other formats rotates the same way; --scale multiplies.
    let (yply, sply) = (d.join("y.ply"), d.join("s.ply"));
    let r = blobby(&["mesh", &scene("figure.toml"), "--up", "y", "-o", s(&yply)]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let y = blobby::io::read_mesh(&yply).unwrap();
    for (q, p) in y.positions.iter().zip(&p.positions) {
        assert_eq!(*q, [p[0], p[2], -p[1]]);
    }
    assert!(validate(&y).volume > 0.0, "rotated, still facing out");
    let r = blobby(&[
        "mesh",
        &scene("figure.toml"),
        "--scale",
        "2",
        "-o",
        s(&sply),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let sc = blobby::io::read_mesh(&sply).unwrap();
    assert_eq!(sc.positions[7], p.positions[7].map(|x| x * 2.0));
    expect_bad_input(
        &d,
        &["mesh", &scene("figure.toml"), "--scale", "-1"],
        &["--scale"],
    );
    for f in [&glb, &zglb, &m] {
        khronos_validate(f);
    }
}

#[test]
fn scans_keep_their_frame_and_convert_on_request() {
    let d = tmpdir("rw-frame");
    // One head: in LPS for the DICOM series, the same anatomy in RAS for the NIfTI file.
    let vol = blobby::phantom::head_phantom([20, 24, 16], [1.0, 1.0, 1.5])
        .with_origin([-30.0, 12.0, 5.0]);
    let nii = d.join("h.nii");
    let ras_vol = vol
        .clone()
        .in_frame(blobby::volume::Frame::Lps, blobby::volume::Frame::Ras);
    blobby::io::nifti::write_nifti(&nii, &ras_vol).unwrap();
    let dcm = d.join("dcm");
    std::fs::create_dir(&dcm).unwrap();
    blobby::io::dicom::write_dicom_series(
        &dcm,
        &vol,
        "1.2.826.0.1.99.21",
        "frame",
        blobby::io::dicom::TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    for (path, frame) in [(&nii, "RAS"), (&dcm, "LPS")] {
        let r = blobby(&["info", s(path), "--json"]);
        let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
        assert_eq!(v["frame"], frame, "{v}");
        let r = blobby(&["info", s(path)]);
        assert!(String::from_utf8_lossy(&r.stdout).contains(&format!("frame: {frame}")));
    }
    let mesh = |path: &Path, frame: Option<&str>, name: &str| {
        let out = d.join(name);
        let mut args = vec![
            "mesh",
            "--volume",
            s(path),
            "--iso",
            "300",
            "--close",
            "-o",
            s(&out),
        ];
        if let Some(f) = frame {
            args.extend(["--frame", f]);
        }
        let r = blobby(&args);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        blobby::io::read_mesh(&out).unwrap()
    };
    let ras = mesh(&nii, None, "ras.ply");
    let same = mesh(&nii, Some("ras"), "ras2.ply");
    let lps = mesh(&nii, Some("lps"), "lps.ply");
    assert_eq!(ras.positions, same.positions);
    for (p, q) in ras.positions.iter().zip(&lps.positions) {
        assert_eq!(*q, [-p[0], -p[1], p[2]]);
    }
    assert!(validate(&lps).is_closed_manifold() && validate(&lps).volume > 0.0);
    // The DICOM series converted to RAS lands where the NIfTI file is, and the NIfTI file
    // converted to LPS where the series is.
    let close = |a: &Mesh, b: &Mesh| {
        let (a, b) = (bbox(a), bbox(b));
        for k in 0..3 {
            assert!(
                (a.0[k] - b.0[k]).abs() < 1e-3 && (a.1[k] - b.1[k]).abs() < 1e-3,
                "{a:?} {b:?}"
            );
        }
    };
    close(&mesh(&dcm, Some("ras"), "dras.ply"), &ras);
    close(&mesh(&dcm, None, "dlps.ply"), &lps);
    // A format that states no frame cannot be converted.
    let npy = d.join("h.npy");
    blobby::io::npy::write_npy(&npy, &vol).unwrap();
    expect_bad_input(
        &d,
        &[
            "mesh",
            "--volume",
            s(&npy),
            "--iso",
            "300",
            "--frame",
            "lps",
        ],
        &["states no anatomical frame"],
    );
}

#[test]
fn numpy_c_and_fortran_order_give_the_same_mesh_on_skimage_axes() {
    let d = tmpdir("rw-npy");
    // A ball off centre along array axis 0, in an array longer along axis 2.
    let [n0, n1, n2] = [14usize, 18, 26];
    let mut v = vec![0f32; n0 * n1 * n2];
    for k in 0..n2 {
        for j in 0..n1 {
            for i in 0..n0 {
                let r2 =
                    (i as f32 - 4.0).powi(2) + (j as f32 - 9.0).powi(2) + (k as f32 - 13.0).powi(2);
                v[i + n0 * (j + n1 * k)] = 16.0 - r2;
            }
        }
    }
    let vol = Volume::new([n0, n1, n2], v).unwrap();
    let mut meshes = Vec::new();
    for fortran in [false, true] {
        let p = d.join(format!("a{fortran}.npy"));
        let o = blobby::io::npy::NpyWriteOptions::new().fortran_order(fortran);
        blobby::io::npy::write_npy_with(&p, &vol, &o).unwrap();
        let out = d.join(format!("a{fortran}.ply"));
        let r = blobby(&[
            "mesh",
            "--volume",
            s(&p),
            "--iso",
            "0",
            "--spacing",
            "1,2,3",
            "-o",
            s(&out),
        ]);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        meshes.push(blobby::io::read_mesh(&out).unwrap());
    }
    // The same surface: the same vertices at the same points, the same area and volume (the
    // storage order only changes which diagonal splits a cell's polygons into triangles).
    let sorted = |m: &Mesh| {
        let mut p: Vec<[u32; 3]> = m.positions.iter().map(|p| p.map(f32::to_bits)).collect();
        p.sort_unstable();
        p
    };
    assert_eq!(
        sorted(&meshes[0]),
        sorted(&meshes[1]),
        "C and Fortran order differ"
    );
    let (a, b) = (validate(&meshes[0]), validate(&meshes[1]));
    assert_eq!(a.triangle_count, b.triangle_count);
    assert!(
        (a.volume - b.volume).abs() < 1e-3 * a.volume,
        "{} vs {}",
        a.volume,
        b.volume
    );
    assert!(
        (a.area - b.area).abs() < 1e-2 * a.area,
        "{} vs {}",
        a.area,
        b.area
    );
    // Vertex coordinate a runs along array axis a, scaled by the a-th spacing: the ball's
    // centre is at (4 * 1, 9 * 2, 13 * 3), its radius 4 voxels along each axis.
    let (lo, hi) = bbox(&meshes[0]);
    let centre = [0, 1, 2].map(|k| (lo[k] + hi[k]) / 2.0);
    for (k, (c, want)) in centre.iter().zip([4.0, 18.0, 39.0]).enumerate() {
        assert!(
            (c - want).abs() < 0.05 * want,
            "axis {k}: centre {centre:?}"
        );
    }
    let half = [0, 1, 2].map(|k| (hi[k] - lo[k]) / 2.0);
    for (k, sp) in [1.0f32, 2.0, 3.0].iter().enumerate() {
        assert!(
            (half[k] / sp - 4.0).abs() < 0.2,
            "axis {k}: half extents {half:?}"
        );
    }
    assert!(validate(&meshes[0]).is_closed_manifold());
}

/// A hollow ball (radii 8 and 5 voxels) and a small solid ball apart, as a .npy.
fn shell_and_speck(d: &Path) -> PathBuf {
    let n = 32usize;
    let mut v = vec![0f32; n * n * n];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i as f32 - 12.0, j as f32 - 14.0, k as f32 - 14.0];
                let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                let shell = (r - 6.5).abs() < 1.5;
                let q = [i as f32 - 26.0, j as f32 - 26.0, k as f32 - 26.0];
                let speck = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] < 4.0;
                v[i + n * (j + n * k)] = if shell || speck { 1.0 } else { 0.0 };
            }
        }
    }
    let p = d.join("shell.npy");
    blobby::io::npy::write_npy(&p, &Volume::new([n; 3], v).unwrap()).unwrap();
    p
}

#[test]
fn keep_largest_keeps_the_cavities_and_min_component_drops_pieces() {
    let d = tmpdir("rw-largest");
    let p = shell_and_speck(&d);
    let run = |extra: &[&str], name: &str| {
        let out = d.join(name);
        let mut args = vec!["mesh", "--volume", s(&p), "--iso", "0.5", "-o", s(&out)];
        args.extend_from_slice(extra);
        let r = blobby(&args);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        validate(&blobby::io::read_mesh(&out).unwrap())
    };
    let all = run(&[], "all.ply");
    assert_eq!(all.component_count(), 3, "{all}");
    let body = run(&["--keep-largest"], "body.ply");
    assert_eq!(
        body.component_count(),
        2,
        "the shell keeps its inner wall: {body}"
    );
    assert!(body.is_closed_manifold(), "{body}");
    let shell = 4.0 / 3.0 * std::f64::consts::PI * (8.0f64.powi(3) - 5.0f64.powi(3));
    assert!(
        (body.volume - shell).abs() < 0.1 * shell,
        "{} vs {shell}",
        body.volume
    );
    for size in ["200", "area=60", "volume=40", "triangles=200"] {
        let kept = run(&["--min-component", size], "min.ply");
        assert_eq!(kept.component_count(), 2, "{size}: {kept}");
        assert!((kept.volume - shell).abs() < 0.1 * shell, "{size}");
    }
    expect_bad_input(
        &d,
        &[
            "mesh",
            "--volume",
            s(&p),
            "--iso",
            "0.5",
            "--min-component",
            "mass=2",
        ],
        &["--min-component", "mass"],
    );
}

#[test]
fn messages_say_how_to_fix_things() {
    let d = tmpdir("rw-messages");
    // A grid too coarse for the figure's elements.
    let out = d.join("f.ply");
    let r = blobby(&[
        "mesh",
        &scene("figure.toml"),
        "--resolution",
        "3",
        "-o",
        s(&out),
    ]);
    let msg = stderr(&r);
    assert!(
        msg.contains("too coarse") && msg.contains("--resolution"),
        "{msg}"
    );
    assert!(!msg.contains("nothing is inside at this level"), "{msg}");
    // A Blender user's resolution is a cell size.
    let sc = write(
        &d,
        "b.toml",
        b"[mesh]\nresolution = 0.2\n[[group]]\nkernel = \"blender\"\nthreshold = 0.6\n[[group.element]]\ntype = \"ball\"\ncenter = [0, 0, 0]\nradius = 1\n",
    );
    expect_bad_input(&d, &["mesh", &sc], &["cell_size = 0.2", ":2:"]);
    // A level above every value says what the values are and where to find levels.
    let vol = phantom_nrrd(&d, "v.nrrd", [12, 12, 12]);
    let r = blobby(&["mesh", "--volume", s(&vol), "--iso", "99999", "-o", s(&out)]);
    let msg = stderr(&r);
    assert!(
        msg.contains("the values run from") && msg.contains("blobby info"),
        "{msg}"
    );
    // A raw file of the wrong size: no library option names, and no reason said twice.
    let raw = write(&d, "r.raw", &[0u8; 17]);
    let r = blobby(&[
        "mesh",
        "--volume",
        &raw,
        "--dims",
        "2,2,2",
        "--dtype",
        "u16",
        "--iso",
        "1",
        "-o",
        s(&out),
    ]);
    let msg = stderr(&r);
    assert_eq!(r.status.code(), Some(2), "{msg}");
    assert!(!msg.contains("allow_trailing"), "{msg}");
    let missing = d.join("missing.toml");
    let r = blobby(&["mesh", s(&missing), "-o", s(&out)]);
    let msg = stderr(&r);
    let reason = "No such file or directory";
    assert_eq!(msg.matches(reason).count(), 1, "{msg}");
    // info on a mesh without triangles does not call it a closed manifold.
    let empty = d.join("empty.ply");
    blobby::io::write_mesh(&empty, &Mesh::new()).unwrap();
    let r = blobby(&["info", s(&empty)]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(
        !text.contains("closed manifold: yes") && text.contains("no triangles"),
        "{text}"
    );
}

#[test]
fn iso_takes_lists_names_and_auto() {
    let d = tmpdir("rw-iso");
    let vol = phantom_nrrd(&d, "h.nrrd", [24, 28, 22]);
    let out = d.join("h.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        s(&vol),
        "--iso",
        "skin=-500,300",
        "--iso",
        "auto",
        "-o",
        s(&out),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    for name in ["h.skin.ply", "h.iso_300.ply", "h.auto.ply"] {
        let m = blobby::io::read_mesh(&d.join(name)).unwrap();
        assert!(!m.triangles.is_empty(), "{name}");
    }
    assert!(stderr(&r).contains("Otsu"), "{}", stderr(&r));
    expect_bad_input(
        &d,
        &["mesh", "--volume", s(&vol), "--iso", "a=1,a=2"],
        &["named 'a'"],
    );
    expect_bad_input(
        &d,
        &["mesh", "--volume", s(&vol), "--iso", "../x=1"],
        &["name"],
    );
}

#[test]
fn docs_are_true_to_the_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let figure = std::fs::read_to_string(root.join("examples/figure.toml")).unwrap();
    let n = figure.matches("[[group.element]]").count();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        readme.contains(&format!("from {n} metaballs")),
        "README's count of the figure's {n} elements"
    );
    assert!(
        figure.contains(&format!("from {n} elements")),
        "figure.toml's own count of {n}"
    );
    // The scene format is TOML 1.1, and says so: multi-line inline tables are accepted.
    let doc = std::fs::read_to_string(root.join("docs/scene-format.md")).unwrap();
    assert!(
        doc.contains("TOML 1.1"),
        "docs/scene-format.md names the TOML version"
    );
    let text = "[[group]]\nkernel = \"blender\"\nthreshold = 0.6\nelement = [\n  { type = \"ball\",\n    center = [0, 0, 0], radius = 1 },\n]\n";
    blobby::scene::parse(text, "t.toml").expect("a TOML 1.1 multi-line inline table");
}

#[test]
fn series_is_chosen_by_its_number_and_info_shows_number_and_uid() {
    use blobby::io::dicom::{SlicePixels, SliceSpec, write_dicom_slice};
    let d = tmpdir("rw-series");
    let dir = d.join("export");
    // Two series in nested folders, listed (by number) as 2 then 3, written 3 first: the
    // second in the list is number 3, and `--series 2` must mean number 2.
    let px: Vec<u16> = (0..64)
        .map(|i| if (20..44).contains(&i) { 1000 } else { 0 })
        .collect();
    for (number, uid, sub) in [
        (3, "1.2.826.0.1.99.30", "b/se3"),
        (2, "1.2.826.0.1.99.20", "a/se2"),
    ] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for k in 0..3 {
            let mut spec = SliceSpec::new(8, 8, SlicePixels::U16(&px));
            spec.series_uid = uid.into();
            spec.series_number = number;
            spec.sop_instance_uid = format!("{uid}.{k}");
            spec.instance_number = k + 1;
            spec.image_position = [0.0, 0.0, f64::from(k)];
            write_dicom_slice(&dir.join(sub).join(format!("im{k}")), &spec).unwrap();
        }
    }
    let r = blobby(&["info", s(&dir)]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(
        text.contains("series number 2") && text.contains("1.2.826.0.1.99.20"),
        "{text}"
    );
    for (sel, uid) in [
        ("2", "1.2.826.0.1.99.20"),
        ("3", "1.2.826.0.1.99.30"),
        ("1.2.826.0.1.99.30", "1.2.826.0.1.99.30"),
    ] {
        let r = blobby(&["info", s(&dir), "--series", sel, "--json"]);
        assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
        let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
        assert_eq!(v["series_uid"], uid, "--series {sel}");
    }
    let out = d.join("m.ply");
    let r = blobby(&[
        "mesh",
        "--volume",
        s(&dir),
        "--series",
        "2",
        "--iso",
        "500",
        "-o",
        s(&out),
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    // One file stands for its series; a DICOMDIR-less export folder is searched.
    let r = blobby(&["info", s(&dir.join("b/se3/im1")), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(
        (v["series_number"].as_i64(), v["dims"][2].as_i64()),
        (Some(3), Some(3)),
        "{v}"
    );
    expect_bad_input(
        &d,
        &["mesh", "--volume", s(&dir), "--series", "7", "--iso", "1"],
        &["Series Number"],
    );
}
