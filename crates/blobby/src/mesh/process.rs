//! Mesh post-processing: connected components and Taubin / Laplacian smoothing.
//!
//! * [`components`] and [`keep_largest_component`] split a mesh into its connected
//!   components (triangles connected through shared vertices, found with a union-find over
//!   the vertices) and keep the largest one.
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
