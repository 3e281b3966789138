//! A field sampled brick by brick into one dense array, for the row passes.
//!
//! Bricks the surface may cross are filled with the field's values (the same evaluation as
//! the brick extractor's); bricks it cannot cross, and blocks of them that the octree ruled
//! out, get a constant of their side's sign: `-1` inside, and outside the array's initial
//! zeros (zero counts as outside), so that pages that only outside bricks cover are never
//! written. Every cell lies in one brick and reads only that brick's nodes; a brick whose
//! range excludes zero has all its nodes on one side (given a range that bounds the values
//! as evaluated), so no cell of a constant brick is crossed and the constants never place a
//! vertex or stand in a crossed cell's corner: those lie in bricks whose values were filled,
//! and where a filled brick shares nodes with a constant one the filled values are written
//! last. (Where rounding takes a value past a range that should bound it, the brick path can
//! leave a gap; here the array still holds one value per node, and the mesh stays closed.)
//!
//! The array is written in parallel by brick layer: layer `c` owns node layers
//! `8c .. 8c + 8`, and the top faces of its filled bricks (node layer `8c + 8`, owned by the
//! next layer) are written in a second pass, after every layer's own nodes.

use super::ExtractError;
use crate::grid::Grid3;
use crate::sample::{BRICK, BRICK_LEN, BRICK_NODES, BrickFill, BrickSource};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

/// The value written at the nodes of a brick inside the surface.
const INSIDE: f32 = -1.0;

/// A brick of one layer, as the layer's pass found it.
enum Kind {
    /// One sign everywhere.
    Side(bool),
    /// Filled: the brick's nodes start at this offset of the layer's buffer.
    Filled(usize),
}

/// What a layer leaves for the next layer's first node layer: `(x, y)` of each brick inside
/// the surface, and of each filled brick with its top face (`BRICK_NODES²` values, x fastest).
struct Top {
    inside: Vec<[usize; 2]>,
    faces: Vec<([usize; 2], Vec<f32>)>,
}

/// Values written, field evaluations and the CPU seconds of filling.
pub(super) struct Sampled {
    pub(super) values: Vec<f32>,
    pub(super) filled: u64,
    pub(super) seconds: f64,
}

/// Samples `src` into one array of its grid's nodes (x fastest). `candidates` are the bricks
/// the surface may cross, in brick order (z, y, x); `culled` the blocks `(first brick,
/// size)` ruled out (one sign each: the sign of their first node).
pub(super) fn sample_dense(
    src: &dyn BrickSource,
    grid: &Grid3,
    nb: [u32; 3],
    candidates: &[[u32; 3]],
    culled: &[([u32; 3], u32)],
    cancel: &(dyn Fn() -> bool + Sync),
) -> Result<Sampled, ExtractError> {
    let d = grid.dims.map(|v| v as usize);
    let nbu = nb.map(|v| v as usize);
    let layer_bricks = nbu[0] * nbu[1];
    // The side of every brick inside a culled block (`None`: a candidate).
    let mut sides: Vec<Option<bool>> = vec![None; layer_bricks * nbu[2]];
    let culled_sides: Vec<bool> = culled
        .par_iter()
        .map(|&(b, _)| {
            let n = b.map(|v| (v as usize * BRICK) as i64);
            src.node(n[0], n[1], n[2]) < 0.0
        })
        .collect();
    for (&(b, size), &inside) in culled.iter().zip(&culled_sides) {
        let lo = b.map(|v| v as usize);
        let hi = [0, 1, 2].map(|a| (lo[a] + size as usize).min(nbu[a]));
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                let row = (y + nbu[1] * z) * nbu[0];
                sides[row + lo[0]..row + hi[0]].fill(Some(inside));
            }
        }
    }
    let layer_len = d[0] * d[1];
    let mut values = vec![0f32; layer_len * d[2]];
    crate::mem::advise_huge_pages(&mut values);
    let filled = AtomicU64::new(0);
    let fill_ns = AtomicU64::new(0);
    let stopped = AtomicBool::new(false);
    let chunk_layers = BRICK * layer_len;
    let tops: Vec<Option<Top>> = values
        .par_chunks_mut(chunk_layers)
        .enumerate()
        .map(|(c, chunk)| {
            if c >= nbu[2] {
                return None; // the lone last node layer: written from the layer below
            }
            if stopped.load(Ordering::Relaxed) || cancel() {
                stopped.store(true, Ordering::Relaxed);
                return None;
            }
            let t0 = Instant::now();
            let lo = candidates.partition_point(|b| (b[2] as usize) < c);
            let hi = candidates.partition_point(|b| (b[2] as usize) <= c);
            let layer_sides = &sides[c * layer_bricks..(c + 1) * layer_bricks];
            let mut kinds: Vec<Kind> = layer_sides
                .iter()
                .map(|s| Kind::Side(s.unwrap_or(false)))
                .collect();
            let mut buf: Vec<f32> = Vec::new();
            for &b in &candidates[lo..hi] {
                let at = buf.len();
                buf.resize(at + BRICK_LEN, 0.0);
                let i = b[0] as usize + nbu[0] * b[1] as usize;
                kinds[i] = match src.fill(b, &mut buf[at..]) {
                    BrickFill::Filled => Kind::Filled(at),
                    BrickFill::Skip => {
                        buf.truncate(at);
                        let n = b.map(|v| (v as usize * BRICK) as i64);
                        Kind::Side(src.node(n[0], n[1], n[2]) < 0.0)
                    }
                };
            }
            let layers = chunk.len() / layer_len;
            let span = |b: usize, a: usize| b * BRICK..(b * BRICK + BRICK_NODES).min(d[a]);
            // Constants first, then filled values over them.
            for pass_filled in [false, true] {
                for (i, kind) in kinds.iter().enumerate() {
                    let (bx, by) = (i % nbu[0], i / nbu[0]);
                    let (xs, ys) = (span(bx, 0), span(by, 1));
                    match (kind, pass_filled) {
                        // Outside bricks keep the array's zeros (zero counts as outside),
                        // so that pages only they cover are never written.
                        (Kind::Side(true), false) => {
                            let v = INSIDE;
                            for z in 0..layers {
                                for y in ys.clone() {
                                    let row = z * layer_len + y * d[0];
                                    chunk[row + xs.start..row + xs.end].fill(v);
                                }
                            }
                        }
                        (Kind::Filled(at), true) => {
                            let nodes = &buf[*at..*at + BRICK_LEN];
                            for z in 0..layers {
                                for (y, yy) in ys.clone().enumerate() {
                                    let row = z * layer_len + yy * d[0];
                                    let o = (y + BRICK_NODES * z) * BRICK_NODES;
                                    chunk[row + xs.start..row + xs.end]
                                        .copy_from_slice(&nodes[o..o + xs.len()]);
                                }
                            }
                        }
                        _ => {}
                    }
                }
            }
            // The top faces, for the next chunk's first layer (when there is one): filled
            // faces always, inside constants only where no brick layer above covers that layer.
            let mut top = Top {
                inside: Vec::new(),
                faces: Vec::new(),
            };
            if (c + 1) * BRICK < d[2] {
                let last = c + 1 == nbu[2];
                for (i, kind) in kinds.iter().enumerate() {
                    let xy = [i % nbu[0], i / nbu[0]];
                    match kind {
                        Kind::Side(true) if last => top.inside.push(xy),
                        Kind::Filled(at) => {
                            let o = at + BRICK * BRICK_NODES * BRICK_NODES;
                            top.faces
                                .push((xy, buf[o..o + BRICK_NODES * BRICK_NODES].to_vec()));
                        }
                        _ => {}
                    }
                }
            }
            filled.fetch_add(
                kinds
                    .iter()
                    .filter(|k| matches!(k, Kind::Filled(_)))
                    .count() as u64,
                Ordering::Relaxed,
            );
            fill_ns.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
            Some(top)
        })
        .collect();
    if stopped.load(Ordering::Relaxed) {
        return Err(ExtractError::Cancelled);
    }
    // Second pass: each chunk's first node layer gets the top faces of the layer below.
    values
        .par_chunks_mut(chunk_layers)
        .skip(1)
        .zip(tops.par_iter())
        .for_each(|(chunk, top)| {
            let Some(top) = top else { return };
            let span = |b: usize, a: usize| b * BRICK..(b * BRICK + BRICK_NODES).min(d[a]);
            for &[bx, by] in &top.inside {
                let xs = span(bx, 0);
                for y in span(by, 1) {
                    chunk[y * d[0] + xs.start..y * d[0] + xs.end].fill(INSIDE);
                }
            }
            for ([bx, by], face) in &top.faces {
                let xs = span(*bx, 0);
                for (y, yy) in span(*by, 1).enumerate() {
                    let o = y * BRICK_NODES;
                    chunk[yy * d[0] + xs.start..yy * d[0] + xs.end]
                        .copy_from_slice(&face[o..o + xs.len()]);
                }
            }
        });
    Ok(Sampled {
        values,
        filled: filled.load(Ordering::Relaxed),
        seconds: fill_ns.load(Ordering::Relaxed) as f64 * 1e-9,
    })
}
