//! Rays against a field: interval-pruned subdivision front to back, then a bracketed root.

use super::{Camera, RenderError};
use crate::field::{Aabb, Field, Ray, RayField};
use glam::Vec3;

/// Where a ray meets the surface.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// The distance along the (unit) ray.
    pub t: f32,
    /// The point.
    pub p: Vec3,
    /// The unit outward normal (the field's gradient, or against the ray where it vanishes).
    pub normal: Vec3,
}

/// Casts rays against one field.
pub struct Tracer<'a> {
    field: &'a dyn Field,
    /// Where rays look for the surface: the field's bounds, cut to a large box about the
    /// camera's target where they are infinite.
    clip: Aabb,
    /// The footprint of a pixel per unit of distance.
    pixel: f32,
    /// The smallest segment length anywhere.
    floor: f32,
    /// Segments longer than this are halved without asking for their range: over a box of
    /// much of the scene the range says nothing, and costs the most (a metaball group
    /// gathers every element).
    coarse: f32,
    /// The field's Lipschitz constant, where it is a distance bound: rays sphere-trace.
    lipschitz: Option<f32>,
}

/// Segments across the clip box's diagonal below which ranges are taken.
const COARSE_SEGMENTS: f32 = 32.0;

/// The precision of shadow rays, in footprints of the pixel that saw the point they leave.
const SHADOW_FOOTPRINTS: f32 = 4.0;
/// The most segments one shadow ray visits.
const MAX_SHADOW_SEGMENTS: usize = 2048;

/// The most segments one ray visits (a ray through a field whose range is loose everywhere
/// stops there, as a miss).
const MAX_SEGMENTS: usize = 1 << 14;

impl<'a> Tracer<'a> {
    /// A tracer for images of `side` pixels along their longer side seen by `camera`, that
    /// sphere-traces distance bounds when `sphere_tracing` says so. Fails when the camera is
    /// inside the surface.
    pub fn new(
        field: &'a dyn Field,
        camera: &Camera,
        side: u32,
        sphere_tracing: bool,
    ) -> Result<Self, RenderError> {
        let bounds = field.bounds();
        let clip = if bounds.is_finite() {
            bounds
        } else {
            let reach = 50.0 * (camera.target - camera.eye).length();
            let around = Aabb::new(
                camera.target - Vec3::splat(reach),
                camera.target + Vec3::splat(reach),
            );
            bounds.intersection(&around)
        };
        let v = field.value(camera.eye);
        if v < 0.0 || v.is_nan() {
            let e = camera.eye;
            return Err(RenderError::Input(format!(
                "the camera at ({}, {}, {}) is inside the surface (the field is {v} there): \
                 move the eye out",
                e.x, e.y, e.z
            )));
        }
        let pixel = 2.0 * (camera.fov_y.to_radians() * 0.5).tan() / side.max(1) as f32;
        let floor = if clip.is_empty() {
            1e-6
        } else {
            (clip.size().length() * 1e-6).max(1e-12)
        };
        let coarse = if clip.is_empty() {
            f32::INFINITY
        } else {
            clip.size().length() / COARSE_SEGMENTS
        };
        Ok(Self {
            field,
            clip,
            pixel,
            floor,
            coarse,
            lipschitz: field
                .lipschitz()
                .filter(|l| sphere_tracing && l.is_finite() && *l > 0.0),
        })
    }

    /// The field.
    pub fn field(&self) -> &dyn Field {
        self.field
    }

    /// The parameters where the ray `o + t d` is inside the clip box (`t >= 0`).
    fn span(&self, o: Vec3, d: Vec3) -> Option<(f32, f32)> {
        if self.clip.is_empty() {
            return None;
        }
        let ray = Ray {
            origin: o,
            dir: d,
            t0: 0.0,
            t1: f32::INFINITY,
        };
        ray.clip(&self.clip).filter(|(_, t1)| t1.is_finite())
    }

    /// The first crossing of the ray from the eye `o` along the unit direction `d`, to the
    /// precision of a pixel's footprint there.
    pub fn first_hit(&self, o: Vec3, d: Vec3) -> Option<Hit> {
        self.cast(o, d, f32::INFINITY, 0.0, MAX_SEGMENTS)
    }

    /// Whether the ray from `hit` towards the unit direction `d` (a light's) meets the
    /// surface, to the precision of [`SHADOW_FOOTPRINTS`] footprints of the pixel that saw
    /// `hit`: the ray starts twice that off the surface, so that it does not find the surface
    /// it leaves. A ray that grazes a surface for more than [`MAX_SHADOW_SEGMENTS`] segments
    /// counts as lit.
    pub fn shadowed(&self, hit: &Hit, d: Vec3) -> bool {
        let base = SHADOW_FOOTPRINTS * self.footprint(hit.t);
        let o = hit.p + hit.normal * (2.0 * base);
        self.cast(o, d, f32::INFINITY, base, MAX_SHADOW_SEGMENTS)
            .is_some()
    }

    /// The share of the directions `dirs` (unit, on the hemisphere about `hit`'s normal)
    /// along which the surface is met within `reach` of `hit`: its ambient occlusion.
    pub fn occlusion(&self, hit: &Hit, dirs: &[Vec3], reach: f32) -> f32 {
        if dirs.is_empty() {
            return 0.0;
        }
        let base = SHADOW_FOOTPRINTS * self.footprint(hit.t);
        let o = hit.p + hit.normal * (2.0 * base);
        let blocked = dirs
            .iter()
            .filter(|&&d| self.cast(o, d, reach, base, MAX_SHADOW_SEGMENTS).is_some())
            .count();
        blocked as f32 / dirs.len() as f32
    }

    /// The footprint of a pixel at distance `t` from the eye.
    pub fn footprint(&self, t: f32) -> f32 {
        (t * self.pixel * 0.5).max(self.floor)
    }

    fn cast(&self, o: Vec3, d: Vec3, max: f32, base: f32, most: usize) -> Option<Hit> {
        let (t0, t1) = self.span(o, d)?;
        let t1 = t1.min(max);
        if t0 > t1 {
            return None;
        }
        let view = self.field.along(&Ray {
            origin: o,
            dir: d,
            t0,
            t1,
        });
        let view = view.as_ref();
        if let Some(l) = self.lipschitz {
            return self.sphere_trace(view, o, d, (t0, t1), l, base, most);
        }
        let mut stack: Vec<(f32, f32)> = Vec::with_capacity(64);
        stack.push((t0, t1));
        let mut visited = 0;
        // The last value taken, to share segment ends.
        let mut last: Option<(f32, f32)> = None;
        let mut value = |t: f32| match last {
            Some((lt, v)) if lt == t => v,
            _ => {
                let v = view.value(t);
                last = Some((t, v));
                v
            }
        };
        while let Some((a, b)) = stack.pop() {
            visited += 1;
            if visited > most {
                return None;
            }
            if b - a > self.coarse {
                let m = 0.5 * (a + b);
                stack.push((m, b));
                stack.push((a, m));
                continue;
            }
            let r = view.range(a, b);
            if r.lo > 0.0 {
                continue;
            }
            let eps = base + self.footprint(b);
            if b - a > eps && r.hi >= 0.0 {
                let m = 0.5 * (a + b);
                stack.push((m, b));
                stack.push((a, m));
                continue;
            }
            let fa = value(a);
            if fa < 0.0 {
                return Some(self.hit(o, d, a));
            }
            let fb = value(b);
            if fb < 0.0 {
                let t = self.root(view, a, b, fa, fb);
                return Some(self.hit(o, d, t));
            }
            if b - a > eps {
                // Inside everywhere by the range, yet not at the ends: rounding; look closer.
                let m = 0.5 * (a + b);
                stack.push((m, b));
                stack.push((a, m));
            }
        }
        None
    }

    /// Steps along a distance bound with Lipschitz constant `l`: by `value / l`, which cannot
    /// pass the surface, and by at least half the precision, so that a ray that grazes the
    /// surface moves on; a change of sign is refined like the subdivision's.
    fn sphere_trace(
        &self,
        view: &dyn RayField,
        o: Vec3,
        d: Vec3,
        (t0, t1): (f32, f32),
        l: f32,
        base: f32,
        most: usize,
    ) -> Option<Hit> {
        let inv_l = 1.0 / l.max(f32::MIN_POSITIVE);
        let mut t = t0;
        let mut prev: Option<(f32, f32)> = None;
        for _ in 0..most {
            let v = view.value(t);
            if v.is_nan() {
                return None;
            }
            if v < 0.0 {
                let t = match prev {
                    Some((a, fa)) => self.root(view, a, t, fa, v),
                    None => t,
                };
                return Some(self.hit(o, d, t));
            }
            if t >= t1 {
                return None;
            }
            prev = Some((t, v));
            let eps = base + self.footprint(t);
            t = (t + (v * inv_l).max(0.5 * eps)).min(t1);
        }
        None
    }

    /// The crossing between `a` (outside, `fa >= 0`) and `b` (inside, `fb < 0`): the outside
    /// end of the last bracket.
    fn root(&self, view: &dyn RayField, mut a: f32, mut b: f32, mut fa: f32, mut fb: f32) -> f32 {
        let mut side = 0i8;
        // A thousandth of the footprint: far below what a pixel shows.
        let tol = (self.footprint(b) * 1e-3).max(self.floor * 0.01);
        for _ in 0..30 {
            let t = (a * fb - b * fa) / (fb - fa);
            if !t.is_finite() || b - a <= tol || t <= a || t >= b {
                break;
            }
            let ft = view.value(t);
            if ft.is_nan() {
                break;
            }
            if ft >= 0.0 {
                a = t;
                fa = ft;
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            } else {
                b = t;
                fb = ft;
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            }
            if ft == 0.0 {
                break;
            }
        }
        // The outside end: a shadow ray from there starts outside.
        a
    }

    fn hit(&self, o: Vec3, d: Vec3, t: f32) -> Hit {
        let p = o + d * t;
        let g = self.field.gradient(p);
        let normal = g.try_normalize().unwrap_or(-d);
        Hit { t, p, normal }
    }
}
