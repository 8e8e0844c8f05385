//! The operations routes: `/healthz`, `/readyz`, `/metrics` (on API and
//! worker nodes alike).

use std::sync::Arc;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::super::AppState;
use super::error::ApiError;
use super::views::json;

pub(super) async fn healthz() -> Response {
    json(StatusCode::OK, &serde_json::json!({"status": "ok"}))
}

pub(super) async fn readyz(State(state): State<Arc<AppState>>) -> Result<Response, ApiError> {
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

pub(super) async fn metrics(State(state): State<Arc<AppState>>) -> Result<Response, ApiError> {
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
        [(header::CONTENT_TYPE, super::super::metrics::CONTENT_TYPE)],
        text,
    )
        .into_response())
}
