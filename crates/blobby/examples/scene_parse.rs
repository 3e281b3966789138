//! Times reading a scene file and building its field, separately (medians of 5 runs):
//! `cargo run --release -p blobby --example scene_parse -- SCENE.toml`.
//!
//! Reading includes element files and validation; building makes the field (metaball
//! groups' culling grids, unions' indices are made on first use).

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        eprintln!("usage: scene_parse SCENE.toml");
        std::process::exit(2);
    });
    let path = std::path::Path::new(&path);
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
