//! The scene-aware training set (`method.training_set` `scene`): the fine
//! model's linear static response to the job's load case, the modes it
//! excites, and the strain range it reaches.

use serde::{Deserialize, Serialize};

use crate::fem::SparseCholesky;
use crate::job::{self, HeldSet, Job};
use crate::modal::{self, FineSystem, ModalBasis, SceneLoad};
use crate::result::{CandidateMode, SceneTrainingReport};

/// Candidates beyond `method.modes`: enough to reach the bars' torsion and
/// axial modes, and no more than the correction's trial evaluations
/// compute coarse modes for (its `modes + 6`), so every chosen fine mode
/// finds its coarse partner there.
pub const EXTRA_CANDIDATES: usize = 6;

/// The strain levels as fractions of the scene's largest strain: the
/// ratios of the fixed default 0.01 / 0.1 / 0.3.
const LEVEL_FRACTIONS: [f64; 3] = [1.0 / 30.0, 1.0 / 3.0, 1.0];

/// The scene's largest strain is bounded to the range `method.strain_levels` accepts.
const STRAIN_RANGE: (f64, f64) = (1e-4, 1.0);

/// What the fit trains on besides the modes, and the report.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SceneTraining {
    /// The linear static response (full DOFs), when there is one.
    pub response: Option<Vec<f64>>,
    pub report: SceneTrainingReport,
}

/// Candidate modes for a scene-aware set of `modes` (none for a band:
/// the band is the candidate set).
pub fn candidate_count(modes: usize, available: usize) -> usize {
    (modes + EXTRA_CANDIDATES).min(available).max(modes)
}

/// Keeps in `basis` the modes the job's load case excites (see
/// `modal::select_by_participation`; a band keeps all of its modes and
/// only reports their shares) and returns the training data and report.
pub fn select(job: &Job, system: &FineSystem, basis: &mut ModalBasis, factor: &SparseCholesky) -> SceneTraining {
    let (section, case) = match (&job.scene, &job.validation) {
        (Some(c), _) => ("scene", c),
        (None, Some(c)) => ("validation", c),
        (None, None) => unreachable!("validation requires a load case for training_set scene"),
    };
    let fixed = job::fixed_vertices(job);
    let (held_vertices, held_displacements) =
        case.held_displacements_linearised(&system.model.mesh.vertices, &fixed, HeldSet::InBox);
    let load = SceneLoad {
        gravity: case.gravity,
        held_vertices,
        held_displacements,
    };
    let response = modal::scene_response(system, basis, factor, &load);
    let shares = match &response {
        Some(u) => modal::participation(system, &basis.modes, u),
        None => vec![0.0; basis.modes.len()],
    };
    let band = job.method.max_frequency_hz.is_some();
    let count = if band {
        basis.modes.len()
    } else {
        job.method.modes.min(basis.modes.len())
    };
    let selected = modal::select_by_participation(&basis.eigenvalues, &shares, count);
    let max_strain = response.as_ref().map(|u| modal::max_element_strain(&system.model, u));
    let strain_levels = match max_strain {
        Some(s) if s.is_finite() && s > 0.0 => {
            let s = s.clamp(STRAIN_RANGE.0, STRAIN_RANGE.1);
            LEVEL_FRACTIONS.iter().map(|f| f * s).collect()
        }
        _ => job.method.strain_levels.clone(),
    };
    let frequencies = basis.frequencies_hz();
    let candidates = (0..basis.modes.len())
        .map(|i| CandidateMode {
            index: i,
            frequency_hz: frequencies[i],
            participation: shares[i],
            selected: selected.contains(&i),
        })
        .collect();
    let selected_participation = selected.iter().map(|&i| shares[i]).sum();
    let why = match (&response, band) {
        (None, _) => format!(
            "the {section} load leaves the body free to move (gravity on a free-floating body) or moves nothing: no static response; the lowest modes and method.strain_levels are used"
        ),
        (Some(_), true) => format!(
            "every mode of the band is kept; the {section} section's linear static response joins the training fields, strain levels are its largest element strain x {LEVEL_FRACTIONS:?}"
        ),
        (Some(_), false) => format!(
            "{count} of the lowest {} modes: first the (clusters of) modes with at least {} of the {section} section's linear static response, largest first, then the lowest others; the response joins the training fields; strain levels are its largest element strain x {LEVEL_FRACTIONS:?}",
            basis.modes.len(),
            modal::PARTICIPATION_THRESHOLD
        ),
    };
    keep_modes(basis, &selected);
    SceneTraining {
        report: SceneTrainingReport {
            load_case: section.to_string(),
            response_used: response.is_some(),
            max_strain,
            strain_levels,
            candidates,
            selected,
            selected_participation,
            why,
        },
        response,
    }
}

/// `basis` reduced to the modes `keep` (ascending indices).
fn keep_modes(basis: &mut ModalBasis, keep: &[usize]) {
    basis.eigenvalues = keep.iter().map(|&i| basis.eigenvalues[i]).collect();
    basis.modes = keep.iter().map(|&i| std::mem::take(&mut basis.modes[i])).collect();
    basis.residuals = keep.iter().map(|&i| basis.residuals[i]).collect();
}
