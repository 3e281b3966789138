//! The brick driver: every rule's cells, brick by brick.
//!
//! The bricks the surface may cross ([`candidate_bricks`]) are filled in parallel, each
//! polygonised on its own by the rule with vertices shared by kind and anchor node, and the
//! bricks' vertices are then joined by one rule: a vertex belongs to the brick that holds its
//! anchor node (half-open bricks, the last along an axis also holding the grid's last node
//! plane), so seams between bricks are exact and the output does not depend on the number of
//! threads. A brick asks for a vertex another brick owns by its key; where the owner did not
//! make it (two bricks' rounding of a node on their common face may disagree) the asking
//! brick's own vertex stands in, shared by key.

use super::dense::{DenseError, Frame, Nodes};
use super::rule::{Cell, Emit, Rule};
use super::{ExtractError, ExtractOptions, ExtractStats, NormalMode};
use crate::grid::{CORNERS, Grid3, GridError, human_bytes};
use crate::mesh::Mesh;
use crate::sample::{BRICK, BRICK_NODES, BrickFill, BrickSource};
use glam::Vec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Runs `rule` over the bricks `candidates` of `src` (in brick order) and joins their meshes
/// into `mesh`.
pub(super) fn run<R: Rule>(
    src: &dyn BrickSource,
    rule: &R,
    candidates: &[[u32; 3]],
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let grid = *src.grid();
    let nb = brick_dims(&grid);
    let n = BRICK_NODES + R::REACH;
    let total = candidates.len() as u64;
    let done = AtomicU64::new(0);
    // Output size so far, to stop before the mesh outgrows the memory limit.
    let made_tris = AtomicU64::new(0);
    let made_verts = AtomicU64::new(0);
    let fill_ns = AtomicU64::new(0);
    let poly_ns = AtomicU64::new(0);
    let too_large = AtomicBool::new(false);
    let cancelled = || {
        too_large.load(Ordering::Relaxed)
            || opts
                .cancel
                .as_ref()
                .is_some_and(|c| c.load(Ordering::Relaxed))
    };
    let per_chunk: Vec<Vec<BrickMesh>> = candidates
        .par_chunks(16)
        .map_init(
            || Worker::new(rule),
            |w, chunk| {
                let mut out = Vec::new();
                if cancelled() {
                    return out;
                }
                for &b in chunk {
                    if let Some(bm) = brick_mesh(src, &grid, b, rule, w) {
                        let t = made_tris.fetch_add(bm.tris.len() as u64, Ordering::Relaxed);
                        let v = made_verts.fetch_add(bm.positions.len() as u64, Ordering::Relaxed);
                        // About 100 bytes per vertex and 24 per triangle while bricks are held.
                        if v > u32::MAX as u64 || (v * 100 + t * 24) > opts.memory_limit {
                            too_large.store(true, Ordering::Relaxed);
                        }
                        out.push(bm);
                    }
                }
                fill_ns.fetch_add(std::mem::take(&mut w.fill_ns), Ordering::Relaxed);
                poly_ns.fetch_add(std::mem::take(&mut w.poly_ns), Ordering::Relaxed);
                let d = done.fetch_add(chunk.len() as u64, Ordering::Relaxed) + chunk.len() as u64;
                if let Some(p) = &opts.progress {
                    p(d, total);
                }
                out
            },
        )
        .collect();
    if too_large.load(Ordering::Relaxed) {
        return Err(ExtractError::OutputTooLarge {
            triangles: made_tris.load(Ordering::Relaxed),
            limit: human_bytes(opts.memory_limit as f64),
        });
    }
    if cancelled() {
        return Err(ExtractError::Cancelled);
    }
    let bricks: Vec<BrickMesh> = per_chunk.into_iter().flatten().collect();
    let mut stats = ExtractStats {
        cells: grid.cells().iter().map(|&c| c as u64).product(),
        active_bricks: bricks.len() as u64,
        evaluated: bricks.len() as u64 * (n * n * n) as u64,
        surface_cells: bricks.iter().map(|b| b.surface_cells).sum(),
        boundary_crossings: bricks.iter().map(|b| b.boundary_crossings).sum(),
        ..Default::default()
    };
    stats.sample_seconds = fill_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    stats.polygonize_seconds = poly_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    let (merge_s, normals_s) = merge::<R>(&bricks, nb, &grid, src, opts, mesh)?;
    stats.merge_seconds = merge_s;
    stats.normals_seconds = normals_s;
    stats.active_bricks = bricks.len() as u64;
    Ok(stats)
}
pub(super) struct BrickMesh {
    brick: [u32; 3],
    positions: Vec<Vec3>,
    /// Global key (`anchor node * R::KINDS + kind`) per vertex, `u64::MAX` for added vertices.
    keys: Vec<u64>,
    /// Parameter along the kind's segment per vertex.
    ts: Vec<f32>,
    tris: Vec<[u32; 3]>,
    /// (key, local index) of the vertices this brick owns that lie on its lower faces, sorted.
    shared: Vec<(u64, u32)>,
    /// Per vertex: 0 when this brick owns it, else the brick that does, as the axes along
    /// which it is the next brick (bit `a`).
    owner: Vec<u8>,
    /// How many vertices this brick owns.
    owned: u32,
    surface_cells: u64,
    boundary_crossings: u64,
}

struct Worker<S> {
    fill_ns: u64,
    poly_ns: u64,
    nodes: Vec<f32>,
    slots: Vec<(u32, u32)>,
    stamp: u32,
    scratch: S,
}

impl<S> Worker<S> {
    fn new<R: Rule<Scratch = S>>(rule: &R) -> Self {
        let n = BRICK_NODES + R::REACH;
        Self {
            fill_ns: 0,
            poly_ns: 0,
            nodes: vec![0.0; n * n * n],
            slots: vec![(0, 0); BRICK_NODES * BRICK_NODES * BRICK_NODES * R::KINDS],
            stamp: 0,
            scratch: rule.scratch(),
        }
    }
}

pub(super) fn brick_dims(grid: &Grid3) -> [u32; 3] {
    grid.cells().map(|c| c.div_ceil(BRICK as u32))
}

pub(super) fn check_memory(grid: &Grid3, limit: u64) -> Result<(), GridError> {
    let nb = brick_dims(grid);
    let table = nb.iter().map(|&n| n as f64).product::<f64>() * 4.0;
    if table > limit as f64 || grid.node_count() > (1u64 << 62) {
        return Err(GridError::TooLarge {
            dims: grid.dims.map(|d| d as u64),
            needed: human_bytes(table.max(grid.node_count() as f64 * 4.0 / 512.0)),
            limit: human_bytes(limit as f64),
        });
    }
    Ok(())
}

/// The bricks the surface may cross, found by splitting the brick grid as an octree and
/// dropping every block that [`BrickSource::may_cross`] rules out, so that the work follows
/// the surface rather than the grid. The order is fixed (it does not depend on threads).
/// Also returns the blocks ruled out, as (first brick, size).
pub(super) fn candidate_bricks(src: &dyn BrickSource, nb: [u32; 3]) -> Candidates {
    let mut size = nb.iter().copied().max().unwrap_or(1).next_power_of_two();
    let mut level = vec![[0u32; 3]];
    let mut culled = Vec::new();
    while size > 1 {
        let half = size / 2;
        let next: Vec<([u32; 3], bool)> = level
            .par_iter()
            .flat_map_iter(|&o| {
                (0..8u32).filter_map(move |c| {
                    let b = [
                        o[0] + (c & 1) * half,
                        o[1] + ((c >> 1) & 1) * half,
                        o[2] + ((c >> 2) & 1) * half,
                    ];
                    let inside = (0..3).all(|a| b[a] < nb[a]);
                    inside.then(|| (b, half == 1 || src.may_cross(b, half)))
                })
            })
            .collect();
        culled.extend(next.iter().filter(|n| !n.1).map(|n| (n.0, half)));
        level = next.into_iter().filter(|n| n.1).map(|n| n.0).collect();
        size = half;
    }
    // Leaves in brick order (z, y, x).
    level.sort_unstable_by_key(|b| (b[2], b[1], b[0]));
    Candidates {
        bricks: level,
        culled,
    }
}

/// The bricks the surface may cross, and the blocks of bricks it cannot.
pub(super) struct Candidates {
    pub(super) bricks: Vec<[u32; 3]>,
    pub(super) culled: Vec<([u32; 3], u32)>,
}

fn brick_mesh<R: Rule>(
    src: &dyn BrickSource,
    grid: &Grid3,
    b: [u32; 3],
    rule: &R,
    w: &mut Worker<R::Scratch>,
) -> Option<BrickMesh> {
    let t0 = std::time::Instant::now();
    let fill = src.fill_nodes(b, BRICK_NODES + R::REACH, &mut w.nodes);
    let t1 = std::time::Instant::now();
    w.fill_ns += (t1 - t0).as_nanos() as u64;
    if fill == BrickFill::Skip {
        return None;
    }
    let out = brick_cells(src, grid, b, rule, w);
    w.poly_ns += t1.elapsed().as_nanos() as u64;
    out
}

/// The driver's side of [`Emit`] for one brick: the brick's vertices so far, found again by
/// their anchor node and kind through `slots` (stamped per brick).
struct BrickOut<'a, R> {
    bm: &'a mut BrickMesh,
    slots: &'a mut [(u32, u32)],
    stamp: u32,
    grid: &'a Grid3,
    /// The brick's first cell, and the grid's cells and nodes per axis.
    base: [usize; 3],
    cells: [usize; 3],
    dims: [u64; 3],
    /// The current cell, in the brick and in the grid.
    local: [usize; 3],
    cell_at: [usize; 3],
    rule: std::marker::PhantomData<R>,
}

impl<R: Rule> Emit for BrickOut<'_, R> {
    #[inline]
    fn vertex(
        &mut self,
        kind: usize,
        anchor: [usize; 3],
        make: impl FnOnce() -> (f32, Vec3),
    ) -> u32 {
        let n = BRICK_NODES;
        let ln = [0, 1, 2].map(|a| self.local[a] + anchor[a]);
        let slot = (ln[0] + n * (ln[1] + n * ln[2])) * R::KINDS + kind;
        if self.slots[slot].0 == self.stamp {
            return self.slots[slot].1;
        }
        let bm = &mut *self.bm;
        let idx = bm.positions.len() as u32;
        self.slots[slot] = (self.stamp, idx);
        let g = [0, 1, 2].map(|a| (self.base[a] + ln[a]) as u64);
        let dims = self.dims;
        let key = (g[0] + dims[0] * (g[1] + dims[1] * g[2])) * R::KINDS as u64 + kind as u64;
        let (t, p) = make();
        bm.positions.push(world(self.grid, self.cell_at, p));
        bm.keys.push(key);
        bm.ts.push(t);
        // Half-open bricks, except that the last brick along an axis also owns the grid's
        // last node plane.
        let owner = (0..3).fold(0u8, |m, a| {
            m | (((ln[a] == BRICK && self.base[a] + ln[a] != self.cells[a]) as u8) << a)
        });
        if on_outer_face::<R>(kind, g, dims) {
            bm.boundary_crossings += 1;
        }
        bm.owner.push(owner);
        if owner == 0 && ln.contains(&0) {
            bm.shared.push((key, idx));
        }
        idx
    }

    #[inline]
    fn added(&mut self, p: Vec3) -> u32 {
        let bm = &mut *self.bm;
        let idx = bm.positions.len() as u32;
        bm.positions.push(world(self.grid, self.cell_at, p));
        bm.keys.push(u64::MAX);
        bm.ts.push(0.0);
        bm.owner.push(0);
        idx
    }

    #[inline]
    fn position(&self, id: u32) -> Vec3 {
        self.bm.positions[id as usize]
    }

    #[inline]
    fn tri(&mut self, t: [u32; 3]) {
        self.bm.tris.push(t);
    }

    #[inline]
    fn boundary_crossing(&mut self) {
        self.bm.boundary_crossings += 1;
    }
}

fn brick_cells<R: Rule>(
    src: &dyn BrickSource,
    grid: &Grid3,
    b: [u32; 3],
    rule: &R,
    w: &mut Worker<R::Scratch>,
) -> Option<BrickMesh> {
    w.stamp = w.stamp.wrapping_add(1);
    if w.stamp == 0 {
        w.slots.iter_mut().for_each(|s| *s = (0, 0));
        w.stamp = 1;
    }
    let base = b.map(|v| v as usize * BRICK);
    let cells = grid.cells().map(|c| c as usize);
    let lim = [0, 1, 2].map(|a| (cells[a] - base[a]).min(BRICK));
    let dims = grid.dims.map(|d| d as u64);
    let mut bm = BrickMesh {
        brick: b,
        positions: Vec::new(),
        keys: Vec::new(),
        ts: Vec::new(),
        tris: Vec::new(),
        shared: Vec::new(),
        owner: Vec::new(),
        owned: 0,
        surface_cells: 0,
        boundary_crossings: 0,
    };
    // The filled nodes per axis.
    let n = BRICK_NODES + R::REACH;
    // Inside bits of each node row of the brick, so that cells on one side are skipped with
    // a few bit operations.
    let m = BRICK_NODES;
    let mut inside = [0u16; BRICK_NODES * BRICK_NODES];
    for (r, bits) in inside.iter_mut().enumerate() {
        let row = &w.nodes[(r % m + n * (r / m)) * n..][..m];
        *bits = row
            .iter()
            .enumerate()
            .fold(0u16, |m, (i, &v)| m | (((v < 0.0) as u16) << i));
    }
    let xmask = (1u16 << lim[0]) - 1;
    // The crossed cells of each cell row, counted first so that the brick's arrays are
    // allocated once at about their size (about one vertex and two triangles a cell).
    let mut actives = [0u16; BRICK * BRICK];
    let mut crossed = 0usize;
    let cell_rows = |y: usize, z: usize| {
        [
            inside[y + m * z],
            inside[y + 1 + m * z],
            inside[y + m * (z + 1)],
            inside[y + 1 + m * (z + 1)],
        ]
    };
    for z in 0..lim[2] {
        for y in 0..lim[1] {
            let rows = cell_rows(y, z);
            let any = rows[0] | rows[1] | rows[2] | rows[3];
            let all = rows[0] & rows[1] & rows[2] & rows[3];
            let active = (any | (any >> 1)) & !(all & (all >> 1)) & xmask;
            actives[y + BRICK * z] = active;
            crossed += active.count_ones() as usize;
        }
    }
    if crossed == 0 {
        return None;
    }
    let nv = crossed + crossed / 4 + 8;
    bm.positions.reserve(nv);
    bm.keys.reserve(nv);
    bm.ts.reserve(nv);
    bm.owner.reserve(nv);
    bm.tris.reserve(2 * crossed + 8);
    bm.shared.reserve(nv / 2);
    rule.brick(
        &super::rule::BrickNodes {
            src,
            grid,
            origin: base,
            nodes: &w.nodes[..n * n * n],
            n,
        },
        &mut w.scratch,
    );
    let mut out = BrickOut::<R> {
        bm: &mut bm,
        slots: &mut w.slots,
        stamp: w.stamp,
        grid,
        base,
        cells,
        dims,
        local: [0; 3],
        cell_at: [0; 3],
        rule: std::marker::PhantomData,
    };
    let nodes = &w.nodes[..];
    for z in 0..lim[2] {
        for y in 0..lim[1] {
            let rows = cell_rows(y, z);
            let mut active = actives[y + BRICK * z];
            while active != 0 {
                let x = active.trailing_zeros() as usize;
                active &= active - 1;
                let mut config = 0u8;
                for (c, o) in CORNERS.iter().enumerate() {
                    let bit = (rows[(o[1] + 2 * o[2]) as usize] >> (x + o[0] as usize)) & 1;
                    config |= (bit as u8) << c;
                }
                let at = x + n * (y + n * z);
                let v: [f32; 8] = std::array::from_fn(|c| {
                    let o = CORNERS[c];
                    nodes[at + o[0] as usize + n * (o[1] as usize + n * o[2] as usize)]
                });
                let cell_at = [base[0] + x, base[1] + y, base[2] + z];
                out.local = [x, y, z];
                out.cell_at = cell_at;
                let before = out.bm.tris.len();
                let cell = Cell {
                    v,
                    config,
                    at: cell_at,
                    grid,
                    src,
                    nodes,
                    base: at,
                    n,
                };
                rule.cell(&cell, &mut w.scratch, &mut out);
                if out.bm.tris.len() != before {
                    out.bm.surface_cells += 1;
                }
            }
        }
    }
    // Shared entries carry the vertex's rank among the brick's owned vertices.
    let mut rank = Vec::with_capacity(bm.owner.len());
    let mut r = 0u32;
    for &o in &bm.owner {
        rank.push(r);
        r += (o == 0) as u32;
    }
    bm.owned = r;
    for s in &mut bm.shared {
        s.1 = rank[s.1 as usize];
    }
    bm.shared.sort_unstable();
    (!bm.tris.is_empty()).then_some(bm)
}

/// Whether a vertex of `kind` anchored at grid node `g` lies on the grid's outer faces: its
/// segment stays in a first or last node plane (a kind anywhere in a cell never does).
pub(super) fn on_outer_face<R: Rule>(kind: usize, g: [u64; 3], dims: [u64; 3]) -> bool {
    R::segment(kind).is_some_and(|[s0, s1]| {
        (0..3).any(|a| {
            s0[a] == s1[a] && {
                let c = g[a] + s0[a] as u64;
                c == 0 || c + 1 == dims[a]
            }
        })
    })
}

/// World position of cell-local point `p` in the cell at node `c`, computed in f64 so that the
/// small offsets of tied crossings survive the rounding to f32.
pub(super) fn world(grid: &Grid3, c: [usize; 3], p: Vec3) -> Vec3 {
    let o = grid.origin.as_dvec3();
    let h = grid.spacing.as_dvec3();
    let i = glam::DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + p.as_dvec3();
    (o + i * h).as_vec3()
}

/// A brick's local-to-global vertex numbers, and its orphans as (key, local index).
type BrickMap = (Vec<u32>, Vec<(u64, u32)>);

fn merge<R: Rule>(
    bricks: &[BrickMesh],
    nb: [u32; 3],
    grid: &Grid3,
    src: &dyn BrickSource,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<(f64, f64), ExtractError> {
    let t_merge = std::time::Instant::now();
    let nbu = nb.map(|v| v as usize);
    let mut slot = vec![u32::MAX; nbu[0] * nbu[1] * nbu[2]];
    let mut offsets = Vec::with_capacity(bricks.len());
    let mut total = 0u64;
    for (i, b) in bricks.iter().enumerate() {
        let br = b.brick.map(|v| v as usize);
        slot[br[0] + nbu[0] * (br[1] + nbu[1] * br[2])] = i as u32;
        offsets.push(total);
        total += b.owned as u64;
    }
    if total > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(total));
    }
    // Each local vertex: owned (its rank in the brick) or found in its owner brick; else an
    // orphan (the owner did not make it: possible only where two bricks' rounding disagrees
    // about a node on their common face), numbered after all bricks' vertices, shared by key.
    const ORPHAN: u32 = u32::MAX;
    let mut maps: Vec<BrickMap> = bricks
        .par_iter()
        .zip(offsets.par_iter())
        .map(|(b, &off)| {
            let mut rank = off as u32;
            let mut map = Vec::with_capacity(b.keys.len());
            let mut orphans = Vec::new();
            for (i, (&key, &owner)) in b.keys.iter().zip(&b.owner).enumerate() {
                if owner == 0 {
                    map.push(rank);
                    rank += 1;
                    continue;
                }
                let ob = [0, 1, 2].map(|a| b.brick[a] as usize + ((owner >> a) & 1) as usize);
                let oi = slot[ob[0] + nbu[0] * (ob[1] + nbu[1] * ob[2])];
                let found = bricks.get(oi as usize).and_then(|o| {
                    o.shared
                        .binary_search_by_key(&key, |s| s.0)
                        .ok()
                        .map(|k| offsets[oi as usize] as u32 + o.shared[k].1)
                });
                map.push(found.unwrap_or(ORPHAN));
                if found.is_none() {
                    orphans.push((key, i as u32));
                }
            }
            (map, orphans)
        })
        .collect();
    // Orphans in (key, brick order): the first brick holding a key gives its position.
    let mut orphans: Vec<(u64, usize, usize)> = Vec::new();
    for (bi, (_, os)) in maps.iter().enumerate() {
        orphans.extend(os.iter().map(|&(k, li)| (k, bi, li as usize)));
    }
    orphans.sort_unstable();
    orphans.dedup_by_key(|o| o.0);
    let total_all = total + orphans.len() as u64;
    if total_all > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(total_all));
    }
    if !orphans.is_empty() {
        maps.par_iter_mut().for_each(|(map, os)| {
            for &(k, li) in os.iter() {
                let i = orphans.partition_point(|o| o.0 < k);
                map[li as usize] = (total + i as u64) as u32;
            }
        });
    }
    // Positions and triangles, each brick into its own parts (in place, not cleared first).
    let pos_sizes: Vec<usize> = bricks
        .iter()
        .map(|b| b.owned as usize)
        .chain([orphans.len()])
        .collect();
    let tri_sizes: Vec<usize> = bricks.iter().map(|b| b.tris.len()).collect();
    crate::mem::fill_in_parts(&mut mesh.positions, &pos_sizes, |mut pos_parts| {
        let mut orphan_part = pos_parts.pop().expect("the orphans' part");
        crate::mem::fill_in_parts(&mut mesh.triangles, &tri_sizes, |tri_parts| {
            bricks
                .par_iter()
                .zip(pos_parts)
                .zip(tri_parts)
                .zip(&maps)
                .for_each(|(((b, mut pos), mut tri), (map, _))| {
                    pos.prefault();
                    tri.prefault();
                    let owned = b.positions.iter().zip(&b.owner).filter(|(_, o)| **o == 0);
                    for (q, (p, _)) in owned.enumerate() {
                        pos.set(q, p.to_array());
                    }
                    tri.set_run(0, b.tris.len(), |q| b.tris[q].map(|r| map[r as usize]));
                });
        });
        for (q, &(_, bi, li)) in orphans.iter().enumerate() {
            orphan_part.set(q, bricks[bi].positions[li].to_array());
        }
    });
    drop(maps);
    let merge_s = t_merge.elapsed().as_secs_f64();
    let t_normals = std::time::Instant::now();
    // Normals.
    match opts.normals {
        NormalMode::None => mesh.normals.clear(),
        NormalMode::Faces => crate::mesh::face_normals_into(mesh),
        mode => {
            let mut normals = std::mem::take(&mut mesh.normals);
            normals.clear();
            normals.reserve_exact(mesh.positions.len());
            crate::mem::advise_huge_pages(normals.spare_capacity_mut());
            let per: Vec<Vec<[f32; 3]>> = bricks
                .par_iter()
                .map(|b| {
                    let owned = (0..b.keys.len()).filter(|&i| b.owner[i] == 0);
                    if mode == NormalMode::Gradient {
                        let points: Vec<Vec3> = owned.clone().map(|i| b.positions[i]).collect();
                        let mut out = vec![[0.0; 3]; points.len()];
                        if gradient_normals(src, &points, &mut out) {
                            return out;
                        }
                    }
                    owned
                        .map(|i| {
                            vertex_normal::<R>(src, grid, b.keys[i], b.ts[i], b.positions[i], mode)
                                .to_array()
                        })
                        .collect()
                })
                .collect();
            per.into_iter().for_each(|v| normals.extend(v));
            for &(_, bi, li) in &orphans {
                let b = &bricks[bi];
                let n = vertex_normal::<R>(src, grid, b.keys[li], b.ts[li], b.positions[li], mode);
                normals.push(n.to_array());
            }
            fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
            mesh.normals = normals;
        }
    }
    Ok((merge_s, t_normals.elapsed().as_secs_f64()))
}

/// Vertices per task when normals are taken from gradients in bulk.
pub(super) const NORMALS_CHUNK: usize = 4096;

/// The source's unit gradients at `points` (zero where the gradient vanishes), in one bulk
/// call ([`BrickSource::gradients`]: the numbers of one call per point); `false`, and
/// nothing written, where the source has no gradient.
pub(super) fn gradient_normals(
    src: &dyn BrickSource,
    points: &[Vec3],
    out: &mut [[f32; 3]],
) -> bool {
    let mut g = vec![Vec3::ZERO; points.len()];
    if !src.gradients(points, &mut g) {
        return false;
    }
    for (o, g) in out.iter_mut().zip(&g) {
        *o = g.normalize_or_zero().to_array();
    }
    true
}

/// Replaces zero normals (added vertices, vanishing gradients) by area-weighted face normals.
pub(super) fn fill_zero_normals(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    normals: &mut [[f32; 3]],
) {
    if !normals.iter().any(|n| n == &[0.0; 3]) {
        return;
    }
    let mut acc = vec![Vec3::ZERO; normals.len()];
    crate::mem::advise_huge_pages(&mut acc);
    for t in triangles {
        if t.iter().any(|&v| normals[v as usize] == [0.0; 3]) {
            let [a, b, c] = t.map(|v| Vec3::from(positions[v as usize]));
            let n = (b - a).cross(c - a);
            for &v in t {
                acc[v as usize] += n;
            }
        }
    }
    for (n, a) in normals.iter_mut().zip(acc) {
        if n == &[0.0; 3] {
            *n = a.try_normalize().unwrap_or(Vec3::Z).to_array();
        }
    }
}

/// The normal of the vertex keyed `key` (`u64::MAX`: added by a cell), at parameter `t` of its
/// kind's segment and world position `p`: the source's gradient, or the grid's central
/// differences interpolated along the segment (for a kind anywhere in a cell, at `p`).
pub(super) fn vertex_normal<R: Rule>(
    src: &dyn BrickSource,
    grid: &Grid3,
    key: u64,
    t: f32,
    p: Vec3,
    mode: NormalMode,
) -> Vec3 {
    if mode == NormalMode::Gradient {
        if let Some(g) = src.gradient(p) {
            return g.normalize_or_zero();
        }
    }
    let dims = grid.dims.map(|d| d as u64);
    // Central differences of the grid's values at node `p`.
    let cd = |p: [i64; 3]| {
        let mut v = Vec3::ZERO;
        for a in 0..3 {
            let mut hi = p;
            let mut lo = p;
            hi[a] += 1;
            lo[a] -= 1;
            v[a] = (src.node(hi[0], hi[1], hi[2]) - src.node(lo[0], lo[1], lo[2]))
                / (2.0 * grid.spacing[a]);
        }
        v
    };
    if key == u64::MAX {
        // An added vertex: the faces around it give its normal.
        return Vec3::ZERO;
    }
    let Some([s0, s1]) = R::segment((key % R::KINDS as u64) as usize) else {
        return grid_gradient(src, grid, p).normalize_or_zero();
    };
    let node = key / R::KINDS as u64;
    let g = [
        node % dims[0],
        (node / dims[0]) % dims[1],
        node / (dims[0] * dims[1]),
    ]
    .map(|c| c as i64);
    let at = |s: [u8; 3]| [0, 1, 2].map(|a| g[a] + s[a] as i64);
    (cd(at(s0)) * (1.0 - t) + cd(at(s1)) * t).normalize_or_zero()
}

/// A dense input's nodes (a scan in its stored type, an array), served brick by brick on
/// the grid of node indices: the rows of [`Nodes`] are the one way any dense input is read.
struct NodesSource<'a, N: Nodes> {
    nodes: &'a N,
    grid: Grid3,
    /// Set when a value cannot be meshed (not finite, or beyond what 32-bit floats hold).
    bad: AtomicBool,
}

impl<N: Nodes> BrickSource for NodesSource<'_, N> {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        self.fill_nodes(b, BRICK_NODES, out)
    }

    fn fill_nodes(&self, b: [u32; 3], n: usize, out: &mut [f32]) -> BrickFill {
        let d = self.nodes.dims();
        let base = [0, 1, 2].map(|a| b[a] as usize * BRICK);
        let mut bad = false;
        for z in 0..n {
            let k = (base[2] + z).min(d[2] - 1);
            for y in 0..n {
                let j = (base[1] + y).min(d[1] - 1);
                let rel = self.nodes.row_rel(j, k);
                let o = (y + n * z) * n;
                for x in 0..n {
                    let v = rel((base[0] + x).min(d[0] - 1));
                    bad |= v.is_nan() || v.abs() > f32::MAX / 4.0;
                    out[o + x] = v;
                }
            }
        }
        if bad {
            self.bad.store(true, Ordering::Relaxed);
            return BrickFill::Skip;
        }
        BrickFill::classify(&out[..n * n * n])
    }

    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        let d = self.nodes.dims();
        let c = |v: i64, a: usize| v.clamp(0, d[a] as i64 - 1) as usize;
        self.nodes.rel(c(i, 0), c(j, 1), c(k, 2))
    }

    fn fill_at(&self, lo: [u32; 3], n: usize, out: &mut [f32]) {
        let d = self.nodes.dims();
        let mut bad = false;
        for z in 0..n {
            let k = (lo[2] as usize + z).min(d[2] - 1);
            for y in 0..n {
                let j = (lo[1] as usize + y).min(d[1] - 1);
                let rel = self.nodes.row_rel(j, k);
                for x in 0..n {
                    let v = rel((lo[0] as usize + x).min(d[0] - 1));
                    bad |= v.is_nan() || v.abs() > f32::MAX / 4.0;
                    out[x + n * (y + n * z)] = v;
                }
            }
        }
        if bad {
            self.bad.store(true, Ordering::Relaxed);
        }
    }
}

/// Runs `opts.method`'s rule over `nodes` brick by brick, placed by `frame` (normals by the
/// inverse transpose; a mirrored frame has its triangles turned so that they stay outward).
pub(super) fn extract_nodes<N: Nodes>(
    nodes: &N,
    frame: &Frame,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, DenseError> {
    let dims = nodes.dims();
    if dims.iter().any(|&d| d < 2 || d > Grid3::MAX_DIM as usize) {
        return Err(ExtractError::Input(format!(
            "a grid needs 2 to {} nodes per axis, found {dims:?}",
            Grid3::MAX_DIM
        ))
        .into());
    }
    let src = NodesSource {
        nodes,
        grid: Grid3 {
            origin: Vec3::ZERO,
            spacing: Vec3::ONE,
            dims: dims.map(|d| d as u32),
        },
        bad: AtomicBool::new(false),
    };
    check_memory(&src.grid, opts.memory_limit).map_err(ExtractError::from)?;
    let candidates = candidate_bricks(&src, brick_dims(&src.grid)).bricks;
    let stats = super::run_rule(&src, &candidates, opts, mesh)?;
    if src.bad.load(Ordering::Relaxed) {
        return Err(DenseError::BadValue);
    }
    let t = std::time::Instant::now();
    let normal_map = frame.axes.inverse().transpose();
    mesh.positions
        .par_iter_mut()
        .for_each(|p| *p = frame.world(Vec3::from(*p).as_dvec3()));
    mesh.normals.par_iter_mut().for_each(|n| {
        *n = (normal_map * Vec3::from(*n).as_dvec3())
            .normalize_or_zero()
            .as_vec3()
            .to_array()
    });
    if frame.axes.determinant() < 0.0 {
        mesh.triangles.par_iter_mut().for_each(|t| t.swap(1, 2));
    }
    let mut stats = stats;
    stats.normals_seconds += t.elapsed().as_secs_f64();
    Ok(stats)
}

/// The grid's central differences at the corners of the cell holding world point `p`,
/// interpolated trilinearly at `p`.
pub(super) fn grid_gradient(src: &dyn BrickSource, grid: &Grid3, p: Vec3) -> Vec3 {
    let dims = grid.dims.map(|d| d as i64);
    let cd = |n: [i64; 3]| {
        let mut v = Vec3::ZERO;
        for a in 0..3 {
            let (mut hi, mut lo) = (n, n);
            hi[a] += 1;
            lo[a] -= 1;
            v[a] = (src.node(hi[0], hi[1], hi[2]) - src.node(lo[0], lo[1], lo[2]))
                / (2.0 * grid.spacing[a]);
        }
        v
    };
    let q = (p - grid.origin) / grid.spacing;
    let c = [0, 1, 2].map(|a| (q[a].floor() as i64).clamp(0, dims[a] - 2));
    let f = [0, 1, 2].map(|a| (q[a] - c[a] as f32).clamp(0.0, 1.0));
    let mut g = Vec3::ZERO;
    for o in CORNERS {
        let w = (0..3)
            .map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] })
            .product::<f32>();
        g += cd([c[0] + o[0] as i64, c[1] + o[1] as i64, c[2] + o[2] as i64]) * w;
    }
    g
}

/// Sets `mesh`'s normals as `mode` asks, at its vertices' positions: the source's gradient,
/// else the grid's ([`grid_gradient`]); faces where both vanish.
pub(super) fn normals_at_positions(src: &dyn BrickSource, mode: NormalMode, mesh: &mut Mesh) {
    let grid = *src.grid();
    match mode {
        NormalMode::None => mesh.normals.clear(),
        NormalMode::Faces => crate::mesh::face_normals_into(mesh),
        mode => {
            let mut normals = vec![[0.0f32; 3]; mesh.positions.len()];
            normals
                .par_chunks_mut(NORMALS_CHUNK)
                .zip(mesh.positions.par_chunks(NORMALS_CHUNK))
                .for_each(|(out, positions)| {
                    let points: Vec<Vec3> = positions.iter().map(|&p| Vec3::from(p)).collect();
                    if mode == NormalMode::Gradient && gradient_normals(src, &points, out) {
                        return;
                    }
                    for (o, &p) in out.iter_mut().zip(&points) {
                        let g = match (mode, src.gradient(p)) {
                            (NormalMode::Gradient, Some(g)) => g,
                            _ => grid_gradient(src, &grid, p),
                        };
                        *o = g.normalize_or_zero().to_array();
                    }
                });
            fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
            mesh.normals = normals;
        }
    }
}

/// Regularised marching tetrahedra's second step, on the marching tetrahedra mesh in
/// `mesh`: every vertex lies on a segment between two grid nodes and joins the cluster of
/// the nearer node (its position rounded to the grid); each cluster is merged as far as the
/// topology allows ([`crate::mesh::decimate::cluster_vertices`]). Normals as `opts` asks,
/// at the merged vertices. Returns the seconds it took.
pub(super) fn regularise(src: &dyn BrickSource, opts: &ExtractOptions, mesh: &mut Mesh) -> f64 {
    let t = std::time::Instant::now();
    let grid = *src.grid();
    let d = grid.dims.map(|x| x as u64);
    let ids: Vec<u64> = mesh
        .positions
        .iter()
        .map(|&p| {
            let q = (Vec3::from(p) - grid.origin) / grid.spacing;
            let n = [0, 1, 2].map(|a| (q[a].round().max(0.0) as u64).min(d[a] - 1));
            n[0] + d[0] * (n[1] + d[1] * n[2])
        })
        .collect();
    mesh.normals.clear();
    let mut merged = crate::mesh::decimate::cluster_vertices(mesh, &ids);
    normals_at_positions(src, opts.normals, &mut merged);
    *mesh = merged;
    t.elapsed().as_secs_f64()
}
