//! The one module of the library with `unsafe` code (the workspace denies `unsafe_code`, and
//! a test checks that no other module allows it): memory written before it is initialised
//! ([`mem`]: the mesh's arrays filled in place, in parallel, without being zeroed first) and
//! CPU vector instructions chosen at run time ([`simd`]: AVX-512 for the row passes' cells).
//! Each `unsafe` block says why it is sound; what is outside this module uses safe wrappers.

pub(crate) mod mem;
#[cfg(target_arch = "x86_64")]
pub(crate) mod simd;
