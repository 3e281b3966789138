use glam::{Mat3, Vec3};

/// An axis-aligned box; empty when `min > max` on some axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The box spanning `min` to `max`.
    pub const fn new(min: Vec3, max: Vec3) -> Self {
        Self { min, max }
    }
    /// The empty box (identity of [`Aabb::union`]).
    pub const EMPTY: Aabb = Aabb::new(Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    /// All of space.
    pub const INFINITE: Aabb =
        Aabb::new(Vec3::splat(f32::NEG_INFINITY), Vec3::splat(f32::INFINITY));

    /// A box centred at `c` with half-extents `h`.
    pub fn centered(c: Vec3, h: Vec3) -> Self {
        Self::new(c - h, c + h)
    }
    /// True when the box contains no point.
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }
    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.min.is_finite() && self.max.is_finite()
    }
    /// `max - min`.
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
    /// The centre.
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
    /// Smallest box containing both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.min(o.min), self.max.max(o.max))
    }
    /// The common part (possibly empty).
    pub fn intersection(&self, o: &Aabb) -> Aabb {
        Aabb::new(self.min.max(o.min), self.max.min(o.max))
    }
    /// True when the boxes share a point.
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }
    /// Grown by `d` on every side.
    pub fn expand(&self, d: f32) -> Aabb {
        Aabb::new(self.min - Vec3::splat(d), self.max + Vec3::splat(d))
    }
    /// Smallest distance between a point of `self` and a point of `o` (0 when they overlap).
    pub fn min_distance(&self, o: &Aabb) -> f32 {
        let gap = (o.min - self.max).max(self.min - o.max).max(Vec3::ZERO);
        gap.length()
    }
    /// Largest distance between a point of `self` and a point of `o`.
    pub fn max_distance(&self, o: &Aabb) -> f32 {
        (self.max - o.min)
            .abs()
            .max((o.max - self.min).abs())
            .length()
    }
    /// The box of `m * p + t` for every `p` in `self` (conservative for rotations).
    pub fn transformed(&self, m: Mat3, t: Vec3) -> Aabb {
        if self.is_empty() || !self.is_finite() {
            return if self.is_empty() {
                *self
            } else {
                Aabb::INFINITE
            };
        }
        let c = m * self.center() + t;
        let h = self.size() * 0.5;
        let abs = Mat3::from_cols(m.x_axis.abs(), m.y_axis.abs(), m.z_axis.abs());
        Aabb::centered(c, abs * h)
    }
}

/// A closed interval of field values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower bound.
    pub lo: f32,
    /// Upper bound.
    pub hi: f32,
}

impl Interval {
    /// `[lo, hi]`.
    pub const fn new(lo: f32, hi: f32) -> Self {
        Self { lo, hi }
    }
    /// The interval holding only `v`.
    pub const fn point(v: f32) -> Self {
        Self { lo: v, hi: v }
    }
    /// True when `v` lies in the interval.
    pub fn contains(&self, v: f32) -> bool {
        self.lo <= v && v <= self.hi
    }
    /// Pointwise minimum of two functions with these ranges.
    pub fn min(self, o: Interval) -> Interval {
        Interval::new(self.lo.min(o.lo), self.hi.min(o.hi))
    }
    /// Pointwise maximum.
    pub fn max(self, o: Interval) -> Interval {
        Interval::new(self.lo.max(o.lo), self.hi.max(o.hi))
    }
    /// The interval of the negated values.
    pub fn negated(self) -> Interval {
        Interval::new(-self.hi, -self.lo)
    }
    /// Scaled by a non-negative factor.
    pub fn scale(self, s: f32) -> Interval {
        Interval::new(self.lo * s, self.hi * s)
    }
}
