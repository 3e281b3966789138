//! Meshes of analytic surfaces: area, volume and topology against the exact values.

use blobby::extract::{ExtractOptions, Method, extract_field};
use blobby::field::{
    BoxedField, Csg, CsgOp, Field, Kernel, MetaElement, MetaGroup, MetaKind, Sdf, Transformed,
};
use blobby::grid::Resolution;
use blobby::mesh::{Mesh, MeshReport, validate};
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

fn assert_closed(r: &MeshReport, what: &str) {
    assert!(
        r.is_closed_manifold(),
        "{what}: not a closed manifold:\n{r}"
    );
}

fn blender_ball() -> BoxedField {
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    g.push(MetaElement::ball(Vec3::new(0.3, -0.2, 0.1), 2.0));
    Box::new(g.build())
}

fn check_sphere(field: &dyn Field, r: f64, cells: u32, what: &str) {
    for method in [Method::Mc33, Method::Classic] {
        let (m, rep) = mesh(field, cells, method);
        assert_closed(&rep, what);
        assert_eq!(rep.component_count(), 1, "{what}");
        assert_eq!(rep.genus(), Some(0), "{what}");
        let area = 4.0 * PI * r * r;
        let vol = 4.0 / 3.0 * PI * r * r * r;
        let ea = (rep.area - area).abs() / area;
        let ev = (rep.volume - vol).abs() / vol;
        assert!(
            ea < 0.01,
            "{what} at {cells}: area {} vs {area} ({ea:.4})",
            rep.area
        );
        assert!(
            ev < 0.005,
            "{what} at {cells}: volume {} vs {vol} ({ev:.4})",
            rep.volume
        );
        assert_eq!(m.normals.len(), m.positions.len());
    }
}

#[test]
fn blender_ball_sphere_64_and_256() {
    let f = blender_ball();
    let r = 2.0 * (1.0 - (0.6f64 / 2.0).powf(1.0 / 3.0)).sqrt();
    assert!((r - 1.150).abs() < 1e-3);
    check_sphere(&*f, r, 64, "metaball sphere");
    check_sphere(&*f, r, 256, "metaball sphere");
}

#[test]
fn sdf_sphere_64_and_256() {
    let f = Transformed::new(
        Box::new(Sdf::Sphere { radius: 1.3 }),
        Vec3::new(-0.4, 0.25, 2.0),
        Quat::IDENTITY,
        Vec3::ONE,
    );
    check_sphere(&f, 1.3, 64, "SDF sphere");
    check_sphere(&f, 1.3, 256, "SDF sphere");
}

#[test]
fn torus_has_genus_one() {
    let f = Transformed::new(
        Box::new(Sdf::Torus {
            major: 1.0,
            minor: 0.35,
        }),
        Vec3::ZERO,
        Quat::from_rotation_x(0.7),
        Vec3::ONE,
    );
    for method in [Method::Mc33, Method::Classic] {
        let (_, rep) = mesh(&f, 48, method);
        assert_closed(&rep, "torus");
        assert_eq!(rep.genus(), Some(1));
        let vol = 2.0 * PI * PI * 1.0 * 0.35 * 0.35;
        assert!(
            (rep.volume - vol).abs() / vol < 0.01,
            "torus volume {}",
            rep.volume
        );
    }
}

#[test]
fn two_separate_balls_are_two_components() {
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    g.push(MetaElement::ball(Vec3::new(-3.0, 0.0, 0.0), 2.0));
    g.push(MetaElement::ball(Vec3::new(3.0, 0.0, 0.0), 2.0));
    let (_, rep) = mesh(&g.build(), 64, Method::Mc33);
    assert_closed(&rep, "two balls");
    assert_eq!(rep.component_count(), 2);
    assert_eq!(rep.genus(), Some(0));
}

#[test]
fn negative_capsule_through_a_ball_makes_genus_one() {
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    g.push(MetaElement {
        radius: 3.0,
        stiffness: 4.0,
        ..MetaElement::ball(Vec3::ZERO, 3.0)
    });
    g.push(MetaElement {
        radius: 1.2,
        stiffness: 10.0,
        negative: true,
        size: Vec3::new(4.0, 1.0, 1.0),
        rotation: Quat::from_rotation_y(std::f32::consts::FRAC_PI_2),
        ..MetaElement::new(MetaKind::Capsule, Vec3::ZERO)
    });
    let (_, rep) = mesh(&g.build(), 64, Method::Mc33);
    assert_closed(&rep, "ball with a negative capsule");
    assert_eq!(rep.component_count(), 1);
    assert_eq!(rep.genus(), Some(1));
}

#[test]
fn csg_of_sdf_and_metaballs_is_closed() {
    let mut g = MetaGroup::new(Kernel::Wyvill, 0.5);
    g.push(MetaElement::ball(Vec3::new(0.8, 0.0, 0.0), 1.0));
    g.push(MetaElement::ball(Vec3::new(-0.6, 0.3, 0.0), 1.0));
    let boxed: BoxedField = Box::new(Sdf::RoundedBox {
        half: Vec3::splat(0.9),
        radius: 0.2,
    });
    let hole: BoxedField = Box::new(Sdf::Cylinder {
        radius: 0.4,
        half_height: 2.0,
    });
    let f = Csg::new(
        CsgOp::SmoothUnion(0.2),
        vec![
            Box::new(Csg::new(CsgOp::Difference, vec![boxed, hole])),
            Box::new(g.build()),
        ],
    );
    let (_, rep) = mesh(&f, 64, Method::Mc33);
    assert_closed(&rep, "CSG");
}

#[test]
fn print_report() {
    let f = blender_ball();
    let (m, rep) = mesh(&*f, 64, Method::Mc33);
    println!(
        "{} verts {} tris\n{rep}",
        m.positions.len(),
        m.triangles.len()
    );
}
