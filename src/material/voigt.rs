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
    Vector6::new(
        s[(0, 0)],
        s[(1, 1)],
        s[(2, 2)],
        s[(1, 2)],
        s[(0, 2)],
        s[(0, 1)],
    )
}

/// Voigt stress vector -> symmetric tensor.
pub fn stress_from_voigt(s: &Vector6<f64>) -> Matrix3<f64> {
    Matrix3::new(s[0], s[5], s[4], s[5], s[1], s[3], s[4], s[3], s[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn engineering_shear_makes_the_double_contraction_a_dot_product() {
        let e = Matrix3::new(0.1, 0.2, 0.3, 0.2, 0.5, 0.7, 0.3, 0.7, 1.1);
        let s = Matrix3::new(2.0, -1.0, 0.5, -1.0, 3.0, 0.25, 0.5, 0.25, -4.0);
        let contraction = s.component_mul(&e).sum();
        assert!((stress_to_voigt(&s).dot(&strain_to_voigt(&e)) - contraction).abs() < 1e-14);
        assert_eq!(stress_from_voigt(&stress_to_voigt(&s)), s);
    }
}
