//! The one pipeline every front end calls (the CLI, the service's worker,
//! the accuracy measurements): job -> fine FE model -> modes -> modal
//! derivatives -> transfer, overlaps, per-element fits -> global
//! correction -> result.
//!
//! - `fine_stage`: FEM, modes, derivatives (or their cached data).
//! - `cache`: what the fine stages produce and where it is kept, by a
//!   content hash of what it depends on.
//! - `correction_stage`: the global correction from the job and the fits.
//!
//! Stages report progress through a callback (stage name, fraction 0..1).

mod cache;
mod correction_stage;
mod fine_stage;
mod scene_stage;

use std::time::Instant;

use crate::fit::{CorrectionError, FineFields, HomogenizeError, homogenize_with_fields};
use crate::job::{self, MeshSpec, ValidJob};
use crate::mesh::TetMesh;
use crate::modal::ModalError;
use crate::result::{Diagnostics, HomogenizationResult, ModesSummary, Timings};
use crate::transfer::SplitMesh;

pub use cache::{DirCache, FineCache, FineData, FineTimings, fine_cache_key};
pub use correction_stage::{FineReference, run_correction};
pub use fine_stage::{FineStage, fine_stage};
pub use scene_stage::SceneTraining;

/// Receives (stage, fraction of the stage done).
pub type ProgressFn<'a> = &'a (dyn Fn(&str, f64) + Sync);

/// Polled between and inside the long stages; `true` stops the job with
/// `PipelineError::Cancelled`.
pub type CancelFn<'a> = &'a (dyn Fn() -> bool + Sync);

/// How a job runs: where the fine stages' data are kept, who hears of the
/// progress, who may stop it. The default: no cache, silent, never stopped.
#[derive(Clone, Copy, Default)]
pub struct RunOptions<'a> {
    pub cache: Option<&'a dyn FineCache>,
    pub progress: Option<ProgressFn<'a>>,
    pub cancel: Option<CancelFn<'a>>,
}

fn silent(_: &str, _: f64) {}

fn never() -> bool {
    false
}

impl<'a> RunOptions<'a> {
    fn progress(&self) -> ProgressFn<'a> {
        self.progress.unwrap_or(&silent)
    }

    fn cancel(&self) -> CancelFn<'a> {
        self.cancel.unwrap_or(&never)
    }
}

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
    /// The accuracy planner (`method.target`) found nothing to return.
    #[error("{0}")]
    Plan(String),
}

impl PipelineError {
    /// The job's input is at fault (e.g. a frequency band holding no
    /// mode), though only the numerics could tell: the message names the field.
    pub fn is_input(&self) -> bool {
        matches!(self, PipelineError::Modal(m) if m.is_input())
    }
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

/// Runs a validated job end to end: the one compute entry of every front
/// end ([`fine_stage`] is its first half, for `homogenizer modes`).
pub fn run(job: &ValidJob, options: &RunOptions) -> Result<HomogenizationResult, PipelineError> {
    let (progress, cancelled) = (options.progress(), options.cancel());
    let t = Instant::now();
    let fine = fine_stage(job, options)?;
    let (coarse, split) = coarse_of(job, &fine.model.mesh, cancelled)?;
    let data = &fine.data;
    let mut method = job.method.fit_options();
    let scene_fields: Vec<&[f64]> = data.scene.iter().filter_map(|s| s.response.as_deref()).collect();
    if let Some(scene) = &data.scene {
        method.strain_levels = scene.report.strain_levels.clone();
    }
    let mut h = homogenize_with_fields(
        &fine.model,
        &coarse,
        split.as_ref(),
        &method,
        &FineFields {
            modal: Some((&data.basis, &data.derivatives)),
            harmonic: data.harmonic.as_deref(),
            extra: &scene_fields,
        },
        progress,
        cancelled,
    )?;
    let tc = Instant::now();
    let correction = run_correction(
        job,
        &FineReference {
            model: &fine.model,
            basis: &data.basis,
            shape_modes: &data.shape_modes,
            gravity: data.gravity.as_ref(),
        },
        &coarse,
        split.as_ref(),
        &mut h,
        progress,
        cancelled,
    )?;
    let correction_s = tc.elapsed().as_secs_f64();
    let (tensor_bounds, pieces) = element_diagnostics(&fine.model, &mut h);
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
            material_pieces: Some(pieces),
            virtual_nodes: split.as_ref().map(SplitMesh::report),
            scene_training: data.scene.as_ref().map(|s| s.report.clone()),
            plan: None,
        },
    })
}

/// The job's coarse mesh, split by its virtual nodes when the job asks
/// for them and its material falls apart in some element.
fn coarse_of(
    job: &ValidJob,
    fine: &TetMesh,
    cancelled: CancelFn<'_>,
) -> Result<(TetMesh, Option<SplitMesh>), PipelineError> {
    let coarse = job::coarse_mesh(job, &fine.bounding_box());
    if !job.method.effective().virtual_nodes {
        return Ok((coarse, None));
    }
    let overlaps = crate::transfer::overlap_volumes_cancellable(fine, &coarse, cancelled)
        .ok_or(PipelineError::Cancelled { stage: "overlaps" })?;
    Ok(match crate::transfer::split_by_material(fine, &coarse, &overlaps) {
        Some(s) => (s.mesh.clone(), Some(s)),
        None => (coarse, None),
    })
}

/// The tensors against the Hill bounds and the material's pieces per coarse
/// element, with their warnings.
fn element_diagnostics(
    fine: &crate::fem::FemModel,
    h: &mut crate::fit::Homogenized,
) -> (crate::fit::TensorBounds, crate::transfer::MaterialPieces) {
    let (tensor_bounds, overly_stiff) = crate::fit::tensor_bounds(fine, &h.coarse_volumes, &h.overlaps, &h.elements);
    if !overly_stiff.is_empty() {
        h.warnings.push(format!(
            "{} coarse elements are stiffer than {}x the stiffest fine material they overlap (first: {:?})",
            overly_stiff.len(),
            crate::fit::STIFFNESS_WARNING_FACTOR,
            &overly_stiff[..overly_stiff.len().min(10)]
        ));
    }
    let pieces = crate::transfer::material_pieces(&fine.mesh, &h.overlaps);
    if pieces.detached_share >= crate::transfer::WARN_DETACHED_SHARE {
        h.warnings.push(format!(
            "{} coarse elements hold the fine material in two or more separate pieces (up to {}; first: {:?}; {:.1} % of the material outside each element's largest piece): the coarse model ties those parts together, stiffer than the fine body; a finer coarse grid separates them",
            pieces.split_elements,
            pieces.max_pieces,
            pieces.first,
            100.0 * pieces.detached_share
        ));
    }
    (tensor_bounds, pieces)
}
