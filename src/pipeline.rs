//! The one pipeline every front end calls (CLI today, the HTTP service
//! later): job -> fine FE model -> modes -> modal derivatives -> ...
//!
//! Stages report progress through a callback (stage name, fraction 0..1).

use std::time::Instant;

use serde::Serialize;

use crate::job::{self, Job, MethodName};
use crate::modal::{self, FineSystem, ModalBasis, ModalDerivative, ModalError, ModalOptions};

/// Receives (stage, fraction of the stage done).
pub type ProgressFn<'a> = &'a (dyn Fn(&str, f64) + Sync);

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("fine model: {0}")]
    Fem(#[from] crate::fem::FemError),
    #[error(transparent)]
    Modal(#[from] ModalError),
}

/// Wall times of the fine-model stages, seconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FineTimings {
    pub fem: f64,
    pub modes: f64,
    pub derivatives: f64,
}

/// The fine-model stages' output: everything that depends only on the fine
/// mesh, materials, boundary and mode count.
pub struct FineStage {
    pub system: FineSystem,
    pub basis: ModalBasis,
    pub derivatives: Vec<ModalDerivative>,
    pub timings: FineTimings,
}

/// FEM, modal analysis and (unless the method needs none) modal derivatives.
pub fn fine_stage(job: &Job, progress: ProgressFn) -> Result<FineStage, PipelineError> {
    let t = Instant::now();
    progress("fem", 0.0);
    let model = job::fine_model(job)?;
    let fixed = job::fixed_vertices(job);
    let system = FineSystem::new(model, &fixed)?;
    progress("fem", 1.0);
    let fem = t.elapsed().as_secs_f64();

    let t = Instant::now();
    progress("modes", 0.0);
    let basis = modal::modal_basis(
        &system,
        &ModalOptions {
            modes: job.method.modes,
            ..ModalOptions::default()
        },
    )?;
    progress("modes", 1.0);
    let modes = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let pairs = match job.method.name {
        MethodName::NonlinearModal => {
            modal::derivative_pairs(&basis.eigenvalues, job.method.derivative_cutoff)
        }
        _ => Vec::new(),
    };
    progress("derivatives", 0.0);
    let derivatives = modal::modal_derivatives(&system, &basis, &pairs)?;
    progress("derivatives", 1.0);
    let derivatives_s = t.elapsed().as_secs_f64();
    Ok(FineStage {
        system,
        basis,
        derivatives,
        timings: FineTimings {
            fem,
            modes,
            derivatives: derivatives_s,
        },
    })
}

/// The `modes` section of a result.
#[derive(Clone, Debug, Serialize)]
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
