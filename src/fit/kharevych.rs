//! The KMOD09 baseline (Kharevych et al. 2009, as DESIGN.md states it):
//! six harmonic displacements of the free fine body under the six unit
//! stress tractions t = σ⁽ᵏ⁾ n, and per coarse element the tensor that
//! matches all 21 bilinear energies exactly: C = E_c⁻ᵀ B E_c⁻¹, with E_c the
//! coarse (small) strains of the six fields as columns and
//! B_kl = Σ_q (|T_q ∩ T_p| / |T_p|) ε_qᵏᵀ C_q ε_qˡ.

use nalgebra::{Matrix3, Matrix6, Vector6};

use crate::fem::{BlockSolve, FemModel, element};
use crate::linalg::norm;
use crate::material::{ElasticityTensor, strain_to_voigt, stress_from_voigt};
use crate::mesh::{ShapeGradients, TetMesh};
use crate::modal::{FreeBody, ModalError, Stall, Stiffness, solve_projected_block};
use crate::transfer::{OverlapTable, TransferMap};

/// Condition number of E_c above which the exact matching is refused for an
/// element (it falls back to the average, with a warning).
const MAX_STRAIN_CONDITION: f64 = 1e10;

/// Largest relative residual of a harmonic solve that is accepted. The
/// fields feed a fit (their energies, to about this relative accuracy), not
/// a solution; at stiffness contrast 3e4 the projected CG stalls on
/// roundoff at 2.7e-5 (bar-swing's layers), and refusing the fields there
/// left the fit the Voigt average as its prior: freq_err 5.1 % mean / 12 %
/// max, against 1.1 % / 2.6 % with the fields at 1e-4 (`homogenizer fidelity
/// --no-statics --scenes contrast-30000`, measured 2026-12-18).
const HARMONIC_RESIDUAL: f64 = 1e-4;

/// ... or, up to `HARMONIC_RESIDUAL_CAP`, largest accepted normwise
/// backward error ‖Ku − b‖ / (‖K‖ ‖u‖ + ‖b‖): u then solves exactly a system
/// within this relative distance of K. At contrast 3e4 with ν = 0.499 the
/// CG's preconditioner (K + |σ|M, σ at 1e-6 of the eigenvalue scale) is
/// poor for the soft layers' modes, whose eigenvalues sit below |σ|, and
/// after its 500 iterations one field's residual is 5e-4 (8x8x34; 2e-3 and
/// 6e-3 for two at 6x6x26) at a backward error of 2e-11 to 6e-11. Refused,
/// those fields left the fit the Voigt average as its prior: bar-swing's
/// layers at that contrast and ν read freq_err 18 % mean / 38 % max, and
/// kharevych failed; accepted, 0.96 / 1.9 % (`homogenizer fidelity
/// --no-statics --scenes contrast-30000/poisson=0.499`, 2026-12-23). With
/// the supported preconditioner (`crate::modal::HarmonicPreconditioner`)
/// those fields end at 8e-10 to 3e-8 in 11 to 12 iterations; the rule
/// stays for the bodies it does not help (and the shifted one).
const HARMONIC_BACKWARD_ERROR: f64 = 1e-10;

/// A residual above this is refused whatever its backward error (a field
/// off by more than a percent is not one to fit to).
const HARMONIC_RESIDUAL_CAP: f64 = 1e-2;

/// When a harmonic solve stops short of the CG's 1e-11: with the
/// supported preconditioner (`crate::modal::HarmonicPreconditioner`) one
/// iteration reaches the roundoff floor, which sits above 1e-11 at a high
/// contrast (1e-11 to 3e-8 on bar-swing's layers at 1e3 and 3e4); without
/// the stop those fields ran all 500 iterations, with it 11 to 12. Only at
/// 1e-6, far below
/// [`HARMONIC_RESIDUAL`], so no field the CG would have made acceptable
/// is refused.
const HARMONIC_STALL: Stall = Stall {
    window: 10,
    below: 1e-6,
};

/// The six harmonic displacements (full fine DOF vectors), rigid motions
/// removed. The body is solved free (KMOD09 homogenises the material, not
/// the boundary conditions of a scene). `cancelled` is polled as in the
/// modal stage (`ModalError::Cancelled`).
pub fn harmonic_displacements(fine: &FemModel, cancelled: &dyn Fn() -> bool) -> Result<Vec<Vec<f64>>, ModalError> {
    // the projected CG's preconditioner is (K + τ M_CC)⁻¹, C a statically
    // determinate support (`FreeBody::factored`)
    let (free, factor) = FreeBody::factored(fine, cancelled)?;
    harmonic_displacements_with(&fine.mesh, &free, &factor, cancelled)
}

/// [`harmonic_displacements`] on the free body `free` of `mesh` with
/// `factor`, a factorisation of a regularised K of it (K + τ M_CC with C
/// a statically determinate support or the clamp of the shared factor:
/// `crate::modal::shared_factor`; or K + |σ|M) as the projected CG's
/// preconditioner.
pub fn harmonic_displacements_with(
    mesh: &TetMesh,
    free: &FreeBody,
    factor: &dyn BlockSolve,
    cancelled: &dyn Fn() -> bool,
) -> Result<Vec<Vec<f64>>, ModalError> {
    let faces = mesh.boundary_faces();
    let load = |k: usize| {
        // Mandel-orthonormal unit stresses (shear 1/√2): a rotation of
        // the problem then mixes the six fields orthogonally, so a least
        // -squares use of their energies stays frame independent
        let unit = if k < 3 { 1.0 } else { std::f64::consts::FRAC_1_SQRT_2 };
        let sigma: Matrix3<f64> = stress_from_voigt(&Vector6::ith(k, unit));
        let mut f = vec![0.0; mesh.num_dofs()];
        for (tri, area_normal) in &faces {
            let t = sigma * area_normal / 3.0;
            for &v in tri {
                for i in 0..3 {
                    f[3 * v + i] += t[i];
                }
            }
        }
        // free DOFs only: unreferenced vertices are held by `FineSystem`
        free.dofs.restrict(&f)
    };
    // the six side by side: one block solve of the preconditioner per CG
    // iteration instead of six (a fine factor's solve streams the factor
    // once for every column it carries)
    let solutions = solve_projected_block(
        &free.stiffness,
        free.rigid_mass(),
        factor,
        &free.rigid,
        (0..6).map(load).collect(),
        Some(HARMONIC_STALL),
        cancelled,
    )?;
    solutions
        .into_iter()
        .enumerate()
        .map(|(k, (u, residual))| {
            // the load again only where it is needed (not kept beside the
            // six fields' CG)
            let backward = if residual <= HARMONIC_RESIDUAL {
                0.0
            } else {
                backward_error(&free.stiffness, &u, &load(k))
            };
            let accepted = residual <= HARMONIC_RESIDUAL
                || (residual <= HARMONIC_RESIDUAL_CAP && backward <= HARMONIC_BACKWARD_ERROR);
            if !accepted {
                return Err(ModalError::NotConverged {
                    stage: "kharevych harmonic displacements",
                    residuals: vec![residual],
                });
            }
            Ok(free.dofs.extend(&u))
        })
        .collect()
}

/// ‖Ku − b‖ / (‖K‖ ‖u‖ + ‖b‖), with ‖K‖ from below (the Rayleigh quotient
/// of a few power iterations from a fixed start): an estimate that errs on
/// the large side.
fn backward_error<S: Stiffness + ?Sized>(k: &S, u: &[f64], b: &[f64]) -> f64 {
    let n = u.len();
    let mut x: Vec<f64> = (0..n).map(|i| 1.0 + ((i * 7919) % 101) as f64 / 101.0).collect();
    let mut kx = vec![0.0; n];
    let mut k_norm: f64 = 0.0;
    for _ in 0..POWER_ITERATIONS {
        let xn = norm(&x);
        if !(xn > 0.0) {
            break;
        }
        k.apply(&x, &mut kx);
        k_norm = k_norm.max(norm(&kx) / xn);
        std::mem::swap(&mut x, &mut kx);
    }
    k.apply(u, &mut kx);
    let r = kx.iter().zip(b).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    r / (k_norm * norm(u) + norm(b))
}

/// Power iterations of [`backward_error`]'s ‖K‖: the Rayleigh quotients of
/// a stiffness matrix reach a few tens of percent of its norm in a handful.
const POWER_ITERATIONS: usize = 8;

/// Small strain sym(∇u) of a tet, engineering Voigt.
fn small_strain(sg: &ShapeGradients, u: &[nalgebra::Vector3<f64>; 4]) -> Vector6<f64> {
    let h = element::displacement_gradient(sg, u);
    strain_to_voigt(&((h + h.transpose()) * 0.5))
}

/// Per coarse element, KMOD09's data: the coarse small strains of the six
/// harmonic fields as columns (E_c, engineering Voigt) and the fine
/// bilinear energies B_kl = Σ_q (|T_q ∩ T_p| / |T_p|) ε_qᵏᵀ C_q ε_qˡ.
pub fn harmonic_energies(
    fine: &FemModel,
    coarse_shape: &[ShapeGradients],
    coarse_tets: &[[usize; 4]],
    overlaps: &OverlapTable,
    transfer: &TransferMap,
    harmonic: &[Vec<f64>],
) -> Vec<(Matrix6<f64>, Matrix6<f64>)> {
    let fine_strains: Vec<Vec<Vector6<f64>>> = harmonic
        .iter()
        .map(|u| {
            (0..fine.mesh.num_tets())
                .map(|q| small_strain(&fine.shape[q], &element::gather(u, &fine.mesh.tets[q])))
                .collect()
        })
        .collect();
    let coarse_u: Vec<Vec<f64>> = harmonic.iter().map(|u| transfer.apply(u)).collect();
    let tensors: Vec<Matrix6<f64>> = fine.laws().map(|l| l.tensor().0).collect();
    (0..coarse_shape.len())
        .map(|p| {
            let ec = Matrix6::from_fn(|i, k| {
                small_strain(&coarse_shape[p], &element::gather(&coarse_u[k], &coarse_tets[p]))[i]
            });
            let mut b = Matrix6::zeros();
            for &(q, v) in overlaps.entries_of_coarse(p) {
                let frac = v / coarse_shape[p].volume;
                let eq = Matrix6::from_fn(|i, k| fine_strains[k][q][i]);
                b += eq.transpose() * tensors[q] * eq * frac;
            }
            (ec, b)
        })
        .collect()
}

/// The exactly matched tensor of every coarse element, or the reason it
/// could not be formed (ill-conditioned coarse strains).
pub fn kharevych_tensors(
    fine: &FemModel,
    coarse_shape: &[ShapeGradients],
    coarse_tets: &[[usize; 4]],
    overlaps: &OverlapTable,
    transfer: &TransferMap,
    harmonic: &[Vec<f64>],
) -> Vec<Result<ElasticityTensor, String>> {
    matched_tensors(&harmonic_energies(
        fine,
        coarse_shape,
        coarse_tets,
        overlaps,
        transfer,
        harmonic,
    ))
}

/// C = E_c⁻ᵀ B E_c⁻¹ of each element's KMOD09 data.
pub fn matched_tensors(energies: &[(Matrix6<f64>, Matrix6<f64>)]) -> Vec<Result<ElasticityTensor, String>> {
    energies
        .iter()
        .map(|&(ec, b)| {
            let svd = ec.svd(false, false);
            let (smax, smin) = (svd.singular_values.max(), svd.singular_values.min());
            if !(smin > 0.0 && smax / smin <= MAX_STRAIN_CONDITION) {
                return Err(format!(
                    "coarse strains of the six harmonic fields are singular (condition {:e})",
                    smax / smin
                ));
            }
            let inv = ec.try_inverse().ok_or("coarse strain matrix is singular")?;
            let c = inv.transpose() * b * inv;
            Ok(ElasticityTensor((c + c.transpose()) * 0.5))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// diag(d) as a stiffness.
    struct Diagonal(Vec<f64>);

    impl Stiffness for Diagonal {
        fn apply(&self, x: &[f64], y: &mut [f64]) {
            y.iter_mut()
                .zip(x.iter().zip(&self.0))
                .for_each(|(y, (x, d))| *y = x * d);
        }
    }

    #[test]
    fn backward_error_is_roundoff_for_the_solution_and_bounds_a_perturbed_one() {
        // eigenvalues 1e-8 .. 1 (a soft body beside a stiff one)
        let d: Vec<f64> = (0..200).map(|i| 10f64.powf(-8.0 + 8.0 * i as f64 / 199.0)).collect();
        let k = Diagonal(d.clone());
        let b: Vec<f64> = (0..200).map(|i| 1.0 + (i % 7) as f64).collect();
        let u: Vec<f64> = b.iter().zip(&d).map(|(b, d)| b / d).collect();
        assert!(backward_error(&k, &u, &b) < 1e-15);
        // an error of 1e-3 relative in the stiffest unknown's component only
        // (the solution's norm is the soft unknowns'): the residual is 1e-3
        // of that entry's b, the backward error far smaller, and the
        // estimate at least the true value (the norm of K from below)
        let mut v = u.clone();
        v[199] *= 1.001;
        let r = 1e-3 * b[199];
        let truth = r / (1.0 * norm(&v) + norm(&b));
        let got = backward_error(&k, &v, &b);
        assert!(got >= truth * (1.0 - 1e-12), "{got:e} < {truth:e}");
        assert!(got <= 2.0 * truth, "{got:e} > 2 x {truth:e}");
    }
}
