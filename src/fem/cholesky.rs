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

    /// [`SparseCholesky::factor`] on a thread of its own (with a rayon pool
    /// of the caller's size), polling `cancelled` every 50 ms meanwhile:
    /// faer's numeric factorisation has no place to poll, and it is most of
    /// the modes stage from 100k tets on (5-20 s). `Ok(None)` on a cancel,
    /// at once; the abandoned factorisation then runs to its end on its
    /// thread (its CPU time and memory are freed there) and is dropped.
    pub fn factor_cancellable(
        symbolic: &CholeskySymbolic,
        a: &SymmetricSparse,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Option<Self>, CholeskyError> {
        use std::sync::mpsc::{RecvTimeoutError, channel};
        let (symbolic, a) = (symbolic.clone(), a.clone());
        let threads = rayon::current_num_threads();
        let (tx, rx) = channel();
        std::thread::Builder::new()
            .name("cholesky".into())
            .spawn(move || {
                let factor = || Self::factor(&symbolic, &a);
                let result = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                    Ok(pool) => pool.install(factor),
                    Err(_) => factor(),
                };
                let _ = tx.send(result);
            })
            .map_err(|e| CholeskyError::Other(format!("cannot start the factorisation's thread: {e}")))?;
        loop {
            match rx.recv_timeout(std::time::Duration::from_millis(50)) {
                Ok(result) => return result.map(Some),
                Err(RecvTimeoutError::Timeout) if cancelled() => return Ok(None),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(CholeskyError::Other("the factorisation's thread panicked".into()));
                }
            }
        }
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
