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
    fixed_points.iter().map(|pts| rigid_modes_left(pts, scale)).sum()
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
            let off_line = points.iter().any(|p| (p - origin).cross(&axis).norm() > 1e-9 * scale);
            if off_line { 0 } else { 1 }
        }
    }
}

/// The rigid motions of a body with nothing fixed: per connected component,
/// three translations and three rotations about its centroid, made
/// M-orthonormal (Gram–Schmidt twice in the M inner product). Free-DOF
/// vectors of `dofs` (which must hold no referenced vertex fixed).
pub fn rigid_body_modes(mesh: &TetMesh, dofs: &DofMap, mass: &crate::fem::SymmetricSparse) -> Vec<Vec<f64>> {
    let (comp_of_tet, count) = mesh.tet_components();
    let mut vertex_comp = vec![usize::MAX; mesh.num_vertices()];
    for (t, tet) in mesh.tets.iter().enumerate() {
        for &v in tet {
            vertex_comp[v] = comp_of_tet[t];
        }
    }
    let n = dofs.num_free();
    let mut modes: Vec<Vec<f64>> = Vec::new();
    let mut m_modes: Vec<Vec<f64>> = Vec::new();
    for c in 0..count {
        let members: Vec<usize> = (0..mesh.num_vertices()).filter(|&v| vertex_comp[v] == c).collect();
        let centroid = members.iter().map(|&v| mesh.vertices[v]).sum::<Vector3<f64>>() / members.len() as f64;
        for k in 0..6 {
            let mut full = vec![0.0; mesh.num_dofs()];
            for &v in &members {
                let d = if k < 3 {
                    Vector3::ith(k, 1.0)
                } else {
                    Vector3::ith(k - 3, 1.0).cross(&(mesh.vertices[v] - centroid))
                };
                full[3 * v..3 * v + 3].copy_from_slice(d.as_slice());
            }
            let mut u = dofs.restrict(&full);
            for _ in 0..2 {
                for (w, mw) in modes.iter().zip(&m_modes) {
                    let c: f64 = mw.iter().zip(&u).map(|(a, b)| a * b).sum();
                    u.iter_mut().zip(w).for_each(|(x, y)| *x -= c * y);
                }
            }
            let mut mu = vec![0.0; n];
            crate::fem::sym_matvec(mass, &u, &mut mu);
            let norm = u.iter().zip(&mu).map(|(a, b)| a * b).sum::<f64>().sqrt();
            u.iter_mut().for_each(|x| *x /= norm);
            mu.iter_mut().for_each(|x| *x /= norm);
            modes.push(u);
            m_modes.push(mu);
        }
    }
    modes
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
        let count = |fixed: &[usize]| expected_rigid_modes(&mesh, &DofMap::with_fixed_vertices(nv, fixed));
        assert_eq!(count(&[]), 6);
        assert_eq!(count(&[0]), 3);
        assert_eq!(count(&[0, 1]), 1); // an edge
        assert_eq!(count(&[0, 1, 2]), 0); // a triangle
    }
}
