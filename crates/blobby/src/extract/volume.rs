//! Isosurfaces of scalar volumes, in world coordinates.

use super::{ExtractError, ExtractOptions, NormalMode, extract};
use crate::grid::Grid3;
use crate::mesh::Mesh;
use crate::sample::DenseSource;
use crate::volume::Volume;
use glam::{DMat3, DVec3, Vec3};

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
    vol.check_finite()?;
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
    let n = dims[0] * dims[1] * dims[2];
    let bytes = n as u64 * 4;
    if bytes > opts.extract.memory_limit {
        return Err(ExtractError::Grid(crate::grid::GridError::TooLarge {
            dims: dims.map(|x| x as u64),
            needed: crate::grid::human_bytes(bytes as f64),
            limit: crate::grid::human_bytes(opts.extract.memory_limit as f64),
        }));
    }
    // Values relative to the iso level, negative inside.
    let sign = match opts.inside {
        Inside::Above => 1.0,
        Inside::Below => -1.0,
    };
    let (lo, hi) = vol.value_range();
    let pad_value = (((hi - iso).abs().max((lo - iso).abs()) + 1.0) * 1e6) as f32;
    let mut values = vec![pad_value; n];
    let mut row = vec![0f32; d[0]];
    for k in 0..d[2] {
        for j in 0..d[1] {
            vol.copy_brick_f32([0, j, k], [d[0], 1, 1], &mut row)?;
            let o = pad + dims[0] * ((j + pad) + dims[1] * (k + pad));
            for (dst, &v) in values[o..o + d[0]].iter_mut().zip(&row) {
                *dst = (sign * (iso - v as f64)) as f32;
            }
        }
    }
    let grid = Grid3 {
        origin: Vec3::splat(-(pad as f32)),
        spacing: Vec3::ONE,
        dims: dims.map(|x| x as u32),
    };
    let src =
        DenseSource::new(grid, &values).ok_or_else(|| ExtractError::Input("grid size".into()))?;
    let mut eo = opts.extract.clone();
    if eo.normals == NormalMode::Gradient {
        eo.normals = NormalMode::Grid;
    }
    let (mut mesh, _) = extract(&src, &eo)?;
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
    Ok(mesh)
}
