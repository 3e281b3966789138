//! The per-cell rule of Marching Cubes 33, built from the cube's geometry.
//!
//! Instead of transcribing Chernyaev's 33-case table, each cell's triangulation is derived from
//! the topology of the trilinear interpolant inside it, which is what the table encodes:
//!
//! 1. **Face contours.** On each face, the crossing points are joined into segments. A face
//!    with four crossings is ambiguous; the asymptotic decider (Nielson and Hamann) compares
//!    the bilinear saddle value with zero to tell whether the two inside corners are joined
//!    across the face. Segments are oriented with the inside on their left seen from outside
//!    the cell, and chained into closed loops on the cell's surface.
//! 2. **Interior connectivity.** The interior test decides whether corners of one sign that the
//!    faces keep apart are joined through the cell's interior (a tunnel: cases 4.1.2, 6.1.2,
//!    7.4.2, 10.1.2, 12.1.2, 13.5.2 and their relatives). It sweeps planes `z = t` through the
//!    cell: each plane holds a bilinear interpolant whose connectivity only changes where a
//!    vertical edge crosses the level or where the plane's saddle value `a c - b d` crosses
//!    zero (a quadratic in `t`), so sampling the planes at those events and between them gives
//!    the exact connectivity of both sign regions over the closed cell.
//! 3. **Pieces.** A piece of surface in a cell is a disk or a tube; it separates one inside
//!    region from one outside region, and no two pieces separate the same pair. Loops are
//!    grouped by the (inside region, outside region) pair they border: one loop is a disk, two
//!    loops are a tube.
//! 4. **Triangles.** Disks are fanned from a loop vertex, or from an added centre vertex for
//!    long loops; tubes are stitched between their two loops (through a ring of added interior
//!    vertices when a direct stitch would join two points of one face). No interior edge ever
//!    joins two points of the same face, so neighbouring cells never share an edge that is not
//!    a face segment: the mesh is watertight and 2-manifold by construction.
//!
//! **Ties.** A value exactly equal to the iso level counts as outside, everywhere: at corners, at
//! face saddles and at interior saddles (a saddle value of exactly zero joins the outside
//! corners). This is the limit of perturbing the data by `+epsilon`, so every cell agrees with
//! its neighbours and the mesh stays closed. Crossing points are kept at least
//! [`TIE_OFFSET`] of an edge away from a corner so that no two vertices coincide.

use crate::grid::{CORNERS, EDGES};
use glam::Vec3;
use std::sync::OnceLock;

/// Cache keys: rule, face decisions and sign configuration (see `cache_key`).
const KEYS: usize = 2 << 14;
/// Keys per block of [`CellPolygons::flat`].
const FLAT_BLOCK: usize = 256;

/// Smallest distance, in units of the edge length, between a crossing point and a corner.
pub const TIE_OFFSET: f32 = 1e-3;

/// The six faces, each as its four corners counter-clockwise seen from outside.
pub(crate) const FACES: [[usize; 4]; 6] = [
    [0, 3, 2, 1], // z = 0
    [4, 5, 6, 7], // z = 1
    [0, 1, 5, 4], // y = 0
    [3, 7, 6, 2], // y = 1
    [0, 4, 7, 3], // x = 0
    [1, 2, 6, 5], // x = 1
];

const fn edge_of(a: usize, b: usize) -> usize {
    let mut e = 0;
    while e < 12 {
        if (EDGES[e][0] == a && EDGES[e][1] == b) || (EDGES[e][0] == b && EDGES[e][1] == a) {
            return e;
        }
        e += 1;
    }
    panic!("not an edge")
}

/// The edges of each face, `FACE_EDGES[f][i]` joining corners `i` and `i + 1` of `FACES[f]`.
const FACE_EDGES: [[usize; 4]; 6] = {
    let mut out = [[0; 4]; 6];
    let mut f = 0;
    while f < 6 {
        let mut i = 0;
        while i < 4 {
            out[f][i] = edge_of(FACES[f][i], FACES[f][(i + 1) % 4]);
            i += 1;
        }
        f += 1;
    }
    out
};

/// Bit mask of the faces each edge lies on.
const EDGE_FACE_MASK: [u8; 12] = {
    let mut out = [0u8; 12];
    let mut f = 0;
    while f < 6 {
        let mut i = 0;
        while i < 4 {
            out[FACE_EDGES[f][i]] |= 1 << f;
            i += 1;
        }
        f += 1;
    }
    out
};

#[inline]
fn share_face(a: u8, b: u8) -> bool {
    a < 12 && b < 12 && EDGE_FACE_MASK[a as usize] & EDGE_FACE_MASK[b as usize] != 0
}

/// Which topology rule to apply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellRule {
    /// Marching Cubes 33: asymptotic decider on faces, interior test inside.
    Mc33,
    /// The classic rule: inside corners are never joined across a face, no interior test.
    Classic,
}

/// Triangles of one cell. Vertex references `0..12` are the crossing points on the cell's
/// edges, `12 + i` the added vertex `extra[i]` (cell-local coordinates in `[0, 1]^3`).
#[derive(Clone, Debug)]
pub struct CellPolygons {
    /// Triangles, counter-clockwise seen from outside.
    pub tris: Vec<[u8; 3]>,
    /// Added interior vertices.
    pub extra: Vec<Vec3>,
    /// Crossing points per edge (cell-local), valid where the edge is crossed.
    pub points: [Vec3; 12],
    /// Interpolation parameter along each crossed edge, from its lower corner.
    pub t: [f32; 12],
    loops: Vec<u8>,
    loop_starts: Vec<usize>,
    /// Triangulations already derived, by rule, sign configuration and face decisions, for
    /// cells whose topology the faces alone decide (no interior test).
    cache: Vec<Option<Box<Cached>>>,
    /// The same triangulations, inline where they have no added vertices and at most
    /// [`Flat::MAX`] triangles (length 0 elsewhere): one load where `cache` takes three.
    /// Packed in a word each (see [`CellPolygons::flat_at`]), in blocks of [`FLAT_BLOCK`]
    /// keys allocated when first filled: the few blocks in use stay in the fastest cache.
    flat: Vec<Option<Box<[u64; FLAT_BLOCK]>>>,
    /// For each added vertex of the current cell, the crossings it averages (0 for ring
    /// vertices of tubes, which are never cached).
    centre_masks: Vec<u16>,
}

/// A cell triangulation that depends only on its key: triangles, and the added vertices as
/// the set of crossing points they average.
#[derive(Clone, Debug)]
pub(crate) struct Cached {
    /// Triangles, as in [`CellPolygons::tris`].
    pub(crate) tris: Vec<[u8; 3]>,
    /// Added vertices, each as the mask of the crossings it averages (see [`centre`]).
    pub(crate) extra: Vec<u16>,
}

/// A cached triangulation held inline (see [`CellPolygons::flat_at`]).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Flat {
    /// Triangles in `tris`; 0 when the key has no inline triangulation.
    pub(crate) len: u8,
    pub(crate) tris: [[u8; 3]; Flat::MAX],
}

impl Flat {
    /// Triangles an inline triangulation holds at most.
    pub(crate) const MAX: usize = 5;
}

impl Default for CellPolygons {
    fn default() -> Self {
        Self {
            tris: Vec::new(),
            extra: Vec::new(),
            points: [Vec3::ZERO; 12],
            t: [0.0; 12],
            loops: Vec::new(),
            loop_starts: Vec::new(),
            cache: vec![None; KEYS],
            flat: vec![None; KEYS / FLAT_BLOCK],
            centre_masks: Vec::new(),
        }
    }
}

struct Uf([u8; 8]);
impl Uf {
    fn new() -> Self {
        Uf([0, 1, 2, 3, 4, 5, 6, 7])
    }
    fn find(&mut self, mut a: usize) -> usize {
        while self.0[a] as usize != a {
            self.0[a] = self.0[self.0[a] as usize];
            a = self.0[a] as usize;
        }
        a
    }
    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            self.0[hi] = lo as u8;
        }
    }
}

/// `true` when the bilinear saddle of a face with corner values `a b c d` (cyclic, `a` and
/// `c` inside, `b` and `d` outside) is inside, i.e. `a` and `c` are joined across the face.
#[inline]
fn saddle_inside(a: f64, b: f64, c: f64, d: f64) -> bool {
    let num = a * c - b * d;
    let den = a + c - b - d;
    // den < 0 because a, c < 0 <= b, d; the saddle value num/den is < 0 iff num > 0.
    debug_assert!(den < 0.0);
    num > 0.0
}

/// Union-find over `4 * K` plane-corner nodes of the sweep.
struct SweepUf {
    p: [u8; 96],
}
impl SweepUf {
    fn find(&mut self, mut a: usize) -> usize {
        while self.p[a] as usize != a {
            self.p[a] = self.p[self.p[a] as usize];
            a = self.p[a] as usize;
        }
        a
    }
    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            self.p[a.max(b)] = a.min(b) as u8;
        }
    }
}

/// Connectivity of the corners through the closed cell (both signs), by the plane sweep
/// described in the module docs. Returns a union-find over the 8 corners.
fn interior_partition(v: &[f64; 8]) -> Uf {
    let lo = [v[0], v[1], v[2], v[3]];
    let hi = [v[4], v[5], v[6], v[7]];
    let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], hi[3] - lo[3]];
    // Events: (t, kind) where kind bit e = edge e crosses here, bit 4 = saddle root.
    let mut ev: [(f64, u8); 12] = [(0.0, 0); 12];
    let mut n = 0;
    ev[n] = (0.0, 0);
    n += 1;
    ev[n] = (1.0, 0);
    n += 1;
    for e in 0..4 {
        if (lo[e] < 0.0) != (hi[e] < 0.0) {
            let t = lo[e] / (lo[e] - hi[e]);
            if t > 0.0 && t < 1.0 {
                ev[n] = (t, 1 << e);
                n += 1;
            }
        }
    }
    let qa = d[0] * d[2] - d[1] * d[3];
    let qb = lo[0] * d[2] + lo[2] * d[0] - lo[1] * d[3] - lo[3] * d[1];
    let qc = lo[0] * lo[2] - lo[1] * lo[3];
    let push_root = |t: f64, ev: &mut [(f64, u8); 12], n: &mut usize| {
        if t > 0.0 && t < 1.0 {
            ev[*n] = (t, 16);
            *n += 1;
        }
    };
    if qa != 0.0 {
        let disc = qb * qb - 4.0 * qa * qc;
        let tstar = -qb / (2.0 * qa);
        if disc > 0.0 {
            let s = disc.sqrt();
            // Numerically stable roots.
            let q = -0.5 * (qb + qb.signum() * s);
            let (r1, r2) = if q != 0.0 {
                (q / qa, qc / q)
            } else {
                (tstar, tstar)
            };
            push_root(r1, &mut ev, &mut n);
            push_root(r2, &mut ev, &mut n);
        } else if disc == 0.0 {
            push_root(tstar, &mut ev, &mut n);
        }
        if tstar > 0.0 && tstar < 1.0 {
            ev[n] = (tstar, if disc == 0.0 { 16 } else { 0 });
            n += 1;
        }
    } else if qb != 0.0 {
        push_root(-qc / qb, &mut ev, &mut n);
    }
    let ev = &mut ev[..n];
    ev.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Merge equal times.
    let mut m = 0;
    for i in 0..ev.len() {
        if m > 0 && ev[m - 1].0 == ev[i].0 {
            ev[m - 1].1 |= ev[i].1;
        } else {
            ev[m] = ev[i];
            m += 1;
        }
    }
    // Samples: every event and the midpoint of every gap.
    let mut samples: [(f64, u8); 24] = [(0.0, 0); 24];
    let mut k = 0;
    for i in 0..m {
        if i > 0 {
            samples[k] = (0.5 * (ev[i - 1].0 + ev[i].0), 0);
            k += 1;
        }
        samples[k] = ev[i];
        k += 1;
    }
    let mut uf = SweepUf {
        p: std::array::from_fn(|i| i as u8),
    };
    let mut prev = [false; 4];
    for (si, &(t, kind)) in samples[..k].iter().enumerate() {
        let mut s = [0.0f64; 4];
        for e in 0..4 {
            s[e] = if si == 0 {
                lo[e]
            } else if si == k - 1 {
                hi[e]
            } else if kind & (1 << e) != 0 {
                0.0
            } else {
                lo[e] + t * d[e]
            };
        }
        let cls = s.map(|x| x < 0.0);
        let base = si * 4;
        for e in 0..4 {
            if cls[e] == cls[(e + 1) % 4] {
                uf.union(base + e, base + (e + 1) % 4);
            }
        }
        if cls[0] == cls[2] && cls[1] == cls[3] && cls[0] != cls[1] {
            let inside_joined = if kind & 16 != 0 {
                false
            } else if cls[0] {
                saddle_inside(s[0], s[1], s[2], s[3])
            } else {
                saddle_inside(s[1], s[2], s[3], s[0])
            };
            // Joined inside corners, or else the outside ones.
            let pair = if inside_joined == cls[0] {
                (0, 2)
            } else {
                (1, 3)
            };
            uf.union(base + pair.0, base + pair.1);
        }
        if si > 0 {
            for e in 0..4 {
                if prev[e] == cls[e] {
                    uf.union(base - 4 + e, base + e);
                }
            }
        }
        prev = cls;
    }
    let mut out = Uf::new();
    let last = (k - 1) * 4;
    for a in 0..8 {
        for b in a + 1..8 {
            let na = if a < 4 { a } else { last + a - 4 };
            let nb = if b < 4 { b } else { last + b - 4 };
            if uf.find(na) == uf.find(nb) {
                out.union(a, b);
            }
        }
    }
    out
}

/// The crossing of edge `e` (whose corners have opposite signs): its parameter from the
/// edge's lower corner, kept [`TIE_OFFSET`] away from both corners, and its cell-local point.
#[inline]
pub(crate) fn crossing(vd: &[f64; 8], e: usize) -> (f32, Vec3) {
    let [a, b] = EDGES[e];
    let t = (vd[a] / (vd[a] - vd[b])) as f32;
    let t = t.clamp(TIE_OFFSET, 1.0 - TIE_OFFSET);
    let pa = Vec3::from(CORNERS[a].map(|c| c as f32));
    let pb = Vec3::from(CORNERS[b].map(|c| c as f32));
    (t, pa + (pb - pa) * t)
}

/// The faces with four crossings (ambiguous) of each sign configuration, as bit masks.
pub(crate) const AMBIGUOUS_FACES: [u8; 256] = {
    let mut out = [0u8; 256];
    let mut config = 0;
    while config < 256 {
        let mut f = 0;
        while f < 6 {
            let c = FACES[f];
            let ins = [
                (config >> c[0]) & 1,
                (config >> c[1]) & 1,
                (config >> c[2]) & 1,
                (config >> c[3]) & 1,
            ];
            if ins[0] == ins[2] && ins[1] == ins[3] && ins[0] != ins[1] {
                out[config] |= 1 << f;
            }
            f += 1;
        }
        config += 1;
    }
    out
};

/// The face decisions of a cell: bit `f` set when face `f` is ambiguous and its saddle joins
/// its inside corners (always clear under the classic rule).
#[inline]
fn face_bits(config: u8, vd: &[f64; 8], rule: CellRule) -> u8 {
    let ambiguous = AMBIGUOUS_FACES[config as usize];
    if rule == CellRule::Classic || ambiguous == 0 {
        return 0;
    }
    let mut joined_bits = 0u8;
    for f in 0..6 {
        if ambiguous & (1 << f) == 0 {
            continue;
        }
        let c = FACES[f];
        let i0 = if config & (1 << c[0]) != 0 { 0 } else { 1 };
        if saddle_inside(
            vd[c[i0]],
            vd[c[(i0 + 1) % 4]],
            vd[c[(i0 + 2) % 4]],
            vd[c[(i0 + 3) % 4]],
        ) {
            joined_bits |= 1 << f;
        }
    }
    joined_bits
}

#[inline]
fn cache_key(config: u8, joined_bits: u8, rule: CellRule) -> usize {
    ((rule == CellRule::Classic) as usize) << 14 | (joined_bits as usize) << 8 | config as usize
}

/// The mean of the crossing points of the edges in `mask` of a cell with corner values `v`
/// (relative to the level), summed in edge order: the added vertex of a cached disk,
/// bit for bit what [`CellPolygons::build`] makes.
pub(crate) fn centre(v: &[f32; 8], mask: u16) -> Vec3 {
    let vd: [f64; 8] = v.map(|x| x as f64);
    let mut sum = Vec3::ZERO;
    for e in 0..12 {
        if mask & (1 << e) != 0 {
            sum += crossing(&vd, e).1;
        }
    }
    sum / mask.count_ones() as f32
}

impl CellPolygons {
    /// The cache key of a cell with sign configuration `config` (bit `c` set when corner `c`
    /// is inside): the configuration and, for
    /// MC33, the decisions of its ambiguous faces, for which `v` gives the corner values
    /// (returned when they were loaded).
    #[inline]
    pub(crate) fn key(
        &self,
        config: u8,
        v: impl FnOnce() -> [f32; 8],
        rule: CellRule,
    ) -> (usize, Option<[f32; 8]>) {
        let (joined, loaded) = if rule == CellRule::Mc33 && AMBIGUOUS_FACES[config as usize] != 0 {
            let v = v();
            let vd: [f64; 8] = v.map(|x| x as f64);
            (face_bits(config, &vd, rule), Some(v))
        } else {
            (0, None)
        };
        (cache_key(config, joined, rule), loaded)
    }

    /// The triangulation cached under `key` (see [`CellPolygons::key`]), if any.
    #[inline]
    pub(crate) fn cached_at(&self, key: usize) -> Option<&Cached> {
        self.cache[key].as_deref()
    }

    /// The inline triangulation under `key` as its packed word: bits 0..4 the triangle
    /// count, then four bits per corner (edges 0..12), triangle by triangle; 0 when there is
    /// none (not cached yet, or with added vertices or more than [`Flat::MAX`] triangles).
    #[inline]
    pub(crate) fn flat_word(&self, key: usize) -> u64 {
        self.flat[key / FLAT_BLOCK]
            .as_ref()
            .map_or(0, |b| b[key % FLAT_BLOCK])
    }

    /// The inline triangulation under `key`, unpacked (see [`CellPolygons::flat_word`]).
    #[inline]
    pub(crate) fn flat_at(&self, key: usize) -> Flat {
        let w = self.flat_word(key);
        Flat {
            len: (w & 15) as u8,
            tris: std::array::from_fn(|t| {
                std::array::from_fn(|c| ((w >> (4 + 4 * (3 * t + c))) & 15) as u8)
            }),
        }
    }

    /// The packed inline triangulation (see [`CellPolygons::flat_word`]) of each sign
    /// configuration whose signs alone decide it: every configuration under the classic rule;
    /// under MC33 those with no ambiguous face and no interior test. 0 for the others and
    /// where there is no inline form. Built once, by the first caller with its own cache
    /// (which gains those entries), and shared by all threads: a cell found here needs
    /// neither its corner values nor the per-thread cache. (A cache of its own, freed after,
    /// would raise the allocator's threshold for mapping large blocks and, through it, the
    /// peak memory of the extraction that follows, by 4 MiB on blobs 512³.)
    pub(crate) fn sign_table(&mut self, rule: CellRule) -> &'static [u64; 256] {
        static TABLES: OnceLock<[[u64; 256]; 2]> = OnceLock::new();
        let tables = TABLES.get_or_init(|| {
            let mut out = [[0u64; 256]; 2];
            let cell = self;
            for (table, rule) in out.iter_mut().zip([CellRule::Mc33, CellRule::Classic]) {
                for config in 1..255u8 {
                    if rule == CellRule::Mc33 && AMBIGUOUS_FACES[config as usize] != 0 {
                        continue;
                    }
                    // No face is ambiguous, so the face decisions are all 0 and the values'
                    // magnitudes do not matter: the cache holds it under that key, or not at
                    // all (interior test).
                    let v = std::array::from_fn(|c| if config >> c & 1 == 1 { -1.0 } else { 1.0 });
                    cell.build(&v, rule);
                    table[config as usize] = cell.flat_word(cache_key(config, 0, rule));
                }
            }
            out
        });
        &tables[(rule == CellRule::Classic) as usize]
    }

    /// Triangulates one cell with corner values `v` (relative to the iso level). Returns the
    /// number of triangles (0 when the cell is not crossed).
    pub fn build(&mut self, v: &[f32; 8], rule: CellRule) -> usize {
        self.tris.clear();
        self.extra.clear();
        self.centre_masks.clear();
        self.loops.clear();
        self.loop_starts.clear();
        let inside: [bool; 8] = std::array::from_fn(|c| v[c] < 0.0);
        let config = inside
            .iter()
            .enumerate()
            .fold(0u8, |m, (c, &i)| m | ((i as u8) << c));
        if config == 0 || config == 255 {
            return 0;
        }
        let vd: [f64; 8] = v.map(|x| x as f64);
        // Crossing points.
        let mut crossed = [false; 12];
        for e in 0..12 {
            let [a, b] = EDGES[e];
            if inside[a] != inside[b] {
                crossed[e] = true;
                let (t, p) = crossing(&vd, e);
                self.t[e] = t;
                self.points[e] = p;
            }
        }
        // Face decisions: bit f set when face f is ambiguous and joins its inside corners.
        let joined_bits = face_bits(config, &vd, rule);
        let cache_key = cache_key(config, joined_bits, rule);
        if let Some(c) = &self.cache[cache_key] {
            self.tris.extend_from_slice(&c.tris);
            for &mask in &c.extra {
                let p = self.mask_centre(mask);
                self.extra.push(p);
            }
            return self.tris.len();
        }
        // Face segments: next[exit crossing] = entry crossing, inside on the left.
        let mut next = [u8::MAX; 12];
        let mut uf = Uf::new();
        for e in 0..12 {
            let [a, b] = EDGES[e];
            if !crossed[e] {
                uf.union(a, b);
            }
        }
        for f in 0..6 {
            let c = FACES[f];
            let fe = FACE_EDGES[f];
            let ins = c.map(|x| inside[x]);
            let ncross = (0..4).filter(|&i| ins[i] != ins[(i + 1) % 4]).count();
            if ncross == 2 {
                let exit = (0..4).find(|&i| ins[i] && !ins[(i + 1) % 4]).unwrap_or(0);
                let entry = (0..4).find(|&i| !ins[i] && ins[(i + 1) % 4]).unwrap_or(0);
                next[fe[exit]] = fe[entry] as u8;
            } else if ncross == 4 {
                // i0: the first inside corner of the face's cycle.
                let i0 = if ins[0] { 0 } else { 1 };
                let joined = joined_bits & (1 << f) != 0;
                // Exits are edges i0 and i0 + 2 (inside -> outside going counter-clockwise).
                for x in [i0, (i0 + 2) % 4] {
                    let entry = if joined { (x + 1) % 4 } else { (x + 3) % 4 };
                    next[fe[x]] = fe[entry] as u8;
                }
                if joined {
                    uf.union(c[i0], c[(i0 + 2) % 4]);
                } else {
                    uf.union(c[(i0 + 1) % 4], c[(i0 + 3) % 4]);
                }
            }
        }
        // Interior test: only needed when one sign has several face-connected regions.
        let mut interior = false;
        if rule == CellRule::Mc33 {
            let mut roots_in = 0u8;
            let mut roots_out = 0u8;
            for c in 0..8 {
                let r = uf.find(c);
                if r == c {
                    if inside[c] {
                        roots_in += 1;
                    } else {
                        roots_out += 1;
                    }
                }
            }
            interior = roots_in > 1 || roots_out > 1;
            if interior {
                // The sweep's joins added to the faces' (so that rounding in the sweep can
                // never split what the exact face deciders joined).
                let mut inner = interior_partition(&vd);
                for a in 0..8 {
                    for b in a + 1..8 {
                        if inner.find(a) == inner.find(b) {
                            uf.union(a, b);
                        }
                    }
                }
            }
        }
        // Loops.
        let mut seen = [false; 12];
        for e in 0..12 {
            if !crossed[e] || seen[e] {
                continue;
            }
            self.loop_starts.push(self.loops.len());
            let mut x = e;
            while !seen[x] {
                seen[x] = true;
                self.loops.push(x as u8);
                x = next[x] as usize;
                if x >= 12 {
                    // Cannot happen for consistent face segments; keep the cell empty.
                    self.tris.clear();
                    return 0;
                }
            }
        }
        self.loop_starts.push(self.loops.len());
        let nloops = self.loop_starts.len() - 1;
        // Group loops into pieces by the (inside region, outside region) pair they border.
        let mut key = [0u8; 12];
        for l in 0..nloops {
            let e = self.loops[self.loop_starts[l]] as usize;
            let [a, b] = EDGES[e];
            let (i, o) = if inside[a] { (a, b) } else { (b, a) };
            key[l] = (uf.find(i) * 8 + uf.find(o)) as u8;
        }
        let mut done = [false; 12];
        for l in 0..nloops {
            if done[l] {
                continue;
            }
            done[l] = true;
            let partner = (l + 1..nloops).find(|&m| !done[m] && key[m] == key[l]);
            match partner {
                None => self.disk(l),
                Some(m) => {
                    done[m] = true;
                    self.tube(l, m);
                    // A third loop on the same pair would be a surface the trilinear
                    // interpolant cannot make; cap any such loop as a disk.
                    for r in m + 1..nloops {
                        if !done[r] && key[r] == key[l] {
                            done[r] = true;
                            self.disk(r);
                        }
                    }
                }
            }
        }
        // Triangles were built in loop direction (normals inward); flip to outward.
        for t in &mut self.tris {
            t.swap(1, 2);
        }
        if !interior
            && self.centre_masks.len() == self.extra.len()
            && !self.centre_masks.contains(&0)
        {
            // The faces decided everything: keep it for the next cell with this key. Added
            // vertices here are only disk centres, averages of their loop's crossings.
            let extra = self.centre_masks.clone();
            if extra.is_empty() && self.tris.len() <= Flat::MAX {
                let corners = self.tris.iter().flatten();
                let word = corners
                    .enumerate()
                    .fold(self.tris.len() as u64, |w, (q, &r)| {
                        w | (r as u64) << (4 + 4 * q)
                    });
                let block = self.flat[cache_key / FLAT_BLOCK]
                    .get_or_insert_with(|| Box::new([0; FLAT_BLOCK]));
                block[cache_key % FLAT_BLOCK] = word;
            }
            self.cache[cache_key] = Some(Box::new(Cached {
                tris: self.tris.clone(),
                extra,
            }));
        }
        self.tris.len()
    }

    /// The mean of the crossing points of the edges in `mask`, summed in edge order.
    fn mask_centre(&self, mask: u16) -> Vec3 {
        let mut sum = Vec3::ZERO;
        for e in 0..12 {
            if mask & (1 << e) != 0 {
                sum += self.points[e];
            }
        }
        sum / mask.count_ones() as f32
    }

    fn loop_slice(&self, l: usize) -> (usize, usize) {
        (self.loop_starts[l], self.loop_starts[l + 1])
    }

    fn pos(&self, r: u8) -> Vec3 {
        if r < 12 {
            self.points[r as usize]
        } else {
            self.extra[r as usize - 12]
        }
    }

    fn disk(&mut self, l: usize) {
        let (s, e) = self.loop_slice(l);
        let n = e - s;
        let lp: [u8; 12] = std::array::from_fn(|i| if i < n { self.loops[s + i] } else { 0 });
        if n == 3 {
            self.tris.push([lp[0], lp[1], lp[2]]);
            return;
        }
        if n <= 6 {
            // A fan apex whose diagonals never join two points of one face.
            let apex = (0..n).find(|&k| (2..n - 1).all(|j| !share_face(lp[k], lp[(k + j) % n])));
            if let Some(k) = apex {
                for j in 1..n - 1 {
                    self.tris
                        .push([lp[k], lp[(k + j) % n], lp[(k + j + 1) % n]]);
                }
                return;
            }
        }
        // Summed in edge order, as a cached triangulation recomputes it.
        let mask = lp[..n].iter().fold(0u16, |m, &r| m | (1 << r));
        let c = self.mask_centre(mask);
        let ci = (12 + self.extra.len()) as u8;
        self.extra.push(c);
        self.centre_masks.push(mask);
        for j in 0..n {
            self.tris.push([ci, lp[j], lp[(j + 1) % n]]);
        }
    }

    /// Stitches loop `p` (walked forward) to loop `q` (walked backward): boundary edges
    /// are used in loop direction, like [`CellPolygons::disk`].
    fn stitch(&mut self, p: &[u8], q: &[u8]) {
        let (n, m) = (p.len(), q.len());
        // Start with the rung between p[0] and the nearest point of q.
        let p0 = self.pos(p[0]);
        let mut j0 = 0;
        for j in 1..m {
            if self.pos(q[j]).distance_squared(p0) < self.pos(q[j0]).distance_squared(p0) {
                j0 = j;
            }
        }
        let (mut i, mut j) = (0usize, 0usize);
        let qat = |j: usize| q[(j0 + m - (j % m)) % m];
        // A monotone path from rung (0, 0) to rung (n, m), where rung (i, j) is the same as
        // (i + n, j) and (i, j + m). It starts by advancing `p`, reaches i = n only after
        // j >= 1 and j = m only at its last step, so that no rung repeats.
        while i < n || j < m {
            let advance_p = if i == 0 {
                true
            } else if i == n {
                false
            } else if j + 1 >= m {
                true
            } else if i + 1 == n && j == 0 {
                false
            } else {
                let dp = self.pos(p[(i + 1) % n]).distance_squared(self.pos(qat(j)));
                let dq = self.pos(qat(j + 1)).distance_squared(self.pos(p[i % n]));
                dp <= dq
            };
            if advance_p {
                self.tris.push([p[i % n], p[(i + 1) % n], qat(j)]);
                i += 1;
            } else {
                self.tris.push([qat(j + 1), qat(j), p[i % n]]);
                j += 1;
            }
        }
    }

    fn tube(&mut self, l: usize, m: usize) {
        let (s1, e1) = self.loop_slice(l);
        let (s2, e2) = self.loop_slice(m);
        let a: Vec<u8> = self.loops[s1..e1].to_vec();
        let b: Vec<u8> = self.loops[s2..e2].to_vec();
        let conflict = a.iter().any(|&x| b.iter().any(|&y| share_face(x, y)));
        if !conflict {
            self.stitch(&a, &b);
            return;
        }
        // A ring of interior vertices between the loops, parallel to `a`.
        let centre =
            a.iter().chain(&b).map(|&r| self.pos(r)).sum::<Vec3>() / (a.len() + b.len()) as f32;
        let mut ring = Vec::with_capacity(a.len());
        for &r in &a {
            ring.push((12 + self.extra.len()) as u8);
            self.extra.push((self.pos(r) + centre) * 0.5);
            self.centre_masks.push(0);
        }
        let ring_rev: Vec<u8> = ring.iter().rev().copied().collect();
        self.stitch(&a, &ring_rev);
        self.stitch(&ring, &b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values uniform in [-1, 1) from a linear congruential generator seeded with `seed`.
    fn uniform(mut seed: u64) -> impl FnMut() -> f32 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    /// The shared table of sign-decided triangulations holds what a thread's cache holds
    /// under those keys, built from random values; every other configuration is 0 there.
    #[test]
    fn sign_table_is_the_cache() {
        let mut next = uniform(11);
        for rule in [CellRule::Mc33, CellRule::Classic] {
            let mut cell = CellPolygons::default();
            let table = CellPolygons::default().sign_table(rule);
            let mut seen = [false; 256];
            for _ in 0..40_000 {
                let v: [f32; 8] = std::array::from_fn(|_| next());
                let config = (0..8).fold(0usize, |m, c| m | ((v[c] < 0.0) as usize) << c);
                seen[config] = true;
                cell.build(&v, rule);
            }
            let mut inline = 0;
            for config in 0..256 {
                assert!(seen[config], "{rule:?}: configuration {config} never drawn");
                let cached = cell.flat_word(cache_key(config as u8, 0, rule));
                if rule == CellRule::Mc33 && AMBIGUOUS_FACES[config] != 0 {
                    assert_eq!(table[config], 0, "{rule:?}: ambiguous {config}");
                    continue;
                }
                assert_eq!(table[config], cached, "{rule:?}: configuration {config}");
                inline += (cached != 0) as usize;
            }
            // Classic: every crossed configuration but the 24 seven-sided polygons (fanned
            // about an added centre); MC33: fewer, those without ambiguous faces and
            // without the interior test (126).
            let want = if rule == CellRule::Classic { 230 } else { 126 };
            assert_eq!(inline, want, "{rule:?}: configurations in the table");
        }
    }

    /// Inline triangulations are the cached ones, for every key they hold, both rules.
    #[test]
    fn inline_triangulations_equal_the_cached_ones() {
        let mut next = uniform(7);
        for rule in [CellRule::Mc33, CellRule::Classic] {
            let mut cell = CellPolygons::default();
            for _ in 0..20_000 {
                let v: [f32; 8] = std::array::from_fn(|_| next());
                cell.build(&v, rule);
            }
            let mut held = 0;
            for key in 0..KEYS {
                let f = cell.flat_at(key);
                if f.len == 0 {
                    continue;
                }
                held += 1;
                let c = cell
                    .cached_at(key)
                    .expect("an inline entry has a cached one");
                assert!(c.extra.is_empty());
                assert_eq!(&f.tris[..f.len as usize], &c.tris[..], "key {key}");
            }
            assert!(held > 100, "{rule:?}: {held} inline triangulations");
        }
    }
}
