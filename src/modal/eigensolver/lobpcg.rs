//! LOBPCG (Knyazev 2001) for the lowest eigenpairs of K x = λ M x with a
//! preconditioner T ≈ K⁻¹ and no factorisation of K: the factorisation-free
//! modal analysis of issue 16 (T a multigrid V-cycle, `crate::fem::Multigrid`).
//!
//! Each iteration forms the residuals R = K X − M X Λ of the still
//! unconverged columns, W = T R, and the Rayleigh-Ritz projection on
//! [X, W, P] (P the previous step's update). The projection's basis is made
//! M-orthonormal by SVQB (Stathopoulos & Wu 2002: the Gram matrix scaled to
//! a unit diagonal, its eigenvectors, directions under 1e-13 of the largest
//! dropped), so near-dependent W and P near convergence do not break it
//! (the failure of the original algorithm Duersch et al. 2018 describe).
//! Converged columns stay in X but leave W and P (soft locking).
//!
//! Blocks of vectors are stored interleaved (entry i * k + c), the layout
//! the multigrid's products use.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;

/// A block operator: y = A x on k interleaved columns.
pub type BlockOperator<'a> = &'a (dyn Fn(&[f64], usize, &mut [f64]) + Sync);

/// What the iteration found.
pub struct LobpcgPairs {
    pub values: Vec<f64>,
    /// M-orthonormal, one Vec per pair (not interleaved).
    pub vectors: Vec<Vec<f64>>,
    /// ‖K x − λ M x‖ / ‖K x‖ per pair.
    pub residuals: Vec<f64>,
    pub iterations: usize,
    /// V-cycles (columns preconditioned), summed over the iterations.
    pub preconditioned: usize,
}

/// Sᵀ Y for interleaved blocks s (n x ks) and y (n x ky): an interleaved
/// block is the column-major ks x n matrix Sᵀ, so this is one GEMM.
fn gram(s: &[f64], ks: usize, y: &[f64], ky: usize) -> DMatrix<f64> {
    let n = s.len().checked_div(ks).unwrap_or(0);
    let st = MatRef::from_column_major_slice(s, ks, n);
    let yt = MatRef::from_column_major_slice(y, ky, n);
    let mut g = Mat::<f64>::zeros(ks, ky);
    matmul(g.as_mut(), Accum::Replace, st, yt.transpose(), 1.0, Par::rayon(0));
    DMatrix::from_fn(ks, ky, |i, j| g[(i, j)])
}

/// Σ_s S_s C_s: blocks (data, k) times coefficient blocks (k x out), as
/// GEMMs on the transposes (Yᵀ = Σ C_sᵀ S_sᵀ).
fn combine(blocks: &[(&[f64], usize)], coeffs: &[DMatrix<f64>], n: usize, out: usize) -> Vec<f64> {
    let mut y = vec![0.0; n * out];
    for (i, ((s, k), c)) in blocks.iter().zip(coeffs).enumerate() {
        let st = MatRef::from_column_major_slice(s, *k, n);
        let ct = Mat::<f64>::from_fn(out, *k, |a, b| c[(b, a)]);
        let yt = MatMut::from_column_major_slice_mut(&mut y, out, n);
        let accum = if i == 0 { Accum::Replace } else { Accum::Add };
        matmul(yt, accum, ct.as_ref(), st, 1.0, Par::rayon(0));
    }
    y
}

/// Y −= S C for interleaved y (n x ky) and s (n x ks), c (ks x ky).
fn subtract(y: &mut [f64], ky: usize, s: &[f64], ks: usize, c: &DMatrix<f64>) {
    let n = y.len() / ky;
    let st = MatRef::from_column_major_slice(s, ks, n);
    let ct = Mat::<f64>::from_fn(ky, ks, |a, b| c[(b, a)]);
    let yt = MatMut::from_column_major_slice_mut(y, ky, n);
    matmul(yt, Accum::Add, ct.as_ref(), st, -1.0, Par::rayon(0));
}

/// A block of search directions with its K and M products.
struct Directions {
    s: Vec<f64>,
    ks: Vec<f64>,
    ms: Vec<f64>,
    k: usize,
}

impl Directions {
    /// The block `s` (n x k) with its products made.
    fn with_products(s: Vec<f64>, k: usize, k_op: BlockOperator, m_op: BlockOperator) -> Self {
        let mut ks = vec![0.0; s.len()];
        let mut ms = vec![0.0; s.len()];
        k_op(&s, k, &mut ks);
        m_op(&s, k, &mut ms);
        Self { s, ks, ms, k }
    }

    /// M-orthogonal to the M-orthonormal block `x` (with its products),
    /// twice (classical Gram-Schmidt loses what once leaves): in n-space,
    /// not through the Gram matrix, whose entries would square the
    /// smallness of what is left of a direction near convergence (the
    /// lowest pair then stalled at residual 1e-4 at 352k fine tets).
    fn orthogonalise(&mut self, x: &Directions, passes: usize) {
        for _ in 0..passes {
            let c = gram(&x.s, x.k, &self.ms, self.k);
            subtract(&mut self.s, self.k, &x.s, x.k, &c);
            subtract(&mut self.ks, self.k, &x.ks, x.k, &c);
            subtract(&mut self.ms, self.k, &x.ms, x.k, &c);
        }
    }

    /// M-orthonormal (SVQB `passes` times; directions under 1e-12 of the
    /// block's largest dropped). `None` when nothing is left.
    fn orthonormalise(mut self, n: usize, passes: usize) -> Option<Self> {
        for _ in 0..passes {
            let g = gram(&self.s, self.k, &self.ms, self.k);
            let g = (&g + g.transpose()) * 0.5;
            let d: Vec<f64> = (0..self.k)
                .map(|i| 1.0 / g[(i, i)].max(f64::MIN_POSITIVE).sqrt())
                .collect();
            let eig = SymmetricEigen::new(DMatrix::from_fn(self.k, self.k, |i, j| d[i] * g[(i, j)] * d[j]));
            let top = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
            let keep: Vec<usize> = (0..self.k).filter(|&i| eig.eigenvalues[i] > 1e-12 * top).collect();
            if keep.is_empty() || !(top > 0.0) {
                return None;
            }
            let b = DMatrix::from_fn(self.k, keep.len(), |i, j| {
                d[i] * eig.eigenvectors[(i, keep[j])] / eig.eigenvalues[keep[j]].sqrt()
            });
            let r = keep.len();
            self.s = combine(&[(&self.s, self.k)], std::slice::from_ref(&b), n, r);
            self.ks = combine(&[(&self.ks, self.k)], std::slice::from_ref(&b), n, r);
            self.ms = combine(&[(&self.ms, self.k)], std::slice::from_ref(&b), n, r);
            self.k = r;
        }
        Some(self)
    }
}

/// Columns `cols` of an interleaved block.
fn select(x: &[f64], k: usize, cols: &[usize]) -> Vec<f64> {
    let n = x.len().checked_div(k).unwrap_or(0);
    let mut y = vec![0.0; n * cols.len()];
    y.par_chunks_mut(cols.len().max(1)).enumerate().for_each(|(i, yi)| {
        for (t, &c) in cols.iter().enumerate() {
            yi[t] = x[i * k + c];
        }
    });
    y
}

/// The Rayleigh-Ritz step on the blocks [X, W, P]: the lowest `block` Ritz
/// values into `values`, and the Ritz vectors' coefficients split by
/// block (X's first). `first`: X is not yet M-orthonormal (the start).
fn rayleigh_ritz(
    blocks: &[&Directions],
    block: usize,
    first: bool,
    values: &mut [f64],
) -> Result<Vec<DMatrix<f64>>, String> {
    let dims: Vec<usize> = blocks.iter().map(|b| b.k).collect();
    let total: usize = dims.iter().sum();
    let mut gm = DMatrix::zeros(total, total);
    let mut gk = DMatrix::zeros(total, total);
    let mut row = 0;
    for (a, ba) in blocks.iter().enumerate() {
        let mut col = 0;
        for (b, bb) in blocks.iter().enumerate() {
            if b >= a {
                // from the second pass on the blocks are M-orthonormal
                // and M-orthogonal to each other: their M Gram matrix is I
                let m_ab = if first {
                    gram(&ba.s, ba.k, &bb.ms, bb.k)
                } else if a == b {
                    DMatrix::identity(ba.k, bb.k)
                } else {
                    DMatrix::zeros(ba.k, bb.k)
                };
                let k_ab = gram(&ba.s, ba.k, &bb.ks, bb.k);
                gm.view_mut((row, col), (ba.k, bb.k)).copy_from(&m_ab);
                gk.view_mut((row, col), (ba.k, bb.k)).copy_from(&k_ab);
                if b > a {
                    gm.view_mut((col, row), (bb.k, ba.k)).copy_from(&m_ab.transpose());
                    gk.view_mut((col, row), (bb.k, ba.k)).copy_from(&k_ab.transpose());
                }
            }
            col += bb.k;
        }
        row += ba.k;
    }
    let gm = (&gm + gm.transpose()) * 0.5;
    let gk = (&gk + gk.transpose()) * 0.5;
    // SVQB: an M-orthonormal basis of the span, dependent directions dropped
    let d: Vec<f64> = (0..total)
        .map(|i| 1.0 / gm[(i, i)].max(f64::MIN_POSITIVE).sqrt())
        .collect();
    let scaled = DMatrix::from_fn(total, total, |i, j| d[i] * gm[(i, j)] * d[j]);
    let eig = SymmetricEigen::new(scaled);
    let top = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
    let keep: Vec<usize> = (0..total).filter(|&i| eig.eigenvalues[i] > 1e-13 * top).collect();
    if keep.len() < block {
        return Err(format!(
            "LOBPCG: the search space collapsed to {} directions",
            keep.len()
        ));
    }
    let b = DMatrix::from_fn(total, keep.len(), |i, j| {
        d[i] * eig.eigenvectors[(i, keep[j])] / eig.eigenvalues[keep[j]].sqrt()
    });
    let reduced = b.transpose() * &gk * &b;
    let reduced = (&reduced + reduced.transpose()) * 0.5;
    let ritz = SymmetricEigen::new(reduced);
    let mut order: Vec<usize> = (0..keep.len()).collect();
    order.sort_by(|&i, &j| ritz.eigenvalues[i].total_cmp(&ritz.eigenvalues[j]));
    let y = DMatrix::from_fn(keep.len(), block, |i, j| ritz.eigenvectors[(i, order[j])]);
    let c = &b * y;
    for j in 0..block {
        values[j] = ritz.eigenvalues[order[j]];
    }
    // split C by blocks; the new P is the part outside X
    let mut parts = Vec::new();
    let mut at = 0;
    for &dim in &dims {
        parts.push(c.rows(at, dim).into_owned());
        at += dim;
    }
    Ok(parts)
}

/// R = K X − M X Λ on the columns `active`, interleaved.
fn active_residuals(kx: &[f64], mx: &[f64], values: &[f64], active: &[usize], block: usize) -> Vec<f64> {
    let mut r = select(kx, block, active);
    let mxa = select(mx, block, active);
    let ka = active.len();
    r.par_chunks_mut(ka).zip(mxa.par_chunks(ka)).for_each(|(ri, mi)| {
        for (t, &c) in active.iter().enumerate() {
            ri[t] -= values[c] * mi[t];
        }
    });
    r
}

/// ‖K x − λ M x‖ / ‖K x‖ per column.
fn relative_residuals(kx: &[f64], mx: &[f64], values: &[f64], block: usize) -> Vec<f64> {
    let (rr, kk) = kx
        .par_chunks(block)
        .zip(mx.par_chunks(block))
        .fold(
            || (vec![0.0; block], vec![0.0; block]),
            |(mut rr, mut kk), (k, m)| {
                for c in 0..block {
                    let r = k[c] - values[c] * m[c];
                    rr[c] += r * r;
                    kk[c] += k[c] * k[c];
                }
                (rr, kk)
            },
        )
        .reduce(
            || (vec![0.0; block], vec![0.0; block]),
            |(mut a, mut b), (c, d)| {
                a.iter_mut().zip(&c).for_each(|(a, c)| *a += c);
                b.iter_mut().zip(&d).for_each(|(b, d)| *b += d);
                (a, b)
            },
        );
    (0..block)
        .map(|c| {
            if kk[c] > 0.0 {
                (rr[c] / kk[c]).sqrt()
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// W and P M-orthonormal and M-orthogonal to X and to each other: W
/// twice (what is left of it near convergence is small), P, a difference
/// of two M-orthonormal blocks, once.
fn orthogonal_directions(mut w: Directions, p: Option<Directions>, x: &Directions, n: usize) -> Vec<Directions> {
    w.orthogonalise(x, 2);
    let w = w.orthonormalise(n, 2);
    let p = p.and_then(|mut p| {
        p.orthogonalise(x, 1);
        if let Some(w) = &w {
            p.orthogonalise(w, 1);
        }
        p.orthonormalise(n, 1)
    });
    [w, p].into_iter().flatten().collect()
}

/// Iterations without the largest wanted residual halving that count as a stall.
pub const STALL_WINDOW: usize = 15;

/// The lowest `count` eigenpairs with block size `block` (>= count; a few
/// guard columns speed up the last wanted ones), from the start block
/// `start` (n x block interleaved), to relative residual `tol`; or, once
/// the wanted residuals are all under `floor_tol` and their largest has
/// not halved in [`STALL_WINDOW`] iterations, where they stalled (the
/// residual's roundoff floor is ~eps·cond(K): above 1e-8 at a stiffness
/// contrast of 1e3, as for the Lanczos run, which is redone at 1e-6 then).
///
/// Long function: the iteration's steps in the algorithm's order; split,
/// its state (X, P, their products, the residuals, the stall history)
/// would travel through every piece.
#[allow(clippy::too_many_arguments)]
pub fn lobpcg(
    k_op: BlockOperator,
    m_op: BlockOperator,
    precond: BlockOperator,
    n: usize,
    count: usize,
    start: Vec<f64>,
    block: usize,
    tol: f64,
    floor_tol: f64,
    max_iter: usize,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<LobpcgPairs, String> {
    // the largest wanted residual at each iteration (the stall rule)
    let mut history: Vec<f64> = Vec::new();
    assert!(block >= count && start.len() == n * block);
    let mut x = Directions::with_products(start, block, k_op, m_op);
    // the previous step's update (none before the first)
    let mut p: Option<Directions> = None;
    let mut values = vec![0.0; block];
    let mut residuals = vec![f64::INFINITY; block];
    let mut preconditioned = 0;
    // seconds: preconditioner, products, Gram matrices, Rayleigh-Ritz and combinations
    let mut seconds = [0.0f64; 4];
    let mut clock = std::time::Instant::now();
    let mut lap = |slot: usize, seconds: &mut [f64; 4]| {
        seconds[slot] += clock.elapsed().as_secs_f64();
        clock = std::time::Instant::now();
    };
    for iteration in 0..=max_iter {
        if cancelled() {
            return Err("cancelled".into());
        }
        // the search space: X, then (after the first pass) W and P
        let mut basis: Vec<Directions> = Vec::new();
        let active: Vec<usize> = (0..block).filter(|&c| residuals[c] > tol).collect();
        if iteration > 0 && !active.is_empty() {
            // residuals of the active columns, preconditioned
            let r = active_residuals(&x.ks, &x.ms, &values, &active, block);
            let ka = active.len();
            let mut w = vec![0.0; n * ka];
            lap(3, &mut seconds);
            precond(&r, ka, &mut w);
            preconditioned += ka;
            lap(0, &mut seconds);
            let w = Directions::with_products(w, ka, k_op, m_op);
            lap(1, &mut seconds);
            basis = orthogonal_directions(w, p.take(), &x, n);
        }
        let mut blocks: Vec<&Directions> = vec![&x];
        blocks.extend(&basis);
        lap(2, &mut seconds);
        let parts = rayleigh_ritz(&blocks, block, iteration == 0, &mut values)?;
        let xs: Vec<(&[f64], usize)> = blocks.iter().map(|b| (b.s.as_slice(), b.k)).collect();
        // X's and P's products made anew, not combined: combined ones
        // drift from K P over the iterations (P is a combination of all
        // the earlier W), and at 352k fine tets the lowest pair stalled at
        // residual 5e-5 on them
        let new_x = Directions::with_products(combine(&xs, &parts, n, block), block, k_op, m_op);
        if blocks.len() > 1 {
            p = Some(Directions::with_products(
                combine(&xs[1..], &parts[1..], n, block),
                block,
                k_op,
                m_op,
            ));
        }
        drop(blocks);
        x = new_x;
        residuals = relative_residuals(&x.ks, &x.ms, &values, block);
        let worst = residuals[..count].iter().fold(0.0f64, |m, &r| m.max(r));
        history.push(worst);
        let stalled = worst <= floor_tol
            && history.len() > STALL_WINDOW
            && worst > 0.5 * history[history.len() - 1 - STALL_WINDOW];
        if worst <= tol || stalled || iteration == max_iter {
            let converged = worst <= tol || stalled;
            if !converged {
                return Err(format!(
                    "LOBPCG: not converged in {max_iter} iterations, residuals {:?}",
                    &residuals[..count]
                ));
            }
            if std::env::var_os("HOMOGENIZER_PROFILE").is_some() {
                eprintln!(
                    "lobpcg: {iteration} iterations, preconditioner {:.3} s, products {:.3} s, Gram {:.3} s, the rest {:.3} s",
                    seconds[0],
                    seconds[1],
                    seconds[2],
                    seconds[3] + clock.elapsed().as_secs_f64()
                );
            }
            let vectors = (0..count)
                .map(|c| (0..n).map(|i| x.s[i * block + c]).collect())
                .collect();
            return Ok(LobpcgPairs {
                values: values[..count].to_vec(),
                vectors,
                residuals: residuals[..count].to_vec(),
                iterations: iteration,
                preconditioned,
            });
        }
    }
    unreachable!("the loop returns at max_iter")
}
