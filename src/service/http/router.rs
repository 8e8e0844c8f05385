//! The routes of openapi.yaml and the layers around them: the job API
//! (behind the bearer token) and the operations routes, the fallbacks'
//! problem+json answers.

use std::sync::Arc;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{Method, StatusCode};
use axum::middleware;
use axum::routing::get;

use super::super::AppState;
use super::error::ApiError;
use super::{events, jobs, middleware as mw, ops, submit};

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

pub fn router(state: Arc<AppState>) -> Router {
    let v1 = Router::new()
        .route("/v1/jobs", get(jobs::list_jobs).post(submit::submit))
        .route("/v1/jobs/{id}", get(jobs::get_job).delete(jobs::cancel_job))
        .route("/v1/jobs/{id}/result", get(jobs::get_result))
        .route("/v1/jobs/{id}/events", get(events::events))
        .route_layer(middleware::from_fn_with_state(state.clone(), mw::auth));
    Router::new()
        .merge(v1)
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .fallback(no_route)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.max_body_bytes))
        .layer(middleware::from_fn(mw::head_limits))
        .layer(middleware::from_fn_with_state(state.clone(), mw::request_id))
        .with_state(state)
}

/// A worker node's HTTP: health, readiness and metrics only (no job API).
pub fn ops_router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .fallback(no_route)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn(mw::head_limits))
        .layer(middleware::from_fn_with_state(state.clone(), mw::request_id))
        .with_state(state)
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
