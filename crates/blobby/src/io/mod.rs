//! Readers and writers: meshes (PLY, STL, OBJ, glTF binary) and volumes (NRRD).

pub mod nrrd;
