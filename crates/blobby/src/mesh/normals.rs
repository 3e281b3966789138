//! Vertex normals from face geometry.

use super::Mesh;

/// Fallback for normals that cannot be normalised (zero length or not finite).
const FALLBACK: [f32; 3] = [0.0, 0.0, 1.0];

/// Computes area-weighted vertex normals into `mesh.normals`.
///
/// Each triangle adds its unnormalised face normal `(b - a) x (c - a)` (whose length is twice
/// its area) to its three vertices; the sums are then normalised. Vertices without any
/// usable triangle get `[0, 0, 1]`. Triangles with out-of-range indices are ignored.
/// `mesh.normals` ends with exactly one normal per position.
pub fn face_normals_into(mesh: &mut Mesh) {
    let n = mesh.positions.len();
    let mut acc = vec![[0.0f32; 3]; n];
    crate::mem::advise_huge_pages(&mut acc);
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i as usize);
        if a >= n || b >= n || c >= n {
            continue;
        }
        let (pa, pb, pc) = (mesh.positions[a], mesh.positions[b], mesh.positions[c]);
        let fnorm = face_normal(pa, pb, pc);
        if !fnorm.iter().all(|x| x.is_finite()) {
            continue;
        }
        for v in [a, b, c] {
            for k in 0..3 {
                acc[v][k] += fnorm[k];
            }
        }
    }
    normalize_normals(&mut acc);
    mesh.normals = acc;
}

/// Normalises every vector in place; zero-length or non-finite vectors become `[0, 0, 1]`.
pub fn normalize_normals(n: &mut [[f32; 3]]) {
    for v in n {
        // Scale first so that very large or very small sums do not overflow or underflow.
        let m = v[0].abs().max(v[1].abs()).max(v[2].abs());
        if !(m.is_finite() && m > 0.0) {
            *v = FALLBACK;
            continue;
        }
        let s = [v[0] / m, v[1] / m, v[2] / m];
        let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        *v = [s[0] / len, s[1] / len, s[2] / len];
    }
}

/// Unnormalised face normal `(b - a) x (c - a)`.
pub(crate) fn face_normal(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> [f32; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, sphere};

    #[test]
    fn sphere_normals_point_outward() {
        let mut m = sphere(3, 2.0);
        face_normals_into(&mut m);
        assert_eq!(m.normals.len(), m.positions.len());
        for (p, n) in m.positions.iter().zip(&m.normals) {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-5);
            let dot = (p[0] * n[0] + p[1] * n[1] + p[2] * n[2]) / 2.0;
            assert!(dot > 0.99, "normal {n:?} at {p:?}");
        }
    }

    #[test]
    fn cube_corner_normals_are_diagonal() {
        let mut m = cube();
        face_normals_into(&mut m);
        // Vertex 7 = (1,1,1): the normal points out along the diagonal, roughly.
        let n = m.normals[7];
        assert!(n.iter().all(|&x| x > 0.3), "{n:?}");
        let n0 = m.normals[0];
        assert!(n0.iter().all(|&x| x < -0.3), "{n0:?}");
    }

    #[test]
    fn isolated_and_degenerate_vertices_get_fallback() {
        let mut m = Mesh {
            positions: vec![[0.0; 3], [0.0; 3], [0.0; 3], [5.0, 5.0, 5.0]],
            normals: vec![],
            triangles: vec![[0, 1, 2], [0, 1, 99]],
        };
        face_normals_into(&mut m);
        assert_eq!(m.normals, vec![FALLBACK; 4]);
        let mut v = [
            [0.0, 3.0, 4.0],
            [f32::NAN, 0.0, 0.0],
            [1e-40, 0.0, 0.0],
            [3e38, 3e38, 0.0],
        ];
        normalize_normals(&mut v);
        assert_eq!(v[0], [0.0, 0.6, 0.8]);
        assert_eq!(v[1], FALLBACK);
        assert_eq!(v[2], [1.0, 0.0, 0.0]);
        assert!((v[3][0] - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
    }
}
