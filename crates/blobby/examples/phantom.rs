//! Writes the head phantom (`blobby::phantom::head_phantom`) as a NRRD file (or a `.npy`
//! array), for benchmarks and trials:
//! `cargo run --release -p blobby --example phantom -- OUT.nrrd NX NY NZ [SPACING]`.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        eprintln!("usage: phantom OUT.nrrd NX NY NZ [SPACING_MM]");
        std::process::exit(2);
    }
    let dims: Vec<usize> = args[1..4]
        .iter()
        .map(|a| a.parse().expect("a size"))
        .collect();
    let sp: f64 = args
        .get(4)
        .map(|s| s.parse().expect("a spacing"))
        .unwrap_or(0.5);
    let vol = blobby::phantom::head_phantom([dims[0], dims[1], dims[2]], [sp, sp, sp]);
    let out = std::path::Path::new(&args[0]);
    if out.extension().is_some_and(|e| e == "npy") {
        blobby::io::npy::write_npy(out, &vol).expect("write");
    } else {
        blobby::io::nrrd::write_nrrd(out, &vol).expect("write");
    }
}
