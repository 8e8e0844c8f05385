//! What the API shows of a job (the views the job routes and the event
//! stream share), how a job route finds its job, and a view as a JSON
//! response.

use axum::extract::{FromRequestParts, Path};
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use super::super::AppState;
use super::super::store::{JobRow, Status};
use super::error::{ApiError, truncate};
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

pub(super) async fn find(state: &AppState, id: &str) -> Result<JobRow, ApiError> {
    state
        .store
        .get(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job with id {id}")))
}

/// A view as a JSON response.
pub(super) fn json<T: Serialize>(status: StatusCode, value: &T) -> Response {
    let body = serde_json::to_string(value).expect("views serialise");
    (status, [(header::CONTENT_TYPE, "application/json")], body).into_response()
}

/// A job's view with its `Location`.
pub(super) fn job_response(status: StatusCode, row: JobRow) -> Response {
    let location = format!("/v1/jobs/{}", row.id);
    let mut response = json(status, &JobView::from(row));
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    response
}

#[cfg(test)]
mod tests {
    use super::rfc3339;

    #[test]
    fn timestamps_are_rfc3339_utc_with_milliseconds() {
        // expected values from Python's datetime
        for (ms, text) in [
            (0, "1970-01-01T00:00:00.000Z"),
            (951_782_400_123, "2000-02-29T00:00:00.123Z"),
            (-1, "1969-12-31T23:59:59.999Z"),
            (-2_203_891_200_000, "1900-03-01T00:00:00.000Z"),
            (1_798_239_317_123, "2026-12-25T22:55:17.123Z"),
            (253_402_300_799_999, "9999-12-31T23:59:59.999Z"),
            (i64::MAX, "9999-12-31T23:59:59.999Z"),
        ] {
            assert_eq!(rfc3339(ms), text, "{ms} ms");
        }
    }
}
