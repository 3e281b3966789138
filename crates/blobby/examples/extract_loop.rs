//! Extracts one iso level of a volume again and again and prints the median seconds: a
//! harness for profilers (`perf record`) and quick A/B timings of the row passes.
//!
//! `cargo run --release -p blobby --example extract_loop -- VOLUME ISO [mc33|mc] [THREADS] [REPS] [reuse]`
//!
//! With `reuse`, every extraction after the first writes into the mesh of the one before
//! (`extract_volume_into`), as an application extracting again and again would.

use blobby::extract::{
    ExtractOptions, Method, NormalMode, VolumeOptions, extract_volume_into, extract_volume_stats,
};
use blobby::mesh::Mesh;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: extract_loop VOLUME ISO [mc33|mc] [THREADS] [REPS] [reuse]");
        std::process::exit(2);
    }
    let iso: f64 = args[1].parse().expect("an iso level");
    let method = match args.get(2).map_or("mc33", |s| s.as_str()) {
        "mc" => Method::Classic,
        _ => Method::Mc33,
    };
    let threads: usize = args
        .get(3)
        .map_or(1, |t| t.parse().expect("a thread count"));
    let reps: usize = args
        .get(4)
        .map_or(20, |r| r.parse().expect("a count"))
        .max(1);
    let reuse = args.get(5).is_some_and(|a| a == "reuse");
    let file = blobby::io::read_volume(std::path::Path::new(&args[0]), &Default::default())
        .unwrap_or_else(|e| {
            eprintln!("error: {e}");
            std::process::exit(2)
        });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    let opts = VolumeOptions {
        extract: ExtractOptions {
            method,
            normals: NormalMode::None,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut times = Vec::with_capacity(reps);
    let mut tris = 0;
    let mut stages = (0.0, 0.0);
    let mut first_stages = (0.0, 0.0);
    let mut kept = Mesh::new();
    // Minor page faults (first touches of memory) of the first run and of the last.
    let mut faults = (0, 0);
    for rep in 0..reps {
        if !reuse {
            // The last run's mesh is let go before the clock starts: freeing it is not timed
            // (nor is a peer's in bench/compare.py).
            kept = Mesh::new();
        }
        let f0 = minor_faults();
        let t = Instant::now();
        let run = if reuse {
            pool.install(|| extract_volume_into(&file.volume, iso, &opts, &mut kept))
        } else {
            pool.install(|| extract_volume_stats(&file.volume, iso, &opts))
                .map(|(m, s)| {
                    kept = m;
                    s
                })
        };
        let stats = run.unwrap_or_else(|e| {
            eprintln!("error: {e}");
            std::process::exit(2)
        });
        times.push(t.elapsed().as_secs_f64());
        let f = minor_faults().saturating_sub(f0);
        if rep == 0 {
            faults.0 = f;
        }
        faults.1 = f;
        let mesh = &kept;
        tris = mesh.triangles.len();
        stages = (stats.count_seconds, stats.write_seconds);
        if rep == 0 {
            first_stages = stages;
        }
    }
    let first = times[0];
    // The median of the runs after the first (the first pays for the first touch of the
    // process's memory): what an application that extracts again and again sees.
    let mut rest = times[1.min(reps - 1)..].to_vec();
    rest.sort_by(f64::total_cmp);
    let rest_median = rest[rest.len() / 2];
    times.sort_by(f64::total_cmp);
    println!(
        "{{\"first\": {:.4}, \"median\": {:.4}, \"rest_median\": {rest_median:.5}, \"best\": {:.4}, \"triangles\": {tris}, \"count_cpu\": {:.4}, \"write_cpu\": {:.4}, \"first_count_cpu\": {:.4}, \"first_write_cpu\": {:.4}, \"first_faults\": {}, \"last_faults\": {}}}",
        first,
        times[reps / 2],
        times[0],
        stages.0,
        stages.1,
        first_stages.0,
        first_stages.1,
        faults.0,
        faults.1
    );
}

/// The process's minor page faults so far (Linux: field 10 of `/proc/self/stat`; 0 elsewhere).
fn minor_faults() -> u64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // (The command name, field 2, is in parentheses and may hold spaces.)
            let after = &s[s.rfind(')')? + 1..];
            after.split_whitespace().nth(7)?.parse().ok()
        })
        .unwrap_or(0)
}
