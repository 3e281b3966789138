//! Metaballs in the plane: circles, capsules and boxes with the kernels of 3D groups, sampled
//! on pixel grids and contoured by marching squares; and the bouncing-circles animation.
//!
//! - [`Group2`] is a 2D metaball group: the field is `threshold - sum(s k(|d|² / r²))` with
//!   `d` the element's distance vector (from its centre, its segment or its box), as in 3D.
//! - [`Group2::values_on_grid`] fills a grid of values in bulk: every element visits only
//!   the rows and columns its support reaches, with the kernel chosen once per element and
//!   a circle's distance along y taken once per row; bands of rows run in parallel. The
//!   numbers do not depend on the number of threads.
//! - [`bounce`] moves circles in a box (a fixed-step simulation, the same frames on every
//!   machine), and [`Picture`] shades a field per pixel with its contour drawn over it.

mod picture;

pub use picture::{Picture, Style, svg};

use crate::field::Kernel;
use glam::Vec2;

/// The kind of a 2D element.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind2 {
    /// A disc about `center`.
    Circle,
    /// A segment from `center - axis * half_length` to `center + axis * half_length`.
    Capsule,
    /// A rectangle of half-extents `size`, turned by `angle`.
    Box,
}

/// One element of a 2D group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Element2 {
    /// What it is.
    pub kind: Kind2,
    /// Its centre.
    pub center: Vec2,
    /// The kernel's radius (`r` in `|d|² / r²`).
    pub radius: f32,
    /// A capsule's half-length along its axis; a box's half-extents (x and y).
    pub size: Vec2,
    /// Turn about the centre, in radians (a capsule's axis is its local x).
    pub angle: f32,
    /// Stiffness (the contribution's scale; at most 10, as in 3D).
    pub stiffness: f32,
    /// Whether it subtracts.
    pub negative: bool,
}

impl Element2 {
    /// A circle of `radius` at `center`, stiffness 2.
    pub fn circle(center: Vec2, radius: f32) -> Self {
        Self {
            kind: Kind2::Circle,
            center,
            radius,
            size: Vec2::ZERO,
            angle: 0.0,
            stiffness: 2.0,
            negative: false,
        }
    }

    fn strength(&self) -> f32 {
        let s = self.stiffness.min(10.0);
        if self.negative { -s } else { s }
    }

    /// The half-extents of the box that holds the element's support.
    fn reach(&self, kernel: &Kernel) -> Vec2 {
        let r = self.radius * kernel.support();
        let (c, s) = (self.angle.cos().abs(), self.angle.sin().abs());
        let core = match self.kind {
            Kind2::Circle => Vec2::ZERO,
            Kind2::Capsule => Vec2::new(self.size.x * c, self.size.x * s),
            Kind2::Box => Vec2::new(
                self.size.x * c + self.size.y * s,
                self.size.x * s + self.size.y * c,
            ),
        };
        (core + Vec2::splat(r)) * (1.0 + 1e-4)
    }

    /// The squared distance vector's length at `p`.
    #[inline]
    fn d2(&self, p: Vec2) -> f32 {
        let v = p - self.center;
        match self.kind {
            Kind2::Circle => v.length_squared(),
            Kind2::Capsule | Kind2::Box => {
                let (s, c) = self.angle.sin_cos();
                let l = Vec2::new(c * v.x + s * v.y, -s * v.x + c * v.y);
                let half = if self.kind == Kind2::Capsule {
                    Vec2::new(self.size.x, 0.0)
                } else {
                    self.size
                };
                (l - l.clamp(-half, half)).length_squared()
            }
        }
    }
}

/// A 2D metaball group.
#[derive(Clone, Debug, PartialEq)]
pub struct Group2 {
    /// The kernel of every element.
    pub kernel: Kernel,
    /// The iso level of the summed contributions (> 0).
    pub threshold: f32,
    /// The elements.
    pub elements: Vec<Element2>,
}

/// A grid of nodes: node `(i, j)` at `origin + (i, j) * spacing`, `i` fastest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid2 {
    /// Node `(0, 0)`.
    pub origin: Vec2,
    /// The step between nodes along x and y.
    pub spacing: Vec2,
    /// Nodes along x.
    pub nx: usize,
    /// Nodes along y.
    pub ny: usize,
}

impl Grid2 {
    /// The grid whose nodes are the centres of the pixels of a `width × height` image of the
    /// rectangle `min..max`, row 0 at the top (largest y).
    pub fn pixels(min: Vec2, max: Vec2, width: usize, height: usize) -> Grid2 {
        let step = (max - min) / Vec2::new(width.max(1) as f32, height.max(1) as f32);
        Grid2 {
            origin: Vec2::new(min.x + 0.5 * step.x, max.y - 0.5 * step.y),
            spacing: Vec2::new(step.x, -step.y),
            nx: width,
            ny: height,
        }
    }

    /// The number of nodes.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The node range `[lo, hi)` along one axis whose coordinates lie within `c ± r`.
    fn span(origin: f32, step: f32, n: usize, c: f32, r: f32) -> (usize, usize) {
        let (a, b) = ((c - r - origin) / step, (c + r - origin) / step);
        let (a, b) = (a.min(b), a.max(b));
        let lo = a.ceil().max(0.0);
        let hi = (b.floor() + 1.0).min(n as f32);
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return (0, 0);
        }
        (lo as usize, hi as usize)
    }
}

/// Rows of a band filled by one task.
const BAND_ROWS: usize = 32;

impl Group2 {
    /// The field at `p`: `threshold - density`.
    pub fn value(&self, p: Vec2) -> f32 {
        let mut sum = 0.0;
        for e in &self.elements {
            sum += e.strength() * self.kernel.eval(e.d2(p) / (e.radius * e.radius)).0;
        }
        self.threshold - sum
    }

    /// The field at every node of `grid` into `out` (`grid.len()` values).
    pub fn values_on_grid(&self, grid: &Grid2, out: &mut [f32]) {
        use rayon::prelude::*;
        assert_eq!(out.len(), grid.len(), "one value per node");
        if grid.nx == 0 {
            return;
        }
        let reach: Vec<Vec2> = self
            .elements
            .iter()
            .map(|e| e.reach(&self.kernel))
            .collect();
        out.par_chunks_mut(grid.nx * BAND_ROWS)
            .enumerate()
            .for_each(|(band, rows)| {
                rows.fill(self.threshold);
                let j0 = band * BAND_ROWS;
                let nrows = rows.len() / grid.nx;
                for (e, r) in self.elements.iter().zip(&reach) {
                    let (ys, ye) =
                        Grid2::span(grid.origin.y, grid.spacing.y, grid.ny, e.center.y, r.y);
                    let (ys, ye) = (ys.max(j0), ye.min(j0 + nrows));
                    let (xs, xe) =
                        Grid2::span(grid.origin.x, grid.spacing.x, grid.nx, e.center.x, r.x);
                    if ys >= ye || xs >= xe {
                        continue;
                    }
                    self.add(e, grid, rows, j0, (xs, xe), (ys, ye));
                }
            });
    }

    /// Subtracts element `e`'s contribution over rows `ys` and columns `xs` of a band whose
    /// first row is `j0`.
    fn add(
        &self,
        e: &Element2,
        grid: &Grid2,
        rows: &mut [f32],
        j0: usize,
        xs: (usize, usize),
        ys: (usize, usize),
    ) {
        #[inline(always)]
        fn run<K: Fn(f32) -> f32>(
            e: &Element2,
            grid: &Grid2,
            rows: &mut [f32],
            j0: usize,
            xs: (usize, usize),
            ys: (usize, usize),
            support: f32,
            k_of: K,
        ) {
            let s = e.strength();
            let inv_r2 = 1.0 / (e.radius * e.radius);
            // A circle's support radius, to cut each row to its chord.
            let reach = e.radius * support * (1.0 + 1e-4);
            for j in ys.0..ys.1 {
                let y = grid.origin.y + j as f32 * grid.spacing.y;
                let row = &mut rows[(j - j0) * grid.nx..][..grid.nx];
                if e.kind == Kind2::Circle {
                    let dy = y - e.center.y;
                    let dy2 = dy * dy;
                    let chord = (reach * reach - dy2).max(0.0).sqrt();
                    let (a, b) =
                        Grid2::span(grid.origin.x, grid.spacing.x, grid.nx, e.center.x, chord);
                    let (a, b) = (a.max(xs.0), b.min(xs.1));
                    if a >= b {
                        continue;
                    }
                    let x0 = grid.origin.x + a as f32 * grid.spacing.x - e.center.x;
                    for (k, o) in row[a..b].iter_mut().enumerate() {
                        let dx = x0 + k as f32 * grid.spacing.x;
                        *o -= s * k_of((dx * dx + dy2) * inv_r2);
                    }
                } else {
                    for i in xs.0..xs.1 {
                        let p = Vec2::new(grid.origin.x + i as f32 * grid.spacing.x, y);
                        row[i] -= s * k_of(e.d2(p) * inv_r2);
                    }
                }
            }
        }
        let support = self.kernel.support();
        match self.kernel {
            Kernel::Blender => run(e, grid, rows, j0, xs, ys, support, |u| {
                let q = (1.0 - u).max(0.0);
                q * q * q
            }),
            Kernel::Wyvill => run(e, grid, rows, j0, xs, ys, support, |u| {
                let u = u.min(1.0);
                let u2 = u * u;
                1.0 - 4.0 / 9.0 * u2 * u + 17.0 / 9.0 * u2 - 22.0 / 9.0 * u
            }),
            k => run(e, grid, rows, j0, xs, ys, support, |u| k.eval(u).0),
        }
    }
}

/// A 2D scene: groups (their union: the smallest of their fields), and the rectangle and
/// resolution to draw it at, where the file gives them.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene2 {
    /// The groups.
    pub groups: Vec<Group2>,
    /// `[view]`: the rectangle `(min, max)` to draw.
    pub view: Option<(Vec2, Vec2)>,
    /// `[view] resolution`: cells along the view's longer side.
    pub resolution: Option<u32>,
}

impl Scene2 {
    /// The rectangle that holds every positive element's support, with a margin of a tenth.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for g in &self.groups {
            for e in g.elements.iter().filter(|e| !e.negative) {
                let r = e.reach(&g.kernel);
                lo = lo.min(e.center - r);
                hi = hi.max(e.center + r);
            }
        }
        if !(lo.x <= hi.x && lo.y <= hi.y) {
            return (Vec2::splat(-1.0), Vec2::splat(1.0));
        }
        let m = (hi - lo).max_element() * 0.1;
        (lo - Vec2::splat(m), hi + Vec2::splat(m))
    }

    /// The field at every node of `grid`: the smallest of the groups' fields.
    pub fn values_on_grid(&self, grid: &Grid2, out: &mut [f32]) {
        let mut more = Vec::new();
        for (k, g) in self.groups.iter().enumerate() {
            if k == 0 {
                g.values_on_grid(grid, out);
            } else {
                more.resize(grid.len(), 0.0);
                g.values_on_grid(grid, &mut more);
                for (o, &v) in out.iter_mut().zip(&more) {
                    *o = o.min(v);
                }
            }
        }
    }

    /// The field at `p`.
    pub fn value(&self, p: Vec2) -> f32 {
        self.groups
            .iter()
            .map(|g| g.value(p))
            .fold(f32::INFINITY, f32::min)
    }
}

/// Circles bouncing in a box: positions, velocities and radii.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounce {
    /// The box's lower corner.
    pub min: Vec2,
    /// Its upper corner.
    pub max: Vec2,
    /// Each circle's centre.
    pub centers: Vec<Vec2>,
    /// Each circle's velocity, in units a second.
    pub velocities: Vec<Vec2>,
    /// Each circle's kernel radius.
    pub radii: Vec<f32>,
}

/// `n` circles in the box `min..max`, placed and sent off by a fixed pseudo-random sequence
/// from `seed`: radii from 6 % to 12 % of the box's shorter side, speeds of a quarter to
/// three quarters of it a second.
pub fn bounce(n: usize, min: Vec2, max: Vec2, seed: u64) -> Bounce {
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        // SplitMix64.
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    };
    let size = max - min;
    let side = size.min_element();
    let mut b = Bounce {
        min,
        max,
        centers: Vec::with_capacity(n),
        velocities: Vec::with_capacity(n),
        radii: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let r = side * (0.06 + 0.06 * next());
        let c = min + Vec2::new(next(), next()) * size;
        let angle = std::f32::consts::TAU * next();
        let speed = side * (0.25 + 0.5 * next());
        b.centers.push(c);
        b.velocities.push(Vec2::from_angle(angle) * speed);
        b.radii.push(r);
    }
    b
}

impl Bounce {
    /// Moves every circle on by `dt` seconds, reflecting it off the walls at its centre.
    pub fn step(&mut self, dt: f32) {
        for (c, v) in self.centers.iter_mut().zip(&mut self.velocities) {
            *c += *v * dt;
            for a in 0..2 {
                if c[a] < self.min[a] {
                    c[a] = 2.0 * self.min[a] - c[a];
                    v[a] = v[a].abs();
                } else if c[a] > self.max[a] {
                    c[a] = 2.0 * self.max[a] - c[a];
                    v[a] = -v[a].abs();
                }
            }
        }
    }

    /// The group of the circles now: Wyvill's soft objects at threshold 0.5.
    pub fn group(&self) -> Group2 {
        Group2 {
            kernel: Kernel::Wyvill,
            threshold: 0.5,
            elements: self
                .centers
                .iter()
                .zip(&self.radii)
                .map(|(&c, &r)| Element2::circle(c, r))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bulk_values_are_the_single_points() {
        let mut g = Group2 {
            kernel: Kernel::Blender,
            threshold: 0.6,
            elements: vec![Element2::circle(Vec2::new(0.3, -0.2), 1.1)],
        };
        let mut cap = Element2::circle(Vec2::new(1.0, 0.5), 0.6);
        cap.kind = Kind2::Capsule;
        cap.size = Vec2::new(0.8, 0.0);
        cap.angle = 0.7;
        let mut bx = Element2::circle(Vec2::new(-1.0, 0.8), 0.5);
        bx.kind = Kind2::Box;
        bx.size = Vec2::new(0.4, 0.2);
        bx.angle = -0.4;
        bx.negative = true;
        g.elements.extend([cap, bx]);
        for kernel in [
            Kernel::Blender,
            Kernel::Wyvill,
            Kernel::Osaka,
            Kernel::Blinn { blobbiness: 4.0 },
        ] {
            g.kernel = kernel;
            let grid = Grid2::pixels(Vec2::new(-3.0, -2.0), Vec2::new(3.0, 2.5), 97, 70);
            let mut out = vec![0.0; grid.len()];
            g.values_on_grid(&grid, &mut out);
            let mut inside = 0;
            for j in 0..grid.ny {
                for i in 0..grid.nx {
                    let p = grid.origin + Vec2::new(i as f32, j as f32) * grid.spacing;
                    let v = g.value(p);
                    assert!((out[i + grid.nx * j] - v).abs() < 1e-5, "{kernel:?} at {p}");
                    inside += (v < 0.0) as usize;
                }
            }
            assert!(inside > 100, "{kernel:?}: {inside}");
        }
    }

    #[test]
    fn bouncing_circles_stay_in_their_box() {
        let (min, max) = (Vec2::ZERO, Vec2::new(7.0, 5.0));
        let mut b = bounce(40, min, max, 1);
        assert_eq!(b, bounce(40, min, max, 1));
        assert_ne!(b, bounce(40, min, max, 2));
        for _ in 0..1000 {
            b.step(1.0 / 60.0);
            for c in &b.centers {
                assert!(c.x >= 0.0 && c.x <= 7.0 && c.y >= 0.0 && c.y <= 5.0, "{c}");
            }
        }
    }
}
