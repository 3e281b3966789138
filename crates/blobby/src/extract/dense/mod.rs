//! Extraction from dense node arrays, in passes over rows of nodes, in the manner of Flying
//! Edges (Schroeder, Maynard and Geveci, 2015), the slabs taken in one part per thread (runs
//! of slabs of about equal work, by a sampled estimate):
//!
//! 1. **Count** (more than one part): the slabs of every part but the last, in parallel.
//!    Every node row becomes a bit set (bit `i` set when node `i` is inside), read straight
//!    from the source's own storage, kept for pass 2; from the bits, each slab's edge
//!    vertices and its cells' triangles are counted. Prefix sums give every part its first
//!    vertex and first triangle: its windows of the mesh's arrays, sized once, exactly (the
//!    last part's open, with room for what the estimate expects; what does not fit is
//!    appended after).
//! 2. **Write**, every part in parallel, slab after slab, in one pass: the bits of each node
//!    row (kept, or classified now), the vertex of each crossed edge placed while its samples
//!    are in cache, straight into the part's window, and the triangles of each cell row once
//!    its four node rows are classified (the slab's last cell layer once its vertices are all
//!    placed). A cell finds the vertex of each of its edges by rank (its row's run start plus
//!    the popcount of the crossed edges before it in the row): no map from edges to
//!    vertices, no merge, no locks. Added vertices (Marching Cubes 33's interior points)
//!    follow every edge vertex, part after part; their triangle corners are numbered once
//!    the edge vertices are counted.
//!
//! Cells use the same rule as everywhere else ([`super::cell`]): the triangulations that the
//! faces alone decide are cached by sign configuration and face decisions; the rest (interior
//! tests) are derived in full. Work is split into slabs of [`SLAB`] node layers, a number that
//! does not depend on the threads, and written in slab order: the output is the same bytes with
//! one thread or many.

use super::{ExtractError, ExtractOptions, ExtractStats, Method, NormalMode};
use crate::extract::cell::{CellPolygons, CellRule, centre};
use crate::grid::{EDGES, Grid3, GridError, human_bytes};
use crate::mem::Mapped;
use crate::mem::Window;
use crate::mesh::Mesh;
use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;
use std::cell::RefCell;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

mod classify;
mod count;
mod emit;
mod place;

pub(crate) use classify::*;
pub(crate) use count::EDGE_STREAM;
use count::*;
use emit::*;
pub(crate) use place::*;

/// Node layers per slab, the unit of parallel work.
const SLAB: usize = 8;

/// A dense grid of node values, relative to the iso level (negative inside).
pub(crate) trait Nodes: Sync {
    /// Nodes per axis.
    fn dims(&self) -> [usize; 3];
    /// Writes the inside bits of node row `(j, k)` into `out` (`dims[0].div_ceil(64)` words,
    /// bits past the row's end clear); false when a value cannot be meshed (not finite, or
    /// beyond what 32-bit floats hold).
    fn classify(&self, j: usize, k: usize, out: &mut [u64]) -> bool;
    /// Asks the cache for what [`Nodes::classify`] of row `(j, k)` would ask for ahead, where
    /// the row's bits are known without it.
    #[inline]
    fn prefetch(&self, j: usize, k: usize) {
        let _ = (j, k);
    }
    /// The value of node `(i, j, k)` (inside the grid), relative to the level. Its sign must
    /// agree with [`Nodes::classify`]: negative exactly where the bit is set.
    fn rel(&self, i: usize, j: usize, k: usize) -> f32;
    /// [`Nodes::rel`] along node row `(j, k)`, as a function of `i`: the row is found once.
    #[inline]
    fn row_rel(&self, j: usize, k: usize) -> impl Fn(usize) -> f32 + '_ {
        move |i| self.rel(i, j, k)
    }
}

/// Why [`extract_nodes_into`] stopped.
pub(crate) enum DenseError {
    /// An extraction error.
    Extract(ExtractError),
    /// [`Nodes::classify`] found a value that cannot be meshed.
    BadValue,
}

impl From<ExtractError> for DenseError {
    fn from(e: ExtractError) -> Self {
        DenseError::Extract(e)
    }
}

/// Extracts the zero set of `nodes`, placed by `frame` (a mirrored frame keeps triangles
/// outward; normals are transformed by the inverse transpose), into `mesh`, whose arrays are
/// replaced (their memory used again where large enough); after an error its contents are
/// unspecified. The slabs are taken in as many parts as there are threads.
pub(crate) fn extract_nodes_into<N: Nodes>(
    nodes: &N,
    frame: &Frame,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, DenseError> {
    if !matches!(opts.method, Method::Mc33 | Method::Classic) {
        // Rules other than marching cubes' run on the brick driver.
        return super::bricks::extract_nodes(nodes, frame, opts, mesh);
    }
    let threads = rayon::current_num_threads().max(1);
    extract_in_parts(nodes, frame, opts, mesh, threads, ROOM)
}

/// The last part's room: this many times the edge vertices the estimate expects of it (and
/// twice as many triangles). Room past what is written costs no memory: its pages are never
/// touched.
const ROOM: f64 = 1.25;

/// A node row's share of a slab's work, counted in edge vertices, for splitting slabs into
/// parts of equal work (measured on the gyroid: about 90 ns a row of 256 nodes against 25 ns
/// a vertex with its cells).
const ROW_WORK: f64 = 4.0;

/// [`extract_nodes_into`] with the slabs in `parts` parts (at most one per slab), the last
/// with room for `room` times the edge vertices the estimate expects of it.
fn extract_in_parts<N: Nodes>(
    nodes: &N,
    frame: &Frame,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
    parts: usize,
    room: f64,
) -> Result<ExtractStats, DenseError> {
    let [nx, ny, nz] = nodes.dims();
    let words = nx.div_ceil(64);
    let nslabs = nz.div_ceil(SLAB);
    let parts = parts.clamp(1, nslabs);
    check_bookkeeping(nodes.dims(), parts, opts)?;
    let normal_map = frame.axes.inverse().transpose();
    let with_normals = matches!(opts.normals, NormalMode::Gradient | NormalMode::Grid);
    let full_last = if nx % 64 == 0 {
        u64::MAX
    } else {
        (1u64 << (nx % 64)) - 1
    };
    let zeros = vec![0u64; words];
    let mut ones = vec![u64::MAX; words];
    ones[words - 1] = full_last;
    let sh = Shared {
        nodes,
        place: Placer {
            nodes,
            frame,
            normals: with_normals.then_some(&normal_map),
        },
        opts,
        rule: match opts.method {
            Method::Mc33 => CellRule::Mc33,
            Method::Classic => CellRule::Classic,
            m => unreachable!("the row passes run marching cubes, not {}", m.name()),
        },
        flip: frame.axes.determinant() < 0.0,
        uniform: [&zeros, &ones],
        found: AtomicU64::new(0),
        too_large: AtomicBool::new(false),
        bad: AtomicBool::new(false),
        done: AtomicU64::new(0),
        steps: AtomicU64::new(nslabs as u64),
        write_ns: AtomicU64::new(0),
    };

    // The parts: runs of slabs of about equal work by the estimate (the rows, and the edge
    // vertices sampled).
    let samples = if parts > 1 { 1024 } else { 512 };
    let Some(slab_vertices) = estimate_slab_vertices(nodes, words, samples) else {
        return Err(DenseError::BadValue);
    };
    let work: Vec<f64> = (0..nslabs)
        .map(|s| ((s * SLAB + SLAB).min(nz) - s * SLAB) as f64 * ny as f64 * ROW_WORK)
        .zip(&slab_vertices)
        .map(|(rows, v)| rows + v)
        .collect();
    let bounds = split_work(&work, parts);
    let counted = bounds[parts - 1];

    let (counts, kept, count_ns) = count_pass(&sh, counted)?;
    let sizes = PartSizes::of(&counts, &bounds, with_normals, opts.memory_limit as f64)?;
    let expected: f64 = slab_vertices[counted..].iter().sum::<f64>() * room;
    let outs = write_pass(&sh, mesh, &bounds, &sizes, expected, &kept)?;
    append_added_vertices(mesh, &outs, &sizes)?;
    let t_normals = Instant::now();
    match opts.normals {
        NormalMode::None => {}
        NormalMode::Faces => crate::mesh::face_normals_into(mesh),
        _ => {
            // The added vertices' normals, from the faces around them.
            mesh.normals.resize(mesh.positions.len(), [0.0; 3]);
            super::fill_zero_normals(&mesh.positions, &mesh.triangles, &mut mesh.normals);
        }
    }
    Ok(ExtractStats {
        cells: ((nx - 1) * (ny - 1) * (nz - 1)) as u64,
        active_bricks: 0,
        evaluated: (nx * ny * nz) as u64,
        surface_cells: outs.iter().map(|o| o.cells).sum(),
        sample_seconds: 0.0,
        polygonize_seconds: 0.0,
        count_seconds: count_ns as f64 * 1e-9,
        write_seconds: sh.write_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        merge_seconds: 0.0,
        normals_seconds: t_normals.elapsed().as_secs_f64(),
        row_passes: true,
        boundary_crossings: outs.iter().map(|o| o.boundary).sum(),
        blobs: Default::default(),
        refined: 0,
    })
}

/// Refuses a grid whose bookkeeping would pass the memory limit: a slab's bits (and the next
/// slab's first layer), row states, offsets and starts, for each part, and the bits the
/// counting pass keeps, before anything is allocated.
fn check_bookkeeping(
    dims: [usize; 3],
    parts: usize,
    opts: &ExtractOptions,
) -> Result<(), DenseError> {
    let [nx, ny, nz] = dims;
    let words = nx.div_ceil(64) as f64;
    let book = (parts * (ny * SLAB + ny) + ny * nz) as f64 * (words * 8.0 + 17.0);
    if book > opts.memory_limit as f64 {
        return Err(ExtractError::Grid(GridError::TooLarge {
            dims: dims.map(|d| d as u64),
            needed: human_bytes(book),
            limit: human_bytes(opts.memory_limit as f64),
        })
        .into());
    }
    Ok(())
}

/// Pass 1: the slabs before `counted` (those of every part but the last) counted (edge
/// vertices, triangles), in parallel, so that every part but the first knows its first
/// vertex and triangle; their bits kept for pass 2. Also returns the time it took, summed
/// over threads, in nanoseconds.
fn count_pass<N: Nodes>(
    sh: &Shared<'_, N>,
    counted: usize,
) -> Result<(Vec<SlabCount>, Vec<SlabBits>, u64), DenseError> {
    let count_ns = AtomicU64::new(0);
    sh.steps.fetch_add(counted as u64, Ordering::Relaxed);
    let counts: Option<Vec<(SlabCount, SlabBits)>> = (0..counted)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(bits, states), s| {
                if sh.cancelled() {
                    return Some(Default::default());
                }
                let t0 = Instant::now();
                let c = count_slab(sh, s, bits, states);
                count_ns.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
                sh.step();
                c
            },
        )
        .collect();
    let Some(counts) = counts else {
        return Err(DenseError::BadValue);
    };
    let (counts, kept): (Vec<SlabCount>, Vec<SlabBits>) = counts.into_iter().unzip();
    if sh.cancelled() {
        return Err(ExtractError::Cancelled.into());
    }
    Ok((counts, kept, count_ns.into_inner()))
}

/// The sizes of the parts' windows of the mesh's arrays, from the counting pass.
struct PartSizes {
    /// Edge vertices, normals (none without normals) and triangles, per part but the last.
    vertices: Vec<usize>,
    normals: Vec<usize>,
    triangles: Vec<usize>,
    /// Bytes of a vertex (with its normal, if any), and the memory limit.
    per_vertex: f64,
    limit: f64,
}

impl PartSizes {
    /// The sizes, checked against the vertex numbers' range and the memory limit.
    fn of(
        counts: &[SlabCount],
        bounds: &[usize],
        with_normals: bool,
        limit: f64,
    ) -> Result<PartSizes, DenseError> {
        let parts = bounds.len() - 1;
        let per_part = |f: fn(&SlabCount) -> u64| -> Vec<usize> {
            bounds[..parts]
                .windows(2)
                .map(|b| counts[b[0]..b[1]].iter().map(|c| f(c) as usize).sum())
                .collect()
        };
        let vertices = per_part(|c| c.rows_vertices);
        let triangles = per_part(|c| c.tris);
        let (exact_v, exact_t) = (
            vertices.iter().sum::<usize>(),
            triangles.iter().sum::<usize>(),
        );
        let counted_extra: u64 = counts.iter().map(|c| c.extra).sum();
        if exact_v as u64 + counted_extra > u32::MAX as u64 {
            return Err(ExtractError::TooManyVertices(exact_v as u64 + counted_extra).into());
        }
        let per_vertex = if with_normals { 24.0 } else { 12.0 };
        if (exact_v as f64 + counted_extra as f64) * per_vertex + exact_t as f64 * 12.0 > limit {
            return Err(ExtractError::OutputTooLarge {
                triangles: exact_t as u64,
                limit: human_bytes(limit),
            }
            .into());
        }
        let normals = if with_normals {
            vertices.clone()
        } else {
            vec![0; vertices.len()]
        };
        Ok(PartSizes {
            vertices,
            normals,
            triangles,
            per_vertex,
            limit,
        })
    }
}

/// Pass 2: every part (`bounds`: where each starts) written, in parallel, slab after slab,
/// in one pass over its samples ([`fused_part`]), into windows of `mesh`'s arrays of
/// `sizes`, the last part's with room for `expected` edge vertices.
///
/// (Growing by doubling would move the mesh's arrays again and again, into memory never
/// touched.) Where the room cannot be had or the estimate falls short, the last part's
/// excess is appended after.
fn write_pass<N: Nodes>(
    sh: &Shared<'_, N>,
    mesh: &mut Mesh,
    bounds: &[usize],
    sizes: &PartSizes,
    expected: f64,
    kept: &[SlabBits],
) -> Result<Vec<PartOut>, DenseError> {
    let with_normals = sh.place.normals.is_some();
    let mapped = [
        Mapped::of(&mesh.positions),
        Mapped::of(&mesh.normals),
        Mapped::of(&mesh.triangles),
    ];
    mesh.positions.clear();
    mesh.normals.clear();
    mesh.triangles.clear();
    let fit = |n: f64, size: f64| n.min(sizes.limit / size) as usize;
    let room_v = fit(expected, sizes.per_vertex);
    let exact_v = sizes.vertices.iter().sum::<usize>();
    let exact_t = sizes.triangles.iter().sum::<usize>();
    let _ = mesh.positions.try_reserve_exact(exact_v + room_v);
    if with_normals {
        let _ = mesh.normals.try_reserve_exact(exact_v + room_v);
    }
    let _ = mesh
        .triangles
        .try_reserve_exact(exact_t + fit(2.0 * expected, 12.0));
    let ranges: Vec<std::ops::Range<usize>> = bounds.windows(2).map(|b| b[0]..b[1]).collect();
    let (((outs, nrm_exact), tri_exact), pos_exact) =
        crate::mem::fill_windows(&mut mesh.positions, mapped[0], &sizes.vertices, |pos| {
            crate::mem::fill_windows(&mut mesh.normals, mapped[1], &sizes.normals, |nrm| {
                crate::mem::fill_windows(&mut mesh.triangles, mapped[2], &sizes.triangles, |tris| {
                    ranges
                        .into_par_iter()
                        .zip(pos)
                        .zip(nrm)
                        .zip(tris)
                        .map(|(((slabs, pos), nrm), tris)| {
                            let mut v = PartVertices {
                                pos,
                                nrm,
                                tris,
                                normals: with_normals,
                                xpos: Vec::new(),
                                fix: Vec::new(),
                            };
                            let (cells, boundary) = fused_part(sh, slabs, kept, &mut v);
                            PartOut {
                                xpos: v.xpos,
                                fix: v.fix,
                                cells,
                                boundary,
                            }
                        })
                        .collect::<Vec<PartOut>>()
                })
            })
        });
    if sh.bad.load(Ordering::Relaxed) {
        return Err(DenseError::BadValue);
    }
    if sh.too_large.load(Ordering::Relaxed) {
        return Err(ExtractError::OutputTooLarge {
            // Every vertex is in a triangle: at least a third as many triangles.
            triangles: sh.found.load(Ordering::Relaxed) / 3,
            limit: human_bytes(sizes.limit),
        }
        .into());
    }
    if sh.cancelled() {
        return Err(ExtractError::Cancelled.into());
    }
    if !(pos_exact && nrm_exact && tri_exact) {
        return Err(ExtractError::Input(
            "internal error: the counting pass and the writing pass disagree".into(),
        )
        .into());
    }
    Ok(outs)
}

/// The added vertices after the edge vertices, part after part, and their triangles'
/// corners numbered.
fn append_added_vertices(
    mesh: &mut Mesh,
    outs: &[PartOut],
    sizes: &PartSizes,
) -> Result<(), DenseError> {
    let edge_vertices = mesh.positions.len();
    let extra_vertices: usize = outs.iter().map(|o| o.xpos.len()).sum();
    let vertices = (edge_vertices + extra_vertices) as u64;
    if vertices > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(vertices).into());
    }
    let triangles = mesh.triangles.len() as u64;
    if vertices as f64 * sizes.per_vertex + triangles as f64 * 12.0 > sizes.limit {
        return Err(ExtractError::OutputTooLarge {
            triangles,
            limit: human_bytes(sizes.limit),
        }
        .into());
    }
    let mut xbase = edge_vertices as u32;
    for o in outs {
        for &f in &o.fix {
            mesh.triangles[f / 3][f % 3] += xbase;
        }
        xbase += o.xpos.len() as u32;
        mesh.positions.extend_from_slice(&o.xpos);
    }
    Ok(())
}

/// Where a node row is in its part's slab: row `(j, k)`, the slab's layers `k0..k1`, its
/// index `r` in the slab, its state, and the slab's first vertex.
#[derive(Clone, Copy)]
struct RowAt {
    j: usize,
    k: usize,
    k0: usize,
    k1: usize,
    r: usize,
    state: u8,
    first: usize,
}

/// Places the vertices of the crossed edges that node row `at` (bits `cur`) completes: its
/// x edges, the y edges of the row before, the z edges of the row one layer back (the slab's
/// rows so far in `st`, `off` and `mixed`), and records where each run starts in `start`.
/// Returns how many of them lie on the grid's outer faces.
#[inline(always)]
fn place_row_edges<N: Nodes>(
    sh: &Shared<'_, N>,
    v: &mut PartVertices<'_>,
    (st, off, mixed): (&[u8], &[u32], &[u64]),
    start: &mut [[u32; 3]],
    cur: &[u64],
    at: RowAt,
) -> u64 {
    let RowAt {
        j,
        k,
        k0,
        k1,
        r,
        state: cs,
        first: before,
    } = at;
    let (nodes, place) = (sh.nodes, &sh.place);
    let [nx, ny, nz] = nodes.dims();
    let words = nx.div_ceil(64);
    let stored = |rr| slab_row(st, off, mixed, sh.uniform, rr);
    let mut boundary = 0;
    // Vertices on the grid's outer faces: all those of a row lying on one
    // (seen across the edges' axis), else those on edges at the row's two
    // ends (none for x edges).
    let on_j = j == 0 || j + 1 == ny;
    let on_k = k == 0 || k + 1 == nz;
    let here_at = |v: &PartVertices| (v.pos.end() - before) as u32;
    if k < k1 {
        // x edges of this row.
        let here = nodes.row_rel(j, k);
        start[r][0] = here_at(v);
        if cs == 2 {
            for_each_bit(
                words,
                |w| x_edge_word(cur, w, nx),
                |i| {
                    let t = param(here(i), here(i + 1));
                    place.push::<0>(v, i, j, k, t);
                },
            );
            if on_j || on_k {
                boundary += (here_at(v) - start[r][0]) as u64;
            }
        }
        // y edges of the row before.
        if j > 0 {
            start[r - 1][1] = here_at(v);
            if cs == 2 || st[r - 1] != cs {
                let back = nodes.row_rel(j - 1, k);
                let lower = stored(r - 1);
                place.push_between::<1>(v, lower, cur, j - 1, k, back, &here);
                boundary += if on_k {
                    (here_at(v) - start[r - 1][1]) as u64
                } else {
                    ends_crossed(lower, cur, nx)
                };
            }
        }
    }
    // z edges of the row one layer back.
    if k > k0 {
        let rb = r - ny;
        start[rb][2] = here_at(v);
        if cs == 2 || st[rb] != cs {
            let (back, here) = (nodes.row_rel(j, k - 1), nodes.row_rel(j, k));
            let lower = stored(rb);
            place.push_between::<2>(v, lower, cur, j, k - 1, back, here);
            boundary += if on_j {
                (here_at(v) - start[rb][2]) as u64
            } else {
                ends_crossed(lower, cur, nx)
            };
        }
    }
    boundary
}

/// What a part keeps of the slab it writes: per row, its state, its place among the rows
/// with both signs, the starts of its runs of x, y and z vertices (from the slab's first
/// vertex, number `first`).
struct SlabRows<'a> {
    st: &'a [u8],
    off: &'a [u32],
    mixed: &'a [u64],
    start: &'a [[u32; 3]],
    first: u32,
}

/// The next slab's first layer: the bits and state of each row.
struct NextLayer<'a> {
    bits: &'a [u64],
    state: &'a [u8],
}

/// The triangles of a slab's last cell layer (`k`, layer `kl` of the slab), now that the slab's
/// vertices are all placed: the next slab's first layer numbers its x and y edges'
/// vertices from here on (into `xs` and `ys`), per row its x edges' then the y edges' of the
/// row before. Returns the cells crossed.
#[inline(always)]
fn last_cell_layer<N: Nodes>(
    sh: &Shared<'_, N>,
    cell: &mut CellPolygons,
    v: &mut PartVertices<'_>,
    slab: SlabRows<'_>,
    next: NextLayer<'_>,
    (xs, ys): (&mut [u32], &mut [u32]),
    (k, kl): (usize, usize),
) -> u64 {
    let nodes = sh.nodes;
    let [nx, ny, _] = nodes.dims();
    let words = nx.div_ceil(64);
    let top_row = |j: usize| &next.bits[j * words..][..words];
    let mut at = v.pos.end() as u32;
    for j in 0..ny {
        xs[j] = at;
        let row = top_row(j);
        at += (0..words)
            .map(|w| x_edge_word(row, w, nx).count_ones())
            .sum::<u32>();
        if j > 0 {
            ys[j - 1] = at;
            let lower = top_row(j - 1);
            at += (0..words)
                .map(|w| (lower[w] ^ row[w]).count_ones())
                .sum::<u32>();
        }
    }
    let mut out = WinOut {
        tris: &mut v.tris,
        xpos: &mut v.xpos,
        fix: &mut v.fix,
    };
    let mut cells = 0;
    for j in 0..ny - 1 {
        let r0 = kl * ny + j;
        let states = [
            slab.st[r0],
            slab.st[r0 + 1],
            next.state[j],
            next.state[j + 1],
        ];
        if states.iter().all(|&x| x == states[0]) && states[0] != 2 {
            continue;
        }
        let stored = |rr| slab_row(slab.st, slab.off, slab.mixed, sh.uniform, rr);
        let rows = [stored(r0), stored(r0 + 1), top_row(j), top_row(j + 1)];
        let (a, b) = (slab.start[r0], slab.start[r0 + 1]);
        let at = slab.first;
        let sbase = [
            a[0] + at,
            b[0] + at,
            xs[j],
            xs[j + 1],
            a[1] + at,
            ys[j],
            a[2] + at,
            b[2] + at,
        ];
        let frame = sh.place.frame;
        cells += emit_row(
            sh.flip, nodes, frame, cell, sh.rule, rows, sbase, j, k, &mut out,
        );
    }
    cells
}

/// Where `parts` runs of slabs of about equal `work` start, and where the last ends: the
/// first slab of each part is the first whose middle lies past its share of the work; every
/// part has a slab at least.
fn split_work(work: &[f64], parts: usize) -> Vec<usize> {
    let n = work.len();
    let total: f64 = work.iter().sum();
    let mut bounds = vec![0];
    let (mut s, mut before) = (0, 0.0);
    for p in 1..parts {
        let goal = total * p as f64 / parts as f64;
        while s < n && before + 0.5 * work[s] <= goal {
            before += work[s];
            s += 1;
        }
        let b = s.clamp(bounds[p - 1] + 1, n - (parts - p));
        while s < b {
            before += work[s];
            s += 1;
        }
        while s > b {
            s -= 1;
            before -= work[s];
        }
        bounds.push(b);
    }
    bounds.push(n);
    bounds
}

/// What the parts of one extraction share.
struct Shared<'a, N: Nodes> {
    nodes: &'a N,
    /// Places vertices (and holds the frame).
    place: Placer<'a, N>,
    opts: &'a ExtractOptions,
    rule: CellRule,
    flip: bool,
    /// The bits of a row all outside and of a row all inside.
    uniform: [&'a [u64]; 2],
    /// Edge vertices written so far, by every part (for the memory limit).
    found: AtomicU64,
    too_large: AtomicBool,
    /// A value that cannot be meshed was found.
    bad: AtomicBool,
    /// Steps done (slabs counted and slabs written), and in all.
    done: AtomicU64,
    steps: AtomicU64,
    write_ns: AtomicU64,
}

impl<N: Nodes> Shared<'_, N> {
    #[inline]
    fn cancelled(&self) -> bool {
        self.opts
            .cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    }

    /// 0 for a row all outside, 1 all inside, 2 both.
    #[inline]
    fn row_state(&self, row: &[u64]) -> u8 {
        if row == self.uniform[0] {
            0
        } else if row == self.uniform[1] {
            1
        } else {
            2
        }
    }

    /// Whether a part writing into `v` should stop before its next layer: the vertices found
    /// so far by every part (position and normal) would outgrow the memory limit, or another
    /// part found a value that cannot be meshed. `reported`: this part's vertices already
    /// added to `found`.
    #[inline]
    fn stop_at_layer(&self, v: &PartVertices<'_>, reported: &mut u64) -> bool {
        let held = v.pos.len() as u64;
        let total = self.found.fetch_add(held - *reported, Ordering::Relaxed) + (held - *reported);
        *reported = held;
        let tri_bytes = v.tris.len() as u64 * 12;
        if total.saturating_mul(24).saturating_add(tri_bytes) > self.opts.memory_limit
            || self.too_large.load(Ordering::Relaxed)
        {
            self.too_large.store(true, Ordering::Relaxed);
            return true;
        }
        self.bad.load(Ordering::Relaxed)
    }

    /// One more step of progress.
    fn step(&self) {
        let d = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(p) = &self.opts.progress {
            p(d, self.steps.load(Ordering::Relaxed));
        }
    }
}

/// What a part leaves of its writing pass besides the mesh's arrays.
struct PartOut {
    /// The added vertices, and the triangle corners naming them (see [`WinOut`]).
    xpos: Vec<[f32; 3]>,
    fix: Vec<usize>,
    /// Crossed cells, and vertices on the grid's outer faces.
    cells: u64,
    boundary: u64,
}

/// Writes the vertices and triangles of the slabs `slabs` into `v`, slab after slab, in one
/// pass over their samples (see [`extract_in_parts`]), the vertices numbered from
/// `v.pos.end()` on; the bits of the rows of slab `s` are `kept[s]` where the counting pass
/// kept them. Returns the crossed cells and the vertices on the grid's outer faces.
fn fused_part<N: Nodes>(
    sh: &Shared<'_, N>,
    slabs: std::ops::Range<usize>,
    kept: &[SlabBits],
    v: &mut PartVertices<'_>,
) -> (u64, u64) {
    let nodes = sh.nodes;
    let [nx, ny, nz] = nodes.dims();
    let words = nx.div_ceil(64);
    let slab_rows = ny * SLAB;
    // One slab's row states, places among its rows with both signs, and starts of its runs
    // of x, y and z vertices (counted from its first vertex), used slab after slab.
    let mut st = vec![0u8; slab_rows];
    let mut off = vec![0u32; slab_rows];
    let mut start = vec![[0u32; 3]; slab_rows];
    // The bits of its rows with both signs (room for all at once: no copies as it fills,
    // and the pages of rows that are not stored are never touched).
    let mut mixed: Vec<u64> = Vec::with_capacity(slab_rows * words);
    // The next slab's first layer: bits and states by row, and the first vertex numbers of
    // its rows' x and y edges.
    let mut top_bits = vec![0u64; ny * words];
    let mut top_state = vec![0u8; ny];
    let (mut xs, mut ys) = (vec![0u32; ny], vec![0u32; ny]);
    let mut cur = vec![0u64; words];
    // The row before `cur` in its layer, and its state.
    let mut prev = vec![0u64; words];
    let (mut cells, mut boundary) = (0u64, 0u64);
    // Vertices of this part added to `sh.found`.
    let mut reported = 0u64;
    let (flip, rule, frame) = (sh.flip, sh.rule, sh.place.frame);
    CELL.with(|cell| {
        let mut cell = cell.borrow_mut();
        for s in slabs {
            if sh.cancelled() {
                return;
            }
            let t0 = Instant::now();
            let k0 = s * SLAB;
            let k1 = (k0 + SLAB).min(nz);
            // The next slab's first layer is classified too, for this slab's top z edges
            // and last cell layer.
            let top = (k1 < nz) as usize;
            mixed.clear();
            // The number of the slab's first vertex.
            let before = v.pos.end();
            let mut prev_state = 0u8;
            for k in k0..k1 + top {
                if sh.stop_at_layer(v, &mut reported) {
                    return;
                }
                // The bits of this layer, where the counting pass kept them.
                let known = if k < k1 { kept.get(s) } else { kept.get(s + 1) };
                let lr = if k < k1 { (k - k0) * ny } else { 0 };
                for j in 0..ny {
                    v.map_ahead();
                    let cs = if let Some(b) = known {
                        nodes.prefetch(j, k);
                        let cs = b.st[lr + j];
                        let row = slab_row(&b.st, &b.off, &b.mixed, sh.uniform, lr + j);
                        cur.copy_from_slice(row);
                        cs
                    } else if nodes.classify(j, k, &mut cur) {
                        sh.row_state(&cur)
                    } else {
                        // The extraction fails; cells must not see the value.
                        sh.bad.store(true, Ordering::Relaxed);
                        return;
                    };
                    let r = (k - k0) * ny + j;
                    if k < k1 {
                        st[r] = cs;
                        if cs == 2 {
                            off[r] = (mixed.len() / words) as u32;
                            mixed.extend_from_slice(&cur);
                        }
                    } else {
                        top_bits[j * words..][..words].copy_from_slice(&cur);
                        top_state[j] = cs;
                    }
                    let at = RowAt {
                        j,
                        k,
                        k0,
                        k1,
                        r,
                        state: cs,
                        first: before,
                    };
                    boundary += place_row_edges(sh, v, (&st, &off, &mixed), &mut start, &cur, at);
                    // The bits of row `rr` of this slab, stored or uniform.
                    let stored = |rr| slab_row(&st, &off, &mixed, sh.uniform, rr);
                    // Triangles and added vertices of cell row (j - 1, k - 1), whose four
                    // node rows are now classified and twelve edges' vertices placed (the
                    // slab's last cell layer waits for the next slab's first vertex numbers).
                    if k > k0 && k < k1 && j > 0 {
                        let r0 = r - ny - 1;
                        let states = [st[r0], st[r0 + 1], prev_state, cs];
                        if states.iter().any(|&x| x != states[0]) || states[0] == 2 {
                            let rows = [stored(r0), stored(r0 + 1), &prev[..], &cur[..]];
                            let sbase = stream_bases(
                                |j, k| start[(k - k0) * ny + j],
                                j - 1,
                                k - 1,
                                before as u32,
                            );
                            let mut out = WinOut {
                                tris: &mut v.tris,
                                xpos: &mut v.xpos,
                                fix: &mut v.fix,
                            };
                            let (c, (j, k)) = (&mut cell, (j - 1, k - 1));
                            cells +=
                                emit_row(flip, nodes, frame, c, rule, rows, sbase, j, k, &mut out);
                        }
                    }
                    std::mem::swap(&mut cur, &mut prev);
                    prev_state = cs;
                }
            }
            if top == 1 {
                let slab = SlabRows {
                    st: &st,
                    off: &off,
                    mixed: &mixed,
                    start: &start,
                    first: before as u32,
                };
                let next = NextLayer {
                    bits: &top_bits,
                    state: &top_state,
                };
                cells += last_cell_layer(
                    sh,
                    &mut cell,
                    v,
                    slab,
                    next,
                    (&mut xs, &mut ys),
                    (k1 - 1, k1 - 1 - k0),
                );
            }
            sh.write_ns
                .fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
            sh.step();
        }
    });
    (cells, boundary)
}

#[cfg(test)]
mod tests {
    use super::super::{ExtractOptions, FieldSampling, Method, NormalMode, extract};
    use crate::grid::Grid3;
    use crate::mesh::Mesh;
    use crate::sample::{BrickFill, BrickSource, DenseSource};
    use glam::Vec3;

    /// A dense source seen only brick by brick (the brick extractor's path).
    struct Bricks<'a>(DenseSource<'a>);

    impl BrickSource for Bricks<'_> {
        fn grid(&self) -> &Grid3 {
            self.0.grid()
        }
        fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
            self.0.fill(b, out)
        }
        fn node(&self, i: i64, j: i64, k: i64) -> f32 {
            self.0.node(i, j, k)
        }
    }

    /// The index position of node `x` (x fastest) of a grid of `dims` nodes.
    fn node_at(dims: [usize; 3], x: usize) -> Vec3 {
        Vec3::new(
            (x % dims[0]) as f32,
            ((x / dims[0]) % dims[1]) as f32,
            (x / (dims[0] * dims[1])) as f32,
        )
    }

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    /// The estimate that sizes one thread's arrays comes near the crossed edges (the edge
    /// vertices) on a gyroid repeating every 16 nodes along x and z and 32 along y, on planes
    /// across y every 4 rows (samples at a few phases would be far off on both), on a ball
    /// and on a plane across z (no crossed edge along x or y); a value that cannot be meshed
    /// gives none.
    #[test]
    fn vertex_estimate_is_near() {
        let dims = [70usize, 96, 128];
        type Field = fn(Vec3) -> f32;
        let fields: [(&str, Field, f64); 4] = [
            (
                "gyroid",
                |p| {
                    let (x, y, z) = (p.x / 16.0, p.y / 32.0, p.z / 16.0);
                    let t = std::f32::consts::TAU;
                    (t * x).sin() * (t * y).cos()
                        + (t * y).sin() * (t * z).cos()
                        + (t * z).sin() * (t * x).cos()
                },
                0.1,
            ),
            (
                "stripes",
                |p| (std::f32::consts::TAU * (p.y + 0.25) / 8.0).sin(),
                0.1,
            ),
            (
                "ball",
                |p| (p - Vec3::new(35.0, 48.0, 64.0)).length() - 30.0,
                0.05,
            ),
            ("plane", |p| p.z - 60.5, 0.01),
        ];
        for (name, f, tolerance) in fields {
            let values: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
                .map(|x| f(node_at(dims, x)))
                .collect();
            let inside =
                |i: usize, j: usize, k: usize| values[i + dims[0] * (j + dims[1] * k)] < 0.0;
            let mut exact = 0u64;
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let here = inside(i, j, k);
                        exact += (i + 1 < dims[0] && inside(i + 1, j, k) != here) as u64;
                        exact += (j + 1 < dims[1] && inside(i, j + 1, k) != here) as u64;
                        exact += (k + 1 < dims[2] && inside(i, j, k + 1) != here) as u64;
                    }
                }
            }
            let nodes = super::RelNodes {
                dims,
                values: &values,
            };
            let estimate = super::estimate_vertices(&nodes, dims[0].div_ceil(64));
            let off = estimate / exact as f64 - 1.0;
            assert!(
                off.abs() < tolerance,
                "{name}: {estimate} for {exact} ({off:+.3})"
            );
        }
        let nan = vec![f32::NAN; dims[0] * dims[1] * dims[2]];
        let nodes = super::RelNodes { dims, values: &nan };
        assert_eq!(super::estimate_vertices(&nodes, 2), 0.0);
    }

    /// The row passes and the brick extractor make the same triangles at the same points,
    /// for both rules, on grids that are and are not multiples of the brick and word sizes,
    /// with ties and with surfaces cut by the grid's boundary.
    /// Slabs are taken in one part per thread (every part but the last counted first): the
    /// mesh, normals and boundary count are the same for any number of parts, and the
    /// surface the brick extractor's.
    #[test]
    fn slab_groups_do_not_change_the_mesh() {
        let mut rng = Rng(11);
        let dims = [21usize, 14, 75];
        let values: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|x| {
                let p = node_at(dims, x);
                (p * Vec3::new(0.7, 0.9, 0.3))
                    .to_array()
                    .map(f32::sin)
                    .iter()
                    .sum::<f32>()
                    + 0.2 * rng.next()
            })
            .collect();
        let grid = Grid3 {
            origin: Vec3::new(0.5, -2.0, 1.0),
            spacing: Vec3::splat(0.5),
            dims: dims.map(|d| d as u32),
        };
        let opts = ExtractOptions {
            normals: NormalMode::None,
            ..Default::default()
        };
        let src = DenseSource::new(grid, &values).unwrap();
        for normals in [NormalMode::None, NormalMode::Grid] {
            let opts = ExtractOptions {
                normals,
                ..opts.clone()
            };
            let runs: Vec<(Mesh, u64)> = [1, 2, 3, 5]
                .into_iter()
                .map(|threads| {
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
                    let run = || extract(&src, &opts).unwrap();
                    let (m, stats) = pool.build().unwrap().install(run);
                    (m, stats.boundary_crossings)
                })
                .collect();
            let (first, crossings) = &runs[0];
            assert!(first.triangles.len() > 1000);
            assert!(*crossings > 100, "{crossings}");
            assert_eq!(
                first.normals.len(),
                if normals == NormalMode::None {
                    0
                } else {
                    first.positions.len()
                }
            );
            for (m, c) in &runs[1..] {
                assert_eq!(m, first);
                assert_eq!(c, crossings);
            }
        }
        let by_brick = ExtractOptions {
            field_sampling: FieldSampling::Bricks,
            ..opts.clone()
        };
        let bricks = extract(&Bricks(DenseSource::new(grid, &values).unwrap()), &by_brick)
            .unwrap()
            .0;
        let rows = extract(&src, &opts).unwrap().0;
        assert_eq!(Mesh::triangle_soup(&rows), Mesh::triangle_soup(&bricks));
    }

    /// The vector compares give the bits of the scalar ones: ties, signed zeros, infinities,
    /// short chunks, both directions.
    #[test]
    fn vector_pack_equals_scalar_pack() {
        use super::{pack64, pack64_f32};
        let mut rng = Rng(3);
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-40,
            f32::NAN,
            -f32::NAN,
            f32::MAX,
            0.25,
        ];
        for len in [0usize, 1, 3, 4, 5, 15, 16, 17, 31, 33, 48, 63, 64] {
            for round in 0..20 {
                let vals: Vec<f32> = (0..len)
                    .map(|i| {
                        if (i + round) % 3 == 0 {
                            special[(i + round) % special.len()]
                        } else {
                            (rng.next() * 4.0).round() * 0.25
                        }
                    })
                    .collect();
                for t in [0.0f32, 0.5, -0.25] {
                    for lim in [
                        f32::MAX,
                        0.5,
                        0.25,
                        0.0,
                        -0.0,
                        -1.0,
                        f32::NAN,
                        f32::INFINITY,
                    ] {
                        let ok = vals.iter().all(|v| v.abs() <= lim);
                        let below = (pack64(&vals, |v| v < t), ok);
                        assert_eq!(pack64_f32(&vals, t, true, lim), below);
                        let above = (pack64(&vals, |v| v > t), ok);
                        assert_eq!(pack64_f32(&vals, t, false, lim), above);
                    }
                }
            }
        }
    }

    #[test]
    fn row_passes_equal_the_brick_extractor() {
        let mut rng = Rng(5);
        for (n, dims) in [
            [9usize, 9, 9],
            [17, 12, 10],
            [65, 7, 9],
            [70, 33, 18],
            [128, 5, 6],
        ]
        .into_iter()
        .enumerate()
        {
            for variant in 0..3 {
                let c = Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32) * 0.5;
                let values: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
                    .map(|x| {
                        let p = node_at(dims, x);
                        match variant {
                            // Noisy blobs.
                            0 => (p - c).length() - 0.4 * c.min_element() + 1.5 * rng.next(),
                            // Many exact ties.
                            1 => (rng.next() * 2.0).round() * 0.5,
                            // A slab through the whole grid (cut by the boundary).
                            _ => p.x - c.x + 0.3 * rng.next(),
                        }
                    })
                    .collect();
                let grid = Grid3 {
                    origin: Vec3::new(-1.0, 2.0, 0.5),
                    spacing: Vec3::new(0.5, 0.25, 1.0),
                    dims: dims.map(|d| d as u32),
                };
                for method in [Method::Mc33, Method::Classic] {
                    let opts = ExtractOptions {
                        method,
                        normals: NormalMode::Grid,
                        ..Default::default()
                    };
                    let src = DenseSource::new(grid, &values).unwrap();
                    let (a, sa) = extract(&src, &opts).unwrap();
                    let by_brick = ExtractOptions {
                        field_sampling: FieldSampling::Bricks,
                        ..opts.clone()
                    };
                    let (b, sb) =
                        extract(&Bricks(DenseSource::new(grid, &values).unwrap()), &by_brick)
                            .unwrap();
                    let what = format!("case {n} variant {variant} {method:?}");
                    assert!(!a.triangles.is_empty() && !a.normals.is_empty(), "{what}");
                    // Normals: the same per position to rounding (the face normals that
                    // stand in at added vertices are summed in triangle order).
                    if let Some(e) = a.difference(&b, 1e-5) {
                        panic!("{what}: {e}");
                    }
                    assert_eq!(sa.surface_cells, sb.surface_cells, "{what}");
                    assert_eq!(
                        sa.boundary_crossings > 0,
                        sb.boundary_crossings > 0,
                        "{what}"
                    );
                }
            }
        }
    }

    /// The cells that `count_cells` counts word-wise (every configuration but the complex
    /// ones) have one polygon through all their crossed edges under both rules, in the shared
    /// table; the complex ones are those with an ambiguous face and the eight with one body
    /// diagonal's corners against the other six.
    #[test]
    fn simple_configurations_fan_one_polygon() {
        use super::{CORNER_ROW, CellWord, complex_cells, crossed_edges};
        use crate::extract::cell::{AMBIGUOUS_FACES, CellPolygons, CellRule};
        let mut cell = CellPolygons::default();
        let mut complex = 0;
        for config in 1..255usize {
            // One cell at bit 5, its corners' signs in the four node rows' words; and one at
            // bit 63, its corners at dx = 1 in the next words (bit 1 of `next`).
            let mut rows = [0u64; 4];
            let mut last = ([0u64; 4], [0u64; 4]);
            for (c, &(r, dx)) in CORNER_ROW.iter().enumerate() {
                let sign = (config >> c) as u64 & 1;
                rows[r] |= sign << (5 + dx);
                if dx == 0 {
                    last.0[r] |= sign << 63;
                } else {
                    last.1[r] |= sign << 1;
                }
            }
            let cw = CellWord {
                rows,
                next: [0; 4],
                active: 1 << 5,
            };
            let at_end = CellWord {
                rows: last.0,
                next: last.1,
                active: 1 << 63,
            };
            let edges = crate::grid::EDGES
                .iter()
                .filter(|e| (config >> e[0] & 1) != (config >> e[1] & 1))
                .count() as u64;
            assert_eq!(crossed_edges(&cw, 1 << 5), edges, "{config}");
            assert_eq!(crossed_edges(&at_end, 1 << 63), edges, "{config}");
            let is_complex = complex_cells(&cw) & (1 << 5) != 0;
            assert_eq!(complex_cells(&at_end) >> 63 != 0, is_complex, "{config}");
            let diagonal = [65, 130, 20, 40]
                .iter()
                .any(|&d| config == d || config == 255 - d);
            assert_eq!(
                is_complex,
                AMBIGUOUS_FACES[config] != 0 || diagonal,
                "{config}"
            );
            complex += is_complex as usize;
            if !is_complex {
                for rule in [CellRule::Mc33, CellRule::Classic] {
                    let packed = cell.sign_table(rule)[config];
                    assert!(packed != 0, "{rule:?} {config}");
                    assert_eq!((packed & 15) + 2, edges, "{rule:?} {config}");
                }
            }
        }
        // 8 body diagonals, and the configurations with an ambiguous face.
        let ambiguous = AMBIGUOUS_FACES.iter().filter(|&&a| a != 0).count();
        assert_eq!(complex, 8 + ambiguous);
    }

    /// One thread (triangles written in the classifying pass, added vertices numbered once
    /// the edge vertices are counted) and more (triangles in pass 2) give the same bytes, for
    /// both rules, with and without normals, in an axis-aligned and a mirrored oblique frame,
    /// on noise that makes cells with added vertices; the mirrored frame's triangles are the
    /// aligned frame's reversed.
    #[test]
    fn one_thread_and_many_write_the_same_triangles() {
        use super::super::Method;
        use super::{Frame, RelNodes, extract_nodes_into};
        use glam::{DMat3, DVec3};
        let mut rng = Rng(5);
        // Rows of two words (a cell at bit 63 takes its upper corners from the next word).
        let dims = [70usize, 23, 42];
        let values: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|x| {
                let p = node_at(dims, x) * Vec3::new(0.9, 1.1, 0.8);
                p.to_array().map(f32::sin).iter().sum::<f32>() + 2.0 * rng.next()
            })
            .collect();
        let nodes = RelNodes {
            dims,
            values: &values,
        };
        let aligned = Frame::new(
            DVec3::new(1.0, 2.0, 3.0),
            DMat3::from_diagonal(DVec3::splat(0.5)),
        );
        let mirrored = Frame::new(
            DVec3::new(-1.0, 0.5, 2.0),
            DMat3::from_cols(
                DVec3::new(-0.5, 0.1, 0.0),
                DVec3::new(0.0, 0.5, 0.0),
                DVec3::new(0.0, 0.05, 0.5),
            ),
        );
        assert!(mirrored.axes.determinant() < 0.0);
        for method in [Method::Mc33, Method::Classic] {
            for normals in [NormalMode::None, NormalMode::Grid] {
                let opts = ExtractOptions {
                    method,
                    normals,
                    ..Default::default()
                };
                let mut by_frame = Vec::new();
                for frame in [aligned, mirrored] {
                    let runs: Vec<Mesh> = [1, 2, 3]
                        .into_iter()
                        .map(|threads| {
                            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
                            let mut mesh = Mesh::new();
                            pool.build().unwrap().install(|| {
                                extract_nodes_into(&nodes, &frame, &opts, &mut mesh)
                                    .ok()
                                    .unwrap()
                            });
                            mesh
                        })
                        .collect();
                    assert!(runs[0].triangles.len() > 2000);
                    for m in &runs[1..] {
                        assert!(*m == runs[0], "{method:?} {normals:?}");
                    }
                    // More parts than threads, and a last part without room (its vertices and
                    // triangles appended after), into a mesh holding the one before.
                    let mut mesh = Mesh::new();
                    for (parts, room) in [(2, 0.0), (4, 0.3), (6, 1.25), (100, 0.0), (1, 0.0)] {
                        super::extract_in_parts(&nodes, &frame, &opts, &mut mesh, parts, room)
                            .ok()
                            .unwrap();
                        assert!(mesh == runs[0], "{method:?} {normals:?} {parts} {room}");
                    }
                    // The scalar cells give the same bytes as the vector ones (where the CPU
                    // has them; other tests running meanwhile may take either).
                    #[cfg(target_arch = "x86_64")]
                    for threads in [1, 2] {
                        use crate::hw::simd::SCALAR_ONLY;
                        use std::sync::atomic::Ordering;
                        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
                        let mut mesh = Mesh::new();
                        SCALAR_ONLY.store(true, Ordering::Relaxed);
                        pool.build().unwrap().install(|| {
                            extract_nodes_into(&nodes, &frame, &opts, &mut mesh)
                                .ok()
                                .unwrap()
                        });
                        SCALAR_ONLY.store(false, Ordering::Relaxed);
                        assert!(mesh == runs[0], "{method:?} {normals:?} scalar {threads}");
                    }
                    by_frame.push(runs.into_iter().next().unwrap());
                }
                let [a, m] = [&by_frame[0], &by_frame[1]];
                let reversed: Vec<[u32; 3]> =
                    a.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect();
                assert_eq!(m.triangles, reversed);
                // Added vertices (off every grid line: fewer than two whole index
                // coordinates): Marching Cubes 33's inside cells, and the centres both rules
                // fan seven-sided polygons about.
                let inside = a
                    .positions
                    .iter()
                    .filter(|p| {
                        let q = (Vec3::from_array(**p) - Vec3::new(1.0, 2.0, 3.0)) * 2.0;
                        q.to_array()
                            .iter()
                            .filter(|c| (*c - c.round()).abs() < 1e-4)
                            .count()
                            < 2
                    })
                    .count();
                assert!(inside > 100, "{method:?}: {inside}");
            }
        }
    }

    /// Bad values, an output over the memory limit and a cancellation end in errors; the
    /// progress reaches its total.
    #[test]
    fn errors_limits_progress_and_cancel() {
        // On one thread (triangles written in the classifying pass) and on two.
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
            pool.build()
                .unwrap()
                .install(errors_limits_progress_and_cancel_on_this_pool);
        }
    }

    fn errors_limits_progress_and_cancel_on_this_pool() {
        use super::super::ExtractError;
        use std::sync::Arc;
        use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
        let dims = [40usize, 30, 33];
        let grid = Grid3 {
            origin: Vec3::ZERO,
            spacing: Vec3::ONE,
            dims: dims.map(|d| d as u32),
        };
        let mut rng = Rng(9);
        let mut values: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|_| if rng.next() < 0.0 { -1.0 } else { 1.0 })
            .collect();
        let src = DenseSource::new(grid, &values).unwrap();
        let small = ExtractOptions {
            memory_limit: 64 << 10,
            ..Default::default()
        };
        assert!(matches!(
            extract(&src, &small),
            Err(ExtractError::OutputTooLarge { .. })
        ));
        let seen = Arc::new(AtomicU64::new(0));
        let total = Arc::new(AtomicU64::new(0));
        let (s2, t2) = (seen.clone(), total.clone());
        let opts = ExtractOptions {
            progress: Some(Arc::new(move |d, t| {
                s2.fetch_max(d, Ordering::Relaxed);
                t2.store(t, Ordering::Relaxed);
            })),
            ..Default::default()
        };
        extract(&src, &opts).unwrap();
        assert!(total.load(Ordering::Relaxed) > 0);
        assert_eq!(seen.load(Ordering::Relaxed), total.load(Ordering::Relaxed));
        let cancel = ExtractOptions {
            cancel: Some(Arc::new(AtomicBool::new(true))),
            ..Default::default()
        };
        assert!(matches!(
            extract(&src, &cancel),
            Err(ExtractError::Cancelled)
        ));
        values[1234] = f32::NAN;
        let src = DenseSource::new(grid, &values).unwrap();
        match extract(&src, &ExtractOptions::default()) {
            Err(ExtractError::Input(m)) => assert!(m.contains("not finite"), "{m}"),
            other => panic!("expected an input error, got {:?}", other.map(|r| r.1)),
        }
    }
}
