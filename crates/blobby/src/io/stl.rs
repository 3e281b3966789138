//! STL (stereolithography) meshes.
//!
//! The writer produces binary STL with facet normals computed from the geometry. The
//! reader accepts binary and ASCII STL and welds vertices with exactly equal positions, so
//! the result is an indexed mesh (without normals).

use std::io::{Read, Write};

use super::mesh_common::{
    Chunked, Welder, check_mesh, le_f32, le_u32, lines, parse_f32, push_vec3, put_line, read_all,
    show, tokens,
};
use super::mesh_format::{MeshFormat, MeshIoError};
use crate::mesh::{Mesh, face_normal, normalize_normals};

const F: MeshFormat = MeshFormat::Stl;
const HEADER: usize = 84;
const RECORD: u64 = 50;

/// Writes `mesh` as binary STL: an 80-byte header, the triangle count, and per triangle
/// its unit normal (zero for degenerate triangles), three vertices and a zero attribute.
pub fn write_stl<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    check_mesh(F, mesh)?;
    let count = u32::try_from(mesh.triangles.len()).map_err(|_| {
        MeshIoError::unrepresentable(
            F,
            format!("{} triangles exceed the u32 count", mesh.triangles.len()),
        )
    })?;
    let mut out = Chunked::new(w);
    let mut header = [0u8; 80];
    let text = b"binary STL written by blobby";
    header[..text.len()].copy_from_slice(text);
    out.buf.extend_from_slice(&header);
    out.buf.extend_from_slice(&count.to_le_bytes());
    out.records(mesh.triangles.len(), |buf, t| {
        let [a, b, c] = mesh.triangles[t].map(|i| mesh.positions[i as usize]);
        push_vec3(buf, unit_normal(a, b, c));
        push_vec3(buf, a);
        push_vec3(buf, b);
        push_vec3(buf, c);
        buf.extend_from_slice(&[0, 0]);
    })?;
    out.finish()
}

fn unit_normal(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> [f32; 3] {
    let n = face_normal(a, b, c);
    let m = n.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    if !(m.is_finite() && m > 0.0) {
        return [0.0; 3];
    }
    let mut v = [n];
    normalize_normals(&mut v);
    v[0]
}

/// Reads a binary or ASCII STL file, welding identical positions.
///
/// A file is taken as binary when its size matches the triangle count at byte 80, as ASCII
/// when it starts with `solid` and does not, and as (truncated) binary otherwise.
pub fn read_stl<R: Read>(r: R) -> Result<Mesh, MeshIoError> {
    let data = read_all(r)?;
    let declared = (data.len() >= HEADER).then(|| u64::from(le_u32(&data, 80)));
    let needed = declared.map(|n| HEADER as u64 + RECORD * n);
    let ascii = data.trim_ascii_start().starts_with(b"solid");
    match needed {
        Some(need) if need == data.len() as u64 => read_binary(&data),
        _ if ascii => read_ascii(&data),
        Some(need) if need < data.len() as u64 => read_binary(&data),
        Some(need) => Err(MeshIoError::parse(
            F,
            format!(
                "file is {} bytes but header declares {} triangles (needs {need})",
                data.len(),
                declared.unwrap_or(0)
            ),
        )),
        None => Err(MeshIoError::parse(
            F,
            format!(
                "file is {} bytes, shorter than the 84-byte binary header, and not ASCII STL",
                data.len()
            ),
        )),
    }
}

fn read_binary(data: &[u8]) -> Result<Mesh, MeshIoError> {
    // The caller has checked 84 + 50 * count <= data.len().
    let count = le_u32(data, 80) as usize;
    let mut weld = Welder::with_capacity(count / 2 + 3);
    let mut triangles = Vec::with_capacity(count);
    for k in 0..count {
        let base = HEADER + k * RECORD as usize + 12;
        let mut t = [0u32; 3];
        for (j, slot) in t.iter_mut().enumerate() {
            let p = base + 12 * j;
            let pos = [le_f32(data, p), le_f32(data, p + 4), le_f32(data, p + 8)];
            *slot = weld.index(pos).ok_or_else(too_many)?;
        }
        triangles.push(t);
    }
    Ok(Mesh {
        positions: weld.positions,
        normals: Vec::new(),
        triangles,
    })
}

fn too_many() -> MeshIoError {
    MeshIoError::parse(F, "more than 2^32 distinct vertices")
}

#[derive(PartialEq, Eq, Clone, Copy)]
enum State {
    Outside,
    Solid,
    Facet,
    Loop,
    EndLoop,
}

fn read_ascii(data: &[u8]) -> Result<Mesh, MeshIoError> {
    let mut weld = Welder::with_capacity(0);
    let mut triangles = Vec::new();
    let mut state = State::Outside;
    let mut seen_solid = false;
    let mut poly: Vec<u32> = Vec::new();
    let mut last_line = 0;
    for (line_no, line) in lines(data) {
        last_line = line_no;
        let mut tok = tokens(line);
        let Some(key) = tok.next() else { continue };
        let err = |m: String| MeshIoError::parse(F, format!("line {line_no}: {m}"));
        let unexpected = || err(format!("unexpected '{}'", show(key)));
        match (key, state) {
            (b"solid", State::Outside) => {
                state = State::Solid;
                seen_solid = true;
            }
            (b"endsolid", State::Solid) => state = State::Outside,
            (b"facet", State::Solid) => {
                // "facet normal nx ny nz": the normal is recomputed from the geometry anyway.
                if tok.next() != Some(b"normal") {
                    return Err(err("expected 'facet normal'".into()));
                }
                for _ in 0..3 {
                    let t = tok.next().unwrap_or_default();
                    parse_f32(t).ok_or_else(|| err(format!("invalid number '{}'", show(t))))?;
                }
                state = State::Facet;
            }
            (b"outer", State::Facet) => {
                if tok.next() != Some(b"loop") {
                    return Err(err("expected 'outer loop'".into()));
                }
                poly.clear();
                state = State::Loop;
            }
            (b"vertex", State::Loop) => {
                let mut p = [0.0f32; 3];
                for x in &mut p {
                    let t = tok.next().unwrap_or_default();
                    *x =
                        parse_f32(t).ok_or_else(|| err(format!("invalid number '{}'", show(t))))?;
                }
                poly.push(weld.index(p).ok_or_else(too_many)?);
            }
            (b"endloop", State::Loop) => {
                if poly.len() < 3 {
                    return Err(err(format!("facet with {} vertices", poly.len())));
                }
                for k in 2..poly.len() {
                    triangles.push([poly[0], poly[k - 1], poly[k]]);
                }
                state = State::EndLoop;
            }
            (b"endfacet", State::EndLoop) => state = State::Solid,
            _ => return Err(unexpected()),
        }
        if tok.next().is_some() && !matches!(key, b"solid" | b"endsolid") {
            return Err(err(format!("trailing text after '{}'", show(key))));
        }
    }
    if !seen_solid || state != State::Outside {
        return Err(MeshIoError::parse(
            F,
            format!("unexpected end of file after line {last_line} (missing 'endsolid')"),
        ));
    }
    Ok(Mesh {
        positions: weld.positions,
        normals: Vec::new(),
        triangles,
    })
}

/// Writes `mesh` as ASCII STL (facet normals from the geometry).
pub fn write_stl_ascii<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    check_mesh(F, mesh)?;
    let mut out = Chunked::new(w);
    out.buf.extend_from_slice(b"solid blobby\n");
    out.records(mesh.triangles.len(), |buf, t| {
        let [a, b, c] = mesh.triangles[t].map(|i| mesh.positions[i as usize]);
        let n = unit_normal(a, b, c);
        put_line(buf, b"  facet normal", &n);
        buf.extend_from_slice(b"    outer loop\n");
        for p in [a, b, c] {
            put_line(buf, b"      vertex", &p);
        }
        buf.extend_from_slice(b"    endloop\n  endfacet\n");
    })?;
    out.buf.extend_from_slice(b"endsolid blobby\n");
    out.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, sphere, torus};
    use crate::mesh::validate;

    fn corners(m: &Mesh) -> Vec<[[f32; 3]; 3]> {
        m.triangles
            .iter()
            .map(|t| t.map(|i| m.positions[i as usize]))
            .collect()
    }

    #[test]
    fn binary_roundtrip_welds() {
        for m in [cube(), sphere(2, 1.0), torus(2.0, 0.5, 12, 8)] {
            let mut buf = Vec::new();
            write_stl(&mut buf, &m).unwrap();
            assert_eq!(buf.len(), 84 + 50 * m.triangles.len());
            let back = read_stl(&buf[..]).unwrap();
            assert_eq!(back.triangles.len(), m.triangles.len());
            assert_eq!(back.positions.len(), m.positions.len());
            assert_eq!(corners(&back), corners(&m));
            assert!(validate(&back).is_closed_manifold());
        }
    }

    #[test]
    fn binary_normals_are_geometric() {
        let m = cube();
        let mut buf = Vec::new();
        write_stl(&mut buf, &m).unwrap();
        // First triangle is on z = 0, facing -z.
        let n = [le_f32(&buf, 84), le_f32(&buf, 88), le_f32(&buf, 92)];
        assert_eq!(n, [0.0, 0.0, -1.0]);
    }

    #[test]
    fn ascii_roundtrip() {
        let mut m = sphere(1, 2.0);
        super::super::mesh_common::put_odd_values(&mut m.positions);
        let mut buf = Vec::new();
        write_stl_ascii(&mut buf, &m).unwrap();
        let back = read_stl(&buf[..]).unwrap();
        assert_eq!(corners(&back), corners(&m));
        assert!(validate(&back).is_closed_manifold());
    }

    #[test]
    fn binary_header_starting_with_solid() {
        let m = cube();
        let mut buf = Vec::new();
        write_stl(&mut buf, &m).unwrap();
        buf[..5].copy_from_slice(b"solid");
        assert_eq!(read_stl(&buf[..]).unwrap().triangles.len(), 12);
    }

    #[test]
    fn size_mismatch_is_reported() {
        let mut buf = [0u8; 84];
        buf[80..84].copy_from_slice(&1000u32.to_le_bytes());
        let e = read_stl(&buf[..]).unwrap_err().to_string();
        assert_eq!(
            e,
            "STL: file is 84 bytes but header declares 1000 triangles (needs 50084)"
        );
        buf[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(read_stl(&buf[..]).is_err());
        assert!(read_stl(&b"short"[..]).is_err());
        assert!(read_stl(&b""[..]).is_err());
    }

    #[test]
    fn truncated_and_garbled() {
        let m = sphere(1, 1.0);
        let mut buf = Vec::new();
        write_stl(&mut buf, &m).unwrap();
        for cut in [0, 80, 83, 84, 100, buf.len() - 1] {
            assert!(read_stl(&buf[..cut]).is_err(), "cut {cut}");
        }
        let mut text = Vec::new();
        write_stl_ascii(&mut text, &m).unwrap();
        for cut in [5, 40, text.len() / 2, text.len() - 16] {
            assert!(read_stl(&text[..cut]).is_err(), "ascii cut {cut}");
        }
        let bad = String::from_utf8(text.clone())
            .unwrap()
            .replacen("vertex 1", "vertex x", 1);
        assert!(
            read_stl(bad.as_bytes())
                .unwrap_err()
                .to_string()
                .contains("invalid number")
        );
        let bad = String::from_utf8(text)
            .unwrap()
            .replacen("endloop", "endfacet", 1);
        assert!(read_stl(bad.as_bytes()).is_err());
    }
}
