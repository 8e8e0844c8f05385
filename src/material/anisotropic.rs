use nalgebra::{Matrix3, Matrix6, SymmetricEigen};

use super::voigt::{strain_to_voigt, stress_from_voigt};

/// An anisotropic StVK elasticity tensor, 6x6 symmetric, Voigt order
/// [xx, yy, zz, yz, xz, xy], acting on engineering strain: s = C e.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElasticityTensor(pub Matrix6<f64>);

impl ElasticityTensor {
    /// S = C : E.
    #[allow(non_snake_case)]
    pub fn stress(&self, E: &Matrix3<f64>) -> Matrix3<f64> {
        stress_from_voigt(&(self.0 * strain_to_voigt(E)))
    }

    /// Ψ = ½ eᵀ C e.
    #[allow(non_snake_case)]
    pub fn energy_density(&self, E: &Matrix3<f64>) -> f64 {
        let e = strain_to_voigt(E);
        0.5 * e.dot(&(self.0 * e))
    }

    /// The Mandel form Ĉ = W⁻¹ C W⁻¹, W = diag(1, 1, 1, 1/√2, 1/√2, 1/√2):
    /// ½ eᵀ C e = ½ êᵀ Ĉ ê with the Mandel strain ê = W e. Rotations act on
    /// Ĉ orthogonally (Voigt's Bond matrix is not orthogonal).
    pub fn to_mandel(&self) -> Matrix6<f64> {
        let w = |i: usize| if i < 3 { 1.0 } else { std::f64::consts::SQRT_2 };
        Matrix6::from_fn(|i, j| self.0[(i, j)] * w(i) * w(j))
    }

    pub fn from_mandel(m: &Matrix6<f64>) -> Self {
        let w = |i: usize| if i < 3 { 1.0 } else { std::f64::consts::FRAC_1_SQRT_2 };
        ElasticityTensor(Matrix6::from_fn(|i, j| m[(i, j)] * w(i) * w(j)))
    }

    /// Eigenvalues of C as a map on symmetric strain tensors (its Mandel
    /// form), ascending: frame-independent, 3λ+2μ and 2μ (five times) for
    /// an isotropic material.
    pub fn eigenvalues(&self) -> [f64; 6] {
        let m = self.to_mandel();
        let mut ev: [f64; 6] = SymmetricEigen::new((m + m.transpose()) * 0.5).eigenvalues.into();
        ev.sort_by(f64::total_cmp);
        ev
    }

    /// The 6x6 rows as nested arrays (the JSON form of a result).
    pub fn to_rows(&self) -> [[f64; 6]; 6] {
        std::array::from_fn(|i| std::array::from_fn(|j| self.0[(i, j)]))
    }

    pub fn from_rows(rows: &[[f64; 6]; 6]) -> Self {
        ElasticityTensor(Matrix6::from_fn(|i, j| rows[i][j]))
    }
}

#[cfg(test)]
mod tests {
    use crate::material::IsotropicMaterial;

    use super::*;

    #[allow(non_snake_case)]
    #[test]
    fn isotropic_tensor_equals_closed_form() {
        let lame = IsotropicMaterial {
            youngs_modulus: 1e6,
            poisson_ratio: 0.4,
            density: 1000.0,
        }
        .lame();
        let C = lame.tensor();
        let E = Matrix3::new(0.1, 0.02, -0.03, 0.02, -0.2, 0.05, -0.03, 0.05, 0.3);
        let rel = (C.stress(&E) - lame.stress(&E)).norm() / lame.stress(&E).norm();
        assert!(rel < 1e-14, "{rel}");
        let rel = (C.energy_density(&E) - lame.energy_density(&E)).abs() / lame.energy_density(&E);
        assert!(rel < 1e-14, "{rel}");
        // Mandel eigenvalues of the isotropic tensor: 2μ five times, 3λ + 2μ once
        let ev = C.eigenvalues();
        let mut expected = [2.0 * lame.mu; 6];
        expected[5] = 3.0 * lame.lambda + 2.0 * lame.mu;
        expected.sort_by(f64::total_cmp);
        for (a, b) in ev.iter().zip(expected) {
            assert!((a - b).abs() < 1e-9 * b);
        }
        let back = ElasticityTensor::from_mandel(&C.to_mandel());
        assert!((back.0 - C.0).norm() < 1e-12 * C.0.norm());
    }
}
