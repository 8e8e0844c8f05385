//! The harmonic (KMOD09) tensor as the local fits' prior, held within the
//! Voigt (volume-average) bound: the exact effective tensor never exceeds
//! it, but an element's harmonic tensor can (partly empty elements, where
//! the harmonic fields' coarse strains are extrapolated; ill-conditioned
//! ones at high contrast).

use nalgebra::{Matrix6, SymmetricEigen};

use crate::material::ElasticityTensor;

/// Harmonic tensors may exceed the Voigt average by at most this factor
/// (in every direction) to serve as a prior.
pub const HARMONIC_PRIOR_BOUND: f64 = 2.0;

/// The eigen-decomposition of A^-½ C A^-½ (Mandel, both symmetrised) with
/// A^½ and A's smallest eigenvalue: C measured in the metric of a reference
/// tensor A (Voigt or Reuss; `super::bounds` reports with it too). None
/// where A is not SPD.
pub(super) struct RelativeEigen {
    pub root: Matrix6<f64>,
    pub eigen: SymmetricEigen<f64, nalgebra::U6>,
    pub reference_min: f64,
}

pub(super) fn relative_eigen(c: &Matrix6<f64>, reference: &Matrix6<f64>) -> Option<RelativeEigen> {
    let e = SymmetricEigen::new((reference + reference.transpose()) * 0.5);
    let reference_min = e.eigenvalues.min();
    if reference_min <= 0.0 {
        return None;
    }
    let scaled =
        |f: fn(f64) -> f64| e.eigenvectors * Matrix6::from_diagonal(&e.eigenvalues.map(f)) * e.eigenvectors.transpose();
    let (root, inv_root) = (scaled(f64::sqrt), scaled(|l| 1.0 / l.sqrt()));
    let r = inv_root * ((c + c.transpose()) * 0.5) * inv_root;
    let eigen = SymmetricEigen::new((r + r.transpose()) * 0.5);
    Some(RelativeEigen {
        root,
        eigen,
        reference_min,
    })
}

/// C with the eigenvalues of A^-½ C A^-½ (Mandel) clipped into
/// [floor/λmin(A), HARMONIC_PRIOR_BOUND]: the harmonic tensor's soft
/// directions kept, its stiff ones bounded by the Voigt average.
pub(super) fn clipped_to_voigt(
    c: &ElasticityTensor,
    average: &ElasticityTensor,
    floor: f64,
) -> Option<ElasticityTensor> {
    let RelativeEigen {
        root,
        eigen: r,
        reference_min,
    } = relative_eigen(&c.to_mandel(), &average.to_mandel())?;
    if !r.eigenvalues.iter().all(|l| l.is_finite()) {
        return None;
    }
    let lo = 2.0 * floor / reference_min;
    // just inside the bound, so the clipped tensor passes `within_voigt`
    let clipped = r.eigenvalues.map(|l| l.clamp(lo, HARMONIC_PRIOR_BOUND * (1.0 - 1e-9)));
    let out = root * r.eigenvectors * Matrix6::from_diagonal(&clipped) * r.eigenvectors.transpose() * root;
    Some(ElasticityTensor::from_mandel(&((out + out.transpose()) * 0.5)))
}

/// All eigenvalues of A^-½ C A^-½ (Mandel) in [floor/λmax(A), bound] and C's
/// smallest eigenvalue above `floor`.
pub(super) fn within_voigt(c: &ElasticityTensor, average: &ElasticityTensor, floor: f64) -> bool {
    let Some(rel) = relative_eigen(&c.to_mandel(), &average.to_mandel()) else {
        return false;
    };
    let rel = rel.eigen.eigenvalues;
    let own = c.eigenvalues();
    rel.iter().all(|l| l.is_finite()) && rel.max() <= HARMONIC_PRIOR_BOUND && own[0] > floor
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::IsotropicMaterial;

    fn tensor(e: f64, nu: f64) -> ElasticityTensor {
        IsotropicMaterial {
            youngs_modulus: e,
            poisson_ratio: nu,
            density: 1000.0,
        }
        .lame()
        .tensor()
    }

    fn relative(c: &ElasticityTensor, a: &ElasticityTensor) -> Vec<f64> {
        let e = SymmetricEigen::new(a.to_mandel());
        let w = e.eigenvectors
            * Matrix6::from_diagonal(&e.eigenvalues.map(|l| 1.0 / l.sqrt()))
            * e.eigenvectors.transpose();
        let r = w * c.to_mandel() * w;
        SymmetricEigen::new((r + r.transpose()) * 0.5)
            .eigenvalues
            .iter()
            .copied()
            .collect()
    }

    #[test]
    fn a_tensor_within_the_bound_is_kept_and_one_beyond_it_clipped_in_its_stiff_directions_only() {
        let average = tensor(1e6, 0.3);
        let floor = 1e-6 * 1e6;
        // within: unchanged to roundoff
        let soft = tensor(0.5e6, 0.3);
        assert!(within_voigt(&soft, &average, floor));
        let kept = clipped_to_voigt(&soft, &average, floor).expect("clipped");
        assert!((kept.to_mandel() - soft.to_mandel()).norm() <= 1e-9 * soft.to_mandel().norm());
        // 10x stiffer in the bulk, half as stiff in shear: the bulk
        // direction comes down to the bound, the shear stays
        let mut m = average.to_mandel();
        let bulk = nalgebra::Vector6::new(1.0, 1.0, 1.0, 0.0, 0.0, 0.0) / 3f64.sqrt();
        let volumetric = bulk * bulk.transpose();
        let deviatoric = Matrix6::identity() - volumetric;
        m = volumetric * m * volumetric * 10.0 + deviatoric * m * deviatoric * 0.5;
        let c = ElasticityTensor::from_mandel(&m);
        assert!(!within_voigt(&c, &average, floor));
        let clipped = clipped_to_voigt(&c, &average, floor).expect("clipped");
        let rel = relative(&clipped, &average);
        assert!(rel.iter().all(|&l| l <= HARMONIC_PRIOR_BOUND * (1.0 + 1e-9)), "{rel:?}");
        assert!(rel.iter().any(|&l| (l - HARMONIC_PRIOR_BOUND).abs() < 1e-6), "{rel:?}");
        assert!(rel.iter().filter(|&&l| (l - 0.5).abs() < 1e-9).count() == 5, "{rel:?}");
        assert!(within_voigt(&clipped, &average, floor));
    }
}
