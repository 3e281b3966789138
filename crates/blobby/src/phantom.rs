//! Synthetic test volumes: a 3D Shepp–Logan head phantom in Hounsfield units.
//!
//! The modified 3D Shepp–Logan phantom (ten ellipsoids: skull, brain, ventricles, small
//! features; Shepp and Logan 1974, Toft 1996), with a scalp layer added outside the skull so
//! that skin and bone are different surfaces, as in a head CT. Values are 12-bit Hounsfield
//! units stored as `i16`: air -1000, scalp and brain 40, skull 1000, ventricles 0.

use crate::volume::Volume;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// (HU added, semi-axes, centre, rotation about z in degrees), in the unit cube [-1, 1]^3.
const ELLIPSOIDS: [(f64, [f64; 3], [f64; 3], f64); 11] = [
    (1040.0, [0.7383, 0.9844, 0.8667], [0.0, 0.0, 0.0], 0.0), // scalp (7 % larger)
    (960.0, [0.69, 0.92, 0.81], [0.0, 0.0, 0.0], 0.0),        // skull
    (-960.0, [0.6624, 0.874, 0.78], [0.0, -0.0184, 0.0], 0.0), // brain
    (-40.0, [0.11, 0.31, 0.22], [0.22, 0.0, 0.0], -18.0),     // ventricles
    (-40.0, [0.16, 0.41, 0.28], [-0.22, 0.0, 0.0], 18.0),
    (30.0, [0.21, 0.25, 0.41], [0.0, 0.35, -0.15], 0.0),
    (30.0, [0.046, 0.046, 0.05], [0.0, 0.1, 0.25], 0.0),
    (30.0, [0.046, 0.046, 0.05], [0.0, -0.1, 0.25], 0.0),
    (60.0, [0.046, 0.023, 0.05], [-0.08, -0.605, 0.0], 0.0),
    (60.0, [0.023, 0.023, 0.02], [0.0, -0.606, 0.0], 0.0),
    (60.0, [0.023, 0.046, 0.02], [0.06, -0.605, 0.0], 0.0),
];

/// Iso level of the skin (air to scalp) in Hounsfield units.
pub const SKIN_HU: f64 = -500.0;
/// Iso level of bone.
pub const BONE_HU: f64 = 300.0;

/// A head phantom of `dims` voxels with `spacing` (mm), centred on the world origin; the
/// phantom's unit cube spans the volume along each axis.
pub fn head_phantom(dims: [usize; 3], spacing: [f64; 3]) -> Volume {
    let [nx, ny, nz] = dims;
    let half = [0, 1, 2].map(|a| ((dims[a].max(2) - 1) as f64) / 2.0);
    let shapes: Vec<(f64, DVec3, DVec3, DMat3)> = ELLIPSOIDS
        .iter()
        .map(|&(hu, ax, c, deg)| {
            let r = DMat3::from_rotation_z(-deg.to_radians());
            (hu, DVec3::from(ax).recip(), DVec3::from(c), r)
        })
        .collect();
    let data: Vec<i16> = (0..nz)
        .into_par_iter()
        .flat_map_iter(|k| {
            let shapes = &shapes;
            (0..ny).flat_map(move |j| {
                (0..nx).map(move |i| {
                    let p = DVec3::new(
                        (i as f64 - half[0]) / half[0],
                        (j as f64 - half[1]) / half[1],
                        (k as f64 - half[2]) / half[2],
                    );
                    let mut hu = -1000.0;
                    for (v, inv, c, r) in shapes {
                        let q = (*r * (p - *c)) * *inv;
                        if q.length_squared() <= 1.0 {
                            hu += v;
                        }
                    }
                    hu as i16
                })
            })
        })
        .collect();
    let origin = [0, 1, 2].map(|a| -half[a] * spacing[a]);
    Volume::new(dims, data)
        .expect("dims match the data")
        .with_spacing(spacing)
        .with_origin(origin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phantom_has_air_scalp_bone_and_brain() {
        let v = head_phantom([32, 40, 36], [1.0, 0.9, 1.2]);
        assert_eq!(v.get(0, 0, 0), -1000.0);
        assert_eq!(v.get(16, 20, 18), 40.0, "brain at the centre");
        let (lo, hi) = v.value_range();
        assert_eq!((lo, hi), (-1000.0, 1000.0));
        assert!(v.get(16, 1, 18) > SKIN_HU, "scalp near the edge");
    }
}
