//! The file readers (NRRD, DICOM, and the dispatch by content) on arbitrary bytes written to
//! a temporary file.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir().join(format!("blobby-fuzz-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let p = dir.join("input.nrrd");
    if std::fs::write(&p, data).is_err() {
        return;
    }
    let _ = blobby::io::nrrd::read_nrrd(&p);
    let _ = blobby::io::dicom::read_dicom_slice(&p);
    let q = dir.join("input");
    if std::fs::rename(&p, &q).is_ok() {
        let _ = blobby::io::read_volume(&q, &Default::default());
    }
});
