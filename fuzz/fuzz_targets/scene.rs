//! Scene files: parsing and building arbitrary text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(scene) = blobby::scene::parse(text, "fuzz.toml") {
            let _ = scene.build();
        }
    }
});
