//! The stream readers of NIfTI, NumPy and VTK (legacy and XML) on arbitrary bytes: an error
//! or a volume, never a panic, a hang or an allocation the input did not justify.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let name = Path::new("fuzz");
    let _ = blobby::io::nifti::read_nifti_from(data, name);
    let _ = blobby::io::npy::read_npy_from(data, name);
    let _ = blobby::io::vtk::read_vtk_legacy_from(data, name);
    let _ = blobby::io::vtk::read_vti_from(data, name);
});
