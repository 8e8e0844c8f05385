//! The free body (nothing fixed) as its harmonic fields' projected CG needs
//! it: the stiffness, the rigid motions, and the mass only as far as the
//! projections off the rigid motions use it.
//!
//! The projections need `M r` for the rigid motions r alone
//! (`Pᵀb = b − M R Rᵀ b`, `P x = x − R (M R)ᵀ x`), so a large free body
//! can keep those six vectors instead of its mass matrix (at 1M fine tets
//! 0.35 GiB, alive beside the fine factor: `super::shared_factor`).

use super::analysis::{FineSystem, ModalError, eigenvalue_scale};
use super::rigid::rigid_body_modes;
use crate::fem::{CholeskyError, DofMap, FemModel, FillOrdering, SparseCholesky, SymmetricSparse, sym_matvec};
use crate::linalg::dot;
use crate::mesh::TetMesh;

/// From this many free DOFs on, [`FreeBody::factored`] keeps the rigid
/// motions' `M r` instead of M (below, M: small bodies' harmonic fields
/// stay those of before to the last bit; bar-swing has 8505).
pub const RIGID_PRODUCTS_MIN_DOFS: usize = 20_000;

/// The harmonic fields' regularisation |σ| relative to the eigenvalue
/// scale: on range(K) the projected CG's error shrinks by ~|σ|/λ₁ per
/// iteration. 1e-6 (the modal analysis' shift for free bodies, so the
/// factor is as safe as there) needs fewer iterations than 1e-4, which
/// took 8-9 per field on bar-swing (each a fine triangular solve pair,
/// ~12 ms).
const HARMONIC_SHIFT: f64 = 1e-6;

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

    /// The free body of `model` and the factor of its `K + |σ| M`, the
    /// harmonic fields' preconditioner. Nothing but K, M (or `M r` from
    /// [`RIGID_PRODUCTS_MIN_DOFS`] on) and the shifted matrix's permuted
    /// lower triangle is alive beside the factor: no copy of the model,
    /// the pattern dropped after the assembly (at 1M fine tets the factor
    /// is 6.3 GiB and every matrix 0.37 GiB). The factor is the one of
    /// `FineSystem::factor_shifted` to the last bit.
    pub fn factored(model: &FemModel, cancelled: &dyn Fn() -> bool) -> Result<(Self, SparseCholesky), ModalError> {
        let (dofs, pattern, stiffness, mass, symbolic) =
            FineSystem::assemble(model, &[], FillOrdering::Auto, cancelled)?;
        drop(pattern);
        let shift = -HARMONIC_SHIFT * eigenvalue_scale(&stiffness, &mass);
        let fail = |e: CholeskyError| ModalError::Factorization {
            stage: "kharevych harmonic displacements",
            shift,
            reason: e.to_string(),
        };
        // K − σM as the factorisation reads it, or whole (simplicial)
        let lower = symbolic.permuted_lower(&stiffness).map(|mut k| {
            let m = symbolic
                .permuted_lower(&mass)
                .expect("K's analysis permutes M's pattern too");
            k.subtract_scaled(shift, &m);
            k
        });
        let whole = lower.is_none().then(|| {
            let mut a = stiffness.clone();
            a.val_mut()
                .iter_mut()
                .zip(mass.val())
                .for_each(|(v, m)| *v -= shift * m);
            a
        });
        let free = if dofs.num_free() >= RIGID_PRODUCTS_MIN_DOFS {
            let free = Self::with_rigid_products(&model.mesh, dofs, stiffness, &mass);
            drop(mass);
            free
        } else {
            Self::new(&model.mesh, dofs, stiffness, mass)
        };
        let factor = match (lower, whole) {
            (Some(lower), _) => SparseCholesky::factor_lower_cancellable(&symbolic, lower, cancelled),
            (None, Some(a)) => SparseCholesky::factor_cancellable(&symbolic, a, cancelled),
            (None, None) => unreachable!("one of the two is made"),
        }
        .map_err(fail)?
        .ok_or(ModalError::Cancelled)?;
        Ok((free, factor))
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
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use nalgebra::Vector3;

    fn block(cells: [usize; 3]) -> FemModel {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.01 * cells[0] as f64, 0.01 * cells[1] as f64, 0.01 * cells[2] as f64),
        };
        let mesh = grid(&bbox, cells);
        let mat = IsotropicMaterial {
            youngs_modulus: 1e6,
            poisson_ratio: 0.3,
            density: 1000.0,
        };
        let n_tets = mesh.num_tets();
        FemModel::new(
            mesh,
            vec![StvkLaw::Isotropic(mat.lame()); n_tets],
            vec![mat.density; n_tets],
        )
        .expect("model")
    }

    /// The lean factorisation solves as the free `FineSystem`'s own
    /// factor of `K + |σ|M` does, to the last bit (supernodal and
    /// simplicial), and keeps the mass below the threshold.
    #[test]
    fn the_lean_factor_is_the_free_systems_shifted_factor() {
        let mut kinds = Vec::new();
        for cells in [[6, 6, 10], [2, 2, 3]] {
            let model = block(cells);
            let (free, factor) = FreeBody::factored(&model, &|| false).expect("factor");
            let system = FineSystem::new(model.clone(), &[]).expect("system");
            let reference = system
                .factor_shifted(-HARMONIC_SHIFT * system.eigenvalue_scale())
                .expect("factor");
            let b: Vec<f64> = (0..factor.dim())
                .map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0)
                .collect();
            let (mut x, mut y) = (b.clone(), b);
            factor.solve_in_place(&mut x);
            reference.solve_in_place(&mut y);
            assert_eq!(x, y, "{cells:?}");
            assert_eq!(free.stiffness.val(), system.stiffness.val());
            kinds.push(factor.symbolic_profile().supernodal);
            assert!(matches!(free.rigid_mass(), RigidMass::Matrix(_)));
            assert_eq!(free.rigid.len(), 6);
        }
        assert_eq!(kinds, [true, false], "both kinds of factor are tested");
    }

    /// The rigid motions' mass products project as the mass matrix does:
    /// `M r` exactly, `Rᵀ M x` to roundoff.
    #[test]
    fn rigid_products_project_as_the_mass_matrix() {
        let model = block([3, 4, 8]);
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
