//! The free body (nothing fixed) as its harmonic fields' projected CG needs
//! it: the stiffness, the rigid motions, and the mass only as far as the
//! projections off the rigid motions use it.
//!
//! The projections need `M r` for the rigid motions r alone
//! (`Pᵀb = b − M R Rᵀ b`, `P x = x − R (M R)ᵀ x`), so a large free body
//! can keep those six vectors instead of its mass matrix (at 1M fine tets
//! 0.35 GiB, alive beside the fine factor: `super::shared_factor`).
//!
//! The shared factorisation's free body does not keep its K either: its
//! free-free block is the clamped body's K0 to the last bit (the same
//! element matrices summed in the same colour order), so
//! [`FreeStiffness::Bordered`] multiplies with K0 and the few entries in a
//! clamped row or column (at 1M fine tets 0.35 GiB less beside the factor).

use super::analysis::{FineSystem, ModalError, eigenvalue_scale};
use super::rigid::rigid_body_modes;
use crate::fem::{
    CholeskyError, DofMap, FemModel, FillOrdering, NarrowSparse, SparseCholesky, SymmetricSparse, narrow_matvec,
    sym_matvec,
};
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

/// `y = A x` for the symmetric matrix of a projected CG
/// (`super::solve_projected`): K0, or a free body's [`FreeStiffness`].
pub trait Stiffness: Sync {
    fn apply(&self, x: &[f64], y: &mut [f64]);
}

impl Stiffness for SymmetricSparse {
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        sym_matvec(self, x, y);
    }
}

impl Stiffness for NarrowSparse {
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        narrow_matvec(self, x, y);
    }
}

/// The free body's stiffness K.
pub enum FreeStiffness<'a> {
    /// K itself.
    Whole(SymmetricSparse),
    /// K as the clamped body's K0 (its free-free block) and the rest.
    Bordered(Bordered<'a>),
}

/// K as K0 (whose unknown i is the free body's `outer[i]`) and `border`:
/// K's entries in a clamped row or column, column by column (CSC, the
/// free body's numbering).
pub struct Bordered<'a> {
    k0: &'a NarrowSparse,
    outer: Vec<usize>,
    /// K0's unknown of each of the free body's, `usize::MAX` where clamped.
    inner: Vec<usize>,
    border_ptr: Vec<usize>,
    border_rows: Vec<usize>,
    border_values: Vec<f64>,
}

impl<'a> FreeStiffness<'a> {
    /// K as K0 (`map`: K0's unknown i is K's `map[i]`; K0 with `u32`
    /// indices, as the fine stage keeps it from the shared factorisation
    /// on) and its clamped rows and columns, K dropped; K whole where K's
    /// free-free block is not K0's to the last bit (in the same order),
    /// which the multiplication's equality to K's own needs.
    pub fn bordered(k: SymmetricSparse, k0: &'a NarrowSparse, map: &[usize]) -> Self {
        let n = k.nrows();
        let mut inner = vec![usize::MAX; n];
        map.iter().enumerate().for_each(|(i, &j)| inner[j] = i);
        let (col_ptr, rows, values) = (k.symbolic().col_ptr(), k.symbolic().row_idx(), k.val());
        let (k0_ptr, k0_rows, k0_values) = (k0.symbolic().col_ptr(), k0.symbolic().row_idx(), k0.val());
        let mut border_ptr = Vec::with_capacity(n + 1);
        let (mut border_rows, mut border_values) = (Vec::new(), Vec::new());
        border_ptr.push(0);
        for j in 0..n {
            let mut block = k0_ptr
                .get(inner[j])
                .map_or(0..0, |&p| p as usize..k0_ptr[inner[j] + 1] as usize);
            for p in col_ptr[j]..col_ptr[j + 1] {
                let r = rows[p];
                if inner[j] == usize::MAX || inner[r] == usize::MAX {
                    border_rows.push(r);
                    border_values.push(values[p]);
                } else {
                    let same = block.next().is_some_and(|q| {
                        k0_rows[q] as usize == inner[r] && k0_values[q].to_bits() == values[p].to_bits()
                    });
                    if !same {
                        return FreeStiffness::Whole(k);
                    }
                }
            }
            if block.next().is_some() {
                return FreeStiffness::Whole(k);
            }
            border_ptr.push(border_rows.len());
        }
        FreeStiffness::Bordered(Bordered {
            k0,
            outer: map.to_vec(),
            inner,
            border_ptr,
            border_rows,
            border_values,
        })
    }
}

impl Stiffness for FreeStiffness<'_> {
    /// K x as [`sym_matvec`] of K makes it, to the last bit: column by
    /// column in K's order, so every entry of y receives its products in
    /// the same order (a column adds to each row once).
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let b = match self {
            FreeStiffness::Whole(k) => return sym_matvec(k, x, y),
            FreeStiffness::Bordered(b) => b,
        };
        let (k0_ptr, k0_rows, k0_values) = (b.k0.symbolic().col_ptr(), b.k0.symbolic().row_idx(), b.k0.val());
        y.fill(0.0);
        for (j, &xj) in x.iter().enumerate() {
            if let Some(&p) = k0_ptr.get(b.inner[j]) {
                for q in p as usize..k0_ptr[b.inner[j] + 1] as usize {
                    y[b.outer[k0_rows[q] as usize]] += k0_values[q] * xj;
                }
            }
            for q in b.border_ptr[j]..b.border_ptr[j + 1] {
                y[b.border_rows[q]] += b.border_values[q] * xj;
            }
        }
    }
}

/// The free body's matrices for its harmonic fields.
pub struct FreeBody<'a> {
    pub dofs: DofMap,
    /// K of the free body (singular: the rigid motions are its null space).
    pub stiffness: FreeStiffness<'a>,
    /// The rigid motions, M-orthonormal ([`rigid_body_modes`]).
    pub rigid: Vec<Vec<f64>>,
    mass: Mass,
}

enum Mass {
    Matrix(SymmetricSparse),
    Products(Vec<Vec<f64>>),
}

impl<'a> FreeBody<'a> {
    /// With the mass matrix kept (the projections as the modal
    /// derivatives' solves make them).
    pub fn new(mesh: &TetMesh, dofs: DofMap, stiffness: SymmetricSparse, mass: SymmetricSparse) -> Self {
        let rigid = rigid_body_modes(mesh, &dofs, &mass);
        Self {
            dofs,
            stiffness: FreeStiffness::Whole(stiffness),
            rigid,
            mass: Mass::Matrix(mass),
        }
    }

    /// With `M r` for the rigid motions kept instead of `mass` (dropped).
    pub fn with_rigid_products(
        mesh: &TetMesh,
        dofs: DofMap,
        stiffness: FreeStiffness<'a>,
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
            let free = Self::with_rigid_products(&model.mesh, dofs, FreeStiffness::Whole(stiffness), &mass);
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
            let FreeStiffness::Whole(k) = &free.stiffness else {
                panic!("the lean factorisation keeps K whole")
            };
            assert_eq!(k.val(), system.stiffness.val());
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
        let with_products = FreeBody::with_rigid_products(&model.mesh, dofs, FreeStiffness::Whole(stiffness), &mass);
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
