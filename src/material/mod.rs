//! Constitutive models: isotropic StVK (fine elements) and anisotropic StVK
//! with a full 6x6 Voigt tensor (coarse elements), conventions of DESIGN.md.
//!
//! Both are S = C : E with the Green strain E = ½(FᵀF − I) and energy density
//! Ψ = ½ eᵀ C e, where e is E in Voigt order [xx, yy, zz, yz, xz, xy] with
//! engineering shear (e₃ = 2E₂₃, ...).

mod anisotropic;
mod isotropic;
mod voigt;

pub use anisotropic::ElasticityTensor;
pub use isotropic::{IsotropicMaterial, Lame};
pub use voigt::{
    VOIGT_PAIRS, bond_matrix, strain_to_voigt, strain_voigt_to_mandel, stress_from_voigt, stress_to_voigt,
};

use nalgebra::Matrix3;

/// The elastic law of one element. Isotropic elements keep (λ, μ) so that the
/// fine-mesh kernels can use the cheap closed forms.
// Unboxed on purpose: laws are read in the assembly's inner loop and an
// isotropic element only touches the first cache line.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StvkLaw {
    Isotropic(Lame),
    Anisotropic(ElasticityTensor),
}

impl StvkLaw {
    /// Second Piola–Kirchhoff stress S = C : E.
    #[allow(non_snake_case)]
    pub fn stress(&self, E: &Matrix3<f64>) -> Matrix3<f64> {
        match self {
            StvkLaw::Isotropic(l) => l.stress(E),
            StvkLaw::Anisotropic(c) => c.stress(E),
        }
    }

    /// Energy density Ψ(E) = ½ S : E.
    #[allow(non_snake_case)]
    pub fn energy_density(&self, E: &Matrix3<f64>) -> f64 {
        0.5 * self.stress(E).component_mul(E).sum()
    }

    /// Smallest eigenvalue of the tensor (Mandel form).
    pub fn min_eigenvalue(&self) -> f64 {
        match self {
            StvkLaw::Isotropic(l) => l.min_eigenvalue(),
            StvkLaw::Anisotropic(c) => c.eigenvalues()[0],
        }
    }

    /// dS/dE as a 6x6 Voigt matrix acting on engineering strain.
    pub fn tensor(&self) -> ElasticityTensor {
        match self {
            StvkLaw::Isotropic(l) => l.tensor(),
            StvkLaw::Anisotropic(c) => *c,
        }
    }
}
