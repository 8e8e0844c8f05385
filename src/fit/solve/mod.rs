//! Constrained least-squares solvers for the per-element elasticity-tensor fit.
//!
//! The symmetric 6x6 Voigt tensor `C` is parameterised by the 21-vector `c` in Frobenius-isometric
//! coordinates (`c = [C00..C55, sqrt(2) C_kl for k<l row-major]`, see [`UNKNOWN_ENTRIES`]), so that
//! `||c||_2 = ||C||_F` and the basis matrices `E_a` (with `C = sum_a c_a E_a`) are orthonormal.
//!
//! All modes minimise `f(c) = 1/2 c^T H c - g^T c + tikhonov/2 ||c - prior||^2` on an internally
//! normalised copy of the problem (`c = s x` with `s = ||prior||`, `f = sigma * phi` with
//! `sigma = s^2 ||H + t I||_F`), so every tolerance is relative and the result scales exactly with
//! the units of `H`, `g`, `prior` and `floor`.
//!
//! - `coordinates`: C <-> the 21-vector `c`.
//! - `scaling`: the normalised problem, its checks and the solution record.
//! - `pseudo_inverse`: the least-norm unconstrained minimiser.
//! - `barrier`: `spd` by a primal log-barrier interior-point method.
//! - `paper`: the paper's constraints by NLopt SLSQP and an active-set polish.

mod barrier;
mod coordinates;
mod paper;
mod pseudo_inverse;
mod scaling;

use nalgebra::{Matrix6, SMatrix, SVector};

pub use coordinates::{UNKNOWN_ENTRIES, tensor_from_vector, vector_from_tensor};

use barrier::solve_barrier;
use coordinates::min_eig6;
use paper::{det_adj, solve_paper};
use scaling::{finish, prepare, stationarity};

pub type Vec21 = SVector<f64, 21>;
pub type Mat21 = SMatrix<f64, 21, 21>;

/// Paper mode: invertibility is imposed as `det(C / ||prior||) >= PAPER_DET_FLOOR`. Since every eigenvalue of
/// `C / ||prior||` is at most `||C|| / ||prior||` (about 1), this keeps `min eig(C) >~ 1e-12 ||prior||`, i.e. `C`
/// numerically invertible; a much smaller floor (e.g. `(1e-8)^6`) admits tensors that are singular to working
/// precision, because one tiny eigenvalue times five O(1) ones still exceeds it.
pub const PAPER_DET_FLOOR: f64 = 1e-12;

/// The quadratic fit problem (see module docs for the objective).
#[derive(Debug, Clone)]
pub struct QuadraticProblem {
    /// Symmetric PSD 21x21 Hessian (symmetrised internally; tiny negative eigenvalues are clipped).
    pub h: Mat21,
    pub g: Vec21,
    /// The volume-averaged fine tensor (SPD): feasible start and normalisation scale.
    pub prior: Vec21,
    /// `>= 0`: adds `tikhonov/2 ||c - prior||^2` to `f`.
    pub tikhonov: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Constraint {
    /// `C - floor I` positive semi-definite; `floor > 0` is absolute (same units as `C`).
    Spd {
        floor: f64,
    },
    /// The paper's constraints: every entry of `C` `>= 0` and `det(C) > 0` (invertible).
    Paper,
    None,
}

#[derive(Debug, Clone)]
pub struct FitSolution {
    pub c: Vec21,
    pub tensor: Matrix6<f64>,
    /// `f(c)` including the Tikhonov term and its constant.
    pub objective: f64,
    pub constraint_active: bool,
    /// Newton steps (Spd), objective evaluations (Paper), 0 for direct solves.
    pub iterations: usize,
    pub min_eigenvalue: f64,
    /// Condition number of `H + tikhonov I`, capped at `1/f64::EPSILON` (numerically singular).
    pub condition_number: f64,
    pub method: &'static str,
    /// Relative KKT residual (stationarity, dual feasibility and complementarity; see each mode).
    pub kkt_residual: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{method} did not converge after {iterations} iterations: {reason}")]
    NotConverged {
        method: &'static str,
        iterations: usize,
        reason: String,
    },
    #[error("infeasible or invalid problem: {reason}")]
    Infeasible { reason: String },
    #[error("non-finite {what}")]
    NonFinite { what: String },
}

pub(super) fn non_finite(what: &str) -> FitError {
    FitError::NonFinite { what: what.into() }
}

pub(super) fn infeasible(reason: String) -> FitError {
    FitError::Infeasible { reason }
}

pub(super) fn not_converged(method: &'static str, iterations: usize, reason: &str) -> FitError {
    FitError::NotConverged {
        method,
        iterations,
        reason: reason.into(),
    }
}

/// Minimise `f` (see module docs) subject to `constraint`.
///
/// * `None`: least-norm unconstrained minimiser (symmetric eigendecomposition / pseudo-inverse with a
///   relative cutoff of 1e-12), `method = "pseudo-inverse"`.
/// * `Spd { floor }`: the unconstrained minimiser if `C >= floor I` already (`method = "unconstrained"`,
///   inactive); otherwise a primal log-barrier interior-point method, `method = "log-barrier"`.
///   NLopt is not used here on purpose: it has no semidefinite constraints, expressing the constraint as
///   `min eig(C) >= floor` is nonsmooth where the smallest eigenvalue is multiple (the typical situation at
///   the solution, e.g. eigenvalue clipping), and SLSQP gives no optimality guarantee. The barrier problem
///   `phi(x) - mu log det(C - floor I)` is self-concordant, so damped Newton on the 21 variables converges
///   globally and quadratically; each `mu` stage (decreased by 10) takes a few steps of a 21x21 Cholesky,
///   about 30-100 steps overall, and the duality gap `6 mu` certifies optimality.
///   `kkt_residual` = max(relative dual infeasibility `max(0, -min eig Z) / ||Z||`, relative complementarity
///   `|<Z, X>| / (||Z|| ||X||)`) with the dual `Z = mat(grad f(c))` (the exact multiplier at the optimum; the
///   barrier's `mu X^-1` converges to it) and `X = C - floor I`; primal feasibility holds strictly.
/// * `Paper`: entries `>= 0` (bounds) and `det(C/||prior||) >= PAPER_DET_FLOOR`, by NLopt SLSQP from `prior`
///   clipped to `>= 0`, followed by an exact solve on the free set; `method = "slsqp"` (or
///   `"unconstrained"` when the unconstrained minimiser is feasible). The det constraint makes the feasible
///   set non-convex, so in the rare case where it is active the result is a local optimum; `C` is not
///   guaranteed positive definite (see `min_eigenvalue`). `kkt_residual` is the relative bound-constrained
///   KKT residual (with a least-squares multiplier for the det constraint when it is active).
pub fn solve(problem: &QuadraticProblem, constraint: &Constraint) -> Result<FitSolution, FitError> {
    let sc = prepare(problem)?;
    let x_unc = sc.unconstrained();
    let unc = |method| finish(problem, &sc, (x_unc, method, false, 0, stationarity(&sc, &x_unc)));
    match *constraint {
        Constraint::None => unc("pseudo-inverse"),
        Constraint::Spd { floor } => {
            if !floor.is_finite() {
                return Err(non_finite("floor"));
            }
            if floor <= 0.0 {
                return Err(infeasible(format!("Spd floor = {floor} must be > 0")));
            }
            let fl = floor / sc.s;
            if min_eig6(&tensor_from_vector(&x_unc)) >= fl {
                return unc("unconstrained");
            }
            let (x, iters, kkt) = solve_barrier(&sc, fl, &x_unc)?;
            let active = min_eig6(&tensor_from_vector(&x)) - fl <= 1e-6 * fl.max(x.norm());
            finish(problem, &sc, (x, "log-barrier", active, iters, kkt))
        }
        Constraint::Paper => {
            if x_unc.iter().all(|&v| v >= 0.0) && det_adj(&x_unc).0 >= PAPER_DET_FLOOR {
                return unc("unconstrained");
            }
            let (x, iters, active, kkt) = solve_paper(&sc, PAPER_DET_FLOOR)?;
            finish(problem, &sc, (x, "slsqp", active, iters, kkt))
        }
    }
}

#[cfg(test)]
mod tests;
