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
    /// Every vertex inside (inclusive), on the fine and on the coarse mesh.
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

impl LoadCase {
    /// The held vertices among `vertices` (not in the sorted `fixed` set)
    /// and their prescribed displacements.
    pub fn held_displacements(&self, vertices: &[Vector3<f64>], fixed: &[usize]) -> (Vec<usize>, Vec<[f64; 3]>) {
        self.held_with(vertices, fixed, Hold::displacement)
    }

    /// The same with the rotation linearised (θ â × (x − p)): what a linear
    /// static solve should be given. The finite rotation's R − I would add
    /// a radial contraction (1 − cos θ) that is no elastic deformation at
    /// all, and strains of order 1 at a 90° turn.
    pub fn held_displacements_linearised(
        &self,
        vertices: &[Vector3<f64>],
        fixed: &[usize],
    ) -> (Vec<usize>, Vec<[f64; 3]>) {
        self.held_with(vertices, fixed, Hold::linearised_displacement)
    }

    fn held_with(
        &self,
        vertices: &[Vector3<f64>],
        fixed: &[usize],
        displacement: fn(&Hold, &Vector3<f64>) -> Vector3<f64>,
    ) -> (Vec<usize>, Vec<[f64; 3]>) {
        let Some(hold) = &self.hold else {
            return (Vec::new(), Vec::new());
        };
        vertices
            .iter()
            .enumerate()
            .filter(|&(v, x)| hold.bbox.contains(&[x.x, x.y, x.z]) && fixed.binary_search(&v).is_err())
            .map(|(v, x)| {
                let d = displacement(hold, x);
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
