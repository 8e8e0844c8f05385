//! The thick-restart block Lanczos iteration behind
//! [`super`]: blocks of `b` vectors, so that every pass over
//! the shifted factor (one block solve) serves `b` Lanczos vectors.
//!
//! From 20 000 unknowns on the triangular solves stream a factor far larger
//! than the caches (0.3 GiB at 104k fine tets, 6.3 GiB at 1M): a solve
//! with four right-hand sides costs little more than one with one. A block
//! Krylov space also holds every copy of an eigenvalue of multiplicity
//! below `b` (the projections of the `b` random start vectors on its
//! eigenspace span it), so the verification restart that a single-vector
//! space needs for missed copies is only run when a converged cluster is
//! `b` wide. With `b = 1` this is exactly the single-vector iteration
//! (same operations in the same order), which smaller problems keep.

use std::time::Instant;

use faer::sparse::SparseColMatRef;
use nalgebra::{DMatrix, SymmetricEigen};

use super::{EigenError, EigenOptions, LanczosProfile, matvec, true_residual};
use crate::linalg::dot;

/// A Lanczos vector whose M-norm after orthogonalisation dropped below this
/// fraction of its norm before is treated as breakdown (invariant subspace).
const BREAKDOWN: f64 = 1e-12;
/// Seed of the deterministic start / restart vectors.
const SEED: u64 = 0x9E37_79B9_7F4A_7C15;
/// Converged Ritz values closer than this (relative) count as copies of one
/// multiple eigenvalue when deciding whether a block may have missed one.
/// Generous: a near-degenerate pair is no risk, a spurious match only costs
/// the verification restart.
const MULTIPLE_RELATIVE: f64 = 1e-6;

/// The shift-inverted operator `S = A^{-1} M` and the matrices.
pub(super) struct Operator<'a> {
    /// `K x`.
    pub k: &'a (dyn Fn(&[f64]) -> Vec<f64> + Sync),
    pub m: SparseColMatRef<'a, usize, f64>,
    /// Overwrites a column-major block of `ncols` columns with `A^{-1}` of it.
    pub solve: &'a (dyn Fn(&mut [f64], usize) + Sync),
    pub cancelled: &'a dyn Fn() -> bool,
}

impl Operator<'_> {
    /// `A^{-1} b` for every column (callers pass `b = M v`, so this applies
    /// `S`), in one block solve.
    fn solve(&self, cols: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let n = self.m.nrows();
        let mut block = Vec::with_capacity(n * cols.len());
        cols.iter().for_each(|c| block.extend_from_slice(c));
        (self.solve)(&mut block, cols.len());
        block.chunks_exact(n).map(<[f64]>::to_vec).collect()
    }
}

/// Eigenvalues (of the pencil or of `S`) with their vectors.
pub(super) type Modes = (Vec<f64>, Vec<Vec<f64>>);

/// 64-bit LCG: deterministic, dependency-free start vectors.
struct Lcg(u64);

impl Lcg {
    fn vector(&mut self, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| {
                self.0 = self
                    .0
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }
}

/// M-orthonormal basis `v` with the products `mv = M v` cached, so M-inner
/// products against the basis are plain dot products.
#[derive(Default)]
struct Basis {
    v: Vec<Vec<f64>>,
    mv: Vec<Vec<f64>>,
}

impl Basis {
    /// Classical Gram-Schmidt twice in the M-inner product; returns the summed coefficients.
    fn orthogonalize(&self, x: &mut [f64]) -> Vec<f64> {
        let mut h = vec![0.0; self.v.len()];
        for _ in 0..2 {
            let c: Vec<f64> = self.mv.iter().map(|w| dot(w, x)).collect();
            for ((v, ci), hi) in self.v.iter().zip(&c).zip(&mut h) {
                *hi += ci;
                x.iter_mut().zip(v).for_each(|(xi, vi)| *xi -= ci * vi);
            }
        }
        h
    }

    /// Appends `x / ||x||_M` given `mx = M x`.
    fn push(&mut self, mut x: Vec<f64>, mut mx: Vec<f64>, nrm: f64) {
        x.iter_mut().for_each(|e| *e /= nrm);
        mx.iter_mut().for_each(|e| *e /= nrm);
        self.v.push(x);
        self.mv.push(mx);
    }

    /// Appends a fresh pseudo-random vector M-orthogonal to the basis.
    fn push_random(&mut self, op: &Operator<'_>, rng: &mut Lcg) -> bool {
        for _ in 0..5 {
            let mut x = rng.vector(op.m.nrows());
            let before = dot(&x, &matvec(op.m, &x)).sqrt();
            self.orthogonalize(&mut x);
            let mx = matvec(op.m, &x);
            let nrm = dot(&x, &mx).max(0.0).sqrt();
            if nrm > 1e-8 * before {
                self.push(x, mx, nrm);
                return true;
            }
        }
        false
    }

    /// Appends `b` fresh random vectors; false when one cannot be made.
    fn push_random_block(&mut self, op: &Operator<'_>, rng: &mut Lcg, b: usize) -> bool {
        (0..b).all(|_| self.push_random(op, rng))
    }

    /// Overwrites the first `coefs.len()` vectors (and their `M`-products)
    /// with the combinations `sum_{j < m} c[j] v_j`, `m = c.len()`, in place:
    /// row block by row block, each block's old entries copied aside
    /// first. A second basis of the kept vectors (formerly made beside
    /// this one at every restart: at 1M fine tets 28 pairs of 4 MiB
    /// vectors, with the Ritz vectors 0.3 GiB) is never allocated. Every
    /// entry is summed as `sum_j` was, from 0 in rising j: the same to
    /// the last bit.
    fn rotate(&mut self, coefs: &[Vec<f64>]) {
        const ROWS: usize = 2048;
        let Some(m) = coefs.first().map(Vec::len) else {
            return;
        };
        assert!(coefs.iter().all(|c| c.len() == m) && coefs.len() <= m && m <= self.v.len());
        let n = self.v[0].len();
        let mut old = vec![0.0; m * ROWS];
        for vectors in [&mut self.v, &mut self.mv] {
            for start in (0..n).step_by(ROWS) {
                let rows = ROWS.min(n - start);
                for (j, v) in vectors[..m].iter().enumerate() {
                    old[j * ROWS..j * ROWS + rows].copy_from_slice(&v[start..start + rows]);
                }
                for (v, c) in vectors.iter_mut().zip(coefs) {
                    let out = &mut v[start..start + rows];
                    out.fill(0.0);
                    for (j, &cj) in c.iter().enumerate() {
                        let col = &old[j * ROWS..j * ROWS + rows];
                        out.iter_mut().zip(col).for_each(|(a, b)| *a += cj * b);
                    }
                }
            }
        }
    }
}

/// Where the iteration stands: the basis (`m` processed vectors and the
/// `b` of the residual block after them), the projected matrix and the
/// counters.
struct State<'o, 'a> {
    op: &'o Operator<'a>,
    b: usize,
    basis: Basis,
    /// `V^T M S V` of the processed vectors, mirrored, and the residual
    /// block's coupling below them.
    t: DMatrix<f64>,
    m: usize,
    sigma: f64,
    rng: Lcg,
    profile: LanczosProfile,
    taken: usize,
}

impl State<'_, '_> {
    /// Block steps until `m >= dim`: each applies S to the residual block
    /// (one block solve), orthogonalises every result against the basis and
    /// the block's earlier results (CGS2), and appends it; `t` gets the
    /// coefficients. `Err(None)`: a breakdown the random restart vector
    /// could not get past.
    fn expand(&mut self, dim: usize) -> Result<(), Option<EigenError>> {
        let (op, b) = (self.op, self.b);
        while self.m < dim {
            if (op.cancelled)() {
                return Err(Some(EigenError::Cancelled { steps: self.taken }));
            }
            let p = self.m;
            self.taken += b;
            self.profile.steps += b;
            self.profile.block_solves += 1;
            let clock = Instant::now();
            let xs = op.solve(&self.basis.mv[p..p + b]);
            self.profile.solve_s += clock.elapsed().as_secs_f64();
            for (j, mut x) in xs.into_iter().enumerate() {
                let clock = Instant::now();
                let h = self.basis.orthogonalize(&mut x);
                for (i, &hi) in h.iter().enumerate() {
                    self.t[(i, p + j)] = hi;
                    self.t[(p + j, i)] = hi;
                }
                let mx = matvec(op.m, &x);
                self.profile.orthogonalize_s += clock.elapsed().as_secs_f64();
                let beta2 = dot(&x, &mx);
                let before = (beta2.max(0.0) + dot(&h, &h)).sqrt();
                if !before.is_finite() {
                    return Err(Some(EigenError::Factorization {
                        shift: self.sigma,
                        reason: "the shifted solve produced non-finite values".into(),
                    }));
                }
                let row = self.basis.v.len();
                if beta2 > (BREAKDOWN * before).powi(2) {
                    let beta = beta2.sqrt();
                    self.basis.push(x, mx, beta);
                    self.t[(row, p + j)] = beta;
                    self.t[(p + j, row)] = beta;
                } else if !self.basis.push_random(op, &mut self.rng) {
                    return Err(None);
                }
            }
            self.m += b;
        }
        Ok(())
    }

    /// `||B s||`: the Lanczos estimate of the residual of the Ritz vector
    /// with coefficients `s`, `B` the residual block's coupling to the last
    /// processed block.
    fn ritz_residual(&self, s: &[f64]) -> f64 {
        let (m, b) = (self.m, self.b);
        let rows = (0..b).map(|j| (0..b).fold(0.0, |acc, c| acc + self.t[(m + j, m - b + c)] * s[m - b + c]));
        rows.map(|r| r * r).sum::<f64>().sqrt()
    }

    /// Restarts from the basis' first `thetas.len()` vectors (M-orthonormal
    /// Ritz vectors, rotated in place, with their values `thetas` and their
    /// residual couplings `coupling[i][j]` to residual block vector j)
    /// followed by the rest of the basis (the tail).
    fn restart(&mut self, thetas: &[f64], coupling: &[Vec<f64>]) {
        let keep = thetas.len();
        self.t.fill(0.0);
        for (i, &theta) in thetas.iter().enumerate() {
            self.t[(i, i)] = theta;
            for (j, &c) in coupling.get(i).map_or(&[][..], Vec::as_slice).iter().enumerate() {
                self.t[(i, keep + j)] = c;
                self.t[(keep + j, i)] = c;
            }
        }
        self.m = keep;
        self.profile.restarts += 1;
    }
}

/// Size of the largest run of (relatively) equal values in `thetas`
/// (sorted, descending).
fn largest_cluster(thetas: &[f64]) -> usize {
    let mut best = usize::from(!thetas.is_empty());
    let mut start = 0;
    for i in 1..thetas.len() {
        if (thetas[start] - thetas[i]).abs() > MULTIPLE_RELATIVE * thetas[start].abs() {
            start = i;
        }
        best = best.max(i + 1 - start);
    }
    best
}

/// Thick-restart block Lanczos on `S` with blocks of `b`; returns the
/// `count` largest thetas (descending), their vectors, the number of
/// restarts and the profile.
///
/// The projected matrix `t` holds the full Gram-Schmidt coefficients of every
/// processed column (mirrored), i.e. `V^T M S V`; after a restart its leading block
/// is `diag(theta)` with an arrowhead coupling to the kept residual block.
///
/// A single-vector Krylov space (`b = 1`) sees only one direction of a
/// multiple eigenvalue (rounding is the only source of the others), a
/// block one `b`; so when converged pairs hold a cluster of `b` or more
/// (always, at `b = 1`) they are verified by restarting from them plus
/// fresh random vectors: if the wanted Ritz values then grow, a copy was
/// missing and the iteration simply continues.
pub(super) fn lanczos(
    op: &Operator<'_>,
    opts: &EigenOptions,
    dim: usize,
    b: usize,
    sigma: f64,
    lambda_scale: f64,
) -> Result<(Modes, usize, LanczosProfile), EigenError> {
    let (count, tol) = (opts.count, opts.tol);
    let stuck = |restarts, residuals| EigenError::NotConverged { restarts, residuals };
    let mut s = State {
        op,
        b,
        basis: Basis::default(),
        t: DMatrix::<f64>::zeros(dim + 2 * b, dim + 2 * b),
        m: 0,
        sigma,
        rng: Lcg(SEED),
        profile: LanczosProfile {
            block: b,
            ..LanczosProfile::default()
        },
        taken: 0,
    };
    let mut restarts = 0;
    let mut ritz_tol = tol;
    // Converged (thetas, vectors) awaiting verification.
    let mut candidate: Option<Modes> = None;
    if !s.basis.push_random_block(op, &mut s.rng, b) {
        return Err(stuck(0, Vec::new()));
    }
    loop {
        s.expand(dim)
            .map_err(|e| e.unwrap_or_else(|| stuck(restarts, Vec::new())))?;
        let m = s.m;

        let clock = Instant::now();
        let eig = SymmetricEigen::new(s.t.view((0, 0), (m, m)).clone_owned());
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&x, &y| eig.eigenvalues[y].total_cmp(&eig.eigenvalues[x]));
        let theta = |i: usize| eig.eigenvalues[order[i]];
        let coef = |i: usize| eig.eigenvectors.column(order[i]).as_slice().to_vec();
        let wanted: Vec<f64> = (0..count).map(theta).collect();
        let wanted_sum: f64 = wanted.iter().sum();

        if let Some((thetas, vectors)) = candidate.take() {
            let old_sum: f64 = thetas.iter().sum();
            if wanted_sum - old_sum <= 1.5e-8 * old_sum.abs() {
                return Ok(((thetas, vectors), restarts, s.profile));
            }
        }

        let converged = (0..count).all(|i| s.ritz_residual(&coef(i)) <= ritz_tol * theta(i).abs());
        // The Ritz vectors in place of the basis' first `keep` (those of a
        // thick restart; the first `count` the wanted ones, also where the
        // iteration ends or verifies), the residual block after them kept
        let keep = count + (dim - count) / 2;
        let coefs: Vec<Vec<f64>> = (0..keep).map(|i| coef(i)[..m].to_vec()).collect();
        s.basis.rotate(&coefs);
        s.basis.v.drain(keep..m);
        s.basis.mv.drain(keep..m);
        s.profile.rayleigh_ritz_s += clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let lambda = |i: usize| sigma + 1.0 / theta(i);
        let residuals: Vec<f64> = (0..count)
            .map(|i| true_residual(&(op.k)(&s.basis.v[i]), lambda(i), &s.basis.mv[i], lambda_scale))
            .collect();
        s.profile.residual_s += clock.elapsed().as_secs_f64();
        if converged {
            if residuals.iter().all(|&r| r <= tol) {
                if largest_cluster(&wanted) < b {
                    s.basis.v.truncate(count);
                    return Ok(((wanted, std::mem::take(&mut s.basis.v)), restarts, s.profile));
                }
                // Verification restart: converged vectors plus fresh random vectors.
                restarts += 1;
                s.profile.verification_restarts += 1;
                s.basis.v.truncate(count);
                s.basis.mv.truncate(count);
                candidate = Some((wanted.clone(), s.basis.v.clone()));
                s.restart(&wanted, &[]);
                if !s.basis.push_random_block(op, &mut s.rng, b) {
                    return Err(stuck(restarts, residuals));
                }
                continue;
            }
            // The Ritz estimate understates the residual of K v - lambda M v by up to
            // ~lambda_max / lambda; demand more from the Lanczos residual.
            ritz_tol = (ritz_tol * 1e-2).max(1e-16);
        }
        if restarts >= opts.max_restarts {
            return Err(stuck(restarts, residuals));
        }

        // Thick restart: the best `keep` Ritz vectors (made above) plus the residual block.
        restarts += 1;
        let clock = Instant::now();
        let mut coupling = Vec::with_capacity(keep);
        for c in &coefs {
            let row = |j: usize| (0..b).fold(0.0, |acc, l| acc + s.t[(m + j, m - b + l)] * c[m - b + l]);
            coupling.push((0..b).map(row).collect::<Vec<f64>>());
        }
        let thetas: Vec<f64> = (0..keep).map(theta).collect();
        s.restart(&thetas, &coupling);
        s.profile.rayleigh_ritz_s += clock.elapsed().as_secs_f64();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-place rotation gives the combinations summed from 0 in
    /// rising j, bit for bit, across several row blocks.
    #[test]
    fn rotation_in_place_equals_the_combinations() {
        let (n, m, keep, b) = (5000, 7, 4, 2);
        let mut rng = Lcg(SEED);
        let mut basis = Basis::default();
        for _ in 0..m + b {
            basis.v.push(rng.vector(n));
            basis.mv.push(rng.vector(n));
        }
        let coefs: Vec<Vec<f64>> = (0..keep).map(|_| rng.vector(m)).collect();
        let combine = |vectors: &[Vec<f64>], c: &[f64]| {
            let mut x = vec![0.0; n];
            for (v, &cj) in vectors.iter().zip(c) {
                x.iter_mut().zip(v).for_each(|(a, b)| *a += cj * b);
            }
            x
        };
        let want_v: Vec<Vec<f64>> = coefs.iter().map(|c| combine(&basis.v, c)).collect();
        let want_mv: Vec<Vec<f64>> = coefs.iter().map(|c| combine(&basis.mv, c)).collect();
        let tail = basis.v[m..].to_vec();
        basis.rotate(&coefs);
        assert_eq!(basis.v[..keep], want_v[..]);
        assert_eq!(basis.mv[..keep], want_mv[..]);
        assert_eq!(basis.v[m..], tail[..], "the residual block is left alone");
    }
}
