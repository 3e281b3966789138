//! The mesh readers (PLY, STL, OBJ, glTF binary) on arbitrary bytes.
#![no_main]
use blobby::io::MeshFormat;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for f in MeshFormat::ALL {
        if let Ok(m) = f.read(data) {
            let _ = blobby::mesh::validate(&m);
        }
    }
});
