//! Sparse generalized symmetric eigensolver for modal analysis: finds the
//! lowest eigenpairs of `K x = lambda M x` (K symmetric positive semi-definite,
//! M symmetric positive definite) by shift-invert Lanczos in the M-inner
//! product, with full reorthogonalisation and thick restart (Wu & Simon).
//!
//! One sparse Cholesky factorisation of `A = K - sigma M` is computed and
//! reused for every application of the operator `S = A^{-1} M`. `S` is
//! self-adjoint in `<x, y>_M = x^T M y`; its eigenvalues `theta` map to
//! `lambda = sigma + 1 / theta`, so the lowest `lambda` are the largest `theta`.
//! The iteration works on blocks of vectors from [`BLOCK_MIN_DOFS`] unknowns
//! on ([`block_lanczos`]).

use std::time::Instant;

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, SparseColMatRef, Triplet};
use faer::{Index, MatMut, Side};
use nalgebra::{DMatrix, SymmetricEigen};

use block_lanczos::{Modes, Operator, lanczos};

mod block_lanczos;
pub mod lobpcg;
use crate::linalg::norm;

/// Options for [`lowest_eigenpairs`].
#[derive(Debug, Clone)]
pub struct EigenOptions {
    /// Number of lowest eigenpairs wanted.
    pub count: usize,
    /// Shift sigma; `None` chooses `-1e-4 * median(K_ii / M_ii)` (see [`auto_shift`]).
    pub shift: Option<f64>,
    /// Relative residual tolerance on the returned pairs.
    pub tol: f64,
    /// Maximum number of thick restarts.
    pub max_restarts: usize,
    /// Krylov dimension m; `None` = `min(n - 1, max(2 * count + 20, 40))`.
    pub subspace: Option<usize>,
    /// Vectors per Lanczos block (one block solve each); `None` = 1 below
    /// [`BLOCK_MIN_DOFS`] unknowns, [`DEFAULT_BLOCK`] from there on (the
    /// environment variable `HOMOGENIZER_LANCZOS_BLOCK` overrides it).
    pub block: Option<usize>,
}

impl Default for EigenOptions {
    fn default() -> Self {
        Self {
            count: 10,
            shift: None,
            tol: 1e-10,
            max_restarts: 100,
            subspace: None,
            block: None,
        }
    }
}

/// Result of [`lowest_eigenpairs`].
#[derive(Debug, Clone)]
pub struct EigenPairs {
    /// Eigenvalues, ascending.
    pub values: Vec<f64>,
    /// Eigenvectors, M-orthonormal; each flipped so that its largest-magnitude entry is positive.
    pub vectors: Vec<Vec<f64>>,
    /// True relative residuals `||K v - lambda M v|| / ||K v||`; for (near-)rigid modes
    /// with `||K v|| < 1e-8 * s * ||M v||` the denominator is `s * ||M v||`, `s = max K_ii/M_ii`.
    pub residuals: Vec<f64>,
    /// Shift sigma used.
    pub shift: f64,
    /// Number of thick restarts performed (including verification restarts).
    pub restarts: usize,
    /// Wall time of the sparse Cholesky factorisation (symbolic + numeric).
    pub factorization_s: f64,
    /// Wall time of everything after the factorisation.
    pub iteration_s: f64,
    /// Where the iteration's time went.
    pub profile: LanczosProfile,
}

/// The Lanczos iteration's cost by step (seconds unless said otherwise).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LanczosProfile {
    /// Lanczos steps (vectors the operator was applied to).
    pub steps: usize,
    /// Block solves (one pass over the factor each; = steps at block 1).
    #[serde(default)]
    pub block_solves: usize,
    /// Vectors per block.
    #[serde(default)]
    pub block: usize,
    /// Thick restarts, of them verification restarts.
    pub restarts: usize,
    pub verification_restarts: usize,
    /// The shifted solves (the operator's applications).
    pub solve_s: f64,
    /// Full reorthogonalisation (classical Gram-Schmidt twice) and the M-products.
    pub orthogonalize_s: f64,
    /// The projected eigenproblem, Ritz vectors and restart bases.
    pub rayleigh_ritz_s: f64,
    /// True residuals of the Ritz pairs (products with K and M).
    pub residual_s: f64,
}

impl LanczosProfile {
    /// Adds another run's counts and times.
    pub fn add(&mut self, other: &Self) {
        self.steps += other.steps;
        self.block_solves += other.block_solves;
        self.block = self.block.max(other.block);
        self.restarts += other.restarts;
        self.verification_restarts += other.verification_restarts;
        self.solve_s += other.solve_s;
        self.orthogonalize_s += other.orthogonalize_s;
        self.rayleigh_ritz_s += other.rayleigh_ritz_s;
        self.residual_s += other.residual_s;
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EigenError {
    #[error(
        "modal analysis: {requested} modes requested, but the model has only {dofs} degrees of freedom (the count must be smaller)"
    )]
    TooManyModes { requested: usize, dofs: usize },
    #[error("modal analysis: Cholesky factorisation of K - sigma*M failed at shift sigma = {shift:e}: {reason}")]
    Factorization { shift: f64, reason: String },
    #[error(
        "modal analysis: Lanczos iteration did not converge after {restarts} restarts; relative residuals of the wanted modes: {residuals:?}"
    )]
    NotConverged { restarts: usize, residuals: Vec<f64> },
    #[error("modal analysis: invalid input: {reason}")]
    InvalidInput { reason: String },
    #[error("modal analysis: cancelled after {steps} Lanczos steps")]
    Cancelled { steps: usize },
}

/// From this many unknowns on the Lanczos iteration works on blocks of
/// [`DEFAULT_BLOCK`] vectors: the factor (19 MiB at 8262 unknowns, 0.29 GiB
/// at 58 956) no longer stays in cache across a solve, so a block solve
/// costs little more than a single one. Below it the single-vector
/// iteration is kept (its results bit for bit; the correction's coarse
/// modal analyses and bar-swing's 8262 fine unknowns run there).
pub const BLOCK_MIN_DOFS: usize = 20_000;

/// Vectors per block from [`BLOCK_MIN_DOFS`] on. 4 catches every copy of
/// the bars' double and a cube's triple eigenvalues without a verification
/// restart.
pub const DEFAULT_BLOCK: usize = 4;

/// Problems with at most this many DOFs (or `2 * count + 2`) are solved densely:
/// a Krylov space would be (almost) the whole space anyway, and O(n^3) is trivial here.
const DENSE_MAX: usize = 32;

/// Computes the `opts.count` lowest eigenpairs of `K x = lambda M x`.
///
/// Both matrices must store both triangles. K may be singular (rigid-body modes
/// are returned as ~zero eigenvalues) provided the shift is below zero, which the
/// automatic shift guarantees.
pub fn lowest_eigenpairs(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    opts: &EigenOptions,
) -> Result<EigenPairs, EigenError> {
    validate(k, m, opts)?;
    let (kdiag, mdiag) = (diagonal(k), diagonal(m));
    let sigma = opts.shift.unwrap_or(auto_shift(&kdiag, &mdiag).0);
    let start = Instant::now();
    let n = k.nrows();
    if n <= DENSE_MAX.max(2 * opts.count + 2) {
        return lowest_eigenpairs_with(k, m, sigma, &|_: &mut [f64], _: usize| {}, opts);
    }
    let llt = factorize(k, m, sigma)?;
    let factorization_s = start.elapsed().as_secs_f64();
    let solve = |x: &mut [f64], ncols: usize| {
        llt.solve_in_place(MatMut::from_column_major_slice_mut(x, n, ncols));
    };
    let mut pairs = lowest_eigenpairs_with(k, m, sigma, &solve, opts)?;
    pairs.factorization_s = factorization_s;
    Ok(pairs)
}

/// Like [`lowest_eigenpairs`], with the caller's factorisation of
/// `K - shift M`: `solve(x, ncols)` must overwrite the column-major block
/// `x` of `ncols` columns with (K - shift M)⁻¹ x. Lets the caller reuse one
/// factorisation for other solves (modal derivatives).
pub fn lowest_eigenpairs_with(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    shift: f64,
    solve: &(dyn Fn(&mut [f64], usize) + Sync),
    opts: &EigenOptions,
) -> Result<EigenPairs, EigenError> {
    lowest_eigenpairs_cancellable(k, m, shift, solve, opts, &|| false)
}

/// [`lowest_eigenpairs_with`], polling `cancelled` at every Lanczos step
/// (one shifted block solve: milliseconds to a second), so that a job's
/// cancel is seen inside the longest stage.
pub fn lowest_eigenpairs_cancellable<I: Index>(
    k: SparseColMatRef<'_, I, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    shift: f64,
    solve: &(dyn Fn(&mut [f64], usize) + Sync),
    opts: &EigenOptions,
    cancelled: &dyn Fn() -> bool,
) -> Result<EigenPairs, EigenError> {
    let start = Instant::now();
    let n = k.nrows();
    validate(k, m, opts)?;
    let (kdiag, mdiag) = (diagonal(k), diagonal(m));
    let (_, lambda_scale) = auto_shift(&kdiag, &mdiag);
    let sigma = shift;
    let count = opts.count;

    // Tiny systems: dense solve (see `dense_lowest`); the factorisation is unused.
    let dense = n <= DENSE_MAX.max(2 * count + 2);
    let (values, vectors, restarts, profile) = if dense {
        let (values, vectors) = dense_lowest(k, m, count)?;
        (values, vectors, 0, LanczosProfile::default())
    } else {
        let k_mul = |x: &[f64]| matvec(k, x);
        let op = Operator {
            k: &k_mul,
            m,
            solve,
            cancelled,
        };
        let dim = opts
            .subspace
            .unwrap_or((2 * count + 20).max(40))
            .clamp(count + 2, n - 1);
        let block = block_size(n, dim, opts.block);
        let ((thetas, vectors), restarts, profile) = lanczos(&op, opts, dim, block, sigma, lambda_scale)?;
        let values = thetas.iter().map(|t| sigma + 1.0 / t).collect();
        (values, vectors, restarts, profile)
    };
    let (vectors, residuals) = finish(k, m, lambda_scale, opts.tol, &values, vectors, restarts)?;
    Ok(EigenPairs {
        values,
        vectors,
        residuals,
        shift: sigma,
        restarts,
        factorization_s: 0.0,
        iteration_s: start.elapsed().as_secs_f64(),
        profile,
    })
}

/// The block size: the option, else `HOMOGENIZER_LANCZOS_BLOCK`, else by
/// size; 1 where the basis (`dim + 2 b` vectors) would not fit in `n`.
fn block_size(n: usize, dim: usize, requested: Option<usize>) -> usize {
    let from_env = || {
        std::env::var("HOMOGENIZER_LANCZOS_BLOCK")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
    };
    let auto = if n >= BLOCK_MIN_DOFS { DEFAULT_BLOCK } else { 1 };
    let b = requested.or_else(from_env).unwrap_or(auto).max(1);
    if dim + 2 * b > n { 1 } else { b }
}

fn validate<I: Index>(
    k: SparseColMatRef<'_, I, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    opts: &EigenOptions,
) -> Result<(), EigenError> {
    let invalid = |reason: String| Err(EigenError::InvalidInput { reason });
    let n = k.nrows();
    if k.ncols() != n || m.nrows() != n || m.ncols() != n {
        return invalid(format!(
            "K is {}x{} and M is {}x{}; both must be square and of the same size",
            k.nrows(),
            k.ncols(),
            m.nrows(),
            m.ncols()
        ));
    }
    if opts.count == 0 {
        return invalid("zero modes requested".into());
    }
    if opts.count >= n {
        return Err(EigenError::TooManyModes {
            requested: opts.count,
            dofs: n,
        });
    }
    if !(opts.tol.is_finite() && opts.tol > 0.0) {
        return invalid(format!("tolerance {} must be positive and finite", opts.tol));
    }
    if opts.shift.is_some_and(|s| !s.is_finite()) {
        return invalid("the shift must be finite".into());
    }
    if (0..n).any(|j| k.val_of_col(j).iter().any(|v| !v.is_finite())) {
        return invalid("K contains non-finite entries".into());
    }
    if (0..n).any(|j| m.val_of_col(j).iter().any(|v| !v.is_finite())) {
        return invalid("M contains non-finite entries".into());
    }
    if let Some((i, d)) = diagonal(m).into_iter().enumerate().find(|e| e.1 <= 0.0) {
        return invalid(format!("M is not positive definite: diagonal entry {i} is {d}"));
    }
    Ok(())
}

fn diagonal<I: Index>(a: SparseColMatRef<'_, I, f64>) -> Vec<f64> {
    (0..a.ncols())
        .map(|j| {
            a.row_idx_of_col(j)
                .zip(a.val_of_col(j))
                .filter(|&(i, _)| i == j)
                .map(|(_, v)| *v)
                .sum()
        })
        .collect()
}

/// Returns `(sigma, lambda_scale)`. `K_ii / M_ii` estimates the top of the spectrum
/// (~lambda_max), while the wanted eigenvalues may be 1e-5 of it or exactly zero.
/// `sigma = -1e-4 * median(K_ii / M_ii)` is negative, so `K - sigma M` is SPD even
/// for singular K, yet small enough that the lowest modes stay well separated in
/// `theta = 1 / (lambda - sigma)` and `cond(A)` stays ~1e4 * lambda_max / median.
fn auto_shift(kdiag: &[f64], mdiag: &[f64]) -> (f64, f64) {
    let mut ratios: Vec<f64> = kdiag.iter().zip(mdiag).map(|(k, m)| k / m).collect();
    ratios.sort_by(f64::total_cmp);
    let max = ratios.last().copied().unwrap_or(0.0);
    let lambda_scale = if max > 0.0 { max } else { 1.0 };
    let median = ratios.get(ratios.len() / 2).copied().unwrap_or(0.0);
    let scale = if median > 0.0 { median } else { lambda_scale };
    (-1e-4 * scale, lambda_scale)
}

/// Sparse LLT of the lower triangle of `K - sigma M` (faer sums duplicate triplets).
fn factorize(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    sigma: f64,
) -> Result<Llt<usize, f64>, EigenError> {
    let fail = |reason: String| EigenError::Factorization { shift: sigma, reason };
    let mut triplets = Vec::with_capacity(k.val().len() + m.val().len());
    for (a, scale) in [(k, 1.0), (m, -sigma)] {
        for j in 0..a.ncols() {
            for (i, v) in a.row_idx_of_col(j).zip(a.val_of_col(j)) {
                if i >= j {
                    triplets.push(Triplet::new(i, j, scale * v));
                }
            }
        }
    }
    let n = k.nrows();
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| fail(format!("could not assemble the shifted matrix: {e:?}")))?;
    let symbolic = SymbolicLlt::try_new(a.symbolic(), Side::Lower)
        .map_err(|e| fail(format!("symbolic analysis failed: {e:?}")))?;
    Llt::try_new_with_symbolic(symbolic, a.as_ref(), Side::Lower).map_err(|e| {
        fail(format!(
            "K - sigma*M is not positive definite ({e}); the shift must lie below the lowest eigenvalue, e.g. a negative shift for a semi-definite K"
        ))
    })
}

/// `y = A x` for a CSC matrix storing both triangles.
pub(super) fn matvec<I: Index>(a: SparseColMatRef<'_, I, f64>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.nrows()];
    for (j, &xj) in x.iter().enumerate() {
        for (i, v) in a.row_idx_of_col(j).zip(a.val_of_col(j)) {
            y[i] += v * xj;
        }
    }
    y
}

pub(super) fn true_residual(kx: &[f64], lambda: f64, mx: &[f64], lambda_scale: f64) -> f64 {
    let r: Vec<f64> = kx.iter().zip(mx).map(|(a, b)| a - lambda * b).collect();
    let (nk, nm) = (norm(kx), norm(mx));
    let denom = if nk < 1e-8 * lambda_scale * nm {
        lambda_scale * nm
    } else {
        nk
    };
    if denom > 0.0 { norm(&r) / denom } else { 0.0 }
}

/// Dense generalized solve via Cholesky of M: `L^{-1} K L^{-T} y = lambda y`,
/// `x = L^{-T} y`. Only used for tiny problems.
fn dense_lowest<I: Index>(
    k: SparseColMatRef<'_, I, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    count: usize,
) -> Result<Modes, EigenError> {
    let not_pd = || EigenError::InvalidInput {
        reason: "M is not positive definite (dense Cholesky failed)".into(),
    };
    let l = dense(m).cholesky().ok_or_else(not_pd)?.l();
    let lk = l.solve_lower_triangular(&dense(k)).ok_or_else(not_pd)?;
    let c = l.solve_lower_triangular(&lk.transpose()).ok_or_else(not_pd)?;
    let eig = SymmetricEigen::new((&c + c.transpose()) * 0.5);
    let mut order: Vec<usize> = (0..c.nrows()).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let lt = l.transpose();
    let mut values = Vec::with_capacity(count);
    let mut vectors = Vec::with_capacity(count);
    for &i in &order[..count] {
        let x = lt
            .solve_upper_triangular(&eig.eigenvectors.column(i).clone_owned())
            .ok_or_else(not_pd)?;
        values.push(eig.eigenvalues[i]);
        vectors.push(x.iter().copied().collect());
    }
    Ok((values, vectors))
}

/// A sparse matrix as a dense one.
fn dense<I: Index>(a: SparseColMatRef<'_, I, f64>) -> DMatrix<f64> {
    let mut d = DMatrix::<f64>::zeros(a.nrows(), a.ncols());
    for j in 0..a.ncols() {
        for (i, v) in a.row_idx_of_col(j).zip(a.val_of_col(j)) {
            d[(i, j)] += v;
        }
    }
    d
}

/// Applies the sign convention, recomputes the true residuals and checks them.
fn finish<I: Index>(
    k: SparseColMatRef<'_, I, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    lambda_scale: f64,
    tol: f64,
    values: &[f64],
    mut vectors: Vec<Vec<f64>>,
    restarts: usize,
) -> Result<(Vec<Vec<f64>>, Vec<f64>), EigenError> {
    let mut residuals = Vec::with_capacity(values.len());
    for (x, &lambda) in vectors.iter_mut().zip(values) {
        let max = x.iter().fold(0.0f64, |a, e| a.max(e.abs()));
        if let Some(&lead) = x.iter().find(|e| e.abs() >= max * (1.0 - 1e-12))
            && lead < 0.0
        {
            x.iter_mut().for_each(|e| *e = -*e);
        }
        residuals.push(true_residual(&matvec(k, x), lambda, &matvec(m, x), lambda_scale));
    }
    if residuals.iter().any(|r| r.is_nan() || *r > tol) {
        return Err(EigenError::NotConverged { restarts, residuals });
    }
    Ok((vectors, residuals))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::dot;

    type Sparse = SparseColMat<usize, f64>;

    fn sparse(n: usize, entries: &[(usize, usize, f64)]) -> Sparse {
        let t: Vec<_> = (entries.iter()).map(|&(i, j, v)| Triplet::new(i, j, v)).collect();
        Sparse::try_new_from_triplets(n, n, &t).expect("valid triplets")
    }

    /// 7-point-stencil stiffness on a grid (springs `k_e`) with an SPD "mass"
    /// `D + 0.1 * adjacency`. `varied` breaks all symmetries; without `dirichlet`
    /// (grounded boundary faces) K is singular with a constant null vector.
    fn grid(dims: [usize; 3], dirichlet: bool, varied: bool) -> (Sparse, Sparse) {
        let n: usize = dims.iter().product();
        let vary = |amp: f64, x: f64| if varied { 1.0 + amp * x } else { 1.0 };
        let (mut k, mut m) = (Vec::new(), Vec::new());
        for a in 0..n {
            m.push((a, a, vary(0.3, (a as f64).cos().powi(2))));
            let pos = [a % dims[0], a / dims[0] % dims[1], a / (dims[0] * dims[1])];
            let strides = [1, dims[0], dims[0] * dims[1]];
            for axis in (0..3).filter(|&ax| dims[ax] > 1) {
                if pos[axis] + 1 < dims[axis] {
                    let b = a + strides[axis];
                    let ke = vary(0.5, ((3 * a + axis) as f64).sin());
                    k.extend([(a, a, ke), (b, b, ke), (a, b, -ke), (b, a, -ke)]);
                    m.extend([(a, b, 0.1), (b, a, 0.1)]);
                }
                let ends = usize::from(pos[axis] == 0) + usize::from(pos[axis] + 1 == dims[axis]);
                if dirichlet {
                    k.push((a, a, ends as f64));
                }
            }
        }
        (sparse(n, &k), sparse(n, &m))
    }

    /// Block-diagonal union of matrix pairs (several zero modes when each is singular).
    fn blocks(parts: &[(Sparse, Sparse)]) -> (Sparse, Sparse) {
        let (mut k, mut m, mut off) = (Vec::new(), Vec::new(), 0);
        for (pk, pm) in parts {
            for (src, dst) in [(pk, &mut k), (pm, &mut m)] {
                for j in 0..src.ncols() {
                    let col = src.row_idx_of_col(j).zip(src.val_of_col(j));
                    dst.extend(col.map(|(i, v)| (i + off, j + off, *v)));
                }
            }
            off += pk.nrows();
        }
        (sparse(off, &k), sparse(off, &m))
    }

    /// Independent dense oracle: all generalized eigenvalues, ascending.
    fn oracle(k: &Sparse, m: &Sparse) -> Vec<f64> {
        let dense = |a: &Sparse| DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a.get(i, j).copied().unwrap_or(0.0));
        let l = dense(m).cholesky().expect("M SPD").l();
        let lk = l.solve_lower_triangular(&dense(k)).expect("solve");
        let c = l.solve_lower_triangular(&lk.transpose()).expect("solve");
        let mut v: Vec<f64> = SymmetricEigen::new((&c + c.transpose()) * 0.5)
            .eigenvalues
            .as_slice()
            .to_vec();
        v.sort_by(f64::total_cmp);
        v
    }

    fn opts(count: usize) -> EigenOptions {
        EigenOptions {
            count,
            ..Default::default()
        }
    }

    fn solve(k: &Sparse, m: &Sparse, opts: &EigenOptions) -> Result<EigenPairs, EigenError> {
        lowest_eigenpairs(k.as_ref(), m.as_ref(), opts)
    }

    /// Eigenvalues vs the oracle, true residuals and M-orthonormality.
    fn check(k: &Sparse, m: &Sparse, count: usize) -> EigenPairs {
        check_with(k, m, &opts(count))
    }

    fn check_with(k: &Sparse, m: &Sparse, o: &EigenOptions) -> EigenPairs {
        let count = o.count;
        let res = solve(k, m, o).expect("solver converges");
        let exact = oracle(k, m);
        let lmax = exact[exact.len() - 1];
        assert_eq!(res.values.len(), count);
        for (i, (&got, &want)) in res.values.iter().zip(&exact).enumerate() {
            // Relative 1e-8; absolute 1e-8 * lambda_max for (near-)zero eigenvalues.
            let scale = if want.abs() < 1e-8 * lmax { lmax } else { want.abs() };
            assert!((got - want).abs() <= 1e-8 * scale, "eigenvalue {i}: {got} vs {want}");
        }
        assert!(res.residuals.iter().all(|&r| r <= 1e-8), "{:?}", res.residuals);
        for (i, x) in res.vectors.iter().enumerate() {
            let mx = matvec(m.as_ref(), x);
            for (j, y) in res.vectors.iter().enumerate() {
                let err = (dot(y, &mx) - f64::from(u8::from(i == j))).abs();
                assert!(err <= 1e-10, "M-orthonormality ({i}, {j}): {err}");
            }
        }
        res
    }

    /// Number of consecutive pairs in `v` equal to relative `rel`.
    fn repeats(v: &[f64], rel: f64) -> usize {
        v.windows(2).filter(|w| (w[1] - w[0]).abs() <= rel * w[1].abs()).count()
    }

    #[test]
    fn chain_and_grids_match_dense() {
        check(&grid([300, 1, 1], true, true).0, &grid([300, 1, 1], true, true).1, 10);
        let (k, m) = grid([15, 20, 1], true, true);
        assert!(check(&k, &m, 12).shift < 0.0);
        let (k, m) = grid([7, 8, 9], true, true);
        check(&k, &m, 15);
    }

    #[test]
    fn singular_neumann_zero_mode() {
        let (k, m) = grid([12, 13, 1], false, true);
        let res = check(&k, &m, 8);
        assert!(res.values[0].abs() < 1e-10 && res.values[1] > 1e-3, "{:?}", res.values);
    }

    #[test]
    fn six_zero_modes_including_identical_blocks() {
        let mut parts: Vec<_> = (0..4).map(|i| grid([40 + i, 1, 1], false, true)).collect();
        parts.extend([grid([50, 1, 1], false, true), grid([50, 1, 1], false, true)]);
        let (k, m) = blocks(&parts);
        let res = check(&k, &m, 10);
        assert!(res.values[..6].iter().all(|v| v.abs() < 1e-10), "{:?}", res.values);
        assert!(res.values[6] > 1e-4);
    }

    #[test]
    fn double_eigenvalues_square_grid() {
        let (k, m) = grid([12, 12, 1], true, false);
        let exact = oracle(&k, &m);
        assert!(repeats(&exact[..8], 1e-12) >= 3, "oracle doubles: {:?}", &exact[..8]);
        assert_eq!(repeats(&check(&k, &m, 8).values, 1e-9), repeats(&exact[..8], 1e-12));
    }

    #[test]
    fn triple_eigenvalues_cube() {
        let (k, m) = grid([8, 8, 8], true, false);
        let exact = oracle(&k, &m);
        assert!((exact[1] - exact[3]).abs() < 1e-12 * exact[3], "oracle triple");
        assert_eq!(repeats(&check(&k, &m, 10).values, 1e-9), repeats(&exact[..10], 1e-12));
    }

    #[test]
    fn deterministic_with_sign_convention() {
        let (k, m) = grid([9, 11, 3], false, true);
        let a = solve(&k, &m, &opts(6)).expect("converges");
        let b = solve(&k, &m, &opts(6)).expect("converges");
        assert_eq!((&a.values, &a.vectors), (&b.values, &b.vectors));
        for x in &a.vectors {
            let max = x.iter().fold(0.0f64, |acc, e| acc.max(e.abs()));
            assert!(*x.iter().find(|e| e.abs() >= max * (1.0 - 1e-12)).expect("entry") > 0.0);
        }
    }

    fn blocked(count: usize, block: usize) -> EigenOptions {
        EigenOptions {
            block: Some(block),
            ..opts(count)
        }
    }

    /// Blocks of 2 and 4 find what the oracle finds, every copy of the
    /// square's doubles, the cube's triple and six zero modes included
    /// (six is more than a block sees: the verification restart must run
    /// and find the others), with one block solve per `block` steps.
    #[test]
    fn block_iteration_matches_dense_with_every_copy_of_multiple_eigenvalues() {
        for block in [2, 4] {
            let (k, m) = grid([7, 8, 9], true, true);
            let res = check_with(&k, &m, &blocked(15, block));
            assert_eq!(res.profile.block, block);
            assert_eq!(res.profile.steps, block * res.profile.block_solves);
            let (k, m) = grid([12, 12, 1], true, false);
            let exact = oracle(&k, &m);
            assert_eq!(
                repeats(&check_with(&k, &m, &blocked(8, block)).values, 1e-9),
                repeats(&exact[..8], 1e-12)
            );
            let (k, m) = grid([8, 8, 8], true, false);
            let exact = oracle(&k, &m);
            let res = check_with(&k, &m, &blocked(10, block));
            assert_eq!(repeats(&res.values, 1e-9), repeats(&exact[..10], 1e-12));
            let mut parts: Vec<_> = (0..4).map(|i| grid([40 + i, 1, 1], false, true)).collect();
            parts.extend([grid([50, 1, 1], false, true), grid([50, 1, 1], false, true)]);
            let (k, m) = blocks(&parts);
            let res = check_with(&k, &m, &blocked(10, block));
            assert!(res.values[..6].iter().all(|v| v.abs() < 1e-10), "{:?}", res.values);
            assert!(
                res.profile.verification_restarts >= 1,
                "block {block}: six zero modes unverified"
            );
        }
    }

    /// Without a cluster as wide as the block there is no verification
    /// restart; the single-vector iteration always runs one.
    #[test]
    fn block_skips_the_verification_restart_without_a_wide_cluster() {
        let (k, m) = grid([15, 20, 1], true, true);
        let single = check_with(&k, &m, &blocked(12, 1));
        let block = check_with(&k, &m, &blocked(12, 4));
        assert_eq!(
            (
                single.profile.verification_restarts,
                block.profile.verification_restarts
            ),
            (1, 0)
        );
        assert!(block.profile.block_solves < single.profile.block_solves);
        for (a, b) in single.values.iter().zip(&block.values) {
            assert!((a - b).abs() <= 1e-10 * a.abs(), "{a} vs {b}");
        }
    }

    #[test]
    fn dense_fallback_small() {
        let (k, m) = grid([20, 1, 1], false, true);
        assert_eq!(check(&k, &m, 5).restarts, 0);
    }

    #[test]
    fn input_errors() {
        let (k, m) = grid([60, 1, 1], true, true);
        for count in [60, 61] {
            let err = solve(&k, &m, &opts(count)).unwrap_err();
            assert!(matches!(err, EigenError::TooManyModes { requested, dofs: 60 } if requested == count));
            assert!(err.to_string().contains("modal analysis"), "{err}");
        }
        let invalid = |r: Result<EigenPairs, EigenError>| matches!(r, Err(EigenError::InvalidInput { .. }));
        assert!(invalid(solve(&k, &m, &opts(0))));
        assert!(invalid(solve(&grid([61, 1, 1], true, true).0, &m, &opts(3))));
        let diag = |bad: usize, v: f64| {
            sparse(
                60,
                &(0..60)
                    .map(|i| (i, i, if i == bad { v } else { 1.0 }))
                    .collect::<Vec<_>>(),
            )
        };
        assert!(invalid(solve(&diag(3, f64::NAN), &m, &opts(3))));
        let err = solve(&k, &diag(7, -1.0), &opts(3)).unwrap_err();
        assert!(err.to_string().contains("diagonal entry 7"), "{err}");
    }

    #[test]
    fn indefinite_shift_fails_factorization() {
        let (k, m) = grid([10, 10, 1], true, true);
        let exact = oracle(&k, &m);
        let shift = 0.5 * (exact[3] + exact[4]);
        let err = solve(
            &k,
            &m,
            &EigenOptions {
                shift: Some(shift),
                ..opts(4)
            },
        )
        .unwrap_err();
        assert!(
            matches!(err, EigenError::Factorization { shift: s, .. } if s == shift),
            "{err}"
        );
        assert!(err.to_string().contains("shift"), "{err}");
    }

    #[test]
    fn not_converged_reports_residuals() {
        let (k, m) = grid([20, 20, 1], true, true);
        let o = EigenOptions {
            tol: 1e-15,
            max_restarts: 0,
            subspace: Some(6),
            ..opts(4)
        };
        let err = solve(&k, &m, &o).unwrap_err();
        let EigenError::NotConverged { restarts, residuals } = &err else {
            panic!("expected NotConverged, got {err}");
        };
        assert_eq!((*restarts, residuals.len()), (0, 4));
        assert!(residuals.iter().any(|r| *r > 1e-15));
        assert!(err.to_string().contains("residuals"), "{err}");
    }

    #[test]
    fn medium_3d_grid() {
        let (k, m) = grid([20, 20, 20], true, true);
        let t0 = Instant::now();
        let res = solve(&k, &m, &opts(20)).expect("converges");
        let worst = res.residuals.iter().fold(0.0f64, |a, &r| a.max(r));
        eprintln!(
            "medium n={} count=20: total {:.3}s, factorization {:.3}s, iteration {:.3}s, restarts {}, max residual {worst:.2e}",
            k.nrows(),
            t0.elapsed().as_secs_f64(),
            res.factorization_s,
            res.iteration_s,
            res.restarts
        );
        assert!(worst <= 1e-10 && res.values.windows(2).all(|w| w[0] <= w[1]));
    }
}
