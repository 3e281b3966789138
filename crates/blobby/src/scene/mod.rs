//! Scene files: a TOML description of metaball groups, signed-distance primitives and CSG,
//! parsed into a validated [`Scene`] and built into a [`Field`].
//!
//! The format is documented in `docs/scene-format.md`. In short:
//!
//! ```toml
//! [mesh]
//! resolution = 96                # cells along the longest axis (or cell_size = 0.05)
//!
//! [[group]]                      # a metaball group
//! name = "body"
//! kernel = "blender"             # blender | blinn | wyvill | osaka | inverse-square
//! threshold = 0.6
//!
//! [[group.element]]
//! type = "ball"                  # ball | capsule (tube) | plane | ellipsoid | cube
//! center = [0, 0, 0]
//! radius = 2.0
//!
//! [[shape]]                      # an SDF primitive, a group reference or a CSG operation
//! type = "smooth-difference"
//! k = 0.2
//! children = [
//!   { type = "group", group = "body" },
//!   { type = "sphere", radius = 0.8, translate = [0, 0, 1.2] },
//! ]
//! ```
//!
//! The scene's surface is the union of every `[[shape]]` and of every group that no shape
//! refers to.
//!
//! ```
//! let scene = blobby::scene::parse(
//!     "[[group]]\n[[group.element]]\nradius = 2.0\n",
//!     "inline.toml",
//! )
//! .unwrap();
//! let field = scene.build().unwrap();
//! assert!(field.value(glam::Vec3::ZERO) < 0.0);
//!
//! let err = blobby::scene::parse("[[group]]\n[[group.element]]\nradius = -1\n", "bad.toml")
//!     .unwrap_err();
//! assert_eq!(err.to_string(), "bad.toml:3:10: radius must be > 0, found -1");
//! ```
//!
//! Every error of [`parse`] and [`load`] names the file, the line and the column (1-based) of
//! the offending value, as `file:line:column: message`.

mod build;
mod document;
mod elements;
mod raw;

use crate::field::{Aabb, Field, Kernel, MetaElement, MetaKind};
use crate::grid::Resolution;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Cells along the longest axis used when a scene's `[mesh]` table gives no resolution.
pub const DEFAULT_RESOLUTION: u32 = 128;

/// The largest `resolution` a scene may ask for.
pub const MAX_RESOLUTION: u32 = 65536;

/// Largest accepted stiffness (Blender's cap).
pub const MAX_STIFFNESS: f32 = 10.0;

/// Errors from reading, parsing, validating or building a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML, or does not match the scene schema (an unknown key, a
    /// value of the wrong type, a missing required key).
    #[error("{name}:{line}:{column}: {message}")]
    Syntax {
        /// The file name (or the name given to [`parse`]).
        name: String,
        /// 1-based line.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A value is out of range or inconsistent with the rest of the scene.
    #[error("{name}:{line}:{column}: {message}")]
    Invalid {
        /// The file name (or the name given to [`parse`]).
        name: String,
        /// 1-based line.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A [`Scene`] that did not come from text (built in code or deserialised from another
    /// format) is invalid. There is no line to point at: the message names the value by its
    /// path in the scene, such as `group[0].element[3].radius`.
    #[error("{name}: {message}")]
    Model {
        /// The scene's [`Scene::source`], or `<scene>` when it has none.
        name: String,
        /// What is wrong, starting with the path of the value.
        message: String,
    },
}

impl SceneError {
    /// The 1-based line and column of the error, when it has a location in a text.
    pub fn location(&self) -> Option<(usize, usize)> {
        match self {
            SceneError::Syntax { line, column, .. } | SceneError::Invalid { line, column, .. } => {
                Some((*line, *column))
            }
            _ => None,
        }
    }
}

/// A parsed, validated scene.
///
/// Defaults are filled in (a group's kernel and threshold, an element's radius and
/// stiffness...), rotations are unit quaternions and a capsule given by its end points is
/// stored as a centre, a rotation and a half-length. Serialising a scene (with `toml`) gives a
/// scene file that parses back to the same scene.
///
/// [`parse`] and [`load`] check every value; a scene built in code or deserialised from
/// another format is checked by [`Scene::validate`] (which [`Scene::build`] calls).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Meshing defaults (`[mesh]`).
    #[serde(default, skip_serializing_if = "MeshSettings::is_empty")]
    pub mesh: MeshSettings,
    /// Metaball groups (`[[group]]`), in file order.
    #[serde(default, rename = "group", skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<Group>,
    /// Top-level shapes (`[[shape]]`), in file order.
    #[serde(default, rename = "shape", skip_serializing_if = "Vec::is_empty")]
    pub shapes: Vec<Node>,
    /// The camera of `blobby render` (`[camera]`); none frames the scene.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSettings>,
    /// The name errors refer to: the file's path for [`load`], the name given to [`parse`].
    #[serde(skip)]
    pub source: String,
}

/// The `[mesh]` table: meshing defaults. At most one of `resolution` and `cell_size`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSettings {
    /// Cells along the longest axis of the bounds (1 to [`MAX_RESOLUTION`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution: Option<u32>,
    /// Edge of the cubic cells, in scene units (> 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_size: Option<f32>,
    /// The box to mesh, replacing the bounds of the scene's field.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<Bounds>,
}

impl MeshSettings {
    fn is_empty(&self) -> bool {
        *self == MeshSettings::default()
    }
}

/// The `[camera]` table: a pinhole camera for pictures of the scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    /// Where the camera is.
    pub eye: Vec3,
    /// The point at the picture's centre.
    pub target: Vec3,
    /// Which way is up (default z, as in Blender); need not be square to the view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up: Option<Vec3>,
    /// The vertical field of view in degrees, more than 0 and less than 179 (default 35).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fov: Option<f32>,
}

impl CameraSettings {
    /// The default up direction.
    pub const UP: Vec3 = Vec3::Z;
    /// The default vertical field of view, in degrees.
    pub const FOV: f32 = 35.0;

    /// The camera, defaults filled in.
    pub fn camera(&self) -> crate::render::Camera {
        crate::render::Camera {
            eye: self.eye,
            target: self.target,
            up: self.up.unwrap_or(Self::UP),
            fov_y: self.fov.unwrap_or(Self::FOV),
        }
    }
}

/// An axis-aligned box given by its corners (`min < max` on every axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

/// A metaball group (`[[group]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Group {
    /// The name shapes refer to it by (unique, non-empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The kernel, with its parameter.
    #[serde(flatten)]
    pub kernel: KernelSpec,
    /// The iso level of the summed contributions (> 0).
    #[serde(default = "default_threshold")]
    pub threshold: f32,
    /// The elements (at least one, and at least one not negative).
    #[serde(default, rename = "element")]
    pub elements: Vec<Element>,
}

fn default_threshold() -> f32 {
    0.6
}

impl Group {
    /// The group as a [`crate::field::MetaGroup`] (not validated: see [`Scene::validate`]).
    pub fn meta_group(&self) -> crate::field::MetaGroup {
        let mut g = crate::field::MetaGroup::new(self.kernel.kernel(), self.threshold);
        for e in &self.elements {
            g.push(e.meta_element());
        }
        g
    }
}

/// A group's kernel: the `kernel` key and its parameter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kernel", rename_all = "kebab-case")]
pub enum KernelSpec {
    /// Blender's `(1 - r²/R²)³`.
    Blender,
    /// Blinn's Gaussian blobby model.
    Blinn {
        /// Blinn's blobbiness `B` (> 0; larger is tighter).
        blobbiness: f32,
    },
    /// Wyvill's soft objects.
    Wyvill,
    /// Nishimura's (Osaka) piecewise quadratic metaballs.
    Osaka,
    /// The inverse-square field cut off at `cutoff * radius`.
    InverseSquare {
        /// Cut-off distance in units of the element's radius (> 1).
        cutoff: f32,
    },
}

impl KernelSpec {
    /// Blinn's default blobbiness.
    pub const DEFAULT_BLOBBINESS: f32 = 3.0;
    /// The inverse-square kernel's default cut-off.
    pub const DEFAULT_CUTOFF: f32 = 3.0;

    /// The field module's kernel.
    pub fn kernel(&self) -> Kernel {
        match *self {
            KernelSpec::Blender => Kernel::Blender,
            KernelSpec::Blinn { blobbiness } => Kernel::Blinn { blobbiness },
            KernelSpec::Wyvill => Kernel::Wyvill,
            KernelSpec::Osaka => Kernel::Osaka,
            KernelSpec::InverseSquare { cutoff } => Kernel::InverseSquare { cutoff },
        }
    }
}

/// The five metaball element types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElementType {
    /// A point.
    #[default]
    Ball,
    /// A segment along the local x axis, half-length `size.x` (Blender's "tube").
    #[serde(alias = "tube")]
    Capsule,
    /// A rectangle in the local xy plane, half-extents `size.x` by `size.y`.
    Plane,
    /// An ellipsoid with semi-axis factors `size`.
    Ellipsoid,
    /// A box with half-extents `size`.
    Cube,
}

impl ElementType {
    /// The field module's element kind.
    pub fn kind(self) -> MetaKind {
        match self {
            ElementType::Ball => MetaKind::Ball,
            ElementType::Capsule => MetaKind::Capsule,
            ElementType::Plane => MetaKind::Plane,
            ElementType::Ellipsoid => MetaKind::Ellipsoid,
            ElementType::Cube => MetaKind::Cube,
        }
    }

    /// Blender's default `size` for this type: 1 on every axis, ellipsoid `(1.2, 0.8, 1.0)`.
    pub fn default_size(self) -> Vec3 {
        MetaElement::new(self.kind(), Vec3::ZERO).size
    }

    /// The name used in scene files.
    pub fn name(self) -> &'static str {
        match self {
            ElementType::Ball => "ball",
            ElementType::Capsule => "capsule",
            ElementType::Plane => "plane",
            ElementType::Ellipsoid => "ellipsoid",
            ElementType::Cube => "cube",
        }
    }
}

/// One metaball element (`[[group.element]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Element {
    /// The type.
    #[serde(default, rename = "type")]
    pub kind: ElementType,
    /// Centre, in scene units.
    #[serde(default)]
    pub center: Vec3,
    /// Orientation (a unit quaternion; written `[w, x, y, z]`).
    #[serde(default, with = "wxyz", skip_serializing_if = "is_identity")]
    pub rotation: Quat,
    /// Radius of influence (> 0).
    #[serde(default = "default_radius")]
    pub radius: f32,
    /// Strength, in `(0, 10]`.
    #[serde(default = "default_stiffness")]
    pub stiffness: f32,
    /// Type-specific sizes (each > 0); `None` for a ball, or for Blender's defaults
    /// ([`ElementType::default_size`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<Vec3>,
    /// A negative element subtracts its contribution.
    #[serde(default, skip_serializing_if = "is_false")]
    pub negative: bool,
}

fn default_radius() -> f32 {
    2.0
}

fn default_stiffness() -> f32 {
    2.0
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_identity(q: &Quat) -> bool {
    *q == Quat::IDENTITY
}

fn is_zero(v: &Vec3) -> bool {
    *v == Vec3::ZERO
}

fn is_one(v: &Vec3) -> bool {
    *v == Vec3::ONE
}

fn one() -> Vec3 {
    Vec3::ONE
}

impl Element {
    /// A ball with Blender's defaults (radius 2, stiffness 2).
    pub fn ball(center: Vec3) -> Self {
        Self {
            kind: ElementType::Ball,
            center,
            rotation: Quat::IDENTITY,
            radius: default_radius(),
            stiffness: default_stiffness(),
            size: None,
            negative: false,
        }
    }

    /// The sizes in effect: `size`, or the type's default.
    pub fn effective_size(&self) -> Vec3 {
        self.size.unwrap_or_else(|| self.kind.default_size())
    }

    /// The field module's element (rotation normalised).
    pub fn meta_element(&self) -> MetaElement {
        MetaElement {
            kind: self.kind.kind(),
            center: self.center,
            rotation: self.rotation.normalize(),
            radius: self.radius,
            stiffness: self.stiffness,
            size: self.effective_size(),
            negative: self.negative,
        }
    }
}

/// A node of the shape tree (`[[shape]]`, or an entry of an operation's `children`): a
/// shape placed by a transform. The local frame is scaled, then rotated, then translated:
/// `world = translate + rotation * (scale * local)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// What the node is.
    #[serde(flatten)]
    pub shape: Shape,
    /// Translation.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub translate: Vec3,
    /// Rotation (a unit quaternion; written `[w, x, y, z]`).
    #[serde(default, with = "wxyz", skip_serializing_if = "is_identity")]
    pub rotation: Quat,
    /// Scale per axis (each > 0).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub scale: Vec3,
}

impl Node {
    /// `shape` with no transform.
    pub fn new(shape: Shape) -> Self {
        Self {
            translate: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
            shape,
        }
    }

    /// True when the transform is the identity.
    pub fn is_untransformed(&self) -> bool {
        self.translate == Vec3::ZERO && self.rotation == Quat::IDENTITY && self.scale == Vec3::ONE
    }
}

/// What a [`Node`] is: a signed-distance primitive (centred at the origin), a reference to a
/// metaball group, or a CSG operation over child nodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Shape {
    /// A sphere.
    Sphere {
        /// Radius (> 0).
        radius: f32,
    },
    /// A box.
    Box {
        /// Edge lengths (full extents, each > 0).
        size: Vec3,
    },
    /// A box with rounded edges.
    RoundedBox {
        /// Edge lengths (full extents, each > 0).
        size: Vec3,
        /// Rounding radius (> 0, at most half the smallest edge).
        radius: f32,
    },
    /// A torus around the y axis.
    Torus {
        /// Distance from the centre to the tube's centre line (> 0).
        major: f32,
        /// Tube radius (> 0).
        minor: f32,
    },
    /// A capped cylinder along the y axis.
    Cylinder {
        /// Radius (> 0).
        radius: f32,
        /// Height (full, > 0).
        height: f32,
    },
    /// The segment `from`-`to` swept by a sphere.
    Capsule {
        /// First end.
        from: Vec3,
        /// Second end.
        to: Vec3,
        /// Radius (> 0).
        radius: f32,
    },
    /// The half-space `normal . p <= offset` (unbounded: the scene needs `[mesh]` bounds).
    Plane {
        /// Outward normal (non-zero; normalised when built).
        normal: Vec3,
        /// Offset along the normal.
        #[serde(default)]
        offset: f32,
    },
    /// The metaball group of this name.
    Group {
        /// The group's name.
        group: String,
    },
    /// Union of the children.
    Union {
        /// Operands (at least one).
        children: Vec<Node>,
    },
    /// Intersection of the children.
    Intersection {
        /// Operands (at least one).
        children: Vec<Node>,
    },
    /// The first child minus the others.
    Difference {
        /// Operands (at least one).
        children: Vec<Node>,
    },
    /// Smooth union with blend radius `k`.
    SmoothUnion {
        /// Blend radius (> 0, in field units).
        k: f32,
        /// Operands (at least one).
        children: Vec<Node>,
    },
    /// Smooth intersection with blend radius `k`.
    SmoothIntersection {
        /// Blend radius (> 0, in field units).
        k: f32,
        /// Operands (at least one).
        children: Vec<Node>,
    },
    /// The first child minus the others, smoothly, with blend radius `k`.
    SmoothDifference {
        /// Blend radius (> 0, in field units).
        k: f32,
        /// Operands (at least one).
        children: Vec<Node>,
    },
}

impl Shape {
    /// The operands of an operation; empty for a primitive or a group reference.
    pub fn children(&self) -> &[Node] {
        match self {
            Shape::Union { children }
            | Shape::Intersection { children }
            | Shape::Difference { children }
            | Shape::SmoothUnion { children, .. }
            | Shape::SmoothIntersection { children, .. }
            | Shape::SmoothDifference { children, .. } => children,
            _ => &[],
        }
    }

    /// The name used as `type` in scene files.
    pub fn type_name(&self) -> &'static str {
        match self {
            Shape::Sphere { .. } => "sphere",
            Shape::Box { .. } => "box",
            Shape::RoundedBox { .. } => "rounded-box",
            Shape::Torus { .. } => "torus",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Capsule { .. } => "capsule",
            Shape::Plane { .. } => "plane",
            Shape::Group { .. } => "group",
            Shape::Union { .. } => "union",
            Shape::Intersection { .. } => "intersection",
            Shape::Difference { .. } => "difference",
            Shape::SmoothUnion { .. } => "smooth-union",
            Shape::SmoothIntersection { .. } => "smooth-intersection",
            Shape::SmoothDifference { .. } => "smooth-difference",
        }
    }
}

/// Quaternions as `[w, x, y, z]` (glam's own order is `[x, y, z, w]`).
mod wxyz {
    use glam::Quat;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(q: &Quat, s: S) -> Result<S::Ok, S::Error> {
        [q.w, q.x, q.y, q.z].serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Quat, D::Error> {
        let [w, x, y, z] = <[f32; 4]>::deserialize(d)?;
        Ok(Quat::from_xyzw(x, y, z, w))
    }
}

/// Reads and parses the scene file at `path` (errors name the file as `path` displays).
///
/// The file's size is checked against the memory budget first: parsing TOML takes about
/// [`TOML_MEMORY_FACTOR`] times the text (large element lists belong in an `element_file`).
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let text = read_text(path)?;
    raw::parse(&text, &path.display().to_string(), Some(path))
}

/// The text of a scene file, its size checked against the memory budget first.
fn read_text(path: &Path) -> Result<String, SceneError> {
    use std::io::Read;
    let read_err = |source| SceneError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mut file = crate::limits::open_regular(path).map_err(read_err)?;
    let len = file.metadata().map_err(read_err)?.len();
    check_text_size(len, &path.display().to_string())?;
    let mut text = String::new();
    file.read_to_string(&mut text).map_err(read_err)?;
    Ok(text)
}

/// Reads a 2D scene file (circles, capsules and boxes; see docs/scene-format.md, "2D
/// scenes").
pub fn load_2d(path: &Path) -> Result<crate::flat::Scene2, SceneError> {
    let text = read_text(path)?;
    raw::flat::parse(&text, &path.display().to_string())
}

/// Parses a 2D scene from text; `name` is what errors call it.
pub fn parse_2d(text: &str, name: &str) -> Result<crate::flat::Scene2, SceneError> {
    raw::flat::parse(text, name)
}

/// Memory that reading a scene may take at its peak, in multiples of its text (the text, its
/// TOML tree, the scene and the field validation builds; measured 8 to 12.4, the most for many
/// small groups: see docs/PERFORMANCE.md).
pub const TOML_MEMORY_FACTOR: u64 = 16;

/// Refuses a scene text whose parsing would not fit in the memory budget.
pub fn check_text_size(len: u64, name: &str) -> Result<(), SceneError> {
    crate::limits::check_memory(len.saturating_mul(TOML_MEMORY_FACTOR), || {
        format!(
            "parsing the {} scene {name} (about {TOML_MEMORY_FACTOR} times its size; long \
                 element lists belong in an element_file)",
            crate::grid::human_bytes(len as f64)
        )
    })
    .map_err(|e| SceneError::Read {
        path: PathBuf::from(name),
        source: std::io::Error::new(std::io::ErrorKind::OutOfMemory, e),
    })
}

/// Parses and validates a scene from `text`; `name` is the file name errors refer to. An
/// `element_file` is found in the current folder.
pub fn parse(text: &str, name: &str) -> Result<Scene, SceneError> {
    check_text_size(text.len() as u64, name)?;
    raw::parse(text, name, None)
}

impl Scene {
    /// The scene's field: the union of its top-level shapes and of the groups no shape
    /// refers to. When `[mesh]` gives bounds, the field reports them as its bounds.
    pub fn build(&self) -> Result<Box<dyn Field>, SceneError> {
        self.validate()?;
        let items = build::items(self).map_err(|m| self.model_error(m))?;
        Ok(build::finish(items, self.bounds()))
    }

    /// Checks every value of the scene (what [`parse`] checks, less what only the text shows,
    /// such as unknown keys).
    pub fn validate(&self) -> Result<(), SceneError> {
        build::validate(self).map_err(|p| self.model_error(p.model_message()))
    }

    fn model_error(&self, message: String) -> SceneError {
        SceneError::Model {
            name: if self.source.is_empty() {
                "<scene>".to_string()
            } else {
                self.source.clone()
            },
            message,
        }
    }

    /// The resolution the scene asks for in `[mesh]`, if any.
    pub fn resolution(&self) -> Option<Resolution> {
        match (self.mesh.resolution, self.mesh.cell_size) {
            (Some(n), _) => Some(Resolution::Cells(n)),
            (None, Some(h)) => Some(Resolution::CellSize(h)),
            (None, None) => None,
        }
    }

    /// [`Scene::resolution`], or [`DEFAULT_RESOLUTION`] cells along the longest axis.
    pub fn resolution_or_default(&self) -> Resolution {
        self.resolution()
            .unwrap_or(Resolution::Cells(DEFAULT_RESOLUTION))
    }

    /// The bounds given in `[mesh]`, if any.
    pub fn bounds(&self) -> Option<Aabb> {
        self.mesh.bounds.map(|b| Aabb::new(b.min, b.max))
    }

    /// The number of metaball elements over all groups.
    pub fn element_count(&self) -> usize {
        self.groups.iter().map(|g| g.elements.len()).sum()
    }

    /// The group named `name`.
    pub fn group(&self, name: &str) -> Option<&Group> {
        self.groups.iter().find(|g| g.name.as_deref() == Some(name))
    }
}

#[cfg(test)]
mod tests {
    use super::raw::line_col;
    use super::*;

    #[test]
    fn line_col_counts_characters_from_one() {
        let t = "ab\nçd = 1\r\nx";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 2), (1, 3));
        assert_eq!(line_col(t, 3), (2, 1));
        // "ç" is two bytes: the byte after it is column 2.
        assert_eq!(line_col(t, 5), (2, 2));
        // Inside a character, and past the end.
        assert_eq!(line_col(t, 4), (2, 1));
        assert_eq!(line_col(t, 100), (3, 2));
    }

    #[test]
    fn errors_display_as_file_line_column() {
        let e = parse("[[group]]\n[[group.element]]\nradius = 0\n", "s.toml").unwrap_err();
        assert!(matches!(
            e,
            SceneError::Invalid {
                line: 3,
                column: 10,
                ..
            }
        ));
        assert_eq!(e.to_string(), "s.toml:3:10: radius must be > 0, found 0");
        let e = parse("[[group]]\nradius = 1\n", "s.toml").unwrap_err();
        assert!(
            matches!(
                e,
                SceneError::Syntax {
                    line: 2,
                    column: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("unknown field `radius`"));
    }

    #[test]
    fn type_errors_name_the_key() {
        let e = parse("[[shape]]\ntype = \"sphere\"\nradius = true\n", "s.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml:3:10: radius: invalid type: boolean `true`, expected a number"
        );
        let e = parse("[[shape]]\n{ type = 1 }\n", "s.toml").unwrap_err();
        assert_eq!(e.location(), Some((2, 1)));
    }

    #[test]
    fn a_minimal_scene() {
        let s = parse("[[group]]\n[[group.element]]\n", "s.toml").unwrap();
        assert_eq!(s.element_count(), 1);
        assert_eq!(s.source, "s.toml");
        assert!(s.group("x").is_none());
        let f = s.build().unwrap();
        // Blender's defaults: radius 2, stiffness 2, threshold 0.6.
        assert!((f.value(Vec3::ZERO) - (0.6 - 2.0)).abs() < 1e-6);
        assert_eq!(f.value(Vec3::new(2.5, 0.0, 0.0)), 0.6);
    }
}
