//! One coarse element's constrained fit and its report.

use nalgebra::SymmetricEigen;
use serde::{Deserialize, Serialize};

use super::options::Constraint;
use super::samples::NormalEquations;
use super::solve::{self, QuadraticProblem, vector_from_tensor};
use crate::material::ElasticityTensor;

/// Tikhonov weight relative to the mean diagonal of the normal matrix: small
/// enough not to bias directions the data determines, large enough to pin
/// the directions it does not (rank-deficient elements) to the prior.
pub const TIKHONOV_RELATIVE: f64 = 1e-4;

/// Eigenvalues of the normal matrix below this fraction of the largest do
/// not count toward the design rank.
const RANK_RELATIVE: f64 = 1e-10;

/// What every coarse element reports about its fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// sqrt(Σ w (a·c − b)²) / sqrt(Σ w b²); null when there are no samples.
    pub relative_residual: Option<f64>,
    /// The same residual of the prior (the volume-averaged fine tensor):
    /// how much the fit improves on plain averaging.
    pub prior_relative_residual: Option<f64>,
    /// Rank of the weighted design matrix (of 21).
    pub design_rank: usize,
    /// Its condition number σ_max/σ_min; null when rank-deficient.
    pub design_condition: Option<f64>,
    pub min_eigenvalue: f64,
    /// λ_max/λ_min of C (null when C is not positive definite).
    pub condition_number: Option<f64>,
    pub constraint_active: bool,
    /// Absolute weight of the pull toward the prior.
    pub tikhonov_weight: f64,
    /// The eigenvalue floor of `spd` (0 otherwise).
    pub eigenvalue_floor: f64,
    pub samples: usize,
    /// How C was obtained: by the solver ("unconstrained", "pseudo-inverse",
    /// "log-barrier", "slsqp"; see `solve::solve`) or as a baseline
    /// ("average", "kharevych", "void").
    pub method: String,
}

/// Eigen-summary of a tensor (Mandel form, frame-independent): (min
/// eigenvalue, condition number if positive definite).
pub fn spectrum(c: &ElasticityTensor) -> (f64, Option<f64>) {
    let ev = c.eigenvalues();
    let (min, max) = (ev[0], ev[5]);
    (min, (min > 0.0).then(|| max / min))
}

/// Fits C on one element. `prior` is the tensor unexcited directions fall
/// back to (SPD: the harmonic or the volume-averaged fine tensor),
/// `floor` the `spd` eigenvalue floor. The unknowns are the Mandel form Ĉ
/// (rows from Mandel strains, see `samples`), so the Tikhonov norm and the
/// floor Ĉ ⪰ εI do not depend on the frame; the paper's sign constraints
/// are unaffected (Ĉ and C have the same signs entry by entry).
pub fn fit_element(
    ne: &NormalEquations,
    prior: &ElasticityTensor,
    floor: f64,
    constraint: Constraint,
    tikhonov_relative: f64,
) -> Result<(ElasticityTensor, FitReport), solve::FitError> {
    let ev = SymmetricEigen::new(ne.h).eigenvalues;
    let (max, min) = (ev.max(), ev.min());
    let rank = ev.iter().filter(|&&l| l > RANK_RELATIVE * max).count();
    let design_condition = (rank == 21 && min > 0.0).then(|| (max / min).sqrt());
    let tikhonov = tikhonov_relative * ne.h.trace() / 21.0;
    // With no data at all, the pull alone decides: unit weight.
    let tikhonov = if tikhonov > 0.0 { tikhonov } else { 1.0 };
    let problem = QuadraticProblem {
        h: ne.h,
        g: ne.g,
        prior: vector_from_tensor(&prior.to_mandel()),
        tikhonov,
    };
    let mode = match constraint {
        Constraint::Spd => solve::Constraint::Spd { floor },
        Constraint::Paper => solve::Constraint::Paper,
        Constraint::None => solve::Constraint::None,
    };
    let sol = solve::solve(&problem, &mode)?;
    let relative = |c: &nalgebra::SVector<f64, 21>| {
        (ne.target_norm2 > 0.0).then(|| (ne.weighted_residual2(c) / ne.target_norm2).sqrt())
    };
    let relative_residual = relative(&sol.c);
    let prior_relative_residual = relative(&problem.prior);
    let tensor = ElasticityTensor::from_mandel(&sol.tensor);
    let (min_eigenvalue, condition_number) = spectrum(&tensor);
    Ok((
        tensor,
        FitReport {
            relative_residual,
            prior_relative_residual,
            design_rank: rank,
            design_condition,
            min_eigenvalue,
            condition_number,
            constraint_active: sol.constraint_active,
            tikhonov_weight: tikhonov,
            eigenvalue_floor: if matches!(constraint, Constraint::Spd) {
                floor
            } else {
                0.0
            },
            samples: ne.samples,
            method: sol.method.to_string(),
        },
    ))
}
