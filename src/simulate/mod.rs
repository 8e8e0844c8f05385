//! Validation by simulation: static equilibrium with load stepping and
//! implicit backward-Euler dynamics of a `FemModel` (fine isotropic or coarse
//! anisotropic), with Newton's method on the free DOFs.
//!
//! - `system`: the `Simulator`, built once per model and fixed region (DOF
//!   map, sparse pattern, consistent mass, one symbolic Cholesky analysis,
//!   gravity load).
//! - `newton`: the minimiser shared by statics and dynamics (Newton on an
//!   energy, backtracking line search, PSD fallback for indefinite tangents).
//! - `settings`: time step, gravity, damping, Newton tolerances.
//! - `psd`: per-element projection of the 12x12 stiffness onto the PSD cone.
//! - `statics`: load-stepped static equilibrium with held (prescribed) vertices.
//! - `dynamics`: backward Euler steps with step halving and an observer.
//!
//! Sign convention: f_int = +dW/du, M a + C v + f_int(u) = f_ext. Units SI.
//! A failed solve is an error carrying the time (or load factor) and the
//! residual, never NaN carried on.

mod dynamics;
mod newton;
mod psd;
mod settings;
mod statics;
mod system;

pub use dynamics::{DynamicsStats, State, Workspace};
pub use psd::{project_psd, stiffness_is_psd};
pub use settings::{NewtonOptions, SimSettings};
pub use statics::{Held, StaticOptions, StaticStats};
pub use system::Simulator;

/// Why a simulation stopped.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A time step did not converge, even after the allowed step halvings.
    /// `time` is the time the failing (sub)step was to reach, `step` the
    /// index of the full step (1-based), `residual` the last residual norm
    /// on the free DOFs (N), `iterations` the Newton iterations of the
    /// last attempt.
    #[error(
        "time step {step} (t = {time} s) did not converge: residual {residual:e} N after {iterations} Newton iterations"
    )]
    NewtonFailed {
        time: f64,
        step: usize,
        residual: f64,
        iterations: usize,
    },
    /// A static load step did not converge after the allowed halvings of the
    /// load increment; `load` is the load factor λ in (0, 1] it was to reach.
    #[error(
        "static solve: load step {step} (load factor {load}) did not converge: residual {residual:e} N after {iterations} Newton iterations"
    )]
    StaticFailed {
        load: f64,
        step: usize,
        residual: f64,
        iterations: usize,
    },
    /// No factorisation succeeded, even with PSD projection and diagonal
    /// regularisation (`time`: time or load factor).
    #[error("factorisation failed at t = {time}: {reason}")]
    Factorization { time: f64, reason: String },
    /// NaN or infinity in a state, force or Newton direction.
    #[error("non-finite value at t = {time}")]
    NonFinite { time: f64 },
    #[error("invalid input: {0}")]
    Invalid(String),
    #[error("model: {0}")]
    Fem(#[from] crate::fem::FemError),
}
