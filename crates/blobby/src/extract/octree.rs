//! The adaptive octree (Bloomenthal 1988's adaptive subdivision, pruned by the field's
//! interval bounds as in Fidget): cells as fine as the grid where the surface curves or may
//! hide a feature, up to [`MAX_LEAF`] grid cells across where it is flat, and no cracks
//! between sizes.
//!
//! - **The tree.** From a root of `2^depth` grid cells, a cell is split when the surface may
//!   cross it (the field's interval bound, or a scan's node values) and it is larger than
//!   [`MAX_LEAF`], sticks out of the grid, holds samples (corners, centre, face centres) all
//!   of one sign while the bound says the surface may be there (a feature under the cell), or
//!   is not flat: at a face centre or the centre, the field differs from the corners'
//!   trilinear interpolation by more than [`TOLERANCE`] of a grid cell, measured along the
//!   gradient.
//! - **No cracks.** Each leaf is cut into tetrahedra from its centre to a triangulation of its
//!   faces that both sides of a face draw alike: a face that a smaller leaf touches on either
//!   side is split in four, recursively; an unsplit face is a fan from its centre over every
//!   corner of a leaf on its boundary. The tetrahedra so fill space conformingly, and
//!   marching tetrahedra over them (`tetra::cut`) gives a closed, manifold, oriented mesh.
//! - **Values** at grid nodes are the source's own; at the centres a scan reads the trilinear
//!   interpolation of its nodes, a field its value.
//!
//! The octree visits and triangulates cells on one thread.

use super::continuation::KeyMap;
use super::{ExtractError, ExtractOptions, ExtractStats};
use crate::grid::{CORNERS, Grid3, human_bytes};
use crate::mesh::Mesh;
use crate::sample::BrickSource;
use glam::Vec3;

/// The deepest tree: 4,096 grid cells along the longest axis.
pub const MAX_DEPTH: u32 = 12;
/// The largest leaf the surface crosses, in grid cells along an axis.
pub(super) const MAX_LEAF: u32 = 8;
/// How far, in grid cells, a leaf's trilinear interpolation may stray from the field.
pub(super) const TOLERANCE: f32 = 0.1;

/// Bits per axis of a point's key (points in half grid cells).
const BITS: u32 = MAX_DEPTH + 2;

#[derive(Clone, Copy, Debug)]
struct TreeCell {
    lo: [u32; 3],
    size: u32,
    /// The first of eight children, or `u32::MAX` for a leaf.
    children: u32,
    /// A leaf the surface may cross.
    surface: bool,
}

/// Vertices by the keys of their edge's two ends.
type PairMap = std::collections::HashMap<
    (u64, u64),
    u32,
    std::hash::BuildHasherDefault<super::continuation::KeyHasher>,
>;

/// A point in half grid cells (`2 * node` for grid nodes).
type Point = [u32; 3];

struct Octree<'a> {
    src: &'a dyn BrickSource,
    grid: Grid3,
    cells: [u32; 3],
    field: bool,
    tree: Vec<TreeCell>,
    values: KeyMap<f32>,
    /// Min and max of the node values per block of [`MAX_LEAF`]³ cells (sources without
    /// values between nodes).
    blocks: Vec<(f32, f32)>,
    nb: [usize; 3],
    memory_limit: u64,
}

fn key(p: Point) -> u64 {
    p[0] as u64 | (p[1] as u64) << BITS | (p[2] as u64) << (2 * BITS)
}

impl Octree<'_> {
    /// The value at `p` (half grid cells).
    fn value(&mut self, p: Point) -> f32 {
        let k = key(p);
        if let Some(&v) = self.values.get(&k) {
            return v;
        }
        let v = if p.iter().all(|c| c % 2 == 0) {
            self.src
                .node(p[0] as i64 / 2, p[1] as i64 / 2, p[2] as i64 / 2)
        } else if self.field {
            let q = p.map(|c| c as f32 * 0.5);
            self.src
                .value(self.grid.position(q[0], q[1], q[2]))
                .unwrap_or(f32::MAX)
        } else {
            // Trilinear between the nodes around `p`.
            let lo = p.map(|c| c / 2);
            let f = p.map(|c| if c % 2 == 1 { 0.5f32 } else { 0.0 });
            CORNERS
                .iter()
                .map(|o| {
                    let w: f32 = (0..3)
                        .map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] })
                        .product();
                    if w == 0.0 {
                        0.0
                    } else {
                        w * self.src.node(
                            (lo[0] + o[0]) as i64,
                            (lo[1] + o[1]) as i64,
                            (lo[2] + o[2]) as i64,
                        )
                    }
                })
                .sum()
        };
        self.values.insert(k, v);
        v
    }

    /// Whether the surface may cross the cell at `lo` of `size` grid cells (clamped to the grid).
    fn may_cross(&self, lo: [u32; 3], size: u32) -> bool {
        let hi = [0, 1, 2].map(|a| (lo[a] + size).min(self.cells[a]));
        if self.field {
            return self.src.may_cross_nodes(lo, hi);
        }
        let (mut mn, mut mx) = (f32::INFINITY, f32::NEG_INFINITY);
        if size <= MAX_LEAF {
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    for i in lo[0]..=hi[0] {
                        let v = self.src.node(i as i64, j as i64, k as i64);
                        mn = mn.min(v);
                        mx = mx.max(v);
                    }
                }
            }
        } else {
            let b0 = lo.map(|c| (c / MAX_LEAF) as usize);
            let b1 = [0, 1, 2].map(|a| (hi[a].div_ceil(MAX_LEAF) as usize).min(self.nb[a]));
            for k in b0[2]..b1[2] {
                for j in b0[1]..b1[1] {
                    for i in b0[0]..b1[0] {
                        let (a, b) = self.blocks[i + self.nb[0] * (j + self.nb[1] * k)];
                        mn = mn.min(a);
                        mx = mx.max(b);
                    }
                }
            }
        }
        mn < 0.0 && mx >= 0.0
    }

    /// Builds the tree below cell `at` (already pushed).
    fn build(&mut self, at: usize) -> Result<(), ExtractError> {
        let mut stack = vec![at];
        while let Some(i) = stack.pop() {
            if self.tree.len() as u64 * 48 + self.values.len() as u64 * 24 > self.memory_limit {
                return Err(ExtractError::OutputTooLarge {
                    triangles: 0,
                    limit: human_bytes(self.memory_limit as f64),
                });
            }
            let TreeCell { lo, size, .. } = self.tree[i];
            if (0..3).any(|a| lo[a] >= self.cells[a]) {
                continue;
            }
            let partial = (0..3).any(|a| lo[a] + size > self.cells[a]);
            let may = self.may_cross(lo, size);
            if !may && !partial {
                continue;
            }
            let split = if size == 1 {
                false
            } else if partial || size > MAX_LEAF {
                true
            } else {
                !self.flat(lo, size)
            };
            if split {
                let first = self.tree.len() as u32;
                let h = size / 2;
                for c in 0..8u32 {
                    let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
                    self.tree.push(TreeCell {
                        lo: [0, 1, 2].map(|a| lo[a] + o[a] * h),
                        size: h,
                        children: u32::MAX,
                        surface: false,
                    });
                    stack.push(first as usize + c as usize);
                }
                self.tree[i].children = first;
            } else {
                self.tree[i].surface = !partial;
            }
        }
        Ok(())
    }

    /// Whether a cell the surface may cross is flat enough to be a leaf: its samples hold
    /// both signs, and at its centre and face centres the field is within [`TOLERANCE`]
    /// grid cells of the corners' trilinear interpolation.
    fn flat(&mut self, lo: [u32; 3], size: u32) -> bool {
        let p0 = lo.map(|c| 2 * c);
        let s = 2 * size;
        let corners: [f32; 8] = CORNERS.map(|o| self.value([0, 1, 2].map(|a| p0[a] + o[a] * s)));
        // The gradient of the trilinear interpolation at the centre, per grid cell.
        let mut g = Vec3::ZERO;
        for (c, o) in CORNERS.iter().enumerate() {
            for a in 0..3 {
                g[a] += if o[a] == 1 { corners[c] } else { -corners[c] } / (4.0 * size as f32);
            }
        }
        let slope = g.length();
        if slope.is_nan() || slope <= 0.0 {
            return false;
        }
        let mut signs = corners
            .iter()
            .fold(0u8, |m, &v| m | if v < 0.0 { 1 } else { 2 });
        let mut samples = vec![[1u32, 1, 1]];
        for a in 0..3 {
            for side in 0..2 {
                let mut f = [1, 1, 1];
                f[a] = 2 * side;
                samples.push(f);
            }
        }
        for f in samples {
            let p = [0, 1, 2].map(|a| p0[a] + f[a] * size);
            let v = self.value(p);
            signs |= if v < 0.0 { 1 } else { 2 };
            let w = f.map(|x| x as f32 * 0.5);
            let tri: f32 = CORNERS
                .iter()
                .enumerate()
                .map(|(c, o)| {
                    corners[c]
                        * (0..3)
                            .map(|a| if o[a] == 1 { w[a] } else { 1.0 - w[a] })
                            .product::<f32>()
                })
                .sum();
            if ((v - tri) / slope).abs() > TOLERANCE {
                return false;
            }
        }
        signs == 3
    }

    /// The leaf holding grid cell `q`, as (lower cell, size), or `None` past the root.
    fn leaf_at(&self, q: [i64; 3]) -> Option<(u32, bool)> {
        let root = &self.tree[0];
        if (0..3).any(|a| q[a] < 0 || q[a] >= (root.lo[a] + root.size) as i64) {
            return None;
        }
        let q = q.map(|v| v as u32);
        let mut i = 0usize;
        loop {
            let c = &self.tree[i];
            if c.children == u32::MAX {
                return Some((c.size, c.surface));
            }
            let h = c.size / 2;
            let o = [0, 1, 2].map(|a| ((q[a] - c.lo[a]) >= h) as u32);
            i = (c.children + o[0] + 2 * o[1] + 4 * o[2]) as usize;
        }
    }

    /// Whether a leaf smaller than `size` holds any of the grid cells `cells`.
    fn smaller(&self, cells: &[[i64; 3]], size: u32) -> bool {
        cells
            .iter()
            .any(|&q| self.leaf_at(q).is_some_and(|(s, _)| s < size))
    }

    /// The points on the edge along `axis` from grid node `from`, `len` cells long, that are
    /// corners of leaves (the start included, the end not), in order.
    fn edge_points(&self, axis: usize, from: [u32; 3], len: u32, out: &mut Vec<Point>) {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let around: Vec<[i64; 3]> = [(0, 0), (1, 0), (0, 1), (1, 1)]
            .iter()
            .map(|&(du, dv)| {
                let mut q = from.map(|c| c as i64);
                q[u] -= du;
                q[v] -= dv;
                q
            })
            .collect();
        if len > 1 && self.smaller(&around, len) {
            let mut mid = from;
            mid[axis] += len / 2;
            self.edge_points(axis, from, len / 2, out);
            self.edge_points(axis, mid, len / 2, out);
        } else {
            out.push(from.map(|c| 2 * c));
        }
    }

    /// The triangles of the face normal to `axis` at node plane `lo[axis]`, spanning `size`
    /// cells from `lo` along the other two axes, as both its sides draw them: points in half
    /// grid cells, counter-clockwise around `+axis`.
    fn face(&self, axis: usize, lo: [u32; 3], size: u32, out: &mut Vec<[Point; 3]>) {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut below = lo.map(|c| c as i64);
        below[axis] -= 1;
        if size > 1 && self.smaller(&[lo.map(|c| c as i64), below], size) {
            let h = size / 2;
            for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let mut q = lo;
                q[u] += du * h;
                q[v] += dv * h;
                self.face(axis, q, h, out);
            }
            return;
        }
        // The boundary, counter-clockwise around +axis (u, v, axis right-handed): from
        // (0, 0) along +u, then +v, then back along -u and -v.
        let corner = |du: u32, dv: u32| {
            let mut q = lo;
            q[u] += du * size;
            q[v] += dv * size;
            q.map(|c| 2 * c)
        };
        let node = |p: Point| p.map(|c| c / 2);
        let mut ring = Vec::new();
        self.edge_points(u, node(corner(0, 0)), size, &mut ring);
        self.edge_points(v, node(corner(1, 0)), size, &mut ring);
        let mut back = Vec::new();
        self.edge_points(u, node(corner(0, 1)), size, &mut back);
        ring.push(corner(1, 1));
        ring.extend(back[1..].iter().rev());
        back.clear();
        self.edge_points(v, node(corner(0, 0)), size, &mut back);
        ring.push(corner(0, 1));
        ring.extend(back[1..].iter().rev());
        if ring.len() == 4 {
            // A plain face: cut along its rising diagonal, as Kuhn's tetrahedra cut it.
            out.push([ring[0], ring[1], ring[2]]);
            out.push([ring[0], ring[2], ring[3]]);
            return;
        }
        let mut centre = lo.map(|c| 2 * c);
        centre[u] += size;
        centre[v] += size;
        for i in 0..ring.len() {
            out.push([centre, ring[i], ring[(i + 1) % ring.len()]]);
        }
    }
}

/// Runs the adaptive octree over `src`'s grid.
pub(super) fn run(
    src: &dyn BrickSource,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let t = std::time::Instant::now();
    let grid = *src.grid();
    let cells = grid.cells();
    let longest = cells.iter().copied().max().unwrap_or(1);
    let depth = longest.next_power_of_two().trailing_zeros();
    if depth > MAX_DEPTH {
        return Err(ExtractError::Input(format!(
            "an octree of {longest} cells along an axis needs depth {depth}, past its limit of {MAX_DEPTH} ({} cells); use a coarser resolution",
            1u32 << MAX_DEPTH
        )));
    }
    let field = src.value(grid.origin).is_some();
    let nb = cells.map(|c| c.div_ceil(MAX_LEAF) as usize);
    let mut o = Octree {
        src,
        grid,
        cells,
        field,
        tree: vec![TreeCell {
            lo: [0; 3],
            size: 1 << depth,
            children: u32::MAX,
            surface: false,
        }],
        values: KeyMap::default(),
        blocks: Vec::new(),
        nb,
        memory_limit: opts.memory_limit,
    };
    if !field {
        o.blocks = block_ranges(src, cells, nb);
    }
    o.build(0)?;
    let build_s = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    // Every surface leaf's tetrahedra, cut.
    let leaves: Vec<([u32; 3], u32)> = o
        .tree
        .iter()
        .filter(|c| c.surface)
        .map(|c| (c.lo, c.size))
        .collect();
    let mut verts: PairMap = PairMap::default();
    let mut boundary = 0u64;
    let mut positions: Vec<Vec3> = Vec::new();
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let mut faces = Vec::new();
    let half = |p: Point| grid.position(p[0] as f32 * 0.5, p[1] as f32 * 0.5, p[2] as f32 * 0.5);
    for &(lo, size) in &leaves {
        faces.clear();
        for axis in 0..3 {
            for side in 0..2u32 {
                let mut f = lo;
                f[axis] += side * size;
                let from = faces.len();
                o.face(axis, f, size, &mut faces);
                if side == 0 {
                    // Seen from this cell, the lower face turns the other way.
                    for t in &mut faces[from..] {
                        t.swap(1, 2);
                    }
                }
            }
        }
        let centre = [0, 1, 2].map(|a| 2 * lo[a] + size);
        let tets: Vec<[Point; 4]> = if faces.len() == 12 {
            // Every face plain: Kuhn's six tetrahedra, which cut the faces alike.
            let at = |o: [u32; 3]| [0, 1, 2].map(|a| 2 * lo[a] + 2 * size * o[a]);
            super::tetra::KUHN
                .iter()
                .map(|p| {
                    let mut c = [[0u32; 3]; 4];
                    for s in 1..4 {
                        c[s] = c[s - 1];
                        c[s][p[s - 1]] = 1;
                    }
                    c.map(at)
                })
                .collect()
        } else {
            faces.iter().map(|&[a, b, c]| [centre, a, b, c]).collect()
        };
        for tet in tets {
            let mut corners = tet;
            // Positively oriented, as `tetra::cut` wants.
            let d = |i: usize| [0, 1, 2].map(|k| corners[i][k] as i64 - corners[0][k] as i64);
            let (x, y, z) = (d(1), d(2), d(3));
            let det = x[0] * (y[1] * z[2] - y[2] * z[1]) - x[1] * (y[0] * z[2] - y[2] * z[0])
                + x[2] * (y[0] * z[1] - y[1] * z[0]);
            if det < 0 {
                corners.swap(2, 3);
            }
            let v = corners.map(|p| o.value(p));
            let inside = v.map(|x| x < 0.0);
            let n = inside.iter().filter(|&&x| x).count();
            if n == 0 || n == 4 {
                continue;
            }
            let mut vertex = |i: usize, j: usize| {
                let (p, q) = (corners[i], corners[j]);
                let (p, q, fp, fq) = if key(p) < key(q) {
                    (p, q, v[i], v[j])
                } else {
                    (q, p, v[j], v[i])
                };
                let id = positions.len() as u32;
                *verts.entry((key(p), key(q))).or_insert_with(|| {
                    // On the grid's outer faces: the edge stays in a first or last node plane.
                    if (0..3).any(|a| p[a] == q[a] && (p[a] == 0 || p[a] == 2 * cells[a])) {
                        boundary += 1;
                    }
                    let t = super::dense::param(fp, fq);
                    positions.push(half(p).lerp(half(q), t));
                    id
                })
            };
            let (cut, m) = super::tetra::cut(inside, &mut vertex);
            tris.extend_from_slice(&cut[..m]);
        }
    }
    if positions.len() as u64 > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(positions.len() as u64));
    }
    mesh.positions.clear();
    mesh.positions
        .extend(positions.iter().map(|p| p.to_array()));
    mesh.triangles.clear();
    mesh.triangles.extend_from_slice(&tris);
    mesh.normals.clear();
    let tn = std::time::Instant::now();
    super::bricks::normals_at_positions(src, opts.normals, mesh);
    Ok(ExtractStats {
        cells: cells.iter().map(|&c| c as u64).product(),
        active_bricks: leaves.len() as u64,
        evaluated: o.values.len() as u64,
        surface_cells: leaves.len() as u64,
        sample_seconds: build_s,
        polygonize_seconds: t.elapsed().as_secs_f64() - tn.elapsed().as_secs_f64(),
        normals_seconds: tn.elapsed().as_secs_f64(),
        boundary_crossings: boundary,
        ..Default::default()
    })
}

/// Min and max of the node values per block of [`MAX_LEAF`]³ cells.
fn block_ranges(src: &dyn BrickSource, cells: [u32; 3], nb: [usize; 3]) -> Vec<(f32, f32)> {
    use rayon::prelude::*;
    (0..nb[0] * nb[1] * nb[2])
        .into_par_iter()
        .map(|b| {
            let bi = [b % nb[0], (b / nb[0]) % nb[1], b / (nb[0] * nb[1])];
            let lo = bi.map(|c| c as u32 * MAX_LEAF);
            let hi = [0, 1, 2].map(|a| (lo[a] + MAX_LEAF).min(cells[a]));
            // Read as a block (which is where a source checks its values), then the part of
            // it in the grid.
            let n = MAX_LEAF as usize + 1;
            let mut block = [0.0f32; (MAX_LEAF as usize + 1).pow(3)];
            src.fill_at(lo, n, &mut block);
            let (mut mn, mut mx) = (f32::INFINITY, f32::NEG_INFINITY);
            for k in 0..=(hi[2] - lo[2]) as usize {
                for j in 0..=(hi[1] - lo[1]) as usize {
                    for i in 0..=(hi[0] - lo[0]) as usize {
                        let v = block[i + n * (j + n * k)];
                        mn = mn.min(v);
                        mx = mx.max(v);
                    }
                }
            }
            (mn, mx)
        })
        .collect()
}
