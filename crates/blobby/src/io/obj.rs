//! Wavefront OBJ meshes.
//!
//! The writer emits `v` lines, `vn` lines when the mesh has normals, and triangles as
//! `f a//a b//b c//c` (or `f a b c`), 1-based. The reader understands `v`, `vn` and `f`
//! with the `a`, `a/b`, `a//c` and `a/b/c` corner forms and negative (relative) indices,
//! fans polygons into triangles and ignores every other statement.

use std::io::{Read, Write};

use super::mesh_common::{
    Chunked, check_mesh, has_normals, lines, parse_f32, parse_i64, put_line, put_u64, read_all,
    show, tokens,
};
use super::mesh_format::{MeshFormat, MeshIoError};
use crate::mesh::Mesh;

const F: MeshFormat = MeshFormat::Obj;

/// Writes `mesh` as OBJ text. Coordinates are printed in the shortest form that reads back
/// to the same `f32`.
pub fn write_obj<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    use std::io::Write as _;
    check_mesh(F, mesh)?;
    let normals = has_normals(mesh);
    let mut out = Chunked::new(w);
    writeln!(
        out.buf,
        "# written by blobby: {} vertices, {} triangles",
        mesh.positions.len(),
        mesh.triangles.len()
    )?;
    let (pos, nrm, tris) = (&mesh.positions, &mesh.normals, &mesh.triangles);
    out.records(pos.len(), |b, i| put_line(b, b"v", &pos[i]))?;
    if normals {
        out.records(nrm.len(), |b, i| put_line(b, b"vn", &nrm[i]))?;
    }
    out.records(tris.len(), |b, t| {
        b.push(b'f');
        for &i in &tris[t] {
            let i = u64::from(i) + 1;
            b.push(b' ');
            put_u64(b, i);
            if normals {
                b.extend_from_slice(b"//");
                put_u64(b, i);
            }
        }
        b.push(b'\n');
    })?;
    out.finish()
}

const NONE: u32 = u32::MAX;

/// Resolves a 1-based or negative OBJ index against `len` defined items.
fn resolve(token: &[u8], len: usize, what: &str) -> Result<u32, String> {
    let i = parse_i64(token).ok_or_else(|| format!("invalid {what} index '{}'", show(token)))?;
    let idx = if i > 0 {
        i - 1
    } else if i < 0 {
        len as i64 + i
    } else {
        return Err(format!("{what} index 0 (OBJ indices start at 1)"));
    };
    if idx < 0 || idx >= len as i64 {
        return Err(format!(
            "{what} index {i} out of range ({len} defined so far)"
        ));
    }
    u32::try_from(idx).map_err(|_| format!("{what} index {i} too large"))
}

fn parse_vec3(tok: &mut dyn Iterator<Item = &[u8]>) -> Result<[f32; 3], String> {
    let mut p = [0.0f32; 3];
    for x in &mut p {
        let t = tok.next().ok_or("expected three coordinates")?;
        *x = parse_f32(t).ok_or_else(|| format!("invalid number '{}'", show(t)))?;
    }
    Ok(p)
}

/// Reads an OBJ mesh. Per-vertex normals are kept only when every face corner names a
/// normal and each vertex is always paired with the same normal (same index or value);
/// otherwise the mesh has no normals.
pub fn read_obj<R: Read>(r: R) -> Result<Mesh, MeshIoError> {
    let data = read_all(r)?;
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut file_normals: Vec<[f32; 3]> = Vec::new();
    let mut vertex_normal: Vec<u32> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut all_corners_have_normals = true;
    let mut conflict = false;
    let mut corners: Vec<(u32, Option<u32>)> = Vec::new();
    for (line_no, line) in lines(&data) {
        let mut tok = tokens(line);
        let Some(key) = tok.next() else { continue };
        let err = |m: String| MeshIoError::parse(F, format!("line {line_no}: {m}"));
        match key {
            b"v" => {
                positions.push(parse_vec3(&mut tok).map_err(err)?);
                vertex_normal.push(NONE);
            }
            b"vn" => file_normals.push(parse_vec3(&mut tok).map_err(err)?),
            b"f" => {
                corners.clear();
                for c in tok {
                    let mut parts = c.split(|&b| b == b'/');
                    let v = parts.next().unwrap_or_default();
                    let v = resolve(v, positions.len(), "vertex").map_err(err)?;
                    let _texture = parts.next();
                    let n = match parts.next() {
                        Some(n) if !n.is_empty() => {
                            Some(resolve(n, file_normals.len(), "normal").map_err(err)?)
                        }
                        _ => None,
                    };
                    if parts.next().is_some() {
                        return Err(err(format!("invalid face corner '{}'", show(c))));
                    }
                    corners.push((v, n));
                }
                if corners.len() < 3 {
                    return Err(err(format!("face with {} vertices", corners.len())));
                }
                for &(v, n) in &corners {
                    let Some(n) = n else {
                        all_corners_have_normals = false;
                        continue;
                    };
                    let slot = &mut vertex_normal[v as usize];
                    if *slot == NONE {
                        *slot = n;
                    } else if *slot != n
                        && file_normals[*slot as usize].map(f32::to_bits)
                            != file_normals[n as usize].map(f32::to_bits)
                    {
                        conflict = true;
                    }
                }
                for k in 2..corners.len() {
                    triangles.push([corners[0].0, corners[k - 1].0, corners[k].0]);
                }
            }
            _ => {} // vt, g, o, s, usemtl, mtllib, l, p, comments...
        }
    }
    let normals = if triangles.is_empty() {
        if file_normals.len() == positions.len() {
            file_normals
        } else {
            Vec::new()
        }
    } else if all_corners_have_normals && !conflict {
        vertex_normal
            .iter()
            .enumerate()
            .map(|(v, &n)| {
                if n != NONE {
                    file_normals[n as usize]
                } else {
                    // Unreferenced vertex: same-numbered normal if any.
                    file_normals.get(v).copied().unwrap_or([0.0, 0.0, 1.0])
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok(Mesh {
        positions,
        normals,
        triangles,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, sphere};
    use crate::mesh::{face_normals_into, validate};

    #[test]
    fn roundtrip_exact() {
        let mut s = sphere(2, 1.7);
        s.positions[0][0] = 0.1 + 1e-7;
        s.positions[1][1] = -1.0e-30;
        // Exponent forms, the extremes, a subnormal and integers print and read back exactly.
        super::super::mesh_common::put_odd_values(&mut s.positions[2..]);
        let mut buf = Vec::new();
        write_obj(&mut buf, &s).unwrap();
        assert_eq!(read_obj(&buf[..]).unwrap(), s);
        face_normals_into(&mut s);
        let mut buf2 = Vec::new();
        write_obj(&mut buf2, &s).unwrap();
        let back = read_obj(&buf2[..]).unwrap();
        assert_eq!(back, s);
        assert!(validate(&back).is_closed_manifold());
        let mut buf3 = Vec::new();
        write_obj(&mut buf3, &s).unwrap();
        assert_eq!(buf2, buf3);
    }

    #[test]
    fn corner_forms_negative_indices_polygons() {
        let text = "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\n\
vt 0 0\nvn 0 0 1\ng group\ns off\nusemtl m\nf 1/1/1 2/1/1 3//1 4/1/1\nf -4 -2 -1\nl 1 2\n";
        let m = read_obj(text.as_bytes()).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
        // The last face has no normals: dropped.
        assert!(m.normals.is_empty());
        let text =
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 1\nf 1//1 2//1 3//2\nf 3//1 2//2 1//1\n";
        let m = read_obj(text.as_bytes()).unwrap();
        // Different indices, equal values: consistent.
        assert_eq!(m.normals, vec![[0.0, 0.0, 1.0]; 3]);
        let text =
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 -1\nf 1//1 2//1 3//1\nf 3//2 2//2 1//2\n";
        let m = read_obj(text.as_bytes()).unwrap();
        assert!(m.normals.is_empty());
        assert_eq!(m.triangles.len(), 2);
    }

    #[test]
    fn errors() {
        let cases = [
            "v 0 0\n",
            "v 0 0 x\n",
            "v 0 0 0\nv 1 0 0\nf 1 2\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/2/3/4 2 3\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n",
        ];
        for c in cases {
            let e = read_obj(c.as_bytes());
            assert!(e.is_err(), "{c:?} gave {e:?}");
        }
        let e = read_obj(&b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"[..])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "OBJ: line 4: vertex index 4 out of range (3 defined so far)"
        );
    }

    #[test]
    fn truncated_and_garbled() {
        let m = cube();
        let mut buf = Vec::new();
        write_obj(&mut buf, &m).unwrap();
        // Cutting inside a face line leaves a face with too few corners or a bad index.
        let cut = buf.len() - 4;
        assert!(read_obj(&buf[..cut]).is_err());
        let mut g = buf.clone();
        for k in (0..g.len()).step_by(5) {
            g[k] = b'/';
        }
        let _ = read_obj(&g[..]);
        let _ = read_obj(&[0xff, 0xfe, b'\n', b'f', b' ', 0xff][..]);
    }
}
