//! Validation of a [`Scene`] and its translation into a [`Field`].

use super::{Bounds, Element, Group, KernelSpec, MAX_RESOLUTION, MAX_STIFFNESS, MeshSettings};
use super::{Node, Scene, Shape};
use crate::field::Transformed;
use crate::field::{Aabb, BoxedField, Csg, CsgOp, Field, Interval, Lattice, MetaGroupField, Sdf};
use glam::{Quat, Vec3};
use std::collections::HashMap;
use std::sync::Arc;

/// A value that fails a check: `owner` is the path of the table holding it (such as
/// `group[0].element[3]`), `key` the key within it (`radius`, `size[1]`, or empty for the
/// table itself) and `message` says what is wrong, naming the key.
#[derive(Debug)]
pub(super) struct Problem {
    pub owner: String,
    pub key: String,
    pub message: String,
}

impl Problem {
    fn new(owner: &str, key: impl Into<String>, message: String) -> Self {
        Self {
            owner: owner.to_string(),
            key: key.into(),
            message,
        }
    }

    /// The full path of the value (`group[0].element[3].radius`).
    pub fn path(&self) -> String {
        match (self.owner.is_empty(), self.key.is_empty()) {
            (_, true) => self.owner.clone(),
            (true, false) => self.key.clone(),
            (false, false) => format!("{}.{}", self.owner, self.key),
        }
    }

    /// The message prefixed by the owner's path, for errors without a text location.
    pub fn model_message(&self) -> String {
        if self.owner.is_empty() {
            self.message.clone()
        } else {
            format!("{}: {}", self.owner, self.message)
        }
    }
}

/// A number the way a scene file spells it (`nan`, `inf`, `-inf`).
pub(super) fn fmt_num(v: f64) -> String {
    if v.is_nan() {
        "nan".to_string()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_string()
    } else {
        v.to_string()
    }
}

fn fmt_f32(v: f32) -> String {
    if v.is_finite() {
        v.to_string()
    } else {
        fmt_num(v as f64)
    }
}

/// "a" or "an" before `word`.
pub(super) fn article(word: &str) -> &'static str {
    match word.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u') => "an",
        _ => "a",
    }
}

pub(super) fn not_finite(key: &str, v: f64) -> String {
    format!("{key} must be a finite number, found {}", fmt_num(v))
}

pub(super) fn resolution_message(n: i64) -> Option<String> {
    if n < 1 || n > MAX_RESOLUTION as i64 {
        Some(format!(
            "resolution must be 1 to {MAX_RESOLUTION} cells along the longest axis, found {n}"
        ))
    } else {
        None
    }
}

fn finite(owner: &str, key: &str, v: f32) -> Result<(), Problem> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Problem::new(owner, key, not_finite(key, v as f64)))
    }
}

fn finite3(owner: &str, key: &str, v: Vec3) -> Result<(), Problem> {
    for (i, c) in v.to_array().into_iter().enumerate() {
        if !c.is_finite() {
            return Err(Problem::new(
                owner,
                format!("{key}[{i}]"),
                format!("{key} must hold finite numbers, found {}", fmt_f32(c)),
            ));
        }
    }
    Ok(())
}

/// Largest size a scene accepts: squares of sizes and distances must fit 32-bit floats
/// (about 3.4e38), with room for sums of them.
pub(crate) const MAX_SIZE: f32 = 1e18;

fn positive(owner: &str, key: &str, v: f32) -> Result<(), Problem> {
    finite(owner, key, v)?;
    if v > MAX_SIZE {
        return Err(Problem::new(
            owner,
            key,
            format!(
                "{key} must be at most 1e18 (its square must fit 32-bit floats), found {}",
                fmt_f32(v)
            ),
        ));
    }
    if v > 0.0 {
        Ok(())
    } else {
        Err(Problem::new(
            owner,
            key,
            format!("{key} must be > 0, found {}", fmt_f32(v)),
        ))
    }
}

fn positive3(owner: &str, key: &str, v: Vec3) -> Result<(), Problem> {
    finite3(owner, key, v)?;
    for (i, c) in v.to_array().into_iter().enumerate() {
        if c <= 0.0 || c > MAX_SIZE {
            return Err(Problem::new(
                owner,
                format!("{key}[{i}]"),
                format!(
                    "{key} must be > 0 and at most 1e18 on every axis, found {} for {}",
                    fmt_f32(c),
                    ["x", "y", "z"][i]
                ),
            ));
        }
    }
    Ok(())
}

fn rotation(owner: &str, key: &str, q: Quat) -> Result<(), Problem> {
    let a = q.to_array();
    for c in a {
        if !c.is_finite() {
            return Err(Problem::new(
                owner,
                key,
                format!("{key} must hold finite numbers, found {}", fmt_f32(c)),
            ));
        }
    }
    if q.length() > 1e-6 {
        Ok(())
    } else {
        Err(Problem::new(
            owner,
            key,
            format!("{key} must be a non-zero quaternion [w, x, y, z]"),
        ))
    }
}

fn camera(c: &super::CameraSettings) -> Result<(), Problem> {
    let at = "camera";
    finite3(at, "eye", c.eye)?;
    finite3(at, "target", c.target)?;
    let view = c.target - c.eye;
    if view.length() <= 0.0 {
        return Err(Problem::new(
            at,
            "target",
            "target is the camera's eye: the camera looks nowhere".to_string(),
        ));
    }
    if let Some(up) = c.up {
        finite3(at, "up", up)?;
    }
    let up = c.up.unwrap_or(super::CameraSettings::UP);
    if view.cross(up).length() <= 1e-6 * view.length() * up.length() {
        return Err(Problem::new(
            at,
            "up",
            format!(
                "up [{}, {}, {}] is zero or along the view from eye to target: give a \
                 direction across it",
                up.x, up.y, up.z
            ),
        ));
    }
    if let Some(fov) = c.fov {
        if !(fov > 0.0 && fov < 179.0) {
            return Err(Problem::new(
                at,
                "fov",
                format!(
                    "fov is the vertical field of view in degrees, more than 0 and less than 179, found {fov}"
                ),
            ));
        }
    }
    Ok(())
}

fn mesh(m: &MeshSettings) -> Result<(), Problem> {
    let at = "mesh";
    if let Some(n) = m.resolution {
        if let Some(msg) = resolution_message(n as i64) {
            return Err(Problem::new(at, "resolution", msg));
        }
    }
    if let Some(h) = m.cell_size {
        positive(at, "cell_size", h)?;
        if m.resolution.is_some() {
            return Err(Problem::new(
                at,
                "cell_size",
                "give either resolution or cell_size, not both".to_string(),
            ));
        }
    }
    if let Some(Bounds { min, max }) = m.bounds {
        let at = "mesh.bounds";
        finite3(at, "min", min)?;
        finite3(at, "max", max)?;
        for i in 0..3 {
            if min[i] >= max[i] {
                return Err(Problem::new(
                    at,
                    format!("max[{i}]"),
                    format!(
                        "bounds: max must be greater than min on every axis, found {} <= {} for {}",
                        fmt_f32(max[i]),
                        fmt_f32(min[i]),
                        ["x", "y", "z"][i]
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn group_label(g: &Group) -> String {
    match &g.name {
        Some(n) => format!("group {n:?}"),
        None => "this group".to_string(),
    }
}

fn element(at: &str, e: &Element) -> Result<(), Problem> {
    finite3(at, "center", e.center)?;
    rotation(at, "rotation", e.rotation)?;
    positive(at, "radius", e.radius)?;
    finite(at, "stiffness", e.stiffness)?;
    if !(e.stiffness > 0.0 && e.stiffness <= MAX_STIFFNESS) {
        return Err(Problem::new(
            at,
            "stiffness",
            format!(
                "stiffness must be in (0, {MAX_STIFFNESS}], found {}",
                fmt_f32(e.stiffness)
            ),
        ));
    }
    if let Some(size) = e.size {
        positive3(at, "size", size)?;
    }
    Ok(())
}

fn group(at: &str, g: &Group) -> Result<(), Problem> {
    positive(at, "threshold", g.threshold)?;
    match g.kernel {
        KernelSpec::Blinn { blobbiness } => positive(at, "blobbiness", blobbiness)?,
        KernelSpec::InverseSquare { cutoff } => {
            finite(at, "cutoff", cutoff)?;
            if cutoff <= 1.0 {
                return Err(Problem::new(
                    at,
                    "cutoff",
                    format!(
                        "cutoff must be > 1 (it is in units of the radius), found {}",
                        fmt_f32(cutoff)
                    ),
                ));
            }
        }
        _ => {}
    }
    if g.elements.is_empty() {
        return Err(Problem::new(
            at,
            "element",
            format!(
                "{} has no elements: add at least one [[group.element]]",
                group_label(g)
            ),
        ));
    }
    for (j, e) in g.elements.iter().enumerate() {
        element(&format!("{at}.element[{j}]"), e)?;
    }
    if g.elements.iter().all(|e| e.negative) {
        return Err(Problem::new(
            at,
            "",
            format!(
                "{} has only negative elements, so it has no surface (a negative element only \
                 carves the other elements of its group)",
                group_label(g)
            ),
        ));
    }
    Ok(())
}

fn node(at: &str, n: &Node, names: &HashMap<&str, usize>) -> Result<(), Problem> {
    finite3(at, "translate", n.translate)?;
    rotation(at, "rotation", n.rotation)?;
    positive3(at, "scale", n.scale)?;
    let t = n.shape.type_name();
    match &n.shape {
        Shape::Sphere { radius } => positive(at, "radius", *radius)?,
        Shape::Box { size } => positive3(at, "size", *size)?,
        Shape::RoundedBox { size, radius } => {
            positive3(at, "size", *size)?;
            positive(at, "radius", *radius)?;
            let most = size.min_element() * 0.5;
            if *radius > most {
                return Err(Problem::new(
                    at,
                    "radius",
                    format!(
                        "radius must be at most half the smallest edge ({}), found {}",
                        fmt_f32(most),
                        fmt_f32(*radius)
                    ),
                ));
            }
        }
        Shape::Torus { major, minor } => {
            positive(at, "major", *major)?;
            positive(at, "minor", *minor)?;
        }
        Shape::Cylinder { radius, height } => {
            positive(at, "radius", *radius)?;
            positive(at, "height", *height)?;
        }
        Shape::Capsule { from, to, radius } => {
            finite3(at, "from", *from)?;
            finite3(at, "to", *to)?;
            positive(at, "radius", *radius)?;
        }
        Shape::Plane { normal, offset } => {
            finite3(at, "normal", *normal)?;
            finite(at, "offset", *offset)?;
            if normal.length() <= 1e-12 {
                return Err(Problem::new(
                    at,
                    "normal",
                    "normal must not be the zero vector".to_string(),
                ));
            }
        }
        Shape::Group { group } => {
            if !names.contains_key(group.as_str()) {
                let mut known: Vec<&str> = names.keys().copied().collect();
                known.sort_unstable();
                let list = if known.is_empty() {
                    "the scene has no named group".to_string()
                } else {
                    format!("the groups are: {}", known.join(", "))
                };
                return Err(Problem::new(
                    at,
                    "group",
                    format!("group refers to {group:?}, which is not defined; {list}"),
                ));
            }
        }
        Shape::Union { children }
        | Shape::Intersection { children }
        | Shape::Difference { children }
        | Shape::SmoothUnion { children, .. }
        | Shape::SmoothIntersection { children, .. }
        | Shape::SmoothDifference { children, .. } => {
            if let Shape::SmoothUnion { k, .. }
            | Shape::SmoothIntersection { k, .. }
            | Shape::SmoothDifference { k, .. } = &n.shape
            {
                positive(at, "k", *k)?;
            }
            if children.is_empty() {
                return Err(Problem::new(
                    at,
                    "children",
                    format!("{} {t} needs at least one entry in children", article(t)),
                ));
            }
            for (j, c) in children.iter().enumerate() {
                node(&format!("{at}.children[{j}]"), c, names)?;
            }
        }
    }
    Ok(())
}

/// Checks every value of `s`.
pub(super) fn validate(s: &Scene) -> Result<(), Problem> {
    mesh(&s.mesh)?;
    if let Some(c) = &s.camera {
        camera(c)?;
    }
    if s.groups.is_empty() && s.shapes.is_empty() {
        return Err(Problem::new(
            "",
            "",
            "the scene is empty: add a [[group]] with at least one [[group.element]], or a \
             [[shape]]"
                .to_string(),
        ));
    }
    let mut names: HashMap<&str, usize> = HashMap::new();
    for (i, g) in s.groups.iter().enumerate() {
        let at = format!("group[{i}]");
        if let Some(n) = &g.name {
            if n.trim().is_empty() {
                return Err(Problem::new(
                    &at,
                    "name",
                    "name must not be empty".to_string(),
                ));
            }
            if let Some(j) = names.insert(n.as_str(), i) {
                return Err(Problem::new(
                    &at,
                    "name",
                    format!("name {n:?} is already the name of group number {}", j + 1),
                ));
            }
        }
        group(&at, g)?;
    }
    for (i, n) in s.shapes.iter().enumerate() {
        node(&format!("shape[{i}]"), n, &names)?;
    }
    Ok(())
}

/// The parts of the scene, each with its path: the groups no shape refers to, then the
/// top-level shapes.
pub(super) fn items(s: &Scene) -> Result<Vec<(String, BoxedField)>, String> {
    let mut cx = BuildCx {
        groups: s
            .groups
            .iter()
            .map(|g| Arc::new(g.meta_group().build()))
            .collect(),
        names: s
            .groups
            .iter()
            .enumerate()
            .filter_map(|(i, g)| g.name.as_deref().map(|n| (n, i)))
            .collect(),
        used: vec![false; s.groups.len()],
    };
    let mut shapes = Vec::with_capacity(s.shapes.len());
    for (i, n) in s.shapes.iter().enumerate() {
        shapes.push((format!("shape[{i}]"), cx.node(n)?));
    }
    let mut out: Vec<(String, BoxedField)> = Vec::new();
    for (i, g) in cx.groups.iter().enumerate() {
        if !cx.used[i] {
            out.push((format!("group[{i}]"), Box::new(Arc::clone(g))));
        }
    }
    out.extend(shapes);
    Ok(out)
}

/// The union of `items`, reporting `bounds` when given.
pub(super) fn finish(items: Vec<(String, BoxedField)>, bounds: Option<Aabb>) -> BoxedField {
    let mut fields: Vec<BoxedField> = items.into_iter().map(|(_, f)| f).collect();
    let field: BoxedField = match fields.len() {
        0 => Box::new(Nothing),
        1 => fields.swap_remove(0),
        _ => Box::new(Csg::new(CsgOp::Union, fields)),
    };
    match bounds {
        Some(bounds) => Box::new(WithBounds {
            inner: field,
            bounds,
        }),
        None => field,
    }
}

struct BuildCx<'a> {
    groups: Vec<Arc<MetaGroupField>>,
    names: HashMap<&'a str, usize>,
    used: Vec<bool>,
}

impl BuildCx<'_> {
    fn node(&mut self, n: &Node) -> Result<BoxedField, String> {
        let op = |op: CsgOp, children: &[Node], cx: &mut Self| -> Result<BoxedField, String> {
            if children.is_empty() {
                return Err(format!("a {:?} node has no children", op));
            }
            let kids = children
                .iter()
                .map(|c| cx.node(c))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Box::new(Csg::new(op, kids)))
        };
        let f: BoxedField = match &n.shape {
            Shape::Sphere { radius } => Box::new(Sdf::Sphere { radius: *radius }),
            Shape::Box { size } => Box::new(Sdf::Box { half: *size * 0.5 }),
            Shape::RoundedBox { size, radius } => Box::new(Sdf::RoundedBox {
                half: *size * 0.5,
                radius: *radius,
            }),
            Shape::Torus { major, minor } => Box::new(Sdf::Torus {
                major: *major,
                minor: *minor,
            }),
            Shape::Cylinder { radius, height } => Box::new(Sdf::Cylinder {
                radius: *radius,
                half_height: *height * 0.5,
            }),
            Shape::Capsule { from, to, radius } => Box::new(Sdf::Capsule {
                a: *from,
                b: *to,
                radius: *radius,
            }),
            Shape::Plane { normal, offset } => Box::new(Sdf::Plane {
                normal: normal.normalize_or_zero(),
                offset: *offset,
            }),
            Shape::Group { group } => {
                let Some(&i) = self.names.get(group.as_str()) else {
                    return Err(format!("no group is named {group:?}"));
                };
                self.used[i] = true;
                Box::new(Arc::clone(&self.groups[i]))
            }
            Shape::Union { children } => op(CsgOp::Union, children, self)?,
            Shape::Intersection { children } => op(CsgOp::Intersection, children, self)?,
            Shape::Difference { children } => op(CsgOp::Difference, children, self)?,
            Shape::SmoothUnion { k, children } => op(CsgOp::SmoothUnion(*k), children, self)?,
            Shape::SmoothIntersection { k, children } => {
                op(CsgOp::SmoothIntersection(*k), children, self)?
            }
            Shape::SmoothDifference { k, children } => {
                op(CsgOp::SmoothDifference(*k), children, self)?
            }
        };
        if n.is_untransformed() {
            Ok(f)
        } else {
            Ok(Box::new(Transformed::new(
                f,
                n.translate,
                n.rotation,
                n.scale,
            )))
        }
    }
}

/// A field that reports the given bounds and forwards everything else.
struct WithBounds {
    inner: BoxedField,
    bounds: Aabb,
}

impl Field for WithBounds {
    fn value(&self, p: Vec3) -> f32 {
        self.inner.value(p)
    }
    fn gradient(&self, p: Vec3) -> Vec3 {
        self.inner.gradient(p)
    }
    fn bounds(&self) -> Aabb {
        self.bounds
    }
    fn range(&self, b: &Aabb) -> Interval {
        self.inner.range(b)
    }
    fn along(&self, ray: &crate::field::Ray) -> Box<dyn crate::field::RayField + '_> {
        self.inner.along(ray)
    }
    fn lipschitz(&self) -> Option<f32> {
        self.inner.lipschitz()
    }
    /// The bounds given may cut the surface: nothing is known outside them.
    fn outside_lower_bound(&self, _: f32) -> f32 {
        f32::NEG_INFINITY
    }
    fn values(&self, points: &[Vec3], out: &mut [f32]) {
        self.inner.values(points, out)
    }
    fn values_in(&self, region: &Aabb, points: &[Vec3], out: &mut [f32]) {
        self.inner.values_in(region, points, out)
    }
    fn values_on_lattice(&self, region: &Aabb, lattice: &Lattice<'_>, out: &mut [f32]) {
        self.inner.values_on_lattice(region, lattice, out)
    }
    fn seeds(&self, out: &mut Vec<Vec3>) {
        self.inner.seeds(out)
    }
    fn values_gradients_in(
        &self,
        region: &Aabb,
        points: &[Vec3],
        values: &mut [f32],
        gradients: &mut [Vec3],
    ) {
        self.inner
            .values_gradients_in(region, points, values, gradients)
    }
    fn gradients(&self, points: &[Vec3], out: &mut [Vec3]) {
        self.inner.gradients(points, out)
    }
}

/// The field of an empty scene: outside everywhere.
struct Nothing;

impl Field for Nothing {
    fn value(&self, _: Vec3) -> f32 {
        1.0
    }
    fn gradient(&self, _: Vec3) -> Vec3 {
        Vec3::ZERO
    }
    fn bounds(&self) -> Aabb {
        Aabb::EMPTY
    }
    fn range(&self, _: &Aabb) -> Interval {
        Interval::point(1.0)
    }
}
