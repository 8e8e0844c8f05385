//! The KMOD09 baseline (Kharevych et al. 2009, as DESIGN.md states it):
//! six harmonic displacements of the free fine body under the six unit
//! stress tractions t = σ⁽ᵏ⁾ n, and per coarse element the tensor that
//! matches all 21 bilinear energies exactly: C = E_c⁻ᵀ B E_c⁻¹, with E_c the
//! coarse (small) strains of the six fields as columns and
//! B_kl = Σ_q (|T_q ∩ T_p| / |T_p|) ε_qᵏᵀ C_q ε_qˡ.

use nalgebra::{Matrix3, Matrix6, Vector6};

use crate::fem::{FemModel, SparseCholesky, element};
use crate::material::{ElasticityTensor, strain_to_voigt, stress_from_voigt};
use crate::mesh::{ShapeGradients, TetMesh};
use crate::modal::{FreeBody, ModalError, solve_projected};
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

/// The six harmonic displacements (full fine DOF vectors), rigid motions
/// removed. The body is solved free (KMOD09 homogenises the material, not
/// the boundary conditions of a scene). `cancelled` is polled as in the
/// modal stage (`ModalError::Cancelled`).
pub fn harmonic_displacements(fine: &FemModel, cancelled: &dyn Fn() -> bool) -> Result<Vec<Vec<f64>>, ModalError> {
    // the projected CG's preconditioner is (K + |σ|M)⁻¹ (`FreeBody::factored`)
    let (free, factor) = FreeBody::factored(fine, cancelled)?;
    harmonic_displacements_with(&fine.mesh, &free, &factor, cancelled)
}

/// [`harmonic_displacements`] on the free body `free` of `mesh` with
/// `factor`, a factorisation of a regularised K of it (K + |σ|M, or the
/// shared factor's K + τ M_CC: `crate::modal::shared_factor`) as the
/// projected CG's preconditioner.
pub fn harmonic_displacements_with(
    mesh: &TetMesh,
    free: &FreeBody,
    factor: &SparseCholesky,
    cancelled: &dyn Fn() -> bool,
) -> Result<Vec<Vec<f64>>, ModalError> {
    let faces = mesh.boundary_faces();
    (0..6)
        .map(|k| {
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
            let b = free.dofs.restrict(&f);
            let (u, residual) =
                solve_projected(&free.stiffness, free.rigid_mass(), factor, &free.rigid, &b, cancelled)?;
            if !(residual <= HARMONIC_RESIDUAL) {
                return Err(ModalError::NotConverged {
                    stage: "kharevych harmonic displacements",
                    residuals: vec![residual],
                });
            }
            Ok(free.dofs.extend(&u))
        })
        .collect()
}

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
