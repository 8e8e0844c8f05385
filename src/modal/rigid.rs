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

/// Six free DOFs per connected component that hold it statically
/// determinate (a 3-2-1 support), as a mask over `dofs`' free DOFs: at a
/// (the lowest-index vertex of least x) its three, at b (the vertex
/// farthest from a) the two across the line ab's main axis, at c (the
/// vertex farthest from that line) the one its rotation about ab moves
/// most. No rigid motion leaves all six still (a stops the translations,
/// b the rotations but the one about ab, c that one), and no more are
/// held: a self-equilibrated load's solution with them held has no
/// reaction, so it solves the free body. Ties go to the lowest index.
/// Free-DOF vectors of `dofs` (which must hold no referenced vertex
/// fixed, as [`rigid_body_modes`]).
pub fn statically_determinate_support(mesh: &TetMesh, dofs: &DofMap) -> Vec<bool> {
    let (comp_of_tet, count) = mesh.tet_components();
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); count];
    let mut seen = vec![false; mesh.num_vertices()];
    for (t, tet) in mesh.tets.iter().enumerate() {
        for &v in tet {
            if !std::mem::replace(&mut seen[v], true) {
                members[comp_of_tet[t]].push(v);
            }
        }
    }
    let mut held = vec![false; dofs.num_free()];
    let mut hold = |v: usize, axis: usize| {
        if let Some(i) = dofs.free_index(3 * v + axis) {
            held[i] = true;
        }
    };
    // the first vertex of the most `key`, strictly larger wins
    let most = |vs: &[usize], key: &dyn Fn(&Vector3<f64>) -> f64| {
        let mut vs = vs.to_vec();
        vs.sort_unstable();
        vs.into_iter()
            .fold((usize::MAX, f64::NEG_INFINITY), |(b, kb), v| {
                let k = key(&mesh.vertices[v]);
                if k > kb { (v, k) } else { (b, kb) }
            })
            .0
    };
    for vs in members.iter().filter(|vs| !vs.is_empty()) {
        let a = most(vs, &|p| -p.x);
        let pa = mesh.vertices[a];
        let b = most(vs, &|p| (p - pa).norm_squared());
        let d = mesh.vertices[b] - pa;
        let c = most(vs, &|p| (p - pa).cross(&d).norm_squared());
        let e = d.cross(&(mesh.vertices[c] - pa));
        (0..3).for_each(|i| hold(a, i));
        let k = d.iamax();
        (0..3).filter(|&i| i != k).for_each(|i| hold(b, i));
        hold(c, e.iamax());
    }
    held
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

    /// Six DOFs per component, and no rigid motion leaves them all still
    /// (the rigid motions' rows there are regular), for two blocks apart.
    #[test]
    fn the_support_holds_every_rigid_motion_with_six_dofs_a_component() {
        let block = |x: f64| {
            grid(
                &BoundingBox {
                    min: Vector3::new(x, 0.0, 0.0),
                    max: Vector3::new(x + 0.3, 0.2, 0.5),
                },
                [3, 2, 5],
            )
        };
        let (a, b) = (block(0.0), block(1.0));
        let offset = a.num_vertices();
        let vertices = a.vertices.iter().chain(&b.vertices).copied().collect();
        let tets = a
            .tets
            .iter()
            .copied()
            .chain(b.tets.iter().map(|t| t.map(|v| v + offset)))
            .collect();
        let mesh = TetMesh::new(vertices, tets);
        let dofs = DofMap::for_mesh(&mesh, &[]);
        let mass = {
            let n = dofs.num_free();
            let pattern: Vec<faer::sparse::Triplet<usize, usize, f64>> =
                (0..n).map(|i| faer::sparse::Triplet::new(i, i, 1.0)).collect();
            crate::fem::SymmetricSparse::try_new_from_triplets(n, n, &pattern).expect("identity")
        };
        let rigid = rigid_body_modes(&mesh, &dofs, &mass);
        assert_eq!(rigid.len(), 12);
        let held = statically_determinate_support(&mesh, &dofs);
        let rows: Vec<usize> = (0..held.len()).filter(|&i| held[i]).collect();
        assert_eq!(rows.len(), 12);
        let r = nalgebra::DMatrix::from_fn(12, 12, |i, k| rigid[k][rows[i]]);
        let sv = r.singular_values();
        assert!(sv.min() > 1e-3 * sv.max(), "{sv}");
    }
}
