//! The mesh readers (PLY, STL, OBJ, glTF binary) on arbitrary bytes.
#![no_main]
use blobby::io::MeshFormat;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The budget every large allocation is checked against (issue 21): 1 GiB, under
    // libFuzzer's 2 GiB RSS limit, so an unchecked allocation shows as a crash.
    blobby::limits::set_memory_budget(Some(1 << 30));
    for f in MeshFormat::ALL {
        if let Ok(m) = f.read(data) {
            let _ = blobby::mesh::validate(&m);
        }
    }
});
