//! Isosurfaces of scalar volumes, in world coordinates.

use super::dense::{
    self, DenseError, Frame, Nodes, pack_row, pack_row_with, pack64_16, pack64_f32,
};
use super::{ExtractError, ExtractOptions, ExtractStats, NormalMode};
use crate::grid::Grid3;
use crate::mesh::Mesh;
use crate::volume::{Lanes, Volume, Voxel, with_data};
use glam::{DMat3, DVec3};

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
    let mut mesh = Mesh::new();
    let stats = extract_volume_into(vol, iso, opts, &mut mesh)?;
    Ok((mesh, stats))
}

/// [`extract_volume_stats`] into `mesh`, for an application that extracts again and again
/// (a slider on the level, an animation): the mesh's positions, triangles and normals are
/// replaced, written in place in the memory the mesh already holds where it is large
/// enough, which spares the allocation and the operating system's first touch of fresh
/// memory. The result is the same mesh, to the byte. After an error the mesh's contents
/// are unspecified.
pub fn extract_volume_into(
    vol: &Volume,
    iso: f64,
    opts: &VolumeOptions,
    mesh: &mut Mesh,
) -> Result<ExtractStats, ExtractError> {
    vol.validate()?;
    vol.check_geometry()?;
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
    // Samples are converted to f32 for extraction: values, the level and world positions
    // must fit.
    let limit = f32::MAX as f64 / 4.0;
    if iso.abs() > limit {
        return Err(ExtractError::Input(format!(
            "the iso level {iso} is beyond what 32-bit floats hold"
        )));
    }
    let mut reach = 0f64;
    for c in 0..8 {
        let ijk = [0, 1, 2].map(|a| ((c >> a) & 1) as f64 * (d[a] - 1) as f64);
        let w = vol.index_to_world(ijk);
        if w.iter().any(|x| x.abs() > limit) {
            return Err(ExtractError::Input(
                "the volume's world coordinates are beyond what 32-bit floats hold".into(),
            ));
        }
        reach = w.iter().fold(reach, |r, x| r.max(x.abs()));
    }
    let step = vol.spacing().into_iter().fold(f64::INFINITY, f64::min);
    crate::grid::check_precision(reach, step).map_err(ExtractError::Input)?;
    // Any finite outside value will do for the padding: crossings are clamped near the
    // data's boundary anyway. (Without padding, the values' range is checked while the
    // samples are classified, in the same pass.)
    let pad_value = if pad > 0 {
        let (lo, hi) = value_range_checked(vol, iso, f32::MAX as f64)?;
        let spread = (hi - iso).abs().max((lo - iso).abs());
        ((spread + 1.0) * 1e3).min(f32::MAX as f64 / 2.0) as f32
    } else {
        1.0
    };
    // Index space (of the padded grid) to world: p = origin + A (n - pad).
    let ax = vol.axes;
    let a = DMat3::from_cols(ax[0].into(), ax[1].into(), ax[2].into());
    let frame = Frame::new(DVec3::from(vol.origin) - a * DVec3::splat(pad as f64), a);
    let mut eo = opts.extract.clone();
    if eo.normals == NormalMode::Gradient {
        eo.normals = NormalMode::Grid;
    }
    // A float64 volume whose values all lie within a few 32-bit steps of the level would
    // lose its surface in the conversion to f32: its values are then taken relative to the
    // level in f64 first (an affine map, which moves no vertex).
    let narrow = matches!(vol.data, crate::volume::VolumeData::F64(_)) && {
        let (lo, hi) = vol.value_range();
        let m = lo.abs().max(hi.abs()).max(iso.abs());
        lo.is_finite() && hi.is_finite() && hi - lo < m * (f32::EPSILON as f64) * 2048.0
    };
    let map = if narrow { Some((1.0, -iso)) } else { None };
    let run = |map: Option<(f64, f64)>, mesh: &mut Mesh| {
        with_data!(&vol.data, v => {
            let mut nodes = VolumeNodes::new(v, vol, dims, pad, sign, iso, pad_value, limit);
            if let Some((scale, shift)) = map {
                nodes.remap(scale, shift);
            }
            dense::extract_nodes_into(&nodes, &frame, &eo, mesh)
        })
    };
    let stats = match run(map, mesh) {
        Ok(r) => r,
        Err(DenseError::Extract(e)) => return Err(e),
        Err(DenseError::BadValue) => {
            // Found while classifying. Finite values up to f32::MAX are valid data: their
            // differences may overflow f32, so they are meshed again scaled by 1/4 (exact:
            // the vertices do not move). Else the error names the first bad voxel.
            value_range_checked(vol, iso, f32::MAX as f64)?;
            match run(Some((0.25, map.map_or(0.0, |m| m.1 * 0.25))), mesh) {
                Ok(r) => r,
                Err(DenseError::Extract(e)) => return Err(e),
                Err(DenseError::BadValue) => {
                    return Err(ExtractError::Input(
                        "the volume holds values that cannot be meshed".into(),
                    ));
                }
            }
        }
    };
    Ok(stats)
}

/// The next f32 above `x` (finite `x`; `f32::next_up` needs a newer compiler than ours).
fn next_up(x: f32) -> f32 {
    if x == 0.0 {
        f32::from_bits(1)
    } else if x > 0.0 {
        f32::from_bits(x.to_bits() + 1)
    } else {
        f32::from_bits(x.to_bits() - 1)
    }
}

/// The next f32 below `x` (finite `x`).
fn next_down(x: f32) -> f32 {
    -next_up(-x)
}

/// `Ok((lo, hi))` when every value is finite and, like the level, within what 32-bit floats
/// hold (`limit`); else the error naming the first bad voxel or the range.
fn value_range_checked(vol: &Volume, iso: f64, limit: f64) -> Result<(f64, f64), ExtractError> {
    vol.check_finite()?;
    let (lo, hi) = vol.value_range();
    if lo.abs().max(hi.abs()) > limit {
        return Err(ExtractError::Input(format!(
            "values {lo} .. {hi} or the iso level {iso} are beyond what 32-bit floats hold"
        )));
    }
    Ok((lo, hi))
}

/// A [`Volume`]'s samples in their stored type (no f32 copy of the volume), relative to the
/// level, with an optional layer of outside samples around them.
struct VolumeNodes<'a, T: Voxel> {
    data: &'a [T],
    /// Samples per axis (without padding).
    size: [usize; 3],
    /// Nodes per axis (with padding).
    dims: [usize; 3],
    pad: usize,
    sign: f64,
    iso: f64,
    rescale: Option<[f64; 2]>,
    pad_value: f32,
    /// A value `v` (as f32, rescaled) is inside exactly when `v > threshold` (inside above)
    /// or `v < threshold` (inside below): the same test as `rel(v) < 0`, exactly.
    threshold: f32,
    above: bool,
    limit: f32,
    /// For 16-bit integer samples: the inside ones, as an interval of their
    /// [`dense::Lane16::biased`] values (empty when `lo > hi`).
    ints: Option<(i16, i16)>,
    /// Whether rows are checked sample by sample for values that cannot be meshed.
    row_check: bool,
}

impl<'a, T: Voxel> VolumeNodes<'a, T> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        data: &'a [T],
        vol: &Volume,
        dims: [usize; 3],
        pad: usize,
        sign: f64,
        iso: f64,
        pad_value: f32,
        limit: f64,
    ) -> Self {
        let mut n = Self {
            data,
            size: vol.dims,
            dims,
            pad,
            sign,
            iso,
            rescale: vol.is_rescaled().then_some(vol.rescale),
            pad_value,
            threshold: 0.0,
            above: sign > 0.0,
            limit: limit as f32,
            ints: None,
            row_check: T::FLOAT || vol.is_rescaled(),
        };
        n.threshold = n.find_threshold();
        n.ints = n.int_interval();
        n
    }

    /// Maps every value `v` to `v * scale + shift` (the level too) before it is compared or
    /// interpolated, in f64 on top of the volume's rescale: the same surface, with values
    /// that fit f32 (`scale` 1/4 for values near f32::MAX) or keep their precision relative
    /// to the level (`shift` = -level, for float64 values that f32 cannot tell apart).
    fn remap(&mut self, scale: f64, shift: f64) {
        let [slope, intercept] = self.rescale.unwrap_or([1.0, 0.0]);
        self.rescale = Some([slope * scale, intercept * scale + shift]);
        self.iso = self.iso * scale + shift;
        self.row_check = true;
        self.threshold = self.find_threshold();
        self.ints = self.int_interval();
    }

    /// For 16-bit integer samples, the interval of [`VolumeNodes::ints`]. The (rescaled) value
    /// is monotone in the sample (roundings keep order), so the samples that pass the
    /// threshold test are a prefix or a suffix of the type's range, found by bisection with
    /// the test itself. Also clears `row_check` when the range's ends are within the limit.
    fn int_interval(&mut self) -> Option<(i16, i16)> {
        let (min, max, bias) = match T::lanes(&self.data[..0]) {
            Lanes::I16(_) => (i16::MIN as i32, i16::MAX as i32, 0),
            Lanes::U16(_) => (0, u16::MAX as i32, 1 << 15),
            _ => return None,
        };
        // [`VolumeNodes::value`] of sample `s` (exact: 16-bit integers are f32 and f64).
        let value = |s: i32| match self.rescale {
            Some([slope, intercept]) => (s as f64 * slope + intercept) as f32,
            None => s as f32,
        };
        let t = self.threshold;
        let inside = |s: i32| {
            if self.above {
                value(s) > t
            } else {
                value(s) < t
            }
        };
        // The boundary between the ends `lo` (test `!at_lo`) and `hi`, by bisection.
        let split = |mut lo: i32, mut hi: i32, at_lo: bool| {
            while hi - lo > 1 {
                let mid = lo + (hi - lo) / 2;
                if inside(mid) == at_lo {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            (lo, hi)
        };
        let (lo, hi) = match (inside(min), inside(max)) {
            (true, true) => (min, max),
            (false, false) => (max, min),
            (false, true) => (split(min, max, false).1, max),
            (true, false) => (min, split(min, max, true).0),
        };
        if self.rescale.is_some() && [min, max].iter().all(|&s| value(s).abs() <= self.limit) {
            self.row_check = false;
        }
        Some(((lo - bias) as i16, (hi - bias) as i16))
    }

    /// The sample as f32, rescaled, exactly as [`Volume::get_f32`] gives it.
    #[inline]
    fn value(&self, s: T) -> f32 {
        match self.rescale {
            Some([slope, intercept]) => (s.to_f64() * slope + intercept) as f32,
            None => s.to_f32(),
        }
    }

    /// Relative to the level, negative inside.
    #[inline]
    fn rel_of(&self, v: f32) -> f32 {
        (self.sign * (self.iso - v as f64)) as f32
    }

    /// `rel_of` is monotone in `v`, so its sign changes at one f32: found by stepping from
    /// the level's nearest f32.
    fn find_threshold(&self) -> f32 {
        let inside = |v: f32| self.rel_of(v) < 0.0;
        let mut t = self.iso as f32;
        if self.above {
            // Largest t that is not inside: inside <=> v > t.
            while inside(t) {
                t = next_down(t);
            }
            while !inside(next_up(t)) {
                t = next_up(t);
            }
        } else {
            // Smallest t that is not inside: inside <=> v < t.
            while inside(t) {
                t = next_up(t);
            }
            while !inside(next_down(t)) {
                t = next_down(t);
            }
        }
        t
    }
}

impl<T: Voxel> Nodes for VolumeNodes<'_, T> {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }

    #[inline]
    fn prefetch(&self, j: usize, k: usize) {
        let p = self.pad;
        let [nx, ny, nz] = self.size;
        if j >= p && k >= p && j - p < ny && k - p < nz {
            super::dense::prefetch_row_ahead(self.data, ((j - p) + ny * (k - p)) * nx, nx);
        }
    }

    fn classify(&self, j: usize, k: usize, out: &mut [u64]) -> bool {
        out.fill(0);
        let p = self.pad;
        let [nx, ny, nz] = self.size;
        if j < p || k < p || j - p >= ny || k - p >= nz {
            return true;
        }
        let at = ((j - p) + ny * (k - p)) * nx;
        let row = &self.data[at..][..nx];
        super::dense::prefetch_row_ahead(self.data, at, nx);
        let t = self.threshold;
        match (self.ints, self.rescale.is_some(), self.above, T::lanes(row)) {
            (Some((lo, hi)), _, _, Lanes::I16(r)) => {
                pack_row_with(r, p, out, |c| pack64_16(c, lo, hi))
            }
            (Some((lo, hi)), _, _, Lanes::U16(r)) => {
                pack_row_with(r, p, out, |c| pack64_16(c, lo, hi))
            }
            (_, false, above, Lanes::F32(r)) => {
                // The validity check in the same pass: the value is the sample.
                let mut ok = true;
                pack_row_with(r, p, out, |c| {
                    let (m, good) = pack64_f32(c, t, !above, self.limit);
                    ok &= good;
                    m
                });
                return ok;
            }
            (_, false, true, _) => pack_row(row, p, out, |s| s.to_f32() > t),
            (_, false, false, _) => pack_row(row, p, out, |s| s.to_f32() < t),
            (_, true, true, _) => pack_row(row, p, out, |s| self.value(s) > t),
            (_, true, false, _) => pack_row(row, p, out, |s| self.value(s) < t),
        }
        if self.row_check {
            // NaN fails the comparison too.
            let lim = self.limit;
            row.iter()
                .fold(true, |ok, &s| ok & (self.value(s).abs() <= lim))
        } else {
            true
        }
    }

    #[inline]
    fn rel(&self, i: usize, j: usize, k: usize) -> f32 {
        let p = self.pad;
        let [nx, ny, nz] = self.size;
        let (i, j, k) = (i.wrapping_sub(p), j.wrapping_sub(p), k.wrapping_sub(p));
        if i < nx && j < ny && k < nz {
            self.rel_of(self.value(self.data[i + nx * (j + ny * k)]))
        } else {
            self.pad_value
        }
    }

    #[inline]
    fn row_rel(&self, j: usize, k: usize) -> impl Fn(usize) -> f32 + '_ {
        let p = self.pad;
        let [nx, ny, nz] = self.size;
        let (j, k) = (j.wrapping_sub(p), k.wrapping_sub(p));
        let row: &[T] = if j < ny && k < nz {
            &self.data[(j + ny * k) * nx..][..nx]
        } else {
            &[]
        };
        move |i| match row.get(i.wrapping_sub(p)) {
            Some(&s) => self.rel_of(self.value(s)),
            None => self.pad_value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extract::{Method, extract};
    use crate::sample::DenseSource;
    use glam::Vec3;

    /// A volume in its stored type (with and without a rescale, inside above or below, with
    /// and without padding, a level between samples and one exactly on them) gives exactly
    /// the mesh of a dense array of the same values relative to the level.
    #[test]
    fn volume_nodes_match_a_dense_array() {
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
        let stored: Vec<i16> = (0..n).map(|i| f(i) as i16).collect();
        let floats: Vec<f32> = (0..n).map(|i| f(i) * 0.01 + 0.3).collect();
        let cases = [
            (
                Volume::new(dims, stored.clone()).unwrap(),
                150.0,
                Inside::Above,
            ),
            (
                Volume::new(dims, stored.clone()).unwrap(),
                148.0,
                Inside::Below,
            ),
            (
                Volume::new(dims, stored.clone())
                    .unwrap()
                    .with_rescale(0.5, -1024.0),
                -950.25,
                Inside::Above,
            ),
            (
                Volume::new(dims, floats.clone()).unwrap(),
                1.8,
                Inside::Above,
            ),
            (
                Volume::new(dims, floats.clone()).unwrap(),
                f64::from(floats[n / 2]) + 1e-12,
                Inside::Below,
            ),
        ];
        for (c, (vol, iso, inside)) in cases.iter().enumerate() {
            let iso = *iso;
            for close in [false, true] {
                let opts = VolumeOptions {
                    extract: ExtractOptions {
                        normals: NormalMode::None,
                        ..Default::default()
                    },
                    close,
                    inside: *inside,
                };
                let a = extract_volume(vol, iso, &opts).unwrap();
                let sign = if *inside == Inside::Above { 1.0 } else { -1.0 };
                let pad = close as usize;
                let pd = dims.map(|d| d + 2 * pad);
                let (lo, hi) = vol.value_range();
                let big = (((hi - iso).abs().max((lo - iso).abs()) + 1.0) * 1e3) as f32;
                let mut vals = vec![big; pd[0] * pd[1] * pd[2]];
                for k in 0..dims[2] {
                    for j in 0..dims[1] {
                        for i in 0..dims[0] {
                            let v = vol.get_f32(i, j, k) as f64;
                            vals[(i + pad) + pd[0] * ((j + pad) + pd[1] * (k + pad))] =
                                (sign * (iso - v)) as f32;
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
                assert!(!a.triangles.is_empty(), "case {c} close {close}");
                assert_eq!(a.triangles, b.triangles, "case {c} close {close}");
                assert_eq!(a.positions.len(), b.positions.len());
                for (p, q) in a.positions.iter().zip(&b.positions) {
                    for x in 0..3 {
                        assert!((p[x] - q[x]).abs() < 1e-4, "case {c}: {p:?} vs {q:?}");
                    }
                }
            }
        }
    }

    /// Extracting into a mesh used before (larger or smaller, with or without normals) gives
    /// the mesh a new one gets, to the byte.
    #[test]
    fn extracting_into_a_used_mesh_is_the_same() {
        let dims = [40usize, 36, 30];
        let vals: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|i| {
                let (x, y, z) = (
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                );
                let p = Vec3::new(x as f32 - 19.5, y as f32 - 17.0, z as f32 - 14.2);
                p.length() - 9.0 + 2.0 * (0.4 * x as f32).sin() * (0.3 * y as f32).cos()
            })
            .collect();
        let vol = Volume::new(dims, vals).unwrap();
        let bits = |m: &Mesh| {
            let f = |v: &[[f32; 3]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            (f(&m.positions), m.triangles.clone(), f(&m.normals))
        };
        let mut kept = Mesh::new();
        for (iso, normals, method) in [
            (0.0, NormalMode::None, Method::Mc33),
            (-4.0, NormalMode::Gradient, Method::Mc33),
            (3.0, NormalMode::Faces, Method::Classic),
            (-4.0, NormalMode::None, Method::Classic),
            (0.0, NormalMode::Gradient, Method::Mc33),
        ] {
            let opts = VolumeOptions {
                extract: ExtractOptions {
                    normals,
                    method,
                    ..Default::default()
                },
                close: iso == 3.0,
                ..Default::default()
            };
            let (fresh, s1) = extract_volume_stats(&vol, iso, &opts).unwrap();
            let s2 = extract_volume_into(&vol, iso, &opts, &mut kept).unwrap();
            assert!(!fresh.triangles.is_empty());
            assert!(
                bits(&fresh) == bits(&kept),
                "iso {iso} {normals:?} {method:?}"
            );
            assert_eq!(s1.boundary_crossings, s2.boundary_crossings);
        }
    }

    /// The vector classification of 16-bit samples (an interval of sample values found by
    /// bisection) agrees with the scalar test on every sample value, with and without
    /// rescales (increasing and decreasing), inside above and below, and levels at, between
    /// and beyond the samples' values.
    #[test]
    fn sixteen_bit_rows_classify_exactly() {
        fn check<T: Voxel + Copy>(all: Vec<T>, cases: &[(f64, f64, [f64; 2])])
        where
            crate::volume::VolumeData: From<Vec<T>>,
        {
            let dims = [256usize, 256, 1];
            for &(iso, sign, [slope, intercept]) in cases {
                let mut vol = Volume::new(dims, all.clone()).unwrap();
                if [slope, intercept] != [1.0, 0.0] {
                    vol = vol.with_rescale(slope, intercept);
                }
                let n = VolumeNodes::new(&all[..], &vol, dims, 0, sign, iso, 1.0, 1e30);
                assert!(n.ints.is_some());
                let mut bits = [0u64; 4];
                for j in 0..dims[1] {
                    assert!(n.classify(j, 0, &mut bits));
                    for i in 0..dims[0] {
                        let inside = n.rel(i, j, 0) < 0.0;
                        let bit = bits[i / 64] >> (i % 64) & 1 == 1;
                        assert_eq!(
                            bit,
                            inside,
                            "iso {iso} sign {sign} rescale {slope} {intercept}: sample {:?}",
                            i + 256 * j
                        );
                    }
                }
            }
        }
        let cases = [
            (300.0, 1.0, [1.0, 0.0]),
            (300.5, -1.0, [1.0, 0.0]),
            (-1024.0, 1.0, [1.0, 0.0]),
            (-40000.0, 1.0, [1.0, 0.0]),
            (-40000.0, -1.0, [1.0, 0.0]),
            (40000.0, 1.0, [1.0, 0.0]),
            (70000.0, -1.0, [1.0, 0.0]),
            (300.0, 1.0, [1.0, -1024.0]),
            (-500.25, -1.0, [0.37, -1024.0]),
            (12.0, 1.0, [-0.5, 3.0]),
            (12.0, -1.0, [-0.5, 3.0]),
            (0.1, 1.0, [1e-3, 0.0]),
        ];
        check((i16::MIN..=i16::MAX).collect::<Vec<i16>>(), &cases);
        check((0..=u16::MAX).collect::<Vec<u16>>(), &cases);
    }

    /// The exact inside test of stored values agrees with the sign of the relative value,
    /// around levels that are and are not 32-bit floats.
    #[test]
    fn thresholds_split_exactly() {
        let vol = Volume::new([2, 2, 2], vec![0f32; 8]).unwrap();
        for iso in [0.5, 0.1, 1e-30, -3.0e7 + 0.25, 1.0 + 1e-12, -0.0] {
            for sign in [1.0, -1.0] {
                let data = [0f32; 8];
                let n = VolumeNodes::new(&data[..], &vol, [2, 2, 2], 0, sign, iso, 1.0, 1e30);
                let mut v = (iso as f32) - 4.0 * (iso as f32).abs().max(1e-30) * f32::EPSILON;
                for _ in 0..16 {
                    let inside = n.rel_of(v) < 0.0;
                    let by_threshold = if sign > 0.0 {
                        v > n.threshold
                    } else {
                        v < n.threshold
                    };
                    assert_eq!(inside, by_threshold, "iso {iso} sign {sign} v {v}");
                    v = next_up(v);
                }
            }
        }
    }
}
