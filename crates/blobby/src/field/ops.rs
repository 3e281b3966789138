//! Constructive solid geometry and transforms.
//!
//! Union is `min`, intersection `max`, difference `max(a, -b)`; the smooth variants use the
//! polynomial smooth minimum `smin(a, b, k) = mix(b, a, h) - k h (1 - h)` with
//! `h = clamp(1/2 + (b - a) / 2k, 0, 1)`, which lies within `k/4` below `min(a, b)`.

use super::union_index::{MIN_CHILDREN, UnionIndex};
use super::{Aabb, BoxedField, Field, Interval, Ray, RayField};
use glam::{Mat3, Quat, Vec3};
use std::cell::RefCell;

thread_local! {
    static F32_POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
    static VEC3_POOL: RefCell<Vec<Vec<Vec3>>> = const { RefCell::new(Vec::new()) };
}

fn with_f32<R>(n: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    let mut v = F32_POOL.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.resize(n, 0.0);
    let r = f(&mut v[..n]);
    F32_POOL.with(|p| p.borrow_mut().push(v));
    r
}

/// Calls `f` with a buffer of `n` points from this thread's pool (re-entrant: a nested call
/// takes another buffer).
pub(super) fn with_vec3<R>(n: usize, f: impl FnOnce(&mut [Vec3]) -> R) -> R {
    let mut v = VEC3_POOL.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.resize(n, Vec3::ZERO);
    let r = f(&mut v[..n]);
    VEC3_POOL.with(|p| p.borrow_mut().push(v));
    r
}

/// A CSG operation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CsgOp {
    /// `min`.
    Union,
    /// `max`.
    Intersection,
    /// `max(a, -b)`: the first operand minus the others.
    Difference,
    /// Smooth union with blend radius `k`.
    SmoothUnion(f32),
    /// Smooth intersection with blend radius `k`.
    SmoothIntersection(f32),
    /// Smooth difference with blend radius `k`.
    SmoothDifference(f32),
}

/// `(value, h)` of the polynomial smooth minimum; the gradient is `h ga + (1-h) gb`.
#[inline]
fn smin(a: f32, b: f32, k: f32) -> (f32, f32) {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    (b + (a - b) * h - k * h * (1.0 - h), h)
}

/// The most the polynomial smooth minimum of values in `a` and `b` lies below (or the
/// maximum above) the plain one: `k h (1 - h)` is `k/4 (1 - (gap/k)²)` where the operands
/// are `gap` apart, and nothing when they are `k` or more apart.
#[inline]
fn smooth_deficit(a: Interval, b: Interval, k: f32) -> f32 {
    let gap = (a.lo - b.hi).max(b.lo - a.hi).max(0.0);
    if gap >= k {
        return 0.0;
    }
    let r = gap / k;
    // Rounded up a little: the range must hold every value.
    0.25 * k * (1.0 - r * r) * (1.0 + 1e-6)
}

impl CsgOp {
    /// Combines two values with their gradients.
    #[inline]
    fn combine(self, a: f32, b: f32, ga: Vec3, gb: Vec3) -> (f32, Vec3) {
        match self {
            CsgOp::Union => {
                if a <= b {
                    (a, ga)
                } else {
                    (b, gb)
                }
            }
            CsgOp::Intersection => {
                if a >= b {
                    (a, ga)
                } else {
                    (b, gb)
                }
            }
            CsgOp::Difference => {
                if a >= -b {
                    (a, ga)
                } else {
                    (-b, -gb)
                }
            }
            CsgOp::SmoothUnion(k) => {
                let (v, h) = smin(a, b, k);
                (v, ga * h + gb * (1.0 - h))
            }
            CsgOp::SmoothIntersection(k) => {
                let (v, h) = smin(-a, -b, k);
                (-v, ga * h + gb * (1.0 - h))
            }
            CsgOp::SmoothDifference(k) => {
                let (v, h) = smin(-a, b, k);
                (-v, ga * h - gb * (1.0 - h))
            }
        }
    }

    #[inline]
    fn value(self, a: f32, b: f32) -> f32 {
        match self {
            CsgOp::Union => a.min(b),
            CsgOp::Intersection => a.max(b),
            CsgOp::Difference => a.max(-b),
            CsgOp::SmoothUnion(k) => smin(a, b, k).0,
            CsgOp::SmoothIntersection(k) => -smin(-a, -b, k).0,
            CsgOp::SmoothDifference(k) => -smin(-a, b, k).0,
        }
    }

    fn range(self, a: Interval, b: Interval) -> Interval {
        match self {
            CsgOp::Union => a.min(b),
            CsgOp::Intersection => a.max(b),
            CsgOp::Difference => a.max(b.negated()),
            CsgOp::SmoothUnion(k) => {
                let m = a.min(b);
                Interval::new(m.lo - smooth_deficit(a, b, k), m.hi)
            }
            CsgOp::SmoothIntersection(k) => {
                let m = a.max(b);
                Interval::new(m.lo, m.hi + smooth_deficit(a, b, k))
            }
            CsgOp::SmoothDifference(k) => {
                let nb = b.negated();
                let m = a.max(nb);
                Interval::new(m.lo, m.hi + smooth_deficit(a, nb, k))
            }
        }
    }

    fn bounds(self, a: Aabb, b: Aabb) -> Aabb {
        match self {
            CsgOp::Union => a.union(&b),
            CsgOp::SmoothUnion(k) => a.union(&b).expand(k),
            CsgOp::Intersection | CsgOp::SmoothIntersection(_) => a.intersection(&b),
            CsgOp::Difference | CsgOp::SmoothDifference(_) => a,
        }
    }
}

/// An n-ary CSG node: the operation folded left over the operands.
///
/// A union of many children ([`union_index`](super::union_index)) keeps an octree of which
/// children can be the minimum where: values, ranges and gradients then fold only those, and
/// give the same numbers as the fold over all of them.
pub struct Csg {
    op: CsgOp,
    children: Vec<BoxedField>,
    bounds: Aabb,
    pub(super) index: Option<UnionIndex>,
}

impl Csg {
    /// `op` over `children` (at least one).
    pub fn new(op: CsgOp, children: Vec<BoxedField>) -> Self {
        assert!(!children.is_empty(), "a CSG node needs an operand");
        let mut bounds = children[0].bounds();
        for c in &children[1..] {
            bounds = op.bounds(bounds, c.bounds());
        }
        let index = (op == CsgOp::Union && children.len() >= MIN_CHILDREN)
            .then(|| UnionIndex::new(&children))
            .flatten();
        Self {
            op,
            children,
            bounds,
            index,
        }
    }

    /// `op` over `children` without the index of a large union (to compare against).
    #[cfg(test)]
    pub(crate) fn unindexed(op: CsgOp, children: Vec<BoxedField>) -> Self {
        let mut c = Self::new(op, children);
        c.index = None;
        c
    }

    /// `region` grown to hold `points` where the union's index will pick children by it:
    /// points outside the region they come with are not covered by its children.
    fn covering(&self, region: &Aabb, points: &[Vec3]) -> Aabb {
        if self.index.is_some() && region.is_finite() {
            points
                .iter()
                .fold(*region, |b, &p| b.union(&Aabb::new(p, p)))
        } else {
            *region
        }
    }

    /// Calls `f` with the children that decide the field over `region` (all of them, or
    /// those the union's index keeps there).
    fn with_children<R>(
        &self,
        region: &Aabb,
        f: impl FnOnce(&mut dyn Iterator<Item = &BoxedField>) -> R,
    ) -> R {
        let mut f = Some(f);
        if let Some(ix) = &self.index {
            let r = ix.with_region(&self.children, region, |list| {
                let f = f.take().expect("called once");
                f(&mut list.iter().map(|&i| &self.children[i as usize]))
            });
            if let Some(r) = r {
                return r;
            }
        }
        let f = f.take().expect("called once");
        f(&mut self.children.iter())
    }
}

/// A child's view along a ray, its values times a factor (a transform's).
struct Scaled<'a> {
    inner: Box<dyn RayField + 'a>,
    factor: f32,
}

impl RayField for Scaled<'_> {
    fn value(&self, t: f32) -> f32 {
        self.inner.value(t) * self.factor
    }
    fn range(&self, a: f32, b: f32) -> Interval {
        self.inner.range(a, b).scale(self.factor)
    }
}

/// A CSG node's operands along a ray.
struct CsgAlong<'a> {
    op: CsgOp,
    children: Vec<Box<dyn RayField + 'a>>,
}

impl RayField for CsgAlong<'_> {
    fn value(&self, t: f32) -> f32 {
        let mut cs = self.children.iter();
        let mut v = cs.next().map_or(f32::INFINITY, |c| c.value(t));
        for c in cs {
            v = self.op.value(v, c.value(t));
        }
        v
    }
    fn range(&self, a: f32, b: f32) -> Interval {
        let mut cs = self.children.iter();
        let mut r = cs
            .next()
            .map_or(Interval::point(f32::INFINITY), |c| c.range(a, b));
        for c in cs {
            r = self.op.range(r, c.range(a, b));
        }
        r
    }
}

impl Field for Csg {
    /// The largest of the operands' (a minimum, a maximum or a negation of functions is no
    /// steeper than the steepest; the polynomial smooth minimum's gradient is a convex
    /// combination of the operands').
    fn lipschitz(&self) -> Option<f32> {
        self.children
            .iter()
            .try_fold(0.0f32, |l, c| c.lipschitz().map(|x| l.max(x)))
    }
    /// Each operand along the ray, folded as at points; a large union (with its index of
    /// which children matter where) is asked point by point.
    fn along(&self, ray: &Ray) -> Box<dyn RayField + '_> {
        if self.index.is_some() {
            return Box::new(super::PointsAlong {
                field: self,
                ray: *ray,
            });
        }
        Box::new(CsgAlong {
            op: self.op,
            children: self.children.iter().map(|c| c.along(ray)).collect(),
        })
    }
    fn value(&self, p: Vec3) -> f32 {
        self.with_children(&Aabb::new(p, p), |cs| {
            let mut v = cs.next().map_or(f32::INFINITY, |c| c.value(p));
            for c in cs {
                v = self.op.value(v, c.value(p));
            }
            v
        })
    }
    fn gradient(&self, p: Vec3) -> Vec3 {
        self.with_children(&Aabb::new(p, p), |cs| {
            let Some(first) = cs.next() else {
                return Vec3::ZERO;
            };
            let mut v = first.value(p);
            let mut g = first.gradient(p);
            for c in cs {
                (v, g) = self.op.combine(v, c.value(p), g, c.gradient(p));
            }
            g
        })
    }
    fn bounds(&self) -> Aabb {
        self.bounds
    }
    fn outside_lower_bound(&self, d: f32) -> f32 {
        // A point at distance d from these bounds is at least as far from the bounds of
        // every child that bounds them (all of a union's, the first of a difference's).
        let first = || self.children[0].outside_lower_bound(d);
        let all = || {
            self.children
                .iter()
                .map(|c| c.outside_lower_bound(d))
                .fold(f32::INFINITY, f32::min)
        };
        match self.op {
            CsgOp::Union => all(),
            // Each step of the fold lies at most k/4 below the minimum.
            CsgOp::SmoothUnion(k) => all() - (self.children.len() - 1) as f32 * 0.25 * k,
            CsgOp::Difference | CsgOp::SmoothDifference(_) => first(),
            // Outside the common box means outside some child's, by an unknown distance; the
            // maximum is at least that child's value there.
            CsgOp::Intersection | CsgOp::SmoothIntersection(_) => self
                .children
                .iter()
                .map(|c| c.outside_lower_bound(0.0))
                .fold(f32::INFINITY, f32::min),
        }
    }
    fn range(&self, b: &Aabb) -> Interval {
        self.with_children(b, |cs| {
            let mut r = cs
                .next()
                .map_or(Interval::point(f32::INFINITY), |c| c.range(b));
            for c in cs {
                r = self.op.range(r, c.range(b));
            }
            r
        })
    }
    fn values(&self, points: &[Vec3], out: &mut [f32]) {
        self.values_in(&Aabb::INFINITE, points, out);
    }
    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
        let region = self.covering(region, points);
        self.with_children(&region, |cs| {
            let Some(first) = cs.next() else {
                out.fill(f32::INFINITY);
                return;
            };
            first.values_in(&region, points, out);
            with_f32(points.len(), |tmp| {
                for c in cs {
                    c.values_in(&region, points, tmp);
                    for (o, &t) in out.iter_mut().zip(tmp.iter()) {
                        *o = self.op.value(*o, t);
                    }
                }
            });
        })
    }
    /// Each operand's gradients in bulk, combined as [`Field::gradient`] combines them (with
    /// each operand's value at the point), so the numbers are the same; a union with an index
    /// picks its operands point by point.
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
        if self.index.is_some() {
            for (g, &p) in out.iter_mut().zip(points) {
                *g = self.gradient(p);
            }
            return;
        }
        let (first, rest) = self.children.split_first().expect("an operand");
        first.gradients(points, out);
        with_f32(points.len(), |values| {
            for (v, &p) in values.iter_mut().zip(points) {
                *v = first.value(p);
            }
            with_vec3(points.len(), |tg| {
                for c in rest {
                    c.gradients(points, tg);
                    for k in 0..points.len() {
                        (values[k], out[k]) =
                            self.op
                                .combine(values[k], c.value(points[k]), out[k], tg[k]);
                    }
                }
            })
        });
    }
    fn values_gradients_in(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        let region = self.covering(region, points);
        self.with_children(&region, |cs| {
            let Some(first) = cs.next() else {
                values.fill(f32::INFINITY);
                gradients.fill(Vec3::ZERO);
                return;
            };
            first.values_gradients_in(&region, points, values, gradients);
            with_f32(points.len(), |tv| {
                with_vec3(points.len(), |tg| {
                    for c in cs {
                        c.values_gradients_in(&region, points, tv, tg);
                        for k in 0..points.len() {
                            (values[k], gradients[k]) =
                                self.op.combine(values[k], tv[k], gradients[k], tg[k]);
                        }
                    }
                })
            });
        })
    }
    /// Every operand's seeds for a union; the first operand's for an intersection or a
    /// difference (the inside lies in it).
    fn seeds(&self, out: &mut Vec<Vec3>) {
        match self.op {
            CsgOp::Union | CsgOp::SmoothUnion(_) => self.children.iter().for_each(|c| c.seeds(out)),
            _ => self.children[0].seeds(out),
        }
    }
}

/// A field moved by `translation`, `rotation` and a per-axis `scale` (applied in that order
/// from the local frame: `world = translation + rotation * (scale * local)`). The value is the
/// child's value times the smallest scale factor, so a distance field stays a lower bound of
/// the distance (exact for uniform scale) and value ranges stay conservative.
pub struct Transformed {
    child: BoxedField,
    rot: Mat3,
    inv_rot: Mat3,
    translation: Vec3,
    scale: Vec3,
    inv_scale: Vec3,
    factor: f32,
}

impl Transformed {
    /// Wraps `child`; `scale` components must be positive.
    pub fn new(child: BoxedField, translation: Vec3, rotation: Quat, scale: Vec3) -> Self {
        let rot = Mat3::from_quat(rotation.normalize());
        Self {
            child,
            rot,
            inv_rot: rot.transpose(),
            translation,
            scale,
            inv_scale: Vec3::ONE / scale,
            factor: scale.min_element(),
        }
    }

    #[inline]
    fn to_local(&self, p: Vec3) -> Vec3 {
        (self.inv_rot * (p - self.translation)) * self.inv_scale
    }

    fn local_box(&self, b: &Aabb) -> Aabb {
        let m = Mat3::from_diagonal(self.inv_scale) * self.inv_rot;
        b.transformed(m, -(m * self.translation))
    }
}

impl Field for Transformed {
    fn value(&self, p: Vec3) -> f32 {
        self.child.value(self.to_local(p)) * self.factor
    }
    fn gradient(&self, p: Vec3) -> Vec3 {
        let g = self.child.gradient(self.to_local(p));
        self.rot * (g * self.inv_scale) * self.factor
    }
    fn bounds(&self) -> Aabb {
        self.child
            .bounds()
            .transformed(self.rot * Mat3::from_diagonal(self.scale), self.translation)
    }
    fn range(&self, b: &Aabb) -> Interval {
        self.child.range(&self.local_box(b)).scale(self.factor)
    }
    /// The child's: a step of `h` in the world is at most `h / smallest scale` in the
    /// child's frame, and the value is scaled by the smallest scale.
    fn lipschitz(&self) -> Option<f32> {
        self.child.lipschitz()
    }
    /// The ray in the child's frame, with the same parameters.
    fn along(&self, ray: &Ray) -> Box<dyn RayField + '_> {
        let local = Ray {
            origin: self.to_local(ray.origin),
            dir: (self.inv_rot * ray.dir) * self.inv_scale,
            ..*ray
        };
        Box::new(Scaled {
            inner: self.child.along(&local),
            factor: self.factor,
        })
    }
    /// A point at distance `d` from these bounds (which hold the moved child's bounds) is
    /// at least `d / largest scale` from the child's bounds in its own frame.
    fn outside_lower_bound(&self, d: f32) -> f32 {
        self.child.outside_lower_bound(d / self.scale.max_element()) * self.factor
    }
    fn values(&self, points: &[Vec3], out: &mut [f32]) {
        self.values_in(&Aabb::INFINITE, points, out);
    }
    fn seeds(&self, out: &mut Vec<Vec3>) {
        let from = out.len();
        self.child.seeds(out);
        for p in &mut out[from..] {
            *p = self.translation + self.rot * (*p * self.scale);
        }
    }
    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
        let local_region = if region.is_finite() {
            self.local_box(region)
        } else {
            Aabb::INFINITE
        };
        with_vec3(points.len(), |local| {
            for (l, &p) in local.iter_mut().zip(points) {
                *l = self.to_local(p);
            }
            self.child.values_in(&local_region, local, out);
        });
        for o in out.iter_mut() {
            *o *= self.factor;
        }
    }
    fn values_gradients_in(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        let local_region = if region.is_finite() {
            self.local_box(region)
        } else {
            Aabb::INFINITE
        };
        with_vec3(points.len(), |local| {
            for (l, &p) in local.iter_mut().zip(points) {
                *l = self.to_local(p);
            }
            self.child
                .values_gradients_in(&local_region, local, values, gradients);
        });
        for (v, g) in values.iter_mut().zip(gradients.iter_mut()) {
            *v *= self.factor;
            *g = self.rot * (*g * self.inv_scale) * self.factor;
        }
    }
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
        with_vec3(points.len(), |local| {
            for (l, &p) in local.iter_mut().zip(points) {
                *l = self.to_local(p);
            }
            self.child.gradients(local, out);
        });
        for g in out.iter_mut() {
            *g = self.rot * (*g * self.inv_scale) * self.factor;
        }
    }
}
