//! AVX-512 for the row passes' cells (chosen at run time; the scalar code gives the same
//! numbers).
//!
//! [`Avx512`] is the proof that the CPU has the features: only [`Avx512::detect`] makes one.
//! With it, [`Avx512::run`] runs a [`V4`] body compiled for those features, and [`word`] and
//! [`corners`] are safe to call.

use crate::extract::dense::EDGE_STREAM;
use std::arch::x86_64::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set (tests) to use the scalar code whatever the CPU has.
pub(crate) static SCALAR_ONLY: AtomicBool = AtomicBool::new(false);

/// The CPU has AVX-512 with its vector popcount.
#[derive(Clone, Copy)]
pub(crate) struct Avx512(());

impl Avx512 {
    /// `Some` where the CPU has AVX-512 with its vector popcount (and the scalar code is not
    /// asked for).
    #[inline]
    pub(crate) fn detect() -> Option<Avx512> {
        (is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vpopcntdq")
            && !SCALAR_ONLY.load(Ordering::Relaxed))
        .then_some(Avx512(()))
    }

    /// Runs `body` compiled for AVX-512 with its vector popcount.
    #[inline]
    pub(crate) fn run<B: V4>(self, body: B) -> B::Out {
        // SAFETY: an `Avx512` exists only where the CPU has the features `run_v4` is
        // compiled for.
        unsafe { run_v4(body) }
    }
}

/// Code to compile for AVX-512 ([`Avx512::run`]): its `run` should be `#[inline(always)]`,
/// so that it is compiled inside the function with the features.
pub(crate) trait V4 {
    type Out;
    fn run(self, cpu: Avx512) -> Self::Out;
}

#[inline]
#[target_feature(enable = "avx512f,avx512vpopcntdq")]
fn run_v4<B: V4>(body: B) -> B::Out {
    body.run(Avx512(()))
}

/// [`word_v4`], for code that has an [`Avx512`].
#[inline(always)]
pub(crate) fn word(_: Avx512, masks: &[u64; 8], before: &[u32; 8]) -> Word {
    // SAFETY: the `Avx512` proves the CPU has the features.
    unsafe { word_v4(masks, before) }
}

/// [`corners_v4`], for code that has an [`Avx512`].
#[inline(always)]
pub(crate) fn corners<const FLIP: bool>(_: Avx512, w: Word, b: usize, packed: u64) -> [u32; 16] {
    // SAFETY: the `Avx512` proves the CPU has the features.
    unsafe { corners_v4::<FLIP>(w, b, packed) }
}

/// One word of a cell row: its eight edge streams' crossed-edge bits, and each stream's
/// vertex number at the word's first position.
#[derive(Clone, Copy)]
pub(crate) struct Word {
    masks: __m512i,
    before: __m512i,
}

#[inline]
#[target_feature(enable = "avx512f")]
fn word_v4(masks: &[u64; 8], before: &[u32; 8]) -> Word {
    // SAFETY: the loads read exactly the two arrays.
    unsafe {
        Word {
            masks: _mm512_loadu_si512(masks.as_ptr().cast()),
            before: _mm512_cvtepu32_epi64(_mm256_loadu_si256(before.as_ptr().cast())),
        }
    }
}

/// The vertex numbers of the corners of the (at most four) triangles of the packed
/// inline triangulation `packed` (see `CellPolygons::flat_word`) of the cell at bit
/// `b` of `w`, three a triangle (reversed with `FLIP`); the last four lanes are
/// unused. A stream's rank at the cell is its vertex number before the word plus its
/// crossed edges below bit `b`, and one more for an edge at dx = 1 that is crossed.
#[inline]
#[target_feature(enable = "avx512f,avx512vpopcntdq")]
fn corners_v4<const FLIP: bool>(w: Word, b: usize, packed: u64) -> [u32; 16] {
    // Lane q (corner q % 3 of triangle q / 3) takes the edge named by corner nibble p of
    // the word (bits 4 + 4 p on; bits 0..4 are the count): p = q, or with FLIP the
    // triangle's second and third corners swapped.
    const fn nibble(q: usize, flip: bool) -> usize {
        let (t, c) = (q / 3, q % 3);
        if flip && q < 12 && c > 0 {
            3 * t + 3 - c
        } else {
            q
        }
    }
    const fn shifts(flip: bool) -> ([i32; 16], u16) {
        let mut out = [0i32; 16];
        let mut high = 0u16;
        let mut q = 0;
        while q < 16 {
            let bit = 4 + 4 * nibble(q, flip);
            if bit >= 32 {
                high |= 1 << q;
                out[q] = (bit - 32) as i32;
            } else {
                out[q] = bit as i32;
            }
            q += 1;
        }
        (out, high)
    }
    // Per cell edge: its lane in `both` below (twice the stream, plus dx).
    const LANE: [i32; 16] = {
        let mut out = [0i32; 16];
        let mut e = 0;
        while e < 12 {
            out[e] = 2 * EDGE_STREAM[e][0] as i32 + EDGE_STREAM[e][1] as i32;
            e += 1;
        }
        out
    };
    let (shift, high) = const { shifts(FLIP) };
    // SAFETY: register operations only, and the loads of two constant arrays.
    unsafe {
        let below = _mm512_set1_epi64(((1u64 << b) - 1) as i64);
        let rank = _mm512_add_epi64(
            w.before,
            _mm512_popcnt_epi64(_mm512_and_si512(w.masks, below)),
        );
        let at = _mm512_and_si512(
            _mm512_srlv_epi64(w.masks, _mm512_set1_epi64(b as i64)),
            _mm512_set1_epi64(1),
        );
        // 32-bit lane 2 s: stream s's rank; lane 2 s + 1: with its edge at dx = 1.
        let both = _mm512_or_si512(rank, _mm512_slli_epi64::<32>(_mm512_add_epi64(rank, at)));
        let src = _mm512_mask_blend_epi32(
            high,
            _mm512_set1_epi32(packed as u32 as i32),
            _mm512_set1_epi32((packed >> 32) as u32 as i32),
        );
        let edge = _mm512_and_si512(
            _mm512_srlv_epi32(src, _mm512_loadu_si512(shift.as_ptr().cast())),
            _mm512_set1_epi32(15),
        );
        let lane = _mm512_permutexvar_epi32(edge, _mm512_loadu_si512(LANE.as_ptr().cast()));
        std::mem::transmute(_mm512_permutexvar_epi32(lane, both))
    }
}
