//! The job: what a client asks for (JSON format, version 1), how it is
//! checked, and how a valid job becomes finite-element models.
//!
//! Field names are a contract with clients: extend, never rename. Unknown
//! fields are an error so that typos are never silently ignored.

mod build;
mod format;
mod load_case;
mod parse;
mod resolve;
mod summary;
mod validate;

pub use build::{coarse_fixed_vertices, coarse_mesh, fine_mesh, fine_model, fixed_vertices, fixed_vertices_of};
pub use format::{
    CoarseGrid, Constraint, CorrectionKind, CorrectionSpec, DEFAULT_MODES, DEFAULT_STRAIN_LEVELS, FineMesh, FixedBox,
    FixedSpec, Job, MeshSpec, Method, MethodName, PAPER_STRAIN_LEVEL, Preset, Prior, Weighting,
};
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
    let mut job = parse_job(text)?;
    resolve_imports(&mut job).map_err(JobError::Invalid)?;
    let report = validate(&job);
    if report.errors.is_empty() {
        Ok((job, report.warnings))
    } else {
        Err(JobError::Invalid(report.errors))
    }
}
