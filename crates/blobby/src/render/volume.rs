//! Pictures of scans: direct volume rendering, maximum intensity projection, and the scan's
//! isosurface as a field for the ray caster; all in the scan's world frame.
//!
//! - **Samples** are trilinear between voxel centres (the voxels' own positions in the
//!   world, by the scan's origin and axes), taken along each ray at half the smallest voxel
//!   spacing; rays are clipped to the box of voxel centres.
//! - **Direct volume rendering** composites front to back, emission and absorption: a
//!   transfer function gives each value a colour and an opacity per voxel spacing of path,
//!   corrected to the step (`1 - (1 - a)^(step / spacing)`); colours are lit by the
//!   gradient's direction (Blinn–Phong from the camera's key light, two-sided); a ray stops
//!   when its opacity passes 0.99.
//! - **Empty space** is skipped by bricks of 8³ cells: the range of each brick's values;
//!   a brick whose range the transfer function makes wholly transparent (or, for maximum
//!   intensity, whose maximum is not above the ray's so far) is jumped over to where the
//!   ray leaves it.
//! - **`--iso V`**: [`ScanField`] is the field `V - value` (inside above the level, as
//!   meshing takes it), its ranges from the same bricks, so that the ray caster's interval
//!   pruning and shading apply to scans too.

use super::{Camera, Frame, Image, RenderError, RenderOptions, check, fill_image, shade};
use crate::field::{Aabb, Field, Interval};
use crate::volume::Volume;
use glam::{DMat3, DVec3, Vec3};

/// Cells along each side of a brick of the empty-space table.
const BRICK: usize = 8;

/// A scan ready to be sampled: its values as `f32`, the world-to-index map, and the value
/// range of every brick.
pub struct Scan {
    dims: [usize; 3],
    values: Vec<f32>,
    /// World to index: `index = to_index * (world - origin)`.
    to_index: DMat3,
    to_world: DMat3,
    origin: DVec3,
    /// Bricks along each axis, and each brick's (min, max) over its nodes.
    bricks: [usize; 3],
    ranges: Vec<(f32, f32)>,
    /// The smallest voxel spacing, in world units.
    spacing: f32,
    /// Smallest and largest value.
    pub value_range: (f32, f32),
}

impl Scan {
    /// Prepares `volume` (its values rescaled, as `f32`). Fails on a volume without a
    /// proper frame, with NaN or infinite values, or one that would not fit in memory.
    pub fn new(volume: &Volume) -> Result<Scan, RenderError> {
        volume
            .check_geometry()
            .map_err(|e| RenderError::Input(format!("the scan: {e}")))?;
        volume
            .check_finite()
            .map_err(|e| RenderError::Input(format!("the scan: {e}")))?;
        let dims = volume.dims;
        if dims.iter().any(|&n| n < 2) {
            return Err(RenderError::Input(format!(
                "a scan of {} x {} x {} voxels: a picture needs at least 2 along each axis",
                dims[0], dims[1], dims[2]
            )));
        }
        let n = dims[0] * dims[1] * dims[2];
        crate::limits::check_elements(n as u64, 4, || {
            format!("the scan's {n} values as 32-bit floats")
        })?;
        let mut values = vec![0.0f32; n];
        volume
            .copy_brick_f32([0, 0, 0], dims, &mut values)
            .map_err(|e| RenderError::Input(format!("the scan: {e}")))?;
        let to_world = DMat3::from_cols(
            DVec3::from(volume.axes[0]),
            DVec3::from(volume.axes[1]),
            DVec3::from(volume.axes[2]),
        );
        let to_index = to_world.inverse();
        let bricks = dims.map(|d| (d - 1).div_ceil(BRICK));
        let mut ranges = Vec::with_capacity(bricks[0] * bricks[1] * bricks[2]);
        for bz in 0..bricks[2] {
            for by in 0..bricks[1] {
                for bx in 0..bricks[0] {
                    let lo = [bx, by, bz].map(|b| b * BRICK);
                    let (mut a, mut b) = (f32::INFINITY, f32::NEG_INFINITY);
                    for k in lo[2]..(lo[2] + BRICK + 1).min(dims[2]) {
                        for j in lo[1]..(lo[1] + BRICK + 1).min(dims[1]) {
                            let row = (k * dims[1] + j) * dims[0];
                            for &v in &values[row + lo[0]..row + (lo[0] + BRICK + 1).min(dims[0])] {
                                a = a.min(v);
                                b = b.max(v);
                            }
                        }
                    }
                    ranges.push((a, b));
                }
            }
        }
        let value_range = ranges
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &(lo, hi)| {
                (a.min(lo), b.max(hi))
            });
        let spacing = volume
            .spacing()
            .iter()
            .fold(f64::INFINITY, |a, &s| a.min(s)) as f32;
        Ok(Scan {
            dims,
            values,
            to_index,
            to_world,
            origin: DVec3::from(volume.origin),
            bricks,
            ranges,
            spacing,
            value_range,
        })
    }

    /// The world box of the voxel centres.
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for c in 0..8 {
            let ijk = DVec3::new(
                if c & 1 == 0 {
                    0.0
                } else {
                    (self.dims[0] - 1) as f64
                },
                if c & 2 == 0 {
                    0.0
                } else {
                    (self.dims[1] - 1) as f64
                },
                if c & 4 == 0 {
                    0.0
                } else {
                    (self.dims[2] - 1) as f64
                },
            );
            let p = (self.origin + self.to_world * ijk).as_vec3();
            b = b.union(&Aabb::new(p, p));
        }
        b
    }

    fn index_of(&self, p: Vec3) -> DVec3 {
        self.to_index * (p.as_dvec3() - self.origin)
    }

    /// The trilinear value at index position `q` (clamped to the voxel centres).
    #[inline]
    fn sample(&self, q: [f32; 3]) -> f32 {
        let [nx, ny, _] = self.dims;
        let mut i = [0usize; 3];
        let mut f = [0f32; 3];
        for a in 0..3 {
            let m = (self.dims[a] - 1) as f32;
            let x = q[a].clamp(0.0, m);
            let c = x.floor().min(m - 1.0);
            i[a] = c as usize;
            f[a] = x - c;
        }
        let at = |x: usize, y: usize, z: usize| self.values[(z * ny + y) * nx + x];
        let (x, y, z) = (i[0], i[1], i[2]);
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(at(x, y, z), at(x + 1, y, z), f[0]);
        let c10 = lerp(at(x, y + 1, z), at(x + 1, y + 1, z), f[0]);
        let c01 = lerp(at(x, y, z + 1), at(x + 1, y, z + 1), f[0]);
        let c11 = lerp(at(x, y + 1, z + 1), at(x + 1, y + 1, z + 1), f[0]);
        lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2])
    }

    /// The world gradient of the trilinear field at index position `q` (central
    /// differences over two voxels: smoother normals on a scan's staircase).
    fn gradient(&self, q: [f32; 3]) -> Vec3 {
        let mut g = DVec3::ZERO;
        for a in 0..3 {
            let (mut lo, mut hi) = (q, q);
            lo[a] -= 1.0;
            hi[a] += 1.0;
            g[a] = 0.5 * (self.sample(hi) - self.sample(lo)) as f64;
        }
        // d/dworld = to_index^T d/dindex.
        (self.to_index.transpose() * g).as_vec3()
    }

    /// The brick holding index position `q`, with its box in index space.
    #[inline]
    fn brick_at(&self, q: [f32; 3]) -> (usize, [f32; 3], [f32; 3]) {
        let mut b = [0usize; 3];
        for a in 0..3 {
            b[a] = ((q[a].max(0.0) as usize) / BRICK).min(self.bricks[a] - 1);
        }
        let lo = b.map(|x| (x * BRICK) as f32);
        let hi = [0, 1, 2].map(|a| (((b[a] + 1) * BRICK).min(self.dims[a] - 1)) as f32);
        (
            b[0] + self.bricks[0] * (b[1] + self.bricks[1] * b[2]),
            lo,
            hi,
        )
    }
}

/// Where a ray `o + t d` (index space) leaves the box `lo..hi`.
#[inline]
fn exit(o: [f32; 3], d: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let mut t = f32::INFINITY;
    for a in 0..3 {
        if d[a] > 0.0 {
            t = t.min((hi[a] - o[a]) / d[a]);
        } else if d[a] < 0.0 {
            t = t.min((lo[a] - o[a]) / d[a]);
        }
    }
    t
}

/// A colour and an opacity for every value, piecewise linear between control points.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    /// `(value, linear rgb, opacity per voxel spacing)`, by increasing value.
    pub points: Vec<(f32, Vec3, f32)>,
}

impl TransferFunction {
    /// A named preset for a scan whose values run over `range`: `ct-bone`, `ct-skin`
    /// (Hounsfield units) or `mri` (by the scan's own range).
    pub fn preset(name: &str, range: (f32, f32)) -> Option<TransferFunction> {
        let bone = Vec3::new(0.93, 0.88, 0.78);
        let skin = Vec3::new(0.85, 0.55, 0.42);
        let points = match name {
            "ct-bone" => vec![
                (150.0, bone, 0.0),
                (300.0, bone, 0.35),
                (700.0, bone, 0.9),
                (3000.0, bone, 0.95),
            ],
            "ct-skin" => vec![
                (-800.0, skin, 0.0),
                (-500.0, skin, 0.06),
                (-200.0, skin, 0.02),
                (150.0, skin, 0.0),
                (250.0, bone, 0.0),
                (400.0, bone, 0.6),
                (3000.0, bone, 0.9),
            ],
            "mri" => {
                let (lo, hi) = range;
                let at = |f: f32| lo + (hi - lo) * f;
                vec![
                    (at(0.15), Vec3::splat(0.3), 0.0),
                    (at(0.4), Vec3::splat(0.7), 0.08),
                    (at(1.0), Vec3::splat(1.0), 0.5),
                ]
            }
            _ => return None,
        };
        Some(TransferFunction { points })
    }

    /// Reads a transfer function: one control point a line, `value r g b opacity` (colour
    /// components 0 to 1, opacity per voxel spacing 0 to 1), values increasing; blank lines
    /// and `#` comments are skipped. `name` is what errors call the text.
    pub fn parse(text: &str, name: &str) -> Result<TransferFunction, RenderError> {
        let mut points: Vec<(f32, Vec3, f32)> = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let bad = |why: String| RenderError::Input(format!("{name}:{}: {why}", n + 1));
            let nums: Vec<f32> = line
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|s| !s.is_empty())
                .map(|s| {
                    s.parse::<f32>()
                        .map_err(|_| bad(format!("'{s}' is not a number")))
                })
                .collect::<Result<_, _>>()?;
            if nums.len() != 5 {
                return Err(bad(format!(
                    "a control point is 'value r g b opacity' (5 numbers), found {}",
                    nums.len()
                )));
            }
            if nums.iter().any(|x| !x.is_finite()) {
                return Err(bad("the numbers must be finite".into()));
            }
            if nums[1..].iter().any(|&x| !(0.0..=1.0).contains(&x)) {
                return Err(bad("colour and opacity must be 0 to 1".into()));
            }
            if let Some(&(last, _, _)) = points.last() {
                if nums[0] <= last {
                    return Err(bad(format!(
                        "values must increase: {} after {last}",
                        nums[0]
                    )));
                }
            }
            points.push((nums[0], Vec3::new(nums[1], nums[2], nums[3]), nums[4]));
        }
        if points.len() < 2 {
            return Err(RenderError::Input(format!(
                "{name}: a transfer function needs at least 2 control points, found {}",
                points.len()
            )));
        }
        Ok(TransferFunction { points })
    }

    /// Colour and opacity at `v` (constant beyond the end points).
    fn at(&self, v: f32) -> (Vec3, f32) {
        let p = &self.points;
        if v <= p[0].0 {
            return (p[0].1, p[0].2);
        }
        for w in p.windows(2) {
            if v <= w[1].0 {
                let t = (v - w[0].0) / (w[1].0 - w[0].0);
                return (
                    w[0].1 + (w[1].1 - w[0].1) * t,
                    w[0].2 + (w[1].2 - w[0].2) * t,
                );
            }
        }
        let l = p[p.len() - 1];
        (l.1, l.2)
    }
}

/// Entries of a transfer function's table.
const TABLE: usize = 4096;

/// A transfer function tabulated over a scan's value range, with a prefix count of its
/// opaque entries (whether a range of values is wholly transparent, in constant time).
struct Table {
    lo: f32,
    scale: f32,
    entries: Vec<(Vec3, f32)>,
    opaque_before: Vec<u32>,
}

impl Table {
    fn new(tf: &TransferFunction, (lo, hi): (f32, f32)) -> Table {
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        let entries: Vec<(Vec3, f32)> = (0..TABLE)
            .map(|k| tf.at(lo + span * k as f32 / (TABLE - 1) as f32))
            .collect();
        let mut opaque_before = vec![0u32; TABLE + 1];
        for k in 0..TABLE {
            opaque_before[k + 1] = opaque_before[k] + (entries[k].1 > 0.0) as u32;
        }
        Table {
            lo,
            scale: (TABLE - 1) as f32 / span,
            entries,
            opaque_before,
        }
    }

    #[inline]
    fn index(&self, v: f32) -> usize {
        (((v - self.lo) * self.scale).round() as i64).clamp(0, TABLE as i64 - 1) as usize
    }

    /// Whether every value from `a` to `b` is transparent (the entries between, and one on
    /// each side for the rounding).
    fn transparent(&self, a: f32, b: f32) -> bool {
        let i = self.index(a).saturating_sub(1);
        let j = (self.index(b) + 2).min(TABLE);
        self.opaque_before[j] == self.opaque_before[i]
    }
}

/// How a scan becomes a picture.
#[derive(Clone, Debug, PartialEq)]
pub enum VolumeStyle {
    /// Emission and absorption through a transfer function.
    Direct(TransferFunction),
    /// The largest value along each ray, as grey from `window.0` (black) to `window.1`.
    MaximumIntensity {
        /// The values shown black and white.
        window: (f32, f32),
    },
}

/// The ray's span inside the box of voxel centres, in index space, or none.
fn index_span(scan: &Scan, o: [f32; 3], d: [f32; 3]) -> Option<(f32, f32)> {
    let m = Vec3::new(
        (scan.dims[0] - 1) as f32,
        (scan.dims[1] - 1) as f32,
        (scan.dims[2] - 1) as f32,
    );
    let ray = crate::field::Ray {
        origin: Vec3::from(o),
        dir: Vec3::from(d),
        t0: 0.0,
        t1: f32::INFINITY,
    };
    ray.clip(&Aabb::new(Vec3::ZERO, m))
        .filter(|(_, t1)| t1.is_finite())
}

/// Renders `scan` as `style` says, seen as `opts` says (its camera, or one that frames the
/// scan).
pub fn render_volume(
    scan: &Scan,
    style: &VolumeStyle,
    opts: &RenderOptions,
) -> Result<Image, RenderError> {
    check(opts)?;
    let (w, h) = (opts.width, opts.height);
    let camera: Camera = match opts.camera {
        Some(c) => c,
        None => super::default_camera(&scan.bounds(), w as f32 / h as f32),
    };
    let frame = Frame::new(&camera, w, h);
    let lights = shade::Lights::new(&frame);
    let key = lights.key_direction();
    let table = match style {
        VolumeStyle::Direct(tf) => Some(Table::new(tf, scan.value_range)),
        VolumeStyle::MaximumIntensity { .. } => None,
    };
    let o_index = scan.index_of(camera.eye);
    let step_world = 0.5 * scan.spacing;
    let n = opts.samples;
    let image = fill_image(w, h, opts, &frame, |_, py, _, sy, dir| {
        let d_index = (scan.to_index * dir.as_dvec3()).as_vec3().to_array();
        let o = o_index.as_vec3().to_array();
        // t is world distance along the unit ray (the index direction is not unit).
        let (t0, t1) = index_span(scan, o, d_index)?;
        let at = |t: f32| [0, 1, 2].map(|a| o[a] + d_index[a] * t);
        match (style, &table) {
            (VolumeStyle::Direct(_), Some(table)) => {
                let mut color = Vec3::ZERO;
                let mut alpha = 0.0f32;
                let mut first = None;
                let mut t = t0;
                while t <= t1 && alpha < 0.99 {
                    let q = at(t);
                    let (b, lo, hi) = scan.brick_at(q);
                    let (vmin, vmax) = scan.ranges[b];
                    if table.transparent(vmin, vmax) {
                        let leave = exit(o, d_index, lo, hi);
                        // Past the brick by a sliver, on the sample grid.
                        let skip = ((leave - t) / step_world).floor().max(0.0) + 1.0;
                        t += skip * step_world;
                        continue;
                    }
                    let v = scan.sample(q);
                    let (c, a) = table.entries[table.index(v)];
                    if a > 0.0 {
                        let a = 1.0 - (1.0 - a.min(0.9999)).powf(step_world / scan.spacing);
                        let g = scan.gradient(q);
                        let n = g
                            .try_normalize()
                            .map_or(-dir, |n| if n.dot(dir) > 0.0 { -n } else { n });
                        // Lit two-sided by the key light, with some ambient light.
                        let lit = c * (0.25 + 0.75 * n.dot(key).max(0.0))
                            + Vec3::splat(
                                0.25 * n.dot((key - dir).normalize_or_zero()).max(0.0).powf(32.0),
                            );
                        color += (1.0 - alpha) * a * lit;
                        alpha += (1.0 - alpha) * a;
                        if first.is_none() && alpha > 0.5 {
                            first = Some((t, n));
                        }
                    }
                    t += step_world;
                }
                if alpha <= 0.0 {
                    return None;
                }
                // Over the background, by the share of light the volume lets through.
                let y = (py as f32 + (sy as f32 + 0.5) / n as f32) / h as f32;
                let c = color + (1.0 - alpha) * shade::background(y);
                // A sample whose opacity passes a half counts as on a surface, there.
                let hit = first.map(|(t, normal)| super::Hit {
                    t,
                    p: camera.eye + dir * t,
                    normal,
                });
                Some((hit, c))
            }
            (VolumeStyle::MaximumIntensity { window }, _) => {
                let mut best = f32::NEG_INFINITY;
                let mut t = t0;
                while t <= t1 {
                    let q = at(t);
                    let (b, lo, hi) = scan.brick_at(q);
                    if scan.ranges[b].1 <= best {
                        let leave = exit(o, d_index, lo, hi);
                        let skip = ((leave - t) / step_world).floor().max(0.0) + 1.0;
                        t += skip * step_world;
                        continue;
                    }
                    best = best.max(scan.sample(q));
                    t += step_world;
                }
                let g = ((best - window.0) / (window.1 - window.0).max(f32::MIN_POSITIVE))
                    .clamp(0.0, 1.0);
                // Grey in sRGB: the display's grey, linear value squared back.
                Some((None, Vec3::splat(g).powf(2.2)))
            }
            _ => None,
        }
    });
    Ok(image)
}

/// A scan's isosurface as a field: `level - value` (negative above the level), trilinear
/// between voxel centres, positive outside their box; ranges from the bricks.
pub struct ScanField<'a> {
    scan: &'a Scan,
    level: f32,
    bounds: Aabb,
}

impl<'a> ScanField<'a> {
    /// The isosurface of `scan` at `level`.
    pub fn new(scan: &'a Scan, level: f32) -> Self {
        Self {
            scan,
            level,
            bounds: scan.bounds(),
        }
    }
}

impl Field for ScanField<'_> {
    fn value(&self, p: Vec3) -> f32 {
        let q = self.scan.index_of(p).as_vec3().to_array();
        let inside = (0..3).all(|a| q[a] >= 0.0 && q[a] <= (self.scan.dims[a] - 1) as f32);
        if !inside {
            // Outside the scan: never inside the surface.
            return self.level.abs() + 1.0 + (self.scan.value_range.1 - self.level).max(0.0);
        }
        self.level - self.scan.sample(q)
    }

    fn gradient(&self, p: Vec3) -> Vec3 {
        -self
            .scan
            .gradient(self.scan.index_of(p).as_vec3().to_array())
    }

    fn bounds(&self) -> Aabb {
        self.bounds
    }

    fn range(&self, b: &Aabb) -> Interval {
        let scan = self.scan;
        // The index box of the world box's corners.
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for c in 0..8 {
            let p = Vec3::new(
                if c & 1 == 0 { b.min.x } else { b.max.x },
                if c & 2 == 0 { b.min.y } else { b.max.y },
                if c & 4 == 0 { b.min.z } else { b.max.z },
            );
            let q = scan.index_of(p).as_vec3();
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let outside = (0..3).any(|a| lo[a] < 0.0 || hi[a] > (scan.dims[a] - 1) as f32);
        let mut r = (f32::INFINITY, f32::NEG_INFINITY);
        let bl = [0, 1, 2].map(|a| ((lo[a].max(0.0) as usize) / BRICK).min(scan.bricks[a] - 1));
        let bh = [0, 1, 2].map(|a| ((hi[a].max(0.0) as usize) / BRICK).min(scan.bricks[a] - 1));
        if (bh[0] - bl[0] + 1) * (bh[1] - bl[1] + 1) * (bh[2] - bl[2] + 1) > 4096 {
            // A box over much of the scan: its whole range.
            r = scan.value_range;
        } else {
            for z in bl[2]..=bh[2] {
                for y in bl[1]..=bh[1] {
                    for x in bl[0]..=bh[0] {
                        let (a, c) = scan.ranges[x + scan.bricks[0] * (y + scan.bricks[1] * z)];
                        r = (r.0.min(a), r.1.max(c));
                    }
                }
            }
        }
        let mut out = Interval::new(self.level - r.1, self.level - r.0);
        if outside {
            out.hi = out.hi.max(self.value(b.max + Vec3::splat(f32::MAX.sqrt())));
        }
        out
    }
}
