//! The optional `validation` section of a job: a load case on which the
//! coarse model is simulated side by side with the fine one.
//!
//! ```json
//! "validation": {
//!   "gravity": [0, 0, -9.81],
//!   "hold": {"box": {"min": [..], "max": [..]}, "translation": [0.1, 0, 0.03],
//!            "rotation": {"point": [0.04, 0.04, 0], "axis": [0, 0, 1], "angle_deg": 90}},
//!   "duration_s": 1.0, "time_step_s": 0.001,
//!   "rayleigh": {"mass": 0.0, "stiffness": 0.001},
//!   "probes": [[0.04, 0.04, 0.0], ...]
//! }
//! ```
//! Static (`duration_s` 0): equilibrium under gravity with the job's fixed
//! region and the held vertices at their prescribed displacement; compared
//! by `static_err` at the probes. Dynamic (`duration_s` > 0): that
//! equilibrium is the initial state, the held vertices are released at t = 0
//! with zero velocity, backward Euler runs for `duration_s`; compared by
//! `traj_err` over probes and steps.

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::region::FixedBox;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCase {
    /// m/s², default (0, 0, −9.81).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Vertices held at a prescribed displacement for the initial state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold: Option<Hold>,
    /// 0 = static only (default).
    #[serde(default)]
    pub duration_s: f64,
    /// Default 1 ms.
    #[serde(default = "default_time_step")]
    pub time_step_s: f64,
    #[serde(default)]
    pub rayleigh: Rayleigh,
    /// Points (rest configuration, m) whose displacements are compared
    /// (required in `validation`; a `scene` needs none).
    #[serde(default)]
    pub probes: Vec<[f64; 3]>,
}

/// Damping C = mass × M + stiffness × K.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rayleigh {
    #[serde(default)]
    pub mass: f64,
    #[serde(default)]
    pub stiffness: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hold {
    /// Every fine vertex inside (inclusive); on the coarse mesh, the coarse
    /// vertices inside that are the nearest (among those inside) to one of
    /// the held fine vertices (`HeldSet::NearestTo`): all of them where the
    /// coarse mesh follows the fine boundary.
    #[serde(rename = "box")]
    pub bbox: FixedBox,
    #[serde(default)]
    pub translation: [f64; 3],
    /// Applied before the translation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<HoldRotation>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldRotation {
    /// A point on the axis.
    pub point: [f64; 3],
    pub axis: [f64; 3],
    pub angle_deg: f64,
}

fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

fn default_time_step() -> f64 {
    1e-3
}

impl Hold {
    /// Prescribed displacement of a held vertex at rest position x:
    /// u = R (x − p) + p + t − x.
    pub fn displacement(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let rotated = match &self.rotation {
            Some(r) => {
                let p = Vector3::from(r.point);
                let rot =
                    Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(r.axis)), r.angle_deg.to_radians());
                rot * (x - p) + p
            }
            None => *x,
        };
        rotated + Vector3::from(self.translation) - x
    }

    /// The prescribed displacement with the rotation linearised:
    /// u = θ â × (x − p) + t.
    pub fn linearised_displacement(&self, x: &Vector3<f64>) -> Vector3<f64> {
        let turn = match &self.rotation {
            Some(r) => {
                let axis = Unit::new_normalize(Vector3::from(r.axis));
                axis.cross(&(x - Vector3::from(r.point))) * r.angle_deg.to_radians()
            }
            None => Vector3::zeros(),
        };
        turn + Vector3::from(self.translation)
    }
}

/// Which vertices of a mesh a load case's hold takes.
#[derive(Clone, Copy, Debug)]
pub enum HeldSet<'a> {
    /// Every vertex inside the box: the fine mesh, and how the job format
    /// defines the hold.
    InBox,
    /// Inside the box and the nearest vertex of one of these points (the
    /// held fine vertices' rest positions, `LoadCase::held_points`): a
    /// coarse mesh. Where it follows the fine boundary (the bars) this is
    /// every coarse vertex in the box again; an embedded grid over the
    /// bounding box is then held where the fine body is, not across the
    /// empty rest of its face (the nearest-vertex rule of a fixed vertex
    /// list, `job::coarse_fixed_vertices`). When it would leave no vertex,
    /// the box alone decides, so a hold never vanishes.
    NearestTo(&'a [Vector3<f64>]),
}

impl LoadCase {
    /// The held vertices among `vertices` (not in the sorted `fixed` set)
    /// and their prescribed displacements.
    pub fn held_displacements(
        &self,
        vertices: &[Vector3<f64>],
        fixed: &[usize],
        set: HeldSet<'_>,
    ) -> (Vec<usize>, Vec<[f64; 3]>) {
        self.held_with(vertices, fixed, set, Hold::displacement)
    }

    /// The same with the rotation linearised (θ â × (x − p)): what a linear
    /// static solve should be given. The finite rotation's R − I would add
    /// a radial contraction (1 − cos θ) that is no elastic deformation at
    /// all, and strains of order 1 at a 90° turn.
    pub fn held_displacements_linearised(
        &self,
        vertices: &[Vector3<f64>],
        fixed: &[usize],
        set: HeldSet<'_>,
    ) -> (Vec<usize>, Vec<[f64; 3]>) {
        self.held_with(vertices, fixed, set, Hold::linearised_displacement)
    }

    /// Rest positions of the vertices the hold takes on the fine mesh
    /// (what `HeldSet::NearestTo` is given for the coarse one).
    pub fn held_points(&self, fine_vertices: &[Vector3<f64>], fine_fixed: &[usize]) -> Vec<Vector3<f64>> {
        self.in_box(fine_vertices, fine_fixed)
            .into_iter()
            .map(|v| fine_vertices[v])
            .collect()
    }

    fn in_box(&self, vertices: &[Vector3<f64>], fixed: &[usize]) -> Vec<usize> {
        let Some(hold) = &self.hold else { return Vec::new() };
        (0..vertices.len())
            .filter(|&v| {
                let x = &vertices[v];
                hold.bbox.contains(&[x.x, x.y, x.z]) && fixed.binary_search(&v).is_err()
            })
            .collect()
    }

    fn held_with(
        &self,
        vertices: &[Vector3<f64>],
        fixed: &[usize],
        set: HeldSet<'_>,
        displacement: fn(&Hold, &Vector3<f64>) -> Vector3<f64>,
    ) -> (Vec<usize>, Vec<[f64; 3]>) {
        let Some(hold) = &self.hold else {
            return (Vec::new(), Vec::new());
        };
        let mut held = self.in_box(vertices, fixed);
        if let HeldSet::NearestTo(points) = set {
            let near = nearest_of(vertices, &held, points);
            if !near.is_empty() {
                held = near;
            }
        }
        held.into_iter()
            .map(|v| {
                let d = displacement(hold, &vertices[v]);
                (v, [d.x, d.y, d.z])
            })
            .unzip()
    }

    pub fn is_dynamic(&self) -> bool {
        self.duration_s > 0.0
    }

    /// Number of time steps (dynamic cases).
    pub fn steps(&self) -> usize {
        (self.duration_s / self.time_step_s).round() as usize
    }
}

/// Of the `candidates` (indices into `vertices`), the nearest one of each
/// point (ties: the first); sorted, unique. A scan of the candidates, the
/// coarse vertices inside the hold's box: few, and this runs once per
/// validation solve.
fn nearest_of(vertices: &[Vector3<f64>], candidates: &[usize], points: &[Vector3<f64>]) -> Vec<usize> {
    let distance = |v: usize, p: &Vector3<f64>| (vertices[v] - p).norm_squared();
    let out: Vec<usize> = points
        .iter()
        .filter_map(|p| {
            candidates
                .iter()
                .copied()
                .min_by(|&a, &b| distance(a, p).total_cmp(&distance(b, p)))
        })
        .collect();
    // a split vertex's copies (virtual nodes) are all held
    let near = crate::mesh::with_coincident(vertices, out);
    near.into_iter().filter(|v| candidates.contains(v)).collect()
}
