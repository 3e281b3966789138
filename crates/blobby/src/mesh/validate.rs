//! Mesh validation: edge and vertex topology, connected components, genus, area, volume.
//!
//! The edge analysis does not build a global edge table: the triangles are bucketed per
//! vertex (a counting sort, compressed-row layout) and every undirected edge `{v, w}` is
//! examined once, from its smaller endpoint `v`, by sorting the handful of neighbours of
//! `v`. That is linear in the mesh size apart from those tiny sorts, parallel over vertices,
//! and needs about 4 bytes per triangle corner plus ~40 bytes per vertex of scratch memory.

use std::fmt;

use rayon::prelude::*;
use serde::Serialize;

use super::Mesh;

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BoundingBox {
    /// Smallest coordinates.
    pub min: [f32; 3],
    /// Largest coordinates.
    pub max: [f32; 3],
}

impl BoundingBox {
    fn point(p: [f32; 3]) -> Self {
        Self { min: p, max: p }
    }

    fn add(&mut self, p: [f32; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }

    fn merge(a: Option<Self>, p: [f32; 3]) -> Option<Self> {
        match a {
            None => Some(Self::point(p)),
            Some(mut b) => {
                b.add(p);
                Some(b)
            }
        }
    }

    /// Edge lengths `max - min`.
    pub fn size(&self) -> [f32; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
}

/// Topology and geometry of one connected component (triangles connected through shared
/// vertices).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ComponentReport {
    /// Vertices referenced by the component's triangles.
    pub vertices: usize,
    /// Distinct undirected edges.
    pub edges: usize,
    /// Triangles (with three distinct, in-range indices).
    pub faces: usize,
    /// `vertices - edges + faces`.
    pub euler_characteristic: i64,
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges shared by two triangles that traverse them in the same direction.
    pub orientation_errors: usize,
    /// Vertices whose triangles do not form a single fan (disk or half-disk).
    pub non_manifold_vertices: usize,
    /// No boundary edges.
    pub closed: bool,
    /// `(2 - chi) / 2` when the component is closed, manifold, consistently oriented and
    /// has an even Euler characteristic.
    pub genus: Option<i64>,
    /// Surface area.
    pub area: f64,
    /// Signed enclosed volume (positive for outward-facing triangles). Only meaningful
    /// for a closed component.
    pub volume: f64,
    /// Bounds of the component's finite vertex positions.
    pub bbox: Option<BoundingBox>,
}

/// The result of [`validate`]: counts of every kind of defect, per-component topology and
/// overall geometry.
///
/// Triangles with an out-of-range index are counted in [`out_of_range_indices`] and
/// otherwise ignored. Triangles with a repeated index are degenerate and take no part in
/// the edge, vertex-fan and component analysis.
///
/// [`out_of_range_indices`]: MeshReport::out_of_range_indices
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MeshReport {
    /// `positions.len()`.
    pub vertex_count: usize,
    /// `triangles.len()`.
    pub triangle_count: usize,
    /// Vertices referenced by at least one triangle with in-range indices.
    pub referenced_vertices: usize,
    /// Vertices referenced by no triangle.
    pub unreferenced_vertices: usize,
    /// Distinct undirected edges.
    pub edge_count: usize,
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges used by two triangles that traverse them in the same direction.
    pub orientation_errors: usize,
    /// Vertices whose triangles do not form a single fan: several fans meeting at the
    /// vertex (a "bow tie"), or a non-manifold edge at the vertex.
    pub non_manifold_vertices: usize,
    /// Triangles with a repeated index or zero area (computed in `f64`).
    pub degenerate_triangles: usize,
    /// Triangles with the same vertex set as an earlier triangle (either orientation).
    pub duplicate_triangles: usize,
    /// Referenced vertices whose position equals (bit for bit, `-0.0` counted as `0.0`) the
    /// position of another referenced vertex; counts every vertex beyond the first.
    pub duplicate_vertices: usize,
    /// Positions with a NaN or infinite coordinate (referenced or not).
    pub non_finite_positions: usize,
    /// Triangle indices `>= positions.len()`.
    pub out_of_range_indices: usize,
    /// Total surface area.
    pub area: f64,
    /// Total signed enclosed volume (sum over components).
    pub volume: f64,
    /// Bounds of the finite referenced positions.
    pub bbox: Option<BoundingBox>,
    /// Connected components, ordered by their smallest vertex index.
    pub components: Vec<ComponentReport>,
}

impl MeshReport {
    /// No boundary edges.
    pub fn is_watertight(&self) -> bool {
        self.boundary_edges == 0
    }

    /// Every edge has at most two triangles and every vertex a single fan.
    pub fn is_manifold(&self) -> bool {
        self.non_manifold_edges == 0 && self.non_manifold_vertices == 0
    }

    /// Every edge shared by two triangles is traversed in opposite directions.
    pub fn is_oriented(&self) -> bool {
        self.orientation_errors == 0
    }

    /// Watertight, manifold, oriented, and free of degenerate triangles, duplicate
    /// triangles, out-of-range indices and non-finite positions. An empty mesh counts as
    /// a (trivially) closed manifold.
    pub fn is_closed_manifold(&self) -> bool {
        self.is_watertight()
            && self.is_manifold()
            && self.is_oriented()
            && self.degenerate_triangles == 0
            && self.duplicate_triangles == 0
            && self.out_of_range_indices == 0
            && self.non_finite_positions == 0
    }

    /// The genus (sum over components) when the mesh is a closed manifold, else `None`.
    pub fn genus(&self) -> Option<i64> {
        if !self.is_closed_manifold() {
            return None;
        }
        self.components.iter().map(|c| c.genus).sum()
    }

    /// `V - E + F` summed over the components.
    pub fn euler_characteristic(&self) -> i64 {
        self.components.iter().map(|c| c.euler_characteristic).sum()
    }

    /// Number of connected components.
    pub fn component_count(&self) -> usize {
        self.components.len()
    }
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn fmt_bbox(b: &Option<BoundingBox>) -> String {
    match b {
        None => "none".to_string(),
        Some(b) => format!(
            "[{}, {}, {}] .. [{}, {}, {}]",
            b.min[0], b.min[1], b.min[2], b.max[0], b.max[1], b.max[2]
        ),
    }
}

/// At most this many components are listed by the `Display` implementation.
const DISPLAY_COMPONENTS: usize = 20;

impl fmt::Display for MeshReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "mesh: {} vertices ({} referenced), {} triangles, {} edges, {} component{}",
            self.vertex_count,
            self.referenced_vertices,
            self.triangle_count,
            self.edge_count,
            self.component_count(),
            if self.component_count() == 1 { "" } else { "s" }
        )?;
        if self.triangle_count == 0 {
            // Nothing to judge: an empty mesh is not reported as a closed surface.
            writeln!(f, "closed manifold: no triangles (an empty mesh)")?;
        } else {
            writeln!(
                f,
                "closed manifold: {} (watertight: {}, manifold: {}, oriented: {})",
                yes_no(self.is_closed_manifold()),
                yes_no(self.is_watertight()),
                yes_no(self.is_manifold()),
                yes_no(self.is_oriented())
            )?;
        }
        match self.genus() {
            Some(g) => writeln!(
                f,
                "genus: {g}, Euler characteristic: {}",
                self.euler_characteristic()
            )?,
            None => writeln!(
                f,
                "genus: undefined, Euler characteristic: {}",
                self.euler_characteristic()
            )?,
        }
        writeln!(f, "area: {}, volume: {}", self.area, self.volume)?;
        writeln!(f, "bounding box: {}", fmt_bbox(&self.bbox))?;
        let problems = [
            (self.boundary_edges, "boundary edges"),
            (self.non_manifold_edges, "non-manifold edges"),
            (self.orientation_errors, "inconsistently oriented edges"),
            (self.non_manifold_vertices, "non-manifold vertices"),
            (self.degenerate_triangles, "degenerate triangles"),
            (self.duplicate_triangles, "duplicate triangles"),
            (self.duplicate_vertices, "duplicate vertex positions"),
            (self.unreferenced_vertices, "unreferenced vertices"),
            (self.non_finite_positions, "non-finite positions"),
            (self.out_of_range_indices, "out-of-range indices"),
        ];
        let listed: Vec<String> = problems
            .iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, what)| format!("{n} {what}"))
            .collect();
        if listed.is_empty() {
            writeln!(f, "problems: none")?;
        } else {
            writeln!(f, "problems: {}", listed.join(", "))?;
        }
        for (i, c) in self.components.iter().take(DISPLAY_COMPONENTS).enumerate() {
            write!(
                f,
                "component {i}: V {} E {} F {} chi {}, {}",
                c.vertices,
                c.edges,
                c.faces,
                c.euler_characteristic,
                if c.closed { "closed" } else { "open" }
            )?;
            if let Some(g) = c.genus {
                write!(f, ", genus {g}")?;
            }
            writeln!(
                f,
                ", area {}, volume {}, bbox {}",
                c.area,
                c.volume,
                fmt_bbox(&c.bbox)
            )?;
        }
        if self.components.len() > DISPLAY_COMPONENTS {
            writeln!(
                f,
                "... and {} more components",
                self.components.len() - DISPLAY_COMPONENTS
            )?;
        }
        Ok(())
    }
}

/// Per-vertex results of the edge and fan analysis. Edges are attributed to their smaller
/// endpoint.
#[derive(Clone, Copy, Default)]
struct VertexInfo {
    edges: u32,
    boundary: u32,
    non_manifold: u32,
    orientation: u32,
    non_manifold_vertex: bool,
}

/// Scratch buffers reused across vertices by one worker.
#[derive(Default)]
struct Scratch {
    /// `(other endpoint, traversed from this vertex)` for edges to larger vertices.
    edges: Vec<(u32, bool)>,
    /// Distinct neighbours (link vertices), sorted.
    nodes: Vec<u32>,
    /// `(next, prev)` link edges, one per incident triangle.
    link: Vec<(u32, u32)>,
    parent: Vec<u32>,
    degree: Vec<u32>,
}

fn local_find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Edge and fan analysis of vertex `v` whose incident triangles are `incident`.
fn analyse_vertex(v: u32, incident: &[u32], tris: &[[u32; 3]], s: &mut Scratch) -> VertexInfo {
    let mut info = VertexInfo::default();
    if incident.is_empty() {
        return info;
    }
    s.edges.clear();
    s.link.clear();
    s.nodes.clear();
    for &ti in incident {
        let t = tris[ti as usize];
        let i = if t[0] == v {
            0
        } else if t[1] == v {
            1
        } else {
            2
        };
        let next = t[(i + 1) % 3];
        let prev = t[(i + 2) % 3];
        if next > v {
            s.edges.push((next, true));
        }
        if prev > v {
            s.edges.push((prev, false));
        }
        s.link.push((next, prev));
        s.nodes.push(next);
        s.nodes.push(prev);
    }

    // Edges {v, w} with w > v.
    s.edges.sort_unstable();
    let mut k = 0;
    while k < s.edges.len() {
        let w = s.edges[k].0;
        let mut count = 0u32;
        let mut forward = 0u32;
        while k < s.edges.len() && s.edges[k].0 == w {
            count += 1;
            forward += u32::from(s.edges[k].1);
            k += 1;
        }
        info.edges += 1;
        match count {
            1 => info.boundary += 1,
            2 => {
                if forward != 1 {
                    info.orientation += 1;
                }
            }
            _ => info.non_manifold += 1,
        }
    }

    // The link of v: a single path or cycle iff the triangles form one fan.
    s.nodes.sort_unstable();
    s.nodes.dedup();
    let n = s.nodes.len();
    s.parent.clear();
    s.parent.extend(0..n as u32);
    s.degree.clear();
    s.degree.resize(n, 0);
    let mut components = n;
    for &(a, b) in &s.link {
        // Both are present in `nodes` by construction.
        let ia = s.nodes.binary_search(&a).unwrap_or(0) as u32;
        let ib = s.nodes.binary_search(&b).unwrap_or(0) as u32;
        s.degree[ia as usize] += 1;
        s.degree[ib as usize] += 1;
        let ra = local_find(&mut s.parent, ia);
        let rb = local_find(&mut s.parent, ib);
        if ra != rb {
            s.parent[ra.max(rb) as usize] = ra.min(rb);
            components -= 1;
        }
    }
    info.non_manifold_vertex = components > 1 || s.degree.iter().any(|&d| d > 2);
    info
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        let gp = parent[p as usize];
        parent[x as usize] = gp;
        x = gp;
    }
    x
}

/// Bit pattern of a position with `-0.0` folded onto `0.0`.
fn position_key(p: [f32; 3]) -> [u32; 3] {
    p.map(|x| if x == 0.0 { 0 } else { x.to_bits() })
}

fn sub64(a: [f32; 3], b: [f64; 3]) -> [f64; 3] {
    [
        f64::from(a[0]) - b[0],
        f64::from(a[1]) - b[1],
        f64::from(a[2]) - b[2],
    ]
}

fn cross64(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

fn dot64(u: [f64; 3], v: [f64; 3]) -> f64 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}

/// Vertices processed per parallel task.
const CHUNK: usize = 4096;

/// Validates a mesh: counts boundary, non-manifold and inconsistently oriented edges,
/// non-manifold vertices, degenerate and duplicate triangles, duplicate, unreferenced and
/// non-finite vertices and out-of-range indices; splits the mesh into connected components
/// and computes their Euler characteristic, genus, area, signed volume and bounds.
///
/// Never panics, whatever the indices. Meshes with more than `u32::MAX` triangles are not
/// supported: triangles beyond that index are counted as out of range.
pub fn validate(mesh: &Mesh) -> MeshReport {
    let tris_all = &mesh.triangles;
    let max_tris = usize::try_from(u32::MAX).unwrap_or(usize::MAX);
    let tris = &tris_all[..tris_all.len().min(max_tris)];
    let ignored_tris = tris_all.len() - tris.len();
    // Indices are u32, so per-vertex tables never need more than 2^32 entries.
    let nv_all = mesh.positions.len();
    let n = nv_all.min(usize::try_from(u64::from(u32::MAX) + 1).unwrap_or(usize::MAX));
    let positions = &mesh.positions[..n];

    let mut report = MeshReport {
        vertex_count: nv_all,
        triangle_count: tris_all.len(),
        out_of_range_indices: ignored_tris * 3,
        non_finite_positions: mesh
            .positions
            .iter()
            .filter(|p| !p.iter().all(|x| x.is_finite()))
            .count(),
        ..MeshReport::default()
    };

    // Classify triangles; degree (for topological triangles) and referenced flags.
    let in_range = |t: &[u32; 3]| t.iter().all(|&i| (i as usize) < n);
    let distinct = |t: &[u32; 3]| t[0] != t[1] && t[1] != t[2] && t[0] != t[2];
    let mut offsets = vec![0usize; n + 1];
    let mut referenced = vec![false; n];
    for t in tris {
        if !in_range(t) {
            report.out_of_range_indices += t.iter().filter(|&&i| i as usize >= n).count();
            continue;
        }
        for &i in t {
            referenced[i as usize] = true;
        }
        if distinct(t) {
            for &i in t {
                offsets[i as usize + 1] += 1;
            }
        } else {
            report.degenerate_triangles += 1;
        }
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    let mut incident = vec![0u32; offsets[n]];
    {
        let mut cursor: Vec<usize> = offsets[..n].to_vec();
        for (ti, t) in tris.iter().enumerate() {
            if in_range(t) && distinct(t) {
                for &i in t {
                    let c = &mut cursor[i as usize];
                    incident[*c] = ti as u32;
                    *c += 1;
                }
            }
        }
    }

    // Edge and fan analysis, parallel over vertices.
    let mut info = vec![VertexInfo::default(); n];
    info.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each_init(Scratch::default, |s, (ci, chunk)| {
            for (j, slot) in chunk.iter_mut().enumerate() {
                let v = ci * CHUNK + j;
                *slot = analyse_vertex(v as u32, &incident[offsets[v]..offsets[v + 1]], tris, s);
            }
        });
    drop(incident);

    // Connected components through shared vertices.
    let mut parent: Vec<u32> = (0..n).map(|i| i as u32).collect();
    for t in tris {
        if in_range(t) && distinct(t) {
            for k in 1..3 {
                let ra = find(&mut parent, t[0]);
                let rb = find(&mut parent, t[k]);
                if ra != rb {
                    parent[ra.max(rb) as usize] = ra.min(rb);
                }
            }
        }
    }
    // Roots are the smallest vertex of their set, so components come out ordered by it.
    let mut comp = vec![u32::MAX; n];
    let mut comps: Vec<ComponentReport> = Vec::new();
    let mut reference: Vec<[f64; 3]> = Vec::new();
    for v in 0..n {
        if offsets[v + 1] == offsets[v] {
            continue;
        }
        let r = find(&mut parent, v as u32) as usize;
        let c = if comp[r] == u32::MAX {
            comp[r] = comps.len() as u32;
            comps.push(ComponentReport::default());
            let p = positions[v];
            reference.push(if p.iter().all(|x| x.is_finite()) {
                p.map(f64::from)
            } else {
                [0.0; 3]
            });
            comp[r]
        } else {
            comp[r]
        };
        comp[v] = c;
        let cr = &mut comps[c as usize];
        let vi = info[v];
        cr.vertices += 1;
        cr.edges += vi.edges as usize;
        cr.boundary_edges += vi.boundary as usize;
        cr.non_manifold_edges += vi.non_manifold as usize;
        cr.orientation_errors += vi.orientation as usize;
        cr.non_manifold_vertices += usize::from(vi.non_manifold_vertex);
        let p = positions[v];
        if p.iter().all(|x| x.is_finite()) {
            cr.bbox = BoundingBox::merge(cr.bbox, p);
        }
    }
    drop(parent);
    drop(info);
    drop(offsets);

    // Faces, area, volume.
    for t in tris {
        if !in_range(t) {
            continue;
        }
        let [pa, pb, pc] = t.map(|i| positions[i as usize]);
        let finite = [pa, pb, pc].iter().all(|p| p.iter().all(|x| x.is_finite()));
        let topo = distinct(t);
        if !finite {
            if topo {
                comps[comp[t[0] as usize] as usize].faces += 1;
            }
            continue;
        }
        let origin = if topo {
            reference[comp[t[0] as usize] as usize]
        } else {
            [0.0; 3]
        };
        let a = sub64(pa, origin);
        let b = sub64(pb, origin);
        let c = sub64(pc, origin);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nrm = cross64(e1, e2);
        let area = 0.5 * dot64(nrm, nrm).sqrt();
        if topo {
            let volume = dot64(a, cross64(b, c)) / 6.0;
            let cr = &mut comps[comp[t[0] as usize] as usize];
            cr.faces += 1;
            cr.area += area;
            cr.volume += volume;
            if area == 0.0 {
                report.degenerate_triangles += 1;
            }
        }
    }

    // Duplicate triangles (same vertex set).
    let mut keys: Vec<[u32; 3]> = tris
        .iter()
        .filter(|t| in_range(t))
        .map(|t| {
            let mut k = *t;
            k.sort_unstable();
            k
        })
        .collect();
    keys.par_sort_unstable();
    report.duplicate_triangles = keys.windows(2).filter(|w| w[0] == w[1]).count();
    drop(keys);

    // Referenced vertices: counts, duplicate positions, bounds.
    let mut pkeys: Vec<[u32; 3]> = Vec::new();
    for (v, &r) in referenced.iter().enumerate() {
        if r {
            let p = positions[v];
            pkeys.push(position_key(p));
            if p.iter().all(|x| x.is_finite()) {
                report.bbox = BoundingBox::merge(report.bbox, p);
            }
        }
    }
    report.referenced_vertices = pkeys.len();
    report.unreferenced_vertices = nv_all - pkeys.len();
    pkeys.par_sort_unstable();
    report.duplicate_vertices = pkeys.windows(2).filter(|w| w[0] == w[1]).count();
    drop(pkeys);

    for c in &mut comps {
        c.euler_characteristic = c.vertices as i64 - c.edges as i64 + c.faces as i64;
        c.closed = c.boundary_edges == 0;
        let ok = c.closed
            && c.non_manifold_edges == 0
            && c.non_manifold_vertices == 0
            && c.orientation_errors == 0
            && c.euler_characteristic % 2 == 0;
        c.genus = ok.then(|| (2 - c.euler_characteristic) / 2);
        report.edge_count += c.edges;
        report.boundary_edges += c.boundary_edges;
        report.non_manifold_edges += c.non_manifold_edges;
        report.orientation_errors += c.orientation_errors;
        report.non_manifold_vertices += c.non_manifold_vertices;
        report.area += c.area;
        report.volume += c.volume;
    }
    report.components = comps;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::*;

    fn assert_close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} != {b} (tol {tol})");
    }

    #[test]
    fn cube_is_genus_zero() {
        let r = validate(&cube());
        assert!(r.is_closed_manifold(), "{r}");
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.euler_characteristic(), 2);
        assert_eq!(r.component_count(), 1);
        assert_eq!(r.edge_count, 18);
        assert_eq!(r.referenced_vertices, 8);
        assert_close(r.area, 6.0, 1e-12);
        assert_close(r.volume, 1.0, 1e-12);
        let bb = r.bbox.unwrap();
        assert_eq!(bb.min, [0.0; 3]);
        assert_eq!(bb.max, [1.0; 3]);
        let c = &r.components[0];
        assert_eq!((c.vertices, c.edges, c.faces), (8, 18, 12));
        assert!(c.closed);
        assert_eq!(c.genus, Some(0));
        // The display mentions the essentials.
        let text = r.to_string();
        assert!(text.contains("closed manifold: yes"), "{text}");
        assert!(text.contains("genus: 0"), "{text}");
        let empty = validate(&Mesh::new()).to_string();
        assert!(!empty.contains("closed manifold: yes"), "{empty}");
        assert!(empty.contains("no triangles"), "{empty}");
        assert!(text.contains("problems: none"), "{text}");
    }

    #[test]
    fn flipped_cube_has_negative_volume() {
        let mut m = cube();
        m.flip_orientation();
        let r = validate(&m);
        assert!(r.is_closed_manifold());
        assert_close(r.volume, -1.0, 1e-12);
        assert_close(r.area, 6.0, 1e-12);
    }

    #[test]
    fn cube_far_from_origin_keeps_volume_precision() {
        let r = validate(&cube_at([1.0e6, -2.0e6, 3.0e6]));
        assert_close(r.volume, 1.0, 1e-9);
    }

    #[test]
    fn tetrahedron() {
        let r = validate(&super::super::test_shapes::tetrahedron());
        assert!(r.is_closed_manifold());
        assert_eq!(r.genus(), Some(0));
        assert_close(r.volume, 1.0 / 6.0, 1e-12);
        assert_close(r.area, 1.5 + 3f64.sqrt() / 2.0, 1e-6);
    }

    #[test]
    fn torus_is_genus_one() {
        let r = validate(&torus(2.0, 0.5, 32, 16));
        assert!(r.is_closed_manifold(), "{r}");
        assert_eq!(r.genus(), Some(1));
        assert_eq!(r.euler_characteristic(), 0);
        assert!(r.volume > 0.0);
        // 2 pi^2 R r^2, approximated by the polygon.
        let exact = 2.0 * std::f64::consts::PI.powi(2) * 2.0 * 0.25;
        assert!((r.volume - exact).abs() < 0.05 * exact, "{}", r.volume);
    }

    #[test]
    fn sphere_volume_converges() {
        let r = validate(&sphere(6, 1.5));
        assert!(r.is_closed_manifold());
        assert_eq!(r.genus(), Some(0));
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 1.5f64.powi(3);
        assert!(
            (r.volume - exact).abs() < 2e-3 * exact,
            "{} vs {exact}",
            r.volume
        );
        let exact_area = 4.0 * std::f64::consts::PI * 1.5f64.powi(2);
        assert!((r.area - exact_area).abs() < 2e-3 * exact_area);
    }

    #[test]
    fn two_cubes_two_components() {
        let mut m = cube();
        m.append(&cube_at([2.0, 0.0, 0.0]));
        let r = validate(&m);
        assert_eq!(r.component_count(), 2);
        assert!(r.is_closed_manifold());
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.euler_characteristic(), 4);
        assert_close(r.volume, 2.0, 1e-12);
        assert_eq!(r.components[1].bbox.unwrap().min, [2.0, 0.0, 0.0]);
        assert_eq!(r.bbox.unwrap().max, [3.0, 1.0, 1.0]);
    }

    #[test]
    fn open_cube_has_boundary() {
        let mut m = cube();
        m.triangles.truncate(10); // drop the x = 1 face
        let r = validate(&m);
        assert!(!r.is_watertight());
        assert!(r.is_manifold());
        assert!(r.is_oriented());
        assert_eq!(r.boundary_edges, 4);
        assert_eq!(r.genus(), None);
        assert!(!r.components[0].closed);
        assert_eq!(r.components[0].genus, None);
        assert_eq!(r.euler_characteristic(), 1);
        assert!(r.to_string().contains("4 boundary edges"));
    }

    #[test]
    fn flipped_triangle_is_an_orientation_error() {
        let mut m = cube();
        m.triangles[3].swap(0, 1);
        let r = validate(&m);
        assert!(r.is_watertight());
        assert!(r.is_manifold());
        assert!(!r.is_oriented());
        assert_eq!(r.orientation_errors, 3);
        assert!(!r.is_closed_manifold());
        assert_eq!(r.genus(), None);
    }

    #[test]
    fn bow_tie_vertex() {
        let mut m = super::super::test_shapes::tetrahedron();
        let mut b = super::super::test_shapes::tetrahedron();
        // Mirror through the origin, keeping orientation: the two share vertex 0.
        b.transform_positions(|p| [-p[0], -p[1], -p[2]]);
        b.flip_orientation(); // point reflection inverts orientation; undo it
        let shifted: Vec<[u32; 3]> = b
            .triangles
            .iter()
            .map(|t| t.map(|i| if i == 0 { 0 } else { i + 3 }))
            .collect();
        m.positions.extend_from_slice(&b.positions[1..]);
        m.triangles.extend(shifted);
        let r = validate(&m);
        assert_eq!(r.non_manifold_vertices, 1, "{r}");
        assert_eq!(r.non_manifold_edges, 0);
        assert!(r.is_watertight());
        assert!(r.is_oriented());
        assert!(!r.is_manifold());
        assert_eq!(r.component_count(), 1);
        assert_eq!(r.genus(), None);
        assert_close(r.volume, 2.0 / 6.0, 1e-12);
    }

    #[test]
    fn three_triangles_on_an_edge() {
        let m = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            normals: vec![],
            triangles: vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        };
        let r = validate(&m);
        assert_eq!(r.non_manifold_edges, 1);
        assert_eq!(r.non_manifold_vertices, 2);
        assert_eq!(r.boundary_edges, 6);
        assert!(!r.is_manifold());
    }

    #[test]
    fn defects_are_counted_without_panicking() {
        let mut m = cube();
        m.positions.push([9.0, 9.0, 9.0]); // unreferenced
        m.positions.push([f32::NAN, 0.0, 0.0]); // non-finite, unreferenced
        m.positions.push([-0.0, 0.0, 0.0]); // duplicate of vertex 0 once referenced
        m.triangles.push([0, 1, 1]); // repeated index
        m.triangles.push([0, 1, 100]); // out of range
        m.triangles.push([0, 3, 2]); // duplicate of [0, 2, 3]
        m.triangles.push([0, 1, 10]); // references vertex 10; colinear: zero area
        let r = validate(&m);
        assert_eq!(r.out_of_range_indices, 1);
        assert_eq!(r.unreferenced_vertices, 2);
        assert_eq!(r.non_finite_positions, 1);
        assert_eq!(r.duplicate_vertices, 1);
        assert_eq!(r.duplicate_triangles, 1);
        assert_eq!(r.degenerate_triangles, 2);
        assert!(!r.is_closed_manifold());
        assert_eq!(r.genus(), None);
        let text = r.to_string();
        assert!(text.contains("1 out-of-range indices"), "{text}");
    }

    #[test]
    fn empty_mesh() {
        let r = validate(&Mesh::new());
        assert!(r.is_closed_manifold());
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.component_count(), 0);
        assert_eq!(r.bbox, None);
        let _ = r.to_string();
    }

    #[test]
    fn report_serialises() {
        let r = validate(&cube());
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("\"boundary_edges\":0"), "{json}");
        assert!(json.contains("\"genus\":0"), "{json}");
    }
}
