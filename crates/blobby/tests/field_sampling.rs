//! Fields sampled brick by brick and into one dense array (then meshed in row passes) give
//! the same mesh: the same triangles at the same points, the same normals, closed manifolds.

use blobby::Vec3;
use blobby::extract::{
    ExtractError, ExtractOptions, FieldSampling, Method, NormalMode, extract, extract_field_into,
    extract_field_stats,
};
use blobby::field::Field;
use blobby::grid::{Grid3, Resolution};
use blobby::mesh::{Mesh, validate};
use blobby::sample::FieldSource;
use blobby::scene;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

fn opts(method: Method, normals: NormalMode, sampling: FieldSampling) -> ExtractOptions {
    ExtractOptions {
        method,
        normals,
        field_sampling: sampling,
        ..Default::default()
    }
}

/// Meshes `field` on `grid` both ways and checks that the meshes agree; returns the dense one.
fn agree(field: &dyn Field, grid: Grid3, method: Method, what: &str) -> Mesh {
    let src = FieldSource::new(field, grid);
    let o = |s| opts(method, NormalMode::Gradient, s);
    let (b, sb) = extract(&src, &o(FieldSampling::Bricks)).unwrap();
    let (d, sd) = extract(&src, &o(FieldSampling::Dense)).unwrap();
    assert!(!b.triangles.is_empty(), "{what}");
    assert!(!b.normals.is_empty(), "{what}");
    if let Some(e) = b.difference(&d, 1e-5) {
        panic!("{what}: {e}");
    }
    assert_eq!(sb.surface_cells, sd.surface_cells, "{what}");
    assert_eq!(
        sb.boundary_crossings > 0,
        sd.boundary_crossings > 0,
        "{what}"
    );
    d
}

fn example(name: &str) -> Box<dyn Field> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    let s = scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
    s.build().unwrap_or_else(|e| panic!("{e}"))
}

/// The bundled scenes (metaballs of every type, negative elements, SDF primitives and CSG),
/// at sizes that are and are not multiples of a brick: the same mesh either way, closed.
#[test]
fn bricks_and_dense_arrays_give_the_same_mesh() {
    for name in ["blobs.toml", "meta-types.toml", "csg.toml", "figure.toml"] {
        let field = example(name);
        for (cells, method) in [
            (40, Method::Mc33),
            (57, Method::Classic),
            (64, Method::Mc33),
        ] {
            let grid = Grid3::fit(&field.bounds(), Resolution::Cells(cells), 1).unwrap();
            let what = format!("{name} {cells} {method:?} {:?}", grid.dims);
            let m = agree(&*field, grid, method, &what);
            let r = validate(&m);
            assert!(r.is_closed_manifold(), "{what}: {r}");
        }
    }
}

/// Grids cut through the surface (open meshes), with node counts along z of 8n + 1 (the
/// last node layer its own chunk), 8n + 2, 8n (the last brick one cell short) and 8n + 5,
/// and large inside regions: a sphere that fills most of the grid, whose inner bricks are
/// ruled out whole, and grids whose top node layer (its own chunk) cuts through the
/// sphere's inside.
#[test]
fn cut_grids_and_inside_regions_agree() {
    let field = example("csg.toml");
    let b = field.bounds();
    let size = b.size();
    for (n, dims) in [[33u32, 20, 17], [9, 9, 10], [70, 19, 24], [40, 27, 29]]
        .into_iter()
        .enumerate()
    {
        // A grid over the middle of the bounds: the surface crosses its faces.
        let spacing = size * 0.6 / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
        let grid = Grid3 {
            origin: b.min + size * 0.2,
            spacing,
            dims,
        };
        for method in [Method::Mc33, Method::Classic] {
            agree(&*field, grid, method, &format!("cut {n} {method:?}"));
        }
    }
    let sphere = blobby::field::Sdf::Sphere { radius: 1.0 };
    for cells in [48, 64] {
        let grid = Grid3::fit(&sphere.bounds(), Resolution::Cells(cells), 1).unwrap();
        let m = agree(&sphere, grid, Method::Mc33, &format!("sphere {cells}"));
        let r = validate(&m);
        assert!(r.is_closed_manifold() && r.genus() == Some(0), "{r}");
        let v = 4.0 / 3.0 * std::f64::consts::PI;
        assert!((r.volume - v).abs() < 0.01 * v, "{r}");
    }
    // The lower part of the sphere on a grid of 8n + 1 node layers whose top layer, z = 0.3,
    // lies inside over most of its area: the bricks below it that are wholly inside hand
    // their constant up to that layer.
    for (nxy, nz) in [(60u32, 33u32), (45, 17)] {
        let h = 2.4 / (nxy - 1) as f32;
        let grid = Grid3 {
            origin: Vec3::new(-1.2, -1.2, -1.2),
            spacing: Vec3::new(h, h, 1.5 / (nz - 1) as f32),
            dims: [nxy, nxy, nz],
        };
        let m = agree(&sphere, grid, Method::Mc33, &format!("capped sphere {nz}"));
        assert!(validate(&m).boundary_edges > 0);
    }
}

/// `Auto` samples small, well-filled grids densely and sparse or large ones brick by brick:
/// the counters say which (the row passes count no field evaluations of their own, and the
/// bricks are the same); a dense array over the memory limit is refused, and a cancelled
/// extraction ends in an error.
#[test]
fn auto_picks_and_limits_hold() {
    let field = example("blobs.toml");
    let auto = opts(Method::Mc33, NormalMode::None, FieldSampling::Auto);
    let (a, sa) = extract_field_stats(&*field, Resolution::Cells(64), &auto).unwrap();
    let bricks = opts(Method::Mc33, NormalMode::None, FieldSampling::Bricks);
    let (b, sb) = extract_field_stats(&*field, Resolution::Cells(64), &bricks).unwrap();
    assert_eq!(a.triangle_soup(), b.triangle_soup());
    assert_eq!(sa.evaluated, sb.evaluated);
    assert!(sa.row_passes && !sb.row_passes);
    // One small ball in a large box: the bricks it may cross are far less than a fifth of
    // the grid, so Auto goes brick by brick.
    let mut g = blobby::field::MetaGroup::new(blobby::field::Kernel::Wyvill, 0.5);
    g.push(blobby::field::MetaElement::ball(Vec3::ZERO, 0.5));
    let ball = g.build();
    let grid = Grid3 {
        origin: Vec3::splat(-4.0),
        spacing: Vec3::splat(8.0 / 96.0),
        dims: [97; 3],
    };
    let src = FieldSource::new(&ball, grid);
    let (_, s) = extract(&src, &auto).unwrap();
    assert!(!s.row_passes);
    // Grid-difference normals: Auto goes brick by brick, and Dense is refused (the array
    // holds constants where the surface cannot be).
    let grid_normals = opts(Method::Mc33, NormalMode::Grid, FieldSampling::Auto);
    let (g, sg) = extract_field_stats(&*field, Resolution::Cells(64), &grid_normals).unwrap();
    assert!(!sg.row_passes);
    assert_eq!(g.triangle_soup(), a.triangle_soup());
    let dense_grid = opts(Method::Mc33, NormalMode::Grid, FieldSampling::Dense);
    match extract_field_stats(&*field, Resolution::Cells(64), &dense_grid) {
        Err(ExtractError::Input(e)) => assert!(e.contains("grid differences"), "{e}"),
        other => panic!("expected an input error, got {:?}", other.map(|m| m.1)),
    }
    // A dense array over the memory limit.
    let small = ExtractOptions {
        memory_limit: 1 << 20,
        ..opts(Method::Mc33, NormalMode::None, FieldSampling::Dense)
    };
    match extract(&src, &small) {
        Err(ExtractError::Grid(e)) => assert!(e.to_string().contains("memory"), "{e}"),
        other => panic!("expected a memory error, got {:?}", other.map(|m| m.1)),
    }
    // Cancelled before it starts.
    let cancelled = ExtractOptions {
        cancel: Some(Arc::new(AtomicBool::new(true))),
        ..opts(Method::Mc33, NormalMode::None, FieldSampling::Dense)
    };
    assert!(matches!(
        extract(&src, &cancelled),
        Err(ExtractError::Cancelled)
    ));
}

/// A field sampled into a dense array gives the same bytes on one thread and on several.
#[test]
fn dense_sampling_does_not_depend_on_threads() {
    let field = example("figure.toml");
    let o = opts(Method::Mc33, NormalMode::Gradient, FieldSampling::Dense);
    let meshes: Vec<Mesh> = [1, 2, 3]
        .into_iter()
        .map(|threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                extract_field_stats(&*field, Resolution::Cells(70), &o)
                    .unwrap()
                    .0
            })
        })
        .collect();
    assert!(meshes[0].triangles.len() > 1000);
    for m in &meshes[1..] {
        assert_eq!(m.positions, meshes[0].positions);
        assert_eq!(m.triangles, meshes[0].triangles);
        assert_eq!(m.normals, meshes[0].normals);
    }
}

/// Meshing into a mesh used before (larger or smaller, with other normals), brick by brick
/// and through a dense array, gives the mesh a new one gets, to the byte.
#[test]
fn meshing_into_a_used_mesh_is_the_same() {
    let bits = |m: &Mesh| {
        let f = |v: &[[f32; 3]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        (f(&m.positions), m.triangles.clone(), f(&m.normals))
    };
    let mut kept = Mesh::new();
    for (name, cells, normals, sampling) in [
        (
            "figure.toml",
            60,
            NormalMode::Gradient,
            FieldSampling::Bricks,
        ),
        ("blobs.toml", 24, NormalMode::None, FieldSampling::Bricks),
        ("csg.toml", 50, NormalMode::Faces, FieldSampling::Dense),
        ("figure.toml", 70, NormalMode::Grid, FieldSampling::Bricks),
        ("blobs.toml", 40, NormalMode::Gradient, FieldSampling::Dense),
        (
            "meta-types.toml",
            30,
            NormalMode::None,
            FieldSampling::Dense,
        ),
    ] {
        let field = example(name);
        let o = opts(Method::Mc33, normals, sampling);
        let res = Resolution::Cells(cells);
        let (fresh, s1) = extract_field_stats(field.as_ref(), res, &o).unwrap();
        let s2 = extract_field_into(field.as_ref(), res, &o, &mut kept).unwrap();
        assert!(!fresh.triangles.is_empty(), "{name}");
        assert!(
            bits(&fresh) == bits(&kept),
            "{name} {cells} {normals:?} {sampling:?}"
        );
        assert_eq!(s1.row_passes, s2.row_passes, "{name}");
        assert_eq!(s1.row_passes, sampling == FieldSampling::Dense, "{name}");
    }
}
