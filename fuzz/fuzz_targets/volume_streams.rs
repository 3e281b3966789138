//! The stream readers of NIfTI, NumPy and VTK (legacy and XML) on arbitrary bytes: an error
//! or a volume, never a panic, a hang or an allocation the input did not justify.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    // The budget every large allocation is checked against (issue 21): 1 GiB, under
    // libFuzzer's 2 GiB RSS limit, so an unchecked allocation shows as a crash.
    blobby::limits::set_memory_budget(Some(1 << 30));
    let name = Path::new("fuzz");
    let _ = blobby::io::nifti::read_nifti_from(data, name);
    let _ = blobby::io::npy::read_npy_from(data, name);
    let _ = blobby::io::vtk::read_vtk_legacy_from(data, name);
    let _ = blobby::io::vtk::read_vti_from(data, name);
});
