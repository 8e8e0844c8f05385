//! A bordered factor's leading block as a factor of its own (see
//! [`super::leading`]): once the free body's harmonic fields are solved,
//! K0's solves need only `L_K` of `L = [L_K 0; L_BK L_D]`, but the factor
//! still holds the rows of the trailing (clamped) unknowns inside every
//! supernode and the supernodes of trailing columns (at 1M fine tets
//! ~0.75 of its 7.2 GiB). [`SparseCholesky::compacted`] moves the leading
//! block's values down in place (each supernode is a dense column-major
//! block whose kept rows are the first of each column, so no value moves
//! up and nothing is copied beside the factor), hands the tail back, and
//! solves with a supernodal structure of its own: faer builds its
//! symbolic structures only from an analysis, so the two triangular
//! solves are here, with faer's dense kernels on the supernodes' blocks
//! as faer's own supernodal solves call them. The blocks have fewer rows,
//! so the kernels' sums need not run in the view's order: the solves
//! equal the view's to roundoff, not to the bit.

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use super::cholesky::{SparseCholesky, Structure};

/// A compacted factor's supernodal structure, in its elimination order.
#[derive(Debug)]
pub(super) struct CompactLayout {
    /// `position[i]`: where the factor's unknown i is eliminated.
    position: Vec<usize>,
    /// Supernode s holds the columns `begin[s]..begin[s + 1]`.
    begin: Vec<usize>,
    /// Its rows below the diagonal block, ascending: `row_idx[row_ptr[s]..row_ptr[s + 1]]`.
    row_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Its values, a dense column-major block: `val_ptr[s]..val_ptr[s + 1]`.
    val_ptr: Vec<usize>,
}

impl CompactLayout {
    /// The structure of the first `position.len()` columns of `s` without
    /// the rows below them; `None` where a supernode's rows below its
    /// diagonal block do not list the kept ones first.
    fn of_leading(s: &SymbolicSupernodalCholesky<usize>, position: Vec<usize>) -> Option<Self> {
        let lead = position.len();
        let mut out = Self {
            position,
            begin: Vec::new(),
            row_ptr: vec![0],
            row_idx: Vec::new(),
            val_ptr: vec![0],
        };
        for k in (0..s.n_supernodes()).take_while(|&k| s.supernode_begin()[k] < lead) {
            let (b, e) = (s.supernode_begin()[k], s.supernode_end()[k].min(lead));
            let pattern = s.supernode(k).pattern();
            let kept = pattern.iter().take_while(|&&r| r < lead).count();
            if pattern[kept..].iter().any(|&r| r < lead) {
                return None;
            }
            out.begin.push(b);
            out.row_idx.extend_from_slice(&pattern[..kept]);
            out.row_ptr.push(out.row_idx.len());
            let last = out.val_ptr[out.val_ptr.len() - 1];
            out.val_ptr.push(last + (e - b) * (e - b + kept));
        }
        out.begin.push(lead);
        Some(out)
    }

    fn n_supernodes(&self) -> usize {
        self.begin.len() - 1
    }

    /// Moves the kept values of `values` (laid out by `s`) to this
    /// layout's places, in order (each lies at or below its old place, and
    /// past every value still to move), and gives the rest back.
    fn compact(&self, s: &SymbolicSupernodalCholesky<usize>, values: &mut Vec<f64>) {
        for k in 0..self.n_supernodes() {
            let (old, new) = (s.col_ptr_for_val()[k], self.val_ptr[k]);
            let old_rows = s.supernode_end()[k] - s.supernode_begin()[k] + s.supernode(k).pattern().len();
            let (w, rows) = self.shape(k);
            for j in 0..w {
                let from = old + j * old_rows;
                values.copy_within(from..from + rows, new + j * rows);
            }
        }
        values.truncate(self.val_ptr[self.n_supernodes()]);
        values.shrink_to_fit();
    }

    /// Supernode k's columns and rows (its diagonal block's and those below).
    fn shape(&self, k: usize) -> (usize, usize) {
        let w = self.begin[k + 1] - self.begin[k];
        (w, w + self.row_ptr[k + 1] - self.row_ptr[k])
    }

    /// `rhs <- (L Lᵀ)⁻¹ rhs` with `values` laid out by this structure.
    pub(super) fn solve(&self, values: &[f64], mut rhs: MatMut<'_, f64>, par: Par) {
        let (n, ncols) = (self.position.len(), rhs.ncols());
        let mut x = Mat::<f64>::zeros(n, ncols);
        for j in 0..ncols {
            for (i, &p) in self.position.iter().enumerate() {
                x[(p, j)] = rhs[(i, j)];
            }
        }
        let below = (0..self.n_supernodes()).map(|k| self.row_ptr[k + 1] - self.row_ptr[k]);
        let mut tmp = Mat::<f64>::zeros(below.max().unwrap_or(0), ncols);
        for k in 0..self.n_supernodes() {
            let (top, bottom, rows) = self.supernode(values, k);
            let mut t = tmp.as_mut().subrows_mut(0, rows.len());
            let mut xt = x.as_mut().subrows_mut(self.begin[k], top.nrows());
            solve_lower_triangular_in_place(top, xt.as_mut(), par);
            matmul(t.as_mut(), Accum::Replace, bottom, xt.as_ref(), 1.0, par);
            for j in 0..ncols {
                for (r, &i) in rows.iter().enumerate() {
                    x[(i, j)] -= t[(r, j)];
                }
            }
        }
        for k in (0..self.n_supernodes()).rev() {
            let (top, bottom, rows) = self.supernode(values, k);
            let mut t = tmp.as_mut().subrows_mut(0, rows.len());
            for j in 0..ncols {
                for (r, &i) in rows.iter().enumerate() {
                    t[(r, j)] = x[(i, j)];
                }
            }
            let mut xt = x.as_mut().subrows_mut(self.begin[k], top.nrows());
            matmul(xt.as_mut(), Accum::Add, bottom.transpose(), t.as_ref(), -1.0, par);
            solve_upper_triangular_in_place(top.transpose(), xt.as_mut(), par);
        }
        for j in 0..ncols {
            for (i, &p) in self.position.iter().enumerate() {
                rhs[(i, j)] = x[(p, j)];
            }
        }
    }

    /// Supernode k's diagonal block, the block below it, and its rows.
    fn supernode<'v>(&'v self, values: &'v [f64], k: usize) -> (MatRef<'v, f64>, MatRef<'v, f64>, &'v [usize]) {
        let (w, rows) = self.shape(k);
        let block = MatRef::from_column_major_slice(&values[self.val_ptr[k]..self.val_ptr[k + 1]], rows, w);
        let (top, bottom) = block.split_at_row(w);
        (top, bottom, &self.row_idx[self.row_ptr[k]..self.row_ptr[k + 1]])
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
mod tests {
    use super::super::leading::tests::bordered_and_own;
    use crate::fem::FillOrdering;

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
            let rhs: Vec<f64> = (0..3 * n).map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0).collect();
            let (mut got, mut want) = (rhs.clone(), rhs);
            compact.solve_block_in_place(&mut got, 3);
            reference.solve_block_in_place(&mut want, 3);
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = got.iter().zip(&want).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(err <= 1e-10 * scale, "{ordering:?}: {err} vs {scale}");
            // one right-hand side solves as the first of the block
            let mut one: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0).collect();
            compact.solve_in_place(&mut one);
            let err = one.iter().zip(&got).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(err <= 1e-12 * scale, "{ordering:?}: {err} vs {scale}");
        }
    }
}
