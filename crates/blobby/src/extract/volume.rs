//! Isosurfaces of scalar volumes, in world coordinates.

use super::{ExtractError, ExtractOptions, ExtractStats, NormalMode, extract};
use crate::grid::Grid3;
use crate::mesh::Mesh;
use crate::sample::{BRICK, BRICK_NODES, BrickFill, BrickSource};
use crate::volume::Volume;
use glam::{DMat3, DVec3, Vec3};
use std::cell::RefCell;

/// Which side of the iso level is inside.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Inside {
    /// Samples above the iso level are inside (bone in a CT scan).
    #[default]
    Above,
    /// Samples below the iso level are inside.
    Below,
}

/// Settings for [`extract_volume`].
#[derive(Clone, Debug, Default)]
pub struct VolumeOptions {
    /// Extraction settings; [`NormalMode::Gradient`] means central differences on the grid.
    pub extract: ExtractOptions,
    /// Which side is inside.
    pub inside: Inside,
    /// Close surfaces cut by the volume's boundary: the volume is surrounded by one layer of
    /// outside samples, so the caps lie within a thousandth of a voxel of the boundary.
    pub close: bool,
}

/// Extracts the isosurface `iso` of `vol`, placed by the volume's voxel-to-world frame
/// (spacing, origin, directions; a mirrored frame keeps triangles outward).
pub fn extract_volume(vol: &Volume, iso: f64, opts: &VolumeOptions) -> Result<Mesh, ExtractError> {
    extract_volume_stats(vol, iso, opts).map(|(m, _)| m)
}

/// [`extract_volume`] with the extraction's counters ([`ExtractStats::boundary_crossings`]
/// tells a surface cut by the volume's boundary).
pub fn extract_volume_stats(
    vol: &Volume,
    iso: f64,
    opts: &VolumeOptions,
) -> Result<(Mesh, ExtractStats), ExtractError> {
    vol.validate()?;
    vol.check_geometry()?;
    vol.check_finite()?;
    if vol.dims.iter().any(|&n| n + 2 > Grid3::MAX_DIM as usize) {
        return Err(ExtractError::Input(format!(
            "a volume of {}x{}x{} samples is larger than {} per axis",
            vol.dims[0],
            vol.dims[1],
            vol.dims[2],
            Grid3::MAX_DIM
        )));
    }
    if !iso.is_finite() {
        return Err(ExtractError::Input(format!(
            "the iso level must be finite, found {iso}"
        )));
    }
    let d = vol.dims;
    if d.iter().any(|&x| x < 2) {
        return Err(ExtractError::Input(format!(
            "a volume needs at least 2 samples along each axis, found {}x{}x{}",
            d[0], d[1], d[2]
        )));
    }
    let pad = opts.close as usize;
    let dims = [d[0] + 2 * pad, d[1] + 2 * pad, d[2] + 2 * pad];
    let sign = match opts.inside {
        Inside::Above => 1.0,
        Inside::Below => -1.0,
    };
    let (lo, hi) = vol.value_range();
    // Samples are converted to f32 for extraction: values, the level and world positions
    // must fit.
    let limit = f32::MAX as f64 / 4.0;
    if lo.abs().max(hi.abs()) > limit || iso.abs() > limit {
        return Err(ExtractError::Input(format!(
            "values {lo} .. {hi} or the iso level {iso} are beyond what 32-bit floats hold"
        )));
    }
    for c in 0..8 {
        let ijk = [0, 1, 2].map(|a| ((c >> a) & 1) as f64 * (d[a] - 1) as f64);
        if vol.index_to_world(ijk).iter().any(|x| x.abs() > limit) {
            return Err(ExtractError::Input(
                "the volume's world coordinates are beyond what 32-bit floats hold".into(),
            ));
        }
    }
    // Any finite outside value will do for the padding: crossings are clamped near the
    // data's boundary anyway.
    let spread = (hi - iso).abs().max((lo - iso).abs());
    let pad_value = ((spread + 1.0) * 1e3).min(f32::MAX as f64 / 2.0) as f32;
    let grid = Grid3 {
        origin: Vec3::splat(-(pad as f32)),
        spacing: Vec3::ONE,
        dims: dims.map(|x| x as u32),
    };
    let src = VolumeSource {
        vol,
        grid,
        pad,
        sign,
        iso,
        pad_value,
    };
    let mut eo = opts.extract.clone();
    if eo.normals == NormalMode::Gradient {
        eo.normals = NormalMode::Grid;
    }
    let (mut mesh, stats) = extract(&src, &eo)?;
    // Index space to world: p = origin + A i; normals by the inverse transpose of A.
    let ax = vol.axes;
    let a = DMat3::from_cols(ax[0].into(), ax[1].into(), ax[2].into());
    let origin = DVec3::from(vol.origin);
    let nt = a.inverse().transpose();
    for p in &mut mesh.positions {
        *p = (origin + a * Vec3::from(*p).as_dvec3())
            .as_vec3()
            .to_array();
    }
    for nrm in &mut mesh.normals {
        *nrm = (nt * Vec3::from(*nrm).as_dvec3())
            .normalize_or_zero()
            .as_vec3()
            .to_array();
    }
    if a.determinant() < 0.0 {
        // A mirrored frame turns the winding inside out; the normals stay outward.
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    Ok((mesh, stats))
}

/// Serves a [`Volume`] brick by brick, converting each brick's samples from the stored type
/// (no f32 copy of the whole volume), relative to the iso level, with an optional layer of
/// outside samples around it.
struct VolumeSource<'a> {
    vol: &'a Volume,
    grid: Grid3,
    pad: usize,
    sign: f64,
    iso: f64,
    pad_value: f32,
}

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

impl VolumeSource<'_> {
    #[inline]
    fn rel(&self, v: f32) -> f32 {
        (self.sign * (self.iso - v as f64)) as f32
    }
}

impl BrickSource for VolumeSource<'_> {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn fill(&self, b: [u32; 3], out: &mut [f32]) -> BrickFill {
        let d = self.vol.dims;
        let gd = self.grid.dims.map(|x| x as usize);
        // Grid node n (padded) is volume voxel n - pad.
        let base = [0, 1, 2].map(|a| b[a] as usize * BRICK);
        let mut vlo = [0usize; 3];
        let mut vhi = [0usize; 3];
        for a in 0..3 {
            let first = base[a];
            let last = (base[a] + BRICK).min(gd[a] - 1);
            vlo[a] = first.saturating_sub(self.pad).min(d[a]);
            vhi[a] = (last + 1).saturating_sub(self.pad).min(d[a]);
        }
        let size = [0, 1, 2].map(|a| vhi[a].saturating_sub(vlo[a]));
        // Fast path: a whole brick inside the volume is copied straight into `out`.
        let whole = (0..3).all(|a| {
            size[a] == BRICK_NODES && base[a] + BRICK < gd[a] && vlo[a] + self.pad == base[a]
        });
        if whole && self.vol.copy_brick_f32(vlo, size, out).is_ok() {
            for v in out.iter_mut() {
                *v = self.rel(*v);
            }
            return BrickFill::classify(out);
        }
        // Per axis, the scratch coordinate of each brick node, or None outside the volume.
        let map = |a: usize| -> [Option<usize>; BRICK_NODES] {
            std::array::from_fn(|x| {
                let g = (base[a] + x).min(gd[a] - 1);
                let v = g as isize - self.pad as isize - vlo[a] as isize;
                (v >= 0 && (v as usize) < size[a]).then_some(v as usize)
            })
        };
        let (mx, my, mz) = (map(0), map(1), map(2));
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let n = size[0] * size[1] * size[2];
            s.resize(n, 0.0);
            let ok = n == 0 || self.vol.copy_brick_f32(vlo, size, &mut s[..n]).is_ok();
            for z in 0..BRICK_NODES {
                for y in 0..BRICK_NODES {
                    let o = (y + BRICK_NODES * z) * BRICK_NODES;
                    let row = match (ok, my[y], mz[z]) {
                        (true, Some(j), Some(k)) => Some(size[0] * (j + size[1] * k)),
                        _ => None,
                    };
                    for x in 0..BRICK_NODES {
                        let v = match (row, mx[x]) {
                            (Some(r), Some(i)) => self.rel(s[r + i]),
                            _ => self.pad_value,
                        };
                        out[o + x] = v;
                    }
                }
            }
        });
        BrickFill::classify(out)
    }

    fn node(&self, i: i64, j: i64, k: i64) -> f32 {
        let g = self.grid.dims.map(|x| x as i64);
        let c = [
            i.clamp(0, g[0] - 1),
            j.clamp(0, g[1] - 1),
            k.clamp(0, g[2] - 1),
        ];
        let p = self.pad as i64;
        let d = self.vol.dims.map(|x| x as i64);
        let v = [c[0] - p, c[1] - p, c[2] - p];
        if (0..3).all(|a| v[a] >= 0 && v[a] < d[a]) {
            self.rel(
                self.vol
                    .get_f32(v[0] as usize, v[1] as usize, v[2] as usize),
            )
        } else {
            self.pad_value
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::DenseSource;

    /// The brick-by-brick volume source (fast path for whole bricks, slow path at the edges
    /// and with padding) gives exactly the mesh of a dense array of the same values.
    #[test]
    fn volume_source_matches_a_dense_array() {
        let dims = [29usize, 34, 21];
        let n = dims[0] * dims[1] * dims[2];
        let f = |i: usize| {
            let (x, y, z) = (
                i % dims[0],
                (i / dims[0]) % dims[1],
                i / (dims[0] * dims[1]),
            );
            let p = Vec3::new(x as f32 - 14.0, y as f32 - 16.5, z as f32 - 10.0);
            (p.length() - 8.0) * 100.0 + 37.0 * ((x * 7 + y * 3 + z) % 5) as f32
        };
        let vol = Volume::new(dims, (0..n).map(|i| f(i) as i16).collect::<Vec<i16>>()).unwrap();
        let iso = 150.0;
        for close in [false, true] {
            let opts = VolumeOptions {
                extract: ExtractOptions {
                    normals: NormalMode::None,
                    ..Default::default()
                },
                close,
                ..Default::default()
            };
            let a = extract_volume(&vol, iso, &opts).unwrap();
            let pad = close as usize;
            let pd = dims.map(|d| d + 2 * pad);
            let (lo, hi) = vol.value_range();
            let big = (((hi - iso).abs().max((lo - iso).abs()) + 1.0) * 1e3) as f32;
            let mut vals = vec![big; pd[0] * pd[1] * pd[2]];
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let v = vol.get(i, j, k);
                        vals[(i + pad) + pd[0] * ((j + pad) + pd[1] * (k + pad))] =
                            (iso - v) as f32;
                    }
                }
            }
            let grid = Grid3 {
                origin: Vec3::splat(-(pad as f32)),
                spacing: Vec3::ONE,
                dims: pd.map(|d| d as u32),
            };
            let src = DenseSource::new(grid, &vals).unwrap();
            let (b, _) = extract(&src, &opts.extract).unwrap();
            assert_eq!(a.triangles, b.triangles, "close {close}");
            assert_eq!(a.positions.len(), b.positions.len());
            for (p, q) in a.positions.iter().zip(&b.positions) {
                for c in 0..3 {
                    assert!((p[c] - q[c]).abs() < 1e-4, "close {close}: {p:?} vs {q:?}");
                }
            }
            assert!(!a.triangles.is_empty());
        }
    }
}
