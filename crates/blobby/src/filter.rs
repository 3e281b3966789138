//! Volume filters: Gaussian smoothing, downsampling and cropping.
//!
//! Every filter returns a new [`Volume`] with its frame (origin and axes) updated so that
//! each output voxel keeps its world position:
//!
//! * [`gaussian_smooth`]: same grid and frame, `f32` (rescaled) values;
//! * [`downsample`]: every `step`-th voxel, same origin, axes times `step`, stored type and
//!   rescale kept;
//! * [`crop`]: an index box, origin moved to its first voxel, stored type and rescale kept.
//!
//! The work is split over z slabs with rayon; every output value is computed by a fixed
//! sequence of operations from the input, so results do not depend on the number of threads.

use rayon::prelude::*;
use thiserror::Error;

use crate::volume::{Volume, VolumeData, VolumeError, fmt_dims};

/// Gaussian kernels wider than this many voxels on either side are refused.
pub const MAX_KERNEL_RADIUS: usize = 1 << 20;

/// Errors from the volume filters.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum FilterError {
    /// The input volume is inconsistent (its data length does not match its dimensions).
    #[error(transparent)]
    Volume(#[from] VolumeError),
    /// The Gaussian width is negative, NaN or infinite.
    #[error("Gaussian sigma must be finite and non-negative, got {sigma}")]
    InvalidSigma {
        /// The sigma given (world units).
        sigma: f64,
    },
    /// An index axis has a zero or non-finite world length, so a world sigma cannot be
    /// converted to voxels along it.
    #[error("axis {axis} has spacing {spacing}: cannot convert a world-unit sigma to voxels")]
    BadSpacing {
        /// The index axis (0, 1 or 2).
        axis: usize,
        /// Its world length.
        spacing: f64,
    },
    /// The Gaussian kernel would be wider than [`MAX_KERNEL_RADIUS`].
    #[error(
        "a Gaussian of sigma {sigma} is {radius} voxels wide along axis {axis} \
         (at most {MAX_KERNEL_RADIUS} supported)"
    )]
    KernelTooLarge {
        /// The sigma given (world units).
        sigma: f64,
        /// The index axis.
        axis: usize,
        /// The kernel radius it needs, in voxels.
        radius: f64,
    },
    /// A downsampling step of zero.
    #[error("the downsampling step must be at least 1")]
    ZeroStep,
    /// A crop box with no voxels along some axis (`min >= max`).
    #[error(
        "crop box [{}, {}, {}]..[{}, {}, {}] of the {} volume is empty",
        min[0], min[1], min[2], max[0], max[1], max[2], fmt_dims(*dims)
    )]
    EmptyCrop {
        /// First voxel of the box (inclusive).
        min: [usize; 3],
        /// End of the box (exclusive).
        max: [usize; 3],
        /// The volume's dimensions.
        dims: [usize; 3],
    },
    /// A crop box reaching past the volume (`max > dims`).
    #[error(
        "crop box [{}, {}, {}]..[{}, {}, {}] does not fit in the {} volume",
        min[0], min[1], min[2], max[0], max[1], max[2], fmt_dims(*dims)
    )]
    CropOutOfRange {
        /// First voxel of the box (inclusive).
        min: [usize; 3],
        /// End of the box (exclusive).
        max: [usize; 3],
        /// The volume's dimensions.
        dims: [usize; 3],
    },
}

/// A normalised, sampled Gaussian `w[j] ∝ exp(-(j - r)^2 / (2 s^2))`, `j = 0..=2r`, with the
/// prefix sums needed to fold the taps that fall outside the data onto the edge values.
struct Kernel {
    r: usize,
    w: Vec<f32>,
    /// `prefix[k] = w[0] + ... + w[k - 1]`, `k = 0..=2r+1`.
    prefix: Vec<f32>,
}

impl Kernel {
    fn new(sigma_vox: f64, r: usize) -> Self {
        let raw: Vec<f64> = (0..=2 * r)
            .map(|j| {
                let o = j as f64 - r as f64;
                {
                    let z = o / sigma_vox;
                    (-0.5 * z * z).exp()
                }
            })
            .collect();
        let total: f64 = raw.iter().sum();
        let w: Vec<f32> = raw.iter().map(|x| (x / total) as f32).collect();
        let mut prefix = Vec::with_capacity(w.len() + 1);
        let mut acc = 0.0f64;
        prefix.push(0.0);
        for x in &raw {
            acc += x / total;
            prefix.push(acc as f32);
        }
        Kernel { r, w, prefix }
    }

    /// Total weight of the taps left of index 0 for output position `i` (clamped to 0).
    fn low(&self, i: usize) -> f32 {
        self.prefix[self.r.saturating_sub(i)]
    }

    /// Total weight of the taps right of index `n - 1` for output position `i`.
    fn high(&self, i: usize, n: usize) -> f32 {
        let k = (self.r + n - i).min(2 * self.r + 1);
        self.prefix[2 * self.r + 1] - self.prefix[k]
    }
}

/// Clamp-to-edge convolution of one contiguous line.
fn conv_row(src: &[f32], dst: &mut [f32], k: &Kernel) {
    let n = src.len();
    let r = k.r;
    for (i, d) in dst.iter_mut().enumerate() {
        let lo = i.saturating_sub(r);
        let hi = (i + r).min(n - 1);
        let taps = &k.w[lo + r - i..=hi + r - i];
        let mut acc: f32 = taps.iter().zip(&src[lo..=hi]).map(|(w, x)| w * x).sum();
        if i < r {
            acc += k.low(i) * src[0];
        }
        if i + r > n - 1 {
            acc += k.high(i, n) * src[n - 1];
        }
        *d = acc;
    }
}

/// `out += w * x`.
fn axpy(out: &mut [f32], w: f32, x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o += w * v;
    }
}

/// Clamp-to-edge convolution across lines: `src` holds `n` lines of `len` values and `out`
/// receives the filtered line `i`.
fn conv_lines(src: &[f32], out: &mut [f32], len: usize, n: usize, i: usize, k: &Kernel) {
    let line = |m: usize| &src[m * len..(m + 1) * len];
    let r = k.r;
    out.fill(0.0);
    if i < r {
        axpy(out, k.low(i), line(0));
    }
    let lo = i.saturating_sub(r);
    let hi = (i + r).min(n - 1);
    for m in lo..=hi {
        axpy(out, k.w[m + r - i], line(m));
    }
    if i + r > n - 1 {
        axpy(out, k.high(i, n), line(n - 1));
    }
}

/// One separable pass along `axis` from `src` into `dst` (both x fastest, `dims`).
fn pass(axis: usize, dims: [usize; 3], src: &[f32], dst: &mut [f32], k: &Kernel) {
    let [nx, ny, nz] = dims;
    let slab = nx * ny;
    match axis {
        0 => dst
            .par_chunks_mut(nx)
            .zip(src.par_chunks(nx))
            .for_each(|(d, s)| conv_row(s, d, k)),
        1 => dst
            .par_chunks_mut(slab)
            .zip(src.par_chunks(slab))
            .for_each(|(d, s)| {
                for (j, row) in d.chunks_mut(nx).enumerate() {
                    conv_lines(s, row, nx, ny, j, k);
                }
            }),
        _ => dst
            .par_chunks_mut(slab)
            .enumerate()
            .for_each(|(z, d)| conv_lines(src, d, slab, nz, z, k)),
    }
}

/// The volume's values as `f32`, converted slab by slab in parallel.
fn to_f32(vol: &Volume) -> Result<Vec<f32>, FilterError> {
    let [nx, ny, _] = vol.dims;
    let mut out = vec![0.0f32; vol.len()];
    out.par_chunks_mut(nx * ny)
        .enumerate()
        .try_for_each(|(z, chunk)| vol.copy_brick_f32([0, 0, z], [nx, ny, 1], chunk))?;
    Ok(out)
}

/// Gaussian smoothing with a standard deviation of `sigma_mm` world units (millimetres for
/// a scan).
///
/// Algorithm: a separable convolution, one pass per index axis, with the sampled Gaussian
/// `exp(-o^2 / 2 s_a^2)` normalised to sum 1, where `s_a = sigma_mm / |axes[a]|` is the
/// sigma in voxels along axis `a` and the kernel radius is `ceil(3 s_a)` voxels. Taps beyond
/// the volume take the nearest edge value (clamp-to-edge boundary), folded into one weight
/// per edge so that a pass costs `O(min(2r + 1, n))` per voxel. For sheared axes the
/// per-axis conversion uses the axis lengths, i.e. the filter is a Gaussian in index space
/// scaled per axis, not an exact world-space isotropic Gaussian.
///
/// Guarantees: a constant volume stays constant (up to `f32` rounding), weights are
/// symmetric, values stay within the input range, and the result does not depend on the
/// thread count (each pass is parallel over rows or z slabs and computes every value in a
/// fixed order). NaN or infinite voxels spread over their kernel's footprint.
///
/// Output: `f32` values on the same grid and frame. The input is read through its rescale
/// (`stored * slope + intercept`, as [`Volume::copy_brick_f32`] does), so the output holds
/// the rescaled values and has the identity rescale. Axes of length 1 are left unfiltered
/// (clamping makes them constant). `sigma_mm == 0` returns an `f32` copy. Memory: the
/// output plus one scratch copy of the same size.
///
/// Errors: a negative or non-finite sigma, a zero or non-finite axis length (when
/// `sigma_mm > 0`), a kernel radius above [`MAX_KERNEL_RADIUS`], or an inconsistent volume.
pub fn gaussian_smooth(vol: &Volume, sigma_mm: f64) -> Result<Volume, FilterError> {
    vol.validate()?;
    if !(sigma_mm.is_finite() && sigma_mm >= 0.0) {
        return Err(FilterError::InvalidSigma { sigma: sigma_mm });
    }
    let dims = vol.dims;
    let spacing = vol.spacing();
    let mut kernels: [Option<Kernel>; 3] = [None, None, None];
    if sigma_mm > 0.0 {
        for a in 0..3 {
            if dims[a] < 2 {
                continue;
            }
            let sp = spacing[a];
            if !(sp.is_finite() && sp > 0.0) {
                return Err(FilterError::BadSpacing {
                    axis: a,
                    spacing: sp,
                });
            }
            let s = sigma_mm / sp;
            let radius = (3.0 * s).ceil();
            if radius.is_nan() || radius > MAX_KERNEL_RADIUS as f64 {
                return Err(FilterError::KernelTooLarge {
                    sigma: sigma_mm,
                    axis: a,
                    radius,
                });
            }
            kernels[a] = Some(Kernel::new(s, radius as usize));
        }
    }
    let mut cur = to_f32(vol)?;
    let mut scratch: Option<Vec<f32>> = None;
    for (axis, k) in kernels.iter().enumerate() {
        let Some(k) = k else { continue };
        let mut dst = scratch.take().unwrap_or_else(|| vec![0.0f32; cur.len()]);
        pass(axis, dims, &cur, &mut dst, k);
        scratch = Some(std::mem::replace(&mut cur, dst));
    }
    drop(scratch);
    Ok(Volume::new(dims, cur)?
        .with_origin(vol.origin)
        .with_axes(vol.axes))
}

/// Copies the voxels `start + step * (i, j, k)` for `(i, j, k) < out_dims` (all inside the
/// source), x fastest, in parallel over output z slabs.
fn gather<T: Copy + Default + Send + Sync>(
    src: &[T],
    dims: [usize; 3],
    start: [usize; 3],
    step: usize,
    out_dims: [usize; 3],
) -> Vec<T> {
    let [nx, ny, _] = dims;
    let [ox, oy, oz] = out_dims;
    let mut out = vec![T::default(); ox * oy * oz];
    out.par_chunks_mut(ox * oy)
        .enumerate()
        .for_each(|(k, slab)| {
            let z = start[2] + k * step;
            for (j, row) in slab.chunks_mut(ox).enumerate() {
                let y = start[1] + j * step;
                let base = start[0] + nx * (y + ny * z);
                if step == 1 {
                    row.copy_from_slice(&src[base..base + ox]);
                } else {
                    for (i, d) in row.iter_mut().enumerate() {
                        *d = src[base + i * step];
                    }
                }
            }
        });
    out
}

/// Applies `gather` to the typed vector of a [`VolumeData`], keeping the variant.
macro_rules! gather_data {
    ($data:expr, $($args:expr),*) => {
        match $data {
            VolumeData::U8(v) => VolumeData::U8(gather(v, $($args),*)),
            VolumeData::I8(v) => VolumeData::I8(gather(v, $($args),*)),
            VolumeData::U16(v) => VolumeData::U16(gather(v, $($args),*)),
            VolumeData::I16(v) => VolumeData::I16(gather(v, $($args),*)),
            VolumeData::U32(v) => VolumeData::U32(gather(v, $($args),*)),
            VolumeData::I32(v) => VolumeData::I32(gather(v, $($args),*)),
            VolumeData::U64(v) => VolumeData::U64(gather(v, $($args),*)),
            VolumeData::I64(v) => VolumeData::I64(gather(v, $($args),*)),
            VolumeData::F32(v) => VolumeData::F32(gather(v, $($args),*)),
            VolumeData::F64(v) => VolumeData::F64(gather(v, $($args),*)),
        }
    };
}

/// Keeps every `step`-th voxel along each axis, starting with voxel `(0, 0, 0)` (plain
/// decimation, no pre-filtering: smooth first with [`gaussian_smooth`] to avoid aliasing).
///
/// The output has `ceil(n / step)` voxels along an axis of `n`, the same origin, axes
/// multiplied by `step` (so every kept voxel keeps its world position), the stored scalar
/// type and the value rescale. `step == 1` gives a copy. Errors: `step == 0`, or an inconsistent volume.
pub fn downsample(vol: &Volume, step: usize) -> Result<Volume, FilterError> {
    vol.validate()?;
    if step == 0 {
        return Err(FilterError::ZeroStep);
    }
    let dims = vol.dims;
    let out_dims = dims.map(|n| n.div_ceil(step));
    let data = gather_data!(&vol.data, dims, [0, 0, 0], step, out_dims);
    let s = step as f64;
    Ok(Volume::new(out_dims, data)?
        .with_origin(vol.origin)
        .with_axes(vol.axes.map(|a| a.map(|c| c * s)))
        .with_rescale(vol.rescale[0], vol.rescale[1]))
}

/// The voxels with `min[a] <= index[a] < max[a]` on every axis, as a volume of their own.
///
/// The origin moves to the world position of voxel `min` (`index_to_world(min)`); the axes,
/// the stored scalar type and the value rescale are kept, so every voxel keeps its world position. Errors:
/// an empty box (`min[a] >= max[a]` on some axis) or one reaching past the volume
/// (`max[a] > dims[a]`), both naming the box and the dimensions; or an inconsistent volume.
pub fn crop(vol: &Volume, min: [usize; 3], max: [usize; 3]) -> Result<Volume, FilterError> {
    vol.validate()?;
    let dims = vol.dims;
    if (0..3).any(|a| max[a] > dims[a]) {
        return Err(FilterError::CropOutOfRange { min, max, dims });
    }
    if (0..3).any(|a| min[a] >= max[a]) {
        return Err(FilterError::EmptyCrop { min, max, dims });
    }
    let size = [0, 1, 2].map(|a| max[a] - min[a]);
    let data = gather_data!(&vol.data, dims, min, 1, size);
    let origin = vol.index_to_world(min.map(|x| x as f64));
    Ok(Volume::new(size, data)?
        .with_origin(origin)
        .with_axes(vol.axes)
        .with_rescale(vol.rescale[0], vol.rescale[1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(v: &Volume) -> Vec<f64> {
        (0..v.len()).map(|i| v.data.get_f64(i).unwrap()).collect()
    }

    #[test]
    fn kernel_is_normalised_and_symmetric() {
        let k = Kernel::new(1.5, 5);
        let s: f32 = k.w.iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        for j in 0..5 {
            assert_eq!(k.w[j], k.w[10 - j]);
        }
        assert!((k.prefix[11] - 1.0).abs() < 1e-6);
        // Folded tails: every output position sums to one.
        let n: usize = 3;
        for i in 0..n {
            let lo = i.saturating_sub(5);
            let hi = (i + 5).min(n - 1);
            let mid: f32 = (lo..=hi).map(|m| k.w[m + 5 - i]).sum();
            let low = if i < 5 { k.low(i) } else { 0.0 };
            let t = mid + low + k.high(i, n);
            assert!((t - 1.0).abs() < 1e-6, "{i}: {t}");
        }
    }

    #[test]
    fn row_and_lines_agree() {
        let src: Vec<f32> = (0..17).map(|i| ((i * 7) % 5) as f32).collect();
        for r in [1usize, 3, 20] {
            let k = Kernel::new(r as f64 / 3.0, r);
            let mut a = vec![0.0; 17];
            conv_row(&src, &mut a, &k);
            for i in 0..17 {
                let mut b = [0.0f32];
                conv_lines(&src, &mut b, 1, 17, i, &k);
                assert!((a[i] - b[0]).abs() < 1e-5);
                // Brute force with explicit clamping.
                let e: f32 = (0..=2 * r)
                    .map(|j| {
                        let idx = (i as i64 + j as i64 - r as i64).clamp(0, 16) as usize;
                        k.w[j] * src[idx]
                    })
                    .sum();
                assert!((a[i] - e).abs() < 1e-5, "r {r} i {i}: {} vs {e}", a[i]);
            }
        }
    }

    #[test]
    fn downsample_keeps_type() {
        let v = Volume::new([5, 3, 2], (0..30).map(|x| x as i16).collect::<Vec<_>>()).unwrap();
        let d = downsample(&v, 2).unwrap();
        assert_eq!(d.dims, [3, 2, 1]);
        assert_eq!(d.data, VolumeData::I16(vec![0, 2, 4, 10, 12, 14]));
        assert_eq!(values(&downsample(&v, 1).unwrap()), values(&v));
        assert!(matches!(downsample(&v, 0), Err(FilterError::ZeroStep)));
        let one = downsample(&v, 100).unwrap();
        assert_eq!(one.dims, [1, 1, 1]);
    }

    #[test]
    fn crop_errors_name_box_and_dims() {
        let v = Volume::new([4, 4, 4], vec![0u8; 64]).unwrap();
        let e = crop(&v, [1, 1, 1], [5, 2, 2]).unwrap_err();
        assert!(matches!(e, FilterError::CropOutOfRange { .. }));
        let s = e.to_string();
        assert!(
            s.contains("[1, 1, 1]..[5, 2, 2]") && s.contains("4x4x4"),
            "{s}"
        );
        let e = crop(&v, [2, 1, 1], [2, 2, 2]).unwrap_err();
        assert!(matches!(e, FilterError::EmptyCrop { .. }), "{e}");
        assert!(crop(&v, [0; 3], [usize::MAX; 3]).is_err());
    }

    #[test]
    fn broken_volume_is_an_error() {
        let mut v = Volume::new([2, 2, 2], vec![0.0f32; 8]).unwrap();
        v.dims = [3, 3, 3];
        assert!(matches!(
            gaussian_smooth(&v, 1.0),
            Err(FilterError::Volume(_))
        ));
        assert!(matches!(downsample(&v, 2), Err(FilterError::Volume(_))));
        assert!(matches!(
            crop(&v, [0; 3], [1; 3]),
            Err(FilterError::Volume(_))
        ));
    }
}
