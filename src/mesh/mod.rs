//! Tetrahedral meshes: the mesh type, the benchmark grid, geometry helpers.
//!
//! A mesh is plain data (positions in metres, 0-based tets with positive
//! orientation). Validation of user input lives in `job::validate`; the
//! functions here assume a valid mesh unless they say otherwise.

mod geometry;
mod grid;
mod tet_mesh;

pub use geometry::{
    BoundingBox, ShapeGradients, median, shape_gradients, signed_volume, tet_edge_lengths, with_coincident,
};
pub use grid::{grid, jitter_grid};
pub use tet_mesh::TetMesh;
