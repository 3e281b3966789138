//! # blobby
//!
//! Implicit surfaces to meshes: metaball groups (Blender's field and the classic kernels),
//! signed-distance primitives with CSG, sampled onto grids and polygonised with a
//! topologically correct Marching Cubes 33.
//!
//! The data flow is `Scene -> Field -> (sampled bricks) -> extractor -> Mesh -> io`:
//!
//! ```
//! use blobby::field::{MetaGroup, MetaElement, Kernel};
//! use blobby::extract::{extract_field, ExtractOptions};
//! use blobby::grid::Resolution;
//!
//! let mut group = MetaGroup::new(Kernel::Blender, 0.6);
//! group.push(MetaElement::ball(glam::Vec3::ZERO, 2.0));
//! let field = group.build();
//! let mesh = extract_field(&field, Resolution::Cells(32), &ExtractOptions::default()).unwrap();
//! let report = blobby::mesh::validate(&mesh);
//! assert!(report.is_closed_manifold());
//! assert_eq!(report.genus(), Some(0));
//! ```
//!
//! Sign convention, everywhere in the library: a field is **negative inside** the surface,
//! positive outside, and the surface is its zero set. A value exactly equal to the iso level
//! counts as outside.

pub mod extract;
pub mod field;
pub mod filter;
pub mod flat;
pub mod grid;
#[allow(unsafe_code)]
mod hw;
pub mod io;
pub mod limits;
pub mod mesh;
pub mod phantom;
pub mod render;
pub mod sample;
pub mod scene;
pub mod stats;
pub mod volume;

pub(crate) use hw::mem;

pub use glam;
pub use glam::Vec3;
