//! Voigt notation, order [xx, yy, zz, yz, xz, xy].

use nalgebra::{Matrix3, Vector6};

/// The (row, column) of the 3x3 tensor behind each Voigt index.
pub const VOIGT_PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)];

/// Strain tensor -> Voigt vector with engineering shear (2E₂₃, 2E₁₃, 2E₁₂).
pub fn strain_to_voigt(e: &Matrix3<f64>) -> Vector6<f64> {
    Vector6::new(
        e[(0, 0)],
        e[(1, 1)],
        e[(2, 2)],
        e[(1, 2)] + e[(2, 1)],
        e[(0, 2)] + e[(2, 0)],
        e[(0, 1)] + e[(1, 0)],
    )
}

/// Symmetric stress tensor -> Voigt vector (no factors).
pub fn stress_to_voigt(s: &Matrix3<f64>) -> Vector6<f64> {
    Vector6::new(s[(0, 0)], s[(1, 1)], s[(2, 2)], s[(1, 2)], s[(0, 2)], s[(0, 1)])
}

/// Voigt stress vector -> symmetric tensor.
pub fn stress_from_voigt(s: &Vector6<f64>) -> Matrix3<f64> {
    Matrix3::new(s[0], s[5], s[4], s[5], s[1], s[3], s[4], s[3], s[2])
}

/// Engineering Voigt strain -> Mandel strain (shear components / √2). In
/// Mandel form a rotation acts orthogonally, so eigenvalues, Frobenius norms
/// and C ⪰ εI mean the same in every frame; the energy is ½ êᵀ Ĉ ê with
/// Ĉ = W⁻¹ C W⁻¹ (see `ElasticityTensor::to_mandel`).
pub fn strain_voigt_to_mandel(e: &Vector6<f64>) -> Vector6<f64> {
    let r = std::f64::consts::FRAC_1_SQRT_2;
    Vector6::new(e[0], e[1], e[2], e[3] * r, e[4] * r, e[5] * r)
}

/// The Bond matrix M of a rotation R: rotating a stress tensor σ' = R σ Rᵀ
/// is σ'_v = M σ_v in Voigt form, and an elasticity tensor rotates as
/// C' = M C Mᵀ (engineering strain transforms with M⁻ᵀ).
pub fn bond_matrix(r: &Matrix3<f64>) -> nalgebra::Matrix6<f64> {
    let mut m = nalgebra::Matrix6::zeros();
    for j in 0..6 {
        let s = stress_from_voigt(&Vector6::ith(j, 1.0));
        m.set_column(j, &stress_to_voigt(&(r * s * r.transpose())));
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bond_matrix_rotates_the_energy_consistently() {
        let r = *nalgebra::Rotation3::from_euler_angles(0.3, -0.8, 1.9).matrix();
        let m = bond_matrix(&r);
        let c = nalgebra::Matrix6::from_fn(|i, j| 1.0 / (1.0 + i as f64 + j as f64)) + nalgebra::Matrix6::identity();
        let c_rot = m * c * m.transpose();
        let e = Matrix3::new(0.1, 0.02, -0.03, 0.02, -0.2, 0.05, -0.03, 0.05, 0.3);
        let e_rot = r * e * r.transpose();
        let psi = 0.5 * strain_to_voigt(&e).dot(&(c * strain_to_voigt(&e)));
        let psi_rot = 0.5 * strain_to_voigt(&e_rot).dot(&(c_rot * strain_to_voigt(&e_rot)));
        assert!((psi - psi_rot).abs() < 1e-14 * psi.abs());
    }

    #[test]
    fn engineering_shear_makes_the_double_contraction_a_dot_product() {
        let e = Matrix3::new(0.1, 0.2, 0.3, 0.2, 0.5, 0.7, 0.3, 0.7, 1.1);
        let s = Matrix3::new(2.0, -1.0, 0.5, -1.0, 3.0, 0.25, 0.5, 0.25, -4.0);
        let contraction = s.component_mul(&e).sum();
        assert!((stress_to_voigt(&s).dot(&strain_to_voigt(&e)) - contraction).abs() < 1e-14);
        assert_eq!(stress_from_voigt(&stress_to_voigt(&s)), s);
    }
}
