//! A CPU rasterizer for triangle meshes, with the ray caster's camera, samples and shading.
//!
//! The image is drawn at `n × n` samples per pixel, at the ray caster's sample positions, into
//! a depth buffer that holds the nearest triangle of every sample (ties to the lower index, so
//! the picture does not depend on the order of work). Triangles are binned by bands of sample
//! rows and the bands drawn in parallel; depth is interpolated as `1 / z` (perspective-correct),
//! and so are positions and normals. Then every sample is shaded as a ray's hit would be:
//! the mesh's vertex normals (or, where it has none, area-weighted normals of its faces),
//! turned towards the eye where a triangle shows its back. A triangle with a corner behind
//! the near plane (a hundred-thousandth of the distance to the target) is left out. Shadows
//! come from the key light by a shadow map: the mesh drawn from the light, orthographically.
//!
//! The wireframe overlay darkens samples within half a pixel of a triangle's edge.

use super::shade::{self, Lights};
use super::trace::Hit;
use super::{Camera, Frame, Image, RenderError, RenderOptions, check, fill_image};
use crate::field::Aabb;
use crate::mesh::Mesh;
use glam::Vec3;

/// Sample rows per band of work.
const BAND: usize = 16;
/// The shadow map's side in texels.
const SHADOW_SIDE: usize = 2048;

/// A triangle's corners on the screen, in samples, and their reciprocal depths.
#[derive(Clone, Copy)]
struct Projected {
    x: f32,
    y: f32,
    inv_z: f32,
}

/// A view the mesh is drawn in: a perspective camera or an orthographic light.
trait Projection: Sync {
    /// Screen position in samples and `1 / depth` (or, orthographic, `-depth`, larger
    /// nearer as well); `None` behind the near plane.
    fn project(&self, p: Vec3) -> Option<Projected>;
}

struct Perspective {
    eye: Vec3,
    frame: Frame,
    n: f32,
    near: f32,
}

impl Projection for Perspective {
    fn project(&self, p: Vec3) -> Option<Projected> {
        let v = p - self.eye;
        let z = v.dot(self.frame.forward);
        if z.is_nan() || z <= self.near {
            return None;
        }
        let u = v.dot(self.frame.right) / z / self.frame.half_x;
        let w = v.dot(self.frame.up) / z / self.frame.half_y;
        Some(Projected {
            x: (u + 1.0) * 0.5 * self.frame.w * self.n,
            y: (1.0 - w) * 0.5 * self.frame.h * self.n,
            inv_z: 1.0 / z,
        })
    }
}

/// The key light's view: along `-dir`, over a square that holds the mesh's bounding sphere.
struct Orthographic {
    centre: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    /// Texels per unit.
    scale: f32,
    side: f32,
}

impl Projection for Orthographic {
    fn project(&self, p: Vec3) -> Option<Projected> {
        let v = p - self.centre;
        Some(Projected {
            x: (v.dot(self.right) * self.scale + 0.5 * self.side),
            y: (0.5 * self.side - v.dot(self.up) * self.scale),
            inv_z: -v.dot(self.forward),
        })
    }
}

/// The nearest triangle of every sample of a `width × height` grid of samples.
struct Buffer {
    width: usize,
    height: usize,
    /// Per sample, the largest `inv_z` drawn (nearest), and its triangle (`u32::MAX`: none).
    depth: Vec<f32>,
    tri: Vec<u32>,
}

/// Edge functions of the triangle `a b c` at `(x, y)`: twice the signed areas opposite each
/// corner.
#[inline]
fn edges(a: &Projected, b: &Projected, c: &Projected, x: f32, y: f32) -> [f32; 3] {
    let e = |p: &Projected, q: &Projected| (q.x - p.x) * (y - p.y) - (q.y - p.y) * (x - p.x);
    [e(b, c), e(c, a), e(a, b)]
}

/// Draws `triangles` (projected corners `proj`, `None` where behind) into a buffer.
fn draw(proj: &[Option<Projected>], triangles: &[[u32; 3]], width: usize, height: usize) -> Buffer {
    use rayon::prelude::*;
    let bands = height.div_ceil(BAND).max(1);
    // Bin the triangles by band.
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (i, t) in triangles.iter().enumerate() {
        let (Some(a), Some(b), Some(c)) = (
            proj[t[0] as usize],
            proj[t[1] as usize],
            proj[t[2] as usize],
        ) else {
            continue;
        };
        let lo = a.y.min(b.y).min(c.y);
        let hi = a.y.max(b.y).max(c.y);
        let on_screen = hi >= 0.0
            && lo < height as f32
            && a.x.min(b.x).min(c.x) < width as f32
            && a.x.max(b.x).max(c.x) >= 0.0;
        if !on_screen {
            continue;
        }
        let first = (lo.max(0.0) as usize / BAND).min(bands - 1);
        let last = (hi.min(height as f32 - 1.0).max(0.0) as usize / BAND).min(bands - 1);
        for bin in &mut bins[first..=last] {
            bin.push(i as u32);
        }
    }
    let mut depth = vec![f32::NEG_INFINITY; width * height];
    let mut tri = vec![u32::MAX; width * height];
    depth
        .par_chunks_mut(width * BAND)
        .zip(tri.par_chunks_mut(width * BAND))
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(band, ((depth, tri), bin))| {
            let y0 = band * BAND;
            let rows = depth.len() / width.max(1);
            for &i in bin {
                let t = triangles[i as usize];
                let [a, b, c] = t.map(|k| proj[k as usize].expect("binned triangles project"));
                let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
                if area == 0.0 || !area.is_finite() {
                    continue;
                }
                let inv_area = 1.0 / area;
                let xs = (a.x.min(b.x).min(c.x) - 0.5).ceil().max(0.0) as usize;
                let xe = ((a.x.max(b.x).max(c.x) - 0.5).floor()).min(width as f32 - 1.0);
                let ys = ((a.y.min(b.y).min(c.y) - 0.5).ceil().max(y0 as f32)) as usize;
                let ye = ((a.y.max(b.y).max(c.y) - 0.5).floor()).min((y0 + rows) as f32 - 1.0);
                if xe < 0.0 || ye < 0.0 {
                    continue;
                }
                let (xe, ye) = (xe as usize, ye as usize);
                for y in ys..=ye {
                    let row = (y - y0) * width;
                    for x in xs..=xe {
                        let w =
                            edges(&a, &b, &c, x as f32 + 0.5, y as f32 + 0.5).map(|e| e * inv_area);
                        if w[0] < 0.0 || w[1] < 0.0 || w[2] < 0.0 {
                            continue;
                        }
                        let inv_z = w[0] * a.inv_z + w[1] * b.inv_z + w[2] * c.inv_z;
                        let s = row + x;
                        if inv_z > depth[s] || (inv_z == depth[s] && i < tri[s]) {
                            depth[s] = inv_z;
                            tri[s] = i;
                        }
                    }
                }
            }
        });
    Buffer {
        width,
        height,
        depth,
        tri,
    }
}

/// Unit vertex normals: the mesh's, or the area-weighted sums of its faces' normals.
fn vertex_normals(mesh: &Mesh) -> Vec<Vec3> {
    if mesh.normals.len() == mesh.positions.len() {
        return mesh
            .normals
            .iter()
            .map(|&n| Vec3::from(n).normalize_or_zero())
            .collect();
    }
    let mut out = vec![Vec3::ZERO; mesh.positions.len()];
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|k| Vec3::from(mesh.positions[k as usize]));
        let n = (b - a).cross(c - a);
        for &k in t {
            out[k as usize] += n;
        }
    }
    out.iter().map(|n| n.normalize_or_zero()).collect()
}

/// Checks the mesh: indices in range and finite positions.
fn check_mesh(mesh: &Mesh) -> Result<(), RenderError> {
    if let Some((i, p)) = mesh
        .positions
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|c| c.is_finite()))
    {
        return Err(RenderError::Input(format!(
            "vertex {i} of the mesh is not finite: {p:?}"
        )));
    }
    let n = mesh.positions.len();
    if let Some((i, t)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&k| k as usize >= n))
    {
        return Err(RenderError::Input(format!(
            "triangle {i} of the mesh, {t:?}, names a vertex past the last ({n} vertices)"
        )));
    }
    Ok(())
}

/// The box of the mesh's vertices that triangles use.
pub fn mesh_bounds(mesh: &Mesh) -> Aabb {
    mesh.triangles.iter().flatten().fold(Aabb::EMPTY, |b, &k| {
        let p = Vec3::from(mesh.positions[k as usize]);
        b.union(&Aabb::new(p, p))
    })
}

/// The shadow map of the key light: the mesh drawn from the light's direction.
struct ShadowMap {
    view: Orthographic,
    buffer: Buffer,
    /// The depth tolerance, in units: a point this much behind the nearest is in shadow.
    bias: f32,
}

impl ShadowMap {
    fn new(mesh: &Mesh, bounds: &Aabb, light: Vec3, texel_bias: f32) -> ShadowMap {
        let centre = bounds.center();
        let radius = (bounds.size().length() * 0.5).max(1e-6);
        let forward = -light;
        let right = forward.any_orthonormal_vector();
        let up = right.cross(forward);
        let side = SHADOW_SIDE as f32;
        let view = Orthographic {
            centre,
            forward,
            right,
            up,
            scale: 0.5 * side / radius,
            side,
        };
        let proj: Vec<Option<Projected>> = mesh
            .positions
            .iter()
            .map(|&p| view.project(Vec3::from(p)))
            .collect();
        let buffer = draw(&proj, &mesh.triangles, SHADOW_SIDE, SHADOW_SIDE);
        let bias = texel_bias * 2.0 * radius / side;
        ShadowMap { view, buffer, bias }
    }

    /// Whether `p` (with unit normal `n`) is behind what the light sees first.
    fn shadowed(&self, p: Vec3, n: Vec3) -> bool {
        let q = self.view.project(p + n * self.bias).expect("orthographic");
        let (x, y) = (q.x.floor(), q.y.floor());
        if x < 0.0 || y < 0.0 || x >= self.buffer.width as f32 || y >= self.buffer.height as f32 {
            return false;
        }
        let s = y as usize * self.buffer.width + x as usize;
        self.buffer.tri[s] != u32::MAX && q.inv_z < self.buffer.depth[s] - 2.0 * self.bias
    }
}

/// Renders `mesh` as `opts` says (its camera, or one that frames the mesh), with a
/// wireframe over it when `wireframe` is set.
pub fn render_mesh(
    mesh: &Mesh,
    opts: &RenderOptions,
    wireframe: bool,
) -> Result<Image, RenderError> {
    check(opts)?;
    check_mesh(mesh)?;
    let (w, h) = (opts.width, opts.height);
    let n = opts.samples as usize;
    let (sw, sh) = (w as usize * n, h as usize * n);
    crate::limits::check_elements(sw as u64 * sh as u64, 8, || {
        format!("a depth buffer of {w} x {h} pixels at {n} x {n} samples each")
    })?;
    let bounds = mesh_bounds(mesh);
    let camera = match opts.camera {
        Some(c) => c,
        None => super::default_camera(&bounds, w as f32 / h as f32),
    };
    let frame = Frame::new(&camera, w, h);
    let lights = Lights::new(&frame);
    let normals = vertex_normals(mesh);
    let reach = (camera.target - camera.eye).length();
    let view = Perspective {
        eye: camera.eye,
        frame,
        n: n as f32,
        near: reach * 1e-5,
    };
    let proj: Vec<Option<Projected>> = {
        use rayon::prelude::*;
        mesh.positions
            .par_iter()
            .with_min_len(4096)
            .map(|&p| view.project(Vec3::from(p)))
            .collect()
    };
    let buffer = draw(&proj, &mesh.triangles, sw, sh);
    let shadow_map = (opts.shadows && !bounds.is_empty())
        .then(|| ShadowMap::new(mesh, &bounds, lights.key_direction(), 1.5));
    let positions: Vec<Vec3> = mesh.positions.iter().map(|&p| Vec3::from(p)).collect();
    let sample = |x: usize, y: usize| -> Option<(Hit, f32)> {
        let s = y * sw + x;
        let i = buffer.tri[s];
        if i == u32::MAX {
            return None;
        }
        let t = mesh.triangles[i as usize];
        let [a, b, c] = t.map(|k| proj[k as usize].expect("drawn triangles project"));
        let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
        let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
        let e = edges(&a, &b, &c, fx, fy);
        let sw3 = e.map(|v| v / area);
        // Perspective-correct weights.
        let pw = [sw3[0] * a.inv_z, sw3[1] * b.inv_z, sw3[2] * c.inv_z];
        let sum = pw[0] + pw[1] + pw[2];
        let pw = pw.map(|v| v / sum);
        let p = positions[t[0] as usize] * pw[0]
            + positions[t[1] as usize] * pw[1]
            + positions[t[2] as usize] * pw[2];
        let mut normal = (normals[t[0] as usize] * pw[0]
            + normals[t[1] as usize] * pw[1]
            + normals[t[2] as usize] * pw[2])
            .normalize_or_zero();
        let face = (positions[t[1] as usize] - positions[t[0] as usize])
            .cross(positions[t[2] as usize] - positions[t[0] as usize]);
        if normal == Vec3::ZERO {
            normal = face.normalize_or_zero();
        }
        if normal.dot(camera.eye - p) < 0.0 {
            normal = -normal;
        }
        // The distance to the nearest edge, in samples (edge functions over edge lengths).
        let len = |p: &Projected, q: &Projected| ((q.x - p.x).powi(2) + (q.y - p.y).powi(2)).sqrt();
        let edge = [len(&b, &c), len(&c, &a), len(&a, &b)];
        let near_edge = (0..3)
            .map(|k| (e[k] / area.signum()) / edge[k].max(f32::MIN_POSITIVE))
            .fold(f32::INFINITY, f32::min);
        let hit = Hit {
            t: (p - camera.eye).length(),
            p,
            normal,
        };
        Some((hit, near_edge))
    };
    let line = 0.5 * n as f32;
    Ok(fill_image(w, h, opts, &frame, |px, py, sx, sy, dir| {
        let (x, y) = (px * n + sx, py * n + sy);
        let (hit, near_edge) = sample(x, y)?;
        let shadowed = |hit: &Hit, _light: Vec3| {
            shadow_map
                .as_ref()
                .is_some_and(|m| m.shadowed(hit.p, hit.normal))
        };
        let mut c = shade::surface(&lights, &hit, dir, opts, &shadowed, 0.0);
        if wireframe && near_edge < line {
            c = c * 0.25 + Vec3::splat(0.01) * 0.75;
        }
        Some((Some(hit), c))
    }))
}

impl Camera {
    /// The camera a mesh picture uses by default (the one that frames `bounds`).
    pub fn for_mesh(mesh: &Mesh, aspect: f32) -> Camera {
        super::default_camera(&mesh_bounds(mesh), aspect)
    }
}
