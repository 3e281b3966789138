//! Isosurface extraction: Marching Cubes 33 (topologically correct with respect to the
//! trilinear interpolant) and the classic Marching Cubes rule, over bricked grids.
//!
//! [`extract`] runs over any [`BrickSource`]: bricks are filled in parallel, each polygonised
//! on its own with vertices shared by grid edge, and the bricks' vertices are then joined by a
//! rule: a vertex on a grid edge belongs to the brick that holds the edge's lower node
//! (half-open bricks), so seams between bricks are exact and the output does not depend on
//! the number of threads. Sources that hold all their values in one array
//! ([`BrickSource::dense_values`], such as [`crate::sample::DenseSource`]) and volumes
//! ([`extract_volume`]) are extracted instead in row passes over the array (`dense/`, in the
//! manner of Flying Edges): the same cell rule, the same triangles, another vertex order.
//!
//! Guarantees (both methods): every grid edge's vertex is made once and shared; no duplicate
//! and no zero-area triangles; triangles counter-clockwise seen from outside (the field is
//! negative inside); the mesh is watertight and 2-manifold whenever the surface stays inside
//! the grid. With [`Method::Mc33`] the mesh also has the topology of the trilinear
//! interpolant's isosurface in every cell (see [`cell`]).

pub mod cell;
pub(crate) mod dense;
mod sampled;
mod volume;

pub use volume::{
    Inside, VolumeOptions, extract_volume, extract_volume_into, extract_volume_stats,
};

use crate::field::Field;
use crate::grid::{CORNERS, EDGE_AXIS, EDGES, Grid3, GridError, Resolution, human_bytes};
use crate::mesh::Mesh;
use crate::sample::{BRICK, BRICK_LEN, BRICK_NODES, BrickFill, BrickSource, FieldSource};
use cell::{CellPolygons, CellRule};
use glam::Vec3;
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Polygonisation method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Method {
    /// Marching Cubes 33 (Chernyaev), with the asymptotic decider on faces and the interior
    /// test inside cells.
    #[default]
    Mc33,
    /// Classic Marching Cubes (Lorensen and Cline): one fixed triangulation per sign
    /// configuration, with inside corners never joined across an ambiguous face (so that
    /// neighbouring cells agree and the mesh stays closed).
    Classic,
}

/// What a method's meshes are guaranteed to be, for a surface that stays inside the grid
/// (where it leaves the grid the mesh is open there, and manifold and oriented still). The
/// conformance suite (`tests/conformance.rs`) holds every method to exactly what it promises,
/// on every path: volumes and dense arrays (row passes) and fields (bricks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct Guarantees {
    /// Every edge in exactly two triangles: the mesh bounds a solid.
    pub closed: bool,
    /// No edge in more than two triangles, no repeated vertex, no triangle without area
    /// across its vertex numbers.
    pub manifold: bool,
    /// The triangles wound consistently, facing away from the inside.
    pub oriented: bool,
    /// The mesh's components and Euler characteristic are those of the isosurface of the
    /// trilinear interpolant of the grid's values.
    pub trilinear_topology: bool,
}

impl Method {
    /// Every method, in the order the command line lists them.
    pub const ALL: &[Method] = &[Method::Mc33, Method::Classic];

    /// The name the command line and the documentation use.
    pub fn name(self) -> &'static str {
        match self {
            Method::Mc33 => "mc33",
            Method::Classic => "mc",
        }
    }

    /// What the method's meshes are guaranteed to be.
    pub fn guarantees(self) -> Guarantees {
        let closed = Guarantees {
            closed: true,
            manifold: true,
            oriented: true,
            trilinear_topology: false,
        };
        match self {
            Method::Mc33 => Guarantees {
                trilinear_topology: true,
                ..closed
            },
            Method::Classic => closed,
        }
    }
}

/// How vertex normals are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum NormalMode {
    /// The field's analytic gradient (central differences on the grid for sampled data).
    #[default]
    Gradient,
    /// Central differences of the sampled grid, interpolated along the edge.
    Grid,
    /// Area-weighted face normals.
    Faces,
    /// No normals.
    None,
}

/// How a field (a [`BrickSource`] without [`BrickSource::dense_values`]) is sampled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FieldSampling {
    /// Into one dense array, then extracted in row passes, when that array is small (at most
    /// [`DENSE_FIELD_NODES`] nodes, and within the memory limit), the bricks the surface
    /// may cross hold at least a fifth of the grid's nodes, and the normals are not grid
    /// differences ([`NormalMode::Grid`]); else brick by brick.
    #[default]
    Auto,
    /// Brick by brick: memory follows the surface, not the grid.
    Bricks,
    /// Into one dense array (4 bytes per node, checked against the memory limit). The array
    /// holds the field's values only in the bricks the surface may cross (a constant of the
    /// right sign elsewhere), so normals by grid differences are refused.
    Dense,
}

/// The most nodes [`FieldSampling::Auto`] samples into a dense array (256 MiB of values).
pub const DENSE_FIELD_NODES: u64 = 1 << 26;

/// A progress callback: `(bricks done, bricks in all)`.
pub type Progress = Arc<dyn Fn(u64, u64) + Send + Sync>;

/// Extraction settings.
#[derive(Clone)]
pub struct ExtractOptions {
    /// Method.
    pub method: Method,
    /// Normals.
    pub normals: NormalMode,
    /// Refuse grids whose bookkeeping or output would need more bytes than this (default:
    /// [`crate::limits::memory_budget`]).
    pub memory_limit: u64,
    /// Called now and then from worker threads.
    pub progress: Option<Progress>,
    /// Set to true to stop early with [`ExtractError::Cancelled`].
    pub cancel: Option<Arc<AtomicBool>>,
    /// How fields are sampled (the mesh is the same either way, up to vertex order).
    pub field_sampling: FieldSampling,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        Self {
            method: Method::Mc33,
            normals: NormalMode::Gradient,
            memory_limit: crate::limits::memory_budget(),
            progress: None,
            cancel: None,
            field_sampling: FieldSampling::Auto,
        }
    }
}

impl std::fmt::Debug for ExtractOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExtractOptions")
            .field("method", &self.method)
            .field("normals", &self.normals)
            .field("memory_limit", &self.memory_limit)
            .field("field_sampling", &self.field_sampling)
            .finish_non_exhaustive()
    }
}

/// Extraction errors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExtractError {
    /// The grid could not be made.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// The output would not fit in 32-bit indices.
    #[error(
        "the mesh would have {0} vertices, more than 32-bit indices allow; use a coarser resolution"
    )]
    TooManyVertices(u64),
    /// Stopped by the caller.
    #[error("extraction cancelled")]
    Cancelled,
    /// The input volume cannot be meshed.
    #[error(transparent)]
    Volume(#[from] crate::volume::VolumeError),
    /// Other bad input.
    #[error("{0}")]
    Input(String),
    /// The mesh would exceed the memory limit.
    #[error(
        "the mesh would need more than the memory limit of {limit} (over {triangles} triangles so far); use a coarser resolution"
    )]
    OutputTooLarge {
        /// Triangles made when the limit was reached.
        triangles: u64,
        /// Human-readable limit.
        limit: String,
    },
}

/// Counters from one extraction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExtractStats {
    /// Cells of the grid.
    pub cells: u64,
    /// Bricks whose nodes were filled.
    pub active_bricks: u64,
    /// Field evaluations (nodes filled).
    pub evaluated: u64,
    /// Cells crossed by the surface.
    pub surface_cells: u64,
    /// Seconds spent sampling the field (filling bricks, or the dense array of a field
    /// sampled into one), summed over threads.
    pub sample_seconds: f64,
    /// Seconds spent polygonising the bricks' cells, summed over threads (0 in row passes).
    pub polygonize_seconds: f64,
    /// Row passes: seconds of the counting pass (classifying the node rows of every part but
    /// the last, counting their edge vertices and triangles), summed over threads.
    pub count_seconds: f64,
    /// Row passes: seconds of the writing pass (classifying node rows, placing the vertex of
    /// every crossed edge, writing every cell's triangles), summed over threads.
    pub write_seconds: f64,
    /// Wall-clock seconds of joining the bricks' pieces into one mesh.
    pub merge_seconds: f64,
    /// Wall-clock seconds of computing vertex normals.
    pub normals_seconds: f64,
    /// True when the mesh was made in row passes over one dense array (volumes, dense
    /// sources, and fields sampled into an array: see [`FieldSampling`]); false when brick by
    /// brick.
    pub row_passes: bool,
    /// Crossed grid edges on the grid's outer faces: when not zero, the surface reaches the
    /// edge of the grid and the mesh is open there (give larger bounds, or close the volume).
    pub boundary_crossings: u64,
}

/// Samples `field` at `res` (one cell of margin around its bounds) and extracts its zero set.
pub fn extract_field<F: Field + ?Sized>(
    field: &F,
    res: Resolution,
    opts: &ExtractOptions,
) -> Result<Mesh, ExtractError> {
    extract_field_stats(field, res, opts).map(|(m, _)| m)
}

/// [`extract_field`] with counters.
pub fn extract_field_stats<F: Field + ?Sized>(
    field: &F,
    res: Resolution,
    opts: &ExtractOptions,
) -> Result<(Mesh, ExtractStats), ExtractError> {
    let mut mesh = Mesh::new();
    let stats = extract_field_into(field, res, opts, &mut mesh)?;
    Ok((mesh, stats))
}

/// [`extract_field_stats`] into `mesh`, for an application that meshes again and again (an
/// editor, an animation): the mesh's positions, triangles and normals are replaced, in the
/// memory the mesh already holds where it is large enough. The result is the same mesh, to
/// the byte. After an error the mesh's contents are unspecified.
pub fn extract_field_into<F: Field + ?Sized>(
    field: &F,
    res: Resolution,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let grid = Grid3::fit(&field.bounds(), res, 1)?;
    let src = FieldSource::new(field, grid);
    let mut stats = extract_into(&src, opts, mesh)?;
    stats.evaluated = src.evaluated();
    Ok(stats)
}

struct BrickMesh {
    brick: [u32; 3],
    positions: Vec<Vec3>,
    /// Global edge key (`node * 3 + axis`) per vertex, `u64::MAX` for added vertices.
    keys: Vec<u64>,
    /// Parameter along the edge per vertex.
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

struct Worker {
    fill_ns: u64,
    poly_ns: u64,
    nodes: Vec<f32>,
    slots: Vec<(u32, u32)>,
    stamp: u32,
    cell: CellPolygons,
    /// The current cell's triangles and added vertices.
    tris: Vec<[u8; 3]>,
    extra: Vec<Vec3>,
}

impl Worker {
    fn new() -> Self {
        Self {
            fill_ns: 0,
            poly_ns: 0,
            nodes: vec![0.0; BRICK_LEN],
            slots: vec![(0, 0); BRICK_LEN * 3],
            stamp: 0,
            cell: CellPolygons::default(),
            tris: Vec::new(),
            extra: Vec::new(),
        }
    }
}

fn brick_dims(grid: &Grid3) -> [u32; 3] {
    grid.cells().map(|c| c.div_ceil(BRICK as u32))
}

fn check_memory(grid: &Grid3, limit: u64) -> Result<(), GridError> {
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

/// Extracts the zero set of `src` (negative inside).
pub fn extract(
    src: &dyn BrickSource,
    opts: &ExtractOptions,
) -> Result<(Mesh, ExtractStats), ExtractError> {
    let mut mesh = Mesh::new();
    let stats = extract_into(src, opts, &mut mesh)?;
    Ok((mesh, stats))
}

/// [`extract`] into `mesh` (see [`extract_field_into`]).
pub fn extract_into(
    src: &dyn BrickSource,
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let grid = *src.grid();
    if grid.dims.iter().any(|&d| d < 2) {
        return Err(ExtractError::Input(format!(
            "a grid needs at least 2 nodes per axis, found {:?}",
            grid.dims
        )));
    }
    {
        let far = grid.origin + grid.spacing * glam::Vec3::from(grid.dims.map(|d| d as f32 - 1.0));
        let reach = grid.origin.abs().max(far.abs()).max_element() as f64;
        crate::grid::check_precision(reach, grid.spacing.min_element() as f64)
            .map_err(ExtractError::Input)?;
    }
    if let Some(values) = src.dense_values() {
        let nodes = dense::RelNodes {
            dims: grid.dims.map(|d| d as usize),
            values,
        };
        return match dense::extract_nodes_into(&nodes, &dense::Frame::of_grid(&grid), opts, mesh) {
            Ok(r) => Ok(r),
            Err(dense::DenseError::Extract(e)) => Err(e),
            Err(dense::DenseError::BadValue) => Err(ExtractError::Input(
                "the grid holds values that are not finite (NaN or infinite)".into(),
            )),
        };
    }
    check_memory(&grid, opts.memory_limit)?;
    let nb = brick_dims(&grid);
    let rule = match opts.method {
        Method::Mc33 => CellRule::Mc33,
        Method::Classic => CellRule::Classic,
    };
    let Candidates {
        bricks: candidates,
        culled,
    } = candidate_bricks(src, nb);
    if use_dense(src, &grid, candidates.len(), opts)? {
        return extract_sampled(src, &grid, nb, &candidates, &culled, opts, mesh);
    }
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
        .map_init(Worker::new, |w, chunk| {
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
        })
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
        evaluated: bricks.len() as u64 * BRICK_LEN as u64,
        surface_cells: bricks.iter().map(|b| b.surface_cells).sum(),
        boundary_crossings: bricks.iter().map(|b| b.boundary_crossings).sum(),
        ..Default::default()
    };
    stats.sample_seconds = fill_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    stats.polygonize_seconds = poly_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    let (merge_s, normals_s) = merge(&bricks, nb, &grid, src, opts, mesh)?;
    stats.merge_seconds = merge_s;
    stats.normals_seconds = normals_s;
    stats.active_bricks = bricks.len() as u64;
    Ok(stats)
}

/// Whether to sample a field into a dense array (see [`FieldSampling`]), given how many
/// bricks the surface may cross.
fn use_dense(
    src: &dyn BrickSource,
    grid: &Grid3,
    candidates: usize,
    opts: &ExtractOptions,
) -> Result<bool, ExtractError> {
    let nodes = grid.node_count();
    // The array, and the row passes' bits and row tables.
    let bytes = nodes as f64 * (4.0 + 0.2);
    let fits = bytes <= opts.memory_limit as f64;
    // Normals by grid differences would read the constants that stand in for the bricks the
    // surface cannot cross.
    let grid_normals = match opts.normals {
        NormalMode::Grid => true,
        NormalMode::Gradient => src.gradient(grid.position(0.0, 0.0, 0.0)).is_none(),
        NormalMode::Faces | NormalMode::None => false,
    };
    Ok(match opts.field_sampling {
        FieldSampling::Bricks => false,
        FieldSampling::Dense if !fits => {
            return Err(GridError::TooLarge {
                dims: grid.dims.map(|d| d as u64),
                needed: human_bytes(bytes),
                limit: human_bytes(opts.memory_limit as f64),
            }
            .into());
        }
        FieldSampling::Dense if grid_normals => {
            return Err(ExtractError::Input(
                "normals by grid differences (asked for, or standing in for a gradient the \
                 source does not have) need the field sampled brick by brick (dense sampling \
                 holds only the signs of bricks the surface cannot cross); use normals from \
                 the faces, or brick sampling"
                    .into(),
            ));
        }
        FieldSampling::Dense => true,
        FieldSampling::Auto => {
            !grid_normals
                && fits
                && nodes <= DENSE_FIELD_NODES
                && candidates as u64 * (BRICK * BRICK * BRICK) as u64 * 5 >= nodes
        }
    })
}

/// Extraction through a dense array of samples (`sampled.rs`), then the row passes; normals
/// from the source's gradient where it has one.
fn extract_sampled(
    src: &dyn BrickSource,
    grid: &Grid3,
    nb: [u32; 3],
    candidates: &[[u32; 3]],
    culled: &[([u32; 3], u32)],
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    let cancelled = || {
        opts.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    };
    let s = sampled::sample_dense(src, grid, nb, candidates, culled, &cancelled)?;
    let nodes = dense::RelNodes {
        dims: grid.dims.map(|d| d as usize),
        values: &s.values,
    };
    // Gradient normals (`use_dense` has checked that the source has a gradient), or faces.
    let analytic = opts.normals == NormalMode::Gradient;
    let mut row_opts = opts.clone();
    if analytic {
        row_opts.normals = NormalMode::None;
    }
    let mut stats =
        match dense::extract_nodes_into(&nodes, &dense::Frame::of_grid(grid), &row_opts, mesh) {
            Ok(r) => r,
            Err(dense::DenseError::Extract(e)) => return Err(e),
            Err(dense::DenseError::BadValue) => {
                return Err(ExtractError::Input(
                    "the field has values that are not finite (NaN or infinite) at some grid nodes"
                        .into(),
                ));
            }
        };
    drop(s.values);
    if analytic {
        let t = std::time::Instant::now();
        let mut normals = std::mem::take(&mut mesh.normals);
        normals.clear();
        normals.par_extend(mesh.positions.par_iter().map(|&p| {
            src.gradient(Vec3::from(p))
                .unwrap_or(Vec3::ZERO)
                .normalize_or_zero()
                .to_array()
        }));
        fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
        mesh.normals = normals;
        stats.normals_seconds += t.elapsed().as_secs_f64();
    }
    stats.active_bricks = s.filled;
    stats.evaluated = s.filled * BRICK_LEN as u64;
    stats.sample_seconds += s.seconds;
    Ok(stats)
}

/// The bricks the surface may cross, found by splitting the brick grid as an octree and
/// dropping every block that [`BrickSource::may_cross`] rules out, so that the work follows
/// the surface rather than the grid. The order is fixed (it does not depend on threads).
/// Also returns the blocks ruled out, as (first brick, size).
fn candidate_bricks(src: &dyn BrickSource, nb: [u32; 3]) -> Candidates {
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
struct Candidates {
    bricks: Vec<[u32; 3]>,
    culled: Vec<([u32; 3], u32)>,
}

fn brick_mesh(
    src: &dyn BrickSource,
    grid: &Grid3,
    b: [u32; 3],
    rule: CellRule,
    w: &mut Worker,
) -> Option<BrickMesh> {
    let t0 = std::time::Instant::now();
    let fill = src.fill(b, &mut w.nodes);
    let t1 = std::time::Instant::now();
    w.fill_ns += (t1 - t0).as_nanos() as u64;
    if fill == BrickFill::Skip {
        return None;
    }
    let out = brick_cells(grid, b, rule, w);
    w.poly_ns += t1.elapsed().as_nanos() as u64;
    out
}

fn brick_cells(grid: &Grid3, b: [u32; 3], rule: CellRule, w: &mut Worker) -> Option<BrickMesh> {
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
    let n = BRICK_NODES;
    let mut local = [0u32; 12];
    // Inside bits of each node row of the brick, so that cells on one side are skipped with
    // a few bit operations.
    let mut inside = [0u16; BRICK_NODES * BRICK_NODES];
    for (r, bits) in inside.iter_mut().enumerate() {
        let row = &w.nodes[r * n..][..n];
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
            inside[y + n * z],
            inside[y + 1 + n * z],
            inside[y + n * (z + 1)],
            inside[y + 1 + n * (z + 1)],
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
                let v: [f32; 8] = std::array::from_fn(|c| {
                    let o = CORNERS[c];
                    w.nodes
                        [(x + o[0] as usize) + n * ((y + o[1] as usize) + n * (z + o[2] as usize))]
                });
                let cell_at = [base[0] + x, base[1] + y, base[2] + z];
                // The triangulation: cached when the faces alone decide it, else derived.
                w.tris.clear();
                w.extra.clear();
                let (key, _) = w.cell.key(config, || v, rule);
                let f = w.cell.flat_at(key);
                if f.len != 0 {
                    w.tris.extend_from_slice(&f.tris[..f.len as usize]);
                } else if let Some(c) = w.cell.cached_at(key) {
                    w.tris.extend_from_slice(&c.tris);
                    w.extra
                        .extend(c.extra.iter().map(|&mask| cell::centre(&v, mask)));
                } else {
                    w.cell.build(&v, rule);
                    w.tris.extend_from_slice(&w.cell.tris);
                    w.extra.extend_from_slice(&w.cell.extra);
                }
                if w.tris.is_empty() {
                    continue;
                }
                bm.surface_cells += 1;
                let extra_base = bm.positions.len() as u32;
                for &p in &w.extra {
                    bm.positions.push(world(grid, cell_at, p));
                    bm.keys.push(u64::MAX);
                    bm.ts.push(0.0);
                    bm.owner.push(0);
                }
                let mut used = 0u16;
                for t in &w.tris {
                    for &r in t {
                        if r < 12 {
                            used |= 1 << r;
                        }
                    }
                }
                let vd: [f64; 8] = v.map(|x| x as f64);
                while used != 0 {
                    let e = used.trailing_zeros() as usize;
                    used &= used - 1;
                    let o = CORNERS[EDGES[e][0]];
                    let ln = [x + o[0] as usize, y + o[1] as usize, z + o[2] as usize];
                    let axis = EDGE_AXIS[e];
                    let slot = (ln[0] + n * (ln[1] + n * ln[2])) * 3 + axis;
                    if w.slots[slot].0 == w.stamp {
                        local[e] = w.slots[slot].1;
                        continue;
                    }
                    let idx = bm.positions.len() as u32;
                    w.slots[slot] = (w.stamp, idx);
                    local[e] = idx;
                    let g = [0, 1, 2].map(|a| (base[a] + ln[a]) as u64);
                    let key = (g[0] + dims[0] * (g[1] + dims[1] * g[2])) * 3 + axis as u64;
                    let (t, p) = cell::crossing(&vd, e);
                    bm.positions.push(world(grid, cell_at, p));
                    bm.keys.push(key);
                    bm.ts.push(t);
                    // Half-open bricks, except that the last brick along an axis also owns
                    // the grid's last node plane.
                    let owner = (0..3).fold(0u8, |m, a| {
                        m | (((ln[a] == BRICK && base[a] + ln[a] != cells[a]) as u8) << a)
                    });
                    if (0..3).any(|a| a != axis && (g[a] == 0 || g[a] + 1 == dims[a])) {
                        bm.boundary_crossings += 1;
                    }
                    bm.owner.push(owner);
                    if owner == 0 && ln.contains(&0) {
                        bm.shared.push((key, idx));
                    }
                }
                for t in &w.tris {
                    bm.tris.push(t.map(|r| {
                        if r < 12 {
                            local[r as usize]
                        } else {
                            extra_base + (r as u32 - 12)
                        }
                    }));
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

/// World position of cell-local point `p` in the cell at node `c`, computed in f64 so that the
/// small offsets of tied crossings survive the rounding to f32.
fn world(grid: &Grid3, c: [usize; 3], p: Vec3) -> Vec3 {
    let o = grid.origin.as_dvec3();
    let h = grid.spacing.as_dvec3();
    let i = glam::DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) + p.as_dvec3();
    (o + i * h).as_vec3()
}

/// A brick's local-to-global vertex numbers, and its orphans as (key, local index).
type BrickMap = (Vec<u32>, Vec<(u64, u32)>);

fn merge(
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
                    (0..b.keys.len())
                        .filter(|&i| b.owner[i] == 0)
                        .map(|i| vertex_normal(src, grid, b, i, mode).to_array())
                        .collect()
                })
                .collect();
            per.into_iter().for_each(|v| normals.extend(v));
            for &(_, bi, li) in &orphans {
                normals.push(vertex_normal(src, grid, &bricks[bi], li, mode).to_array());
            }
            fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
            mesh.normals = normals;
        }
    }
    Ok((merge_s, t_normals.elapsed().as_secs_f64()))
}

/// Replaces zero normals (added vertices, vanishing gradients) by area-weighted face normals.
fn fill_zero_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]], normals: &mut [[f32; 3]]) {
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

fn vertex_normal(
    src: &dyn BrickSource,
    grid: &Grid3,
    b: &BrickMesh,
    i: usize,
    mode: NormalMode,
) -> Vec3 {
    if mode == NormalMode::Gradient {
        if let Some(g) = src.gradient(b.positions[i]) {
            return g.normalize_or_zero();
        }
    }
    let key = b.keys[i];
    if key == u64::MAX {
        return Vec3::ZERO;
    }
    let dims = grid.dims.map(|d| d as u64);
    let node = key / 3;
    let axis = (key % 3) as usize;
    let g = [
        node % dims[0],
        (node / dims[0]) % dims[1],
        node / (dims[0] * dims[1]),
    ]
    .map(|c| c as i64);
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
    let mut g1 = g;
    g1[axis] += 1;
    let t = b.ts[i];
    (cd(g) * (1.0 - t) + cd(g1) * t).normalize_or_zero()
}
