//! Sampling onto grids, brick by brick.
//!
//! Extraction works on bricks of [`BRICK`]³ cells. A [`BrickSource`] fills a brick's
//! `(BRICK + 1)³` node values (the field minus the iso level: negative inside), or says that
//! the whole brick lies on one side of the surface so that it can be skipped. For a field,
//! [`FieldSource`] asks [`Field::range`] over the brick's box first and evaluates only bricks
//! whose range contains zero, with [`Field::values_in`] so that a metaball group visits only
//! the elements that reach the brick: the cost grows with the surface area, not the grid volume.

use crate::field::{Aabb, Field, Lattice};
use crate::grid::Grid3;
use glam::Vec3;
use std::sync::atomic::{AtomicU64, Ordering};

/// Cells per brick along each axis.
pub const BRICK: usize = 8;
/// Nodes per brick along each axis.
pub const BRICK_NODES: usize = BRICK + 1;
/// The most nodes per axis that [`BrickSource::fill_nodes`] is asked for.
pub const MAX_FILL_NODES: usize = BRICK_NODES + 2;
/// Nodes per brick.
pub const BRICK_LEN: usize = BRICK_NODES * BRICK_NODES * BRICK_NODES;

/// What a source did with a brick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BrickFill {
    /// Every node value was written.
    Filled,
    /// The surface cannot cross the brick; nothing was written.
    Skip,
}

impl BrickFill {
    /// `Filled` when the node values hold both signs (zero counts as outside), else `Skip`.
    pub fn classify(nodes: &[f32]) -> BrickFill {
        let inside = nodes.iter().any(|&v| v < 0.0);
        let outside = nodes.iter().any(|&v| v >= 0.0);
        if inside && outside {
            BrickFill::Filled
        } else {
            BrickFill::Skip
        }
    }
}

/// A grid of values, served brick by brick. Values are relative to the iso level: negative
/// inside, and a value of exactly zero counts as outside.
pub trait BrickSource: Sync {
    /// The node grid (world placement of the values).
    fn grid(&self) -> &Grid3;

    /// Fills `out` (length [`BRICK_LEN`], x fastest) with the nodes of brick `b`, whose node
    /// `(0,0,0)` is grid node `b * BRICK`. Nodes past the end of the grid may hold anything.
    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill;

    /// [`BrickSource::fill`] of `n`³ nodes (`n` at least [`BRICK_NODES`]: a rule that reads
    /// the cells past a brick's upper faces asks for more): `out` has length `n`³, x fastest,
    /// its node `(0,0,0)` grid node `b * BRICK`; nodes past the end of the grid may hold
    /// anything. The default reads [`BrickSource::node`] node by node.
    fn fill_nodes(&self, b: [u32; 3], n: usize, out: &mut [f32]) -> BrickFill {
        if n == BRICK_NODES {
            return self.fill(b, out);
        }
        let base = b.map(|v| v as i64 * BRICK as i64);
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    out[x + n * (y + n * z)] =
                        self.node(base[0] + x as i64, base[1] + y as i64, base[2] + z as i64);
                }
            }
        }
        BrickFill::classify(&out[..n * n * n])
    }

    /// False when the surface cannot cross the cube of `size`³ bricks whose first brick is
    /// `b` (a coarse test that lets extraction skip empty space in large steps). The
    /// default answers true.
    fn may_cross(&self, b: [u32; 3], size: u32) -> bool {
        let _ = (b, size);
        true
    }

    /// False when the surface cannot cross the box between grid nodes `lo` and `hi` (a
    /// finer [`BrickSource::may_cross`], for drivers that visit less than bricks). The
    /// default answers true.
    fn may_cross_nodes(&self, lo: [u32; 3], hi: [u32; 3]) -> bool {
        let _ = (lo, hi);
        true
    }

    /// The value at a grid node, for central-difference normals; indices are clamped to the grid.
    fn node(&self, i: i64, j: i64, k: i64) -> f32;

    /// The `n`³ node values from grid node `lo` on (x fastest; nodes past the grid's end hold
    /// those of its last node plane) into `out`, the same numbers as [`BrickSource::fill`]
    /// gives them: what a driver that visits small blocks of cells reads. The default reads
    /// [`BrickSource::node`] node by node.
    fn fill_at(&self, lo: [u32; 3], n: usize, out: &mut [f32]) {
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    out[x + n * (y + n * z)] = self.node(
                        lo[0] as i64 + x as i64,
                        lo[1] as i64 + y as i64,
                        lo[2] as i64 + z as i64,
                    );
                }
            }
        }
    }

    /// Appends world points near which the inside may lie ([`crate::field::Field::seeds`]);
    /// the default gives none.
    fn seeds(&self, out: &mut Vec<Vec3>) {
        let _ = out;
    }

    /// The value (relative to the level) at a world point between the nodes, where the
    /// source knows it (a field does; a grid of samples does not).
    fn value(&self, p: Vec3) -> Option<f32> {
        let _ = p;
        None
    }

    /// The gradient at a world point where the source knows it analytically.
    fn gradient(&self, p: Vec3) -> Option<Vec3> {
        let _ = p;
        None
    }

    /// Gradients at world points (anywhere), where the source knows them analytically: the
    /// numbers of [`BrickSource::gradient`] (see [`Field::gradients`]); `false`, and nothing
    /// written, where it does not.
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) -> bool {
        let _ = (points, out);
        false
    }

    /// Values and gradients at world points that all lie inside `region`, where the source
    /// knows them between the nodes (see [`Field::values_gradients_in`]); `false`, and
    /// nothing written, where it does not.
    fn values_gradients(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) -> bool {
        let _ = (region, points, values, gradients);
        false
    }

    /// Values at world points that all lie inside `region`, where the source knows them
    /// between the nodes (see [`Field::values_in`]); `false`, and nothing written, where it
    /// does not.
    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) -> bool {
        let _ = (region, points, out);
        false
    }

    /// All node values as one dense array (x fastest, the grid's node count), when the
    /// source holds them so: extraction then runs in row passes over the array instead of
    /// brick by brick (same mesh, faster).
    fn dense_values(&self) -> Option<&[f32]> {
        None
    }
}

/// Samples a [`Field`] on a grid, skipping bricks the surface cannot cross.
pub struct FieldSource<'a, F: Field + ?Sized> {
    field: &'a F,
    grid: Grid3,
    evaluated: AtomicU64,
}

impl<'a, F: Field + ?Sized> FieldSource<'a, F> {
    /// Samples `field` on `grid`.
    pub fn new(field: &'a F, grid: Grid3) -> Self {
        Self {
            field,
            grid,
            evaluated: AtomicU64::new(0),
        }
    }

    /// Number of field evaluations made so far (the "cells evaluated" of the benchmarks).
    pub fn evaluated(&self) -> u64 {
        self.evaluated.load(Ordering::Relaxed)
    }

    /// The `n`³ node values from grid node `lo` on into `out`, through the field's lattice
    /// evaluation over `region` (by default the nodes' own box). Nodes past the grid are
    /// clamped onto its last node: the same points as `grid.position(i, j, k)`.
    fn fill_lattice(&self, lo: [u32; 3], n: usize, region: Option<&Aabb>, out: &mut [f32]) {
        assert!(n <= MAX_FILL_NODES, "a fill of {n} nodes per axis");
        let g = &self.grid;
        let axis = |a: usize| -> [f32; MAX_FILL_NODES] {
            std::array::from_fn(|x| {
                let i = (lo[a] as usize + x).min(g.dims[a] as usize - 1);
                g.origin[a] + i as f32 * g.spacing[a]
            })
        };
        let (xs, ys, zs) = (axis(0), axis(1), axis(2));
        let own = Aabb::new(
            Vec3::new(xs[0], ys[0], zs[0]),
            Vec3::new(xs[n - 1], ys[n - 1], zs[n - 1]),
        );
        let lattice = Lattice {
            xs: &xs[..n],
            ys: &ys[..n],
            zs: &zs[..n],
        };
        self.field
            .values_on_lattice(region.unwrap_or(&own), &lattice, &mut out[..n * n * n]);
        self.evaluated
            .fetch_add((n * n * n) as u64, Ordering::Relaxed);
    }

    /// The world box of the `size`³ bricks starting at brick `b` (clamped to the grid).
    fn brick_box(&self, b: [u32; 3], size: u32) -> Aabb {
        let lo = [0, 1, 2].map(|a| (b[a] as usize * BRICK) as f32);
        let hi = [0, 1, 2]
            .map(|a| (((b[a] + size) as usize * BRICK).min(self.grid.dims[a] as usize - 1)) as f32);
        Aabb::new(
            self.grid.position(lo[0], lo[1], lo[2]),
            self.grid.position(hi[0], hi[1], hi[2]),
        )
    }
}

impl<F: Field + ?Sized> BrickSource for FieldSource<'_, F> {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        self.fill_nodes(b, BRICK_NODES, out)
    }

    fn fill_nodes(&self, b: [u32; 3], n: usize, out: &mut [f32]) -> BrickFill {
        let g = &self.grid;
        let bx = if n == BRICK_NODES {
            self.brick_box(b, 1)
        } else {
            let lo = [0, 1, 2].map(|a| (b[a] as usize * BRICK) as f32);
            let hi = [0, 1, 2]
                .map(|a| ((b[a] as usize * BRICK + n - 1).min(g.dims[a] as usize - 1)) as f32);
            Aabb::new(
                g.position(lo[0], lo[1], lo[2]),
                g.position(hi[0], hi[1], hi[2]),
            )
        };
        let r = self.field.range(&bx);
        // Zero counts as outside: a brick whose values are all >= 0 or all < 0 has no surface.
        if r.lo >= 0.0 || r.hi < 0.0 {
            return BrickFill::Skip;
        }
        self.fill_lattice(b.map(|v| v * BRICK as u32), n, Some(&bx), out);
        BrickFill::Filled
    }

    fn may_cross(&self, b: [u32; 3], size: u32) -> bool {
        let r = self.field.range(&self.brick_box(b, size));
        r.lo < 0.0 && r.hi >= 0.0
    }

    fn may_cross_nodes(&self, lo: [u32; 3], hi: [u32; 3]) -> bool {
        let g = &self.grid;
        let at = |n: [u32; 3]| g.position(n[0] as f32, n[1] as f32, n[2] as f32);
        let r = self.field.range(&Aabb::new(at(lo), at(hi)));
        r.lo < 0.0 && r.hi >= 0.0
    }

    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        let c = |v: i64, a: usize| v.clamp(0, self.grid.dims[a] as i64 - 1) as f32;
        self.field
            .value(self.grid.position(c(i, 0), c(j, 1), c(k, 2)))
    }

    fn fill_at(&self, lo: [u32; 3], n: usize, out: &mut [f32]) {
        self.fill_lattice(lo, n, None, out);
    }

    fn seeds(&self, out: &mut Vec<Vec3>) {
        self.field.seeds(out);
    }

    fn value(&self, p: Vec3) -> Option<f32> {
        Some(self.field.value(p))
    }

    fn gradient(&self, p: Vec3) -> Option<Vec3> {
        Some(self.field.gradient(p))
    }

    fn values_gradients(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) -> bool {
        self.field
            .values_gradients_in(region, points, values, gradients);
        true
    }

    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) -> bool {
        self.field.values_in(region, points, out);
        true
    }

    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) -> bool {
        self.field.gradients(points, out);
        true
    }
}

/// A dense array of node values (x fastest), already relative to the iso level.
pub struct DenseSource<'a> {
    grid: Grid3,
    values: &'a [f32],
}

impl<'a> DenseSource<'a> {
    /// Wraps `values` (length = node count of `grid`).
    pub fn new(grid: Grid3, values: &'a [f32]) -> Option<Self> {
        (values.len() as u64 == grid.node_count()).then_some(Self { grid, values })
    }
}

impl BrickSource for DenseSource<'_> {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        self.fill_nodes(b, BRICK_NODES, out)
    }

    fn fill_nodes(&self, b: [u32; 3], n: usize, out: &mut [f32]) -> BrickFill {
        let d = self.grid.dims.map(|v| v as usize);
        let base = [0, 1, 2].map(|a| b[a] as usize * BRICK);
        for z in 0..n {
            let k = (base[2] + z).min(d[2] - 1);
            for y in 0..n {
                let j = (base[1] + y).min(d[1] - 1);
                let row = (j + d[1] * k) * d[0];
                let o = (y + n * z) * n;
                for x in 0..n {
                    let i = (base[0] + x).min(d[0] - 1);
                    out[o + x] = self.values[row + i];
                }
            }
        }
        BrickFill::classify(&out[..n * n * n])
    }

    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        let d = self.grid.dims.map(|v| v as i64);
        let (i, j, k) = (
            i.clamp(0, d[0] - 1),
            j.clamp(0, d[1] - 1),
            k.clamp(0, d[2] - 1),
        );
        self.values[(i + d[0] * (j + d[1] * k)) as usize]
    }

    fn dense_values(&self) -> Option<&[f32]> {
        Some(self.values)
    }
}
