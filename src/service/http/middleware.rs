//! The middlewares every request passes: a request id and its tracing span
//! (and the request metrics), the request head's bounds, and (on the job
//! routes) the bearer token.

use std::sync::Arc;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use tracing::{Instrument, info, info_span};

use super::super::AppState;
use super::error::ApiError;

/// Header fields a request may have (as many as hyper's default bound);
/// more: 431.
pub const MAX_HEADER_FIELDS: usize = 100;
/// Bytes of a request's header fields (names, values, `: ` and CRLF); more: 431.
pub const MAX_HEADER_BYTES: usize = 64 * 1024;
/// Bytes of a request target (path and query); longer: 414.
pub const MAX_URI_BYTES: usize = 8 * 1024;
/// Refuses a request whose head is over [`MAX_HEADER_FIELDS`],
/// [`MAX_HEADER_BYTES`] or [`MAX_URI_BYTES`], with problem+json.
pub async fn head_limits(request: Request, next: Next) -> Response {
    let headers = request.headers();
    let fields = headers.len();
    let bytes: usize = headers.iter().map(|(n, v)| n.as_str().len() + v.len() + 4).sum();
    if fields > MAX_HEADER_FIELDS || bytes > MAX_HEADER_BYTES {
        return ApiError::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "header-fields-too-large",
            "Request header fields too large",
            format!(
                "the request has {fields} header fields of {bytes} bytes; this server takes at most \
                 {MAX_HEADER_FIELDS} fields and {MAX_HEADER_BYTES} bytes"
            ),
        )
        .into_response();
    }
    let target = request.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if target > MAX_URI_BYTES {
        return ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri-too-long",
            "URI too long",
            format!("the request target has {target} bytes; this server takes at most {MAX_URI_BYTES}"),
        )
        .into_response();
    }
    next.run(request).await
}

/// A request id (the client's X-Request-Id when it is sane, else a new
/// UUID) on a tracing span around the request and on the response.
pub(super) async fn request_id(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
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
        .request(format!("{} {route}", method_label(&method)), status);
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
pub(super) async fn auth(
    State(state): State<Arc<AppState>>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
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
