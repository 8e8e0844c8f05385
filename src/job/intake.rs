//! The intake: from job text (or a job built in code) to a [`ValidJob`],
//! the only input the pipeline takes.

use super::cost;
use super::format::Job;
use super::limits::{self, Limits};
use super::parse::{ParseError, parse_job};
use super::resolve::resolve_imports;
use super::validate::{Problem, validate};

/// A job that failed to parse or validate, with everything a user needs to fix it.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("{0}")]
    Parse(#[from] ParseError),
    #[error("invalid job ({} problem{}):\n{}", .0.len(), if .0.len() == 1 { "" } else { "s" },
        .0.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<Problem>),
}

/// A job that parsed, had its mesh files imported into the explicit form
/// and passed validation, with its warnings. Made only by [`load_job`]
/// (text) and [`ValidJob::new`] (a job built in code: the scenes, the
/// sweeps); read-only, so it stays valid.
#[derive(Clone, Debug)]
pub struct ValidJob {
    job: Job,
    warnings: Vec<Problem>,
}

impl ValidJob {
    /// Imports `job`'s mesh files given as text and validates it.
    pub fn new(job: Job) -> Result<Self, JobError> {
        Self::within(job, &Limits::NONE)
    }

    /// The element bound is checked after the import (every job form
    /// counts alike) and before validation (whose cost grows with the mesh).
    fn within(mut job: Job, limits: &Limits) -> Result<Self, JobError> {
        resolve_imports(&mut job).map_err(JobError::Invalid)?;
        if let Some(p) = limits::check_elements(&job, limits) {
            return Err(JobError::Invalid(vec![p]));
        }
        let mut report = validate(&job);
        if report.errors.is_empty() {
            report.errors.extend(limits::check_result_size(&job, limits));
            report.errors.extend(cost::check_memory(&job, limits));
        }
        if report.errors.is_empty() {
            Ok(Self {
                job,
                warnings: report.warnings,
            })
        } else {
            Err(JobError::Invalid(report.errors))
        }
    }

    /// Unreferenced vertices, disconnected components, ...
    pub fn warnings(&self) -> &[Problem] {
        &self.warnings
    }

    /// The job, to change and check again.
    pub fn into_job(self) -> Job {
        self.job
    }
}

impl std::ops::Deref for ValidJob {
    type Target = Job;

    fn deref(&self) -> &Job {
        &self.job
    }
}

/// Parses, imports mesh files given as text (`format` + `data`) into the
/// explicit form, and validates.
pub fn load_job(text: &str) -> Result<ValidJob, JobError> {
    load_job_within(text, &Limits::NONE)
}

/// `load_job` within a server's `limits`: the one intake of the CLI, of a
/// submission and of the worker that runs it.
pub fn load_job_within(text: &str, limits: &Limits) -> Result<ValidJob, JobError> {
    ValidJob::within(parse_job(text)?, limits)
}
