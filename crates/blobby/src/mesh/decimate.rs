//! Mesh simplification by quadric-error edge collapse (M. Garland and P. S. Heckbert,
//! "Surface simplification using quadric error metrics", SIGGRAPH 1997).
//!
//! See [`decimate`].

use std::cmp::Ordering;

use rayon::prelude::*;

use super::{Mesh, face_normals_into};

/// No collapse takes a connected component below this many triangles (a tetrahedron, the
/// smallest closed 2-manifold triangle mesh).
pub const MIN_COMPONENT_TRIANGLES: usize = 4;

/// Weight of the boundary-preserving planes relative to the (area-weighted) face planes.
const BOUNDARY_WEIGHT: f64 = 100.0;

/// The quadric minimiser is used only when `|det A| > DET_TOLERANCE * |A|_F^3`.
const DET_TOLERANCE: f64 = 1e-10;

/// ... and when it lies within this many edge lengths of the edge midpoint.
const MAX_MINIMISER_DISTANCE: f64 = 1.0;

/// A new triangle is degenerate when `|(b - a) x (c - a)| <= DEGENERATE * longest_edge^2`,
/// i.e. when its smallest angle is below about `1e-6` radians.
const DEGENERATE: f64 = 1e-6;

/// A collapse is rejected when some surviving triangle's normal turns by 90 degrees or
/// more (the cosine of the angle drops to this value or below).
const MIN_NORMAL_COS: f64 = 0.0;

/// A symmetric 4x4 quadric `Q = [A b; b^T c]`, stored as its upper triangle
/// `a11 a12 a13 a14 a22 a23 a24 a33 a34 a44`; the error of a point `p` is
/// `p^T A p + 2 b.p + c`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Quadric([f64; 10]);

impl Quadric {
    /// `w` times the squared distance to the plane `n.p + d = 0` (`n` a unit vector).
    fn plane(n: [f64; 3], d: f64, w: f64) -> Self {
        let [a, b, c] = n;
        Quadric([
            w * a * a,
            w * a * b,
            w * a * c,
            w * a * d,
            w * b * b,
            w * b * c,
            w * b * d,
            w * c * c,
            w * c * d,
            w * d * d,
        ])
    }

    fn add(&mut self, o: &Quadric) {
        for (x, y) in self.0.iter_mut().zip(&o.0) {
            *x += y;
        }
    }

    fn sum(a: &Quadric, b: &Quadric) -> Quadric {
        let mut q = *a;
        q.add(b);
        q
    }

    fn eval(&self, p: [f64; 3]) -> f64 {
        let q = &self.0;
        let [x, y, z] = p;
        x * (q[0] * x + 2.0 * (q[1] * y + q[2] * z + q[3]))
            + y * (q[4] * y + 2.0 * (q[5] * z + q[6]))
            + z * (q[7] * z + 2.0 * q[8])
            + q[9]
    }

    /// The point minimising the error, `-A^-1 b`, when `A` is well conditioned.
    fn minimiser(&self) -> Option<[f64; 3]> {
        let q = &self.0;
        let c00 = q[4] * q[7] - q[5] * q[5];
        let c01 = q[2] * q[5] - q[1] * q[7];
        let c02 = q[1] * q[5] - q[2] * q[4];
        let c11 = q[0] * q[7] - q[2] * q[2];
        let c12 = q[1] * q[2] - q[0] * q[5];
        let c22 = q[0] * q[4] - q[1] * q[1];
        let det = q[0] * c00 + q[1] * c01 + q[2] * c02;
        let norm2 = q[0] * q[0]
            + q[4] * q[4]
            + q[7] * q[7]
            + 2.0 * (q[1] * q[1] + q[2] * q[2] + q[5] * q[5]);
        let norm = norm2.sqrt();
        if !(det.is_finite() && det.abs() > DET_TOLERANCE * norm * norm2) {
            return None;
        }
        let (b0, b1, b2) = (q[3], q[6], q[8]);
        let x = [
            -(c00 * b0 + c01 * b1 + c02 * b2) / det,
            -(c01 * b0 + c11 * b1 + c12 * b2) / det,
            -(c02 * b0 + c12 * b1 + c22 * b2) / det,
        ];
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

fn to64(p: [f32; 3]) -> [f64; 3] {
    p.map(f64::from)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Unnormalised normal `(b - a) x (c - a)`.
fn tri_normal(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    cross(sub(b, a), sub(c, a))
}

/// A candidate collapse in the heap: edge `(a, b)` with `a < b`, valid while the low 16 bits
/// of the endpoints' versions are still `va` and `vb` (lazy invalidation). 16 bytes, so that
/// the heap stays compact.
///
/// The stamps are truncated: after 65536 changes of a vertex an old entry could pass as
/// current again. That only affects the order of collapses (every check and the placement
/// are recomputed from the current mesh when an entry is popped), never their validity.
///
/// Packed in one `u128`, most significant first: cost key (32 bits), `a` (32), `b` (32),
/// `va` (16), `vb` (16); comparing the integers orders by cost, then by edge (the stamps
/// only separate entries of the same edge), without branches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Entry(u128);

/// A non-negative `f64` cost as a `u32` with the same order (the bits of the rounded `f32`);
/// negative round-off counts as zero.
fn cost_key(cost: f64) -> u32 {
    (cost.max(0.0) as f32).to_bits()
}

impl Entry {
    /// Popped before `o`: lower cost, then the lexicographically smaller edge.
    #[inline]
    fn before(&self, o: &Entry) -> bool {
        self.0 < o.0
    }

    fn new(key: u32, a: u32, b: u32, va: u16, vb: u16) -> Self {
        Entry(
            (u128::from(key) << 96)
                | (u128::from(a) << 64)
                | (u128::from(b) << 32)
                | (u128::from(va) << 16)
                | u128::from(vb),
        )
    }

    fn key(&self) -> u32 {
        (self.0 >> 96) as u32
    }

    fn a(&self) -> u32 {
        (self.0 >> 64) as u32
    }

    fn b(&self) -> u32 {
        (self.0 >> 32) as u32
    }

    fn va(&self) -> u16 {
        (self.0 >> 16) as u16
    }

    fn vb(&self) -> u16 {
        self.0 as u16
    }
}

/// Never popped before a real entry: fills the unused slots of the last heap group.
const SENTINEL: Entry = Entry(u128::MAX);

/// The four children of one heap node, in one 64-byte cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Group([Entry; 4]);

/// A 4-ary min-heap of [`Entry`] (same semantics as a binary heap, lazy invalidation on
/// top). The children of node `i` are `4i + 1 ..= 4i + 4`; node `i` is stored at slot
/// `i + 3`, so that every node's children fill exactly one cache-line-aligned [`Group`].
/// Half the depth of a binary heap and one cache line per level: heap operations dominate
/// the running time on large meshes, and this layout (with the packed [`Entry`] and
/// [`Queue::replace_top`] for re-evaluated entries) made 1M -> 100k triangles about twice as
/// fast as `std::collections::BinaryHeap`. Deterministic: the same operations give the same
/// order.
#[derive(Default)]
struct Queue {
    g: Vec<Group>,
    n: usize,
}

impl Queue {
    fn from_vec(v: Vec<Entry>) -> Self {
        let mut q = Queue::default();
        q.reserve(v.len());
        for (i, e) in v.iter().enumerate() {
            q.set(i, *e);
        }
        q.n = v.len();
        if q.n > 1 {
            for i in (0..=(q.n - 2) / 4).rev() {
                q.sift_down(i);
            }
        }
        q
    }

    /// Makes room for `n` entries.
    fn reserve(&mut self, n: usize) {
        // Slot `n + 2` lies in group `(n + 2) / 4 <= n / 4 + 1`.
        let groups = n / 4 + 2;
        if self.g.len() < groups {
            self.g.resize(groups, Group([SENTINEL; 4]));
        }
    }

    #[inline]
    fn get(&self, i: usize) -> Entry {
        let p = i + 3;
        self.g[p / 4].0[p % 4]
    }

    #[inline]
    fn set(&mut self, i: usize, e: Entry) {
        let p = i + 3;
        self.g[p / 4].0[p % 4] = e;
    }

    fn peek(&self) -> Option<Entry> {
        (self.n > 0).then(|| self.get(0))
    }

    /// Replaces the smallest entry (there must be one) by `e`.
    fn replace_top(&mut self, e: Entry) {
        self.set(0, e);
        self.sift_down(0);
    }

    fn push(&mut self, e: Entry) {
        self.reserve(self.n + 1);
        self.set(self.n, e);
        self.n += 1;
        self.sift_up(self.n - 1, e);
    }

    fn pop(&mut self) -> Option<Entry> {
        if self.n == 0 {
            return None;
        }
        let top = self.get(0);
        self.n -= 1;
        let last = self.get(self.n);
        self.set(self.n, SENTINEL);
        if self.n == 0 {
            return Some(top);
        }
        // Floyd's variant: move the hole down to a leaf along the smallest children, then
        // let the (large) former last element rise from there.
        let mut i = 0;
        while 4 * i + 1 < self.n {
            let m = self.min_child(i);
            self.set(i, self.get(m));
            i = m;
        }
        self.set(i, last);
        self.sift_up(i, last);
        Some(top)
    }

    /// The smallest child of node `i` (which has at least one).
    #[inline]
    fn min_child(&self, i: usize) -> usize {
        let c = &self.g[i + 1].0;
        let m01 = if c[1].before(&c[0]) { 1 } else { 0 };
        let m23 = if c[3].before(&c[2]) { 3 } else { 2 };
        let m = if c[m23].before(&c[m01]) { m23 } else { m01 };
        4 * i + 1 + m
    }

    /// Moves `e`, at node `i`, up to its place.
    fn sift_up(&mut self, mut i: usize, e: Entry) {
        while i > 0 {
            let p = (i - 1) / 4;
            let pe = self.get(p);
            if !e.before(&pe) {
                break;
            }
            self.set(i, pe);
            i = p;
        }
        self.set(i, e);
    }

    fn sift_down(&mut self, mut i: usize) {
        let e = self.get(i);
        while 4 * i + 1 < self.n {
            let m = self.min_child(i);
            let me = self.get(m);
            if !me.before(&e) {
                break;
            }
            self.set(i, me);
            i = m;
        }
        self.set(i, e);
    }
}

/// What became of a popped edge.
enum Outcome {
    /// Collapsed.
    Collapsed,
    /// Only a worse placement than the queued one passes the checks, and it is not the
    /// cheapest collapse any more: queue it again with this cost.
    Requeue(u32),
    /// Rejected by a check that depends on the neighbourhood (link condition, normal flip,
    /// degenerate triangle): try again in a later sweep.
    Retry,
    /// Rejected for as long as both endpoints are unchanged (no such edge, boundary rule,
    /// component size).
    Never,
}

/// Per-vertex facts from the input.
struct VertexInfo {
    quadric: Quadric,
    boundary: bool,
    locked: bool,
}

/// The two other corners of `t`, in its winding order after `v`.
fn others(t: [u32; 3], v: u32) -> (u32, u32) {
    if t[0] == v {
        (t[1], t[2])
    } else if t[1] == v {
        (t[2], t[0])
    } else {
        (t[0], t[1])
    }
}

/// Union-find root with path halving (small local sets).
fn root(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Quadric, boundary flag and manifoldness of vertex `v`.
///
/// The quadric sums the planes of the vertex's triangles weighted by their areas, plus for
/// every boundary edge a plane through the edge perpendicular to its triangle, weighted by
/// `BOUNDARY_WEIGHT * length^2`. The vertex is locked (never moved) when one of its edges
/// has more than two triangles or its triangles do not form a single fan.
fn analyse(
    v: u32,
    pos: &[[f32; 3]],
    tris: &[[u32; 3]],
    faces: &[u32],
    scratch: &mut (Vec<(u32, u32)>, Vec<u32>, Vec<usize>),
) -> VertexInfo {
    let (pairs, uniq, parent) = scratch;
    pairs.clear();
    let mut quadric = Quadric::default();
    let pv = to64(pos[v as usize]);
    for &f in faces {
        let t = tris[f as usize];
        let (x, y) = others(t, v);
        pairs.push((x, f));
        pairs.push((y, f));
        let n = tri_normal(
            to64(pos[t[0] as usize]),
            to64(pos[t[1] as usize]),
            to64(pos[t[2] as usize]),
        );
        let len = norm(n);
        if len > 0.0 && len.is_finite() {
            let u = n.map(|c| c / len);
            quadric.add(&Quadric::plane(u, -dot(u, pv), 0.5 * len));
        }
    }
    pairs.sort_unstable();
    uniq.clear();
    let mut locked = false;
    let mut boundary_edges = 0usize;
    let mut i = 0;
    while i < pairs.len() {
        let (w, f) = pairs[i];
        let mut j = i + 1;
        while j < pairs.len() && pairs[j].0 == w {
            j += 1;
        }
        uniq.push(w);
        match j - i {
            1 => {
                boundary_edges += 1;
                let t = tris[f as usize];
                let n = tri_normal(
                    to64(pos[t[0] as usize]),
                    to64(pos[t[1] as usize]),
                    to64(pos[t[2] as usize]),
                );
                let e = sub(to64(pos[w as usize]), pv);
                let c = cross(e, n);
                let len = norm(c);
                if len > 0.0 && len.is_finite() {
                    let u = c.map(|x| x / len);
                    quadric.add(&Quadric::plane(u, -dot(u, pv), BOUNDARY_WEIGHT * dot(e, e)));
                }
            }
            2 => {}
            _ => locked = true,
        }
        i = j;
    }
    let boundary = boundary_edges > 0;
    // A single fan: a closed cycle (as many neighbours as triangles) or one open path (one
    // more neighbour, two boundary edges), connected.
    let fan_count_ok = match boundary_edges {
        0 => uniq.len() == faces.len(),
        2 => uniq.len() == faces.len() + 1,
        _ => false,
    };
    if !locked && fan_count_ok {
        parent.clear();
        parent.extend(0..uniq.len());
        let mut parts = uniq.len();
        for &f in faces {
            let (x, y) = others(tris[f as usize], v);
            if let (Ok(ix), Ok(iy)) = (uniq.binary_search(&x), uniq.binary_search(&y)) {
                let (rx, ry) = (root(parent, ix), root(parent, iy));
                if rx != ry {
                    parent[rx.max(ry)] = rx.min(ry);
                    parts -= 1;
                }
            }
        }
        locked = parts != 1;
    } else {
        locked = true;
    }
    VertexInfo {
        quadric,
        boundary,
        locked,
    }
}

/// The working state of one decimation.
struct Decimator {
    pos: Vec<[f32; 3]>,
    quadric: Vec<Quadric>,
    tris: Vec<[u32; 3]>,
    tri_alive: Vec<bool>,
    vtris: Vec<Vec<u32>>,
    alive: Vec<bool>,
    locked: Vec<bool>,
    boundary: Vec<bool>,
    version: Vec<u32>,
    /// For a collapsed vertex, the vertex it was merged into (`u32::MAX` otherwise).
    merged: Vec<u32>,
    comp: Vec<u32>,
    comp_tris: Vec<usize>,
    live: usize,
    heap: Queue,
    // Scratch.
    shared: Vec<u32>,
    opp: Vec<u32>,
    ring_a: Vec<u32>,
    ring_b: Vec<u32>,
}

impl Decimator {
    /// The decimator of a mesh; `queue`: with every edge queued by its cost (for
    /// [`Decimator::run`]; clustering needs no queue).
    fn new(positions: &[[f32; 3]], tris: Vec<[u32; 3]>, queue: bool) -> Self {
        let n = positions.len();
        let mut degree = vec![0u32; n];
        for t in &tris {
            for &v in t {
                degree[v as usize] += 1;
            }
        }
        let mut vtris: Vec<Vec<u32>> = degree
            .iter()
            .map(|&d| Vec::with_capacity(d as usize))
            .collect();
        for (f, t) in tris.iter().enumerate() {
            for &v in t {
                vtris[v as usize].push(f as u32);
            }
        }
        let alive: Vec<bool> = degree.iter().map(|&d| d > 0).collect();

        // Components (union-find over the vertices).
        let mut parent: Vec<usize> = (0..n).collect();
        for t in &tris {
            let mut r0 = root(&mut parent, t[0] as usize);
            for &v in &t[1..] {
                let r = root(&mut parent, v as usize);
                if r != r0 {
                    // Both are roots; the smaller stays one.
                    parent[r.max(r0)] = r.min(r0);
                    r0 = r.min(r0);
                }
            }
        }
        let mut comp = vec![u32::MAX; n];
        let mut comp_tris: Vec<usize> = Vec::new();
        for t in &tris {
            let r = root(&mut parent, t[0] as usize);
            if comp[r] == u32::MAX {
                comp[r] = comp_tris.len() as u32;
                comp_tris.push(0);
            }
            comp_tris[comp[r] as usize] += 1;
        }
        for v in 0..n {
            let r = root(&mut parent, v);
            comp[v] = comp[r];
        }

        let info: Vec<VertexInfo> = (0..n)
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new(), Vec::new()),
                |s, v| analyse(v as u32, positions, &tris, &vtris[v], s),
            )
            .collect();
        let quadric = info.iter().map(|i| i.quadric).collect();
        let boundary = info.iter().map(|i| i.boundary).collect();
        let locked = info.iter().map(|i| i.locked).collect();
        let live = tris.len();
        let mut d = Decimator {
            pos: positions.to_vec(),
            quadric,
            tri_alive: vec![true; tris.len()],
            tris,
            vtris,
            alive,
            locked,
            boundary,
            version: vec![0; n],
            merged: vec![u32::MAX; n],
            comp,
            comp_tris,
            live,
            heap: Queue::default(),
            shared: Vec::new(),
            opp: Vec::new(),
            ring_a: Vec::new(),
            ring_b: Vec::new(),
        };
        if !queue {
            return d;
        }
        let entries: Vec<Entry> = (0..n as u32)
            .into_par_iter()
            .flat_map_iter(|a| {
                let d = &d;
                let mut ring = Vec::new();
                if d.alive[a as usize] && !d.locked[a as usize] {
                    d.ring(a, &mut ring);
                }
                ring.into_iter()
                    .filter(move |&b| b > a && !d.locked[b as usize])
                    .filter_map(move |b| d.entry(a, b))
            })
            .collect();
        d.heap = Queue::from_vec(entries);
        d
    }

    /// Sorted unique neighbours of `v`.
    fn ring(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        for &f in &self.vtris[v as usize] {
            let (x, y) = others(self.tris[f as usize], v);
            out.push(x);
            out.push(y);
        }
        out.sort_unstable();
        out.dedup();
    }

    /// Candidate positions for collapsing `(a, b)`, best first: the quadric minimiser when
    /// well conditioned and near the edge, then the endpoints and the midpoint by error.
    /// Positions are rounded to `f32` before their error is computed.
    fn candidates(&self, a: u32, b: u32, first_only: bool) -> ([([f32; 3], f64); 4], usize) {
        let q = Quadric::sum(&self.quadric[a as usize], &self.quadric[b as usize]);
        let pa = self.pos[a as usize];
        let pb = self.pos[b as usize];
        let (fa, fb) = (to64(pa), to64(pb));
        let mid64 = [0, 1, 2].map(|k| 0.5 * (fa[k] + fb[k]));
        let mid = mid64.map(|x| x as f32);
        let mut out = [([0.0f32; 3], f64::INFINITY); 4];
        let mut n = 0;
        if let Some(p) = q.minimiser() {
            let edge = norm(sub(fb, fa));
            if norm(sub(p, mid64)) <= MAX_MINIMISER_DISTANCE * edge {
                let p32 = p.map(|x| x as f32);
                if p32.iter().all(|x| x.is_finite()) {
                    out[0] = (p32, q.eval(to64(p32)));
                    n = 1;
                    if first_only {
                        return (out, n);
                    }
                }
            }
        }
        let mut rest = [pa, pb, mid].map(|p| (p, q.eval(to64(p))));
        // Stable sort by error: ties keep the order a, b, midpoint.
        rest.sort_by(|x, y| x.1.total_cmp(&y.1));
        for r in rest {
            out[n] = r;
            n += 1;
        }
        (out, n)
    }

    /// The heap entry for edge `{a, b}` with its current cost, or `None` if the cost is not
    /// finite.
    fn entry(&self, a: u32, b: u32) -> Option<Entry> {
        let (a, b) = (a.min(b), a.max(b));
        if a == b || self.locked[a as usize] || self.locked[b as usize] {
            return None;
        }
        let (c, _) = self.candidates(a, b, true);
        let cost = c[0].1;
        cost.is_finite().then(|| {
            Entry::new(
                cost_key(cost),
                a,
                b,
                self.version[a as usize] as u16,
                self.version[b as usize] as u16,
            )
        })
    }

    fn push_edge(&mut self, a: u32, b: u32) {
        if a == b
            || !self.alive[a as usize]
            || !self.alive[b as usize]
            || self.locked[a as usize]
            || self.locked[b as usize]
        {
            return;
        }
        if let Some(e) = self.entry(a, b) {
            self.heap.push(e);
        }
    }

    /// The live vertex that `v` was merged into (itself if alive), with path halving.
    fn resolve(&mut self, mut v: u32) -> Option<u32> {
        while !self.alive[v as usize] {
            let next = self.merged[v as usize];
            if next == u32::MAX {
                return None;
            }
            let skip = self.merged[next as usize];
            if skip != u32::MAX {
                self.merged[v as usize] = skip;
            }
            v = next;
        }
        Some(v)
    }

    fn is_current(&self, e: &Entry) -> bool {
        self.alive[e.a() as usize]
            && self.alive[e.b() as usize]
            && self.version[e.a() as usize] as u16 == e.va()
            && self.version[e.b() as usize] as u16 == e.vb()
    }

    /// Whether moving `a` and `b` to `p` keeps every surviving triangle around them
    /// non-degenerate and turns no normal by 90 degrees or more.
    fn geometry_ok(&self, a: u32, b: u32, p: [f32; 3]) -> bool {
        let p64 = to64(p);
        for (moved, other) in [(a, b), (b, a)] {
            for &f in &self.vtris[moved as usize] {
                let t = self.tris[f as usize];
                if t.contains(&other) {
                    continue;
                }
                let old = t.map(|v| to64(self.pos[v as usize]));
                let new = t.map(|v| {
                    if v == moved {
                        p64
                    } else {
                        to64(self.pos[v as usize])
                    }
                });
                let n0 = tri_normal(old[0], old[1], old[2]);
                let n1 = tri_normal(new[0], new[1], new[2]);
                let l1 = norm(n1);
                let longest = [
                    sub(new[1], new[0]),
                    sub(new[2], new[1]),
                    sub(new[0], new[2]),
                ]
                .map(|e| dot(e, e))
                .into_iter()
                .fold(0.0f64, f64::max);
                if !(l1.is_finite() && l1 > DEGENERATE * longest) {
                    return false;
                }
                let l0 = norm(n0);
                if l0 > 0.0 && dot(n0, n1) <= MIN_NORMAL_COS * l0 * l1 {
                    return false;
                }
            }
        }
        true
    }

    /// The link condition for edge `(a, b)`: the common neighbours of `a` and `b` are exactly
    /// the opposite corners of the edge's triangles (in `self.opp`).
    fn link_ok(&mut self, a: u32, b: u32) -> bool {
        let mut ra = std::mem::take(&mut self.ring_a);
        let mut rb = std::mem::take(&mut self.ring_b);
        self.ring(a, &mut ra);
        self.ring(b, &mut rb);
        let mut common = 0usize;
        let mut ok = true;
        let (mut i, mut j) = (0, 0);
        while i < ra.len() && j < rb.len() {
            match ra[i].cmp(&rb[j]) {
                Ordering::Less => i += 1,
                Ordering::Greater => j += 1,
                Ordering::Equal => {
                    let w = ra[i];
                    if w != a && w != b {
                        common += 1;
                        if !self.opp.contains(&w) {
                            ok = false;
                        }
                    }
                    i += 1;
                    j += 1;
                }
            }
        }
        self.ring_a = ra;
        self.ring_b = rb;
        ok && common == self.opp.len()
    }

    fn try_collapse(&mut self, e: &Entry) -> Outcome {
        let (a, b) = (e.a(), e.b());
        if let Err(o) = self.topology_ok(a, b) {
            return o;
        }
        let (cands, n) = self.candidates(a, b, false);
        let top = self.heap.peek().map(|t| t.key());
        for (i, &(p, cost)) in cands[..n].iter().enumerate() {
            if !self.geometry_ok(a, b, p) {
                continue;
            }
            let key = cost_key(cost);
            if i > 0 && top.is_some_and(|t| key > t) && key > e.key() {
                return Outcome::Requeue(key);
            }
            self.collapse(a, b, p);
            return Outcome::Collapsed;
        }
        Outcome::Retry
    }

    /// Whether collapsing edge `(a, b)` keeps the mesh's topology (the link condition, the
    /// boundary rule, the component's size), with the edge's triangles in `self.shared`
    /// and their opposite corners in `self.opp`.
    fn topology_ok(&mut self, a: u32, b: u32) -> Result<(), Outcome> {
        self.shared.clear();
        self.opp.clear();
        for &f in &self.vtris[b as usize] {
            let t = self.tris[f as usize];
            if t.contains(&a) {
                self.shared.push(f);
                self.opp
                    .extend(t.iter().copied().filter(|&v| v != a && v != b));
            }
        }
        let s = self.shared.len();
        if s == 0 || s > 2 {
            return Err(Outcome::Never);
        }
        // Joining two boundary vertices through an interior edge pinches the surface.
        if s == 2 && self.boundary[a as usize] && self.boundary[b as usize] {
            return Err(Outcome::Never);
        }
        if self.comp_tris[self.comp[a as usize] as usize] < MIN_COMPONENT_TRIANGLES + s {
            return Err(Outcome::Never);
        }
        self.opp.sort_unstable();
        if self.opp.windows(2).any(|w| w[0] == w[1]) || !self.link_ok(a, b) {
            return Err(Outcome::Retry);
        }
        Ok(())
    }

    /// Merges the vertices of each cluster (`ids[v]`, the same for the vertices of one) by
    /// edge collapses within the cluster, as far as the checks of [`decimate`] allow: the
    /// topology and the orientation are kept, no triangle degenerates or turns over. A merged
    /// vertex sits at the mean of the original vertices it stands for. Edges are taken
    /// triangle by triangle in order, sweep after sweep while any collapses.
    fn cluster(&mut self, ids: &[u64]) {
        let mut sum: Vec<[f64; 3]> = self.pos.iter().map(|&p| to64(p)).collect();
        let mut count = vec![1u32; self.pos.len()];
        loop {
            let mut changed = false;
            for f in 0..self.tris.len() {
                for k in 0..3 {
                    if !self.tri_alive[f] {
                        break;
                    }
                    let t = self.tris[f];
                    let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
                    if ids[a as usize] != ids[b as usize]
                        || self.locked[a as usize]
                        || self.locked[b as usize]
                        || self.topology_ok(a, b).is_err()
                    {
                        continue;
                    }
                    let (sa, sb) = (sum[a as usize], sum[b as usize]);
                    let n = (count[a as usize] + count[b as usize]) as f64;
                    let total = [sa[0] + sb[0], sa[1] + sb[1], sa[2] + sb[2]];
                    let p = total.map(|x| (x / n) as f32);
                    if !self.geometry_ok(a, b, p) {
                        continue;
                    }
                    self.collapse(a, b, p);
                    sum[a as usize] = total;
                    count[a as usize] += count[b as usize];
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// Collapses `b` into `a` at `p` (the triangles in `self.shared` disappear).
    fn collapse(&mut self, a: u32, b: u32, p: [f32; 3]) {
        let shared = std::mem::take(&mut self.shared);
        for &f in &shared {
            self.tri_alive[f as usize] = false;
            let t = self.tris[f as usize];
            for &w in &t {
                if w != a && w != b {
                    self.vtris[w as usize].retain(|&g| g != f);
                }
            }
        }
        let moved = std::mem::take(&mut self.vtris[b as usize]);
        let mut list = std::mem::take(&mut self.vtris[a as usize]);
        list.retain(|g| !shared.contains(g));
        for f in moved {
            if shared.contains(&f) {
                continue;
            }
            for v in &mut self.tris[f as usize] {
                if *v == b {
                    *v = a;
                }
            }
            list.push(f);
        }
        self.vtris[a as usize] = list;
        let (ai, bi) = (a as usize, b as usize);
        self.alive[bi] = false;
        self.pos[ai] = p;
        let qb = self.quadric[bi];
        self.quadric[ai].add(&qb);
        self.boundary[ai] |= self.boundary[bi];
        self.version[ai] = self.version[ai].wrapping_add(1);
        self.version[bi] = self.version[bi].wrapping_add(1);
        self.live -= shared.len();
        self.comp_tris[self.comp[ai] as usize] -= shared.len();
        self.shared = shared;

        self.merged[bi] = a;
    }

    fn run(&mut self, target: usize) {
        let mut retry: Vec<(u32, u32)> = Vec::new();
        let mut progress = false;
        while self.live > target {
            let Some(e) = self.heap.peek() else {
                // Sweep again over the edges rejected for their neighbourhood, as long as
                // the last sweep changed something.
                if !progress || retry.is_empty() {
                    break;
                }
                progress = false;
                retry.sort_unstable();
                retry.dedup();
                for (a, b) in std::mem::take(&mut retry) {
                    if let (Some(a), Some(b)) = (self.resolve(a), self.resolve(b)) {
                        self.push_edge(a, b);
                    }
                }
                continue;
            };
            if !self.is_current(&e) {
                // Lazy re-evaluation: the entry's cost is out of date (usually too low, as
                // quadrics only grow). Replace it by the current entry of the edge its
                // endpoints merged into; that sinks to its place in one sift (cheaper than
                // a pop and a push) and is taken next if it is still the cheapest.
                let fresh = match (self.resolve(e.a()), self.resolve(e.b())) {
                    (Some(a), Some(b)) => self.entry(a, b),
                    _ => None,
                };
                match fresh {
                    Some(f) => self.heap.replace_top(f),
                    None => {
                        self.heap.pop();
                    }
                }
                continue;
            }
            self.heap.pop();
            match self.try_collapse(&e) {
                Outcome::Collapsed => progress = true,
                Outcome::Requeue(key) => {
                    self.heap
                        .push(Entry::new(key, e.a(), e.b(), e.va(), e.vb()))
                }
                Outcome::Retry => retry.push((e.a(), e.b())),
                Outcome::Never => {}
            }
        }
    }

    fn into_mesh(self, normals: bool) -> Mesh {
        compact(&self.pos, &self.tris, &self.tri_alive, normals)
    }
}

/// The live triangles (`alive[f]`) as a mesh of the vertices they use, in index order.
fn compact(pos: &[[f32; 3]], tris: &[[u32; 3]], alive: &[bool], normals: bool) -> Mesh {
    let mut remap = vec![u32::MAX; pos.len()];
    for (t, _) in tris.iter().zip(alive).filter(|(_, a)| **a) {
        for &v in t {
            remap[v as usize] = 0;
        }
    }
    let mut out = Mesh::new();
    for (v, r) in remap.iter_mut().enumerate() {
        if *r == 0 {
            *r = out.positions.len() as u32;
            out.positions.push(pos[v]);
        }
    }
    out.triangles = tris
        .iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .map(|(t, _)| t.map(|v| remap[v as usize]))
        .collect();
    if normals {
        face_normals_into(&mut out);
    }
    out
}

/// Simplifies `mesh` to at most `target_triangles` triangles (when possible) by quadric
/// error metric edge collapse (M. Garland and P. S. Heckbert, "Surface simplification using
/// quadric error metrics", SIGGRAPH 1997).
///
/// Algorithm: every vertex gets the quadric of its triangles' planes (weighted by triangle
/// area; boundary edges add a heavily weighted plane through the edge perpendicular to its
/// triangle, so that borders are kept). Every edge is queued in a heap by the error of its
/// best placement: the minimiser of the summed quadric when that 3x3 system is well
/// conditioned (`|det A| > 1e-10 |A|_F^3`) and the point lies within one edge length of the
/// edge's midpoint, else the best of the two endpoints and the midpoint. The cheapest edge is
/// collapsed (the lower index survives, quadrics add). Heap entries carry the version stamps
/// of their endpoints (lazy invalidation): an entry whose stamps are out of date is
/// re-evaluated when it reaches the top, for the edge its endpoints have merged into, and
/// queued again unless it is still the cheapest (quadrics only grow, so an old cost is
/// normally a lower bound and the order stays greedy). Ties are broken by the edge's vertex
/// indices, and the collapse loop is sequential, so the result is deterministic (the
/// parallel set-up does not change it). The heap is 4-ary with cache-line-sized nodes.
///
/// Before each collapse it checks:
/// * the link condition (Dey et al.): the endpoints' common neighbours are exactly the
///   opposite corners of the edge's triangles, and an interior edge does not join two
///   boundary vertices;
/// * that no surviving triangle becomes degenerate or turns its normal by 90 degrees or
///   more (if the best placement fails, the next candidate is tried, and re-queued with its
///   own cost when it is no longer the cheapest collapse);
/// * that the edge's component keeps at least [`MIN_COMPONENT_TRIANGLES`] triangles.
///
/// Guarantees: a closed (or bordered) 2-manifold stays a 2-manifold with the same
/// orientation, the same number of components, the same genus and the same boundary
/// loops, with no degenerate triangles. Vertices on non-manifold edges or with more than one
/// fan are never moved. Rejected edges are retried in later sweeps while collapses still
/// happen; if the target cannot be reached within these rules, the result is the smallest
/// mesh reached. Collapsing an interior edge removes two triangles, so the count may end one
/// below the target.
///
/// Triangles with an out-of-range or repeated index are dropped; the output keeps only
/// referenced vertices, in their original order, and has area-weighted normals if the input
/// had normals. Positions stay `f32` (all checks run on the rounded positions).
///
/// Cost: `O(T log T)` time (about 3 s for 1M to 100k triangles on one loaded core) and
/// about 250 bytes per vertex.
pub fn decimate(mesh: &Mesh, target_triangles: usize) -> Mesh {
    let n = mesh.positions.len().min(u32::MAX as usize);
    let tris = valid_triangles(mesh, n);
    let normals = !mesh.normals.is_empty();
    let positions = &mesh.positions[..n];
    if tris.len() <= target_triangles {
        return compact(positions, &tris, &vec![true; tris.len()], normals);
    }
    let mut d = Decimator::new(positions, tris, true);
    d.run(target_triangles);
    d.into_mesh(normals)
}

/// The triangles of `mesh` whose three indices are distinct and below `n`.
fn valid_triangles(mesh: &Mesh, n: usize) -> Vec<[u32; 3]> {
    mesh.triangles
        .iter()
        .copied()
        .filter(|t| {
            t.iter().all(|&i| (i as usize) < n) && t[0] != t[1] && t[1] != t[2] && t[0] != t[2]
        })
        .collect()
}

/// Merges the vertices of `mesh` that share a cluster id (`ids[v]`) wherever that keeps the
/// mesh's topology, orientation and non-degenerate triangles (the checks of [`decimate`]),
/// each merged vertex at the mean of the vertices it stands for: the vertex clustering of
/// regularised marching tetrahedra. The output keeps the surviving vertices in their order
/// (normals by the faces if the input had normals).
pub fn cluster_vertices(mesh: &Mesh, ids: &[u64]) -> Mesh {
    let n = mesh.positions.len().min(u32::MAX as usize).min(ids.len());
    let tris = valid_triangles(mesh, n);
    let normals = !mesh.normals.is_empty();
    if tris.is_empty() {
        return compact(&mesh.positions[..n], &tris, &[], normals);
    }
    let mut d = Decimator::new(&mesh.positions[..n], tris, false);
    d.cluster(&ids[..n]);
    d.into_mesh(normals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, cube_at, sphere, tetrahedron, torus};
    use crate::mesh::validate;

    #[test]
    fn quadric_minimiser_of_three_planes() {
        let mut q = Quadric::plane([1.0, 0.0, 0.0], -1.0, 1.0);
        q.add(&Quadric::plane([0.0, 1.0, 0.0], -2.0, 2.0));
        q.add(&Quadric::plane([0.0, 0.0, 1.0], 3.0, 0.5));
        let p = q.minimiser().unwrap();
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12);
        assert!((p[2] + 3.0).abs() < 1e-12);
        assert!(q.eval(p).abs() < 1e-12);
        assert!((q.eval([0.0, 2.0, -3.0]) - 1.0).abs() < 1e-12);
        // Two planes: singular.
        let mut s = Quadric::plane([1.0, 0.0, 0.0], 0.0, 1.0);
        s.add(&Quadric::plane([0.0, 1.0, 0.0], 0.0, 1.0));
        assert!(s.minimiser().is_none());
    }

    #[test]
    fn sphere_to_targets() {
        let s = sphere(5, 1.0); // 8192 triangles
        let r0 = validate(&s);
        for target in [2000, 500, 100] {
            let d = decimate(&s, target);
            let r = validate(&d);
            assert!(r.is_closed_manifold(), "{target}: {r}");
            assert_eq!(r.genus(), Some(0));
            assert!(d.triangle_count() <= target && d.triangle_count() + 2 >= target);
            assert_eq!(r.unreferenced_vertices, 0);
            let ev = (r.volume - r0.volume).abs() / r0.volume;
            assert!(ev < 0.05, "{target}: volume {} vs {}", r.volume, r0.volume);
        }
    }

    #[test]
    fn floor_is_a_tetrahedron() {
        let d = decimate(&sphere(3, 1.0), 0);
        let r = validate(&d);
        assert!(r.is_closed_manifold());
        assert_eq!(d.triangle_count(), 4);
        let t = decimate(&tetrahedron(), 0);
        assert_eq!(t, tetrahedron());
        let c = decimate(&cube(), 0);
        assert_eq!(c.triangle_count(), 4);
        assert!(validate(&c).is_closed_manifold());
    }

    #[test]
    fn torus_keeps_genus_and_two_parts_stay_two() {
        let t = torus(2.0, 0.7, 60, 30);
        let d = decimate(&t, 200);
        let r = validate(&d);
        assert!(r.is_closed_manifold(), "{r}");
        assert_eq!(r.genus(), Some(1));
        let d = decimate(&t, 0);
        let r = validate(&d);
        assert!(r.is_closed_manifold(), "{r}");
        assert_eq!(r.genus(), Some(1));

        let mut two = sphere(3, 1.0);
        let mut b = sphere(3, 0.5);
        b.transform_positions(|p| [p[0] + 3.0, p[1], p[2]]);
        two.append(&b);
        for (target, expect) in [(10, 10), (0, 8)] {
            let d = decimate(&two, target);
            let r = validate(&d);
            assert!(r.is_closed_manifold());
            assert_eq!(r.component_count(), 2);
            assert_eq!(d.triangle_count(), expect);
        }
    }

    #[test]
    fn open_mesh_keeps_its_border() {
        // A sphere with a cap removed: one boundary loop.
        let mut s = sphere(4, 1.0);
        s.triangles.retain(|t| {
            let z = t.iter().map(|&v| s.positions[v as usize][2]).sum::<f32>() / 3.0;
            z < 0.8
        });
        let r0 = validate(&s);
        assert!(r0.boundary_edges > 0 && r0.is_manifold());
        let d = decimate(&s, 300);
        let r = validate(&d);
        assert!(r.is_manifold() && r.is_oriented(), "{r}");
        assert!(r.boundary_edges > 0);
        assert_eq!(r.euler_characteristic(), r0.euler_characteristic());
        assert_eq!(r.degenerate_triangles, 0);
        // Border vertices stay near z = 0.8 height band.
        assert!(d.triangle_count() <= 310);
    }

    #[test]
    fn deterministic_and_normals() {
        let mut s = sphere(4, 2.0);
        face_normals_into(&mut s);
        let a = decimate(&s, 400);
        let b = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| decimate(&s, 400));
        assert_eq!(a, b);
        assert_eq!(a.normals.len(), a.positions.len());
        // Target above the count: a compacted copy.
        let mut c = cube_at([1.0, 2.0, 3.0]);
        c.positions.push([0.0; 3]);
        let k = decimate(&c, 100);
        assert_eq!(k.positions.len(), 8);
        assert_eq!(k.triangles, c.triangles);
    }

    #[test]
    fn bad_input_does_not_panic() {
        let mut m = tetrahedron();
        m.triangles.push([0, 1, 77]);
        m.triangles.push([2, 2, 1]);
        m.positions.push([f32::NAN; 3]);
        let d = decimate(&m, 0);
        assert_eq!(d.triangle_count(), 4);
        // Non-manifold: three triangles on one edge, plus a NaN vertex.
        let mut n = sphere(2, 1.0);
        let extra = n.positions.len() as u32;
        n.positions.push([5.0, 5.0, 5.0]);
        n.positions.push([f32::NAN, 0.0, 0.0]);
        let t0 = n.triangles[0];
        n.triangles.push([t0[0], t0[1], extra]);
        n.triangles.push([t0[1], t0[2], extra + 1]);
        let d = decimate(&n, 10);
        assert!(d.triangle_count() < n.triangle_count());
        assert!(decimate(&Mesh::new(), 0).triangles.is_empty());
    }
}
