//! The HTTP side of the service (see openapi.yaml), one idea a file:
//!
//! - [`router`]: the routes and the layers around them; [`middleware`]:
//!   request ids and metrics, the request head's bounds, the bearer token;
//! - the handlers by resource: [`submit`] (`POST /v1/jobs`), [`jobs`] (a
//!   job's status, result and cancel, the job list), [`events`] (a job's
//!   server-sent events), [`ops`] (health, readiness, metrics);
//! - [`views`]: what the job routes and the event stream show of a job;
//! - [`error`]: the problem+json error every error answer is;
//! - [`server`]: the HTTP/1.1 server loop (timeouts, the connection bound,
//!   graceful shutdown).

pub mod error;
pub mod events;
pub mod jobs;
pub mod middleware;
pub mod ops;
pub mod router;
pub mod server;
pub mod submit;
pub mod views;

pub use router::{ops_router, router, routes};
pub use server::{HttpLimits, connection_bound, serve};
