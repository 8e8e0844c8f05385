//! Newton's method on an energy over the free DOFs of a `Level`, shared by
//! statics (Π = W − fᵀu) and backward Euler (the incremental potential).
//!
//! Each iteration factors the Hessian with the level's symbolic analysis. If
//! the Cholesky fails (the tangent is indefinite), the Hessian is rebuilt
//! with every element stiffness projected onto the PSD cone, and the solve
//! keeps projecting until it ends; if even that fails, a growing multiple of
//! the mean diagonal is added. The step is then a descent direction and a
//! backtracking line search (Armijo on the energy; once energy differences
//! are at roundoff, a decrease of the residual norm) makes every accepted
//! step decrease the energy.

use super::settings::NewtonOptions;
use super::system::Level;
use crate::fem::{CholeskyError, SparseCholesky, SymmetricSparse};
use crate::linalg::{dot, norm};

/// The roundoff floor's factor: bar-sag's residuals stall at 2-25 times
/// ε ‖diag K‖₂ × extent at loads of 1e-5..1e-6 g (tests/newton_floor.rs);
/// at 1 g the floor is a tenth of the relative tolerance.
const ROUNDOFF: f64 = 256.0;

/// An energy, its gradient on the free DOFs and the magnitude of its terms.
pub(crate) struct Eval {
    pub value: f64,
    /// Sum of the magnitudes of the energy's terms (for roundoff tests).
    pub value_scale: f64,
    pub gradient: Vec<f64>,
    /// The tolerance scale of `NewtonOptions::rtol`.
    pub scale: f64,
}

pub(crate) trait Objective {
    /// At the full DOF vector `u`.
    fn evaluate(&self, u: &[f64]) -> Eval;
    /// The Hessian at `u` on the level's pattern, element stiffnesses
    /// projected onto the PSD cone when `project`.
    fn hessian(&self, u: &[f64], project: bool, out: &mut SymmetricSparse);
}

/// Counters of one solve.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Outcome {
    pub iterations: usize,
    /// Factorisations that needed the PSD projection.
    pub projected: usize,
    /// Factorisations that needed a diagonal shift on top.
    pub regularized: usize,
    pub factorizations: usize,
    /// Last residual norm.
    pub residual: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Failure {
    NotConverged,
    NonFinite,
    Factorization(String),
}

/// A factorisation already computed for the first iteration.
pub(crate) struct Prefactored {
    pub factor: SparseCholesky,
    pub projected: bool,
    pub regularized: bool,
}

/// Factors the Hessian that `assemble(project, out)` builds: unprojected
/// first unless `project`, then projected, then shifted.
pub(crate) fn factor_with_fallback(
    level: &Level,
    work: &mut SymmetricSparse,
    mut assemble: impl FnMut(bool, &mut SymmetricSparse),
    project: bool,
    out: &mut Outcome,
) -> Result<Prefactored, Failure> {
    let mut projected = project;
    assemble(projected, work);
    out.factorizations += 1;
    let mut result = SparseCholesky::factor(&level.symbolic, work);
    if matches!(result, Err(CholeskyError::NotPositiveDefinite { .. })) && !projected {
        projected = true;
        assemble(true, work);
        out.factorizations += 1;
        result = SparseCholesky::factor(&level.symbolic, work);
    }
    let mut regularized = false;
    if matches!(result, Err(CholeskyError::NotPositiveDefinite { .. })) {
        let diag = diagonal_slots(work);
        let mean = diag.iter().map(|&s| work.val()[s].abs()).sum::<f64>() / diag.len().max(1) as f64;
        let mut shift = 1e-8 * mean;
        let base: Vec<f64> = diag.iter().map(|&s| work.val()[s]).collect();
        for _ in 0..5 {
            for (&s, &b) in diag.iter().zip(&base) {
                work.val_mut()[s] = b + shift;
            }
            out.factorizations += 1;
            result = SparseCholesky::factor(&level.symbolic, work);
            regularized = true;
            if result.is_ok() {
                break;
            }
            shift *= 100.0;
        }
    }
    match result {
        Ok(factor) => Ok(Prefactored {
            factor,
            projected,
            regularized,
        }),
        Err(e) => Err(Failure::Factorization(e.to_string())),
    }
}

fn diagonal_slots(a: &SymmetricSparse) -> Vec<usize> {
    let col_ptr = a.symbolic().col_ptr();
    (0..a.ncols())
        .map(|j| {
            let rows = a.symbolic().row_idx_of_col_raw(j);
            col_ptr[j] + rows.iter().position(|&r| r == j).expect("diagonal in pattern")
        })
        .collect()
}

/// Minimises `obj` over the free DOFs of `level`, starting from (and
/// updating) the full vector `u`; constrained entries of `u` stay as given.
///
/// `factor` is the factorisation to start with (none: factor at `u`). With
/// `reuse`, a factorisation is kept for later iterations (and, through
/// `factor`, later solves: a chord / lagged Newton method) while each
/// iteration contracts the residual by `opts.contraction` or better;
/// without, every iteration refactors (Newton's method).
pub(crate) fn minimise(
    obj: &impl Objective,
    level: &Level,
    u: &mut [f64],
    opts: &NewtonOptions,
    work: &mut SymmetricSparse,
    factor: &mut Option<SparseCholesky>,
    reuse: bool,
) -> (Outcome, Result<(), Failure>) {
    let mut out = Outcome::default();
    let mut ev = obj.evaluate(u);
    let mut trial = u.to_vec();
    if !reuse {
        *factor = None;
    }
    // the roundoff floor (see `NewtonOptions::atol`), once a tangent is known
    let mut floor = 0.0;
    loop {
        let r = norm(&ev.gradient);
        out.residual = r;
        if !r.is_finite() || !ev.value.is_finite() {
            return (out, Err(Failure::NonFinite));
        }
        if r <= opts.rtol * ev.scale + opts.atol + floor {
            return (out, Ok(()));
        }
        if out.iterations >= opts.max_iterations {
            return (out, Err(Failure::NotConverged));
        }
        let fresh = factor.is_none();
        if fresh {
            match factor_with_fallback(level, work, |p, m| obj.hessian(u, p, m), false, &mut out) {
                Ok(p) => {
                    out.projected += p.projected as usize;
                    out.regularized += p.regularized as usize;
                    *factor = Some(p.factor);
                    if floor == 0.0 {
                        let diag: f64 = diagonal_slots(work).iter().map(|&s| work.val()[s].powi(2)).sum();
                        floor = ROUNDOFF * f64::EPSILON * diag.sqrt() * level.extent;
                        if r <= opts.rtol * ev.scale + opts.atol + floor {
                            return (out, Ok(()));
                        }
                    }
                }
                Err(f) => return (out, Err(f)),
            }
        }
        out.iterations += 1;
        let mut d = ev.gradient.clone();
        factor.as_ref().expect("factored").solve_in_place(&mut d);
        d.iter_mut().for_each(|x| *x = -*x);
        if d.iter().any(|x| !x.is_finite()) {
            return (out, Err(Failure::NonFinite));
        }
        let slope = dot(&ev.gradient, &d);
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..=opts.max_line_search {
            trial.copy_from_slice(u);
            for (k, dk) in d.iter().enumerate() {
                trial[level.dofs.full_index(k)] += alpha * dk;
            }
            let next = obj.evaluate(&trial);
            let finite = next.value.is_finite() && next.gradient.iter().all(|x| x.is_finite());
            let armijo = next.value <= ev.value + 1e-4 * alpha * slope;
            let roundoff = next.value - ev.value <= 1e-12 * ev.value_scale.max(next.value_scale);
            if finite && (armijo || (roundoff && norm(&next.gradient) < r)) {
                accepted = Some(next);
                break;
            }
            alpha *= 0.5;
        }
        match accepted {
            Some(next) => {
                let slow = alpha < 1.0 || norm(&next.gradient) > opts.contraction * r;
                if !reuse || slow {
                    *factor = None;
                }
                u.copy_from_slice(&trial);
                ev = next;
            }
            // a stale factorisation may be the culprit: refactor and retry
            None if !fresh => *factor = None,
            None => return (out, Err(Failure::NotConverged)),
        }
    }
}
