//! `static_err` and `traj_err`: the fine and the coarse model simulated
//! side by side on a job's load case, probes compared.

use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::fem::FemModel;
use crate::job::{HeldSet, LoadCase};
use crate::simulate::{Held, SimError, SimSettings, Simulator, StaticOptions};
use crate::transfer::TransferMap;

/// Newton tolerance of the validation runs' time steps (relative to the
/// residual's scale). 1e-6 instead of the simulator's 1e-8 default: the
/// trajectories differ by far less than the fine/coarse gap being measured,
/// and each step needs fewer lagged Newton iterations (see README).
pub const DYNAMICS_RTOL: f64 = 1e-5;

/// What one model did on the load case.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Recorded {
    /// Probe displacements, probe-major within each recorded state: the
    /// static equilibrium only (static cases) or every step's end state,
    /// starting with the released initial state (dynamic cases).
    pub probes: Vec<[f64; 3]>,
    /// Median wall time of one time step (ms); 0 for static cases.
    pub step_ms: f64,
    /// Wall time of the initial static solve (s).
    pub static_s: f64,
    pub steps: usize,
    pub newton_iterations: usize,
    /// Newton iterations whose tangent needed the PSD projection.
    pub projected_iterations: usize,
}

/// The held vertices of `model` and their prescribed displacements.
fn held_vertices(model: &FemModel, fixed: &[usize], case: &LoadCase, set: HeldSet<'_>) -> Held {
    let (vertices, displacements) = case.held_displacements(&model.mesh.vertices, fixed, set);
    Held {
        vertices,
        displacements,
    }
}

/// Runs the load case on `model` with its fixed vertices (sorted): the
/// static equilibrium with the held vertices (`set`: `InBox` on the fine
/// model, `NearestTo` the fine held points on a coarse one), then (dynamic
/// cases) the release and `case.steps()` backward-Euler steps. Runs on the
/// calling thread's rayon pool: the bench times steps on one thread.
pub fn simulate_case(
    model: &FemModel,
    fixed: &[usize],
    case: &LoadCase,
    set: HeldSet<'_>,
) -> Result<Recorded, SimError> {
    simulate_loaded(model, fixed, case, set, None, None).map(|(_, r)| r)
}

/// `simulate_case` with a constant extra load (full DOF vector, N) on top
/// of the case's gravity, recording the probes through `at_probes` (a
/// coarse model's [`super::CoarseLocator`]; default: plain location in
/// `model`); also returns the static equilibrium (full DOF vector).
pub fn simulate_loaded(
    model: &FemModel,
    fixed: &[usize],
    case: &LoadCase,
    set: HeldSet<'_>,
    extra_load: Option<&[f64]>,
    at_probes: Option<&TransferMap>,
) -> Result<(Vec<f64>, Recorded), SimError> {
    let settings = SimSettings {
        dt: case.time_step_s,
        gravity: case.gravity,
        damping_mass: case.rayleigh.mass,
        damping_stiffness: case.rayleigh.stiffness,
        newton: crate::simulate::NewtonOptions {
            rtol: DYNAMICS_RTOL,
            ..Default::default()
        },
        ..SimSettings::default()
    };
    let probes: Vec<Vector3<f64>> = case.probes.iter().map(|p| Vector3::from(*p)).collect();
    let located;
    let at_probes = match at_probes {
        Some(map) => map,
        None => {
            located = TransferMap::new(&model.mesh, &probes);
            &located
        }
    };
    let record = |u: &[f64], out: &mut Vec<[f64; 3]>| {
        out.extend(at_probes.apply(u).chunks(3).map(|c| [c[0], c[1], c[2]]));
    };
    let mut sim = Simulator::new(model.clone(), fixed, settings)?;
    if let Some(extra) = extra_load {
        sim.set_extra_load(extra)?;
    }
    let t = Instant::now();
    let (u0, stats) = sim.static_solve(&held_vertices(model, fixed, case, set), &StaticOptions::default())?;
    let static_s = t.elapsed().as_secs_f64();
    let mut out = Recorded {
        probes: Vec::new(),
        step_ms: 0.0,
        static_s,
        steps: 0,
        newton_iterations: stats.newton_iterations,
        projected_iterations: stats.projected_iterations,
    };
    if !case.is_dynamic() {
        record(&u0, &mut out.probes);
        return Ok((u0, out));
    }
    let v0 = vec![0.0; u0.len()];
    let mut probes_out = Vec::with_capacity(case.probes.len() * (case.steps() + 1));
    let (_, dynamics) = sim.run(&u0, &v0, case.steps(), |_, _, u, _| record(u, &mut probes_out))?;
    out.probes = probes_out;
    out.step_ms = dynamics.median_step_s * 1e3;
    out.steps = dynamics.steps;
    out.newton_iterations += dynamics.newton_iterations;
    out.projected_iterations += dynamics.projected_factorizations;
    Ok((u0, out))
}
