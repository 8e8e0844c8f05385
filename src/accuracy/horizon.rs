//! Trajectory metrics that a phase drift cannot hide: `traj_err` over
//! limited horizons (the first fine period of the first mode, and
//! 0–0.25 / 0–0.5 / 0–1 s) and an amplitude-envelope error (the running
//! peak |u| at each probe over the last fine period, fine against coarse,
//! from the end of the first period on). A
//! coarse model that oscillates with the right amplitude but drifts in
//! phase has a small envelope error and a large late-horizon traj_err; one
//! that overshoots the amplitude has a large envelope error.
//!
//! Inputs are recorded series as `Recorded::probes` holds them: `probes`
//! displacements per state, state 0 the released initial state, state k
//! the end of step k (time k·dt).

use serde::{Deserialize, Serialize};

use super::metrics::displacement_error;

/// The fixed horizons (s) of BENCHMARKS.md's dynamic scenes.
pub const HORIZONS_S: [f64; 3] = [0.25, 0.5, 1.0];

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonError {
    /// traj_err over the states with t <= until_s.
    pub until_s: f64,
    pub traj_err: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMetrics {
    /// 1 / f1 of the fine model's first mode (s).
    pub first_period_s: f64,
    /// The error of the released initial state alone (state 0, a static
    /// equilibrium under the scene's hold): the part of traj_err that no
    /// dynamics adds. Absent in reports written before it existed.
    #[serde(default)]
    pub initial_err: f64,
    pub traj_err_first_period: f64,
    /// Each of `HORIZONS_S` that the run covers.
    pub horizons: Vec<HorizonError>,
    /// Envelope error: running peak |u| over one fine period (`envelope`).
    pub envelope_err: f64,
}

/// Number of recorded states of a series.
fn states(series: &[[f64; 3]], probes: usize) -> usize {
    series.len() / probes.max(1)
}

/// traj_err over the states with time <= `until_s` (at least the initial
/// state; all of them when the run is shorter).
pub fn traj_err_until(fine: &[[f64; 3]], coarse: &[[f64; 3]], probes: usize, dt: f64, until_s: f64) -> f64 {
    let available = states(fine, probes).min(states(coarse, probes));
    let n = ((until_s / dt + 1e-9).floor() as usize + 1).min(available);
    displacement_error(&fine[..n * probes], &coarse[..n * probes])
}

/// The running peak |u| over the last `window` states, per probe: for
/// every state k >= window − 1, max over states k − window + 1 ..= k
/// (state-major, probe-minor). Only whole windows count: over a whole
/// period the peak does not depend on the phase, over a part of one it
/// does. A series shorter than one window is one window.
pub fn envelope(series: &[[f64; 3]], probes: usize, window: usize) -> Vec<f64> {
    let norm = |u: &[f64; 3]| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let n = states(series, probes);
    let w = window.clamp(1, n.max(1));
    let mut out = Vec::with_capacity((n + 1 - w.min(n)) * probes);
    for k in (w - 1)..n {
        for p in 0..probes {
            let peak = (k + 1 - w..=k)
                .map(|j| norm(&series[j * probes + p]))
                .fold(0.0, f64::max);
            out.push(peak);
        }
    }
    out
}

/// sqrt(Σ (A_c − A_f)²) / sqrt(Σ A_f²) over states and probes, A = the
/// running peak |u| over `window` states (`envelope`); over the states
/// both runs have.
pub fn envelope_err(fine: &[[f64; 3]], coarse: &[[f64; 3]], probes: usize, window: usize) -> f64 {
    let n = states(fine, probes).min(states(coarse, probes)) * probes;
    let (a, b) = (
        envelope(&fine[..n], probes, window),
        envelope(&coarse[..n], probes, window),
    );
    let num: f64 = a.iter().zip(&b).map(|(f, c)| (c - f).powi(2)).sum();
    let den: f64 = a.iter().map(|f| f * f).sum();
    if den == 0.0 {
        if num == 0.0 { 0.0 } else { f64::INFINITY }
    } else {
        (num / den).sqrt()
    }
}

/// Every horizon metric of a pair of dynamic runs; `first_period_s` is the
/// fine model's first period (the window of the envelope).
pub fn trajectory_metrics(
    fine: &[[f64; 3]],
    coarse: &[[f64; 3]],
    probes: usize,
    dt: f64,
    first_period_s: f64,
) -> TrajectoryMetrics {
    let duration = (states(fine, probes).min(states(coarse, probes)).max(1) - 1) as f64 * dt;
    let horizons = HORIZONS_S
        .iter()
        .filter(|&&t| t <= duration + 0.5 * dt)
        .map(|&t| HorizonError {
            until_s: t,
            traj_err: traj_err_until(fine, coarse, probes, dt, t),
        })
        .collect();
    let window = ((first_period_s / dt).round() as usize).max(1);
    TrajectoryMetrics {
        first_period_s,
        initial_err: traj_err_until(fine, coarse, probes, dt, 0.0),
        traj_err_first_period: traj_err_until(fine, coarse, probes, dt, first_period_s),
        horizons,
        envelope_err: envelope_err(fine, coarse, probes, window),
    }
}
