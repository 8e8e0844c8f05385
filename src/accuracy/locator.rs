//! Where points of the fine body lie in a result's coarse mesh.
//!
//! With virtual nodes (`method.virtual_nodes`) the coarse mesh has
//! coincident copies of elements and vertices, one per piece of the fine
//! material, so a probe or a fine field goes through the copy of its own
//! piece. The split is rebuilt from the job (it is deterministic); without
//! one, the plain geometric transfers, as before.

use nalgebra::Vector3;

use crate::job::{self, Job};
use crate::mesh::TetMesh;
use crate::transfer::{SplitMesh, TransferMap};

pub struct CoarseLocator {
    /// The split and the fine mesh it was built on.
    split: Option<(SplitMesh, TetMesh)>,
}

impl CoarseLocator {
    /// The locator of `coarse`, a coarse mesh `job` produced.
    pub fn new(job: &Job, coarse: &TetMesh) -> Self {
        Self {
            split: job::coarse_split(job, coarse).map(|s| (s, job::fine_mesh(job))),
        }
    }

    /// The coarse field at `points` of the fine body.
    pub fn at_points(&self, coarse: &TetMesh, points: &[Vector3<f64>]) -> TransferMap {
        match &self.split {
            Some((s, fine)) => s.at_points(fine, points),
            None => TransferMap::new(coarse, points),
        }
    }

    /// Fine fields (on `fine`, the job's fine mesh) at the coarse vertices.
    pub fn vertex_transfer(&self, fine: &TetMesh, coarse: &TetMesh) -> TransferMap {
        match &self.split {
            Some((s, _)) => s.vertex_transfer(fine),
            None => TransferMap::new(fine, &coarse.vertices),
        }
    }
}
