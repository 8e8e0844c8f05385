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
use super::rigid::{rigid_body_modes, statically_determinate_support};
use crate::fem::{
    CholeskyError, DofMap, FemModel, FillOrdering, NarrowSparse, SparseCholesky, SymmetricSparse, narrow_matvec,
    sym_matvec,
};
use crate::linalg::dot;
use crate::mesh::TetMesh;

/// From this many free DOFs on, [`FreeBody::factored`] keeps the rigid
/// motions' `M r` instead of M (below, M: small bodies' projections stay
/// those of before to the last bit; bar-swing has 8505).
pub const RIGID_PRODUCTS_MIN_DOFS: usize = 20_000;

/// The harmonic fields' regularisation |σ| relative to the eigenvalue
/// scale: on range(K) the projected CG's error shrinks by ~|σ|/λ₁ per
/// iteration. 1e-6 (the modal analysis' shift for free bodies, so the
/// factor is as safe as there) needs fewer iterations than 1e-4, which
/// took 8-9 per field on bar-swing (each a fine triangular solve pair,
/// ~12 ms). The supported preconditioner's τ ([`regularise`]) lifts the
/// rigid motions as much.
const HARMONIC_SHIFT: f64 = 1e-6;

/// Which regularisation of the free body's K the harmonic fields'
/// projected CG is preconditioned with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HarmonicPreconditioner {
    /// `K + |σ| M`, |σ| = [`HARMONIC_SHIFT`] × the eigenvalue scale: every
    /// mode lifted by |σ|, so the modes below |σ| (soft layers at a high
    /// stiffness contrast, near-incompressible) are far from their
    /// inverse in it, and the CG needs many iterations for them.
    Shifted,
    /// `K + τ M_CC` ([`regularise`]), C six DOFs per component that hold
    /// it statically determinate ([`statically_determinate_support`]):
    /// `τ M_CC` has rank 6 and lifts the rigid motions alone, so on their
    /// complement the preconditioned K is the identity (the supported
    /// body's solution of a self-equilibrated load solves the free one),
    /// and the CG ends in a few iterations whatever the spectrum. On
    /// bar-swing's 8505 DOFs (`homogenizer fidelity` scenes, 2026-12-24):
    /// 1 iteration a field against 4 to 9 where the shifted one did well;
    /// at contrast 3e4 and ν = 0.499 11 to 12 (on the roundoff floor, 8e-10
    /// to 3e-8) against 58 to 500 ending at up to 2.7e-3.
    Supported,
}

impl HarmonicPreconditioner {
    /// [`HarmonicPreconditioner::Supported`], or `Shifted` where
    /// `HOMOGENIZER_HARMONIC_PRECONDITIONER=shifted` (for comparisons;
    /// the harmonic solves' stall rule applies to both).
    pub fn from_env() -> Self {
        match std::env::var("HOMOGENIZER_HARMONIC_PRECONDITIONER") {
            Ok(v) if v.trim() == "shifted" => HarmonicPreconditioner::Shifted,
            _ => HarmonicPreconditioner::Supported,
        }
    }
}

/// Adds `τ M_CC` to the free body's `stiffness`, C the unknowns `held`
/// (`τ M` on the C × C block; `mass` on `stiffness`' pattern); returns
/// the changed entries' former values (a few per held DOF) for
/// [`restore`]. τ = [`HARMONIC_SHIFT`] × the eigenvalue scale of the free
/// body (`scale`) × tr M / tr M_CC: the rigid motions' lowest eigenvalue
/// is then about that of `K + |σ| M` (so the factor is about as well
/// conditioned).
pub(super) fn regularise(
    stiffness: &mut SymmetricSparse,
    mass: &SymmetricSparse,
    held: &[bool],
    scale: f64,
) -> Vec<(usize, f64)> {
    let n = stiffness.nrows();
    let (col_ptr, rows) = (mass.symbolic().col_ptr(), mass.symbolic().row_idx());
    let m = mass.val();
    let diag = |j: usize| {
        (col_ptr[j]..col_ptr[j + 1])
            .find(|&p| rows[p] == j)
            .map_or(0.0, |p| m[p])
    };
    let trace: f64 = (0..n).map(diag).sum();
    let trace_c: f64 = (0..n).filter(|&j| held[j]).map(diag).sum();
    if trace_c <= 0.0 {
        return Vec::new();
    }
    let tau = HARMONIC_SHIFT * scale * trace / trace_c;
    let values = stiffness.val_mut();
    let mut saved = Vec::new();
    for j in (0..n).filter(|&j| held[j]) {
        for p in col_ptr[j]..col_ptr[j + 1] {
            if held[rows[p]] {
                saved.push((p, values[p]));
                values[p] += tau * m[p];
            }
        }
    }
    saved
}

/// Undoes [`regularise`]: the former values, to the last bit.
pub(super) fn restore(stiffness: &mut SymmetricSparse, saved: Vec<(usize, f64)>) {
    let values = stiffness.val_mut();
    saved.into_iter().for_each(|(p, v)| values[p] = v);
}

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

    /// The free body of `model` and the factor of the harmonic fields'
    /// preconditioner ([`HarmonicPreconditioner::from_env`]). Nothing but
    /// K, M (or `M r` from [`RIGID_PRODUCTS_MIN_DOFS`] on) and the
    /// regularised matrix's permuted lower triangle is alive beside the
    /// factor: no copy of the model, the pattern dropped after the
    /// assembly (at 1M fine tets the factor is 6.3 GiB and every matrix
    /// 0.37 GiB).
    pub fn factored(model: &FemModel, cancelled: &dyn Fn() -> bool) -> Result<(Self, SparseCholesky), ModalError> {
        Self::factored_with(model, HarmonicPreconditioner::from_env(), cancelled)
    }

    /// [`FreeBody::factored`] with the preconditioner `kind`. The shifted
    /// one's factor is the one of `FineSystem::factor_shifted` to the last
    /// bit.
    pub fn factored_with(
        model: &FemModel,
        kind: HarmonicPreconditioner,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<(Self, SparseCholesky), ModalError> {
        let (dofs, pattern, mut stiffness, mass, symbolic) =
            FineSystem::assemble(model, &[], FillOrdering::Auto, cancelled)?;
        drop(pattern);
        let scale = eigenvalue_scale(&stiffness, &mass);
        let shift = -HARMONIC_SHIFT * scale;
        let fail = |e: CholeskyError| ModalError::Factorization {
            stage: "kharevych harmonic displacements",
            shift,
            reason: e.to_string(),
        };
        // the regularised matrix as the factorisation reads it, or whole (simplicial)
        let (lower, whole) = match kind {
            HarmonicPreconditioner::Shifted => {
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
                (lower, whole)
            }
            HarmonicPreconditioner::Supported => {
                let held = statically_determinate_support(&model.mesh, &dofs);
                let saved = regularise(&mut stiffness, &mass, &held, scale);
                let lower = symbolic.permuted_lower(&stiffness);
                let whole = lower.is_none().then(|| stiffness.clone());
                restore(&mut stiffness, saved);
                (lower, whole)
            }
        };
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
            let (free, factor) =
                FreeBody::factored_with(&model, HarmonicPreconditioner::Shifted, &|| false).expect("factor");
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

    /// A free block of layers across z, 1e6 and 3e10 Pa (contrast 3e4)
    /// at ν = 0.499: its soft modes sit below the shift |σ|.
    fn soft_layers() -> FemModel {
        let mut model = block([3, 3, 8]);
        let laws = (0..model.mesh.num_tets())
            .map(|q| {
                let z = model.mesh.tets[q]
                    .iter()
                    .map(|&v| model.mesh.vertices[v].z)
                    .sum::<f64>()
                    / 4.0;
                let youngs_modulus = if ((z / 0.01) as usize).is_multiple_of(2) {
                    1e6
                } else {
                    3e10
                };
                let mat = IsotropicMaterial {
                    youngs_modulus,
                    poisson_ratio: 0.499,
                    density: 1000.0,
                };
                StvkLaw::Isotropic(mat.lame())
            })
            .collect();
        let densities = vec![1000.0; model.mesh.num_tets()];
        model = FemModel::new(model.mesh, laws, densities).expect("model");
        model
    }

    /// K x = Pᵀb with x M-orthogonal to the rigid motions, densely: the
    /// bordered system [K, MR; (MR)ᵀ, 0] by LU.
    fn dense_solution(free: &FreeBody, b: &[f64]) -> Vec<f64> {
        let (n, r) = (b.len(), free.rigid.len());
        let mut a = nalgebra::DMatrix::<f64>::zeros(n + r, n + r);
        let (mut e, mut column) = (vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            e[j] = 1.0;
            free.stiffness.apply(&e, &mut column);
            e[j] = 0.0;
            column.iter().enumerate().for_each(|(i, &v)| a[(i, j)] = v);
        }
        let mut rhs = nalgebra::DVector::<f64>::from_column_slice(b);
        for (k, rk) in free.rigid.iter().enumerate() {
            let mr = free.rigid_mass().times_rigid(k, rk);
            let c = dot(rk, b);
            for i in 0..n {
                (a[(i, n + k)], a[(n + k, i)]) = (mr[i], mr[i]);
                rhs[i] -= c * mr[i];
            }
        }
        rhs = rhs.resize_vertically(n + r, 0.0);
        let x = a.lu().solve(&rhs).expect("the bordered system is regular");
        x.rows(0, n).iter().copied().collect()
    }

    /// On soft layers at contrast 3e4 and ν = 0.499 the supported
    /// preconditioner's CG reaches 1e-8 in at most 3 iterations, to the
    /// dense solution; the shifted one is still short of it after 20
    /// (measured: 2 iterations to 4e-9, 1e-9 off the dense solution; the
    /// shifted one first stops at 6e-9 after 41, and without the stall rule
    /// it ends its 500 at 1.8e-3).
    #[test]
    fn the_supported_preconditioner_solves_soft_layers_in_a_few_iterations() {
        use super::super::projected_cg::{Stall, solve_projected};
        let model = soft_layers();
        // the CG polls once an iteration: a poll past the budget cancels it
        let polls = std::cell::Cell::new(0usize);
        let (free, factor) =
            FreeBody::factored_with(&model, HarmonicPreconditioner::Supported, &|| false).expect("factor");
        let b: Vec<f64> = (0..free.dofs.num_free())
            .map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0)
            .collect();
        // stop once the residual is at most 1e-8 and fails to halve
        let stall = Stall { window: 1, below: 1e-8 };
        let solve = |free: &FreeBody, factor: &SparseCholesky, budget: usize| {
            polls.set(0);
            let counted = || {
                polls.set(polls.get() + 1);
                polls.get() > budget
            };
            solve_projected(
                &free.stiffness,
                free.rigid_mass(),
                factor,
                &free.rigid,
                &b,
                Some(stall),
                &counted,
            )
        };
        let (x, residual) = solve(&free, &factor, 20).expect("converges within 20 iterations");
        let iterations = polls.get();
        assert!(residual <= 1e-8, "residual {residual:e}");
        assert!(iterations <= 3, "{iterations} iterations");
        let want = dense_solution(&free, &b);
        let error = x.iter().zip(&want).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt();
        let size = want.iter().map(|q| q * q).sum::<f64>().sqrt();
        assert!(error <= 1e-6 * size, "off the dense solution by {:e}", error / size);
        let (free, factor) =
            FreeBody::factored_with(&model, HarmonicPreconditioner::Shifted, &|| false).expect("factor");
        let short = match solve(&free, &factor, 20) {
            Err(ModalError::Cancelled) => true,
            Ok((_, residual)) => residual > 1e-8,
            Err(e) => panic!("{e}"),
        };
        assert!(short, "the shifted preconditioner reached 1e-8 within 20 iterations");
    }
}
