//! Training data of the per-element fits: for every coarse element p and
//! deformation i, the design row a(e_pi) (coarse Green strain, linear in C)
//! (Mandel form) and the target b_pi = Σ_q (|T_q ∩ T_p| / |T_p|) Ψ_q(u_i), accumulated as
//! weighted normal equations H = Σ w a aᵀ, g = Σ w b a, s = Σ w b².

use nalgebra::{Matrix3, SMatrix, SVector};
use rayon::prelude::*;

use super::design::energy_row;
use crate::fem::{FemModel, element};
use crate::material::{StvkLaw, strain_to_voigt, strain_voigt_to_mandel};
use crate::mesh::ShapeGradients;
use crate::transfer::{OverlapTable, TransferMap};

/// One training field (a mode or a modal derivative, unscaled) and the
/// signed amplitudes α with weights at which it is used.
pub struct TrainingField<'a> {
    pub fine: &'a [f64],
    /// (α, weight) pairs; the weight already includes any normalisation.
    pub samples: Vec<(f64, f64)>,
}

/// Weighted normal equations of one coarse element.
#[derive(Clone, Debug)]
pub struct NormalEquations {
    pub h: SMatrix<f64, 21, 21>,
    pub g: SVector<f64, 21>,
    /// Σ w b².
    pub target_norm2: f64,
    pub samples: usize,
}

impl NormalEquations {
    fn zeros() -> Self {
        Self {
            h: SMatrix::zeros(),
            g: SVector::zeros(),
            target_norm2: 0.0,
            samples: 0,
        }
    }

    /// Σ w (a·c − b)² = cᵀHc − 2gᵀc + Σ w b².
    pub fn weighted_residual2(&self, c: &SVector<f64, 21>) -> f64 {
        ((c.transpose() * self.h * c)[0] - 2.0 * self.g.dot(c) + self.target_norm2).max(0.0)
    }
}

/// Green strain E(α) = α sym(H) + α² ½ HᵀH of the displacement α u with
/// gradient H, in Mandel form (the fit's unknowns are Ĉ).
fn mandel_strain_at(h: &Matrix3<f64>, alpha: f64) -> nalgebra::Vector6<f64> {
    let lin = (h + h.transpose()) * 0.5;
    let quad = h.transpose() * h * 0.5;
    strain_voigt_to_mandel(&strain_to_voigt(&(lin * alpha + quad * (alpha * alpha))))
}

/// One field seen by the coarse mesh: per coarse element, the energy-density
/// target of each sample and the displacement gradient of the transferred field.
struct FieldOnCoarse {
    targets: Vec<Vec<f64>>,
    gradients: Vec<Matrix3<f64>>,
}

/// Builds every coarse element's normal equations.
///
/// Per field (in parallel): the fine energy densities at each amplitude,
/// gathered onto the coarse elements through the overlap table; then per
/// coarse element (in parallel): rows from the transferred field's coarse
/// strain. Sums run in a fixed order, so results do not depend on threads.
/// `cancelled` is polled per field; `None` when it said stop.
pub fn normal_equations(
    fine: &FemModel,
    coarse_shape: &[ShapeGradients],
    coarse_tets: &[[usize; 4]],
    overlaps: &OverlapTable,
    transfer: &TransferMap,
    fields: &[TrainingField],
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Option<Vec<NormalEquations>> {
    let coarse_volume: Vec<f64> = coarse_shape.iter().map(|s| s.volume).collect();
    let per_field: Vec<FieldOnCoarse> = fields
        .par_iter()
        .map(|field| {
            if cancelled() {
                return None;
            }
            let ns = field.samples.len();
            // fine energy densities, ns per fine tet, flat
            let mut fine_energy = vec![0.0; fine.mesh.num_tets() * ns];
            for (q, energies) in fine_energy.chunks_mut(ns.max(1)).enumerate().take(fine.mesh.num_tets()) {
                let h =
                    element::displacement_gradient(&fine.shape[q], &element::gather(field.fine, &fine.mesh.tets[q]));
                let (lin, quad) = ((h + h.transpose()) * 0.5, h.transpose() * h * 0.5);
                let [c2, c3, c4] = energy_quartic(fine.law(q), &lin, &quad);
                for (e, &(alpha, _)) in energies.iter_mut().zip(&field.samples) {
                    *e = alpha * alpha * (c2 + alpha * (c3 + alpha * c4));
                }
            }
            let targets = (0..coarse_shape.len())
                .map(|p| {
                    let mut t = vec![0.0; ns];
                    for &(q, v) in overlaps.entries_of_coarse(p) {
                        let frac = v / coarse_volume[p];
                        t.iter_mut()
                            .zip(&fine_energy[q * ns..(q + 1) * ns])
                            .for_each(|(ti, e)| *ti += frac * e);
                    }
                    t
                })
                .collect();
            let coarse_u = transfer.apply(field.fine);
            let gradients = (0..coarse_shape.len())
                .map(|p| element::displacement_gradient(&coarse_shape[p], &element::gather(&coarse_u, &coarse_tets[p])))
                .collect();
            Some(FieldOnCoarse { targets, gradients })
        })
        .collect::<Option<_>>()?;
    let ne = (0..coarse_shape.len())
        .into_par_iter()
        .map(|p| {
            let mut ne = NormalEquations::zeros();
            for (field, on_coarse) in fields.iter().zip(&per_field) {
                for (s, &(alpha, w)) in field.samples.iter().enumerate() {
                    let a = energy_row(&mandel_strain_at(&on_coarse.gradients[p], alpha));
                    let b = on_coarse.targets[p][s];
                    ne.h += a * a.transpose() * w;
                    ne.g += a * (w * b);
                    ne.target_norm2 += w * b * b;
                    ne.samples += 1;
                }
            }
            ne
        })
        .collect();
    Some(ne)
}

/// Ψ(α lin + α² quad) = α² c₂ + α³ c₃ + α⁴ c₄ (S = C:E is linear and C
/// symmetric, so S(lin):quad = S(quad):lin): two stresses per fine tet and
/// field instead of one per sample.
fn energy_quartic(law: &StvkLaw, lin: &Matrix3<f64>, quad: &Matrix3<f64>) -> [f64; 3] {
    let (s_lin, s_quad) = (law.stress(lin), law.stress(quad));
    [
        0.5 * s_lin.component_mul(lin).sum(),
        s_lin.component_mul(quad).sum(),
        0.5 * s_quad.component_mul(quad).sum(),
    ]
}

/// Adds KMOD09's 21 bilinear energy equations ½ ê_kᵀ Ĉ ê_l = ½ B_kl (the
/// six harmonic fields of the element, `kharevych::harmonic_energies`) to an
/// element's normal equations, with a total weight of `relative` times the
/// modal samples' Σ w b² (so the balance does not depend on units or on the
/// number of modal samples). They pin every strain direction to the linear
/// response of the fine material, where the modes may not excite it.
pub fn add_harmonic_rows(
    ne: &mut NormalEquations,
    coarse_strains: &nalgebra::Matrix6<f64>,
    energies: &nalgebra::Matrix6<f64>,
    relative: f64,
) {
    let e: Vec<nalgebra::Vector6<f64>> = (0..6)
        .map(|k| strain_voigt_to_mandel(&coarse_strains.column(k).into_owned()))
        .collect();
    // (row, target, multiplicity): Σ_kl over all 36 pairs is the Frobenius
    // norm ‖E_cᵀ Ĉ E_c − B‖², invariant when the fields mix orthogonally
    let mut rows = Vec::with_capacity(21);
    for k in 0..6 {
        for l in k..6 {
            let t = (e[k] * e[l].transpose() + e[l] * e[k].transpose()) * 0.25;
            let m = if k == l { 1.0 } else { 2.0 };
            rows.push((super::solve::vector_from_tensor(&t), 0.5 * energies[(k, l)], m));
        }
    }
    let own: f64 = rows.iter().map(|(_, b, m)| m * b * b).sum();
    if !(own > 0.0 && own.is_finite()) {
        return;
    }
    let w = if ne.target_norm2 > 0.0 {
        relative * ne.target_norm2 / own
    } else {
        1.0 / own
    };
    for (a, b, m) in rows {
        let w = w * m;
        ne.h += a * a.transpose() * w;
        ne.g += a * (w * b);
        ne.target_norm2 += w * b * b;
        ne.samples += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{ElasticityTensor, IsotropicMaterial};
    use nalgebra::Matrix6;

    #[test]
    fn the_energy_quartic_equals_the_energy_density_at_every_amplitude() {
        let h = Matrix3::new(0.3, -0.2, 0.05, 0.1, -0.4, 0.25, -0.15, 0.2, 0.35);
        let (lin, quad) = ((h + h.transpose()) * 0.5, h.transpose() * h * 0.5);
        let iso = IsotropicMaterial {
            youngs_modulus: 2e6,
            poisson_ratio: 0.45,
            density: 1000.0,
        };
        let a = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 + if i == j { 20.0 } else { 0.0 });
        let aniso = ElasticityTensor::from_mandel(&(a * a.transpose() * 1e4));
        for law in [StvkLaw::Isotropic(iso.lame()), StvkLaw::Anisotropic(aniso)] {
            let [c2, c3, c4] = energy_quartic(&law, &lin, &quad);
            for alpha in [-1.0, -0.3, 0.01, 0.1, 0.3, 1.0] {
                let direct = law.energy_density(&(lin * alpha + quad * (alpha * alpha)));
                let quartic = alpha * alpha * (c2 + alpha * (c3 + alpha * c4));
                assert!(
                    (quartic - direct).abs() <= 1e-12 * direct.abs().max(1.0),
                    "α = {alpha}: quartic {quartic} vs energy density {direct}"
                );
            }
        }
    }
}
