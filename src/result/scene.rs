//! `diagnostics.scene_training`: what a scene-aware training set chose
//! and why (`method.training_set` `scene`).

use serde::{Deserialize, Serialize};

/// One candidate mode of the scene-aware selection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateMode {
    /// 0-based index among the fine model's elastic modes.
    pub index: usize,
    pub frequency_hz: f64,
    /// (ψᵀ M u)² / (uᵀ M u) of the scene's static response u.
    pub participation: f64,
    pub selected: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneTrainingReport {
    /// The job section the load case came from: `scene` or `validation`.
    pub load_case: String,
    /// Whether the static response was computed and trained on (it is
    /// not for gravity alone on a free-floating body).
    pub response_used: bool,
    /// Largest fine-element strain of the linear static response (held
    /// rotations linearised).
    pub max_strain: Option<f64>,
    /// The strain levels the fit used.
    pub strain_levels: Vec<f64>,
    /// Every candidate mode with its share of the response.
    pub candidates: Vec<CandidateMode>,
    /// Indices of the modes kept (the result's `modes` are these).
    pub selected: Vec<usize>,
    /// Share of the response's M-norm² the selected modes carry.
    pub selected_participation: f64,
    pub why: String,
}
