//! Marching squares: the zero contour of a 2D grid of values (negative inside) as polylines.
//!
//! - A vertex on every crossed grid edge, at the linear interpolation of its two node values,
//!   shared by the two cells beside the edge.
//! - Each cell gives one segment per side of its inside, oriented so that the inside lies on
//!   its left: contours run counter-clockwise around inside regions (and clockwise around
//!   holes). Walking a cell's boundary counter-clockwise, a segment starts on an edge that
//!   leaves the inside and ends on one that enters it.
//! - The two saddle cells (opposite corners inside) are decided by the asymptotic decider
//!   (Nielson and Hamann 1991): the bilinear interpolant's value at its saddle point says
//!   whether the inside corners join across the cell or stay apart.
//! - Segments are linked through their shared vertices into closed loops, and into open
//!   polylines where a contour leaves the grid (they start and end on its border).

/// The contours of one grid.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Contours {
    /// Vertex positions (in the grid's world units).
    pub points: Vec<[f32; 2]>,
    /// Each contour as indices into `points`, in order; a closed loop does not repeat its
    /// first vertex.
    pub lines: Vec<Vec<u32>>,
    /// Per line, whether it is a closed loop (else it starts and ends on the grid's border).
    pub closed: Vec<bool>,
}

impl Contours {
    /// The signed area enclosed by the closed loops (counter-clockwise positive): the inside's
    /// area where no contour is open.
    pub fn signed_area(&self) -> f64 {
        self.lines
            .iter()
            .zip(&self.closed)
            .filter(|(_, c)| **c)
            .map(|(l, _)| {
                let mut a = 0.0f64;
                for k in 0..l.len() {
                    let p = self.points[l[k] as usize];
                    let q = self.points[l[(k + 1) % l.len()] as usize];
                    a += p[0] as f64 * q[1] as f64 - q[0] as f64 * p[1] as f64;
                }
                0.5 * a
            })
            .sum()
    }

    /// The total length of every line.
    pub fn length(&self) -> f64 {
        let dist = |a: u32, b: u32| {
            let (p, q) = (self.points[a as usize], self.points[b as usize]);
            ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64)
        };
        self.lines
            .iter()
            .zip(&self.closed)
            .map(|(l, &closed)| {
                let open: f64 = l.windows(2).map(|w| dist(w[0], w[1])).sum();
                let close = if closed && l.len() > 1 {
                    dist(l[l.len() - 1], l[0])
                } else {
                    0.0
                };
                open + close
            })
            .sum()
    }
}

const NONE: u32 = u32::MAX;

/// The contours of `values` (`nx * ny` nodes, x fastest, negative inside), node `(i, j)` at
/// `origin + (i, j) * spacing`. A grid with fewer than 2 nodes along an axis, or with fewer
/// values than nodes, has none.
pub fn marching_squares(
    values: &[f32],
    nx: usize,
    ny: usize,
    origin: [f32; 2],
    spacing: [f32; 2],
) -> Contours {
    let mut out = Contours::default();
    if nx < 2 || ny < 2 || values.len() < nx.saturating_mul(ny) {
        return out;
    }
    let inside = |x: f32| x < 0.0;
    let at = |a: f32, b: f32| {
        let t = (a as f64 / (a as f64 - b as f64)) as f32;
        t.clamp(0.0, 1.0)
    };
    // Each row of nodes as a bit mask of its inside nodes; a row's crossed x edges, the
    // crossed y edges between two rows and the cells that hold a crossing are then a few
    // word operations, and only those are visited. Vertices are made a row at a time (the x
    // edges of the row of nodes above a row of cells, the y edges between its two rows), and
    // three rows of vertex indices are kept (an entry is read only where its edge crosses).
    let words = nx.div_ceil(64);
    let mask_of = |j: usize, m: &mut Vec<u64>| {
        m.clear();
        for chunk in values[nx * j..nx * (j + 1)].chunks(64) {
            let mut bits = 0u64;
            for (k, &x) in chunk.iter().enumerate() {
                bits |= (inside(x) as u64) << k;
            }
            m.push(bits);
        }
    };
    // Bits `i` where `i + 1 < nx` and `m[i] != m[i + 1]`.
    let x_crossings = |m: &[u64], out: &mut Vec<u64>| {
        out.clear();
        for w in 0..words {
            let shifted = (m[w] >> 1) | m.get(w + 1).map_or(0, |&n| n << 63);
            out.push(m[w] ^ shifted);
        }
        let last = nx - 1;
        // Clear bits from `last` on.
        let (lw, lb) = (last / 64, last % 64);
        out[lw] &= (1u64 << lb) - 1;
        for x in &mut out[lw + 1..] {
            *x = 0;
        }
    };
    let bits = |w: usize, mut b: u64, f: &mut dyn FnMut(usize)| {
        while b != 0 {
            let k = b.trailing_zeros() as usize;
            b &= b - 1;
            f(64 * w + k);
        }
    };
    let x_row = |j: usize, xc: &[u64], row: &mut Vec<u32>, out: &mut Contours| {
        row.resize(nx, NONE);
        let r = &values[nx * j..nx * (j + 1)];
        for w in 0..words {
            bits(w, xc[w], &mut |i| {
                let t = at(r[i], r[i + 1]);
                row[i] = out.points.len() as u32;
                out.points.push([
                    origin[0] + (i as f32 + t) * spacing[0],
                    origin[1] + j as f32 * spacing[1],
                ]);
            });
        }
    };
    let (mut m0, mut m1) = (Vec::with_capacity(words), Vec::with_capacity(words));
    let (mut xc0, mut xc1, mut yc) = (Vec::new(), Vec::new(), vec![0u64; words]);
    let mut below = Vec::with_capacity(nx);
    let mut above = Vec::with_capacity(nx);
    let mut up = vec![NONE; nx];
    mask_of(0, &mut m0);
    x_crossings(&m0, &mut xc0);
    x_row(0, &xc0, &mut below, &mut out);
    let mut next: Vec<u32> = Vec::new();
    let mut has_prev: Vec<bool> = Vec::new();
    for j in 0..ny - 1 {
        mask_of(j + 1, &mut m1);
        x_crossings(&m1, &mut xc1);
        x_row(j + 1, &xc1, &mut above, &mut out);
        let (r0, r1) = (
            &values[nx * j..nx * (j + 1)],
            &values[nx * (j + 1)..nx * (j + 2)],
        );
        for w in 0..words {
            yc[w] = m0[w] ^ m1[w];
            bits(w, yc[w], &mut |i| {
                let t = at(r0[i], r1[i]);
                up[i] = out.points.len() as u32;
                out.points.push([
                    origin[0] + i as f32 * spacing[0],
                    origin[1] + (j as f32 + t) * spacing[1],
                ]);
            });
        }
        next.resize(out.points.len(), NONE);
        has_prev.resize(out.points.len(), false);
        for w in 0..words {
            // Cells with a crossed side: below, above, left (y edge i) or right (y edge i + 1).
            let right = (yc[w] >> 1) | yc.get(w + 1).map_or(0, |&n| n << 63);
            let mut cells = xc0[w] | xc1[w] | yc[w] | right;
            if w == words - 1 {
                let last = (nx - 1) - 64 * w;
                cells &= if last >= 64 {
                    u64::MAX
                } else {
                    (1u64 << last) - 1
                };
            }
            bits(w, cells, &mut |i| {
                // Corners counter-clockwise from the lower left; edge k runs from corner k to
                // k + 1.
                let c = [r0[i], r0[i + 1], r1[i + 1], r1[i]];
                let ins = c.map(inside);
                let edge = [below[i], up[i + 1], above[i], up[i]];
                let leaves = |k: usize| ins[k] && !ins[(k + 1) % 4];
                let enters = |k: usize| !ins[k] && ins[(k + 1) % 4];
                let saddle = ins[0] == ins[2] && ins[1] == ins[3] && ins[0] != ins[1];
                let mut link = |a: usize, b: usize| {
                    let (p, q) = (edge[a], edge[b]);
                    next[p as usize] = q;
                    has_prev[q as usize] = true;
                };
                if saddle {
                    // The bilinear interpolant at its saddle point.
                    let den = c[0] + c[2] - c[1] - c[3];
                    let mid = if den != 0.0 {
                        (c[0] * c[2] - c[1] * c[3]) / den
                    } else {
                        0.25 * (c[0] + c[1] + c[2] + c[3])
                    };
                    // Joined: the inside crosses the cell along its diagonal, so a segment
                    // runs from each leaving edge to the entering edge after it; apart, to
                    // the one before it (around its own corner).
                    let joined = inside(mid);
                    for k in (0..4).filter(|&k| leaves(k)) {
                        let to = if joined { (k + 1) % 4 } else { (k + 3) % 4 };
                        debug_assert!(enters(to));
                        link(k, to);
                    }
                } else if let (Some(a), Some(b)) =
                    ((0..4).find(|&k| leaves(k)), (0..4).find(|&k| enters(k)))
                {
                    link(a, b);
                }
            });
        }
        std::mem::swap(&mut below, &mut above);
        std::mem::swap(&mut m0, &mut m1);
        std::mem::swap(&mut xc0, &mut xc1);
    }
    // Open lines first, from the vertices nothing leads to; then the loops.
    let mut seen = vec![false; next.len()];
    let walk = |start: usize, closed: bool, seen: &mut [bool], out: &mut Contours| {
        let mut line = Vec::new();
        let mut p = start;
        while p != NONE as usize && !seen[p] {
            seen[p] = true;
            line.push(p as u32);
            p = next[p] as usize;
        }
        out.lines.push(line);
        out.closed.push(closed);
    };
    for s in 0..next.len() {
        if !has_prev[s] && !seen[s] {
            walk(s, false, &mut seen, &mut out);
        }
    }
    for s in 0..next.len() {
        if !seen[s] {
            walk(s, true, &mut seen, &mut out);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, h: f32, f: impl Fn(f32, f32) -> f32) -> (Vec<f32>, [f32; 2]) {
        let o = -(n as f32 - 1.0) * 0.5 * h;
        let values = (0..n * n)
            .map(|k| f(o + (k % n) as f32 * h, o + (k / n) as f32 * h))
            .collect();
        (values, [o, o])
    }

    #[test]
    fn a_circle_is_one_counter_clockwise_loop_of_its_length_and_area() {
        let r = 1.3f32;
        let (values, o) = grid(101, 0.04, |x, y| (x * x + y * y).sqrt() - r);
        let c = marching_squares(&values, 101, 101, o, [0.04, 0.04]);
        assert_eq!(c.lines.len(), 1);
        assert!(c.closed[0]);
        let pi = std::f64::consts::PI;
        let area = c.signed_area();
        assert!((area / (pi * (r * r) as f64) - 1.0).abs() < 0.002, "{area}");
        let len = c.length();
        assert!((len / (2.0 * pi * r as f64) - 1.0).abs() < 0.002, "{len}");
    }

    #[test]
    fn a_ring_has_its_hole_clockwise() {
        let (values, o) = grid(121, 0.05, |x, y| {
            let d = (x * x + y * y).sqrt();
            (d - 2.0).max(1.0 - d)
        });
        let c = marching_squares(&values, 121, 121, o, [0.05, 0.05]);
        assert_eq!(c.lines.len(), 2);
        assert!(c.closed.iter().all(|&x| x));
        let pi = std::f64::consts::PI;
        let area = c.signed_area();
        assert!((area / (pi * 3.0) - 1.0).abs() < 0.005, "{area}");
    }

    #[test]
    fn a_line_through_the_grid_is_open_and_ends_on_its_border() {
        let (values, o) = grid(11, 1.0, |x, y| x + 0.5 * y - 0.3);
        let c = marching_squares(&values, 11, 11, o, [1.0, 1.0]);
        assert_eq!(c.lines.len(), 1);
        assert!(!c.closed[0]);
        let l = &c.lines[0];
        for &end in [l[0], l[l.len() - 1]].iter() {
            let p = c.points[end as usize];
            let on_border = [p[0], p[1]].iter().any(|&x| (x.abs() - 5.0).abs() < 1e-5);
            assert!(on_border, "{p:?}");
        }
    }

    #[test]
    fn saddles_follow_the_asymptotic_decider() {
        // Corners inside at the lower left and upper right.
        let saddle = |mid_inside: bool| {
            let d = if mid_inside { -0.2 } else { 0.2 };
            // The bilinear saddle value is (v0 v2 - v1 v3) / (v0 + v2 - v1 - v3).
            // Nodes x fastest: (0, 0), (1, 0), (0, 1), (1, 1).
            let values = [-1.0, 1.0 + d, 1.0 + d, -1.0];
            marching_squares(&values, 2, 2, [0.0, 0.0], [1.0, 1.0])
        };
        // v0 = v2 = -1, v1 = v3 = 1.2: saddle value (1 - 1.44) / (-4.4) = 0.1 > 0: apart.
        let apart = saddle(false);
        // v1 = v3 = 0.8: (1 - 0.64) / (-3.6) = -0.1 < 0: joined.
        let joined = saddle(true);
        let segments = |c: &Contours| c.lines.iter().map(|l| l.len()).collect::<Vec<_>>();
        assert_eq!(segments(&apart), vec![2, 2]);
        assert_eq!(segments(&joined), vec![2, 2]);
        // Apart, each segment cuts off its own inside corner; joined, each cuts off an
        // outside corner.
        let cuts = |c: &Contours, corner: [f32; 2]| {
            c.lines.iter().any(|l| {
                l.iter().all(|&v| {
                    let p = c.points[v as usize];
                    (p[0] - corner[0]).abs() < 1.0
                        && (p[1] - corner[1]).abs() < 1.0
                        && ((p[0] - corner[0]).abs() < 1e-6 || (p[1] - corner[1]).abs() < 1e-6)
                })
            })
        };
        assert!(cuts(&apart, [0.0, 0.0]) && cuts(&apart, [1.0, 1.0]));
        assert!(cuts(&joined, [1.0, 0.0]) && cuts(&joined, [0.0, 1.0]));
    }

    #[test]
    fn random_fields_give_lines_that_use_every_vertex_once() {
        let mut seed = 11u64;
        let mut r = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for _ in 0..200 {
            let (nx, ny) = (9, 6);
            let values: Vec<f32> = (0..nx * ny).map(|_| r()).collect();
            let c = marching_squares(&values, nx, ny, [0.0, 0.0], [1.0, 1.0]);
            let mut uses = vec![0; c.points.len()];
            for l in &c.lines {
                for &v in l {
                    uses[v as usize] += 1;
                }
            }
            assert!(uses.iter().all(|&u| u == 1), "{uses:?}");
            for (l, &closed) in c.lines.iter().zip(&c.closed) {
                if closed {
                    assert!(l.len() >= 3, "{l:?}");
                } else {
                    for &end in [l[0], l[l.len() - 1]].iter() {
                        let p = c.points[end as usize];
                        let border = p[0] == 0.0
                            || p[1] == 0.0
                            || p[0] == (nx - 1) as f32
                            || p[1] == (ny - 1) as f32;
                        assert!(border, "{p:?}");
                    }
                }
            }
        }
    }
}
