//! Triangle meshes: the [`Mesh`] type, normals, validation.

mod normals;
mod validate;

pub use normals::face_normals_into;
pub use validate::{validate, ComponentReport, MeshReport};

/// An indexed triangle mesh. Triangles are counter-clockwise seen from outside
/// (their normal `(b - a) x (c - a)` points out of the enclosed volume).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions in world units.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, pointing outward; empty or one per position.
    pub normals: Vec<[f32; 3]>,
    /// Triangles as indices into `positions`.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// An empty mesh.
    pub fn new() -> Self {
        Self::default()
    }

    /// Empties the mesh, keeping its allocations.
    pub fn clear(&mut self) {
        self.positions.clear();
        self.normals.clear();
        self.triangles.clear();
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}
