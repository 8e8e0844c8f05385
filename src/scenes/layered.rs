//! Layered bars beyond BENCHMARKS.md: layers tilted against all three axes,
//! bar-swing's layout at other stiffness contrasts, and a density contrast.
//! All on the bars' box, fine and coarse grids, fixed top and swing load
//! case; the soft material is bar-swing's (E 1e5 Pa) and the stiff one is
//! `contrast` times stiffer, so contrast 10 is bar-swing itself.

use nalgebra::Vector3;

use super::{BAR_COARSE_CELLS, BAR_FINE_CELLS, SOFT, Scene, bar_job};
use crate::job::Job;
use crate::material::IsotropicMaterial;

/// The stiff material of a contrast `contrast` against bar-swing's soft one.
pub fn stiff_for_contrast(contrast: f64) -> IsotropicMaterial {
    IsotropicMaterial {
        youngs_modulus: SOFT.youngs_modulus * contrast,
        ..SOFT
    }
}

/// Layers whose normal is tilted against x, y and z.
#[derive(Clone, Debug, PartialEq)]
pub struct ObliqueLayers {
    /// Layer normal (any length, not along an axis). Default (1, 2, 4).
    pub normal: [f64; 3],
    /// Layer thickness along the normal (m). Default 0.02 (bar-swing's).
    pub thickness: f64,
    /// E_stiff / E_soft. Default 300.
    pub contrast: f64,
    pub fine_cells: [usize; 3],
    pub coarse_cells: [usize; 3],
}

impl Default for ObliqueLayers {
    fn default() -> Self {
        Self {
            normal: [1.0, 2.0, 4.0],
            thickness: 0.02,
            contrast: 300.0,
            fine_cells: BAR_FINE_CELLS,
            coarse_cells: BAR_COARSE_CELLS,
        }
    }
}

impl ObliqueLayers {
    /// Layer index of a point: floor(n̂ · x / thickness) (the box starts at 0).
    pub fn layer_of(&self, x: &Vector3<f64>) -> i64 {
        let n = Vector3::from(self.normal).normalize();
        (n.dot(x) / self.thickness).floor() as i64
    }

    /// Even layers stiff (material 0), odd layers soft (material 1); the
    /// bar-swing load case.
    pub fn job(&self) -> Job {
        let stiff = stiff_for_contrast(self.contrast);
        bar_job(
            self.fine_cells,
            self.coarse_cells,
            vec![stiff, SOFT],
            |c| self.layer_of(c).rem_euclid(2) as usize,
            Scene::BarSwing.load_case(),
        )
    }
}

/// bar-swing's 17 layers along z at stiffness contrast `contrast`
/// (stiff E = contrast x 1e5 Pa, soft 1e5 Pa), bar-swing's load case.
pub fn contrast_layers(contrast: f64, fine_cells: [usize; 3]) -> Job {
    let mut job = Scene::BarSwing.job_with_fine_cells(fine_cells);
    job.fine_mesh.materials[0] = stiff_for_contrast(contrast);
    job
}

/// Default densities of the density-contrast scene (kg/m³): the stiff
/// layers heavy, the soft ones bar-swing's.
pub const DENSITY_STIFF: f64 = 5000.0;
pub const DENSITY_SOFT: f64 = 1000.0;

/// bar-swing (stiffness contrast 10) with stiff layers of density
/// `rho_stiff` and soft ones of `rho_soft`.
pub fn density_layers(rho_stiff: f64, rho_soft: f64, fine_cells: [usize; 3]) -> Job {
    let mut job = Scene::BarSwing.job_with_fine_cells(fine_cells);
    job.fine_mesh.materials[0].density = rho_stiff;
    job.fine_mesh.materials[1].density = rho_soft;
    job
}
