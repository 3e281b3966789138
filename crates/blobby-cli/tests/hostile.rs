//! Issue 21, hostile input and hard limits: memory bounded by the input and the budget, no
//! file read outside what the user named, precision far from the origin, and messages that
//! a terminal shows safely. The corpus is `crates/blobby/tests/data/hostile/` (written by its
//! `make.py`); each case failed before its fix.

mod common;

use common::*;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn corpus(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../blobby/tests/data/hostile")
        .join(name)
        .to_str()
        .unwrap()
        .to_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs blobby under `sh -c "ulimit -v KB; exec blobby ARGS"`: an allocation past the limit
/// aborts the process (exit 134) where the budget does not stop it first.
#[cfg(unix)]
fn under_ulimit(kb: u64, args: &[&str]) -> Output {
    let mut cmd = format!("ulimit -v {kb} && exec \"$0\"");
    for (i, _) in args.iter().enumerate() {
        cmd.push_str(&format!(" \"${}\"", i + 1));
    }
    Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .arg(env!("CARGO_BIN_EXE_blobby"))
        .args(args)
        .output()
        .unwrap()
}

fn expect(o: &Output, code: i32, needles: &[&str]) -> String {
    let msg = stderr(o);
    assert_eq!(o.status.code(), Some(code), "{msg}");
    for n in needles {
        assert!(msg.contains(n), "message {msg:?} lacks {n:?}");
    }
    assert!(
        !msg.contains("panicked") && !msg.contains("internal error"),
        "{msg}"
    );
    msg
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

// ---------------------------------------------------------------------------------------
// Memory
// ---------------------------------------------------------------------------------------

#[test]
fn a_bzip2_bomb_is_refused_by_the_budget_not_an_abort() {
    let bomb = corpus("bzip2_bomb.nrrd");
    let o = blobby(&["info", &bomb, "--max-memory", "1G"]);
    expect(
        &o,
        2,
        &["4.0 GiB", "memory budget of 1.0 GiB", "--max-memory"],
    );
    let d = tmpdir("bzip2-bomb");
    let out = d.join("x.ply");
    #[cfg(target_os = "linux")]
    for args in [
        vec!["info", bomb.as_str()],
        vec![
            "mesh",
            "--volume",
            bomb.as_str(),
            "--iso",
            "1",
            "-o",
            s(&out),
        ],
    ] {
        let o = under_ulimit(4_000_000, &args);
        expect(&o, 2, &["needs 4.0 GiB of memory", "memory available"]);
    }
}

#[test]
fn a_gzip_bomb_is_refused_by_the_budget_not_an_abort() {
    let bomb = corpus("gzip_bomb.nii.gz");
    let o = blobby(&["info", &bomb, "--max-memory", "512M"]);
    expect(&o, 2, &["1.0 GiB", "memory budget of 512.0 MiB"]);
    #[cfg(target_os = "linux")]
    {
        let o = under_ulimit(1_000_000, &["info", &bomb]);
        expect(&o, 2, &["needs 1.0 GiB of memory"]);
    }
}

#[test]
fn a_dicom_length_past_the_end_of_the_file_is_refused_before_it_is_allocated() {
    // 104 bytes declaring a 1.7 GB value: dicom-rs filled a buffer of that size (1.7 GB of
    // memory) before finding the file short. Found by fuzz/run.sh with its memory limit.
    let o = blobby(&["info", &corpus("dicom_huge_length.dcm")]);
    expect(&o, 2, &["does not walk as a data set"]);
}

#[test]
fn glb_instancing_is_counted_before_it_is_expanded() {
    let f = corpus("gltf_instances.glb");
    let o = blobby(&["info", &f, "--max-memory", "64M"]);
    expect(&o, 2, &["400 instance(s)", "memory budget of 64.0 MiB"]);
    // Within the budget the 400 instances are all there.
    let o = blobby(&["info", &f]);
    expect(&o, 0, &[]);
    assert!(stdout(&o).contains("2666400 triangles"), "{}", stdout(&o));
}

#[cfg(target_os = "linux")]
#[test]
fn a_large_glb_expansion_is_refused_under_a_4_gb_limit() {
    // One mesh of 1 M vertices instanced from 400 nodes: 400 M vertices expanded.
    let d = tmpdir("glb-1m");
    let n = 1_000_000u32;
    let mut bin = Vec::with_capacity(n as usize * 12);
    for i in 0..n {
        for c in [i % 1000, i / 1000, 0] {
            bin.extend_from_slice(&(c as f32 * 0.01).to_le_bytes());
        }
    }
    let json = serde_json::json!({
        "asset": {"version": "2.0"}, "scene": 0,
        "scenes": [{"nodes": (0..400).collect::<Vec<_>>()}],
        "nodes": (0..400).map(|i| serde_json::json!({"mesh": 0, "translation": [i as f32 * 20.0, 0, 0]})).collect::<Vec<_>>(),
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [{"buffer": 0, "byteLength": bin.len()}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
                       "min": [0, 0, 0], "max": [9.99, 9.99, 0]}],
    });
    let mut j = serde_json::to_vec(&json).unwrap();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut glb = Vec::new();
    glb.extend_from_slice(&0x46546C67u32.to_le_bytes());
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    glb.extend_from_slice(&(j.len() as u32).to_le_bytes());
    glb.extend_from_slice(&0x4E4F534Au32.to_le_bytes());
    glb.extend_from_slice(&j);
    glb.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    glb.extend_from_slice(&0x004E4942u32.to_le_bytes());
    glb.extend_from_slice(&bin);
    let p = write(&d, "instances.glb", &glb);
    let o = under_ulimit(4_000_000, &["info", &p]);
    expect(&o, 2, &["400 instance(s)", "memory budget"]);
}

#[test]
fn a_scene_too_large_to_parse_is_refused_before_parsing() {
    let d = tmpdir("big-scene");
    let mut text = String::from("[[group]]\nelement = [\n");
    let line = "  { center = [1.000, 2.000, 3.000], radius = 0.500 },\n";
    while text.len() < 20 << 20 {
        text.push_str(line);
    }
    text.push_str("]\n");
    let p = write(&d, "big.toml", text.as_bytes());
    let out = d.join("out.ply");
    let o = blobby(&["mesh", &p, "-o", s(&out), "--max-memory", "256M"]);
    expect(
        &o,
        2,
        &[
            "parsing the 20.0 MiB scene",
            "element_file",
            "memory budget",
        ],
    );
    assert!(!out.exists());
    // A budget of 1 GiB is enough for it (the `toml` crate took 60 times the text, 1.2 GiB).
    let o = blobby(&[
        "mesh",
        &p,
        "-o",
        s(&out),
        "--max-memory",
        "1G",
        "--resolution",
        "16",
    ]);
    expect(&o, 0, &[]);
    assert!(out.exists());
}

#[test]
fn max_memory_is_checked() {
    for bad in ["0", "0.5", "4X", "lots"] {
        let o = blobby(&["info", "x.ply", "--max-memory", bad]);
        expect(&o, 2, &["--max-memory"]);
    }
}

// ---------------------------------------------------------------------------------------
// Element files
// ---------------------------------------------------------------------------------------

const GROUP: &str = "[mesh]\nresolution = 40\n\n[[group]]\nkernel = \"blender\"\nthreshold = 0.6\n";

#[test]
fn element_files_give_the_mesh_of_the_same_balls_inline() {
    let d = tmpdir("element-files");
    let balls = [
        [0.0, 0.0, 0.0, 1.0, 2.0],
        [1.2, 0.0, 0.3, 0.8, 2.0],
        [0.0, 1.1, -0.4, 0.9, 3.0],
    ];
    let inline: String = balls
        .iter()
        .map(|b| {
            format!(
                "  {{ center = [{}, {}, {}], radius = {}, stiffness = {} }},\n",
                b[0], b[1], b[2], b[3], b[4]
            )
        })
        .collect();
    write(
        &d,
        "inline.toml",
        format!("{GROUP}element = [\n{inline}]\n").as_bytes(),
    );
    let csv: String = std::iter::once("# a comment\nx, y, z, radius, stiffness\n".to_string())
        .chain(
            balls
                .iter()
                .map(|b| format!("{},{},{},{},{}\n", b[0], b[1], b[2], b[3], b[4])),
        )
        .collect();
    write(&d, "balls.csv", csv.as_bytes());
    write(
        &d,
        "csv.toml",
        format!("{GROUP}element_file = \"balls.csv\"\n").as_bytes(),
    );
    // NumPy, float64, C order, shape (3, 5).
    let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 5), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    let pad = 64 - (10 + header.len() + 1) % 64;
    let hlen = header.len() + pad + 1;
    npy.extend_from_slice(&(hlen as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy.extend(std::iter::repeat_n(b' ', pad));
    npy.push(b'\n');
    for b in &balls {
        for v in b {
            npy.extend_from_slice(&f64::to_le_bytes(*v));
        }
    }
    write(&d, "balls.npy", &npy);
    write(
        &d,
        "npy.toml",
        format!("{GROUP}element_file = \"balls.npy\"\n").as_bytes(),
    );
    let mesh = |scene: &str| {
        let out = d.join(format!("{scene}.ply"));
        let o = blobby(&["mesh", s(&d.join(scene)), "-o", s(&out)]);
        expect(&o, 0, &[]);
        std::fs::read(out).unwrap()
    };
    let want = mesh("inline.toml");
    assert!(want.len() > 1000);
    assert_eq!(mesh("csv.toml"), want, "CSV");
    assert_eq!(mesh("npy.toml"), want, "NumPy");
}

#[test]
fn bad_element_files_are_named_by_line() {
    let d = tmpdir("element-bad");
    let scene = |file: &str| {
        write(
            &d,
            "s.toml",
            format!("{GROUP}element_file = \"{file}\"\n").as_bytes(),
        )
    };
    for (csv, needle) in [
        (
            "x,y,z,radius\n0,0,0,1\n0,0,zero,1\n",
            "line 3: 'zero' is not a number",
        ),
        (
            "x,y,z,radius\n0,0,0,-1\n",
            "line 2: radius must be greater than 0",
        ),
        ("x,y,z\n0,0,0\n", "no 'radius' column"),
        ("x,y,z,radius,color\n", "unknown column 'color'"),
        ("x,y,z,radius\n0,0,0\n", "3 values, but the header names 4"),
        ("", "the file is empty"),
    ] {
        write(&d, "b.csv", csv.as_bytes());
        let p = scene("b.csv");
        expect_bad_input(&d, &["mesh", &p], &["b.csv", needle]);
    }
    let p = scene("missing.csv");
    expect_bad_input(&d, &["mesh", &p], &["missing.csv"]);
    let p = scene("/etc/passwd.csv");
    expect_bad_input(&d, &["mesh", &p], &["outside"]);
    let p = scene("../x.csv");
    expect_bad_input(&d, &["mesh", &p], &["outside"]);
}

// ---------------------------------------------------------------------------------------
// Files read
// ---------------------------------------------------------------------------------------

#[test]
fn a_header_cannot_name_files_outside_its_folder() {
    for (f, needle) in [
        (
            "data_file_absolute.nhdr",
            "'/etc/passwd' is outside the header's folder",
        ),
        ("data_file_parent.nhdr", "goes up with '..'"),
        ("data_file_proc.nhdr", "an absolute path"),
    ] {
        let o = blobby(&["info", &corpus(f)]);
        let msg = expect(&o, 2, &[needle, "--allow-outside-data"]);
        assert!(!msg.contains("root:"), "{msg}");
        assert!(stdout(&o).is_empty());
    }
    // The flag lets it through to the file's own checks.
    let o = blobby(&[
        "info",
        &corpus("data_file_absolute.nhdr"),
        "--allow-outside-data",
    ]);
    assert!(!stderr(&o).contains("outside"), "{}", stderr(&o));
}

#[cfg(target_os = "linux")]
#[test]
fn a_symbolic_link_out_of_the_folder_is_refused() {
    let d = tmpdir("link-out");
    std::os::unix::fs::symlink("/etc", d.join("etc")).unwrap();
    let p = write(
        &d,
        "h.nhdr",
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: etc/passwd\n\n",
    );
    expect(&blobby(&["info", &p]), 2, &["symbolic link"]);
}

#[cfg(unix)]
fn mkfifo(p: &Path) {
    let ok = Command::new("mkfifo").arg(p).status().unwrap().success();
    assert!(ok, "mkfifo");
}

/// Runs `args`, killing blobby if it takes longer than 20 s (it used to wait forever).
#[cfg(unix)]
fn bounded(args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_blobby"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("blobby {args:?} blocked");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[cfg(unix)]
#[test]
fn fifos_are_refused_at_once() {
    let d = tmpdir("fifo");
    mkfifo(&d.join("data.raw"));
    mkfifo(&d.join("scene.toml"));
    mkfifo(&d.join("mesh.ply"));
    let h = write(
        &d,
        "h.nhdr",
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: data.raw\n\n",
    );
    let out = d.join("out.ply");
    let (raw, scene, mesh) = (d.join("data.raw"), d.join("scene.toml"), d.join("mesh.ply"));
    let cases: Vec<Vec<&str>> = vec![
        vec!["info", &h],
        vec!["mesh", "--volume", &h, "--iso", "1", "-o", s(&out)],
        vec![
            "mesh",
            "--volume",
            s(&raw),
            "--dims",
            "2,2,2",
            "--dtype",
            "u8",
            "--iso",
            "1",
            "-o",
            s(&out),
        ],
        vec!["mesh", s(&scene), "-o", s(&out)],
        vec!["info", s(&mesh)],
    ];
    for args in &cases {
        let o = bounded(args);
        expect(&o, 2, &["FIFO"]);
        assert!(!out.exists());
    }
}

// ---------------------------------------------------------------------------------------
// Files written, standard streams
// ---------------------------------------------------------------------------------------

#[test]
fn a_250_byte_file_name_works_and_a_256_byte_one_is_refused_before_the_work() {
    let d = tmpdir("long-name");
    let name = format!("{}.ply", "n".repeat(246));
    assert_eq!(name.len(), 250);
    let out = d.join(&name);
    let blobs = examples().join("blobs.toml");
    let o = blobby(&["mesh", s(&blobs), "-o", s(&out)]);
    expect(&o, 0, &[]);
    assert!(out.exists());
    // Two levels: the level names make 256-byte names, refused before any work.
    let vol = d.join("v.nrrd");
    blobby::io::nrrd::write_nrrd(&vol, &blobby::phantom::head_phantom([24; 3], [1.0; 3])).unwrap();
    let o = blobby(&[
        "mesh",
        "--volume",
        s(&vol),
        "--iso",
        "-500,300",
        "-o",
        s(&out),
    ]);
    expect(&o, 2, &["255"]);
    let names: Vec<String> = std::fs::read_dir(&d.0)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    // Two levels whose names fit: both written, no staging file left.
    let short = d.join(format!("{}.ply", "s".repeat(230)));
    let o = blobby(&[
        "mesh",
        "--volume",
        s(&vol),
        "--iso",
        "-500,300",
        "-o",
        s(&short),
    ]);
    expect(&o, 0, &[]);
    let after = std::fs::read_dir(&d.0).unwrap().count();
    assert_eq!(after, 4);
}

#[cfg(target_os = "linux")]
#[test]
fn full_standard_streams_are_ordinary_errors() {
    let blobs = examples().join("blobs.toml");
    let d = tmpdir("full");
    let out = d.join("b.ply");
    let full = || {
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap()
    };
    // Standard error full: the work is done all the same.
    let o = Command::new(env!("CARGO_BIN_EXE_blobby"))
        .args(["mesh", s(&blobs), "-o", s(&out)])
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(out.exists());
    // Standard output full: exit 1, a message that says so.
    for args in [
        vec!["info", s(&out)],
        vec!["mesh", s(&blobs), "-o", "-", "--format", "ply"],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_blobby"))
            .args(&args)
            .stdout(full())
            .output()
            .unwrap();
        expect(&o, 1, &["standard output", "No space left"]);
    }
    // Both full: still exit 1, never 101.
    let o = Command::new(env!("CARGO_BIN_EXE_blobby"))
        .args(["info", s(&out)])
        .stdout(full())
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn control_characters_from_files_are_escaped_in_messages() {
    for (args, raw) in [
        (
            vec!["info".to_string(), corpus("ply_escape.ply")],
            "\x1b[2J",
        ),
        (
            vec![
                "mesh".to_string(),
                corpus("escape_name.toml"),
                "-o".into(),
                "x.ply".into(),
            ],
            "\x1b[2J",
        ),
    ] {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = blobby(&a);
        let msg = expect(&o, 2, &[]);
        assert!(!msg.contains('\x1b') && !msg.contains('\x07'), "{msg:?}");
        assert!(msg.contains("\\u{1b}"), "{msg:?}");
        assert!(!msg.contains(raw));
    }
}

// ---------------------------------------------------------------------------------------
// Precision and validity
// ---------------------------------------------------------------------------------------

fn mesh_of(args: &[&str], d: &Path, name: &str) -> blobby::mesh::Mesh {
    let out = d.join(name);
    let mut a = args.to_vec();
    a.extend(["-o", s(&out)]);
    expect(&blobby(&a), 0, &[]);
    blobby::io::read_mesh(&out).unwrap()
}

#[test]
fn far_from_the_origin_is_refused_not_collapsed() {
    let d = tmpdir("far");
    let far = corpus("far_origin.nrrd");
    let o = blobby(&[
        "mesh",
        "--volume",
        &far,
        "--iso",
        "0.5",
        "-o",
        s(&d.join("x.ply")),
    ]);
    expect(&o, 2, &["1.000000e8 from the origin", "--origin 0,0,0"]);
    assert!(!d.join("x.ply").exists());
    let m = mesh_of(
        &[
            "mesh", "--volume", &far, "--iso", "0.5", "--origin", "0,0,0",
        ],
        &d,
        "a.ply",
    );
    let r = blobby::mesh::validate(&m);
    assert!(r.is_closed_manifold() && !m.triangles.is_empty(), "{r}");
    let o = blobby(&["mesh", &corpus("far_scene.toml"), "-o", s(&d.join("y.ply"))]);
    expect(&o, 2, &["from the origin", "translate"]);
}

#[test]
fn values_that_pass_validation_mesh() {
    let d = tmpdir("values");
    // A closed surface from the corpus volume `f` at level `iso`.
    let closed = |f: &str, iso: &str| {
        let m = mesh_of(&["mesh", "--volume", &corpus(f), "--iso", iso], &d, "v.ply");
        let r = blobby::mesh::validate(&m);
        assert!(r.is_closed_manifold() && r.triangle_count > 50, "{f}: {r}");
    };
    // float32 values of +-3e38: the surface between them, closed.
    closed("huge_values.nrrd", "0");
    // float64 values within 1e-13 of the level 1: the same surface as the values themselves.
    closed("float64_last_bits.nrrd", "1");
    // A radius whose square overflows f32 is refused with the reason.
    let o = blobby(&[
        "mesh",
        &corpus("radius_1e20.toml"),
        "-o",
        s(&d.join("r.ply")),
    ]);
    expect(&o, 2, &["radius must be at most 1e18", "square"]);
}

#[test]
fn bad_geometry_is_refused() {
    for (f, needle) in [
        ("nan_spacing.nrrd", "spacing of axis 0 is NaN"),
        ("spacings_and_directions.nrrd", "allows only one"),
        ("nan_pixdim.nii", "pixdim[1] is NaN"),
    ] {
        expect(&blobby(&["info", &corpus(f)]), 2, &[needle]);
    }
    let d = tmpdir("flat");
    let o = blobby(&[
        "mesh",
        "--volume",
        &corpus("flat_frame.nrrd"),
        "--iso",
        "0.5",
        "-o",
        s(&d.join("x.ply")),
    ]);
    expect(&o, 2, &["nearly flat"]);
}

#[test]
fn meshes_read_for_info_are_judged_right() {
    // The report of `blobby info FILE` (exit 0) holds every one of `has` and none of `lacks`.
    let report = |f: &str, has: &[&str], lacks: &[&str]| {
        let o = blobby(&["info", &corpus(f)]);
        expect(&o, 0, &[]);
        let t = stdout(&o);
        assert!(has.iter().all(|h| t.contains(h)), "{f}: {t}");
        assert!(!lacks.iter().any(|l| t.contains(l)), "{f}: {t}");
    };
    let closed = "closed manifold: yes";
    report("gltf_strip.glb", &["4 triangles", closed], &[]);
    report("gltf_fan.glb", &["3 triangles"], &[]);
    report("stl_binary_solid_header.stl", &["4 triangles", closed], &[]);
    report("ply_no_faces.ply", &[], &[closed]);
    let o = blobby(&["info", &corpus("gltf_indices_not_3.glb")]);
    expect(&o, 2, &["7 triangle indices, not a multiple of 3"]);
}

#[test]
fn a_broken_file_in_a_dicom_folder_is_skipped_with_a_warning() {
    let d = tmpdir("dicom-stray");
    let series = d.join("series");
    std::fs::create_dir(&series).unwrap();
    let vol = blobby::phantom::head_phantom([32, 32, 24], [1.0; 3]);
    blobby::io::dicom::write_dicom_series(
        &series,
        &vol,
        "1.2.3.4",
        "head",
        blobby::io::dicom::TransferSyntax::ExplicitVrLittleEndian,
    )
    .unwrap();
    let mut broken = vec![0u8; 128];
    broken.extend_from_slice(b"DICM\x02\x00\x10\x00UI\xff\xff garbage");
    write(&series, "broken.dcm", &broken);
    let out = d.join("head.ply");
    let mesh = || {
        blobby(&[
            "mesh",
            "--volume",
            s(&series),
            "--iso",
            "300",
            "-o",
            s(&out),
        ])
    };
    let warned = ["warning: skipped a file that cannot be read", "broken.dcm"];
    expect(&mesh(), 0, &warned);
    assert!(out.exists());
    // A link to a slice of another series outside the folder is not followed (with it, the
    // folder would hold two series).
    #[cfg(unix)]
    {
        let other = d.join("other");
        std::fs::create_dir(&other).unwrap();
        let files = blobby::io::dicom::write_dicom_series(
            &other,
            &vol,
            "1.2.3.5",
            "elsewhere",
            blobby::io::dicom::TransferSyntax::ExplicitVrLittleEndian,
        )
        .unwrap();
        std::os::unix::fs::symlink(&files[0], series.join("link.dcm")).unwrap();
        expect(&mesh(), 0, &warned);
        let o = blobby(&["info", s(&series), "--allow-outside-data"]);
        assert!(stdout(&o).contains("2 DICOM series"), "{}", stdout(&o));
    }
}
