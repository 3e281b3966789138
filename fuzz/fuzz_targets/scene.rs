//! Scene files: parsing and building arbitrary text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The budget every large allocation is checked against (issue 21): 1 GiB, under
    // libFuzzer's 2 GiB RSS limit, so an unchecked allocation shows as a crash.
    blobby::limits::set_memory_budget(Some(1 << 30));
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(scene) = blobby::scene::parse(text, "fuzz.toml") {
            let _ = scene.build();
        }
    }
});
