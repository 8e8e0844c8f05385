//! The job resource's reads and its cancel: `GET /v1/jobs/{id}`,
//! `GET /v1/jobs/{id}/result`, `DELETE /v1/jobs/{id}`, `GET /v1/jobs`.
//! (Submission is [`super::submit`], the event stream [`super::events`].)

use std::collections::HashMap;
use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Query, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use tracing::info;

use super::super::AppState;
use super::super::events::JobEvent;
use super::super::store::Status;
use super::error::{ApiError, truncate};
use super::views::{JobId, JobView, find, json};

/// Page size of the job list: default and largest.
const DEFAULT_LIMIT: u32 = 20;
const MAX_LIMIT: u32 = 100;

pub(super) async fn get_job(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
    Ok(json(StatusCode::OK, &JobView::from(find(&state, &id).await?)))
}

pub(super) async fn get_result(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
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

pub(super) async fn cancel_job(State(state): State<Arc<AppState>>, JobId(id): JobId) -> Result<Response, ApiError> {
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

pub(super) async fn list_jobs(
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
