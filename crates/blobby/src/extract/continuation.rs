//! The continuation driver (Bloomenthal's polygoniser, as Blender tessellates metaballs):
//! from seeds, walk to the surface, then grow cell by cell over the surface only. The field is
//! evaluated in blocks of 4³ cells as the front reaches them, rather than in the bricks of
//! 16³ cells the interval bound keeps: the work follows the area, not the volume.
//!
//! The cells are Marching Cubes 33's (or any rule's with [`Rule::REACH`] 0) on the same grid
//! as the brick driver's, with node values bit for bit the same, so wherever every component
//! is found the mesh is the brick driver's (another vertex order).
//!
//! Seeding decides completeness, and is done twice:
//! - from the source's seeds ([`BrickSource::seeds`]: element centres, and the low point
//!   between two elements when neither centre is inside): from an inside node at or next to
//!   the seed, walk along +x to the first outside node; the cells around that edge start a
//!   front;
//! - then from blocks of 4³ cells inside the bricks the surface may cross: a block that no
//!   found surface enters and whose value range (the field's interval bound) admits the
//!   surface is evaluated, and its crossed cells start fronts. This finds what the seeds miss
//!   (a blob between weak elements, a volume without elements) at the price of evaluating
//!   blocks the interval bound cannot rule out.
//!
//! What it misses: a component all of whose crossed cells lie in blocks that another found
//! component also enters, and that no seed reaches. A source without seeds (an array, a
//! scan) has every block read, found surface or not, so nothing is missed there. Growth is
//! one thread.

use super::bricks::{fill_zero_normals, gradient_normals, on_outer_face, vertex_normal, world};
use super::rule::{Cell, Emit, Rule};
use super::{ExtractError, ExtractOptions, ExtractStats, NormalMode};
use crate::grid::{CORNERS, Grid3, human_bytes};
use crate::mesh::Mesh;
use crate::sample::{BRICK, BrickSource};
use glam::Vec3;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::atomic::Ordering;

/// Cells per axis of a block, the unit in which node values are evaluated and kept.
const BLOCK: u32 = 4;
/// Nodes per axis of a block.
const BN: usize = BLOCK as usize + 1;
const BLOCK_NODES: usize = BN * BN * BN;
/// Bytes held per block (values, masks, the table's entry).
const BLOCK_BYTES: u64 = (BLOCK_NODES * 4 + 64) as u64;

/// A hasher for integer keys (grid node and block numbers): one multiply, folded.
#[derive(Default)]
pub(super) struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(self.0 ^ b as u64);
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        let h = (v ^ self.0.rotate_left(17)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 32);
    }
}

pub(super) type KeyMap<V> = HashMap<u64, V, BuildHasherDefault<KeyHasher>>;

/// One block of [`BLOCK`]³ cells: its nodes' values and which of its cells the front has
/// visited, found crossed, or still has to visit (bit `x + 4 (y + 4 z)`).
struct Block {
    /// The block's first cell.
    lo: [u32; 3],
    values: [f32; BLOCK_NODES],
    visited: u64,
    crossed: u64,
    pending: u64,
    queued: bool,
}

impl Block {
    #[inline]
    fn corners(&self, c: usize) -> [f32; 8] {
        let (x, y, z) = (c % 4, (c / 4) % 4, c / 16);
        CORNERS.map(|o| {
            self.values[x + o[0] as usize + BN * (y + o[1] as usize + BN * (z + o[2] as usize))]
        })
    }
}

fn config(v: &[f32; 8]) -> u8 {
    v.iter()
        .enumerate()
        .fold(0u8, |m, (i, &x)| m | (((x < 0.0) as u8) << i))
}

/// The surface as the front found it, block by block.
pub(super) struct Front<'a> {
    src: &'a dyn BrickSource,
    grid: Grid3,
    dims: [u64; 3],
    cells: [u32; 3],
    /// Blocks per axis.
    nb: [u64; 3],
    slot: KeyMap<u32>,
    blocks: Vec<Block>,
    queue: Vec<u32>,
    memory_limit: u64,
    cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Seeds from which no inside node was found next to the seed.
    pub(super) unresolved: Vec<Vec3>,
}

impl<'a> Front<'a> {
    pub(super) fn new(src: &'a dyn BrickSource, opts: &ExtractOptions) -> Self {
        let grid = *src.grid();
        let cells = grid.cells();
        Front {
            src,
            grid,
            dims: grid.dims.map(|d| d as u64),
            cells,
            nb: cells.map(|c| c.div_ceil(BLOCK) as u64),
            slot: KeyMap::default(),
            blocks: Vec::new(),
            queue: Vec::new(),
            memory_limit: opts.memory_limit,
            cancel: opts.cancel.clone(),
            unresolved: Vec::new(),
        }
    }

    fn block_key(&self, b: [u32; 3]) -> u64 {
        b[0] as u64 + self.nb[0] * (b[1] as u64 + self.nb[1] * b[2] as u64)
    }

    /// The slot of block `b` (block coordinates), evaluated on first use.
    fn block(&mut self, b: [u32; 3]) -> Result<u32, ExtractError> {
        let key = self.block_key(b);
        if let Some(&s) = self.slot.get(&key) {
            return Ok(s);
        }
        let lo = b.map(|v| v * BLOCK);
        let mut values = [0.0; BLOCK_NODES];
        self.src.fill_at(lo, BN, &mut values);
        let s = self.blocks.len() as u32;
        self.blocks.push(Block {
            lo,
            values,
            visited: 0,
            crossed: 0,
            pending: 0,
            queued: false,
        });
        self.slot.insert(key, s);
        if self.blocks.len().is_multiple_of(1024) {
            self.check()?;
        }
        Ok(s)
    }

    /// Marks cell `c` (signed, so that a neighbour past the grid is refused here) to visit.
    fn push(&mut self, c: [i64; 3]) -> Result<(), ExtractError> {
        if (0..3).any(|a| c[a] < 0 || c[a] >= self.cells[a] as i64) {
            return Ok(());
        }
        let c = c.map(|v| v as u32);
        let s = self.block(c.map(|v| v / BLOCK))? as usize;
        let b = &mut self.blocks[s];
        let bit = 1u64 << ((c[0] % BLOCK) + BLOCK * ((c[1] % BLOCK) + BLOCK * (c[2] % BLOCK)));
        if (b.visited | b.pending) & bit == 0 {
            b.pending |= bit;
            if !b.queued {
                b.queued = true;
                self.queue.push(s as u32);
            }
        }
        Ok(())
    }

    /// Starts the front at cell `c` (refused past the grid) and grows it.
    pub(super) fn start(&mut self, c: [i64; 3]) -> Result<(), ExtractError> {
        self.push(c)?;
        self.grow()
    }

    /// Grows the front from the pending cells until every crossed cell connected to them
    /// across crossed faces is found.
    fn grow(&mut self) -> Result<(), ExtractError> {
        while let Some(s) = self.queue.pop() {
            let s = s as usize;
            self.blocks[s].queued = false;
            // Out of the block: (cell, face axis, side) to push once the block is left.
            let mut leave: Vec<[i64; 3]> = Vec::new();
            let cells = self.cells;
            {
                let b = &mut self.blocks[s];
                while b.pending != 0 {
                    let c = b.pending.trailing_zeros() as usize;
                    b.pending &= b.pending - 1;
                    b.visited |= 1 << c;
                    let m = config(&b.corners(c));
                    if m == 0 || m == 255 {
                        continue;
                    }
                    b.crossed |= 1 << c;
                    let local = [c % 4, (c / 4) % 4, c / 16];
                    for a in 0..3 {
                        for side in 0..2u32 {
                            let mask = (0..8)
                                .filter(|&k| CORNERS[k][a] == side)
                                .fold(0u8, |f, k| f | (1 << k));
                            let face = m & mask;
                            if face == 0 || face == mask {
                                continue;
                            }
                            let mut n = local.map(|v| v as i64);
                            n[a] += if side == 0 { -1 } else { 1 };
                            if (0..4).contains(&n[a]) {
                                if b.lo[a] as i64 + n[a] >= cells[a] as i64 {
                                    continue;
                                }
                                let bit = 1u64 << (n[0] + 4 * (n[1] + 4 * n[2]));
                                if b.visited & bit == 0 {
                                    b.pending |= bit;
                                }
                            } else {
                                leave.push([0, 1, 2].map(|k| b.lo[k] as i64 + n[k]));
                            }
                        }
                    }
                }
            }
            for c in leave {
                self.push(c)?;
            }
        }
        self.check()
    }

    /// Refuses to go on past the memory limit, or once cancelled.
    fn check(&self) -> Result<(), ExtractError> {
        let bytes = self.blocks.len() as u64 * BLOCK_BYTES;
        if bytes > self.memory_limit {
            return Err(ExtractError::OutputTooLarge {
                triangles: self
                    .blocks
                    .iter()
                    .map(|b| 2 * b.crossed.count_ones() as u64)
                    .sum(),
                limit: human_bytes(self.memory_limit as f64),
            });
        }
        if self
            .cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
        {
            return Err(ExtractError::Cancelled);
        }
        Ok(())
    }

    /// The value at grid node `n`.
    fn value(&mut self, n: [u32; 3]) -> Result<f32, ExtractError> {
        // The block that holds `n` as a node (the last block's upper nodes are its own).
        let b = [0, 1, 2].map(|a| (n[a] / BLOCK).min(self.nb[a] as u32 - 1));
        let s = self.block(b)? as usize;
        let o = [0, 1, 2].map(|a| (n[a] - b[a] * BLOCK) as usize);
        Ok(self.blocks[s].values[o[0] + BN * (o[1] + BN * o[2])])
    }

    /// Starts a front from world point `p`: from an inside node at the seed (the nearest
    /// node, else a corner of the cell holding it), along +x to the first outside node. A
    /// seed with no inside node there is kept in [`Front::unresolved`].
    pub(super) fn seed(&mut self, p: Vec3) -> Result<(), ExtractError> {
        let q = (p - self.grid.origin) / self.grid.spacing;
        if !q.is_finite() || (0..3).any(|a| q[a] < 0.0 || q[a] > self.cells[a] as f32) {
            return Ok(());
        }
        let near = [0, 1, 2].map(|a| (q[a].round() as u32).min(self.cells[a]));
        let low = [0, 1, 2].map(|a| (q[a].floor() as u32).min(self.cells[a] - 1));
        let mut start = None;
        for n in std::iter::once(near)
            .chain(CORNERS.map(|o| [low[0] + o[0], low[1] + o[1], low[2] + o[2]]))
        {
            if self.value(n)? < 0.0 {
                start = Some(n);
                break;
            }
        }
        let Some(mut n) = start else {
            self.unresolved.push(p);
            return Ok(());
        };
        while n[0] < self.cells[0] {
            n[0] += 1;
            if self.value(n)? >= 0.0 {
                // The cells around the edge from `n - x` to `n`.
                let (i, j, k) = (n[0] as i64 - 1, n[1] as i64, n[2] as i64);
                for (dj, dk) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    self.push([i, j - dj, k - dk])?;
                }
                break;
            }
        }
        self.grow()
    }

    /// The second seeding: the blocks in the bricks `bricks` that no found surface enters
    /// and that the surface may cross, each crossed cell starting a front. With
    /// `exhaustive`, blocks a found surface enters are searched too, so that no component
    /// is missed (for sources without seeds, whose values are cheap to read). Returns the
    /// blocks searched.
    pub(super) fn seed_blocks(
        &mut self,
        bricks: &[[u32; 3]],
        exhaustive: bool,
    ) -> Result<u64, ExtractError> {
        let per = BRICK as u32 / BLOCK;
        let mut searched = 0;
        for &br in bricks {
            for z in 0..per {
                for y in 0..per {
                    for x in 0..per {
                        let b = [0, 1, 2].map(|a| br[a] * per + [x, y, z][a]);
                        if (0..3).any(|a| b[a] as u64 >= self.nb[a]) {
                            continue;
                        }
                        let known = self.slot.get(&self.block_key(b)).copied();
                        if known
                            .is_some_and(|s| !exhaustive && self.blocks[s as usize].crossed != 0)
                        {
                            continue;
                        }
                        let lo = b.map(|v| v * BLOCK);
                        let hi = [0, 1, 2].map(|a| (lo[a] + BLOCK).min(self.cells[a]));
                        if known.is_none() && !self.src.may_cross_nodes(lo, hi) {
                            continue;
                        }
                        searched += 1;
                        self.search_block(b)?;
                    }
                }
            }
        }
        Ok(searched)
    }

    /// Starts fronts from every crossed cell of block `b` not visited yet.
    fn search_block(&mut self, b: [u32; 3]) -> Result<(), ExtractError> {
        let s = self.block(b)? as usize;
        let lo = self.blocks[s].lo;
        for c in 0..64usize {
            let local = [c % 4, (c / 4) % 4, c / 16].map(|v| v as u32);
            let cell = [0, 1, 2].map(|a| lo[a] + local[a]);
            if (0..3).any(|a| cell[a] >= self.cells[a]) || self.blocks[s].visited & (1 << c) != 0 {
                continue;
            }
            let m = config(&self.blocks[s].corners(c));
            if m != 0 && m != 255 {
                self.push(cell.map(|v| v as i64))?;
                self.grow()?;
            }
        }
        Ok(())
    }

    /// Node values evaluated so far.
    pub(super) fn evaluated(&self) -> u64 {
        (self.blocks.len() * BLOCK_NODES) as u64
    }

    /// Emits the crossed cells, block by block in block order, with `rule` into `mesh`
    /// (normals as `opts` asks).
    pub(super) fn emit<R: Rule>(
        &mut self,
        rule: &R,
        opts: &ExtractOptions,
        mesh: &mut Mesh,
    ) -> Result<ExtractStats, ExtractError> {
        assert_eq!(
            R::REACH,
            0,
            "the continuation driver reads cells' corners only"
        );
        let mut order: Vec<(u64, u32)> = self
            .slot
            .iter()
            .filter(|&(_, &s)| self.blocks[s as usize].crossed != 0)
            .map(|(&k, &s)| (k, s))
            .collect();
        order.sort_unstable();
        let crossed: u64 = order
            .iter()
            .map(|&(_, s)| self.blocks[s as usize].crossed.count_ones() as u64)
            .sum();
        let mut out = Out::<R> {
            map: KeyMap::default(),
            grid: &self.grid,
            dims: self.dims,
            cell_at: [0; 3],
            positions: Vec::with_capacity(crossed as usize + 16),
            keys: Vec::with_capacity(crossed as usize + 16),
            ts: Vec::with_capacity(crossed as usize + 16),
            tris: Vec::with_capacity(2 * crossed as usize + 16),
            boundary_crossings: 0,
            rule: std::marker::PhantomData,
        };
        out.map.reserve(crossed as usize + 16);
        let mut scratch = rule.scratch();
        let mut surface_cells = 0;
        for &(_, s) in &order {
            let b = &self.blocks[s as usize];
            let mut bits = b.crossed;
            while bits != 0 {
                let c = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let local = [c % 4, (c / 4) % 4, c / 16];
                let v = b.corners(c);
                let mut nodes = [0.0f32; 8];
                for (k, o) in CORNERS.iter().enumerate() {
                    nodes[o[0] as usize + 2 * (o[1] as usize + 2 * o[2] as usize)] = v[k];
                }
                let at = [0, 1, 2].map(|a| b.lo[a] as usize + local[a]);
                out.cell_at = at;
                let before = out.tris.len();
                let cell = Cell {
                    v,
                    config: config(&v),
                    at,
                    grid: &self.grid,
                    src: self.src,
                    nodes: &nodes,
                    base: 0,
                    n: 2,
                };
                rule.cell(&cell, &mut scratch, &mut out);
                surface_cells += (out.tris.len() != before) as u64;
            }
        }
        let vertices = out.positions.len() as u64;
        if vertices > u32::MAX as u64 {
            return Err(ExtractError::TooManyVertices(vertices));
        }
        let t = std::time::Instant::now();
        mesh.positions.clear();
        mesh.positions
            .extend(out.positions.iter().map(|p| p.to_array()));
        mesh.triangles.clear();
        mesh.triangles.extend_from_slice(&out.tris);
        mesh.normals.clear();
        match opts.normals {
            NormalMode::None => {}
            NormalMode::Faces => crate::mesh::face_normals_into(mesh),
            mode => {
                use rayon::prelude::*;
                let grid = self.grid;
                let src = self.src;
                let chunk = super::bricks::NORMALS_CHUNK;
                let mut normals = vec![[0.0f32; 3]; out.positions.len()];
                normals
                    .par_chunks_mut(chunk)
                    .enumerate()
                    .for_each(|(c, normals)| {
                        let from = c * chunk;
                        let points = &out.positions[from..from + normals.len()];
                        if mode == NormalMode::Gradient && gradient_normals(src, points, normals) {
                            return;
                        }
                        for (k, n) in normals.iter_mut().enumerate() {
                            let i = from + k;
                            *n = vertex_normal::<R>(
                                src,
                                &grid,
                                out.keys[i],
                                out.ts[i],
                                out.positions[i],
                                mode,
                            )
                            .to_array();
                        }
                    });
                fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
                mesh.normals = normals;
            }
        }
        Ok(ExtractStats {
            cells: self.cells.iter().map(|&c| c as u64).product(),
            surface_cells,
            boundary_crossings: out.boundary_crossings,
            normals_seconds: t.elapsed().as_secs_f64(),
            ..Default::default()
        })
    }
}

/// The continuation driver's side of [`Emit`]: vertices found again by key in a hash map.
struct Out<'a, R> {
    map: KeyMap<u32>,
    grid: &'a Grid3,
    dims: [u64; 3],
    cell_at: [usize; 3],
    positions: Vec<Vec3>,
    keys: Vec<u64>,
    ts: Vec<f32>,
    tris: Vec<[u32; 3]>,
    boundary_crossings: u64,
    rule: std::marker::PhantomData<R>,
}

impl<R: Rule> Emit for Out<'_, R> {
    fn vertex(
        &mut self,
        kind: usize,
        anchor: [usize; 3],
        make: impl FnOnce() -> (f32, Vec3),
    ) -> u32 {
        let g = [0, 1, 2].map(|a| (self.cell_at[a] + anchor[a]) as u64);
        let key =
            (g[0] + self.dims[0] * (g[1] + self.dims[1] * g[2])) * R::KINDS as u64 + kind as u64;
        if let Some(&id) = self.map.get(&key) {
            return id;
        }
        let id = self.positions.len() as u32;
        let (t, p) = make();
        self.positions.push(world(self.grid, self.cell_at, p));
        self.keys.push(key);
        self.ts.push(t);
        self.map.insert(key, id);
        if on_outer_face::<R>(kind, g, self.dims) {
            self.boundary_crossings += 1;
        }
        id
    }

    fn added(&mut self, p: Vec3) -> u32 {
        let id = self.positions.len() as u32;
        self.positions.push(world(self.grid, self.cell_at, p));
        self.keys.push(u64::MAX);
        self.ts.push(0.0);
        id
    }

    fn position(&self, id: u32) -> Vec3 {
        self.positions[id as usize]
    }

    fn tri(&mut self, t: [u32; 3]) {
        self.tris.push(t);
    }

    fn boundary_crossing(&mut self) {
        self.boundary_crossings += 1;
    }
}

/// Runs the continuation driver with `rule` over `src`: seeds, then blocks of the bricks
/// `bricks` (the bricks the surface may cross, in brick order).
pub(super) fn run<R: Rule>(
    src: &dyn BrickSource,
    rule: &R,
    bricks: &[[u32; 3]],
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let t = std::time::Instant::now();
    let mut front = Front::new(src, opts);
    let mut seeds = Vec::new();
    src.seeds(&mut seeds);
    for &p in &seeds {
        front.seed(p)?;
    }
    // Without seeds (arrays, scans) every block the surface may cross is read.
    let blocks = front.seed_blocks(bricks, seeds.is_empty())?;
    let sample_seconds = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let mut stats = front.emit(rule, opts, mesh)?;
    stats.polygonize_seconds = t.elapsed().as_secs_f64() - stats.normals_seconds;
    stats.sample_seconds = sample_seconds;
    stats.evaluated = front.evaluated();
    stats.active_bricks = blocks;
    Ok(stats)
}
