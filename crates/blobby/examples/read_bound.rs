//! The time to merely read a volume from memory once, with `THREADS` threads: a lower bound
//! for any extractor that looks at every sample. Prints `{"seconds": best, "bytes": n}`.
//!
//! `cargo run --release -p blobby --example read_bound -- VOLUME THREADS [REPS]`

use blobby::volume::VolumeData;
use rayon::prelude::*;
use std::time::Instant;

/// A streaming sum with 16 independent f32 lanes per chunk (so that it vectorises and is
/// bound by memory, not by the latency of one chain of additions).
fn sum<T: Copy + Send + Sync>(v: &[T], f: impl Fn(T) -> f32 + Sync) -> f64 {
    v.par_chunks(1 << 16)
        .map(|c| {
            let mut acc = [0f32; 16];
            let mut it = c.chunks_exact(16);
            for ch in &mut it {
                for (a, &x) in acc.iter_mut().zip(ch) {
                    *a += f(x);
                }
            }
            let tail: f32 = it.remainder().iter().map(|&x| f(x)).sum();
            acc.iter().map(|&a| a as f64).sum::<f64>() + tail as f64
        })
        .sum()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: read_bound VOLUME THREADS [REPS]");
        std::process::exit(2);
    }
    let threads: usize = args[1].parse().expect("a thread count");
    let reps: usize = args.get(2).map_or(7, |r| r.parse().expect("a count"));
    let file = blobby::io::read_volume(std::path::Path::new(&args[0]), &Default::default())
        .unwrap_or_else(|e| {
            eprintln!("error: {e}");
            std::process::exit(2)
        });
    let data = &file.volume.data;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    let mut best = f64::INFINITY;
    let mut check = 0.0;
    for _ in 0..reps {
        let t = Instant::now();
        check = pool.install(|| match data {
            VolumeData::F32(v) => sum(v, |x| x),
            VolumeData::I16(v) => sum(v, f32::from),
            VolumeData::U16(v) => sum(v, f32::from),
            VolumeData::U8(v) => sum(v, f32::from),
            VolumeData::F64(v) => sum(v, |x| x as f32),
            _ => {
                eprintln!("error: read_bound handles f32, f64, int16, uint16 and uint8 volumes");
                std::process::exit(2)
            }
        });
        best = best.min(t.elapsed().as_secs_f64());
    }
    let bytes = data.len() * data.scalar_type().size();
    println!("{{\"seconds\": {best}, \"bytes\": {bytes}, \"sum\": {check}}}");
}
