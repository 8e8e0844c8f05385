//! `diagnostics.plan`: how a job with `method.target` chose its
//! configuration: every candidate tried, its cost and measured error.

use serde::{Deserialize, Serialize};

/// One configuration the planner homogenized and measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanCandidate {
    pub coarse_cells: [usize; 3],
    pub coarse_elements: usize,
    /// Fine modes trained on (the band's count with `max_frequency_hz`).
    pub modes: usize,
    /// Homogenization wall time of this candidate (fine stages from the
    /// planner's cache after the first candidate of a mode count).
    pub t_h_s: f64,
    /// freq_err over the fine model's first 10 modes (MAC-paired), mean / max.
    pub freq_err_mean: Option<f64>,
    pub freq_err_max: Option<f64>,
    /// Fine modes whose best coarse partner has MAC < 0.5: their error
    /// means little (the coarse mode has another shape), so a candidate
    /// with any does not meet a target.
    #[serde(default)]
    pub unreliable_pairs: usize,
    /// The linear static response to the job's `validation` load case at
    /// its probes, coarse against fine (`static_err`'s formula): reported,
    /// not part of the target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_err_linear: Option<f64>,
    pub meets_target: bool,
    /// Why the candidate has no measurement, when it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    /// The target on freq_err max: every one of the first 10 fine modes
    /// within it (`method.target.freq_err`).
    pub target_freq_err: f64,
    /// Whether a candidate met it.
    pub met: bool,
    /// Index into `candidates` of the configuration returned: the first
    /// (cheapest) that met the target, else the most accurate.
    pub chosen: usize,
    /// The smallest freq_err max reached.
    pub best_freq_err: f64,
    /// Candidates in the order tried: coarse grids from the coarsest up,
    /// mode counts from the fewest up within a grid.
    pub candidates: Vec<PlanCandidate>,
    /// Grids not tried because they exceed the element bound.
    pub max_coarse_elements: usize,
}
