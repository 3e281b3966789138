//! Windows: each cell row's triangles, written into a part's window (`CellOut`), the
//! vertex of each cell edge found by rank in its edge stream.

use super::*;
#[cfg(target_arch = "x86_64")]
use crate::hw::simd::{self, Avx512, V4};

/// The proof of AVX-512 that [`emit_row_with`] is given when compiled for it.
#[cfg(target_arch = "x86_64")]
type Cpu = Option<Avx512>;
#[cfg(not(target_arch = "x86_64"))]
type Cpu = Option<()>;

/// Where the triangles and added vertices of the cells go (a part's window of the mesh's
/// triangles: [`WinOut`]).
pub(super) trait CellOut {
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
pub(super) struct WinOut<'a, 'b> {
    pub(super) tris: &'a mut Window<'b, [u32; 3]>,
    pub(super) xpos: &'a mut Vec<[f32; 3]>,
    pub(super) fix: &'a mut Vec<usize>,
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
pub(super) fn emit_row<N: Nodes, O: CellOut>(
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
    if let Some(cpu) = Avx512::detect() {
        return if flip {
            cpu.run(RowV4::<true, _, _> { row, cell, out })
        } else {
            cpu.run(RowV4::<false, _, _> { row, cell, out })
        };
    }
    if flip {
        emit_row_with::<true, false, N, O>(None, row, cell, out)
    } else {
        emit_row_with::<false, false, N, O>(None, row, cell, out)
    }
}

/// What [`emit_row`] is given of a cell row, passed on whole to the code it chooses.
pub(super) struct CellRow<'a, N> {
    pub(super) nodes: &'a N,
    pub(super) frame: &'a Frame,
    pub(super) rule: CellRule,
    pub(super) rows: [&'a [u64]; 4],
    pub(super) sbase: [u32; 8],
    pub(super) j: usize,
    pub(super) k: usize,
}

/// [`emit_row`] compiled for AVX-512 (with its vector popcount), the inline
/// triangulations' vertex numbers found by vector ranks and permutes ([`simd::corners`]).
#[cfg(target_arch = "x86_64")]
struct RowV4<'r, 'a, const FLIP: bool, N, O> {
    row: CellRow<'a, N>,
    cell: &'r mut CellPolygons,
    out: &'r mut O,
}

#[cfg(target_arch = "x86_64")]
impl<const FLIP: bool, N: Nodes, O: CellOut> V4 for RowV4<'_, '_, FLIP, N, O> {
    type Out = u64;

    #[inline(always)]
    fn run(self, cpu: Avx512) -> u64 {
        emit_row_with::<FLIP, true, N, O>(Some(cpu), self.row, self.cell, self.out)
    }
}

/// The body of [`emit_row`]; with `SIMD` (only inside [`RowV4`], given `cpu`) a cell with
/// an inline triangulation of at most four triangles takes its corners' vertex numbers from
/// [`simd::corners`].
#[inline(always)]
pub(super) fn emit_row_with<const FLIP: bool, const SIMD: bool, N: Nodes, O: CellOut>(
    cpu: Cpu,
    row: CellRow<'_, N>,
    cell: &mut CellPolygons,
    out: &mut O,
) -> u64 {
    #[cfg(not(target_arch = "x86_64"))]
    let _ = cpu;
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
        let word = if SIMD {
            cpu.map(|cpu| simd::word(cpu, &masks, &before))
        } else {
            None
        };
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
                if let (Some(cpu), Some(word), true) = (cpu, word, count <= 4) {
                    let corners = simd::corners::<FLIP>(cpu, word, b, packed);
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
pub(super) fn stream_bases(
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
