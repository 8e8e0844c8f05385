//! Random stiff spherical inclusions in a soft matrix, on the bars' box,
//! grids and load case. Seeded: the same seed gives the same job.

use nalgebra::Vector3;

use super::{BAR_COARSE_CELLS, BAR_FINE_CELLS, BAR_SIZE, SOFT, Scene, bar_job};
use crate::job::Job;
use crate::mesh::{TetMesh, grid};
use crate::rng::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct Inclusions {
    pub seed: u64,
    /// E_inclusion / E_matrix. Default 100 (matrix: bar-swing's soft material).
    pub contrast: f64,
    /// Target share of the fine volume inside inclusions. Default 0.2.
    pub volume_fraction: f64,
    /// Sphere radius (m). Default 0.014 (1.4 fine cells).
    pub radius: f64,
    pub fine_cells: [usize; 3],
    pub coarse_cells: [usize; 3],
}

impl Default for Inclusions {
    fn default() -> Self {
        Self {
            seed: 1,
            contrast: 100.0,
            volume_fraction: 0.2,
            radius: 0.014,
            fine_cells: BAR_FINE_CELLS,
            coarse_cells: BAR_COARSE_CELLS,
        }
    }
}

/// Attempts at placing one more sphere before giving up (the target
/// fraction is then not reached; `centres` says what was placed).
const MAX_ATTEMPTS: usize = 100_000;

impl Inclusions {
    /// Sphere centres by random sequential addition: uniform in the box,
    /// at least 2.1 radii apart (a matrix gap between any two), added until
    /// the fine tets whose centroid lies in a sphere make up
    /// `volume_fraction` of the volume.
    pub fn centres(&self) -> Vec<Vector3<f64>> {
        let mesh = self.fine_grid();
        let (volumes, total) = (mesh.volumes(), mesh.total_volume());
        let centroids: Vec<Vector3<f64>> = (0..mesh.num_tets()).map(|t| mesh.tet_centroid(t)).collect();
        let mut inside = vec![false; mesh.num_tets()];
        let mut stiff_volume = 0.0;
        let mut rng = Rng::new(self.seed);
        let mut centres: Vec<Vector3<f64>> = Vec::new();
        let mut attempts = 0;
        while stiff_volume < self.volume_fraction * total && attempts < MAX_ATTEMPTS {
            attempts += 1;
            let c = Vector3::new(
                rng.range(0.0, BAR_SIZE[0]),
                rng.range(0.0, BAR_SIZE[1]),
                rng.range(0.0, BAR_SIZE[2]),
            );
            if centres.iter().any(|o| (o - c).norm() < 2.1 * self.radius) {
                continue;
            }
            for (t, x) in centroids.iter().enumerate() {
                if !inside[t] && (x - c).norm() <= self.radius {
                    inside[t] = true;
                    stiff_volume += volumes[t];
                }
            }
            centres.push(c);
        }
        centres
    }

    fn fine_grid(&self) -> TetMesh {
        grid(&super::bar_box(), self.fine_cells)
    }

    /// Matrix = material 0 (soft), inclusions = material 1; bar-swing's
    /// load case.
    pub fn job(&self) -> Job {
        let centres = self.centres();
        let stiff = super::layered::stiff_for_contrast(self.contrast);
        let r = self.radius;
        bar_job(
            self.fine_cells,
            self.coarse_cells,
            vec![SOFT, stiff],
            |x| usize::from(centres.iter().any(|c| (x - c).norm() <= r)),
            Scene::BarSwing.load_case(),
        )
    }
}
