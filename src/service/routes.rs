//! The HTTP API (see openapi.yaml): routes, handlers, the auth and
//! request-id middleware.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, FromRequest, MatchedPath, Query, Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Serialize;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use tracing::{Instrument, info, info_span};

use super::AppState;
use super::error::ApiError;
use super::events::JobEvent;
use super::store::{Insert, JobRow, Status};
use super::views::{JobId, JobView, find, truncate};
use crate::job::{JobError as LoadError, Limits, Problem, load_job_within};

/// Every (method, path) the router serves; tests check it against openapi.yaml.
pub const ROUTES: &[(&str, &str)] = &[
    ("POST", "/v1/jobs"),
    ("GET", "/v1/jobs"),
    ("GET", "/v1/jobs/{id}"),
    ("DELETE", "/v1/jobs/{id}"),
    ("GET", "/v1/jobs/{id}/result"),
    ("GET", "/v1/jobs/{id}/events"),
    ("GET", "/healthz"),
    ("GET", "/readyz"),
    ("GET", "/metrics"),
];

/// Longest accepted Idempotency-Key.
const MAX_KEY_LEN: usize = 200;
/// Page size of the job list: default and largest.
const DEFAULT_LIMIT: u32 = 20;
const MAX_LIMIT: u32 = 100;

pub fn router(state: Arc<AppState>) -> Router {
    let v1 = Router::new()
        .route("/v1/jobs", get(list_jobs).post(submit))
        .route("/v1/jobs/{id}", get(get_job).delete(cancel_job))
        .route("/v1/jobs/{id}/result", get(get_result))
        .route("/v1/jobs/{id}/events", get(super::sse::events))
        .route_layer(middleware::from_fn_with_state(state.clone(), auth));
    Router::new()
        .merge(v1)
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .fallback(no_route)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.max_body_bytes))
        .layer(middleware::from_fn(super::http::head_limits))
        .layer(middleware::from_fn_with_state(state.clone(), request_id))
        .with_state(state)
}

/// A worker node's HTTP: health, readiness and metrics only (no job API).
pub fn ops_router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .fallback(no_route)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn(super::http::head_limits))
        .layer(middleware::from_fn_with_state(state.clone(), request_id))
        .with_state(state)
}

/// A request id (the client's X-Request-Id when it is sane, else a new
/// UUID) on a tracing span around the request and on the response.
async fn request_id(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let id = request
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .filter(|v| !v.is_empty() && v.len() <= 64 && v.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-'))
        .map_or_else(|| uuid::Uuid::new_v4().to_string(), str::to_string);
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let (method, path) = (request.method().clone(), request.uri().path().to_string());
    let span = info_span!("request", request_id = %id, %method, path);
    let start = Instant::now();
    let mut response = next.run(request).instrument(span.clone()).await;
    let status = response.status().as_u16();
    span.in_scope(|| {
        info!(status, ms = start.elapsed().as_secs_f64() * 1e3, "request done");
    });
    state
        .metrics
        .request(&format!("{} {route}", method_label(&method)), status);
    if let Ok(v) = HeaderValue::from_str(&id) {
        response.headers_mut().insert("x-request-id", v);
    }
    response
}

/// The method as a metrics label: one of the standard methods, else
/// `OTHER` (a client's made-up methods must not grow /metrics).
fn method_label(method: &Method) -> &'static str {
    const KNOWN: [(Method, &str); 9] = [
        (Method::GET, "GET"),
        (Method::POST, "POST"),
        (Method::PUT, "PUT"),
        (Method::DELETE, "DELETE"),
        (Method::HEAD, "HEAD"),
        (Method::OPTIONS, "OPTIONS"),
        (Method::PATCH, "PATCH"),
        (Method::TRACE, "TRACE"),
        (Method::CONNECT, "CONNECT"),
    ];
    KNOWN
        .iter()
        .find(|(m, _)| m == method)
        .map_or("OTHER", |(_, label)| label)
}

/// With a token configured: `Authorization: Bearer <token>` (the scheme
/// case-insensitive, RFC 9110 § 11.1), compared in constant time (of
/// SHA-256 digests, so not even the length leaks).
async fn auth(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Result<Response, ApiError> {
    if let Some(expected) = &state.token_digest {
        let given = request
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim_start().split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, token)| token)
            .ok_or_else(|| ApiError::unauthorized("missing 'Authorization: Bearer <token>' header"))?;
        let digest = Sha256::digest(given.trim().as_bytes());
        if !bool::from(digest.as_slice().ct_eq(expected.as_slice())) {
            return Err(ApiError::unauthorized("invalid bearer token"));
        }
    }
    Ok(next.run(request).await)
}

async fn no_route(method: Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "no-such-route",
        "Not found",
        format!("no route {method} {}", uri.path()),
    )
}

async fn method_not_allowed(method: Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method-not-allowed",
        "Method not allowed",
        format!("{method} is not allowed on {}", uri.path()),
    )
}

fn json<T: Serialize>(status: StatusCode, value: &T) -> Response {
    let body = serde_json::to_string(value).expect("views serialise");
    (status, [(header::CONTENT_TYPE, "application/json")], body).into_response()
}

fn job_response(status: StatusCode, row: JobRow) -> Response {
    let location = format!("/v1/jobs/{}", row.id);
    let mut response = json(status, &JobView::from(row));
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    response
}

/// Parses, imports, bounds and validates a job body through the CLI's
/// intake (CPU work: called on a blocking thread).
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

async fn submit(State(state): State<Arc<AppState>>, request: Request) -> Result<Response, ApiError> {
    let headers = request.headers().clone();
    if *state.stop.borrow() {
        return Err(ApiError::unavailable("the server is shutting down; submit again later"));
    }
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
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
    }
    let key = match headers.get("idempotency-key") {
        None => None,
        Some(v) => {
            let key = v
                .to_str()
                .ok()
                .filter(|k| !k.is_empty() && k.len() <= MAX_KEY_LEN)
                .ok_or_else(|| {
                    ApiError::bad_request(format!(
                        "Idempotency-Key must be 1 to {MAX_KEY_LEN} visible ASCII characters"
                    ))
                })?;
            Some(key.to_string())
        }
    };
    // the body within --body-timeout (a stalled upload holds no worker, but a connection)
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
    let limits = state.config.limits();
    let warnings = tokio::task::spawn_blocking(move || check_job(&body, &limits).map(|w| (w, body)))
        .await
        .map_err(|e| ApiError::internal(format!("validation failed: {e}")))?;
    let (warnings, body) = warnings?;
    let text = std::str::from_utf8(&body).expect("checked");
    let id = uuid::Uuid::new_v4().to_string();
    match state
        .store
        .insert(&id, text, key.as_deref(), &warnings, state.config.queue_capacity)
        .await?
    {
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
                truncate(key.as_deref().unwrap_or(""), 80),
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

async fn get_job(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
    Ok(json(StatusCode::OK, &JobView::from(find(&state, &id).await?)))
}

async fn get_result(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
    let row = find(&state, &id).await?;
    if row.status != Status::Succeeded {
        let why = match (&row.status, &row.error_message) {
            (Status::Queued | Status::Running, _) => "; poll GET /v1/jobs/{id} until it has succeeded".to_string(),
            (_, Some(message)) => format!(" ({message}); it has no result"),
            _ => "; it has no result".to_string(),
        };
        return Err(ApiError::conflict(format!("job {id} is {}{why}", row.status.as_str())));
    }
    let stored = state
        .store
        .result_info(&id)
        .await?
        .ok_or_else(|| ApiError::internal(format!("job {id} succeeded but its result is missing")))?;
    // streamed from the store chunk by chunk: a download holds about one
    // chunk, not the result (a database error mid-way cuts the body short
    // of its Content-Length, which the client sees)
    let body = Body::from_stream(state.store.result_stream(id, stored));
    let mut response = (StatusCode::OK, [(header::CONTENT_TYPE, "application/json")], body).into_response();
    if let Some(bytes) = stored.bytes {
        response
            .headers_mut()
            .insert(header::CONTENT_LENGTH, HeaderValue::from(bytes));
    }
    Ok(response)
}

async fn cancel_job(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
    let row = find(&state, &id).await?;
    if row.status == Status::Queued && state.store.cancel_queued(&id).await? {
        info!(job_id = %id, "queued job cancelled");
        state.metrics.finished(Status::Cancelled, None);
        state.events.publish(JobEvent::Status { id: id.clone() });
        return Ok(json(StatusCode::OK, &JobView::from(find(&state, &id).await?)));
    }
    // queued a moment ago may be running now
    if state.store.request_cancel(&id).await? {
        state.running.cancel(&id);
        info!(job_id = %id, "cancel of a running job requested");
        return Ok(json(StatusCode::ACCEPTED, &JobView::from(find(&state, &id).await?)));
    }
    let row = find(&state, &id).await.unwrap_or(row);
    Err(ApiError::conflict(format!(
        "job {id} is {}; only queued or running jobs can be cancelled",
        row.status.as_str()
    )))
}

#[derive(Serialize)]
struct JobList {
    jobs: Vec<JobView>,
    next_cursor: Option<String>,
}

/// `GET /v1/jobs`'s parameters, checked.
#[derive(Debug, PartialEq)]
pub struct ListParams {
    pub status: Option<Status>,
    pub limit: u32,
    /// The cursor's sequence number: jobs before it.
    pub before: Option<i64>,
}

/// Checks the decoded query of `GET /v1/jobs`; the error is a 400's detail.
/// (Public for the fuzz target of query strings, `crate::fuzz_targets`.)
pub fn list_params(params: &HashMap<String, String>) -> Result<ListParams, String> {
    if let Some(unknown) = params
        .keys()
        .find(|k| !["status", "limit", "cursor"].contains(&k.as_str()))
    {
        return Err(format!(
            "unknown query parameter '{}' (known: status, limit, cursor)",
            truncate(unknown, 40)
        ));
    }
    // an empty status is refused too: the schema's enum has no ""
    let status = params
        .get("status")
        .map(|s| s.parse::<Status>())
        .transpose()
        .map_err(|e| format!("status: {}", truncate(&e, 120)))?;
    let limit = match params.get("limit") {
        None => DEFAULT_LIMIT,
        Some(l) => l
            .parse::<u32>()
            .ok()
            .filter(|l| (1..=MAX_LIMIT).contains(l))
            .ok_or_else(|| format!("limit: '{}' is not an integer in 1..={MAX_LIMIT}", truncate(l, 40)))?,
    };
    let before = params
        .get("cursor")
        .filter(|c| !c.is_empty())
        .map(|c| {
            c.strip_prefix('j')
                .and_then(|n| n.parse::<i64>().ok())
                .filter(|&n| n > 0)
                .ok_or_else(|| format!("cursor: '{}' is not a cursor this server returned", truncate(c, 40)))
        })
        .transpose()?;
    Ok(ListParams { status, limit, before })
}

async fn list_jobs(
    State(state): State<Arc<AppState>>,
    query: Result<Query<HashMap<String, String>>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(params) = query.map_err(|e| ApiError::bad_request(format!("bad query string: {e}")))?;
    let ListParams { status, limit, before } = list_params(&params).map_err(ApiError::bad_request)?;
    let mut rows = state.store.list(status, before, limit + 1).await?;
    let next_cursor = if rows.len() > limit as usize {
        rows.truncate(limit as usize);
        rows.last().map(|r| format!("j{}", r.seq))
    } else {
        None
    };
    let jobs = rows.into_iter().map(JobView::from).collect();
    Ok(json(StatusCode::OK, &JobList { jobs, next_cursor }))
}

async fn healthz() -> Response {
    json(StatusCode::OK, &serde_json::json!({"status": "ok"}))
}

async fn readyz(State(state): State<Arc<AppState>>) -> Result<Response, ApiError> {
    if *state.stop.borrow() {
        return Err(ApiError::unavailable("shutting down"));
    }
    state
        .store
        .ping()
        .await
        .map_err(|e| ApiError::unavailable(format!("database: {e}")))?;
    Ok(json(StatusCode::OK, &serde_json::json!({"status": "ready"})))
}

async fn metrics(State(state): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let counts = state.store.counts().await?;
    let text = state.metrics.render(
        &counts,
        state.config.queue_capacity,
        if state.config.role.runs_jobs() {
            state.config.workers
        } else {
            0
        },
    );
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        text,
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    use super::super::views::rfc3339;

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
