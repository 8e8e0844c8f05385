//! The coarse FE model of a homogenization result: the result's coarse
//! mesh with one anisotropic StVK law (its 6x6 tensor) and density per element.

use nalgebra::Vector3;

use super::HomogenizationResult;
use crate::fem::{FemError, FemModel};
use crate::material::{ElasticityTensor, StvkLaw};
use crate::mesh::TetMesh;

pub fn coarse_model(result: &HomogenizationResult) -> Result<FemModel, FemError> {
    let spec = &result.coarse_mesh;
    let mesh = TetMesh::new(
        spec.vertices.iter().map(|p| Vector3::from(*p)).collect(),
        spec.tets.clone(),
    );
    if result.elements.len() != mesh.num_tets() {
        return Err(FemError::WrongLength {
            field: "elements",
            got: result.elements.len(),
            expected: mesh.num_tets(),
        });
    }
    let laws = result
        .elements
        .iter()
        .map(|e| StvkLaw::Anisotropic(ElasticityTensor::from_rows(&e.elasticity)))
        .collect();
    let densities = result.elements.iter().map(|e| e.density).collect();
    FemModel::new(mesh, laws, densities)
}
