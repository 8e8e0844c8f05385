//! A bordered factor's leading block as a factor of its own
//! (`SparseCholesky::compacted` in [`super::leading`]): once the free
//! body's harmonic fields are solved, K0's solves need only `L_K` of `L = [L_K 0; L_BK L_D]`, but the factor
//! still holds the rows of the trailing (clamped) unknowns inside every
//! supernode and the supernodes of trailing columns (at 1M fine tets
//! ~0.75 of its 7.2 GiB). `SparseCholesky::compacted` moves the leading
//! block's values down in place (each supernode is a dense column-major
//! block whose kept rows are the first of each column, so no value moves
//! up and nothing is copied beside the factor), hands the tail back, and
//! solves with a supernodal structure of its own: faer builds its
//! symbolic structures only from an analysis, so the two triangular
//! solves are here, with faer's dense kernels on the supernodes' blocks
//! as faer's own supernodal solves call them. The blocks have fewer rows,
//! so the kernels' sums need not run in the view's order: the solves
//! equal the view's to roundoff, not to the bit.

use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{MatMut, Par};

use super::supernodal::{Supernodes, TreeSplit};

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
    /// A two-way split of the elimination tree, where one pays
    /// ([`TreeSplit`]).
    split: Option<TreeSplit>,
}

impl CompactLayout {
    /// The structure of the first `position.len()` columns of `s` without
    /// the rows below them; `None` where a supernode's rows below its
    /// diagonal block do not list the kept ones first.
    pub(super) fn of_leading(s: &SymbolicSupernodalCholesky<usize>, position: Vec<usize>) -> Option<Self> {
        let lead = position.len();
        let mut out = Self {
            position,
            begin: Vec::new(),
            row_ptr: vec![0],
            row_idx: Vec::new(),
            val_ptr: vec![0],
            split: None,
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
        out.split = TreeSplit::of(&out, TreeSplit::MIN_UNKNOWNS);
        Some(out)
    }

    fn n_supernodes(&self) -> usize {
        self.begin.len() - 1
    }

    /// Moves the kept values of `values` (laid out by `s`) to this
    /// layout's places, in order (each lies at or below its old place, and
    /// past every value still to move), and gives the rest back.
    pub(super) fn compact(&self, s: &SymbolicSupernodalCholesky<usize>, values: &mut Vec<f64>) {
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

    /// `rhs <- (L Lᵀ)⁻¹ rhs` with `values` laid out by this structure
    /// ([`super::supernodal::solve`]).
    pub(super) fn solve(&self, values: &[f64], rhs: MatMut<'_, f64>, par: Par) {
        super::supernodal::solve(self, values, &self.position, self.split.as_ref(), rhs, par);
    }
}

impl Supernodes for CompactLayout {
    fn count(&self) -> usize {
        self.n_supernodes()
    }
    fn columns(&self, k: usize) -> (usize, usize) {
        (self.begin[k], self.begin[k + 1])
    }
    fn below(&self, k: usize) -> &[usize] {
        &self.row_idx[self.row_ptr[k]..self.row_ptr[k + 1]]
    }
    fn offset(&self, k: usize) -> usize {
        self.val_ptr[k]
    }
}
