//! The fine stage without a sparse factorisation (issue 16): the modes by
//! LOBPCG, the derivatives and gravity responses by block CG, the harmonic
//! fields by the projected CG, all preconditioned by a smoothed-aggregation
//! multigrid V-cycle ([`crate::fem::Multigrid`]) of K0 (or of the free
//! body's regularised K). Memory is the matrices, the hierarchy (~2.6x K0's
//! entries) and a few blocks of vectors, instead of a factor that grows as
//! n^1.36 (6.3 GiB at 1M fine tets); time grows as n (mesh-independent
//! iteration counts: 30-31 at 104k, tested at two sizes).
//!
//! Clamped bodies only (K0 definite): a free body, a frequency band and the
//! scene-aware training keep the factorisation.

use std::time::Instant;

use super::analysis::{FineSystem, ModalBasis, ModalError, ModalOptions, ModalProfile, eigenvalue_scale};
use super::eigensolver::lobpcg::lobpcg;
use super::free_body::{FreeBody, FreeStiffness, regularise, restore};
use super::rigid::{expected_rigid_modes, statically_determinate_support};
use crate::fem::{BlockSolve, DofMap, FemModel, Multigrid, SymmetricSparse, block_pcg, gather};

/// Relative residual the block CG solves K0 to: below the derivatives'
/// acceptance (1e-8) with a margin for the recursion's drift.
const SOLVE_TOL: f64 = 1e-10;
/// Block CG iterations before a solve gives up (30-45 are needed on the
/// bars at 104k-352k; near-incompressible materials need more, ~100-200).
const SOLVE_MAX_ITER: usize = 1000;
/// LOBPCG: guard columns beside the wanted modes, its iteration cap, and
/// the residual a stalled run is accepted at (the Lanczos path's
/// `STALLED_TOL`).
const GUARD_COLUMNS: usize = 4;
const LOBPCG_MAX_ITER: usize = 500;
const STALLED_TOL: f64 = 1e-6;

/// Column-major (`ncols` columns of `n`) to interleaved and back.
fn interleave(block: &[f64], n: usize, ncols: usize) -> Vec<f64> {
    let mut out = vec![0.0; block.len()];
    for c in 0..ncols {
        for i in 0..n {
            out[i * ncols + c] = block[c * n + i];
        }
    }
    out
}

fn deinterleave(x: &[f64], n: usize, ncols: usize, block: &mut [f64]) {
    for c in 0..ncols {
        for i in 0..n {
            block[c * n + i] = x[i * ncols + c];
        }
    }
}

/// Solves with K0 by multigrid-preconditioned block CG (a [`BlockSolve`]
/// that stands where K0's factor stood: the derivatives, the gravity
/// responses). A column the CG does not bring to [`SOLVE_TOL`] comes back
/// as far as it got; the callers check their residuals. The CG polls
/// `cancelled` every iteration and stops on it (the block is then left
/// as it was: the caller polls the flag again before it reads it).
pub struct MultigridSolver<'a> {
    pub stiffness: SymmetricSparse,
    pub multigrid: Multigrid,
    pub cancelled: &'a (dyn Fn() -> bool + Sync),
}

impl BlockSolve for MultigridSolver<'_> {
    fn dim(&self) -> usize {
        self.stiffness.nrows()
    }

    fn solve_block_in_place(&self, block: &mut [f64], ncols: usize) {
        let n = self.dim();
        // at most 16 columns a solve: the CG's vectors are 6 blocks
        for start in (0..ncols).step_by(16) {
            if (self.cancelled)() {
                return;
            }
            let k = (ncols - start).min(16);
            let part = &mut block[start * n..(start + k) * n];
            let b = interleave(part, n, k);
            if let Some((x, _)) = block_pcg(
                &self.stiffness,
                &self.multigrid,
                &b,
                k,
                SOLVE_TOL,
                SOLVE_MAX_ITER,
                self.cancelled,
            ) {
                deinterleave(&x, n, k, part);
            }
        }
    }
}

/// One V-cycle as a preconditioner (the harmonic fields' projected CG).
pub struct VCycle(pub Multigrid);

impl BlockSolve for VCycle {
    fn dim(&self) -> usize {
        self.0.dims[0]
    }

    fn solve_block_in_place(&self, block: &mut [f64], ncols: usize) {
        let n = self.dim();
        let b = interleave(block, n, ncols);
        let mut y = vec![0.0; b.len()];
        self.0.apply_block(&b, ncols, &mut y);
        deinterleave(&y, n, ncols, block);
    }
}

fn multigrid_of(stage: &'static str, a: &SymmetricSparse, coords: &[[f64; 3]]) -> Result<Multigrid, ModalError> {
    Multigrid::new(a, coords).map_err(|e| ModalError::Invalid {
        stage,
        reason: e.to_string(),
    })
}

/// The lowest `options.modes` modes of a clamped body by LOBPCG, and the
/// solver for K0 the derivatives then use.
pub fn modal_basis_factor_free<'a>(
    system: &FineSystem,
    options: &ModalOptions,
    cancelled: &'a (dyn Fn() -> bool + Sync),
) -> Result<(ModalBasis, MultigridSolver<'a>), ModalError> {
    let stage = "modal analysis (multigrid)";
    if expected_rigid_modes(&system.model.mesh, &system.dofs) > 0 {
        return Err(ModalError::Invalid {
            stage,
            reason: "the factorisation-free path needs a clamped body".into(),
        });
    }
    let n = system.dofs.num_free();
    let count = options.modes;
    let block = (count + GUARD_COLUMNS).min(n / 3);
    if count == 0 || block < count {
        return Err(ModalError::TooManyModes {
            requested: count,
            available: n,
        });
    }
    let t = Instant::now();
    let multigrid = multigrid_of(
        stage,
        &system.stiffness,
        &system.dofs.free_vertex_positions(&system.model.mesh),
    )?;
    let setup_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (k0, m) = (&system.stiffness, &system.mass);
    let k_op = |x: &[f64], k: usize, y: &mut [f64]| gather(k0, x, k, y);
    let m_op = |x: &[f64], k: usize, y: &mut [f64]| gather(m, x, k, y);
    let t_op = |x: &[f64], k: usize, y: &mut [f64]| multigrid.apply_block(x, k, y);
    // a fixed pseudo-random start (the result does not depend on it beyond
    // the tolerance; a fixed one makes runs repeatable)
    let start: Vec<f64> = (0..n * block)
        .map(|e| (((e / block) * 7919 + (e % block) * 104_729 + 17) % 2003) as f64 / 2003.0 - 0.5)
        .collect();
    let pairs = lobpcg(
        &k_op,
        &m_op,
        &t_op,
        n,
        count,
        start,
        block,
        options.tol,
        STALLED_TOL,
        LOBPCG_MAX_ITER,
        cancelled,
    )
    .map_err(|reason| {
        if cancelled() {
            ModalError::Cancelled
        } else {
            ModalError::Invalid { stage, reason }
        }
    })?;
    if let Some(&bad) = pairs.values.iter().find(|&&l| !(l > 0.0)) {
        return Err(ModalError::Invalid {
            stage,
            reason: format!("eigenvalue {bad:e}: K0 is not positive definite"),
        });
    }
    // the Lanczos path's sign convention: the largest entry positive
    let modes = pairs
        .vectors
        .into_iter()
        .map(|mut v| {
            let big = v.iter().fold(0.0f64, |m, x| if x.abs() > m.abs() { *x } else { m });
            if big < 0.0 {
                v.iter_mut().for_each(|x| *x = -*x);
            }
            system.dofs.extend(&v)
        })
        .collect();
    let basis = ModalBasis {
        eigenvalues: pairs.values,
        modes,
        residuals: pairs.residuals,
        rigid: Vec::new(),
        shift: 0.0,
        factorization_s: setup_s,
        iteration_s: t.elapsed().as_secs_f64(),
        profile: ModalProfile {
            runs: 1,
            ..ModalProfile::default()
        },
    };
    Ok((
        basis,
        MultigridSolver {
            stiffness: system.stiffness.clone(),
            multigrid,
            cancelled,
        },
    ))
}

/// The free body of `model` with the multigrid of `K + τ M_CC` (C a
/// statically determinate support, as [`FreeBody::factored`] factors it)
/// as the harmonic fields' preconditioner.
pub fn free_body_multigrid(
    model: &FemModel,
    cancelled: &dyn Fn() -> bool,
) -> Result<(FreeBody<'static>, VCycle), ModalError> {
    let stage = "kharevych harmonic displacements (multigrid)";
    let dofs = DofMap::for_mesh(&model.mesh, &[]);
    let pattern = model.pattern(&dofs);
    if cancelled() {
        return Err(ModalError::Cancelled);
    }
    let mut stiffness = model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]);
    let mass = model.mass_matrix(&pattern);
    drop(pattern);
    let held = statically_determinate_support(&model.mesh, &dofs);
    let scale = eigenvalue_scale(&stiffness, &mass);
    let saved = regularise(&mut stiffness, &mass, &held, scale);
    let multigrid = multigrid_of(stage, &stiffness, &dofs.free_vertex_positions(&model.mesh));
    restore(&mut stiffness, saved);
    let free = FreeBody::with_rigid_products(&model.mesh, dofs, FreeStiffness::Whole(stiffness), &mass);
    Ok((free, VCycle(multigrid?)))
}
