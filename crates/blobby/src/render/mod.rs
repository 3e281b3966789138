//! Pictures of fields: rays cast against the field itself, no mesh.
//!
//! - **Rays** ([`trace`]): each ray is clipped to the field's bounds, then cut into segments
//!   front to back; a segment whose conservative value range ([`Field::range`] over its
//!   box) is positive holds no surface and is skipped whole, any other is halved until it is
//!   under the pixel's footprint (segments over a 32nd of the scene are halved unasked), where
//!   a change of sign is refined to the crossing by the Illinois variant of regula falsi. A
//!   surface thinner than a pixel's footprint whose samples never change sign is not drawn.
//!   Where the field is a distance bound ([`Field::lipschitz`]: SDF primitives and their
//!   CSG), rays sphere-trace instead: steps of `value / L`, never under half the footprint.
//!   A metaball group's rays visit only the elements whose support they cross
//!   ([`Field::along`]).
//! - **Shading** ([`shade`]): the normal is the field's gradient; Blinn–Phong with a key
//!   and a fill light (directional, from the camera's upper left and right), shadows from
//!   the key light by a second ray, an ambient term, on a soft background; colours are mixed
//!   in linear light and written as sRGB.
//! - **Antialiasing**: `n × n` samples per pixel on a regular grid inside it (so a picture is
//!   the same, to the byte, with one thread or many); rows run in parallel.
//! - **Camera** ([`Camera`]): eye, target, up and vertical field of view; by default it
//!   frames the part of the field's bounds where the surface may be, from the front, right
//!   and above (scenes are z-up, as in Blender).

mod raster;
mod shade;
mod trace;
mod volume;

pub use raster::{mesh_bounds, render_mesh};
pub use trace::{Hit, Tracer};
pub use volume::{Scan, ScanField, TransferFunction, VolumeStyle, render_volume};

pub(crate) use shade::to_srgb8;

use crate::field::{Aabb, Field};
use glam::Vec3;
use std::io::Write;
use thiserror::Error;

/// The largest image side.
pub const MAX_SIDE: u32 = 16384;
/// The most pixels in one image (64 megapixels).
pub const MAX_PIXELS: u64 = 1 << 26;
/// The most samples per pixel along each axis (16 × 16).
pub const MAX_SAMPLES: u32 = 16;
/// The most ambient occlusion rays per sample.
pub const MAX_AO_RAYS: u32 = 256;

/// What went wrong.
#[derive(Debug, Error)]
pub enum RenderError {
    /// The options or the scene cannot give a picture (the message says why).
    #[error("{0}")]
    Input(String),
    /// The image would not fit in the memory budget.
    #[error(transparent)]
    Memory(#[from] crate::limits::MemoryError),
    /// Writing the image failed.
    #[error("writing the image: {0}")]
    Io(#[from] std::io::Error),
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Where it is.
    pub eye: Vec3,
    /// The point at the image's centre.
    pub target: Vec3,
    /// Which way is up (need not be orthogonal to the view direction).
    pub up: Vec3,
    /// The vertical field of view, in degrees (0 to 179).
    pub fov_y: f32,
}

impl Camera {
    /// A camera that frames `bounds` (finite) in an image of `aspect` (width over height):
    /// from the front, right and above, z up, 35 degrees vertically, the bounding sphere
    /// just inside the narrower side.
    pub fn framing(bounds: &Aabb, aspect: f32) -> Camera {
        let centre = bounds.center();
        let radius = (bounds.size().length() * 0.5).max(1e-6);
        let fov_y = 35.0f32;
        let half_y = (fov_y.to_radians() * 0.5).tan();
        let half = half_y.min(half_y * aspect.max(1e-3));
        let distance = radius * (1.0 + half * half).sqrt() / half * 1.02;
        let dir = Vec3::new(0.55, -1.0, 0.45).normalize();
        Camera {
            eye: centre + dir * distance,
            target: centre,
            up: Vec3::Z,
            fov_y,
        }
    }

    /// The camera turned by `angle` radians about the line through its target along its
    /// up direction (a turntable: frame `k` of `n` is `orbit(2π k / n)`).
    pub fn orbit(&self, angle: f32) -> Camera {
        let axis = self.up.normalize_or_zero();
        let q = glam::Quat::from_axis_angle(axis, angle);
        Camera {
            eye: self.target + q * (self.eye - self.target),
            ..*self
        }
    }
}

/// A camera's basis for one image size.
#[derive(Clone, Copy)]
pub(crate) struct Frame {
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    half_x: f32,
    half_y: f32,
    w: f32,
    h: f32,
}

impl Frame {
    fn new(camera: &Camera, w: u32, h: u32) -> Frame {
        let forward = (camera.target - camera.eye).normalize();
        let right = forward.cross(camera.up).normalize();
        let up = right.cross(forward);
        let half_y = (camera.fov_y.to_radians() * 0.5).tan();
        Frame {
            forward,
            right,
            up,
            half_x: half_y * w as f32 / h as f32,
            half_y,
            w: w as f32,
            h: h as f32,
        }
    }
}

/// How to render.
#[derive(Clone)]
pub struct RenderOptions {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Samples per pixel along each axis (`n × n` in all).
    pub samples: u32,
    /// The camera; `None` frames the field's bounds.
    pub camera: Option<Camera>,
    /// Shadows from the key light.
    pub shadows: bool,
    /// Rays a sample casts for ambient occlusion (0 to [`MAX_AO_RAYS`]; 0, the default, for
    /// none): each hit dims its ambient and fill light by the share of them that meet the
    /// surface within a tenth of the camera's distance to its target. Ray casting only.
    pub ambient_occlusion: u32,
    /// The surface's colour (linear RGB).
    pub color: Vec3,
    /// Sphere tracing where the field is a distance bound ([`Field::lipschitz`]); off, rays
    /// always go by value ranges (to compare the two).
    pub sphere_tracing: bool,
    /// Called now and then from worker threads with `(rows done, rows in all)`.
    pub progress: Option<crate::extract::Progress>,
}

impl std::fmt::Debug for RenderOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RenderOptions")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("samples", &self.samples)
            .field("camera", &self.camera)
            .field("shadows", &self.shadows)
            .field("ambient_occlusion", &self.ambient_occlusion)
            .field("color", &self.color)
            .field("sphere_tracing", &self.sphere_tracing)
            .finish_non_exhaustive()
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 800,
            height: 600,
            samples: 2,
            camera: None,
            shadows: true,
            ambient_occlusion: 0,
            color: Vec3::new(0.62, 0.66, 0.74),
            sphere_tracing: true,
            progress: None,
        }
    }
}

/// A rendered image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// 8-bit sRGB, rows from the top, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
    /// Per pixel, the share of its samples that hit the surface (0 to 1).
    pub coverage: Vec<f32>,
    /// Per pixel, the mean distance from the eye of its samples that hit (infinite where
    /// none did).
    pub depth: Vec<f32>,
    /// Per pixel, the mean unit normal of its samples that hit (zero where none did).
    pub normals: Vec<Vec3>,
}

impl Image {
    /// Writes the image as an 8-bit RGB PNG.
    pub fn write_png(&self, w: &mut dyn Write) -> Result<(), RenderError> {
        write_png(
            w,
            self.width,
            self.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &self.rgb,
        )
    }

    /// Writes the depth as a 16-bit grey PNG: white at the nearest surface, black at the
    /// farthest and where nothing was hit.
    pub fn write_depth_png(&self, w: &mut dyn Write) -> Result<(), RenderError> {
        let hit = self.depth.iter().copied().filter(|d| d.is_finite());
        let near = hit.clone().fold(f32::INFINITY, f32::min);
        let far = hit.fold(f32::NEG_INFINITY, f32::max);
        let span = (far - near).max(f32::MIN_POSITIVE);
        let bytes: Vec<u8> = self
            .depth
            .iter()
            .flat_map(|&d| {
                let v = if d.is_finite() {
                    (1.0 - 0.9 * (d - near) / span) * 65535.0
                } else {
                    0.0
                };
                (v.round().clamp(0.0, 65535.0) as u16).to_be_bytes()
            })
            .collect();
        write_png(
            w,
            self.width,
            self.height,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &bytes,
        )
    }

    /// Writes the normals as an 8-bit RGB PNG, each component mapped from [-1, 1] to
    /// [0, 255] (mid grey where nothing was hit).
    pub fn write_normals_png(&self, w: &mut dyn Write) -> Result<(), RenderError> {
        let bytes: Vec<u8> = self
            .normals
            .iter()
            .flat_map(|n| {
                n.to_array()
                    .map(|c| ((c * 0.5 + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8)
            })
            .collect();
        write_png(
            w,
            self.width,
            self.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &bytes,
        )
    }
}

/// An animated PNG (APNG) written a frame at a time: 8-bit sRGB frames of one size, shown
/// in a loop. Viewers without APNG show the first frame.
pub struct Animation<'w> {
    writer: png::Writer<&'w mut dyn Write>,
    width: u32,
    height: u32,
    frames: u32,
    written: u32,
}

impl<'w> Animation<'w> {
    /// Starts an animation of `frames` frames (1 or more) of `width × height` pixels at
    /// `fps` frames a second (1 to 1000).
    pub fn new(
        w: &'w mut dyn Write,
        width: u32,
        height: u32,
        frames: u32,
        fps: u32,
    ) -> Result<Self, RenderError> {
        if frames == 0 || !(1..=1000).contains(&fps) {
            return Err(RenderError::Input(format!(
                "an animation of {frames} frames at {fps} frames a second: give at least one \
                 frame, at 1 to 1000 a second"
            )));
        }
        let mut enc = encoder(w, width, height, png::ColorType::Rgb, png::BitDepth::Eight);
        enc.set_animated(frames, 0).map_err(png_error)?;
        enc.set_frame_delay(1, fps as u16).map_err(png_error)?;
        let writer = enc.write_header().map_err(png_error)?;
        Ok(Self {
            writer,
            width,
            height,
            frames,
            written: 0,
        })
    }

    /// A PNG of one still frame (not animated), to [`Animation::push`] once.
    pub fn still(w: &'w mut dyn Write, width: u32, height: u32) -> Result<Self, RenderError> {
        let enc = encoder(w, width, height, png::ColorType::Rgb, png::BitDepth::Eight);
        let writer = enc.write_header().map_err(png_error)?;
        Ok(Self {
            writer,
            width,
            height,
            frames: 1,
            written: 0,
        })
    }

    /// Adds the next frame: `3 * width * height` bytes of sRGB, rows from the top.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), RenderError> {
        if self.written == self.frames {
            return Err(RenderError::Input(format!(
                "the animation has its {} frames already",
                self.frames
            )));
        }
        if rgb.len() != 3 * self.width as usize * self.height as usize {
            return Err(RenderError::Input(format!(
                "a frame of {} bytes for an animation of {} x {} pixels",
                rgb.len(),
                self.width,
                self.height
            )));
        }
        self.writer.write_image_data(rgb).map_err(png_error)?;
        self.written += 1;
        Ok(())
    }

    /// Ends the file; every frame must have been pushed.
    pub fn finish(self) -> Result<(), RenderError> {
        if self.written != self.frames {
            return Err(RenderError::Input(format!(
                "the animation has {} of its {} frames",
                self.written, self.frames
            )));
        }
        self.writer.finish().map_err(png_error)
    }
}

/// A PNG encoder of `color` at `depth`; 8-bit RGB is marked sRGB.
fn encoder<W: Write>(
    w: W,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
) -> png::Encoder<'static, W> {
    let mut enc = png::Encoder::new(w, width, height);
    enc.set_color(color);
    enc.set_depth(depth);
    if color == png::ColorType::Rgb && depth == png::BitDepth::Eight {
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    }
    enc
}

fn write_png(
    w: &mut dyn Write,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), RenderError> {
    let enc = encoder(w, width, height, color, depth);
    let mut writer = enc.write_header().map_err(png_error)?;
    writer.write_image_data(data).map_err(png_error)?;
    writer.finish().map_err(png_error)?;
    Ok(())
}

fn png_error(e: png::EncodingError) -> RenderError {
    match e {
        png::EncodingError::IoError(e) => RenderError::Io(e),
        e => RenderError::Io(std::io::Error::other(e.to_string())),
    }
}

/// Checks the options before any work: image size, samples, camera.
fn check(opts: &RenderOptions) -> Result<(), RenderError> {
    let (w, h) = (opts.width, opts.height);
    if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
        return Err(RenderError::Input(format!(
            "an image of {w} x {h} pixels: each side must be 1 to {MAX_SIDE}"
        )));
    }
    if w as u64 * h as u64 > MAX_PIXELS {
        return Err(RenderError::Input(format!(
            "an image of {w} x {h} pixels is over {} megapixels",
            MAX_PIXELS >> 20
        )));
    }
    if opts.samples == 0 || opts.samples > MAX_SAMPLES {
        return Err(RenderError::Input(format!(
            "{} samples per pixel along each axis: give 1 to {MAX_SAMPLES}",
            opts.samples
        )));
    }
    if opts.ambient_occlusion > MAX_AO_RAYS {
        return Err(RenderError::Input(format!(
            "{} ambient occlusion rays a sample: give 0 to {MAX_AO_RAYS}",
            opts.ambient_occlusion
        )));
    }
    if !opts.color.is_finite() || opts.color.min_element() < 0.0 {
        return Err(RenderError::Input(
            "the surface colour must be finite and not negative".into(),
        ));
    }
    crate::limits::check_elements(w as u64 * h as u64, 3 + 4 + 4 + 12, || {
        format!("an image of {w} x {h} pixels")
    })?;
    if let Some(c) = &opts.camera {
        let view = c.target - c.eye;
        if !(c.eye.is_finite() && c.target.is_finite() && c.up.is_finite()) {
            return Err(RenderError::Input(
                "the camera's eye, target and up must be finite".into(),
            ));
        }
        if view.length() <= 0.0 {
            return Err(RenderError::Input(
                "the camera's eye and target are the same point".into(),
            ));
        }
        if view.cross(c.up).length() <= 1e-6 * view.length() * c.up.length() {
            return Err(RenderError::Input(
                "the camera's up direction is zero or along its view direction".into(),
            ));
        }
        if !(c.fov_y > 0.0 && c.fov_y < 179.0) {
            return Err(RenderError::Input(format!(
                "a field of view of {} degrees: give more than 0 and less than 179",
                c.fov_y
            )));
        }
    }
    Ok(())
}

/// The part of `bounds` (finite) where the surface may be: the union of the boxes of a
/// 16³ division whose value range reaches zero (a metaball group's bounds hold the elements'
/// whole supports, far larger than its surface).
fn surface_bounds(field: &dyn Field, bounds: &Aabb) -> Aabb {
    const N: usize = 16;
    let step = bounds.size() / N as f32;
    let mut out = Aabb::EMPTY;
    for z in 0..N {
        for y in 0..N {
            for x in 0..N {
                let lo = bounds.min + step * Vec3::new(x as f32, y as f32, z as f32);
                let b = Aabb::new(lo, lo + step);
                if field.range(&b).lo <= 0.0 {
                    out = out.union(&b);
                }
            }
        }
    }
    if out.is_empty() { *bounds } else { out }
}

/// The camera that frames `bounds` (the surface's) in an image of `aspect`; a look at the
/// origin from the default direction where they are empty.
fn default_camera(bounds: &Aabb, aspect: f32) -> Camera {
    if bounds.is_empty() {
        return Camera {
            eye: Vec3::new(0.55, -1.0, 0.45) * 5.0,
            target: Vec3::ZERO,
            up: Vec3::Z,
            fov_y: 35.0,
        };
    }
    Camera::framing(bounds, aspect)
}

/// The camera `opts` gives, or the one that frames `field`'s surface in an image of
/// `opts`' size.
pub fn camera_for(field: &dyn Field, opts: &RenderOptions) -> Result<Camera, RenderError> {
    let (w, h) = (opts.width.max(1), opts.height.max(1));
    let bounds = field.bounds();
    Ok(match opts.camera {
        Some(c) => c,
        None if bounds.is_empty() => default_camera(&bounds, 1.0),
        None if bounds.is_finite() => {
            default_camera(&surface_bounds(field, &bounds), w as f32 / h as f32)
        }
        None => {
            return Err(RenderError::Input(
                "the scene is unbounded (an SDF plane, say), so no camera frames it: give one \
                 (--eye and --target)"
                    .into(),
            ));
        }
    })
}

/// Renders `field` (inside negative) as `opts` says.
pub fn render(field: &dyn Field, opts: &RenderOptions) -> Result<Image, RenderError> {
    check(opts)?;
    let (w, h) = (opts.width, opts.height);
    let camera = camera_for(field, opts)?;
    let tracer = Tracer::new(field, &camera, w.max(h), opts.sphere_tracing)?;
    let frame = Frame::new(&camera, w, h);
    let lights = shade::Lights::new(&frame);
    let shadowed = |hit: &Hit, d: Vec3| tracer.shadowed(hit, d);
    let sky = hemisphere(opts.ambient_occlusion);
    // Occluders within a tenth of the distance to the target.
    let reach = 0.1 * (camera.target - camera.eye).length();
    let n = opts.samples as usize;
    Ok(fill_image(w, h, opts, &frame, |x, y, sx, sy, dir| {
        let hit = tracer.first_hit(camera.eye, dir)?;
        let occlusion = if sky.is_empty() {
            0.0
        } else {
            // The directions about the normal, turned by an angle fixed by the sample (the
            // same picture on any number of threads, noise instead of bands).
            let s = ((y * n + sy) * w as usize * n + x * n + sx) as u64;
            let turn = (s.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40) as f32 / (1u64 << 24) as f32;
            let q = glam::Quat::from_rotation_arc(Vec3::Z, hit.normal)
                * glam::Quat::from_rotation_z(std::f32::consts::TAU * turn);
            let dirs: Vec<Vec3> = sky.iter().map(|&d| q * d).collect();
            tracer.occlusion(&hit, &dirs, reach)
        };
        let c = shade::surface(&lights, &hit, dir, opts, &shadowed, occlusion);
        Some((Some(hit), c))
    }))
}

/// `n` directions on the hemisphere about +z, cosine-weighted (a spiral of equal areas of
/// the disc, lifted onto the hemisphere).
fn hemisphere(n: u32) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5.0f32.sqrt());
    (0..n)
        .map(|k| {
            let r = ((k as f32 + 0.5) / n as f32).sqrt();
            let a = golden * k as f32;
            Vec3::new(r * a.cos(), r * a.sin(), (1.0 - r * r).max(0.0).sqrt())
        })
        .collect()
}

/// The image whose sample `(sx, sy)` of pixel `(x, y)`, seen along the unit direction
/// `dir`, is what `sample(x, y, sx, sy, dir)` gives (its colour, and the surface it shows if
/// any: a volume may colour a sample without one) or the background; rows in parallel,
/// reporting progress.
fn fill_image(
    w: u32,
    h: u32,
    opts: &RenderOptions,
    frame: &Frame,
    sample: impl Fn(usize, usize, usize, usize, Vec3) -> Option<(Option<Hit>, Vec3)> + Sync,
) -> Image {
    use rayon::prelude::*;
    let n = opts.samples;
    let camera_ray = |x: f32, y: f32| {
        (frame.forward
            + frame.right * ((2.0 * x / frame.w - 1.0) * frame.half_x)
            + frame.up * ((1.0 - 2.0 * y / frame.h) * frame.half_y))
            .normalize()
    };
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    let mut coverage = vec![0.0f32; w as usize * h as usize];
    let mut depth = vec![f32::INFINITY; w as usize * h as usize];
    let mut normals = vec![Vec3::ZERO; w as usize * h as usize];
    let rows_done = std::sync::atomic::AtomicU64::new(0);
    rgb.par_chunks_mut(w as usize * 3)
        .zip(coverage.par_chunks_mut(w as usize))
        .zip(depth.par_chunks_mut(w as usize))
        .zip(normals.par_chunks_mut(w as usize))
        .enumerate()
        .for_each(|(y, (((row, cov), dep), nor))| {
            for x in 0..w as usize {
                let mut sum = Vec3::ZERO;
                let mut hits = 0u32;
                let (mut t_sum, mut n_sum) = (0.0f32, Vec3::ZERO);
                for sy in 0..n {
                    for sx in 0..n {
                        let px = x as f32 + (sx as f32 + 0.5) / n as f32;
                        let py = y as f32 + (sy as f32 + 0.5) / n as f32;
                        let dir = camera_ray(px, py);
                        sum += match sample(x, y, sx as usize, sy as usize, dir) {
                            Some((hit, c)) => {
                                if let Some(hit) = hit {
                                    hits += 1;
                                    t_sum += hit.t;
                                    n_sum += hit.normal;
                                }
                                c
                            }
                            None => shade::background(py / h as f32),
                        };
                    }
                }
                let c = sum / (n * n) as f32;
                row[3 * x..3 * x + 3].copy_from_slice(&shade::to_srgb8(c));
                cov[x] = hits as f32 / (n * n) as f32;
                if hits > 0 {
                    dep[x] = t_sum / hits as f32;
                    nor[x] = n_sum.normalize_or_zero();
                }
            }
            if let Some(p) = &opts.progress {
                let done = rows_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                p(done, h as u64);
            }
        });
    Image {
        width: w,
        height: h,
        rgb,
        coverage,
        depth,
        normals,
    }
}
