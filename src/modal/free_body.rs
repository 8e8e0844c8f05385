//! The free body (nothing fixed) as its harmonic fields' projected CG needs
//! it: the stiffness, the rigid motions, and the mass only as far as the
//! projections off the rigid motions use it.
//!
//! The projections need `M r` for the rigid motions r alone
//! (`Pᵀb = b − M R Rᵀ b`, `P x = x − R (M R)ᵀ x`), so a large free body
//! can keep those six vectors instead of its mass matrix (at 1M fine tets
//! 0.37 GiB, alive beside the fine factor: `super::shared_factor`).

use super::rigid::rigid_body_modes;
use crate::fem::{DofMap, SymmetricSparse, sym_matvec};
use crate::linalg::dot;
use crate::mesh::TetMesh;

/// How the projections off the rigid motions apply the mass matrix M.
#[derive(Clone, Copy)]
pub enum RigidMass<'a> {
    /// M itself: `P x` computes `Rᵀ (M x)`.
    Matrix(&'a SymmetricSparse),
    /// `M r` for every rigid motion r (in [`FreeBody::rigid`]'s order):
    /// `P x` computes `(M R)ᵀ x`, equal up to roundoff.
    Products(&'a [Vec<f64>]),
}

impl RigidMass<'_> {
    /// `M r` for the k-th rigid motion `r`.
    pub fn times_rigid(&self, k: usize, r: &[f64]) -> Vec<f64> {
        match self {
            RigidMass::Matrix(m) => {
                let mut mr = vec![0.0; r.len()];
                sym_matvec(m, r, &mut mr);
                mr
            }
            RigidMass::Products(p) => p[k].clone(),
        }
    }

    /// `Rᵀ M x`: the M inner products of `x` with the rigid motions.
    pub fn rigid_coefficients(&self, rigid: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
        match self {
            RigidMass::Matrix(m) => {
                let mut mx = vec![0.0; x.len()];
                sym_matvec(m, x, &mut mx);
                rigid.iter().map(|r| dot(r, &mx)).collect()
            }
            RigidMass::Products(p) => p.iter().map(|mr| dot(mr, x)).collect(),
        }
    }
}

/// The free body's matrices for its harmonic fields.
pub struct FreeBody {
    pub dofs: DofMap,
    /// K of the free body (singular: the rigid motions are its null space).
    pub stiffness: SymmetricSparse,
    /// The rigid motions, M-orthonormal ([`rigid_body_modes`]).
    pub rigid: Vec<Vec<f64>>,
    mass: Mass,
}

enum Mass {
    Matrix(SymmetricSparse),
    Products(Vec<Vec<f64>>),
}

impl FreeBody {
    /// With the mass matrix kept (the projections as the modal
    /// derivatives' solves make them).
    pub fn new(mesh: &TetMesh, dofs: DofMap, stiffness: SymmetricSparse, mass: SymmetricSparse) -> Self {
        let rigid = rigid_body_modes(mesh, &dofs, &mass);
        Self {
            dofs,
            stiffness,
            rigid,
            mass: Mass::Matrix(mass),
        }
    }

    /// With `M r` for the rigid motions kept instead of `mass` (dropped).
    pub fn with_rigid_products(
        mesh: &TetMesh,
        dofs: DofMap,
        stiffness: SymmetricSparse,
        mass: &SymmetricSparse,
    ) -> Self {
        let rigid = rigid_body_modes(mesh, &dofs, mass);
        let products = (0..rigid.len())
            .map(|k| RigidMass::Matrix(mass).times_rigid(k, &rigid[k]))
            .collect();
        Self {
            dofs,
            stiffness,
            rigid,
            mass: Mass::Products(products),
        }
    }

    /// The mass as the projections use it.
    pub fn rigid_mass(&self) -> RigidMass<'_> {
        match &self.mass {
            Mass::Matrix(m) => RigidMass::Matrix(m),
            Mass::Products(p) => RigidMass::Products(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::FemModel;
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use nalgebra::Vector3;

    /// The rigid motions' mass products project as the mass matrix does:
    /// `M r` exactly, `Rᵀ M x` to roundoff.
    #[test]
    fn rigid_products_project_as_the_mass_matrix() {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.04, 0.05, 0.1),
        };
        let mesh = grid(&bbox, [3, 4, 8]);
        let mat = IsotropicMaterial {
            youngs_modulus: 1e6,
            poisson_ratio: 0.3,
            density: 1000.0,
        };
        let n_tets = mesh.num_tets();
        let model = FemModel::new(
            mesh,
            vec![StvkLaw::Isotropic(mat.lame()); n_tets],
            vec![mat.density; n_tets],
        )
        .expect("model");
        let dofs = DofMap::for_mesh(&model.mesh, &[]);
        let pattern = model.pattern(&dofs);
        let stiffness = model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]);
        let mass = model.mass_matrix(&pattern);
        let with_matrix = FreeBody::new(&model.mesh, dofs.clone(), stiffness.clone(), mass.clone());
        let with_products = FreeBody::with_rigid_products(&model.mesh, dofs, stiffness, &mass);
        assert_eq!(with_matrix.rigid, with_products.rigid);
        assert_eq!(with_matrix.rigid.len(), 6);
        let (a, b) = (with_matrix.rigid_mass(), with_products.rigid_mass());
        assert!(matches!(b, RigidMass::Products(_)));
        for (k, r) in with_matrix.rigid.iter().enumerate() {
            assert_eq!(a.times_rigid(k, r), b.times_rigid(k, r));
        }
        let x: Vec<f64> = (0..mass.nrows())
            .map(|i| ((i * 37) % 101) as f64 / 50.0 - 1.0)
            .collect();
        let (ca, cb) = (
            a.rigid_coefficients(&with_matrix.rigid, &x),
            b.rigid_coefficients(&with_products.rigid, &x),
        );
        let scale = ca.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        assert!(scale > 0.0);
        for (p, q) in ca.iter().zip(&cb) {
            assert!((p - q).abs() <= 1e-12 * scale, "{p} vs {q}");
        }
    }
}
