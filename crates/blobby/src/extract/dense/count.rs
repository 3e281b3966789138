//! Counting: the words of four node rows to a cell row's active cells, crossed edges and
//! triangle counts; the edge streams by which a cell finds its vertices; the work estimate
//! that splits slabs into parts.

use super::*;

/// One of the 8 edge rows a cell row touches: x edges of its four node rows, y edges of the
/// rows at `dj = 0`, z edges of the rows at `dk = 0`.
pub(super) const STREAM_ROW: [usize; 8] = [0, 1, 2, 3, 0, 2, 0, 1]; // node row: 0 (j,k) 1 (j+1,k) 2 (j,k+1) 3 (j+1,k+1)
pub(super) const STREAM_AXIS: [usize; 8] = [0, 0, 0, 0, 1, 1, 2, 2];

/// For each cell edge, its stream and its offset along x (0 or 1).
pub(crate) const EDGE_STREAM: [[u8; 2]; 12] = {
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
pub(super) const IDS: usize = 32;

/// The corners of a cell as (node row, x offset), in [`crate::grid::CORNERS`] order.
pub(super) const CORNER_ROW: [(usize, usize); 8] = {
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
    pub(super) static CELL: RefCell<CellPolygons> = RefCell::new(CellPolygons::default());
}

/// Word `w` of a cell row: the words of its four node rows, and what a cell needs of the
/// next words.
pub(super) struct CellWord {
    /// Word `w` of each node row.
    pub(super) rows: [u64; 4],
    /// Bit 0 of each node row's next word, at bit 1 (0 past the row's end).
    pub(super) next: [u64; 4],
    /// The crossed cells.
    pub(super) active: u64,
}

/// Word `w` of a cell row whose four node rows are `rows` (`w * 64` below `ncells`, the
/// cells per row): bit `b` stands for cell `64 w + b`.
#[inline]
pub(super) fn cell_word(rows: [&[u64]; 4], w: usize, ncells: usize) -> CellWord {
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
pub(super) fn corner_planes(cw: &CellWord) -> [u64; 8] {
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
pub(super) fn complex_cells(cw: &CellWord) -> u64 {
    let p = corner_planes(cw);
    let mut out = 0;
    for f in crate::extract::cell::FACES {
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
pub(super) fn crossed_edges(cw: &CellWord, cells: u64) -> u64 {
    let p = corner_planes(cw);
    crate::grid::EDGES
        .iter()
        .map(|&[a, b]| ((p[a] ^ p[b]) & cells).count_ones() as u64)
        .sum()
}

/// The sign configuration of [`CORNER_ROW`]'s order from the two corners of each node row
/// (bit `2 r + dx`: node row `r`, x offset `dx`).
pub(super) const CONFIG_OF_ROW_BITS: [u8; 256] = {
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
pub(super) fn row_bits_at(cw: &CellWord, b: usize) -> usize {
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
#[inline]
pub(super) fn row_bits_table(rule: CellRule, cell: &mut CellPolygons) -> &'static [u64; 256] {
    static TABLES: OnceLock<[[u64; 256]; 2]> = OnceLock::new();
    let tables = TABLES.get_or_init(|| {
        [CellRule::Mc33, CellRule::Classic].map(|rule| {
            let by_config = cell.sign_table(rule);
            std::array::from_fn(|n| by_config[CONFIG_OF_ROW_BITS[n] as usize])
        })
    });
    &tables[(rule == CellRule::Classic) as usize]
}

/// How many of the edges across x between node rows `a` and `b` at the row's two ends
/// (`i = 0` and `i = nx - 1`) are crossed: those of their vertices that lie on the grid's
/// outer faces when the rows are not on one.
#[inline]
pub(super) fn ends_crossed(a: &[u64], b: &[u64], nx: usize) -> u64 {
    let bit = |i: usize| ((a[i / 64] ^ b[i / 64]) >> (i % 64)) & 1;
    bit(0) + if nx > 1 { bit(nx - 1) } else { 0 }
}

/// The x-edge crossings of a node row's word `w` (edges past the row's last node clear).
#[inline]
pub(super) fn x_edge_word(row: &[u64], w: usize, nx: usize) -> u64 {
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
pub(super) fn slab_row<'a>(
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
pub(super) fn estimate_vertices<N: Nodes>(nodes: &N, words: usize) -> f64 {
    estimate_slab_vertices(nodes, words, 512).map_or(0.0, |v| v.iter().sum())
}

/// An estimate of the edge vertices of each slab of `nodes` (inside bits of rows of `words`
/// words): the crossed edges along x, y and z from `samples` node rows (and the rows after
/// them along y and z), scaled to all rows. The rows' `(j, k)` follow a low-discrepancy
/// sequence (Roberts' R2), so that a surface repeating along y or z is not sampled at a few
/// phases only, nor along one line of them; taken in parallel. For sizing arrays and
/// splitting work, not a bound; `None` when a sampled value cannot be meshed.
pub(super) fn estimate_slab_vertices<N: Nodes>(
    nodes: &N,
    words: usize,
    samples: usize,
) -> Option<Vec<f64>> {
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
pub(super) struct SlabCount {
    pub(super) tris: u64,
    pub(super) extra: u64,
    pub(super) rows_vertices: u64,
}

/// The corner values of cell `(i, j, k)`, in [`crate::grid::CORNERS`] order.
#[inline]
pub(super) fn corner_values<N: Nodes>(nodes: &N, i: usize, j: usize, k: usize) -> [f32; 8] {
    std::array::from_fn(|c| {
        let o = crate::grid::CORNERS[c];
        nodes.rel(i + o[0] as usize, j + o[1] as usize, k + o[2] as usize)
    })
}

/// From how many crossed cells on a word [`count_cells`] counts the simple ones' triangles
/// word-wise (see [`complex_cells`]).
pub(super) const WORDWISE_CELLS: u64 = 4;

/// Adds the crossed cells of cell row `(j, k)`, with node rows `rows` (the bits of node rows
/// `(j, k)`, `(j + 1, k)`, `(j, k + 1)` and `(j + 1, k + 1)`), and their triangles and added
/// vertices to `sc`.
#[inline]
pub(super) fn count_cells<N: Nodes>(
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

/// The inside bits of a slab's node rows, kept from the counting pass for the writing pass:
/// per row its state (0 all outside, 1 all inside, 2 both), and for those with both signs,
/// their place in `mixed`.
#[derive(Default)]
pub(super) struct SlabBits {
    pub(super) st: Vec<u8>,
    pub(super) off: Vec<u32>,
    pub(super) mixed: Vec<u64>,
}

/// The edge vertices, triangles and added vertices of slab `s` (its node layers, and the next
/// slab's first for its top z edges and cells), counted from its samples as the writing pass
/// will write them, and the bits of its rows; `bits` and `states` are scratch. `None` where a
/// value cannot be meshed.
#[inline]
pub(super) fn count_slab<N: Nodes>(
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
