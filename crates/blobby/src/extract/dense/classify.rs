//! Classification: node rows to bit sets (bit `i` set when node `i` is inside), from f32
//! values or 16-bit samples, with prefetching; the dense f32 source (`RelNodes`).

use super::*;

/// Packs the inside flags of up to 64 values into bits (bit `b` for `vals[b]`).
#[inline]
pub(crate) fn pack64<T: Copy>(vals: &[T], inside: impl Fn(T) -> bool) -> u64 {
    let mut bytes = [0u8; 64];
    for (b, &v) in bytes.iter_mut().zip(vals) {
        *b = inside(v) as u8;
    }
    let mut m = 0u64;
    for (c, ch) in bytes.chunks_exact(8).enumerate() {
        let x = u64::from_le_bytes([ch[0], ch[1], ch[2], ch[3], ch[4], ch[5], ch[6], ch[7]]);
        // Gathers the low bit of each byte into the top byte (no carries: the products'
        // exponents are distinct).
        m |= (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * c);
    }
    m
}

/// Bit `b` set when `vals[b] < t` (`below`) or `vals[b] > t` (not `below`), for up to 64
/// values, and whether every `|vals[b]| <= lim` (false for NaN): [`pack64`] for 32-bit floats,
/// with the check in the same pass. Where SSE4.1 is there, per sixteen values: four compares,
/// their masks narrowed to bytes by three packs and moved out in one byte-mask move; the check
/// keeps the largest `|v|` as an unsigned integer (for floats of one sign the bit patterns
/// order as the values do, and every NaN's lies above infinity's), compared once at the end.
#[inline]
pub(crate) fn pack64_f32(vals: &[f32], t: f32, below: bool, lim: f32) -> (u64, bool) {
    let within = |v: f32| v.abs() <= lim;
    let side = |v: f32| if below { v < t } else { v > t };
    #[cfg(all(target_arch = "x86_64", target_feature = "sse4.1"))]
    {
        use safe_arch::{bitand_m128i, cast_to_m128i_from_m128, cmp_gt_mask_m128};
        use safe_arch::{cmp_lt_mask_m128, load_unaligned_m128, max_u32_m128i, move_mask_i8_m128i};
        use safe_arch::{m128i, set_splat_m128};
        use safe_arch::{pack_i16_to_i8_m128i, pack_i32_to_i16_m128i, set_splat_i32_m128i};
        let tv = set_splat_m128(t);
        let abs = set_splat_i32_m128i(0x7fff_ffff);
        let mut top = set_splat_i32_m128i(0);
        // The compare's mask of four values; their |v| bits kept in `top`.
        let mut quad = |q: &[f32]| -> m128i {
            let v = load_unaligned_m128(q.try_into().unwrap_or(&[0.0; 4]));
            top = max_u32_m128i(top, bitand_m128i(cast_to_m128i_from_m128(v), abs));
            cast_to_m128i_from_m128(if below {
                cmp_lt_mask_m128(v, tv)
            } else {
                cmp_gt_mask_m128(v, tv)
            })
        };
        let sixteens = vals.chunks_exact(16);
        let rest = sixteens.remainder();
        let mut m = 0u64;
        let mut n = 0;
        for q in sixteens {
            let (a, b) = (quad(&q[..4]), quad(&q[4..8]));
            let (c, d) = (quad(&q[8..12]), quad(&q[12..]));
            let bytes =
                pack_i16_to_i8_m128i(pack_i32_to_i16_m128i(a, b), pack_i32_to_i16_m128i(c, d));
            m |= (move_mask_i8_m128i(bytes) as u64 & 0xffff) << n;
            n += 16;
        }
        // (`lim.abs()`: -0.0 admits what +0.0 does; a negative or NaN limit admits nothing.)
        let lanes: [u32; 4] = top.into();
        let mut ok =
            vals.len() < 16 || (lim >= 0.0 && lanes.iter().all(|&x| x <= lim.abs().to_bits()));
        for &v in rest {
            m |= (side(v) as u64) << n;
            ok &= within(v);
            n += 1;
        }
        (m, ok)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse4.1")))]
    {
        let ok = vals.iter().fold(true, |ok, &v| ok & within(v));
        (pack64(vals, side), ok)
    }
}

/// 16-bit integer samples for [`pack64_16`]: their order-preserving map to `i16`.
pub(crate) trait Lane16: Copy {
    /// `self` moved into `i16`'s range, order kept (`u16`: minus 32768).
    fn biased(self) -> i16;
    /// Eight samples, [`Lane16::biased`], in a vector.
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    fn load(q: [Self; 8]) -> safe_arch::m128i;
}

impl Lane16 for i16 {
    #[inline]
    fn biased(self) -> i16 {
        self
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[inline]
    fn load(q: [i16; 8]) -> safe_arch::m128i {
        q.into()
    }
}

impl Lane16 for u16 {
    #[inline]
    fn biased(self) -> i16 {
        (self ^ 0x8000) as i16
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    #[inline]
    fn load(q: [u16; 8]) -> safe_arch::m128i {
        safe_arch::bitxor_m128i(q.into(), safe_arch::set_splat_i16_m128i(i16::MIN))
    }
}

/// Bit `b` set when `lo <= vals[b].biased() <= hi`, for up to 64 samples: two compares per
/// eight samples and one byte-mask move per sixteen where SSE2 is there.
#[inline]
pub(crate) fn pack64_16<T: Lane16>(vals: &[T], lo: i16, hi: i16) -> u64 {
    let scalar = |v: T| (lo..=hi).contains(&v.biased());
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    {
        use safe_arch::{bitor_m128i, cmp_gt_mask_i16_m128i, move_mask_i8_m128i};
        use safe_arch::{pack_i16_to_i8_m128i, set_splat_i16_m128i};
        let (lov, hiv) = (set_splat_i16_m128i(lo), set_splat_i16_m128i(hi));
        // The mask of the samples outside [lo, hi].
        let outside = |q: &[T]| {
            let v = T::load(std::array::from_fn(|i| q[i]));
            bitor_m128i(cmp_gt_mask_i16_m128i(lov, v), cmp_gt_mask_i16_m128i(v, hiv))
        };
        let sixteens = vals.chunks_exact(16);
        let rest = sixteens.remainder();
        let mut m = 0u64;
        let mut n = 0;
        for q in sixteens {
            let out = pack_i16_to_i8_m128i(outside(&q[..8]), outside(&q[8..]));
            m |= (!move_mask_i8_m128i(out) as u64 & 0xffff) << n;
            n += 16;
        }
        for &v in rest {
            m |= (scalar(v) as u64) << n;
            n += 1;
        }
        m
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    {
        pack64(vals, scalar)
    }
}

/// Inside bits of a row of values, starting at bit `offset` (0 or 1) of `out`.
#[inline]
pub(crate) fn pack_row<T: Copy>(
    row: &[T],
    offset: usize,
    out: &mut [u64],
    inside: impl Fn(T) -> bool + Copy,
) {
    pack_row_with(row, offset, out, |chunk| pack64(chunk, inside));
}

/// [`pack_row`] with `pack` making the bits of each 64 values.
#[inline]
pub(crate) fn pack_row_with<T: Copy>(
    row: &[T],
    offset: usize,
    out: &mut [u64],
    mut pack: impl FnMut(&[T]) -> u64,
) {
    for (w, chunk) in row.chunks(64).enumerate() {
        let m = pack(chunk);
        if offset == 0 {
            out[w] = m;
        } else {
            out[w] |= m << offset;
            if let Some(next) = out.get_mut(w + 1) {
                *next |= m >> (64 - offset);
            }
        }
    }
}

/// How many rows ahead of the one being classified [`prefetch_row_ahead`] asks for.
pub(super) const PREFETCH_ROWS: usize = 3;

/// Asks the cache for the row of `nx` values [`PREFETCH_ROWS`] rows after the one at `at` in
/// `data` (nothing past its end), one prefetch per 64-byte line. The classifying pass reads the
/// volume row after row, but does enough between rows that the hardware's prefetchers fall
/// behind, and they stop at each 4 KiB page: on blobs 256³ and 512³ on one thread this takes
/// 10 % to 15 % off the whole extraction.
#[inline]
pub(crate) fn prefetch_row_ahead<T>(data: &[T], at: usize, nx: usize) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    if let Some(ahead) = data.get(at + PREFETCH_ROWS * nx..at + (PREFETCH_ROWS + 1) * nx) {
        for x in ahead
            .iter()
            .step_by((64 / std::mem::size_of::<T>().max(1)).max(1))
        {
            safe_arch::prefetch_t0(x);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
    let _ = (data, at, nx);
}

/// Values already relative to the level, x fastest.
pub(crate) struct RelNodes<'a> {
    pub(crate) dims: [usize; 3],
    pub(crate) values: &'a [f32],
}

impl Nodes for RelNodes<'_> {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }

    #[inline]
    fn prefetch(&self, j: usize, k: usize) {
        let nx = self.dims[0];
        prefetch_row_ahead(self.values, (j + self.dims[1] * k) * nx, nx);
    }

    fn classify(&self, j: usize, k: usize, out: &mut [u64]) -> bool {
        let nx = self.dims[0];
        let at = (j + self.dims[1] * k) * nx;
        let row = &self.values[at..][..nx];
        prefetch_row_ahead(self.values, at, nx);
        let mut ok = true;
        pack_row_with(row, 0, out, |c| {
            let (m, good) = pack64_f32(c, 0.0, true, f32::MAX);
            ok &= good;
            m
        });
        ok
    }

    #[inline]
    fn rel(&self, i: usize, j: usize, k: usize) -> f32 {
        self.values[i + self.dims[0] * (j + self.dims[1] * k)]
    }
}
