//! One factorisation for two systems: a bordered matrix `A = [K B; Bᵀ D]`
//! whose unknowns of `K` come first in the elimination order has the factor
//! `L = [L_K 0; L_BK L_D]` with `L_K L_Kᵀ = K`: the leading block of its
//! factor is `K`'s factor. So `K⁻¹ b` is a forward solve with `L` on
//! `[b; 0]`, the trailing part of the result zeroed, and a backward solve:
//! `L⁻ᵀ [I 0; 0 0] L⁻¹ [b; 0] = [K⁻¹ b; 0]`.
//!
//! The fine stage uses it for the clamped body's `K0` inside the free
//! body's regularised stiffness (the clamped DOFs last): the modes, the
//! modal derivatives and the harmonic fields then need one fine
//! factorisation instead of two. Once the free body's solves are done,
//! [`SparseCholesky::compacted`] keeps `L_K` alone (`super::compact`).

use std::sync::Arc;

use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;

use super::SymmetricSparse;
use super::cholesky::{CholeskyError, CholeskySymbolic, SparseCholesky, Structure};
use super::compact::CompactLayout;

impl CholeskySymbolic {
    /// MiB of the analysis' index arrays (the permutation and a supernodal
    /// factor's structure; 0 for a simplicial one's), for the memory profile.
    pub fn index_mib(&self) -> f64 {
        let perm = self.inner.perm().map_or(0, |p| 2 * p.arrays().0.len());
        let structure = match self.inner.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => {
                s.supernode_begin().len()
                    + s.col_ptr_for_row_idx().len()
                    + s.col_ptr_for_val().len()
                    + s.row_idx().len()
                    + s.nnz_per_super().len()
            }
            SymbolicCholeskyRaw::Simplicial(_) => 0,
        };
        ((perm + structure) * std::mem::size_of::<usize>()) as f64 / (1024.0 * 1024.0)
    }

    /// The elimination order: `order[i]` is the unknown eliminated i-th.
    pub fn elimination_order(&self) -> Vec<usize> {
        match self.inner.perm() {
            Some(perm) => perm.arrays().0.to_vec(),
            None => (0..self.inner.nrows()).collect(),
        }
    }

    /// Analysis of `a` eliminating `leading` first, in that order, then
    /// every other unknown (ascending): the layout
    /// [`SparseCholesky::leading`] needs. `name` is the leading order's
    /// ordering (the profile's).
    pub fn analyse_bordered(a: &SymmetricSparse, leading: &[usize], name: &str) -> Result<Self, CholeskyError> {
        let n = a.nrows();
        let mut seen = vec![false; n];
        for &i in leading {
            if i >= n || std::mem::replace(&mut seen[i], true) {
                return Err(CholeskyError::Other(format!(
                    "bordered ordering: unknown {i} is out of range or repeated"
                )));
            }
        }
        let mut fwd = leading.to_vec();
        fwd.extend((0..n).filter(|&i| !seen[i]));
        Self::analyse_permuted(a, &fwd, name, 0.0)
    }
}

impl SparseCholesky {
    /// A view of this factor that solves with its leading block:
    /// `map[i]` is the factor's unknown of the view's unknown i, and the
    /// mapped unknowns must be the first `map.len()` of the elimination
    /// order (as [`CholeskySymbolic::analyse_bordered`] puts them). Shares
    /// the values; supernodal factors only (the split solves exist there).
    pub fn leading(&self, map: Vec<usize>) -> Result<SparseCholesky, CholeskyError> {
        let refuse = |why: &str| Err(CholeskyError::Other(format!("leading-block view: {why}")));
        let Structure::Faer(symbolic) = &self.symbolic else {
            return refuse("the factor is compacted");
        };
        let inner = &*symbolic.inner;
        if self.leading.is_some() {
            return refuse("already a view");
        }
        if !matches!(inner.raw(), SymbolicCholeskyRaw::Supernodal(_)) {
            return refuse("the factor is simplicial");
        }
        let n = inner.nrows();
        let position = |i: usize| inner.perm().map_or(i, |p| p.arrays().1[i]);
        if map.iter().any(|&i| i >= n || position(i) >= map.len()) {
            return refuse("the unknowns are not the first of the elimination order");
        }
        let dim = map.len();
        Ok(self.view(dim, Some(Arc::new(map))))
    }
}

impl SparseCholesky {
    /// A leading-block view ([`SparseCholesky::leading`]) as a factor of
    /// its own, the same solves to roundoff: the values of the trailing
    /// unknowns' rows and columns dropped in place and handed back
    /// ([`super::compact`]), the bordered analysis released with it. The
    /// view unchanged where its values are still shared (the bordered
    /// factor or another view alive), or where it is no view.
    pub fn compacted(mut self) -> SparseCholesky {
        if Arc::get_mut(&mut self.values).is_none() {
            return self;
        }
        let (Structure::Faer(symbolic), Some(map)) = (&self.symbolic, &self.leading) else {
            return self;
        };
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.inner.raw() else {
            return self;
        };
        let inverse = symbolic.inner.perm().map(|p| p.arrays().1);
        let position = map.iter().map(|&f| inverse.map_or(f, |inv| inv[f])).collect();
        let Some(layout) = CompactLayout::of_leading(s, position) else {
            return self;
        };
        let Some(values) = Arc::get_mut(&mut self.values) else {
            return self;
        };
        layout.compact(s, values);
        let profile = symbolic.profile.clone();
        Self {
            symbolic: Structure::Compact(Arc::new(layout), profile),
            values: std::mem::take(&mut self.values),
            dim: self.dim,
            numeric_s: self.numeric_s,
            counters: std::mem::take(&mut self.counters),
            leading: None,
        }
    }

    /// Values stored (a compacted factor's fewer).
    pub fn stored_values(&self) -> usize {
        self.values.len()
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::cholesky::tests::{clamped_block_of, clamped_stiffness_of};
    use super::*;
    use crate::fem::{DofMap, FillOrdering};

    pub(in crate::fem) type Bordered = (SparseCholesky, SparseCholesky, SparseCholesky, Vec<usize>);

    /// K0 of [`clamped_block`] analysed on its own with `ordering`, and
    /// the free body's bordered analysis with K0's order first (the
    /// clamped unknowns' block regularised): the bordered factor, the
    /// view of its leading block, K0's own factor, and the free body's
    /// unknown of each of K0's; a mesh large enough for a supernodal factor.
    pub(in crate::fem) fn bordered_and_own(ordering: FillOrdering) -> Bordered {
        bordered_and_own_of(ordering, [6, 6, 10])
    }

    /// [`bordered_and_own`] on a block of `cells`.
    pub(in crate::fem) fn bordered_and_own_of(ordering: FillOrdering, cells: [usize; 3]) -> Bordered {
        let (model, clamped) = clamped_block_of(cells);
        let dofs = DofMap::for_mesh(&model.mesh, &clamped);
        let free = DofMap::for_mesh(&model.mesh, &[]);
        let (k0, coords) = clamped_stiffness_of((model.clone(), clamped.clone()));
        let kf = model.tangent_stiffness(&model.pattern(&free), &vec![0.0; model.num_dofs()]);
        let own = CholeskySymbolic::analyse_ordered(&k0, ordering, &coords).expect("analysis");
        let map: Vec<usize> = (0..dofs.num_free())
            .map(|i| free.free_index(dofs.full_index(i)).expect("free in the free body"))
            .collect();
        let order: Vec<usize> = own.elimination_order().iter().map(|&i| map[i]).collect();
        let bordered = CholeskySymbolic::analyse_bordered(&kf, &order, ordering.name()).expect("analysis");
        assert!(bordered.profile().supernodal, "the test needs a supernodal factor");
        // the free body's K is singular: regularise the trailing (clamped) block
        let mut a = kf.clone();
        let trailing: Vec<bool> = (0..free.num_free()).map(|i| !map.contains(&i)).collect();
        for j in 0..a.ncols() {
            let (start, end) = (a.symbolic().col_ptr()[j], a.symbolic().col_ptr()[j + 1]);
            for p in start..end {
                if a.symbolic().row_idx()[p] == j && trailing[j] {
                    a.val_mut()[p] += 1e3;
                }
            }
        }
        let factor = SparseCholesky::factor(&bordered, &a).expect("bordered factor");
        let view = factor.leading(map.clone()).expect("view");
        let reference = SparseCholesky::factor(&own, &k0).expect("K0 factor");
        (factor, view, reference, map)
    }

    /// `n` x 3 right-hand sides (column-major), the first column first.
    fn right_hand_sides(n: usize) -> Vec<f64> {
        (0..3 * n).map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0).collect()
    }

    /// `got`'s and `reference`'s solves of [`right_hand_sides`]: the
    /// largest difference, the largest entry of `reference`'s, `got`'s.
    fn block_solve_error(got: &SparseCholesky, reference: &SparseCholesky) -> (f64, f64, Vec<f64>) {
        let rhs = right_hand_sides(reference.dim());
        let (mut x, mut want) = (rhs.clone(), rhs);
        got.solve_block_in_place(&mut x, 3);
        reference.solve_block_in_place(&mut want, 3);
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = x.iter().zip(&want).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        (err, scale, x)
    }

    /// K0 of a clamped block through the free body's bordered factor
    /// equals K0's own factor's solves (several right-hand sides).
    #[test]
    fn leading_block_solves_equal_the_clamped_factor() {
        let (factor, view, reference, mut map) = bordered_and_own(FillOrdering::Amd);
        let n = reference.dim();
        let (err, scale, _) = block_solve_error(&view, &reference);
        assert!(err <= 1e-10 * scale, "{err} vs {scale}");
        assert_eq!(view.dim(), n);
        // a clamped (trailing) unknown is not in the leading block
        let clamped = (0..factor.dim()).find(|i| !map.contains(i)).expect("a clamped unknown");
        map[n - 1] = clamped;
        assert!(factor.leading(map).is_err());
        assert!(view.leading(vec![0]).is_err(), "a view of a view");
    }

    /// The compacted leading block solves as K0's own factor (several
    /// right-hand sides), under AMD and nested dissection, with fewer
    /// values than the bordered factor.
    #[test]
    fn compacted_leading_block_solves_equal_the_clamped_factor() {
        for ordering in [FillOrdering::Amd, FillOrdering::NestedDissection] {
            let (factor, view, reference, _) = bordered_and_own(ordering);
            let stored = factor.stored_values();
            // shared with the bordered factor: not compacted
            let view = view.compacted();
            assert_eq!(view.stored_values(), stored);
            drop(factor);
            let compact = view.compacted();
            assert!(
                compact.stored_values() < stored,
                "{} of {stored}",
                compact.stored_values()
            );
            assert!(compact.leading(vec![0]).is_err(), "a compacted factor is no view's");
            let n = reference.dim();
            assert_eq!(compact.dim(), n);
            let (err, scale, got) = block_solve_error(&compact, &reference);
            assert!(err <= 1e-10 * scale, "{ordering:?}: {err} vs {scale}");
            // one right-hand side solves as the first of the block
            let mut one = right_hand_sides(n);
            one.truncate(n);
            compact.solve_in_place(&mut one);
            let err = one.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(err <= 1e-12 * scale, "{ordering:?}: {err} vs {scale}");
        }
    }
}
