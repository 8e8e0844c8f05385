//! `SparsePattern::assemble_vector` writes through raw pointers; a mesh
//! other than the pattern's (fewer vertices, other tets: `TetMesh`'s fields
//! are public) is refused with an error before anything is written. It
//! trusted the caller's mesh, so safe code could write out of bounds.

use homogenizer::fem::{DofMap, SparsePattern};
use homogenizer::mesh::{BoundingBox, TetMesh, grid};
use nalgebra::Vector3;

fn mesh() -> TetMesh {
    grid(
        &BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(1.0, 1.0, 2.0),
        },
        [1, 1, 2],
    )
}

/// Each element adds 1 to each of its vertices' x.
fn ones(_: usize) -> [Vector3<f64>; 4] {
    [Vector3::new(1.0, 0.0, 0.0); 4]
}

#[test]
fn the_patterns_own_mesh_assembles() {
    let m = mesh();
    let pattern = SparsePattern::new(&m, &DofMap::all_free(m.num_vertices()));
    let f = pattern.assemble_vector(&m, ones).unwrap();
    assert_eq!(f.len(), 3 * m.num_vertices());
    let total: f64 = f.iter().step_by(3).sum();
    assert_eq!(total, 4.0 * m.num_tets() as f64);
}

#[test]
fn a_mesh_with_fewer_vertices_is_refused() {
    let m = mesh();
    let pattern = SparsePattern::new(&m, &DofMap::all_free(m.num_vertices()));
    let mut small = m.clone();
    small.vertices.truncate(4);
    let e = pattern.assemble_vector(&small, ones).unwrap_err();
    assert!(e.to_string().contains("4 vertices"), "{e}");
}

#[test]
fn a_mesh_with_other_tets_is_refused() {
    let m = mesh();
    let pattern = SparsePattern::new(&m, &DofMap::all_free(m.num_vertices()));
    // same counts, one tet pointing elsewhere: the colouring no longer
    // separates the writes of one colour
    let mut other = m.clone();
    other.tets[3] = other.tets[0];
    let e = pattern.assemble_vector(&other, ones).unwrap_err();
    assert!(e.to_string().contains("tet 3"), "{e}");
    let mut fewer = m.clone();
    fewer.tets.pop();
    let e = pattern.assemble_vector(&fewer, ones).unwrap_err();
    assert!(e.to_string().contains("tets"), "{e}");
}
