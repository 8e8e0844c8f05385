//! The paper's Table 1 on this machine, with accuracy columns: one scene,
//! the fine model and every method side by side in one run.

use serde::{Deserialize, Serialize};

use super::frequencies::{FREQUENCY_MODES, fine_reference, frequency_report};
use super::metrics::displacement_error;
use super::simulation::{Recorded, simulate_case};
use crate::job::{self, Job, MethodName};
use crate::pipeline::{self, PipelineError};
use crate::simulate::coarse_model;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FineRow {
    /// Median wall time of one time step, one thread (null for static scenes).
    pub step_ms: Option<f64>,
    pub static_s: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodRow {
    pub name: MethodName,
    /// Homogenization wall time, all cores.
    pub t_h_s: f64,
    pub step_ms: Option<f64>,
    pub freq_err_mean: f64,
    pub freq_err_max: f64,
    pub static_err: Option<f64>,
    pub traj_err: Option<f64>,
    /// Why the coarse simulation failed, when it did (metrics then null).
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchReport {
    pub scene: String,
    pub fine_elements: usize,
    pub coarse_elements: usize,
    pub fine: FineRow,
    pub methods: Vec<MethodRow>,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error("fine simulation: {0}")]
    FineSimulation(#[from] crate::simulate::SimError),
    #[error("the job has no `validation` load case")]
    NoLoadCase,
}

/// Runs `f` on a one-thread rayon pool: step times are quoted per thread.
pub fn on_one_thread<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

/// Fine against coarse on the job's load case: (static_err, traj_err).
pub fn load_case_errors(fine: &Recorded, coarse: &Recorded, dynamic: bool) -> (Option<f64>, Option<f64>) {
    let n = fine.probes.len().min(coarse.probes.len());
    let err = displacement_error(&fine.probes[..n], &coarse.probes[..n]);
    if dynamic { (None, Some(err)) } else { (Some(err), None) }
}

/// Benchmarks `methods` on `job` (which must carry a load case).
pub fn bench(
    scene: &str,
    job: &Job,
    methods: &[MethodName],
    progress: &(dyn Fn(&str, f64) + Sync),
) -> Result<BenchReport, BenchError> {
    let case = job.validation.clone().ok_or(BenchError::NoLoadCase)?;
    let total = methods.len() as f64 + 1.0;
    progress("fine simulation", 0.0);
    let (fine_model, fine_basis) = fine_reference(job, FREQUENCY_MODES)?;
    let fixed = job::fixed_vertices(job);
    let fine_run = on_one_thread(|| simulate_case(&fine_model, &fixed, &case))?;
    let mut rows = Vec::new();
    let mut coarse_elements = 0;
    for (k, &name) in methods.iter().enumerate() {
        progress(&format!("{name:?}"), (k as f64 + 1.0) / total);
        let mut mjob = job.clone();
        mjob.method.name = name;
        let result = pipeline::run(&mjob, None, &|_, _| {})?;
        coarse_elements = result.elements.len();
        let coarse = coarse_model(&result).map_err(PipelineError::from)?;
        let freq = frequency_report(&mjob, &fine_model, &fine_basis, &coarse)?;
        let coarse_fixed = job::coarse_fixed_vertices(job, &coarse.mesh);
        let sim = on_one_thread(|| simulate_case(&coarse, &coarse_fixed, &case));
        let (step_ms, static_err, traj_err, error) = match sim {
            Ok(run) => {
                let (s, t) = load_case_errors(&fine_run, &run, case.is_dynamic());
                (case.is_dynamic().then_some(run.step_ms), s, t, None)
            }
            Err(e) => (None, None, None, Some(e.to_string())),
        };
        rows.push(MethodRow {
            name,
            t_h_s: result.timings_s.total,
            step_ms,
            freq_err_mean: freq.mean,
            freq_err_max: freq.max,
            static_err,
            traj_err,
            error,
        });
    }
    progress("done", 1.0);
    Ok(BenchReport {
        scene: scene.to_string(),
        fine_elements: fine_model.mesh.num_tets(),
        coarse_elements,
        fine: FineRow {
            step_ms: case.is_dynamic().then_some(fine_run.step_ms),
            static_s: fine_run.static_s,
        },
        methods: rows,
    })
}
