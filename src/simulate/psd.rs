//! Projection of element stiffness matrices onto the PSD cone, for the
//! tangents StVK makes indefinite under compression.
//!
//! K̃ = Q max(Λ, 0) Qᵀ (eigen-decomposition of the symmetric 12x12). A cheap
//! sufficient test skips most elements: with a PSD elasticity tensor the
//! material part Bᵀ C B is PSD, and the geometric part (∇N S ∇Nᵀ) ⊗ I₃ is PSD
//! when the second Piola–Kirchhoff stress S is; then the element stiffness
//! already is PSD and is returned unchanged.

use nalgebra::{Matrix3, SymmetricEigen};

use crate::fem::element::{self, Matrix12};
use crate::material::StvkLaw;
use crate::mesh::ShapeGradients;

/// The nearest PSD matrix (Frobenius norm) to the symmetric part of `k`.
pub fn project_psd(k: &Matrix12) -> Matrix12 {
    let eig = SymmetricEigen::new((k + k.transpose()) * 0.5);
    let clipped = eig.eigenvalues.map(|l| l.max(0.0));
    let q = &eig.eigenvectors;
    q * Matrix12::from_diagonal(&clipped) * q.transpose()
}

/// Whether the element stiffness at `u` is PSD by the sufficient test
/// (PSD tensor, `material_psd`, and PSD stress S).
pub fn stiffness_is_psd(
    sg: &ShapeGradients,
    law: &StvkLaw,
    material_psd: bool,
    u: &[nalgebra::Vector3<f64>; 4],
) -> bool {
    if !material_psd {
        return false;
    }
    let f = Matrix3::identity() + element::displacement_gradient(sg, u);
    let s = law.stress(&element::green_strain(&f));
    let s = (s + s.transpose()) * 0.5;
    // a 3x3 symmetric matrix is PSD iff all principal minors are >= 0
    let m1 = [s[(0, 0)], s[(1, 1)], s[(2, 2)]];
    let m2 = [
        s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(0, 1)],
        s[(0, 0)] * s[(2, 2)] - s[(0, 2)] * s[(0, 2)],
        s[(1, 1)] * s[(2, 2)] - s[(1, 2)] * s[(1, 2)],
    ];
    m1.iter().all(|&x| x >= 0.0) && m2.iter().all(|&x| x >= 0.0) && s.determinant() >= 0.0
}

/// The element stiffness at `u`, projected onto the PSD cone unless the
/// sufficient test shows it already is PSD.
pub fn projected_stiffness(
    sg: &ShapeGradients,
    law: &StvkLaw,
    material_psd: bool,
    u: &[nalgebra::Vector3<f64>; 4],
) -> Matrix12 {
    let k = element::stiffness(sg, law, u);
    if stiffness_is_psd(sg, law, material_psd, u) {
        k
    } else {
        project_psd(&k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::IsotropicMaterial;
    use crate::mesh::shape_gradients;
    use nalgebra::Vector3;

    fn tet() -> ShapeGradients {
        shape_gradients(&[
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.1, 0.0),
            Vector3::new(0.2, 1.0, 0.1),
            Vector3::new(0.1, 0.2, 1.0),
        ])
        .unwrap()
    }

    fn min_eigenvalue(k: &Matrix12) -> f64 {
        SymmetricEigen::new(*k).eigenvalues.min()
    }

    #[test]
    fn compressed_element_is_indefinite_and_projection_fixes_it() {
        let law = StvkLaw::Isotropic(
            IsotropicMaterial {
                youngs_modulus: 1e6,
                poisson_ratio: 0.3,
                density: 1.0,
            }
            .lame(),
        );
        let sg = tet();
        // 50 % uniaxial compression along z: u_z = -z / 2 at the nodes
        let u = [0.0, 0.0, 0.1, 1.0].map(|z| Vector3::new(0.0, 0.0, -0.5 * z));
        let k = element::stiffness(&sg, &law, &u);
        assert!(!stiffness_is_psd(&sg, &law, true, &u));
        assert!(
            min_eigenvalue(&k) < -1e-3 * k.norm(),
            "expected indefinite, got {}",
            min_eigenvalue(&k)
        );
        let p = projected_stiffness(&sg, &law, true, &u);
        assert!(min_eigenvalue(&p) > -1e-10 * k.norm());
        // projecting a PSD matrix changes nothing; the test at rest passes
        let rest = [Vector3::zeros(); 4];
        assert!(stiffness_is_psd(&sg, &law, true, &rest));
        let k0 = element::stiffness(&sg, &law, &rest);
        assert!((project_psd(&k0) - k0).norm() <= 1e-9 * k0.norm());
    }
}
