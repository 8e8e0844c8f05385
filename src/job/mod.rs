//! The job: what a client asks for (JSON format, version 1), how it is
//! checked, and how a valid job becomes finite-element models.
//!
//! Field names are a contract with clients: extend, never rename. Unknown
//! fields are an error so that typos are never silently ignored.

mod build;
mod format;
mod limits;
mod load_case;
mod parse;
mod resolve;
mod strict;
mod summary;
mod validate;

pub use build::{coarse_fixed_vertices, coarse_mesh, fine_mesh, fine_model, fixed_vertices, fixed_vertices_of};
pub use format::{
    CoarseGrid, Constraint, CorrectionKind, CorrectionSpec, DEFAULT_MODES, DEFAULT_STRAIN_LEVELS, FineMesh, FixedBox,
    FixedSpec, Job, MeshSpec, Method, MethodName, PAPER_STRAIN_LEVEL, Preset, Prior, Weighting,
};
pub use limits::{Limits, element_count, estimated_result_bytes};
pub use load_case::{Hold, HoldRotation, LoadCase, Rayleigh};
pub use parse::{ParseError, parse_job};
pub use resolve::{TETGEN_ELE, apply_materials, import_mesh, resolve_imports};
pub use summary::{JobSummary, MaterialUse, summarize};
pub use validate::{MAX_PROBLEMS, Problem, Report, validate};

/// A job that failed to parse or validate, with everything a user needs to fix it.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("{0}")]
    Parse(#[from] ParseError),
    #[error("invalid job ({} problem{}):\n{}", .0.len(), if .0.len() == 1 { "" } else { "s" },
        .0.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<Problem>),
}

/// Parses, imports mesh files given as text (`format` + `data`) into the
/// explicit form, and validates; returns the job with its warnings.
pub fn load_job(text: &str) -> Result<(Job, Vec<Problem>), JobError> {
    load_job_within(text, &Limits::NONE)
}

/// `load_job` within a server's `limits`: the one intake of the CLI, of a
/// submission and of the worker that runs it. The element bound is
/// checked after the import (every job form counts alike) and before
/// validation (whose cost grows with the mesh).
pub fn load_job_within(text: &str, limits: &Limits) -> Result<(Job, Vec<Problem>), JobError> {
    let mut job = parse_job(text)?;
    resolve_imports(&mut job).map_err(JobError::Invalid)?;
    if let Some(p) = limits::check_elements(&job, limits) {
        return Err(JobError::Invalid(vec![p]));
    }
    let mut report = validate(&job);
    if report.errors.is_empty()
        && let Some(p) = limits::check_result_size(&job, limits)
    {
        report.errors.push(p);
    }
    if report.errors.is_empty() {
        Ok((job, report.warnings))
    } else {
        Err(JobError::Invalid(report.errors))
    }
}
