//! Scene files: the examples parse, build and mesh to closed manifolds; bad scenes give
//! errors that point at the right line and column.

use blobby::Vec3;
use blobby::extract::{ExtractOptions, extract_field};
use blobby::field::Field;
use blobby::grid::Resolution;
use blobby::mesh::validate;
use blobby::scene::{self, Scene, SceneError};
use std::path::{Path, PathBuf};

const EXAMPLES: [&str; 6] = [
    "blobs.toml",
    "meta-types.toml",
    "csg.toml",
    "thousand-balls.toml",
    "figure.toml",
    "shapes.toml",
];

fn examples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

fn example(name: &str) -> Scene {
    let path = examples_dir().join(name);
    scene::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn mesh_report(scene: &Scene, res: Resolution) -> blobby::mesh::MeshReport {
    let field = scene.build().unwrap_or_else(|e| panic!("{e}"));
    let mesh = extract_field(&*field, res, &ExtractOptions::default()).unwrap();
    assert!(mesh.triangle_count() > 0);
    validate(&mesh)
}

#[test]
fn examples_parse_and_build() {
    for name in EXAMPLES {
        let s = example(name);
        assert!(s.element_count() > 0 || !s.shapes.is_empty(), "{name}");
        let field = s.build().unwrap_or_else(|e| panic!("{name}: {e}"));
        let b = field.bounds();
        assert!(b.is_finite() && !b.is_empty(), "{name}: {b:?}");
        assert!(
            s.source.ends_with(name),
            "{name}: source {:?} should name the file",
            s.source
        );
    }
}

/// Every example's field (metaball groups, SDF primitives, CSG, transforms) gives in bulk
/// the gradients it gives at single points (exactly), and over a region the values and
/// gradients (to rounding).
#[test]
fn bulk_values_and_gradients_match_single_points_on_every_example() {
    for name in EXAMPLES {
        let field = example(name).build().unwrap();
        let b = field.bounds();
        let points: Vec<Vec3> = (0..1000)
            .map(|i| {
                let f = i as f32;
                let t = Vec3::new(
                    0.5 + 0.5 * (f * 0.37).sin(),
                    0.5 + 0.5 * (f * 0.71).cos(),
                    0.5 + 0.5 * (f * 1.13).sin(),
                );
                b.min + (b.max - b.min) * t
            })
            .collect();
        // Gradients alone in bulk: bit for bit those at single points (mesh normals keep
        // their bytes).
        let mut exact = vec![Vec3::ZERO; points.len()];
        field.gradients(&points, &mut exact);
        for (g, &p) in exact.iter().zip(&points) {
            let one = field.gradient(p);
            assert_eq!(
                g.to_array().map(f32::to_bits),
                one.to_array().map(f32::to_bits),
                "{name} at {p}"
            );
        }
        let mut values = vec![0.0; points.len()];
        let mut gradients = vec![Vec3::ZERO; points.len()];
        field.values_gradients_in(&b, &points, &mut values, &mut gradients);
        let mut steep = 0;
        for (k, &p) in points.iter().enumerate() {
            let (v, g) = (field.value(p), field.gradient(p));
            assert!(
                (values[k] - v).abs() <= 1e-4 * (1.0 + v.abs()),
                "{name} at {p}: {} vs {v}",
                values[k]
            );
            assert!(
                (gradients[k] - g).length() <= 1e-3 * (1.0 + g.length()),
                "{name} at {p}: {} vs {g}",
                gradients[k]
            );
            steep += (g.length() > 1e-2) as usize;
        }
        assert!(steep > 20, "{name}: {steep} points with a gradient");
    }
}

/// Every example's field along rays (what ray casting asks: a metaball group's active
/// elements, CSG and transforms passing the ray on) gives the values of single points, and
/// ranges that hold them; a field that claims a Lipschitz constant keeps to it.
#[test]
fn fields_along_rays_match_points_on_every_example() {
    use blobby::field::Ray;
    for name in EXAMPLES {
        let field = example(name).build().unwrap();
        let b = field.bounds();
        let (c, r) = (b.center(), b.size().length());
        let mut checked = 0;
        for k in 0..40 {
            let f = k as f32;
            let eye = c + Vec3::new((f * 0.9).cos(), (f * 0.9).sin(), 0.4 * (f * 0.3).cos()) * r;
            let aim = c
                + (b.max - b.min)
                    * 0.3
                    * Vec3::new((f * 1.7).sin(), (f * 2.3).cos(), (f * 0.7).sin());
            // Unnormalised on purpose: a transform passes its ray on so.
            let dir = (aim - eye) * 0.5;
            let ray = Ray {
                origin: eye,
                dir,
                t0: 0.0,
                t1: 4.0,
            };
            let view = field.along(&ray);
            let ts: Vec<f32> = (0..=200).map(|i| 4.0 * i as f32 / 200.0).collect();
            let vs: Vec<f32> = ts.iter().map(|&t| field.value(ray.at(t))).collect();
            for (&t, &v) in ts.iter().zip(&vs) {
                let w = view.value(t);
                assert!(
                    (w - v).abs() <= 1e-4 * (1.0 + v.abs()),
                    "{name}: ray {k} at {t}: {w} vs {v}"
                );
            }
            for i in 0..20 {
                let (a, z) = (i * 10, (i * 10 + 3 + i % 7).min(200));
                let range = view.range(ts[a], ts[z]);
                for &v in &vs[a..=z] {
                    assert!(
                        range.lo <= v + 1e-4 * (1.0 + v.abs())
                            && v <= range.hi + 1e-4 * (1.0 + v.abs()),
                        "{name}: ray {k} over [{}, {}]: {v} outside {range:?}",
                        ts[a],
                        ts[z]
                    );
                }
            }
            checked += vs.iter().any(|&v| v < 0.0) as usize;
        }
        assert!(checked > 3, "{name}: only {checked} rays met the surface");
        match field.lipschitz() {
            Some(l) => {
                for k in 0..2000 {
                    let f = k as f32;
                    let p = c
                        + (b.max - b.min)
                            * 0.6
                            * Vec3::new((f * 0.37).sin(), (f * 0.71).cos(), (f * 1.13).sin());
                    let q =
                        p + Vec3::new((f * 2.1).cos(), (f * 1.3).sin(), (f * 0.5).cos()) * 0.05 * r;
                    let (vp, vq) = (field.value(p), field.value(q));
                    assert!(
                        (vp - vq).abs() <= l * p.distance(q) * (1.0 + 1e-4) + 1e-5,
                        "{name}: {vp} at {p} and {vq} at {q} are steeper than {l}"
                    );
                }
            }
            None => assert!(!name.starts_with("shapes"), "{name} is a distance field"),
        }
    }
}

#[test]
fn examples_mesh_closed_at_default_resolution() {
    for name in EXAMPLES {
        let s = example(name);
        let r = mesh_report(&s, s.resolution_or_default());
        assert!(r.is_closed_manifold(), "{name}: {r:?}");
        assert!(r.volume > 0.0, "{name}: volume {}", r.volume);
        // The examples also mesh closed at a coarse resolution.
        let coarse = mesh_report(&s, Resolution::Cells(40));
        assert!(coarse.is_closed_manifold(), "{name} at 40 cells");
    }
}

#[test]
fn example_details() {
    let figure = example("figure.toml");
    assert!((30..=40).contains(&figure.element_count()));
    assert_eq!(figure.resolution(), Some(Resolution::Cells(128)));
    let r = mesh_report(&figure, figure.resolution_or_default());
    assert_eq!(r.component_count(), 1, "the figure is in one piece");
    assert_eq!(r.genus(), Some(0));
    let bbox = r.bbox.unwrap();
    assert!(
        bbox.max[2] - bbox.min[2] > 7.0,
        "the figure stands about 8 units tall"
    );

    let knot = example("thousand-balls.toml");
    assert!(knot.element_count() >= 1000);
    assert_eq!(knot.resolution(), None);
    let r = mesh_report(&knot, knot.resolution_or_default());
    assert_eq!(r.component_count(), 1, "one knotted tube");
    assert_eq!(r.genus(), Some(1));

    let types = example("meta-types.toml");
    let kinds: std::collections::HashSet<_> =
        types.groups[0].elements.iter().map(|e| e.kind).collect();
    assert_eq!(kinds.len(), 5, "one element of each type");
    assert!(types.groups[0].elements.iter().any(|e| e.negative));
    let r = mesh_report(&types, types.resolution_or_default());
    assert_eq!(r.component_count(), 5);

    let csg = example("csg.toml");
    assert_eq!(csg.shapes.len(), 1);
    assert!(matches!(
        csg.shapes[0].shape,
        scene::Shape::SmoothDifference { .. }
    ));
    let r = mesh_report(&csg, csg.resolution_or_default());
    assert_eq!(r.component_count(), 1);
    assert_eq!(r.genus(), Some(1), "the slab has a hole drilled through it");
}

#[test]
fn thousand_balls_file_is_generated() {
    let text = std::fs::read_to_string(examples_dir().join("thousand-balls.toml")).unwrap();
    let parsed = scene::parse(&text, "committed").unwrap();
    let generated = scene::parse(&thousand_balls_toml(), "generated").unwrap();
    assert_eq!(parsed.groups[0].elements.len(), 1050);
    // Same balls up to the last printed digit (libm may differ in the last bit).
    for (a, b) in parsed.groups[0]
        .elements
        .iter()
        .zip(&generated.groups[0].elements)
    {
        assert!((a.center - b.center).abs().max_element() <= 0.0015);
        assert!((a.radius - b.radius).abs() <= 0.0015);
    }
}

/// Asserts that `text` fails with a message `t.toml:LOC: ...` that contains every one of
/// `words`.
#[track_caller]
fn bad(text: &str, loc: &str, words: &[&str]) {
    let err = match scene::parse(text, "t.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    };
    let msg = err.to_string();
    assert!(
        msg.starts_with(&format!("t.toml:{loc}: ")),
        "expected location {loc} in {msg:?}\nfor:\n{text}"
    );
    for w in words {
        assert!(msg.contains(w), "expected {w:?} in {msg:?}");
    }
    let (line, col) = err.location().unwrap();
    assert_eq!(format!("{line}:{col}"), loc);
}

const BALL: &str = "[[group]]\n[[group.element]]\n";

#[test]
fn bad_scenes_from_the_brief() {
    // Malformed TOML.
    bad(
        "[mesh]\nresolution = 64\n[[group]\nname = \"a\"\n",
        "3:9",
        &["expected"],
    );
    bad("[[group]]\nname = \"a\n", "2:10", &["string"]);
    // Unknown element type.
    bad(
        &format!("{BALL}type = \"sphere\"\n"),
        "3:8",
        &[
            "type",
            "\"sphere\"",
            "ball",
            "capsule",
            "tube",
            "plane",
            "ellipsoid",
            "cube",
        ],
    );
    // Unknown key.
    bad(
        &format!("{BALL}center = [0, 0, 0]\nradiuss = 2.0\n"),
        "4:1",
        &["radiuss", "radius", "stiffness"],
    );
    bad("[[group]]\nnmae = \"x\"\n", "2:1", &["nmae", "name"]);
    bad("[mesh]\nres = 3\n", "2:1", &["res", "resolution"]);
    bad("colour = 1\n", "1:1", &["colour", "group", "shape"]);
    // Negative, NaN and infinite radius.
    bad(
        &format!("{BALL}radius = -1\n"),
        "3:10",
        &["radius", "> 0", "-1"],
    );
    bad(&format!("{BALL}radius = 0\n"), "3:10", &["radius", "> 0"]);
    bad(
        &format!("{BALL}radius = nan\n"),
        "3:10",
        &["radius", "finite", "nan"],
    );
    bad(
        &format!("{BALL}radius = -inf\n"),
        "3:10",
        &["radius", "-inf"],
    );
    bad(
        &format!("{BALL}radius = 1e300\n"),
        "3:10",
        &["radius", "too large"],
    );
    // Stiffness out of (0, 10].
    bad(
        &format!("{BALL}stiffness = 11\n"),
        "3:13",
        &["stiffness", "(0, 10]", "11"],
    );
    bad(&format!("{BALL}stiffness = 0\n"), "3:13", &["stiffness"]);
    // Zero or negative sizes: the column is that of the offending component.
    bad(
        &format!("{BALL}type = \"cube\"\nsize = [1, 0, 1]\n"),
        "4:12",
        &["size", "> 0", "y"],
    );
    bad(
        &format!("{BALL}type = \"capsule\"\nsize = -2\n"),
        "4:8",
        &["size"],
    );
    // Threshold <= 0.
    bad(
        "[[group]]\nthreshold = 0\n[[group.element]]\n",
        "2:13",
        &["threshold", "> 0"],
    );
    bad(
        "[[group]]\nthreshold = -0.5\n[[group.element]]\n",
        "2:13",
        &["threshold"],
    );
}

#[test]
fn more_bad_scenes() {
    // Types that do not match.
    bad(
        &format!("{BALL}radius = \"big\"\n"),
        "3:10",
        &["radius", "a number"],
    );
    bad(
        &format!("{BALL}center = [1, 2]\n"),
        "3:10",
        &["center", "length 3"],
    );
    bad(
        "[[shape]]\ntype = \"box\"\nsize = [1, 2, 3, 4]\n",
        "3:8",
        &["size", "3 numbers"],
    );
    bad("[group]\nname = \"a\"\n", "1:1", &["group", "[[group]]"]);
    bad(
        "[mesh]\nresolution = 1.5\n[[group]]\n[[group.element]]\n",
        "2:14",
        &["resolution", "integer"],
    );
    // Non-finite numbers anywhere.
    bad(
        &format!("{BALL}center = [0, inf, 0]\n"),
        "3:14",
        &["center", "inf"],
    );
    bad(
        "[[shape]]\ntype = \"sphere\"\nradius = 1\ntranslate = [nan, 0, 0]\n",
        "4:14",
        &["translate", "nan"],
    );
    bad(
        &format!("{BALL}rotation_deg = [0, nan, 0]\n"),
        "3:20",
        &["rotation_deg", "nan"],
    );
    // Unknown kernel, shape type.
    bad(
        "[[group]]\nkernel = \"gauss\"\n[[group.element]]\n",
        "2:10",
        &[
            "kernel",
            "\"gauss\"",
            "blender",
            "blinn",
            "wyvill",
            "osaka",
            "inverse-square",
        ],
    );
    bad(
        "[[shape]]\ntype = \"cone\"\n",
        "2:8",
        &[
            "\"cone\"",
            "sphere",
            "rounded-box",
            "smooth-difference",
            "group",
        ],
    );
    bad("[[shape]]\nradius = 1\n", "1:1", &["type"]);
    // Resolution out of range.
    let mesh = |v: &str| format!("[mesh]\n{v}\n{BALL}");
    bad(
        &mesh("resolution = 0"),
        "2:14",
        &["resolution", "65536", "found 0"],
    );
    bad(&mesh("resolution = -3"), "2:14", &["resolution"]);
    bad(
        &mesh("resolution = 100000"),
        "2:14",
        &["resolution", "100000"],
    );
    bad(&mesh("cell_size = 0"), "2:13", &["cell_size", "> 0"]);
    bad(
        &mesh("resolution = 8\ncell_size = 0.1"),
        "3:13",
        &["resolution", "cell_size", "not both"],
    );
    bad(
        &mesh("bounds = { min = [0, 0, 0], max = [1, 0, 1] }"),
        "2:39",
        &["bounds", "max", "min"],
    );
    bad(&mesh("bounds = { min = [0, 0, 0] }"), "2:10", &["max"]);
    // Empty scenes and groups.
    bad("", "1:1", &["empty"]);
    bad("[mesh]\nresolution = 8\n", "1:1", &["empty"]);
    bad(
        "[[group]]\nname = \"g\"\n",
        "1:1",
        &["\"g\"", "no elements"],
    );
    bad("[[group]]\nelement = []\n", "2:11", &["no elements"]);
    bad(
        "[[group]]\n[[group.element]]\nnegative = true\n",
        "1:1",
        &["only negative"],
    );
    // Names.
    bad(
        "[[group]]\nname = \"a\"\n[[group.element]]\n[[group]]\nname = \"a\"\n[[group.element]]\n",
        "5:8",
        &["\"a\""],
    );
    bad(
        "[[group]]\nname = \"body\"\n[[group.element]]\n[[shape]]\ntype = \"group\"\ngroup = \"bdy\"\n",
        "6:9",
        &["\"bdy\"", "body"],
    );
    bad(
        "[[shape]]\ntype = \"group\"\ngroup = \"x\"\n",
        "3:9",
        &["\"x\""],
    );
    bad("[[shape]]\ntype = \"group\"\n", "2:8", &["group"]);
    // Kernel parameters on the wrong kernel, and out of range.
    bad(
        "[[group]]\nblobbiness = 2\n[[group.element]]\n",
        "2:14",
        &["blobbiness", "blinn"],
    );
    bad(
        "[[group]]\nkernel = \"blinn\"\nblobbiness = 0\n[[group.element]]\n",
        "3:14",
        &["blobbiness", "> 0"],
    );
    bad(
        "[[group]]\nkernel = \"inverse-square\"\ncutoff = 1\n[[group.element]]\n",
        "3:10",
        &["cutoff", "> 1"],
    );
    // Element keys that do not apply or exclude each other.
    bad(&format!("{BALL}size = 1\n"), "3:8", &["size", "ball"]);
    bad(
        &format!("{BALL}rotation = [1, 0, 0, 0]\nrotation_deg = [0, 0, 0]\n"),
        "4:16",
        &["rotation", "rotation_deg", "not both"],
    );
    bad(
        &format!("{BALL}rotation = [0, 0, 0, 0]\n"),
        "3:12",
        &["rotation", "non-zero"],
    );
    bad(
        &format!("{BALL}from = [0, 0, 0]\nto = [1, 0, 0]\n"),
        "3:8",
        &["from", "capsule", "ball"],
    );
    bad(
        &format!("{BALL}type = \"capsule\"\nfrom = [0, 0, 0]\n"),
        "4:8",
        &["from", "to"],
    );
    bad(
        &format!(
            "{BALL}type = \"capsule\"\nfrom = [0, 0, 0]\nto = [1, 0, 0]\ncenter = [1, 1, 1]\n"
        ),
        "6:10",
        &["center", "from", "to"],
    );
    bad(
        &format!("{BALL}type = \"capsule\"\nfrom = [1, 0, 0]\nto = [1, 0, 0]\n"),
        "5:6",
        &["from", "to", "different"],
    );
    // Shape keys that do not apply, are missing or are out of range.
    bad(
        "[[shape]]\ntype = \"sphere\"\nradius = 1\nmajor = 2\n",
        "4:9",
        &["major", "sphere", "radius"],
    );
    bad(
        "[[shape]]\ntype = \"torus\"\nmajor = 2\n",
        "2:8",
        &["torus", "minor"],
    );
    bad(
        "[[shape]]\ntype = \"rounded-box\"\nsize = [1, 2, 3]\nradius = 0.8\n",
        "4:10",
        &["radius", "half", "0.5"],
    );
    bad(
        "[[shape]]\ntype = \"sphere\"\nradius = 1\nscale = 0\n",
        "4:9",
        &["scale", "> 0"],
    );
    bad(
        "[[shape]]\ntype = \"sphere\"\nradius = 1\nscale = [1, 1, -2]\n",
        "4:16",
        &["scale", "z"],
    );
    bad(
        "[[shape]]\ntype = \"smooth-union\"\nchildren = [{ type = \"sphere\", radius = 1 }]\n",
        "2:8",
        &["smooth-union", "k"],
    );
    bad(
        "[[shape]]\ntype = \"smooth-union\"\nk = 0\nchildren = [{ type = \"sphere\", radius = 1 }]\n",
        "3:5",
        &["k", "> 0"],
    );
    bad(
        "[[shape]]\ntype = \"union\"\nchildren = []\n",
        "3:12",
        &["children", "union"],
    );
    bad(
        "[[shape]]\ntype = \"intersection\"\nk = 1\n",
        "3:5",
        &["k", "an intersection"],
    );
    bad(
        "[[shape]]\ntype = \"plane\"\nnormal = [0, 0, 0]\n",
        "3:10",
        &["normal", "zero"],
    );
    // Nested children point into the inline table.
    bad(
        "[[shape]]\ntype = \"union\"\nchildren = [\n  { type = \"sphere\", radius = 1 },\n  { type = \"sphere\", radius = -2 },\n]\n",
        "5:31",
        &["radius", "> 0"],
    );
    bad(
        "[[shape]]\ntype = \"union\"\nchildren = [{ type = \"sphere\", radius = 1, colour = 2 }]\n",
        "3:44",
        &["colour"],
    );
    // An unbounded scene needs [mesh] bounds.
    bad(
        "[[group]]\n[[group.element]]\n[[shape]]\ntype = \"plane\"\nnormal = [0, 0, 1]\n",
        "3:1",
        &["unbounded", "bounds"],
    );
    bad(
        "[[shape]]\ntype = \"intersection\"\nchildren = [\n  { type = \"sphere\", radius = 1 },\n  { type = \"sphere\", radius = 1, translate = [5, 0, 0] },\n]\n",
        "1:1",
        &["empty"],
    );
}

#[test]
fn bad_scene_files_name_the_file() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bad_scenes");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        // Each fixture says where its error is: `# error: LINE:COL WORD...`.
        let spec = text
            .lines()
            .find_map(|l| l.strip_prefix("# error: "))
            .unwrap_or_else(|| panic!("{}: no `# error:` line", path.display()));
        let mut words = spec.split_whitespace();
        let loc = words.next().unwrap();
        let err = scene::load(&path).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with(&format!("{}:{loc}: ", path.display())),
            "{msg}"
        );
        for w in words {
            assert!(msg.contains(w), "expected {w:?} in {msg:?}");
        }
        seen += 1;
    }
    assert!(seen >= 4);

    let missing = dir.join("does-not-exist.toml");
    let err = scene::load(&missing).unwrap_err();
    assert!(matches!(err, SceneError::Read { .. }));
    assert!(err.to_string().starts_with(&missing.display().to_string()));
    assert_eq!(err.location(), None);
}

#[test]
fn line_and_column_count_characters() {
    // Columns count characters, not bytes; CRLF line ends count as one line end.
    bad(
        "# héllo wörld\r\n[[group]]\r\nname = \"ünï\"\r\n[[group.element]]\r\nradius = -1\r\n",
        "5:10",
        &["radius"],
    );
    bad(
        "[[group]]\nname = \"é\"\n[[group.element]]\ncenter = [0, 0, 0]; radius = -1\n",
        "4:19",
        &[],
    );
    bad(
        "[[shape]]\ntype = \"union\"\nchildren = [{ type = \"ß\", radius = 1 }]\n",
        "3:22",
        &["\"ß\""],
    );
}

#[test]
fn blender_ball_matches_the_formula() {
    let (t, s, r) = (0.6f32, 2.5f32, 1.7f32);
    let c = Vec3::new(0.5, -1.0, 2.0);
    let text = format!(
        "[[group]]\nthreshold = {t}\n[[group.element]]\ncenter = [0.5, -1.0, 2.0]\nradius = {r}\nstiffness = {s}\n"
    );
    let field = scene::parse(&text, "ball.toml").unwrap().build().unwrap();
    for p in [
        c,
        c + Vec3::new(0.3, 0.0, 0.0),
        c + Vec3::new(0.4, -0.5, 0.6),
        c + Vec3::new(0.0, 1.2, 0.0),
        c + Vec3::new(1.0, 1.0, 1.0),
        c + Vec3::new(3.0, 0.0, 0.0),
    ] {
        let d2 = (p - c).length_squared();
        let expected = if d2 < r * r {
            t - s * (1.0 - d2 / (r * r)).powi(3)
        } else {
            t
        };
        let got = field.value(p);
        assert!((got - expected).abs() < 1e-5, "at {p}: {got} vs {expected}");
    }
    // The isolated ball's surface is at R sqrt(1 - (t/s)^(1/3)).
    let rs = r * (1.0 - (t / s).cbrt()).sqrt();
    assert!(field.value(c + Vec3::X * rs).abs() < 1e-5);
}

#[test]
fn defaults_and_conversions() {
    let s = scene::parse(
        "[[group]]\n[[group.element]]\n[[group.element]]\ntype = \"ellipsoid\"\n",
        "d.toml",
    )
    .unwrap();
    let g = &s.groups[0];
    assert_eq!(g.threshold, 0.6);
    assert_eq!(g.kernel, scene::KernelSpec::Blender);
    let e = &g.elements[0];
    assert_eq!(e.kind, scene::ElementType::Ball);
    assert_eq!((e.radius, e.stiffness, e.center), (2.0, 2.0, Vec3::ZERO));
    assert_eq!(g.elements[1].effective_size(), Vec3::new(1.2, 0.8, 1.0));
    assert_eq!(s.resolution(), None);
    assert_eq!(s.bounds(), None);
    assert_eq!(
        s.resolution_or_default(),
        Resolution::Cells(scene::DEFAULT_RESOLUTION)
    );

    let s = scene::parse(
        "[mesh]\ncell_size = 0.25\n[[group]]\nkernel = \"blinn\"\n[[group.element]]\n\
         [[group]]\nkernel = \"inverse-square\"\ncutoff = 2.5\n[[group.element]]\ntype = \"tube\"\n",
        "k.toml",
    )
    .unwrap();
    assert_eq!(s.resolution(), Some(Resolution::CellSize(0.25)));
    assert_eq!(
        s.groups[0].kernel,
        scene::KernelSpec::Blinn { blobbiness: 3.0 }
    );
    assert_eq!(
        s.groups[1].kernel,
        scene::KernelSpec::InverseSquare { cutoff: 2.5 }
    );
    assert_eq!(s.groups[1].elements[0].kind, scene::ElementType::Capsule);
}

#[test]
fn capsule_end_points_and_euler_rotations() {
    // A capsule from its end points equals one given by centre, rotation and half-length.
    let a = scene::parse(
        "[[group]]\n[[group.element]]\ntype = \"capsule\"\nfrom = [0, -1, 0]\nto = [0, 3, 0]\nradius = 1\n",
        "a.toml",
    )
    .unwrap()
    .build()
    .unwrap();
    let b = scene::parse(
        "[[group]]\n[[group.element]]\ntype = \"capsule\"\ncenter = [0, 1, 0]\nsize = 2\nrotation_deg = [0, 0, 90]\nradius = 1\n",
        "b.toml",
    )
    .unwrap()
    .build()
    .unwrap();
    for p in [
        Vec3::new(0.0, 2.9, 0.0),
        Vec3::new(0.5, -1.2, 0.1),
        Vec3::new(0.2, 1.0, 0.7),
        Vec3::new(2.0, 0.0, 0.0),
    ] {
        assert!((a.value(p) - b.value(p)).abs() < 1e-5, "at {p}");
    }
    assert!(a.value(Vec3::new(0.0, 2.5, 0.0)) < 0.0);
    assert!(a.value(Vec3::new(2.5, 1.0, 0.0)) > 0.0);

    // Euler angles apply about x, then y, then z (fixed axes), like Blender's XYZ mode.
    let s = scene::parse(
        "[[shape]]\ntype = \"box\"\nsize = [4, 1, 1]\nrotation_deg = [90, 0, 90]\n",
        "e.toml",
    )
    .unwrap();
    let q = s.shapes[0].rotation;
    let expected = glam::Quat::from_rotation_z(std::f32::consts::FRAC_PI_2)
        * glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    assert!(q.dot(expected).abs() > 0.9999);
    // The box's long axis (x) ends up along y.
    let f = s.build().unwrap();
    assert!(f.value(Vec3::new(0.0, 1.8, 0.0)) < 0.0);
    assert!(f.value(Vec3::new(1.8, 0.0, 0.0)) > 0.0);
}

#[test]
fn shapes_groups_and_the_default_union() {
    // A group referred to by a shape is only part of that shape; the others are added.
    let text = "[[group]]\nname = \"carved\"\n[[group.element]]\nradius = 2\n\
                [[group]]\nname = \"free\"\n[[group.element]]\ncenter = [10, 0, 0]\n\
                [[shape]]\ntype = \"difference\"\nchildren = [\n\
                  { type = \"group\", group = \"carved\" },\n\
                  { type = \"sphere\", radius = 0.5 },\n]\n\
                [[shape]]\ntype = \"torus\"\nmajor = 1\nminor = 0.25\ntranslate = [0, 0, 5]\n";
    let s = scene::parse(text, "u.toml").unwrap();
    let f = s.build().unwrap();
    // The centre of the carved group is outside (the sphere removed it) ...
    assert!(f.value(Vec3::ZERO) > 0.0);
    assert!(f.value(Vec3::new(0.8, 0.0, 0.0)) < 0.0);
    // ... the free group and the torus are there.
    assert!(f.value(Vec3::new(10.0, 0.0, 0.0)) < 0.0);
    assert!((f.value(Vec3::new(1.0, 0.0, 5.0)) + 0.25).abs() < 1e-5);
    let r = mesh_report(&s, Resolution::Cells(64));
    assert!(r.is_closed_manifold());
    // The carved ball is a hollow shell: an outer surface and an inner one.
    assert_eq!(r.component_count(), 4);
}

#[test]
fn mesh_bounds_override_the_field_bounds() {
    let text = "[mesh]\nbounds = { min = [-2, -2, -2], max = [2, 2, 0.5] }\nresolution = 16\n\
                [[shape]]\ntype = \"intersection\"\nchildren = [\n\
                  { type = \"plane\", normal = [0, 0, 2], offset = 0.25 },\n\
                  { type = \"sphere\", radius = 1.5 },\n]\n\
                [[shape]]\ntype = \"plane\"\nnormal = [0, 0, 1]\noffset = -1.75\n";
    let s = scene::parse(text, "b.toml").unwrap();
    let expected = blobby::field::Aabb::new(Vec3::new(-2.0, -2.0, -2.0), Vec3::new(2.0, 2.0, 0.5));
    assert_eq!(s.bounds(), Some(expected));
    assert_eq!(s.resolution(), Some(Resolution::Cells(16)));
    let f = s.build().unwrap();
    assert_eq!(f.bounds(), expected);
    // Everything else is forwarded: value, values_in, range.
    let pts: Vec<Vec3> = (0..20)
        .map(|i| Vec3::new(i as f32 * 0.1 - 1.0, 0.3, i as f32 * 0.15 - 1.9))
        .collect();
    let mut out = vec![0.0; pts.len()];
    f.values_in(&expected, &pts, &mut out);
    for (p, v) in pts.iter().zip(&out) {
        assert!((f.value(*p) - v).abs() < 1e-6);
    }
    // The plane's normal is normalised: offset 0.25 puts it at z = 0.25.
    assert!(f.value(Vec3::new(0.0, 0.0, 0.3)) > 0.0);
    assert!(f.value(Vec3::new(0.0, 0.0, 0.2)) < 0.0);
    assert!(f.value(Vec3::new(1.9, 1.9, -1.9)) < 0.0);
    // Without the bounds the same scene is rejected, pointing at the first unbounded shape.
    let unbounded = text.replace("bounds = { min = [-2, -2, -2], max = [2, 2, 0.5] }\n", "");
    bad(&unbounded, "9:1", &["unbounded"]);
}

#[test]
fn scenes_round_trip_through_toml_and_json() {
    for name in EXAMPLES {
        let s = example(name);
        let text = toml::to_string(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
        let back = scene::parse(&text, &s.source).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, s, "{name} through TOML");
        let json = serde_json::to_string(&s).unwrap();
        let mut back: Scene = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{e}"));
        back.source = s.source.clone();
        assert_eq!(back, s, "{name} through JSON");
        back.validate().unwrap();
    }
}

#[test]
fn scenes_made_in_code_are_validated() {
    let mut s = Scene::default();
    let err = s.build().err().unwrap();
    assert!(matches!(err, SceneError::Model { .. }));
    assert!(err.to_string().contains("empty"), "{err}");

    let mut g = scene::Group {
        name: Some("g".into()),
        threshold: 0.6,
        kernel: scene::KernelSpec::Blender,
        elements: vec![scene::Element::ball(Vec3::ZERO)],
    };
    g.elements.push(scene::Element {
        radius: -1.0,
        ..scene::Element::ball(Vec3::X)
    });
    s.groups.push(g);
    s.source = "made.toml".into();
    let err = s.build().err().unwrap();
    assert_eq!(
        err.to_string(),
        "made.toml: group[0].element[1]: radius must be > 0, found -1"
    );
    assert_eq!(err.location(), None);

    s.groups[0].elements[1].radius = 1.0;
    s.shapes.push(scene::Node::new(scene::Shape::SmoothUnion {
        k: 0.2,
        children: vec![
            scene::Node::new(scene::Shape::Group { group: "g".into() }),
            scene::Node::new(scene::Shape::Group { group: "h".into() }),
        ],
    }));
    let err = s.validate().unwrap_err().to_string();
    assert!(
        err.contains("shape[0].children[1]") && err.contains("\"h\""),
        "{err}"
    );

    s.shapes[0] = scene::Node::new(scene::Shape::Union { children: vec![] });
    assert!(s.build().is_err());

    s.shapes[0] = scene::Node {
        translate: Vec3::new(0.0, 0.0, 1.0),
        ..scene::Node::new(scene::Shape::Group { group: "g".into() })
    };
    let f = s.build().unwrap();
    // The group is used by the shape only: moved up by 1.
    assert!(f.value(Vec3::new(0.0, 0.0, 1.0)) < 0.0);
    assert!(f.value(Vec3::new(0.0, 0.0, -0.9)) > 0.0);
}
/// The text of `examples/thousand-balls.toml`: 1050 balls in rings of seven around a
/// trefoil knot, twisted and jittered, so that they melt into one bumpy knotted tube.
fn thousand_balls_toml() -> String {
    use std::f64::consts::TAU;
    use std::fmt::Write;
    const RINGS: usize = 150;
    const PER_RING: usize = 7;
    const SCALE: f64 = 2.5;
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut noise = move || {
        // xorshift64*: deterministic jitter in [-1, 1].
        seed ^= seed >> 12;
        seed ^= seed << 25;
        seed ^= seed >> 27;
        let v = seed.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
        v as f64 / (1u64 << 52) as f64 - 1.0
    };
    let curve = |t: f64| {
        [
            SCALE * (t.sin() + 2.0 * (2.0 * t).sin()),
            SCALE * (t.cos() - 2.0 * (2.0 * t).cos()),
            SCALE * -(3.0 * t).sin(),
        ]
    };
    let tangent = |t: f64| {
        [
            SCALE * (t.cos() + 4.0 * (2.0 * t).cos()),
            SCALE * (-t.sin() + 4.0 * (2.0 * t).sin()),
            SCALE * -3.0 * (3.0 * t).cos(),
        ]
    };
    let norm = |v: [f64; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let mut s = String::new();
    s.push_str(
        "# 1050 metaballs in rings of seven around a trefoil knot, twisted four turns along it\n\
         # and jittered, so that they melt into one bumpy, knotted tube (one component of\n\
         # genus 1). Generated by `thousand_balls_toml` in crates/blobby/tests/scene.rs; to\n\
         # regenerate: BLOBBY_REGENERATE=1 cargo test -p blobby --test scene -- --ignored\n\
         \n\
         [[group]]\n\
         name = \"knot\"\n\
         kernel = \"blender\"\n\
         threshold = 0.6\n\
         element = [\n",
    );
    for j in 0..RINGS {
        let t = TAU * j as f64 / RINGS as f64;
        let c = curve(t);
        let tg = norm(tangent(t));
        // The tangent is never vertical, so z x tangent is a valid normal.
        let n = norm(cross([0.0, 0.0, 1.0], tg));
        let b = cross(tg, n);
        let ring = 0.35 + 0.08 * (5.0 * t).sin();
        for i in 0..PER_RING {
            let phi = TAU * i as f64 / PER_RING as f64 + 4.0 * t;
            let r = ring * (1.0 + 0.08 * noise());
            let (cs, sn) = (phi.cos() * r, phi.sin() * r);
            let p = [0, 1, 2].map(|a| c[a] + n[a] * cs + b[a] * sn + 0.04 * noise());
            let radius = 0.7 + 0.06 * noise() + 0.08 * (3.0 * t + phi).sin();
            writeln!(
                s,
                "  {{ center = [{:.3}, {:.3}, {:.3}], radius = {:.3} }},",
                p[0], p[1], p[2], radius
            )
            .unwrap();
        }
    }
    s.push_str("]\n");
    s
}

#[test]
#[ignore = "writes examples/thousand-balls.toml when BLOBBY_REGENERATE=1"]
fn regenerate_thousand_balls() {
    if std::env::var_os("BLOBBY_REGENERATE").is_some() {
        std::fs::write(
            examples_dir().join("thousand-balls.toml"),
            thousand_balls_toml(),
        )
        .unwrap();
    }
}

/// `[camera]`: read with its defaults, round trips, and bad cameras are refused where they
/// are written.
#[test]
fn cameras_in_scene_files() {
    let s = scene::parse(
        &format!("[camera]\neye = [4, -6, 3]\ntarget = [0, 0, 0.5]\n{BALL}"),
        "t.toml",
    )
    .unwrap();
    let c = s.camera.unwrap().camera();
    assert_eq!(c.eye, Vec3::new(4.0, -6.0, 3.0));
    assert_eq!(c.target, Vec3::new(0.0, 0.0, 0.5));
    assert_eq!((c.up, c.fov_y), (Vec3::Z, 35.0));
    let s = scene::parse(
        &format!(
            "[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nup = [1, 0, 0]\nfov = 20\n{BALL}"
        ),
        "t.toml",
    )
    .unwrap();
    let c = s.camera.unwrap().camera();
    assert_eq!((c.up, c.fov_y), (Vec3::X, 20.0));
    let again = scene::parse(&toml::to_string(&s).unwrap(), "again.toml").unwrap();
    assert_eq!(again.camera, s.camera);
    let shapes = example("shapes.toml");
    assert!(shapes.camera.is_some(), "shapes.toml sets a camera");
    bad(
        &format!("[camera]\neye = [0, 0, 1]\ntarget = [0, 0, 1]\n{BALL}"),
        "3:10",
        &["target", "eye"],
    );
    bad(
        &format!("[camera]\neye = [0, 0, 5]\ntarget = [0, 0, 0]\n{BALL}"),
        "1:1",
        &["up", "along the view"],
    );
    bad(
        &format!("[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nfov = 180\n{BALL}"),
        "4:7",
        &["fov", "179", "180"],
    );
    bad(
        &format!("[camera]\neye = [0, -5, 0]\n{BALL}"),
        "1:1",
        &["target"],
    );
    bad(
        &format!("[camera]\neye = [0, -5, 0]\ntarget = [0, 0, 0]\nlens = 50\n{BALL}"),
        "4:1",
        &["lens"],
    );
}
