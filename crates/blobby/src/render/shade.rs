//! Blinn–Phong shading in linear light, shadows by a second ray, sRGB out.

use super::trace::Hit;
use super::{Frame, RenderOptions};
use glam::Vec3;

/// A directional light: the unit direction towards it and its colour.
struct Light {
    dir: Vec3,
    color: Vec3,
    shadows: bool,
}

/// The lights of a picture, fixed to the camera.
pub(super) struct Lights {
    lights: [Light; 2],
}

impl Lights {
    /// A key light from the camera's upper left, slightly behind it, that casts shadows,
    /// and a weaker fill from its right.
    pub(super) fn new(frame: &Frame) -> Lights {
        let towards = |f: f32, r: f32, u: f32| {
            (-frame.forward * f + frame.right * r + frame.up * u).normalize()
        };
        Lights {
            lights: [
                Light {
                    dir: towards(0.6, -0.7, 0.9),
                    color: Vec3::splat(0.95),
                    shadows: true,
                },
                Light {
                    dir: towards(0.3, 1.0, 0.1),
                    color: Vec3::splat(0.30),
                    shadows: false,
                },
            ],
        }
    }
}

impl Lights {
    /// The unit direction towards the key light (the one that casts shadows).
    pub(super) fn key_direction(&self) -> Vec3 {
        self.lights[0].dir
    }
}

/// The colour (linear) of the surface at `hit`, seen along `dir`; `shadowed(hit, d)` says
/// whether the light from the unit direction `d` is blocked there, and `occlusion` is the
/// share of the sky it does not see (0 without ambient occlusion): it dims the ambient light
/// and the fill (which stands for light from all around).
pub(super) fn surface(
    lights: &Lights,
    hit: &Hit,
    dir: Vec3,
    opts: &RenderOptions,
    shadowed: &dyn Fn(&Hit, Vec3) -> bool,
    occlusion: f32,
) -> Vec3 {
    let n = hit.normal;
    let albedo = opts.color;
    let open = 1.0 - occlusion.clamp(0.0, 1.0);
    // Light from the sky above and the ground below.
    let mut c = albedo * (0.10 + 0.08 * n.z) * open;
    for (k, light) in lights.lights.iter().enumerate() {
        let seen = if k == 0 { 1.0 } else { 0.3 + 0.7 * open };
        let ndl = n.dot(light.dir);
        if ndl <= 0.0 {
            continue;
        }
        if light.shadows && opts.shadows && shadowed(hit, light.dir) {
            continue;
        }
        let h = (light.dir - dir).normalize_or_zero();
        let spec = n.dot(h).max(0.0).powf(48.0) * 0.35;
        c += light.color * (albedo * ndl + Vec3::splat(spec)) * seen;
    }
    c
}

/// The background at height `y` (0 at the top, 1 at the bottom of the image).
pub(super) fn background(y: f32) -> Vec3 {
    let top = Vec3::new(0.23, 0.28, 0.36);
    let bottom = Vec3::new(0.78, 0.80, 0.83);
    top + (bottom - top) * y.clamp(0.0, 1.0)
}

/// A linear colour as 8-bit sRGB.
pub(crate) fn to_srgb8(c: Vec3) -> [u8; 3] {
    let encode = |x: f32| {
        let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
        let s = if x <= 0.003_130_8 {
            12.92 * x
        } else {
            1.055 * x.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0 + 0.5) as u8
    };
    [encode(c.x), encode(c.y), encode(c.z)]
}
