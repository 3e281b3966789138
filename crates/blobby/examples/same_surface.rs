//! Whether two mesh files hold the same surface: the same triangles at the same points in any
//! vertex order, and normals within a tolerance (`Mesh::difference`). For checking that a
//! change to an extractor's vertex order leaves its surfaces alone.
//!
//! `cargo run --release -p blobby --example same_surface -- A.ply B.ply [NORMAL_TOLERANCE]`
//!
//! Exit status 0 when they are the same, 1 when they differ (the first difference printed),
//! 2 on bad input.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: same_surface A B [NORMAL_TOLERANCE]");
        std::process::exit(2);
    }
    let tolerance: f32 = args.get(2).map_or(0.0, |t| t.parse().expect("a tolerance"));
    let read = |p: &str| {
        blobby::io::read_mesh(std::path::Path::new(p)).unwrap_or_else(|e| {
            eprintln!("error: {p}: {e}");
            std::process::exit(2)
        })
    };
    let (a, b) = (read(&args[0]), read(&args[1]));
    match a.difference(&b, tolerance) {
        None => println!(
            "same surface: {} vertices, {} triangles",
            a.positions.len(),
            a.triangles.len()
        ),
        Some(d) => {
            println!("different: {d}");
            std::process::exit(1)
        }
    }
}
