//! Mesh validation and mesh file I/O through the public API.

use std::error::Error as _;
use std::fs;
use std::path::PathBuf;

use blobby::io::{MeshFormat, MeshIoError, read_mesh, write_atomic, write_glb_multi, write_mesh};
use blobby::mesh::{Mesh, face_normals_into, validate};

// ----------------------------------------------------------------------------------------
// Shapes

fn cube_at(o: [f32; 3]) -> Mesh {
    let positions = (0..8u32)
        .map(|i| {
            [
                (i & 1) as f32 + o[0],
                ((i >> 1) & 1) as f32 + o[1],
                ((i >> 2) & 1) as f32 + o[2],
            ]
        })
        .collect();
    let quads: [[u32; 4]; 6] = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let triangles = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    Mesh {
        positions,
        normals: vec![],
        triangles,
    }
}

/// Octahedron subdivided `levels` times, projected on the sphere of radius `r`.
fn sphere(levels: u32, r: f32) -> Mesh {
    let mut p: Vec<[f32; 3]> = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let mut t: Vec<[u32; 3]> = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    for _ in 0..levels {
        let mut mids = std::collections::HashMap::new();
        let mut mid = |a: u32, b: u32, p: &mut Vec<[f32; 3]>| {
            *mids.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (x, y) = (p[a as usize], p[b as usize]);
                let m = [x[0] + y[0], x[1] + y[1], x[2] + y[2]];
                let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
                p.push([m[0] / l, m[1] / l, m[2] / l]);
                (p.len() - 1) as u32
            })
        };
        let mut next = Vec::new();
        for &[a, b, c] in &t {
            let (ab, bc, ca) = (mid(a, b, &mut p), mid(b, c, &mut p), mid(c, a, &mut p));
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        t = next;
    }
    Mesh {
        positions: p.iter().map(|q| q.map(|x| x * r)).collect(),
        normals: vec![],
        triangles: t,
    }
}

fn torus(big: f32, small: f32, nu: u32, nv: u32) -> Mesh {
    let tau = std::f32::consts::TAU;
    let mut positions = Vec::new();
    for i in 0..nu {
        let u = i as f32 / nu as f32 * tau;
        for j in 0..nv {
            let v = j as f32 / nv as f32 * tau;
            let rr = big + small * v.cos();
            positions.push([rr * u.cos(), rr * u.sin(), small * v.sin()]);
        }
    }
    let idx = |i: u32, j: u32| (i % nu) * nv + j % nv;
    let mut triangles = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            triangles.extend([[a, b, c], [a, c, d]]);
        }
    }
    Mesh {
        positions,
        normals: vec![],
        triangles,
    }
}

fn corner_positions(m: &Mesh) -> Vec<[[f32; 3]; 3]> {
    m.triangles
        .iter()
        .map(|t| t.map(|i| m.positions[i as usize]))
        .collect()
}

/// A fresh, empty directory for one test.
fn test_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("blobby-mesh-io-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_vec(format: MeshFormat, m: &Mesh) -> Vec<u8> {
    let mut buf = Vec::new();
    format.write(&mut buf, m).unwrap();
    buf
}

// ----------------------------------------------------------------------------------------
// Validation

#[test]
fn report_on_reference_shapes() {
    let cube = validate(&cube_at([0.0; 3]));
    assert!(cube.is_closed_manifold());
    assert_eq!(cube.genus(), Some(0));
    assert!((cube.area - 6.0).abs() < 1e-12 && (cube.volume - 1.0).abs() < 1e-12);

    let t = validate(&torus(3.0, 1.0, 48, 24));
    assert!(t.is_closed_manifold());
    assert_eq!(t.genus(), Some(1));

    let s = validate(&sphere(7, 1.0));
    assert_eq!(s.genus(), Some(0));
    let exact = 4.0 / 3.0 * std::f64::consts::PI;
    assert!((s.volume - exact).abs() < 5e-4 * exact, "{}", s.volume);

    let mut two = cube_at([0.0; 3]);
    two.append(&torus(3.0, 1.0, 16, 8));
    let r = validate(&two);
    assert_eq!(r.component_count(), 2);
    assert_eq!(r.genus(), Some(1));
    assert_eq!(r.euler_characteristic(), 2);

    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["components"].as_array().unwrap().len(), 2);
    assert_eq!(json["components"][1]["genus"], 1);
}

// ----------------------------------------------------------------------------------------
// Round trips

#[test]
fn every_format_round_trips_through_streams() {
    let mut with_normals = torus(2.0, 0.5, 24, 12);
    face_normals_into(&mut with_normals);
    for mesh in [sphere(3, 1.25), with_normals, cube_at([-0.5, 2.0, 1e3])] {
        for format in MeshFormat::ALL {
            let buf = write_vec(format, &mesh);
            assert_eq!(
                buf,
                write_vec(format, &mesh),
                "{format} output is deterministic"
            );
            let back = format.read(&buf[..]).unwrap();
            assert_eq!(back.triangle_count(), mesh.triangle_count(), "{format}");
            assert_eq!(corner_positions(&back), corner_positions(&mesh), "{format}");
            if format == MeshFormat::Stl {
                assert!(back.normals.is_empty());
            } else {
                assert_eq!(back.positions, mesh.positions, "{format}");
                assert_eq!(back.triangles, mesh.triangles, "{format}");
                assert_eq!(back.normals, mesh.normals, "{format}");
            }
            let r = validate(&back);
            assert!(r.is_closed_manifold(), "{format}: {r}");
            assert_eq!(r.genus(), validate(&mesh).genus(), "{format}");
        }
    }
}

#[test]
fn files_round_trip_by_extension() {
    let dir = test_dir("files");
    let mut mesh = sphere(2, 3.0);
    face_normals_into(&mut mesh);
    for name in ["a.ply", "b.STL", "c.Obj", "d.glb"] {
        let path = dir.join(name);
        write_mesh(&path, &mesh).unwrap();
        let back = read_mesh(&path).unwrap();
        assert_eq!(back.triangle_count(), mesh.triangle_count(), "{name}");
        assert!(validate(&back).is_closed_manifold(), "{name}");
        // Overwriting works and leaves no temporary files behind.
        write_mesh(&path, &cube_at([0.0; 3])).unwrap();
        assert_eq!(read_mesh(&path).unwrap().triangle_count(), 12);
    }
    let names: Vec<_> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names.len(), 4, "{names:?}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unknown_extension_and_missing_file() {
    let dir = test_dir("unknown");
    let e = write_mesh(&dir.join("x.fbx"), &cube_at([0.0; 3])).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("x.fbx") && text.contains(".ply, .stl, .obj, .glb"),
        "{text}"
    );
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
    let missing = dir.join("missing.ply");
    match read_mesh(&missing).unwrap_err() {
        MeshIoError::File { path, source } => {
            assert_eq!(path, missing);
            assert!(matches!(*source, MeshIoError::Io(_)));
        }
        other => panic!("unexpected {other:?}"),
    }
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn parse_errors_name_the_file_and_format() {
    let dir = test_dir("names");
    let path = dir.join("bad.stl");
    let mut data = vec![0u8; 84];
    data[80..84].copy_from_slice(&1000u32.to_le_bytes());
    fs::write(&path, &data).unwrap();
    let e = read_mesh(&path).unwrap_err();
    assert!(e.to_string().contains("bad.stl"), "{e}");
    let cause = e.source().unwrap().to_string();
    assert_eq!(
        cause,
        "STL: file is 84 bytes but header declares 1000 triangles (needs 50084)"
    );
    fs::remove_dir_all(&dir).unwrap();
}

// ----------------------------------------------------------------------------------------
// Damaged input

#[test]
fn truncated_files_are_errors() {
    let mut mesh = sphere(2, 1.0);
    face_normals_into(&mut mesh);
    for format in MeshFormat::ALL {
        let buf = write_vec(format, &mesh);
        let cuts: Vec<usize> = match format {
            // A text file cut at a line boundary is a valid smaller file: cut inside a face.
            MeshFormat::Obj => {
                let last_space = buf[..buf.len() - 1]
                    .iter()
                    .rposition(|&b| b == b' ')
                    .unwrap();
                vec![last_space]
            }
            _ => vec![0, 1, buf.len() / 3, buf.len() / 2, buf.len() - 1],
        };
        for cut in cuts {
            assert!(format.read(&buf[..cut]).is_err(), "{format} cut at {cut}");
        }
    }
}

#[test]
fn garbled_files_never_panic() {
    let mut mesh = cube_at([0.0; 3]);
    face_normals_into(&mut mesh);
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for format in MeshFormat::ALL {
        let buf = write_vec(format, &mesh);
        for _ in 0..300 {
            let mut g = buf.clone();
            for _ in 0..1 + rand() % 4 {
                let k = (rand() % g.len() as u64) as usize;
                g[k] = rand() as u8;
            }
            let _ = format.read(&g[..]);
        }
        // OBJ ignores unknown statements, so only the other formats must reject this.
        if format != MeshFormat::Obj {
            assert!(
                format.read(&b"\x00\x01garbage\xff"[..]).is_err(),
                "{format}"
            );
        }
    }
}

#[test]
fn huge_declared_counts_fail_without_allocating() {
    // PLY: 4 billion vertices in a tiny file.
    let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n\
property float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0";
    assert!(MeshFormat::Ply.read(&ply[..]).is_err());
    // STL: 4 billion triangles in an 84-byte file.
    let mut stl = [0u8; 84];
    stl[80..84].copy_from_slice(&4_000_000_000u32.to_le_bytes());
    assert!(MeshFormat::Stl.read(&stl[..]).is_err());
    // glTF: an accessor of 4 billion positions over a 12-byte buffer.
    let json = r#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],
"buffers":[{"byteLength":12}],"bufferViews":[{"buffer":0,"byteLength":12}],
"accessors":[{"bufferView":0,"componentType":5126,"count":4000000000,"type":"VEC3"}]}"#;
    let mut j = json.as_bytes().to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let total = (12 + 8 + j.len() + 8 + 12) as u32;
    let mut glb = Vec::new();
    glb.extend_from_slice(b"glTF");
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&total.to_le_bytes());
    glb.extend_from_slice(&(j.len() as u32).to_le_bytes());
    glb.extend_from_slice(b"JSON");
    glb.extend_from_slice(&j);
    glb.extend_from_slice(&12u32.to_le_bytes());
    glb.extend_from_slice(b"BIN\0");
    glb.extend_from_slice(&[0u8; 12]);
    let e = MeshFormat::Glb.read(&glb[..]).unwrap_err().to_string();
    assert!(e.contains("do not fit"), "{e}");
    // And the same file with a sane count reads.
    let mut ok = glb.clone();
    let at = ok.windows(10).position(|w| w == b"4000000000").unwrap();
    ok[at..at + 10].copy_from_slice(b"0         ");
    let m = MeshFormat::Glb.read(&ok[..]).unwrap();
    assert!(m.positions.is_empty() && m.triangles.is_empty());
    // One vertex, no indices: a triangle list cut short, which is an error, not a silent cut.
    ok[at..at + 10].copy_from_slice(b"1         ");
    let e = MeshFormat::Glb.read(&ok[..]).unwrap_err().to_string();
    assert!(e.contains("not a multiple of 3"), "{e}");
}

// ----------------------------------------------------------------------------------------
// Atomic writes

#[test]
fn failing_writer_leaves_no_file() {
    let dir = test_dir("atomic");
    let target = dir.join("out.glb");
    let e = write_atomic(&target, |w| {
        w.write_all(&[1u8; 100_000])?;
        Err(MeshIoError::Io(std::io::Error::other("disk on fire")))
    })
    .unwrap_err();
    assert!(matches!(e, MeshIoError::File { ref path, .. } if *path == target));
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 0, "no partial output");

    // An existing file survives a failed rewrite untouched.
    write_mesh(&target, &cube_at([0.0; 3])).unwrap();
    let before = fs::read(&target).unwrap();
    let bad = Mesh {
        positions: vec![[0.0; 3]],
        normals: vec![],
        triangles: vec![[0, 0, 7]],
    };
    assert!(write_mesh(&target, &bad).is_err());
    assert_eq!(fs::read(&target).unwrap(), before);
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);

    // A panicking writer cleans up too.
    let t2 = dir.join("panic.ply");
    let r = std::panic::catch_unwind(|| {
        let _ = write_atomic(&t2, |w| {
            w.write_all(b"x")?;
            panic!("writer panicked");
        });
    });
    assert!(r.is_err());
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);

    // Writing into a missing directory is an error naming the path.
    let e = write_mesh(&dir.join("no/such/dir.ply"), &cube_at([0.0; 3])).unwrap_err();
    assert!(e.to_string().contains("dir.ply"), "{e}");
    fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn multi_mesh_glb_through_atomic_writer() {
    let dir = test_dir("multi");
    let path = dir.join("skin_bone.glb");
    let mut skin = sphere(3, 2.0);
    face_normals_into(&mut skin);
    let mut bone = cube_at([-0.5, -0.5, -0.5]);
    face_normals_into(&mut bone);
    write_atomic(&path, |w| {
        write_glb_multi(
            w,
            &[
                ("skin", &skin, [0.9, 0.7, 0.6, 0.4]),
                ("bone", &bone, [1.0, 1.0, 0.9, 1.0]),
            ],
        )
    })
    .unwrap();
    let back = read_mesh(&path).unwrap();
    let r = validate(&back);
    assert_eq!(r.component_count(), 2);
    assert_eq!(back.normals.len(), back.positions.len());
    assert_eq!(back.triangle_count(), skin.triangle_count() + 12);
    fs::remove_dir_all(&dir).unwrap();
}

/// Scale check: `cargo test -p blobby --test mesh_io -- --ignored --nocapture`.
#[test]
#[ignore = "large: 10M triangles"]
fn ten_million_triangles() {
    let mesh = torus(3.0, 1.0, 4000, 1250);
    assert_eq!(mesh.triangle_count(), 10_000_000);
    let t = std::time::Instant::now();
    let r = validate(&mesh);
    eprintln!("validate: {:?}", t.elapsed());
    assert!(r.is_closed_manifold());
    assert_eq!(r.genus(), Some(1));
    let t = std::time::Instant::now();
    let buf = write_vec(MeshFormat::Ply, &mesh);
    eprintln!("write PLY ({} MB): {:?}", buf.len() >> 20, t.elapsed());
    let t = std::time::Instant::now();
    let back = MeshFormat::Ply.read(&buf[..]).unwrap();
    eprintln!("read PLY: {:?}", t.elapsed());
    assert_eq!(back, mesh);
}
