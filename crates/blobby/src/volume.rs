//! Scalar volume data (CT/MR scans, simulation output) on a regular grid.
//!
//! A [`Volume`] keeps the scalar type it was stored with: a 16-bit scan stays a `Vec<u16>`
//! (or `Vec<i16>`); extraction reads it in that type, sample by sample, and filters convert
//! it to `f32` a brick or a row at a time ([`Volume::copy_brick_f32`]).
//!
//! Memory layout: x (the first index) is fastest, so voxel `(i, j, k)` lives at the linear
//! index `i + nx * (j + ny * k)`.
//!
//! Geometry: `axes[a]` is the world-space step of index axis `a`, so the world position of
//! voxel `(i, j, k)` is `origin + i * axes[0] + j * axes[1] + k * axes[2]`. The axes may be
//! sheared, rotated or mirrored; [`Volume::determinant`] is negative for a mirrored frame.
//!
//! Values: `rescale = [slope, intercept]` maps a stored value `s` to the value
//! `s * slope + intercept` (like DICOM's rescale or NIfTI's `scl_slope`/`scl_inter`). Every
//! value accessor ([`Volume::get`], [`Volume::try_get`], [`Volume::get_f32`],
//! [`Volume::copy_brick_f32`], [`Volume::brick_min_max`], [`Volume::value_range`],
//! [`Volume::check_finite`]) returns rescaled values; [`Volume::data`] keeps the stored ones.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// The scalar type of the stored voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScalarType {
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 8-bit integer.
    I8,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 16-bit integer.
    I16,
    /// Unsigned 32-bit integer.
    U32,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 64-bit integer.
    U64,
    /// Signed 64-bit integer.
    I64,
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float.
    F64,
}

impl ScalarType {
    /// Every scalar type, smallest first.
    pub const ALL: [ScalarType; 10] = [
        ScalarType::U8,
        ScalarType::I8,
        ScalarType::U16,
        ScalarType::I16,
        ScalarType::U32,
        ScalarType::I32,
        ScalarType::U64,
        ScalarType::I64,
        ScalarType::F32,
        ScalarType::F64,
    ];

    /// Size of one value in bytes.
    pub fn size(self) -> usize {
        match self {
            ScalarType::U8 | ScalarType::I8 => 1,
            ScalarType::U16 | ScalarType::I16 => 2,
            ScalarType::U32 | ScalarType::I32 | ScalarType::F32 => 4,
            ScalarType::U64 | ScalarType::I64 | ScalarType::F64 => 8,
        }
    }

    /// Short name: `uint8`, `int8`, `uint16`, `int16`, `uint32`, `int32`, `uint64`, `int64`,
    /// `float32`, `float64`.
    pub fn name(self) -> &'static str {
        match self {
            ScalarType::U8 => "uint8",
            ScalarType::I8 => "int8",
            ScalarType::U16 => "uint16",
            ScalarType::I16 => "int16",
            ScalarType::U32 => "uint32",
            ScalarType::I32 => "int32",
            ScalarType::U64 => "uint64",
            ScalarType::I64 => "int64",
            ScalarType::F32 => "float32",
            ScalarType::F64 => "float64",
        }
    }

    /// Whether this is a floating-point type (the only kind that can hold NaN or infinity).
    pub fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }
}

impl fmt::Display for ScalarType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A string that names no [`ScalarType`] (see [`ScalarType::from_str`]).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown scalar type '{name}' (expected u8, i8, u16, i16, u32, i32, u64, i64, f32 or f64)")]
pub struct ParseScalarTypeError {
    /// The text that was given.
    pub name: String,
}

impl FromStr for ScalarType {
    type Err = ParseScalarTypeError;

    /// Parses a type name, case-insensitively: the short Rust names (`u8`, `i16`, `f32`,
    /// ...), the [`ScalarType::name`]s (`uint8`, `int16`, `float32`, ...), and the C names
    /// `uchar`, `char`/`schar`, `ushort`, `short`, `uint`, `int`, `float`, `double`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        Ok(match t.as_str() {
            "u8" | "uint8" | "uchar" => ScalarType::U8,
            "i8" | "int8" | "char" | "schar" => ScalarType::I8,
            "u16" | "uint16" | "ushort" => ScalarType::U16,
            "i16" | "int16" | "short" => ScalarType::I16,
            "u32" | "uint32" | "uint" => ScalarType::U32,
            "i32" | "int32" | "int" => ScalarType::I32,
            "u64" | "uint64" => ScalarType::U64,
            "i64" | "int64" => ScalarType::I64,
            "f32" | "float32" | "float" => ScalarType::F32,
            "f64" | "float64" | "double" => ScalarType::F64,
            _ => {
                return Err(ParseScalarTypeError {
                    name: s.to_string(),
                });
            }
        })
    }
}

/// Byte order of multi-byte binary values in a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Endian {
    /// Least significant byte first (the default).
    #[default]
    Little,
    /// Most significant byte first.
    Big,
}

impl Endian {
    /// The byte order of the machine running this code.
    pub const NATIVE: Endian = if cfg!(target_endian = "big") {
        Endian::Big
    } else {
        Endian::Little
    };

    /// Whether this is [`Endian::Big`].
    pub fn is_big(self) -> bool {
        self == Endian::Big
    }
}

/// The voxel values of a [`Volume`], in their stored type, x fastest.
#[derive(Clone, PartialEq)]
pub enum VolumeData {
    /// Unsigned 8-bit values.
    U8(Vec<u8>),
    /// Signed 8-bit values.
    I8(Vec<i8>),
    /// Unsigned 16-bit values.
    U16(Vec<u16>),
    /// Signed 16-bit values.
    I16(Vec<i16>),
    /// Unsigned 32-bit values.
    U32(Vec<u32>),
    /// Signed 32-bit values.
    I32(Vec<i32>),
    /// Unsigned 64-bit values.
    U64(Vec<u64>),
    /// Signed 64-bit values.
    I64(Vec<i64>),
    /// 32-bit float values.
    F32(Vec<f32>),
    /// 64-bit float values.
    F64(Vec<f64>),
}

/// Runs `$body` with `$v` bound to the typed vector inside a [`VolumeData`]: one `match` per
/// call, so the body is monomorphised per scalar type.
macro_rules! with_data {
    ($data:expr, $v:ident => $body:expr) => {
        $crate::volume::with_data!(@arms $data, $v, $body;
            U8, I8, U16, I16, U32, I32, U64, I64, F32, F64)
    };
    (@arms $data:expr, $v:ident, $body:expr; $($variant:ident),*) => {
        match $data {
            $($crate::volume::VolumeData::$variant($v) => $body,)*
        }
    };
}

pub(crate) use with_data;

impl VolumeData {
    /// Number of values.
    pub fn len(&self) -> usize {
        with_data!(self, v => v.len())
    }

    /// Whether there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The stored scalar type.
    pub fn scalar_type(&self) -> ScalarType {
        match self {
            VolumeData::U8(_) => ScalarType::U8,
            VolumeData::I8(_) => ScalarType::I8,
            VolumeData::U16(_) => ScalarType::U16,
            VolumeData::I16(_) => ScalarType::I16,
            VolumeData::U32(_) => ScalarType::U32,
            VolumeData::I32(_) => ScalarType::I32,
            VolumeData::U64(_) => ScalarType::U64,
            VolumeData::I64(_) => ScalarType::I64,
            VolumeData::F32(_) => ScalarType::F32,
            VolumeData::F64(_) => ScalarType::F64,
        }
    }

    /// Value at a linear index as `f64` (64-bit integers beyond 2^53 are rounded), or `None`
    /// past the end.
    pub fn get_f64(&self, index: usize) -> Option<f64> {
        with_data!(self, v => v.get(index).map(|&x| Voxel::to_f64(x)))
    }

    /// Value at a linear index as `f32` (converted directly from the stored type), or `None`
    /// past the end.
    pub fn get_f32(&self, index: usize) -> Option<f32> {
        with_data!(self, v => v.get(index).map(|&x| Voxel::to_f32(x)))
    }
}

impl fmt::Debug for VolumeData {
    /// Prints the type, the length and the first few values, not the whole (possibly huge)
    /// vector.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 8;
        with_data!(self, v => {
            let head = &v[..v.len().min(SHOWN)];
            let more = if v.len() > SHOWN { ", .." } else { "" };
            write!(
                f,
                "{}(len {}, {:?}{})",
                self.scalar_type().name(),
                v.len(),
                head,
                more
            )
        })
    }
}

macro_rules! impl_from_vec {
    ($($t:ty => $variant:ident),* $(,)?) => {
        $(
            impl From<Vec<$t>> for VolumeData {
                fn from(v: Vec<$t>) -> Self {
                    VolumeData::$variant(v)
                }
            }
        )*
    };
}

impl_from_vec!(
    u8 => U8, i8 => I8, u16 => U16, i16 => I16, u32 => U32,
    i32 => I32, u64 => U64, i64 => I64, f32 => F32, f64 => F64,
);

/// Errors from building or querying a [`Volume`].
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum VolumeError {
    /// The product of the dimensions does not fit in `usize`.
    #[error("volume dimensions {} overflow the address space", fmt_dims(*dims))]
    DimsOverflow {
        /// The requested dimensions.
        dims: [usize; 3],
    },
    /// A dimension is zero.
    #[error("volume dimensions {} contain a zero", fmt_dims(*dims))]
    ZeroDim {
        /// The requested dimensions.
        dims: [usize; 3],
    },
    /// The data length is not the product of the dimensions.
    #[error("a {} volume needs {expected} values but the data holds {actual}", fmt_dims(*dims))]
    LengthMismatch {
        /// The dimensions.
        dims: [usize; 3],
        /// Product of the dimensions.
        expected: usize,
        /// Length of the data.
        actual: usize,
    },
    /// A voxel holds NaN or an infinity.
    #[error("voxel ({}, {}, {}) holds the non-finite value {value}", index[0], index[1], index[2])]
    NonFinite {
        /// `(i, j, k)` of the first non-finite voxel in memory order.
        index: [usize; 3],
        /// Its value.
        value: f64,
    },
    /// A brick does not lie inside the volume.
    #[error(
        "brick at ({}, {}, {}) of size {} does not fit in the {} volume",
        start[0], start[1], start[2], fmt_dims(*size), fmt_dims(*dims)
    )]
    BrickOutOfRange {
        /// First voxel of the brick.
        start: [usize; 3],
        /// Brick size in voxels.
        size: [usize; 3],
        /// Volume dimensions.
        dims: [usize; 3],
    },
    /// The output buffer length is not the brick's voxel count.
    #[error("output buffer holds {actual} values but the brick has {expected} voxels")]
    BufferSize {
        /// Voxels in the brick.
        expected: usize,
        /// Length of the buffer given.
        actual: usize,
    },
    /// The origin or axes are not finite, or the axes are degenerate.
    #[error("bad volume geometry: {message}")]
    Geometry {
        /// What is wrong.
        message: String,
    },
}

/// Determinant of three row vectors: `a . (b x c)`.
pub(crate) fn det3([a, b, c]: [[f64; 3]; 3]) -> f64 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
}

/// Formats dimensions as `NXxNYxNZ`.
pub(crate) fn fmt_dims(d: [usize; 3]) -> String {
    format!("{}x{}x{}", d[0], d[1], d[2])
}

/// A scalar volume: dimensions, typed voxel values and an affine index-to-world frame.
#[derive(Clone, PartialEq)]
pub struct Volume {
    /// Number of voxels along each index axis.
    pub dims: [usize; 3],
    /// The voxel values, x fastest: `i + nx * (j + ny * k)`.
    pub data: VolumeData,
    /// World position of voxel `(0, 0, 0)`.
    pub origin: [f64; 3],
    /// `axes[a]` is the world-space step of index axis `a`.
    pub axes: [[f64; 3]; 3],
    /// Linear map `[slope, intercept]` applied to every stored value when it is read:
    /// `value = stored * slope + intercept`. `[1, 0]` (the default) leaves values unchanged.
    pub rescale: [f64; 2],
}

impl fmt::Debug for Volume {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Volume")
            .field("dims", &self.dims)
            .field("data", &self.data)
            .field("origin", &self.origin)
            .field("axes", &self.axes)
            .field("rescale", &self.rescale)
            .finish()
    }
}

/// The anatomical convention of a scan's world axes: which way +x and +y point.
///
/// DICOM's patient frame is LPS (+x to the patient's left, +y posterior, +z superior); NIfTI's
/// and most neuroimaging tools' is RAS (+x right, +y anterior, +z superior). The two differ
/// by a half turn about z, `(x, y, z) -> (-x, -y, z)`, which keeps handedness (a mesh keeps
/// its triangles facing out).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Frame {
    /// Left, posterior, superior (DICOM).
    Lps,
    /// Right, anterior, superior (NIfTI).
    Ras,
}

impl Frame {
    /// "LPS" or "RAS".
    pub fn name(self) -> &'static str {
        match self {
            Frame::Lps => "LPS",
            Frame::Ras => "RAS",
        }
    }

    /// The frame an NRRD `space` names, if it is one of these two (3D or with time).
    pub fn from_nrrd_space(space: &str) -> Option<Frame> {
        match space.to_ascii_lowercase().as_str() {
            "left-posterior-superior" | "lps" | "left-posterior-superior-time" | "lpst" => {
                Some(Frame::Lps)
            }
            "right-anterior-superior" | "ras" | "right-anterior-superior-time" | "rast" => {
                Some(Frame::Ras)
            }
            _ => None,
        }
    }
}

impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Identity axes (unit spacing, no rotation).
const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The identity rescale `[slope 1, intercept 0]`.
const NO_RESCALE: [f64; 2] = [1.0, 0.0];

impl Volume {
    /// A volume with unit spacing and origin 0.
    ///
    /// Fails if a dimension is zero, the product of the dimensions overflows `usize`, or the
    /// data length is not that product.
    pub fn new(dims: [usize; 3], data: impl Into<VolumeData>) -> Result<Self, VolumeError> {
        let data = data.into();
        let expected = voxel_count(dims)?;
        if data.len() != expected {
            return Err(VolumeError::LengthMismatch {
                dims,
                expected,
                actual: data.len(),
            });
        }
        Ok(Volume {
            dims,
            data,
            origin: [0.0; 3],
            axes: IDENTITY,
            rescale: NO_RESCALE,
        })
    }

    /// Sets axis-aligned axes with the given voxel spacing (replacing any previous axes).
    pub fn with_spacing(mut self, spacing: [f64; 3]) -> Self {
        self.axes = [
            [spacing[0], 0.0, 0.0],
            [0.0, spacing[1], 0.0],
            [0.0, 0.0, spacing[2]],
        ];
        self
    }

    /// The volume with its world frame converted from `from` to `to` (LPS and RAS differ by
    /// the signs of x and y: origin and axes are negated there; the samples do not move).
    pub fn in_frame(mut self, from: Frame, to: Frame) -> Self {
        if from != to {
            for v in std::iter::once(&mut self.origin).chain(self.axes.iter_mut()) {
                v[0] = -v[0];
                v[1] = -v[1];
            }
        }
        self
    }

    /// Sets the world position of voxel `(0, 0, 0)`.
    pub fn with_origin(mut self, origin: [f64; 3]) -> Self {
        self.origin = origin;
        self
    }

    /// Sets general axes: `axes[a]` is the world step of index axis `a`.
    pub fn with_axes(mut self, axes: [[f64; 3]; 3]) -> Self {
        self.axes = axes;
        self
    }

    /// Sets the linear rescale applied to stored values when they are read:
    /// `value = stored * slope + intercept` (the stored data keeps its type).
    pub fn with_rescale(mut self, slope: f64, intercept: f64) -> Self {
        self.rescale = [slope, intercept];
        self
    }

    /// Whether [`Volume::rescale`] is the identity `[1, 0]` (values are the stored ones).
    pub fn is_rescaled(&self) -> bool {
        self.rescale != NO_RESCALE
    }

    /// Applies [`Volume::rescale`] to a stored value.
    #[inline]
    pub fn rescale_value(&self, stored: f64) -> f64 {
        if self.is_rescaled() {
            stored * self.rescale[0] + self.rescale[1]
        } else {
            stored
        }
    }

    /// Applies [`Volume::rescale`] to a stored `(min, max)` pair, keeping `min <= max` for a
    /// negative slope.
    fn rescale_range(&self, (lo, hi): (f64, f64)) -> (f64, f64) {
        if !self.is_rescaled() {
            return (lo, hi);
        }
        let (a, b) = (self.rescale_value(lo), self.rescale_value(hi));
        if a <= b { (a, b) } else { (b, a) }
    }

    /// Checks that the data length matches the dimensions (the fields are public, so they can
    /// be changed after [`Volume::new`]).
    pub fn validate(&self) -> Result<(), VolumeError> {
        let expected = voxel_count(self.dims)?;
        if self.data.len() != expected {
            return Err(VolumeError::LengthMismatch {
                dims: self.dims,
                expected,
                actual: self.data.len(),
            });
        }
        Ok(())
    }

    /// Checks that origin and axes are finite and the axes span 3D (non-zero determinant).
    pub fn check_geometry(&self) -> Result<(), VolumeError> {
        if self.origin.iter().any(|x| !x.is_finite()) {
            return Err(VolumeError::Geometry {
                message: format!("origin {:?} is not finite", self.origin),
            });
        }
        if self.axes.iter().flatten().any(|x| !x.is_finite()) {
            return Err(VolumeError::Geometry {
                message: format!("axes {:?} are not finite", self.axes),
            });
        }
        if self.determinant() == 0.0 {
            return Err(VolumeError::Geometry {
                message: format!("axes {:?} are degenerate (determinant 0)", self.axes),
            });
        }
        // Each step must be a length that 32-bit mesh coordinates can hold, and the steps
        // must span 3D by more than rounding: the determinant against the product of the
        // lengths is the sine of the angles between them (a flat frame is near 0).
        let len = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        for (i, a) in self.axes.iter().enumerate() {
            let l = len(*a);
            if !(1e-30..=1e30).contains(&l) {
                return Err(VolumeError::Geometry {
                    message: format!(
                        "the step along axis {i} is {l:e} long, beyond what 32-bit mesh \
                             coordinates hold (1e-30 to 1e30)"
                    ),
                });
            }
        }
        let norms: f64 = self.axes.iter().map(|a| len(*a)).product();
        let sine = (self.determinant() / norms).abs();
        if sine < 1e-6 {
            return Err(VolumeError::Geometry {
                message: format!(
                    "axes {:?} are nearly flat (they span {sine:.1e} of the volume of a cube \
                         of the same steps)",
                    self.axes
                ),
            });
        }
        Ok(())
    }

    /// Number of voxels (the data length).
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the volume holds no voxels.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The stored scalar type.
    pub fn scalar_type(&self) -> ScalarType {
        self.data.scalar_type()
    }

    /// Name of the stored scalar type (see [`ScalarType::name`]).
    pub fn scalar_type_name(&self) -> &'static str {
        self.data.scalar_type().name()
    }

    /// Linear index of voxel `(i, j, k)`, or `None` outside the volume.
    pub fn linear_index(&self, i: usize, j: usize, k: usize) -> Option<usize> {
        let [nx, ny, nz] = self.dims;
        if i >= nx || j >= ny || k >= nz {
            return None;
        }
        ny.checked_mul(k)?
            .checked_add(j)?
            .checked_mul(nx)?
            .checked_add(i)
    }

    /// Value of voxel `(i, j, k)` as `f64` (rescaled), or `None` outside the volume.
    pub fn try_get(&self, i: usize, j: usize, k: usize) -> Option<f64> {
        let stored = self.data.get_f64(self.linear_index(i, j, k)?)?;
        Some(self.rescale_value(stored))
    }

    /// Value of voxel `(i, j, k)` as `f64` (rescaled).
    ///
    /// # Panics
    ///
    /// If `(i, j, k)` is outside the volume (like slice indexing); see [`Volume::try_get`].
    pub fn get(&self, i: usize, j: usize, k: usize) -> f64 {
        match self.try_get(i, j, k) {
            Some(v) => v,
            None => panic!(
                "voxel ({i}, {j}, {k}) is outside the {} volume",
                fmt_dims(self.dims)
            ),
        }
    }

    /// Value of voxel `(i, j, k)` as `f32` (rescaled), or `None` outside the volume.
    pub fn try_get_f32(&self, i: usize, j: usize, k: usize) -> Option<f32> {
        let index = self.linear_index(i, j, k)?;
        if self.is_rescaled() {
            Some(self.rescale_value(self.data.get_f64(index)?) as f32)
        } else {
            self.data.get_f32(index)
        }
    }

    /// Value of voxel `(i, j, k)` as `f32` (rescaled).
    ///
    /// # Panics
    ///
    /// If `(i, j, k)` is outside the volume (like slice indexing); see
    /// [`Volume::try_get_f32`].
    pub fn get_f32(&self, i: usize, j: usize, k: usize) -> f32 {
        match self.try_get_f32(i, j, k) {
            Some(v) => v,
            None => panic!(
                "voxel ({i}, {j}, {k}) is outside the {} volume",
                fmt_dims(self.dims)
            ),
        }
    }

    /// Smallest and largest (rescaled) value over all voxels, as `f64`.
    ///
    /// NaN voxels cannot be ordered and take no part in the comparison (use
    /// [`Volume::check_finite`] to detect them); infinities do. If there is no non-NaN voxel
    /// the result is `(NaN, NaN)`.
    pub fn value_range(&self) -> (f64, f64) {
        let r = with_data!(&self.data, v => Voxel::row_min_max(v));
        r.map_or((f64::NAN, f64::NAN), |r| self.rescale_range(r))
    }

    /// `Ok` if every (rescaled) voxel value is finite, else the `(i, j, k)` and value of the
    /// first non-finite voxel in memory order. Integer volumes without a rescale are always
    /// finite.
    pub fn check_finite(&self) -> Result<(), VolumeError> {
        let found = if self.is_rescaled() {
            with_data!(&self.data, v => v.iter().enumerate().find_map(|(p, &x)| {
                let value = self.rescale_value(Voxel::to_f64(x));
                (!value.is_finite()).then_some((p, value))
            }))
        } else {
            match &self.data {
                VolumeData::F32(v) => v
                    .iter()
                    .position(|x| !x.is_finite())
                    .map(|p| (p, f64::from(v[p]))),
                VolumeData::F64(v) => v.iter().position(|x| !x.is_finite()).map(|p| (p, v[p])),
                _ => None,
            }
        };
        match found {
            None => Ok(()),
            Some((p, value)) => Err(VolumeError::NonFinite {
                index: self.unlinear(p),
                value,
            }),
        }
    }

    /// `(i, j, k)` of a linear index.
    fn unlinear(&self, p: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        match (p.checked_rem(nx), p.checked_div(nx)) {
            (Some(i), Some(rest)) => match (rest.checked_rem(ny), rest.checked_div(ny)) {
                (Some(j), Some(k)) => [i, j, k],
                _ => [i, rest, 0],
            },
            _ => [p, 0, 0],
        }
    }

    /// World position of a (fractional) index position: `origin + i*axes[0] + j*axes[1] +
    /// k*axes[2]`.
    pub fn index_to_world(&self, ijk: [f64; 3]) -> [f64; 3] {
        let mut w = self.origin;
        for (a, &t) in self.axes.iter().zip(&ijk) {
            for c in 0..3 {
                w[c] += t * a[c];
            }
        }
        w
    }

    /// Determinant of the axes (`axes[0] . (axes[1] x axes[2])`): the signed world volume of
    /// one voxel; negative for a mirrored (left-handed) frame.
    pub fn determinant(&self) -> f64 {
        det3(self.axes)
    }

    /// World length of each index axis step.
    pub fn spacing(&self) -> [f64; 3] {
        self.axes
            .map(|a| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt())
    }

    /// Checks a brick against the volume and returns its voxel count.
    fn check_brick(&self, start: [usize; 3], size: [usize; 3]) -> Result<usize, VolumeError> {
        self.validate()?;
        let out_of_range = VolumeError::BrickOutOfRange {
            start,
            size,
            dims: self.dims,
        };
        for a in 0..3 {
            match start[a].checked_add(size[a]) {
                Some(end) if end <= self.dims[a] => {}
                _ => return Err(out_of_range),
            }
        }
        // Fits inside a volume whose voxel count fits in usize, so this cannot overflow.
        Ok(size[0] * size[1] * size[2])
    }

    /// Copies the brick of `size` voxels starting at voxel `start` into `out`, converting to
    /// `f32` (rescaled values). `out` is laid out x fastest: `x + size[0] * (y + size[1] * z)`.
    ///
    /// Fails if the brick is not inside the volume or `out.len()` is not the brick's voxel
    /// count. A brick with a zero size copies nothing.
    pub fn copy_brick_f32(
        &self,
        start: [usize; 3],
        size: [usize; 3],
        out: &mut [f32],
    ) -> Result<(), VolumeError> {
        let n = self.check_brick(start, size)?;
        if out.len() != n {
            return Err(VolumeError::BufferSize {
                expected: n,
                actual: out.len(),
            });
        }
        if n == 0 {
            return Ok(());
        }
        // One match per brick; the x-row loop inside is monomorphised per scalar type.
        let rescaled = self.is_rescaled();
        let [slope, intercept] = self.rescale;
        with_data!(&self.data, v => {
            let rows = brick_rows(v, self.dims, start, size);
            for (dst, src) in out.chunks_exact_mut(size[0]).zip(rows) {
                if rescaled {
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d = (Voxel::to_f64(s) * slope + intercept) as f32;
                    }
                } else {
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d = Voxel::to_f32(s);
                    }
                }
            }
        });
        Ok(())
    }

    /// Smallest and largest (rescaled) value over a brick (same box as [`Volume::copy_brick_f32`]),
    /// with the NaN rules of [`Volume::value_range`]. A brick with no non-NaN voxels (or a
    /// zero size) gives `(NaN, NaN)`.
    pub fn brick_min_max(
        &self,
        start: [usize; 3],
        size: [usize; 3],
    ) -> Result<(f64, f64), VolumeError> {
        let n = self.check_brick(start, size)?;
        if n == 0 {
            return Ok((f64::NAN, f64::NAN));
        }
        let r = with_data!(&self.data, v => {
            let mut acc: Option<(f64, f64)> = None;
            for row in brick_rows(v, self.dims, start, size) {
                if let Some((lo, hi)) = Voxel::row_min_max(row) {
                    acc = Some(match acc {
                        None => (lo, hi),
                        Some((a, b)) => (a.min(lo), b.max(hi)),
                    });
                }
            }
            acc
        });
        Ok(r.map_or((f64::NAN, f64::NAN), |r| self.rescale_range(r)))
    }
}

/// Product of the dimensions, rejecting zero dimensions and overflow.
fn voxel_count(dims: [usize; 3]) -> Result<usize, VolumeError> {
    if dims.contains(&0) {
        return Err(VolumeError::ZeroDim { dims });
    }
    dims[0]
        .checked_mul(dims[1])
        .and_then(|p| p.checked_mul(dims[2]))
        .ok_or(VolumeError::DimsOverflow { dims })
}

/// The x rows of a brick (already checked to be inside the volume), y then z order.
fn brick_rows<T>(
    src: &[T],
    dims: [usize; 3],
    start: [usize; 3],
    size: [usize; 3],
) -> impl Iterator<Item = &[T]> {
    let [nx, ny, _] = dims;
    (0..size[2]).flat_map(move |z| {
        (0..size[1]).filter_map(move |y| {
            let base = start[0] + nx * ((start[1] + y) + ny * (start[2] + z));
            src.get(base..base + size[0])
        })
    })
}

/// Per-type conversions and reductions, monomorphised by [`with_data!`].
pub(crate) trait Voxel: Copy + Send + Sync {
    /// Floating-point storage (values may be non-finite or huge).
    const FLOAT: bool;
    fn to_f64(self) -> f64;
    fn to_f32(self) -> f32;
    /// Min and max of a row as `f64`, ignoring NaN; `None` if the row has no non-NaN value.
    fn row_min_max(row: &[Self]) -> Option<(f64, f64)>;
    /// The slice as one of the types the row passes compare with vector instructions.
    fn lanes(row: &[Self]) -> Lanes<'_>;
}

/// A row of samples of a type with vector compares in the row passes, or not.
pub(crate) enum Lanes<'a> {
    F32(&'a [f32]),
    I16(&'a [i16]),
    U16(&'a [u16]),
    Other,
}

/// Implements [`Voxel`] for each type, with `$min_max` (over the slice `$row`) as the body
/// of `row_min_max` and `$as` (over `$r`) as that of `lanes`.
macro_rules! impl_voxel {
    ($float:expr; $($t:ty => |$r:ident| $as:expr),* ; |$row:ident| $min_max:block) => {
        $(
            impl Voxel for $t {
                const FLOAT: bool = $float;
                #[inline]
                fn to_f64(self) -> f64 {
                    self as f64
                }
                #[inline]
                fn to_f32(self) -> f32 {
                    self as f32
                }
                fn row_min_max($row: &[Self]) -> Option<(f64, f64)> $min_max
                #[inline]
                fn lanes($r: &[Self]) -> Lanes<'_> {
                    $as
                }
            }
        )*
    };
}

impl_voxel!(false;
    u8 => |_r| Lanes::Other, i8 => |_r| Lanes::Other, u16 => |r| Lanes::U16(r),
    i16 => |r| Lanes::I16(r), u32 => |_r| Lanes::Other, i32 => |_r| Lanes::Other,
    u64 => |_r| Lanes::Other, i64 => |_r| Lanes::Other;
    |row| {
    if row.is_empty() {
        return None;
    }
    let (lo, hi) = row
        .iter()
        .fold((Self::MAX, Self::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    Some((lo.to_f64(), hi.to_f64()))
});

impl_voxel!(true; f32 => |r| Lanes::F32(r), f64 => |_r| Lanes::Other; |row| {
    // `min`/`max` return the non-NaN operand, so NaNs drop out; an all-NaN row leaves
    // lo > hi.
    let (lo, hi) = row.iter().fold(
        (Self::INFINITY, Self::NEG_INFINITY),
        |(lo, hi), &x| (lo.min(x), hi.max(x)),
    );
    if lo > hi {
        // Either empty / all NaN, or a single value of +inf (lo == hi then).
        None
    } else {
        Some((lo.to_f64(), hi.to_f64()))
    }
});

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(dims: [usize; 3]) -> Volume {
        let n = dims[0] * dims[1] * dims[2];
        Volume::new(dims, (0..n).map(|x| x as u16).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn new_checks_length_and_overflow() {
        assert!(matches!(
            Volume::new([2, 2, 2], vec![0u8; 7]),
            Err(VolumeError::LengthMismatch {
                expected: 8,
                actual: 7,
                ..
            })
        ));
        assert!(matches!(
            Volume::new([usize::MAX, 2, 1], vec![0u8; 1]),
            Err(VolumeError::DimsOverflow { .. })
        ));
        assert!(matches!(
            Volume::new([0, 2, 1], Vec::<u8>::new()),
            Err(VolumeError::ZeroDim { .. })
        ));
        let v = Volume::new([2, 3, 4], vec![0i16; 24]).unwrap();
        assert_eq!(v.len(), 24);
        assert!(!v.is_empty());
        assert_eq!(v.scalar_type_name(), "int16");
        assert_eq!(v.scalar_type(), ScalarType::I16);
    }

    #[test]
    fn indexing_is_x_fastest() {
        let v = ramp([3, 4, 5]);
        assert_eq!(v.get(0, 0, 0), 0.0);
        assert_eq!(v.get(1, 0, 0), 1.0);
        assert_eq!(v.get(0, 1, 0), 3.0);
        assert_eq!(v.get(0, 0, 1), 12.0);
        assert_eq!(v.get(2, 3, 4), 59.0);
        assert_eq!(v.get_f32(2, 1, 1), 17.0);
        assert_eq!(v.try_get(3, 0, 0), None);
        assert_eq!(v.try_get_f32(0, 4, 0), None);
        assert_eq!(v.try_get(0, 0, 5), None);
    }

    #[test]
    fn geometry() {
        let v = ramp([2, 2, 2])
            .with_spacing([0.5, 2.0, 3.0])
            .with_origin([1.0, 2.0, 3.0]);
        assert_eq!(v.index_to_world([1.0, 1.0, 1.0]), [1.5, 4.0, 6.0]);
        assert_eq!(v.determinant(), 3.0);
        assert_eq!(v.spacing(), [0.5, 2.0, 3.0]);
        v.check_geometry().unwrap();
        let m = v.clone().with_spacing([-1.0, 1.0, 1.0]);
        assert_eq!(m.determinant(), -1.0);
        let sheared = v.with_axes([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(sheared.determinant(), 2.0);
        assert_eq!(sheared.index_to_world([0.0, 1.0, 0.0]), [2.0, 3.0, 3.0]);
        let flat = sheared.clone().with_spacing([1.0, 0.0, 1.0]);
        assert!(matches!(
            flat.check_geometry(),
            Err(VolumeError::Geometry { .. })
        ));
        let nan = sheared.with_origin([f64::NAN, 0.0, 0.0]);
        assert!(nan.check_geometry().is_err());
    }

    #[test]
    fn ranges_and_finiteness() {
        let v = Volume::new([2, 2, 1], vec![-3i8, 5, 0, 2]).unwrap();
        assert_eq!(v.value_range(), (-3.0, 5.0));
        v.check_finite().unwrap();

        let mut data = vec![1.0f32; 24];
        data[7] = f32::NAN;
        data[20] = -4.0;
        let v = Volume::new([2, 3, 4], data).unwrap();
        assert_eq!(v.value_range(), (-4.0, 1.0));
        match v.check_finite() {
            Err(VolumeError::NonFinite { index, value }) => {
                assert_eq!(index, [1, 0, 1]);
                assert!(value.is_nan());
            }
            other => panic!("{other:?}"),
        }
        let inf = Volume::new([1, 1, 2], vec![f64::INFINITY, 2.0]).unwrap();
        assert_eq!(inf.value_range(), (2.0, f64::INFINITY));
        let e = inf.check_finite().unwrap_err();
        assert!(e.to_string().contains("(0, 0, 0)"), "{e}");
        let all_nan = Volume::new([1, 1, 1], vec![f32::NAN]).unwrap();
        let (lo, hi) = all_nan.value_range();
        assert!(lo.is_nan() && hi.is_nan());
        let one_inf = Volume::new([1, 1, 1], vec![f32::INFINITY]).unwrap();
        assert_eq!(one_inf.value_range(), (f64::INFINITY, f64::INFINITY));
    }

    #[test]
    fn brick_copy_matches_get() {
        let dims = [5, 4, 3];
        let n: usize = 60;
        let datas: Vec<VolumeData> = vec![
            (0..n).map(|x| x as u8).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as i8 - 30).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as u16 * 1000).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as i16 - 7).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as u32).collect::<Vec<_>>().into(),
            (0..n).map(|x| -(x as i32)).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as u64).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as i64).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as f32 * 0.5).collect::<Vec<_>>().into(),
            (0..n).map(|x| x as f64 * -0.25).collect::<Vec<_>>().into(),
        ];
        for data in datas {
            let v = Volume::new(dims, data).unwrap();
            let (start, size) = ([1, 1, 0], [3, 2, 3]);
            let mut out = vec![0.0f32; 18];
            v.copy_brick_f32(start, size, &mut out).unwrap();
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for z in 0..3 {
                for y in 0..2 {
                    for x in 0..3 {
                        let g = v.get(start[0] + x, start[1] + y, start[2] + z);
                        lo = lo.min(g);
                        hi = hi.max(g);
                        assert_eq!(out[x + 3 * (y + 2 * z)], g as f32);
                    }
                }
            }
            assert_eq!(v.brick_min_max(start, size).unwrap(), (lo, hi));
            // Whole volume brick = value range.
            assert_eq!(v.brick_min_max([0, 0, 0], dims).unwrap(), v.value_range());
        }
    }

    #[test]
    fn brick_errors() {
        let v = ramp([4, 4, 4]);
        let mut out = vec![0.0; 8];
        assert!(matches!(
            v.copy_brick_f32([3, 0, 0], [2, 2, 2], &mut out),
            Err(VolumeError::BrickOutOfRange { .. })
        ));
        assert!(matches!(
            v.copy_brick_f32([usize::MAX, 0, 0], [2, 2, 2], &mut out),
            Err(VolumeError::BrickOutOfRange { .. })
        ));
        assert!(matches!(
            v.copy_brick_f32([0, 0, 0], [2, 2, 3], &mut out),
            Err(VolumeError::BufferSize {
                expected: 12,
                actual: 8
            })
        ));
        v.copy_brick_f32([4, 4, 4], [0, 0, 0], &mut []).unwrap();
        let (lo, hi) = v.brick_min_max([1, 1, 1], [0, 3, 3]).unwrap();
        assert!(lo.is_nan() && hi.is_nan());
        // Public fields broken after construction: errors, no panic.
        let mut broken = v.clone();
        broken.dims = [5, 5, 5];
        assert!(matches!(
            broken.copy_brick_f32([0, 0, 0], [1, 1, 1], &mut out[..1]),
            Err(VolumeError::LengthMismatch { .. })
        ));
        assert!(broken.validate().is_err());
        assert_eq!(broken.try_get(4, 4, 4), None);
    }

    #[test]
    fn rescale_applies_to_every_accessor() {
        let v = Volume::new([2, 2, 1], vec![-3i16, 5, 0, 2])
            .unwrap()
            .with_rescale(-2.0, 10.0);
        assert!(v.is_rescaled());
        assert_eq!(v.data, VolumeData::I16(vec![-3, 5, 0, 2]));
        assert_eq!(v.get(0, 0, 0), 16.0);
        assert_eq!(v.try_get(1, 0, 0), Some(0.0));
        assert_eq!(v.get_f32(0, 1, 0), 10.0);
        assert_eq!(v.try_get_f32(1, 1, 0), Some(6.0));
        assert_eq!(v.value_range(), (0.0, 16.0));
        assert_eq!(v.brick_min_max([0, 1, 0], [2, 1, 1]).unwrap(), (6.0, 10.0));
        let mut out = [0.0f32; 4];
        v.copy_brick_f32([0, 0, 0], [2, 2, 1], &mut out).unwrap();
        assert_eq!(out, [16.0, 0.0, 10.0, 6.0]);
        v.check_finite().unwrap();
        let inf = v.clone().with_rescale(f64::INFINITY, 0.0);
        let e = inf.check_finite().unwrap_err();
        assert!(
            matches!(
                e,
                VolumeError::NonFinite {
                    index: [0, 0, 0],
                    ..
                }
            ),
            "{e}"
        );
        let id = v.with_rescale(1.0, 0.0);
        assert!(!id.is_rescaled());
        assert_eq!(id.get(0, 0, 0), -3.0);
        assert_eq!(
            Volume::new([1, 1, 1], vec![1u8]).unwrap().rescale,
            [1.0, 0.0]
        );
    }

    #[test]
    fn scalar_type_names_parse() {
        for t in ScalarType::ALL {
            assert_eq!(t.name().parse::<ScalarType>(), Ok(t));
        }
        assert_eq!("F32".parse::<ScalarType>(), Ok(ScalarType::F32));
        assert_eq!(" i16 ".parse::<ScalarType>(), Ok(ScalarType::I16));
        let e = "f16".parse::<ScalarType>().unwrap_err();
        assert!(e.to_string().contains("'f16'"), "{e}");
    }

    #[test]
    fn debug_is_short() {
        let v = Volume::new([100, 100, 10], vec![0u16; 100_000]).unwrap();
        let s = format!("{v:?}");
        assert!(s.len() < 300, "{s}");
        assert!(s.contains("uint16(len 100000"), "{s}");
    }
}
