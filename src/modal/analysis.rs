use std::time::Instant;

use faer::Index;
use faer::sparse::SparseColMatRef;

use super::eigensolver::LanczosProfile;
use super::eigensolver::{EigenError, EigenOptions, EigenPairs, lowest_eigenpairs_cancellable};
use super::rigid::expected_rigid_modes;
use crate::fem::{
    CholeskyError, CholeskySymbolic, DofMap, FemModel, FillOrdering, SolveStats, SparseCholesky, SparsePattern,
    SymbolicProfile, SymmetricSparse, subtract_scaled_subset, without_zeros,
};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModalError {
    #[error(
        "modal analysis: {requested} modes requested but the free body has only {available} elastic degrees of freedom"
    )]
    TooManyModes { requested: usize, available: usize },
    #[error("{stage}: factorisation of K0 - sigma M with sigma = {shift:e} failed: {reason}")]
    Factorization {
        stage: &'static str,
        shift: f64,
        reason: String,
    },
    #[error("{stage}: not converged, relative residuals reached {residuals:?}")]
    NotConverged { stage: &'static str, residuals: Vec<f64> },
    #[error("{stage}: {reason}")]
    Invalid { stage: &'static str, reason: String },
    /// The caller's cancel flag was seen (at a loop head of any stage of
    /// the fine model: assembly, Lanczos steps, derivative solves).
    #[error("cancelled")]
    Cancelled,
    #[error(
        "method.max_frequency_hz: no mode in the band: the lowest elastic mode is at {lowest_hz:.4} Hz, above {max_hz} Hz"
    )]
    EmptyBand { max_hz: f64, lowest_hz: f64 },
    #[error(
        "method.max_frequency_hz: the band up to {max_hz} Hz holds more than {limit} modes (the {limit}th is at {limit_hz:.4} Hz): lower it or give method.modes"
    )]
    BandTooWide { max_hz: f64, limit: usize, limit_hz: f64 },
}

impl ModalError {
    /// An error of the job's input (a band the model has no mode in, or
    /// too many), not of the numerics: the CLI exits 2 on it.
    pub fn is_input(&self) -> bool {
        matches!(self, ModalError::EmptyBand { .. } | ModalError::BandTooWide { .. })
    }
}

impl From<EigenError> for ModalError {
    fn from(e: EigenError) -> Self {
        match e {
            EigenError::TooManyModes { requested, dofs } => ModalError::TooManyModes {
                requested,
                available: dofs,
            },
            EigenError::NotConverged { residuals, .. } => ModalError::NotConverged {
                stage: "modal analysis",
                residuals,
            },
            EigenError::Factorization { shift, reason } => ModalError::Factorization {
                stage: "modal analysis",
                shift,
                reason,
            },
            EigenError::InvalidInput { reason } => ModalError::Invalid {
                stage: "modal analysis",
                reason,
            },
            EigenError::Cancelled { .. } => ModalError::Cancelled,
        }
    }
}

/// [`FineSystem::assemble`]'s pieces: free DOFs, pattern, K0, M, analysis.
pub(super) type Assembled = (
    DofMap,
    SparsePattern,
    SymmetricSparse,
    SymmetricSparse,
    CholeskySymbolic,
);

/// The fine model's linear system at rest on the free DOFs.
#[derive(Clone)]
pub struct FineSystem {
    pub model: FemModel,
    pub dofs: DofMap,
    pub pattern: SparsePattern,
    /// K0: the tangent stiffness at u = 0.
    pub stiffness: SymmetricSparse,
    /// M without the zeros of K0's pattern ([`without_zeros`]: its entries
    /// are some of K0's, in the same order).
    pub mass: SymmetricSparse,
    pub symbolic: CholeskySymbolic,
}

impl FineSystem {
    pub fn new(model: FemModel, fixed_vertices: &[usize]) -> Result<Self, ModalError> {
        Self::new_cancellable(model, fixed_vertices, &|| false)
    }

    /// [`FineSystem::new`], polling `cancelled` between its steps (the
    /// pattern, K0, M, the symbolic analysis: each under 0.2 s at 104k tets)
    /// (`ModalError::Cancelled`).
    pub fn new_cancellable(
        model: FemModel,
        fixed_vertices: &[usize],
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Self, ModalError> {
        Self::new_ordered(model, fixed_vertices, FillOrdering::Auto, cancelled)
    }

    /// [`FineSystem::new_cancellable`] with the factor's fill-reducing
    /// ordering given (`Auto`: nested dissection on large meshes).
    pub fn new_ordered(
        model: FemModel,
        fixed_vertices: &[usize],
        ordering: FillOrdering,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Self, ModalError> {
        let (dofs, pattern, stiffness, mass, symbolic) = Self::assemble(&model, fixed_vertices, ordering, cancelled)?;
        // M couples no two axes: two thirds of it on K's pattern are zeros
        let mass = without_zeros(&mass);
        Ok(Self {
            model,
            dofs,
            pattern,
            stiffness,
            mass,
            symbolic,
        })
    }

    /// The pieces of [`FineSystem::new_ordered`], the model borrowed: the
    /// free DOFs, the pattern, K0, M and the symbolic analysis.
    pub(super) fn assemble(
        model: &FemModel,
        fixed_vertices: &[usize],
        ordering: FillOrdering,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Assembled, ModalError> {
        let poll = || {
            if cancelled() {
                Err(ModalError::Cancelled)
            } else {
                Ok(())
            }
        };
        let dofs = DofMap::for_mesh(&model.mesh, fixed_vertices);
        if dofs.num_free() == 0 {
            return Err(ModalError::Invalid {
                stage: "modal analysis",
                reason: "every vertex is fixed".into(),
            });
        }
        poll()?;
        let pattern = model.pattern(&dofs);
        poll()?;
        let stiffness = model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]);
        poll()?;
        let mass = model.mass_matrix(&pattern);
        poll()?;
        let coords = dofs.free_vertex_positions(&model.mesh);
        let symbolic = CholeskySymbolic::analyse_ordered(&stiffness, ordering, &coords).map_err(|e| {
            ModalError::Factorization {
                stage: "modal analysis",
                shift: 0.0,
                reason: e.to_string(),
            }
        })?;
        Ok((dofs, pattern, stiffness, mass, symbolic))
    }

    /// A stiffness-over-mass scale: the median of K_ii / M_ii (≈ the top of
    /// the spectrum). Tolerances on eigenvalues are relative to it.
    pub fn eigenvalue_scale(&self) -> f64 {
        eigenvalue_scale(&self.stiffness, &self.mass)
    }

    /// Factors K0 − σ M.
    pub fn factor_shifted(&self, shift: f64) -> Result<SparseCholesky, CholeskyError> {
        SparseCholesky::factor(&self.symbolic, &self.shifted(shift))
    }

    /// [`FineSystem::factor_shifted`], stopped by `cancelled`
    /// (`SparseCholesky::factor_cancellable`): `Ok(None)`.
    pub fn factor_shifted_cancellable(
        &self,
        shift: f64,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Option<SparseCholesky>, CholeskyError> {
        SparseCholesky::factor_cancellable(&self.symbolic, self.shifted(shift), cancelled)
    }

    fn shifted(&self, shift: f64) -> SymmetricSparse {
        let mut a = self.stiffness.clone();
        if shift != 0.0 {
            subtract_scaled_subset(&mut a, shift, &self.mass);
        }
        a
    }
}

/// [`FineSystem::eigenvalue_scale`] of a stiffness and mass on one pattern.
pub(super) fn eigenvalue_scale(stiffness: &SymmetricSparse, mass: &SymmetricSparse) -> f64 {
    let mut ratios: Vec<f64> = (0..stiffness.nrows())
        .map(|i| diagonal(stiffness, i) / diagonal(mass, i))
        .collect();
    crate::mesh::median(&mut ratios).expect("FineSystem has free DOFs")
}

fn diagonal(a: &SymmetricSparse, i: usize) -> f64 {
    let rows = a.symbolic().row_idx_of_col_raw(i);
    let start = a.symbolic().col_ptr()[i];
    let pos = rows.iter().position(|&r| r == i).expect("diagonal in pattern");
    a.val()[start + pos]
}

/// Default number of elastic modes (also the job's `method.modes`).
pub const DEFAULT_MODES: usize = 10;

#[derive(Clone, Debug)]
pub struct ModalOptions {
    /// Number of elastic (non-rigid) modes.
    pub modes: usize,
    /// Relative residual tolerance ‖Kψ − λMψ‖/‖Kψ‖ of every eigenpair.
    /// Default 1e-8: the floor of this residual is ~eps·cond(K0) (every
    /// Lanczos step is a solve with K0), ~1e-10 already for small meshes.
    pub tol: f64,
}

impl Default for ModalOptions {
    fn default() -> Self {
        Self {
            modes: DEFAULT_MODES,
            tol: 1e-8,
        }
    }
}

/// The lowest elastic modes, rigid motions removed. Plain data (cacheable);
/// the factorisation that produced it is returned beside it.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ModalBasis {
    /// Ascending, elastic only.
    pub eigenvalues: Vec<f64>,
    /// Full DOF vectors (zeros at fixed DOFs), M-orthonormal.
    pub modes: Vec<Vec<f64>>,
    /// ‖K ψ − λ M ψ‖ / ‖K ψ‖ per mode.
    pub residuals: Vec<f64>,
    /// Rigid motions found numerically (free-DOF vectors, M-orthonormal);
    /// they are never reported as modes but are projected out of derivatives.
    pub rigid: Vec<Vec<f64>>,
    /// The shift σ of the factorisation (K0 − σ M).
    pub shift: f64,
    pub factorization_s: f64,
    pub iteration_s: f64,
    /// Where the time went (absent from data cached before it existed).
    #[serde(default)]
    pub profile: ModalProfile,
}

/// The modal analysis' cost, step by step.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModalProfile {
    /// The symbolic analysis of K0 (done when the `FineSystem` is built).
    pub symbolic: SymbolicProfile,
    /// Numeric factorisations of K0 − σM (a second one after a failed σ = 0).
    pub factorizations: usize,
    pub numeric_s: f64,
    /// Lanczos runs (a stalled run redone at a looser tolerance, more modes requested).
    pub runs: usize,
    pub lanczos: LanczosProfile,
    /// The factor's triangular solves during the modal analysis.
    pub solves: SolveStats,
}

impl ModalBasis {
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.eigenvalues
            .iter()
            .map(|&l| l.max(0.0).sqrt() / (2.0 * std::f64::consts::PI))
            .collect()
    }
}

/// Relative size (to the largest eigenvalue found) below which an eigenvalue
/// counts as a rigid motion. Rigid eigenvalues come out at roundoff level,
/// ~1e-12 of the spectrum's top or less; the lowest elastic mode of even a
/// very slender body stays far above 1e-9 of the tenth mode.
const RIGID_RELATIVE: f64 = 1e-9;

/// The looser tolerance a stalled modal analysis is redone at.
const STALLED_TOL: f64 = 1e-6;

/// Shift (relative to the eigenvalue scale) used when K0 is singular.
const RIGID_SHIFT: f64 = -1e-4;

/// Lowest `options.modes` elastic modes of K0 ψ = λ M ψ.
///
/// Shift: σ = 0 when the fixed set leaves no rigid motion (K0 is SPD and its
/// factorisation is exactly what the modal derivatives need); otherwise
/// σ = −1e-6 × the eigenvalue scale, so K0 − σM is SPD while the rigid
/// motions (λ = 0) separate cleanly from the elastic ones. When K0 turns out
/// singular although the topology left no rigid motion (a mechanism), the
/// factorisation is retried at σ = `RIGID_SHIFT` × the scale (−1e-4).
pub fn modal_basis(system: &FineSystem, options: &ModalOptions) -> Result<(ModalBasis, SparseCholesky), ModalError> {
    modal_basis_cancellable(system, options, &|| false)
}

/// The factor of K0 − σM the Lanczos run inverts, and σ: 0 on a clamped
/// body, a small negative shift on a free one (K0 is singular there), and
/// `RIGID_SHIFT` when K0 turns out singular although the topology said it
/// is clamped (a mechanism).
fn shifted_factor(
    system: &FineSystem,
    expected_rigid: usize,
    scale: f64,
    cancelled: &dyn Fn() -> bool,
) -> Result<(f64, SparseCholesky), ModalError> {
    let factor_shifted = |shift: f64| match system.factor_shifted_cancellable(shift, cancelled) {
        Ok(Some(f)) => Ok(Ok(f)),
        Ok(None) => Err(ModalError::Cancelled),
        Err(e) => Ok(Err(e)),
    };
    let first = if expected_rigid == 0 { 0.0 } else { -1e-6 * scale };
    match factor_shifted(first)? {
        Ok(f) => Ok((first, f)),
        // K0 singular although the topology said otherwise (a mechanism): shift.
        Err(_) if first == 0.0 => {
            let s = RIGID_SHIFT * scale;
            let f = factor_shifted(s)?.map_err(|e| ModalError::Factorization {
                stage: "modal analysis",
                shift: s,
                reason: e.to_string(),
            })?;
            Ok((s, f))
        }
        Err(e) => Err(ModalError::Factorization {
            stage: "modal analysis",
            shift: first,
            reason: e.to_string(),
        }),
    }
}

/// [`modal_basis`], polling `cancelled` at every Lanczos step
/// (`ModalError::Cancelled`).
pub fn modal_basis_cancellable(
    system: &FineSystem,
    options: &ModalOptions,
    cancelled: &dyn Fn() -> bool,
) -> Result<(ModalBasis, SparseCholesky), ModalError> {
    let expected_rigid = expected_rigid_modes(&system.model.mesh, &system.dofs);
    let scale = system.eigenvalue_scale();
    let t0 = Instant::now();
    let (shift, factor) = shifted_factor(system, expected_rigid, scale, cancelled)?;
    let factorization_s = t0.elapsed().as_secs_f64();
    let factorizations = if shift == 0.0 || expected_rigid > 0 { 1 } else { 2 };
    modal_basis_with_factor(
        system,
        options,
        (shift, factor),
        (factorizations, factorization_s),
        cancelled,
    )
}

/// One Lanczos run with `factor` (of K0 − σM, `shifted = (σ, factor)`),
/// counted in `profile.runs`. The residual floor is ~eps·cond(K0): at
/// stiffness contrast 1e4 it sits above 1e-8. A stalled run whose residuals
/// all reached `STALLED_TOL` is redone at that tolerance (eigenvalues are
/// still exact to ~its square) rather than failing the job.
fn eigenpairs<I: Index>(
    k0: SparseColMatRef<'_, I, f64>,
    system: &FineSystem,
    shifted: (f64, &SparseCholesky),
    opts: &EigenOptions,
    profile: &mut ModalProfile,
    cancelled: &dyn Fn() -> bool,
) -> Result<EigenPairs, EigenError> {
    let (shift, factor) = shifted;
    let solve = |opts: &EigenOptions| {
        lowest_eigenpairs_cancellable(
            k0,
            system.mass.as_ref(),
            shift,
            &|x: &mut [f64], ncols: usize| match ncols {
                1 => factor.solve_in_place(x),
                _ => factor.solve_block_in_place(x, ncols),
            },
            opts,
            cancelled,
        )
    };
    profile.runs += 1;
    match solve(opts) {
        Err(EigenError::NotConverged { residuals, .. })
            if opts.tol < STALLED_TOL && residuals.iter().all(|&r| r <= STALLED_TOL) =>
        {
            profile.runs += 1;
            solve(&EigenOptions {
                tol: STALLED_TOL,
                ..opts.clone()
            })
        }
        r => r,
    }
}

/// [`modal_basis_cancellable`] with the factor of K0 − σM given (`shifted`:
/// σ and the factor; `cost`: the factorisations it took and their seconds).
pub fn modal_basis_with_factor(
    system: &FineSystem,
    options: &ModalOptions,
    shifted: (f64, SparseCholesky),
    cost: (usize, f64),
    cancelled: &dyn Fn() -> bool,
) -> Result<(ModalBasis, SparseCholesky), ModalError> {
    modal_basis_with_k0(system.stiffness.as_ref(), system, options, shifted, cost, cancelled)
}

/// [`modal_basis_with_factor`] with K0 given apart (`k0`, the same matrix;
/// e.g. [`crate::fem::narrow`]'s with 32-bit indices while
/// `system.stiffness` is released): the same products, the same basis to
/// the last bit.
pub fn modal_basis_with_k0<I: Index>(
    k0: SparseColMatRef<'_, I, f64>,
    system: &FineSystem,
    options: &ModalOptions,
    shifted: (f64, SparseCholesky),
    cost: (usize, f64),
    cancelled: &dyn Fn() -> bool,
) -> Result<(ModalBasis, SparseCholesky), ModalError> {
    let (shift, factor) = shifted;
    let (factorizations, factorization_s) = cost;
    let n = system.dofs.num_free();
    let expected_rigid = expected_rigid_modes(&system.model.mesh, &system.dofs);
    let mut profile = ModalProfile {
        symbolic: factor.symbolic_profile().clone(),
        factorizations,
        numeric_s: factorization_s,
        ..ModalProfile::default()
    };
    let t1 = Instant::now();
    let mut request = (options.modes + expected_rigid + 2).min(n.saturating_sub(1)).max(1);
    loop {
        if options.modes + expected_rigid > n {
            return Err(ModalError::TooManyModes {
                requested: options.modes,
                available: n.saturating_sub(expected_rigid),
            });
        }
        let opts = EigenOptions {
            count: request,
            shift: Some(shift),
            tol: options.tol,
            ..EigenOptions::default()
        };
        let pairs = eigenpairs(k0, system, (shift, &factor), &opts, &mut profile, cancelled)?;
        profile.lanczos.add(&pairs.profile);
        let top = pairs.values.iter().fold(0.0f64, |m, &l| m.max(l.abs()));
        let is_rigid = |l: f64| l.abs() <= RIGID_RELATIVE * top.max(f64::MIN_POSITIVE);
        let elastic: Vec<usize> = (0..pairs.values.len())
            .filter(|&i| !is_rigid(pairs.values[i]))
            .collect();
        if elastic.len() < options.modes {
            if request >= n.saturating_sub(1) {
                return Err(ModalError::TooManyModes {
                    requested: options.modes,
                    available: elastic.len(),
                });
            }
            request = (request + 6).min(n - 1);
            continue;
        }
        if let Some(&bad) = pairs.values.iter().find(|&&l| l < 0.0 && !is_rigid(l)) {
            return Err(ModalError::Invalid {
                stage: "modal analysis",
                reason: format!("negative eigenvalue {bad:e}: K0 is indefinite"),
            });
        }
        let rigid = (0..pairs.values.len())
            .filter(|&i| is_rigid(pairs.values[i]))
            .map(|i| pairs.vectors[i].clone())
            .collect();
        let keep = &elastic[..options.modes];
        let basis = ModalBasis {
            eigenvalues: keep.iter().map(|&i| pairs.values[i]).collect(),
            modes: keep.iter().map(|&i| system.dofs.extend(&pairs.vectors[i])).collect(),
            residuals: keep.iter().map(|&i| pairs.residuals[i]).collect(),
            rigid,
            shift,
            factorization_s,
            iteration_s: t1.elapsed().as_secs_f64(),
            profile: ModalProfile {
                solves: factor.solve_stats(),
                ..profile
            },
        };
        return Ok((basis, factor));
    }
}
