//! How far each coarse tensor sits from the Hill bounds of the material it
//! covers, and from the SPD floor: reported per run, so a tensor that left
//! the physics is visible (the global correction may leave the bounds on
//! purpose: a linear coarse tet is too stiff in bending, and the coarse
//! tensor has to be softer than the material's Reuss bound to compensate).

use nalgebra::{Matrix6, SymmetricEigen};
use serde::{Deserialize, Serialize};

use super::homogenize::CoarseElement;
use super::prior::relative_eigen;
use crate::fem::FemModel;
use crate::material::ElasticityTensor;
use crate::transfer::OverlapTable;

/// A tensor whose largest eigenvalue exceeds the stiffest overlapping fine
/// material's by more than this factor gets a warning.
pub const STIFFNESS_WARNING_FACTOR: f64 = 10.0;

/// An eigenvalue within this factor of the floor counts as on the floor.
const ON_FLOOR: f64 = 1.01;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TensorBounds {
    /// Share of (solid) elements with an eigenvalue on the `spd` floor.
    pub on_spd_floor: f64,
    /// λ_max(V^-½ C V^-½) with V the Voigt (volume-average) tensor: > 1
    /// where C is stiffer than the Voigt bound in some direction. Median and
    /// max over elements, and the share above 1.
    pub above_voigt_median: f64,
    pub above_voigt_max: f64,
    pub above_voigt_share: f64,
    /// λ_min(R^-½ C R^-½) with R the Reuss (harmonic-mean) tensor: < 1
    /// where C is softer than the Reuss bound in some direction.
    pub below_reuss_median: f64,
    pub below_reuss_min: f64,
    pub below_reuss_share: f64,
    /// Elements stiffer than `STIFFNESS_WARNING_FACTOR` x their stiffest
    /// overlapping material (largest eigenvalue).
    pub overly_stiff: usize,
}

fn relative_eigenvalues(c: &Matrix6<f64>, reference: &Matrix6<f64>) -> Option<nalgebra::Vector6<f64>> {
    relative_eigen(c, reference).map(|r| r.eigen.eigenvalues)
}

/// The bounds of every element that covers material (void elements are
/// skipped), in the Mandel form (frame-independent).
pub fn tensor_bounds(
    fine: &FemModel,
    coarse_volumes: &[f64],
    overlaps: &OverlapTable,
    elements: &[CoarseElement],
) -> (TensorBounds, Vec<usize>) {
    let mandel: Vec<Matrix6<f64>> = fine.laws().map(|l| l.tensor().to_mandel()).collect();
    let compliance: Vec<Option<Matrix6<f64>>> = mandel.iter().map(|c| c.try_inverse()).collect();
    let stiffest: Vec<f64> = mandel
        .iter()
        .map(|c| SymmetricEigen::new(*c).eigenvalues.max())
        .collect();
    let (mut voigt_ratio, mut reuss_ratio) = (Vec::new(), Vec::new());
    let (mut on_floor, mut solid) = (0usize, 0usize);
    let mut overly_stiff = Vec::new();
    for (p, e) in elements.iter().enumerate() {
        let entries = overlaps.entries_of_coarse(p);
        let covered: f64 = entries.iter().map(|&(_, v)| v).sum::<f64>() / coarse_volumes[p];
        if entries.is_empty() || covered < 1e-9 {
            continue;
        }
        solid += 1;
        let c = ElasticityTensor::from_rows(&e.elasticity).to_mandel();
        let mut voigt = Matrix6::zeros();
        let mut reuss_inv = Matrix6::zeros();
        let mut top: f64 = 0.0;
        for &(q, v) in entries {
            let f = v / coarse_volumes[p];
            voigt += mandel[q] * f;
            if let Some(s) = compliance[q] {
                reuss_inv += s * (v / (covered * coarse_volumes[p]));
            }
            top = top.max(stiffest[q]);
        }
        if let Some(r) = relative_eigenvalues(&c, &voigt) {
            voigt_ratio.push(r.max());
        }
        if let Some(reuss) = reuss_inv.try_inverse()
            && let Some(r) = relative_eigenvalues(&c, &(reuss * covered))
        {
            reuss_ratio.push(r.min());
        }
        let ev = SymmetricEigen::new((c + c.transpose()) * 0.5).eigenvalues;
        if e.fit.eigenvalue_floor > 0.0 && ev.min() <= ON_FLOOR * e.fit.eigenvalue_floor {
            on_floor += 1;
        }
        if ev.max() > STIFFNESS_WARNING_FACTOR * top {
            overly_stiff.push(p);
        }
    }
    let share = |v: &[f64], f: &dyn Fn(f64) -> bool| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().filter(|&&x| f(x)).count() as f64 / v.len() as f64
        }
    };
    let mut bounds = TensorBounds {
        on_spd_floor: if solid > 0 { on_floor as f64 / solid as f64 } else { 0.0 },
        above_voigt_max: voigt_ratio.iter().copied().fold(0.0, f64::max),
        above_voigt_share: share(&voigt_ratio, &|x| x > 1.0 + 1e-9),
        below_reuss_min: reuss_ratio.iter().copied().fold(f64::INFINITY, f64::min),
        below_reuss_share: share(&reuss_ratio, &|x| x < 1.0 - 1e-9),
        overly_stiff: overly_stiff.len(),
        ..TensorBounds::default()
    };
    if !bounds.below_reuss_min.is_finite() {
        bounds.below_reuss_min = 0.0;
    }
    bounds.above_voigt_median = crate::mesh::median(&mut voigt_ratio).unwrap_or(0.0);
    bounds.below_reuss_median = crate::mesh::median(&mut reuss_ratio).unwrap_or(0.0);
    (bounds, overly_stiff)
}
