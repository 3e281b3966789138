//! Marching tetrahedra: each cube cut into tetrahedra, each tetrahedron cut by the plane
//! through the crossings of its edges (one triangle or one quad): no ambiguous case, so the
//! mesh is closed and manifold whatever the values; vertices lie on the cubes' edges and on
//! the diagonals the cut adds.
//!
//! - [`Tetra::six`]: six tetrahedra around the main diagonal (Bloomenthal's polygonizer; the
//!   Freudenthal or Kuhn subdivision). Every cube is cut alike, so neighbouring cubes share
//!   their face diagonals; vertices on axis edges, face diagonals and the body diagonal.
//! - [`Tetra::five`]: five tetrahedra, a central one and four at alternate corners, mirrored
//!   from cube to cube (by the parity of `i + j + k`) so that neighbours share face
//!   diagonals; fewer triangles, no body diagonal.
//!
//! Vertex kinds (anchored at the lower corner of the segment's bounding box): 0..3 the axis
//! edges, 3..6 the face diagonal across the face normal to axis `a` that rises along both of
//! its axes, 6..9 the one that falls, 9 the body diagonal.

use super::rule::{Cell, Emit, Rule, axis_segment};
use glam::Vec3;

/// Where a tetrahedron's edge lies: its vertex kind, the anchor (offset from the cell's
/// lower node) and the segment's nodes (offsets from the cell's lower node, in the order of
/// [`Rule::segment`]).
#[derive(Clone, Copy, Debug)]
struct EdgeAt {
    kind: usize,
    anchor: [usize; 3],
    from: [usize; 3],
    to: [usize; 3],
}

/// A tetrahedron: its corners (offsets in the cube), positively oriented, and its six edges
/// (`EDGE_PAIRS` order).
#[derive(Clone, Debug)]
struct Tet {
    corners: [[u8; 3]; 4],
    edges: [EdgeAt; 6],
}

/// The corner pairs of a tetrahedron's edges.
const EDGE_PAIRS: [[usize; 2]; 6] = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];

/// The edge number of corner pair `(a, b)` in [`EDGE_PAIRS`].
fn edge_of(a: usize, b: usize) -> usize {
    let (a, b) = (a.min(b), a.max(b));
    EDGE_PAIRS
        .iter()
        .position(|p| p == &[a, b])
        .expect("corners of one tetrahedron")
}

/// The vertex kind and segment of the segment from `p` to `q` (corners of one cube).
fn edge_at(p: [u8; 3], q: [u8; 3]) -> EdgeAt {
    let anchor = [0, 1, 2].map(|a| p[a].min(q[a]) as usize);
    let moves: Vec<usize> = (0..3).filter(|&a| p[a] != q[a]).collect();
    let kind = match moves.len() {
        1 => moves[0],
        2 => {
            let perp = 3 - moves[0] - moves[1];
            let rising = (p[moves[0]] < q[moves[0]]) == (p[moves[1]] < q[moves[1]]);
            if rising { 3 + perp } else { 6 + perp }
        }
        _ => 9,
    };
    let [s0, s1] = Tetra::segment(kind).expect("tetrahedra's vertices lie on segments");
    let at = |s: [u8; 3]| [0, 1, 2].map(|a| anchor[a] + s[a] as usize);
    EdgeAt {
        kind,
        anchor,
        from: at(s0),
        to: at(s1),
    }
}

/// The tetrahedron with corners `c`, reordered to be positively oriented.
fn tet(mut c: [[u8; 3]; 4]) -> Tet {
    let d = |i: usize| Vec3::from(c[i].map(|x| x as f32)) - Vec3::from(c[0].map(|x| x as f32));
    if d(1).cross(d(2)).dot(d(3)) < 0.0 {
        c.swap(2, 3);
    }
    Tet {
        corners: c,
        edges: EDGE_PAIRS.map(|[a, b]| edge_at(c[a], c[b])),
    }
}

/// The axis orders of Kuhn's six tetrahedra of a cube: tetrahedron `p` runs from the lower
/// corner along `p[0]`, then `p[1]`, then `p[2]`.
pub(super) const KUHN: [[usize; 3]; 6] = [
    [0, 1, 2],
    [0, 2, 1],
    [1, 0, 2],
    [1, 2, 0],
    [2, 0, 1],
    [2, 1, 0],
];

/// Marching tetrahedra (see the module's documentation).
pub(crate) struct Tetra {
    /// The tetrahedra of cubes with `i + j + k` even, and odd.
    even: Vec<Tet>,
    odd: Vec<Tet>,
}

impl Tetra {
    /// Six tetrahedra around the main diagonal, in every cube.
    pub(crate) fn six() -> Tetra {
        let mut tets = Vec::new();
        for p in KUHN {
            let mut c = [[0u8; 3]; 4];
            for s in 1..4 {
                c[s] = c[s - 1];
                c[s][p[s - 1]] = 1;
            }
            tets.push(tet(c));
        }
        Tetra {
            even: tets.clone(),
            odd: tets,
        }
    }

    /// Five tetrahedra, mirrored between neighbouring cubes.
    pub(crate) fn five() -> Tetra {
        let cut = |centre_parity: u8| {
            let corners: Vec<[u8; 3]> = (0..8u8)
                .map(|c| [c & 1, (c >> 1) & 1, (c >> 2) & 1])
                .collect();
            let parity = |c: &[u8; 3]| (c[0] + c[1] + c[2]) % 2;
            let centre: Vec<[u8; 3]> = corners
                .iter()
                .copied()
                .filter(|c| parity(c) == centre_parity)
                .collect();
            let mut tets = vec![tet([centre[0], centre[1], centre[2], centre[3]])];
            for tip in corners.iter().filter(|c| parity(c) != centre_parity) {
                let near: Vec<[u8; 3]> = centre
                    .iter()
                    .copied()
                    .filter(|c| (0..3).filter(|&a| c[a] != tip[a]).count() == 1)
                    .collect();
                tets.push(tet([*tip, near[0], near[1], near[2]]));
            }
            tets
        };
        Tetra {
            even: cut(0),
            odd: cut(1),
        }
    }
}

impl Rule for Tetra {
    const KINDS: usize = 10;
    const REACH: usize = 0;
    type Scratch = ();

    fn scratch(&self) {}

    #[inline]
    fn segment(kind: usize) -> Option<[[u8; 3]; 2]> {
        Some(match kind {
            0..3 => axis_segment(kind),
            3..6 => {
                let mut b = [1u8; 3];
                b[kind - 3] = 0;
                [[0; 3], b]
            }
            6..9 => {
                // From the lower in-plane axis's unit step to the higher's.
                let perp = kind - 6;
                let (u, w) = ((perp + 1) % 3, (perp + 2) % 3);
                let (u, w) = (u.min(w), u.max(w));
                let mut a = [0u8; 3];
                let mut b = [0u8; 3];
                a[u] = 1;
                b[w] = 1;
                [a, b]
            }
            _ => [[0; 3], [1; 3]],
        })
    }

    fn cell(&self, c: &Cell<'_>, _: &mut (), out: &mut impl Emit) {
        let odd = (c.at[0] + c.at[1] + c.at[2]) % 2 == 1;
        let tets = if odd { &self.odd } else { &self.even };
        for t in tets {
            let v = t.corners.map(|o| c.node(o.map(|x| x as usize)));
            let inside = v.map(|x| x < 0.0);
            let mut vertex = |a: usize, b: usize| {
                let e = t.edges[edge_of(a, b)];
                out.vertex(e.kind, e.anchor, || {
                    let (f, g) = (c.node(e.from), c.node(e.to));
                    let s = super::dense::param(f, g);
                    let from = Vec3::from(e.from.map(|x| x as f32));
                    let to = Vec3::from(e.to.map(|x| x as f32));
                    (s, from + (to - from) * s)
                })
            };
            let (tris, n) = cut(inside, &mut vertex);
            for t in &tris[..n] {
                out.tri(*t);
            }
        }
    }
}

/// Cuts one positively oriented tetrahedron whose corners are inside where `inside` says (not
/// all alike): one triangle or two (the first `n`), counter-clockwise seen from outside, over
/// the vertices `vertex(a, b)` gives for the crossing on the edge between corners `a` and `b`.
pub(super) fn cut(
    inside: [bool; 4],
    vertex: &mut impl FnMut(usize, usize) -> u32,
) -> ([[u32; 3]; 2], usize) {
    let mut tris = [[0u32; 3]; 2];
    let count = inside.iter().filter(|&&i| i).count();
    match count {
        1 | 3 => {
            // The lone corner and the other three in positive order around it (an even
            // permutation of the tetrahedron's corners).
            let lone = (0..4).find(|&i| inside[i] == (count == 1)).expect("one");
            let [j, k, l] = match lone {
                0 => [1, 2, 3],
                1 => [0, 3, 2],
                2 => [0, 1, 3],
                _ => [0, 2, 1],
            };
            let (a, b, d) = (vertex(lone, j), vertex(lone, k), vertex(lone, l));
            // Facing away from the lone corner when it is inside, towards it else.
            tris[0] = if count == 1 { [a, b, d] } else { [a, d, b] };
            (tris, 1)
        }
        2 => {
            // Inside corners i, j and outside k, l with (i, j, k, l) positively oriented:
            // the quad (ik, il, jl, jk) faces the outside corners.
            let ins: Vec<usize> = (0..4).filter(|&i| inside[i]).collect();
            let outs: Vec<usize> = (0..4).filter(|&i| !inside[i]).collect();
            let (i, j) = (ins[0], ins[1]);
            let (k, l) = if positive(i, j, outs[0], outs[1]) {
                (outs[0], outs[1])
            } else {
                (outs[1], outs[0])
            };
            let (ik, il, jl, jk) = (vertex(i, k), vertex(i, l), vertex(j, l), vertex(j, k));
            tris = [[ik, il, jl], [ik, jl, jk]];
            (tris, 2)
        }
        _ => (tris, 0),
    }
}

/// Whether `(a, b, c, d)` is an even permutation of `(0, 1, 2, 3)`.
fn positive(a: usize, b: usize, c: usize, d: usize) -> bool {
    let p = [a, b, c, d];
    let mut inversions = 0;
    for x in 0..4 {
        for y in x + 1..4 {
            inversions += (p[x] > p[y]) as u32;
        }
    }
    inversions % 2 == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume(t: &Tet) -> f32 {
        let p = t.corners.map(|c| Vec3::from(c.map(|x| x as f32)));
        (p[1] - p[0]).cross(p[2] - p[0]).dot(p[3] - p[0]) / 6.0
    }

    #[test]
    fn the_cuts_fill_the_cube_with_positive_tetrahedra() {
        for (name, t, n) in [("six", Tetra::six(), 6), ("five", Tetra::five(), 5)] {
            for tets in [&t.even, &t.odd] {
                assert_eq!(tets.len(), n, "{name}");
                assert!(tets.iter().all(|t| volume(t) > 0.0), "{name}");
                let total: f32 = tets.iter().map(volume).sum();
                assert!((total - 1.0).abs() < 1e-6, "{name}: {total}");
            }
        }
    }

    #[test]
    fn neighbouring_cubes_cut_their_common_faces_alike() {
        // The diagonal each cube draws on each of its faces, as a kind and an anchor in
        // grid coordinates, must match its neighbour's across that face.
        for t in [Tetra::six(), Tetra::five()] {
            let diagonals = |tets: &[Tet], at: [usize; 3], axis: usize, side: u8| {
                let mut out: Vec<(usize, [usize; 3])> = tets
                    .iter()
                    .flat_map(|t| t.edges.iter())
                    .filter(|e| (3..9).contains(&e.kind) && e.kind % 3 == axis)
                    .filter(|e| e.anchor[axis] == side as usize)
                    .map(|e| (e.kind, [0, 1, 2].map(|a| at[a] + e.anchor[a])))
                    .collect();
                out.sort_unstable();
                out.dedup();
                out
            };
            for axis in 0..3 {
                let mut next = [0usize; 3];
                next[axis] = 1;
                let mine = diagonals(&t.even, [0; 3], axis, 1);
                let theirs = diagonals(&t.odd, next, axis, 0);
                assert_eq!(mine.len(), 1);
                assert_eq!(mine, theirs);
            }
        }
    }
}
