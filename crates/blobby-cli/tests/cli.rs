//! The `blobby` binary end to end: exit codes, messages, no partial output, determinism.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn blobby(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_blobby"))
        .args(args)
        .output()
        .expect("run blobby")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("blobby-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args` (with `-o OUT` appended) and expects exit status 2, a message containing each
/// of `needles`, and no output file.
fn expect_bad_input(dir: &Path, args: &[&str], needles: &[&str]) {
    let out = dir.join("out.ply");
    let mut a: Vec<&str> = args.to_vec();
    let o = out.to_str().unwrap();
    a.extend(["-o", o]);
    let r = blobby(&a);
    let msg = stderr(&r);
    assert_eq!(r.status.code(), Some(2), "{args:?}: {msg}");
    for n in needles {
        assert!(msg.contains(n), "{args:?}: message {msg:?} lacks {n:?}");
    }
    assert!(!msg.contains("panicked"), "{msg}");
    assert!(!out.exists(), "{args:?} left an output file");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("out.ply"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

fn write(dir: &Path, name: &str, text: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_owned()
}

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
    let line = stderr(&r)
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_default()
        .to_owned();
    let t: serde_json::Value = serde_json::from_str(&line).expect("timings JSON");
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
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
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
