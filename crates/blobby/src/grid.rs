//! Regular grids of sample nodes.
//!
//! A [`Grid3`] has `dims` nodes per axis, node `(i, j, k)` at `origin + (i, j, k) * spacing`.
//! Cells are the boxes between 2x2x2 nodes. Within a cell, corners and edges are numbered
//! once, here, for the whole library:
//!
//! ```text
//!            7 ---------6---------- 6          corner c = (x, y, z):
//!           /|                     /|            0 (0,0,0)  1 (1,0,0)
//!          7 |                    5 |            2 (1,1,0)  3 (0,1,0)
//!         /  11                  /  10           4 (0,0,1)  5 (1,0,1)
//!        4 ---------4---------- 5   |            6 (1,1,1)  7 (0,1,1)
//!        |   |                  |   |
//!        |   3 ---------2-------|-- 2          edges: 0 (0-1)  1 (1-2)  2 (3-2)  3 (0-3)
//!        8  /                   9  /                  4 (4-5)  5 (5-6)  6 (7-6)  7 (4-7)
//!        | 3                    | 1                   8 (0-4)  9 (1-5) 10 (2-6) 11 (3-7)
//!        |/                     |/
//!        0 ---------0---------- 1          x to the right, y into the page, z up
//! ```
//!
//! Every edge runs from its lower corner to its upper corner along +x, +y or +z.

use crate::field::Aabb;
use glam::Vec3;

/// Corner offsets `(x, y, z)` of the eight cell corners.
pub const CORNERS: [[u32; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [1, 1, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [1, 1, 1],
    [0, 1, 1],
];

/// The twelve cell edges as (lower corner, upper corner).
pub const EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [1, 2],
    [3, 2],
    [0, 3],
    [4, 5],
    [5, 6],
    [7, 6],
    [4, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// Axis (0 x, 1 y, 2 z) of each edge.
pub const EDGE_AXIS: [usize; 12] = [0, 1, 0, 1, 0, 1, 0, 1, 2, 2, 2, 2];

/// How finely to sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resolution {
    /// This many cells along the longest axis of the bounds.
    Cells(u32),
    /// Cubic cells of this size (world units).
    CellSize(f32),
}

/// Errors building a grid.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum GridError {
    /// The field has no finite bounds.
    #[error("the surface has no finite bounds (an unbounded plane?); give explicit bounds")]
    Unbounded,
    /// Nothing to sample.
    #[error("the surface is empty: its bounds contain no point")]
    Empty,
    /// Resolution out of range.
    #[error("invalid resolution: {0}")]
    Resolution(String),
    /// Too large.
    #[error(
        "a grid of {dims:?} nodes would need about {needed} of memory, more than the limit of {limit}"
    )]
    TooLarge {
        /// Nodes per axis.
        dims: [u64; 3],
        /// Human-readable size needed.
        needed: String,
        /// Human-readable limit.
        limit: String,
    },
}

/// Formats a byte count as KiB/MiB/GiB/TiB.
pub fn human_bytes(b: f64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = b;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    format!("{v:.1} {}", units[u])
}

/// Checks that 32-bit coordinates resolve cells of `cell` (the smallest step) at `reach`,
/// the largest distance of the grid from the origin along any axis: their step there (one
/// unit in the last place) must be at most 1/64 of a cell, or vertices would snap together
/// and the mesh collapse.
pub fn check_precision(reach: f64, cell: f64) -> Result<(), String> {
    let step = reach * f32::EPSILON as f64;
    if step * 64.0 <= cell {
        return Ok(());
    }
    Err(format!(
        "the grid reaches {reach:.6e} from the origin, where 32-bit coordinates step by \
             {step:.2e}, too coarse for its cells of {cell:.2e}: the mesh would collapse; move it \
             nearer the origin (a scan: --origin 0,0,0; a scene: translate its shapes)"
    ))
}

/// A regular grid of nodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid3 {
    /// Position of node (0, 0, 0).
    pub origin: Vec3,
    /// Distance between neighbouring nodes along each axis.
    pub spacing: Vec3,
    /// Nodes per axis (at least 2).
    pub dims: [u32; 3],
}

impl Grid3 {
    /// Largest node count per axis accepted.
    pub const MAX_DIM: u32 = 1 << 20;

    /// A grid covering `bounds` at `res`, with `margin` extra cells on every side.
    pub fn fit(bounds: &Aabb, res: Resolution, margin: u32) -> Result<Grid3, GridError> {
        if bounds.is_empty() {
            return Err(GridError::Empty);
        }
        if !bounds.is_finite() {
            return Err(GridError::Unbounded);
        }
        let size = bounds.size();
        if !size.is_finite() {
            return Err(GridError::Unbounded);
        }
        let longest = size.max_element().max(1e-6);
        let h = match res {
            Resolution::Cells(n) => {
                if n == 0 || n > Self::MAX_DIM {
                    return Err(GridError::Resolution(format!(
                        "{n} cells along the longest axis; expected 1 to {}",
                        Self::MAX_DIM
                    )));
                }
                longest / n as f32
            }
            Resolution::CellSize(h) => {
                if !(h.is_finite() && h > 0.0) {
                    return Err(GridError::Resolution(format!(
                        "cell size {h}; expected a positive finite number"
                    )));
                }
                h
            }
        };
        let cells = (size / h).ceil().max(Vec3::ONE);
        let mut dims = [0u64; 3];
        for a in 0..3 {
            let c = cells[a] as f64 + 2.0 * margin as f64;
            if c + 1.0 > Self::MAX_DIM as f64 {
                return Err(GridError::TooLarge {
                    dims: [
                        (cells.x as f64 + 2.0 * margin as f64 + 1.0) as u64,
                        (cells.y as f64 + 2.0 * margin as f64 + 1.0) as u64,
                        (cells.z as f64 + 2.0 * margin as f64 + 1.0) as u64,
                    ],
                    needed: human_bytes(
                        (cells.x as f64 + 1.0)
                            * (cells.y as f64 + 1.0)
                            * (cells.z as f64 + 1.0)
                            * 4.0,
                    ),
                    limit: format!("{} nodes per axis", Self::MAX_DIM),
                });
            }
            dims[a] = c as u64 + 1;
        }
        let extent = Vec3::new(
            dims[0] as f32 - 1.0,
            dims[1] as f32 - 1.0,
            dims[2] as f32 - 1.0,
        ) * h;
        let origin = bounds.center() - extent * 0.5;
        Ok(Grid3 {
            origin,
            spacing: Vec3::splat(h),
            dims: [dims[0] as u32, dims[1] as u32, dims[2] as u32],
        })
    }

    /// Number of cells per axis.
    pub fn cells(&self) -> [u32; 3] {
        [self.dims[0] - 1, self.dims[1] - 1, self.dims[2] - 1]
    }

    /// Total node count.
    pub fn node_count(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }

    /// World position of node `(i, j, k)` (fractional indices allowed).
    pub fn position(&self, i: f32, j: f32, k: f32) -> Vec3 {
        self.origin + Vec3::new(i, j, k) * self.spacing
    }

    /// The world box of the grid.
    pub fn bounds(&self) -> Aabb {
        Aabb::new(
            self.origin,
            self.position(
                self.dims[0] as f32 - 1.0,
                self.dims[1] as f32 - 1.0,
                self.dims[2] as f32 - 1.0,
            ),
        )
    }
}
