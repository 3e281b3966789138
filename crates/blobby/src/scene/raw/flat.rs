//! 2D scene files: `[view]` and `[[group]]`s of circles, capsules and boxes (see
//! docs/scene-format.md, "2D scenes"). Values are checked as they are read, each error at
//! the value it names.

use super::{Fields, Item, Num, Src, read};
use crate::field::Kernel;
use crate::flat::{Element2, Group2, Kind2, Scene2};
use crate::scene::{KernelSpec, SceneError};
use glam::Vec2;

const KEYS: &[&str] = &["view", "group"];
const VIEW_KEYS: &[&str] = &["min", "max", "resolution"];
const GROUP_KEYS: &[&str] = &["kernel", "threshold", "blobbiness", "cutoff", "element"];
const ELEMENT_KEYS: &[&str] = &[
    "type",
    "center",
    "radius",
    "stiffness",
    "negative",
    "size",
    "from",
    "to",
    "rotation_deg",
];

/// The most cells along a 2D scene's longer side.
pub const MAX_RESOLUTION_2D: u32 = 16384;

struct Cx<'s> {
    src: Src<'s>,
}

impl<'s> Cx<'s> {
    fn invalid(&self, at: std::ops::Range<usize>, message: String) -> SceneError {
        let (line, column) = super::line_col(self.src.text, at.start);
        SceneError::Invalid {
            name: self.src.name.to_string(),
            line,
            column,
            message,
        }
    }

    fn finite(&self, key: &str, v: &Num) -> Result<f32, SceneError> {
        let x = *v.get_ref();
        let f = x as f32;
        if !f.is_finite() {
            return Err(self.invalid(
                v.span(),
                format!("{key} must be a finite number, found {x}"),
            ));
        }
        Ok(f)
    }

    fn positive(&self, key: &str, v: &Num) -> Result<f32, SceneError> {
        let f = self.finite(key, v)?;
        if f <= 0.0 {
            return Err(self.invalid(v.span(), format!("{key} must be positive, found {f}")));
        }
        Ok(f)
    }

    fn vec2(&self, f: &Fields<'s>, key: &str) -> Result<Option<Vec2>, SceneError> {
        let Some(a) = f.arr::<2>(key)? else {
            return Ok(None);
        };
        let [x, y] = a.get_ref();
        Ok(Some(Vec2::new(self.finite(key, x)?, self.finite(key, y)?)))
    }

    fn scene(&self) -> Result<Scene2, SceneError> {
        let root = self.src.doc.root_item();
        let f = self.src.fields("the scene", root, KEYS)?;
        let (mut view, mut resolution) = (None, None);
        if let Some(item) = f.get("view") {
            let v = self.src.fields("view", item, VIEW_KEYS)?;
            let min = self.vec2(&v, "min")?.ok_or_else(|| v.missing("min"))?;
            let max = self.vec2(&v, "max")?.ok_or_else(|| v.missing("max"))?;
            if !(min.x < max.x && min.y < max.y) {
                let at = v.get("max").map_or(v.span.clone(), |i| i.span.range());
                return Err(self.invalid(
                    at,
                    format!("view max {max} must be above min {min} on both axes"),
                ));
            }
            view = Some((min, max));
            if let Some(n) = v.num("resolution")? {
                let r = *n.get_ref();
                if r.fract() != 0.0 || !(1.0..=MAX_RESOLUTION_2D as f64).contains(&r) {
                    return Err(self.invalid(
                        n.span(),
                        format!(
                            "resolution is the number of cells along the view's longer side, \
                             1 to {MAX_RESOLUTION_2D}, found {r}"
                        ),
                    ));
                }
                resolution = Some(r as u32);
            }
        }
        let groups_in = f.list("group")?;
        let items = groups_in.as_ref().map_or(&[][..], |l| *l.get_ref());
        if items.is_empty() {
            return Err(self.src.syntax(
                0,
                "the 2D scene is empty: add a [[group]] with at least one [[group.element]]".into(),
            ));
        }
        let mut groups = Vec::with_capacity(items.len());
        for item in items {
            groups.push(self.group(item)?);
        }
        Ok(Scene2 {
            groups,
            view,
            resolution,
        })
    }

    fn group(&self, item: &'s Item) -> Result<Group2, SceneError> {
        let f = self.src.fields("group", item, GROUP_KEYS)?;
        let name = f.string("kernel")?;
        let kernel = match name.as_ref().map(|s| *s.get_ref()) {
            None | Some("blender") => Kernel::Blender,
            Some("wyvill") => Kernel::Wyvill,
            Some("osaka") => Kernel::Osaka,
            Some("blinn") => Kernel::Blinn {
                blobbiness: match f.num("blobbiness")? {
                    Some(b) => self.positive("blobbiness", &b)?,
                    None => KernelSpec::DEFAULT_BLOBBINESS,
                },
            },
            Some("inverse-square") => Kernel::InverseSquare {
                cutoff: match f.num("cutoff")? {
                    Some(c) => self.positive("cutoff", &c)?,
                    None => KernelSpec::DEFAULT_CUTOFF,
                },
            },
            Some(other) => {
                let at = name.as_ref().expect("named").span();
                return Err(self.invalid(
                    at,
                    format!(
                        "unknown kernel {other:?}; expected one of: blender, blinn, wyvill, \
                         osaka, inverse-square"
                    ),
                ));
            }
        };
        let threshold = match f.num("threshold")? {
            Some(t) => self.positive("threshold", &t)?,
            None => 0.6,
        };
        let list = f.list("element")?;
        let items = list.as_ref().map_or(&[][..], |l| *l.get_ref());
        if items.is_empty() {
            return Err(self.invalid(
                f.span.clone(),
                "a group needs at least one [[group.element]]".into(),
            ));
        }
        let mut elements = Vec::with_capacity(items.len());
        for e in items {
            elements.push(self.element(e)?);
        }
        if elements.iter().all(|e| e.negative) {
            return Err(self.invalid(
                f.span.clone(),
                "every element of this group is negative: it has no inside".into(),
            ));
        }
        Ok(Group2 {
            kernel,
            threshold,
            elements,
        })
    }

    fn element(&self, item: &'s Item) -> Result<Element2, SceneError> {
        let f = self.src.fields("element", item, ELEMENT_KEYS)?;
        let kind_name = f.string("type")?;
        let kind = match kind_name.as_ref().map(|s| *s.get_ref()) {
            None | Some("circle") => Kind2::Circle,
            Some("capsule") => Kind2::Capsule,
            Some("box") => Kind2::Box,
            Some(other) => {
                return Err(self.invalid(
                    kind_name.as_ref().expect("named").span(),
                    format!("unknown 2D element type {other:?}; expected circle, capsule or box"),
                ));
            }
        };
        let refuse = |key: &str, why: &str| -> Result<(), SceneError> {
            match f.get(key) {
                Some(i) => Err(self.invalid(i.span.range(), format!("{key} {why}"))),
                None => Ok(()),
            }
        };
        let radius = match f.num("radius")? {
            Some(r) => self.positive("radius", &r)?,
            None => 1.0,
        };
        let stiffness = match f.num("stiffness")? {
            Some(s) => self.positive("stiffness", &s)?,
            None => 2.0,
        };
        let negative = f.boolean("negative")?.unwrap_or(false);
        let angle = match f.num("rotation_deg")? {
            Some(a) => self.finite("rotation_deg", &a)?.to_radians(),
            None => 0.0,
        };
        let mut e = Element2 {
            kind,
            center: Vec2::ZERO,
            radius,
            size: Vec2::ZERO,
            angle,
            stiffness,
            negative,
        };
        match kind {
            Kind2::Capsule => {
                refuse("center", "is not a capsule's: give from and to")?;
                refuse("size", "is not a capsule's: give from and to")?;
                refuse(
                    "rotation_deg",
                    "is not a capsule's: its from and to place it",
                )?;
                let from = self.vec2(&f, "from")?.ok_or_else(|| f.missing("from"))?;
                let to = self.vec2(&f, "to")?.ok_or_else(|| f.missing("to"))?;
                let axis = to - from;
                e.center = 0.5 * (from + to);
                e.size = Vec2::new(0.5 * axis.length(), 0.0);
                e.angle = axis.y.atan2(axis.x);
            }
            Kind2::Circle | Kind2::Box => {
                refuse("from", "is a capsule's end, not a circle's or a box's")?;
                refuse("to", "is a capsule's end, not a circle's or a box's")?;
                e.center = self.vec2(&f, "center")?.unwrap_or(Vec2::ZERO);
                if kind == Kind2::Box {
                    let size = self.vec2(&f, "size")?.ok_or_else(|| f.missing("size"))?;
                    if size.min_element() < 0.0 {
                        let at = f.get("size").expect("read").span.range();
                        return Err(self.invalid(at, format!("size {size} must not be negative")));
                    }
                    e.size = size;
                } else {
                    refuse(
                        "size",
                        "is a box's half-extents: a circle has a radius only",
                    )?;
                }
            }
        }
        Ok(e)
    }
}

/// Parses and checks a 2D scene; `name` is what errors call it.
pub(in crate::scene) fn parse(text: &str, name: &str) -> Result<Scene2, SceneError> {
    let doc = read(text, name)?;
    let src = Src {
        name,
        text,
        doc: &doc,
    };
    Cx { src }.scene()
}
