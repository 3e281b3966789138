//! Mesh post-processing: connected components and Taubin / Laplacian smoothing.
//!
//! * [`components`] and [`keep_largest_component`] split a mesh into its connected
//!   components (triangles connected through shared vertices, found with a union-find over
//!   the vertices) and keep the largest one; [`keep_largest_body`] keeps the largest closed
//!   body together with the cavities inside it (a skull with its inner wall), and
//!   [`drop_small_components`] removes pieces smaller than a size by triangles, area or volume.
//! * [`taubin_smooth`] is Taubin's λ|μ low-pass filter (G. Taubin, "A signal processing
//!   approach to fair surface design", SIGGRAPH 1995), which smooths without the shrinkage
//!   of plain Laplacian smoothing ([`laplacian_smooth`]).
//!
//! Everything here is deterministic: the parallel parts compute every output value from the
//! previous iterate only, so the result does not depend on the number of threads.

use rayon::prelude::*;

use super::{Mesh, face_normals_into};

/// Taubin's default shrinking factor `λ` (positive).
pub const TAUBIN_LAMBDA: f32 = 0.5;

/// Taubin's default inflating factor `μ` (negative, `|μ| > λ`). With `λ = 0.5` the pass-band
/// frequency is `k_pb = 1/λ + 1/μ ≈ 0.113`.
pub const TAUBIN_MU: f32 = -0.53;

/// Union-find root with path halving.
fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = parent[x as usize];
    }
    x
}

/// Whether all three indices of `t` are below `n`.
fn in_range(t: &[u32; 3], n: usize) -> bool {
    t.iter().all(|&i| (i as usize) < n)
}

/// The connected components of a mesh: for each component, the indices of its triangles in
/// increasing order.
///
/// Two triangles are connected when they share a vertex (index), directly or through a
/// chain of triangles; the components are found with a union-find over the vertices, in
/// `O(T α(V))`. Components are ordered by their first (lowest) triangle index. Triangles
/// with an out-of-range index belong to no component; triangles with a repeated index
/// (degenerate) still connect their vertices.
pub fn components(mesh: &Mesh) -> Vec<Vec<u32>> {
    // Indices are u32, so at most 2^32 - 1 vertices can be addressed.
    let n = mesh.positions.len().min(u32::MAX as usize);
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for t in &mesh.triangles {
        if !in_range(t, n) {
            continue;
        }
        let mut r0 = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let r = find(&mut parent, v);
            if r != r0 {
                // Both are roots: attach the larger below the smaller (deterministic).
                let (lo, hi) = if r < r0 { (r, r0) } else { (r0, r) };
                parent[hi as usize] = lo;
                r0 = lo;
            }
        }
    }
    // Component id by order of first appearance among the triangles.
    let mut comp_of_root = vec![u32::MAX; n];
    let mut out: Vec<Vec<u32>> = Vec::new();
    for (ti, t) in mesh.triangles.iter().enumerate() {
        if !in_range(t, n) {
            continue;
        }
        let root = find(&mut parent, t[0]) as usize;
        let id = if comp_of_root[root] == u32::MAX {
            comp_of_root[root] = out.len() as u32;
            out.push(Vec::new());
            out.len() - 1
        } else {
            comp_of_root[root] as usize
        };
        out[id].push(ti as u32);
    }
    out
}

/// Builds a mesh from the triangles `tris` (indices into `mesh.triangles`, in the order
/// given), keeping only the vertices they use, in their original order, with compacted
/// indices. Normals are carried over when `mesh` has one per vertex.
pub(crate) fn compact_subset(mesh: &Mesh, tris: impl Iterator<Item = [u32; 3]> + Clone) -> Mesh {
    let n = mesh.positions.len();
    let mut remap = vec![u32::MAX; n];
    for t in tris.clone() {
        for &v in &t {
            remap[v as usize] = 0;
        }
    }
    let keep_normals = !mesh.normals.is_empty() && mesh.normals.len() == n;
    let mut out = Mesh::new();
    for (v, r) in remap.iter_mut().enumerate() {
        if *r == 0 {
            *r = out.positions.len() as u32;
            out.positions.push(mesh.positions[v]);
            if keep_normals {
                out.normals.push(mesh.normals[v]);
            }
        }
    }
    out.triangles = tris.map(|t| t.map(|v| remap[v as usize])).collect();
    out
}

/// The largest connected component (see [`components`]) as a mesh of its own.
///
/// "Largest" counts triangles; a tie goes to the component with the lowest first triangle
/// index. The kept triangles and vertices stay in their original relative order; vertices
/// no kept triangle uses are dropped and the indices compacted. Normals (if the mesh has one
/// per vertex) are kept. A mesh without usable triangles gives an empty mesh.
pub fn keep_largest_component(mesh: &Mesh) -> Mesh {
    let comps = components(mesh);
    let mut best: Option<&Vec<u32>> = None;
    for c in &comps {
        // Components come ordered by first triangle, so a strict `>` keeps the earliest on
        // ties.
        if best.is_none_or(|b| c.len() > b.len()) {
            best = Some(c);
        }
    }
    match best {
        None => Mesh::new(),
        Some(c) => compact_subset(mesh, c.iter().map(|&t| mesh.triangles[t as usize])),
    }
}

/// How the size of a component is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SizeMeasure {
    /// Its number of triangles.
    Triangles,
    /// Its surface area.
    Area,
    /// The magnitude of the volume it encloses (signed volume by the divergence theorem; a
    /// cavity's inward-facing shell counts by its magnitude too).
    Volume,
}

/// Triangle count, area and signed volume of the triangles `tris` of `mesh`, in f64.
fn measure(mesh: &Mesh, tris: &[u32]) -> (f64, f64) {
    let p = |i: u32| mesh.positions[i as usize].map(f64::from);
    let (mut area, mut vol6) = (0.0, 0.0);
    for &t in tris {
        let [a, b, c] = mesh.triangles[t as usize].map(p);
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        area += 0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        vol6 += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]);
    }
    (area, vol6 / 6.0)
}

/// The components of `mesh` whose size by `by` is at least `min`, as one mesh (triangles
/// and vertices in their original order, indices compacted, normals kept).
pub fn drop_small_components(mesh: &Mesh, by: SizeMeasure, min: f64) -> Mesh {
    let mut keep = Vec::new();
    for c in components(mesh) {
        let size = match by {
            SizeMeasure::Triangles => c.len() as f64,
            SizeMeasure::Area => measure(mesh, &c).0,
            SizeMeasure::Volume => measure(mesh, &c).1.abs(),
        };
        if size >= min {
            keep.extend(c);
        }
    }
    keep.sort_unstable();
    compact_subset(mesh, keep.iter().map(|&t| mesh.triangles[t as usize]))
}

/// The largest body of a mesh of closed, outward-facing shells, with the cavities inside it.
///
/// The body's outer shell is the component enclosing the largest (positive) volume; its
/// cavities are the components facing inwards (negative volume) that lie inside that shell,
/// such as a skull's inner wall. Other pieces, including separate bodies inside a cavity, are
/// dropped. When no component encloses a positive volume (an open or inverted mesh), this is
/// [`keep_largest_component`]. Triangles and vertices keep their original order.
pub fn keep_largest_body(mesh: &Mesh) -> Mesh {
    let comps = components(mesh);
    let measured: Vec<f64> = comps.iter().map(|c| measure(mesh, c).1).collect();
    let mut outer: Option<usize> = None;
    for (i, &v) in measured.iter().enumerate() {
        if v > 0.0 && outer.is_none_or(|o| v > measured[o]) {
            outer = Some(i);
        }
    }
    let Some(outer) = outer else {
        return keep_largest_component(mesh);
    };
    let index = RayIndex::new(mesh, &comps[outer]);
    let mut keep = comps[outer].clone();
    for (i, c) in comps.iter().enumerate() {
        if measured[i] < 0.0 && index.contains_shell(mesh, c) {
            keep.extend_from_slice(c);
        }
    }
    keep.sort_unstable();
    compact_subset(mesh, keep.iter().map(|&t| mesh.triangles[t as usize]))
}

/// The triangles of a closed shell binned by their projection on the yz plane, to count the
/// crossings of rays cast along +x.
struct RayIndex {
    tris: Vec<[[f64; 3]; 3]>,
    min: [f64; 2],
    cell: [f64; 2],
    n: [usize; 2],
    /// Compressed rows: cell `k` holds `items[starts[k]..starts[k + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl RayIndex {
    fn new(mesh: &Mesh, shell: &[u32]) -> RayIndex {
        let tris: Vec<[[f64; 3]; 3]> = shell
            .iter()
            .map(|&t| mesh.triangles[t as usize].map(|v| mesh.positions[v as usize].map(f64::from)))
            .collect();
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for t in &tris {
            for p in t {
                for k in 0..2 {
                    min[k] = min[k].min(p[k + 1]);
                    max[k] = max[k].max(p[k + 1]);
                }
            }
        }
        // About one triangle a cell on average; at most 1024 cells a side.
        let side = ((tris.len() as f64).sqrt().ceil() as usize).clamp(1, 1024);
        let n = [side, side];
        let cell = [0, 1].map(|k| ((max[k] - min[k]) / side as f64).max(f64::MIN_POSITIVE));
        let range = |t: &[[f64; 3]; 3], k: usize| {
            let lo = t.iter().map(|p| p[k + 1]).fold(f64::INFINITY, f64::min);
            let hi = t.iter().map(|p| p[k + 1]).fold(f64::NEG_INFINITY, f64::max);
            let c = |x: f64| (((x - min[k]) / cell[k]) as usize).min(n[k] - 1);
            (c(lo), c(hi))
        };
        let mut counts = vec![0u32; n[0] * n[1] + 1];
        for t in &tris {
            let ((y0, y1), (z0, z1)) = (range(t, 0), range(t, 1));
            for z in z0..=z1 {
                for y in y0..=y1 {
                    counts[z * n[0] + y + 1] += 1;
                }
            }
        }
        for k in 1..counts.len() {
            counts[k] += counts[k - 1];
        }
        let starts = counts.clone();
        let mut items = vec![0u32; *counts.last().unwrap_or(&0) as usize];
        let mut fill = counts;
        for (i, t) in tris.iter().enumerate() {
            let ((y0, y1), (z0, z1)) = (range(t, 0), range(t, 1));
            for z in z0..=z1 {
                for y in y0..=y1 {
                    let k = z * n[0] + y;
                    items[fill[k] as usize] = i as u32;
                    fill[k] += 1;
                }
            }
        }
        RayIndex {
            tris,
            min,
            cell,
            n,
            starts,
            items,
        }
    }

    /// Whether `q` is inside the shell: an odd number of crossings along +x.
    fn contains(&self, q: [f64; 3]) -> bool {
        let c = |k: usize| {
            let x = (q[k + 1] - self.min[k]) / self.cell[k];
            (x >= 0.0 && x < self.n[k] as f64 + 1.0).then(|| (x as usize).min(self.n[k] - 1))
        };
        let (Some(y), Some(z)) = (c(0), c(1)) else {
            return false;
        };
        let k = z * self.n[0] + y;
        let mut crossings = 0u32;
        for &i in &self.items[self.starts[k] as usize..self.starts[k + 1] as usize] {
            let [a, b, cc] = self.tris[i as usize];
            // Barycentric coordinates of q's projection in the triangle's (y, z) projection.
            let e = |p: [f64; 3], r: [f64; 3]| {
                (p[1] - q[1]) * (r[2] - q[2]) - (p[2] - q[2]) * (r[1] - q[1])
            };
            let (w0, w1, w2) = (e(b, cc), e(cc, a), e(a, b));
            let d = w0 + w1 + w2;
            if d == 0.0 {
                continue; // seen edge-on
            }
            let inside = if d > 0.0 {
                w0 > 0.0 && w1 > 0.0 && w2 > 0.0
            } else {
                w0 < 0.0 && w1 < 0.0 && w2 < 0.0
            };
            if inside && (w0 * a[0] + w1 * b[0] + w2 * cc[0]) / d > q[0] {
                crossings += 1;
            }
        }
        crossings % 2 == 1
    }

    /// Whether the shell `tris` of `mesh` lies inside: the majority of three of its triangles'
    /// centroids (spread over the shell) are inside, which a ray grazing an edge cannot sway.
    fn contains_shell(&self, mesh: &Mesh, tris: &[u32]) -> bool {
        let picks = [0, tris.len() / 3, 2 * tris.len() / 3];
        let votes = picks
            .iter()
            .filter(|&&i| {
                let t = mesh.triangles[tris[i] as usize];
                let p = t.map(|v| mesh.positions[v as usize].map(f64::from));
                self.contains([0, 1, 2].map(|k| (p[0][k] + p[1][k] + p[2][k]) / 3.0))
            })
            .count();
        votes >= 2
    }
}

/// One-ring adjacency in compressed-row form plus the vertices to keep fixed.
struct Rings {
    offsets: Vec<usize>,
    neighbours: Vec<u32>,
    fixed: Vec<bool>,
}

/// Unique one-ring neighbours of every vertex, and the vertices on a boundary edge (used by
/// one triangle) or a non-manifold edge (used by more than two), which stay fixed.
fn rings(mesh: &Mesh) -> Rings {
    let n = mesh.positions.len();
    // Directed pairs, both directions per triangle edge: after sorting, the multiplicity of
    // (a, b) is the number of triangles using the undirected edge {a, b}.
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(mesh.triangles.len() * 6);
    for t in &mesh.triangles {
        if !in_range(t, n) || t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            pairs.push((a, b));
            pairs.push((b, a));
        }
    }
    pairs.par_sort_unstable();
    let mut offsets = vec![0usize; n + 1];
    let mut neighbours = Vec::with_capacity(pairs.len() / 2);
    let mut fixed = vec![false; n];
    let mut i = 0;
    while i < pairs.len() {
        let mut j = i + 1;
        while j < pairs.len() && pairs[j] == pairs[i] {
            j += 1;
        }
        let (a, b) = pairs[i];
        if j - i != 2 {
            fixed[a as usize] = true;
            fixed[b as usize] = true;
        }
        neighbours.push(b);
        offsets[a as usize + 1] += 1;
        i = j;
    }
    for v in 0..n {
        offsets[v + 1] += offsets[v];
    }
    Rings {
        offsets,
        neighbours,
        fixed,
    }
}

/// One umbrella step `p <- p + f (mean(neighbours) - p)` for every free vertex, from `cur`
/// into `next`.
fn umbrella_step(r: &Rings, cur: &[[f32; 3]], next: &mut [[f32; 3]], f: f32) {
    next.par_iter_mut().enumerate().for_each(|(v, q)| {
        let p = cur[v];
        let ring = &r.neighbours[r.offsets[v]..r.offsets[v + 1]];
        if r.fixed[v] || ring.is_empty() {
            *q = p;
            return;
        }
        let mut s = [0.0f64; 3];
        for &w in ring {
            let pw = cur[w as usize];
            for k in 0..3 {
                s[k] += f64::from(pw[k]);
            }
        }
        let inv = 1.0 / ring.len() as f64;
        let f = f64::from(f);
        *q = [0, 1, 2].map(|k| {
            let pk = f64::from(p[k]);
            (pk + f * (s[k] * inv - pk)) as f32
        });
    });
}

/// Runs `iterations` rounds of umbrella steps with the factors `factors` in turn.
fn smooth(mesh: &mut Mesh, iterations: u32, factors: &[f32]) {
    if iterations == 0 || mesh.positions.is_empty() {
        return;
    }
    let r = rings(mesh);
    let mut cur = std::mem::take(&mut mesh.positions);
    let mut next = cur.clone();
    for _ in 0..iterations {
        for &f in factors {
            umbrella_step(&r, &cur, &mut next, f);
            std::mem::swap(&mut cur, &mut next);
        }
    }
    mesh.positions = cur;
    if !mesh.normals.is_empty() {
        face_normals_into(mesh);
    }
}

/// Taubin's λ|μ smoothing (G. Taubin, "A signal processing approach to fair surface design",
/// SIGGRAPH 1995).
///
/// Each iteration is two umbrella steps `p <- p + f Δp`, first with `f = lambda` (> 0,
/// shrinks) and then with `f = mu` (< 0 with `|mu| > lambda`, inflates), where
/// `Δp = mean(one-ring neighbours) - p` is the uniform-weight umbrella operator over the
/// vertex's unique neighbours. The pair is a low-pass filter with transfer function
/// `(1 - λk)(1 - μk)`: frequencies below `k_pb = 1/λ + 1/μ` pass almost unchanged, so unlike
/// plain Laplacian smoothing the mesh barely shrinks. Use [`TAUBIN_LAMBDA`] and
/// [`TAUBIN_MU`] (0.5, -0.53) as defaults.
///
/// Vertices on a boundary edge (used by a single triangle) or a non-manifold edge stay
/// fixed, as do vertices no triangle uses; triangles with out-of-range or repeated indices
/// are ignored. Connectivity is unchanged. If the mesh had normals they are recomputed as
/// area-weighted face normals ([`face_normals_into`]). Each step is parallel over the
/// vertices and deterministic.
pub fn taubin_smooth(mesh: &mut Mesh, iterations: u32, lambda: f32, mu: f32) {
    smooth(mesh, iterations, &[lambda, mu]);
}

/// Plain Laplacian smoothing: `iterations` umbrella steps `p <- p + lambda Δp` (the `mu = 0`
/// variant of [`taubin_smooth`], with the same operator, fixed vertices and normal update).
///
/// This is the classic low-pass filter with transfer function `(1 - λk)^n`: it also damps
/// the lowest frequencies, so closed surfaces shrink (a sphere loses volume with every
/// iteration).
pub fn laplacian_smooth(mesh: &mut Mesh, iterations: u32, lambda: f32) {
    smooth(mesh, iterations, &[lambda]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube_at, sphere, tetrahedron};
    use crate::mesh::validate;

    /// A sphere of radius `r` at `c`, facing inwards when `inward`.
    fn ball(c: [f32; 3], r: f32, inward: bool) -> Mesh {
        let mut m = sphere(3, r);
        for p in &mut m.positions {
            *p = [p[0] + c[0], p[1] + c[1], p[2] + c[2]];
        }
        if inward {
            for t in &mut m.triangles {
                t.swap(1, 2);
            }
        }
        m
    }

    #[test]
    fn largest_body_keeps_its_cavities() {
        // A hollow shell (outer radius 2, a cavity of radius 1.5 inside), a small body inside
        // the cavity, a cavity of another body outside, and a separate small ball.
        let mut m = ball([0.0; 3], 2.0, false);
        m.append(&ball([0.0; 3], 1.5, true));
        m.append(&ball([0.1, 0.0, 0.0], 0.5, false));
        m.append(&ball([6.0, 0.0, 0.0], 0.5, true));
        m.append(&ball([9.0, 0.0, 0.0], 1.0, false));
        let t = sphere(3, 1.0).triangles.len();
        let body = keep_largest_body(&m);
        assert_eq!(body.triangles.len(), 2 * t);
        let r = validate(&body);
        assert!(r.is_closed_manifold());
        assert_eq!(r.components.len(), 2);
        let shell = 4.0 / 3.0 * std::f64::consts::PI * (8.0 - 3.375);
        assert!(
            (r.volume - shell).abs() < 0.05 * shell,
            "{} vs {shell}",
            r.volume
        );
        // The old rule keeps one component only: the shell becomes solid.
        assert_eq!(keep_largest_component(&m).triangles.len(), t);
    }

    #[test]
    fn small_components_dropped_by_each_measure() {
        let mut m = ball([0.0; 3], 1.0, false);
        let mut small = sphere(2, 0.2);
        for p in &mut small.positions {
            p[0] += 5.0;
        }
        m.append(&small);
        let t = sphere(3, 1.0).triangles.len();
        let big_area = 4.0 * std::f64::consts::PI;
        for (by, min) in [
            (SizeMeasure::Area, 0.5 * big_area),
            (SizeMeasure::Volume, 1.0),
            (SizeMeasure::Triangles, t as f64),
        ] {
            let kept = drop_small_components(&m, by, min);
            assert_eq!(kept.triangles.len(), t, "{by:?}");
            assert!(kept.positions.iter().all(|p| p[0] < 2.0), "{by:?}");
        }
        // A piece of exactly the threshold stays.
        let s = small.triangles.len();
        assert_eq!(
            drop_small_components(&m, SizeMeasure::Triangles, s as f64)
                .triangles
                .len(),
            t + s
        );
        assert_eq!(
            drop_small_components(&m, SizeMeasure::Area, 0.0)
                .triangles
                .len(),
            t + s
        );
    }

    #[test]
    fn components_of_two_cubes() {
        let mut m = cube_at([0.0; 3]);
        m.append(&cube_at([3.0, 0.0, 0.0]));
        let c = components(&m);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0], (0..12).collect::<Vec<_>>());
        assert_eq!(c[1], (12..24).collect::<Vec<_>>());
    }

    #[test]
    fn one_triangle_joins_three_components() {
        let m = Mesh {
            positions: vec![[0.0; 3]; 9],
            normals: vec![],
            triangles: vec![[0, 1, 2], [3, 4, 5], [6, 7, 8], [6, 0, 3]],
        };
        assert_eq!(components(&m), vec![vec![0, 1, 2, 3]]);
    }

    #[test]
    fn components_interleaved_and_bad_indices() {
        let mut a = tetrahedron();
        a.append(&tetrahedron());
        // Interleave: 0, 4, 1, 5, ...
        let t = a.triangles.clone();
        a.triangles = vec![t[0], t[4], t[1], t[5], t[2], t[6], t[3], t[7], [0, 1, 99]];
        let c = components(&a);
        assert_eq!(c, vec![vec![0, 2, 4, 6], vec![1, 3, 5, 7]]);
        assert!(components(&Mesh::new()).is_empty());
    }

    #[test]
    fn keep_largest_picks_bigger_and_compacts() {
        let mut m = tetrahedron();
        m.append(&sphere(2, 1.0));
        m.append(&tetrahedron());
        face_normals_into(&mut m);
        let k = keep_largest_component(&m);
        let s = sphere(2, 1.0);
        assert_eq!(k.triangle_count(), s.triangle_count());
        assert_eq!(k.positions, s.positions);
        assert_eq!(k.triangles, s.triangles);
        assert_eq!(k.normals.len(), k.positions.len());
        assert!(validate(&k).is_closed_manifold());
    }

    #[test]
    fn keep_largest_tie_keeps_first() {
        let mut m = tetrahedron();
        let mut b = tetrahedron();
        b.transform_positions(|p| [p[0] + 5.0, p[1], p[2]]);
        // Unused vertex in front of the second tetrahedron.
        m.positions.push([9.0; 3]);
        let off = m.positions.len() as u32;
        m.positions.extend_from_slice(&b.positions);
        m.triangles
            .extend(b.triangles.iter().map(|t| t.map(|i| i + off)));
        // Put a triangle of the second one first.
        m.triangles.rotate_right(1);
        let k = keep_largest_component(&m);
        assert_eq!(k.positions, b.positions);
        assert_eq!(k.triangles.len(), 4);
        assert!(keep_largest_component(&Mesh::new()).triangles.is_empty());
    }

    #[test]
    fn taubin_keeps_volume_laplacian_shrinks() {
        let base = sphere(5, 1.0);
        let v0 = validate(&base).volume;
        let mut t = base.clone();
        taubin_smooth(&mut t, 20, TAUBIN_LAMBDA, TAUBIN_MU);
        let vt = validate(&t).volume;
        let mut l = base.clone();
        laplacian_smooth(&mut l, 20, TAUBIN_LAMBDA);
        let vl = validate(&l).volume;
        assert!(((vt - v0) / v0).abs() < 0.01, "taubin {vt} vs {v0}");
        assert!((v0 - vl) / v0 > 0.02, "laplacian {vl} vs {v0}");
        assert_eq!(t.triangles, base.triangles);
        assert!(t.normals.is_empty());
    }

    #[test]
    fn boundary_stays_fixed_and_normals_update() {
        // An open mesh: a sphere with one triangle removed.
        let mut m = sphere(2, 1.0);
        let removed = m.triangles.remove(0);
        face_normals_into(&mut m);
        let before = m.clone();
        taubin_smooth(&mut m, 5, TAUBIN_LAMBDA, TAUBIN_MU);
        for v in removed {
            assert_eq!(m.positions[v as usize], before.positions[v as usize]);
        }
        assert_ne!(m.positions, before.positions);
        let mut again = m.clone();
        face_normals_into(&mut again);
        assert_eq!(m.normals, again.normals);
        // Zero iterations: unchanged.
        let mut z = before.clone();
        taubin_smooth(&mut z, 0, TAUBIN_LAMBDA, TAUBIN_MU);
        assert_eq!(z, before);
    }

    #[test]
    fn smoothing_tolerates_bad_triangles() {
        let mut m = tetrahedron();
        m.triangles.push([0, 0, 1]);
        m.triangles.push([0, 1, 42]);
        m.positions.push([f32::NAN; 3]);
        laplacian_smooth(&mut m, 3, 0.5);
        assert!(m.positions[4].iter().all(|x| x.is_nan()));
        assert!(m.positions[..4].iter().flatten().all(|x| x.is_finite()));
    }
}
