//! Generalisation: static loads no fit is trained on, on the fine and the
//! coarse model, compared at the probes. Gravity along +/− a transverse
//! axis and +/− the body's axis, a twist of the free end about the axis
//! (displacement-controlled), and the torque that holds that twist
//! (force-controlled, `torque_from_twist`); for each, `static_err` and the
//! spurious off-axis response (what moves orthogonally to the load's main
//! direction, relative to the fine main deflection), of the coarse model
//! and, for reference, of the fine one (a real coupling shows in both).
//!
//! The frame comes from the job: the axis is the coordinate direction along
//! which the body reaches farthest from the fixed vertices' centroid (the
//! bars: −z), the free end the 2 % slab of the bounding box at that far
//! side, the transverse axis the other coordinate with the smallest extent
//! (ties: the first).

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::CoarseLocator;
use super::metrics::{displacement_error, main_deflection, off_axis_response};
use super::simulation::{Recorded, simulate_loaded};
use crate::fem::DofMap;
use crate::fem::FemModel;
use crate::job::{self, FixedBox, HeldSet, Hold, HoldRotation, Job, LoadCase, Rayleigh};
use crate::mesh::BoundingBox;
use crate::scenes::probes::far_vertices;

/// The twist of the free end (degrees).
pub const TWIST_DEG: f64 = 5.0;
/// Thickness of the held free-end slab, as a share of the axial extent.
pub const END_SLAB: f64 = 0.02;
/// Probes added to the job's own: vertices far from the fixed region.
pub const EXTRA_PROBES: usize = 4;

const AXES: [&str; 3] = ["x", "y", "z"];

/// The body's frame (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// 0, 1, 2 for x, y, z.
    pub axis: usize,
    /// +1 when the free end is at the bounding box's max along `axis`.
    pub sign: f64,
    pub transverse: usize,
}

/// One generalisation load: its case (static) and the main direction at
/// each of its probes (unit, or zero where there is none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneralisationLoad {
    /// `g+x`, `g-x`, ... (the gravity's direction) or `twist`.
    pub label: String,
    pub case: LoadCase,
    pub directions: Vec<[f64; 3]>,
}

/// The frame of a job with fixed vertices (None when free-floating).
pub fn frame(job: &Job) -> Option<Frame> {
    let fixed = job::fixed_vertices(job);
    if fixed.is_empty() {
        return None;
    }
    let mesh = job::fine_mesh(job);
    let b = mesh.bounding_box();
    let c = fixed.iter().map(|&v| mesh.vertices[v]).sum::<Vector3<f64>>() / fixed.len() as f64;
    let reach = |k: usize| (b.max[k] - c[k]).max(c[k] - b.min[k]);
    let axis = (0..3).fold(0, |best, k| if reach(k) > reach(best) { k } else { best });
    let sign = if b.max[axis] - c[axis] >= c[axis] - b.min[axis] {
        1.0
    } else {
        -1.0
    };
    let e = b.extent();
    let others: Vec<usize> = (0..3).filter(|&k| k != axis).collect();
    let transverse = if e[others[1]] < e[others[0]] {
        others[1]
    } else {
        others[0]
    };
    Some(Frame { axis, sign, transverse })
}

/// The held free-end slab (with a margin of 1e-6 of the box diagonal).
fn end_slab(b: &BoundingBox, f: &Frame) -> FixedBox {
    let eps = 1e-6 * b.diagonal();
    let (mut min, mut max) = ([0.0; 3], [0.0; 3]);
    for k in 0..3 {
        min[k] = b.min[k] - eps;
        max[k] = b.max[k] + eps;
    }
    let depth = END_SLAB * b.extent()[f.axis];
    if f.sign > 0.0 {
        min[f.axis] = b.max[f.axis] - depth - eps;
    } else {
        max[f.axis] = b.min[f.axis] + depth + eps;
    }
    FixedBox { min, max }
}

/// The job's probes plus `EXTRA_PROBES` vertices far from the fixed ones.
fn probes(job: &Job) -> Vec<[f64; 3]> {
    let mut out: Vec<[f64; 3]> = job.validation.as_ref().map_or(Vec::new(), |c| c.probes.clone());
    let mesh = job::fine_mesh(job);
    for v in far_vertices(&mesh.vertices, &job::fixed_vertices(job), EXTRA_PROBES, 0.25) {
        let p = job.fine_mesh.vertices[v];
        if !out.contains(&p) {
            out.push(p);
        }
    }
    out
}

/// The five loads of a job with fixed vertices (none when free-floating):
/// gravity (of the job's load-case magnitude, 9.81 without one) along
/// +/− transverse and +/− axis, then the twist (no gravity; probes inside
/// the held slab left out, they would match by construction).
pub fn generalisation_loads(job: &Job) -> Vec<GeneralisationLoad> {
    let Some(f) = frame(job) else { return Vec::new() };
    let mesh = job::fine_mesh(job);
    let b = mesh.bounding_box();
    let g = job
        .validation
        .as_ref()
        .map(|c| Vector3::from(c.gravity).norm())
        .filter(|&g| g > 0.0)
        .unwrap_or(9.81);
    let all = probes(job);
    let case = |gravity: [f64; 3], hold: Option<Hold>, probes: Vec<[f64; 3]>| LoadCase {
        gravity,
        hold,
        duration_s: 0.0,
        time_step_s: 1e-3,
        rayleigh: Rayleigh::default(),
        probes,
    };
    let mut loads = Vec::new();
    for k in [f.transverse, f.axis] {
        for s in [1.0, -1.0] {
            let mut e = [0.0; 3];
            e[k] = s;
            loads.push(GeneralisationLoad {
                label: format!("g{}{}", if s > 0.0 { '+' } else { '-' }, AXES[k]),
                case: case(e.map(|x| x * g), None, all.clone()),
                directions: vec![e; all.len()],
            });
        }
    }
    let slab = end_slab(&b, &f);
    let held: Vec<Vector3<f64>> = mesh
        .vertices
        .iter()
        .filter(|x| slab.contains(&[x.x, x.y, x.z]))
        .copied()
        .collect();
    let point = held.iter().sum::<Vector3<f64>>() / held.len().max(1) as f64;
    let mut axis = [0.0; 3];
    axis[f.axis] = 1.0;
    let twist_probes: Vec<[f64; 3]> = all.iter().filter(|p| !slab.contains(p)).copied().collect();
    let a = Unit::new_normalize(Vector3::from(axis));
    let directions = twist_probes
        .iter()
        .map(|p| {
            let t = a.cross(&(Vector3::from(*p) - point));
            if t.norm() > 1e-6 * b.diagonal() {
                t.normalize().into()
            } else {
                [0.0; 3]
            }
        })
        .collect();
    loads.push(GeneralisationLoad {
        label: "twist".to_string(),
        case: case(
            [0.0; 3],
            Some(Hold {
                bbox: slab,
                translation: [0.0; 3],
                rotation: Some(HoldRotation {
                    point: point.into(),
                    axis,
                    angle_deg: TWIST_DEG,
                }),
            }),
            twist_probes,
        ),
        directions,
    });
    loads
}

/// The fine model's answers to the generalisation loads, computed once per
/// scene and compared with every coarse model.
pub struct FineStatics {
    pub loads: Vec<GeneralisationLoad>,
    pub runs: Vec<Result<Recorded, String>>,
    /// Per load, the rest positions of the fine vertices its hold takes.
    pub held_points: Vec<Vec<Vector3<f64>>>,
    /// Per load, forces at points on top of its case: the torque's.
    pub point_forces: Vec<Vec<PointForce>>,
}

/// A force (N) at a point (rest position, m).
pub type PointForce = (Vector3<f64>, Vector3<f64>);

/// The torque: the twist's held slab let go and loaded instead by the
/// forces the hold exerted on it in the fine twist (the fine model's
/// reactions there). The fine equilibrium under those forces is the twist's
/// own, so its answer is the twist's; a coarse model gets the same forces,
/// carried to its vertices by the transpose of its interpolation at the
/// slab's fine vertices (the same virtual work). A load controlled by force
/// where the twist is controlled by displacement: it tests the torsional
/// stiffness itself, and asks nothing of where the coarse mesh's vertices
/// are, so an embedded grid is loaded exactly as the body is.
fn torque_from_twist(
    fine: &FemModel,
    fixed: &[usize],
    twist: &GeneralisationLoad,
    u: &[f64],
) -> (GeneralisationLoad, Vec<PointForce>) {
    let (held, _) = twist
        .case
        .held_displacements(&fine.mesh.vertices, fixed, HeldSet::InBox);
    let forces = fine.internal_forces(&fine.pattern(&DofMap::all_free(fine.mesh.num_vertices())), u);
    let point_forces = held
        .iter()
        .map(|&v| {
            (
                fine.mesh.vertices[v],
                Vector3::new(forces[3 * v], forces[3 * v + 1], forces[3 * v + 2]),
            )
        })
        .collect();
    let mut torque = twist.clone();
    torque.label = "torque".to_string();
    torque.case.hold = None;
    (torque, point_forces)
}

/// Forces at points carried to a mesh's vertices: F_v = Σ_p w_v(p) F_p,
/// with w the mesh's interpolation weights at p (full DOF vector).
fn forces_on_vertices(mesh: &crate::mesh::TetMesh, point_forces: &[PointForce], locator: &CoarseLocator) -> Vec<f64> {
    let points: Vec<Vector3<f64>> = point_forces.iter().map(|(p, _)| *p).collect();
    let map = locator.at_points(mesh, &points);
    let mut f = vec![0.0; 3 * mesh.num_vertices()];
    for (i, (_, force)) in point_forces.iter().enumerate() {
        for (&v, w) in mesh.tets[map.tet(i)].iter().zip(map.weights(i)) {
            for k in 0..3 {
                f[3 * v + k] += w * force[k];
            }
        }
    }
    f
}

impl FineStatics {
    pub fn new(job: &Job, fine: &FemModel) -> Self {
        let mut loads = generalisation_loads(job);
        let fixed = job::fixed_vertices(job);
        let mut runs = Vec::new();
        let mut torque = None;
        for l in &loads {
            let run = simulate_loaded(fine, &fixed, &l.case, HeldSet::InBox, None, None);
            if let (Ok((u, recorded)), true) = (&run, l.label == "twist") {
                torque = Some((torque_from_twist(fine, &fixed, l, u), recorded.clone()));
            }
            runs.push(run.map(|(_, r)| r).map_err(|e| e.to_string()));
        }
        let mut held_points: Vec<_> = loads
            .iter()
            .map(|l| l.case.held_points(&fine.mesh.vertices, &fixed))
            .collect();
        let mut point_forces = vec![Vec::new(); loads.len()];
        if let Some(((load, forces), twist_run)) = torque {
            // the fine equilibrium under the reactions is the twist's own
            runs.push(Ok(twist_run));
            loads.push(load);
            held_points.push(Vec::new());
            point_forces.push(forces);
        }
        Self {
            loads,
            runs,
            held_points,
            point_forces,
        }
    }

    /// No loads (a frequencies-only table).
    pub fn none() -> Self {
        Self {
            loads: Vec::new(),
            runs: Vec::new(),
            held_points: Vec::new(),
            point_forces: Vec::new(),
        }
    }

    /// Per load: the fine main deflection (m) and off-axis share.
    pub fn fine_summary(&self) -> Vec<(f64, f64)> {
        self.loads
            .iter()
            .zip(&self.runs)
            .map(|(l, r)| match r {
                Ok(r) => {
                    let main = main_deflection(&r.probes, &l.directions);
                    (main, off_axis_response(&r.probes, &l.directions, main))
                }
                Err(_) => (f64::NAN, f64::NAN),
            })
            .collect()
    }
}

/// A coarse model's answer to one load, against the fine one's.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LoadResult {
    pub label: String,
    pub static_err: Option<f64>,
    /// Off-axis response of the coarse and the fine model, both relative to
    /// the fine main deflection.
    pub off_axis_coarse: Option<f64>,
    pub off_axis_fine: Option<f64>,
    /// The fine main deflection (m).
    pub fine_main_m: Option<f64>,
    /// Why the fine or the coarse solve failed, when one did.
    pub error: Option<String>,
}

/// Compares one recorded pair (same load, same probes).
pub fn compare_load(load: &GeneralisationLoad, fine: &Recorded, coarse: &Recorded) -> LoadResult {
    let main = main_deflection(&fine.probes, &load.directions);
    LoadResult {
        label: load.label.clone(),
        static_err: Some(displacement_error(&fine.probes, &coarse.probes)),
        off_axis_coarse: Some(off_axis_response(&coarse.probes, &load.directions, main)),
        off_axis_fine: Some(off_axis_response(&fine.probes, &load.directions, main)),
        fine_main_m: Some(main),
        error: None,
    }
}

/// Solves every load on `coarse` (fixed as the job says) and compares.
pub fn compare(job: &Job, fine: &FineStatics, coarse: &FemModel) -> Vec<LoadResult> {
    let fixed = job::coarse_fixed_vertices(job, &coarse.mesh);
    let locator = CoarseLocator::new(job, &coarse.mesh);
    fine.loads
        .iter()
        .zip(&fine.runs)
        .zip(&fine.held_points)
        .zip(&fine.point_forces)
        .map(|(((l, f), points), forces)| {
            let failed = |why: String| LoadResult {
                label: l.label.clone(),
                static_err: None,
                off_axis_coarse: None,
                off_axis_fine: None,
                fine_main_m: None,
                error: Some(why),
            };
            let extra = (!forces.is_empty()).then(|| forces_on_vertices(&coarse.mesh, forces, &locator));
            let probes: Vec<Vector3<f64>> = l.case.probes.iter().map(|p| Vector3::from(*p)).collect();
            let at_probes = locator.at_points(&coarse.mesh, &probes);
            let held = HeldSet::NearestTo(points);
            let run = simulate_loaded(coarse, &fixed, &l.case, held, extra.as_deref(), Some(&at_probes));
            match (f, run) {
                (Ok(f), Ok((_, c))) => compare_load(l, f, &c),
                (Err(e), _) => failed(format!("fine: {e}")),
                (_, Err(e)) => failed(format!("coarse: {e}")),
            }
        })
        .collect()
}
