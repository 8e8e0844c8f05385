//! How many rigid (zero-energy) motions a partly fixed body has, from its
//! topology and the geometry of its fixed set. This only sizes the request
//! to the eigensolver; which modes are rigid is then decided numerically.

use nalgebra::Vector3;

use crate::fem::DofMap;
use crate::mesh::TetMesh;

/// Expected rigid motions: per connected component, 6 with no fixed vertex,
/// 3 with one (rotations about it), 1 with collinear fixed vertices (the
/// rotation about their line), 0 otherwise.
pub fn expected_rigid_modes(mesh: &TetMesh, dofs: &DofMap) -> usize {
    let (comp_of_tet, count) = mesh.tet_components();
    let mut vertex_comp = vec![usize::MAX; mesh.num_vertices()];
    for (t, tet) in mesh.tets.iter().enumerate() {
        for &v in tet {
            vertex_comp[v] = comp_of_tet[t];
        }
    }
    let mut fixed_points: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); count];
    for (v, &c) in vertex_comp.iter().enumerate() {
        if c != usize::MAX && dofs.is_fixed_vertex(v) {
            fixed_points[c].push(mesh.vertices[v]);
        }
    }
    let scale = mesh.length_scale();
    fixed_points
        .iter()
        .map(|pts| rigid_modes_left(pts, scale))
        .sum()
}

fn rigid_modes_left(points: &[Vector3<f64>], scale: f64) -> usize {
    match points.len() {
        0 => 6,
        1 => 3,
        _ => {
            let origin = points[0];
            let far = points
                .iter()
                .max_by(|a, b| (*a - origin).norm().total_cmp(&(*b - origin).norm()))
                .copied()
                .unwrap_or(origin);
            let axis = far - origin;
            if axis.norm() <= 1e-9 * scale {
                return 3; // all fixed vertices coincide
            }
            let axis = axis.normalize();
            let off_line = points
                .iter()
                .any(|p| (p - origin).cross(&axis).norm() > 1e-9 * scale);
            if off_line { 0 } else { 1 }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{BoundingBox, grid};

    #[test]
    fn counts_follow_the_fixed_set() {
        let mesh = grid(
            &BoundingBox {
                min: Vector3::zeros(),
                max: Vector3::new(1.0, 1.0, 2.0),
            },
            [1, 1, 2],
        );
        let nv = mesh.num_vertices();
        let count =
            |fixed: &[usize]| expected_rigid_modes(&mesh, &DofMap::with_fixed_vertices(nv, fixed));
        assert_eq!(count(&[]), 6);
        assert_eq!(count(&[0]), 3);
        assert_eq!(count(&[0, 1]), 1); // an edge
        assert_eq!(count(&[0, 1, 2]), 0); // a triangle
    }
}
