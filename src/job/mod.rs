//! The job: what a client asks for (JSON format, version 1), how it is
//! checked, and how a valid job becomes finite-element models.
//!
//! [`load_job`] is the one way from text to a runnable [`ValidJob`]
//! (parse, import mesh files given as text, bound, validate): the CLI, a
//! submission and the worker that runs it all call it.
//!
//! Field names are a contract with clients: extend, never rename. Unknown
//! fields are an error so that typos are never silently ignored.

mod build;
mod cost;
mod format;
mod intake;
mod limits;
mod load_case;
mod parse;
mod region;
mod resolve;
mod strict;
mod summary;
mod validate;

pub use crate::modal::DEFAULT_MODES;
pub use build::{
    coarse_fixed_vertices, coarse_mesh, coarse_split, fine_mesh, fine_model, fixed_vertices, fixed_vertices_of,
};
pub use cost::{CostEstimate, estimate_cost, factor_entries};
pub use format::{
    CoarseGrid, Constraint, CorrectionKind, CorrectionSpec, DEFAULT_STRAIN_LEVELS, FineMesh, FixedSpec, Job, MeshSpec,
    Method, MethodName, PAPER_STRAIN_LEVEL, Preset, Prior, Target, TrainingSet, Weighting,
};
pub use intake::{JobError, ValidJob, load_job, load_job_within};
pub use limits::{Limits, element_count, estimated_result_bytes};
pub use load_case::{HeldSet, Hold, HoldRotation, LoadCase, Rayleigh};
pub use parse::{ParseError, parse_job};
pub use region::FixedBox;
pub use resolve::{TETGEN_ELE, apply_materials, import_mesh, resolve_imports};
pub use summary::{JobSummary, MaterialUse, summarize};
pub use validate::{MAX_PROBLEMS, Problem, Report, validate};
