//! Every method on analytic surfaces, scans and sharp CSG: areas and volumes against the
//! exact values, agreement between methods, and what each method is for (dual contouring
//! keeps a box's corners; the tetrahedra and dual methods stay closed on scans, mirrored
//! frames included).

use blobby::extract::{
    ExtractOptions, FieldSampling, Inside, Method, NormalMode, VolumeOptions, extract_field,
    extract_volume,
};
use blobby::field::{Field, Sdf, Transformed};
use blobby::grid::Resolution;
use blobby::mesh::{Mesh, MeshReport, validate};
use blobby::phantom::{BONE_HU, SKIN_HU, head_phantom};
use glam::{Quat, Vec3};
use std::f64::consts::PI;

fn mesh(field: &dyn Field, cells: u32, method: Method) -> (Mesh, MeshReport) {
    let opts = ExtractOptions {
        method,
        ..Default::default()
    };
    let m = extract_field(field, Resolution::Cells(cells), &opts).expect("extraction");
    let r = validate(&m);
    (m, r)
}

#[test]
fn every_method_meshes_a_sphere_to_its_area_and_volume() {
    let r = 1.3f64;
    let f = Transformed::new(
        Box::new(Sdf::Sphere { radius: r as f32 }),
        Vec3::new(-0.4, 0.25, 2.0),
        Quat::IDENTITY,
        Vec3::ONE,
    );
    let area = 4.0 * PI * r * r;
    let vol = 4.0 / 3.0 * PI * r * r * r;
    for &method in Method::ALL {
        let (m, rep) = mesh(&f, 64, method);
        assert!(rep.is_closed_manifold(), "{method:?}:\n{rep}");
        assert_eq!(rep.genus(), Some(0), "{method:?}");
        let (ea, ev) = ((rep.area - area) / area, (rep.volume - vol) / vol);
        assert!(ea.abs() < 0.01, "{method:?}: area off by {ea:.4}");
        assert!(ev.abs() < 0.005, "{method:?}: volume off by {ev:.4}");
        assert_eq!(m.normals.len(), m.positions.len(), "{method:?}");
        // Every vertex on the sphere, to within a small part of a cell.
        let h = (2.0 * r + 0.2) / 64.0;
        let worst = m
            .positions
            .iter()
            .map(|p| (Vec3::from(*p) - Vec3::new(-0.4, 0.25, 2.0)).length() as f64 - r)
            .fold(0.0f64, |w, d| w.max(d.abs()));
        assert!(
            worst < 0.1 * h,
            "{method:?}: a vertex {worst} off the sphere"
        );
    }
}

#[test]
fn every_method_gives_a_torus_genus_one() {
    let f = Transformed::new(
        Box::new(Sdf::Torus {
            major: 1.0,
            minor: 0.35,
        }),
        Vec3::ZERO,
        Quat::from_rotation_x(0.7),
        Vec3::ONE,
    );
    for &method in Method::ALL {
        let (_, rep) = mesh(&f, 48, method);
        assert!(rep.is_closed_manifold(), "{method:?}:\n{rep}");
        assert_eq!(rep.genus(), Some(1), "{method:?}");
    }
}

/// A box turned so that its edges and corners fall between the grid's nodes.
fn turned_box() -> (Transformed, Quat, Vec3) {
    let rot = Quat::from_euler(glam::EulerRot::XYZ, 0.3, 0.5, 0.2);
    let half = Vec3::new(1.0, 0.7, 0.5);
    let f = Transformed::new(
        Box::new(Sdf::Box { half }),
        Vec3::new(0.05, -0.03, 0.02),
        rot,
        Vec3::ONE,
    );
    (f, rot, half)
}

#[test]
fn dual_contouring_keeps_a_boxs_corners_and_edges_sharp() {
    let (f, rot, half) = turned_box();
    let centre = Vec3::new(0.05, -0.03, 0.02);
    let corners: Vec<Vec3> = (0..8)
        .map(|c| {
            let s = Vec3::new(
                if c & 1 == 0 { -1.0 } else { 1.0 },
                if c & 2 == 0 { -1.0 } else { 1.0 },
                if c & 4 == 0 { -1.0 } else { 1.0 },
            );
            centre + rot * (s * half)
        })
        .collect();
    let cells = 40;
    let h = f.bounds().size().max_element() / cells as f32;
    let nearest = |m: &Mesh, c: Vec3| {
        m.positions
            .iter()
            .map(|p| Vec3::from(*p).distance(c))
            .fold(f32::INFINITY, f32::min)
    };
    let exact = 8.0 * (half.x * half.y * half.z) as f64;
    let (dc, dc_rep) = mesh(&f, cells, Method::Dc);
    let (mc, mc_rep) = mesh(&f, cells, Method::Mc33);
    assert!(dc_rep.is_closed_manifold(), "{dc_rep}");
    // A corner is hit when its cell has crossings on all three of its faces: six of the
    // eight here (the other two poke into cells whose edges the surface does not cross).
    let mut hit = 0;
    for &c in &corners {
        let (d, m) = (nearest(&dc, c), nearest(&mc, c));
        hit += (d < 0.02 * h) as u32;
        assert!(
            d < 0.3 * h,
            "dual contouring: corner {c} {d} away (cell {h})"
        );
        assert!(
            m > 0.1 * h,
            "marching cubes is not expected to hit corner {c}: {m}"
        );
    }
    assert!(hit >= 6, "dual contouring hit {hit} corners of 8");
    // Chopped edges and corners cost marching cubes volume; dual contouring keeps it.
    let (ed, em) = (
        (dc_rep.volume - exact).abs() / exact,
        (mc_rep.volume - exact).abs() / exact,
    );
    assert!(
        ed < 0.002 && ed < em / 4.0,
        "volume error: dc {ed:.5}, mc33 {em:.5}"
    );
    // Surface nets, which place vertices at the crossings' mean, round the corners off.
    let (sn, _) = mesh(&f, cells, Method::SurfaceNets);
    assert!(corners.iter().any(|&c| nearest(&sn, c) > 0.1 * h));
}

#[test]
fn every_method_meshes_a_scan_closed_in_world_units_also_through_a_mirrored_frame() {
    let vol = head_phantom([48, 56, 40], [0.9, 0.8, 1.1]).with_origin([-12.0, 30.5, 100.25]);
    // The same scan with its first axis mirrored: x is mirrored about the origin's x, -12.
    let mut flipped = vol.clone();
    let a = flipped.axes;
    flipped.axes = [[-a[0][0], -a[0][1], -a[0][2]], a[1], a[2]];
    let opts = |method| VolumeOptions {
        extract: ExtractOptions {
            method,
            normals: NormalMode::Gradient,
            ..Default::default()
        },
        inside: Inside::Above,
        close: true,
    };
    let skin_mc33 = validate(&extract_volume(&vol, SKIN_HU, &opts(Method::Mc33)).unwrap());
    for level in [SKIN_HU, BONE_HU] {
        for &method in Method::ALL {
            let what = format!("{method:?} at {level}");
            let m = extract_volume(&vol, level, &opts(method)).unwrap();
            let f = extract_volume(&flipped, level, &opts(method)).unwrap();
            let (r, rf) = (validate(&m), validate(&f));
            assert!(r.is_closed_manifold(), "{what}:\n{r}");
            assert!(rf.is_closed_manifold(), "{what} mirrored:\n{rf}");
            assert_eq!(r.component_count(), rf.component_count(), "{what}");
            // Outward (positive volume) both ways, the same solid mirrored.
            let dv = (rf.volume - r.volume) / r.volume;
            assert!(
                r.volume > 0.0 && dv.abs() < 1e-5,
                "{what}: mirrored volume {dv:e}"
            );
            let (b, bf) = (r.bbox.unwrap(), rf.bbox.unwrap());
            assert!(
                (bf.min[0] - (-24.0 - b.max[0])).abs() < 1e-3
                    && (bf.max[0] - (-24.0 - b.min[0])).abs() < 1e-3
                    && (bf.min[1] - b.min[1]).abs() < 1e-3,
                "{what}: {b:?} mirrored to {bf:?}"
            );
            // Normals turn with the frame: as many face outward both ways (DC's vertices on
            // a thin noisy bone sit where the grid's gradient and the faces disagree more).
            let (agree, agree_f) = (normals_agree(&m), normals_agree(&f));
            assert!(
                agree > 0.8 && (agree - agree_f).abs() < 0.01,
                "{what}: {agree} of normals face outward, {agree_f} mirrored"
            );
            if level == SKIN_HU {
                // The skin is smooth: every method encloses MC33's solid to within 1 % (2 %
                // for regularised tetrahedra, whose merged vertices sit at their clusters'
                // means, off the surface by up to a few hundredths of a voxel here).
                let most = if method == Method::Rmt { 0.02 } else { 0.01 };
                let dv = (r.volume - skin_mc33.volume) / skin_mc33.volume;
                assert!(dv.abs() < most, "{what}: volume {dv:.4} from MC33's");
                assert_eq!(r.component_count(), 1, "{what}");
            }
        }
    }
}

/// The share of vertices whose normal points the way of the faces around them.
fn normals_agree(m: &Mesh) -> f64 {
    let mut acc = vec![Vec3::ZERO; m.positions.len()];
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| Vec3::from(m.positions[i as usize]));
        let n = (b - a).cross(c - a);
        for &i in t {
            acc[i as usize] += n;
        }
    }
    let good = acc
        .iter()
        .zip(&m.normals)
        .filter(|(f, n)| f.dot(Vec3::from(**n)) > 0.0)
        .count();
    good as f64 / m.positions.len().max(1) as f64
}

#[test]
fn regularised_tetrahedra_keep_the_topology_with_far_fewer_better_triangles() {
    use blobby::mesh::quality::triangle_quality;
    let torus = Transformed::new(
        Box::new(Sdf::Torus {
            major: 1.0,
            minor: 0.35,
        }),
        Vec3::ZERO,
        Quat::from_rotation_x(0.7),
        Vec3::ONE,
    );
    let (box_field, _, _) = turned_box();
    for (name, f) in [("torus", &torus as &dyn Field), ("box", &box_field)] {
        for cells in [24, 48] {
            let (mt, mt_rep) = mesh(f, cells, Method::Mt5);
            let (rmt, rmt_rep) = mesh(f, cells, Method::Rmt);
            let what = format!("{name} at {cells}");
            assert!(rmt_rep.is_closed_manifold(), "{what}:\n{rmt_rep}");
            assert_eq!(rmt_rep.genus(), mt_rep.genus(), "{what}");
            assert_eq!(
                rmt_rep.component_count(),
                mt_rep.component_count(),
                "{what}"
            );
            // The paper reports about 70 % fewer triangles than marching tetrahedra.
            let kept = rmt.triangles.len() as f64 / mt.triangles.len() as f64;
            assert!(kept < 0.4, "{what}: {kept:.3} of the triangles kept");
            let (q, q_mt) = (triangle_quality(&rmt), triangle_quality(&mt));
            assert!(
                q.min_angle_p5 > 1.5 * q_mt.min_angle_p5,
                "{what}: smallest angles {q:?} against {q_mt:?}"
            );
            let dv = (rmt_rep.volume - mt_rep.volume) / mt_rep.volume;
            assert!(dv.abs() < 0.02, "{what}: volume {dv:.4} from mt5's");
        }
    }
}

#[test]
fn every_method_refuses_values_that_cannot_be_meshed() {
    use blobby::extract::{ExtractError, extract};
    use blobby::grid::Grid3;
    use blobby::sample::DenseSource;
    let dims = [6u32, 6, 6];
    let grid = Grid3 {
        origin: Vec3::ZERO,
        spacing: Vec3::ONE,
        dims,
    };
    let mut values: Vec<f32> = (0..216)
        .map(|i| {
            let p = Vec3::new((i % 6) as f32, ((i / 6) % 6) as f32, (i / 36) as f32);
            p.distance(Vec3::splat(2.5)) - 1.5
        })
        .collect();
    values[100] = f32::NAN;
    let src = DenseSource::new(grid, &values).unwrap();
    for &method in Method::ALL {
        let opts = ExtractOptions {
            method,
            ..Default::default()
        };
        match extract(&src, &opts) {
            Err(ExtractError::Input(m)) => assert!(m.contains("not finite"), "{method:?}: {m}"),
            other => panic!("{method:?}: {:?}", other.map(|(m, _)| m.triangles.len())),
        }
    }
}

/// The scenes of `examples/` and Blender's anchors (`tests/data/blender/`), built.
fn scene_fields() -> Vec<(String, Box<dyn Field>)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut paths: Vec<_> = ["../../examples", "tests/data/blender"]
        .iter()
        .flat_map(|d| std::fs::read_dir(root.join(d)).expect("a folder of scenes"))
        .map(|e| e.expect("an entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let scene = blobby::scene::load(&p).expect("a scene");
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, scene.build().expect("a field"))
        })
        .collect()
}

#[test]
fn continuation_finds_every_component_and_gives_mc33s_mesh_on_every_scene() {
    // Seeded from the elements (and the low points between weak ones), then from the blocks
    // no found surface enters: the same cells as MC33 over the whole grid, so the same mesh.
    let scenes = scene_fields();
    assert!(scenes.len() >= 9, "{} scenes", scenes.len());
    for (name, field) in &scenes {
        for res in [Resolution::Cells(48), Resolution::Cells(97)] {
            let opts = |method| ExtractOptions {
                method,
                field_sampling: FieldSampling::Bricks,
                ..Default::default()
            };
            let mc33 = extract_field(field.as_ref(), res, &opts(Method::Mc33)).unwrap();
            let cont = extract_field(field.as_ref(), res, &opts(Method::Continuation)).unwrap();
            let r = validate(&cont);
            assert!(r.is_closed_manifold(), "{name} {res:?}: {r}");
            assert_eq!(
                r.component_count(),
                validate(&mc33).component_count(),
                "{name} {res:?}"
            );
            if let Some(d) = cont.difference(&mc33, 1e-6) {
                panic!("{name} {res:?}: continuation is not MC33's mesh: {d}");
            }
        }
    }
}

#[test]
fn a_blob_between_the_nodes_is_found_from_the_seeds_and_meshed_closed() {
    // Two weak balls (neither centre inside) make a blob about 0.2 across around their
    // midpoint; a big ball stands apart. At cube size 0.2 no node is inside the blob.
    let scene = blobby::scene::parse(
        r#"
[[group]]
kernel = "blender"
threshold = 0.6
element = [
  { center = [0, 0, 0], radius = 1.0, stiffness = 0.41 },
  { center = [0.5543277195067721, 0.22961005941905386, 0], radius = 1.0, stiffness = 0.41 },
  { center = [4, 0, 0], radius = 1.5 },
]
"#,
        "blob.toml",
    )
    .unwrap();
    let field = scene.build().unwrap();
    let fine = extract_field(
        field.as_ref(),
        Resolution::CellSize(0.01),
        &Default::default(),
    )
    .unwrap();
    let fine_rep = validate(&fine);
    assert_eq!(fine_rep.component_count(), 2, "{fine_rep}");
    let blob_volume = fine_rep.volume
        - validate(
            &extract_field(
                &blobby::scene::parse(
                    "[[group]]\nkernel = \"blender\"\nthreshold = 0.6\nelement = [{ center = [4, 0, 0], radius = 1.5 }]\n",
                    "ball.toml",
                )
                .unwrap()
                .build()
                .unwrap(),
                Resolution::CellSize(0.01),
                &Default::default(),
            )
            .unwrap(),
        )
        .volume;
    assert!(blob_volume > 0.001, "{blob_volume}");
    for &method in Method::ALL {
        // The dual methods' rules read past a cell: they do not look for blobs.
        let looks = !matches!(method, Method::SurfaceNets | Method::Dc);
        for asked in [true, false] {
            let find_blobs = asked && looks;
            let opts = ExtractOptions {
                method,
                find_blobs: asked,
                ..Default::default()
            };
            // Nodes 0.1 off the blob's centre along every axis: all outside it.
            let mid = Vec3::new(0.277_163_86, 0.114_805_03, 0.0);
            let grid = blobby::grid::Grid3 {
                origin: mid - Vec3::splat(2.1),
                spacing: Vec3::splat(0.2),
                dims: [44, 22, 22],
            };
            let src = blobby::sample::FieldSource::new(field.as_ref(), grid);
            let (m, stats) = blobby::extract::extract(&src, &opts).unwrap();
            let r = validate(&m);
            let what = format!("{method:?}, find_blobs {find_blobs}");
            assert!(r.is_closed_manifold(), "{what}: {r}");
            assert_eq!(r.component_count(), 1 + find_blobs as usize, "{what}: {r}");
            assert_eq!(stats.blobs.added, find_blobs as u64, "{what}");
            assert_eq!(m.normals.len(), m.positions.len(), "{what}");
            if find_blobs {
                // The blob's own volume, from the mesh less the big ball's.
                let ball: f64 = r.components.iter().map(|c| c.volume).fold(0.0, f64::max);
                let blob = r.volume - ball;
                assert!(
                    (blob - blob_volume).abs() < 0.35 * blob_volume,
                    "{what}: blob {blob} against {blob_volume}"
                );
            }
        }
    }
}

#[test]
fn refining_on_the_field_puts_the_vertices_on_the_surface_and_keeps_the_mesh() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/blender");
    let load = |name: &str| {
        blobby::scene::load(&root.join(name))
            .unwrap()
            .build()
            .unwrap()
    };
    // The mean distance of the vertices from the surface, to first order.
    let off = |f: &dyn Field, m: &Mesh| {
        m.positions
            .iter()
            .map(|&p| {
                let p = Vec3::from(p);
                (f.value(p) / f.gradient(p).length().max(1e-6)).abs() as f64
            })
            .sum::<f64>()
            / m.positions.len() as f64
    };
    let few = load("few.toml");
    for method in [Method::Mc33, Method::Classic, Method::Continuation] {
        let opts = |refine_steps| ExtractOptions {
            method,
            refine_steps,
            ..Default::default()
        };
        let plain = extract_field(few.as_ref(), Resolution::CellSize(0.1), &opts(0)).unwrap();
        let refined = extract_field(few.as_ref(), Resolution::CellSize(0.1), &opts(4)).unwrap();
        assert_eq!(
            plain.triangles, refined.triangles,
            "{method:?}: the same connectivity"
        );
        let r = validate(&refined);
        assert!(r.is_closed_manifold(), "{method:?}: {r}");
        let (a, b) = (off(few.as_ref(), &plain), off(few.as_ref(), &refined));
        assert!(
            b < a / 20.0,
            "{method:?}: vertices {a} then {b} from the surface"
        );
    }
    // A small blob, whose field is far from linear over a cell: its area nearer the truth.
    let blob = load("seedmiss.toml");
    let area = |cell: f32, refine_steps| {
        let opts = ExtractOptions {
            refine_steps,
            ..Default::default()
        };
        validate(&extract_field(blob.as_ref(), Resolution::CellSize(cell), &opts).unwrap()).area
    };
    let truth = area(0.004, 0);
    let (plain, refined) = (area(0.05, 0), area(0.05, 3));
    assert!(
        (refined - truth).abs() < 0.7 * (plain - truth).abs(),
        "area {plain} then {refined}, against {truth}"
    );
}

#[test]
fn the_octree_merges_flat_cells_without_cracks() {
    // A large sphere and a box: flat enough for leaves of several sizes, which must meet
    // without cracks (closed), with fewer triangles than the same tetrahedra on the uniform
    // grid and the area still right.
    let r = 1.7f64;
    let sphere = Transformed::new(
        Box::new(Sdf::Sphere { radius: r as f32 }),
        Vec3::new(0.1, -0.2, 0.05),
        Quat::IDENTITY,
        Vec3::ONE,
    );
    let (turned, _, _) = turned_box();
    let cases: [(&dyn Field, f64); 2] = [(&sphere, 4.0 * PI * r * r), (&turned, 0.0)];
    for (f, area) in cases {
        let (oct, oct_rep) = mesh(f, 64, Method::Octree);
        let (mt6, mt6_rep) = mesh(f, 64, Method::Mt6);
        assert!(oct_rep.is_closed_manifold(), "{oct_rep}");
        assert_eq!(oct_rep.component_count(), 1);
        assert_eq!(oct_rep.genus(), Some(0));
        assert!(
            (oct.triangles.len() as f64) < 0.95 * mt6.triangles.len() as f64,
            "{} against {}",
            oct.triangles.len(),
            mt6.triangles.len()
        );
        let want = if area > 0.0 { area } else { mt6_rep.area };
        assert!(
            (oct_rep.area - want).abs() / want < 0.01,
            "area {} against {want}",
            oct_rep.area
        );
    }
}
