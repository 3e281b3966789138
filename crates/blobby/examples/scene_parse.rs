//! Times reading a scene file and building its field, separately (medians of 5 runs):
//! `cargo run --release -p blobby --example scene_parse -- SCENE.toml`.
//!
//! Reading includes element files and validation; building makes the field (metaball
//! groups' culling grids, unions' indices are made on first use).
//!
//! `--load-only` reads the scene once and prints how much the peak resident memory grew
//! while reading it (the text, the TOML tree, the scene and its validation), also per byte of
//! the file (Linux; elsewhere 0).

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let load_only = args.iter().any(|a| a == "--load-only");
    let Some(path) = args.iter().find(|a| !a.starts_with("--")) else {
        eprintln!("usage: scene_parse [--load-only] SCENE.toml");
        std::process::exit(2);
    };
    let path = std::path::Path::new(path);
    if load_only {
        let before = peak_rss();
        let scene = blobby::scene::load(path).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2);
        });
        let len = std::fs::metadata(path).map_or(0, |m| m.len()) as f64;
        let peak = peak_rss().saturating_sub(before) as f64;
        println!(
            "{{\"elements\": {}, \"file_mb\": {:.2}, \"peak_rss_growth_mb\": {:.1}, \
             \"per_file_byte\": {:.2}}}",
            scene.element_count(),
            len / 1e6,
            peak / 1e6,
            peak / len
        );
        return;
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (mut load, mut build) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let scene = blobby::scene::load(path).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2);
        });
        load.push(t.elapsed().as_secs_f64());
        let t = std::time::Instant::now();
        let field = scene.build().expect("build");
        build.push(t.elapsed().as_secs_f64());
        drop(field);
    }
    println!(
        "{{\"load_s\": {:.4}, \"build_s\": {:.4}}}",
        median(load),
        median(build)
    );
}

/// The process's peak resident memory in bytes (`VmHWM`), 0 where it cannot be read.
fn peak_rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}
