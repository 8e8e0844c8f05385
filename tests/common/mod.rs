//! Shared fixtures for the integration tests: a seeded RNG and small meshes.
#![allow(dead_code)]

use homogenizer::fem::FemModel;
use homogenizer::material::{ElasticityTensor, IsotropicMaterial, StvkLaw};
use homogenizer::mesh::{BoundingBox, TetMesh, grid};
use nalgebra::{Matrix6, Vector3};

/// The crate's one seeded RNG (SplitMix64).
pub use homogenizer::rng::Rng;

/// Random vectors for the tests.
pub trait RandomVector {
    /// `n` entries uniform in [-scale, scale).
    fn vector(&mut self, n: usize, scale: f64) -> Vec<f64>;
}

impl RandomVector for Rng {
    fn vector(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.signed()).collect()
    }
}

pub fn unit_box(size: [f64; 3]) -> BoundingBox {
    BoundingBox {
        min: Vector3::zeros(),
        max: Vector3::from(size),
    }
}

/// A grid mesh with every vertex jittered by up to `jitter` cell widths, so
/// tets are irregular but stay positively oriented.
pub fn jittered_grid(cells: [usize; 3], size: [f64; 3], jitter: f64, rng: &mut Rng) -> TetMesh {
    let mut mesh = grid(&unit_box(size), cells);
    let h = Vector3::new(
        size[0] / cells[0] as f64,
        size[1] / cells[1] as f64,
        size[2] / cells[2] as f64,
    );
    for v in &mut mesh.vertices {
        *v += Vector3::new(rng.signed() * h.x, rng.signed() * h.y, rng.signed() * h.z) * jitter;
    }
    assert!(mesh.volumes().iter().all(|&v| v > 0.0), "jitter too large");
    mesh
}

pub fn random_isotropic(rng: &mut Rng) -> IsotropicMaterial {
    IsotropicMaterial {
        youngs_modulus: 1e5 * (1.0 + 9.0 * rng.uniform()),
        poisson_ratio: -0.3 + 0.75 * rng.uniform(),
        density: 500.0 + 1000.0 * rng.uniform(),
    }
}

/// A symmetric positive-definite anisotropic tensor around `scale`.
pub fn random_spd_tensor(rng: &mut Rng, scale: f64) -> ElasticityTensor {
    let a = Matrix6::from_fn(|_, _| rng.signed());
    ElasticityTensor((a * a.transpose() + Matrix6::identity() * 2.0) * scale)
}

/// A model with random isotropic materials per tet.
pub fn random_isotropic_model(mesh: TetMesh, rng: &mut Rng) -> FemModel {
    let n = mesh.num_tets();
    let mats: Vec<IsotropicMaterial> = (0..n).map(|_| random_isotropic(rng)).collect();
    FemModel::new(
        mesh,
        mats.iter().map(|m| StvkLaw::Isotropic(m.lame())).collect(),
        mats.iter().map(|m| m.density).collect(),
    )
    .unwrap()
}

/// A model with random anisotropic tensors per tet.
pub fn random_anisotropic_model(mesh: TetMesh, rng: &mut Rng) -> FemModel {
    let n = mesh.num_tets();
    let laws = (0..n)
        .map(|_| StvkLaw::Anisotropic(random_spd_tensor(rng, 1e5)))
        .collect();
    FemModel::new(mesh, laws, vec![1000.0; n]).unwrap()
}
