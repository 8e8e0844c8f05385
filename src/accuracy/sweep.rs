//! The speed/accuracy trade of one scene: coarse grid × modes × with/without
//! derivatives × strain levels × constraint (× weighting), each point with
//! its homogenization time, coarse step time and errors; the Pareto front.

use serde::{Deserialize, Serialize};

use super::bench::{BenchError, FineSide, evaluate};
use super::simulation::Recorded;
use crate::job::{CoarseGrid, Constraint, Job, MethodName, TrainingSet, Weighting};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepSpace {
    pub coarse_cells: Vec<[usize; 3]>,
    pub modes: Vec<usize>,
    pub derivatives: Vec<bool>,
    pub strain_levels: Vec<Vec<f64>>,
    pub constraints: Vec<Constraint>,
    pub weightings: Vec<Weighting>,
    /// `lowest` and/or `scene` (the scene's strain levels replace the
    /// point's, so with `scene` the level dimension collapses to one).
    #[serde(default = "lowest_only")]
    pub training_sets: Vec<TrainingSet>,
}

fn lowest_only() -> Vec<TrainingSet> {
    vec![TrainingSet::Lowest]
}

impl SweepSpace {
    /// The default space of the bar scenes (72 points).
    pub fn bars() -> Self {
        Self {
            coarse_cells: vec![[2, 2, 9], [3, 3, 13], [4, 4, 17]],
            modes: vec![6, 10, 16],
            derivatives: vec![false, true],
            strain_levels: vec![vec![0.01], vec![0.1], vec![0.01, 0.1, 0.3]],
            constraints: vec![Constraint::Spd],
            weightings: vec![Weighting::Paper, Weighting::Uniform],
            training_sets: vec![TrainingSet::Lowest, TrainingSet::Scene],
        }
    }

    pub fn points(&self) -> Vec<SweepConfig> {
        let mut out = Vec::new();
        for &cells in &self.coarse_cells {
            for &modes in &self.modes {
                for &derivatives in &self.derivatives {
                    for &training_set in &self.training_sets {
                        // the scene sets its own levels: one point, not one per level set
                        let levels = match training_set {
                            TrainingSet::Lowest => &self.strain_levels[..],
                            TrainingSet::Scene => &self.strain_levels[..self.strain_levels.len().min(1)],
                        };
                        for levels in levels {
                            for &constraint in &self.constraints {
                                for &weighting in &self.weightings {
                                    out.push(SweepConfig {
                                        coarse_cells: cells,
                                        modes,
                                        derivatives,
                                        strain_levels: levels.clone(),
                                        constraint,
                                        weighting,
                                        training_set,
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepConfig {
    pub coarse_cells: [usize; 3],
    pub modes: usize,
    pub derivatives: bool,
    pub strain_levels: Vec<f64>,
    pub constraint: Constraint,
    pub weighting: Weighting,
    #[serde(default)]
    pub training_set: TrainingSet,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepPoint {
    pub config: SweepConfig,
    pub coarse_elements: usize,
    pub t_h_s: f64,
    pub step_ms: Option<f64>,
    pub freq_err_mean: f64,
    pub freq_err_max: f64,
    /// static_err (static scenes) or traj_err (dynamic ones): the accuracy axis.
    pub error: Option<f64>,
    pub failure: Option<String>,
    /// On the Pareto front of (t_h, error) and of (step, error).
    pub pareto_t_h: bool,
    pub pareto_step: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Sweep {
    pub scene: String,
    pub fine_elements: usize,
    pub fine_step_ms: Option<f64>,
    pub points: Vec<SweepPoint>,
    /// Probe 0's x displacement over time, fine and per method at the
    /// scene's standard settings (dynamic scenes): for the trajectory plot.
    pub trajectories: Vec<(String, Vec<f64>)>,
    pub time_step_s: f64,
}

fn configured(job: &Job, c: &SweepConfig) -> Job {
    let mut j = job.clone();
    j.coarse_mesh = None;
    j.coarse_grid = Some(CoarseGrid { cells: c.coarse_cells });
    j.method.modes = c.modes;
    j.method.name = if c.derivatives {
        MethodName::NonlinearModal
    } else {
        MethodName::LinearModal
    };
    j.method.strain_levels = c.strain_levels.clone();
    j.method.constraint = c.constraint;
    j.method.weighting = c.weighting;
    j.method.training_set = c.training_set;
    j
}

/// Marks the points no other point beats in both time and error.
fn mark_pareto(points: &mut [SweepPoint], time: fn(&SweepPoint) -> Option<f64>, set: fn(&mut SweepPoint)) {
    let keyed: Vec<Option<(f64, f64)>> = points.iter().map(|p| Some((time(p)?, p.error?))).collect();
    for i in 0..points.len() {
        let Some((ti, ei)) = keyed[i] else { continue };
        let dominated = keyed
            .iter()
            .flatten()
            .any(|&(t, e)| t <= ti && e <= ei && (t < ti || e < ei));
        if !dominated {
            set(&mut points[i]);
        }
    }
}

fn probe0_x(rec: &Recorded, probes: usize) -> Vec<f64> {
    rec.probes.chunks(probes).map(|c| c[0][0]).collect()
}

/// Runs the sweep. `progress(stage, fraction)`.
pub fn sweep(
    scene: &str,
    job: &Job,
    space: &SweepSpace,
    progress: &(dyn Fn(&str, f64) + Sync),
) -> Result<Sweep, BenchError> {
    progress("fine simulation", 0.0);
    let fine = FineSide::new(job)?;
    let configs = space.points();
    let n = configs.len();
    let mut points = Vec::with_capacity(n);
    for (k, c) in configs.into_iter().enumerate() {
        progress("sweep", k as f64 / n.max(1) as f64);
        let ev = evaluate(&configured(job, &c), &fine)?;
        points.push(SweepPoint {
            config: c,
            coarse_elements: ev.result.elements.len(),
            t_h_s: ev.result.timings_s.total,
            step_ms: ev.step_ms(&fine),
            freq_err_mean: ev.frequencies.mean,
            freq_err_max: ev.frequencies.max,
            error: ev.static_err.or(ev.traj_err),
            failure: ev.coarse_run.err(),
            pareto_t_h: false,
            pareto_step: false,
        });
    }
    mark_pareto(&mut points, |p| Some(p.t_h_s), |p| p.pareto_t_h = true);
    mark_pareto(&mut points, |p| p.step_ms, |p| p.pareto_step = true);
    let mut trajectories = Vec::new();
    if fine.case.is_dynamic() {
        let probes = fine.case.probes.len();
        trajectories.push(("fine".to_string(), probe0_x(&fine.run, probes)));
        for name in [
            MethodName::NonlinearModal,
            MethodName::LinearModal,
            MethodName::Kharevych,
            MethodName::Average,
        ] {
            progress("trajectories", 0.99);
            let mut mjob = job.clone();
            mjob.method.name = name;
            if let Ok(run) = evaluate(&mjob, &fine)?.coarse_run {
                trajectories.push((format!("{name:?}"), probe0_x(&run, probes)));
            }
        }
    }
    progress("done", 1.0);
    Ok(Sweep {
        scene: scene.to_string(),
        fine_elements: fine.model.mesh.num_tets(),
        fine_step_ms: fine.case.is_dynamic().then_some(fine.run.step_ms),
        points,
        trajectories,
        time_step_s: fine.case.time_step_s,
    })
}

/// One CSV row per point.
pub fn to_csv(s: &Sweep) -> String {
    let mut out = String::from(
        "coarse_cells,coarse_elements,modes,derivatives,strain_levels,constraint,weighting,training_set,t_h_s,step_ms,freq_err_mean,freq_err_max,error,pareto_t_h,pareto_step,failure\n",
    );
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.6e}"));
    for p in &s.points {
        let c = &p.config;
        out.push_str(&format!(
            "{}x{}x{},{},{},{},{},{:?},{:?},{:?},{:.4},{},{:.6},{:.6},{},{},{},{}\n",
            c.coarse_cells[0],
            c.coarse_cells[1],
            c.coarse_cells[2],
            p.coarse_elements,
            c.modes,
            c.derivatives,
            c.strain_levels
                .iter()
                .map(|l| l.to_string())
                .collect::<Vec<_>>()
                .join(";"),
            c.constraint,
            c.weighting,
            c.training_set,
            p.t_h_s,
            opt(p.step_ms),
            p.freq_err_mean,
            p.freq_err_max,
            opt(p.error),
            p.pareto_t_h,
            p.pareto_step,
            p.failure.as_deref().unwrap_or("").replace(',', ";")
        ));
    }
    out
}
