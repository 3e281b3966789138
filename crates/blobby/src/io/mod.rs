//! Readers and writers: meshes (PLY, STL, OBJ, glTF binary) and volumes (NRRD).
//!
//! Mesh files are dispatched by extension with [`read_mesh`] and [`write_mesh`]; every
//! format also has stream functions in its module. Writers produce the same bytes for the
//! same mesh, and [`write_mesh`] replaces its target atomically ([`write_atomic`]).

pub mod dicom;
pub mod gltf;
mod mesh_common;
mod mesh_format;
pub mod nifti;
pub mod npy;
pub mod nrrd;
pub mod obj;
pub mod ply;
pub mod raw;
pub mod stl;
pub mod volume_format;
pub mod vtk;

pub use gltf::{GlbOptions, UpAxis, read_glb, write_glb, write_glb_multi};
pub use mesh_format::{
    MeshFormat, MeshIoError, TemporaryFile, read_mesh, remove_temporary_files,
    remove_temporary_files_then, temporary_name, write_atomic, write_mesh,
};
pub use obj::{read_obj, write_obj};
pub use ply::{read_ply, write_ply, write_ply_ascii};
pub use stl::{read_stl, write_stl, write_stl_ascii};
pub use volume_format::{VolumeFile, VolumeFormat, VolumeIoError, VolumeReadOptions, read_volume};
