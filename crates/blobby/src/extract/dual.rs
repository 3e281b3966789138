//! Dual methods: vertices inside the cells, one quad around every crossed grid edge.
//!
//! - Surface nets (Gibson 1998): each vertex at the mean of its crossings (the mass point,
//!   without Gibson's relaxation; `--smooth` relaxes the whole mesh).
//! - Dual contouring (Ju, Losasso, Schaefer and Warren 2002): each vertex where the planes
//!   through its crossings, normal to the field's gradient there (the grid's central
//!   differences for volumes), meet best: the minimiser of their quadratic error, solved by an
//!   eigendecomposition that drops the directions the planes do not fix (so a vertex on a
//!   flat face stays at the mass point along it), and kept in its cell. Sharp edges and
//!   corners of CSG come out sharp.
//!
//! **Manifold, as in manifold dual contouring** (Schaefer, Ju and Warren 2007): a cell has
//! one vertex per component of its classic Marching Cubes surface (vertex kind `k` of the
//! cell's lower node is its component `k`), not one for the whole cell, and the quad around
//! a crossed edge joins, in each of the edge's four cells, the vertex of the component that
//! edge belongs to. Classic Marching Cubes never joins inside corners across an ambiguous face,
//! from either side, so the mesh is the dual of a closed manifold mesh: closed, oriented, and
//! manifold except where one component of a cell meets a face twice and its neighbour's does
//! too (then two quads' edges coincide); validation counts those edges.
//!
//! A cell emits the quads of the three edges on its upper corner lines (the x edge at offset
//! `(0, 1, 1)`, the y edge at `(1, 0, 1)`, the z edge at `(1, 1, 0)`), whose other cells all
//! lie above it: so a brick reads one node layer past its upper faces ([`Rule::REACH`] 1)
//! and every quad is made once. Quads are split along their shorter diagonal.

use super::cell::{CellPolygons, CellRule};
use super::rule::{BrickNodes, Cell, Emit, Rule};
use crate::field::Aabb;
use crate::grid::{CORNERS, EDGE_AXIS, EDGES};
use glam::{DMat3, DVec3, Vec3};
use std::sync::OnceLock;

/// Per sign configuration, the component of the classic Marching Cubes surface each cell
/// edge belongs to (`NONE` when the edge is not crossed).
struct Components {
    of_edge: [[u8; 12]; 256],
}

const NONE: u8 = u8::MAX;

/// The most components one cell's classic surface has.
const MAX_COMPONENTS: usize = 4;

fn components() -> &'static Components {
    static TABLE: OnceLock<Components> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut cell = CellPolygons::default();
        let mut of_edge = [[NONE; 12]; 256];
        for (config, row) in of_edge.iter_mut().enumerate().skip(1).take(254) {
            let v: [f32; 8] =
                std::array::from_fn(|c| if (config >> c) & 1 == 1 { -1.0 } else { 1.0 });
            cell.build(&v, CellRule::Classic);
            // Union of the corners of each triangle (edges, and any vertex the rule adds).
            let mut parent: [u8; 32] = std::array::from_fn(|e| e as u8);
            fn find(p: &mut [u8; 32], mut e: u8) -> u8 {
                while p[e as usize] != e {
                    e = p[e as usize];
                }
                e
            }
            for t in &cell.tris {
                for k in 1..3 {
                    let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
            let crossed = |e: usize| {
                let [a, b] = EDGES[e];
                ((config >> a) & 1) != ((config >> b) & 1)
            };
            let mut next = 0u8;
            let mut label = [NONE; 12];
            for e in 0..12 {
                if !crossed(e) {
                    continue;
                }
                let r = find(&mut parent, e as u8) as usize;
                if label[r] == NONE {
                    label[r] = next;
                    next += 1;
                }
                row[e] = label[r];
            }
            debug_assert!(next as usize <= MAX_COMPONENTS);
        }
        Components { of_edge }
    })
}

/// The cell edge along `axis` from corner offset `o` (each coordinate 0 or 1).
fn cell_edge(axis: usize, o: [usize; 3]) -> usize {
    (0..12)
        .find(|&e| {
            let c = CORNERS[EDGES[e][0]];
            EDGE_AXIS[e] == axis && (0..3).all(|a| c[a] as usize == o[a])
        })
        .expect("an edge of the cell")
}

/// Per axis, the cell edge of each of the four cells around an upper corner line: `EDGE_AT[a][q]`
/// for the cell at quad position `q` (see [`QUAD`]).
fn edges_at() -> &'static [[usize; 4]; 3] {
    static TABLE: OnceLock<[[usize; 4]; 3]> = OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|a| {
            std::array::from_fn(|q| {
                let cell = QUAD[a][q];
                let lo = line_node(a);
                cell_edge(a, [0, 1, 2].map(|x| lo[x] - cell[x]))
            })
        })
    })
}

/// The lower node of the upper corner line along `axis`, as an offset from the cell.
const fn line_node(axis: usize) -> [usize; 3] {
    match axis {
        0 => [0, 1, 1],
        1 => [1, 0, 1],
        _ => [1, 1, 0],
    }
}

/// The four cells around each axis's upper corner line, as offsets from the cell,
/// counter-clockwise seen from the axis's positive end.
const QUAD: [[[usize; 3]; 4]; 3] = [
    [[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]],
    [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]],
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
];

/// Surface nets or dual contouring.
pub(crate) struct Dual {
    /// Place vertices by the quadratic error of the crossings' planes (dual contouring), or
    /// at their mean (surface nets).
    pub(crate) sharp: bool,
}

impl Rule for Dual {
    /// A vertex per surface component of a cell, and one per surface segment of a face
    /// where a side must be split (two per face, for each of the three face directions).
    const KINDS: usize = MAX_COMPONENTS + 6;
    const REACH: usize = 1;
    type Scratch = Crossings;

    fn scratch(&self) -> Crossings {
        Crossings::default()
    }

    #[inline]
    fn segment(_: usize) -> Option<[[u8; 3]; 2]> {
        None
    }

    fn brick(&self, b: &BrickNodes<'_>, s: &mut Crossings) {
        if self.sharp {
            s.fill(b);
        }
    }

    fn cell(&self, c: &Cell<'_>, s: &mut Crossings, out: &mut impl Emit) {
        let table = components();
        count_boundary_crossings(c, out);
        for axis in 0..3 {
            let lo = line_node(axis);
            let mut hi = lo;
            hi[axis] += 1;
            let (a, b) = (c.node(lo), c.node(hi));
            if (a < 0.0) == (b < 0.0) {
                continue;
            }
            if !QUAD[axis].iter().all(|&q| c.has_cell(q)) {
                // The edge lies on the grid's upper faces: the surface leaves the grid.
                continue;
            }
            let mut ids = [0u32; 4];
            let mut configs = [0u8; 4];
            for (q, id) in ids.iter_mut().enumerate() {
                let at = QUAD[axis][q];
                let v = c.corners_at(at);
                let config = v
                    .iter()
                    .enumerate()
                    .fold(0u8, |m, (k, &x)| m | (((x < 0.0) as u8) << k));
                configs[q] = config;
                let comp = table.of_edge[config as usize][edges_at()[axis][q]];
                debug_assert_ne!(comp, NONE);
                *id = out.vertex(comp as usize, at, || {
                    let p = self.place(c, at, &v, &table.of_edge[config as usize], comp, s);
                    (0.0, p + Vec3::from(at.map(|x| x as f32)))
                });
            }
            // The quad's corners counter-clockwise seen from outside: around the axis from
            // its positive end when the line's lower node is inside. Between two corners, the
            // vertex that splits their side where it would be the side of another quad too.
            let order: [usize; 4] = if a < 0.0 { [0, 1, 2, 3] } else { [3, 2, 1, 0] };
            let mut poly = [0u32; 8];
            let mut len = 0;
            let mut split = None;
            for k in 0..4 {
                let (x, y) = (order[k], order[(k + 1) % 4]);
                poly[len] = ids[x];
                len += 1;
                if let Some(m) = side_vertex(c, axis, [x, y], [configs[x], configs[y]], out) {
                    split.get_or_insert(len);
                    poly[len] = m;
                    len += 1;
                }
            }
            match split {
                None => {
                    let p = ids.map(|i| out.position(i));
                    let (q0, q1, q2, q3) = (poly[0], poly[1], poly[2], poly[3]);
                    let (x0, x1, x2, x3) = (order[0], order[1], order[2], order[3]);
                    if p[x0].distance_squared(p[x2]) <= p[x1].distance_squared(p[x3]) {
                        out.tri([q0, q1, q2]);
                        out.tri([q0, q2, q3]);
                    } else {
                        out.tri([q0, q1, q3]);
                        out.tri([q1, q2, q3]);
                    }
                }
                Some(s) => {
                    // A fan around the first splitting vertex keeps every side.
                    for k in 1..len - 1 {
                        out.tri([poly[s], poly[(s + k) % len], poly[(s + k + 1) % len]]);
                    }
                }
            }
        }
    }
}

/// The vertex that splits the side between quad corners `pair` (positions in [`QUAD`]`[axis]`,
/// with sign configurations `configs`) of the quad around `axis`'s upper corner line of `c`,
/// where that side would otherwise be shared by four triangles: the face between the two
/// cells is ambiguous (two surface segments) and both segments join the same component on
/// both sides. `None` where the side is an ordinary edge.
fn side_vertex(
    c: &Cell<'_>,
    axis: usize,
    pair: [usize; 2],
    configs: [u8; 2],
    out: &mut impl Emit,
) -> Option<u32> {
    let (x, y) = (QUAD[axis][pair[0]], QUAD[axis][pair[1]]);
    let normal = (0..3).find(|&a| x[a] != y[a]).expect("neighbouring cells");
    let level = x[normal].max(y[normal]);
    // The face's in-plane axes u < w and its lower node (offsets from c).
    let (u, w) = {
        let (p, q) = ((normal + 1) % 3, (normal + 2) % 3);
        (p.min(q), p.max(q))
    };
    let mut base = [0usize; 3];
    base[normal] = level;
    base[u] = x[u].min(y[u]);
    base[w] = x[w].min(y[w]);
    let node = |du: usize, dw: usize| {
        let mut o = base;
        o[u] += du;
        o[w] += dw;
        o
    };
    let inside = |du: usize, dw: usize| c.node(node(du, dw)) < 0.0;
    let (s00, s10, s01, s11) = (inside(0, 0), inside(1, 0), inside(0, 1), inside(1, 1));
    if !(s00 == s11 && s10 == s01 && s00 != s10) {
        return None;
    }
    // The two inside corners of the face, and for each an edge of its segment (the one
    // along u from the corner).
    let corners: [(usize, usize); 2] = if s00 {
        [(0, 0), (1, 1)]
    } else {
        [(1, 0), (0, 1)]
    };
    let edge_along_u = |(_, dw): (usize, usize)| node(0, dw);
    let table = components();
    let comp = |cell: [usize; 3], config: u8, start: [usize; 3]| {
        let e = cell_edge(u, [0, 1, 2].map(|a| start[a] - cell[a]));
        table.of_edge[config as usize][e]
    };
    let (e0, e1) = (edge_along_u(corners[0]), edge_along_u(corners[1]));
    let same_x = comp(x, configs[0], e0) == comp(x, configs[0], e1);
    let same_y = comp(y, configs[1], e0) == comp(y, configs[1], e1);
    if !(same_x && same_y) {
        return None;
    }
    // The segment of this quad's edge: the line along `axis` through the face; its inside
    // end is the segment's corner.
    let line = line_node(axis);
    let mut ends = [line, line];
    ends[1][axis] += 1;
    let corner = ends
        .iter()
        .find(|o| c.node(**o) < 0.0)
        .map(|o| (o[u] - base[u], o[w] - base[w]))
        .expect("a crossed edge has an inside end");
    let id = corner.0;
    let kind = MAX_COMPONENTS + 2 * normal + id;
    Some(out.vertex(kind, base, || {
        // The midpoint of the segment's two crossings, on the face.
        let (cu, cw) = corner;
        let crossing = |along: usize, fixed: [usize; 3]| {
            let mut far = fixed;
            far[along] += 1;
            let t = super::dense::param(c.node(fixed), c.node(far));
            let mut p = Vec3::from(fixed.map(|x| x as f32));
            p[along] += t;
            p
        };
        let pu = crossing(u, node(0, cw));
        let pw = crossing(w, node(cu, 0));
        (0.0, (pu + pw) * 0.5)
    }))
}

impl Dual {
    /// The vertex of component `comp` of the cell at offset `at` from `c` (corner values
    /// `v`, the components of its edges `of_edge`), relative to that cell's lower node.
    fn place(
        &self,
        c: &Cell<'_>,
        at: [usize; 3],
        v: &[f32; 8],
        of_edge: &[u8; 12],
        comp: u8,
        s: &Crossings,
    ) -> Vec3 {
        let vd = v.map(|x| x as f64);
        let mut points = [DVec3::ZERO; 12];
        let mut ts = [0.0f64; 12];
        let mut edges = [0usize; 12];
        // Normals worked out for the brick, where it did.
        let mut known: [Option<Option<DVec3>>; 12] = [None; 12];
        let mut n = 0;
        for e in 0..12 {
            if of_edge[e] == comp {
                let (t, p) = if !self.sharp {
                    super::cell::crossing(&vd, e)
                } else if let Some(x) = s.get(c, at, e) {
                    known[n] = x.normal();
                    let [ia, ib] = EDGES[e];
                    let (pa, pb) = (
                        Vec3::from(CORNERS[ia].map(|x| x as f32)),
                        Vec3::from(CORNERS[ib].map(|x| x as f32)),
                    );
                    (x.t, pa + (pb - pa) * x.t)
                } else {
                    refined_crossing(c, at, &vd, e)
                };
                points[n] = p.as_dvec3();
                ts[n] = t as f64;
                edges[n] = e;
                n += 1;
            }
        }
        let mass = points[..n].iter().sum::<DVec3>() / n as f64;
        if !self.sharp {
            return mass.as_vec3();
        }
        // The quadratic error sum (n . (x - p))^2 over the crossings' planes, about the
        // mass point: A x = b with A = sum n n^T, b = sum n (n . (p - mass)).
        let mut m = DMat3::ZERO;
        let mut rhs = DVec3::ZERO;
        for k in 0..n {
            let g = match known[k] {
                Some(g) => g,
                None => self.normal(c, at, edges[k], ts[k], points[k]),
            };
            let Some(g) = g else { continue };
            m += DMat3::from_cols(g * g.x, g * g.y, g * g.z);
            rhs += g * g.dot(points[k] - mass);
        }
        // A slight pull towards the mass point (a thousandth of a plane's weight), so that two
        // components whose planes meet at one point still get two vertices.
        let pull = 1e-3 * n as f64;
        let d = solve_truncated(m + DMat3::from_diagonal(DVec3::splat(pull)), rhs);
        // Kept in its cell: where the planes meet outside it, as far towards there from the
        // mass point (which is inside) as the cell allows; then the cell is shrunk by a
        // margin about its centre, a one-to-one map, so that no two cells' vertices meet.
        let mut s = 1.0f64;
        for a in 0..3 {
            if mass[a] + d[a] > 1.0 {
                s = s.min((1.0 - mass[a]) / d[a]);
            } else if mass[a] + d[a] < 0.0 {
                s = s.min(-mass[a] / d[a]);
            }
        }
        // (Stopping a hundredth short of the cell's side where the step is cut keeps two
        // components whose steps end at one point of the side apart.)
        let s = if s < 1.0 { 0.99 * s.max(0.0) } else { 1.0 };
        let x = (mass + d * s).clamp(DVec3::ZERO, DVec3::ONE);
        let margin = super::cell::TIE_OFFSET as f64;
        (DVec3::splat(margin) + x * (1.0 - 2.0 * margin)).as_vec3()
    }

    /// The unit normal, in cell units, at the crossing `p` (relative to the cell at offset
    /// `at` from `c`) on cell edge `e` at parameter `t`.
    fn normal(&self, c: &Cell<'_>, at: [usize; 3], e: usize, t: f64, p: DVec3) -> Option<DVec3> {
        let grid = c.grid;
        let node = [0, 1, 2].map(|a| (c.at[a] + at[a]) as f64);
        let world = grid.origin.as_dvec3() + (DVec3::from(node) + p) * grid.spacing.as_dvec3();
        let g = match c.src.gradient(world.as_vec3()) {
            // d f / d(cell units) = d f / d(world) * spacing.
            Some(g) => g.as_dvec3() * grid.spacing.as_dvec3(),
            None => {
                // Central differences of the grid at the edge's ends, interpolated.
                let cd = |o: [u32; 3]| {
                    let q = [0, 1, 2].map(|a| (c.at[a] + at[a]) as i64 + o[a] as i64);
                    let mut d = DVec3::ZERO;
                    for a in 0..3 {
                        let (mut up, mut down) = (q, q);
                        up[a] += 1;
                        down[a] -= 1;
                        d[a] = (c.src.node(up[0], up[1], up[2]) as f64
                            - c.src.node(down[0], down[1], down[2]) as f64)
                            * 0.5;
                    }
                    d
                };
                let [a, b] = EDGES[e];
                cd(CORNERS[a]) * (1.0 - t) + cd(CORNERS[b]) * t
            }
        };
        let len = g.length();
        (len.is_finite() && len > 0.0).then(|| g / len)
    }
}

/// The most steps of the root finder on an edge.
const REFINE_STEPS: usize = 12;

/// A crossed grid edge of one brick, refined on the field, with the unit normal there.
#[derive(Clone, Copy, Default)]
struct Crossing {
    /// The brick that set it ([`Crossings::stamp`]).
    stamp: u32,
    /// The parameter along the edge from its lower node.
    t: f32,
    /// The unit normal in cell units (NaN where the gradient is zero or not finite).
    normal: [f64; 3],
    /// Whether the source gave a gradient (else the cell takes the grid's differences).
    has_normal: bool,
}

impl Crossing {
    /// `None` where the source gave no gradient; `Some(None)` where it is zero.
    fn normal(&self) -> Option<Option<DVec3>> {
        let g = DVec3::from(self.normal);
        self.has_normal.then_some(g.is_finite().then_some(g))
    }
}

/// An edge's root finder (the Illinois variant of regula falsi) in flight.
#[derive(Clone, Copy)]
struct Search {
    slot: usize,
    /// The edge's lower node, in world units, and its axis.
    node: DVec3,
    axis: usize,
    lo: f64,
    hi: f64,
    flo: f64,
    fhi: f64,
    side: i8,
    best: f64,
    fbest: f64,
    /// The linear estimate, kept where the field gives a value that is not finite.
    linear: f32,
    done: bool,
}

/// Dual contouring's crossings of the brick being meshed: every crossed grid edge between
/// its filled nodes, refined on the field and with the gradient there, both in bulk
/// ([`crate::sample::BrickSource::values_gradients`] over the brick's box, so a metaball
/// group gathers its elements once a round), instead of once per cell around the edge.
#[derive(Default)]
pub(crate) struct Crossings {
    stamp: u32,
    origin: [usize; 3],
    n: usize,
    /// Per filled node and axis.
    slots: Vec<Crossing>,
    searches: Vec<Search>,
    points: Vec<Vec3>,
    values: Vec<f32>,
    gradients: Vec<Vec3>,
}

impl Crossings {
    /// The crossing of edge `e` of the cell at offset `at` from `c`, where the brick set it.
    fn get(&self, c: &Cell<'_>, at: [usize; 3], e: usize) -> Option<&Crossing> {
        if self.stamp == 0 {
            return None;
        }
        let corner = CORNERS[EDGES[e][0]];
        let mut local = [0usize; 3];
        for a in 0..3 {
            let g = c.at[a] + at[a] + corner[a] as usize;
            local[a] = g.checked_sub(self.origin[a]).filter(|&l| l < self.n)?;
        }
        let n = self.n;
        let x = self
            .slots
            .get((local[0] + n * (local[1] + n * local[2])) * 3 + EDGE_AXIS[e])?;
        (x.stamp == self.stamp).then_some(x)
    }

    /// Refines every crossed edge between `b`'s nodes, where the source knows its values
    /// between the nodes (else nothing is set, and cells refine their own edges).
    fn fill(&mut self, b: &BrickNodes<'_>) {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.slots.iter_mut().for_each(|x| x.stamp = 0);
            self.stamp = 1;
        }
        let n = b.n;
        self.origin = b.origin;
        self.n = n;
        self.slots.resize(n * n * n * 3, Crossing::default());
        let grid = b.grid;
        let (origin, spacing) = (grid.origin.as_dvec3(), grid.spacing.as_dvec3());
        self.searches.clear();
        let stride = [1, n, n * n];
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let i = x + n * (y + n * z);
                    let l = [x, y, z];
                    let va = b.nodes[i];
                    for axis in 0..3 {
                        if l[axis] + 1 >= n {
                            continue;
                        }
                        let vb = b.nodes[i + stride[axis]];
                        if (va < 0.0) == (vb < 0.0) {
                            continue;
                        }
                        let g = [0, 1, 2].map(|a| (b.origin[a] + l[a]) as f64);
                        let node = origin + DVec3::from(g) * spacing;
                        let mut far = node;
                        far[axis] += spacing[axis];
                        lo = lo.min(node);
                        hi = hi.max(far);
                        self.searches.push(Search {
                            slot: i * 3 + axis,
                            node,
                            axis,
                            lo: 0.0,
                            hi: 1.0,
                            flo: va as f64,
                            fhi: vb as f64,
                            side: 0,
                            best: super::dense::param(va, vb) as f64,
                            fbest: f64::INFINITY,
                            linear: super::dense::param(va, vb),
                            done: false,
                        });
                    }
                }
            }
        }
        if self.searches.is_empty() {
            return;
        }
        let region = Aabb::new(lo.as_vec3(), hi.as_vec3());
        let at = |s: &Search, t: f64| {
            let mut p = s.node;
            p[s.axis] += t * spacing[s.axis];
            p.as_vec3()
        };
        for step in 0..REFINE_STEPS {
            self.points.clear();
            for s in &mut self.searches {
                if s.done {
                    continue;
                }
                let t = (s.lo * s.fhi - s.hi * s.flo) / (s.fhi - s.flo);
                if !t.is_finite() || s.hi - s.lo < 1e-7 {
                    s.done = true;
                    continue;
                }
                self.points.push(at(s, t));
            }
            if self.points.is_empty() {
                break;
            }
            self.values.resize(self.points.len(), 0.0);
            if !b.src.values_in(&region, &self.points, &mut self.values) {
                debug_assert_eq!(step, 0);
                return;
            }
            let pending = self.searches.iter_mut().filter(|s| !s.done);
            for (s, &v) in pending.zip(&self.values) {
                let t = (s.lo * s.fhi - s.hi * s.flo) / (s.fhi - s.flo);
                let ft = v as f64;
                if !ft.is_finite() {
                    (s.best, s.fbest, s.done) = (s.linear as f64, 0.0, true);
                    continue;
                }
                if ft.abs() < s.fbest {
                    (s.best, s.fbest) = (t, ft.abs());
                }
                if ft == 0.0 {
                    s.done = true;
                    continue;
                }
                if (ft < 0.0) == (s.flo < 0.0) {
                    s.lo = t;
                    s.flo = ft;
                    if s.side == -1 {
                        s.fhi *= 0.5;
                    }
                    s.side = -1;
                } else {
                    s.hi = t;
                    s.fhi = ft;
                    if s.side == 1 {
                        s.flo *= 0.5;
                    }
                    s.side = 1;
                }
            }
        }
        // The gradients at the roots, in one call.
        self.points.clear();
        let tie = super::cell::TIE_OFFSET;
        for s in &mut self.searches {
            let t = if s.fbest.is_finite() {
                (s.best as f32).clamp(tie, 1.0 - tie)
            } else {
                s.linear
            };
            s.best = t as f64;
            self.points.push(at(s, t as f64));
        }
        let m = self.points.len();
        self.values.resize(m, 0.0);
        self.gradients.resize(m, Vec3::ZERO);
        let has =
            b.src
                .values_gradients(&region, &self.points, &mut self.values, &mut self.gradients);
        for (k, s) in self.searches.iter().enumerate() {
            let normal = if has {
                // d f / d(cell units) = d f / d(world) * spacing.
                let g = self.gradients[k].as_dvec3() * spacing;
                let len = g.length();
                if len.is_finite() && len > 0.0 {
                    g / len
                } else {
                    DVec3::NAN
                }
            } else {
                DVec3::NAN
            };
            self.slots[s.slot] = Crossing {
                stamp: self.stamp,
                t: s.best as f32,
                normal: normal.to_array(),
                has_normal: has,
            };
        }
    }
}

/// The crossing on cell edge `e` of the cell at offset `at` from `c` (corner values `vd`):
/// found on the field itself where the source knows values between nodes (a few steps of
/// the Illinois variant of regula falsi, from the linear estimate), else linear. Kept as
/// far from the edge's ends as [`super::cell::crossing`] keeps it.
fn refined_crossing(c: &Cell<'_>, at: [usize; 3], vd: &[f64; 8], e: usize) -> (f32, Vec3) {
    let (t0, p0) = super::cell::crossing(vd, e);
    let [ia, ib] = EDGES[e];
    let (pa, pb) = (
        Vec3::from(CORNERS[ia].map(|x| x as f32)),
        Vec3::from(CORNERS[ib].map(|x| x as f32)),
    );
    let grid = c.grid;
    let node = DVec3::from([0, 1, 2].map(|a| (c.at[a] + at[a]) as f64));
    let world = |t: f64| {
        let p = pa.as_dvec3() + (pb - pa).as_dvec3() * t;
        (grid.origin.as_dvec3() + (node + p) * grid.spacing.as_dvec3()).as_vec3()
    };
    let Some(_) = c.src.value(world(t0 as f64)) else {
        return (t0, p0);
    };
    let f = |t: f64| c.src.value(world(t)).map_or(f64::NAN, |v| v as f64);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let (mut flo, mut fhi) = (vd[ia], vd[ib]);
    let mut side = 0i8;
    // The estimate whose value is nearest zero so far.
    let (mut best, mut fbest) = (t0 as f64, f64::INFINITY);
    for _ in 0..12 {
        let t = (lo * fhi - hi * flo) / (fhi - flo);
        if !t.is_finite() || hi - lo < 1e-7 {
            break;
        }
        let ft = f(t);
        if !ft.is_finite() {
            return (t0, p0);
        }
        if ft.abs() < fbest {
            (best, fbest) = (t, ft.abs());
        }
        if ft == 0.0 {
            break;
        }
        // The inside (negative) end stays the inside end.
        if (ft < 0.0) == (flo < 0.0) {
            lo = t;
            flo = ft;
            if side == -1 {
                fhi *= 0.5;
            }
            side = -1;
        } else {
            hi = t;
            fhi = ft;
            if side == 1 {
                flo *= 0.5;
            }
            side = 1;
        }
    }
    let t = best as f32;
    let t = t.clamp(super::cell::TIE_OFFSET, 1.0 - super::cell::TIE_OFFSET);
    (t, pa + (pb - pa) * t)
}

/// Counts the crossed edges of `c` that lie on the grid's outer faces, each once: by the
/// lowest of the cells (in the grid) around it.
fn count_boundary_crossings(c: &Cell<'_>, out: &mut impl Emit) {
    let dims = c.grid.dims.map(|d| d as usize);
    for e in 0..12 {
        let [p, q] = EDGES[e];
        if ((c.config >> p) & 1) == ((c.config >> q) & 1) {
            continue;
        }
        let axis = EDGE_AXIS[e];
        let g = [0, 1, 2].map(|a| c.at[a] + CORNERS[p][a] as usize);
        let on_face = (0..3).any(|a| a != axis && (g[a] == 0 || g[a] + 1 == dims[a]));
        if !on_face {
            continue;
        }
        let lowest = [0, 1, 2].map(|a| if a == axis { g[a] } else { g[a].max(1) - 1 });
        if lowest == c.at {
            out.boundary_crossing();
        }
    }
}

/// The least-squares solution of `m x = rhs` (`m` symmetric, positive semi-definite) in the
/// directions where `m`'s eigenvalues are at least a hundredth of its largest (singular values
/// of the planes' normals a tenth of the largest): zero along the others (those the planes
/// leave free).
fn solve_truncated(m: DMat3, rhs: DVec3) -> DVec3 {
    let (values, vectors) = eigen_symmetric(m);
    let largest = values.max_element();
    if largest.is_nan() || largest <= 0.0 {
        return DVec3::ZERO;
    }
    let mut x = DVec3::ZERO;
    for k in 0..3 {
        if values[k] >= 0.01 * largest {
            let u = vectors.col(k);
            x += u * (u.dot(rhs) / values[k]);
        }
    }
    x
}

/// Eigenvalues and eigenvectors (columns) of a symmetric 3x3 matrix, by Jacobi rotations.
fn eigen_symmetric(m: DMat3) -> (DVec3, DMat3) {
    let at = |a: &DMat3, i: usize, j: usize| a.col(j)[i];
    let mut a = m;
    let mut v = DMat3::IDENTITY;
    for _ in 0..50 {
        let off = at(&a, 0, 1).abs() + at(&a, 0, 2).abs() + at(&a, 1, 2).abs();
        let diag = at(&a, 0, 0).abs() + at(&a, 1, 1).abs() + at(&a, 2, 2).abs();
        if off <= 1e-15 * diag {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let apq = at(&a, p, q);
            if apq == 0.0 {
                continue;
            }
            // The rotation in the (p, q) plane that zeroes a[p][q]: theta = cot 2 phi.
            let theta = (at(&a, q, q) - at(&a, p, p)) / (2.0 * apq);
            let t = if theta == 0.0 {
                1.0
            } else {
                theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
            };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            let mut cols = DMat3::IDENTITY.to_cols_array_2d();
            cols[p][p] = c;
            cols[p][q] = -s;
            cols[q][p] = s;
            cols[q][q] = c;
            let j = DMat3::from_cols_array_2d(&cols);
            a = j.transpose() * a * j;
            v *= j;
        }
    }
    (DVec3::new(at(&a, 0, 0), at(&a, 1, 1), at(&a, 2, 2)), v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_decomposition_rebuilds_the_matrix() {
        let mut seed = 7u64;
        let mut r = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..200 {
            let b = DMat3::from_cols_array(&std::array::from_fn(|_| r()));
            let m = b * b.transpose();
            let (values, vectors) = eigen_symmetric(m);
            let rebuilt = vectors * DMat3::from_diagonal(values) * vectors.transpose();
            for (x, y) in rebuilt.to_cols_array().iter().zip(m.to_cols_array()) {
                assert!((x - y).abs() < 1e-9, "{rebuilt:?} vs {m:?}");
            }
            let orth = vectors.transpose() * vectors;
            assert!(
                (orth - DMat3::IDENTITY)
                    .to_cols_array()
                    .iter()
                    .all(|x| x.abs() < 1e-9)
            );
        }
    }

    #[test]
    fn three_planes_meet_at_their_corner_and_two_along_their_edge() {
        // Planes x = 0.3, y = 0.6, z = 0.2 through points about the mass point (0.5)^3.
        let mass = DVec3::splat(0.5);
        let planes = [
            (DVec3::X, DVec3::new(0.3, 0.5, 0.5)),
            (DVec3::Y, DVec3::new(0.5, 0.6, 0.5)),
            (DVec3::Z, DVec3::new(0.5, 0.5, 0.2)),
        ];
        let solve = |k: usize| {
            let mut m = DMat3::ZERO;
            let mut rhs = DVec3::ZERO;
            for &(n, p) in &planes[..k] {
                m += DMat3::from_cols(n * n.x, n * n.y, n * n.z);
                rhs += n * n.dot(p - mass);
            }
            mass + solve_truncated(m, rhs)
        };
        assert!(solve(3).distance(DVec3::new(0.3, 0.6, 0.2)) < 1e-12);
        // Two planes fix x and y; z stays at the mass point.
        assert!(solve(2).distance(DVec3::new(0.3, 0.6, 0.5)) < 1e-12);
    }

    #[test]
    fn every_crossed_edge_has_one_component_and_there_are_at_most_four() {
        let t = components();
        for config in 1..255usize {
            for e in 0..12 {
                let [a, b] = EDGES[e];
                let crossed = ((config >> a) & 1) != ((config >> b) & 1);
                assert_eq!(crossed, t.of_edge[config][e] != NONE, "{config} {e}");
            }
            let most = t.of_edge[config].iter().filter(|&&c| c != NONE).max();
            assert!(most.is_some_and(|&m| (m as usize) < MAX_COMPONENTS));
        }
        // Two opposite corners inside: two components.
        let config = 1 | (1 << 6);
        let comps: std::collections::BTreeSet<u8> = t.of_edge[config]
            .iter()
            .copied()
            .filter(|&c| c != NONE)
            .collect();
        assert_eq!(comps.len(), 2);
    }
}
