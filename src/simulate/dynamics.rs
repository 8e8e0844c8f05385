//! Implicit backward Euler: u' = uₙ + Δt v', M (v' − vₙ)/Δt + C v' + f_int(u') = f_ext,
//! solved for u' by Newton on the incremental potential
//!   Φ(u') = ½|u' − ũ|²_M / Δt² + ½|u' − uₙ|²_C / Δt + W(u') − f_extᵀu',  ũ = uₙ + Δt vₙ,
//! whose gradient is the step residual (times Δt) and whose Hessian is
//! M/Δt² + C/Δt + K(u').
//!
//! Rayleigh damping C = a M + b Kₙ with Kₙ the tangent stiffness at the
//! state uₙ at the start of the step (assembled once per step, held fixed
//! during the step). Then Φ is a true potential (an energy for the line
//! search, a symmetric Hessian) and the damping force b Kₙ v' dissipates
//! b v'ᵀKₙv' ≥ 0 where Kₙ is PSD; Kₙ is not projected, so where StVK's
//! tangent is indefinite (compression) that term can locally add energy.
//! Vega FEM uses K at the current Newton iterate instead; the two differ by
//! O(Δt) within a step. The Newton iteration starts at ũ.
//!
//! Factorisations are reused across iterations and steps (a lagged-Jacobian
//! Newton method) while they contract the residual by
//! `NewtonOptions::contraction` per iteration; a change of Δt (step
//! halving) always refactors. The Hessian of a factorisation is
//! M/Δt² + C/Δt + K(u') at the iterate where it was made, with K projected
//! per element onto the PSD cone when that Hessian fails Cholesky.
//!
//! A step that fails is split into two half steps, recursively up to
//! `SimSettings::max_step_halvings`; the observer sees full steps only.

use std::time::Instant;

use super::SimError;
use super::newton::{Eval, Failure, Objective, Outcome, minimise};
use super::system::Simulator;
use crate::fem::{SparseCholesky, SymmetricSparse, sym_matvec};
use crate::linalg::{dot, norm};

/// A state of the dynamics: full DOF vectors (fixed DOFs keep their
/// displacement and have zero velocity).
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub time: f64,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DynamicsStats {
    /// Full time steps taken.
    pub steps: usize,
    /// Extra substeps created by step halving.
    pub substeps: usize,
    pub newton_iterations: usize,
    /// Most Newton iterations of one (sub)step.
    pub max_newton_iterations: usize,
    /// Factorisations whose Hessian needed the PSD projection.
    pub projected_factorizations: usize,
    /// Full steps with at least one projected factorisation.
    pub projected_steps: usize,
    /// Factorisations that needed a diagonal shift on top.
    pub regularized_factorizations: usize,
    pub factorizations: usize,
    /// Mean and median wall time of one full step (s).
    pub mean_step_s: f64,
    pub median_step_s: f64,
    pub step_times_s: Vec<f64>,
}

impl DynamicsStats {
    fn add(&mut self, o: &Outcome) {
        self.newton_iterations += o.iterations;
        self.max_newton_iterations = self.max_newton_iterations.max(o.iterations);
        self.projected_factorizations += o.projected;
        self.regularized_factorizations += o.regularized;
        self.factorizations += o.factorizations;
    }

    fn finish(&mut self) {
        let n = self.step_times_s.len();
        if n > 0 {
            self.mean_step_s = self.step_times_s.iter().sum::<f64>() / n as f64;
            let mut sorted = self.step_times_s.clone();
            sorted.sort_by(f64::total_cmp);
            self.median_step_s = sorted[n / 2];
        }
    }
}

/// Matrices reused by every step (allocate once with `Simulator::workspace`).
pub struct Workspace {
    k_n: SymmetricSparse,
    work: SymmetricSparse,
    /// The kept factorisation and the Δt of its Hessian.
    factor: Option<(SparseCholesky, f64)>,
}

struct StepObjective<'a> {
    sim: &'a Simulator,
    k_n: &'a SymmetricSparse,
    dt: f64,
    /// ũ = uₙ + Δt vₙ and uₙ on the free DOFs.
    predicted: Vec<f64>,
    start: Vec<f64>,
    load: Vec<f64>,
    /// ‖M vₙ‖/Δt: a term of the residual before it cancels against
    /// M(u' − uₙ)/Δt², part of the tolerance scale (roundoff floor).
    momentum: f64,
}

impl Objective for StepObjective<'_> {
    fn evaluate(&self, u: &[f64]) -> Eval {
        let sim = self.sim;
        let (a, b, dt) = (sim.settings.damping_mass, sim.settings.damping_stiffness, self.dt);
        let dofs = &sim.level.dofs;
        let uf = dofs.restrict(u);
        let n = uf.len();
        let x: Vec<f64> = uf.iter().zip(&self.predicted).map(|(u, p)| u - p).collect();
        let y: Vec<f64> = uf.iter().zip(&self.start).map(|(u, s)| u - s).collect();
        let mut mx = vec![0.0; n];
        sym_matvec(&sim.mass, &x, &mut mx);
        let mut cy = vec![0.0; n];
        if b != 0.0 {
            sym_matvec(self.k_n, &y, &mut cy);
            cy.iter_mut().for_each(|c| *c *= b);
        }
        if a != 0.0 {
            let mut my = vec![0.0; n];
            sym_matvec(&sim.mass, &y, &mut my);
            cy.iter_mut().zip(&my).for_each(|(c, m)| *c += a * m);
        }
        let f = sim.model.internal_forces(&sim.level.pattern, u);
        let w = sim.model.energy(u);
        let inertia = 0.5 * dot(&x, &mx) / (dt * dt);
        let damping = 0.5 * dot(&y, &cy) / dt;
        let work = dot(&self.load, &uf);
        let mut gradient = vec![0.0; n];
        for k in 0..n {
            gradient[k] = mx[k] / (dt * dt) + cy[k] / dt + f[dofs.full_index(k)] - self.load[k];
        }
        Eval {
            value: inertia + damping + w - work,
            value_scale: inertia.abs() + damping.abs() + w.abs() + work.abs(),
            gradient,
            scale: norm(&mx) / (dt * dt) + norm(&cy) / dt + norm(&f) + norm(&self.load) + self.momentum,
        }
    }

    fn hessian(&self, u: &[f64], project: bool, out: &mut SymmetricSparse) {
        self.sim.stiffness_into(&self.sim.level, u, project, out);
        let (cm, ck) = self.sim.hessian_coefficients(self.dt);
        for ((h, m), k) in out.val_mut().iter_mut().zip(self.sim.mass.val()).zip(self.k_n.val()) {
            *h += cm * m + ck * k;
        }
    }
}

impl Simulator {
    pub fn workspace(&self) -> Workspace {
        Workspace {
            k_n: self.level.pattern.zeros(),
            work: self.level.pattern.zeros(),
            factor: None,
        }
    }

    /// (M, Kₙ) coefficients of the Hessian besides K(u'): 1/Δt² + a/Δt and b/Δt.
    fn hessian_coefficients(&self, dt: f64) -> (f64, f64) {
        let s = &self.settings;
        (1.0 / (dt * dt) + s.damping_mass / dt, s.damping_stiffness / dt)
    }

    /// A state at t = 0 from full vectors `u0`, `v0` (velocity zeroed at fixed DOFs).
    pub fn initial_state(&self, u0: &[f64], v0: &[f64]) -> Result<State, SimError> {
        let n = self.model.num_dofs();
        if u0.len() != n || v0.len() != n {
            return Err(SimError::Invalid(format!("initial state must have {n} entries")));
        }
        if u0.iter().chain(v0).any(|x| !x.is_finite()) {
            return Err(SimError::NonFinite { time: 0.0 });
        }
        let v = self.level.dofs.extend(&self.level.dofs.restrict(v0));
        Ok(State {
            time: 0.0,
            u: u0.to_vec(),
            v,
        })
    }

    /// Advances `state` by one full step Δt (`step` numbers it, 1-based, for errors).
    pub fn step(
        &self,
        state: &mut State,
        step: usize,
        ws: &mut Workspace,
        stats: &mut DynamicsStats,
    ) -> Result<(), SimError> {
        let t0 = Instant::now();
        let projected_before = stats.projected_factorizations;
        self.advance(state, self.settings.dt, step, 0, ws, stats)?;
        stats.steps += 1;
        stats.projected_steps += (stats.projected_factorizations > projected_before) as usize;
        stats.step_times_s.push(t0.elapsed().as_secs_f64());
        stats.finish();
        Ok(())
    }

    fn advance(
        &self,
        state: &mut State,
        dt: f64,
        step: usize,
        depth: usize,
        ws: &mut Workspace,
        stats: &mut DynamicsStats,
    ) -> Result<(), SimError> {
        let (outcome, result) = self.try_step(state, dt, ws);
        stats.add(&outcome);
        match result {
            Ok(()) => Ok(()),
            Err(_) if depth < self.settings.max_step_halvings => {
                stats.substeps += 1;
                self.advance(state, 0.5 * dt, step, depth + 1, ws, stats)?;
                self.advance(state, 0.5 * dt, step, depth + 1, ws, stats)
            }
            Err(failure) => {
                let time = state.time + dt;
                Err(match failure {
                    Failure::NotConverged => SimError::NewtonFailed {
                        time,
                        step,
                        residual: outcome.residual,
                        iterations: outcome.iterations,
                    },
                    Failure::NonFinite => SimError::NonFinite { time },
                    Failure::Factorization(reason) => SimError::Factorization { time, reason },
                })
            }
        }
    }

    /// One backward Euler step of size `dt`; `state` changes only on success.
    fn try_step(&self, state: &mut State, dt: f64, ws: &mut Workspace) -> (Outcome, Result<(), Failure>) {
        let dofs = &self.level.dofs;
        let Workspace { k_n, work, factor } = ws;
        if self.settings.damping_stiffness != 0.0 {
            self.stiffness_into(&self.level, &state.u, false, k_n);
        }
        let mut kept = factor.take().filter(|(_, fdt)| *fdt == dt).map(|(f, _)| f);
        let start = dofs.restrict(&state.u);
        let vf = dofs.restrict(&state.v);
        let predicted: Vec<f64> = start.iter().zip(&vf).map(|(u, v)| u + dt * v).collect();
        let mut mv = vec![0.0; vf.len()];
        sym_matvec(&self.mass, &vf, &mut mv);
        let objective = StepObjective {
            sim: self,
            k_n,
            dt,
            predicted,
            load: dofs.restrict(&self.load),
            start,
            momentum: norm(&mv) / dt,
        };
        let mut u = state.u.clone();
        for (k, p) in objective.predicted.iter().enumerate() {
            u[dofs.full_index(k)] = *p;
        }
        let reuse = self.settings.reuse_factorization;
        let (outcome, result) = minimise(
            &objective,
            &self.level,
            &mut u,
            &self.settings.newton,
            work,
            &mut kept,
            reuse,
        );
        *factor = kept.map(|f| (f, dt));
        if result.is_ok() {
            let mut v = vec![0.0; u.len()];
            for k in 0..dofs.num_free() {
                let i = dofs.full_index(k);
                v[i] = (u[i] - state.u[i]) / dt;
            }
            state.u = u;
            state.v = v;
            state.time += dt;
        }
        (outcome, result)
    }

    /// Runs `steps` full steps from (`u0`, `v0`) at t = 0. `observer(step,
    /// time, u, v)` sees the initial state (step 0) and every step's end
    /// state (full DOF vectors), so probes can be recorded without storing
    /// states. Returns the final state and the stats.
    pub fn run(
        &self,
        u0: &[f64],
        v0: &[f64],
        steps: usize,
        mut observer: impl FnMut(usize, f64, &[f64], &[f64]),
    ) -> Result<(State, DynamicsStats), SimError> {
        let mut state = self.initial_state(u0, v0)?;
        let mut ws = self.workspace();
        let mut stats = DynamicsStats::default();
        observer(0, state.time, &state.u, &state.v);
        for k in 1..=steps {
            self.step(&mut state, k, &mut ws, &mut stats)?;
            observer(k, state.time, &state.u, &state.v);
        }
        Ok((state, stats))
    }
}
