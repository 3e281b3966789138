//! Stanford PLY meshes.
//!
//! The writer produces binary little-endian files with `float x y z` (and `nx ny nz` when
//! the mesh has normals) and `list uchar int vertex_indices`. The reader accepts ASCII and
//! both binary encodings, any numeric type for the vertex properties, faces as
//! `list <uchar|ushort|uint|...> <int|uint|...> vertex_indices` (or `vertex_index`), fans
//! polygons into triangles and skips every other property and element.

use std::io::{Read, Write};

use super::mesh_common::{
    Chunked, check_mesh, has_normals, push_vec3, put_f32, put_u64, read_all, show,
};
use super::mesh_format::{MeshFormat, MeshIoError};
use crate::mesh::Mesh;

const F: MeshFormat = MeshFormat::Ply;

fn header(mesh: &Mesh, encoding: &str) -> String {
    let mut h = String::new();
    h.push_str("ply\n");
    h.push_str(&format!("format {encoding} 1.0\n"));
    h.push_str("comment written by blobby\n");
    h.push_str(&format!("element vertex {}\n", mesh.positions.len()));
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if has_normals(mesh) {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    h.push_str(&format!("element face {}\n", mesh.triangles.len()));
    h.push_str("property list uchar int vertex_indices\n");
    h.push_str("end_header\n");
    h
}

fn check_ply(mesh: &Mesh) -> Result<(), MeshIoError> {
    check_mesh(F, mesh)?;
    if mesh.positions.len() > i32::MAX as usize + 1 {
        return Err(MeshIoError::unrepresentable(
            F,
            format!(
                "{} vertices do not fit 'int' vertex indices",
                mesh.positions.len()
            ),
        ));
    }
    Ok(())
}

/// Writes `mesh` as binary little-endian PLY.
pub fn write_ply<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    check_ply(mesh)?;
    let normals = has_normals(mesh);
    let mut out = Chunked::new(w);
    out.buf
        .extend_from_slice(header(mesh, "binary_little_endian").as_bytes());
    out.records(mesh.positions.len(), |b, i| {
        push_vec3(b, mesh.positions[i]);
        if normals {
            push_vec3(b, mesh.normals[i]);
        }
    })?;
    out.records(mesh.triangles.len(), |b, t| {
        b.push(3);
        for &i in &mesh.triangles[t] {
            // In range of i32 by check_ply.
            b.extend_from_slice(&(i as i32).to_le_bytes());
        }
    })?;
    out.finish()
}

/// Writes `mesh` as ASCII PLY (same properties as [`write_ply`]).
pub fn write_ply_ascii<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    check_ply(mesh)?;
    let normals = has_normals(mesh);
    let mut out = Chunked::new(w);
    out.buf.extend_from_slice(header(mesh, "ascii").as_bytes());
    out.records(mesh.positions.len(), |b, i| {
        let n = if normals { &mesh.normals[i][..] } else { &[] };
        for (c, &x) in mesh.positions[i].iter().chain(n).enumerate() {
            if c > 0 {
                b.push(b' ');
            }
            put_f32(b, x);
        }
        b.push(b'\n');
    })?;
    out.records(mesh.triangles.len(), |b, t| {
        b.push(b'3');
        for &i in &mesh.triangles[t] {
            b.push(b' ');
            put_u64(b, u64::from(i));
        }
        b.push(b'\n');
    })?;
    out.finish()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }

    fn is_int(self) -> bool {
        !matches!(self, Ty::F32 | Ty::F64)
    }
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Scalar(Ty),
    List { count: Ty, item: Ty },
}

#[derive(Debug)]
struct Prop {
    name: String,
    kind: Kind,
}

#[derive(Debug)]
struct Elem {
    name: String,
    count: u64,
    props: Vec<Prop>,
}

impl Elem {
    /// Smallest possible binary row size (lists empty).
    fn min_binary_row(&self) -> u64 {
        self.props
            .iter()
            .map(|p| match p.kind {
                Kind::Scalar(t) => t.size() as u64,
                Kind::List { count, .. } => count.size() as u64,
            })
            .sum()
    }

    /// Row size when every property is a scalar.
    fn fixed_row(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| match p.kind {
                Kind::Scalar(t) => Some(t.size()),
                Kind::List { .. } => None,
            })
            .sum()
    }

    fn scalar(&self, name: &str) -> Option<usize> {
        self.props
            .iter()
            .position(|p| p.name == name && matches!(p.kind, Kind::Scalar(_)))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Elem>,
    body_start: usize,
}

fn parse_header(data: &[u8]) -> Result<Header, MeshIoError> {
    if !(data.starts_with(b"ply\n") || data.starts_with(b"ply\r\n")) {
        return Err(MeshIoError::parse(
            F,
            "not a PLY file (no 'ply' magic line)",
        ));
    }
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut encoding = None;
    let mut elements: Vec<Elem> = Vec::new();
    loop {
        let Some(rel) = data[pos..].iter().position(|&b| b == b'\n') else {
            return Err(MeshIoError::parse(
                F,
                format!("header ends after line {line_no} without 'end_header'"),
            ));
        };
        let raw = &data[pos..pos + rel];
        pos += rel + 1;
        line_no += 1;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let err = |m: String| MeshIoError::parse(F, format!("header line {line_no}: {m}"));
        let text = std::str::from_utf8(raw).map_err(|_| err("not valid text".into()))?;
        if line_no == 1 {
            continue; // the magic, checked above
        }
        let toks: Vec<&str> = text.split_ascii_whitespace().collect();
        match toks.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                if toks.len() != 3 {
                    return Err(err(format!(
                        "expected 'format <encoding> 1.0', got '{}'",
                        show(text.as_bytes())
                    )));
                }
                encoding = Some(match toks[1] {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    other => return Err(err(format!("unknown encoding '{other}'"))),
                });
                if toks[2] != "1.0" && toks[2] != "1" {
                    return Err(err(format!("unsupported version '{}'", toks[2])));
                }
            }
            Some("element") => {
                if toks.len() != 3 {
                    return Err(err(format!(
                        "expected 'element <name> <count>', got '{}'",
                        show(text.as_bytes())
                    )));
                }
                let count: u64 = toks[2]
                    .parse()
                    .map_err(|_| err(format!("invalid element count '{}'", toks[2])))?;
                if elements.iter().any(|e| e.name == toks[1]) {
                    return Err(err(format!("element '{}' declared twice", toks[1])));
                }
                elements.push(Elem {
                    name: toks[1].to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            Some("property") => {
                let Some(elem) = elements.last_mut() else {
                    return Err(err("property before any element".into()));
                };
                let ty = |s: &str| {
                    Ty::parse(s).ok_or_else(|| err(format!("unknown property type '{s}'")))
                };
                let prop = if toks.get(1) == Some(&"list") {
                    if toks.len() != 5 {
                        return Err(err(format!(
                            "expected 'property list <count type> <item type> <name>', got '{}'",
                            show(text.as_bytes())
                        )));
                    }
                    let count = ty(toks[2])?;
                    let item = ty(toks[3])?;
                    if !count.is_int() {
                        return Err(err(format!(
                            "list count type '{}' is not an integer type",
                            toks[2]
                        )));
                    }
                    Prop {
                        name: toks[4].to_string(),
                        kind: Kind::List { count, item },
                    }
                } else {
                    if toks.len() != 3 {
                        return Err(err(format!(
                            "expected 'property <type> <name>', got '{}'",
                            show(text.as_bytes())
                        )));
                    }
                    Prop {
                        name: toks[2].to_string(),
                        kind: Kind::Scalar(ty(toks[1])?),
                    }
                };
                elem.props.push(prop);
            }
            Some("end_header") => break,
            Some(other) => {
                return Err(err(format!("unknown keyword '{}'", show(other.as_bytes()))));
            }
        }
    }
    let encoding = encoding.ok_or_else(|| MeshIoError::parse(F, "header has no 'format' line"))?;
    Ok(Header {
        encoding,
        elements,
        body_start: pos,
    })
}

/// A value read from the body.
#[derive(Clone, Copy)]
enum Num {
    Int(i64),
    Float(f64),
}

/// Why a row could not be read.
enum RowErr {
    Eof,
    Bad(String),
}

type RowResult<T> = Result<T, RowErr>;

struct Body<'a> {
    data: &'a [u8],
    pos: usize,
    encoding: Encoding,
}

impl<'a> Body<'a> {
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn take(&mut self, n: usize) -> RowResult<&'a [u8]> {
        if self.remaining() < n {
            return Err(RowErr::Eof);
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn token(&mut self) -> RowResult<&'a [u8]> {
        let d = self.data;
        while self.pos < d.len() && d[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < d.len() && !d[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            Err(RowErr::Eof)
        } else {
            Ok(&d[start..self.pos])
        }
    }

    fn read(&mut self, ty: Ty) -> RowResult<Num> {
        if self.encoding == Encoding::Ascii {
            let tok = self.token()?;
            let text = std::str::from_utf8(tok).ok();
            if ty.is_int() {
                if let Some(i) = text.and_then(|t| t.parse::<i64>().ok()) {
                    return Ok(Num::Int(i));
                }
                // Tolerate integral values written as floats ("3.0").
                if let Some(f) = text.and_then(|t| t.parse::<f64>().ok()) {
                    if f.fract() == 0.0 && f.abs() < 9.0e15 {
                        return Ok(Num::Int(f as i64));
                    }
                }
            } else if let Some(f) = text.and_then(|t| t.parse::<f64>().ok()) {
                return Ok(Num::Float(f));
            }
            return Err(RowErr::Bad(format!("invalid number '{}'", show(tok))));
        }
        let b = self.take(ty.size())?;
        let big = self.encoding == Encoding::Big;
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(b);
                if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }
            }};
        }
        Ok(match ty {
            Ty::I8 => Num::Int(i64::from(get!(i8, 1))),
            Ty::U8 => Num::Int(i64::from(get!(u8, 1))),
            Ty::I16 => Num::Int(i64::from(get!(i16, 2))),
            Ty::U16 => Num::Int(i64::from(get!(u16, 2))),
            Ty::I32 => Num::Int(i64::from(get!(i32, 4))),
            Ty::U32 => Num::Int(i64::from(get!(u32, 4))),
            Ty::F32 => Num::Float(f64::from(get!(f32, 4))),
            Ty::F64 => Num::Float(get!(f64, 8)),
        })
    }

    fn read_f64(&mut self, ty: Ty) -> RowResult<f64> {
        Ok(match self.read(ty)? {
            Num::Int(i) => i as f64,
            Num::Float(f) => f,
        })
    }

    /// Reads an integer-typed value (the header guarantees `ty` is an integer type where
    /// this is used; a float that sneaks in is rejected).
    fn read_int(&mut self, ty: Ty) -> RowResult<i64> {
        match self.read(ty)? {
            Num::Int(i) => Ok(i),
            Num::Float(f) => Err(RowErr::Bad(format!("expected an integer, got {f}"))),
        }
    }

    fn read_count(&mut self, ty: Ty) -> RowResult<u64> {
        let n = self.read_int(ty)?;
        u64::try_from(n).map_err(|_| RowErr::Bad(format!("negative list length {n}")))
    }

    fn skip_prop(&mut self, kind: Kind) -> RowResult<()> {
        match kind {
            Kind::Scalar(t) => {
                self.read(t)?;
            }
            Kind::List { count, item } => {
                let n = self.read_count(count)?;
                if self.encoding == Encoding::Ascii {
                    for _ in 0..n {
                        self.read(item)?;
                    }
                } else {
                    let bytes = n
                        .checked_mul(item.size() as u64)
                        .and_then(|b| usize::try_from(b).ok())
                        .ok_or(RowErr::Eof)?;
                    self.take(bytes)?;
                }
            }
        }
        Ok(())
    }

    /// Checks that `elem.count` rows can possibly fit in the remaining data.
    fn check_fits(&self, elem: &Elem) -> Result<(), MeshIoError> {
        let rem = self.remaining() as u64;
        let (need, unit) = if self.encoding == Encoding::Ascii {
            // Every value is at least one character followed by a separator.
            let values = elem.count.checked_mul(elem.props.len() as u64);
            (
                values
                    .and_then(|v| v.checked_mul(2))
                    .map(|b| b.saturating_sub(1)),
                "bytes of text",
            )
        } else {
            (elem.count.checked_mul(elem.min_binary_row()), "bytes")
        };
        match need {
            Some(need) if need <= rem => Ok(()),
            _ => Err(MeshIoError::parse(
                F,
                format!(
                    "element '{}' declares {} rows but only {rem} bytes of data remain (needs at least {} {unit})",
                    elem.name,
                    elem.count,
                    need.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string())
                ),
            )),
        }
    }
}

fn row_error(elem: &Elem, row: u64, e: RowErr) -> MeshIoError {
    match e {
        RowErr::Eof => {
            MeshIoError::parse(F, format!("{} {row}: unexpected end of data", elem.name))
        }
        RowErr::Bad(m) => MeshIoError::parse(F, format!("{} {row}: {m}", elem.name)),
    }
}

/// Reads a PLY mesh (ASCII, binary little- or big-endian). Polygons are fanned into
/// triangles; faces with fewer than three vertices are skipped. Normals are read when the
/// vertex element has `nx`, `ny` and `nz`.
pub fn read_ply<R: Read>(r: R) -> Result<Mesh, MeshIoError> {
    let data = read_all(r)?;
    let header = parse_header(&data)?;
    let vertex_count = header
        .elements
        .iter()
        .find(|e| e.name == "vertex")
        .map_or(0, |e| e.count);
    let mut body = Body {
        data: &data,
        pos: header.body_start,
        encoding: header.encoding,
    };
    let mut mesh = Mesh::new();
    for elem in &header.elements {
        if elem.props.is_empty() || elem.count == 0 {
            continue;
        }
        body.check_fits(elem)?;
        // `check_fits` bounds count by the data length, so it fits in usize.
        let count = usize::try_from(elem.count).unwrap_or(usize::MAX);
        match elem.name.as_str() {
            "vertex" => read_vertices(&mut body, elem, count, &mut mesh)?,
            "face" => read_faces(&mut body, elem, count, vertex_count, &mut mesh)?,
            _ => skip_element(&mut body, elem)?,
        }
    }
    Ok(mesh)
}

fn skip_element(body: &mut Body<'_>, elem: &Elem) -> Result<(), MeshIoError> {
    if body.encoding != Encoding::Ascii {
        if let Some(row) = elem.fixed_row() {
            // check_fits has verified count * row <= remaining.
            let bytes = (elem.count as usize).saturating_mul(row);
            return body
                .take(bytes)
                .map(|_| ())
                .map_err(|e| row_error(elem, 0, e));
        }
    }
    for row in 0..elem.count {
        for p in &elem.props {
            body.skip_prop(p.kind)
                .map_err(|e| row_error(elem, row, e))?;
        }
    }
    Ok(())
}

fn read_vertices(
    body: &mut Body<'_>,
    elem: &Elem,
    count: usize,
    mesh: &mut Mesh,
) -> Result<(), MeshIoError> {
    let (Some(x), Some(y), Some(z)) = (elem.scalar("x"), elem.scalar("y"), elem.scalar("z")) else {
        return Err(MeshIoError::parse(
            F,
            "vertex element lacks scalar x, y and z properties",
        ));
    };
    let normal = match (elem.scalar("nx"), elem.scalar("ny"), elem.scalar("nz")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let mut slot = vec![usize::MAX; elem.props.len()];
    for (k, &i) in [x, y, z].iter().enumerate() {
        slot[i] = k;
    }
    if let Some(n) = normal {
        for (k, &i) in n.iter().enumerate() {
            slot[i] = 3 + k;
        }
    }
    mesh.positions = Vec::with_capacity(count);
    if normal.is_some() {
        mesh.normals = Vec::with_capacity(count);
    }
    let mut v = [0.0f32; 6];
    for row in 0..count {
        for (pi, p) in elem.props.iter().enumerate() {
            let res = match p.kind {
                Kind::Scalar(t) if slot[pi] != usize::MAX => {
                    body.read_f64(t).map(|val| v[slot[pi]] = val as f32)
                }
                kind => body.skip_prop(kind),
            };
            res.map_err(|e| row_error(elem, row as u64, e))?;
        }
        mesh.positions.push([v[0], v[1], v[2]]);
        if normal.is_some() {
            mesh.normals.push([v[3], v[4], v[5]]);
        }
    }
    Ok(())
}

fn read_faces(
    body: &mut Body<'_>,
    elem: &Elem,
    count: usize,
    vertex_count: u64,
    mesh: &mut Mesh,
) -> Result<(), MeshIoError> {
    let list = elem
        .props
        .iter()
        .position(|p| p.name == "vertex_indices" || p.name == "vertex_index");
    let Some(list) = list else {
        return Err(MeshIoError::parse(
            F,
            "face element has no 'vertex_indices' property",
        ));
    };
    let Kind::List { count: cty, item } = elem.props[list].kind else {
        return Err(MeshIoError::parse(
            F,
            format!("face property '{}' is not a list", elem.props[list].name),
        ));
    };
    if !item.is_int() {
        return Err(MeshIoError::parse(
            F,
            format!(
                "face property '{}' has non-integer items",
                elem.props[list].name
            ),
        ));
    }
    // A row that yields a triangle holds at least a count and three indices.
    let min_tri_row = if body.encoding == Encoding::Ascii {
        8
    } else {
        cty.size() + 3 * item.size()
    };
    mesh.triangles
        .reserve(count.min(body.remaining() / min_tri_row));
    for row in 0..count {
        let rerr = |e| row_error(elem, row as u64, e);
        for (pi, p) in elem.props.iter().enumerate() {
            if pi != list {
                body.skip_prop(p.kind).map_err(rerr)?;
                continue;
            }
            let n = body.read_count(cty).map_err(rerr)?;
            let (mut first, mut prev) = (0u32, 0u32);
            for k in 0..n {
                let i = body.read_int(item).map_err(rerr)?;
                let idx = u32::try_from(i)
                    .ok()
                    .filter(|&i| u64::from(i) < vertex_count)
                    .ok_or_else(|| {
                        MeshIoError::parse(
                            F,
                            format!(
                                "face {row}: vertex index {i} out of range ({vertex_count} vertices)"
                            ),
                        )
                    })?;
                match k {
                    0 => first = idx,
                    1 => {}
                    _ => mesh.triangles.push([first, prev, idx]),
                }
                prev = idx;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, sphere};
    use crate::mesh::{face_normals_into, validate};

    fn roundtrip(m: &Mesh) -> Mesh {
        let mut buf = Vec::new();
        write_ply(&mut buf, m).unwrap();
        read_ply(&buf[..]).unwrap()
    }

    #[test]
    fn binary_roundtrip_with_and_without_normals() {
        let m = cube();
        assert_eq!(roundtrip(&m), m);
        let mut s = sphere(2, 1.0);
        face_normals_into(&mut s);
        let back = roundtrip(&s);
        assert_eq!(back, s);
        assert!(validate(&back).is_closed_manifold());
    }

    #[test]
    fn ascii_roundtrip() {
        let mut s = sphere(2, 1.0);
        face_normals_into(&mut s);
        super::super::mesh_common::put_odd_values(&mut s.positions);
        super::super::mesh_common::put_odd_values(&mut s.normals[3..]);
        let mut buf = Vec::new();
        write_ply_ascii(&mut buf, &s).unwrap();
        assert_eq!(read_ply(&buf[..]).unwrap(), s);
    }

    #[test]
    fn deterministic() {
        let m = sphere(1, 1.0);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        write_ply(&mut a, &m).unwrap();
        write_ply(&mut b, &m).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn big_endian_doubles_quads_and_extra_properties() {
        let mut data = Vec::new();
        data.extend_from_slice(
            b"ply\r\nformat binary_big_endian 1.0\r\ncomment test\r\nelement vertex 4\r\n\
property double x\r\nproperty double y\r\nproperty double z\r\nproperty uchar red\r\n\
property list uchar float junk\r\n\
element face 1\r\nproperty uchar flags\r\nproperty list ushort uint vertex_index\r\n\
element edge 1\r\nproperty int v1\r\nproperty int v2\r\nend_header\r\n",
        );
        let pts = [
            [0.0f64, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        for (i, p) in pts.iter().enumerate() {
            for x in p {
                data.extend_from_slice(&x.to_be_bytes());
            }
            data.push(200);
            data.push(i as u8); // junk list of i floats
            for _ in 0..i {
                data.extend_from_slice(&1.5f32.to_be_bytes());
            }
        }
        data.push(7);
        data.extend_from_slice(&4u16.to_be_bytes());
        for i in [0u32, 1, 2, 3] {
            data.extend_from_slice(&i.to_be_bytes());
        }
        data.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 2]);
        let m = read_ply(&data[..]).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.positions[2], [1.0, 1.0, 0.0]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert!(m.normals.is_empty());
        // Truncating the trailing edge element is an error.
        assert!(read_ply(&data[..data.len() - 1]).is_err());
    }

    #[test]
    fn ascii_with_normals_and_polygons() {
        let text = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n\
property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
element face 2\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 0 0 1\n1 0 0 0 0 1\n1 1 0 0 0 1\n0 1 0 0 0 1\n0.5 2 0 0 0 1\n\
5 0 1 2 4 3\n2 0 1\n";
        let m = read_ply(text.as_bytes()).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 4], [0, 4, 3]]);
        assert_eq!(m.normals.len(), 5);
        assert_eq!(m.positions[4], [0.5, 2.0, 0.0]);
    }

    #[test]
    fn header_errors_are_descriptive() {
        let text = "ply\nformat ascii 1.0\nproperty int128 x\nend_header\n";
        let e = read_ply(text.as_bytes()).unwrap_err().to_string();
        assert_eq!(e, "PLY: header line 3: property before any element");
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty int128 x\nend_header\n";
        let e = read_ply(text.as_bytes()).unwrap_err().to_string();
        assert_eq!(e, "PLY: header line 4: unknown property type 'int128'");
        assert!(read_ply(&b"plx\n"[..]).is_err());
        assert!(read_ply(&b"ply\nformat ascii 1.0\n"[..]).is_err());
        assert!(read_ply(&b""[..]).is_err());
    }

    #[test]
    fn huge_counts_are_rejected_before_allocating() {
        for enc in ["ascii", "binary_little_endian", "binary_big_endian"] {
            let text = format!(
                "ply\nformat {enc} 1.0\nelement vertex 4000000000\nproperty float x\n\
property float y\nproperty float z\nend_header\n0 0 0\n"
            );
            let e = read_ply(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains("declares 4000000000 rows"), "{e}");
            let text = format!(
                "ply\nformat {enc} 1.0\nelement face 18446744073709551615\n\
property list uint int vertex_indices\nend_header\n"
            );
            assert!(read_ply(text.as_bytes()).is_err());
        }
        // A list length of 4 billion in one face.
        let mut data = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
property float x\nproperty float y\nproperty float z\nelement face 1\n\
property list uint int vertex_indices\nend_header\n"
            .to_vec();
        data.extend_from_slice(&[0u8; 36]);
        data.extend_from_slice(&u32::MAX.to_le_bytes());
        data.extend_from_slice(&[0u8; 12]);
        let e = read_ply(&data[..]).unwrap_err().to_string();
        assert!(e.contains("face 0: unexpected end of data"), "{e}");
    }

    #[test]
    fn bad_indices_and_garbage() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n";
        let e = read_ply(text.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("out of range"), "{e}");
        let text = text.replace("3 0 1 3", "3 0 1 x");
        let e = read_ply(text.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("invalid number 'x'"), "{e}");
        let text = text.replace("3 0 1 x", "3 0 -1 2");
        assert!(read_ply(text.as_bytes()).is_err());
    }

    #[test]
    fn truncated_and_garbled_binary() {
        let mut s = sphere(1, 1.0);
        face_normals_into(&mut s);
        let mut buf = Vec::new();
        write_ply(&mut buf, &s).unwrap();
        for cut in [0, 10, 50, buf.len() / 2, buf.len() - 1] {
            assert!(read_ply(&buf[..cut]).is_err(), "cut at {cut}");
        }
        // Flip bytes all over the body: never panics.
        let start = buf.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        for k in (start..buf.len()).step_by(7) {
            let mut g = buf.clone();
            g[k] ^= 0xA5;
            let _ = read_ply(&g[..]);
        }
    }

    #[test]
    fn writer_rejects_inconsistent_meshes() {
        let mut m = cube();
        m.normals = vec![[0.0, 0.0, 1.0]; 3];
        assert!(write_ply(Vec::new(), &m).is_err());
        let mut m = cube();
        m.triangles.push([0, 1, 8]);
        let e = write_ply(Vec::new(), &m).unwrap_err().to_string();
        assert!(e.starts_with("PLY: cannot write mesh"), "{e}");
    }
}
