//! The routes of openapi.yaml and the layers around them: the job API
//! (behind the bearer token) and the operations routes, the fallbacks'
//! problem+json answers.
//!
//! The routes are one table ([`job_routes`], [`ops_routes`]): the routers
//! are folds of it and [`routes`] lists it, so the list the OpenAPI test
//! compares with openapi.yaml is what the router serves, not a copy kept
//! beside it (axum cannot enumerate a built `Router`).

use std::sync::Arc;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::handler::Handler;
use axum::http::{Method, StatusCode};
use axum::middleware;
use axum::routing::{MethodFilter, MethodRouter, on};

use super::super::AppState;
use super::error::ApiError;
use super::{events, jobs, middleware as mw, ops, submit};

/// A route: its method, its path as openapi.yaml writes it, its handler.
type Route = (Method, &'static str, MethodRouter<Arc<AppState>>);

/// One table entry; the method is written once, for both the router and
/// the list.
fn route<H, T>(method: Method, path: &'static str, handler: H) -> Route
where
    H: Handler<T, Arc<AppState>>,
    T: 'static,
{
    // the table below names standard methods only, each of which has a filter
    let filter = MethodFilter::try_from(method.clone()).expect("a standard method");
    (method, path, on(filter, handler))
}

/// The job API, behind the bearer token.
fn job_routes() -> Vec<Route> {
    vec![
        route(Method::POST, "/v1/jobs", submit::submit),
        route(Method::GET, "/v1/jobs", jobs::list_jobs),
        route(Method::GET, "/v1/jobs/{id}", jobs::get_job),
        route(Method::DELETE, "/v1/jobs/{id}", jobs::cancel_job),
        route(Method::GET, "/v1/jobs/{id}/result", jobs::get_result),
        route(Method::GET, "/v1/jobs/{id}/events", events::events),
    ]
}

/// Health, readiness and metrics: on API and worker nodes, without a token.
fn ops_routes() -> Vec<Route> {
    vec![
        route(Method::GET, "/healthz", ops::healthz),
        route(Method::GET, "/readyz", ops::readyz),
        route(Method::GET, "/metrics", ops::metrics),
    ]
}

/// Every (method, path) [`router`] serves, from the table it is built from;
/// tests check it against openapi.yaml.
pub fn routes() -> Vec<(Method, &'static str)> {
    job_routes()
        .into_iter()
        .chain(ops_routes())
        .map(|(method, path, _)| (method, path))
        .collect()
}

/// The table's routes as a router (axum merges the methods of one path);
/// the only place a route is added.
fn fold(table: Vec<Route>) -> Router<Arc<AppState>> {
    table
        .into_iter()
        .fold(Router::new(), |r, (_, path, handler)| r.route(path, handler))
}

pub fn router(state: Arc<AppState>) -> Router {
    let v1 = fold(job_routes()).route_layer(middleware::from_fn_with_state(state.clone(), mw::auth));
    Router::new()
        .merge(v1)
        .merge(fold(ops_routes()))
        .fallback(no_route)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.max_body_bytes))
        .layer(middleware::from_fn(mw::head_limits))
        .layer(middleware::from_fn_with_state(state.clone(), mw::request_id))
        .with_state(state)
}

/// A worker node's HTTP: health, readiness and metrics only (no job API).
pub fn ops_router(state: Arc<AppState>) -> Router {
    fold(ops_routes())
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
