//! Binary glTF 2.0 (`.glb`) meshes.
//!
//! The writer puts one or several named meshes in one file: one buffer (the GLB binary
//! chunk), per mesh a `POSITION` accessor (with the `min`/`max` the specification
//! requires), a `NORMAL` accessor when the mesh has normals, `u32` indices, a material with
//! a base colour, a mesh and a node; one scene holds all the nodes.
//!
//! The reader accepts triangle primitives (mode 4) with a float `VEC3` `POSITION`, an
//! optional float `VEC3` `NORMAL`, and `u8`/`u16`/`u32` indices or none, stored in the GLB
//! binary chunk (interleaved or not). It instantiates the meshes of the default scene with
//! their node transforms (or every mesh once when there is no scene) and concatenates them
//! into one [`Mesh`]. Every offset and length is checked against the binary chunk.

use std::collections::BTreeMap;
use std::io::{Read, Write};

use glam::{Mat3, Mat4, Quat, Vec3};
use serde::Deserialize;
use serde_json::{Value, json};

use super::mesh_common::{Chunked, check_mesh, has_normals, le_u32, push_vec3, read_all};
use super::mesh_format::{MeshFormat, MeshIoError};
use crate::mesh::Mesh;

const F: MeshFormat = MeshFormat::Glb;
const MAGIC: u32 = 0x4654_6C67; // "glTF"
const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"
const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const FLOAT: u32 = 5126;
const TRIANGLES: u32 = 4;
const TRIANGLE_STRIP: u32 = 5;
const TRIANGLE_FAN: u32 = 6;

/// The indices of a triangle list from those of a primitive of `mode`: a list as it is (its
/// length a multiple of 3), a strip or a fan unrolled in the winding glTF specifies, with
/// the degenerate triangles that join strips left out.
fn triangle_list(mode: u32, idx: Vec<u32>) -> Result<Vec<u32>, String> {
    let n = idx.len();
    match mode {
        TRIANGLES => {
            if n % 3 != 0 {
                return Err(format!(
                    "{n} triangle indices, not a multiple of 3 (the last triangle is cut)"
                ));
            }
            Ok(idx)
        }
        _ => {
            if n > 0 && n < 3 {
                return Err(format!(
                    "a triangle {} of {n} indices",
                    if mode == TRIANGLE_STRIP {
                        "strip"
                    } else {
                        "fan"
                    }
                ));
            }
            let mut out = Vec::with_capacity(n.saturating_sub(2) * 3);
            for i in 0..n.saturating_sub(2) {
                let t = if mode == TRIANGLE_STRIP {
                    [idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]]
                } else {
                    [idx[i + 1], idx[i + 2], idx[0]]
                };
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    out.extend_from_slice(&t);
                }
            }
            Ok(out)
        }
    }
}

/// Base colour of the material [`write_glb`] gives its mesh (light grey, opaque).
pub const DEFAULT_COLOR: [f32; 4] = [0.8, 0.8, 0.8, 1.0];

/// Which axis of a glTF file is up.
///
/// glTF's specification makes +Y up (and units metres); blobby's scenes, like Blender's, are
/// +Z up. [`UpAxis::Y`], the default, converts: a point `(x, y, z)` of blobby's world is
/// written as `(x, z, -y)` (a rotation about the x axis, as Blender's glTF exporter does), and
/// read back by the inverse, `(x, y, z)` of the file becoming `(x, -z, y)`. Both only move
/// and negate components, so a round trip gives the same bits. [`UpAxis::Z`] writes
/// blobby's coordinates unchanged (viewers then show a z-up model on its back) and records
/// it in the file (`asset.extras.up = "z"`), so that the reader takes such a file unchanged.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// +Y up, as glTF specifies: z-up coordinates are rotated on write and back on read.
    #[default]
    Y,
    /// Coordinates as they are (+Z up), marked in the file.
    Z,
}

/// How glTF files are written and read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GlbOptions {
    /// The file's up axis (see [`UpAxis`]).
    pub up: UpAxis,
}

impl GlbOptions {
    /// Options with the given up axis.
    pub fn up(up: UpAxis) -> GlbOptions {
        GlbOptions { up }
    }
}

/// blobby's z-up world to a y-up file.
fn z_up_to_y_up(p: [f32; 3]) -> [f32; 3] {
    [p[0], p[2], -p[1]]
}

/// A y-up file to blobby's z-up world (the inverse of [`z_up_to_y_up`]).
fn y_up_to_z_up(p: [f32; 3]) -> [f32; 3] {
    [p[0], -p[2], p[1]]
}

/// Writes `mesh` as a binary glTF file with a single mesh named "blobby" coloured
/// [`DEFAULT_COLOR`], y-up ([`UpAxis`]).
pub fn write_glb<W: Write>(w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
    write_glb_multi(w, &[("blobby", mesh, DEFAULT_COLOR)])
}

/// A JSON number holding the shortest decimal that reads back as `x` (finite).
fn jf(x: f32) -> Value {
    x.to_string()
        .parse::<f64>()
        .ok()
        .and_then(serde_json::Number::from_f64)
        .map_or(Value::Null, Value::Number)
}

fn jv(v: &[f32]) -> Value {
    Value::Array(v.iter().map(|&x| jf(x)).collect())
}

/// Writes several meshes into one binary glTF file, each with its own name, node, mesh and
/// material of the given linear RGBA base colour (components clamped to `[0, 1]`; alpha
/// below 1 selects blending). Meshes without triangles become nodes without geometry.
/// Positions of meshes with triangles must be finite. The file is y-up ([`UpAxis`]).
pub fn write_glb_multi<W: Write>(
    w: W,
    meshes: &[(&str, &Mesh, [f32; 4])],
) -> Result<(), MeshIoError> {
    write_glb_parts(w, meshes, &GlbOptions::default())
}

/// [`write_glb_multi`] with a choice of up axis.
pub fn write_glb_parts<W: Write>(
    w: W,
    meshes: &[(&str, &Mesh, [f32; 4])],
    opts: &GlbOptions,
) -> Result<(), MeshIoError> {
    let to_file: fn([f32; 3]) -> [f32; 3] = match opts.up {
        UpAxis::Y => z_up_to_y_up,
        UpAxis::Z => |p| p,
    };
    for (name, m, color) in meshes {
        check_mesh(F, m)?;
        if u32::try_from(m.positions.len()).is_err() {
            return Err(MeshIoError::unrepresentable(
                F,
                format!(
                    "mesh '{name}' has {} vertices, more than u32 indices allow",
                    m.positions.len()
                ),
            ));
        }
        if !m.triangles.is_empty() && m.positions.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
            return Err(MeshIoError::unrepresentable(
                F,
                format!("mesh '{name}' has non-finite positions"),
            ));
        }
        if has_normals(m) && m.normals.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
            return Err(MeshIoError::unrepresentable(
                F,
                format!("mesh '{name}' has non-finite normals"),
            ));
        }
        if !color.iter().all(|c| c.is_finite()) {
            return Err(MeshIoError::unrepresentable(
                F,
                format!("mesh '{name}' has a non-finite colour {color:?}"),
            ));
        }
    }

    let mut offset: u64 = 0;
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut materials = Vec::new();
    let mut gl_meshes = Vec::new();
    let mut nodes = Vec::new();
    let mut view = |len: u64, target: u32, views: &mut Vec<Value>| -> usize {
        views.push(json!({
            "buffer": 0,
            "byteOffset": offset,
            "byteLength": len,
            "target": target,
        }));
        offset += len;
        views.len() - 1
    };
    for (name, m, color) in meshes {
        let mut node = serde_json::Map::new();
        node.insert("name".into(), json!(name));
        if !m.triangles.is_empty() {
            let n = m.positions.len() as u64;
            let mut min = [f32::INFINITY; 3];
            let mut max = [f32::NEG_INFINITY; 3];
            for p in &m.positions {
                let p = to_file(*p);
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
            let pv = view(12 * n, ARRAY_BUFFER, &mut views);
            accessors.push(json!({
                "bufferView": pv,
                "componentType": FLOAT,
                "count": n,
                "type": "VEC3",
                "min": jv(&min),
                "max": jv(&max),
            }));
            let mut attributes = serde_json::Map::new();
            attributes.insert("POSITION".into(), json!(accessors.len() - 1));
            if has_normals(m) {
                let nv = view(12 * n, ARRAY_BUFFER, &mut views);
                accessors.push(json!({
                    "bufferView": nv,
                    "componentType": FLOAT,
                    "count": n,
                    "type": "VEC3",
                }));
                attributes.insert("NORMAL".into(), json!(accessors.len() - 1));
            }
            let t = m.triangles.len() as u64;
            let iv = view(12 * t, ELEMENT_ARRAY_BUFFER, &mut views);
            accessors.push(json!({
                "bufferView": iv,
                "componentType": UNSIGNED_INT,
                "count": 3 * t,
                "type": "SCALAR",
            }));
            let indices = accessors.len() - 1;
            let c = color.map(|c| c.clamp(0.0, 1.0));
            let mut material = json!({
                "name": name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": jv(&c),
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.5,
                },
            });
            if c[3] < 1.0 {
                material["alphaMode"] = json!("BLEND");
            }
            materials.push(material);
            gl_meshes.push(json!({
                "name": name,
                "primitives": [{
                    "attributes": attributes,
                    "indices": indices,
                    "material": materials.len() - 1,
                    "mode": TRIANGLES,
                }],
            }));
            node.insert("mesh".into(), json!(gl_meshes.len() - 1));
        }
        nodes.push(Value::Object(node));
    }
    let bin_len = offset;

    let mut root = serde_json::Map::new();
    let mut asset = json!({"version": "2.0", "generator": "blobby"});
    if opts.up == UpAxis::Z {
        asset["extras"] = json!({"up": "z"});
    }
    root.insert("asset".into(), asset);
    root.insert("scene".into(), json!(0));
    let scene = if nodes.is_empty() {
        json!({})
    } else {
        json!({ "nodes": (0..nodes.len()).collect::<Vec<_>>() })
    };
    root.insert("scenes".into(), json!([scene]));
    // glTF arrays, when present, must not be empty.
    for (key, list) in [
        ("nodes", nodes),
        ("meshes", gl_meshes),
        ("materials", materials),
        ("accessors", accessors),
        ("bufferViews", views),
    ] {
        if !list.is_empty() {
            root.insert(key.into(), Value::Array(list));
        }
    }
    if bin_len > 0 {
        root.insert("buffers".into(), json!([{ "byteLength": bin_len }]));
    }
    let mut json_bytes = serde_json::to_vec(&Value::Object(root))
        .map_err(|e| MeshIoError::unrepresentable(F, format!("JSON: {e}")))?;
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let bin_padded = bin_len.div_ceil(4) * 4; // always a multiple of 4 already
    let total = 12 + 8 + json_bytes.len() as u64 + if bin_len > 0 { 8 + bin_padded } else { 0 };
    let total = u32::try_from(total).map_err(|_| {
        MeshIoError::unrepresentable(F, format!("{total} bytes exceed the 4 GiB GLB limit"))
    })?;

    let mut out = Chunked::new(w);
    out.buf.extend_from_slice(&MAGIC.to_le_bytes());
    out.buf.extend_from_slice(&2u32.to_le_bytes());
    out.buf.extend_from_slice(&total.to_le_bytes());
    out.buf
        .extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.buf.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.buf.extend_from_slice(&json_bytes);
    out.maybe_flush()?;
    if bin_len > 0 {
        out.buf
            .extend_from_slice(&(bin_padded as u32).to_le_bytes());
        out.buf.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        for (_, m, _) in meshes {
            if m.triangles.is_empty() {
                continue;
            }
            for p in &m.positions {
                push_vec3(&mut out.buf, to_file(*p));
                out.maybe_flush()?;
            }
            if has_normals(m) {
                for n in &m.normals {
                    push_vec3(&mut out.buf, to_file(*n));
                    out.maybe_flush()?;
                }
            }
            for t in &m.triangles {
                for i in t {
                    out.buf.extend_from_slice(&i.to_le_bytes());
                }
                out.maybe_flush()?;
            }
        }
        for _ in bin_len..bin_padded {
            out.buf.push(0);
        }
    }
    out.finish()
}

// ---------------------------------------------------------------------------------------
// Reader

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Root {
    asset: Asset,
    #[serde(default)]
    accessors: Vec<Accessor>,
    #[serde(default)]
    buffer_views: Vec<BufferView>,
    #[serde(default)]
    buffers: Vec<Buffer>,
    #[serde(default)]
    meshes: Vec<GlMesh>,
    #[serde(default)]
    nodes: Vec<Node>,
    #[serde(default)]
    scenes: Vec<Scene>,
    scene: Option<usize>,
}

#[derive(Deserialize)]
struct Asset {
    version: String,
    #[serde(default)]
    extras: Option<Value>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Accessor {
    buffer_view: Option<usize>,
    #[serde(default)]
    byte_offset: u64,
    component_type: u32,
    count: u64,
    #[serde(rename = "type")]
    kind: String,
    sparse: Option<Value>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct BufferView {
    buffer: usize,
    #[serde(default)]
    byte_offset: u64,
    byte_length: u64,
    byte_stride: Option<u64>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Buffer {
    byte_length: u64,
    uri: Option<String>,
}

#[derive(Deserialize)]
struct GlMesh {
    primitives: Vec<Primitive>,
}

fn default_mode() -> u32 {
    TRIANGLES
}

#[derive(Deserialize)]
struct Primitive {
    attributes: BTreeMap<String, usize>,
    indices: Option<usize>,
    #[serde(default = "default_mode")]
    mode: u32,
}

#[derive(Deserialize)]
struct Node {
    #[serde(default)]
    children: Vec<usize>,
    mesh: Option<usize>,
    matrix: Option<[f32; 16]>,
    translation: Option<[f32; 3]>,
    rotation: Option<[f32; 4]>,
    scale: Option<[f32; 3]>,
}

#[derive(Deserialize)]
struct Scene {
    #[serde(default)]
    nodes: Vec<usize>,
}

fn perr(m: impl Into<String>) -> MeshIoError {
    MeshIoError::parse(F, m)
}

/// The byte layout of one accessor inside the binary chunk.
struct Layout<'a> {
    data: &'a [u8],
    stride: usize,
    count: usize,
}

impl Layout<'_> {
    fn element(&self, i: usize) -> &[u8] {
        &self.data[i * self.stride..]
    }
}

fn layout<'a>(
    root: &Root,
    bin: &'a [u8],
    idx: usize,
    what: &str,
) -> Result<(Layout<'a>, u32, usize), MeshIoError> {
    let acc = root
        .accessors
        .get(idx)
        .ok_or_else(|| perr(format!("{what} refers to missing accessor {idx}")))?;
    if acc.sparse.is_some() {
        return Err(perr(format!(
            "accessor {idx} ({what}) is sparse, which is not supported"
        )));
    }
    let bv = acc
        .buffer_view
        .ok_or_else(|| perr(format!("accessor {idx} ({what}) has no bufferView")))?;
    let view = root.buffer_views.get(bv).ok_or_else(|| {
        perr(format!(
            "accessor {idx} ({what}) refers to missing bufferView {bv}"
        ))
    })?;
    let buffer = root.buffers.get(view.buffer).ok_or_else(|| {
        perr(format!(
            "bufferView {bv} refers to missing buffer {}",
            view.buffer
        ))
    })?;
    if view.buffer != 0 || buffer.uri.is_some() {
        return Err(perr(format!(
            "bufferView {bv} uses buffer {} which is not the GLB binary chunk (external buffers are not supported)",
            view.buffer
        )));
    }
    if buffer.byte_length > bin.len() as u64 {
        return Err(perr(format!(
            "buffer 0 declares {} bytes but the binary chunk has {}",
            buffer.byte_length,
            bin.len()
        )));
    }
    let comp = match acc.component_type {
        5120 | 5121 => 1,
        5122 | 5123 => 2,
        5125 | 5126 => 4,
        t => {
            return Err(perr(format!(
                "accessor {idx} ({what}) has unknown componentType {t}"
            )));
        }
    };
    let ncomp = match acc.kind.as_str() {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" => 4,
        "MAT2" => 4,
        "MAT3" => 9,
        "MAT4" => 16,
        t => {
            return Err(perr(format!(
                "accessor {idx} ({what}) has unknown type '{t}'"
            )));
        }
    };
    let elem: u64 = comp * ncomp;
    let stride = view.byte_stride.unwrap_or(elem);
    if stride < elem {
        return Err(perr(format!(
            "bufferView {bv} has byteStride {stride}, smaller than the {elem}-byte elements of accessor {idx}"
        )));
    }
    let view_end = view
        .byte_offset
        .checked_add(view.byte_length)
        .filter(|&e| e <= buffer.byte_length)
        .ok_or_else(|| {
            perr(format!(
                "bufferView {bv} (offset {}, length {}) extends past the {}-byte buffer",
                view.byte_offset, view.byte_length, buffer.byte_length
            ))
        })?;
    let need = if acc.count == 0 {
        Some(acc.byte_offset)
    } else {
        (acc.count - 1)
            .checked_mul(stride)
            .and_then(|x| x.checked_add(elem))
            .and_then(|x| x.checked_add(acc.byte_offset))
    };
    match need {
        Some(n) if n <= view.byte_length => {}
        _ => {
            return Err(perr(format!(
                "accessor {idx} ({what}): {} elements of {elem} bytes (stride {stride}) at offset {} do not fit bufferView {bv} of {} bytes",
                acc.count, acc.byte_offset, view.byte_length
            )));
        }
    }
    // All fit in the chunk, hence in usize.
    let start = (view.byte_offset + acc.byte_offset) as usize;
    let data = &bin[start..view_end as usize];
    let lay = Layout {
        data,
        stride: stride as usize,
        count: acc.count as usize,
    };
    Ok((lay, acc.component_type, ncomp as usize))
}

fn read_vec3(
    root: &Root,
    bin: &[u8],
    idx: usize,
    what: &str,
) -> Result<Vec<[f32; 3]>, MeshIoError> {
    let (lay, ty, ncomp) = layout(root, bin, idx, what)?;
    if ty != FLOAT || ncomp != 3 {
        return Err(perr(format!(
            "{what} accessor {idx} must be float VEC3 (componentType {FLOAT})"
        )));
    }
    let mut out = Vec::with_capacity(lay.count);
    for i in 0..lay.count {
        let e = lay.element(i);
        let f = |k: usize| {
            let mut b = [0u8; 4];
            b.copy_from_slice(&e[4 * k..4 * k + 4]);
            f32::from_le_bytes(b)
        };
        out.push([f(0), f(1), f(2)]);
    }
    Ok(out)
}

fn read_indices(root: &Root, bin: &[u8], idx: usize) -> Result<Vec<u32>, MeshIoError> {
    let (lay, ty, ncomp) = layout(root, bin, idx, "indices")?;
    if ncomp != 1 || !matches!(ty, UNSIGNED_BYTE | UNSIGNED_SHORT | UNSIGNED_INT) {
        return Err(perr(format!(
            "indices accessor {idx} must be an unsigned byte, short or int SCALAR"
        )));
    }
    let mut out = Vec::with_capacity(lay.count);
    for i in 0..lay.count {
        let e = lay.element(i);
        out.push(match ty {
            UNSIGNED_BYTE => u32::from(e[0]),
            UNSIGNED_SHORT => u32::from(u16::from_le_bytes([e[0], e[1]])),
            _ => le_u32(e, 0),
        });
    }
    Ok(out)
}

fn node_matrix(i: usize, n: &Node) -> Result<Mat4, MeshIoError> {
    let m = if let Some(m) = n.matrix {
        Mat4::from_cols_array(&m)
    } else {
        let t = Vec3::from(n.translation.unwrap_or([0.0; 3]));
        let s = Vec3::from(n.scale.unwrap_or([1.0; 3]));
        let r = n.rotation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
        let q = Quat::from_xyzw(r[0], r[1], r[2], r[3]);
        let q = if q.length_squared() > 0.0 {
            q.normalize()
        } else {
            Quat::IDENTITY
        };
        Mat4::from_scale_rotation_translation(s, q, t)
    };
    if !m.is_finite() {
        return Err(perr(format!("node {i} has a non-finite transform")));
    }
    Ok(m)
}

/// Parses the GLB container: returns the JSON and (possibly empty) binary chunks.
fn split_chunks(data: &[u8]) -> Result<(&[u8], &[u8]), MeshIoError> {
    if data.len() < 12 {
        return Err(perr(format!(
            "file is {} bytes, shorter than the 12-byte GLB header",
            data.len()
        )));
    }
    if le_u32(data, 0) != MAGIC {
        return Err(perr("not a binary glTF file (no 'glTF' magic)"));
    }
    let version = le_u32(data, 4);
    if version != 2 {
        return Err(perr(format!("unsupported GLB container version {version}")));
    }
    let length = le_u32(data, 8) as usize;
    if length > data.len() || length < 12 {
        return Err(perr(format!(
            "header declares {length} bytes but the file has {}",
            data.len()
        )));
    }
    let data = &data[..length];
    let mut pos = 12;
    let mut json = None;
    let mut bin: &[u8] = &[];
    let mut index = 0;
    while pos < data.len() {
        if data.len() - pos < 8 {
            return Err(perr(format!("truncated chunk header at byte {pos}")));
        }
        let len = le_u32(data, pos) as usize;
        let ty = le_u32(data, pos + 4);
        pos += 8;
        if len > data.len() - pos {
            return Err(perr(format!(
                "chunk {index} declares {len} bytes but only {} remain",
                data.len() - pos
            )));
        }
        let body = &data[pos..pos + len];
        pos += len;
        match (index, ty) {
            (0, CHUNK_JSON) => json = Some(body),
            (0, _) => return Err(perr("the first chunk is not JSON")),
            (1, CHUNK_BIN) => bin = body,
            _ => {} // unknown chunks are skipped
        }
        index += 1;
    }
    let json = json.ok_or_else(|| perr("no JSON chunk"))?;
    Ok((json, bin))
}

/// Reads a binary glTF file into one mesh (see the module documentation), in blobby's
/// z-up world: a y-up file (the glTF standard) is rotated back ([`UpAxis`]).
pub fn read_glb<R: Read>(r: R) -> Result<Mesh, MeshIoError> {
    read_glb_with(r, &GlbOptions::default())
}

/// [`read_glb`] with a choice of up axis: with [`UpAxis::Y`] a file is rotated from y-up to
/// z-up unless it says it is z-up (`asset.extras.up = "z"`, as blobby writes with
/// [`UpAxis::Z`]); with [`UpAxis::Z`] coordinates are taken as they are.
pub fn read_glb_with<R: Read>(r: R, opts: &GlbOptions) -> Result<Mesh, MeshIoError> {
    let data = read_all(r)?;
    let (json, bin) = split_chunks(&data)?;
    let json = json
        .iter()
        .rposition(|&b| b != b' ' && b != 0)
        .map_or(&json[..0], |e| &json[..=e]);
    let root: Root = serde_json::from_slice(json).map_err(|e| perr(format!("JSON chunk: {e}")))?;
    if !root.asset.version.starts_with("2.") {
        return Err(perr(format!(
            "unsupported glTF version '{}'",
            root.asset.version
        )));
    }

    // Mesh instances with their world transforms.
    let mut instances: Vec<(usize, Mat4)> = Vec::new();
    if root.scenes.is_empty() {
        instances.extend((0..root.meshes.len()).map(|m| (m, Mat4::IDENTITY)));
    } else {
        let si = root.scene.unwrap_or(0);
        let scene = root
            .scenes
            .get(si)
            .ok_or_else(|| perr(format!("default scene {si} does not exist")))?;
        let mut visited = vec![false; root.nodes.len()];
        let mut stack: Vec<(usize, Mat4)> = scene
            .nodes
            .iter()
            .rev()
            .map(|&n| (n, Mat4::IDENTITY))
            .collect();
        while let Some((ni, parent)) = stack.pop() {
            let node = root
                .nodes
                .get(ni)
                .ok_or_else(|| perr(format!("scene refers to missing node {ni}")))?;
            if std::mem::replace(&mut visited[ni], true) {
                return Err(perr(format!(
                    "node {ni} is reached twice (node hierarchy is not a forest)"
                )));
            }
            let world = parent * node_matrix(ni, node)?;
            if let Some(m) = node.mesh {
                if m >= root.meshes.len() {
                    return Err(perr(format!("node {ni} refers to missing mesh {m}")));
                }
                instances.push((m, world));
            }
            stack.extend(node.children.iter().rev().map(|&c| (c, world)));
        }
    }

    // What the expanded mesh will hold, checked against the memory budget before any of it
    // is made: one small mesh instanced from many nodes can stand for a huge one.
    // The counts are those of accessors checked against the binary chunk first, so that a
    // count the file cannot hold is reported as such.
    let accessor_count = |i: Option<usize>, what: &dyn Fn() -> String| {
        i.map_or(Ok(0), |i| {
            layout(&root, bin, i, &what()).map(|l| l.0.count as u64)
        })
    };
    let mut bytes = 0u64;
    for &(mi, _) in &instances {
        for (pi, prim) in root.meshes[mi].primitives.iter().enumerate() {
            if !matches!(prim.mode, TRIANGLES | TRIANGLE_STRIP | TRIANGLE_FAN) {
                continue;
            }
            let verts = accessor_count(prim.attributes.get("POSITION").copied(), &|| {
                format!("mesh {mi} primitive {pi} POSITION")
            })?;
            let idx = match prim.indices {
                Some(_) => accessor_count(prim.indices, &|| "indices".to_string())?,
                None => verts,
            };
            // Positions and normals (12 bytes each) and up to one triangle per index.
            bytes = bytes
                .saturating_add(verts.saturating_mul(24))
                .saturating_add(idx.saturating_mul(12));
        }
    }
    crate::limits::check_memory(bytes, || {
        format!("the meshes of {} instance(s)", instances.len())
    })
    .map_err(|e| perr(e.to_string()))?;

    let mut out = Mesh::new();
    let mut all_normals = true;
    for (mi, world) in instances {
        for (pi, prim) in root.meshes[mi].primitives.iter().enumerate() {
            // Points and lines bound no surface: they are left out.
            if !matches!(prim.mode, TRIANGLES | TRIANGLE_STRIP | TRIANGLE_FAN) {
                continue;
            }
            let what = format!("mesh {mi} primitive {pi} POSITION");
            let Some(&pos_acc) = prim.attributes.get("POSITION") else {
                return Err(perr(format!("mesh {mi} primitive {pi} has no POSITION")));
            };
            let mut positions = read_vec3(&root, bin, pos_acc, &what)?;
            let mut normals = match prim.attributes.get("NORMAL") {
                Some(&na) => {
                    let n = read_vec3(&root, bin, na, &format!("mesh {mi} primitive {pi} NORMAL"))?;
                    if n.len() != positions.len() {
                        return Err(perr(format!(
                            "mesh {mi} primitive {pi}: {} normals for {} positions",
                            n.len(),
                            positions.len()
                        )));
                    }
                    Some(n)
                }
                None => None,
            };
            let count = positions.len();
            let indices = match prim.indices {
                Some(ia) => read_indices(&root, bin, ia)?,
                None => (0..u32::try_from(count).map_err(|_| perr("too many vertices"))?).collect(),
            };
            if let Some(bad) = indices.iter().find(|&&i| i as usize >= count) {
                return Err(perr(format!(
                    "mesh {mi} primitive {pi}: index {bad} out of range ({count} vertices)"
                )));
            }
            let indices = triangle_list(prim.mode, indices)
                .map_err(|m| perr(format!("mesh {mi} primitive {pi}: {m}")))?;
            let base = u32::try_from(out.positions.len())
                .ok()
                .filter(|b| b.checked_add(count as u32).is_some() && count <= u32::MAX as usize)
                .ok_or_else(|| perr("more than 2^32 vertices in total"))?;
            let mut flip = false;
            if world != Mat4::IDENTITY {
                for p in &mut positions {
                    *p = world.transform_point3(Vec3::from(*p)).to_array();
                }
                let nm = Mat3::from_mat4(world);
                flip = nm.determinant() < 0.0;
                let nm = nm.inverse().transpose();
                if let Some(ns) = &mut normals {
                    for n in ns.iter_mut() {
                        *n = (nm * Vec3::from(*n)).normalize_or_zero().to_array();
                    }
                }
            }
            out.positions.extend_from_slice(&positions);
            match normals {
                Some(n) => out.normals.extend_from_slice(&n),
                None => all_normals = false,
            }
            out.triangles.extend(indices.chunks_exact(3).map(|c| {
                let t = [c[0] + base, c[1] + base, c[2] + base];
                if flip { [t[0], t[2], t[1]] } else { t }
            }));
        }
    }
    if !all_normals {
        out.normals.clear();
    }
    let marked_z = root
        .asset
        .extras
        .as_ref()
        .and_then(|e| e.get("up"))
        .and_then(|u| u.as_str())
        .is_some_and(|u| u.eq_ignore_ascii_case("z"));
    if opts.up == UpAxis::Y && !marked_z {
        for p in out.positions.iter_mut().chain(out.normals.iter_mut()) {
            *p = y_up_to_z_up(*p);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cube, cube_at, sphere, torus};
    use crate::mesh::{face_normals_into, validate};

    fn write(m: &Mesh) -> Vec<u8> {
        let mut buf = Vec::new();
        write_glb(&mut buf, m).unwrap();
        buf
    }

    fn json_of(buf: &[u8]) -> Value {
        let (j, _) = split_chunks(buf).unwrap();
        serde_json::from_slice(j).unwrap()
    }

    #[test]
    fn roundtrip() {
        let mut s = sphere(2, 1.0);
        assert_eq!(read_glb(&write(&s)[..]).unwrap(), s);
        face_normals_into(&mut s);
        let buf = write(&s);
        assert_eq!(buf.len() % 4, 0);
        assert_eq!(le_u32(&buf, 8) as usize, buf.len());
        let back = read_glb(&buf[..]).unwrap();
        assert_eq!(back, s);
        assert!(validate(&back).is_closed_manifold());
        assert_eq!(write(&s), buf, "deterministic");
    }

    #[test]
    fn up_axis_conversion_round_trips_exactly() {
        // A tall box: z-up in blobby, so its height must be along +y in the file.
        let mut m = cube();
        for p in &mut m.positions {
            *p = [p[0] - 0.5, p[1] * 2.0 - 0.3, p[2] * 5.0 + 0.25];
        }
        face_normals_into(&mut m);
        let y = write(&m);
        let j = json_of(&y);
        assert_eq!(j["accessors"][0]["min"], json!([-0.5, 0.25, -1.7]));
        assert_eq!(j["accessors"][0]["max"], json!([0.5, 5.25, 0.3]));
        assert!(j["asset"].get("extras").is_none());
        let back = read_glb(&y[..]).unwrap();
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.normals, m.normals);
        assert_eq!(back.triangles, m.triangles);
        assert!(validate(&back).is_closed_manifold());
        // Taken as stored, the file is the rotated box (y up, its normals rotated alike).
        let raw = read_glb_with(&y[..], &GlbOptions::up(UpAxis::Z)).unwrap();
        for (r, p) in raw.positions.iter().zip(&m.positions) {
            assert_eq!(*r, [p[0], p[2], -p[1]]);
        }
        assert!(
            validate(&raw).volume > 0.0,
            "the rotation keeps triangles facing out"
        );
        // Written z-up, the file says so, and the default reader leaves it unchanged.
        let mut z = Vec::new();
        write_glb_parts(
            &mut z,
            &[("m", &m, DEFAULT_COLOR)],
            &GlbOptions::up(UpAxis::Z),
        )
        .unwrap();
        assert_eq!(json_of(&z)["asset"]["extras"]["up"], "z");
        assert_eq!(json_of(&z)["accessors"][0]["max"], json!([0.5, 1.7, 5.25]));
        assert_eq!(read_glb(&z[..]).unwrap().positions, m.positions);
    }

    #[test]
    fn json_structure() {
        let m = cube();
        let j = json_of(&write(&m));
        assert_eq!(j["asset"]["version"], "2.0");
        assert_eq!(j["asset"]["generator"], "blobby");
        // The unit cube [0, 1]^3, z-up, is written y-up: (x, y, z) -> (x, z, -y).
        assert_eq!(j["accessors"][0]["min"], json!([0.0, 0.0, -1.0]));
        assert_eq!(j["accessors"][0]["max"], json!([1.0, 1.0, 0.0]));
        assert_eq!(j["accessors"][1]["componentType"], UNSIGNED_INT);
        assert_eq!(j["accessors"][1]["count"], 36);
        assert_eq!(
            j["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"],
            json!([0.8, 0.8, 0.8, 1.0])
        );
        assert_eq!(j["buffers"][0]["byteLength"], 8 * 12 + 36 * 4);
        assert_eq!(j["scenes"][0]["nodes"], json!([0]));
    }

    #[test]
    fn multi_mesh() {
        let mut skin = sphere(2, 2.0);
        face_normals_into(&mut skin);
        let bone = torus(1.0, 0.2, 12, 6);
        let empty = Mesh::new();
        let mut buf = Vec::new();
        write_glb_multi(
            &mut buf,
            &[
                ("skin", &skin, [1.0, 0.8, 0.7, 0.5]),
                ("nothing", &empty, [1.0; 4]),
                ("bone", &bone, [2.0, 1.0, 1.0, 1.0]),
            ],
        )
        .unwrap();
        let j = json_of(&buf);
        assert_eq!(j["nodes"].as_array().unwrap().len(), 3);
        assert_eq!(j["meshes"].as_array().unwrap().len(), 2);
        assert_eq!(j["nodes"][2]["mesh"], 1);
        assert!(j["nodes"][1].get("mesh").is_none());
        assert_eq!(j["materials"][0]["alphaMode"], "BLEND");
        assert_eq!(
            j["materials"][1]["pbrMetallicRoughness"]["baseColorFactor"][0],
            1.0
        );
        let back = read_glb(&buf[..]).unwrap();
        let mut expected = skin.clone();
        expected.append(&bone);
        assert_eq!(back, expected);
        assert_eq!(validate(&back).component_count(), 2);
    }

    #[test]
    fn empty_file_is_valid() {
        let buf = write(&Mesh::new());
        let j = json_of(&buf);
        assert!(j.get("buffers").is_none());
        assert_eq!(read_glb(&buf[..]).unwrap(), Mesh::new());
        let mut buf = Vec::new();
        write_glb_multi(&mut buf, &[]).unwrap();
        assert_eq!(read_glb(&buf[..]).unwrap(), Mesh::new());
    }

    #[test]
    fn writer_rejects_non_finite() {
        let mut m = cube();
        m.positions[0][0] = f32::NAN;
        assert!(write_glb(Vec::new(), &m).is_err());
        let m = cube();
        assert!(write_glb_multi(Vec::new(), &[("c", &m, [f32::NAN, 0.0, 0.0, 1.0])]).is_err());
    }

    /// Builds a GLB from JSON text and a binary chunk.
    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let mut j = json.as_bytes().to_vec();
        while j.len() % 4 != 0 {
            j.push(b' ');
        }
        let mut b = bin.to_vec();
        while b.len() % 4 != 0 {
            b.push(0);
        }
        let total = 12 + 8 + j.len() + if b.is_empty() { 0 } else { 8 + b.len() };
        let mut out = Vec::new();
        out.extend_from_slice(&MAGIC.to_le_bytes());
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(j.len() as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
        out.extend_from_slice(&j);
        if !b.is_empty() {
            out.extend_from_slice(&(b.len() as u32).to_le_bytes());
            out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
            out.extend_from_slice(&b);
        }
        out
    }

    #[test]
    fn interleaved_u16_indices_and_transforms() {
        // Interleaved position + normal (stride 24), u16 indices, a node with translation
        // and a mirroring scale under a parent.
        let mut bin = Vec::new();
        let pts = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        for p in pts {
            push_vec3(&mut bin, p);
            push_vec3(&mut bin, [0.0, 0.0, 1.0]);
        }
        for i in [0u16, 1, 2] {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let json = r#"{"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],
            "nodes":[{"children":[1],"translation":[10,0,0]},{"mesh":0,"scale":[1,1,-1]}],
            "meshes":[{"primitives":[{"attributes":{"POSITION":0,"NORMAL":1},"indices":2}]}],
            "buffers":[{"byteLength":78}],
            "bufferViews":[{"buffer":0,"byteLength":72,"byteStride":24},
                           {"buffer":0,"byteOffset":72,"byteLength":6}],
            "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},
                         {"bufferView":0,"byteOffset":12,"componentType":5126,"count":3,"type":"VEC3"},
                         {"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}]}"#;
        let m = read_glb_with(&glb(json, &bin)[..], &GlbOptions::up(UpAxis::Z)).unwrap();
        assert_eq!(
            m.positions,
            vec![[10.0, 0.0, 0.0], [11.0, 0.0, 0.0], [10.0, 1.0, 0.0]]
        );
        assert_eq!(m.normals, vec![[0.0, 0.0, -1.0]; 3]);
        // Read into blobby's z-up world, the file's +y is +z and its +z is -y.
        let zup = read_glb(&glb(json, &bin)[..]).unwrap();
        assert_eq!(
            zup.positions,
            vec![[10.0, -0.0, 0.0], [11.0, -0.0, 0.0], [10.0, -0.0, 1.0]]
        );
        assert_eq!(zup.normals, vec![[0.0, 1.0, 0.0]; 3]);
        // Mirrored: winding flipped so the face normal still agrees with the normals.
        assert_eq!(m.triangles, vec![[0, 2, 1]]);

        // Out-of-bounds variants are errors.
        let bad = json.replace(
            "\"count\":3,\"type\":\"SCALAR\"",
            "\"count\":4,\"type\":\"SCALAR\"",
        );
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        let bad = json.replace("\"byteLength\":78", "\"byteLength\":780");
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        let bad = json.replace("\"byteStride\":24", "\"byteStride\":8");
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        let bad = json.replace("\"byteOffset\":12,", "\"byteOffset\":18446744073709551615,");
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        let bad = json.replace("\"children\":[1]", "\"children\":[0]");
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        let bad = json.replace(
            "\"count\":3,\"type\":\"VEC3\"}",
            "\"count\":4000000000,\"type\":\"VEC3\"}",
        );
        assert!(read_glb(&glb(&bad, &bin)[..]).is_err());
        // No indices: sequential triangles.
        let noidx = json.replace(",\"indices\":2", "");
        assert_eq!(
            read_glb(&glb(&noidx, &bin)[..]).unwrap().triangles,
            vec![[0, 2, 1]]
        );
    }

    #[test]
    fn truncated_and_garbled() {
        let mut m = cube_at([0.5, 0.0, 0.0]);
        face_normals_into(&mut m);
        let buf = write(&m);
        for cut in [0, 4, 11, 12, 19, 40, buf.len() / 2, buf.len() - 1] {
            assert!(read_glb(&buf[..cut]).is_err(), "cut {cut}");
        }
        for k in (0..buf.len()).step_by(3) {
            let mut g = buf.clone();
            g[k] ^= 0x5a;
            let _ = read_glb(&g[..]);
            g[k] = b'9';
            let _ = read_glb(&g[..]);
        }
        // Huge declared lengths.
        let mut g = buf.clone();
        g[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(read_glb(&g[..]).is_err());
        let mut g = buf;
        g[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(read_glb(&g[..]).is_err());
    }
}
