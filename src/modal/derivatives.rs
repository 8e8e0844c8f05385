//! Modal derivatives (Barbič & James 2005): K0 Φ_jk = −d²f[ψ_j, ψ_k], the
//! full second derivative of the internal force at rest (no factor ½).

use std::time::Instant;

use super::analysis::{FineSystem, ModalBasis, ModalError};
use super::free_body::{RigidMass, Stiffness};
use super::projected_cg::{residual, solve_projected_block};
use crate::fem::BlockSolve;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ModalDerivative {
    /// (j, k), j <= k, 0-based mode indices.
    pub pair: (usize, usize),
    /// Full DOF vector, zeros at fixed DOFs; not normalised.
    pub vector: Vec<f64>,
    /// ‖K0 Φ + Pᵀ d²f‖ / ‖d²f‖ of the solve.
    pub residual: f64,
}

/// Largest accepted relative residual of a derivative solve: its floor is
/// ~eps·cond(K0) (2.3e-10 at stiffness contrast 1e3), and a training field
/// needs far less.
const ACCEPT_TOL: f64 = 1e-8;

/// Right-hand sides per block solve: a poll of the cancel flag between
/// blocks (a block of 16 takes ~0.3 s at 104k tets) costs little of the
/// block solve's speed.
const SOLVE_BLOCK: usize = 16;

/// Solves for the derivatives of `pairs`, reusing the modal factorisation.
///
/// With no rigid motion the factorisation is K0 itself and all right-hand
/// sides go through block solves. With rigid motions R (M-orthonormal)
/// K0 is singular: right-hand sides are projected onto range(K0)
/// (b − M R Rᵀ b), and the system is solved by conjugate gradients on the
/// M-orthogonal complement of R, preconditioned by (K0 − σM)⁻¹ (σ < 0 tiny,
/// so the preconditioned spectrum is λ/(λ + |σ|), clustered at 1).
pub fn modal_derivatives(
    system: &FineSystem,
    basis: &ModalBasis,
    factor: &dyn BlockSolve,
    pairs: &[(usize, usize)],
) -> Result<Vec<ModalDerivative>, ModalError> {
    modal_derivatives_cancellable(&system.stiffness, system, basis, factor, pairs, &|| false)
}

/// [`modal_derivatives`], polling `cancelled` per colour of the
/// right-hand sides' assembly, per block solve and per conjugate-gradient iteration (`ModalError::Cancelled`),
/// K0's products with `k0` (`system.stiffness` or the same matrix with
/// other indices, [`crate::fem::narrow`]).
pub fn modal_derivatives_cancellable(
    k0: &dyn Stiffness,
    system: &FineSystem,
    basis: &ModalBasis,
    factor: &dyn BlockSolve,
    pairs: &[(usize, usize)],
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<ModalDerivative>, ModalError> {
    let n = system.dofs.num_free();
    let rigid = &basis.rigid;
    let blocked = rigid.is_empty() && basis.shift == 0.0;
    // a block of pairs at a time (its right-hand sides, solves, full
    // vectors), not every right-hand side first: at 1M fine tets the 55
    // pairs' free vectors are 0.23 GiB per copy, beside the fine factor
    let mut out = Vec::with_capacity(pairs.len());
    // seconds of the right-hand sides, the solves, the residuals and the
    // full vectors (printed with `HOMOGENIZER_PROFILE`)
    let mut seconds = [0.0; 3];
    let mut clock = Instant::now();
    let mut lap = |slot: usize| {
        seconds[slot] += clock.elapsed().as_secs_f64();
        clock = Instant::now();
    };
    for group in pairs.chunks(SOLVE_BLOCK) {
        // right-hand sides b = −d²f[ψ_j, ψ_k] on the free DOFs
        // (one pass over the elements for the group: each mode's gradient
        // and stress once per element)
        if cancelled() {
            return Err(ModalError::Cancelled);
        }
        let rhs: Vec<Vec<f64>> = system
            .model
            .second_derivative_forces_at_rest(&system.pattern, &basis.modes, group, cancelled)
            .ok_or(ModalError::Cancelled)?
            .into_iter()
            .map(|d2f| {
                let mut b = system.dofs.restrict(&d2f);
                b.iter_mut().for_each(|x| *x = -*x);
                b
            })
            .collect();
        lap(0);
        if cancelled() {
            return Err(ModalError::Cancelled);
        }
        let mut accept = |pair: (usize, usize), x: &[f64], res: f64| {
            if !(res <= ACCEPT_TOL) || x.iter().any(|v| !v.is_finite()) {
                return Err(ModalError::NotConverged {
                    stage: "modal derivatives",
                    residuals: vec![res],
                });
            }
            out.push(ModalDerivative {
                pair,
                vector: system.dofs.extend(x),
                residual: res,
            });
            Ok(())
        };
        if blocked {
            // the solutions stay in the solved block (no copy of it beside
            // the derivatives being made: 65 MiB at 1M fine tets)
            let mut block: Vec<f64> = rhs.iter().flatten().copied().collect();
            factor.solve_block_in_place(&mut block, rhs.len());
            lap(1);
            // an iterative solve (`crate::modal::MultigridSolver`) stops on
            // the flag, its block then unsolved
            if cancelled() {
                return Err(ModalError::Cancelled);
            }
            let residuals: Vec<f64> = block.chunks(n).zip(&rhs).map(|(x, b)| residual(k0, x, b)).collect();
            drop(rhs);
            for ((&pair, x), res) in group.iter().zip(block.chunks(n)).zip(residuals) {
                accept(pair, x, res)?;
            }
        } else {
            // the group side by side: one block solve per CG iteration
            let solutions =
                solve_projected_block(k0, RigidMass::Matrix(&system.mass), factor, rigid, rhs, None, cancelled)?;
            lap(1);
            for (&pair, (x, res)) in group.iter().zip(solutions) {
                accept(pair, &x, res)?;
            }
        }
        lap(2);
    }
    if std::env::var_os("HOMOGENIZER_PROFILE").is_some() {
        eprintln!(
            "derivatives: {} pairs, right-hand sides {:.3} s, solves {:.3} s, residuals and vectors {:.3} s",
            pairs.len(),
            seconds[0],
            seconds[1],
            seconds[2]
        );
    }
    Ok(out)
}
