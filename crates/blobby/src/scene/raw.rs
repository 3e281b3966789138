//! The scene file's schema as written (every value with its span), and its translation into
//! a [`Scene`].
//!
//! The text is read into a [`document`] tree; the schema's tables (`RawElement`, `RawNode`,
//! ...) are read from it one at a time as the translation reaches them, so that a list of a
//! million elements never exists twice. Checks that only the text can show (unknown keys,
//! types, which keys apply to which type, keys that exclude each other, unknown names)
//! happen here, with the exact span at hand. Range checks are those of
//! [`super::build::validate`]: when validation fails, the translation runs again recording
//! the span of every value under its path (`group[0].element[3].radius`), so that the
//! problem found in the model points at the text it came from.

use super::build::{self, Problem, article, fmt_num, not_finite};
use super::document::{self, Item, Table, Value};

pub(super) mod flat;
use super::{Bounds, CameraSettings, Element, ElementType, Group, KernelSpec, MeshSettings};
use super::{Node, Scene};
use super::{SceneError, Shape};
use glam::{Quat, Vec3};
use std::collections::HashMap;
use std::ops::Range;
use std::path::Path;

/// A value with the byte range it is written at.
struct Spanned<T> {
    span: Range<usize>,
    value: T,
}

impl<T> Spanned<T> {
    fn new(span: Range<usize>, value: T) -> Self {
        Spanned { span, value }
    }

    fn span(&self) -> Range<usize> {
        self.span.clone()
    }

    fn get_ref(&self) -> &T {
        &self.value
    }
}

type Num = Spanned<f64>;
type Arr3 = Spanned<[Num; 3]>;
type Arr4 = Spanned<[Num; 4]>;
/// The items of an array (of elements, groups, shapes), read one at a time.
type List<'t> = Spanned<&'t [Item]>;

struct RawScene<'t> {
    mesh: Option<Spanned<RawMesh>>,
    camera: Option<Spanned<RawCamera>>,
    group: Option<List<'t>>,
    shape: Option<List<'t>>,
}

struct RawMesh {
    resolution: Option<Num>,
    cell_size: Option<Num>,
    bounds: Option<Spanned<RawBounds>>,
}

struct RawCamera {
    eye: Arr3,
    target: Arr3,
    up: Option<Arr3>,
    fov: Option<Num>,
}

struct RawBounds {
    min: Arr3,
    max: Arr3,
}

struct RawGroup<'t> {
    name: Option<Spanned<&'t str>>,
    kernel: Option<Spanned<&'t str>>,
    threshold: Option<Num>,
    blobbiness: Option<Num>,
    cutoff: Option<Num>,
    element: Option<List<'t>>,
    element_file: Option<Spanned<&'t str>>,
}

struct RawElement<'t> {
    kind: Option<Spanned<&'t str>>,
    center: Option<Arr3>,
    rotation: Option<Arr4>,
    rotation_deg: Option<Arr3>,
    radius: Option<Num>,
    stiffness: Option<Num>,
    size: Option<Spanned<NumOr3>>,
    negative: Option<bool>,
    from: Option<Arr3>,
    to: Option<Arr3>,
}

struct RawNode<'t> {
    kind: Spanned<&'t str>,
    translate: Option<Arr3>,
    rotation: Option<Arr4>,
    rotation_deg: Option<Arr3>,
    scale: Option<Spanned<NumOr3>>,
    radius: Option<Num>,
    size: Option<Spanned<NumOr3>>,
    major: Option<Num>,
    minor: Option<Num>,
    height: Option<Num>,
    from: Option<Arr3>,
    to: Option<Arr3>,
    normal: Option<Arr3>,
    offset: Option<Num>,
    group: Option<Spanned<&'t str>>,
    k: Option<Num>,
    children: Option<List<'t>>,
}

/// A number (the same on every axis) or an array of three numbers.
enum NumOr3 {
    One(f64),
    Three([Num; 3]),
}

/// The keys each table of the schema may have.
const SCENE_KEYS: &[&str] = &["mesh", "camera", "group", "shape"];
const CAMERA_KEYS: &[&str] = &["eye", "target", "up", "fov"];
const MESH_KEYS: &[&str] = &["resolution", "cell_size", "bounds"];
const BOUNDS_KEYS: &[&str] = &["min", "max"];
const GROUP_KEYS: &[&str] = &[
    "name",
    "kernel",
    "threshold",
    "blobbiness",
    "cutoff",
    "element",
    "element_file",
];
const ELEMENT_KEYS: &[&str] = &[
    "type",
    "center",
    "rotation",
    "rotation_deg",
    "radius",
    "stiffness",
    "size",
    "negative",
    "from",
    "to",
];
const NODE_KEYS: &[&str] = &[
    "type",
    "translate",
    "rotation",
    "rotation_deg",
    "scale",
    "radius",
    "size",
    "major",
    "minor",
    "height",
    "from",
    "to",
    "normal",
    "offset",
    "group",
    "k",
    "children",
];

/// The text a scene is read from, for placing errors.
#[derive(Clone, Copy)]
struct Src<'s> {
    name: &'s str,
    text: &'s str,
    doc: &'s document::Document<'s>,
}

impl<'s> Src<'s> {
    /// An error in the text itself (syntax, types, unknown keys) at byte `at`.
    fn syntax(&self, at: usize, message: String) -> SceneError {
        let (line, column) = line_col(self.text, at);
        SceneError::Syntax {
            name: self.name.to_string(),
            line,
            column,
            message,
        }
    }

    /// `key: invalid type: ..., expected ...` at `item`.
    fn wrong_type(&self, key: &str, item: &Item, expected: &str) -> SceneError {
        let found = match &item.value {
            Value::String(s) => format!("string {:?}", self.doc.str(*s)),
            Value::Integer(i) => format!("integer `{i}`"),
            Value::Float(f) => format!("floating point `{}`", fmt_num(*f)),
            Value::Boolean(b) => format!("boolean `{b}`"),
            v => v.type_name().to_string(),
        };
        self.syntax(
            item.span.start as usize,
            format!("{key}: invalid type: {found}, expected {expected}"),
        )
    }

    /// The table at `item` (the value of `key`), every key of which must be in `allowed`.
    fn fields(self, key: &str, item: &'s Item, allowed: &[&str]) -> Result<Fields<'s>, SceneError> {
        let Value::Table(table) = &item.value else {
            return Err(self.wrong_type(key, item, "a table"));
        };
        for e in &table.entries {
            let k = self.doc.str(e.key);
            if !allowed.contains(&k) {
                let names: Vec<String> = allowed.iter().map(|k| format!("`{k}`")).collect();
                return Err(self.syntax(
                    e.key_span.start as usize,
                    format!("unknown field `{k}`, expected one of {}", names.join(", ")),
                ));
            }
        }
        Ok(Fields {
            src: self,
            table,
            span: item.span.range(),
        })
    }
}

/// The keys of one table, read by type.
struct Fields<'t> {
    src: Src<'t>,
    table: &'t Table,
    span: Range<usize>,
}

impl<'t> Fields<'t> {
    fn get(&self, key: &str) -> Option<&'t Item> {
        self.src.doc.get(self.table, key)
    }

    fn num(&self, key: &str) -> Result<Option<Num>, SceneError> {
        self.get(key).map(|i| number(self.src, key, i)).transpose()
    }

    fn arr<const N: usize>(&self, key: &str) -> Result<Option<Spanned<[Num; N]>>, SceneError> {
        self.get(key).map(|i| numbers(self.src, key, i)).transpose()
    }

    fn num_or3(&self, key: &str) -> Result<Option<Spanned<NumOr3>>, SceneError> {
        let Some(item) = self.get(key) else {
            return Ok(None);
        };
        let value = match &item.value {
            Value::Array(a) | Value::Tables(a) if a.len() != 3 => {
                return Err(self.src.syntax(
                    item.span.start as usize,
                    format!(
                        "{key}: invalid length {}, expected a number or an array of 3 numbers",
                        a.len()
                    ),
                ));
            }
            Value::Array(_) | Value::Tables(_) => {
                NumOr3::Three(numbers(self.src, key, item)?.value)
            }
            _ => NumOr3::One(number(self.src, key, item)?.value),
        };
        Ok(Some(Spanned::new(item.span.range(), value)))
    }

    fn string(&self, key: &str) -> Result<Option<Spanned<&'t str>>, SceneError> {
        let Some(item) = self.get(key) else {
            return Ok(None);
        };
        match &item.value {
            Value::String(s) => Ok(Some(Spanned::new(item.span.range(), self.src.doc.str(*s)))),
            _ => Err(self.src.wrong_type(key, item, "a string")),
        }
    }

    fn boolean(&self, key: &str) -> Result<Option<bool>, SceneError> {
        match self.get(key) {
            None => Ok(None),
            Some(Item {
                value: Value::Boolean(b),
                ..
            }) => Ok(Some(*b)),
            Some(item) => Err(self.src.wrong_type(key, item, "a boolean")),
        }
    }

    /// An array of tables (written as `[[key]]` tables or as an array of inline tables).
    fn list(&self, key: &str) -> Result<Option<List<'t>>, SceneError> {
        let Some(item) = self.get(key) else {
            return Ok(None);
        };
        match &item.value {
            Value::Array(a) | Value::Tables(a) => Ok(Some(Spanned::new(item.span.range(), &a[..]))),
            Value::Table(_) => Err(self.src.syntax(
                item.span.start as usize,
                format!(
                    "{key}: invalid type: table, expected an array; write [[{key}]] for each                      entry"
                ),
            )),
            _ => Err(self.src.wrong_type(key, item, "an array")),
        }
    }

    fn missing(&self, key: &str) -> SceneError {
        self.src
            .syntax(self.span.start, format!("missing field `{key}`"))
    }
}

fn number(src: Src, key: &str, item: &Item) -> Result<Num, SceneError> {
    let v = match item.value {
        Value::Float(f) => f,
        Value::Integer(i) => i as f64,
        _ => return Err(src.wrong_type(key, item, "a number")),
    };
    Ok(Spanned::new(item.span.range(), v))
}

fn numbers<const N: usize>(
    src: Src,
    key: &str,
    item: &Item,
) -> Result<Spanned<[Num; N]>, SceneError> {
    let (Value::Array(a) | Value::Tables(a)) = &item.value else {
        return Err(src.wrong_type(key, item, &format!("an array of length {N}")));
    };
    if a.len() != N {
        return Err(src.syntax(
            item.span.start as usize,
            format!(
                "{key}: invalid length {}, expected an array of length {N}",
                a.len()
            ),
        ));
    }
    let mut out = [const { None }; N];
    for (o, i) in out.iter_mut().zip(a) {
        *o = Some(number(src, key, i)?);
    }
    Ok(Spanned::new(
        item.span.range(),
        out.map(|n| n.expect("every component read")),
    ))
}

fn read_scene<'t>(src: Src<'t>, root: &'t Item) -> Result<RawScene<'t>, SceneError> {
    let f = src.fields("the scene", root, SCENE_KEYS)?;
    let mesh = match f.get("mesh") {
        Some(item) => {
            let m = src.fields("mesh", item, MESH_KEYS)?;
            let bounds = match m.get("bounds") {
                Some(item) => {
                    let b = src.fields("bounds", item, BOUNDS_KEYS)?;
                    let min = b.arr("min")?.ok_or_else(|| b.missing("min"))?;
                    let max = b.arr("max")?.ok_or_else(|| b.missing("max"))?;
                    Some(Spanned::new(b.span.clone(), RawBounds { min, max }))
                }
                None => None,
            };
            Some(Spanned::new(
                m.span.clone(),
                RawMesh {
                    resolution: m.num("resolution")?,
                    cell_size: m.num("cell_size")?,
                    bounds,
                },
            ))
        }
        None => None,
    };
    let camera = match f.get("camera") {
        Some(item) => {
            let c = src.fields("camera", item, CAMERA_KEYS)?;
            Some(Spanned::new(
                c.span.clone(),
                RawCamera {
                    eye: c.arr("eye")?.ok_or_else(|| c.missing("eye"))?,
                    target: c.arr("target")?.ok_or_else(|| c.missing("target"))?,
                    up: c.arr("up")?,
                    fov: c.num("fov")?,
                },
            ))
        }
        None => None,
    };
    Ok(RawScene {
        mesh,
        camera,
        group: f.list("group")?,
        shape: f.list("shape")?,
    })
}

fn read_group<'t>(src: Src<'t>, item: &'t Item) -> Result<RawGroup<'t>, SceneError> {
    let f = src.fields("group", item, GROUP_KEYS)?;
    Ok(RawGroup {
        name: f.string("name")?,
        kernel: f.string("kernel")?,
        threshold: f.num("threshold")?,
        blobbiness: f.num("blobbiness")?,
        cutoff: f.num("cutoff")?,
        element: f.list("element")?,
        element_file: f.string("element_file")?,
    })
}

fn read_element<'t>(src: Src<'t>, item: &'t Item) -> Result<RawElement<'t>, SceneError> {
    let f = src.fields("element", item, ELEMENT_KEYS)?;
    Ok(RawElement {
        kind: f.string("type")?,
        center: f.arr("center")?,
        rotation: f.arr("rotation")?,
        rotation_deg: f.arr("rotation_deg")?,
        radius: f.num("radius")?,
        stiffness: f.num("stiffness")?,
        size: f.num_or3("size")?,
        negative: f.boolean("negative")?,
        from: f.arr("from")?,
        to: f.arr("to")?,
    })
}

fn read_node<'t>(src: Src<'t>, key: &str, item: &'t Item) -> Result<RawNode<'t>, SceneError> {
    let f = src.fields(key, item, NODE_KEYS)?;
    Ok(RawNode {
        kind: f.string("type")?.ok_or_else(|| f.missing("type"))?,
        translate: f.arr("translate")?,
        rotation: f.arr("rotation")?,
        rotation_deg: f.arr("rotation_deg")?,
        scale: f.num_or3("scale")?,
        radius: f.num("radius")?,
        size: f.num_or3("size")?,
        major: f.num("major")?,
        minor: f.num("minor")?,
        height: f.num("height")?,
        from: f.arr("from")?,
        to: f.arr("to")?,
        normal: f.arr("normal")?,
        offset: f.num("offset")?,
        group: f.string("group")?,
        k: f.num("k")?,
        children: f.list("children")?,
    })
}

const ELEMENT_TYPES: &str = "ball, capsule (or tube), plane, ellipsoid, cube";
const KERNELS: &str = "blender, blinn, wyvill, osaka, inverse-square";

/// Shape types and the type-specific keys that apply to each.
const NODE_TYPES: &[(&str, &[&str])] = &[
    ("sphere", &["radius"]),
    ("box", &["size"]),
    ("rounded-box", &["size", "radius"]),
    ("torus", &["major", "minor"]),
    ("cylinder", &["radius", "height"]),
    ("capsule", &["from", "to", "radius"]),
    ("plane", &["normal", "offset"]),
    ("group", &["group"]),
    ("union", &["children"]),
    ("intersection", &["children"]),
    ("difference", &["children"]),
    ("smooth-union", &["k", "children"]),
    ("smooth-intersection", &["k", "children"]),
    ("smooth-difference", &["k", "children"]),
];

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut o = offset.min(text.len());
    while !text.is_char_boundary(o) {
        o -= 1;
    }
    let before = &text[..o];
    let line = before.matches('\n').count() + 1;
    let start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[start..].chars().count() + 1)
}

/// Parses and validates a scene.
///
/// The tree is dropped before validation (which builds the scene's field): a scene that
/// fails validation has its text read again, to find where the problem is written.
pub(super) fn parse(text: &str, name: &str, file: Option<&Path>) -> Result<Scene, SceneError> {
    let mut scene = {
        let doc = read(text, name)?;
        Cx::new(&doc, name, text, file).translate()?
    };
    scene.source = name.to_string();
    let checked = build::validate(&scene).and_then(|()| {
        if scene.mesh.bounds.is_none() {
            check_bounded(&scene)
        } else {
            Ok(())
        }
    });
    if let Err(p) = checked {
        // Translate again, recording where each value is, to point at the problem.
        let doc = read(text, name)?;
        let mut cx = Cx::new(&doc, name, text, file);
        cx.recording = true;
        cx.translate()?;
        return Err(cx.problem(&p));
    }
    Ok(scene)
}

fn read<'s>(text: &'s str, name: &str) -> Result<document::Document<'s>, SceneError> {
    document::parse(text).map_err(|e| {
        let (line, column) = line_col(text, e.at);
        SceneError::Syntax {
            name: name.to_string(),
            line,
            column,
            message: e.message,
        }
    })
}

/// A scene without `[mesh]` bounds must have finite, non-empty bounds.
fn check_bounded(scene: &Scene) -> Result<(), Problem> {
    let items = build::items(scene).map_err(|m| Problem {
        owner: String::new(),
        key: String::new(),
        message: m,
    })?;
    let boxes: Vec<(String, crate::field::Aabb)> =
        items.iter().map(|(p, f)| (p.clone(), f.bounds())).collect();
    let all = boxes
        .iter()
        .fold(crate::field::Aabb::EMPTY, |a, (_, b)| a.union(b));
    if all.is_empty() {
        let owner = boxes.first().map(|(p, _)| p.clone()).unwrap_or_default();
        return Err(Problem {
            owner,
            key: String::new(),
            message: "the scene's surface is empty: its bounds contain no point (an \
                      intersection of shapes that do not meet?)"
                .to_string(),
        });
    }
    if !all.is_finite() {
        let owner = boxes
            .iter()
            .find(|(_, b)| !b.is_empty() && !b.is_finite())
            .map(|(p, _)| p.clone())
            .unwrap_or_default();
        return Err(Problem {
            owner,
            key: String::new(),
            message: "this shape is unbounded (it has a plane), so the scene cannot be meshed \
                      without [mesh] bounds = { min = [x, y, z], max = [x, y, z] }"
                .to_string(),
        });
    }
    Ok(())
}

struct Cx<'a> {
    src: Src<'a>,
    name: &'a str,
    text: &'a str,
    /// Span of the value (or table header) at each path, when `recording`.
    spans: HashMap<String, Range<usize>>,
    recording: bool,
    /// The scene file (element files are found next to it), `None` for text from elsewhere
    /// (the current folder).
    file: Option<&'a Path>,
}

impl<'a> Cx<'a> {
    fn new(
        doc: &'a document::Document<'a>,
        name: &'a str,
        text: &'a str,
        file: Option<&'a Path>,
    ) -> Self {
        Cx {
            src: Src { name, text, doc },
            name,
            text,
            spans: HashMap::new(),
            recording: false,
            file,
        }
    }

    fn translate(&mut self) -> Result<Scene, SceneError> {
        let raw = read_scene(self.src, self.src.doc.root_item())?;
        self.scene(&raw)
    }

    fn at(&self, span: Range<usize>, message: String) -> SceneError {
        let (line, column) = line_col(self.text, span.start);
        SceneError::Invalid {
            name: self.name.to_string(),
            line,
            column,
            message,
        }
    }

    /// `p` located at the span recorded for its path, or for the nearest enclosing path.
    fn problem(&self, p: &Problem) -> SceneError {
        let mut path = p.path();
        let span = loop {
            if let Some(s) = self.spans.get(&path) {
                break s.clone();
            }
            match path.rfind(['.', '[']) {
                Some(i) => path.truncate(i),
                None => break 0..0,
            }
        };
        self.at(span, p.message.clone())
    }

    /// Records the span of the value at a path, when spans are being recorded (only to place
    /// a problem that validation found: a valid scene records none).
    fn rec(&mut self, path: impl FnOnce() -> String, span: Range<usize>) {
        if self.recording {
            self.spans.insert(path(), span);
        }
    }

    fn finite(&self, key: &str, v: &Num) -> Result<f32, SceneError> {
        let x = *v.get_ref();
        if !x.is_finite() {
            return Err(self.at(v.span(), not_finite(key, x)));
        }
        let f = x as f32;
        if !f.is_finite() {
            return Err(self.at(
                v.span(),
                format!(
                    "{key} is too large (the limit is about 3.4e38), found {}",
                    fmt_num(x)
                ),
            ));
        }
        Ok(f)
    }

    fn num(&mut self, at: &str, key: &str, v: &Num) -> Result<f32, SceneError> {
        self.rec(|| format!("{at}.{key}"), v.span());
        self.finite(key, v)
    }

    fn opt_num(
        &mut self,
        at: &str,
        key: &str,
        v: &Option<Num>,
        default: f32,
    ) -> Result<f32, SceneError> {
        match v {
            Some(v) => self.num(at, key, v),
            None => Ok(default),
        }
    }

    fn comps<const N: usize>(
        &mut self,
        at: &str,
        key: &str,
        a: &[Num; N],
    ) -> Result<[f32; N], SceneError> {
        let mut out = [0.0; N];
        for (i, c) in a.iter().enumerate() {
            self.rec(|| format!("{at}.{key}[{i}]"), c.span());
            let x = *c.get_ref();
            if !x.is_finite() {
                return Err(self.at(
                    c.span(),
                    format!("{key} must hold finite numbers, found {}", fmt_num(x)),
                ));
            }
            out[i] = self.finite(key, c)?;
        }
        Ok(out)
    }

    fn vec3(&mut self, at: &str, key: &str, v: &Arr3) -> Result<Vec3, SceneError> {
        self.rec(|| format!("{at}.{key}"), v.span());
        Ok(Vec3::from_array(self.comps(at, key, v.get_ref())?))
    }

    fn num_or3(&mut self, at: &str, key: &str, v: &Spanned<NumOr3>) -> Result<Vec3, SceneError> {
        self.rec(|| format!("{at}.{key}"), v.span());
        match v.get_ref() {
            NumOr3::One(x) => Ok(Vec3::splat(self.finite(key, &Spanned::new(v.span(), *x))?)),
            NumOr3::Three(a) => Ok(Vec3::from_array(self.comps(at, key, a)?)),
        }
    }

    /// `rotation` (a quaternion `[w, x, y, z]`) or `rotation_deg` (Euler angles in degrees:
    /// about x, then y, then z, all in the fixed frame), normalised.
    fn rotation(
        &mut self,
        at: &str,
        quat: &Option<Arr4>,
        deg: &Option<Arr3>,
    ) -> Result<Quat, SceneError> {
        match (quat, deg) {
            (Some(_), Some(d)) => Err(self.at(
                d.span(),
                "give either rotation (a quaternion [w, x, y, z]) or rotation_deg (Euler \
                 angles in degrees), not both"
                    .to_string(),
            )),
            (Some(q), None) => {
                self.rec(|| format!("{at}.rotation"), q.span());
                let [w, x, y, z] = self.comps(at, "rotation", q.get_ref())?;
                let q2 = Quat::from_xyzw(x, y, z, w);
                if q2.length() <= 1e-6 {
                    return Err(self.at(
                        q.span(),
                        "rotation must be a non-zero quaternion [w, x, y, z]".to_string(),
                    ));
                }
                // Normalise, but keep a quaternion that is already unit to the last bits
                // (so that a written scene parses back to the same values).
                Ok(if (q2.length() - 1.0).abs() > 1e-6 {
                    q2.normalize()
                } else {
                    q2
                })
            }
            (None, Some(d)) => {
                self.rec(|| format!("{at}.rotation"), d.span());
                let [x, y, z] = self.comps(at, "rotation_deg", d.get_ref())?;
                Ok((Quat::from_rotation_z(z.to_radians())
                    * Quat::from_rotation_y(y.to_radians())
                    * Quat::from_rotation_x(x.to_radians()))
                .normalize())
            }
            (None, None) => Ok(Quat::IDENTITY),
        }
    }

    fn scene(&mut self, r: &RawScene) -> Result<Scene, SceneError> {
        let mesh = match &r.mesh {
            Some(m) => self.mesh(m)?,
            None => MeshSettings::default(),
        };
        let groups_in = r.group.as_ref().map_or(&[][..], |l| *l.get_ref());
        let mut groups = Vec::with_capacity(groups_in.len());
        for (i, item) in groups_in.iter().enumerate() {
            let g = Spanned::new(item.span.range(), read_group(self.src, item)?);
            groups.push(self.group(format!("group[{i}]"), &g)?);
        }
        let shapes_in = r.shape.as_ref().map_or(&[][..], |l| *l.get_ref());
        let mut shapes = Vec::with_capacity(shapes_in.len());
        for (i, item) in shapes_in.iter().enumerate() {
            let n = Spanned::new(item.span.range(), read_node(self.src, "shape", item)?);
            shapes.push(self.node(format!("shape[{i}]"), &n)?);
        }
        let camera = match &r.camera {
            Some(c) => {
                let at = "camera";
                self.rec(|| at.to_string(), c.span());
                let c = c.get_ref();
                Some(CameraSettings {
                    eye: self.vec3(at, "eye", &c.eye)?,
                    target: self.vec3(at, "target", &c.target)?,
                    up: match &c.up {
                        Some(u) => Some(self.vec3(at, "up", u)?),
                        None => None,
                    },
                    fov: match &c.fov {
                        Some(v) => Some(self.num(at, "fov", v)?),
                        None => None,
                    },
                })
            }
            None => None,
        };
        Ok(Scene {
            mesh,
            groups,
            shapes,
            camera,
            source: String::new(),
        })
    }

    fn mesh(&mut self, m: &Spanned<RawMesh>) -> Result<MeshSettings, SceneError> {
        let at = "mesh";
        self.rec(|| at.to_string(), m.span());
        let r = m.get_ref();
        let resolution = match &r.resolution {
            Some(v) => {
                let n = *v.get_ref();
                if n.fract() != 0.0 || !n.is_finite() {
                    return Err(self.at(
                        v.span(),
                        format!(
                            "resolution is a number of cells (an integer: cells along the longest axis), found {n}; Blender's metaball resolution is a cell size in scene units: write cell_size = {n} instead"
                        ),
                    ));
                }
                let n = n.clamp(i64::MIN as f64, i64::MAX as f64) as i64;
                if let Some(msg) = build::resolution_message(n) {
                    return Err(self.at(v.span(), msg));
                }
                Some(n as u32)
            }
            None => None,
        };
        let cell_size = match &r.cell_size {
            Some(v) => Some(self.num(at, "cell_size", v)?),
            None => None,
        };
        let bounds = match &r.bounds {
            Some(b) => {
                let at = "mesh.bounds";
                self.rec(|| at.to_string(), b.span());
                Some(Bounds {
                    min: self.vec3(at, "min", &b.get_ref().min)?,
                    max: self.vec3(at, "max", &b.get_ref().max)?,
                })
            }
            None => None,
        };
        Ok(MeshSettings {
            resolution,
            cell_size,
            bounds,
        })
    }

    fn group(&mut self, at: String, g: &Spanned<RawGroup>) -> Result<Group, SceneError> {
        self.rec(|| at.clone(), g.span());
        let r = g.get_ref();
        let name = r.name.as_ref().map(|n| {
            self.rec(|| format!("{at}.name"), n.span());
            n.get_ref().to_string()
        });
        let kernel_name = match &r.kernel {
            Some(k) => {
                let s = *k.get_ref();
                if !["blender", "blinn", "wyvill", "osaka", "inverse-square"].contains(&s) {
                    return Err(self.at(
                        k.span(),
                        format!("unknown kernel {s:?}; expected one of: {KERNELS}"),
                    ));
                }
                s
            }
            None => "blender",
        };
        for (key, v, applies) in [
            ("blobbiness", &r.blobbiness, "blinn"),
            ("cutoff", &r.cutoff, "inverse-square"),
        ] {
            if let Some(v) = v {
                if kernel_name != applies {
                    return Err(self.at(
                        v.span(),
                        format!(
                            "{key} applies only to kernel = \"{applies}\", and this group's \
                             kernel is \"{kernel_name}\""
                        ),
                    ));
                }
            }
        }
        let kernel = match kernel_name {
            "blinn" => KernelSpec::Blinn {
                blobbiness: self.opt_num(
                    &at,
                    "blobbiness",
                    &r.blobbiness,
                    KernelSpec::DEFAULT_BLOBBINESS,
                )?,
            },
            "wyvill" => KernelSpec::Wyvill,
            "osaka" => KernelSpec::Osaka,
            "inverse-square" => KernelSpec::InverseSquare {
                cutoff: self.opt_num(&at, "cutoff", &r.cutoff, KernelSpec::DEFAULT_CUTOFF)?,
            },
            _ => KernelSpec::Blender,
        };
        let threshold = self.opt_num(&at, "threshold", &r.threshold, 0.6)?;
        let mut elements = Vec::new();
        if let Some(list) = &r.element {
            self.rec(|| format!("{at}.element"), list.span());
            elements.reserve(list.get_ref().len());
            for (j, item) in list.get_ref().iter().enumerate() {
                let e = Spanned::new(item.span.range(), read_element(self.src, item)?);
                elements.push(self.element(format!("{at}.element[{j}]"), &e)?);
            }
        }
        if let Some(f) = &r.element_file {
            self.rec(|| format!("{at}.element_file"), f.span());
            // Read once: the second translation that only records spans reuses nothing.
            if !self.recording {
                let scene_file = self.file.unwrap_or(Path::new("scene.toml"));
                let path = crate::limits::confined_path(scene_file, f.get_ref())
                    .map_err(|e| self.at(f.span(), format!("element_file {e}")))?;
                let read = super::elements::read(&path).map_err(|m| self.at(f.span(), m))?;
                elements.extend(read);
            }
        }
        Ok(Group {
            name,
            threshold,
            kernel,
            elements,
        })
    }

    fn element(&mut self, at: String, e: &Spanned<RawElement>) -> Result<Element, SceneError> {
        self.rec(|| at.clone(), e.span());
        let r = e.get_ref();
        let kind = match &r.kind {
            Some(t) => {
                self.rec(|| format!("{at}.type"), t.span());
                match *t.get_ref() {
                    "ball" => ElementType::Ball,
                    "capsule" | "tube" => ElementType::Capsule,
                    "plane" => ElementType::Plane,
                    "ellipsoid" => ElementType::Ellipsoid,
                    "cube" => ElementType::Cube,
                    other => {
                        return Err(self.at(
                            t.span(),
                            format!(
                                "unknown element type {other:?}; expected one of: {ELEMENT_TYPES}"
                            ),
                        ));
                    }
                }
            }
            None => ElementType::Ball,
        };
        let radius = self.opt_num(&at, "radius", &r.radius, 2.0)?;
        let stiffness = self.opt_num(&at, "stiffness", &r.stiffness, 2.0)?;
        if kind == ElementType::Ball {
            if let Some(s) = &r.size {
                return Err(self.at(
                    s.span(),
                    "size does not apply to a ball (capsules, planes, ellipsoids and cubes \
                     have sizes)"
                        .to_string(),
                ));
            }
        }
        let (center, rotation, size) = match (&r.from, &r.to) {
            (None, None) => (
                match &r.center {
                    Some(c) => self.vec3(&at, "center", c)?,
                    None => Vec3::ZERO,
                },
                self.rotation(&at, &r.rotation, &r.rotation_deg)?,
                match &r.size {
                    Some(s) => Some(self.num_or3(&at, "size", s)?),
                    None => None,
                },
            ),
            (a, b) => {
                let first = a.as_ref().or(b.as_ref()).map_or(0..0, |v| v.span());
                if kind != ElementType::Capsule {
                    return Err(self.at(
                        first,
                        format!(
                            "from and to apply only to capsule elements, and this element is \
                             {} {}",
                            article(kind.name()),
                            kind.name()
                        ),
                    ));
                }
                let (Some(a), Some(b)) = (a, b) else {
                    return Err(self.at(
                        first,
                        "a capsule given by its end points needs both from and to".to_string(),
                    ));
                };
                let spans = [
                    ("center", r.center.as_ref().map(|v| v.span())),
                    ("size", r.size.as_ref().map(|v| v.span())),
                    ("rotation", r.rotation.as_ref().map(|v| v.span())),
                    ("rotation_deg", r.rotation_deg.as_ref().map(|v| v.span())),
                ];
                for (key, span) in spans {
                    if let Some(span) = span {
                        return Err(self.at(
                            span,
                            format!(
                                "{key} cannot be combined with from and to, which give the \
                                 capsule's centre, length and direction"
                            ),
                        ));
                    }
                }
                let pa = self.vec3(&at, "from", a)?;
                let pb = self.vec3(&at, "to", b)?;
                let d = pb - pa;
                let len = d.length();
                if !(len > 0.0 && len.is_finite()) {
                    return Err(
                        self.at(b.span(), "from and to must be different points".to_string())
                    );
                }
                for key in ["center", "rotation", "size"] {
                    self.rec(|| format!("{at}.{key}"), a.span());
                }
                (
                    (pa + pb) * 0.5,
                    Quat::from_rotation_arc(Vec3::X, d / len),
                    Some(Vec3::new(len * 0.5, 1.0, 1.0)),
                )
            }
        };
        Ok(Element {
            kind,
            center,
            rotation,
            radius,
            stiffness,
            size,
            negative: r.negative.unwrap_or(false),
        })
    }

    fn node(&mut self, at: String, n: &Spanned<RawNode>) -> Result<Node, SceneError> {
        self.rec(|| at.clone(), n.span());
        let r = n.get_ref();
        let tspan = r.kind.span();
        self.rec(|| format!("{at}.type"), tspan.clone());
        let t = *r.kind.get_ref();
        let Some(&(t, allowed)) = NODE_TYPES.iter().find(|(name, _)| *name == t) else {
            let names: Vec<&str> = NODE_TYPES.iter().map(|(n, _)| *n).collect();
            return Err(self.at(
                tspan,
                format!(
                    "unknown shape type {t:?}; expected one of: {}",
                    names.join(", ")
                ),
            ));
        };
        let present = [
            ("radius", r.radius.as_ref().map(|v| v.span())),
            ("size", r.size.as_ref().map(|v| v.span())),
            ("major", r.major.as_ref().map(|v| v.span())),
            ("minor", r.minor.as_ref().map(|v| v.span())),
            ("height", r.height.as_ref().map(|v| v.span())),
            ("from", r.from.as_ref().map(|v| v.span())),
            ("to", r.to.as_ref().map(|v| v.span())),
            ("normal", r.normal.as_ref().map(|v| v.span())),
            ("offset", r.offset.as_ref().map(|v| v.span())),
            ("group", r.group.as_ref().map(|v| v.span())),
            ("k", r.k.as_ref().map(|v| v.span())),
            ("children", r.children.as_ref().map(|v| v.span())),
        ];
        for (key, span) in present {
            if let Some(span) = span {
                if !allowed.contains(&key) {
                    return Err(self.at(
                        span,
                        format!(
                            "{key} does not apply to {} {t} (its keys are: {}, and translate, \
                             rotation or rotation_deg, scale)",
                            article(t),
                            allowed.join(", ")
                        ),
                    ));
                }
            }
        }
        let need = |cx: &Self, key: &str| {
            cx.at(
                tspan.clone(),
                format!(
                    "{} {t} needs {key} (its keys are: {})",
                    article(t),
                    allowed.join(", ")
                ),
            )
        };
        macro_rules! req {
            ($field:ident, $conv:ident) => {
                match &r.$field {
                    Some(v) => self.$conv(&at, stringify!($field), v)?,
                    None => return Err(need(self, stringify!($field))),
                }
            };
        }
        let children = |cx: &mut Self| -> Result<Vec<Node>, SceneError> {
            let Some(list) = &r.children else {
                return Err(need(cx, "children"));
            };
            cx.rec(|| format!("{at}.children"), list.span());
            list.get_ref()
                .iter()
                .enumerate()
                .map(|(j, item)| {
                    let c = Spanned::new(item.span.range(), read_node(cx.src, "children", item)?);
                    cx.node(format!("{at}.children[{j}]"), &c)
                })
                .collect()
        };
        let shape = match t {
            "sphere" => Shape::Sphere {
                radius: req!(radius, num),
            },
            "box" => Shape::Box {
                size: req!(size, num_or3),
            },
            "rounded-box" => Shape::RoundedBox {
                size: req!(size, num_or3),
                radius: req!(radius, num),
            },
            "torus" => Shape::Torus {
                major: req!(major, num),
                minor: req!(minor, num),
            },
            "cylinder" => Shape::Cylinder {
                radius: req!(radius, num),
                height: req!(height, num),
            },
            "capsule" => Shape::Capsule {
                from: req!(from, vec3),
                to: req!(to, vec3),
                radius: req!(radius, num),
            },
            "plane" => Shape::Plane {
                normal: req!(normal, vec3),
                offset: self.opt_num(&at, "offset", &r.offset, 0.0)?,
            },
            "group" => match &r.group {
                Some(g) => {
                    self.rec(|| format!("{at}.group"), g.span());
                    Shape::Group {
                        group: g.get_ref().to_string(),
                    }
                }
                None => return Err(need(self, "group")),
            },
            "union" => Shape::Union {
                children: children(self)?,
            },
            "intersection" => Shape::Intersection {
                children: children(self)?,
            },
            "difference" => Shape::Difference {
                children: children(self)?,
            },
            "smooth-union" => Shape::SmoothUnion {
                k: req!(k, num),
                children: children(self)?,
            },
            "smooth-intersection" => Shape::SmoothIntersection {
                k: req!(k, num),
                children: children(self)?,
            },
            _ => Shape::SmoothDifference {
                k: req!(k, num),
                children: children(self)?,
            },
        };
        Ok(Node {
            translate: match &r.translate {
                Some(v) => self.vec3(&at, "translate", v)?,
                None => Vec3::ZERO,
            },
            rotation: self.rotation(&at, &r.rotation, &r.rotation_deg)?,
            scale: match &r.scale {
                Some(v) => self.num_or3(&at, "scale", v)?,
                None => Vec3::ONE,
            },
            shape,
        })
    }
}
