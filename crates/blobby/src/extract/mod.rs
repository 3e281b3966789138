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

mod blobs;
mod bricks;
pub mod cell;
mod continuation;
pub(crate) mod dense;
mod dual;
mod octree;
mod refine;
mod rule;
mod sampled;
mod squares;
mod tetra;
mod volume;

pub use blobs::BlobStats;
pub use squares::{Contours, marching_squares};
pub use volume::{
    Inside, VolumeOptions, extract_volume, extract_volume_into, extract_volume_stats,
};

use crate::field::Field;
use crate::grid::{Grid3, GridError, Resolution, human_bytes};
use crate::mesh::Mesh;
use crate::sample::{BRICK, BRICK_LEN, BrickSource, FieldSource};
use bricks::{Candidates, brick_dims, candidate_bricks, check_memory, fill_zero_normals};
use cell::CellRule;
use glam::Vec3;
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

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
    /// Marching tetrahedra, six per cube around its main diagonal (Bloomenthal): no
    /// ambiguous case, so closed and manifold; vertices also on face and body diagonals.
    Mt6,
    /// Marching tetrahedra, five per cube, mirrored between neighbouring cubes so that they
    /// share face diagonals: closed and manifold, fewer triangles than [`Method::Mt6`].
    Mt5,
    /// Regularised marching tetrahedra (Treece, Prager and Gee 1999): [`Method::Mt5`]'s mesh
    /// with the vertices near each grid node merged into one wherever that keeps the
    /// topology (edge collapses under the link condition): far fewer, better-shaped
    /// triangles, still closed and manifold.
    Rmt,
    /// Surface nets (Gibson): one vertex per component of a cell's surface, at the mean of
    /// its crossings, and a quad around every crossed grid edge (see `dual.rs`).
    SurfaceNets,
    /// Dual contouring (Ju et al.), manifold as in Schaefer, Ju and Warren: the vertices of
    /// [`Method::SurfaceNets`] placed where the tangent planes at their crossings meet best,
    /// so sharp edges and corners stay sharp.
    Dc,
    /// Continuation (Bloomenthal; Blender's metaball tessellator): Marching Cubes 33's cells,
    /// found by walking from the scene's seeds (element centres) to the surface and growing
    /// over it cell by cell, then from the blocks of cells no found surface enters that the
    /// field's bounds cannot rule out: the field is evaluated near the surface only. The mesh
    /// is [`Method::Mc33`]'s for every component found (see `continuation.rs` for what may be
    /// missed); on arrays and scans every component is found.
    Continuation,
    /// An adaptive octree (Bloomenthal; pruned by the field's bounds as in Fidget): cells as
    /// fine as the grid where the surface curves or may hide a feature, up to 8 grid cells
    /// across where it is flat, cut into tetrahedra that meet conformingly across cells of
    /// different sizes (no cracks), then marching tetrahedra (see `octree.rs`).
    Octree,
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
    pub const ALL: &[Method] = &[
        Method::Mc33,
        Method::Classic,
        Method::Mt6,
        Method::Mt5,
        Method::Rmt,
        Method::SurfaceNets,
        Method::Dc,
        Method::Continuation,
        Method::Octree,
    ];

    /// The name the command line and the documentation use.
    pub fn name(self) -> &'static str {
        match self {
            Method::Mc33 => "mc33",
            Method::Classic => "mc",
            Method::Mt6 => "mt6",
            Method::Mt5 => "mt5",
            Method::Rmt => "rmt",
            Method::SurfaceNets => "surface-nets",
            Method::Dc => "dc",
            Method::Continuation => "continuation",
            Method::Octree => "octree",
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
            Method::Classic
            | Method::Mt6
            | Method::Mt5
            | Method::Rmt
            | Method::SurfaceNets
            | Method::Dc
            | Method::Continuation
            | Method::Octree => closed,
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
    /// Look for the blobs a lattice misses because none of its nodes is inside them, from
    /// the field's seeds, and mesh them on a finer lattice (`blobs.rs`; every method but the
    /// dual ones). Default true; a field without seeds has none to find.
    pub find_blobs: bool,
    /// Steps of a bracketed root finder (Illinois) that move each vertex on a grid edge to
    /// the field's own root on that edge (`refine.rs`; Marching Cubes and continuation on
    /// fields, whose value between nodes is known). 0, the default, keeps the linear
    /// interpolation of the node values.
    pub refine_steps: u32,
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
            find_blobs: true,
            refine_steps: 0,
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
            .field("find_blobs", &self.find_blobs)
            .field("refine_steps", &self.refine_steps)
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
    /// The blobs between the lattice's nodes that were looked for ([`ExtractOptions::find_blobs`]).
    pub blobs: BlobStats,
    /// Vertices moved to the field's root on their edge ([`ExtractOptions::refine_steps`]).
    pub refined: u64,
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
    let marching = match opts.method {
        Method::Mc33 => Some(CellRule::Mc33),
        Method::Classic => Some(CellRule::Classic),
        _ => None,
    };
    if let Some(values) = src.dense_values() {
        // Row passes for Marching Cubes; the other rules run brick by brick over the array's
        // rows, which are checked for values that cannot be meshed either way.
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
    let Candidates {
        bricks: candidates,
        culled,
    } = candidate_bricks(src, nb);
    let mut stats = if marching.is_some() && use_dense(src, &grid, candidates.len(), opts)? {
        extract_sampled(src, &grid, nb, &candidates, &culled, opts, mesh)?
    } else {
        run_rule(src, &candidates, opts, mesh)?
    };
    let cells = match opts.method {
        Method::Mc33 | Method::Continuation => Some(CellRule::Mc33),
        Method::Classic => Some(CellRule::Classic),
        _ => None,
    };
    if cells.is_some() && opts.refine_steps > 0 {
        let t = std::time::Instant::now();
        let gradient = opts.normals == NormalMode::Gradient;
        stats.refined = refine::refine(src, opts.refine_steps, gradient, mesh);
        stats.normals_seconds += t.elapsed().as_secs_f64();
    }
    if opts.find_blobs {
        let t = std::time::Instant::now();
        // A few hundred evaluations a blob, within a tenth of the lattice's.
        let budget = (stats.evaluated.max(stats.surface_cells * 8) / 2560).max(64);
        if let Some(found) = recover_blobs(src, opts, budget, mesh)? {
            stats.blobs = found;
            stats.sample_seconds += t.elapsed().as_secs_f64();
        }
    }
    Ok(stats)
}

/// Meshes the blobs between the lattice's nodes (see `blobs.rs`) for the methods that claim
/// every body the lattice can resolve, each blob with the method's own cells: the octree's
/// finest leaves are Freudenthal's six tetrahedra, regularised tetrahedra's blobs stay the
/// five tetrahedra they start from. `None` for the dual methods, whose rules read past a
/// cell and so cannot run on a blob's masked lattice.
fn recover_blobs(
    src: &dyn BrickSource,
    opts: &ExtractOptions,
    budget: u64,
    mesh: &mut Mesh,
) -> Result<Option<BlobStats>, ExtractError> {
    let found = match opts.method {
        Method::Mc33 | Method::Continuation => {
            blobs::recover(src, &rule::Marching(CellRule::Mc33), opts, budget, mesh)
        }
        Method::Classic => {
            blobs::recover(src, &rule::Marching(CellRule::Classic), opts, budget, mesh)
        }
        Method::Mt6 | Method::Octree => {
            blobs::recover(src, &tetra::Tetra::six(), opts, budget, mesh)
        }
        Method::Mt5 | Method::Rmt => blobs::recover(src, &tetra::Tetra::five(), opts, budget, mesh),
        Method::SurfaceNets | Method::Dc => return Ok(None),
    };
    found.map(Some)
}

/// Runs `opts.method`'s rule on the brick driver over the bricks `candidates` of `src`.
fn run_rule(
    src: &dyn BrickSource,
    candidates: &[[u32; 3]],
    opts: &ExtractOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    match opts.method {
        Method::Mc33 => bricks::run(src, &rule::Marching(CellRule::Mc33), candidates, opts, mesh),
        Method::Classic => bricks::run(
            src,
            &rule::Marching(CellRule::Classic),
            candidates,
            opts,
            mesh,
        ),
        Method::Mt6 => bricks::run(src, &tetra::Tetra::six(), candidates, opts, mesh),
        Method::Mt5 => bricks::run(src, &tetra::Tetra::five(), candidates, opts, mesh),
        Method::Rmt => {
            let mut stats = bricks::run(src, &tetra::Tetra::five(), candidates, opts, mesh)?;
            stats.merge_seconds += bricks::regularise(src, opts, mesh);
            Ok(stats)
        }
        Method::SurfaceNets => {
            bricks::run(src, &dual::Dual { sharp: false }, candidates, opts, mesh)
        }
        Method::Dc => bricks::run(src, &dual::Dual { sharp: true }, candidates, opts, mesh),
        Method::Continuation => {
            continuation::run(src, &rule::Marching(CellRule::Mc33), candidates, opts, mesh)
        }
        Method::Octree => octree::run(src, opts, mesh),
    }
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
        normals.resize(mesh.positions.len(), [0.0; 3]);
        normals
            .par_chunks_mut(bricks::NORMALS_CHUNK)
            .zip(mesh.positions.par_chunks(bricks::NORMALS_CHUNK))
            .for_each(|(out, positions)| {
                let points: Vec<Vec3> = positions.iter().map(|&p| Vec3::from(p)).collect();
                if !bricks::gradient_normals(src, &points, out) {
                    for (o, &p) in out.iter_mut().zip(&points) {
                        *o = src
                            .gradient(p)
                            .unwrap_or(Vec3::ZERO)
                            .normalize_or_zero()
                            .to_array();
                    }
                }
            });
        fill_zero_normals(&mesh.positions, &mesh.triangles, &mut normals);
        mesh.normals = normals;
        stats.normals_seconds += t.elapsed().as_secs_f64();
    }
    stats.active_bricks = s.filled;
    stats.evaluated = s.filled * BRICK_LEN as u64;
    stats.sample_seconds += s.seconds;
    Ok(stats)
}
