//! The built-in benchmark scenes of BENCHMARKS.md, as complete jobs.

use nalgebra::Vector3;

use crate::job::{CoarseGrid, FineMesh, FixedBox, FixedSpec, Job, Method};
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
        let bbox = bar_box();
        let mesh = grid(&bbox, cells);
        let element_materials = layer_materials(&mesh, self.layers());
        let vertices = mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect();
        let eps = 1e-6;
        Job {
            fine_mesh: FineMesh {
                vertices,
                tets: mesh.tets,
                materials: vec![STIFF, SOFT],
                element_materials: Some(element_materials),
                ..FineMesh::default()
            },
            coarse_mesh: None,
            coarse_grid: Some(CoarseGrid {
                cells: BAR_COARSE_CELLS,
            }),
            fixed: Some(FixedSpec {
                vertices: None,
                bbox: Some(FixedBox {
                    min: [-eps, -eps, BAR_SIZE[2] - eps],
                    max: [BAR_SIZE[0] + eps, BAR_SIZE[1] + eps, BAR_SIZE[2] + eps],
                }),
            }),
            method: Method::default(),
        }
    }
}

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
