//! The conformance suite of every method: every one of the 256 cube configurations, 10,000
//! random volumes and every pattern of ties, each method's mesh held to exactly what the
//! method promises ([`Method::guarantees`]: closed, manifold, oriented, and for Marching
//! Cubes 33 the topology of the trilinear interpolant's isosurface), on both paths a grid's
//! values take: a dense array (row passes) and a source without one (bricks, as a field).
//!
//! **The independent oracle.** The trilinear interpolant of a volume is sampled on a lattice
//! `N` times finer than the grid and triangulated with the Freudenthal (Kuhn) subdivision
//! (six tetrahedra per lattice cube, along the main diagonal). For the piecewise-linear
//! interpolant of those samples, the inside set `{f < 0}` deformation-retracts onto the full
//! subcomplex spanned by the inside lattice vertices, so its Euler characteristic is the
//! alternating count of vertices, edges, triangles and tetrahedra whose vertices are all
//! inside, and its components are those of the lattice graph restricted to inside vertices
//! (likewise outside). For a closed surface bounding the inside set, `chi(surface) = 2 chi(inside)`
//! and, since the region-adjacency graph in space is a tree, the number of surface components
//! is `components(inside) + components(outside) - 1`. Sample values are kept at least `0.1`
//! away from the iso level so that every feature of the interpolant is coarser than the
//! lattice; `oracle_is_converged` checks that the oracle gives the same answer at `N` and `2N`.

use blobby::extract::{ExtractOptions, ExtractStats, Guarantees, Method, NormalMode, extract};
use blobby::grid::Grid3;
use blobby::mesh::{Mesh, MeshReport, validate};
use blobby::sample::{BrickFill, BrickSource, DenseSource};
use glam::Vec3;
use rayon::prelude::*;

/// The two ways a grid's values reach the extractor.
#[derive(Clone, Copy, Debug)]
enum Path {
    /// A dense array: row passes.
    Rows,
    /// A source without one, as a field is: brick by brick.
    Bricks,
}

const PATHS: [Path; 2] = [Path::Rows, Path::Bricks];

/// A dense source without its array, so that extraction takes it brick by brick.
struct Bricked<'a>(DenseSource<'a>);

impl BrickSource for Bricked<'_> {
    fn grid(&self) -> &Grid3 {
        self.0.grid()
    }
    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        self.0.fill(b, out)
    }
    fn may_cross(&self, b: [u32; 3], size: u32) -> bool {
        self.0.may_cross(b, size)
    }
    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        self.0.node(i, j, k)
    }
    fn gradient(&self, p: Vec3) -> Option<Vec3> {
        self.0.gradient(p)
    }
}

/// The mesh of `values` on a unit grid of `dims` by `method` along `path`.
fn extract_by(
    dims: [usize; 3],
    values: &[f32],
    method: Method,
    path: Path,
    normals: NormalMode,
) -> (Mesh, ExtractStats) {
    let grid = Grid3 {
        origin: Vec3::ZERO,
        spacing: Vec3::ONE,
        dims: dims.map(|d| d as u32),
    };
    let src = DenseSource::new(grid, values).unwrap();
    let opts = ExtractOptions {
        method,
        normals,
        ..Default::default()
    };
    let out = match path {
        Path::Rows => extract(&src, &opts),
        Path::Bricks => extract(&Bricked(src), &opts),
    };
    out.unwrap()
}

/// Whether `r` holds what `g` promises (`closed` only where the surface stays inside).
fn keeps(r: &MeshReport, g: Guarantees, inside: bool) -> bool {
    let manifold =
        r.non_manifold_edges == 0 && r.duplicate_vertices == 0 && r.degenerate_triangles == 0;
    (!g.manifold || manifold)
        && (!g.oriented || r.orientation_errors == 0)
        && (!g.closed || !inside || r.is_closed_manifold())
}

/// A small deterministic generator (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next() % (hi - lo + 1) as u64) as usize
    }
    /// Uniform in [-1, -0.1] or [0.1, 1].
    fn value(&mut self) -> f32 {
        let m = 0.1 + 0.9 * self.unit();
        if self.next() & 1 == 0 { -m } else { m }
    }
}

/// Values of the stratified critical points of the trilinear interpolant in the cell with
/// corner values `c` (index `x + 2y + 4z`): saddles of the faces and critical points inside.
fn critical_values(c: &[f32; 8]) -> Vec<f32> {
    let mut out = Vec::new();
    let v = |x: usize, y: usize, z: usize| c[x + 2 * y + 4 * z] as f64;
    // Faces: bilinear a(0,0) b(1,0) cc(1,1) d(0,1); saddle at u = (a-d)/k, w = (a-b)/k.
    let faces: [[f64; 4]; 6] = [
        [v(0, 0, 0), v(1, 0, 0), v(1, 1, 0), v(0, 1, 0)],
        [v(0, 0, 1), v(1, 0, 1), v(1, 1, 1), v(0, 1, 1)],
        [v(0, 0, 0), v(1, 0, 0), v(1, 0, 1), v(0, 0, 1)],
        [v(0, 1, 0), v(1, 1, 0), v(1, 1, 1), v(0, 1, 1)],
        [v(0, 0, 0), v(0, 1, 0), v(0, 1, 1), v(0, 0, 1)],
        [v(1, 0, 0), v(1, 1, 0), v(1, 1, 1), v(1, 0, 1)],
    ];
    for [a, b, cc, d] in faces {
        let k = a - b + cc - d;
        if k.abs() > 1e-12 {
            let (u, w) = ((a - d) / k, (a - b) / k);
            if (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&w) {
                out.push(((a * cc - b * d) / k) as f32);
            }
        }
    }
    // Interior: Newton's method on the gradient from 27 starts.
    let f = |p: [f64; 3]| {
        let mut s = 0.0;
        let mut g = [0.0; 3];
        let mut h = [[0.0; 3]; 3];
        for corner in 0..8 {
            let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let w = |a: usize| if o[a] == 1 { p[a] } else { 1.0 - p[a] };
            let dw = |a: usize| if o[a] == 1 { 1.0 } else { -1.0 };
            let val = c[corner] as f64;
            s += val * w(0) * w(1) * w(2);
            g[0] += val * dw(0) * w(1) * w(2);
            g[1] += val * w(0) * dw(1) * w(2);
            g[2] += val * w(0) * w(1) * dw(2);
            h[0][1] += val * dw(0) * dw(1) * w(2);
            h[0][2] += val * dw(0) * w(1) * dw(2);
            h[1][2] += val * w(0) * dw(1) * dw(2);
        }
        h[1][0] = h[0][1];
        h[2][0] = h[0][2];
        h[2][1] = h[1][2];
        (s, g, h)
    };
    for start in 0..27 {
        let mut p = [
            0.15 + 0.35 * (start % 3) as f64,
            0.15 + 0.35 * ((start / 3) % 3) as f64,
            0.15 + 0.35 * (start / 9) as f64,
        ];
        for _ in 0..30 {
            let (_, g, h) = f(p);
            let m = glam::DMat3::from_cols_array_2d(&h);
            if m.determinant().abs() < 1e-12 {
                break;
            }
            let step = m.inverse() * glam::DVec3::from(g);
            p = [p[0] - step.x, p[1] - step.y, p[2] - step.z];
            if p.iter().any(|x| !(-0.5..=1.5).contains(x)) {
                break;
            }
        }
        let (s, g, _) = f(p);
        if p.iter().all(|x| (0.0..=1.0).contains(x)) && g.iter().all(|x| x.abs() < 1e-9) {
            out.push(s as f32);
        }
    }
    out
}

/// Margin kept between every critical value and the iso level.
const MARGIN: f32 = 0.05;

/// A volume of `d` values per axis padded with one layer of outside values.
struct Vol {
    dims: [usize; 3],
    v: Vec<f32>,
}

impl Vol {
    fn padded(d: [usize; 3], mut f: impl FnMut([usize; 3]) -> f32) -> Vol {
        let dims = d.map(|n| n + 2);
        let mut v = vec![1.0; dims[0] * dims[1] * dims[2]];
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    v[(i + 1) + dims[0] * ((j + 1) + dims[1] * (k + 1))] = f([i, j, k]);
                }
            }
        }
        Vol { dims, v }
    }
    /// Re-draws values until no cell has a critical value within [`MARGIN`] of zero.
    /// Returns false if that does not settle.
    fn condition(&mut self, rng: &mut Rng) -> bool {
        for _ in 0..500 {
            let mut clean = true;
            for k in 0..self.dims[2] - 1 {
                for j in 0..self.dims[1] - 1 {
                    for i in 0..self.dims[0] - 1 {
                        let idx = |o: usize| {
                            (i + (o & 1))
                                + self.dims[0]
                                    * ((j + ((o >> 1) & 1)) + self.dims[1] * (k + (o >> 2)))
                        };
                        let c: [f32; 8] = std::array::from_fn(|o| self.v[idx(o)]);
                        if critical_values(&c).iter().all(|x| x.abs() >= MARGIN) {
                            continue;
                        }
                        clean = false;
                        // Re-draw one corner that is not padding.
                        let free: Vec<usize> = (0..8)
                            .map(idx)
                            .filter(|&n| {
                                let (x, y, z) = (
                                    n % self.dims[0],
                                    (n / self.dims[0]) % self.dims[1],
                                    n / (self.dims[0] * self.dims[1]),
                                );
                                x > 0
                                    && y > 0
                                    && z > 0
                                    && x < self.dims[0] - 1
                                    && y < self.dims[1] - 1
                                    && z < self.dims[2] - 1
                            })
                            .collect();
                        if free.is_empty() {
                            return false;
                        }
                        let n = free[rng.range(0, free.len() - 1)];
                        self.v[n] = rng.value();
                    }
                }
            }
            if clean {
                return true;
            }
        }
        false
    }

    fn at(&self, i: usize, j: usize, k: usize) -> f32 {
        self.v[i + self.dims[0] * (j + self.dims[1] * k)]
    }
    /// The trilinear interpolant at lattice point `(i, j, k) / n` of grid coordinates.
    fn trilinear(&self, p: [usize; 3], n: usize) -> f32 {
        let c = p.map(|x| x / n);
        let c = [0, 1, 2].map(|a| c[a].min(self.dims[a] - 2));
        let f = [0, 1, 2].map(|a| (p[a] - c[a] * n) as f32 / n as f32);
        let mut s = 0.0;
        for corner in 0..8 {
            let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let w: f32 = (0..3)
                .map(|a| if o[a] == 1 { f[a] } else { 1.0 - f[a] })
                .product();
            s += w * self.at(c[0] + o[0], c[1] + o[1], c[2] + o[2]);
        }
        s
    }
}

struct Uf(Vec<u32>);
impl Uf {
    fn find(&mut self, mut a: usize) -> usize {
        while self.0[a] as usize != a {
            let p = self.0[a] as usize;
            self.0[a] = self.0[p];
            a = p;
        }
        a
    }
    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            self.0[a.max(b)] = a.min(b) as u32;
        }
    }
}

/// (surface components, surface Euler characteristic) of the trilinear interpolant's zero
/// set, by the Freudenthal oracle described in the module docs.
fn oracle(vol: &Vol, n: usize) -> (usize, i64) {
    let ld = vol.dims.map(|d| (d - 1) * n + 1);
    let idx = |p: [usize; 3]| p[0] + ld[0] * (p[1] + ld[1] * p[2]);
    let total = ld[0] * ld[1] * ld[2];
    let mut inside = vec![false; total];
    for k in 0..ld[2] {
        for j in 0..ld[1] {
            for i in 0..ld[0] {
                inside[idx([i, j, k])] = vol.trilinear([i, j, k], n) < 0.0;
            }
        }
    }
    // Chains of non-empty subsets of {x, y, z}: the simplices anchored at a lattice point.
    let off = |m: usize| [m & 1, (m >> 1) & 1, (m >> 2) & 1];
    let edges: Vec<usize> = (1..8).collect();
    let mut tris = Vec::new();
    let mut tets = Vec::new();
    for a in 1..8usize {
        for b in 1..8usize {
            if a != b && a & b == a {
                tris.push([a, b]);
                if b != 7 {
                    tets.push([a, b, 7]);
                }
            }
        }
    }
    assert_eq!((edges.len(), tris.len(), tets.len()), (7, 12, 6));
    let mut chi = 0i64;
    let mut uf_in = Uf((0..total as u32).collect());
    let mut uf_out = Uf((0..total as u32).collect());
    for k in 0..ld[2] {
        for j in 0..ld[1] {
            for i in 0..ld[0] {
                let p = [i, j, k];
                let pi = idx(p);
                let cls = inside[pi];
                let at = |m: usize| -> Option<usize> {
                    let o = off(m);
                    let q = [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
                    (q[0] < ld[0] && q[1] < ld[1] && q[2] < ld[2]).then(|| idx(q))
                };
                if cls {
                    chi += 1;
                }
                for &e in &edges {
                    if let Some(q) = at(e) {
                        if inside[q] == cls {
                            if cls {
                                chi -= 1;
                                uf_in.union(pi, q);
                            } else {
                                uf_out.union(pi, q);
                            }
                        }
                    }
                }
                if !cls {
                    continue;
                }
                for t in &tris {
                    if let (Some(a), Some(b)) = (at(t[0]), at(t[1])) {
                        if inside[a] && inside[b] {
                            chi += 1;
                        }
                    }
                }
                for t in &tets {
                    if let (Some(a), Some(b), Some(c)) = (at(t[0]), at(t[1]), at(t[2])) {
                        if inside[a] && inside[b] && inside[c] {
                            chi -= 1;
                        }
                    }
                }
            }
        }
    }
    let mut cin = 0;
    let mut cout = 0;
    for x in 0..total {
        if inside[x] && uf_in.find(x) == x {
            cin += 1;
        }
        if !inside[x] && uf_out.find(x) == x {
            cout += 1;
        }
    }
    if cin == 0 {
        return (0, 0);
    }
    (cin + cout - 1, 2 * chi)
}

fn mesh_of(vol: &Vol, method: Method, path: Path) -> (Mesh, MeshReport) {
    let (m, _) = extract_by(vol.dims, &vol.v, method, path, NormalMode::None);
    let r = validate(&m);
    (m, r)
}

/// Every method on both paths holds what it promises for `vol` (whose surface stays inside
/// the grid), the topology of the trilinear interpolant included where promised.
fn check(vol: &Vol, what: &str) -> Result<(), String> {
    let mut oracle_answer = None;
    for &method in Method::ALL {
        let g = method.guarantees();
        for path in PATHS {
            let (m, r) = mesh_of(vol, method, path);
            if !keeps(&r, g, true) {
                return Err(format!(
                    "{what}, {method:?} by {path:?}: breaks {g:?}:\n{r}\nvalues {:?}",
                    vol.v
                ));
            }
            if method == Method::Continuation {
                // Without seeds every block is searched: MC33's mesh, found cell by cell.
                let (mc33, _) = mesh_of(vol, Method::Mc33, path);
                if let Some(d) = m.difference(&mc33, 0.0) {
                    return Err(format!(
                        "{what}, continuation by {path:?} is not MC33's mesh: {d}\nvalues {:?} dims {:?}",
                        vol.v, vol.dims
                    ));
                }
            }
            if !g.trilinear_topology {
                continue;
            }
            let (comps, chi) = *oracle_answer.get_or_insert_with(|| oracle(vol, 8));
            if m.triangles.is_empty() {
                if comps != 0 {
                    return Err(format!(
                        "{what}, {method:?} by {path:?}: empty mesh, oracle {comps}"
                    ));
                }
                continue;
            }
            if r.component_count() != comps || r.euler_characteristic() != chi {
                return Err(format!(
                    "{what}, {method:?} by {path:?}: mesh has {} components, chi {}; the trilinear interpolant has {comps}, chi {chi}\nvalues {:?} dims {:?}",
                    r.component_count(),
                    r.euler_characteristic(),
                    vol.v,
                    vol.dims
                ));
            }
        }
    }
    Ok(())
}

/// Every method on both paths holds what it promises for `vol`, its topology aside (for
/// values at the iso level, where the interpolant's topology is not the oracle's).
fn check_closed(vol: &Vol, what: &str) -> Option<String> {
    for &method in Method::ALL {
        for path in PATHS {
            let (_, r) = mesh_of(vol, method, path);
            if !keeps(&r, method.guarantees(), true) {
                return Some(format!(
                    "{what} {method:?} by {path:?}:\n{r}\nvalues {:?}",
                    vol.v
                ));
            }
        }
    }
    None
}

fn report(failures: Vec<String>, total: usize) {
    if !failures.is_empty() {
        panic!(
            "{} of {total} failed; first ones:\n{}",
            failures.len(),
            failures
                .iter()
                .take(3)
                .cloned()
                .collect::<Vec<_>>()
                .join("\n\n")
        );
    }
}

#[test]
fn all_256_configurations() {
    // Each configuration with 40 random magnitudes, so both outcomes of every face and
    // interior test are met.
    let cases: Vec<(usize, u64)> = (0..256)
        .flat_map(|c| (0..40).map(move |s| (c, s)))
        .collect();
    let failures: Vec<String> = cases
        .par_iter()
        .filter_map(|&(config, seed)| {
            let mut rng = Rng(seed * 7919 + config as u64);
            // Magnitudes are re-drawn (keeping the configuration's signs) until no critical
            // value is within the margin.
            let mut vol;
            let mut tries = 0;
            loop {
                vol = Vol::padded([2, 2, 2], |[i, j, k]| {
                    let c = i + 2 * j + 4 * k;
                    let m = 0.1 + 0.9 * rng.unit();
                    if config & (1 << c) != 0 { -m } else { m }
                });
                let c: [f32; 8] =
                    std::array::from_fn(|o| vol.at(1 + (o & 1), 1 + ((o >> 1) & 1), 1 + (o >> 2)));
                tries += 1;
                if critical_values(&c).iter().all(|x| x.abs() >= MARGIN) || tries > 1000 {
                    break;
                }
            }
            check(&vol, &format!("configuration {config} seed {seed}")).err()
        })
        .collect();
    report(failures, cases.len());
}

#[test]
fn ten_thousand_random_volumes() {
    let failures: Vec<String> = (0..10_000u64)
        .into_par_iter()
        .filter_map(|seed| {
            let mut rng = Rng(0x5EED_0000 + seed);
            let d = [rng.range(3, 8), rng.range(3, 8), rng.range(3, 8)];
            let mut vol = Vol::padded(d, |_| rng.value());
            if !vol.condition(&mut rng) {
                return Some(format!("random volume {seed}: could not condition"));
            }
            check(&vol, &format!("random volume {seed}")).err()
        })
        .collect();
    report(failures, 10_000);
}

#[test]
fn oracle_is_converged() {
    let failures: Vec<String> = (0..200u64)
        .into_par_iter()
        .filter_map(|seed| {
            let mut rng = Rng(0x5EED_0000 + seed);
            let d = [rng.range(3, 5), rng.range(3, 5), rng.range(3, 5)];
            let mut vol = Vol::padded(d, |_| rng.value());
            assert!(vol.condition(&mut rng));
            let (a, b) = (oracle(&vol, 8), oracle(&vol, 16));
            (a != b).then(|| format!("seed {seed}: N=8 {a:?}, N=16 {b:?}"))
        })
        .collect();
    report(failures, 200);
}

#[test]
fn ties_keep_meshes_closed() {
    // Many values exactly at the iso level, in every pattern.
    let failures: Vec<String> = (0..3000u64)
        .into_par_iter()
        .filter_map(|seed| {
            let mut rng = Rng(0x71E5 + seed);
            let d = [rng.range(2, 6), rng.range(2, 6), rng.range(2, 6)];
            let levels = [-2.0, -1.0, 0.0, 0.0, 0.0, 1.0, 2.0];
            let vol = Vol::padded(d, |_| levels[rng.range(0, levels.len() - 1)]);
            check_closed(&vol, &format!("ties {seed}"))
        })
        .collect();
    report(failures, 3000);
}

#[test]
fn one_thread_and_many_give_the_same_mesh() {
    let mut rng = Rng(42);
    let vol = Vol::padded([30, 30, 30], |_| rng.value());
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for &method in Method::ALL {
        for path in PATHS {
            let a = one.install(|| mesh_of(&vol, method, path).0);
            let b = two.install(|| mesh_of(&vol, method, path).0);
            assert_eq!(a, b, "{method:?} by {path:?}");
            assert!(a.triangles.len() > 10_000);
        }
    }
}

#[test]
fn every_tie_pattern_of_one_cell() {
    // All 3^8 cells with corner values in {-1, 0, 1}: zero is exactly the iso level.
    let failures: Vec<String> = (0..6561u32)
        .into_par_iter()
        .filter_map(|code| {
            let vol = Vol::padded([2, 2, 2], |[i, j, k]| {
                let digit = (code / 3u32.pow((i + 2 * j + 4 * k) as u32)) % 3;
                digit as f32 - 1.0
            });
            check_closed(&vol, &format!("tie pattern {code}"))
        })
        .collect();
    report(failures, 6561);
}

#[test]
fn surfaces_cut_by_the_grid_boundary_stay_manifold() {
    // Unpadded volumes whose surface leaves the grid, with cell counts that are and are not
    // multiples of the brick size: open meshes, but every edge used at most twice, consistent
    // orientation, and the boundary crossings reported.
    for n in [9usize, 12, 17, 33] {
        let dims = [n, n + 3, n];
        let mut rng = Rng(n as u64);
        let v: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|i| (i % dims[0]) as f32 - 3.5 + 0.3 * rng.value())
            .collect();
        for &method in Method::ALL {
            for path in PATHS {
                let (m, stats) = extract_by(dims, &v, method, path, NormalMode::Grid);
                let r = validate(&m);
                let what = format!("{n}, {method:?} by {path:?}");
                assert!(stats.boundary_crossings > 0, "{what}: {r}");
                assert!(r.boundary_edges > 0, "{what}: {r}");
                assert!(keeps(&r, method.guarantees(), false), "{what}: {r}");
            }
        }
    }
}

#[test]
fn cached_triangulations_equal_fresh_ones() {
    // The per-cell rule keeps triangulations that the faces alone decide; a warm cache must
    // give exactly what a fresh derivation gives (values with ties included).
    use blobby::extract::cell::{CellPolygons, CellRule};
    for rule in [CellRule::Mc33, CellRule::Classic] {
        let mut warm = CellPolygons::default();
        let mut rng = Rng(77);
        for i in 0..60_000 {
            let v: [f32; 8] = std::array::from_fn(|_| {
                if i % 3 == 0 {
                    (rng.range(0, 4) as f32 - 2.0) * 0.5
                } else {
                    rng.value()
                }
            });
            let mut fresh = CellPolygons::default();
            let a = fresh.build(&v, rule);
            let b = warm.build(&v, rule);
            assert_eq!(a, b, "{v:?}");
            assert_eq!(fresh.tris, warm.tris, "{v:?}");
            assert_eq!(fresh.extra, warm.extra, "{v:?}");
        }
    }
}

/// Six tetrahedra per cube along the main diagonal are the oracle's own subdivision at
/// `N = 1`: [`Method::Mt6`]'s mesh must have exactly the topology of the piecewise-linear
/// interpolant the oracle computes on the grid itself, on both paths.
#[test]
fn six_tetrahedra_have_the_topology_of_their_linear_interpolant() {
    let failures: Vec<String> = (0..2_000u64)
        .into_par_iter()
        .filter_map(|seed| {
            let mut rng = Rng(0x7E7A_0000 + seed);
            let d = [rng.range(3, 7), rng.range(3, 7), rng.range(3, 7)];
            let vol = Vol::padded(d, |_| rng.value());
            let (comps, chi) = oracle(&vol, 1);
            for path in PATHS {
                let (m, r) = mesh_of(&vol, Method::Mt6, path);
                let got = if m.triangles.is_empty() {
                    (0, 0)
                } else {
                    (r.component_count(), r.euler_characteristic())
                };
                if got != (comps, if comps == 0 { 0 } else { chi }) {
                    return Some(format!(
                        "volume {seed} by {path:?}: mesh {got:?}, linear interpolant ({comps}, {chi})"
                    ));
                }
            }
            None
        })
        .collect();
    report(failures, 2_000);
}
