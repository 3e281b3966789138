//! Metaball groups: Blinn's blobby model, Wyvill's soft objects, the Osaka (Nishimura)
//! metaballs, an inverse-square field and Blender's field, over five element types.
//!
//! Every element contributes `s * k(u)` where `u = |d|^2 / radius^2`, `d` is the element's
//! distance vector (below), `s` its signed strength and `k` the kernel's profile, which falls
//! to zero at `u = support^2`. The group's field is `threshold - sum(contributions)`.
//!
//! Distance vector `d` for a point `l` in the element's frame (`l = inverse(rotation) * (p - center)`):
//! - ball: `d = l`;
//! - capsule (tube): `d = (l.x - clamp(l.x, -size.x, size.x), l.y, l.z)`;
//! - plane: x and y clamped to `[-size.x, size.x]`, `[-size.y, size.y]`;
//! - cube: x, y, z clamped to the half-extents `size`;
//! - ellipsoid: `d = l / size`.
//!
//! This is Blender's definition of its meta elements: with [`Kernel::Blender`] (`k = (1-u)^3`,
//! `s = min(stiffness, 10)`, negated for a negative element) a scene made in Blender gives the
//! same surface. An isolated ball's surface is at `radius * sqrt(1 - (threshold/s)^(1/3))`.

use super::{Aabb, Field, Interval, Lattice, Ray, RayField};
use glam::{Mat3, Quat, Vec3};
use std::cell::RefCell;

/// The radial profile of a metaball element, as a function of `u = r^2 / radius^2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kernel {
    /// Blender: `k = (1 - u)^3` for `u < 1`.
    Blender,
    /// Blinn's Gaussian blobby model `exp(-B u)`, shifted and rescaled so that it is 1 at the
    /// centre and 0 at `u = 1` (the cut-off radius is `radius`): `(e^{-Bu} - e^{-B}) / (1 - e^{-B})`.
    Blinn {
        /// Blinn's blobbiness `B > 0`: larger is tighter.
        blobbiness: f32,
    },
    /// Wyvill's soft objects: `1 - 4/9 t^6 + 17/9 t^4 - 22/9 t^2`, `t^2 = u < 1`.
    Wyvill,
    /// Nishimura's (Osaka) piecewise quadratic metaballs: `1 - 3 t^2` for `t <= 1/3`,
    /// `3/2 (1 - t)^2` for `1/3 <= t <= 1`.
    Osaka,
    /// The inverse-square field `radius^2 / r^2`, minus its value at the cut-off `cutoff * radius`
    /// so that it reaches zero there; `u` is clamped to at least `1e-6` at the centre.
    InverseSquare {
        /// Cut-off distance in units of `radius` (> 1).
        cutoff: f32,
    },
}

impl Kernel {
    /// Support radius in units of the element's radius.
    pub fn support(&self) -> f32 {
        match *self {
            Kernel::InverseSquare { cutoff } => cutoff,
            _ => 1.0,
        }
    }

    /// The profile `k(u)` and its derivative `dk/du`; zero beyond the support.
    #[inline]
    pub fn eval(&self, u: f32) -> (f32, f32) {
        match *self {
            Kernel::Blender => {
                if u >= 1.0 {
                    return (0.0, 0.0);
                }
                let q = 1.0 - u;
                (q * q * q, -3.0 * q * q)
            }
            Kernel::Wyvill => {
                if u >= 1.0 {
                    return (0.0, 0.0);
                }
                let u2 = u * u;
                (
                    1.0 - 4.0 / 9.0 * u2 * u + 17.0 / 9.0 * u2 - 22.0 / 9.0 * u,
                    -4.0 / 3.0 * u2 + 34.0 / 9.0 * u - 22.0 / 9.0,
                )
            }
            Kernel::Blinn { blobbiness: b } => {
                if u >= 1.0 {
                    return (0.0, 0.0);
                }
                // (e^{-bu} - e^{-b}) / (1 - e^{-b}) = e^{-b} expm1(b (1 - u)) / -expm1(-b),
                // accurate for small b too.
                let norm = -1.0 / (-b).exp_m1();
                let e = (-b * u).exp();
                ((-b).exp() * (b * (1.0 - u)).exp_m1() * norm, -b * e * norm)
            }
            Kernel::Osaka => {
                if u >= 1.0 {
                    return (0.0, 0.0);
                }
                if u <= 1.0 / 9.0 {
                    (1.0 - 3.0 * u, -3.0)
                } else {
                    let t = u.sqrt();
                    (1.5 * (1.0 - t) * (1.0 - t), -1.5 * (1.0 - t) / t)
                }
            }
            Kernel::InverseSquare { cutoff } => {
                let c2 = cutoff * cutoff;
                if u >= c2 {
                    return (0.0, 0.0);
                }
                let uc = u.max(1e-6);
                let d = if u < 1e-6 { 0.0 } else { -1.0 / (uc * uc) };
                (1.0 / uc - 1.0 / c2, d)
            }
        }
    }
}

/// The five meta element types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetaKind {
    /// A point.
    Ball,
    /// A segment along local x, half-length `size.x` (Blender's capsule/tube).
    Capsule,
    /// A rectangle in local xy, half-extents `size.x` by `size.y`.
    Plane,
    /// An ellipsoid with semi-axis factors `size`.
    Ellipsoid,
    /// A box with half-extents `size`.
    Cube,
}

/// One metaball element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetaElement {
    /// Type.
    pub kind: MetaKind,
    /// Centre in world units.
    pub center: Vec3,
    /// Orientation of the element's frame.
    pub rotation: Quat,
    /// Radius of influence (world units).
    pub radius: f32,
    /// Strength; Blender caps it at 10.
    pub stiffness: f32,
    /// Type-specific sizes (see the module docs).
    pub size: Vec3,
    /// A negative element subtracts its contribution.
    pub negative: bool,
}

impl MetaElement {
    /// Blender's defaults for an element of `kind` at `center`: radius 2, stiffness 2, sizes 1
    /// (ellipsoid 1.2, 0.8, 1.0).
    pub fn new(kind: MetaKind, center: Vec3) -> Self {
        let size = if kind == MetaKind::Ellipsoid {
            Vec3::new(1.2, 0.8, 1.0)
        } else {
            Vec3::ONE
        };
        Self {
            kind,
            center,
            rotation: Quat::IDENTITY,
            radius: 2.0,
            stiffness: 2.0,
            size,
            negative: false,
        }
    }

    /// A ball with Blender's default stiffness.
    pub fn ball(center: Vec3, radius: f32) -> Self {
        Self {
            radius,
            ..Self::new(MetaKind::Ball, center)
        }
    }

    /// Signed strength `s`.
    pub fn strength(&self) -> f32 {
        let s = self.stiffness.min(10.0);
        if self.negative { -s } else { s }
    }

    /// Half-extents, in the element's frame, of its core (the set at `d = 0`).
    fn core_half(&self) -> Vec3 {
        match self.kind {
            MetaKind::Ball | MetaKind::Ellipsoid => Vec3::ZERO,
            MetaKind::Capsule => Vec3::new(self.size.x, 0.0, 0.0),
            MetaKind::Plane => Vec3::new(self.size.x, self.size.y, 0.0),
            MetaKind::Cube => self.size,
        }
    }

    /// World box of the element's support for `kernel`.
    pub fn support_box(&self, kernel: &Kernel) -> Aabb {
        let r = self.radius * kernel.support();
        let half = match self.kind {
            MetaKind::Ellipsoid => self.size * r,
            _ => self.core_half() + Vec3::splat(r),
        };
        // A little slack so that rounding at the rim never puts a contributing point outside.
        let half = half * (1.0 + 1e-4) + Vec3::splat(1e-6 * r);
        Aabb::centered(Vec3::ZERO, half)
            .transformed(Mat3::from_quat(self.rotation.normalize()), self.center)
    }
}

/// Precomputed per-element data for evaluation.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    kind: MetaKind,
    center: Vec3,
    inv_rot: Mat3,
    rot: Mat3,
    inv_r2: f32,
    s: f32,
    size: Vec3,
    inv_size: Vec3,
    support: Aabb,
    core: Aabb,
    /// Distance scale in `d` units per world unit: (smallest, largest).
    dscale: (f32, f32),
}

impl Prepared {
    #[inline]
    fn local_d(&self, p: Vec3) -> Vec3 {
        let l = self.inv_rot * (p - self.center);
        match self.kind {
            MetaKind::Ball => l,
            MetaKind::Capsule => Vec3::new(l.x - l.x.clamp(-self.size.x, self.size.x), l.y, l.z),
            MetaKind::Plane => Vec3::new(
                l.x - l.x.clamp(-self.size.x, self.size.x),
                l.y - l.y.clamp(-self.size.y, self.size.y),
                l.z,
            ),
            MetaKind::Cube => l - l.clamp(-self.size, self.size),
            MetaKind::Ellipsoid => l * self.inv_size,
        }
    }

    #[inline]
    fn contribution(&self, kernel: &Kernel, p: Vec3) -> f32 {
        let d = self.local_d(p);
        self.s * kernel.eval(d.length_squared() * self.inv_r2).0
    }

    #[inline]
    fn contribution_gradient(&self, kernel: &Kernel, p: Vec3) -> Vec3 {
        let d = self.local_d(p);
        let (_, dk) = kernel.eval(d.length_squared() * self.inv_r2);
        let mut du = d * (2.0 * self.inv_r2);
        if self.kind == MetaKind::Ellipsoid {
            du *= self.inv_size;
        }
        self.rot * (du * (self.s * dk))
    }

    fn contribution_range(&self, kernel: &Kernel, b: &Aabb) -> Interval {
        if !b.overlaps(&self.support) {
            return Interval::point(0.0);
        }
        let dmin = b.min_distance(&self.core) * self.dscale.0;
        let dmax = b.max_distance(&self.core) * self.dscale.1;
        let kmax = kernel.eval(dmin * dmin * self.inv_r2).0;
        let kmin = kernel.eval(dmax * dmax * self.inv_r2).0;
        if self.s >= 0.0 {
            Interval::new(self.s * kmin, self.s * kmax)
        } else {
            Interval::new(self.s * kmax, self.s * kmin)
        }
    }
}

/// A group of metaball elements sharing a kernel and a threshold. Call [`MetaGroup::build`]
/// to get the evaluable [`MetaGroupField`].
#[derive(Clone, Debug, PartialEq)]
pub struct MetaGroup {
    /// Kernel of every element.
    pub kernel: Kernel,
    /// The iso level of the summed contributions (> 0).
    pub threshold: f32,
    /// The elements.
    pub elements: Vec<MetaElement>,
}

impl MetaGroup {
    /// An empty group.
    pub fn new(kernel: Kernel, threshold: f32) -> Self {
        Self {
            kernel,
            threshold,
            elements: Vec::new(),
        }
    }
    /// Adds an element.
    pub fn push(&mut self, e: MetaElement) -> &mut Self {
        self.elements.push(e);
        self
    }
    /// Precomputes element data and the culling grid.
    pub fn build(&self) -> MetaGroupField {
        MetaGroupField::new(self)
    }
}

/// Uniform grid over element support boxes (CSR layout).
#[derive(Clone, Debug)]
struct CullGrid {
    origin: Vec3,
    inv_cell: f32,
    dims: [usize; 3],
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl CullGrid {
    fn build(prep: &[Prepared]) -> Option<CullGrid> {
        if prep.len() < 16 {
            return None;
        }
        let bounds = prep.iter().fold(Aabb::EMPTY, |a, p| a.union(&p.support));
        if !bounds.is_finite() {
            return None;
        }
        let mean_extent = prep
            .iter()
            .map(|p| p.support.size().max_element())
            .sum::<f32>()
            / prep.len() as f32;
        let size = bounds.size();
        // About one cell per element support, capped so that the grid stays small.
        let max_cells = (prep.len() * 8).clamp(64, 1 << 21) as f32;
        let mut cell = mean_extent.max(1e-6);
        let cells = |c: f32| (size / c).ceil().max(Vec3::ONE);
        while cells(cell).element_product() > max_cells {
            cell *= 1.25;
        }
        let n = cells(cell);
        let dims = [n.x as usize, n.y as usize, n.z as usize];
        let inv_cell = 1.0 / cell;
        let range_of = |b: &Aabb| -> [[usize; 2]; 3] {
            let lo = ((b.min - bounds.min) * inv_cell).floor();
            let hi = ((b.max - bounds.min) * inv_cell).floor();
            let mut r = [[0; 2]; 3];
            for a in 0..3 {
                let m = dims[a] as f32 - 1.0;
                r[a] = [lo[a].clamp(0.0, m) as usize, hi[a].clamp(0.0, m) as usize];
            }
            r
        };
        let ncell = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; ncell + 1];
        let each = |f: &mut dyn FnMut(usize, u32)| {
            for (i, p) in prep.iter().enumerate() {
                let r = range_of(&p.support);
                for z in r[2][0]..=r[2][1] {
                    for y in r[1][0]..=r[1][1] {
                        for x in r[0][0]..=r[0][1] {
                            f(x + dims[0] * (y + dims[1] * z), i as u32);
                        }
                    }
                }
            }
        };
        let mut items_total = 0u64;
        each(&mut |c, _| {
            counts[c + 1] += 1;
            items_total += 1;
        });
        // u32 offsets; a grid this redundant would not help anyway.
        if items_total > (1 << 31) {
            return None;
        }
        for i in 0..ncell {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[ncell] as usize];
        each(&mut |c, i| {
            items[fill[c] as usize] = i;
            fill[c] += 1;
        });
        Some(CullGrid {
            origin: bounds.min,
            inv_cell,
            dims,
            starts: counts,
            items,
        })
    }

    fn cell_of(&self, p: Vec3) -> Option<usize> {
        let c = ((p - self.origin) * self.inv_cell).floor();
        let mut idx = [0usize; 3];
        for a in 0..3 {
            if !(c[a] >= 0.0 && c[a] < self.dims[a] as f32) {
                return None;
            }
            idx[a] = c[a] as usize;
        }
        Some(idx[0] + self.dims[0] * (idx[1] + self.dims[1] * idx[2]))
    }

    fn point(&self, p: Vec3) -> &[u32] {
        match self.cell_of(p) {
            Some(c) => self.items_of(c),
            None => &[],
        }
    }

    /// The elements whose support overlaps cell `c`, in ascending order.
    fn items_of(&self, c: usize) -> &[u32] {
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    fn gather(&self, b: &Aabb, prep: &[Prepared], out: &mut Vec<u32>) {
        out.clear();
        let lo = ((b.min - self.origin) * self.inv_cell).floor();
        let hi = ((b.max - self.origin) * self.inv_cell).floor();
        let mut r = [[0usize; 2]; 3];
        for a in 0..3 {
            let m = self.dims[a] as f32 - 1.0;
            if hi[a] < 0.0 || lo[a] > m {
                return;
            }
            r[a] = [lo[a].clamp(0.0, m) as usize, hi[a].clamp(0.0, m) as usize];
        }
        for z in r[2][0]..=r[2][1] {
            for y in r[1][0]..=r[1][1] {
                for x in r[0][0]..=r[0][1] {
                    out.extend_from_slice(self.items_of(x + self.dims[0] * (y + self.dims[1] * z)));
                }
            }
        }
        // One cell's list is sorted and unique already.
        if (0..3).any(|a| r[a][0] != r[a][1]) {
            out.sort_unstable();
            out.dedup();
        }
        out.retain(|&i| prep[i as usize].support.overlaps(b));
    }
}

impl CullGrid {
    /// Calls `f` with the items of every cell the ray's span crosses, front to back (a cell
    /// at a time, by Amanatides and Woo's walk); an item in several cells comes once a cell.
    fn along(&self, ray: &Ray, mut f: impl FnMut(u32)) {
        let cell = 1.0 / self.inv_cell;
        let dims = Vec3::new(
            self.dims[0] as f32,
            self.dims[1] as f32,
            self.dims[2] as f32,
        );
        let bounds = Aabb::new(self.origin, self.origin + dims * cell);
        let Some((t0, t1)) = ray.clip(&bounds) else {
            return;
        };
        let start = ((ray.at(t0) - self.origin) * self.inv_cell).floor();
        let mut idx = [0i64; 3];
        let mut step = [0i64; 3];
        let mut next = [f32::INFINITY; 3];
        let mut delta = [f32::INFINITY; 3];
        for a in 0..3 {
            idx[a] = (start[a].max(0.0) as i64).min(self.dims[a] as i64 - 1);
            let d = ray.dir[a];
            if d > 0.0 {
                step[a] = 1;
                next[a] = (self.origin[a] + (idx[a] + 1) as f32 * cell - ray.origin[a]) / d;
                delta[a] = cell / d;
            } else if d < 0.0 {
                step[a] = -1;
                next[a] = (self.origin[a] + idx[a] as f32 * cell - ray.origin[a]) / d;
                delta[a] = -cell / d;
            }
        }
        // At most every cell of a line across the grid.
        for _ in 0..self.dims.iter().sum::<usize>() + 3 {
            let c =
                idx[0] as usize + self.dims[0] * (idx[1] as usize + self.dims[1] * idx[2] as usize);
            self.items_of(c).iter().for_each(|&i| f(i));
            let a = if next[0] <= next[1] && next[0] <= next[2] {
                0
            } else if next[1] <= next[2] {
                1
            } else {
                2
            };
            if next[a] > t1 {
                return;
            }
            idx[a] += step[a];
            if idx[a] < 0 || idx[a] >= self.dims[a] as i64 {
                return;
            }
            next[a] += delta[a];
        }
    }
}

/// An element met by a ray: the span of the ray inside its support box, and its index.
#[derive(Clone, Copy, Debug)]
struct Active {
    t_in: f32,
    t_out: f32,
    index: u32,
    /// For a ball or an ellipsoid, where the ray passes closest to its centre in the
    /// element's distance frame (an ellipsoid's scaled by its size), the squared distance
    /// there, and the squared length of the ray's direction in that frame: the squared
    /// distance at `t` is `h2 + a2 (t - tc)²`.
    tc: f32,
    h2: f32,
    a2: f32,
}

thread_local! {
    static GATHER: RefCell<Vec<u32>> = const { RefCell::new(Vec::new()) };
    /// Lists of active elements to reuse, one per ray in flight on this thread.
    static ACTIVE: RefCell<Vec<Vec<Active>>> = const { RefCell::new(Vec::new()) };
    /// Per element, the last ray that met it (`.0` counts the rays).
    static MET: RefCell<(u32, Vec<u32>)> = const { RefCell::new((0, Vec::new())) };
}

/// The span of `ray` inside the sphere about `c` of radius `r`, with where the ray passes
/// closest to `c` and the squared distance there.
#[inline]
fn sphere_span(ray: &Ray, c: Vec3, r: f32) -> Option<(f32, f32, f32, f32)> {
    let oc = ray.origin - c;
    let a = ray.dir.length_squared();
    let b = oc.dot(ray.dir);
    let tc = -b / a;
    let h2 = (oc + ray.dir * tc).length_squared();
    let disc = a * (r * r - h2);
    if disc.is_nan() || disc < 0.0 {
        return None;
    }
    let s = disc.sqrt() / a;
    let t_in = (tc - s).max(ray.t0);
    let t_out = (tc + s).min(ray.t1);
    (t_in <= t_out).then_some((t_in, t_out, tc, h2))
}

/// The span of `ray` inside the box `b`, given `inv`, the reciprocal of its direction (a
/// side it runs along counts as crossed).
#[inline]
fn slab_span(ray: &Ray, inv: Vec3, b: &Aabb) -> Option<(f32, f32)> {
    let lo = (b.min - ray.origin) * inv;
    let hi = (b.max - ray.origin) * inv;
    let t_in = lo.min(hi).max_element().max(ray.t0);
    let t_out = lo.max(hi).min_element().min(ray.t1);
    (t_in <= t_out).then_some((t_in, t_out))
}

/// A metaball group along a ray: the elements whose support the ray crosses, by where it
/// enters.
struct MetaAlong<'a> {
    field: &'a MetaGroupField,
    ray: Ray,
    active: Vec<Active>,
    /// The longest span of one element: elements entered more than this before `t` have left.
    widest: f32,
}

impl Drop for MetaAlong<'_> {
    fn drop(&mut self) {
        let list = std::mem::take(&mut self.active);
        ACTIVE.with(|a| a.borrow_mut().push(list));
    }
}

impl MetaAlong<'_> {
    /// The active elements whose span may hold some of `[a, b]`.
    #[inline]
    fn reaching(&self, a: f32, b: f32) -> impl Iterator<Item = (&Active, &Prepared)> {
        let from = self.active.partition_point(|e| e.t_in < a - self.widest);
        self.active[from..]
            .iter()
            .take_while(move |e| e.t_in <= b)
            .filter(move |e| e.t_out >= a)
            .map(|e| (e, &self.field.prep[e.index as usize]))
    }
}

impl RayField for MetaAlong<'_> {
    fn value(&self, t: f32) -> f32 {
        let p = self.ray.at(t);
        let k = &self.field.kernel;
        let sum: f32 = self
            .reaching(t, t)
            .map(|(a, e)| {
                if a.a2 > 0.0 {
                    let d2 = a.h2 + a.a2 * (t - a.tc) * (t - a.tc);
                    e.s * k.eval(d2 * e.inv_r2).0
                } else {
                    e.contribution(k, p)
                }
            })
            .sum();
        self.field.threshold - sum
    }
    fn range(&self, a: f32, b: f32) -> Interval {
        let bx = self.ray.segment_box(a, b);
        let k = &self.field.kernel;
        let (mut lo, mut hi) = (0.0f32, 0.0f32);
        for (act, e) in self.reaching(a, b) {
            let r = if act.a2 > 0.0 {
                // The nearest and farthest points of the segment from the centre (in the
                // element's distance frame).
                let near = act.tc.clamp(a, b) - act.tc;
                let far = if act.tc - a > b - act.tc { a } else { b } - act.tc;
                let kmax = k.eval((act.h2 + act.a2 * near * near) * e.inv_r2).0;
                let kmin = k.eval((act.h2 + act.a2 * far * far) * e.inv_r2).0;
                if e.s >= 0.0 {
                    Interval::new(e.s * kmin, e.s * kmax)
                } else {
                    Interval::new(e.s * kmax, e.s * kmin)
                }
            } else {
                e.contribution_range(k, &bx)
            };
            lo += r.lo;
            hi += r.hi;
        }
        Interval::new(self.field.threshold - hi, self.field.threshold - lo)
    }
}

/// An evaluable metaball group: elements prepared and culled through a uniform grid of their
/// support boxes, so that evaluating a point or a brick visits only the elements that reach it.
#[derive(Clone, Debug)]
pub struct MetaGroupField {
    kernel: Kernel,
    threshold: f32,
    prep: Vec<Prepared>,
    /// Made on first use: a scene's bounds are checked before it is meshed, and need none.
    grid: std::sync::OnceLock<Option<CullGrid>>,
    bounds: Aabb,
}

impl MetaGroupField {
    fn new(g: &MetaGroup) -> Self {
        use rayon::prelude::*;
        let prep: Vec<Prepared> = g
            .elements
            .par_iter()
            .with_min_len(4096)
            .map(|e| {
                let rot = Mat3::from_quat(e.rotation.normalize());
                let core = Aabb::centered(Vec3::ZERO, e.core_half()).transformed(rot, e.center);
                let dscale = if e.kind == MetaKind::Ellipsoid {
                    (1.0 / e.size.max_element(), 1.0 / e.size.min_element())
                } else {
                    (1.0, 1.0)
                };
                Prepared {
                    kind: e.kind,
                    center: e.center,
                    inv_rot: rot.transpose(),
                    rot,
                    inv_r2: 1.0 / (e.radius * e.radius),
                    s: e.strength(),
                    size: e.size,
                    inv_size: Vec3::ONE / e.size,
                    support: e.support_box(&g.kernel),
                    core,
                    dscale,
                }
            })
            .collect();
        let bounds = prep
            .iter()
            .filter(|p| p.s > 0.0)
            .fold(Aabb::EMPTY, |a, p| a.union(&p.support));
        Self {
            kernel: g.kernel,
            threshold: g.threshold,
            prep,
            grid: std::sync::OnceLock::new(),
            bounds,
        }
    }

    /// The culling grid (made on first use).
    fn grid(&self) -> Option<&CullGrid> {
        // Built outside the lock (a rayon worker must never wait in `get_or_init` on work it
        // may be running itself); a second thread may build the same grid, one is kept.
        if let Some(g) = self.grid.get() {
            return g.as_ref();
        }
        let _ = self.grid.set(CullGrid::build(&self.prep));
        self.grid.get().and_then(Option::as_ref)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.prep.len()
    }

    /// True when the group has no element.
    pub fn is_empty(&self) -> bool {
        self.prep.is_empty()
    }

    /// The sum of contributions at `p` (the group's "density"; the field is
    /// `threshold - density`).
    pub fn density(&self, p: Vec3) -> f32 {
        let mut sum = 0.0;
        match self.grid() {
            Some(g) => {
                for &i in g.point(p) {
                    sum += self.prep[i as usize].contribution(&self.kernel, p);
                }
            }
            None => {
                for e in &self.prep {
                    sum += e.contribution(&self.kernel, p);
                }
            }
        }
        sum
    }

    /// [`MetaGroupField::eval_list`] at the nodes of a lattice (see
    /// [`Field::values_on_lattice`]): for balls, each row takes its distance along y and z
    /// once, in the same arithmetic as at single points.
    fn eval_list_lattice(
        &self,
        list: impl Iterator<Item = usize> + Clone,
        lattice: &Lattice<'_>,
        out: &mut [f32],
    ) {
        #[inline(always)]
        fn ball<K: Fn(f32) -> f32>(e: &Prepared, k: K, lattice: &Lattice<'_>, out: &mut [f32]) {
            let c = e.center;
            let xs = lattice.xs;
            for (row, (y, z)) in out.chunks_exact_mut(xs.len()).zip(lattice.rows()) {
                let (dy, dz) = (y - c.y, z - c.z);
                let (dy2, dz2) = (dy * dy, dz * dz);
                for (o, &x) in row.iter_mut().zip(xs) {
                    let dx = x - c.x;
                    // As `(p - c).length_squared()`: (dx² + dy²) + dz².
                    *o -= e.s * k((dx * dx + dy2 + dz2) * e.inv_r2);
                }
            }
        }
        debug_assert_eq!(out.len(), lattice.len());
        out.fill(self.threshold);
        if out.is_empty() {
            return;
        }
        if !list.clone().all(|i| self.prep[i].kind == MetaKind::Ball) {
            // Other elements are evaluated at the points.
            lattice.with_points(|points| {
                for i in list {
                    self.accumulate(&self.prep[i], points, out);
                }
            });
            return;
        }
        for i in list {
            let e = &self.prep[i];
            match self.kernel {
                Kernel::Blender => ball(e, blender_kernel, lattice, out),
                Kernel::Wyvill => ball(e, wyvill_kernel, lattice, out),
                k => ball(e, |u| k.eval(u).0, lattice, out),
            }
        }
    }

    fn eval_list(&self, list: &[u32], points: &[Vec3], out: &mut [f32]) {
        out.fill(self.threshold);
        for &i in list {
            self.accumulate(&self.prep[i as usize], points, out);
        }
    }

    /// Subtracts one element's gradient at every point, in the arithmetic of
    /// [`Prepared::contribution_gradient`] with the kernel matched once. A point past the
    /// element's support is skipped: there the gradient is a zero vector, and subtracting it
    /// leaves a sum that starts at +0 unchanged, so the numbers are those of one point at a
    /// time.
    fn subtract_gradients(&self, e: &Prepared, points: &[Vec3], gradients: &mut [Vec3]) {
        #[inline(always)]
        fn run<K: Fn(f32) -> (f32, f32)>(
            e: &Prepared,
            support2: f32,
            k: K,
            points: &[Vec3],
            gradients: &mut [Vec3],
        ) {
            for (g, &p) in gradients.iter_mut().zip(points) {
                let d = e.local_d(p);
                let u = d.length_squared() * e.inv_r2;
                if u >= support2 {
                    continue;
                }
                let (_, dk) = k(u);
                let mut du = d * (2.0 * e.inv_r2);
                if e.kind == MetaKind::Ellipsoid {
                    du *= e.inv_size;
                }
                *g -= e.rot * (du * (e.s * dk));
            }
        }
        let support = self.kernel.support();
        let support2 = support * support;
        match self.kernel {
            Kernel::Blender => run(e, support2, |u| Kernel::Blender.eval(u), points, gradients),
            Kernel::Wyvill => run(e, support2, |u| Kernel::Wyvill.eval(u), points, gradients),
            Kernel::Osaka => run(e, support2, |u| Kernel::Osaka.eval(u), points, gradients),
            k => run(e, support2, |u| k.eval(u), points, gradients),
        }
    }

    /// Subtracts one element's contribution and its gradient at every point, from one
    /// distance each (the arithmetic of [`Prepared::contribution_gradient`]).
    fn accumulate_gradient(
        &self,
        e: &Prepared,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        for ((v, g), &p) in values.iter_mut().zip(gradients.iter_mut()).zip(points) {
            let d = e.local_d(p);
            let (k, dk) = self.kernel.eval(d.length_squared() * e.inv_r2);
            let mut du = d * (2.0 * e.inv_r2);
            if e.kind == MetaKind::Ellipsoid {
                du *= e.inv_size;
            }
            *v -= e.s * k;
            *g -= e.rot * (du * (e.s * dk));
        }
    }

    /// Subtracts one element's contribution at every point. The kernel and element type are
    /// matched once per element, so the inner loops are monomorphic.
    fn accumulate(&self, e: &Prepared, points: &[Vec3], out: &mut [f32]) {
        #[inline(always)]
        fn ball<K: Fn(f32) -> f32>(e: &Prepared, k: K, points: &[Vec3], out: &mut [f32]) {
            for (o, &p) in out.iter_mut().zip(points) {
                *o -= e.s * k((p - e.center).length_squared() * e.inv_r2);
            }
        }
        match (e.kind, self.kernel) {
            // A ball's distance does not depend on its rotation.
            (MetaKind::Ball, Kernel::Blender) => ball(e, blender_kernel, points, out),
            (MetaKind::Ball, Kernel::Wyvill) => ball(e, wyvill_kernel, points, out),
            (MetaKind::Ball, k) => ball(e, |u| k.eval(u).0, points, out),
            (_, k) => {
                for (o, &p) in out.iter_mut().zip(points) {
                    *o -= e.contribution(&k, p);
                }
            }
        }
    }
}

/// Blender's kernel of a ball at `u` (squared distance over squared radius).
#[inline(always)]
fn blender_kernel(u: f32) -> f32 {
    let q = (1.0 - u).max(0.0);
    q * q * q
}

/// Wyvill's soft-object kernel of a ball at `u`.
#[inline(always)]
fn wyvill_kernel(u: f32) -> f32 {
    let u = u.min(1.0);
    let u2 = u * u;
    1.0 - 4.0 / 9.0 * u2 * u + 17.0 / 9.0 * u2 - 22.0 / 9.0 * u
}

impl Field for MetaGroupField {
    fn value(&self, p: Vec3) -> f32 {
        self.threshold - self.density(p)
    }

    /// The elements whose support box the ray's span crosses, found by walking the culling
    /// grid's cells along the ray.
    fn along(&self, ray: &Ray) -> Box<dyn RayField + '_> {
        let mut active = ACTIVE.with(|a| a.borrow_mut().pop()).unwrap_or_default();
        active.clear();
        let inv = ray.dir.recip();
        let support = self.kernel.support();
        let meet = |i: u32, active: &mut Vec<Active>| {
            let e = &self.prep[i as usize];
            let (span, a2) = match e.kind {
                MetaKind::Ball => (
                    sphere_span(ray, e.center, 0.5 * e.support.size().x),
                    ray.dir.length_squared(),
                ),
                MetaKind::Ellipsoid => {
                    // The ray in the ellipsoid's distance frame, where it is a ball.
                    let local = Ray {
                        origin: (e.inv_rot * (ray.origin - e.center)) * e.inv_size,
                        dir: (e.inv_rot * ray.dir) * e.inv_size,
                        ..*ray
                    };
                    let reach = support / e.inv_r2.sqrt() * (1.0 + 1e-4);
                    (
                        sphere_span(&local, Vec3::ZERO, reach),
                        local.dir.length_squared(),
                    )
                }
                _ => (
                    slab_span(ray, inv, &e.support).map(|(t_in, t_out)| (t_in, t_out, 0.0, 0.0)),
                    0.0,
                ),
            };
            if let Some((t_in, t_out, tc, h2)) = span {
                active.push(Active {
                    t_in,
                    t_out,
                    index: i,
                    tc,
                    h2,
                    a2,
                });
            }
        };
        match self.grid() {
            Some(grid) => MET.with(|m| {
                let mut m = m.borrow_mut();
                let (count, met) = &mut *m;
                if met.len() < self.prep.len() {
                    met.resize(self.prep.len(), 0);
                }
                *count = count.wrapping_add(1);
                if *count == 0 {
                    met.fill(0);
                    *count = 1;
                }
                let stamp = *count;
                grid.along(ray, |i| {
                    if met[i as usize] != stamp {
                        met[i as usize] = stamp;
                        meet(i, &mut active);
                    }
                });
            }),
            None => (0..self.prep.len() as u32).for_each(|i| meet(i, &mut active)),
        }
        active.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in).then(a.index.cmp(&b.index)));
        let widest = active
            .iter()
            .map(|e| e.t_out - e.t_in)
            .fold(0.0f32, f32::max);
        Box::new(MetaAlong {
            field: self,
            ray: *ray,
            active,
            widest,
        })
    }

    fn gradient(&self, p: Vec3) -> Vec3 {
        let mut g = Vec3::ZERO;
        let mut add = |e: &Prepared| g -= e.contribution_gradient(&self.kernel, p);
        match self.grid() {
            Some(grid) => grid
                .point(p)
                .iter()
                .for_each(|&i| add(&self.prep[i as usize])),
            None => self.prep.iter().for_each(add),
        }
        g
    }

    fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// Outside every element's support the density is 0: the value is the threshold.
    fn outside_lower_bound(&self, _: f32) -> f32 {
        self.threshold
    }

    fn range(&self, b: &Aabb) -> Interval {
        let mut lo = 0.0f32;
        let mut hi = 0.0f32;
        let mut add = |e: &Prepared| {
            let r = e.contribution_range(&self.kernel, b);
            lo += r.lo;
            hi += r.hi;
        };
        match self.grid() {
            Some(grid) => GATHER.with(|s| {
                let mut s = s.borrow_mut();
                grid.gather(b, &self.prep, &mut s);
                s.iter().for_each(|&i| add(&self.prep[i as usize]));
            }),
            None => self.prep.iter().for_each(add),
        }
        Interval::new(self.threshold - hi, self.threshold - lo)
    }

    fn values(&self, points: &[Vec3], out: &mut [f32]) {
        for (o, &p) in out.iter_mut().zip(points) {
            *o = self.value(p);
        }
    }

    fn values_on_lattice(&self, region: &Aabb, lattice: &Lattice<'_>, out: &mut [f32]) {
        match self.grid() {
            Some(grid) => GATHER.with(|s| {
                let mut s = s.borrow_mut();
                grid.gather(region, &self.prep, &mut s);
                self.eval_list_lattice(s.iter().map(|&i| i as usize), lattice, out);
            }),
            None => {
                let list = (0..self.prep.len()).filter(|&i| self.prep[i].support.overlaps(region));
                self.eval_list_lattice(list, lattice, out);
            }
        }
    }

    /// The points sorted by the cell of the culling grid; each cell's elements, in the order
    /// [`Field::gradient`] takes them, once for all of the cell's points.
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
        let Some(grid) = self.grid().filter(|_| points.len() < u32::MAX as usize) else {
            // Every element at every point, in order.
            out.fill(Vec3::ZERO);
            for e in &self.prep {
                self.subtract_gradients(e, points, out);
            }
            return;
        };
        const NO_CELL: u64 = u32::MAX as u64;
        let mut order: Vec<u64> = points
            .iter()
            .enumerate()
            .map(|(i, &p)| (grid.cell_of(p).map_or(NO_CELL, |c| c as u64) << 32) | i as u64)
            .collect();
        order.sort_unstable();
        let index = |k: u64| (k & 0xffff_ffff) as usize;
        let mut run_points = Vec::new();
        let mut run_gradients = Vec::new();
        for run in order.chunk_by(|a, b| a >> 32 == b >> 32) {
            let cell = run[0] >> 32;
            run_points.clear();
            run_points.extend(run.iter().map(|&k| points[index(k)]));
            run_gradients.clear();
            run_gradients.resize(run.len(), Vec3::ZERO);
            if cell != NO_CELL {
                for &i in grid.items_of(cell as usize) {
                    self.subtract_gradients(
                        &self.prep[i as usize],
                        &run_points,
                        &mut run_gradients,
                    );
                }
            }
            for (&k, &g) in run.iter().zip(&run_gradients) {
                out[index(k)] = g;
            }
        }
    }

    fn values_gradients_in(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        let mut run = |list: &mut dyn Iterator<Item = &Prepared>| {
            values.fill(self.threshold);
            gradients.fill(Vec3::ZERO);
            for e in list {
                self.accumulate_gradient(e, points, values, gradients);
            }
        };
        match self.grid() {
            Some(grid) => GATHER.with(|s| {
                let mut s = s.borrow_mut();
                grid.gather(region, &self.prep, &mut s);
                run(&mut s.iter().map(|&i| &self.prep[i as usize]));
            }),
            None => run(&mut self.prep.iter().filter(|e| e.support.overlaps(region))),
        }
    }

    /// The positive elements' centres; and for each two positive elements that reach each
    /// other with neither centre inside, the point of the segment between the centres where
    /// the field is lowest (golden-section search), when it is inside: the blob that two weak
    /// balls make between them has no element centre in it.
    fn seeds(&self, out: &mut Vec<Vec3>) {
        let positive: Vec<u32> = (0..self.prep.len() as u32)
            .filter(|&i| self.prep[i as usize].s > 0.0)
            .collect();
        out.extend(positive.iter().map(|&i| self.prep[i as usize].center));
        // Without negative elements, one whose own contribution at its centre passes the
        // threshold has its centre inside: only the weaker ones are evaluated.
        let any_negative = self.prep.iter().any(|e| e.s < 0.0);
        let peak = self.kernel.eval(0.0).0;
        let outside: Vec<bool> = (0..self.prep.len())
            .map(|i| {
                let e = &self.prep[i];
                e.s > 0.0
                    && (any_negative || e.s * peak <= self.threshold || e.s.is_nan())
                    && self.value(e.center) >= 0.0
            })
            .collect();
        let mut near = Vec::new();
        let mut searched = 0usize;
        for &i in &positive {
            let a = &self.prep[i as usize];
            if !outside[i as usize] {
                continue;
            }
            near.clear();
            match self.grid() {
                Some(g) => g.gather(&a.support, &self.prep, &mut near),
                None => near.extend(
                    (0..self.prep.len() as u32)
                        .filter(|&j| self.prep[j as usize].support.overlaps(&a.support)),
                ),
            }
            // At most a few hundred thousand searches in all, a few dozen per element: each
            // costs some 26 evaluations, and weak elements piled on one spot must not make
            // the count quadratic.
            for &j in near
                .iter()
                .filter(|&&j| j > i && outside[j as usize])
                .take(MAX_PAIRS_PER_ELEMENT)
            {
                if searched >= MAX_PAIR_SEARCHES {
                    return;
                }
                searched += 1;
                let (p, v) = lowest_between(self, a.center, self.prep[j as usize].center);
                if v < 0.0 {
                    out.push(p);
                }
            }
        }
    }

    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
        match self.grid() {
            Some(grid) => GATHER.with(|s| {
                let mut s = s.borrow_mut();
                grid.gather(region, &self.prep, &mut s);
                self.eval_list(&s, points, out);
            }),
            None => {
                out.fill(self.threshold);
                for e in self.prep.iter().filter(|e| e.support.overlaps(region)) {
                    self.accumulate(e, points, out);
                }
            }
        }
    }
}

/// The most neighbours of one element searched for a blob between them ([`Field::seeds`]).
const MAX_PAIRS_PER_ELEMENT: usize = 32;
/// The most such searches in one group.
const MAX_PAIR_SEARCHES: usize = 1 << 18;

/// The point of the segment `a`-`b` where `f` is lowest (golden-section search, 24 steps:
/// the segment shrunk to about 1e-5 of its length) and the value there.
fn lowest_between(f: &MetaGroupField, a: Vec3, b: Vec3) -> (Vec3, f32) {
    const G: f32 = 0.618_034;
    let at = |t: f32| f.value(a.lerp(b, t));
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    let (mut x1, mut x2) = (hi - G * (hi - lo), lo + G * (hi - lo));
    let (mut f1, mut f2) = (at(x1), at(x2));
    for _ in 0..24 {
        if f1 < f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - G * (hi - lo);
            f1 = at(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + G * (hi - lo);
            f2 = at(x2);
        }
    }
    let t = 0.5 * (lo + hi);
    (a.lerp(b, t), at(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    const KERNELS: [Kernel; 5] = [
        Kernel::Blender,
        Kernel::Wyvill,
        Kernel::Blinn { blobbiness: 3.0 },
        Kernel::Osaka,
        Kernel::InverseSquare { cutoff: 2.0 },
    ];
    const KINDS: [MetaKind; 5] = [
        MetaKind::Ball,
        MetaKind::Capsule,
        MetaKind::Plane,
        MetaKind::Ellipsoid,
        MetaKind::Cube,
    ];

    /// Gradients in bulk are those at single points exactly; values and gradients together in
    /// bulk, up to the order of the sums: every kernel and element type, with the culling grid
    /// and without.
    #[test]
    fn bulk_values_and_gradients_equal_point_ones() {
        let (kernels, kinds) = (KERNELS, KINDS);
        let points: Vec<Vec3> = (0..300)
            .map(|i| {
                let f = i as f32;
                Vec3::new((f * 0.37).sin(), (f * 0.71).cos(), (f * 1.13).sin()) * 1.2
            })
            .collect();
        let region = Aabb::new(Vec3::splat(-1.2), Vec3::splat(1.2));
        for kernel in kernels {
            for count in [6usize, 40] {
                let mut g = MetaGroup::new(kernel, 0.5);
                for n in 0..count {
                    let f = n as f32;
                    let mut e = MetaElement::new(
                        kinds[n % kinds.len()],
                        Vec3::new((f * 0.7).sin(), (f * 1.3).cos(), (f * 0.4).sin()) * 0.8,
                    );
                    e.radius = 0.5 + 0.1 * (n % 4) as f32;
                    e.rotation = Quat::from_rotation_z(0.3 * f);
                    e.negative = n % 5 == 4;
                    g.push(e);
                }
                let field = g.build();
                let mut exact = vec![Vec3::ZERO; points.len()];
                field.gradients(&points, &mut exact);
                for (g, &p) in exact.iter().zip(&points) {
                    let bits = |v: Vec3| v.to_array().map(f32::to_bits);
                    assert_eq!(
                        bits(*g),
                        bits(field.gradient(p)),
                        "{kernel:?} {count} at {p}"
                    );
                }
                let mut values = vec![0.0; points.len()];
                let mut gradients = vec![Vec3::ZERO; points.len()];
                field.values_gradients_in(&region, &points, &mut values, &mut gradients);
                let mut moving = 0;
                for (k, &p) in points.iter().enumerate() {
                    let what = format!("{kernel:?}, {count} elements, at {p}");
                    let (v, g) = (field.value(p), field.gradient(p));
                    assert!((values[k] - v).abs() <= 1e-5 * (1.0 + v.abs()), "{what}");
                    let tol = 1e-4 * (1.0 + g.length());
                    assert!(
                        (gradients[k] - g).length() <= tol,
                        "{what}: {} vs {g}",
                        gradients[k]
                    );
                    moving += (g.length() > 1e-3) as usize;
                }
                assert!(moving > 100, "{kernel:?}: the gradient is mostly zero");
            }
        }
    }

    /// Values on a lattice are the values at its points, exactly: for every kernel, balls
    /// alone (evaluated row by row) and mixed with every other kind of element, positive and
    /// negative, with the culling grid (16 elements or more) and without.
    #[test]
    fn lattice_values_equal_point_values() {
        let (kernels, kinds) = (KERNELS, KINDS);
        let xs: Vec<f32> = (0..9).map(|i| -1.3 + 0.31 * i as f32).collect();
        let ys: Vec<f32> = (0..7).map(|i| -0.9 + 0.27 * i as f32).collect();
        let zs: Vec<f32> = (0..5).map(|i| -0.7 + 0.33 * i as f32).collect();
        let region = Aabb::new(Vec3::new(-1.3, -0.9, -0.7), Vec3::new(1.2, 0.8, 0.7));
        for kernel in kernels {
            for (count, mixed) in [(6usize, false), (40, false), (6, true), (40, true)] {
                let mut g = MetaGroup::new(kernel, 0.5);
                for n in 0..count {
                    let f = n as f32;
                    let kind = if mixed {
                        kinds[n % kinds.len()]
                    } else {
                        MetaKind::Ball
                    };
                    let mut e = MetaElement::new(
                        kind,
                        Vec3::new((f * 0.7).sin(), (f * 1.3).cos(), (f * 0.4).sin()) * 0.8,
                    );
                    e.radius = 0.5 + 0.1 * (n % 4) as f32;
                    e.negative = n % 5 == 4;
                    g.push(e);
                }
                let field = g.build();
                let mut at_points = vec![0.0; xs.len() * ys.len() * zs.len()];
                let mut on_lattice = vec![0.0; at_points.len()];
                let lattice = Lattice {
                    xs: &xs,
                    ys: &ys,
                    zs: &zs,
                };
                lattice.with_points(|points| field.values_in(&region, points, &mut at_points));
                field.values_on_lattice(&region, &lattice, &mut on_lattice);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let what = format!("{kernel:?}, {count} elements, mixed {mixed}");
                assert_eq!(bits(&at_points), bits(&on_lattice), "{what}");
                assert!(at_points.iter().any(|&v| v < 0.0), "{what}: no inside");
            }
        }
    }
}
