//! Static equilibrium f_int(u) = λ f_ext with held vertices, by load
//! stepping: λ = 1/n, 2/n, ..., 1, the held vertices' prescribed
//! displacements ramped with λ like the loads. A load step whose Newton
//! solve fails is retried with half the increment (adaptively, up to a
//! limit); the increment then stays small for the rest of the solve.

use std::time::Instant;

use super::SimError;
use super::newton::{Eval, Failure, Objective, minimise};
use super::settings::NewtonOptions;
use super::system::{Level, Simulator};
use crate::fem::SymmetricSparse;
use crate::linalg::norm;

/// Vertices held at prescribed displacements: Dirichlet DOFs with given
/// values, removed from the unknowns (a second DOF map), not penalties.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Held {
    pub vertices: Vec<usize>,
    /// One displacement (m) per entry of `vertices`.
    pub displacements: Vec<[f64; 3]>,
}

impl Held {
    pub fn none() -> Self {
        Self::default()
    }

    /// Every listed vertex at the same displacement.
    pub fn uniform(vertices: Vec<usize>, d: [f64; 3]) -> Self {
        let displacements = vec![d; vertices.len()];
        Self {
            vertices,
            displacements,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct StaticOptions {
    /// Initial number of equal load increments n.
    pub load_steps: usize,
    /// How often a failing increment may be halved, in total.
    pub max_halvings: usize,
    pub newton: NewtonOptions,
}

impl Default for StaticOptions {
    fn default() -> Self {
        Self {
            load_steps: 10,
            max_halvings: 10,
            newton: NewtonOptions {
                max_iterations: 50,
                ..NewtonOptions::default()
            },
        }
    }
}

/// What a static solve did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StaticStats {
    /// Load increments solved (n plus one per halving that was needed).
    pub load_steps: usize,
    /// Failed increments that were halved.
    pub halvings: usize,
    pub newton_iterations: usize,
    /// Most Newton iterations of one increment.
    pub max_newton_iterations: usize,
    /// Newton iterations whose tangent needed the PSD projection (every
    /// iteration factors its own tangent).
    pub projected_iterations: usize,
    /// Newton iterations that needed a diagonal shift on top.
    pub regularized_iterations: usize,
    pub factorizations: usize,
    /// Residual norm (N) at the solution.
    pub residual: f64,
    pub wall_s: f64,
}

/// Π(u) = W(u) − f·u over the free DOFs of `level`.
struct StaticObjective<'a> {
    sim: &'a Simulator,
    level: &'a Level,
    load: Vec<f64>,
}

impl Objective for StaticObjective<'_> {
    fn evaluate(&self, u: &[f64]) -> Eval {
        let m = &self.sim.model;
        let f = m.internal_forces(&self.level.pattern, u);
        let w = m.energy(u);
        let dofs = &self.level.dofs;
        let mut work = 0.0;
        let mut load_sq = 0.0;
        let gradient = (0..dofs.num_free())
            .map(|k| {
                let i = dofs.full_index(k);
                work += self.load[i] * u[i];
                load_sq += self.load[i] * self.load[i];
                f[i] - self.load[i]
            })
            .collect();
        Eval {
            value: w - work,
            value_scale: w.abs() + work.abs(),
            gradient,
            scale: norm(&f) + load_sq.sqrt(),
        }
    }

    fn hessian(&self, u: &[f64], project: bool, out: &mut SymmetricSparse) {
        self.sim.stiffness_into(self.level, u, project, out);
    }
}

impl Simulator {
    /// Static equilibrium under the external load (gravity + extra) with the
    /// fixed vertices at zero and `held` vertices at their displacements.
    /// Returns the full displacement vector. The held vertices' DOF map,
    /// pattern and symbolic analysis are built once per call (none when
    /// `held` is empty).
    pub fn static_solve(&self, held: &Held, opts: &StaticOptions) -> Result<(Vec<f64>, StaticStats), SimError> {
        let t0 = Instant::now();
        let nv = self.model.mesh.num_vertices();
        if held.displacements.len() != held.vertices.len() {
            return Err(SimError::Invalid(format!(
                "{} held vertices but {} displacements",
                held.vertices.len(),
                held.displacements.len()
            )));
        }
        if let Some(&v) = held.vertices.iter().find(|&&v| v >= nv || self.fixed.contains(&v)) {
            return Err(SimError::Invalid(format!("held vertex {v} does not exist or is fixed")));
        }
        if held.displacements.iter().flatten().any(|x| !x.is_finite()) || opts.load_steps == 0 {
            return Err(SimError::Invalid(
                "non-finite held displacement or zero load steps".into(),
            ));
        }
        let own;
        let level = if held.is_empty() {
            &self.level
        } else {
            let mut constrained = self.fixed.clone();
            constrained.extend(&held.vertices);
            own = Level::new(&self.model, &constrained)?;
            &own
        };
        let mut stats = StaticStats::default();
        let mut work = level.pattern.zeros();
        let mut u = vec![0.0; self.model.num_dofs()];
        let mut previous: Option<(f64, Vec<f64>)> = None;
        let (mut lambda, mut increment) = (0.0, 1.0 / opts.load_steps as f64);
        while lambda < 1.0 {
            let target = if lambda + increment > 1.0 - 1e-12 {
                1.0
            } else {
                lambda + increment
            };
            // predictor: linear extrapolation of the free DOFs from the last two solutions
            let mut trial = u.clone();
            if let Some((lp, up)) = &previous {
                let s = (target - lambda) / (lambda - lp);
                for k in 0..level.free() {
                    let i = level.dofs.full_index(k);
                    trial[i] += s * (u[i] - up[i]);
                }
            }
            for (&v, d) in held.vertices.iter().zip(&held.displacements) {
                for a in 0..3 {
                    trial[3 * v + a] = target * d[a];
                }
            }
            let objective = StaticObjective {
                sim: self,
                level,
                load: self.load.iter().map(|f| target * f).collect(),
            };
            let (outcome, result) = minimise(&objective, level, &mut trial, &opts.newton, &mut work, &mut None, false);
            stats.newton_iterations += outcome.iterations;
            stats.max_newton_iterations = stats.max_newton_iterations.max(outcome.iterations);
            stats.projected_iterations += outcome.projected;
            stats.regularized_iterations += outcome.regularized;
            stats.factorizations += outcome.factorizations;
            match result {
                Ok(()) => {
                    previous = Some((lambda, std::mem::replace(&mut u, trial)));
                    lambda = target;
                    stats.load_steps += 1;
                    stats.residual = outcome.residual;
                }
                Err(_) if stats.halvings < opts.max_halvings => {
                    stats.halvings += 1;
                    increment *= 0.5;
                }
                Err(failure) => {
                    return Err(match failure {
                        Failure::NotConverged => SimError::StaticFailed {
                            load: target,
                            step: stats.load_steps + 1,
                            residual: outcome.residual,
                            iterations: outcome.iterations,
                        },
                        Failure::NonFinite => SimError::NonFinite { time: target },
                        Failure::Factorization(reason) => SimError::Factorization { time: target, reason },
                    });
                }
            }
        }
        stats.wall_s = t0.elapsed().as_secs_f64();
        Ok((u, stats))
    }
}
