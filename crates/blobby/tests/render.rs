//! Ray-cast pictures: silhouettes against analytic discs, determinism, bad options.

use blobby::Vec3;
use blobby::field::{Field, Kernel, MetaElement, MetaGroup, MetaKind, Sdf};
use blobby::render::{Camera, Image, RenderError, RenderOptions, render};

/// The share of the union of two pixel masks that both hold.
fn iou(a: &[bool], b: &[bool]) -> f64 {
    let both = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let either = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    both as f64 / either.max(1) as f64
}

/// The pixels whose centre lies inside the perspective image of a sphere of radius `r` at
/// distance `d` straight ahead, in a `side`-pixel square image of vertical field of view
/// `fov` degrees.
fn disc(side: u32, r: f32, d: f32, fov: f32) -> Vec<bool> {
    let alpha = (r / d).asin();
    let radius = alpha.tan() / (fov.to_radians() * 0.5).tan() * side as f32 * 0.5;
    let c = side as f32 * 0.5;
    (0..side * side)
        .map(|i| {
            let (x, y) = ((i % side) as f32 + 0.5, (i / side) as f32 + 0.5);
            ((x - c).powi(2) + (y - c).powi(2)).sqrt() < radius
        })
        .collect()
}

fn looking_at_origin(distance: f32, fov: f32) -> Camera {
    Camera {
        eye: Vec3::new(0.0, -distance, 0.0),
        target: Vec3::ZERO,
        up: Vec3::Z,
        fov_y: fov,
    }
}

fn silhouette(field: &dyn Field, camera: Camera, side: u32) -> Vec<bool> {
    let opts = RenderOptions {
        width: side,
        height: side,
        samples: 3,
        camera: Some(camera),
        ..Default::default()
    };
    let image = render(field, &opts).unwrap();
    // Depth and normals where the surface is, nothing elsewhere.
    for k in 0..image.coverage.len() {
        let hit = image.coverage[k] > 0.0;
        assert_eq!(image.depth[k].is_finite(), hit);
        assert_eq!(image.normals[k] != Vec3::ZERO, hit);
    }
    image.coverage.iter().map(|&c| c > 0.5).collect()
}

#[test]
fn a_spheres_silhouette_is_the_analytic_disc() {
    let side = 512;
    let sphere = Sdf::Sphere { radius: 1.0 };
    let got = silhouette(&sphere, looking_at_origin(6.0, 30.0), side);
    let want = disc(side, 1.0, 6.0, 30.0);
    let score = iou(&got, &want);
    assert!(score > 0.995, "intersection over union {score}");
    // At the image's centre the sphere is 5 away and faces the eye.
    let image = render(
        &sphere,
        &RenderOptions {
            width: 65,
            height: 65,
            samples: 1,
            camera: Some(looking_at_origin(6.0, 30.0)),
            ..Default::default()
        },
    )
    .unwrap();
    let centre = 32 * 65 + 32;
    assert!(
        (image.depth[centre] - 5.0).abs() < 1e-3,
        "{}",
        image.depth[centre]
    );
    assert!((image.normals[centre] - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-3);
}

#[test]
fn a_metaballs_silhouette_is_its_analytic_disc() {
    // One Blender ball: stiffness s (1 - r²/R²)³ = threshold at r = R sqrt(1 - (t/s)^(1/3)).
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    let mut e = MetaElement::new(MetaKind::Ball, Vec3::ZERO);
    e.radius = 2.0;
    e.stiffness = 2.0;
    g.push(e);
    let field = g.build();
    let r = 2.0 * (1.0 - (0.6f32 / 2.0).cbrt()).sqrt();
    let side = 512;
    let got = silhouette(&field, looking_at_origin(8.0, 25.0), side);
    let want = disc(side, r, 8.0, 25.0);
    let score = iou(&got, &want);
    assert!(score > 0.99, "intersection over union {score} (radius {r})");
}

fn picture(threads: usize) -> Image {
    let scene = blobby::scene::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/blobs.toml"),
    )
    .unwrap();
    let field = scene.build().unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let opts = RenderOptions {
        width: 96,
        height: 64,
        ..Default::default()
    };
    pool.install(|| render(field.as_ref(), &opts).unwrap())
}

#[test]
fn one_and_two_threads_give_the_same_picture_and_it_is_a_png() {
    let one = picture(1);
    let two = picture(2);
    assert!(one == two, "the pictures differ");
    let on = one.coverage.iter().filter(|&&c| c > 0.0).count();
    assert!(on > 300 && on < 96 * 64 - 300, "{on} pixels on the surface");
    // Lit and shaded: the surface is not one flat colour.
    let shades: std::collections::BTreeSet<[u8; 3]> = one
        .rgb
        .chunks(3)
        .zip(&one.coverage)
        .filter(|(_, c)| **c == 1.0)
        .map(|(p, _)| [p[0], p[1], p[2]])
        .collect();
    assert!(shades.len() > 50, "{} shades", shades.len());
    let mut bytes = Vec::new();
    one.write_png(&mut bytes).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (96, 64));
    assert_eq!(&buf[..info.buffer_size()], &one.rgb[..]);
}

#[test]
fn bad_options_are_refused_before_any_work() {
    let sphere = Sdf::Sphere { radius: 1.0 };
    let input = |opts: RenderOptions, needle: &str| match render(&sphere, &opts) {
        Err(RenderError::Input(m)) => assert!(m.contains(needle), "{m:?} lacks {needle:?}"),
        other => panic!("expected an input error with {needle:?}, got {other:?}"),
    };
    let base = RenderOptions {
        width: 32,
        height: 32,
        ..Default::default()
    };
    input(
        RenderOptions {
            width: 0,
            ..base.clone()
        },
        "0 x 32",
    );
    input(
        RenderOptions {
            width: 100_000,
            height: 100_000,
            ..base.clone()
        },
        "100000 x 100000",
    );
    input(
        RenderOptions {
            samples: 0,
            ..base.clone()
        },
        "samples",
    );
    input(
        RenderOptions {
            camera: Some(looking_at_origin(0.5, 30.0)),
            ..base.clone()
        },
        "inside the surface",
    );
    input(
        RenderOptions {
            camera: Some(Camera {
                fov_y: 180.0,
                ..looking_at_origin(5.0, 30.0)
            }),
            ..base.clone()
        },
        "field of view",
    );
    input(
        RenderOptions {
            camera: Some(Camera {
                up: Vec3::Y,
                ..looking_at_origin(5.0, 30.0)
            }),
            ..base.clone()
        },
        "up direction",
    );
    // An unbounded field needs a camera, and with one it renders.
    let plane = Sdf::Plane {
        normal: Vec3::Z,
        offset: 0.0,
    };
    match render(&plane, &base) {
        Err(RenderError::Input(m)) => assert!(m.contains("unbounded"), "{m}"),
        other => panic!("{other:?}"),
    }
    let above = RenderOptions {
        camera: Some(Camera {
            eye: Vec3::new(0.0, -4.0, 1.0),
            target: Vec3::new(0.0, 0.0, 1.0),
            up: Vec3::Z,
            fov_y: 40.0,
        }),
        ..base.clone()
    };
    let image = render(&plane, &above).unwrap();
    // Looking level: the lower half of the picture sees the plane, the upper half the sky.
    let row = |y: usize| &image.coverage[y * 32..(y + 1) * 32];
    assert!((17..32).all(|y| row(y).iter().all(|&c| c == 1.0)));
    assert!((0..15).all(|y| row(y).iter().all(|&c| c == 0.0)));
}

#[test]
fn a_turntable_orbits_the_target_about_up() {
    let c = Camera {
        eye: Vec3::new(0.0, -5.0, 2.0),
        target: Vec3::new(0.0, 0.0, 1.0),
        up: Vec3::Z,
        fov_y: 35.0,
    };
    let quarter = c.orbit(std::f32::consts::FRAC_PI_2);
    assert!(
        (quarter.eye - Vec3::new(5.0, 0.0, 2.0)).length() < 1e-5,
        "{:?}",
        quarter.eye
    );
    assert_eq!(quarter.target, c.target);
    let full = c.orbit(std::f32::consts::TAU);
    assert!((full.eye - c.eye).length() < 1e-5);
}

#[test]
fn progress_counts_every_row_once() {
    use std::sync::{Arc, Mutex};
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    let opts = RenderOptions {
        width: 24,
        height: 17,
        samples: 1,
        camera: Some(looking_at_origin(6.0, 30.0)),
        progress: Some(Arc::new(move |done, all| {
            log.lock().unwrap().push((done, all))
        })),
        ..Default::default()
    };
    render(&Sdf::Sphere { radius: 1.0 }, &opts).unwrap();
    let mut got = seen.lock().unwrap().clone();
    got.sort_unstable();
    assert_eq!(got, (1..=17).map(|k| (k, 17)).collect::<Vec<_>>());
}

/// A distance field (SDF primitives and CSG) sphere-traced and cast by value ranges gives
/// the same picture: the same silhouette, and shading within rounding.
#[test]
fn sphere_tracing_and_ranges_agree_on_a_distance_field() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/shapes.toml");
    let field = blobby::scene::load(&path).unwrap().build().unwrap();
    assert_eq!(field.lipschitz(), Some(1.0));
    let shot = |sphere_tracing: bool| {
        render(
            field.as_ref(),
            &RenderOptions {
                width: 160,
                height: 120,
                samples: 2,
                sphere_tracing,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let (a, b) = (shot(true), shot(false));
    let mask = |i: &Image| i.coverage.iter().map(|&c| c > 0.5).collect::<Vec<_>>();
    let score = iou(&mask(&a), &mask(&b));
    assert!(score > 0.995, "intersection over union {score}");
    let p = psnr(&a, &b);
    assert!(p > 40.0, "PSNR {p} dB");
    assert!(a.coverage.iter().filter(|&&c| c > 0.0).count() > 2000);
}

fn examples() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn psnr(a: &Image, b: &Image) -> f64 {
    let mse = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / a.rgb.len() as f64;
    10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
}

/// Every bundled scene ray-cast and its mesh (at the scene's resolution) rasterized, from the
/// same camera: the silhouettes agree (intersection over union at least 0.99 at 512 pixels)
/// and so, roughly, does the shading, shadows included.
#[test]
fn ray_cast_scenes_and_their_rasterized_meshes_agree() {
    use blobby::extract::{ExtractOptions, extract_field};
    use blobby::render::render_mesh;
    let mut names: Vec<String> = std::fs::read_dir(examples())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 6, "{names:?}");
    for name in &names {
        let scene = blobby::scene::load(&examples().join(name)).unwrap();
        let field = scene.build().unwrap();
        let mesh = extract_field(
            field.as_ref(),
            scene.resolution_or_default(),
            &ExtractOptions::default(),
        )
        .unwrap();
        let mut opts = RenderOptions {
            width: 512,
            height: 512,
            samples: 2,
            ..Default::default()
        };
        opts.camera = Some(blobby::render::camera_for(field.as_ref(), &opts).unwrap());
        let cast = render(field.as_ref(), &opts).unwrap();
        let drawn = render_mesh(&mesh, &opts, false).unwrap();
        let mask = |i: &Image| i.coverage.iter().map(|&c| c > 0.5).collect::<Vec<_>>();
        let score = iou(&mask(&cast), &mask(&drawn));
        assert!(score >= 0.99, "{name}: intersection over union {score}");
        let p = psnr(&cast, &drawn);
        eprintln!("{name}: intersection over union {score:.4}, PSNR {p:.1} dB");
        assert!(p > 33.0, "{name}: PSNR {p} dB");
        assert!(
            cast.coverage.iter().filter(|&&c| c > 0.0).count() > 5000,
            "{name}"
        );
    }
}

/// A rasterized sphere mesh: the analytic disc, the same picture with one thread or many, a
/// wireframe that darkens only near edges, and bad meshes refused.
#[test]
fn a_rasterized_sphere_is_the_disc_and_bad_meshes_are_refused() {
    use blobby::extract::{ExtractOptions, extract_field};
    use blobby::render::render_mesh;
    let mesh = extract_field(
        &Sdf::Sphere { radius: 1.0 },
        blobby::grid::Resolution::Cells(96),
        &ExtractOptions::default(),
    )
    .unwrap();
    let side = 512;
    let opts = RenderOptions {
        width: side,
        height: side,
        samples: 3,
        camera: Some(looking_at_origin(6.0, 30.0)),
        ..Default::default()
    };
    let image = render_mesh(&mesh, &opts, false).unwrap();
    let got: Vec<bool> = image.coverage.iter().map(|&c| c > 0.5).collect();
    let score = iou(&got, &disc(side, 1.0, 6.0, 30.0));
    assert!(score > 0.99, "intersection over union {score}");
    let centre = (side / 2 * side + side / 2) as usize;
    assert!(
        (image.depth[centre] - 5.0).abs() < 2e-3,
        "{}",
        image.depth[centre]
    );
    assert!((image.normals[centre] - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-2);
    let small = RenderOptions {
        width: 96,
        height: 80,
        samples: 2,
        ..Default::default()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| render_mesh(&mesh, &small, true).unwrap());
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| render_mesh(&mesh, &small, true).unwrap());
    assert_eq!(one, two);
    let plain = render_mesh(&mesh, &small, false).unwrap();
    let darker = one
        .rgb
        .chunks(3)
        .zip(plain.rgb.chunks(3))
        .filter(|(w, p)| {
            w.iter().map(|&c| c as u32).sum::<u32>() < p.iter().map(|&c| c as u32).sum::<u32>()
        })
        .count();
    let lighter = one
        .rgb
        .iter()
        .zip(&plain.rgb)
        .filter(|(w, p)| w > p)
        .count();
    assert!(darker > 300, "{darker} pixels darkened by the wireframe");
    assert_eq!(lighter, 0);
    let mut broken = mesh.clone();
    broken.triangles.push([0, 1, 1_000_000]);
    let e = render_mesh(&broken, &small, false).unwrap_err().to_string();
    assert!(e.contains("triangle") && e.contains("1000000"), "{e}");
    let mut broken = mesh.clone();
    broken.positions[3][1] = f32::NAN;
    let e = render_mesh(&broken, &small, false).unwrap_err().to_string();
    assert!(e.contains("vertex 3"), "{e}");
}

/// Direct volume rendering of the head phantom: the skull where the phantom puts it (the
/// isosurface ray-cast from the scan agrees, and the centre's depth is the skull's front), a
/// maximum intensity projection bright through the skull, and transfer function files read
/// or refused with the line.
#[test]
fn volume_renderings_of_the_head_phantom_show_its_skull() {
    use blobby::render::{Scan, ScanField, TransferFunction, VolumeStyle, render_volume};
    // 64 voxels of 3 mm: the phantom's unit cube is 94.5 mm each side of the origin, the
    // skull's front (semi-axis 0.92 along y) at y = -86.94 mm.
    let vol = blobby::phantom::head_phantom([64, 64, 64], [3.0; 3]);
    let scan = Scan::new(&vol).unwrap();
    let opts = RenderOptions {
        width: 96,
        height: 96,
        samples: 1,
        camera: Some(looking_at_origin(600.0, 30.0)),
        ..Default::default()
    };
    let bone = TransferFunction::preset("ct-bone", scan.value_range).unwrap();
    let dvr = render_volume(&scan, &VolumeStyle::Direct(bone), &opts).unwrap();
    let iso = render(
        &ScanField::new(&scan, blobby::phantom::BONE_HU as f32),
        &opts,
    )
    .unwrap();
    let mask = |i: &Image| i.coverage.iter().map(|&c| c > 0.5).collect::<Vec<_>>();
    let score = iou(&mask(&dvr), &mask(&iso));
    assert!(score > 0.95, "intersection over union {score}");
    let centre = 48 * 96 + 48;
    let front = 600.0 - 0.92 * 94.5;
    for (what, d) in [
        ("volume", dvr.depth[centre]),
        ("isosurface", iso.depth[centre]),
    ] {
        assert!(
            (d - front).abs() < 4.5,
            "{what}: depth {d}, the skull at {front}"
        );
    }
    assert_eq!(dvr.coverage[0], 0.0, "a corner sees past the head");
    let mip = render_volume(
        &scan,
        &VolumeStyle::MaximumIntensity {
            window: scan.value_range,
        },
        &opts,
    )
    .unwrap();
    let grey = |i: &Image, k: usize| i.rgb[3 * k] as u32;
    assert!(grey(&mip, centre) > 200, "{}", grey(&mip, centre));
    let tf =
        TransferFunction::parse("# bone\n150 1 1 1 0\n400, 0.9, 0.9, 0.8, 0.8\n", "t.tf").unwrap();
    assert_eq!(tf.points.len(), 2);
    for (text, words) in [
        ("150 1 1 1\n400 1 1 1 1\n", &["t.tf:1", "5 numbers"][..]),
        ("150 1 1 1 0\n100 1 1 1 1\n", &["t.tf:2", "increase"]),
        ("150 1 1 1 0\n400 2 1 1 1\n", &["t.tf:2", "0 to 1"]),
        ("150 1 1 one 0\n", &["t.tf:1", "one"]),
        ("150 1 1 1 0\n", &["at least 2"]),
    ] {
        let e = TransferFunction::parse(text, "t.tf")
            .unwrap_err()
            .to_string();
        for w in words {
            assert!(e.contains(w), "{text:?}: {e:?} lacks {w:?}");
        }
    }
}

/// Small pictures compared with references kept in `tests/data/reference/` (PSNR at least
/// 40 dB: a change of shading shows, a last-bit difference of another libm does not). With
/// `BLOBBY_REGENERATE=1` the references are written anew.
#[test]
fn pictures_match_their_references() {
    use blobby::extract::{ExtractOptions, extract_field};
    use blobby::render::render_mesh;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/reference");
    let opts = RenderOptions {
        width: 120,
        height: 90,
        samples: 2,
        ..Default::default()
    };
    let load = |name: &str| {
        let scene = blobby::scene::load(&examples().join(name)).unwrap();
        (scene.build().unwrap(), scene)
    };
    let mut pictures: Vec<(&str, Image)> = Vec::new();
    for name in ["figure.toml", "csg.toml", "shapes.toml"] {
        let (field, scene) = load(name);
        let opts = RenderOptions {
            camera: scene.camera.map(|c| c.camera()),
            ..opts.clone()
        };
        pictures.push((name, render(field.as_ref(), &opts).unwrap()));
    }
    let (field, scene) = load("blobs.toml");
    let mesh = extract_field(
        field.as_ref(),
        scene.resolution_or_default(),
        &ExtractOptions::default(),
    )
    .unwrap();
    pictures.push(("blobs mesh", render_mesh(&mesh, &opts, true).unwrap()));
    for (name, image) in pictures {
        let file = dir.join(format!("{}.png", name.replace(['.', ' '], "-")));
        if std::env::var_os("BLOBBY_REGENERATE").is_some() {
            std::fs::create_dir_all(&dir).unwrap();
            let mut out = std::fs::File::create(&file).unwrap();
            image.write_png(&mut out).unwrap();
            continue;
        }
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display())),
        ));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(
            (info.width, info.height),
            (image.width, image.height),
            "{name}"
        );
        let reference = Image {
            rgb: buf[..info.buffer_size()].to_vec(),
            ..image.clone()
        };
        let p = psnr(&image, &reference);
        assert!(
            p >= 40.0,
            "{name}: PSNR {p:.1} dB against {}",
            file.display()
        );
    }
}

/// Ambient occlusion darkens where a ball sits on a slab, brightens nothing, and is the same
/// picture on one thread or two; too many rays are refused.
#[test]
fn ambient_occlusion_darkens_the_contact() {
    use blobby::field::{Csg, CsgOp, Transformed};
    let ball = Transformed::new(
        Box::new(Sdf::Sphere { radius: 1.0 }),
        Vec3::new(0.0, 0.0, 1.0),
        blobby::glam::Quat::IDENTITY,
        Vec3::ONE,
    );
    let slab = Transformed::new(
        Box::new(Sdf::Box {
            half: Vec3::new(3.0, 3.0, 0.25),
        }),
        Vec3::new(0.0, 0.0, -0.25),
        blobby::glam::Quat::IDENTITY,
        Vec3::ONE,
    );
    let field = Csg::new(CsgOp::Union, vec![Box::new(ball), Box::new(slab)]);
    let opts = |ao: u32| RenderOptions {
        width: 96,
        height: 72,
        samples: 1,
        ambient_occlusion: ao,
        camera: Some(Camera {
            eye: Vec3::new(0.0, -7.0, 2.5),
            target: Vec3::new(0.0, 0.0, 0.5),
            up: Vec3::Z,
            fov_y: 35.0,
        }),
        ..Default::default()
    };
    let plain = render(&field, &opts(0)).unwrap();
    let lit = render(&field, &opts(32)).unwrap();
    let sum = |i: &Image, k: usize| {
        i.rgb[3 * k..3 * k + 3]
            .iter()
            .map(|&c| c as i32)
            .sum::<i32>()
    };
    let mut darker = 0;
    for k in 0..plain.coverage.len() {
        assert!(
            sum(&lit, k) <= sum(&plain, k) + 1,
            "pixel {k} brighter with occlusion"
        );
        darker += (sum(&lit, k) + 6 < sum(&plain, k)) as usize;
    }
    assert!(darker > 40, "{darker} pixels darker");
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| render(&field, &opts(32)).unwrap());
    assert_eq!(two, lit);
    let e = render(&field, &opts(blobby::render::MAX_AO_RAYS + 1)).unwrap_err();
    assert!(e.to_string().contains("ambient occlusion"), "{e}");
}
