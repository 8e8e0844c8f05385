//! The planner's fast static measure: the linear static response of the
//! fine and of a coarse model to the job's `validation` load case (gravity,
//! held vertices with their rotation linearised), compared at its probes
//! like `static_err`. One factorisation per model instead of a nonlinear
//! static solve: it says whether a candidate carries the load, not how it
//! deforms at large strain.

use nalgebra::Vector3;

use super::metrics::displacement_error;
use crate::fem::FemModel;
use crate::job::{self, HeldSet, Job, LoadCase};
use crate::modal::{FineSystem, SceneLoad, static_response};
use crate::transfer::TransferMap;

/// The fine side, computed once per plan.
pub struct LinearStatic {
    case: LoadCase,
    probes: Vec<Vector3<f64>>,
    fine: Vec<[f64; 3]>,
    /// Where the fine model is held (`HeldSet::NearestTo` of the coarse).
    held_points: Vec<Vector3<f64>>,
}

impl LinearStatic {
    /// None without a `validation` load case, or when the fine model has
    /// no static response to it (gravity on a free-floating body).
    pub fn new(job: &Job, fine: &FemModel) -> Option<Self> {
        let case = job.validation.clone()?;
        let probes: Vec<Vector3<f64>> = case.probes.iter().map(|p| Vector3::from(*p)).collect();
        let fixed = job::fixed_vertices(job);
        let at = response_at_probes(
            fine,
            &fixed,
            &case,
            &TransferMap::new(&fine.mesh, &probes),
            HeldSet::InBox,
        )?;
        let held_points = case.held_points(&fine.mesh.vertices, &fixed);
        Some(Self {
            case,
            probes,
            fine: at,
            held_points,
        })
    }

    /// The coarse model's linear static error at the probes.
    pub fn error(&self, job: &Job, coarse: &FemModel) -> Option<f64> {
        let fixed = job::coarse_fixed_vertices(job, &coarse.mesh);
        let at_probes = super::CoarseLocator::new(job, &coarse.mesh).at_points(&coarse.mesh, &self.probes);
        let at = response_at_probes(
            coarse,
            &fixed,
            &self.case,
            &at_probes,
            HeldSet::NearestTo(&self.held_points),
        )?;
        let e = displacement_error(&self.fine, &at);
        e.is_finite().then_some(e)
    }
}

fn response_at_probes(
    model: &FemModel,
    fixed: &[usize],
    case: &LoadCase,
    at_probes: &TransferMap,
    set: HeldSet<'_>,
) -> Option<Vec<[f64; 3]>> {
    let system = FineSystem::new(model.clone(), fixed).ok()?;
    // singular (rigid motions): only held vertices can pin it
    let k0 = system.factor_shifted(0.0).ok();
    let (held_vertices, held_displacements) = case.held_displacements_linearised(&model.mesh.vertices, fixed, set);
    let load = SceneLoad {
        gravity: case.gravity,
        held_vertices,
        held_displacements,
    };
    let u = static_response(&system, k0.as_ref(), &load)?;
    let at = at_probes.apply(&u);
    Some(at.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}
