//! The file readers (NRRD, DICOM, and the dispatch by content) on arbitrary bytes written to
//! a temporary file.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The budget every large allocation is checked against (issue 21): 1 GiB, under
    // libFuzzer's 2 GiB RSS limit, so an unchecked allocation shows as a crash.
    blobby::limits::set_memory_budget(Some(1 << 30));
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
