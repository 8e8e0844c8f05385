//! The built-in benchmark scenes of BENCHMARKS.md, as complete jobs.

use nalgebra::Vector3;

use crate::job::{CoarseGrid, FineMesh, FixedBox, FixedSpec, Hold, HoldRotation, Job, LoadCase, Method, Rayleigh};
use crate::material::IsotropicMaterial;
use crate::mesh::{BoundingBox, TetMesh, grid};

/// Bar extent (m): [0, 0.08] x [0, 0.08] x [0, 0.34].
pub const BAR_SIZE: [f64; 3] = [0.08, 0.08, 0.34];
/// Fine and coarse grids of the bar scenes.
pub const BAR_FINE_CELLS: [usize; 3] = [8, 8, 34];
pub const BAR_COARSE_CELLS: [usize; 3] = [3, 3, 13];

pub const STIFF: IsotropicMaterial = IsotropicMaterial {
    youngs_modulus: 1e6,
    poisson_ratio: 0.4,
    density: 1000.0,
};
pub const SOFT: IsotropicMaterial = IsotropicMaterial {
    youngs_modulus: 1e5,
    poisson_ratio: 0.4,
    density: 1000.0,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Scene {
    /// 17 alternating layers (0.02 m), swings after the lifted bottom is released.
    BarSwing,
    /// 9 alternating layers, twisted by 90° and stretched 10 %, then released.
    BarTwist,
    /// bar-swing's materials, static sag under sideways gravity.
    BarSag,
}

impl Scene {
    pub fn name(self) -> &'static str {
        match self {
            Scene::BarSwing => "bar-swing",
            Scene::BarTwist => "bar-twist",
            Scene::BarSag => "bar-sag",
        }
    }

    /// Number of equal layers along z, alternating stiff / soft, bottom stiff.
    pub fn layers(self) -> usize {
        match self {
            Scene::BarSwing | Scene::BarSag => 17,
            Scene::BarTwist => 9,
        }
    }

    /// The scene's job on the standard fine grid.
    pub fn job(self) -> Job {
        self.job_with_fine_cells(BAR_FINE_CELLS)
    }

    /// The scene's job on another fine grid (the scaling scenes refine it).
    pub fn job_with_fine_cells(self, cells: [usize; 3]) -> Job {
        let layers = self.layers();
        let thickness = BAR_SIZE[2] / layers as f64;
        bar_job(
            cells,
            BAR_COARSE_CELLS,
            vec![STIFF, SOFT],
            |c| ((c.z / thickness).floor() as usize).min(layers - 1) % 2,
            self.load_case(),
        )
    }
}

/// A job on the bars' box: fine grid `fine_cells`, coarse grid
/// `coarse_cells`, the top face fixed, each fine tet's material chosen by
/// `material_of(centroid)` (an index into `materials`).
pub fn bar_job(
    fine_cells: [usize; 3],
    coarse_cells: [usize; 3],
    materials: Vec<IsotropicMaterial>,
    material_of: impl Fn(&Vector3<f64>) -> usize,
    load_case: LoadCase,
) -> Job {
    let mesh = grid(&bar_box(), fine_cells);
    let element_materials = (0..mesh.num_tets())
        .map(|t| material_of(&mesh.tet_centroid(t)))
        .collect();
    let vertices = mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect();
    let eps = 1e-6;
    Job {
        fine_mesh: FineMesh {
            vertices,
            tets: mesh.tets,
            materials,
            element_materials: Some(element_materials),
            ..FineMesh::default()
        },
        coarse_mesh: None,
        coarse_grid: Some(CoarseGrid { cells: coarse_cells }),
        fixed: Some(FixedSpec {
            vertices: None,
            bbox: Some(FixedBox {
                min: [-eps, -eps, BAR_SIZE[2] - eps],
                max: [BAR_SIZE[0] + eps, BAR_SIZE[1] + eps, BAR_SIZE[2] + eps],
            }),
        }),
        method: Method::default(),
        validation: Some(load_case),
        scene: None,
    }
}

impl Scene {
    /// The scene's load case (BENCHMARKS.md): bar-swing lifts the bottom face
    /// by (0.10, 0, 0.03) m, bar-twist turns it 90° about the bar's axis and
    /// moves it −0.034 m along z; both are released at t = 0 and run 1 s with
    /// Δt = 1 ms and C = 0.001 K. bar-sag is static under sideways gravity.
    pub fn load_case(self) -> LoadCase {
        let eps = 1e-6;
        let bottom = FixedBox {
            min: [-eps, -eps, -eps],
            max: [BAR_SIZE[0] + eps, BAR_SIZE[1] + eps, eps],
        };
        let (hold, gravity, duration_s) = match self {
            Scene::BarSwing => (
                Some(Hold {
                    bbox: bottom,
                    translation: [0.10, 0.0, 0.03],
                    rotation: None,
                }),
                [0.0, 0.0, -9.81],
                1.0,
            ),
            Scene::BarTwist => (
                Some(Hold {
                    bbox: bottom,
                    translation: [0.0, 0.0, -0.034],
                    rotation: Some(HoldRotation {
                        point: [0.04, 0.04, 0.0],
                        axis: [0.0, 0.0, 1.0],
                        angle_deg: 90.0,
                    }),
                }),
                [0.0, 0.0, -9.81],
                1.0,
            ),
            Scene::BarSag => (None, [-9.81, 0.0, 0.0], 0.0),
        };
        LoadCase {
            gravity,
            hold,
            duration_s,
            time_step_s: 1e-3,
            rayleigh: Rayleigh {
                mass: 0.0,
                stiffness: 0.001,
            },
            probes: PROBES.to_vec(),
        }
    }
}

/// Probe points of BENCHMARKS.md.
pub const PROBES: [[f64; 3]; 6] = [
    [0.04, 0.04, 0.0],
    [0.04, 0.04, 0.085],
    [0.04, 0.04, 0.17],
    [0.04, 0.04, 0.255],
    [0.0, 0.0, 0.0],
    [0.08, 0.08, 0.0],
];

pub fn bar_box() -> BoundingBox {
    BoundingBox {
        min: Vector3::zeros(),
        max: Vector3::from(BAR_SIZE),
    }
}

/// Material index per tet by its centroid: layer k = floor(z / thickness),
/// 0 (stiff) for even k, 1 (soft) for odd k.
pub fn layer_materials(mesh: &TetMesh, layers: usize) -> Vec<usize> {
    let thickness = BAR_SIZE[2] / layers as f64;
    (0..mesh.num_tets())
        .map(|t| {
            let k = ((mesh.tet_centroid(t).z / thickness).floor() as usize).min(layers - 1);
            k % 2
        })
        .collect()
}
