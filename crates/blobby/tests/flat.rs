//! 2D metaballs: contours against analytic circles, the bundled 2D scenes, bad 2D scenes.

use blobby::extract::marching_squares;
use blobby::field::Kernel;
use blobby::flat::{Element2, Grid2, Group2, Kind2, Scene2};
use blobby::glam::Vec2;
use std::path::Path;

/// Values of `scene` over `min..max` at `n` cells along the longer side, with the grid (y up:
/// positive spacing, so loops run counter-clockwise around the inside).
fn sample(scene: &Scene2, min: Vec2, max: Vec2, n: usize) -> (Vec<f32>, Grid2) {
    let size = max - min;
    let h = size.max_element() / n as f32;
    let (nx, ny) = (
        (size.x / h).round() as usize + 1,
        (size.y / h).round() as usize + 1,
    );
    let grid = Grid2 {
        origin: min,
        spacing: Vec2::splat(h),
        nx,
        ny,
    };
    let mut v = vec![0.0; grid.len()];
    scene.values_on_grid(&grid, &mut v);
    (v, grid)
}

fn contours(scene: &Scene2, n: usize) -> blobby::extract::Contours {
    let (min, max) = scene.view.unwrap_or_else(|| scene.bounds());
    let (v, g) = sample(scene, min, max, n);
    marching_squares(&v, g.nx, g.ny, min.to_array(), g.spacing.to_array())
}

fn example(name: &str) -> Scene2 {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/2d")
        .join(name);
    blobby::scene::load_2d(&p).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_lone_circle_is_its_analytic_disc() {
    // Blender's kernel: s (1 - r²/R²)³ = t at r = R sqrt(1 - (t/s)^(1/3)).
    let (big, s, t) = (1.5f32, 2.0f32, 0.6f32);
    let r = big * (1.0 - (t / s).cbrt()).sqrt();
    let scene = Scene2 {
        groups: vec![Group2 {
            kernel: Kernel::Blender,
            threshold: t,
            elements: vec![Element2::circle(Vec2::new(0.3, -0.2), big)],
        }],
        view: None,
        resolution: None,
    };
    let c = contours(&scene, 400);
    assert_eq!(c.lines.len(), 1);
    assert!(c.closed[0]);
    let pi = std::f64::consts::PI;
    let area = c.signed_area();
    assert!(area > 0.0, "counter-clockwise around the inside");
    assert!((area / (pi * (r * r) as f64) - 1.0).abs() < 2e-3, "{area}");
    assert!((c.length() / (2.0 * pi * r as f64) - 1.0).abs() < 2e-3);
    // The field at the contour's points is zero, to the grid's precision.
    let g = &scene.groups[0];
    for p in &c.points {
        assert!(g.value(Vec2::from(*p)).abs() < 2e-3, "{p:?}");
    }
}

#[test]
fn the_bundled_2d_scenes_contour_the_same_at_every_resolution() {
    for (name, loops, holes) in [("soft.toml", 3, 0), ("shapes.toml", 3, 1)] {
        let scene = example(name);
        let fine = contours(&scene, 1024);
        let fine_area = fine.signed_area();
        for n in [128, 256, 512] {
            let c = contours(&scene, n);
            assert_eq!(c.lines.len(), loops, "{name} at {n}");
            assert!(
                c.closed.iter().all(|&x| x),
                "{name} at {n}: inside the view"
            );
            let area_of = |l: &Vec<u32>| {
                let mut a = 0.0f64;
                for k in 0..l.len() {
                    let (p, q) = (
                        c.points[l[k] as usize],
                        c.points[l[(k + 1) % l.len()] as usize],
                    );
                    a += p[0] as f64 * q[1] as f64 - q[0] as f64 * p[1] as f64;
                }
                a
            };
            let cw = c.lines.iter().filter(|l| area_of(l) < 0.0).count();
            assert_eq!(cw, holes, "{name} at {n}: holes run clockwise");
            let rel = (c.signed_area() / fine_area - 1.0).abs();
            assert!(
                rel < 4.0 / n as f64,
                "{name} at {n}: area {} vs {fine_area}",
                c.signed_area()
            );
        }
    }
    let shapes = example("shapes.toml");
    let kinds: Vec<Kind2> = shapes.groups[0].elements.iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        [Kind2::Circle, Kind2::Capsule, Kind2::Box, Kind2::Circle]
    );
    assert!(shapes.groups[0].elements[3].negative);
}

#[test]
fn bad_2d_scenes_are_refused_where_they_are_written() {
    let bad = |text: &str, loc: &str, words: &[&str]| {
        let e = match blobby::scene::parse_2d(text, "t.toml") {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        };
        assert!(
            e.starts_with(&format!("t.toml:{loc}: ")),
            "{e:?} is not at {loc}"
        );
        for w in words {
            assert!(e.contains(w), "{e:?} lacks {w:?}");
        }
    };
    let one = "[[group]]\n[[group.element]]\n";
    bad("", "1:1", &["empty"]);
    bad(
        &format!("[view]\nmin = [0, 0]\nmax = [1, 0]\n{one}"),
        "3:7",
        &["max", "above"],
    );
    bad(
        &format!("[view]\nmin = [0, 0]\nmax = [1, 1]\nresolution = 0\n{one}"),
        "4:14",
        &["resolution"],
    );
    bad(&format!("[view]\nmin = [0, 0]\n{one}"), "1:1", &["max"]);
    bad(
        "[[group]]\nkernel = \"gauss\"\n[[group.element]]\n",
        "2:10",
        &["gauss", "wyvill"],
    );
    bad(
        "[[group]]\n[[group.element]]\ntype = \"sphere\"\n",
        "3:8",
        &["sphere", "circle"],
    );
    bad(
        "[[group]]\n[[group.element]]\nradius = -1\n",
        "3:10",
        &["radius", "positive"],
    );
    bad(
        "[[group]]\n[[group.element]]\ncenter = [0, 0, 0]\n",
        "3:10",
        &["center", "2"],
    );
    bad(
        "[[group]]\n[[group.element]]\ntype = \"capsule\"\ncenter = [0, 0]\n",
        "4:10",
        &["center", "from"],
    );
    bad(
        "[[group]]\n[[group.element]]\ntype = \"capsule\"\nfrom = [0, 0]\n",
        "2:1",
        &["to"],
    );
    bad(
        "[[group]]\n[[group.element]]\ntype = \"box\"\n",
        "2:1",
        &["size"],
    );
    bad(
        "[[group]]\n[[group.element]]\nsize = [1, 1]\n",
        "3:8",
        &["size", "box"],
    );
    bad(
        "[[group]]\n[[group.element]]\nheight = 2\n",
        "3:1",
        &["height"],
    );
    bad(
        "[[group]]\n[[group.element]]\nnegative = true\n",
        "1:1",
        &["negative"],
    );
    bad(
        "[[group]]\nthreshold = 0\n[[group.element]]\n",
        "2:13",
        &["threshold"],
    );
}
