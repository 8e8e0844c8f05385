//! Volume averages over the fine material inside each coarse element: the
//! `average` baseline, the prior of the fits, the mass-conserving density.

use nalgebra::Matrix6;

use crate::fem::FemModel;
use crate::material::ElasticityTensor;
use crate::transfer::OverlapTable;

/// Relative floor of `spd`: C ⪰ ε I with ε = this × (covered fraction) × the
/// smallest eigenvalue among the fine tensors overlapping the element. The
/// exact effective tensor is never softer than its softest constituent
/// (Reuss bound), so the floor only removes unphysical directions, and it
/// scales with the material (E) and not with lengths.
pub const SPD_FLOOR_RELATIVE: f64 = 1e-2;

/// Fraction of a coarse element's volume below which it counts as void.
pub const VOID_FRACTION: f64 = 1e-9;

/// Averages of one coarse element.
#[derive(Clone, Debug)]
pub struct ElementAverage {
    /// Σ_q |T_q ∩ T_p| C_q / |T_p| (void counts as zero stiffness).
    pub tensor: ElasticityTensor,
    /// Σ_q |T_q ∩ T_p| ρ_q / |T_p|: total mass is conserved.
    pub density: f64,
    /// Σ_q |T_q ∩ T_p| / |T_p|.
    pub covered: f64,
    /// Smallest eigenvalue among the overlapping fine tensors.
    pub softest: f64,
}

impl ElementAverage {
    pub fn is_void(&self) -> bool {
        self.covered <= VOID_FRACTION
    }

    pub fn spd_floor(&self) -> f64 {
        SPD_FLOOR_RELATIVE * self.covered * self.softest
    }
}

pub fn element_averages(fine: &FemModel, coarse_volumes: &[f64], overlaps: &OverlapTable) -> Vec<ElementAverage> {
    let tensors: Vec<Matrix6<f64>> = fine.laws().map(|l| l.tensor().0).collect();
    let softest: Vec<f64> = fine.laws().map(|l| l.min_eigenvalue()).collect();
    coarse_volumes
        .iter()
        .enumerate()
        .map(|(p, &vol)| {
            let mut c = Matrix6::zeros();
            let (mut mass, mut covered, mut soft) = (0.0, 0.0, f64::INFINITY);
            for &(q, v) in overlaps.entries_of_coarse(p) {
                c += tensors[q] * v;
                mass += fine.densities[q] * v;
                covered += v;
                soft = soft.min(softest[q]);
            }
            ElementAverage {
                tensor: ElasticityTensor(c / vol),
                density: mass / vol,
                covered: covered / vol,
                softest: if soft.is_finite() { soft } else { 0.0 },
            }
        })
        .collect()
}
