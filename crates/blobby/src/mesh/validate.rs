use super::Mesh;

/// Validation report.
#[derive(Clone, Debug, Default)]
pub struct MeshReport {
    /// Per component.
    pub components: Vec<ComponentReport>,
}
/// One connected component.
#[derive(Clone, Debug, Default)]
pub struct ComponentReport {}

impl MeshReport {
    /// Watertight, manifold, oriented.
    pub fn is_closed_manifold(&self) -> bool { false }
    /// Genus when a single closed component.
    pub fn genus(&self) -> Option<i64> { None }
}

/// Validate a mesh.
pub fn validate(mesh: &Mesh) -> MeshReport { let _ = mesh; MeshReport::default() }
