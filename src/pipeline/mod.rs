//! The one pipeline every front end calls (the CLI today, the HTTP service
//! later): job -> fine FE model -> modes -> modal derivatives -> transfer,
//! overlaps, per-element fits -> result.
//!
//! Stages report progress through a callback (stage name, fraction 0..1).
//! The fine-model stages are cached by a content hash of what they depend on.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::fem::FemModel;
use crate::fit::{CoarseElement, CorrectionError, CorrectionReport, HomogenizeError, homogenize};
use crate::job::{self, Job, MeshSpec, MethodName};
use crate::modal::{self, FineSystem, ModalBasis, ModalDerivative, ModalError, ModalOptions};

/// Receives (stage, fraction of the stage done).
pub type ProgressFn<'a> = &'a (dyn Fn(&str, f64) + Sync);

/// Polled between and inside the long stages; `true` stops the job with
/// `PipelineError::Cancelled`.
pub type CancelFn<'a> = &'a (dyn Fn() -> bool + Sync);

/// Bump when the cached data or how it is computed changes.
const CACHE_FORMAT: u32 = 3;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("fine model: {0}")]
    Fem(#[from] crate::fem::FemError),
    #[error(transparent)]
    Modal(#[from] ModalError),
    #[error("homogenization: {0}")]
    Homogenize(HomogenizeError),
    #[error("cancelled during {stage}")]
    Cancelled { stage: &'static str },
    #[error("{0}")]
    Correction(CorrectionError),
}

impl From<CorrectionError> for PipelineError {
    fn from(e: CorrectionError) -> Self {
        match e {
            CorrectionError::Cancelled => PipelineError::Cancelled { stage: "correction" },
            e => PipelineError::Correction(e),
        }
    }
}

/// A cancel inside homogenization is a cancel of the pipeline, not a
/// homogenization failure.
impl From<HomogenizeError> for PipelineError {
    fn from(e: HomogenizeError) -> Self {
        match e {
            HomogenizeError::Cancelled { stage } => PipelineError::Cancelled { stage },
            e => PipelineError::Homogenize(e),
        }
    }
}

/// Wall times of the fine-model stages, seconds.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FineTimings {
    pub fem: f64,
    pub modes: f64,
    pub derivatives: f64,
}

/// What the fine-model stages produce: depends only on the fine mesh,
/// materials, boundary, mode count and derivative selection.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FineData {
    pub basis: ModalBasis,
    pub derivatives: Vec<ModalDerivative>,
    /// Unit-gravity responses (none for free-floating bodies).
    #[serde(default)]
    pub gravity: Option<modal::GravityResponses>,
    pub timings: FineTimings,
}

/// The fine model and its modal data.
pub struct FineStage {
    pub model: FemModel,
    pub data: FineData,
    /// Whether `data` came from the cache.
    pub cache_hit: bool,
    pub cache_key: String,
}

/// The content hash the fine stages are cached under.
pub fn fine_cache_key(job: &Job) -> String {
    #[derive(Serialize)]
    struct Key<'a> {
        format: u32,
        version: &'a str,
        fine_mesh: &'a job::FineMesh,
        fixed: Vec<usize>,
        modes: usize,
        derivative_cutoff: Option<f64>,
    }
    let key = Key {
        format: CACHE_FORMAT,
        version: env!("CARGO_PKG_VERSION"),
        fine_mesh: &job.fine_mesh,
        fixed: job::fixed_vertices(job),
        modes: job.method.modes,
        derivative_cutoff: (job.method.name == MethodName::NonlinearModal).then_some(job.method.derivative_cutoff),
    };
    let bytes = serde_json::to_vec(&key).expect("key serialises");
    Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Where the fine stages' data are kept between runs, by content hash
/// ([`fine_cache_key`]): a local directory ([`DirCache`]) for the CLI, the
/// database for the service (so every node reuses any node's work).
pub trait FineCache: Sync {
    /// `None` when absent or unreadable: the stages are recomputed.
    fn load(&self, key: &str) -> Option<FineData>;
    /// A failed store only costs the reuse.
    fn store(&self, key: &str, data: &FineData);
}

/// The cache as files `fine-<key>.json` in a directory (created on first
/// store; several processes may share it).
pub struct DirCache {
    pub dir: std::path::PathBuf,
}

impl DirCache {
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_path_buf() }
    }

    fn file(&self, key: &str) -> std::path::PathBuf {
        self.dir.join(format!("fine-{key}.json"))
    }
}

impl FineCache for DirCache {
    fn load(&self, key: &str) -> Option<FineData> {
        let text = std::fs::read(self.file(key)).ok()?;
        serde_json::from_slice(&text).ok()
    }

    fn store(&self, key: &str, data: &FineData) {
        write_cache(&self.file(key), data);
    }
}

/// FEM, modal analysis and (for `nonlinear-modal`) modal derivatives,
/// read from / written to the cache directory when given.
pub fn fine_stage(job: &Job, cache: Option<&Path>, progress: ProgressFn) -> Result<FineStage, PipelineError> {
    let dir = cache.map(DirCache::new);
    fine_stage_cancellable(job, dir.as_ref().map(|d| d as &dyn FineCache), progress, &|| false)
}

/// `fine_stage`, checking `cancelled` between its stages.
pub fn fine_stage_cancellable(
    job: &Job,
    cache: Option<&dyn FineCache>,
    progress: ProgressFn,
    cancelled: CancelFn,
) -> Result<FineStage, PipelineError> {
    let check = |stage: &'static str| {
        if cancelled() {
            Err(PipelineError::Cancelled { stage })
        } else {
            Ok(())
        }
    };
    let t = Instant::now();
    progress("fem", 0.0);
    let model = job::fine_model(job)?;
    let cache_key = fine_cache_key(job);
    if let Some(data) = cache.and_then(|c| c.load(&cache_key)) {
        progress("fem", 1.0);
        return Ok(FineStage {
            model,
            data,
            cache_hit: true,
            cache_key,
        });
    }
    let fixed = job::fixed_vertices(job);
    let system = FineSystem::new(model, &fixed)?;
    progress("fem", 1.0);
    let fem = t.elapsed().as_secs_f64();

    check("fem")?;
    let t = Instant::now();
    progress("modes", 0.0);
    let (mut basis, factor) = modal::modal_basis_cancellable(
        &system,
        &ModalOptions {
            modes: job.method.modes,
            ..ModalOptions::default()
        },
        cancelled,
    )
    .map_err(|e| match e {
        modal::ModalError::Cancelled { .. } => PipelineError::Cancelled { stage: "modes" },
        e => e.into(),
    })?;
    // before the derivatives: everything downstream then depends on the
    // degenerate eigenspaces, not on the basis the solver returned in them
    modal::canonicalize_clusters(&system, &mut basis);
    progress("modes", 1.0);
    let modes = t.elapsed().as_secs_f64();

    check("modes")?;
    let t = Instant::now();
    let pairs = match job.method.name {
        MethodName::NonlinearModal => modal::derivative_pairs(&basis.eigenvalues, job.method.derivative_cutoff),
        _ => Vec::new(),
    };
    progress("derivatives", 0.0);
    let derivatives = modal::modal_derivatives(&system, &basis, &factor, &pairs)?;
    let gravity = modal::gravity_responses(&system, &basis, &factor);
    progress("derivatives", 1.0);
    let timings = FineTimings {
        fem,
        modes,
        derivatives: t.elapsed().as_secs_f64(),
    };
    let data = FineData {
        basis,
        derivatives,
        gravity,
        timings,
    };
    if let Some(cache) = cache {
        cache.store(&cache_key, &data);
    }
    Ok(FineStage {
        model: system.model,
        data,
        cache_hit: false,
        cache_key,
    })
}

/// Atomic (temp file + rename); a failed write only costs the reuse.
fn write_cache(file: &Path, data: &FineData) {
    let Ok(bytes) = serde_json::to_vec(data) else { return };
    if let Some(dir) = file.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    // unique per writer: the service's workers share one cache directory
    static WRITER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = file.with_extension(format!("tmp{}-{n}", std::process::id()));
    if std::fs::write(&tmp, bytes).is_ok() {
        let _ = std::fs::rename(&tmp, file);
    }
}

/// The `modes` section of a result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModesSummary {
    pub eigenvalues: Vec<f64>,
    pub frequencies_hz: Vec<f64>,
}

impl ModesSummary {
    pub fn of(basis: &ModalBasis) -> Self {
        Self {
            eigenvalues: basis.eigenvalues.clone(),
            frequencies_hz: basis.frequencies_hz(),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    pub fem: f64,
    pub modes: f64,
    pub derivatives: f64,
    pub transfer: f64,
    pub overlaps: f64,
    pub fit: f64,
    /// The global correction (0 when none ran).
    #[serde(default)]
    pub correction: f64,
    pub total: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    pub method: MethodName,
    pub eigen_residuals: Vec<f64>,
    pub derivative_residuals: Vec<f64>,
    pub modal_derivatives: usize,
    pub rigid_modes_skipped: usize,
    pub training_deformations: usize,
    pub cache_hit: bool,
    pub cache_key: String,
    /// What the global correction did (absent when none ran).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<CorrectionReport>,
    /// The tensors against the Hill bounds and the SPD floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensor_bounds: Option<crate::fit::TensorBounds>,
}

/// The result of a job (JSON; extend, never rename).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HomogenizationResult {
    pub coarse_mesh: MeshSpec,
    /// One per coarse tet, in input order.
    pub elements: Vec<CoarseElement>,
    pub modes: ModesSummary,
    pub timings_s: Timings,
    pub warnings: Vec<String>,
    pub diagnostics: Diagnostics,
}

/// Runs a validated job end to end.
pub fn run(job: &Job, cache: Option<&Path>, progress: ProgressFn) -> Result<HomogenizationResult, PipelineError> {
    let dir = cache.map(DirCache::new);
    run_cancellable(job, dir.as_ref().map(|d| d as &dyn FineCache), progress, &|| false)
}

/// `run`, polling `cancelled` between and inside the long stages.
pub fn run_cancellable(
    job: &Job,
    cache: Option<&dyn FineCache>,
    progress: ProgressFn,
    cancelled: CancelFn,
) -> Result<HomogenizationResult, PipelineError> {
    let t = Instant::now();
    let fine = fine_stage_cancellable(job, cache, progress, cancelled)?;
    let coarse = job::coarse_mesh(job, &fine.model.mesh.bounding_box());
    let data = &fine.data;
    let method = job.method.effective();
    let mut h = homogenize(
        &fine.model,
        &coarse,
        &method,
        Some((&data.basis, &data.derivatives)),
        progress,
        cancelled,
    )?;
    let tc = Instant::now();
    let correction = crate::fit::run_correction(
        job,
        &crate::fit::FineReference {
            model: &fine.model,
            basis: &data.basis,
            gravity: data.gravity.as_ref(),
        },
        &coarse,
        &mut h,
        progress,
        cancelled,
    )?;
    let correction_s = tc.elapsed().as_secs_f64();
    let (tensor_bounds, overly_stiff) =
        crate::fit::tensor_bounds(&fine.model, &h.coarse_volumes, &h.overlaps, &h.elements);
    if !overly_stiff.is_empty() {
        h.warnings.push(format!(
            "{} coarse elements are stiffer than {}x the stiffest fine material they overlap (first: {:?})",
            overly_stiff.len(),
            crate::fit::STIFFNESS_WARNING_FACTOR,
            &overly_stiff[..overly_stiff.len().min(10)]
        ));
    }
    let (ft, ht) = (
        if fine.cache_hit {
            FineTimings::default()
        } else {
            data.timings.clone()
        },
        &h.timings,
    );
    let timings_s = Timings {
        fem: ft.fem,
        modes: ft.modes,
        derivatives: ft.derivatives,
        transfer: ht.transfer,
        overlaps: ht.overlaps,
        fit: ht.fit,
        correction: correction_s,
        total: t.elapsed().as_secs_f64(),
    };
    Ok(HomogenizationResult {
        coarse_mesh: MeshSpec {
            vertices: coarse.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
            tets: coarse.tets.clone(),
            ..MeshSpec::default()
        },
        elements: h.elements,
        modes: ModesSummary::of(&data.basis),
        timings_s,
        warnings: h.warnings,
        diagnostics: Diagnostics {
            method: job.method.name,
            eigen_residuals: data.basis.residuals.clone(),
            derivative_residuals: data.derivatives.iter().map(|d| d.residual).collect(),
            modal_derivatives: data.derivatives.len(),
            rigid_modes_skipped: data.basis.rigid.len(),
            training_deformations: h.deformations,
            cache_hit: fine.cache_hit,
            cache_key: fine.cache_key.clone(),
            correction,
            tensor_bounds: Some(tensor_bounds),
        },
    })
}
