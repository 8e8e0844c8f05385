//! Modal derivatives (Barbič & James 2005): K0 Φ_jk = −d²f[ψ_j, ψ_k], the
//! full second derivative of the internal force at rest (no factor ½).

use rayon::prelude::*;

use super::analysis::{FineSystem, ModalBasis, ModalError};
use super::free_body::{RigidMass, Stiffness};
use crate::fem::SparseCholesky;
use crate::linalg::{dot, norm};

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ModalDerivative {
    /// (j, k), j <= k, 0-based mode indices.
    pub pair: (usize, usize),
    /// Full DOF vector, zeros at fixed DOFs; not normalised.
    pub vector: Vec<f64>,
    /// ‖K0 Φ + Pᵀ d²f‖ / ‖d²f‖ of the solve.
    pub residual: f64,
}

/// Relative residual every derivative solve must reach.
const SOLVE_TOL: f64 = 1e-11;

/// Largest accepted relative residual of a derivative solve: its floor is
/// ~eps·cond(K0) (2.3e-10 at stiffness contrast 1e3), and a training field
/// needs far less.
const ACCEPT_TOL: f64 = 1e-8;
const MAX_PCG_ITERATIONS: usize = 500;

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
    factor: &SparseCholesky,
    pairs: &[(usize, usize)],
) -> Result<Vec<ModalDerivative>, ModalError> {
    modal_derivatives_cancellable(&system.stiffness, system, basis, factor, pairs, &|| false)
}

/// [`modal_derivatives`], polling `cancelled` per right-hand side, per
/// block solve and per conjugate-gradient iteration (`ModalError::Cancelled`),
/// K0's products with `k0` (`system.stiffness` or the same matrix with
/// other indices, [`crate::fem::narrow`]).
pub fn modal_derivatives_cancellable(
    k0: &dyn Stiffness,
    system: &FineSystem,
    basis: &ModalBasis,
    factor: &SparseCholesky,
    pairs: &[(usize, usize)],
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<ModalDerivative>, ModalError> {
    let n = system.dofs.num_free();
    let zero = vec![0.0; system.model.num_dofs()];
    let rigid = &basis.rigid;
    let blocked = rigid.is_empty() && basis.shift == 0.0;
    // a block of pairs at a time (its right-hand sides, solves, full
    // vectors), not every right-hand side first: at 1M fine tets the 55
    // pairs' free vectors are 0.23 GiB per copy, beside the fine factor
    let mut out = Vec::with_capacity(pairs.len());
    for group in pairs.chunks(SOLVE_BLOCK) {
        // right-hand sides b = −d²f[ψ_j, ψ_k] on the free DOFs
        let rhs: Vec<Vec<f64>> = group
            .par_iter()
            .map(|&(j, k)| {
                if cancelled() {
                    return Err(ModalError::Cancelled);
                }
                let d2f =
                    system
                        .model
                        .second_derivative_forces(&system.pattern, &zero, &basis.modes[j], &basis.modes[k]);
                let mut b = system.dofs.restrict(&d2f);
                b.iter_mut().for_each(|x| *x = -*x);
                Ok(b)
            })
            .collect::<Result<_, _>>()?;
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
            let residuals: Vec<f64> = block.chunks(n).zip(&rhs).map(|(x, b)| residual(k0, x, b)).collect();
            drop(rhs);
            for ((&pair, x), res) in group.iter().zip(block.chunks(n)).zip(residuals) {
                accept(pair, x, res)?;
            }
        } else {
            let mut solutions: Vec<(Vec<f64>, f64)> = Vec::with_capacity(rhs.len());
            for b in &rhs {
                solutions.push(solve_projected(
                    k0,
                    RigidMass::Matrix(&system.mass),
                    factor,
                    rigid,
                    b,
                    None,
                    cancelled,
                )?);
            }
            drop(rhs);
            for (&pair, (x, res)) in group.iter().zip(solutions) {
                accept(pair, &x, res)?;
            }
        }
    }
    Ok(out)
}

/// ‖K0 x − b‖ / ‖b‖.
fn residual<S: Stiffness + ?Sized>(stiffness: &S, x: &[f64], b: &[f64]) -> f64 {
    let mut kx = vec![0.0; x.len()];
    stiffness.apply(x, &mut kx);
    let r: Vec<f64> = kx.iter().zip(b).map(|(a, b)| a - b).collect();
    norm(&r) / norm(b).max(f64::MIN_POSITIVE)
}

/// b − M R Rᵀ b: removes the components K0 x = b cannot balance.
fn project_rhs(mass: RigidMass<'_>, rigid: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
    let mut out = b.to_vec();
    for (k, r) in rigid.iter().enumerate() {
        let c = dot(r, b);
        let mr = mass.times_rigid(k, r);
        out.iter_mut().zip(&mr).for_each(|(o, m)| *o -= c * m);
    }
    out
}

/// x − R Rᵀ M x: the M-orthogonal projection off the rigid motions.
fn project_solution(mass: RigidMass<'_>, rigid: &[Vec<f64>], x: &mut [f64]) {
    let coeffs = mass.rigid_coefficients(rigid, x);
    for (r, c) in rigid.iter().zip(coeffs) {
        x.iter_mut().zip(r).for_each(|(xi, ri)| *xi -= c * ri);
    }
}

/// When a projected CG ([`solve_projected`]) may stop before its
/// tolerance: its residual has not halved in `window` iterations (it sits
/// on its roundoff floor) and its least is at most `below` (relative), so
/// the stop never leaves a residual a caller would refuse.
#[derive(Clone, Copy, Debug)]
pub struct Stall {
    pub window: usize,
    pub below: f64,
}

/// Solves K0 x = b for a singular K0 (`stiffness`) with null space
/// `rigid` (M-orthonormal free-DOF vectors): b is first projected onto
/// range(K0), the solution is M-orthogonal to the null space. Conjugate
/// gradients preconditioned by `factor` = (K0 − σM)⁻¹, σ < 0 (or another
/// definite regularisation of K0). Returns x and ‖K0 x − Pᵀb‖ / ‖Pᵀb‖;
/// `cancelled` is polled at every iteration (`ModalError::Cancelled`).
/// With a `stall` rule it also stops early ([`Stall`]) and then returns
/// the iterate of the least residual.
pub fn solve_projected<S: Stiffness + ?Sized>(
    stiffness: &S,
    mass: RigidMass<'_>,
    factor: &SparseCholesky,
    rigid: &[Vec<f64>],
    b: &[f64],
    stall: Option<Stall>,
    cancelled: &dyn Fn() -> bool,
) -> Result<(Vec<f64>, f64), ModalError> {
    let b = project_rhs(mass, rigid, b);
    let n = b.len();
    let bnorm = norm(&b);
    if bnorm == 0.0 {
        return Ok((vec![0.0; n], 0.0));
    }
    let precondition = |r: &[f64]| {
        let mut z = r.to_vec();
        factor.solve_in_place(&mut z);
        project_solution(mass, rigid, &mut z);
        z
    };
    let mut x = vec![0.0; n];
    let mut r = b.clone();
    let mut z = precondition(&r);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut kp = vec![0.0; n];
    // the least residual so far and its iterate; the residual at the last
    // halving and the iterations since
    let (mut least, mut least_x) = (f64::INFINITY, Vec::new());
    let (mut mark, mut since) = (f64::INFINITY, 0);
    for _ in 0..MAX_PCG_ITERATIONS {
        if cancelled() {
            return Err(ModalError::Cancelled);
        }
        stiffness.apply(&p, &mut kp);
        let pkp = dot(&p, &kp);
        if !(pkp > 0.0) {
            break;
        }
        let alpha = rz / pkp;
        x.iter_mut().zip(&p).for_each(|(xi, pi)| *xi += alpha * pi);
        r.iter_mut().zip(&kp).for_each(|(ri, ki)| *ri -= alpha * ki);
        let rnorm = norm(&r);
        if rnorm <= SOLVE_TOL * bnorm {
            least = f64::INFINITY;
            break;
        }
        if let Some(rule) = stall {
            if rnorm < least {
                least = rnorm;
                least_x.clone_from(&x);
            }
            if rnorm <= 0.5 * mark {
                (mark, since) = (rnorm, 0);
            } else {
                since += 1;
                if since >= rule.window && least <= rule.below * bnorm {
                    break;
                }
            }
        }
        z = precondition(&r);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.iter_mut().zip(&z).for_each(|(pi, zi)| *pi = zi + beta * *pi);
    }
    if least < norm(&r) {
        x = least_x;
    }
    project_solution(mass, rigid, &mut x);
    let res = residual(stiffness, &x, &b);
    Ok((x, res))
}
