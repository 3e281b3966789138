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

use super::cell::{CellPolygons, CellRule, centre};
use super::{ExtractError, ExtractOptions, ExtractStats, Method, NormalMode};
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

/// Packs the inside flags of up to 64 values into bits (bit `b` for `vals[b]`).
#[inline]
pub(crate) fn pack64<T: Copy>(vals: &[T], inside: impl Fn(T) -> bool) -> u64 {
    let mut bytes = [0u8; 64];
    for (b, &v) in bytes.iter_mut().zip(vals) {
        *b = inside(v) as u8;
    }
    let mut m = 0u64;
    for (c, ch) in bytes.chunks_exact(8).enumerate() {
        let x = u64::from_le_bytes([ch[0], ch[1], ch[2], ch[3], ch[4], ch[5], ch[6], ch[7]]);
        // Gathers the low bit of each byte into the top byte (no carries: the products'
        // exponents are distinct).
        m |= (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * c);
    }
    m
}

/// Bit `b` set when `vals[b] < t` (`below`) or `vals[b] > t` (not `below`), for up to 64
/// values, and whether every `|vals[b]| <= lim` (false for NaN): [`pack64`] for 32-bit floats,
/// with the check in the same pass. Where SSE4.1 is there, per sixteen values: four compares,
/// their masks narrowed to bytes by three packs and moved out in one byte-mask move; the check
/// keeps the largest `|v|` as an unsigned integer (for floats of one sign the bit patterns
/// order as the values do, and every NaN's lies above infinity's), compared once at the end.
#[inline]
pub(crate) fn pack64_f32(vals: &[f32], t: f32, below: bool, lim: f32) -> (u64, bool) {
    let within = |v: f32| v.abs() <= lim;
    let side = |v: f32| if below { v < t } else { v > t };
    #[cfg(all(target_arch = "x86_64", target_feature = "sse4.1"))]
    {
        use safe_arch::{bitand_m128i, cast_to_m128i_from_m128, cmp_gt_mask_m128};
        use safe_arch::{cmp_lt_mask_m128, load_unaligned_m128, max_u32_m128i, move_mask_i8_m128i};
        use safe_arch::{m128i, set_splat_m128};
        use safe_arch::{pack_i16_to_i8_m128i, pack_i32_to_i16_m128i, set_splat_i32_m128i};
        let tv = set_splat_m128(t);
        let abs = set_splat_i32_m128i(0x7fff_ffff);
        let mut top = set_splat_i32_m128i(0);
        // The compare's mask of four values; their |v| bits kept in `top`.
        let mut quad = |q: &[f32]| -> m128i {
            let v = load_unaligned_m128(q.try_into().unwrap_or(&[0.0; 4]));
            top = max_u32_m128i(top, bitand_m128i(cast_to_m128i_from_m128(v), abs));
            cast_to_m128i_from_m128(if below {
                cmp_lt_mask_m128(v, tv)
            } else {
                cmp_gt_mask_m128(v, tv)
            })
        };
        let sixteens = vals.chunks_exact(16);
        let rest = sixteens.remainder();
        let mut m = 0u64;
        let mut n = 0;
        for q in sixteens {
            let (a, b) = (quad(&q[..4]), quad(&q[4..8]));
            let (c, d) = (quad(&q[8..12]), quad(&q[12..]));
            let bytes =
                pack_i16_to_i8_m128i(pack_i32_to_i16_m128i(a, b), pack_i32_to_i16_m128i(c, d));
            m |= (move_mask_i8_m128i(bytes) as u64 & 0xffff) << n;
            n += 16;
        }
        // (`lim.abs()`: -0.0 admits what +0.0 does; a negative or NaN limit admits nothing.)
        let lanes: [u32; 4] = top.into();
        let mut ok =
            vals.len() < 16 || (lim >= 0.0 && lanes.iter().all(|&x| x <= lim.abs().to_bits()));
        for &v in rest {
            m |= (side(v) as u64) << n;
            ok &= within(v);
            n += 1;
        }
        (m, ok)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse4.1")))]
    {
        let ok = vals.iter().fold(true, |ok, &v| ok & within(v));
        (pack64(vals, side), ok)
    }
}

/// 16-bit integer samples for [`pack64_16`]: their order-preserving map to `i16`.
pub(crate) trait Lane16: Copy {
    /// `self` moved into `i16`'s range, order kept (`u16`: minus 32768).
    fn biased(self) -> i16;
    /// Eight samples, [`Lane16::biased`], in a vector.
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    fn load(q: [Self; 8]) -> safe_arch::m128i;
}

impl Lane16 for i16 {
    #[inline]
    fn biased(self) -> i16 {
        self
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[inline]
    fn load(q: [i16; 8]) -> safe_arch::m128i {
        q.into()
    }
}

impl Lane16 for u16 {
    #[inline]
    fn biased(self) -> i16 {
        (self ^ 0x8000) as i16
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[inline]
    fn load(q: [u16; 8]) -> safe_arch::m128i {
        safe_arch::bitxor_m128i(q.into(), safe_arch::set_splat_i16_m128i(i16::MIN))
    }
}

/// Bit `b` set when `lo <= vals[b].biased() <= hi`, for up to 64 samples: two compares per
/// eight samples and one byte-mask move per sixteen where SSE2 is there.
#[inline]
pub(crate) fn pack64_16<T: Lane16>(vals: &[T], lo: i16, hi: i16) -> u64 {
    let scalar = |v: T| (lo..=hi).contains(&v.biased());
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        use safe_arch::{bitor_m128i, cmp_gt_mask_i16_m128i, move_mask_i8_m128i};
        use safe_arch::{pack_i16_to_i8_m128i, set_splat_i16_m128i};
        let (lov, hiv) = (set_splat_i16_m128i(lo), set_splat_i16_m128i(hi));
        // The mask of the samples outside [lo, hi].
        let outside = |q: &[T]| {
            let v = T::load(std::array::from_fn(|i| q[i]));
            bitor_m128i(cmp_gt_mask_i16_m128i(lov, v), cmp_gt_mask_i16_m128i(v, hiv))
        };
        let sixteens = vals.chunks_exact(16);
        let rest = sixteens.remainder();
        let mut m = 0u64;
        let mut n = 0;
        for q in sixteens {
            let out = pack_i16_to_i8_m128i(outside(&q[..8]), outside(&q[8..]));
            m |= (!move_mask_i8_m128i(out) as u64 & 0xffff) << n;
            n += 16;
        }
        for &v in rest {
            m |= (scalar(v) as u64) << n;
            n += 1;
        }
        m
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        pack64(vals, scalar)
    }
}

/// Inside bits of a row of values, starting at bit `offset` (0 or 1) of `out`.
#[inline]
pub(crate) fn pack_row<T: Copy>(
    row: &[T],
    offset: usize,
    out: &mut [u64],
    inside: impl Fn(T) -> bool + Copy,
) {
    pack_row_with(row, offset, out, |chunk| pack64(chunk, inside));
}

/// [`pack_row`] with `pack` making the bits of each 64 values.
#[inline]
pub(crate) fn pack_row_with<T: Copy>(
    row: &[T],
    offset: usize,
    out: &mut [u64],
    mut pack: impl FnMut(&[T]) -> u64,
) {
    for (w, chunk) in row.chunks(64).enumerate() {
        let m = pack(chunk);
        if offset == 0 {
            out[w] = m;
        } else {
            out[w] |= m << offset;
            if let Some(next) = out.get_mut(w + 1) {
                *next |= m >> (64 - offset);
            }
        }
    }
}

/// How many rows ahead of the one being classified [`prefetch_row_ahead`] asks for.
const PREFETCH_ROWS: usize = 3;

/// Asks the cache for the row of `nx` values [`PREFETCH_ROWS`] rows after the one at `at` in
/// `data` (nothing past its end), one prefetch per 64-byte line. The classifying pass reads the
/// volume row after row, but does enough between rows that the hardware's prefetchers fall
/// behind, and they stop at each 4 KiB page: on blobs 256³ and 512³ on one thread this takes
/// 10 % to 15 % off the whole extraction.
#[inline]
pub(crate) fn prefetch_row_ahead<T>(data: &[T], at: usize, nx: usize) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    if let Some(ahead) = data.get(at + PREFETCH_ROWS * nx..at + (PREFETCH_ROWS + 1) * nx) {
        for x in ahead
            .iter()
            .step_by((64 / std::mem::size_of::<T>().max(1)).max(1))
        {
            safe_arch::prefetch_t0(x);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
    let _ = (data, at, nx);
}

/// Values already relative to the level, x fastest.
pub(crate) struct RelNodes<'a> {
    pub(crate) dims: [usize; 3],
    pub(crate) values: &'a [f32],
}

impl Nodes for RelNodes<'_> {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }

    #[inline]
    fn prefetch(&self, j: usize, k: usize) {
        let nx = self.dims[0];
        prefetch_row_ahead(self.values, (j + self.dims[1] * k) * nx, nx);
    }

    fn classify(&self, j: usize, k: usize, out: &mut [u64]) -> bool {
        let nx = self.dims[0];
        let at = (j + self.dims[1] * k) * nx;
        let row = &self.values[at..][..nx];
        prefetch_row_ahead(self.values, at, nx);
        let mut ok = true;
        pack_row_with(row, 0, out, |c| {
            let (m, good) = pack64_f32(c, 0.0, true, f32::MAX);
            ok &= good;
            m
        });
        ok
    }

    #[inline]
    fn rel(&self, i: usize, j: usize, k: usize) -> f32 {
        self.values[i + self.dims[0] * (j + self.dims[1] * k)]
    }
}

/// One of the 8 edge rows a cell row touches: x edges of its four node rows, y edges of the
/// rows at `dj = 0`, z edges of the rows at `dk = 0`.
const STREAM_ROW: [usize; 8] = [0, 1, 2, 3, 0, 2, 0, 1]; // node row: 0 (j,k) 1 (j+1,k) 2 (j,k+1) 3 (j+1,k+1)
const STREAM_AXIS: [usize; 8] = [0, 0, 0, 0, 1, 1, 2, 2];

/// For each cell edge, its stream and its offset along x (0 or 1).
const EDGE_STREAM: [[u8; 2]; 12] = {
    let mut out = [[0u8; 2]; 12];
    let mut e = 0;
    while e < 12 {
        let c = crate::grid::CORNERS[EDGES[e][0]];
        let axis = crate::grid::EDGE_AXIS[e];
        let row = (c[1] + 2 * c[2]) as usize;
        let mut s = 0;
        while s < 8 {
            if STREAM_ROW[s] == row && STREAM_AXIS[s] == axis {
                break;
            }
            s += 1;
        }
        assert!(s < 8, "an edge outside the streams");
        out[e] = [s as u8, c[0] as u8];
        e += 1;
    }
    out
};

/// Vertex numbers a cell's triangles can name: its 12 edges and at most 12 added vertices
/// (a tube's ring has fewer points than the cell's crossings), rounded up to a power of two.
const IDS: usize = 32;

/// The corners of a cell as (node row, x offset), in [`crate::grid::CORNERS`] order.
const CORNER_ROW: [(usize, usize); 8] = {
    let mut out = [(0, 0); 8];
    let mut c = 0;
    while c < 8 {
        let o = crate::grid::CORNERS[c];
        out[c] = ((o[1] + 2 * o[2]) as usize, o[0] as usize);
        c += 1;
    }
    out
};

thread_local! {
    static CELL: RefCell<CellPolygons> = RefCell::new(CellPolygons::default());
}

/// Word `w` of a cell row: the words of its four node rows, and what a cell needs of the
/// next words.
struct CellWord {
    /// Word `w` of each node row.
    rows: [u64; 4],
    /// Bit 0 of each node row's next word, at bit 1 (0 past the row's end).
    next: [u64; 4],
    /// The crossed cells.
    active: u64,
}

/// Word `w` of a cell row whose four node rows are `rows` (`w * 64` below `ncells`, the
/// cells per row): bit `b` stands for cell `64 w + b`.
#[inline]
fn cell_word(rows: [&[u64]; 4], w: usize, ncells: usize) -> CellWord {
    let words = rows.map(|r| r[w]);
    let next = rows.map(|r| r.get(w + 1).map_or(0, |&n| (n & 1) << 1));
    // Each cell's corners at dx = 0 and at dx = 1.
    let lo = words;
    let hi: [u64; 4] = std::array::from_fn(|r| (words[r] >> 1) | (next[r] << 62));
    let any = lo.iter().chain(&hi).fold(0, |a, &x| a | x);
    let all = lo.iter().chain(&hi).fold(u64::MAX, |a, &x| a & x);
    let mut active = any & !all;
    let first = w * 64;
    if ncells < first + 64 {
        active &= (1u64 << (ncells - first)) - 1;
    }
    CellWord {
        rows: words,
        next,
        active,
    }
}

/// The corners of the cells of a [`CellWord`], in [`crate::grid::CORNERS`] order: bit `b`
/// of each for cell `b`.
#[inline]
fn corner_planes(cw: &CellWord) -> [u64; 8] {
    std::array::from_fn(|c| {
        let (r, dx) = CORNER_ROW[c];
        if dx == 0 {
            cw.rows[r]
        } else {
            (cw.rows[r] >> 1) | (cw.next[r] << 62)
        }
    })
}

/// The cells of a [`CellWord`] whose triangles are not one polygon of every crossed edge
/// fanned from a corner (so `crossed edges - 2` triangles, no added vertex): those with an
/// ambiguous face, and those whose two signs are one body diagonal's two corners against the
/// other six (under the MC33 rule, the interior test decides them). The others' triangles are
/// the same under both rules (`simple_configurations_fan_one_polygon`).
#[inline]
fn complex_cells(cw: &CellWord) -> u64 {
    let p = corner_planes(cw);
    let mut out = 0;
    for f in super::cell::FACES {
        // Opposite corners alike, neighbours not.
        let (a, b, c, d) = (p[f[0]], p[f[1]], p[f[2]], p[f[3]]);
        out |= !((a ^ c) | (b ^ d)) & (a ^ b);
    }
    // The body diagonals (0, 6), (1, 7), (2, 4) and (3, 5), by which corners differ from
    // corner 0.
    let d: [u64; 8] = std::array::from_fn(|c| p[c] ^ p[0]);
    let d06 = d[1] & d[2] & d[3] & d[4] & d[5] & d[7];
    let d17 = d[1] & d[7] & !(d[2] | d[3] | d[4] | d[5]);
    let d24 = d[2] & d[4] & !(d[1] | d[3] | d[5] | d[7]);
    let d35 = d[3] & d[5] & !(d[1] | d[2] | d[4] | d[7]);
    out | (!d[6] & (d06 | d17 | d24 | d35))
}

/// The crossed edges of the cells in `cells` of a [`CellWord`], summed over the cells (each
/// edge counted once per cell it bounds).
#[inline]
fn crossed_edges(cw: &CellWord, cells: u64) -> u64 {
    let p = corner_planes(cw);
    crate::grid::EDGES
        .iter()
        .map(|&[a, b]| ((p[a] ^ p[b]) & cells).count_ones() as u64)
        .sum()
}

/// The sign configuration of [`CORNER_ROW`]'s order from the two corners of each node row
/// (bit `2 r + dx`: node row `r`, x offset `dx`).
const CONFIG_OF_ROW_BITS: [u8; 256] = {
    let mut out = [0u8; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = 0;
        while c < 8 {
            let (r, dx) = CORNER_ROW[c];
            if (n >> (2 * r + dx)) & 1 == 1 {
                out[n] |= 1 << c;
            }
            c += 1;
        }
        n += 1;
    }
    out
};

/// The row bits (the index of [`CONFIG_OF_ROW_BITS`]) of the cell at bit `b` of a
/// [`CellWord`].
#[inline]
fn row_bits_at(cw: &CellWord, b: usize) -> usize {
    // The two nodes of each row at b and b + 1 (the second from the next word when b = 63).
    let n = if b < 63 {
        let r = cw.rows.map(|x| x >> b);
        (r[0] & 3) | ((r[1] & 3) << 2) | ((r[2] & 3) << 4) | ((r[3] & 3) << 6)
    } else {
        let r: [u64; 4] = std::array::from_fn(|i| (cw.rows[i] >> 63) | cw.next[i]);
        r[0] | (r[1] << 2) | (r[2] << 4) | (r[3] << 6)
    };
    n as usize
}

/// [`CellPolygons::sign_table`] indexed by row bits instead of the configuration (`cell`
/// builds it on first use).
fn row_bits_table(rule: CellRule, cell: &mut CellPolygons) -> &'static [u64; 256] {
    static TABLES: OnceLock<[[u64; 256]; 2]> = OnceLock::new();
    let tables = TABLES.get_or_init(|| {
        [CellRule::Mc33, CellRule::Classic].map(|rule| {
            let by_config = cell.sign_table(rule);
            std::array::from_fn(|n| by_config[CONFIG_OF_ROW_BITS[n] as usize])
        })
    });
    &tables[(rule == CellRule::Classic) as usize]
}

/// Where the nodes lie: world position `origin + axes * (i, j, k)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame {
    pub(crate) origin: DVec3,
    /// Columns: the world step of one node along each index axis.
    pub(crate) axes: DMat3,
    /// Whether `axes` is diagonal (the usual case).
    aligned: bool,
    /// The diagonal of `axes`.
    scale: DVec3,
}

impl Frame {
    /// The frame of an axis-aligned grid.
    pub(crate) fn of_grid(grid: &Grid3) -> Frame {
        Frame::new(
            grid.origin.as_dvec3(),
            DMat3::from_diagonal(grid.spacing.as_dvec3()),
        )
    }

    /// The frame placing node `(i, j, k)` at `origin + axes * (i, j, k)`.
    pub(crate) fn new(origin: DVec3, axes: DMat3) -> Frame {
        let m = axes;
        let aligned = m.x_axis.y == 0.0
            && m.x_axis.z == 0.0
            && m.y_axis.x == 0.0
            && m.y_axis.z == 0.0
            && m.z_axis.x == 0.0
            && m.z_axis.y == 0.0;
        Frame {
            origin,
            axes,
            aligned,
            scale: DVec3::new(m.x_axis.x, m.y_axis.y, m.z_axis.z),
        }
    }

    #[inline]
    fn world(&self, p: DVec3) -> [f32; 3] {
        (self.origin + self.axes * p).as_vec3().to_array()
    }
}

/// A part's windows of the mesh's arrays, which its slabs write one after another: edge
/// vertices' positions and (when wanted) normals, and triangles; and its added vertices,
/// numbered after every edge vertex (see [`WinOut`]).
struct PartVertices<'a> {
    pos: Window<'a, [f32; 3]>,
    nrm: Window<'a, [f32; 3]>,
    tris: Window<'a, [u32; 3]>,
    /// Whether normals are written.
    normals: bool,
    xpos: Vec<[f32; 3]>,
    fix: Vec<usize>,
}

impl PartVertices<'_> {
    /// Maps the windows' memory ahead of their ends.
    #[inline]
    fn map_ahead(&mut self) {
        self.pos.map_ahead();
        if self.normals {
            self.nrm.map_ahead();
        }
        self.tris.map_ahead();
    }
}

/// The crossing parameter of an edge from its lower node (value `a`) to its upper node (`b`),
/// kept [`super::cell::TIE_OFFSET`] away from both: the same arithmetic as the cell rule's.
#[inline]
fn param(a: f32, b: f32) -> f32 {
    let (a, b) = (a as f64, b as f64);
    ((a / (a - b)) as f32).clamp(super::cell::TIE_OFFSET, 1.0 - super::cell::TIE_OFFSET)
}

/// Calls `f(i)` for every set bit `i` of the row of `words` words whose word `w` is
/// `mask(w)`, in order.
#[inline]
fn for_each_bit(words: usize, mask: impl Fn(usize) -> u64, mut f: impl FnMut(usize)) {
    for w in 0..words {
        let mut m = mask(w);
        while m != 0 {
            f(w * 64 + m.trailing_zeros() as usize);
            m &= m - 1;
        }
    }
}

/// The world position of the crossing at parameter `t` on the edge along axis `A` from node
/// `(i, j, k)`.
#[inline(always)]
fn crossing<const A: usize>(frame: &Frame, i: usize, j: usize, k: usize, t: f32) -> [f32; 3] {
    let (id, jd, kd, td) = (i as f64, j as f64, k as f64, t as f64);
    if frame.aligned {
        // One product per coordinate: the same numbers as the full transform, whose other
        // terms are zero.
        let (o, s) = (frame.origin, frame.scale);
        match A {
            0 => [
                (o.x + s.x * (id + td)) as f32,
                (o.y + s.y * jd) as f32,
                (o.z + s.z * kd) as f32,
            ],
            1 => [
                (o.x + s.x * id) as f32,
                (o.y + s.y * (jd + td)) as f32,
                (o.z + s.z * kd) as f32,
            ],
            _ => [
                (o.x + s.x * id) as f32,
                (o.y + s.y * jd) as f32,
                (o.z + s.z * (kd + td)) as f32,
            ],
        }
    } else {
        let mut p = DVec3::new(id, jd, kd);
        p[A] += td;
        frame.world(p)
    }
}

/// What the classifying pass needs to place the vertices it finds.
struct Placer<'a, N: Nodes> {
    nodes: &'a N,
    frame: &'a Frame,
    /// The normals' map from index space to world space, when normals are wanted.
    normals: Option<&'a DMat3>,
}

impl<N: Nodes> Placer<'_, N> {
    /// Pushes onto `v` the vertex at parameter `t` on the edge along axis `A` from node
    /// `(i, j, k)` (its parameter, where `v` is not direct).
    #[inline(always)]
    fn push<const A: usize>(&self, v: &mut PartVertices, i: usize, j: usize, k: usize, t: f32) {
        v.pos.push(crossing::<A>(self.frame, i, j, k, t));
        if let Some(map) = self.normals {
            v.nrm.push(self.normal::<A>(map, i, j, k, t));
        }
    }

    /// The normal at parameter `t` on the edge along axis `A` from node `(i, j, k)`, taken to
    /// world space by `map`.
    #[inline(always)]
    fn normal<const A: usize>(
        &self,
        map: &DMat3,
        i: usize,
        j: usize,
        k: usize,
        t: f32,
    ) -> [f32; 3] {
        let lo = [i, j, k];
        let mut hi = lo;
        hi[A] += 1;
        grid_normal(self.nodes, map, lo, hi, t).to_array()
    }

    /// Pushes onto `v` the vertices of the edges along axis `A` (1 or 2) from node row `a`,
    /// row `(j, k)`, to node row `b`, where their bits differ, with values `lo` and `hi`
    /// (by `i`).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn push_between<const A: usize>(
        &self,
        v: &mut PartVertices,
        a: &[u64],
        b: &[u64],
        j: usize,
        k: usize,
        lo: impl Fn(usize) -> f32,
        hi: impl Fn(usize) -> f32,
    ) {
        for_each_bit(
            a.len(),
            |w| a[w] ^ b[w],
            |i| self.push::<A>(v, i, j, k, param(lo(i), hi(i))),
        );
    }
}

/// How many of the edges across x between node rows `a` and `b` at the row's two ends
/// (`i = 0` and `i = nx - 1`) are crossed: those of their vertices that lie on the grid's
/// outer faces when the rows are not on one.
#[inline]
fn ends_crossed(a: &[u64], b: &[u64], nx: usize) -> u64 {
    let bit = |i: usize| ((a[i / 64] ^ b[i / 64]) >> (i % 64)) & 1;
    bit(0) + if nx > 1 { bit(nx - 1) } else { 0 }
}

/// The x-edge crossings of a node row's word `w` (edges past the row's last node clear).
#[inline]
fn x_edge_word(row: &[u64], w: usize, nx: usize) -> u64 {
    let next = row.get(w + 1).map_or(0, |&n| n << 63);
    let m = row[w] ^ ((row[w] >> 1) | next);
    let last = nx - 1; // edges 0..nx-1
    let lo = w * 64;
    if last >= lo + 64 {
        m
    } else if last <= lo {
        0
    } else {
        m & ((1u64 << (last - lo)) - 1)
    }
}

/// The bits of row `r` of a slab whose rows have states `st` (0 all outside, 1 all inside,
/// 2 both), the rows with both signs stored in `mixed` at `off`; `uniform` holds the bits of a
/// row all outside and of one all inside.
#[inline]
fn slab_row<'a>(
    st: &[u8],
    off: &[u32],
    mixed: &'a [u64],
    uniform: [&'a [u64]; 2],
    r: usize,
) -> &'a [u64] {
    let words = uniform[0].len();
    if st[r] == 2 {
        &mixed[off[r] as usize * words..][..words]
    } else if st[r] == 0 {
        uniform[0]
    } else {
        uniform[1]
    }
}

/// An estimate of the edge vertices of `nodes` (inside bits of rows of `words` words): the
/// crossed edges along x, y and z from 512 node rows (and the rows after them along y and
/// z), scaled to all rows. For sizing arrays, not a bound (0 when a value cannot be meshed).
#[cfg(test)]
fn estimate_vertices<N: Nodes>(nodes: &N, words: usize) -> f64 {
    estimate_slab_vertices(nodes, words, 512).map_or(0.0, |v| v.iter().sum())
}

/// An estimate of the edge vertices of each slab of `nodes` (inside bits of rows of `words`
/// words): the crossed edges along x, y and z from `samples` node rows (and the rows after
/// them along y and z), scaled to all rows. The rows' `(j, k)` follow a low-discrepancy
/// sequence (Roberts' R2), so that a surface repeating along y or z is not sampled at a few
/// phases only, nor along one line of them; taken in parallel. For sizing arrays and
/// splitting work, not a bound; `None` when a sampled value cannot be meshed.
fn estimate_slab_vertices<N: Nodes>(nodes: &N, words: usize, samples: usize) -> Option<Vec<f64>> {
    let [nx, ny, nz] = nodes.dims();
    let nrows = ny * nz;
    let crossed = |a: &[u64], b: &[u64]| -> u64 {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a ^ b).count_ones() as u64)
            .sum()
    };
    let sample = |rows: &mut [Vec<u64>; 3], q: usize| -> Option<(usize, u64)> {
        // The plastic number's powers: R2's steps.
        let (a, b) = (0.754_877_666_246_693, 0.569_840_290_998_053);
        let at = |step: f64, n: usize| {
            (((0.5 + q as f64 * step).fract() * n as f64) as usize).min(n.saturating_sub(1))
        };
        let (j, k) = (at(a, ny), at(b, nz));
        let [here, along_y, along_z] = rows;
        if !nodes.classify(j, k, here) {
            return None;
        }
        let mut found = (0..words)
            .map(|w| x_edge_word(here, w, nx).count_ones() as u64)
            .sum::<u64>();
        if j + 1 < ny && nodes.classify(j + 1, k, along_y) {
            found += crossed(here, along_y);
        }
        if k + 1 < nz && nodes.classify(j, k + 1, along_z) {
            found += crossed(here, along_z);
        }
        Some((k / SLAB, found))
    };
    let samples = samples.min(nrows).max(1);
    let found: Option<Vec<(usize, u64)>> = (0..samples)
        .into_par_iter()
        .with_min_len(64)
        .map_init(
            || [vec![0u64; words], vec![0u64; words], vec![0u64; words]],
            sample,
        )
        .collect();
    let scale = nrows as f64 / samples as f64;
    let mut per_slab = vec![0.0; nz.div_ceil(SLAB)];
    for (s, f) in found? {
        per_slab[s] += f as f64 * scale;
    }
    Some(per_slab)
}

/// Per-slab results of the counting pass.
#[derive(Clone, Copy, Default)]
struct SlabCount {
    tris: u64,
    extra: u64,
    rows_vertices: u64,
}

/// The corner values of cell `(i, j, k)`, in [`crate::grid::CORNERS`] order.
#[inline]
fn corner_values<N: Nodes>(nodes: &N, i: usize, j: usize, k: usize) -> [f32; 8] {
    std::array::from_fn(|c| {
        let o = crate::grid::CORNERS[c];
        nodes.rel(i + o[0] as usize, j + o[1] as usize, k + o[2] as usize)
    })
}

/// From how many crossed cells on a word [`count_cells`] counts the simple ones' triangles
/// word-wise (see [`complex_cells`]).
const WORDWISE_CELLS: u64 = 4;

/// Adds the crossed cells of cell row `(j, k)`, with node rows `rows` (the bits of node rows
/// `(j, k)`, `(j + 1, k)`, `(j, k + 1)` and `(j + 1, k + 1)`), and their triangles and added
/// vertices to `sc`.
fn count_cells<N: Nodes>(
    nodes: &N,
    cell: &mut CellPolygons,
    rule: CellRule,
    rows: [&[u64]; 4],
    j: usize,
    k: usize,
    sc: &mut SlabCount,
) {
    let ncells = nodes.dims()[0] - 1;
    let table = row_bits_table(rule, cell);
    for w in 0..ncells.div_ceil(64) {
        let cw = cell_word(rows, w, ncells);
        let mut active = cw.active;
        if active == 0 {
            continue;
        }
        let crossed = active.count_ones() as u64;
        if crossed >= WORDWISE_CELLS {
            // The simple cells' triangles from their crossed edges, all at once; the
            // others one by one.
            let complex = complex_cells(&cw) & active;
            let simple = active & !complex;
            sc.tris += crossed_edges(&cw, simple) - 2 * simple.count_ones() as u64;
            active = complex;
        }
        while active != 0 {
            let b = active.trailing_zeros() as usize;
            active &= active - 1;
            let n = row_bits_at(&cw, b);
            let packed = table[n];
            if packed != 0 {
                sc.tris += packed & 15;
                continue;
            }
            let i = w * 64 + b;
            let config = CONFIG_OF_ROW_BITS[n];
            let (key, loaded) = cell.key(config, || corner_values(nodes, i, j, k), rule);
            let packed = cell.flat_word(key);
            if packed != 0 {
                sc.tris += packed & 15;
                continue;
            }
            let (nt, ne) = match cell.cached_at(key).ok_or(loaded) {
                Ok(c) => (c.tris.len(), c.extra.len()),
                Err(v) => {
                    let v = v.unwrap_or_else(|| corner_values(nodes, i, j, k));
                    let nt = cell.build(&v, rule);
                    (nt, cell.extra.len())
                }
            };
            sc.tris += nt as u64;
            sc.extra += ne as u64;
        }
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
    let dims = nodes.dims();
    let [nx, ny, nz] = dims;
    let flip = frame.axes.determinant() < 0.0;
    let normal_map = frame.axes.inverse().transpose();
    let with_normals = matches!(opts.normals, NormalMode::Gradient | NormalMode::Grid);
    let rule = match opts.method {
        Method::Mc33 => CellRule::Mc33,
        Method::Classic => CellRule::Classic,
    };
    let words = nx.div_ceil(64);
    let slab_rows = ny * SLAB;
    let nslabs = nz.div_ceil(SLAB);
    let parts = parts.clamp(1, nslabs);
    // A slab's bits (and the next slab's first layer), row states, offsets and starts, for
    // each part, and the bits the counting pass keeps, before anything is allocated.
    let book = (parts * (slab_rows + ny) + ny * nz) as f64 * (words as f64 * 8.0 + 17.0);
    if book > opts.memory_limit as f64 {
        return Err(ExtractError::Grid(GridError::TooLarge {
            dims: dims.map(|d| d as u64),
            needed: human_bytes(book),
            limit: human_bytes(opts.memory_limit as f64),
        })
        .into());
    }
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
        rule,
        flip,
        uniform: [&zeros, &ones],
        found: AtomicU64::new(0),
        too_large: AtomicBool::new(false),
        bad: AtomicBool::new(false),
        done: AtomicU64::new(0),
        steps: AtomicU64::new(nslabs as u64),
        sample_ns: AtomicU64::new(0),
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

    // Pass 1: the slabs of every part but the last counted (edge vertices, triangles), in
    // parallel, so that every part but the first knows its first vertex and triangle.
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
                let c = count_slab(&sh, s, bits, states);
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
    let per_part = |f: fn(&SlabCount) -> u64| -> Vec<usize> {
        bounds[..parts]
            .windows(2)
            .map(|b| counts[b[0]..b[1]].iter().map(|c| f(c) as usize).sum())
            .collect()
    };
    let vsizes = per_part(|c| c.rows_vertices);
    let tsizes = per_part(|c| c.tris);
    let (exact_v, exact_t) = (vsizes.iter().sum::<usize>(), tsizes.iter().sum::<usize>());
    let counted_extra: u64 = counts.iter().map(|c| c.extra).sum();
    if exact_v as u64 + counted_extra > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(exact_v as u64 + counted_extra).into());
    }
    let per_vertex = if with_normals { 24.0 } else { 12.0 };
    let limit = opts.memory_limit as f64;
    if (exact_v as f64 + counted_extra as f64) * per_vertex + exact_t as f64 * 12.0 > limit {
        return Err(ExtractError::OutputTooLarge {
            triangles: exact_t as u64,
            limit: human_bytes(limit),
        }
        .into());
    }

    // Room for the vertices and triangles the counts give and the estimate expects of the
    // last part. (Growing by doubling would move the mesh's arrays again and again, into
    // memory never touched.) Where the room cannot be had or the estimate falls short, the
    // last part's excess is appended after.
    let mapped = [
        Mapped::of(&mesh.positions),
        Mapped::of(&mesh.normals),
        Mapped::of(&mesh.triangles),
    ];
    mesh.positions.clear();
    mesh.normals.clear();
    mesh.triangles.clear();
    let expected: f64 = slab_vertices[counted..].iter().sum::<f64>() * room;
    let fit = |n: f64, size: f64| n.min(limit / size) as usize;
    let room_v = fit(expected, per_vertex);
    let _ = mesh.positions.try_reserve_exact(exact_v + room_v);
    let nsizes = if with_normals {
        let _ = mesh.normals.try_reserve_exact(exact_v + room_v);
        vsizes.clone()
    } else {
        vec![0; vsizes.len()]
    };
    let _ = mesh
        .triangles
        .try_reserve_exact(exact_t + fit(2.0 * expected, 12.0));

    // Pass 2: every part, in parallel, slab after slab, in one pass over its samples:
    // classify each node row, place the vertex of every crossed edge while its samples are in
    // cache (x and y edges from the row just read and the one before, z edges from the row
    // one layer back), and write the triangles of each cell row once its four node rows are
    // classified (those of a slab's last cell layer, which needs the next slab's first vertex
    // numbers, once the slab's vertices are all placed). A slab's edge vertices are numbered
    // in the order they are found: per node row just read, its x edges', the y edges' of the
    // row before, the z edges' of the row one layer back; each node row's edges along each
    // axis in one run, in order of `i`. Added vertices follow every edge vertex.
    let ranges: Vec<std::ops::Range<usize>> = bounds.windows(2).map(|b| b[0]..b[1]).collect();
    let (((outs, nrm_exact), tri_exact), pos_exact) =
        crate::mem::fill_windows(&mut mesh.positions, mapped[0], &vsizes, |pos| {
            crate::mem::fill_windows(&mut mesh.normals, mapped[1], &nsizes, |nrm| {
                crate::mem::fill_windows(&mut mesh.triangles, mapped[2], &tsizes, |tris| {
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
                            let (cells, boundary) = fused_part(&sh, slabs, &kept, &mut v);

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
            limit: human_bytes(limit),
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

    // The added vertices follow the edge vertices, part after part.
    let edge_vertices = mesh.positions.len();
    let extra_vertices: usize = outs.iter().map(|o| o.xpos.len()).sum();
    let vertices = (edge_vertices + extra_vertices) as u64;
    if vertices > u32::MAX as u64 {
        return Err(ExtractError::TooManyVertices(vertices).into());
    }
    let triangles = mesh.triangles.len() as u64;
    if vertices as f64 * per_vertex + triangles as f64 * 12.0 > limit {
        return Err(ExtractError::OutputTooLarge {
            triangles,
            limit: human_bytes(limit),
        }
        .into());
    }
    let mut xbase = edge_vertices as u32;
    for o in &outs {
        for &f in &o.fix {
            mesh.triangles[f / 3][f % 3] += xbase;
        }
        xbase += o.xpos.len() as u32;
        mesh.positions.extend_from_slice(&o.xpos);
    }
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
    let stats = ExtractStats {
        cells: ((nx - 1) * (ny - 1) * (nz - 1)) as u64,
        active_bricks: 0,
        evaluated: (nx * ny * nz) as u64,
        surface_cells: outs.iter().map(|o| o.cells).sum(),
        sample_seconds: sh.sample_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        polygonize_seconds: count_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        merge_seconds: 0.0,
        normals_seconds: t_normals.elapsed().as_secs_f64(),
        row_passes: true,
        boundary_crossings: outs.iter().map(|o| o.boundary).sum(),
    };
    Ok(stats)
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
    sample_ns: AtomicU64,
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

/// The inside bits of a slab's node rows, kept from the counting pass for the writing pass:
/// per row its state (0 all outside, 1 all inside, 2 both), and for those with both signs,
/// their place in `mixed`.
#[derive(Default)]
struct SlabBits {
    st: Vec<u8>,
    off: Vec<u32>,
    mixed: Vec<u64>,
}

/// The edge vertices, triangles and added vertices of slab `s` (its node layers, and the next
/// slab's first for its top z edges and cells), counted from its samples as the writing pass
/// will write them, and the bits of its rows; `bits` and `states` are scratch. `None` where a
/// value cannot be meshed.
fn count_slab<N: Nodes>(
    sh: &Shared<'_, N>,
    s: usize,
    bits: &mut Vec<u64>,
    states: &mut Vec<u8>,
) -> Option<(SlabCount, SlabBits)> {
    let nodes = sh.nodes;
    let [nx, ny, nz] = nodes.dims();
    let words = nx.div_ceil(64);
    let k0 = s * SLAB;
    let k1 = (k0 + SLAB).min(nz);
    let layers = k1 - k0 + (k1 < nz) as usize;
    bits.resize(layers * ny * words, 0);
    states.resize(layers * ny, 0);
    for (r, row) in bits.chunks_exact_mut(words).enumerate() {
        if !nodes.classify(r % ny, k0 + r / ny, row) {
            sh.bad.store(true, Ordering::Relaxed);
            return None;
        }
        states[r] = sh.row_state(row);
    }
    let row = |r: usize| &bits[r * words..][..words];
    let own = (k1 - k0) * ny;
    let mut kept = SlabBits {
        st: states[..own].to_vec(),
        off: vec![0; own],
        mixed: Vec::new(),
    };
    let mixed = kept.st.iter().filter(|&&x| x == 2).count();
    kept.mixed.reserve_exact(mixed * words);
    for r in 0..own {
        if states[r] == 2 {
            kept.off[r] = (kept.mixed.len() / words) as u32;
            kept.mixed.extend_from_slice(row(r));
        }
    }
    let crossed = |a: usize, b: usize| -> u64 {
        if states[a] != states[b] || states[a] == 2 {
            let (a, b) = (row(a), row(b));
            (0..words).map(|w| (a[w] ^ b[w]).count_ones() as u64).sum()
        } else {
            0
        }
    };
    let mut sc = SlabCount::default();
    for r in 0..(k1 - k0) * ny {
        if states[r] == 2 {
            let x = row(r);
            sc.rows_vertices += (0..words)
                .map(|w| x_edge_word(x, w, nx).count_ones() as u64)
                .sum::<u64>();
        }
        if r % ny > 0 {
            sc.rows_vertices += crossed(r - 1, r);
        }
    }
    for r in ny..layers * ny {
        sc.rows_vertices += crossed(r - ny, r);
    }
    CELL.with(|cell| {
        let mut cell = cell.borrow_mut();
        for k in 0..layers - 1 {
            for j in 0..ny - 1 {
                let r = k * ny + j;
                let quad = [r, r + 1, r + ny, r + ny + 1];
                let st = quad.map(|r| states[r]);
                if st[0] != 2 && st.iter().all(|&x| x == st[0]) {
                    continue;
                }
                let rows = quad.map(row);
                count_cells(nodes, &mut cell, sh.rule, rows, j, k0 + k, &mut sc);
            }
        }
    });
    Some((sc, kept))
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
    let place = &sh.place;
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
                // Stop once the vertices found so far (position and normal) would outgrow
                // the memory limit.
                let held = v.pos.len() as u64;
                let total =
                    sh.found.fetch_add(held - reported, Ordering::Relaxed) + (held - reported);
                reported = held;
                let tri_bytes = v.tris.len() as u64 * 12;
                if total.saturating_mul(24).saturating_add(tri_bytes) > sh.opts.memory_limit
                    || sh.too_large.load(Ordering::Relaxed)
                {
                    sh.too_large.store(true, Ordering::Relaxed);
                    return;
                }
                if sh.bad.load(Ordering::Relaxed) {
                    // Another part found a value that cannot be meshed.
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
                    // The bits of row `rr` of this slab, stored or uniform.
                    let stored = |rr| slab_row(&st, &off, &mixed, sh.uniform, rr);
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
                                |w| x_edge_word(&cur, w, nx),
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
                                place.push_between::<1>(v, lower, &cur, j - 1, k, back, &here);
                                boundary += if on_k {
                                    (here_at(v) - start[r - 1][1]) as u64
                                } else {
                                    ends_crossed(lower, &cur, nx)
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
                            place.push_between::<2>(v, lower, &cur, j, k - 1, back, here);
                            boundary += if on_j {
                                (here_at(v) - start[rb][2]) as u64
                            } else {
                                ends_crossed(lower, &cur, nx)
                            };
                        }
                    }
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
                // The last cell layer, now that the slab's vertices are all placed: the next
                // slab's first layer numbers its x and y edges' vertices from here on, per
                // row its x edges' then the y edges' of the row before.
                let top_row = |j: usize| &top_bits[j * words..][..words];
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
                let k = k1 - 1;
                let mut out = WinOut {
                    tris: &mut v.tris,
                    xpos: &mut v.xpos,
                    fix: &mut v.fix,
                };
                for j in 0..ny - 1 {
                    let r0 = (k - k0) * ny + j;
                    let states = [st[r0], st[r0 + 1], top_state[j], top_state[j + 1]];
                    if states.iter().all(|&x| x == states[0]) && states[0] != 2 {
                        continue;
                    }
                    let stored = |rr| slab_row(&st, &off, &mixed, sh.uniform, rr);
                    let rows = [stored(r0), stored(r0 + 1), top_row(j), top_row(j + 1)];
                    let (a, b) = (start[r0], start[r0 + 1]);
                    let at = before as u32;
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
                    let c = &mut cell;
                    cells += emit_row(flip, nodes, frame, c, rule, rows, sbase, j, k, &mut out);
                }
            }
            sh.sample_ns
                .fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
            sh.step();
        }
    });
    (cells, boundary)
}

/// Central differences at nodes `lo` and `hi`, interpolated at `t` and taken to world
/// space by `normal_map` (zero where they vanish).
fn grid_normal<N: Nodes>(
    nodes: &N,
    normal_map: &DMat3,
    lo: [usize; 3],
    hi: [usize; 3],
    t: f32,
) -> Vec3 {
    let d = nodes.dims();
    let cd = |g: [usize; 3]| {
        let mut v = Vec3::ZERO;
        for a in 0..3 {
            let mut p = g;
            let mut m = g;
            p[a] = (g[a] + 1).min(d[a] - 1);
            m[a] = g[a].saturating_sub(1);
            v[a] = (nodes.rel(p[0], p[1], p[2]) - nodes.rel(m[0], m[1], m[2])) * 0.5;
        }
        v
    };
    let g = cd(lo) * (1.0 - t) + cd(hi) * t;
    (*normal_map * g.as_dvec3()).as_vec3().normalize_or_zero()
}

/// Where the triangles and added vertices of the cells go (a part's window of the mesh's
/// triangles: [`WinOut`]).
trait CellOut {
    /// Writes the first `n` triangles of the packed inline triangulation `w` (see
    /// [`CellPolygons::flat_word`]), each corner as its vertex number in `ids`; `FLIP`
    /// reverses them.
    fn packed<const FLIP: bool>(&mut self, n: usize, w: u64, ids: &[u32; IDS]);
    /// Writes `n` triangles (at most four) whose corners' vertex numbers are
    /// `corners[3 t..3 t + 3]`, already in the order to write.
    fn corners(&mut self, n: usize, corners: &[u32; 16]);
    /// Writes the cell triangles `tris`, each corner as its vertex number in `ids` (the
    /// added vertices' at 12 on); `FLIP` reverses them.
    fn tris<const FLIP: bool>(&mut self, tris: &[[u8; 3]], ids: &[u32; IDS]);
    /// Adds a vertex at world position `p`; returns the number the cell's triangles give it.
    fn extra(&mut self, p: [f32; 3]) -> u32;
}

/// A part's windows of the triangles, and its added vertices. These follow every edge
/// vertex, whose count is not known yet: a triangle corner naming one holds its place among
/// the part's, and `fix` the corner (`3 * triangle + corner`, in the mesh's array), for its
/// number to be moved once it is.
struct WinOut<'a, 'b> {
    tris: &'a mut Window<'b, [u32; 3]>,
    xpos: &'a mut Vec<[f32; 3]>,
    fix: &'a mut Vec<usize>,
}

impl CellOut for WinOut<'_, '_> {
    #[inline(always)]
    fn packed<const FLIP: bool>(&mut self, n: usize, w: u64, ids: &[u32; IDS]) {
        let corners = |t: usize| {
            let c = w >> (4 + 12 * t);
            let g = [c, c >> 4, c >> 8].map(|x| ids[(x & 15) as usize]);
            if FLIP { [g[0], g[2], g[1]] } else { g }
        };
        if n <= 4 {
            // Four triangles whatever the count, without a branch on it: those past the
            // count are overwritten by the next cells.
            self.tris
                .push_first(&[corners(0), corners(1), corners(2), corners(3)], n);
        } else {
            for t in 0..n {
                self.tris.push(corners(t));
            }
        }
    }

    #[inline(always)]
    fn corners(&mut self, n: usize, c: &[u32; 16]) {
        // The corners are the first four triangles' already.
        self.tris.push_first(&c.as_chunks::<3>().0[..4], n);
    }

    #[inline(always)]
    fn tris<const FLIP: bool>(&mut self, tris: &[[u8; 3]], ids: &[u32; IDS]) {
        for t in tris {
            let t = if FLIP { [t[0], t[2], t[1]] } else { *t };
            let at = self.tris.end();
            for (c, &x) in t.iter().enumerate() {
                if x as usize % IDS >= 12 {
                    self.fix.push(3 * at + c);
                }
            }
            self.tris.push(t.map(|x| ids[x as usize % IDS]));
        }
    }

    #[inline(always)]
    fn extra(&mut self, p: [f32; 3]) -> u32 {
        self.xpos.push(p);
        (self.xpos.len() - 1) as u32
    }
}

/// Writes into `out` the triangles (and added vertices) of the crossed cells of cell row
/// `(j, k)`, whose four node rows are `rows` (as for [`count_cells`]) and the first vertex
/// of whose eight edge streams (x edges of the four rows, y edges of rows 0 and 2, z edges
/// of rows 0 and 1) is `sbase`; `flip` reverses the triangles. Returns the crossed cells.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn emit_row<N: Nodes, O: CellOut>(
    flip: bool,
    nodes: &N,
    frame: &Frame,
    cell: &mut CellPolygons,
    rule: CellRule,
    rows: [&[u64]; 4],
    sbase: [u32; 8],
    j: usize,
    k: usize,
    out: &mut O,
) -> u64 {
    let row = CellRow {
        nodes,
        frame,
        rule,
        rows,
        sbase,
        j,
        k,
    };
    #[cfg(target_arch = "x86_64")]
    if simd::available() {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has the features `emit_row_v4` is compiled for.
        return unsafe {
            if flip {
                emit_row_v4::<true, N, O>(row, cell, out)
            } else {
                emit_row_v4::<false, N, O>(row, cell, out)
            }
        };
    }
    if flip {
        emit_row_with::<true, false, N, O>(row, cell, out)
    } else {
        emit_row_with::<false, false, N, O>(row, cell, out)
    }
}

/// What [`emit_row`] is given of a cell row, passed on whole to the code it chooses.
struct CellRow<'a, N> {
    nodes: &'a N,
    frame: &'a Frame,
    rule: CellRule,
    rows: [&'a [u64]; 4],
    sbase: [u32; 8],
    j: usize,
    k: usize,
}

/// [`emit_row`] compiled for AVX-512 (with its vector popcount), the inline
/// triangulations' vertex numbers found by vector ranks and permutes ([`simd::corners`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vpopcntdq")]
fn emit_row_v4<const FLIP: bool, N: Nodes, O: CellOut>(
    row: CellRow<'_, N>,
    cell: &mut CellPolygons,
    out: &mut O,
) -> u64 {
    emit_row_with::<FLIP, true, N, O>(row, cell, out)
}

/// The body of [`emit_row`]; with `SIMD` (only inside [`emit_row_v4`]) a cell with an
/// inline triangulation of at most four triangles takes its corners' vertex numbers from
/// [`simd::corners`].
#[inline(always)]
fn emit_row_with<const FLIP: bool, const SIMD: bool, N: Nodes, O: CellOut>(
    row: CellRow<'_, N>,
    cell: &mut CellPolygons,
    out: &mut O,
) -> u64 {
    let CellRow {
        nodes,
        frame,
        rule,
        rows,
        sbase,
        j,
        k,
    } = row;
    let nx = nodes.dims()[0];
    let ncells = nx - 1;
    let table = row_bits_table(rule, cell);
    let mut crossed = 0;
    // Per stream: the crossed edges before the current word.
    let mut before = sbase;
    // Vertex numbers by cell edge, the added vertices' at 12 on (set before they are named).
    let mut ids = [0u32; IDS];
    for w in 0..ncells.div_ceil(64) {
        let cw = cell_word(rows, w, ncells);
        let mut active = cw.active;
        if active == 0 {
            // No crossed cell, so no crossed edge of the four rows in this word: every node
            // of the word is a corner of one of its cells.
            continue;
        }
        crossed += active.count_ones() as u64;
        let masks = [
            x_edge_word(rows[0], w, nx),
            x_edge_word(rows[1], w, nx),
            x_edge_word(rows[2], w, nx),
            x_edge_word(rows[3], w, nx),
            rows[0][w] ^ rows[1][w],
            rows[2][w] ^ rows[3][w],
            rows[0][w] ^ rows[2][w],
            rows[1][w] ^ rows[3][w],
        ];
        #[cfg(target_arch = "x86_64")]
        let word = SIMD.then(|| {
            #[allow(unsafe_code)]
            // SAFETY: `SIMD` is set only inside `emit_row_v4`, on a CPU with its features.
            unsafe {
                simd::word(&masks, &before)
            }
        });
        while active != 0 {
            let b = active.trailing_zeros() as usize;
            active &= active - 1;
            let i = w * 64 + b;
            let n = row_bits_at(&cw, b);
            // Every edge's vertex by rank: the stream's crossed edges before position i, and
            // the one at i for edges at dx = 1. Edges that are not crossed get unused numbers.
            let fill_ids = |ids: &mut [u32; IDS]| {
                let below = (1u64 << b) - 1;
                let rank: [u32; 8] =
                    std::array::from_fn(|s| before[s] + (masks[s] & below).count_ones());
                for (e, &[s, dx]) in EDGE_STREAM.iter().enumerate() {
                    let s = s as usize;
                    ids[e] = rank[s] + (dx as u32 & (masks[s] >> b) as u32);
                }
            };
            // The inline triangulation: from the shared table when the signs decide it, else
            // from this thread's cache under the cell's key.
            let mut packed = table[n];
            let mut key_loaded = None;
            if packed == 0 {
                let config = CONFIG_OF_ROW_BITS[n];
                let (key, loaded) = cell.key(config, || corner_values(nodes, i, j, k), rule);
                packed = cell.flat_word(key);
                key_loaded = Some((key, loaded));
            }
            if packed != 0 {
                let count = (packed & 15) as usize;
                #[cfg(target_arch = "x86_64")]
                if let (Some(word), true) = (word, count <= 4) {
                    #[allow(unsafe_code)]
                    // SAFETY: as for `word`.
                    let corners = unsafe { simd::corners::<FLIP>(word, b, packed) };
                    out.corners(count, &corners);
                    continue;
                }
                fill_ids(&mut ids);
                out.packed::<FLIP>(count, packed, &ids);
                continue;
            }
            fill_ids(&mut ids);
            // (Here the table had no entry, so the key was taken above.)
            let (key, loaded) = key_loaded.unwrap_or_else(|| {
                cell.key(
                    CONFIG_OF_ROW_BITS[n],
                    || corner_values(nodes, i, j, k),
                    rule,
                )
            });
            let origin = DVec3::new(i as f64, j as f64, k as f64);
            let tris = match cell.cached_at(key).ok_or(loaded) {
                Ok(c) => {
                    if !c.extra.is_empty() {
                        let v = corner_values(nodes, i, j, k);
                        for (q, &mask) in c.extra.iter().enumerate() {
                            let p = centre(&v, mask);
                            ids[(12 + q) % IDS] = out.extra(frame.world(origin + p.as_dvec3()));
                        }
                    }
                    &c.tris[..]
                }
                Err(v) => {
                    let v = v.unwrap_or_else(|| corner_values(nodes, i, j, k));
                    cell.build(&v, rule);
                    for (q, p) in cell.extra.iter().enumerate() {
                        ids[(12 + q) % IDS] = out.extra(frame.world(origin + p.as_dvec3()));
                    }
                    &cell.tris[..]
                }
            };
            out.tris::<FLIP>(tris, &ids);
        }
        for (b, m) in before.iter_mut().zip(masks) {
            *b += m.count_ones();
        }
    }
    crossed
}

/// The first vertex of each of the eight edge streams of cell row `(j, k)` (see
/// [`emit_row`]), from the runs' starts `starts` (per node row, indexed by `row(j, k)`)
/// moved by `base`.
#[inline]
fn stream_bases(
    starts: impl Fn(usize, usize) -> [u32; 3],
    j: usize,
    k: usize,
    base: u32,
) -> [u32; 8] {
    let r = [
        starts(j, k),
        starts(j + 1, k),
        starts(j, k + 1),
        starts(j + 1, k + 1),
    ];
    [
        r[0][0], r[1][0], r[2][0], r[3][0], r[0][1], r[2][1], r[0][2], r[1][2],
    ]
    .map(|s| s + base)
}

/// AVX-512 for the row passes' cells (chosen at run time; the scalar code gives the same
/// numbers).
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod simd {
    use super::EDGE_STREAM;
    use std::arch::x86_64::*;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Set (tests) to use the scalar code whatever the CPU has.
    pub(crate) static SCALAR_ONLY: AtomicBool = AtomicBool::new(false);

    /// Whether the CPU has AVX-512 with its vector popcount (and the scalar code is not
    /// asked for).
    #[inline]
    pub(super) fn available() -> bool {
        is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vpopcntdq")
            && !SCALAR_ONLY.load(Ordering::Relaxed)
    }

    /// One word of a cell row: its eight edge streams' crossed-edge bits, and each stream's
    /// vertex number at the word's first position.
    #[derive(Clone, Copy)]
    pub(super) struct Word {
        masks: __m512i,
        before: __m512i,
    }

    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) fn word(masks: &[u64; 8], before: &[u32; 8]) -> Word {
        // SAFETY: the loads read exactly the two arrays.
        unsafe {
            Word {
                masks: _mm512_loadu_si512(masks.as_ptr().cast()),
                before: _mm512_cvtepu32_epi64(_mm256_loadu_si256(before.as_ptr().cast())),
            }
        }
    }

    /// The vertex numbers of the corners of the (at most four) triangles of the packed
    /// inline triangulation `packed` (see `CellPolygons::flat_word`) of the cell at bit
    /// `b` of `w`, three a triangle (reversed with `FLIP`); the last four lanes are
    /// unused. A stream's rank at the cell is its vertex number before the word plus its
    /// crossed edges below bit `b`, and one more for an edge at dx = 1 that is crossed.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vpopcntdq")]
    pub(super) fn corners<const FLIP: bool>(w: Word, b: usize, packed: u64) -> [u32; 16] {
        // Lane q (corner q % 3 of triangle q / 3) takes the edge named by corner nibble p of
        // the word (bits 4 + 4 p on; bits 0..4 are the count): p = q, or with FLIP the
        // triangle's second and third corners swapped.
        const fn nibble(q: usize, flip: bool) -> usize {
            let (t, c) = (q / 3, q % 3);
            if flip && q < 12 && c > 0 {
                3 * t + 3 - c
            } else {
                q
            }
        }
        const fn shifts(flip: bool) -> ([i32; 16], u16) {
            let mut out = [0i32; 16];
            let mut high = 0u16;
            let mut q = 0;
            while q < 16 {
                let bit = 4 + 4 * nibble(q, flip);
                if bit >= 32 {
                    high |= 1 << q;
                    out[q] = (bit - 32) as i32;
                } else {
                    out[q] = bit as i32;
                }
                q += 1;
            }
            (out, high)
        }
        // Per cell edge: its lane in `both` below (twice the stream, plus dx).
        const LANE: [i32; 16] = {
            let mut out = [0i32; 16];
            let mut e = 0;
            while e < 12 {
                out[e] = 2 * EDGE_STREAM[e][0] as i32 + EDGE_STREAM[e][1] as i32;
                e += 1;
            }
            out
        };
        let (shift, high) = const { shifts(FLIP) };
        // SAFETY: register operations only, and the loads of two constant arrays.
        unsafe {
            let below = _mm512_set1_epi64(((1u64 << b) - 1) as i64);
            let rank = _mm512_add_epi64(
                w.before,
                _mm512_popcnt_epi64(_mm512_and_si512(w.masks, below)),
            );
            let at = _mm512_and_si512(
                _mm512_srlv_epi64(w.masks, _mm512_set1_epi64(b as i64)),
                _mm512_set1_epi64(1),
            );
            // 32-bit lane 2 s: stream s's rank; lane 2 s + 1: with its edge at dx = 1.
            let both = _mm512_or_si512(rank, _mm512_slli_epi64::<32>(_mm512_add_epi64(rank, at)));
            let src = _mm512_mask_blend_epi32(
                high,
                _mm512_set1_epi32(packed as u32 as i32),
                _mm512_set1_epi32((packed >> 32) as u32 as i32),
            );
            let edge = _mm512_and_si512(
                _mm512_srlv_epi32(src, _mm512_loadu_si512(shift.as_ptr().cast())),
                _mm512_set1_epi32(15),
            );
            let lane = _mm512_permutexvar_epi32(edge, _mm512_loadu_si512(LANE.as_ptr().cast()));
            std::mem::transmute(_mm512_permutexvar_epi32(lane, both))
        }
    }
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
        use super::super::cell::{AMBIGUOUS_FACES, CellPolygons, CellRule};
        use super::{CORNER_ROW, CellWord, complex_cells, crossed_edges};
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
                        use super::simd::SCALAR_ONLY;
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
