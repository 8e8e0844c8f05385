//! Exactly degenerate eigenspaces: on a bar whose mesh has the bar's
//! fourfold symmetry, the bending pairs are degenerate to roundoff, and the
//! result must not depend on the basis a solver returns inside them.

use std::collections::HashMap;

use homogenizer::fem::FemModel;
use homogenizer::material::{IsotropicMaterial, StvkLaw};
use homogenizer::mesh::TetMesh;
use homogenizer::modal::{FineSystem, ModalOptions, canonicalize_clusters, degenerate_clusters, modal_basis};
use nalgebra::{Matrix3, Vector3};

/// Cubes split into 24 tets each (cell centre, face centre, one face edge):
/// the split has the cube's full symmetry, so a square bar of such cells is
/// symmetric under quarter turns about its axis (a Kuhn split is not).
fn symmetric_bar(n: usize, nz: usize, h: f64) -> TetMesh {
    let mut index: HashMap<[i64; 3], usize> = HashMap::new();
    let mut vertices = Vec::new();
    let mut id = |k: [i64; 3], vertices: &mut Vec<Vector3<f64>>| {
        *index.entry(k).or_insert_with(|| {
            vertices.push(Vector3::new(k[0] as f64, k[1] as f64, k[2] as f64) * (h / 2.0));
            vertices.len() - 1
        })
    };
    let mut tets = Vec::new();
    for (i, j, k) in (0..n as i64).flat_map(|i| (0..n as i64).flat_map(move |j| (0..nz as i64).map(move |k| (i, j, k))))
    {
        let o = [2 * i, 2 * j, 2 * k];
        let c = id([o[0] + 1, o[1] + 1, o[2] + 1], &mut vertices);
        for axis in 0..3 {
            for side in [0, 2] {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let corner = |a: i64, b: i64| {
                    let mut p = o;
                    p[axis] += side;
                    p[u] += a;
                    p[v] += b;
                    p
                };
                let f = id(corner(1, 1), &mut vertices);
                let ring = [corner(0, 0), corner(2, 0), corner(2, 2), corner(0, 2)];
                for e in 0..4 {
                    let (a, b) = (id(ring[e], &mut vertices), id(ring[(e + 1) % 4], &mut vertices));
                    tets.push([c, f, a, b]);
                }
            }
        }
    }
    for t in &mut tets {
        let p = |i: usize| vertices[t[i]];
        let det = Matrix3::from_columns(&[p(1) - p(0), p(2) - p(0), p(3) - p(0)]).determinant();
        if det < 0.0 {
            t.swap(2, 3);
        }
    }
    TetMesh::new(vertices, tets)
}

fn clamped_system() -> FineSystem {
    let mesh = symmetric_bar(2, 6, 0.02);
    let top = mesh.vertices.iter().map(|v| v.z).fold(f64::MIN, f64::max);
    let fixed: Vec<usize> = (0..mesh.num_vertices())
        .filter(|&v| mesh.vertices[v].z > top - 1e-9)
        .collect();
    let mat = IsotropicMaterial {
        youngs_modulus: 1e6,
        poisson_ratio: 0.4,
        density: 1000.0,
    };
    let n = mesh.num_tets();
    let model = FemModel::new(mesh, vec![StvkLaw::Isotropic(mat.lame()); n], vec![1000.0; n]).unwrap();
    FineSystem::new(model, &fixed).unwrap()
}

#[test]
fn the_symmetric_bar_has_exactly_degenerate_bending_pairs() {
    let system = clamped_system();
    let (basis, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: 6,
            ..ModalOptions::default()
        },
    )
    .unwrap();
    let clusters = degenerate_clusters(&basis.eigenvalues);
    assert!(
        clusters.iter().any(|r| r.start == 0 && r.len() == 2),
        "first bending pair degenerate: {:?}",
        basis.eigenvalues
    );
    let gap = (basis.eigenvalues[1] - basis.eigenvalues[0]).abs() / basis.eigenvalues[0];
    assert!(gap < 1e-9, "pair split by {gap:e}");
}

#[test]
fn the_canonical_basis_does_not_depend_on_the_solvers_basis() {
    let system = clamped_system();
    let (basis, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: 6,
            ..ModalOptions::default()
        },
    )
    .unwrap();
    let mut canonical = basis.clone();
    assert!(canonicalize_clusters(&system, &mut canonical) >= 1);
    for angle in [0.3f64, 1.1, 2.5] {
        let mut rotated = basis.clone();
        let (c, s) = (angle.cos(), angle.sin());
        let (a, b) = (&basis.modes[0], &basis.modes[1]);
        rotated.modes[0] = a.iter().zip(b).map(|(x, y)| c * x + s * y).collect();
        rotated.modes[1] = a.iter().zip(b).map(|(x, y)| -s * x + c * y).collect();
        canonicalize_clusters(&system, &mut rotated);
        for k in 0..2 {
            let scale = canonical.modes[k].iter().map(|x| x.abs()).fold(0.0, f64::max);
            let diff = canonical.modes[k]
                .iter()
                .zip(&rotated.modes[k])
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(
                diff <= 1e-7 * scale,
                "angle {angle}, mode {k}: differs by {diff:e} of {scale:e}"
            );
        }
        // the rotation stays M-orthonormal
        let mut mu = vec![0.0; system.dofs.num_free()];
        let r0 = system.dofs.restrict(&rotated.modes[0]);
        let r1 = system.dofs.restrict(&rotated.modes[1]);
        homogenizer::fem::sym_matvec(&system.mass, &r1, &mut mu);
        let cross: f64 = r0.iter().zip(&mu).map(|(x, y)| x * y).sum();
        assert!(cross.abs() < 1e-9, "M-orthogonality lost: {cross:e}");
    }
    // clusters that are not degenerate are left alone
    for k in 2..6 {
        if !degenerate_clusters(&basis.eigenvalues).iter().any(|r| r.contains(&k)) {
            assert_eq!(canonical.modes[k], basis.modes[k]);
        }
    }
}
