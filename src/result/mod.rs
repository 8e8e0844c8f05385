//! The result of a job (JSON; a contract with clients: extend, never
//! rename): the coarse elements, the fine modes, the timings and the
//! diagnostics; and the coarse FE model a result describes.

mod coarse_model;
mod plan;
mod scene;

use serde::{Deserialize, Serialize};

use crate::fit::{CoarseElement, CorrectionReport, TensorBounds};
use crate::job::{MeshSpec, MethodName};
use crate::modal::ModalBasis;

pub use coarse_model::coarse_model;
pub use plan::{PlanCandidate, PlanReport};
pub use scene::{CandidateMode, SceneTrainingReport};

/// The `modes` section of a result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModesSummary {
    pub eigenvalues: Vec<f64>,
    pub frequencies_hz: Vec<f64>,
}

impl ModesSummary {
    pub fn of(basis: &ModalBasis) -> Self {
        Self {
            eigenvalues: basis.eigenvalues.clone(),
            frequencies_hz: basis.frequencies_hz(),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    pub fem: f64,
    pub modes: f64,
    pub derivatives: f64,
    pub transfer: f64,
    pub overlaps: f64,
    pub fit: f64,
    /// The global correction (0 when none ran).
    #[serde(default)]
    pub correction: f64,
    pub total: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    pub method: MethodName,
    pub eigen_residuals: Vec<f64>,
    pub derivative_residuals: Vec<f64>,
    pub modal_derivatives: usize,
    pub rigid_modes_skipped: usize,
    pub training_deformations: usize,
    pub cache_hit: bool,
    pub cache_key: String,
    /// What the global correction did (absent when none ran).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<CorrectionReport>,
    /// The tensors against the Hill bounds and the SPD floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensor_bounds: Option<TensorBounds>,
    /// Coarse elements that hold the fine material in several pieces
    /// (an embedded grid tying apart parts of the body together).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material_pieces: Option<crate::transfer::MaterialPieces>,
    /// The copies `method.virtual_nodes` made (absent when it split nothing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub virtual_nodes: Option<crate::transfer::VirtualNodeReport>,
    /// What the scene-aware training set chose (`method.training_set` `scene`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_training: Option<SceneTrainingReport>,
    /// The configuration `method.target` chose and every candidate tried.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<PlanReport>,
}

/// The result of a job (JSON; extend, never rename).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HomogenizationResult {
    pub coarse_mesh: MeshSpec,
    /// One per coarse tet, in input order.
    pub elements: Vec<CoarseElement>,
    pub modes: ModesSummary,
    pub timings_s: Timings,
    pub warnings: Vec<String>,
    pub diagnostics: Diagnostics,
}
