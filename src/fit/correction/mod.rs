//! The global, dynamics-aware correction after the local fits
//! (`method.correction = "spectral"`).
//!
//! Local energy matching does not by itself make the coarse spectrum right:
//! the coarse model finds softer deformation paths than the sampled fine
//! modes it was fitted on. This stage moves every coarse tensor so that the
//! coarse model's lowest eigenvalues match the fine ones (MAC-paired) *and*
//! the Rayleigh quotient of every sampled fine mode matches its fine
//! eigenvalue (the shape term: together they say "the coarse mode is the
//! fine mode", and eigenvalues alone overfit, DESIGN.md's prototype).
//!
//! Parameterisation (frame-independent, SPD by construction): per element,
//! Ĉ = S exp(X) S with S = Ĉ_cur^½ (Mandel form) and X symmetric, either a
//! full tensor (21 unknowns) or a multiple of the identity (1 unknown, the
//! scalar of dynamics-aware coarsening). The pull toward the local fit is
//! the affine-invariant distance ‖log(Ĉ_loc^-½ Ĉ Ĉ_loc^-½)‖_F², volume
//! weighted, so the nonlinear behaviour the modal derivatives fitted is
//! kept where the spectrum does not ask for a change.
//!
//! Solver: Levenberg–Marquardt on the residuals (λ_c/λ_f − 1, RQ/λ_f − 1)
//! with analytic derivatives (dλ = φᵀ dK φ; M is fixed), each step solved in
//! the small dual space (residuals x residuals), re-pairing modes by MAC at
//! every evaluation.

use nalgebra::{DMatrix, DVector, Matrix6, SymmetricEigen};
use serde::{Deserialize, Serialize};

use rayon::prelude::*;

use super::coarse_spectrum::CoarseSystem;
use super::solve::vector_from_tensor;
use crate::mesh::{ShapeGradients, TetMesh};
use crate::modal::ModalError;
use residuals::{Evaluation, evaluate, jacobian_transposed};

mod residuals;

/// What may change per element.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CorrectionBasis {
    /// X any symmetric 6x6: 21 unknowns per element.
    #[default]
    Tensor,
    /// X = s I: the element's tensor scaled as a whole.
    Scale,
}

#[derive(Clone, Debug)]
pub struct CorrectionOptions {
    /// Fine modes (lowest first) the correction is trained on.
    pub modes: usize,
    pub basis: CorrectionBasis,
    /// μ: weight of the pull toward the local fit.
    pub regularization: f64,
    /// Weight of the Rayleigh-quotient (shape) term; 0 = eigenvalues only.
    pub shape_weight: f64,
    /// Weight of the unit-gravity terms.
    pub static_weight: f64,
    /// Weight of the unit-gravity responses' rows projected on the fine
    /// modes, on the fine mesh ([`ModeProjections`]; they need the
    /// unit-gravity terms' data).
    pub response_weight: f64,
    pub max_iterations: usize,
}

impl Default for CorrectionOptions {
    fn default() -> Self {
        Self {
            modes: 10,
            basis: CorrectionBasis::Tensor,
            regularization: DEFAULT_REGULARIZATION,
            shape_weight: 1.0,
            static_weight: 1.0,
            response_weight: DEFAULT_RESPONSE_WEIGHT,
            max_iterations: DEFAULT_CORRECTION_ITERATIONS,
        }
    }
}

pub const DEFAULT_REGULARIZATION: f64 = 1e-2;

/// `response_weight` by default (README, "Where the coarse responses go").
pub const DEFAULT_RESPONSE_WEIGHT: f64 = 1.0;

/// A cap, not the stopping rule (CONVERGED_STEPS steps in a row lowering the
/// objective by less than CONVERGED_DECREASE end the loop): bar-swing converges in 17 iterations,
/// but the harder scenes were still descending at the former caps of 30
/// (contrast-10000: freq_err max 6.5 % at 30 iterations, 2.3 % at 100;
/// dragon-5x5x5: 5.3 % and 1.4 %) and 100 (layers tilted to (1, 1, 1) at
/// contrast 1e4 and ν 0.49: 4.9 / 8.1 % at 100, converged at 171 with
/// 3.8 / 6.3 %; inclusions at contrast 1e4 filling 40 %: 5.7 / 10.8 % and
/// 3.8 / 7.0 % at 244). A scene that converges costs nothing more.
pub const DEFAULT_CORRECTION_ITERATIONS: usize = 300;

/// Largest spectral norm of one element's log-change in one step (a trust
/// region per element: exp(1) ≈ 2.7x per step at most).
const MAX_STEP_LOG: f64 = 1.0;

/// Relative residual of the coarse eigenpairs of the first and the last
/// evaluation (the report's): eigenvalues are then exact to ~1e-12
/// (quadratic in the residual).
pub(super) const REPORT_TOL: f64 = 1e-6;

/// ... and of the trial evaluations in between: their eigenvalues are still
/// exact to ~1e-8, far below the objective changes the iteration acts on
/// (its convergence test is a 1e-3 relative decrease of an objective of
/// ~1e-2), and the Lanczos run stops earlier.
const TRIAL_TOL: f64 = 1e-4;

/// An accepted step that lowers the objective by less than this fraction
/// ends the loop. Not looser: the iteration has plateaus (bar-swing: 0.4 %
/// at iteration 7, then 31 % at the next), and 1e-2 stopped there with the
/// frequency errors twice as large (0.64 % mean instead of 0.29 %).
const CONVERGED_DECREASE: f64 = 1e-3;

/// ... twice in a row: one small step is a plateau as often as the end.
/// Measured on 14 scenes: contrast-1000 stopped on one at iteration 19
/// (objective 0.43, freq_err max 6.9 %, a mode paired at MAC 0.46) and
/// goes on to 55 (0.066, 1.7 %, every MAC above 0.96); bar-swing takes one
/// iteration more (20), the others move by at most 0.1 points.
const CONVERGED_STEPS: usize = 2;

/// What the correction did (result diagnostics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CorrectionReport {
    pub basis: CorrectionBasis,
    /// Fine modes with eigenvalue rows (and MAC partners).
    pub trained_modes: usize,
    /// Fine modes with Rayleigh-quotient rows: the trained ones and the
    /// shape-only ones above them (`CorrectionProblem::frequency_modes`).
    #[serde(default)]
    pub shape_modes: usize,
    pub iterations: usize,
    pub evaluations: usize,
    pub objective_initial: f64,
    pub objective_final: f64,
    /// Per trained mode: |f_c/f_f − 1| of its MAC partner, before and after.
    pub frequency_error_before: Vec<f64>,
    pub frequency_error_after: Vec<f64>,
    /// Per trained mode: the MAC of its partner after the correction.
    pub mac_after: Vec<f64>,
    /// Per shape mode: |RQ/λ_f − 1| of the sampled fine mode, before/after.
    pub shape_error_before: Vec<f64>,
    pub shape_error_after: Vec<f64>,
    /// Per unit-gravity load: |c_coarse/c_fine − 1| of the compliance,
    /// before and after.
    pub compliance_error_before: Vec<f64>,
    pub compliance_error_after: Vec<f64>,
    /// With response rows: the RMS over three M-orthonormal unit-gravity
    /// loads of their coarse-minus-fine response projected on the trained
    /// fine modes, relative to the fine response (0: the coarse responses
    /// project on the fine modes exactly as the fine ones), before/after.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response_error_before: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response_error_after: Option<f64>,
    /// Affine-invariant distance of each element's tensor from its local
    /// fit: median and max over elements.
    pub log_change_median: f64,
    pub log_change_max: f64,
    pub stop: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CorrectionError {
    #[error("correction: coarse modal analysis failed: {0}")]
    Modal(#[from] ModalError),
    #[error("correction: {0}")]
    Invalid(String),
    #[error("correction skipped: {0}")]
    NotApplicable(String),
    #[error("cancelled during correction")]
    Cancelled,
}

/// The problem's fixed data.
pub struct CorrectionProblem<'a> {
    pub mesh: &'a TetMesh,
    pub shape: &'a [ShapeGradients],
    pub densities: &'a [f64],
    pub fixed: &'a [usize],
    /// Fine eigenvalues (ascending) and the fine modes sampled at the coarse
    /// vertices (full coarse DOF vectors): the trained ones, then any
    /// shape-only ones.
    pub fine_eigenvalues: &'a [f64],
    pub sampled_modes: &'a [Vec<f64>],
    /// How many of them (the first) get eigenvalue rows, paired with a
    /// coarse mode by MAC; every sampled mode gets a Rayleigh-quotient
    /// row. The modes above need no coarse eigenpair (the coarse spectrum
    /// is computed for these alone), so they cost a shape row each.
    pub frequency_modes: usize,
    /// The fine unit-gravity responses sampled at the coarse vertices.
    pub gravity: Option<&'a SampledGravity>,
}

/// The fine responses to unit gravity along x, y, z, seen by the coarse mesh.
pub struct SampledGravity {
    /// Full coarse DOF vectors.
    pub sampled: Vec<Vec<f64>>,
    /// The fine compliance matrix G_ab = f_aᵀ u_b.
    pub compliance: nalgebra::Matrix3<f64>,
    /// What the response rows compare, taken on the fine mesh.
    pub projections: ModeProjections,
}

/// The fine unit-gravity responses u_a projected on the fine modes φ_k,
/// all on the fine mesh: a coarse field enters through its interpolation P
/// at the fine vertices, so coarse vertices outside the body (an embedded
/// grid's) carry no extrapolated target. With q_k = Pᵀ M_f φ_k the
/// projection of a coarse response ũ is q_kᵀ ũ = φ_kᵀ M_f (P ũ), exactly
/// the fine inner product.
pub struct ModeProjections {
    /// q_k = Pᵀ M_f φ_k for the trained modes, full coarse DOF vectors.
    pub mode_loads: Vec<Vec<f64>>,
    /// φ_kᵀ M_f u_a, per trained mode k, for a = x, y, z.
    pub fine: Vec<[f64; 3]>,
    /// u_aᵀ M_f u_b: the responses' mass Gram, which whitens the loads.
    pub gram: nalgebra::Matrix3<f64>,
}

fn unknowns(basis: CorrectionBasis) -> usize {
    match basis {
        CorrectionBasis::Tensor => 21,
        CorrectionBasis::Scale => 1,
    }
}

/// Coordinates of the symmetric G in the basis of X (Frobenius inner products).
fn coords(basis: CorrectionBasis, g: &Matrix6<f64>) -> Vec<f64> {
    match basis {
        CorrectionBasis::Tensor => vector_from_tensor(g).iter().copied().collect(),
        CorrectionBasis::Scale => vec![g.trace() / 6f64.sqrt()],
    }
}

/// X from its coordinates.
fn tensor_of(basis: CorrectionBasis, x: &[f64]) -> Matrix6<f64> {
    match basis {
        CorrectionBasis::Tensor => {
            super::solve::tensor_from_vector(&nalgebra::SVector::<f64, 21>::from_column_slice(x))
        }
        CorrectionBasis::Scale => Matrix6::identity() * (x[0] / 6f64.sqrt()),
    }
}

fn sym_fn(m: &Matrix6<f64>, f: impl Fn(f64) -> f64) -> Matrix6<f64> {
    let e = SymmetricEigen::new((m + m.transpose()) * 0.5);
    let d = Matrix6::from_diagonal(&e.eigenvalues.map(f));
    e.eigenvectors * d * e.eigenvectors.transpose()
}

/// Volume weights of the pull (sum 1).
fn weights(shape: &[ShapeGradients]) -> Vec<f64> {
    let total: f64 = shape.iter().map(|s| s.volume).sum();
    shape.iter().map(|s| s.volume / total).collect()
}

/// log(S Ĉ_loc⁻¹ S): where the local fit is, seen from the current tensor
/// (its norm is the affine-invariant distance).
fn log_from_local(root: &Matrix6<f64>, local_inv: &Matrix6<f64>) -> Matrix6<f64> {
    sym_fn(&(root * local_inv * root), f64::ln)
}

/// An accepted point of the iteration with what every step from it reuses.
struct Point {
    eval: Evaluation,
    tensors: Vec<Matrix6<f64>>,
    roots: Vec<Matrix6<f64>>,
    /// Coordinates of log(S Ĉ_loc⁻¹ S) (element-major) and μ‖·‖²_w.
    log_local: Vec<f64>,
    regularization: f64,
    objective: f64,
    /// Jᵀ, J W⁻¹ Jᵀ and J l.
    jt: DMatrix<f64>,
    gram: DMatrix<f64>,
    jl: DVector<f64>,
}

/// What the end of the iteration needs of an accepted point it may return to.
struct Best {
    objective: f64,
    tensors: Vec<Matrix6<f64>>,
    roots: Vec<Matrix6<f64>>,
    regularization: f64,
    held: Vec<Option<usize>>,
}

impl Best {
    fn of(p: &Point) -> Self {
        Self {
            objective: p.objective,
            tensors: p.tensors.clone(),
            roots: p.roots.clone(),
            regularization: p.regularization,
            held: p.eval.weak_partners(),
        }
    }
}

/// Corrects `tensors` (Mandel form, one per coarse element, SPD) in place.
pub fn correct(
    problem: &CorrectionProblem,
    tensors: &mut [Matrix6<f64>],
    options: &CorrectionOptions,
    progress: &(dyn Fn(f64) + Sync),
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<CorrectionReport, CorrectionError> {
    let ne = tensors.len();
    if problem.shape.len() != ne
        || problem.sampled_modes.len() != problem.fine_eigenvalues.len()
        || !(1..=problem.sampled_modes.len()).contains(&problem.frequency_modes)
    {
        return Err(CorrectionError::Invalid("inconsistent problem sizes".into()));
    }
    let problem = matchable(problem)?;
    let lm = Lm {
        w: weights(problem.shape),
        system: CoarseSystem::new(problem.mesh, tensors, problem.densities, problem.fixed)?,
        problem,
        options,
        k: unknowns(options.basis),
        ne,
        local_inv: tensors.par_iter().map(|c| sym_fn(c, |x| 1.0 / x)).collect(),
        mu: options.regularization,
    };
    let roots: Vec<Matrix6<f64>> = tensors.par_iter().map(|c| sym_fn(c, f64::sqrt)).collect();
    let first = evaluate(&lm.problem, &lm.system, tensors, options, false, None)?;
    let first_logs = lm.logs_of(&roots);
    let mut current = lm.point(first, tensors.to_vec(), roots, first_logs);
    let mut report = CorrectionReport {
        basis: options.basis,
        trained_modes: lm.problem.frequency_modes,
        shape_modes: lm.problem.sampled_modes.len(),
        objective_initial: current.objective,
        frequency_error_before: current.eval.frequency_error.clone(),
        shape_error_before: current.eval.shape_error.clone(),
        compliance_error_before: current.eval.compliance_error.clone(),
        response_error_before: current.eval.response_error,
        evaluations: 1,
        ..CorrectionReport::default()
    };
    let mut damping = lm.mu.max(1e-6);
    let mut stop = "iteration cap".to_string();
    // the best accepted point by its own pairing's objective: each step is
    // judged on the partners it started from, so a re-pairing can leave
    // the iteration above a point it passed (dragon-3x3x3: 0.255 at
    // iteration 100, 0.262 at 300)
    let mut best: Option<Best> = None;
    // the progress the shrinking steps show (see `progress` below)
    let mut settled: f64 = 0.0;
    let mut small_steps = 0;
    for it in 0..options.max_iterations {
        if cancelled() {
            return Err(CorrectionError::Cancelled);
        }
        // the loop ends at the cap or once steps lower the objective by
        // less than CONVERGED_DECREASE: how far the steps have shrunk
        // toward that (on a log scale, never moving back) says more than
        // it / cap, which a scene that converges in 17 of 300 never nears
        progress((it as f64 / options.max_iterations as f64).max(settled));
        let f = current.objective;
        if f < 1e-14 {
            stop = "converged (objective at roundoff)".into();
            break;
        }
        let Some((next, judged)) = lm.next_point(&current, &mut damping, &mut report.evaluations)? else {
            stop = "no further decrease".into();
            break;
        };
        if next.objective > current.objective && best.as_ref().is_none_or(|b| current.objective < b.objective) {
            best = Some(Best::of(&current));
        }
        // on the partners the step was judged on (`evaluate`'s `held`): a
        // new pairing at the new point may raise or lower its objective
        let decrease = (f - judged) / f;
        if std::env::var_os("HOMOGENIZER_PROFILE").is_some() {
            eprintln!(
                "correction: iteration {it}, objective {judged:.4e} (own pairing {:.4e}), damping {damping:.1e}, evaluations {}",
                next.objective, report.evaluations
            );
        }
        current = next;
        report.iterations = it + 1;
        if decrease > 0.0 {
            settled = settled.max((decrease.ln() / CONVERGED_DECREASE.ln()).clamp(0.0, 0.99));
        }
        small_steps = if decrease < CONVERGED_DECREASE {
            small_steps + 1
        } else {
            0
        };
        if small_steps == CONVERGED_STEPS {
            stop = format!("converged (relative decrease < {CONVERGED_DECREASE:e}, {CONVERGED_STEPS} steps in a row)");
            break;
        }
    }
    let mut held = current.eval.weak_partners();
    if let Some(b) = best.filter(|b| b.objective < current.objective) {
        (current.tensors, current.roots, current.regularization, held) = (b.tensors, b.roots, b.regularization, b.held);
        stop.push_str(", the best point kept");
    }
    let (report, corrected) = lm.finish(report, current, held, stop)?;
    tensors.copy_from_slice(&corrected);
    Ok(report)
}

/// The problem restricted to the fine modes the coarse model can hold: a
/// coarse model with few DOFs cannot hold every fine mode, so the lowest it
/// can are matched (the report says how many).
fn matchable<'a>(problem: &CorrectionProblem<'a>) -> Result<CorrectionProblem<'a>, CorrectionError> {
    let free = crate::fem::DofMap::with_fixed_vertices(problem.mesh.num_vertices(), problem.fixed).num_free();
    let n_use = problem.sampled_modes.len().min(free.saturating_sub(7));
    if n_use == 0 {
        return Err(CorrectionError::NotApplicable(format!(
            "the coarse model has {free} free DOFs, too few for a spectral correction"
        )));
    }
    Ok(CorrectionProblem {
        fine_eigenvalues: &problem.fine_eigenvalues[..n_use],
        sampled_modes: &problem.sampled_modes[..n_use],
        frequency_modes: problem.frequency_modes.min(n_use),
        ..*problem
    })
}

/// The Levenberg–Marquardt iteration's fixed parts: the problem, the
/// coarse system, the unknowns per element (`k`), the pull's volume
/// weights `w`, its weight μ and the local fits' inverses.
struct Lm<'a> {
    problem: CorrectionProblem<'a>,
    system: CoarseSystem,
    options: &'a CorrectionOptions,
    k: usize,
    ne: usize,
    w: Vec<f64>,
    local_inv: Vec<Matrix6<f64>>,
    mu: f64,
}

impl Lm<'_> {
    /// log(S Ĉ_loc⁻¹ S) of every element.
    fn logs_of(&self, roots: &[Matrix6<f64>]) -> Vec<Matrix6<f64>> {
        roots
            .par_iter()
            .zip(&self.local_inv)
            .map(|(r, li)| log_from_local(r, li))
            .collect()
    }

    /// An accepted point: its regularizer and objective, Jᵀ, J W⁻¹ Jᵀ, J l.
    /// `logs`: log(S Ĉ_loc⁻¹ S) of every element, which the trial's
    /// regularizer already computed (one 6x6 eigen-decomposition each).
    fn point(
        &self,
        eval: Evaluation,
        tensors: Vec<Matrix6<f64>>,
        roots: Vec<Matrix6<f64>>,
        logs: Vec<Matrix6<f64>>,
    ) -> Point {
        let (k, w) = (self.k, &self.w);
        let mut log_local = vec![0.0; self.ne * k];
        let mut total = 0.0;
        for (p, lp) in logs.iter().enumerate() {
            total += w[p] * lp.norm_squared();
            log_local[p * k..(p + 1) * k].copy_from_slice(&coords(self.options.basis, lp));
        }
        let regularization = self.mu * total;
        let objective = eval.residuals.iter().map(|r| r * r).sum::<f64>() + regularization;
        let jt = jacobian_transposed(&self.problem, &eval, &roots, self.options.basis);
        let mut scaled = jt.clone();
        for (n, mut row) in scaled.row_iter_mut().enumerate() {
            row.scale_mut(1.0 / w[n / k].sqrt());
        }
        let gram = scaled.transpose() * &scaled;
        let jl = jt.transpose() * DVector::from_column_slice(&log_local);
        Point {
            eval,
            tensors,
            roots,
            log_local,
            regularization,
            objective,
            jt,
            gram,
            jl,
        }
    }

    /// The next accepted point from `current`: trial steps with growing
    /// damping until one lowers the objective on `current`'s partners (the
    /// damping then adapts to the gain ratio), with the objective it was
    /// judged by; None when the damping runs out first. The point itself
    /// carries its own MAC pairing.
    fn next_point(
        &self,
        current: &Point,
        damping: &mut f64,
        evaluations: &mut usize,
    ) -> Result<Option<(Point, f64)>, CorrectionError> {
        let (mu, f) = (self.mu, current.objective);
        while *damping < 1e8 {
            let Some((x, predicted)) = self.step(current, *damping) else {
                *damping *= 4.0;
                continue;
            };
            let trial: Vec<Matrix6<f64>> = x
                .par_chunks(self.k)
                .zip(&current.roots)
                .map(|(xp, root)| {
                    let c = root * sym_fn(&tensor_of(self.options.basis, xp), f64::exp) * root;
                    (c + c.transpose()) * 0.5
                })
                .collect();
            *evaluations += 1;
            let held = current.eval.weak_partners();
            let mut eval = match evaluate(&self.problem, &self.system, &trial, self.options, true, Some(&held)) {
                Ok(e) => e,
                Err(CorrectionError::Modal(_)) => {
                    *damping *= 4.0;
                    continue;
                }
                Err(e) => return Err(e),
            };
            // the regularizer first: a rejected trial needs no Jacobian
            let trial_roots: Vec<Matrix6<f64>> = trial.par_iter().map(|c| sym_fn(c, f64::sqrt)).collect();
            let trial_logs = self.logs_of(&trial_roots);
            let trial_regularization = mu
                * trial_logs
                    .iter()
                    .zip(&self.w)
                    .map(|(l, wp)| wp * l.norm_squared())
                    .sum::<f64>();
            let objective = |e: &Evaluation| e.residuals.iter().map(|r| r * r).sum::<f64>() + trial_regularization;
            // judged on the held weak pairs or on the trial's own pairing,
            // whichever is lower (with nothing held they are the same)
            let own = eval.repaired.take();
            let tf = own
                .as_deref()
                .map_or(objective(&eval), |o| objective(o).min(objective(&eval)));
            if tf < f {
                // the new point goes on with its own MAC pairing
                if let Some(own) = own {
                    eval = *own;
                }
                // gain ratio: how well the linear model predicted the decrease
                let gain = (f - tf) / (f - predicted).max(f64::MIN_POSITIVE);
                if gain > 0.75 {
                    *damping = (*damping / 3.0).max(1e-9);
                } else if gain < 0.25 {
                    *damping *= 2.0;
                }
                return Ok(Some((self.point(eval, trial, trial_roots, trial_logs), tf)));
            }
            *damping *= 4.0;
        }
        Ok(None)
    }

    /// The damped step x from `current` (within the trust region) and the
    /// objective the linear model predicts at it; None where the dual
    /// system is not positive definite.
    fn step(&self, current: &Point, damping: f64) -> Option<(Vec<f64>, f64)> {
        let (mu, k, w) = (self.mu, self.k, &self.w);
        // minimise ‖r + J x‖² + μ‖x + l‖²_w + λ‖x‖²_w in the dual:
        // with ν = μ+λ and l' = μ l / ν, x = −W⁻¹ Jᵀ y − l' where
        // (J W⁻¹ Jᵀ + ν I) y = r − J l'.
        let nu = mu + damping;
        let r = DVector::from_column_slice(&current.eval.residuals);
        let rhs = &r - &current.jl * (mu / nu);
        let gram = &current.gram + DMatrix::identity(r.len(), r.len()) * nu;
        let chol = gram.cholesky()?;
        let jty = &current.jt * chol.solve(&rhs);
        let mut x: Vec<f64> = (0..self.ne * k)
            .map(|n| -jty[n] / w[n / k] - mu / nu * current.log_local[n])
            .collect();
        // trust region on each element's log-change, element by element:
        // scaling the whole step by its largest element's change let one
        // element that needs a factor of 1e3 hold every other back (the
        // hard scenes spent their first ~40 iterations so); 26 scenes,
        // README "The correction's trust region and cap"
        x.par_chunks_mut(k).for_each(|xp| {
            let largest = SymmetricEigen::new(tensor_of(self.options.basis, xp))
                .eigenvalues
                .abs()
                .max();
            if largest > MAX_STEP_LOG {
                let s = MAX_STEP_LOG / largest;
                xp.iter_mut().for_each(|v| *v *= s);
            }
        });
        // the objective the linear model predicts at x
        let jx = current.jt.transpose() * DVector::from_column_slice(&x);
        let predicted = (&r + jx).norm_squared()
            + mu * (0..self.ne * k)
                .map(|n| w[n / k] * (x[n] + current.log_local[n]).powi(2))
                .sum::<f64>();
        Some((x, predicted))
    }

    /// The report's numbers at the report's tolerance and mode count, and
    /// the corrected tensors.
    /// `held`: the weak partners of the point `current`'s tensors are from.
    fn finish(
        &self,
        mut report: CorrectionReport,
        current: Point,
        held: Vec<Option<usize>>,
        stop: String,
    ) -> Result<(CorrectionReport, Vec<Matrix6<f64>>), CorrectionError> {
        let last = if report.iterations > 0 {
            report.evaluations += 1;
            evaluate(
                &self.problem,
                &self.system,
                &current.tensors,
                self.options,
                false,
                Some(&held),
            )?
        } else {
            current.eval
        };
        let mut distances: Vec<f64> = (0..self.ne)
            .map(|p| log_from_local(&current.roots[p], &self.local_inv[p]).norm())
            .collect();
        report.log_change_max = distances.iter().copied().fold(0.0, f64::max);
        report.log_change_median = crate::mesh::median(&mut distances).unwrap_or(0.0);
        report.objective_final = last.residuals.iter().map(|r| r * r).sum::<f64>() + current.regularization;
        report.frequency_error_after = last.frequency_error;
        report.mac_after = last.mac;
        report.shape_error_after = last.shape_error;
        report.compliance_error_after = last.compliance_error;
        report.response_error_after = last.response_error;
        report.stop = stop;
        Ok((report, current.tensors))
    }
}

#[cfg(test)]
mod tests {
    use super::super::coarse_spectrum::{CoarseSpectrum, coarse_spectrum};
    use super::*;
    use crate::mesh::{BoundingBox, grid, shape_gradients};
    use nalgebra::Vector3;

    /// A small clamped bar with distinct anisotropic SPD tensors.
    fn small_problem() -> (TetMesh, Vec<ShapeGradients>, Vec<usize>, Vec<Matrix6<f64>>) {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.1, 0.1, 0.3),
        };
        let mesh = grid(&bbox, [1, 1, 3]);
        let shape: Vec<ShapeGradients> = (0..mesh.num_tets())
            .map(|p| shape_gradients(&mesh.tet_points(p)).unwrap())
            .collect();
        let fixed: Vec<usize> = (0..mesh.num_vertices())
            .filter(|&v| mesh.vertices[v].z > 0.3 - 1e-9)
            .collect();
        let tensors = (0..mesh.num_tets())
            .map(|p| {
                let a = Matrix6::from_fn(|i, j| (((p * 31 + i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5) * 0.4);
                (Matrix6::identity() + a * a.transpose()) * 1e6
            })
            .collect();
        (mesh, shape, fixed, tensors)
    }

    #[test]
    fn the_jacobian_matches_finite_differences_of_the_residuals() {
        let (mesh, shape, fixed, tensors) = small_problem();
        let densities = vec![1000.0; mesh.num_tets()];
        let own = coarse_spectrum(&mesh, &tensors, &densities, &fixed, 6).unwrap();
        // targets away from the current spectrum, fields that are not modes
        let eigenvalues: Vec<f64> = own.eigenvalues[..3]
            .iter()
            .enumerate()
            .map(|(i, l)| l * (1.2 + 0.1 * i as f64))
            .collect();
        let sampled: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                own.modes[i]
                    .iter()
                    .zip(&own.modes[i + 3])
                    .map(|(a, b)| a + 0.3 * b)
                    .collect()
            })
            .collect();
        let gravity = SampledGravity {
            sampled: (0..3)
                .map(|i| own.modes[i].iter().map(|x| x * 1e-3).collect())
                .collect(),
            compliance: nalgebra::Matrix3::new(2.0, 0.1, 0.0, 0.1, 1.5, 0.2, 0.0, 0.2, 1.0) * 1e-6,
            projections: ModeProjections {
                mode_loads: sampled
                    .iter()
                    .map(|u| own.system.dofs.extend(&own.mass_times(u)))
                    .collect(),
                fine: (0..3).map(|k| [1e-4 * k as f64, -2e-4, 3e-4]).collect(),
                gram: nalgebra::Matrix3::new(3.0, 0.2, 0.1, 0.2, 2.0, 0.0, 0.1, 0.0, 1.0) * 1e-7,
            },
        };
        let problem = CorrectionProblem {
            mesh: &mesh,
            shape: &shape,
            densities: &densities,
            fixed: &fixed,
            fine_eigenvalues: &eigenvalues,
            sampled_modes: &sampled,
            frequency_modes: sampled.len(),
            gravity: Some(&gravity),
        };
        // the last case: the third mode has a shape row only
        for (basis, response_weight, frequency_modes) in [
            (CorrectionBasis::Tensor, 0.0, 3),
            (CorrectionBasis::Scale, 0.0, 3),
            (CorrectionBasis::Tensor, 2.0, 3),
            (CorrectionBasis::Tensor, 2.0, 2),
        ] {
            let problem = CorrectionProblem {
                frequency_modes,
                ..problem
            };
            let options = CorrectionOptions {
                basis,
                response_weight,
                ..CorrectionOptions::default()
            };
            let roots: Vec<Matrix6<f64>> = tensors.iter().map(|c| sym_fn(c, f64::sqrt)).collect();
            let system = CoarseSystem::new(&mesh, &tensors, &densities, &fixed).unwrap();
            let eval = evaluate(&problem, &system, &tensors, &options, false, None).unwrap();
            let jacobian = jacobian_transposed(&problem, &eval, &roots, basis).transpose();
            let k = unknowns(basis);
            let x: Vec<f64> = (0..tensors.len() * k)
                .map(|n| (n * 37 % 17) as f64 / 17.0 - 0.5)
                .collect();
            let at = |h: f64| {
                let t: Vec<Matrix6<f64>> = (0..tensors.len())
                    .map(|p| {
                        let xs: Vec<f64> = x[p * k..(p + 1) * k].iter().map(|v| v * h).collect();
                        roots[p] * sym_fn(&tensor_of(basis, &xs), f64::exp) * roots[p]
                    })
                    .collect();
                evaluate(&problem, &system, &t, &options, false, None)
                    .unwrap()
                    .residuals
            };
            let h = 1e-6;
            let (plus, minus) = (at(h), at(-h));
            let jx = &jacobian * DVector::from_vec(x.clone());
            // eigenvalues and Rayleigh quotients, compliance and energy,
            // with a response weight the 3 loads x 3 sampled modes
            let response_rows = if response_weight > 0.0 { 9 } else { 0 };
            assert_eq!(eval.residuals.len(), frequency_modes + 3 + 12 + response_rows);
            assert_eq!(
                (eval.frequency_error.len(), eval.shape_error.len()),
                (frequency_modes, 3)
            );
            for i in 0..eval.residuals.len() {
                let fd = (plus[i] - minus[i]) / (2.0 * h);
                let scale = jx.amax().max(1e-12);
                assert!(
                    (fd - jx[i]).abs() <= 1e-5 * scale,
                    "{basis:?} (response weight {response_weight}) residual {i}: analytic {} vs finite difference {fd}",
                    jx[i]
                );
            }
        }
    }

    /// `check` on the small bar with its own first three modes as the fine
    /// ones, at a spectrum 30 % stiffer: the problem, its system, the
    /// tensors, the coarse spectrum (8 modes) and the fine eigenvalues.
    fn on_own_modes(check: impl FnOnce(&CorrectionProblem, &CoarseSystem, &[Matrix6<f64>], &CoarseSpectrum, &[f64])) {
        let (mesh, shape, fixed, tensors) = small_problem();
        let densities = vec![1000.0; mesh.num_tets()];
        let own = coarse_spectrum(&mesh, &tensors, &densities, &fixed, 8).unwrap();
        let eigenvalues: Vec<f64> = own.eigenvalues[..3].iter().map(|l| l * 1.3).collect();
        let sampled: Vec<Vec<f64>> = (0..3).map(|i| own.modes[i].clone()).collect();
        let problem = CorrectionProblem {
            mesh: &mesh,
            shape: &shape,
            densities: &densities,
            fixed: &fixed,
            fine_eigenvalues: &eigenvalues,
            sampled_modes: &sampled,
            frequency_modes: sampled.len(),
            gravity: None,
        };
        let system = CoarseSystem::new(&mesh, &tensors, &densities, &fixed).unwrap();
        check(&problem, &system, &tensors, &own, &eigenvalues);
    }

    #[test]
    fn trial_evaluations_agree_with_the_report_evaluation() {
        // fewer coarse modes and a looser eigen tolerance in the iteration:
        // the residuals it compares must still be the report's
        on_own_modes(|problem, system, tensors, _, _| {
            let options = CorrectionOptions::default();
            let trial = evaluate(problem, system, tensors, &options, true, None).unwrap();
            let report = evaluate(problem, system, tensors, &options, false, None).unwrap();
            assert_eq!(trial.residuals.len(), report.residuals.len());
            for (a, b) in trial.residuals.iter().zip(&report.residuals) {
                assert!((a - b).abs() <= 1e-7 * (1.0 + b.abs()), "{a} vs {b}");
            }
            assert_eq!(trial.mac.len(), report.mac.len());
        });
    }

    #[test]
    fn held_partners_set_the_rows_and_the_own_pairing_comes_along() {
        // a trial is judged on the partners of the point it left, which
        // need not be its own MAC pairing (see `evaluate`)
        on_own_modes(|problem, system, tensors, own, eigenvalues| {
            let options = CorrectionOptions::default();
            let free = evaluate(problem, system, tensors, &options, false, None).unwrap();
            assert_eq!(free.partners, vec![0, 1, 2]);
            assert!(free.repaired.is_none());
            // held on its own partners: the same evaluation, nothing alongside
            let same = evaluate(
                problem,
                system,
                tensors,
                &options,
                false,
                Some(&[Some(0), None, Some(2)]),
            )
            .unwrap();
            assert!(same.repaired.is_none());
            assert_eq!(same.residuals, free.residuals);
            // fine modes 0 and 1 held on each other's coarse mode, 2 paired by
            // MAC among the rest: the rows are those partners'
            let swapped = evaluate(
                problem,
                system,
                tensors,
                &options,
                false,
                Some(&[Some(1), Some(0), None]),
            )
            .unwrap();
            assert_eq!(swapped.partners, vec![1, 0, 2]);
            for (i, &j) in [1usize, 0, 2].iter().enumerate() {
                let expected = own.eigenvalues[j] / eigenvalues[i] - 1.0;
                assert!(
                    (swapped.residuals[i] - expected).abs() <= 1e-9 * (1.0 + expected.abs()),
                    "row {i}: {} vs {expected}",
                    swapped.residuals[i]
                );
            }
            assert!(swapped.mac[0] < 0.5 && swapped.mac[1] < 0.5, "{:?}", swapped.mac);
            let repaired = swapped.repaired.expect("the own pairing comes along");
            assert_eq!(repaired.partners, vec![0, 1, 2]);
            assert_eq!(repaired.residuals, free.residuals);
        });
    }

    #[test]
    fn the_correction_lowers_the_objective_keeps_spd_and_does_nothing_at_a_match() {
        let (mesh, shape, fixed, tensors) = small_problem();
        let densities = vec![1000.0; mesh.num_tets()];
        let own = coarse_spectrum(&mesh, &tensors, &densities, &fixed, 4).unwrap();
        // the model's own spectrum and modes: nothing to correct
        let problem = CorrectionProblem {
            mesh: &mesh,
            shape: &shape,
            densities: &densities,
            fixed: &fixed,
            fine_eigenvalues: &own.eigenvalues[..3],
            sampled_modes: &own.modes[..3],
            frequency_modes: 3,
            gravity: None,
        };
        let mut same = tensors.clone();
        let report = correct(&problem, &mut same, &CorrectionOptions::default(), &|_| {}, &|| false).unwrap();
        assert!(report.objective_initial < 1e-12, "{}", report.objective_initial);
        for (a, b) in tensors.iter().zip(&same) {
            assert!((a - b).norm() <= 1e-9 * a.norm());
        }
        // a spectrum 20 % stiffer: matched, SPD kept
        let stiffer: Vec<f64> = own.eigenvalues[..3].iter().map(|l| l * 1.2).collect();
        let problem = CorrectionProblem {
            fine_eigenvalues: &stiffer,
            ..problem
        };
        let mut corrected = tensors.clone();
        let report = correct(
            &problem,
            &mut corrected,
            &CorrectionOptions::default(),
            &|_| {},
            &|| false,
        )
        .unwrap();
        assert!(report.objective_final < 0.1 * report.objective_initial, "{report:?}");
        for e in &report.frequency_error_after {
            assert!(*e < 0.02, "{report:?}");
        }
        for c in &corrected {
            assert!(SymmetricEigen::new(*c).eigenvalues.min() > 0.0);
        }
    }

    #[test]
    fn the_trust_region_bounds_each_element_on_its_own() {
        // a spectrum 30x stiffer: every element needs a log-change of ~3.4,
        // more than one step's bound of 1
        let (mesh, shape, fixed, tensors) = small_problem();
        let densities = vec![1000.0; mesh.num_tets()];
        let own = coarse_spectrum(&mesh, &tensors, &densities, &fixed, 4).unwrap();
        let stiffer: Vec<f64> = own.eigenvalues[..3].iter().map(|l| l * 30.0).collect();
        let problem = CorrectionProblem {
            mesh: &mesh,
            shape: &shape,
            densities: &densities,
            fixed: &fixed,
            fine_eigenvalues: &stiffer,
            sampled_modes: &own.modes[..3],
            frequency_modes: 3,
            gravity: None,
        };
        let options = CorrectionOptions {
            basis: CorrectionBasis::Scale,
            max_iterations: 1,
            ..CorrectionOptions::default()
        };
        let mut once = tensors.clone();
        let report = correct(&problem, &mut once, &options, &|_| {}, &|| false).unwrap();
        assert_eq!(report.iterations, 1);
        // X = s I per element, its log-change's Frobenius norm √6 |s|: at
        // the bound every element that wanted more (here all), not only
        // the one that wanted most (a step scaled as a whole leaves the
        // others below it)
        let bound = 6f64.sqrt() * MAX_STEP_LOG;
        assert!((report.log_change_max - bound).abs() <= 1e-9, "{report:?}");
        assert!((report.log_change_median - bound).abs() <= 1e-9, "{report:?}");
        // and the iteration goes on toward the stiffer spectrum (a scale
        // per element cannot match it exactly on 18 tets)
        let mut full = tensors.clone();
        let options = CorrectionOptions {
            basis: CorrectionBasis::Scale,
            ..CorrectionOptions::default()
        };
        let seen = std::sync::Mutex::new(Vec::new());
        let report = correct(
            &problem,
            &mut full,
            &options,
            &|f| seen.lock().unwrap().push(f),
            &|| false,
        )
        .unwrap();
        assert!(report.stop.starts_with("converged"), "{}", report.stop);
        // the progress follows the shrinking steps, not it / cap alone (a
        // few dozen iterations of 300): monotone, and near 1 at the end
        let seen = seen.into_inner().unwrap();
        assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{seen:?}");
        let last = *seen.last().unwrap();
        assert!(last > 0.5 && last < 1.0, "{seen:?}");
        assert!((report.iterations as f64) < 0.2 * options.max_iterations as f64);
        assert!(report.objective_final < 0.1 * report.objective_initial, "{report:?}");
        for (after, before) in report.frequency_error_after.iter().zip(&report.frequency_error_before) {
            assert!(*after < 0.1 * before, "{report:?}");
        }
    }
}
