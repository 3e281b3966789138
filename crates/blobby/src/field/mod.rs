//! Scalar fields: the [`Field`] trait, metaball groups, signed-distance primitives, CSG and
//! transforms.
//!
//! **Sign convention.** Every field in blobby is negative inside the surface, positive
//! outside, and the surface is its zero set. A metaball group's field is
//! `threshold - sum(contributions)`; an SDF is a signed distance.

mod aabb;
mod meta;
mod ops;
mod sdf;
mod union_index;

pub use aabb::{Aabb, Interval};
pub use meta::{Kernel, MetaElement, MetaGroup, MetaGroupField, MetaKind};
pub use ops::{Csg, CsgOp, Transformed};
pub use sdf::Sdf;

use glam::Vec3;

/// A scalar field over 3D space, negative inside.
///
/// Implementations must be cheap to share between threads. The bulk entry point
/// [`Field::values_in`] is what samplers call: one dynamic dispatch per batch of points.
pub trait Field: Send + Sync {
    /// The value at `p`.
    fn value(&self, p: Vec3) -> f32;

    /// The gradient at `p` (pointing outward, since inside is negative). The default uses
    /// central differences with a step of `1e-3` of the bounding box's diagonal.
    fn gradient(&self, p: Vec3) -> Vec3 {
        let b = self.bounds();
        let d = if b.is_finite() {
            b.size().length()
        } else {
            1.0
        };
        let h = (d * 1e-4).max(1e-5);
        Vec3::new(
            self.value(p + Vec3::X * h) - self.value(p - Vec3::X * h),
            self.value(p + Vec3::Y * h) - self.value(p - Vec3::Y * h),
            self.value(p + Vec3::Z * h) - self.value(p - Vec3::Z * h),
        ) / (2.0 * h)
    }

    /// A box outside which the field is positive (the surface cannot be there).
    /// It may be infinite (an SDF plane, say).
    fn bounds(&self) -> Aabb;

    /// A conservative range of the values over the box `b`: every value of the field at a
    /// point of `b` lies within it.
    fn range(&self, b: &Aabb) -> Interval;

    /// A lower bound of the value at every point whose distance from [`Field::bounds`] is at
    /// least `d > 0` (a non-decreasing function of `d`). The default, 0, says only that the
    /// field is positive outside its bounds; distance fields grow like `d`, and a metaball
    /// group is its threshold there. Unions of many children use it to skip children too far
    /// away to be the minimum without evaluating them.
    fn outside_lower_bound(&self, d: f32) -> f32 {
        let _ = d;
        0.0
    }

    /// Values at many points; `out.len() == points.len()`.
    fn values(&self, points: &[Vec3], out: &mut [f32]) {
        for (o, &p) in out.iter_mut().zip(points) {
            *o = self.value(p);
        }
    }

    /// Values at many points that all lie inside `region`. Implementations use the region
    /// to visit only the parts of the field that reach it (metaball groups gather the
    /// elements whose support overlaps `region` once per call).
    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
        let _ = region;
        self.values(points, out);
    }

    /// Values at the nodes of a lattice (see [`Lattice`]), all inside `region`;
    /// `out.len() == lattice.len()`. The same
    /// numbers as [`Field::values_in`] at those points (metaball groups take the distances
    /// along each axis once per element and row).
    fn values_on_lattice(&self, region: &Aabb, lattice: &Lattice<'_>, out: &mut [f32]) {
        lattice.with_points(|points| self.values_in(region, points, out));
    }

    /// Gradients at many points, anywhere: the numbers of [`Field::gradient`], exactly.
    /// Metaball groups sort the points by the cell of their culling grid and take each cell's
    /// elements once for all of its points (the normals of a mesh's vertices).
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
        for (g, &p) in out.iter_mut().zip(points) {
            *g = self.gradient(p);
        }
    }

    /// Values and gradients at many points that all lie inside `region`:
    /// `values.len() == gradients.len() == points.len()`. The numbers of
    /// [`Field::values_in`] and [`Field::gradient`], up to the order of the sums; metaball
    /// groups gather the elements that reach `region` once and take each element's distance
    /// once for both (dual contouring's crossings and their normals, brick by brick).
    fn values_gradients_in(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        self.values_in(region, points, values);
        for (g, &p) in gradients.iter_mut().zip(points) {
            *g = self.gradient(p);
        }
    }

    /// Appends points near which the inside may lie: where a polygoniser that walks from
    /// seeds starts (continuation), and where one that samples a lattice looks for blobs
    /// that fall between its nodes. A metaball group gives its elements' centres, and for
    /// two elements that reach each other with neither centre inside, the point between
    /// them where the group's field is lowest when it is inside there; a primitive gives
    /// its centre. Seeds are hints: a seed may be outside, and a part of the inside may
    /// have none. The default gives none.
    fn seeds(&self, out: &mut Vec<Vec3>) {
        let _ = out;
    }

    /// A Lipschitz constant of the field, where the field is a distance bound: no value
    /// changes faster than this per unit of distance, so that the surface is at least
    /// `value / L` from a point outside (ray casting then steps by that: sphere tracing).
    /// Signed-distance primitives are 1, CSG over distance bounds the largest of its
    /// operands'; a metaball group is none (its field is not a distance), and so is anything
    /// over one.
    fn lipschitz(&self) -> Option<f32> {
        None
    }

    /// The field along one ray, for ray casting. The default asks the field's own
    /// [`Field::value`] and [`Field::range`] (over each segment's box); a metaball group
    /// gathers the elements whose support the ray crosses once (its "active" elements, each
    /// with the span of the ray inside its support), and each value or range along the ray
    /// visits only those that reach it. CSG and transforms pass the ray on.
    fn along(&self, ray: &Ray) -> Box<dyn RayField + '_> {
        Box::new(PointsAlong {
            field: self,
            ray: *ray,
        })
    }
}

/// The line `origin + t dir` for `t` in `[t0, t1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Where `t` is 0.
    pub origin: Vec3,
    /// The direction (any length but zero: a transform passes the ray on unnormalised).
    pub dir: Vec3,
    /// Where the span starts.
    pub t0: f32,
    /// Where it ends.
    pub t1: f32,
}

impl Ray {
    /// The point at `t`.
    #[inline]
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }

    /// The box of the segment from `a` to `b`.
    #[inline]
    pub fn segment_box(&self, a: f32, b: f32) -> Aabb {
        let (pa, pb) = (self.at(a), self.at(b));
        Aabb::new(pa.min(pb), pa.max(pb))
    }

    /// The parameters, within the span, where the ray is inside `b` (closed), if any.
    pub fn clip(&self, b: &Aabb) -> Option<(f32, f32)> {
        let (mut t0, mut t1) = (self.t0, self.t1);
        for a in 0..3 {
            let inv = 1.0 / self.dir[a];
            let (mut lo, mut hi) = (
                (b.min[a] - self.origin[a]) * inv,
                (b.max[a] - self.origin[a]) * inv,
            );
            if lo > hi {
                std::mem::swap(&mut lo, &mut hi);
            }
            // Parallel to the slab: NaN from an infinite side, or an empty span.
            if lo.is_nan() || hi.is_nan() || self.dir[a] == 0.0 {
                if self.origin[a] < b.min[a] || self.origin[a] > b.max[a] {
                    return None;
                }
                continue;
            }
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

/// A field along one ray (see [`Field::along`]).
pub trait RayField {
    /// The value at the ray's point `t`.
    fn value(&self, t: f32) -> f32;
    /// A conservative range of the values over the ray's points from `a` to `b` (`a <= b`).
    fn range(&self, a: f32, b: f32) -> Interval;
}

/// A field along a ray through its point methods.
struct PointsAlong<'a, F: ?Sized> {
    field: &'a F,
    ray: Ray,
}

impl<F: Field + ?Sized> RayField for PointsAlong<'_, F> {
    fn value(&self, t: f32) -> f32 {
        self.field.value(self.ray.at(t))
    }
    fn range(&self, a: f32, b: f32) -> Interval {
        self.field.range(&self.ray.segment_box(a, b))
    }
}

/// The points `(xs[i], ys[j], zs[k])`, `i` fastest: the nodes of a brick.
#[derive(Clone, Copy, Debug)]
pub struct Lattice<'a> {
    /// Coordinates along x.
    pub xs: &'a [f32],
    /// Coordinates along y.
    pub ys: &'a [f32],
    /// Coordinates along z.
    pub zs: &'a [f32],
}

impl Lattice<'_> {
    /// The number of points.
    pub fn len(&self) -> usize {
        self.xs.len() * self.ys.len() * self.zs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `(y, z)` of each row of points, in order.
    pub fn rows(&self) -> impl Iterator<Item = (f32, f32)> + '_ {
        self.zs
            .iter()
            .flat_map(|&z| self.ys.iter().map(move |&y| (y, z)))
    }

    /// Calls `f` with the points, `x` fastest, in a reused buffer.
    pub(crate) fn with_points<R>(&self, f: impl FnOnce(&[Vec3]) -> R) -> R {
        ops::with_vec3(self.len(), |points| {
            for (row, (y, z)) in points
                .chunks_exact_mut(self.xs.len().max(1))
                .zip(self.rows())
            {
                for (p, &x) in row.iter_mut().zip(self.xs) {
                    *p = Vec3::new(x, y, z);
                }
            }
            f(points)
        })
    }
}

/// Smart pointers to fields are fields.
macro_rules! forward_field {
    ($($ptr:ident)::+) => {
        impl<F: Field + ?Sized> Field for $($ptr)::+<F> {
            fn value(&self, p: Vec3) -> f32 {
                (**self).value(p)
            }
            fn gradient(&self, p: Vec3) -> Vec3 {
                (**self).gradient(p)
            }
            fn bounds(&self) -> Aabb {
                (**self).bounds()
            }
            fn range(&self, b: &Aabb) -> Interval {
                (**self).range(b)
            }
            fn values(&self, points: &[Vec3], out: &mut [f32]) {
                (**self).values(points, out)
            }
            fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
                (**self).values_in(region, points, out)
            }
            fn values_on_lattice(&self, region: &Aabb, lattice: &Lattice<'_>, out: &mut [f32]) {
                (**self).values_on_lattice(region, lattice, out)
            }
            fn outside_lower_bound(&self, d: f32) -> f32 {
                (**self).outside_lower_bound(d)
            }
            fn seeds(&self, out: &mut Vec<Vec3>) {
                (**self).seeds(out)
            }
            fn values_gradients_in(
                &self,
                region: &Aabb,
                points: &[Vec3],
                values: &mut [f32],
                gradients: &mut [Vec3],
            ) {
                (**self).values_gradients_in(region, points, values, gradients)
            }
            fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
                (**self).gradients(points, out)
            }
            fn along(&self, ray: &Ray) -> Box<dyn RayField + '_> {
                (**self).along(ray)
            }
            fn lipschitz(&self) -> Option<f32> {
                (**self).lipschitz()
            }
        }
    };
}

forward_field!(Box);
forward_field!(std::sync::Arc);

/// A boxed, shareable field.
pub type BoxedField = Box<dyn Field>;
