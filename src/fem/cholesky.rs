//! Sparse Cholesky (LLᵀ) of a symmetric positive-definite matrix on a
//! `SparsePattern`, with the symbolic analysis done once and reused for
//! every refactorisation of the same pattern (faer).

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::LltError;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::{ColMut, MatMut, Side};

use super::SymmetricSparse;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CholeskyError {
    #[error("matrix is not positive definite (pivot {pivot} of {dim} is not positive)")]
    NotPositiveDefinite { pivot: usize, dim: usize },
    #[error("sparse Cholesky failed: {0}")]
    Other(String),
}

/// Symbolic analysis of a pattern (fill-reducing ordering, elimination tree).
#[derive(Clone, Debug)]
pub struct CholeskySymbolic(SymbolicLlt<usize>);

impl CholeskySymbolic {
    pub fn analyse(a: &SymmetricSparse) -> Result<Self, CholeskyError> {
        SymbolicLlt::try_new(a.symbolic(), Side::Lower)
            .map(Self)
            .map_err(|e| CholeskyError::Other(format!("{e:?}")))
    }
}

/// A numeric factorisation, ready to solve.
#[derive(Clone, Debug)]
pub struct SparseCholesky {
    llt: Llt<usize, f64>,
    dim: usize,
}

impl SparseCholesky {
    /// Factors `a` (lower triangle read) with a symbolic analysis of its pattern.
    pub fn factor(symbolic: &CholeskySymbolic, a: &SymmetricSparse) -> Result<Self, CholeskyError> {
        let dim = a.nrows();
        Llt::try_new_with_symbolic(symbolic.0.clone(), a.as_ref(), Side::Lower)
            .map(|llt| Self { llt, dim })
            .map_err(|e| match e {
                LltError::Numeric(faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }) => {
                    CholeskyError::NotPositiveDefinite { pivot: index, dim }
                }
                other => CholeskyError::Other(format!("{other:?}")),
            })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// x <- A⁻¹ x.
    pub fn solve_in_place(&self, x: &mut [f64]) {
        assert_eq!(x.len(), self.dim);
        self.llt.solve_in_place(ColMut::from_slice_mut(x).as_mat_mut());
    }

    /// Solves for several right-hand sides at once (columns of a column-major block).
    pub fn solve_block_in_place(&self, block: &mut [f64], ncols: usize) {
        assert_eq!(block.len(), self.dim * ncols);
        self.llt
            .solve_in_place(MatMut::from_column_major_slice_mut(block, self.dim, ncols));
    }
}
