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

/// Blender's field for one element, written out independently of the library.
fn blender_formula(e: &MetaElement, p: Vec3) -> f32 {
    let s = e.stiffness.min(10.0) * if e.negative { -1.0 } else { 1.0 };
    let l = e.rotation.inverse() * (p - e.center);
    let size = e.size;
    let d = match e.kind {
        MetaKind::Ball => l,
        MetaKind::Capsule => Vec3::new(l.x - l.x.clamp(-size.x, size.x), l.y, l.z),
        MetaKind::Plane => Vec3::new(
            l.x - l.x.clamp(-size.x, size.x),
            l.y - l.y.clamp(-size.y, size.y),
            l.z,
        ),
        MetaKind::Cube => l - l.clamp(-size, size),
        MetaKind::Ellipsoid => l / size,
    };
    let q = 1.0 - d.length_squared() / (e.radius * e.radius);
    if q > 0.0 { s * q * q * q } else { 0.0 }
}

const KINDS: [MetaKind; 5] = [
    MetaKind::Ball,
    MetaKind::Capsule,
    MetaKind::Plane,
    MetaKind::Ellipsoid,
    MetaKind::Cube,
];

#[test]
fn blender_field_matches_the_formula_for_every_type() {
    let rot = Quat::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1);
    for (n, &kind) in KINDS.iter().enumerate() {
        for negative in [false, true] {
            let e = MetaElement {
                rotation: rot,
                radius: 1.7,
                stiffness: 3.5,
                size: Vec3::new(0.9, 0.6, 0.4),
                negative,
                ..MetaElement::new(kind, Vec3::new(0.2, -0.1, 0.5))
            };
            let mut g = MetaGroup::new(Kernel::Blender, 0.6);
            g.push(e);
            let f = g.build();
            let mut inside = 0;
            for i in 0..300 {
                let t = i as f32 * 0.37 + n as f32;
                let p = e.center
                    + Vec3::new(t.sin() * 1.6, (t * 1.3).cos() * 1.2, (t * 0.7).sin() * 1.4);
                let expect = 0.6 - blender_formula(&e, p);
                let got = f.value(p);
                inside += (blender_formula(&e, p) != 0.0) as usize;
                assert!(
                    (got - expect).abs() < 1e-5,
                    "{kind:?} negative {negative} at {p}: {got} vs {expect}"
                );
                let h = 1e-3;
                let fd = Vec3::new(
                    f.value(p + Vec3::X * h) - f.value(p - Vec3::X * h),
                    f.value(p + Vec3::Y * h) - f.value(p - Vec3::Y * h),
                    f.value(p + Vec3::Z * h) - f.value(p - Vec3::Z * h),
                ) / (2.0 * h);
                assert!(
                    (f.gradient(p) - fd).length() < 2e-2 * (1.0 + fd.length()),
                    "{kind:?} gradient at {p}: {} vs {fd}",
                    f.gradient(p)
                );
            }
            assert!(inside > 20, "{kind:?}: too few points in the support");
        }
    }
    // Blender caps stiffness at 10.
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    g.push(MetaElement {
        stiffness: 25.0,
        ..MetaElement::ball(Vec3::ZERO, 2.0)
    });
    assert!((g.build().value(Vec3::ZERO) - (0.6 - 10.0)).abs() < 1e-6);
}

#[test]
fn isolated_default_ball_has_radius_1_150_within_a_cell() {
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    g.push(MetaElement::new(MetaKind::Ball, Vec3::new(1.0, 2.0, 3.0)));
    let f = g.build();
    for cells in [16, 40, 100] {
        let (m, rep) = mesh(&f, cells, Method::Mc33);
        assert_closed(&rep, "default ball");
        // The bounds are the support box, 4 units wide.
        let h = 4.0 / cells as f32;
        for p in &m.positions {
            let r = (Vec3::from(*p) - Vec3::new(1.0, 2.0, 3.0)).length();
            assert!((r - 1.150).abs() < h, "vertex at radius {r}, cell {h}");
        }
    }
}

#[test]
fn every_kernel_and_type_meshes_closed() {
    let kernels = [
        Kernel::Blender,
        Kernel::Wyvill,
        Kernel::Osaka,
        Kernel::Blinn { blobbiness: 3.0 },
        Kernel::InverseSquare { cutoff: 3.0 },
    ];
    for k in kernels {
        let threshold = if matches!(k, Kernel::InverseSquare { .. }) {
            1.5
        } else {
            0.3
        };
        let mut g = MetaGroup::new(k, threshold);
        for (i, &kind) in KINDS.iter().enumerate() {
            g.push(MetaElement {
                rotation: Quat::from_rotation_z(0.4 * i as f32),
                ..MetaElement::new(kind, Vec3::new(4.5 * i as f32, 0.0, 0.0))
            });
        }
        g.push(MetaElement {
            negative: true,
            radius: 1.0,
            ..MetaElement::new(MetaKind::Ball, Vec3::new(9.0, 0.0, 1.0))
        });
        let f = g.build();
        let (_, rep) = mesh(&f, 160, Method::Mc33);
        assert_closed(&rep, &format!("{k:?}"));
        assert!(f.value(Vec3::ZERO) < 0.0, "{k:?}");
        assert_eq!(f.value(Vec3::splat(100.0)), threshold);
    }
}

#[test]
fn value_ranges_are_conservative() {
    let mut g = MetaGroup::new(Kernel::Blender, 0.6);
    for i in 0..40 {
        let t = i as f32;
        g.push(MetaElement {
            rotation: Quat::from_rotation_y(t),
            negative: i % 7 == 0,
            ..MetaElement::new(
                KINDS[i % 5],
                Vec3::new((t * 0.9).sin(), (t * 1.7).cos(), (t * 0.3).sin()) * 4.0,
            )
        });
    }
    let meta: BoxedField = Box::new(g.build());
    let sdf: BoxedField = Box::new(Transformed::new(
        Box::new(Sdf::Torus {
            major: 2.0,
            minor: 0.5,
        }),
        Vec3::new(0.5, 0.0, 0.0),
        Quat::from_rotation_x(0.5),
        Vec3::new(1.0, 2.0, 0.5),
    ));
    let f = Csg::new(CsgOp::SmoothDifference(0.5), vec![meta, sdf]);
    for i in 0..300 {
        let t = i as f32;
        let c = Vec3::new((t * 0.31).sin(), (t * 0.17).cos(), (t * 0.77).sin()) * 5.0;
        let b = blobby::field::Aabb::centered(c, Vec3::splat(0.05 + (i % 10) as f32 * 0.3));
        let r = f.range(&b);
        let mut pts = Vec::new();
        for k in 0..64 {
            let u = Vec3::new((k & 3) as f32, ((k >> 2) & 3) as f32, (k >> 4) as f32) / 3.0;
            let p = b.min + (b.max - b.min) * u;
            let v = f.value(p);
            pts.push(p);
            assert!(
                r.lo - 1e-4 <= v && v <= r.hi + 1e-4,
                "value {v} outside {r:?} at {p}"
            );
        }
        // Bulk evaluation agrees with point evaluation.
        let mut out = vec![0.0; pts.len()];
        f.values_in(&b, &pts, &mut out);
        for (p, o) in pts.iter().zip(&out) {
            assert!((f.value(*p) - o).abs() < 1e-5);
        }
    }
}
