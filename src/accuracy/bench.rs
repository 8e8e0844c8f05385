//! The paper's Table 1 on this machine, with accuracy columns: one scene,
//! the fine model and every method side by side in one run.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::CoarseLocator;
use super::frequencies::{FREQUENCY_MODES, FrequencyReport, fine_reference, frequency_report};
use super::horizon::{TrajectoryMetrics, trajectory_metrics};
use super::metrics::displacement_error;
use super::simulation::{Recorded, simulate_case, simulate_loaded};
use super::variants::Variant;
use crate::fem::FemModel;
use crate::job::{self, HeldSet, Job, JobError, LoadCase, MethodName, ValidJob};
use crate::modal::ModalBasis;
use crate::pipeline::{self, PipelineError, RunOptions};
use crate::result::HomogenizationResult;
use crate::result::coarse_model;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FineRow {
    /// Median wall time of one time step, one thread (null for static scenes).
    pub step_ms: Option<f64>,
    pub static_s: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodRow {
    /// The variant's label (`variants::variant`).
    pub label: String,
    pub name: MethodName,
    /// Homogenization wall time, all cores.
    pub t_h_s: f64,
    pub step_ms: Option<f64>,
    pub freq_err_mean: f64,
    pub freq_err_max: f64,
    /// Fine modes whose best coarse partner has MAC < 0.5.
    pub unreliable_pairs: usize,
    pub static_err: Option<f64>,
    pub traj_err: Option<f64>,
    /// Dynamic scenes: traj_err over the first fine period and 0.25 / 0.5 /
    /// 1 s, and the amplitude-envelope error (see `horizon`).
    pub trajectory: Option<TrajectoryMetrics>,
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
    Job(#[from] JobError),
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

/// The fine side of a comparison, computed once per scene: the reference
/// modes and the fine model's run of the load case (one thread).
pub struct FineSide {
    pub model: FemModel,
    pub basis: ModalBasis,
    pub run: Recorded,
    pub case: LoadCase,
    /// Rest positions of the vertices the case's hold takes on the fine
    /// mesh: where a coarse model is held (`HeldSet::NearestTo`).
    pub held_points: Vec<Vector3<f64>>,
}

impl FineSide {
    pub fn new(job: &Job) -> Result<Self, BenchError> {
        let case = job.validation.clone().ok_or(BenchError::NoLoadCase)?;
        let (model, basis) = fine_reference(job, FREQUENCY_MODES)?;
        let fixed = job::fixed_vertices(job);
        let run = on_one_thread(|| simulate_case(&model, &fixed, &case, HeldSet::InBox))?;
        let held_points = case.held_points(&model.mesh.vertices, &fixed);
        Ok(Self {
            model,
            basis,
            run,
            case,
            held_points,
        })
    }

    /// The fine first mode's period (s).
    pub fn first_period_s(&self) -> f64 {
        self.basis.frequencies_hz().first().map_or(f64::NAN, |f| 1.0 / f)
    }

    /// The horizon metrics of a coarse run of the same dynamic case.
    pub fn trajectory_metrics(&self, coarse: &Recorded) -> TrajectoryMetrics {
        trajectory_metrics(
            &self.run.probes,
            &coarse.probes,
            self.case.probes.len(),
            self.case.time_step_s,
            self.first_period_s(),
        )
    }
}

/// One homogenization of a job, measured against the fine side.
pub struct Evaluation {
    pub result: HomogenizationResult,
    pub frequencies: FrequencyReport,
    /// The coarse model's run of the load case, or why it failed.
    pub coarse_run: Result<Recorded, String>,
    pub static_err: Option<f64>,
    pub traj_err: Option<f64>,
    pub trajectory: Option<TrajectoryMetrics>,
}

impl Evaluation {
    pub fn step_ms(&self, fine: &FineSide) -> Option<f64> {
        self.coarse_run
            .as_ref()
            .ok()
            .filter(|_| fine.case.is_dynamic())
            .map(|r| r.step_ms)
    }
}

/// Homogenizes `job` (all cores), then compares its coarse model with the
/// fine side: frequencies, and the load case on one thread. A failing coarse
/// simulation is reported in the evaluation, not returned as an error.
pub fn evaluate(job: &Job, fine: &FineSide) -> Result<Evaluation, BenchError> {
    let result = pipeline::run(&ValidJob::new(job.clone())?, &RunOptions::default())?;
    let coarse = coarse_model(&result).map_err(PipelineError::from)?;
    compare(job, result, &coarse, fine)
}

/// A result (with its coarse model) against the fine side: frequencies,
/// and the load case on one thread (`homogenizer validate`, and every
/// evaluation).
pub fn compare(
    job: &Job,
    result: HomogenizationResult,
    coarse: &FemModel,
    fine: &FineSide,
) -> Result<Evaluation, BenchError> {
    let frequencies = frequency_report(job, &fine.model, &fine.basis, coarse)?;
    let coarse_fixed = job::coarse_fixed_vertices(job, &coarse.mesh);
    let probes: Vec<Vector3<f64>> = fine.case.probes.iter().map(|p| Vector3::from(*p)).collect();
    let at_probes = CoarseLocator::new(job, &coarse.mesh).at_points(&coarse.mesh, &probes);
    let held = HeldSet::NearestTo(&fine.held_points);
    let coarse_run = on_one_thread(|| simulate_loaded(coarse, &coarse_fixed, &fine.case, held, None, Some(&at_probes)))
        .map(|(_, r)| r)
        .map_err(|e| e.to_string());
    let (static_err, traj_err) = match &coarse_run {
        Ok(run) => load_case_errors(&fine.run, run, fine.case.is_dynamic()),
        Err(_) => (None, None),
    };
    let trajectory = match &coarse_run {
        Ok(run) if fine.case.is_dynamic() => Some(fine.trajectory_metrics(run)),
        _ => None,
    };
    Ok(Evaluation {
        result,
        frequencies,
        coarse_run,
        static_err,
        traj_err,
        trajectory,
    })
}

/// Benchmarks the method `variants` on `job` (which must carry a load case).
pub fn bench(
    scene: &str,
    job: &Job,
    variants: &[Variant],
    progress: &(dyn Fn(&str, f64) + Sync),
) -> Result<BenchReport, BenchError> {
    let total = variants.len() as f64 + 1.0;
    progress("fine simulation", 0.0);
    let fine = FineSide::new(job)?;
    let mut rows = Vec::new();
    let mut coarse_elements = 0;
    for (k, v) in variants.iter().enumerate() {
        progress(&v.label, (k as f64 + 1.0) / total);
        let mut mjob = job.clone();
        mjob.method = v.method.clone();
        let ev = evaluate(&mjob, &fine)?;
        coarse_elements = ev.result.elements.len();
        rows.push(MethodRow {
            label: v.label.clone(),
            name: v.method.name,
            t_h_s: ev.result.timings_s.total,
            step_ms: ev.step_ms(&fine),
            freq_err_mean: ev.frequencies.mean,
            freq_err_max: ev.frequencies.max,
            unreliable_pairs: ev.frequencies.unreliable,
            static_err: ev.static_err,
            traj_err: ev.traj_err,
            trajectory: ev.trajectory,
            error: ev.coarse_run.err(),
        });
    }
    progress("done", 1.0);
    Ok(BenchReport {
        scene: scene.to_string(),
        fine_elements: fine.model.mesh.num_tets(),
        coarse_elements,
        fine: FineRow {
            step_ms: fine.case.is_dynamic().then_some(fine.run.step_ms),
            static_s: fine.run.static_s,
        },
        methods: rows,
    })
}
