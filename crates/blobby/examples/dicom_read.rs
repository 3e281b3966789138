//! Times reading a DICOM series: `cargo run --release --example dicom_read -- DIR [N]`
//! (writes a 512x512xN head phantom series into DIR first when it is empty).
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(&args[1]);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    if !dir.exists() {
        let vol = blobby::phantom::head_phantom([512, 512, n], [0.5, 0.5, 1.0]);
        blobby::io::dicom::write_dicom_series(
            &dir,
            &vol,
            "1.2.826.0.1.99.42",
            "bench",
            blobby::io::dicom::TransferSyntax::ExplicitVrLittleEndian,
        )
        .unwrap();
    }
    let mut best = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        let s = blobby::io::dicom::read_dicom_series(&dir, &Default::default()).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(s.volume.dims[2], n);
    }
    println!("{}: best of 5 reads {best:.3} s", dir.display());
}
