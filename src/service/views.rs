//! What the API shows of a job (the views the routes and the event stream
//! share) and how a job route finds its job.

use axum::extract::{FromRequestParts, Path};
use axum::http::request::Parts;
use serde::Serialize;

use super::AppState;
use super::error::ApiError;
use super::store::{JobRow, Status};
use crate::job::Problem;

/// An RFC 3339 UTC timestamp (millisecond precision) of unix milliseconds;
/// the calendar is the `time` crate's. Outside its years (±9999) the
/// nearest representable instant: a database holds no such times.
pub fn rfc3339(ms: i64) -> String {
    let t = time::OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000).unwrap_or(if ms < 0 {
        time::PrimitiveDateTime::MIN.assume_utc()
    } else {
        time::PrimitiveDateTime::MAX.assume_utc()
    });
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second(),
        t.millisecond()
    )
}

#[derive(Serialize)]
pub struct JobError {
    pub code: String,
    pub message: String,
}

#[derive(Serialize)]
pub struct JobTimings {
    /// Seconds from submission to the start of the (last) run.
    pub queued_s: Option<f64>,
    /// Seconds of the (last) run, once finished.
    pub run_s: Option<f64>,
    /// The pipeline's `timings_s` of a succeeded job.
    pub stages: Option<serde_json::Value>,
}

/// A job's status as the API shows it.
#[derive(Serialize)]
pub struct JobView {
    pub id: String,
    pub status: Status,
    pub stage: Option<String>,
    pub progress: f64,
    pub attempts: i64,
    pub cancel_requested: bool,
    pub worker: Option<String>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub updated_at: String,
    pub error: Option<JobError>,
    pub timings: JobTimings,
    pub warnings: Vec<Problem>,
}

impl From<JobRow> for JobView {
    fn from(r: JobRow) -> Self {
        let secs = |a: Option<i64>, b: Option<i64>| a.zip(b).map(|(a, b)| (b - a) as f64 / 1e3);
        JobView {
            timings: JobTimings {
                queued_s: secs(Some(r.created_at), r.started_at),
                run_s: if r.status.is_terminal() {
                    secs(r.started_at, r.finished_at)
                } else {
                    None
                },
                stages: r.timings,
            },
            error: r.error_code.map(|code| JobError {
                code,
                message: r.error_message.unwrap_or_default(),
            }),
            id: r.id,
            status: r.status,
            stage: r.stage,
            progress: r.progress,
            attempts: r.attempts,
            cancel_requested: r.cancel_requested,
            worker: r.worker,
            created_at: rfc3339(r.created_at),
            started_at: r.started_at.map(rfc3339),
            finished_at: r.finished_at.map(rfc3339),
            updated_at: rfc3339(r.updated_at),
            warnings: r.warnings,
        }
    }
}

/// The `{id}` of a job route, a UUID: anything else, a path segment that is
/// not UTF-8 (`%ff`) included, is a problem+json 400 before the database
/// sees it.
pub struct JobId(pub String);

impl<S: Send + Sync> FromRequestParts<S> for JobId {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let Path(id) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| ApiError::bad_request(format!("job id: {}", e.body_text())))?;
        parse_id(&id).map(JobId)
    }
}

/// Job ids are UUIDs; anything else is refused before the database sees it.
pub fn parse_id(id: &str) -> Result<String, ApiError> {
    uuid::Uuid::try_parse(id)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| ApiError::bad_request(format!("job id '{}' is not a UUID", truncate(id, 80))))
}

pub(super) fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}

pub(super) async fn find(state: &AppState, id: &str) -> Result<JobRow, ApiError> {
    state
        .store
        .get(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job with id {id}")))
}
