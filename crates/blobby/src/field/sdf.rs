//! Signed-distance primitives, centred at the origin (place them with [`super::Transformed`]).
//! All are exact Euclidean distances (Lipschitz 1), so a box's value range is the value at
//! its centre plus or minus its half-diagonal.

use super::{Aabb, Field, Interval};
use glam::{Vec2, Vec3, Vec3Swizzles};

/// A signed-distance primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sdf {
    /// Sphere of `radius`.
    Sphere {
        /// Radius.
        radius: f32,
    },
    /// Box with half-extents `half`.
    Box {
        /// Half-extents.
        half: Vec3,
    },
    /// Box with half-extents `half` whose edges are rounded with `radius`.
    RoundedBox {
        /// Outer half-extents.
        half: Vec3,
        /// Rounding radius (at most the smallest half-extent).
        radius: f32,
    },
    /// Torus around the y axis.
    Torus {
        /// Distance from the centre to the tube's centre line.
        major: f32,
        /// Tube radius.
        minor: f32,
    },
    /// Capped cylinder along y.
    Cylinder {
        /// Radius.
        radius: f32,
        /// Half of the height.
        half_height: f32,
    },
    /// Segment `a`-`b` swept by a sphere of `radius`.
    Capsule {
        /// First end.
        a: Vec3,
        /// Second end.
        b: Vec3,
        /// Radius.
        radius: f32,
    },
    /// Half-space `normal . p <= offset` (unbounded).
    Plane {
        /// Unit normal, pointing outside.
        normal: Vec3,
        /// Offset along the normal.
        offset: f32,
    },
}

fn box_dist(p: Vec3, half: Vec3) -> f32 {
    let q = p.abs() - half;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
}

fn box_grad(p: Vec3, half: Vec3) -> Vec3 {
    let q = p.abs() - half;
    let s = Vec3::select(p.cmplt(Vec3::ZERO), -Vec3::ONE, Vec3::ONE);
    if q.max_element() > 0.0 {
        (q.max(Vec3::ZERO).normalize_or_zero()) * s
    } else {
        let axis = if q.x >= q.y && q.x >= q.z {
            Vec3::X
        } else if q.y >= q.z {
            Vec3::Y
        } else {
            Vec3::Z
        };
        axis * s
    }
}

impl Sdf {
    fn capsule_v(p: Vec3, a: Vec3, b: Vec3) -> Vec3 {
        let pa = p - a;
        let ba = b - a;
        let l2 = ba.length_squared();
        let h = if l2 > 0.0 {
            (pa.dot(ba) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        pa - ba * h
    }
}

impl Field for Sdf {
    /// Every primitive is a signed distance: 1 (a plane, the length of its normal).
    fn lipschitz(&self) -> Option<f32> {
        match *self {
            Sdf::Plane { normal, .. } => Some(normal.length()),
            _ => Some(1.0),
        }
    }
    fn value(&self, p: Vec3) -> f32 {
        match *self {
            Sdf::Sphere { radius } => p.length() - radius,
            Sdf::Box { half } => box_dist(p, half),
            Sdf::RoundedBox { half, radius } => box_dist(p, half - Vec3::splat(radius)) - radius,
            Sdf::Torus { major, minor } => Vec2::new(p.xz().length() - major, p.y).length() - minor,
            Sdf::Cylinder {
                radius,
                half_height,
            } => {
                let d = Vec2::new(p.xz().length() - radius, p.y.abs() - half_height);
                d.max_element().min(0.0) + d.max(Vec2::ZERO).length()
            }
            Sdf::Capsule { a, b, radius } => Self::capsule_v(p, a, b).length() - radius,
            Sdf::Plane { normal, offset } => normal.dot(p) - offset,
        }
    }

    fn gradient(&self, p: Vec3) -> Vec3 {
        let radial = |p: Vec3| {
            let r = p.xz().length();
            if r > 0.0 {
                Vec3::new(p.x / r, 0.0, p.z / r)
            } else {
                Vec3::X
            }
        };
        match *self {
            Sdf::Sphere { .. } => p.try_normalize().unwrap_or(Vec3::Y),
            Sdf::Box { half } => box_grad(p, half),
            Sdf::RoundedBox { half, radius } => box_grad(p, half - Vec3::splat(radius)),
            Sdf::Torus { major, .. } => {
                let q = Vec2::new(p.xz().length() - major, p.y);
                let q = q.try_normalize().unwrap_or(Vec2::Y);
                radial(p) * q.x + Vec3::Y * q.y
            }
            Sdf::Cylinder {
                radius,
                half_height,
            } => {
                let d = Vec2::new(p.xz().length() - radius, p.y.abs() - half_height);
                let up = Vec3::Y * p.y.signum();
                if d.x <= 0.0 && d.y <= 0.0 {
                    if d.x > d.y { radial(p) } else { up }
                } else {
                    let m = d.max(Vec2::ZERO).normalize_or_zero();
                    radial(p) * m.x + up * m.y
                }
            }
            Sdf::Capsule { a, b, .. } => {
                Self::capsule_v(p, a, b).try_normalize().unwrap_or(Vec3::Y)
            }
            Sdf::Plane { normal, .. } => normal,
        }
    }

    fn bounds(&self) -> Aabb {
        match *self {
            Sdf::Sphere { radius } => Aabb::centered(Vec3::ZERO, Vec3::splat(radius)),
            Sdf::Box { half } | Sdf::RoundedBox { half, .. } => Aabb::centered(Vec3::ZERO, half),
            Sdf::Torus { major, minor } => {
                Aabb::centered(Vec3::ZERO, Vec3::new(major + minor, minor, major + minor))
            }
            Sdf::Cylinder {
                radius,
                half_height,
            } => Aabb::centered(Vec3::ZERO, Vec3::new(radius, half_height, radius)),
            Sdf::Capsule { a, b, radius } => Aabb::new(a.min(b), a.max(b)).expand(radius),
            Sdf::Plane { .. } => Aabb::INFINITE,
        }
    }

    /// Every primitive but the plane is an exact distance: at least the distance to the
    /// bounds, which hold the surface.
    fn outside_lower_bound(&self, d: f32) -> f32 {
        match self {
            Sdf::Plane { .. } => 0.0,
            _ => d,
        }
    }

    fn seeds(&self, out: &mut Vec<Vec3>) {
        match *self {
            Sdf::Sphere { .. }
            | Sdf::Box { .. }
            | Sdf::RoundedBox { .. }
            | Sdf::Cylinder { .. } => out.push(Vec3::ZERO),
            Sdf::Torus { major, .. } => out.push(Vec3::new(major, 0.0, 0.0)),
            Sdf::Capsule { a, .. } => out.push(a),
            Sdf::Plane { .. } => {}
        }
    }
    fn range(&self, b: &Aabb) -> Interval {
        if let Sdf::Plane { normal, offset } = *self {
            let c = normal.dot(b.center()) - offset;
            let h = normal.abs().dot(b.size() * 0.5);
            return Interval::new(c - h, c + h);
        }
        let c = self.value(b.center());
        let h = (b.size() * 0.5).length();
        Interval::new(c - h, c + h)
    }
}
