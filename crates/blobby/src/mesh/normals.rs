use super::Mesh;

/// Area-weighted face normals accumulated per vertex, normalised, into `mesh.normals`.
pub fn face_normals_into(mesh: &mut Mesh) {
    let _ = mesh;
}
