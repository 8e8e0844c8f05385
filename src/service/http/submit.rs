//! `POST /v1/jobs`: a job body through the CLI's intake into the queue.
//! Its steps: the server still takes jobs, the media type, the
//! Idempotency-Key, the body within `--body-timeout`, the intake on a
//! blocking thread, the insert and its answer.

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::Response;
use tracing::info;

use super::super::AppState;
use super::super::store::Insert;
use super::error::{ApiError, truncate};
use super::views::job_response;
use crate::job::{JobError as LoadError, Limits, Problem, load_job_within};

/// Longest accepted Idempotency-Key.
const MAX_KEY_LEN: usize = 200;

pub(super) async fn submit(State(state): State<Arc<AppState>>, request: Request) -> Result<Response, ApiError> {
    if *state.stop.borrow() {
        return Err(ApiError::unavailable("the server is shutting down; submit again later"));
    }
    check_content_type(request.headers())?;
    let key = idempotency_key(request.headers())?;
    let body = read_body(&state, request).await?;
    let limits = state.config.limits();
    let warnings = tokio::task::spawn_blocking(move || check_job(&body, &limits).map(|w| (w, body)))
        .await
        .map_err(|e| ApiError::internal(format!("validation failed: {e}")))?;
    let (warnings, body) = warnings?;
    let text = std::str::from_utf8(&body).expect("checked");
    let id = uuid::Uuid::new_v4().to_string();
    let inserted = state
        .store
        .insert(&id, text, key.as_deref(), &warnings, state.config.queue_capacity)
        .await?;
    answer(&state, inserted, key.as_deref()).await
}

/// A Content-Type, where given, is JSON (`application/json` or `*+json`).
fn check_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    let Some(ct) = headers.get(header::CONTENT_TYPE) else {
        return Ok(());
    };
    let ct = ct
        .to_str()
        .unwrap_or("")
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    if ct != "application/json" && !ct.ends_with("+json") {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Unsupported media type",
            format!("Content-Type '{ct}' is not application/json"),
        ));
    }
    Ok(())
}

/// The Idempotency-Key, where given: 1 to [`MAX_KEY_LEN`] visible ASCII
/// characters.
fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let key = v
        .to_str()
        .ok()
        .filter(|k| !k.is_empty() && k.len() <= MAX_KEY_LEN)
        .ok_or_else(|| {
            ApiError::bad_request(format!(
                "Idempotency-Key must be 1 to {MAX_KEY_LEN} visible ASCII characters"
            ))
        })?;
    Ok(Some(key.to_string()))
}

/// The body within --body-timeout (a stalled upload holds no worker, but a
/// connection) and --max-body-bytes; an empty body is a malformed job.
async fn read_body(state: &AppState, request: Request) -> Result<Bytes, ApiError> {
    let timeout = std::time::Duration::from_secs_f64(state.config.body_timeout);
    let body = tokio::time::timeout(timeout, Bytes::from_request(request, &()))
        .await
        .map_err(|_| {
            ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                "request-timeout",
                "Request timeout",
                format!(
                    "the request body did not arrive within this server's {} s",
                    state.config.body_timeout
                ),
            )
        })?;
    let body = body.map_err(|e: BytesRejection| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Payload too large",
                format!(
                    "the request body exceeds this server's limit of {} bytes",
                    state.config.max_body_bytes
                ),
            )
        } else {
            ApiError::bad_request(format!("cannot read the request body: {e}"))
        }
    })?;
    if body.is_empty() {
        return Err(ApiError::malformed_job(Problem {
            field: "job".into(),
            message: "the body is empty; send the job JSON".into(),
        }));
    }
    Ok(body)
}

/// Parses, imports, bounds and validates a job body through the CLI's
/// intake (CPU work: called on a blocking thread); returns its warnings.
fn check_job(body: &[u8], limits: &Limits) -> Result<Vec<Problem>, ApiError> {
    let text = std::str::from_utf8(body).map_err(|e| {
        ApiError::malformed_job(Problem {
            field: "job".into(),
            message: format!("the body is not UTF-8 ({e})"),
        })
    })?;
    match load_job_within(text, limits) {
        Ok(job) => Ok(job.warnings().to_vec()),
        Err(LoadError::Parse(e)) => Err(ApiError::malformed_job(Problem {
            field: if e.path.is_empty() || e.path == "." {
                "job".into()
            } else {
                e.path.clone()
            },
            message: format!("line {}, column {}: {}", e.line, e.column, e.message),
        })),
        Err(LoadError::Invalid(errors)) => Err(ApiError::invalid_job(errors)),
    }
}

/// The answer to an insert: 202 for a new job (the workers woken), 200 for
/// a repeated key with the same body, 422 for a key reused with another
/// body, 429 for a full queue.
async fn answer(state: &AppState, inserted: Insert, key: Option<&str>) -> Result<Response, ApiError> {
    match inserted {
        Insert::Created(row) => {
            info!(job_id = %row.id, "job accepted");
            state.metrics.submitted();
            state.wake.notify_one();
            state.store.announce().await;
            Ok(job_response(StatusCode::ACCEPTED, row))
        }
        Insert::Existing(row) => {
            info!(job_id = %row.id, "repeated idempotency key: existing job");
            Ok(job_response(StatusCode::OK, row))
        }
        Insert::KeyReused(row) => Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "idempotency-key-reused",
            "Idempotency-Key reused",
            format!(
                "Idempotency-Key '{}' was used for job {} with a different body; use a new key for a new job",
                truncate(key.unwrap_or(""), 80),
                row.id
            ),
        )),
        Insert::QueueFull => {
            state.metrics.queue_full();
            Err(ApiError {
                retry_after: Some(5),
                ..ApiError::new(
                    StatusCode::TOO_MANY_REQUESTS,
                    "queue-full",
                    "Queue full",
                    format!(
                        "the queue holds its capacity of {} jobs; retry later",
                        state.config.queue_capacity
                    ),
                )
            })
        }
    }
}
