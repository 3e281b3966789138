//! Inputs kept from fuzzing (`fuzz/run.sh`): each file under `tests/data/fuzz/TARGET/` is
//! replayed through the readers of that target and must give a value or an error, never a
//! panic.

use std::path::Path;

fn inputs(target: &str) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/fuzz")
        .join(target);
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(&dir) {
        for e in rd.flatten() {
            if let Ok(b) = std::fs::read(e.path()) {
                out.push((e.path(), b));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn fuzz_regressions() {
    let name = Path::new("fuzz");
    let mut n = 0;
    for (_, data) in inputs("volume_streams") {
        let _ = blobby::io::nifti::read_nifti_from(&data[..], name);
        let _ = blobby::io::npy::read_npy_from(&data[..], name);
        let _ = blobby::io::vtk::read_vtk_legacy_from(&data[..], name);
        let _ = blobby::io::vtk::read_vti_from(&data[..], name);
        n += 1;
    }
    for (path, _) in inputs("volume_files") {
        let _ = blobby::io::nrrd::read_nrrd(&path);
        let _ = blobby::io::dicom::read_dicom_slice(&path);
        let _ = blobby::io::read_volume(&path, &Default::default());
        n += 1;
    }
    for (_, data) in inputs("mesh_files") {
        for f in blobby::io::MeshFormat::ALL {
            if let Ok(m) = f.read(&data[..]) {
                let _ = blobby::mesh::validate(&m);
            }
        }
        n += 1;
    }
    for (_, data) in inputs("scene") {
        if let Ok(text) = std::str::from_utf8(&data) {
            if let Ok(s) = blobby::scene::parse(text, "fuzz.toml") {
                let _ = s.build();
            }
        }
        n += 1;
    }
    eprintln!("{n} fuzz inputs replayed");
}
