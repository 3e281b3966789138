//! Blobs between the nodes: the small bodies a lattice misses because none of its nodes is
//! inside them, found from the scene's seeds and meshed on a finer lattice.
//!
//! Blender's tessellator finds them because it starts from every element; a method that
//! samples a lattice does not see a blob of about a cell across that falls between nodes. For
//! each seed ([`BrickSource::seeds`]: element centres, the low points between weak elements)
//! whose nearest node and cell corners are all outside while the field is inside at the seed:
//! - halve the cell (up to [`MAX_SPLIT`] times, nested lattices) until a node near the seed is
//!   inside, and on until the blob holds [`MIN_NODES`] nodes (about four across);
//! - collect that node's inside region on the fine lattice (6-connected, up to [`MAX_NODES`]
//!   nodes); a region that reaches a node of the coarse lattice is there already;
//! - keep it only if it is apart from every surface of the coarse mesh: every coarse cell its
//!   fine cells lie in has its eight corners outside, so the new piece cannot touch or cross
//!   the rest;
//! - mesh the region's boundary on the fine lattice with the method's cells (the continuation
//!   driver, with nodes outside the region read as outside), a closed piece of its own.
//!
//! A blob smaller than a cell (nothing inside on the lattice of half cells near its seed), or
//! one that comes within a cell of another surface, stays missed; the counts are in
//! [`BlobStats`]. So does every blob when there are more candidates than the search's budget
//! (a tenth of the lattice's own evaluations): a grid much coarser than the elements makes
//! every element such a blob, and is better made finer.

use super::continuation::{Front, KeyMap};
use super::rule::Rule;
use super::{ExtractError, ExtractOptions};
use crate::grid::{CORNERS, Grid3};
use crate::mesh::Mesh;
use crate::sample::{BrickFill, BrickSource};
use glam::Vec3;

/// The most halvings of a cell.
pub(super) const MAX_SPLIT: u32 = 3;
/// The fewest inside nodes a blob is meshed with, lattices permitting (about 4 across).
pub(super) const MIN_NODES: usize = 32;
/// The most fine nodes in one blob's inside region.
pub(super) const MAX_NODES: usize = 1 << 16;

/// What the search for blobs between the nodes found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BlobStats {
    /// Seeds inside the surface with no inside node of the lattice next to them.
    pub candidates: u64,
    /// Blobs found and meshed on a finer lattice.
    pub added: u64,
    /// Blobs found but left out: within a cell of another surface, or too large a region.
    pub skipped: u64,
    /// Seeds inside whose blob is smaller than a cell (no node of a lattice of half cells
    /// near the seed is inside).
    pub too_small: u64,
    /// The search stopped at more candidates than its budget (the grid is much coarser than
    /// the elements); no blob was meshed.
    pub over_budget: bool,
}

/// The fine lattice's values, with the nodes outside one region read as outside.
struct Masked<'a> {
    src: &'a dyn BrickSource,
    grid: Grid3,
    region: &'a KeyMap<f32>,
    dims: [u64; 3],
}

impl Masked<'_> {
    fn key(&self, n: [i64; 3]) -> Option<u64> {
        (0..3)
            .all(|a| n[a] >= 0 && (n[a] as u64) < self.dims[a])
            .then(|| n[0] as u64 + self.dims[0] * (n[1] as u64 + self.dims[1] * n[2] as u64))
    }
}

impl BrickSource for Masked<'_> {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        let n = crate::sample::BRICK_NODES;
        self.fill_at(b.map(|v| v * crate::sample::BRICK as u32), n, out);
        BrickFill::classify(&out[..n * n * n])
    }

    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        let c = [i, j, k];
        let c: [i64; 3] = std::array::from_fn(|a| c[a].clamp(0, self.dims[a] as i64 - 1));
        if let Some(v) = self.key(c).and_then(|k| self.region.get(&k)) {
            return *v;
        }
        let p = self.grid.position(c[0] as f32, c[1] as f32, c[2] as f32);
        let v = self.src.value(p).unwrap_or(f32::MAX);
        // Inside, but another region's: outside for this one.
        if v < 0.0 { -v } else { v }
    }

    fn value(&self, p: Vec3) -> Option<f32> {
        self.src.value(p)
    }

    fn gradient(&self, p: Vec3) -> Option<Vec3> {
        self.src.gradient(p)
    }

    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) -> bool {
        self.src.gradients(points, out)
    }
}

/// Finds the blobs `src`'s lattice misses and appends their meshes (by `rule`'s cells) to
/// `mesh`. Only sources that know their values between nodes ([`BrickSource::value`]) and
/// give seeds have any.
///
/// The search costs a few hundred evaluations a blob: it stops, meshing none, once it has
/// more than `budget` candidates (a grid much coarser than the elements, whose every element
/// would be such a blob), and says so in [`BlobStats::over_budget`].
pub(super) fn recover<R: Rule>(
    src: &dyn BrickSource,
    rule: &R,
    opts: &ExtractOptions,
    budget: u64,
    mesh: &mut Mesh,
) -> Result<BlobStats, ExtractError> {
    let mut stats = BlobStats::default();
    let grid = *src.grid();
    if src.value(grid.origin).is_none() {
        return Ok(stats);
    }
    let mut seeds = Vec::new();
    src.seeds(&mut seeds);
    let cells = grid.cells();
    // Fine inside nodes already given to a blob, per level.
    let mut claimed: Vec<KeyMap<()>> = (0..=MAX_SPLIT).map(|_| KeyMap::default()).collect();
    // One seed per nearest node (many elements may share a centre, or a cell): the first.
    let d = grid.dims.map(|v| v as u64);
    let mut by_node: Vec<(u64, u32)> = seeds
        .iter()
        .enumerate()
        .filter_map(|(i, &p)| {
            let q = (p - grid.origin) / grid.spacing;
            if !q.is_finite() || (0..3).any(|a| q[a] < 0.0 || q[a] > cells[a] as f32) {
                return None;
            }
            let n = [0, 1, 2].map(|a| (q[a].round() as u64).min(cells[a] as u64));
            Some((n[0] + d[0] * (n[1] + d[1] * n[2]), i as u32))
        })
        .collect();
    by_node.sort_unstable();
    by_node.dedup_by_key(|s| s.0);
    by_node.sort_unstable_by_key(|s| s.1);
    let mut candidates = Vec::new();
    for &(_, i) in &by_node {
        let p = seeds[i as usize];
        let q = (p - grid.origin) / grid.spacing;
        let near = [0, 1, 2].map(|a| (q[a].round() as i64).min(cells[a] as i64));
        if src.node(near[0], near[1], near[2]) < 0.0 {
            continue;
        }
        if src.value(p).is_none_or(|v| v >= 0.0) {
            continue;
        }
        let low = [0, 1, 2].map(|a| (q[a].floor() as i64).min(cells[a] as i64 - 1));
        if CORNERS.iter().any(|o| {
            src.node(
                low[0] + o[0] as i64,
                low[1] + o[1] as i64,
                low[2] + o[2] as i64,
            ) < 0.0
        }) {
            continue;
        }
        stats.candidates += 1;
        if stats.candidates > budget {
            stats.over_budget = true;
            return Ok(stats);
        }
        candidates.push(p);
    }
    for p in candidates {
        match find_blob(src, &grid, p, &mut claimed) {
            Found::Region(level, region) => {
                let piece = mesh_region(src, &grid, level, &region, rule, opts)?;
                append(mesh, &piece);
                stats.added += 1;
            }
            Found::Claimed => {}
            Found::Skipped => stats.skipped += 1,
            Found::TooSmall => stats.too_small += 1,
        }
    }
    Ok(stats)
}

enum Found {
    /// The inside region at `level` halvings, node key to value.
    Region(u32, KeyMap<f32>),
    /// Another seed's blob, or one the lattice has already.
    Claimed,
    Skipped,
    TooSmall,
}

/// The grid `level` halvings finer than `grid`, on the same nodes.
fn fine_grid(grid: &Grid3, level: u32) -> Option<Grid3> {
    let m = 1u64 << level;
    let dims = grid.dims.map(|d| (d as u64 - 1) * m + 1);
    (dims.iter().all(|&d| d <= u32::MAX as u64) && dims.iter().product::<u64>() < 1 << 62).then(
        || Grid3 {
            origin: grid.origin,
            spacing: grid.spacing / m as f32,
            dims: dims.map(|d| d as u32),
        },
    )
}

fn find_blob(src: &dyn BrickSource, grid: &Grid3, p: Vec3, claimed: &mut [KeyMap<()>]) -> Found {
    for level in 1..=MAX_SPLIT {
        let Some(fine) = fine_grid(grid, level) else {
            return Found::TooSmall;
        };
        let m = 1i64 << level;
        let d = fine.dims.map(|v| v as u64);
        let key = |n: [i64; 3]| n[0] as u64 + d[0] * (n[1] as u64 + d[1] * n[2] as u64);
        let at = |n: [i64; 3]| fine.position(n[0] as f32, n[1] as f32, n[2] as f32);
        let value = |n: [i64; 3]| src.value(at(n)).unwrap_or(f32::MAX);
        let q = (p - fine.origin) / fine.spacing;
        let low = [0, 1, 2].map(|a| (q[a].floor() as i64).clamp(0, d[a] as i64 - 2));
        let near = [0, 1, 2].map(|a| (q[a].round() as i64).clamp(0, d[a] as i64 - 1));
        let start = std::iter::once(near)
            .chain(CORNERS.map(|o| {
                [
                    low[0] + o[0] as i64,
                    low[1] + o[1] as i64,
                    low[2] + o[2] as i64,
                ]
            }))
            .find(|&n| value(n) < 0.0);
        let Some(start) = start else {
            if level == 1 {
                // Nothing inside on a lattice of half cells: a blob smaller than a cell.
                return Found::TooSmall;
            }
            continue;
        };
        if claimed[level as usize].contains_key(&key(start)) {
            return Found::Claimed;
        }
        // The inside region, 6-connected, on the fine lattice.
        let mut region: KeyMap<f32> = KeyMap::default();
        let mut stack = vec![start];
        region.insert(key(start), value(start));
        while let Some(n) = stack.pop() {
            if (0..3).all(|a| n[a] % m == 0) {
                // A node of the coarse lattice inside: the blob is on the lattice already.
                return Found::Claimed;
            }
            for a in 0..3 {
                for s in [-1i64, 1] {
                    let mut c = n;
                    c[a] += s;
                    if c[a] < 0 || c[a] >= d[a] as i64 || region.contains_key(&key(c)) {
                        continue;
                    }
                    let v = value(c);
                    if v < 0.0 {
                        if region.len() >= MAX_NODES {
                            return Found::Skipped;
                        }
                        region.insert(key(c), v);
                        stack.push(c);
                    }
                }
            }
        }
        if region.len() < MIN_NODES && level < MAX_SPLIT {
            // Too few nodes to give the blob its shape: a finer lattice.
            continue;
        }
        // Apart from every coarse surface: the coarse cells of the fine cells around the
        // region have all their corners outside.
        let mut coarse: KeyMap<()> = KeyMap::default();
        let cd = grid.dims.map(|v| v as i64);
        for &k in region.keys() {
            let n = [k % d[0], (k / d[0]) % d[1], k / (d[0] * d[1])].map(|v| v as i64);
            for o in CORNERS {
                // The fine cells around node `n` have lower corners `n - o`.
                let c: [i64; 3] = std::array::from_fn(|a| (n[a] - o[a] as i64).max(0) / m);
                let c: [i64; 3] = std::array::from_fn(|a| c[a].min(cd[a] - 2));
                coarse.insert(
                    c[0] as u64 + cd[0] as u64 * (c[1] as u64 + cd[1] as u64 * c[2] as u64),
                    (),
                );
            }
        }
        for &k in coarse.keys() {
            let c = [
                k % cd[0] as u64,
                (k / cd[0] as u64) % cd[1] as u64,
                k / (cd[0] * cd[1]) as u64,
            ]
            .map(|v| v as i64);
            if CORNERS
                .iter()
                .any(|o| src.node(c[0] + o[0] as i64, c[1] + o[1] as i64, c[2] + o[2] as i64) < 0.0)
            {
                return Found::Skipped;
            }
        }
        for &k in region.keys() {
            claimed[level as usize].insert(k, ());
        }
        return Found::Region(level, region);
    }
    Found::TooSmall
}

/// The closed mesh of `region`'s boundary on the lattice `level` halvings finer than `grid`.
fn mesh_region<R: Rule>(
    src: &dyn BrickSource,
    grid: &Grid3,
    level: u32,
    region: &KeyMap<f32>,
    rule: &R,
    opts: &ExtractOptions,
) -> Result<Mesh, ExtractError> {
    let fine = fine_grid(grid, level).expect("the lattice the region was found on");
    let masked = Masked {
        src,
        grid: fine,
        region,
        dims: fine.dims.map(|v| v as u64),
    };
    let d = masked.dims;
    let cells = fine.cells().map(|c| c as i64);
    let mut front = Front::new(&masked, opts);
    let mut keys: Vec<u64> = region.keys().copied().collect();
    keys.sort_unstable();
    for k in keys {
        let n = [k % d[0], (k / d[0]) % d[1], k / (d[0] * d[1])].map(|v| v as i64);
        for o in CORNERS {
            let c: [i64; 3] = std::array::from_fn(|a| n[a] - o[a] as i64);
            if (0..3).all(|a| c[a] >= 0 && c[a] < cells[a]) {
                front.start(c)?;
            }
        }
    }
    let mut piece = Mesh::new();
    front.emit(rule, opts, &mut piece)?;
    Ok(piece)
}

/// Appends `piece` to `mesh` (normals too when both have them).
fn append(mesh: &mut Mesh, piece: &Mesh) {
    let base = mesh.positions.len() as u32;
    let normals = mesh.normals.len() == mesh.positions.len();
    mesh.positions.extend_from_slice(&piece.positions);
    if normals && piece.normals.len() == piece.positions.len() {
        mesh.normals.extend_from_slice(&piece.normals);
    } else {
        mesh.normals.clear();
    }
    mesh.triangles
        .extend(piece.triangles.iter().map(|t| t.map(|v| v + base)));
}
