use nalgebra::{Matrix3, Matrix6};
use serde::{Deserialize, Serialize};

use super::ElasticityTensor;

/// An isotropic StVK material as a job gives it (SI units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IsotropicMaterial {
    /// Young's modulus E in Pa, > 0.
    pub youngs_modulus: f64,
    /// Poisson ratio ν in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Density ρ in kg/m³, > 0.
    pub density: f64,
}

impl IsotropicMaterial {
    /// λ = Eν/((1+ν)(1−2ν)), μ = E/(2(1+ν)).
    pub fn lame(&self) -> Lame {
        let (e, nu) = (self.youngs_modulus, self.poisson_ratio);
        Lame {
            lambda: e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
            mu: e / (2.0 * (1.0 + nu)),
        }
    }
}

/// Lamé parameters of isotropic StVK: Ψ = μ E:E + (λ/2)(tr E)².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lame {
    pub lambda: f64,
    pub mu: f64,
}

impl Lame {
    /// S = λ tr(E) I + 2μ E.
    #[allow(non_snake_case)]
    pub fn stress(&self, E: &Matrix3<f64>) -> Matrix3<f64> {
        Matrix3::identity() * (self.lambda * E.trace()) + E * (2.0 * self.mu)
    }

    /// Ψ = μ E:E + (λ/2)(tr E)².
    #[allow(non_snake_case)]
    pub fn energy_density(&self, E: &Matrix3<f64>) -> f64 {
        self.mu * E.norm_squared() + 0.5 * self.lambda * E.trace().powi(2)
    }

    /// Smallest eigenvalue of the tensor (Mandel form, see
    /// `ElasticityTensor::eigenvalues`): min(2μ, 3λ + 2μ).
    pub fn min_eigenvalue(&self) -> f64 {
        (2.0 * self.mu).min(3.0 * self.lambda + 2.0 * self.mu)
    }

    /// The isotropic 6x6 Voigt tensor: λ + 2μ on the normal diagonal, λ off
    /// it, μ on the shear diagonal (engineering shear).
    pub fn tensor(&self) -> ElasticityTensor {
        let (l, m) = (self.lambda, self.mu);
        let mut c = Matrix6::zeros();
        for i in 0..3 {
            for j in 0..3 {
                c[(i, j)] = if i == j { l + 2.0 * m } else { l };
            }
            c[(i + 3, i + 3)] = m;
        }
        ElasticityTensor(c)
    }
}
